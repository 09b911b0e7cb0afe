/* The plant FMU (op_fmu_internal.h): the core's op_plant_run, its torque request and brakes held over
 * each communication step (any step: the powertrain's exact table is rebuilt for a new one). */
#include "op_fmu_internal.h"

#include <math.h>

static void plant_outputs(op_fmu *m)
{
    const op_plant_run *pr = &m->plant;
    op_truth tr;
    op_real row[OP_N_TRACE];
    int32_t i;
    op_trace_row_plant(row, m->time_s, pr);
    for (i = 0; i < OP_FMU_N_PLANT_TRACE; ++i) m->y[i] = row[op_fmu_plant_cols[i]];
    op_plant_run_truth(pr, m->time_s, &tr);
    m->y[OP_FMU_N_PLANT_TRACE + OP_FMU_PX_T_hub] = tr.T_hub_Nm;
    m->y[OP_FMU_N_PLANT_TRACE + OP_FMU_PX_Fx_r_free] = tr.Fx_r_N;
}

static void plant_status(op_fmu *m, int32_t st) { m->y[OP_FMU_N_PLANT_TRACE + OP_FMU_PX_status] = (op_real)st; }

/* The plant's environment at the current time: the scenario's signals, or the inputs. */
static void plant_env(op_fmu *m)
{
    op_plant_run *pr = &m->plant;
    if (m->env_from_inputs) {
        op_plant_run_set_env(pr, m->u[OP_FMU_PI_env_grade], m->u[OP_FMU_PI_env_wind], m->u[OP_FMU_PI_env_aero_factor],
                             m->u[OP_FMU_PI_env_mu_scale], m->u[OP_FMU_PI_env_curvature]);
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
        const op_real kap = p->curvature_1pm.n == 0 ? 0.0
                            : p->curvature_1pm.by == OP_BY_POSITION ? op_signal_eval(&p->curvature_1pm, &m->cur.curv, x, 0)
                                                                   : op_signal_eval(&p->curvature_1pm, &m->cur.curv, t, last);
        op_plant_run_set_env(pr, v[0] + p->grade_offset_rad, v[1], v[2], v[3], kap);
    }
}

static int32_t plant_start(op_fmu *m)
{
    int32_t st;
    op_plant_run_begin(&m->plant, &m->vp, &m->pt, &m->cfg, m->x0);
    op_cursor_reset(&m->cur.grade);
    op_cursor_reset(&m->cur.wind);
    op_cursor_reset(&m->cur.aero);
    op_cursor_reset(&m->cur.mu);
    op_cursor_reset(&m->cur.curv);
    plant_env(m);
    st = op_plant_run_eval(&m->plant);
    plant_outputs(m);
    plant_status(m, st);
    if (st != OP_OK) return op_fmu_fail(m, "t = 0: %s", op_fmu_status_text(st));
    return OP_OK;
}

/* The inputs of the step: finite, brakes >= 0; with the road from the inputs, the point re-evaluated
 * where they changed since it was. */
static int32_t plant_take_inputs(op_fmu *m, op_real t_s)
{
    op_plant_run *pr = &m->plant;
    const op_real *u = m->u;
    if (m->env_from_inputs) {
        const op_env before = pr->env;
        plant_env(m);
        if (before.grade_rad != pr->env.grade_rad || before.v_wind_mps != pr->env.v_wind_mps ||
            before.aero_factor != pr->env.aero_factor || before.mu_scale != pr->env.mu_scale ||
            before.kappa_1pm != pr->env.kappa_1pm)
            (void)op_plant_run_eval(pr); /* the inputs of this point changed since it was evaluated */
    }
    if (!isfinite(u[OP_FMU_PI_torque_request]) || !isfinite(u[OP_FMU_PI_torque_request2]) ||
        !isfinite(u[OP_FMU_PI_brake_f]) || !isfinite(u[OP_FMU_PI_brake_r]) ||
        u[OP_FMU_PI_brake_f] < 0.0 || u[OP_FMU_PI_brake_r] < 0.0)
        return op_fmu_fail(m, "t = %g s: torque_request, torque_request2 must be finite and brake_f, brake_r finite and >= 0", t_s);
    return OP_OK;
}

static int32_t plant_step(op_fmu *m, op_real t_s, op_real h_s)
{
    op_plant_run *pr = &m->plant;
    const op_real *u = m->u;
    const op_real dt = m->cfg.dt_s;
    op_real Pb, Pa;
    int32_t st;
    if (plant_take_inputs(m, t_s) != OP_OK) return OP_ERR_BAD_INPUT;
    if (!m->stepped && m->cfg.torque_steady_init)
        op_plant_run_start_torque(pr, u[OP_FMU_PI_torque_request], u[OP_FMU_PI_torque_request2]);
    if (fabs(h_s - pr->dt_s) > 1e-12 * h_s) {
        /* another communication step: the exact powertrain table for it (any step is integrated) */
        op_plant_init(&pr->pm, &m->vp, &m->pt, h_s / (op_real)pr->substeps);
        pr->dt_s = h_s;
    }
    op_plant_run_hold(pr, u[OP_FMU_PI_torque_request], u[OP_FMU_PI_torque_request2], u[OP_FMU_PI_brake_f],
                      u[OP_FMU_PI_brake_r], &Pb, &Pa);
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
        return op_fmu_fail(m, "%s: the plant stopped at t = %g s", op_fmu_status_text(st), m->time_s);
    }
    return OP_OK;
}

/* sim.torque_steady_init: before the first step the powertrain starts at the request */
static void plant_input_set(op_fmu *m, int32_t j, op_real v)
{
    if ((j == OP_FMU_PI_torque_request || j == OP_FMU_PI_torque_request2) && m->mode == OP_FMU_STEP && !m->stepped &&
        m->cfg.torque_steady_init && isfinite(v)) {
        const op_real T = j == OP_FMU_PI_torque_request ? v : m->u[OP_FMU_PI_torque_request];
        const op_real T2 = j == OP_FMU_PI_torque_request2 ? v : m->u[OP_FMU_PI_torque_request2];
        op_plant_run_start_torque(&m->plant, isfinite(T) ? T : 0.0, isfinite(T2) ? T2 : 0.0);
        plant_outputs(m);
    }
}

const op_fmu_model op_fmu_model_plant = {plant_start, plant_step, plant_input_set};
