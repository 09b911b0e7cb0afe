/* Runs side by side (op_lanes.h): a batch's runs in groups of OP_LANES. Each tick the group's plants are evaluated
 * and stepped in lanes (lanes.c); where every run of a group has a loop of the stage set of the paper's studies
 * (fast_ok), its stages and metrics run in lanes too, the sensors and estimators other than the ideal ones run by
 * run on each lane's truth; every other loop runs run by run (op_sim_tick_loop). The lanes do the scalar path's
 * arithmetic in its order, IEEE operations only (the laws' tanh op_tanh's operations in lanes): the numbers are the
 * scalar path's bit for bit. */
#include "onepedal/op_lanes.h"

#include <math.h>
#include <string.h>

#include "lanes_int.h"
#include "onepedal/op_loop.h"
#include "onepedal/op_pid.h"
#include "onepedal/op_friction.h"
#include "onepedal/op_observer.h"
#include "onepedal/op_sensors.h"

/* One tick of the live runs of a group, each run's loop on its own (any stage set); the plants in lanes. */
static void tick_generic(op_sim *sims, int32_t w, int32_t running[], int32_t *live, int32_t simd, lane_cache *lc)
{
    op_plant_run *evals[OP_LANES], *group[OP_LANES];
    op_status est[OP_LANES];
    int32_t who[OP_LANES], ne = 0, e, l, m = 0;
    for (l = 0; l < w; ++l) {
        if (!running[l]) continue;
        op_sim_tick_env(&sims[l]);
        evals[ne] = &sims[l].plant;
        who[ne++] = l;
    }
    if (ne == 0) return;
    op_lanes_eval(evals, ne, simd, est, lc); /* the plants at the tick, side by side */
    for (e = 0; e < ne; ++e) {
        op_sim *s = &sims[who[e]];
        const int32_t k = s->plant.k;
        if (op_sim_tick_loop(s, est[e], 0) != OP_OK || k == s->cfg->n_steps) {
            running[who[e]] = 0; /* stopped, or its last tick: the lane is masked from here on */
            --*live;
            continue;
        }
        group[m++] = &s->plant;
    }
    if (m > 0) {
        op_lanes_advance(group, m, simd, lc);
        for (l = 0; l < w; ++l)
            if (running[l]) sims[l].acc.plant_steps += (op_real)sims[l].plant.last_steps; /* op_sim_advance's */
    }
}

#if OP_HAVE_AVX2_KERNEL
/* The maxima and finals of op_metrics_acc.M a tick of the lanes records (record_metrics of sim.c). */
static const int32_t k_lm[] = {OP_M_max_abs_error,       OP_M_max_abs_speed_error,     OP_M_peak_mu_front,
                               OP_M_peak_mu_rear,        OP_M_peak_combined_mu_front, OP_M_peak_combined_mu_rear,
                               OP_M_max_abs_torque,      OP_M_max_abs_slip_front,     OP_M_max_abs_slip_rear,
                               OP_M_final_error,         OP_M_final_speed};
enum { LM_ERR, LM_SPEED_ERR, LM_MU_F, LM_MU_R, LM_CMU_F, LM_CMU_R, LM_TORQUE, LM_SLIP_F, LM_SLIP_R, LM_FINAL_ERR,
       LM_FINAL_SPEED, LM_N };

/* A group's loops in lanes: the constants of its stages and run (fixed over the run), its metrics' accumulators
 * (op_metrics_acc, the members a tick of this stage set changes; the counts as doubles, exact below 2^53). */
typedef struct {
    double m[NL], g[NL], r[NL], J[NL], froll[NL], vroll[NL], lf[NL], lr[NL], hcg[NL], fz_static[NL];
    double pos[NL], e_scale[NL], edot_scale[NL], r_ratio[NL], mu_usable[NL], known[NL], mu_margin[NL];
    double law[NL], K[NL], K1[NL], K2[NL], bounded[NL]; /* LAW_*; FC's gains; a friction bound (FC's, PID's limit) */
    double Kp[NL], Ki[NL], Tt[NL], Kx[NL];             /* the PID's gains */
    double pid_I[NL], pid_T[NL], pid_F[NL];            /* the PID's integral, last request, friction cut */
    double tc_target[NL], tc_Kp[NL], tc_Ki[NL], tc_lead[NL], tc_tau[NL], tc_eps[NL]; /* pid-tc's traction control */
    double tc_lim[NL], tc_eprev[NL], tc_sprev[NL], tc_rate[NL]; /* its limit, excess, |slip| and its rate */
    double T_max[NL], T_min[NL], w_max[NL];
    double dt[NL], cfg_pos[NL], margin_road[NL], mu_usable_cfg[NL], slip_peak[NL], v_max[NL], wheel_max[NL];
    double prev[7][NL], integ[7][NL], prev_e2[NL], prev_dT2[NL], e2[NL], dT2[NL];
    double n_sat[NL], n_above[NL], n_past_peak[NL], n_jerk[NL], n_mu_above[NL];
    double road_mu_min[NL], road_mu_prev[NL], slip_after[NL], x_last[NL], x_far[NL], rollback[NL];
    double a_prev[NL], jerk2[NL], E_brake[NL], P_left[NL], dropped[NL], detected[NL], k_drop[NL];
    double k_detect[NL], estimating[NL], mu_err_max[NL];
    /* a sensor or an estimator other than the ideal ones (1: run run by run on the lane's truth); the capacity
     * from the estimate (mu_source estimated), its blend and the curve's share in it (controller.lateral) */
    double sensed[NL], estimated[NL], conf_min[NL], fallback[NL], lateral[NL];
    double v_err_max[NL], x_err_max[NL]; /* the estimates' largest errors (op_metrics_acc) */
    double M[LM_N][NL];
    /* the plants' states, their f and J at the tick, kept in the lanes from tick to tick (each run's op_plant_run
     * takes them back when it leaves the lanes) */
    double y[OP_NX][NL], f[OP_NX][NL], jac[9][NL], tol[NL];
    /* the plants' bookkeeping (op_plant_run's, kept here from tick to tick): the request held, the Jacobian's age,
     * the steps of the last tick, the steps so far (op_metrics_acc.plant_steps), the base step; the tick and the last
     * one done */
    double T_req[NL], plant_steps[NL], h0[NL];
    int32_t jac_age[NL], last_steps[NL], jac_every[NL], k, k_end;
    int64_t total[NL];
    /* runs whose environment (or reference) is the same profile on the same time grid share one evaluation: a
     * class, named by its first lane r, whose cursors (integration state) the group keeps in cls_cur[r]
     * (cls_rs[r]); env_cls[l] (ref_cls[l]) is lane l's class, -1 where it samples its own (a signal by position) */
    int env_cls[NL], ref_cls[NL], env_members[NL], ref_members[NL];
    /* a lane's environment changed at this tick (1: its constants reloaded, its Jacobian's test of the
     * environment and its controller's grade redone; 0: all of them as the last tick left them); a class's
     * values at the last tick (NaN before the first) */
    int env_new[NL], grade_new[NL]; /* grade_new: its grade changed (or may have: a signal by position) */
    op_real cls_val[NL][4], lane_val[NL][4]; /* a class's signals (no offset), a lane's environment (with its own) */
    double gs[NL], gc[NL]; /* the controller's sin and cos of the grade (op_grade_cache), kept */
    op_env_cursors cls_cur[NL];
    op_ref_state cls_rs[NL];
} loop_lanes;

/* The laws in lanes. */
enum { LAW_FCTS = 0, LAW_FC = 1, LAW_PID = 2, LAW_PID_TC = 3 };

/* The controller's capacity a lane covers: no slip feedback, a constant or known friction, or the estimate of the
 * friction estimator (est). */
static int cap_ok(const op_ctrl_capacity *c, int est)
{
    return c->slip_feedback == 0 && (c->mu_source == 0 || c->mu_source == 1 || (c->mu_source == 2 && est));
}

/* The stage set whose loop runs in lanes, on a plant the lanes cover: the paper's loop (ideal sensing or the vehicle
 * sensors, the ideal estimator, the friction estimator or the observer, run by run where not ideal; the reference on
 * a straight road; FCTS, FC, the PID or pid-tc, their friction limits too, without slip feedback, with a constant,
 * known or estimated friction; the torque limit of a front-driven car), no pedal. */
