/**
 * @file op_friction.h
 * @brief Stage `friction` (estimator): the measurements passed on, plus an estimate of the front
 *        axle's peak friction mu_max from the slip and the force the hub torque implies.
 *
 * Per window of `window_s` (a physical time, the same at any tick: the ticks are gathered until the
 * window is full, a tick longer than it is a window of its own), the means over the window of the
 * front force the torque implies,
 *   F_x = (T_hub - J_w d(omega_f)/dt - r_w f_roll F_zf s(omega_f)) / r_w      (Eq. 3 solved for F_x),
 * (the wheel's acceleration as the change of omega_f over the whole window, not differentiated per
 * tick), its friction mu_x = mean F_x / mean F_zf, and the regressor f = mean(F_zf sin(C atan(B sigma)))
 * / mean F_zf of the model tire's shape at each tick's mean slip (trapezoids). Recursive least squares
 * with exponential forgetting (memory_s) fits mu_x = mu_max f (one parameter: the Magic Formula's D),
 * each window weighted by its length over window_s (mu_noise is the noise of one window's mu_x). The fit updates only with enough
 * excitation (|f| >= min_excitation, speed >= min_speed, load > 0): otherwise its variance grows
 * and the confidence falls. A residual larger than `jump` (a friction step, far beyond the noise)
 * restarts the variance at the prior's, so the next samples decide alone. On both sides of the peak
 * mu_x = mu_max f holds, so a wheel that spins on ice tells the new mu_max within a few ticks. The estimate assumes the tire's shape (B, C) up
 * to the model factors; with a wrong B the low-slip samples are biased (the slope B C D does not
 * separate B from D) and the near-peak samples, which dominate the fit by their larger f, are not.
 *
 * With a motor on each axle (powertrain.layout = "awd") the rear axle carries a force the car knows (its
 * inverter's torque estimate, less its brake's) and the fit reads it too: each window gives one sample per
 * axle, from that axle's hub torque, wheel speed and load (the same road under both: one mu_max). A free
 * axle's force is its friction brake's alone, whose torque from the brake pressure carries the pads'
 * friction coefficient (tens of percent): the fit does not read it.
 *
 * In a curve the tire carries a lateral force F_y too, and the friction ellipse (op_plant.h) leaves
 * mu_x = f sqrt(mu_max^2 - mu_y^2), mu_y = F_y / F_z: squared, mu_x^2 + (f mu_y)^2 = (f mu_max)^2, so the window's
 * sample mu_x' = sign(f) sqrt(mu_x^2 + (f mu_y)^2) fits mu_x' = mu_max f, the straight road's one-parameter fit
 * (linear in mu_max: no linearisation, no singularity where the curve takes nearly all the friction). The lateral
 * force is the knowledge's (Fy_f_N, Fy_r_N: the plant's with ideal sensing; the observer computes its own from
 * the path's curvature and its speed); unknown (NaN), the fit takes the road as straight.
 *
 * Outputs: knowledge mu_hat (clamped to [mu_lo, mu_hi]) and mu_conf = 1 - P/P0 in [0, 1], held
 * between windows.
 */
#ifndef ONEPEDAL_OP_FRICTION_H
#define ONEPEDAL_OP_FRICTION_H

#include "op_stage.h"

