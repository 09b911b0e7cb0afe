/* Runs side by side (op_lanes.h): the plants of OP_LANES runs stepped together, the scalar step's arithmetic in
 * AVX2 lanes, bit for bit. */
#include "onepedal/op_lanes.h"

#include <math.h>
#include <string.h>

#include "lanes_int.h"

int32_t op_lanes_simd(void)
{
#if OP_HAVE_AVX2_KERNEL
    return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") ? 1 : 0;
#else
    return 0;
#endif
}

#if OP_HAVE_AVX2_KERNEL
OP_AVX2 static void tanh_lanes(int32_t n, const op_real *x, op_real *out, int32_t expm1)
{
    int32_t i, l;
    for (i = 0; i < n; i += NL) {
        double a[NL];
        V r;
        for (l = 0; l < NL; ++l) a[l] = i + l < n ? x[i + l] : 2.0;
        r = ld(a);
        if (expm1) {
            r.a = expm1_tanh4(r.a);
            r.b = expm1_tanh4(r.b);
        } else {
            r = vtanh_lanes(r); /* the laws' */
        }
        st(a, r);
        for (l = 0; l < NL && i + l < n; ++l) out[i + l] = a[l];
    }
}
#endif

void op_lanes_tanh(int32_t n, const op_real *x, op_real *out, int32_t simd, int32_t expm1)
{
    int32_t i;
#if OP_HAVE_AVX2_KERNEL
    if (simd && op_lanes_simd()) {
        tanh_lanes(n, x, out, expm1);
        return;
    }
#else
    (void)simd;
#endif
    for (i = 0; i < n; ++i) out[i] = expm1 ? op_tanh_expm1(x[i]) : op_tanh(x[i]);
}

#if OP_HAVE_AVX2_KERNEL

/* op_smooth_sign: q = 1 / sqrt(1 + u^2), u q (its derivative q^3 where asked) */
OP_AVX2 static inline V smooth_sign(V u, V *du)
{
    const V q = vdiv(bc(1.0), vsqrt(vadd(bc(1.0), vmul(u, u))));
    if (du) *du = vmul(vmul(q, q), q);
    return vmul(u, q);
}

/* op_tire_mu_i with C = 1.5 (op_sin_c_atan's closed form); *ok clears a lane whose argument is beyond the closed
 * form's range (|B slip| > 1e150, or not a number): the scalar right-hand side takes it */
OP_AVX2 static inline V mu15(V B, V D, V mus, V sl, V *dmu, V *ok)
{
    const V bs = vmul(B, sl);
    const V d = vmul(D, mus);
    const V s = vsqrt(vadd(bc(1.0), vmul(bs, bs)));
    const V s3 = vmul(vmul(vmul(bc(2.0), s), s), s);
    const V q = vsqrt(vmul(s3, vadd(s, bc(1.0))));
    const V sn = vdiv(vmul(bs, vadd(s, bc(2.0))), q);
    *ok = vand(*ok, vle(vabs(bs), bc(1e150)));
    if (dmu) {
        /* cos = (2 - s) q / (2 s s s); d C B cos / (1 + bs^2) */
        const V ss = vmul(vmul(vmul(bc(2.0), s), s), s);
        const V cs = vdiv(vmul(vsub(bc(2.0), s), q), ss);
        *dmu = vdiv(vmul(vmul(vmul(d, bc(1.5)), B), cs),
                             vadd(bc(1.0), vmul(bs, bs)));
    }
    return vmul(d, sn);
}

/* op_plant_deriv's straight road (no out), every lane; ok clears the lanes it does not cover (the caller takes the
 * scalar right-hand side there): the expressions in the scalar function's order */