static int32_t fast_ok(const op_sim *s)
{
    const op_loop *L = s->loop;
    const op_plant_run *p = &s->plant;
    const op_stage *ctrl = L->stage[OP_ROLE_CONTROLLER];
    const op_real h_base = p->dt_s / (op_real)p->substeps;
    const op_stage *est_st = L->stage[OP_ROLE_ESTIMATOR];
    const int est = est_st == &op_friction_stage || est_st == &op_observer_stage; /* a friction estimate */
    if ((L->stage[OP_ROLE_SENSOR] != &op_ideal_sensor_stage && L->stage[OP_ROLE_SENSOR] != &op_sensors_stage) ||
        (est_st != &op_ideal_estimator_stage && !est) || L->stage[OP_ROLE_DRIVER] != &op_reference_driver_stage ||
        L->stage[OP_ROLE_ACTUATOR] != &op_torque_limit_stage)
        return 0;
    if (ctrl == &op_fcts_stage) {
        if (!cap_ok(&L->params[OP_ROLE_CONTROLLER].op_fcts.cap, est)) return 0;
    } else if (ctrl == &op_fc_stage) {
        const op_fc_params *fc = &L->params[OP_ROLE_CONTROLLER].op_fc;
        if (fc->friction_limit && !cap_ok(&fc->cap, est)) return 0;
    } else if (ctrl == &op_pid_stage || ctrl == &op_pid_tc_stage) {
        const op_pid_params *pp = ctrl == &op_pid_stage ? &L->params[OP_ROLE_CONTROLLER].op_pid
                                                       : &L->params[OP_ROLE_CONTROLLER].op_pid_tc.pid;
        if (pp->friction_limit && !cap_ok(&pp->cap, est)) return 0;
    } else {
        return 0;
    }
    if (L->params[OP_ROLE_ACTUATOR].op_torque_limit.layout != 0) return 0;
    if (s->prof->curvature_1pm.n != 0 || s->prof->pedal.n != 0) return 0;
    /* the plant as the lanes' step takes it (op_lanes_advance) */
    return p->pm.vp.C_f == 1.5 && p->pm.vp.C_r == 1.5 && p->pm.drive_r == 0.0 && p->pm.drive2 == 0.0 &&
           p->pm.h_base > 0.0 && fabs(p->pm.h_base - h_base) <= 1e-12 * h_base;
}

/* Lane l takes run s from its accumulators and its stages' parameters. */
static void sync_in(loop_lanes *G, int l, const op_sim *s)
{
    const op_stage_params *cp = &s->loop->params[OP_ROLE_CONTROLLER];
    const op_stage *ctrl = s->loop->stage[OP_ROLE_CONTROLLER];
    const int law = ctrl == &op_fc_stage    ? LAW_FC
                    : ctrl == &op_pid_stage ? LAW_PID
                    : ctrl == &op_pid_tc_stage ? LAW_PID_TC : LAW_FCTS;
    const int fc = law == LAW_FC, pid = law == LAW_PID || law == LAW_PID_TC, tc = law == LAW_PID_TC;
    const op_pid_params *pp = tc ? &cp->op_pid_tc.pid : &cp->op_pid;
    const op_ctrl_model *md = fc ? &cp->op_fc.model : pid ? &pp->model : &cp->op_fcts.model;
    const op_ctrl_capacity *cap = fc ? &cp->op_fc.cap : pid ? &pp->cap : &cp->op_fcts.cap;
    const void *cs = op_loop_state(s->loop, OP_ROLE_CONTROLLER);
    const op_pid_state *ps = tc ? &((const op_pid_tc_state *)cs)->pid : (const op_pid_state *)cs;
    const op_pid_tc_state *ts = (const op_pid_tc_state *)cs;
    const op_torque_limit_params *tp = &s->loop->params[OP_ROLE_ACTUATOR].op_torque_limit;
    const op_metrics_acc *a = &s->acc;
    int i;
    G->m[l] = md->m_kg; G->g[l] = md->g_mps2; G->r[l] = md->r_w_m; G->J[l] = md->J_w_kgm2;
    G->froll[l] = md->f_roll; G->vroll[l] = md->v_roll_eps_mps; G->lf[l] = md->lf_m;
    G->lr[l] = md->lr_m; G->hcg[l] = md->h_cg_m; G->fz_static[l] = md->fz_source == OP_FZ_STATIC;
    G->pos[l] = (fc ? cp->op_fc.mode : pid ? pp->mode : cp->op_fcts.mode) != OP_MODE_SPEED;
    G->e_scale[l] = fc ? cp->op_fc.e_scale : pid ? 1.0 : cp->op_fcts.e_scale;
    G->edot_scale[l] = fc ? cp->op_fc.edot_scale_mps : pid ? 1.0 : cp->op_fcts.edot_scale_mps;
    G->r_ratio[l] = fc || pid ? 1.0 : cp->op_fcts.r_ratio;
    G->mu_usable[l] = cap->mu_usable; G->known[l] = cap->mu_source == 1; G->mu_margin[l] = cap->mu_margin;
    G->sensed[l] = s->loop->stage[OP_ROLE_SENSOR] != &op_ideal_sensor_stage ||
                   s->loop->stage[OP_ROLE_ESTIMATOR] != &op_ideal_estimator_stage;
    G->estimated[l] = cap->mu_source == 2; G->conf_min[l] = cap->mu_conf_min; G->fallback[l] = cap->mu_fallback;
    G->lateral[l] = md->lateral;
    G->v_err_max[l] = a->v_err_max; G->x_err_max[l] = a->x_err_max;
    G->law[l] = law;
    G->K[l] = fc ? cp->op_fc.K_mps2 : 0.0; G->K1[l] = fc ? cp->op_fc.K1_mps2 : 0.0;
    G->K2[l] = fc ? cp->op_fc.K2_mps2 : 0.0;
    G->bounded[l] = fc ? cp->op_fc.friction_limit : pid ? pp->friction_limit : 1;
    G->Kp[l] = pid ? pp->Kp_ps : 0.0; G->Ki[l] = pid ? pp->Ki_ps2 : 0.0;
    G->Tt[l] = pid ? pp->Tt_s : 1.0; G->Kx[l] = pid ? pp->Kx_ps : 0.0;
    if (tc) {
        const op_pid_tc_params *tp2 = &cp->op_pid_tc;
        G->tc_target[l] = tp2->slip_target; G->tc_Kp[l] = tp2->Kp_slip_Nm; G->tc_Ki[l] = tp2->Ki_slip_Nmps;
        G->tc_lead[l] = tp2->lead_s; G->tc_tau[l] = tp2->tc_slip_rate_tau_s; G->tc_eps[l] = tp2->tc_v_slip_eps_mps;
        G->tc_lim[l] = ts->T_lim_Nm; G->tc_eprev[l] = ts->excess_prev; G->tc_sprev[l] = ts->slip_prev;
        G->tc_rate[l] = ts->slip_rate;
    } else {
        G->tc_target[l] = G->tc_Kp[l] = G->tc_Ki[l] = G->tc_lead[l] = 0.0;
        G->tc_tau[l] = G->tc_eps[l] = 1.0;
        G->tc_lim[l] = G->tc_eprev[l] = G->tc_sprev[l] = G->tc_rate[l] = 0.0;
    }
    G->pid_I[l] = pid ? ps->I_mps2 : 0.0; G->pid_T[l] = pid ? ps->T_prev_Nm : 0.0;
    G->pid_F[l] = pid ? ps->F_cut_N : 0.0;
    G->T_max[l] = tp->T_max_Nm; G->T_min[l] = tp->T_min_Nm; G->w_max[l] = tp->omega_max_radps;
    G->dt[l] = s->cfg->dt_s; G->cfg_pos[l] = s->cfg->mode != OP_MODE_SPEED; G->margin_road[l] = s->cfg->mu_margin_road;
    G->mu_usable_cfg[l] = s->cfg->mu_usable; G->slip_peak[l] = a->slip_peak;
    G->v_max[l] = s->plant.v_max_mps; G->wheel_max[l] = s->plant.w_max_radps;
    for (i = 0; i < 7; ++i) {
        G->prev[i][l] = a->prev[i];
        G->integ[i][l] = a->integ[i];
    }
    G->prev_e2[l] = a->prev_e2; G->prev_dT2[l] = a->prev_dT2; G->e2[l] = a->e2; G->dT2[l] = a->dT2;
    G->n_sat[l] = (double)a->n_sat; G->n_above[l] = (double)a->n_above; G->n_past_peak[l] = (double)a->n_past_peak;
    G->n_jerk[l] = (double)a->n_jerk; G->n_mu_above[l] = (double)a->n_mu_above;
    G->road_mu_min[l] = a->road_mu_min; G->road_mu_prev[l] = a->road_mu_prev; G->slip_after[l] = a->slip_after;
    G->x_last[l] = a->x_last; G->x_far[l] = a->x_far; G->rollback[l] = a->rollback; G->a_prev[l] = a->a_prev;
    G->jerk2[l] = a->jerk2; G->E_brake[l] = a->E_brake; G->P_left[l] = a->P_brake_left;
    G->dropped[l] = a->dropped; G->detected[l] = a->detected; G->k_drop[l] = a->k_drop;
    G->k_detect[l] = a->k_detect; G->estimating[l] = a->estimating; G->mu_err_max[l] = a->mu_err_max;
    for (i = 0; i < LM_N; ++i) G->M[i][l] = a->M[k_lm[i]];
    for (i = 0; i < OP_NX; ++i) {
        G->y[i][l] = s->plant.y[i];
        G->f[i][l] = s->plant.f[i];
    }
    for (i = 0; i < 9; ++i) G->jac[i][l] = s->plant.jac[i];
    G->tol[l] = s->plant.tol_mps;
    G->T_req[l] = s->plant.T_req_Nm;
    G->plant_steps[l] = a->plant_steps;
    G->jac_age[l] = s->plant.jac_age;
    G->last_steps[l] = s->plant.last_steps;
    G->jac_every[l] = s->plant.jac_every;
    G->h0[l] = s->plant.pm.h_lvl[0];
    G->total[l] = ((int64_t)1 << OP_MAX_HALVINGS) * s->plant.substeps;
    G->k = s->plant.k; /* the group's runs tick together */
    G->k_end = s->k_end;
}

