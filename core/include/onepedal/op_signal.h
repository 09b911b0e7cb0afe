/**
 * @file op_signal.h
 * @brief Signals as knots: one piecewise-linear type for every reference and
 *        environment channel, evaluated in O(1) per tick through a cursor.
 *
 * A signal is linear between its knots, right-continuous, and held constant
 * past its first and last knot; a repeated knot is a jump (the first value is
 * the left limit, the second the right limit); a constant is one knot. The
 * abscissa is time [s] or position [m] (::op_signal_by).
 *
 * The reference of a run is one signal plus its kind (acceleration, speed or
 * position); x_ref, v_ref and a_ref are derived from it here, by exact
 * integration (piecewise quadratic and cubic) or differentiation of the
 * pieces, so that x_ref is always the integral of v_ref.
 *
 * No heap, no globals: the knots belong to the caller, the cursor and the
 * integration state to the runner.
 */
#ifndef ONEPEDAL_OP_SIGNAL_H
#define ONEPEDAL_OP_SIGNAL_H

#include "op_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/** What a signal's knots are placed against. */
typedef enum { OP_BY_TIME = 0, OP_BY_POSITION = 1 } op_signal_by;

/** A piecewise-linear signal (knots owned by the caller). */
typedef struct {
    const op_real *s; /**< knot abscissae, non-decreasing, at most two equal (a jump) [s or m] */
    const op_real *y; /**< values at the knots [unit of the channel] */
    int32_t n;        /**< number of knots, >= 1 (1 = a constant) */
    int32_t by;       /**< ::op_signal_by */
} op_signal;

/** Where the last evaluation was: piece i lies between knots i and i+1
 *  (i = -1 before the first knot, i = n-1 after the last). */
typedef struct {
    int32_t i;    /**< piece of the last evaluation (-1 before the first knot) */
    op_real lo;   /**< the last value holds for lo <= s < hi: a flat piece (steps, constants) */
    op_real hi;   /**< needs no search or interpolation until s leaves it; lo > hi: no hold */
    op_real y;    /**< the held value */
} op_cursor;

/** 1 when the signal is well formed (n >= 1, finite knots and values,
 *  non-decreasing abscissae with no knot repeated more than twice, a known
 *  `by`), else 0. O(n). */
int32_t op_signal_ok(const op_signal *sg);

/** A signal that is the constant @p value (one knot at 0; @p knot must outlive it). */
op_signal op_signal_const(const op_real *knot_s, const op_real *value);

/** Start a cursor before the first knot. */
void op_cursor_reset(op_cursor *c);

/**
 * @brief Value at s.
 * @param left 0: right-continuous value (the value from s on); 1: the left
 *             limit (the value up to s), used at the last tick of a run so that a
 *             piece ending at t_end covers the whole run.
 * @note The cursor walks from its last piece in either direction: O(1) per call
 *       when s moves by less than a piece between calls, O(n) at worst.
 */
op_real op_signal_eval(const op_signal *sg, op_cursor *c, op_real s, int32_t left);

/** Slope of the piece at s (right piece, or left piece when @p left), 0 past the ends. */
op_real op_signal_slope(const op_signal *sg, op_cursor *c, op_real s, int32_t left);

/** What the reference signal of a run describes. */
typedef enum {
    OP_REF_ACCELERATION = 0, /**< a_ref; v_ref = v0 + int a_ref, x_ref = x0 + int v_ref (exact) */
    OP_REF_SPEED = 1,        /**< v_ref; x_ref = x0 + int v_ref (exact), a_ref = slope of v_ref */
    OP_REF_POSITION = 2      /**< x_ref; v_ref = its slope, a_ref = forward difference of v_ref over a tick */
} op_ref_kind;

/** Reference of a run. */
typedef struct {
    int32_t kind;     /**< ::op_ref_kind */
    op_signal sig;    /**< the profile, by time */
    op_real x0_m;     /**< x_ref at t = 0 (acceleration and speed kinds) [m] */
    op_real v0_mps;   /**< v_ref at t = 0 (acceleration kind) [m/s] */
} op_reference;

/** Integration state of a reference (times must not decrease between calls). */
typedef struct {
    op_cursor cur;    /**< cursor of the evaluation at t */
    op_cursor cur2;   /**< cursor of the evaluation one tick ahead (position kind) */
    int32_t next;     /**< index of the first knot after tau */
    op_real tau;      /**< time the integrals below refer to [s] */
    op_real I1, I2;   /**< first and second integral of the signal from 0 to tau, with the constants */
    op_real f0, k;    /**< the piece at tau: its value and slope, kept from knot to knot (no division per tick) */
} op_ref_state;

/** 1 when the reference is well formed (known kind, a time signal that is ok, finite constants). */
int32_t op_reference_ok(const op_reference *ref);

/** Start the integration at t = 0. */
void op_ref_reset(const op_reference *ref, op_ref_state *st);

/**
 * @brief x_ref, v_ref and a_ref at time t (t >= 0, not decreasing between calls).
 * @param t_next_s time of the next tick, (k+1)*dt, for the position kind's a_ref [s]
 * @param last   1 at the last tick of the run: values are left limits and the
 *               position kind's a_ref is 0
 * @param next_last 1 when t_next_s is the last tick (the position kind takes the
 *               left slope there)
 */
void op_ref_eval(const op_reference *ref, op_ref_state *st, op_real t, op_real t_next_s, int32_t last,
                 int32_t next_last, op_real *x_m, op_real *v_mps, op_real *a_mps2);

#ifdef __cplusplus
}
#endif
#endif
