/* The loop's stages: FCTS speed (Eq. 29, stable sign, docs/paper-notes.md 1) and position (Eq. 38)
 * laws, FC baseline (Eqs 12, 31), wheel inverse dynamics (Eq. 3), one
 * controller tick of each controller stage, the torque-limit actuator, the ideal
 * sensor and estimator, and the registry. Linked against onepedal_ctrl ONLY: it
 * includes nothing but op_loop.h, so a successful link proves the ECU part (every
 * stage and the registry) builds without the plant, the tire model or the runner. */
#include "onepedal/op_loop.h"

#include <string.h>

#include "op_test.h"

static double sgn(double a) { return (a > 0.0) - (a < 0.0); }

static op_ctrl_model table1_model(void)
{
    op_ctrl_model p;
    memset(&p, 0, sizeof p);
    p.fz_source = OP_FZ_IDEAL;
    p.m_kg = 1346.0;
    p.r_w_m = 0.282;
    p.J_w_kgm2 = 3.264;
    p.f_roll = 0.015;
    p.v_roll_eps_mps = 0.1;
    p.g_mps2 = 9.81;
    p.lf_m = 1.56;
    p.lr_m = 1.04;
    p.h_cg_m = 0.5;
    return p;
}

static op_fcts_params table1_fcts(void)
{
    op_fcts_params p;
    memset(&p, 0, sizeof p);
    p.model = table1_model();
    p.mode = OP_MODE_SPEED;
    p.cap.mu_usable = 0.45;
    p.r_ratio = 2.0;
    p.e_scale = 1.0;
    p.edot_scale_mps = 1.0;
    p.cap.mu_margin = 0.9;
    p.cap.mu_conf_min = 0.3;
    p.cap.mu_fallback = 0.1;
    p.cap.slip_start = 0.6;
    p.cap.release_slip = 0.08;
    p.cap.slip_lead_s = 0.067;
    p.cap.slip_rate_tau_s = 0.05;
    p.cap.slip_recovery_s = 1.0;
    p.cap.B_model = 25.0;
    p.cap.C_model = 1.5;
    p.cap.v_slip_eps_mps = 0.1;
    return p;
}

static op_fc_params table1_fc(void)
{
    op_fc_params p;
    memset(&p, 0, sizeof p);
    p.model = table1_model();
    p.mode = OP_MODE_SPEED;
    p.K_mps2 = 3.0;
    p.K1_mps2 = 1.0;
    p.K2_mps2 = 3.0;
    p.e_scale = 1.0;
    p.edot_scale_mps = 1.0;
    return p;
}

static void test_fcts_speed(void)
{
    const double Fmaxs[] = {0.0, 1.0, 2376.0, 5000.0};
    int im, iF, ie;
    long inside = 0, outside = 0;
    for (im = 0; im < 4; ++im) {
        const double Fmax = Fmaxs[im];
        for (iF = -400; iF <= 400; ++iF) {
            /* F over [-2 Fmax, 2 Fmax] (plus a fixed range when Fmax = 0) */
            const double F = (Fmax > 0.0 ? 2.0 * Fmax : 10.0) * iF / 400.0;
            for (ie = -500; ie <= 500; ++ie) {
                const double e = 0.1 * ie; /* [-50, 50] */
                double gain = -1.0;
                int32_t sat = -1;
                const double Fx = op_fcts_speed_force(F, Fmax, e, &gain, &sat);
                /* friction bound (Eq. 18): |F_xf| <= F_max */
                if (!(fabs(Fx) <= Fmax + 1e-9)) CHECK_MSG(fabs(Fx) <= Fmax + 1e-9, F, e);
                if (fabs(F) > Fmax) {
                    ++outside;
                    if (!(Fx == Fmax * sgn(F) && sat == 1 && gain == 0.0)) CHECK_MSG(0, F, e);
                } else {
                    ++inside;
                    /* gain at the corner of the triangle (Fig. 4): mK = F_max - |F| */
                    if (!(gain == Fmax - fabs(F) && sat == 0)) CHECK_MSG(0, F, e);
                    if (!op_test_close(Fx, F - (Fmax - fabs(F)) * tanh(e), 1e-12, 1e-9)) CHECK_MSG(0, F, e);
                    /* stabilising sign (docs/paper-notes.md 1): too fast -> less force, too slow -> more */
                    if (e > 0.0 && !(Fx <= F)) CHECK_MSG(Fx <= F, F, e);
                    if (e < 0.0 && !(Fx >= F)) CHECK_MSG(Fx >= F, F, e);
                    if (e == 0.0 && !(Fx == F)) CHECK_MSG(Fx == F, F, e);
                    /* strict where the law has authority left */
                    if (fabs(F) < Fmax && fabs(e) >= 0.1 && !((F - Fx) * e > 0.0)) CHECK_MSG(0, F, e);
                }
            }
        }
    }
    CHECK(inside > 100000 && outside > 100000);
    /* optional outputs may be NULL */
    CHECK(op_fcts_speed_force(100.0, 1000.0, 0.5, NULL, NULL) == 100.0 - 900.0 * tanh(0.5));
    CHECK(op_fcts_speed_force(-3000.0, 1000.0, 0.5, NULL, NULL) == -1000.0);
    /* the bound is reached exactly at the corner: F = 0, e -> +-inf */
    CHECK_NEAR(op_fcts_speed_force(0.0, 1000.0, 50.0, NULL, NULL), -1000.0, 1e-9);
}

static void test_fcts_position(void)
{
    const double rs[] = {1.1, 2.0, 5.0};
    const double Fmax = 2376.0;
    int ir, iF, ie, id;
    long n = 0;
    for (ir = 0; ir < 3; ++ir) {
        const double r = rs[ir];
        for (iF = -60; iF <= 60; ++iF) {
            const double F = 2.0 * Fmax * iF / 60.0;
            for (ie = -50; ie <= 50; ++ie) {
                const double e = 1.0 * ie; /* [-50, 50] m */
                for (id = -40; id <= 40; ++id) {
                    const double ed = 0.5 * id; /* [-20, 20] m/s */
                    double gain = -1.0;
                    int32_t sat = -1;
                    const double Fx = op_fcts_position_force(F, Fmax, r, e, ed, &gain, &sat);
                    ++n;
                    if (!(fabs(Fx) <= Fmax + 1e-9)) CHECK_MSG(fabs(Fx) <= Fmax + 1e-9, F, r);
                    if (fabs(F) > Fmax) {
                        if (!(Fx == Fmax * sgn(F) && sat == 1 && gain == 0.0)) CHECK_MSG(0, F, e);
                    } else {
                        /* Eq. 38 with m K2 = (F_max - |F|)/(r + 1), K1 = r K2 (Eq. 36) */
                        const double mK2 = (Fmax - fabs(F)) / (r + 1.0);
                        const double expect = F - mK2 * (r * tanh(e) + tanh(ed));
                        if (!op_test_close(gain, mK2, 1e-14, 1e-12) || sat != 0) CHECK_MSG(0, gain, mK2);
                        if (!op_test_close(Fx, expect, 1e-12, 1e-9)) CHECK_MSG(0, Fx, expect);
                        /* stabilising: the feedback opposes r tanh(e) + tanh(edot) */
                        {
                            const double s = r * tanh(e) + tanh(ed);
                            if (s > 0.0 && !(Fx <= F)) CHECK_MSG(Fx <= F, F, e);
                            if (s < 0.0 && !(Fx >= F)) CHECK_MSG(Fx >= F, F, e);
                            /* both errors of one sign: force moves against them */
                            if (e > 0.0 && ed > 0.0 && !(Fx <= F)) CHECK_MSG(0, F, e);
                            if (e < 0.0 && ed < 0.0 && !(Fx >= F)) CHECK_MSG(0, F, e);
                        }
                    }
                }
            }
        }
    }
    CHECK(n == 3L * 121L * 101L * 81L);
    /* the bound is attained at F = 0 with both errors large: -F_max */
    CHECK_NEAR(op_fcts_position_force(0.0, Fmax, 2.0, 50.0, 50.0, NULL, NULL), -Fmax, 1e-9);
}

static void test_fc(void)
{
    int i;
    for (i = -100; i <= 100; ++i) {
        const double F = 37.0 * i, e = 0.07 * i - 0.3, ed = -0.05 * i + 0.2;
        const double mK = 1346.0 * 3.0, mK1 = 1346.0 * 1.0, mK2 = 1346.0 * 3.0;
        CHECK(op_fc_speed_force(F, mK, e) == F - mK * tanh(e));
        CHECK_NEAR(op_fc_position_force(F, mK1, mK2, e, ed), F - mK1 * tanh(e) - mK2 * tanh(ed), 1e-9);
    }
    /* no friction bound: with large gains the command exceeds any F_max */
    {
        const double Fmax = 0.45 * 5280.0;
        CHECK(fabs(op_fc_speed_force(0.0, 1346.0 * 20.0, -5.0)) > Fmax);
        CHECK(fabs(op_fc_speed_force(0.0, 1346.0 * 20.0, 5.0)) > Fmax);
        CHECK(fabs(op_fc_position_force(500.0, 1346.0 * 5.0, 1346.0 * 5.0, -3.0, -3.0)) > 2.0 * Fmax);
        /* where FCTS would saturate, FC passes the demand through and adds feedback */
        CHECK(op_fc_speed_force(3.0 * Fmax, 1346.0 * 3.0, -1.0) > 3.0 * Fmax);
        CHECK(op_fcts_speed_force(3.0 * Fmax, Fmax, -1.0, NULL, NULL) == Fmax);
    }
}

static void test_inverse_torque(void)
{
    op_ctrl_model p = table1_model();
    const double r = p.r_w_m, J = p.J_w_kgm2, f = p.f_roll, ve = p.v_roll_eps_mps;
    int i;
    for (i = -50; i <= 50; ++i) {
        const double w = 2.1 * i + 0.013, Fx = 40.0 * i - 300.0, Fz = 5200.0 + 3.0 * i;
        const double th = 0.004 * i, a = 0.05 * i;
        const double u = r * w / ve;
        const double s = u / sqrt(1.0 + u * u);
        const double T = op_inverse_torque(&p, Fx, Fz, th, w, a);
        const double roll = r * f * Fz * cos(th) * s;
        CHECK_NEAR(T, J * a / r + r * Fx + roll, 1e-9 * (1.0 + fabs(T)));
        /* the rolling term opposes rotation: T minus inertia and traction has the sign of omega */
        CHECK((T - J * a / r - r * Fx) * w > 0.0);
    }
    /* vanishes at omega = 0: T = J a / r + r Fx exactly */
    CHECK(op_inverse_torque(&p, 1000.0, 5200.0, 0.1, 0.0, 0.5) == J * 0.5 / r + r * 1000.0);
    /* full rolling resistance at speed (smooth sign ~ 1 at 20 m/s) */
    CHECK_REL(op_inverse_torque(&p, 0.0, 5200.0, 0.0, 20.0 / r, 0.0), r * f * 5200.0, 2e-5);
    CHECK_REL(op_inverse_torque(&p, 0.0, 5200.0, 0.0, -20.0 / r, 0.0), -r * f * 5200.0, 2e-5);
    /* odd in (Fx, a, omega) */
    CHECK_NEAR(op_inverse_torque(&p, -700.0, 5000.0, 0.05, -30.0, -1.2),
               -op_inverse_torque(&p, 700.0, 5000.0, 0.05, 30.0, 1.2), 1e-9);
}

static op_ctrl_input cruise_input(void)
{
    op_ctrl_input in;
    memset(&in, 0, sizeof in);
    in.k.x_m = 100.0;
    in.k.v_mps = 20.0;
    in.k.omega_f_radps = 20.0 / 0.282;
    in.k.a_mps2 = 0.0;
    in.k.grade_rad = 0.0;
    in.k.Fa_N = 330.0;
    in.k.Fx_r_N = -80.0;
    in.k.Fz_f_N = 5000.0;
    in.x_ref_m = 100.0;
    in.v_ref_mps = 20.0;
    in.a_ref_mps2 = 0.0;
    in.dt_s = 0.01;
    return in;
}

/* FCTS with an estimated friction: F_max = mu_margin mu_hat F_zf while the estimate is confirmed; below
 * mu_confidence_min it blends linearly towards min(mu_hat, mu_fallback) (the safe value), reached at conf 0. */
static void test_fcts_fallback(void)
{
    op_fcts_params p = table1_fcts();
    op_fcts_state st;
    op_ctrl_output out;
    const double confs[5] = {1.0, 0.3, 0.15, 0.0, NAN};
    int i;
    p.cap.mu_source = 2;
    p.cap.mu_margin = 0.9;
    p.cap.mu_conf_min = 0.3;
    p.cap.mu_fallback = 0.1;
    p.model.fz_source = OP_FZ_IDEAL;
    for (i = 0; i < 5; ++i) {
        op_ctrl_input in = cruise_input();
        const double c = confs[i];
        const double want = i == 0 || i == 1 || i == 4 ? 0.8 : (c / 0.3) * 0.8 + (1.0 - c / 0.3) * 0.1;
        in.k.mu_hat = 0.8;
        in.k.mu_conf = c;
        op_fcts_reset(&p, &st);
        op_fcts_step(&p, &st, &in, &out);
        CHECK_NEAR(out.Fmax_N, 0.9 * want * 5000.0, 1e-9);
    }
    /* never above mu_hat: a low estimate stays low */
    {
        op_ctrl_input in = cruise_input();
        in.k.mu_hat = 0.05;
        in.k.mu_conf = 0.0;
        op_fcts_reset(&p, &st);
        op_fcts_step(&p, &st, &in, &out);
        CHECK_NEAR(out.Fmax_N, 0.9 * 0.05 * 5000.0, 1e-9);
    }
    /* mu_confidence_min 0: the estimate as it is */
    {
        op_ctrl_input in = cruise_input();
        p.cap.mu_conf_min = 0.0;
        in.k.mu_hat = 0.8;
        in.k.mu_conf = 0.0;
        op_fcts_reset(&p, &st);
        op_fcts_step(&p, &st, &in, &out);
        CHECK_NEAR(out.Fmax_N, 0.9 * 0.8 * 5000.0, 1e-9);
    }
}

