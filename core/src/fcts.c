/* Stage `fcts`: FCTS speed (Eq. 29, stable sign) and position (Eq. 38) + inverse dynamics. */
#include "onepedal/op_fcts.h"

#include <math.h>

#include "onepedal/op_tire.h"

#define OP_PARAMS_TYPE op_fcts_params
static const op_field k_fields[] = {OP_CTRL_MODEL_FIELDS(OP_STAGE_MODEL_FIELD) OP_FCTS_FIELDS(OP_STAGE_FIELD)};
#undef OP_PARAMS_TYPE

void op_fcts_reset(const op_fcts_params *p, op_fcts_state *s)
{
    op_grade_cache_reset(&s->grade);
    /* C atan(B s) = pi/2; a curve with C <= 1 rises for ever: no peak to keep the wheel from */
    s->slip_peak = p->C_model > 1.0 ? tan(0.5 * OP_PI / p->C_model) / p->B_model : INFINITY;
    s->slip_prev = NAN;
    s->slip_rate = 0.0;
    s->share = 1.0;
}

op_real op_fcts_known_slip(const op_fcts_params *p, const op_knowledge *k)
{
    /* the plant's own slip definition, not a copy of it */
    return op_tire_slip_i(p->model.r_w_m * k->omega_f_radps, k->v_mps, p->v_slip_eps_mps, 0, 0);
}

op_real op_fcts_capacity_share(op_real abs_slip, op_real slip_start_share, op_real slip_peak)
{
    const op_real s1 = slip_start_share * slip_peak;
    if (abs_slip <= s1) return 1.0;
    if (abs_slip >= slip_peak) return 0.0;
    return (slip_peak - abs_slip) / (slip_peak - s1);
}

void op_fcts_step(const op_fcts_params *p, op_fcts_state *s, const op_ctrl_input *in, op_ctrl_output *out)
{
    op_ctrl_demand d;
    op_real Fmax, Fxf, gain = 0.0;
    const op_real ev = in->k.v_mps - in->v_ref_mps;
    int32_t sat = 0;
    op_real mu = p->mu_usable, slip = 0.0;
    op_grade_cache_update(&s->grade, in->k.grade_rad);
    d = op_ctrl_net_force(&p->model, &s->grade, in);
    /* the friction F_max trusts: constant (the paper), the road's (oracle) or the estimate; an
     * estimate not there yet (NaN) leaves mu_usable, the prior */
    if (p->mu_source == 1 && isfinite(in->k.mu_peak)) mu = p->mu_margin * in->k.mu_peak;
    if (p->mu_source == 2 && isfinite(in->k.mu_hat)) {
        /* an estimate its estimator does not confirm (mu_conf low: a friction step just restarted the fit, or
         * the speed is too uncertain to tell the slip) blends towards the safe mu_fallback, never above mu_hat */
        op_real m = in->k.mu_hat;
        if (p->mu_conf_min > 0.0 && isfinite(in->k.mu_conf) && in->k.mu_conf < p->mu_conf_min) {
            const op_real w = in->k.mu_conf > 0.0 ? in->k.mu_conf / p->mu_conf_min : 0.0;
            const op_real safe = p->mu_fallback < m ? p->mu_fallback : m;
            m = w * m + (1.0 - w) * safe;
        }
        mu = p->mu_margin * m;
    }
    if (p->slip_feedback != 0) slip = op_fcts_known_slip(p, &in->k);
    if (p->slip_feedback == 1) {
        /* slip feedback inside the law: the capacity itself falls as the tire nears its peak, so the
         * bounded command of Eqs 29/38 cannot keep the wheel past it (docs/model.md, slip feedback).
         * It acts on the slip predicted slip_lead ahead (the torque lags the request), and comes back
         * at most at 1/slip_recovery per second, so a weak road is not tried again at every tick. */
        const op_real rate = s->slip_rate = isfinite(s->slip_prev)
                                                ? op_ctrl_rate_filter(s->slip_rate, (slip - s->slip_prev) / in->dt_s,
                                                                      in->dt_s, p->slip_rate_tau_s)
                                                : 0.0;
        const op_real away = slip >= 0.0 ? rate : -rate; /* growth of |slip| */
        const op_real pred = fabs(slip) + (away > 0.0 ? away * p->slip_lead_s : 0.0);
        op_real share = op_fcts_capacity_share(pred, p->slip_start, s->slip_peak);
        const op_real back = s->share + in->dt_s / p->slip_recovery_s;
        if (share > back) share = back;
        s->share = share;
        mu *= share;
    }
    s->slip_prev = slip;
    Fmax = mu * (d.Fz_f_N > 0.0 ? d.Fz_f_N : 0.0); /* a lifted wheel gives no capacity */
    if (in->demand) {
        /* a driver's demand (one pedal): FCTS is the friction-aware arbiter, |F_xf| <= phi F_max */
        op_ctrl_arbitrate(&p->model, &s->grade, in, Fmax, out);
        return;
    }
    if (p->mode == OP_MODE_SPEED) {
        out->error = ev;
        Fxf = op_fcts_speed_force(d.F_N, Fmax, ev / p->e_scale, &gain, &sat);
    } else {
        const op_real ex = in->k.x_m - in->x_ref_m;
        out->error = ex;
        Fxf = op_fcts_position_force(d.F_N, Fmax, p->r_ratio, ex / p->e_scale, ev / p->edot_scale_mps, &gain, &sat);
    }
    if (p->slip_feedback == 2 && fabs(slip) > p->release_slip) {
        /* the crude rule: no force while the wheel slips beyond release_slip */
        Fxf = 0.0;
        sat = 1;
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
    0, reset_, 0, 0, step_, 0, 0};
