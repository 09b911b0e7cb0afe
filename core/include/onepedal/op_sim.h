/**
 * @file op_sim.h
 * @brief Closed-loop runner: one call per simulation, trace decimation, metrics
 *        accumulated in C (a run without trace uses constant memory).
 *
 * Per controller tick k (t = k*dt, never t += dt):
 *   environment and reference (signals, op_signal.h) -> the loop's stages
 *   (op_loop.h): sensor -> estimator -> controller -> actuator -> plant over
 *   the tick (powertrain lag + vehicle, ZOH input, Rosenbrock substeps) ->
 *   trace, metrics.
 */
#ifndef ONEPEDAL_OP_SIM_H
#define ONEPEDAL_OP_SIM_H

#include "op_loop.h"
#include "op_plant.h"
#include "op_signal.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Trace columns: X(name, unit, description). One source of truth for the
 *  column order, the Python names and the docs. */
#define OP_TRACE_COLUMNS(X)                                                            \
    X(t, "s", "time k*dt")                                                             \
    X(x, "m", "position")                                                              \
    X(v, "m/s", "speed")                                                               \
    X(x_ref, "m", "reference position")                                                \
    X(v_ref, "m/s", "reference speed")                                                 \
    X(a_ref, "m/s^2", "reference acceleration")                                        \
    X(error, "m/s or m", "tracking error of the mode, of the plant: v - v_ref (speed) or x - x_ref (position)") \
    X(a, "m/s^2", "vehicle acceleration dv/dt")                                        \
    X(omega_f, "rad/s", "front axle wheel speed")                                      \
    X(omega_r, "rad/s", "rear axle wheel speed")                                       \
    X(torque_request, "N*m", "torque request after the actuator limits, held over the tick") \
    X(torque_request_raw, "N*m", "torque from the inverse dynamics before the limits") \
    X(torque_request2, "N*m", "torque request applied to the rear motor of an all-wheel-drive car (0 with one motor)") \
    X(torque, "N*m", "the powertrain's torque at the driven hub (Eq. 10; the front on the paper's car, the front motor's with all-wheel drive)") \
    X(torque_rate, "N*m/s", "rate of the driven hubs' torque dT/dt (+ dT2/dt of the rear motor with all-wheel drive; metric torque_rate_rms)") \
    X(torque2, "N*m", "torque of the rear motor of an all-wheel-drive car (Eq. 10 of its own; 0 with one motor)") \
    X(Fx_f, "N", "front axle longitudinal force")                                      \
    X(Fx_r, "N", "rear axle longitudinal force")                                       \
    X(Fz_f, "N", "front axle load")                                                    \
    X(Fz_r, "N", "rear axle load")                                                     \
    X(mu_f, "-", "front friction coefficient Fx_f/Fz_f")                               \
    X(mu_r, "-", "rear friction coefficient Fx_r/Fz_r")                                \
    X(slip_f, "-", "front longitudinal slip")                                          \
    X(slip_r, "-", "rear longitudinal slip")                                           \
    X(Fx_f_cmd, "N", "force asked of the driven axle by the control law (the front on the paper's car)")                       \
    X(Fx_max, "N", "force bound the law used on the driven axle: mu_usable times its load for FCTS, NaN for a law without one (FC)")                      \
    X(Fx_max_r, "N", "the free axle's force bound (the rear on the paper's car): the same friction times its load (NaN for a law without one); braking beyond Fx_max goes to its friction brakes, within it") \
    X(brake_r_request, "N*m", "the free axle's friction brakes' torque the law asked for (the rear on the paper's car; <= 0; 0 for a law of the driven axle only); with a motor on each axle the rear axle's torque request (NaN: the actuator shares the request)") \
    X(F_net, "N", "net force F of Eq. 17 / Eq. 34")                                    \
    X(gain, "N", "m*K (speed) or m*K2 (position) used by the law")                     \
    X(saturated, "-", "what limited the command, a sum of flags: 1 the control law saturated (FCTS: |F| > Fx_max), 2 the actuator clipped the torque request (the motor's torque is not the request; with friction brakes also where they take over from it), 4 the force commanded of the driven axle exceeded the road's peak (D*mu_scale times its load)") \
    X(grade, "rad", "road slope")                                                      \
    X(wind, "m/s", "wind speed, positive = head wind")                                 \
    X(aero_factor, "-", "aero force multiplier")                                       \
    X(Fa, "N", "aero force")                                                           \
    X(mu_scale, "-", "road friction scale on tire D")                                  \
    X(error_known, "m/s or m", "tracking error as the controller knew it (from the estimator's values; equals error with ideal sensing)") \
    X(mu_road, "-", "peak friction the road offers the front tire, D*mu_scale (the truth mu_hat estimates)") \
    X(mu_hat, "-", "the estimator's peak friction of the front axle (NaN without a friction estimator)") \
    X(mu_conf, "-", "confidence of mu_hat in [0, 1] (NaN without a friction estimator)")       \
    X(v_hat, "m/s", "speed the controller knows (the estimator's; v with ideal sensing)")       \
    X(x_hat, "m", "position the controller knows (the estimator's; x with ideal sensing)")     \
    X(a_hat, "m/s^2", "acceleration the controller knows")                                       \
    X(grade_hat, "rad", "road slope the controller knows")                                       \
    X(Fz_f_hat, "N", "load of the driven axle the controller knows (the front on the paper's car)")                                          \
    X(omega_f_meas, "rad/s", "driven wheel speed the controller knows (the encoder's; the front on the paper's car)") \
    X(pedal, "-", "pedal position the driver's demand came from (NaN without a pedal)") \
    X(torque_demand, "N*m", "wheel torque the driver demanded (NaN where the controller tracks a reference)") \
    X(P_batt, "W", "power drawn from the battery (negative: charging); the hub's T*omega_f with an actuator without a motor model (torque-limit)") \
    X(soc, "-", "battery state of charge (NaN with an actuator without a battery model)") \
    X(brake_f, "N*m", "front friction brake torque held over the tick (it opposes the rotation; 0 without friction brakes)") \
    X(brake_r, "N*m", "rear friction brake torque held over the tick")                \
    X(kappa, "1/m", "curvature of the path (road.curvature; 0 on a straight road)")  \
    X(Fy_f, "N", "front axle lateral force the path asks (steady single-track: m v^2 kappa l_r / L)") \
    X(Fy_r, "N", "rear axle lateral force the path asks (m v^2 kappa l_f / L)")       \
    X(mu_comb_f, "-", "front tire's combined friction use sqrt(Fx_f^2 + Fy_f^2) / Fz_f") \
    X(mu_comb_r, "-", "rear tire's combined friction use sqrt(Fx_r^2 + Fy_r^2) / Fz_r")