static void test_ctrl_step(void)
{
    op_fcts_params p = table1_fcts();
    op_fc_params q = table1_fc();
    op_fcts_state st;
    op_fc_state sq;
    op_ctrl_output out;
    const double m = p.model.m_kg, g = p.model.g_mps2, L = p.model.lf_m + p.model.lr_m;
    int i;
    op_fcts_reset(&p, &st);
    op_fc_reset(&q, &sq);
    /* speed mode, static F_z: F_zf = m g (lr cos - h sin)/L whatever the input load */
    p.model.fz_source = OP_FZ_STATIC;
    for (i = -10; i <= 10; ++i) {
        op_ctrl_input in = cruise_input();
        const double th = 0.02 * i;
        const double Fz = m * g * (p.model.lr_m * cos(th) - p.model.h_cg_m * sin(th)) / L;
        in.k.grade_rad = th;
        in.k.Fz_f_N = 1e7; /* must be ignored */
        in.k.v_mps = 20.0 + 0.3 * i;
        in.a_ref_mps2 = 0.1 * i;
        op_fcts_step(&p, &st, &in, &out);
        CHECK_NEAR(out.Fmax_N, p.cap.mu_usable * Fz, 1e-9 * m * g);
        /* F of Eq. 17 */
        CHECK_NEAR(out.F_N, -in.k.Fx_r_N + in.k.Fa_N + m * g * sin(th) + m * in.a_ref_mps2, 1e-9 * m * g);
        CHECK_NEAR(out.error, in.k.v_mps - in.v_ref_mps, 1e-12);
        /* the law and the inverse dynamics chained with that load */
        {
            double gain;
            int32_t sat;
            const double Fx = op_fcts_speed_force(out.F_N, out.Fmax_N, out.error / p.e_scale, &gain, &sat);
            CHECK_NEAR(out.Fxf_cmd_N, Fx, 1e-9);
            CHECK_NEAR(out.gain_N, gain, 1e-9);
            CHECK_EQ_INT(out.saturated, sat);
            CHECK_NEAR(out.T_req_Nm,
                       op_inverse_torque(&p.model, Fx, Fz, th, in.k.omega_f_radps, in.a_ref_mps2 + (Fx - out.F_N) / m),
                       1e-9 * (1.0 + fabs(out.T_req_Nm)));
            CHECK_LE(fabs(out.Fxf_cmd_N), out.Fmax_N, 1e-9);
        }
    }
    /* flat ground: m g lr / L */
    {
        op_ctrl_input in = cruise_input();
        op_fcts_step(&p, &st, &in, &out);
        CHECK_NEAR(out.Fmax_N, p.cap.mu_usable * m * g * p.model.lr_m / L, 1e-9);
    }
    /* ideal source uses the input load */
    p.model.fz_source = OP_FZ_IDEAL;
    {
        op_ctrl_input in = cruise_input();
        op_fcts_step(&p, &st, &in, &out);
        CHECK_NEAR(out.Fmax_N, p.cap.mu_usable * 5000.0, 1e-9);
        /* on the reference, the command is the net force: steady cruise torque */
        CHECK_NEAR(out.Fxf_cmd_N, out.F_N, 1e-12);
        CHECK_NEAR(out.F_N, 330.0 + 80.0, 1e-12);
        in.k.Fz_f_N = -100.0; /* a lifted wheel gives no capacity, not a negative one */
        op_fcts_step(&p, &st, &in, &out);
        CHECK(out.Fmax_N == 0.0);
        CHECK(out.saturated == 1);
    }
    /* FC speed mode: gain m K, no bound (Fmax NaN: it has none) */
    {
        op_ctrl_input in = cruise_input();
        in.k.v_mps = 10.0; /* 10 m/s too slow */
        op_fc_step(&q, &sq, &in, &out);
        CHECK_NEAR(out.gain_N, m * q.K_mps2, 1e-9);
        CHECK_NEAR(out.Fxf_cmd_N, out.F_N + m * q.K_mps2 * tanh(10.0), 1e-9);
        CHECK(out.Fxf_cmd_N > 0.45 * 5000.0);
        CHECK(isnan(out.Fmax_N));
        CHECK(out.saturated == 0);
    }
    /* position mode (FCTS and FC): e = x - x_ref, edot = v - v_ref */
    p.mode = OP_MODE_POSITION;
    p.e_scale = 2.0;
    p.edot_scale_mps = 0.5;
    q.mode = OP_MODE_POSITION;
    q.e_scale = 2.0;
    q.edot_scale_mps = 0.5;
    {
        op_ctrl_input in = cruise_input();
        in.k.x_m = 103.0;
        in.k.v_mps = 20.4;
        op_fcts_step(&p, &st, &in, &out);
        CHECK_NEAR(out.error, 3.0, 1e-12);
        CHECK_NEAR(out.Fxf_cmd_N, op_fcts_position_force(out.F_N, out.Fmax_N, p.r_ratio, 1.5, 0.8, NULL, NULL), 1e-9);
        CHECK(out.Fxf_cmd_N < out.F_N); /* ahead and faster: less force */
        op_fc_step(&q, &sq, &in, &out);
        CHECK_NEAR(out.Fxf_cmd_N, out.F_N - m * q.K1_mps2 * tanh(1.5) - m * q.K2_mps2 * tanh(0.8), 1e-9);
        CHECK_NEAR(out.gain_N, m * q.K2_mps2, 1e-9);
    }
}

/* Stage `torque-limit`: clamp, and derating over the last 10 % below omega_max. */
static void test_torque_limit(void)
{
    op_torque_limit_params pt;
    double wm;
    int i, j;
    pt.T_max_Nm = 2500.0;
    pt.T_min_Nm = -2000.0;
    pt.omega_max_radps = 200.0;
    wm = pt.omega_max_radps;
    /* clamp to [T_min, T_max] below the derating band */
    CHECK(op_torque_limit(&pt, 3000.0, 50.0) == 2500.0);
    CHECK(op_torque_limit(&pt, -3000.0, 50.0) == -2000.0);
    CHECK(op_torque_limit(&pt, 1234.5, 50.0) == 1234.5);
    CHECK(op_torque_limit(&pt, -1234.5, -50.0) == -1234.5);
    CHECK(op_torque_limit(&pt, 2500.0, 0.0) == 2500.0);
    CHECK(op_torque_limit(&pt, 1e9, 0.9 * wm) == 2500.0); /* band starts at 0.9 omega_max */
    for (i = -60; i <= 60; ++i) {
        for (j = -30; j <= 30; ++j) {
            const double T = 100.0 * i, w = 10.0 * j;
            const double Tl = op_torque_limit(&pt, T, w);
            if (!(Tl <= pt.T_max_Nm && Tl >= pt.T_min_Nm)) CHECK_MSG(0, T, w);
            if (T <= pt.T_max_Nm && T >= pt.T_min_Nm && fabs(w) <= 0.9 * wm && Tl != T) CHECK_MSG(0, T, w);
        }
    }
    /* linear derating over the last 10 % to 0 at omega_max */
    CHECK_NEAR(op_torque_limit(&pt, 1e9, 0.95 * wm), 0.5 * pt.T_max_Nm, 1e-9);
    CHECK_NEAR(op_torque_limit(&pt, 1e9, 0.99 * wm), 0.1 * pt.T_max_Nm, 1e-9);
    CHECK(op_torque_limit(&pt, 1e9, wm) == 0.0);
    CHECK(op_torque_limit(&pt, 1e9, 2.0 * wm) == 0.0);
    /* regen is not derated when spinning forward (it slows the wheel down) */
    CHECK(op_torque_limit(&pt, -1e9, wm) == pt.T_min_Nm);
    CHECK(op_torque_limit(&pt, -1e9, 2.0 * wm) == pt.T_min_Nm);
    /* reverse: mirror image */
    CHECK_NEAR(op_torque_limit(&pt, -1e9, -0.95 * wm), 0.5 * pt.T_min_Nm, 1e-9);
    CHECK(op_torque_limit(&pt, 1e9, -wm) == pt.T_max_Nm);
}

/* The registry: every stage well formed; unknown names, wrong roles and values out of range refused. */
static void test_registry(void)
{
    int32_t i, j, k, r;
    int32_t per_role[OP_N_ROLES] = {0, 0, 0, 0};
    op_loop L;
#define OP_COUNT_ONE(prefix) +1
    CHECK(op_stage_count() == 0 OP_STAGE_LIST(OP_COUNT_ONE)); /* the registry holds every listed stage */
#undef OP_COUNT_ONE
    CHECK(op_stage_at(-1) == NULL && op_stage_at(op_stage_count()) == NULL);
    for (i = 0; i < op_stage_count(); ++i) {
        const op_stage *st = op_stage_at(i);
        CHECK(st->role >= 0 && st->role < OP_N_ROLES);
        ++per_role[st->role];
        CHECK(st->name && st->name[0] && st->summary && st->summary[0] && st->reset);
        /* exactly the step of its role */
        CHECK_EQ_INT((st->sensor != 0) + (st->estimator != 0) + (st->controller != 0) + (st->actuator != 0) +
                         (st->driver != 0), 1);
        CHECK((st->role == OP_ROLE_DRIVER) == (st->driver != 0));
        CHECK((st->role == OP_ROLE_SENSOR) == (st->sensor != 0));
        CHECK((st->role == OP_ROLE_CONTROLLER) == (st->controller != 0));
        CHECK(st->params_size <= sizeof(op_stage_params) && st->state_size <= sizeof(op_stage_state));
        CHECK(op_stage_find(st->role, st->name) == st);
        CHECK(op_stage_find((st->role + 1) % OP_N_ROLES, st->name) != st);
        for (j = 0; j < st->n_fields; ++j) {
            const op_field *f = &st->fields[j];
            const size_t sz = f->type == OP_FIELD_INT ? sizeof(int32_t) : sizeof(op_real);
            CHECK(f->offset + sz <= st->params_size); /* inside the struct */
            CHECK(f->lo < f->hi && f->unit[0] && f->key[0] && f->desc[0]);
            CHECK(op_stage_field(st, f->name) == f);
            /* a row that owns its key has a default inside its range and a source; a reading row has neither */
            CHECK(f->source != NULL);
            if (f->source[0]) CHECK(op_field_ok(f, f->def));
            else CHECK(isnan(f->def));
            for (k = 0; k < j; ++k) {
                CHECK(strcmp(st->fields[k].name, f->name) != 0); /* unique names */
                CHECK(st->fields[k].offset != f->offset);          /* distinct members */
            }
            /* set/get round trip and the range: the ends, just outside, NaN, a fraction for an int */
            {
                op_stage_params buf;
                const double mid = f->type == OP_FIELD_INT ? floor(0.5 * (f->lo + f->hi)) : 0.5 * (f->lo + f->hi);
                memset(&buf, 0, sizeof buf);
                CHECK(op_field_ok(f, mid));
                op_field_set(f, &buf, mid);
                CHECK(op_field_get(f, &buf) == mid);
                CHECK(op_field_ok(f, f->lo) == !(f->open & OP_OPEN_LO));
                CHECK(op_field_ok(f, f->hi) == !(f->open & OP_OPEN_HI));
                CHECK(!op_field_ok(f, f->lo - 1.0) && !op_field_ok(f, f->hi + 1.0) && !op_field_ok(f, NAN));
                if (f->type == OP_FIELD_INT) CHECK(!op_field_ok(f, f->lo + 0.5));
            }
        }
    }
    for (r = 0; r < OP_N_ROLES; ++r) CHECK(per_role[r] >= 1);
    CHECK(op_role_name(OP_ROLE_ACTUATOR) && strcmp(op_role_name(OP_ROLE_ACTUATOR), "actuator") == 0);
    CHECK(op_role_name(OP_N_ROLES) == NULL);
    /* unknown names are refused, never mapped onto a known one */
    op_loop_init(&L);
    CHECK_EQ_INT(op_loop_check(&L), OP_ERR_BAD_INPUT); /* nothing set */
    CHECK(op_loop_set_stage(&L, OP_ROLE_CONTROLLER, "no-such-controller") == OP_ERR_BAD_INPUT);
    CHECK(op_loop_set_stage(&L, OP_ROLE_CONTROLLER, "FCTS") == OP_ERR_BAD_INPUT);
    CHECK(op_loop_set_stage(&L, OP_ROLE_CONTROLLER, "torque-limit") == OP_ERR_BAD_INPUT); /* wrong role */
    CHECK(op_loop_set_stage(&L, OP_ROLE_CONTROLLER, NULL) == OP_ERR_BAD_INPUT);
    CHECK(L.stage[OP_ROLE_CONTROLLER] == NULL);
    CHECK(op_loop_set_stage(&L, OP_ROLE_SENSOR, "ideal") == OP_OK);
    CHECK(op_loop_set_stage(&L, OP_ROLE_ESTIMATOR, "ideal") == OP_OK);
    CHECK(op_loop_set_stage(&L, OP_ROLE_ACTUATOR, "torque-limit") == OP_OK);
    CHECK(op_loop_set_stage(&L, OP_ROLE_CONTROLLER, "fcts") == OP_OK);
    CHECK_EQ_INT(op_loop_check(&L), OP_ERR_BAD_INPUT); /* no driver */
    CHECK(op_loop_set_stage(&L, OP_ROLE_DRIVER, "reference") == OP_OK);
    CHECK_EQ_INT(op_loop_check(&L), OP_ERR_BAD_INPUT); /* zeroed fields: m_kg = 0 is out of range */
    CHECK(op_loop_set(&L, OP_ROLE_CONTROLLER, "K_mps2", 3.0) == OP_ERR_BAD_INPUT); /* FC's field */
    CHECK(op_loop_set(&L, OP_ROLE_CONTROLLER, "mu_usable", 0.0) == OP_ERR_BAD_INPUT); /* (0, 1.5] */
    CHECK(op_loop_set(&L, OP_ROLE_CONTROLLER, "mode", 2.0) == OP_ERR_BAD_INPUT);
    CHECK(op_loop_set(&L, OP_ROLE_CONTROLLER, "mode", 0.5) == OP_ERR_BAD_INPUT);
    {
        op_fcts_params p = table1_fcts();
        L.params[OP_ROLE_CONTROLLER].op_fcts = p;
    }
    L.params[OP_ROLE_ACTUATOR].op_torque_limit.T_max_Nm = 2500.0;
    L.params[OP_ROLE_ACTUATOR].op_torque_limit.T_min_Nm = -2000.0;
    L.params[OP_ROLE_ACTUATOR].op_torque_limit.omega_max_radps = 200.0;
    L.params[OP_ROLE_ACTUATOR].op_torque_limit.rear_scale = 1.0;
    { /* the reference driver as the scenario's defaults leave it: the curve-speed limit off */
        op_reference_driver_params *d = &L.params[OP_ROLE_DRIVER].op_reference_driver;
        d->curve_speed = 0; d->a_dec_mps2 = 2.0; d->mu_usable = 0.45; d->g_mps2 = 9.81; d->mode = 0;
    }
    CHECK_EQ_INT(op_loop_check(&L), OP_OK);
    CHECK(op_loop_set(&L, OP_ROLE_ACTUATOR, "T_min_Nm", -3000.0) == OP_OK);
    CHECK(op_loop_set(&L, OP_ROLE_ACTUATOR, "T_max_Nm", 20001.0) == OP_ERR_BAD_INPUT);
    L.params[OP_ROLE_ACTUATOR].op_torque_limit.T_min_Nm = 3000.0; /* the stage's own check: T_min < T_max */
    CHECK_EQ_INT(op_loop_check(&L), OP_ERR_BAD_INPUT);
}

