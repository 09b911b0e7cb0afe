"""Differential tests across the front ends: simulate, simulate_batch, simulate_many and the CLI.

Every front end must give, for the same scenario and the same values, the metrics that
``onepedal.simulate`` gives (the batch docstring promises "to the last bit"). The cases
are named (pytest ids ``<scenario>-<key>``), in the manner of openpilot's maneuver tests:

* every built-in scenario (``onepedal.list_scenarios()``) plus a few hand-made ones
  (the user's wet road with an ice patch given in unit "mu", a position reference, a
  speed reference in km/h with a position-tied percent grade and wind);
* each of a set of keys varied over two values in one batch: the batch's metrics equal
  the two single runs bit for bit, and the CLI's metrics.json for the same run equals
  simulate (floats exactly after the JSON round trip, ``plant_steps`` an integer, time
  metrics on their 1e-9 grid);
* several keys at once, traces on request, ``simulate_many``, one subprocess CLI run;
* invalid combinations: a batch raises ScenarioError exactly when a single run with one
  of its values does;
* ``batch._profile_keys``: every batch key outside that list leaves the compiled signals
  and run configuration unchanged (its docstring says this file checks the list).

Runs are shortened to ``sim.t_end = 20 s`` (the built-ins allow it: the cycles are held
past their end, friction-step crosses its patch at 12-16 s); ``paper-speed`` and
``paper-position`` also run at full length.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tomli_w

import onepedal
from onepedal import _core
from onepedal import ScenarioError
from onepedal.batch import BATCH_KEYS, _profile_keys
from onepedal.cli import main as cli_main
from onepedal.records import TIME_METRICS
from onepedal.scenario import ScenarioError as ScenarioError2
from onepedal.scenario import load_scenario
from onepedal.compile import compile_scenario

assert ScenarioError is ScenarioError2  # one exception class, two import paths

T_SHORT = 20.0

# --------------------------------------------------------------------------- scenarios

#: Hand-made scenarios (dicts) next to the built-ins.
CUSTOM = {
    # the user's case: wet road (tire D = 0.7), an ice patch of peak friction 0.15 at
    # x = 50-80 m, given in unit "mu" with the base unset (the tire's own D elsewhere)
    "ice-patch-mu": {
        "name": "ice-patch-mu", "mode": "speed", "tire": {"D": 0.7}, "controller": {"mu_usable": 0.6},
        "initial": {"v0": 12.0}, "sim": {"t_end": T_SHORT}, "reference": {"kind": "acceleration"},
        "road": {"friction": {"by": "position", "unit": "mu",
                              "segments": [{"start": 50.0, "end": 80.0, "value": 0.15}]}},
    },
    # a position reference (x_ref piecewise linear; the kind that ignores initial.x0)
    "position-ref": {
        "name": "position-ref", "mode": "position", "initial": {"v0": 8.0, "x0": 0.0}, "sim": {"t_end": T_SHORT},
        "reference": {"kind": "position", "position": {"segments": [
            {"start": 0.0, "end": 10.0, "from": 0.0, "to": 90.0},
            {"start": 10.0, "end": 20.0, "from": 90.0, "to": 250.0}]}},
        "road": {"grade": {"unit": "deg", "segments": [{"start": 5.0, "end": 9.0, "value": 4.0}]}},
    },
    # a speed reference in km/h, a grade in percent tied to position, a wind in km/h by time
    "speed-kmh-grade-by-position": {
        "name": "speed-kmh-grade-by-position", "mode": "speed", "tire": {"D": 0.9},
        "controller": {"mu_usable": 0.8}, "initial": {"v0": 10.0}, "sim": {"t_end": T_SHORT},
        "reference": {"kind": "speed", "speed": {"unit": "km/h", "base": 36.0, "segments": [
            {"start": 4.0, "end": 10.0, "from": 36.0, "to": 72.0}, {"start": 10.0, "end": T_SHORT, "value": 72.0}]}},
        "road": {"grade": {"by": "position", "unit": "percent",
                           "segments": [{"start": 60.0, "end": 160.0, "from": 0.0, "to": 8.0}]},
                 "friction": {"segments": [{"start": 12.0, "end": 15.0, "value": 0.6}]}},
        "wind": {"speed": {"unit": "km/h", "segments": [{"start": 6.0, "end": 12.0, "value": 40.0}]},
                 "aero_factor": {"by": "position", "segments": [{"start": 100.0, "end": 140.0, "value": 1.4}]}},
    },
}

BUILTINS = list(onepedal.list_scenarios())
ALL_SCENARIOS = BUILTINS + list(CUSTOM)


def test_every_builtin_is_covered():
    # the brief's 13 built-ins, the friction-estimation ones, the one-pedal ones, the braking one with every
    # axle, the three with the rear axle driven and the one with both, the four in curves; a new built-in is
    # picked up by list_scenarios() automatically
    assert len(BUILTINS) == 30, BUILTINS
    assert {"brake-wet-motor", "ice-step-drive", "ice-step-regen", "ice-to-dry", "wet-step", "paper-speed-sensors",
            "paper-position-sensors", "liftoff-ice", "hill-hold-pedal", "curve-brake-wet", "curve-exit-accel",
            "curve-lap", "curve-liftoff-ice"} <= set(BUILTINS)


def source(name):
    """What simulate/simulate_batch take for a scenario name of this file."""
    return CUSTOM.get(name, name)


def short(name, t_end=T_SHORT):
    """Overrides that shorten a run (every scenario of this file allows 20 s)."""
    return {"sim.t_end": t_end}


#: Keys varied in the batches, two values each (both valid for every scenario above).
KEYS = {
    "tire.D": [0.4, 0.9],
    "vehicle.mass": [1100.0, 1700.0],
    "initial.v0": [0.0, 15.0],
    "initial.x0": [-50.0, 1234.5],
    "road.grade_offset": [-3.0, 2.5],
    "controller.mu_usable": [0.3, 0.6],
    "controller.sample_time": [0.005, 0.02],
    "powertrain.omega_n": [12.0, 80.0],
}


def assert_metrics_equal(got: dict, want: dict, what: str):
    """Metric dicts equal bit for bit (the batch promises the last bit)."""
    assert set(got) == set(want), what
    diff = {k: (float(got[k]), float(want[k])) for k in want
            if not (float(got[k]) == float(want[k]) or (math.isnan(got[k]) and math.isnan(want[k])))}
    assert not diff, f"{what}: metrics differ (got, want): {diff}"


def batch_row(b, i):
    return {k: b.metrics[k][i] for k in b.metrics}


# --------------------------------------------------------------------------- batch == single

@pytest.mark.parametrize("key", list(KEYS))
@pytest.mark.parametrize("scenario", ALL_SCENARIOS)
def test_batch_equals_single_runs(scenario, key):
    vals = KEYS[key]
    ov = short(scenario)
    b = onepedal.simulate_batch(source(scenario), {key: vals}, overrides=ov)
    for i, v in enumerate(vals):
        r = onepedal.simulate(source(scenario), overrides={**ov, key: v}, trace=False)
        assert b.status[i] == r.status, (scenario, key, v)
        assert b.t_end[i] == pytest.approx(r.t_end, abs=1e-9), (scenario, key, v)
        assert_metrics_equal(batch_row(b, i), r.metrics, f"{scenario}, {key} = {v}")


@pytest.mark.parametrize("scenario,controller", [("paper-speed", "fcts"), ("paper-speed", "fc"),
                                                 ("paper-position", "fcts"), ("paper-position", "fc")])
def test_batch_equals_single_runs_full_length(scenario, controller):
    """The paper's 120 s maneuvers, unshortened, several keys at once."""
    params = {"tire.D": [0.3, 0.5, 1.0], "vehicle.mass": [1200.0, 1346.0, 1650.0],
              "initial.v0": [8.0, 10.0, 12.0], "controller.sample_time": [0.01, 0.02, 0.005]}
    b = onepedal.simulate_batch(scenario, params, controller=controller)
    for i in range(3):
        r = onepedal.simulate(scenario, controller=controller, trace=False,
                              overrides={k: v[i] for k, v in params.items()})
        assert b.status[i] == r.status
        assert_metrics_equal(batch_row(b, i), r.metrics, f"{scenario} [{controller}] run {i}")


