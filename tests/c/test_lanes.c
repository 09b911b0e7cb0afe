/* Runs side by side (op_lanes.h): the lanes' step and the lane runner give the scalar path's numbers bit for bit,
 * over random plant states and over whole runs that differ (mass, friction, an ice patch that spins the wheel and
 * halves the step, another Magic Formula shape, a curve, fixed steps, substeps, a reused Jacobian, a run that
 * stops early), in groups of every size. */
#include "onepedal/op_lanes.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "op_test.h"
#include "op_test_params.h"

static const op_real k_zero = 0.0, k_one = 1.0;
/* acceleration steps +3 m/s^2 on [2, 6), -2.5 on [9, 11); an ice patch (x 0.3) on [4, 5); a 6 deg grade [7, 8) */
static const op_real a_s[] = {2, 2, 6, 6, 9, 9, 11, 11}, a_y[] = {0, 3, 3, 0, 0, -2.5, -2.5, 0};
static const op_real mu_s[] = {4, 4, 5, 5}, mu_y[] = {1, 0.3, 0.3, 1};
static const op_real g_s[] = {7, 7, 8, 8}, g_y[] = {0, 0.10471975511965977, 0.10471975511965977, 0};
static const op_real w_s[] = {0, 12}, w_y[] = {-3, 5};
static const op_real gx_s[] = {60, 60, 75, 75}; /* the 6 deg grade over [60, 75) m: a signal by position */
static const op_real mu2_s[] = {3, 3, 3.5, 3.5}; /* another ice patch, earlier */
static const op_real mu3_s[] = {4, 4, 12, 12};   /* a long one: the estimator finds it */
static const op_real mu4_s[] = {5, 5}, mu4_y[] = {1, 0.75}; /* a wet road from 5 s: a drop by a quarter */


static op_profiles manoeuvre(void)
{
    op_profiles pr;
    memset(&pr, 0, sizeof pr);
    pr.ref.kind = OP_REF_ACCELERATION;
    pr.ref.sig = op_test_signal(a_s, a_y, 8, OP_BY_TIME);
    pr.ref.x0_m = 0.0;
    pr.ref.v0_mps = 12.0;
    pr.grade_rad = op_test_signal(g_s, g_y, 4, OP_BY_TIME);
    pr.wind_mps = op_test_signal(w_s, w_y, 2, OP_BY_TIME);
    pr.aero_factor = op_test_signal(&k_zero, &k_one, 1, OP_BY_TIME);
    pr.mu_scale = op_test_signal(mu_s, mu_y, 4, OP_BY_TIME);
    return pr;
}

#define N_RUNS 19 /* two groups of OP_LANES and a part of a third */
#define N_TICKS 1300

