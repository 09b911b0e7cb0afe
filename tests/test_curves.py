"""Curves (docs/model.md, curves): the path's curvature, the steady single-track model's lateral forces, the
friction ellipse, the capacity a curve leaves the laws, the curve-speed limit, and the straight road unchanged.

Named checks of the curve scenarios are in tests/test_scenarios_library.py; the plant's closed forms and
Jacobian in tests/c/test_plant.c; the friction fit and the curve-speed planner in tests/c/test_control.c.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import onepedal
from onepedal.scenario import ScenarioError, load_scenario

TRACK = Path(onepedal.__file__).parent / "data" / "tracks" / "clothoid-oval.csv"
LAP_M = 876.991118431
PEAK_SLIP = math.tan(math.pi / 3.0) / 25.0


def _same_metrics(a, b):
    for k, v in a.items():
        w = b[k]
        assert v == w or (math.isnan(v) and math.isnan(w)), (k, v, w)


# --------------------------------------------------------------------------- the straight road unchanged

@pytest.mark.parametrize("name", ["paper-speed", "liftoff-ice", "awd-accel-ice", "paper-speed-sensors",
                                  "rwd-liftoff-ice"])
def test_a_curve_after_the_run_leaves_every_metric_bit_for_bit(name):
    """A curvature signal that is 0 over the whole run (its curve starts after t_end) goes through the core's curve
    path at every tick and must give the straight road's numbers to the last bit."""
    base = onepedal.simulate(name, trace=False)
    t_end = base.scenario.sim.t_end
    over = {"road.curvature.segments": [{"start": t_end + 1.0, "end": t_end + 2.0, "value": 0.01}]}
    _same_metrics(base.metrics, onepedal.simulate(name, overrides=over, trace=False).metrics)
    assert base.metrics["peak_combined_mu_front"] == base.metrics["peak_mu_front"]
    assert base.metrics["peak_combined_mu_rear"] == base.metrics["peak_mu_rear"]


# --------------------------------------------------------------------------- the plant in a curve

CRUISE = {"initial.v0": 20.0, "reference.kind": "speed", "reference.speed.base": 20.0, "sim.t_end": 5.0,
          "road.curvature.base": 0.01}


def test_steady_curve_lateral_forces_are_the_single_track_closed_form():
    """At 20 m/s in a 100 m curve: F_yf = m v^2 kappa l_r / L, F_yr = m v^2 kappa l_f / L at every tick (their sum
    m a_y, their moments about the CG equal), and the combined use is sqrt(F_x^2 + F_y^2) / F_z."""
    r = onepedal.simulate("paper-speed", overrides=CRUISE)
    tr, v = r.trace, r.scenario.vehicle
    L = v.lf + v.lr
    may = v.mass * tr["v"] ** 2 * tr["kappa"]
    np.testing.assert_allclose(tr["Fy_f"], may * v.lr / L, rtol=1e-12)
    np.testing.assert_allclose(tr["Fy_r"], may * v.lf / L, rtol=1e-12)
    np.testing.assert_allclose(tr["Fy_f"] + tr["Fy_r"], may, rtol=1e-12)
    np.testing.assert_allclose(tr["Fy_f"] * v.lf, tr["Fy_r"] * v.lr, rtol=1e-12)
    assert np.max(np.abs(tr["v"] - 20.0)) < 0.01  # the car holds its speed through the curve
    np.testing.assert_allclose(tr["mu_comb_f"], np.hypot(tr["Fx_f"], tr["Fy_f"]) / tr["Fz_f"], rtol=1e-12)
    np.testing.assert_allclose(tr["mu_comb_r"], np.hypot(tr["Fx_r"], tr["Fy_r"]) / tr["Fz_r"], rtol=1e-12)
    assert np.all(tr["kappa"] == 0.01)


def test_the_laws_bound_is_what_the_curve_leaves():
    """FCTS's bound on the driven front in a curve is sqrt((mu_usable F_zf)^2 - F_yf^2) from the known speed and
    the path's curvature (ideal sensing: the plant's), the straight road's mu_usable F_zf without the lateral
    term."""
    r = onepedal.simulate("curve-brake-wet")
    tr, sc = r.trace, r.scenario
    mu = sc.controller.mu_usable
    k = tr["t"] < sc.sim.t_end  # the bound of the tick (the last row has no next tick)
    want = np.sqrt((mu * tr["Fz_f"]) ** 2 - tr["Fy_f"] ** 2)
    np.testing.assert_allclose(tr["Fx_max"][k], want[k], rtol=1e-9)
    off = onepedal.simulate("curve-brake-wet", overrides={"controller.lateral": False}).trace
    np.testing.assert_allclose(off["Fx_max"][k], mu * off["Fz_f"][k], rtol=1e-12)


