/**
 * @file op_sensors.h
 * @brief Stage `vehicle` (sensor): what a production car measures, seeded and reproducible.
 *
 * - Wheel speeds from toothed encoders: N 2 pi / (teeth S) from the time S spanned by the N whole
 *   tooth periods within the controller tick (N >= 1), timed at two edges with a counter of
 *   resolution `timer_res_s` and a timing jitter (Gaussian, std `encoder_jitter_s` per edge); below
 *   one edge per `encoder_timeout_s` the wheel reads 0.
 * - A longitudinal accelerometer: the body acceleration plus g sin(grade + mount_pitch) (what an
 *   accelerometer on a slope also measures), a constant bias and white noise given as a density
 *   (one-sided, white up to half the sample rate f: std per sample density sqrt(f / 2), f the
 *   accelerometer's rate or, at rate 0, the controller's).
 * - A motor torque estimate: the hub torque times (1 + gain error) plus white noise given as a density
 *   (std per sample density sqrt(f / 2), as the accelerometer's).
 * - Optionally GNSS position and speed at their own rate, `gnss_delay_s` late, with white noise.
 * - Every sensor has its own sample rate (held in between; 0: every tick) and delay.
 * Not measured (NaN): grade, aero force, rear-axle force, front load, the road's friction.
 * The noise comes from a xorshift64* generator in the state (normal numbers by inverting the normal
 * law), seeded by `seed` at every reset:
 * the same seed gives the same run, bit for bit, alone or in a batch.
 */
#ifndef ONEPEDAL_OP_SENSORS_H
#define ONEPEDAL_OP_SENSORS_H

#include "op_stage.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Length of the stage's delay line in controller ticks: a channel can be at most
 *  OP_SENSOR_MAX_DELAY - 1 ticks late (0.511 s at a 1 ms tick, 5.11 s at 10 ms; GNSS latencies of
 *  0.1-0.3 s and bus delays of 10-50 ms fit at any tick from 1 ms). The check refuses a longer
 *  delay; nothing shortens one. 7 doubles a tick: 28 KB of state. */
#define OP_SENSOR_MAX_DELAY 512

#define OP_SENSORS_FIELDS(X)                                                                                 \
    X(int, seed, "sensor.vehicle.seed", "-", 0, 2147483647.0, 0, "", 0, "convention: runs are reproducible; vary it for a study over noise", "", \
      "seed of the vehicle sensors' noise")                    \
    X(real, r_w_m, "vehicle.wheel_radius", "m", 0.05, 2.0, 0, "", OP_NO_DEFAULT, "", "", \
      "wheel radius (for the encoders' edge rate)") \
    X(int, teeth, "sensor.vehicle.teeth", "-", 4, 1000, 0, "", 48, "assumption: a usual ABS tone ring", "", \
      "encoder teeth per wheel revolution")                 \
    X(real, timer_res_s, "sensor.vehicle.timer_resolution", "s", 0.0, 1e-2, 0, "", 1e-06, "assumption: a 1 MHz capture timer", "", \
      "resolution of the encoders' edge timer (0: exact)") \
    X(real, encoder_jitter_s, "sensor.vehicle.encoder_jitter", "s", 0.0, 1e-2, 0, "", 2e-06, "assumption: two timer counts of edge jitter", "", \
      "standard deviation of an encoder edge's timing") \
    X(real, encoder_timeout_s, "sensor.vehicle.encoder_timeout", "s", 0.0, 10.0, OP_OPEN_LO, "", 0.1, "assumption: below one edge per 0.1 s (0.37 m/s with 48 teeth) a wheel reads 0", "", \
      "no encoder edge for this long: the wheel reads 0") \
    X(real, g_mps2, "vehicle.g", "m/s^2", 0.0, 30.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "gravity (the accelerometer measures g sin(grade))") \
    X(real, acc_density, "sensor.vehicle.acc_noise_density", "m/s^2/sqrt(Hz)", 0.0, 1.0, 0, "", 0.007, "assumption: a MEMS part's own 0.1-0.3 mg/sqrt(Hz) plus the body's vibration on the road, 0.7 mg/sqrt(Hz) in all (0.05 m/s^2 per sample at 100 Hz)", "", \
      "accelerometer noise density, one-sided, white up to half the sample rate: std per sample density * sqrt(rate / 2), the rate sensor.vehicle.acc_rate or the controller's") \
    X(real, dt_s, "controller.sample_time", "s", 1e-4, 1.0, 0, "", OP_NO_DEFAULT, "", "", \
      "controller tick (the accelerometer's rate at acc_rate 0)") \
    X(real, acc_bias_mps2, "sensor.vehicle.acc_bias", "m/s^2", -5.0, 5.0, 0, "", 0.02, "assumption: a calibrated MEMS accelerometer (2 mg)", "", \
      "accelerometer bias")               \
    X(real, mount_pitch_rad, "sensor.vehicle.mount_pitch", "rad", -0.2, 0.2, 0, "", 0.0, "assumption: mounted level", "", \
      "accelerometer mounting pitch")  \
    X(real, torque_gain_err, "sensor.vehicle.torque_gain_error", "-", -0.5, 0.5, 0, "", 0.02, "assumption: an inverter's torque estimate to 2 %", "", \
      "relative error of the motor torque estimate") \
    X(int, layout, "powertrain.layout", "-", 0, 2, 0, "fwd,rwd,awd", OP_NO_DEFAULT, "", "", \
      "the driven axles: with a motor on each the rear inverter's torque estimate too (its own noise, the front's gain error and rate)") \
    X(real, torque_density, "sensor.vehicle.torque_noise_density", "N*m/sqrt(Hz)", 0.0, 100.0, 0, "", 0.7071067811865476, "assumption: about 0.2 % of the 2500 N*m range per sample at 100 Hz (5 N*m: 0.71 N*m/sqrt(Hz))", "", \
      "noise density of the torque estimate, one-sided, white up to half the sample rate: std per sample density * sqrt(rate / 2), the rate sensor.vehicle.torque_rate or the controller's") \
    X(real, wheel_rate_hz, "sensor.vehicle.wheel_rate", "Hz", 0.0, 1e5, 0, "", 100.0, "assumption: the ABS unit times the encoders' edges over 10 ms and sends the wheel speeds every 10 ms, whatever the controller's tick (at a tick of 10 ms or longer: every tick)", "", \
      "wheel speed sample rate, held in between (0: every tick)") \
    X(real, wheel_delay_s, "sensor.vehicle.wheel_delay", "s", 0.0, 0.5, 0, "", 0.01, "assumption: one 10 ms bus cycle", "", \
      "wheel speed delay")                  \
    X(real, acc_rate_hz, "sensor.vehicle.acc_rate", "Hz", 0.0, 1e5, 0, "", 0.0, "assumption: the accelerometer arrives every controller tick", "", \
      "accelerometer sample rate, held in between (0: every tick)") \
    X(real, acc_delay_s, "sensor.vehicle.acc_delay", "s", 0.0, 0.5, 0, "", 0.01, "assumption: one 10 ms bus cycle", "", \
      "accelerometer delay")                    \
    X(real, torque_rate_hz, "sensor.vehicle.torque_rate", "Hz", 0.0, 1e5, 0, "", 0.0, "assumption: the torque estimate arrives every controller tick", "", \
      "torque estimate sample rate, held in between (0: every tick)") \
    X(real, torque_delay_s, "sensor.vehicle.torque_delay", "s", 0.0, 0.5, 0, "", 0.01, "assumption: one 10 ms bus cycle", "", \
      "torque estimate delay")            \
    X(real, gnss_rate_hz, "sensor.vehicle.gnss_rate", "Hz", 0.0, 100.0, 0, "", 10.0, "assumption: an automotive GNSS receiver", "", \
      "GNSS update rate (0: no GNSS)")      \
    X(real, gnss_delay_s, "sensor.vehicle.gnss_delay", "s", 0.0, 0.5, 0, "", 0.1, "assumption: an automotive GNSS receiver", "", \
      "GNSS latency")                       \
    X(real, gnss_pos_noise_m, "sensor.vehicle.gnss_position_noise", "m", 0.0, 100.0, 0, "", 0.5, "assumption: an RTK-less receiver in the open", "", \
      "GNSS position noise, standard deviation") \
    X(real, gnss_speed_noise_mps, "sensor.vehicle.gnss_speed_noise", "m/s", 0.0, 10.0, 0, "", 0.05, "assumption: Doppler speed of a GNSS receiver", "", \
      "GNSS speed noise, standard deviation")

