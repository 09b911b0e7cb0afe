/* The model behind onepedal's FMUs (op_fmu.h, docs/fmu.md). */
#include "op_fmu.h"

#include <math.h>
#include <stddef.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- variable tables (op_fmu.h) ---- */

#define OP_FMU_ROW(name, unit, desc) {#name, unit, desc, 0.0},
#define OP_FMU_IN_ROW(name, unit, start, desc) {#name, unit, desc, start},
typedef struct {
    const char *name, *unit, *desc;
    op_real start;
} op_fmu_var;
static const op_fmu_var k_plant_in[] = {OP_FMU_PLANT_INPUTS(OP_FMU_IN_ROW)};
static const op_fmu_var k_plant_extra[] = {OP_FMU_PLANT_EXTRA(OP_FMU_ROW)};
static const op_fmu_var k_ctrl_in[] = {OP_FMU_CONTROLLER_INPUTS(OP_FMU_IN_ROW)};
#undef OP_FMU_ROW
#undef OP_FMU_IN_ROW
/* the trace columns the plant and the controller FMUs output (their names, units and descriptions are the trace's) */
#define OP_FMU_COL(name) OP_TR_##name,
static const int32_t k_plant_cols[] = {OP_FMU_PLANT_TRACE(OP_FMU_COL)};
static const int32_t k_ctrl_cols[] = {OP_FMU_CONTROLLER_TRACE(OP_FMU_COL)};
#undef OP_FMU_COL

int32_t op_fmu_n_outputs(int32_t kind)
{
    return kind == OP_FMU_CLOSED_LOOP ? OP_FMU_N_CL_OUT
           : kind == OP_FMU_PLANT     ? OP_FMU_N_PLANT_OUT
           : kind == OP_FMU_CONTROLLER ? OP_FMU_N_CTRL_OUT
                                       : 0;
}

int32_t op_fmu_n_inputs(int32_t kind)
{
    return kind == OP_FMU_PLANT ? OP_FMU_N_PLANT_IN : kind == OP_FMU_CONTROLLER ? OP_FMU_N_CTRL_IN : 0;
}

/* The metrics as closed-loop outputs: metrics.<name> (the structured naming convention). */
static const char *const k_metric_outputs[] = {
#define X(name, unit, desc) "metrics." #name,
    OP_METRIC_LIST(X)
#undef X
};

/* Closed-loop output i: trace column i + 1 (t is the FMU's time), then metric, then status. */
static const char *cl_field(int32_t i, int32_t which)
{
    if (i < 0) return 0;
    if (i < OP_N_TRACE - 1)
        return which == 0 ? op_trace_name(i + 1) : which == 1 ? op_trace_unit(i + 1) : op_trace_desc(i + 1);
    i -= OP_N_TRACE - 1;
    if (i < OP_N_METRICS)
        return which == 0 ? k_metric_outputs[i] : which == 1 ? op_metric_unit(i) : op_metric_desc(i);
    if (i == OP_N_METRICS)
        return which == 0 ? "status" : which == 1 ? "-" : "0 running or finished; 1 non-finite state, 2 diverged, 3 wheel lift";
    return 0;
}

static const op_fmu_var *var_at(const op_fmu_var *t, int32_t n, int32_t i) { return (i >= 0 && i < n) ? &t[i] : 0; }

static const op_fmu_var *in_var(int32_t kind, int32_t i)
{
    return kind == OP_FMU_PLANT ? var_at(k_plant_in, OP_COUNT(k_plant_in), i)
           : kind == OP_FMU_CONTROLLER ? var_at(k_ctrl_in, OP_COUNT(k_ctrl_in), i)
                                       : 0;
}

/* Output i of a kind: which = 0 name, 1 unit, 2 description. */
static const char *out_field(int32_t kind, int32_t i, int32_t which)
{
    int32_t col = -1;
    if (kind == OP_FMU_CLOSED_LOOP) return cl_field(i, which);
    if (kind == OP_FMU_PLANT) {
        if (i >= 0 && i < OP_COUNT(k_plant_cols)) {
            col = k_plant_cols[i];
        } else {
            const op_fmu_var *v = var_at(k_plant_extra, OP_COUNT(k_plant_extra), i - OP_COUNT(k_plant_cols));
            return !v ? 0 : which == 0 ? v->name : which == 1 ? v->unit : v->desc;
        }
    } else if (kind == OP_FMU_CONTROLLER && i >= 0 && i < OP_COUNT(k_ctrl_cols)) {
        col = k_ctrl_cols[i];
    }
    if (col < 0) return 0;
    return which == 0 ? op_trace_name(col) : which == 1 ? op_trace_unit(col) : op_trace_desc(col);
}

const char *op_fmu_output_name(int32_t kind, int32_t i) { return out_field(kind, i, 0); }
const char *op_fmu_output_unit(int32_t kind, int32_t i) { return out_field(kind, i, 1); }
const char *op_fmu_output_desc(int32_t kind, int32_t i) { return out_field(kind, i, 2); }
const char *op_fmu_input_name(int32_t kind, int32_t i)
{
    const op_fmu_var *v = in_var(kind, i);
    return v ? v->name : 0;
}
const char *op_fmu_input_unit(int32_t kind, int32_t i)
{
    const op_fmu_var *v = in_var(kind, i);
    return v ? v->unit : 0;
}
const char *op_fmu_input_desc(int32_t kind, int32_t i)
{
    const op_fmu_var *v = in_var(kind, i);
    return v ? v->desc : 0;
}
op_real op_fmu_input_start(int32_t kind, int32_t i)
{
    const op_fmu_var *v = in_var(kind, i);
    return v ? v->start : 0.0;
}