/* The same signal: its knots and values (the same arrays, or equal ones). */
static int sig_same(const op_signal *a, const op_signal *b)
{
    const size_t bytes = (size_t)a->n * sizeof(op_real);
    return a->n == b->n && a->by == b->by && (a->s == b->s || memcmp(a->s, b->s, bytes) == 0) &&
           (a->y == b->y || memcmp(a->y, b->y, bytes) == 0);
}

/* A signal sampled by time (or a constant): the same for every run on the same time grid. */
static int by_time(const op_signal *a) { return a->n == 1 || a->by == OP_BY_TIME; }

static int same_real(op_real a, op_real b) { return memcmp(&a, &b, sizeof a) == 0; }

/* The classes of the lanes in @p fast (loop_lanes.env_cls): each lane joins the first lane whose profile is its
 * own, the class's integration state that lane's at this tick (every member's is the same: the same calls on the
 * same numbers since the run began). */
static void classes_in(loop_lanes *G, const op_sim *sims, int fast)
{
    int l, j;
    for (l = 0; l < NL; ++l) G->env_members[l] = G->ref_members[l] = 0;
    memset(G->cls_val, 0xff, sizeof G->cls_val); /* NaN: every class's first tick changes its environment */
    memset(G->lane_val, 0xff, sizeof G->lane_val);
    for (l = 0; l < NL; ++l) {
        const op_profiles *p;
        if (!((fast >> l) & 1)) continue;
        p = sims[l].prof;
        G->env_cls[l] = G->ref_cls[l] = -1;
        if (by_time(&p->grade_rad) && by_time(&p->wind_mps) && by_time(&p->aero_factor) && by_time(&p->mu_scale)) {
            for (j = 0; j <= l && G->env_cls[l] < 0; ++j) {
                const op_profiles *q = sims[j].prof;
                if (!((fast >> j) & 1) || G->env_cls[j] != j) {
                    if (j == l) G->env_cls[l] = l;
                    continue;
                }
                if (same_real(sims[j].cfg->dt_s, sims[l].cfg->dt_s) && sig_same(&q->grade_rad, &p->grade_rad) &&
                    sig_same(&q->wind_mps, &p->wind_mps) && sig_same(&q->aero_factor, &p->aero_factor) &&
                    sig_same(&q->mu_scale, &p->mu_scale)) /* each lane adds its own grade offset */
                    G->env_cls[l] = j;
            }
            if (G->env_cls[l] == l) G->cls_cur[l] = sims[l].cur;
            G->env_members[G->env_cls[l]] |= 1 << l;
        }
        for (j = 0; j <= l && G->ref_cls[l] < 0; ++j) {
            const op_profiles *q = sims[j].prof;
            if (!((fast >> j) & 1) || G->ref_cls[j] != j) {
                if (j == l) G->ref_cls[l] = l;
                continue;
            }
            if (same_real(sims[j].cfg->dt_s, sims[l].cfg->dt_s) && sims[j].cfg->n_steps == sims[l].cfg->n_steps &&
                q->ref.kind == p->ref.kind && sig_same(&q->ref.sig, &p->ref.sig) &&
                same_real(q->ref.x0_m, p->ref.x0_m) &&
                same_real(q->ref.v0_mps, p->ref.v0_mps))
                G->ref_cls[l] = j;
        }
        if (G->ref_cls[l] == l) G->cls_rs[l] = sims[l].rs;
        G->ref_members[G->ref_cls[l]] |= 1 << l;
    }
}

/* Lane l's accumulators back into its run (it leaves the lanes: stopped, or its last tick next). */
static void sync_out(const loop_lanes *G, int l, op_sim *s)
{
    op_metrics_acc *a = &s->acc;
    int i;
    if (G->env_cls[l] >= 0) { /* its class's cursors: where its own would be */
        const op_env_cursors *c = &G->cls_cur[G->env_cls[l]];
        s->cur.grade = c->grade;
        s->cur.wind = c->wind;
        s->cur.aero = c->aero;
        s->cur.mu = c->mu;
    }
    s->rs = G->cls_rs[G->ref_cls[l]];
    if (G->law[l] == LAW_PID || G->law[l] == LAW_PID_TC) { /* the PID's memory, its traction control's */
        void *cs = op_loop_state(s->loop, OP_ROLE_CONTROLLER);
        op_pid_state *ps = G->law[l] == LAW_PID_TC ? &((op_pid_tc_state *)cs)->pid : (op_pid_state *)cs;
        ps->I_mps2 = G->pid_I[l];
        ps->T_prev_Nm = G->pid_T[l];
        ps->F_cut_N = G->pid_F[l];
        if (G->law[l] == LAW_PID_TC) {
            op_pid_tc_state *ts = (op_pid_tc_state *)cs;
            ts->T_lim_Nm = G->tc_lim[l];
            ts->excess_prev = G->tc_eprev[l];
            ts->slip_prev = G->tc_sprev[l];
            ts->slip_rate = G->tc_rate[l];
        }
    }
    for (i = 0; i < 7; ++i) {
        a->prev[i] = G->prev[i][l];
        a->integ[i] = G->integ[i][l];
    }
    a->prev_e2 = G->prev_e2[l]; a->prev_dT2 = G->prev_dT2[l]; a->e2 = G->e2[l]; a->dT2 = G->dT2[l];
    a->n_sat = (int64_t)G->n_sat[l]; a->n_above = (int64_t)G->n_above[l]; a->n_past_peak = (int64_t)G->n_past_peak[l];
    a->n_jerk = (int64_t)G->n_jerk[l]; a->n_mu_above = (int64_t)G->n_mu_above[l];
    a->road_mu_min = G->road_mu_min[l]; a->road_mu_prev = G->road_mu_prev[l]; a->slip_after = G->slip_after[l];
    a->x_last = G->x_last[l]; a->x_far = G->x_far[l]; a->rollback = G->rollback[l]; a->a_prev = G->a_prev[l];
    a->jerk2 = G->jerk2[l]; a->E_brake = G->E_brake[l]; a->P_brake_left = G->P_left[l];
    a->dropped = (int32_t)G->dropped[l]; a->detected = (int32_t)G->detected[l]; a->k_drop = (int32_t)G->k_drop[l];
    a->k_detect = (int32_t)G->k_detect[l]; a->estimating = (int32_t)G->estimating[l]; a->mu_err_max = G->mu_err_max[l];
    a->v_err_max = G->v_err_max[l]; a->x_err_max = G->x_err_max[l];
    for (i = 0; i < LM_N; ++i) a->M[k_lm[i]] = G->M[i][l];
    for (i = 0; i < OP_NX; ++i) {
        s->plant.y[i] = G->y[i][l];
        s->plant.f[i] = G->f[i][l];
    }
    for (i = 0; i < 9; ++i) s->plant.jac[i] = G->jac[i][l];
    s->plant.T_req_Nm = G->T_req[l];
    a->plant_steps = G->plant_steps[l];
    s->plant.jac_age = G->jac_age[l];
    s->plant.last_steps = G->last_steps[l];
    s->plant.k = G->k;
    s->k_end = G->k_end;
}

/* Lane l of the SoA outputs from a plant's outputs the scalar right-hand side evaluated. */
static void soa_from_plant(int l, const op_plant_run *p, double out[LO_N][NL])
{
    const op_plant_out *o = &p->o;
    out[LO_A][l] = o->a_mps2; out[LO_FXF][l] = o->Fx_f_N; out[LO_FXR][l] = o->Fx_r_N; out[LO_FZF][l] = o->Fz_f_N;
    out[LO_FZR][l] = o->Fz_r_N; out[LO_MUF][l] = o->mu_f; out[LO_MUR][l] = o->mu_r; out[LO_SF][l] = o->slip_f;
    out[LO_SR][l] = o->slip_r; out[LO_FA][l] = o->Fa_N; out[LO_RF][l] = o->Froll_f_Nm; out[LO_RR][l] = o->Froll_r_Nm;
    out[LO_BF][l] = o->Fbrk_f_Nm; out[LO_BR][l] = o->Fbrk_r_Nm;
}