/* Stages `ideal`: every channel passed on exactly. */
static void test_ideal(void)
{
    const op_stage *sen = op_stage_find(OP_ROLE_SENSOR, "ideal"), *est = op_stage_find(OP_ROLE_ESTIMATOR, "ideal");
    op_truth tr;
    op_meas me;
    op_knowledge kn;
    op_stage_params p;
    op_stage_state s;
    double v = 1.0;
    CHECK(sen && est);
    if (!sen || !est) return;
#define FILL(name, unit, desc) tr.name = (v *= -1.7);
    OP_VEHICLE_SIGNALS(FILL)
#undef FILL
    sen->reset(&p, &s);
    sen->sensor(&p, &s, &tr, &me);
    est->reset(&p, &s);
    est->estimator(&p, &s, &me, &kn);
#define SAME(name, unit, desc) CHECK(kn.name == tr.name && me.name == tr.name);
    OP_VEHICLE_SIGNALS(SAME)
#undef SAME
}

/* FCTS capacity slip feedback: the share of F_max, closed form. */
static void test_capacity_share(void)
{
    const double pk = 0.0693, st = 0.6;
    CHECK(op_fcts_capacity_share(0.0, st, pk) == 1.0);
    CHECK(op_fcts_capacity_share(st * pk, st, pk) == 1.0);
    CHECK_NEAR(op_fcts_capacity_share(0.8 * pk, st, pk), 0.5, 1e-12); /* half way from 0.6 to 1 */
    CHECK(op_fcts_capacity_share(pk, st, pk) == 0.0);
    CHECK(op_fcts_capacity_share(2.0, st, pk) == 0.0);
    CHECK(op_fcts_capacity_share(5.0, st, INFINITY) == 1.0); /* C <= 1: no peak, no feedback */
}

/* A synthetic tire on a wheel at constant speed: the friction estimator fits the road's D. */
static void feed(const op_friction_params *p, op_friction_state *s, double D, double slip, double t0, int n,
                 op_knowledge *kn)
{
    int i;
    const double v = 20.0, Fz = 5000.0;
    const double w = (v / (1.0 - slip)) / p->r_w_m; /* slip = (r w - v)/(r w) for r w > v */
    s->have_prev = 0; /* each phase starts a new record: no wheel acceleration across the jump in slip */
    for (i = 0; i < n; ++i) {
        op_meas m;
        const double f = sin(p->C_model * atan(p->B_model * slip));
        const double u = p->r_w_m * w / p->v_roll_eps_mps;
        memset(&m, 0, sizeof m);
        m.t_s = t0 + 0.01 * i;
        m.v_mps = v;
        m.omega_f_radps = w;
        m.Fz_f_N = Fz;
        m.T_hub_Nm = p->r_w_m * D * f * Fz + p->r_w_m * p->f_roll * Fz * (u / sqrt(1.0 + u * u));
        op_friction_step(p, s, &m, kn);
    }
}

static void test_friction_estimator(void)
{
    op_friction_params p;
    op_friction_state s;
    op_knowledge kn;
    memset(&p, 0, sizeof p);
    p.r_w_m = 0.282; p.J_w_kgm2 = 3.264; p.f_roll = 0.015; p.v_roll_eps_mps = 0.1; p.v_slip_eps_mps = 0.1;
    p.B_model = 25.0; p.C_model = 1.5; p.mu_prior = 0.5; p.mu_prior_std = 0.5; p.mu_noise = 0.05; p.window_s = 0.01;
    p.memory_s = 0.3; p.min_excitation = 0.2; p.min_speed_mps = 1.0; p.jump = 0.2; p.mu_lo = 0.05; p.mu_hi = 1.5;
    op_friction_reset(&p, &s);
    /* a loaded tire (slip 0.03: f = 0.90) on D = 1.0: the estimate is D */
    feed(&p, &s, 1.0, 0.03, 0.0, 200, &kn);
    CHECK_NEAR(kn.mu_hat, 1.0, 1e-4);
    CHECK(kn.mu_conf > 0.9 && kn.mu_conf <= 1.0);
    /* too little excitation (slip 0.004: f = 0.15 < 0.2): no update, the confidence falls */
    {
        const double conf = kn.mu_conf;
        feed(&p, &s, 0.15, 0.004, 2.0, 100, &kn);
        CHECK_NEAR(kn.mu_hat, 1.0, 1e-4);
        CHECK(kn.mu_conf < conf && kn.mu_conf >= 0.0);
    }
    /* a step to ice seen by a loaded tire: the jump restarts the fit, the ice is found in a few ticks */
    feed(&p, &s, 0.15, 0.05, 3.0, 5, &kn);
    CHECK_NEAR(kn.mu_hat, 0.15, 0.2 * 0.15);
    feed(&p, &s, 0.15, 0.05, 3.05, 100, &kn);
    CHECK_NEAR(kn.mu_hat, 0.15, 1e-4);
    /* past the peak (slip 0.2, the falling side) the fit still gives D */
    feed(&p, &s, 0.6, 0.2, 5.0, 200, &kn);
    CHECK_NEAR(kn.mu_hat, 0.6, 1e-4);
    /* the channels pass through unchanged */
    CHECK(kn.v_mps == 20.0 && kn.Fz_f_N == 5000.0);
}

/* With a motor on each axle the fit reads the rear axle too (op_friction.h): a rear tire carrying a force the
 * rear inverter knows, the front rolling free, tells the road's D; with one motor the same rear force (a
 * friction brake's, whose torque the fit does not trust) leaves the prior. Both axles loaded: the one D. */
static void test_friction_fit_rear_axle(void)
{
    int layout;
    for (layout = OP_LAYOUT_FWD; layout <= OP_LAYOUT_AWD; layout += OP_LAYOUT_AWD) {
        int both;
        for (both = 0; both <= 1; ++both) {
            op_friction_params p;
            op_friction_state s;
            op_knowledge kn;
            int i;
            const double v = 20.0, Fzf = 6000.0, Fzr = 4000.0, D = 0.3, slip = 0.03;
            memset(&p, 0, sizeof p);
            p.r_w_m = 0.282; p.J_w_kgm2 = 3.264; p.f_roll = 0.015; p.v_roll_eps_mps = 0.1; p.v_slip_eps_mps = 0.1;
            p.B_model = 25.0; p.C_model = 1.5; p.mu_prior = 0.5; p.mu_prior_std = 0.5; p.mu_noise = 0.05;
            p.window_s = 0.01; p.memory_s = 0.3; p.min_excitation = 0.05; p.min_speed_mps = 1.0; p.jump = 0.2;
            p.mu_lo = 0.05; p.mu_hi = 1.5; p.layout = layout;
            op_friction_reset(&p, &s);
            for (i = 0; i < 200; ++i) {
                op_meas m;
                const double wl = (v / (1.0 - slip)) / p.r_w_m, w0 = v / p.r_w_m; /* loaded, free */
                const double f = sin(p.C_model * atan(p.B_model * slip));
                const double wf = both ? wl : w0;
                const double uf = p.r_w_m * wf / p.v_roll_eps_mps, ur = p.r_w_m * wl / p.v_roll_eps_mps;
                memset(&m, 0, sizeof m);
                m.t_s = 0.01 * i;
                m.v_mps = v;
                m.omega_f_radps = wf;
                m.omega_r_radps = wl;
                m.Fz_f_N = Fzf;
                m.Fz_r_N = Fzr;
                m.T_hub_Nm = (both ? p.r_w_m * D * f * Fzf : 0.0) + p.r_w_m * p.f_roll * Fzf * (uf / sqrt(1.0 + uf * uf));
                m.T_hub_r_Nm = p.r_w_m * D * f * Fzr + p.r_w_m * p.f_roll * Fzr * (ur / sqrt(1.0 + ur * ur));
                op_friction_step(&p, &s, &m, &kn);
            }
            if (layout == OP_LAYOUT_AWD || both) {
                CHECK_NEAR(kn.mu_hat, D, 1e-4);
                CHECK(kn.mu_conf > 0.9);
            } else {
                CHECK_NEAR(kn.mu_hat, p.mu_prior, 1e-12); /* the front's f = 0: no update */
                CHECK(kn.mu_conf < 0.5);
            }
        }
    }
}

/* In a curve the fit reads the lateral use (op_friction.h): a tire on the friction ellipse, F_x = f sqrt((D F_z)^2 -
 * F_y^2), tells D where the fit knows F_y; told nothing of it, the fit finds what is left along the road,
 * sqrt(D^2 - mu_y^2). Loaded on both sides of the peak, and with the prior below the curve's use. */
static void test_friction_fit_in_a_curve(void)
{
    const double D = 0.5, mu_y = 0.3, v = 20.0, Fz = 5000.0;
    const double slips[3] = {0.03, 0.2, 0.03};
    const double priors[3] = {0.5, 0.5, 0.2};
    int k, know;
    for (k = 0; k < 3; ++k) {
        for (know = 0; know <= 1; ++know) {
            op_friction_params p;
            op_friction_state s;
            op_knowledge kn;
            int i;
            memset(&p, 0, sizeof p);
            p.r_w_m = 0.282; p.J_w_kgm2 = 3.264; p.f_roll = 0.015; p.v_roll_eps_mps = 0.1; p.v_slip_eps_mps = 0.1;
            p.B_model = 25.0; p.C_model = 1.5; p.mu_prior = priors[k]; p.mu_prior_std = 0.5; p.mu_noise = 0.05;
            p.window_s = 0.01; p.memory_s = 0.3; p.min_excitation = 0.05; p.min_speed_mps = 1.0; p.jump = 0.2;
            p.mu_lo = 0.05; p.mu_hi = 1.5; p.layout = OP_LAYOUT_FWD;
            op_friction_reset(&p, &s);
            for (i = 0; i < 300; ++i) {
                op_meas m;
                const double sl = slips[k];
                const double w = (v / (1.0 - sl)) / p.r_w_m;
                const double f = sin(p.C_model * atan(p.B_model * sl));
                const double u = p.r_w_m * w / p.v_roll_eps_mps;
                const double Fy = mu_y * Fz;
                memset(&m, 0, sizeof m);
                m.t_s = 0.01 * i;
                m.v_mps = v;
                m.omega_f_radps = w;
                m.Fz_f_N = Fz;
                m.Fy_f_N = know ? Fy : NAN;
                m.Fy_r_N = NAN;
                m.T_hub_Nm = p.r_w_m * f * sqrt(D * D * Fz * Fz - Fy * Fy) +
                             p.r_w_m * p.f_roll * Fz * (u / sqrt(1.0 + u * u));
                op_friction_step(&p, &s, &m, &kn);
            }
            CHECK_NEAR(kn.mu_hat, know ? D : sqrt(D * D - mu_y * mu_y), 1e-3);
        }
    }
}

