/* Closed-loop runner and metric accumulators (docs/architecture.md, "One run, from file to results"). */
#include "onepedal/op_sim.h"

#include <math.h>

static const char *const k_trace_names[] = {
#define X(name, unit, desc) #name,
    OP_TRACE_COLUMNS(X)
#undef X
};
static const char *const k_trace_units[] = {
#define X(name, unit, desc) unit,
    OP_TRACE_COLUMNS(X)
#undef X
};
static const char *const k_trace_descs[] = {
#define X(name, unit, desc) desc,
    OP_TRACE_COLUMNS(X)
#undef X
};
static const char *const k_metric_names[] = {
#define X(name, unit, desc) #name,
    OP_METRIC_LIST(X)
#undef X
};
static const char *const k_metric_units[] = {
#define X(name, unit, desc) unit,
    OP_METRIC_LIST(X)
#undef X
};
static const char *const k_metric_descs[] = {
#define X(name, unit, desc) desc,
    OP_METRIC_LIST(X)
#undef X
};

#define OP_PARAMS_TYPE op_sim_config
static const op_field k_config_fields[] = {OP_SIM_CONFIG_FIELDS(OP_STAGE_FIELD)};
#undef OP_PARAMS_TYPE

const op_field *op_sim_config_fields(int32_t *n)
{
    if (n) *n = OP_COUNT(k_config_fields);
    return k_config_fields;
}

const char *op_trace_name(int32_t i) { return (i >= 0 && i < OP_N_TRACE) ? k_trace_names[i] : 0; }
const char *op_trace_unit(int32_t i) { return (i >= 0 && i < OP_N_TRACE) ? k_trace_units[i] : 0; }
const char *op_trace_desc(int32_t i) { return (i >= 0 && i < OP_N_TRACE) ? k_trace_descs[i] : 0; }
const char *op_metric_name(int32_t i) { return (i >= 0 && i < OP_N_METRICS) ? k_metric_names[i] : 0; }
const char *op_metric_unit(int32_t i) { return (i >= 0 && i < OP_N_METRICS) ? k_metric_units[i] : 0; }
const char *op_metric_desc(int32_t i) { return (i >= 0 && i < OP_N_METRICS) ? k_metric_descs[i] : 0; }

int32_t op_sim_trace_rows(const op_sim_config *cfg)
{
    if (cfg->trace_every <= 0) return 0;
    return cfg->n_steps / cfg->trace_every + 1;
}

static op_real env_value(const op_signal *sg, op_cursor *c, op_real t, op_real x_m, int32_t last)
{
    /* time signals take their left limit at the last tick (op_profiles) */
    return sg->by == OP_BY_POSITION ? op_signal_eval(sg, c, x_m, 0) : op_signal_eval(sg, c, t, last);
}

/* The road slope of a run: the grade signal plus the constant offset (the one place they combine). */
static op_real road_grade(const op_profiles *p, op_real grade_signal_rad) { return grade_signal_rad + p->grade_offset_rad; }

static void sample_env(const op_profiles *p, op_env_cursors *cur, op_real t, int32_t last, op_plant_run *pr)
{
    const op_real x_m = pr->y[OP_X];
    op_plant_run_set_env(pr, road_grade(p, env_value(&p->grade_rad, &cur->grade, t, x_m, last)),
                         env_value(&p->wind_mps, &cur->wind, t, x_m, last),
                         env_value(&p->aero_factor, &cur->aero, t, x_m, last),
                         env_value(&p->mu_scale, &cur->mu, t, x_m, last),
                         p->curvature_1pm.n > 0 ? env_value(&p->curvature_1pm, &cur->curv, t, x_m, last) : 0.0);
}

static int32_t profiles_ok(const op_profiles *p)
{
    return op_reference_ok(&p->ref) && op_signal_ok(&p->grade_rad) && op_signal_ok(&p->wind_mps) &&
           op_signal_ok(&p->aero_factor) && op_signal_ok(&p->mu_scale) && isfinite(p->grade_offset_rad) &&
           (p->pedal.n == 0 || (op_signal_ok(&p->pedal) && p->pedal.by == OP_BY_TIME)) &&
           (p->curvature_1pm.n == 0 || op_signal_ok(&p->curvature_1pm));
}

int32_t op_profiles_sample(const op_sim_config *cfg, const op_profiles *prof, op_real *out)
{
    op_ref_state rs;
    op_env_cursors cur;
    int32_t k;
    if (!(cfg->dt_s > 0.0) || cfg->n_steps < 1 || !profiles_ok(prof) || !out) return OP_ERR_BAD_INPUT;
    op_ref_reset(&prof->ref, &rs);
    op_cursor_reset(&cur.grade);
    op_cursor_reset(&cur.wind);
    op_cursor_reset(&cur.aero);
    op_cursor_reset(&cur.mu);
    for (k = 0; k <= cfg->n_steps; ++k) {
        const op_real t = (op_real)k * cfg->dt_s;
        const int32_t last = k == cfg->n_steps;
        op_real *row = out + (int64_t)k * OP_N_SAMPLED;
        const op_signal *ch[4];
        op_cursor *cc[4];
        int32_t j;
        op_ref_eval(&prof->ref, &rs, t, (op_real)(k + 1) * cfg->dt_s, last, k + 1 == cfg->n_steps, &row[0], &row[1],
                    &row[2]);
        ch[0] = &prof->grade_rad; ch[1] = &prof->wind_mps; ch[2] = &prof->aero_factor; ch[3] = &prof->mu_scale;
        cc[0] = &cur.grade; cc[1] = &cur.wind; cc[2] = &cur.aero; cc[3] = &cur.mu;
        for (j = 0; j < 4; ++j) {
            /* a position signal has no value on the time grid before the run */
            row[3 + j] = ch[j]->by == OP_BY_TIME ? op_signal_eval(ch[j], cc[j], t, last) : NAN;
        }
        row[3] = road_grade(prof, row[3]);
    }
    return OP_OK;
}