/* Lane l's outputs into its plant (op_plant_run_evaluated reads them where a check fails). */
static void plant_out_from_soa(int l, op_plant_run *p, double out[LO_N][NL])
{
    op_plant_out *o = &p->o;
    o->a_mps2 = out[LO_A][l]; o->Fx_f_N = out[LO_FXF][l]; o->Fx_r_N = out[LO_FXR][l]; o->Fz_f_N = out[LO_FZF][l];
    o->Fz_r_N = out[LO_FZR][l]; o->mu_f = out[LO_MUF][l]; o->mu_r = out[LO_MUR][l]; o->slip_f = out[LO_SF][l];
    o->slip_r = out[LO_SR][l]; o->Fa_N = out[LO_FA][l]; o->Froll_f_Nm = out[LO_RF][l]; o->Froll_r_Nm = out[LO_RR][l];
    o->Fbrk_f_Nm = out[LO_BF][l]; o->Fbrk_r_Nm = out[LO_BR][l];
    o->Fy_f_N = o->Fy_r_N = 0.0;
}

#define LDG(name) ld(G->name)
#define MAXU(acc, x) st(acc, sel(vgt(x, ld(acc)), x, ld(acc))) /* if (x > acc) acc = x */

/* What a tick of the lanes passes from its stages to its metrics, lane by lane. */
typedef struct {
    double out[LO_N][NL];                     /* the plants' outputs at the tick */
    double xr[NL], vr[NL], ar[NL];            /* the reference (op_ref_eval) */
    double gs[NL], gc[NL];                    /* the controller's sin and cos of the grade (op_grade_cache) */
    double mu_hat[NL], mu_conf[NL];           /* the friction estimate (NaN without one) */
    /* what the controller knows (op_knowledge): position, speed, the driven wheel's speed, aero force, the free
     * axle's force, the driven axle's load and lateral force, the road's peak friction, the grade */
    double kx[NL], kv[NL], kwf[NL], kFa[NL], kFxr[NL], kFzf[NL], kFyf[NL], kmu_peak[NL], kgrade[NL];
    double T[NL], lim[NL], P[NL], Preg[NL], Pb[NL]; /* the torque held, limited (1: yes), the hub's and regen
                                                       power, the brake power (op_plant_run_hold) */
} tick_vals;

/* The first lane of a mask (not empty): an empty lane takes its numbers, never read. */
static int first_lane(int fast)
{
    int l0 = 0;
    while (!((fast >> l0) & 1)) ++l0;
    return l0;
}

/* op_sim_tick_env of the lanes in @p fast: a class's signals evaluated once for its members (classes_in), a lane
 * with a signal by position on its own. */
static void sample_fast(op_sim *sims, int fast, int32_t k, loop_lanes *G)
{
    op_real val[NL][4];
    int l, changed[NL];
    for (l = 0; l < NL; ++l) {
        changed[l] = 0;
        if (((fast >> l) & 1) && G->env_cls[l] < 0) {
            sims[l].plant.y[OP_X] = G->y[OP_X][l]; /* the position a position signal is sampled at */
            sims[l].plant.k = k;
            op_sim_tick_env(&sims[l]);
            G->env_new[l] = G->grade_new[l] = 1;
        } else if (G->env_members[l] & fast) { /* a class's first lane (its own run may have stopped) */
            /* sample_env (sim.c) of a time grid: the signals at t = k dt (never the last tick here) */
            const op_profiles *p = sims[l].prof;
            op_env_cursors *c = &G->cls_cur[l];
            const op_real t = (op_real)k * sims[l].cfg->dt_s; /* its first lane's run may have stopped */
            val[l][0] = op_signal_eval(&p->grade_rad, &c->grade, t, 0);
            val[l][1] = op_signal_eval(&p->wind_mps, &c->wind, t, 0);
            val[l][2] = op_signal_eval(&p->aero_factor, &c->aero, t, 0);
            val[l][3] = op_signal_eval(&p->mu_scale, &c->mu, t, 0);
            changed[l] = memcmp(val[l], G->cls_val[l], sizeof val[l]) != 0;
            if (changed[l]) memcpy(G->cls_val[l], val[l], sizeof val[l]);
        }
    }
    for (l = 0; l < NL; ++l) {
        const int r = G->env_cls[l];
        op_real *lv = G->lane_val[l];
        op_real g;
        if (!((fast >> l) & 1) || r < 0) continue;
        G->env_new[l] = G->grade_new[l] = 0;
        if (!changed[r]) continue; /* the same signals and offset: the plant's environment holds them already */
        g = val[r][0] + sims[l].prof->grade_offset_rad; /* sample_env's grade */
        G->grade_new[l] = memcmp(&g, &lv[0], sizeof g) != 0;
        G->env_new[l] = G->grade_new[l] || memcmp(&val[r][1], &lv[1], 3 * sizeof g) != 0;
        if (!G->env_new[l]) continue;
        lv[0] = g;
        memcpy(&lv[1], &val[r][1], 3 * sizeof g);
        op_plant_run_set_env(&sims[l].plant, lv[0], lv[1], lv[2], lv[3], 0.0);
    }
}

/* op_sim_tick_env and op_plant_run_eval of the lanes in @p fast, from the lanes' states: f, the outputs, the
 * Jacobian where a lane refreshes it, the checks. Returns the lanes that stopped (their metrics into their runs). */
OP_AVX2 static int eval_fast(op_sim *sims, int fast, int32_t k, loop_lanes *G, lane_cache *lc, tick_vals *tv)
{
    double (*const y)[NL] = G->y, (*const f)[NL] = G->f, (*const out)[NL] = tv->out;
    double jac_t[9][NL], ok[NL], fresh_m[NL];
    double (*jac)[NL] = jac_t; /* the Jacobians the tick evaluates: into the lanes' own where every lane takes one */
    int32_t fresh[NL];
    int any_fresh = 0, fresh_bits = 0, l, i, bad, stopped = 0;
    const int l0 = first_lane(fast);
    sample_fast(sims, fast, k, G);
    for (l = 0; l < NL; ++l) {
        const int live = (fast >> l) & 1;
        const op_plant_run *p = &sims[live ? l : l0].plant;
        /* the slot's constants: reloaded where the environment changed (the request held is the one tick_fast
         * stored; brakes and the second motor's request do not change in the lanes) */
        if ((live && G->env_new[l]) || lc->pr[l] != p) op_lanes_load(lc, l, p);
        fresh[l] = live && (op_plant_jac_due(k, G->jac_every[l], G->jac_age[l], G->last_steps[l]) ||
                            (G->env_new[l] && op_plant_run_env_moved(p)));
        fresh_m[l] = fresh[l];
        any_fresh |= fresh[l];
        fresh_bits |= fresh[l] << l;
        if (!live)
            for (i = 0; i < OP_NX; ++i) y[i][l] = y[i][l0];
    }
    st(lc->c.T_req, ld(G->T_req)); /* the request held: the lanes' (the plant's is written when a lane leaves) */
    if (fresh_bits == fast) jac = G->jac; /* the masked lanes' Jacobians are never read */
    op_lanes_deriv(&lc->c, (const double(*)[NL])y, f, any_fresh ? jac : 0, ok, out);
    for (l = 0; l < NL; ++l) {
        if (!((fast >> l) & 1) || ok[l] != 0.0) continue;
        { /* the scalar right-hand side where the lanes' does not reach */
            op_plant_run *p = &sims[l].plant;
            op_real yl[OP_NX], fl[OP_NX], jl[9];
            for (i = 0; i < OP_NX; ++i) yl[i] = y[i][l];
            op_plant_deriv(&p->pm, &p->env, yl, lc->c.T_req[l], fl, &p->o, fresh[l] ? jl : 0);
            soa_from_plant(l, p, out);
            for (i = 0; i < OP_NX; ++i) f[i][l] = fl[i];
            if (fresh[l])
                for (i = 0; i < 9; ++i) jac[i][l] = jl[i];
        }
    }
    if (any_fresh && jac != G->jac) { /* the lanes that refresh their Jacobian take it; the others keep theirs */
        const V fm = vne(ld(fresh_m), bc(0.0));
        for (i = 0; i < 9; ++i) st(G->jac[i], sel(fm, ld(jac[i]), ld(G->jac[i])));
    }
    { /* op_plant_run_evaluated's checks: a lane that fails one takes the scalar function for its status */
        const V zero = bc(0.0), wm = ld(G->wheel_max);
        V fin = vfinite(ld(out[LO_A]));
        for (i = 0; i < OP_NX; ++i) fin = vand(fin, vfinite(ld(y[i])));
        {
            const V div = vor(vor(vgt(vabs(ld(y[OP_V])), ld(G->v_max)), vgt(vabs(ld(y[OP_WF])), wm)),
                              vgt(vabs(ld(y[OP_WR])), wm));
            const V lift = vor(vlt(ld(out[LO_FZF]), zero), vlt(ld(out[LO_FZR]), zero));
            bad = (vbits(vandnot(fin, veq(zero, zero))) | vbits(div) | vbits(lift)) & fast;
        }
    }
    for (l = 0; l < NL; ++l) {
        op_sim *s;
        op_plant_run *p;
        if (!((fast >> l) & 1)) continue;
        s = &sims[l];
        p = &s->plant;
        if ((bad >> l) & 1) {
            sync_out(G, l, s); /* its state and metrics before this tick (the lanes below write every lane) */
            plant_out_from_soa(l, p, out);
            s->status = op_plant_run_evaluated(p, fresh[l]); /* not OP_OK: the run stops at this tick */
            stopped |= 1 << l;
            continue;
        }
        if (fresh[l]) {
            G->jac_age[l] = 0;
            p->env_jac = p->env;
        } else {
            ++G->jac_age[l];
        }
    }
    return stopped;
}