enum {
#define OP_TRACE_ENUM(name, unit, desc) OP_TR_##name,
    OP_TRACE_COLUMNS(OP_TRACE_ENUM)
#undef OP_TRACE_ENUM
    OP_N_TRACE
};

/** Metrics accumulated during the run: X(name, unit, description). */
#define OP_METRIC_LIST(X)                                                                      \
    X(tracking_error_integral, "m (speed) or m*s (position)", "integral of |e| dt, trapezoid on the tick grid") \
    X(torque_integral, "N*m*s", "integral of |T| dt (hub torque)")                             \
    X(power_integral, "J", "integral of |T*omega_f| dt")                                       \
    X(max_abs_error, "m/s or m", "max |e|")                                                    \
    X(rms_error, "m/s or m", "root mean square of e over the run")                             \
    X(max_abs_speed_error, "m/s", "max |v - v_ref|")                                           \
    X(peak_mu_front, "-", "max |mu_f|")                                                        \
    X(peak_mu_rear, "-", "max |mu_r| (the driven tire's where the motor drives the rear)")     \
    X(peak_combined_mu_front, "-", "max sqrt(Fx_f^2 + Fy_f^2) / Fz_f: the front tire's combined friction use (peak_mu_front on a straight road)") \
    X(peak_combined_mu_rear, "-", "max sqrt(Fx_r^2 + Fy_r^2) / Fz_r (peak_mu_rear on a straight road)") \
    X(time_above_mu_usable, "s", "time the driven tire (the front on the paper's car; either with a motor on each axle) worked beyond the usable region: |mu| (in a curve its combined use sqrt(Fx^2 + Fy^2) / Fz) above the usable friction by more than OP_MU_TOL (mu_usable, or mu_margin times the road's peak where the run knows or estimates it), or past the tire's peak slip (where |mu_f| falls while the tire uses all the road offers)") \
    X(time_mu_above_usable, "s", "time the driven tire's |mu| (combined, in a curve) was above the usable friction by more than OP_MU_TOL (mu_usable, or mu_margin times the road's peak where the run knows or estimates it): the friction part of time_above_mu_usable, without the time past the peak slip") \
    X(torque_rate_rms, "N*m/s", "RMS of dT/dt of the hub torque")                              \
    X(max_abs_torque, "N*m", "max |T|")                                                        \
    X(traction_energy, "J", "integral of max(T*omega_f, 0) dt")                                \
    X(regen_energy, "J", "integral of max(-T*omega_f, 0) dt: energy recovered at the hub")    \
    X(battery_energy, "J", "integral of the battery power dt: net energy drawn (actuator motor: losses and auxiliaries included; torque-limit: the hub's, lossless)") \
    X(battery_regen_energy, "J", "integral of the power regeneration puts into the battery dt") \
    X(brake_energy, "J", "energy the friction brakes turned into heat, integral of the brake torques times the wheel speeds dt (exact trapezoid for torques held over the tick)") \
    X(regen_share, "-", "regen share of the braking energy: regen_energy / (regen_energy + brake_energy) (0 without braking)") \
    X(consumption, "kW*h/(100 km)", "battery_energy per distance, in kWh per 100 km (0 over less than 1 m); an actuator without a battery model (torque-limit) gives the hub's mechanical energy per distance, lossless: not a battery figure") \
    X(max_abs_slip_front, "-", "max |slip_f|")                                                 \
    X(max_abs_slip_rear, "-", "max |slip_r| (the rear wheels roll free unless friction brakes act on them)") \
    X(time_saturated, "s", "time the command was limited: the FCTS law saturated (|F| > F_max), the actuator clipped the torque, or the commanded front force exceeded the road's peak") \
    X(time_past_peak_slip, "s", "time with the driven wheel's |slip| (either with a motor on each axle) beyond the Magic Formula's peak slip tan(pi/(2C))/B (wheel spinning up or locking)") \
    X(min_road_mu, "-", "least peak friction the road offered the front tire over the run, D*mu_scale")     \
    X(speed_estimate_max_abs_error, "m/s", "max |v_hat - v|: the speed the controller knew against the plant's (0 with ideal sensing)") \
    X(position_estimate_max_abs_error, "m", "max |x_hat - x|: the position the controller knew against the plant's (0 with ideal sensing)") \
    X(mu_hat_max_abs_error, "-", "max |mu_hat - mu_road| over the ticks with an estimate (0 without a friction estimator)") \
    X(friction_drop_detect_time, "s", "time from the last drop of the road's peak friction by more than 20% within a tick to mu_hat within 20% of the new value (the rest of the run if never; 0 without a drop or an estimator)") \
    X(peak_slip_after_drop, "-", "max |slip_f| from the last drop of the road's peak friction by more than 20% on (0 without a drop)") \
    X(rollback, "m", "largest distance the car moved back from the furthest point it had reached (a hold's rollback; 0 if it never moved back)") \
    X(pedal_travel, "-", "total travel of the pedal, sum of |p(k) - p(k-1)| over the ticks (0 without a pedal)") \
    X(jerk_rms, "m/s^3", "RMS of the body's jerk (a(k) - a(k-1))/dt over the ticks after the first (the wheels start with zero slip: the first interval's jump is the initial condition, not a jerk felt)") \
    X(plant_steps, "-", "accepted plant integration steps (cost of the run; an integer)")     \
    X(final_error, "m/s or m", "e at the last tick")                                           \
    X(initial_error, "m/s or m", "e at the first tick: v(0) - v_ref(0) (speed) or x(0) - x_ref(0) (position); not 0 when the reference does not start where the car does") \
    X(final_speed, "m/s", "v at the last tick")                                                \
    X(distance, "m", "x(t_end) - x(0)")

