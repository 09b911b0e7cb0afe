/* The controller FMU (op_fmu_internal.h): the loop's stages, one tick per communication step, from the
 * plant's outputs at t to the command held over [t, t + dt). */
#include "op_fmu_internal.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

static void ctrl_outputs(op_fmu *m, op_real T_req, int32_t limited)
{
    op_real row[OP_N_TRACE];
    int32_t i;
    op_trace_row_loop(row, &m->io, T_req, limited);
    for (i = 0; i < OP_FMU_N_CTRL_OUT; ++i) m->y[i] = row[op_fmu_ctrl_cols[i]];
}

static int32_t ctrl_start(op_fmu *m)
{
    op_loop_reset(&m->loop);
    op_ref_reset(&m->prof.ref, &m->rs);
    op_cursor_reset(&m->cur.pedal);
    m->T_applied_Nm = 0.0;
    memset(&m->io, 0, sizeof m->io); /* no brake applied before the first step */
    /* no command before the first step: doStep(t, h) computes the one held over [t, t + h) */
    return OP_OK;
}

/* What the sensor stage looks at: the plant's true outputs, from the inputs at tick k. */
static void ctrl_truth(const op_fmu *m, int32_t k, op_truth *tr)
{
    const op_real *u = m->u;
    tr->t_s = (op_real)k * m->cfg.dt_s;
    tr->x_m = u[OP_FMU_CI_x];
    tr->v_mps = u[OP_FMU_CI_v];
    /* the inputs are the car's axles; the loop's axle frame names the driven one 'f' (the plant's T_hub and
     * Fx_r_free are the frame's already) */
    const int32_t rear = op_loop_driven_rear(&m->loop);
    tr->omega_f_radps = rear ? u[OP_FMU_CI_omega_r] : u[OP_FMU_CI_omega_f];
    tr->omega_r_radps = rear ? u[OP_FMU_CI_omega_f] : u[OP_FMU_CI_omega_r];
    tr->a_mps2 = u[OP_FMU_CI_a];
    tr->T_hub_Nm = u[OP_FMU_CI_T_hub];
    tr->grade_rad = u[OP_FMU_CI_grade];
    tr->Fa_N = u[OP_FMU_CI_Fa];
    tr->Fx_r_N = u[OP_FMU_CI_Fx_r_free];
    tr->Fz_f_N = rear ? u[OP_FMU_CI_Fz_r] : u[OP_FMU_CI_Fz_f];
    tr->mu_peak = u[OP_FMU_CI_mu_road];
    tr->T_brake_r_Nm = m->io.ao.T_brake_r_Nm; /* the brakes this controller applies (its own output) */
    /* the 'r' hub: the rear motor's torque with a motor on each axle, less the brake (rolling forward) */
    tr->T_hub_r_Nm = (op_loop_drive_both(&m->loop) ? u[OP_FMU_CI_torque2] : 0.0) - fabs(m->io.ao.T_brake_r_Nm);
    tr->Fz_r_N = rear ? u[OP_FMU_CI_Fz_f] : u[OP_FMU_CI_Fz_r];
    tr->kappa_1pm = u[OP_FMU_CI_kappa];
    {
        /* the plant's lateral forces: its steady single-track model (op_plant.h) at the inputs' v and kappa */
        const op_vehicle_params *vp = &m->vp;
        const op_real may = vp->m_kg * tr->v_mps * tr->v_mps * tr->kappa_1pm, inv_L = 1.0 / (vp->lf_m + vp->lr_m);
        const op_real Fyf = tr->kappa_1pm != 0.0 ? may * vp->lr_m * inv_L : 0.0;
        const op_real Fyr = tr->kappa_1pm != 0.0 ? may * vp->lf_m * inv_L : 0.0;
        tr->Fy_f_N = rear ? Fyr : Fyf;
        tr->Fy_r_N = rear ? Fyf : Fyr;
    }
    tr->mu_hat = NAN;
    tr->mu_conf = NAN;
}

/* The driver's input at tick k: the reference from the inputs, or the scenario's own. */
static int32_t ctrl_reference(op_fmu *m, int32_t k, op_real t_s, op_driver_input *di)
{
    const op_real *u = m->u;
    const op_real dt = m->cfg.dt_s;
    const int32_t last = k == m->cfg.n_steps;
    if (m->ref_from_inputs) {
        di->x_ref_m = u[OP_FMU_CI_ref_x];
        di->v_ref_mps = u[OP_FMU_CI_ref_v];
        di->a_ref_mps2 = u[OP_FMU_CI_ref_a];
        di->pedal = m->prof.pedal.n > 0 ? u[OP_FMU_CI_ref_pedal] : NAN; /* no pedal: NaN, as a run without one */
        di->ref = 0;
        di->curv = 0; /* the road ahead is the scenario's: not read with the reference from the inputs */
    } else {
        if (k > m->cfg.n_steps)
            return op_fmu_fail(m, "the scenario's reference ends at t = %g s (sim.t_end)", (op_real)m->cfg.n_steps * dt);
        op_ref_eval(&m->prof.ref, &m->rs, t_s, (op_real)(k + 1) * dt, last, k + 1 == m->cfg.n_steps, &di->x_ref_m,
                    &di->v_ref_mps, &di->a_ref_mps2);
        di->pedal = m->prof.pedal.n > 0 ? op_signal_eval(&m->prof.pedal, &m->cur.pedal, t_s, last) : NAN;
        di->ref = &m->prof.ref;
        di->curv = m->prof.curvature_1pm.n > 0 ? &m->prof.curvature_1pm : 0;
    }
    di->dt_s = dt;
    return OP_OK;
}

/* One tick, from the inputs at t, held over [t, t + dt). */
static int32_t ctrl_step(op_fmu *m, op_real t_s, op_real h_s)
{
    const op_real *u = m->u;
    const op_real dt = m->cfg.dt_s;
    const int32_t k = m->k;
    op_truth tr;
    op_driver_input di;
    op_real T_req;
    int32_t limited;
    (void)t_s;
    if (fabs(h_s - dt) > 1e-9 * dt)
        return op_fmu_fail(m, "the controller's communication step is its sample time %g s, not %g s", dt, h_s);
    ctrl_truth(m, k, &tr);
    if (ctrl_reference(m, k, tr.t_s, &di) != OP_OK) return OP_ERR_BAD_INPUT;
    op_loop_tick(&m->loop, &tr, u[OP_FMU_CI_torque], u[OP_FMU_CI_torque2], &di, m->T_applied_Nm, &m->io);
    T_req = m->io.ao.T_Nm;
    if (k == 0 && m->cfg.torque_steady_init) op_loop_restart_actuator(&m->loop, &m->io, T_req, m->io.ao.T2_Nm);
    limited = op_loop_limited(&m->io, u[OP_FMU_CI_mu_road], tr.Fz_f_N); /* the driven axle's load */
    m->T_applied_Nm = T_req;
    ctrl_outputs(m, T_req, limited);
    m->k = k + 1;
    m->time_s = (op_real)m->k * dt;
    return OP_OK;
}

const op_fmu_model op_fmu_model_controller = {ctrl_start, ctrl_step, NULL};