OP_AVX2 void op_lanes_deriv(const lane_consts *c, const double y[OP_NX][NL], double dy[OP_NX][NL], double jac[9][NL],
                                double ok_out[NL], double out[LO_N][NL])
{
    const V one = bc(1.0), zero = bc(0.0);
    const V m = ld(c->m), r = ld(c->r), inv_J = ld(c->inv_J), inv_L = ld(c->inv_L), c_lt = ld(c->c_lt);
    const V sth = ld(c->sth), cth = ld(c->cth), eps = ld(c->veps);
    const V v = ld(y[OP_V]), wf = ld(y[OP_WF]), wr = ld(y[OP_WR]);
    V ok = veq(one, one); /* all set */
    V dsf_dvrw = zero, dsf_dv = zero, dsr_dvrw = zero, dsr_dv = zero, dmuf = zero, dmur = zero;
    const V sf = vslip(vmul(r, wf), v, eps, jac ? &dsf_dvrw : 0, &dsf_dv);
    const V sr = vslip(vmul(r, wr), v, eps, jac ? &dsr_dvrw : 0, &dsr_dv);
    const V muf = mu15(ld(c->Bf), ld(c->Df), ld(c->mus), sf, jac ? &dmuf : 0, &ok);
    const V mur = mu15(ld(c->Br), ld(c->Dr), ld(c->mus), sr, jac ? &dmur : 0, &ok);
    const V va = vadd(v, ld(c->wind));
    const V ka = ld(c->ka);
    const V Fa = vmul(vmul(ka, va), vabs(va));
    const V dFa_dv = vmul(vmul(bc(2.0), ka), vabs(va));
    const V h_a = ld(c->h_a), mhg = ld(c->mhg);
    const V Af = vmul(vadd(vsub(neg(vmul(mhg, sth)), vmul(Fa, h_a)),
                                             vmul(ld(c->mglr), cth)), inv_L);
    const V Ar = vmul(vadd(vadd(vmul(mhg, sth), vmul(Fa, h_a)),
                                             vmul(ld(c->mglf), cth)), inv_L);
    const V W = vadd(vmul(ld(c->mg), sth), Fa);
    const V N = vsub(vadd(vmul(muf, Af), vmul(mur, Ar)), W);
    const V Dn = vadd(m, vmul(vsub(muf, mur), c_lt));
    const V a = vdiv(N, Dn);
    const V Fzf = vsub(Af, vmul(c_lt, a));
    const V Fzr = vadd(Ar, vmul(c_lt, a));
    const V Fxf = vmul(muf, Fzf), Fxr = vmul(mur, Fzr);
    const V kroll = vmul(ld(c->kroll_f), cth);
    const V inv_vroll = ld(c->inv_vroll), inv_vbrake = ld(c->inv_vbrake);
    V dssf, dssr, dsbf, dsbr;
    const V ssf = smooth_sign(vmul(vmul(r, wf), inv_vroll), &dssf);
    const V ssr = smooth_sign(vmul(vmul(r, wr), inv_vroll), &dssr);
    const V Rf = vmul(vmul(kroll, Fzf), ssf);
    const V Rr = vmul(vmul(kroll, Fzr), ssr);
    const V Tbf = ld(c->Tbf), Tbr = ld(c->Tbr);
    const V hasf = vne(Tbf, zero), hasr = vne(Tbr, zero);
    /* the brakes' smooth signs only where a lane brakes (as the scalar function: no brakes, no cost) */
    const int brakes = vany(vor(hasf, hasr));
    V Bf = zero, Br = zero;
    const V T = ld(y[OP_T]), T2 = ld(y[OP_T2]), wn2 = ld(c->wn2), two_zw = ld(c->two_zw);
    dsbf = dsbr = zero;
    if (brakes) {
        const V sbf = smooth_sign(vmul(vmul(r, wf), inv_vbrake), &dsbf);
        const V sbr = smooth_sign(vmul(vmul(r, wr), inv_vbrake), &dsbr);
        Bf = sel(hasf, vmul(Tbf, sbf), zero);
        Br = sel(hasr, vmul(Tbr, sbr), zero);
        dsbf = sel(hasf, dsbf, zero);
        dsbr = sel(hasr, dsbr, zero);
    }
    st(dy[OP_X], v);
    st(dy[OP_V], a);
    st(dy[OP_WF], vmul(vsub(vsub(vsub(
        vmul(ld(c->drive_f), T), vmul(r, Fxf)), Rf), Bf), inv_J));
    st(dy[OP_WR], vmul(vsub(vsub(vsub(vadd(
        vmul(ld(c->drive_r), T), T2), vmul(r, Fxr)), Rr), Br), inv_J));
    st(dy[OP_T], ld(y[OP_DT]));
    st(dy[OP_DT], vsub(vmul(wn2, vsub(ld(c->T_req), T)),
                                              vmul(two_zw, ld(y[OP_DT]))));
    st(dy[OP_T2], ld(y[OP_DT2]));
    st(dy[OP_DT2], vsub(vmul(wn2, vsub(ld(c->T_req2), T2)),
                                               vmul(two_zw, ld(y[OP_DT2]))));
    if (out) {
        st(out[LO_A], a);
        st(out[LO_FXF], Fxf);
        st(out[LO_FXR], Fxr);
        st(out[LO_FZF], Fzf);
        st(out[LO_FZR], Fzr);
        st(out[LO_MUF], muf);
        st(out[LO_MUR], mur);
        st(out[LO_SF], sf);
        st(out[LO_SR], sr);
        st(out[LO_FA], Fa);
        st(out[LO_RF], Rf);
        st(out[LO_RR], Rr);
        st(out[LO_BF], Bf);
        st(out[LO_BR], Br);
    }
    if (jac) {
        /* straight_jacobian (plant.c), then the brakes' terms */
        const V dmuf_dz[3] = {vmul(dmuf, dsf_dv), vmul(vmul(dmuf, dsf_dvrw), r), zero};
        const V dmur_dz[3] = {vmul(dmur, dsr_dv), zero, vmul(vmul(dmur, dsr_dvrw), r)};
        const V dFa_dz[3] = {dFa_dv, zero, zero};
        const V dss_f[3] = {zero, vmul(vmul(dssf, r), inv_vroll), zero};
        const V dss_r[3] = {zero, zero, vmul(vmul(dssr, r), inv_vroll)};
        const V mr = neg(r);
        int i;
        for (i = 0; i < 3; ++i) {
            const V dAf = vmul(vmul(neg(h_a), inv_L), dFa_dz[i]);
            const V dAr = vmul(vmul(h_a, inv_L), dFa_dz[i]);
            const V dN = vsub(vadd(vadd(vadd(vmul(dmuf_dz[i], Af),
                                                                                 vmul(muf, dAf)),
                                                                   vmul(dmur_dz[i], Ar)),
                                                     vmul(mur, dAr)), dFa_dz[i]);
            const V dD = vmul(vsub(dmuf_dz[i], dmur_dz[i]), c_lt);
            const V da = vdiv(vsub(dN, vmul(a, dD)), Dn);
            const V dFzf = vsub(dAf, vmul(c_lt, da));
            const V dFzr = vadd(dAr, vmul(c_lt, da));
            const V dFxf = vadd(vmul(dmuf_dz[i], Fzf), vmul(muf, dFzf));
            const V dFxr = vadd(vmul(dmur_dz[i], Fzr), vmul(mur, dFzr));
            const V dRf = vmul(kroll, vadd(vmul(dFzf, ssf), vmul(Fzf, dss_f[i])));
            const V dRr = vmul(kroll, vadd(vmul(dFzr, ssr), vmul(Fzr, dss_r[i])));
            st(jac[0 * 3 + i], da);
            st(jac[1 * 3 + i], vmul(vsub(vmul(mr, dFxf), dRf), inv_J));
            st(jac[2 * 3 + i], vmul(vsub(vmul(mr, dFxr), dRr), inv_J));
        }
        if (brakes) { /* without brakes the scalar function subtracts an exact 0 */
            st(jac[4], vsub(ld(jac[4]), vmul(vmul(vmul(
                vmul(Tbf, dsbf), r), inv_vbrake), inv_J)));
            st(jac[8], vsub(ld(jac[8]), vmul(vmul(vmul(
                vmul(Tbr, dsbr), r), inv_vbrake), inv_J)));
        }
    }
    st(ok_out, ok);
}


