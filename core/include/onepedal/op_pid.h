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
    X(int, mode, "mode", "-", 0, 1, 0, "speed,position", OP_NO_DEFAULT, "", "", \
      "speed loop, or the position cascade around it")   \
    X(real, Kp_ps, "controller.pid.kp", "1/s", 0.0, 100.0, 0, "", 10.0, "tools/tune_baselines.py: the one tuning procedure of the baselines (docs/model.md, baselines), on wind-gusts, hill-start-hold and the first 300 s of cycle-udds in both modes", "", \
      "PID: commanded acceleration per m/s of speed error") \
    X(real, Ki_ps2, "controller.pid.ki", "1/s^2", 0.0, 100.0, 0, "", 0.01, "tools/tune_baselines.py (the grid's least value: with the feed-forward of the resistances the integral has little left to do)", "", \
      "PID: integral gain on the speed error")     \
    X(real, Tt_s, "controller.pid.tt", "s", 0.0, 100.0, OP_OPEN_LO, "", 0.5, "assumption: back-calculation within half a second, the time the drive-away of the paper's maneuvers takes to leave the torque limit", "", \
      "PID: anti-windup time constant") \
    X(real, Kx_ps, "controller.pid.kx", "1/s", 0.0, 100.0, 0, "", 3.1623, "tools/tune_baselines.py", "mode=position", \
      "PID position cascade: speed asked per m of position error") \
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

/** Torque tolerance of "a limit held the request": far above the rounding of the inverse dynamics (1e-12 of a few
 *  thousand N m), far below any clip that matters [N m]. */
#define OP_PID_LIMIT_TOL_NM 1e-6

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
    X(real, slip_target, "controller.pid-tc.slip_target", "-", 0.0, 1.0, OP_OPEN_LO, "", 0.04, "baseline tuning: production traction control and ABS hold a slip of a few percent, below the peak of the usual tire curves (0.069 for B 25, C 1.5); 0.05 lets paper-position's wheel past the peak for 6 s (docs/model.md)", "", \
      "PID with traction control: slip above which the torque is cut") \
    X(real, Kp_slip_Nm, "controller.pid-tc.kp", "N*m", 0.0, 1e6, 0, "", 10000.0, "baseline tuning: 0.01 of slip beyond the target cuts 100 N*m", "", \
      "PID with traction control: torque cut per unit of slip beyond the target") \
    X(real, Ki_slip_Nmps, "controller.pid-tc.ki", "N*m/s", 0.0, 1e7, 0, "", 100000.0, "baseline tuning: the cut grows 1,000 N*m per 0.01 of excess slip and second; 2e4 lets the wheel spin 4.4 s on ice-step-drive, 2e5 costs tracking (docs/model.md)", "", \
      "PID with traction control: rate of the cut's integral per unit of slip beyond the target") \
    X(real, lead_s, "controller.pid-tc.lead", "s", 0.0, 1.0, 0, "", 0.067, "baseline tuning: the powertrain's lag 2 zeta / omega_n, as FCTS's controller.slip_lead", "", \
      "PID with traction control: the slip is predicted this far ahead") \
    X(real, tc_slip_rate_tau_s, "controller.slip_rate_filter", "s", 0.0, 1.0, OP_OPEN_LO, "", 0.05, "measured (docs/model.md, off the design point): below the powertrain's lag (0.067 s); smooths the steps a 10 Hz GNSS fix puts in the estimated speed (a slip step of 0.002 reads as 0.04/s), which at 0.01 s cut liftoff-ice's braking by 11 % with the car's sensors; ideal sensing is the same at 0.01-0.1 s", "", \
      "time constant of the low-pass on the slip's rate (capacity slip feedback, pid-tc)") \
    X(real, tc_v_slip_eps_mps, "tire.v_slip_eps", "m/s", 0.0, 2.0, OP_OPEN_LO, "", OP_NO_DEFAULT, "", "", \
      "slip regularisation speed (the plant's slip definition)")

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
#define OP_STAGE_PID_FIELD(type, name, key, unit, lo, hi, open, choices, def, source, when, desc) \
    {#name, key, unit, OP_FTYPE_##type, lo, hi, open, choices, desc, def, source, when, offsetof(OP_PARAMS_TYPE, pid.name)},
/** ... of a capacity row of that PID (member `pid.cap`; the traction control reads its slip filter and
 *  slip definition there). */
#define OP_STAGE_PID_CAP_FIELD(type, name, key, unit, lo, hi, open, choices, def, source, when, desc) \
    {#name, key, unit, OP_FTYPE_##type, lo, hi, open, choices, desc, def, source,                  \
     "controller.friction_limit=capacity;" when, offsetof(OP_PARAMS_TYPE, pid.cap.name)},
/** ... and of a model row of that PID (member `pid.model`). */
#define OP_STAGE_PID_MODEL_FIELD(type, name, key, unit, lo, hi, open, choices, def, source, when, desc) \
    {#name, key, unit, OP_FTYPE_##type, lo, hi, open, choices, desc, def, source, when, offsetof(OP_PARAMS_TYPE, pid.model.name)},

#ifdef __cplusplus
}
#endif
#endif