enum {
#define OP_METRIC_ENUM(name, unit, desc) OP_M_##name,
    OP_METRIC_LIST(OP_METRIC_ENUM)
#undef OP_METRIC_ENUM
    OP_N_METRICS
};

/** The one friction tolerance of "respects the friction" (relative to the usable friction): the metric
 *  time_above_mu_usable, the league, the report and the sweep report count what is above
 *  (1 + OP_MU_TOL) times the usable friction. Derived from what a bound on the command lets through with
 *  ideal sensing: the tire's force follows the commanded force through the powertrain's lag and the
 *  wheel's inertia (and the friction brakes' lag), and FCTS's own peak exceeds its bound by at most 0.24 %
 *  on the built-in maneuvers at every tick from 1 to 20 ms (docs/model.md, one friction tolerance); 1 %
 *  keeps a factor above 4 over it. An excess beyond it is a law's or its estimate's, and counts. */
#define OP_MU_TOL 0.01

/** Run configuration: X(type, name, key, unit, lo, hi, open, choices, def, source, when, desc)
 *  as in op_stage.h (the ranges are the core's preconditions; the scenario
 *  schema's are narrower). Generates ::op_sim_config and the binding's keys. */
#define OP_SIM_CONFIG_FIELDS(X)                                                                            \
    X(real, dt_s, "controller.sample_time", "s", 0.0, 1e3, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "controller sample time")         \
    X(int, n_steps, "sim.t_end/controller.sample_time", "-", 1, 2147483647.0, 0, "", OP_NO_DEFAULT, "", "", \
      "controller ticks; t_end = n_steps*dt") \
    X(int, substeps, "sim.substeps", "-", 1, 1e6, 0, "", OP_NO_DEFAULT, "", "", \
      "plant Rosenbrock base steps per tick")              \
    X(real, tol_mps, "sim.tol", "m/s", 0.0, 1e3, 0, "", OP_NO_DEFAULT, "", "", \
      "step-halving tolerance on body/rim speeds; 0 = fixed steps") \
    X(int, jac_every, "sim.jac_every", "-", 1, 1e6, 0, "", OP_NO_DEFAULT, "", "", \
      "evaluate the plant Jacobian every N ticks (also refreshed when the environment changes, after a tick that needed more than one step, and on any rejected step)") \
    X(int, trace_every, "sim.trace_every", "-", 0, 2147483647.0, 0, "", OP_NO_DEFAULT, "", "", \
      "keep one trace row every N ticks; 0 = no trace") \
    X(int, torque_steady_init, "sim.torque_steady_init", "-", 0, 1, 0, "false,true", OP_NO_DEFAULT, "", "", \
      "start the powertrain at the first request (no start-up transient)")                                   \
    X(real, v_max_mps, "sim.v_max", "m/s", 0.0, 1e6, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "|v| beyond this stops the run as diverged") \
    X(real, mu_usable, "controller.mu_usable", "-", 0.0, 1e3, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "usable friction the metric time_above_mu_usable compares |mu_f| with (mu_margin_road = 0)")          \
    X(real, mu_margin_road, "controller.mu_margin", "-", 0.0, 1.0, 0, "", OP_NO_DEFAULT, "", "controller.mu_source=known,estimated", \
      "share of the road's peak friction at the tick that is usable (controller.mu_margin where controller.mu_source is known or estimated; 0 where it is constant: mu_usable is)") \
    X(int, mode, "mode", "-", 0, 1, 0, "speed,position", OP_NO_DEFAULT, "", "", \
      "which tracking error the metrics and the trace column error measure, from the plant's state")

