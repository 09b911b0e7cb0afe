/* Plant block: Eqs 1-6, 9 and the powertrain lag Eq. 10. */
#include "onepedal/op_plant.h"

#include <math.h>

op_real op_smooth_sign(op_real u, op_real *du)
{
    /* u / sqrt(1 + u^2): odd, C-infinity, |s| < 1; cheaper than tanh (one sqrt). */
    const op_real q = 1.0 / sqrt(1.0 + u * u);
    if (du) {
        *du = q * q * q;
    }
    return u * q;
}

op_real op_aero_force(const op_vehicle_params *vp, const op_env *env, op_real v_mps)
{
    /* Eq. 2 with the sign of the relative air speed kept, times the aero factor (docs/paper-notes.md 6) */
    const op_real va = v_mps + env->v_wind_mps;
    return 0.5 * vp->rho_kgpm3 * vp->cd * vp->area_m2 * env->aero_factor * va * fabs(va);
}

void op_env_update(op_env *env)
{
    env->sin_grade = sin(env->grade_rad);
    env->cos_grade = cos(env->grade_rad);
}

void op_static_loads(const op_vehicle_params *vp, op_real grade_rad, op_real Fa_N,
                     op_real *Fz_f_N, op_real *Fz_r_N)
{
    const op_real L = vp->lf_m + vp->lr_m;
    const op_real m = vp->m_kg, g = vp->g_mps2;
    const op_real s = sin(grade_rad), c = cos(grade_rad);
    *Fz_f_N = (-m * vp->h_cg_m * g * s - Fa_N * vp->h_a_m + m * g * vp->lr_m * c) / L;
    *Fz_r_N = (m * vp->h_cg_m * g * s + Fa_N * vp->h_a_m + m * g * vp->lf_m * c) / L;
}

/* exp(M) of a 3x3 matrix by scaling and squaring with a 16-term Taylor series
 * (bounded loops; ||M/2^s|| <= 0.5 gives full double precision). */
static void expm3(const op_real m_in[9], op_real out[9])
{
    op_real a[9], term[9], tmp[9], nrm = 0.0;
    int i, j, k, n, s = 0;
    for (i = 0; i < 9; ++i) nrm = fabs(m_in[i]) > nrm ? fabs(m_in[i]) : nrm;
    while (nrm * 3.0 > 0.5 && s < 60) { nrm *= 0.5; ++s; }
    for (i = 0; i < 9; ++i) a[i] = ldexp(m_in[i], -s);
    for (i = 0; i < 9; ++i) out[i] = term[i] = (i % 4 == 0) ? 1.0 : 0.0;
    for (n = 1; n <= 16; ++n) {
        for (i = 0; i < 3; ++i)
            for (j = 0; j < 3; ++j) {
                op_real acc = 0.0;
                for (k = 0; k < 3; ++k) acc += term[i * 3 + k] * a[k * 3 + j];
                tmp[i * 3 + j] = acc / (op_real)n;
            }
        for (i = 0; i < 9; ++i) { term[i] = tmp[i]; out[i] += tmp[i]; }
    }
    for (n = 0; n < s; ++n) {
        for (i = 0; i < 3; ++i)
            for (j = 0; j < 3; ++j) {
                op_real acc = 0.0;
                for (k = 0; k < 3; ++k) acc += out[i * 3 + k] * out[k * 3 + j];
                tmp[i * 3 + j] = acc;
            }
        for (i = 0; i < 9; ++i) out[i] = tmp[i];
    }
}

/* Exact ZOH update of Eq. 10 over h: Phi (4, row-major) then Gam (2). */
static void powertrain_exact(const op_plant_model *pm, op_real h, op_real E[6])
{
    /* exp of the augmented matrix [[A, B], [0, 0]] h: Phi top-left, Gam top-right */
    const op_real m[9] = {0.0, h, 0.0, -pm->wn2 * h, -pm->two_zw * h, pm->wn2 * h, 0.0, 0.0, 0.0};
    op_real e[9];
    expm3(m, e);
    E[0] = e[0];
    E[1] = e[1];
    E[2] = e[3];
    E[3] = e[4];
    E[4] = e[2];
    E[5] = e[5];
}

