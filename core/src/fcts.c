/* Stage `fcts`: FCTS speed (Eq. 29, stable sign) and position (Eq. 38) + inverse dynamics. */
#include "onepedal/op_fcts.h"

#define OP_PARAMS_TYPE op_fcts_params
static const op_field k_fields[] = {OP_CTRL_MODEL_FIELDS(OP_STAGE_MODEL_FIELD) OP_FCTS_FIELDS(OP_STAGE_FIELD)};
#undef OP_PARAMS_TYPE

void op_fcts_reset(const op_fcts_params *p, op_fcts_state *s)
{
    (void)p;
    op_grade_cache_reset(&s->grade);
}

void op_fcts_step(const op_fcts_params *p, op_fcts_state *s, const op_ctrl_input *in, op_ctrl_output *out)
{
    op_ctrl_demand d;
    op_real Fmax, Fxf, gain = 0.0;
    const op_real ev = in->k.v_mps - in->v_ref_mps;
    int32_t sat = 0;
    op_grade_cache_update(&s->grade, in->k.grade_rad);
    d = op_ctrl_net_force(&p->model, &s->grade, in);
    Fmax = p->mu_usable * (d.Fz_f_N > 0.0 ? d.Fz_f_N : 0.0); /* a lifted wheel gives no capacity */
    if (p->mode == OP_MODE_SPEED) {
        out->error = ev;
        Fxf = op_fcts_speed_force(d.F_N, Fmax, ev / p->e_scale, &gain, &sat);
    } else {
        const op_real ex = in->k.x_m - in->x_ref_m;
        out->error = ex;
        Fxf = op_fcts_position_force(d.F_N, Fmax, p->r_ratio, ex / p->e_scale, ev / p->edot_scale_mps, &gain, &sat);
    }
    out->Fmax_N = Fmax;
    out->gain_N = gain;
    out->saturated = sat;
    op_ctrl_finish(&p->model, &s->grade, in, &d, Fxf, out);
}

static void reset_(const void *p, void *s) { op_fcts_reset((const op_fcts_params *)p, (op_fcts_state *)s); }
static void step_(const void *p, void *s, const op_ctrl_input *in, op_ctrl_output *out)
{
    op_fcts_step((const op_fcts_params *)p, (op_fcts_state *)s, in, out);
}

const op_stage op_fcts_stage = {
    "fcts", OP_ROLE_CONTROLLER,
    "FCTS of the paper: Eqs 29 (speed, stable sign) and 38 (position), gains from the friction left",
    k_fields, OP_COUNT(k_fields), sizeof(op_fcts_params), sizeof(op_fcts_state),
    0, reset_, 0, 0, step_, 0};