/** Run configuration (generated from ::OP_SIM_CONFIG_FIELDS). */
typedef struct { OP_SIM_CONFIG_FIELDS(OP_STAGE_MEMBER) } op_sim_config;

/** The config's field table (for bindings and tools); n receives its length. */
const op_field *op_sim_config_fields(int32_t *n);

/** The maneuver as signals (knots, evaluated in C every tick; ::op_signal).
 *  Time signals take their left limit at the last tick, so a piece that ends at
 *  t_end covers the whole run; position signals are read at the car's position
 *  at the tick. */
typedef struct {
    op_reference ref;        /**< reference trajectory (x_ref, v_ref, a_ref derived from it) */
    op_signal grade_rad;     /**< road slope, positive uphill [rad] */
    op_signal wind_mps;      /**< wind speed, positive = head wind [m/s] */
    op_signal aero_factor;   /**< aero force multiplier [-] */
    op_signal mu_scale;      /**< road friction: scale on D of both axles [-] */
    op_real grade_offset_rad;/**< constant grade added to the grade signal [rad] */
    op_signal pedal;         /**< the driver's pedal position against time [-] (n = 0: none; the driver
                                  stage reads it, NaN without one) */
    op_signal curvature_1pm; /**< curvature of the path, by time or position [1/m] (n = 0: a straight road) */
} op_profiles;

