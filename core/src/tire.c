/* Tire block: Eq. 7 (Magic Formula) and Eq. 8 (slip), regularised (docs/paper-notes.md 3). */
#include "onepedal/op_tire.h"

#include <math.h>

op_real op_tire_mu(const op_tire_params *p, op_real d_scale, op_real slip, op_real *dmu_dslip)
{
    const op_real bs = p->B * slip;
    const op_real phi = atan(bs);
    const op_real d = p->D * d_scale;
    if (dmu_dslip) {
        /* d/dsigma D sin(C atan(B sigma)) = D C B cos(C phi) / (1 + (B sigma)^2) */
        *dmu_dslip = d * p->C * p->B * cos(p->C * phi) / (1.0 + bs * bs);
    }
    return d * sin(p->C * phi); /* Eq. 7 */
}

op_real op_tire_slip(op_real v_rw_mps, op_real v_mps, op_real v_eps_mps,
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

op_real op_tire_peak_slip(const op_tire_params *p)
{
    if (p->C <= 1.0) {
        return INFINITY;
    }
    /* C atan(B s) = pi/2 */
    return tan(0.5 * OP_PI / p->C) / p->B;
}
