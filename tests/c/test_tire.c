/* Tire block: Magic Formula (Eq. 7) and regularised slip (Eq. 8, docs/paper-notes.md 3). */
#include "onepedal/op_tire.h"

#include <float.h>
#include <stdio.h>
#include <stdlib.h>

#include "op_test.h"

static void test_mu_formula(void)
{
    const op_tire_params p = {25.0, 1.5, 0.5};
    const double slips[] = {-1.0, -0.3, -0.0693, -0.02, -1e-4, 0.0, 1e-4, 0.01, 0.05, 0.1, 0.25, 0.6, 1.0, 2.0};
    const double scales[] = {1.0, 0.4, 1.3};
    int i, j;
    for (j = 0; j < 3; ++j) {
        for (i = 0; i < (int)(sizeof slips / sizeof slips[0]); ++i) {
            const double s = slips[i];
            const double expect = p.D * scales[j] * sin(p.C * atan(p.B * s));
            double d;
            const double mu = op_tire_mu(&p, scales[j], s, &d);
            CHECK_NEAR(mu, expect, 1e-15);
            /* NULL derivative pointer gives the same value */
            CHECK(op_tire_mu(&p, scales[j], s, NULL) == mu);
            /* odd symmetry mu(-s) = -mu(s), derivative even */
            {
                double dm;
                const double mum = op_tire_mu(&p, scales[j], -s, &dm);
                CHECK_NEAR(mum, -mu, 1e-15);
                CHECK_NEAR(dm, d, 1e-12);
            }
            /* |mu| <= D * scale */
            CHECK_LE(fabs(mu), p.D * scales[j], 1e-15);
        }
    }
    /* small-slip stiffness dmu/ds(0) = B C D */
    {
        double d0;
        (void)op_tire_mu(&p, 1.0, 0.0, &d0);
        CHECK_NEAR(d0, p.B * p.C * p.D, 1e-12);
    }
}

static void test_peak(void)
{
    const op_tire_params p = {25.0, 1.5, 0.5};
    const double sp = op_tire_peak_slip(&p);
    double d;
    double mu;
    /* C atan(B s) = pi/2 -> s = tan(pi/(2C))/B = tan(pi/3)/25 */
    CHECK_NEAR(sp, tan(OP_TEST_PI / 3.0) / 25.0, 1e-15);
    CHECK_NEAR(sp, sqrt(3.0) / 25.0, 1e-15);
    mu = op_tire_mu(&p, 1.0, sp, &d);
    CHECK_NEAR(mu, p.D, 1e-14);     /* peak value D */
    CHECK_NEAR(d, 0.0, 1e-12);      /* stationary */
    /* a true maximum: neighbours are lower, over the whole sweep nothing exceeds D */
    CHECK(op_tire_mu(&p, 1.0, sp * 0.9, NULL) < mu);
    CHECK(op_tire_mu(&p, 1.0, sp * 1.1, NULL) < mu);
    {
        int i;
        double best = -1.0, best_s = 0.0;
        for (i = 0; i <= 200000; ++i) {
            const double s = 1e-5 * i; /* 0 .. 2 */
            const double m = op_tire_mu(&p, 1.0, s, NULL);
            if (m > best) { best = m; best_s = s; }
        }
        CHECK_NEAR(best_s, sp, 1.01e-5);
        CHECK_LE(best, p.D, 1e-15);
    }
    /* other C > 1 */
    {
        const op_tire_params q = {10.0, 1.9, 1.0};
        CHECK_NEAR(op_tire_mu(&q, 1.0, op_tire_peak_slip(&q), NULL), 1.0, 1e-14);
    }
    /* C <= 1 has no interior peak: +inf */
    {
        const op_tire_params q = {10.0, 1.0, 1.0};
        const double s = op_tire_peak_slip(&q);
        CHECK(isinf(s) && s > 0.0);
    }
}

static void test_mu_derivative(void)
{
    const op_tire_params p = {25.0, 1.5, 0.5};
    int i;
    for (i = -400; i <= 400; ++i) {
        const double s = 0.0025 * i + 0.00037; /* -1 .. 1, off the grid of 0 */
        const double h = 1e-6;
        double d;
        const double fd = (op_tire_mu(&p, 0.8, s + h, NULL) - op_tire_mu(&p, 0.8, s - h, NULL)) / (2.0 * h);
        (void)op_tire_mu(&p, 0.8, s, &d);
        CHECK_NEAR(d, fd, 1e-6 * (1.0 + fabs(d)));
    }
}

/* Eq. 8 as printed: (v_rw - v)/max(v_rw, v), forward motion only. */
static double eq8(double vrw, double v) { return (vrw - v) / (vrw > v ? vrw : v); }

