/* The FMU's resource file (resources/onepedal.txt, written by src/onepedal/fmu.py; docs/fmu.md): read
 * into the instance, one function per kind of line. The knots of every signal take one allocation. */
#include "op_fmu_internal.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The slots of the signals (as the exporter numbers them: _SLOTS in src/onepedal/fmu.py). */
enum { OP_SLOT_REF = 0, OP_SLOT_GRADE, OP_SLOT_WIND, OP_SLOT_AERO, OP_SLOT_MU, OP_SLOT_PEDAL, OP_SLOT_CURV, OP_N_SLOTS };

/* The reader's state across the lines: what was read so far and the signal whose knots follow. */
typedef struct {
    op_fmu *m;
    const char *path;
    int32_t version, got_kind;
    int32_t slot_n[OP_N_SLOTS], slot_at[OP_N_SLOTS], slot_by[OP_N_SLOTS];
    int32_t cur_slot, cur_left, used;
} op_fmu_reader;

/* What a line gave: taken, not understood (the reader names the line), or refused with its own message. */
enum { OP_LINE_OK = 0, OP_LINE_BAD, OP_LINE_REFUSED, OP_LINE_END };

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

/* ---- one function per kind of line: p is the line after its keyword ---- */

static int32_t line_version(op_fmu_reader *r, char *p) { return inum(&p, &r->version, 1, 1) ? OP_LINE_OK : OP_LINE_BAD; }

static int32_t line_kind(op_fmu_reader *r, char *p)
{
    if (!inum(&p, &r->m->kind, 0, OP_FMU_N_KINDS - 1)) return OP_LINE_BAD;
    r->got_kind = 1;
    return OP_LINE_OK;
}

static int32_t line_stage(op_fmu_reader *r, char *p)
{
    op_fmu *m = r->m;
    int32_t role;
    char *name;
    if (!inum(&p, &role, 0, OP_N_ROLES - 1) || !(name = token(&p))) return OP_LINE_BAD;
    if (op_loop_set_stage(&m->loop, role, name) != OP_OK) {
        (void)op_fmu_fail(m, "the FMU's scenario names a stage '%s' this build does not register", name);
        return OP_LINE_REFUSED;
    }
    strncpy(m->stage_name[role], name, sizeof m->stage_name[role] - 1);
    return OP_LINE_OK;
}

static int32_t line_param(op_fmu_reader *r, char *p)
{
    op_fmu *m = r->m;
    op_fmu_param *q;
    char *unit;
    if (m->n_params >= OP_FMU_MAX_PARAMS) return OP_LINE_BAD;
    q = &m->par[m->n_params];
    if (!inum(&p, &q->is_int, 0, 1) || !inum(&p, &q->tunable, 0, 1) || !num(&p, &q->start) ||
        !inum(&p, &q->has_lo, 0, 1) || !num(&p, &q->lo) || !inum(&p, &q->lo_open, 0, 1) ||
        !inum(&p, &q->has_hi, 0, 1) || !num(&p, &q->hi) || !inum(&p, &q->hi_open, 0, 1) ||
        !(unit = token(&p)))
        return OP_LINE_BAD;
    strncpy(q->unit, strcmp(unit, "-") == 0 ? "" : unit, sizeof q->unit - 1);
    rest(p, q->name, sizeof q->name);
    if (!q->name[0]) return OP_LINE_BAD;
    m->P[m->n_params] = q->start;
    ++m->n_params;
    return OP_LINE_OK;
}

static int32_t line_lock(op_fmu_reader *r, char *p)
{
    op_fmu *m = r->m;
    int32_t j;
    if (!inum(&p, &j, 0, m->n_params - 1)) return OP_LINE_BAD;
    m->par[j].locked = 1;
    rest(p, m->par[j].why, sizeof m->par[j].why);
    return OP_LINE_OK;
}

