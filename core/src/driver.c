/* Driver stages: `reference` (the run's reference, passed on) and `pedal-map` (a one-pedal map's
 * wheel torque demand; op_driver.h). ECU part. */
#include "onepedal/op_driver.h"
#include "onepedal/op_control.h" /* op_mode */

#include <math.h>

#define OP_PARAMS_TYPE op_reference_driver_params
static const op_field k_ref_fields[] = {OP_REFERENCE_DRIVER_FIELDS(OP_STAGE_FIELD)};
#undef OP_PARAMS_TYPE

/* The signal's value at s, j the index of its first knot above s (0..n): held past its ends, linear between. */
static op_real sig_at(const op_signal *sg, int32_t j, op_real s)
{
    if (j <= 0) return sg->y[0];
    if (j >= sg->n) return sg->y[sg->n - 1];
    if (sg->s[j] <= sg->s[j - 1]) return sg->y[j];
    return sg->y[j - 1] + (sg->y[j] - sg->y[j - 1]) * (s - sg->s[j - 1]) / (sg->s[j] - sg->s[j - 1]);
}

/* The speed that reaches a curve's v_lim at d ahead braking at a (op_driver.h). */
static op_real reach(op_real kappa, op_real d, op_real ay, op_real a, int32_t by_pos)
{
    const op_real k = fabs(kappa);
    if (!(k > 0.0)) return INFINITY;
    return by_pos ? sqrt(ay / k + 2.0 * a * d) : sqrt(ay / k) + a * d;
}

op_real op_curve_speed_allowed(const op_signal *sg, op_real s0, op_real window, op_real ay_mps2, op_real a_dec_mps2)
{
    const int32_t by_pos = sg->by == OP_BY_POSITION;
    const op_real s1 = s0 + window;
    int32_t lo = 0, hi = sg->n, j, q, count = 0;
    op_real best, prev = s0, v;
    while (lo < hi) { /* the first knot above s0 */
        const int32_t mid = lo + (hi - lo) / 2;
        if (sg->s[mid] <= s0) lo = mid + 1; else hi = mid;
    }
    j = lo;
    best = reach(sig_at(sg, j, s0), 0.0, ay_mps2, a_dec_mps2, by_pos);
    while (prev < s1 && count < OP_CURVE_SCAN_MAX) {
        const op_real next = j < sg->n && sg->s[j] < s1 ? sg->s[j] : s1;
        for (q = 1; q <= OP_CURVE_SUB; ++q) {
            const op_real p = prev + (next - prev) * (op_real)q / (op_real)(OP_CURVE_SUB + 1);
            v = reach(sig_at(sg, j, p), p - s0, ay_mps2, a_dec_mps2, by_pos);
            if (v < best) best = v;
        }
        v = reach(sig_at(sg, j, next), next - s0, ay_mps2, a_dec_mps2, by_pos);
        if (v < best) best = v;
        while (j < sg->n && sg->s[j] <= next) { /* the knots at next (both sides of a jump) */
            v = reach(sg->y[j], next - s0, ay_mps2, a_dec_mps2, by_pos);
            if (v < best) best = v;
            ++j;
            ++count;
        }
        if (next >= s1) break;
        prev = next;
    }
    return best;
}

static void ref_reset_(const void *p, void *s)
{
    (void)p;
    op_reference_driver_state *st = (op_reference_driver_state *)s;
    st->limited = 0;
    st->x_ref_m = NAN;
    st->v_out_prev_mps = NAN;
}