static int finite_state(const op_real y[OP_NX])
{
    /* each state on its own: isfinite is a bit test, while a sum of the states would do arithmetic
     * on the subnormal numbers a settled powertrain rate dT/dt decays into (a microcode assist per
     * add on x86: this "one test" version cost 10% of the whole run) */
    int i;
    for (i = 0; i < OP_NX; ++i) {
        if (!isfinite(y[i])) return 0;
    }
    return 1;
}

void op_trace_row_plant(op_real *row, op_real t_s, const op_plant_run *pr)
{
    const op_real *y = pr->y;
    const op_plant_out *o = &pr->o;
    const op_env *env = &pr->env;
    row[OP_TR_t] = t_s;
    row[OP_TR_x] = y[OP_X];
    row[OP_TR_v] = y[OP_V];
    row[OP_TR_a] = o->a_mps2;
    row[OP_TR_omega_f] = y[OP_WF];
    row[OP_TR_omega_r] = y[OP_WR];
    row[OP_TR_torque] = y[OP_T];
    row[OP_TR_torque_rate] = y[OP_DT] + y[OP_DT2]; /* the driven wheels' torque's rate (metric torque_rate_rms) */
    row[OP_TR_torque2] = y[OP_T2];
    row[OP_TR_Fx_f] = o->Fx_f_N;
    row[OP_TR_Fx_r] = o->Fx_r_N;
    row[OP_TR_Fz_f] = o->Fz_f_N;
    row[OP_TR_Fz_r] = o->Fz_r_N;
    row[OP_TR_mu_f] = o->mu_f;
    row[OP_TR_mu_r] = o->mu_r;
    row[OP_TR_slip_f] = o->slip_f;
    row[OP_TR_slip_r] = o->slip_r;
    row[OP_TR_grade] = env->grade_rad;
    row[OP_TR_wind] = env->v_wind_mps;
    row[OP_TR_aero_factor] = env->aero_factor;
    row[OP_TR_Fa] = o->Fa_N;
    row[OP_TR_mu_scale] = env->mu_scale;
    row[OP_TR_mu_road] = pr->pm.vp.D_f * env->mu_scale;
    row[OP_TR_kappa] = env->kappa_1pm;
    row[OP_TR_Fy_f] = o->Fy_f_N;
    row[OP_TR_Fy_r] = o->Fy_r_N;
    row[OP_TR_mu_comb_f] = op_combined_mu(o->mu_f, o->Fx_f_N, o->Fy_f_N, o->Fz_f_N);
    row[OP_TR_mu_comb_r] = op_combined_mu(o->mu_r, o->Fx_r_N, o->Fy_r_N, o->Fz_r_N);
}

void op_trace_row_loop(op_real *row, const op_tick_io *io, op_real T_req_Nm, int32_t limited)
{
    const op_ctrl_output *c = &io->c;
    const op_ctrl_input *in = &io->in;
    const op_driver_output *dr = &io->dr;
    const op_act_output *ao = &io->ao;
    row[OP_TR_x_ref] = in->x_ref_m;
    row[OP_TR_v_ref] = in->v_ref_mps;
    row[OP_TR_a_ref] = in->a_ref_mps2;
    row[OP_TR_error_known] = c->error;
    row[OP_TR_mu_hat] = in->k.mu_hat;
    row[OP_TR_mu_conf] = in->k.mu_conf;
    row[OP_TR_v_hat] = in->k.v_mps;
    row[OP_TR_x_hat] = in->k.x_m;
    row[OP_TR_a_hat] = in->k.a_mps2;
    row[OP_TR_grade_hat] = in->k.grade_rad;
    row[OP_TR_Fz_f_hat] = in->k.Fz_f_N;
    row[OP_TR_omega_f_meas] = in->k.omega_f_radps;
    row[OP_TR_pedal] = dr->pedal;
    row[OP_TR_torque_demand] = dr->T_dem_Nm;
    row[OP_TR_P_batt] = ao->P_batt_W;
    row[OP_TR_soc] = ao->soc;
    row[OP_TR_torque_request] = T_req_Nm;
    row[OP_TR_torque_request_raw] = c->T_req_Nm;
    row[OP_TR_torque_request2] = ao->T2_Nm;
    row[OP_TR_Fx_f_cmd] = c->Fxf_cmd_N;
    row[OP_TR_Fx_max] = c->Fmax_N;
    row[OP_TR_Fx_max_r] = c->Fmax_r_N;
    row[OP_TR_brake_r_request] = c->T_rear_Nm;
    row[OP_TR_F_net] = c->F_N;
    row[OP_TR_gain] = c->gain_N;
    row[OP_TR_saturated] = (op_real)limited;
    /* the brakes held over the tick (the plant's env holds the same), on the car's axles: the actuator's are the
     * loop's axle frame's, the driven axle's first */
    row[OP_TR_brake_f] = in->driven_rear ? ao->T_brake_r_Nm : ao->T_brake_f_Nm;
    row[OP_TR_brake_r] = in->driven_rear ? ao->T_brake_f_Nm : ao->T_brake_r_Nm;
}

static int32_t config_ok(const op_sim_config *cfg)
{
    int32_t i;
    for (i = 0; i < OP_COUNT(k_config_fields); ++i) {
        if (!op_field_ok(&k_config_fields[i], op_field_get(&k_config_fields[i], cfg))) return 0;
    }
    return 1;
}

