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
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pydantic import BaseModel

from .. import plots
from .. import progress as _progress
from ..checks import STAGE_TABLES, keys_read, unused_keys
from ..results import Result
from ..scenario import load_scenario
from ..compile import compile_scenario
from ..schema import Scenario
from ..simulate import simulate
from ..version import __version__
from . import study
from .bounds import bound_blocks, bound_rows, load_split_finding
from .data import (CONTROLLERS, FLOOR_TRACKING, KMH, MANEUVERS, PAPER, PAPER_TEXT, QUANTITIES, QUANTITY_OF,  # noqa: F401
                   ROW_LABELS, SI_UNITS, TABLE_ROWS, UNIT_CANDIDATES)
from .friction import friction_blocks, friction_figure, friction_rows, friction_runs
from .league import league_blocks, league_layout_rows, league_rows, league_run
from .pedal import pedal_blocks, pedal_figure, pedal_rows, pedal_runs
from .curves import curve_blocks, curve_figure, curve_rows, curve_runs
from .vehicles import vehicle_blocks, vehicle_rows
from .rules import (APPROX_TOL, MARGIN_FACTOR, MARGIN_MIN, MU_TOL, OSC_MIN_CHANGES, OSC_THRESHOLD,  # noqa: F401
                    REFINEMENTS, check_workers, fmt, fmt_u, ratio, verdict_lower)

__all__ = ["reproduce", "PAPER", "PAPER_TEXT", "UNIT_CANDIDATES", "QUANTITIES", "infer_units", "choose_units",
           "physical_floors", "paper_floors", "verdict_lower", "numerical_accuracy", "trace_figures",
           "ReportData", "check_workers"]

FIT_SEED = 1


# --------------------------------------------------------------------------- physics checks

# The traction limits and the lower bounds on the error are computed in C from the plant's own
# equations (onepedal.bounds, core/src/bound.c); the report's section is onepedal.report.bounds.


def _pieces(p: dict[str, np.ndarray]) -> list[int]:
    """Tick indices that cut the run into pieces of constant grade, aero factor and wind and of
    either zero or non-zero reference acceleration (the environment is held over a tick)."""
    chans = [p["grade_rad"], p["aero_factor"], p["wind_mps"], (p["a_ref_mps2"] != 0).astype(float)]
    n = len(p["grade_rad"])
    change = np.zeros(n, dtype=bool)
    for a in chans:
        change[1:] |= a[1:] != a[:-1]
    cuts = [0] + [int(k) for k in np.flatnonzero(change) if 0 < k < n - 1] + [n - 1]
    return sorted(set(cuts))


def physical_floors(sc: Scenario, *, speed_tol: float | None = None,
                    position_tol: float | None = None) -> dict[str, float] | None:
    """Lower bounds on int |T| dt [N m s] and int |T omega_f| dt [J] for any run of ``sc``'s maneuver that
    tracks its reference within ``speed_tol`` [m/s] (|v - v_ref| at every instant) or ``position_tol`` [m].

    Sure for any controller, tire and powertrain on the plant of Eqs 1-5 with both axles (inertia J
    each, free-rolling rear), while the car and the wheels move forward, the wheels start at zero
    slip and no wind blows from behind. Summing Eq. 3 for both axles with r x Eq. 1 gives, exactly,

        T = J (w_f' + w_r') + r m v' + r (m g sin(theta) + F_a) + R                 (torque balance)
        T w_f = d/dt(m v^2/2 + J w_f^2/2 + J w_r^2/2) + (m g sin(theta) + F_a) v + P   (power balance)

    with R (rolling resistance) >= 0 and P (rolling and slip losses) >= 0 (the tire force has the
    sign of the slip velocity). Both are dropped, so the floors are weaker than the truth but sure.
    The run is cut into pieces p of constant grade, aero factor and wind; on each, the distance
    covered is at least D_p = int max(v_ref - speed_tol, 0) dt or x_ref(end) - x_ref(start) - 2
    position_tol, so int F_a v >= k a_f D_p^3 / |p|^2 and int F_a >= k a_f D_p^2 / |p| (Hoelder,
    Cauchy-Schwarz, k = rho C_d A_F / 2) and int m g sin(theta) v >= m g min sin(theta) D_p. In
    each piece I = [t1, t2] some instant t* has v(t*) >= D_I / |I| (mean value theorem); integrating
    the balances over [0, t*] (|x| >= x, and the pieces before t1 count in full) gives

        int |T| dt       >= r m (D_I/|I| - v0) - 2 J w0 + r m g int_0^t1 sin(theta) dt + r sum_p k a_f D_p^2/|p|
        int |T w_f| dt   >= m (D_I/|I|)^2 / 2 - m v0^2 / 2 - J w0^2 + sum_p (m g min sin D_p + k a_f D_p^3/|p|^2)

    (w0 = v0 / r_w), and the floor is the largest over the pieces I. Returns None when the maneuver
    leaves these assumptions (a downhill grade or a tail wind).
    """
    if (speed_tol is None) == (position_tol is None):
        raise ValueError("give exactly one of speed_tol, position_tol")
    c = compile_scenario(sc, trace=False)
    p = c.sampled()
    t, dt = c.t, sc.controller.sample_time
    sin = np.sin(p["grade_rad"])
    if (sin < 0).any() or (p["wind_mps"] < 0).any():
        return None
    veh = sc.vehicle
    m, g, r, J = veh.mass, veh.g, veh.wheel_radius, veh.wheel_inertia
    k = 0.5 * veh.rho * veh.cd * veh.area
    v0 = float(sc.initial.v0)
    w0 = v0 / r
    if speed_tol is not None:
        lo = np.maximum(p["v_ref_mps"] - speed_tol, 0.0)
        # lower Riemann sum: v_ref is linear over each tick, so min of the ends bounds the tick's integral
        cum = np.concatenate([[0.0], np.cumsum(np.minimum(lo[1:], lo[:-1]) * dt)])

        def dist(a, b):
            return float(cum[b] - cum[a])
    else:
        x = p["x_ref_m"]

        def dist(a, b):
            return max(float(x[b] - x[a]) - 2.0 * position_tol, 0.0)
    grade_time = np.concatenate([[0.0], np.cumsum(sin[:-1] * dt)])  # int_0^t sin(theta) dt (held per tick)
    cuts = _pieces(p)
    best_T = best_E = 0.0
    acc_T = acc_E = 0.0
    for a, b in zip(cuts[:-1], cuts[1:]):
        L = float(t[b] - t[a])
        D = dist(a, b)
        vs = D / L
        best_T = max(best_T, r * m * (vs - v0) - 2.0 * J * w0 + r * m * g * float(grade_time[a]) + acc_T)
        best_E = max(best_E, 0.5 * m * vs * vs - 0.5 * m * v0 * v0 - J * w0 * w0 + acc_E)
        af = float(p["aero_factor"][a])
        acc_T += r * k * af * D * D / L
        acc_E += m * g * float(sin[a:b].min()) * D + k * af * D ** 3 / (L * L)
    return {"torque_integral": best_T, "power_integral": best_E}


_PAPER_FLOORS: dict[str, dict[str, float] | None] = {}


def paper_floors() -> dict[str, dict[str, float] | None]:
    """:func:`physical_floors` of both paper maneuvers for a run that tracks as well as the paper says
    its FCTS does (:data:`FLOOR_TRACKING`); computed once."""
    if not _PAPER_FLOORS:
        for m in MANEUVERS:
            tol = {k: v for k, v in FLOOR_TRACKING[m].items() if k != "text"}
            _PAPER_FLOORS[m] = physical_floors(load_scenario(m), **tol)
    return dict(_PAPER_FLOORS)


def _candidate(quantity: str, label: str, fac: float, fcts: dict[str, dict[str, float]],
               floors: dict | None, maneuvers=None) -> dict:
    """One candidate unit of a quantity: FCTS's values in it, their log distance to the paper's, the floors."""
    per = []
    for m, metric in QUANTITIES[quantity]["rows"]:
        if maneuvers is not None and m not in maneuvers:
            continue
        ours = fcts[m][metric] * fac
        paper = PAPER[m][metric]["fcts"]
        fl = (floors or {}).get(m) or {}
        floor = fl.get(metric) * fac if fl.get(metric) is not None else None
        per.append({"maneuver": m, "metric": metric, "ours": ours, "paper": paper, "paper_text": PAPER_TEXT[m][metric]["fcts"],
                    "log10": math.log10(max(ours, 1e-300) / paper), "floor": floor,
                    "excluded": floor is not None and paper < floor})
    rms = math.sqrt(sum(x["log10"] ** 2 for x in per) / len(per))
    return {"quantity": quantity, "unit": label, "factor": fac, "rows": per, "rms_log10": rms,
            "excluded": any(x["excluded"] for x in per), "chosen": False}


def choose_units(metrics: dict[str, dict[str, dict[str, float]]], floors: dict | None | str = "paper",
                 ) -> tuple[dict[tuple[str, str], tuple[str, float, float]], list[dict]]:
    """One unit per quantity across Tables 2-3, chosen from FCTS alone (docs/paper-notes.md 8).

    ``metrics[maneuver][controller][metric]``; only the ``"fcts"`` entries are read: the paper fully
    specifies FCTS, while FC's gains are ours (docs/paper-notes.md 7), so FC's values say nothing
    about the paper's units. A candidate is excluded where it puts the paper's FCTS number below a
    physical floor (``floors``: per maneuver, from :func:`physical_floors`; ``"paper"``:
    :func:`paper_floors`; None: no floors); among the others the one with the smallest RMS log10
    distance between our FCTS values and the paper's is chosen (if every candidate is excluded, the
    closest of all). Returns ({(maneuver, metric): (label, factor, rms log10 distance)}, candidates).
    """
    if isinstance(floors, str):
        floors = paper_floors()
    fcts = {m: metrics[m]["fcts"] for m in metrics}
    units, cands = {}, []
    for q, spec in QUANTITIES.items():
        if not all(m in fcts for m, _ in spec["rows"]):
            continue
        cs = [_candidate(q, label, fac, fcts, floors) for label, fac in spec["units"]]
        allowed = [c for c in cs if not c["excluded"]] or cs
        best = min(allowed, key=lambda c: c["rms_log10"])
        best["chosen"] = True
        for row in spec["rows"]:
            units[row] = (best["unit"], best["factor"], best["rms_log10"])
        cands += cs
    return units, cands


