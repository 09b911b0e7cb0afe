/* Signals as knots (op_signal.h): evaluation at and between knots, jumps,
 * left limits, hold past the ends, cursors in both directions, refusals, and
 * the reference derived by exact integration against closed forms. */
#include "onepedal/op_signal.h"

#include <math.h>

#include "op_test.h"
#include "op_test_params.h"


/* 0 up to 1, ramp 0 -> 2 over [1, 3), jump to 5 at 3, hold 5 to 4, then 5 held */
static const op_real S1[] = {1.0, 3.0, 3.0, 4.0};
static const op_real Y1[] = {0.0, 2.0, 5.0, 5.0};

static op_real closed1(op_real s, int left)
{
    if (s < 1.0) return 0.0;
    if (s < 3.0 || (left && s == 3.0)) return s - 1.0;
    return 5.0;
}

static void test_eval(void)
{
    const op_signal g = op_test_signal(S1, Y1, 4, OP_BY_TIME);
    op_cursor c;
    int left, i;
    CHECK(op_signal_ok(&g));
    for (left = 0; left < 2; ++left) {
        op_cursor_reset(&c);
        /* forward over a fine grid that hits every knot exactly */
        for (i = -100; i <= 600; ++i) {
            const op_real s = 0.01 * (op_real)i;
            const op_real v = op_signal_eval(&g, &c, s, left);
            if (fabs(v - closed1(s, left)) > 1e-12) CHECK_MSG(0, s, v);
        }
        /* and backward (a car reversing over a position signal) */
        for (i = 600; i >= -100; --i) {
            const op_real s = 0.01 * (op_real)i;
            const op_real v = op_signal_eval(&g, &c, s, left);
            if (fabs(v - closed1(s, left)) > 1e-12) CHECK_MSG(0, s, v);
        }
    }
    /* at the jump: right value 5, left value 2 */
    op_cursor_reset(&c);
    CHECK_NEAR(op_signal_eval(&g, &c, 3.0, 0), 5.0, 0.0);
    CHECK_NEAR(op_signal_eval(&g, &c, 3.0, 1), 2.0, 0.0);
    /* slopes: 1 on the ramp, 0 elsewhere; left slope at 3 is the ramp's */
    CHECK_NEAR(op_signal_slope(&g, &c, 2.0, 0), 1.0, 1e-15);
    CHECK_NEAR(op_signal_slope(&g, &c, 3.0, 0), 0.0, 0.0);
    CHECK_NEAR(op_signal_slope(&g, &c, 3.0, 1), 1.0, 1e-15);
    CHECK_NEAR(op_signal_slope(&g, &c, 0.0, 0), 0.0, 0.0);
    CHECK_NEAR(op_signal_slope(&g, &c, 9.0, 0), 0.0, 0.0);
    /* random access far apart still finds the piece */
    CHECK_NEAR(op_signal_eval(&g, &c, 1e6, 0), 5.0, 0.0);
    CHECK_NEAR(op_signal_eval(&g, &c, 2.5, 0), 1.5, 1e-15);
    CHECK_NEAR(op_signal_eval(&g, &c, -1e6, 0), 0.0, 0.0);
    {
        /* a constant is one knot */
        const op_real z = 0.0, v = 7.25;
        const op_signal k = op_signal_const(&z, &v);
        CHECK(op_signal_ok(&k));
        CHECK_NEAR(op_signal_eval(&k, &c, -3.0, 0), 7.25, 0.0);
        CHECK_NEAR(op_signal_eval(&k, &c, 3.0, 1), 7.25, 0.0);
        CHECK_NEAR(op_signal_slope(&k, &c, 3.0, 1), 0.0, 0.0);
    }
}

static void test_refusals(void)
{
    static const op_real dec[] = {0.0, 2.0, 1.0}, three[] = {1.0, 1.0, 1.0}, y3[] = {0.0, 1.0, 2.0};
    static const op_real nan_y[] = {0.0, NAN}, inf_s[] = {0.0, INFINITY};
    op_signal g = op_test_signal(dec, y3, 3, OP_BY_TIME);
    op_reference r;
    CHECK(!op_signal_ok(&g));                  /* decreasing abscissa */
    g = op_test_signal(three, y3, 3, OP_BY_TIME);
    CHECK(!op_signal_ok(&g));                  /* a knot three times */
    g = op_test_signal(S1, nan_y, 2, OP_BY_TIME);
    CHECK(!op_signal_ok(&g));                  /* NaN value */
    g = op_test_signal(inf_s, y3, 2, OP_BY_TIME);
    CHECK(!op_signal_ok(&g));                  /* infinite knot */
    g = op_test_signal(S1, Y1, 0, OP_BY_TIME);
    CHECK(!op_signal_ok(&g));                  /* no knot */
    g = op_test_signal(S1, Y1, 4, 2);
    CHECK(!op_signal_ok(&g));                  /* unknown abscissa */
    g = op_test_signal(0, Y1, 4, OP_BY_TIME);
    CHECK(!op_signal_ok(&g));
    r.sig = op_test_signal(S1, Y1, 4, OP_BY_TIME);
    r.x0_m = 0.0;
    r.v0_mps = 0.0;
    r.kind = 3;
    CHECK(!op_reference_ok(&r));               /* unknown kind */
    r.kind = OP_REF_SPEED;
    CHECK(op_reference_ok(&r));
    r.sig.by = OP_BY_POSITION;
    CHECK(!op_reference_ok(&r));               /* a reference is in time */
}

