/* Plant block: Eqs 1-6, 9, closed-form load transfer (docs/paper-notes.md 2), aero (Eq. 2),
 * rolling resistance (docs/paper-notes.md 4), analytic Jacobian, powertrain (Eq. 10) and the
 * actuator limits. */
#include "onepedal/op_plant.h"

#include "op_test.h"
#include "op_test_params.h"

/* Build a state with the given speed, slips (of op_tire_slip) and hub torque. */
static void make_state(const op_vehicle_params *vp, double v, double sf, double sr, double T,
                       double y[OP_NX])
{
    y[OP_X] = 123.0;
    y[OP_V] = v;
    y[OP_WF] = op_test_vrw_for_slip(v, sf, vp->v_slip_eps_mps) / vp->r_w_m;
    y[OP_WR] = op_test_vrw_for_slip(v, sr, vp->v_slip_eps_mps) / vp->r_w_m;
    y[OP_T] = T;
    y[OP_DT] = 0.0;
    y[OP_T2] = 0.0; /* one motor */
    y[OP_DT2] = 0.0;
}

/* (a) Eq. 1, Eqs 4-5, Eq. 6, Eq. 3 at states with given slips. */
static void test_load_transfer(void)
{
    const op_vehicle_params vp = op_test_vehicle();
    const op_powertrain_params pt = op_test_powertrain();
    op_plant_model pm;
    const double vs[] = {0.7, 5.0, 20.0, 38.0};
    const double ss[] = {-0.15, -0.03, 0.0, 0.02, 0.12};
    const double grades[] = {-0.2, 0.0, 0.19};
    const double winds[] = {0.0, 8.0, -4.0};
    const double m = vp.m_kg, g = vp.g_mps2, L = vp.lf_m + vp.lr_m, r = vp.r_w_m;
    int iv, ia, ib, ig, iw;
    op_plant_init(&pm, &vp, &pt, 0.0);
    for (iv = 0; iv < 4; ++iv)
    for (ia = 0; ia < 5; ++ia)
    for (ib = 0; ib < 5; ++ib)
    for (ig = 0; ig < 3; ++ig)
    for (iw = 0; iw < 3; ++iw) {
        const op_env env = op_test_env(grades[ig], winds[iw]);
        const double th = grades[ig], sth = sin(th), cth = cos(th);
        double y[OP_NX], dy[OP_NX];
        op_plant_out o;
        make_state(&vp, vs[iv], ss[ia], ss[ib], 400.0, y);
        op_plant_deriv(&pm, &env, y, 0.0, dy, &o, NULL);
        {
            const double a = o.a_mps2, Fa = o.Fa_N;
            const double scale = m * g; /* force scale of the residuals */
            /* given slips reached */
            CHECK_NEAR(o.slip_f, ss[ia], 1e-12);
            CHECK_NEAR(o.slip_r, ss[ib], 1e-12);
            /* Eq. 7 / Eq. 6 */
            {
                const op_tire_params tf = {vp.B_f, vp.C_f, vp.D_f};
                CHECK_NEAR(o.mu_f, op_tire_mu(&tf, 1.0, o.slip_f, NULL), 1e-15);
                CHECK_NEAR(o.Fx_f_N, o.mu_f * o.Fz_f_N, 1e-9 * scale);
                CHECK_NEAR(o.Fx_r_N, o.mu_r * o.Fz_r_N, 1e-9 * scale);
            }
            /* Eq. 1: m a = Fxf + Fxr - m g sin(th) - Fa */
            CHECK_NEAR(m * a, o.Fx_f_N + o.Fx_r_N - m * g * sth - Fa, 1e-9 * scale);
            /* Eqs 4-5 with the same a (the algebraic loop solved exactly) */
            CHECK_NEAR(o.Fz_f_N, (-m * vp.h_cg_m * (a + g * sth) - Fa * vp.h_a_m + m * g * vp.lr_m * cth) / L,
                       1e-9 * scale);
            CHECK_NEAR(o.Fz_r_N, (m * vp.h_cg_m * (a + g * sth) + Fa * vp.h_a_m + m * g * vp.lf_m * cth) / L,
                       1e-9 * scale);
            /* sum of loads */
            CHECK_NEAR(o.Fz_f_N + o.Fz_r_N, m * g * cth, 1e-9 * scale);
            /* Eq. 2 */
            CHECK_NEAR(Fa, op_aero_force(&vp, &env, y[OP_V]), 1e-12 * (1.0 + fabs(Fa)));
            /* Eq. 3 with rolling resistance r f Fz cos(th) s(r omega / v_eps) (docs/paper-notes.md 4) */
            {
                const double uf = r * y[OP_WF] / vp.v_roll_eps_mps, ur = r * y[OP_WR] / vp.v_roll_eps_mps;
                const double Rf = r * vp.f_roll * o.Fz_f_N * cth * uf / sqrt(1.0 + uf * uf);
                const double Rr = r * vp.f_roll * o.Fz_r_N * cth * ur / sqrt(1.0 + ur * ur);
                CHECK_NEAR(o.Froll_f_Nm, Rf, 1e-9 * scale * r);
                CHECK_NEAR(o.Froll_r_Nm, Rr, 1e-9 * scale * r);
                CHECK_NEAR(dy[OP_WF], (y[OP_T] - r * o.Fx_f_N - Rf) / vp.J_w_kgm2, 1e-9 * scale * r / vp.J_w_kgm2);
                CHECK_NEAR(dy[OP_WR], (-r * o.Fx_r_N - Rr) / vp.J_w_kgm2, 1e-9 * scale * r / vp.J_w_kgm2);
            }
            CHECK(dy[OP_V] == a);
            CHECK(dy[OP_X] == y[OP_V]);
            /* the rolling torque opposes rotation */
            CHECK(o.Froll_f_Nm * y[OP_WF] >= 0.0);
            CHECK(o.Froll_r_Nm * y[OP_WR] >= 0.0);
        }
        /* the output struct and the Jacobian are optional and change nothing */
        {
            double dy2[OP_NX], jac[9];
            int i;
            op_plant_deriv(&pm, &env, y, 0.0, dy2, NULL, jac);
            for (i = 0; i < OP_NX; ++i) CHECK(dy2[i] == dy[i]);
        }
    }
}

