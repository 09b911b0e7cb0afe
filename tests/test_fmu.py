"""FMI 2.0 and 3.0 FMUs (onepedal.fmu, core/fmu): FMPy is the client, as it is for FMU users.

Named checks:
- every FMU, FMI 2 and 3, passes ``fmpy.validation.validate_fmu``;
- the closed-loop FMU under ``fmpy.simulate_fmu`` gives `onepedal run`'s metrics and trace (1e-6);
- the plant and controller FMUs, connected by a master on FMPy's slave classes, give the native loop;
- FMI 2 == FMI 3; a parameter set through FMPy == the same override in `onepedal run`;
- start values == the values the core gets (and the schema's defaults for a default scenario);
- bad parameters give an FMI error and a log message naming the key and its range, never a crash;
- the source-only FMU compiles with ``fmpy compile`` and gives the same numbers.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

import onepedal
from onepedal import fmu as F
from onepedal import stages as stg
from onepedal.cli import main
from onepedal.scenario import load_scenario
from onepedal.compile import compile_scenario

KINDS = ("closed-loop", "plant", "controller")
REL = 1e-6


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """FMUs of the paper's maneuvers, built into a fresh cache (the compile a clean machine does)."""
    d = tmp_path_factory.mktemp("fmu")
    old = os.environ.get("ONEPEDAL_CACHE")
    os.environ["ONEPEDAL_CACHE"] = str(d / "cache")
    try:
        for sc in ("paper-speed", "paper-position"):
            for fmi in (2, 3):
                for kind in KINDS:
                    F.export_fmu(kind, d / f"{sc}_{kind}_{fmi}.fmu", scenario=sc, fmi=fmi)
        yield d
    finally:
        if old is None:
            os.environ.pop("ONEPEDAL_CACHE", None)
        else:
            os.environ["ONEPEDAL_CACHE"] = old


def close(a: float, b: float, rel: float = REL) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= rel * max(abs(a), abs(b), 1e-300) or a == b


def assert_metrics_equal(got: dict, want: dict, label: str) -> None:
    bad = [f"{k}: {got[k]!r} vs {v!r}" for k, v in want.items() if not close(float(got[k]), float(v))]
    assert not bad, f"{label}: " + "; ".join(bad[:8])


def fmu_metrics(res) -> dict:
    last = res[-1]
    return {n[len("metrics."):]: float(last[n]) for n in res.dtype.names if n.startswith("metrics.")}


# ---------------------------------------------------------------------------- structure

@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("kind", KINDS)
def test_validate_fmu_finds_no_problem(fmu_dir, kind, fmi):
    for sc in ("paper-speed", "paper-position"):
        path = fmu_dir / f"{sc}_{kind}_{fmi}.fmu"
        assert validate_fmu(str(path)) == [], path.name


@pytest.mark.parametrize("fmi", [2, 3])
def test_fmu_carries_sources_and_build_description(fmu_dir, fmi):
    with zipfile.ZipFile(fmu_dir / f"paper-speed_closed-loop_{fmi}.fmu") as zf:
        names = set(zf.namelist())
    assert "sources/buildDescription.xml" in names
    assert {"sources/src/sim.c", "sources/op_fmu_lifecycle.c", "sources/fmi2.c", "sources/fmi3.c",
            "sources/onepedal/op_sim.h", "resources/onepedal.txt"} <= names
    assert {f"sources/{n}" for n in F._FMU_FILES} <= names
    # the FMI headers are the standard's, as FMPy ships them (byte for byte)
    hdr = Path(fmpy.__file__).parent / "c-code"
    with zipfile.ZipFile(fmu_dir / f"paper-speed_closed-loop_{fmi}.fmu") as zf:
        for h in ("fmi2Functions.h", "fmi3Functions.h", "fmi3FunctionTypes.h"):
            assert zf.read(f"sources/{h}") == (hdr / h).read_bytes()
    plat = fmpy.platform if fmi == 2 else fmpy.platform_tuple
    assert any(n.startswith(f"binaries/{plat}/") for n in names)
    md = fmpy.read_model_description(str(fmu_dir / f"paper-speed_closed-loop_{fmi}.fmu"))
    files = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
    assert "src/sim.c" in files and "op_fmu_lifecycle.c" in files