/* acceleration 2 on [0.5, 2.5) then -1 on [2.5, 4.5) with a ramp 0 -> 3 over [6, 8),
 * knots deliberately between ticks and one before t = 0 */
static const op_real SA[] = {-1.0, 0.5, 0.5, 2.5, 2.5, 4.5, 4.5, 6.0, 8.0, 8.0};
static const op_real YA[] = {0.0, 0.0, 2.0, 2.0, -1.0, -1.0, 0.0, 0.0, 3.0, 0.0};

/* exact integrals of the profile above on [0, t] (v0 = 1.5, x0 = -4) */
static void closed_acc(op_real t, op_real *a, op_real *v, op_real *x)
{
    /* sum over pieces of the integrals, evaluated piece by piece in closed form */
    op_real vv = 1.5, xx = -4.0, tau = 0.0;
    const op_real ks[] = {0.5, 2.5, 4.5, 6.0, 8.0, 1e9};
    int i;
    *a = 0.0;
    for (i = 0; i < 6 && tau < t; ++i) {
        const op_real b = ks[i] < t ? ks[i] : t;
        const op_real h = b - tau;
        /* value and slope of the piece that starts at tau */
        op_real f0 = 0.0, k = 0.0;
        if (tau >= 0.5 && tau < 2.5) f0 = 2.0;
        else if (tau >= 2.5 && tau < 4.5) f0 = -1.0;
        else if (tau >= 6.0 && tau < 8.0) { k = 1.5; f0 = 1.5 * (tau - 6.0); }
        xx += vv * h + 0.5 * f0 * h * h + k * h * h * h / 6.0;
        vv += f0 * h + 0.5 * k * h * h;
        tau = b;
    }
    if (t >= 0.5 && t < 2.5) *a = 2.0;
    else if (t >= 2.5 && t < 4.5) *a = -1.0;
    else if (t >= 6.0 && t < 8.0) *a = 1.5 * (t - 6.0);
    *v = vv;
    *x = xx;
}

static void test_reference_acceleration(void)
{
    op_reference r;
    op_ref_state st;
    int32_t k;
    const op_real dt = 0.003; /* knots fall between ticks */
    const int32_t n = 3500;
    r.kind = OP_REF_ACCELERATION;
    r.sig = op_test_signal(SA, YA, 10, OP_BY_TIME);
    r.x0_m = -4.0;
    r.v0_mps = 1.5;
    CHECK(op_reference_ok(&r));
    op_ref_reset(&r, &st);
    for (k = 0; k <= n; ++k) {
        const op_real t = (op_real)k * dt;
        op_real x, v, a, xe, ve, ae;
        op_ref_eval(&r, &st, t, (op_real)(k + 1) * dt, k == n, k + 1 == n, &x, &v, &a);
        closed_acc(t, &ae, &ve, &xe);
        if (fabs(a - ae) > 1e-12 || fabs(v - ve) > 1e-11 || fabs(x - xe) > 1e-10) {
            CHECK_MSG(0, t, x - xe);
            break;
        }
    }
}