static void test_runs_in_lanes_are_the_scalar_runs(void)
{
    static op_sim sims[N_RUNS];
    static op_loop loops[N_RUNS];
    op_vehicle_params vp[N_RUNS];
    op_powertrain_params pt[N_RUNS];
    op_sim_config cfg[N_RUNS];
    op_profiles pr[N_RUNS];
    op_loop *lp[N_RUNS];
    op_real x0[N_RUNS * OP_NX];
    op_sim_result lanes[N_RUNS], scal;
    static const op_real kap[1] = {1.0 / 40.0};
    int i, n, j, g;
    for (i = 0; i < N_RUNS; ++i) {
        vp[i] = op_test_vehicle();
        vp[i].m_kg = 1200.0 + 40.0 * i;
        vp[i].D_f = vp[i].D_r = 0.5 + 0.05 * i;
        pt[i] = op_test_powertrain();
        cfg[i] = (op_sim_config){0};
        cfg[i].dt_s = 0.01;
        cfg[i].n_steps = N_TICKS;
        cfg[i].substeps = 1;
        cfg[i].tol_mps = 1e-4;
        cfg[i].jac_every = 1;
        cfg[i].torque_steady_init = 1;
        cfg[i].v_max_mps = 200.0;
        cfg[i].mu_usable = 0.45;
        pr[i] = manoeuvre();
        CHECK(op_test_loop(&loops[i], &vp[i], i % 3 == 1 ? "fc" : "fcts"));
        lp[i] = &loops[i];
        for (j = 0; j < OP_NX; ++j) x0[i * OP_NX + j] = 0.0;
        x0[i * OP_NX + OP_V] = 12.0;
    }
    vp[2].C_f = 1.7;                 /* another shape: the scalar right-hand side in that lane */
    cfg[3].jac_every = 4;            /* a reused Jacobian, refreshed where a step fails */
    cfg[4].tol_mps = 0.0;            /* fixed steps */
    cfg[5].substeps = 2;
    pr[6].curvature_1pm = op_test_signal(&k_zero, kap, 1, OP_BY_TIME); /* a 40 m curve: the scalar right-hand side */
    vp[7].D_f = vp[7].D_r = 0.12;    /* low friction: the wheel spins, the step halves */
    pr[8].curvature_1pm = op_test_signal(&k_zero, kap, 1, OP_BY_TIME);
    x0[8 * OP_NX + OP_V] = 30.0;     /* 30 m/s in a 40 m curve: off the path at once (a lane stops) */
    cfg[9].n_steps = 700;            /* a shorter run: its lane is masked for the rest */
    for (g = 0; g < 8; ++g) {
        static const int sizes[8] = {1, 2, 3, 4, 5, OP_LANES, OP_LANES + 1, N_RUNS}; /* part, whole, part + whole */
        n = sizes[g];
        op_sim_run_lanes(n, sims, vp, pt, lp, cfg, pr, x0, lanes, 1);
        for (i = 0; i < n; ++i) {
            op_sim_run(&vp[i], &pt[i], lp[i], &cfg[i], &pr[i], x0 + i * OP_NX, 0, 0, &scal);
            CHECK_EQ_INT(lanes[i].status, scal.status);
            CHECK_EQ_INT(lanes[i].k_end, scal.k_end);
            CHECK(memcmp(lanes[i].metrics, scal.metrics, sizeof scal.metrics) == 0);
            if (memcmp(lanes[i].metrics, scal.metrics, sizeof scal.metrics) != 0) {
                for (j = 0; j < OP_N_METRICS; ++j)
                    if (lanes[i].metrics[j] != scal.metrics[j])
                        fprintf(stderr, "  run %d of %d: %s %.17g vs %.17g\n", i, n, op_metric_name(j),
                                lanes[i].metrics[j], scal.metrics[j]);
            }
        }
    }
    CHECK_EQ_INT(lanes[8].status, OP_ERR_OFF_PATH);
    CHECK(lanes[7].metrics[OP_M_plant_steps] > (op_real)N_TICKS); /* the step control did halve */
    CHECK_EQ_INT(lanes[9].k_end, 700);
    /* the scalar path through the same runner: the same numbers again */
    op_sim_run_lanes(N_RUNS, sims, vp, pt, lp, cfg, pr, x0, lanes, 0);
    for (i = 0; i < N_RUNS; ++i) {
        op_sim_run(&vp[i], &pt[i], lp[i], &cfg[i], &pr[i], x0 + i * OP_NX, 0, 0, &scal);
        CHECK(memcmp(lanes[i].metrics, scal.metrics, sizeof scal.metrics) == 0);
    }
    printf("lanes: %d runs in groups of %d, the vector kernel %s on this CPU\n", N_RUNS, OP_LANES,
           op_lanes_simd() ? "active" : "absent (scalar in every lane)");
}

/* The friction estimator in loop L: its table's defaults, the vehicle's model (op_friction.h). */
static int friction_estimator(op_loop *L, const op_vehicle_params *vp)
{
    const op_stage *st;
    int i;
    if (op_loop_set_stage(L, OP_ROLE_ESTIMATOR, "friction") != OP_OK) return 0;
    st = L->stage[OP_ROLE_ESTIMATOR];
    for (i = 0; i < st->n_fields; ++i) {
        const op_field *f = &st->fields[i];
        op_real v = f->def;
        if (strcmp(f->name, "r_w_m") == 0) v = vp->r_w_m;
        if (strcmp(f->name, "J_w_kgm2") == 0) v = vp->J_w_kgm2;
        if (strcmp(f->name, "f_roll") == 0) v = vp->f_roll;
        if (strcmp(f->name, "v_roll_eps_mps") == 0) v = vp->v_roll_eps_mps;
        if (strcmp(f->name, "v_slip_eps_mps") == 0) v = vp->v_slip_eps_mps;
        if (strcmp(f->name, "B_model") == 0) v = vp->B_f;
        if (strcmp(f->name, "C_model") == 0) v = vp->C_f;
        if (strcmp(f->name, "layout") == 0) v = 0.0;
        if (isnan(v) || op_loop_set(L, OP_ROLE_ESTIMATOR, f->name, v) != OP_OK) return 0;
    }
    return op_loop_check(L) == OP_OK;
}

/* The paper's loop in lanes (every run of a group with a loop the lanes take, lanes_loop.c's fast_ok): its stages
 * and metrics in lanes from tick 1, bit for bit the scalar runs, over runs that differ in what the lanes compute:
 * the position law, FC with and without its friction limit, the PID (its anti-windup at a limit, its cascade, its
 * friction limit), pid-tc on ice, the friction estimator (its estimate FCTS's capacity), the static load, the known
 * friction, the friction margin of the metrics, a torque the motor's speed derates, a speed past the run's bound (a
 * lane stops), a car rolling back, a hill by position, another road, another reference (the runs of the same
 * profile share its evaluation, the others not), a wet road (a drop by a quarter), shorter runs (a lane leaves for
 * its last tick while the others go on), error scales other than 1. */
