"""Invariants of every trace: physics, reference, road and metrics against the trace.

For every built-in scenario with both controllers, and for Hypothesis-generated
scenarios (random acceleration/speed/position/cycle references, steps and ramps, grade,
friction, wind and aero factor by time and by position, units km/h, percent, deg, rad,
mu and scale), named checks (pytest ids ``<scenario>-<controller>-<check>``) compare the
trace with what an independent evaluation in this file says it must be:

* ``reference``: x_ref - x0 is the exact integral of v_ref (speed, cycle) or the double
  integral of a_ref (acceleration) computed here from the segments or the cycle samples
  (not by the package's integrator); a position reference is the profile itself and v_ref
  its slope; x_ref(0) = initial.x0 and v_ref(0) = initial.v0 where the kind implies it;
* ``x_is_integral_of_v``: trapezoid of v on the trace, tolerance from the integrator;
* ``force_balance``: Eq. 1 at every tick (rolling resistance is a wheel torque, not in it);
* ``plant_algebra``: slips, friction, loads and forces of the trace are the model's
  (docs/model.md) at the trace's state and road;
* ``energy_balance``: the energy through the hub over the run;
* ``road``: grade, wind, aero factor and friction scale at every tick equal the profile of
  the scenario evaluated here at the tick (time profiles, left limit at the last tick) or
  at the trace's x (position profiles); min_road_mu = min(tire.D * mu_scale);
* ``metrics``: every metric that the trace determines equals its value from the trace;
* ``saturation_flags``: the bits of the trace column ``saturated``.

Ticks are read as the scenario means them, k*dt in decimal (``nominal_times``). Runs that
stop early skip only the checks that need the whole run (metrics, energy). Plus named
cases: a segment that ends at t_end holds at the last tick; the wet road with an ice patch
in unit "mu"; a percent ramp into a step; the UDDS distance; the wheel spin of paper-speed
on D = 0.25.
"""
from __future__ import annotations

import functools
import math
import sys
from importlib.resources import files

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import onepedal
from onepedal.scenario import load_scenario
from onepedal.stages import loop_params, loop_problems, names as stage_names
from onepedal.checks import peak_slip
from onepedal.cycles import CYCLES, load_cycle

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

EPS = float(np.finfo(float).eps)
#: gamma of ROS2 (core/src/plant.c)
GAMMA = 1.0 + 1.0 / math.sqrt(2.0)

# --------------------------------------------------------------------------- the scenario dict

#: Defaults of the profile keys (docs/scenarios.md), applied here, not by the schema.
PROFILE_DEFAULTS = {
    ("reference", "acceleration"): dict(by="time", base=0.0, unit="m/s^2"),
    ("reference", "speed"): dict(by="time", base=0.0, unit="m/s"),
    ("reference", "position"): dict(by="time", base=0.0, unit="m"),
    ("road", "grade"): dict(by="time", base=0.0, unit="deg"),
    ("road", "friction"): dict(by="time", base=None, unit="scale"),
    ("wind", "speed"): dict(by="time", base=0.0, unit="m/s"),
    ("wind", "aero_factor"): dict(by="time", base=1.0, unit="-"),
}


def get(d: dict, dotted: str, default):
    node = d
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return default
        node = node[part]
    return node


def profile(d: dict, table: str, name: str) -> dict:
    p = dict(PROFILE_DEFAULTS[(table, name)])
    p.update(get(d, f"{table}.{name}", {}))
    p.setdefault("segments", [])
    return p


def to_si(unit: str, value: float, tire_D: float) -> float:
    """A profile value in SI (or the friction scale on D)."""
    if unit in ("m/s^2", "m/s", "m", "-", "rad", "scale"):
        return float(value)
    if unit == "km/h":
        return value / 3.6
    if unit == "deg":
        return math.radians(value)
    if unit == "percent":
        return value / 100.0  # the profile is linear in the grade (rise over run); atan is applied after
    if unit == "mu":
        return value / tire_D
    raise AssertionError(unit)


class Pieces:
    """A profile (base + step/ramp segments, later ones override) as an independent function.

    Ramp endpoints are converted to SI and the ramp is linear between them; a grade in
    percent is linear in percent (the file's unit) and becomes an angle through atan
    afterwards (``angle=True``).
    """

    def __init__(self, p: dict, tire_D: float = 0.5, base_unset=1.0):
        u = p["unit"]
        self.angle = u == "percent"
        self.base = base_unset if p.get("base") is None else to_si(u, p["base"], tire_D)
        self.segs = []
        for s in p["segments"]:
            if "value" in s:
                a = b = to_si(u, s["value"], tire_D)
            else:
                a, b = to_si(u, s["from"], tire_D), to_si(u, s["to"], tire_D)
            self.segs.append((float(s["start"]), float(s["end"]), a, b))
        self.scale = max([abs(self.base)] + [max(abs(a), abs(b)) for _, _, a, b in self.segs])

    def covered(self, s: np.ndarray, left: np.ndarray | bool = False) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        left = np.broadcast_to(left, s.shape)
        cov = np.zeros(s.shape, dtype=bool)
        for st_, en, _, _ in self.segs:
            cov |= np.where(left, (st_ < s) & (s <= en), (st_ <= s) & (s < en))
        return cov

    def __call__(self, s, left=False) -> np.ndarray:
        """Value at s: right-continuous, or the left limit where ``left``."""
        s = np.asarray(s, dtype=float)
        left = np.broadcast_to(left, s.shape)
        out = np.full(s.shape, self.base)
        for st_, en, a, b in self.segs:  # later segments override earlier ones
            inside = np.where(left, (st_ < s) & (s <= en), (st_ <= s) & (s < en))
            out = np.where(inside, a + (s - st_) / (en - st_) * (b - a), out)
        return np.arctan(out) if self.angle else out

    def linear_pieces(self):
        """[(lo, hi, alpha, beta)]: f = alpha + beta (s - lo) on [lo, hi), covering the real line."""
        bps = sorted({x for st_, en, _, _ in self.segs for x in (st_, en)})
        edges = [-math.inf] + bps + [math.inf]
        out = []
        for lo, hi in zip(edges[:-1], edges[1:]):
            mid = lo + 1.0 if hi == math.inf else (hi - 1.0 if lo == -math.inf else 0.5 * (lo + hi))
            val, slope = self.base, 0.0
            for st_, en, a, b in self.segs:
                if st_ <= mid < en:
                    slope = (b - a) / (en - st_)
                    val = a + slope * (lo - st_) if lo != -math.inf else a
            out.append((lo, hi, val, slope))
        return out


class Samples:
    """A series linear between samples, held beyond its ends (a drive cycle)."""

    def __init__(self, t, y):
        self.t, self.y = np.asarray(t, float), np.asarray(y, float)
        self.scale = float(np.max(np.abs(self.y)))

    def __call__(self, s, left=False):
        return np.interp(np.asarray(s, float), self.t, self.y)

    def linear_pieces(self):
        t, y = self.t, self.y
        out = [(-math.inf, t[0], y[0], 0.0)]
        for i in range(len(t) - 1):
            out.append((t[i], t[i + 1], y[i], (y[i + 1] - y[i]) / (t[i + 1] - t[i])))
        out.append((t[-1], math.inf, y[-1], 0.0))
        return out


def min_gap(f) -> float:
    """Shortest piece of a profile (a slope computed from rounded knot values over a piece of
    length L is off by ~ eps * scale / L)."""
    pcs = [hi - lo for lo, hi, _, _ in f.linear_pieces() if math.isfinite(hi - lo) and hi > lo]
    return min(pcs + [1.0])


