/* Runs side by side (op_lanes.h): a batch's runs in groups of OP_LANES. Each tick the group's plants are evaluated
 * and stepped in lanes (lanes.c); the loops and the metrics of the stage set of the paper's studies (ideal sensing
 * and estimation, the reference driver, FCTS, the torque limit: fast_ok) run in lanes too, every other loop run by
 * run (op_sim_tick_loop). The lanes do the scalar path's arithmetic in its order, IEEE operations only, and tanh
 * lane by lane from the C library: the numbers are the scalar path's bit for bit. */
#include "onepedal/op_lanes.h"

#include <math.h>
#include <string.h>

#include "lanes_int.h"
#include "onepedal/op_loop.h"

/* One tick of the live runs of a group, each run's loop on its own (any stage set); the plants in lanes. */
static void tick_generic(op_sim *sims, int32_t w, int32_t running[], int32_t *live, int32_t simd, lane_cache *lc)
{
    op_plant_run *evals[OP_LANES], *group[OP_LANES];
    op_status est[OP_LANES];
    int32_t who[OP_LANES], ne = 0, e, l, m = 0;
    for (l = 0; l < w; ++l) {
        if (!running[l]) continue;
        op_sim_tick_env(&sims[l]);
        evals[ne] = &sims[l].plant;
        who[ne++] = l;
    }
    op_lanes_eval(evals, ne, simd, est, lc); /* the plants at the tick, side by side */
    for (e = 0; e < ne; ++e) {
        op_sim *s = &sims[who[e]];
        const int32_t k = s->plant.k;
        if (op_sim_tick_loop(s, est[e], 0) != OP_OK || k == s->cfg->n_steps) {
            running[who[e]] = 0; /* stopped, or its last tick: the lane is masked from here on */
            --*live;
            continue;
        }
        group[m++] = &s->plant;
    }
    if (m > 0) {
        op_lanes_advance(group, m, simd, lc);
        for (l = 0; l < w; ++l)
            if (running[l]) sims[l].acc.plant_steps += (op_real)sims[l].plant.last_steps; /* op_sim_advance's */
    }
}

#if OP_HAVE_AVX2_KERNEL
/* The maxima and finals of op_metrics_acc.M a tick of the lanes records (record_metrics of sim.c). */
static const int32_t k_lm[] = {OP_M_max_abs_error,       OP_M_max_abs_speed_error,     OP_M_peak_mu_front,
                               OP_M_peak_mu_rear,        OP_M_peak_combined_mu_front, OP_M_peak_combined_mu_rear,
                               OP_M_max_abs_torque,      OP_M_max_abs_slip_front,     OP_M_max_abs_slip_rear,
                               OP_M_final_error,         OP_M_final_speed};
enum { LM_ERR, LM_SPEED_ERR, LM_MU_F, LM_MU_R, LM_CMU_F, LM_CMU_R, LM_TORQUE, LM_SLIP_F, LM_SLIP_R, LM_FINAL_ERR,
       LM_FINAL_SPEED, LM_N };

/* A group's loops in lanes: the constants of its stages and run (fixed over the run), its metrics' accumulators
 * (op_metrics_acc, the members a tick of this stage set changes; the counts as doubles, exact below 2^53). */
typedef struct {
    double m[NL], g[NL], r[NL], J[NL], froll[NL], vroll[NL], lf[NL], lr[NL], hcg[NL], fz_static[NL];
    double pos[NL], e_scale[NL], edot_scale[NL], r_ratio[NL], mu_usable[NL], known[NL], mu_margin[NL];
    double T_max[NL], T_min[NL], w_max[NL];
    double dt[NL], cfg_pos[NL], margin_road[NL], mu_usable_cfg[NL], slip_peak[NL], v_max[NL], wheel_max[NL];
    double prev[7][NL], integ[7][NL], prev_e2[NL], prev_dT2[NL], e2[NL], dT2[NL];
    double n_sat[NL], n_above[NL], n_past_peak[NL], n_jerk[NL], n_mu_above[NL];
    double road_mu_min[NL], road_mu_prev[NL], slip_after[NL], x_last[NL], x_far[NL], rollback[NL];
    double a_prev[NL], jerk2[NL], E_brake[NL], P_left[NL], dropped[NL], detected[NL], k_drop[NL];
    double M[LM_N][NL];
} loop_lanes;