/* The reference driver's curve-speed limit (op_driver.h): in a curve sqrt(a_y / kappa); a curve ahead at d, what
 * braking at a reaches its limit from, sqrt(a_y / kappa + 2 a d); a clothoid against a brute-force minimum; by
 * time v_lim + a dt; a straight road none. */
static void test_curve_speed_limit(void)
{
    const double ay = 4.0, a = 2.0;
    {
        const op_real s[1] = {0.0}, y[1] = {1.0 / 100.0};
        op_signal g;
        g.s = s; g.y = y; g.n = 1; g.by = OP_BY_POSITION;
        CHECK_NEAR(op_curve_speed_allowed(&g, 50.0, 100.0, ay, a), sqrt(ay * 100.0), 1e-12);
    }
    {
        /* straight to 200 m, a 50 m radius from there (a step) */
        const op_real s[2] = {200.0, 200.0}, y[2] = {0.0, 1.0 / 50.0};
        op_signal g;
        g.s = s; g.y = y; g.n = 2; g.by = OP_BY_POSITION;
        CHECK_NEAR(op_curve_speed_allowed(&g, 120.0, 300.0, ay, a), sqrt(ay * 50.0 + 2.0 * a * 80.0), 1e-12);
        CHECK(isinf(op_curve_speed_allowed(&g, 0.0, 150.0, ay, a))); /* the curve beyond the window */
        g.by = OP_BY_TIME; /* by time: v_lim + a (t' - t) */
        CHECK_NEAR(op_curve_speed_allowed(&g, 190.0, 30.0, ay, a), sqrt(ay * 50.0) + a * 10.0, 1e-12);
    }
    {
        /* a clothoid: kappa from 0 to 1/40 over 100 m, then the arc */
        const op_real s[3] = {100.0, 200.0, 400.0}, y[3] = {0.0, 1.0 / 40.0, 1.0 / 40.0};
        op_signal g;
        double best = INFINITY, x;
        g.s = s; g.y = y; g.n = 3; g.by = OP_BY_POSITION;
        for (x = 100.0; x <= 400.0; x += 0.01) {
            const double k = x < 200.0 ? (x - 100.0) / 100.0 / 40.0 : 1.0 / 40.0;
            const double v = k > 0.0 ? sqrt(ay / k + 2.0 * a * (x - 60.0)) : INFINITY;
            if (v < best) best = v;
        }
        CHECK_NEAR(op_curve_speed_allowed(&g, 60.0, 400.0, ay, a), best, 5e-3 * best);
    }
}

/* The friction fit's samples are windows of a physical length: exact readings of a loaded tire (slip 0.03)
 * for 1 s, from a prior well off, at ticks of 1, 10, 20 and 40 ms (the last two longer than the 10 ms
 * window, each tick a window of its own weighted by its length) leave the same confidence: the information
 * per second is the tick's business, not the fit's. */
static void test_friction_fit_window(void)
{
    const double dts[4] = {0.001, 0.01, 0.02, 0.04};
    double conf[4];
    int d;
    for (d = 0; d < 4; ++d) {
        op_friction_params p;
        op_friction_state s;
        op_knowledge kn;
        const double v = 20.0, Fz = 5000.0, slip = 0.03, D = 0.8;
        const double w = (v / (1.0 - slip)) / 0.282;
        long i, n = (long)(1.0 / dts[d] + 0.5);
        memset(&p, 0, sizeof p);
        p.r_w_m = 0.282; p.J_w_kgm2 = 3.264; p.f_roll = 0.015; p.v_roll_eps_mps = 0.1; p.v_slip_eps_mps = 0.1;
        p.B_model = 25.0; p.C_model = 1.5; p.mu_prior = 0.5; p.mu_prior_std = 0.5; p.mu_noise = 0.5;
        p.window_s = 0.01; p.memory_s = 1e3; p.min_excitation = 0.05; p.min_speed_mps = 1.0; p.jump = 10.0;
        p.mu_lo = 0.05; p.mu_hi = 1.5;
        op_friction_reset(&p, &s);
        for (i = 0; i <= n; ++i) {
            op_meas m;
            const double f = sin(p.C_model * atan(p.B_model * slip)), u = p.r_w_m * w / p.v_roll_eps_mps;
            memset(&m, 0, sizeof m);
            m.t_s = dts[d] * i;
            m.v_mps = v;
            m.omega_f_radps = w;
            m.Fz_f_N = Fz;
            m.T_hub_Nm = p.r_w_m * D * f * Fz + p.r_w_m * p.f_roll * Fz * (u / sqrt(1.0 + u * u));
            op_friction_step(&p, &s, &m, &kn);
        }
        CHECK_NEAR(kn.mu_hat, D, 1e-3 + 0.3 * (1.0 - kn.mu_conf)); /* exact data: the fit goes to D */
        conf[d] = 1.0 - kn.mu_conf; /* P / P0 */
    }
    for (d = 0; d < 4; ++d) CHECK_NEAR(conf[d], conf[1], 0.1 * conf[1]);
}

/* Stage `vehicle` (sensor): exact encoders without noise, a delay line, a held GNSS fix, unmeasured
 * channels NaN, and the same seed giving the same noise. */
static void sensors_params(op_sensors_params *p)
{
    memset(p, 0, sizeof *p);
    p->r_w_m = 0.282; p->teeth = 48; p->encoder_timeout_s = 0.1; p->g_mps2 = 9.81; p->dt_s = 0.01;
    p->wheel_delay_s = p->acc_delay_s = p->torque_delay_s = 0.03; p->gnss_rate_hz = 10.0; p->gnss_delay_s = 0.1;
}

static void test_vehicle_sensors(void)
{
    op_sensors_params p;
    op_sensors_state s;
    op_truth tr;
    op_meas m;
    int k;
    sensors_params(&p);
    op_sensors_reset(&p, &s);
    memset(&tr, 0, sizeof tr);
    for (k = 0; k <= 50; ++k) {
        tr.t_s = 0.01 * k;
        tr.omega_f_radps = 50.0 + k;  /* the speed at tick k */
        tr.omega_r_radps = -(50.0 + k);
        tr.a_mps2 = 1.0;
        tr.grade_rad = 0.1;
        tr.x_m = 2.0 * k;
        tr.v_mps = 3.0 * k;
        tr.T_hub_Nm = 100.0 + k;
        op_sensors_step(&p, &s, &tr, &m);
        if (k >= 3) {
            /* 0.03 s late, and without noise or timer the encoder reads the speed of its window exactly */
            CHECK_NEAR(m.omega_f_radps, 50.0 + (k - 3), 1e-9 * (50.0 + k));
            CHECK_NEAR(m.omega_r_radps, -(50.0 + (k - 3)), 1e-9 * (50.0 + k)); /* the direction bit */
            CHECK(m.T_hub_Nm == 100.0 + (k - 3));
        }
        /* the accelerometer also measures g sin(grade) */
        CHECK_NEAR(m.a_mps2, 1.0 + 9.81 * sin(0.1), 1e-12);
        /* GNSS: fixes at 0, 0.1, 0.2 ... s, each 0.1 s (10 ticks) old, held in between */
        if (k >= 10) {
            const int fix = (k / 10) * 10 - 10; /* the tick the held fix was taken at */
            CHECK_NEAR(m.x_m, 2.0 * fix, 1e-9);
            CHECK_NEAR(m.v_mps, 3.0 * fix, 1e-9);
        }
        CHECK(isnan(m.grade_rad) && isnan(m.Fa_N) && isnan(m.Fx_r_N) && isnan(m.Fz_f_N) && isnan(m.mu_peak));
    }
    /* below one edge per encoder_timeout_s the wheel reads 0 */
    tr.t_s += 0.01;
    tr.omega_f_radps = 0.5; /* a period of 0.26 s */
    p.wheel_delay_s = 0.0;
    op_sensors_step(&p, &s, &tr, &m);
    CHECK(m.omega_f_radps == 0.0);
    /* each sensor at its own rate: a 25 Hz accelerometer holds 4 ticks, a 50 Hz torque 2 */
    {
        int held_a = 0, held_T = 0;
        double a_prev = NAN, T_prev = NAN;
        sensors_params(&p);
        p.acc_density = 0.007; p.torque_density = 0.7; p.acc_rate_hz = 25.0; p.torque_rate_hz = 50.0;
        op_sensors_reset(&p, &s);
        for (k = 0; k < 100; ++k) {
            tr.t_s = 0.01 * k;
            op_sensors_step(&p, &s, &tr, &m);
            held_a += m.a_mps2 == a_prev;
            held_T += m.T_hub_Nm == T_prev;
            a_prev = m.a_mps2;
            T_prev = m.T_hub_Nm;
        }
        CHECK_EQ_INT(held_a, 75); /* 25 samples in 100 ticks */
        CHECK_EQ_INT(held_T, 50);
    }
    /* the same seed, the same noise; another seed, other noise */
    {
        op_sensors_state s1, s2;
        op_meas m1, m2;
        int same = 1, differ = 0;
        sensors_params(&p);
        p.acc_density = 0.007; p.encoder_jitter_s = 2e-6; p.torque_density = 0.7; p.seed = 11;
        op_sensors_reset(&p, &s1);
        op_sensors_reset(&p, &s2);
        for (k = 0; k < 100; ++k) {
            tr.t_s = 0.01 * k;
            tr.omega_f_radps = 70.0;
            op_sensors_step(&p, &s1, &tr, &m1);
            op_sensors_step(&p, &s2, &tr, &m2);
            same &= m1.a_mps2 == m2.a_mps2 && m1.omega_f_radps == m2.omega_f_radps && m1.T_hub_Nm == m2.T_hub_Nm;
        }
        CHECK(same);
        p.seed = 12;
        op_sensors_reset(&p, &s2);
        op_sensors_reset(&p, &s1);
        p.seed = 11;
        op_sensors_reset(&p, &s1);
        for (k = 0; k < 100; ++k) {
            tr.t_s = 0.01 * k;
            op_sensors_step(&p, &s1, &tr, &m1);
            {
                op_sensors_params q = p;
                q.seed = 12;
                op_sensors_step(&q, &s2, &tr, &m2);
            }
            differ += m1.a_mps2 != m2.a_mps2;
        }
        CHECK(differ > 95);
    }
}

/* Delays as long as a car has them: GNSS 0.3 s and a 50 ms bus at a 1 ms tick come out exactly that many
 * ticks late (the line holds OP_SENSOR_MAX_DELAY - 1 = 511), and the stage's check refuses one tick more,
 * naming the key, instead of shortening it. */
static void test_sensor_long_delays(void)
{
    op_sensors_params p;
    op_sensors_state s;
    op_truth tr;
    op_meas m;
    const char *why = 0;
    int k, checked = 0;
    sensors_params(&p);
    p.dt_s = 0.001;
    p.gnss_delay_s = 0.3;
    p.acc_delay_s = 0.05;
    p.wheel_delay_s = p.torque_delay_s = 0.0;
    p.gnss_rate_hz = 10.0;
    CHECK(op_sensors_stage.check(&p, &why) == OP_OK);
    op_sensors_reset(&p, &s);
    memset(&tr, 0, sizeof tr);
    for (k = 0; k <= 2000; ++k) {
        tr.t_s = 0.001 * k;
        tr.x_m = (double)k; /* the position names the tick */
        tr.v_mps = 0.0;
        tr.a_mps2 = (double)k;
        op_sensors_step(&p, &s, &tr, &m);
        if (k >= 600 && k % 100 == 0) { /* a fix every 0.1 s, the truth of 300 ticks before */
            CHECK_NEAR(m.x_m, (double)(k - 300), 1e-12);
            ++checked;
        }
        if (k >= 50) CHECK_NEAR(m.a_mps2, (double)(k - 50), 1e-12); /* accelerometer 50 ticks late */
    }
    CHECK_EQ_INT(checked, 15);
    /* 511 ticks fit, a little more does not (not rounded back to 511): refused with the key */
    p.gnss_delay_s = 0.511;
    CHECK(op_sensors_stage.check(&p, &why) == OP_OK);
    p.gnss_delay_s = 0.5112;
    CHECK(op_sensors_stage.check(&p, &why) == OP_ERR_BAD_INPUT);
    CHECK(why && strncmp(why, "sensor.vehicle.gnss_delay:", 18) == 0);
    p.gnss_delay_s = 0.1;
    p.wheel_delay_s = 0.6;
    CHECK(op_sensors_stage.check(&p, &why) == OP_ERR_BAD_INPUT);
    CHECK(why && strncmp(why, "sensor.vehicle.wheel_delay:", 19) == 0);
    /* the same delay at a 10 ms tick is 60 ticks: fine */
    p.dt_s = 0.01;
    CHECK(op_sensors_stage.check(&p, &why) == OP_OK);
    /* noise as densities: per sample, density sqrt(rate / 2) at the tick's rate, whatever the tick */
    {
        const double dts[2] = {0.01, 0.001};
        int d;
        for (d = 0; d < 2; ++d) {
            double sT = 0.0, sT2 = 0.0, sa = 0.0, sa2 = 0.0;
            const long n = 40000;
            long j;
            sensors_params(&p);
            p.dt_s = dts[d];
            p.wheel_delay_s = p.acc_delay_s = p.torque_delay_s = 0.0;
            p.gnss_rate_hz = 0.0;
            p.torque_density = 0.7;
            p.acc_density = 0.007;
            op_sensors_reset(&p, &s);
            memset(&tr, 0, sizeof tr);
            for (j = 0; j < n; ++j) {
                tr.t_s = dts[d] * j;
                tr.T_hub_Nm = 100.0;
                op_sensors_step(&p, &s, &tr, &m);
                sT += m.T_hub_Nm - 100.0;
                sT2 += (m.T_hub_Nm - 100.0) * (m.T_hub_Nm - 100.0);
                sa += m.a_mps2;
                sa2 += m.a_mps2 * m.a_mps2;
            }
            CHECK_NEAR(sqrt(sT2 / n - (sT / n) * (sT / n)), 0.7 * sqrt(0.5 / dts[d]), 0.02 * 0.7 * sqrt(0.5 / dts[d]));
            CHECK_NEAR(sqrt(sa2 / n - (sa / n) * (sa / n)), 0.007 * sqrt(0.5 / dts[d]), 0.02 * 0.007 * sqrt(0.5 / dts[d]));
        }
    }
}

