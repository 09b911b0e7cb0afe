/**
 * @file op_pid.h
 * @brief Stage `pid` (controller): the longitudinal PID of the open driving stacks and the commercial
 *        longitudinal-driver blocks, as a baseline for FCTS.
 *
 * Speed loop: e = v_ref - v, commanded acceleration a_c = a_ref + Kp e + I (feed-forward of the
 * reference acceleration), then the force m a_c plus the modelled resistances (rear rolling, aero, and
 * the slope m g sin(grade): slope compensation), the net force of Eq. 17 with a_c for a_ref, and the
 * wheel inverse dynamics (Eq. 3) for the torque. Anti-windup that recovers once the saturation ends,
 * in both directions (Astrom and Hagglund, Advanced PID Control, ISA 2006, sec. 3.5): the integral does
 * not integrate an error that pushes further into a limit that held the previous request (the
 * actuator's clip, a traction control's cut, the friction limit), and while a limit holds, back-calculation
 * bleeds off what the integral had wound up before, I += dt (excess / Tt), only towards zero: a long
 * saturation with a large error never drives the integral through zero to about -Kp e, which a small Ki
 * then takes minutes to undo. Position mode: a cascade, the speed loop tracking v_ref + Kx (x_ref - x).
 * controller.friction_limit = capacity holds the force within the capacity FCTS uses (op_ctrl_apply).
 */
#ifndef ONEPEDAL_OP_PID_H
#define ONEPEDAL_OP_PID_H

#include "op_control.h"

#ifdef __cplusplus
extern "C" {
#endif

#define OP_PID_FIELDS(X)                                                                                   \
    X(int, mode, "mode", "-", 0, 1, 0, "speed,position", "speed loop, or the position cascade around it")   \
    X(real, Kp_ps, "controller.pid_kp", "1/s", 0.0, 100.0, 0, "", "speed gain: commanded acceleration per speed error") \
    X(real, Ki_ps2, "controller.pid_ki", "1/s^2", 0.0, 100.0, 0, "", "integral gain on the speed error")     \
    X(real, Tt_s, "controller.pid_tt", "s", 0.0, 100.0, OP_OPEN_LO, "", "back-calculation time constant of the anti-windup") \
    X(real, Kx_ps, "controller.pid_kx", "1/s", 0.0, 100.0, 0, "", "position gain of the cascade: speed per position error") \
    OP_CTRL_FRICTION_LIMIT_FIELD(X)

typedef struct {
    op_ctrl_model model;
    OP_PID_FIELDS(OP_STAGE_MEMBER)
    op_ctrl_capacity cap; /**< the friction limit's capacity (::OP_CTRL_CAPACITY_FIELDS) */
} op_pid_params;

typedef struct {
    op_grade_cache grade;
    op_real I_mps2;     /**< the integral term [m/s^2] */
    op_real T_prev_Nm;  /**< the request the PID sent last, before any limit downstream (the anti-windup) [N m] */
    op_real F_cut_N;    /**< what the friction limit took off the last request's force (>0: drive held) [N] */
    op_ctrl_capacity_state cap; /**< the friction limit's slip feedback memory */
} op_pid_state;

extern const op_stage op_pid_stage;

void op_pid_reset(const op_pid_params *p, op_pid_state *s);
void op_pid_step(const op_pid_params *p, op_pid_state *s, const op_ctrl_input *in, op_ctrl_output *out);

/**
 * Stage `pid-tc`: the same PID with a traction control on the driven axle, as production traction
 * control and ABS do: when |slip_f| passes slip_target (below the tire's peak; no friction value) on the
 * side the torque drives it, a PI on the slip excess sets a torque limit, and the torque is the request
 * held within it, never past zero (a production traction control's torque intervention). In incremental
 * form: L -= Ki_s (s_p - target) dt + Kp_s (x - x_prev), x = max(0, s_p - target), L kept in [0, |T|]:
 * it never winds up above the request (once the slip grows again it cuts from the torque asked, not from
 * a limit that drifted up) and rises back at Ki_s times the slip's margin below the target.
 * s_p = |slip| + lead max(0, d|slip|/dt) is the slip predicted over the powertrain's lag (production
 * traction control reads the wheel's acceleration too). The PID's anti-windup sees the limit (its
 * integrator does not wind up against the traction control).
 */
#define OP_PID_TC_FIELDS(X)                                                                                \
    X(real, slip_target, "controller.tc_slip_target", "-", 0.0, 1.0, OP_OPEN_LO, "", "slip above which the traction control cuts the torque") \
    X(real, Kp_slip_Nm, "controller.tc_kp", "N*m", 0.0, 1e6, 0, "", "torque limit cut at once per unit of slip beyond the target") \
    X(real, Ki_slip_Nmps, "controller.tc_ki", "N*m/s", 0.0, 1e7, 0, "", "rate of the torque limit's fall per unit of slip beyond the target (its rise below it)") \
    X(real, lead_s, "controller.tc_lead", "s", 0.0, 1.0, 0, "", "the slip is predicted this far ahead (the powertrain's lag)") \
    X(real, tc_slip_rate_tau_s, "controller.slip_rate_filter", "s", 0.0, 1.0, OP_OPEN_LO, "", "time constant of the low-pass on the slip's rate") \
    X(real, tc_v_slip_eps_mps, "tire.v_slip_eps", "m/s", 0.0, 2.0, OP_OPEN_LO, "", "slip regularisation speed (the plant's slip definition)")

typedef struct {
    op_pid_params pid; /**< the PID's rows */
    OP_PID_TC_FIELDS(OP_STAGE_MEMBER)
} op_pid_tc_params;

typedef struct {
    op_pid_state pid;
    op_real T_lim_Nm; /**< the traction control's torque limit, a magnitude in [0, |request|] (inf before the first tick) [N m] */
    op_real excess_prev; /**< the slip excess beyond the target at the last tick, >= 0 (the P part's increment) */
    op_real slip_prev;/**< |slip| at the last tick (NaN before the first) */
    op_real slip_rate;/**< d|slip|/dt, low-passed at slip_rate_tau_s [1/s] */
} op_pid_tc_state;

extern const op_stage op_pid_tc_stage;

/** ::op_field initializer of a PID row inside another controller's params (member `pid`). */
#define OP_STAGE_PID_FIELD(type, name, key, unit, lo, hi, open, choices, desc) \
    {#name, key, unit, OP_FTYPE_##type, lo, hi, open, choices, desc, offsetof(OP_PARAMS_TYPE, pid.name)},
/** ... of a capacity row of that PID (member `pid.cap`; the traction control reads its slip filter and
 *  slip definition there). */
#define OP_STAGE_PID_CAP_FIELD(type, name, key, unit, lo, hi, open, choices, desc) \
    {#name, key, unit, OP_FTYPE_##type, lo, hi, open, choices, desc, offsetof(OP_PARAMS_TYPE, pid.cap.name)},
/** ... and of a model row of that PID (member `pid.model`). */
#define OP_STAGE_PID_MODEL_FIELD(type, name, key, unit, lo, hi, open, choices, desc) \
    {#name, key, unit, OP_FTYPE_##type, lo, hi, open, choices, desc, offsetof(OP_PARAMS_TYPE, pid.model.name)},

#ifdef __cplusplus
}
#endif
#endif