void op_plant_init(op_plant_model *pm, const op_vehicle_params *vp, const op_powertrain_params *pt,
                   op_real h_base_s)
{
    int lvl;
    pm->vp = *vp;
    pm->pt = *pt;
    pm->inv_L = 1.0 / (vp->lf_m + vp->lr_m);
    pm->c_lt = vp->m_kg * vp->h_cg_m * pm->inv_L;
    pm->ka = 0.5 * vp->rho_kgpm3 * vp->cd * vp->area_m2;
    pm->inv_J = 1.0 / vp->J_w_kgm2;
    pm->inv_vroll = 1.0 / vp->v_roll_eps_mps;
    pm->inv_vbrake = 1.0 / vp->v_brake_eps_mps;
    pm->mg = vp->m_kg * vp->g_mps2;
    pm->mhg = vp->m_kg * vp->h_cg_m * vp->g_mps2;
    pm->mglr = vp->m_kg * vp->g_mps2 * vp->lr_m;
    pm->mglf = vp->m_kg * vp->g_mps2 * vp->lf_m;
    pm->wn2 = pt->omega_n_radps * pt->omega_n_radps;
    pm->two_zw = 2.0 * pt->zeta * pt->omega_n_radps;
    pm->drive_r = pt->layout == OP_LAYOUT_RWD ? 1.0 : 0.0; /* the first motor's axle; AWD's second is the rear */
    pm->drive_f = 1.0 - pm->drive_r;
    pm->drive2 = pt->layout == OP_LAYOUT_AWD ? 1.0 : 0.0;
    pm->h_base = h_base_s;
    for (lvl = 0; lvl <= OP_MAX_HALVINGS; ++lvl) {
        pm->h_lvl[lvl] = ldexp(h_base_s, -lvl);
        powertrain_exact(pm, pm->h_lvl[lvl], pm->pt_exact[lvl]);
    }
}

/* ---- Cornering (docs/model.md, "Curves"): a path of curvature kappa followed at speed v ----
 * Lateral forces: the steady single-track model (Milliken and Milliken, Race Car Vehicle Dynamics, 1995, ch. 5;
 * Rajamani, Vehicle Dynamics and Control, 2nd ed., 2012, sec. 3.3): the path's lateral acceleration a_y = v^2 kappa
 * with no yaw acceleration, F_yf + F_yr = m a_y and F_yf l_f = F_yr l_r, so F_yf = m a_y l_r / L,
 * F_yr = m a_y l_f / L. Combined slip: the friction ellipse with equal axes (the friction circle; Wong, Theory of
 * Ground Vehicles, 4th ed., 2008, sec. 1.4.4; Pacejka, Tire and Vehicle Dynamics, 3rd ed., 2012, sec. 4.3.2):
 * the tire carries F_y and its longitudinal curve is scaled by what is left,
 *   F_x = mu(sigma) F_z sqrt(1 - (F_y / (D F_z))^2) = mu(sigma) sqrt(F_z^2 - q^2),  q = |F_y| / D,
 * so sqrt(F_x^2 + F_y^2) <= D F_z at any slip and its peak is sqrt((D F_z)^2 - F_y^2). F_z depends on dv/dt (Eqs
 * 4-5) and F_x on F_z: Eq. 1 is solved for dv/dt by Newton's method from the straight road's closed form. */
typedef struct {
    int on;
    op_real Fyf, Fyr;   /* lateral forces [N] */
    op_real qf, qr;     /* |F_y| / (D mu_scale): the load that the lateral force alone saturates [N] */
    op_real dqf, dqr;   /* their derivatives by v [N s/m] */
    op_real Sf, Sr;     /* sqrt(F_z^2 - q^2) (0 where the lateral force takes the whole friction) [N] */
} op_curve;

static op_real ellipse_root(op_real Fz, op_real q) { return Fz > q ? sqrt(Fz * Fz - q * q) : 0.0; }

/* The residual of Eq. 1 in a curve at the acceleration a, and its slope (d may be NULL). */
static void curve_h(op_real m, op_real c, op_real muf, op_real mur, op_real Af, op_real Ar, op_real W, op_real qf,
                    op_real qr, op_real a, op_real *h, op_real *d)
{
    const op_real zf = Af - c * a, zr = Ar + c * a;
    const op_real sf = ellipse_root(zf, qf), sr = ellipse_root(zr, qr);
    *h = m * a - muf * sf - mur * sr + W;
    if (d) *d = m + (sf > 0.0 ? muf * c * zf / sf : 0.0) - (sr > 0.0 ? mur * c * zr / sr : 0.0);
}