/* ---- the step over a tick, lane by lane (op_plant_step_w's control, each lane its own) ---- */


/* One lane's plant constants (fixed over a run) into lane l of c. */
static void load_lane_const(lane_consts *c, int l, const op_plant_run *pr)
{
    const op_plant_model *pm = &pr->pm;
    const op_vehicle_params *vp = &pm->vp;
    c->m[l] = vp->m_kg; c->r[l] = vp->r_w_m; c->inv_J[l] = pm->inv_J; c->inv_L[l] = pm->inv_L; c->c_lt[l] = pm->c_lt;
    c->veps[l] = vp->v_slip_eps_mps;
    c->Bf[l] = vp->B_f; c->Df[l] = vp->D_f; c->Br[l] = vp->B_r; c->Dr[l] = vp->D_r;
    c->h_a[l] = vp->h_a_m; c->mhg[l] = pm->mhg;
    c->mglr[l] = pm->mglr; c->mglf[l] = pm->mglf; c->mg[l] = pm->mg; c->kroll_f[l] = vp->r_w_m * vp->f_roll;
    c->inv_vroll[l] = pm->inv_vroll; c->inv_vbrake[l] = pm->inv_vbrake;
    c->drive_f[l] = pm->drive_f; c->drive_r[l] = pm->drive_r; c->wn2[l] = pm->wn2; c->two_zw[l] = pm->two_zw;
    {
        int i;
        for (i = 0; i < 6; ++i) c->E0[i][l] = pm->pt_exact[0][i];
    }
}