MULTI = {
    "tire.D": [0.45, 0.7, 1.1, 0.6],
    "vehicle.mass": [1150.0, 1346.0, 1800.0, 1500.0],
    "initial.v0": [5.0, 10.0, 0.0, 18.0],
    "initial.x0": [0.0, 100.0, -20.0, 5.0],
    "road.grade_offset": [0.0, -2.0, 1.5, 3.0],
    "controller.mu_usable": [0.4, 0.5, 0.35, 0.55],
    "controller.sample_time": [0.01, 0.02, 0.005, 0.01],
    "powertrain.omega_n": [30.0, 15.0, 60.0, 45.0],
}


@pytest.mark.parametrize("controller", ["fcts", "fc", "pid"])
@pytest.mark.parametrize("scenario", ["paper-position", "ice-patch-mu", "position-ref", "cycle-us06",
                                      "speed-kmh-grade-by-position", "hill-start-hold"])
def test_batch_many_keys_at_once(scenario, controller):
    ov = short(scenario)
    b = onepedal.simulate_batch(source(scenario), MULTI, controller=controller, overrides=ov, workers=2, chunk=1)
    for i in range(4):
        r = onepedal.simulate(source(scenario), controller=controller, trace=False,
                              overrides={**ov, **{k: v[i] for k, v in MULTI.items()}})
        assert b.status[i] == r.status
        assert_metrics_equal(batch_row(b, i), r.metrics, f"{scenario} [{controller}] run {i}")


