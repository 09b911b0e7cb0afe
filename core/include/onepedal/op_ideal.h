/**
 * @file op_ideal.h
 * @brief Stages `ideal` (sensor) and `ideal` (estimator): the paper's oracle.
 *
 * The sensor reports every channel of ::OP_VEHICLE_SIGNALS exactly, including
 * those no car measures (aero and rear-axle forces, front load, the road's
 * peak friction); the estimator passes the measurements on unchanged. This is
 * the paper's setting, and the reference every other sensor or estimator is
 * compared with.
 */
#ifndef ONEPEDAL_OP_IDEAL_H
#define ONEPEDAL_OP_IDEAL_H

#include "op_stage.h"

#ifdef __cplusplus
extern "C" {
#endif

/** No parameters and no memory (a struct must have a member). */
typedef struct { int32_t unused; } op_ideal_sensor_params;
typedef struct { int32_t unused; } op_ideal_sensor_state;
typedef struct { int32_t unused; } op_ideal_estimator_params;
typedef struct { int32_t unused; } op_ideal_estimator_state;

extern const op_stage op_ideal_sensor_stage;
extern const op_stage op_ideal_estimator_stage;

#ifdef __cplusplus
}
#endif
#endif
