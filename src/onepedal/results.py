"""The records of runs: a :class:`Result` (one run) and a :class:`BatchResult` (N runs), and their loaders.

One module below the runs that make them (:mod:`onepedal.simulate`, :mod:`onepedal.batch`) and above the
files that keep them (:mod:`onepedal.store`): ``write`` hands a record to the store, and
:func:`load_result` / :func:`load_batch` build one back from what the store reads. The lists a record is
made of (trace columns, metrics, status names) are one floor lower still, in :mod:`onepedal.records`, where
the store reads them too. So simulate, batch and store import each other in no circle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .records import INTEGER_METRICS, METRICS, STATUS_NAMES, TEXT_COLUMNS, metrics_for_json, traces_equal
from .scenario import load_scenario
from .compile import compile_scenario
from .schema import Scenario
from .store import ResultError, batch_columns, read_batch_table, read_json, read_trace, write_batch, write_run

__all__ = ["Result", "BatchResult", "load_result", "load_batch"]


@dataclass(eq=False)
class Result:
    """Outcome of one simulation.

    Attributes
    ----------
    scenario : Scenario
        The validated scenario that was run (with ``controller.kind`` the registered controller
        given to :func:`simulate`, if one was).
    controller : str
        The registered controller (``"fcts"``, ``"fc"``, ...), or ``"python:<class>"`` for a Python one.
    status : str
        ``"ok"``, or why the run stopped (``"diverged"``, ``"nonfinite"``, ``"wheel_lift"``, ``"off_path"``: the
        curve asked an axle for more lateral force than its friction).
    t_end : float
        Time of the last tick reached [s].
    metrics : dict
        Metric name -> value (SI units, see ``onepedal.METRICS``; counts such as ``plant_steps`` are int).
    trace : dict
        Column name -> numpy array (empty when run with ``trace=False``).
    warnings : list of str
        What the scenario or the run did that a user would want to know (a usable
        friction above the road's, keys with no effect, a wheel past its peak slip).
    """

    scenario: Scenario
    controller: str
    status: str
    t_end: float
    metrics: dict[str, float]
    trace: dict[str, np.ndarray] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when the run reached ``sim.t_end``."""
        return self.status == "ok"

    def __eq__(self, other: object) -> bool:
        """Equal scenario keys, controller, status, t_end, metrics and warnings, and traces equal bit for bit
        (NaN where the other has NaN)."""
        if not isinstance(other, Result):
            return NotImplemented
        return (self.scenario == other.scenario and self.controller == other.controller and
                self.status == other.status and self.t_end == other.t_end and self.metrics == other.metrics and
                self.warnings == other.warnings and traces_equal(self.trace, other.trace))

    __hash__ = None

    def metrics_json(self) -> dict[str, Any]:
        """Flat metrics object as written to ``metrics.json``."""
        out: dict[str, Any] = {"scenario": self.scenario.name, "mode": self.scenario.mode,
                               "controller": self.controller, "status": self.status, "t_end": self.t_end}
        out.update(metrics_for_json(self.metrics))
        out["warnings"] = list(self.warnings)
        return out

    def to_pandas(self):
        """The trace as a pandas DataFrame (pandas must be installed)."""
        import pandas as pd  # optional: only for this

        return pd.DataFrame(self.trace)

    def write(self, out_dir: str | Path, fmt: str = "csv") -> dict[str, Path]:
        """Write the run into a directory that :func:`onepedal.load_result` reads back.

        Parameters
        ----------
        out_dir : str or Path
            Directory (created when missing). It gets ``scenario.toml`` (with any CSV profile
            copied into ``profiles/``), ``trace.csv`` or ``trace.parquet`` (when there is a
            trace) and, last, ``metrics.json``.
        fmt : {"csv", "parquet"}
            Trace format (Parquet needs pyarrow).

        Returns
        -------
        dict
            ``"scenario"``, ``"trace"`` and ``"metrics"`` -> the path written.
        """
        return write_run(self, out_dir, fmt)

    def __repr__(self) -> str:
        sc, m = self.scenario, self.metrics
        e_unit, i_unit = ("m/s", "m") if sc.mode == "speed" else ("m", "m*s")
        rows = len(next(iter(self.trace.values()))) if self.trace else 0
        head = (f"Result({sc.name!r}, controller={self.controller!r}, mode={sc.mode!r}, status={self.status!r}, "
                f"t_end={self.t_end:g} s, {rows} trace rows, {len(self.warnings)} warnings)")
        if sc.reference.kind == "pedal":
            # a battery figure only with the motor's battery model; torque-limit's is the hub's, lossless
            what = "consumption" if sc.actuator.kind == "motor" else "hub energy (no battery model)"
            body = f"{what} {m['consumption']:.4g} kWh/100km"
        else:
            body = (f"tracking_error_integral {m['tracking_error_integral']:.4g} {i_unit}, max_abs_error "
                    f"{m['max_abs_error']:.4g} {e_unit}")
        return f"{head}\n  {body}, peak_mu_front {m['peak_mu_front']:.4g}, torque_integral {m['torque_integral']:.4g} N*m*s"


def load_result(path: str | Path) -> Result:
    """Read a run directory back into a :class:`~onepedal.Result`.

    Parameters
    ----------
    path : str or Path
        Directory written by ``onepedal run`` or :meth:`onepedal.Result.write`.

    Returns
    -------
    Result
        The metrics, status, t_end and warnings of ``metrics.json``, the trace (empty for a
        metrics-only run) and the scenario of ``scenario.toml``, validated as when it ran.

    Raises
    ------
    ResultError
        A file is missing, damaged, or from a version with other metrics or trace columns;
        the message names the file and what is wrong.
    ScenarioError
        ``scenario.toml`` is not a valid scenario (it was edited).

    Examples
    --------
    >>> import onepedal, tempfile
    >>> r = onepedal.simulate("paper-speed", controller="fc", trace=False)
    >>> d = tempfile.mkdtemp()
    >>> _ = r.write(d)
    >>> onepedal.load_result(d).metrics == r.metrics
    True
    """
    d = Path(path)
    if not d.is_dir():
        raise ResultError(f"{d}: not a directory (a run directory written by `onepedal run` or Result.write)")
    data = read_json(d / "metrics.json")
    names = [m[0] for m in METRICS]
    head = ("scenario", "mode", "controller", "status", "t_end", "warnings")
    missing = [k for k in head + tuple(names) if k not in data]
    unknown = [k for k in data if k not in head and k not in names and k != "trace_file"]
    if missing or unknown:
        raise ResultError(f"{d / 'metrics.json'}: not this version's metrics"
                          + (f"; missing: {', '.join(missing)}" if missing else "")
                          + (f"; unknown: {', '.join(unknown)}" if unknown else ""))
    mj = d / "metrics.json"
    bad = [k for k in names + ["t_end"] if isinstance(data[k], bool) or not isinstance(data[k], (int, float))]
    if bad:
        raise ResultError(f"{mj}: not numbers: {', '.join(bad)}")
    bad = [k for k in INTEGER_METRICS if not (isinstance(data[k], int) or (math.isfinite(data[k]) and
                                                                           float(data[k]).is_integer()))]
    if bad or not math.isfinite(data["t_end"]):
        raise ResultError(f"{mj}: not a whole number: {', '.join(bad)}" if bad else f"{mj}: t_end is not finite")
    if data["status"] not in STATUS_NAMES.values():
        raise ResultError(f"{mj}: status {data['status']!r} is not one of {', '.join(STATUS_NAMES.values())}")
    if not isinstance(data["warnings"], list):
        raise ResultError(f"{mj}: warnings must be a list of sentences")
    sc_path = d / "scenario.toml"
    if not sc_path.is_file():
        raise ResultError(f"{sc_path}: no such file (run directories written before load_result existed have "
                          f"none; run the scenario again to write one)")
    sc = load_scenario(sc_path)
    compile_scenario(sc, trace=False)  # validated as when it ran: its CSV profiles are there and read
    t_end, dt = float(data["t_end"]), sc.controller.sample_time
    if not (0.0 <= t_end <= sc.sim.t_end + 0.5 * dt) or (data["status"] == "ok" and abs(t_end - sc.sim.t_end) > 0.5 * dt):
        raise ResultError(f"{mj}: t_end = {t_end:g} s does not fit the scenario (sim.t_end = {sc.sim.t_end:g} s, "
                          f"status {data['status']})")
    trace: dict[str, np.ndarray] = {}
    if "trace_file" in data:  # null: a metrics-only run
        fname = data["trace_file"]
        if fname not in (None, "trace.csv", "trace.parquet"):
            raise ResultError(f"{mj}: trace_file {fname!r} is not trace.csv, trace.parquet or null")
        if fname is not None and not (d / fname).is_file():
            raise ResultError(f"{d / fname}: no such file (metrics.json says the run wrote its trace there)")
    else:  # a metrics.json that does not say: whichever trace is there
        fname = next((f for f in ("trace.parquet", "trace.csv") if (d / f).is_file()), None)
    if fname is not None:
        trace = read_trace(d / fname)
        t = trace["t"]
        every = max(1, sc.sim.trace_every)
        if t.size == 0 or t[-1] > t_end + 1e-9 or t_end - t[-1] > every * dt * (1 + 1e-9):
            last = f"{t[-1]:g} s" if t.size else "no row"
            raise ResultError(f"{d / fname}: the trace ends at {last}, the run at t_end = {t_end:g} s "
                              f"(metrics.json)")
    metrics = {k: (int(data[k]) if k in INTEGER_METRICS else float(data[k])) for k in names}
    return Result(sc, str(data["controller"]), str(data["status"]), float(data["t_end"]), metrics, trace,
                  [str(w) for w in data["warnings"]])


@dataclass(eq=False)
class BatchResult:
    """Metrics of N runs.

    Attributes
    ----------
    metrics : dict
        Metric name -> array of N values (SI units, see ``onepedal.METRICS``).
    status : ndarray of str
        ``"ok"`` or why each run stopped.
    t_end : ndarray
        Time reached by each run [s].
    params : dict
        The varied parameters, key -> array of N values.
    traces : list of dict, optional
        Per run, column name -> array (only when run with ``trace=True``).
    warnings : list of str
        Counts of runs a user would want to know about (one line per flag that some run has),
        and warnings of the base scenario.
    scenario : ndarray of str, optional
        The scenario's name, per run.
    controller : ndarray of str, optional
        The controller, per run.
    flags : dict, optional
        Flag name -> boolean array, per run (``onepedal.checks.FLAGS``: what a single run would warn
        about); columns ``flag_<name>`` of the batch table.
    """

    metrics: dict[str, np.ndarray]
    status: np.ndarray
    t_end: np.ndarray
    params: dict[str, np.ndarray]
    traces: list | None = None
    warnings: list = field(default_factory=list)
    scenario: np.ndarray | None = None
    controller: np.ndarray | None = None
    flags: dict = field(default_factory=dict)

    @property
    def ok(self) -> np.ndarray:
        """Boolean mask of the runs that reached ``sim.t_end``."""
        return self.status == "ok"

    def __len__(self) -> int:
        return len(self.status)

    def __eq__(self, other: object) -> bool:
        """Every column equal (NaN where the other has NaN), the same warnings, and equal traces."""
        if not isinstance(other, BatchResult):
            return NotImplemented

        def same(a, b):
            return (a is None) == (b is None) and (a is None or np.array_equal(np.asarray(a), np.asarray(b)))

        def same_cols(a, b):
            return list(a) == list(b) and all(np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f")
                                              for k in a)

        traces_same = (self.traces is None) == (other.traces is None) and (
            self.traces is None or (len(self.traces) == len(other.traces) and
                                    all(traces_equal(x, y) for x, y in zip(self.traces, other.traces))))
        return (same_cols(self.metrics, other.metrics) and same(self.status, other.status) and
                np.array_equal(self.t_end, other.t_end) and same_cols(self.params, other.params) and
                self.warnings == other.warnings and same(self.scenario, other.scenario) and
                same(self.controller, other.controller) and same_cols(self.flags, other.flags) and traces_same)

    __hash__ = None

    def __repr__(self) -> str:
        n = len(self)
        names = sorted(set(self.scenario.tolist())) if self.scenario is not None else []
        ctls = sorted(set(self.controller.tolist())) if self.controller is not None else []
        st = ", ".join(f"{k} {int(np.sum(self.status == k))}" for k in sorted(set(self.status.tolist())))
        what = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
        return (f"BatchResult({n} runs of {what or '?'}, controller {'/'.join(ctls) or '?'}; status: {st or '-'}; "
                f"varied: {', '.join(self.params) or '-'}{'; traces kept' if self.traces is not None else ''})")

    def to_table(self):
        """Parameters and metrics as a pyarrow Table, one row per run (the columns of :meth:`write`)."""
        import pyarrow as pa  # optional: the parquet extra

        return pa.table(batch_columns(self))

    def to_pandas(self):
        """Parameters and metrics as a pandas DataFrame, one row per run (pandas must be installed)."""
        import pandas as pd  # optional: only for this

        return pd.DataFrame(batch_columns(self))

    def write(self, path, fmt: str | None = None):
        """Write one row per run (varied parameters, scenario, controller, status, t_end, metrics).

        The traces of a batch run with ``trace=True`` are not part of the table: write a run's trace
        with ``onepedal.simulate(...).write(dir)``. Parquet also keeps the batch's warnings.

        Parameters
        ----------
        path : str or Path
            A ``.csv`` file, or ``.parquet`` / ``.pq`` (needs pyarrow); :func:`onepedal.load_batch`
            reads either back.
        fmt : {"csv", "parquet"}, optional
            Overrides the suffix.

        Returns
        -------
        Path
            The file written.
        """
        return write_batch(self, path, fmt)


def load_batch(path: str | Path) -> BatchResult:
    """Read a batch table written by :meth:`onepedal.BatchResult.write` back into a BatchResult.

    Parameters
    ----------
    path : str or Path
        A CSV or a Parquet file (Parquet needs pyarrow); which one is read from the file itself,
        not its suffix. A CSV may come from another tool: a byte-order mark, trailing blank lines
        and empty cells (read as NaN in a column of floats) are accepted.

    Returns
    -------
    BatchResult
        Metrics, status, t_end, scenario and controller per run; ``params`` holds every other
        column (the varied keys). Parquet also keeps the batch's warnings; CSV has no place
        for them (``warnings`` is empty).

    Raises
    ------
    ResultError
        A missing or repeated column, a value that is not a number (or not a whole number in
        an integer column such as ``plant_steps`` or ``index``), an unknown status, a damaged
        file; the message names the file, the column and the line.
    """
    path = Path(path)
    if path.is_dir():
        raise ResultError(f"{path}: is a directory; a batch table is one .csv or .parquet file (a run directory "
                          f"loads with load_result)")
    if not path.is_file():
        raise ResultError(f"{path}: no such file")
    metric_names = [m[0] for m in METRICS]
    integer_cols = set(INTEGER_METRICS) | {"index"}

    def require(columns) -> None:
        dup = sorted({c for c in columns if list(columns).count(c) > 1})
        if dup:
            raise ResultError(f"{path}: the column {dup[0]!r} appears more than once")
        missing = [k for k in ("status", "t_end", *metric_names) if k not in columns]
        if missing:
            raise ResultError(f"{path}: not a batch table of this version; missing columns: {', '.join(missing)}")

    raw, warnings = read_batch_table(path, require)
    st = sorted(set(np.asarray(raw["status"], dtype=str).tolist()) - set(STATUS_NAMES.values()))
    if st:
        raise ResultError(f"{path}: status {st[0]!r} is not one of {', '.join(STATUS_NAMES.values())}")
    for k in integer_cols & set(raw):
        v = raw[k]
        whole = np.isfinite(v) & (v == np.round(v)) & (np.abs(v) < 2.0 ** 53)
        if not np.all(whole):
            i = int(np.argmin(whole))
            raise ResultError(f"{path}: column {k!r}, run {i}: {float(v[i])!r} is not a whole number")
    metrics = {k: (raw[k].astype(np.int64) if k in INTEGER_METRICS else np.asarray(raw[k], dtype=float))
               for k in metric_names}
    flag_cols = [k for k in raw if k.startswith("flag_")]
    for k in flag_cols:
        v = raw[k]
        ok = np.isfinite(v) & ((v == 0) | (v == 1))
        if not np.all(ok):
            i = int(np.argmin(ok))
            raise ResultError(f"{path}: column {k!r}, run {i}: {float(v[i])!r} is not a flag (0 or 1)")
    flags = {k[len("flag_"):]: raw[k] == 1 for k in flag_cols}
    params = {k: (v.astype(np.int64) if k == "index" else np.asarray(v, dtype=float))
              for k, v in raw.items() if k not in metric_names and k not in TEXT_COLUMNS and k != "t_end"
              and not k.startswith("flag_")}

    def text(k):  # a column the writer filled with "" (a BatchResult without it) reads back as None
        if k not in raw or (len(raw[k]) and not any(raw[k].tolist())):
            return None
        return np.asarray(raw[k], dtype=str)

    return BatchResult(metrics, text("status"), np.asarray(raw["t_end"], dtype=float), params, None, warnings,
                       scenario=text("scenario"), controller=text("controller"), flags=flags)