/* ---- messages ---- */

#if defined(__GNUC__) || defined(__clang__)
__attribute__((format(printf, 2, 3)))
#endif
static int32_t fail(op_fmu *m, const char *fmt, ...)
{
    /* printf-like: the format attribute has the compiler check every call's arguments */
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(m->msg, sizeof m->msg, fmt, ap);
    va_end(ap);
    if (m->log) m->log(m->log_env, 3, "logStatusError", m->msg);
    return OP_ERR_BAD_INPUT;
}

/* ---- the resource file ---- */

typedef struct {
    const char *name;
    size_t offset;
} op_member;
static const op_member k_vehicle[] = {
#define X(name, unit) {#name, offsetof(op_vehicle_params, name)},
    OP_VEHICLE_FIELDS(X)
#undef X
};
static const op_member k_powertrain[] = {
#define X(name, unit) {#name, offsetof(op_powertrain_params, name)},
    OP_POWERTRAIN_FIELDS(X)
#undef X
};

static int32_t member_index(const op_member *t, int32_t n, const char *name)
{
    int32_t i;
    for (i = 0; i < n; ++i) {
        if (strcmp(t[i].name, name) == 0) return i;
    }
    return -1;
}

static const op_field *config_field(const char *name)
{
    int32_t n, i;
    const op_field *f = op_sim_config_fields(&n);
    for (i = 0; i < n; ++i) {
        if (strcmp(f[i].name, name) == 0) return &f[i];
    }
    return 0;
}

/* Read one whitespace-separated token from *p (NUL-terminated in place). */
static char *token(char **p)
{
    char *s = *p, *t;
    while (*s == ' ' || *s == '\t') ++s;
    if (*s == '\0' || *s == '\n' || *s == '\r') return 0;
    t = s;
    while (*s && *s != ' ' && *s != '\t' && *s != '\n' && *s != '\r') ++s;
    if (*s) *s++ = '\0';
    *p = s;
    return t;
}

static int num(char **p, double *v)
{
    char *t = token(p), *end;
    if (!t) return 0;
    *v = strtod(t, &end);
    return *end == '\0';
}

static int inum(char **p, int32_t *v, int32_t lo, int32_t hi)
{
    double d;
    if (!num(p, &d) || d != floor(d) || d < lo || d > hi) return 0;
    *v = (int32_t)d;
    return 1;
}

/* The rest of the line, trimmed. */
static void rest(char *p, char *out, size_t n)
{
    size_t len;
    while (*p == ' ' || *p == '\t') ++p;
    strncpy(out, p, n - 1);
    out[n - 1] = '\0';
    len = strlen(out);
    while (len > 0 && (out[len - 1] == '\n' || out[len - 1] == '\r' || out[len - 1] == ' ')) out[--len] = '\0';
}

enum { OP_SLOT_REF = 0, OP_SLOT_GRADE, OP_SLOT_WIND, OP_SLOT_AERO, OP_SLOT_MU, OP_SLOT_PEDAL, OP_N_SLOTS };