/* ---- the plant side of a run (op_plant_run) ---- */

void op_plant_run_begin(op_plant_run *pr, const op_vehicle_params *vp, const op_powertrain_params *pt,
                        const op_sim_config *cfg, const op_real x0[OP_NX])
{
    int32_t i;
    op_plant_init(&pr->pm, vp, pt, cfg->dt_s / (op_real)cfg->substeps);
    for (i = 0; i < OP_NX; ++i) {
        pr->y[i] = x0[i];
        pr->f[i] = 0.0;
    }
    for (i = 0; i < 9; ++i) pr->jac[i] = 0.0;
    /* wheels start rolling with zero slip */
    pr->y[OP_WF] = pr->y[OP_V] / vp->r_w_m;
    pr->y[OP_WR] = pr->y[OP_V] / vp->r_w_m;
    pr->env.grade_rad = 0.0;
    pr->env.v_wind_mps = 0.0;
    pr->env.aero_factor = 1.0;
    pr->env.mu_scale = 1.0;
    pr->env.sin_grade = 0.0;
    pr->env.cos_grade = 1.0;
    pr->env.T_brake_f_Nm = 0.0; /* the actuator's, held over each tick */
    pr->env.T_brake_r_Nm = 0.0;
    pr->env.T_req2_Nm = 0.0;
    pr->env.kappa_1pm = 0.0;
    pr->env_jac = pr->env;
    pr->T_req_Nm = 0.0;
    pr->dt_s = cfg->dt_s;
    pr->tol_mps = cfg->tol_mps;
    pr->v_max_mps = cfg->v_max_mps;
    pr->w_max_radps = 2.0 * cfg->v_max_mps / vp->r_w_m;
    pr->substeps = cfg->substeps;
    pr->jac_every = cfg->jac_every;
    pr->jac_age = 0;
    pr->last_steps = 1;
    pr->k = 0;
}

void op_plant_run_set_env(op_plant_run *pr, op_real grade_rad, op_real wind_mps, op_real aero_factor,
                          op_real mu_scale, op_real kappa_1pm)
{
    pr->env.kappa_1pm = kappa_1pm;
    const op_real grade_prev = pr->env.grade_rad;
    pr->env.grade_rad = grade_rad;
    pr->env.v_wind_mps = wind_mps;
    pr->env.aero_factor = aero_factor;
    pr->env.mu_scale = mu_scale;
    /* the grade is piecewise constant in most maneuvers: reuse sin/cos (k = 0 always computes) */
    if (pr->k == 0 || pr->env.grade_rad != grade_prev) op_env_update(&pr->env);
}

int32_t op_plant_run_jac_fresh(const op_plant_run *pr)
{
    /* ROS2 is a W-method: reuse the Jacobian of a recent tick unless the
     * environment changed or the last tick needed step control */
    return op_plant_jac_due(pr->k, pr->jac_every, pr->jac_age, pr->last_steps) || op_plant_run_env_moved(pr);
}

int32_t op_plant_run_env_moved(const op_plant_run *pr)
{
    const op_env *env = &pr->env, *ej = &pr->env_jac;
    return env->grade_rad != ej->grade_rad || env->mu_scale != ej->mu_scale ||
           env->aero_factor != ej->aero_factor || env->v_wind_mps != ej->v_wind_mps ||
           env->T_brake_f_Nm != ej->T_brake_f_Nm || env->T_brake_r_Nm != ej->T_brake_r_Nm ||
           env->kappa_1pm != ej->kappa_1pm;
}

op_status op_plant_run_eval(op_plant_run *pr)
{
    const int32_t fresh = op_plant_run_jac_fresh(pr);
    op_plant_deriv(&pr->pm, &pr->env, pr->y, pr->T_req_Nm, pr->f, &pr->o, fresh ? pr->jac : 0);
    return op_plant_run_evaluated(pr, fresh);
}

op_status op_plant_run_evaluated(op_plant_run *pr, int32_t fresh)
{
    const op_real *y = pr->y;
    if (fresh) {
        pr->jac_age = 0;
        pr->env_jac = pr->env;
    } else {
        ++pr->jac_age;
    }
    if (!finite_state(y) || !isfinite(pr->o.a_mps2)) return OP_ERR_NONFINITE;
    if (fabs(y[OP_V]) > pr->v_max_mps || fabs(y[OP_WF]) > pr->w_max_radps || fabs(y[OP_WR]) > pr->w_max_radps)
        return OP_ERR_DIVERGED;
    if (pr->o.Fz_f_N < 0.0 || pr->o.Fz_r_N < 0.0) return OP_ERR_WHEEL_LIFT;
    /* the curve asks an axle for more than its friction: it cannot follow the path (docs/model.md, "Curves") */
    if (pr->env.kappa_1pm != 0.0 &&
        (fabs(pr->o.Fy_f_N) > pr->pm.vp.D_f * pr->env.mu_scale * pr->o.Fz_f_N ||
         fabs(pr->o.Fy_r_N) > pr->pm.vp.D_r * pr->env.mu_scale * pr->o.Fz_r_N))
        return OP_ERR_OFF_PATH;
    return OP_OK;
}

