"""The randomized campaign at scale: N seeded random scenarios over the documented ranges, each checked by
every physical invariant (onepedal.invariants). Prints the table invariant / runs it applied to /
violations and writes results_campaign.json.

    .venv/bin/python benchmarks/bench_campaign.py [--n 100000] [--workers 2] [--out benchmarks/results_campaign.json]

The same script run with an older installation of onepedal measures "before" (scenarios that older
code refuses are counted as refused; invariants on columns it lacks are skipped).
"""
from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from machine import machine  # benchmarks/machine.py (the script's folder is on the path)

CHUNK = 500


def _chunk(args):
    seed, n = args
    from onepedal.campaign import run_campaign

    r = run_campaign(n, seed=seed, progress=False)
    ex = {k: [(i, d, m) for i, d, m in v[:2]] for k, v in r.examples.items()}
    return {"n": r.n, "refused": r.refused, "counts": r.counts, "checked": r.checked, "status": r.status,
            "examples": ex, "refusals": r.refusals[:2], "seed": seed}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_campaign.json")))
    a = ap.parse_args()
    import onepedal
    from onepedal.invariants import INVARIANTS

    jobs = [(1000 + i, min(CHUNK, a.n - i * CHUNK)) for i in range(-(-a.n // CHUNK))]
    tot = {"n": 0, "refused": 0, "counts": {}, "checked": {}, "status": {}, "examples": {}, "refusals": []}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.workers) as ex:
        for k, r in enumerate(ex.map(_chunk, jobs), 1):
            tot["n"] += r["n"]
            tot["refused"] += r["refused"]
            for key in ("counts", "checked", "status"):
                for name, c in r[key].items():
                    tot[key][name] = tot[key].get(name, 0) + c
            for name, v in r["examples"].items():
                tot["examples"].setdefault(name, [])
                tot["examples"][name] += [{"chunk_seed": r["seed"], "index": i, "scenario": d, "violation": m}
                                          for i, d, m in v][: max(0, 3 - len(tot["examples"][name]))]
            tot["refusals"] += [{"chunk_seed": r["seed"], "index": i, "reason": w} for i, w in r["refusals"]][
                : max(0, 3 - len(tot["refusals"]))]
            print(f"\r{tot['n']:,} / {a.n:,} scenarios ({time.perf_counter() - t0:.0f} s)", end="", flush=True)
    print()
    tot["seconds"] = time.perf_counter() - t0
    tot["machine"] = machine()  # the CPU beside the time
    tot["onepedal"] = onepedal.__file__
    print(f"{tot['n']:,} scenarios, {tot['refused']:,} refused by the schema, status {tot['status']}, "
          f"{tot['seconds']:.0f} s on {a.workers} workers")
    print(f"{'invariant':36s} {'runs':>8s} {'violations':>10s}")
    for name in INVARIANTS:
        print(f"{name:36s} {tot['checked'].get(name, 0):8d} {tot['counts'].get(name, 0):10d}")
    Path(a.out).write_text(json.dumps(tot, indent=1, default=str) + "\n")


if __name__ == "__main__":
    main()
