"""What a run records, as the C core lists it: trace columns, metrics and status codes.

The bottom of the results: :mod:`onepedal.simulate` (Result), :mod:`onepedal.batch` (BatchResult) and
:mod:`onepedal.store` (their files) all read these, and this module reads none of them.
"""
from __future__ import annotations

from . import _core

__all__ = ["TRACE_COLUMNS", "METRICS", "STATUS_NAMES", "INTEGER_METRICS", "TIME_METRICS", "MU_TOL", "PAST_TOL_S",
           "respects_friction"]

#: Trace columns (name, unit, description), in the C core's order.
TRACE_COLUMNS: list[tuple[str, str, str]] = [tuple(c) for c in _core.trace_columns()]
#: Metrics (name, unit, description), in the C core's order.
METRICS: list[tuple[str, str, str]] = [tuple(m) for m in _core.metric_list()]
#: Run status codes of the core.
STATUS_NAMES = {0: "ok", 1: "nonfinite", 2: "diverged", 3: "wheel_lift", 4: "bad_input", 5: "buffer"}
#: Metrics that count something (written as integers).
INTEGER_METRICS = frozenset(name for name, _, desc in METRICS if "an integer" in desc)
#: Metrics that are a number of ticks times dt [s] (written without float noise).
TIME_METRICS = frozenset(name for name, unit, _ in METRICS if unit == "s")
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