/* What the controllers know at tick k (op_loop_tick's sensor and estimator): the truth the ideal sensor and
 * estimator pass on, in lanes (op_plant_run_truth, the front driven, a straight road); a lane with another sensor or
 * estimator runs them run by run on its truth and takes their knowledge. */
OP_AVX2 static void know_fast(op_sim *sims, int fast, int32_t k, loop_lanes *G, const lane_consts *c, tick_vals *tv)
{
    const V zero = bc(0.0), Br = ld(tv->out[LO_BR]);
    int l;
    /* (a division skipped where it is exact without: B_r / r of a brake torque +-0 is B_r) */
    st(tv->kFxr, vadd(ld(tv->out[LO_FXR]), vbits(vne(Br, zero)) & fast ? vdiv(Br, ld(c->r)) : Br));
    st(tv->kx, ld(G->y[OP_X]));
    st(tv->kv, ld(G->y[OP_V]));
    st(tv->kwf, ld(G->y[OP_WF]));
    st(tv->kFa, ld(tv->out[LO_FA]));
    st(tv->kFzf, ld(tv->out[LO_FZF]));
    st(tv->kFyf, zero);
    st(tv->kmu_peak, vmul(ld(c->Df), ld(c->mus)));
    st(tv->mu_hat, bc(NAN));
    st(tv->mu_conf, bc(NAN));
    st(tv->kgrade, ld(c->grade)); /* the ideal estimator's: the road's (the masked lanes' never read) */
    if (!(vbits(vne(LDG(sensed), zero)) & fast)) return;
    for (l = 0; l < NL; ++l) {
        op_sim *s;
        op_plant_run *p;
        const op_loop *L;
        op_truth tr;
        op_meas me;
        op_knowledge kn;
        int i;
        if (!((fast >> l) & 1) || G->sensed[l] == 0.0) continue;
        s = &sims[l];
        p = &s->plant;
        L = s->loop;
        for (i = 0; i < OP_NX; ++i) p->y[i] = G->y[i][l]; /* the plant as the scalar tick has it */
        plant_out_from_soa(l, p, tv->out);
        op_plant_run_truth(p, (op_real)k * s->cfg->dt_s, &tr);
        L->stage[OP_ROLE_SENSOR]->sensor(&L->params[OP_ROLE_SENSOR], op_loop_state(s->loop, OP_ROLE_SENSOR), &tr, &me);
        L->stage[OP_ROLE_ESTIMATOR]->estimator(&L->params[OP_ROLE_ESTIMATOR],
                                               op_loop_state(s->loop, OP_ROLE_ESTIMATOR), &me, &kn);
        tv->kx[l] = kn.x_m; tv->kv[l] = kn.v_mps; tv->kwf[l] = kn.omega_f_radps; tv->kFa[l] = kn.Fa_N;
        tv->kFxr[l] = kn.Fx_r_N; tv->kFzf[l] = kn.Fz_f_N; tv->kFyf[l] = kn.Fy_f_N; tv->kmu_peak[l] = kn.mu_peak;
        tv->kgrade[l] = kn.grade_rad; tv->mu_hat[l] = kn.mu_hat; tv->mu_conf[l] = kn.mu_conf;
    }
}

/* The reference and the controller's grade of the lanes in @p fast at tick k (op_ref_eval once per class,
 * op_grade_cache_update run by run). */
static void inputs_fast(op_sim *sims, int fast, int32_t k, loop_lanes *G, tick_vals *tv)
{
    const int l0 = first_lane(fast);
    int l;
    for (l = 0; l < NL; ++l) {
        const op_sim *s;
        if (!(G->ref_members[l] & fast)) continue;
        s = &sims[l]; /* a class's first lane (its run may have stopped: its profile and grid stay) */
        op_ref_eval(&s->prof->ref, &G->cls_rs[l], (op_real)k * s->cfg->dt_s, (op_real)(k + 1) * s->cfg->dt_s, 0,
                    k + 1 == s->cfg->n_steps, &tv->xr[l], &tv->vr[l], &tv->ar[l]);
    }
    for (l = 0; l < NL; ++l) {
        const int live = (fast >> l) & 1, r = G->ref_cls[live ? l : l0];
        op_grade_cache *gr;
        tv->xr[l] = tv->xr[r];
        tv->vr[l] = tv->vr[r];
        tv->ar[l] = tv->ar[r];
        if (!live) continue;
        if (G->grade_new[l] || G->sensed[l] != 0.0) { /* the grade it knows may have changed: the controller's cache */
            const op_stage *ctrl = sims[l].loop->stage[OP_ROLE_CONTROLLER];
            void *cs = op_loop_state(sims[l].loop, OP_ROLE_CONTROLLER);
            gr = ctrl == &op_fc_stage       ? &((op_fc_state *)cs)->grade
                 : ctrl == &op_pid_stage    ? &((op_pid_state *)cs)->grade
                 : ctrl == &op_pid_tc_stage ? &((op_pid_tc_state *)cs)->pid.grade : &((op_fcts_state *)cs)->grade;
            op_grade_cache_update(gr, tv->kgrade[l]);
            G->gs[l] = gr->sin_grade;
            G->gc[l] = gr->cos_grade;
        }
        tv->gs[l] = G->gs[l];
        tv->gc[l] = G->gc[l];
    }
    for (l = 0; l < NL; ++l) {
        if ((fast >> l) & 1) continue;
        tv->gs[l] = tv->gs[l0];
        tv->gc[l] = tv->gc[l0];
    }
}

/* op_ctrl_capacity_mu without slip feedback on every lane: mu_usable, the known friction, or the estimate blended
 * towards mu_fallback while its confidence is low. */
OP_AVX2 static V capacity_fast(loop_lanes *G, int fast, V mu_peak, const tick_vals *tv)
{
    const V zero = bc(0.0), one = bc(1.0);
    V mu = sel(vand(vne(LDG(known), zero), vfinite(mu_peak)), vmul(LDG(mu_margin), mu_peak), LDG(mu_usable));
    const V mh = ld(tv->mu_hat), mc = ld(tv->mu_conf);
    const V est = vand(vne(LDG(estimated), zero), vfinite(mh));
    if (vbits(est) & fast) {
        const V cmin = LDG(conf_min);
        const V blend = vand(vand(vgt(cmin, zero), vfinite(mc)), vlt(mc, cmin));
        V m = mh;
        if (vbits(vand(est, blend)) & fast) {
            const V w = sel(vgt(mc, zero), vdiv(mc, cmin), zero);
            const V Fy = ld(tv->kFyf), Fz = ld(tv->kFzf);
            const V curve = vand(vand(vne(LDG(lateral), zero), vfinite(Fy)), vand(vne(Fy, zero), vgt(Fz, zero)));
            V fb = LDG(fallback), safe;
            if (vbits(vand(curve, vand(est, blend))) & fast) { /* in a curve: the fallback beyond its use */
                const V uy = vdiv(vdiv(Fy, Fz), LDG(mu_margin));
                fb = sel(curve, vsqrt(vadd(vmul(fb, fb), vmul(uy, uy))), fb);
            }
            safe = sel(vlt(fb, m), fb, m);
            m = sel(blend, vadd(vmul(w, m), vmul(vsub(one, w), safe)), m);
        }
        mu = sel(est, vmul(LDG(mu_margin), m), mu);
    }
    return mu;
}