int32_t op_fmu_load(op_fmu *m, const char *path)
{
    FILE *fp;
    char line[1024];
    int32_t lineno = 0, version = 0, got_kind = 0, slot_n[OP_N_SLOTS], slot_at[OP_N_SLOTS], slot_by[OP_N_SLOTS];
    int32_t cur_slot = -1, cur_left = 0, used = 0, i, r;
    op_signal *sig[OP_N_SLOTS];
    for (i = 0; i < OP_N_SLOTS; ++i) slot_n[i] = slot_at[i] = slot_by[i] = 0;
    for (i = 0; i < OP_N_SLOTS; ++i) slot_at[i] = -1;
    op_loop_init(&m->loop);
    if (!path || !(fp = fopen(path, "r"))) return fail(m, "cannot open the FMU's scenario %s", path);
    /* first pass: the knot count, so that the signals take one allocation of the size they need */
    while (fgets(line, sizeof line, fp)) {
        char *p = line, *t = token(&p);
        int32_t n;
        if (t && strcmp(t, "signal") == 0 && token(&p) && token(&p) && inum(&p, &n, 1, OP_FMU_MAX_KNOTS)) used += n;
        if (used > OP_FMU_MAX_KNOTS) {
            fclose(fp);
            return fail(m, "%s: more than %d knots in all", path, (int)OP_FMU_MAX_KNOTS);
        }
    }
    m->knots = (op_real *)calloc((size_t)(2 * (used > 0 ? used : 1)), sizeof(op_real));
    if (!m->knots) {
        fclose(fp);
        return fail(m, "%s: out of memory for the signals", path);
    }
    rewind(fp);
    used = 0;
    while (fgets(line, sizeof line, fp)) {
        char *p = line, *t;
        ++lineno;
        if (cur_left > 0) { /* a knot of the current signal: s y */
            double s, y;
            if (!num(&p, &s) || !num(&p, &y)) goto bad;
            m->knots[2 * used] = s;
            m->knots[2 * used + 1] = y;
            ++used;
            --cur_left;
            continue;
        }
        t = token(&p);
        if (!t || t[0] == '#') continue;
        if (strcmp(t, "onepedal-fmu") == 0) {
            if (!inum(&p, &version, 1, 1)) goto bad;
        } else if (strcmp(t, "kind") == 0) {
            if (!inum(&p, &m->kind, 0, OP_FMU_N_KINDS - 1)) goto bad;
            got_kind = 1;
        } else if (strcmp(t, "stage") == 0) {
            char *name;
            if (!inum(&p, &r, 0, OP_N_ROLES - 1) || !(name = token(&p))) goto bad;
            if (op_loop_set_stage(&m->loop, r, name) != OP_OK) {
                fclose(fp);
                return fail(m, "the FMU's scenario names a stage '%s' this build does not register", name);
            }
            strncpy(m->stage_name[r], name, sizeof m->stage_name[r] - 1);
        } else if (strcmp(t, "param") == 0) {
            op_fmu_param *q;
            char *unit;
            if (m->n_params >= OP_FMU_MAX_PARAMS) goto bad;
            q = &m->par[m->n_params];
            if (!inum(&p, &q->is_int, 0, 1) || !inum(&p, &q->tunable, 0, 1) || !num(&p, &q->start) ||
                !inum(&p, &q->has_lo, 0, 1) || !num(&p, &q->lo) || !inum(&p, &q->lo_open, 0, 1) ||
                !inum(&p, &q->has_hi, 0, 1) || !num(&p, &q->hi) || !inum(&p, &q->hi_open, 0, 1) ||
                !(unit = token(&p)))
                goto bad;
            strncpy(q->unit, strcmp(unit, "-") == 0 ? "" : unit, sizeof q->unit - 1);
            rest(p, q->name, sizeof q->name);
            if (!q->name[0]) goto bad;
            m->P[m->n_params] = q->start;
            ++m->n_params;
        } else if (strcmp(t, "lock") == 0) {
            int32_t j;
            if (!inum(&p, &j, 0, m->n_params - 1)) goto bad;
            m->par[j].locked = 1;
            rest(p, m->par[j].why, sizeof m->par[j].why);
        } else if (strcmp(t, "target") == 0) {
            op_fmu_target *g;
            char *name;
            int32_t j;
            if (m->n_targets >= OP_FMU_MAX_TARGETS) goto bad;
            g = &m->tgt[m->n_targets];
            if (!inum(&p, &g->dest, 0, OP_FMU_DEST_REF_SOURCE) || !inum(&p, &g->role, 0, OP_N_ROLES - 1) ||
                !(name = token(&p)) || !inum(&p, &g->round_, 0, 1) || !num(&p, &g->scale) ||
                !inum(&p, &g->nf, 0, OP_FMU_MAX_FACTORS))
                goto bad;
            strncpy(g->name, name, sizeof g->name - 1);
            for (j = 0; j < g->nf; ++j) {
                if (!inum(&p, &g->f_param[j], 0, m->n_params - 1) || !num(&p, &g->f_pow[j])) goto bad;
            }
            g->index = 0;
            g->field = 0;
            if (g->dest == OP_FMU_DEST_VEHICLE) {
                g->index = member_index(k_vehicle, OP_COUNT(k_vehicle), name);
            } else if (g->dest == OP_FMU_DEST_POWERTRAIN) {
                g->index = member_index(k_powertrain, OP_COUNT(k_powertrain), name);
            } else if (g->dest == OP_FMU_DEST_STAGE) {
                g->field = m->loop.stage[g->role] ? op_stage_field(m->loop.stage[g->role], name) : 0;
                g->index = g->field ? 0 : -1;
            } else if (g->dest == OP_FMU_DEST_CONFIG) {
                g->field = config_field(name);
                g->index = g->field ? 0 : -1;
            } else if (g->dest == OP_FMU_DEST_X0) {
                g->index = atoi(name);
                if (g->index < 0 || g->index >= OP_NX) g->index = -1;
            }
            if (g->index < 0) {
                fclose(fp);
                return fail(m, "the FMU's scenario writes '%s', which this build does not have", name);
            }
            ++m->n_targets;
        } else if (strcmp(t, "rule") == 0) {
            op_fmu_rule *q;
            if (m->n_rules >= OP_FMU_MAX_RULES) goto bad;
            q = &m->rule[m->n_rules];
            if (!inum(&p, &q->kind, 0, 4) || !inum(&p, &q->a, 0, m->n_params - 1) ||
                !inum(&p, &q->b, 0, m->n_params - 1) || !num(&p, &q->c))
                goto bad;
            rest(p, q->msg, sizeof q->msg);
            ++m->n_rules;
        } else if (strcmp(t, "signal") == 0) {
            int32_t n;
            if (!inum(&p, &cur_slot, 0, OP_N_SLOTS - 1) || !inum(&p, &slot_by[cur_slot], 0, 1) ||
                !inum(&p, &n, 1, OP_FMU_MAX_KNOTS))
                goto bad;
            slot_at[cur_slot] = used;
            slot_n[cur_slot] = n;
            cur_left = n;
        } else if (strcmp(t, "refkind") == 0) {
            if (!inum(&p, &m->ref_kind, 0, 2)) goto bad;
        } else if (strcmp(t, "end") == 0) {
            break;
        } else {
            goto bad;
        }
    }
    fclose(fp);
    if (version != 1 || !got_kind || cur_left > 0 || slot_at[OP_SLOT_REF] < 0 || slot_at[OP_SLOT_GRADE] < 0 ||
        slot_at[OP_SLOT_WIND] < 0 || slot_at[OP_SLOT_AERO] < 0 || slot_at[OP_SLOT_MU] < 0)
        return fail(m, "%s: incomplete (version, kind and the five signals are needed)", path);
    for (r = 0; r < OP_N_ROLES; ++r) {
        if (!m->loop.stage[r]) return fail(m, "%s: no stage for the role %s", path, op_role_name(r));
    }
    /* the signals: knots interleaved (s, y) in the file, split here into the core's arrays */
    sig[OP_SLOT_REF] = &m->prof.ref.sig;
    sig[OP_SLOT_GRADE] = &m->prof.grade_rad;
    sig[OP_SLOT_WIND] = &m->prof.wind_mps;
    sig[OP_SLOT_AERO] = &m->prof.aero_factor;
    sig[OP_SLOT_MU] = &m->prof.mu_scale;
    sig[OP_SLOT_PEDAL] = &m->prof.pedal;
    {
        /* rearrange in place into [s of every slot ...][y of every slot ...] per slot: copy through a scratch */
        op_real *split = (op_real *)calloc((size_t)(2 * (used > 0 ? used : 1)), sizeof(op_real));
        if (!split) return fail(m, "%s: out of memory for the signals", path);
        for (i = 0; i < OP_N_SLOTS; ++i) {
            int32_t j, a = slot_at[i], n = slot_n[i];
            if (a < 0) {
                sig[i]->s = sig[i]->y = 0;
                sig[i]->n = 0;
                sig[i]->by = 0;
                continue;
            }
            for (j = 0; j < n; ++j) {
                split[2 * a + j] = m->knots[2 * (a + j)];
                split[2 * a + n + j] = m->knots[2 * (a + j) + 1];
            }
            sig[i]->s = &split[2 * a];
            sig[i]->y = &split[2 * a + n];
            sig[i]->n = n;
            sig[i]->by = slot_by[i];
        }
        free(m->knots);
        m->knots = split;
        m->n_knots = used;
    }
    m->prof.ref.kind = m->ref_kind;
    op_fmu_reset(m);
    return OP_OK;
bad:
    fclose(fp);
    snprintf(m->msg, sizeof m->msg, "%s, line %d: not understood (a file the exporter did not write?)", path, lineno);
    if (m->log) m->log(m->log_env, 3, "logStatusError", m->msg);
    return OP_ERR_BAD_INPUT;
}

