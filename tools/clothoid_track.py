"""Write the clothoid oval test track's curvature against position (src/onepedal/data/tracks/clothoid-oval.csv).

The construction (docs/scenarios.md, the lap): a stadium of two straights of ``STRAIGHT_M`` and two half turns,
each a clothoid entry of ``CLOTHOID_M`` (curvature linear from 0 to 1/R), an arc of radius ``R_M`` and the mirror
clothoid exit. A half turn's heading change is kappa_max (CLOTHOID_M + ARC_M) = pi, so ARC_M = pi R - CLOTHOID_M;
the two halves are the same shape turned by pi, so the track closes. The lap starts at the start of a straight and
ends at the start of the same straight; past it the curvature stays 0 (the car runs on straight).
Run: python tools/clothoid_track.py
"""
from __future__ import annotations

import math
from pathlib import Path

STRAIGHT_M = 200.0   # each straight
CLOTHOID_M = 50.0    # each clothoid (entry and exit of both turns)
R_M = 60.0           # the arcs' radius


def knots() -> list[tuple[float, float]]:
    arc = math.pi * R_M - CLOTHOID_M
    k = 1.0 / R_M
    pts, s = [(0.0, 0.0)], 0.0
    for _ in range(2):
        s += STRAIGHT_M
        pts.append((s, 0.0))
        s += CLOTHOID_M
        pts.append((s, k))
        s += arc
        pts.append((s, k))
        s += CLOTHOID_M
        pts.append((s, 0.0))
    return pts


def main() -> None:
    out = Path(__file__).resolve().parents[1] / "src" / "onepedal" / "data" / "tracks" / "clothoid-oval.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    lines = ["x_m,kappa_1pm"] + [f"{s:.9f},{k:.12f}" for s, k in knots()]
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}: lap {knots()[-1][0]:.3f} m")


if __name__ == "__main__":
    main()
