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
    X(int, fz_source, "controller.fz_source", "-", 0, 1, 0, "ideal,static", 0, "assumption: the paper does not say which F_zf sets F_max; the ideal one isolates the control law (docs/paper-notes.md 5)", "", \
      "front load the controller uses, for F_max (FCTS) and for the rolling resistance of the inverse dynamics (both controllers): ideal = plant's true F_zf at the tick; static = load on the grade without transfer") \
    X(real, m_kg, "vehicle.mass*controller.model_mass_factor", "kg", 0.0, 5e5, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "model mass") \
    X(real, r_w_m, "vehicle.wheel_radius", "m", 0.05, 2.0, 0, "", OP_NO_DEFAULT, "", "", \
      "model wheel radius")                 \
    X(real, J_w_kgm2, "vehicle.wheel_inertia", "kg*m^2", 0.0, 100.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "model front axle inertia") \
    X(real, f_roll, "vehicle.f_roll", "-", 0.0, 0.1, 0, "", OP_NO_DEFAULT, "", "", \
      "model rolling resistance coefficient")    \
    X(real, v_roll_eps_mps, "vehicle.v_roll_eps", "m/s", 0.0, 5.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "model rolling-resistance fade speed") \
    X(real, g_mps2, "vehicle.g", "m/s^2", 0.0, 30.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "gravity")                          \
    X(real, lf_m, "vehicle.lf", "m", 0.0, 10.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "model CG to front axle (static load)") \
    X(real, lr_m, "vehicle.lr", "m", 0.0, 10.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "model CG to rear axle (static load)")  \
    X(real, h_cg_m, "vehicle.h_cg", "m", 0.0, 5.0, 0, "", OP_NO_DEFAULT, "", "", \
      "model CG height (static load)") \
    X(int, lateral, "controller.lateral", "-", 0, 1, 0, "false,true", 1, "assumption: a car knows the curve it drives (its map, or its yaw rate over its speed) and its speed; false: the straight road's bound, for comparison", "", \
      "the friction bound counts the lateral force the path asks: sqrt((mu F_z)^2 - F_y^2) per axle, F_y = m v^2 kappa l / L from the known speed and the path's curvature (docs/model.md, curves); on a straight road the paper's mu F_z")

/** Rows of the paper's tracking laws (FCTS and FC): the mode and the scales inside tanh. Each law puts
 *  them into its own field table with its gains (the C members sit in the law's params struct). */
#define OP_CTRL_TRACKING_FIELDS(X, eq_speed, eq_position)                                                  \
    X(int, mode, "mode", "-", 0, 1, 0, "speed,position", OP_NO_DEFAULT, "", "", \
      "speed (Eq. " eq_speed ") or position (Eq. " eq_position ") tracking") \
    X(real, e_scale, "controller.e_scale", "m/s or m", 0.0, 1e3, OP_OPEN_LO, "", 1.0, "paper (tanh(e) with e in SI units)", "", \
      "error scale inside tanh: tanh(e/e_scale)") \
    X(real, edot_scale_mps, "controller.edot_scale", "m/s", 0.0, 1e3, OP_OPEN_LO, "", 1.0, "paper (tanh(e_dot) in m/s)", "mode=position", \
      "error-rate scale of the position law")

/** Rows of the friction capacity: FCTS's F_max = mu F_z, and the friction limit any law can add
 *  (::OP_CTRL_LIMIT_FIELDS). One table for both, so the bound a law adds is the one FCTS uses. */