static int32_t line_target(op_fmu_reader *r, char *p)
{
    op_fmu *m = r->m;
    op_fmu_target *g;
    char *name;
    int32_t j;
    if (m->n_targets >= OP_FMU_MAX_TARGETS) return OP_LINE_BAD;
    g = &m->tgt[m->n_targets];
    if (!inum(&p, &g->dest, 0, OP_FMU_DEST_REF_SOURCE) || !inum(&p, &g->role, 0, OP_N_ROLES - 1) ||
        !(name = token(&p)) || !inum(&p, &g->round_, 0, 1) || !num(&p, &g->scale) ||
        !inum(&p, &g->nf, 0, OP_FMU_MAX_FACTORS))
        return OP_LINE_BAD;
    strncpy(g->name, name, sizeof g->name - 1);
    for (j = 0; j < g->nf; ++j) {
        if (!inum(&p, &g->f_param[j], 0, m->n_params - 1) || !num(&p, &g->f_pow[j])) return OP_LINE_BAD;
    }
    if (op_fmu_resolve_target(m, g) != OP_OK) return OP_LINE_REFUSED;
    ++m->n_targets;
    return OP_LINE_OK;
}

static int32_t line_rule(op_fmu_reader *r, char *p)
{
    op_fmu *m = r->m;
    op_fmu_rule *q;
    if (m->n_rules >= OP_FMU_MAX_RULES) return OP_LINE_BAD;
    q = &m->rule[m->n_rules];
    if (!inum(&p, &q->kind, 0, 4) || !inum(&p, &q->a, 0, m->n_params - 1) ||
        !inum(&p, &q->b, 0, m->n_params - 1) || !num(&p, &q->c))
        return OP_LINE_BAD;
    rest(p, q->msg, sizeof q->msg);
    ++m->n_rules;
    return OP_LINE_OK;
}

/* "signal SLOT BY N": its N knots follow, one "s y" a line. */
static int32_t line_signal(op_fmu_reader *r, char *p)
{
    int32_t n;
    if (!inum(&p, &r->cur_slot, 0, OP_N_SLOTS - 1) || !inum(&p, &r->slot_by[r->cur_slot], 0, 1) ||
        !inum(&p, &n, 1, OP_FMU_MAX_KNOTS))
        return OP_LINE_BAD;
    r->slot_at[r->cur_slot] = r->used;
    r->slot_n[r->cur_slot] = n;
    r->cur_left = n;
    return OP_LINE_OK;
}

static int32_t line_refkind(op_fmu_reader *r, char *p) { return inum(&p, &r->m->ref_kind, 0, 2) ? OP_LINE_OK : OP_LINE_BAD; }

static int32_t line_end(op_fmu_reader *r, char *p)
{
    (void)r;
    (void)p;
    return OP_LINE_END;
}

/* A knot of the current signal: s y. */
static int32_t line_knot(op_fmu_reader *r, char *p)
{
    double s, y;
    if (!num(&p, &s) || !num(&p, &y)) return OP_LINE_BAD;
    r->m->knots[2 * r->used] = s;
    r->m->knots[2 * r->used + 1] = y;
    ++r->used;
    --r->cur_left;
    return OP_LINE_OK;
}

typedef int32_t (*op_fmu_line_fn)(op_fmu_reader *r, char *p);
static const struct {
    const char *keyword;
    op_fmu_line_fn read;
} k_lines[] = {
    {"onepedal-fmu", line_version}, {"kind", line_kind}, {"stage", line_stage}, {"param", line_param},
    {"lock", line_lock}, {"target", line_target}, {"rule", line_rule}, {"signal", line_signal},
    {"refkind", line_refkind}, {"end", line_end},
};

/* One line: a knot while a signal's are due, else a keyword and its fields; comments and blank lines pass. */
static int32_t read_line(op_fmu_reader *r, char *line)
{
    char *p = line, *t;
    size_t i;
    if (r->cur_left > 0) return line_knot(r, p);
    t = token(&p);
    if (!t || t[0] == '#') return OP_LINE_OK;
    for (i = 0; i < sizeof k_lines / sizeof k_lines[0]; ++i) {
        if (strcmp(t, k_lines[i].keyword) == 0) return k_lines[i].read(r, p);
    }
    return OP_LINE_BAD;
}

/* First pass: the knot count, so that the signals take one allocation of the size they need. */
static int32_t alloc_knots(op_fmu_reader *r, FILE *fp)
{
    char line[1024];
    int32_t used = 0;
    while (fgets(line, sizeof line, fp)) {
        char *p = line, *t = token(&p);
        int32_t n;
        if (t && strcmp(t, "signal") == 0 && token(&p) && token(&p) && inum(&p, &n, 1, OP_FMU_MAX_KNOTS)) used += n;
        if (used > OP_FMU_MAX_KNOTS) return op_fmu_fail(r->m, "%s: more than %d knots in all", r->path, (int)OP_FMU_MAX_KNOTS);
    }
    r->m->knots = (op_real *)calloc((size_t)(2 * (used > 0 ? used : 1)), sizeof(op_real));
    if (!r->m->knots) return op_fmu_fail(r->m, "%s: out of memory for the signals", r->path);
    rewind(fp);
    return OP_OK;
}

