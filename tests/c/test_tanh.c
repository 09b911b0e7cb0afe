/* The laws' tanh (op_tanh.h): bit for bit the C library's where that is glibc on an x86-64 CPU with FMA and AVX2 (the
 * build op_tanh follows), bit for bit the same in the SIMD lanes (op_lanes_tanh) and without the CPU dispatch
 * everywhere, within 2.5 ulp of the exact tanh (long double), odd, monotone and bounded; over every branch of tanh
 * and of the expm1 under it, their boundaries, and the numbers that are not finite. */
#include "onepedal/op_lanes.h"
#include "onepedal/op_tanh.h"

#include <float.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "op_test.h"

/* op_tanh built once more here without the CPU dispatch (the build that calls the C library's fma() for each
 * fused multiply-add, what every platform but glibc x86-64 runs): its numbers must be op_tanh's */
#define OP_TANH_NO_CLONES
#define op_tanh op_tanh_plain
#define op_tanh_expm1 op_tanh_expm1_plain
#include "../../core/src/tanh.c"
#undef op_tanh
#undef op_tanh_expm1

#define N_RANDOM 400000 /* per region */

static uint64_t bits_of(double x)
{
    uint64_t b;
    memcpy(&b, &x, sizeof b);
    return b;
}

static uint64_t rng_state = 0x9e3779b97f4a7c15ull;
static double uniform01(void) /* xorshift64*: [0, 1) */
{
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return (double)((rng_state * 0x2545f4914f6cdd1dull) >> 11) * 0x1p-53;
}

/* the C library's tanh is the reference op_tanh follows: glibc's on an x86-64 CPU with FMA and AVX2 (where glibc
 * takes its FMA build of expm1) */
static int libm_is_reference(void)
{
#if defined(__GLIBC__) && defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
    return __builtin_cpu_supports("fma") && __builtin_cpu_supports("avx2");
#else
    return 0;
#endif
}

/* the distance in ulps between two finite doubles of the same sign (or zero) */
static double ulps(double got, long double exact)
{
    const double e = (double)exact;
    const double u = e != 0.0 ? nextafter(fabs(e), INFINITY) - fabs(e) : 4.9406564584124654e-324;
    return (double)(fabsl((long double)got - exact) / (long double)u);
}

/* every check of one batch of arguments; returns how many differ from the C library (where it is the reference) */
static void check_batch(const char *what, const double *x, int n)
{
    static double t_lane[N_RANDOM], t_sc[N_RANDOM];
    long lib_diff = 0, lane_diff = 0, plain_diff = 0, odd_bad = 0, bound_bad = 0;
    double worst_ulp = 0.0;
    int i, first_lib = -1, first_lane = -1;
    const int ref = libm_is_reference();
    op_lanes_tanh(n, x, t_lane, 1, 0);
    for (i = 0; i < n; ++i) {
        const double t = op_tanh(x[i]);
        t_sc[i] = t;
        if (bits_of(t) != bits_of(t_lane[i])) {
            ++lane_diff;
            if (first_lane < 0) first_lane = i;
        }
        if (bits_of(t) != bits_of(op_tanh_plain(x[i]))) ++plain_diff;
        if (ref && bits_of(t) != bits_of(tanh(x[i])) && !(isnan(t) && isnan(tanh(x[i])))) {
            ++lib_diff;
            if (first_lib < 0) first_lib = i;
        }
        if (!isnan(x[i])) {
            if (bits_of(op_tanh(-x[i])) != bits_of(-t)) ++odd_bad;
            if (!(fabs(t) <= 1.0)) ++bound_bad;
            if (isfinite(x[i])) {
                const double u = ulps(t, tanhl((long double)x[i]));
                if (u > worst_ulp) worst_ulp = u;
            }
        }
    }
    printf("  %-34s %7d args: lanes differ %ld, C library differs %ld%s, worst %.3f ulp\n", what, n, lane_diff,
           lib_diff, ref ? "" : " (not compared: not glibc x86-64 FMA)", worst_ulp);
    CHECK_MSG(lane_diff == 0, first_lane >= 0 ? x[first_lane] : 0.0, first_lane >= 0 ? t_lane[first_lane] : 0.0);
    CHECK_MSG(lib_diff == 0, first_lib >= 0 ? x[first_lib] : 0.0, first_lib >= 0 ? t_sc[first_lib] : 0.0);
    CHECK(plain_diff == 0);
    CHECK(odd_bad == 0);
    CHECK(bound_bad == 0);
    CHECK_LE(worst_ulp, 2.5, 0.0); /* glibc lists 2 ulp for its tanh on x86-64; fdlibm measures about 2.1 */
}

/* op_tanh_expm1 on its own against the C library's expm1 and the lanes', over u in [lo, hi) (log-uniform) and the
 * points where its k steps ((k + 1/2) ln2) */