typedef struct {
    int32_t status;        /**< ::op_status */
    int32_t k_end;         /**< last tick reached (n_steps on success) */
    op_real t_end_s;       /**< time of the last tick reached [s] */
    int32_t n_trace_rows;  /**< rows written to the trace */
    op_real metrics[OP_N_METRICS];
} op_sim_result;

/** Columns of op_profiles_sample: x_ref [m], v_ref [m/s], a_ref [m/s^2], grade
 *  incl. offset [rad], wind [m/s], aero factor [-], friction scale [-]. */
#define OP_N_SAMPLED 7

/**
 * @brief The time signals of a run on its tick grid, as the runner sees them.
 * For tools and tests (plots, reports); the runner itself never samples ahead.
 * Channels placed against position are NaN (they depend on the run).
 * @param out row-major buffer [n_steps+1][OP_N_SAMPLED]
 * @note O(ticks) memory in the caller's buffer: not for an ECU.
 * @return OP_OK or OP_ERR_BAD_INPUT
 */
int32_t op_profiles_sample(const op_sim_config *cfg, const op_profiles *prof, op_real *out);

/** Rows of trace a run needs for a given decimation. */
int32_t op_sim_trace_rows(const op_sim_config *cfg);

/** Cursors of the environment signals (one per channel). */
typedef struct {
    op_cursor grade, wind, aero, mu, pedal, curv;
} op_env_cursors;

/**
 * The plant side of a run, tick by tick: the state, the environment held over the
 * tick, the cached Jacobian of the W-method and what the plant computed at the tick.
 * Used by ::op_sim and by the plant FMU (docs/fmu.md), so both integrate alike.
 * Plain data, owned by the caller.
 */
typedef struct {
    op_plant_model pm;
    op_real y[OP_NX];        /**< state at the tick */
    op_real f[OP_NX];        /**< its derivative (with the request held over the tick, once held) */
    op_real jac[9];          /**< Jacobian of the wheel/vehicle block (op_plant_deriv) */
    op_env env;              /**< environment held over the tick (brakes included) */
    op_env env_jac;          /**< environment the cached Jacobian was evaluated in */
    op_plant_out o;          /**< forces, slips and loads at the tick */
    op_real T_req_Nm;        /**< torque request held over the tick that ended (0 before the first) [N m] */
    op_real dt_s, tol_mps, v_max_mps, w_max_radps;
    int32_t substeps, jac_every;
    int32_t jac_age;         /**< ticks since the Jacobian was evaluated */
    int32_t last_steps;      /**< accepted steps of the tick that ended */
    int32_t k;               /**< the tick the state belongs to */
} op_plant_run;

