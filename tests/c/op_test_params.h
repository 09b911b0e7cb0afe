/* Table 1 parameter sets shared by the plant, integrator and runner tests
 * (same values as benchmarks/bench_core.c). */
#ifndef ONEPEDAL_OP_TEST_PARAMS_H
#define ONEPEDAL_OP_TEST_PARAMS_H

#include <math.h>
#include <string.h>

#include "onepedal/op_sim.h"

static inline op_vehicle_params op_test_vehicle(void)
{
    op_vehicle_params vp;
    memset(&vp, 0, sizeof vp);
    vp.m_kg = 1346.0;
    vp.lf_m = 1.56;
    vp.lr_m = 1.04;
    vp.h_cg_m = 0.5;
    vp.h_a_m = 1.39;
    vp.cd = 0.335;
    vp.area_m2 = 2.0;
    vp.rho_kgpm3 = 1.225;
    vp.g_mps2 = 9.81;
    vp.r_w_m = 0.282;
    vp.J_w_kgm2 = 3.264;
    vp.f_roll = 0.015;
    vp.v_roll_eps_mps = 0.1;
    vp.v_slip_eps_mps = 0.1;
    vp.v_brake_eps_mps = 1e-3;
    vp.B_f = 25.0;
    vp.C_f = 1.5;
    vp.D_f = 0.5;
    vp.B_r = 25.0;
    vp.C_r = 1.5;
    vp.D_r = 0.5;
    return vp;
}

static inline op_powertrain_params op_test_powertrain(void)
{
    op_powertrain_params pt;
    pt.omega_n_radps = 30.0;
    pt.zeta = 1.0;
    pt.layout = OP_LAYOUT_FWD;
    return pt;
}

/* The paper's torque limits (actuator stage `torque-limit`). */
static inline op_torque_limit_params op_test_torque_limit(void)
{
    op_torque_limit_params p;
    p.T_max_Nm = 2500.0;
    p.T_min_Nm = -2000.0;
    p.omega_max_radps = 200.0;
    p.layout = 0; /* fwd, the paper's */
    p.rear_scale = 1.0;
    return p;
}

static inline op_env op_test_env(double grade_rad, double wind_mps)
{
    op_env env;
    env.grade_rad = grade_rad;
    env.v_wind_mps = wind_mps;
    env.aero_factor = 1.0;
    env.mu_scale = 1.0;
    env.sin_grade = 0.0;
    env.cos_grade = 1.0;
    env.T_brake_f_Nm = 0.0;
    env.T_brake_r_Nm = 0.0;
    env.T_req2_Nm = 0.0;
    env.kappa_1pm = 0.0;
    op_env_update(&env);
    return env;
}

/* The reference driver as a scenario's defaults leave it: the reference passed on, the curve-speed limit off. */
static inline op_reference_driver_params op_test_reference_driver(void)
{
    op_reference_driver_params d;
    d.curve_speed = 0;
    d.a_dec_mps2 = 2.0;
    d.mu_usable = 0.45;
    d.g_mps2 = 9.81;
    d.mode = 0;
    return d;
}

/* Set a field of the loop; a failure (unknown field, out of range) is returned to the caller's CHECK. */
static inline int op_test_set(op_loop *L, int32_t role, const char *field, double v)
{
    return op_loop_set(L, role, field, v) == OP_OK;
}

/* The paper's loop built by name through the registry (op_loop.h): ideal sensor and estimator,
 * the named controller ("fcts" or "fc") with the nominal model equal to the plant, speed mode,
 * the torque-limit actuator. Returns 0 if any stage or field was refused. */
