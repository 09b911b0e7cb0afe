/* Stage `observer` (estimator): Kalman filter of speed, grade and accelerometer bias, model forces and
 * loads, position with GNSS, and the friction fit (op_observer.h). */
#include "onepedal/op_observer.h"

#include <math.h>

#include "onepedal/op_tire.h"

#define OP_PARAMS_TYPE op_observer_params
static const op_field k_fields[] = {OP_FRICTION_FIELDS(OP_STAGE_FRICTION_FIELD) OP_OBSERVER_FIELDS(OP_STAGE_FIELD)};
#undef OP_PARAMS_TYPE

void op_observer_reset(const op_observer_params *p, op_observer_state *s)
{
    int i;
    s->have = 0;
    s->t_prev_s = 0.0;
    s->x[0] = s->x[1] = s->x[2] = 0.0;
    for (i = 0; i < 9; ++i) s->P[i] = 0.0;
    s->P[0] = s->P[4] = 1.0;
    s->P[8] = p->use_model ? p->bias_prior_std * p->bias_prior_std : 0.0; /* no model: b stays 0, s + b reads as grade */
    s->x_m = p->x0_m;
    s->gnss_x_prev = NAN;
    s->t0_s = 0.0;
    s->t_brake_s = s->t_busy_f_s = -INFINITY;
    s->wheel_used = 0;
    {
        /* Eqs 4-5 in the loop's axle frame: 'f' is the driven axle; driving the rear, its load gains what the
         * front's loses (the transfer terms change sign, lf and lr change places) */
        const op_real L = p->lf_m + p->lr_m, r = p->fr.r_w_m;
        const int32_t rear = p->fr.layout == OP_LAYOUT_RWD;
        s->ka = 0.5 * p->rho_kgpm3 * p->cd * p->area_m2;
        s->c_lt = rear ? -(p->m_kg * p->h_cg_m / L) : p->m_kg * p->h_cg_m / L;
        s->kf = p->m_kg * p->g_mps2 * (rear ? p->lf_m : p->lr_m) / L;
        s->kr = p->m_kg * p->g_mps2 * (rear ? p->lr_m : p->lf_m) / L;
        s->kfs = rear ? -(p->m_kg * p->h_cg_m * p->g_mps2 / L) : p->m_kg * p->h_cg_m * p->g_mps2 / L;
        s->krs = rear ? -(p->h_a_m / L) : p->h_a_m / L;
        s->kw = 2.0 * p->fr.J_w_kgm2 / (r * r * p->m_kg); /* both axles, Eq. 3 with d omega/dt = (dv/dt)/r */
    }
    op_friction_reset(&p->fr, &s->fr);
}

/* Kalman update of x = [v, s, b] with a scalar measurement z = h x + noise of variance var
 * (r = z - h x_pred given); Joseph-free form, P kept symmetric. */
static void update(op_observer_state *s, const op_real h[3], op_real r, op_real var)
{
    op_real Ph[3], S, K[3];
    int i, j;
    for (i = 0; i < 3; ++i) Ph[i] = s->P[3 * i] * h[0] + s->P[3 * i + 1] * h[1] + s->P[3 * i + 2] * h[2];
    S = h[0] * Ph[0] + h[1] * Ph[1] + h[2] * Ph[2] + var;
    for (i = 0; i < 3; ++i) K[i] = Ph[i] / S;
    for (i = 0; i < 3; ++i) s->x[i] += K[i] * r;
    for (i = 0; i < 3; ++i)
        for (j = i; j < 3; ++j) s->P[3 * i + j] = s->P[3 * j + i] = s->P[3 * i + j] - K[i] * Ph[j];
}

/* Predict over dt > 0: dv = (a_meas - s - b) dt; P = F P F' + Q, F = [[1, -dt, -dt], [0, 1, 0], [0, 0, 1]];
 * the position integrates the predicted speed. */
