/* The lane vector of the core's SIMD kernels, internal to core/src (lanes.c, lanes_loop.c): OP_LANES doubles as
 * two AVX2 registers, IEEE operations only (op_lanes.h). */
#ifndef ONEPEDAL_LANES_V_H
#define ONEPEDAL_LANES_V_H

#include "onepedal/op_lanes.h"
#include "onepedal/op_tanh.h"

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__)) && !defined(OP_NO_SIMD)
#define OP_HAVE_AVX2_KERNEL 1
#include <immintrin.h>
#else
#define OP_HAVE_AVX2_KERNEL 0
#endif

#if OP_HAVE_AVX2_KERNEL
#define OP_AVX2 __attribute__((target("avx2,fma"))) /* FMA for op_tanh's fused multiply-adds only */
/* A lane vector: OP_LANES = 8 doubles as two AVX2 registers. The sqrt and division chains of the right-hand side
 * are latency-bound: two independent registers keep the divider busy while the other waits (measured on a Zen
 * VM: a dependent 4-lane right-hand side 73 ns, two interleaved 44 ns each). */
#define NL OP_LANES
typedef struct {
    __m256d a, b;
} V;

#define OP_V2(name, expr)                                                                                         \
    OP_AVX2 static inline V name(V x, V y)                                                                        \
    {                                                                                                             \
        V r;                                                                                                      \
        r.a = expr(x.a, y.a);                                                                                     \
        r.b = expr(x.b, y.b);                                                                                     \
        return r;                                                                                                 \
    }
OP_V2(vadd, _mm256_add_pd)
OP_V2(vsub, _mm256_sub_pd)
OP_V2(vmul, _mm256_mul_pd)
OP_V2(vdiv, _mm256_div_pd)
OP_V2(vand, _mm256_and_pd)
OP_V2(vor, _mm256_or_pd)
#undef OP_V2
#define OP_VCMP(name, pred)                                                                                       \
    OP_AVX2 static inline V name(V x, V y)                                                                        \
    {                                                                                                             \
        V r;                                                                                                      \
        r.a = _mm256_cmp_pd(x.a, y.a, pred);                                                                      \
        r.b = _mm256_cmp_pd(x.b, y.b, pred);                                                                      \
        return r;                                                                                                 \
    }
OP_VCMP(vge, _CMP_GE_OQ)
OP_VCMP(vle, _CMP_LE_OQ)
OP_VCMP(vgt, _CMP_GT_OQ)
OP_VCMP(vne, _CMP_NEQ_UQ)
OP_VCMP(veq, _CMP_EQ_OQ)
OP_VCMP(vlt, _CMP_LT_OQ)
#undef OP_VCMP
OP_AVX2 static inline V vsqrt(V x)
{
    V r;
    r.a = _mm256_sqrt_pd(x.a);
    r.b = _mm256_sqrt_pd(x.b);
    return r;
}
OP_AVX2 static inline V ld(const double *p)
{
    V r;
    r.a = _mm256_loadu_pd(p);
    r.b = _mm256_loadu_pd(p + 4);
    return r;
}
OP_AVX2 static inline void st(double *p, V x)
{
    _mm256_storeu_pd(p, x.a);
    _mm256_storeu_pd(p + 4, x.b);
}
OP_AVX2 static inline V bc(double x)
{
    V r;
    r.a = r.b = _mm256_set1_pd(x);
    return r;
}
OP_AVX2 static inline V vabs(V x)
{
    V r;
    r.a = _mm256_andnot_pd(_mm256_set1_pd(-0.0), x.a);
    r.b = _mm256_andnot_pd(_mm256_set1_pd(-0.0), x.b);
    return r;
}
OP_AVX2 static inline V neg(V x)
{
    V r;
    r.a = _mm256_xor_pd(_mm256_set1_pd(-0.0), x.a);
    r.b = _mm256_xor_pd(_mm256_set1_pd(-0.0), x.b);
    return r;
}
/* m ? a : b */
OP_AVX2 static inline V sel(V m, V x, V y)
{
    V r;
    r.a = _mm256_blendv_pd(y.a, x.a, m.a);
    r.b = _mm256_blendv_pd(y.b, x.b, m.b);
    return r;
}
/* any lane set */
OP_AVX2 static inline int vany(V m) { return (_mm256_movemask_pd(m.a) | _mm256_movemask_pd(m.b)) != 0; }
/* the lanes set in both */
OP_AVX2 static inline V vandnot(V m, V x)
{
    V r;
    r.a = _mm256_andnot_pd(m.a, x.a);
    r.b = _mm256_andnot_pd(m.b, x.b);
    return r;
}
/* finite (not infinite, not a number): |x| <= the largest double */
OP_AVX2 static inline V vfinite(V x) { return vle(vabs(x), bc(1.7976931348623157e308)); }
/* the lanes' bits of a mask, lane l at bit l */
OP_AVX2 static inline int vbits(V m) { return _mm256_movemask_pd(m.a) | (_mm256_movemask_pd(m.b) << 4); }