static inline int op_test_loop(op_loop *L, const op_vehicle_params *vp, const char *controller)
{
    const char *names[] = {"mode", "fz_source", "mu_usable", "r_ratio", "K_mps2", "K1_mps2", "K2_mps2",
                           "e_scale", "edot_scale_mps", "m_kg", "r_w_m", "J_w_kgm2", "f_roll",
                           "v_roll_eps_mps", "g_mps2", "lf_m", "lr_m", "h_cg_m",
                           "mu_source", "mu_margin", "mu_conf_min", "mu_fallback", "slip_feedback", "slip_start", "release_slip", "slip_lead_s",
                           "slip_rate_tau_s", "slip_recovery_s", "B_model", "C_model", "v_slip_eps_mps", "friction_limit",
                           "lateral", "Kp_ps", "Ki_ps2", "Tt_s", "Kx_ps", "slip_target", "Kp_slip_Nm",
                           "Ki_slip_Nmps", "lead_s", "tc_slip_rate_tau_s", "tc_v_slip_eps_mps"};
    const double vals[] = {OP_MODE_SPEED, OP_FZ_IDEAL, 0.45, 2.0, 3.0, 1.0, 3.0, 1.0, 1.0, vp->m_kg, vp->r_w_m,
                           vp->J_w_kgm2, vp->f_roll, vp->v_roll_eps_mps, vp->g_mps2, vp->lf_m, vp->lr_m, vp->h_cg_m,
                           0.0, 0.9, 0.3, 0.1, 0.0, 0.6, 0.08, 0.067, 0.05, 1.0, vp->B_f, vp->C_f, vp->v_slip_eps_mps, 0.0,
                           1.0, 10.0, 1.0, 0.5, 3.0, 0.04, 1e4, 1e5, 0.067, 0.05, vp->v_slip_eps_mps};
    const op_torque_limit_params tl = op_test_torque_limit();
    size_t i;
    int n_set = 0;
    op_loop_init(L);
    if (op_loop_set_stage(L, OP_ROLE_SENSOR, "ideal") || op_loop_set_stage(L, OP_ROLE_ESTIMATOR, "ideal") ||
        op_loop_set_stage(L, OP_ROLE_CONTROLLER, controller) || op_loop_set_stage(L, OP_ROLE_ACTUATOR, "torque-limit") ||
        op_loop_set_stage(L, OP_ROLE_DRIVER, "reference"))
        return 0;
    for (i = 0; i < sizeof vals / sizeof vals[0]; ++i) {
        if (!op_stage_field(L->stage[OP_ROLE_CONTROLLER], names[i])) continue; /* the other law's gains */
        if (!op_test_set(L, OP_ROLE_CONTROLLER, names[i], vals[i])) return 0;
        ++n_set;
    }
    if (n_set != L->stage[OP_ROLE_CONTROLLER]->n_fields) return 0; /* every field of the table was given */
    L->params[OP_ROLE_ACTUATOR].op_torque_limit = tl;
    L->params[OP_ROLE_DRIVER].op_reference_driver = op_test_reference_driver();
    return op_loop_check(L) == OP_OK;
}

/* Wheel circumferential speed that gives slip s at vehicle speed v > 0 for the
 * regularised slip of op_tire_slip: exact for s <= 0 (vehicle faster), and for
 * s > 0 the root of (vrw - v) = s sqrt(vrw^2 + eps^2), s in (0, 1). */
static inline double op_test_vrw_for_slip(double v, double s, double eps)
{
    if (s <= 0.0) return v + s * sqrt(v * v + eps * eps);
    {
        /* (1 - s^2) vrw^2 - 2 v vrw + v^2 - s^2 eps^2 = 0, larger root */
        const double a = 1.0 - s * s, b = -2.0 * v, c = v * v - s * s * eps * eps;
        return (-b + sqrt(b * b - 4.0 * a * c)) / (2.0 * a);
    }
}

/* Deterministic uniform numbers in [0, 1) (64-bit LCG, Knuth MMIX). */
static inline double op_test_rand(unsigned long long *st)
{
    *st = *st * 6364136223846793005ULL + 1442695040888963407ULL;
    return (double)(*st >> 11) * (1.0 / 9007199254740992.0);
}

/* A signal of knots (op_signal.h) over caller-owned arrays. */
static inline op_signal op_test_signal(const op_real *s, const op_real *y, int32_t n, int32_t by)
{
    op_signal g;
    g.s = s;
    g.y = y;
    g.n = n;
    g.by = by;
    return g;
}

#endif