static void test_slip_eq8(void)
{
    const double eps = 0.1;
    int i, j;
    for (i = 0; i <= 70; ++i) {
        const double v = 5.0 + 0.5 * i; /* 5 .. 40 m/s */
        for (j = -30; j <= 30; ++j) {
            const double s_target = 0.01 * j; /* -0.3 .. 0.3 */
            const double vrw = v * (1.0 + s_target);
            const double mx = vrw > v ? vrw : v;
            const double s = op_tire_slip(vrw, v, eps, NULL, NULL);
            const double s8 = eq8(vrw, v);
            /* The regularised denominator sqrt(max^2 + eps^2) differs from max by
             * the relative amount 1 - 1/sqrt(1 + (eps/max)^2) <= eps^2/(2 max^2):
             * 2e-4 at max = 5 m/s, below 1e-4 from max >= 7.1 m/s. */
            const double bound = 0.5 * eps * eps / (mx * mx);
            if (j == 0) {
                CHECK(s == 0.0);
            } else {
                CHECK_LE(fabs(s - s8), bound * fabs(s8), 1e-15);
                CHECK(s * s8 > 0.0); /* same sign */
                if (mx >= 7.1) CHECK_LE(fabs(s - s8), 1e-4 * fabs(s8), 0.0);
            }
        }
    }
    /* the brief's 1e-4 at exactly |v| = 5 m/s cannot hold by construction: record
     * the exact value so a change of the regularisation is noticed */
    {
        const double s = op_tire_slip(5.5, 5.0, eps, NULL, NULL);
        const double rel = fabs(s - eq8(5.5, 5.0)) / fabs(eq8(5.5, 5.0));
        CHECK_NEAR(rel, 1.0 - 5.5 / sqrt(5.5 * 5.5 + eps * eps), 1e-12);
    }
}

static void test_slip_reverse(void)
{
    const double eps = 0.1;
    /* both negative, wheel faster backward -> negative slip (tire pushes backward) */
    double s = op_tire_slip(-11.0, -10.0, eps, NULL, NULL);
    CHECK(s < 0.0);
    CHECK_NEAR(s, -1.0 / sqrt(121.0 + eps * eps), 1e-15);
    /* both negative, wheel slower backward (braking in reverse) -> positive slip */
    s = op_tire_slip(-9.0, -10.0, eps, NULL, NULL);
    CHECK(s > 0.0);
    CHECK_NEAR(s, 1.0 / sqrt(100.0 + eps * eps), 1e-15);
    /* mirror symmetry: slip(-vrw, -v) = -slip(vrw, v) */
    {
        int i;
        for (i = 0; i < 50; ++i) {
            const double v = 0.3 + 0.7 * i, vrw = v * (1.0 + 0.013 * (i - 25));
            CHECK_NEAR(op_tire_slip(-vrw, -v, eps, NULL, NULL), -op_tire_slip(vrw, v, eps, NULL, NULL), 1e-15);
        }
    }
}

static void test_slip_grid(void)
{
    const double eps = 0.1;
    int i, j;
    long n = 0;
    for (i = -600; i <= 600; ++i) {
        for (j = -600; j <= 600; ++j) {
            const double vrw = 0.05 * i, v = 0.05 * j; /* [-30, 30]^2, includes 0,0 */
            double a, b;
            const double s = op_tire_slip(vrw, v, eps, &a, &b);
            const int ok = isfinite(s) && isfinite(a) && isfinite(b) && fabs(s) <= 2.0;
            if (!ok) CHECK_MSG(ok, vrw, v);
            ++n;
            /* sign of the slip is the sign of the slip velocity */
            if (!((vrw > v && s > 0.0) || (vrw < v && s < 0.0) || (vrw == v && s == 0.0)))
                CHECK_MSG(0, vrw, v);
        }
    }
    CHECK(n == 1201L * 1201L);
    {
        double a, b;
        const double s = op_tire_slip(0.0, 0.0, eps, &a, &b);
        CHECK(s == 0.0);
        CHECK_NEAR(a, 1.0 / eps, 1e-12);  /* viscous below v_eps */
        CHECK_NEAR(b, -1.0 / eps, 1e-12);
    }
    /* the bound 2 is approached (wheel and car opposite), never exceeded */
    CHECK_LE(fabs(op_tire_slip(30.0, -30.0, eps, NULL, NULL)), 2.0, 0.0);
    CHECK(fabs(op_tire_slip(30.0, -30.0, eps, NULL, NULL)) > 1.99);
}