def test_every_file_of_the_fmu_layer_is_built():
    """A C file or header added to core/fmu/ goes into every FMU (onepedal.fmu's list), and the C build
    compiles each one that needs no FMI header with its formats checked (OP_FMU_SOURCES)."""
    root = Path(__file__).resolve().parents[1]
    on_disk = {p.name for p in (root / "core" / "fmu").iterdir() if p.suffix in (".c", ".h")}
    assert set(F._FMU_FILES) == on_disk
    cmake = (root / "CMakeLists.txt").read_text(encoding="utf-8")
    for n in F._FMU_FILES:
        if n.endswith(".c") and not n.startswith("fmi"):
            assert f"${{OP_FMU_DIR}}/{n}" in cmake, n


def test_variables_come_from_the_core_tables(fmu_dir):
    md = fmpy.read_model_description(str(fmu_dir / "paper-speed_closed-loop_3.fmu"))
    outs = [v.name for v in md.modelVariables if v.causality == "output"]
    cols = [c for c, *_ in onepedal.TRACE_COLUMNS]
    assert outs[: len(cols) - 1] == [c for c in cols if c != "t"]
    assert [o for o in outs if o.startswith("metrics.")] == [f"metrics.{m}" for m, *_ in onepedal.METRICS]
    md = fmpy.read_model_description(str(fmu_dir / "paper-speed_controller_2.fmu"))
    ins = [v.name for v in md.modelVariables if v.causality == "input"]
    assert [n for n, *_ in F.variables("controller")["inputs"]] == ins


# ---------------------------------------------------------------------------- parameters

def _eval_targets(params, targets, values):
    out = []
    for dest, role, name, rnd, scale, fs in targets:
        v = scale
        for pi, pw in fs:
            v *= values[pi] ** pw
        out.append((dest, role, name, math.floor(v + 0.5) if rnd else v))
    return out


@pytest.mark.parametrize("scenario,controller", [("paper-speed", None), ("paper-position", "fc"),
                                                 ("paper-speed-sensors", None), ("liftoff-ice", None),
                                                 ("wind-gusts", "pid-tc"), ("ice-step-drive", "smc")])
def test_start_values_are_what_the_core_gets(scenario, controller):
    """Every parameter's start value, through the FMU's targets, gives the compiled scenario's C structs."""
    sc = load_scenario(scenario)
    c = compile_scenario(sc, controller=controller, trace=False)
    params, targets = F._plan(sc, "closed-loop", c)
    vals = _eval_targets(params, targets, [p.start for p in params])
    roles = list(stg.ROLES)
    n_checked = 0
    for dest, role, name, v in vals:
        if dest == 0:
            want = c.vehicle[name]
        elif dest == 1:
            want = c.powertrain[name]
        elif dest == 2:
            want = c.loop[roles[role]][name]
        elif dest == 3:
            want = c.config[name] if name != "trace_every" else 0
        elif dest == 4:
            want = c.x0[int(name)]
        elif dest == 5:
            want = c.profiles["ref_x0_m"]
        elif dest == 6:
            want = c.profiles["ref_v0_mps"]
        elif dest == 7:
            want = c.profiles["grade_offset_rad"]
        else:
            continue
        assert v == pytest.approx(float(want), rel=1e-15, abs=1e-300), (dest, roles[role], name)
        n_checked += 1
    assert n_checked == len(c.vehicle) + len(c.powertrain) + sum(len(d) - 1 for d in c.loop.values()) \
        + len(c.config) + len(c.x0) + 3
    for p in params:  # and each start is the scenario's own value of the key
        v = stg.resolve_key(sc, p.key)
        if isinstance(v, str) or isinstance(v, bool):
            continue
        assert p.start == float(v), p.key


def test_default_scenario_start_values_are_the_schema_defaults(tmp_path):
    """An FMU of a scenario that sets nothing starts every parameter at the schema's default (its source)."""
    from onepedal.schema import param_meta

    path = F.export_fmu("closed-loop", tmp_path / "default.fmu", scenario={"name": "default"}, fmi=3)
    md = fmpy.read_model_description(str(path))
    starts = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
    n = n_choice = 0
    for key, start in starts.items():
        model, name = F._model_and_name(key)
        field = model.model_fields[name]
        default = field.default
        if isinstance(default, str):
            n_choice += 1  # a choice: its index, checked below
            continue
        if isinstance(default, bool):
            default = int(default)
        assert float(start) == float(default), key
        assert param_meta(model, name).get("source") or field.json_schema_extra, key
        n += 1
    assert n + n_choice == len(starts) and n > 30
    assert starts["mode"] == "0"  # 'speed', the first choice


