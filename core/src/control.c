/* Shared pieces of the controllers: the laws of the paper (Eqs 12, 29, 31, 38),
 * the net force F (Eqs 17, 34) and the wheel inverse dynamics (Eq. 3).
 * ECU part: needs only op_control.h. */
#include "onepedal/op_control.h"

#include <math.h>

static op_real sgn(op_real a) { return (a > 0.0) - (a < 0.0); }

op_real op_fcts_speed_force(op_real F_N, op_real Fmax_N, op_real e, op_real *gain_N, int32_t *sat)
{
    const op_real aF = fabs(F_N);
    if (aF > Fmax_N) {
        /* Eq. 29, first case: the demand alone exceeds the capacity */
        if (gain_N) *gain_N = 0.0;
        if (sat) *sat = 1;
        return Fmax_N * sgn(F_N);
    }
    {
        /* Eq. 29, stable sign (docs/paper-notes.md 1): mK = F_max - |F| (corner of Fig. 4) */
        const op_real mK = Fmax_N - aF;
        if (gain_N) *gain_N = mK;
        if (sat) *sat = 0;
        return F_N - mK * tanh(e);
    }
}

op_real op_fcts_position_force(op_real F_N, op_real Fmax_N, op_real r, op_real e,
                               op_real edot, op_real *gain_N, int32_t *sat)
{
    const op_real aF = fabs(F_N);
    if (aF > Fmax_N) {
        if (gain_N) *gain_N = 0.0;
        if (sat) *sat = 1;
        return Fmax_N * sgn(F_N); /* Eq. 38, first case */
    }
    {
        /* Eq. 38: m K2 = (F_max - |F|)/(r+1), K1 = r K2 (Eq. 36) */
        const op_real mK2 = (Fmax_N - aF) / (r + 1.0);
        if (gain_N) *gain_N = mK2;
        if (sat) *sat = 0;
        return F_N - mK2 * (r * tanh(e) + tanh(edot));
    }
}

op_real op_fc_speed_force(op_real F_N, op_real mK_N, op_real e)
{
    return F_N - mK_N * tanh(e); /* Eq. 12 / 17 */
}

op_real op_fc_position_force(op_real F_N, op_real mK1_N, op_real mK2_N, op_real e, op_real edot)
{
    return F_N - mK1_N * tanh(e) - mK2_N * tanh(edot); /* Eq. 31 / 34 */
}

op_real op_inverse_torque(const op_ctrl_model *m, op_real Fxf_cmd_N, op_real Fz_f_N,
                          op_real grade_rad, op_real omega_f_radps, op_real a_cmd_mps2)
{
    return op_inverse_torque_c(m, Fxf_cmd_N, Fz_f_N, cos(grade_rad), omega_f_radps, a_cmd_mps2);
}

op_real op_inverse_torque_c(const op_ctrl_model *m, op_real Fxf_cmd_N, op_real Fz_f_N,
                            op_real cos_grade, op_real omega_f_radps, op_real a_cmd_mps2)
{
    /* Front row of Eq. 3 solved for T_f; rolling resistance with the plant's
     * smooth sign (docs/paper-notes.md 4): s(u) = u / sqrt(1 + u^2), u = r_w omega / v_eps. */
    const op_real u = m->r_w_m * omega_f_radps / m->v_roll_eps_mps;
    const op_real s = u / sqrt(1.0 + u * u);
    return m->J_w_kgm2 * a_cmd_mps2 / m->r_w_m + m->r_w_m * Fxf_cmd_N
           + m->r_w_m * m->f_roll * Fz_f_N * cos_grade * s;
}

void op_grade_cache_reset(op_grade_cache *g)
{
    g->grade_rad = 0.0;
    g->sin_grade = 0.0;
    g->cos_grade = 1.0;
}

void op_grade_cache_update(op_grade_cache *g, op_real grade_rad)
{
    if (grade_rad != g->grade_rad) {
        g->grade_rad = grade_rad;
        g->sin_grade = sin(grade_rad);
        g->cos_grade = cos(grade_rad);
    }
}

op_ctrl_demand op_ctrl_net_force(const op_ctrl_model *m, const op_grade_cache *g, const op_ctrl_input *in)
{
    op_ctrl_demand d;
    d.Fz_f_N = in->k.Fz_f_N;
    if (m->fz_source == OP_FZ_STATIC) {
        /* static load on the grade, no acceleration or aero transfer */
        const op_real L = m->lf_m + m->lr_m;
        d.Fz_f_N = m->m_kg * m->g_mps2 * (m->lr_m * g->cos_grade - m->h_cg_m * g->sin_grade) / L;
    }
    /* F of Eq. 17 / Eq. 34 */
    d.F_N = -in->k.Fx_r_N + in->k.Fa_N + m->m_kg * m->g_mps2 * g->sin_grade + m->m_kg * in->a_ref_mps2;
    return d;
}