static void ref_step_(const void *pv, void *sv, const op_driver_input *in, op_driver_output *out)
{
    const op_reference_driver_params *p = (const op_reference_driver_params *)pv;
    op_reference_driver_state *s = (op_reference_driver_state *)sv;
    out->x_ref_m = in->x_ref_m;
    out->v_ref_mps = in->v_ref_mps;
    out->a_ref_mps2 = in->a_ref_mps2;
    out->demand = 0; /* track the reference */
    out->T_dem_Nm = NAN;
    out->pedal = NAN;
    if (p->curve_speed && in->curv && isfinite(in->v_ref_mps)) {
        /* the curve-speed limit (op_driver.h): the friction circle at mu g less the planned deceleration */
        const op_real a = p->a_dec_mps2, mg = p->mu_usable * p->g_mps2;
        const op_real ay2 = mg * mg - a * a; /* the friction circle: a_y^2 + a_dec^2 = (mu g)^2 */
        const int32_t by_pos = in->curv->by == OP_BY_POSITION;
        const op_real vr = fabs(in->v_ref_mps);
        const op_real window = by_pos ? vr * vr / (2.0 * a) + 1.0 : vr / a + 1.0; /* beyond it none binds */
        const op_real v_lim = op_curve_speed_allowed(in->curv, by_pos ? in->k.x_m : in->k.t_s, window,
                                                     ay2 > 0.0 ? sqrt(ay2) : 0.0, a);
        const int32_t have_prev = isfinite(s->v_out_prev_mps) && in->dt_s > 0.0;
        op_real v = v_lim < in->v_ref_mps ? v_lim : in->v_ref_mps;
        /* out of a curve the speed comes back to the reference at most at a_dec, the planner's comfort rate */
        if (have_prev && s->limited && v > s->v_out_prev_mps + a * in->dt_s) v = s->v_out_prev_mps + a * in->dt_s;
        s->limited = v < in->v_ref_mps;
        if (s->limited) {
            op_real rate = have_prev ? (v - s->v_out_prev_mps) / in->dt_s : 0.0;
            rate = rate > a ? a : (rate < -a ? -a : rate);
            out->v_ref_mps = v;
            out->a_ref_mps2 = rate;
        }
        /* the position the given speeds integrate to (the run's own x_ref is the unlimited speed's) */
        s->x_ref_m = isfinite(s->x_ref_m) ? s->x_ref_m + 0.5 * in->dt_s * (s->v_out_prev_mps + out->v_ref_mps)
                                          : in->x_ref_m;
        s->v_out_prev_mps = out->v_ref_mps;
        out->x_ref_m = s->x_ref_m;
    }
}

static int32_t ref_check_(const void *pv, const char **why)
{
    const op_reference_driver_params *p = (const op_reference_driver_params *)pv;
    if (!p->curve_speed) return OP_OK;
    if (p->mode != OP_MODE_SPEED) {
        if (why) *why = "driver.reference.curve_speed: limits a speed reference; mode = 'position' tracks a position";
        return OP_ERR_BAD_INPUT;
    }
    if (!(p->a_dec_mps2 < p->mu_usable * p->g_mps2)) {
        if (why) *why = "driver.reference.curve_decel: must be below controller.mu_usable * vehicle.g (the planned braking leaves the curve no friction)";
        return OP_ERR_BAD_INPUT;
    }
    return OP_OK;
}

const op_stage op_reference_driver_stage = {
    "reference", OP_ROLE_DRIVER,
    "the run's reference trajectory, passed to the controller (the paper's loop); optionally limited to the speed the curves ahead allow",
    k_ref_fields, OP_COUNT(k_ref_fields), sizeof(op_reference_driver_params), sizeof(op_reference_driver_state),
    ref_check_, ref_reset_, 0, 0, 0, 0, ref_step_, 0, 0};

#define OP_PARAMS_TYPE op_pedal_map_params
static const op_field k_fields[] = {OP_PEDAL_MAP_FIELDS(OP_STAGE_FIELD)};
#undef OP_PARAMS_TYPE

op_real op_pedal_coast_point(const op_pedal_map_params *p, op_real v_mps)
{
    const op_real f = fabs(v_mps) / p->v_coast_mps;
    return p->p0_lo + (p->p0_hi - p->p0_lo) * (f < 1.0 ? f : 1.0);
}

op_real op_pedal_map_torque(const op_pedal_map_params *p, op_real pedal, op_real v_mps)
{
    const op_real p0 = op_pedal_coast_point(p, v_mps);
    const op_real hi = p0 + p->deadband, lo = p0 - p->deadband;
    if (pedal > hi) return p->T_drive_Nm * pow((pedal - hi) / (1.0 - hi), p->gamma_drive);
    if (pedal < lo) {
        const op_real a = p->a_regen_mps2 * pow((lo - pedal) / lo, p->gamma_regen);
        return -p->m_kg * p->r_w_m * a; /* lift-off regen, before the motor-speed fade */
    }
    return 0.0;
}