/* The stage set whose loop runs in lanes, on a plant the lanes cover: the paper's loop (ideal sensing and
 * estimation, the reference on a straight road, FCTS without slip feedback with a constant or known friction, the
 * torque limit of a front-driven car), no pedal. */
static int32_t fast_ok(const op_sim *s)
{
    const op_loop *L = s->loop;
    const op_plant_run *p = &s->plant;
    const op_fcts_params *fp = &L->params[OP_ROLE_CONTROLLER].op_fcts;
    const op_real h_base = p->dt_s / (op_real)p->substeps;
    if (L->stage[OP_ROLE_SENSOR] != &op_ideal_sensor_stage || L->stage[OP_ROLE_ESTIMATOR] != &op_ideal_estimator_stage ||
        L->stage[OP_ROLE_DRIVER] != &op_reference_driver_stage || L->stage[OP_ROLE_CONTROLLER] != &op_fcts_stage ||
        L->stage[OP_ROLE_ACTUATOR] != &op_torque_limit_stage)
        return 0;
    if (fp->cap.slip_feedback != 0 || (fp->cap.mu_source != 0 && fp->cap.mu_source != 1)) return 0;
    if (L->params[OP_ROLE_ACTUATOR].op_torque_limit.layout != 0) return 0;
    if (s->prof->curvature_1pm.n != 0 || s->prof->pedal.n != 0) return 0;
    /* the plant as the lanes' step takes it (op_lanes_advance) */
    return p->pm.vp.C_f == 1.5 && p->pm.vp.C_r == 1.5 && p->pm.drive_r == 0.0 && p->pm.drive2 == 0.0 &&
           p->pm.h_base > 0.0 && fabs(p->pm.h_base - h_base) <= 1e-12 * h_base;
}

/* Lane l takes run s from its accumulators and its stages' parameters. */
static void sync_in(loop_lanes *G, int l, const op_sim *s)
{
    const op_fcts_params *fp = &s->loop->params[OP_ROLE_CONTROLLER].op_fcts;
    const op_torque_limit_params *tp = &s->loop->params[OP_ROLE_ACTUATOR].op_torque_limit;
    const op_metrics_acc *a = &s->acc;
    int i;
    G->m[l] = fp->model.m_kg; G->g[l] = fp->model.g_mps2; G->r[l] = fp->model.r_w_m; G->J[l] = fp->model.J_w_kgm2;
    G->froll[l] = fp->model.f_roll; G->vroll[l] = fp->model.v_roll_eps_mps; G->lf[l] = fp->model.lf_m;
    G->lr[l] = fp->model.lr_m; G->hcg[l] = fp->model.h_cg_m; G->fz_static[l] = fp->model.fz_source == OP_FZ_STATIC;
    G->pos[l] = fp->mode != OP_MODE_SPEED; G->e_scale[l] = fp->e_scale; G->edot_scale[l] = fp->edot_scale_mps;
    G->r_ratio[l] = fp->r_ratio; G->mu_usable[l] = fp->cap.mu_usable; G->known[l] = fp->cap.mu_source == 1;
    G->mu_margin[l] = fp->cap.mu_margin;
    G->T_max[l] = tp->T_max_Nm; G->T_min[l] = tp->T_min_Nm; G->w_max[l] = tp->omega_max_radps;
    G->dt[l] = s->cfg->dt_s; G->cfg_pos[l] = s->cfg->mode != OP_MODE_SPEED; G->margin_road[l] = s->cfg->mu_margin_road;
    G->mu_usable_cfg[l] = s->cfg->mu_usable; G->slip_peak[l] = a->slip_peak;
    G->v_max[l] = s->plant.v_max_mps; G->wheel_max[l] = s->plant.w_max_radps;
    for (i = 0; i < 7; ++i) {
        G->prev[i][l] = a->prev[i];
        G->integ[i][l] = a->integ[i];
    }
    G->prev_e2[l] = a->prev_e2; G->prev_dT2[l] = a->prev_dT2; G->e2[l] = a->e2; G->dT2[l] = a->dT2;
    G->n_sat[l] = (double)a->n_sat; G->n_above[l] = (double)a->n_above; G->n_past_peak[l] = (double)a->n_past_peak;
    G->n_jerk[l] = (double)a->n_jerk; G->n_mu_above[l] = (double)a->n_mu_above;
    G->road_mu_min[l] = a->road_mu_min; G->road_mu_prev[l] = a->road_mu_prev; G->slip_after[l] = a->slip_after;
    G->x_last[l] = a->x_last; G->x_far[l] = a->x_far; G->rollback[l] = a->rollback; G->a_prev[l] = a->a_prev;
    G->jerk2[l] = a->jerk2; G->E_brake[l] = a->E_brake; G->P_left[l] = a->P_brake_left;
    G->dropped[l] = a->dropped; G->detected[l] = a->detected; G->k_drop[l] = a->k_drop;
    for (i = 0; i < LM_N; ++i) G->M[i][l] = a->M[k_lm[i]];
}