void op_fmu_free(op_fmu *m)
{
    free(m->knots);
    m->knots = 0;
}

void op_fmu_reset(op_fmu *m)
{
    int32_t i;
    for (i = 0; i < m->n_params; ++i) m->P[i] = m->par[i].start;
    for (i = 0; i < OP_FMU_MAX_IN; ++i) m->u[i] = op_fmu_input_start(m->kind, i);
    for (i = 0; i < OP_FMU_MAX_OUT; ++i) m->y[i] = 0.0;
    m->mode = OP_FMU_INSTANTIATED;
    m->k = 0;
    m->stepped = 0;
    m->time_s = 0.0;
}

/* ---- variables ---- */

int32_t op_fmu_n_vars(const op_fmu *m) { return 1 + op_fmu_n_outputs(m->kind) + op_fmu_n_inputs(m->kind) + m->n_params; }

static int32_t param_of(const op_fmu *m, uint32_t vr)
{
    const int32_t base = 1 + op_fmu_n_outputs(m->kind) + op_fmu_n_inputs(m->kind);
    return (int32_t)vr >= base && (int32_t)vr < base + m->n_params ? (int32_t)vr - base : -1;
}

int32_t op_fmu_is_int(const op_fmu *m, uint32_t vr)
{
    const int32_t i = param_of(m, vr);
    return i >= 0 && m->par[i].is_int;
}

int32_t op_fmu_get(op_fmu *m, uint32_t vr, op_real *v)
{
    const int32_t n_out = op_fmu_n_outputs(m->kind), n_in = op_fmu_n_inputs(m->kind);
    const int32_t ip = param_of(m, vr);
    if (vr == 0) {
        *v = m->time_s;
    } else if ((int32_t)vr <= n_out) {
        *v = m->y[vr - 1];
    } else if ((int32_t)vr <= n_out + n_in) {
        *v = m->u[vr - 1 - n_out];
    } else if (ip >= 0) {
        *v = m->P[ip];
    } else {
        return fail(m, "no variable with value reference %g", (double)vr);
    }
    return OP_OK;
}

static int in_range(const op_fmu_param *q, op_real v)
{
    if (!isfinite(v)) return 0;
    if (q->is_int && v != floor(v)) return 0;
    if (q->has_lo && (q->lo_open ? !(v > q->lo) : !(v >= q->lo))) return 0;
    if (q->has_hi && (q->hi_open ? !(v < q->hi) : !(v <= q->hi))) return 0;
    return 1;
}