def test_a_curve_beyond_the_friction_stops_the_run_off_path():
    """25 m/s into a 60 m curve on D 0.5 asks 10.4 m/s^2 sideways, twice what the road carries: the run stops with
    status off_path where the car reaches the curve, instead of running on with wrong physics."""
    over = {"initial.v0": 25.0, "reference.kind": "speed", "reference.speed.base": 25.0, "sim.t_end": 20.0,
            "road.curvature.by": "position",
            "road.curvature.segments": [{"start": 150.0, "end": 300.0, "value": 1 / 60}]}
    r = onepedal.simulate("paper-speed", overrides=over)
    assert r.status == "off_path" and not r.ok
    assert r.t_end == pytest.approx(6.0, abs=0.05)  # 150 m at 25 m/s


@pytest.mark.parametrize("layout", ["fwd", "rwd", "awd"])
def test_fcts_keeps_every_axle_within_what_the_curve_leaves(layout):
    """curve-brake-wet with the motor on either axle or both: FCTS's combined use per axle at most mu_usable
    (1 % for the lag), the straight road's bound above it on the front."""
    over = {"powertrain.layout": layout}
    m = onepedal.simulate("curve-brake-wet", overrides=over, trace=False).metrics
    mu = 0.45
    assert m["peak_combined_mu_front"] <= 1.01 * mu and m["peak_combined_mu_rear"] <= 1.01 * mu, m
    if layout != "awd":  # with a motor on each axle the braking is shared by the loads: 0.433 even without it
        off = onepedal.simulate("curve-brake-wet", overrides={**over, "controller.lateral": False},
                                trace=False).metrics
        assert max(off["peak_combined_mu_front"], off["peak_combined_mu_rear"]) > 1.04 * mu


@pytest.mark.parametrize("ctrl", ["pid", "smc", "fc"])
def test_the_friction_limit_of_any_law_counts_the_curve(ctrl):
    """controller.friction_limit = capacity holds a law without its own bound within what the curve leaves."""
    over = {"controller.friction_limit": "capacity"}
    m = onepedal.simulate("curve-brake-wet", controller=ctrl, overrides=over, trace=False).metrics
    assert m["peak_combined_mu_front"] <= 1.02 * 0.45, m["peak_combined_mu_front"]  # pid: measured 0.4543
    off = onepedal.simulate("curve-brake-wet", controller=ctrl, overrides={**over, "controller.lateral": False},
                            trace=False).metrics
    assert off["peak_combined_mu_front"] > 1.05 * 0.45


def test_the_mpc_counts_the_curve():
    pytest.importorskip("osqp")
    base = {"tire.D": 0.5, "initial.v0": 20.0, "sim.t_end": 8.0,
            "reference.acceleration.segments": [{"start": 1.0, "end": 6.0, "value": -3.0}],
            "road.curvature.base": 1 / 150}
    on = onepedal.simulate("paper-speed", controller="mpc", overrides=base, trace=False).metrics
    off = onepedal.simulate("paper-speed", controller="mpc", overrides={**base, "controller.lateral": False},
                            trace=False).metrics
    assert on["peak_combined_mu_front"] <= 1.01 * 0.45 < 1.05 * 0.45 < off["peak_combined_mu_front"]  # 0.4504, 0.5000


# --------------------------------------------------------------------------- the friction fit in a curve

def test_the_friction_fit_finds_the_ice_in_a_curve():
    """curve-liftoff-ice: the lift-off regen excites the front in a curve that takes 0.066 sideways; the fit,
    which reads the lateral use, finds D 0.15 from the prior 0.5."""
    r = onepedal.simulate("curve-liftoff-ice")
    tr = r.trace
    k = tr["t"] >= 2.0
    assert np.max(np.abs(tr["mu_hat"][k] - 0.15)) <= 0.01


# --------------------------------------------------------------------------- the curve-speed limit

