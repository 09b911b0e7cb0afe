"""The tick as a parameter: the paper's maneuvers and the lift-off on ice at 1-20 ms, ideal and car sensing.

Prints the convergence table of docs/model.md ("The controller's tick") and writes results_ticks.json.

    .venv/bin/python benchmarks/bench_ticks.py [--out benchmarks/results_ticks.json]
"""
from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

import numpy as np

import onepedal

TICKS = (0.001, 0.002, 0.005, 0.01, 0.02)
CAR = {"sensor.kind": "vehicle", "estimator.kind": "observer"}


def _dec(r, t0=1.2, t1=7.9):
    t, v = r.trace["t"], r.trace["v"]
    i0, i1 = np.searchsorted(t, t0), np.searchsorted(t, t1)
    return float(-(v[i1] - v[i0]) / (t[i1] - t[i0]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_ticks.json")))
    a = ap.parse_args()
    rows = []
    for name, over in (("paper-speed", {}), ("paper-position", {}), ("paper-speed-sensors", {}),
                       ("paper-position-sensors", {}), ("liftoff-ice", {}), ("liftoff-ice", CAR)):
        for dt in TICKS:
            r = onepedal.simulate(name, overrides={**over, "controller.sample_time": dt})
            m = r.metrics
            rows.append({"scenario": name, "sensing": "car" if (over or "sensors" in name) else "ideal", "dt_s": dt,
                         "status": r.status, "tracking_error_integral": m["tracking_error_integral"],
                         "max_abs_error": m["max_abs_error"], "time_past_peak_slip": m["time_past_peak_slip"],
                         "mu_hat_max_abs_error": m["mu_hat_max_abs_error"],
                         "speed_estimate_max_abs_error": m["speed_estimate_max_abs_error"],
                         "deceleration": _dec(r) if name == "liftoff-ice" else None})
    print(f"{'scenario':24s} {'sensing':7s} {'dt [ms]':>7s} {'int|e|':>10s} {'vs 1 ms':>8s} {'max|e|':>8s} "
          f"{'past peak [s]':>13s} {'mu_hat err':>10s} {'v_hat err':>9s} {'decel':>7s}")
    for row in rows:
        ref = next(q for q in rows if q["scenario"] == row["scenario"] and q["sensing"] == row["sensing"]
                   and q["dt_s"] == 0.001)
        base = ref["tracking_error_integral"]
        rel = row["tracking_error_integral"] / base - 1.0 if base > 0 else 0.0
        dec = f"{row['deceleration']:.3f}" if row["deceleration"] is not None else "-"
        print(f"{row['scenario']:24s} {row['sensing']:7s} {row['dt_s'] * 1e3:7g} {row['tracking_error_integral']:10.3f} "
              f"{100 * rel:+7.2f}% {row['max_abs_error']:8.3f} {row['time_past_peak_slip']:13.3f} "
              f"{row['mu_hat_max_abs_error']:10.3f} {row['speed_estimate_max_abs_error']:9.3f} {dec:>7s}")
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    Path(a.out).write_text(json.dumps({"git": head, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
