/**
 * @file op_observer.h
 * @brief Stage `observer` (estimator): what the controller needs, from what a car measures
 *        (the `vehicle` sensor), and the friction estimate of the `friction` estimator.
 *
 * - Speed, grade and accelerometer bias: a Kalman filter on x = [v, s, b], s = g sin(grade) (with
 *   whatever road load the model does not know, per unit mass: wind, a wrong mass), b the
 *   accelerometer's bias (and its mounting pitch, g sin(pitch)). The accelerometer drives the
 *   prediction, dv/dt = a_meas - s - b, with its noise density (white up to half the tick rate:
 *   a velocity variance density^2 dt / 2 per tick); s and b are random walks (grade_walk, bias_walk).
 *   Measurements:
 *   - the rear wheels, v = r omega_r, while they roll freely, and, where present, the GNSS speed
 *     (compared with the estimate gnss_delay back). A wheel speed is a vehicle speed only while the
 *     wheel carries no torque: as production ABS/ESC reference-speed estimators do (Kobayashi, Cheok
 *     and Watanabe, "Estimation of absolute vehicle speed using fuzzy logic rule-based Kalman filter",
 *     ACC 1995: the wheel measurement is dropped while slip is detected and the accelerometer carries
 *     the estimate), the rear wheel is not used while its brakes act (the brake system's own pressure,
 *     above free_wheel_torque) and for wheel_settle after. (An innovation gate was tried and
 *     dropped: it also rejects the wheel when the grade changes faster than the filter's walk, and the
 *     estimate then drifts.) The speed's variance grows meanwhile with the accelerometer's noise and
 *     the grade's walk. With a motor on each axle (powertrain.layout = "awd") no wheel rolls free: each
 *     axle's wheel is a measurement while its hub torque asks little of its load (|T_hub| / (r F_z) at
 *     most free_wheel_mu, the least road: the tire then stays in its linear range on any road) and
 *     wheel_settle after, with the slip that utilisation can cause on the least road
 *     (v |T_hub| / (r F_z B C free_wheel_mu)) added to its noise. While the axles drive or brake harder
 *     the accelerometer (and the GNSS) carries the speed, as through an ABS event;
 *   - noise as densities (white up to half the tick rate: a variance density^2 / (2 dt) per sample),
 *     so the filter weighs a second of samples the same at any tick;
 *   - the powertrain model (estimator.observer.powertrain_model): with the wheels rolling with the car
 *     (d omega/dt = (dv/dt)/r, |slip_f| <= model_slip_gate), Eqs 1 and 3 give the specific force
 *     the accelerometer should read, u = (T_hub/r - rolling resistance - aero) / m minus the wheels'
 *     share k = 2 J / (r^2 m) of the acceleration. Its residual y = a_meas - u measures
 *     z = y + k a_meas = (1 + k) b + k s (exactly, for the model's plant), which tells the bias apart
 *     from the grade: without it only s + b is observable and the bias reads as grade
 *     (0.02 m/s^2 is 0.12 deg). The accelerometer's noise in the prediction and in z is taken as
 *     independent (it is not: a small approximation).
 * - Acceleration a = a_meas - s - b; grade asin(s / g).
 * - Position: the integral of the speed from initial.x0, pulled towards each GNSS fix (delay-compensated).
 * - Aero force 0.5 rho Cd A v|v| (no wind is known), axle loads of Eqs 4-5 at the estimated grade,
 *   aero force and acceleration, the free rear wheel's rolling resistance as its force.
 * - mu_hat and mu_conf: the friction fit of op_friction.h on the estimated speed and the model loads. The
 *   fit does not update while the speed is too uncertain to tell the slip (sqrt(P_vv) / |v| above
 *   fit_slip_std): mu_hat holds its last value and mu_conf is the fit's own times
 *   1 / (1 + (slip std / fit_slip_std)^2), so a controller sees that the estimate is not being
 *   confirmed.
 */
#ifndef ONEPEDAL_OP_OBSERVER_H
#define ONEPEDAL_OP_OBSERVER_H

#include "op_friction.h"