/* Lane l's accumulators back into its run (it leaves the lanes: stopped, or its last tick next). */
static void sync_out(const loop_lanes *G, int l, op_sim *s)
{
    op_metrics_acc *a = &s->acc;
    int i;
    for (i = 0; i < 7; ++i) {
        a->prev[i] = G->prev[i][l];
        a->integ[i] = G->integ[i][l];
    }
    a->prev_e2 = G->prev_e2[l]; a->prev_dT2 = G->prev_dT2[l]; a->e2 = G->e2[l]; a->dT2 = G->dT2[l];
    a->n_sat = (int64_t)G->n_sat[l]; a->n_above = (int64_t)G->n_above[l]; a->n_past_peak = (int64_t)G->n_past_peak[l];
    a->n_jerk = (int64_t)G->n_jerk[l]; a->n_mu_above = (int64_t)G->n_mu_above[l];
    a->road_mu_min = G->road_mu_min[l]; a->road_mu_prev = G->road_mu_prev[l]; a->slip_after = G->slip_after[l];
    a->x_last = G->x_last[l]; a->x_far = G->x_far[l]; a->rollback = G->rollback[l]; a->a_prev = G->a_prev[l];
    a->jerk2 = G->jerk2[l]; a->E_brake = G->E_brake[l]; a->P_brake_left = G->P_left[l];
    a->dropped = (int32_t)G->dropped[l]; a->detected = (int32_t)G->detected[l]; a->k_drop = (int32_t)G->k_drop[l];
    for (i = 0; i < LM_N; ++i) a->M[k_lm[i]] = G->M[i][l];
}

/* Lane l of the SoA outputs from a plant the scalar right-hand side evaluated. */
static void soa_from_plant(int l, const op_plant_run *p, double f[OP_NX][NL], double out[LO_N][NL])
{
    const op_plant_out *o = &p->o;
    int i;
    for (i = 0; i < OP_NX; ++i) f[i][l] = p->f[i];
    out[LO_A][l] = o->a_mps2; out[LO_FXF][l] = o->Fx_f_N; out[LO_FXR][l] = o->Fx_r_N; out[LO_FZF][l] = o->Fz_f_N;
    out[LO_FZR][l] = o->Fz_r_N; out[LO_MUF][l] = o->mu_f; out[LO_MUR][l] = o->mu_r; out[LO_SF][l] = o->slip_f;
    out[LO_SR][l] = o->slip_r; out[LO_FA][l] = o->Fa_N; out[LO_RF][l] = o->Froll_f_Nm; out[LO_RR][l] = o->Froll_r_Nm;
    out[LO_BF][l] = o->Fbrk_f_Nm; out[LO_BR][l] = o->Fbrk_r_Nm;
}

/* Lane l's outputs into its plant (op_plant_run_evaluated reads them where a check fails). */
static void plant_out_from_soa(int l, op_plant_run *p, double out[LO_N][NL])
{
    op_plant_out *o = &p->o;
    o->a_mps2 = out[LO_A][l]; o->Fx_f_N = out[LO_FXF][l]; o->Fx_r_N = out[LO_FXR][l]; o->Fz_f_N = out[LO_FZF][l];
    o->Fz_r_N = out[LO_FZR][l]; o->mu_f = out[LO_MUF][l]; o->mu_r = out[LO_MUR][l]; o->slip_f = out[LO_SF][l];
    o->slip_r = out[LO_SR][l]; o->Fa_N = out[LO_FA][l]; o->Froll_f_Nm = out[LO_RF][l]; o->Froll_r_Nm = out[LO_RR][l];
    o->Fbrk_f_Nm = out[LO_BF][l]; o->Fbrk_r_Nm = out[LO_BR][l];
    o->Fy_f_N = o->Fy_r_N = 0.0;
}