void op_plant_run_truth(const op_plant_run *pr, op_real t_s, op_truth *tr)
{
    const op_real *y = pr->y;
    const op_plant_out *o = &pr->o;
    tr->t_s = t_s;
    tr->x_m = y[OP_X];
    tr->v_mps = y[OP_V];
    /* the loop's axle frame (docs/model.md, the driven axle): its 'f' channels are the driven axle's, its 'r'
     * channels the free axle's; on the paper's front-driven car the car's front and rear */
    const int rear = pr->pm.drive_r != 0.0;
    tr->omega_f_radps = rear ? y[OP_WR] : y[OP_WF];
    tr->omega_r_radps = rear ? y[OP_WF] : y[OP_WR];
    tr->a_mps2 = o->a_mps2;
    /* the net torque the driven wheel gets: the powertrain's less its brake's */
    tr->T_hub_Nm = y[OP_T] - (rear ? o->Fbrk_r_Nm : o->Fbrk_f_Nm);
    tr->grade_rad = pr->env.grade_rad;
    tr->Fa_N = o->Fa_N;
    /* the free-rolling axle's force: its friction brake is the loop's own actuation (a law that counted
     * it as a resistance would ask for less and track short of the braking it wanted) */
    tr->Fx_r_N = rear ? o->Fx_f_N + o->Fbrk_f_Nm / pr->pm.vp.r_w_m : o->Fx_r_N + o->Fbrk_r_Nm / pr->pm.vp.r_w_m;
    /* with a motor on the rear too ('r' is driven): the force its rolling takes, as a free wheel would feel it at
     * a steady speed (the laws count it in their own rear torque, not in F) */
    if (pr->pm.drive2 != 0.0) tr->Fx_r_N = -o->Froll_r_Nm / pr->pm.vp.r_w_m;
    tr->Fz_f_N = rear ? o->Fz_r_N : o->Fz_f_N;
    tr->mu_peak = (rear ? pr->pm.vp.D_r : pr->pm.vp.D_f) * pr->env.mu_scale;
    tr->T_brake_r_Nm = fabs(rear ? o->Fbrk_f_Nm : o->Fbrk_r_Nm);
    /* the 'r' axle's hub: its motor's torque with a motor on each axle, less its brake's (the brake acts against
     * the wheel's motion: Fbrk carries its sign) */
    tr->T_hub_r_Nm = (pr->pm.drive2 != 0.0 ? y[OP_T2] : 0.0) - (rear ? o->Fbrk_f_Nm : o->Fbrk_r_Nm);
    tr->Fz_r_N = rear ? o->Fz_f_N : o->Fz_r_N;
    tr->kappa_1pm = pr->env.kappa_1pm;
    tr->Fy_f_N = rear ? o->Fy_r_N : o->Fy_f_N;
    tr->Fy_r_N = rear ? o->Fy_f_N : o->Fy_r_N;
    tr->mu_hat = NAN; /* estimates come from an estimator stage */
    tr->mu_conf = NAN;
}

void op_plant_run_start_torque(op_plant_run *pr, op_real T_req_Nm, op_real T_req2_Nm)
{
    pr->y[OP_T] = T_req_Nm;
    pr->y[OP_DT] = 0.0;
    pr->y[OP_T2] = T_req2_Nm; /* an all-wheel-drive car's rear motor (0 with one motor) */
    pr->y[OP_DT2] = 0.0;
    pr->env.T_req2_Nm = T_req2_Nm;
    op_plant_deriv(&pr->pm, &pr->env, pr->y, T_req_Nm, pr->f, &pr->o, pr->jac);
    pr->jac_age = 0;
    pr->env_jac = pr->env;
}

void op_plant_run_hold(op_plant_run *pr, op_real T_req_Nm, op_real T_req2_Nm, op_real T_brake_f_Nm,
                       op_real T_brake_r_Nm, op_real *P_brake_before, op_real *P_brake_after)
{
    const op_real *y = pr->y;
    pr->env.T_req2_Nm = T_req2_Nm; /* the second motor's request: no term of the Jacobian (its lag is exact) */
    /* the brake power with the tick's torques held, the wheels' speeds now */
    *P_brake_before = pr->o.Fbrk_f_Nm * y[OP_WF] + pr->o.Fbrk_r_Nm * y[OP_WR];
    if (T_brake_f_Nm != pr->env.T_brake_f_Nm || T_brake_r_Nm != pr->env.T_brake_r_Nm) {
        /* the brakes for the next tick: the plant's derivative and Jacobian with them */
        pr->env.T_brake_f_Nm = T_brake_f_Nm;
        pr->env.T_brake_r_Nm = T_brake_r_Nm;
        op_plant_deriv(&pr->pm, &pr->env, y, T_req_Nm, pr->f, &pr->o, pr->jac);
        pr->jac_age = 0;
        pr->env_jac = pr->env;
    }
    *P_brake_after = pr->o.Fbrk_f_Nm * y[OP_WF] + pr->o.Fbrk_r_Nm * y[OP_WR];
    pr->T_req_Nm = T_req_Nm;
    pr->f[OP_DT] = pr->pm.wn2 * (T_req_Nm - y[OP_T]) - pr->pm.two_zw * y[OP_DT];
    pr->f[OP_DT2] = pr->pm.wn2 * (T_req2_Nm - y[OP_T2]) - pr->pm.two_zw * y[OP_DT2];
}

int32_t op_plant_run_advance(op_plant_run *pr)
{
    pr->last_steps = op_plant_step_w(&pr->pm, &pr->env, pr->T_req_Nm, pr->dt_s, pr->substeps, pr->tol_mps, pr->y,
                                     pr->f, pr->jac, pr->jac_age == 0);
    ++pr->k;
    return pr->last_steps;
}

/* ---- the metrics (op_metrics_acc): begun with the run, accumulated at each tick, finished on demand ---- */