#ifdef __cplusplus
extern "C" {
#endif

#define OP_FRICTION_FIELDS(X)                                                                               \
    X(real, r_w_m, "vehicle.wheel_radius", "m", 0.05, 2.0, 0, "", OP_NO_DEFAULT, "", "", \
      "model wheel radius")                      \
    X(real, J_w_kgm2, "vehicle.wheel_inertia", "kg*m^2", 0.0, 100.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "model front axle inertia") \
    X(real, f_roll, "vehicle.f_roll", "-", 0.0, 0.1, 0, "", OP_NO_DEFAULT, "", "", \
      "model rolling resistance coefficient")         \
    X(real, v_roll_eps_mps, "vehicle.v_roll_eps", "m/s", 0.0, 5.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "model rolling-resistance fade speed") \
    X(real, v_slip_eps_mps, "tire.v_slip_eps", "m/s", 0.0, 2.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "slip regularisation speed") \
    X(real, B_model, "tire.B*estimator.model_B_factor", "-", 0.0, 200.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "model Magic Formula B") \
    X(real, C_model, "tire.C*estimator.model_C_factor", "-", 0.0, 4.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "model Magic Formula C") \
    X(int, layout, "powertrain.layout", "-", 0, 2, 0, "fwd,rwd,awd", OP_NO_DEFAULT, "", "", \
      "the driven axles: with a motor on each the fit reads both axles") \
    X(real, mu_prior, "estimator.friction.mu_prior", "-", 0.0, 1.5, OP_OPEN_LO, "", 0.5, "assumption: the paper's low-friction road (D = 0.5); the capacity slip feedback guards the ticks before the first update", "", \
      "friction estimator: mu_hat before the first update")  \
    X(real, mu_prior_std, "estimator.friction.mu_prior_std", "-", 0.0, 10.0, OP_OPEN_LO, "", 0.5, "assumption: the prior says little (roads range 0.1-1.2)", "", \
      "friction estimator: standard deviation of the prior") \
    X(real, mu_noise, "estimator.friction.mu_noise", "-", 0.0, 10.0, OP_OPEN_LO, "", 0.05, "assumption: the torque-implied friction of one estimator.friction.fit_window, from a torque estimate and the wheel speed's change over the window, is good to about 0.05", "", \
      "friction estimator: standard deviation of one window's torque-implied friction") \
    X(real, window_s, "estimator.friction.fit_window", "s", 0.0, 1.0, OP_OPEN_LO, "", 0.01, "assumption: one 10 ms bus cycle; the fit then sees the same samples at any controller tick up to 10 ms (a longer tick is a window of its own, weighted by its length)", "", \
      "friction estimator: the fit's samples are means over this time (Eq. 3 over the window: the wheel's acceleration is its speed change over the window, not differentiated per tick)") \
    X(real, memory_s, "estimator.friction.memory", "s", 0.0, 1e3, OP_OPEN_LO, "", 0.3, "assumption: a friction drop must show within a few tenths of a second", "", \
      "friction estimator: forgetting time constant of the fit")  \
    X(real, min_excitation, "estimator.friction.min_excitation", "-", 0.0, 1.0, 0, "", 0.05, "assumption: the fit weighs a sample by its regressor squared, so weak samples count little; below 0.05 (slip 0.0013 for B 25, C 1.5) a tick's noise dominates. A higher threshold can lock the fit: an estimate too low keeps F_max, hence the slip, below it", "", \
      "friction estimator: least |sin(C atan(B slip))| that updates the fit") \
    X(real, min_speed_mps, "estimator.friction.min_speed", "m/s", 0.0, 100.0, 0, "", 1.0, "assumption: slip is ill defined near standstill (tire.v_slip_eps 0.1 m/s)", "", \
      "friction estimator: least speed that updates the fit") \
    X(real, jump, "estimator.friction.jump", "-", 0.0, 10.0, OP_OPEN_LO, "", 0.2, "assumption: four mu_noise, far beyond one window's noise, below a dry-to-wet step", "", \
      "friction estimator: a residual above this restarts the fit from the prior variance") \
    X(real, mu_lo, "estimator.friction.mu_lo", "-", 0.0, 1.5, OP_OPEN_LO, "", 0.05, "assumption: no road carries less than ice on ice (about 0.05)", "", \
      "friction estimator: least mu_hat reported")                   \
    X(real, mu_hi, "estimator.friction.mu_hi", "-", 0.0, 3.0, OP_OPEN_LO, "", 1.5, "assumption: the tire's D is at most 1.5 (tire.D range)", "", \
      "friction estimator: largest mu_hat reported")

typedef struct { OP_FRICTION_FIELDS(OP_STAGE_MEMBER) } op_friction_params;

/** One axle's part of the fit: its last sample and its integrals over the open window. */
typedef struct {
    op_real omega_prev_radps, T_prev_Nm, slip_prev, Fz_prev_N, Fy_prev_N; /**< last sample */
    op_real win_omega0_radps; /**< the wheel speed at the window's start */
    op_real win_F_Ns, win_Fz_Ns, win_fFz_Ns, win_Fy_Ns; /**< integrals over the window: (T - roll) / r, F_z, f F_z, F_y */
} op_friction_axle;

/** The axles the fit can read: the loop's 'f' (driven) and 'r'. */
enum { OP_FRICTION_F = 0, OP_FRICTION_R = 1 };

typedef struct {
    int32_t have_prev;  /**< 1 after the first sample */
    op_real t_prev_s;   /**< time of the last sample */
    op_real win_s;      /**< time gathered in the open window [s] */
    op_friction_axle ax[2]; /**< the 'f' axle's, and the 'r' axle's with a motor on each axle */
    op_real theta;      /**< the fit's mu_max */
    op_real P;          /**< its variance (in units of mu_noise^2) */
    op_real P0;         /**< the prior's */
    op_real dt_lam, inv_lam;         /**< the last window's length, 1 / its forgetting factor exp(-T/memory) */
    op_real inv_r, r_per_veps;       /**< 1 / r_w, r_w / v_roll_eps (set by reset) */
} op_friction_state;

/** What the fit reads of one axle at a tick. */
typedef struct {
    op_real omega_radps; /**< its wheel speed [rad/s] */
    op_real T_hub_Nm;    /**< the torque its hub gets [N m] */
    op_real Fz_N;        /**< its load [N] */
    op_real Fy_N;        /**< the lateral force it carries (a curve; 0 on a straight road) [N] */
} op_friction_sample;

extern const op_stage op_friction_stage;

void op_friction_reset(const op_friction_params *p, op_friction_state *s);
void op_friction_step(const op_friction_params *p, op_friction_state *s, const op_meas *in, op_knowledge *out);
/** op_friction_step's estimate alone (mu_hat, mu_conf), from the measurements it reads: t_s, v_mps, grade_rad and
 *  each axle's omega, T_hub, F_z and F_y (omega_f_radps, T_hub_Nm, Fz_f_N, Fy_f_N, omega_r_radps, T_hub_r_Nm,
 *  Fz_r_N, Fy_r_N). */
void op_friction_estimate(const op_friction_params *p, op_friction_state *s, const op_meas *in, op_real *mu_hat,
                          op_real *mu_conf);

/** One tick of the fit from the channels it reads (for estimators that compute v and the loads themselves).
 *  @param ax the 'f' axle's sample and the 'r' axle's (read only with a motor on each axle)
 *  @param cos_grade cosine of the road slope (the rolling resistance's share of the load) [-] */
void op_friction_update(const op_friction_params *p, op_friction_state *s, op_real t_s, op_real v_mps,
                        const op_friction_sample ax[2], op_real cos_grade, op_real *mu_hat, op_real *mu_conf);

/** The fit's output without a sample: mu_hat clamped to [mu_lo, mu_hi], mu_conf = 1 - P/P0. */
void op_friction_output(const op_friction_params *p, const op_friction_state *s, op_real *mu_hat, op_real *mu_conf);

/** No sample this tick: the open window is dropped and the next sample starts a new one. */
void op_friction_restart(op_friction_state *s);

/** ::op_field initializer of a friction row inside another estimator's params (member `fr`). */
#define OP_STAGE_FRICTION_FIELD(type, name, key, unit, lo, hi, open, choices, def, source, when, desc) \
    {#name, key, unit, OP_FTYPE_##type, lo, hi, open, choices, desc, def, source, when, offsetof(OP_PARAMS_TYPE, fr.name)},

#ifdef __cplusplus
}
#endif
#endif