@pytest.mark.parametrize("scenario", ["paper-speed", "ice-patch-mu", "friction-step", "position-ref",
                                      "speed-kmh-grade-by-position"])
def test_batch_traces_equal_simulate_traces(scenario):
    params = {"tire.D": [0.6, 1.0], "controller.sample_time": [0.01, 0.02], "initial.x0": [0.0, 30.0]}
    ov = short(scenario)
    b = onepedal.simulate_batch(source(scenario), params, overrides=ov, trace=True)
    assert b.traces is not None and len(b.traces) == 2
    for i in range(2):
        r = onepedal.simulate(source(scenario), overrides={**ov, **{k: v[i] for k, v in params.items()}})
        assert_metrics_equal(batch_row(b, i), r.metrics, f"{scenario} run {i}")
        assert list(b.traces[i]) == list(r.trace)
        for col in r.trace:
            np.testing.assert_array_equal(b.traces[i][col], r.trace[col], err_msg=f"{scenario} run {i}: {col}")


def test_simulate_many_equals_simulate():
    scs = [load_scenario(source(n), short(n)) for n in ALL_SCENARIOS]
    for controller in ("fcts", "fc"):
        b = onepedal.simulate_many(scs, controller=controller, trace=True)
        for i, (name, sc) in enumerate(zip(ALL_SCENARIOS, scs)):
            r = onepedal.simulate(sc, controller=controller)
            assert b.status[i] == r.status, name
            assert_metrics_equal(batch_row(b, i), r.metrics, f"simulate_many {name} [{controller}]")
            for col in r.trace:
                np.testing.assert_array_equal(b.traces[i][col], r.trace[col], err_msg=f"{name}: {col}")


def test_ice_patch_in_mu_varied_over_tire_D():
    """The user's case: an ice patch in unit "mu" on a wet road, tire.D varied in a batch.

    The patch's peak friction is 0.15 whatever D is (mu_scale = 0.15 / D on it) and the
    road elsewhere is the tire's own D (mu_scale exactly 1, not 1/0.7); the batch
    compiles the road once per D and must equal the single runs."""
    sc = CUSTOM["ice-patch-mu"]
    Ds = [0.3, 0.5, 0.7, 0.9, 1.2]
    b = onepedal.simulate_batch(sc, {"tire.D": Ds}, trace=True)
    for i, D in enumerate(Ds):
        r = onepedal.simulate(sc, overrides={"tire.D": D})
        assert r.ok
        assert_metrics_equal(batch_row(b, i), r.metrics, f"ice patch, tire.D = {D}")
        for col in r.trace:
            np.testing.assert_array_equal(b.traces[i][col], r.trace[col], err_msg=f"tire.D = {D}: {col}")
        x, ms = r.trace["x"], r.trace["mu_scale"]
        on = (x >= 50.0) & (x < 80.0)
        assert on.any() and (~on).any()
        np.testing.assert_allclose(D * ms[on], 0.15, rtol=4e-16 * 4)   # 0.15 * (1/D) * D: a few ulps
        assert np.all(ms[~on] == 1.0)
        assert r.metrics["min_road_mu"] == pytest.approx(0.15, rel=1e-15)
        assert b.metrics["min_road_mu"][i] == r.metrics["min_road_mu"]