static void curve_forces(const op_plant_model *pm, const op_env *env, op_real v, op_real muf, op_real mur,
                         op_real Af, op_real Ar, op_real W, op_curve *cv, op_real *a, op_real *Fzf, op_real *Fzr,
                         op_real *Fxf, op_real *Fxr)
{
    const op_vehicle_params *vp = &pm->vp;
    const op_real m = vp->m_kg, c = pm->c_lt;
    const op_real may = m * v * v * env->kappa_1pm;
    const op_real kf = 1.0 / (vp->D_f * env->mu_scale), kr = 1.0 / (vp->D_r * env->mu_scale);
    op_real x = *a;
    int it;
    cv->on = 1;
    cv->Fyf = may * vp->lr_m * pm->inv_L;
    cv->Fyr = may * vp->lf_m * pm->inv_L;
    cv->qf = fabs(cv->Fyf) * kf;
    cv->qr = fabs(cv->Fyr) * kr;
    cv->dqf = 2.0 * m * fabs(v * env->kappa_1pm) * vp->lr_m * pm->inv_L * kf;
    cv->dqr = 2.0 * m * fabs(v * env->kappa_1pm) * vp->lf_m * pm->inv_L * kr;
    /* h(a) = m a - mu_f S_f(A_f - c a) - mu_r S_r(A_r + c a) + W = 0: Newton's method from the straight road's a,
     * kept inside a bracket of the root (bisection where a Newton step leaves it; S has an infinite slope at the
     * ellipse's edge, where Newton alone can cycle). The tires' part grows at most like 2 |mu| c |a|, below m |a|
     * for a car's c = m h_cg / L (h_cg / L about 0.2, |mu| <= 1.5): h changes sign, and widening a step around the
     * start finds the bracket. */
    {
        op_real lo = x, hi = x, hlo, hhi, hx, dh;
        op_real step = 0.5 * (1.0 + fabs(x));
        curve_h(m, c, muf, mur, Af, Ar, W, cv->qf, cv->qr, x, &hx, &dh);
        if (hx == 0.0) goto done;
        hlo = hhi = hx;
        for (it = 0; it < 80 && (hlo > 0.0) == (hhi > 0.0); ++it) {
            if (hx > 0.0) { lo = x - step; curve_h(m, c, muf, mur, Af, Ar, W, cv->qf, cv->qr, lo, &hlo, 0); }
            else { hi = x + step; curve_h(m, c, muf, mur, Af, Ar, W, cv->qf, cv->qr, hi, &hhi, 0); }
            step *= 2.0;
        }
        for (it = 0; it < 200; ++it) {
            op_real xn = dh != 0.0 ? x - hx / dh : 0.5 * (lo + hi);
            if (!(xn > lo && xn < hi)) xn = 0.5 * (lo + hi); /* outside the bracket: bisect */
            /* to the rounding: Eq. 1 then holds as the straight road's closed form does */
            if (fabs(xn - x) <= 4e-16 * (1.0 + fabs(x)) || hi - lo <= 4e-16 * (1.0 + fabs(x))) { x = xn; break; }
            x = xn;
            curve_h(m, c, muf, mur, Af, Ar, W, cv->qf, cv->qr, x, &hx, &dh);
            if (hx == 0.0) break;
            if ((hx > 0.0) == (hhi > 0.0)) { hi = x; hhi = hx; } else { lo = x; hlo = hx; }
        }
    }
done:
    *a = x;
    *Fzf = Af - c * x;
    *Fzr = Ar + c * x;
    cv->Sf = ellipse_root(*Fzf, cv->qf);
    cv->Sr = ellipse_root(*Fzr, cv->qr);
    *Fxf = muf * cv->Sf;
    *Fxr = mur * cv->Sr;
}

/* What both Jacobians read of the right-hand side: the tires' mu and their derivatives by v and the wheel's
 * speed, the aero force's by v, the loads' parts, the rolling resistance's smooth signs. */
typedef struct {
    op_real dmuf_dv, dmuf_dwf, dmur_dv, dmur_dwr, dFa_dv;
    op_real muf, mur, Af, Ar, a, Dn, Fzf, Fzr;
    op_real kroll, ssf, ssr, dssf, dssr;
} op_jac_in;

/* The 3x3 Jacobian of (v, omega_f, omega_r) rates on a straight road: the chain rule through mu, F_a and the
 * closed-form a (the brakes' terms are added by the caller). */
