"""The report's section beyond the paper: friction estimation and slip feedback.

The built-in ice steps (dry road turning to ice while accelerating and while braking with regen)
run under five loops: the paper's law, the crude release rule, the capacity slip feedback (no
friction value), the friction estimator with the capacity feedback (the scenarios' own setting) and
an oracle that knows the road's friction. Every sentence is decided from the numbers beside it, and
the checks a test can make are returned with them.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..checks import peak_slip
from ..plots import pyplot, save_figure
from ..scenario import sensing_text
from ..stages import caps
from ..simulate import simulate

__all__ = ["FRICTION_SCENARIOS", "LOOPS", "friction_runs", "friction_rows", "friction_figure", "friction_blocks",
           "PEAK_SLIP_GOAL", "RECOVERY_GOAL_S"]

FRICTION_SCENARIOS = ("ice-step-drive", "ice-step-regen")
#: The goals: peak |slip_f| and the time past the tire's peak slip after the ice.
PEAK_SLIP_GOAL = 0.25
RECOVERY_GOAL_S = 0.5
_CONST = {"controller.mu_source": "constant", "controller.mu_usable": 0.9, "estimator.kind": "ideal"}
#: label -> overrides of the built-in scenario
LOOPS = {
    "paper's law (mu_usable 0.9, no slip feedback)": {**_CONST, "controller.slip_feedback": "off"},
    "release rule (no force while |slip| > 0.08)": {**_CONST, "controller.slip_feedback": "release"},
    "capacity slip feedback, mu_usable 0.9": dict(_CONST),
    "capacity slip feedback + friction estimator": {},
    "the same with the vehicle sensors and the observer": {"sensor.kind": "vehicle", "estimator.kind": "observer"},
    "capacity slip feedback + oracle friction": {"controller.mu_source": "known", "estimator.kind": "ideal"},
}


def friction_runs() -> dict[tuple[str, str], Any]:
    """(scenario, loop label) -> traced Result."""
    return {(s, lab): simulate(s, overrides=o) for s in FRICTION_SCENARIOS for lab, o in LOOPS.items()}


def friction_rows(runs: dict) -> list[dict]:
    """One row per run: peak slip, time past the peak slip, detection time, tracking error integral, and
    whether the goals hold (peak <= 0.25, back below the peak within 0.5 s)."""
    rows = []
    for (s, lab), r in runs.items():
        m, sc = r.metrics, r.scenario
        # decided from the run's configuration, never from its label
        rows.append({"scenario": s, "loop": lab, "peak_slip": m["peak_slip_after_drop"],
                     "time_past_peak": m["time_past_peak_slip"], "detect": m["friction_drop_detect_time"],
                     "estimates": "mu_hat" in caps("estimator", sc.estimator.kind), "tracking": m["tracking_error_integral"],
                     "sensing": sensing_text(sc),
                     "meets": m["peak_slip_after_drop"] <= PEAK_SLIP_GOAL and m["time_past_peak_slip"] <= RECOVERY_GOAL_S})
    return rows


def friction_figure(runs: dict, path: Path) -> Path:
    """Slip, mu_hat against the road, and F_max against the force the road carries, for both ice steps."""
    plt = pyplot()
    fig, ax = plt.subplots(3, 2, figsize=(10, 7.5), sharex="col")
    sp = peak_slip(25.0, 1.5)
    show = ["paper's law (mu_usable 0.9, no slip feedback)", "release rule (no force while |slip| > 0.08)",
            "capacity slip feedback + friction estimator", "capacity slip feedback + oracle friction"]
    colors = ["#d62728", "#ff7f0e", "#1f77b4", "#2ca02c"]
    for j, s in enumerate(FRICTION_SCENARIOS):
        for lab, col in zip(show, colors):
            tr = runs[(s, lab)].trace
            ax[0, j].plot(tr["t"], tr["slip_f"], color=col, lw=1.0, label=lab)
        for y in (sp, -sp):
            ax[0, j].axhline(y, color="k", lw=0.6, ls=":")
        ax[0, j].set_ylim(-0.6, 0.6)
        ax[0, j].set_ylabel("front slip [-]")
        ax[0, j].set_title(f"{s}: slip (dotted: the tire's peak slip {sp:.3f})")
        tr = runs[(s, "capacity slip feedback + friction estimator")].trace
        ax[1, j].plot(tr["t"], tr["mu_road"], color="k", lw=1.2, label="road's peak friction")
        ax[1, j].plot(tr["t"], tr["mu_hat"], color="#1f77b4", lw=1.0, ls="--", label="mu_hat (estimator)")
        ax[1, j].set_ylabel("peak friction [-]")
        ax[1, j].set_title("friction estimate against the road")
        road = tr["mu_road"] * np.maximum(tr["Fz_f"], 0.0)
        ax[2, j].plot(tr["t"], road, color="k", lw=1.2, label="force the road carries (peak)")
        ax[2, j].plot(tr["t"], tr["Fx_max"], color="#1f77b4", lw=1.0, ls="--", label="F_max (estimate x capacity share)")
        ax[2, j].plot(tr["t"], np.abs(tr["Fx_f"]), color="#9467bd", lw=0.9, label="|F_x,f| (tire)")
        ax[2, j].set_ylabel("front force [N]")
        ax[2, j].set_xlabel("t [s]")
        ax[2, j].set_title("capacity against the road")
    ax[0, 0].legend(loc="upper left", fontsize=7)
    ax[1, 0].legend(loc="upper right", fontsize=7)
    ax[2, 0].legend(loc="upper right", fontsize=7)
    fig.suptitle("Beyond the paper: a dry road turning to ice")
    return save_figure(fig, path)


def friction_blocks(rows: list[dict], fmt) -> list[tuple]:
    """Report blocks: what the section claims, decided from the rows."""
    B: list[tuple] = [("h", 2, "Beyond the paper: friction estimation and slip feedback")]
    B.append(("p", "A dry road (D = 1.0) turns to ice (mu 0.15) while the car accelerates at 2 m/s^2 from 60 km/h "
                   "(ice-step-drive) and while it brakes at 2 m/s^2 with regen (ice-step-regen). FCTS bounds the force, "
                   "not the slip: past the tire's peak slip the Magic Formula falls and the wheel spins up or locks. "
                   "The loops below differ only in the keys named (docs/model.md, slip feedback and friction "
                   f"estimation). Goals: peak |slip_f| <= {PEAK_SLIP_GOAL:g} and at most {RECOVERY_GOAL_S:g} s past "
                   "the tire's peak slip after the ice; ideal sensing unless the loop says otherwise."))
    B.append(("table", ["scenario", "loop", "sensing", "peak |slip_f| after the ice", "time past the peak slip [s]",
                        "mu_hat within 20 % of the ice after [s]", "int |e| dt [m]", "goals met"],
              [[r["scenario"], r["loop"], r["sensing"], fmt(r["peak_slip"]), fmt(r["time_past_peak"]),
                fmt(r["detect"]) if r["estimates"] else "no estimate", fmt(r["tracking"]), "yes" if r["meets"] else "no"]
               for r in rows]))
    by = {(r["scenario"], r["loop"]): r for r in rows}
    paper = [by[(s, next(iter(LOOPS)))] for s in FRICTION_SCENARIOS]
    cap = [by[(s, "capacity slip feedback, mu_usable 0.9")] for s in FRICTION_SCENARIOS]
    rel = [by[(s, "release rule (no force while |slip| > 0.08)")] for s in FRICTION_SCENARIOS]
    est = [by[(s, "capacity slip feedback + friction estimator")] for s in FRICTION_SCENARIOS]
    real = [by[(s, "the same with the vehicle sensors and the observer")] for s in FRICTION_SCENARIOS]
    text = []
    if not any(r["meets"] for r in paper):
        text.append(f"The paper's law misses both goals: {fmt(paper[0]['time_past_peak'])} s and "
                    f"{fmt(paper[1]['time_past_peak'])} s past the peak slip.")
    if all(r["meets"] for r in cap):
        text.append("The capacity slip feedback meets both goals in both directions without any friction value "
                    f"(peak slip {fmt(cap[0]['peak_slip'])} and {fmt(cap[1]['peak_slip'])}).")
    if not any(r["meets"] for r in rel):
        text.append("The release rule alone does not: it releases, the wheel grips, the full F_max is asked for again "
                    f"and the slip returns past the peak ({fmt(rel[0]['time_past_peak'])} s and "
                    f"{fmt(rel[1]['time_past_peak'])} s past it).")
    if all(r["meets"] for r in est):
        text.append(f"With the friction estimator the estimate is within 20 % of the ice after {fmt(est[0]['detect'])} s "
                    f"and {fmt(est[1]['detect'])} s, and the goals hold.")
    if all(r["meets"] for r in real):
        text.append("They hold too with what a car measures (encoders, accelerometer, torque estimate, GNSS with "
                    f"seeded noise, and the observer): peak slip {fmt(real[0]['peak_slip'])} and "
                    f"{fmt(real[1]['peak_slip'])}, the ice found after {fmt(real[0]['detect'])} s and "
                    f"{fmt(real[1]['detect'])} s.")
    B.append(("p", " ".join(text) + " Figure: slip, the estimate against the road, F_max against the force the road "
                                   "carries."))
    B.append(("img", "friction_ice_steps", "Ice steps: slip (top), mu_hat against the road (middle; the estimator's "
                                          "prior is the dry road's 1.0, so on the dry stretch mu_hat shows the prior "
                                          "until the tire is worked hard enough to tell), F_max against the force "
                                          "the road carries (bottom)."))
    return B