def test_parameters_have_units_ranges_and_tunable_gains():
    params = {p.key: p for p in F.parameters("controller", "paper-speed")}
    m = params["vehicle.mass"]
    assert (m.unit, m.lo, m.lo_open, m.tunable) == ("kg", 0.0, True, False)
    assert params["controller.fcts.r"].tunable and not params["controller.sample_time"].tunable
    assert not params["controller.mu_usable"].tunable  # the metrics read it too (time_above_mu_usable)
    assert params["controller.sample_time"].locked  # the knots are on its tick grid
    assert params["fmu.reference"].is_int and not params["fmu.reference"].tunable


# ---------------------------------------------------------------------------- numbers

@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("scenario", ["paper-speed", "paper-position"])
def test_closed_loop_fmu_reproduces_run(fmu_dir, scenario, fmi):
    res = fmpy.simulate_fmu(str(fmu_dir / f"{scenario}_closed-loop_{fmi}.fmu"), output_interval=0.01)
    r = onepedal.simulate(scenario)
    assert_metrics_equal(fmu_metrics(res), r.metrics, f"{scenario} FMI {fmi}")
    assert len(res) == len(r.trace["t"])
    np.testing.assert_allclose(res["time"], r.trace["t"], rtol=0, atol=1e-9)
    for col in ("x", "v", "x_ref", "v_ref", "torque", "mu_f", "slip_f", "Fx_max", "saturated", "Fz_f"):
        np.testing.assert_allclose(res[col], r.trace[col], rtol=REL, atol=1e-12, err_msg=col)


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("scenario", ["paper-speed", "paper-position"])
def test_plant_and_controller_fmus_reproduce_the_native_loop(fmu_dir, scenario, fmi):
    out = F.cosimulate(fmu_dir / f"{scenario}_plant_{fmi}.fmu", fmu_dir / f"{scenario}_controller_{fmi}.fmu")
    r = onepedal.simulate(scenario)
    n = len(r.trace["t"]) - 1
    checked = 0
    for col, arr in out.items():
        name = col.removeprefix("controller.")
        if name not in r.trace or col == "t":
            continue
        want = np.asarray(r.trace[name], float)
        got = np.asarray(arr, float)
        want = want[: len(got)]  # the controller's outputs: the command over each of the n ticks
        assert len(got) in (n, n + 1)
        np.testing.assert_allclose(got, want, rtol=REL, atol=1e-12, equal_nan=True, err_msg=col)
        checked += 1
    assert checked >= 40  # every plant output and controller output with a trace column


def test_fmi2_equals_fmi3_off_the_paper_path(tmp_path):
    """A one-pedal lift-off on ice (pedal driver, motor, friction brakes): FMI 2, FMI 3 and run agree."""
    res = {}
    for fmi in (2, 3):
        p = F.export_fmu("closed-loop", tmp_path / f"lift{fmi}.fmu", scenario="liftoff-ice", fmi=fmi)
        res[fmi] = fmpy.simulate_fmu(str(p), output_interval=0.01)
    for name in res[2].dtype.names:
        np.testing.assert_array_equal(res[2][name], res[3][name], err_msg=name)
    r = onepedal.simulate("liftoff-ice")
    assert_metrics_equal(fmu_metrics(res[3]), r.metrics, "liftoff-ice")
    assert r.metrics["brake_energy"] > 0  # the path with brakes was exercised


def test_a_users_scenario_with_position_signals(tmp_path):
    """A scenario written from docs/scenarios.md: a hill placed against position and a gust, FMU == run."""
    toml = tmp_path / "hill.toml"
    toml.write_text("""
name = "hill-by-position"
mode = "speed"
[sim]
t_end = 40.0
[reference]
kind = "speed"
[reference.speed]
unit = "km/h"
segments = [{start = 0.0, end = 10.0, from = 0.0, to = 60.0}, {start = 10.0, end = 40.0, value = 60.0}]
[road.grade]
by = "position"
unit = "percent"
segments = [{start = 200.0, end = 400.0, value = 6.0}]
[wind.speed]
segments = [{start = 20.0, end = 25.0, value = 8.0}]
""")
    p = F.export_fmu("closed-loop", tmp_path / "hill.fmu", scenario=str(toml), fmi=3)
    res = fmpy.simulate_fmu(str(p), output_interval=0.01)
    r = onepedal.simulate(str(toml))
    assert_metrics_equal(fmu_metrics(res), r.metrics, "hill")
    np.testing.assert_allclose(res["grade"], r.trace["grade"], rtol=0, atol=0)
    assert np.max(res["grade"]) == pytest.approx(math.atan(0.06), abs=1e-7)  # the hill was driven over
    assert np.max(res["wind"]) == 8.0