/* The sensors' normal numbers: mean 0, variance 1, the tails of a normal law, over 200,000 draws. */
static void test_gauss(void)
{
    op_sensors_state s;
    op_sensors_params p;
    double sum = 0.0, sum2 = 0.0;
    long tail = 0, i;
    const long n = 200000;
    memset(&p, 0, sizeof p);
    p.seed = 5;
    op_sensors_reset(&p, &s);
    for (i = 0; i < n; ++i) {
        const double g = op_sensors_gauss(&s);
        sum += g;
        sum2 += g * g;
        tail += fabs(g) > 1.959964;
    }
    CHECK_NEAR(sum / n, 0.0, 0.01);           /* 4.5 standard errors */
    CHECK_NEAR(sum2 / n, 1.0, 0.015);         /* 4.7 standard errors */
    CHECK_NEAR((double)tail / n, 0.05, 0.0025); /* P(|g| > 1.96) = 5 %, 5 standard errors */
}

/* The accelerometer's noise density: std per sample density sqrt(f / 2), f its rate (or the tick's). */
static void test_acc_noise_density(void)
{
    const double rates[2] = {0.0, 25.0}; /* every 10 ms tick (f = 100 Hz), and 25 Hz */
    int r;
    for (r = 0; r < 2; ++r) {
        op_sensors_params p;
        op_sensors_state s;
        op_truth tr;
        op_meas m;
        double sum = 0.0, sum2 = 0.0, prev = NAN;
        long k, n = 0;
        sensors_params(&p);
        p.acc_density = 0.01;
        p.acc_rate_hz = rates[r];
        p.acc_delay_s = 0.0;
        op_sensors_reset(&p, &s);
        memset(&tr, 0, sizeof tr);
        for (k = 0; k < 100000; ++k) {
            tr.t_s = 0.01 * k;
            op_sensors_step(&p, &s, &tr, &m);
            if (m.a_mps2 != prev) { /* a new sample */
                sum += m.a_mps2;
                sum2 += m.a_mps2 * m.a_mps2;
                ++n;
            }
            prev = m.a_mps2;
        }
        {
            const double f = rates[r] > 0.0 ? rates[r] : 100.0, want = 0.01 * sqrt(0.5 * f);
            CHECK_NEAR(sqrt(sum2 / n - (sum / n) * (sum / n)), want, 0.02 * want); /* > 4 standard errors */
        }
    }
}

/* The observer with the scenario defaults of docs/scenarios.md (the paper's car), the friction fit off. */
static void observer_defaults(op_observer_params *p, int use_model)
{
    memset(p, 0, sizeof *p);
    p->m_kg = 1346.0; p->lf_m = 1.2; p->lr_m = 1.5; p->h_cg_m = 0.5; p->h_a_m = 0.6; p->cd = 0.3; p->area_m2 = 2.2;
    p->rho_kgpm3 = 1.2; p->g_mps2 = 9.81;
    p->acc_density = 0.007; p->grade_walk = 0.2; p->bias_walk = 1e-3; p->bias_prior_std = 0.05;
    p->use_model = use_model; p->model_force_density = 14.0; p->model_slip_gate = 0.03; p->wheel_density = 0.0028;
    p->free_wheel_torque_Nm = 20.0; p->wheel_settle_s = 0.3; p->fit_slip_std = 0.01; p->warmup_s = 1e9;
    p->fr.r_w_m = 0.282; p->fr.J_w_kgm2 = 3.264; p->fr.f_roll = 0.015; p->fr.v_roll_eps_mps = 0.1;
    p->fr.v_slip_eps_mps = 0.1; p->fr.mu_prior = 0.5; p->fr.mu_prior_std = 0.5; p->fr.mu_noise = 0.05;
    p->fr.window_s = 0.01; p->fr.memory_s = 0.3; p->fr.mu_lo = 0.05; p->fr.mu_hi = 1.5; p->fr.B_model = 25.0;
    p->fr.C_model = 1.5;
}

/* Stage `observer` with a braked rear wheel: the car cruises at 10 m/s (accelerometer exact), the rear
 * wheel reads 8 m/s while its brakes carry 100 N*m and for 0.2 s after they release (it spins back up), then
 * 10 m/s again. The wheel is not taken for the car's speed while braked nor within wheel_settle after. */
static void test_observer_braked_wheel(void)
{
    op_observer_params p;
    op_observer_state s;
    op_meas m;
    op_knowledge k;
    const double r = 0.282, v = 10.0;
    double worst = 0.0;
    long i;
    observer_defaults(&p, 0);
    op_observer_reset(&p, &s);
    memset(&m, 0, sizeof m);
    for (i = 0; i <= 400; ++i) { /* 4 s at 10 ms: braked from 1 s to 2 s, the wheel slow until 2.2 s */
        const double t = 0.01 * i;
        const int braked = t >= 1.0 && t < 2.0, slow = t >= 1.0 && t < 2.2;
        m.t_s = t;
        m.omega_f_radps = v / r;
        m.omega_r_radps = (slow ? 8.0 : v) / r;
        m.a_mps2 = 0.0;
        m.T_hub_Nm = 50.0;
        m.T_brake_r_Nm = braked ? 100.0 : 0.0;
        m.x_m = m.v_mps = NAN;
        op_observer_step(&p, &s, &m, &k);
        if (fabs(k.v_mps - v) > worst) worst = fabs(k.v_mps - v);
        if (t > 1.05 && t < 2.2) CHECK(!s.wheel_used);
    }
    CHECK(worst < 0.01);
    CHECK(s.wheel_used); /* and the wheel is used again once it rolls */
}

/* One step of the observer in closed form: from its reset (P = diag(1, 1, bias_prior^2)), the prediction over
 * dt (F = [[1, -dt, -dt], [0, 1, 0], [0, 0, 1]], Q = diag(acc^2 dt / 2, grade_walk^2 dt, bias_walk^2 dt)) and the
 * powertrain model's update (h = [0, k, 1 + k], R = (density / m)^2 / (2 dt) + acc^2 / (2 dt)), the rear wheel
 * braked (not a measurement): the bias variance after the step is the scalar Kalman update's, at 10 and 1 ms. */
static void test_observer_model_update_closed_form(void)
{
    int d;
    for (d = 0; d < 2; ++d) {
        const double dt = d == 0 ? 0.01 : 0.001;
        op_observer_params p;
        op_observer_state s;
        op_meas m;
        op_knowledge k;
        double P[9], h[3], Ph[3], S, R, kk, sm, want;
        int i;
        observer_defaults(&p, 1);
        op_observer_reset(&p, &s);
        memset(&m, 0, sizeof m);
        m.omega_f_radps = m.omega_r_radps = 10.0 / 0.282;
        m.T_hub_Nm = 100.0;
        m.T_brake_r_Nm = 100.0; /* the rear wheel is braked: no wheel update */
        m.x_m = m.v_mps = NAN;
        m.t_s = 0.0;
        op_observer_step(&p, &s, &m, &k); /* the first sample only starts the filter */
        m.t_s = dt;
        op_observer_step(&p, &s, &m, &k);
        /* the prediction from P0 = diag(1, 1, b2) */
        {
            const double b2 = p.bias_prior_std * p.bias_prior_std;
            memset(P, 0, sizeof P);
            P[0] = 1.0 + dt * dt * (1.0 + b2) + 0.5 * p.acc_density * p.acc_density * dt;
            P[1] = P[3] = -dt;
            P[2] = P[6] = -dt * b2;
            P[4] = 1.0 + p.grade_walk * p.grade_walk * dt;
            P[8] = b2 + p.bias_walk * p.bias_walk * dt;
        }
        kk = 2.0 * p.fr.J_w_kgm2 / (p.fr.r_w_m * p.fr.r_w_m * p.m_kg);
        h[0] = 0.0; h[1] = kk; h[2] = 1.0 + kk;
        sm = p.model_force_density / p.m_kg;
        R = 0.5 * sm * sm / dt + 0.5 * p.acc_density * p.acc_density / dt;
        for (i = 0; i < 3; ++i) Ph[i] = P[3 * i] * h[0] + P[3 * i + 1] * h[1] + P[3 * i + 2] * h[2];
        S = h[0] * Ph[0] + h[1] * Ph[1] + h[2] * Ph[2] + R;
        want = P[8] - Ph[2] * Ph[2] / S;
        CHECK_NEAR(s.P[8], want, 1e-12 * want);
        CHECK(!s.wheel_used);
    }
}

/* The observer's tuning is physical: the same readings at 10 ms and at 1 ms leave the filter as sure of the
 * speed and of the bias (its variances after 5 s agree within 15 %), the wheel's and the powertrain model's
 * noise being densities. */
static void test_observer_tick_independent(void)
{
    int quiet;
    /* twice: with the accelerometer's noise, and with almost none (then the powertrain model's own density
     * alone sets how much its samples weigh) */
    for (quiet = 0; quiet < 2; ++quiet) {
    double Pv[2], Pb[2];
    int d;
    for (d = 0; d < 2; ++d) {
        const double dt = d == 0 ? 0.01 : 0.001;
        op_observer_params p;
        op_observer_state s;
        op_meas m;
        op_knowledge k;
        long i, n = (long)(5.0 / dt + 0.5);
        observer_defaults(&p, 1);
        if (quiet) p.acc_density = 1e-5;
        op_observer_reset(&p, &s);
        memset(&m, 0, sizeof m);
        for (i = 0; i <= n; ++i) {
            m.t_s = dt * i;
            m.omega_f_radps = m.omega_r_radps = 10.0 / 0.282;
            m.a_mps2 = 0.0;
            m.T_hub_Nm = 100.0;
            m.x_m = m.v_mps = NAN;
            op_observer_step(&p, &s, &m, &k);
        }
        Pv[d] = sqrt(s.P[0]);
        Pb[d] = sqrt(s.P[8]);
    }
    CHECK_NEAR(Pv[1], Pv[0], 0.15 * Pv[0]);
    CHECK_NEAR(Pb[1], Pb[0], 0.15 * Pb[0]);
    }
}

/* Stage `observer`: on readings the model's own plant produces (a constant torque up a 3 % grade,
 * accelerometer bias 0.05 m/s^2, exact wheels), the filter finds the speed, and with the powertrain
 * model it tells the bias from the grade; without it the bias reads as grade (bias / g). */