#define OP_CTRL_CAPACITY_FIELDS(X)                                                                         \
    X(real, mu_usable, "controller.mu_usable", "-", 0.0, 1.5, OP_OPEN_LO, "", 0.45, "paper Sec. 4 (90% of D = 0.5)", "", \
      "usable friction of F_max = mu_usable F_zf") \
    X(int, mu_source, "controller.mu_source", "-", 0, 2, 0, "constant,known,estimated", 0, "paper (a constant mu_usable)", "", \
      "friction of FCTS's F_max: constant = mu_usable; known = mu_margin times the road's true peak friction (an oracle: the upper bound of what estimation can give); estimated = mu_margin times the estimator's mu_hat (estimator.kind = \"friction\")") \
    X(real, mu_margin, "controller.mu_margin", "-", 0.0, 1.0, OP_OPEN_LO, "", 0.9, "paper Sec. 4 (mu_usable 0.45 is 0.9 of D = 0.5)", "controller.mu_source=known,estimated", \
      "share of the known or estimated peak friction that F_max uses") \
    X(real, mu_conf_min, "controller.mu_confidence_min", "-", 0.0, 1.0, 0, "", 0.3, "assumption: below 0.3 the fit's variance is above 70 % of its prior's (a friction step just restarted it) or the speed is too uncertain to tell the slip; measured (docs/model.md, off the design point): the built-in scenarios move by at most 0.6 % from 0 to 0.5", "controller.mu_source=estimated", \
      "FCTS with mu_source = 'estimated': below this mu_conf the estimate blends linearly towards controller.mu_fallback (0: mu_hat as it is)") \
    X(real, mu_fallback, "controller.mu_fallback", "-", 0.0, 1.5, OP_OPEN_LO, "", 0.1, "assumption: ice, the least a road is taken to offer", "controller.mu_source=estimated", \
      "FCTS with mu_source = 'estimated': the friction F_max falls back to while the estimate is not confirmed (never above mu_hat)") \
    X(int, slip_feedback, "controller.slip_feedback", "-", 0, 2, 0, "off,capacity,release", 0, "paper (no slip feedback)", "", \
      "FCTS slip feedback: off = the paper's law; capacity = F_max falls linearly from slip_start times the model's peak slip to 0 at the peak, so the bounded command cannot hold the wheel past it (docs/model.md); release = no force while |slip| > release_slip (a crude rule, for comparison)") \
    X(real, slip_start, "controller.slip_start", "-", 0.0, 1.0, OP_OPEN_LO | OP_OPEN_HI, "", 0.6, "assumption: the paper's maneuvers use 0.54 of the peak slip (slip 0.037 of 0.069 at mu 0.9 D), so the capacity feedback leaves them untouched", "controller.slip_feedback=capacity", \
      "share of the model's peak slip where the capacity starts to fall") \
    X(real, release_slip, "controller.release_slip", "-", 0.0, 1.0, OP_OPEN_LO, "", 0.08, "assumption: just past the peak slip 0.069 (B 25, C 1.5)", "controller.slip_feedback=release", \
      "|slip| above which the release rule asks for no force") \
    X(real, slip_lead_s, "controller.slip_lead", "s", 0.0, 1.0, 0, "", 0.067, "assumption: 2 zeta / omega_n of the default powertrain lag (Eq. 10), the time a torque change takes", "controller.slip_feedback=capacity", \
      "the capacity feedback acts on the slip predicted this far ahead") \
    X(real, slip_rate_tau_s, "controller.slip_rate_filter", "s", 0.0, 1.0, OP_OPEN_LO, "", 0.05, "measured (docs/model.md, off the design point): below the powertrain's lag (0.067 s); smooths the steps a 10 Hz GNSS fix puts in the estimated speed (a slip step of 0.002 reads as 0.04/s), which at 0.01 s cut liftoff-ice's braking by 11 % with the car's sensors; ideal sensing is the same at 0.01-0.1 s", "controller.slip_feedback=capacity", \
      "time constant of the low-pass on the slip's rate (capacity slip feedback, pid-tc)") \
    X(real, slip_recovery_s, "controller.slip_recovery", "s", 0.0, 100.0, OP_OPEN_LO, "", 1.0, "assumption: slow against the wheel's slip dynamics (ms) and the torque lag (67 ms), so a weak road is not tried again at every tick; fast enough to use a dry road again within a second", "controller.slip_feedback=capacity", \
      "time the capacity takes to come back from 0 to 1 once the slip is low") \
    X(real, B_model, "tire.B*controller.model_B_factor", "-", 0.0, 200.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "controller.slip_feedback=capacity", \
      "model Magic Formula B (peak slip of the capacity)") \
    X(real, C_model, "tire.C*controller.model_C_factor", "-", 0.0, 4.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "controller.slip_feedback=capacity", \
      "model Magic Formula C (C <= 1: no peak, the capacity feedback never acts)") \
    X(real, v_slip_eps_mps, "tire.v_slip_eps", "m/s", 0.0, 2.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "slip regularisation speed of the model (the plant's slip definition)")

