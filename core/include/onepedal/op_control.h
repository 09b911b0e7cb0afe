/**
 * @file op_control.h
 * @brief The pieces every longitudinal controller shares: the control laws of
 *        the paper (FCTS speed Eq. 29 with the stable sign, FCTS position
 *        Eq. 38, FC Eqs 12 and 31), the controller's nominal vehicle model, the
 *        net force F of Eqs 17 / 34 and the wheel inverse dynamics (Eq. 3
 *        solved for the torque request).
 *
 * The controller stages themselves (op_fcts.h, op_fc.h) are thin: a field
 * table, a params struct generated from it, and a step that chains these
 * pieces. ECU part: needs only op_types.h and op_stage.h.
 */
#ifndef ONEPEDAL_OP_CONTROL_H
#define ONEPEDAL_OP_CONTROL_H

#include "op_stage.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef enum { OP_MODE_SPEED = 0, OP_MODE_POSITION = 1 } op_mode;
/** Which front load sets F_max = mu_usable * F_zf inside the controller (docs/paper-notes.md 5). */
typedef enum { OP_FZ_IDEAL = 0, OP_FZ_STATIC = 1 } op_fz_source;

/** The controller's own nominal vehicle model (it may differ from the plant's):
 *  rows shared by every controller that uses the inverse dynamics. */
#define OP_CTRL_MODEL_FIELDS(X)                                                                         \
    X(int, fz_source, "controller.fz_source", "-", 0, 1, 0, "ideal,static",                           \
      "front load of F_max and of the inverse dynamics: ideal = the estimator's F_zf, static = load on the grade without transfer") \
    X(real, m_kg, "vehicle.mass*controller.model_mass_factor", "kg", 0.0, 5e5, OP_OPEN_LO, "", "model mass") \
    X(real, r_w_m, "vehicle.wheel_radius", "m", 0.05, 2.0, 0, "", "model wheel radius")                 \
    X(real, J_w_kgm2, "vehicle.wheel_inertia", "kg*m^2", 0.0, 100.0, OP_OPEN_LO, "", "model front axle inertia") \
    X(real, f_roll, "vehicle.f_roll", "-", 0.0, 0.1, 0, "", "model rolling resistance coefficient")    \
    X(real, v_roll_eps_mps, "vehicle.v_roll_eps", "m/s", 0.0, 5.0, OP_OPEN_LO, "", "model rolling-resistance fade speed") \
    X(real, g_mps2, "vehicle.g", "m/s^2", 0.0, 30.0, OP_OPEN_LO, "", "gravity")                          \
    X(real, lf_m, "vehicle.lf", "m", 0.0, 10.0, OP_OPEN_LO, "", "model CG to front axle (static load)") \
    X(real, lr_m, "vehicle.lr", "m", 0.0, 10.0, OP_OPEN_LO, "", "model CG to rear axle (static load)")  \
    X(real, h_cg_m, "vehicle.h_cg", "m", 0.0, 5.0, 0, "", "model CG height (static load)")

/** Rows of the paper's tracking laws (FCTS and FC): the mode and the scales inside tanh. Each law puts
 *  them into its own field table with its gains (the C members sit in the law's params struct). */
#define OP_CTRL_TRACKING_FIELDS(X, eq_speed, eq_position)                                                  \
    X(int, mode, "mode", "-", 0, 1, 0, "speed,position", "speed (Eq. " eq_speed ") or position (Eq. " eq_position ") tracking") \
    X(real, e_scale, "controller.e_scale", "m/s or m", 0.0, 1e3, OP_OPEN_LO, "", "error scale inside tanh: tanh(e/e_scale)") \
    X(real, edot_scale_mps, "controller.edot_scale", "m/s", 0.0, 1e3, OP_OPEN_LO, "", "error-rate scale of the position law")

/** Nominal model of the controller (generated from ::OP_CTRL_MODEL_FIELDS). */
typedef struct { OP_CTRL_MODEL_FIELDS(OP_STAGE_MEMBER) } op_ctrl_model;

/** ::op_field initializer of a model row inside a controller's params struct
 *  (member `model`); OP_PARAMS_TYPE names that struct. */