def slope_at(f, s: np.ndarray, left: np.ndarray) -> np.ndarray:
    """Slope of the piece at s (right piece; the left one where ``left``)."""
    pcs = f.linear_pieces()
    out = np.zeros(len(s))
    for lo, hi, _, beta in pcs:
        out = np.where(np.where(left, (lo < s) & (s <= hi), (lo <= s) & (s < hi)), beta, out)
    return out


def integrals_from_0(f, t: np.ndarray):
    """Exact I1(t) = int_0^t f and I2(t) = int_0^t I1 for t >= 0, from the linear pieces."""
    pcs = [(max(lo, 0.0), hi, a + b * (max(lo, 0.0) - lo) if lo != -math.inf else a, b)
           for lo, hi, a, b in f.linear_pieces() if hi > 0.0]
    starts = np.array([p[0] for p in pcs])
    I1k, I2k = [0.0], [0.0]
    for lo, hi, a, b in pcs[:-1]:
        L = hi - lo
        I2k.append(I2k[-1] + I1k[-1] * L + a * L * L / 2 + b * L ** 3 / 6)
        I1k.append(I1k[-1] + a * L + b * L * L / 2)
    j = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(pcs) - 1)
    h = t - starts[j]
    a = np.array([p[2] for p in pcs])[j]
    b = np.array([p[3] for p in pcs])[j]
    I1k, I2k = np.array(I1k)[j], np.array(I2k)[j]
    return I1k + a * h + b * h * h / 2, I2k + I1k * h + a * h * h / 2 + b * h ** 3 / 6, len(pcs)


# --------------------------------------------------------------------------- runs

BUILTINS = list(onepedal.list_scenarios())


@functools.lru_cache(maxsize=None)
def builtin_dict(name: str) -> dict:
    """The built-in scenario as its TOML file says (read here, defaults applied by the checks)."""
    return tomllib.loads((files("onepedal") / "scenarios" / f"{name}.toml").read_text(encoding="utf-8"))


@functools.lru_cache(maxsize=None)
def builtin_run(name: str, controller: str):
    return onepedal.simulate(name, controller=controller)


# --------------------------------------------------------------------------- checks

def nominal_times(tr) -> np.ndarray:
    """The ticks as the scenario means them: k*dt in decimal (30.9, not the float product
    3090 * 0.01 = 30.900000000000002), so that a segment ending at t_end covers the last tick."""
    return np.round(tr["t"], 9)


def check_reference(d: dict, r) -> None:
    tr, sc = r.trace, r.scenario
    t = nominal_times(tr)
    last = np.zeros(len(t), dtype=bool)
    if r.ok:
        last[-1] = True  # the last tick of the run takes left limits
    kind = get(d, "reference.kind", "acceleration")
    x0, v0 = float(get(d, "initial.x0", 0.0)), float(get(d, "initial.v0", 10.0))
    if kind == "pedal":  # a pedal drives: no reference at all, rather than one nothing follows
        for k in ("x_ref", "v_ref", "a_ref"):
            assert np.all(np.isnan(tr[k])), k
        assert np.all((tr["pedal"] >= 0.0) & (tr["pedal"] <= 1.0)) and np.all(np.isfinite(tr["torque_demand"]))
        return
    assert np.all(np.isnan(tr["pedal"])) == (sc.driver.kind != "pedal-driver")
    if kind == "position":
        f = Pieces(profile(d, "reference", "position"))
        want_x = f(t, last)
        want_v = slope_at(f, t, last)
        # a few roundings of the profile's values, plus the tick shift (see below) times the slope
        tol = 16 * EPS * (f.scale + 1.0) + np.abs(want_v) * np.abs(t - tr["t"])
        err = np.abs(tr["x_ref"] - want_x)
        k = int(np.argmax(err - tol))
        assert err[k] <= tol[k], f"x_ref at t = {t[k]:g}: {tr['x_ref'][k]!r}, the position profile says {want_x[k]!r}"
        # v_ref is the slope of the piece; the slope of a piece of length L carries
        # roundings of the knot values: ~ 16 eps scale / L
        np.testing.assert_allclose(tr["v_ref"], want_v, rtol=0,
                                   atol=16 * EPS * (f.scale + 1) / min_gap(f),
                                   err_msg="v_ref = slope of the position profile")
        return
    if kind == "cycle":
        cyc = load_cycle(get(d, "reference.cycle", None))
        f = Samples(cyc.t_s, cyc.v_mps)
    elif kind == "speed":
        f = Pieces(profile(d, "reference", "speed"))
    else:
        f = Pieces(profile(d, "reference", "acceleration"))
    I1, I2, n_pieces = integrals_from_0(f, t)
    if kind == "acceleration":
        want_v = v0 + I1
        want_x = x0 + v0 * t + I2
        want_a = f(t, last)
    else:
        want_v = f(t, last)
        want_x = x0 + I1
        want_a = slope_at(f, t, last)
    if sc.driver.kind == "reference" and sc.driver.reference.curve_speed:
        # the curve-speed limit (docs/model.md, curves): the driver asks for at most the scenario's speed, and
        # the position its speeds integrate to (trapezoids over the ticks)
        dt = sc.controller.sample_time
        tol_v = 16 * EPS * (n_pieces + 2) * (float(np.max(np.abs(want_v))) + 1.0)
        assert np.all(tr["v_ref"] <= want_v + tol_v), "v_ref at most the scenario's"
        assert np.any(tr["v_ref"] < want_v - 0.1), "the limit acts somewhere"
        xi = tr["x_ref"][0] + np.concatenate([[0.0], np.cumsum(0.5 * dt * (tr["v_ref"][1:] + tr["v_ref"][:-1]))])
        np.testing.assert_allclose(tr["x_ref"], xi, rtol=1e-12, atol=1e-9, err_msg="x_ref = integral of v_ref")
        return
    # at t = 0 the kind implies the constants exactly
    assert tr["x_ref"][0] == x0, "x_ref(0) = initial.x0"
    if kind == "acceleration":
        assert tr["v_ref"][0] == v0, "v_ref(0) = initial.v0"
    # the core accumulates the integral knot by knot, this file piece by piece: each
    # knot adds a few roundings of the running integral, so the two agree within
    # ~ 16 eps per piece times the magnitude of x_ref (UDDS: 1370 pieces, 12 km: 7e-8 m)
    # plus the shift of the core's tick k*dt from the decimal tick (~|t| eps) times the slope
    shift = np.abs(t - tr["t"])
    mag = float(np.max(np.abs(want_x))) + abs(x0) + 1.0
    tol_x = 16 * EPS * (n_pieces + 2) * mag + np.abs(want_v) * shift
    err = np.abs(tr["x_ref"] - want_x)
    k = int(np.argmax(err - tol_x))
    assert err[k] <= tol_x[k], (f"x_ref is not x0 + the integral of the reference at t = {t[k]:g}: "
                                f"{tr['x_ref'][k]:.12g} against {want_x[k]:.12g} (tol {tol_x[k]:.2g})")
    vmag = float(np.max(np.abs(want_v))) + abs(v0) + 1.0
    tol_v = 16 * EPS * (n_pieces + 2) * vmag + np.abs(want_a) * shift
    err = np.abs(tr["v_ref"] - want_v)
    k = int(np.argmax(err - tol_v))
    assert err[k] <= tol_v[k], f"v_ref at t = {t[k]:g}: {tr['v_ref'][k]!r} against {want_v[k]!r}"
    # a_ref: the acceleration profile's value (a few roundings), or the slope of the
    # speed profile's piece (roundings of the knot values over the shortest piece)
    tol_a = 16 * EPS * (f.scale + 1) * (1.0 if kind == "acceleration" else 1.0 / min_gap(f))
    if kind == "acceleration":
        tol_a = tol_a + np.abs(slope_at(f, t, last)) * shift
    err = np.abs(tr["a_ref"] - want_a)
    k = int(np.argmax(err - tol_a))
    assert err[k] <= np.broadcast_to(tol_a, err.shape)[k], \
        f"a_ref at t = {t[k]:g}: {tr['a_ref'][k]!r} against {want_a[k]!r} (the profile, or its slope)"