/* op_tire_slip_i */
OP_AVX2 static inline V vslip(V vrw, V v, V eps, V *ds_dvrw, V *ds_dv)
{
    const V a2 = vmul(vrw, vrw), b2 = vmul(v, v);
    const V larger = vge(a2, b2);
    const V den = vsqrt(vadd(sel(larger, a2, b2), vmul(eps, eps)));
    const V inv = vdiv(bc(1.0), den);
    const V s = vmul(vsub(vrw, v), inv);
    if (ds_dvrw) {
        const V t = vmul(vmul(vmul(s, vrw), inv), inv);
        *ds_dvrw = vsub(inv, sel(larger, t, bc(0.0)));
        {
            const V t2 = vmul(vmul(vmul(s, v), inv), inv);
            *ds_dv = vsub(neg(inv), sel(larger, bc(0.0), t2));
        }
    }
    return s;
}

/* ---- op_tanh (core/src/tanh.c) on 4 lanes: the same operations, each branch computed and selected ---- */

#define OP_T4(x) _mm256_set1_pd(x)
/* y with k (as a double, an integer) added to its exponent */
OP_AVX2 static inline __m256d add_exponent4(__m256d y, __m256d k)
{
    const __m256i k64 = _mm256_cvtepi32_epi64(_mm256_cvttpd_epi32(k));
    return _mm256_castsi256_pd(_mm256_add_epi64(_mm256_castpd_si256(y), _mm256_slli_epi64(k64, 52)));
}

/* op_tanh_expm1's polynomial at the reduced x (its e and hxs) */
OP_AVX2 static inline __m256d expm1_poly4(__m256d x, __m256d *hxs_out)
{
    const __m256d hfx = _mm256_mul_pd(OP_T4(0.5), x), hxs = _mm256_mul_pd(x, hfx);
    const __m256d R1 = _mm256_fmadd_pd(hxs, OP_T4(-0x1.11111111110f4p-5), OP_T4(1.0)), h2 = _mm256_mul_pd(hxs, hxs);
    const __m256d R2 = _mm256_fmadd_pd(hxs, OP_T4(-0x1.4ce199eaadbb7p-14), OP_T4(0x1.a01a019fe5585p-10));
    const __m256d h4 = _mm256_mul_pd(h2, h2);
    const __m256d R3 = _mm256_fmadd_pd(hxs, OP_T4(-0x1.afdb76e09c32dp-23), OP_T4(0x1.0cfca86e65239p-18));
    const __m256d r1 = _mm256_fmadd_pd(h4, R3, _mm256_fmadd_pd(h2, R2, R1));
    const __m256d t = _mm256_fnmadd_pd(r1, hfx, OP_T4(3.0));
    *hxs_out = hxs;
    return _mm256_mul_pd(hxs, _mm256_div_pd(_mm256_sub_pd(r1, t), _mm256_fnmadd_pd(x, t, OP_T4(6.0))));
}