static void straight_jacobian(const op_plant_model *pm, const op_jac_in *j, op_real jac[9])
{
    const op_vehicle_params *vp = &pm->vp;
    const op_real r = vp->r_w_m, inv_J = pm->inv_J, inv_L = pm->inv_L, c_lt = pm->c_lt;
    const op_real dmuf_dz[3] = {j->dmuf_dv, j->dmuf_dwf, 0.0};
    const op_real dmur_dz[3] = {j->dmur_dv, 0.0, j->dmur_dwr};
    const op_real dFa_dz[3] = {j->dFa_dv, 0.0, 0.0};
    const op_real dss_f[3] = {0.0, j->dssf * r * pm->inv_vroll, 0.0};
    const op_real dss_r[3] = {0.0, 0.0, j->dssr * r * pm->inv_vroll};
    int i;
    for (i = 0; i < 3; ++i) {
        const op_real dAf = -vp->h_a_m * inv_L * dFa_dz[i];
        const op_real dAr = vp->h_a_m * inv_L * dFa_dz[i];
        const op_real dN = dmuf_dz[i] * j->Af + j->muf * dAf + dmur_dz[i] * j->Ar + j->mur * dAr - dFa_dz[i];
        const op_real dD = (dmuf_dz[i] - dmur_dz[i]) * c_lt;
        const op_real da = (dN - j->a * dD) / j->Dn;
        const op_real dFzf = dAf - c_lt * da;
        const op_real dFzr = dAr + c_lt * da;
        const op_real dFxf = dmuf_dz[i] * j->Fzf + j->muf * dFzf;
        const op_real dFxr = dmur_dz[i] * j->Fzr + j->mur * dFzr;
        const op_real dRf = j->kroll * (dFzf * j->ssf + j->Fzf * dss_f[i]);
        const op_real dRr = j->kroll * (dFzr * j->ssr + j->Fzr * dss_r[i]);
        jac[0 * 3 + i] = da;
        jac[1 * 3 + i] = (-r * dFxf - dRf) * inv_J;
        jac[2 * 3 + i] = (-r * dFxr - dRr) * inv_J;
    }
}

/* The same in a curve: the implicit a of curve_forces differentiated (m da = d(mu_f S_f) + d(mu_r S_r) - dW with
 * dS = (F_z dF_z - q dq) / S). */
static void curve_jacobian(const op_plant_model *pm, const op_curve *cv, const op_jac_in *j, op_real jac[9])
{
    const op_vehicle_params *vp = &pm->vp;
    const op_real m = vp->m_kg, c = pm->c_lt, r = vp->r_w_m, inv_J = pm->inv_J, inv_L = pm->inv_L;
    const op_real gf = cv->Sf > 0.0 ? j->Fzf / cv->Sf : 0.0, gr = cv->Sr > 0.0 ? j->Fzr / cv->Sr : 0.0;
    const op_real hf = cv->Sf > 0.0 ? cv->qf / cv->Sf : 0.0, hr = cv->Sr > 0.0 ? cv->qr / cv->Sr : 0.0;
    const op_real dmuf_dz[3] = {j->dmuf_dv, j->dmuf_dwf, 0.0};
    const op_real dmur_dz[3] = {j->dmur_dv, 0.0, j->dmur_dwr};
    const op_real dFa_dz[3] = {j->dFa_dv, 0.0, 0.0};
    const op_real dq_f[3] = {cv->dqf, 0.0, 0.0}, dq_r[3] = {cv->dqr, 0.0, 0.0};
    const op_real dss_f[3] = {0.0, j->dssf * r * pm->inv_vroll, 0.0};
    const op_real dss_r[3] = {0.0, 0.0, j->dssr * r * pm->inv_vroll};
    const op_real Dn = m + j->muf * c * gf - j->mur * c * gr;
    int i;
    for (i = 0; i < 3; ++i) {
        const op_real dAf = -vp->h_a_m * inv_L * dFa_dz[i];
        const op_real dAr = vp->h_a_m * inv_L * dFa_dz[i];
        const op_real rhs = dmuf_dz[i] * cv->Sf + j->muf * (gf * dAf - hf * dq_f[i]) + dmur_dz[i] * cv->Sr +
                            j->mur * (gr * dAr - hr * dq_r[i]) - dFa_dz[i];
        const op_real da = rhs / Dn;
        const op_real dFzf = dAf - c * da;
        const op_real dFzr = dAr + c * da;
        const op_real dFxf = dmuf_dz[i] * cv->Sf + j->muf * (gf * dFzf - hf * dq_f[i]);
        const op_real dFxr = dmur_dz[i] * cv->Sr + j->mur * (gr * dFzr - hr * dq_r[i]);
        const op_real dRf = j->kroll * (dFzf * j->ssf + j->Fzf * dss_f[i]);
        const op_real dRr = j->kroll * (dFzr * j->ssr + j->Fzr * dss_r[i]);
        jac[0 * 3 + i] = da;
        jac[1 * 3 + i] = (-r * dFxf - dRf) * inv_J;
        jac[2 * 3 + i] = (-r * dFxr - dRr) * inv_J;
    }
}