/* tanh lane by lane (the C library's, as the scalar law calls it) */
OP_AVX2 static V vtanh(V x, int lanes)
{
    double a[NL];
    int l;
    st(a, x);
    for (l = 0; l < NL; ++l) a[l] = (lanes >> l) & 1 ? tanh(a[l]) : 0.0;
    return ld(a);
}

#define LDG(name) ld(G->name)
#define MAXU(acc, x) st(acc, sel(vgt(x, ld(acc)), x, ld(acc))) /* if (x > acc) acc = x */

/* One tick of the lanes in @p fast (bit l: lane l, each at tick k, not its first or last): op_sim_tick_env, then
 * op_plant_run_eval and op_sim_tick_loop of the paper's loop (fast_ok) in lanes. Returns the lanes that stopped (their
 * metrics out of the lanes, into their runs). */
OP_AVX2 static int tick_fast(op_sim *sims, int fast, int32_t k, loop_lanes *G, lane_cache *lc)
{
    double y[OP_NX][NL], f[OP_NX][NL], jac[9][NL], ok[NL], out[LO_N][NL], xr[NL], vr[NL], ar[NL], gs[NL], gc[NL];
    double tmp[NL];
    int32_t fresh[NL];
    int any_fresh = 0, l, i, bad, stopped = 0, any_pos;
    int l0 = 0;
    while (!((fast >> l0) & 1)) ++l0;
    for (l = 0; l < NL; ++l)
        if ((fast >> l) & 1) op_sim_tick_env(&sims[l]);
    for (l = 0; l < NL; ++l) {
        const int live = (fast >> l) & 1;
        const op_plant_run *p = &sims[live ? l : l0].plant; /* an empty lane: lane l0's numbers, never read */
        op_lanes_load(lc, l, p);
        for (i = 0; i < OP_NX; ++i) y[i][l] = p->y[i];
        fresh[l] = live ? op_plant_run_jac_fresh(p) : 0;
        any_fresh |= fresh[l];
    }
    /* the plants at the tick (op_plant_run_eval) */
    op_lanes_deriv(&lc->c, (const double(*)[NL])y, f, any_fresh ? jac : 0, ok, out);
    for (l = 0; l < NL; ++l) {
        if (!((fast >> l) & 1) || ok[l] != 0.0) continue;
        { /* the scalar right-hand side where the lanes' does not reach */
            op_plant_run *p = &sims[l].plant;
            op_plant_deriv(&p->pm, &p->env, p->y, p->T_req_Nm, p->f, &p->o, fresh[l] ? p->jac : 0);
            soa_from_plant(l, p, f, out);
            if (fresh[l])
                for (i = 0; i < 9; ++i) jac[i][l] = p->jac[i];
        }
    }
    { /* op_plant_run_evaluated's checks: a lane that fails one takes the scalar function for its status */
        const V zero = bc(0.0);
        V fin = vfinite(ld(out[LO_A]));
        for (i = 0; i < OP_NX; ++i) fin = vand(fin, vfinite(ld(y[i])));
        {
            const V wm = LDG(wheel_max);
            const V div = vor(vor(vgt(vabs(ld(y[OP_V])), LDG(v_max)), vgt(vabs(ld(y[OP_WF])), wm)),
                              vgt(vabs(ld(y[OP_WR])), wm));
            const V lift = vor(vlt(ld(out[LO_FZF]), zero), vlt(ld(out[LO_FZR]), zero));
            bad = (vbits(vandnot(fin, veq(zero, zero))) | vbits(div) | vbits(lift)) & fast;
        }
    }
    for (l = 0; l < NL; ++l) {
        op_sim *s = &sims[l];
        op_plant_run *p = &s->plant;
        if (!((fast >> l) & 1)) continue;
        if ((bad >> l) & 1) {
            plant_out_from_soa(l, p, out);
            s->status = op_plant_run_evaluated(p, fresh[l]); /* not OP_OK: the run stops at this tick */
            sync_out(G, l, s); /* its metrics before this tick (the lanes below write every lane) */
            stopped |= 1 << l;
            continue;
        }
        if (fresh[l]) {
            p->jac_age = 0;
            p->env_jac = p->env;
            for (i = 0; i < 9; ++i) p->jac[i] = jac[i][l];
        } else {
            ++p->jac_age;
        }
    }
    fast &= ~stopped;
    if (!fast) return stopped;
    /* the reference and the controller's grade (op_ref_eval, op_grade_cache_update), run by run */
    for (l = 0; l < NL; ++l) {
        const int live = (fast >> l) & 1;
        op_sim *s = &sims[live ? l : l0];
        if (live) {
            const op_real dt = s->cfg->dt_s;
            op_fcts_state *fs = (op_fcts_state *)op_loop_state(s->loop, OP_ROLE_CONTROLLER);
            op_ref_eval(&s->prof->ref, &s->rs, (op_real)k * dt, (op_real)(k + 1) * dt, 0, k + 1 == s->cfg->n_steps,
                        &xr[l], &vr[l], &ar[l]);
            op_grade_cache_update(&fs->grade, s->plant.env.grade_rad);
            gs[l] = fs->grade.sin_grade;
            gc[l] = fs->grade.cos_grade;
        }
    }
    for (l = 0; l < NL; ++l) {
        if ((fast >> l) & 1) continue;
        xr[l] = xr[l0]; vr[l] = vr[l0]; ar[l] = ar[l0]; gs[l] = gs[l0]; gc[l] = gc[l0];
    }
    any_pos = vbits(vne(LDG(pos), bc(0.0))) & fast;
    {
        const lane_consts *c = &lc->c;
        const V zero = bc(0.0), one = bc(1.0);
        const V x = ld(y[OP_X]), v = ld(y[OP_V]), wf = ld(y[OP_WF]), wr = ld(y[OP_WR]);
        const V T = ld(y[OP_T]), dT = ld(y[OP_DT]), T2 = ld(y[OP_T2]), dT2 = ld(y[OP_DT2]);
        const V Xr = ld(xr), Vr = ld(vr), Ar = ld(ar), Gs = ld(gs), Gc = ld(gc);
        const V Df = ld(c->Df), mus = ld(c->mus);
        /* the truth the ideal sensor and estimator pass on (op_plant_run_truth, the front driven) */
        const V Fxr_k = vadd(ld(out[LO_FXR]), vdiv(ld(out[LO_BR]), ld(c->r)));
        const V Fa = ld(out[LO_FA]), Fzf_k = ld(out[LO_FZF]), mu_peak = vmul(Df, mus);
        /* FCTS (op_fcts_step): the net force, the capacity, the law, the inverse dynamics */
        const V m = LDG(m), g = LDG(g), r = LDG(r), mg = vmul(m, g);
        const V ev_k = vsub(v, Vr);
        const V Fz_static = vdiv(vmul(mg, vsub(vmul(LDG(lr), Gc), vmul(LDG(hcg), Gs))), vadd(LDG(lf), LDG(lr)));
        const V dFz = sel(vne(LDG(fz_static), zero), Fz_static, Fzf_k);
        const V F = vadd(vadd(vadd(neg(Fxr_k), Fa), vmul(mg, Gs)), vmul(m, Ar));
        const V mu = sel(vand(vne(LDG(known), zero), vfinite(mu_peak)), vmul(LDG(mu_margin), mu_peak), LDG(mu_usable));
        const V mu_fin = vfinite(mu);
        const V Fz_c = sel(vgt(dFz, zero), dFz, zero);
        const V hi = sel(mu_fin, vmul(mu, Fz_c), bc(INFINITY));
        const V lo = sel(mu_fin, vsub(neg(vmul(mu, Fz_c)), zero), bc(-INFINITY));
        const V above = vgt(F, hi), sat = vor(above, vlt(F, lo));
        const V up = vsub(hi, F), down = vsub(F, lo);
        const V mk = sel(vlt(up, down), up, down);
        const V pos = vne(LDG(pos), zero);
        const V t1 = vtanh(sel(pos, vdiv(vsub(x, Xr), LDG(e_scale)), vdiv(ev_k, LDG(e_scale))), fast);
        const V Fspeed = vsub(F, vmul(mk, t1));
        V Fcmd = Fspeed;
        if (any_pos) {
            const V t2 = vtanh(vdiv(ev_k, LDG(edot_scale)), any_pos);
            const V rr = LDG(r_ratio);
            const V Fpos = vsub(F, vmul(vdiv(mk, vadd(rr, one)), vadd(vmul(rr, t1), t2)));
            Fcmd = sel(pos, Fpos, Fspeed);
        }
        Fcmd = sel(sat, sel(above, hi, lo), Fcmd);
        {
            const V a_cmd = vadd(Ar, vdiv(vsub(Fcmd, F), m));
            const V u = vdiv(vmul(r, wf), LDG(vroll));
            const V sg = vdiv(u, vsqrt(vadd(one, vmul(u, u))));
            const V Treq = vadd(vadd(vdiv(vmul(LDG(J), a_cmd), r), vmul(r, Fcmd)),
                                vmul(vmul(vmul(vmul(r, LDG(froll)), dFz), Gc), sg));
            /* the torque limit (op_torque_limit): derated over the last tenth below omega_max */
            const V wmax = LDG(w_max), aw = vabs(wf), band = vmul(bc(0.1), wmax);
            const V der = vgt(aw, vsub(wmax, band));
            V fr = vdiv(vsub(wmax, aw), band);
            const V fwd = vgt(wf, zero);
            fr = sel(vlt(fr, zero), zero, fr);
            {
                const V hiT = sel(vand(der, fwd), vmul(LDG(T_max), fr), LDG(T_max));
                const V loT = sel(vandnot(fwd, der), vmul(LDG(T_min), fr), LDG(T_min));
                const V Tout = sel(vgt(Treq, hiT), hiT, sel(vlt(Treq, loT), loT, Treq));
                const V clipped = vne(Tout, Treq);
                const V P = vmul(T, wf);
                const V Preg = sel(vlt(P, zero), neg(P), zero);
                const V limited = vor(vor(sat, clipped), vgt(vabs(Fcmd), vmul(mu_peak, sel(vgt(Fzf_k, zero), Fzf_k, zero))));
                /* op_plant_run_hold: the brake power with the tick's brakes (none change), the request held */
                const V Pb = vadd(vmul(ld(out[LO_BF]), wf), vmul(ld(out[LO_BR]), wr));
                const V wn2 = ld(c->wn2), tz = ld(c->two_zw);
                const V nanr = vne(Vr, Vr);
                V ev = vsub(v, Vr), e = sel(vne(LDG(cfg_pos), zero), vsub(x, Xr), ev);
                const V dt = LDG(dt), hdt = vmul(bc(0.5), dt);
                ev = sel(nanr, zero, ev);
                e = sel(nanr, zero, e);
                st(f[OP_DT], vsub(vmul(wn2, vsub(Tout, T)), vmul(tz, dT)));
                st(f[OP_DT2], vsub(vmul(wn2, vsub(zero, T2)), vmul(tz, dT2)));
                st(tmp, Tout);
                /* metrics_tick */
                st(G->x_last, x);
                st(G->E_brake, vadd(LDG(E_brake), vmul(hdt, vadd(LDG(P_left), Pb))));
                st(G->P_left, Pb);
                { /* record_friction: the road's lowest friction, a drop of it, the driven wheel's slip after it */
                    const V road_mu = vmul(Df, mus);
                    const V prev = LDG(road_mu_prev);
                    const V drop = vand(vfinite(prev), vlt(road_mu, vmul(bc(0.8), prev)));
                    const V sf = vabs(ld(out[LO_SF]));
                    V dropped = sel(drop, one, LDG(dropped)), after = sel(drop, zero, LDG(slip_after));
                    st(G->road_mu_min, sel(vlt(road_mu, LDG(road_mu_min)), road_mu, LDG(road_mu_min)));
                    st(G->detected, sel(drop, zero, LDG(detected)));
                    st(G->k_drop, sel(drop, bc((double)k), LDG(k_drop)));
                    st(G->road_mu_prev, road_mu);
                    after = sel(vand(vne(dropped, zero), vgt(sf, after)), sf, after);
                    st(G->dropped, dropped);
                    st(G->slip_after, after);
                }
                { /* record_driving: the furthest point and the roll back from it; the jerk */
                    const V a = ld(out[LO_A]), ap = LDG(a_prev);
                    const V far = sel(vgt(x, LDG(x_far)), x, LDG(x_far));
                    const V back = vsub(far, x);
                    st(G->x_far, far);
                    st(G->rollback, sel(vgt(back, LDG(rollback)), back, LDG(rollback)));
                    if (k > 1) {
                        const V jm = vfinite(ap);
                        const V j = vdiv(vsub(a, ap), dt);
                        st(G->jerk2, sel(jm, vadd(LDG(jerk2), vmul(j, j)), LDG(jerk2)));
                        st(G->n_jerk, sel(jm, vadd(LDG(n_jerk), one), LDG(n_jerk)));
                    }
                    st(G->a_prev, a);
                }
                { /* record_metrics: the integrals (trapezoids), the maxima, the finals */
                    const V P2 = vadd(vmul(T, wf), vmul(T2, wr));
                    const V cc[7] = {vabs(e), vadd(vabs(T), vabs(T2)), vabs(P2), sel(vgt(P2, zero), P2, zero),
                                     sel(vlt(P2, zero), neg(P2), zero), P, Preg};
                    const V rate = vadd(dT, dT2), e2 = vmul(e, e), dTs = vmul(rate, rate);
                    const V amf = vabs(ld(out[LO_MUF])), amr = vabs(ld(out[LO_MUR]));
                    const V aT = vabs(T), aT2 = vabs(T2);
                    for (i = 0; i < 7; ++i) {
                        st(G->integ[i], vadd(ld(G->integ[i]), vmul(hdt, vadd(ld(G->prev[i]), cc[i]))));
                        st(G->prev[i], cc[i]);
                    }
                    st(G->e2, vadd(LDG(e2), vmul(hdt, vadd(LDG(prev_e2), e2))));
                    st(G->dT2, vadd(LDG(dT2), vmul(hdt, vadd(LDG(prev_dT2), dTs))));
                    st(G->prev_e2, e2);
                    st(G->prev_dT2, dTs);
                    MAXU(G->M[LM_ERR], cc[0]);
                    MAXU(G->M[LM_SPEED_ERR], vabs(ev));
                    MAXU(G->M[LM_MU_F], amf);
                    MAXU(G->M[LM_MU_R], amr);
                    MAXU(G->M[LM_CMU_F], amf); /* op_combined_mu on a straight road: |mu| */
                    MAXU(G->M[LM_CMU_R], amr);
                    MAXU(G->M[LM_TORQUE], aT);
                    MAXU(G->M[LM_TORQUE], aT2);
                    MAXU(G->M[LM_SLIP_F], vabs(ld(out[LO_SF])));
                    MAXU(G->M[LM_SLIP_R], vabs(ld(out[LO_SR])));
                    st(G->M[LM_FINAL_ERR], e);
                    st(G->M[LM_FINAL_SPEED], v);
                    { /* count_held (not the last tick): the driven tire past its peak slip or its usable friction */
                        const V past = vgt(vabs(ld(out[LO_SF])), LDG(slip_peak));
                        const V mr = LDG(margin_road);
                        const V allowed = sel(vgt(mr, zero), vmul(vmul(mr, Df), mus), LDG(mu_usable_cfg));
                        const V mu_above = vgt(amf, vmul(allowed, bc(1.0 + OP_MU_TOL)));
                        st(G->n_above, vadd(LDG(n_above), sel(vor(mu_above, past), one, zero)));
                        st(G->n_mu_above, vadd(LDG(n_mu_above), sel(mu_above, one, zero)));
                        st(G->n_past_peak, vadd(LDG(n_past_peak), sel(past, one, zero)));
                        st(G->n_sat, vadd(LDG(n_sat), sel(limited, one, zero)));
                    }
                }
            }
        }
    }
    for (l = 0; l < NL; ++l) {
        op_sim *s = &sims[l];
        op_plant_run *p = &s->plant;
        if (!((fast >> l) & 1)) continue;
        p->T_req_Nm = tmp[l];
        for (i = 0; i < OP_NX; ++i) p->f[i] = f[i][l];
        s->k_end = k;
    }
    return stopped;
}
#undef LDG
#undef MAXU
#endif /* OP_HAVE_AVX2_KERNEL */