def test_the_curve_speed_limit_keeps_the_lateral_acceleration_within_the_friction_circle():
    """A 60 m curve (a 30 m clothoid into it) that would send the car off the path at 25 m/s: with the reference
    driver's curve-speed limit the car slows to sqrt(a_y,max / kappa) before it, a_y,max = sqrt((mu_usable g)^2 -
    a_dec^2), and drives it there; FCTS within 2 % of mu_usable combined (the curve's force grows within the
    powertrain's lag; measured 0.458 of 0.45)."""
    over = {"initial.v0": 25.0, "reference.kind": "speed", "reference.speed.base": 25.0, "sim.t_end": 20.0,
            "road.curvature.by": "position", "actuator.kind": "motor",
            "road.curvature.segments": [{"start": 120.0, "end": 150.0, "from": 0.0, "to": 1 / 60},
                                        {"start": 150.0, "end": 300.0, "value": 1 / 60}],
            "driver.reference.curve_speed": True}
    r = onepedal.simulate("paper-speed", overrides=over)
    assert r.ok, r.status
    tr, sc = r.trace, r.scenario
    ay_max = math.sqrt((sc.controller.mu_usable * sc.vehicle.g) ** 2 - sc.driver.reference.curve_decel ** 2)
    k = (tr["x"] > 150.0) & (tr["x"] < 300.0)
    ay = tr["v"][k] ** 2 / 60.0
    assert np.max(ay) <= 1.03 * ay_max and np.min(ay) >= 0.9 * ay_max  # drives the curve at the limit
    assert np.min(tr["v_ref"]) == pytest.approx(math.sqrt(ay_max * 60.0), rel=1e-6)
    assert r.metrics["peak_combined_mu_front"] <= 1.02 * sc.controller.mu_usable
    # into the curve and out of it the speed asked changes at about curve_decel (read at the car's position, a
    # little faster where the car is ahead of the plan), no step back to 25 m/s, which it reaches again
    a_dec, dt = sc.driver.reference.curve_decel, sc.controller.sample_time
    assert np.max(np.abs(np.diff(tr["v_ref"]))) <= 1.05 * a_dec * dt
    later = onepedal.simulate("paper-speed", overrides={**over, "sim.t_end": 30.0}, trace=True).trace
    assert later["v_ref"][-1] == 25.0 and np.max(np.diff(later["v_ref"])) <= a_dec * dt * (1 + 1e-9)


def test_the_curve_speed_limit_is_off_by_default_and_refused_in_position_mode():
    sc = load_scenario("paper-speed")
    assert sc.driver.reference.curve_speed is False
    with pytest.raises(ScenarioError, match="driver.reference.curve_speed"):
        onepedal.simulate("paper-position", overrides={"driver.reference.curve_speed": True})
    with pytest.raises(ScenarioError, match="curve_decel"):
        onepedal.simulate("curve-lap", overrides={"driver.reference.curve_decel": 9.0})


@pytest.mark.parametrize("dt", [0.001, 0.005, 0.02])
def test_the_lap_holds_at_every_documented_tick(dt):
    """The lap of curve-lap at ticks of 1, 5 and 20 ms: the lap time within 0.1 s of the 10 ms run's, FCTS
    within 2 % of mu_usable combined and below its peak slip."""
    ref = onepedal.simulate("curve-lap")
    r = onepedal.simulate("curve-lap", overrides={"controller.sample_time": dt})
    assert r.ok

    def lap(res):
        tr = res.trace
        return float(np.interp(LAP_M, tr["x"], tr["t"]))
    assert abs(lap(r) - lap(ref)) < 0.1
    assert r.metrics["peak_combined_mu_front"] <= 1.02 * 0.9 and r.metrics["time_past_peak_slip"] == 0.0


def test_the_clothoid_oval_closes():
    """The track's curvature integrated (heading, then position) returns to its start facing the way it started:
    a closed lap of 877 m (tools/clothoid_track.py's construction)."""
    d = np.loadtxt(TRACK, delimiter=",", skiprows=1)
    s = np.linspace(0.0, d[-1, 0], 400001)
    kap = np.interp(s, d[:, 0], d[:, 1])
    ds = s[1] - s[0]
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (kap[1:] + kap[:-1]) * ds)])
    x = np.concatenate([[0.0], np.cumsum(0.5 * (np.cos(psi[1:]) + np.cos(psi[:-1])) * ds)])
    y = np.concatenate([[0.0], np.cumsum(0.5 * (np.sin(psi[1:]) + np.sin(psi[:-1])) * ds)])
    assert psi[-1] == pytest.approx(2.0 * math.pi, abs=1e-9)
    assert math.hypot(x[-1], y[-1]) < 1e-3
    assert d[-1, 0] == pytest.approx(LAP_M, abs=1e-6)


# --------------------------------------------------------------------------- every front end