/* One lane's environment and held requests for the tick into lane l of c. */
static void load_lane_env(lane_consts *c, int l, const op_plant_run *pr)
{
    const op_env *env = &pr->env;
    c->sth[l] = env->sin_grade; c->cth[l] = env->cos_grade; c->mus[l] = env->mu_scale; c->grade[l] = env->grade_rad;
    c->wind[l] = env->v_wind_mps; c->ka[l] = pr->pm.ka * env->aero_factor;
    c->Tbf[l] = env->T_brake_f_Nm; c->Tbr[l] = env->T_brake_r_Nm; c->T_req[l] = pr->T_req_Nm;
    c->T_req2[l] = env->T_req2_Nm;
}


void op_lanes_cache_reset(lane_cache *lc)
{
    int l;
    for (l = 0; l < NL; ++l) lc->pr[l] = 0;
}

void op_lanes_load(lane_cache *lc, int l, const op_plant_run *pr)
{
    if (lc->pr[l] != pr) {
        load_lane_const(&lc->c, l, pr);
        lc->pr[l] = pr;
    }
    load_lane_env(&lc->c, l, pr);
}

/* inv3 of plant.c on each lane */
OP_AVX2 static void inv3_lanes(const V a[9], V o[9])
{
#define M(x, y) vmul(x, y)
#define S(x, y) vsub(x, y)
    const V c0 = S(M(a[4], a[8]), M(a[5], a[7]));
    const V c1 = S(M(a[5], a[6]), M(a[3], a[8]));
    const V c2 = S(M(a[3], a[7]), M(a[4], a[6]));
    const V id = vdiv(bc(1.0), vadd(vadd(M(a[0], c0), M(a[1], c1)), M(a[2], c2)));
    o[0] = M(c0, id);
    o[1] = M(S(M(a[2], a[7]), M(a[1], a[8])), id);
    o[2] = M(S(M(a[1], a[5]), M(a[2], a[4])), id);
    o[3] = M(c1, id);
    o[4] = M(S(M(a[0], a[8]), M(a[2], a[6])), id);
    o[5] = M(S(M(a[2], a[3]), M(a[0], a[5])), id);
    o[6] = M(c2, id);
    o[7] = M(S(M(a[1], a[6]), M(a[0], a[7])), id);
    o[8] = M(S(M(a[0], a[4]), M(a[1], a[3])), id);
#undef M
#undef S
}

/* ros2_step of plant.c on every lane: from y, f, jac (each [OP_NX][NL] / [9][NL]) with the lane's h, E and tol, the
 * new state yn and the error norm's tests (gt: err > 1, lt: err < 1/4; 1 or 0); a lane the vector right-hand side
 * does not cover takes op_plant_deriv */