@pytest.mark.parametrize("fmi", [2, 3])
def test_parameters_set_through_fmpy_equal_the_override(fmu_dir, fmi):
    path = str(fmu_dir / f"paper-speed_closed-loop_{fmi}.fmu")
    sets = {"vehicle.mass": 1500.0, "tire.D": 0.8}
    res = fmpy.simulate_fmu(path, start_values=sets, output=["v"] + [f"metrics.{m}" for m, *_ in onepedal.METRICS])
    want = onepedal.simulate("paper-speed", overrides=sets).metrics
    assert_metrics_equal(fmu_metrics(res), want, "mass+D")
    base = onepedal.simulate("paper-speed").metrics
    assert abs(want["traction_energy"] / base["traction_energy"] - 1) > 0.02  # the change had an effect


def test_tunable_gain_changes_mid_run_and_fixed_parameter_is_refused(tmp_path):
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    path = F.export_fmu("closed-loop", tmp_path / "fc.fmu", scenario="paper-speed", controller="fc", fmi=2)
    md = fmpy.read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    d = fmpy.extract(str(path))
    f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    for k in range(100):
        f.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
    K0 = f.getReal([vr["controller.fc.K"]])[0]
    g0 = f.getReal([vr["gain"]])[0]
    f.setReal([vr["controller.fc.K"]], [2.0])  # tunable: the next tick takes it
    with pytest.raises(FMICallException):
        f.setReal([vr["vehicle.mass"]], [1500.0])  # fixed: refused in step mode
    with pytest.raises(FMICallException):
        f.doStep(currentCommunicationPoint=1.0, communicationStepSize=0.015)  # not a whole number of ticks
    f.doStep(currentCommunicationPoint=1.0, communicationStepSize=0.01)
    g = f.getReal([vr["gain"]])[0]
    f.terminate()
    f.freeInstance()
    assert g0 > 0 and K0 != 2.0
    assert g == pytest.approx(g0 * 2.0 / K0, rel=1e-12)  # m K with the new K


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("sets,needle", [({"vehicle.mass": -1.0}, "vehicle.mass: -1 is outside the allowed range (0"),
                                         ({"vehicle.mass": float("nan")}, "vehicle.mass: nan is outside"),
                                         ({"tire.D": 2.0}, "tire.D: 2 is outside the allowed range"),
                                         ({"controller.sample_time": 0.02}, "controller.sample_time: cannot change"),
                                         ({"sim.substeps": 0}, "sim.substeps: 0 is outside")])
def test_bad_parameters_give_an_fmi_error_and_a_message(fmu_dir, fmi, sets, needle):
    msgs: list = []

    def log(*args):
        msgs.append(args[-1].decode() if isinstance(args[-1], bytes) else str(args[-1]))

    with pytest.raises(Exception) as ei:
        fmpy.simulate_fmu(str(fmu_dir / f"paper-speed_closed-loop_{fmi}.fmu"), start_values=sets, logger=log)
    assert "status 3" in str(ei.value) or "error" in str(ei.value).lower()
    assert any(needle in m for m in msgs), msgs


def test_plant_fmu_integrates_any_communication_step(fmu_dir):
    """A constant torque held: the plant's end state converges as the step shrinks, and any step is taken."""
    from fmpy.fmi2 import FMU2Slave

    path = fmu_dir / "paper-speed_plant_2.fmu"
    md = fmpy.read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}

    def run(h: float) -> float:
        d = fmpy.extract(str(path))
        f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="p")
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.setReal([vr["vehicle.mass"]], [1600.0])
        f.exitInitializationMode()
        t, n = 0.0, int(round(4.0 / h))
        for _ in range(n):
            f.setReal([vr["torque_request"]], [400.0])
            f.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            t += h
        v = f.getReal([vr["v"]])[0]
        f.terminate()
        f.freeInstance()
        return v

    v = {h: run(h) for h in (0.04, 0.01, 0.0025)}
    assert v[0.0025] > 1.0  # it drove
    # the powertrain lag and tire integrate inside the step: the steps agree to the integrator's tolerance
    assert abs(v[0.04] - v[0.0025]) < 2e-3 * v[0.0025]
    assert abs(v[0.01] - v[0.0025]) < 5e-4 * v[0.0025]


