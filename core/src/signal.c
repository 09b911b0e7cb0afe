/* Signals as knots and the reference derived from one (op_signal.h). */
#include "onepedal/op_signal.h"

#include <math.h>

int32_t op_signal_ok(const op_signal *sg)
{
    int32_t i;
    if (!sg || !sg->s || !sg->y || sg->n < 1 || (sg->by != OP_BY_TIME && sg->by != OP_BY_POSITION)) return 0;
    for (i = 0; i < sg->n; ++i) {
        if (!isfinite(sg->s[i]) || !isfinite(sg->y[i])) return 0;
        if (i > 0 && sg->s[i] < sg->s[i - 1]) return 0;
        if (i > 1 && sg->s[i] == sg->s[i - 2]) return 0; /* a jump is exactly two knots */
    }
    return 1;
}

op_signal op_signal_const(const op_real *knot_s, const op_real *value)
{
    op_signal sg;
    sg.s = knot_s;
    sg.y = value;
    sg.n = 1;
    sg.by = OP_BY_TIME;
    return sg;
}

void op_cursor_reset(op_cursor *c)
{
    c->i = -1;
    c->lo = INFINITY; /* no hold */
    c->hi = -INFINITY;
    c->y = 0.0;
}

/* Move the cursor to the piece that holds s: s_i <= s < s_{i+1} (right) or
 * s_i < s <= s_{i+1} (left). */
static void locate(const op_signal *sg, op_cursor *c, op_real s, int32_t left)
{
    const op_real *k = sg->s;
    const int32_t last = sg->n - 1;
    int32_t i = c->i;
    if (i < -1) i = -1;
    if (i > last) i = last;
    if (left) {
        while (i < last && k[i + 1] < s) ++i;
        while (i >= 0 && k[i] >= s) --i;
    } else {
        while (i < last && k[i + 1] <= s) ++i;
        while (i >= 0 && k[i] > s) --i;
    }
    c->i = i;
}

op_real op_signal_eval(const op_signal *sg, op_cursor *c, op_real s, int32_t left)
{
    int32_t i;
    if (sg->n == 1) return sg->y[0];
    /* a flat piece (a step's plateau, the hold past the ends) gives its value exactly: no search.
     * Right-continuous values only; the left limit (the last tick) always searches. */
    if (!left && s >= c->lo && s < c->hi) return c->y;
    locate(sg, c, s, left);
    i = c->i;
    c->lo = INFINITY;
    c->hi = -INFINITY;
    if (i < 0) {
        if (!left) { c->lo = -INFINITY; c->hi = sg->s[0]; c->y = sg->y[0]; }
        return sg->y[0];
    }
    if (i >= sg->n - 1) {
        if (!left) { c->lo = sg->s[sg->n - 1]; c->hi = INFINITY; c->y = sg->y[sg->n - 1]; }
        return sg->y[sg->n - 1];
    }
    if (!left && sg->y[i + 1] == sg->y[i]) {
        /* s_i <= s < s_{i+1} on a flat piece (the interpolation below would return y_i exactly) */
        c->lo = sg->s[i];
        c->hi = sg->s[i + 1];
        c->y = sg->y[i];
        return sg->y[i];
    }
    /* the piece has positive length by the choice of i */
    return sg->y[i] + (sg->y[i + 1] - sg->y[i]) * ((s - sg->s[i]) / (sg->s[i + 1] - sg->s[i]));
}

op_real op_signal_slope(const op_signal *sg, op_cursor *c, op_real s, int32_t left)
{
    int32_t i;
    if (sg->n == 1) return 0.0;
    locate(sg, c, s, left);
    i = c->i;
    if (i < 0 || i >= sg->n - 1) return 0.0;
    return (sg->y[i + 1] - sg->y[i]) / (sg->s[i + 1] - sg->s[i]);
}

int32_t op_reference_ok(const op_reference *ref)
{
    if (!ref || ref->kind < OP_REF_ACCELERATION || ref->kind > OP_REF_POSITION) return 0;
    if (!op_signal_ok(&ref->sig) || ref->sig.by != OP_BY_TIME) return 0;
    return isfinite(ref->x0_m) && isfinite(ref->v0_mps);
}

