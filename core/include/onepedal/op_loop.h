/**
 * @file op_loop.h
 * @brief The registry of stage kinds and the loop object: one stage per role
 *        (sensor, estimator, controller, actuator, driver) with its params and state.
 *
 * Adding a stage kind: its header and C file (a field table, params/state
 * structs, reset and step), and one line in ::OP_STAGE_LIST. Nothing else in
 * the core or the bindings lists stages or fields (docs/extending.md).
 */
#ifndef ONEPEDAL_OP_LOOP_H
#define ONEPEDAL_OP_LOOP_H

#include "op_actuator.h"
#include "op_driver.h"
#include "op_fc.h"
#include "op_fcts.h"
#include "op_friction.h"
#include "op_ideal.h"
#include "op_motor.h"
#include "op_observer.h"
#include "op_pid.h"
#include "op_raw.h"
#include "op_sensors.h"
#include "op_smc.h"
#include "op_stage.h"

#ifdef __cplusplus
extern "C" {
#endif

/** The registry, one list per role: X(prefix) per stage kind, with types prefix_params,
 *  prefix_state and descriptor prefix_stage. Order = listing order. A stage goes in the list
 *  of its role (its state lives in that role's storage of the loop). */
#define OP_SENSOR_STAGES(X) \
    X(op_ideal_sensor)      \
    X(op_sensors)
#define OP_ESTIMATOR_STAGES(X) \
    X(op_ideal_estimator)      \
    X(op_friction)             \
    X(op_observer)
#define OP_CONTROLLER_STAGES(X) \
    X(op_fcts)                  \
    X(op_fc)                    \
    X(op_raw)                   \
    X(op_pid)                   \
    X(op_pid_tc)                \
    X(op_smc)
#define OP_ACTUATOR_STAGES(X) \
    X(op_torque_limit)        \
    X(op_motor)
#define OP_DRIVER_STAGES(X)  \
    X(op_reference_driver)   \
    X(op_pedal_map)          \
    X(op_pedal_driver)
/** Every stage kind of every role. */
#define OP_STAGE_LIST(X) OP_SENSOR_STAGES(X) OP_ESTIMATOR_STAGES(X) OP_CONTROLLER_STAGES(X) \
    OP_ACTUATOR_STAGES(X) OP_DRIVER_STAGES(X)

#define OP_PARAMS_UNION_MEMBER(prefix) prefix##_params prefix;
#define OP_STATE_UNION_MEMBER(prefix) prefix##_state prefix;
/** Storage for the params of any registered stage (no heap). */
typedef union { op_real align_; OP_STAGE_LIST(OP_PARAMS_UNION_MEMBER) } op_stage_params;
/** Storage for the state of any registered stage (what a loop of one stage per role does not need:
 *  see ::op_loop_states). */
typedef union { op_real align_; OP_STAGE_LIST(OP_STATE_UNION_MEMBER) } op_stage_state;
/** The state of each role, each as large as the largest stage of that role (the sensor's delay
 *  lines are not paid five times). */
typedef struct {
    union { op_real align_; OP_SENSOR_STAGES(OP_STATE_UNION_MEMBER) } sensor;
    union { op_real align_; OP_ESTIMATOR_STAGES(OP_STATE_UNION_MEMBER) } estimator;
    union { op_real align_; OP_CONTROLLER_STAGES(OP_STATE_UNION_MEMBER) } controller;
    union { op_real align_; OP_ACTUATOR_STAGES(OP_STATE_UNION_MEMBER) } actuator;
    union { op_real align_; OP_DRIVER_STAGES(OP_STATE_UNION_MEMBER) } driver;
} op_loop_states;
#undef OP_PARAMS_UNION_MEMBER
#undef OP_STATE_UNION_MEMBER

/** The loop: a stage per role, its params and its state. Plain data: copy it freely. */
typedef struct {
    const op_stage *stage[OP_N_ROLES];  /**< NULL until set */
    op_stage_params params[OP_N_ROLES];
    op_loop_states states;              /**< per role: use ::op_loop_state */
} op_loop;

/** The state storage of a role (NULL out of range). */
void *op_loop_state(op_loop *L, int32_t role);
/** Bytes of the state storage of a role (0 out of range). */
size_t op_loop_state_capacity(int32_t role);

/** Registered stage kinds (all roles). */
int32_t op_stage_count(void);
/** Stage i of the registry, NULL out of range. */
const op_stage *op_stage_at(int32_t i);
/** The stage of a role by name; NULL when the registry has none (the caller refuses it). */
const op_stage *op_stage_find(int32_t role, const char *name);
/** "sensor", "estimator", "controller", "actuator" (NULL out of range). */
const char *op_role_name(int32_t role);
/** Field of a stage by name, NULL when it has none. */
const op_field *op_stage_field(const op_stage *st, const char *name);

/** 1 when v is a valid value of the field: finite, whole for int fields, in range. */
int32_t op_field_ok(const op_field *f, op_real v);
/** Write v into the params (int fields: the whole number v). No check: see op_field_ok. */
void op_field_set(const op_field *f, void *params, op_real v);
/** Read a field of the params as a real. */
op_real op_field_get(const op_field *f, const void *params);

/** An empty loop (no stage set). */
void op_loop_init(op_loop *L);
/** Put the named stage in its role, params zeroed; OP_ERR_BAD_INPUT for a name the registry lacks. */
int32_t op_loop_set_stage(op_loop *L, int32_t role, const char *name);
/** Set a field of the stage of a role; OP_ERR_BAD_INPUT for an unknown field or a value out of range. */
int32_t op_loop_set(op_loop *L, int32_t role, const char *field, op_real v);
/** Every role has a stage of that role, every field is in range and each stage's own check passes. */
int32_t op_loop_check(const op_loop *L);

/** 1 where the loop's actuator drives the car's rear axle (its OP_CAP_DRIVE_REAR): the loop's axle frame then names
 *  the rear 'f' (op_ctrl_input.driven_rear); 0 on the paper's front-driven car. */
int32_t op_loop_driven_rear(const op_loop *L);
/** 1 where the loop's actuator has a motor on each axle (its OP_CAP_DRIVE_BOTH: op_ctrl_input.drive_both). */
int32_t op_loop_drive_both(const op_loop *L);
/** op_loop_check, telling what failed: @p role the role (-1: none), @p why a static sentence (the key
 *  and the reason; NULL when the structure itself is wrong). Either pointer may be NULL. */
int32_t op_loop_check_why(const op_loop *L, int32_t *role, const char **why);
/** Reset the state of every stage (start of a run). */
void op_loop_reset(op_loop *L);

/** The stages' inputs and outputs of one tick (op_loop_tick). */
typedef struct {
    op_meas meas;           /**< what the sensors reported */
    op_ctrl_input in;       /**< the controller's input: knowledge, reference, history */
    op_driver_output dr;    /**< the driver's output */
    op_ctrl_output c;       /**< the controller's request and diagnostics */
    op_act_input ai;        /**< the actuator's input */
    op_act_output ao;       /**< the actuator's output: the request held over the tick, brakes, battery */
} op_tick_io;

/**
 * @brief One tick of the loop (Fig. 7): sensor -> estimator -> driver -> controller -> actuator.
 * @param truth     the plant's true outputs at the tick
 * @param T_motor_Nm torque the powertrain delivers now (the inverter's own, exact; not net of the brake) [N m]
 * @param di        the driver's input with x_ref_m, v_ref_mps, a_ref_mps2, pedal, dt_s and ref set
 *                  (its knowledge is filled here)
 * @param T_motor2_Nm the torque an all-wheel-drive car's rear motor delivers now (0 with one motor) [N m]
 * @param T_applied_Nm torque request applied over the previous tick (0 at the first) [N m]
 * @param io        receives every stage's input and output
 */
void op_loop_tick(op_loop *L, const op_truth *truth, op_real T_motor_Nm, op_real T_motor2_Nm, op_driver_input *di,
                  op_real T_applied_Nm, op_tick_io *io);
/** The actuator again from its reset, with the powertrain at @p T_motor_Nm (sim.torque_steady_init at
 *  tick 0: the battery reads the hub torque the run starts with). The request is not changed. */
void op_loop_restart_actuator(op_loop *L, op_tick_io *io, op_real T_motor_Nm, op_real T_motor2_Nm);
/** What limited the command (trace column saturated): 1 the law saturated, 2 the actuator clipped,
 *  4 the commanded front force exceeded the road's peak @p mu_peak times the load @p Fz_f_N. */
int32_t op_loop_limited(const op_tick_io *io, op_real mu_peak, op_real Fz_f_N);

#ifdef __cplusplus
}
#endif
#endif