#ifdef __cplusplus
extern "C" {
#endif

#define OP_OBSERVER_FIELDS(X)                                                                                \
    X(real, m_kg, "vehicle.mass", "kg", 0.0, 1e5, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "model mass")                               \
    X(real, lf_m, "vehicle.lf", "m", 0.0, 10.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "model CG to front axle")                     \
    X(real, lr_m, "vehicle.lr", "m", 0.0, 10.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "model CG to rear axle")                      \
    X(real, h_cg_m, "vehicle.h_cg", "m", 0.0, 5.0, 0, "", OP_NO_DEFAULT, "", "", \
      "model CG height")                                  \
    X(real, h_a_m, "vehicle.h_a", "m", 0.0, 10.0, 0, "", OP_NO_DEFAULT, "", "", \
      "model height of the aero force")                     \
    X(real, cd, "vehicle.cd", "-", 0.0, 3.0, 0, "", OP_NO_DEFAULT, "", "", \
      "model drag coefficient")                                   \
    X(real, area_m2, "vehicle.area", "m^2", 0.0, 20.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "model frontal area")                   \
    X(real, rho_kgpm3, "vehicle.rho", "kg/m^3", 0.0, 2.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "model air density")                 \
    X(real, g_mps2, "vehicle.g", "m/s^2", 0.0, 30.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "gravity")                               \
    X(real, x0_m, "initial.x0", "m", -1e7, 1e7, 0, "", OP_NO_DEFAULT, "", "", \
      "position the integration starts from")                \
    X(real, acc_density, "estimator.observer.acc_noise_density", "m/s^2/sqrt(Hz)", 0.0, 1.0, OP_OPEN_LO, "", 0.007, "assumption: sensor.vehicle.acc_noise_density's default", "", \
      "observer: accelerometer noise density the filter assumes") \
    X(real, grade_walk, "estimator.observer.grade_walk", "m/s^2/sqrt(s)", 0.0, 100.0, OP_OPEN_LO, "", 0.2, "assumption: follows the paper's 11 deg grade step to 90 % in 0.27 s, keeping peak |mu_f| below 0.47 there; 0.3 takes 0.23 s and lets more encoder noise into the torque (docs/model.md, the observer's tuning)", "", \
      "observer: random walk of g sin(grade) (the grade changing; also takes road loads the model does not know, per unit mass)") \
    X(real, bias_walk, "estimator.observer.bias_walk", "m/s^2/sqrt(s)", 0.0, 100.0, OP_OPEN_LO, "", 0.001, "assumption: a MEMS bias drifts over minutes (temperature), not seconds", "estimator.observer.powertrain_model=true", \
      "observer: random walk of the accelerometer's bias") \
    X(real, bias_prior_std, "estimator.observer.bias_prior_std", "m/s^2", 0.0, 10.0, OP_OPEN_LO, "", 0.05, "assumption: a calibrated MEMS accelerometer, within 5 mg", "estimator.observer.powertrain_model=true", \
      "observer: standard deviation of the bias before the first sample") \
    X(int, use_model, "estimator.observer.powertrain_model", "-", 0, 1, 0, "false,true", 0, "measured (docs/model.md, the observer's tuning): with the torque estimate's 2 % gain error and the unknown gusts of the paper's maneuvers the model tells the bias no better than it is", "", \
      "observer: measure the accelerometer's bias with the powertrain model (Eqs 1, 3 with the torque estimate); false: the bias reads as grade") \
    X(real, model_force_density, "estimator.observer.model_force_noise_density", "N/sqrt(Hz)", 0.0, 1e4, OP_OPEN_LO, "", 14.142135623730951, "assumption: the torque estimate's 2 % of a few hundred N*m over r_w, an unknown wind of a few m/s, a mass known to a few %: about 100 N per sample at 100 Hz", "estimator.observer.powertrain_model=true", \
      "observer: noise density of the powertrain model's net force (a variance density^2 / (2 dt) per tick)") \
    X(real, model_slip_gate, "estimator.observer.model_slip_gate", "-", 0.0, 1.0, OP_OPEN_LO, "", 0.03, "assumption: well below the tire's peak slip (0.069 for B 25, C 1.5), where the wheel rolls with the car", "estimator.observer.powertrain_model=true", \
      "observer: largest |slip_f| at which the powertrain model is used") \
    X(real, wheel_density, "estimator.observer.wheel_speed_noise_density", "m/s/sqrt(Hz)", 0.0, 1.0, OP_OPEN_LO, "", 0.0028284271247461905, "assumption: the rear wheels' speed through sensor.vehicle.teeth encoders and the rear slip, 0.02 m/s per sample at 100 Hz", "", \
      "observer: noise density of r omega_r as a speed measurement (a variance density^2 / (2 dt) per tick)") \
    X(real, free_wheel_torque_Nm, "estimator.observer.free_wheel_torque", "N*m", 0.0, 1e4, 0, "", 20.0, "assumption: about the rear axle's rolling resistance torque; on ice (D 0.15) 20 N*m of brake slips the wheel by about 0.2 % of the speed (slope B C D)", "", \
      "observer: above this rear friction-brake torque the rear wheel is not a speed measurement (the brake system's own pressure)") \
    X(real, free_wheel_mu, "estimator.observer.free_wheel_mu", "-", 0.0, 1.0, OP_OPEN_LO, "", 0.05, "assumption: estimator.friction.mu_lo's default, the least road (about 0.05): an axle asked for no more rolls within the tire's linear range on any road, its slip below 1 / (B C) (0.027 for B 25, C 1.5)", "powertrain.layout=awd", \
      "observer: with a motor on each axle, an axle's wheel is a speed measurement while its torque asks no more than this of its load (|T_hub| / (r F_z)); its slip, up to that utilisation over B C free_wheel_mu, adds to its variance") \
    X(real, wheel_settle_s, "estimator.observer.wheel_settle", "s", 0.0, 10.0, 0, "", 0.3, "assumption: a released wheel spins back up to the car's speed within a few tenths of a second (an ABS cycle is about 0.1 s)", "", \
      "observer: the rear wheel is used again this long after its brakes release") \
    X(real, fit_slip_std, "estimator.observer.fit_slip_std", "-", 0.0, 1.0, OP_OPEN_LO, "", 0.01, "assumption: a seventh of the tire's peak slip (0.069 for B 25, C 1.5): beyond it the slip the fit reads is more speed error than slip", "", \
      "observer: the friction fit holds while the slip's standard deviation (the speed's over |v|) is above this; mu_conf falls with it") \
    X(real, gnss_speed_noise_mps, "sensor.vehicle.gnss_speed_noise", "m/s", 0.0, 10.0, 0, "", OP_NO_DEFAULT, "", "", \
      "GNSS speed noise the filter assumes") \
    X(real, gnss_delay_s, "sensor.vehicle.gnss_delay", "s", 0.0, 0.5, 0, "", OP_NO_DEFAULT, "", "", \
      "GNSS latency the filter compensates")  \
    X(real, gnss_pos_gain, "estimator.observer.gnss_position_gain", "-", 0.0, 1.0, 0, "", 0.2, "assumption: a fix moves the integrated position a fifth of the way", "", \
      "observer: share of a GNSS position innovation taken per fix") \
    X(real, warmup_s, "estimator.observer.warmup", "s", 0.0, 100.0, 0, "", 0.5, "assumption: the speed filter settles from its first guess within half a second", "", \
      "observer: the friction fit starts this long after the first sample")

typedef struct {
    op_friction_params fr;  /**< the friction fit's rows (OP_FRICTION_FIELDS) */
    OP_OBSERVER_FIELDS(OP_STAGE_MEMBER)
} op_observer_params;

typedef struct {
    int32_t have;          /**< 1 after the first sample */
    op_real t_prev_s;
    op_real x[3];          /**< the filter's v [m/s], s = g sin(grade) [m/s^2], b = bias [m/s^2] */
    op_real P[9];          /**< its covariance, row-major */
    op_real x_m;           /**< integrated position [m] */
    op_real gnss_x_prev;   /**< the last GNSS fix seen (a new one differs) */
    op_real t0_s;          /**< time of the first sample */
    op_real ka, c_lt, kf, kr, kfs, krs; /**< model constants, set by reset: 0.5 rho Cd A; m h / L; m g lr / L, m g lf / L; m h g / L twice */
    op_real kw;            /**< 2 J / (r^2 m): the wheels' share of the acceleration */
    op_real t_brake_s;     /**< last time the 'r' axle's wheel was not free: its brakes above free_wheel_torque, or with
                                a motor on each axle its utilisation above free_wheel_mu (-inf: never) */
    op_real t_busy_f_s;    /**< with a motor on each axle, the same for the 'f' axle (-inf: never) */
    int32_t wheel_used;    /**< 1 when the last tick used a wheel (bit 0: the 'r' axle's, bit 1: the 'f' axle's) */
    op_friction_state fr;  /**< the friction fit */
} op_observer_state;

extern const op_stage op_observer_stage;

void op_observer_reset(const op_observer_params *p, op_observer_state *s);
void op_observer_step(const op_observer_params *p, op_observer_state *s, const op_meas *in, op_knowledge *out);

#ifdef __cplusplus
}
#endif
#endif