def test_curves_through_batch_cli_and_the_closed_loop_fmu(tmp_path):
    """curve-lap (a position CSV, the curve-speed limit) through simulate, simulate_batch (bit for bit), the CLI
    and the closed-loop FMU (to 1e-6)."""
    import json
    from onepedal.cli import main
    single = onepedal.simulate("curve-lap", trace=True)
    batch = onepedal.simulate_batch("curve-lap", {"tire.D": [1.0]})
    for k, v in single.metrics.items():
        assert batch.metrics[k][0] == v, k
    out = tmp_path / "run"
    assert main(["run", "curve-lap", "--no-trace", "-q", "--out", str(out)]) == 0
    got = json.loads((out / "metrics.json").read_text())
    mets = got.get("metrics", got)
    for k, v in single.metrics.items():
        assert mets[k] == pytest.approx(v, rel=1e-12, abs=1e-15), k
    fmpy = pytest.importorskip("fmpy")
    from onepedal import fmu as F
    p = F.export_fmu("closed-loop", tmp_path / "lap.fmu", scenario="curve-lap", fmi=3)
    last = fmpy.simulate_fmu(str(p), output_interval=0.01)[-1]
    for k, v in single.metrics.items():
        assert float(last[f"metrics.{k}"]) == pytest.approx(v, rel=1e-6, abs=1e-12), k


def test_curvature_csv_errors_name_the_key_the_file_and_the_line(tmp_path):
    bad = tmp_path / "k.csv"
    bad.write_text("x_m,kappa_1pm\n0,0\n10,0.9\n")
    with pytest.raises(ScenarioError) as exc:
        onepedal.simulate({"road": {"curvature": {"by": "position", "csv": str(bad)}}, "sim": {"t_end": 1.0}})
    msg = str(exc.value)
    assert "road.curvature.csv" in msg and "k.csv:3" in msg and "0.5" in msg
    back = tmp_path / "b.csv"
    back.write_text("x_m,kappa_1pm\n0,0\n10,0.01\n5,0.0\n")
    with pytest.raises(ScenarioError, match="road.curvature.csv"):
        onepedal.simulate({"road": {"curvature": {"by": "position", "csv": str(back)}}, "sim": {"t_end": 1.0}})
    with pytest.raises(ScenarioError, match="road.curvature"):
        load_scenario("paper-speed", {"road.curvature.base": math.nan})


def test_the_report_section_says_what_its_numbers_say(tmp_path):
    """The curves section's sentences follow from its rows: with the real runs the lateral term holds every
    scenario within 2 % and the straight road's bound goes beyond on the braking, the exit and the lap; flipped
    numbers remove the claims; the lap's figure is written."""
    from onepedal.report.curves import curve_blocks, curve_figure, curve_rows, curve_runs
    from onepedal.report.rules import fmt
    runs = curve_runs()
    rows = curve_rows(runs)
    text = " ".join(b[1] for b in curve_blocks(rows, fmt) if b[0] == "p")
    assert "stays within 2 % of the usable friction on curve-brake-wet, curve-exit-accel, curve-lap" in text
    assert "goes beyond it on curve-brake-wet, curve-exit-accel, curve-lap" in text
    assert "Past the tire's peak slip" in text and "curve-exit-accel" in text
    lap = {r["lateral"]: r for r in rows if r["scenario"] == "curve-lap"}
    assert lap[True]["lap_s"] == pytest.approx(36.82, abs=0.05) and lap[False]["lap_s"] == pytest.approx(36.75, abs=0.05)
    bad = [dict(r, comb_f=0.5 * r["usable"], slip_f=0.01) if not r["lateral"] else dict(r, comb_f=2.0 * r["usable"])
           for r in rows]
    text2 = " ".join(b[1] for b in curve_blocks(bad, fmt) if b[0] == "p")
    assert "within 2 % of the usable friction on none" in text2 and "goes beyond it on none" in text2
    assert "Past the tire's peak slip" not in text2
    assert curve_figure(runs, tmp_path / "lap.png").stat().st_size > 10_000


def test_the_plant_and_controller_fmus_reproduce_a_curve(tmp_path):
    """curve-brake-wet split into the plant FMU and the controller FMU (the controller reads the path's curvature
    as its input kappa, the plant its scenario's road): the co-simulation gives the native loop's lateral forces,
    combined use and torque (to 1e-6)."""
    pytest.importorskip("fmpy")
    from onepedal import fmu as F
    pl = F.export_fmu("plant", tmp_path / "p.fmu", scenario="curve-brake-wet", fmi=2)
    ct = F.export_fmu("controller", tmp_path / "c.fmu", scenario="curve-brake-wet", fmi=2)
    out = F.cosimulate(pl, ct)
    r = onepedal.simulate("curve-brake-wet")
    for col in ("v", "Fy_f", "Fy_r", "mu_comb_f", "mu_comb_r", "torque", "kappa"):
        got = np.asarray(out[col], float)
        np.testing.assert_allclose(got, r.trace[col][: len(got)], rtol=1e-6, atol=1e-9, err_msg=col)