/** Start the plant at x0 (the wheels rolling with zero slip), tick 0; the environment zero. */
void op_plant_run_begin(op_plant_run *pr, const op_vehicle_params *vp, const op_powertrain_params *pt,
                        const op_sim_config *cfg, const op_real x0[OP_NX]);
/** Set the environment of the tick (grade incl. offset [rad], wind [m/s], aero factor, friction scale, the path's
 *  curvature [1/m]). */
void op_plant_run_set_env(op_plant_run *pr, op_real grade_rad, op_real wind_mps, op_real aero_factor,
                          op_real mu_scale, op_real kappa_1pm);
/** 1 where the tick evaluates the Jacobian afresh (the W-method reuses a recent one otherwise). */
int32_t op_plant_run_jac_fresh(const op_plant_run *pr);
/** op_plant_run_jac_fresh without its test of the environment (op_plant_run_env_moved): what it gives where the
 *  environment is the one the last tick held (that tick's test left env_jac equal to it, or refreshed). */
static inline int32_t op_plant_jac_due(int32_t k, int32_t jac_every, int32_t jac_age, int32_t last_steps)
{
    return k == 0 || jac_every <= 1 || jac_age + 1 >= jac_every || last_steps != 1;
}
/** 1 where the environment differs from the one the Jacobian was evaluated in (op_plant_run_jac_fresh's test). */
int32_t op_plant_run_env_moved(const op_plant_run *pr);
/** The bookkeeping and checks of op_plant_run_eval after its right-hand side (f, o and, where @p fresh, jac set). */
op_status op_plant_run_evaluated(op_plant_run *pr, int32_t fresh);
/** Evaluate the plant at the tick (the Jacobian when due) and check the state:
 *  OP_OK, OP_ERR_NONFINITE, OP_ERR_DIVERGED, OP_ERR_WHEEL_LIFT or OP_ERR_OFF_PATH. */
op_status op_plant_run_eval(op_plant_run *pr);
/** The true outputs at the tick, what a sensor stage looks at. */
void op_plant_run_truth(const op_plant_run *pr, op_real t_s, op_truth *tr);
/** sim.torque_steady_init at tick 0: the powertrain starts at the first request (no transient). */
void op_plant_run_start_torque(op_plant_run *pr, op_real T_req_Nm, op_real T_req2_Nm);
/**
 * Hold the actuator's request and brake torques over the tick.
 * @param P_brake_before brake power at the tick with the brakes of the tick that ended [W]
 * @param P_brake_after  brake power at the tick with the new brakes [W]
 */
void op_plant_run_hold(op_plant_run *pr, op_real T_req_Nm, op_real T_req2_Nm, op_real T_brake_f_Nm, op_real T_brake_r_Nm,
                       op_real *P_brake_before, op_real *P_brake_after);
/** Integrate over the tick to the next one (k + 1); returns the accepted steps. */
int32_t op_plant_run_advance(op_plant_run *pr);

/** The plant's columns of a trace row at the tick: t, x, v, a, wheel speeds, hub torque, forces, loads,
 *  friction, slips and the environment (grade, wind, aero factor, friction scale, mu_road). */
void op_trace_row_plant(op_real *row, op_real t_s, const op_plant_run *pr);
/** The loop's columns of a trace row: the reference tracked, what the controller knew, its request and
 *  diagnostics, the driver's pedal and demand, the battery, the brakes held, `saturated` (@p limited).
 *  With op_trace_row_plant and the plant's `error` it fills every column. */
void op_trace_row_loop(op_real *row, const op_tick_io *io, op_real T_req_Nm, int32_t limited);