static void metrics_begin(op_metrics_acc *a, const op_vehicle_params *vp, op_real x0_m)
{
    op_tire_params tire_f;
    int32_t i;
    for (i = 0; i < 7; ++i) a->prev[i] = a->integ[i] = 0.0;
    a->prev_e2 = a->prev_dT2 = a->e2 = a->dT2 = 0.0;
    a->n_sat = a->n_above = a->n_past_peak = a->n_jerk = a->n_mu_above = 0;
    tire_f.B = vp->B_f;
    tire_f.C = vp->C_f;
    tire_f.D = vp->D_f;
    a->slip_peak = op_tire_peak_slip(&tire_f);
    a->road_mu_min = INFINITY;
    /* friction estimation: the last drop of the road's friction and how long mu_hat took to find it */
    a->road_mu_prev = NAN;
    a->mu_err_max = a->slip_after = a->v_err_max = a->x_err_max = 0.0;
    /* one-pedal driving: the furthest point reached and the largest roll back from it; the pedal's
     * travel; the body's jerk */
    a->x0 = a->x_last = a->x_far = x0_m;
    a->rollback = 0.0;
    a->pedal_prev = NAN;
    a->pedal_travel = 0.0;
    a->a_prev = NAN;
    a->jerk2 = 0.0;
    /* friction brakes: energy, and the brake power at the start of the tick that ended (ZOH trapezoid) */
    a->E_brake = a->P_brake_left = 0.0;
    a->plant_steps = 0.0;
    a->dropped = a->detected = a->estimating = a->k_drop = a->k_detect = 0;
    for (i = 0; i < OP_N_METRICS; ++i) a->M[i] = 0.0;
}

/* The driven axle (the powertrain's, op_powertrain_params.layout): its wheel speed, friction use and slip. */
static int driven_rear(const op_plant_run *pr) { return pr->pm.drive_r != 0.0; }

/* The integrals (trapezoids over the tick that ended), the maxima and the finals of tick k. */
static void record_metrics(op_real *M, op_metrics_acc *acc, int32_t k, op_real dt, op_real e,
                           op_real ev, const op_real y[OP_NX], const op_plant_out *o, const op_act_output *ao, int rear)
{
    /* the powertrain's power at the driven wheels (an all-wheel-drive car's rear motor's added: 0 with one) */
    const op_real P = y[OP_T] * (rear ? y[OP_WR] : y[OP_WF]) + y[OP_T2] * y[OP_WR];
    /* the integrands as scalars, not an array on the stack: a vectorised sum that reloads an array just stored
     * element by element stalls on the store forwarding (measured: a sixth of this function's time) */
    const op_real c0 = fabs(e), c1 = fabs(y[OP_T]) + fabs(y[OP_T2]), c2 = fabs(P), c3 = P > 0.0 ? P : 0.0;
    const op_real c4 = P < 0.0 ? -P : 0.0, c5 = ao->P_batt_W, c6 = ao->P_regen_W;
    const op_real rate = y[OP_DT] + y[OP_DT2]; /* the driven wheels' torque's rate */
    const op_real e2 = e * e, dT2 = rate * rate;
    op_real *I = acc->integ, *p = acc->prev;
    if (k > 0) {
        const op_real hdt = 0.5 * dt;
        I[0] += hdt * (p[0] + c0);
        I[1] += hdt * (p[1] + c1);
        I[2] += hdt * (p[2] + c2);
        I[3] += hdt * (p[3] + c3);
        I[4] += hdt * (p[4] + c4);
        I[5] += hdt * (p[5] + c5);
        I[6] += hdt * (p[6] + c6);
        acc->e2 += hdt * (acc->prev_e2 + e2);
        acc->dT2 += hdt * (acc->prev_dT2 + dT2);
    }
    p[0] = c0;
    p[1] = c1;
    p[2] = c2;
    p[3] = c3;
    p[4] = c4;
    p[5] = c5;
    p[6] = c6;
    acc->prev_e2 = e2;
    acc->prev_dT2 = dT2;
    if (fabs(e) > M[OP_M_max_abs_error]) M[OP_M_max_abs_error] = fabs(e);
    if (fabs(ev) > M[OP_M_max_abs_speed_error]) M[OP_M_max_abs_speed_error] = fabs(ev);
    if (fabs(o->mu_f) > M[OP_M_peak_mu_front]) M[OP_M_peak_mu_front] = fabs(o->mu_f);
    if (fabs(o->mu_r) > M[OP_M_peak_mu_rear]) M[OP_M_peak_mu_rear] = fabs(o->mu_r);
    {
        const op_real cf = op_combined_mu(o->mu_f, o->Fx_f_N, o->Fy_f_N, o->Fz_f_N);
        const op_real cr = op_combined_mu(o->mu_r, o->Fx_r_N, o->Fy_r_N, o->Fz_r_N);
        if (cf > M[OP_M_peak_combined_mu_front]) M[OP_M_peak_combined_mu_front] = cf;
        if (cr > M[OP_M_peak_combined_mu_rear]) M[OP_M_peak_combined_mu_rear] = cr;
    }
    if (fabs(y[OP_T]) > M[OP_M_max_abs_torque]) M[OP_M_max_abs_torque] = fabs(y[OP_T]);
    if (fabs(y[OP_T2]) > M[OP_M_max_abs_torque]) M[OP_M_max_abs_torque] = fabs(y[OP_T2]);
    if (fabs(o->slip_f) > M[OP_M_max_abs_slip_front]) M[OP_M_max_abs_slip_front] = fabs(o->slip_f);
    if (fabs(o->slip_r) > M[OP_M_max_abs_slip_rear]) M[OP_M_max_abs_slip_rear] = fabs(o->slip_r);
    M[OP_M_final_error] = e;
    if (k == 0) M[OP_M_initial_error] = e;
    M[OP_M_final_speed] = y[OP_V];
}

/* The road's friction at tick k: its lowest, a drop of it and how long mu_hat took to find it; the
 * estimator's errors. */