def check_x_is_integral_of_v(d: dict, r) -> None:
    """x - x0 is the integral of v: trapezoid on the trace, per tick and over the run.

    Per tick the difference has two parts. The trapezoid rule on the tick grid errs by
    dt^3/12 max|a'| (a' estimated from the neighbouring ticks). And ROS2 is not the
    trapezoid rule: from its stages (plant.c), x_{n+1} - x_n - h/2 (v_n + v_{n+1}) =
    (gamma - 1/2) h e_v exactly, with e_v = h (k1 + k2)/2 the step's error estimate on v,
    which the step control keeps below sim.tol (1 + |v|). So per tick
    |res| <= (gamma - 1/2) dt tol (1 + |v|) + dt^2/12 * 4 max|da| + rounding of x.
    """
    tr, sc = r.trace, r.scenario
    dt, tol = sc.controller.sample_time, sc.sim.tol
    x, v, a = tr["x"], tr["v"], tr["a"]
    if len(x) < 2:
        return
    res = np.diff(x) - 0.5 * dt * (v[1:] + v[:-1])
    da = np.abs(np.diff(a))
    da_near = np.maximum(da, np.maximum(np.r_[0.0, da[:-1]], np.r_[da[1:], 0.0]))
    vmax = np.maximum(np.abs(v[1:]), np.abs(v[:-1]))
    bound = ((GAMMA - 0.5) * dt * tol * (1.0 + vmax) * (1 + 1e-9) + dt * dt / 12.0 * 4.0 * da_near
             + 8 * EPS * (np.abs(x[1:]) + np.abs(x[:-1]) + dt * vmax))
    k = int(np.argmax(np.abs(res) / bound))
    assert abs(res[k]) <= bound[k], (f"x is not the integral of v over the tick at t = {tr['t'][k]:g}: "
                                     f"residual {res[k]:.3g} m, bound {bound[k]:.3g} m")
    total = x[-1] - x[0] - np.sum(0.5 * dt * (v[1:] + v[:-1]))
    assert abs(total) <= np.sum(bound), (total, np.sum(bound))
    # the initial state is the scenario's
    assert x[0] == float(get(d, "initial.x0", 0.0)) and v[0] == float(get(d, "initial.v0", 10.0))
    assert np.array_equal(tr["t"], np.arange(len(x)) * dt), "trace t = k * dt"


def check_force_balance(d: dict, r) -> None:
    """Eq. 1 at every tick: m a = Fx_f + Fx_r - Fa - m g sin(grade).

    Rolling resistance is not in Eq. 1: it is a torque on each wheel (Eq. 3, docs/model.md);
    the trace's grade includes road.grade_offset. The core solves Eqs 1/4/5 in closed form,
    so the balance holds to a few roundings of the largest term (16 eps of their sum).
    """
    tr, veh = r.trace, r.scenario.vehicle
    m, g = veh.mass, veh.g
    grav = m * g * np.sin(tr["grade"])
    lhs = m * tr["a"]
    rhs = tr["Fx_f"] + tr["Fx_r"] - tr["Fa"] - grav
    scale = np.abs(tr["Fx_f"]) + np.abs(tr["Fx_r"]) + np.abs(tr["Fa"]) + np.abs(grav) + np.abs(lhs) + m * g * EPS
    # in a curve Eq. 1 is solved by Newton's method to the rounding of a (a few more roundings of the sum)
    bad = np.abs(lhs - rhs) > np.where(tr["kappa"] != 0.0, 64, 16) * EPS * scale
    assert not bad.any(), f"Eq. 1 broken at t = {tr['t'][np.argmax(bad)]:g}: m a - sum F = {(lhs - rhs)[bad][0]:.3g} N"
    # axle loads: the car's weight on the grade (Eqs 4-5: the transfer terms cancel in the sum)
    np.testing.assert_allclose(tr["Fz_f"] + tr["Fz_r"], m * g * np.cos(tr["grade"]), rtol=1e-12,
                               err_msg="Fz_f + Fz_r = m g cos(grade)")


def plant_forces(sc, v, wf, wr, grade, wind, aero, mu_scale, kappa=None) -> dict:
    """The plant's algebra (docs/model.md, Eqs 2, 4-8, NOTES 2-4), written here from the docs.

    Slip sigma = (r omega - v) / sqrt(max((r omega)^2, v^2) + v_eps^2); mu = D s_road
    sin(C atan(B sigma)); F_a = 1/2 rho C_d A f_aero (v + v_w)|v + v_w|; axle loads affine
    in a, F_z = A -/+ (m h / L) a, and a from Eq. 1 in closed form; F_x = mu F_z; rolling
    resistance torque R = r f_roll F_z cos(theta) s(r omega / v_roll_eps), s(u) = u/sqrt(1+u^2).
    In a curve (docs/model.md, curves): F_yf = m v^2 kappa l_r / L, F_yr = m v^2 kappa l_f / L, and the friction
    ellipse F_x = mu F_z sqrt(1 - (F_y / (D s_road F_z))^2), Eq. 1 with the loads solved here by bisection (the
    core uses Newton's method in a bracket).
    """
    veh, ti = sc.vehicle, sc.tire
    m, g, rw = veh.mass, veh.g, veh.wheel_radius
    L = veh.lf + veh.lr

    def slip(vrw):
        return (vrw - v) / np.sqrt(np.maximum(vrw * vrw, v * v) + ti.v_slip_eps ** 2)

    sf, sr = slip(rw * wf), slip(rw * wr)
    muf = ti.D * mu_scale * np.sin(ti.C * np.arctan(ti.B * sf))
    mur = ti.D * mu_scale * np.sin(ti.C * np.arctan(ti.B * sr))
    va = v + wind
    Fa = 0.5 * veh.rho * veh.cd * veh.area * aero * va * np.abs(va)
    sth, cth = np.sin(grade), np.cos(grade)
    Af = (-m * veh.h_cg * g * sth - Fa * veh.h_a + m * g * veh.lr * cth) / L
    Ar = (m * veh.h_cg * g * sth + Fa * veh.h_a + m * g * veh.lf * cth) / L
    c = m * veh.h_cg / L
    a = (muf * Af + mur * Ar - m * g * sth - Fa) / (m + (muf - mur) * c)
    Fzf, Fzr = Af - c * a, Ar + c * a
    Fxf, Fxr = muf * Fzf, mur * Fzr
    Fyf = Fyr = np.zeros_like(np.asarray(v, float))
    if kappa is not None and np.any(kappa != 0.0):
        curve = kappa != 0.0
        may = m * v * v * kappa
        Fyf, Fyr = may * veh.lr / L, may * veh.lf / L
        qf, qr = np.abs(Fyf) / (ti.D * mu_scale), np.abs(Fyr) / (ti.D * mu_scale)

        def Sx(z, q):
            return np.sqrt(np.maximum(z * z - q * q, 0.0)) * (z > q)

        def h(x):
            return m * x - muf * Sx(Af - c * x, qf) - mur * Sx(Ar + c * x, qr) + m * g * sth + Fa

        lo, hi = a - 60.0, a + 60.0  # h(lo) < 0 < h(hi): the tires' part grows slower than m a
        for _ in range(120):
            mid = 0.5 * (lo + hi)
            up = h(mid) > 0.0
            hi, lo = np.where(up, mid, hi), np.where(up, lo, mid)
        ac = 0.5 * (lo + hi)
        a = np.where(curve, ac, a)
        Fzf, Fzr = Af - c * a, Ar + c * a
        Fxf = np.where(curve, muf * Sx(Fzf, qf), Fxf)
        Fxr = np.where(curve, mur * Sx(Fzr, qr), Fxr)
        muf = np.where(curve, Fxf / Fzf, muf)
        mur = np.where(curve, Fxr / Fzr, mur)

    def s(u):
        return u / np.sqrt(1.0 + u * u)

    kr = rw * veh.f_roll * cth
    return dict(slip_f=sf, slip_r=sr, mu_f=muf, mu_r=mur, Fa=Fa, a=a, Fz_f=Fzf, Fz_r=Fzr, Fx_f=Fxf,
                Fx_r=Fxr, R_f=kr * Fzf * s(rw * wf / veh.v_roll_eps), R_r=kr * Fzr * s(rw * wr / veh.v_roll_eps),
                grav=m * g * sth, Fy_f=Fyf, Fy_r=Fyr)