op_real op_combined_mu(op_real mu, op_real Fx_N, op_real Fy_N, op_real Fz_N)
{
    if (Fy_N == 0.0) return fabs(mu);
    return Fz_N > 0.0 ? sqrt(Fx_N * Fx_N + Fy_N * Fy_N) / Fz_N : INFINITY;
}

void op_plant_deriv(const op_plant_model *pm, const op_env *env, const op_real y[OP_NX],
                    op_real T_req, op_real dy[OP_NX], op_plant_out *out, op_real jac[9])
{
    const op_vehicle_params *vp = &pm->vp;
    const op_real m = vp->m_kg, r = vp->r_w_m, inv_J = pm->inv_J;
    const op_real inv_L = pm->inv_L;
    const op_real c_lt = pm->c_lt; /* load transfer per unit dv/dt [kg] */
    const op_real sth = env->sin_grade, cth = env->cos_grade;
    const op_real v = y[OP_V], wf = y[OP_WF], wr = y[OP_WR];
    const op_tire_params tf = {vp->B_f, vp->C_f, vp->D_f};
    const op_tire_params tr = {vp->B_r, vp->C_r, vp->D_r};

    /* Slip (Eqs 8-9) and friction (Eq. 7) */
    op_real dsf_dvrw, dsf_dv, dsr_dvrw, dsr_dv, dmuf = 0.0, dmur = 0.0;
    const op_real sf = op_tire_slip_i(r * wf, v, vp->v_slip_eps_mps, &dsf_dvrw, &dsf_dv);
    const op_real sr = op_tire_slip_i(r * wr, v, vp->v_slip_eps_mps, &dsr_dvrw, &dsr_dv);
    /* d mu / d sigma costs a cos: only when the Jacobian is asked for */
    const op_real muf = op_tire_mu_i(&tf, env->mu_scale, sf, jac ? &dmuf : 0);
    const op_real mur = op_tire_mu_i(&tr, env->mu_scale, sr, jac ? &dmur : 0);

    /* Aero (Eq. 2) */
    const op_real va = v + env->v_wind_mps;
    const op_real ka = pm->ka * env->aero_factor;
    const op_real Fa = ka * va * fabs(va);
    const op_real dFa_dv = 2.0 * ka * fabs(va);

    /* Eqs 4-5: F_z = A -/+ c_lt dv/dt; Eq. 1 then has dv/dt in closed form (docs/paper-notes.md 2) */
    const op_real Af = (-(pm->mhg * sth) - Fa * vp->h_a_m + pm->mglr * cth) * inv_L;
    const op_real Ar = (pm->mhg * sth + Fa * vp->h_a_m + pm->mglf * cth) * inv_L;
    const op_real W = pm->mg * sth + Fa;
    const op_real N = muf * Af + mur * Ar - W;
    const op_real Dn = m + (muf - mur) * c_lt;
    const op_real kap = env->kappa_1pm;
    op_curve cv;
    op_real a = N / Dn;
    op_real Fzf = Af - c_lt * a;
    op_real Fzr = Ar + c_lt * a;
    op_real Fxf = muf * Fzf; /* Eq. 6 */
    op_real Fxr = mur * Fzr;
    cv.on = 0;
    cv.Fyf = cv.Fyr = 0.0; /* read only where cv.on */
    if (kap != 0.0) curve_forces(pm, env, v, muf, mur, Af, Ar, W, &cv, &a, &Fzf, &Fzr, &Fxf, &Fxr);

    /* Rolling resistance opposing rotation, fading to 0 through standstill (docs/paper-notes.md 4) */
    const op_real kroll = r * vp->f_roll * cth;
    op_real dssf, dssr;
    const op_real ssf = op_smooth_sign(r * wf * pm->inv_vroll, &dssf);
    const op_real ssr = op_smooth_sign(r * wr * pm->inv_vroll, &dssr);
    const op_real Rf = kroll * Fzf * ssf;
    const op_real Rr = kroll * Fzr * ssr;

    /* Friction brakes: Coulomb friction opposing rotation, regularised through standstill as the rolling
     * resistance is (a brake that holds the wheel lets it turn at a speed of order v_brake_eps times the
     * share of its torque in use; docs/model.md "Friction brakes"). No brakes: no cost but two tests. */
    op_real dsbf = 0.0, dsbr = 0.0, Bf = 0.0, Br = 0.0;
    if (env->T_brake_f_Nm != 0.0) Bf = env->T_brake_f_Nm * op_smooth_sign(r * wf * pm->inv_vbrake, &dsbf);
    if (env->T_brake_r_Nm != 0.0) Br = env->T_brake_r_Nm * op_smooth_sign(r * wr * pm->inv_vbrake, &dsbr);

    const op_real T = y[OP_T], T2 = y[OP_T2];
    dy[OP_X] = v;
    dy[OP_V] = a;                               /* Eq. 1 */
    /* Eq. 3 for each axle with its brake, the powertrain's torque on the driven one (1 T is T and 0 T - r F_xr is
     * -r F_xr exactly: the paper's front-driven car's numbers are unchanged) */
    dy[OP_WF] = (pm->drive_f * T - r * Fxf - Rf - Bf) * inv_J;
    dy[OP_WR] = (pm->drive_r * T + T2 - r * Fxr - Rr - Br) * inv_J; /* T2: AWD's rear motor, else 0 */
    dy[OP_T] = y[OP_DT];                        /* Eq. 10 as a 2nd-order ODE */
    dy[OP_DT] = pm->wn2 * (T_req - T) - pm->two_zw * y[OP_DT];
    dy[OP_T2] = y[OP_DT2];                      /* the second motor's lag: the same Eq. 10 */
    dy[OP_DT2] = pm->wn2 * (env->T_req2_Nm - T2) - pm->two_zw * y[OP_DT2];

    if (out) {
        out->a_mps2 = a;
        out->Fx_f_N = Fxf;
        out->Fx_r_N = Fxr;
        out->Fz_f_N = Fzf;
        out->Fz_r_N = Fzr;
        out->mu_f = muf;
        out->mu_r = mur;
        out->slip_f = sf;
        out->slip_r = sr;
        out->Fa_N = Fa;
        out->Froll_f_Nm = Rf;
        out->Froll_r_Nm = Rr;
        out->Fbrk_f_Nm = Bf;
        out->Fbrk_r_Nm = Br;
        out->Fy_f_N = cv.on ? cv.Fyf : 0.0;
        out->Fy_r_N = cv.on ? cv.Fyr : 0.0;
        if (cv.on) { /* the longitudinal usage the ellipse leaves, F_x / F_z */
            out->mu_f = Fzf != 0.0 ? Fxf / Fzf : 0.0;
            out->mu_r = Fzr != 0.0 ? Fxr / Fzr : 0.0;
        }
    }
    if (jac) {
        const op_jac_in ji = {dmuf * dsf_dv, dmuf * dsf_dvrw * r, dmur * dsr_dv, dmur * dsr_dvrw * r, dFa_dv, muf, mur,
                              Af, Ar, a, Dn, Fzf, Fzr, kroll, ssf, ssr, dssf, dssr};
        if (cv.on) curve_jacobian(pm, &cv, &ji, jac);
        else straight_jacobian(pm, &ji, jac);
        jac[1 * 3 + 1] -= env->T_brake_f_Nm * dsbf * r * pm->inv_vbrake * inv_J;
        jac[2 * 3 + 2] -= env->T_brake_r_Nm * dsbr * r * pm->inv_vbrake * inv_J;
    }
}