def infer_units(ours: dict[str, dict[str, float]], maneuver: str, metric: str,
                floors: dict | None | str = "paper") -> tuple[str, float, float]:
    """The unit of one table row from this maneuver's FCTS value alone (``ours[controller][metric]``;
    FC's entry is not read), candidates below the physical floor excluded (see :func:`choose_units`,
    which decides across both tables).

    Returns (label, factor from SI, |log10 distance|).
    """
    if isinstance(floors, str):
        floors = paper_floors()
    q = QUANTITY_OF[(maneuver, metric)]
    cs = [_candidate(q, label, fac, {maneuver: ours["fcts"]}, floors, maneuvers=(maneuver,))
          for label, fac in QUANTITIES[q]["units"]]
    allowed = [c for c in cs if not c["excluded"]] or cs
    best = min(allowed, key=lambda c: c["rms_log10"])
    return best["unit"], best["factor"], best["rms_log10"]


# --------------------------------------------------------------------------- margins and trace figures

def _rel_change(a: float, b: float) -> float:
    scale = max(abs(a), abs(b))
    return 0.0 if scale == 0 else abs(a - b) / scale


def sign_changes(e: np.ndarray, threshold: float) -> int:
    """Sign changes of ``e`` with hysteresis: each move from below -threshold to above +threshold, or back."""
    s = np.where(e > threshold, 1, np.where(e < -threshold, -1, 0))
    s = s[s != 0]
    return int(np.count_nonzero(np.diff(s)))


def _window(tr: dict[str, np.ndarray], name: str, t0: float, t1: float) -> np.ndarray:
    t = tr["t"]
    return tr[name][(t >= t0 - 1e-9) & (t <= t1 + 1e-9)]


def trace_figures(r: Result, mu_tol: float = MU_TOL) -> dict[str, float]:
    """Numbers the claims read from a run's trace (the metrics do not hold them)."""
    sc, tr = r.scenario, r.trace
    dt = sc.controller.sample_time
    mu_u = sc.controller.mu_usable
    peak_slip = math.tan(math.pi / (2 * sc.tire.C)) / sc.tire.B
    mu, slip = np.abs(tr["mu_f"]), np.abs(tr["slip_f"])
    past = slip > peak_slip
    band = 0.9 * sc.powertrain.omega_max
    out = {
        "mu_tol": mu_tol,
        "time_above_mu_usable": float(np.count_nonzero((mu > mu_u * (1 + mu_tol)) | past) * dt),
        "time_beyond_mu_tol": float(np.count_nonzero((mu > mu_u * (1 + mu_tol)) | past) * dt),
        "time_mu_above_tol": float(np.count_nonzero(mu > mu_u * (1 + mu_tol)) * dt),
        "time_past_peak_slip": float(np.count_nonzero(past) * dt),
        "time_mu_above_usable": float(np.count_nonzero(mu > mu_u * (1 + mu_tol)) * dt),
        "time_mu_above_usable_law_saturated": float(
            np.count_nonzero((mu > mu_u) & ((tr["saturated"].astype(np.int64) & 1) > 0)) * dt),
        "derate_band": band,
        "time_in_derate_band": float(np.count_nonzero(tr["omega_f"] > band) * dt),
        "omega_f_max": float(np.max(tr["omega_f"])),
        "torque_request_raw_max": float(np.max(tr["torque_request_raw"])),
        "torque_request_max": float(np.max(tr["torque_request"])),
        "torque_max": float(np.max(tr["torque"])),
        "torque_min": float(np.min(tr["torque"])),
    }
    if sc.mode == "speed":
        out["max_abs_error_20_30"] = float(np.max(np.abs(_window(tr, "error", 20.0, 30.0))))
        out["torque_max_30_40"] = float(np.max(_window(tr, "torque", 30.0, 40.0)))
        out["torque_min_30_40"] = float(np.min(_window(tr, "torque", 30.0, 40.0)))
    else:
        out["error_sign_changes"] = float(sign_changes(tr["error"], OSC_THRESHOLD))
    return out


def numerical_accuracy(runs: dict[tuple[str, str], Result]) -> dict[tuple[str, str], dict[str, float]]:
    """Relative change of every metric and trace figure when each run is repeated with each of
    :data:`REFINEMENTS` (finer plant steps, tighter step-halving tolerance); the largest change per
    (maneuver, controller) and name. The controller's sample time is part of the model, not refined."""
    out = {}
    for (m, c), r in runs.items():
        base = {**r.metrics, **trace_figures(r)}
        ch: dict[str, float] = {}
        for ov in REFINEMENTS:
            r2 = simulate(r.scenario, controller=c, overrides=ov)
            if not r2.ok:
                raise RuntimeError(f"{m}/{c} with {ov} stopped early: {r2.status}")
            new = {**r2.metrics, **trace_figures(r2)}
            for k, v in base.items():
                if k in ("plant_steps", "mu_tol", "derate_band"):
                    continue
                ch[k] = max(ch.get(k, 0.0), _rel_change(v, new[k]))
        out[(m, c)] = ch
    return out


def _margin(acc: dict | None, m: str, name: str) -> tuple[float, float]:
    """(margin, accuracy) of a quantity: max(MARGIN_MIN, MARGIN_FACTOR x the worse controller's accuracy)."""
    a = max((acc.get((m, c), {}).get(name, 0.0) for c in CONTROLLERS), default=0.0) if acc else 0.0
    return max(MARGIN_MIN, MARGIN_FACTOR * a), a


# --------------------------------------------------------------------------- report model

@dataclass
class ReportData:
    """Everything the report states, for the writers and for tests.

    Attributes
    ----------
    runs : dict
        (maneuver, controller) -> :class:`onepedal.Result` of the paper's runs.
    tables : dict
        Table name -> rows of the paper's Tables 2 and 3 against ours.
    extras : list of dict
        Rows of the quantities the paper's figures show but its tables do not.
    units : dict
        (maneuver, quantity) -> the unit chosen for the paper's numbers, its factor, and why.
    unavoidable : dict
        The lower bounds on the error no controller beats, and the load-split finding.
    claims : list of dict
        Each sentence of the report with the numbers it follows from, and its verdict.
    assumptions : list of dict
        The values the paper leaves open, with ours and their source.
    figures : dict
        Figure name -> path.
    variants : dict
        Variant name -> maneuver -> controller -> metrics (the reviewer's obvious questions).
    fit : dict or None
        The assumption study (``reproduce(fit=True)``), else None.
    blocks : list of tuple
        The report's sections in order, for the writers.
    elapsed_s : float
        Seconds the study took.
    unit_candidates : list of dict
        Every candidate unit of every quantity (:func:`choose_units`).
    floors : dict
        Physical floors per maneuver (:func:`paper_floors`).
    floors_2x : dict
        The same floors at twice the paper's stated errors.
    accuracy : dict
        (maneuver, controller) -> metric -> relative change under :data:`REFINEMENTS`.
    trace_figs : dict
        (maneuver, controller) -> the quantities read off the trace (:func:`trace_figures`).
    meta : dict
        Git commit, version, platform, command, fit seed and budget.
    friction : list
        The section beyond the paper: friction estimation and slip feedback.
    pedal : dict
        The section beyond the paper: one-pedal driving.
    league : dict
        The section beyond the paper: FCTS against the baselines.
    vehicles : dict
        The section beyond the paper: the vehicle presets' consumption and the layouts on ice.
    curves : list
        The section beyond the paper: the friction a curve leaves (FCTS with and without the lateral term).
    """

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
    unit_candidates: list[dict] = field(default_factory=list)
    floors: dict = field(default_factory=dict)
    floors_2x: dict = field(default_factory=dict)
    accuracy: dict = field(default_factory=dict)
    trace_figs: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    friction: list = field(default_factory=list)
    pedal: dict = field(default_factory=dict)
    league: dict = field(default_factory=dict)
    vehicles: dict = field(default_factory=dict)
    curves: list = field(default_factory=list)


DERATE_VARIANT = "motor-speed limit doubled (powertrain.omega_max = 400 rad/s)"


