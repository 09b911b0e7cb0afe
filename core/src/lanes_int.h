/* The interface between the core's lane kernels (internal to core/src): the plant in lanes (lanes.c) and the runs
 * side by side with their loops in lanes (lanes_loop.c). */
#ifndef ONEPEDAL_LANES_INT_H
#define ONEPEDAL_LANES_INT_H

#include "lanes_v.h"

#if OP_HAVE_AVX2_KERNEL
/* The lane constants of a plant and its environment for the tick (each an array over the lanes). */
typedef struct {
    double m[NL], r[NL], inv_J[NL], inv_L[NL], c_lt[NL], sth[NL], cth[NL], veps[NL];
    double Bf[NL], Df[NL], Br[NL], Dr[NL], mus[NL], wind[NL], ka[NL], h_a[NL], mhg[NL], mglr[NL], mglf[NL], mg[NL];
    double kroll_f[NL], inv_vroll[NL], inv_vbrake[NL], Tbf[NL], Tbr[NL], drive_f[NL], drive_r[NL], wn2[NL], two_zw[NL];
    double grade[NL]; /* the grade itself [rad] (what the ideal estimator passes on) */
    double T_req[NL], T_req2[NL];
    double E0[6][NL]; /* the powertrain's exact update over the base step (pt_exact[0]) */
} lane_consts;

/* op_plant_out's members deriv_lanes fills (a straight road: no lateral force) */
enum { LO_A, LO_FXF, LO_FXR, LO_FZF, LO_FZR, LO_MUF, LO_MUR, LO_SF, LO_SR, LO_FA, LO_RF, LO_RR, LO_BF, LO_BR, LO_N };

/* The lanes' constants kept from tick to tick: a slot whose plant is the one it was loaded for reloads only its
 * environment (a plant's constants are fixed over its run; a group of op_sim_run_lanes keeps one). */
typedef struct {
    const op_plant_run *pr[NL]; /* the plant each slot holds (NULL: none yet) */
    lane_consts c;
} lane_cache;

/* What a lane of the group carries through the tick. */
typedef struct {
    op_plant_run *pr;
    op_real h0;         /* the base step (pm.h_lvl[0]) */
    int64_t total, tu;
    int32_t lvl, iter, taken, have_f, jac_current, done;
    int32_t straight;   /* a straight road (kappa 0): the lanes' right-hand side covers it */
} lane_state;

/** Lane l of the cache for the tick: the plant's constants where the slot held another plant, its environment and
 *  held requests always. */
void op_lanes_load(lane_cache *lc, int l, const op_plant_run *pr);
/** op_plant_deriv's straight road on every lane from the cache's constants (ok_out: 0 where the scalar right-hand
 *  side must take the lane; out and jac may be NULL). */
OP_AVX2 void op_lanes_deriv(const lane_consts *c, const double y[OP_NX][NL], double dy[OP_NX][NL], double jac[9][NL],
                            double ok_out[NL], double out[LO_N][NL]);
/** op_plant_step_w's tick on every lane not done (each with its own step control; done lanes are not read), from
 *  the lanes' states y and the runner's f0 and jac0 at the tick, with the cache loaded for the tick: y becomes the
 *  state at the next tick (f0 and jac0 are left as they were, as op_plant_step_w leaves the runner's). */
OP_AVX2 void op_lanes_step(lane_state *ls, const lane_cache *lc, double y[OP_NX][NL], const double f0[OP_NX][NL],
                           const double jac0[9][NL], const double tol[NL]);
#else
typedef struct {
    int unused;
} lane_cache; /* no kernel: nothing to keep */
#endif

/** A new group: no slot holds a plant. */
void op_lanes_cache_reset(lane_cache *lc);
/** op_plant_run_eval of n plants side by side (their statuses into st). */
void op_lanes_eval(op_plant_run *const pr[], int32_t n, int32_t simd, op_status st[], lane_cache *lc);
/** op_plant_run_advance of n plants side by side (NULL entries skipped). */
void op_lanes_advance(op_plant_run *const pr[], int32_t n, int32_t simd, lane_cache *lc);

#endif
