/**
 * @file op_fcts.h
 * @brief Stage `fcts` (controller): the paper's friction-constrained tracking
 *        laws, speed (Eq. 29, stable sign) and position (Eq. 38), whose gains
 *        come from the friction left, F_max - |F| with F_max = mu_usable F_zf.
 */
#ifndef ONEPEDAL_OP_FCTS_H
#define ONEPEDAL_OP_FCTS_H

#include "op_control.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Field table of `fcts` (after the shared model rows, ::OP_CTRL_MODEL_FIELDS). */
#define OP_FCTS_FIELDS(X)                                                                              \
    OP_CTRL_TRACKING_FIELDS(X, "29", "38")                                                             \
    X(real, mu_usable, "controller.mu_usable", "-", 0.0, 1.5, OP_OPEN_LO, "", "usable friction of F_max = mu_usable F_zf") \
    X(real, r_ratio, "controller.r", "-", 1.0, 100.0, OP_OPEN_LO, "", "ratio K1 = r K2 of the position law (Eq. 36)") \
    X(int, mu_source, "controller.mu_source", "-", 0, 2, 0, "constant,known,estimated",                 \
      "friction of F_max: constant = mu_usable; known = mu_margin times the road's peak friction (an oracle, the upper bound of estimation); estimated = mu_margin times the estimator's mu_hat") \
    X(real, mu_margin, "controller.mu_margin", "-", 0.0, 1.0, OP_OPEN_LO, "", "share of the known or estimated peak friction F_max uses") \
    X(real, mu_conf_min, "controller.mu_confidence_min", "-", 0.0, 1.0, 0, "", "below this mu_conf an estimated friction blends towards mu_fallback (0: never)") \
    X(real, mu_fallback, "controller.mu_fallback", "-", 0.0, 1.5, OP_OPEN_LO, "", "the friction F_max falls back to while the estimate is not confirmed") \
    X(int, slip_feedback, "controller.slip_feedback", "-", 0, 2, 0, "off,capacity,release",            \
      "off = the paper's law; capacity = F_max falls linearly from slip_start times the model's peak slip to 0 at the peak slip; release = no force while |slip| > release_slip (the crude rule, for comparison)") \
    X(real, slip_start, "controller.slip_start", "-", 0.0, 1.0, OP_OPEN_LO | OP_OPEN_HI, "", "slip, as a share of the model's peak slip, where the capacity starts to fall") \
    X(real, release_slip, "controller.release_slip", "-", 0.0, 1.0, OP_OPEN_LO, "", "|slip| above which the release rule asks for no force") \
    X(real, slip_lead_s, "controller.slip_lead", "s", 0.0, 1.0, 0, "", "the capacity acts on the slip predicted this far ahead (the powertrain's lag)") \
    X(real, slip_rate_tau_s, "controller.slip_rate_filter", "s", 0.0, 1.0, OP_OPEN_LO, "", "time constant of the low-pass on the slip's rate (the prediction's; not differentiated noise per tick)") \
    X(real, slip_recovery_s, "controller.slip_recovery", "s", 0.0, 100.0, OP_OPEN_LO, "", "time the capacity takes to come back from 0 to 1 once the slip is low again") \
    X(real, B_model, "tire.B*controller.model_B_factor", "-", 0.0, 200.0, OP_OPEN_LO, "", "model Magic Formula B (peak slip of the capacity)") \
    X(real, C_model, "tire.C*controller.model_C_factor", "-", 0.0, 4.0, OP_OPEN_LO, "", "model Magic Formula C (C <= 1: no peak, the capacity feedback never acts)") \
    X(real, v_slip_eps_mps, "tire.v_slip_eps", "m/s", 0.0, 2.0, OP_OPEN_LO, "", "slip regularisation speed of the model (the plant's slip definition)")

typedef struct {
    op_ctrl_model model;
    OP_FCTS_FIELDS(OP_STAGE_MEMBER)
} op_fcts_params;

typedef struct {
    op_grade_cache grade;
    op_real slip_peak;  /**< the model's peak slip tan(pi/(2C))/B, set by reset; +inf for C <= 1 [-] */
    op_real slip_prev;  /**< slip of the previous tick (NaN before the first) [-] */
    op_real share;      /**< capacity share of the previous tick [-] */
    op_real slip_rate;  /**< the slip's rate, low-passed at slip_rate_tau_s [1/s] */
} op_fcts_state;

/** Front slip the controller computes from what it knows (the plant's slip definition, Eq. 8
 *  regularised: docs/paper-notes.md 3) [-]. */
op_real op_fcts_known_slip(const op_fcts_params *p, const op_knowledge *k);

/** Share of F_max the capacity slip feedback leaves at |slip| (1 below slip_start * peak, 0 at the peak). */
op_real op_fcts_capacity_share(op_real abs_slip, op_real slip_start_share, op_real slip_peak);

extern const op_stage op_fcts_stage;

void op_fcts_reset(const op_fcts_params *p, op_fcts_state *s);
void op_fcts_step(const op_fcts_params *p, op_fcts_state *s, const op_ctrl_input *in, op_ctrl_output *out);

#ifdef __cplusplus
}
#endif
#endif