static int32_t range_error(op_fmu *m, const op_fmu_param *q, op_real v)
{
    char lo[40], hi[40];
    if (q->has_lo) snprintf(lo, sizeof lo, "%s%g", q->lo_open ? "(" : "[", q->lo); else snprintf(lo, sizeof lo, "(-inf");
    if (q->has_hi) snprintf(hi, sizeof hi, "%g%s", q->hi, q->hi_open ? ")" : "]"); else snprintf(hi, sizeof hi, "inf)");
    snprintf(m->msg, sizeof m->msg, "%s: %g is outside the allowed range %s, %s %s%s", q->name, v, lo, hi, q->unit,
             q->is_int ? " (a whole number)" : "");
    if (m->log) m->log(m->log_env, 3, "logStatusError", m->msg);
    return OP_ERR_BAD_INPUT;
}

static int32_t apply(op_fmu *m);
static void plant_outputs(op_fmu *m);

int32_t op_fmu_set(op_fmu *m, uint32_t vr, op_real v)
{
    const int32_t n_out = op_fmu_n_outputs(m->kind), n_in = op_fmu_n_inputs(m->kind);
    const int32_t ip = param_of(m, vr);
    if ((int32_t)vr > n_out && (int32_t)vr <= n_out + n_in) {
        const int32_t j = (int32_t)vr - 1 - n_out;
        m->u[j] = v;
        /* sim.torque_steady_init: before the first step the powertrain starts at the request */
        if (m->kind == OP_FMU_PLANT && j == OP_FMU_PI_torque_request && m->mode == OP_FMU_STEP && !m->stepped &&
            m->cfg.torque_steady_init && isfinite(v)) {
            op_plant_run_start_torque(&m->plant, v);
            plant_outputs(m);
        }
        return OP_OK;
    }
    if (ip < 0) return fail(m, "value reference %g is not an input or a parameter", (double)vr);
    {
        const op_fmu_param *q = &m->par[ip];
        const op_real old = m->P[ip];
        if (m->mode == OP_FMU_STEP && !q->tunable)
            return fail(m, "%s is a fixed parameter: set it before the initialization ends", q->name);
        if (m->mode == OP_FMU_TERMINATED || m->mode == OP_FMU_FAILED)
            return fail(m, "%s: the FMU is terminated or failed", q->name);
        if (!in_range(q, v)) return range_error(m, q, v);
        if (q->locked && v != q->start) {
            snprintf(m->msg, sizeof m->msg, "%s: cannot change in this FMU (%s)", q->name, q->why);
            if (m->log) m->log(m->log_env, 3, "logStatusError", m->msg);
            return OP_ERR_BAD_INPUT;
        }
        m->P[ip] = v;
        if (m->mode == OP_FMU_STEP) { /* a tunable parameter between steps: the loop takes it at the next tick */
            if (apply(m) != OP_OK || op_loop_check(&m->loop) != OP_OK) {
                m->P[ip] = old;
                (void)apply(m);
                return fail(m, "%s: the loop refuses %g (a cross-field check of its stage)", q->name, v);
            }
        }
    }
    return OP_OK;
}

/* ---- parameters to the core's structs ---- */

static int32_t apply(op_fmu *m)
{
    int32_t i, j;
    for (i = 0; i < m->n_targets; ++i) {
        const op_fmu_target *g = &m->tgt[i];
        op_real v = g->scale;
        for (j = 0; j < g->nf; ++j) {
            const op_real p = m->P[g->f_param[j]];
            v *= g->f_pow[j] == 1.0 ? p : g->f_pow[j] == -1.0 ? 1.0 / p : pow(p, g->f_pow[j]);
        }
        if (g->round_) v = floor(v + 0.5);
        switch (g->dest) {
        case OP_FMU_DEST_VEHICLE:
            memcpy((unsigned char *)&m->vp + k_vehicle[g->index].offset, &v, sizeof v);
            break;
        case OP_FMU_DEST_POWERTRAIN:
            memcpy((unsigned char *)&m->pt + k_powertrain[g->index].offset, &v, sizeof v);
            break;
        case OP_FMU_DEST_STAGE:
        case OP_FMU_DEST_CONFIG:
            if (!op_field_ok(g->field, v)) {
                snprintf(m->msg, sizeof m->msg, "%s %s (key %s) = %g is outside the core's range [%g, %g]",
                         g->dest == OP_FMU_DEST_STAGE ? op_role_name(g->role) : "config", g->name, g->field->key, v,
                         g->field->lo, g->field->hi);
                if (m->log) m->log(m->log_env, 3, "logStatusError", m->msg);
                return OP_ERR_BAD_INPUT;
            }
            op_field_set(g->field, g->dest == OP_FMU_DEST_STAGE ? (void *)&m->loop.params[g->role] : (void *)&m->cfg,
                         v);
            break;
        case OP_FMU_DEST_X0: m->x0[g->index] = v; break;
        case OP_FMU_DEST_REF_X0: m->prof.ref.x0_m = v; break;
        case OP_FMU_DEST_REF_V0: m->prof.ref.v0_mps = v; break;
        case OP_FMU_DEST_GRADE_OFFSET: m->prof.grade_offset_rad = v; break;
        case OP_FMU_DEST_ENV_SOURCE: m->env_from_inputs = v != 0.0; break;
        case OP_FMU_DEST_REF_SOURCE: m->ref_from_inputs = v != 0.0; break;
        default: return OP_ERR_BAD_INPUT;
        }
    }
    return OP_OK;
}