/** The row that switches the friction limit of a law without its own bound (FC, PID, sliding mode, a
 *  Python controller): off = the law as written; capacity = its force held within the capacity FCTS uses. */
#define OP_CTRL_FRICTION_LIMIT_FIELD(X)                                                                    \
    X(int, friction_limit, "controller.friction_limit", "-", 0, 1, 0, "off,capacity", 0, "paper (FC and the baselines as their authors wrote them, without a friction bound)", "", \
      "friction bound of a law without its own (fc, pid, pid-tc, smc, mpc, a Python controller): off = the law as written; capacity = its force held within the capacity FCTS uses (controller.mu_source, controller.mu_usable, controller.slip_feedback), braking beyond the front's capacity asked of the rear friction brakes; FCTS has it always")

/** The friction capacity's parameters (generated from ::OP_CTRL_CAPACITY_FIELDS). */
typedef struct { OP_CTRL_CAPACITY_FIELDS(OP_STAGE_MEMBER) } op_ctrl_capacity;

/** The capacity's memory: the slip feedback's filter and its recovery. */
typedef struct {
    op_real slip_peak;  /**< the model's peak slip tan(pi/(2C))/B, set by reset; +inf for C <= 1 [-] */
    op_real slip_prev;  /**< slip of the previous tick (NaN before the first) [-] */
    op_real share;      /**< capacity share of the previous tick [-] */
    op_real slip_rate;  /**< the slip's rate, low-passed at slip_rate_tau_s [1/s] */
} op_ctrl_capacity_state;

/** ::op_field initializer of a capacity row inside a controller's params struct (member `cap`). */
/** ... of a capacity row in a law with the friction-limit switch (FC, PID, sliding mode): read only with the
 *  limit on. */
#define OP_STAGE_LIMIT_CAP_FIELD(type, name, key, unit, lo, hi, open, choices, def, source, when, desc) \
    {#name, key, unit, OP_FTYPE_##type, lo, hi, open, choices, desc, def, source,                    \
     "controller.friction_limit=capacity;" when, offsetof(OP_PARAMS_TYPE, cap.name)},