OP_AVX2 static void ros2_lanes(const lane_consts *c, lane_state *ls, const double h_[NL], const double Ed[6][NL],
                               const double tol_[NL], const double y[OP_NX][NL], const double f[OP_NX][NL],
                               const double jac[9][NL], double yn[OP_NX][NL], double gt_[NL], double lt_[NL])
{
    const V h = ld(h_), gh = vmul(bc(1.0 + 0.70710678118654752440), h);
    const V inv_J = ld(c->inv_J);
    const V ft = vmul(ld(y[OP_DT]), inv_J);
    const V ft_f = vmul(ld(c->drive_f), ft);
    const V ft_r = vadd(vmul(ld(c->drive_r), ft), vmul(ld(y[OP_DT2]), inv_J));
    V wm[9], mi[9], k1[4], k2[4];
    double y1[OP_NX][NL], f2[OP_NX][NL], ok[NL];
    int i, l;
    for (i = 0; i < 9; ++i) wm[i] = vmul(neg(gh), ld(jac[i]));
    wm[0] = vadd(wm[0], bc(1.0));
    wm[4] = vadd(wm[4], bc(1.0));
    wm[8] = vadd(wm[8], bc(1.0));
    inv3_lanes(wm, mi);
    {
        const V b0 = ld(f[OP_V]);
        const V b1 = vadd(ld(f[OP_WF]), vmul(gh, ft_f));
        const V b2 = vadd(ld(f[OP_WR]), vmul(gh, ft_r));
        k1[1] = vadd(vadd(vmul(mi[0], b0), vmul(mi[1], b1)), vmul(mi[2], b2));
        k1[2] = vadd(vadd(vmul(mi[3], b0), vmul(mi[4], b1)), vmul(mi[5], b2));
        k1[3] = vadd(vadd(vmul(mi[6], b0), vmul(mi[7], b1)), vmul(mi[8], b2));
        k1[0] = vadd(ld(f[OP_X]), vmul(gh, k1[1]));
    }
    {
        const V E0 = ld(Ed[0]), E1 = ld(Ed[1]), E2 = ld(Ed[2]), E3 = ld(Ed[3]), E4 = ld(Ed[4]), E5 = ld(Ed[5]);
        const V Tq = ld(c->T_req), Tq2 = ld(c->T_req2);
        const V T = ld(y[OP_T]), dT = ld(y[OP_DT]), T2 = ld(y[OP_T2]), dT2 = ld(y[OP_DT2]);
        const V nT = vadd(vadd(vmul(E0, T), vmul(E1, dT)), vmul(E4, Tq));
        const V ndT = vadd(vadd(vmul(E2, T), vmul(E3, dT)), vmul(E5, Tq));
        const V nT2 = vadd(vadd(vmul(E0, T2), vmul(E1, dT2)), vmul(E4, Tq2));
        const V ndT2 = vadd(vadd(vmul(E2, T2), vmul(E3, dT2)), vmul(E5, Tq2));
        st(yn[OP_T], nT);
        st(yn[OP_DT], ndT);
        st(yn[OP_T2], nT2);
        st(yn[OP_DT2], ndT2);
        for (i = 0; i < 4; ++i) st(y1[i], vadd(ld(y[i]), vmul(h, k1[i])));
        st(y1[OP_T], nT);
        st(y1[OP_DT], ndT);
        st(y1[OP_T2], nT2);
        st(y1[OP_DT2], ndT2);
    }
    op_lanes_deriv(c, (const double(*)[NL])y1, f2, 0, ok, 0);
    for (l = 0; l < NL; ++l) {
        if (ls[l].done || (ok[l] != 0.0 && ls[l].straight)) continue;
        { /* the scalar right-hand side where the lanes' does not reach */
            op_real yl[OP_NX], fl[OP_NX];
            for (i = 0; i < OP_NX; ++i) yl[i] = y1[i][l];
            op_plant_deriv(&ls[l].pr->pm, &ls[l].pr->env, yl, c->T_req[l], fl, 0, 0);
            for (i = 0; i < OP_NX; ++i) f2[i][l] = fl[i];
        }
    }
    {
        const V two = bc(2.0);
        const V b0 = vsub(ld(f2[OP_V]), vmul(two, k1[1]));
        const V b1 = vsub(vsub(ld(f2[OP_WF]), vmul(two, k1[2])), vmul(gh, ft_f));
        const V b2 = vsub(vsub(ld(f2[OP_WR]), vmul(two, k1[3])), vmul(gh, ft_r));
        k2[1] = vadd(vadd(vmul(mi[0], b0), vmul(mi[1], b1)), vmul(mi[2], b2));
        k2[2] = vadd(vadd(vmul(mi[3], b0), vmul(mi[4], b1)), vmul(mi[5], b2));
        k2[3] = vadd(vadd(vmul(mi[6], b0), vmul(mi[7], b1)), vmul(mi[8], b2));
        k2[0] = vadd(vsub(ld(f2[OP_X]), vmul(two, k1[0])), vmul(gh, k2[1]));
    }
    for (i = 0; i < 4; ++i)
        st(yn[i], vadd(ld(y[i]), vmul(h, vadd(vmul(bc(1.5), k1[i]),
                                                                                       vmul(bc(0.5), k2[i])))));
    {
        /* the error norm's tests, err > 1 (reject) and err < 1/4 (grow), without its divisions where that is exact:
         * for finite a >= 0 and normal d > 0, fl(a / d) > 1 exactly where a > d and fl(a / d) < 1/4 exactly where
         * a < d / 4 (d / 4 exact), and the max of three numbers (none NaN) passes a test where one (every one) does;
         * a lane with a number not finite or a d that small takes the divisions (ros2_step's err itself) */
        const V r = ld(c->r), tol = ld(tol_), one = bc(1.0), hh = vmul(bc(0.5), h), zero = bc(0.0);
        const V vn = ld(yn[OP_V]);
        const V ev = vmul(hh, vadd(k1[1], k2[1]));
        const V a0 = vabs(ev), d0 = vmul(tol, vadd(one, vabs(vn)));
        const V a1 = vabs(vsub(vmul(vmul(hh, r), vadd(k1[2], k2[2])), ev));
        const V d1 = vmul(tol, vadd(one, vabs(vsub(vmul(r, ld(yn[OP_WF])), vn))));
        const V a2 = vabs(vsub(vmul(vmul(hh, r), vadd(k1[3], k2[3])), ev));
        const V d2 = vmul(tol, vadd(one, vabs(vsub(vmul(r, ld(yn[OP_WR])), vn))));
        const V fixed = vle(tol, zero); /* tol <= 0: fixed steps, err = 0 */
        const V tiny_d = bc(0x1p-1000);
        const V exact = vand(vand(vand(vfinite(a0), vfinite(a1)), vand(vfinite(a2), vfinite(d0))),
                             vand(vand(vfinite(d1), vfinite(d2)),
                                  vand(vge(d0, tiny_d), vand(vge(d1, tiny_d), vge(d2, tiny_d)))));
        const V q = bc(0.25);
        V gt = vor(vor(vgt(a0, d0), vgt(a1, d1)), vgt(a2, d2));
        V lt = vand(vand(vlt(a0, vmul(q, d0)), vlt(a1, vmul(q, d1))), vlt(a2, vmul(q, d2)));
        if (vbits(vandnot(vor(exact, fixed), veq(zero, zero)))) {
            const V e0 = vdiv(a0, d0), e1 = vdiv(a1, d1), e2 = vdiv(a2, d2);
            V err = sel(vgt(e0, e1), e0, e1);
            err = sel(vgt(err, e2), err, e2);
            gt = sel(exact, gt, vgt(err, one));
            lt = sel(exact, lt, vlt(err, q));
        }
        st(gt_, sel(fixed, zero, sel(gt, one, zero)));
        st(lt_, sel(fixed, one, sel(lt, one, zero)));
    }
}