def test_the_plant_fmus_curvature_from_its_input_equals_the_scenarios():
    """fmu.environment = 1 with env_curvature the scenario's constant curvature: the same plant, bit for bit."""
    fmpy = pytest.importorskip("fmpy")
    import tempfile
    from fmpy.fmi2 import FMU2Slave
    from onepedal import fmu as F
    with tempfile.TemporaryDirectory() as d:
        path = F.export_fmu("plant", Path(d) / "p.fmu", scenario="curve-brake-wet", fmi=2)
        md = fmpy.read_model_description(str(path))
        vr = {v.name: v.valueReference for v in md.modelVariables}

        def run(env_inputs: bool) -> np.ndarray:
            f = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(path)),
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName="p")
            f.instantiate()
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
            if env_inputs:
                f.setInteger([vr["fmu.environment"]], [1])
                f.setReal([vr["env_curvature"]], [1.0 / 150.0])
            f.exitInitializationMode()
            xs = []
            for k in range(300):
                f.setReal([vr["torque_request"]], [-300.0])
                f.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
                xs.append(f.getReal([vr["v"], vr["Fy_f"], vr["mu_comb_f"], vr["kappa"]]))
            f.terminate()
            f.freeInstance()
            return np.array(xs)

        a, b = run(False), run(True)
    np.testing.assert_allclose(b, a, rtol=1e-15, atol=0)
    assert a[-1, 3] == pytest.approx(1.0 / 150.0) and a[-1, 1] > 0.0


def test_a_batch_in_a_curve_gives_each_run_what_simulate_gives():
    """simulate_batch over tire.D on curve-brake-wet: each run what simulate gives (to the last bit); a profile's
    base cannot be varied in a batch, and the refusal says what can."""
    Ds = [0.45, 0.5, 0.7]
    b = onepedal.simulate_batch("curve-brake-wet", {"tire.D": Ds})
    for i, D in enumerate(Ds):
        m = onepedal.simulate("curve-brake-wet", overrides={"tire.D": D}, trace=False).metrics
        for name, v in m.items():
            assert b.metrics[name][i] == v or (math.isnan(v) and math.isnan(b.metrics[name][i])), (D, name)
    with pytest.raises(ScenarioError, match="road.curvature.base"):
        onepedal.simulate_batch("curve-brake-wet", {"road.curvature.base": [0.01]})


@pytest.mark.parametrize("dt", [0.01, 0.02])
def test_an_unconfirmed_estimate_still_brakes_in_a_curve(dt):
    """FCTS on the friction estimator in curve-brake-wet: until the fit is confirmed the friction falls back to
    what the road is taken to give along it beyond the curve's use (the tire carries the curve, so the road offers
    at least that), so the car brakes, the braking confirms the estimate, and the speed is tracked as on the
    straight road. A fallback below the curve's use (0.1 against 0.27) left no braking at all: 13.8 m/s off."""
    over = {"estimator.kind": "friction", "controller.mu_source": "estimated", "controller.slip_feedback": "capacity",
            "controller.sample_time": dt}
    r = onepedal.simulate("curve-brake-wet", overrides=over)
    straight = onepedal.simulate("curve-brake-wet", overrides={**over, "road.curvature.base": 0.0}, trace=False)
    m, tr = r.metrics, r.trace
    assert m["max_abs_speed_error"] < 0.5 and m["max_abs_speed_error"] < straight.metrics["max_abs_speed_error"] + 0.1
    assert m["peak_combined_mu_front"] <= 1.01 * 0.9 * 0.5 and m["time_past_peak_slip"] == 0.0
    assert tr["mu_conf"][np.searchsorted(tr["t"], 4.0)] > 0.9


def test_the_observer_in_a_curve_bounds_as_on_the_straight_road():
    """The car's sensors and the observer in curve-brake-wet: the combined use within 1 % of the same run's on
    the straight road (the estimate-based bound's own excess there), below the peak slip."""
    over = {"estimator.kind": "observer", "sensor.kind": "vehicle", "controller.mu_source": "estimated",
            "controller.slip_feedback": "capacity"}
    curve = onepedal.simulate("curve-brake-wet", overrides=over, trace=False).metrics
    straight = onepedal.simulate("curve-brake-wet", overrides={**over, "road.curvature.base": 0.0}, trace=False).metrics
    assert curve["peak_combined_mu_front"] <= 1.01 * straight["peak_combined_mu_front"]  # 0.4801 against 0.4809
    assert curve["time_past_peak_slip"] == 0.0 and curve["max_abs_speed_error"] < 0.5
