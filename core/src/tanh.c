/* The laws' tanh (op_tanh.h): fdlibm's s_tanh.c on fdlibm's s_expm1.c, each fused multiply-add where glibc's
 * x86-64 FMA build of expm1 (__expm1_fma) has one, each other product and sum rounded on its own (the core builds
 * with -ffp-contract=off). The lanes' copy (core/src/lanes_v.h, tanh4) does the same operations. */
#include "onepedal/op_tanh.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

/* fdlibm's constants (s_expm1.c) */
static const op_real k_ln2_hi = 0x1.62e42fee00000p-1, k_ln2_lo = 0x1.a39ef35793c76p-33;
static const op_real k_invln2 = 0x1.71547652b82fep+0;
static const op_real k_Q1 = -0x1.11111111110f4p-5, k_Q2 = 0x1.a01a019fe5585p-10, k_Q3 = -0x1.4ce199eaadbb7p-14;
static const op_real k_Q4 = 0x1.0cfca86e65239p-18, k_Q5 = -0x1.afdb76e09c32dp-23;

/* y with k added to its exponent (fdlibm's SET_HIGH_WORD(y, high + (k << 20))) */
static op_real add_exponent(op_real y, int32_t k)
{
    uint64_t b;
    memcpy(&b, &y, sizeof b);
    b += (uint64_t)(int64_t)k << 52;
    memcpy(&y, &b, sizeof y);
    return y;
}

/* the double whose high word is h and low word 0 */
static op_real from_high(uint32_t h)
{
    const uint64_t b = (uint64_t)h << 32;
    op_real y;
    memcpy(&y, &b, sizeof y);
    return y;
}

/* Where the C library dispatches by CPU (glibc's ifunc on x86-64), op_tanh comes in two builds, one with the FMA
 * instruction for fma() and one calling the C library's: the same numbers (fma is exact either way), the first
 * without eight calls per tanh. */
/* (gcc only: clang before 18 names the dispatcher op_tanh.ifunc and leaves op_tanh undefined for other files) */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__GLIBC__) && \
    !defined(OP_NO_SIMD) && !defined(__SANITIZE_ADDRESS__) && !defined(OP_TANH_NO_CLONES)
#define OP_TANH_CLONES __attribute__((target_clones("fma", "default")))
#else
#define OP_TANH_CLONES
#endif

/* expm1(u) on tanh's arguments, -2 < u <= -2^-54 and 2 <= u < 44: s_expm1.c's branches for them (its k, the
 * multiple of ln2 taken off, is 0, -1, -2 or -3 below 0 and 2 to 63 above: never 1) */
static inline op_real expm1_tanh(op_real u)
{
    const op_real au = fabs(u);
    op_real x = u, c = 0.0, hfx, hxs, r1, t, e;
    int32_t k = 0;
    if (au >= 0x1.62e43p-2) { /* |u| > 0.5 ln2 (high word above 0x3fd62e42): reduce by k ln2 */
        op_real hi, lo;
        if (au < 0x1.0a2b2p+0) k = u < 0.0 ? -1 : 1; /* |u| < 1.5 ln2 */
        else k = (int32_t)(k_invln2 * u + (u < 0.0 ? -0.5 : 0.5));
        t = (op_real)k;
        hi = fma(-t, k_ln2_hi, u); /* t ln2_hi is exact: the same as u - t ln2_hi */
        lo = t * k_ln2_lo;
        x = hi - lo;
        c = (hi - x) - lo;
    }
    hfx = 0.5 * x;
    hxs = x * hfx;
    {
        const op_real R1 = fma(hxs, k_Q1, 1.0), h2 = hxs * hxs, R2 = fma(hxs, k_Q3, k_Q2), h4 = h2 * h2;
        const op_real R3 = fma(hxs, k_Q5, k_Q4);
        r1 = fma(h4, R3, fma(h2, R2, R1));
    }
    t = fma(-r1, hfx, 3.0);
    e = hxs * ((r1 - t) / fma(-x, t, 6.0));
    if (k == 0) return x - fma(x, e, -hxs);
    e = fma(x, e - c, -c) - hxs;
    if (k == -1) return fma(0.5, x - e, -0.5);
    if (k <= -2 || k > 56) return add_exponent(1.0 - (e - x), k) - 1.0;
    if (k < 20) return add_exponent(from_high(0x3ff00000u - (0x200000u >> k)) - (e - x), k); /* 1 - 2^-k */
    return add_exponent((x - (e + from_high((uint32_t)(0x3ff - k) << 20))) + 1.0, k);   /* 2^-k */
}

op_real op_tanh_expm1(op_real u) { return expm1_tanh(u); }

OP_TANH_CLONES op_real op_tanh(op_real x)
{
    const op_real ax = fabs(x);
    op_real z;
    if (!(ax <= 1.7976931348623157e308)) return signbit(x) ? 1.0 / x - 1.0 : 1.0 / x + 1.0; /* +-inf, NaN */
    if (ax < 0x1p-55) return x * (1.0 + x); /* +-0 and the smallest: x */
    if (ax >= 22.0) {
        z = 1.0;
    } else if (ax >= 1.0) {
        const op_real t = expm1_tanh(ax + ax);
        z = 1.0 - 2.0 / (t + 2.0);
    } else {
        const op_real t = expm1_tanh(-2.0 * ax);
        z = -t / (t + 2.0);
    }
    return signbit(x) ? -z : z;
}