static void predict(const op_observer_params *p, op_observer_state *s, op_real am, op_real dt)
{
    op_real FP[9];
    int j;
    s->x[0] += dt * (am - s->x[1] - s->x[2]);
    for (j = 0; j < 3; ++j) {
        FP[j] = s->P[j] - dt * (s->P[3 + j] + s->P[6 + j]);
        FP[3 + j] = s->P[3 + j];
        FP[6 + j] = s->P[6 + j];
    }
    for (j = 0; j < 3; ++j) {
        /* (F P) F': column j of F' is row j of F */
        s->P[3 * j] = FP[3 * j] - dt * (FP[3 * j + 1] + FP[3 * j + 2]);
        s->P[3 * j + 1] = FP[3 * j + 1];
        s->P[3 * j + 2] = FP[3 * j + 2];
    }
    s->P[0] += 0.5 * p->acc_density * p->acc_density * dt; /* white to dt/2: density^2 / (2 dt) per sample */
    s->P[4] += p->grade_walk * p->grade_walk * dt;
    if (p->use_model) s->P[8] += p->bias_walk * p->bias_walk * dt;
    s->x_m += dt * s->x[0];
}

/* mu_hat and its confidence: the friction fit (op_friction.h) at the model loads Fzf, Fzr and cos(grade) cg. */
static void fit_friction(const op_observer_params *p, op_observer_state *s, const op_meas *in, op_real Fzf, op_real Fzr,
                         op_real cg, op_knowledge *out)
{
    const op_real Fyf = isfinite(out->Fy_f_N) ? out->Fy_f_N : 0.0, Fyr = isfinite(out->Fy_r_N) ? out->Fy_r_N : 0.0;
    if (in->t_s - s->t0_s >= p->warmup_s) {
        /* the fit reads the filtered speed: not before the filter has settled from its first guess, and
         * not while the speed is too uncertain to tell the slip (it holds; its confidence says so) */
        const op_real vs = fabs(s->x[0]) > p->fr.v_slip_eps_mps ? fabs(s->x[0]) : p->fr.v_slip_eps_mps;
        const op_real q = sqrt(s->P[0] > 0.0 ? s->P[0] : 0.0) / vs / p->fit_slip_std;
        if (q <= 1.0) {
            op_friction_sample ax[2];
            ax[OP_FRICTION_F].omega_radps = in->omega_f_radps;
            ax[OP_FRICTION_F].T_hub_Nm = in->T_hub_Nm;
            ax[OP_FRICTION_F].Fz_N = Fzf;
            ax[OP_FRICTION_F].Fy_N = Fyf;
            ax[OP_FRICTION_R].omega_radps = in->omega_r_radps;
            ax[OP_FRICTION_R].T_hub_Nm = in->T_hub_r_Nm;
            ax[OP_FRICTION_R].Fz_N = Fzr;
            ax[OP_FRICTION_R].Fy_N = Fyr;
            op_friction_update(&p->fr, &s->fr, in->t_s, s->x[0], ax, cg, &out->mu_hat, &out->mu_conf);
        } else {
            /* no sample: the window restarts when the speed is known again, the variance forgets */
            op_friction_restart(&s->fr);
            op_friction_output(&p->fr, &s->fr, &out->mu_hat, &out->mu_conf);
        }
        out->mu_conf /= 1.0 + q * q;
    } else {
        out->mu_hat = s->fr.theta;
        out->mu_conf = 0.0;
    }
}

/* With a motor on each axle (op_observer.h): each axle's wheel is a speed measurement while its torque asks at most
 * free_wheel_mu of its model load, and wheel_settle after; the slip that utilisation can cause on the least road
 * adds to its noise, as an error held over wheel_settle (a variance density 2 sigma^2 wheel_settle: the same
 * weight at any tick). */
static void wheels_awd(const op_observer_params *p, op_observer_state *s, const op_meas *in, op_real am, op_real dt)
{
    static const op_real h_v[3] = {1.0, 0.0, 0.0};
    const op_real r = p->fr.r_w_m;
    const op_real slope = p->fr.B_model * p->fr.C_model * p->free_wheel_mu; /* the least road's slip stiffness */
    op_real sg = s->x[1] / p->g_mps2, cg, Fa, a, Fz[2];
    const op_real w[2] = {in->omega_f_radps, in->omega_r_radps};
    const op_real T[2] = {in->T_hub_Nm, in->T_hub_r_Nm};
    op_real *busy[2];
    int i;
    busy[0] = &s->t_busy_f_s;
    busy[1] = &s->t_brake_s;
    sg = sg > 1.0 ? 1.0 : (sg < -1.0 ? -1.0 : sg);
    cg = sqrt(1.0 - sg * sg);
    Fa = s->ka * s->x[0] * fabs(s->x[0]);
    a = am - s->x[1] - s->x[2];
    Fz[0] = -s->kfs * sg - Fa * s->krs + s->kf * cg - s->c_lt * a; /* Eqs 4-5 at the predicted state */
    Fz[1] = s->kfs * sg + Fa * s->krs + s->kr * cg + s->c_lt * a;
    s->wheel_used = 0;
    for (i = 0; i < 2; ++i) {
        const op_real util = Fz[i] > 0.0 && isfinite(T[i]) ? fabs(T[i]) / (r * Fz[i]) : INFINITY;
        if (!(util <= p->free_wheel_mu)) *busy[i] = in->t_s;
        if (in->t_s - *busy[i] > p->wheel_settle_s) {
            const op_real sv = s->x[0] * util / slope; /* the speed error its slip can make [m/s] */
            update(s, h_v, r * w[i] - s->x[0],
                   0.5 * p->wheel_density * p->wheel_density / dt + 2.0 * sv * sv * p->wheel_settle_s / dt);
            s->wheel_used |= i == 0 ? 2 : 1;
        }
    }
}

