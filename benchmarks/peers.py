"""Peer implementations of the onepedal closed loop, for benchmarks/run.py.

What a user would write instead of onepedal: the same plant equations
(core/src/plant.c, core/src/tire.c) and the same controller semantics
(core/src/control.c, core/src/sim.c) in Python, integrated by a general
purpose ODE solver. Every peer reproduces, line by line:

* the plant: regularised slip sigma = (v_rw - v)/sqrt(max(v_rw^2, v^2) + eps^2),
  Magic Formula mu = D s sin(C atan(B sigma)), aero with the sign of the air
  speed, closed-form dv/dt of the load-transfer loop, rolling resistance with the
  smooth sign u/sqrt(1+u^2), and the 2nd-order powertrain lag of Eq. 10 -- here
  as two ODE states (T, dT/dt) integrated by the solver, where the core uses the
  exact zero-order-hold update;
* the runner: at each tick k (t = k dt) the environment of profile sample k is
  held over the tick (the signals sampled on the tick grid by the core itself,
  ``Compiled.sampled()``, so every peer sees the values the core's runner
  evaluates from the knots); the plant outputs at the tick feed the FCTS speed law and
  the wheel inverse dynamics (op_fcts_step / op_fc_step), the request is clamped/derated by
  op_torque_limit (the torque-limit actuator stage) and held (ZOH) while the plant is integrated over the tick;
  the first tick sets T to the first request (torque_steady_init), the wheels
  start at zero slip;
* the metrics: trapezoid rule on the tick grid for int |v - v_ref| dt,
  int |T| dt, int |T omega_f| dt; max |e| and max |mu_f| over the ticks.

The scalar model functions are written once (``_make``) and instantiated twice:
as plain Python (for SciPy, whose right-hand side is a Python callable) and
numba-jitted (for the fixed-step RK4 loop, a whole run inside one jitted call).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# ----------------------------------------------------------------------------- parameters

#: Layout of the flat parameter vector ``p`` (one float per entry).
P_NAMES = [
    # vehicle (op_vehicle_params)
    "m", "lf", "lr", "h_cg", "h_a", "cd", "area", "rho", "g", "r", "J", "f_roll", "v_roll_eps", "v_slip_eps",
    "B_f", "C_f", "D_f", "B_r", "C_r", "D_r",
    # derived once (op_plant_init)
    "inv_L", "c_lt", "ka", "inv_J", "inv_vroll", "wn2", "two_zw",
    # powertrain limits
    "T_max", "T_min", "w_max",
    # controller (stages `fcts` = kind 0, `fc` = kind 1: op_fcts.h, op_fc.h)
    "kind", "mode", "fz_source", "mu_usable", "K", "e_scale", "m_c", "r_c", "J_c", "froll_c", "vroll_c", "g_c",
    "lf_c", "lr_c", "h_c",
    # run
    "dt", "steady_init",
]
IDX = {n: i for i, n in enumerate(P_NAMES)}
NP = len(P_NAMES)
# integer constants for the jitted code (numba folds module globals)
(I_M, I_LF, I_LR, I_H, I_HA, I_CD, I_AREA, I_RHO, I_G, I_R, I_J, I_FROLL, I_VROLL, I_VSLIP,
 I_BF, I_CF, I_DF, I_BR, I_CR, I_DR, I_INVL, I_CLT, I_KA, I_INVJ, I_INVVROLL, I_WN2, I_TWOZW,
 I_TMAX, I_TMIN, I_WMAX, I_KIND, I_MODE, I_FZS, I_MU, I_K, I_ESC, I_MC, I_RC, I_JC, I_FROLLC, I_VROLLC,
 I_GC, I_LFC, I_LRC, I_HC, I_DT, I_STEADY) = range(NP)

#: Profile rows of ``prof`` (shape (7, n_steps + 1)) on the tick grid: the keys of
#: ``Compiled.sampled()``; rows 0-2 are the reference, rows 3-6 the environment.
PROF_KEYS = ["x_ref_m", "v_ref_mps", "a_ref_mps2", "grade_rad", "wind_mps", "aero_factor", "mu_scale"]

#: Metrics every peer computes, in this order (names of onepedal.METRICS).
METRIC_KEYS = ["tracking_error_integral", "torque_integral", "power_integral", "max_abs_error", "peak_mu_front"]


@dataclass
class Problem:
    """One closed-loop run, as flat arrays taken from ``onepedal.compile.compile_scenario``."""

    p: np.ndarray            # parameter vector (P_NAMES)
    prof: np.ndarray         # (7, n+1) profiles on the tick grid (PROF_KEYS)
    grade_offset: float      # [rad], added to the grade row (0 from a compiled scenario: its
                             # sampled grade includes the scenario's road.grade_offset)
    x0: np.ndarray           # initial state [x, v, omega_f, omega_r, T, dT]
    n_steps: int
    extra: dict = field(default_factory=dict)

    @property
    def dt(self) -> float:
        return float(self.p[I_DT])

    def ptuple(self) -> tuple:
        return tuple(float(v) for v in self.p)


def param_vector(vehicle: dict, powertrain: dict, loop: dict, config: dict) -> np.ndarray:
    """Flat parameter vector from the C-level dicts of a compiled scenario (derived terms as op_plant_init)."""
    v, pt, c, act = vehicle, powertrain, loop["controller"], loop["actuator"]
    if c["kind"] not in ("fcts", "fc") or loop["sensor"]["kind"] != "ideal" or loop["estimator"]["kind"] != "ideal":
        raise NotImplementedError("peers implement the paper's loop (ideal sensing, FCTS or FC) only")
    if c["mode"] != 0:
        raise NotImplementedError("peers implement the speed mode (paper-speed) only")
    L = v["lf_m"] + v["lr_m"]
    vals = dict(
        m=v["m_kg"], lf=v["lf_m"], lr=v["lr_m"], h_cg=v["h_cg_m"], h_a=v["h_a_m"], cd=v["cd"], area=v["area_m2"],
        rho=v["rho_kgpm3"], g=v["g_mps2"], r=v["r_w_m"], J=v["J_w_kgm2"], f_roll=v["f_roll"],
        v_roll_eps=v["v_roll_eps_mps"], v_slip_eps=v["v_slip_eps_mps"], B_f=v["B_f"], C_f=v["C_f"], D_f=v["D_f"],
        B_r=v["B_r"], C_r=v["C_r"], D_r=v["D_r"],
        inv_L=1.0 / L, c_lt=v["m_kg"] * v["h_cg_m"] / L, ka=0.5 * v["rho_kgpm3"] * v["cd"] * v["area_m2"],
        inv_J=1.0 / v["J_w_kgm2"], inv_vroll=1.0 / v["v_roll_eps_mps"], wn2=pt["omega_n_radps"] ** 2,
        two_zw=2.0 * pt["zeta"] * pt["omega_n_radps"],
        T_max=act["T_max_Nm"], T_min=act["T_min_Nm"], w_max=act["omega_max_radps"],
        kind=0 if c["kind"] == "fcts" else 1, mode=c["mode"], fz_source=c["fz_source"],
        mu_usable=c.get("mu_usable", config["mu_usable"]), K=c.get("K_mps2", 0.0),
        e_scale=c["e_scale"], m_c=c["m_kg"], r_c=c["r_w_m"], J_c=c["J_w_kgm2"], froll_c=c["f_roll"],
        vroll_c=c["v_roll_eps_mps"], g_c=c["g_mps2"], lf_c=c["lf_m"], lr_c=c["lr_m"], h_c=c["h_cg_m"],
        dt=config["dt_s"], steady_init=config["torque_steady_init"],
    )
    return np.array([float(vals[n]) for n in P_NAMES])


def sampled_rows(c) -> np.ndarray:
    """(7, n+1) per-tick rows of a compiled scenario: its knots evaluated by the core on the tick
    grid (``Compiled.sampled()``, grade with the scenario's offset included)."""
    s = c.sampled()
    prof = np.ascontiguousarray(np.vstack([np.asarray(s[k], dtype=float) for k in PROF_KEYS]))
    if not np.all(np.isfinite(prof)):
        bad = [k for i, k in enumerate(PROF_KEYS) if not np.all(np.isfinite(prof[i]))]
        raise NotImplementedError(f"peers take signals in time only ({', '.join(bad)} placed by position)")
    return prof


def problem_from_compiled(c) -> Problem:
    """Build a :class:`Problem` from ``onepedal.compile.compile_scenario(...)`` (the exact C inputs)."""
    prof = sampled_rows(c)
    return Problem(param_vector(c.vehicle, c.powertrain, c.loop, c.config), prof, 0.0,
                   np.asarray(c.x0, dtype=float).copy(), int(c.config["n_steps"]),
                   extra={"scenario_grade_offset_rad": float(c.profiles["grade_offset_rad"])})


def references_for_v0(sc, v0, controller: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Reference rows (x_ref, v_ref, a_ref) for runs with initial speeds ``v0``: the scenario compiled
    with each distinct ``initial.v0`` (an acceleration reference starts at v0) and sampled by the core.
    Returns ``(REF, gi)``: REF of shape (G, 3, n+1) for the G distinct values, gi the group of each run."""
    from onepedal.compile import compile_scenario
    from onepedal.scenario import load_scenario

    v0 = np.asarray(v0, dtype=float)
    if sc.reference.kind != "acceleration":  # the reference does not depend on v0
        c = compile_scenario(sc, controller=controller, trace=False)
        return sampled_rows(c)[None, :3].copy(), np.zeros(len(v0), dtype=np.int64)
    uniq, gi = np.unique(v0, return_inverse=True)
    c0 = compile_scenario(sc, controller=controller, trace=False)
    REF = np.empty((len(uniq), 3, int(c0.config["n_steps"]) + 1))
    for j, v in enumerate(uniq):
        c = compile_scenario(load_scenario(sc, {"initial.v0": float(v)}), controller=controller, trace=False)
        REF[j] = sampled_rows(c)[:3]
    return REF, gi.reshape(-1).astype(np.int64)


# Dormand-Prince 5(4) tableau (as scipy.integrate.RK45); row 6 = 5th-order weights (FSAL)
DP_A = np.array([
    [0, 0, 0, 0, 0, 0, 0],
    [1 / 5, 0, 0, 0, 0, 0, 0],
    [3 / 40, 9 / 40, 0, 0, 0, 0, 0],
    [44 / 45, -56 / 15, 32 / 9, 0, 0, 0, 0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0, 0, 0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0, 0],
    [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0],
])
#: error weights b5 - b4
DP_E = np.array([71 / 57600, 0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])

# ----------------------------------------------------------------------------- model (written once)

def _make(jit):
    """Scalar model functions; ``jit`` is identity (plain Python) or numba.njit."""

    @jit
    def slip(vrw, v, eps):
        # op_tire_slip: (v_rw - v) / sqrt(max(v_rw^2, v^2) + eps^2)
        a2 = vrw * vrw
        b2 = v * v
        den = math.sqrt((a2 if a2 >= b2 else b2) + eps * eps)
        return (vrw - v) / den

    @jit
    def smooth_sign(u):
        # op_smooth_sign: u / sqrt(1 + u^2)
        return u / math.sqrt(1.0 + u * u)

    @jit
    def forces(p, v, wf, wr, sth, cth, wind, aero, mus):
        """Plant algebra of op_plant_deriv: (a, Fxf, Fxr, Fzf, Fzr, muf, Fa, Rf, Rr)."""
        m = p[I_M]
        g = p[I_G]
        r = p[I_R]
        sf = slip(r * wf, v, p[I_VSLIP])
        sr = slip(r * wr, v, p[I_VSLIP])
        muf = p[I_DF] * mus * math.sin(p[I_CF] * math.atan(p[I_BF] * sf))   # Eq. 7
        mur = p[I_DR] * mus * math.sin(p[I_CR] * math.atan(p[I_BR] * sr))
        va = v + wind
        Fa = p[I_KA] * aero * va * abs(va)                                    # Eq. 2
        Af = (-m * p[I_H] * g * sth - Fa * p[I_HA] + m * g * p[I_LR] * cth) * p[I_INVL]
        Ar = (m * p[I_H] * g * sth + Fa * p[I_HA] + m * g * p[I_LF] * cth) * p[I_INVL]
        W = m * g * sth + Fa
        N = muf * Af + mur * Ar - W
        Dn = m + (muf - mur) * p[I_CLT]
        a = N / Dn                                                            # closed-form dv/dt
        Fzf = Af - p[I_CLT] * a
        Fzr = Ar + p[I_CLT] * a
        Fxf = muf * Fzf
        Fxr = mur * Fzr
        kroll = r * p[I_FROLL] * cth
        Rf = kroll * Fzf * smooth_sign(r * wf * p[I_INVVROLL])
        Rr = kroll * Fzr * smooth_sign(r * wr * p[I_INVVROLL])
        return a, Fxf, Fxr, Fzf, Fzr, muf, Fa, Rf, Rr

    @jit
    def deriv(p, y0, y1, y2, y3, y4, y5, Treq, sth, cth, wind, aero, mus):
        """Right-hand side for y = [x, v, omega_f, omega_r, T, dT] (powertrain as ODE states)."""
        a, Fxf, Fxr, Fzf, Fzr, muf, Fa, Rf, Rr = forces(p, y1, y2, y3, sth, cth, wind, aero, mus)
        r = p[I_R]
        return (y1, a, (y4 - r * Fxf - Rf) * p[I_INVJ], (-r * Fxr - Rr) * p[I_INVJ], y5,
                p[I_WN2] * (Treq - y4) - p[I_TWOZW] * y5)

    @jit
    def control(p, x, v, wf, grade, Fa, Fxr, Fzf, xr, vr, ar):
        """op_fcts_step / op_fc_step (speed mode) + op_torque_limit: returns (T_req limited, e = v - v_ref)."""
        m = p[I_MC]
        Fz = Fzf
        if p[I_FZS] == 1.0:
            L = p[I_LFC] + p[I_LRC]
            Fz = m * p[I_GC] * (p[I_LRC] * math.cos(grade) - p[I_HC] * math.sin(grade)) / L
        F = -Fxr + Fa + m * p[I_GC] * math.sin(grade) + m * ar
        Fmax = p[I_MU] * (Fz if Fz > 0.0 else 0.0)
        ev = v - vr
        e = ev / p[I_ESC]
        if p[I_KIND] == 0.0:            # FCTS, Eq. 29 with the stable sign
            aF = abs(F)
            if aF > Fmax:
                Fxf = Fmax if F > 0.0 else (-Fmax if F < 0.0 else 0.0)
            else:
                Fxf = F - (Fmax - aF) * math.tanh(e)
        else:                            # FC, Eq. 12
            Fxf = F - m * p[I_K] * math.tanh(e)
        a_cmd = ar + (Fxf - F) / m
        u = p[I_RC] * wf / p[I_VROLLC]
        s = u / math.sqrt(1.0 + u * u)
        T = (p[I_JC] * a_cmd / p[I_RC] + p[I_RC] * Fxf
             + p[I_RC] * p[I_FROLLC] * Fz * math.cos(grade) * s)          # wheel inverse dynamics
        # op_torque_limit (actuator stage torque-limit)
        hi = p[I_TMAX]
        lo = p[I_TMIN]
        w = abs(wf)
        band = 0.1 * p[I_WMAX]
        if w > p[I_WMAX] - band:
            f = (p[I_WMAX] - w) / band
            if f < 0.0:
                f = 0.0
            if wf > 0.0:
                hi *= f
            else:
                lo *= f
        if T > hi:
            T = hi
        elif T < lo:
            T = lo
        return T, ev

    @jit
    def rk4_tick(p, y, Treq, sth, cth, wind, aero, mus, h, nsub):
        """nsub classical RK4 steps of size h over one tick, in place on y (tuple-free, scalar)."""
        y0 = y[0]; y1 = y[1]; y2 = y[2]; y3 = y[3]; y4 = y[4]; y5 = y[5]
        for _ in range(nsub):
            k1 = deriv(p, y0, y1, y2, y3, y4, y5, Treq, sth, cth, wind, aero, mus)
            h2 = 0.5 * h
            k2 = deriv(p, y0 + h2 * k1[0], y1 + h2 * k1[1], y2 + h2 * k1[2], y3 + h2 * k1[3], y4 + h2 * k1[4],
                       y5 + h2 * k1[5], Treq, sth, cth, wind, aero, mus)
            k3 = deriv(p, y0 + h2 * k2[0], y1 + h2 * k2[1], y2 + h2 * k2[2], y3 + h2 * k2[3], y4 + h2 * k2[4],
                       y5 + h2 * k2[5], Treq, sth, cth, wind, aero, mus)
            k4 = deriv(p, y0 + h * k3[0], y1 + h * k3[1], y2 + h * k3[2], y3 + h * k3[3], y4 + h * k3[4],
                       y5 + h * k3[5], Treq, sth, cth, wind, aero, mus)
            h6 = h / 6.0
            y0 += h6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            y1 += h6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            y2 += h6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            y3 += h6 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
            y4 += h6 * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
            y5 += h6 * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
        y[0] = y0; y[1] = y1; y[2] = y2; y[3] = y3; y[4] = y4; y[5] = y5

    @jit
    def dopri_tick(p, y, Treq, sth, cth, wind, aero, mus, dt, h, rtol, atol, K, ys):
        """Dormand-Prince 5(4) with the usual step control (as scipy RK45: RMS error norm,
        safety 0.9, factor in [0.2, 10]) over one tick, in place on y; returns
        (next step proposal, accepted steps)."""
        d = deriv(p, y[0], y[1], y[2], y[3], y[4], y[5], Treq, sth, cth, wind, aero, mus)
        for i in range(6):
            K[0, i] = d[i]
        t = 0.0
        nacc = 0
        h_next = h
        for _ in range(100000):
            if t >= dt * (1.0 - 1e-12):
                break
            hh = h_next if t + h_next < dt else dt - t
            for s in range(1, 7):
                for i in range(6):
                    acc = 0.0
                    for j in range(s):
                        acc += DP_A[s, j] * K[j, i]
                    ys[i] = y[i] + hh * acc
                d = deriv(p, ys[0], ys[1], ys[2], ys[3], ys[4], ys[5], Treq, sth, cth, wind, aero, mus)
                for i in range(6):
                    K[s, i] = d[i]
            en = 0.0
            for i in range(6):
                ei = 0.0
                for j in range(7):
                    ei += DP_E[j] * K[j, i]
                ay = abs(y[i])
                an = abs(ys[i])
                sc = atol + rtol * (ay if ay > an else an)
                q = hh * ei / sc
                en += q * q
            en = math.sqrt(en / 6.0)
            if en <= 1.0:
                t += hh
                nacc += 1
                for i in range(6):
                    y[i] = ys[i]
                    K[0, i] = K[6, i]
                fac = 10.0 if en == 0.0 else min(10.0, 0.9 * en ** -0.2)
                if hh == h_next:
                    h_next = hh * fac
            else:
                h_next = hh * max(0.2, 0.9 * en ** -0.2)
        return h_next, nacc

    @jit
    def run_loop(p, ref, env, grade_off, x0, n_steps, method, nsub, rtol, atol, out):
        """Whole closed-loop run; ref: (3, n+1) rows x_ref, v_ref, a_ref; env: (4, n+1) rows grade,
        wind, aero factor, friction scale (PROF_KEYS). method 0: fixed-step RK4 (nsub steps per tick),
        1: adaptive Dormand-Prince (rtol, atol). Metrics into out[0:8]: 5 metrics of METRIC_KEYS,
        status (0 ok, 1 non-finite), ticks reached, plant steps."""
        dt = p[I_DT]
        h = dt / nsub
        y = np.empty(6)
        K = np.empty((7, 6))
        ys = np.empty(6)
        for i in range(6):
            y[i] = x0[i]
        y[2] = y[1] / p[I_R]
        y[3] = y[1] / p[I_R]
        Treq = 0.0
        ie = 0.0; iT = 0.0; iP = 0.0; maxe = 0.0; peakmu = 0.0
        pe = 0.0; pT = 0.0; pP = 0.0
        status = 0.0
        kk = 0
        steps = 0
        hprop = dt
        for k in range(n_steps + 1):
            grade = env[0, k] + grade_off
            sth = math.sin(grade)
            cth = math.cos(grade)
            wind = env[1, k]
            aero = env[2, k]
            mus = env[3, k]
            a, Fxf, Fxr, Fzf, Fzr, muf, Fa, Rf, Rr = forces(p, y[1], y[2], y[3], sth, cth, wind, aero, mus)
            if not (math.isfinite(a) and math.isfinite(y[1]) and math.isfinite(y[2])):
                status = 1.0
                break
            Treq, e = control(p, y[0], y[1], y[2], grade, Fa, Fxr, Fzf, ref[0, k], ref[1, k], ref[2, k])
            if k == 0 and p[I_STEADY] != 0.0:
                y[4] = Treq
                y[5] = 0.0
            ce = abs(e)
            cT = abs(y[4])
            cP = abs(y[4] * y[2])
            if k > 0:
                ie += 0.5 * dt * (pe + ce)
                iT += 0.5 * dt * (pT + cT)
                iP += 0.5 * dt * (pP + cP)
            pe = ce; pT = cT; pP = cP
            if ce > maxe:
                maxe = ce
            if abs(muf) > peakmu:
                peakmu = abs(muf)
            kk = k
            if k == n_steps:
                break
            if method == 0:
                rk4_tick(p, y, Treq, sth, cth, wind, aero, mus, h, nsub)
                steps += nsub
            else:
                hprop, nacc = dopri_tick(p, y, Treq, sth, cth, wind, aero, mus, dt, hprop, rtol, atol, K, ys)
                steps += nacc
        out[0] = ie; out[1] = iT; out[2] = iP; out[3] = maxe; out[4] = peakmu; out[5] = status; out[6] = kk
        out[7] = steps

    return dict(slip=slip, smooth_sign=smooth_sign, forces=forces, deriv=deriv, control=control,
                rk4_tick=rk4_tick, dopri_tick=dopri_tick, run_loop=run_loop)


PY = _make(lambda f: f)


# ----------------------------------------------------------------------------- tick loop for per-tick solvers

class PeerTimeout(RuntimeError):
    """A peer run went past its deadline (the benchmark gives up on that setting)."""


def run_ticks(prob: Problem, integrate_tick, deadline: float | None = None) -> dict:
    """Closed loop of op_sim_run with ``integrate_tick(y, Treq, env, dt) -> y_new`` doing the plant
    over one tick (env = (sin, cos, wind, aero, mu_scale) held). Returns the metrics dict.
    ``deadline`` (time.perf_counter() value) aborts a run that takes too long."""
    import time

    p = prob.ptuple()
    forces, control = PY["forces"], PY["control"]
    prof = prob.prof
    xr_, vr_, ar_, gr_, wi_, af_, mu_ = (prof[i].tolist() for i in range(7))
    dt = p[I_DT]
    y = [float(v) for v in prob.x0]
    y[2] = y[1] / p[I_R]
    y[3] = y[1] / p[I_R]
    ie = iT = iP = maxe = peakmu = 0.0
    pe = pT = pP = 0.0
    status = "ok"
    goff = prob.grade_offset
    n = prob.n_steps
    for k in range(n + 1):
        t = k * dt
        grade = gr_[k] + goff
        env = (math.sin(grade), math.cos(grade), wi_[k], af_[k], mu_[k])
        a, Fxf, Fxr, Fzf, Fzr, muf, Fa, Rf, Rr = forces(p, y[1], y[2], y[3], *env)
        if not (math.isfinite(a) and all(math.isfinite(v) for v in y)):
            status = "nonfinite"
            break
        Treq, e = control(p, y[0], y[1], y[2], grade, Fa, Fxr, Fzf, xr_[k], vr_[k], ar_[k])
        if k == 0 and p[I_STEADY] != 0.0:
            y[4] = Treq
            y[5] = 0.0
        ce, cT, cP = abs(e), abs(y[4]), abs(y[4] * y[2])
        if k > 0:
            ie += 0.5 * dt * (pe + ce)
            iT += 0.5 * dt * (pT + cT)
            iP += 0.5 * dt * (pP + cP)
        pe, pT, pP = ce, cT, cP
        maxe = max(maxe, ce)
        peakmu = max(peakmu, abs(muf))
        if k == n:
            break
        y = integrate_tick(y, Treq, env, dt)
        if deadline is not None and (k & 255) == 0 and time.perf_counter() > deadline:
            raise PeerTimeout(f"gave up at t = {t:g} s")
    return dict(zip(METRIC_KEYS, (ie, iT, iP, maxe, peakmu)), status=status)


def _py_rhs(p):
    deriv = PY["deriv"]

    def f(t, y, Treq, sth, cth, wind, aero, mus):
        y0, y1, y2, y3, y4, y5 = y.tolist()
        return deriv(p, y0, y1, y2, y3, y4, y5, Treq, sth, cth, wind, aero, mus)

    return f


# ----------------------------------------------------------------------------- SciPy peers

def scipy_solve_ivp(prob: Problem, method: str = "RK45", rtol: float = 1e-6, atol: float = 1e-8,
                    max_step: float | None = None, deadline: float | None = None) -> dict:
    """``scipy.integrate.solve_ivp`` restarted at every tick (the request changes at each tick)."""
    from scipy.integrate import solve_ivp

    p = prob.ptuple()
    f = _py_rhs(p)
    kw = dict(method=method, rtol=rtol, atol=atol)
    if max_step is not None:
        kw["max_step"] = max_step

    def tick(y, Treq, env, dt):
        sol = solve_ivp(f, (0.0, dt), y, args=(Treq,) + env, **kw)
        if sol.status < 0:
            raise RuntimeError(sol.message)
        return sol.y[:, -1].tolist()

    return run_ticks(prob, tick, deadline)


def scipy_odeint(prob: Problem, rtol: float = 1e-6, atol: float = 1e-8, deadline: float | None = None) -> dict:
    """``scipy.integrate.odeint`` (LSODA of ODEPACK) restarted at every tick."""
    from scipy.integrate import odeint

    p = prob.ptuple()
    f = _py_rhs(p)
    tt = np.array([0.0, prob.dt])

    def tick(y, Treq, env, dt):
        out = odeint(f, y, tt, args=(Treq,) + env, rtol=rtol, atol=atol, tfirst=True, mxstep=100000)
        return out[-1].tolist()

    return run_ticks(prob, tick, deadline)


# ----------------------------------------------------------------------------- CasADi peer

def _casadi_rhs(ca, p, y, u):
    """The same right-hand side, symbolic (CasADi SX); u = [Treq, sin, cos, wind, aero, mu_scale]."""
    Treq, sth, cth, wind, aero, mus = (u[i] for i in range(6))
    x, v, wf, wr, T, dT = (y[i] for i in range(6))
    m, g, r = p[I_M], p[I_G], p[I_R]

    def slip(vrw, vv):
        return (vrw - vv) / ca.sqrt(ca.fmax(vrw * vrw, vv * vv) + p[I_VSLIP] ** 2)

    sf = slip(r * wf, v)
    sr = slip(r * wr, v)
    muf = p[I_DF] * mus * ca.sin(p[I_CF] * ca.atan(p[I_BF] * sf))
    mur = p[I_DR] * mus * ca.sin(p[I_CR] * ca.atan(p[I_BR] * sr))
    va = v + wind
    Fa = p[I_KA] * aero * va * ca.fabs(va)
    Af = (-m * p[I_H] * g * sth - Fa * p[I_HA] + m * g * p[I_LR] * cth) * p[I_INVL]
    Ar = (m * p[I_H] * g * sth + Fa * p[I_HA] + m * g * p[I_LF] * cth) * p[I_INVL]
    N = muf * Af + mur * Ar - (m * g * sth + Fa)
    a = N / (m + (muf - mur) * p[I_CLT])
    Fzf = Af - p[I_CLT] * a
    Fzr = Ar + p[I_CLT] * a
    kroll = r * p[I_FROLL] * cth
    uf = r * wf * p[I_INVVROLL]
    ur = r * wr * p[I_INVVROLL]
    Rf = kroll * Fzf * uf / ca.sqrt(1 + uf * uf)
    Rr = kroll * Fzr * ur / ca.sqrt(1 + ur * ur)
    return ca.vertcat(v, a, (T - r * muf * Fzf - Rf) * p[I_INVJ], (-r * mur * Fzr - Rr) * p[I_INVJ], dT,
                      p[I_WN2] * (Treq - T) - p[I_TWOZW] * dT)


def casadi_integrator(prob: Problem, rtol: float = 1e-8, atol: float = 1e-10):
    """CVODES integrator over one tick (built once; parameters of the problem baked in)."""
    import casadi as ca

    p = prob.ptuple()
    y = ca.SX.sym("y", 6)
    u = ca.SX.sym("u", 6)
    ode = _casadi_rhs(ca, p, y, u)
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 100000}
    return ca.integrator("tick", "cvodes", {"x": y, "p": u, "ode": ode}, 0.0, prob.dt, opts)


def casadi_cvodes(prob: Problem, rtol: float = 1e-8, atol: float = 1e-10, F=None,
                  deadline: float | None = None) -> dict:
    """CasADi ``integrator('cvodes')`` called once per tick (BDF with AD Jacobian)."""
    F = F or casadi_integrator(prob, rtol, atol)

    def tick(y, Treq, env, dt):
        return F(x0=y, p=[Treq, *env])["xf"].full().ravel().tolist()

    return run_ticks(prob, tick, deadline)


# ----------------------------------------------------------------------------- numba peer

_NB = None


def numba_funcs():
    """The jitted model (compiled on first use; compile time is reported, not timed)."""
    global _NB
    if _NB is None:
        import numba

        nb = _make(numba.njit(cache=False))
        run_loop = nb["run_loop"]

        @numba.njit(parallel=True, cache=False)
        def run_batch(P, REF, gi, env, grade_off, X0, n_steps, method, nsub, rtol, atol, OUT):
            for i in numba.prange(P.shape[0]):
                run_loop(P[i], REF[gi[i]], env, grade_off[i], X0[i], n_steps, method, nsub, rtol, atol, OUT[i])

        nb["run_batch"] = run_batch
        _NB = nb
    return _NB


def _nb_result(out) -> dict:
    d = dict(zip(METRIC_KEYS, out[:5].tolist()))
    d.update(status="ok" if out[5] == 0 else "nonfinite", plant_steps=float(out[7]))
    return d


def numba_rk4(prob: Problem, nsub: int = 2) -> dict:
    """Whole run in one jitted call, classical RK4 with ``nsub`` fixed steps per tick (h = dt/nsub)."""
    out = np.zeros(8)
    numba_funcs()["run_loop"](prob.p, prob.prof[:3], prob.prof[3:], prob.grade_offset, prob.x0, prob.n_steps,
                              0, nsub, 0.0, 0.0, out)
    return _nb_result(out)


def numba_dopri(prob: Problem, rtol: float = 1e-6, atol: float = 1e-8) -> dict:
    """Whole run in one jitted call, adaptive Dormand-Prince 5(4) restarted per tick (step carried over)."""
    out = np.zeros(8)
    numba_funcs()["run_loop"](prob.p, prob.prof[:3], prob.prof[3:], prob.grade_offset, prob.x0, prob.n_steps,
                              1, 1, rtol, atol, out)
    return _nb_result(out)


def numba_batch(P, REF, gi, env, grade_off, X0, n_steps, method: str = "rk4", nsub: int = 2,
                rtol: float = 1e-6, atol: float = 1e-8) -> np.ndarray:
    """Batch parallel over runs (numba.prange): run i uses the reference rows REF[gi[i]] (one per
    distinct initial speed, :func:`references_for_v0`) and the shared environment rows ``env``
    (prof[3:]). Returns (N, 8) as run_loop."""
    out = np.zeros((P.shape[0], 8))
    numba_funcs()["run_batch"](np.ascontiguousarray(P), REF, np.ascontiguousarray(gi, dtype=np.int64),
                               np.ascontiguousarray(env), np.ascontiguousarray(grade_off, dtype=float),
                               np.ascontiguousarray(X0), n_steps, 0 if method == "rk4" else 1, nsub, rtol, atol, out)
    return out


# ----------------------------------------------------------------------------- batch parameters

def batch_params(base: Problem, mass: np.ndarray, D: np.ndarray, grade_offset_rad: np.ndarray, v0: np.ndarray):
    """Per-run parameter rows as the scenario overrides set them: vehicle.mass sets the plant mass
    and the controller's model mass (model_mass_factor = 1 kept as the ratio), tire.D sets D of
    both axles, road.grade_offset replaces the scenario's grade offset, initial.v0 sets the initial
    speed (the reference of each v0 comes from :func:`references_for_v0`). Returns (P, goff, X0),
    goff added to the base's grade row (which holds the scenario's own offset)."""
    n = len(mass)
    P = np.repeat(base.p[None, :], n, axis=0)
    P[:, I_M] = mass
    P[:, I_MC] = mass * (base.p[I_MC] / base.p[I_M])
    P[:, I_CLT] = mass * base.p[I_H] * base.p[I_INVL]
    P[:, I_DF] = D
    P[:, I_DR] = D
    X0 = np.repeat(base.x0[None, :], n, axis=0)
    X0[:, 1] = v0
    goff = np.asarray(grade_offset_rad, float) - base.extra.get("scenario_grade_offset_rad", 0.0) + base.grade_offset
    return P, goff, X0


def subproblem(base: Problem, P, goff, X0, REF, gi, i) -> Problem:
    """Run i of a batch as a single :class:`Problem` (its own reference rows, the shared environment)."""
    prof = base.prof.copy()
    prof[:3] = REF[gi[i]]
    return Problem(P[i].copy(), prof, float(goff[i]), X0[i].copy(), base.n_steps, extra=dict(base.extra))
