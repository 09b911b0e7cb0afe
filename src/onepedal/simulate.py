"""Run scenarios through the C core and wrap the answer in a :class:`Result`."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from . import _core
from .scenario import Compiled, compile_scenario, load_scenario
from .schema import Scenario

__all__ = ["simulate", "Result", "load_result", "TRACE_COLUMNS", "METRICS", "STATUS_NAMES", "run_compiled", "metrics_for_json",
           "tick_time", "time_grid"]

# the run's records (columns, metrics, status codes) live below the results and their files
from .records import INTEGER_METRICS, METRICS, STATUS_NAMES, TIME_METRICS, TRACE_COLUMNS  # noqa: E402,F401


def _traces_equal(a: Mapping[str, np.ndarray], b: Mapping[str, np.ndarray]) -> bool:
    return list(a) == list(b) and all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)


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
        ``"ok"``, or why the run stopped (``"diverged"``, ``"nonfinite"``, ``"wheel_lift"``).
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
                self.warnings == other.warnings and _traces_equal(self.trace, other.trace))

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
        import pandas as pd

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
        from .store import write_run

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




def tick_time(k: int, dt: float) -> float:
    """k*dt without float noise (3090 * 0.01 is 30.900000000000002): rounded to 1e-9 of dt."""
    return round(k * dt, max(0, 9 - int(np.floor(np.log10(dt)))))


def tick_times(t: np.ndarray, dt: float) -> np.ndarray:
    """:func:`tick_time` of an array of times that are whole ticks (batch results)."""
    k = np.round(np.asarray(t, dtype=float) / dt)
    return np.array([tick_time(int(v), dt) for v in k], dtype=float)  # Python's round, as tick_time


def time_grid(v: Any) -> Any:
    """Durations that are tick counts times dt, on the 1e-9 s grid (3090 * 0.01 is 30.900000000000002).

    Idempotent, and the same operation in :func:`simulate`, batches and ``metrics.json``, so every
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


#: Compiled scenarios and their warnings, by the scenario's content: simulate() of the same scenario
#: again (a sweep, a benchmark, a notebook cell) skips compiling. Only scenarios that read no file
#: (CSV profiles can change on disk) are kept; the cached arrays are read-only.
_COMPILED: dict = {}
_COMPILED_MAX = 32


def _reads_files(sc: Any) -> bool:
    from .schema import PROFILE_MODELS

    for key in PROFILE_MODELS:
        table, name = key.split(".")
        if getattr(getattr(getattr(sc, table), name), "csv", None):
            return True
    return False


def _compiled(sc: Any, kind: str, trace: bool) -> tuple[Compiled, tuple]:
    """compile_scenario + scenario_warnings, cached by the scenario's content (see _COMPILED)."""
    from .checks import scenario_warnings

    if _reads_files(sc):
        return compile_scenario(sc, controller=kind, trace=trace), tuple(scenario_warnings(sc, kind))
    key = (sc.model_dump_json(), str(sc._base_dir), tuple(sc._overrides or ()), kind, bool(trace))
    hit = _COMPILED.get(key)
    if hit is None:
        c = compile_scenario(sc, controller=kind, trace=trace)
        for v in c.profiles.values():
            if isinstance(v, np.ndarray):
                v.setflags(write=False)
        c.x0.setflags(write=False)
        hit = (c, tuple(scenario_warnings(sc, kind)))
        if len(_COMPILED) >= _COMPILED_MAX:
            _COMPILED.pop(next(iter(_COMPILED)))
        _COMPILED[key] = hit
    return hit


def run_compiled(c: Compiled, py_controller: Any = None) -> dict:
    """Call the core on a compiled scenario (one bulk call; a Python controller is called every tick)."""
    return _core.run(c.vehicle, c.powertrain, c.loop, c.config, c.profiles, c.x0, py_controller)