static void record_friction(op_metrics_acc *a, int32_t k, op_real road_mu, const op_real y[OP_NX],
                            const op_plant_out *o, const op_ctrl_input *in, int rear)
{
    if (road_mu < a->road_mu_min) a->road_mu_min = road_mu;
    if (isfinite(a->road_mu_prev) && road_mu < 0.8 * a->road_mu_prev) {
        a->dropped = 1; /* a new drop: the clock starts again */
        a->detected = 0;
        a->k_drop = k;
        a->slip_after = 0.0;
    }
    a->road_mu_prev = road_mu;
    if (a->dropped) {
        const op_real slip = rear ? o->slip_r : o->slip_f; /* the driven wheel's */
        if (fabs(slip) > a->slip_after) a->slip_after = fabs(slip);
        if (!a->detected && isfinite(in->k.mu_hat) && fabs(in->k.mu_hat - road_mu) <= 0.2 * road_mu) {
            a->detected = 1;
            a->k_detect = k;
        }
    }
    if (fabs(in->k.v_mps - y[OP_V]) > a->v_err_max) a->v_err_max = fabs(in->k.v_mps - y[OP_V]);
    if (fabs(in->k.x_m - y[OP_X]) > a->x_err_max) a->x_err_max = fabs(in->k.x_m - y[OP_X]);
    if (isfinite(in->k.mu_hat)) {
        a->estimating = 1;
        if (fabs(in->k.mu_hat - road_mu) > a->mu_err_max) a->mu_err_max = fabs(in->k.mu_hat - road_mu);
    }
}

/* One-pedal driving at tick k: the roll back from the furthest point, the pedal's travel, the jerk. */
static void record_driving(op_metrics_acc *a, int32_t k, op_real dt, const op_real y[OP_NX], const op_plant_out *o,
                           op_real pedal)
{
    if (y[OP_X] > a->x_far) a->x_far = y[OP_X];
    if (a->x_far - y[OP_X] > a->rollback) a->rollback = a->x_far - y[OP_X];
    if (isfinite(pedal)) {
        if (isfinite(a->pedal_prev)) a->pedal_travel += fabs(pedal - a->pedal_prev);
        a->pedal_prev = pedal;
    }
    if (isfinite(a->a_prev) && k > 1) { /* not the first interval: the start from zero slip is no jerk felt */
        const op_real j = (o->a_mps2 - a->a_prev) / dt;
        a->jerk2 += j * j;
        ++a->n_jerk;
    }
    a->a_prev = o->a_mps2;
}

/* The time metrics count the ticks over which a state was held (every tick but the last). */
static void count_held(op_metrics_acc *a, const op_sim_config *cfg, const op_plant_run *pr, int32_t limited)
{
    const op_plant_out *o = &pr->o;
    /* the driven tires: what the controller's bound is for (with a motor on each axle, either) */
    const int rear = driven_rear(pr), both = pr->pm.drive2 != 0.0;
    const op_real slip = both ? (fabs(o->slip_f) > fabs(o->slip_r) ? fabs(o->slip_f) : fabs(o->slip_r))
                              : fabs(rear ? o->slip_r : o->slip_f);
    /* the tires' combined use: in a curve the lateral force counts (|mu| itself on a straight road) */
    const op_real cf = op_combined_mu(o->mu_f, o->Fx_f_N, o->Fy_f_N, o->Fz_f_N);
    const op_real cr = op_combined_mu(o->mu_r, o->Fx_r_N, o->Fy_r_N, o->Fz_r_N);
    const op_real mu = both ? (cf > cr ? cf : cr) : (rear ? cr : cf);
    const int32_t past_peak = slip > a->slip_peak;
    const op_real allowed = cfg->mu_margin_road > 0.0 ? cfg->mu_margin_road * pr->pm.vp.D_f * pr->env.mu_scale
                                                      : cfg->mu_usable;
    const int32_t mu_above = mu > allowed * (1.0 + OP_MU_TOL);
    if (mu_above || past_peak) ++a->n_above;
    if (mu_above) ++a->n_mu_above;
    if (past_peak) ++a->n_past_peak;
    if (limited) ++a->n_sat;
}

/* Every metric's share of the tick op_sim_tick evaluated: the plant's errors e and ev, the brake power at
 * the start and the end of the tick that ended (P_before, P_after). The one place the accumulators grow,
 * but for the integrator's step count, which op_sim_advance adds where the steps are taken. */
static void metrics_tick(op_sim *s, op_real e, op_real ev, op_real P_before, op_real P_after)
{
    op_metrics_acc *a = &s->acc;
    const op_plant_run *pr = &s->plant;
    const int32_t k = pr->k;
    const op_real dt = s->cfg->dt_s;
    a->x_last = pr->y[OP_X];
    if (k > 0) a->E_brake += 0.5 * dt * (a->P_brake_left + P_before);
    a->P_brake_left = P_after;
    record_friction(a, k, pr->pm.vp.D_f * pr->env.mu_scale, pr->y, &pr->o, &s->io.in, driven_rear(pr));
    record_driving(a, k, dt, pr->y, &pr->o, s->io.dr.pedal);
    record_metrics(a->M, a, k, dt, e, ev, pr->y, &pr->o, &s->io.ao, driven_rear(pr));
    if (k != s->cfg->n_steps) count_held(a, s->cfg, pr, s->limited);
}

