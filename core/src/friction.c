/* Stage `friction` (estimator): measurements passed on + RLS fit of mu_max from the driven axles. */
#include "onepedal/op_friction.h"

#include <math.h>

#include "onepedal/op_tire.h"

#define OP_PARAMS_TYPE op_friction_params
static const op_field k_fields[] = {OP_FRICTION_FIELDS(OP_STAGE_FIELD)};
#undef OP_PARAMS_TYPE

void op_friction_restart(op_friction_state *s)
{
    int a;
    s->have_prev = 0;
    s->win_s = 0.0;
    for (a = 0; a < 2; ++a) s->ax[a].win_F_Ns = s->ax[a].win_Fz_Ns = s->ax[a].win_fFz_Ns = s->ax[a].win_Fy_Ns = 0.0;
}

void op_friction_reset(const op_friction_params *p, op_friction_state *s)
{
    int a;
    s->t_prev_s = 0.0;
    for (a = 0; a < 2; ++a) {
        op_friction_axle *x = &s->ax[a];
        x->omega_prev_radps = x->T_prev_Nm = x->slip_prev = x->Fz_prev_N = x->Fy_prev_N = x->win_omega0_radps = 0.0;
    }
    op_friction_restart(s);
    s->theta = p->mu_prior;
    /* P in units of the measurement variance: the prior weighs (noise/prior_std)^2 samples */
    s->P0 = (p->mu_prior_std / p->mu_noise) * (p->mu_prior_std / p->mu_noise);
    s->P = s->P0;
    s->dt_lam = -1.0;
    s->inv_lam = 1.0;
    s->inv_r = 1.0 / p->r_w_m;
    s->r_per_veps = p->r_w_m / p->v_roll_eps_mps;
}

static op_real slip_of(const op_friction_params *p, op_real omega_radps, op_real v_mps)
{
    return op_tire_slip_i(p->r_w_m * omega_radps, v_mps, p->v_slip_eps_mps, 0, 0); /* the plant's definition */
}

/* The tick's mean torque, slip and load (trapezoids) into one axle's window integrals. */
static void gather(const op_friction_params *p, const op_friction_state *s, op_friction_axle *x,
                   const op_friction_sample *in, op_real slip, op_real dt, op_real cos_grade)
{
    const op_real T = 0.5 * (in->T_hub_Nm + x->T_prev_Nm);
    const op_real w = 0.5 * (in->omega_radps + x->omega_prev_radps);
    const op_real Fz = 0.5 * (in->Fz_N + x->Fz_prev_N);
    const op_real u = s->r_per_veps * w;
    const op_real roll = p->r_w_m * p->f_roll * Fz * cos_grade * (u / sqrt(1.0 + u * u));
    const op_real f = op_sin_c_atan(p->C_model, p->B_model * 0.5 * (slip + x->slip_prev), 0);
    if (s->win_s <= 0.0) x->win_omega0_radps = x->omega_prev_radps;
    x->win_F_Ns += dt * (T - roll) * s->inv_r;
    x->win_Fz_Ns += dt * Fz;
    x->win_fFz_Ns += dt * f * Fz;
    x->win_Fy_Ns += dt * 0.5 * (in->Fy_N + x->Fy_prev_N);
}

/* One sample of Eq. 3 over the closed window of length Tw into the fit (the wheel's acceleration over the
 * window, so the encoder's noise is not differentiated per tick). */
static void fit(const op_friction_params *p, op_friction_state *s, const op_friction_axle *x, op_real omega_radps,
                op_real v_mps, op_real Tw)
{
    const op_real Fzm = x->win_Fz_Ns / Tw;
    const op_real fw = Fzm > 0.0 ? x->win_fFz_Ns / x->win_Fz_Ns : 0.0;
    const op_real Fx = x->win_F_Ns / Tw - p->J_w_kgm2 * (omega_radps - x->win_omega0_radps) / Tw * s->inv_r;
    const op_real wgt = Tw / p->window_s; /* a longer window averages more */
    if (Fzm > 0.0 && fabs(fw) >= p->min_excitation && fabs(v_mps) >= p->min_speed_mps && isfinite(Fx)) {
        const op_real mu_x = Fx / Fzm;
        op_real K;
        const op_real mu_y = x->win_Fy_Ns / Tw / Fzm;
        if (mu_y == 0.0) {
            if (fabs(mu_x - s->theta * fw) > p->jump) s->P = s->P0; /* a step: forget the old road */
            K = s->P * fw * wgt / (1.0 + s->P * fw * fw * wgt);
            s->theta += K * (mu_x - s->theta * fw);
            s->P *= 1.0 - K * fw;
        } else {
            /* in a curve (op_friction.h): the ellipse mu_x = f sqrt(mu_max^2 - mu_y^2) is mu_x' = f mu_max with
             * mu_x' = sign(f) sqrt(mu_x^2 + (f mu_y)^2): the same one-parameter fit, with no singularity where the
             * curve takes nearly all the friction */
            const op_real fy = fw * mu_y;
            const op_real mx = copysign(sqrt(mu_x * mu_x + fy * fy), fw);
            if (fabs(mx - s->theta * fw) > p->jump) s->P = s->P0;
            K = s->P * fw * wgt / (1.0 + s->P * fw * fw * wgt);
            s->theta += K * (mx - s->theta * fw);
            s->P *= 1.0 - K * fw;
        }
    }
}

