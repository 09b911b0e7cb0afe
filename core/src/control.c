/* Shared pieces of the controllers: the laws of the paper (Eqs 12, 29, 31, 38),
 * the net force F (Eqs 17, 34) and the wheel inverse dynamics (Eq. 3).
 * ECU part: needs only op_control.h. */
#include "onepedal/op_control.h"

#include <math.h>

#include "onepedal/op_tanh.h"
#include "onepedal/op_tire.h"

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
        return F_N - mK * op_tanh(e);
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
        return F_N - mK2 * (r * op_tanh(e) + op_tanh(edot));
    }
}

op_real op_fcts_speed_force_lh(op_real F_N, op_real lo_N, op_real hi_N, op_real e, op_real *gain_N, int32_t *sat)
{
    if (F_N > hi_N || F_N < lo_N) {
        if (gain_N) *gain_N = 0.0;
        if (sat) *sat = 1;
        return F_N > hi_N ? hi_N : lo_N; /* Eq. 29, first case, on the side the demand leaves */
    }
    {
        /* Eq. 29, stable sign: the room on the nearer side, F_max - |F| where the bound is symmetric */
        const op_real up = hi_N - F_N, down = F_N - lo_N;
        const op_real mK = up < down ? up : down;
        if (gain_N) *gain_N = mK;
        if (sat) *sat = 0;
        return F_N - mK * op_tanh(e);
    }
}

op_real op_fcts_position_force_lh(op_real F_N, op_real lo_N, op_real hi_N, op_real r, op_real e, op_real edot,
                                  op_real *gain_N, int32_t *sat)
{
    if (F_N > hi_N || F_N < lo_N) {
        if (gain_N) *gain_N = 0.0;
        if (sat) *sat = 1;
        return F_N > hi_N ? hi_N : lo_N; /* Eq. 38, first case */
    }
    {
        const op_real up = hi_N - F_N, down = F_N - lo_N;
        const op_real mK2 = (up < down ? up : down) / (r + 1.0); /* Eq. 36 with the nearer side's room */
        if (gain_N) *gain_N = mK2;
        if (sat) *sat = 0;
        return F_N - mK2 * (r * op_tanh(e) + op_tanh(edot));
    }
}

void op_ctrl_capacity_reset(const op_ctrl_capacity *c, op_ctrl_capacity_state *s)
{
    /* C atan(B s) = pi/2; a curve with C <= 1 rises for ever: no peak to keep the wheel from */
    s->slip_peak = c->C_model > 1.0 ? tan(0.5 * OP_PI / c->C_model) / c->B_model : INFINITY;
    s->slip_prev = NAN;
    s->slip_rate = 0.0;
    s->share = 1.0;
}

op_real op_ctrl_known_slip(const op_ctrl_capacity *c, op_real r_w_m, const op_knowledge *k)
{
    /* the plant's own slip definition, not a copy of it */
    return op_tire_slip_i(r_w_m * k->omega_f_radps, k->v_mps, c->v_slip_eps_mps, 0, 0);
}

op_real op_ctrl_capacity_share(op_real abs_slip, op_real slip_start_share, op_real slip_peak)
{
    const op_real s1 = slip_start_share * slip_peak;
    if (abs_slip <= s1) return 1.0;
    if (abs_slip >= slip_peak) return 0.0;
    return (slip_peak - abs_slip) / (slip_peak - s1);
}