/* op_pid_step's law on the lanes in @p ispid (the rest as they were): conditional integration, back-calculation
 * towards zero, the cascade, the net force with a_c for a_ref, held within [lo, hi]. */
OP_AVX2 static void pid_fast(loop_lanes *G, const lane_consts *c, V ispid, V hi, V lo, V Fxr_k, V Fa,
                             const tick_vals *tv, V *Fcmd, V *sat, V *Aeff, V *Feff)
{
    const V zero = bc(0.0), tol = bc(OP_PID_LIMIT_TOL_NM), all = veq(zero, zero);
    const V m = LDG(m), mr = vmul(m, LDG(r)), dt = LDG(dt), x = ld(tv->kx), v = ld(tv->kv);
    const V Tap = ld(c->T_req), Tp = LDG(pid_T), Fc = LDG(pid_F), I0 = LDG(pid_I);
    const V vt = vadd(ld(tv->vr), sel(vne(LDG(pos), zero), vmul(LDG(Kx), vsub(ld(tv->xr), x)), zero));
    const V e = vsub(vt, v);
    const V excess = vsub(vdiv(vsub(Tap, Tp), mr), vdiv(Fc, m));
    const V hh = vor(vlt(Tap, vsub(Tp, tol)), vgt(Fc, zero)), hl = vor(vgt(Tap, vadd(Tp, tol)), vlt(Fc, zero));
    const V hold = vor(vand(hh, vgt(e, zero)), vand(hl, vlt(e, zero)));
    V I = sel(vandnot(hold, all), vadd(I0, vmul(vmul(dt, LDG(Ki)), e)), I0);
    {
        const V I1 = vadd(I, vdiv(vmul(dt, excess), LDG(Tt)));
        const V down = vand(vgt(I, zero), vlt(I1, I));
        const V up = vandnot(down, vand(vlt(I, zero), vgt(I1, I)));
        V In = sel(down, sel(vgt(I1, zero), I1, zero), I);
        In = sel(up, sel(vlt(I1, zero), I1, zero), In);
        I = sel(vor(hh, hl), In, I);
    }
    {
        const V a_c = vadd(vadd(ld(tv->ar), vmul(LDG(Kp), e)), I);
        /* op_ctrl_net_force with a_c: F_ref's terms but the acceleration's */
        const V Fp = vadd(vadd(vadd(neg(Fxr_k), Fa), vmul(vmul(m, LDG(g)), ld(tv->gs))), vmul(m, a_c));
        const V F1 = sel(vgt(Fp, hi), hi, Fp);
        const V F2 = sel(vlt(F1, lo), lo, F1);
        st(G->pid_I, sel(ispid, I, I0));
        st(G->pid_F, sel(ispid, vsub(Fp, F2), Fc));
        *Fcmd = sel(ispid, F2, *Fcmd);
        *sat = sel(ispid, vne(F2, Fp), *sat);
        *Aeff = sel(ispid, a_c, *Aeff);
        *Feff = sel(ispid, Fp, *Feff);
    }
}

/* pid-tc's traction control (its step after op_pid_step) on the lanes in @p istc: a PI on the slip beyond its target
 * cuts the PID's request T; the others' T as it was. */
OP_AVX2 static V tc_fast(loop_lanes *G, const tick_vals *tv, V istc, V T, V *sat)
{
    const V zero = bc(0.0), one = bc(1.0), dt = LDG(dt), tau = LDG(tc_tau);
    const V sl = vslip(vmul(LDG(r), ld(tv->kwf)), ld(tv->kv), LDG(tc_eps), 0, 0);
    const V as = vabs(sl), sp = LDG(tc_sprev), r0 = LDG(tc_rate);
    const V a = sel(vge(dt, tau), one, vdiv(dt, tau)); /* op_ctrl_rate_filter */
    const V rate = sel(vfinite(sp), vadd(r0, vmul(a, vsub(vdiv(vsub(as, sp), dt), r0))), zero);
    const V aT = vabs(T);
    const V ahead = vadd(as, vmul(LDG(tc_lead), sel(vgt(rate, zero), rate, zero)));
    const V excess = vsub(sel(vgt(vmul(T, sl), zero), ahead, zero), LDG(tc_target));
    const V ep = sel(vgt(excess, zero), excess, zero);
    V lim = vsub(vsub(LDG(tc_lim), vmul(vmul(LDG(tc_Ki), excess), dt)), vmul(LDG(tc_Kp), vsub(ep, LDG(tc_eprev))));
    V cut;
    lim = sel(vgt(lim, aT), aT, lim);
    lim = sel(vlt(lim, zero), zero, lim);
    cut = vand(istc, vlt(lim, aT));
    st(G->tc_rate, sel(istc, rate, r0));
    st(G->tc_sprev, sel(istc, as, sp));
    st(G->tc_lim, sel(istc, lim, LDG(tc_lim)));
    st(G->tc_eprev, sel(istc, ep, LDG(tc_eprev)));
    *sat = vor(*sat, cut);
    return sel(cut, sel(vgt(T, zero), lim, neg(lim)), T);
}

/* The controller and actuator of the paper's loop on every lane (op_loop_tick after know_fast: the reference driver,
 * FCTS (op_fcts_step), FC (op_fc_step), the PID and pid-tc (pid_fast, tc_fast), the torque limit), then
 * op_plant_run_hold's request and powertrain rates. */
