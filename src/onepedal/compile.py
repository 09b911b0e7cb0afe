"""Compile a validated scenario into the arguments of the C core: the second step of a run.

``compile_scenario`` turns a scenario (:func:`onepedal.scenario.load_scenario`) into the plant's and the
loop's parameter structs (each stage's from its field table, :mod:`onepedal.stages`), the run's configuration
and every signal as knots (:mod:`onepedal.profiles`); the core runs it (docs/architecture.md, one run from file
to results). A profile's CSV file is read here, once: the warnings read the compiled knots.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import _core
from . import profiles as prof
from . import stages as stg
from .cycles import load_cycle
from .scenario import ScenarioError
from .schema import MAX_TRACE_ROWS, Scenario, check_range

__all__ = ["compile_scenario", "Compiled", "c_params", "env_arrays", "CONTROLLER_KINDS", "REF_KINDS",
           "SAMPLED_COLUMNS", "reference_constants", "check_total_grade", "profile_fn", "VEHICLE_KEYS",
           "POWERTRAIN_KEYS", "LAYOUTS"]


@dataclass
class Compiled:
    """A scenario turned into the arguments of ``_core.run``.

    ``profiles`` holds the signals as knots (``ref_*``, ``grade_*``, ``wind_*``,
    ``aero_*``, ``mu_*``); the core evaluates them every tick, so a run's memory
    does not grow with its length.

    Attributes
    ----------
    vehicle : dict
        The C struct ``op_vehicle_params`` as field -> value.
    powertrain : dict
        ``op_powertrain_params``.
    loop : dict
        Role -> the stage's kind and fields (``op_loop_params``).
    config : dict
        The run's configuration: ``dt_s``, ``n_steps``, trace decimation, integrator settings.
    profiles : dict
        The signals as knots, and the run's constants.
    x0 : ndarray
        The initial plant state.
    """

    vehicle: dict
    powertrain: dict
    loop: dict
    config: dict
    profiles: dict
    x0: np.ndarray

    @property
    def t(self) -> np.ndarray:
        """The tick grid t = k*dt [s] (docs/architecture.md, principle 4)."""
        return np.arange(self.config["n_steps"] + 1, dtype=float) * self.config["dt_s"]

    def sampled(self) -> dict[str, np.ndarray]:
        """The time signals on the tick grid, evaluated by the core exactly as a run sees them.

        Keys ``x_ref_m``, ``v_ref_mps``, ``a_ref_mps2``, ``grade_rad`` (offset included),
        ``wind_mps``, ``aero_factor``, ``mu_scale``; a channel placed against position is NaN.
        O(ticks) memory: for plots, reports and tests, not needed by a run. Evaluated once and
        cached; the arrays are read-only.
        """
        cached = self.__dict__.get("_sampled")
        if cached is None:  # evaluated once per compiled scenario (the arrays are read-only)
            arr = _core.sample_profiles(self.config, self.profiles)
            cached = {k: arr[:, i].copy() for i, k in enumerate(SAMPLED_COLUMNS)}
            for v in cached.values():
                v.setflags(write=False)
            self.__dict__["_sampled"] = cached
        return dict(cached)


def profile_fn(p, scale: float, base_dir: Path | None, label: str, percent: bool = False,
                source: str = "scenario", tire_D: float | None = None) -> prof.PiecewiseLinear:
    """The piecewise-linear function of a profile, in SI units.

    A CSV series is read here (first column ``t_s`` or ``x_m`` after ``by``); its
    values are checked against the profile's range in its declared unit, and the
    message names the scenario file, the key, the CSV file and the line.
    """
    if p.csv is not None:
        path = prof.csv_path(p.csv, base_dir)
        index = "x_m" if p.by == "position" else "t_s"
        try:
            t, y, lines = prof.read_series_csv_lines(path, index_column=index, value_unit=p.unit,
                                                     allowed_units=list(type(p).VALUE_RANGES))
        except prof.CsvError as exc:
            raise ScenarioError([f"{label}.csv: {exc}"], source) from None
        lo, hi, lo_open, hi_open = type(p).VALUE_RANGES[p.unit]  # the schema's range of the unit, as data
        meta = {"unit": p.unit, "lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open}
        bad = (y <= lo) if lo_open else (y < lo)
        bad |= (y >= hi) if hi_open else (y > hi)
        if tire_D is not None:  # road friction: the peak friction the tire sees
            mu = y if p.unit == "mu" else y * tire_D
            bad |= ~((mu > 0.0) & (mu <= 1.5))
        problems = []
        for i in np.flatnonzero(bad)[:5]:  # vectorised check; the first few rows are named
            v = float(y[i])
            try:
                _check_range_value(v, meta)
                mu = v if p.unit == "mu" else v * tire_D
                msg = f"peak friction {mu:g} (tire.D = {tire_D:g}) is outside the allowed range (0, 1.5]"
            except ValueError as exc:
                msg = str(exc)
            problems.append(f"{label}.csv: {path}:{lines[i]}: {msg}")
        if np.count_nonzero(bad) > len(problems):
            problems.append(f"{label}.csv: {path}: {np.count_nonzero(bad) - len(problems)} more rows out of range")
        if problems:
            raise ScenarioError(problems, source)
        if percent:
            return _percent(prof.from_samples(t, y), label, source)
        return prof.from_samples(t, y * scale)
    if percent:
        return _percent(prof.from_segments(p.base, p.segments), label, source)
    # road friction with no base: the tire's own D outside the segments, scale 1 exactly
    base_si = 1.0 if (tire_D is not None and p.base is None) else None
    return prof.from_segments(p.base, p.segments, scale, base_si=base_si)


def _percent(f: prof.PiecewiseLinear, label: str, source: str) -> prof.PiecewiseLinear:
    """A grade linear in percent (as the file says) as knots of the angle, within 1e-7 rad."""
    try:
        return prof.percent_to_angle(f)
    except ValueError as exc:
        raise ScenarioError([f"{label}: {exc}"], source) from None


def _check_range_value(v: float, meta: dict) -> None:
    check_range(float(v), meta)


#: Reference kinds of the C core (op_ref_kind).
REF_KINDS = {"acceleration": 0, "speed": 1, "position": 2, "cycle": 1, "pedal": 0}


def _reference(sc: Scenario, base_dir: Path | None, source: str = "scenario") -> dict:
    """The reference as knots for the core: kind, signal and integration constants.

    The core derives x_ref, v_ref and a_ref from the pieces (exact integrals of an
    acceleration or speed profile, the slope of a position profile), so that x_ref
    is the integral of v_ref by construction.
    """
    ref = sc.reference
    if ref.kind == "pedal":
        # no trajectory: the driver stage gives the controller a demand and no reference (its x_ref, v_ref,
        # a_ref are NaN); the core still takes a reference, the coast from v0 that nothing reads
        f = prof.PiecewiseLinear(np.array([0.0]), np.array([0.0]))
    elif ref.kind == "acceleration":
        f = profile_fn(ref.acceleration, 1.0, base_dir, "reference.acceleration", source=source)
    elif ref.kind == "position":
        f = profile_fn(ref.position, 1.0, base_dir, "reference.position", source=source)
    elif ref.kind == "speed":
        f = profile_fn(ref.speed, prof.unit_scale(ref.speed.unit), base_dir, "reference.speed", source=source)
    else:
        try:
            cyc = load_cycle(ref.cycle)
        except KeyError as exc:
            raise ScenarioError([f"reference.cycle: {exc.args[0]}"], source) from None
        f = prof.from_samples(cyc.t_s, cyc.v_mps)
    x0_ref, v0_ref = reference_constants(ref.kind, sc.initial.x0, sc.initial.v0)
    return dict(ref_kind=REF_KINDS[ref.kind], ref_s=np.ascontiguousarray(f.t, dtype=float),
                ref_y=np.ascontiguousarray(f.y, dtype=float), ref_x0_m=float(x0_ref), ref_v0_mps=float(v0_ref))


def reference_constants(kind: str, x0: Any, v0: Any) -> tuple[Any, Any]:
    """The integration constants (x_ref(0), v_ref(0)) a reference kind starts from (0 where it does not
    integrate): the one rule, used by single runs and, with arrays, by batches."""
    zero = np.zeros_like(np.asarray(x0, dtype=float)) if np.ndim(x0) else 0.0
    x_ref0 = x0 if kind != "position" else zero
    v_ref0 = v0 if kind == "acceleration" else (np.zeros_like(np.asarray(v0, dtype=float)) if np.ndim(v0) else 0.0)
    return x_ref0, v_ref0


#: Registered controllers (the core's registry, op_loop.h); an unknown name is refused.
CONTROLLER_KINDS = stg.names("controller")


#: The scenario key each field of op_vehicle_params (op_plant.h) is filled from: the one table,
#: read by :func:`c_params` and by the FMU exporter (both tires take tire.B, C and D).
VEHICLE_KEYS = dict(m_kg="vehicle.mass", lf_m="vehicle.lf", lr_m="vehicle.lr", h_cg_m="vehicle.h_cg",
                    h_a_m="vehicle.h_a", cd="vehicle.cd", area_m2="vehicle.area", rho_kgpm3="vehicle.rho",
                    g_mps2="vehicle.g", r_w_m="vehicle.wheel_radius", J_w_kgm2="vehicle.wheel_inertia",
                    f_roll="vehicle.f_roll", v_roll_eps_mps="vehicle.v_roll_eps", v_slip_eps_mps="tire.v_slip_eps",
                    v_brake_eps_mps="vehicle.brake_stick_speed", B_f="tire.B", C_f="tire.C", D_f="tire.D",
                    B_r="tire.B", C_r="tire.C", D_r="tire.D")
#: The same for op_powertrain_params.
POWERTRAIN_KEYS = dict(omega_n_radps="powertrain.omega_n", zeta="powertrain.zeta", layout="powertrain.layout")
#: The choices of powertrain.layout, from the actuator's row that owns it: the plant drives the axle the
#: actuator's motor drives (the core refuses a plant and an actuator that disagree).
LAYOUTS = stg.owned_fields("powertrain")["powertrain.layout"].choices


def c_params(sc: Any, kind: str) -> tuple[dict, dict, dict]:
    """C-level parameter dicts from a scenario: the plant's (op_vehicle_params, op_powertrain_params)
    and the loop's (each stage with the fields of its table, filled from their scenario keys).

    ``kind`` names the controller (it overrides ``controller.kind``). Works on anything with the
    scenario's attributes, so the batch API evaluates it once with numpy arrays in place of varied
    values. An unknown stage or choice raises ScenarioError naming the key; nothing maps onto a known one.
    """
    vehicle, powertrain = stg.values(sc, VEHICLE_KEYS), stg.values(sc, POWERTRAIN_KEYS)
    powertrain["layout"] = float(LAYOUTS.index(powertrain["layout"]))  # validated: one of the choices
    if kind not in CONTROLLER_KINDS:
        raise ScenarioError([f"unknown controller '{kind}' (one of {', '.join(CONTROLLER_KINDS)})"], "controller.kind")
    try:
        loop = stg.loop_params(sc, {"controller": kind})
    except stg.UnknownStage as exc:
        raise ScenarioError([str(exc)], "loop") from None
    if kind != sc.controller.kind and all(np.ndim(v) == 0 for d in loop.values() for v in d.values()):
        # another law than the scenario's (--controller): what it needs of the loop, as the validator checks
        problems = stg.loop_problems(loop)
        if problems:
            raise ScenarioError([f"{k}: {text}" for k, text in problems],
                                  getattr(sc, "_source", None) or getattr(sc, "name", "scenario"))
    return vehicle, powertrain, loop


#: Columns of ``_core.sample_profiles`` (op_profiles_sample).
SAMPLED_COLUMNS = ("x_ref_m", "v_ref_mps", "a_ref_mps2", "grade_rad", "wind_mps", "aero_factor", "mu_scale")


def env_arrays(c: "Compiled") -> dict[str, np.ndarray]:
    """The environment time signals of a compiled scenario on its tick grid (as the core evaluates them).

    Channels given against position depend on the run: they are NaN here (read them from the trace)."""
    return {k: v for k, v in c.sampled().items() if k in ("grade_rad", "wind_mps", "aero_factor", "mu_scale")}


def _snap_to_ticks(s: np.ndarray, dt: float) -> np.ndarray:
    """Time knots that are a tick in decimal (30.9 s at 10 ms) placed exactly on the tick k*dt.

    The core's tick times are k*dt in floating point (3090 * 0.01 = 30.900000000000002), so
    a knot written as 30.9 would fall an ulp before its tick: a step would start a tick
    late, and a segment ending at t_end would miss the last tick. Knots within 1e-9 s
    (relative, at most 1e-6 of a tick) of a tick move onto it; the others stay.
    """
    s = np.asarray(s, dtype=float)
    k = np.round(s / dt)
    grid = k * dt  # the same IEEE product as the core's (op_real)k * dt
    close = np.abs(s - grid) <= np.minimum(1e-9 * np.maximum(1.0, np.abs(s)), 1e-6 * dt)
    out = np.where(close, grid, s)
    # never more than a jump (two equal knots) and never out of order
    if np.any(np.diff(out) < 0) or (out.size > 2 and np.any(out[2:] == out[:-2])):
        return s
    return out


def _signal(prefix: str, fn: prof.PiecewiseLinear, by: str, dt: float | None = None) -> dict:
    s = np.ascontiguousarray(fn.t, dtype=float)
    if by == "time" and dt is not None:
        s = np.ascontiguousarray(_snap_to_ticks(s, dt))
    return {f"{prefix}_s": s, f"{prefix}_y": np.ascontiguousarray(fn.y, dtype=float),
            f"{prefix}_by": 0 if by == "time" else 1}


def compile_scenario(sc: Scenario, *, controller: str | None = None, trace: bool = True) -> Compiled:
    """Turn a validated scenario into C structs (as dicts) and its signals as knots.

    Parameters
    ----------
    sc : Scenario
        A validated scenario (:func:`load_scenario`).
    controller : str, optional
        A registered controller that overrides ``controller.kind``.
    trace : bool
        Size the run for a trace (the row limit of a traced run applies).

    Returns
    -------
    Compiled

    Raises
    ------
    ScenarioError
        For what only the profiles show (CSV files, the total grade), naming the
        scenario file and the key.
    """
    base_dir = sc._base_dir
    source = sc._source or sc.name
    tire, ct = sc.tire, sc.controller
    kind = controller if controller is not None else ct.kind
    if kind not in CONTROLLER_KINDS:
        raise ScenarioError([f"unknown controller '{kind}' (one of {', '.join(CONTROLLER_KINDS)})"], source)
    dt = ct.sample_time
    n = int(round(sc.sim.t_end / dt))

    if trace and sc.sim.trace_every > 0 and n // sc.sim.trace_every + 1 > MAX_TRACE_ROWS:
        # only a traced run needs the rows; a metrics-only run of any length is fine
        raise ScenarioError([f"sim.trace_every: the trace would have {n // sc.sim.trace_every + 1:d} rows (limit "
                             f"{MAX_TRACE_ROWS:d}): raise sim.trace_every, set it to 0, or run without a trace"],
                            source)
    vehicle, powertrain, loop = c_params(sc, kind)
    config = dict(dt_s=dt, n_steps=n, substeps=sc.sim.substeps, tol_mps=sc.sim.tol, jac_every=sc.sim.jac_every,
                  trace_every=sc.sim.trace_every if trace else 0,
                  torque_steady_init=1 if sc.sim.torque_steady_init else 0, v_max_mps=sc.sim.v_max,
                  mu_usable=ct.mu_usable, mu_margin_road=0.0 if ct.mu_source == "constant" else ct.mu_margin,
                  mode=0 if sc.mode == "speed" else 1)

    profiles: dict[str, Any] = _reference(sc, base_dir, source)
    profiles["ref_s"] = np.ascontiguousarray(_snap_to_ticks(profiles["ref_s"], dt))
    g = sc.road.grade
    gfun = profile_fn(g, prof.unit_scale(g.unit) if g.unit != "percent" else 1.0, base_dir, "road.grade",
                       percent=g.unit == "percent", source=source)
    profiles.update(_signal("grade", gfun, g.by, dt))
    fr = sc.road.friction
    fscale = 1.0 / tire.D if fr.unit == "mu" else 1.0
    ffun = profile_fn(fr, fscale, base_dir, "road.friction", source=source, tire_D=tire.D)
    fvals = ffun.y
    if np.any(fvals * tire.D <= 0) or np.any(fvals * tire.D > 1.5 * (1 + 1e-12)):  # validated above; a guard
        raise ScenarioError([f"road.friction: peak friction D*scale must be in (0, 1.5], got "
                             f"{float(np.min(fvals * tire.D)):g}..{float(np.max(fvals * tire.D)):g}"], source)
    profiles.update(_signal("mu", ffun, fr.by, dt))
    cv = sc.road.curvature
    cfun = profile_fn(cv, 1.0, base_dir, "road.curvature", source=source)
    if np.any(cfun.y != 0.0):  # a straight road runs the paper's plant, no signal
        profiles.update(_signal("curv", cfun, cv.by, dt))
    w = sc.wind.speed
    wfun = profile_fn(w, prof.unit_scale(w.unit), base_dir, "wind.speed", source=source)
    profiles.update(_signal("wind", wfun, w.by, dt))  # by position: a gust tied to a place (a bridge, a gap)
    af = sc.wind.aero_factor
    afun = profile_fn(af, 1.0, base_dir, "wind.aero_factor", source=source)
    profiles.update(_signal("aero", afun, af.by, dt))
    if sc.reference.kind == "pedal":
        pfun = profile_fn(sc.reference.pedal, 1.0, base_dir, "reference.pedal", source=source)
        profiles.update(_signal("pedal", pfun, "time", dt))
    profiles["grade_offset_rad"] = math.radians(sc.road.grade_offset)
    check_total_grade(gfun.y, np.array([profiles["grade_offset_rad"]]), source)
    for k, v in profiles.items():
        if (isinstance(v, np.ndarray) and not np.all(np.isfinite(v))) or (isinstance(v, float) and not math.isfinite(v)):
            raise ScenarioError([f"profile {k}: non-finite values"], source)
    x0 = np.zeros(_core.NX)  # [x, v, omega_f, omega_r, T, dT, T2, dT2]: the runner sets the wheels rolling
    x0[0], x0[1] = sc.initial.x0, sc.initial.v0
    return Compiled(vehicle, powertrain, loop, config, profiles, x0)


def check_total_grade(grade_rad: np.ndarray, offset_rad: np.ndarray, source: str) -> None:
    """Refuse a grade signal plus offset beyond 45 deg anywhere (every offset of a batch at once)."""
    lo, hi = float(np.min(grade_rad)), float(np.max(grade_rad))
    worst = np.maximum(np.abs(lo + offset_rad), np.abs(hi + offset_rad))
    bad = worst > math.radians(45) * (1 + 1e-12)
    if np.any(bad):
        i = int(np.argmax(bad))
        w = lo + offset_rad[i] if abs(lo + offset_rad[i]) >= abs(hi + offset_rad[i]) else hi + offset_rad[i]
        where = f" (run {i})" if offset_rad.size > 1 else ""
        raise ScenarioError([f"road.grade: the grade profile plus road.grade_offset reaches {math.degrees(w):g} deg"
                             f"{where}; |grade| must be at most 45 deg (100%), allowed range [-45, 45] deg"], source)
