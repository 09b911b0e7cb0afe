"""``onepedal reproduce``: rerun the paper's study and write a report a reviewer can trust.

Every number in the report is read from the runs (or from the paper's text,
quoted in :data:`PAPER`); the discussion is generated from comparisons of those
numbers, and the claims it makes are returned so tests can assert them.
"""
from __future__ import annotations

import base64
import csv
import html
import json
import math
import numbers
import os
import platform
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__, plots
from .scenario import compile_scenario, env_arrays, load_scenario
from pydantic import BaseModel

from .schema import Scenario
from .simulate import Result, simulate

__all__ = ["reproduce", "PAPER", "UNIT_CANDIDATES", "infer_units", "unavoidable_error", "traction_limits",
           "ReportData", "OPEN_PARAMS", "MIN_FIT_BUDGET", "check_workers", "check_fit_budget"]

MANEUVERS = ("paper-speed", "paper-position")
CONTROLLERS = ("fcts", "fc")
KMH = 3.6

#: The paper's numbers (Tables 2-3 and Sec. 4 text), units not stated (docs/paper-notes.md 8).
PAPER = {
    "paper-speed": {
        "table": "Table 2",
        "tracking_error_integral": {"fcts": 69.64, "fc": 220.0},
        "torque_integral": {"fcts": 42.36, "fc": 76.31},
        "power_integral": {"fcts": 1.41, "fc": 27.17},
        # "worst-case tracking error ... approximately 11 km/h ... FC ... about 27 km/h" (Sec. 4.1)
        "max_abs_error": {"fcts": 11.0 / KMH, "fc": 27.0 / KMH},
    },
    "paper-position": {
        "table": "Table 3",
        "tracking_error_integral": {"fcts": 149.06, "fc": 604.4},
        "torque_integral": {"fcts": 49.54, "fc": 92.18},
        "power_integral": {"fcts": 1.37, "fc": 39.11},
        # "maximum position tracking error for the FC controller is approximately 30 m ... FCTS ... 15 m"
        "max_abs_error": {"fcts": 15.0, "fc": 30.0},
    },
}
TABLE_ROWS = [("tracking_error_integral", "integral |e| dt"), ("torque_integral", "integral |tau_f| dt"),
              ("power_integral", "integral |tau_f omega| dt")]

#: Candidate units of the paper's table entries: (label, factor from SI), per (maneuver, metric).
UNIT_CANDIDATES = {
    ("paper-speed", "tracking_error_integral"): [("m (SI, m/s*s)", 1.0), ("km/h*s", KMH)],
    ("paper-position", "tracking_error_integral"): [("m*s (SI)", 1.0), ("km*s", 1e-3)],
    ("paper-speed", "torque_integral"): [("N*m*s (SI)", 1.0), ("kN*m*s", 1e-3)],
    ("paper-position", "torque_integral"): [("N*m*s (SI)", 1.0), ("kN*m*s", 1e-3)],
    ("paper-speed", "power_integral"): [("J (SI)", 1.0), ("kJ", 1e-3), ("MJ", 1e-6), ("kWh", 1 / 3.6e6)],
    ("paper-position", "power_integral"): [("J (SI)", 1.0), ("kJ", 1e-3), ("MJ", 1e-6), ("kWh", 1 / 3.6e6)],
}

#: Values the paper leaves open (docs/paper-notes.md 5, 6, 9): key -> (label, plausible range, why the range).
OPEN_PARAMS = {
    "initial.v0": ("initial speed v0 [m/s]", (0.0, 25.0), "not stated; from standstill to 90 km/h"),
    "powertrain.omega_n": ("powertrain omega_n [rad/s]", (5.0, 100.0), "not stated; 1-16 Hz torque bandwidth"),
    "powertrain.zeta": ("powertrain zeta [-]", (0.3, 1.5), "not stated; underdamped to overdamped"),
    "controller.r": ("FCTS ratio r [-]", (1.1, 10.0), "paper: only r > 1"),
    "controller.K": ("FC speed gain K [m/s^2]", (0.5, 20.0), "not stated (docs/paper-notes.md 7)"),
    "controller.K1": ("FC position gain K1 [m/s^2]", (0.2, 10.0), "not stated (docs/paper-notes.md 7)"),
    "controller.K2": ("FC position gain K2 [m/s^2]", (0.5, 20.0), "not stated (docs/paper-notes.md 7)"),
    "front_load": ("static front load share l_r/L [-]", (0.4, 0.6),
                   "Table 1 gives 0.40, unusual for front drive (docs/paper-notes.md 9); the wheelbase 2.6 m is kept"),
    "vehicle.wheel_inertia": ("front axle inertia J_w [kg m^2]", (1.632, 6.528),
                              "per wheel or per axle not stated (docs/paper-notes.md 5): 3.264/2 to 2x3.264"),
}

WHEELBASE = 2.6  # lf + lr of Table 1 [m]

#: Value sets of the one-at-a-time sensitivity: the defaults, then each open value at both ends of its range.
N_SENSITIVITY_SETS = 1 + 2 * len(OPEN_PARAMS)
#: Fewest sets of each search stage (Latin hypercube, local refinement) that still make it a search.
MIN_STAGE_SETS = 4
#: Smallest useful ``fit_budget``: the full sensitivity table plus both search stages at their minimum.
MIN_FIT_BUDGET = N_SENSITIVITY_SETS + 2 * MIN_STAGE_SETS