typedef struct { OP_SENSORS_FIELDS(OP_STAGE_MEMBER) } op_sensors_params;

typedef struct {
    unsigned long long rng;                 /**< xorshift64* state */
    op_real grade_last, sin_last;           /**< sin(grade + mount_pitch) of the last grade (piecewise constant) */
    int32_t n, head;                        /**< samples held in the delay line, next slot */
    op_real t_s[OP_SENSOR_MAX_DELAY];       /**< delay line: time, both wheel speeds, acceleration + g sin, torque, x, v */
    op_real wf[OP_SENSOR_MAX_DELAY], wr[OP_SENSOR_MAX_DELAY], acc[OP_SENSOR_MAX_DELAY];
    op_real T[OP_SENSOR_MAX_DELAY], x[OP_SENSOR_MAX_DELAY], v[OP_SENSOR_MAX_DELAY];
    op_real T2[OP_SENSOR_MAX_DELAY];        /**< the 'r' hub's torque (a motor on each axle only) */
    op_real gnss_next_s;                    /**< time of the next GNSS fix */
    int64_t gnss_count;                     /**< fixes taken (the next is due at count / rate) */
    int64_t count[3];                       /**< samples taken by the wheels, the accelerometer, the torque estimate */
    op_real next_s[3];                      /**< time of each one's next sample (count / rate) */
    op_real hold[5];                        /**< the held samples: omega_f, omega_r, a, T, T of the 'r' hub */
    op_real gnss_x_m, gnss_v_mps;           /**< the last fix (held) */
    op_real acc_sigma;                      /**< the accelerometer's noise per sample (from its density and rate) */
    op_real torque_sigma;                   /**< the torque estimate's noise per sample (from its density and rate) */
} op_sensors_state;

extern const op_stage op_sensors_stage;

void op_sensors_reset(const op_sensors_params *p, op_sensors_state *s);
void op_sensors_step(const op_sensors_params *p, op_sensors_state *s, const op_truth *in, op_meas *out);
/** Ticks a delay of @p delay_s is at a tick of @p dt_s (rounded to the nearest tick). */
int32_t op_sensors_delay_ticks(op_real delay_s, op_real dt_s);
/** A standard normal number from the stage's generator (inversion of the normal law, Acklam's quantile). */
op_real op_sensors_gauss(op_sensors_state *s);

#ifdef __cplusplus
}
#endif
#endif