static void check_expm1(const char *what, double lo, double hi)
{
    static double u[N_RANDOM], e_lane[N_RANDOM];
    long lib_diff = 0, lane_diff = 0;
    int i, n = 0, first = -1;
    const int ref = libm_is_reference();
    const double s = lo < 0.0 ? -1.0 : 1.0, alo = fabs(lo) < fabs(hi) ? fabs(lo) : fabs(hi);
    const double ahi = fabs(lo) < fabs(hi) ? fabs(hi) : fabs(lo);
    int k;
    for (k = -3; k < 64; ++k) {
        double a = (k + 0.5) * 0.69314718055994530942;
        int j;
        for (j = 0; j < 4; ++j) {
            if (a * s >= alo && a * s < ahi) u[n++] = a;
            a = nextafter(a, 0.0);
        }
    }
    while (n < N_RANDOM) u[n++] = s * alo * exp(log(ahi / alo) * uniform01());
    op_lanes_tanh(n, u, e_lane, 1, 1);
    for (i = 0; i < n; ++i) {
        const double e = op_tanh_expm1(u[i]);
        if (bits_of(e) != bits_of(e_lane[i]) || bits_of(e) != bits_of(op_tanh_expm1_plain(u[i]))) ++lane_diff;
        if (ref && bits_of(e) != bits_of(expm1(u[i]))) {
            ++lib_diff;
            if (first < 0) first = i;
        }
    }
    printf("  expm1 %-28s %7d args: lanes or the plain build differ %ld, C library differs %ld\n", what, n,
           lane_diff, lib_diff);
    CHECK(lane_diff == 0);
    CHECK_MSG(lib_diff == 0, first >= 0 ? u[first] : 0.0, first >= 0 ? op_tanh_expm1(u[first]) : 0.0);
}

/* log-uniform magnitudes in [lo, hi), random signs */
static void region(const char *what, double lo, double hi)
{
    static double x[N_RANDOM];
    int i;
    for (i = 0; i < N_RANDOM; ++i) {
        const double m = lo * exp(log(hi / lo) * uniform01());
        x[i] = uniform01() < 0.5 ? -m : m;
    }
    check_batch(what, x, N_RANDOM);
}

int main(void)
{
    /* where the branches of tanh and of expm1 (on u = -2|x| below 1, 2|x| from 1) meet: each boundary, a few ulps
     * either side */
    static const double edges[] = {0x1p-55, 0x1.62e43p-3, 0x1.0a2b2p-1, 1.0, 22.0, 0x1.3687ap+4, 0.125, 0.5};
    static double x[4096];
    int n = 0, i, j, k;
    const double ln2 = 0.69314718055994530942;
    printf("op_tanh against the C library's tanh and the lanes' (the kernel %s on this CPU)\n",
           op_lanes_simd() ? "runs" : "is absent: the lanes are op_tanh itself");
    for (i = 0; i < (int)(sizeof edges / sizeof edges[0]); ++i) {
        double a = edges[i], b = edges[i];
        for (j = 0; j < 8; ++j) {
            x[n++] = a;
            x[n++] = -b;
            a = nextafter(a, 0.0);
            b = nextafter(b, INFINITY);
        }
    }
    /* where k, the reduction's multiple of ln2 in expm1, steps: (k + 1/2) ln2 = 2|x| */
    for (k = 1; k < 64; ++k) {
        double a = (k + 0.5) * ln2 / 2.0;
        for (j = 0; j < 6; ++j) {
            x[n++] = a;
            x[n++] = -nextafter(a, INFINITY);
            a = nextafter(a, 0.0);
        }
    }
    {
        static const double special[] = {0.0, -0.0, 4.9406564584124654e-324, 1e-310, DBL_MIN, 1e-300, DBL_MAX, 1e300,
                                         700.0, 21.999999999999996, 19.4, 19.40811157226562, 6.9, 0.1733, 0.52};
        for (i = 0; i < (int)(sizeof special / sizeof special[0]); ++i) {
            x[n++] = special[i];
            x[n++] = -special[i];
        }
        x[n++] = INFINITY;
        x[n++] = -INFINITY;
        x[n++] = NAN;
        x[n++] = -NAN;
    }
    check_batch("branch edges and specials", x, n);
    region("tiny: |x| < 2^-55", 1e-300, 0x1p-55);
    region("expm1 k = 0: |x| < 0.173", 0x1p-55, 0x1.62e43p-3);
    region("expm1 k = -1: 0.173 <= |x| < 0.52", 0x1.62e43p-3, 0x1.0a2b2p-1);
    region("expm1 k = -2, -3: 0.52 <= |x| < 1", 0x1.0a2b2p-1, 1.0);
    region("expm1 2 <= k < 20: 1 <= |x| < 7", 1.0, 7.0);
    region("expm1 20 <= k <= 56: 7 <= |x| < 19.8", 7.0, 19.8);
    region("expm1 k > 56: 19.8 <= |x| < 22", 19.8, 22.0);
    region("saturated: 22 <= |x| < 1e300", 22.0, 1e300);
    region("the laws' range: 1e-6 <= |x| < 30", 1e-6, 30.0);
    check_expm1("k = 0: -0.347 < u", -0x1.62e43p-2, -0x1p-54);
    check_expm1("k = -1: -1.04 < u <= -0.347", -0x1.0a2b2p+0, -0x1.62e43p-2);
    check_expm1("k = -2, -3: -2 < u <= -1.04", -2.0, -0x1.0a2b2p+0);
    check_expm1("2 <= k < 20: 2 <= u < 13.9", 2.0, 19.5 * 0.69314718055994530942);
    check_expm1("20 <= k <= 56: 13.9 <= u < 39.2", 19.5 * 0.69314718055994530942, 56.5 * 0.69314718055994530942);
    check_expm1("k > 56: 39.2 <= u < 44", 56.5 * 0.69314718055994530942, 44.0);
    { /* monotone over a sorted sweep through every branch */
        double prev = -1.0;
        long bad = 0;
        for (i = 0; i <= 200000; ++i) {
            const double t = op_tanh(-25.0 + 50.0 * (double)i / 200000.0);
            if (t < prev) ++bad;
            prev = t;
        }
        CHECK(bad == 0);
    }
    OP_TEST_DONE();
}
