/* What the lanes' right-hand side costs against what this CPU's divider allows: the reciprocal throughput of the
 * 4-lane division and square root (independent operations) and the time of op_lanes_deriv on eight lanes (without
 * and with its Jacobian); benchmarks/README.md counts the divisions and square roots one call takes (core/src/lanes.c,
 * lanes_v.h) and sets the two against each other. Internal headers: build it from the repository root as
 *
 *   gcc -O3 -ffp-contract=off -fno-math-errno -Icore/include -Icore/src benchmarks/bench_lanes_bound.c \
 *       core/src/*.c -lm -o /tmp/bench_lanes_bound && /tmp/bench_lanes_bound
 */
#if !defined(_POSIX_C_SOURCE) && !defined(_XOPEN_SOURCE)
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#endif
#include <stdio.h>
#include <string.h>
#include <time.h>

#include "lanes_int.h"

static double now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

#if OP_HAVE_AVX2_KERNEL
#define N_OPS 20000000
/* eight independent chains of one operation: its reciprocal throughput in ns */
OP_AVX2 static double throughput(int sqrt_op)
{
    __m256d a[8];
    const __m256d d = _mm256_set1_pd(1.0000001);
    double t, best = 1e30, sink[4];
    int i, r, j;
    for (r = 0; r < 5; ++r) {
        for (j = 0; j < 8; ++j) a[j] = _mm256_set1_pd(1.5 + j);
        t = now_s();
        for (i = 0; i < N_OPS / 8; ++i)
            for (j = 0; j < 8; ++j) a[j] = sqrt_op ? _mm256_sqrt_pd(_mm256_add_pd(a[j], d)) : _mm256_div_pd(a[j], d);
        t = now_s() - t;
        for (j = 1; j < 8; ++j) a[0] = _mm256_add_pd(a[0], a[j]);
        _mm256_storeu_pd(sink, a[0]);
        if (sink[0] == 42.0) printf("%g\n", sink[0]);
        if (t < best) best = t;
    }
    return best / N_OPS * 1e9;
}
#endif

int main(void)
{
#if OP_HAVE_AVX2_KERNEL
    static lane_consts c;
    double y[OP_NX][NL], dy[OP_NX][NL], jac[9][NL], ok[NL], out[LO_N][NL];
    double t, best[2] = {1e30, 1e30};
    int l, i, r, k;
    if (!op_lanes_simd()) {
        printf("no AVX2 and FMA on this CPU\n");
        return 0;
    }
    for (l = 0; l < NL; ++l) { /* the paper's car at 15 m/s, driving */
        c.m[l] = 1500.0; c.r[l] = 0.3; c.inv_J[l] = 1.0 / 1.2; c.inv_L[l] = 1.0 / 2.7; c.c_lt[l] = 1500.0 * 0.5 / 2.7;
        c.sth[l] = 0.0; c.cth[l] = 1.0; c.veps[l] = 0.1; c.Bf[l] = c.Br[l] = 19.0; c.Df[l] = c.Dr[l] = 0.8;
        c.mus[l] = 1.0; c.wind[l] = 2.0; c.ka[l] = 0.4; c.h_a[l] = 0.5; c.mhg[l] = 1500.0 * 9.81 * 0.5;
        c.mglr[l] = 1500.0 * 9.81 * 1.4; c.mglf[l] = 1500.0 * 9.81 * 1.3; c.mg[l] = 1500.0 * 9.81;
        c.kroll_f[l] = 0.3 * 0.01; c.inv_vroll[l] = 10.0; c.inv_vbrake[l] = 10.0; c.drive_f[l] = 1.0;
        c.wn2[l] = 400.0; c.two_zw[l] = 28.0; c.T_req[l] = 300.0;
        for (i = 0; i < OP_NX; ++i) y[i][l] = 0.0;
        y[OP_V][l] = 15.0 + 0.01 * l;
        y[OP_WF][l] = 15.2 / 0.3;
        y[OP_WR][l] = 15.0 / 0.3;
        y[OP_T][l] = 300.0;
    }
    for (k = 0; k < 2; ++k)
        for (r = 0; r < 7; ++r) {
            t = now_s();
            for (i = 0; i < 200000; ++i) {
                op_lanes_deriv(&c, (const double(*)[NL])y, dy, k ? jac : 0, ok, 0);
                y[OP_WR][0] += 1e-30 * dy[OP_V][1]; /* a dependency: the calls are not folded */
            }
            t = (now_s() - t) / 200000 * 1e9;
            if (t < best[k]) best[k] = t;
        }
    memset(out, 0, sizeof out);
    printf("4-lane division %.2f ns, square root %.2f ns (reciprocal throughput)\n", throughput(0), throughput(1));
    printf("op_lanes_deriv, 8 lanes: %.1f ns, with its Jacobian %.1f ns\n", best[0], best[1]);
#else
    printf("no vector kernel in this build\n");
#endif
    return 0;
}