# --------------------------------------------------------------------------- invalid combinations

#: A road whose friction scale goes above 1 (2.0 between 2 and 5 s): D * 2 must stay <= 1.5.
HIGH_SCALE = {"name": "high-scale", "tire": {"D": 0.5}, "sim": {"t_end": 10.0},
              "road": {"friction": {"segments": [{"start": 2.0, "end": 5.0, "value": 2.0}]}}}

INVALID_CASES = {
    # tire.D times the road's friction scale 2.0 beyond 1.5
    "friction-scale-D-too-large": (HIGH_SCALE, "tire.D", [0.5, 0.76, 0.6]),
    "friction-scale-D-all-valid": (HIGH_SCALE, "tire.D", [0.5, 0.75, 0.6]),
    # the 11 deg grade of paper-speed plus the offset beyond 45 deg (and -45 deg on the flat: valid)
    "grade-plus-offset-beyond-45deg": ("paper-speed", "road.grade_offset", [0.0, 34.5, -45.0]),
    "grade-plus-offset-at-45deg": ("paper-speed", "road.grade_offset", [0.0, 34.0, -45.0]),
    # hill-start-hold's 10% grade (5.71 deg) plus 40 deg
    "percent-grade-plus-offset": ("hill-start-hold", "road.grade_offset", [1.0, 40.0]),
    # a sample time that does not divide sim.t_end, or exceeds it
    "sample-time-not-dividing-t_end": ("paper-speed", "controller.sample_time", [0.01, 0.007]),
    "sample-time-above-t_end": (dict(HIGH_SCALE, sim={"t_end": 0.5}), "controller.sample_time", [0.01, 1.0]),
}


def _single_raises(sc, key, v, overrides=None):
    try:
        onepedal.simulate(sc, overrides={**(overrides or {}), key: v}, trace=False)
    except ScenarioError:
        return True
    return False


@pytest.mark.parametrize("case", list(INVALID_CASES))
def test_batch_refuses_exactly_what_single_runs_refuse(case):
    sc, key, vals = INVALID_CASES[case]
    ov = {"sim.t_end": 10.0} if sc == "hill-start-hold" else {}
    bad = [v for v in vals if _single_raises(sc, key, v, ov)]
    if bad:
        with pytest.raises(ScenarioError):
            onepedal.simulate_batch(sc, {key: vals}, overrides=ov)
    else:
        b = onepedal.simulate_batch(sc, {key: vals}, overrides=ov)
        for i, v in enumerate(vals):
            r = onepedal.simulate(sc, overrides={**ov, key: v}, trace=False)
            assert_metrics_equal(batch_row(b, i), r.metrics, f"{case}: {key} = {v}")
    # the expectation of each case, so that the case list itself cannot rot
    expect_bad = not case.endswith(("all-valid", "at-45deg"))
    assert bool(bad) == expect_bad, (case, bad)


def test_batch_refuses_friction_csv_beyond_peak(tmp_path):
    """A friction scale from a CSV series (max 1.4): D = 1.1 gives 1.54 > 1.5, single and batch refuse."""
    csv = tmp_path / "mu.csv"
    csv.write_text("t_s,scale\n0,1.0\n4,1.4\n8,0.8\n")
    sc = {"name": "csv-friction", "tire": {"D": 0.8}, "sim": {"t_end": 10.0},
          "road": {"friction": {"csv": str(csv)}}}
    assert _single_raises(sc, "tire.D", 1.1) and not _single_raises(sc, "tire.D", 1.0)
    with pytest.raises(ScenarioError):
        onepedal.simulate_batch(sc, {"tire.D": [1.0, 1.1]})
    b = onepedal.simulate_batch(sc, {"tire.D": [0.9, 1.0]})
    for i, D in enumerate([0.9, 1.0]):
        assert_metrics_equal(batch_row(b, i), onepedal.simulate(sc, overrides={"tire.D": D}, trace=False).metrics,
                             f"csv friction, tire.D = {D}")