/* Value from the right and slope of the piece that starts at or before tau and
 * reaches past it (piece next-1 .. next; held constant outside the knots). */
static void piece_at(const op_signal *sg, int32_t next, op_real tau, op_real *f0, op_real *k)
{
    const int32_t n = sg->n;
    if (next <= 0) {
        *f0 = sg->y[0];
        *k = 0.0;
    } else if (next >= n) {
        *f0 = sg->y[n - 1];
        *k = 0.0;
    } else {
        const op_real s0 = sg->s[next - 1];
        *k = (sg->y[next] - sg->y[next - 1]) / (sg->s[next] - s0);
        *f0 = sg->y[next - 1] + *k * (tau - s0);
    }
}

void op_ref_reset(const op_reference *ref, op_ref_state *st)
{
    const op_signal *sg = &ref->sig;
    op_cursor_reset(&st->cur);
    op_cursor_reset(&st->cur2);
    st->tau = 0.0;
    st->next = 0;
    while (st->next < sg->n && sg->s[st->next] <= 0.0) ++st->next;
    if (ref->kind == OP_REF_ACCELERATION) {
        st->I1 = ref->v0_mps;
        st->I2 = ref->x0_m;
    } else {
        st->I1 = ref->x0_m;
        st->I2 = 0.0;
    }
    piece_at(sg, st->next, st->tau, &st->f0, &st->k);
}

/* Advance the exact integrals to the last knot at or before t. */
static void integrate_to(const op_signal *sg, op_ref_state *st, op_real t)
{
    if (!(st->next < sg->n && sg->s[st->next] <= t)) return; /* no knot passed: the piece at tau stays */
    while (st->next < sg->n && sg->s[st->next] <= t) {
        op_real f0, k;
        const op_real b = sg->s[st->next];
        const op_real h = b - st->tau;
        piece_at(sg, st->next, st->tau, &f0, &k);
        /* exact on a linear piece: I2 first, it needs the old I1 */
        st->I2 += st->I1 * h + f0 * h * h * 0.5 + k * h * h * h / 6.0;
        st->I1 += f0 * h + k * h * h * 0.5;
        st->tau = b;
        while (st->next < sg->n && sg->s[st->next] <= b) ++st->next;
    }
    piece_at(sg, st->next, st->tau, &st->f0, &st->k);
}

void op_ref_eval(const op_reference *ref, op_ref_state *st, op_real t, op_real t_next_s, int32_t last,
                 int32_t next_last, op_real *x_m, op_real *v_mps, op_real *a_mps2)
{
    const op_signal *sg = &ref->sig;
    if (ref->kind == OP_REF_POSITION) {
        *x_m = op_signal_eval(sg, &st->cur, t, last);
        *v_mps = op_signal_slope(sg, &st->cur, t, last);
        if (last || !(t_next_s > t)) {
            *a_mps2 = 0.0;
        } else {
            /* a change of slope is reached within one tick */
            const op_real v1 = op_signal_slope(sg, &st->cur2, t_next_s, next_last);
            *a_mps2 = (v1 - *v_mps) / (t_next_s - t);
        }
        return;
    }
    integrate_to(sg, st, t);
    {
        const op_real f0 = st->f0, k = st->k; /* piece_at(sg, st->next, st->tau), kept by integrate_to */
        const op_real h = t - st->tau;
        if (ref->kind == OP_REF_ACCELERATION) {
            *x_m = st->I2 + st->I1 * h + f0 * h * h * 0.5 + k * h * h * h / 6.0;
            *v_mps = st->I1 + f0 * h + k * h * h * 0.5;
            *a_mps2 = op_signal_eval(sg, &st->cur, t, last);
        } else {
            *x_m = st->I1 + f0 * h + k * h * h * 0.5;
            *v_mps = op_signal_eval(sg, &st->cur, t, last);
            *a_mps2 = op_signal_slope(sg, &st->cur, t, last);
        }
    }
}
