/**
 * @file op_types.h
 * @brief Scalar type, status codes and small helpers shared by every block.
 *
 * The whole core computes in ::op_real. No heap, no globals, no I/O.
 */
#ifndef ONEPEDAL_OP_TYPES_H
#define ONEPEDAL_OP_TYPES_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** Real type of the whole core (one typedef, docs/architecture.md, principle 1). */
typedef double op_real;

/** Status of a block or of a whole run. */
typedef enum {
    OP_OK = 0,              /**< finished normally */
    OP_ERR_NONFINITE = 1,   /**< a state became NaN or inf: the run stopped */
    OP_ERR_DIVERGED = 2,    /**< a state left its sane range (|v| or |omega| too large) */
    OP_ERR_WHEEL_LIFT = 3,  /**< an axle load became negative: outside the model */
    OP_ERR_BAD_INPUT = 4,   /**< a precondition on the inputs failed */
    OP_ERR_BUFFER = 5,      /**< the trace buffer is too small for the requested decimation */
    OP_ERR_OFF_PATH = 6     /**< the path's curve asks an axle for more lateral force than its tire's friction
                                 (sqrt(F_x^2 + F_y^2) would exceed D F_z with F_x = 0): the car leaves the path,
                                 outside the model */
} op_status;

/** The driven axles (powertrain.layout, a row of the plant's and of every stage that reads it): the motor drives
 *  the front axle (the paper's car) or the rear; all-wheel drive: a motor on each (T on the front, T2 on the rear). */
enum { OP_LAYOUT_FWD = 0, OP_LAYOUT_RWD = 1, OP_LAYOUT_AWD = 2 };

/** pi (M_PI is not part of C99). */
#define OP_PI 3.14159265358979323846

#ifdef __cplusplus
}
#endif
#endif
