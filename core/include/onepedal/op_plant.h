/**
 * @file op_plant.h
 * @brief 3-DOF longitudinal EV (Eqs 1-6, 9) with powertrain lag (Eq. 10).
 *
 * State y = [x, v, omega_f, omega_r, T, dT/dt]. The algebraic loop of Eqs 1/4/5
 * (F_z depends on dv/dt, which depends on F_x = mu F_z) is solved in closed form:
 * F_z is affine in dv/dt, so
 *   dv/dt = (mu_f A_f + mu_r A_r - m g sin(theta) - F_a) / (m + (mu_f - mu_r) m h / L)
 * with A_f, A_r the load of each axle without the acceleration term (docs/paper-notes.md 2).
 */
#ifndef ONEPEDAL_OP_PLANT_H
#define ONEPEDAL_OP_PLANT_H

#include "op_tire.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Number of plant states. */
#define OP_NX 8
/** The states: position, speed, the axles' wheel speeds, the powertrain's torque and its rate (Eq. 10), and the
 *  torque and rate of the second motor of an all-wheel-drive car (on the rear axle; 0 on a car with one motor). */
enum { OP_X = 0, OP_V = 1, OP_WF = 2, OP_WR = 3, OP_T = 4, OP_DT = 5, OP_T2 = 6, OP_DT2 = 7 };

/** X-macro of the vehicle parameter fields (name, unit): one list, used by the
 *  bindings and the FMU table. */
#define OP_VEHICLE_FIELDS(X)                                                   \
    X(m_kg, "kg")                                                              \
    X(lf_m, "m")                                                               \
    X(lr_m, "m")                                                               \
    X(h_cg_m, "m")                                                             \
    X(h_a_m, "m")                                                              \
    X(cd, "-")                                                                 \
    X(area_m2, "m^2")                                                          \
    X(rho_kgpm3, "kg/m^3")                                                     \
    X(g_mps2, "m/s^2")                                                         \
    X(r_w_m, "m")                                                              \
    X(J_w_kgm2, "kg*m^2")                                                      \
    X(f_roll, "-")                                                             \
    X(v_roll_eps_mps, "m/s")                                                   \
    X(v_slip_eps_mps, "m/s")                                                   \
    X(v_brake_eps_mps, "m/s")                                                  \
    X(B_f, "-")                                                                \
    X(C_f, "-")                                                                \
    X(D_f, "-")                                                                \
    X(B_r, "-")                                                                \
    X(C_r, "-")                                                                \
    X(D_r, "-")

/** Vehicle parameters (Table 1 unless stated). */
typedef struct {
    op_real m_kg;          /**< vehicle mass [kg] */
    op_real lf_m;          /**< CG to front axle [m] */
    op_real lr_m;          /**< CG to rear axle [m] */
    op_real h_cg_m;        /**< CG height [m] */
    op_real h_a_m;         /**< height of the aero force [m] */
    op_real cd;            /**< drag coefficient [-] */
    op_real area_m2;       /**< frontal area [m^2] */
    op_real rho_kgpm3;     /**< air density [kg/m^3] */
    op_real g_mps2;        /**< gravity [m/s^2] */
    op_real r_w_m;         /**< effective wheel radius [m] */
    op_real J_w_kgm2;      /**< rotational inertia of one axle (both wheels) [kg m^2] */
    op_real f_roll;        /**< rolling resistance coefficient [-] */
    op_real v_roll_eps_mps;/**< speed over which rolling resistance fades to 0 through standstill [m/s] (docs/paper-notes.md 4) */
    op_real v_slip_eps_mps;/**< slip regularisation speed [m/s] (docs/paper-notes.md 3) */
    op_real v_brake_eps_mps;/**< rim speed over which a friction brake's torque reaches its full value through
                                 standstill (Coulomb friction regularised, docs/model.md "Friction brakes") [m/s] */
    op_real B_f, C_f, D_f; /**< front Magic Formula */
    op_real B_r, C_r, D_r; /**< rear Magic Formula */
} op_vehicle_params;

/** Powertrain lag (Eq. 10). Its torque limits belong to the actuator stage
 *  (`torque-limit`, op_actuator.h), which shapes the request the lag follows. */
#define OP_POWERTRAIN_FIELDS(X)                                                \
    X(omega_n_radps, "rad/s")                                                  \
    X(zeta, "-")                                                               \
    X(layout, "-")

/* The driven axles: OP_LAYOUT_FWD, _RWD, _AWD (op_types.h: the stages read the layout too). */

typedef struct {
    op_real omega_n_radps; /**< natural frequency of Eq. 10 [rad/s] */
    op_real zeta;          /**< damping ratio of Eq. 10 [-] */
    op_real layout;        /**< the driven axles: OP_LAYOUT_FWD (0, the paper's), OP_LAYOUT_RWD (1; the other axle
                                rolls free but for its friction brake) or OP_LAYOUT_AWD (2, a motor on each) [-] */
} op_powertrain_params;