def simulate(scenario: Any, *, controller: str | None = None, overrides: Mapping[str, Any] | None = None,
             trace: bool = True) -> Result:
    """Simulate one scenario in closed loop.

    Parameters
    ----------
    scenario : str, Path, Mapping or Scenario
        Built-in name (``onepedal.list_scenarios()``), TOML path or scenario object.
    controller : str or PythonController, optional
        A registered controller (``onepedal.CONTROLLERS``) that overrides ``controller.kind``, ``"mpc"`` (the
        MPC baseline of ``onepedal.mpc`` with its default tuning, on the Python protocol), or an
        object with ``reset()`` and ``step(inputs) -> dict`` (``onepedal.protocol``): a law written in
        Python, called every tick by the C loop (the slower path).
    overrides : Mapping[str, Any], optional
        Dotted keys, e.g. ``{"vehicle.mass": 1500, "tire.D": 0.8}``.
    trace : bool
        Keep the trace (``False``: metrics only, constant memory).

    Returns
    -------
    Result
        Metrics, trace and status.

    Examples
    --------
    >>> import onepedal
    >>> r = onepedal.simulate("paper-speed", controller="fc", trace=False)
    >>> r.ok
    True
    """
    from .checks import run_warnings

    py = None
    if controller is not None and not isinstance(controller, str):
        # a controller written in Python (onepedal.protocol): the core calls its step() every tick
        if not (callable(getattr(controller, "step", None)) and callable(getattr(controller, "reset", None))):
            raise TypeError("controller: a registered name (onepedal list) or an object with reset() and "
                            "step(inputs) -> dict (onepedal.protocol.PythonController)")
        py, controller = controller, None
    sc = load_scenario(scenario, overrides)
    named = None
    if controller == "mpc":  # the MPC baseline, on the Python protocol (onepedal.mpc: the slower path)
        from .mpc import MPC

        py, controller, named = MPC(sc), None, "mpc"
    kind = (controller if controller is not None else sc.controller.kind)
    # a Python law's friction limit reads the rows every model-based law shares (model, friction limit,
    # capacity): the PID's table has them all
    c, warn = _compiled(sc, "pid" if py is not None else kind, trace)
    raw = run_compiled(c, py)
    if py is not None:
        kind = named or f"python:{type(py).__name__}"
    metrics = {name: (int(v) if name in INTEGER_METRICS else float(time_grid(v)) if name in TIME_METRICS else float(v))
               for (name, _, _), v in zip(METRICS, raw["metrics"])}
    tr: dict[str, np.ndarray] = {}
    if trace and raw["n_trace_rows"] > 0:
        arr = raw["trace"][: raw["n_trace_rows"]]
        tr = {name: arr[:, i].copy() for i, (name, _, _) in enumerate(TRACE_COLUMNS)}
    status = STATUS_NAMES.get(int(raw["status"]), str(raw["status"]))
    if status == "bad_input":  # the Python edge validates everything the core checks: a bug, never a result
        raise RuntimeError(f"the core refused the compiled scenario {sc.name!r} (bad_input): please report this")
    if py is None and kind != sc.controller.kind:  # the scenario that ran: its controller.kind is the one given
        sc = sc.model_copy(deep=True)
        sc.controller.kind = kind
    return Result(sc, kind, status, tick_time(int(raw["k_end"]), c.config["dt_s"]), metrics, tr,
                  list(warn) + run_warnings(metrics, sc, kind))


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
    from .store import ResultError, _read_json, _read_trace

    d = Path(path)
    if not d.is_dir():
        raise ResultError(f"{d}: not a directory (a run directory written by `onepedal run` or Result.write)")
    from .scenario import compile_scenario
    from .records import STATUS_NAMES

    data = _read_json(d / "metrics.json")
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
        trace = _read_trace(d / fname)
        t = trace["t"]
        every = max(1, sc.sim.trace_every)
        if t.size == 0 or t[-1] > t_end + 1e-9 or t_end - t[-1] > every * dt * (1 + 1e-9):
            last = f"{t[-1]:g} s" if t.size else "no row"
            raise ResultError(f"{d / fname}: the trace ends at {last}, the run at t_end = {t_end:g} s "
                              f"(metrics.json)")
    metrics = {k: (int(data[k]) if k in INTEGER_METRICS else float(data[k])) for k in names}
    return Result(sc, str(data["controller"]), str(data["status"]), float(data["t_end"]), metrics, trace,
                  [str(w) for w in data["warnings"]])