def check_plant_algebra(d: dict, r) -> None:
    """The trace's forces are the model's at the trace's state and road (docs/model.md).

    numpy's and the C library's sin/atan/sqrt differ by at most an ulp or two, and the
    closed form divides by m + (mu_f - mu_r) m h/L > 0: 1e-12 of the force scale."""
    tr, sc = r.trace, r.scenario
    f = plant_forces(sc, tr["v"], tr["omega_f"], tr["omega_r"], tr["grade"], tr["wind"], tr["aero_factor"],
                     tr["mu_scale"], tr["kappa"])
    m, g = sc.vehicle.mass, sc.vehicle.g
    for col, scale in (("slip_f", 1.0), ("slip_r", 1.0), ("mu_f", sc.tire.D * 10), ("mu_r", sc.tire.D * 10),
                       ("Fa", np.abs(tr["Fa"]) + 1.0), ("a", g), ("Fz_f", m * g), ("Fz_r", m * g),
                       ("Fx_f", m * g), ("Fx_r", m * g), ("Fy_f", m * g), ("Fy_r", m * g)):
        err = np.abs(tr[col] - f[col]) / scale
        k = int(np.argmax(err))
        assert err[k] <= 1e-12, f"{col} at t = {tr['t'][k]:g}: trace {tr[col][k]!r}, model {f[col][k]!r}"


def driven(tr, sc, name: str):
    """The driven axle's column of a plant quantity (``slip`` -> ``slip_f``, or ``slip_r`` where the motor drives the
    rear): the loop's axle frame names the driven axle 'f' (docs/model.md)."""
    return tr[name + ("_r" if sc.powertrain.layout == "rwd" else "_f")]


def driven_abs(tr, sc, name: str):
    """abs() of the driven tires' quantity: the driven axle's, or with a motor on each axle the larger of both."""
    if sc.powertrain.layout == "awd":
        return np.maximum(np.abs(tr[name + "_f"]), np.abs(tr[name + "_r"]))
    return np.abs(driven(tr, sc, name))


def hub_energy(r):
    """(mismatch, tolerance, scale) of the energy balance at the hub over the run.

    int T omega_f dt = Delta(m v^2/2 + J (omega_f^2 + omega_r^2)/2)
                       + int [Fa v + m g sin(grade) v + R_f omega_f + R_r omega_r
                              + Fx_f (r omega_f - v) + Fx_r (r omega_r - v)] dt
    with R the rolling resistance torques and the last two the tire slip losses. The
    integrals are trapezoids over each tick [t_k, t_k+1): the road (grade, wind, aero,
    friction) is held over the tick, so the power at its end is the left limit, the
    state at t_k+1 with the road of tick k (``plant_forces``); the trace's own row at
    t_k+1 already has the next tick's road. The tolerance has two parts:

    * quadrature: the trapezoid's error dt^2/12 int|P''|, estimated as
      dt/12 sum|second difference of P| (times 2);
    * integration: the step control keeps each step's error estimate on the body speed
      and on each slip velocity r omega - v below sim.tol (1 + |that speed|); a velocity
      error delta over a tick changes the work of the forces acting through it by
      |F| delta dt, so the energy closes to sim.tol sum dt [(1 + |v|) (forces on the body)
      + (1 + |slip velocity|) (forces on each wheel, torques / r)] (a bound: each step
      at its tolerance), plus 64 eps per tick of rounding.

    Observed: on the built-ins the mismatch is 1e-7..5e-6 of the energy through the hub and
    at most 3% of this tolerance; over 2000 generated scenarios (wheel spin included) at
    most 1/3 of it. Without the left limit at the tick's end, a grade step alone leaves
    dt/2 |Delta P| per step (paper-speed: 85 J instead of 2.5 J).
    """
    tr, sc = r.trace, r.scenario
    veh = sc.vehicle
    dt = sc.controller.sample_time
    m, rw, J = veh.mass, veh.wheel_radius, veh.wheel_inertia
    v, wf, wr, T, T2 = tr["v"], tr["omega_f"], tr["omega_r"], tr["torque"], tr["torque2"]

    def brake(Tb, w):
        """A friction brake's torque: Coulomb friction against the rotation, regularised (docs/model.md)."""
        u = rw * w / veh.brake_stick_speed
        return Tb * u / np.sqrt(1.0 + u * u)

    def power(f, v, wf, wr, T, T2, Bf, Br):
        """Hub power minus the power that leaves the car's kinetic energies (the friction brakes' included)."""
        sf, sr = rw * wf - v, rw * wr - v
        out = (f["Fa"] * v + f["grav"] * v + f["R_f"] * wf + f["R_r"] * wr + f["Fx_f"] * sf + f["Fx_r"] * sr
               + brake(Bf, wf) * wf + brake(Br, wr) * wr)
        # the powertrain's motor on the driven axle, and an all-wheel-drive car's second on the rear
        return T * (wr if sc.powertrain.layout == "rwd" else wf) + T2 * wr - out

    env = (tr["grade"], tr["wind"], tr["aero_factor"], tr["mu_scale"], tr["kappa"])
    Bf, Br = tr["brake_f"], tr["brake_r"]  # held over the tick that starts at the row
    now = plant_forces(sc, v, wf, wr, *env)
    P_start = power(now, v, wf, wr, T, T2, Bf, Br)[:-1]
    ends = plant_forces(sc, v[1:], wf[1:], wr[1:], *(e[:-1] for e in env))  # road of tick k at t_k+1
    P_end = power(ends, v[1:], wf[1:], wr[1:], T[1:], T2[1:], Bf[:-1], Br[:-1])
    KE = 0.5 * m * v ** 2 + 0.5 * J * (wf ** 2 + wr ** 2)
    mismatch = KE[-1] - KE[0] - np.sum(0.5 * dt * (P_start + P_end))
    P_hub = T * (wr if sc.powertrain.layout == "rwd" else wf) + T2 * wr
    scale = np.sum(0.5 * dt * (np.abs(P_hub[1:]) + np.abs(P_hub[:-1]))) + abs(KE[0]) + abs(KE[-1])

    P = power(now, v, wf, wr, T, T2, Bf, Br)
    quad = 2.0 * dt / 12.0 * np.sum(np.abs(np.diff(P, 2)))
    sf, sr = rw * wf - v, rw * wr - v
    Fx_f, Fx_r = np.abs(now["Fx_f"]), np.abs(now["Fx_r"])
    Rf, Rr = np.abs(now["R_f"]), np.abs(now["R_r"])
    body = (1 + np.abs(v)) * (Fx_f + Fx_r + np.abs(now["Fa"]) + np.abs(now["grav"])
                              + (np.abs(T) + np.abs(T2) + Rf + Rr) / rw)
    wheels = ((1 + np.abs(sf)) * (np.abs(T) / rw + Fx_f + Rf / rw + Bf / rw)
              + (1 + np.abs(sr)) * (Fx_r + (np.abs(T2) + Rr + Br) / rw))
    W = body + wheels
    integ = sc.sim.tol * np.sum(dt * 0.5 * (W[1:] + W[:-1]))
    return mismatch, quad + integ + 64 * EPS * len(v) * scale, scale