def _check_int(name: str, value: Any, minimum: int, why: str = "") -> int:
    """``value`` as an int >= ``minimum``, or ValueError naming ``name`` and the allowed range."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer >= {minimum}{why}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}{why}, got {value}")
    return int(value)


def check_workers(workers: Any, name: str = "workers") -> int:
    """Worker threads for the study: None means all cores; otherwise an integer >= 1 (ValueError if not)."""
    if workers is None:
        return os.cpu_count() or 1
    return _check_int(name, workers, 1, " (omit it for all cores)")


def check_fit_budget(budget: Any, name: str = "fit_budget") -> int:
    """Value sets the study may evaluate: an integer >= :data:`MIN_FIT_BUDGET` (ValueError if not)."""
    return _check_int(name, budget, MIN_FIT_BUDGET,
                      f" ({N_SENSITIVITY_SETS} sensitivity sets + {MIN_STAGE_SETS} global + {MIN_STAGE_SETS} local)")


# --------------------------------------------------------------------------- physics checks

def traction_limits(sc: Scenario, v: np.ndarray, grade: np.ndarray, aero_factor: np.ndarray,
                    wind: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray]:
    """Largest and smallest accelerations the front axle can give at friction ``mu``.

    From Eqs 1, 4, 5 with F_xf = +-mu F_zf(a) and a free-rolling rear axle
    (F_xr = -f_roll F_zr(a)), solved for a in closed form (as in the plant).
    """
    veh = sc.vehicle
    m, g, h, L, ha, f = veh.mass, veh.g, veh.h_cg, veh.lf + veh.lr, veh.h_a, veh.f_roll
    va = v + wind
    Fa = 0.5 * veh.rho * veh.cd * veh.area * aero_factor * va * abs(va)
    s, c = (math.sin(grade), math.cos(grade)) if isinstance(grade, float) else (np.sin(grade), np.cos(grade))
    Af = (m * g * veh.lr * c - m * h * g * s - Fa * ha) / L
    Ar = (m * g * veh.lf * c + m * h * g * s + Fa * ha) / L
    out = []
    for sign in (1.0, -1.0):
        # m a = sign mu (Af - m h a / L) - f (Ar + m h a / L) - m g s - Fa
        num = sign * mu * Af - f * Ar - m * g * s - Fa
        den = m + sign * mu * m * h / L + f * m * h / L
        out.append(num / den)
    return out[0], out[1]


def _ideal_tracker(sc: Scenario, c, mu: float, k0: int = 0, stop_on_recovery: bool = False) -> np.ndarray:
    """Speed error of the ideal friction-limited tracker from tick k0 (e = 0 there)."""
    dt = sc.controller.sample_time
    p, env = c.sampled(), env_arrays(c)
    a_ref, v_ref = p["a_ref_mps2"], p["v_ref_mps"]
    grade = env["grade_rad"]  # offset included (op_profiles_sample)
    af, wind = env["aero_factor"], env["wind_mps"]
    e = np.zeros_like(c.t)
    left = False
    for k in range(k0, len(c.t) - 1):
        v = v_ref[k] + e[k]
        amax, amin = traction_limits(sc, float(v), float(grade[k]), float(af[k]), float(wind[k]), mu)
        # ask for a_ref plus the correction back to zero error, within the capacity
        a = min(max(a_ref[k] - e[k] / dt, float(amin)), float(amax))
        e[k + 1] = e[k] + (a - a_ref[k]) * dt
        left = left or abs(e[k + 1]) > 1e-9
        if stop_on_recovery and left and abs(e[k + 1]) <= 1e-9:
            break
    return e


def unavoidable_error(sc: Scenario, mu: float) -> dict[str, Any]:
    """Tracking error that a controller limited to ``mu`` F_zf cannot avoid.

    Speed: an ideal tracker follows the reference exactly while the reference asks for
    less than the front axle can give at friction ``mu`` and uses all of it otherwise;
    its speed error e_lb obeys de/dt = a_max(v) - a_ref while behind (a_min - a_ref while
    ahead) and returns to zero as fast as the capacity allows. Any controller starting on
    the reference has a speed error at least as large (comparison principle), so max|e_lb|
    and int|e_lb| dt bound the speed results from below.

    Position: for each window where the reference asks for more than the capacity, the
    ideal tracker enters on the reference (e = de/dt = 0); the integral of its speed error
    until the speed error is recovered is the position error it cannot avoid. The largest
    over the windows bounds max|e_x| of a controller that enters the windows on the
    reference (a position controller that enters a window ahead of the reference in speed
    can do better; the report says so).
    """
    c = compile_scenario(sc, trace=False)
    t = c.t
    dt = sc.controller.sample_time
    e = _ideal_tracker(sc, c, mu)
    p, env = c.sampled(), env_arrays(c)
    grade = env["grade_rad"]  # offset included (op_profiles_sample)
    amax, amin = traction_limits(sc, p["v_ref_mps"], grade, env["aero_factor"], env["wind_mps"], mu)
    over = (p["a_ref_mps2"] > amax) | (p["a_ref_mps2"] < amin)
    starts = [k for k in range(len(t)) if over[k] and (k == 0 or not over[k - 1])]
    best_x, windows = 0.0, []
    for k0 in starts:
        ew = _ideal_tracker(sc, c, mu, k0, stop_on_recovery=True)
        dx = float(np.sum(0.5 * (ew[1:] + ew[:-1]) * dt))
        windows.append({"t_start": float(t[k0]), "position_error": abs(dx), "speed_error": float(np.max(np.abs(ew)))})
        best_x = max(best_x, abs(dx))
    return {"t": t, "e_speed": e, "max_speed_error": float(np.max(np.abs(e))),
            "speed_error_integral": float(np.sum(0.5 * (np.abs(e[1:]) + np.abs(e[:-1])) * dt)),
            "max_position_error": best_x, "windows": windows}


def infer_units(ours: dict[str, dict[str, float]], maneuver: str, metric: str) -> tuple[str, float, float]:
    """Pick the candidate unit that brings both controllers closest to the paper (log distance).

    Returns (label, factor from SI, rms log10 distance).
    """
    best = None
    for label, fac in UNIT_CANDIDATES[(maneuver, metric)]:
        d = [math.log10(max(ours[c][metric] * fac, 1e-300) / PAPER[maneuver][metric][c]) for c in CONTROLLERS]
        score = math.sqrt(sum(x * x for x in d) / len(d))
        if best is None or score < best[2]:
            best = (label, fac, score)
    return best


# --------------------------------------------------------------------------- assumption study

def _params_for(values: dict[str, float]) -> dict[str, float]:
    """Turn study values into scenario keys (front_load -> lf, lr with the wheelbase kept)."""
    out = {}
    for k, v in values.items():
        if k == "front_load":
            out["vehicle.lr"] = v * WHEELBASE
            out["vehicle.lf"] = (1.0 - v) * WHEELBASE
        else:
            out[k] = v
    return out


def _eval_sets(sets: list[dict[str, float]], workers: int, progress=None) -> list[dict[str, dict[str, dict]]]:
    """Run every (maneuver, controller) for each value set; returns metrics per set."""
    from .batch import simulate_batch

    n = len(sets)
    keys = sorted({k for s in sets for k in _params_for(s)})
    cols = {k: np.array([_params_for(s).get(k, np.nan) for s in sets]) for k in keys}
    out: list[dict] = [{m: {} for m in MANEUVERS} for _ in range(n)]
    for m in MANEUVERS:
        for c in CONTROLLERS:
            # keys that do not apply to this pairing are still valid: pass them all
            b = simulate_batch(m, cols, controller=c, workers=workers)
            for i in range(n):
                out[i][m][c] = {k: float(v[i]) for k, v in b.metrics.items()}
                out[i][m][c]["status"] = str(b.status[i])
            if progress is not None:
                progress(n)
    return out


def _distance(res: dict[str, dict[str, dict]], units: dict | None = None) -> tuple[float, dict]:
    """RMS log10 distance to the paper's Tables 2-3 and stated worst errors, and per-entry residuals.

    Units of each table row are the candidate closest to the paper for that set (they are
    unknown, docs/paper-notes.md 8) unless ``units`` fixes them.
    """
    resid = {}
    for m in MANEUVERS:
        if any(res[m][c]["status"] != "ok" for c in CONTROLLERS):
            return math.inf, {}
        for metric, _ in TABLE_ROWS:
            if units is not None:
                lab, fac = units[(m, metric)]
            else:
                lab, fac, _ = infer_units(res[m], m, metric)
            for c in CONTROLLERS:
                resid[(m, metric, c)] = math.log10(max(res[m][c][metric] * fac, 1e-300) / PAPER[m][metric][c])
        for c in CONTROLLERS:
            resid[(m, "max_abs_error", c)] = math.log10(res[m][c]["max_abs_error"] / PAPER[m]["max_abs_error"][c])
    d = math.sqrt(sum(v * v for v in resid.values()) / len(resid))
    return d, resid


def _defaults() -> dict[str, float]:
    sc = load_scenario("paper-speed")
    d = {}
    for k in OPEN_PARAMS:
        if k == "front_load":
            d[k] = sc.vehicle.lr / (sc.vehicle.lf + sc.vehicle.lr)
        else:
            a, b = k.split(".")
            d[k] = float(getattr(getattr(sc, a), b))
    return d


def assumption_study(budget: int = 400, workers: int | None = None, seed: int = 1, quiet: bool = False) -> dict:
    """Sensitivity table and a search for the open values that best match the paper.

    ``budget`` counts value sets; each set costs 4 simulations (2 maneuvers x 2 controllers).
    Exactly ``budget`` sets are evaluated: the sensitivity sets (defaults, and each open value at
    both ends of its range), then 60% of the rest in a Latin hypercube and the remainder in a
    local refinement. ``budget`` must be at least :data:`MIN_FIT_BUDGET` and ``workers`` (None:
    all cores) at least 1; ValueError otherwise.
    """
    budget = check_fit_budget(budget, "budget")
    workers = check_workers(workers)
    names = list(OPEN_PARAMS)
    lo = np.array([OPEN_PARAMS[k][1][0] for k in names])
    hi = np.array([OPEN_PARAMS[k][1][1] for k in names])
    base = _defaults()
    n_sens = N_SENSITIVITY_SETS
    rest = budget - n_sens  # >= 2 * MIN_STAGE_SETS
    n_global = min(max(MIN_STAGE_SETS, int(0.6 * rest)), rest - MIN_STAGE_SETS)
    n_local = rest - n_global
    total = 4 * budget

    from contextlib import nullcontext

    if quiet:
        bar_ctx = nullcontext(None)
    else:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        bar_ctx = Progress(TextColumn("assumption study"), BarColumn(), TextColumn("{task.completed}/{task.total} runs"),
                           TimeElapsedColumn(), transient=True)
    with bar_ctx as bar:
        task = bar.add_task("fit", total=total) if bar is not None else None

        def prog(k):
            if bar is not None:
                bar.advance(task, k)

        t0 = time.perf_counter()
        # one-at-a-time sensitivity from the defaults
        sens_sets = [dict(base)]
        for i, k in enumerate(names):
            for v in (lo[i], hi[i]):
                s = dict(base)
                s[k] = float(v)
                sens_sets.append(s)
        sens_res = _eval_sets(sens_sets, workers, prog)
        # global stage: Latin hypercube over the ranges
        rng = np.random.default_rng(seed)
        u = (rng.permuted(np.tile(np.arange(n_global), (len(names), 1)), axis=1).T + rng.random((n_global, len(names))))
        u /= n_global
        g_sets = [{k: float(lo[j] + u[i, j] * (hi[j] - lo[j])) for j, k in enumerate(names)} for i in range(n_global)]
        g_res = _eval_sets(g_sets, workers, prog)
        cand = [(_distance(r)[0], s, r) for s, r in zip(g_sets + sens_sets, g_res + sens_res)]
        cand.sort(key=lambda x: x[0])
        # local stage: shrinking Gaussian perturbations around the best sets
        l_sets = []
        top = [c[1] for c in cand[:4]]
        for i in range(n_local):
            centre = top[i % len(top)]
            scale = 0.15 * (0.5 ** (i // max(1, n_local // 3)))
            s = {k: float(np.clip(centre[k] + rng.normal() * scale * (hi[j] - lo[j]), lo[j], hi[j]))
                 for j, k in enumerate(names)}
            l_sets.append(s)
        l_res = _eval_sets(l_sets, workers, prog)
        cand += [(_distance(r)[0], s, r) for s, r in zip(l_sets, l_res)]
        cand.sort(key=lambda x: x[0])
        elapsed = time.perf_counter() - t0

    base_res = sens_res[0]
    sens_rows = []
    cols = [(m, c, metric) for m in MANEUVERS for c in CONTROLLERS for metric in
            ("tracking_error_integral", "torque_integral", "power_integral", "max_abs_error")]
    for i, k in enumerate(names):
        rl, rh = sens_res[1 + 2 * i], sens_res[2 + 2 * i]
        eff = {}
        for m, c, metric in cols:
            a, b = rl[m][c].get(metric, np.nan), rh[m][c].get(metric, np.nan)
            ref = base_res[m][c][metric]
            ok = rl[m][c]["status"] == "ok" and rh[m][c]["status"] == "ok" and ref != 0
            eff[f"{m.split('-')[1]}/{c}/{metric}"] = 100.0 * (b - a) / abs(ref) if ok else float("nan")
        sens_rows.append({"key": k, "label": OPEN_PARAMS[k][0], "range": OPEN_PARAMS[k][1], "effects": eff})
    best_d, best_set, best_res = cand[0]
    _, resid = _distance(best_res)
    base_d, base_resid = _distance(base_res)
    return {"names": names, "defaults": base, "default_distance": base_d, "default_residuals": base_resid,
            "best": best_set, "best_distance": best_d, "best_residuals": resid, "best_results": best_res,
            "sensitivity": sens_rows, "n_sets": len(cand), "n_runs": 4 * len(cand), "elapsed_s": elapsed,
            "workers": workers, "top": [(c[0], c[1]) for c in cand[:5]]}


# --------------------------------------------------------------------------- report model

@dataclass
class ReportData:
    """Everything the report states, for the writers and for tests."""

    runs: dict[tuple[str, str], Result]
    tables: dict[str, list[dict]]
    extras: list[dict]
    units: dict[tuple[str, str], tuple[str, float, float]]
    unavoidable: dict[str, dict]
    claims: list[dict]
    assumptions: list[dict]
    figures: dict[str, Path]
    variants: dict[str, dict]
    fit: dict | None = None
    blocks: list[tuple] = field(default_factory=list)
    elapsed_s: float = 0.0


def _assumption_rows() -> list[dict]:
    """Every value the paper leaves open, with the value used and why (from the schema)."""
    sc = load_scenario("paper-speed")
    rows = []

    def walk(model, prefix):
        for name, f in type(model).model_fields.items():
            val = getattr(model, name)
            meta = f.json_schema_extra if isinstance(f.json_schema_extra, dict) else {}
            if isinstance(val, BaseModel):
                walk(val, f"{prefix}{name}.")
            elif meta.get("source", "").startswith("assumption") or "paper-notes.md" in meta.get("source", ""):
                rows.append({"key": f"{prefix}{name}", "value": val, "unit": meta.get("unit", ""),
                             "why": meta.get("source", "")})

    walk(sc, "")
    rows.append({"key": "wind (both maneuvers)", "value": "aero_factor 1.3 in the window, wind speed 0",
                 "unit": "-", "why": "the paper states a 30% force increase (Figs 8c, 11c); a 30 km/h wind in Eq. 2 "
                                     "adds 30% only near 214 km/h (docs/paper-notes.md 6); the variant with the real wind is reported"})
    rows.append({"key": "plant integrator", "value": "ROS2 Rosenbrock (L-stable), exact powertrain update, step halving",
                 "unit": "-", "why": "not stated (docs/paper-notes.md 5); stiff slip dynamics at low speed (docs/paper-notes.md 3)"})
    return rows


def _claims(runs, units, unav) -> list[dict]:
    """Statements of the discussion, each with the numbers it rests on and whether it holds."""
    out = []
    for m in MANEUVERS:
        a, b = runs[(m, "fcts")].metrics, runs[(m, "fc")].metrics
        for key, what in (("tracking_error_integral", "lower tracking error integral"),
                          ("torque_integral", "lower torque integral"),
                          ("power_integral", "lower power integral (energy through the hub)"),
                          ("max_abs_error", "lower worst-case error")):
            out.append({"maneuver": m, "claim": f"FCTS has a {what} than FC", "fcts": a[key], "fc": b[key],
                        "holds": bool(a[key] < b[key]), "paper_says": True})
        out.append({"maneuver": m, "claim": "FCTS keeps |mu_f| under 0.45 (within 0.5%: powertrain/wheel transients)",
                    "fcts": a["peak_mu_front"], "fc": b["peak_mu_front"],
                    "holds": bool(a["peak_mu_front"] <= 0.45 * 1.005), "paper_says": True})
        out.append({"maneuver": m, "claim": "FC exceeds mu_usable = 0.45", "fcts": a["peak_mu_front"],
                    "fc": b["peak_mu_front"], "holds": bool(b["peak_mu_front"] > 0.45), "paper_says": True})
        ub = unav[m]["fcts"]
        key = "max_speed_error" if m == "paper-speed" else "max_position_error"
        what = ("FCTS worst-case error is at least the friction-limited bound" if m == "paper-speed" else
                "FCTS worst-case error is at least the bound of an ideal tracker entering each window on the reference")
        out.append({"maneuver": m, "claim": what,
                    "fcts": a["max_abs_error"], "fc": ub[key],
                    "holds": bool(a["max_abs_error"] >= ub[key] * (1 - 1e-3)), "paper_says": None})
    return out


def _fmt(x: float, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    if x == 0:
        return "0"
    ax = abs(x)
    if ax >= 1e5 or ax < 1e-3:
        return f"{x:.{digits - 1}e}"
    return f"{x:.{digits}g}"


def _build(out: Path, fit: bool, workers: int | None, fit_budget: int, quiet: bool) -> ReportData:
    t0 = time.perf_counter()
    runs = {(m, c): simulate(m, controller=c) for m in MANEUVERS for c in CONTROLLERS}
    for (m, c), r in runs.items():
        if not r.ok:
            raise RuntimeError(f"{m}/{c} stopped early: {r.status} at t = {r.t_end:g} s")
    metrics = {m: {c: runs[(m, c)].metrics for c in CONTROLLERS} for m in MANEUVERS}
    units = {(m, k): infer_units(metrics[m], m, k) for m in MANEUVERS for k, _ in TABLE_ROWS}
    tables = {}
    for m in MANEUVERS:
        rows = []
        for k, label in TABLE_ROWS + [("max_abs_error", "max |e| (Sec. 4 text)")]:
            p = PAPER[m][k]
            if k == "max_abs_error":
                lab, fac = ("km/h", KMH) if m == "paper-speed" else ("m", 1.0)
            else:
                lab, fac, _ = units[(m, k)]
            ours = {c: metrics[m][c][k] for c in CONTROLLERS}
            rows.append({"metric": k, "label": label, "paper_fcts": p["fcts"] * (fac if k == "max_abs_error" else 1),
                         "paper_fc": p["fc"] * (fac if k == "max_abs_error" else 1),
                         "si_fcts": ours["fcts"], "si_fc": ours["fc"], "unit": lab, "fac": fac,
                         "conv_fcts": ours["fcts"] * fac, "conv_fc": ours["fc"] * fac,
                         "ratio_paper": p["fc"] / p["fcts"], "ratio_ours": ours["fc"] / ours["fcts"]})
        tables[m] = rows
    extras = []
    for m in MANEUVERS:
        e_unit = "m/s" if m == "paper-speed" else "m"
        for k, label, unit in (("max_abs_error", "max |e|", e_unit), ("rms_error", "RMS e", e_unit),
                               ("peak_mu_front", "peak |mu_f|", "-"),
                               ("time_above_mu_usable", "time with |mu_f| > 0.45", "s"),
                               ("torque_rate_rms", "RMS dT/dt", "N*m/s"),
                               ("regen_energy", "energy recovered by regeneration (hub)", "J"),
                               ("traction_energy", "traction energy (hub)", "J"),
                               ("max_abs_slip_front", "max |slip_f|", "-")):
            extras.append({"maneuver": m, "metric": k, "label": label, "unit": unit,
                           "fcts": metrics[m]["fcts"][k], "fc": metrics[m]["fc"][k]})
    unav = {}
    for m in MANEUVERS:
        sc = load_scenario(m)
        unav[m] = {"fcts": unavoidable_error(sc, sc.controller.mu_usable), "peak": unavoidable_error(sc, sc.tire.D)}
    # variants that answer the obvious reviewer questions without a fit
    variants = {}
    for name, ov in (("front-heavy load split (lf, lr swapped: 60% front, docs/paper-notes.md 9)",
                      {"vehicle.lf": 1.04, "vehicle.lr": 1.56}),
                     ("real 30 km/h head wind in Eq. 2 (no aero factor, docs/paper-notes.md 6)",
                      {"wind.aero_factor.segments": [], "wind.speed.unit": "km/h"})):
        res = {}
        for m in MANEUVERS:
            ov2 = dict(ov)
            if "wind.speed.unit" in ov2:
                win = (70.0, 80.0) if m == "paper-speed" else (55.0, 65.0)
                ov2["wind.speed.segments"] = [{"start": win[0], "end": win[1], "value": 30.0}]
            res[m] = {c: simulate(m, controller=c, overrides=ov2, trace=False).metrics for c in CONTROLLERS}
        variants[name] = res
    figs_dir = out / "figures"
    figures = {}
    for m, (fa, fb, fc_) in zip(MANEUVERS, (("fig08_speed_maneuver", "fig09_speed_tracking", "fig10_speed_inputs"),
                                            ("fig11_position_maneuver", "fig12_position_tracking",
                                             "fig13_position_inputs"))):
        sc = load_scenario(m)
        rr = {c: runs[(m, c)] for c in CONTROLLERS}
        num = "8" if m == "paper-speed" else "11"
        figures[fa] = plots.fig_maneuver(rr, figs_dir / f"{fa}.png", f"Fig. {num}: {m} maneuver definition")
        figures[fb] = plots.fig_tracking(rr, sc.mode, figs_dir / f"{fb}.png",
                                         f"Fig. {int(num) + 1}: {sc.mode} tracking, FCTS vs FC")
        figures[fc_] = plots.fig_inputs(rr, figs_dir / f"{fc_}.png", f"Fig. {int(num) + 2}: control inputs ({sc.mode})",
                                        sc.controller.mu_usable, sc.tire.D,
                                        (sc.powertrain.torque_max, sc.powertrain.torque_min))
    fit_res = None
    if fit:
        fit_res = assumption_study(fit_budget, workers, quiet=quiet)
        cols = list(fit_res["sensitivity"][0]["effects"])
        figures["fit_sensitivity"] = plots.fig_sensitivity(
            fit_res["sensitivity"], cols, figs_dir / "fit_sensitivity.png",
            "one-at-a-time sensitivity of the metrics to the open values")
    data = ReportData(runs, tables, extras, units, unav, _claims(runs, units, unav), _assumption_rows(), figures,
                      variants, fit_res)
    data.blocks = _blocks(data)
    data.elapsed_s = time.perf_counter() - t0
    return data


# --------------------------------------------------------------------------- text

def _discussion(d: ReportData) -> list[str]:
    out = []
    for m in MANEUVERS:
        a, b = d.runs[(m, "fcts")].metrics, d.runs[(m, "fc")].metrics
        sc = d.runs[(m, "fcts")].scenario
        speed = m == "paper-speed"
        u = "km/h" if speed else "m"
        f = KMH if speed else 1.0
        p = PAPER[m]["max_abs_error"]
        un = d.unavoidable[m]["fcts"]
        unp = d.unavoidable[m]["peak"]
        lb = un["max_speed_error"] if speed else un["max_position_error"]
        lbp = unp["max_speed_error"] if speed else unp["max_position_error"]
        share = lb / a["max_abs_error"] if a["max_abs_error"] > 0 else float("nan")
        txt = (f"**{m}.** Our worst-case {sc.mode} error is {_fmt(a['max_abs_error'] * f)} {u} with FCTS and "
               f"{_fmt(b['max_abs_error'] * f)} {u} with FC; the paper states about {_fmt(p['fcts'] * f)} and "
               f"{_fmt(p['fc'] * f)} {u}. With Table 1 as printed the front axle carries "
               f"{100 * sc.vehicle.lr / (sc.vehicle.lf + sc.vehicle.lr):.0f}% of the static load, so "
               f"mu_usable*F_zf is small: an ideal tracker limited to 0.45*F_zf already has a worst-case error of "
               f"{_fmt(lb * f)} {u} ({_fmt(lbp * f)} {u} even at the peak friction 0.5), i.e. {100 * share:.0f}% of "
               f"the FCTS error is unavoidable on this road with this load split. ")
        better = [c for c in d.claims if c["maneuver"] == m and c["claim"].startswith("FCTS has a")]
        held = [c["claim"][len("FCTS has a "):-len(" than FC")] for c in better if c["holds"]]
        failed = [c["claim"][len("FCTS has a "):-len(" than FC")] for c in better if not c["holds"]]
        if held:
            txt += f"FCTS has a {', '.join(held)} than FC, as the paper reports. "
        if failed:
            txt += (f"Unlike the paper, FCTS does not have a {', '.join(failed)} than FC in our runs. ")
        rt = [r for r in d.tables[m] if r["metric"] == "torque_integral"][0]
        rp = [r for r in d.tables[m] if r["metric"] == "power_integral"][0]
        txt += (f"The FC/FCTS ratios are {_fmt(rt['ratio_ours'], 3)} for the torque index (paper "
                f"{_fmt(rt['ratio_paper'], 3)}) and {_fmt(rp['ratio_ours'], 3)} for the power index (paper "
                f"{_fmt(rp['ratio_paper'], 3)}). ")
        spins = b["max_abs_slip_front"] > 2 * a["max_abs_slip_front"]
        if rt["ratio_ours"] < rt["ratio_paper"] and rp["ratio_ours"] < rp["ratio_paper"]:
            txt += ("Both are below the paper's" + (
                f": our FC saturates the tire and spins the wheel (peak slip {_fmt(b['max_abs_slip_front'], 3)} vs "
                f"{_fmt(a['max_abs_slip_front'], 3)} under FCTS), and its torque then stays bounded by what the "
                f"slipping tire transmits. " if spins else ". "))
        else:
            txt += "At least one of them reaches the paper's. "
        pk = [c for c in d.claims if c["maneuver"] == m and c["claim"].startswith("FCTS keeps")][0]
        txt += (f"Peak |mu_f| is {_fmt(a['peak_mu_front'], 4)} under FCTS "
                + ("(the 0.45 bound holds, up to powertrain/wheel transients of at most 0.5%) " if pk["holds"]
                   else "(the 0.45 bound is broken) ")
                + f"and {_fmt(b['peak_mu_front'], 4)} under FC.")
        out.append(txt)
    # the load split variant: is it closer to the paper's stated worst-case errors? (log distance)
    name = [k for k in d.variants if k.startswith("front-heavy")][0]
    v = d.variants[name]

    def worst_dist(res):
        return math.sqrt(sum(math.log10(res[m][c]["max_abs_error"] / PAPER[m]["max_abs_error"][c]) ** 2
                             for m in MANEUVERS for c in CONTROLLERS) / 4)

    base_res = {m: {c: d.runs[(m, c)].metrics for c in CONTROLLERS} for m in MANEUVERS}
    d_base, d_swap = worst_dist(base_res), worst_dist(v)
    ps, pp = PAPER["paper-speed"]["max_abs_error"], PAPER["paper-position"]["max_abs_error"]
    verdict = (f"closer to the paper's {_fmt(ps['fcts'] * KMH, 3)}/{_fmt(ps['fc'] * KMH, 3)} km/h and "
               f"{_fmt(pp['fcts'], 3)}/{_fmt(pp['fc'], 3)} m (RMS log10 distance {d_swap:.2f} against {d_base:.2f} "
               f"with Table 1 as printed)")
    if d_swap < d_base:
        verdict += (": the paper's figures are more consistent with a front-heavy car, so Table 1's l_f/l_r may be "
                    "swapped (docs/paper-notes.md 9). We keep Table 1 as printed for the defaults and report this as a finding, "
                    "not a fit.")
    else:
        verdict = "not " + verdict + ": the load split does not explain the difference."
    out.append(
        f"**Load split.** With l_f and l_r swapped ({100 * 1.56 / 2.6:.0f}% of the static load on the driven axle) the "
        f"worst-case errors become {_fmt(v['paper-speed']['fcts']['max_abs_error'] * KMH)} km/h (FCTS) and "
        f"{_fmt(v['paper-speed']['fc']['max_abs_error'] * KMH)} km/h (FC) in the speed maneuver and "
        f"{_fmt(v['paper-position']['fcts']['max_abs_error'])} m (FCTS) and "
        f"{_fmt(v['paper-position']['fc']['max_abs_error'])} m (FC) in the position maneuver, {verdict}")
    wname = [k for k in d.variants if k.startswith("real 30")][0]
    w = d.variants[wname]
    chg = [abs(w[m]["fcts"]["tracking_error_integral"] / d.runs[(m, "fcts")].metrics["tracking_error_integral"] - 1)
           for m in MANEUVERS]
    out.append(
        f"**Wind.** Modelled as the paper's stated 30% aero-force increase. With the real 30 km/h head wind in Eq. 2 "
        f"the FCTS tracking error integral changes from {_fmt(d.runs[('paper-speed', 'fcts')].metrics['tracking_error_integral'])} "
        f"to {_fmt(w['paper-speed']['fcts']['tracking_error_integral'])} m (speed) and from "
        f"{_fmt(d.runs[('paper-position', 'fcts')].metrics['tracking_error_integral'])} to "
        f"{_fmt(w['paper-position']['fcts']['tracking_error_integral'])} m*s (position), by at most "
        f"{100 * max(chg):.2g}%: " + ("the choice of wind model does not change the comparison." if max(chg) < 0.05
                                      else "the wind model matters for these metrics."))
    out.append(
        "**Units.** The paper gives no units for Tables 2-3 (docs/paper-notes.md 8). For each row we show the candidate unit "
        "that brings both of our values closest to the paper's (smallest RMS log distance); this is an inference, "
        "and the SI values are always shown beside it.")
    return out


def _blocks(d: ReportData) -> list[tuple]:
    """The report as a list of blocks: ('h', level, text), ('p', text), ('table', header, rows), ('img', key, caption)."""
    B: list[tuple] = []
    B.append(("h", 1, "onepedal: reproduction of Sazgar & Keymasi-Khalaji, FCTS vs FC"))
    B.append(("p", f"Both paper maneuvers (120 s, mu_max = D = 0.5, mu_usable = 0.45, controller step "
                   f"{load_scenario('paper-speed').controller.sample_time * 1e3:g} ms) were simulated with the FCTS "
                   f"controller of the paper and the FC baseline, with onepedal {__version__}. All numbers below are "
                   f"read from these runs; the paper's numbers are quoted from its Tables 2-3 and Section 4."))
    for m in MANEUVERS:
        rows = []
        for r in d.tables[m]:
            rows.append([r["label"], _fmt(r["paper_fcts"]), _fmt(r["paper_fc"]), _fmt(r["si_fcts"]), _fmt(r["si_fc"]),
                         r["unit"], _fmt(r["conv_fcts"]), _fmt(r["conv_fc"]), _fmt(r["ratio_paper"], 3),
                         _fmt(r["ratio_ours"], 3)])
        B.append(("h", 2, f"{PAPER[m]['table']} ({m}): paper vs onepedal"))
        B.append(("table", ["index", "paper FCTS", "paper FC", "ours FCTS (SI)", "ours FC (SI)",
                            "comparable unit (inferred)", "ours FCTS", "ours FC", "FC/FCTS paper", "FC/FCTS ours"],
                  rows))
    B.append(("h", 2, "Further figures of merit"))
    B.append(("table", ["maneuver", "figure of merit", "unit", "FCTS", "FC"],
              [[e["maneuver"], e["label"], e["unit"], _fmt(e["fcts"]), _fmt(e["fc"])] for e in d.extras]))
    B.append(("h", 2, "Unavoidable error (friction limit)"))
    B.append(("p", "Lower bound on the tracking error of any non-anticipating controller whose front tire force is "
                   "limited to mu*F_zf (closed-form traction limit of Eqs 1, 4, 5; see onepedal.report.unavoidable_error)."))
    rows = []
    for m in MANEUVERS:
        for lab, key in (("mu_usable = 0.45", "fcts"), ("peak D = 0.5", "peak")):
            u = d.unavoidable[m][key]
            rows.append([m, lab, _fmt(u["max_speed_error"] * KMH), _fmt(u["speed_error_integral"]),
                         _fmt(u["max_position_error"])])
    B.append(("table", ["maneuver", "friction", "max speed error [km/h]", "int |e_v| dt [m]", "max position error [m]"],
              rows))
    B.append(("h", 2, "Figures"))
    captions = {
        "fig08_speed_maneuver": "Speed maneuver definition (paper Fig. 8)",
        "fig09_speed_tracking": "Speed tracking, FCTS vs FC (paper Fig. 9)",
        "fig10_speed_inputs": "Speed control inputs with the F_max bound and the 0.45 / 0.5 friction lines (paper Fig. 10)",
        "fig11_position_maneuver": "Position maneuver definition (paper Fig. 11)",
        "fig12_position_tracking": "Position tracking, FCTS vs FC (paper Fig. 12; its caption says speed, docs/paper-notes.md 11)",
        "fig13_position_inputs": "Position control inputs (paper Fig. 13)",
    }
    for k, cap in captions.items():
        B.append(("img", k, cap))
    B.append(("h", 2, "Discussion"))
    for para in _discussion(d):
        B.append(("p", para))
    B.append(("h", 3, "Claims checked against the runs"))
    B.append(("table", ["maneuver", "claim", "FCTS", "FC / bound", "holds in our runs"],
              [[c["maneuver"], c["claim"], _fmt(c["fcts"]), _fmt(c["fc"]), "yes" if c["holds"] else "NO"]
               for c in d.claims]))
    B.append(("h", 3, "Variants"))
    rows = []
    for name, res in d.variants.items():
        for m in MANEUVERS:
            for c in CONTROLLERS:
                mm = res[m][c]
                rows.append([name, m, c, _fmt(mm["tracking_error_integral"]), _fmt(mm["torque_integral"]),
                             _fmt(mm["power_integral"]), _fmt(mm["max_abs_error"])])
    B.append(("table", ["variant", "maneuver", "controller", "int |e| dt (SI)", "int |T| dt [N m s]",
                        "int |T w| dt [J]", "max |e| (SI)"], rows))
    B.append(("h", 2, "Assumptions: values the paper leaves open"))
    B.append(("table", ["key", "value used", "unit", "why"],
              [[a["key"], str(a["value"]), a["unit"], a["why"]] for a in d.assumptions]))
    if d.fit is not None:
        f = d.fit
        B.append(("h", 2, "Assumption study (--fit)"))
        B.append(("p", f"{f['n_sets']} value sets ({f['n_runs']} simulations, {f['workers']} workers, "
                       f"{f['elapsed_s']:.1f} s): one-at-a-time sensitivity from the defaults, a Latin-hypercube "
                       f"search over the plausible ranges and a local refinement around the best sets. The distance is "
                       f"the RMS of log10(ours/paper) over Tables 2-3 (each row in its closest unit) and the four "
                       f"stated worst-case errors. This is a study of the open values, reported as such: no physics "
                       f"was changed to approach the paper."))
        B.append(("table", ["open value", "plausible range", "why the range", "default", "best match"],
                  [[OPEN_PARAMS[k][0], f"{OPEN_PARAMS[k][1][0]:g} .. {OPEN_PARAMS[k][1][1]:g}", OPEN_PARAMS[k][2],
                    _fmt(f["defaults"][k]), _fmt(f["best"][k])] for k in f["names"]]))
        B.append(("p", f"Distance to the paper: {f['default_distance']:.3f} decades with the defaults, "
                       f"{f['best_distance']:.3f} with the best set (0 = exact match; 0.3 = a factor 2)."))
        rows = []
        for key, v in sorted(f["best_residuals"].items()):
            m, metric, c = key
            rows.append([m, metric, c, f"{f['default_residuals'].get(key, float('nan')):+.3f}", f"{v:+.3f}",
                         f"{10 ** v:.3g}x"])
        B.append(("table", ["maneuver", "index", "controller", "log10(ours/paper), defaults", "best set",
                            "ours/paper, best set"], rows))
        worst = sorted(f["best_residuals"].items(), key=lambda kv: -abs(kv[1]))[:4]
        br = f["best_results"]
        ratios = []
        for m in MANEUVERS:
            for metric in ("torque_integral", "power_integral"):
                ours = br[m]["fc"][metric] / br[m]["fcts"][metric]
                paper = PAPER[m][metric]["fc"] / PAPER[m][metric]["fcts"]
                ratios.append(f"{m} {metric}: {ours:.3g} (paper {paper:.3g})")
        B.append(("p", "What the fit cannot explain: " + "; ".join(
            f"{m} {metric} ({c}) stays at {10 ** v:.2g}x the paper's" for (m, metric, c), v in worst)
                  + ". FC/FCTS ratios at the best set: " + "; ".join(ratios) + ". Where our ratio stays well below "
                    "the paper's, the paper's FC must have spent far longer at its torque limits than ours can: with "
                    "these equations the torque of an FC whose tire saturates is bounded by what the slipping tire "
                    "transmits (and by the motor's speed limit once the wheel spins up)."))
        best_units = {(m, metric): infer_units(br[m], m, metric)[0] for m in MANEUVERS for metric, _ in TABLE_ROWS}
        B.append(("p", "Units that bring the best set closest to the paper: " + "; ".join(
            f"{m} {metric}: {u}" for (m, metric), u in best_units.items()) + "."))
        rows = []
        for r in f["sensitivity"]:
            top = sorted(((k, v) for k, v in r["effects"].items() if math.isfinite(v)), key=lambda kv: -abs(kv[1]))[:3]
            rows.append([r["label"], f"{r['range'][0]:g} .. {r['range'][1]:g}",
                         "; ".join(f"{k} {v:+.0f}%" for k, v in top) if top and abs(top[0][1]) >= 0.5 else "none > 0.5%"])
        B.append(("h", 3, "Sensitivity: which open value moves which metric"))
        B.append(("table", ["open value", "range", "largest effects (low -> high end, others at defaults)"], rows))
        B.append(("img", "fit_sensitivity", "Sensitivity: change of each metric [%] when one open value moves "
                                            "from the low to the high end of its range (others at defaults)"))
    B.append(("h", 2, "Reproducibility"))
    B.append(("p", f"onepedal {__version__}, Python {platform.python_version()}, {platform.platform()}. "
                   f"Command: onepedal reproduce{' --fit' if d.fit else ''}. Metrics of every run: metrics.json, "
                   f"metrics.csv; figures as PNG in figures/."))
    return B


def _md_table(header, rows) -> str:
    esc = lambda s: str(s).replace("|", "\\|")
    lines = ["| " + " | ".join(esc(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def write_markdown(d: ReportData, out: Path) -> Path:
    parts = []
    for b in d.blocks:
        if b[0] == "h":
            parts.append("#" * b[1] + " " + b[2])
        elif b[0] == "p":
            parts.append(b[1])
        elif b[0] == "table":
            parts.append(_md_table(b[1], b[2]))
        elif b[0] == "img":
            rel = d.figures[b[1]].relative_to(out)
            parts.append(f"![{b[2]}]({rel.as_posix()})\n\n*{b[2]}*")
    p = out / "report.md"
    p.write_text("\n\n".join(parts) + "\n")
    return p


def write_html(d: ReportData, out: Path) -> Path:
    css = ("body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;line-height:1.45}"
           "table{border-collapse:collapse;margin:1em 0;font-size:0.85em}td,th{border:1px solid #ccc;padding:3px 6px}"
           "th{background:#f0f0f0}img{max-width:100%}figure{margin:1.5em 0}figcaption{font-style:italic}")
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>onepedal reproduction</title>"
             f"<style>{css}</style></head><body>"]
    for b in d.blocks:
        if b[0] == "h":
            parts.append(f"<h{b[1]}>{html.escape(b[2])}</h{b[1]}>")
        elif b[0] == "p":
            t = html.escape(b[1])
            while "**" in t:
                t = t.replace("**", "<b>", 1).replace("**", "</b>", 1)
            parts.append(f"<p>{t}</p>")
        elif b[0] == "table":
            head = "".join(f"<th>{html.escape(str(h))}</th>" for h in b[1])
            body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in b[2])
            parts.append(f"<table><tr>{head}</tr>{body}</table>")
        elif b[0] == "img":
            data = base64.b64encode(d.figures[b[1]].read_bytes()).decode()
            parts.append(f"<figure><img alt='{html.escape(b[2])}' src='data:image/png;base64,{data}'>"
                         f"<figcaption>{html.escape(b[2])}</figcaption></figure>")
    parts.append("</body></html>")
    p = out / "report.html"
    p.write_text("\n".join(parts))
    return p


def write_data(d: ReportData, out: Path) -> dict[str, Path]:
    runs = {f"{m}/{c}": {"status": r.status, **r.metrics} for (m, c), r in d.runs.items()}
    obj = {"onepedal": __version__, "runs": runs,
           "tables": {m: rows for m, rows in d.tables.items()},
           "units": {f"{m}/{k}": {"unit": v[0], "factor": v[1], "rms_log10_distance": v[2]} for (m, k), v in d.units.items()},
           "unavoidable": {m: {k: {kk: vv for kk, vv in u.items() if not isinstance(vv, (np.ndarray, list))}
                               for k, u in d.unavoidable[m].items()} for m in MANEUVERS},
           "claims": d.claims, "variants": d.variants}
    if d.fit is not None:
        f = d.fit
        obj["fit"] = {"defaults": f["defaults"], "best": f["best"], "default_distance": f["default_distance"],
                      "best_distance": f["best_distance"], "n_runs": f["n_runs"], "elapsed_s": f["elapsed_s"],
                      "best_residuals": {"/".join(k): v for k, v in f["best_residuals"].items()},
                      "sensitivity": f["sensitivity"]}
    pj = out / "metrics.json"
    pj.write_text(json.dumps(obj, indent=2, default=float) + "\n")
    pc = out / "metrics.csv"
    names = list(next(iter(d.runs.values())).metrics)
    with open(pc, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["maneuver", "controller", "status"] + names)
        for (m, c), r in d.runs.items():
            w.writerow([m, c, r.status] + [repr(float(r.metrics[n])) for n in names])
    return {"json": pj, "csv": pc}


def reproduce(out: str | Path = "out", *, fit: bool = False, workers: int | None = None, fit_budget: int = 1000,
              quiet: bool = False) -> ReportData:
    """Rerun the paper's study and write report.md, report.html, figures, metrics.json/csv into ``out``.

    Parameters
    ----------
    out : path
        Output directory. Files are written to a temporary folder next to it and moved in only
        when the report is complete; on failure or interruption ``out`` is left as it was.
    fit : bool
        Also run the assumption study (sensitivity and best match to the paper).
    workers : int, optional
        Threads for the study, an integer >= 1 (default None: all cores).
    fit_budget : int
        Value sets the study evaluates (4 simulations each), never more; at least
        :data:`MIN_FIT_BUDGET` (the full sensitivity table plus a minimal search).
    quiet : bool
        No progress output.

    Returns
    -------
    ReportData
        Everything the report states.

    Raises
    ------
    ValueError
        ``workers`` or ``fit_budget`` out of range (checked before anything runs).
    NotADirectoryError
        ``out`` exists and is not a directory.
    """
    out = Path(out)
    workers = check_workers(workers)
    fit_budget = check_fit_budget(fit_budget)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"out: {out} exists and is not a directory")
    # Everything is written into a temporary folder next to ``out`` (same filesystem) and moved
    # into place only once the report is complete: an interrupted or failed run leaves ``out``
    # (and a previous report in it) as it was.
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.resolve().parent, prefix=".onepedal-"))
    try:
        stage = tmp / "new"
        stage.mkdir()
        d = _build(stage, fit, workers, fit_budget, quiet)
        write_markdown(d, stage)
        write_html(d, stage)
        write_data(d, stage)
        _move_into_place(stage, out, tmp / "previous")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    d.figures = {k: out / p.relative_to(stage) for k, p in d.figures.items()}
    if not quiet:
        print(f"wrote {out / 'report.html'} and {out / 'report.md'} ({d.elapsed_s:.1f} s)")
    return d


#: What reproduce writes, in the order it is moved into place (the report last).
_OUTPUTS = ("figures", "metrics.csv", "metrics.json", "report.md", "report.html")


def _move_into_place(stage: Path, out: Path, backup: Path) -> None:
    """Move the finished outputs from ``stage`` into ``out``, replacing the previous ones.

    Previous outputs are first moved aside into ``backup`` (figures/ as a whole, so no stale
    figure survives); if a move fails, what was already moved is put back.
    """
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    backup.mkdir()
    done: list[tuple[str, bool]] = []  # (name, had a previous version)
    try:
        for name in _OUTPUTS:
            src, dst = stage / name, out / name
            if not src.exists():
                continue
            had = dst.exists() or dst.is_symlink()
            if had:
                os.replace(dst, backup / name)
            done.append((name, had))
            os.replace(src, dst)
    except BaseException:
        for name, had in reversed(done):  # best effort: put back as much as possible
            dst = out / name
            try:
                if (stage / name).exists() or not (dst.exists() or dst.is_symlink()):
                    pass  # this one was not moved in yet
                elif dst.is_dir() and not dst.is_symlink():
                    shutil.rmtree(dst)
                else:
                    dst.unlink()
                if had:
                    os.replace(backup / name, dst)
            except OSError:
                pass
        if created:
            try:
                out.rmdir()
            except OSError:
                pass
        raise
