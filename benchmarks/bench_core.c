/* Single-run benchmark of the C core: the paper speed maneuver (Fig. 8),
 * 120 s, 10 ms controller step, metrics only. Prints ms per run.
 *
 * The maneuver is given to the core as knots (op_signal.h), as the built-in
 * scenarios are: the reference is the paper's acceleration profile (steps for
 * paper-speed, ramps for paper-position), integrated exactly by the core; grade
 * and aero factor are steps; wind 0 and friction scale 1 are constants.
 *
 * Or the knots are read from a file (argv[6]) that benchmarks/run.py writes from
 * onepedal.scenario.compile_scenario, so that the C core alone sees exactly the
 * inputs of onepedal.simulate. The file is raw little-endian doubles:
 *   header (19): version (= 2), n_steps, dt_s, v_max_mps, ref_kind, ref_x0_m,
 *                ref_v0_mps, grade_offset_rad, initial x [m], initial v [m/s],
 *                knot counts n of ref, grade, wind, aero, mu (5),
 *                by of grade, wind, aero, mu (4; 0 time, 1 position);
 *   then for each signal in that order (ref, grade, wind, aero, mu): s[n], y[n].
 *
 * usage: bench_core [mode [kind [substeps [reps [tol [profiles.bin]]]]]]
 *   mode 0: paper-speed (speed mode), 1: paper-position (position mode) */
#if !defined(_POSIX_C_SOURCE) && !defined(_XOPEN_SOURCE)
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#endif
#include "onepedal/op_sim.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define NSTEP 12000
#define FILE_VERSION 2
#define N_HEADER 19

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* The paper maneuvers as knots (a repeated knot is a step). */
/* paper-speed: a_ref +2.5 m/s^2 over 20-30 s, -1.5 m/s^2 over 100-110 s */
static const double SPD_REF_S[] = {20, 20, 30, 30, 100, 100, 110, 110};
static const double SPD_REF_Y[] = {0, 2.5, 2.5, 0, 0, -1.5, -1.5, 0};
static const double SPD_GRADE_S[] = {50, 50, 60, 60};     /* 11 deg */
static const double SPD_AERO_S[] = {70, 70, 80, 80};      /* x 1.3 */
/* paper-position: a_ref ramps 0 -> 2 m/s^2 over 10-30 s, 0 -> -1.5 m/s^2 over 80-100 s */
static const double POS_REF_S[] = {10, 30, 30, 80, 100, 100};
static const double POS_REF_Y[] = {0, 2, 0, 0, -1.5, 0};
static const double POS_GRADE_S[] = {35, 35, 45, 45};     /* 13 deg */
static const double POS_AERO_S[] = {55, 55, 65, 65};      /* x 1.3 */
static const double AERO_Y[] = {1.0, 1.3, 1.3, 1.0};
static const double ZERO = 0.0, ONE = 1.0;

static op_signal sig(const double *s, const double *y, int32_t n)
{
    op_signal g;
    g.s = s; g.y = y; g.n = n; g.by = OP_BY_TIME;
    return g;
}

/* Read the knots of a profile file; returns 0 on success. The buffer is owned by the caller. */
static int read_profiles(const char *path, op_sim_config *cfg, op_profiles *pr, double y0[OP_NX], double **owned)
{
    FILE *fp = fopen(path, "rb");
    double h[N_HEADER];
    int32_t n[5], i;
    size_t total = 0, off = 0;
    double *buf;
    op_signal *sigs[5];
    if (!fp || fread(h, sizeof(double), N_HEADER, fp) != N_HEADER) {
        fprintf(stderr, "cannot read the header of %s\n", path);
        if (fp) fclose(fp);
        return 2;
    }
    if ((int)h[0] != FILE_VERSION) {
        fprintf(stderr, "%s: format version %g, expected %d (knots)\n", path, h[0], FILE_VERSION);
        fclose(fp);
        return 2;
    }
    for (i = 0; i < 5; ++i) {
        n[i] = (int32_t)h[10 + i];
        if (n[i] < 1) { fprintf(stderr, "%s: signal %d has %d knots\n", path, (int)i, (int)n[i]); fclose(fp); return 2; }
        total += 2 * (size_t)n[i];
    }
    buf = (double *)malloc(sizeof(double) * total);
    if (!buf || fread(buf, sizeof(double), total, fp) != total) {
        fprintf(stderr, "short file %s\n", path);
        fclose(fp);
        free(buf);
        return 2;
    }
    fclose(fp);
    cfg->n_steps = (int32_t)h[1];
    cfg->dt_s = h[2];
    cfg->v_max_mps = h[3];
    memset(pr, 0, sizeof *pr);
    pr->ref.kind = (int32_t)h[4];
    pr->ref.x0_m = h[5];
    pr->ref.v0_mps = h[6];
    pr->grade_offset_rad = h[7];
    y0[0] = h[8];
    y0[1] = h[9];
    sigs[0] = &pr->ref.sig; sigs[1] = &pr->grade_rad; sigs[2] = &pr->wind_mps;
    sigs[3] = &pr->aero_factor; sigs[4] = &pr->mu_scale;
    for (i = 0; i < 5; ++i) {
        *sigs[i] = sig(buf + off, buf + off + n[i], n[i]);
        sigs[i]->by = i == 0 ? OP_BY_TIME : (int32_t)h[15 + i - 1];
        off += 2 * (size_t)n[i];
    }
    *owned = buf;
    return 0;
}