static void test_reference_speed_and_position(void)
{
    /* speed: 10 m/s, ramp to 20 over [2, 4), hold; last tick exactly at a jump down */
    static const op_real s[] = {2.0, 4.0, 5.0, 5.0};
    static const op_real y[] = {10.0, 20.0, 20.0, 0.0};
    op_reference r;
    op_ref_state st;
    int32_t k;
    const op_real dt = 0.01;
    const int32_t n = 500; /* t_end = 5 s: the hold ends exactly there */
    r.kind = OP_REF_SPEED;
    r.sig = op_test_signal(s, y, 4, OP_BY_TIME);
    r.x0_m = 100.0;
    r.v0_mps = 0.0;
    op_ref_reset(&r, &st);
    for (k = 0; k <= n; ++k) {
        const op_real t = (op_real)k * dt;
        op_real x, v, a, xe, ve, ae;
        op_ref_eval(&r, &st, t, (op_real)(k + 1) * dt, k == n, k + 1 == n, &x, &v, &a);
        if (t < 2.0) { ve = 10.0; ae = 0.0; xe = 100.0 + 10.0 * t; }
        else if (t < 4.0) { ve = 10.0 + 5.0 * (t - 2.0); ae = 5.0; xe = 120.0 + 10.0 * (t - 2.0) + 2.5 * (t - 2.0) * (t - 2.0); }
        else { ve = 20.0; ae = 0.0; xe = 150.0 + 20.0 * (t - 4.0); }
        if (fabs(v - ve) > 1e-11 || fabs(a - ae) > 1e-11 || fabs(x - xe) > 1e-9) {
            CHECK_MSG(0, t, x - xe);
            break;
        }
    }
    /* position: 0 -> 30 over [0, 3), 30 -> 30 hold after; v is the slope, a the step of v within a tick */
    {
        static const op_real ps[] = {0.0, 3.0};
        static const op_real py[] = {0.0, 30.0};
        op_real x, v, a, sum_a = 0.0;
        r.kind = OP_REF_POSITION;
        r.sig = op_test_signal(ps, py, 2, OP_BY_TIME);
        op_ref_reset(&r, &st);
        for (k = 0; k <= 400; ++k) {
            const op_real t = (op_real)k * dt;
            op_ref_eval(&r, &st, t, (op_real)(k + 1) * dt, k == 400, k + 1 == 400, &x, &v, &a);
            CHECK_NEAR(x, t < 3.0 ? 10.0 * t : 30.0, 1e-12);
            CHECK_NEAR(v, t < 3.0 ? 10.0 : 0.0, 1e-12);
            sum_a += a * dt;
        }
        CHECK_NEAR(sum_a, -10.0, 1e-9); /* the slope's change, once */
    }
}

/* The flat-piece hold of a cursor (op_cursor lo/hi/y) returns exactly what a fresh search returns:
 * steps (repeated knots), plateaus, ramps, both ends, s moving forward, backward (a position signal
 * when the car reverses) and jumping, right values and left limits interleaved. */
static void test_hold_equals_search(void)
{
    static const op_real s[] = {0.0, 1.0, 1.0, 2.0, 3.0, 3.0, 4.0, 6.0, 6.0, 7.0};
    static const op_real y[] = {1.0, 1.0, 2.0, 2.0, 2.0, -1.0, 0.5, 0.5, 0.5, 3.0};
    const op_signal sg = op_test_signal(s, y, 10, OP_BY_POSITION);
    op_cursor c;
    unsigned long long st = 7;
    int k, held = 0;
    op_cursor_reset(&c);
    for (k = 0; k < 20000; ++k) {
        op_cursor fresh;
        const int mode = (k / 1000) % 3; /* runs of 1000 evaluations of each kind */
        /* a walk forward, a walk back, and random jumps over [-1, 8] */
        const op_real x = mode == 0 ? -1.0 + 9.0 * (k % 997) / 996.0
                        : mode == 1 ? 8.0 - 9.0 * (k % 991) / 990.0 : -1.0 + 9.0 * op_test_rand(&st);
        const int32_t left = (k % 7) == 0;
        const op_real lo = c.lo, hi = c.hi;
        const op_real got = op_signal_eval(&sg, &c, x, left);
        op_real want;
        op_cursor_reset(&fresh);
        want = op_signal_eval(&sg, &fresh, x, left);
        held += !left && x >= lo && x < hi;
        if (got != want) { CHECK_MSG(got == want, x, got); break; }
        /* the knots themselves, where steps make the right value differ from the left limit */
        if (k < 10) {
            op_cursor_reset(&fresh);
            CHECK(op_signal_eval(&sg, &c, s[k], 0) == op_signal_eval(&sg, &fresh, s[k], 0));
            op_cursor_reset(&fresh);
            CHECK(op_signal_eval(&sg, &c, s[k], 1) == op_signal_eval(&sg, &fresh, s[k], 1));
        }
    }
    printf("hold used on %d of 20000 evaluations\n", held);
    CHECK(held > 5000); /* the hold was exercised */
    /* at a step: the right value jumps, the left limit does not */
    op_cursor_reset(&c);
    CHECK(op_signal_eval(&sg, &c, 0.5, 0) == 1.0);
    CHECK(op_signal_eval(&sg, &c, 1.0, 0) == 2.0);
    CHECK(op_signal_eval(&sg, &c, 1.0, 1) == 1.0);
    CHECK(op_signal_eval(&sg, &c, 2.5, 0) == 2.0);
    CHECK(op_signal_eval(&sg, &c, 3.0, 0) == -1.0);
}

int main(void)
{
    test_hold_equals_search();
    test_eval();
    test_refusals();
    test_reference_acceleration();
    test_reference_speed_and_position();
    OP_TEST_DONE();
}
