/* Stage `vehicle` (sensor): encoders, accelerometer, torque estimate, GNSS; seeded noise and delays. */
#include "onepedal/op_sensors.h"

#include <math.h>

#define OP_PARAMS_TYPE op_sensors_params
static const op_field k_fields[] = {OP_SENSORS_FIELDS(OP_STAGE_FIELD)};
#undef OP_PARAMS_TYPE

static op_real uniform01(unsigned long long *st)
{
    /* xorshift64* (Vigna 2016), 53 bits in (0, 1) */
    unsigned long long x = *st;
    x ^= x >> 12;
    x ^= x << 25;
    x ^= x >> 27;
    *st = x;
    return ((op_real)((x * 2685821657736338717ULL) >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}

op_real op_sensors_gauss(op_sensors_state *s)
{
    /* Inversion of the normal law: Acklam's rational approximation of the quantile (relative error
     * below 1.2e-9), one uniform per number and a logarithm only in the 4.85 % of tails; the noise of
     * a tick is a few numbers and this was the sensor stage's main cost (Box-Muller, polar method). */
    static const op_real a[6] = {-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02,
                                 1.383577518672690e+02, -3.066479806614716e+01, 2.506628277459239e+00};
    static const op_real b[5] = {-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02,
                                 6.680131188771972e+01, -1.328068155288572e+01};
    static const op_real c[6] = {-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00,
                                 -2.549732539343734e+00, 4.374664141464968e+00, 2.938163982698783e+00};
    static const op_real d[4] = {7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00,
                                 3.754408661907416e+00};
    const op_real p_low = 0.02425;
    const op_real p = uniform01(&s->rng); /* in (0, 1) */
    if (p < p_low || p > 1.0 - p_low) {
        const op_real q = sqrt(-2.0 * log(p < p_low ? p : 1.0 - p));
        const op_real x = (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
                          ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0);
        return p < p_low ? x : -x;
    }
    {
        const op_real q = p - 0.5, r = q * q;
        return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q /
               (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0);
    }
}

/* sigma times a normal number; none drawn for sigma = 0 (a noise-free sensor costs nothing) */
static op_real noise(op_sensors_state *s, op_real sigma) { return sigma > 0.0 ? sigma * op_sensors_gauss(s) : 0.0; }

void op_sensors_reset(const op_sensors_params *p, op_sensors_state *s)
{
    /* splitmix64 of the seed: nearby seeds give unrelated streams, never the all-zero state */
    unsigned long long z = (unsigned long long)p->seed + 0x9E3779B97F4A7C15ULL;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    s->rng = (z ^ (z >> 31)) | 1ULL;
    s->n = 0;
    s->head = 0;
    s->gnss_next_s = 0.0;
    s->gnss_count = 0;
    s->count[0] = s->count[1] = s->count[2] = 0;
    s->next_s[0] = s->next_s[1] = s->next_s[2] = 0.0;
    s->hold[0] = s->hold[1] = s->hold[2] = s->hold[3] = s->hold[4] = 0.0;
    s->gnss_x_m = NAN;
    s->gnss_v_mps = NAN;
    s->grade_last = NAN;
    s->sin_last = 0.0;
    /* densities to a per-sample std: one-sided white noise up to half the sample rate */
    s->acc_sigma = p->acc_density * sqrt(0.5 * (p->acc_rate_hz > 0.0 ? p->acc_rate_hz : 1.0 / p->dt_s));
    s->torque_sigma = p->torque_density * sqrt(0.5 * (p->torque_rate_hz > 0.0 ? p->torque_rate_hz : 1.0 / p->dt_s));
}

/* Encoder reading of a wheel at omega over a sample window of window_s: the time spanned by the
 * N whole tooth periods that fit in the window (N >= 1), from two timed edges (each with jitter),
 * quantised to the timer; N = 1 is the period between two edges. */
static op_real encoder(const op_sensors_params *p, op_sensors_state *s, op_real omega, op_real window_s)
{
    const op_real w = fabs(omega);
    op_real period, span, meas, n;
    if (!(w > 0.0)) return 0.0;
    period = 2.0 * OP_PI / (p->teeth * w);
    if (period > p->encoder_timeout_s) return 0.0;
    n = floor(window_s / period);
    if (n < 1.0) n = 1.0;
    span = n * period;
    meas = span + noise(s, 1.4142135623730951 * p->encoder_jitter_s); /* two edges' jitter */
    if (p->timer_res_s > 0.0) meas = p->timer_res_s * floor(meas / p->timer_res_s + 0.5);
    if (!(meas > 0.0)) meas = p->timer_res_s > 0.0 ? p->timer_res_s : span;
    /* the sign is the truth's (a quadrature encoder's direction bit) */
    return (omega > 0.0 ? 1.0 : -1.0) * n * 2.0 * OP_PI / (p->teeth * meas);
}

/* Whether a sensor at rate_hz takes a sample at t (every tick for rate 0); samples are due at
 * count / rate, with a tolerance that keeps one on its tick (0.01 * 30 < 0.1 + 0.1 + 0.1). */
static int due(int64_t *count, op_real *next_s, op_real rate_hz, op_real t)
{
    if (rate_hz <= 0.0) return 1;
    if (t < *next_s - 1e-9 * (1.0 + fabs(t))) return 0;
    ++*count;
    *next_s = (op_real)*count / rate_hz;
    if (*next_s <= t) { /* a rate above the tick rate: one sample per tick */
        *count = (int64_t)floor(t * rate_hz) + 1;
        *next_s = (op_real)*count / rate_hz;
    }
    return 1;
}

/* A delay in ticks. */
static int32_t lag(op_real delay_s, op_real dt) { return dt > 0.0 ? (int32_t)floor(delay_s / dt + 0.5) : 0; }

int32_t op_sensors_delay_ticks(op_real delay_s, op_real dt_s) { return lag(delay_s, dt_s); }

/* The sample `lag` ticks back (0: this tick), the oldest held one while the line fills (the start of
 * the run; the check refuses a lag the line cannot hold, so none is ever shortened). */
static int32_t back(const op_sensors_state *s, int32_t lag)
{
    if (lag > s->n - 1) lag = s->n - 1;
    return (s->head - 1 - lag + 2 * OP_SENSOR_MAX_DELAY) % OP_SENSOR_MAX_DELAY;
}

void op_sensors_step(const op_sensors_params *p, op_sensors_state *s, const op_truth *in, op_meas *out)
{
    const int32_t h = s->head;
    int32_t j;
    op_real dt = 0.0;
    /* the truth into the delay line */
    s->t_s[h] = in->t_s;
    s->wf[h] = in->omega_f_radps;
    s->wr[h] = in->omega_r_radps;
    if (in->grade_rad != s->grade_last) {
        s->grade_last = in->grade_rad;
        s->sin_last = sin(in->grade_rad + p->mount_pitch_rad);
    }
    s->acc[h] = in->a_mps2 + p->g_mps2 * s->sin_last;
    s->T[h] = in->T_hub_Nm;
    s->T2[h] = in->T_hub_r_Nm;
    s->x[h] = in->x_m;
    s->v[h] = in->v_mps;
    s->head = (h + 1) % OP_SENSOR_MAX_DELAY;
    if (s->n < OP_SENSOR_MAX_DELAY) ++s->n;
    if (s->n > 1) dt = in->t_s - s->t_s[back(s, 1)];
    out->t_s = in->t_s;
    /* each sensor at its own rate, its own delay late */
    if (due(&s->count[0], &s->next_s[0], p->wheel_rate_hz, in->t_s)) {
        const op_real window = p->wheel_rate_hz > 0.0 && 1.0 / p->wheel_rate_hz > dt ? 1.0 / p->wheel_rate_hz : dt;
        j = back(s, lag(p->wheel_delay_s, dt));
        s->hold[0] = encoder(p, s, s->wf[j], window); /* the encoders time the window since the last sample */
        s->hold[1] = encoder(p, s, s->wr[j], window);
    }
    if (due(&s->count[1], &s->next_s[1], p->acc_rate_hz, in->t_s)) {
        j = back(s, lag(p->acc_delay_s, dt));
        s->hold[2] = s->acc[j] + p->acc_bias_mps2 + noise(s, s->acc_sigma);
    }
    if (due(&s->count[2], &s->next_s[2], p->torque_rate_hz, in->t_s)) {
        j = back(s, lag(p->torque_delay_s, dt));
        s->hold[3] = s->T[j] * (1.0 + p->torque_gain_err) + noise(s, s->torque_sigma);
        /* the rear inverter's own estimate (drawn after the front's: a car with one motor draws as before) */
        if (p->layout == OP_LAYOUT_AWD) s->hold[4] = s->T2[j] * (1.0 + p->torque_gain_err) + noise(s, s->torque_sigma);
    }
    out->omega_f_radps = s->hold[0];
    out->omega_r_radps = s->hold[1];
    out->a_mps2 = s->hold[2];
    out->T_hub_Nm = s->hold[3];
    /* GNSS: a fix every 1/rate, gnss_delay old, held in between */
    if (p->gnss_rate_hz > 0.0 && due(&s->gnss_count, &s->gnss_next_s, p->gnss_rate_hz, in->t_s)) {
        const int32_t g = back(s, lag(p->gnss_delay_s, dt));
        s->gnss_x_m = s->x[g] + noise(s, p->gnss_pos_noise_m);
        s->gnss_v_mps = s->v[g] + noise(s, p->gnss_speed_noise_mps);
    }
    out->x_m = s->gnss_x_m;
    out->v_mps = s->gnss_v_mps;
    out->T_brake_r_Nm = in->T_brake_r_Nm; /* the brake system knows its own pressure */
    /* the 'r' hub: its inverter's estimate with a motor on each axle, else its brake's pressure alone */
    out->T_hub_r_Nm = p->layout == OP_LAYOUT_AWD ? s->hold[4] : in->T_hub_r_Nm;
    out->kappa_1pm = in->kappa_1pm; /* the map's curvature at the car (an ADAS horizon), exact */
    /* what no sensor of the car gives */
    out->grade_rad = NAN;
    out->Fa_N = NAN;
    out->Fx_r_N = NAN;
    out->Fz_f_N = NAN;
    out->Fz_r_N = NAN;
    out->Fy_f_N = NAN;
    out->Fy_r_N = NAN;
    out->mu_peak = NAN;
    out->mu_hat = NAN;
    out->mu_conf = NAN;
}

/* The refusal names the line's length: 511 = OP_SENSOR_MAX_DELAY - 1 (a test holds them equal). */
#define OP_DELAY_WHY \
    "longer than the sensor's delay line holds, 511 controller ticks: allowed range [0, 511 controller.sample_time]"

static int32_t check_(const void *pv, const char **why)
{
    const op_sensors_params *p = (const op_sensors_params *)pv;
    /* every delay fits in the line at this tick: at most OP_SENSOR_MAX_DELAY - 1 ticks (a delay is taken to
     * the nearest tick; one above the line is refused, never shortened) */
    const op_real most = (op_real)(OP_SENSOR_MAX_DELAY - 1) * p->dt_s * (1.0 + 1e-9);
    const char *bad = 0;
    if (p->gnss_delay_s > most) bad = "sensor.vehicle.gnss_delay: " OP_DELAY_WHY;
    if (p->torque_delay_s > most) bad = "sensor.vehicle.torque_delay: " OP_DELAY_WHY;
    if (p->acc_delay_s > most) bad = "sensor.vehicle.acc_delay: " OP_DELAY_WHY;
    if (p->wheel_delay_s > most) bad = "sensor.vehicle.wheel_delay: " OP_DELAY_WHY;
    if (!bad) return OP_OK;
    if (why) *why = bad;
    return OP_ERR_BAD_INPUT;
}
static void reset_(const void *p, void *s) { op_sensors_reset((const op_sensors_params *)p, (op_sensors_state *)s); }
static void step_(const void *p, void *s, const op_truth *in, op_meas *out)
{
    op_sensors_step((const op_sensors_params *)p, (op_sensors_state *)s, in, out);
}

/* Grade, forces, loads and the road's friction are not measured: an estimator must supply the state. */
static int32_t needs_(const void *p, const char **why)
{
    (void)p;
    if (why) *why = "estimator.kind: sensor.kind = 'vehicle' does not measure grade, forces or loads: it needs an estimator that estimates them";
    return OP_CAP_STATE;
}

const op_stage op_sensors_stage = {
    "vehicle", OP_ROLE_SENSOR,
    "a production car's sensors: wheel encoders (edge timing), accelerometer (bias, noise, grade), torque estimate, optional GNSS; seeded",
    k_fields, OP_COUNT(k_fields), sizeof(op_sensors_params), sizeof(op_sensors_state),
    check_, reset_, step_, 0, 0, 0, 0, 0, needs_};
