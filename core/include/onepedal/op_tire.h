/**
 * @file op_tire.h
 * @brief Longitudinal slip (Eq. 8, regularised) and Magic Formula (Eq. 7).
 */
#ifndef ONEPEDAL_OP_TIRE_H
#define ONEPEDAL_OP_TIRE_H

#include <math.h>

#include "op_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Magic Formula coefficients of one axle (Table 1). */
typedef struct {
    op_real B; /**< stiffness factor [-] */
    op_real C; /**< shape factor [-] */
    op_real D; /**< peak friction coefficient [-] (road friction scales it) */
} op_tire_params;

/**
 * @brief Friction coefficient mu = D sin(C atan(B sigma)) (Eq. 7).
 * @param p        tire coefficients
 * @param d_scale  road friction scale applied to D [-]
 * @param slip     longitudinal slip sigma [-]
 * @param dmu_dslip optional output d mu / d sigma [-] (may be NULL)
 * @return mu [-]
 */
op_real op_tire_mu(const op_tire_params *p, op_real d_scale, op_real slip, op_real *dmu_dslip);

/**
 * @brief Regularised longitudinal slip (Eq. 8, docs/paper-notes.md 3).
 *
 * sigma = (v_rw - v) / sqrt(max(v_rw^2, v^2) + v_eps^2).
 * Equal to Eq. 8 for |v| >> v_eps when the wheel and the car move forward, keeps
 * the correct sign of the slip velocity in reverse, and stays finite and
 * continuously differentiable through zero speed. Below v_eps the tire acts as
 * a stiff viscous element (force proportional to slip velocity), which is what
 * makes a stop and a hold at standstill well posed.
 *
 * @param v_rw_mps  wheel circumferential speed r_w*omega (Eq. 9) [m/s]
 * @param v_mps     vehicle speed [m/s]
 * @param v_eps_mps regularisation speed, > 0 [m/s]
 * @param ds_dvrw   optional output d sigma / d v_rw [s/m]
 * @param ds_dv     optional output d sigma / d v [s/m]
 * @return sigma [-], |sigma| <= 2
 */
op_real op_tire_slip(op_real v_rw_mps, op_real v_mps, op_real v_eps_mps,
                     op_real *ds_dvrw, op_real *ds_dv);

/**
 * @brief Slip at which the Magic Formula peaks, tan(pi/(2C))/B for C > 1.
 * @return sigma_peak [-]; for C <= 1 the curve has no interior peak and the
 *         function returns +inf.
 */
op_real op_tire_peak_slip(const op_tire_params *p);

/**
 * @brief sin(C atan x) and cos(C atan x), in closed form where C allows it.
 *
 * With c = cos(atan x) = 1/sqrt(1 + x^2) and x c = sin(atan x):
 * - C = 1:   sin = x c,                        cos = c;
 * - C = 3/2: sin = x c (1 + 2c)/sqrt(2(1 + c)), cos = (2c - 1) sqrt((1 + c)/2)
 *   (half-angle formulas, the cancellation of 1 - c written out as x^2 c^2/(1 + c)),
 *   evaluated as x (s + 2)/sqrt(2 s^3 (s + 1)) with s = 1/c;
 * - C = 2:   sin = 2 x c^2,                    cos = (1 - x^2) c^2;
 * - any other C, or |x| > 1e150 (where 1 + x^2 overflows): atan, sin, cos.
 * Two square roots instead of atan + sin (+ cos): the Magic Formula is the
 * plant's hottest function. tests/c/test_tire.c checks the closed forms
 * against the libm composition to a few ulp over the whole real line.
 * @param cos_out optional output cos(C atan x) (NULL: not computed)
 */
static inline op_real op_sin_c_atan(op_real C, op_real x, op_real *cos_out)
{
    if (fabs(x) <= 1e150) {
        if (C == 1.5) {
            /* s = sqrt(1 + x^2) = 1/c; q = 2 s^(3/2) cos(atan(x)/2) = sqrt(2 s^3 (s + 1)):
             * one division on the force's path (the plant's critical chain) */
            const op_real s = sqrt(1.0 + x * x);
            const op_real q = sqrt(2.0 * s * s * s * (s + 1.0));
            if (cos_out) *cos_out = (2.0 - s) * q / (2.0 * s * s * s);
            return x * (s + 2.0) / q;
        }
        if (C == 1.0) {
            const op_real c = 1.0 / sqrt(1.0 + x * x);
            if (cos_out) *cos_out = c;
            return x * c;
        }
        if (C == 2.0) {
            const op_real c2 = 1.0 / (1.0 + x * x);
            if (cos_out) *cos_out = (1.0 - x * x) * c2;
            return 2.0 * x * c2;
        }
    }
    {
        const op_real phi = atan(x);
        if (cos_out) *cos_out = cos(C * phi);
        return sin(C * phi);
    }
}

/** op_tire_mu, inline (the plant's hot path; same result bit for bit). */
static inline op_real op_tire_mu_i(const op_tire_params *p, op_real d_scale, op_real slip, op_real *dmu_dslip)
{
    const op_real bs = p->B * slip;
    const op_real d = p->D * d_scale;
    if (dmu_dslip) {
        /* d/dsigma D sin(C atan(B sigma)) = D C B cos(C phi) / (1 + (B sigma)^2) */
        op_real cs;
        const op_real sn = op_sin_c_atan(p->C, bs, &cs);
        *dmu_dslip = d * p->C * p->B * cs / (1.0 + bs * bs);
        return d * sn;
    }
    return d * op_sin_c_atan(p->C, bs, 0); /* Eq. 7 */
}

/** op_tire_slip, inline (the plant's hot path; same result bit for bit). */
static inline op_real op_tire_slip_i(op_real v_rw_mps, op_real v_mps, op_real v_eps_mps,
                                     op_real *ds_dvrw, op_real *ds_dv)
{
    /* Eq. 8 with the denominator max(v_rw, v) replaced by
     * sqrt(max(v_rw^2, v^2) + v_eps^2): correct sign in reverse, finite and C1
     * through standstill (docs/paper-notes.md 3). At |v| = 20 m/s and v_eps = 0.1 m/s the
     * relative change of the denominator is 1.3e-5. */
    const op_real a2 = v_rw_mps * v_rw_mps;
    const op_real b2 = v_mps * v_mps;
    const int wheel_larger = a2 >= b2;
    const op_real den = sqrt((wheel_larger ? a2 : b2) + v_eps_mps * v_eps_mps);
    const op_real inv = 1.0 / den;
    const op_real s = (v_rw_mps - v_mps) * inv;
    if (ds_dvrw) {
        *ds_dvrw = inv - (wheel_larger ? s * v_rw_mps * inv * inv : 0.0);
    }
    if (ds_dv) {
        *ds_dv = -inv - (wheel_larger ? 0.0 : s * v_mps * inv * inv);
    }
    return s;
}

#ifdef __cplusplus
}
#endif
#endif