/* What only the profiles show, as compile_scenario checks it: the road's peak friction and total grade. */
static int32_t check_profiles(op_fmu *m)
{
    int32_t i;
    for (i = 0; i < m->prof.mu_scale.n; ++i) {
        const op_real mu = m->vp.D_f * m->prof.mu_scale.y[i];
        if (!(mu > 0.0 && mu <= 1.5 * (1 + 1e-12)))
            return fail(m, "road friction: tire.D times the road's scale reaches %g, outside the allowed range (0, 1.5]", mu);
    }
    for (i = 0; i < m->prof.grade_rad.n; ++i) {
        const op_real g = m->prof.grade_rad.y[i] + m->prof.grade_offset_rad;
        if (fabs(g) > 45.0 * OP_PI / 180.0 * (1 + 1e-12))
            return fail(m, "road.grade plus road.grade_offset reaches %g deg; |grade| must be at most 45 deg", g * 180.0 / OP_PI);
    }
    return OP_OK;
}

/* The scenario's cross-key rules (the exporter writes them from the schema's checks). */
static int32_t check_rules(op_fmu *m)
{
    int32_t i;
    for (i = 0; i < m->n_rules; ++i) {
        const op_fmu_rule *q = &m->rule[i];
        const op_real a = m->P[q->a], b = m->P[q->b];
        int ok;
        switch (q->kind) {
        case 0: ok = a + b <= q->c; break;
        case 1: ok = a < b; break;
        case 2: ok = a <= b; break;
        case 3: ok = a / b <= q->c; break;
        default: {
            const op_real n = a / b;
            ok = fabs(n - floor(n + 0.5)) <= 1e-6 * (n > 1.0 ? n : 1.0);
        }
        }
        if (!ok) {
            snprintf(m->msg, sizeof m->msg, "%s (%s = %g, %s = %g)", q->msg, m->par[q->a].name, a, m->par[q->b].name, b);
            if (m->log) m->log(m->log_env, 3, "logStatusError", m->msg);
            return OP_ERR_BAD_INPUT;
        }
    }
    return OP_OK;
}

static int32_t check_vehicle(op_fmu *m)
{
    const op_vehicle_params *vp = &m->vp;
    if (!(vp->m_kg > 0.0) || !(vp->r_w_m > 0.0) || !(vp->J_w_kgm2 > 0.0) || !(vp->v_slip_eps_mps > 0.0) ||
        !(vp->v_roll_eps_mps > 0.0) || !(vp->D_f > 0.0) || !(vp->B_f > 0.0))
        return fail(m, "the vehicle's parameters are outside the core's preconditions");
    return OP_OK;
}

/* ---- the run ---- */

static void cl_outputs(op_fmu *m, const op_real *row)
{
    int32_t i;
    op_real M[OP_N_METRICS];
    for (i = 1; i < OP_N_TRACE; ++i) m->y[i - 1] = row[i];
    op_sim_metrics(&m->sim, M);
    for (i = 0; i < OP_N_METRICS; ++i) m->y[OP_N_TRACE - 1 + i] = M[i];
    m->y[OP_N_TRACE - 1 + OP_N_METRICS] = (op_real)m->sim.status;
}

static void plant_outputs(op_fmu *m)
{
    const op_plant_run *pr = &m->plant;
    op_truth tr;
    op_real row[OP_N_TRACE];
    int32_t i;
    op_trace_row_plant(row, m->time_s, pr);
    for (i = 0; i < OP_COUNT(k_plant_cols); ++i) m->y[i] = row[k_plant_cols[i]];
    op_plant_run_truth(pr, m->time_s, &tr);
    m->y[OP_FMU_N_PLANT_TRACE + OP_FMU_PX_T_hub] = tr.T_hub_Nm;
    m->y[OP_FMU_N_PLANT_TRACE + OP_FMU_PX_Fx_r_free] = tr.Fx_r_N;
}

static void plant_status(op_fmu *m, int32_t st) { m->y[OP_FMU_N_PLANT_TRACE + OP_FMU_PX_status] = (op_real)st; }

static void ctrl_outputs(op_fmu *m, op_real T_req, int32_t limited)
{
    op_real row[OP_N_TRACE];
    int32_t i;
    op_trace_row_loop(row, &m->io, T_req, limited);
    for (i = 0; i < OP_COUNT(k_ctrl_cols); ++i) m->y[i] = row[k_ctrl_cols[i]];
}

static const char *status_text(int32_t st)
{
    return st == OP_ERR_NONFINITE ? "a state became NaN or inf"
           : st == OP_ERR_DIVERGED ? "the speed or a wheel speed left its sane range (sim.v_max)"
           : st == OP_ERR_WHEEL_LIFT ? "an axle load became negative (a wheel lifted: outside the model)"
                                     : "the run failed";
}

/* The plant's environment at the current time: the scenario's signals, or the inputs. */
static void plant_env(op_fmu *m)
{
    op_plant_run *pr = &m->plant;
    if (m->env_from_inputs) {
        op_plant_run_set_env(pr, m->u[OP_FMU_PI_env_grade], m->u[OP_FMU_PI_env_wind], m->u[OP_FMU_PI_env_aero_factor],
                             m->u[OP_FMU_PI_env_mu_scale]);
    } else {
        const op_profiles *p = &m->prof;
        const op_real t = m->time_s, x = pr->y[OP_X];
        const op_real t_end = (op_real)m->cfg.n_steps * m->cfg.dt_s;
        const int32_t last = fabs(t - t_end) <= 1e-9 * (1.0 + t_end);
        const op_signal *s[4];
        op_cursor *c[4];
        op_real v[4];
        int32_t i;
        s[0] = &p->grade_rad; s[1] = &p->wind_mps; s[2] = &p->aero_factor; s[3] = &p->mu_scale;
        c[0] = &m->cur.grade; c[1] = &m->cur.wind; c[2] = &m->cur.aero; c[3] = &m->cur.mu;
        for (i = 0; i < 4; ++i) v[i] = s[i]->by == OP_BY_POSITION ? op_signal_eval(s[i], c[i], x, 0) : op_signal_eval(s[i], c[i], t, last);
        op_plant_run_set_env(pr, v[0] + p->grade_offset_rad, v[1], v[2], v[3]);
    }
}