/* (b) static loads on flat ground at rest, zero slip. */
static void test_static_loads(void)
{
    const op_vehicle_params vp = op_test_vehicle();
    const op_powertrain_params pt = op_test_powertrain();
    const op_env env = op_test_env(0.0, 0.0);
    const double m = vp.m_kg, g = vp.g_mps2, L = vp.lf_m + vp.lr_m;
    op_plant_model pm;
    double y[OP_NX] = {0, 0, 0, 0, 0, 0}, dy[OP_NX];
    op_plant_out o;
    op_plant_init(&pm, &vp, &pt, 0.0);
    op_plant_deriv(&pm, &env, y, 0.0, dy, &o, NULL);
    CHECK_NEAR(o.Fz_f_N, m * g * vp.lr_m / L, 1e-9 * m * g);
    CHECK_NEAR(o.Fz_r_N, m * g * vp.lf_m / L, 1e-9 * m * g);
    CHECK_NEAR(o.Fz_f_N, 1346.0 * 9.81 * 0.4, 1e-9 * m * g); /* 40 % on the front (docs/paper-notes.md 9) */
    CHECK(o.a_mps2 == 0.0);
    CHECK(o.Fa_N == 0.0);
    CHECK(o.slip_f == 0.0 && o.slip_r == 0.0);
    CHECK(dy[OP_WF] == 0.0 && dy[OP_WR] == 0.0);
    /* op_static_loads = Eqs 4-5 at dv/dt = 0 */
    {
        const double th = 0.1, Fa = 350.0;
        double ff, fr;
        op_static_loads(&vp, th, Fa, &ff, &fr);
        CHECK_NEAR(ff, (-m * vp.h_cg_m * g * sin(th) - Fa * vp.h_a_m + m * g * vp.lr_m * cos(th)) / L, 1e-9 * m * g);
        CHECK_NEAR(fr, (m * vp.h_cg_m * g * sin(th) + Fa * vp.h_a_m + m * g * vp.lf_m * cos(th)) / L, 1e-9 * m * g);
        CHECK_NEAR(ff + fr, m * g * cos(th), 1e-9 * m * g);
        op_static_loads(&vp, 0.0, 0.0, &ff, &fr);
        CHECK_NEAR(ff, m * g * vp.lr_m / L, 1e-9 * m * g);
    }
}