def check_energy_balance(d: dict, r) -> None:
    if not r.ok:
        pytest.skip("needs the whole run")
    mismatch, tol, scale = hub_energy(r)
    assert abs(mismatch) <= tol, f"energy balance at the hub: mismatch {mismatch:.4g} J, tolerance {tol:.3g} J"


def check_road(d: dict, r) -> None:
    """The road offers what the scenario says, at every tick."""
    tr = r.trace
    t, x = nominal_times(tr), tr["x"]
    last = np.zeros(len(t), dtype=bool)
    if r.ok:
        last[-1] = True
    D = float(get(d, "tire.D", 0.5))
    off = math.radians(float(get(d, "road.grade_offset", 0.0)))
    for (table, name), col, extra in ((("road", "grade"), "grade", off), (("wind", "speed"), "wind", 0.0),
                                      (("wind", "aero_factor"), "aero_factor", 0.0),
                                      (("road", "friction"), "mu_scale", 0.0)):
        p = profile(d, table, name)
        if p.get("csv"):
            continue
        f = Pieces(p, tire_D=D, base_unset=1.0)
        # time profiles take their left limit at the last tick; position ones are read at x
        want = (f(x, False) if p["by"] == "position" else f(t, last)) + extra
        # the core interpolates knots computed from the same values in another order: a
        # few roundings of the profile's magnitude; a percent grade is linear in percent and
        # goes to the core as angle knots placed densely enough to stay within 1e-7 rad
        # (profiles.PERCENT_GRADE_TOL_RAD) of atan of the linear percent; on a ramp, the
        # core's tick k*dt differs from the decimal tick by ~|t| eps: slope * that
        tol = 16 * EPS * (f.scale + abs(extra) + 1e-300) + (1e-7 if f.angle else 0.0)
        if p["by"] == "time":
            tol = tol + np.abs(slope_at(f, t, last)) * np.abs(t - tr["t"]) * (1.0 if not f.angle else 1.0)
        err = np.abs(tr[col] - want)
        tol = np.broadcast_to(tol, err.shape)
        k = int(np.argmax(err - tol))
        at = f"x = {x[k]:g} m" if p["by"] == "position" else f"t = {t[k]:g} s"
        assert err[k] <= tol[k], (f"{table}.{name}: trace {col} = {tr[col][k]:.15g} at {at}, scenario says "
                                  f"{want[k]:.15g} (tolerance {tol[k]:.2g})")
        if name == "friction" and p.get("base") is None:
            # unset base: the tire's own D outside the segments, scale exactly 1 (not 1/D in unit mu)
            s_ = x if p["by"] == "position" else t
            outside = ~f.covered(s_, last if p["by"] == "time" else False)
            assert np.all(tr["mu_scale"][outside] == 1.0), "road.friction with no base: scale 1 outside the segments"
    # min_road_mu is the least D * mu_scale over the ticks
    assert r.metrics["min_road_mu"] == float(np.min(D * tr["mu_scale"]))


def _trap_seq(y: np.ndarray, dt: float) -> float:
    """Trapezoid accumulated left to right, as the core does."""
    return float(np.cumsum(0.5 * dt * (y[1:] + y[:-1]))[-1]) if len(y) > 1 else 0.0