int main(int argc, char **argv)
{
    const int mode = argc > 1 ? atoi(argv[1]) : 0;
    const int kind = argc > 2 ? atoi(argv[2]) : 0;
    const int sub = argc > 3 ? atoi(argv[3]) : 1;
    const int reps = argc > 4 ? atoi(argv[4]) : 200;
    const double dt = 0.01, v0 = 10.0;
    const double grade_deg = mode == 0 ? 11.0 : 13.0;
    double grade_y[4];
    op_vehicle_params vp = {1346, 1.56, 1.04, 0.5, 1.39, 0.335, 2.0, 1.225, 9.81, 0.282, 3.264,
                            0.015, 0.1, 0.1, 1e-3, 25, 1.5, 0.5, 25, 1.5, 0.5};
    op_powertrain_params pt = {30.0, 1.0};
    op_loop loop;
    op_sim_config cfg = {dt, NSTEP, sub, argc > 5 ? atof(argv[5]) : 1e-4, getenv("OP_JAC_EVERY") ? atoi(getenv("OP_JAC_EVERY")) : 4, 0, 1, 200.0, 0.45};
    op_profiles pr;
    op_sim_result res;
    double y0[OP_NX] = {0, v0, 0, 0, 0, 0};
    double *owned = NULL;
    int i;
    /* the loop by name, as any caller builds it (op_loop.h) */
    op_loop_init(&loop);
    if (op_loop_set_stage(&loop, OP_ROLE_SENSOR, "ideal") || op_loop_set_stage(&loop, OP_ROLE_ESTIMATOR, "ideal") ||
        op_loop_set_stage(&loop, OP_ROLE_CONTROLLER, kind == 0 ? "fcts" : "fc") ||
        op_loop_set_stage(&loop, OP_ROLE_ACTUATOR, "torque-limit") || op_loop_set_stage(&loop, OP_ROLE_DRIVER, "reference"))
        return 2;
    {
        const char *names[] = {"mode", "fz_source", "mu_usable", "r_ratio", "K_mps2", "K1_mps2", "K2_mps2", "e_scale",
                               "edot_scale_mps", "m_kg", "r_w_m", "J_w_kgm2", "f_roll", "v_roll_eps_mps", "g_mps2",
                               "lf_m", "lr_m", "h_cg_m", "mu_source", "mu_margin", "slip_feedback", "slip_start",
                               "release_slip", "slip_lead_s", "slip_recovery_s", "B_model", "C_model", "v_slip_eps_mps",
                               "mu_conf_min", "mu_fallback", "slip_rate_tau_s", "friction_limit", "lateral"};
        const double vals[] = {mode, OP_FZ_IDEAL, 0.45, 2.0, 3.0, 1.0, 3.0, 1.0, 1.0, vp.m_kg, vp.r_w_m, vp.J_w_kgm2,
                               vp.f_roll, vp.v_roll_eps_mps, vp.g_mps2, vp.lf_m, vp.lr_m, vp.h_cg_m,
                               0.0, 0.9, 0.0, 0.6, 0.08, 0.067, 1.0, vp.B_f, vp.C_f, vp.v_slip_eps_mps,
                               0.3, 0.1, 0.05, 0.0, 1.0};
        for (i = 0; i < (int)(sizeof vals / sizeof vals[0]); ++i) {
            /* each controller takes the fields it has (fcts: mu_usable, r; fc: the K's) */
            if (op_stage_field(loop.stage[OP_ROLE_CONTROLLER], names[i]) &&
                op_loop_set(&loop, OP_ROLE_CONTROLLER, names[i], vals[i]))
                return 2;
        }
        if (op_loop_set(&loop, OP_ROLE_ACTUATOR, "T_max_Nm", 2500.0) ||
            op_loop_set(&loop, OP_ROLE_ACTUATOR, "T_min_Nm", -2000.0) ||
            op_loop_set(&loop, OP_ROLE_ACTUATOR, "omega_max_radps", 200.0) || op_loop_set(&loop, OP_ROLE_ACTUATOR, "rear_scale", 1.0) ||
            /* the reference driver as a scenario's defaults leave it: the curve-speed limit off */
            op_loop_set(&loop, OP_ROLE_DRIVER, "a_dec_mps2", 2.0) || op_loop_set(&loop, OP_ROLE_DRIVER, "mu_usable", 0.45) ||
            op_loop_set(&loop, OP_ROLE_DRIVER, "g_mps2", vp.g_mps2) || op_loop_set(&loop, OP_ROLE_DRIVER, "mode", mode) ||
            op_loop_check(&loop)) {
            int32_t role = -1;
            const char *why = 0;
            (void)op_loop_check_why(&loop, &role, &why);
            fprintf(stderr, "the loop is refused: role %d: %s\n", (int)role, why ? why : "(a field out of range)");
            return 2;
        }
    }
    /* the paper maneuver as knots: acceleration reference from v0 at x = 0 */
    grade_y[0] = grade_y[3] = 0.0;
    grade_y[1] = grade_y[2] = grade_deg * (OP_PI / 180.0); /* as math.radians */
    memset(&pr, 0, sizeof pr);
    pr.ref.kind = OP_REF_ACCELERATION;
    pr.ref.x0_m = 0.0;
    pr.ref.v0_mps = v0;
    if (mode == 0) {
        pr.ref.sig = sig(SPD_REF_S, SPD_REF_Y, 8);
        pr.grade_rad = sig(SPD_GRADE_S, grade_y, 4);
        pr.aero_factor = sig(SPD_AERO_S, AERO_Y, 4);
    } else {
        pr.ref.sig = sig(POS_REF_S, POS_REF_Y, 6);
        pr.grade_rad = sig(POS_GRADE_S, grade_y, 4);
        pr.aero_factor = sig(POS_AERO_S, AERO_Y, 4);
    }
    pr.wind_mps = op_signal_const(&ZERO, &ZERO);
    pr.mu_scale = op_signal_const(&ZERO, &ONE);
    pr.grade_offset_rad = 0.0;
    if (argc > 6) {
        /* exact knots of the Python side */
        int rc = read_profiles(argv[6], &cfg, &pr, y0, &owned);
        if (rc) return rc;
    }
    {
        double t0 = now_s(), best = 1e9, *ts = (double *)malloc(sizeof(double) * (size_t)(reps > 0 ? reps : 1));
        int r, a_, b_;
        for (r = 0; r < reps; ++r) {
            double a = now_s();
            op_sim_run(&vp, &pt, &loop, &cfg, &pr, y0, NULL, 0, &res);
            a = now_s() - a;
            ts[r] = a;
            if (a < best) best = a;
        }
        /* median by insertion sort (reps is small) */
        for (a_ = 1; a_ < reps; ++a_)
            for (b_ = a_; b_ > 0 && ts[b_ - 1] > ts[b_]; --b_) { double q = ts[b_]; ts[b_] = ts[b_ - 1]; ts[b_ - 1] = q; }
        printf("status %d  mean %.3f ms  best %.3f ms  median %.3f ms per run\n", res.status,
               1e3 * (now_s() - t0) / reps, 1e3 * best, reps > 0 ? 1e3 * ts[reps / 2] : 0.0);
        free(ts);
    }
    for (i = 0; i < OP_N_METRICS; ++i) printf("%-26s %.17g\n", op_metric_name(i), res.metrics[i]);
    free(owned);
    return 0;
}