static void test_observer(void)
{
    int use;
    for (use = 0; use < 2; ++use) {
        op_observer_params p;
        op_observer_state s;
        op_meas m;
        op_knowledge k;
        const double mass = 1346.0, r = 0.282, J = 3.264, g = 9.81, th = atan(0.03), bias = 0.05, T = 600.0;
        const double f_roll = 0.015, ka = 0.5 * 1.2 * 0.3 * 2.2, kw = 2.0 * J / (r * r * mass);
        double v = 10.0;
        long i;
        memset(&p, 0, sizeof p);
        p.m_kg = mass; p.lf_m = 1.2; p.lr_m = 1.5; p.h_cg_m = 0.5; p.h_a_m = 0.6; p.cd = 0.3; p.area_m2 = 2.2;
        p.rho_kgpm3 = 1.2; p.g_mps2 = g;
        p.acc_density = 0.007; p.grade_walk = 0.3; p.bias_walk = 1e-3; p.bias_prior_std = 0.1;
        p.use_model = use; p.model_force_density = 7.0; p.model_slip_gate = 0.05; p.wheel_density = 0.0028;
        p.free_wheel_torque_Nm = 20.0; p.wheel_settle_s = 0.3; p.fit_slip_std = 0.01;
        p.warmup_s = 1e9;
        p.fr.r_w_m = r; p.fr.J_w_kgm2 = J; p.fr.f_roll = f_roll; p.fr.v_roll_eps_mps = 0.1; p.fr.v_slip_eps_mps = 0.1;
        p.fr.mu_prior = 0.5; p.fr.mu_prior_std = 0.5; p.fr.mu_noise = 0.05; p.fr.window_s = 0.01; p.fr.memory_s = 0.3; p.fr.mu_lo = 0.05;
        p.fr.mu_hi = 1.5; p.fr.B_model = 25.0; p.fr.C_model = 1.5;
        op_observer_reset(&p, &s);
        memset(&m, 0, sizeof m);
        for (i = 0; i <= 3000; ++i) { /* 30 s */
            const double u = r * (v / r) / 0.1, ss = u / sqrt(1.0 + u * u);
            const double roll = f_roll * mass * g * cos(th) * cos(th) * ss;
            const double a = ((T / r - roll - ka * v * v) / mass - g * sin(th)) / (1.0 + kw); /* Eqs 1, 3 */
            m.t_s = 0.01 * i;
            m.omega_f_radps = m.omega_r_radps = v / r;
            m.a_mps2 = a + g * sin(th) + bias;
            m.T_hub_Nm = T;
            m.x_m = m.v_mps = NAN;
            op_observer_step(&p, &s, &m, &k);
            if (i == 3000) {
                CHECK_NEAR(k.v_mps, v, 1e-3);
                if (use) {
                    CHECK_NEAR(k.grade_rad, th, 0.1 * bias / g); /* a tenth of what the bias would read as */
                    CHECK_NEAR(k.a_mps2, a, 0.1 * bias);
                } else {
                    CHECK_NEAR(k.grade_rad, asin(sin(th) + bias / g), 0.05 * bias / g);
                }
            }
            v += 0.01 * a;
        }
    }
}

/* Stage `motor`: torque up to the base speed, constant power above, regen tapering with the state of
 * charge, none from a full battery, no drive from an empty one; the battery's energy of a constant
 * power is P t exactly (trapezoid), the state of charge follows it. */
static void test_motor(void)
{
    op_motor_params p;
    op_motor_state s;
    op_act_input in;
    op_act_output out;
    int k;
    const double wb = 80e3 / 2500.0; /* base speed [rad/s] */
    memset(&p, 0, sizeof p);
    p.T_max_Nm = 2500.0; p.T_min_Nm = -2000.0; p.omega_max_radps = 200.0; p.P_drive_W = 80e3;
    p.P_regen_W = 50e3; p.eta = 0.9; p.cap_kWh = 40.0; p.soc0 = 0.8; p.soc_taper = 0.9; p.P_aux_W = 300.0;
    CHECK(op_motor_limit(&p, 3000.0, 0.5 * wb, 0.5) == 2500.0);          /* the range below the base speed */
    CHECK_NEAR(op_motor_limit(&p, 3000.0, 2.0 * wb, 0.5), 1250.0, 1e-9); /* P / omega above it */
    CHECK(op_motor_limit(&p, 1000.0, 2.0 * wb, 0.5) == 1000.0);          /* inside: unchanged */
    CHECK_NEAR(op_motor_limit(&p, -3000.0, 50.0, 0.5), -1000.0, 1e-9);   /* regen: 50 kW / 50 rad/s */
    CHECK(op_motor_limit(&p, -3000.0, 10.0, 0.5) == -2000.0);            /* below the regen base speed: T_min */
    CHECK_NEAR(op_motor_limit(&p, -3000.0, 50.0, 0.95), -500.0, 1e-9);   /* half the acceptance at soc 0.95 */
    CHECK(op_motor_limit(&p, -3000.0, 50.0, 1.0) == 0.0);                /* a full battery takes nothing */
    CHECK(op_motor_limit(&p, 3000.0, 50.0, 0.0) == 0.0);                 /* an empty one gives nothing */
    CHECK(op_motor_limit(&p, 3000.0, 0.0, 0.0) == 2500.0);               /* at standstill no power flows */
    /* reverse: driving backwards is motoring, a positive torque while rolling back is regen */
    CHECK_NEAR(op_motor_limit(&p, -3000.0, -2.0 * wb, 0.5), -1250.0, 1e-9);
    CHECK_NEAR(op_motor_limit(&p, 3000.0, -50.0, 0.5), 1000.0, 1e-9);
    /* the speed limit of torque-limit still applies */
    CHECK(op_motor_limit(&p, 100.0, 200.0, 0.5) == 0.0);
    /* battery: 400 N m at 50 rad/s (20 kW) for 100 ticks of 10 ms: 1 s of 20 kW / 0.9 + 300 W */
    op_motor_stage.reset(&p, &s);
    in.T_req_Nm = 400.0; in.omega_f_radps = 50.0; in.T_hub_Nm = 400.0; in.dt_s = 0.01;
    for (k = 0; k <= 100; ++k) op_motor_stage.actuator(&p, &s, &in, &out);
    CHECK_NEAR(s.E_J, 20e3 / 0.9 + 300.0, 1e-6);
    CHECK_NEAR(out.P_batt_W, 20e3 / 0.9 + 300.0, 1e-9);
    CHECK_NEAR(out.soc, 0.8 - (20e3 / 0.9 + 300.0) / (40.0 * 3.6e6), 1e-15);
    CHECK(out.P_regen_W == 0.0);
    in.T_hub_Nm = -400.0;
    op_motor_stage.actuator(&p, &s, &in, &out);
    CHECK_NEAR(out.P_batt_W, -20e3 * 0.9 + 300.0, 1e-9);
    CHECK_NEAR(out.P_regen_W, 20e3 * 0.9, 1e-9);
    /* torque-limit has no motor model: the hub's mechanical power, no state of charge */
    {
        op_torque_limit_params tl = {2500.0, -2000.0, 200.0, 0, 1.0};
        op_torque_limit_state ts;
        op_torque_limit_stage.reset(&tl, &ts);
        op_torque_limit_stage.actuator(&tl, &ts, &in, &out);
        CHECK(out.P_batt_W == -20e3 && out.P_regen_W == 20e3 && isnan(out.soc));
    }
}

/* Stage `motor` with friction brakes (op_motor.h): the braking the motor cannot give goes to the
 * brakes, split front/rear, each axle within its share and the law's force bound, the rest to the
 * other axle; a first-order lag exact over the tick; regen fading at low speed made up by the brakes;
 * the brake hold and its release (hill-start assist). */
static void test_brakes(void)
{
    op_motor_params p;
    op_motor_state s;
    op_act_input in;
    op_act_output out;
    int k;
    const double a = 1.0 - exp(-0.01 / 0.05);
    memset(&p, 0, sizeof p);
    p.T_max_Nm = 2500.0; p.T_min_Nm = -2000.0; p.omega_max_radps = 200.0; p.P_drive_W = 80e3;
    p.P_regen_W = 50e3; p.eta = 0.9; p.cap_kWh = 40.0; p.soc0 = 1.0; p.soc_taper = 0.9; p.P_aux_W = 0.0;
    p.v_regen_min_mps = 1.0; p.T_brake_max_Nm = 4000.0; p.brake_front_share = 0.7; p.brake_lag_s = 0.05;
    p.T_brake_hold_Nm = 3000.0; p.v_brake_hold_mps = 0.05; p.brake_hold_ramp_s = 0.5; p.r_w_m = 0.282;
    CHECK(op_motor_stage.check(&p, 0) == OP_OK);
    memset(&in, 0, sizeof in);
    in.dt_s = 0.01; in.omega_f_radps = in.omega_r_radps = 50.0;
    in.Fmax_f_N = in.Fmax_r_N = NAN;
    /* a full battery: no regen, the brakes give all of it, 70/30, through the lag; the rear's command is its
     * share of what the front delivers (the front's brake at the tick before), so it never leads the front */
    in.T_req_Nm = -1000.0;
    op_motor_stage.reset(&p, &s);
    {
        double r = 0.0;
        for (k = 1; k <= 10; ++k) {
            const double f_prev = 700.0 * (1.0 - pow(1.0 - a, k - 1));
            op_motor_stage.actuator(&p, &s, &in, &out);
            CHECK(out.T_Nm == 0.0 && out.clipped == 1); /* the motor gives none of it: the brakes take over */
            CHECK_NEAR(out.T_brake_f_Nm, 700.0 * (1.0 - pow(1.0 - a, k)), 1e-9);
            r += a * (300.0 * f_prev / 700.0 - r);
            CHECK_NEAR(out.T_brake_r_Nm, r, 1e-9);
            CHECK(out.T_brake_r_Nm <= 300.0 / 700.0 * out.T_brake_f_Nm + 1e-12);
        }
        for (k = 0; k < 2000; ++k) {
        op_motor_stage.actuator(&p, &s, &in, &out);
        in.T_hub_Nm = out.T_Nm; /* a powertrain without lag: the hub gives what the motor is asked */
    }
        CHECK_NEAR(out.T_brake_r_Nm, 300.0, 1e-9); /* and reaches its split */
    }
    /* half full: regen 1000 N m at 50 rad/s; the bounds: the front's 2000 N (564 N m) already taken by
     * the regen, so the front's 500 N m deficit goes to the rear, bounded at 1000 N (282 N m) */
    p.soc0 = 0.5;
    in.T_req_Nm = -1500.0;
    in.Fmax_f_N = 2000.0; in.Fmax_r_N = 1000.0;
    op_motor_stage.reset(&p, &s);
    for (k = 0; k < 2000; ++k) {
        op_motor_stage.actuator(&p, &s, &in, &out);
        in.T_hub_Nm = out.T_Nm; /* a powertrain without lag: the hub gives what the motor is asked */
    }
    CHECK_NEAR(out.T_Nm, -1000.0, 1e-9);
    CHECK_NEAR(out.T_brake_f_Nm, 0.0, 1e-9);
    CHECK_NEAR(out.T_brake_r_Nm, 282.0, 1e-6);
    CHECK(out.clipped == 1);
    /* a law's rear request goes to the rear; without bounds the front deficit is split */
    in.Fmax_f_N = in.Fmax_r_N = NAN;
    in.T_rear_Nm = -200.0;
    op_motor_stage.reset(&p, &s);
    for (k = 0; k < 2000; ++k) {
        op_motor_stage.actuator(&p, &s, &in, &out);
        in.T_hub_Nm = out.T_Nm; /* a powertrain without lag: the hub gives what the motor is asked */
    }
    CHECK_NEAR(out.T_brake_f_Nm, 350.0, 1e-6);
    CHECK_NEAR(out.T_brake_r_Nm, 150.0 + 200.0, 1e-6);
    /* each axle within its share of brake_torque_max; what one cannot take goes to the other */
    in.T_rear_Nm = -1100.0;
    in.T_req_Nm = -1000.0 - 1000.0; /* 1000 N m of deficit: 700 front, 300 + 1100 rear > 1200 */
    op_motor_stage.reset(&p, &s);
    for (k = 0; k < 2000; ++k) {
        op_motor_stage.actuator(&p, &s, &in, &out);
        in.T_hub_Nm = out.T_Nm; /* a powertrain without lag: the hub gives what the motor is asked */
    }
    CHECK_NEAR(out.T_brake_r_Nm, 1200.0, 1e-6);
    CHECK_NEAR(out.T_brake_f_Nm, 700.0 + 200.0, 1e-6);
    /* regen fades below regen_min_speed of rim speed: at 0.5 m/s half of it, the brakes make up the rest */
    in.T_rear_Nm = 0.0;
    in.T_req_Nm = -500.0;
    in.omega_f_radps = in.omega_r_radps = 0.5 / 0.282;
    op_motor_stage.reset(&p, &s);
    for (k = 0; k < 2000; ++k) {
        op_motor_stage.actuator(&p, &s, &in, &out);
        in.T_hub_Nm = out.T_Nm; /* a powertrain without lag: the hub gives what the motor is asked */
    }
    CHECK_NEAR(out.T_Nm, -250.0, 1e-9);
    CHECK_NEAR(out.T_brake_f_Nm, 175.0, 1e-6);
    CHECK_NEAR(out.T_brake_r_Nm, 75.0, 1e-6);
    /* EBD: a rear wheel 1.5 % slower than the front (ebd_slip 0.01: full at 1 %, none at 2 %) gets half its share */
    p.ebd_slip = 0.01;
    in.T_req_Nm = -1500.0;
    in.T_rear_Nm = 0.0;
    in.omega_f_radps = 50.0;
    in.omega_r_radps = 0.985 * 50.0;
    op_motor_stage.reset(&p, &s);
    for (k = 0; k < 2000; ++k) {
        op_motor_stage.actuator(&p, &s, &in, &out);
        in.T_hub_Nm = out.T_Nm;
    }
    {
        const double rear_full = 0.3 * 500.0; /* the deficit beyond regen's 1000 N m, split 70/30 */
        CHECK_NEAR(out.T_brake_r_Nm, 0.5 * rear_full, 1e-6);
        in.omega_r_radps = 0.975 * 50.0; /* 2.5 % slower: none */
        for (k = 0; k < 2000; ++k) op_motor_stage.actuator(&p, &s, &in, &out);
        CHECK_NEAR(out.T_brake_r_Nm, 0.0, 1e-6);
    }
    p.ebd_slip = 0.0;
    in.omega_f_radps = in.omega_r_radps = 0.5 / 0.282;
    in.T_req_Nm = -500.0;
    /* a positive torque while rolling back is a hill start, not regen: not faded */
    in.T_req_Nm = 500.0;
    in.omega_f_radps = -0.1;
    op_motor_stage.actuator(&p, &s, &in, &out);
    CHECK(out.T_Nm == 500.0);
    /* the hold: the brakes clamp (70/30), the motor rests; released once the hub gives 90 % of the request */
    in.omega_f_radps = in.omega_r_radps = 0.0;
    in.hold = 1;
    in.T_req_Nm = 550.0;
    op_motor_stage.reset(&p, &s);
    for (k = 0; k < 2000; ++k) {
        op_motor_stage.actuator(&p, &s, &in, &out);
        in.T_hub_Nm = out.T_Nm; /* a powertrain without lag: the hub gives what the motor is asked */
    }
    CHECK(out.T_Nm == 0.0 && out.clipped == 1 && s.held == 1);
    CHECK_NEAR(out.T_brake_f_Nm, 2100.0, 1e-6);
    CHECK_NEAR(out.T_brake_r_Nm, 900.0, 1e-6);
    in.hold = 0;
    in.T_hub_Nm = 100.0;
    op_motor_stage.actuator(&p, &s, &in, &out);
    CHECK(out.T_Nm == 550.0 && s.held == 1 && out.T_brake_f_Nm > 2099.0); /* the motor builds under the brakes */
    in.T_hub_Nm = 0.9 * 550.0;
    op_motor_stage.actuator(&p, &s, &in, &out);
    CHECK(s.held == 0);
    CHECK_NEAR(out.T_brake_f_Nm, 2100.0 * (1.0 - a), 1e-6); /* released through the lag */
    /* brake_hold beyond what the brakes give is refused */
    p.T_brake_hold_Nm = 5000.0;
    CHECK(op_motor_stage.check(&p, 0) == OP_ERR_BAD_INPUT);
    printf("brakes: blending, bounds, lag, fade and hold checked\n");
}