def _assumption_rows(figs: dict | None = None, variants: dict | None = None,
                     runs: dict | None = None) -> list[dict]:
    """Every value the paper leaves open, with the value used and why (from the schema), and the
    modelling choices the schema does not list, with what they decide in these runs."""
    sc = load_scenario("paper-speed")
    rows = []
    # keys the paper's runs leave without effect (the slip feedback's, off in the paper) are not its open values
    idle = set.intersection(*(set(unused_keys(load_scenario(m), c)) for m in MANEUVERS for c in CONTROLLERS))
    # keys of the stage tables count only when a stage of the paper's loop reads them (a stage added
    # later, docs/extending.md, brings keys of its own that the paper has nothing to do with)
    paper = {"sensor": "ideal", "estimator": "ideal", "actuator": "torque-limit"}
    read = keys_read({**paper, "controller": "fcts"}) | keys_read({**paper, "controller": "fc"})

    def walk(model, prefix):
        for name, f in type(model).model_fields.items():
            val = getattr(model, name)
            meta = f.json_schema_extra if isinstance(f.json_schema_extra, dict) else {}
            name = f.alias or name  # [controller.pid-tc]: the key, not the attribute
            if isinstance(val, BaseModel):
                walk(val, f"{prefix}{name}.")
            elif prefix.split(".")[0] in STAGE_TABLES and name != "kind" and (
                    f"{prefix}{name}" not in read or f"{prefix}{name}" in idle):
                continue
            elif meta.get("source", "").startswith("assumption") or "paper-notes.md" in meta.get("source", ""):
                rows.append({"key": f"{prefix}{name}", "value": val, "unit": meta.get("unit", ""),
                             "why": meta.get("source", "")})

    walk(sc, "")
    rows.append({"key": "wind (both maneuvers)", "value": "aero_factor 1.3 in the window, wind speed 0",
                 "unit": "-", "why": "the paper states a 30% force increase (Figs 8c, 11c); a 30 km/h wind in Eq. 2 "
                                     "adds 30% only near 214 km/h (docs/paper-notes.md 6); the variant with the real wind is reported"})
    rows.append({"key": "plant integrator", "value": "ROS2 Rosenbrock (L-stable), exact powertrain update, step halving",
                 "unit": "-", "why": "not stated (docs/paper-notes.md 5); stiff slip dynamics at low speed (docs/paper-notes.md 3)"})
    rows.append({"key": "sign of the feedback term of Eq. 29 (FCTS speed law)", "value": "F - (F_max - |F|) tanh(e)",
                 "unit": "N", "why": "Eq. 29 as printed adds (F_max - |F|) tanh(e): a negative gain in Eq. 17, i.e. "
                                     "positive feedback, against Theorem 1; the stable sign is implemented and no key "
                                     "selects the printed one (docs/paper-notes.md 1)"})
    rows.append({"key": "wheel acceleration in the inverse dynamics (Eq. 3 solved for T)",
                 "value": "a_cmd / r_w, a_cmd = a_ref + (F_xf - F) / m", "unit": "rad/s^2",
                 "why": "Eq. 3 needs d omega_f/dt and the paper does not say which; onepedal uses the acceleration "
                        "the commanded force produces (docs/paper-notes.md 5)"})
    pt = sc.powertrain
    why = (f"Sec. 4 gives the limits, not where they act (docs/paper-notes.md 5). For zeta >= 1 the lag's impulse "
           f"response is >= 0, so the hub torque is a weighted mean of past requests and stays inside the limits; "
           f"with zeta < 1 it overshoots the request and can pass them (zeta = {pt.zeta:g} here).")
    if figs:
        why += (" Hub torque reached: " + "; ".join(
            f"{m} {c.upper()} {fmt(figs[(m, c)]['torque_min'])} .. {fmt(figs[(m, c)]['torque_max'])} N*m"
            for m in MANEUVERS for c in CONTROLLERS) + ".")
    rows.append({"key": "torque limits (Sec. 4)",
                 "value": f"request clamped to [{pt.torque_min:g}, {pt.torque_max:g}] N*m before the lag of Eq. 10",
                 "unit": "N*m", "why": why})
    if figs:
        fs, fp = figs[("paper-speed", "fc")], figs[("paper-position", "fc")]
        band = fs["derate_band"]
        why = (f"measured in the FC runs: FC spends {fmt(fs['time_in_derate_band'])} s (speed) and "
               f"{fmt(fp['time_in_derate_band'])} s (position) with omega_f > {band:g} rad/s "
               f"(largest omega_f {fmt(fs['omega_f_max'])} and {fmt(fp['omega_f_max'])} rad/s); its largest raw "
               f"request, {fmt(fs['torque_request_raw_max'])} and {fmt(fp['torque_request_raw_max'])} N*m, is "
               f"applied as at most {fmt(fs['torque_request_max'])} and {fmt(fp['torque_request_max'])} N*m. "
               f"FCTS spends {fmt(figs[('paper-speed', 'fcts')]['time_in_derate_band'])} s and "
               f"{fmt(figs[('paper-position', 'fcts')]['time_in_derate_band'])} s there.")
        if variants and runs and DERATE_VARIANT in variants:
            v = variants[DERATE_VARIANT]
            ch = {(m, k): v[m]["fc"][k] / runs[(m, "fc")].metrics[k] - 1 for m in MANEUVERS
                  for k in ("tracking_error_integral", "torque_integral", "power_integral")}
            why += (f" With omega_max doubled, FC's power integral changes by {100 * ch[('paper-speed', 'power_integral')]:+.0f}% "
                    f"(speed) and {100 * ch[('paper-position', 'power_integral')]:+.0f}% (position), its torque "
                    f"integral by {100 * ch[('paper-speed', 'torque_integral')]:+.0f}% and "
                    f"{100 * ch[('paper-position', 'torque_integral')]:+.0f}%, its error integral by "
                    f"{100 * ch[('paper-speed', 'tracking_error_integral')]:+.0f}% and "
                    f"{100 * ch[('paper-position', 'tracking_error_integral')]:+.0f}% (variant table): this assumed "
                    f"limit, not the paper, sets FC's power numbers.")
        rows.append({"key": "motor-speed derate (powertrain.omega_max): what it decides for FC",
                     "value": f"drive torque derated to 0 over omega_f = {band:g} .. {pt.omega_max:g} rad/s",
                     "unit": "rad/s", "why": why})
    return rows


def _tol_claim(m: str, what: str, ours: float, paper: float, unit: str, extra: dict | None = None) -> dict:
    """A statement "approximately ``paper``" checked against ours within :data:`APPROX_TOL`."""
    ok = abs(ours / paper - 1) <= APPROX_TOL
    return {"maneuver": m, "kind": "paper statement", "claim": what, "unit": unit,
            "rule": f"about {fmt(paper)} {unit}: within +-{APPROX_TOL:.0%} of it (a value read from a figure)",
            "verdict": "holds" if ok else "fails", "holds": ok, "paper_says": True, **(extra or {})}


def _limit_claim(m: str, what: str, value: float, limit: float, margin: float, accu: float, fcts: float) -> dict:
    """"The torque reaches ``limit``": |value| >= |limit| (1 - margin) on the limit's side."""
    ok = (value >= limit * (1 - margin)) if limit > 0 else (value <= limit * (1 - margin))
    rel = ">=" if limit > 0 else "<="
    return {"maneuver": m, "kind": "paper statement", "claim": what, "fcts": fcts, "fc": value, "unit": "N*m",
            "margin": margin, "accuracy": accu,
            "rule": f"FC's {'largest' if limit > 0 else 'smallest'} hub torque {rel} {limit:g} x (1 - {margin:.0%}); "
                    f"margin max(1%, 10 x accuracy {accu:.1e})",
            "verdict": "holds" if ok else "fails", "holds": ok, "paper_says": True}


