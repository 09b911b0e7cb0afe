/* Stage `fc`: the paper's baseline, Eqs 12 (speed) and 31 (position) with fixed gains. */
#include "onepedal/op_fc.h"

#include <math.h>

#define OP_PARAMS_TYPE op_fc_params
static const op_field k_fields[] = {OP_CTRL_MODEL_FIELDS(OP_STAGE_MODEL_FIELD) OP_FC_FIELDS(OP_STAGE_FIELD)
                                        OP_CTRL_CAPACITY_FIELDS(OP_STAGE_LIMIT_CAP_FIELD)};
#undef OP_PARAMS_TYPE

void op_fc_reset(const op_fc_params *p, op_fc_state *s)
{
    op_grade_cache_reset(&s->grade);
    op_ctrl_capacity_reset(&p->cap, &s->cap);
}

void op_fc_step(const op_fc_params *p, op_fc_state *s, const op_ctrl_input *in, op_ctrl_output *out)
{
    op_ctrl_demand d;
    op_real Fxf, gain, mu = NAN, lo, hi;
    const op_real m = p->model.m_kg;
    const op_real ev = in->k.v_mps - in->v_ref_mps;
    op_grade_cache_update(&s->grade, in->k.grade_rad);
    if (p->friction_limit) mu = op_ctrl_capacity_mu(&p->cap, &s->cap, &p->model, in, 0);
    d = op_ctrl_net_force(&p->model, &s->grade, in);
    if (in->demand) {
        /* no friction bound: the demand passes (held within the capacity with the friction limit) */
        op_ctrl_arbitrate(&p->model, &s->grade, in, p->friction_limit ? mu : NAN,
                          out);
        return;
    }
    if (p->mode == OP_MODE_SPEED) {
        out->error = ev;
        gain = m * p->K_mps2;
        Fxf = op_fc_speed_force(d.F_N, gain, ev / p->e_scale);
    } else {
        const op_real ex = in->k.x_m - in->x_ref_m;
        out->error = ex;
        gain = m * p->K2_mps2;
        Fxf = op_fc_position_force(d.F_N, m * p->K1_mps2, gain, ex / p->e_scale, ev / p->edot_scale_mps);
    }
    /* FC has no friction bound (the trace column Fx_max is NaN for it) unless the friction limit is on */
    out->gain_N = gain;
    out->saturated = 0;
    op_ctrl_bounds(&p->model, &s->grade, in, &d, mu, &lo, &hi);
    if (Fxf > hi || Fxf < lo) {
        Fxf = Fxf > hi ? hi : lo;
        out->saturated = 1;
    }
    op_ctrl_apply(&p->model, &s->grade, in, &d, Fxf, mu, out);
}

static void reset_(const void *p, void *s) { op_fc_reset((const op_fc_params *)p, (op_fc_state *)s); }
static void step_(const void *p, void *s, const op_ctrl_input *in, op_ctrl_output *out)
{
    op_fc_step((const op_fc_params *)p, (op_fc_state *)s, in, out);
}

static int32_t needs_(const void *p, const char **why) { return op_ctrl_capacity_needs(&((const op_fc_params *)p)->cap, why); }

const op_stage op_fc_stage = {
    "fc", OP_ROLE_CONTROLLER, "FC baseline of the paper: Eqs 12 (speed) and 31 (position) with fixed gains",
    k_fields, OP_COUNT(k_fields), sizeof(op_fc_params), sizeof(op_fc_state),
    0, reset_, 0, 0, step_, 0, 0, 0, needs_};