static void inv3(const op_real a[9], op_real o[9])
{
    const op_real c0 = a[4] * a[8] - a[5] * a[7];
    const op_real c1 = a[5] * a[6] - a[3] * a[8];
    const op_real c2 = a[3] * a[7] - a[4] * a[6];
    const op_real id = 1.0 / (a[0] * c0 + a[1] * c1 + a[2] * c2);
    o[0] = c0 * id;
    o[1] = (a[2] * a[7] - a[1] * a[8]) * id;
    o[2] = (a[1] * a[5] - a[2] * a[4]) * id;
    o[3] = c1 * id;
    o[4] = (a[0] * a[8] - a[2] * a[6]) * id;
    o[5] = (a[2] * a[3] - a[0] * a[5]) * id;
    o[6] = c2 * id;
    o[7] = (a[1] * a[6] - a[0] * a[7]) * id;
    o[8] = (a[0] * a[4] - a[1] * a[3]) * id;
}

/* One ROS2 step of size h from y (f, jac evaluated at y); writes yn and
 * returns the weighted norm of the embedded error estimate.
 * E is the exact ZOH update of the powertrain (Eq. 10) for this h. */
static op_real ros2_step(const op_plant_model *pm, const op_env *env, op_real T_req, op_real h,
                         const op_real E[6], const op_real y[OP_NX], const op_real f[OP_NX],
                         const op_real jac[9], op_real tol, op_real yn[OP_NX])
{
    /* ROS2 (Verwer, Spee, Blom, Hundsdorfer 1999) for y' = f(t, y):
     *   W = I - gamma h J, gamma = 1 + 1/sqrt(2)
     *   W k1 = f(t_n, y_n) + gamma h f_t
     *   W k2 = f(t_n + h, y_n + h k1) - 2 k1 - gamma h f_t
     *   y_{n+1} = y_n + 1.5 h k1 + 0.5 h k2
     * second order for any W, L-stable (R(inf) = 0). The powertrain is linear
     * with a held input, so its torque is the exact function T(t) of the step
     * (matrix exponential): it enters the wheel row as a known forcing, with
     * f_t = (dT/dt)/J_w. The embedded first-order solution y_n + h k1 gives the
     * error estimate h (k1 + k2)/2. */
    const op_real gamma = 1.0 + 0.70710678118654752440;
    const op_real gh = gamma * h;
    op_real wm[9], minv[9], y1[OP_NX], f2[OP_NX], k1[4], k2[4], err = 0.0;
    const op_real ft = y[OP_DT] * pm->inv_J; /* d f_w / dt of the driven wheel through T(t) */
    const op_real ft_f = pm->drive_f * ft, ft_r = pm->drive_r * ft + y[OP_DT2] * pm->inv_J;
    const op_real T2_req = env->T_req2_Nm;
    int i;
    for (i = 0; i < 9; ++i) wm[i] = -gh * jac[i];
    wm[0] += 1.0;
    wm[4] += 1.0;
    wm[8] += 1.0;
    inv3(wm, minv);
    {
        const op_real b0 = f[OP_V], b1 = f[OP_WF] + gh * ft_f, b2 = f[OP_WR] + gh * ft_r;
        k1[1] = minv[0] * b0 + minv[1] * b1 + minv[2] * b2;
        k1[2] = minv[3] * b0 + minv[4] * b1 + minv[5] * b2;
        k1[3] = minv[6] * b0 + minv[7] * b1 + minv[8] * b2;
        k1[0] = f[OP_X] + gh * k1[1]; /* x row: x' = v */
    }
    yn[OP_T] = E[0] * y[OP_T] + E[1] * y[OP_DT] + E[4] * T_req;
    yn[OP_DT] = E[2] * y[OP_T] + E[3] * y[OP_DT] + E[5] * T_req;
    yn[OP_T2] = E[0] * y[OP_T2] + E[1] * y[OP_DT2] + E[4] * T2_req; /* the second motor: the same exact update */
    yn[OP_DT2] = E[2] * y[OP_T2] + E[3] * y[OP_DT2] + E[5] * T2_req;
    for (i = 0; i < 4; ++i) y1[i] = y[i] + h * k1[i];
    y1[OP_T] = yn[OP_T]; /* stage 2 sits at t_n + h */
    y1[OP_DT] = yn[OP_DT];
    y1[OP_T2] = yn[OP_T2];
    y1[OP_DT2] = yn[OP_DT2];
    op_plant_deriv(pm, env, y1, T_req, f2, 0, 0);
    {
        const op_real b0 = f2[OP_V] - 2.0 * k1[1];
        const op_real b1 = f2[OP_WF] - 2.0 * k1[2] - gh * ft_f;
        const op_real b2 = f2[OP_WR] - 2.0 * k1[3] - gh * ft_r;
        k2[1] = minv[0] * b0 + minv[1] * b1 + minv[2] * b2;
        k2[2] = minv[3] * b0 + minv[4] * b1 + minv[5] * b2;
        k2[3] = minv[6] * b0 + minv[7] * b1 + minv[8] * b2;
        k2[0] = f2[OP_X] - 2.0 * k1[0] + gh * k2[1];
    }
    for (i = 0; i < 4; ++i) yn[i] = y[i] + h * (1.5 * k1[i] + 0.5 * k2[i]);
    if (tol > 0.0) {
        /* body speed weighted 1 + |v|, and the slip velocities r omega - v of
         * both axles weighted 1 + |slip velocity|: the tire force is steep in the
         * slip (dmu/dsigma ~ 19 at 0), so the slip, not the rim speed, is what
         * has to be accurate [m/s] */
        const op_real r = pm->vp.r_w_m;
        const op_real ev = 0.5 * h * (k1[1] + k2[1]);
        const op_real e0 = fabs(ev) / (tol * (1.0 + fabs(yn[OP_V])));
        const op_real e1 = fabs(0.5 * h * r * (k1[2] + k2[2]) - ev) / (tol * (1.0 + fabs(r * yn[OP_WF] - yn[OP_V])));
        const op_real e2 = fabs(0.5 * h * r * (k1[3] + k2[3]) - ev) / (tol * (1.0 + fabs(r * yn[OP_WR] - yn[OP_V])));
        err = e0 > e1 ? e0 : e1;
        err = err > e2 ? err : e2;
    }
    return err;
}

