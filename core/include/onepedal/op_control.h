/**
 * @file op_control.h
 * @brief Longitudinal controllers: FCTS speed (Eq. 29, stable sign), FCTS
 *        position (Eq. 38), FC baseline (Eqs 12 and 31 with fixed gains), and
 *        the wheel inverse dynamics (Eq. 3 solved for the torque request).
 *
 * Compiles without the plant (only op_types.h): it is the ECU part.
 * Every law has the same shape: params + state + input -> output. The laws
 * themselves are static (no integrator, no filter); the state only caches
 * sin/cos of the last grade, and it is where laws with memory keep theirs.
 */
#ifndef ONEPEDAL_OP_CONTROL_H
#define ONEPEDAL_OP_CONTROL_H

#include "op_types.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef enum { OP_MODE_SPEED = 0, OP_MODE_POSITION = 1 } op_mode;
typedef enum { OP_CTRL_FCTS = 0, OP_CTRL_FC = 1 } op_ctrl_kind;
/** Which front load sets F_max = mu_usable * F_zf inside the controller (docs/paper-notes.md 5). */
typedef enum { OP_FZ_IDEAL = 0, OP_FZ_STATIC = 1 } op_fz_source;

#define OP_CTRL_FIELDS(X)                                                      \
    X(mu_usable, "-")                                                          \
    X(r_ratio, "-")                                                            \
    X(K_mps2, "m/s^2")                                                         \
    X(K1_mps2, "m/s^2")                                                        \
    X(K2_mps2, "m/s^2")                                                        \
    X(e_scale, "m/s or m")                                                     \
    X(edot_scale_mps, "m/s")                                                   \
    X(m_kg, "kg")                                                              \
    X(r_w_m, "m")                                                              \
    X(J_w_kgm2, "kg*m^2")                                                      \
    X(f_roll, "-")                                                             \
    X(v_roll_eps_mps, "m/s")                                                   \
    X(g_mps2, "m/s^2")                                                         \
    X(lf_m, "m")                                                               \
    X(lr_m, "m")                                                               \
    X(h_cg_m, "m")

/** Controller parameters. The model values (m, r_w, ...) are the controller's
 *  own nominal model, which may differ from the plant's. */
typedef struct {
    int32_t kind;          /**< ::op_ctrl_kind */
    int32_t mode;          /**< ::op_mode */
    int32_t fz_source;     /**< ::op_fz_source */
    op_real mu_usable;     /**< usable friction for F_max (FCTS) [-] */
    op_real r_ratio;       /**< K1 = r K2 (Eq. 36), r > 1 [-] */
    op_real K_mps2;        /**< FC speed gain K of Eq. 12 [m/s^2] */
    op_real K1_mps2;       /**< FC position gain K1 of Eq. 31 [m/s^2] */
    op_real K2_mps2;       /**< FC position gain K2 of Eq. 31 [m/s^2] */
    op_real e_scale;       /**< error scale inside tanh: tanh(e/e_scale); 1 = paper [m/s or m] */
    op_real edot_scale_mps;/**< scale inside tanh(edot/edot_scale) (position) [m/s] */
    op_real m_kg;          /**< model mass [kg] */
    op_real r_w_m;         /**< model wheel radius [m] */
    op_real J_w_kgm2;      /**< model front axle inertia [kg m^2] */
    op_real f_roll;        /**< model rolling resistance coefficient [-] */
    op_real v_roll_eps_mps;/**< model rolling-resistance fade speed [m/s] */
    op_real g_mps2;        /**< gravity [m/s^2] */
    op_real lf_m, lr_m, h_cg_m; /**< model geometry, for OP_FZ_STATIC [m] */
} op_ctrl_params;

