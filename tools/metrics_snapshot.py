"""Every metric of every built-in scenario under both paper controllers, to check a refactor.

    python tools/metrics_snapshot.py save before.json      # on the old build
    python tools/metrics_snapshot.py save after.json       # on the new build
    python tools/metrics_snapshot.py compare before.json after.json [--rel 1e-9] [--abs 1e-12]

``compare`` prints the worst difference per run and exits 1 when any metric differs by more than
``rel * |before| + abs`` (a status change always fails). Not a test: FC spins the wheel past the
tire's peak, which amplifies libm and compiler rounding between machines, so numbers are only
comparable on one machine and build toolchain.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def save(path: str) -> int:
    import onepedal

    out = {}
    for name in sorted(onepedal.list_scenarios()):
        for ctrl in ("fcts", "fc"):
            r = onepedal.simulate(name, controller=ctrl, trace=False)
            out[f"{name}/{ctrl}"] = {"status": r.status, **{k: float(v) for k, v in r.metrics.items()}}
    Path(path).write_text(json.dumps(out, indent=1), encoding="utf-8")
    print(f"{len(out)} runs -> {path}")
    return 0


def compare(a_path: str, b_path: str, rel: float, abs_: float) -> int:
    a = json.loads(Path(a_path).read_text(encoding="utf-8"))
    b = json.loads(Path(b_path).read_text(encoding="utf-8"))
    bad = 0
    for run in sorted(set(a) | set(b)):
        if run not in a or run not in b:
            print(f"{run}: only in {'after' if run in b else 'before'}")
            bad += 1
            continue
        if a[run]["status"] != b[run]["status"]:
            print(f"{run}: status {a[run]['status']} -> {b[run]['status']}")
            bad += 1
        worst, where = 0.0, ""
        for m, va in a[run].items():
            if m == "status" or m not in b[run]:
                continue
            d = abs(b[run][m] - va)
            ratio = d / (rel * abs(va) + abs_)
            if ratio > worst:
                worst, where = ratio, f"{m}: {va!r} -> {b[run][m]!r}"
        flag = "FAIL" if worst > 1.0 else "ok"
        bad += worst > 1.0
        print(f"{flag:4s} {run:32s} worst {worst:.3g} of the tolerance{'  (' + where + ')' if where else ''}")
    print(f"{bad} run(s) outside rel {rel:g} + abs {abs_:g}")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("save")
    s.add_argument("out")
    c = sub.add_parser("compare")
    c.add_argument("before")
    c.add_argument("after")
    c.add_argument("--rel", type=float, default=1e-9)
    c.add_argument("--abs", type=float, default=1e-12)
    args = ap.parse_args(argv)
    return save(args.out) if args.cmd == "save" else compare(args.before, args.after, args.rel, args.abs)


if __name__ == "__main__":
    sys.exit(main())
