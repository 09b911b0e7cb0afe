/* Stage `fcts`: FCTS speed (Eq. 29, stable sign) and position (Eq. 38) + inverse dynamics. */
#include "onepedal/op_fcts.h"

#include <math.h>

#include "onepedal/op_tire.h"

#define OP_PARAMS_TYPE op_fcts_params
static const op_field k_fields[] = {OP_CTRL_MODEL_FIELDS(OP_STAGE_MODEL_FIELD) OP_FCTS_FIELDS(OP_STAGE_FIELD)
                                        OP_CTRL_CAPACITY_FIELDS(OP_STAGE_CAP_FIELD)};
#undef OP_PARAMS_TYPE

void op_fcts_reset(const op_fcts_params *p, op_fcts_state *s)
{
    op_grade_cache_reset(&s->grade);
    op_ctrl_capacity_reset(&p->cap, &s->cap);
}

op_real op_fcts_known_slip(const op_fcts_params *p, const op_knowledge *k)
{
    return op_ctrl_known_slip(&p->cap, p->model.r_w_m, k);
}

op_real op_fcts_capacity_share(op_real abs_slip, op_real slip_start_share, op_real slip_peak)
{
    return op_ctrl_capacity_share(abs_slip, slip_start_share, slip_peak);
}

void op_fcts_step(const op_fcts_params *p, op_fcts_state *s, const op_ctrl_input *in, op_ctrl_output *out)
{
    op_ctrl_demand d;
    op_real Fxf, gain = 0.0, lo, hi, mu, slip;
    const op_real ev = in->k.v_mps - in->v_ref_mps;
    int32_t sat = 0;
    op_grade_cache_update(&s->grade, in->k.grade_rad);
    d = op_ctrl_net_force(&p->model, &s->grade, in);
    mu = op_ctrl_capacity_mu(&p->cap, &s->cap, &p->model, in, &slip);
    if (in->demand) {
        /* a driver's demand (one pedal): FCTS is the friction-aware arbiter, |F_xf| <= phi F_max */
        op_ctrl_arbitrate(&p->model, &s->grade, in, mu, out);
        return;
    }
    /* [lo, hi] = [-F_max, F_max], the rear axle's capacity added to the braking side where the actuator
     * brakes the rear (the laws on an asymmetric capacity: Eq. 29 exactly when it is symmetric) */
    op_ctrl_bounds(&p->model, &s->grade, in, &d, mu, &lo, &hi);
    if (p->mode == OP_MODE_SPEED) {
        out->error = ev;
        Fxf = op_fcts_speed_force_lh(d.F_N, lo, hi, ev / p->e_scale, &gain, &sat);
    } else {
        const op_real ex = in->k.x_m - in->x_ref_m;
        out->error = ex;
        Fxf = op_fcts_position_force_lh(d.F_N, lo, hi, p->r_ratio, ex / p->e_scale, ev / p->edot_scale_mps, &gain,
                                        &sat);
    }
    if (p->cap.slip_feedback == 2 && fabs(slip) > p->cap.release_slip) {
        /* the crude rule: no force while the wheel slips beyond release_slip */
        Fxf = 0.0;
        sat = 1;
    }
    out->gain_N = gain;
    out->saturated = sat;
    op_ctrl_apply(&p->model, &s->grade, in, &d, Fxf, mu, out);
}

static void reset_(const void *p, void *s) { op_fcts_reset((const op_fcts_params *)p, (op_fcts_state *)s); }
static void step_(const void *p, void *s, const op_ctrl_input *in, op_ctrl_output *out)
{
    op_fcts_step((const op_fcts_params *)p, (op_fcts_state *)s, in, out);
}

static int32_t needs_(const void *p, const char **why) { return op_ctrl_capacity_needs(&((const op_fcts_params *)p)->cap, why); }

const op_stage op_fcts_stage = {
    "fcts", OP_ROLE_CONTROLLER,
    "FCTS of the paper: Eqs 29 (speed, stable sign) and 38 (position), gains from the friction left",
    k_fields, OP_COUNT(k_fields), sizeof(op_fcts_params), sizeof(op_fcts_state),
    0, reset_, 0, 0, step_, 0, 0, 0, needs_};