void op_friction_output(const op_friction_params *p, const op_friction_state *s, op_real *mu_hat, op_real *mu_conf)
{
    *mu_hat = s->theta < p->mu_lo ? p->mu_lo : (s->theta > p->mu_hi ? p->mu_hi : s->theta);
    *mu_conf = 1.0 - s->P / s->P0;
}

void op_friction_update(const op_friction_params *p, op_friction_state *s, op_real t_s, op_real v_mps,
                        const op_friction_sample ax[2], op_real cos_grade, op_real *mu_hat, op_real *mu_conf)
{
    /* the axles with a force the car knows: the driven one, and the rear with a motor on each axle */
    const int n = p->layout == OP_LAYOUT_AWD ? 2 : 1;
    const op_real dt = t_s - s->t_prev_s;
    op_real slip[2];
    int a;
    for (a = 0; a < n; ++a) slip[a] = slip_of(p, ax[a].omega_radps, v_mps);
    if (s->have_prev && dt > 0.0) {
        for (a = 0; a < n; ++a) gather(p, s, &s->ax[a], &ax[a], slip[a], dt, cos_grade);
        s->win_s += dt;
        if (s->win_s >= p->window_s * (1.0 - 1e-9)) {
            const op_real Tw = s->win_s;
            /* forgetting per elapsed time: the variance grows while the fit cannot update. Windows have
             * one length up to the rounding of t = k dt: exp once */
            if (fabs(Tw - s->dt_lam) > 1e-9 * Tw) {
                s->dt_lam = Tw;
                s->inv_lam = exp(Tw / p->memory_s);
            }
            s->P *= s->inv_lam;
            if (s->P > s->P0) s->P = s->P0;
            for (a = 0; a < n; ++a) fit(p, s, &s->ax[a], ax[a].omega_radps, v_mps, Tw); /* one sample per axle */
            op_friction_restart(s);
        }
    }
    s->have_prev = 1;
    s->t_prev_s = t_s;
    for (a = 0; a < n; ++a) {
        op_friction_axle *x = &s->ax[a];
        x->omega_prev_radps = ax[a].omega_radps;
        x->T_prev_Nm = ax[a].T_hub_Nm;
        x->slip_prev = slip[a];
        x->Fz_prev_N = ax[a].Fz_N;
        x->Fy_prev_N = ax[a].Fy_N;
    }
    op_friction_output(p, s, mu_hat, mu_conf);
}

void op_friction_step(const op_friction_params *p, op_friction_state *s, const op_meas *in, op_knowledge *out)
{
#define COPY(name, unit, desc) out->name = in->name;
    OP_VEHICLE_SIGNALS(COPY)
#undef COPY
    op_friction_estimate(p, s, in, &out->mu_hat, &out->mu_conf);
}

void op_friction_estimate(const op_friction_params *p, op_friction_state *s, const op_meas *in, op_real *mu_hat,
                          op_real *mu_conf)
{
    op_friction_sample ax[2];
    ax[OP_FRICTION_F].omega_radps = in->omega_f_radps;
    ax[OP_FRICTION_F].T_hub_Nm = in->T_hub_Nm;
    ax[OP_FRICTION_F].Fz_N = in->Fz_f_N;
    ax[OP_FRICTION_F].Fy_N = isfinite(in->Fy_f_N) ? in->Fy_f_N : 0.0;
    ax[OP_FRICTION_R].omega_radps = in->omega_r_radps;
    ax[OP_FRICTION_R].T_hub_Nm = in->T_hub_r_Nm;
    ax[OP_FRICTION_R].Fz_N = in->Fz_r_N;
    ax[OP_FRICTION_R].Fy_N = isfinite(in->Fy_r_N) ? in->Fy_r_N : 0.0;
    op_friction_update(p, s, in->t_s, in->v_mps, ax, cos(in->grade_rad), mu_hat, mu_conf);
}

static int32_t check_(const void *pv, const char **why)
{
    const op_friction_params *p = (const op_friction_params *)pv;
    if (p->mu_lo < p->mu_hi) return OP_OK;
    if (why) *why = "estimator.friction.mu_lo: must be below estimator.friction.mu_hi";
    return OP_ERR_BAD_INPUT;
}
static void reset_(const void *p, void *s) { op_friction_reset((const op_friction_params *)p, (op_friction_state *)s); }
static void step_(const void *p, void *s, const op_meas *in, op_knowledge *out)
{
    op_friction_step((const op_friction_params *)p, (op_friction_state *)s, in, out);
}

static int32_t caps_(const void *p)
{
    (void)p;
    return OP_CAP_MU_HAT;
}

const op_stage op_friction_stage = {
    "friction", OP_ROLE_ESTIMATOR,
    "the measurements passed on, plus mu_hat: an RLS fit of mu_max from the driven axles' slip and the force their hub torque implies",
    k_fields, OP_COUNT(k_fields), sizeof(op_friction_params), sizeof(op_friction_state),
    check_, reset_, 0, step_, 0, 0, 0, caps_, 0};