/* (c) aero force with sign. */
static void test_aero(void)
{
    const op_vehicle_params vp = op_test_vehicle();
    const op_powertrain_params pt = op_test_powertrain();
    const double ka = 0.5 * 1.225 * 0.335 * 2.0;
    op_plant_model pm;
    op_env env = op_test_env(0.0, 0.0);
    op_plant_init(&pm, &vp, &pt, 0.0);
    CHECK_REL(op_aero_force(&vp, &env, 20.0), ka * 400.0, 1e-14);
    CHECK_REL(op_aero_force(&vp, &env, -20.0), -ka * 400.0, 1e-14); /* reversing: drag acts forward */
    env.v_wind_mps = 30.0 / 3.6; /* head wind adds */
    CHECK_REL(op_aero_force(&vp, &env, 20.0), ka * (20.0 + 30.0 / 3.6) * (20.0 + 30.0 / 3.6), 1e-14);
    /* tail wind stronger than v: the air pushes the car forward, Fa < 0 */
    env.v_wind_mps = -15.0;
    env.aero_factor = 1.3;
    {
        const double Fa = op_aero_force(&vp, &env, 10.0);
        double y[OP_NX] = {0, 10.0, 10.0 / 0.282, 10.0 / 0.282, 0, 0}, dy[OP_NX];
        op_plant_out o;
        CHECK(Fa < 0.0);
        CHECK_REL(Fa, -0.5 * 1.225 * 0.335 * 2.0 * 1.3 * 25.0, 1e-14);
        op_plant_deriv(&pm, &env, y, 0.0, dy, &o, NULL);
        CHECK_REL(o.Fa_N, Fa, 1e-14);
        /* at zero slip the tires carry no force, so dv/dt = -Fa/m: the tail wind
         * pushes the car forward where calm air decelerates it */
        {
            op_env calm = op_test_env(0.0, 0.0);
            double dyc[OP_NX];
            op_plant_deriv(&pm, &calm, y, 0.0, dyc, NULL, NULL);
            CHECK(dy[OP_V] > dyc[OP_V]);
            CHECK_REL(dy[OP_V], -Fa / vp.m_kg, 1e-12);
            CHECK(dy[OP_V] > 0.0 && dyc[OP_V] < 0.0);
        }
    }
    env.v_wind_mps = -10.0; /* exactly the car speed: no relative air speed */
    env.aero_factor = 1.0;
    CHECK(op_aero_force(&vp, &env, 10.0) == 0.0);
}