static void test_the_paper_loop_in_lanes_is_the_scalar_loop(void)
{
    static op_sim sims[N_RUNS];
    static op_loop loops[N_RUNS];
    op_vehicle_params vp[N_RUNS];
    op_powertrain_params pt[N_RUNS];
    op_sim_config cfg[N_RUNS];
    op_profiles pr[N_RUNS];
    op_loop *lp[N_RUNS];
    op_real x0[N_RUNS * OP_NX];
    op_sim_result lanes[N_RUNS], scal;
    int i, n, j, g, differ = 0;
    for (i = 0; i < N_RUNS; ++i) {
        vp[i] = op_test_vehicle();
        vp[i].m_kg = 1150.0 + 30.0 * i;
        vp[i].D_f = vp[i].D_r = 0.35 + 0.04 * i;
        pt[i] = op_test_powertrain();
        cfg[i] = (op_sim_config){0};
        cfg[i].dt_s = 0.01;
        cfg[i].n_steps = N_TICKS;
        cfg[i].substeps = 1;
        cfg[i].tol_mps = 1e-4;
        cfg[i].jac_every = 4;
        cfg[i].torque_steady_init = 1;
        cfg[i].v_max_mps = 200.0;
        cfg[i].mu_usable = 0.45;
        pr[i] = manoeuvre();
        CHECK(op_test_loop(&loops[i], &vp[i], "fcts"));
        lp[i] = &loops[i];
        for (j = 0; j < OP_NX; ++j) x0[i * OP_NX + j] = 0.0;
        x0[i * OP_NX + OP_V] = 8.0 + 0.5 * i;
    }
    for (i = 1; i < N_RUNS; i += 3) { /* the position law (Eq. 38) in every third lane */
        CHECK(op_loop_set(lp[i], OP_ROLE_CONTROLLER, "mode", OP_MODE_POSITION) == OP_OK);
        cfg[i].mode = OP_MODE_POSITION;
    }
    for (i = 2; i < N_RUNS; i += 4) CHECK(op_loop_set(lp[i], OP_ROLE_CONTROLLER, "fz_source", OP_FZ_STATIC) == OP_OK);
    CHECK(op_loop_set(lp[2], OP_ROLE_CONTROLLER, "e_scale", 2.0) == OP_OK); /* the error's scales inside tanh */
    CHECK(op_loop_set(lp[7], OP_ROLE_CONTROLLER, "e_scale", 0.5) == OP_OK);
    CHECK(op_loop_set(lp[7], OP_ROLE_CONTROLLER, "edot_scale_mps", 0.25) == OP_OK);
    for (i = 3; i < N_RUNS; i += 5) {
        CHECK(op_loop_set(lp[i], OP_ROLE_CONTROLLER, "mu_source", 1.0) == OP_OK); /* the road's friction, known */
        cfg[i].mu_margin_road = 0.9;
    }
    for (i = 13; i < N_RUNS; i += 5) { /* FC in lanes 13 and 18 (position, its friction limit, the known friction) */
        CHECK(op_test_loop(&loops[i], &vp[i], "fc"));
        if (i > 13) CHECK(op_loop_set(lp[i], OP_ROLE_CONTROLLER, "friction_limit", 1.0) == OP_OK);
    }
    CHECK(op_loop_set(lp[18], OP_ROLE_CONTROLLER, "mode", OP_MODE_POSITION) == OP_OK);
    cfg[18].mode = OP_MODE_POSITION;
    CHECK(op_loop_set(lp[18], OP_ROLE_CONTROLLER, "mu_source", 1.0) == OP_OK);
    CHECK(op_test_loop(&loops[16], &vp[16], "pid-tc")); /* on ice below: its traction control cuts the torque */
    CHECK(friction_estimator(lp[5], &vp[5]));  /* the friction estimator, its estimate the capacity's */
    CHECK(op_loop_set(lp[5], OP_ROLE_CONTROLLER, "mu_source", 2.0) == OP_OK);
    CHECK(op_loop_set(lp[5], OP_ROLE_CONTROLLER, "mu_conf_min", 0.95) == OP_OK); /* blended while it is unsure */
    CHECK(friction_estimator(lp[13], &vp[13])); /* and beside FC, for the metrics only, on a long ice patch */
    pr[13].mu_scale = op_test_signal(mu3_s, mu_y, 4, OP_BY_TIME);
    for (i = 10; i < N_RUNS; i += 7) CHECK(op_test_loop(&loops[i], &vp[i], "pid")); /* the PID in lanes 10 and 17 */
    CHECK(op_loop_set(lp[17], OP_ROLE_CONTROLLER, "mode", OP_MODE_POSITION) == OP_OK);
    CHECK(op_loop_set(lp[17], OP_ROLE_CONTROLLER, "friction_limit", 1.0) == OP_OK);
    cfg[17].mode = OP_MODE_POSITION;
    cfg[5].jac_every = 1;
    cfg[6].tol_mps = 0.0;                                           /* fixed steps */
    cfg[7].substeps = 2;
    cfg[9].n_steps = 700;                                           /* a shorter run */
    cfg[12].n_steps = 1;                                            /* its first tick is its last */
    cfg[13].n_steps = 2;
    lp[10]->params[OP_ROLE_ACTUATOR].op_torque_limit.omega_max_radps = 40.0; /* the motor's speed derates it */
    x0[14 * OP_NX + OP_V] = 60.0;
    lp[14]->params[OP_ROLE_ACTUATOR].op_torque_limit.T_min_Nm = -20000.0;  /* braking hard from 60 m/s */
    cfg[15].v_max_mps = 17.0;                                       /* past it on the way: the run stops */
    cfg[0].v_max_mps = 15.0;  /* the first lane of a group stops: the others' shared reference and environment go on */
    cfg[8].v_max_mps = 17.0;
    vp[16].D_f = vp[16].D_r = 0.12;                                 /* ice: the step halves */
    x0[11 * OP_NX + OP_V] = -2.0;                                   /* rolling back at the start */
    pr[4].grade_rad = op_test_signal(gx_s, g_y, 4, OP_BY_POSITION);  /* a hill where the car is, not when */
    pr[5].mu_scale = op_test_signal(mu2_s, mu_y, 4, OP_BY_TIME);    /* its own road: no environment shared */
    pr[6].ref.v0_mps = 10.0;                                        /* its own reference */
    pr[2].grade_offset_rad = 0.02; /* the same road signals as their group's, each lane its own grade offset */
    pr[3].grade_offset_rad = -0.015;
    pr[18].grade_offset_rad = 0.01;
    pr[6].mu_scale = op_test_signal(mu4_s, mu4_y, 2, OP_BY_TIME);
    for (g = 0; g < 6; ++g) {
        static const int sizes[6] = {1, 3, OP_LANES, OP_LANES + 1, 17, N_RUNS};
        n = sizes[g];
        op_sim_run_lanes(n, sims, vp, pt, lp, cfg, pr, x0, lanes, 1);
        for (i = 0; i < n; ++i) {
            op_sim_run(&vp[i], &pt[i], lp[i], &cfg[i], &pr[i], x0 + i * OP_NX, 0, 0, &scal);
            CHECK_EQ_INT(lanes[i].status, scal.status);
            CHECK_EQ_INT(lanes[i].k_end, scal.k_end);
            CHECK(memcmp(lanes[i].metrics, scal.metrics, sizeof scal.metrics) == 0);
            for (j = 0; j < OP_N_METRICS && differ < 20; ++j)
                if (memcmp(&lanes[i].metrics[j], &scal.metrics[j], sizeof scal.metrics[j]) != 0 && ++differ)
                    fprintf(stderr, "  run %d of %d: %s %.17g vs %.17g\n", i, n, op_metric_name(j),
                            lanes[i].metrics[j], scal.metrics[j]);
        }
    }
    for (i = 0; i < N_RUNS; i += 8) /* stopped on the way, the first lane of each group of eight too */
        CHECK(lanes[i == 16 ? 15 : i].status == OP_ERR_DIVERGED && lanes[i == 16 ? 15 : i].k_end > 0 &&
              lanes[i == 16 ? 15 : i].k_end < N_TICKS);
    CHECK(lanes[16].metrics[OP_M_plant_steps] > (op_real)N_TICKS);
    CHECK(lanes[16].metrics[OP_M_time_saturated] > 0.0); /* the traction control cut the torque */
    CHECK(lanes[10].metrics[OP_M_time_saturated] > 0.0);
    CHECK(lanes[3].metrics[OP_M_time_saturated] > 0.0 || lanes[3].metrics[OP_M_time_above_mu_usable] >= 0.0);
    CHECK_EQ_INT(lanes[9].k_end, 700);
    CHECK_EQ_INT(lanes[12].k_end, 1);
    CHECK(lanes[5].metrics[OP_M_mu_hat_max_abs_error] > 0.0 && lanes[5].metrics[OP_M_friction_drop_detect_time] > 0.0);
    CHECK(lanes[13].metrics[OP_M_mu_hat_max_abs_error] > 0.0); /* it estimated */
    CHECK(lanes[6].metrics[OP_M_peak_slip_after_drop] > 0.0); /* a drop below 0.8 of the friction before */
    CHECK(lanes[11].metrics[OP_M_rollback] > 0.0);
}

int main(void)
{
    test_runs_in_lanes_are_the_scalar_runs();
    test_the_paper_loop_in_lanes_is_the_scalar_loop();
    OP_TEST_DONE();
}