int32_t op_fmu_start(op_fmu *m, op_real t0_s)
{
    int32_t st;
    if (check_rules(m) != OP_OK || apply(m) != OP_OK || check_vehicle(m) != OP_OK || check_profiles(m) != OP_OK)
        return OP_ERR_BAD_INPUT;
    {
        int32_t role = -1;
        const char *why = 0;
        if (op_loop_check_why(&m->loop, &role, &why) != OP_OK)
            return fail(m, "the %s stage refuses its parameters: %s", role >= 0 ? op_role_name(role) : "loop's",
                        why ? why : "a stage is missing");
    }
    if (fabs(t0_s) > 0.0) return fail(m, "the scenario starts at t = 0, not %g s", t0_s);
    m->time_s = 0.0;
    m->k = 0;
    m->stepped = 0;
    m->cfg.trace_every = 0;
    if (m->kind == OP_FMU_CLOSED_LOOP) {
        op_real row[OP_N_TRACE];
        if (op_sim_begin(&m->sim, &m->vp, &m->pt, &m->loop, &m->cfg, &m->prof, m->x0) != OP_OK)
            return fail(m, "the core refuses the run's parameters");
        st = op_sim_tick(&m->sim, row);
        if (st != OP_OK) return fail(m, "t = 0: %s", status_text(st));
        cl_outputs(m, row);
    } else if (m->kind == OP_FMU_PLANT) {
        op_plant_run_begin(&m->plant, &m->vp, &m->pt, &m->cfg, m->x0);
        op_cursor_reset(&m->cur.grade);
        op_cursor_reset(&m->cur.wind);
        op_cursor_reset(&m->cur.aero);
        op_cursor_reset(&m->cur.mu);
        plant_env(m);
        st = op_plant_run_eval(&m->plant);
        plant_outputs(m);
        plant_status(m, st);
        if (st != OP_OK) return fail(m, "t = 0: %s", status_text(st));
    } else {
        op_loop_reset(&m->loop);
        op_ref_reset(&m->prof.ref, &m->rs);
        op_cursor_reset(&m->cur.pedal);
        m->T_applied_Nm = 0.0;
        memset(&m->io, 0, sizeof m->io); /* no brake applied before the first step */
        /* no command before the first step: doStep(t, h) computes the one held over [t, t + h) */
    }
    m->mode = OP_FMU_STEP;
    return OP_OK;
}

static int32_t check_time(op_fmu *m, op_real t_s)
{
    if (fabs(t_s - m->time_s) > 1e-9 * (1.0 + fabs(t_s)))
        return fail(m, "doStep at t = %g s, but the FMU is at %g s", t_s, m->time_s);
    return OP_OK;
}

