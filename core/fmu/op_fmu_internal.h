/**
 * @file op_fmu_internal.h
 * @brief What the C files of the FMU model share and the FMI wrappers do not call: the failure
 *        message, the parameters' way into the core's structs, and the table of the three FMU
 *        kinds (closed loop, plant, controller), one row of functions each.
 *
 * The model is split by concern: the variable tables (op_fmu_vars.c), the resource file's reader
 * (op_fmu_load.c), the parameters (op_fmu_params.c), the lifecycle every kind shares (op_fmu_lifecycle.c) and
 * one file per kind (op_fmu_closed_loop.c, op_fmu_plant.c, op_fmu_controller.c). op_fmu_lifecycle.c checks
 * what is common to every kind and calls the kind's row for the rest, so no function branches on
 * the kind.
 *
 * @note Not ECU code, as op_fmu.h: the FMU's model reads a file and allocates its signals.
 */
#ifndef ONEPEDAL_OP_FMU_INTERNAL_H
#define ONEPEDAL_OP_FMU_INTERNAL_H

#include "op_fmu.h"

#if defined(__GNUC__) || defined(__clang__)
#define OP_FMU_PRINTF(fmt, first) __attribute__((format(printf, fmt, first)))
#else
#define OP_FMU_PRINTF(fmt, first)
#endif

/** Write the message into m->msg, log it as an error and return OP_ERR_BAD_INPUT. printf-like: the
 *  format attribute has the compiler check every call's arguments (tests/c/CMakeLists.txt). */
int32_t op_fmu_fail(op_fmu *m, const char *fmt, ...) OP_FMU_PRINTF(2, 3);

/** What a failed tick's status means, for the messages of every kind. */
const char *op_fmu_status_text(int32_t st);

/** The trace columns the plant's and the controller's outputs are, in their order (op_fmu_vars.c). */
extern const int32_t op_fmu_plant_cols[OP_FMU_N_PLANT_TRACE];
extern const int32_t op_fmu_ctrl_cols[OP_FMU_N_CTRL_OUT];

/** One FMU kind: what its start, its doStep and an input it is given do (a row of the kind table). */
typedef struct {
    /** The run at t = 0, after the checks every kind shares (parameters, t0 = 0): the kind's own state
     *  and the outputs it has at t = 0. OP_OK, or the error (logged). */
    int32_t (*start)(op_fmu *m);
    /** doStep(t, h), after the checks every kind shares (step mode, h > 0, t the FMU's time). */
    int32_t (*step)(op_fmu *m, op_real t_s, op_real h_s);
    /** Input j was just set to v (NULL: an input only counts at the next step). */
    void (*input_set)(op_fmu *m, int32_t j, op_real v);
} op_fmu_model;

/** The rows of the kind table, one per file. */
extern const op_fmu_model op_fmu_model_closed_loop;
extern const op_fmu_model op_fmu_model_plant;
extern const op_fmu_model op_fmu_model_controller;

/** Resolve a target the loader read (its dest, role and name) to the member or field it writes:
 *  OP_OK, or OP_ERR_BAD_INPUT where this build has no such member (logged). */
int32_t op_fmu_resolve_target(op_fmu *m, op_fmu_target *g);
/** The parameters into the core's structs, through the targets; OP_OK or OP_ERR_BAD_INPUT (logged). */
int32_t op_fmu_apply(op_fmu *m);
/** Every check the scenario's compile makes, on the parameters as set: the rules, the structs they
 *  give, the profiles and the loop's stages. OP_OK or OP_ERR_BAD_INPUT (logged). */
int32_t op_fmu_check_params(op_fmu *m);
/** Set parameter ip (an index into m->par) to v: in its range, unlocked, tunable in step mode. */
int32_t op_fmu_set_param(op_fmu *m, int32_t ip, op_real v);

#endif
