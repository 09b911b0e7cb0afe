/* Stage `smc`: sliding mode with a boundary layer (op_smc.h). ECU part. */
#include "onepedal/op_smc.h"

#include <math.h>

#define OP_PARAMS_TYPE op_smc_params
static const op_field k_fields[] = {OP_CTRL_MODEL_FIELDS(OP_STAGE_MODEL_FIELD) OP_SMC_FIELDS(OP_STAGE_FIELD)
                                        OP_CTRL_CAPACITY_FIELDS(OP_STAGE_LIMIT_CAP_FIELD)};
#undef OP_PARAMS_TYPE

static op_real sat(op_real x) { return x > 1.0 ? 1.0 : (x < -1.0 ? -1.0 : x); }

static void reset_(const void *pv, void *sv)
{
    const op_smc_params *p = (const op_smc_params *)pv;
    op_smc_state *s = (op_smc_state *)sv;
    op_grade_cache_reset(&s->grade);
    op_ctrl_capacity_reset(&p->cap, &s->cap);
    s->I_m = 0.0;
    s->T_prev_Nm = 0.0;
    s->F_cut_N = 0.0;
}

/* Torque tolerance of "a limit held the request" (as the PID's) [N m]. */
#define SMC_LIMIT_TOL_NM 1e-6

static void step_(const void *pv, void *sv, const op_ctrl_input *in, op_ctrl_output *out)
{
    const op_smc_params *p = (const op_smc_params *)pv;
    op_smc_state *s = (op_smc_state *)sv;
    const op_ctrl_model *m = &p->model;
    op_ctrl_input in2 = *in;
    op_ctrl_demand d;
    op_real sv_, a_eq, mu = NAN, lo, hi, F;
    const op_real ev = in->k.v_mps - in->v_ref_mps;
    op_grade_cache_update(&s->grade, in->k.grade_rad);
    if (p->friction_limit) mu = op_ctrl_capacity_mu(&p->cap, &s->cap, m, in, 0);
    if (in->demand) {
        d = op_ctrl_net_force(m, &s->grade, in);
        op_ctrl_arbitrate(m, &s->grade, in, p->friction_limit ? mu : NAN, out);
        s->T_prev_Nm = out->T_req_Nm;
        s->F_cut_N = 0.0;
        return;
    }
    if (p->mode == OP_MODE_POSITION) {
        const op_real ex = in->k.x_m - in->x_ref_m;
        sv_ = ev + p->lambda_ps * ex;
        a_eq = in->a_ref_mps2 - p->lambda_ps * ev;
        out->error = ex;
    } else {
        /* a limit that held the last request (drive held: the car too slow, ev < 0, must not integrate) */
        const int32_t held_hi = in->T_applied_Nm < s->T_prev_Nm - SMC_LIMIT_TOL_NM || s->F_cut_N > 0.0;
        const int32_t held_lo = in->T_applied_Nm > s->T_prev_Nm + SMC_LIMIT_TOL_NM || s->F_cut_N < 0.0;
        sv_ = ev + p->lambda_ps * s->I_m;
        /* the integral inside the boundary layer only, and not into the limit */
        if (fabs(sv_) < p->phi && !((held_hi && ev < 0.0) || (held_lo && ev > 0.0))) s->I_m += ev * in->dt_s;
        sv_ = ev + p->lambda_ps * s->I_m;
        a_eq = in->a_ref_mps2 - p->lambda_ps * ev;
        out->error = ev;
    }
    /* equivalent control plus the switching term, smoothed inside the layer */
    in2.a_ref_mps2 = a_eq - p->eta_mps2 * sat(sv_ / p->phi);
    d = op_ctrl_net_force(m, &s->grade, &in2);
    out->gain_N = m->m_kg * p->eta_mps2;
    out->saturated = fabs(sv_) >= p->phi; /* outside the layer: the switching term at its bound */
    F = d.F_N;
    op_ctrl_bounds(m, &s->grade, in, &d, mu, &lo, &hi);
    if (F > hi) F = hi;
    if (F < lo) F = lo;
    if (F != d.F_N) out->saturated = 1;
    s->F_cut_N = d.F_N - F;
    op_ctrl_apply(m, &s->grade, &in2, &d, F, mu, out);
    s->T_prev_Nm = out->T_req_Nm;
}

static int32_t needs_(const void *p, const char **why) { return op_ctrl_capacity_needs(&((const op_smc_params *)p)->cap, why); }

const op_stage op_smc_stage = {
    "smc", OP_ROLE_CONTROLLER,
    "sliding mode with a boundary layer (Slotine and Li 1991): equivalent control on the model plus m eta sat(s/phi), integral surface in speed mode; friction bound only with controller.friction_limit",
    k_fields, OP_COUNT(k_fields), sizeof(op_smc_params), sizeof(op_smc_state),
    0, reset_, 0, 0, step_, 0, 0, 0, needs_};
