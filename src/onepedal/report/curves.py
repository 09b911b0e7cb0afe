"""The report's section beyond the paper: the friction a curve leaves.

FCTS on the curve scenarios with its bound counting the curve's lateral force (``controller.lateral = true``, the
default) and with the straight road's bound (``false``): the tires' combined use, the slip, and on the lap of the
clothoid oval the lap time and the battery's energy. Every sentence is decided from the numbers beside it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..checks import peak_slip
from ..plots import pyplot, save_figure
from ..simulate import simulate

__all__ = ["CURVE_SCENARIOS", "LAP", "LAP_M", "curve_runs", "curve_rows", "curve_figure", "curve_blocks"]

#: The curve scenarios the section runs, FCTS with and without the lateral term.
CURVE_SCENARIOS = ("curve-brake-wet", "curve-exit-accel", "curve-lap", "curve-liftoff-ice")
LAP = "curve-lap"
#: The clothoid oval's lap (data/tracks/clothoid-oval.csv: tools/clothoid_track.py's construction) [m].
LAP_M = 876.991118431


def curve_runs() -> dict:
    """(scenario, lateral) -> the FCTS run with a trace."""
    out = {}
    for name in CURVE_SCENARIOS:
        for lat in (True, False):
            r = simulate(name, controller="fcts", overrides={"controller.lateral": lat})
            if not r.ok:
                raise RuntimeError(f"{name} (controller.lateral = {lat}): {r.status} at t = {r.t_end:g} s")
            out[(name, lat)] = r
    return out


def _lap_time(r) -> float:
    tr = r.trace
    return float(np.interp(LAP_M, tr["x"], tr["t"])) if tr["x"][-1] >= LAP_M else float("nan")


def curve_rows(runs: dict) -> list[dict]:
    """A row per scenario and bound: the combined use per axle, the usable friction, the slip, the lap's time and
    energy where the scenario is the lap."""
    rows = []
    for (name, lat), r in runs.items():
        m, sc = r.metrics, r.scenario
        ct = sc.controller
        usable = ct.mu_usable if ct.mu_source == "constant" else ct.mu_margin * sc.tire.D
        row = {"scenario": name, "lateral": lat, "usable": usable, "comb_f": m["peak_combined_mu_front"],
               "comb_r": m["peak_combined_mu_rear"], "slip_f": m["max_abs_slip_front"],
               "past_peak_s": m["time_past_peak_slip"], "D": sc.tire.D}
        if name == LAP:
            row.update(lap_s=_lap_time(r), energy_kJ=m["battery_energy"] / 1e3)
        rows.append(row)
    return rows


def curve_figure(runs: dict, path: Path) -> Path:
    """The lap: the front tire's combined use and the speed against position, with and without the lateral term."""
    plt = pyplot()
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for lat, col, lab in ((True, "#1f77b4", "FCTS, the bound a curve leaves"),
                          (False, "#d62728", "FCTS, the straight road's bound")):
        tr = runs[(LAP, lat)].trace
        k = tr["x"] <= LAP_M
        ax[0].plot(tr["x"][k], tr["mu_comb_f"][k], color=col, lw=1.0, label=lab)
        ax[1].plot(tr["x"][k], tr["v"][k] * 3.6, color=col, lw=1.0, label=lab)
    sc = runs[(LAP, True)].scenario
    ax[0].axhline(sc.controller.mu_usable, color="k", lw=0.6, ls="--", label="mu_usable")
    ax[0].axhline(sc.tire.D, color="k", lw=0.6, ls=":", label="the road's peak D")
    tr = runs[(LAP, True)].trace
    k = tr["x"] <= LAP_M
    ax[1].plot(tr["x"][k], tr["v_ref"][k] * 3.6, color="k", lw=0.8, ls="--", label="reference (curve-speed limit)")
    ax[0].set_ylabel("front combined use [-]")
    ax[1].set_ylabel("speed [km/h]")
    ax[1].set_xlabel("position along the lap [m]")
    for a in ax:
        a.legend(loc="best", fontsize=7)
    fig.suptitle(f"Beyond the paper: {LAP}, a lap of the clothoid oval (D = {sc.tire.D:g})")
    return save_figure(fig, path)


def curve_blocks(rows: list[dict], fmt) -> list[tuple]:
    """Report blocks: the table, and what it says, decided from its numbers."""
    B: list[tuple] = [("h", 2, "Beyond the paper: the friction a curve leaves")]
    B.append(("p", "In a curve the tire carries the path's lateral force (the steady single-track model, F_y = m v^2 "
                   "kappa l / L) and the friction ellipse leaves sqrt((mu F_z)^2 - F_y^2) along the road (docs/model.md, "
                   "curves). FCTS's bound counts it (controller.lateral = true, from the known speed and the path's "
                   "curvature) or is the straight road's mu F_z (false)."))
    B.append(("table", ["scenario", "lateral term", "usable friction", "peak combined use: front, rear",
                        "peak |slip_f|", "time past the peak slip [s]", "lap [s]", "battery energy [kJ]"],
              [[r["scenario"], "on" if r["lateral"] else "off", fmt(r["usable"]),
                f"{fmt(r['comb_f'])}, {fmt(r['comb_r'])}", fmt(r["slip_f"]), fmt(r["past_peak_s"]),
                fmt(r["lap_s"]) if "lap_s" in r else "", fmt(r["energy_kJ"]) if "energy_kJ" in r else ""]
               for r in rows]))
    B.append(("img", "curve_lap", f"{LAP}: the front tire's combined use (top) and the speed along the lap, FCTS "
                                  "with the bound a curve leaves and with the straight road's."))
    by = {(r["scenario"], r["lateral"]): r for r in rows}
    # the tolerance of a bound held through the powertrain's lag: 2 % where the curve's force grows (the lap)
    held = [n for n in dict.fromkeys(r["scenario"] for r in rows)
            if by[(n, True)]["comb_f"] <= 1.02 * by[(n, True)]["usable"]]
    over = [n for n in dict.fromkeys(r["scenario"] for r in rows)
            if by[(n, False)]["comb_f"] > 1.02 * by[(n, False)]["usable"]]
    B.append(("p", f"With the lateral term the front's combined use stays within 2 % of the usable friction on "
                   f"{', '.join(held) or 'none'}; with the straight road's bound it goes beyond it on "
                   f"{', '.join(over) or 'none'}."))
    sp = peak_slip(25.0, 1.5)
    spun = [n for n in dict.fromkeys(r["scenario"] for r in rows)
            if by[(n, False)]["slip_f"] > sp >= by[(n, True)]["slip_f"]]
    if spun:
        B.append(("p", f"Past the tire's peak slip ({fmt(sp)}) with the straight road's bound and below it with the "
                       f"lateral term: {', '.join(spun)}."))
    on, off = by[(LAP, True)], by[(LAP, False)]
    if np.isfinite(on["lap_s"]) and np.isfinite(off["lap_s"]):
        d = on["lap_s"] - off["lap_s"]
        # a lap time differs beyond the tick's resolution (0.01 s) or it is the same
        word = "slower" if d > 0.01 else "faster" if d < -0.01 else "as fast"
        B.append(("p", f"The lap: {fmt(on['lap_s'])} s with the lateral term against {fmt(off['lap_s'])} s without "
                       f"({word}), {fmt(on['energy_kJ'])} kJ against {fmt(off['energy_kJ'])} kJ from the battery, the "
                       f"front's combined use at most {fmt(on['comb_f'])} against {fmt(off['comb_f'])} (the road's "
                       f"peak {fmt(on['D'])})."))
    return B