def check_metrics(d: dict, r) -> None:
    """Every metric the trace determines equals its value computed from the trace."""
    if not r.ok:
        pytest.skip("needs the whole run")
    tr, sc, M = r.trace, r.scenario, r.metrics
    dt = sc.controller.sample_time
    e, v = tr["error"], tr["v"]
    mode = get(d, "mode", "speed")
    # the tracking error of the mode, of the plant; with ideal sensing the controller knew exactly that;
    # without a reference (a pedal drives) there is nothing to track: 0
    want_e = v - tr["v_ref"] if mode == "speed" else tr["x"] - tr["x_ref"]
    assert np.array_equal(e, np.where(np.isnan(tr["v_ref"]), 0.0, want_e))
    if sc.sensor.kind == "ideal" and sc.estimator.kind == "ideal":
        assert np.array_equal(tr["error_known"], e)
    # extremes and final values: the same doubles
    assert M["max_abs_error"] == np.max(np.abs(e))
    assert M["max_abs_speed_error"] == np.max(np.abs(np.where(np.isnan(tr["v_ref"]), 0.0, v - tr["v_ref"])))
    assert M["peak_mu_front"] == np.max(np.abs(tr["mu_f"]))
    assert M["peak_mu_rear"] == np.max(np.abs(tr["mu_r"]))
    assert M["peak_combined_mu_front"] == np.max(tr["mu_comb_f"])
    assert M["peak_combined_mu_rear"] == np.max(tr["mu_comb_r"])
    # one-pedal metrics: the largest roll back from the furthest point, the pedal's travel, the body's jerk
    x = tr["x"]
    assert M["rollback"] == pytest.approx(np.max(np.maximum.accumulate(x) - x), abs=1e-12)
    p = tr["pedal"]
    assert M["pedal_travel"] == (pytest.approx(np.sum(np.abs(np.diff(p))), abs=1e-12) if np.all(np.isfinite(p)) else 0.0)
    jerk = np.diff(tr["a"])[1:] / dt  # after the first interval (the start from zero slip)
    assert M["jerk_rms"] == pytest.approx(np.sqrt(np.mean(jerk ** 2)) if jerk.size else 0.0, rel=1e-9)
    assert M["max_abs_slip_front"] == np.max(np.abs(tr["slip_f"]))
    assert M["max_abs_slip_rear"] == np.max(np.abs(tr["slip_r"]))
    # friction brakes: each row's torques held over the tick that follows, the wheel speeds at both ends
    rw, eps_b = sc.vehicle.wheel_radius, sc.vehicle.brake_stick_speed

    def pb(Tb, w):
        u = rw * w / eps_b
        return Tb * u / np.sqrt(1.0 + u * u) * w

    Pl = pb(tr["brake_f"][:-1], tr["omega_f"][:-1]) + pb(tr["brake_r"][:-1], tr["omega_r"][:-1])
    Pr = pb(tr["brake_f"][:-1], tr["omega_f"][1:]) + pb(tr["brake_r"][:-1], tr["omega_r"][1:])
    want_b = float(np.sum(0.5 * dt * (Pl + Pr)))
    assert M["brake_energy"] == pytest.approx(want_b, rel=1e-9, abs=1e-9), ("brake_energy", M["brake_energy"], want_b)
    tot = M["regen_energy"] + M["brake_energy"]
    assert M["regen_share"] == (M["regen_energy"] / tot if tot > 0 else 0.0)
    assert M["max_abs_torque"] == max(np.max(np.abs(tr["torque"])), np.max(np.abs(tr["torque2"])))
    assert M["final_error"] == e[-1] and M["final_speed"] == v[-1]
    assert M["distance"] == tr["x"][-1] - tr["x"][0]
    assert M["min_road_mu"] == float(np.min(sc.tire.D * tr["mu_scale"]))
    n = len(v) - 1
    assert M["plant_steps"] == int(M["plant_steps"]) and M["plant_steps"] >= n  # at least one step a tick
    # integrals: trapezoids on the tick grid; summation order may differ by n eps of the sum
    P = tr["torque"] * driven(tr, sc, "omega") + tr["torque2"] * tr["omega_r"]  # both motors (all-wheel drive)
    for name, y in (("tracking_error_integral", np.abs(e)), ("torque_integral", np.abs(tr["torque"]) + np.abs(tr["torque2"])),
                    ("power_integral", np.abs(P)), ("traction_energy", np.maximum(P, 0.0)),
                    ("regen_energy", np.maximum(-P, 0.0))):
        want = _trap_seq(y, dt)
        assert abs(M[name] - want) <= 2 * n * EPS * abs(want) + 1e-300, (name, M[name], want)
    want = math.sqrt(_trap_seq(e * e, dt) / tr["t"][-1])
    assert M["rms_error"] == pytest.approx(want, rel=2 * n * EPS + 1e-15), ("rms_error", M["rms_error"], want)
    # the powertrain's torque rate (its second state, trace column torque_rate): the trapezoid of its square
    want = math.sqrt(_trap_seq(tr["torque_rate"] ** 2, dt) / tr["t"][-1])
    assert M["torque_rate_rms"] == pytest.approx(want, rel=2 * n * EPS + 1e-15), ("torque_rate_rms", want)
    # the first tick's error, and the estimates' largest errors against the plant's truth
    assert M["initial_error"] == e[0]
    assert M["speed_estimate_max_abs_error"] == np.max(np.abs(tr["v_hat"] - v))
    assert M["position_estimate_max_abs_error"] == np.max(np.abs(tr["x_hat"] - tr["x"]))
    # time metrics: dt times a count of ticks 0..n-1 (a state held over the tick that follows)
    B, C = sc.tire.B, sc.tire.C
    peak = math.tan(0.5 * math.pi / C) / B if C > 1 else math.inf   # Magic Formula peak: C atan(B s) = pi/2
    assert peak == pytest.approx(peak_slip(B, C), rel=4 * EPS)
    from onepedal.records import time_grid

    held = slice(0, n)
    past = driven_abs(tr, sc, "slip")[held] > peak  # the driven tires, what the bound is for
    # the usable friction: mu_usable, or mu_margin times the road's peak at the tick where the run knows or
    # estimates the friction; counted beyond the one tolerance (1 + MU_TOL)
    from onepedal.records import MU_TOL

    ct = sc.controller
    usable = (ct.mu_usable if ct.mu_source == "constant" else ct.mu_margin * sc.tire.D * tr["mu_scale"][held])
    mu_above = driven_abs(tr, sc, "mu_comb")[held] > usable * (1 + MU_TOL)  # combined: a curve's force counts
    above = mu_above | past
    sat = tr["saturated"][held] != 0
    # on the 1e-9 s grid, as every front end reports them (3165 * 0.01 = 31.650000000000002 is 31.65)
    assert M["time_past_peak_slip"] == time_grid(np.count_nonzero(past) * dt), (M["time_past_peak_slip"],
                                                                                 np.count_nonzero(past))
    assert M["time_above_mu_usable"] == time_grid(np.count_nonzero(above) * dt)
    assert M["time_mu_above_usable"] == time_grid(np.count_nonzero(mu_above) * dt)
    assert M["time_saturated"] == time_grid(np.count_nonzero(sat) * dt)


def check_saturation_flags(d: dict, r) -> None:
    """Bits of `saturated`: 1 the FCTS law saturated, 2 the actuator clipped, 4 Fx_f_cmd beyond the road."""
    tr, sc, kind = r.trace, r.scenario, r.controller
    bits = tr["saturated"].astype(int)
    assert np.array_equal(bits, tr["saturated"]) and np.all((bits >= 0) & (bits <= 7))
    fz = np.maximum(driven(tr, sc, "Fz"), 0.0)  # the loop's 'f' axle: the driven one
    if kind == "fc":  # FC has no friction bound: the column says so rather than show one it ignores
        assert np.all(np.isnan(tr["Fx_max"])), "Fx_max is NaN for FC"
    elif kind == "fcts" and sc.controller.fz_source == "ideal" and sc.sensor.kind == sc.estimator.kind == "ideal":
        cap = sc.controller.mu_usable * fz
        if sc.controller.lateral and np.any(tr["kappa"] != 0.0):
            # what the curve leaves (docs/model.md, curves): sqrt((mu F_z)^2 - F_y^2) with the law's F_y, from the
            # known speed and curvature (ideal sensing: the plant's, to a rounding)
            fy = np.abs(driven(tr, sc, "Fy"))
            cap = np.where(tr["kappa"] != 0.0, np.sqrt(np.maximum(cap * cap - fy * fy, 0.0)), cap)
            np.testing.assert_allclose(tr["Fx_max"], cap, rtol=1e-9, atol=1e-9, err_msg="Fx_max in a curve")
        else:
            assert np.array_equal(tr["Fx_max"], cap), "Fx_max = mu_usable Fz_f"
    demand = np.isfinite(tr["torque_demand"])  # a driver's demand: the arbiter saturates where it cuts it
    if kind in ("fcts", "fc"):  # the paper's laws: FCTS saturates when |F| > F_max, FC never
        # braking with the rear axle's friction brakes (a motor with them): the rear's bound adds to F_max below
        ac = sc.actuator
        free_share = ac.motor.brake_front_share if sc.powertrain.layout == "rwd" else 1 - ac.motor.brake_front_share
        rear = ac.kind == "motor" and ac.motor.brake_torque_max > 0 and free_share > 0  # the free axle's brakes
        lo = -(tr["Fx_max"] + (tr["Fx_max_r"] if rear else 0.0))
        want1 = ((tr["F_net"] > tr["Fx_max"]) | (tr["F_net"] < lo) if kind == "fcts"
                 else np.zeros(len(bits), bool))
        if kind == "fcts":
            want1 = np.where(demand, tr["torque_request_raw"] != tr["torque_demand"], want1)
        assert np.array_equal((bits & 1) != 0, want1), "bit 1: |F| > Fx_max (FCTS only)"
    clipped = tr["torque_request"] != tr["torque_request_raw"]
    if sc.powertrain.layout == "awd":  # either motor's request changed (the law's rear request: brake_r_request)
        clipped |= np.isfinite(tr["brake_r_request"]) & (tr["torque_request2"] != tr["brake_r_request"])
    assert np.array_equal((bits & 2) != 0, clipped), "bit 2: clipped"
    want4 = np.abs(tr["Fx_f_cmd"]) > (sc.tire.D * tr["mu_scale"]) * fz
    assert np.array_equal((bits & 4) != 0, want4), "bit 4: |Fx_f_cmd| > D mu_scale Fz_f"


