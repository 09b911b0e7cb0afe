"""Physical invariants of a run, in one place: what must hold for any scenario, controller and tick.

Each invariant is a named check of a finished :class:`~onepedal.Result` (its metrics, and its trace
where it has one at every tick). The same registry serves the tests, ``onepedal run --check`` (a
user's own scenario) and the randomized campaign (:mod:`onepedal.campaign`). A check returns the
sentences of its violations, each naming when and by how much; none means it holds.

>>> import onepedal
>>> rep = onepedal.check(onepedal.simulate("paper-speed"))
>>> rep.ok, "law_bound" in rep.checked, "released_pedal_never_drives" in rep.skipped
(True, True, True)
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .records import time_grid

__all__ = ["Invariant", "INVARIANTS", "CheckReport", "check", "PEAK_SLIP_TIME_PER_CHANGE_S", "RELEASED_PEDAL_MARGIN_MPS"]

#: FCTS with estimated friction and the capacity slip feedback spends at most this long past the tire's peak
#: slip per change of the road's friction (the start of the run counts as one: the prior may be wrong) [s].
#: Measured worst on the built-in friction steps at ticks of 1-20 ms: 0.30 s (docs/model.md).
PEAK_SLIP_TIME_PER_CHANGE_S = 0.4
#: A pedal at or below its coast point never drives above the creep speed plus this margin (the driver stage
#: knows the speed only as the estimator does) [m/s].
RELEASED_PEDAL_MARGIN_MPS = 0.5

_EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class Invariant:
    """One physical invariant of a run.

    Attributes
    ----------
    name : str
        Registry name (``finite``, ``law_bound``).
    doc : str
        What holds, in one sentence.
    fn : callable
        ``fn(result) -> list of str``: the violations (empty: it holds), or None where it does not
        apply to this run (no trace, a run that stopped, a law without a bound).
    """

    name: str
    doc: str
    fn: Callable[[Any], "list[str] | None"]


@dataclass
class CheckReport:
    """The invariants of one run: which applied, which were violated and how.

    Attributes
    ----------
    checked : list of str
        Invariants that applied to the run.
    skipped : list of str
        Invariants that did not apply (no full trace, the run stopped, nothing to check).
    violations : dict
        Invariant name -> list of sentences.
    why_skipped : str
        Why the skipped ones were skipped (no trace at every tick, a run that stopped, nothing to check).
    """

    checked: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    violations: dict = field(default_factory=dict)
    why_skipped: str = "does not apply to this run"

    @property
    def ok(self) -> bool:
        """True when no invariant is violated."""
        return not self.violations

    def lines(self) -> list:
        """One line per invariant: ``ok``, ``skipped`` or each violation."""
        out = []
        for name in INVARIANTS:
            if name in self.violations:
                out += [f"{name}: VIOLATED: {v}" for v in self.violations[name]]
            elif name in self.checked:
                out.append(f"{name}: ok")
            else:
                out.append(f"{name}: skipped ({self.why_skipped})")
        return out

    def __str__(self) -> str:
        return "\n".join(self.lines())


# --------------------------------------------------------------------------- helpers

def _full_trace(r) -> bool:
    """A trace with a row per tick (trace_every 1) from t = 0."""
    tr = r.trace
    if not tr or "t" not in tr or len(tr["t"]) < 2:
        return False
    return (r.scenario.sim.trace_every in (0, 1)) and tr["t"][0] == 0.0


def _where(t: np.ndarray, bad: np.ndarray) -> str:
    i = np.flatnonzero(bad)
    return f"{len(i)} ticks, first at t = {t[i[0]]:.6g} s"


def _trap(y: np.ndarray, dt: float) -> np.ndarray:
    """Cumulative trapezoid on the tick grid, 0 at the first tick."""
    return np.concatenate([[0.0], np.cumsum(0.5 * dt * (y[1:] + y[:-1]))])


# --------------------------------------------------------------------------- the invariants

#: Trace columns of the plant's state and forces: finite on every tick of a run with status ok.
_PLANT_COLUMNS = ("t", "x", "v", "a", "omega_f", "omega_r", "torque", "torque_rate", "Fx_f", "Fx_r", "Fz_f", "Fz_r",
                  "mu_f", "mu_r", "slip_f", "slip_r", "torque_request", "error", "v_hat", "x_hat")


def _finite(r):
    if not r.ok:
        return None
    out = [f"metric {k} = {v!r}" for k, v in r.metrics.items() if not math.isfinite(float(v))]
    for c in _PLANT_COLUMNS:
        if r.trace and c in r.trace:
            bad = ~np.isfinite(r.trace[c])
            if np.any(bad):
                out.append(f"trace column {c} not finite: {_where(r.trace['t'], bad)}")
    return out


def _x_integral_of_v(r):
    if not _full_trace(r):
        return None
    tr, sc = r.trace, r.scenario
    dt, tol = sc.controller.sample_time, sc.sim.tol
    x, v, a = tr["x"], tr["v"], tr["a"]
    # per tick: the trapezoid's error dt^3/12 |a'| (a' from the ticks within two of it: a brake that sticks
    # and slips inside a tick bends a between the ticks), plus what ROS2 differs from the trapezoid by,
    # (gamma - 1/2) dt e_v with its step error e_v <= sim.tol (1 + |v|), plus rounding. e_v is the step
    # control's estimate of the error, not a bound: taken twice (the campaign found 1.13 times it once, near a
    # stop with the friction brakes at a 20 ms tick)
    res = np.diff(x) - 0.5 * dt * (v[1:] + v[:-1])
    da = np.abs(np.diff(a))
    pad = np.r_[0.0, 0.0, da, 0.0, 0.0]
    near = np.max(np.stack([pad[i:i + len(da)] for i in range(5)]), axis=0)
    vmax = np.maximum(np.abs(v[1:]), np.abs(v[:-1]))
    gamma = 1.0 + 1.0 / math.sqrt(2.0)
    bound = (2.0 * (gamma - 0.5) * dt * tol * (1.0 + vmax) + dt * dt / 3.0 * near
             + 8 * _EPS * (np.abs(x[1:]) + np.abs(x[:-1]) + dt * vmax))
    bad = np.abs(res) > bound
    out = []
    if np.any(bad):
        k = int(np.argmax(np.abs(res) / bound))
        out.append(f"x is not the integral of v over the tick at t = {tr['t'][k]:.6g} s: residual {res[k]:.3g} m, "
                   f"bound {bound[k]:.3g} m ({_where(tr['t'][1:], bad)})")
    total = float(np.sum(res))
    if abs(total) > float(np.sum(bound)):
        out.append(f"over the run x - x(0) differs from the integral of v by {total:.3g} m (bound "
                   f"{float(np.sum(bound)):.3g} m)")
    return out


def _x_ref_integral_of_v_ref(r):
    sc = r.scenario
    if not _full_trace(r) or sc.reference.kind in ("position", "pedal"):
        return None
    tr, dt = r.trace, sc.controller.sample_time
    vr, xr = tr["v_ref"], tr["x_ref"]
    if not (np.all(np.isfinite(vr)) and np.all(np.isfinite(xr))):
        return None
    want = xr[0] + _trap(vr, dt)
    # the reference is integrated exactly (op_signal.h); the trapezoid on the ticks errs where the profile
    # bends inside a tick, by at most dt^2 |jump of a_ref| / 8, and where v_ref itself steps, by at most
    # dt (|step| + dt |a_ref|) / 2 (a step: the part of the tick's change of v_ref that its acceleration does
    # not explain; the ramp may go on within the tick before it)
    ar = tr["a_ref"]
    da = np.abs(np.diff(ar))
    amax = np.maximum(np.abs(ar[1:]), np.abs(ar[:-1]))
    step = np.maximum(0.0, np.abs(np.diff(vr)) - dt * np.minimum(np.abs(ar[1:]), np.abs(ar[:-1])))
    per_tick = dt * dt * da / 4.0 + np.where(step > 0.0, dt * (step + dt * amax) / 2.0 * (1 + 1e-9), 0.0)
    tol = np.concatenate([[0.0], np.cumsum(per_tick)]) + 1e-9 * (1.0 + np.abs(xr)) + 1e-9
    bad = np.abs(xr - want) > tol
    if np.any(bad):
        i = int(np.argmax(np.abs(xr - want) - tol))
        return [f"x_ref - x_ref(0) differs from the integral of v_ref by {xr[i] - want[i]:.3g} m at t = "
                f"{tr['t'][i]:.6g} s ({_where(tr['t'], bad)})"]
    return []


def _mu_within_road(r):
    if not r.trace or "mu_f" not in r.trace:
        return None
    tr = r.trace
    peak = r.scenario.tire.D * tr["mu_scale"]  # both axles run the scenario's tire on the same road
    out = []
    # the combined use sqrt(Fx^2 + Fy^2) / Fz counts the curve's lateral force (|mu| on a straight road)
    for c in ("mu_f", "mu_r", "mu_comb_f", "mu_comb_r"):
        if c not in tr:
            continue
        bad = np.abs(tr[c]) > peak * (1 + 1e-12) + 1e-12
        if np.any(bad):
            out.append(f"|{c}| above the road's peak friction D * mu_scale: {_where(tr['t'], bad)}, worst "
                       f"{float(np.max(np.abs(tr[c]) - peak)):.3g} above")
    return out


def _law_bound(r):
    if not r.trace or "Fx_max" not in r.trace:
        return None
    tr = r.trace
    has = np.isfinite(tr["Fx_max"]) & np.isfinite(tr["Fx_f_cmd"])
    if not np.any(has):
        return None  # a law without a friction bound (fc, pid, smc, raw)
    bad = has & (np.abs(tr["Fx_f_cmd"]) > np.abs(tr["Fx_max"]) * (1 + 1e-9) + 1e-9)
    if np.any(bad):
        return [f"the law's command |Fx_f_cmd| above its own bound Fx_max: {_where(tr['t'], bad)}"]
    return []


def _released_pedal_never_drives(r):
    sc = r.scenario
    if not _full_trace(r) or not np.any(np.isfinite(r.trace["pedal"])):
        return None
    tr = r.trace
    # "drives": a torque request beyond the ramp that also asks the tire to push the car. A law that says which
    # tire force it asks for (Fx_f_cmd: FCTS) may add the torque that spins a locked wheel back up (its
    # inertia, no tire force): that is not driving
    t, v, T = tr["t"], tr["v"], tr["torque_request"]
    pushes = np.where(np.isfinite(tr["Fx_f_cmd"]), tr["Fx_f_cmd"] * np.sign(v) > 0.0, True)
    # at or below the coast point (where the map asks for no drive: the deadband's centre, at the speed the
    # driver stage knows, the plant's within the margin); a released pedal is the lowest of these
    d = sc.driver
    v_known = np.where(np.isfinite(tr["v_hat"]), tr["v_hat"], v)
    p0 = d.pedal_map.coast_low + (d.pedal_map.coast_high - d.pedal_map.coast_low) * np.minimum(1.0, np.abs(v_known) / d.pedal_map.coast_speed)
    released = np.isfinite(tr["pedal"]) & (tr["pedal"] <= p0 + 1e-12)
    # above the speed where the map creeps or holds the car against the grade it knows
    fast = np.abs(v) > d.pedal_map.creep_speed + RELEASED_PEDAL_MARGIN_MPS
    if not np.any(released & fast):
        return None
    # the demand may come down from where it was at the release at the map's jerk limit (the tip-out,
    # m r jerk_max per second), never more drive than that ramp: a released pedal never drives beyond it
    rate = sc.vehicle.mass * sc.vehicle.wheel_radius * sc.driver.pedal_map.jerk_max
    start = np.flatnonzero(released & ~np.r_[False, released[:-1]])
    ramp = np.full(len(t), np.inf)
    for k in start:
        end = k + int(np.argmin(released[k:])) if not np.all(released[k:]) else len(t)
        T0 = max(float(tr["torque_demand"][k - 1]) if k > 0 and np.isfinite(tr["torque_demand"][k - 1]) else 0.0,
                 float(T[k - 1]) if k > 0 else 0.0)
        ramp[k:end] = np.maximum(0.0, T0 - rate * (t[k:end] - t[k - 1 if k > 0 else 0])) + 1e-6 * (1.0 + abs(T0))
    forward = np.sign(v)
    bad = released & fast & (T * forward > ramp) & pushes
    if np.any(bad):
        i = int(np.argmax(np.where(bad, T * forward - ramp, -np.inf)))
        return [f"with the pedal at or below its coast point above the creep speed the request drives beyond the "
                f"tip-out ramp: "
                f"{_where(t, bad)}, {T[i] * forward[i]:.4g} N*m at t = {t[i]:.6g} s where the ramp allows "
                f"{ramp[i]:.4g}"]
    return []


def _peak_slip_time_per_friction_change(r):
    sc = r.scenario
    if not (r.controller == "fcts" and sc.controller.mu_source == "estimated" and sc.controller.slip_feedback ==
            "capacity") or not r.trace or "mu_road" not in r.trace or not r.ok:
        return None
    mu = r.trace["mu_road"]
    drops = int(np.count_nonzero(mu[1:] < 0.8 * mu[:-1])) if len(mu) > 1 else 0
    bound = PEAK_SLIP_TIME_PER_CHANGE_S * (1 + drops)
    t_past = float(r.metrics["time_past_peak_slip"])
    if t_past > bound + 1e-9:
        return [f"{t_past:g} s past the tire's peak slip, above {PEAK_SLIP_TIME_PER_CHANGE_S:g} s per friction change "
                f"({drops} drop{'s' * (drops != 1)} of more than 20 % and the start: {bound:g} s)"]
    return []


def _metrics_match_trace(r):
    if not r.ok or not _full_trace(r):
        return None
    tr, M, sc = r.trace, r.metrics, r.scenario
    dt = sc.controller.sample_time
    n = len(tr["t"]) - 1
    out = []

    def close(name, want, rel=4 * n * _EPS + 1e-12, abs_=1e-12):
        if name not in M:  # a metric this result does not have (an older run directory)
            return
        got = float(M[name])
        if not abs(got - want) <= rel * abs(want) + abs_:
            out.append(f"metric {name} = {got:.10g}, the trace gives {want:.10g}")

    e = tr["error"]
    close("tracking_error_integral", float(_trap(np.abs(e), dt)[-1]))
    close("max_abs_error", float(np.max(np.abs(e))))
    close("initial_error", float(e[0]))
    close("final_error", float(e[-1]))
    close("peak_mu_front", float(np.max(np.abs(tr["mu_f"]))))
    close("peak_mu_rear", float(np.max(np.abs(tr["mu_r"]))))
    if "mu_comb_f" in tr:
        close("peak_combined_mu_front", float(np.max(tr["mu_comb_f"])))
        close("peak_combined_mu_rear", float(np.max(tr["mu_comb_r"])))
    close("max_abs_slip_front", float(np.max(np.abs(tr["slip_f"]))))
    close("max_abs_slip_rear", float(np.max(np.abs(tr["slip_r"]))))
    close("distance", float(tr["x"][-1] - tr["x"][0]))
    t_end = float(tr["t"][-1])
    if "torque_rate" in tr:
        close("torque_rate_rms", math.sqrt(float(_trap(tr["torque_rate"] ** 2, dt)[-1]) / t_end) if t_end > 0 else 0.0)
    close("rms_error", math.sqrt(float(_trap(e * e, dt)[-1]) / t_end) if t_end > 0 else 0.0)
    close("speed_estimate_max_abs_error", float(np.max(np.abs(tr["v_hat"] - tr["v"]))))
    if "x_hat" in tr:
        close("position_estimate_max_abs_error", float(np.max(np.abs(tr["x_hat"] - tr["x"]))))
    has = np.isfinite(tr["mu_hat"])
    close("mu_hat_max_abs_error", float(np.max(np.abs(tr["mu_hat"][has] - tr["mu_road"][has]))) if np.any(has) else 0.0)
    B, C = sc.tire.B, sc.tire.C
    peak = math.tan(0.5 * math.pi / C) / B if C > 1 else math.inf
    # the driven tires' (with a motor on each axle, the larger of both)
    slip = (np.maximum(np.abs(tr["slip_f"]), np.abs(tr["slip_r"])) if sc.powertrain.layout == "awd"
            else np.abs(tr["slip_r"] if sc.powertrain.layout == "rwd" else tr["slip_f"]))
    past = slip[:n] > peak
    close("time_past_peak_slip", time_grid(np.count_nonzero(past) * dt), rel=0.0, abs_=0.0)
    return out


#: The registry: name -> Invariant, in the order they are reported.
INVARIANTS: dict = {iv.name: iv for iv in (
    Invariant("finite", "a run with status ok has every metric and every plant trace column finite", _finite),
    Invariant("x_is_integral_of_v", "the position is the integral of the speed (within the trapezoid's error)",
              _x_integral_of_v),
    Invariant("x_ref_is_integral_of_v_ref", "the reference position is the integral of the reference speed "
              "(speed, acceleration and cycle references)", _x_ref_integral_of_v_ref),
    Invariant("mu_within_road", "|mu_f| and |mu_r|, and in a curve the tires' combined use, never above the road's "
              "peak friction D * mu_scale",
              _mu_within_road),
    Invariant("law_bound", "a law with a friction bound (FCTS: Fx_max) never commands beyond it", _law_bound),
    Invariant("released_pedal_never_drives", "with the pedal at or below its coast point, no drive torque above the "
              f"creep speed (+ {RELEASED_PEDAL_MARGIN_MPS:g} m/s) beyond the demand's tip-out ramp at the map's "
              "jerk limit",
              _released_pedal_never_drives),
    Invariant("peak_slip_time_per_friction_change", "FCTS with estimated friction and the capacity slip feedback: "
              f"at most {PEAK_SLIP_TIME_PER_CHANGE_S:g} s past the peak slip per friction change",
              _peak_slip_time_per_friction_change),
    Invariant("metrics_match_trace", "every metric the trace determines equals its recomputation from the trace "
              "(the estimates' error metrics included)", _metrics_match_trace),
)}


def check(result: Any, names: Any = None) -> CheckReport:
    """Check the physical invariants of a finished run.

    Parameters
    ----------
    result : Result
        A run of :func:`onepedal.simulate` (with its trace at every tick for the trace invariants).
    names : iterable of str, optional
        The invariants to check (default: all of :data:`INVARIANTS`).

    Returns
    -------
    CheckReport
        ``ok``, the invariants checked and skipped, and each violation as a sentence.

    Raises
    ------
    KeyError
        For a name that is not an invariant, naming the known ones.
    """
    rep = CheckReport()
    if not _full_trace(result):
        rep.why_skipped = ("does not apply to this run, or needs the run's trace at every tick (sim.trace_every = 1, "
                           "a trace kept)")
    elif not result.ok:
        rep.why_skipped = f"does not apply to this run, or needs the whole run (it stopped: {result.status})"
    for name in (list(names) if names is not None else list(INVARIANTS)):
        if name not in INVARIANTS:
            raise KeyError(f"no invariant {name!r}; known: {', '.join(INVARIANTS)}")
        v = INVARIANTS[name].fn(result)
        if v is None:
            rep.skipped.append(name)
            continue
        rep.checked.append(name)
        if v:
            rep.violations[name] = v
    return rep