def test_plant_fmu_road_from_inputs_equals_the_scenario_road(tmp_path):
    """fmu.environment = 1 with the inputs the scenario's road would give: the same plant, bit for bit."""
    from fmpy.fmi2 import FMU2Slave

    sc = {"name": "hill", "road": {"grade_offset": 2.0}, "sim": {"t_end": 3.0}}
    path = F.export_fmu("plant", tmp_path / "p.fmu", scenario=sc, fmi=2)
    md = fmpy.read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}

    def run(env_inputs: bool) -> np.ndarray:
        d = fmpy.extract(str(path))
        f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="p")
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        if env_inputs:
            f.setInteger([vr["fmu.environment"]], [1])
            f.setReal([vr["road.grade_offset"]], [0.0])
            f.setReal([vr["env_grade"]], [math.radians(2.0)])
        f.exitInitializationMode()
        xs = []
        for k in range(300):
            f.setReal([vr["torque_request"]], [300.0])
            f.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
            xs.append(f.getReal([vr["v"], vr["grade"]]))
        f.terminate()
        f.freeInstance()
        return np.array(xs)

    a, b = run(False), run(True)
    np.testing.assert_allclose(b, a, rtol=1e-15, atol=0)
    assert a[-1, 1] == pytest.approx(math.radians(2.0))


# ---------------------------------------------------------------------------- sources only, CLI

def test_source_only_fmu_compiles_with_fmpy_and_gives_the_same_numbers(tmp_path):
    path = F.export_fmu("closed-loop", tmp_path / "src_only.fmu", scenario="paper-position", fmi=3, source_only=True)
    with zipfile.ZipFile(path) as zf:
        assert not any(n.startswith("binaries/") for n in zf.namelist())
    env = dict(os.environ)
    env["PATH"] = sysconfig.get_path("scripts") + os.pathsep + env.get("PATH", "")
    proc = subprocess.run([sys.executable, "-m", "fmpy", "compile", str(path)], capture_output=True, text=True,
                          env=env, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    with zipfile.ZipFile(path) as zf:
        assert any(n.startswith(f"binaries/{fmpy.platform_tuple}/") for n in zf.namelist())
    assert validate_fmu(str(path)) == []
    res = fmpy.simulate_fmu(str(path))
    assert_metrics_equal(fmu_metrics(res), onepedal.simulate("paper-position").metrics, "compiled by fmpy")


def test_cli_export_fmu(tmp_path, capsys):
    out = tmp_path / "cl.fmu"
    assert main(["export-fmu", "closed-loop", "--scenario", "paper-speed", "--controller", "fc", "--fmi", "3",
                 "--set", "vehicle.mass=1500", "-o", str(out)]) == 0
    assert out.is_file() and "wrote" in capsys.readouterr().out
    res = fmpy.simulate_fmu(str(out))
    want = onepedal.simulate("paper-speed", controller="fc", overrides={"vehicle.mass": 1500}).metrics
    assert_metrics_equal(fmu_metrics(res), want, "cli fc")
    assert main(["export-fmu", "closed-loop", "-o", str(tmp_path / "x.zip")]) == 2
    assert "must end in .fmu" in capsys.readouterr().err
    assert main(["export-fmu", "plant", "--set", "vehicle.mass=-3", "-o", str(tmp_path / "y.fmu")]) == 2
    assert "vehicle.mass" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["export-fmu", "everything", "-o", str(tmp_path / "z.fmu")])
    with pytest.raises(F.FmuError, match="Python protocol"):
        F.export_fmu("controller", tmp_path / "m.fmu", controller="mpc")


@pytest.mark.parametrize("sets", [{"vehicle.lf": 6.0, "vehicle.lr": 6.0}, {"sim.t_end": 10.005},
                                  {"estimator.friction.mu_lo": 0.9, "estimator.friction.mu_hi": 0.5},
                                  {"actuator.motor.brake_hold": 3000.0, "actuator.motor.brake_torque_max": 2000.0}])
def test_cross_key_checks_refuse_what_the_scenario_refuses(tmp_path, sets):
    """Each of the schema's cross-key rules the FMU repeats: refused by load_scenario and by the FMU alike."""
    from onepedal.scenario import ScenarioError

    with pytest.raises(ScenarioError):
        load_scenario("liftoff-ice", sets)
    path = F.export_fmu("closed-loop", tmp_path / "r.fmu", scenario="liftoff-ice",
                        overrides={"estimator.kind": "friction"} if "estimator.friction.mu_lo" in sets else None, fmi=2)
    md = fmpy.read_model_description(str(path))
    have = {v.name for v in md.modelVariables}
    assert set(sets) <= have
    msgs: list = []
    with pytest.raises(Exception):
        fmpy.simulate_fmu(str(path), start_values=sets, logger=lambda *a: msgs.append(a[-1].decode()))
    key = next(iter(sets))
    assert any(key in m for m in msgs), msgs


