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
    X(real, r_ratio, "controller.r", "-", 1.0, 100.0, OP_OPEN_LO, "", "ratio K1 = r K2 of the position law (Eq. 36)")

typedef struct {
    op_ctrl_model model;
    OP_FCTS_FIELDS(OP_STAGE_MEMBER)
} op_fcts_params;

typedef struct {
    op_grade_cache grade;
} op_fcts_state;

extern const op_stage op_fcts_stage;

void op_fcts_reset(const op_fcts_params *p, op_fcts_state *s);
void op_fcts_step(const op_fcts_params *p, op_fcts_state *s, const op_ctrl_input *in, op_ctrl_output *out);

#ifdef __cplusplus
}
#endif
#endif
