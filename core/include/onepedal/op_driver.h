/**
 * @file op_driver.h
 * @brief Driver stages: what the controller is asked for. `reference` passes the run's reference
 *        (the paper's loop); `pedal-map` turns a one-pedal position into a wheel torque demand.
 *
 * The one-pedal map (`pedal-map`), from the pedal p in [0, 1] and the speed v the car knows:
 * - coast point p0(v) = coast_low + (coast_high - coast_low) min(|v| / coast_speed, 1), a deadband
 *   +-deadband around it gives no torque;
 * - drive above it: T = T_max ((p - p0 - db) / (1 - p0 - db))^drive_exponent;
 * - lift-off regen below it: T = -m r a_regen ((p0 - db - p) / (p0 - db))^regen_exponent, fading
 *   linearly below regen_fade_speed of the driven wheel's rim speed r omega_f towards the grade's
 *   holding torque (::op_pedal_regen_fade_to; 0 on the flat): the car comes to rest on a hill as on the
 *   flat rather than jerking to a stop, and a stopped rotor on the flat gets no torque that would turn
 *   it backwards;
 * - creep: with the pedal at or above the regen side's edge and v < creep_speed, at least
 *   m r creep_accel (1 - v / creep_speed);
 * - hold: on the regen side below hold_speed the map holds the car where it stopped:
 *   T = r m (g sin(grade) - 2 w v - w^2 (x - x_stop)) (w: hold_bandwidth, critically damped; x_stop
 *   the furthest point reached in the hold, so the spring resists rolling back and never pulls back), and on
 *   leaving it keeps at least r m g sin(grade) until the car moves off (hill-start assist);
 * - the demand changes by at most m r jerk_max per second (not in hold, which must act at once); the
 *   regen's fade with the motor's speed acts after it, at once, as an inverter's.
 * Outputs the demand `T_dem_Nm` and no reference (NaN): the controller arbitrates the demand
 * (FCTS bounds it by the friction capacity; `raw` passes it to the motor).
 */
#ifndef ONEPEDAL_OP_DRIVER_H
#define ONEPEDAL_OP_DRIVER_H

#include "op_stage.h"

