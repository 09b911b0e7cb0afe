"""Model predictive control with the friction constraint, solved by OSQP: a baseline on the slower path.

The law (docs/model.md, "Baselines: MPC") predicts the car over ``horizon`` seconds with a linear model
(point mass with the front wheel's inertia, the powertrain lag of Eq. 10, the resistances the estimator
reports held over the horizon) and asks, every controller tick, for the torque request sequence that
minimises the tracking error and the request's rate, subject to

* the torque range ``[powertrain.torque_min, powertrain.torque_max]`` and a rate limit on the request;
* the friction constraint ``abs(F_xf) <= mu_usable F_zf`` (in a curve the friction it leaves, ``MPC.mu_left``) on the predicted torque, with the front force and
  load affine in it (Eq. 3 with the wheel following the car, Eqs 4-5 with the load transfer of the
  predicted acceleration), softened by slack variables with an exact penalty so that a state the lag
  cannot leave in time keeps the problem feasible.

The QP is sparse (states and inputs as variables) with fixed matrices; only vectors change between ticks
(initial state, resistances, bounds, reference), so OSQP warm-starts from the previous solution. OSQP
(Stellato et al. 2020) is chosen because it is the well-kept open QP solver whose embedded code generation
gives a static-memory, division-free C solver for a fixed sparsity pattern (vector updates only): what an
ECU would run. The core's stages are C without a heap; this law runs through the Python controller
protocol (``onepedal.protocol``), the documented slower path, and measures its own solve time per tick.
"""
from __future__ import annotations

import math
import time
from typing import Any, Mapping

import numpy as np

from .scenario import load_scenario

__all__ = ["MPC", "MPC_DEFAULTS"]

#: Tuning of the MPC: name -> (default, unit, lo, hi, source). The weights are those of the documented
#: tuning procedure (tools/tune_baselines.py, docs/model.md "Baselines: tuning").
MPC_DEFAULTS: dict[str, tuple[float, str, float, float, str]] = {
    "horizon": (1.0, "s", 0.1, 10.0, "the minimum horizon asked of the baseline (1 s): seven times the powertrain's settling"),
    "step": (0.05, "s", 0.005, 1.0, "assumption: 20 prediction steps over the horizon, five controller ticks each"),
    "q": (1.0, "1/(m/s)^2 or 1/m^2", 0.0, 1e6, "the scale of the cost: the tracking error's weight is 1"),
    "r_rate": (1e-8, "1/(N*m)^2", 0.0, 1.0, "tools/tune_baselines.py (training set, docs/model.md)"),
    "q_v_position": (0.1, "1/(m/s)^2", 0.0, 1e6, "tools/tune_baselines.py (position mode: the speed error's weight; "
                     "the least of the grid 0.1, 0.5, 2)"),
    "rate_max": (2.5e4, "N*m/s", 1.0, 1e7, "assumption: the full torque range in 0.1-0.2 s, an inverter's torque slew"),
    "slack_weight": (1e3, "1/N", 0.0, 1e9, "assumption: an exact penalty, far above the tracking cost's gradient"),
}


