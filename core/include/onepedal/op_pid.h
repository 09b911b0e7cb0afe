/**
 * @file op_pid.h
 * @brief Stage `pid` (controller): the longitudinal PID of the open driving stacks and the commercial
 *        longitudinal-driver blocks, as a baseline for FCTS.
 *
 * Speed loop: e = v_ref - v, commanded acceleration a_c = a_ref + Kp e + I (feed-forward of the
 * reference acceleration), then the force m a_c plus the modelled resistances (rear rolling, aero, and
 * the slope m g sin(grade): slope compensation), the net force of Eq. 17 with a_c for a_ref, and the
 * wheel inverse dynamics (Eq. 3) for the torque. Anti-windup by back-calculation from the torque the
 * actuator applied: I += dt (Ki e + (T_applied - T_prev) / (m r_w Tt)), so the integrator stops
 * winding while the limits hold. Position mode: a cascade, the speed loop tracking
 * v_ref + Kx (x_ref - x). No friction bound: F_max is NaN; it passes a driver's demand unchanged.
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
    X(real, Kx_ps, "controller.pid_kx", "1/s", 0.0, 100.0, 0, "", "position gain of the cascade: speed per position error")

typedef struct {
    op_ctrl_model model;
    OP_PID_FIELDS(OP_STAGE_MEMBER)
} op_pid_params;

typedef struct {
    op_grade_cache grade;
    op_real I_mps2;     /**< the integral term [m/s^2] */
    op_real T_prev_Nm;  /**< the last request (back-calculation) */
} op_pid_state;

extern const op_stage op_pid_stage;

void op_pid_reset(const op_pid_params *p, op_pid_state *s);
void op_pid_step(const op_pid_params *p, op_pid_state *s, const op_ctrl_input *in, op_ctrl_output *out);

/**
 * Stage `pid-tc`: the same PID with a traction control on the driven axle, as production traction
 * control and ABS do: when |slip_f| passes slip_target (below the tire's peak; no friction value) on the
 * side the torque drives it, a PI on the slip excess cuts the torque, never past zero:
 * cut = Kp_s max(0, s_p - target) + I_s, I_s += Ki_s (s_p - target) dt, kept >= 0 (it bleeds off at
 * the same gain below the target), s_p = |slip| + lead max(0, d|slip|/dt) the slip predicted over the
 * powertrain's lag (production traction control reads the wheel's acceleration too). The PID's back-calculation sees the cut as a limit (its integrator
 * does not wind up against the traction control).
 */
#define OP_PID_TC_FIELDS(X)                                                                                \
    X(real, slip_target, "controller.tc_slip_target", "-", 0.0, 1.0, OP_OPEN_LO, "", "slip above which the traction control cuts the torque") \
    X(real, Kp_slip_Nm, "controller.tc_kp", "N*m", 0.0, 1e6, 0, "", "torque cut per unit of slip beyond the target") \
    X(real, Ki_slip_Nmps, "controller.tc_ki", "N*m/s", 0.0, 1e7, 0, "", "rate of the cut's integral per unit of slip beyond the target") \
    X(real, lead_s, "controller.tc_lead", "s", 0.0, 1.0, 0, "", "the slip is predicted this far ahead (the powertrain's lag)") \
    X(real, slip_rate_tau_s, "controller.slip_rate_filter", "s", 0.0, 1.0, OP_OPEN_LO, "", "time constant of the low-pass on the slip's rate") \
    X(real, v_slip_eps_mps, "tire.v_slip_eps", "m/s", 0.0, 2.0, OP_OPEN_LO, "", "slip regularisation speed (the plant's slip definition)")

typedef struct {
    op_pid_params pid; /**< the PID's rows */
    OP_PID_TC_FIELDS(OP_STAGE_MEMBER)
} op_pid_tc_params;

typedef struct {
    op_pid_state pid;
    op_real I_cut_Nm; /**< the cut's integral (>= 0) */
    op_real slip_prev;/**< |slip| at the last tick (NaN before the first) */
    op_real slip_rate;/**< d|slip|/dt, low-passed at slip_rate_tau_s [1/s] */
} op_pid_tc_state;

extern const op_stage op_pid_tc_stage;

/** ::op_field initializer of a PID row inside another controller's params (member `pid`). */
#define OP_STAGE_PID_FIELD(type, name, key, unit, lo, hi, open, choices, desc) \
    {#name, key, unit, OP_FTYPE_##type, lo, hi, open, choices, desc, offsetof(OP_PARAMS_TYPE, pid.name)},
/** ... and of a model row of that PID (member `pid.model`). */
#define OP_STAGE_PID_MODEL_FIELD(type, name, key, unit, lo, hi, open, choices, desc) \
    {#name, key, unit, OP_FTYPE_##type, lo, hi, open, choices, desc, offsetof(OP_PARAMS_TYPE, pid.model.name)},

#ifdef __cplusplus
}
#endif
#endif