void op_sim_metrics(const op_sim *s, op_real M[OP_N_METRICS])
{
    const op_metrics_acc *a = &s->acc;
    const op_real dt = s->cfg->dt_s;
    const op_real t_s = s->k_end > 0 ? (op_real)s->k_end * dt : 0.0;
    const op_real dx = a->x_last - a->x0;
    int32_t i;
    for (i = 0; i < OP_N_METRICS; ++i) M[i] = a->M[i];
    M[OP_M_plant_steps] = a->plant_steps;
    /* on a failure the metrics cover the ticks before it; no NaN is written */
    M[OP_M_tracking_error_integral] = a->integ[0];
    M[OP_M_torque_integral] = a->integ[1];
    M[OP_M_power_integral] = a->integ[2];
    M[OP_M_traction_energy] = a->integ[3];
    M[OP_M_regen_energy] = a->integ[4];
    M[OP_M_battery_energy] = a->integ[5];
    M[OP_M_battery_regen_energy] = a->integ[6];
    /* kWh per 100 km: J / 3.6e6 per (m / 1e5); undefined over a standstill, given as 0 */
    M[OP_M_consumption] = fabs(dx) >= 1.0 ? a->integ[5] / 3.6e6 / (fabs(dx) / 1e5) : 0.0;
    M[OP_M_rms_error] = t_s > 0.0 ? sqrt(a->e2 / t_s) : 0.0;
    M[OP_M_torque_rate_rms] = t_s > 0.0 ? sqrt(a->dT2 / t_s) : 0.0;
    M[OP_M_distance] = dx;
    M[OP_M_time_above_mu_usable] = (op_real)a->n_above * dt;
    M[OP_M_time_mu_above_usable] = (op_real)a->n_mu_above * dt;
    M[OP_M_time_saturated] = (op_real)a->n_sat * dt;
    M[OP_M_time_past_peak_slip] = (op_real)a->n_past_peak * dt;
    M[OP_M_min_road_mu] = isfinite(a->road_mu_min) ? a->road_mu_min : s->plant.pm.vp.D_f;
    M[OP_M_mu_hat_max_abs_error] = a->mu_err_max;
    M[OP_M_speed_estimate_max_abs_error] = a->v_err_max;
    M[OP_M_position_estimate_max_abs_error] = a->x_err_max;
    /* a time metric is a tick count times dt, as the others */
    M[OP_M_friction_drop_detect_time] =
        !a->dropped || !a->estimating ? 0.0 : (op_real)((a->detected ? a->k_detect : s->k_end) - a->k_drop) * dt;
    M[OP_M_peak_slip_after_drop] = a->dropped ? a->slip_after : 0.0;
    M[OP_M_rollback] = a->rollback;
    M[OP_M_brake_energy] = a->E_brake;
    M[OP_M_regen_share] =
        M[OP_M_regen_energy] + a->E_brake > 0.0 ? M[OP_M_regen_energy] / (M[OP_M_regen_energy] + a->E_brake) : 0.0;
    M[OP_M_pedal_travel] = a->pedal_travel;
    M[OP_M_jerk_rms] = a->n_jerk > 0 ? sqrt(a->jerk2 / (op_real)a->n_jerk) : 0.0;
}

/* ---- the closed loop (op_sim) ---- */

/* The plant's driven axle is the actuator's (its OP_CAP_DRIVE_REAR): one layout, or the loop's axle frame would
 * name the wrong wheel. */
static int32_t layout_ok(const op_powertrain_params *pt, const op_loop *loop)
{
    const op_stage *act = loop->stage[OP_ROLE_ACTUATOR];
    const int32_t caps = act->caps ? act->caps(&loop->params[OP_ROLE_ACTUATOR]) : 0;
    if (!(pt->layout == OP_LAYOUT_FWD || pt->layout == OP_LAYOUT_RWD || pt->layout == OP_LAYOUT_AWD)) return 0;
    return ((caps & OP_CAP_DRIVE_REAR) != 0) == (pt->layout == OP_LAYOUT_RWD) &&
           ((caps & OP_CAP_DRIVE_BOTH) != 0) == (pt->layout == OP_LAYOUT_AWD);
}

op_status op_sim_begin(op_sim *s, const op_vehicle_params *vp, const op_powertrain_params *pt, op_loop *loop,
                       const op_sim_config *cfg, const op_profiles *prof, const op_real x0[OP_NX])
{
    s->status = OP_ERR_BAD_INPUT;
    s->k_end = -1;
    s->loop = loop;
    s->cfg = cfg;
    s->prof = prof;
    /* Preconditions: the Python edge validates; this guards other callers. An
     * unknown stage, or a field out of its range (an unknown mode, load
     * source), is refused, never mapped onto a known one. */
    if (!loop || !cfg || !prof || !vp || !pt || !x0 || !config_ok(cfg) || !(vp->m_kg > 0.0) ||
        !(vp->r_w_m > 0.0) || !(vp->J_w_kgm2 > 0.0) || !(vp->v_slip_eps_mps > 0.0) ||
        !(vp->v_roll_eps_mps > 0.0) || !(vp->D_f > 0.0) || !(vp->B_f > 0.0) || op_loop_check(loop) != OP_OK ||
        !layout_ok(pt, loop) || !profiles_ok(prof))
        return OP_ERR_BAD_INPUT;
    op_plant_run_begin(&s->plant, vp, pt, cfg, x0);
    op_loop_reset(loop);
    op_ref_reset(&prof->ref, &s->rs);
    op_cursor_reset(&s->cur.grade);
    op_cursor_reset(&s->cur.wind);
    op_cursor_reset(&s->cur.aero);
    op_cursor_reset(&s->cur.mu);
    op_cursor_reset(&s->cur.curv);
    op_cursor_reset(&s->cur.pedal);
    metrics_begin(&s->acc, vp, x0[OP_X]);
    s->limited = 0;
    s->e_plant = 0.0;
    s->status = OP_OK;
    return OP_OK;
}

