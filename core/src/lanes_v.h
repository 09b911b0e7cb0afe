/* The lane vector of the core's SIMD kernels, internal to core/src (lanes.c, lanes_loop.c): OP_LANES doubles as
 * two AVX2 registers, IEEE operations only (op_lanes.h). */
#ifndef ONEPEDAL_LANES_V_H
#define ONEPEDAL_LANES_V_H

#include "onepedal/op_lanes.h"

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__)) && !defined(OP_NO_SIMD)
#define OP_HAVE_AVX2_KERNEL 1
#include <immintrin.h>
#else
#define OP_HAVE_AVX2_KERNEL 0
#endif

#if OP_HAVE_AVX2_KERNEL
#define OP_AVX2 __attribute__((target("avx2")))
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

#endif /* OP_HAVE_AVX2_KERNEL */
#endif