OP_AVX2 static void law_fast(loop_lanes *G, const lane_consts *c, int fast, tick_vals *tv)
{
    double (*const y)[NL] = G->y, (*const out)[NL] = tv->out;
    const V zero = bc(0.0), one = bc(1.0);
    const V wf = ld(y[OP_WF]), wr = ld(y[OP_WR]), T = ld(y[OP_T]); /* the truth: the actuator's, the power's */
    const V Xr = ld(tv->xr), Vr = ld(tv->vr), Ar = ld(tv->ar), Gs = ld(tv->gs), Gc = ld(tv->gc);
    const V mu_peak = vmul(ld(c->Df), ld(c->mus)), Fzf = ld(out[LO_FZF]);
    /* what the controller knows (know_fast) */
    const V v = ld(tv->kv), Fxr_k = ld(tv->kFxr), Fzf_k = ld(tv->kFzf), kwf = ld(tv->kwf);
    /* FCTS: the net force (op_ctrl_net_force), the capacity and its bounds (op_ctrl_bounds), the law */
    const V m = LDG(m), r = LDG(r), mg = vmul(m, LDG(g));
    const V ev_k = vsub(v, Vr);
    const V is_static = vne(LDG(fz_static), zero);
    const V dFz = vbits(is_static) & fast ? sel(is_static, vdiv(vmul(mg, vsub(vmul(LDG(lr), Gc), vmul(LDG(hcg), Gs))),
                                                                  vadd(LDG(lf), LDG(lr))),
                                                Fzf_k)
                                          : Fzf_k;
    const V F = vadd(vadd(vadd(neg(Fxr_k), ld(tv->kFa)), vmul(mg, Gs)), vmul(m, Ar));
    const V isfc = veq(LDG(law), bc(LAW_FC));
    const V ispid = vor(veq(LDG(law), bc(LAW_PID)), veq(LDG(law), bc(LAW_PID_TC)));
    /* op_ctrl_capacity_mu; FC without its friction limit has no bound (NaN: op_ctrl_bounds's +-inf) */
    const V mu = sel(vne(LDG(bounded), zero), capacity_fast(G, fast, ld(tv->kmu_peak), tv), bc(NAN));
    const V mu_fin = vfinite(mu), Fz_c = sel(vgt(dFz, zero), dFz, zero);
    const V hi = sel(mu_fin, vmul(mu, Fz_c), bc(INFINITY));
    const V lo = sel(mu_fin, vsub(neg(vmul(mu, Fz_c)), zero), bc(-INFINITY));
    const V above = vgt(F, hi);
    V sat = vor(above, vlt(F, lo));
    const V up = vsub(hi, F), down = vsub(F, lo);
    const V mk = sel(vlt(up, down), up, down);
    const V pos = vne(LDG(pos), zero);
    const V es = LDG(e_scale), e1 = sel(pos, vsub(ld(tv->kx), Xr), ev_k);
    const V t1 = vtanh_lanes(vbits(vne(es, one)) & fast ? vdiv(e1, es) : e1);
    const int any_pos = vbits(pos) & fast;
    const V eds = LDG(edot_scale);
    const V t2 = any_pos ? vtanh_lanes(vbits(vne(eds, one)) & any_pos ? vdiv(ev_k, eds) : ev_k) : zero;
    V Fcmd = vsub(F, vmul(mk, t1)); /* Eq. 29, stable sign */
    V Aeff = Ar, Feff = F;          /* the acceleration and net force of the inverse dynamics */
    if (any_pos) {                  /* Eq. 38 */
        const V rr = LDG(r_ratio);
        Fcmd = sel(pos, vsub(F, vmul(vdiv(mk, vadd(rr, one)), vadd(vmul(rr, t1), t2))), Fcmd);
    }
    Fcmd = sel(sat, sel(above, hi, lo), Fcmd);
    if (vbits(isfc) & fast) { /* FC: Eqs 12 and 31 with fixed gains, held within the bound where it has one */
        const V Fs = vsub(F, vmul(vmul(m, LDG(K)), t1));
        V Ffc = Fs, sfc;
        if (any_pos) Ffc = sel(pos, vsub(vsub(F, vmul(vmul(m, LDG(K1)), t1)), vmul(vmul(m, LDG(K2)), t2)), Fs);
        sfc = vor(vgt(Ffc, hi), vlt(Ffc, lo));
        Ffc = sel(sfc, sel(vgt(Ffc, hi), hi, lo), Ffc);
        Fcmd = sel(isfc, Ffc, Fcmd);
        sat = sel(isfc, sfc, sat);
    }
    if (vbits(ispid) & fast) /* the PID (op_pid_step): its acceleration a_c for a_ref, its net force all of F */
        pid_fast(G, c, ispid, hi, lo, Fxr_k, ld(tv->kFa), tv, &Fcmd, &sat, &Aeff, &Feff);
    {
        /* the inverse dynamics (op_ctrl_apply, op_inverse_torque_c) */
        const V a_cmd = vadd(Aeff, vdiv(vsub(Fcmd, Feff), m));
        const V u = vdiv(vmul(r, kwf), LDG(vroll));
        const V sg = vdiv(u, vsqrt(vadd(one, vmul(u, u))));
        const V Tpid = vadd(vadd(vdiv(vmul(LDG(J), a_cmd), r), vmul(r, Fcmd)),
                            vmul(vmul(vmul(vmul(r, LDG(froll)), dFz), Gc), sg));
        const V istc = veq(LDG(law), bc(LAW_PID_TC));
        const V Treq = vbits(istc) & fast ? tc_fast(G, tv, istc, Tpid, &sat) : Tpid;
        /* the torque limit (op_torque_limit): derated over the last tenth below omega_max */
        const V wmax = LDG(w_max), aw = vabs(wf), band = vmul(bc(0.1), wmax);
        const V der = vgt(aw, vsub(wmax, band)), fwd = vgt(wf, zero);
        const V fr0 = vbits(der) & fast ? vdiv(vsub(wmax, aw), band) : zero; /* read only where derated */
        const V fr = sel(vlt(fr0, zero), zero, fr0);
        const V hiT = sel(vand(der, fwd), vmul(LDG(T_max), fr), LDG(T_max));
        const V loT = sel(vandnot(fwd, der), vmul(LDG(T_min), fr), LDG(T_min));
        const V Tout = sel(vgt(Treq, hiT), hiT, sel(vlt(Treq, loT), loT, Treq));
        const V P = vmul(T, wf);
        /* what limited the command (op_loop_limited): the law, the actuator, the force past the road's peak */
        const V past = vgt(vabs(Fcmd), vmul(mu_peak, sel(vgt(Fzf, zero), Fzf, zero)));
        const V lim = vor(vor(sat, vne(Tout, Treq)), past);
        const V wn2 = ld(c->wn2), tz = ld(c->two_zw);
        st(tv->T, Tout);
        st(G->pid_T, sel(ispid, Tpid, LDG(pid_T))); /* the request as the PID sent it */
        st(tv->lim, sel(lim, one, zero));
        st(tv->P, P);
        st(tv->Preg, sel(vlt(P, zero), neg(P), zero));
        /* op_plant_run_hold: the brake power with the tick's brakes (none change), the request held */
        st(tv->Pb, vadd(vmul(ld(out[LO_BF]), wf), vmul(ld(out[LO_BR]), wr)));
        st(G->f[OP_DT], vsub(vmul(wn2, vsub(Tout, T)), vmul(tz, ld(y[OP_DT]))));
        st(G->f[OP_DT2], vsub(vmul(wn2, vsub(zero, ld(y[OP_T2]))), vmul(tz, ld(y[OP_DT2]))));
    }
}

/* metrics_tick of every lane at tick k (not the first or the last): record_friction, record_driving,
 * record_metrics, count_held. */
OP_AVX2 static void metrics_fast(loop_lanes *G, const lane_consts *c, int32_t k, const tick_vals *tv)
{
    const double (*const y)[NL] = (const double(*)[NL])G->y, (*const out)[NL] = (const double(*)[NL])tv->out;
    const V zero = bc(0.0), one = bc(1.0);
    const V x = ld(y[OP_X]), v = ld(y[OP_V]), wf = ld(y[OP_WF]), wr = ld(y[OP_WR]);
    const V T = ld(y[OP_T]), T2 = ld(y[OP_T2]), Df = ld(c->Df), mus = ld(c->mus);
    const V Vr = ld(tv->vr), nanr = vne(Vr, Vr), Pb = ld(tv->Pb);
    const V ev = sel(nanr, zero, vsub(v, Vr));
    const V e = sel(nanr, zero, sel(vne(LDG(cfg_pos), zero), vsub(x, ld(tv->xr)), vsub(v, Vr)));
    const V dt = LDG(dt), hdt = vmul(bc(0.5), dt);
    int i;
    st(G->x_last, x);
    st(G->E_brake, vadd(LDG(E_brake), vmul(hdt, vadd(LDG(P_left), Pb))));
    st(G->P_left, Pb);
    { /* record_friction: the road's lowest friction, a drop of it, the driven wheel's slip after it */
        const V road_mu = vmul(Df, mus), prev = LDG(road_mu_prev);
        const V drop = vand(vfinite(prev), vlt(road_mu, vmul(bc(0.8), prev)));
        const V sf = vabs(ld(out[LO_SF]));
        const V dropped = sel(drop, one, LDG(dropped));
        V after = sel(drop, zero, LDG(slip_after));
        st(G->road_mu_min, sel(vlt(road_mu, LDG(road_mu_min)), road_mu, LDG(road_mu_min)));
        st(G->detected, sel(drop, zero, LDG(detected)));
        st(G->k_drop, sel(drop, bc((double)k), LDG(k_drop)));
        st(G->road_mu_prev, road_mu);
        after = sel(vand(vne(dropped, zero), vgt(sf, after)), sf, after);
        st(G->dropped, dropped);
        st(G->slip_after, after);
        { /* the estimates of speed and position: their largest errors */
            const V ve = vabs(vsub(ld(tv->kv), v)), xe = vabs(vsub(ld(tv->kx), x));
            st(G->v_err_max, sel(vgt(ve, LDG(v_err_max)), ve, LDG(v_err_max)));
            st(G->x_err_max, sel(vgt(xe, LDG(x_err_max)), xe, LDG(x_err_max)));
        }
        { /* the estimate: how long it took to find the drop, its largest error */
            const V mh = ld(tv->mu_hat), fin = vfinite(mh), err = vabs(vsub(mh, road_mu));
            const V det = vand(vand(vne(dropped, zero), veq(LDG(detected), zero)),
                               vand(fin, vle(err, vmul(bc(0.2), road_mu))));
            st(G->detected, sel(det, one, LDG(detected)));
            st(G->k_detect, sel(det, bc((double)k), LDG(k_detect)));
            st(G->estimating, sel(fin, one, LDG(estimating)));
            st(G->mu_err_max, sel(vand(fin, vgt(err, LDG(mu_err_max))), err, LDG(mu_err_max)));
        }
    }
    { /* record_driving: the furthest point and the roll back from it; the jerk */
        const V a = ld(out[LO_A]), ap = LDG(a_prev);
        const V far = sel(vgt(x, LDG(x_far)), x, LDG(x_far));
        const V back = vsub(far, x);
        st(G->x_far, far);
        st(G->rollback, sel(vgt(back, LDG(rollback)), back, LDG(rollback)));
        if (k > 1) {
            const V jm = vfinite(ap);
            const V j = vdiv(vsub(a, ap), dt);
            st(G->jerk2, sel(jm, vadd(LDG(jerk2), vmul(j, j)), LDG(jerk2)));
            st(G->n_jerk, sel(jm, vadd(LDG(n_jerk), one), LDG(n_jerk)));
        }
        st(G->a_prev, a);
    }
    { /* record_metrics: the integrals (trapezoids), the maxima, the finals */
        const V P2 = vadd(vmul(T, wf), vmul(T2, wr));
        const V cc[7] = {vabs(e), vadd(vabs(T), vabs(T2)), vabs(P2), sel(vgt(P2, zero), P2, zero),
                         sel(vlt(P2, zero), neg(P2), zero), ld(tv->P), ld(tv->Preg)};
        const V rate = vadd(ld(y[OP_DT]), ld(y[OP_DT2])), e2 = vmul(e, e), dTs = vmul(rate, rate);
        const V amf = vabs(ld(out[LO_MUF])), amr = vabs(ld(out[LO_MUR]));
        for (i = 0; i < 7; ++i) {
            st(G->integ[i], vadd(ld(G->integ[i]), vmul(hdt, vadd(ld(G->prev[i]), cc[i]))));
            st(G->prev[i], cc[i]);
        }
        st(G->e2, vadd(LDG(e2), vmul(hdt, vadd(LDG(prev_e2), e2))));
        st(G->dT2, vadd(LDG(dT2), vmul(hdt, vadd(LDG(prev_dT2), dTs))));
        st(G->prev_e2, e2);
        st(G->prev_dT2, dTs);
        MAXU(G->M[LM_ERR], cc[0]);
        MAXU(G->M[LM_SPEED_ERR], vabs(ev));
        MAXU(G->M[LM_MU_F], amf);
        MAXU(G->M[LM_MU_R], amr);
        MAXU(G->M[LM_CMU_F], amf); /* op_combined_mu on a straight road: |mu| */
        MAXU(G->M[LM_CMU_R], amr);
        MAXU(G->M[LM_TORQUE], vabs(T));
        MAXU(G->M[LM_TORQUE], vabs(T2));
        MAXU(G->M[LM_SLIP_F], vabs(ld(out[LO_SF])));
        MAXU(G->M[LM_SLIP_R], vabs(ld(out[LO_SR])));
        st(G->M[LM_FINAL_ERR], e);
        st(G->M[LM_FINAL_SPEED], v);
    }
    { /* count_held (not the last tick): the driven tire past its peak slip or its usable friction */
        const V past = vgt(vabs(ld(out[LO_SF])), LDG(slip_peak));
        const V mr = LDG(margin_road);
        const V allowed = sel(vgt(mr, zero), vmul(vmul(mr, Df), mus), LDG(mu_usable_cfg));
        const V mu_above = vgt(vabs(ld(out[LO_MUF])), vmul(allowed, bc(1.0 + OP_MU_TOL)));
        st(G->n_above, vadd(LDG(n_above), sel(vor(mu_above, past), one, zero)));
        st(G->n_mu_above, vadd(LDG(n_mu_above), sel(mu_above, one, zero)));
        st(G->n_past_peak, vadd(LDG(n_past_peak), sel(past, one, zero)));
        st(G->n_sat, vadd(LDG(n_sat), ld(tv->lim)));
    }
}

