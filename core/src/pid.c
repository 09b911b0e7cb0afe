/* Stage `pid`: feed-forward PID with slope compensation, back-calculation anti-windup and a position
 * cascade (op_pid.h). ECU part. */
#include "onepedal/op_pid.h"

#include <math.h>

#include "onepedal/op_tire.h"

#define OP_PARAMS_TYPE op_pid_params
static const op_field k_fields[] = {OP_CTRL_MODEL_FIELDS(OP_STAGE_MODEL_FIELD) OP_PID_FIELDS(OP_STAGE_FIELD)};
#undef OP_PARAMS_TYPE

void op_pid_reset(const op_pid_params *p, op_pid_state *s)
{
    (void)p;
    op_grade_cache_reset(&s->grade);
    s->I_mps2 = 0.0;
    s->T_prev_Nm = 0.0;
}

void op_pid_step(const op_pid_params *p, op_pid_state *s, const op_ctrl_input *in, op_ctrl_output *out)
{
    const op_ctrl_model *m = &p->model;
    op_ctrl_input in2 = *in;
    op_ctrl_demand d;
    op_real v_target, e, a_c;
    op_grade_cache_update(&s->grade, in->k.grade_rad);
    if (in->demand) {
        op_ctrl_arbitrate(m, &s->grade, in, NAN, out); /* no friction bound: the demand passes */
        s->T_prev_Nm = out->T_req_Nm;
        return;
    }
    /* the cascade: the position error asks for speed */
    v_target = in->v_ref_mps + (p->mode == OP_MODE_POSITION ? p->Kx_ps * (in->x_ref_m - in->k.x_m) : 0.0);
    e = v_target - in->k.v_mps;
    /* back-calculation: the part of the last request the actuator did not apply bleeds off I */
    s->I_mps2 += in->dt_s * (p->Ki_ps2 * e + (in->T_applied_Nm - s->T_prev_Nm) / (m->m_kg * m->r_w_m * p->Tt_s));
    a_c = in->a_ref_mps2 + p->Kp_ps * e + s->I_mps2;
    /* the net force with a_c for a_ref: m a_c + rear rolling + aero + slope (Eq. 17) */
    in2.a_ref_mps2 = a_c;
    d = op_ctrl_net_force(m, &s->grade, &in2);
    out->Fmax_N = NAN; /* no friction bound */
    out->gain_N = NAN;
    out->saturated = 0;
    out->error = p->mode == OP_MODE_POSITION ? in->k.x_m - in->x_ref_m : in->k.v_mps - in->v_ref_mps;
    /* the front force is the whole net force: the inverse dynamics' acceleration is a_c */
    op_ctrl_finish(m, &s->grade, &in2, &d, d.F_N, out);
    s->T_prev_Nm = out->T_req_Nm;
}

static void reset_(const void *p, void *s) { op_pid_reset((const op_pid_params *)p, (op_pid_state *)s); }
static void step_(const void *p, void *s, const op_ctrl_input *in, op_ctrl_output *out)
{
    op_pid_step((const op_pid_params *)p, (op_pid_state *)s, in, out);
}

const op_stage op_pid_stage = {
    "pid", OP_ROLE_CONTROLLER,
    "PID of the driving stacks (baseline): feed-forward of a_ref and the modelled resistances, slope compensation, back-calculation anti-windup, position cascade; no friction bound",
    k_fields, OP_COUNT(k_fields), sizeof(op_pid_params), sizeof(op_pid_state),
    0, reset_, 0, 0, step_, 0, 0};

#define OP_PARAMS_TYPE op_pid_tc_params
static const op_field k_tc_fields[] = {OP_CTRL_MODEL_FIELDS(OP_STAGE_PID_MODEL_FIELD) OP_PID_FIELDS(OP_STAGE_PID_FIELD)
                                           OP_PID_TC_FIELDS(OP_STAGE_FIELD)};
#undef OP_PARAMS_TYPE

static void tc_reset_(const void *pv, void *sv)
{
    op_pid_tc_state *s = (op_pid_tc_state *)sv;
    op_pid_reset(&((const op_pid_tc_params *)pv)->pid, &s->pid);
    s->I_cut_Nm = 0.0;
    s->slip_prev = NAN;
    s->slip_rate = 0.0;
}

static void tc_step_(const void *pv, void *sv, const op_ctrl_input *in, op_ctrl_output *out)
{
    const op_pid_tc_params *p = (const op_pid_tc_params *)pv;
    op_pid_tc_state *s = (op_pid_tc_state *)sv;
    const op_real slip = op_tire_slip_i(p->pid.model.r_w_m * in->k.omega_f_radps, in->k.v_mps, p->v_slip_eps_mps, 0, 0);
    const op_real as = fabs(slip);
    const op_real rate = s->slip_rate = isfinite(s->slip_prev) ? op_ctrl_rate_filter(s->slip_rate, (as - s->slip_prev) /
                                                                      in->dt_s, in->dt_s, p->slip_rate_tau_s)
                                                               : 0.0;
    op_real T, excess, cut;
    s->slip_prev = as;
    op_pid_step(&p->pid, &s->pid, in, out);
    T = out->T_req_Nm;
    /* the slip the torque drives (drive torque and positive slip, braking torque and negative slip),
     * predicted over the lag while it grows */
    excess = (T * slip > 0.0 ? as + p->lead_s * (rate > 0.0 ? rate : 0.0) : 0.0) - p->slip_target;
    s->I_cut_Nm += p->Ki_slip_Nmps * excess * in->dt_s;
    if (s->I_cut_Nm < 0.0) s->I_cut_Nm = 0.0; /* bleeds off below the target, never adds torque */
    cut = p->Kp_slip_Nm * (excess > 0.0 ? excess : 0.0) + s->I_cut_Nm;
    if (cut > 0.0) {
        out->T_req_Nm = T > 0.0 ? (T > cut ? T - cut : 0.0) : (-T > cut ? T + cut : 0.0); /* never past zero */
        out->saturated = 1;
    }
}

const op_stage op_pid_tc_stage = {
    "pid-tc", OP_ROLE_CONTROLLER,
    "the PID with a traction control on the driven axle: a PI on the slip beyond a target cuts the torque (no friction value), as production traction control and ABS",
    k_tc_fields, OP_COUNT(k_tc_fields), sizeof(op_pid_tc_params), sizeof(op_pid_tc_state),
    0, tc_reset_, 0, 0, tc_step_, 0, 0};