void op_sim_run_lanes(int32_t n, op_sim *sims, const op_vehicle_params *vp, const op_powertrain_params *pt,
                      op_loop *const loop[], const op_sim_config *cfg, const op_profiles *prof, const op_real *x0,
                      op_sim_result *res, int32_t simd)
{
    int32_t g, l, i;
    lane_cache lc; /* the group's plant constants, loaded once per run (its slot keeps its plant) */
#if OP_HAVE_AVX2_KERNEL
    loop_lanes G;
#endif
    for (g = 0; g < n; g += OP_LANES) {
        const int32_t w = n - g < OP_LANES ? n - g : OP_LANES;
        op_sim *gs = &sims[g];
        int32_t live = 0;
        int32_t running[OP_LANES];
        for (l = 0; l < w; ++l) {
            op_sim_result *r = &res[g + l];
            op_status st;
            r->status = OP_OK;
            r->k_end = 0;
            r->t_end_s = 0.0;
            r->n_trace_rows = 0;
            for (i = 0; i < OP_N_METRICS; ++i) r->metrics[i] = 0.0;
            st = op_sim_begin(&gs[l], &vp[g + l], &pt[g + l], loop[g + l], &cfg[g + l], &prof[g + l],
                              x0 + (int64_t)(g + l) * OP_NX);
            running[l] = st == OP_OK;
            if (st != OP_OK) r->status = st;
            live += running[l];
        }
        op_lanes_cache_reset(&lc); /* a new group: new plants */
        /* tick 0 run by run (the powertrain's steady start, the first metrics) */
        if (live > 0) tick_generic(gs, w, running, &live, simd, &lc);
#if OP_HAVE_AVX2_KERNEL
        if (simd && op_lanes_simd() && live > 0) {
            /* the paper's loops in lanes from tick 1 to each run's last but one (its last tick run by run), where
             * every run of the group has that loop */
            int fast = 0, all = 1;
            for (l = 0; l < w; ++l) {
                if (!running[l]) continue;
                if (fast_ok(&gs[l])) fast |= 1 << l; else all = 0;
            }
            if (!all) fast = 0;
            for (l = 0; l < w; ++l)
                if ((fast >> l) & 1) sync_in(&G, l, &gs[l]);
            while (fast) {
                int32_t k = 0, stopped, m = 0;
                op_plant_run *group[OP_LANES];
                for (l = 0; l < w; ++l) {
                    if (!((fast >> l) & 1)) continue;
                    k = gs[l].plant.k; /* the group's runs tick together: one k */
                    if (k == gs[l].cfg->n_steps) { /* its last tick: out of the lanes */
                        sync_out(&G, l, &gs[l]);
                        fast &= ~(1 << l);
                    }
                }
                if (!fast) break;
                stopped = tick_fast(gs, fast, k, &G, &lc);
                for (l = 0; l < w; ++l) {
                    if (!((stopped >> l) & 1)) continue; /* tick_fast took its metrics out of the lanes */
                    fast &= ~(1 << l);
                    running[l] = 0;
                    --live;
                }
                for (l = 0; l < w; ++l)
                    if ((fast >> l) & 1) group[m++] = &gs[l].plant;
                if (m > 0) op_lanes_advance(group, m, simd, &lc);
                for (l = 0; l < w; ++l)
                    if ((fast >> l) & 1) gs[l].acc.plant_steps += (op_real)gs[l].plant.last_steps; /* op_sim_advance's */
            }
        }
#endif
        while (live > 0) tick_generic(gs, w, running, &live, simd, &lc);
        for (l = 0; l < w; ++l) {
            op_sim *s = &gs[l];
            op_sim_result *r = &res[g + l];
            if (r->status != OP_OK && s->k_end < 0) continue; /* refused at the start */
            r->status = s->status;
            r->k_end = s->k_end > 0 ? s->k_end : 0;
            r->t_end_s = (op_real)r->k_end * s->cfg->dt_s;
            op_sim_metrics(s, r->metrics);
        }
    }
}