/* A driver's demand: FCTS passes it inside +-F_max and asks for the bound's torque (Eq. 3) beyond it,
 * flagged saturated; FC and raw pass it; a zeroed input (demand 0) tracks the reference as before. */
static void test_arbitrate(void)
{
    op_fcts_params p = table1_fcts();
    op_fcts_state s;
    op_ctrl_input in;
    op_ctrl_output out;
    op_real Fmax;
    memset(&in, 0, sizeof in);
    in.k.v_mps = 20.0; in.k.omega_f_radps = 20.0 / p.model.r_w_m; in.k.Fz_f_N = 5000.0; in.k.Fa_N = 200.0;
    in.k.Fx_r_N = -100.0; in.k.grade_rad = 0.0; in.dt_s = 0.01;
    in.x_ref_m = in.v_ref_mps = in.a_ref_mps2 = NAN;
    in.demand = 1;
    Fmax = p.cap.mu_usable * 5000.0;
    op_fcts_reset(&p, &s);
    in.T_dem_Nm = 100.0; /* well inside */
    op_fcts_stage.controller(&p, &s, &in, &out);
    CHECK(out.T_req_Nm == 100.0 && out.saturated == 0 && out.error == 0.0 && out.Fmax_N == Fmax);
    in.T_dem_Nm = -3000.0; /* beyond -F_max r */
    op_fcts_stage.controller(&p, &s, &in, &out);
    CHECK(out.saturated == 1 && out.Fxf_cmd_N == -Fmax);
    /* an actuator without rear brakes: nothing asked of the rear, the front at its bound */
    CHECK(out.T_rear_Nm == 0.0);
    CHECK_NEAR(out.T_req_Nm, op_inverse_torque(&p.model, -Fmax, 5000.0, 0.0, in.k.omega_f_radps,
                                               (-Fmax - out.F_N) / p.model.m_kg), 1e-9);
    in.brake_rear = 1;
    op_fcts_stage.controller(&p, &s, &in, &out);
    {
        /* the rear: the same friction on F_zr = m g - F_zf; what the front cannot carry, within its bound;
         * the front's torque with the whole car's deceleration (the rear's braking included) */
        const op_real lo = op_inverse_torque(&p.model, -Fmax, 5000.0, 0.0, in.k.omega_f_radps,
                                             (-Fmax - out.F_N) / p.model.m_kg);
        const op_real Fmax_r = p.cap.mu_usable * (p.model.m_kg * p.model.g_mps2 - 5000.0);
        /* the demand's force beyond the front's bound, as the rear brakes' torque r F (T affine in F, Eq. 3) */
        const op_real jr = p.model.J_w_kgm2 / (p.model.m_kg * p.model.r_w_m);
        const op_real F_dem = -Fmax + (-3000.0 - lo) / (p.model.r_w_m + jr);
        const op_real T_rear = fmax(F_dem * p.model.r_w_m + Fmax * p.model.r_w_m, -Fmax_r * p.model.r_w_m);
        CHECK_NEAR(out.Fmax_r_N, Fmax_r, 1e-9);
        CHECK_NEAR(out.T_rear_Nm, T_rear, 1e-9);
        CHECK(out.T_rear_Nm < 0.0);
        CHECK_NEAR(out.T_req_Nm, op_inverse_torque(&p.model, -Fmax, 5000.0, 0.0, in.k.omega_f_radps,
                                                    (-Fmax - out.F_N + T_rear / p.model.r_w_m) / p.model.m_kg), 1e-9);
    }
    CHECK_NEAR(out.F_N, 100.0 + 200.0, 1e-9); /* the resistances: -F_xr + F_a */
    {
        op_raw_params rp;
        op_raw_state rs;
        op_raw_stage.reset(&rp, &rs);
        op_raw_stage.controller(&rp, &rs, &in, &out);
        CHECK(out.T_req_Nm == -3000.0 && isnan(out.Fmax_N));
        in.demand = 0;
        op_raw_stage.controller(&rp, &rs, &in, &out);
        CHECK(isnan(out.T_req_Nm)); /* nothing to pass: the run stops as non-finite, never silently 0 */
    }
}

/* The braking allocation of every law (op_ctrl_apply): the drive, or no rear brakes, is the front's alone; with a
 * bound the front first up to mu F_zf, the rear the rest up to mu F_zr; without one the front alone up to 0.15 g,
 * its share F_zf / (F_zf + 0.8 F_zr) beyond. The asymmetric laws equal Eqs 29 / 38 bit for bit when symmetric. */
static void test_allocation(void)
{
    const op_ctrl_model m = table1_model();
    op_grade_cache g;
    op_ctrl_input in;
    op_ctrl_output out;
    op_ctrl_demand d;
    const op_real Fzf = 6000.0, Fzr = m.m_kg * m.g_mps2 - Fzf, mu = 0.4;
    const op_real cmds[6] = {2000.0, -500.0, -0.1 * m.m_kg * m.g_mps2, -3000.0, -4500.0, -9000.0};
    int i, j;
    op_grade_cache_reset(&g);
    memset(&in, 0, sizeof in);
    in.k.v_mps = 20.0; in.k.omega_f_radps = 20.0 / m.r_w_m; in.k.Fz_f_N = Fzf; in.dt_s = 0.01;
    d.F_N = -1000.0; d.Fz_f_N = Fzf;
    for (j = 0; j < 2; ++j) {
        in.brake_rear = j;
        for (i = 0; i < 6; ++i) {
            const op_real F = cmds[i];
            /* bounded: the command within [lo, hi] (the laws clamp first), front first */
            op_real lo, hi, Fc;
            op_ctrl_bounds(&m, &g, &in, &d, mu, &lo, &hi);
            CHECK(hi == mu * Fzf);
            CHECK_NEAR(lo, -(mu * Fzf + (j ? mu * Fzr : 0.0)), 1e-9);
            Fc = F < lo ? lo : (F > hi ? hi : F);
            op_ctrl_apply(&m, &g, &in, &d, Fc, mu, &out);
            CHECK_NEAR(out.Fxf_cmd_N + out.T_rear_Nm / m.r_w_m, Fc, 1e-9); /* the force is all given */
            CHECK(out.T_rear_Nm <= 0.0 && out.Fxf_cmd_N >= -mu * Fzf - 1e-9);
            if (!j || Fc >= -mu * Fzf) CHECK(out.T_rear_Nm == 0.0); /* the front first */
            /* the rear's utilisation never above the front's */
            CHECK(-out.T_rear_Nm / m.r_w_m / Fzr <= fabs(out.Fxf_cmd_N) / Fzf + 1e-12);
            /* the front's torque: Eq. 3 with the whole car's acceleration */
            CHECK_NEAR(out.T_req_Nm, op_inverse_torque(&m, out.Fxf_cmd_N, Fzf, 0.0, in.k.omega_f_radps,
                                                       (Fc - d.F_N) / m.m_kg), 1e-9);
            /* unbounded */
            op_ctrl_apply(&m, &g, &in, &d, F, NAN, &out);
            CHECK(isnan(out.Fmax_N) && isnan(out.Fmax_r_N));
            CHECK_NEAR(out.Fxf_cmd_N + out.T_rear_Nm / m.r_w_m, F, 1e-9);
            if (!j || F >= -OP_BRAKE_Z_FRONT_ONLY * m.m_kg * m.g_mps2) {
                CHECK(out.T_rear_Nm == 0.0 && out.Fxf_cmd_N == F);
            } else {
                const op_real share = Fzf / (Fzf + OP_BRAKE_REAR_UTILISATION * Fzr);
                const op_real want = fmax(-F * share, OP_BRAKE_Z_FRONT_ONLY * m.m_kg * m.g_mps2);
                CHECK_NEAR(-out.Fxf_cmd_N, fmin(want, -F), 1e-9);
                /* the rear's utilisation at most 0.8 of the front's */
                CHECK(-out.T_rear_Nm / m.r_w_m / Fzr <= OP_BRAKE_REAR_UTILISATION * (-out.Fxf_cmd_N) / Fzf + 1e-12);
            }
        }
    }
    /* the rear axle driven (the loop's axle frame: 'f' is the driven rear, Fz_f its load): a braking law that knows
     * no friction keeps the car's rear's utilisation at 0.8 of the front's at every deceleration (ECE R13-H: the
     * rear never locks first), the free front's friction brakes take the rest; without them the rear takes it all */
    in.driven_rear = 1;
    for (j = 0; j < 2; ++j) {
        in.brake_rear = j;
        for (i = 0; i < 6; ++i) {
            const op_real F = cmds[i];
            op_ctrl_apply(&m, &g, &in, &d, F, NAN, &out);
            CHECK_NEAR(out.Fxf_cmd_N + out.T_rear_Nm / m.r_w_m, F, 1e-9);
            if (!j || F >= 0.0) {
                CHECK(out.T_rear_Nm == 0.0 && out.Fxf_cmd_N == F);
            } else {
                /* Fzf here is the driven rear's load, Fzr the front's */
                const op_real u_rear = -out.Fxf_cmd_N / Fzf, u_front = -out.T_rear_Nm / m.r_w_m / Fzr;
                CHECK_NEAR(u_rear, OP_BRAKE_REAR_UTILISATION * u_front, 1e-12);
                CHECK(out.Fxf_cmd_N < 0.0 && out.T_rear_Nm < 0.0);
            }
        }
    }
    in.driven_rear = 0;
    /* a motor on each axle: the force shared by the loads (equal utilisation: Mokhiamar and Abe 2004), each axle's
     * torque from its row of Eq. 3; braking without a bound keeps the rear's utilisation 0.8 of the front's; the
     * capacity is both axles', either way */
    in.drive_both = 1;
    in.k.omega_r_radps = 20.0 / m.r_w_m;
    for (i = 0; i < 6; ++i) {
        const op_real F = cmds[i];
        op_real lo, hi, Fr;
        op_ctrl_bounds(&m, &g, &in, &d, mu, &lo, &hi);
        CHECK_NEAR(hi, mu * (Fzf + Fzr), 1e-9);
        CHECK(lo == -hi);
        for (j = 0; j < 2; ++j) {
            const op_real mu_j = j ? mu : NAN;
            const op_real a_cmd = (F - d.F_N) / m.m_kg;
            op_ctrl_apply(&m, &g, &in, &d, F, mu_j, &out);
            /* the rear's force from its torque: the rear row of Eq. 3 with the same acceleration */
            Fr = (out.T_rear_Nm - m.J_w_kgm2 * a_cmd / m.r_w_m -
                  op_inverse_torque(&m, 0.0, Fzr, 0.0, in.k.omega_r_radps, 0.0)) / m.r_w_m;
            CHECK_NEAR(out.Fxf_cmd_N + Fr, F, 1e-9 * (1.0 + fabs(F)));
            if (F > 0.0 || j) CHECK_NEAR(out.Fxf_cmd_N / Fzf, Fr / Fzr, 1e-12 * (1.0 + fabs(F)));
            else CHECK_NEAR(Fr / Fzr, OP_BRAKE_REAR_UTILISATION * out.Fxf_cmd_N / Fzf, 1e-12 * (1.0 + fabs(F)));
            CHECK_NEAR(out.T_req_Nm, op_inverse_torque(&m, out.Fxf_cmd_N, Fzf, 0.0, in.k.omega_f_radps, a_cmd), 1e-9);
        }
    }
    in.drive_both = 0;
    /* Eq. 29 / 38 on a symmetric capacity: the asymmetric form bit for bit */
    for (i = -20; i <= 20; ++i) {
        const op_real F = 150.0 * i, Fmax = 2500.0;
        for (j = -3; j <= 3; ++j) {
            const op_real e = 0.7 * j;
            op_real g1, g2;
            int32_t s1, s2;
            CHECK(op_fcts_speed_force(F, Fmax, e, &g1, &s1) == op_fcts_speed_force_lh(F, -Fmax, Fmax, e, &g2, &s2));
            CHECK(g1 == g2 && s1 == s2);
            CHECK(op_fcts_position_force(F, Fmax, 2.0, e, 0.5 * e, &g1, &s1) ==
                  op_fcts_position_force_lh(F, -Fmax, Fmax, 2.0, e, 0.5 * e, &g2, &s2));
            CHECK(g1 == g2 && s1 == s2);
            /* the asymmetric law stays within its bounds */
            {
                const op_real x = op_fcts_speed_force_lh(F, -2.0 * Fmax, Fmax, e, 0, 0);
                CHECK(x <= Fmax * (1 + 1e-12) && x >= -2.0 * Fmax * (1 + 1e-12));
            }
        }
    }
}