/** What the vehicle knows at a tick (today filled with the plant's true values: "ideal"). */
typedef struct {
    op_real x_m;           /**< position [m] */
    op_real v_mps;         /**< speed [m/s] */
    op_real omega_f_radps; /**< front wheel speed [rad/s] */
    op_real a_mps2;        /**< acceleration [m/s^2] */
    op_real grade_rad;     /**< road slope [rad] */
    op_real Fa_N;          /**< aero force [N] */
    op_real Fx_r_N;        /**< rear axle force [N] */
    op_real Fz_f_N;        /**< front axle load [N] */
    op_real x_ref_m, v_ref_mps, a_ref_mps2; /**< reference */
} op_ctrl_input;

typedef struct {
    op_real T_req_Nm;   /**< torque request from the inverse dynamics (before actuator limits) [N m] */
    op_real Fxf_cmd_N;  /**< front force the law asks for [N] */
    op_real Fmax_N;     /**< mu_usable * F_zf used by the law [N] */
    op_real F_N;        /**< net force F = -F_xr + F_a + m g sin(theta) + m a_ref [N] */
    op_real gain_N;     /**< m K (speed) or m K2 (position) actually used [N] */
    op_real error;      /**< e of the law: v - v_r [m/s] or x - x_r [m] */
    int32_t saturated;  /**< 1 when |F| > F_max and the law returns F_max sign(F) */
} op_ctrl_output;

/** Controller state. The laws are static; the state caches sin/cos of the last grade. */
typedef struct {
    op_real grade_rad;  /**< grade of the cached sin/cos [rad] */
    op_real sin_grade;  /**< sin(grade_rad) [-] */
    op_real cos_grade;  /**< cos(grade_rad) [-] */
} op_ctrl_state;

void op_ctrl_reset(const op_ctrl_params *p, op_ctrl_state *s);

/** One controller tick: law + inverse dynamics. */
void op_ctrl_step(const op_ctrl_params *p, op_ctrl_state *s, const op_ctrl_input *in,
                  op_ctrl_output *out);

/**
 * @brief FCTS speed law (Eq. 29 with the stable sign, docs/paper-notes.md 1).
 * F_xf = F - (F_max - |F|) tanh(e) for |F| <= F_max, F_max sign(F) beyond.
 * @param gain_N optional output m K used [N]; @param sat optional output saturation flag
 */
op_real op_fcts_speed_force(op_real F_N, op_real Fmax_N, op_real e, op_real *gain_N, int32_t *sat);

/**
 * @brief FCTS position law (Eq. 38, ratio r of Eq. 36).
 * F_xf = F - (F_max - |F|)/(r+1) (r tanh(e) + tanh(edot)) for |F| <= F_max.
 */
op_real op_fcts_position_force(op_real F_N, op_real Fmax_N, op_real r, op_real e,
                               op_real edot, op_real *gain_N, int32_t *sat);

/** FC speed law (Eq. 12, fixed gain): F - mK tanh(e). */
op_real op_fc_speed_force(op_real F_N, op_real mK_N, op_real e);

/** FC position law (Eq. 31, fixed gains): F - mK1 tanh(e) - mK2 tanh(edot). */
op_real op_fc_position_force(op_real F_N, op_real mK1_N, op_real mK2_N, op_real e, op_real edot);

/**
 * @brief Wheel inverse dynamics: front row of Eq. 3 solved for the torque.
 * T = J_w domega/dt + r_w F_xf + r_w f_roll F_zf cos(theta) s(omega_f), with the
 * wheel following the vehicle acceleration that the commanded force produces,
 * domega/dt = a_cmd / r_w.
 * @param a_cmd_mps2 vehicle acceleration expected from the commanded force [m/s^2]
 */
op_real op_inverse_torque(const op_ctrl_params *p, op_real Fxf_cmd_N, op_real Fz_f_N,
                          op_real grade_rad, op_real omega_f_radps, op_real a_cmd_mps2);

/** Same as op_inverse_torque with cos(grade) already known. */
op_real op_inverse_torque_c(const op_ctrl_params *p, op_real Fxf_cmd_N, op_real Fz_f_N,
                            op_real cos_grade, op_real omega_f_radps, op_real a_cmd_mps2);

#ifdef __cplusplus
}
#endif
#endif
