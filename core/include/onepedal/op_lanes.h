/**
 * @file op_lanes.h
 * @brief Runs side by side: the plants (and the paper's loops) of up to OP_LANES runs advanced over a tick together,
 *        in SIMD lanes.
 *
 * A batch advances its runs in groups of OP_LANES. Each tick the group's plants are evaluated and stepped side by
 * side (op_plant_run_eval_lanes, op_plant_run_advance_lanes: ROS2 with its step control, the stage-2 right-hand side,
 * the Jacobian where a step needs it), one lane per run; where every run of the group has the paper's loop (ideal
 * sensing or the vehicle sensors, the ideal estimator, the friction estimator or the observer, the reference on a
 * straight road, FCTS, FC, the PID or pid-tc without slip feedback, with a constant, known or estimated friction,
 * the torque limit of a front-driven car, no pedal; core/src/lanes_loop.c, fast_ok), the loop's stages and the
 * metrics run in the lanes too from the run's second tick to its last but one, the plants' states kept in the lanes
 * from tick to tick, and runs that share an environment or a reference profile (on the same time grid) share its
 * evaluation; every other loop runs run by run (op_sim_tick_loop). Each lane does the scalar path's arithmetic in
 * the scalar path's order, IEEE operations only (+, -, *, /, sqrt, comparisons, selects; the laws' tanh op_tanh's
 * operations with its fused multiply-adds, op_tanh.h; the sensors and estimators other than the ideal ones their own code, lane by lane): the results are the
 * scalar path's bit for bit (tests/c/test_lanes.c compares them over random states and whole runs, every built-in
 * compares batch and single). A lane the vector right-hand side does not cover (a curve, a Magic Formula shape C
 * other than 1.5, an argument beyond the closed form's range) takes the scalar right-hand side for that evaluation;
 * each lane keeps its own step size and finishes its tick on its own (a lane that has finished, or a run that has
 * stopped, is masked).
 *
 * The vector kernel is AVX2 with FMA (two registers of 4 doubles per lane vector), chosen at run time from what the CPU
 * has (op_lanes_simd); without it, or on another architecture, each lane takes the scalar step (the same numbers).
 * @note The core's flags keep floating-point contraction off (-ffp-contract=off): an FMA the compiler chose would
 * round differently in the lanes and in the scalar path (op_tanh's are written out in both).
 */
#ifndef ONEPEDAL_OP_LANES_H
#define ONEPEDAL_OP_LANES_H

#include "op_sim.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Runs a group advances together: 8, two AVX2 registers of 4 doubles (the right-hand side's square roots and
 * divisions are latency-bound: a second independent register fills the divider's wait). */
#define OP_LANES 8

/** 1 where the vector kernel runs on this CPU (AVX2 and FMA), 0 where each lane takes the scalar step. */
int32_t op_lanes_simd(void);

/**
 * @brief op_tanh of n values as the lanes' laws evaluate it, four lanes at a time (the same numbers as op_tanh, bit for bit).
 * @param n how many
 * @param x the arguments [-]
 * @param out tanh of each [-] (may be x)
 * @param simd as op_plant_run_advance_lanes
 * @param expm1 1: op_tanh_expm1 in its range instead (for its tests)
 */
void op_lanes_tanh(int32_t n, const op_real *x, op_real *out, int32_t simd, int32_t expm1);

/** op_plant_run_eval of n <= OP_LANES plants at once (their statuses into @p st), as the scalar calls give them. */
void op_plant_run_eval_lanes(op_plant_run *const pr[], int32_t n, int32_t simd, op_status st[]);

/**
 * @brief op_plant_run_advance of n <= OP_LANES plants at once: each plant's tick, its last_steps and k, as the
 *        scalar call gives them.
 * @param pr the plants (distinct; NULL entries are skipped)
 * @param n  how many
 * @param simd 1: the vector kernel where the CPU has it; 0: the scalar step in every lane (the same numbers)
 */
void op_plant_run_advance_lanes(op_plant_run *const pr[], int32_t n, int32_t simd);

/**
 * @brief op_sim_run of n runs in groups of OP_LANES ticked together (metrics only, no trace): each result is the
 *        one op_sim_run gives for that run.
 * @param sims caller-owned scratch of n op_sim (each run's state)
 * @param simd as op_plant_run_advance_lanes
 * @note O(n) caller memory; each run's loop, config, profiles and x0 as op_sim_run takes them. A group's lanes
 *       live on the stack (about 25 KiB with the step's temporaries): a desktop thread's stack, not an ECU task's.
 */
void op_sim_run_lanes(int32_t n, op_sim *sims, const op_vehicle_params *vp, const op_powertrain_params *pt,
                      op_loop *const loop[], const op_sim_config *cfg, const op_profiles *prof, const op_real *x0,
                      op_sim_result *res, int32_t simd);

#ifdef __cplusplus
}
#endif
#endif
