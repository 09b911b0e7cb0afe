"""The seed study: a 10,000-run study over sensor seeds and road friction against the 10,000-run
batch of benchmarks/run.py (workload b), measured interleaved in one process.

    .venv/bin/python benchmarks/seed_study.py [--n 10000] [--rounds 2] [--out PATH]

The study: paper-speed with the vehicle sensors, the observer and estimated friction
(paper-speed-sensors), sensor.vehicle.seed = 0..n-1 and tire.D uniform in [0.3, 1.0]. The baseline: the
same scenario with the paper's loop and the batch of workload (b) (mass, tire.D, grade offset, v0).
Prints both times, their ratio (goal <= 2) and the plant steps per run, which is what the noise
costs (the integrator follows the noisy torque requests).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import onepedal  # noqa: E402
from machine import machine  # noqa: E402
from run import batch_inputs  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--out", default=str(HERE / "seed_study.json"))
    a = ap.parse_args(argv)
    rng = np.random.default_rng(20261215)
    study = {"sensor.vehicle.seed": np.arange(a.n), "tire.D": rng.uniform(0.3, 1.0, a.n)}
    base = batch_inputs(a.n)
    onepedal.simulate_batch("paper-speed-sensors", {k: v[:100] for k, v in study.items()}, workers=2)
    onepedal.simulate_batch("paper-speed", {k: v[:100] for k, v in base.items()}, workers=2)
    rows = []
    oracle = None
    for r in range(a.rounds):
        t = time.perf_counter()
        bb = onepedal.simulate_batch("paper-speed", base, workers=2)
        tb = time.perf_counter() - t
        t = time.perf_counter()
        bs = onepedal.simulate_batch("paper-speed-sensors", study, workers=2)
        ts = time.perf_counter() - t
        # the same roads through the ideal loop with the road's true friction (the oracle, F_max = 0.9 D F_zf):
        # how much what a car measures costs in tracking
        if r == 0:
            bo = onepedal.simulate_batch("paper-speed", {"tire.D": study["tire.D"]}, workers=2,
                                         overrides={"controller.mu_source": "known"})
            rel = bs.metrics["tracking_error_integral"] / bo.metrics["tracking_error_integral"] - 1.0
            print(f"tracking error integral against the oracle, same D: median {np.median(rel):+.2%}, "
                  f"5-95 % {np.percentile(rel, 5):+.2%} .. {np.percentile(rel, 95):+.2%}, worst {rel.max():+.2%}")
            dif = bs.metrics["tracking_error_integral"] - bo.metrics["tracking_error_integral"]
            print(f"  absolute [m]: median {np.median(dif):+.2f}, 95 % {np.percentile(dif, 95):+.2f}, worst {dif.max():+.2f} "
                  f"(the relative figures are large where the oracle's integral is a few metres: D near 1)")
            per_d = []
            for lo in np.arange(0.3, 1.0, 0.1):
                sel = (study["tire.D"] >= lo) & (study["tire.D"] < lo + 0.1)
                per_d.append({"D": [round(float(lo), 1), round(float(lo) + 0.1, 1)], "median": float(np.median(rel[sel])),
                              "max": float(rel[sel].max()), "abs_max_m": float(dif[sel].max())})
                print(f"  D {lo:.1f}-{lo + 0.1:.1f}: median {per_d[-1]['median']:+.2%}, max {per_d[-1]['max']:+.2%}, "
                      f"worst {per_d[-1]['abs_max_m']:+.2f} m")
            steps_same_roads = float(np.mean(bs.metrics["plant_steps"]) / np.mean(bo.metrics["plant_steps"]) - 1.0)
            print(f"  plant steps against the same roads with ideal sensing: {steps_same_roads:+.1%}")
            oracle = {"median": float(np.median(rel)), "p5": float(np.percentile(rel, 5)), "per_D": per_d,
                      "plant_steps_vs_same_roads_ideal": steps_same_roads,
                      "p95": float(np.percentile(rel, 95)), "worst": float(rel.max()),
                      "abs_median_m": float(np.median(dif)), "abs_p95_m": float(np.percentile(dif, 95)),
                      "abs_worst_m": float(dif.max())}
        rows.append({"round": r, "baseline_s": tb, "study_s": ts, "ratio": ts / tb,
                     "baseline_steps_per_run": float(np.mean(bb.metrics["plant_steps"])),
                     "study_steps_per_run": float(np.mean(bs.metrics["plant_steps"])),
                     "study_ok": int(bs.ok.sum()), "study_runs_past_peak_slip": int((bs.metrics["time_past_peak_slip"] > 0).sum())})
        print(f"round {r}: baseline {tb:.1f} s, study {ts:.1f} s, ratio {ts / tb:.2f} "
              f"(plant steps per run {rows[-1]['baseline_steps_per_run']:.0f} / {rows[-1]['study_steps_per_run']:.0f}; "
              f"study ok {rows[-1]['study_ok']}, past the peak slip in {rows[-1]['study_runs_past_peak_slip']})")
    ratio = float(np.median([r["ratio"] for r in rows]))
    out = {"n": a.n, "machine": machine(), "rounds": rows, "median_ratio": ratio, "goal": "<= 2",
           "loadavg_at_start": list(os.getloadavg()),
           "tracking_vs_oracle": oracle}
    Path(a.out).write_text(json.dumps(out, indent=1))
    print(f"median ratio {ratio:.2f} (goal <= 2) -> {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