static op_ctrl_capacity table1_capacity(void)
{
    op_ctrl_capacity c;
    memset(&c, 0, sizeof c);
    c.mu_usable = 0.45; c.mu_margin = 0.9; c.mu_conf_min = 0.3; c.mu_fallback = 0.1; c.slip_start = 0.6;
    c.release_slip = 0.08; c.slip_lead_s = 0.067; c.slip_rate_tau_s = 0.05; c.slip_recovery_s = 1.0;
    c.B_model = 25.0; c.C_model = 1.5; c.v_slip_eps_mps = 0.1;
    return c;
}

static op_pid_params table1_pid(void)
{
    op_pid_params p;
    memset(&p, 0, sizeof p);
    p.model = table1_model();
    p.mode = OP_MODE_SPEED; p.Kp_ps = 10.0; p.Ki_ps2 = 1.0; p.Tt_s = 0.5; p.Kx_ps = 3.0;
    p.cap = table1_capacity();
    return p;
}

/* The baselines' laws (pid.c, smc.c): the PID's feed-forward is Eq. 3 of the reference; its integral does not
 * integrate an error that pushes into a limit that held the last request, and a limit never drives it through
 * zero; the friction limit holds its force within mu F_zf; pid-tc's limit never exceeds the request; the
 * sliding mode's switching term is -m eta sat(s / phi) and its integral stops at a limit too. */
static void test_baselines(void)
{
    op_pid_params p = table1_pid();
    op_pid_state s;
    op_ctrl_input in = cruise_input();
    op_ctrl_output out;
    const op_real m = p.model.m_kg, r = p.model.r_w_m;
    int k;
    /* no error, no history: the request is the inverse dynamics of m a_ref + the resistances */
    in.a_ref_mps2 = 1.0;
    op_pid_reset(&p, &s);
    op_pid_step(&p, &s, &in, &out);
    CHECK_NEAR(out.F_N, 80.0 + 330.0 + m * 1.0, 1e-9);
    CHECK_NEAR(out.T_req_Nm, op_inverse_torque(&p.model, out.F_N, 5000.0, 0.0, in.k.omega_f_radps, 1.0), 1e-9);
    CHECK(isnan(out.Fmax_N) && out.T_rear_Nm == 0.0);
    /* a speed error integrates while nothing holds the request */
    in.v_ref_mps = 21.0;
    in.T_applied_Nm = out.T_req_Nm;
    op_pid_reset(&p, &s);
    s.T_prev_Nm = out.T_req_Nm;
    op_pid_step(&p, &s, &in, &out);
    CHECK_NEAR(s.I_mps2, p.Ki_ps2 * 1.0 * in.dt_s, 1e-12);
    /* the actuator held the last request (applied 500 N m below it): no integration of the error that pushes
     * into it, and a positive integral bleeds towards zero, never past it */
    for (k = 0; k < 1000; ++k) {
        in.T_applied_Nm = s.T_prev_Nm - 500.0;
        op_pid_step(&p, &s, &in, &out);
        CHECK(s.I_mps2 >= 0.0 && s.I_mps2 <= p.Ki_ps2 * 1.0 * in.dt_s + 1e-15);
    }
    CHECK(s.I_mps2 == 0.0);
    /* the other direction: a braking request held, the error negative, no windup below zero */
    in.v_ref_mps = 15.0;
    op_pid_reset(&p, &s);
    for (k = 0; k < 1000; ++k) {
        in.T_applied_Nm = s.T_prev_Nm + 500.0;
        op_pid_step(&p, &s, &in, &out);
    }
    CHECK(s.I_mps2 == 0.0);
    /* the friction limit: the force within [-mu F_zf, mu F_zf] (no rear brakes), the request Eq. 3 of it */
    p.friction_limit = 1;
    for (k = -2; k <= 2; ++k) {
        in.v_ref_mps = 20.0 + 10.0 * k;
        op_pid_reset(&p, &s);
        op_pid_step(&p, &s, &in, &out);
        CHECK(fabs(out.Fxf_cmd_N) <= 0.45 * 5000.0 * (1 + 1e-12));
        CHECK_NEAR(out.Fmax_N, 0.45 * 5000.0, 1e-9);
        if (k != 0) CHECK(out.saturated == 1 && s.F_cut_N * k > 0.0);
    }
    p.friction_limit = 0;
    {
        /* pid-tc: with the slip beyond its target the torque is held below the PID's request, never above */
        op_pid_tc_params tp;
        op_pid_tc_state ts;
        memset(&tp, 0, sizeof tp);
        tp.pid = p;
        tp.slip_target = 0.04; tp.Kp_slip_Nm = 1e4; tp.Ki_slip_Nmps = 1e5; tp.lead_s = 0.0;
        tp.tc_slip_rate_tau_s = 0.05; tp.tc_v_slip_eps_mps = 0.1;
        op_real T_first = NAN;
        op_pid_tc_stage.reset(&tp, &ts);
        in = cruise_input();
        in.v_ref_mps = 30.0;
        in.k.omega_f_radps = 1.2 * 20.0 / r; /* the wheel spins: slip about 0.17 */
        for (k = 0; k < 50; ++k) {
            op_ctrl_output pid_only;
            op_pid_state ps = ts.pid;
            op_pid_step(&tp.pid, &ps, &in, &pid_only);
            op_pid_tc_stage.controller(&tp, &ts, &in, &out);
            CHECK(out.T_req_Nm >= 0.0 && out.T_req_Nm <= pid_only.T_req_Nm + 1e-9);
            CHECK(ts.T_lim_Nm <= fabs(pid_only.T_req_Nm) + 1e-9);
            if (k == 0) T_first = out.T_req_Nm;
            in.T_applied_Nm = out.T_req_Nm;
        }
        /* the limit falls at Ki times the excess (about 0.13) per second while the slip stays beyond the target */
        CHECK(out.saturated == 1 && out.T_req_Nm < T_first - 40.0 * tp.Ki_slip_Nmps * 0.1 * in.dt_s);
    }
    {
        /* the sliding mode: outside the layer the switching term is -m eta sign(s) */
        op_smc_params sp;
        op_smc_state ss;
        memset(&sp, 0, sizeof sp);
        sp.model = table1_model();
        sp.mode = OP_MODE_SPEED; sp.lambda_ps = 5.0; sp.eta_mps2 = 5.0; sp.phi = 1.0;
        sp.cap = table1_capacity();
        op_smc_stage.reset(&sp, &ss);
        in = cruise_input();
        in.v_ref_mps = 25.0; /* e = -5 m/s: s = -5, outside the layer */
        op_smc_stage.controller(&sp, &ss, &in, &out);
        CHECK_NEAR(out.F_N, 80.0 + 330.0 + m * (0.0 - 5.0 * (-5.0)) + m * 5.0, 1e-6);
        CHECK(out.saturated == 1 && ss.I_m == 0.0); /* the integral only inside the layer */
        /* inside the layer a held request stops the integral where the error pushes into the limit */
        in.v_ref_mps = 20.5;
        op_smc_stage.reset(&sp, &ss);
        op_smc_stage.controller(&sp, &ss, &in, &out);
        CHECK(ss.I_m < 0.0);
        {
            const op_real I1 = ss.I_m;
            in.T_applied_Nm = ss.T_prev_Nm - 300.0;
            op_smc_stage.controller(&sp, &ss, &in, &out);
            CHECK(ss.I_m == I1);
        }
    }
}

/* The pedal map: the hold stops rolling back (a spring to the furthest point) and never pulls back. */
static void test_pedal_hold(void)
{
    op_pedal_map_params p;
    op_pedal_map_state s;
    op_driver_input in;
    op_driver_output out;
    const double mr = 1346.0 * 0.282, th = atan(0.15);
    memset(&p, 0, sizeof p);
    p.m_kg = 1346.0; p.r_w_m = 0.282; p.g_mps2 = 9.81; p.T_drive_Nm = 2500.0; p.a_regen_mps2 = 2.0;
    p.p0_lo = 0.15; p.p0_hi = 0.3; p.v_coast_mps = 30.0; p.deadband = 0.02; p.gamma_drive = 1.5; p.gamma_regen = 1.0;
    p.v_fade_mps = 2.0; p.a_creep_mps2 = 0.3; p.v_creep_mps = 1.5; p.v_hold_mps = 0.3; p.w_hold_radps = 3.0;
    p.jerk_max_mps3 = 2.5;
    CHECK(op_pedal_map_stage.check(&p, 0) == OP_OK);
    op_pedal_map_stage.reset(&p, &s);
    memset(&in, 0, sizeof in);
    in.dt_s = 0.01; in.pedal = 0.0; in.k.grade_rad = th; in.k.v_mps = 0.1; in.k.x_m = 5.0;
    in.k.omega_f_radps = 0.1 / 0.282;
    op_pedal_map_stage.driver(&p, &s, &in, &out);
    CHECK(out.demand == 1 && s.hold == 1 && isnan(out.v_ref_mps));
    CHECK_NEAR(out.T_dem_Nm, mr * (9.81 * sin(th) - 2.0 * 3.0 * 0.1), 1e-9);
    in.k.v_mps = 0.0; in.k.x_m = 5.2; /* moved on: the point moves with it, no pull back */
    op_pedal_map_stage.driver(&p, &s, &in, &out);
    CHECK_NEAR(out.T_dem_Nm, mr * 9.81 * sin(th), 1e-9);
    in.k.x_m = 5.19; /* rolled back 1 cm: the spring pushes forward */
    op_pedal_map_stage.driver(&p, &s, &in, &out);
    CHECK_NEAR(out.T_dem_Nm, mr * (9.81 * sin(th) + 9.0 * 0.01), 1e-9);
    /* the fade on a grade ends at the grade's holding torque where the demand asks to stop against it */
    {
        const double Tg_dn = -300.0, Tg_up = 400.0;
        CHECK_NEAR(op_pedal_regen_fade_to(&p, -700.0, 1.0, Tg_dn), -300.0 + (-400.0) * 0.5, 1e-12); /* downhill */
        CHECK_NEAR(op_pedal_regen_fade_to(&p, -700.0, 0.0, Tg_dn), -300.0, 1e-12);  /* at rest: holds the grade */
        CHECK(op_pedal_regen_fade_to(&p, -200.0, 0.5, Tg_dn) == -200.0);            /* asks less than the grade */
        CHECK_NEAR(op_pedal_regen_fade_to(&p, -700.0, 1.0, Tg_up), 400.0 - 1100.0 * 0.5, 1e-12); /* uphill */
        CHECK_NEAR(op_pedal_regen_fade_to(&p, -700.0, -1.0, Tg_up), 400.0 + 1100.0 * 0.5, 1e-12); /* rolling back */
        CHECK(op_pedal_regen_fade_to(&p, -700.0, 1.0, 0.0) == op_pedal_regen_fade(&p, -700.0, 1.0)); /* flat */
        CHECK(op_pedal_regen_fade_to(&p, 300.0, 1.0, Tg_dn) == 300.0);              /* drive: unchanged */
    }
    CHECK(fabs(op_pedal_map_inverse(&p, op_pedal_map_torque(&p, 0.7, 10.0), 10.0) - 0.7) < 1e-12);
    CHECK(fabs(op_pedal_map_inverse(&p, op_pedal_map_torque(&p, 0.05, 10.0), 10.0) - 0.05) < 1e-12);
}

int main(void)
{
    test_fcts_speed();
    test_fcts_position();
    test_fc();
    test_inverse_torque();
    test_ctrl_step();
    test_torque_limit();
    test_registry();
    test_ideal();
    test_capacity_share();
    test_friction_estimator();
    test_vehicle_sensors();
    test_gauss();
    test_sensor_long_delays();
    test_fcts_fallback();
    test_friction_fit_window();
    test_friction_fit_rear_axle();
    test_friction_fit_in_a_curve();
    test_curve_speed_limit();
    test_observer_braked_wheel();
    test_observer_tick_independent();
    test_observer_model_update_closed_form();
    test_acc_noise_density();
    test_observer();
    test_motor();
    test_brakes();
    test_arbitrate();
    test_allocation();
    test_baselines();
    test_pedal_hold();
    OP_TEST_DONE();
}