op_real op_pedal_regen_fade_to(const op_pedal_map_params *p, op_real T_Nm, op_real v_wheel_mps, op_real T_grade_Nm)
{
    const op_real w = fabs(v_wheel_mps);
    op_real T_ref;
    if (T_Nm >= 0.0) return T_Nm;
    /* the torque the fade ends at: the grade's where the demand asks to stop against it (up- or downhill),
     * so the car comes to rest on a hill rather than rolling on at the speed where the faded regen
     * balances the grade; 0 on the flat; the demand itself where it asks less than a downhill needs */
    T_ref = T_Nm > T_grade_Nm ? T_Nm : T_grade_Nm;
    if (T_ref > (T_grade_Nm > 0.0 ? T_grade_Nm : 0.0)) T_ref = T_grade_Nm > 0.0 ? T_grade_Nm : 0.0;
    /* the rest opposes the rotor's turning, fading below v_fade */
    return T_ref + (v_wheel_mps > 0.0 ? 1.0 : (v_wheel_mps < 0.0 ? -1.0 : 0.0)) * (T_Nm - T_ref) *
                       (w < p->v_fade_mps ? w / p->v_fade_mps : 1.0);
}

op_real op_pedal_regen_fade(const op_pedal_map_params *p, op_real T_Nm, op_real v_wheel_mps)
{
    return op_pedal_regen_fade_to(p, T_Nm, v_wheel_mps, 0.0);
}

static int32_t map_check_(const void *pv, const char **why)
{
    const op_pedal_map_params *p = (const op_pedal_map_params *)pv;
    /* the bands must fit inside [0, 1] at every speed */
    const op_real lo = p->p0_lo < p->p0_hi ? p->p0_lo : p->p0_hi, hi = p->p0_lo < p->p0_hi ? p->p0_hi : p->p0_lo;
    if (lo - p->deadband > 0.0 && hi + p->deadband < 1.0) return OP_OK;
    if (why) *why = "driver.pedal-map.coast_low: the coast points driver.pedal-map.coast_low and driver.pedal-map.coast_high plus driver.pedal-map.deadband must fit inside (0, 1) at every speed";
    return OP_ERR_BAD_INPUT;
}

static void map_reset_(const void *p, void *sv)
{
    op_pedal_map_state *s = (op_pedal_map_state *)sv;
    (void)p;
    s->have = 0;
    s->hold = 0;
    s->T_prev_Nm = 0.0;
    s->x_stop_m = 0.0;
}

