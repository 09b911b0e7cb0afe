/* Tire block: Eq. 7 (Magic Formula) and Eq. 8 (slip), regularised (docs/paper-notes.md 3). */
#include "onepedal/op_tire.h"

#include <math.h>

op_real op_tire_mu(const op_tire_params *p, op_real d_scale, op_real slip, op_real *dmu_dslip)
{
    return op_tire_mu_i(p, d_scale, slip, dmu_dslip);
}

op_real op_tire_slip(op_real v_rw_mps, op_real v_mps, op_real v_eps_mps,
                     op_real *ds_dvrw, op_real *ds_dv)
{
    return op_tire_slip_i(v_rw_mps, v_mps, v_eps_mps, ds_dvrw, ds_dv);
}

op_real op_tire_peak_slip(const op_tire_params *p)
{
    if (p->C <= 1.0) {
        return INFINITY;
    }
    /* C atan(B s) = pi/2 */
    return tan(0.5 * OP_PI / p->C) / p->B;
}