static void test_slip_derivative(void)
{
    const double eps = 0.1;
    int i, j, tested = 0;
    for (i = -60; i <= 60; ++i) {
        for (j = -60; j <= 60; ++j) {
            const double vrw = 0.5 * i + 0.0123, v = 0.5 * j - 0.0071;
            const double h = 1e-6 * (1.0 + fabs(vrw) + fabs(v));
            double a, b;
            /* away from the kink v_rw^2 = v^2 (where max switches branch) */
            if (fabs(vrw * vrw - v * v) < 0.05 * (1.0 + vrw * vrw + v * v)) continue;
            (void)op_tire_slip(vrw, v, eps, &a, &b);
            {
                const double fa = (op_tire_slip(vrw + h, v, eps, NULL, NULL) - op_tire_slip(vrw - h, v, eps, NULL, NULL)) / (2.0 * h);
                const double fb = (op_tire_slip(vrw, v + h, eps, NULL, NULL) - op_tire_slip(vrw, v - h, eps, NULL, NULL)) / (2.0 * h);
                const double scale = fabs(a) + fabs(b);
                if (fabs(a - fa) > 1e-6 * scale + 1e-9) CHECK_NEAR(a, fa, 1e-6 * scale + 1e-9);
                if (fabs(b - fb) > 1e-6 * scale + 1e-9) CHECK_NEAR(b, fb, 1e-6 * scale + 1e-9);
                ++tested;
            }
        }
    }
    CHECK(tested > 10000);
    /* near standstill (|v| < v_eps) too, still off the kink */
    {
        const double pts[][2] = {{0.05, 0.0}, {0.0, 0.04}, {-0.08, 0.01}, {0.02, -0.07}, {0.2, 0.05}};
        for (i = 0; i < 5; ++i) {
            const double vrw = pts[i][0], v = pts[i][1], h = 1e-8;
            double a, b;
            (void)op_tire_slip(vrw, v, eps, &a, &b);
            CHECK_NEAR(a, (op_tire_slip(vrw + h, v, eps, NULL, NULL) - op_tire_slip(vrw - h, v, eps, NULL, NULL)) / (2.0 * h), 1e-5 * fabs(a));
            CHECK_NEAR(b, (op_tire_slip(vrw, v + h, eps, NULL, NULL) - op_tire_slip(vrw, v - h, eps, NULL, NULL)) / (2.0 * h), 1e-5 * fabs(b));
        }
    }
}

/* The closed forms of sin(C atan x) and cos(C atan x) (C = 1, 3/2, 2) against the composition in
 * long double (64-bit mantissa: its own error is ~1e-19 absolute), over the whole real line: within
 * 3 ulp of the value plus that reference error for sin, 4 ulp of 1 for cos (the double composition itself is no reference where
 * C atan x nears a multiple of pi and the value is tiny: sin(2 atan 1e12) = 2e-12 comes out of
 * sin(pi - 2e-12) with an absolute rounding of 1e-16). Odd/even symmetry exact; the general C and
 * |x| > 1e150 take the libm path and equal the double composition bit for bit. */
static void test_sin_c_atan_closed_form(void)
{
    const double Cs[] = {1.0, 1.5, 2.0};
    const double ref_err = LDBL_MANT_DIG >= 64 ? 2e-18 : 4e-16; /* long double = double on some platforms */
    double worst_s = 0.0, worst_c = 0.0;
    long n = 0;
    int ic, i;
    for (ic = 0; ic < 3; ++ic) {
        const double C = Cs[ic];
        for (i = -3000; i <= 3000; ++i) {
            /* x from 1e-12 to 1e12 on a log grid, both signs, and 0 */
            const double x = i == 0 ? 0.0 : (i > 0 ? 1.0 : -1.0) * pow(10.0, -12.0 + 24.0 * (abs(i) - 1) / 2999.0);
            double c, cm;
            const double sn = op_sin_c_atan(C, x, &c);
            const double snm = op_sin_c_atan(C, -x, &cm);
            const long double phi = (long double)C * atanl((long double)x);
            const double want_s = (double)sinl(phi), want_c = (double)cosl(phi);
            /* error in units of the allowed 3 ulp + reference error */
            const double es = fabs(sn - want_s) / (3.0 * DBL_EPSILON * fabs(want_s) + ref_err);
            /* cos only enters the Jacobian, and passes through 0 (C = 3/2 at x = sqrt 3, C = 2 at x = 1)
             * where (2 - s) and (1 - x^2) cancel: 4 ulp of 1, absolute */
            const double ec = fabs(c - want_c) / (4.0 * DBL_EPSILON + ref_err);
            if (!(snm == -sn && cm == c)) CHECK_MSG(0, C, x); /* odd sine, even cosine, bit for bit */
            if (op_sin_c_atan(C, x, NULL) != sn) CHECK_MSG(0, C, x);
            if (es > worst_s) worst_s = es;
            if (ec > worst_c) worst_c = ec;
            ++n;
        }
        CHECK_NEAR(op_sin_c_atan(C, 1.0, NULL), sin(C * OP_PI / 4.0), 4e-16); /* atan 1 = pi/4 */
    }
    printf("closed form vs long double over %ld points: worst sin %.2f, cos %.2f of the tolerance\n", n,
           worst_s, worst_c);
    CHECK(worst_s <= 1.0);
    CHECK(worst_c <= 1.0);
    /* a shape factor without a closed form, and a huge argument, are the libm composition itself */
    {
        double c;
        CHECK(op_sin_c_atan(1.9, 0.37, &c) == sin(1.9 * atan(0.37)) && c == cos(1.9 * atan(0.37)));
        CHECK(op_sin_c_atan(1.5, 1e200, &c) == sin(1.5 * atan(1e200)) && c == cos(1.5 * atan(1e200)));
    }
}

int main(void)
{
    test_sin_c_atan_closed_form();
    test_mu_formula();
    test_peak();
    test_mu_derivative();
    test_slip_eq8();
    test_slip_reverse();
    test_slip_grid();
    test_slip_derivative();
    OP_TEST_DONE();
}