void op_pedal_map_tick(const op_pedal_map_params *p, op_pedal_map_state *s, const op_driver_input *in, op_real pedal,
                       op_driver_output *out)
{
    const op_real v = in->k.v_mps;
    const op_real ped = isfinite(pedal) ? (pedal < 0.0 ? 0.0 : (pedal > 1.0 ? 1.0 : pedal)) : pedal;
    const op_real lo = op_pedal_coast_point(p, v) - p->deadband;
    const op_real mr = p->m_kg * p->r_w_m;
    const op_real T_grade = mr * p->g_mps2 * sin(isfinite(in->k.grade_rad) ? in->k.grade_rad : 0.0);
    op_real T = op_pedal_map_torque(p, ped, v), T_out, T_hold = 0.0;
    if (ped < lo) {
        if (!s->hold && fabs(v) < p->v_hold_mps) {
            s->hold = 1; /* stopped on the regen side: hold here */
            s->x_stop_m = in->k.x_m;
        }
    } else if (s->hold && fabs(v) >= p->v_hold_mps) {
        s->hold = 0; /* driven off */
    }
    if (s->hold) {
        /* the hold: the grade's force, and a critically damped spring to the furthest point reached (it
         * resists rolling back, never pulls back) */
        const op_real w = p->w_hold_radps;
        if (in->k.x_m > s->x_stop_m) s->x_stop_m = in->k.x_m;
        T_hold = T_grade - mr * (2.0 * w * v + w * w * (in->k.x_m - s->x_stop_m));
    }
    if (s->hold && ped < lo) {
        T = T_hold;
    } else {
        if (ped >= lo && v < p->v_creep_mps && p->a_creep_mps2 > 0.0) { /* creep off the regen side only */
            const op_real Tc = mr * p->a_creep_mps2 * (1.0 - (v > 0.0 ? v : 0.0) / p->v_creep_mps);
            if (T < Tc) T = Tc;
        }
        if (s->have) {
            /* the jerk limit, on the driver's demand */
            const op_real dT = mr * p->jerk_max_mps3 * in->dt_s;
            if (T > s->T_prev_Nm + dT) T = s->T_prev_Nm + dT;
            if (T < s->T_prev_Nm - dT) T = s->T_prev_Nm - dT;
        }
        if (s->hold && T < T_hold) T = T_hold; /* hill-start assist: the hold until the pedal asks for more */
    }
    s->have = 1;
    s->T_prev_Nm = T;
    /* the inverter's regen fades with the rotor's speed, at once (after the jerk limit), in the direction the
     * vehicle moves as the driver stage knows it: a rotor locked or turning against the car gives no regen (a
     * front wheel locked on ice turning backwards made the faded regen a drive torque with the pedal
     * released, and regen on a reversed rotor would be motoring it) */
    {
        const op_real w = p->r_w_m * in->k.omega_f_radps;
        const op_real w_dir = v >= 0.0 ? (w > 0.0 ? w : 0.0) : (w < 0.0 ? w : 0.0);
        /* the fade ends at the grade's torque only where the car itself comes to rest, not where a locked
         * rotor is slow at speed (that would drive uphill with the pedal released); uphill it ends at a drive
         * torque only below the creep speed, growing to the grade's as the car slows to the hold speed (a
         * released pedal never drives above the creep speed: the grade alone slows the car there; at the hold
         * speed the fade meets the hold without a jump) */
        op_real Tg = fabs(v) < p->v_fade_mps ? T_grade : 0.0;
        if (Tg > 0.0) {
            const op_real span = p->v_creep_mps - p->v_hold_mps;
            op_real f = span > 0.0 ? (p->v_creep_mps - fabs(v)) / span : (fabs(v) < p->v_creep_mps ? 1.0 : 0.0);
            f = f < 0.0 ? 0.0 : (f > 1.0 ? 1.0 : f);
            Tg *= f;
        }
        T_out = s->hold ? T : op_pedal_regen_fade_to(p, T, w_dir, Tg);
    }
    out->x_ref_m = out->v_ref_mps = out->a_ref_mps2 = NAN; /* no reference: the pedal decides */
    out->demand = 1;
    out->T_dem_Nm = T_out;
    out->pedal = ped;
    out->hold = s->hold && ped < lo; /* holding, not leaving the hold */
}

static void map_step_(const void *pv, void *sv, const op_driver_input *in, op_driver_output *out)
{
    op_pedal_map_tick((const op_pedal_map_params *)pv, (op_pedal_map_state *)sv, in, in->pedal, out);
}

op_real op_pedal_map_inverse(const op_pedal_map_params *p, op_real T_Nm, op_real v_mps)
{
    const op_real p0 = op_pedal_coast_point(p, v_mps);
    const op_real hi = p0 + p->deadband, lo = p0 - p->deadband;
    if (T_Nm > 0.0) {
        const op_real x = T_Nm / p->T_drive_Nm;
        return x >= 1.0 ? 1.0 : hi + pow(x, 1.0 / p->gamma_drive) * (1.0 - hi);
    }
    if (T_Nm < 0.0) {
        const op_real x = -T_Nm / (p->m_kg * p->r_w_m * p->a_regen_mps2);
        return x >= 1.0 ? 0.0 : lo * (1.0 - pow(x, 1.0 / p->gamma_regen));
    }
    return p0;
}