/* One tick of the lanes in @p fast (bit l: lane l, each at tick k, not its first or last): op_sim_tick_env, then
 * op_plant_run_eval and op_sim_tick_loop of the paper's loop (fast_ok) in lanes. Returns the lanes that stopped (their
 * metrics out of the lanes, into their runs). */
OP_AVX2 static int tick_fast(op_sim *sims, int fast, int32_t k, loop_lanes *G, lane_cache *lc)
{
    tick_vals tv;
    const int stopped = eval_fast(sims, fast, k, G, lc, &tv);
    fast &= ~stopped;
    if (!fast) return stopped;
    know_fast(sims, fast, k, G, &lc->c, &tv);
    inputs_fast(sims, fast, k, G, &tv);
    law_fast(G, &lc->c, fast, &tv);
    metrics_fast(G, &lc->c, k, &tv);
    G->k_end = k;
    st(G->T_req, ld(tv.T));
    st(lc->c.T_req, ld(tv.T)); /* the request held over the step (the rest of the tick's constants as loaded) */
    return stopped;
}

/* op_plant_run_advance of the lanes in @p fast from the lanes' states (op_lanes_step, the tick's cache as
 * tick_fast left it). */
OP_AVX2 static void advance_fast(op_sim *sims, int fast, loop_lanes *G, const lane_cache *lc)
{
    lane_state ls[NL];
    const int l0 = first_lane(fast);
    int l;
    for (l = 0; l < NL; ++l) {
        const int live = (fast >> l) & 1;
        const int q = live ? l : l0; /* an empty lane: computed with lane l0's numbers, never read */
        memset(&ls[l], 0, sizeof ls[l]);
        ls[l].pr = &sims[q].plant;
        ls[l].done = !live;
        ls[l].h0 = G->h0[q];
        ls[l].straight = 1; /* fast_ok: no curvature */
        ls[l].total = G->total[q];
        ls[l].have_f = 1; /* f and J at the tick */
        ls[l].jac_current = G->jac_age[q] == 0;
    }
    op_lanes_step(ls, lc, G->y, (const double(*)[NL])G->f, (const double(*)[NL])G->jac, G->tol);
    for (l = 0; l < NL; ++l) {
        if (!((fast >> l) & 1)) continue;
        G->last_steps[l] = ls[l].taken;
        G->plant_steps[l] += (op_real)ls[l].taken; /* op_sim_advance's */
    }
    ++G->k;
}
#undef LDG
#undef MAXU
#endif /* OP_HAVE_AVX2_KERNEL */

void op_sim_run_lanes(int32_t n, op_sim *sims, const op_vehicle_params *vp, const op_powertrain_params *pt,
                      op_loop *const loop[], const op_sim_config *cfg, const op_profiles *prof, const op_real *x0,
                      op_sim_result *res, int32_t simd)
{
    int32_t g, l, i;
    lane_cache lc; /* the group's plant constants, loaded once per run (its slot keeps its plant) */
#if OP_HAVE_AVX2_KERNEL
    loop_lanes G;
#endif
    for (g = 0; g < n; g += OP_LANES) {
        const int32_t w = n - g < OP_LANES ? n - g : OP_LANES;
        op_sim *gs = &sims[g];
        int32_t live = 0;
        int32_t running[OP_LANES];
        for (l = 0; l < w; ++l) {
            op_sim_result *r = &res[g + l];
            op_status st;
            r->status = OP_OK;
            r->k_end = 0;
            r->t_end_s = 0.0;
            r->n_trace_rows = 0;
            for (i = 0; i < OP_N_METRICS; ++i) r->metrics[i] = 0.0;
            st = op_sim_begin(&gs[l], &vp[g + l], &pt[g + l], loop[g + l], &cfg[g + l], &prof[g + l],
                              x0 + (int64_t)(g + l) * OP_NX);
            running[l] = st == OP_OK;
            if (st != OP_OK) r->status = st;
            live += running[l];
        }
        op_lanes_cache_reset(&lc); /* a new group: new plants */
        /* tick 0 run by run (the powertrain's steady start, the first metrics) */
        if (live > 0) tick_generic(gs, w, running, &live, simd, &lc);
#if OP_HAVE_AVX2_KERNEL
        if (simd && op_lanes_simd() && live > 0) {
            /* the paper's loops in lanes from tick 1 to each run's last but one (its last tick run by run), where
             * every run of the group has that loop */
            int fast = 0, all = 1;
            for (l = 0; l < w; ++l) {
                if (!running[l]) continue;
                if (fast_ok(&gs[l])) fast |= 1 << l; else all = 0;
            }
            if (!all) fast = 0;
            for (l = 0; l < w; ++l)
                if ((fast >> l) & 1) sync_in(&G, l, &gs[l]);
            classes_in(&G, gs, fast);
            while (fast) {
                int32_t k = 0, stopped;
                for (l = 0; l < w; ++l) {
                    if (!((fast >> l) & 1)) continue;
                    k = G.k; /* the group's runs tick together: one k */
                    if (k == gs[l].cfg->n_steps) { /* its last tick: out of the lanes */
                        sync_out(&G, l, &gs[l]);
                        fast &= ~(1 << l);
                    }
                }
                if (!fast) break;
                stopped = tick_fast(gs, fast, k, &G, &lc);
                for (l = 0; l < w; ++l) {
                    if (!((stopped >> l) & 1)) continue; /* tick_fast took its metrics out of the lanes */
                    fast &= ~(1 << l);
                    running[l] = 0;
                    --live;
                }
                if (fast) advance_fast(gs, fast, &G, &lc);
            }
        }
#endif
        while (live > 0) tick_generic(gs, w, running, &live, simd, &lc);
        for (l = 0; l < w; ++l) {
            op_sim *s = &gs[l];
            op_sim_result *r = &res[g + l];
            if (r->status != OP_OK && s->k_end < 0) continue; /* refused at the start */
            r->status = s->status;
            r->k_end = s->k_end > 0 ? s->k_end : 0;
            r->t_end_s = (op_real)r->k_end * s->cfg->dt_s;
            op_sim_metrics(s, r->metrics);
        }
    }
}
