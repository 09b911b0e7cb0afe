/**
 * @file op_stage.h
 * @brief Stages of the control loop (the paper's Fig. 7): one interface per
 *        role, one descriptor per stage kind, one field table per stage.
 *
 *     plant truth --sensor--> measurements --estimator--> knowledge
 *     knowledge + reference --controller--> torque request (+ diagnostics)
 *     torque request --actuator--> applied torque (held over the tick)
 *
 * A stage kind is a descriptor (::op_stage): its name, its role, its field
 * table (name, scenario key, unit, valid range), the size of its params and
 * state, and its reset and step functions. The registry (op_loop.h) lists
 * them; a name it does not list is refused.
 *
 * A field table is an X-macro with one row per parameter:
 *
 *     X(type, name, key, unit, lo, hi, open, choices, def, source, when, desc)
 *
 * - type: `real` (::op_real) or `int` (int32_t, a whole number; with choices
 *   an index into them);
 * - name: the C member, with its unit in the name where it has one;
 * - key: the scenario key the Python layer fills it from ("controller.fc.K",
 *   "vehicle.mass*controller.model_mass_factor" for a product);
 * - lo, hi, open: valid range, open = OP_OPEN_LO | OP_OPEN_HI for excluded ends;
 * - choices: "" or the comma-separated names of an int field's values;
 * - def, source: the default of the key and where it comes from ("Table 1", "paper Sec. 4",
 *   "assumption: why"), where the row owns its key (the key lies in the stage's own role's table); a
 *   row that reads a key another table owns (a vehicle parameter, a product of keys, a sensor's delay
 *   the observer reads) has `OP_NO_DEFAULT, ""`. For an int field with choices the default is the
 *   index of its choice; "false,true" choices make a flag;
 * - when: "" or the conditions under which the stage reads the row (`controller.slip_feedback=capacity`,
 *   `mode=position`, `actuator.motor.brake_torque_max>0`, `@demand`; joined by ';'; `|gloss` after one says what
 *   its failing means, "no friction brakes"), for the warnings only: the core fills and checks every row;
 * - desc: one line, the key's description for the user.
 *
 * The same table generates the params struct (::OP_STAGE_MEMBER), the
 * descriptor's ::op_field array (::OP_STAGE_FIELD), hence the binding's key
 * list, the range check of the core, the Python fill, and the scenario schema's
 * stage sections: their keys, units, ranges, defaults, sources and descriptions
 * are generated from the registry (onepedal.schema). See docs/extending.md.
 *
 * ECU part: needs only op_types.h.
 */
#ifndef ONEPEDAL_OP_STAGE_H
#define ONEPEDAL_OP_STAGE_H

#include <math.h>
#include <stddef.h>

#include "op_signal.h"
#include "op_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Roles of the loop. A tick runs sensor, estimator, driver, controller, actuator (the driver was
 *  added last: its number is not its place). */
typedef enum {
    OP_ROLE_SENSOR = 0,
    OP_ROLE_ESTIMATOR = 1,
    OP_ROLE_CONTROLLER = 2,
    OP_ROLE_ACTUATOR = 3,
    OP_ROLE_DRIVER = 4,
    OP_N_ROLES = 5
} op_role;

/** Type of a field. */
typedef enum { OP_FIELD_REAL = 0, OP_FIELD_INT = 1 } op_field_type;

/** Open ends of a field's range. */
enum { OP_OPEN_LO = 1, OP_OPEN_HI = 2 };