/* (d) analytic 3x3 Jacobian vs central differences; structure of the rest. */
static void test_jacobian(void)
{
    op_vehicle_params vp = op_test_vehicle();
    const op_powertrain_params pt = op_test_powertrain();
    op_plant_model pm;
    unsigned long long seed = 12345ULL;
    int n, tested = 0;
    double worst = 0.0;
    for (n = 0; n < 3000; ++n) {
        const double v = 0.5 + 39.5 * op_test_rand(&seed);
        double sf = -0.2 + 0.4 * op_test_rand(&seed);
        double sr = -0.2 + 0.4 * op_test_rand(&seed);
        const double th = -0.2 + 0.4 * op_test_rand(&seed);
        const double wind = -5.0 + 10.0 * op_test_rand(&seed);
        const double T = -2000.0 + 4500.0 * op_test_rand(&seed);
        op_env env = op_test_env(th, wind);
        double y[OP_NX], dy[OP_NX], jac[9];
        int j, i;
        /* vary the tire and road too (every third state) */
        vp.D_f = (n % 3 == 0) ? 0.9 : 0.5;
        vp.C_r = (n % 3 == 1) ? 1.7 : 1.5;
        env.mu_scale = (n % 3 == 2) ? 0.6 : 1.0;
        env.aero_factor = (n % 3 == 2) ? 1.3 : 1.0;
        op_plant_init(&pm, &vp, &pt, 0.0);
        /* stay off the C0 kinks: slip branch switch (s = 0) and |v + wind| = 0 */
        if (fabs(sf) < 2e-3) sf = 2e-3;
        if (fabs(sr) < 2e-3) sr = -2e-3;
        if (fabs(v + wind) < 0.2) continue;
        make_state(&vp, v, sf, sr, T, y);
        op_plant_deriv(&pm, &env, y, 0.0, dy, NULL, jac);
        for (j = 0; j < 3; ++j) {
            const int col = 1 + j;
            const double h = 1e-7 * fabs(y[col]) + 1e-9;
            double yp[OP_NX], ym[OP_NX], fp[OP_NX], fm[OP_NX];
            for (i = 0; i < OP_NX; ++i) { yp[i] = y[i]; ym[i] = y[i]; }
            yp[col] += h;
            ym[col] -= h;
            op_plant_deriv(&pm, &env, yp, 0.0, fp, NULL, NULL);
            op_plant_deriv(&pm, &env, ym, 0.0, fm, NULL, NULL);
            for (i = 0; i < 3; ++i) {
                /* relative to the largest entry of the row */
                const double rowmax = fmax(fabs(jac[3 * i]), fmax(fabs(jac[3 * i + 1]), fabs(jac[3 * i + 2])));
                const double fd = (fp[1 + i] - fm[1 + i]) / (2.0 * h);
                const double err = fabs(jac[3 * i + j] - fd) / rowmax;
                if (err > worst) worst = err;
                if (err > 1e-5) {
                    CHECK_MSG(err <= 1e-5, jac[3 * i + j], fd);
                    fprintf(stderr, "  state v=%g sf=%g sr=%g th=%g wind=%g entry (%d,%d)\n", v, sf, sr, th, wind, i, j);
                }
            }
        }
        ++tested;
        /* the rest of the full Jacobian is constant: x and dT do not enter the
         * (v, omega_f, omega_r) rates; T enters omega_f' as 1/J only */
        {
            double y2[OP_NX], d2[OP_NX];
            for (i = 0; i < OP_NX; ++i) y2[i] = y[i];
            y2[OP_X] += 1000.0;
            y2[OP_DT] += 50.0;
            y2[OP_T] += 100.0;
            op_plant_deriv(&pm, &env, y2, 0.0, d2, NULL, NULL);
            CHECK(d2[OP_V] == dy[OP_V]);
            CHECK(d2[OP_WR] == dy[OP_WR]);
            CHECK_NEAR(d2[OP_WF] - dy[OP_WF], 100.0 / vp.J_w_kgm2, 1e-9);
        }
    }
    CHECK(tested > 2500);
    printf("jacobian: %d states, worst row-relative error %.3g\n", tested, worst);
}

/* (e) powertrain rows of Eq. 10 as a 2nd-order ODE. */
/* Friction brakes: at speed each one takes T_b / J off its wheel's rate (the smooth sign is 1 to 1e-6
 * at 1,000 times the stick speed) and nothing else; through standstill the Jacobian, with the brakes'
 * steep smooth sign, matches central differences. */
