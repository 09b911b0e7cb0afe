/* Stage `pid`: feed-forward PID with slope compensation, back-calculation anti-windup and a position
 * cascade (op_pid.h). ECU part. */
#include "onepedal/op_pid.h"

#include <math.h>

#include "onepedal/op_tire.h"

#define OP_PARAMS_TYPE op_pid_params
static const op_field k_fields[] = {OP_CTRL_MODEL_FIELDS(OP_STAGE_MODEL_FIELD) OP_PID_FIELDS(OP_STAGE_FIELD)
                                        OP_CTRL_CAPACITY_FIELDS(OP_STAGE_LIMIT_CAP_FIELD)};
#undef OP_PARAMS_TYPE

void op_pid_reset(const op_pid_params *p, op_pid_state *s)
{
    op_grade_cache_reset(&s->grade);
    op_ctrl_capacity_reset(&p->cap, &s->cap);
    s->I_mps2 = 0.0;
    s->T_prev_Nm = 0.0;
    s->F_cut_N = 0.0;
}

void op_pid_step(const op_pid_params *p, op_pid_state *s, const op_ctrl_input *in, op_ctrl_output *out)
{
    const op_ctrl_model *m = &p->model;
    const op_real mr = m->m_kg * m->r_w_m;
    op_ctrl_input in2 = *in;
    op_ctrl_demand d;
    op_real v_target, e, a_c, mu = NAN, lo, hi, F, excess;
    int32_t held_hi, held_lo;
    op_grade_cache_update(&s->grade, in->k.grade_rad);
    if (p->friction_limit) mu = op_ctrl_capacity_mu(&p->cap, &s->cap, m, in, 0);
    if (in->demand) {
        /* a driver's demand: passes, or held within the capacity with the friction limit */
        d = op_ctrl_net_force(m, &s->grade, in);
        op_ctrl_arbitrate(m, &s->grade, in, p->friction_limit ? mu : NAN, out);
        s->T_prev_Nm = out->T_req_Nm;
        s->F_cut_N = 0.0;
        return;
    }
    /* the cascade: the position error asks for speed */
    v_target = in->v_ref_mps + (p->mode == OP_MODE_POSITION ? p->Kx_ps * (in->x_ref_m - in->k.x_m) : 0.0);
    e = v_target - in->k.v_mps;
    /* what held the last request, as an acceleration: the actuator's clip or a traction control's cut (the
     * torque applied against the PID's own request), and the friction limit's cut of its force */
    excess = (in->T_applied_Nm - s->T_prev_Nm) / mr - s->F_cut_N / m->m_kg;
    held_hi = in->T_applied_Nm < s->T_prev_Nm - OP_PID_LIMIT_TOL_NM || s->F_cut_N > 0.0;
    held_lo = in->T_applied_Nm > s->T_prev_Nm + OP_PID_LIMIT_TOL_NM || s->F_cut_N < 0.0;
    /* conditional integration: no error that pushes further into the limit that holds */
    if (!((held_hi && e > 0.0) || (held_lo && e < 0.0))) s->I_mps2 += in->dt_s * p->Ki_ps2 * e;
    if (held_hi || held_lo) {
        /* back-calculation towards zero only: the windup of before the limit bleeds off at 1/Tt */
        const op_real I1 = s->I_mps2 + in->dt_s * excess / p->Tt_s;
        if (s->I_mps2 > 0.0 && I1 < s->I_mps2) s->I_mps2 = I1 > 0.0 ? I1 : 0.0;
        else if (s->I_mps2 < 0.0 && I1 > s->I_mps2) s->I_mps2 = I1 < 0.0 ? I1 : 0.0;
    }
    a_c = in->a_ref_mps2 + p->Kp_ps * e + s->I_mps2;
    /* the net force with a_c for a_ref: m a_c + rear rolling + aero + slope (Eq. 17) */
    in2.a_ref_mps2 = a_c;
    d = op_ctrl_net_force(m, &s->grade, &in2);
    out->gain_N = NAN;
    out->saturated = 0;
    out->error = p->mode == OP_MODE_POSITION ? in->k.x_m - in->x_ref_m : in->k.v_mps - in->v_ref_mps;
    /* the front force is the whole net force (the inverse dynamics' acceleration is a_c), held within the
     * capacity with the friction limit */
    F = d.F_N;
    op_ctrl_bounds(m, &s->grade, in, &d, mu, &lo, &hi);
    if (F > hi) F = hi;
    if (F < lo) F = lo;
    out->saturated = F != d.F_N;
    s->F_cut_N = d.F_N - F;
    op_ctrl_apply(m, &s->grade, &in2, &d, F, mu, out);
    /* the request as the PID sent it (a cut downstream shows as the applied torque below it) */
    s->T_prev_Nm = out->T_req_Nm;
}