op_status op_sim_tick(op_sim *s, op_real *row)
{
    if (s->status != OP_OK) return s->status;
    op_sim_tick_env(s);
    return op_sim_tick_loop(s, op_plant_run_eval(&s->plant), row);
}

void op_sim_tick_env(op_sim *s)
{
    const op_plant_run *pr = &s->plant;
    const int32_t k = pr->k;
    sample_env(s->prof, &s->cur, (op_real)k * s->cfg->dt_s, k == s->cfg->n_steps, &s->plant);
}

op_status op_sim_tick_loop(op_sim *s, op_status eval_status, op_real *row)
{
    op_plant_run *pr = &s->plant;
    op_tick_io *io = &s->io;
    const op_sim_config *cfg = s->cfg;
    const op_profiles *prof = s->prof;
    const int32_t k = pr->k;
    const int32_t last = k == cfg->n_steps;
    const op_real dt = cfg->dt_s;
    const op_real t = (op_real)k * dt; /* t = k h (docs/architecture.md, principle 4) */
    const op_real *y = pr->y;
    const op_ctrl_input *in = &io->in;
    op_truth truth;
    op_driver_input di;
    op_real e, ev, T_req, P_before, P_after;
    if (eval_status != OP_OK) {
        s->status = eval_status;
        return eval_status;
    }

    /* the loop's stages (Fig. 7): sensor -> estimator -> driver -> controller -> actuator */
    op_plant_run_truth(pr, t, &truth);
    op_ref_eval(&prof->ref, &s->rs, t, (op_real)(k + 1) * dt, last, k + 1 == cfg->n_steps, &di.x_ref_m,
                &di.v_ref_mps, &di.a_ref_mps2);
    di.pedal = prof->pedal.n > 0 ? op_signal_eval(&prof->pedal, &s->cur.pedal, t, last) : NAN;
    di.dt_s = dt;
    di.ref = &prof->ref;
    di.curv = prof->curvature_1pm.n > 0 ? &prof->curvature_1pm : 0;
    op_loop_tick(s->loop, &truth, y[OP_T], y[OP_T2], &di, pr->T_req_Nm, io);
    T_req = io->ao.T_Nm;
    if (k == 0 && cfg->torque_steady_init) {
        op_plant_run_start_torque(pr, T_req, io->ao.T2_Nm);
        /* the actuator's battery reads the hub torque the run starts with: this tick again, from its reset */
        op_loop_restart_actuator(s->loop, io, y[OP_T], y[OP_T2]);
    }
    /* the brake energy of the tick that ended: its torques held, the wheels' speeds at both ends */
    if (driven_rear(pr)) /* the actuator's brakes are the loop's axle frame's: the driven axle's first */
        op_plant_run_hold(pr, T_req, io->ao.T2_Nm, io->ao.T_brake_r_Nm, io->ao.T_brake_f_Nm, &P_before, &P_after);
    else
        op_plant_run_hold(pr, T_req, io->ao.T2_Nm, io->ao.T_brake_f_Nm, io->ao.T_brake_r_Nm, &P_before, &P_after);
    /* what limited the command at this tick (trace column `saturated`), on the driven axle */
    s->limited = op_loop_limited(io, truth.mu_peak, truth.Fz_f_N);
    /* the metrics measure the plant's error, not what a sensor made the controller believe */
    ev = y[OP_V] - in->v_ref_mps;
    e = cfg->mode == OP_MODE_SPEED ? ev : y[OP_X] - in->x_ref_m;
    if (isnan(in->v_ref_mps)) e = ev = 0.0; /* no reference (a pedal drives): nothing to track */
    s->e_plant = e;
    metrics_tick(s, e, ev, P_before, P_after);
    if (row) {
        op_trace_row_plant(row, t, pr);
        op_trace_row_loop(row, io, T_req, s->limited);
        row[OP_TR_error] = e;
    }
    s->k_end = k;
    return OP_OK;
}

void op_sim_advance(op_sim *s)
{
    s->acc.plant_steps += (op_real)op_plant_run_advance(&s->plant);
}

op_status op_sim_run(const op_vehicle_params *vp, const op_powertrain_params *pt,
                     op_loop *loop, const op_sim_config *cfg,
                     const op_profiles *prof, const op_real x0[OP_NX],
                     op_real *trace, int32_t trace_rows, op_sim_result *res)
{
    op_sim s;
    op_status st;
    int32_t i, rows = 0;

    res->status = OP_OK;
    res->k_end = 0;
    res->t_end_s = 0.0;
    res->n_trace_rows = 0;
    for (i = 0; i < OP_N_METRICS; ++i) res->metrics[i] = 0.0;
    st = op_sim_begin(&s, vp, pt, loop, cfg, prof, x0);
    if (st != OP_OK) {
        res->status = st;
        return st;
    }
    if (cfg->trace_every > 0 && (!trace || trace_rows < op_sim_trace_rows(cfg))) {
        res->status = OP_ERR_BUFFER;
        return OP_ERR_BUFFER;
    }
    for (;;) {
        const int32_t k = s.plant.k;
        op_real *row = cfg->trace_every > 0 && k % cfg->trace_every == 0 ? trace + (int64_t)rows * OP_N_TRACE : 0;
        st = op_sim_tick(&s, row);
        if (st != OP_OK) break;
        if (row) ++rows;
        if (k == cfg->n_steps) break;
        op_sim_advance(&s);
    }
    res->k_end = s.k_end > 0 ? s.k_end : 0;
    res->t_end_s = (op_real)res->k_end * cfg->dt_s;
    op_sim_metrics(&s, res->metrics);
    res->n_trace_rows = rows;
    res->status = st;
    return st;
}