CHECKS = {
    "reference": check_reference,
    "x_is_integral_of_v": check_x_is_integral_of_v,
    "force_balance": check_force_balance,
    "plant_algebra": check_plant_algebra,
    "energy_balance": check_energy_balance,
    "road": check_road,
    "metrics": check_metrics,
    "saturation_flags": check_saturation_flags,
}


#: Every registered controller gets the suites by being registered (raw passes a pedal's demand and tracks
#: nothing: the pedal built-ins run it through their own checks).
REGISTERED_LAWS = [c for c in stage_names("controller") if c != "raw"]


@pytest.mark.parametrize("check", list(CHECKS))
@pytest.mark.parametrize("controller", REGISTERED_LAWS)
@pytest.mark.parametrize("scenario", BUILTINS)
def test_builtin_trace_invariant(scenario, controller, check):
    refused = loop_problems(loop_params(load_scenario(scenario), {"controller": controller}))
    if refused:  # a law whose own check refuses the scenario (a speed law under a position scenario)
        pytest.skip(f"{controller} refuses {scenario}: {refused[0][0]}: {refused[0][1]}")
    r = builtin_run(scenario, controller)
    assert r.ok, r.status
    CHECKS[check](builtin_dict(scenario), r)


# --------------------------------------------------------------------------- named cases

def test_udds_reference_distance_is_the_integral_of_v_ref():
    """x_ref at the end of UDDS is about 11,990 m (the integral of the cycle), not 9e6 m."""
    cyc = load_cycle("udds")
    r = builtin_run("cycle-udds", "fcts")
    exact = float(np.sum(0.5 * (cyc.v_mps[1:] + cyc.v_mps[:-1]) * np.diff(cyc.t_s)))  # linear between samples
    assert 11_980 < exact < 12_000
    assert r.trace["x_ref"][-1] - r.trace["x_ref"][0] == pytest.approx(exact, rel=1e-12)
    assert r.metrics["distance"] == pytest.approx(exact, rel=1e-3)


#: (t_end, dt): k*dt == t_end exactly, and cases where n*dt rounds above t_end
#: (3090 * 0.01 = 30.900000000000002, 35 * 0.01 = 0.35000000000000003, 3 * 0.1 = 0.30000000000000004).
END_CASES = {"t_end-20s": (20.0, 0.01), "t_end-120s": (120.0, 0.01), "t_end-7s-dt-0.02": (7.0, 0.02),
             "t_end-30.9s": (30.9, 0.01), "t_end-0.35s": (0.35, 0.01), "t_end-0.3s-dt-0.1": (0.3, 0.1),
             "t_end-1.4s-dt-0.02": (1.4, 0.02)}


@pytest.mark.parametrize("case", list(END_CASES))
def test_segment_ending_at_t_end_holds_at_the_last_tick(case):
    """A segment [start, t_end) covers the whole run: its value holds at the last tick.

    Regression (found by this file; fixed in 09f93ea, time knots on the tick grid): where
    n*dt rounds above t_end (t_end-30.9s, t_end-0.35s, t_end-0.3s-dt-0.1, t_end-1.4s-dt-0.02)
    the core's last tick is at t = n*dt = 30.900000000000002 > 30.9, the left limit there
    was past the knot at 30.9, and every time signal fell back to its base at the last
    tick (v_ref 0 instead of 10, final_error 10 m/s). Repro::

        onepedal.simulate({"initial": {"v0": 10.0}, "sim": {"t_end": 30.9},
            "reference": {"kind": "speed", "speed": {"segments": [
                {"start": 0.0, "end": 30.9, "value": 10.0}]}}}).metrics["final_error"]  # was 10.0
    """
    t_end, dt = END_CASES[case]
    hold = 10.0
    sc = {"name": case, "mode": "speed", "initial": {"v0": hold}, "controller": {"sample_time": dt},
          "sim": {"t_end": t_end},
          "reference": {"kind": "speed", "speed": {"segments": [{"start": 0.0, "end": t_end, "value": hold}]}},
          "road": {"grade": {"segments": [{"start": 0.0, "end": t_end, "value": 2.0}]},
                   "friction": {"segments": [{"start": 0.0, "end": t_end, "value": 0.8}]}},
          "wind": {"speed": {"segments": [{"start": 0.0, "end": t_end, "value": 3.0}]},
                   "aero_factor": {"segments": [{"start": 0.0, "end": t_end, "value": 1.2}]}}}
    r = onepedal.simulate(sc)
    assert r.ok and r.t_end == t_end
    tr = r.trace
    got = {"v_ref": tr["v_ref"][-1], "grade": tr["grade"][-1], "mu_scale": tr["mu_scale"][-1],
           "wind": tr["wind"][-1], "aero_factor": tr["aero_factor"][-1]}
    want = {"v_ref": hold, "grade": math.radians(2.0), "mu_scale": 0.8, "wind": 3.0, "aero_factor": 1.2}
    assert got == pytest.approx(want, rel=1e-12), f"last tick at t = {tr['t'][-1]!r}"
    # no jump of v_ref at the last tick: the error moves by one tick's |a| dt at most
    assert abs(r.metrics["final_error"] - tr["error"][-2]) < 1e-3
    assert tr["x_ref"][-1] == pytest.approx(hold * t_end, rel=1e-12)


def test_wet_road_ice_patch_in_mu_is_scale_one_outside():
    """tire.D = 0.7, ice of peak friction 0.15 at x = 50-80 m in unit "mu", base unset:
    mu_scale is exactly 1.0 off the patch (the tire's own D, not 1/0.7) and 0.15/0.7 on it."""
    sc = {"name": "wet-ice", "mode": "speed", "tire": {"D": 0.7}, "controller": {"mu_usable": 0.6},
          "initial": {"v0": 12.0}, "sim": {"t_end": 12.0},
          "road": {"friction": {"by": "position", "unit": "mu",
                                "segments": [{"start": 50.0, "end": 80.0, "value": 0.15}]}}}
    r = onepedal.simulate(sc)
    assert r.ok
    x, ms = r.trace["x"], r.trace["mu_scale"]
    on = (x >= 50.0) & (x < 80.0)
    assert on.sum() > 100 and (~on).sum() > 100
    assert np.all(ms[~on] == 1.0)
    np.testing.assert_allclose(0.7 * ms[on], 0.15, rtol=4 * EPS)
    assert r.metrics["min_road_mu"] == pytest.approx(0.15, rel=4 * EPS)
    for check in ("road", "metrics", "force_balance"):
        CHECKS[check](sc, r)