/* op_plant_step_w on the lanes of ls (n of them), the Jacobian's refreshes and a step's new f and J by the scalar
 * right-hand side (they come only where a tick takes more than one step) */
OP_AVX2 void op_lanes_step(lane_state *ls, const lane_cache *lc, double y[OP_NX][NL], const double f0[OP_NX][NL],
                           const double jac0[9][NL], const double tol[NL])
{
    const lane_consts *const c = &lc->c;
    double f[OP_NX][NL], jac[9][NL], yn[OP_NX][NL], h[NL], gt[NL], lt[NL], Ed[6][NL], acc[NL];
    const int64_t unit_per_base = (int64_t)1 << OP_MAX_HALVINGS;
    int l, i, active = 0;
    /* the step's own f and J, as op_plant_step_w's (the runner's stay as they were): the runner's until a lane needs
     * its own (a second step in the tick, a refreshed Jacobian), copied then */
    const double(*fy)[NL] = f0, (*jy)[NL] = jac0;
    int own = 0;
#define OWN()                                 \
    do {                                      \
        if (!own) {                           \
            memcpy(f, f0, sizeof f);          \
            memcpy(jac, jac0, sizeof jac);    \
            fy = (const double(*)[NL])f;      \
            jy = (const double(*)[NL])jac;    \
            own = 1;                          \
        }                                     \
    } while (0)
    for (l = 0; l < NL; ++l) active += !ls[l].done;
    while (active > 0) {
        int all0 = 1; /* every lane at the base step: the powertrain's table and step of the cache */
        int live = 0, last = 1; /* the lanes not done; every one's step is its tick's last at the base step */
        for (l = 0; l < NL; ++l) {
            lane_state *s = &ls[l];
            if (s->done) { h[l] = 0.0; continue; }
            live |= 1 << l;
            last &= s->tu + unit_per_base >= s->total;
            if (!s->have_f) {
                /* a new step inside the tick: f and J at the lane's state */
                op_real yl[OP_NX], fl[OP_NX], jl[9];
                for (i = 0; i < OP_NX; ++i) yl[i] = y[i][l];
                op_plant_deriv(&s->pr->pm, &s->pr->env, yl, c->T_req[l], fl, 0, jl);
                OWN();
                for (i = 0; i < OP_NX; ++i) f[i][l] = fl[i];
                for (i = 0; i < 9; ++i) jac[i][l] = jl[i];
                s->have_f = 1;
            }
            h[l] = s->lvl == 0 ? s->h0 : s->pr->pm.h_lvl[s->lvl];
            all0 &= s->lvl == 0;
        }
        if (!all0)
            for (l = 0; l < NL; ++l)
                for (i = 0; i < 6; ++i) Ed[i][l] = ls[l].pr->pm.pt_exact[ls[l].done ? 0 : ls[l].lvl][i];
        ros2_lanes(c, ls, h, all0 ? c->E0 : (const double(*)[NL])Ed, tol, (const double(*)[NL])y, fy, jy, yn, gt, lt);
        if (all0 && last && !(vbits(vne(ld(gt), bc(0.0))) & live)) {
            /* the common tick: every lane accepts its one base step and is done (the loop below's numbers) */
            V am;
            for (l = 0; l < NL; ++l) {
                lane_state *s = &ls[l];
                acc[l] = 0.0;
                if (s->done) continue;
                acc[l] = 1.0;
                ++s->iter;
                s->have_f = 0;
                s->tu += unit_per_base;
                ++s->taken;
                s->done = 1;
            }
            am = vne(ld(acc), bc(0.0));
            for (i = 0; i < OP_NX; ++i) st(y[i], sel(am, ld(yn[i]), ld(y[i])));
            break;
        }
        for (l = 0; l < NL; ++l) {
            lane_state *s = &ls[l];
            int64_t hu;
            acc[l] = 0.0;
            if (s->done) continue;
            hu = unit_per_base >> s->lvl;
            ++s->iter; /* the scalar loop's ++iter, every attempt */
            if (gt[l] != 0.0 && s->lvl < OP_MAX_HALVINGS && s->iter - 1 < OP_MAX_STEP_ITER) {
                if (!s->jac_current) {
                    /* a reused Jacobian may be what failed: refresh it at y, keep the step */
                    op_real yl[OP_NX], dummy[OP_NX], jl[9];
                    for (i = 0; i < OP_NX; ++i) yl[i] = y[i][l];
                    op_plant_deriv(&s->pr->pm, &s->pr->env, yl, c->T_req[l], dummy, 0, jl);
                    OWN();
                    for (i = 0; i < 9; ++i) jac[i][l] = jl[i];
                    s->jac_current = 1;
                    continue;
                }
                ++s->lvl;
                continue;
            }
            acc[l] = 1.0; /* accepted: y = yn below */
            s->have_f = 0;
            s->tu += hu;
            ++s->taken;
            if (lt[l] != 0.0 && s->lvl > 0 && (s->tu % (2 * hu)) == 0) --s->lvl;
            if (s->tu >= s->total) {
                s->done = 1;
                --active;
            }
        }
        {
            const V am = vne(ld(acc), bc(0.0));
            for (i = 0; i < OP_NX; ++i) st(y[i], sel(am, ld(yn[i]), ld(y[i])));
        }
    }
}