static void test_brakes(void)
{
    const op_vehicle_params vp = op_test_vehicle();
    const op_powertrain_params pt = op_test_powertrain();
    op_plant_model pm;
    op_env env = op_test_env(0.05, 0.0);
    double y[OP_NX], d0[OP_NX], d1[OP_NX];
    unsigned long long seed = 777ULL;
    int n, i, j;
    op_plant_out o;
    op_plant_init(&pm, &vp, &pt, 0.0);
    make_state(&vp, 10.0, -0.02, 0.0, -300.0, y);
    op_plant_deriv(&pm, &env, y, 0.0, d0, NULL, NULL);
    env.T_brake_f_Nm = 1000.0;
    env.T_brake_r_Nm = 400.0;
    op_plant_deriv(&pm, &env, y, 0.0, d1, &o, NULL);
    CHECK(d1[OP_V] == d0[OP_V] && d1[OP_X] == d0[OP_X] && d1[OP_T] == d0[OP_T]);
    CHECK_NEAR(d1[OP_WF] - d0[OP_WF], -1000.0 / vp.J_w_kgm2, 1e-6 * 1000.0 / vp.J_w_kgm2);
    CHECK_NEAR(d1[OP_WR] - d0[OP_WR], -400.0 / vp.J_w_kgm2, 1e-6 * 400.0 / vp.J_w_kgm2);
    CHECK(o.Fbrk_f_Nm > 0.0 && o.Fbrk_r_Nm > 0.0); /* opposing forward rotation */
    for (n = 0; n < 500; ++n) {
        double jac[9];
        const double eps = vp.v_brake_eps_mps;
        env.T_brake_f_Nm = 2000.0 * op_test_rand(&seed);
        env.T_brake_r_Nm = 2000.0 * op_test_rand(&seed);
        y[OP_V] = 0.02; /* the body faster than either rim: one branch of the slip's denominator */
        y[OP_WF] = (-5.0 + 10.0 * op_test_rand(&seed)) * eps / vp.r_w_m;
        y[OP_WR] = (-5.0 + 10.0 * op_test_rand(&seed)) * eps / vp.r_w_m;
        op_plant_deriv(&pm, &env, y, 0.0, d0, NULL, jac);
        for (j = 0; j < 3; ++j) {
            const double h = 1e-6 * eps / vp.r_w_m;
            double yp[OP_NX], ym[OP_NX], fp[OP_NX], fm[OP_NX];
            for (i = 0; i < OP_NX; ++i) { yp[i] = y[i]; ym[i] = y[i]; }
            yp[1 + j] += h;
            ym[1 + j] -= h;
            op_plant_deriv(&pm, &env, yp, 0.0, fp, NULL, NULL);
            op_plant_deriv(&pm, &env, ym, 0.0, fm, NULL, NULL);
            for (i = 0; i < 3; ++i) {
                const double rowmax = fmax(fabs(jac[3 * i]), fmax(fabs(jac[3 * i + 1]), fabs(jac[3 * i + 2])));
                const double fd = (fp[1 + i] - fm[1 + i]) / (2.0 * h);
                CHECK_MSG(fabs(jac[3 * i + j] - fd) <= 1e-5 * rowmax, jac[3 * i + j], fd);
            }
        }
    }
}

static void test_powertrain_rows(void)
{
    const op_vehicle_params vp = op_test_vehicle();
    op_powertrain_params pt = op_test_powertrain();
    const op_env env = op_test_env(0.03, 0.0);
    op_plant_model pm;
    int k;
    for (k = 0; k < 4; ++k) {
        double y[OP_NX], dy[OP_NX];
        const double Treq = -1500.0 + 1000.0 * k;
        pt.omega_n_radps = 10.0 + 15.0 * k;
        pt.zeta = 0.5 + 0.3 * k;
        op_plant_init(&pm, &vp, &pt, 0.0);
        make_state(&vp, 15.0, 0.01, -0.002, 300.0 * k - 200.0, y);
        y[OP_DT] = 700.0 - 400.0 * k;
        op_plant_deriv(&pm, &env, y, Treq, dy, NULL, NULL);
        CHECK(dy[OP_T] == y[OP_DT]);
        {
            const double wn = pt.omega_n_radps;
            CHECK_NEAR(dy[OP_DT], wn * wn * (Treq - y[OP_T]) - 2.0 * pt.zeta * wn * y[OP_DT],
                       1e-12 * wn * wn * 3000.0);
        }
    }
    /* at rest on the request: no change */
    {
        double y[OP_NX] = {0, 10, 10 / 0.282, 10 / 0.282, 800.0, 0.0}, dy[OP_NX];
        op_plant_init(&pm, &vp, &pt, 0.0);
        op_plant_deriv(&pm, &env, y, 800.0, dy, NULL, NULL);
        CHECK(dy[OP_T] == 0.0 && dy[OP_DT] == 0.0);
    }
}

/* The driven axle (op_powertrain_params.layout): the powertrain's torque on the front row of Eq. 3 (fwd) or on
 * the rear row (rwd), the other wheel's row without it; the car's body and loads do not depend on which (the
 * state holds them). Over slips, speeds, grades and torques, both ways round. */