_CORRUPT = {
    "truncated": lambda t: t[: len(t) // 2],
    "garbage line": lambda t: t.replace("refkind", "refkind_x", 1),
    "bad number": lambda t: t.replace("param 0 0 ", "param 0 0 1e99999x ", 1),
    "unknown stage": lambda t: t.replace("stage 2 fcts", "stage 2 no-such-law", 1),
    "empty": lambda t: "",
    "huge knot count": lambda t: t.replace("signal 0 0 ", "signal 0 0 99999999 #", 1),
}


@pytest.mark.parametrize("how", sorted(_CORRUPT))
def test_a_corrupt_resource_file_is_refused_without_a_crash(fmu_dir, tmp_path, how):
    """The FMU reads its scenario from a file: a damaged one fails instantiation with a message (no crash)."""
    src = fmu_dir / "paper-speed_closed-loop_2.fmu"
    dst = tmp_path / "bad.fmu"
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w") as zo:
        for item in zi.infolist():
            data = zi.read(item)
            if item.filename == "resources/onepedal.txt":
                data = _CORRUPT[how](data.decode()).encode()
            zo.writestr(item, data)
    code = ("import fmpy, sys\n"
            "msgs = []\n"
            "try:\n"
            f"    fmpy.simulate_fmu({str(dst)!r}, logger=lambda *a: msgs.append(a[-1].decode()))\n"
            "except Exception as e:\n"
            "    print('REFUSED', msgs)\n"
            "    sys.exit(0)\n"
            "print('RAN')\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"crashed ({proc.returncode}): {proc.stderr[-1500:]}"
    assert "REFUSED" in proc.stdout, proc.stdout


@pytest.mark.parametrize("scenario, controller", [("brake-wet-motor", "pid"), ("paper-speed", "smc")])
def test_the_friction_limit_and_both_axles_brakes_through_the_fmu(tmp_path, scenario, controller):
    """A law with controller.friction_limit = "capacity" (and, on brake-wet-motor, braking shared with the rear's
    friction brakes): the closed-loop FMU gives the run's metrics."""
    o = {"controller.friction_limit": "capacity"}
    p = F.export_fmu("closed-loop", tmp_path / "lim.fmu", scenario=scenario, controller=controller, fmi=3, overrides=o)
    res = fmpy.simulate_fmu(str(p), output_interval=0.01)
    r = onepedal.simulate(scenario, controller=controller, overrides=o)
    assert_metrics_equal(fmu_metrics(res), r.metrics, f"{scenario} {controller}+limit")
    np.testing.assert_allclose(res["Fx_max"], r.trace["Fx_max"], rtol=REL, atol=1e-9)
    np.testing.assert_allclose(res["brake_r_request"], r.trace["brake_r_request"], rtol=REL, atol=1e-9)
    assert np.all(np.isfinite(r.trace["Fx_max"]))  # the bound is on


def test_a_rear_driven_car_through_the_fmus(tmp_path):
    """powertrain.layout = "rwd" (the lift-off on ice with the rear driven): the closed-loop FMU gives the run's
    metrics and plant columns, and the plant and controller FMUs co-simulated reproduce the native loop."""
    res = {}
    for kind in KINDS:
        res[kind] = F.export_fmu(kind, tmp_path / f"rwd_{kind}.fmu", scenario="rwd-liftoff-ice", fmi=3)
    out = fmpy.simulate_fmu(str(res["closed-loop"]), output_interval=0.01)
    r = onepedal.simulate("rwd-liftoff-ice")
    assert_metrics_equal(fmu_metrics(out), r.metrics, "rwd-liftoff-ice")
    for col in ("v", "torque", "slip_r", "mu_r", "Fz_r", "brake_f", "Fx_max"):
        np.testing.assert_allclose(out[col], r.trace[col], rtol=REL, atol=1e-9, err_msg=col)
    co = F.cosimulate(res["plant"], res["controller"])
    for name in ("v", "slip_r", "torque"):
        got = np.asarray(co[name], float)
        np.testing.assert_allclose(got, r.trace[name][: len(got)], rtol=REL, atol=1e-9, err_msg=name)
    assert r.metrics["max_abs_slip_rear"] > r.metrics["max_abs_slip_front"] * 0.5  # the rear is the driven one