void op_ctrl_finish(const op_ctrl_model *m, const op_grade_cache *g, const op_ctrl_input *in,
                    const op_ctrl_demand *d, op_real Fxf_cmd_N, op_ctrl_output *out)
{
    out->F_N = d->F_N;
    out->Fxf_cmd_N = Fxf_cmd_N;
    /* acceleration the commanded force produces, for the wheel's inertia term */
    out->T_req_Nm = op_inverse_torque_c(m, Fxf_cmd_N, d->Fz_f_N, g->cos_grade, in->k.omega_f_radps,
                                        in->a_ref_mps2 + (Fxf_cmd_N - d->F_N) / m->m_kg);
}

void op_ctrl_arbitrate(const op_ctrl_model *m, const op_grade_cache *g, const op_ctrl_input *in, op_real Fmax_N,
                       op_ctrl_output *out)
{
    /* the resistances alone (no reference acceleration): what the demanded force works against */
    op_ctrl_input in0 = *in;
    op_ctrl_demand d;
    const op_real T = in->T_dem_Nm;
    in0.a_ref_mps2 = 0.0;
    d = op_ctrl_net_force(m, g, &in0);
    out->F_N = d.F_N;
    out->Fmax_N = Fmax_N;
    out->gain_N = NAN; /* no tracking law */
    out->error = 0.0;
    out->saturated = 0;
    out->T_req_Nm = T;
    {
        /* the tire force the demand asks for: op_inverse_torque_c inverted, with the acceleration that force
         * produces (T is affine in F: T = F (r + J / (m r)) + roll - J F_N / (m r)), so that |Fxf_cmd| <= F_max
         * exactly when lo <= T <= hi below */
        const op_real u = m->r_w_m * in->k.omega_f_radps / m->v_roll_eps_mps;
        const op_real roll = m->r_w_m * m->f_roll * d.Fz_f_N * g->cos_grade * (u / sqrt(1.0 + u * u));
        const op_real jr = m->J_w_kgm2 / (m->m_kg * m->r_w_m);
        out->Fxf_cmd_N = (T - roll + jr * d.F_N) / (m->r_w_m + jr);
    }
    out->T_rear_Nm = 0.0;
    out->Fmax_r_N = NAN;
    if (isfinite(Fmax_N)) {
        /* the torques that ask the tire for exactly +-F_max (Eq. 3 with the acceleration they produce) */
        const op_real hi = op_inverse_torque_c(m, Fmax_N, d.Fz_f_N, g->cos_grade, in->k.omega_f_radps,
                                               (Fmax_N - d.F_N) / m->m_kg);
        const op_real lo = op_inverse_torque_c(m, -Fmax_N, d.Fz_f_N, g->cos_grade, in->k.omega_f_radps,
                                               (-Fmax_N - d.F_N) / m->m_kg);
        if (T > hi) {
            out->T_req_Nm = hi;
            out->Fxf_cmd_N = Fmax_N;
            out->saturated = 1;
        } else if (T < lo) {
            out->T_req_Nm = lo;
            out->Fxf_cmd_N = -Fmax_N;
            out->saturated = 1;
        }
        /* the rear axle's share: the same friction on the rear load (Eqs 4-5: F_zf + F_zr = m g cos(theta));
         * braking the front cannot carry goes to the rear's friction brakes, within its bound (an actuator
         * without brakes drops it) */
        if (d.Fz_f_N > 0.0) {
            const op_real Fz_r = m->m_kg * m->g_mps2 * g->cos_grade - d.Fz_f_N;
            out->Fmax_r_N = Fmax_N / d.Fz_f_N * (Fz_r > 0.0 ? Fz_r : 0.0);
            if (T < lo) {
                const op_real lim = -out->Fmax_r_N * m->r_w_m;
                out->T_rear_Nm = T - lo > lim ? T - lo : lim;
                /* the front wheel decelerates with the whole car, the rear's braking included (Eq. 3's
                 * inertia term): the torque that keeps the front's force at its bound */
                out->T_req_Nm = op_inverse_torque_c(m, -Fmax_N, d.Fz_f_N, g->cos_grade, in->k.omega_f_radps,
                                                    (-Fmax_N - d.F_N + out->T_rear_Nm / m->r_w_m) / m->m_kg);
            }
        }
    }
}
