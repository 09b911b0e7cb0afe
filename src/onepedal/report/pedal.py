"""The report's section beyond the paper: one-pedal driving.

The lift-off on ice (liftoff-ice) under the production map without friction awareness (`raw`) and
under FCTS as the arbiter, and every built-in drive cycle driven with the one pedal by the pedal
driver, with the motor and battery (energy table). Every sentence is decided from the numbers beside it.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..checks import peak_slip
from ..cycles import CYCLES
from ..plots import pyplot, save_figure
from ..scenario import sensing_text
from ..simulate import simulate

__all__ = ["LIFTOFF", "CYCLE_OVERRIDES", "WLTC_RMS_GOAL_KMH", "pedal_runs", "pedal_rows", "pedal_figure",
           "pedal_blocks"]

LIFTOFF = "liftoff-ice"
#: How the drive cycles are driven: the pedal driver, FCTS arbitrating, the motor and battery.
CYCLE_OVERRIDES = {"driver.kind": "pedal-driver", "actuator.kind": "motor"}
#: The goal for WLTC 3b driven by the pedal driver: speed error RMS [km/h].
WLTC_RMS_GOAL_KMH = 1.0
#: |slip_f| beyond this is a locked wheel (a sliding tire; slip -1 is a stopped wheel).
LOCKED_SLIP = 0.9


#: The lift-off's runs: label -> (controller, overrides). "fcts-front": the arbiter with regen only (no
#: friction brakes), so the rear brakes' share is seen.
LIFTOFF_RUNS = {"raw": ("raw", {}), "fcts-front": ("fcts", {"actuator.motor.brake_torque_max": 0.0}), "fcts": ("fcts", {}),
                "fcts, car sensors": ("fcts", {"sensor.kind": "vehicle", "estimator.kind": "observer"})}
#: WLTC 3b again with a full battery: no charge acceptance, the friction brakes take the braking.
FULL_BATTERY = {"actuator.motor.soc0": 1.0}
#: What a car measures: the vehicle sensors (seeded noise) and the observer, beside the ideal rows.
CAR_SENSORS = {"sensor.kind": "vehicle", "estimator.kind": "observer"}


def pedal_runs() -> dict[str, Any]:
    """LIFTOFF_RUNS' labels -> the lift-off; 'cycle-<name>' -> the cycle driven by pedal; 'cycle-wltc3b-full'
    -> WLTC 3b from a full battery (traced Results)."""
    out = {lab: simulate(LIFTOFF, controller=c, overrides=o) for lab, (c, o) in LIFTOFF_RUNS.items()}
    for n in CYCLES:
        out[f"cycle-{n}"] = simulate(f"cycle-{n}", overrides=CYCLE_OVERRIDES)
    out["cycle-wltc3b-full"] = simulate("cycle-wltc3b", overrides={**CYCLE_OVERRIDES, **FULL_BATTERY})
    out["cycle-wltc3b-car-sensors"] = simulate("cycle-wltc3b", overrides={**CYCLE_OVERRIDES, **CAR_SENSORS})
    return out


def pedal_rows(runs: dict) -> dict:
    """{'liftoff': [row per controller], 'cycles': [row per cycle], 'peak_slip': the tire's}."""
    lift = []
    for lab in LIFTOFF_RUNS:
        r = runs[lab]
        tr, m = r.trace, r.metrics
        # after the lift-off: from the first tick the pedal is fully released (the scenario's ramp end)
        after = tr["t"] >= tr["t"][np.argmax(tr["pedal"] == 0.0)]
        dt = r.scenario.controller.sample_time
        lift.append({"controller": lab, "sensing": sensing_text(r.scenario),
                     "peak_slip": m["max_abs_slip_front"], "peak_slip_rear": m["max_abs_slip_rear"],
                     "time_past_peak": m["time_past_peak_slip"],
                     "time_locked": float(np.count_nonzero(np.abs(tr["slip_f"]) > LOCKED_SLIP) * dt),
                     "decel": float(-np.mean(tr["a"][after])), "regen_kJ": m["regen_energy"] / 1e3,
                     "brake_kJ": m["brake_energy"] / 1e3, "regen_share": m["regen_share"],
                     "v_end": float(tr["v"][-1]), "mu_road": float(np.min(tr["mu_road"]))})
    cycles = []
    for key in [f"cycle-{n}" for n in CYCLES] + ["cycle-wltc3b-full", "cycle-wltc3b-car-sensors"]:
        r = runs[key]
        tr, m = r.trace, r.metrics
        e = tr["v"] - tr["v_ref"]
        label = key[len("cycle-"):].replace("-full", ", full battery").replace("-car-sensors", ", car sensors")
        cycles.append({"cycle": label, "ok": r.ok, "sensing": sensing_text(r.scenario),
                       "rms_kmh": float(np.sqrt(np.mean(e ** 2)) * 3.6),
                       "max_kmh": float(np.max(np.abs(e)) * 3.6), "consumption": m["consumption"],
                       "wheel_kWh": m["traction_energy"] / 3.6e6, "regen_kWh": m["battery_regen_energy"] / 3.6e6,
                       "brake_kWh": m["brake_energy"] / 3.6e6, "regen_share": m["regen_share"],
                       "rollback_mm": m["rollback"] * 1e3})
    return {"liftoff": lift, "cycles": cycles, "peak_slip": peak_slip(25.0, 1.5)}


def pedal_figure(runs: dict, path: Path) -> Path:
    """The lift-off on ice: slip, the map's demand against the torque asked of the motor, speed."""
    plt = pyplot()
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    sp = peak_slip(25.0, 1.5)
    labels = {"raw": "raw map (no friction bound)", "fcts-front": "FCTS arbiter, regen only",
              "fcts": "FCTS arbiter + rear friction brakes"}
    for c, col in (("raw", "#d62728"), ("fcts-front", "#ff7f0e"), ("fcts", "#1f77b4")):
        tr = runs[c].trace
        lab = labels[c]
        ax[0].plot(tr["t"], tr["slip_f"], color=col, lw=1.0, label=lab)
        ax[1].plot(tr["t"], tr["torque_request"], color=col, lw=1.0, label=f"torque request, {lab}")
        ax[2].plot(tr["t"], tr["v"] * 3.6, color=col, lw=1.0, label=lab)
    tr = runs["fcts"].trace
    ax[1].plot(tr["t"], tr["torque_demand"], color="k", lw=0.9, ls="--", label="the map's demand (FCTS run)")
    ax[1].plot(tr["t"], -tr["brake_r"], color="#1f77b4", lw=0.9, ls=":", label="rear friction brake, FCTS + brakes (sign: braking)")
    for y in (sp, -sp):
        ax[0].axhline(y, color="k", lw=0.6, ls=":")
    ax[0].set_ylabel("front slip [-]")
    ax[0].set_title(f"{LIFTOFF}: slip (dotted: the tire's peak slip {sp:.3f})")
    ax[1].set_ylabel("torque [N m]")
    ax[2].set_ylabel("speed [km/h]")
    ax[2].set_xlabel("t [s]")
    for a in ax:
        a.legend(loc="best", fontsize=7)
    fig.suptitle("Beyond the paper: one-pedal lift-off on ice")
    return save_figure(fig, path)


def pedal_blocks(rows: dict, fmt) -> list[tuple]:
    """Report blocks: what the section claims, decided from the rows."""
    sp = rows["peak_slip"]
    by = {r["controller"]: r for r in rows["liftoff"]}
    raw, front, fc = by["raw"], by["fcts-front"], by["fcts"]
    B: list[tuple] = [("h", 2, "Beyond the paper: one-pedal driving")]
    B.append(("p", "A one-pedal map (driver.kind = pedal-map, docs/model.md) turns the pedal into a wheel torque "
                   "demand: drive above a speed-dependent coast point, lift-off regen below it (2 m/s^2 at zero "
                   "pedal), creep, hold, a jerk limit. On ice (D = 0.15) at 60 km/h the pedal goes from cruise to 0 in "
                   "0.2 s. raw passes the demand to the motor, as a production map without friction awareness; FCTS "
                   "arbitrates it with the friction estimator and the capacity slip feedback, with regen alone "
                   "(fcts-front: actuator.motor.brake_torque_max = 0) and with the friction brakes of both axles, where it asks "
                   "the rear brakes for what the front's friction cannot carry (fcts; actuator.kind = motor, "
                   "docs/model.md, friction brakes and blending). These runs sense ideally (the estimator reads the "
                   "plant's signals); the last row is the same with what a car measures (the vehicle sensors, seeded "
                   "noise, and the observer)."))
    B.append(("table", ["run", "sensing", "peak |slip_f|", "peak |slip_r|", "time past the peak slip [s]",
                        f"time locked, |slip_f| > {LOCKED_SLIP:g} [s]", "mean deceleration after the lift-off [m/s^2]",
                        "regen at the hub [kJ]", "friction brakes [kJ]", "regen share of braking"],
              [[r["controller"], r["sensing"], fmt(r["peak_slip"]), fmt(r["peak_slip_rear"]), fmt(r["time_past_peak"]),
                fmt(r["time_locked"]), fmt(r["decel"]), fmt(r["regen_kJ"]), fmt(r["brake_kJ"]), fmt(r["regen_share"])]
               for r in rows["liftoff"]]))
    text = []
    if raw["time_locked"] > 0.0:
        text.append(f"raw locks the front wheel: {fmt(raw['time_locked'])} s with |slip_f| > {LOCKED_SLIP:g}.")
    if fc["peak_slip"] < sp and fc["time_past_peak"] == 0.0 and front["peak_slip"] < sp and front["time_past_peak"] == 0.0:
        text.append(f"FCTS keeps |slip_f| at most {fmt(max(fc['peak_slip'], front['peak_slip']))}, below the tire's "
                    f"peak slip {fmt(sp)}" + (f", and the braked rear at {fmt(fc['peak_slip_rear'])}."
                                               if fc["peak_slip_rear"] < sp else "."))
    # a comparison needs a margin well above the runs' numerical accuracy (1e-6 of these values)
    if fc["decel"] > raw["decel"] * 1.01:
        text.append(f"It slows the car harder than the sliding tire ({fmt(fc['decel'])} against {fmt(raw['decel'])} "
                    "m/s^2)")
        if fc["regen_kJ"] > raw["regen_kJ"] * 1.01:
            text[-1] += f" and recovers {fmt(fc['regen_kJ'] / raw['regen_kJ'])} times the energy at the hub."
        else:
            text[-1] += "."
    car = by.get("fcts, car sensors")
    if car is not None:
        rel = car["decel"] / fc["decel"]
        verdict = ("the same deceleration within 1 %" if abs(rel - 1.0) <= 0.01
                   else f"{fmt(rel)} times the ideal run's deceleration")
        text.append(f"With the car's sensors FCTS gives {verdict} ({fmt(car['decel'])} against {fmt(fc['decel'])} "
                    f"m/s^2), peak |slip_f| {fmt(car['peak_slip'])}"
                    + (", below the peak slip." if car["peak_slip"] < sp and car["time_past_peak"] == 0.0
                       else f", {fmt(car['time_past_peak'])} s past the peak slip."))
    if fc["decel"] > front["decel"] * 1.01:
        g = 9.81
        text.append(f"The rear brakes take it from {fmt(front['decel'])} m/s^2 with regen alone to {fmt(fc['decel'])}, "
                    f"{fmt(fc['decel'] / (fc['mu_road'] * g))} of the road's D g = {fmt(fc['mu_road'] * g)} m/s^2 (the "
                    "rolling resistance and the drag add to the tires' force).")
    B.append(("p", " ".join(text) + " Figure: slip, the demand against the torque request and the rear brake, speed."))
    B.append(("img", "pedal_liftoff_ice", "One-pedal lift-off on ice: slip (top), the map's demand, the torque "
                                         "requests and the rear brake (middle), speed (bottom)."))
    B.append(("p", "Every built-in drive cycle driven with the one pedal by the preview + integral driver "
                   "(driver.kind = pedal-driver) through the map and FCTS, with the motor, battery and friction brakes "
                   "(actuator.kind = motor: 80 kW, 50 kW regen, efficiency 0.9, 300 W of auxiliaries, regen handed "
                   "to the brakes below 1 m/s; docs/model.md), and WLTC 3b again from a full battery and with what a "
                   "car measures (the vehicle sensors and the observer):"))
    B.append(("table", ["cycle", "sensing", "speed error RMS [km/h]", "max [km/h]", "consumption [kWh/100 km]",
                        "traction at the hub [kWh]", "regen into the battery [kWh]", "friction brakes [kWh]",
                        "regen share of braking", "rollback at the stops [mm]"],
              [[r["cycle"], r["sensing"], fmt(r["rms_kmh"]), fmt(r["max_kmh"]), fmt(r["consumption"]), fmt(r["wheel_kWh"]),
                fmt(r["regen_kWh"]), fmt(r["brake_kWh"]), fmt(r["regen_share"]), fmt(r["rollback_mm"])]
               for r in rows["cycles"]]))
    cyc = {r["cycle"]: r for r in rows["cycles"]}
    w, full = cyc.get("wltc3b"), cyc.get("wltc3b, full battery")
    if w is not None:
        verdict = "within" if w["rms_kmh"] <= WLTC_RMS_GOAL_KMH else "outside"
        line = (f"WLTC 3b: speed error RMS {fmt(w['rms_kmh'])} km/h, {verdict} the goal of "
                f"{WLTC_RMS_GOAL_KMH:g} km/h; {fmt(w['consumption'])} kWh/100 km at the battery; regen gives "
                f"{fmt(w['regen_share'])} of the braking energy.")
        if full is not None and full["regen_share"] < w["regen_share"] - 0.01:
            line += (f" From a full battery the friction brakes take the braking regen cannot (regen share "
                     f"{fmt(full['regen_share'])}), the speed error RMS is {fmt(full['rms_kmh'])} km/h")
            line += (f" and the consumption rises to {fmt(full['consumption'])} kWh/100 km."
                     if full["consumption"] > w["consumption"] * 1.001 else ".")
        car = cyc.get("wltc3b, car sensors")
        if car is not None:
            line += (f" With the car's sensors: {fmt(car['rms_kmh'])} km/h RMS, "
                     f"{'within' if car['rms_kmh'] <= WLTC_RMS_GOAL_KMH else 'outside'} the goal, "
                     f"{fmt(car['consumption'])} kWh/100 km.")
        B.append(("p", line))
    return B