#define OP_STAGE_MODEL_FIELD(type, name, key, unit, lo, hi, open, choices, desc) \
    {#name, key, unit, OP_FTYPE_##type, lo, hi, open, choices, desc, offsetof(OP_PARAMS_TYPE, model.name)},

/** sin/cos of the last grade a controller saw (the grade is piecewise constant in most maneuvers). */
typedef struct {
    op_real grade_rad;  /**< grade of the cached sin/cos [rad] */
    op_real sin_grade;  /**< sin(grade_rad) [-] */
    op_real cos_grade;  /**< cos(grade_rad) [-] */
} op_grade_cache;

void op_grade_cache_reset(op_grade_cache *g);
/** Refresh sin/cos when the grade changed. */
void op_grade_cache_update(op_grade_cache *g, op_real grade_rad);

/** Forces a law starts from (what the nominal model says the tick needs). */
typedef struct {
    op_real F_N;     /**< net force F = -F_xr + F_a + m g sin(theta) + m a_ref (Eq. 17 / Eq. 34) [N] */
    op_real Fz_f_N;  /**< front load the law uses (::op_fz_source) [N] */
} op_ctrl_demand;

/** F of Eq. 17 / Eq. 34 and the front load, from the knowledge and the reference.
 *  @param g grade cache, already updated to in->k.grade_rad */
op_ctrl_demand op_ctrl_net_force(const op_ctrl_model *m, const op_grade_cache *g, const op_ctrl_input *in);

/**
 * @brief Wheel inverse dynamics and diagnostics of a law's force.
 * Fills out->T_req_Nm from Fxf_cmd (the wheel follows the acceleration that the
 * commanded force produces, a_ref + (F_xf - F)/m), and out->F_N, Fxf_cmd_N.
 */
void op_ctrl_finish(const op_ctrl_model *m, const op_grade_cache *g, const op_ctrl_input *in,
                    const op_ctrl_demand *d, op_real Fxf_cmd_N, op_ctrl_output *out);

/**
 * @brief A driver's torque demand (in->demand = 1) arbitrated by a friction bound: the demand
 *        itself while the front force it implies is within +-Fmax_N, else the inverse-dynamics torque
 *        (Eq. 3) of the bound. Fmax_N = NaN: no bound, the demand passes unchanged (FC).
 * With a bound, the rear axle's bound Fmax_r_N is the same friction on the rear load, and braking
 * the front cannot carry is asked of the rear friction brakes (T_rear_Nm, within -Fmax_r r).
 * Fills every output (T_rear_Nm 0 and Fmax_r_N NaN without a bound); error 0 (no reference), saturated 1
 * where the bound cut the front's demand.
 */
void op_ctrl_arbitrate(const op_ctrl_model *m, const op_grade_cache *g, const op_ctrl_input *in, op_real Fmax_N,
                       op_ctrl_output *out);

/**
 * @brief FCTS speed law (Eq. 29 with the stable sign, docs/paper-notes.md 1).
 * F_xf = F - (F_max - |F|) tanh(e) for |F| <= F_max, F_max sign(F) beyond.
 * @param gain_N optional output m K used [N]; @param sat optional output saturation flag
 */
op_real op_fcts_speed_force(op_real F_N, op_real Fmax_N, op_real e, op_real *gain_N, int32_t *sat);

/**
 * @brief FCTS position law (Eq. 38, ratio r of Eq. 36).
 * F_xf = F - (F_max - |F|)/(r+1) (r tanh(e) + tanh(edot)) for |F| <= F_max.
 */
op_real op_fcts_position_force(op_real F_N, op_real Fmax_N, op_real r, op_real e,
                               op_real edot, op_real *gain_N, int32_t *sat);

/** FC speed law (Eq. 12, fixed gain): F - mK tanh(e). */
op_real op_fc_speed_force(op_real F_N, op_real mK_N, op_real e);

/** FC position law (Eq. 31, fixed gains): F - mK1 tanh(e) - mK2 tanh(edot). */
op_real op_fc_position_force(op_real F_N, op_real mK1_N, op_real mK2_N, op_real e, op_real edot);

/**
 * @brief Wheel inverse dynamics: front row of Eq. 3 solved for the torque.
 * T = J_w domega/dt + r_w F_xf + r_w f_roll F_zf cos(theta) s(omega_f), with the
 * wheel following the vehicle acceleration that the commanded force produces,
 * domega/dt = a_cmd / r_w.
 * @param a_cmd_mps2 vehicle acceleration expected from the commanded force [m/s^2]
 */
op_real op_inverse_torque(const op_ctrl_model *m, op_real Fxf_cmd_N, op_real Fz_f_N,
                          op_real grade_rad, op_real omega_f_radps, op_real a_cmd_mps2);

/** Same as op_inverse_torque with cos(grade) already known. */
op_real op_inverse_torque_c(const op_ctrl_model *m, op_real Fxf_cmd_N, op_real Fz_f_N,
                            op_real cos_grade, op_real omega_f_radps, op_real a_cmd_mps2);

/** A rate low-passed at a time constant: rate += a (raw - rate), a = min(1, dt / tau) (forward Euler of
 *  tau d(rate)/dt = raw - rate; a tick at least tau long takes the raw rate as it is). The tuning is the
 *  time constant, so a shorter tick does not let more differentiated noise through. */
static inline op_real op_ctrl_rate_filter(op_real rate, op_real raw, op_real dt_s, op_real tau_s)
{
    const op_real a = dt_s >= tau_s ? 1.0 : dt_s / tau_s;
    return rate + a * (raw - rate);
}

#ifdef __cplusplus
}
#endif
#endif