#undef OWN

/* op_lanes_step on the plants of ls (n of them, lanes 0 to n - 1): their states gathered into the lanes and back */
OP_AVX2 static void step_lanes(lane_state *ls, int n, lane_cache *lc)
{
    double y[OP_NX][NL], f[OP_NX][NL], jac[9][NL], tol[NL];
    int l, i;
    for (l = 0; l < NL; ++l) {
        const op_plant_run *pr = ls[l < n ? l : 0].pr;
        op_lanes_load(lc, l, pr);
        for (i = 0; i < OP_NX; ++i) {
            y[i][l] = pr->y[i];
            f[i][l] = pr->f[i];
        }
        for (i = 0; i < 9; ++i) jac[i][l] = pr->jac[i];
        tol[l] = pr->tol_mps;
    }
    for (l = n; l < NL; ++l) {
        memset(&ls[l], 0, sizeof ls[l]); /* an empty lane: computed with lane 0's numbers, never read */
        ls[l].pr = ls[0].pr;
        ls[l].h0 = ls[0].h0;
        ls[l].done = 1;
    }
    op_lanes_step(ls, lc, y, (const double(*)[NL])f, (const double(*)[NL])jac, tol);
    for (l = 0; l < n; ++l)
        for (i = 0; i < OP_NX; ++i) ls[l].pr->y[i] = y[i][l];
}
#endif /* OP_HAVE_AVX2_KERNEL */