#ifdef __cplusplus
extern "C" {
#endif

/** The reference driver's curve-speed limit (off by default), as ADAS curve speed control plans it: the friction
 *  the planner may use, mu g (controller.mu_usable), is shared between the curve and a planned deceleration
 *  a_dec (curve_decel) by the friction circle, a_y,max = sqrt((mu g)^2 - a_dec^2); a curve of curvature kappa then
 *  allows v_lim = sqrt(a_y,max / |kappa|), and the speed now may be at most what braking at a_dec reaches v_lim
 *  with: min over the road ahead of sqrt(v_lim(s')^2 + 2 a_dec (s' - s)) (a curvature by position, read from the
 *  car's known position) or v_lim(t') + a_dec (t' - t) (by time). The window ahead is the braking distance from the
 *  reference speed (beyond it no curve can bind); kappa is piecewise linear: read at the window's ends, its knots
 *  and OP_CURVE_SUB points between each two. Where the limit binds the driver asks for it, and out of the curve
 *  the speed comes back to the reference at most at a_dec; with its rate (the change over the tick, within
 *  +-a_dec) as the reference acceleration, and the reference position the
 *  speeds it gives integrate to (trapezoids over the ticks, from the run's x_ref at the first); a speed
 *  reference only.
 *  @note The scan is bounded by OP_CURVE_SCAN_MAX knots per tick (a longer window is cut, the limit then reads
 *  that far only). */
#define OP_REFERENCE_DRIVER_FIELDS(X)                                                                        \
    X(int, curve_speed, "driver.reference.curve_speed", "-", 0, 1, 0, "false,true", 0, "assumption: off, the scenario's reference as it is (the paper's loop); ADAS speed planners limit the speed ahead of a curve", "", \
      "limit the reference speed to what the curves ahead allow (the friction circle's a_y at mu g less the planned deceleration)") \
    X(real, a_dec_mps2, "driver.reference.curve_decel", "m/s^2", 0.0, 10.0, OP_OPEN_LO, "", 2.0, "assumption: a comfortable braking ahead of a curve, below ISO 15622's 3.5 m/s^2 for automatic deceleration", "driver.reference.curve_speed=true", \
      "the deceleration the curve-speed planner brakes at ahead of a curve (and keeps the friction for)") \
    X(real, mu_usable, "controller.mu_usable", "-", 0.0, 1.5, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "driver.reference.curve_speed=true", \
      "the friction the planner may use, shared between the curve and the deceleration") \
    X(real, g_mps2, "vehicle.g", "m/s^2", 0.0, 30.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "gravity") \
    X(int, mode, "mode", "-", 0, 1, 0, "speed,position", OP_NO_DEFAULT, "", "", \
      "what the controller tracks (the curve-speed limit is a speed reference's)")

/** Points read between two breakpoints of the curvature ahead, and the most knots one tick reads. */
#define OP_CURVE_SUB 4
#define OP_CURVE_SCAN_MAX 4096

typedef struct { OP_REFERENCE_DRIVER_FIELDS(OP_STAGE_MEMBER) } op_reference_driver_params;
typedef struct {
    int32_t limited;        /**< 1 while the speed given is below the run's reference (a curve, or coming back) */
    op_real x_ref_m;        /**< the reference position the limited speed integrates to (NaN: none yet) [m] */
    op_real v_out_prev_mps; /**< the reference speed given at the previous tick [m/s] */
} op_reference_driver_state;
extern const op_stage op_reference_driver_stage;

/** The speed the curves ahead allow now (+inf where none binds): op_reference_driver_params' rule over the
 *  curvature @p sg from @p s0 (position [m] or time [s], as sg->by) over @p window [m or s].
 *  @param ay_mps2 the lateral acceleration a curve may take [m/s^2]; @param a_dec_mps2 the planned deceleration */
op_real op_curve_speed_allowed(const op_signal *sg, op_real s0, op_real window, op_real ay_mps2, op_real a_dec_mps2);

#define OP_PEDAL_MAP_FIELDS(X)                                                                               \
    X(real, m_kg, "vehicle.mass", "kg", 0.0, 1e5, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "mass the map scales accelerations with")   \
    X(real, r_w_m, "vehicle.wheel_radius", "m", 0.05, 2.0, 0, "", OP_NO_DEFAULT, "", "", \
      "wheel radius")                              \
    X(real, g_mps2, "vehicle.g", "m/s^2", 0.0, 30.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "gravity (hold on a grade)")             \
    X(real, T_drive_Nm, "powertrain.torque_max", "N*m", 0.0, 2e4, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "wheel torque at full pedal") \
    X(real, a_regen_mps2, "driver.pedal-map.regen_decel", "m/s^2", 0.0, 10.0, 0, "", 2.0, "public descriptions of one-pedal systems: Nissan's e-Pedal decelerates at up to 0.2 g on lift-off (Nissan press material, 2017); 2 m/s^2", "", \
      "pedal map: lift-off deceleration at zero pedal") \
    X(real, p0_lo, "driver.pedal-map.coast_low", "-", 0.0, 1.0, OP_OPEN_LO | OP_OPEN_HI, "", 0.15, "assumption: a short regen travel at low speed, where a light foot holds the car", "", \
      "pedal map: coast point (zero torque) at standstill") \
    X(real, p0_hi, "driver.pedal-map.coast_high", "-", 0.0, 1.0, OP_OPEN_LO | OP_OPEN_HI, "", 0.3, "assumption: the coast point moves out with speed, so that holding a cruise needs a pedal position like a combustion car's", "", \
      "pedal map: coast point from driver.pedal-map.coast_speed on") \
    X(real, v_coast_mps, "driver.pedal-map.coast_speed", "m/s", 0.0, 100.0, OP_OPEN_LO, "", 30.0, "assumption: the coast point is fully out at highway speed", "", \
      "pedal map: speed at which the coast point reaches driver.pedal-map.coast_high") \
    X(real, deadband, "driver.pedal-map.deadband", "-", 0.0, 0.2, 0, "", 0.02, "assumption: two percent of travel either side, so a foot's tremor does not switch drive and regen", "", \
      "pedal map: half-width of the zero-torque band") \
    X(real, gamma_drive, "driver.pedal-map.drive_exponent", "-", 0.2, 5.0, 0, "", 1.5, "assumption: progressive near the coast point, as production maps", "", \
      "pedal map: shape of the drive curve, T_max x^exponent") \
    X(real, gamma_regen, "driver.pedal-map.regen_exponent", "-", 0.2, 5.0, 0, "", 1.0, "assumption: linear lift-off regen", "", \
      "pedal map: shape of the regen curve") \
    X(real, v_fade_mps, "driver.pedal-map.regen_fade_speed", "m/s", 0.0, 30.0, OP_OPEN_LO, "", 2.0, "assumption: the car comes to rest over the last 7 km/h instead of jerking to a stop", "", \
      "pedal map: lift-off regen fades linearly below this") \
    X(real, a_creep_mps2, "driver.pedal-map.creep_accel", "m/s^2", 0.0, 3.0, 0, "", 0.3, "assumption: the creep of an automatic, about 0.3 m/s^2 from rest to a walking pace; 0 switches it off", "", \
      "pedal map: creep acceleration at standstill with the pedal at or above the regen side's edge") \
    X(real, v_creep_mps, "driver.pedal-map.creep_speed", "m/s", 0.0, 10.0, OP_OPEN_LO, "", 1.5, "assumption: about 5 km/h", "", \
      "pedal map: creep fades out at this speed") \
    X(real, v_hold_mps, "driver.pedal-map.hold_speed", "m/s", 0.0, 5.0, OP_OPEN_LO, "", 0.3, "assumption: about 1 km/h, where the regen has faded", "", \
      "pedal map: below this on the regen side the map holds the car") \
    X(real, w_hold_radps, "driver.pedal-map.hold_bandwidth", "rad/s", 0.0, 50.0, OP_OPEN_LO, "", 0.5, "assumption: the hold's damping 2 w matches the regen's fade regen_decel / regen_fade_speed = 1 1/s, so the hold takes over a flat stop without a jump (3 rad/s jumps by 560 N*m); on a 15 % grade it rolls back 2.7 mm", "", \
      "pedal map: bandwidth of the critically damped hold") \
    X(real, jerk_max_mps3, "driver.pedal-map.jerk_max", "m/s^3", 0.0, 1e3, OP_OPEN_LO, "", 2.5, "ISO 15622 (adaptive cruise control) limits the jerk of automatic deceleration to 2.5 m/s^3; taken for the pedal's demand too", "", \
      "pedal map: largest rate of the torque demand, as a jerk")

typedef struct { OP_PEDAL_MAP_FIELDS(OP_STAGE_MEMBER) } op_pedal_map_params;

typedef struct {
    int32_t have;     /**< 1 after the first tick */
    int32_t hold;     /**< 1 while holding the car */
    op_real T_prev_Nm;/**< the last demand (jerk limit) */
    op_real x_stop_m; /**< where the hold began */
} op_pedal_map_state;

extern const op_stage op_pedal_map_stage;

/** One tick of the map on pedal `pedal` (the pedal-map stage's step, for drivers that choose the pedal). */
void op_pedal_map_tick(const op_pedal_map_params *p, op_pedal_map_state *s, const op_driver_input *in, op_real pedal,
                       op_driver_output *out);
/** The pedal at which the map (without its memory) gives torque T at speed v: its inverse, clamped to [0, 1]. */
op_real op_pedal_map_inverse(const op_pedal_map_params *p, op_real T_Nm, op_real v_mps);

/**
 * Stage `pedal-driver`: a driver who follows the run's speed reference (a drive cycle) with the one
 * pedal, as the longitudinal drivers of the commercial vehicle-dynamics blocksets: it reads the
 * reference `preview` ahead, asks for the acceleration that closes the previewed speed error over
 * the preview, (v_ref(t + preview) - v) / preview, plus an integral of the speed error (gain ki,
 * conditional integration while the pedal is not at an end), and the force of the resistances it
 * knows (rear axle, aero, grade: what the controller's net force uses); the torque through the map's
 * inverse gives the pedal, which then goes through the map (coast point, deadband, jerk limit, creep,
 * hold, fade). The controller gets the map's demand and the reference (the tracking metrics compare
 * with it).
 * @note It evaluates the reference ahead of time (a planner's trajectory the driver can see).
 */
#define OP_PEDAL_DRIVER_FIELDS(X)                                                                            \
    X(real, preview_s, "driver.pedal-driver.preview", "s", 0.0, 10.0, OP_OPEN_LO, "", 1.0, "assumption: a driver reads a speed trace about a second ahead, as the longitudinal drivers of the commercial blocksets do", "", \
      "pedal driver: how far ahead it reads the speed reference (the previewed error is closed over this time)") \
    X(real, ki_ps2, "driver.pedal-driver.ki", "1/s^2", 0.0, 100.0, 0, "", 0.2, "assumption: removes a steady error (a grade, a wrong resistance) in about 5 s without overshoot at the preview's 1/s", "", \
      "pedal driver: integral gain on the speed error")

typedef struct {
    op_pedal_map_params map; /**< the map's rows (OP_PEDAL_MAP_FIELDS) */
    OP_PEDAL_DRIVER_FIELDS(OP_STAGE_MEMBER)
} op_pedal_driver_params;

typedef struct {
    op_pedal_map_state map;
    op_ref_state rs;   /**< the reference read ahead */
    op_real I_mps2;    /**< the integral term */
} op_pedal_driver_state;

extern const op_stage op_pedal_driver_stage;

/** ::op_field initializer of a map row inside another driver's params (member `map`). */
#define OP_STAGE_MAP_FIELD(type, name, key, unit, lo, hi, open, choices, def, source, when, desc) \
    {#name, key, unit, OP_FTYPE_##type, lo, hi, open, choices, desc, def, source, when, offsetof(OP_PARAMS_TYPE, map.name)},

/** The map's demand at pedal p and car speed v, without its memory (no hold, creep, jerk limit or
 *  fade) [N m]. */
op_real op_pedal_map_torque(const op_pedal_map_params *p, op_real pedal, op_real v_mps);
/** A regenerative demand T < 0 opposing the rotor's turning and faded below regen_fade_speed of the
 *  driven wheel's rim speed r omega_f [m/s]; a drive demand unchanged [N m]. On the flat (the map's
 *  tick uses ::op_pedal_regen_fade_to with the grade's torque). */
op_real op_pedal_regen_fade(const op_pedal_map_params *p, op_real T_Nm, op_real v_wheel_mps);
/** The fade on a grade: the demand fades from T to T_ref = min(max(T_grade, T), max(T_grade, 0)), the
 *  grade's holding torque m r g sin(grade) where the demand asks to stop against it, 0 on the flat, T
 *  itself where it asks less than a downhill needs: T_ref + sign(v_w) (T - T_ref) min(abs(v_w) / v_fade, 1). */
op_real op_pedal_regen_fade_to(const op_pedal_map_params *p, op_real T_Nm, op_real v_wheel_mps, op_real T_grade_Nm);
/** The coast point p0(v) [-]. */
op_real op_pedal_coast_point(const op_pedal_map_params *p, op_real v_mps);

#ifdef __cplusplus
}
#endif
#endif