/** Environment held over one controller tick. */
typedef struct {
    op_real grade_rad;   /**< road slope theta, positive uphill [rad] */
    op_real v_wind_mps;  /**< wind speed, positive = head wind (Eq. 2) [m/s] */
    op_real aero_factor; /**< multiplier on the aero force (docs/paper-notes.md 6) [-] */
    op_real mu_scale;    /**< road friction scale applied to D of both axles [-] */
    op_real sin_grade;   /**< sin(grade_rad), cached by op_env_update [-] */
    op_real cos_grade;   /**< cos(grade_rad), cached by op_env_update [-] */
    op_real T_brake_f_Nm;/**< friction brake torque on the front axle, held over the tick (>= 0: it opposes the
                              wheel's rotation, smoothly through standstill; 0 without brakes) [N m] */
    op_real T_brake_r_Nm;/**< the same on the rear axle [N m] */
    op_real T_req2_Nm;   /**< the rear motor's torque request of an all-wheel-drive car, held over the tick like the
                              brakes (the first motor's is op_plant_deriv's T_req); 0 with one motor [N m] */
    op_real kappa_1pm;   /**< curvature of the path the car follows, held over the tick (its sign: the side; 0 on a
                              straight road, where the plant is the paper's) [1/m] */
} op_env;

/** Refresh the cached sin/cos of the grade after grade_rad changed. */
void op_env_update(op_env *env);


/** Everything the plant computes besides the derivative (for sensors and trace). */
typedef struct {
    op_real a_mps2;      /**< dv/dt [m/s^2] */
    op_real Fx_f_N, Fx_r_N, Fz_f_N, Fz_r_N; /**< axle forces [N] */
    op_real mu_f, mu_r;  /**< friction coefficients [-] */
    op_real slip_f, slip_r; /**< slips [-] */
    op_real Fa_N;        /**< aero force (positive = resisting forward motion) [N] */
    op_real Froll_f_Nm, Froll_r_Nm; /**< rolling resistance torques [N m] */
    op_real Fbrk_f_Nm, Fbrk_r_Nm;   /**< friction brake torques acting (opposing rotation, sign of omega) [N m] */
    op_real Fy_f_N, Fy_r_N;         /**< lateral axle forces the path asks (steady single-track model) [N] */
} op_plant_out;

/** Largest number of step halvings inside one substep (h_min = h / 2^this). */
#define OP_MAX_HALVINGS 10
/** Bound on the rejected step attempts of one tick (keeps every loop bounded). */
#define OP_MAX_STEP_ITER 20000

/** Plant model: parameters plus constants derived once by op_plant_init
 *  (inverses and products, so the right-hand side has no divisions by
 *  parameters). */
typedef struct {
    op_vehicle_params vp;
    op_powertrain_params pt;
    op_real inv_L;      /**< 1/(lf + lr) [1/m] */
    op_real c_lt;       /**< m h_cg / L: load transfer per unit dv/dt [kg] */
    op_real ka;         /**< 0.5 rho Cd A [kg/m] */
    op_real inv_J;      /**< 1/J_w [1/(kg m^2)] */
    op_real inv_vroll;  /**< 1/v_roll_eps [s/m] */
    op_real inv_vbrake; /**< 1/v_brake_eps [s/m] */
    op_real mg;         /**< m g [N] */
    op_real mhg;        /**< (m h_cg) g [N m] (the products in the order Eqs 4-5 are written: bit-identical) */
    op_real mglr;       /**< (m g) lr [N m] */
    op_real mglf;       /**< (m g) lf [N m] */
    op_real wn2;        /**< omega_n^2 [1/s^2] */
    op_real two_zw;     /**< 2 zeta omega_n [1/s] */
    op_real drive_f;    /**< 1 where the powertrain drives the front axle, else 0 [-] */
    op_real drive_r;    /**< 1 where it drives the rear axle, else 0 [-] */
    op_real drive2;     /**< 1 where a second motor drives the rear axle (all-wheel drive), else 0 [-] */
    op_real h_base;     /**< base step the powertrain table was built for [s] (0: none) */
    /** Exact zero-order-hold discretisation of Eq. 10 for steps h_base/2^k:
     *  [T, dT](t+h) = Phi [T, dT](t) + Gam T_req; row-major Phi (4) then Gam (2). */
    op_real pt_exact[OP_MAX_HALVINGS + 1][6];
    op_real h_lvl[OP_MAX_HALVINGS + 1]; /**< h_base/2^k [s] */
} op_plant_model;