static void test_driven_axle(void)
{
    const op_vehicle_params vp = op_test_vehicle();
    op_powertrain_params fwd = op_test_powertrain(), rwd = op_test_powertrain();
    const double ss[] = {-0.1, -0.01, 0.0, 0.015, 0.2};
    const double Ts[] = {-1800.0, -50.0, 0.0, 700.0, 2400.0};
    const double J = vp.J_w_kgm2;
    op_plant_model pf, pr, p0;
    int ia, ib, it, ig;
    rwd.layout = OP_LAYOUT_RWD;
    op_plant_init(&pf, &vp, &fwd, 0.0);
    op_plant_init(&pr, &vp, &rwd, 0.0);
    op_plant_init(&p0, &vp, &fwd, 0.0);
    CHECK(pf.drive_f == 1.0 && pf.drive_r == 0.0 && pr.drive_f == 0.0 && pr.drive_r == 1.0);
    for (ig = 0; ig < 3; ++ig)
    for (ia = 0; ia < 5; ++ia)
    for (ib = 0; ib < 5; ++ib)
    for (it = 0; it < 5; ++it) {
        const op_env env = op_test_env(-0.1 + 0.1 * ig, 3.0);
        double y[OP_NX], y0[OP_NX], df[OP_NX], dr[OP_NX], d0[OP_NX];
        op_plant_out of, orr;
        make_state(&vp, 12.0, ss[ia], ss[ib], Ts[it], y);
        make_state(&vp, 12.0, ss[ia], ss[ib], 0.0, y0); /* the same wheels, no torque at the hub */
        op_plant_deriv(&pf, &env, y, Ts[it], df, &of, NULL);
        op_plant_deriv(&pr, &env, y, Ts[it], dr, &orr, NULL);
        op_plant_deriv(&p0, &env, y0, 0.0, d0, NULL, NULL);
        /* the body, the loads and the tire forces are the state's: the same for either layout */
        CHECK(dr[OP_V] == df[OP_V] && orr.Fz_f_N == of.Fz_f_N && orr.Fx_r_N == of.Fx_r_N);
        /* the driven wheel gains T / J, the free one rolls as without a torque */
        CHECK(df[OP_WR] == d0[OP_WR] && dr[OP_WF] == d0[OP_WF]);
        CHECK_NEAR(df[OP_WF] - d0[OP_WF], Ts[it] / J, 1e-9 * (1.0 + fabs(Ts[it]) / J));
        CHECK_NEAR(dr[OP_WR] - d0[OP_WR], Ts[it] / J, 1e-9 * (1.0 + fabs(Ts[it]) / J));
        /* the powertrain's lag is the same either way (Eq. 10) */
        CHECK(dr[OP_T] == df[OP_T] && dr[OP_DT] == df[OP_DT]);
    }
    /* all-wheel drive: the second motor's torque T2 on the rear row, its lag the first's (Eq. 10 with env's T_req2) */
    {
        op_powertrain_params awd = op_test_powertrain();
        op_plant_model pa;
        op_env env = op_test_env(0.02, 0.0);
        double y[OP_NX], y0[OP_NX], da[OP_NX], d0[OP_NX];
        awd.layout = OP_LAYOUT_AWD;
        op_plant_init(&pa, &vp, &awd, 0.0);
        CHECK(pa.drive_f == 1.0 && pa.drive_r == 0.0 && pa.drive2 == 1.0);
        make_state(&vp, 12.0, 0.01, 0.02, 400.0, y);
        y[OP_T2] = 650.0;
        y[OP_DT2] = -120.0;
        make_state(&vp, 12.0, 0.01, 0.02, 400.0, y0);
        env.T_req2_Nm = 900.0;
        op_plant_deriv(&pa, &env, y, 400.0, da, NULL, NULL);
        env.T_req2_Nm = 0.0;
        op_plant_deriv(&pf, &env, y0, 400.0, d0, NULL, NULL);
        CHECK(da[OP_WF] == d0[OP_WF] && da[OP_V] == d0[OP_V]);
        CHECK_NEAR(da[OP_WR] - d0[OP_WR], 650.0 / J, 1e-9 * 650.0 / J);
        CHECK(da[OP_T2] == -120.0);
        CHECK_NEAR(da[OP_DT2], pa.wn2 * (900.0 - 650.0) - pa.two_zw * -120.0, 1e-9 * pa.wn2 * 900.0);
        /* one motor: the second's states are not driven (0 stays 0) */
        CHECK(d0[OP_T2] == 0.0 && d0[OP_DT2] == 0.0);
    }
}

