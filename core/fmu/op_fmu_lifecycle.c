/* The model behind onepedal's FMUs (op_fmu.h, docs/fmu.md): the lifecycle every kind shares (variables,
 * start, doStep), with what differs between the kinds in their rows of the kind table (op_fmu_internal.h). */
#include "op_fmu_internal.h"

#include <math.h>
#include <stdlib.h>

/* The kind table, indexed by op_fmu_kind. The loader accepts no other kind; an instance it did not fill
 * runs as a controller, never past the table's end. */
static const op_fmu_model *const k_models[OP_FMU_N_KINDS] = {&op_fmu_model_closed_loop, &op_fmu_model_plant,
                                                             &op_fmu_model_controller};

static const op_fmu_model *model_of(const op_fmu *m)
{
    return m->kind >= 0 && m->kind < OP_FMU_N_KINDS ? k_models[m->kind] : &op_fmu_model_controller;
}

/* ---- the instance ---- */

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
        return op_fmu_fail(m, "no variable with value reference %g", (double)vr);
    }
    return OP_OK;
}

int32_t op_fmu_set(op_fmu *m, uint32_t vr, op_real v)
{
    const int32_t n_out = op_fmu_n_outputs(m->kind), n_in = op_fmu_n_inputs(m->kind);
    const int32_t ip = param_of(m, vr);
    if ((int32_t)vr > n_out && (int32_t)vr <= n_out + n_in) {
        const int32_t j = (int32_t)vr - 1 - n_out;
        m->u[j] = v;
        if (model_of(m)->input_set) model_of(m)->input_set(m, j, v);
        return OP_OK;
    }
    if (ip < 0) return op_fmu_fail(m, "value reference %g is not an input or a parameter", (double)vr);
    return op_fmu_set_param(m, ip, v);
}

/* ---- the run ---- */

int32_t op_fmu_start(op_fmu *m, op_real t0_s)
{
    int32_t st;
    if (op_fmu_check_params(m) != OP_OK) return OP_ERR_BAD_INPUT;
    if (fabs(t0_s) > 0.0) return op_fmu_fail(m, "the scenario starts at t = 0, not %g s", t0_s);
    m->time_s = 0.0;
    m->k = 0;
    m->stepped = 0;
    m->cfg.trace_every = 0;
    st = model_of(m)->start(m);
    if (st != OP_OK) return st;
    m->mode = OP_FMU_STEP;
    return OP_OK;
}

int32_t op_fmu_step(op_fmu *m, op_real t_s, op_real h_s)
{
    if (m->mode != OP_FMU_STEP) return op_fmu_fail(m, "doStep outside step mode");
    if (!(h_s > 0.0) || !isfinite(h_s)) return op_fmu_fail(m, "doStep with a step of %g s (must be > 0)", h_s);
    if (fabs(t_s - m->time_s) > 1e-9 * (1.0 + fabs(t_s)))
        return op_fmu_fail(m, "doStep at t = %g s, but the FMU is at %g s", t_s, m->time_s);
    return model_of(m)->step(m, t_s, h_s);
}