/* op_tanh_expm1 (tanh.c) on every lane (its range: k is never 1); the branches no lane takes are skipped */
OP_AVX2 static inline __m256d expm1_tanh4(__m256d u)
{
    const __m256d one = OP_T4(1.0), au = _mm256_andnot_pd(OP_T4(-0.0), u);
    const __m256d neg = _mm256_cmp_pd(u, _mm256_setzero_pd(), _CMP_LT_OQ);
    const __m256d red = _mm256_cmp_pd(au, OP_T4(0x1.62e43p-2), _CMP_GE_OQ);
    __m256d hxs, e, k, x, c, r;
    if (!_mm256_movemask_pd(red)) { /* k = 0 on every lane: x is u */
        e = expm1_poly4(u, &hxs);
        return _mm256_sub_pd(u, _mm256_fmsub_pd(u, e, hxs));
    }
    {
        const __m256d near = _mm256_cmp_pd(au, OP_T4(0x1.0a2b2p+0), _CMP_LT_OQ);
        const __m256d kf = _mm256_cvtepi32_pd(_mm256_cvttpd_epi32(_mm256_add_pd(
            _mm256_mul_pd(OP_T4(0x1.71547652b82fep+0), u), _mm256_blendv_pd(OP_T4(0.5), OP_T4(-0.5), neg))));
        k = _mm256_blendv_pd(_mm256_setzero_pd(), _mm256_blendv_pd(kf, _mm256_blendv_pd(one, OP_T4(-1.0), neg), near),
                             red);
    }
    {
        const __m256d hi = _mm256_fnmadd_pd(k, OP_T4(0x1.62e42fee00000p-1), u); /* fma(-t, ln2_hi, u) */
        const __m256d lo = _mm256_mul_pd(k, OP_T4(0x1.a39ef35793c76p-33));
        x = _mm256_sub_pd(hi, lo);
        c = _mm256_sub_pd(_mm256_sub_pd(hi, x), lo);
    }
    e = expm1_poly4(x, &hxs);
    {
        const __m256d r0 = _mm256_sub_pd(x, _mm256_fmsub_pd(x, e, hxs));
        const __m256d e2 = _mm256_sub_pd(_mm256_fmsub_pd(x, _mm256_sub_pd(e, c), c), hxs);
        const __m256d xe = _mm256_sub_pd(x, e2), ex = _mm256_sub_pd(e2, x);
        const __m256d rm1 = _mm256_fmadd_pd(OP_T4(0.5), xe, OP_T4(-0.5));
        r = _mm256_sub_pd(add_exponent4(_mm256_sub_pd(one, ex), k), one); /* k <= -2 or k > 56 */
        if (_mm256_movemask_pd(_mm256_andnot_pd(_mm256_cmp_pd(k, OP_T4(56.0), _CMP_GT_OQ),
                                                _mm256_cmp_pd(k, OP_T4(2.0), _CMP_GE_OQ)))) {
            /* 2 <= k <= 56: 1 - 2^-k (k < 20) and 2^-k (k >= 20) by their bits (garbage where k is outside) */
            const __m256i k64 = _mm256_cvtepi32_epi64(_mm256_cvttpd_epi32(k));
            const __m256i tb = _mm256_slli_epi64(
                _mm256_sub_epi64(_mm256_set1_epi64x(0x3ff00000), _mm256_srlv_epi64(_mm256_set1_epi64x(0x200000), k64)),
                32);
            const __m256i tc = _mm256_slli_epi64(_mm256_sub_epi64(_mm256_set1_epi64x(0x3ff), k64), 52);
            const __m256d rb = add_exponent4(_mm256_sub_pd(_mm256_castsi256_pd(tb), ex), k);
            const __m256d rc =
                add_exponent4(_mm256_add_pd(_mm256_sub_pd(x, _mm256_add_pd(e2, _mm256_castsi256_pd(tc))), one), k);
            const __m256d mid = _mm256_andnot_pd(_mm256_cmp_pd(k, OP_T4(56.0), _CMP_GT_OQ),
                                                 _mm256_cmp_pd(k, OP_T4(2.0), _CMP_GE_OQ));
            r = _mm256_blendv_pd(r, _mm256_blendv_pd(rc, rb, _mm256_cmp_pd(k, OP_T4(20.0), _CMP_LT_OQ)), mid);
        }
        r = _mm256_blendv_pd(r, rm1, _mm256_cmp_pd(k, OP_T4(-1.0), _CMP_EQ_OQ));
        return _mm256_blendv_pd(r, r0, _mm256_cmp_pd(k, _mm256_setzero_pd(), _CMP_EQ_OQ));
    }
}

/* op_tanh on 4 finite lanes (a lane that is not finite is the caller's: op_tanh there) */
OP_AVX2 static inline __m256d tanh4(__m256d x)
{
    const __m256d one = OP_T4(1.0), two = OP_T4(2.0), ax = _mm256_andnot_pd(OP_T4(-0.0), x);
    const __m256d big = _mm256_cmp_pd(ax, OP_T4(22.0), _CMP_GE_OQ);
    const __m256d ge1 = _mm256_cmp_pd(ax, one, _CMP_GE_OQ);
    const __m256d tiny = _mm256_cmp_pd(ax, OP_T4(0x1p-55), _CMP_LT_OQ);
    /* expm1's argument (-1/4 where the result is another branch's: expm1's cheapest) */
    const __m256d u = _mm256_blendv_pd(_mm256_blendv_pd(_mm256_mul_pd(OP_T4(-2.0), ax), _mm256_add_pd(ax, ax), ge1),
                                       OP_T4(-0.25), _mm256_or_pd(big, tiny));
    const __m256d t = expm1_tanh4(u);
    /* 1 - 2 / (t + 2) from 1, -t / (t + 2) below: one division, its numerator by the branch */
    const __m256d q = _mm256_div_pd(_mm256_blendv_pd(_mm256_xor_pd(OP_T4(-0.0), t), two, ge1), _mm256_add_pd(t, two));
    __m256d z = _mm256_blendv_pd(q, _mm256_sub_pd(one, q), ge1);
    z = _mm256_blendv_pd(z, one, big);
    z = _mm256_xor_pd(z, _mm256_and_pd(OP_T4(-0.0), x)); /* the sign of x */
    return _mm256_blendv_pd(z, _mm256_mul_pd(x, _mm256_add_pd(one, x)), tiny);
}
#undef OP_T4

/* op_tanh on every lane (a lane that is not a number takes op_tanh itself: its NaN's bits) */
OP_AVX2 static inline V vtanh_lanes(V x)
{
    V r;
    const int nan = vbits(vne(x, x));
    r.a = tanh4(x.a);
    r.b = tanh4(x.b);
    if (nan) {
        double xa[NL], ra[NL];
        int l;
        st(xa, x);
        st(ra, r);
        for (l = 0; l < NL; ++l)
            if ((nan >> l) & 1) ra[l] = op_tanh(xa[l]);
        r = ld(ra);
    }
    return r;
}

#endif /* OP_HAVE_AVX2_KERNEL */
#endif