void op_observer_step(const op_observer_params *p, op_observer_state *s, const op_meas *in, op_knowledge *out)
{
    const int32_t awd = p->fr.layout == OP_LAYOUT_AWD;
    static const op_real h_v[3] = {1.0, 0.0, 0.0};
    const op_real r = p->fr.r_w_m;
    const op_real v_rear = r * in->omega_r_radps;
    const op_real am = isfinite(in->a_mps2) ? in->a_mps2 : 0.0;
    const op_real dt = s->have ? in->t_s - s->t_prev_s : 0.0;
    op_real a, grade, Fa, Af, Ar, Fzf, Fzr, sg, cg, u;
    if (!s->have) {
        /* start at the rear wheel's speed, no acceleration, no bias: the reading is the grade */
        s->x[0] = v_rear;
        s->x[1] = am;
        s->x[2] = 0.0;
        s->have = 1;
        s->t0_s = in->t_s;
    } else {
        if (dt > 0.0) predict(p, s, am, dt);
        /* the rear wheel is a speed measurement while it rolls freely (op_observer.h): not while its
         * brakes act and wheel_settle after */
        if (isfinite(in->T_brake_r_Nm) && in->T_brake_r_Nm > p->free_wheel_torque_Nm) s->t_brake_s = in->t_s;
        s->wheel_used = 0;
        if (awd) {
            if (dt > 0.0) wheels_awd(p, s, in, am, dt);
        } else if (dt > 0.0 && in->t_s - s->t_brake_s > p->wheel_settle_s) {
            update(s, h_v, v_rear - s->x[0], 0.5 * p->wheel_density * p->wheel_density / dt); /* density^2 / (2 dt) */
            s->wheel_used = 1;
        }
    }
    if (isfinite(in->x_m) && in->x_m != s->gnss_x_prev) {
        /* a new GNSS fix, gnss_delay old: compare with the estimate that far back */
        const op_real a_now = am - s->x[1] - s->x[2];
        s->gnss_x_prev = in->x_m;
        if (isfinite(in->v_mps) && p->gnss_speed_noise_mps > 0.0)
            update(s, h_v, in->v_mps - (s->x[0] - a_now * p->gnss_delay_s),
                   p->gnss_speed_noise_mps * p->gnss_speed_noise_mps);
        s->x_m += p->gnss_pos_gain * (in->x_m - (s->x_m - s->x[0] * p->gnss_delay_s));
    }
    sg = s->x[1] / p->g_mps2;
    sg = sg > 1.0 ? 1.0 : (sg < -1.0 ? -1.0 : sg);
    cg = sqrt(1.0 - sg * sg); /* cos(asin x): no sin/cos of the grade */
    Fa = s->ka * s->x[0] * fabs(s->x[0]);
    u = r * in->omega_r_radps / p->fr.v_roll_eps_mps;
    /* with a motor on each axle both hubs' torques drive the car, and both wheels must roll with it */
    const op_real T_drive = awd ? in->T_hub_Nm + in->T_hub_r_Nm : in->T_hub_Nm;
    if (p->use_model && dt > 0.0 && isfinite(T_drive) && isfinite(in->a_mps2) &&
        fabs(op_tire_slip_i(r * in->omega_f_radps, s->x[0], p->fr.v_slip_eps_mps, 0, 0)) <= p->model_slip_gate &&
        (!awd || fabs(op_tire_slip_i(r * in->omega_r_radps, s->x[0], p->fr.v_slip_eps_mps, 0, 0)) <= p->model_slip_gate)) {
        /* the powertrain model (Eqs 1, 3; op_observer.h): z = a_meas - u + k a_meas = (1 + k) b + k s */
        const op_real m = p->m_kg;
        const op_real roll = p->fr.f_roll * m * p->g_mps2 * cg * cg * (u / sqrt(1.0 + u * u)); /* both axles */
        const op_real um = (T_drive / r - roll - Fa) / m;
        const op_real z = am - um + s->kw * am;
        const op_real h_m[3] = {0.0, s->kw, 1.0 + s->kw};
        const op_real sa = p->acc_density * p->acc_density * 0.5 / dt; /* the reading's own noise per sample */
        const op_real sm = p->model_force_density / m;
        update(s, h_m, z - (h_m[1] * s->x[1] + h_m[2] * s->x[2]), 0.5 * sm * sm / dt + sa);
        sg = s->x[1] / p->g_mps2;
        sg = sg > 1.0 ? 1.0 : (sg < -1.0 ? -1.0 : sg);
        cg = sqrt(1.0 - sg * sg);
    }
    s->t_prev_s = in->t_s;
    a = am - s->x[1] - s->x[2];
    grade = asin(sg);
    /* Eqs 4-5 at the estimated grade, aero force and acceleration (constants from reset) */
    Af = -s->kfs * sg - Fa * s->krs + s->kf * cg;
    Ar = s->kfs * sg + Fa * s->krs + s->kr * cg;
    Fzf = Af - s->c_lt * a;
    Fzr = Ar + s->c_lt * a;
    out->t_s = in->t_s;
    out->x_m = s->x_m;
    out->v_mps = s->x[0];
    out->omega_f_radps = in->omega_f_radps;
    out->omega_r_radps = in->omega_r_radps;
    out->a_mps2 = a;
    out->T_hub_Nm = in->T_hub_Nm;
    out->grade_rad = grade;
    out->Fa_N = Fa;
    out->Fx_r_N = -p->fr.f_roll * Fzr * cg * (u / sqrt(1.0 + u * u)); /* the free rear wheel rolls */
    out->Fz_f_N = Fzf;
    out->mu_peak = NAN; /* the road's friction is not measured */
    out->T_brake_r_Nm = in->T_brake_r_Nm;
    out->T_hub_r_Nm = in->T_hub_r_Nm;
    out->Fz_r_N = Fzr;
    out->kappa_1pm = in->kappa_1pm;
    out->Fy_f_N = out->Fy_r_N = 0.0;
    if (isfinite(in->kappa_1pm) && in->kappa_1pm != 0.0) {
        /* the path's lateral forces at the estimated speed (the steady single-track model, op_plant.h) */
        const op_real may = p->m_kg * s->x[0] * s->x[0] * in->kappa_1pm / (p->lf_m + p->lr_m);
        const int32_t rear = p->fr.layout == OP_LAYOUT_RWD;
        out->Fy_f_N = may * (rear ? p->lf_m : p->lr_m);
        out->Fy_r_N = may * (rear ? p->lr_m : p->lf_m);
    }
    fit_friction(p, s, in, Fzf, Fzr, cg, out);
}