int32_t op_plant_step(const op_plant_model *pm, const op_env *env, op_real T_req, op_real h_s,
                      int32_t substeps, op_real tol, op_real y[OP_NX], const op_real f0[OP_NX],
                      const op_real jac0[9])
{
    return op_plant_step_w(pm, env, T_req, h_s, substeps, tol, y, f0, jac0, 1);
}

int32_t op_plant_step_w(const op_plant_model *pm, const op_env *env, op_real T_req, op_real h_s,
                        int32_t substeps, op_real tol, op_real y[OP_NX], const op_real f0[OP_NX],
                        const op_real jac0[9], int32_t jac0_current)
{
    /* Steps of h_s/substeps; with tol > 0 a step whose error estimate exceeds
     * tol is halved (down to h_s/substeps/2^OP_MAX_HALVINGS) and the step grows
     * back by doubling once the estimate is 4x below tol (order 2). Step sizes
     * stay powers of two of the base step, so runs are deterministic. This is
     * what resolves the fast slip transients when a tire is pushed beyond its
     * peak (negative slope of the Magic Formula), where one linearly implicit
     * step would follow the wrong linearisation. */
    const op_real h_base = h_s / (op_real)substeps;
    /* the powertrain table applies when it was built for this base step;
     * otherwise the exact update is computed per step (slower, same result) */
    const int table = pm->h_base > 0.0 && fabs(pm->h_base - h_base) <= 1e-12 * h_base;
    op_real f[OP_NX], jac[9], yn[OP_NX], E_local[6];
    op_real h = h_base;
    int32_t taken = 0, iter, i, have_f = 0, lvl = 0, lvl_local = -1, jac_current = 1;
    if (f0 && jac0) {
        /* the runner already evaluated f(y_n) and J(y_n) for the sensors */
        for (i = 0; i < OP_NX; ++i) f[i] = f0[i];
        for (i = 0; i < 9; ++i) jac[i] = jac0[i];
        have_f = 1;
        jac_current = jac0_current;
    }
    /* t counts in units of the smallest step, so the step stays h_base/2^lvl
     * and grows only where it is aligned to the coarser grid (a binary tree). */
    const int64_t unit_per_base = (int64_t)1 << OP_MAX_HALVINGS;
    const int64_t total = unit_per_base * substeps;
    int64_t tu = 0;
    /* Rejections are allowed for OP_MAX_STEP_ITER attempts; after that every
     * step is accepted, so the loop always covers the whole tick and ends
     * after at most total/1 accepted steps. */
    for (iter = 0; tu < total; ++iter) {
        const int64_t hu = unit_per_base >> lvl;
        op_real err;
        h = table ? pm->h_lvl[lvl] : ldexp(h_base, -lvl);
        if (!have_f) {
            op_plant_deriv(pm, env, y, T_req, f, 0, jac);
            have_f = 1;
        }
        if (!table && lvl_local != lvl) {
            powertrain_exact(pm, h, E_local);
            lvl_local = lvl;
        }
        err = ros2_step(pm, env, T_req, h, table ? pm->pt_exact[lvl] : E_local, y, f, jac, tol, yn);
        if (err > 1.0 && lvl < OP_MAX_HALVINGS && iter < OP_MAX_STEP_ITER) {
            if (!jac_current) {
                /* a reused Jacobian may be what failed: refresh it at y, keep the step */
                op_real dummy[OP_NX];
                op_plant_deriv(pm, env, y, T_req, dummy, 0, jac);
                jac_current = 1;
                continue;
            }
            ++lvl; /* reject: same y, f and jac stay valid */
            continue;
        }
        for (i = 0; i < OP_NX; ++i) y[i] = yn[i];
        have_f = 0;
        tu += hu;
        ++taken;
        if (err < 0.25 && lvl > 0 && (tu % (2 * hu)) == 0) --lvl;
    }
    return taken;
}
