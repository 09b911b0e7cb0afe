/* Minimal assertion helpers for the C unit tests of the onepedal core.
 *
 * Every check counts a failure and prints file:line with the values involved;
 * OP_TEST_DONE() returns non-zero from main when any check failed. Checks
 * inside loops print at most OP_TEST_MAX_PRINT failures per binary, but every
 * failure is counted. Header-only, C99, no globals outside this translation
 * unit (each test binary is one .c file). A format may use fewer than the three
 * values passed (C99 7.19.6.1: excess arguments are evaluated and ignored). */
#ifndef ONEPEDAL_OP_TEST_H
#define ONEPEDAL_OP_TEST_H

#include <math.h>
#include <stdio.h>

#define OP_TEST_PI 3.14159265358979323846
#define OP_TEST_MAX_PRINT 25

static long op_test_checks = 0;
static long op_test_failures = 0;

static inline int op_test_report(int ok, const char *file, int line, const char *expr, const char *fmt_vals,
                          double a, double b, double tol)
{
    ++op_test_checks;
    if (ok) return 1;
    ++op_test_failures;
    if (op_test_failures <= OP_TEST_MAX_PRINT) {
        fprintf(stderr, "%s:%d: FAIL %s", file, line, expr);
        if (fmt_vals) fprintf(stderr, fmt_vals, a, b, tol);
        fputc('\n', stderr);
    } else if (op_test_failures == OP_TEST_MAX_PRINT + 1) {
        fprintf(stderr, "... further failures counted but not printed\n");
    }
    return 0;
}

/* true when a and b agree within abs_tol + rel_tol*max(|a|,|b|) (NaN never agrees) */
static inline int op_test_close(double a, double b, double rel_tol, double abs_tol)
{
    const double m = fabs(a) > fabs(b) ? fabs(a) : fabs(b);
    return fabs(a - b) <= abs_tol + rel_tol * m;
}

/* Every macro argument is evaluated exactly once (the values are passed to a
 * function), so a check may wrap a call with side effects. */
enum { OP_T_NEAR, OP_T_REL, OP_T_LE };
static inline int op_test_cmp(int kind, double a, double b, double tol, const char *file, int line,
                              const char *expr)
{
    int ok;
    const char *fmt;
    switch (kind) {
    case OP_T_NEAR:
        ok = fabs(a - b) <= tol;
        fmt = "  [got %.17g expected %.17g abs tol %g]";
        break;
    case OP_T_REL:
        ok = op_test_close(a, b, tol, 1e-300);
        fmt = "  [got %.17g expected %.17g rel tol %g]";
        break;
    default:
        ok = a <= b + tol;
        fmt = "  [lhs %.17g rhs %.17g tol %g]";
        break;
    }
    return op_test_report(ok, file, line, expr, fmt, a, b, tol);
}

/** Plain condition. */
#define CHECK(cond) op_test_report(!!(cond), __FILE__, __LINE__, #cond, NULL, 0.0, 0.0, 0.0)

/** Condition with two values printed on failure (the values are evaluated
 *  once, besides the condition). */
#define CHECK_MSG(cond, a, b)                                                                  \
    op_test_report(!!(cond), __FILE__, __LINE__, #cond, "  [a=%.17g b=%.17g]", (double)(a),   \
                   (double)(b), 0.0)

/** |a - b| <= tol. */
#define CHECK_NEAR(a, b, tol)                                                                  \
    op_test_cmp(OP_T_NEAR, (double)(a), (double)(b), (double)(tol), __FILE__, __LINE__, #a " ~= " #b)

/** a and b agree to a relative tolerance (plus a tiny absolute floor). */
#define CHECK_REL(a, b, rtol)                                                                  \
    op_test_cmp(OP_T_REL, (double)(a), (double)(b), (double)(rtol), __FILE__, __LINE__, #a " ~= " #b)

/** a <= b + tol. */
#define CHECK_LE(a, b, tol)                                                                    \
    op_test_cmp(OP_T_LE, (double)(a), (double)(b), (double)(tol), __FILE__, __LINE__, #a " <= " #b)

static inline int op_test_finite(double a, const char *file, int line, const char *expr)
{
    return op_test_report(isfinite(a) != 0, file, line, expr, "  [value %.17g]", a, 0.0, 0.0);
}
/** Value is finite. */
#define CHECK_FINITE(a) op_test_finite((double)(a), __FILE__, __LINE__, "isfinite(" #a ")")

static inline int op_test_eq_int(long a, long b, const char *file, int line, const char *expr)
{
    return op_test_report(a == b, file, line, expr, "  [got %.0f expected %.0f]", (double)a, (double)b, 0.0);
}
/** Integer equality. */
#define CHECK_EQ_INT(a, b) op_test_eq_int((long)(a), (long)(b), __FILE__, __LINE__, #a " == " #b)

#define OP_TEST_DONE()                                                                         \
    do {                                                                                       \
        printf("%s: %ld checks, %ld failures\n", __FILE__, op_test_checks, op_test_failures); \
        return op_test_failures ? 1 : 0;                                                       \
    } while (0)

#endif