op_real op_ctrl_capacity_mu(const op_ctrl_capacity *c, op_ctrl_capacity_state *s, const op_ctrl_model *md,
                            const op_ctrl_input *in, op_real *slip_out)
{
    const op_real r_w_m = md->r_w_m;
    op_real mu = c->mu_usable, slip = 0.0;
    /* the friction F_max trusts: constant (the paper), the road's (oracle) or the estimate; an
     * estimate not there yet (NaN) leaves mu_usable, the prior */
    if (c->mu_source == 1 && isfinite(in->k.mu_peak)) mu = c->mu_margin * in->k.mu_peak;
    if (c->mu_source == 2 && isfinite(in->k.mu_hat)) {
        /* an estimate its estimator does not confirm (mu_conf low: a friction step just restarted the fit, or
         * the speed is too uncertain to tell the slip) blends towards the safe mu_fallback, never above mu_hat */
        op_real m = in->k.mu_hat;
        if (c->mu_conf_min > 0.0 && isfinite(in->k.mu_conf) && in->k.mu_conf < c->mu_conf_min) {
            const op_real w = in->k.mu_conf > 0.0 ? in->k.mu_conf / c->mu_conf_min : 0.0;
            op_real fb = c->mu_fallback, safe;
            if (md->lateral && isfinite(in->k.Fy_f_N) && in->k.Fy_f_N != 0.0 && in->k.Fz_f_N > 0.0) {
                /* in a curve: the fallback beyond the curve's use (op_control.h) */
                const op_real uy = in->k.Fy_f_N / in->k.Fz_f_N / c->mu_margin;
                fb = sqrt(fb * fb + uy * uy);
            }
            safe = fb < m ? fb : m;
            m = w * m + (1.0 - w) * safe;
        }
        mu = c->mu_margin * m;
    }
    if (c->slip_feedback != 0) slip = op_ctrl_known_slip(c, r_w_m, &in->k);
    if (c->slip_feedback == 1) {
        /* slip feedback inside the law: the capacity itself falls as the tire nears its peak, so the
         * bounded command cannot keep the wheel past it (docs/model.md, slip feedback). It acts on the slip
         * predicted slip_lead ahead (the torque lags the request), and comes back at most at 1/slip_recovery
         * per second, so a weak road is not tried again at every tick. */
        const op_real rate = s->slip_rate = isfinite(s->slip_prev)
                                                ? op_ctrl_rate_filter(s->slip_rate, (slip - s->slip_prev) / in->dt_s,
                                                                      in->dt_s, c->slip_rate_tau_s)
                                                : 0.0;
        const op_real away = slip >= 0.0 ? rate : -rate; /* growth of |slip| */
        const op_real pred = fabs(slip) + (away > 0.0 ? away * c->slip_lead_s : 0.0);
        op_real share = op_ctrl_capacity_share(pred, c->slip_start, s->slip_peak);
        const op_real back = s->share + in->dt_s / c->slip_recovery_s;
        if (share > back) share = back;
        s->share = share;
        mu *= share;
    }
    s->slip_prev = slip;
    if (slip_out) *slip_out = slip;
    return mu;
}

/* the rear axle's load: Eqs 4-5, F_zf + F_zr = m g cos(theta) */
static op_real rear_load(const op_ctrl_model *m, const op_grade_cache *g, op_real Fz_f_N)
{
    const op_real Fz_r = m->m_kg * m->g_mps2 * g->cos_grade - Fz_f_N;
    return Fz_r > 0.0 ? Fz_r : 0.0;
}

void op_ctrl_lateral(const op_ctrl_model *m, const op_ctrl_input *in, op_real *Fy_f_N, op_real *Fy_r_N)
{
    const op_real kap = in->k.kappa_1pm;
    *Fy_f_N = *Fy_r_N = 0.0;
    if (m->lateral && kap != 0.0 && isfinite(kap) && isfinite(in->k.v_mps)) {
        /* the steady single-track model (op_plant.h): F_yf l_f = F_yr l_r, F_yf + F_yr = m v^2 kappa; the loop's
         * 'f' axle is the car's rear where the motor drives the rear */
        const op_real may = m->m_kg * in->k.v_mps * in->k.v_mps * kap / (m->lf_m + m->lr_m);
        const op_real Ff = may * m->lr_m, Fr = may * m->lf_m;
        *Fy_f_N = in->driven_rear ? Fr : Ff;
        *Fy_r_N = in->driven_rear ? Ff : Fr;
    }
}

op_real op_ctrl_axle_capacity(op_real mu, op_real Fz_N, op_real Fy_N)
{
    const op_real c = mu * Fz_N;
    if (Fy_N == 0.0) return c;
    return fabs(c) > fabs(Fy_N) ? sqrt(c * c - Fy_N * Fy_N) : 0.0; /* the friction ellipse (op_plant.h) */
}

/* Both axles' capacities with the curve's lateral forces (1: the path curves and the law counts it); 0 where
 * the road is straight or the law does not count it, and the caller keeps the straight road's expressions. */