#if OP_HAVE_AVX2_KERNEL
/* op_plant_run_eval of the lanes' plants: f, o and (where fresh) jac at the tick, then its checks */
OP_AVX2 static void eval_lanes(op_plant_run *const pr[], int32_t n, op_status st[], lane_cache *lc)
{
    double y[OP_NX][NL], f[OP_NX][NL], jac[9][NL], ok[NL], out[LO_N][NL];
    int32_t fresh[NL], any_fresh = 0;
    int l, i;
    for (l = 0; l < NL; ++l) {
        const op_plant_run *p = pr[l < n ? l : 0];
        op_lanes_load(lc, l, p);
        for (i = 0; i < OP_NX; ++i) y[i][l] = p->y[i];
    }
    for (l = 0; l < n; ++l) any_fresh |= fresh[l] = op_plant_run_jac_fresh(pr[l]);
    /* the Jacobian only at a tick where some lane refreshes it (a W-method reuses it: 1 tick in jac_every) */
    op_lanes_deriv(&lc->c, (const double(*)[NL])y, f, any_fresh ? jac : 0, ok, out);
    for (l = 0; l < n; ++l) {
        op_plant_run *p = pr[l];
        if (ok[l] == 0.0 || p->env.kappa_1pm != 0.0 || p->pm.vp.C_f != 1.5 || p->pm.vp.C_r != 1.5) {
            op_plant_deriv(&p->pm, &p->env, p->y, p->T_req_Nm, p->f, &p->o, fresh[l] ? p->jac : 0);
        } else {
            op_plant_out *o = &p->o;
            for (i = 0; i < OP_NX; ++i) p->f[i] = f[i][l];
            if (fresh[l])
                for (i = 0; i < 9; ++i) p->jac[i] = jac[i][l];
            o->a_mps2 = out[LO_A][l];
            o->Fx_f_N = out[LO_FXF][l];
            o->Fx_r_N = out[LO_FXR][l];
            o->Fz_f_N = out[LO_FZF][l];
            o->Fz_r_N = out[LO_FZR][l];
            o->mu_f = out[LO_MUF][l];
            o->mu_r = out[LO_MUR][l];
            o->slip_f = out[LO_SF][l];
            o->slip_r = out[LO_SR][l];
            o->Fa_N = out[LO_FA][l];
            o->Froll_f_Nm = out[LO_RF][l];
            o->Froll_r_Nm = out[LO_RR][l];
            o->Fbrk_f_Nm = out[LO_BF][l];
            o->Fbrk_r_Nm = out[LO_BR][l];
            o->Fy_f_N = o->Fy_r_N = 0.0;
        }
        st[l] = op_plant_run_evaluated(p, fresh[l]);
    }
}
#else
void op_lanes_cache_reset(lane_cache *lc) { (void)lc; }
#endif

void op_lanes_eval(op_plant_run *const pr[], int32_t n, int32_t simd, op_status st[], lane_cache *lc)
{
    int32_t i;
#if OP_HAVE_AVX2_KERNEL
    if (simd && op_lanes_simd() && n > 0) {
        eval_lanes(pr, n, st, lc);
        return;
    }
#else
    (void)simd;
    (void)lc;
#endif
    for (i = 0; i < n; ++i) st[i] = op_plant_run_eval(pr[i]);
}

void op_lanes_advance(op_plant_run *const pr[], int32_t n, int32_t simd, lane_cache *lc)
{
#if OP_HAVE_AVX2_KERNEL
    lane_state ls[OP_LANES];
    int32_t l, m = 0;
    if (simd && op_lanes_simd()) {
        for (l = 0; l < n; ++l) {
            op_plant_run *p = pr[l];
            const op_real h_base = p ? p->dt_s / (op_real)p->substeps : 0.0;
            /* the lanes take a plant whose Magic Formula is the closed form's and whose powertrain table is this
             * tick's; any other is stepped by the scalar path */
            if (!p) continue;
            if (p->pm.vp.C_f != 1.5 || p->pm.vp.C_r != 1.5 || !(p->pm.h_base > 0.0) ||
                !(fabs(p->pm.h_base - h_base) <= 1e-12 * h_base)) {
                (void)op_plant_run_advance(p);
                continue;
            }
            memset(&ls[m], 0, sizeof ls[m]);
            ls[m].pr = p;
            ls[m].h0 = p->pm.h_lvl[0];
            ls[m].straight = p->env.kappa_1pm == 0.0;
            ls[m].total = ((int64_t)1 << OP_MAX_HALVINGS) * p->substeps;
            ls[m].have_f = 1; /* the runner's f and J at the tick */
            ls[m].jac_current = p->jac_age == 0;
            ++m;
        }
        if (m > 0) {
            step_lanes(ls, m, lc);
            for (l = 0; l < m; ++l) {
                ls[l].pr->last_steps = ls[l].taken;
                ++ls[l].pr->k;
            }
        }
        return;
    }
#else
    (void)simd;
    (void)lc;
#endif
    {
        int32_t i;
        for (i = 0; i < n; ++i)
            if (pr[i]) (void)op_plant_run_advance(pr[i]);
    }
}

void op_plant_run_eval_lanes(op_plant_run *const pr[], int32_t n, int32_t simd, op_status st[])
{
    lane_cache lc;
    op_lanes_cache_reset(&lc);
    op_lanes_eval(pr, n, simd, st, &lc);
}

void op_plant_run_advance_lanes(op_plant_run *const pr[], int32_t n, int32_t simd)
{
    lane_cache lc;
    op_lanes_cache_reset(&lc);
    op_lanes_advance(pr, n, simd, &lc);
}