def _claims(runs, units, unav, acc=None, figs=None) -> list[dict]:
    """Statements of the paper, each with the numbers it rests on and its verdict in our runs.

    Comparisons are decided with a margin: ``"holds"`` / ``"fails"`` only beyond
    max(:data:`MARGIN_MIN`, :data:`MARGIN_FACTOR` x numerical accuracy), ``"tie"`` inside it.
    ``acc`` is :func:`numerical_accuracy` (None: accuracy 0, margin 1%); ``figs`` the runs'
    :func:`trace_figures` (computed here when None).
    """
    out = []
    if figs is None:
        figs = {k: trace_figures(r) for k, r in runs.items() if r.trace}
    for m in MANEUVERS:
        a, b = runs[(m, "fcts")].metrics, runs[(m, "fc")].metrics
        fa, fb = figs[(m, "fcts")], figs[(m, "fc")]
        sc = runs[(m, "fcts")].scenario
        speed = m == "paper-speed"
        for key, what in (("tracking_error_integral", "lower tracking error integral"),
                          ("torque_integral", "lower torque integral"),
                          ("power_integral", "lower power integral (energy through the hub)"),
                          ("max_abs_error", "lower worst-case error")):
            margin, accu = _margin(acc, m, key)
            v = verdict_lower(a[key], b[key], margin)
            out.append({"maneuver": m, "kind": "comparison", "claim": f"FCTS has a {what} than FC", "metric": key,
                        "fcts": a[key], "fc": b[key], "unit": SI_UNITS[m][key],
                        "difference": (b[key] - a[key]) / max(abs(a[key]), abs(b[key])),
                        "margin": margin, "accuracy": accu,
                        "rule": f"FCTS lower by more than {margin:.0%} of the larger, max(1%, 10 x numerical "
                                f"accuracy {accu:.1e}); inside the margin: tie",
                        "verdict": v, "holds": v == "holds", "paper_says": True})
        mu_u, tol = sc.controller.mu_usable, fa["mu_tol"]
        thr = mu_u * (1 + tol)
        ok = a["peak_mu_front"] <= thr and fa["time_beyond_mu_tol"] == 0
        out.append({"maneuver": m, "kind": "friction",
                    "claim": f"FCTS keeps |mu_f| <= {mu_u:g} x (1 + {tol:.1%}) = {thr:.5g} and the front tire below its "
                             f"peak slip (" + ("Sec. 4.1: 'remaining below the threshold of 0.45'" if speed else
                                               "Sec. 4.2: 'within the specified limit throughout the maneuver'")
                             + f"; with tolerance {tol:.1%})",
                    "fcts": a["peak_mu_front"], "fc": b["peak_mu_front"], "unit": "",
                    "time_fcts": fa["time_beyond_mu_tol"], "time_fc": fb["time_beyond_mu_tol"], "tol": tol,
                    "fcts_text": f"peak {fmt(a['peak_mu_front'])}; {fmt(fa['time_beyond_mu_tol'])} s beyond",
                    "fc_text": f"peak {fmt(b['peak_mu_front'])}; {fmt(fb['time_beyond_mu_tol'])} s beyond",
                    "rule": f"time with |mu_f| > {thr:.5g} or past the peak slip = 0 s (tolerance {tol:.1%}: the law "
                            f"bounds the force at each tick, the lag and the wheel act between ticks)",
                    "verdict": "holds" if ok else "fails", "holds": ok, "paper_says": True})
        ok = fb["time_beyond_mu_tol"] > 0
        out.append({"maneuver": m, "kind": "friction",
                    "claim": f"FC drives the front tire beyond |mu_f| = {thr:.5g} or past its peak slip (Fig. "
                             f"{'10(c)' if speed else '13(c)'}: FC does not limit the friction it asks for)",
                    "fcts": a["peak_mu_front"], "fc": b["peak_mu_front"], "unit": "", "tol": tol,
                    "time_fcts": fa["time_beyond_mu_tol"], "time_fc": fb["time_beyond_mu_tol"],
                    "fcts_text": f"peak {fmt(a['peak_mu_front'])}; {fmt(fa['time_beyond_mu_tol'])} s beyond",
                    "fc_text": f"peak {fmt(b['peak_mu_front'])}; {fmt(fb['time_beyond_mu_tol'])} s beyond",
                    "rule": "FC's time beyond (same tolerance) > 0 s",
                    "verdict": "holds" if ok else "fails", "holds": ok, "paper_says": True})
        pt = sc.powertrain
        mg, ac = _margin(acc, m, "torque_max")
        sec = "4.1, Fig. 10(a)" if speed else "4.2, Fig. 13(a)"
        out.append(_limit_claim(m, f"FC's hub torque reaches the {pt.torque_max:+g} N*m drive limit (Sec. {sec})",
                                fb["torque_max"], pt.torque_max, mg, ac, fa["torque_max"]))
        if speed:
            mg, ac = _margin(acc, m, "torque_min")
            out.append(_limit_claim(m, f"FC's hub torque reaches the {pt.torque_min:+g} N*m regenerative limit "
                                       f"(Sec. 4.1, Fig. 10(a))", fb["torque_min"], pt.torque_min, mg, ac,
                                    fa["torque_min"]))
            mg = max(_margin(acc, m, "torque_max_30_40")[0], _margin(acc, m, "torque_min_30_40")[0])
            ok = (fb["torque_max_30_40"] >= pt.torque_max * (1 - mg)) and (fb["torque_min_30_40"] <= pt.torque_min * (1 - mg))
            out.append({"maneuver": m, "kind": "paper statement",
                        "claim": f"FC's torque swings from {pt.torque_max:+g} to {pt.torque_min:+g} N*m around 35 s (Sec. 4.1)",
                        "fcts": fa["torque_max_30_40"], "fc": fb["torque_max_30_40"], "unit": "N*m",
                        "fcts_text": f"{fmt(fa['torque_min_30_40'])} .. {fmt(fa['torque_max_30_40'])} N*m",
                        "fc_text": f"{fmt(fb['torque_min_30_40'])} .. {fmt(fb['torque_max_30_40'])} N*m",
                        "rule": f"hub torque over 30-40 s reaches both limits within {mg:.0%}",
                        "verdict": "holds" if ok else "fails", "holds": ok, "paper_says": True})
            out.append(_tol_claim(m, "FCTS's speed error reaches 17 km/h between 20 and 30 s (Sec. 4.1, Fig. 9(b))",
                                  fa["max_abs_error_20_30"] * KMH, 17.0, "km/h",
                                  {"fcts": fa["max_abs_error_20_30"] * KMH, "fc": fb["max_abs_error_20_30"] * KMH}))
            c1 = _tol_claim(m, "worst-case speed error about 11 km/h with FCTS (Sec. 4.1)", a["max_abs_error"] * KMH,
                            11.0, "km/h", {"fcts": a["max_abs_error"] * KMH, "fc": b["max_abs_error"] * KMH})
            c2 = _tol_claim(m, "worst-case speed error about 27 km/h with FC (Sec. 4.1)", b["max_abs_error"] * KMH,
                            27.0, "km/h", {"fcts": a["max_abs_error"] * KMH, "fc": b["max_abs_error"] * KMH})
            out += [c1, c2]
        else:
            n_fc, n_fcts = int(fb["error_sign_changes"]), int(fa["error_sign_changes"])
            rule = (f"oscillation = at least {OSC_MIN_CHANGES} sign changes of x - x_ref between below "
                    f"-{OSC_THRESHOLD:g} m and above +{OSC_THRESHOLD:g} m")
            out.append({"maneuver": m, "kind": "paper statement",
                        "claim": "FC's position error oscillates (Sec. 4.2, Fig. 12(b): 'significant oscillations')",
                        "fcts": n_fcts, "fc": n_fc, "unit": "sign changes", "rule": rule,
                        "verdict": "holds" if n_fc >= OSC_MIN_CHANGES else "fails",
                        "holds": n_fc >= OSC_MIN_CHANGES, "paper_says": True})
            out.append({"maneuver": m, "kind": "paper statement",
                        "claim": "FCTS's position error shows no significant oscillation (Sec. 4.2)",
                        "fcts": n_fcts, "fc": n_fc, "unit": "sign changes", "rule": rule,
                        "verdict": "holds" if n_fcts < OSC_MIN_CHANGES else "fails",
                        "holds": n_fcts < OSC_MIN_CHANGES, "paper_says": True})
            c1 = _tol_claim(m, "worst-case position error about 15 m with FCTS (Sec. 4.2)", a["max_abs_error"], 15.0,
                            "m", {"fcts": a["max_abs_error"], "fc": b["max_abs_error"]})
            c2 = _tol_claim(m, "worst-case position error about 30 m with FC (Sec. 4.2)", b["max_abs_error"], 30.0,
                            "m", {"fcts": a["max_abs_error"], "fc": b["max_abs_error"]})
            out += [c1, c2]
        for r in unav["rows"]:
            if r["maneuver"] != m:
                continue
            for c in r["controllers"]:
                e = r["errors"][c]
                fb, ub = (KMH, "km/h") if r["unit"] == "m/s" else (1.0, "m")
                out.append({"maneuver": m, "kind": "bound",
                            "claim": f"{c.upper()} max |e| is at least the {r['bound']} bound ({r['friction']})",
                            "fcts": e if c == "fcts" else None, "fc": e if c == "fc" else None,
                            "unit": r["unit"],
                            "rule": f"max |e| >= the bound, {fmt(r['value'])} {r['unit']}"
                                    + (f" ({fmt(r['value'] * fb)} {ub})" if fb != 1.0 else "")
                                    + " (no run it applies to may beat it)",
                            "verdict": "holds" if e >= r["value"] else "fails", "holds": bool(e >= r["value"]),
                            "paper_says": None})
    return out


def _paper_consistency() -> list[dict]:
    """The paper's prose against its own numbers (Sec. 4.3 against Tables 2-3, Sec. 4.1 against itself),
    computed from :data:`PAPER`. A ratio stated as "1/n" is consistent when 1/ratio rounds to n; a
    stated integer (times, percent) when the computed value rounds to it."""
    out = []

    def row(m, statement, numbers, value, shown, stated, kind):
        ok = round(1.0 / value) == stated if kind == "fraction" else round(value) == stated
        rule = (f"1 / ratio rounds to {stated}" if kind == "fraction" else f"the computed value rounds to {stated}")
        out.append({"maneuver": m, "kind": "paper consistency", "claim": statement, "paper_numbers": numbers,
                    "computed": shown, "value": value, "rule": rule,
                    "verdict": "consistent" if ok else "inconsistent", "holds": ok, "paper_says": True})

    for m, table, err in (("paper-speed", "Table 2", "velocity error"), ("paper-position", "Table 3", "position error")):
        P, T = PAPER[m], PAPER_TEXT[m]
        num = lambda k: f"FCTS {T[k]['fcts']}, FC {T[k]['fc']} ({table})"
        x = P["tracking_error_integral"]["fcts"] / P["tracking_error_integral"]["fc"]
        n = 3 if m == "paper-speed" else 4
        row(m, f"Sec. 4.3: the FCTS {err} integral is about one-{'third' if n == 3 else 'fourth'} of FC's",
            num("tracking_error_integral"), x, f"FCTS/FC = {x:.4f} = 1/{1 / x:.2f}", n, "fraction")
        t_a, t_b = P["torque_integral"]["fcts"], P["torque_integral"]["fc"]
        if m == "paper-speed":
            x = 100 * (1 - t_a / t_b)
            row(m, "Sec. 4.3: the FCTS control effort is 'roughly 80% lower' than FC's", num("torque_integral"), x,
                f"FCTS is {x:.1f}% lower (FC is {100 * (t_b / t_a - 1):.1f}% higher)", 80, "integer")
        else:
            x = 100 * (t_b / t_a - 1)
            row(m, "Sec. 4.3: the FC control effort is 'approximately 86 % greater' than FCTS's", num("torque_integral"),
                x, f"FC is {x:.2f}% higher", 86, "integer")
        x = P["power_integral"]["fc"] / P["power_integral"]["fcts"]
        n = 19 if m == "paper-speed" else 26
        row(m, f"Sec. 4.3: FC's power index is '{'about 19' if n == 19 else 'almost 26'} times' FCTS's",
            num("power_integral"), x, f"FC/FCTS = {x:.2f}", n, "integer")
    out.append({"maneuver": "paper-speed", "kind": "paper consistency",
                "claim": "Sec. 4.1: the FCTS worst-case speed error is 'approximately 11 km/h', yet it 'reaches 17 km/h "
                         "between 20 and 30 seconds'", "paper_numbers": "11 km/h, 17 km/h (both read from Fig. 9(b))",
                "computed": "17 km/h > 11 km/h", "value": 17.0 - 11.0,
                "rule": "a value reached cannot exceed the worst case",
                "verdict": "inconsistent", "holds": False, "paper_says": True})
    return out


def _variant_ratio(d: "ReportData", m: str, key: str) -> float:
    """FC/FCTS ratio of a metric in the motor-speed variant."""
    v = d.variants[DERATE_VARIANT][m]
    return v["fc"][key] / v["fcts"][key]