def test_batch_friction_bound_is_exactly_the_single_runs():
    """Regression: the batch allowed D * scale up to 1.5 * (1 + 1e-12) where a single run
    refuses anything above 1.5 (found by this file; fixed in fc97b27, "exact friction
    bound in batch"). With scale 2.0 and tire.D = nextafter(0.75, 1) the peak friction is
    1.5000000000000002: the single run raises ScenarioError, and so must the batch. Repro::

        sc = {"tire": {"D": 0.5}, "sim": {"t_end": 10.0},
              "road": {"friction": {"segments": [{"start": 2.0, "end": 5.0, "value": 2.0}]}}}
        D = float(np.nextafter(0.75, 1.0))
        onepedal.simulate(sc, overrides={"tire.D": D})        # ScenarioError
        onepedal.simulate_batch(sc, {"tire.D": [0.5, D]})     # ran before the fix
    """
    D = float(np.nextafter(0.75, 1.0))
    assert D * 2.0 > 1.5
    assert _single_raises(HIGH_SCALE, "tire.D", D)
    with pytest.raises(ScenarioError):
        onepedal.simulate_batch(HIGH_SCALE, {"tire.D": [0.5, D]})


# --------------------------------------------------------------------------- CLI

def _cli_metrics(tmp_path, scenario, sets, controller=None):
    """Run the CLI in-process; return metrics.json."""
    if scenario in CUSTOM:
        path = tmp_path / f"{scenario}.toml"
        path.write_text(tomli_w.dumps(CUSTOM[scenario]))
        arg = str(path)
    else:
        arg = scenario
    out = tmp_path / "out"
    argv = ["run", arg, "--out", str(out), "--no-trace", "-q"]
    for k, v in sets.items():
        argv += ["--set", f"{k}={v!r}"]
    if controller:
        argv += ["--controller", controller]
    rc = cli_main(argv)
    data = json.loads((out / "metrics.json").read_text())
    return rc, data


def assert_json_matches(data: dict, r, what: str):
    assert data["status"] == r.status, what
    assert data["controller"] == r.controller, what
    assert data["t_end"] == r.t_end, what
    assert data["warnings"] == r.warnings, what
    for name, want in r.metrics.items():
        got = data[name]
        if name == "plant_steps":
            # a count: written as a JSON integer
            assert isinstance(got, int) and got == int(want), (what, name, got, want)
        elif name in TIME_METRICS:
            # tick counts times dt, written on the 1e-9 grid (3090 * 0.01 = 30.900000000000002)
            assert got == round(want, 9) and abs(got - want) <= 1e-9, (what, name, got, want)
        else:
            # JSON writes repr(float): the round trip is exact; 1e-12 relative allowed by the brief
            assert isinstance(got, float), (what, name, got)
            assert got == pytest.approx(want, rel=1e-12, abs=0.0) or got == want, (what, name, got, want)


@pytest.mark.parametrize("key", list(KEYS))
@pytest.mark.parametrize("scenario", ALL_SCENARIOS)
def test_cli_metrics_json_equals_simulate(tmp_path, scenario, key):
    v = KEYS[key][1]
    sets = {**short(scenario), key: v}
    rc, data = _cli_metrics(tmp_path, scenario, sets)
    r = onepedal.simulate(source(scenario), overrides=sets, trace=False)
    assert rc == (0 if r.ok else 3)
    assert data["scenario"] == r.scenario.name
    assert_json_matches(data, r, f"{scenario} --set {key}={v}")


@pytest.mark.parametrize("controller", ["fcts", "fc", "pid"])
def test_cli_full_length_paper_runs(tmp_path, controller):
    for name in ("paper-speed", "paper-position"):
        rc, data = _cli_metrics(tmp_path, name, {"vehicle.mass": 1500.0}, controller=controller)
        r = onepedal.simulate(name, controller=controller, overrides={"vehicle.mass": 1500.0}, trace=False)
        assert rc == 0
        assert_json_matches(data, r, f"{name} [{controller}]")