static int32_t curve_caps(const op_ctrl_model *m, const op_grade_cache *g, const op_ctrl_input *in, op_real Fz_f_N,
                          op_real mu, op_real *cf_N, op_real *cr_N)
{
    op_real Fyf, Fyr;
    op_ctrl_lateral(m, in, &Fyf, &Fyr);
    if (Fyf == 0.0 && Fyr == 0.0) return 0;
    *cf_N = op_ctrl_axle_capacity(mu, Fz_f_N > 0.0 ? Fz_f_N : 0.0, Fyf);
    *cr_N = op_ctrl_axle_capacity(mu, rear_load(m, g, Fz_f_N > 0.0 ? Fz_f_N : 0.0), Fyr);
    return 1;
}

void op_ctrl_bounds(const op_ctrl_model *m, const op_grade_cache *g, const op_ctrl_input *in, const op_ctrl_demand *d,
                    op_real mu, op_real *lo_N, op_real *hi_N)
{
    const op_real Fz_f = d->Fz_f_N > 0.0 ? d->Fz_f_N : 0.0; /* a lifted wheel gives no capacity */
    op_real cf, cr;
    if (!isfinite(mu)) {
        *lo_N = -INFINITY;
        *hi_N = INFINITY;
        return;
    }
    if (curve_caps(m, g, in, d->Fz_f_N, mu, &cf, &cr)) {
        /* in a curve: each axle what the lateral force leaves it */
        *hi_N = in->drive_both ? cf + cr : cf;
        *lo_N = -(*hi_N) - (!in->drive_both && in->brake_rear ? cr : 0.0);
        return;
    }
    if (in->drive_both) {
        /* a motor on each axle: both axles' capacity, either way */
        *hi_N = mu * (Fz_f + rear_load(m, g, Fz_f));
        *lo_N = -(*hi_N);
        return;
    }
    *hi_N = mu * Fz_f;
    *lo_N = -(*hi_N) - (in->brake_rear ? mu * rear_load(m, g, Fz_f) : 0.0);
}

/* A motor on each axle (all-wheel drive): the total force F_cmd shared by the axles' loads, equal adhesion
 * utilisation, which is the share that minimises the sum of the axles' squared utilisations (Mokhiamar and Abe,
 * J. Dyn. Sys., Meas., Control 126(4), 2004: the workload of each tire, F / (mu F_z), squared and summed); a
 * braking force without a friction bound keeps the rear's utilisation 0.8 of the front's (ECE R13-H). Each axle's
 * torque from its row of Eq. 3 with the acceleration the total force produces (its rolling resistance its own). */
static void awd_share(const op_ctrl_model *m, const op_grade_cache *g, const op_ctrl_input *in, const op_ctrl_demand *d,
                      op_real F_cmd_N, op_real mu, op_ctrl_output *out)
{
    const op_real Fz_f = d->Fz_f_N > 0.0 ? d->Fz_f_N : 0.0;
    const op_real Fz_r = rear_load(m, g, Fz_f);
    const op_real k = F_cmd_N < 0.0 && !isfinite(mu) ? OP_BRAKE_REAR_UTILISATION : 1.0;
    const op_real den = Fz_f + k * Fz_r;
    op_real Ff = den > 0.0 ? F_cmd_N * Fz_f / den : 0.5 * F_cmd_N;
    const op_real a_cmd = in->a_ref_mps2 + (F_cmd_N - d->F_N) / m->m_kg;
    op_real cf, cr;
    out->Fmax_N = isfinite(mu) ? mu * Fz_f : NAN;
    out->Fmax_r_N = isfinite(mu) ? mu * Fz_r : NAN;
    if (isfinite(mu) && curve_caps(m, g, in, d->Fz_f_N, mu, &cf, &cr)) {
        /* in a curve: equal utilisation of what each axle has left (the same rule on the capacities) */
        out->Fmax_N = cf;
        out->Fmax_r_N = cr;
        Ff = cf + cr > 0.0 ? F_cmd_N * cf / (cf + cr) : 0.5 * F_cmd_N;
    }
    out->F_N = d->F_N;
    out->Fxf_cmd_N = Ff;
    out->T_req_Nm = op_inverse_torque_c(m, Ff, d->Fz_f_N, g->cos_grade, in->k.omega_f_radps, a_cmd);
    out->T_rear_Nm = op_inverse_torque_c(m, F_cmd_N - Ff, Fz_r, g->cos_grade, in->k.omega_r_radps, a_cmd);
}