def _git_info() -> dict[str, Any]:
    """The git commit of the source: the package's own checkout (an editable install), else the
    working directory's; "not a git checkout" when neither is one."""
    def git(where, *args):
        try:
            r = subprocess.run(["git", "-C", str(where), *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return r.stdout.strip() if r.returncode == 0 else None

    pkg = Path(__file__).resolve().parent
    tracked = git(pkg, "ls-files", "--error-unmatch", Path(__file__).name) is not None
    for where, source in ((pkg, "package source"), (Path.cwd(), "working directory")):
        if where is pkg and not tracked:
            continue
        commit = git(where, "rev-parse", "HEAD")
        if commit:
            dirty = git(where, "status", "--porcelain", "--untracked-files=no")
            # results say nothing about the machine's folders: the commit and whether the tree was clean
            return {"commit": commit, "dirty": bool(dirty), "source": source}
    return {"commit": "not a git checkout", "dirty": None, "source": None}


def _reproducibility(fit: bool, fit_budget: int, workers: int | None) -> dict[str, Any]:
    # the command that reproduces these numbers (workers spelled out: the default is all cores of the machine)
    cmd = "onepedal reproduce" + (f" --fit --fit-budget {fit_budget} --workers {workers}" if fit else "")
    meta = {"onepedal": __version__, "python": platform.python_version(), "numpy": np.__version__,
            "platform": platform.platform(), "machine": platform.machine(), "git": _git_info(), "command": cmd}
    if fit:
        meta["fit"] = {"seed": FIT_SEED, "budget": fit_budget, "workers": workers}
    return meta


def variant_names() -> list[str]:
    """The variants the report runs beside the paper's maneuvers (reviewer questions, not fits)."""
    return ["front-heavy load split (lf, lr swapped: 60% front, docs/paper-notes.md 9)",
            "real 30 km/h head wind in Eq. 2 (no aero factor, docs/paper-notes.md 6)", DERATE_VARIANT]


def variant_overrides(name: str, maneuver: str) -> dict:
    """Scenario overrides of a report variant for one maneuver."""
    if name.startswith("front-heavy"):
        return {"vehicle.lf": 1.04, "vehicle.lr": 1.56}
    if name.startswith("real 30"):
        win = (70.0, 80.0) if maneuver == "paper-speed" else (55.0, 65.0)
        return {"wind.aero_factor.segments": [], "wind.speed.unit": "km/h",
                "wind.speed.segments": [{"start": win[0], "end": win[1], "value": 30.0}]}
    if name == DERATE_VARIANT:
        return {"powertrain.omega_max": 400.0}
    raise KeyError(f"unknown variant {name!r}; one of {variant_names()}")


def power_ceiling(sc: Scenario) -> dict[str, float]:
    """Most energy any controller can put through the front hub in ``sc``'s maneuver [J].

    The hub torque stays within the request's limits for zeta >= 1 (the paper's scenarios), drive torque
    is derated to zero over the last 10% below omega_max, and the wheel turns no faster than omega_max
    while the car stays below omega_max * r_w; so |T omega_f| <= max(0.9 omega_max T_max,
    omega_max |T_min|) at every instant, times the maneuver's duration.
    """
    pt = sc.powertrain
    p_max = max(0.9 * pt.omega_max * pt.torque_max, pt.omega_max * abs(pt.torque_min))
    return {"p_max_W": p_max, "energy_J": p_max * sc.sim.t_end, "t_end_s": sc.sim.t_end,
            "omega_max": pt.omega_max, "torque_max": pt.torque_max}


def _power_ceiling_text(units: dict) -> str:
    """Whether the paper's FC power values fit under the hub ceiling in the chosen power unit."""
    parts = []
    for m in MANEUVERS:
        sc = load_scenario(m)
        ceil = power_ceiling(sc)
        lab, fac = units[(m, "power_integral")][:2]
        paper_fc_J = PAPER[m]["power_integral"]["fc"] / fac
        need = paper_fc_J / sc.sim.t_end / (0.9 * ceil["torque_max"])
        verdict = ("fits under it" if paper_fc_J <= ceil["energy_J"] else
                   f"does not: it needs a motor-speed limit above {need:.0f} rad/s")
        parts.append(f"{m}: at most {fmt(ceil['energy_J'] * fac, 3)} {lab} (peak {fmt(ceil['p_max_W'] / 1e3, 3)} kW "
                     f"for {ceil['t_end_s']:g} s at omega_max = {ceil['omega_max']:g} rad/s); the paper's FC "
                     f"{PAPER_TEXT[m]['power_integral']['fc']} "
                     f"{lab} {verdict}")
    return ("A ceiling that holds for any FC gains checks the chosen unit against FC's column: the actuator limits cap the energy through "
            "the hub (onepedal.report.build.power_ceiling). " + "; ".join(parts) + ". So no candidate unit fits both "
            "columns of the power row unless the motor-speed limit is far above the 200 rad/s assumed here (about "
            "16,000 rpm through an 8.4:1 reduction, already a fast motor): "
            "the unit is chosen from FCTS, and in it the paper's FC power values are not reachable by this powertrain.")


def _paper_tables(metrics: dict, units: dict) -> dict:
    """Tables 2-3 beside ours: per maneuver, a row per metric in the paper's and our units."""
    tables = {}
    for m in MANEUVERS:
        rows = []
        for k in [k for k, _ in TABLE_ROWS] + ["max_abs_error"]:
            p = PAPER[m][k]
            if k == "max_abs_error":
                lab, fac = ("km/h", KMH) if m == "paper-speed" else ("m", 1.0)
            else:
                lab, fac, _ = units[(m, k)]
            ours = {c: metrics[m][c][k] for c in CONTROLLERS}
            rows.append({"metric": k, "label": ROW_LABELS[m][k], "paper_fcts": p["fcts"] * (fac if k == "max_abs_error" else 1),
                         "paper_fc": p["fc"] * (fac if k == "max_abs_error" else 1),
                         "paper_text_fcts": PAPER_TEXT[m][k]["fcts"], "paper_text_fc": PAPER_TEXT[m][k]["fc"],
                         "si_fcts": ours["fcts"], "si_fc": ours["fc"], "si_unit": SI_UNITS[m][k], "unit": lab, "fac": fac,
                         "conv_fcts": ours["fcts"] * fac, "conv_fc": ours["fc"] * fac,
                         "ratio_paper": p["fc"] / p["fcts"], "ratio_ours": ours["fc"] / ours["fcts"]})
        tables[m] = rows
    return tables


def _extra_rows(metrics: dict, figs: dict) -> list:
    """The metrics and trace quantities the paper does not tabulate, per maneuver and controller."""
    extras = []
    for m in MANEUVERS:
        e_unit = SI_UNITS[m]["max_abs_error"]
        mu_u = load_scenario(m).controller.mu_usable
        for k, label, unit in (("max_abs_error", "max |e|", e_unit), ("rms_error", "RMS e", e_unit),
                               ("peak_mu_front", "peak |mu_f|", "-"),
                               ("time_above_mu_usable", f"time with |mu_f| > {mu_u:g} or the tire past its peak slip "
                                                        f"(time_above_mu_usable)", "s"),
                               ("time_past_peak_slip", "time with the tire past its peak slip", "s"),
                               ("torque_rate_rms", "RMS dT/dt", "N*m/s"),
                               ("regen_energy", "energy recovered by regeneration (hub)", "J"),
                               ("traction_energy", "traction energy (hub)", "J"),
                               ("max_abs_slip_front", "max |slip_f|", "-")):
            extras.append({"maneuver": m, "metric": k, "label": label, "unit": unit, "source": "metric",
                           "fcts": metrics[m]["fcts"][k], "fc": metrics[m]["fc"][k]})
        f = figs[(m, "fcts")]
        trace_rows = [("time_beyond_mu_tol", f"time with |mu_f| > {mu_u:g} x (1 + {f['mu_tol']:.1%}) or past the peak "
                                             f"slip (the friction claim's tolerance)", "s", 1.0),
                      ("torque_max", "largest hub torque", "N*m", 1.0),
                      ("torque_min", "smallest hub torque", "N*m", 1.0),
                      ("torque_request_raw_max", "largest raw torque request (before limits and derate)", "N*m", 1.0),
                      ("torque_request_max", "largest applied torque request", "N*m", 1.0),
                      ("time_in_derate_band", f"time in the motor-speed derate band (omega_f > {f['derate_band']:g} rad/s)",
                       "s", 1.0)]
        if m == "paper-speed":
            trace_rows.append(("max_abs_error_20_30", "max |e_v| between 20 and 30 s", "km/h", KMH))
        else:
            trace_rows.append(("error_sign_changes", f"sign changes of x - x_ref beyond +-{OSC_THRESHOLD:g} m", "-", 1.0))
        for k, label, unit, fac in trace_rows:
            extras.append({"maneuver": m, "metric": k, "label": label, "unit": unit, "source": "trace", "factor": fac,
                           "fcts": figs[(m, "fcts")][k] * fac, "fc": figs[(m, "fc")][k] * fac})
    return extras


def _paper_figures(runs: dict, figs_dir: Path) -> dict:
    """Figs. 8-13 of the paper redrawn from our runs."""
    figures = {}
    for m, (fa, fb, fc_) in zip(MANEUVERS, (("fig08_speed_maneuver", "fig09_speed_tracking", "fig10_speed_inputs"),
                                            ("fig11_position_maneuver", "fig12_position_tracking",
                                             "fig13_position_inputs"))):
        sc = load_scenario(m)
        rr = {c: runs[(m, c)] for c in CONTROLLERS}
        num = "8" if m == "paper-speed" else "11"
        figures[fa] = plots.fig_maneuver(rr, figs_dir / f"{fa}.png", f"Fig. {num}: {m} maneuver definition")
        figures[fb] = plots.fig_tracking(rr, sc.mode, figs_dir / f"{fb}.png",
                                         f"Fig. {int(num) + 1}: {sc.mode} tracking, FCTS vs FC",
                                         band=OSC_THRESHOLD if sc.mode == "position" else None)
        figures[fc_] = plots.fig_inputs(rr, figs_dir / f"{fc_}.png", f"Fig. {int(num) + 2}: control inputs ({sc.mode})",
                                        sc.controller.mu_usable, sc.tire.D,
                                        (sc.powertrain.torque_max, sc.powertrain.torque_min))
    return figures


#: The report's stages, as its progress shows them (reproduce takes a minute or two).
BUILD_STAGES = ("the paper's runs", "numerical accuracy (refined reruns)", "bounds of the tire-road limits",
                "variants", "figures", "friction estimation", "one-pedal driving", "the league", "the cars people drive", "curves",
                "assumption study", "claims")


def _build(out: Path, fit: bool, workers: int | None, fit_budget: int, quiet: bool) -> ReportData:
    with _progress.bar(len(BUILD_STAGES), "reproduce", False if quiet else _progress.log_default(),
                       unit="stages") as bar:
        return _build_stages(out, fit, workers, fit_budget, quiet, bar)


def _build_stages(out: Path, fit: bool, workers: int | None, fit_budget: int, quiet: bool, bar) -> ReportData:
    t0 = time.perf_counter()
    stage = iter(BUILD_STAGES)

    def step(done: bool = True) -> None:
        if done:
            bar.advance(1)
        bar.describe(f"reproduce: {next(stage, 'done')}")

    step(False)
    runs = {(m, c): simulate(m, controller=c) for m in MANEUVERS for c in CONTROLLERS}
    for (m, c), r in runs.items():
        if not r.ok:
            raise RuntimeError(f"{m}/{c} stopped early: {r.status} at t = {r.t_end:g} s")
    metrics = {m: {c: runs[(m, c)].metrics for c in CONTROLLERS} for m in MANEUVERS}
    units, unit_cands = choose_units(metrics)
    floors = paper_floors()
    floors_2x = {m: physical_floors(load_scenario(m), **{k: 2 * v for k, v in FLOOR_TRACKING[m].items() if k != "text"})
                 for m in MANEUVERS}
    step()
    acc = numerical_accuracy(runs)
    step()
    figs = {k: trace_figures(r, MU_TOL) for k, r in runs.items()}
    tables = _paper_tables(metrics, units)
    extras = _extra_rows(metrics, figs)
    unav = {"rows": bound_rows(runs, MANEUVERS), "split": load_split_finding(PAPER["paper-speed"]["max_abs_error"]["fcts"] * KMH)}
    step()
    # variants that answer the obvious reviewer questions without a fit
    variants = {}
    for name in variant_names():
        variants[name] = {m: {c: simulate(m, controller=c, overrides=variant_overrides(name, m), trace=False).metrics
                              for c in CONTROLLERS} for m in MANEUVERS}
    step()
    figs_dir = out / "figures"
    figures = _paper_figures(runs, figs_dir)
    step()
    fruns = friction_runs()
    friction = friction_rows(fruns)
    figures["friction_ice_steps"] = friction_figure(fruns, figs_dir / "friction_ice_steps.png")
    step()
    pruns = pedal_runs()
    pedal = pedal_rows(pruns)
    figures["pedal_liftoff_ice"] = pedal_figure(pruns, figs_dir / "pedal_liftoff_ice.png")
    step()
    lres, lfigs = league_run(figs_dir)
    league = league_rows(lres)
    league["layouts"] = league_layout_rows()
    figures.update(lfigs)
    step()
    vehicles = vehicle_rows()
    step()
    cruns = curve_runs()
    curves = curve_rows(cruns)
    figures["curve_lap"] = curve_figure(cruns, figs_dir / "curve_lap.png")
    step()
    fit_res = None
    if fit:
        # the study scores every set in the units chosen above (from FCTS and the physical
        # floors, one unit per quantity); they are fixed, never re-inferred inside the fit
        src = ("chosen before the fit from our FCTS runs at the defaults and the physical floors, section "
               "'Units of Tables 2-3'")
        fit_res = study.assumption_study(fit_budget, workers, seed=FIT_SEED, quiet=quiet,
                                         units={row: (u[0], u[1], src) for row, u in units.items()})
        figures["fit_sensitivity"] = study.sensitivity_figure(fit_res, figs_dir / "fit_sensitivity.png")
    step()
    claims = _claims(runs, units, unav, acc, figs) + _paper_consistency()
    data = ReportData(runs, tables, extras, units, unav, claims, _assumption_rows(figs, variants, runs), figures,
                      variants, fit_res, unit_candidates=unit_cands, floors=floors, floors_2x=floors_2x,
                      accuracy=acc, trace_figs=figs, meta=_reproducibility(fit, fit_budget, workers),
                      friction=friction, pedal=pedal, league=league, vehicles=vehicles,
                      curves=curves)
    data.blocks = _blocks(data)
    data.elapsed_s = time.perf_counter() - t0
    step()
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
        use = [r for r in d.unavoidable["rows"] if r["maneuver"] == m and r["bound"] == "unconditional"
               and "mu_usable" in r["friction"]][0]
        txt = (f"**{m}.** Our worst-case {sc.mode} error is {fmt(a['max_abs_error'] * f)} {u} with FCTS and "
               f"{fmt(b['max_abs_error'] * f)} {u} with FC; the paper states about {fmt(p['fcts'] * f)} and "
               f"{fmt(p['fc'] * f)} {u}. With Table 1 as printed the front axle carries "
               f"{100 * sc.vehicle.lr / (sc.vehicle.lf + sc.vehicle.lr):.0f}% of the static load; no controller "
               f"within mu_usable gets below {fmt(use['value'] * f)} {u} here, even knowing the reference in "
               f"advance (section on the bounds). ")
        comp = [c for c in d.claims if c["maneuver"] == m and c.get("kind") == "comparison"]
        name = lambda c: c["claim"][len("FCTS has a "):-len(" than FC")]
        held = [name(c) for c in comp if c["verdict"] == "holds"]
        tied = [c for c in comp if c["verdict"] == "tie"]
        failed = [name(c) for c in comp if c["verdict"] == "fails"]
        mgs = {round(c["margin"], 6) for c in comp}
        mg = f"the {next(iter(mgs)):.0%} margin" if len(mgs) == 1 else "each claim's margin"
        if held:
            txt += f"FCTS has a {', '.join(held)} than FC by more than {mg}, as the paper reports. "
        if tied:
            txt += ("Within the margin, FCTS and FC tie on the " + ", ".join(
                f"{name(c)[len('lower '):]} ({fmt_u(c['fcts'], c['unit'])} against {fmt_u(c['fc'], c['unit'])}, "
                f"{100 * abs(c['difference']):.2g}% apart)" for c in tied) + ", where the paper reports FCTS lower. ")
        if failed:
            txt += (f"Unlike the paper, FCTS does not have a {', '.join(failed)} than FC in our runs "
                    f"(FC is lower by more than the margin). ")
        rt = [r for r in d.tables[m] if r["metric"] == "torque_integral"][0]
        rp = [r for r in d.tables[m] if r["metric"] == "power_integral"][0]
        txt += (f"The FC/FCTS ratios are {ratio(rt['ratio_ours'])} for the torque index (paper "
                f"{ratio(rt['ratio_paper'])}) and {ratio(rp['ratio_ours'])} for the power index (paper "
                f"{ratio(rp['ratio_paper'])}). ")
        fa, fb = d.trace_figs[(m, "fcts")], d.trace_figs[(m, "fc")]
        spins = b["max_abs_slip_front"] > 2 * a["max_abs_slip_front"]
        if rt["ratio_ours"] < rt["ratio_paper"] and rp["ratio_ours"] < rp["ratio_paper"]:
            txt += "Both are below the paper's" + (
                f": our FC saturates the tire and spins the wheel (peak slip {fmt(b['max_abs_slip_front'], 3)} vs "
                f"{fmt(a['max_abs_slip_front'], 3)} under FCTS); the spinning wheel then runs into the motor-speed "
                f"derate (omega_f > {fb['derate_band']:g} rad/s for {fmt(fb['time_in_derate_band'])} s), which "
                f"applies its largest raw request of {fmt(fb['torque_request_raw_max'])} N*m as at most "
                f"{fmt(fb['torque_request_max'])} N*m, and its hub torque never exceeds "
                f"{fmt(fb['torque_max'])} N*m" + (
                    f"; with omega_max doubled FC's power integral changes by "
                    f"{100 * (d.variants[DERATE_VARIANT][m]['fc']['power_integral'] / b['power_integral'] - 1):+.0f}%, "
                    f"which moves the ratios only part of the way (power "
                    f"{fmt(rp['ratio_ours'], 3)} -> {fmt(_variant_ratio(d, m, 'power_integral'), 3)}, "
                    f"torque {fmt(rt['ratio_ours'], 3)} -> "
                    f"{fmt(_variant_ratio(d, m, 'torque_integral'), 3)}, against the paper's "
                    f"{fmt(rp['ratio_paper'], 3)} and {fmt(rt['ratio_paper'], 3)}): most of the gap to the paper "
                    f"is not explained by our runs"
                    if DERATE_VARIANT in d.variants else "") + ". " if spins else ". ")
        else:
            txt += "At least one of them reaches the paper's. "
        pk = [c for c in d.claims if c["maneuver"] == m and c.get("kind") == "friction"
              and c["claim"].startswith("FCTS keeps")][0]
        thr = sc.controller.mu_usable * (1 + pk["tol"])
        txt += (f"Peak |mu_f| is {fmt(a['peak_mu_front'], 4)} under FCTS: "
                + (f"the {sc.controller.mu_usable:g} bound holds within its {pk['tol']:.1%} tolerance (0 s with "
                   f"|mu_f| > {thr:.5g} or past the peak slip; |mu_f| exceeds {sc.controller.mu_usable:g} itself for "
                   f"{fmt(fa['time_mu_above_usable'])} s, by at most "
                   f"{100 * (a['peak_mu_front'] / sc.controller.mu_usable - 1):.2f}%, "
                   f"{fmt(fa['time_mu_above_usable_law_saturated'])} s of it while the FCTS law is saturated at "
                   f"F_max) " if pk["holds"]
                   else f"the {sc.controller.mu_usable:g} bound is broken beyond its {pk['tol']:.1%} tolerance "
                        f"({fmt(pk['time_fcts'])} s beyond) ")
                + f"and {fmt(b['peak_mu_front'], 4)} under FC, whose tire is beyond |mu_f| = {thr:.5g} or past its "
                  f"peak slip for {fmt(fb['time_beyond_mu_tol'])} s.")
        out.append(txt)
    # the load split: decided by the unconditional bound (section on the bounds), not by a distance
    name = [k for k in d.variants if k.startswith("front-heavy")][0]
    v = d.variants[name]
    out.append(
        f"**Load split, as a run.** With l_f and l_r swapped ({100 * 1.56 / 2.6:.0f}% of the static load on the driven "
        f"axle) the worst-case errors become {fmt(v['paper-speed']['fcts']['max_abs_error'] * KMH)} km/h (FCTS) and "
        f"{fmt(v['paper-speed']['fc']['max_abs_error'] * KMH)} km/h (FC) in the speed maneuver and "
        f"{fmt(v['paper-position']['fcts']['max_abs_error'])} m (FCTS) and "
        f"{fmt(v['paper-position']['fc']['max_abs_error'])} m (FC) in the position maneuver (the paper: about 11 and "
        f"27 km/h, 15 and 30 m). What the geometry allows at all is the bound's finding (the section \"What the "
        f"tire-road contact allows\").")
    wname = [k for k in d.variants if k.startswith("real 30")][0]
    w = d.variants[wname]
    chg = [abs(w[m]["fcts"]["tracking_error_integral"] / d.runs[(m, "fcts")].metrics["tracking_error_integral"] - 1)
           for m in MANEUVERS]
    out.append(
        f"**Wind.** Modelled as the paper's stated 30% aero-force increase. With the real 30 km/h head wind in Eq. 2 "
        f"the FCTS tracking error integral changes from {fmt(d.runs[('paper-speed', 'fcts')].metrics['tracking_error_integral'], 6)} "
        f"to {fmt(w['paper-speed']['fcts']['tracking_error_integral'], 6)} m (speed) and from "
        f"{fmt(d.runs[('paper-position', 'fcts')].metrics['tracking_error_integral'], 6)} to "
        f"{fmt(w['paper-position']['fcts']['tracking_error_integral'], 6)} m*s (position), by at most "
        f"{100 * max(chg):.2g}%: " + ("the choice of wind model does not change the comparison." if max(chg) < 0.05
                                      else "the wind model matters for these metrics."))
    ch_u = [c for c in d.unit_candidates if c["chosen"]]
    out.append(
        "**Units.** The paper gives no units for Tables 2-3 (docs/paper-notes.md 8). Each quantity gets one unit "
        "across both tables, chosen from FCTS alone: " + "; ".join(f"{c['quantity']} in {c['unit']}" for c in ch_u)
        + ". FC cannot decide the units: its gains are not in the paper (docs/paper-notes.md 7), so our FC values "
          "follow from gains we chose and carry no information about the paper's units. A candidate unit is "
          "excluded where it would put the paper's FCTS number below a physical floor, a sure lower bound for any "
          "run that tracks the reference as well as the paper says its FCTS does; among the rest the one with the "
          "smallest RMS log10 distance between our FCTS values and the paper's is chosen (table 'Units of Tables "
          "2-3'). This is an inference; the SI values are always shown beside it. "
        + _power_ceiling_text({k: v for k, v in d.units.items()}))
    return out


def _claim_cell(c: dict, who: str) -> str:
    """A claims-table cell: the claim's own text, or its number with the unit (claims without a unit
    compare tracking errors, in the maneuver's error unit)."""
    if f"{who}_text" in c:
        return c[f"{who}_text"]
    v = c.get(who)
    if v is None:
        return "-"
    unit = c.get("unit")
    if unit is None:
        unit = SI_UNITS.get(c["maneuver"], {}).get("max_abs_error", "") if "error" in c["claim"] else ""
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return f"{v} {unit}".strip()
    return fmt_u(v, unit)


def _verdict_text(c: dict) -> str:
    v = c.get("verdict") or ("holds" if c["holds"] else "fails")
    return {"fails": "FAILS", "inconsistent": "INCONSISTENT"}.get(v, v)


def _floor_premise_text(d: ReportData) -> str:
    """Whether any run can meet the floors' tracking premise here, decided by the speed bound."""
    unc = [r for r in d.unavoidable["rows"] if r["maneuver"] == "paper-speed" and r["bound"] == "unconditional"
           and "peak" in r["friction"]][0]
    tol = FLOOR_TRACKING["paper-speed"]["speed_tol"]
    if unc["value"] <= tol:
        return ""
    name = [k for k in d.variants if k.startswith("front-heavy")][0]
    v = d.variants[name]["paper-speed"]["fcts"]
    fl = d.floors["paper-speed"]
    meets = v["max_abs_error"] <= tol
    return (f"With Table 1 as printed no run meets that premise in the speed maneuver: no controller gets within "
            f"{fmt(unc['value'] * KMH, 4)} km/h there (section on the bounds). The floors do not depend on the load "
            f"split; with l_f and l_r swapped FCTS " + (
                f"meets it ({fmt(v['max_abs_error'] * KMH, 4)} km/h) with a torque integral of "
                f"{fmt(v['torque_integral'] / 1e3, 4)} kN*m*s and a power integral of {fmt(v['power_integral'] / 1e6, 4)} "
                f"MJ, above the floors ({fmt(fl['torque_integral'] / 1e3, 4)} kN*m*s, "
                f"{fmt(fl['power_integral'] / 1e6, 4)} MJ)." if meets else
                f"still misses it ({fmt(v['max_abs_error'] * KMH, 4)} km/h)."))


def _tables_blocks(d: ReportData) -> list[tuple]:
    """The introduction, Tables 2-3 beside ours, and the inference of their units."""
    B: list[tuple] = []
    B.append(("h", 1, "onepedal: reproduction of Sazgar & Keymasi-Khalaji, FCTS vs FC"))
    B.append(("p", f"Both paper maneuvers (120 s, mu_max = D = 0.5, mu_usable = 0.45, controller step "
                   f"{load_scenario('paper-speed').controller.sample_time * 1e3:g} ms) were simulated with the FCTS "
                   f"controller of the paper and the FC baseline, with onepedal {__version__}. All numbers below are "
                   f"read from these runs; the paper's numbers are quoted from its Tables 2-3 and Section 4."))
    for m in MANEUVERS:
        rows = []
        for r in d.tables[m]:
            rows.append([r["label"], r["paper_text_fcts"], r["paper_text_fc"], fmt_u(r["si_fcts"], r["si_unit"]),
                         fmt_u(r["si_fc"], r["si_unit"]),
                         f"{r['unit']} (stated in the text)" if r["metric"] == "max_abs_error" else r["unit"], fmt_u(r["conv_fcts"], r["unit"]),
                         fmt_u(r["conv_fc"], r["unit"]), ratio(r["ratio_paper"]), ratio(r["ratio_ours"])])
        B.append(("h", 2, f"{PAPER[m]['table']} ({m}): paper vs onepedal"))
        B.append(("table", ["index", "paper FCTS (as printed)", "paper FC (as printed)", "ours FCTS (SI)", "ours FC (SI)",
                            "comparable unit (inferred from FCTS)", "ours FCTS in it", "ours FC in it",
                            "FC/FCTS paper", "FC/FCTS ours"], rows))
    B.append(("p", "The paper prints Tables 2-3 without units; its numbers are quoted as printed. The worst-case errors "
                   "are the values Sec. 4 reads from Figs 9(b) and 12(b). The comparable unit is inferred (next section)."))
    B.append(("h", 2, "Units of Tables 2-3 (inferred)"))
    B.append(("p", "One unit per quantity across both tables, chosen from FCTS alone. FC cannot decide it: the paper "
                   "does not give FC's gains (docs/paper-notes.md 7), so our FC values follow from gains we chose and "
                   "say nothing about the paper's units. A unit is excluded when it puts the paper's FCTS number below "
                   "a physical floor expressed in that unit; the tracking error integrals have no floor (>= 0 only). "
                   "Floors (onepedal.report.build.physical_floors): from the exact torque and power balances of Eqs 1 and 3 "
                   "(both axles), dropping the rolling and slip losses (>= 0), for any run that tracks the reference "
                   "as well as the paper says its FCTS does (" + "; ".join(
                       f"{m}: {FLOOR_TRACKING[m]['text']}" for m in MANEUVERS) + ") on the reference as simulated "
                   f"here (initial.v0 = {load_scenario('paper-speed').initial.v0:g} m/s, an assumption, "
                   "docs/paper-notes.md 5): the torque floor counts the "
                   "momentum gained, the grade impulse and the least aero impulse over the distance the reference "
                   "forces; the energy floor the kinetic energy gained, the work up the grade and the least aero work "
                   "over that distance, less the wheels' initial energy. " + _floor_premise_text(d)))
    rows = []
    for c in d.unit_candidates:
        for x in c["rows"]:
            rows.append([c["quantity"], c["unit"], f"{x['maneuver']} ({PAPER[x['maneuver']]['table']})", x["paper_text"],
                         fmt_u(x["ours"], c["unit"]), f"{x['log10']:+.3f}",
                         "none" if x["floor"] is None else fmt_u(x["floor"], c["unit"]),
                         "yes: paper below floor" if x["excluded"] else "no", f"{c['rms_log10']:.3f}",
                         "chosen" if c["chosen"] else ""])
    B.append(("table", ["quantity", "candidate unit", "table", "paper FCTS", "ours FCTS in the unit",
                        "log10(ours/paper)", "floor in the unit", "excluded by the floor", "RMS log10 (both tables)",
                        "choice"], rows))
    if d.floors_2x:
        metrics = {m: {c: d.runs[(m, c)].metrics for c in CONTROLLERS} for m in MANEUVERS}
        _, cands2 = choose_units(metrics, d.floors_2x)
        lost = [c2 for c, c2 in zip(d.unit_candidates, cands2) if c["excluded"] and not c2["excluded"]]
        chosen2 = {c["quantity"]: c["unit"] for c in cands2 if c["chosen"]}
        same = all(chosen2[c["quantity"]] == c["unit"] for c in d.unit_candidates if c["chosen"])
        if not lost:
            txt = "At twice those errors the floors still exclude every unit excluded above."
        else:
            txt = ("At twice those errors the floors would no longer exclude " + "; ".join(
                f"{c['unit']} for the {c['quantity']} (floor " + ", ".join(
                    f"{fmt_u(x['floor'], c['unit'])} in {PAPER[x['maneuver']]['table']}" for x in c["rows"])
                + f"; paper {', '.join(x['paper_text'] for x in c['rows'])})" for c in lost) + ". "
                + ("The chosen units stay the same: the FCTS distance alone picks them." if same else
                   "The choice would then change to " + "; ".join(f"{q} in {u}" for q, u in chosen2.items()) + "."))
        B.append(("p", "The floors assume the paper's stated tracking errors. " + txt))
    B += _units_under_the_swap(d)
    return B


def unit_flips(d: ReportData) -> dict:
    """Quantity -> (unit with Table 1's geometry, unit with l_f and l_r swapped) where the two differ: the
    report's own variant (the geometry that admits the paper's 11 km/h) decides the unit otherwise."""
    names = [k for k in d.variants if k.startswith("front-heavy")]
    if not names:
        return {}
    v = d.variants[names[0]]
    if not all(m in v and "fcts" in v[m] for m in MANEUVERS):
        return {}
    _, cands_v = choose_units({m: {c: v[m][c] for c in v[m]} for m in MANEUVERS})
    chosen_v = {c["quantity"]: c["unit"] for c in cands_v if c["chosen"]}
    chosen_0 = {c["quantity"]: c["unit"] for c in d.unit_candidates if c["chosen"]}
    out = {}
    for q, u in chosen_0.items():
        if q in chosen_v and chosen_v[q] != u:
            # the swapped run's FCTS against the paper in both units: ours / paper per table row
            ratios = {c["unit"]: [10.0 ** x["log10"] for x in c["rows"]] for c in cands_v
                      if c["quantity"] == q and c["unit"] in (u, chosen_v[q])}
            out[q] = (u, chosen_v[q], ratios)
    return out


def _units_under_the_swap(d: ReportData) -> list[tuple]:
    flips = unit_flips(d)
    chosen_0 = [c["quantity"] for c in d.unit_candidates if c["chosen"]]
    if not d.variants or not chosen_0:
        return []
    kept = [q for q in chosen_0 if q not in flips]
    txt = ("With l_f and l_r swapped (the report's variant whose geometry admits the paper's 11 km/h) the same "
           "choice, from that run's FCTS, " + ("keeps every unit." if not flips else
           "changes " + "; ".join(f"the {q} from {a} to {b} (the swapped run's FCTS over the paper's: "
                                    + ", ".join(f"{fmt(r, 3)}" for r in rat[b]) + f" in {b}, "
                                    + ", ".join(f"{fmt(r, 3)}" for r in rat[a]) + f" in {a})"
                                    for q, (a, b, rat) in flips.items())
           + ": that unit is undetermined (both are shown above against the paper's numbers, as candidates), the "
           + ("others (" + ", ".join(kept) + ") keep theirs." if kept else "others too.")))
    return [("p", txt)]


def _accuracy_blocks(d: ReportData) -> list[tuple]:
    """The numerical accuracy and margins, the further figures of merit, the bounds."""
    B: list[tuple] = []
    B.append(("h", 2, "Numerical accuracy and the margin of every claim"))
    acc_rows = []
    for m in MANEUVERS:
        for k in ("tracking_error_integral", "torque_integral", "power_integral", "max_abs_error", "peak_mu_front"):
            mg, a = _margin(d.accuracy, m, k)
            acc_rows.append([m, k, f"{d.accuracy[(m, 'fcts')].get(k, 0.0):.1e}",
                             f"{d.accuracy[(m, 'fc')].get(k, 0.0):.1e}", f"{mg:.0%}"])
    B.append(("p", "Each run was repeated with " + " and with ".join(
        ", ".join(f"{k} = {v:g}" for k, v in ov.items()) for ov in REFINEMENTS) + " (the controller's "
        f"{load_scenario('paper-speed').controller.sample_time * 1e3:g} ms tick is part of the model and is kept); the accuracy of a number is its largest relative change. A comparison "
        f"counts only beyond max({MARGIN_MIN:.0%}, {MARGIN_FACTOR:g} x accuracy) of the larger value; inside that "
        f"margin it is a tie."))
    B.append(("table", ["maneuver", "metric", "accuracy FCTS (relative)", "accuracy FC (relative)", "margin"], acc_rows))
    B.append(("h", 2, "Further figures of merit"))
    B.append(("table", ["maneuver", "figure of merit", "unit", "FCTS", "FC"],
              [[e["maneuver"], e["label"], e["unit"], fmt(e["fcts"]), fmt(e["fc"])] for e in d.extras]))
    B += bound_blocks(d.unavoidable["rows"], d.unavoidable["split"], PAPER)
    return B


def _claims_blocks(d: ReportData) -> list[tuple]:
    """The figures, the discussion, the claims, the paper against itself, the variants."""
    B: list[tuple] = []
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
    B.append(("p", "Each statement of the paper with the numbers it rests on and the rule that decides it, and the "
                   "bounds of the section above checked against every run they apply to. "
                   "Comparisons count only beyond their margin (previous section): inside it they are a tie, neither "
                   "held nor failed. 'FAILS' marks a statement of the paper that our runs do not reproduce."))
    B.append(("table", ["maneuver", "claim", "FCTS", "FC (or bound)", "rule", "verdict"],
              [[c["maneuver"], c["claim"], _claim_cell(c, "fcts"), _claim_cell(c, "fc"), c.get("rule", ""),
                _verdict_text(c)] for c in d.claims if c.get("kind") != "paper consistency"]))
    B.append(("h", 3, "The paper against its own numbers"))
    B.append(("p", "Sec. 4.3 restates Tables 2-3 in words, and Sec. 4.1 reads two values from one figure; computed "
                   "from the paper's own numbers (docs/paper-notes.md 8, 11):"))
    B.append(("table", ["table", "statement", "the paper's numbers", "computed from them", "rule", "verdict"],
              [[PAPER[c["maneuver"]]["table"] if c["claim"].startswith("Sec. 4.3") else "Sec. 4.1", c["claim"],
                c["paper_numbers"], c["computed"], c["rule"], _verdict_text(c)]
               for c in d.claims if c.get("kind") == "paper consistency"]))
    B.append(("h", 3, "Variants"))
    rows = []
    for name, res in d.variants.items():
        for m in MANEUVERS:
            for c in CONTROLLERS:
                mm = res[m][c]
                su = SI_UNITS[m]
                rows.append([name, m, c, fmt_u(mm["tracking_error_integral"], su["tracking_error_integral"]),
                             fmt_u(mm["torque_integral"], "N*m*s"), fmt_u(mm["power_integral"], "J"),
                             fmt_u(mm["max_abs_error"], su["max_abs_error"])])
    B.append(("table", ["variant", "maneuver", "controller", "int |e| dt", "int |T| dt", "int |T omega_f| dt",
                        "max |e|"], rows))
    return B


def _beyond_blocks(d: ReportData) -> list[tuple]:
    """The sections beyond the paper, the assumptions, the fit, reproducibility."""
    B: list[tuple] = []
    if d.friction:
        B += friction_blocks(d.friction, fmt)
    if d.pedal:
        B += pedal_blocks(d.pedal, fmt)
    if d.league:
        B += league_blocks(d.league, fmt)
    if d.vehicles:
        B += vehicle_blocks(d.vehicles, fmt)
    if d.curves:
        B += curve_blocks(d.curves, fmt)
    B.append(("h", 2, "Assumptions: values the paper leaves open"))
    B.append(("table", ["key", "value used", "unit", "why"],
              [[a["key"], str(a["value"]), a["unit"], a["why"]] for a in d.assumptions]))
    if d.fit is not None:
        B += study.fit_blocks(d.fit)
    B.append(("h", 2, "Reproducibility"))
    meta = d.meta or _reproducibility(d.fit is not None, 0, None)
    g = meta["git"]
    if g["commit"] == "not a git checkout":
        src = "git commit: not a git checkout"
    else:
        # no machine paths in the report: the commit names the source
        src = (f"git commit {g['commit']}{' (with uncommitted changes)' if g['dirty'] else ' (a clean tree)'} of the "
               f"{g['source']}"
               + ("" if g["source"] == "package source" else " (the package ran from an installed copy)"))
    fit_txt = (f" Assumption study: seed {meta['fit']['seed']}, budget {meta['fit']['budget']} value sets, "
               f"{meta['fit']['workers']} workers." if meta.get("fit") else " No assumption study (--fit not given).")
    B.append(("p", f"onepedal {meta['onepedal']}, {src}. Python {meta['python']}, numpy {meta['numpy']}, "
                   f"{meta['platform']}. Command: {meta['command']}.{fit_txt} Every run repeats exactly on the same "
                   f"machine and build: the paper's runs have no random input; the rows with the car's sensors draw "
                   f"seeded noise (sensor.vehicle.seed, stated in their tables); the plant's step halving decides on "
                   f"floating-point results, so another CPU, compiler or math library can differ in the last "
                   f"digits. The MPC's solve times are this machine's, at its load while the report ran: a figure "
                   f"of the machine, not of the law. Metrics of every run: metrics.json, metrics.csv; figures as PNG "
                   f"in figures/."))
    return B


def _blocks(d: ReportData) -> list[tuple]:
    """The report as a list of blocks: ('h', level, text), ('p', text), ('table', header, rows), ('img', key, caption)."""
    return _tables_blocks(d) + _accuracy_blocks(d) + _claims_blocks(d) + _beyond_blocks(d)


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


def _jsonable(x: Any) -> Any:
    """``x`` with every tuple key joined into a "a/b/c" string (the study keys its units by
    (maneuver, metric) and its residuals by (maneuver, metric, controller)), tuples as lists,
    numpy scalars as Python numbers and non-finite floats as None (strict JSON)."""
    if isinstance(x, dict):
        return {("/".join(map(str, k)) if isinstance(k, tuple) else k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, set, frozenset)):
        return [_jsonable(v) for v in (sorted(x) if isinstance(x, (set, frozenset)) else x)]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, numbers.Integral):
        return int(x)
    if isinstance(x, numbers.Real):
        return float(x) if math.isfinite(x) else None
    return x


def write_data(d: ReportData, out: Path) -> dict[str, Path]:
    runs = {f"{m}/{c}": {"status": r.status, **r.metrics} for (m, c), r in d.runs.items()}
    obj = {"onepedal": __version__, "runs": runs,
           "tables": {m: rows for m, rows in d.tables.items()},
           "units": {f"{m}/{k}": {"unit": v[0], "factor": v[1], "rms_log10_distance": v[2]} for (m, k), v in d.units.items()},
           "bounds": [{k: v for k, v in r.items() if k != "windows"} for r in d.unavoidable["rows"]],
           "load_split_bound": d.unavoidable["split"],
           "unit_candidates": d.unit_candidates, "floors": d.floors, "floors_at_twice_the_stated_error": d.floors_2x,
           "accuracy": {f"{m}/{c}": v for (m, c), v in d.accuracy.items()},
           "trace_figures": {f"{m}/{c}": v for (m, c), v in d.trace_figs.items()},
           "margin": {"min": MARGIN_MIN, "factor": MARGIN_FACTOR, "refinements": list(REFINEMENTS)},
           "reproducibility": d.meta,
           "claims": d.claims, "variants": d.variants}
    if d.fit is not None:
        obj["fit"] = _jsonable(d.fit)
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
        Also run the assumption study (:func:`onepedal.report.study.assumption_study`): sensitivity,
        constrained fit to the paper, spread, hold-out and misprint check.
    workers : int, optional
        Threads for the study, an integer >= 1 (default None: all cores).
    fit_budget : int
        Value sets the study evaluates, exactly (4 simulations each); at least
        :data:`onepedal.report.study.MIN_FIT_BUDGET` (checked by :func:`onepedal.report.study.check_fit_budget`).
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
    fit_budget = study.check_fit_budget(fit_budget, "fit_budget")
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