/** Running accumulators of the metrics (op_sim). */
typedef struct {
    op_real prev[7];   /**< |e|, |T|, |T w|, max(Tw,0), max(-Tw,0), battery power, regen power at the previous tick */
    op_real prev_e2, prev_dT2, integ[7], e2, dT2;
    int64_t n_sat, n_above, n_past_peak, n_jerk, n_mu_above; /**< tick counts of the time metrics (time = count * dt) */
    op_real slip_peak, road_mu_min, road_mu_prev, mu_err_max, slip_after, v_err_max, x_err_max;
    op_real x0, x_last, x_far, rollback, pedal_prev, pedal_travel, a_prev, jerk2, E_brake, P_brake_left, plant_steps;
    int32_t dropped, detected, estimating, k_drop, k_detect;
    op_real M[OP_N_METRICS]; /**< the maxima and finals recorded so far */
} op_metrics_acc;

/**
 * A closed-loop run tick by tick (op_sim_run is begin, then tick and advance to the
 * end). The closed-loop FMU steps it between communication points.
 * Plain data, owned by the caller; it points at the loop, config and profiles it began with.
 */
typedef struct {
    op_plant_run plant;
    op_loop *loop;
    const op_sim_config *cfg;
    const op_profiles *prof;
    op_env_cursors cur;
    op_ref_state rs;
    op_metrics_acc acc;
    op_tick_io io;           /**< the stages' inputs and outputs at the tick */
    int32_t limited;         /**< trace column saturated at the tick */
    op_real e_plant;         /**< the plant's tracking error at the tick */
    int32_t k_end;           /**< last tick evaluated without failure (-1 before the first) */
    op_status status;        /**< OP_OK until a tick fails (the run then stops) */
} op_sim;

/** Check the inputs and start the run at tick 0 (nothing evaluated yet). OP_OK or OP_ERR_BAD_INPUT. */
op_status op_sim_begin(op_sim *s, const op_vehicle_params *vp, const op_powertrain_params *pt, op_loop *loop,
                       const op_sim_config *cfg, const op_profiles *prof, const op_real x0[OP_NX]);
/** Evaluate tick s->plant.k: environment, plant, stages, metrics; a trace row into @p row unless NULL. */
op_status op_sim_tick(op_sim *s, op_real *row);
/** op_sim_tick in its parts, for runs ticked side by side (op_lanes.h): the tick's environment ... */
void op_sim_tick_env(op_sim *s);
/** ... and, after op_plant_run_eval (its status @p eval_status), the stages and the metrics. */
op_status op_sim_tick_loop(op_sim *s, op_status eval_status, op_real *row);
/** Integrate to the next tick (after op_sim_tick returned OP_OK and the run is not at its last tick). */
void op_sim_advance(op_sim *s);
/** The run's metrics over the ticks evaluated so far (a run's final metrics at its end). */
void op_sim_metrics(const op_sim *s, op_real M[OP_N_METRICS]);

/**
 * @brief Run one closed-loop simulation.
 * @param loop    the stages (op_loop.h); their states are reset at the start and
 *                hold the stages' memory at the end (params are not changed)
 * @param x0      initial state; omega and T are overwritten when the runner
 *                initialises them (zero slip, steady torque)
 * @param trace   row-major buffer [rows][OP_N_TRACE] or NULL
 * @param trace_rows capacity of trace in rows
 * @return status (also in res->status)
 */
op_status op_sim_run(const op_vehicle_params *vp, const op_powertrain_params *pt,
                     op_loop *loop, const op_sim_config *cfg,
                     const op_profiles *prof, const op_real x0[OP_NX],
                     op_real *trace, int32_t trace_rows, op_sim_result *res);

/** Name, unit and description of trace column / metric i (NULL if out of range). */
const char *op_trace_name(int32_t i);
const char *op_trace_unit(int32_t i);
const char *op_trace_desc(int32_t i);
const char *op_metric_name(int32_t i);
const char *op_metric_unit(int32_t i);
const char *op_metric_desc(int32_t i);

#ifdef __cplusplus
}
#endif
#endif