class MPC:
    """Linear MPC of the longitudinal car with the friction constraint, solved by OSQP each tick.

    Parameters
    ----------
    scenario : Scenario, str or Mapping
        The run's scenario (its vehicle, tire, powertrain and controller tables give the model).
    **tuning : float
        Tuning keywords, each of ``MPC_DEFAULTS`` (with its unit, range and source); an unknown one is
        refused: ``horizon`` prediction horizon [s], ``step`` prediction step [s], ``q`` weight of the
        tracking error, ``r_rate`` weight of the request's change per step [1/(N m)^2], ``q_v_position``
        weight of the speed error in position mode, ``rate_max`` rate limit of the request [N m/s],
        ``slack_weight`` penalty on the friction constraint's slack [1/N].

    Notes
    -----
    The model is the controller's nominal one (``controller.model_mass_factor`` applies, as for the C
    laws); the resistances (``-F_xr + F_a + m g sin(grade)`` and the front's rolling resistance) are those
    the estimator reports at the tick, held over the horizon; the reference is extrapolated with its
    acceleration (no preview, as the C laws). ``solve_times`` holds the seconds of every OSQP solve.
    """

    def __init__(self, scenario: Any, **tuning: float):
        try:
            import osqp  # noqa: F401
        except ImportError as exc:  # pragma: no cover - the test extra installs it
            raise ImportError("the MPC baseline needs OSQP: pip install 'onepedal[mpc]' (or 'onepedal[all]')") from exc
        sc = scenario if hasattr(scenario, "vehicle") else load_scenario(scenario)
        if sc.powertrain.layout == "awd":
            # its prediction model is one motor on one axle: a motor on each axle is not in it
            raise ValueError(f"the MPC baseline models one driven axle (powertrain.layout = 'fwd' or 'rwd'); "
                             f"{sc.name} has powertrain.layout = 'awd'")
        unknown = sorted(set(tuning) - set(MPC_DEFAULTS))
        if unknown:
            raise ValueError(f"unknown MPC setting(s) {', '.join(unknown)} (one of {', '.join(MPC_DEFAULTS)})")
        self.tuning = {}
        for name, (default, unit, lo, hi, _src) in MPC_DEFAULTS.items():
            v = float(tuning.get(name, default))
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"MPC {name} = {v!r} {unit} is outside the allowed range [{lo:g}, {hi:g}] {unit}")
            self.tuning[name] = v
        self.sc = sc
        veh, pt, ctl = sc.vehicle, sc.powertrain, sc.controller
        self.position = sc.mode == "position"
        self.m = veh.mass * ctl.model_mass_factor
        self.r, self.J, self.g = veh.wheel_radius, veh.wheel_inertia, veh.g
        self.f_roll = veh.f_roll
        # load transfer onto the driven axle per unit dv/dt [kg]: the front loses what the rear gains (Eqs 4-5); the
        # loop's axle frame gives the driven axle's load as Fz_f_N, the free axle's force as Fx_r_N
        self.c_lt = self.m * veh.h_cg / (veh.lf + veh.lr) * (-1.0 if sc.powertrain.layout == "rwd" else 1.0)
        self.m_eff = self.m + self.J / self.r ** 2          # the front wheel turns with the car
        self.mu = ctl.mu_usable
        # in a curve the driven tire carries the path's lateral force too (docs/model.md, curves): F_y = m v^2 kappa
        # l / L, l the other axle's distance (l_r for the front), as the C laws count it (controller.lateral)
        self.lateral = bool(ctl.lateral)
        L = veh.lf + veh.lr
        self.ky = self.m * (veh.lf if sc.powertrain.layout == "rwd" else veh.lr) / L
        self.T_lo, self.T_hi = pt.torque_min, pt.torque_max
        self.wn, self.zeta = pt.omega_n, pt.zeta
        h = self.tuning["step"]
        self.S = 1000.0  # N m per QP torque unit
        self.N = max(1, int(round(self.tuning["horizon"] / h)))
        self.h = h
        self.solve_times: list[float] = []
        self._build()
        self.reset()

    # -- the QP ---------------------------------------------------------------------------------------
    def _build(self) -> None:
        """Exact ZOH discretisation of [x, v, T, dT] and the sparse QP's fixed matrices."""
        import osqp
        import scipy.linalg as sla
        import scipy.sparse as sp

        wn, z, h, N = self.wn, self.zeta, self.h, self.N
        S = self.S  # torques in kN m inside the QP: its numbers stay of order one
        # x' = v, v' = T / (r m_eff) - W / m_eff, T' = dT, dT' = wn^2 (u - T) - 2 z wn dT; W [kN] enters as an input
        Ac = np.array([[0, 1, 0, 0], [0, 0, S / (self.r * self.m_eff), 0], [0, 0, 0, 1], [0, 0, -wn * wn, -2 * z * wn]],
                      dtype=float)
        Bc = np.array([[0, 0], [0, -S / self.m_eff], [0, 0], [wn * wn, 0]], dtype=float)  # columns: u, W
        M = np.zeros((6, 6))
        M[:4, :4], M[:4, 4:] = Ac * h, Bc * h
        E = sla.expm(M)
        self.Ad, self.Bu, self.Bw = E[:4, :4], E[:4, 4], E[:4, 5]
        nx = 4
        self.nx = nx
        nX, nU, nS = (N + 1) * nx, N, N  # states, requests, slacks
        self.iU, self.iS = nX, nX + nU
        n = nX + nU + nS
        self.n = n
        # cost: tracking on x or v of steps 1..N, the request's change, the slack
        q, r = self.tuning["q"], self.tuning["r_rate"] * S * S
        Pd = np.zeros(n)
        for k in range(1, N + 1):
            if self.position:
                Pd[k * nx + 0] = q
                Pd[k * nx + 1] = self.tuning["q_v_position"]
            else:
                Pd[k * nx + 1] = q
        D = sp.diags([np.ones(N), -np.ones(N - 1)], [0, -1], shape=(N, N), format="csc")  # u_k - u_{k-1}
        Pu = r * (D.T @ D)
        P = sp.block_diag([sp.diags(Pd[:nX]), Pu, sp.csc_matrix((nS, nS))], format="csc")
        self._Pd = Pd
        # equality: x_0 = x0; x_{k+1} - Ad x_k - Bu u_k = Bw W
        rows = []
        Aeq = sp.lil_matrix(((N + 1) * nx, n))
        for i in range(nx):
            Aeq[i, i] = 1.0
        for k in range(N):
            r0 = (k + 1) * nx
            for i in range(nx):
                Aeq[r0 + i, (k + 1) * nx + i] = 1.0
                for j in range(nx):
                    if self.Ad[i, j] != 0.0:
                        Aeq[r0 + i, k * nx + j] = -self.Ad[i, j]
                if self.Bu[i] != 0.0:
                    Aeq[r0 + i, self.iU + k] = -self.Bu[i]
        rows.append(Aeq.tocsc())
        # request range, rate (u_0 - u_prev and u_k - u_{k-1}), friction on T_k (k = 1..N) with slack
        Ir = sp.hstack([sp.csc_matrix((N, nX)), sp.identity(N, format="csc"), sp.csc_matrix((N, nS))], format="csc")
        Rt = sp.hstack([sp.csc_matrix((N, nX)), D, sp.csc_matrix((N, nS))], format="csc")
        Sel = sp.lil_matrix((N, n))
        for k in range(N):
            Sel[k, (k + 1) * nx + 2] = 1.0
        Fhi = (Sel - sp.hstack([sp.csc_matrix((N, nX + nU)), sp.identity(N)])).tocsc()  # T_k - s_k <= hi
        Flo = (Sel + sp.hstack([sp.csc_matrix((N, nX + nU)), sp.identity(N)])).tocsc()  # T_k + s_k >= lo
        Spos = sp.hstack([sp.csc_matrix((N, nX + nU)), sp.identity(N)], format="csc")    # s_k >= 0
        A = sp.vstack(rows + [Ir, Rt, Fhi, Flo, Spos], format="csc")
        self._m_eq = (N + 1) * nx
        self._sl = {"eq": slice(0, self._m_eq)}
        o = self._m_eq
        for name in ("range", "rate", "fhi", "flo", "spos"):
            self._sl[name] = slice(o, o + N)
            o += N
        self._mtot = o
        self._q = np.zeros(n)
        self._q[self.iS:] = self.tuning["slack_weight"] * S  # per kN of slack
        self._l = np.zeros(o)
        self._u = np.zeros(o)
        self._l[self._sl["range"]], self._u[self._sl["range"]] = self.T_lo / S, self.T_hi / S
        self._l[self._sl["spos"]], self._u[self._sl["spos"]] = 0.0, np.inf
        self._l[self._sl["fhi"]] = -np.inf
        self._u[self._sl["flo"]] = np.inf
        self.P, self.A = P, A
        self.solver = osqp.OSQP()
        self.solver.setup(P=P, q=self._q, A=A, l=self._l, u=self._u, verbose=False, warm_starting=True,
                          eps_abs=1e-6, eps_rel=1e-6, polishing=False, max_iter=4000)

    def reset(self) -> None:
        """Before a run: no previous request, no torque history."""
        self._u_prev = None
        self._T_prev = None
        self.solve_times = []
        self.status_counts: dict[str, int] = {}

    # -- one tick -------------------------------------------------------------------------------------
    def torque_bounds(self, k: Mapping[str, Any]) -> tuple[float, float, float, float, float]:
        """The resistances W [N], the torques [T_lo, T_hi] [N m] that ask the driven tire for -+mu_usable of its
        load, and the driven axle's force as dFx T + Fx0, from what the controller knows this tick.

        The driven axle's force F_x = (T - r R)/r - (J/r^2) a and load F_z = Fz - c_lt (a - a_now), a = (T/r - W)/m_eff
        (c_lt negative where the rear is driven: accelerating loads it).

        Parameters
        ----------
        k : Mapping[str, Any]
            What the controller knows this tick (``grade_rad``, ``Fz_f_N``, ``Fx_r_N``, ``Fa_N``, ``a_mps2``).

        Returns
        -------
        tuple of float
            ``(W, T_lo, T_hi, dFx, Fx0)``.
        """
        m, r, g = self.m, self.r, self.g
        th = k["grade_rad"]
        # the resistances the car works against (Eq. 17 without m a_ref) and the driven axle's rolling resistance
        Fzf = k["Fz_f_N"]
        R_f = self.f_roll * Fzf * math.cos(th)
        W = -k["Fx_r_N"] + k["Fa_N"] + m * g * math.sin(th) + R_f
        a_now = k["a_mps2"]
        dA = 1.0 / (r * self.m_eff)
        a0 = -W / self.m_eff
        dFx, Fx0 = 1.0 / r - self.J / r ** 2 * dA, -R_f - self.J / r ** 2 * a0
        dFz, Fz0 = -self.c_lt * dA, Fzf + self.c_lt * (a_now - a0)
        mu = self.mu_left(k)
        T_hi = (mu * Fz0 - Fx0) / (dFx - mu * dFz)       # F_x <= mu F_z
        T_lo = -(mu * Fz0 + Fx0) / (dFx + mu * dFz)      # -F_x <= mu F_z
        return W, T_lo, T_hi, dFx, Fx0

    def mu_left(self, k: Mapping[str, Any]) -> float:
        """The friction a curve leaves along the road at this tick's load, sqrt(mu^2 - (F_y / F_z)^2) [-].

        The friction ellipse of the C laws (``controller.lateral``) at the driven axle's load now, held over the
        horizon as the resistances are; ``mu_usable`` itself on a straight road.

        Parameters
        ----------
        k : Mapping[str, Any]
            What the controller knows this tick (``kappa_1pm``, ``v_mps``, ``Fz_f_N``).

        Returns
        -------
        float
        """
        kap = k.get("kappa_1pm", 0.0)
        if not self.lateral or not kap or not math.isfinite(kap) or k["Fz_f_N"] <= 0.0:
            return self.mu
        uy = self.ky * k["v_mps"] ** 2 * kap / k["Fz_f_N"]
        return math.sqrt(self.mu ** 2 - uy ** 2) if abs(uy) < self.mu else 0.0

    def step(self, inputs: Mapping[str, Any]) -> dict:
        """The request for this tick from what the estimator knows (``onepedal.protocol``).

        Parameters
        ----------
        inputs : Mapping[str, Any]
            What the controller knows this tick (the channels of :mod:`onepedal.protocol`).

        Returns
        -------
        dict
            ``T_req_Nm`` and the diagnostics ``Fmax_N``, ``Fxf_cmd_N``, ``F_N``, ``error``, ``saturated``.
        """
        k = inputs
        m, N, nx, h = self.m, self.N, self.nx, self.h
        dt = k["dt_s"]
        v, x = k["v_mps"], k["x_m"]
        T = k["T_hub_Nm"]
        dT = 0.0 if self._T_prev is None else (T - self._T_prev) / dt  # the torque's rate, from two samples
        self._T_prev = T
        Fzf = k["Fz_f_N"]
        W, T_lo, T_hi, dFx, Fx0 = self.torque_bounds(k)
        mu = self.mu_left(k)
        # vectors of this tick
        l, u, q = self._l, self._u, self._q
        S = self.S
        x0 = np.array([0.0, v, T / S, dT / S])  # position relative to now, torques in kN m
        l[0:nx] = u[0:nx] = x0
        cw = self.Bw * (W / S)
        for i in range(N):
            l[(i + 1) * nx:(i + 2) * nx] = u[(i + 1) * nx:(i + 2) * nx] = cw
        up = (T if self._u_prev is None else self._u_prev) / S
        du = self.tuning["rate_max"] * h / S
        rate = self._sl["rate"]
        l[rate], u[rate] = -du, du
        # the first request changes from the last one by at most rate_max dt (it applies for one tick)
        l[rate.start] = up - self.tuning["rate_max"] * dt / S
        u[rate.start] = up + self.tuning["rate_max"] * dt / S
        u[self._sl["fhi"]] = T_hi / S
        l[self._sl["flo"]] = T_lo / S
        tk = h * np.arange(1, N + 1)
        a_ref = k["a_ref_mps2"]
        v_ref = k["v_ref_mps"] + a_ref * tk
        q[:self.iU] = 0.0
        Pd = self._Pd
        if self.position:
            x_ref = k["x_ref_m"] - x + k["v_ref_mps"] * tk + 0.5 * a_ref * tk ** 2
            q[nx:(N + 1) * nx:nx] = -Pd[nx:(N + 1) * nx:nx] * x_ref
            q[nx + 1:(N + 1) * nx:nx] = -Pd[nx + 1:(N + 1) * nx:nx] * v_ref
        else:
            q[nx + 1:(N + 1) * nx:nx] = -Pd[nx + 1:(N + 1) * nx:nx] * v_ref
        # the request's change from the previous one: r (u_0 - up)^2 -> linear term -2 r up u_0 (P has r u_0^2)
        q[self.iU:self.iS] = 0.0
        q[self.iU] = -self.tuning["r_rate"] * S * S * up
        t0 = time.perf_counter()
        self.solver.update(q=q, l=l, u=u)
        res = self.solver.solve(raise_error=False)
        self.solve_times.append(time.perf_counter() - t0)
        st = str(res.info.status)
        self.status_counts[st] = self.status_counts.get(st, 0) + 1
        z = res.x
        if z is None or not np.all(np.isfinite(z[self.iU:self.iU + 1])):
            u0 = up * S  # no solution: hold the last request (counted in status_counts)
            slack = float("nan")
        else:
            u0 = float(np.clip(z[self.iU] * S, self.T_lo, self.T_hi))
            slack = float(np.max(z[self.iS:])) * S
        self._u_prev = u0
        e = (x - k["x_ref_m"]) if self.position else (v - k["v_ref_mps"])
        Fmax = mu * Fzf
        return {"T_req_Nm": u0, "Fmax_N": Fmax, "Fxf_cmd_N": dFx * u0 + Fx0, "F_N": W + m * a_ref, "error": e,
                "saturated": bool(slack > 1e-3 or u0 >= T_hi - 1e-6 or u0 <= T_lo + 1e-6)}

    def solve_time_stats(self) -> dict:
        """Seconds per OSQP solve over the run: mean, median, 99th percentile, max, and the count."""
        t = np.asarray(self.solve_times)
        if t.size == 0:
            return {"n": 0}
        return {"n": int(t.size), "mean": float(t.mean()), "median": float(np.median(t)),
                "p99": float(np.quantile(t, 0.99)), "max": float(t.max())}
