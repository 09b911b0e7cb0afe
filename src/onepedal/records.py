"""What a run records, as the C core lists it: trace columns, metrics and status codes.

The bottom of the results: :mod:`onepedal.simulate` (Result), :mod:`onepedal.batch` (BatchResult) and
:mod:`onepedal.store` (their files) all read these, and this module reads none of them.
"""
from __future__ import annotations

from . import _core

__all__ = ["TRACE_COLUMNS", "METRICS", "STATUS_NAMES", "INTEGER_METRICS", "TIME_METRICS"]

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