int32_t op_fmu_step(op_fmu *m, op_real t_s, op_real h_s)
{
    const op_real dt = m->cfg.dt_s;
    int32_t st;
    if (m->mode != OP_FMU_STEP) return fail(m, "doStep outside step mode");
    if (!(h_s > 0.0) || !isfinite(h_s)) return fail(m, "doStep with a step of %g s (must be > 0)", h_s);
    if (check_time(m, t_s) != OP_OK) return OP_ERR_BAD_INPUT;
    if (m->kind == OP_FMU_CLOSED_LOOP) {
        const op_real nr = h_s / dt;
        const int32_t n = (int32_t)floor(nr + 0.5);
        int32_t i;
        op_real row[OP_N_TRACE];
        if (n < 1 || fabs(nr - (op_real)n) > 1e-6)
            return fail(m, "the communication step %g s must be a whole number of controller.sample_time (%g s)", h_s, dt);
        if (m->k + n > m->cfg.n_steps)
            return fail(m, "the scenario ends at t = %g s (sim.t_end); this step would pass it by %g s", (op_real)m->cfg.n_steps * dt, (op_real)(m->k + n - m->cfg.n_steps) * dt);
        for (i = 0; i < n; ++i) {
            op_sim_advance(&m->sim);
            st = op_sim_tick(&m->sim, row);
            if (st != OP_OK) {
                m->y[OP_FMU_N_CL_OUT - 1] = (op_real)st;
                m->mode = OP_FMU_FAILED;
                return fail(m, "%s: the run stopped at t = %g s", status_text(st), (op_real)(m->k + i + 1) * dt);
            }
            cl_outputs(m, row);
        }
        m->k += n;
        m->time_s = (op_real)m->k * dt; /* t = k h, never t += h */
        return OP_OK;
    }
    if (m->kind == OP_FMU_PLANT) {
        op_plant_run *pr = &m->plant;
        const op_real *u = m->u;
        op_real Pb, Pa;
        if (m->env_from_inputs) {
            const op_env before = pr->env;
            plant_env(m);
            if (before.grade_rad != pr->env.grade_rad || before.v_wind_mps != pr->env.v_wind_mps ||
                before.aero_factor != pr->env.aero_factor || before.mu_scale != pr->env.mu_scale)
                (void)op_plant_run_eval(pr); /* the inputs of this point changed since it was evaluated */
        }
        if (!isfinite(u[OP_FMU_PI_torque_request]) || !isfinite(u[OP_FMU_PI_brake_f]) || !isfinite(u[OP_FMU_PI_brake_r]) ||
            u[OP_FMU_PI_brake_f] < 0.0 || u[OP_FMU_PI_brake_r] < 0.0)
            return fail(m, "t = %g s: torque_request must be finite and brake_f, brake_r finite and >= 0", t_s);
        if (!m->stepped && m->cfg.torque_steady_init) op_plant_run_start_torque(pr, u[OP_FMU_PI_torque_request]);
        if (fabs(h_s - pr->dt_s) > 1e-12 * h_s) {
            /* another communication step: the exact powertrain table for it (any step is integrated) */
            op_plant_init(&pr->pm, &m->vp, &m->pt, h_s / (op_real)pr->substeps);
            pr->dt_s = h_s;
        }
        op_plant_run_hold(pr, u[OP_FMU_PI_torque_request], u[OP_FMU_PI_brake_f], u[OP_FMU_PI_brake_r], &Pb, &Pa);
        (void)op_plant_run_advance(pr);
        m->stepped = 1;
        ++m->k;
        {
            /* on the controller's grid the time is k dt exactly (as the closed loop's), elsewhere t + h */
            const op_real t1 = t_s + h_s, tk = (op_real)m->k * dt;
            m->time_s = fabs(t1 - tk) <= 1e-9 * (1.0 + t1) ? tk : t1;
        }
        plant_env(m);
        st = op_plant_run_eval(pr);
        plant_outputs(m);
        plant_status(m, st);
        if (st != OP_OK) {
            m->mode = OP_FMU_FAILED;
            return fail(m, "%s: the plant stopped at t = %g s", status_text(st), m->time_s);
        }
        return OP_OK;
    }
    {
        /* the controller: one tick, from the inputs at t, held over [t, t + dt) */
        const op_real *u = m->u;
        const int32_t k = m->k, last = k == m->cfg.n_steps;
        op_truth tr;
        op_driver_input di;
        op_real T_req;
        int32_t limited;
        if (fabs(h_s - dt) > 1e-9 * dt)
            return fail(m, "the controller's communication step is its sample time %g s, not %g s", dt, h_s);
        tr.t_s = (op_real)k * dt;
        tr.x_m = u[OP_FMU_CI_x];
        tr.v_mps = u[OP_FMU_CI_v];
        tr.omega_f_radps = u[OP_FMU_CI_omega_f];
        tr.omega_r_radps = u[OP_FMU_CI_omega_r];
        tr.a_mps2 = u[OP_FMU_CI_a];
        tr.T_hub_Nm = u[OP_FMU_CI_T_hub];
        tr.grade_rad = u[OP_FMU_CI_grade];
        tr.Fa_N = u[OP_FMU_CI_Fa];
        tr.Fx_r_N = u[OP_FMU_CI_Fx_r_free];
        tr.Fz_f_N = u[OP_FMU_CI_Fz_f];
        tr.mu_peak = u[OP_FMU_CI_mu_road];
        tr.T_brake_r_Nm = m->io.ao.T_brake_r_Nm; /* the brakes this controller applies (its own output) */
        tr.mu_hat = NAN;
        tr.mu_conf = NAN;
        if (m->ref_from_inputs) {
            di.x_ref_m = u[OP_FMU_CI_ref_x];
            di.v_ref_mps = u[OP_FMU_CI_ref_v];
            di.a_ref_mps2 = u[OP_FMU_CI_ref_a];
            di.pedal = m->prof.pedal.n > 0 ? u[OP_FMU_CI_ref_pedal] : NAN; /* no pedal: NaN, as a run without one */
            di.ref = 0;
        } else {
            if (k > m->cfg.n_steps)
                return fail(m, "the scenario's reference ends at t = %g s (sim.t_end)", (op_real)m->cfg.n_steps * dt);
            op_ref_eval(&m->prof.ref, &m->rs, tr.t_s, (op_real)(k + 1) * dt, last, k + 1 == m->cfg.n_steps, &di.x_ref_m,
                        &di.v_ref_mps, &di.a_ref_mps2);
            di.pedal = m->prof.pedal.n > 0 ? op_signal_eval(&m->prof.pedal, &m->cur.pedal, tr.t_s, last) : NAN;
            di.ref = &m->prof.ref;
        }
        di.dt_s = dt;
        op_loop_tick(&m->loop, &tr, u[OP_FMU_CI_torque], &di, m->T_applied_Nm, &m->io);
        T_req = m->io.ao.T_Nm;
        if (k == 0 && m->cfg.torque_steady_init) op_loop_restart_actuator(&m->loop, &m->io, T_req);
        limited = op_loop_limited(&m->io, u[OP_FMU_CI_mu_road], u[OP_FMU_CI_Fz_f]);
        m->T_applied_Nm = T_req;
        ctrl_outputs(m, T_req, limited);
        m->k = k + 1;
        m->time_s = (op_real)m->k * dt;
        return OP_OK;
    }
}