/* (f) actuator limits and speed derating. */

/* (g) A path with curvature (docs/model.md, "Curves"): the steady single-track model's lateral forces, the
 * friction ellipse's longitudinal force, Eq. 1 with the loads of Eqs 4-5 solved, the combined use within the
 * road's friction at any slip, the straight road's limit, and the Jacobian against central differences. */
static void test_curve(void)
{
    op_vehicle_params vp = op_test_vehicle();
    const op_powertrain_params pt = op_test_powertrain();
    op_plant_model pm;
    unsigned long long seed = 777ULL;
    int n, tested = 0, jtested = 0;
    double worst = 0.0;
    op_plant_init(&pm, &vp, &pt, 0.0);
    for (n = 0; n < 4000; ++n) {
        const double v = 2.0 + 30.0 * op_test_rand(&seed);
        double sf = -0.3 + 0.6 * op_test_rand(&seed);
        double sr = -0.3 + 0.6 * op_test_rand(&seed);
        const double th = -0.1 + 0.2 * op_test_rand(&seed);
        const double use = 0.95 * op_test_rand(&seed); /* the lateral acceleration's share of D g */
        const double kap = (n % 2 ? 1.0 : -1.0) * use * vp.D_f * vp.g_mps2 / (v * v);
        const double L = vp.lf_m + vp.lr_m;
        op_env env = op_test_env(th, 0.0);
        double y[OP_NX], dy[OP_NX], dy0[OP_NX], jac[9];
        op_plant_out o, o0;
        const op_tire_params tf = {vp.D_f > 0 ? vp.B_f : 0, vp.C_f, vp.D_f}, tr = {vp.B_r, vp.C_r, vp.D_r};
        if (fabs(sf) < 2e-3) sf = 2e-3;
        if (fabs(sr) < 2e-3) sr = -2e-3;
        make_state(&vp, v, sf, sr, 300.0, y);
        env.kappa_1pm = kap;
        op_plant_deriv(&pm, &env, y, 0.0, dy, &o, jac);
        if (o.Fz_f_N <= 0.0 || o.Fz_r_N <= 0.0) continue;
        /* the lateral forces: F_yf + F_yr = m v^2 kappa, F_yf l_f = F_yr l_r */
        CHECK_NEAR(o.Fy_f_N, vp.m_kg * v * v * kap * vp.lr_m / L, 1e-9 * fabs(o.Fy_f_N) + 1e-9);
        CHECK_NEAR(o.Fy_r_N, vp.m_kg * v * v * kap * vp.lf_m / L, 1e-9 * fabs(o.Fy_r_N) + 1e-9);
        CHECK_NEAR(o.Fy_f_N * vp.lf_m, o.Fy_r_N * vp.lr_m, 1e-9 * fabs(o.Fy_f_N * vp.lf_m) + 1e-9);
        /* Eq. 1 with the solved loads: m a = F_xf + F_xr - m g sin - F_a, and F_zf + F_zr = m g cos */
        CHECK_NEAR(vp.m_kg * o.a_mps2, o.Fx_f_N + o.Fx_r_N - vp.m_kg * vp.g_mps2 * sin(th) - o.Fa_N,
                   1e-9 * vp.m_kg * vp.g_mps2);
        CHECK_NEAR(o.Fz_f_N + o.Fz_r_N, vp.m_kg * vp.g_mps2 * cos(th), 1e-9 * vp.m_kg * vp.g_mps2);
        /* the ellipse: F_x = mu(sigma) F_z sqrt(1 - (F_y / (D F_z))^2), within D F_z combined */
        {
            const double muf = op_tire_mu_i(&tf, 1.0, o.slip_f, 0), mur = op_tire_mu_i(&tr, 1.0, o.slip_r, 0);
            const double uf = o.Fy_f_N / (vp.D_f * o.Fz_f_N), ur = o.Fy_r_N / (vp.D_r * o.Fz_r_N);
            if (fabs(uf) < 1.0)
                CHECK_NEAR(o.Fx_f_N, muf * o.Fz_f_N * sqrt(1.0 - uf * uf), 1e-9 * o.Fz_f_N);
            if (fabs(ur) < 1.0)
                CHECK_NEAR(o.Fx_r_N, mur * o.Fz_r_N * sqrt(1.0 - ur * ur), 1e-9 * o.Fz_r_N);
            /* within the road's friction where the path can be held (beyond it the run stops: off_path) */
            if (fabs(uf) <= 1.0) CHECK(op_combined_mu(o.mu_f, o.Fx_f_N, o.Fy_f_N, o.Fz_f_N) <= vp.D_f * (1.0 + 1e-12));
            else CHECK(o.Fx_f_N == 0.0);
            if (fabs(ur) <= 1.0) CHECK(op_combined_mu(o.mu_r, o.Fx_r_N, o.Fy_r_N, o.Fz_r_N) <= vp.D_r * (1.0 + 1e-12));
            else CHECK(o.Fx_r_N == 0.0);
            CHECK_NEAR(o.mu_f, o.Fx_f_N / o.Fz_f_N, 1e-15);
        }
        /* the straight road's limit: a vanishing curvature gives the paper's plant */
        env.kappa_1pm = 1e-12;
        op_plant_deriv(&pm, &env, y, 0.0, dy, &o, NULL);
        env.kappa_1pm = 0.0;
        op_plant_deriv(&pm, &env, y, 0.0, dy0, &o0, NULL);
        CHECK_NEAR(dy[OP_V], dy0[OP_V], 1e-9);
        CHECK_NEAR(dy[OP_WF], dy0[OP_WF], 1e-9 * (1.0 + fabs(dy0[OP_WF])));
        CHECK(o0.Fy_f_N == 0.0 && o0.Fy_r_N == 0.0);
        ++tested;
        /* the Jacobian in the curve, away from the ellipse's edge (where F_x's slope in F_z has a root) */
        env.kappa_1pm = kap;
        if (use < 0.85 && fabs(v) > 3.0) {
            int i, j;
            op_plant_deriv(&pm, &env, y, 0.0, dy, &o, jac);
            for (j = 0; j < 3; ++j) {
                const int col = 1 + j;
                const double h = 1e-7 * fabs(y[col]) + 1e-9;
                double yp[OP_NX], ym[OP_NX], fp[OP_NX], fm[OP_NX];
                for (i = 0; i < OP_NX; ++i) { yp[i] = y[i]; ym[i] = y[i]; }
                yp[col] += h;
                ym[col] -= h;
                op_plant_deriv(&pm, &env, yp, 0.0, fp, NULL, NULL);
                op_plant_deriv(&pm, &env, ym, 0.0, fm, NULL, NULL);
                for (i = 0; i < 3; ++i) {
                    const double rowmax = fmax(fabs(jac[3 * i]), fmax(fabs(jac[3 * i + 1]), fabs(jac[3 * i + 2])));
                    const double fd = (fp[1 + i] - fm[1 + i]) / (2.0 * h);
                    const double err = fabs(jac[3 * i + j] - fd) / rowmax;
                    if (err > worst) worst = err;
                    if (err > 1e-5) {
                        CHECK_MSG(err <= 1e-5, jac[3 * i + j], fd);
                        fprintf(stderr, "  curve v=%g sf=%g sr=%g use=%g entry (%d,%d)\n", v, sf, sr, use, i, j);
                    }
                }
            }
            ++jtested;
        }
    }
    CHECK(tested > 3000 && jtested > 2000);
    printf("curve: %d states (%d Jacobians), worst row-relative error %.3g\n", tested, jtested, worst);
}

int main(void)
{
    test_load_transfer();
    test_static_loads();
    test_aero();
    test_jacobian();
    test_brakes();
    test_powertrain_rows();
    test_driven_axle();
    test_curve();
    OP_TEST_DONE();
}