def test_cli_subprocess_equals_simulate(tmp_path):
    """One run through the installed `onepedal` command (a fresh interpreter)."""
    exe = Path(sys.executable).with_name("onepedal")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "onepedal.cli"]
    out = tmp_path / "sub"
    proc = subprocess.run(cmd + ["run", "paper-speed", "--set", "tire.D=0.8", "--set", "controller.sample_time=0.02",
                                 "--out", str(out), "--no-trace", "-q"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""  # -q
    data = json.loads((out / "metrics.json").read_text())
    r = onepedal.simulate("paper-speed", overrides={"tire.D": 0.8, "controller.sample_time": 0.02}, trace=False)
    assert_json_matches(data, r, "subprocess paper-speed")
    assert not (out / "trace.csv").exists()  # --no-trace


# --------------------------------------------------------------------------- _profile_keys

def _other_value(key: str, cur: float) -> float:
    """A valid value of a batch key different from ``cur`` (inside the schema range)."""
    meta = BATCH_KEYS[key]
    lo, hi = meta.get("lo"), meta.get("hi")
    for cand in (cur * 1.1 + 0.01, cur * 0.9 - 0.01, cur + 1.0, cur - 1.0, cur * 1.1, cur * 0.9, 0.5 * (lo + hi) if lo is not None and hi is not None else cur):
        ok_lo = lo is None or (cand > lo if meta.get("lo_open") else cand >= lo)
        ok_hi = hi is None or (cand < hi if meta.get("hi_open") else cand <= hi)
        if ok_lo and ok_hi and cand != cur:
            return cand
    raise AssertionError(key)


def _leaf(sc, key):
    obj = sc
    for part in key.split("."):
        obj = getattr(obj, part.replace("-", "_"))
    return obj


def _same(a, b):
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    return a == b


@pytest.mark.parametrize("scenario", ALL_SCENARIOS)
def test_profile_keys_list_every_key_the_signals_depend_on(scenario):
    """A batch compiles once per distinct value of ``_profile_keys``; every other batch key
    must leave the compiled signals (knots) and the run configuration as they are, or the
    batch would run the base scenario's signals with that key changed."""
    base_sc = load_scenario(source(scenario), short(scenario))
    base = compile_scenario(base_sc, trace=False)
    listed = set(_profile_keys(base_sc))
    tested = 0
    for key in BATCH_KEYS:
        v = _other_value(key, float(_leaf(base_sc, key)))
        if key == "controller.sample_time":
            v = 0.02  # must divide sim.t_end
        try:
            sc = load_scenario(source(scenario), {**short(scenario), key: v})
            c = compile_scenario(sc, trace=False)
        except ScenarioError:
            continue  # an invalid combination (checked above)
        tested += 1
        # passed per run by the batch (_core.batch_run_columns): the grade offset, the reference's
        # integration constants (compile.reference_constants, the same rule for single runs and
        # batches) and the metrics' usable friction (mu_usable, mu_margin_road)
        unread = set(_core.batch_run_columns())
        assert unread == {"grade_offset_rad", "ref_v0_mps", "ref_x0_m", "mu_usable", "mu_margin_road"}
        changed = [k for k in set(base.profiles) | set(c.profiles)
                   if k not in unread and not _same(base.profiles.get(k), c.profiles.get(k))]
        changed += [f"config.{k}" for k in set(base.config) | set(c.config)
                    if k not in unread and base.config.get(k) != c.config.get(k)]
        if changed:
            assert key in listed, f"{scenario}: {key} changes {changed} but is not in _profile_keys {sorted(listed)}"
    assert tested > 25


@pytest.mark.parametrize("scenario, controller", [("brake-wet-motor", "pid"), ("paper-speed", "fc"),
                                                  ("paper-position", "smc"), ("brake-wet-motor", "pid-tc")])
def test_the_friction_limit_through_batch_and_cli(tmp_path, scenario, controller):
    """controller.friction_limit = "capacity": a batch over the usable friction gives the single runs bit for bit
    (a choice key is the batch's, not a varied one), and the CLI's metrics.json the same numbers."""
    o = {"controller.friction_limit": "capacity"}
    vals = [0.3, 0.45]
    b = onepedal.simulate_batch(scenario, {"controller.mu_usable": vals}, controller=controller, overrides=o)
    for i, v in enumerate(vals):
        r = onepedal.simulate(scenario, controller=controller, overrides={**o, "controller.mu_usable": v}, trace=False)
        assert b.status[i] == r.status
        assert_metrics_equal(batch_row(b, i), r.metrics, f"{scenario} [{controller}+limit] mu_usable {v}")
    rc, data = _cli_metrics(tmp_path, scenario, o, controller=controller)
    r = onepedal.simulate(scenario, controller=controller, overrides=o, trace=False)
    assert rc == 0
    assert_json_matches(data, r, f"CLI {scenario} [{controller}+limit]")