#define OP_STAGE_CAP_FIELD(type, name, key, unit, lo, hi, open, choices, def, source, when, desc) \
    {#name, key, unit, OP_FTYPE_##type, lo, hi, open, choices, desc, def, source, when, offsetof(OP_PARAMS_TYPE, cap.name)},

/** Nominal model of the controller (generated from ::OP_CTRL_MODEL_FIELDS). */
typedef struct { OP_CTRL_MODEL_FIELDS(OP_STAGE_MEMBER) } op_ctrl_model;

/** ::op_field initializer of a model row inside a controller's params struct
 *  (member `model`); OP_PARAMS_TYPE names that struct. */
#define OP_STAGE_MODEL_FIELD(type, name, key, unit, lo, hi, open, choices, def, source, when, desc) \
    {#name, key, unit, OP_FTYPE_##type, lo, hi, open, choices, desc, def, source, when, offsetof(OP_PARAMS_TYPE, model.name)},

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
 *        itself while the front force it implies is within +-Fmax_N (the driven axle's capacity at the
 *        friction mu, op_ctrl_axle_capacity), else the inverse-dynamics torque (Eq. 3) of the bound. mu = NaN:
 *        no bound, the demand passes unchanged (FC).
 * With a bound, the rear axle's bound Fmax_r_N is the same friction on the rear load, and braking
 * the front cannot carry is asked of the rear friction brakes (T_rear_Nm, within -Fmax_r r).
 * Fills every output (T_rear_Nm 0 and Fmax_r_N NaN without a bound); error 0 (no reference), saturated 1
 * where the bound cut the front's demand.
 */
void op_ctrl_arbitrate(const op_ctrl_model *m, const op_grade_cache *g, const op_ctrl_input *in, op_real mu,
                       op_ctrl_output *out);

/** The lateral forces the path asks of the loop's 'f' and 'r' axles as the law knows them: the steady
 *  single-track model, F_y = m v^2 kappa l / L (l_r for the car's front, l_f for its rear), at the known speed
 *  and the path's curvature; 0 where controller.lateral is off or the road is straight [N]. */
void op_ctrl_lateral(const op_ctrl_model *m, const op_ctrl_input *in, op_real *Fy_f_N, op_real *Fy_r_N);

/** What an axle can carry along the road with F_y taken sideways: sqrt((mu F_z)^2 - F_y^2) (0 where F_y
 *  takes it all), mu F_z itself where F_y = 0 [N]. */
op_real op_ctrl_axle_capacity(op_real mu, op_real Fz_N, op_real Fy_N);

/** Reset the capacity's memory (the model's peak slip from B_model and C_model). */
void op_ctrl_capacity_reset(const op_ctrl_capacity *c, op_ctrl_capacity_state *s);

/** Front slip from what the controller knows (the plant's slip definition, Eq. 8 regularised:
 *  docs/paper-notes.md 3) [-]. */
op_real op_ctrl_known_slip(const op_ctrl_capacity *c, op_real r_w_m, const op_knowledge *k);

/** Share of F_max the capacity slip feedback leaves at |slip| (1 below slip_start * peak, 0 at the peak). */
op_real op_ctrl_capacity_share(op_real abs_slip, op_real slip_start_share, op_real slip_peak);

/**
 * @brief The friction the bound trusts this tick: mu_usable, the oracle's or the estimate (with the
 *        confidence fallback), times the slip feedback's share. Updates the slip feedback's memory.
 * In a curve (controller.lateral) the fallback is what the road is taken to give along it beyond the curve's
 * use: the tire carries mu_y = F_y / F_z sideways without leaving the path, so the road offers at least that, and
 * the unconfirmed estimate falls back to sqrt(mu_fallback^2 + (mu_y / mu_margin)^2), whose capacity a curve
 * leaves is mu_margin mu_fallback F_z, the straight road's (never above mu_hat). Without it a fallback below
 * the curve's use would leave no braking at all, and no braking no excitation to confirm the estimate by.
 * @param m the law's model (its wheel radius; its lateral switch)
 * @param slip optional output: the known front slip (0 when the slip feedback is off) [-]
 * @return mu [-]; the capacity of an axle is mu times its load (op_ctrl_axle_capacity in a curve)
 */
op_real op_ctrl_capacity_mu(const op_ctrl_capacity *c, op_ctrl_capacity_state *s, const op_ctrl_model *m,
                            const op_ctrl_input *in, op_real *slip);

/** What the capacity needs of the loop (op_stage.needs of a law with its rows): an estimator's mu_hat where
 *  controller.mu_source = estimated. */
int32_t op_ctrl_capacity_needs(const op_ctrl_capacity *c, const char **why);

/** The lowest adhesion-utilisation rate from which ECE R13-H (Annex 5, 3.1) asks that the rear axle
 *  never lock before the front (z = 0.15): below it the driven front axle may carry all the braking,
 *  regeneration first; above it a law that knows no friction shares it by the ideal distribution. */
#define OP_BRAKE_Z_FRONT_ONLY 0.15
/** Above it, the rear axle's adhesion utilisation as a share of the front's in the distribution of a law that
 *  knows no friction: below 1, as ECE R13-H asks (the rear's curve below the front's), so that the front,
 *  whose regen lags the rear's brake, still reaches the road's friction first when a law asks for more than
 *  the road carries. 0.8: assumption, a production brake balance's margin. */
#define OP_BRAKE_REAR_UTILISATION 0.8

/**
 * @brief A law's total tire force command, held within its bound and shared between the axles, to the
 *        front torque request (Eq. 3 inverted) and the rear friction brakes' request.
 *
 * The laws ask for a force; this decides who carries it (docs/model.md, braking with every axle):
 * - a drive force, or any force where the actuator cannot brake the rear axle, is the front's alone;
 * - braking with a bound (mu finite): the front first up to mu F_zf (regen, then its friction brake), the
 *   rear's friction brakes the rest up to mu F_zr (the rear's utilisation never above the front's);
 * - braking without a bound: the front alone up to OP_BRAKE_Z_FRONT_ONLY m g, above it its share
 *   B F_zf / (F_zf + k F_zr), k = OP_BRAKE_REAR_UTILISATION (the ideal brake distribution, equal utilisation,
 *   at k = 1; the rear's utilisation k times the front's), whichever is larger.
 * With mu finite the force is first held within [-(mu F_zf + rear), mu F_zf] (rear = mu F_zr where the
 * actuator brakes the rear axle, else 0); out->saturated is set where that changed it.
 * Fills T_req_Nm, Fxf_cmd_N, T_rear_Nm, Fmax_N (mu F_zf, NaN without a bound), Fmax_r_N, F_N.
 * @param mu friction of the bound (NaN: none) [-]
 */
void op_ctrl_apply(const op_ctrl_model *m, const op_grade_cache *g, const op_ctrl_input *in,
                   const op_ctrl_demand *d, op_real F_cmd_N, op_real mu, op_ctrl_output *out);

/** The bounds [lo, hi] of op_ctrl_apply for the friction mu (NaN: +-inf): hi = mu F_zf, lo = -(mu F_zf plus
 *  mu F_zr where the actuator brakes the rear axle). */
void op_ctrl_bounds(const op_ctrl_model *m, const op_grade_cache *g, const op_ctrl_input *in, const op_ctrl_demand *d,
                    op_real mu, op_real *lo_N, op_real *hi_N);

/**
 * @brief Eq. 29 on an asymmetric capacity [lo, hi] (lo < 0 < hi): F_xf = F - mK tanh(e) with mK =
 *        min(hi - F, F - lo), the room left on the nearer side (hi = -lo = F_max: Eq. 29 exactly, bit for
 *        bit); lo or hi beyond them. Braking with the rear axle makes lo the larger.
 */
op_real op_fcts_speed_force_lh(op_real F_N, op_real lo_N, op_real hi_N, op_real e, op_real *gain_N, int32_t *sat);

/** Eq. 38 on an asymmetric capacity, as op_fcts_speed_force_lh: m K2 = min(hi - F, F - lo) / (r + 1). */
op_real op_fcts_position_force_lh(op_real F_N, op_real lo_N, op_real hi_N, op_real r, op_real e, op_real edot,
                                  op_real *gain_N, int32_t *sat);

/**
 * @brief The friction limit of a law without its own bound: the request in out (its T_req_Nm) held
 *        within the capacity, as FCTS arbitrates a driver's demand (op_ctrl_arbitrate with F_max = mu F_zf).
 *        friction_limit = 0: out is left as it is.
 */
void op_ctrl_limit(const op_ctrl_model *m, int32_t friction_limit, const op_ctrl_capacity *c,
                   op_ctrl_capacity_state *cs, const op_grade_cache *g, const op_ctrl_input *in, op_ctrl_output *out);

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