static int32_t check_(const void *pv, const char **why)
{
    const op_observer_params *p = (const op_observer_params *)pv;
    if (p->fr.mu_lo < p->fr.mu_hi) return OP_OK;
    if (why) *why = "estimator.friction.mu_lo: must be below estimator.friction.mu_hi";
    return OP_ERR_BAD_INPUT;
}
static void reset_(const void *p, void *s) { op_observer_reset((const op_observer_params *)p, (op_observer_state *)s); }
static void step_(const void *p, void *s, const op_meas *in, op_knowledge *out)
{
    op_observer_step((const op_observer_params *)p, (op_observer_state *)s, in, out);
}

static int32_t caps_(const void *p)
{
    (void)p;
    return OP_CAP_MU_HAT | OP_CAP_STATE;
}

const op_stage op_observer_stage = {
    "observer", OP_ROLE_ESTIMATOR,
    "speed, acceleration, grade and accelerometer bias from the free wheels (with a motor on each axle: the lightly loaded ones), the accelerometer and the powertrain model (Kalman filter), model loads and forces, position with GNSS, and mu_hat",
    k_fields, OP_COUNT(k_fields), sizeof(op_observer_params), sizeof(op_observer_state),
    check_, reset_, 0, step_, 0, 0, 0, caps_, 0};