/** Build the model and its derived constants (call again after changing a parameter).
 *  @param h_base_s base integration step (tick / substeps) for the exact powertrain
 *                  table, or 0 when op_plant_step will not be used [s] */
void op_plant_init(op_plant_model *pm, const op_vehicle_params *vp, const op_powertrain_params *pt,
                   op_real h_base_s);

/**
 * @brief Right-hand side of the plant, optionally its Jacobian.
 * @param pm    plant model (op_plant_init)
 * @param env   environment of this tick
 * @param y     state [x, v, omega_f, omega_r, T, dT, T2, dT2]
 * @param T_req the powertrain's torque request held over the tick (already limited; an all-wheel-drive car's rear
 *              motor's is env->T_req2_Nm) [N m]
 * @param dy    output derivative
 * @param out   optional output of forces (may be NULL)
 * @param jac   optional 3x3 Jacobian of (v, omega_f, omega_r) rates with
 *              respect to (v, omega_f, omega_r), row-major (may be NULL);
 *              the other entries of the full Jacobian are constant.
 */
void op_plant_deriv(const op_plant_model *pm, const op_env *env, const op_real y[OP_NX], op_real T_req,
                    op_real dy[OP_NX], op_plant_out *out, op_real jac[9]);

/**
 * @brief Advance the plant over one controller tick with zero-order-held input.
 *
 * L-stable two-stage Rosenbrock method ROS2 (Verwer et al. 1999, gamma = 1 + 1/sqrt 2),
 * second order for any Jacobian approximation, with the analytic Jacobian of the
 * wheel/vehicle block and the exact constant Jacobian of the powertrain block.
 * L-stability makes small deviations of the stiff slip mode (time constant
 * J v /(r^2 dFx/dsigma), below 1 ms near standstill) collapse onto their
 * quasi-static value at the 10 ms controller step. Large slip deviations are
 * nonlinear (the Magic Formula bends over beyond its peak), and one linearly
 * implicit step can follow the wrong linearisation: with tol > 0 (the default
 * of every run) a step is halved while its embedded error estimate exceeds tol,
 * which resolves them; tol <= 0 gives fixed steps, for order studies only.
 * @note The number of rejected attempts per tick is bounded by OP_MAX_STEP_ITER;
 * past it every step is accepted, so a tick is always covered in bounded time.
 *
 * @param h_s      tick length [s]
 * @param substeps number of equal base steps inside the tick (>= 1)
 * @param tol      error tolerance on body and rim speeds, weighted by 1 + |speed| [m/s]; <= 0: fixed steps
 * @param f0       optional derivative at y already computed with the same T_req
 *                 and env (saves one evaluation), or NULL
 * @param jac0     optional Jacobian at y matching f0, or NULL (both or neither)
 * @return number of accepted steps
 */
int32_t op_plant_step(const op_plant_model *pm, const op_env *env, op_real T_req, op_real h_s,
                      int32_t substeps, op_real tol, op_real y[OP_NX], const op_real f0[OP_NX],
                      const op_real jac0[9]);

/**
 * @brief op_plant_step with a Jacobian that may come from an earlier state.
 *
 * ROS2 is a W-method: second order for any matrix W, so a Jacobian of a nearby
 * state (the previous ticks) keeps the order; when a step is rejected with a
 * reused Jacobian, the Jacobian is refreshed at the current state before the
 * step is halved.
 * @param jac0_current 1 when jac0 was evaluated at y, 0 when it was reused
 */
int32_t op_plant_step_w(const op_plant_model *pm, const op_env *env, op_real T_req, op_real h_s,
                        int32_t substeps, op_real tol, op_real y[OP_NX], const op_real f0[OP_NX],
                        const op_real jac0[9], int32_t jac0_current);

/** Aero force of Eq. 2 with sign: 0.5 rho Cd A k (v + v_wind)|v + v_wind| [N]. */
op_real op_aero_force(const op_vehicle_params *vp, const op_env *env, op_real v_mps);

/** A tire's combined friction use sqrt(F_x^2 + F_y^2) / F_z; |mu| itself where F_y = 0 (a straight road: the
 *  longitudinal usage exactly) [-]. */
op_real op_combined_mu(op_real mu, op_real Fx_N, op_real Fy_N, op_real Fz_N);

/** Smooth sign u/sqrt(1+u^2) used for rolling resistance through zero speed. */
op_real op_smooth_sign(op_real u, op_real *du);

/** Static axle loads with grade and aero but no acceleration (Eqs 4-5 at dv/dt = 0) [N]. */
void op_static_loads(const op_vehicle_params *vp, op_real grade_rad, op_real Fa_N,
                     op_real *Fz_f_N, op_real *Fz_r_N);

#ifdef __cplusplus
}
#endif
#endif