/** One parameter of a stage (a row of its field table). */
typedef struct {
    const char *name;    /**< C member name */
    const char *key;     /**< scenario key it is filled from */
    const char *unit;    /**< SI unit ("-" dimensionless) */
    int32_t type;        /**< ::op_field_type */
    op_real lo, hi;      /**< valid range */
    int32_t open;        /**< OP_OPEN_LO | OP_OPEN_HI */
    const char *choices; /**< "" or comma-separated names of an int field's values */
    const char *desc;    /**< one line */
    op_real def;         /**< default of the key (choice: its index), ::OP_NO_DEFAULT where the row only reads it */
    const char *source;  /**< where the default comes from ("" where the row only reads the key) */
    const char *when;    /**< "" or when the stage reads the row at all: conditions joined by ';' (all must hold),
                              each `key=v1,v2` (a choice or flag among these), `key>0`, or `@cap` (a stage of the
                              loop gives capability cap); the "has no effect" warnings read it */
    size_t offset;       /**< offset of the member in the params struct */
} op_field;

/** The default of a row that reads a key another table owns (see the file comment). */
#define OP_NO_DEFAULT NAN

/* ---- generators for field tables (see the file comment) ---- */
#define OP_CTYPE_real op_real
#define OP_CTYPE_int int32_t
#define OP_FTYPE_real OP_FIELD_REAL
#define OP_FTYPE_int OP_FIELD_INT
/** Struct member of a field row. */
#define OP_STAGE_MEMBER(type, name, key, unit, lo, hi, open, choices, def, source, when, desc) OP_CTYPE_##type name;
/** ::op_field initializer of a row; OP_PARAMS_TYPE names the params struct. */
#define OP_STAGE_FIELD(type, name, key, unit, lo, hi, open, choices, def, source, when, desc) \
    {#name, key, unit, OP_FTYPE_##type, lo, hi, open, choices, desc, def, source, when, offsetof(OP_PARAMS_TYPE, name)},

/** Vehicle signals a sensor sees, reports and an estimator passes on:
 *  X(name, unit, desc). One list for the three structs below. The axle channels are the loop's axle frame:
 *  'f' is the driven axle, 'r' the free one (the car's front and rear on the paper's front-driven car, the
 *  other way round where the powertrain drives the rear: op_ctrl_input.driven_rear, docs/model.md). */
#define OP_VEHICLE_SIGNALS(X)                                                        \
    X(t_s, "s", "time of the sample")                                                \
    X(x_m, "m", "position")                                                          \
    X(v_mps, "m/s", "vehicle speed")                                                 \
    X(omega_f_radps, "rad/s", "front axle wheel speed")                              \
    X(omega_r_radps, "rad/s", "rear axle wheel speed")                               \
    X(a_mps2, "m/s^2", "vehicle acceleration")                                       \
    X(T_hub_Nm, "N*m", "torque at the front hub: the powertrain's less the front friction brake's (its pressure sensor)") \
    X(grade_rad, "rad", "road slope, positive uphill")                               \
    X(Fa_N, "N", "aero force (not measurable: ideal sensing only)")                  \
    X(Fx_r_N, "N", "rear axle longitudinal force less its friction brake's B_r/r: the free-rolling resistance (not measurable: ideal sensing only)") \
    X(Fz_f_N, "N", "front axle load (not measurable: ideal sensing only)")           \
    X(mu_peak, "-", "peak friction the road offers the front tire, D*mu_scale (not measurable: ideal sensing only)") \
    X(T_brake_r_Nm, "N*m", "magnitude of the rear friction brakes' torque (>= 0; the brake system's own pressure sensor)") \
    X(T_hub_r_Nm, "N*m", "torque at the 'r' axle's hub: its motor's (a motor on each axle; the inverter's estimate) less its friction brake's") \
    X(Fz_r_N, "N", "the 'r' axle's load (not measurable: ideal sensing only)")           \
    X(kappa_1pm, "1/m", "curvature of the path at the car (the navigation map's at its position; 0 on a straight road)") \
    X(Fy_f_N, "N", "lateral force on the 'f' axle (ideal sensing: the plant's; the observer's from kappa and its speed; NaN: unknown)") \
    X(Fy_r_N, "N", "lateral force on the 'r' axle (as Fy_f_N)")                       \
    X(mu_hat, "-", "estimated peak friction of the front axle (an estimator's output; NaN without one)") \
    X(mu_conf, "-", "confidence of mu_hat in [0, 1] (an estimator's output; NaN without one)")

#define OP_SIGNAL_MEMBER(name, unit, desc) op_real name;
/** True plant outputs at a tick (the sensor's input). */
typedef struct { OP_VEHICLE_SIGNALS(OP_SIGNAL_MEMBER) } op_truth;
/** What the sensors report (the estimator's input). */
typedef struct { OP_VEHICLE_SIGNALS(OP_SIGNAL_MEMBER) } op_meas;
/** What the controller knows (the estimator's output). */
typedef struct { OP_VEHICLE_SIGNALS(OP_SIGNAL_MEMBER) } op_knowledge;
#undef OP_SIGNAL_MEMBER

/** Driver input: knowledge, the run's reference and its pedal profile. */
typedef struct {
    op_knowledge k;        /**< what the vehicle knows at the tick */
    op_real x_ref_m;       /**< the run's reference position [m] */
    op_real v_ref_mps;     /**< the run's reference speed [m/s] */
    op_real a_ref_mps2;    /**< the run's reference acceleration [m/s^2] */
    op_real pedal;         /**< the pedal profile's position in [0, 1] (NaN: the run has none) */
    op_real dt_s;          /**< controller sample time [s] */
    const op_reference *ref; /**< the run's reference, for a driver who reads it ahead (NULL: none) */
    const op_signal *curv;   /**< the path's curvature, for a driver who reads the road ahead (the map's horizon;
                                  NULL: a straight road) */
} op_driver_input;

/** Driver output: what the controller is asked for. */
typedef struct {
    op_real x_ref_m, v_ref_mps, a_ref_mps2; /**< the reference the controller tracks (NaN: none; the
                                                 tracking metrics are then 0) */
    int32_t demand;        /**< 1: the controller arbitrates T_dem_Nm; 0: it tracks the reference */
    op_real T_dem_Nm;      /**< wheel torque the driver demands (NaN without a demand) [N m] */
    op_real pedal;         /**< pedal position the demand comes from (NaN: no pedal) [-] */
    int32_t hold;          /**< 1 while the driver asks for the car to be held at standstill (an actuator with
                                friction brakes may hold it with them); the loop presets 0 */
} op_driver_output;

/** Controller input: knowledge, reference, and the loop's own history. */
typedef struct {
    op_knowledge k;        /**< what the vehicle knows at the tick */
    op_real x_ref_m;       /**< reference position [m] */
    op_real v_ref_mps;     /**< reference speed [m/s] */
    op_real a_ref_mps2;    /**< reference acceleration [m/s^2] */
    int32_t demand;        /**< 1: arbitrate T_dem_Nm (a driver's demand); 0 (a zeroed input): track the reference */
    op_real T_dem_Nm;      /**< the driver's wheel torque demand when demand = 1 [N m] */
    op_real T_applied_Nm;  /**< torque request the actuator applied at the previous tick (0 at the first) [N m]: what an anti-windup law needs */
    op_real dt_s;          /**< controller sample time [s] */
    int32_t brake_rear;    /**< 1 where the actuator can brake the free axle with friction brakes (its
                                OP_CAP_BRAKE_REAR): a law may then ask it for braking (T_rear_Nm) */
    int32_t driven_rear;   /**< 1 where the actuator's motor drives the car's rear axle (its OP_CAP_DRIVE_REAR:
                                powertrain.layout = "rwd"): the loop's 'f' channels are then the rear axle's and its
                                'r' channels the front's (the loop's axle frame, docs/model.md); 0 on the paper's car */
    int32_t drive_both;    /**< 1 where a motor drives each axle (its OP_CAP_DRIVE_BOTH: powertrain.layout = "awd"): the
                                'f' axle is the front, and T_rear_Nm asks the rear axle's motor (any sign), its
                                friction brake taking what the motor cannot brake */
} op_ctrl_input;

/** Controller output: the request and named diagnostics (trace columns).
 *  A law fills the diagnostics that apply to it and NaN the others. */
typedef struct {
    op_real T_req_Nm;   /**< torque request (before the actuator's limits) [N m] */
    op_real Fxf_cmd_N;  /**< front force the law asks for [N] */
    op_real Fmax_N;     /**< force bound the law used (FCTS: mu_usable F_zf) [N] */
    op_real F_N;        /**< net force F = -F_xr + F_a + m g sin(theta) + m a_ref [N] */
    op_real gain_N;     /**< gain actually used: m K (speed) or m K2 (position) [N] */
    op_real error;      /**< tracking error the law acted on, from what it knows: v - v_r [m/s] or x - x_r [m]
                             (trace column error_known; the metrics use the plant's own error) */
    int32_t saturated;  /**< 1 when the law itself saturated */
    op_real T_rear_Nm;  /**< torque the law asks of the free axle ('r'): its friction brakes' (<= 0), or with a motor on
                             each axle (drive_both) the rear axle's torque, motor first; the loop presets 0 (a law for
                             the driven axle only), NaN with a motor on each axle (the actuator then shares T_req_Nm
                             between its motors) [N m] */
    op_real Fmax_r_N;   /**< force bound of the rear axle (FCTS: the same friction times its F_zr); the loop
                             presets NaN (no bound) [N] */
} op_ctrl_output;

/** Actuator input. */
typedef struct {
    op_real T_req_Nm;       /**< controller's request [N m] */
    op_real omega_f_radps;  /**< motor-side wheel speed, the inverter's own measurement [rad/s] */
    op_real T_hub_Nm;       /**< torque the powertrain delivers now (the inverter's own, exact) [N m] */
    op_real dt_s;           /**< controller sample time [s] */
    op_real omega_r_radps;  /**< rear wheel speed (the brake system's own measurement) [rad/s] */
    op_real T_rear_Nm;      /**< the law's rear friction-brake request (<= 0) [N m] */
    op_real Fmax_f_N;       /**< the law's front force bound (NaN: none; brakes then know no friction) [N] */
    op_real Fmax_r_N;       /**< the law's rear force bound (NaN: none) [N] */
    int32_t hold;           /**< 1 while the driver asks for a hold at standstill */
    op_real T_hub2_Nm;      /**< torque the rear motor of an all-wheel-drive car delivers now (0 with one motor) [N m] */
} op_act_input;

/** Actuator output. */
typedef struct {
    op_real T_Nm;       /**< torque request applied to the powertrain, held over the tick [N m] */
    int32_t clipped;    /**< 1 when the actuator changed the request */
    op_real P_batt_W;   /**< power drawn from the battery now, T_hub omega_f through the losses plus auxiliaries
                             (negative: charging) [W]; an actuator without a motor model gives T_hub omega_f */
    op_real P_regen_W;  /**< power regeneration puts into the battery now (>= 0) [W] */
    op_real soc;        /**< battery state of charge [-]; NaN without a battery model */
    op_real T_brake_f_Nm;/**< friction brake torque on the front axle, held over the tick (>= 0, it opposes
                              the rotation); the loop presets 0 (no brakes) [N m] */
    op_real T_brake_r_Nm;/**< the same on the rear axle [N m] */
    op_real T2_Nm;      /**< torque request applied to an all-wheel-drive car's rear motor, held over the tick; the loop
                             presets 0 (one motor) [N m] */
} op_act_output;

/** Step functions, one signature per role (params and state are the stage's own structs). */
typedef void (*op_sensor_step_fn)(const void *params, void *state, const op_truth *in, op_meas *out);
typedef void (*op_estimator_step_fn)(const void *params, void *state, const op_meas *in, op_knowledge *out);
typedef void (*op_controller_step_fn)(const void *params, void *state, const op_ctrl_input *in, op_ctrl_output *out);
typedef void (*op_actuator_step_fn)(const void *params, void *state, const op_act_input *in, op_act_output *out);
typedef void (*op_driver_step_fn)(const void *params, void *state, const op_driver_input *in, op_driver_output *out);

/** Descriptor of a stage kind. Exactly the step of its role is set. */
typedef struct {
    const char *name;      /**< registry name ("fcts", "torque-limit") */
    int32_t role;          /**< ::op_role */
    const char *summary;   /**< one line for docs and listings */
    const op_field *fields;/**< field table (NULL when n_fields = 0) */
    int32_t n_fields;
    size_t params_size;    /**< sizeof the params struct */
    size_t state_size;     /**< sizeof the state struct */
    /** Cross-field check beyond the ranges, the tick included (NULL: none); OP_OK or OP_ERR_BAD_INPUT.
     *  On a refusal it sets *why (when why is not NULL) to a static sentence that names the scenario key
     *  and the reason ("sensor.vehicle.gnss_delay: longer than the delay line holds at this tick"). */
    int32_t (*check)(const void *params, const char **why);
    void (*reset)(const void *params, void *state);
    op_sensor_step_fn sensor;
    op_estimator_step_fn estimator;
    op_controller_step_fn controller;
    op_actuator_step_fn actuator;
    op_driver_step_fn driver;  /**< so that the other roles' initializers need not name it */
    /** What the stage gives the rest of the loop with these params (NULL: nothing beyond its role's
     *  interface): a mask of the OP_CAP_ bits. The loop tells the controller whether the actuator brakes
     *  the rear axle (op_ctrl_input.brake_rear). */
    int32_t (*caps)(const void *params);
    /** What the stage needs another stage of the loop to give with these params (NULL: nothing): a mask of
     *  the OP_CAP_ bits. Where it needs something, it sets *why (when why is not NULL) to a static sentence
     *  that names the scenario key and what is missing; op_loop_check_why refuses a loop that lacks it. */
    int32_t (*needs)(const void *params, const char **why);
} op_stage;

/** Capabilities: what a stage gives the loop beyond its role's interface (op_stage.caps) and what a stage
 *  needs of the others (op_stage.needs). The registry is their one list: the scenario's checks, the warnings
 *  and the docs read them from it (onepedal.stages). */
enum {
    OP_CAP_BRAKE_REAR = 1, /**< actuator: friction brakes on the free axle the law may ask for (the rear axle on
                                the paper's front-driven car) */
    OP_CAP_DEMAND = 2,     /**< driver: demands a wheel torque (the controller arbitrates it) and may ask for a hold */
    OP_CAP_MU_HAT = 4,     /**< estimator: the road's peak friction and its confidence (mu_hat, mu_conf) */
    OP_CAP_STATE = 8,      /**< estimator: speed, grade, forces and loads from the channels a car measures */
    OP_CAP_DRIVE_REAR = 16, /**< actuator: its motor drives the rear axle (powertrain.layout = "rwd"); the runner
                                checks the plant's layout is the same */
    OP_CAP_DRIVE_BOTH = 32 /**< actuator: a motor on each axle (powertrain.layout = "awd"), the second on the rear */
};
/** Number of OP_CAP_ bits. */
#define OP_N_CAPS 6

/** The name of capability bit i (0 .. OP_N_CAPS-1): "brake_rear", "demand", "mu_hat", "state", "drive_rear",
 *  "drive_both"; NULL outside. */
const char *op_cap_name(int32_t i);
/** What capability bit i is, in a few words ("torque demand or hold request"); NULL outside. */
const char *op_cap_desc(int32_t i);

/** Number of rows of a field table array. */
#define OP_COUNT(a) ((int32_t)(sizeof(a) / sizeof((a)[0])))

#ifdef __cplusplus
}
#endif
#endif