static void reset_(const void *p, void *s) { op_pid_reset((const op_pid_params *)p, (op_pid_state *)s); }
static void step_(const void *p, void *s, const op_ctrl_input *in, op_ctrl_output *out)
{
    op_pid_step((const op_pid_params *)p, (op_pid_state *)s, in, out);
}

static int32_t needs_(const void *p, const char **why) { return op_ctrl_capacity_needs(&((const op_pid_params *)p)->cap, why); }

const op_stage op_pid_stage = {
    "pid", OP_ROLE_CONTROLLER,
    "PID of the driving stacks (baseline): feed-forward of a_ref and the modelled resistances, slope compensation, anti-windup that recovers (conditional integration, back-calculation towards zero), position cascade; friction bound only with controller.friction_limit",
    k_fields, OP_COUNT(k_fields), sizeof(op_pid_params), sizeof(op_pid_state),
    0, reset_, 0, 0, step_, 0, 0, 0, needs_};

#define OP_PARAMS_TYPE op_pid_tc_params
static const op_field k_tc_fields[] = {OP_CTRL_MODEL_FIELDS(OP_STAGE_PID_MODEL_FIELD) OP_PID_FIELDS(OP_STAGE_PID_FIELD)
                                           OP_CTRL_CAPACITY_FIELDS(OP_STAGE_PID_CAP_FIELD) OP_PID_TC_FIELDS(OP_STAGE_FIELD)};
#undef OP_PARAMS_TYPE

static void tc_reset_(const void *pv, void *sv)
{
    op_pid_tc_state *s = (op_pid_tc_state *)sv;
    op_pid_reset(&((const op_pid_tc_params *)pv)->pid, &s->pid);
    s->T_lim_Nm = INFINITY;
    s->excess_prev = 0.0;
    s->slip_prev = NAN;
    s->slip_rate = 0.0;
}

static void tc_step_(const void *pv, void *sv, const op_ctrl_input *in, op_ctrl_output *out)
{
    const op_pid_tc_params *p = (const op_pid_tc_params *)pv;
    op_pid_tc_state *s = (op_pid_tc_state *)sv;
    const op_real slip = op_tire_slip_i(p->pid.model.r_w_m * in->k.omega_f_radps, in->k.v_mps, p->tc_v_slip_eps_mps, 0, 0);
    const op_real as = fabs(slip);
    const op_real rate = s->slip_rate = isfinite(s->slip_prev) ? op_ctrl_rate_filter(s->slip_rate, (as - s->slip_prev) /
                                                                      in->dt_s, in->dt_s, p->tc_slip_rate_tau_s)
                                                               : 0.0;
    op_real T, aT, excess, ep, lim;
    s->slip_prev = as;
    op_pid_step(&p->pid, &s->pid, in, out);
    T = out->T_req_Nm;
    aT = fabs(T);
    /* the slip the torque drives (drive torque and positive slip, braking torque and negative slip),
     * predicted over the lag while it grows */
    excess = (T * slip > 0.0 ? as + p->lead_s * (rate > 0.0 ? rate : 0.0) : 0.0) - p->slip_target;
    ep = excess > 0.0 ? excess : 0.0;
    /* the traction control's torque limit, a PI on the slip excess in incremental form (as a production
     * traction control's torque intervention: the torque applied is min(request, limit)); the limit never
     * above the request, so it does not wind up while the request is lower (it starts from the torque that
     * was asked when the slip grows again) and rises back at Ki times the slip's margin below the target */
    lim = s->T_lim_Nm - p->Ki_slip_Nmps * excess * in->dt_s - p->Kp_slip_Nm * (ep - s->excess_prev);
    if (lim > aT) lim = aT;
    if (lim < 0.0) lim = 0.0;
    s->T_lim_Nm = lim;
    s->excess_prev = ep;
    if (lim < aT) {
        out->T_req_Nm = T > 0.0 ? lim : -lim; /* never past zero */
        out->saturated = 1;
    }
}

static int32_t tc_needs_(const void *p, const char **why)
{
    return op_ctrl_capacity_needs(&((const op_pid_tc_params *)p)->pid.cap, why);
}

const op_stage op_pid_tc_stage = {
    "pid-tc", OP_ROLE_CONTROLLER,
    "the PID with a traction control on the driven axle: a PI on the slip beyond a target cuts the torque (no friction value), as production traction control and ABS",
    k_tc_fields, OP_COUNT(k_tc_fields), sizeof(op_pid_tc_params), sizeof(op_pid_tc_state),
    0, tc_reset_, 0, 0, tc_step_, 0, 0, 0, tc_needs_};
