"""What a run records, as the C core lists it: trace columns, metrics, status codes, and how they are written.

The bottom of the results: :mod:`onepedal.store` (their files), :mod:`onepedal.results` (the Result and
BatchResult records), :mod:`onepedal.simulate` and :mod:`onepedal.batch` (the runs) all read these lists and
number conventions, and this module reads none of them (only the compiled core). The result classes are not
here but one floor up, in :mod:`onepedal.results`: their ``write`` and their loaders hand over to the store,
which needs these lists, so the lists stand below the store and the classes above it.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from . import _core

__all__ = ["TRACE_COLUMNS", "METRICS", "STATUS_NAMES", "INTEGER_METRICS", "TIME_METRICS", "TEXT_COLUMNS", "MU_TOL",
           "PAST_TOL_S", "respects_friction", "tick_time", "tick_times", "time_grid", "metrics_for_json",
           "traces_equal"]

#: Trace columns (name, unit, description), in the C core's order.
TRACE_COLUMNS: list[tuple[str, str, str]] = [tuple(c) for c in _core.trace_columns()]
#: Metrics (name, unit, description), in the C core's order.
METRICS: list[tuple[str, str, str]] = [tuple(m) for m in _core.metric_list()]
#: Run status codes of the core.
STATUS_NAMES = {0: "ok", 1: "nonfinite", 2: "diverged", 3: "wheel_lift", 4: "bad_input", 5: "buffer", 6: "off_path"}
#: Metrics that count something (written as integers).
INTEGER_METRICS = frozenset(name for name, _, desc in METRICS if "an integer" in desc)
#: Metrics that are a number of ticks times dt [s] (written without float noise).
TIME_METRICS = frozenset(name for name, unit, _ in METRICS if unit == "s")
#: Columns of a batch table that hold text, not numbers.
TEXT_COLUMNS = ("scenario", "controller", "status")
#: The one friction tolerance (relative) of "respects the friction", the C core's OP_MU_TOL: the metrics
#: time_above_mu_usable and time_mu_above_usable count |mu_f| above (1 + MU_TOL) times the usable friction,
#: and the league, the report and the sweep report decide with them. Derived from what a bound on the command
#: lets through with ideal sensing (the powertrain's lag, the brakes' lag and the wheel's inertia between the
#: command and the tire: FCTS at most 0.24 % above its bound on the built-ins at 1-20 ms), with a factor above 4
#: (docs/model.md, one friction tolerance).
MU_TOL: float = float(_core.MU_TOL)
#: Time a run may spend beyond the usable region and still respect the friction [s]: an unforeseen friction drop
#: puts any law's tire at the road's new peak (above its usable share, or past the peak slip) until the slip
#: shows it; 0.3 s is the sensing goal of the wheel back below its peak after an ice step (docs/model.md).
PAST_TOL_S = 0.3


def respects_friction(metrics: dict) -> bool:
    """Whether a run respected the friction, the one definition of the league, the report and the sweep report.

    Parameters
    ----------
    metrics : dict
        The run's metrics (``Result.metrics``).

    Returns
    -------
    bool
        At most PAST_TOL_S beyond the usable region (metric ``time_above_mu_usable``: abs(mu_f) above
        (1 + MU_TOL) times the usable friction, or the tire past its peak slip).
    """
    return bool(metrics["time_above_mu_usable"] <= PAST_TOL_S + 1e-9)


def tick_time(k: int, dt: float) -> float:
    """k*dt without float noise (3090 * 0.01 is 30.900000000000002): rounded to 1e-9 of dt."""
    return round(k * dt, max(0, 9 - int(np.floor(np.log10(dt)))))


def tick_times(t: np.ndarray, dt: float) -> np.ndarray:
    """:func:`tick_time` of an array of times that are whole ticks (batch results)."""
    k = np.round(np.asarray(t, dtype=float) / dt)
    return np.array([tick_time(int(v), dt) for v in k], dtype=float)  # Python's round, as tick_time


def time_grid(v: Any) -> Any:
    """Durations that are tick counts times dt, on the 1e-9 s grid (3090 * 0.01 is 30.900000000000002).

    Idempotent, and the same operation in :func:`onepedal.simulate`, batches and ``metrics.json``, so every
    front end and a file read back give the same double.
    """
    return np.round(np.asarray(v, dtype=float), 9)


def metrics_for_json(metrics: dict[str, float]) -> dict[str, Any]:
    """Metrics as JSON values: counts as integers, tick times on their grid (:func:`time_grid`)."""
    out: dict[str, Any] = {}
    for k, v in metrics.items():
        v = float(v)
        if k in INTEGER_METRICS and v.is_integer():
            out[k] = int(v)
        elif k in TIME_METRICS:
            out[k] = float(time_grid(v))
        else:
            out[k] = v
    return out


def traces_equal(a: Mapping[str, np.ndarray], b: Mapping[str, np.ndarray]) -> bool:
    """Whether two traces have the same columns, in order, equal bit for bit (NaN where the other has NaN)."""
    return list(a) == list(b) and all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)
