/**
 * @file op_fmu.h
 * @brief The model behind onepedal's FMUs (FMI 2.0 and 3.0 co-simulation, docs/fmu.md):
 *        the closed loop, the plant, or the controller, built from the same core as
 *        `onepedal run`, with its scenario read from the FMU's resources.
 *
 * The FMI wrappers (fmi2.c, fmi3.c, over the lifecycle of op_fmu_instance.h) only
 * translate calls; every number comes from the model (op_fmu_lifecycle.c and the files
 * op_fmu_internal.h names) and from the core. The variable tables below
 * (op_fmu_vars.c) are the one source of the inputs and outputs: the Python exporter
 * reads them (through the binding) to write modelDescription.xml, so the two
 * cannot disagree.
 *
 * Value references: 0 is time (FMI 3's independent variable), outputs are
 * 1..n_out, inputs follow, then the parameters of the resource file in its order.
 *
 * @note Not ECU code: it reads a file and allocates its instance (the FMU's
 *       environment owns it); the core it calls stays heap-free.
 */
#ifndef ONEPEDAL_OP_FMU_H
#define ONEPEDAL_OP_FMU_H

#include "onepedal/op_sim.h"

#ifdef __cplusplus
extern "C" {
#endif

/** FMU kinds. */
typedef enum { OP_FMU_CLOSED_LOOP = 0, OP_FMU_PLANT = 1, OP_FMU_CONTROLLER = 2, OP_FMU_N_KINDS = 3 } op_fmu_kind;

/* Inputs: X(name, unit, start, desc); outputs: X(name, unit, desc). */
/** Plant FMU inputs (held over the communication step). */
#define OP_FMU_PLANT_INPUTS(X)                                                                                \
    X(torque_request, "N*m", 0.0, "torque request held over the step: the controller's output (the powertrain lag follows it)") \
    X(torque_request2, "N*m", 0.0, "the rear motor's torque request of an all-wheel-drive car, held over the step (0 with one motor)") \
    X(brake_f, "N*m", 0.0, "front friction brake torque held over the step (>= 0, it opposes the rotation)")       \
    X(brake_r, "N*m", 0.0, "rear friction brake torque held over the step (>= 0)")                                 \
    X(env_grade, "rad", 0.0, "road slope, grade offset included (read only with fmu.environment = 1: inputs)")     \
    X(env_wind, "m/s", 0.0, "wind speed, positive = head wind (fmu.environment = 1)")                             \
    X(env_aero_factor, "-", 1.0, "aero force multiplier (fmu.environment = 1)")                                   \
    X(env_mu_scale, "-", 1.0, "road friction scale on tire D (fmu.environment = 1)")                            \
    X(env_curvature, "1/m", 0.0, "curvature of the path the car follows (fmu.environment = 1; 0: a straight road)")

/** Plant FMU outputs (at the communication point): these trace columns (names, units and descriptions
 *  of op_sim.h), then the extras below. */
#define OP_FMU_PLANT_TRACE(X)                                                                                 \
    X(x) X(v) X(omega_f) X(omega_r) X(a) X(torque) X(torque2) X(Fx_f) X(Fx_r) X(Fz_f) X(Fz_r) X(mu_f) X(mu_r) X(slip_f) \
    X(slip_r) X(Fa) X(grade) X(wind) X(aero_factor) X(mu_scale) X(mu_road) X(kappa) X(Fy_f) X(Fy_r) X(mu_comb_f) \
    X(mu_comb_r)
#define OP_FMU_PLANT_EXTRA(X)                                                                                 \
    X(T_hub, "N*m", "the powertrain's torque less the driven axle's friction brake's (what a brake pressure sensor gives; the front on the paper's car)") \
    X(Fx_r_free, "N", "the free axle's force less its friction brake's B/r: its free-rolling resistance (the rear on the paper's car)") \
    X(status, "-", "0 running; 1 non-finite state, 2 diverged, 3 wheel lift (the FMU then returns an error)")

/** Controller FMU inputs: the plant's true outputs its sensor stage looks at, and the reference. */
#define OP_FMU_CONTROLLER_INPUTS(X)                                                                           \
    X(x, "m", 0.0, "position")                                                                                     \
    X(v, "m/s", 0.0, "speed")                                                                                      \
    X(omega_f, "rad/s", 0.0, "front axle wheel speed (also the inverter's own)")                                  \
    X(omega_r, "rad/s", 0.0, "rear axle wheel speed (the brake system's own)")                                    \
    X(a, "m/s^2", 0.0, "vehicle acceleration")                                                                    \
    X(torque, "N*m", 0.0, "the powertrain's torque now (the inverter's own, exact; the actuator reads it)")         \
    X(torque2, "N*m", 0.0, "the rear motor's torque now of an all-wheel-drive car (0 with one motor)")              \
    X(T_hub, "N*m", 0.0, "torque the driven wheel gets: the powertrain's less its brake's (the front on the paper's car)") \
    X(grade, "rad", 0.0, "road slope")                                                                            \
    X(Fa, "N", 0.0, "aero force (ideal sensing only)")                                                            \
    X(Fx_r_free, "N", 0.0, "the free axle's free-rolling force (ideal sensing only; the rear on the paper's car)") \
    X(Fz_f, "N", 0.0, "front axle load (ideal sensing only)")                                                     \
    X(Fz_r, "N", 0.0, "rear axle load (ideal sensing only; the driven axle's where the motor drives the rear)")   \
    X(mu_road, "-", 0.0, "peak friction the road offers (ideal sensing only)")                                    \
    X(kappa, "1/m", 0.0, "curvature of the path at the car (the map's; 0 on a straight road)")                   \
    X(ref_x, "m", 0.0, "reference position (read only with fmu.reference = 1: inputs)")                           \
    X(ref_v, "m/s", 0.0, "reference speed (fmu.reference = 1)")                                                   \
    X(ref_a, "m/s^2", 0.0, "reference acceleration (fmu.reference = 1)")                                          \
    X(ref_pedal, "-", 0.0, "pedal position in [0, 1] (fmu.reference = 1; read only where the scenario drives by pedal)")

/** Controller FMU outputs: the command held over the step and the law's diagnostics, as these trace
 *  columns (names, units and descriptions of op_sim.h). */
#define OP_FMU_CONTROLLER_TRACE(X)                                                                            \
    X(torque_request) X(torque_request_raw) X(torque_request2) X(brake_f) X(brake_r) X(Fx_f_cmd) X(Fx_max) X(F_net) X(gain) \
    X(saturated) X(error_known) X(x_ref) X(v_ref) X(a_ref) X(pedal) X(torque_demand) X(mu_hat) X(mu_conf)      \
    X(v_hat) X(a_hat) X(grade_hat) X(Fz_f_hat) X(omega_f_meas) X(P_batt) X(soc)

enum {
#define OP_FMU_ENUM_PI(name, unit, start, desc) OP_FMU_PI_##name,
    OP_FMU_PLANT_INPUTS(OP_FMU_ENUM_PI) OP_FMU_N_PLANT_IN
#undef OP_FMU_ENUM_PI
};
#define OP_FMU_COUNT1(name) +1
#define OP_FMU_COUNT3(name, unit, desc) +1
enum {
    OP_FMU_N_PLANT_TRACE = 0 OP_FMU_PLANT_TRACE(OP_FMU_COUNT1),
    OP_FMU_N_PLANT_OUT = OP_FMU_N_PLANT_TRACE OP_FMU_PLANT_EXTRA(OP_FMU_COUNT3),
    OP_FMU_N_CTRL_OUT = 0 OP_FMU_CONTROLLER_TRACE(OP_FMU_COUNT1)
};
#undef OP_FMU_COUNT1
#undef OP_FMU_COUNT3
enum {
#define OP_FMU_ENUM_PX(name, unit, desc) OP_FMU_PX_##name,
    OP_FMU_PLANT_EXTRA(OP_FMU_ENUM_PX) OP_FMU_N_PLANT_EXTRA
#undef OP_FMU_ENUM_PX
};
enum {
#define OP_FMU_ENUM_CI(name, unit, start, desc) OP_FMU_CI_##name,
    OP_FMU_CONTROLLER_INPUTS(OP_FMU_ENUM_CI) OP_FMU_N_CTRL_IN
#undef OP_FMU_ENUM_CI
};
/** Closed-loop FMU outputs: the trace columns but t (time is the FMU's), the metrics so far, status. */
#define OP_FMU_N_CL_OUT (OP_N_TRACE - 1 + OP_N_METRICS + 1)

/** Largest counts of the resource file (the instance is one block of fixed size). */
#define OP_FMU_MAX_PARAMS 400
#define OP_FMU_MAX_TARGETS 400
#define OP_FMU_MAX_FACTORS 4
#define OP_FMU_MAX_OUT 160
#define OP_FMU_MAX_IN 32
#define OP_FMU_NAME_LEN 96
/** Knots of all signals together (a cycle has about 2,000; a CSV profile may have more). */
#define OP_FMU_MAX_KNOTS 2000000

/** Names, units and descriptions of a kind's inputs and outputs (NULL out of range). */
int32_t op_fmu_n_outputs(int32_t kind);
int32_t op_fmu_n_inputs(int32_t kind);
const char *op_fmu_output_name(int32_t kind, int32_t i);
const char *op_fmu_output_unit(int32_t kind, int32_t i);
const char *op_fmu_output_desc(int32_t kind, int32_t i);
const char *op_fmu_input_name(int32_t kind, int32_t i);
const char *op_fmu_input_unit(int32_t kind, int32_t i);
const char *op_fmu_input_desc(int32_t kind, int32_t i);
/** Start value of input i. */
op_real op_fmu_input_start(int32_t kind, int32_t i);

/** Where a target of the resource file writes. */
typedef enum {
    OP_FMU_DEST_VEHICLE = 0, OP_FMU_DEST_POWERTRAIN = 1, OP_FMU_DEST_STAGE = 2, OP_FMU_DEST_CONFIG = 3,
    OP_FMU_DEST_X0 = 4, OP_FMU_DEST_REF_X0 = 5, OP_FMU_DEST_REF_V0 = 6, OP_FMU_DEST_GRADE_OFFSET = 7,
    OP_FMU_DEST_ENV_SOURCE = 8, OP_FMU_DEST_REF_SOURCE = 9
} op_fmu_dest;

/** One C value computed from parameters: scale * prod P[i]^pow (a scenario key, or a product or
 *  quotient of keys, as the field tables name them); rounded to a whole number where asked. */
typedef struct {
    int32_t dest, role, index, round_;
    const op_field *field;   /**< the field written (stage and config destinations) */
    op_real scale;
    int32_t nf;
    int32_t f_param[OP_FMU_MAX_FACTORS];
    op_real f_pow[OP_FMU_MAX_FACTORS];
    char name[OP_FMU_NAME_LEN]; /**< the C name, for messages */
} op_fmu_target;

/** One parameter (an FMI variable named by its scenario key). */
typedef struct {
    char name[OP_FMU_NAME_LEN];
    char unit[32];
    int32_t is_int;
    int32_t tunable;
    int32_t locked;          /**< 1: the value must stay the start (the reason is in `why`) */
    op_real start, lo, hi;
    int32_t lo_open, hi_open, has_lo, has_hi;
    char why[160];
} op_fmu_param;

/** Cross-key rules of the scenario schema the FMU checks at initialization (kinds: 0 P[a] + P[b] <= c,
 *  1 P[a] < P[b], 2 P[a] <= P[b], 3 P[a] / P[b] <= c, 4 P[a] / P[b] a whole number within 1e-6). */
#define OP_FMU_MAX_RULES 32
typedef struct {
    int32_t kind, a, b;
    op_real c;
    char msg[200];
} op_fmu_rule;

/** Lifecycle of an instance (the FMI states the wrappers enforce). */
typedef enum { OP_FMU_INSTANTIATED = 0, OP_FMU_INIT = 1, OP_FMU_STEP = 2, OP_FMU_TERMINATED = 3, OP_FMU_FAILED = 4 } op_fmu_mode;

/** Logger: the wrapper's translation to the FMI callback (status 0 ok, 1 warning, 3 error). */
typedef void (*op_fmu_log_fn)(void *env, int32_t status, const char *category, const char *message);

typedef struct {
    int32_t kind;
    int32_t mode;
    op_fmu_log_fn log;
    void *log_env;
    int32_t logging_on;
    /* the scenario, as the resource file gives it */
    char stage_name[OP_N_ROLES][48];
    int32_t n_params, n_targets;
    op_fmu_param par[OP_FMU_MAX_PARAMS];
    op_real P[OP_FMU_MAX_PARAMS];
    op_fmu_target tgt[OP_FMU_MAX_TARGETS];
    int32_t n_rules;
    op_fmu_rule rule[OP_FMU_MAX_RULES];
    op_real *knots;          /**< every signal's s and y (one allocation) */
    int32_t n_knots;
    int32_t ref_kind;
    /* the C structs the targets fill */
    op_vehicle_params vp;
    op_powertrain_params pt;
    op_loop loop;
    op_sim_config cfg;
    op_profiles prof;
    op_real x0[OP_NX];
    int32_t env_from_inputs, ref_from_inputs;
    /* the run */
    op_sim sim;              /**< closed loop */
    op_plant_run plant;      /**< plant */
    op_env_cursors cur;      /**< plant: environment cursors; controller: pedal */
    op_ref_state rs;         /**< controller: the scenario's reference */
    op_tick_io io;           /**< controller */
    op_real T_applied_Nm;    /**< controller: the request of the previous tick */
    int32_t k;               /**< tick (closed loop, controller) */
    int32_t stepped;         /**< plant: a step was taken */
    op_real time_s;
    op_real u[OP_FMU_MAX_IN];
    op_real y[OP_FMU_MAX_OUT];
    char msg[640];
} op_fmu;

/** Read the resource file into a zeroed instance; OP_OK or OP_ERR_BAD_INPUT (logged). */
int32_t op_fmu_load(op_fmu *m, const char *path);
/** Free what op_fmu_load allocated. */
void op_fmu_free(op_fmu *m);
/** Parameters back to their start values, the run to its start (fmiReset). */
void op_fmu_reset(op_fmu *m);
/** Variable count: 1 (time) + outputs + inputs + parameters. */
int32_t op_fmu_n_vars(const op_fmu *m);
/** Read a Real variable (value reference vr); OP_OK or OP_ERR_BAD_INPUT (logged). */
int32_t op_fmu_get(op_fmu *m, uint32_t vr, op_real *v);
/** Write a Real or Integer variable: an input, or a parameter in its range and mode; logged on refusal. */
int32_t op_fmu_set(op_fmu *m, uint32_t vr, op_real v);
/** Whether vr is an Integer parameter (its FMI type). */
int32_t op_fmu_is_int(const op_fmu *m, uint32_t vr);
/** Apply the parameters and start the run at t0 (exitInitializationMode); logged on failure. */
int32_t op_fmu_start(op_fmu *m, op_real t0_s);
/** Advance from t to t + h (doStep); logged on failure. */
int32_t op_fmu_step(op_fmu *m, op_real t_s, op_real h_s);

#ifdef __cplusplus
}
#endif
#endif