/* The driven axle's share of a braking force B > 0 for a law that knows no friction (op_ctrl_apply), in the
 * loop's axle frame (Fz_f_N the driven axle's load). Driving the front: the front alone up to
 * OP_BRAKE_Z_FRONT_ONLY m g, beyond it its ideal share with the rear's utilisation k times the front's. Driving
 * the rear: the rear's utilisation stays k times the front's at every deceleration (ECE R13-H asks the rear not
 * to lock first from z = 0.15 on, and a rear-only regen up to 0.15 g would leave it locking first just above). */
static op_real front_share_unbounded(const op_ctrl_model *m, op_real B_N, op_real Fz_f_N, op_real Fz_r_N,
                                     int32_t driven_rear)
{
    if (driven_rear) {
        const op_real Fz = OP_BRAKE_REAR_UTILISATION * Fz_f_N + Fz_r_N;
        return Fz > 0.0 ? B_N * (OP_BRAKE_REAR_UTILISATION * Fz_f_N) / Fz : 0.0;
    }
    {
        const op_real Fz = Fz_f_N + OP_BRAKE_REAR_UTILISATION * Fz_r_N;
        const op_real ideal = Fz > 0.0 ? B_N * Fz_f_N / Fz : B_N;
        const op_real front_only = OP_BRAKE_Z_FRONT_ONLY * m->m_kg * m->g_mps2;
        const op_real f = ideal > front_only ? ideal : front_only;
        return f < B_N ? f : B_N;
    }
}

void op_ctrl_apply(const op_ctrl_model *m, const op_grade_cache *g, const op_ctrl_input *in,
                   const op_ctrl_demand *d, op_real F_cmd_N, op_real mu, op_ctrl_output *out)
{
    const op_real Fz_f = d->Fz_f_N > 0.0 ? d->Fz_f_N : 0.0;
    const op_real Fz_r = rear_load(m, g, Fz_f);
    op_real Ff = F_cmd_N;
    op_real cf, cr;
    if (in->drive_both) {
        awd_share(m, g, in, d, F_cmd_N, mu, out);
        return;
    }
    out->Fmax_N = isfinite(mu) ? mu * Fz_f : NAN;
    out->Fmax_r_N = isfinite(mu) ? mu * Fz_r : NAN;
    if (isfinite(mu) && curve_caps(m, g, in, d->Fz_f_N, mu, &cf, &cr)) {
        out->Fmax_N = cf;
        out->Fmax_r_N = cr;
    }
    if (F_cmd_N < 0.0 && in->brake_rear) {
        /* braking with both axles (docs/model.md, braking with every axle): with a bound the front first, up to
         * its capacity; without one the front alone at low deceleration, its ideal share beyond */
        if (isfinite(mu)) {
            if (Ff < -out->Fmax_N) Ff = -out->Fmax_N;
        } else {
            Ff = -front_share_unbounded(m, -F_cmd_N, Fz_f, Fz_r, in->driven_rear);
        }
    }
    out->F_N = d->F_N;
    out->Fxf_cmd_N = Ff;
    out->T_rear_Nm = (F_cmd_N - Ff) * m->r_w_m; /* the rear friction brakes' torque (<= 0) */
    /* the front wheel decelerates with the whole car, the rear's braking included (Eq. 3's inertia term) */
    out->T_req_Nm = op_inverse_torque_c(m, Ff, d->Fz_f_N, g->cos_grade, in->k.omega_f_radps,
                                        in->a_ref_mps2 + (F_cmd_N - d->F_N) / m->m_kg);
}