/* A one-pedal driver demands a torque (and asks for a hold at standstill). */
static int32_t demand_caps_(const void *p)
{
    (void)p;
    return OP_CAP_DEMAND;
}

const op_stage op_pedal_map_stage = {
    "pedal-map", OP_ROLE_DRIVER,
    "one-pedal map: the pedal profile (reference.kind = pedal) to a wheel torque demand: drive above a speed-dependent coast point, lift-off regen below, creep, hold at standstill, jerk limit",
    k_fields, OP_COUNT(k_fields), sizeof(op_pedal_map_params), sizeof(op_pedal_map_state),
    map_check_, map_reset_, 0, 0, 0, 0, map_step_, demand_caps_, 0};

#define OP_PARAMS_TYPE op_pedal_driver_params
static const op_field k_driver_fields[] = {OP_PEDAL_MAP_FIELDS(OP_STAGE_MAP_FIELD) OP_PEDAL_DRIVER_FIELDS(OP_STAGE_FIELD)};
#undef OP_PARAMS_TYPE

static int32_t drv_check_(const void *pv, const char **why)
{
    return map_check_(&((const op_pedal_driver_params *)pv)->map, why);
}

static void drv_reset_(const void *pv, void *sv)
{
    op_pedal_driver_state *s = (op_pedal_driver_state *)sv;
    map_reset_(&((const op_pedal_driver_params *)pv)->map, &s->map);
    s->I_mps2 = 0.0;
    s->rs.tau = -1.0; /* the reference's state starts at the first tick (it needs the reference) */
}

static void drv_step_(const void *pv, void *sv, const op_driver_input *in, op_driver_output *out)
{
    const op_pedal_driver_params *p = (const op_pedal_driver_params *)pv;
    op_pedal_driver_state *s = (op_pedal_driver_state *)sv;
    const op_pedal_map_params *mp = &p->map;
    const op_real v = in->k.v_mps, t = in->k.t_s, Tp = p->preview_s;
    op_real xp, vp, ap, a_des, F_res, T_des, ped, ped_c;
    if (!in->ref) { /* nothing to follow */
        op_pedal_map_tick(mp, &s->map, in, 0.0, out);
        return;
    }
    if (s->rs.tau < 0.0) op_ref_reset(in->ref, &s->rs);
    op_ref_eval(in->ref, &s->rs, t + Tp, t + Tp + in->dt_s, 0, 0, &xp, &vp, &ap);
    /* close the previewed speed error over the preview, plus the integral, against the resistances known */
    a_des = (vp - v) / Tp + s->I_mps2;
    F_res = -(isfinite(in->k.Fx_r_N) ? in->k.Fx_r_N : 0.0) + (isfinite(in->k.Fa_N) ? in->k.Fa_N : 0.0) +
            mp->m_kg * mp->g_mps2 * sin(isfinite(in->k.grade_rad) ? in->k.grade_rad : 0.0);
    T_des = mp->r_w_m * (mp->m_kg * a_des + F_res);
    ped = op_pedal_map_inverse(mp, T_des, v);
    ped_c = ped < 0.0 ? 0.0 : (ped > 1.0 ? 1.0 : ped);
    if (ped_c > 0.0 && ped_c < 1.0) s->I_mps2 += p->ki_ps2 * (in->v_ref_mps - v) * in->dt_s; /* anti-windup */
    op_pedal_map_tick(mp, &s->map, in, ped_c, out);
    out->x_ref_m = in->x_ref_m; /* the reference it follows: the metrics compare with it */
    out->v_ref_mps = in->v_ref_mps;
    out->a_ref_mps2 = in->a_ref_mps2;
}

const op_stage op_pedal_driver_stage = {
    "pedal-driver", OP_ROLE_DRIVER,
    "a driver who follows the speed reference (a drive cycle) with the one pedal: preview and integral, through the pedal map's inverse and the map",
    k_driver_fields, OP_COUNT(k_driver_fields), sizeof(op_pedal_driver_params), sizeof(op_pedal_driver_state),
    drv_check_, drv_reset_, 0, 0, 0, 0, drv_step_, demand_caps_, 0};