/* Second pass: every line, up to "end" or the end of the file. */
static int32_t read_lines(op_fmu_reader *r, FILE *fp)
{
    char line[1024];
    int32_t lineno = 0;
    while (fgets(line, sizeof line, fp)) {
        int32_t st;
        ++lineno;
        st = read_line(r, line);
        if (st == OP_LINE_END) break;
        if (st == OP_LINE_REFUSED) return OP_ERR_BAD_INPUT;
        if (st == OP_LINE_BAD)
            return op_fmu_fail(r->m, "%s, line %d: not understood (a file the exporter did not write?)", r->path, lineno);
    }
    return OP_OK;
}

/* What a file needs to hold: its version, its kind, the five signals of the road and a stage per role. */
static int32_t check_complete(const op_fmu_reader *r)
{
    int32_t role;
    if (r->version != 1 || !r->got_kind || r->cur_left > 0 || r->slot_at[OP_SLOT_REF] < 0 ||
        r->slot_at[OP_SLOT_GRADE] < 0 || r->slot_at[OP_SLOT_WIND] < 0 || r->slot_at[OP_SLOT_AERO] < 0 ||
        r->slot_at[OP_SLOT_MU] < 0)
        return op_fmu_fail(r->m, "%s: incomplete (version, kind and the five signals are needed)", r->path);
    for (role = 0; role < OP_N_ROLES; ++role) {
        if (!r->m->loop.stage[role]) return op_fmu_fail(r->m, "%s: no stage for the role %s", r->path, op_role_name(role));
    }
    return OP_OK;
}

/* The signals: knots interleaved (s, y) in the file, split here into the core's arrays. */
static int32_t split_signals(const op_fmu_reader *r)
{
    op_fmu *m = r->m;
    op_signal *sig[OP_N_SLOTS];
    op_real *split;
    int32_t i;
    sig[OP_SLOT_REF] = &m->prof.ref.sig;
    sig[OP_SLOT_GRADE] = &m->prof.grade_rad;
    sig[OP_SLOT_WIND] = &m->prof.wind_mps;
    sig[OP_SLOT_AERO] = &m->prof.aero_factor;
    sig[OP_SLOT_MU] = &m->prof.mu_scale;
    sig[OP_SLOT_PEDAL] = &m->prof.pedal;
    sig[OP_SLOT_CURV] = &m->prof.curvature_1pm;
    /* rearrange into [s of every slot ...][y of every slot ...] per slot: copy through a scratch */
    split = (op_real *)calloc((size_t)(2 * (r->used > 0 ? r->used : 1)), sizeof(op_real));
    if (!split) return op_fmu_fail(m, "%s: out of memory for the signals", r->path);
    for (i = 0; i < OP_N_SLOTS; ++i) {
        int32_t j, a = r->slot_at[i], n = r->slot_n[i];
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
        sig[i]->by = r->slot_by[i];
    }
    free(m->knots);
    m->knots = split;
    m->n_knots = r->used;
    return OP_OK;
}

int32_t op_fmu_load(op_fmu *m, const char *path)
{
    FILE *fp;
    op_fmu_reader r;
    int32_t i, st;
    memset(&r, 0, sizeof r);
    r.m = m;
    r.path = path;
    r.cur_slot = -1;
    for (i = 0; i < OP_N_SLOTS; ++i) r.slot_at[i] = -1;
    op_loop_init(&m->loop);
    if (!path || !(fp = fopen(path, "r"))) return op_fmu_fail(m, "cannot open the FMU's scenario %s", path);
    st = alloc_knots(&r, fp);
    if (st == OP_OK) st = read_lines(&r, fp);
    fclose(fp);
    if (st == OP_OK) st = check_complete(&r);
    if (st == OP_OK) st = split_signals(&r);
    if (st != OP_OK) return st;
    m->prof.ref.kind = m->ref_kind;
    op_fmu_reset(m);
    return OP_OK;
}