void op_ctrl_limit(const op_ctrl_model *m, int32_t friction_limit, const op_ctrl_capacity *c,
                   op_ctrl_capacity_state *cs, const op_grade_cache *g, const op_ctrl_input *in, op_ctrl_output *out)
{
    op_ctrl_input in2;
    op_ctrl_output o2;
    op_real mu;
    if (!friction_limit) return;
    mu = op_ctrl_capacity_mu(c, cs, m, in, 0);
    /* the law's torque as a demand, arbitrated as FCTS arbitrates a driver's (its force within mu F_zf, braking
     * beyond it to the rear's friction brakes) */
    in2 = *in;
    in2.demand = 1;
    /* with a motor on each axle the law's torque is both axles' (its rear share, where it gave one) */
    in2.T_dem_Nm = in->drive_both && isfinite(out->T_rear_Nm) ? out->T_req_Nm + out->T_rear_Nm : out->T_req_Nm;
    op_ctrl_arbitrate(m, g, &in2, mu, &o2);
    if (o2.saturated) out->saturated = 1;
    out->T_req_Nm = o2.T_req_Nm;
    out->Fxf_cmd_N = o2.Fxf_cmd_N;
    out->Fmax_N = o2.Fmax_N;
    out->T_rear_Nm = o2.T_rear_Nm;
    out->Fmax_r_N = o2.Fmax_r_N;
}

op_real op_fc_speed_force(op_real F_N, op_real mK_N, op_real e)
{
    return F_N - mK_N * op_tanh(e); /* Eq. 12 / 17 */
}

op_real op_fc_position_force(op_real F_N, op_real mK1_N, op_real mK2_N, op_real e, op_real edot)
{
    return F_N - mK1_N * op_tanh(e) - mK2_N * op_tanh(edot); /* Eq. 31 / 34 */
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
        /* static load on the grade, no acceleration or aero transfer: of the driven axle (Eqs 4-5) */
        const op_real L = m->lf_m + m->lr_m;
        d.Fz_f_N = in->driven_rear ? m->m_kg * m->g_mps2 * (m->lf_m * g->cos_grade + m->h_cg_m * g->sin_grade) / L
                                   : m->m_kg * m->g_mps2 * (m->lr_m * g->cos_grade - m->h_cg_m * g->sin_grade) / L;
    }
    /* F of Eq. 17 / Eq. 34; with a motor on each axle no axle rolls free: each axle's rolling is in its own torque */
    if (in->drive_both)
        d.F_N = in->k.Fa_N + m->m_kg * m->g_mps2 * g->sin_grade + m->m_kg * in->a_ref_mps2;
    else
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

/* A driver's demand T (the wheels' torque together) on a car with a motor on each axle: the total tire force it
 * asks for (both rows of Eq. 3 summed and inverted, with the acceleration that force produces), held within the
 * capacity of both axles (the friction of the front's bound Fmax_N on each axle's load), shared as a law's. */
static void arbitrate_awd(const op_ctrl_model *m, const op_grade_cache *g, const op_ctrl_input *in0,
                          const op_ctrl_demand *d, op_real T, op_real Fmax_N, op_real mu_in, op_ctrl_output *out)
{
    const op_real Fz_f = d->Fz_f_N > 0.0 ? d->Fz_f_N : 0.0;
    const op_real Fz_r = rear_load(m, g, Fz_f);
    const op_real uf = m->r_w_m * in0->k.omega_f_radps / m->v_roll_eps_mps;
    const op_real ur = m->r_w_m * in0->k.omega_r_radps / m->v_roll_eps_mps;
    const op_real kroll = m->r_w_m * m->f_roll * g->cos_grade;
    const op_real roll = kroll * (d->Fz_f_N * (uf / sqrt(1.0 + uf * uf)) + Fz_r * (ur / sqrt(1.0 + ur * ur)));
    const op_real jr = 2.0 * m->J_w_kgm2 / (m->m_kg * m->r_w_m); /* both wheels' inertia */
    const op_real mu = isfinite(Fmax_N) && Fz_f > 0.0 ? Fmax_N / Fz_f : NAN;
    op_real F = (T - roll + jr * d->F_N) / (m->r_w_m + jr);
    op_real cf = 0.0, cr = 0.0;
    /* in a curve the capacities from the law's friction itself (mu above is the straight road's F_max / F_zf) */
    const int32_t curve = isfinite(mu) && curve_caps(m, g, in0, d->Fz_f_N, mu_in, &cf, &cr);
    if (isfinite(mu)) {
        const op_real cap = curve ? cf + cr : mu * (Fz_f + Fz_r);
        if (F > cap || F < -cap) {
            F = F > cap ? cap : -cap;
            out->saturated = 1;
        }
    }
    awd_share(m, g, in0, d, F, curve ? mu_in : mu, out);
}