@pytest.mark.parametrize("by", ["time", "position"])
def test_percent_grade_ramp_into_a_step(by):
    """A percent ramp followed by a step must run and give the grade the file says.

    Regression (found by this file in the then uncommitted percent-grade densification,
    ``profiles.percent_to_angle``; fixed by 09f93ea): the last sub-knot of a ramp was
    computed as t_i + 1.0 * (t_{i+1} - t_i), which can round one ulp above t_{i+1}; the
    step's jump knot at t_{i+1} then followed a larger knot, and the core refused the
    signal with a ValueError (not a ScenarioError) from ``simulate``. Repro::

        onepedal.simulate({"sim": {"t_end": 10.0}, "road": {"grade": {"unit": "percent",
            "segments": [{"start": 1.062, "end": 3.642, "from": 0.0, "to": 5.0},
                         {"start": 3.642, "end": 4.642, "value": 3.0}]}}})
        # was: ValueError: profiles: signal 'grade' is not well formed (...)
        # the same by position: a 0 -> 5 % ramp at x = 12.7-50.1 m, then 3 % for 10 m
    """
    a, b = (1.062, 3.642) if by == "time" else (12.7, 50.1)
    sc = {"name": "percent-ramp-step", "sim": {"t_end": 10.0}, "initial": {"v0": 15.0},
          "road": {"grade": {"unit": "percent", "by": by,
                             "segments": [{"start": a, "end": b, "from": 0.0, "to": 5.0},
                                          {"start": b, "end": b + 1.0, "value": 3.0}]}}}
    r = onepedal.simulate(sc)
    assert r.ok
    check_road(sc, r)


def test_wheel_spin_on_a_low_friction_road():
    """paper-speed on D = 0.25 with the controller's mu_usable 0.45: the wheel spins."""
    r = onepedal.simulate("paper-speed", overrides={"tire.D": 0.25})
    M = r.metrics
    assert M["time_past_peak_slip"] > 0
    assert M["time_above_mu_usable"] > 0
    assert M["time_saturated"] > 0
    assert M["min_road_mu"] == 0.25
    assert any("controller.mu_usable" in w for w in r.warnings), r.warnings
    d = dict(builtin_dict("paper-speed"))
    d["tire"] = {"D": 0.25}
    for check in CHECKS:
        CHECKS[check](d, r)


# --------------------------------------------------------------------------- generated scenarios

#: 9.7 and 14.7 s are not k*dt in floating point (970 * 0.01 = 9.700000000000001)
T_ENDS = [5.0, 8.0, 9.7, 10.0, 12.0, 14.7, 20.0]
DTS = [0.01, 0.005, 0.02]


@st.composite
def segments(draw, lo, hi, vlo, vhi, t_end=None, max_n=3):
    """Steps and ramps over [lo, hi] with values in [vlo, vhi]; sometimes one ends at t_end.

    Starts and ends are decimals with 3 digits, as a scenario file writes them: on a tick
    (a jump exactly at a tick) or at least 1 ms away from one (the core places a knot
    within 1e-9 s of a tick onto the tick, scenario._snap_to_ticks; a knot 1e-269 s after
    t = 0 is not what a file means)."""
    out = []
    for _ in range(draw(st.integers(0, max_n))):
        start = round(draw(st.floats(lo, hi - 0.5, allow_nan=False)), 3)
        if t_end is not None and draw(st.integers(0, 4)) == 0:
            end = t_end
            if end <= start:
                continue
        else:
            end = round(start + draw(st.floats(0.2, max(0.3, (hi - lo) / 2), allow_nan=False)), 3)
        val = st.floats(vlo, vhi, allow_nan=False)
        if draw(st.booleans()):
            out.append({"start": start, "end": end, "value": draw(val)})
        else:
            out.append({"start": start, "end": end, "from": draw(val), "to": draw(val)})
    return out


@st.composite
def env_profile(draw, units: dict, t_end: float, reach: float, base_default, allow_unset=False):
    """A road or wind profile: unit -> (lo, hi) value range, by time or by position."""
    unit = draw(st.sampled_from(sorted(units)))
    lo, hi = units[unit]
    by = draw(st.sampled_from(["time", "position"]))
    p = {"by": by, "unit": unit}
    if allow_unset and draw(st.booleans()):
        pass  # base unset
    elif draw(st.booleans()):
        p["base"] = draw(st.floats(lo, hi, allow_nan=False))
    elif base_default is not None:
        p["base"] = base_default
    if by == "time":
        p["segments"] = draw(segments(-2.0, t_end + 1.0, lo, hi, t_end=t_end))
    else:
        p["segments"] = draw(segments(-20.0, reach, lo, hi))
    return p


@st.composite
def scenarios(draw):
    t_end = draw(st.sampled_from(T_ENDS))
    dt = draw(st.sampled_from(DTS))
    D = draw(st.floats(0.3, 1.2))
    v0 = draw(st.floats(0.0, 25.0))
    x0 = draw(st.floats(-100.0, 100.0))
    mode = draw(st.sampled_from(["speed", "position"]))
    kind = draw(st.sampled_from(["acceleration", "speed", "position", "cycle"]))
    reach = x0 + 30.0 * t_end
    ref: dict = {"kind": kind}
    if kind == "acceleration":
        ref["acceleration"] = {"base": draw(st.floats(-0.3, 0.3)),
                               "segments": draw(segments(-2.0, t_end, -2.5, 2.5, t_end=t_end))}
    elif kind == "speed":
        unit = draw(st.sampled_from(["m/s", "km/h"]))
        k = 3.6 if unit == "km/h" else 1.0
        ref["speed"] = {"unit": unit, "base": draw(st.floats(0.0, 25.0)) * k,
                        "segments": draw(segments(-2.0, t_end, 0.0, 25.0 * k, t_end=t_end))}
    elif kind == "position":
        vr = draw(st.floats(2.0, 25.0))
        segs = [{"start": 0.0, "end": t_end, "from": x0, "to": x0 + vr * t_end}]
        if draw(st.booleans()):  # a second pace over part of the run (later segments override)
            a = draw(st.floats(0.5, t_end / 2))
            segs.append({"start": a, "end": t_end, "from": x0 + vr * a, "to": x0 + vr * a + draw(st.floats(1.0, 25.0)) * (t_end - a)})
        ref["position"] = {"base": x0, "segments": segs}
    else:
        ref["cycle"] = draw(st.sampled_from(sorted(CYCLES)))
    fr_unit = draw(st.sampled_from(["scale", "mu"]))
    fr_units = {"scale": (0.2, min(1.3, 1.5 / D))} if fr_unit == "scale" else {"mu": (0.08, 1.3)}
    d = {
        "name": "generated", "mode": mode,
        "tire": {"D": D},
        "controller": {"kind": draw(st.sampled_from(["fcts", "fc"])), "sample_time": dt,
                       "mu_usable": draw(st.floats(0.2, 0.9))},
        "initial": {"v0": v0, "x0": x0},
        "sim": {"t_end": t_end},
        "reference": ref,
        "road": {"grade": draw(env_profile({"deg": (-8.0, 8.0), "rad": (-0.14, 0.14), "percent": (-12.0, 12.0)},
                                           t_end, reach, 0.0)),
                 "friction": draw(env_profile(fr_units, t_end, reach, None, allow_unset=True)),
                 "grade_offset": draw(st.floats(-3.0, 3.0))},
        "wind": {"speed": draw(env_profile({"m/s": (-15.0, 15.0), "km/h": (-50.0, 50.0)}, t_end, reach, 0.0)),
                 "aero_factor": draw(env_profile({"-": (0.5, 2.0)}, t_end, reach, 1.0))},
    }
    return d


GENERATED = settings(max_examples=40, deadline=None, derandomize=True,
                     suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.mark.parametrize("check", list(CHECKS))
@GENERATED
@given(d=scenarios())
def test_generated_trace_invariant(check, d):
    r = onepedal.simulate(d)
    if not r.ok and check in ("energy_balance", "metrics"):
        return  # these need the whole run
    CHECKS[check](d, r)
