/* Controllers: FCTS (Eqs 29, 38), FC (Eqs 12, 31) and the step that chains a
 * law with the wheel inverse dynamics. ECU part: needs only op_control.h. */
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

op_real op_inverse_torque(const op_ctrl_params *p, op_real Fxf_cmd_N, op_real Fz_f_N,
                          op_real grade_rad, op_real omega_f_radps, op_real a_cmd_mps2)
{
    return op_inverse_torque_c(p, Fxf_cmd_N, Fz_f_N, cos(grade_rad), omega_f_radps, a_cmd_mps2);
}

op_real op_inverse_torque_c(const op_ctrl_params *p, op_real Fxf_cmd_N, op_real Fz_f_N,
                            op_real cos_grade, op_real omega_f_radps, op_real a_cmd_mps2)
{
    /* Front row of Eq. 3 solved for T_f; rolling resistance with the plant's
     * smooth sign (docs/paper-notes.md 4): s(u) = u / sqrt(1 + u^2), u = r_w omega / v_eps. */
    const op_real u = p->r_w_m * omega_f_radps / p->v_roll_eps_mps;
    const op_real s = u / sqrt(1.0 + u * u);
    return p->J_w_kgm2 * a_cmd_mps2 / p->r_w_m + p->r_w_m * Fxf_cmd_N
           + p->r_w_m * p->f_roll * Fz_f_N * cos_grade * s;
}

void op_ctrl_reset(const op_ctrl_params *p, op_ctrl_state *s)
{
    (void)p;
    s->grade_rad = 0.0;
    s->sin_grade = 0.0;
    s->cos_grade = 1.0;
}

void op_ctrl_step(const op_ctrl_params *p, op_ctrl_state *s, const op_ctrl_input *in,
                  op_ctrl_output *out)
{
    const op_real m = p->m_kg;
    op_real Fz_f = in->Fz_f_N;
    op_real Fxf, gain = 0.0;
    int32_t sat = 0;
    if (in->grade_rad != s->grade_rad) {
        /* the grade is piecewise constant in most maneuvers: sin/cos only when it changes */
        s->grade_rad = in->grade_rad;
        s->sin_grade = sin(in->grade_rad);
        s->cos_grade = cos(in->grade_rad);
    }
    if (p->fz_source == OP_FZ_STATIC) {
        /* static load on the grade, no acceleration or aero transfer */
        const op_real L = p->lf_m + p->lr_m;
        Fz_f = m * p->g_mps2 * (p->lr_m * s->cos_grade - p->h_cg_m * s->sin_grade) / L;
    }
    {
        /* F of Eq. 17 / Eq. 34 */
        const op_real F = -in->Fx_r_N + in->Fa_N + m * p->g_mps2 * s->sin_grade + m * in->a_ref_mps2;
        const op_real Fmax = p->mu_usable * (Fz_f > 0.0 ? Fz_f : 0.0);
        const op_real ev = in->v_mps - in->v_ref_mps;
        const op_real ex = in->x_m - in->x_ref_m;
        if (p->mode == OP_MODE_SPEED) {
            const op_real e = ev / p->e_scale;
            out->error = ev;
            if (p->kind == OP_CTRL_FCTS) {
                Fxf = op_fcts_speed_force(F, Fmax, e, &gain, &sat);
            } else {
                gain = m * p->K_mps2;
                Fxf = op_fc_speed_force(F, gain, e);
            }
        } else {
            const op_real e = ex / p->e_scale;
            const op_real ed = ev / p->edot_scale_mps;
            out->error = ex;
            if (p->kind == OP_CTRL_FCTS) {
                Fxf = op_fcts_position_force(F, Fmax, p->r_ratio, e, ed, &gain, &sat);
            } else {
                gain = m * p->K2_mps2;
                Fxf = op_fc_position_force(F, m * p->K1_mps2, gain, e, ed);
            }
        }
        out->F_N = F;
        out->Fmax_N = Fmax;
        out->Fxf_cmd_N = Fxf;
        out->gain_N = gain;
        out->saturated = sat;
        /* acceleration the commanded force produces, for the wheel's inertia term */
        out->T_req_Nm = op_inverse_torque_c(p, Fxf, Fz_f, s->cos_grade, in->omega_f_radps,
                                            in->a_ref_mps2 + (Fxf - F) / m);
    }
}
