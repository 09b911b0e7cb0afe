/**
 * @file op_tire.h
 * @brief Longitudinal slip (Eq. 8, regularised) and Magic Formula (Eq. 7).
 */
#ifndef ONEPEDAL_OP_TIRE_H
#define ONEPEDAL_OP_TIRE_H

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

#ifdef __cplusplus
}
#endif
#endif
