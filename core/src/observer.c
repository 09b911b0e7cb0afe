/* Stage `observer` (estimator): Kalman filter of speed and accelerometer offset, model forces and
 * loads, position with GNSS, and the friction fit (op_observer.h). */
#include "onepedal/op_observer.h"

#include <math.h>

#define OP_PARAMS_TYPE op_observer_params
static const op_field k_fields[] = {OP_FRICTION_FIELDS(OP_STAGE_FRICTION_FIELD) OP_OBSERVER_FIELDS(OP_STAGE_FIELD)};
#undef OP_PARAMS_TYPE

void op_observer_reset(const op_observer_params *p, op_observer_state *s)
{
    s->have = 0;
    s->t_prev_s = 0.0;
    s->v = s->d = 0.0;
    s->P[0] = s->P[3] = 1.0;
    s->P[1] = s->P[2] = 0.0;
    s->x_m = p->x0_m;
    s->gnss_x_prev = NAN;
    s->t0_s = 0.0;
    {
        const op_real L = p->lf_m + p->lr_m;
        s->ka = 0.5 * p->rho_kgpm3 * p->cd * p->area_m2;
        s->c_lt = p->m_kg * p->h_cg_m / L;
        s->kf = p->m_kg * p->g_mps2 * p->lr_m / L;
        s->kr = p->m_kg * p->g_mps2 * p->lf_m / L;
        s->kfs = p->m_kg * p->h_cg_m * p->g_mps2 / L;
        s->krs = p->h_a_m / L;
    }
    op_friction_reset(&p->fr, &s->fr);
}

/* Kalman update of [v, d] with a measurement of v (H = [1, 0]). */
static void update_v(op_observer_state *s, op_real z, op_real pred, op_real var)
{
    const op_real S = s->P[0] + var;
    const op_real k0 = s->P[0] / S, k1 = s->P[2] / S;
    const op_real r = z - pred;
    op_real P0 = s->P[0], P1 = s->P[1], P2 = s->P[2], P3 = s->P[3];
    s->v += k0 * r;
    s->d += k1 * r;
    s->P[0] = (1.0 - k0) * P0;
    s->P[1] = (1.0 - k0) * P1;
    s->P[2] = P2 - k1 * P0;
    s->P[3] = P3 - k1 * P1;
}

void op_observer_step(const op_observer_params *p, op_observer_state *s, const op_meas *in, op_knowledge *out)
{
    const op_real r = p->fr.r_w_m;
    const op_real v_rear = r * in->omega_r_radps;
    op_real a, grade, Fa, Af, Ar, Fzf, Fzr, sg, cg, u;
    if (!s->have) {
        /* start at the rear wheel's speed, no acceleration: the offset is the reading itself */
        s->v = v_rear;
        s->d = isfinite(in->a_mps2) ? in->a_mps2 : 0.0;
        s->have = 1;
        s->t0_s = in->t_s;
    } else {
        const op_real dt = in->t_s - s->t_prev_s;
        if (dt > 0.0) {
            /* predict: dv = (a_meas - d) dt; P = F P F' + Q with F = [[1, -dt], [0, 1]] */
            const op_real qa = p->acc_noise_mps2 * dt, qd = p->offset_walk * p->offset_walk * dt;
            const op_real P0 = s->P[0], P1 = s->P[1], P2 = s->P[2], P3 = s->P[3];
            s->v += dt * (in->a_mps2 - s->d);
            s->P[0] = P0 - dt * (P1 + P2) + dt * dt * P3 + qa * qa;
            s->P[1] = P1 - dt * P3;
            s->P[2] = P2 - dt * P3;
            s->P[3] = P3 + qd;
            s->x_m += dt * s->v;
        }
        update_v(s, v_rear, s->v, p->wheel_noise_mps * p->wheel_noise_mps);
    }
    if (isfinite(in->x_m) && in->x_m != s->gnss_x_prev) {
        /* a new GNSS fix, gnss_delay old: compare with the estimate that far back */
        const op_real a_now = in->a_mps2 - s->d;
        s->gnss_x_prev = in->x_m;
        if (isfinite(in->v_mps) && p->gnss_speed_noise_mps > 0.0)
            update_v(s, in->v_mps, s->v - a_now * p->gnss_delay_s, p->gnss_speed_noise_mps * p->gnss_speed_noise_mps);
        s->x_m += p->gnss_pos_gain * (in->x_m - (s->x_m - s->v * p->gnss_delay_s));
    }
    s->t_prev_s = in->t_s;
    a = in->a_mps2 - s->d;
    sg = s->d / p->g_mps2;
    sg = sg > 1.0 ? 1.0 : (sg < -1.0 ? -1.0 : sg);
    grade = asin(sg);
    cg = sqrt(1.0 - sg * sg); /* cos(asin x): no sin/cos of the grade */
    Fa = s->ka * s->v * fabs(s->v);
    /* Eqs 4-5 at the estimated grade, aero force and acceleration (constants from reset) */
    Af = -s->kfs * sg - Fa * s->krs + s->kf * cg;
    Ar = s->kfs * sg + Fa * s->krs + s->kr * cg;
    Fzf = Af - s->c_lt * a;
    Fzr = Ar + s->c_lt * a;
    u = r * in->omega_r_radps / p->fr.v_roll_eps_mps;
    out->t_s = in->t_s;
    out->x_m = s->x_m;
    out->v_mps = s->v;
    out->omega_f_radps = in->omega_f_radps;
    out->omega_r_radps = in->omega_r_radps;
    out->a_mps2 = a;
    out->T_hub_Nm = in->T_hub_Nm;
    out->grade_rad = grade;
    out->Fa_N = Fa;
    out->Fx_r_N = -p->fr.f_roll * Fzr * cg * (u / sqrt(1.0 + u * u)); /* the free rear wheel rolls */
    out->Fz_f_N = Fzf;
    out->mu_peak = NAN; /* the road's friction is not measured */
    if (in->t_s - s->t0_s >= p->warmup_s) {
        /* the fit reads the filtered speed: not before the filter has settled from its first guess */
        op_friction_update(&p->fr, &s->fr, in->t_s, in->omega_f_radps, s->v, in->T_hub_Nm, Fzf, cg, &out->mu_hat,
                           &out->mu_conf);
    } else {
        out->mu_hat = s->fr.theta;
        out->mu_conf = 0.0;
    }
}

static int32_t check_(const void *pv)
{
    const op_observer_params *p = (const op_observer_params *)pv;
    return p->fr.mu_lo < p->fr.mu_hi ? OP_OK : OP_ERR_BAD_INPUT;
}
static void reset_(const void *p, void *s) { op_observer_reset((const op_observer_params *)p, (op_observer_state *)s); }
static void step_(const void *p, void *s, const op_meas *in, op_knowledge *out)
{
    op_observer_step((const op_observer_params *)p, (op_observer_state *)s, in, out);
}

const op_stage op_observer_stage = {
    "observer", OP_ROLE_ESTIMATOR,
    "speed, acceleration and grade from the rear wheels and the accelerometer (Kalman filter), model loads and forces, position with GNSS, and mu_hat",
    k_fields, OP_COUNT(k_fields), sizeof(op_observer_params), sizeof(op_observer_state),
    check_, reset_, 0, step_, 0, 0};