void op_ctrl_arbitrate(const op_ctrl_model *m, const op_grade_cache *g, const op_ctrl_input *in, op_real mu,
                       op_ctrl_output *out)
{
    /* the resistances alone (no reference acceleration): what the demanded force works against */
    op_ctrl_input in0 = *in;
    op_ctrl_demand d;
    const op_real T = in->T_dem_Nm;
    op_real Fmax_N, cf = 0.0, cr = 0.0;
    int32_t curve;
    in0.a_ref_mps2 = 0.0;
    d = op_ctrl_net_force(m, g, &in0);
    Fmax_N = isfinite(mu) ? mu * (d.Fz_f_N > 0.0 ? d.Fz_f_N : 0.0) : NAN; /* the straight road's mu F_zf */
    curve = isfinite(mu) && curve_caps(m, g, &in0, d.Fz_f_N, mu, &cf, &cr);
    if (curve) Fmax_N = cf;
    out->gain_N = NAN; /* no tracking law */
    out->error = 0.0;
    out->saturated = 0;
    if (in->drive_both) {
        arbitrate_awd(m, g, &in0, &d, T, isfinite(mu) ? mu * (d.Fz_f_N > 0.0 ? d.Fz_f_N : 0.0) : NAN, mu, out);
        return;
    }
    out->F_N = d.F_N;
    out->Fmax_N = Fmax_N;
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
    if (!isfinite(Fmax_N) && in->brake_rear && out->Fxf_cmd_N < 0.0) {
        /* no bound, but rear brakes: the demand's braking shared as op_ctrl_apply shares a law's */
        const op_real Fz_f = d.Fz_f_N > 0.0 ? d.Fz_f_N : 0.0;
        const op_real F = out->Fxf_cmd_N;
        const op_real Ff = -front_share_unbounded(m, -F, Fz_f, rear_load(m, g, Fz_f), in->driven_rear);
        if (Ff > F) {
            out->Fxf_cmd_N = Ff;
            out->T_rear_Nm = (F - Ff) * m->r_w_m;
            out->T_req_Nm = op_inverse_torque_c(m, Ff, d.Fz_f_N, g->cos_grade, in->k.omega_f_radps, (F - d.F_N) / m->m_kg);
        }
    }
    if (isfinite(Fmax_N)) {
        /* the torques that ask the tire for exactly +-F_max (Eq. 3 with the acceleration they produce) */
        const op_real hi = op_inverse_torque_c(m, Fmax_N, d.Fz_f_N, g->cos_grade, in->k.omega_f_radps,
                                               (Fmax_N - d.F_N) / m->m_kg);
        const op_real lo = op_inverse_torque_c(m, -Fmax_N, d.Fz_f_N, g->cos_grade, in->k.omega_f_radps,
                                               (-Fmax_N - d.F_N) / m->m_kg);
        const op_real F_dem = out->Fxf_cmd_N; /* the demand's tire force, before the bound */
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
            out->Fmax_r_N = curve ? cr : Fmax_N / d.Fz_f_N * (Fz_r > 0.0 ? Fz_r : 0.0);
            if (T < lo && in->brake_rear) { /* only an actuator with rear brakes can take it */
                /* the force the front cannot carry, as the rear brakes' torque r F (op_ctrl_apply's rule) */
                const op_real lim = -out->Fmax_r_N * m->r_w_m, want = (F_dem + Fmax_N) * m->r_w_m;
                out->T_rear_Nm = want > lim ? want : lim;
                /* the front wheel decelerates with the whole car, the rear's braking included (Eq. 3's
                 * inertia term): the torque that keeps the front's force at its bound */
                out->T_req_Nm = op_inverse_torque_c(m, -Fmax_N, d.Fz_f_N, g->cos_grade, in->k.omega_f_radps,
                                                    (-Fmax_N - d.F_N + out->T_rear_Nm / m->r_w_m) / m->m_kg);
            }
        }
    }
}

int32_t op_ctrl_capacity_needs(const op_ctrl_capacity *c, const char **why)
{
    if (c->mu_source != 2) return 0;
    if (why) *why = "controller.mu_source: 'estimated' needs an estimator that estimates the friction (mu_hat)";
    return OP_CAP_MU_HAT;
}
