"""The built-in scenario library: every scenario runs with both controllers and passes its
named physical checks; profiles by position (an ice patch) and CSV series work end to end;
``onepedal show`` output is accepted back unchanged for every built-in.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import onepedal
from onepedal.cli import EXIT_OK, main
from onepedal.cycles import CYCLES, load_cycle
from onepedal.scenario import list_scenarios, load_scenario, scenario_to_toml
from onepedal.compile import env_arrays, compile_scenario

BUILTINS = list(list_scenarios())


def _dump(sc):
    d = sc.model_dump(by_alias=True, exclude_none=True)
    d.pop("name")
    d.pop("description")
    return d


# --------------------------------------------------------------------------- named checks

def _fcts_within_mu_usable(sc, ctrl, m):
    """The FCTS law keeps |mu_f| at mu_usable (1% for the powertrain lag at a saturation onset)."""
    if ctrl == "fcts":
        assert m["peak_mu_front"] <= 1.01 * sc.controller.mu_usable


def _speed_error_below(bound_fcts, bound_fc):
    def check(sc, ctrl, m):
        assert m["max_abs_speed_error"] < (bound_fcts if ctrl == "fcts" else bound_fc)
    return check


def _cycle_checks(name, bound_fcts, bound_fc):
    cyc = load_cycle(name)

    def check(sc, ctrl, m):
        _speed_error_below(bound_fcts, bound_fc)(sc, ctrl, m)
        _fcts_within_mu_usable(sc, ctrl, m)
        assert m["distance"] == pytest.approx(cyc.distance_m, rel=5e-3)  # the cycle was driven
        assert abs(m["final_speed"]) < 0.01                                 # and ends at rest
    return check


def _paper(sc, ctrl, m):
    _fcts_within_mu_usable(sc, ctrl, m)
    assert abs(m["final_error"]) < (0.05 if sc.mode == "speed" else 0.5 if ctrl == "fcts" else 100.0)


def _highmu(bound_fcts):
    def check(sc, ctrl, m):
        _fcts_within_mu_usable(sc, ctrl, m)
        if ctrl == "fcts":  # with the friction to spare, the disturbances barely show
            assert m["max_abs_error"] < bound_fcts
    return check


def _friction_step(sc, ctrl, m):
    assert m["max_abs_speed_error"] < 0.1       # the ice patch is crossed at speed
    assert abs(m["final_error"]) < 0.01          # and the speed is recovered after it
    assert m["max_abs_slip_front"] < 0.1         # grip held: slip stayed before the tire's peak region


def _hill(sc, ctrl, m):
    assert abs(m["final_speed"]) < 1e-3          # holds at rest on the grade
    assert m["max_abs_speed_error"] < 0.1
    _fcts_within_mu_usable(sc, ctrl, m)


def _gusts(sc, ctrl, m):
    assert m["max_abs_speed_error"] < 0.1        # the wind gusts are rejected
    assert m["final_speed"] == pytest.approx(25.0, abs=0.01)
    _fcts_within_mu_usable(sc, ctrl, m)


def _ice_step(sc, ctrl, m):
    """Dry -> ice with the friction estimator (issue 11): FCTS with capacity slip feedback keeps peak
    |slip_f| <= 0.25 and is past the tire's peak slip for at most 0.5 s, and mu_hat finds the ice
    within 0.1 s; FC (no bound, no slip feedback) spins or locks the wheel for seconds."""
    if ctrl == "fcts":
        assert m["peak_slip_after_drop"] <= 0.25
        assert m["time_past_peak_slip"] <= 0.5
        assert m["friction_drop_detect_time"] <= 0.1
    else:
        assert m["time_past_peak_slip"] > 2.0


def _ice_to_dry(sc, ctrl, m):
    """Ice -> dry: FCTS never leaves the stable side, and is back on the reference by the end."""
    if ctrl == "fcts":
        assert m["time_past_peak_slip"] == 0.0
        assert abs(m["final_error"]) < 0.05


def _wet_step(sc, ctrl, m):
    """Dry -> wet -> dry with the vehicle sensors: the drop is found within 0.1 s and the wheel stays on the
    stable side (FCTS); the speed the controller knew is within 0.2 m/s of the plant's."""
    if ctrl == "fcts":
        assert m["time_past_peak_slip"] == 0.0 and m["friction_drop_detect_time"] <= 0.1
    assert m["speed_estimate_max_abs_error"] < 0.2


def _paper_sensors(sc, ctrl, m):
    """The paper's maneuver with what a car measures: FCTS within 10 % of the paper's loop on every Table 2-3
    metric, peak |mu_f| <= 0.47 (issue 11); the estimated speed within 0.2 m/s of the plant's."""
    assert m["speed_estimate_max_abs_error"] < 0.2
    if ctrl == "fcts":
        ref = onepedal.simulate(sc.name.replace("-sensors", ""), trace=False).metrics
        for k in ("tracking_error_integral", "torque_integral", "power_integral"):
            assert m[k] == pytest.approx(ref[k], rel=0.10), k
        assert m["peak_mu_front"] <= 0.47


def _liftoff(sc, ctrl, m):
    """One-pedal lift-off on ice (issue 12): FCTS keeps the wheel below the tire's peak slip; FC, which
    passes the map's demand unbounded as `raw` does, locks it for the rest of the run."""
    if ctrl == "fcts":
        assert m["time_past_peak_slip"] == 0.0 and m["max_abs_slip_front"] < 0.0693
    else:
        assert m["time_past_peak_slip"] >= 6.0 and m["max_abs_slip_front"] > 0.9


def _hill_pedal(sc, ctrl, m):
    """Stop on a 15 % grade with the pedal, hold, drive away (issue 12): rollback <= 1 cm with either law."""
    assert m["rollback"] <= 0.01 and m["final_speed"] > 2.0


def _brake_wet_motor(sc, ctrl, m):
    """-3.5 m/s^2 on D = 0.4 with the motor and the brakes of both axles: FCTS tracks it (its braking capacity is
    both axles') with neither wheel past its peak; FC, without a bound, locks the front wheel (no ABS)."""
    if ctrl == "fcts":
        assert m["time_past_peak_slip"] == 0.0 and m["max_abs_slip_rear"] < 0.069 and m["max_abs_error"] < 0.5
    else:
        assert m["time_past_peak_slip"] > 2.0


def _rwd_liftoff(sc, ctrl, m):
    """One-pedal lift-off on ice with the rear axle driven: the lift-off regen brakes the rear. FCTS keeps the
    rear wheel below the tire's peak slip; FC, which passes the map's demand unbounded, locks it."""
    if ctrl == "fcts":
        assert m["time_past_peak_slip"] == 0.0 and m["max_abs_slip_rear"] < 0.0693
    else:
        assert m["time_past_peak_slip"] >= 5.0 and m["max_abs_slip_rear"] > 0.9


def _rwd_accel(sc, ctrl, m):
    """2 m/s^2 asked on ice with the rear driven: FCTS holds the rear tire at mu_usable (1 % for the lag) and
    never past its peak slip; FC, without a bound, spins it."""
    if ctrl == "fcts":
        assert m["peak_mu_rear"] <= 1.01 * sc.controller.mu_usable and m["time_past_peak_slip"] == 0.0
    else:
        assert m["time_past_peak_slip"] > 2.0 and m["max_abs_slip_rear"] > 0.5


def _rwd_hill(sc, ctrl, m):
    """The hill start with the rear driven: holds at rest, tracks; uphill the grade moves load onto the rear, so
    the driven rear needs less friction than the front-driven car's front (hill-start-hold) does."""
    assert abs(m["final_speed"]) < 1e-3 and m["max_abs_speed_error"] < 0.1
    fwd = onepedal.simulate("hill-start-hold", controller=ctrl, trace=False).metrics
    assert m["peak_mu_rear"] < 0.9 * fwd["peak_mu_front"]
    if ctrl == "fcts":
        assert m["peak_mu_rear"] <= 1.01 * sc.controller.mu_usable


def _awd_accel(sc, ctrl, m):
    """2 m/s^2 asked on ice with a motor on each axle: FCTS holds both tires at mu_usable (1 % for the lag), never
    past the peak slip; FC, without a bound, spins both."""
    if ctrl == "fcts":
        assert max(m["peak_mu_front"], m["peak_mu_rear"]) <= 1.01 * sc.controller.mu_usable
        assert m["time_past_peak_slip"] == 0.0 and m["max_abs_slip_rear"] < 0.0693
    else:
        assert m["time_past_peak_slip"] > 2.0 and m["max_abs_slip_rear"] > 0.5


PEAK_SLIP = math.tan(math.pi / 3.0) / 25.0  # the Magic Formula's peak slip for B 25, C 1.5 (0.0693)


def _without_lateral(sc, ctrl):
    """The same run with the straight road's bound (controller.lateral = false)."""
    return onepedal.simulate(sc.name, controller=ctrl, overrides={"controller.lateral": False}, trace=False).metrics


def _curve_brake(sc, ctrl, m):
    """Braking at -3 m/s^2 in a 150 m curve at 20 m/s on D 0.5: FCTS with the lateral term keeps the front's
    combined use at mu_usable (1 % for the lag); the straight road's bound asks the front for mu_usable F_z along
    the road on top of the curve's quarter, and its combined use goes to the road's peak. FC, unbounded, too."""
    if ctrl == "fcts":
        assert m["peak_combined_mu_front"] <= 1.01 * sc.controller.mu_usable  # measured 0.4507 of 0.45
        assert m["peak_combined_mu_rear"] <= 1.01 * sc.controller.mu_usable
        assert _without_lateral(sc, ctrl)["peak_combined_mu_front"] > 1.05 * sc.controller.mu_usable  # 0.494
    else:
        assert m["peak_combined_mu_front"] > 1.05 * sc.controller.mu_usable
    assert m["max_abs_speed_error"] < 0.5


def _curve_exit(sc, ctrl, m):
    """Accelerating out of a 50 m curve on D 0.5 (friction-limited, by design): FCTS with the lateral term holds
    the driven front at mu_usable combined and below its peak slip; with the straight road's bound the front,
    asked for mu_usable F_z along the road in the curve, spins (past the peak slip); FC spins it too."""
    if ctrl == "fcts":
        assert m["peak_combined_mu_front"] <= 1.01 * sc.controller.mu_usable and m["time_past_peak_slip"] == 0.0
        assert _without_lateral(sc, ctrl)["max_abs_slip_front"] > 0.5  # measured 0.755
    else:
        assert m["max_abs_slip_front"] > 0.5


def _curve_lap(sc, ctrl, m):
    """A lap of the clothoid oval at a 25 m/s reference with the curve-speed limit: the lap is driven (877 m),
    FCTS with the lateral term keeps the front within 2 % of mu_usable combined (the curve's force grows within
    the powertrain's lag) and below its peak slip; with the straight road's bound the front goes past its peak
    slip in the turns. FC, unbounded, takes the front to the road's peak."""
    assert m["distance"] > 877.0
    if ctrl == "fcts":
        assert m["peak_combined_mu_front"] <= 1.02 * sc.controller.mu_usable and m["time_past_peak_slip"] == 0.0
        assert _without_lateral(sc, ctrl)["time_past_peak_slip"] > 0.0
    else:
        assert m["peak_combined_mu_front"] > 0.99 * sc.tire.D


def _curve_liftoff(sc, ctrl, m):
    """One-pedal lift-off in a 300 m curve on ice: FCTS with the friction estimator keeps both tires below their
    peak slip and the front's combined use at mu_margin of the road's peak; FC passes the map's demand and locks
    the front."""
    if ctrl == "fcts":
        assert max(m["max_abs_slip_front"], m["max_abs_slip_rear"]) < PEAK_SLIP and m["time_past_peak_slip"] == 0.0
        assert m["peak_combined_mu_front"] <= 1.01 * sc.controller.mu_margin * sc.tire.D  # measured 0.1353
    else:
        assert m["max_abs_slip_front"] > 0.9


CHECKS = {
    "curve-brake-wet": _curve_brake,
    "curve-exit-accel": _curve_exit,
    "curve-lap": _curve_lap,
    "curve-liftoff-ice": _curve_liftoff,
    "awd-accel-ice": _awd_accel,
    "rwd-liftoff-ice": _rwd_liftoff,
    "rwd-accel-ice": _rwd_accel,
    "rwd-hill-start": _rwd_hill,
    "brake-wet-motor": _brake_wet_motor,
    "liftoff-ice": _liftoff,
    "hill-hold-pedal": _hill_pedal,
    "wet-step": _wet_step,
    "paper-speed-sensors": _paper_sensors,
    "paper-position-sensors": _paper_sensors,
    "ice-step-drive": _ice_step,
    "ice-step-regen": _ice_step,
    "ice-to-dry": _ice_to_dry,
    "paper-speed": _paper,
    "paper-position": _paper,
    "paper-speed-wind": _paper,
    "paper-speed-highmu": _highmu(0.5),
    "paper-position-highmu": _highmu(1.0),
    "friction-step": _friction_step,
    "hill-start-hold": _hill,
    "wind-gusts": _gusts,
    # FCTS tracks every cycle within 0.15 m/s on a dry road, except US06 whose 3.8 m/s^2
    # needs more than mu_usable of the front axle (friction-limited, by design)
    **{f"cycle-{n}": _cycle_checks(n, 0.15 if n != "us06" else 1.5, 0.15 if n != "us06" else 3.0) for n in CYCLES},
}


def test_every_builtin_has_checks_and_a_purpose():
    assert set(CHECKS) == set(BUILTINS), "add named checks for a new built-in scenario"
    for name, desc in list_scenarios().items():
        assert desc and "\n" not in desc, name
        assert load_scenario(name).name == name


def test_every_cycle_has_a_builtin():
    for n in CYCLES:
        sc = load_scenario(f"cycle-{n}")
        assert sc.reference.kind == "cycle" and sc.reference.cycle == n
        assert sc.tire.D == 1.0 and sc.initial.v0 == 0.0
        assert sc.sim.t_end == pytest.approx(load_cycle(n).duration_s)


@pytest.fixture(scope="module")
def library_runs():
    return {(n, c): onepedal.simulate(n, controller=c, trace=False) for n in BUILTINS for c in ("fcts", "fc")}


@pytest.mark.parametrize("name", BUILTINS)
@pytest.mark.parametrize("ctrl", ["fcts", "fc"])
def test_builtin_runs_and_passes_its_checks(library_runs, name, ctrl):
    r = library_runs[(name, ctrl)]
    assert r.status == "ok" and r.t_end == pytest.approx(r.scenario.sim.t_end)
    m = r.metrics
    assert all(math.isfinite(v) for v in m.values())
    # physics: the front tire never gives more than the road's peak friction
    fr = r.scenario.road.friction
    base = fr.base if fr.base is not None else (r.scenario.tire.D if fr.unit == "mu" else 1.0)
    scales = [base] + [v for s in fr.segments for v in (s.value, s.from_, s.to) if v is not None]
    peak_road = max(scales) * (1.0 if fr.unit == "mu" else r.scenario.tire.D)
    assert m["peak_mu_front"] <= peak_road * (1 + 1e-9)
    CHECKS[name](r.scenario, ctrl, m)


def test_variants_differ_from_the_paper_only_where_stated():
    base = _dump(load_scenario("paper-speed"))
    assert _dump(load_scenario("paper-speed-highmu")) == _dump(
        load_scenario("paper-speed", {"tire.D": 1.0, "controller.mu_usable": 0.9}))
    assert _dump(load_scenario("paper-position-highmu")) == _dump(
        load_scenario("paper-position", {"tire.D": 1.0, "controller.mu_usable": 0.9}))
    wind = _dump(load_scenario("paper-speed", {
        "wind.aero_factor.segments": [],
        "wind.speed.unit": "km/h",
        "wind.speed.segments": [{"start": 70.0, "end": 80.0, "value": 30.0}]}))
    assert _dump(load_scenario("paper-speed-wind")) == wind
    assert wind != base


def test_paper_speed_wind_uses_eq2_with_the_real_wind():
    c = compile_scenario(load_scenario("paper-speed-wind"))
    t, w = c.t, c.sampled()["wind_mps"]
    inside = (t >= 70.0) & (t < 80.0)
    assert np.allclose(w[inside], 30.0 / 3.6) and np.all(w[~inside] == 0.0)
    assert np.all(env_arrays(c)["aero_factor"] == 1.0)
    # the core gets knots, not samples: a constant is one knot, the gust a jump in and out
    assert c.profiles["aero_s"].size == 1 and c.profiles["aero_y"][0] == 1.0
    assert list(c.profiles["wind_s"]) == [70.0, 70.0, 80.0, 80.0]


# --------------------------------------------------------------------------- position profiles

PATCH = (300.0, 400.0)
D_ICE = 0.1


@pytest.mark.parametrize("ctrl", ["fcts", "fc"])
@pytest.mark.parametrize("brake", [False, True])
def test_ice_patch_is_seen_only_inside_it(ctrl, brake):
    """Dry -> ice -> dry by position: mu_scale is the ice's exactly while x is in the patch,
    and there the front tire cannot give more than D_ice (even when braking asks for more)."""
    ov = {"reference.acceleration.segments": [{"start": 10.0, "end": 20.0, "value": -1.5}]} if brake else None
    r = onepedal.simulate("friction-step", controller=ctrl, overrides=ov)
    assert r.ok
    tr = r.trace
    x, s = tr["x"], tr["mu_scale"]
    inside = (x >= PATCH[0]) & (x < PATCH[1])
    assert inside.sum() > 100 and (~inside).sum() > 100   # crossed the patch with road on both sides
    assert np.all(s[inside] == pytest.approx(D_ICE / 1.0))
    assert np.all(s[~inside] == 1.0)
    assert x[0] < PATCH[0] and x[-1] > PATCH[1]
    # the low friction is seen from the tick the car enters to the tick it leaves, once
    assert np.count_nonzero(np.diff(inside.astype(int))) == 2
    assert np.max(np.abs(tr["mu_f"][inside])) <= D_ICE * (1 + 1e-9)
    if brake:  # braking at 1.5 m/s^2 needs about 0.25: more than the ice, less than the dry road
        assert np.max(np.abs(tr["mu_f"][~inside])) > 2 * D_ICE


def test_friction_patch_from_a_position_csv(tmp_path):
    """The same kind of patch as a CSV series by position (x_m), with ramps in and out."""
    (tmp_path / "mu.csv").write_text("x_m,mu\n0,1.0\n290,1.0\n300,0.2\n400,0.2\n410,1.0\n")
    (tmp_path / "s.toml").write_text(
        'mode = "speed"\n[tire]\nD = 1.0\n[controller]\nmu_usable = 0.9\n[initial]\nv0 = 25.0\n[sim]\nt_end = 25.0\n'
        '[road.friction]\nby = "position"\nunit = "mu"\ncsv = "mu.csv"\n')
    r = onepedal.simulate(tmp_path / "s.toml")
    assert r.ok
    tr = r.trace
    expected = np.interp(tr["x"], [0, 290, 300, 400, 410], [1.0, 1.0, 0.2, 0.2, 1.0])
    assert np.allclose(tr["mu_scale"], expected, rtol=0, atol=1e-12)
    assert np.min(tr["mu_scale"]) == pytest.approx(0.2)


def test_grade_by_position(tmp_path):
    sc = {"mode": "speed", "initial": {"v0": 20.0}, "sim": {"t_end": 20.0},
          "road": {"grade": {"by": "position", "unit": "percent",
                             "segments": [{"start": 100.0, "end": 200.0, "value": 8.0}]}}}
    r = onepedal.simulate(sc)
    assert r.ok
    x, g = r.trace["x"], r.trace["grade"]
    inside = (x >= 100.0) & (x < 200.0)
    assert np.allclose(g[inside], math.atan(0.08)) and np.all(g[~inside] == 0.0)


# --------------------------------------------------------------------------- hill hold

@pytest.mark.parametrize("ctrl", ["fcts", "fc"])
def test_hill_start_hold_creep_below_1cm(ctrl):
    """As the scenario says: the stop at 35 s settles within 3 cm (FCTS rolls back about 2.7 cm
    while its speed error settles), then the car creeps under 1 cm over the rest of the hold."""
    r = onepedal.simulate("hill-start-hold", controller=ctrl)
    assert r.ok
    t, x, v = r.trace["t"], r.trace["x"], r.trace["v"]
    before = t <= 5.0                       # hold before the start
    stop = t >= 35.0                        # the whole hold after the stop
    after = t >= 40.0                       # hold after the stop at 35 s (settled)
    assert np.ptp(x[before]) < 0.01
    assert np.ptp(x[stop]) < 0.03
    assert np.ptp(x[after]) < 0.01
    assert np.max(np.abs(v[after])) < 1e-3
    assert np.all(r.trace["grade"] == pytest.approx(math.atan(0.10)))
    assert x[-1] - x[0] == pytest.approx(80.0, abs=0.5)  # drove the 80 m of the reference


# --------------------------------------------------------------------------- CSV series

def test_speed_reference_from_csv_in_kmh_matches_segments(tmp_path):
    """A km/h speed series from CSV equals the same trapezoid written as segments."""
    (tmp_path / "v.csv").write_text("t_s,v_kmh\n0,36\n10,36\n20,72\n40,72\n")
    (tmp_path / "s.toml").write_text(
        '[initial]\nv0 = 10.0\n[sim]\nt_end = 40.0\n[reference]\nkind = "speed"\n'
        '[reference.speed]\nunit = "km/h"\ncsv = "v.csv"\n')
    seg = {"initial": {"v0": 10.0}, "sim": {"t_end": 40.0},
           "reference": {"kind": "speed", "speed": {"unit": "km/h", "base": 36.0, "segments": [
               {"start": 10.0, "end": 20.0, "from": 36.0, "to": 72.0},
               {"start": 20.0, "end": 50.0, "value": 72.0}]}}}
    a = compile_scenario(load_scenario(tmp_path / "s.toml"))
    b = compile_scenario(load_scenario(seg))
    for k in ("v_ref_mps", "x_ref_m", "a_ref_mps2"):
        assert np.allclose(a.sampled()[k], b.sampled()[k], rtol=0, atol=1e-9), k
    r = onepedal.simulate(tmp_path / "s.toml", trace=False)
    assert r.ok and r.metrics["max_abs_speed_error"] < 0.2


def test_csv_path_is_relative_to_the_scenario_file(tmp_path, monkeypatch):
    d = tmp_path / "cases"
    d.mkdir()
    (d / "wind.csv").write_text("# head wind in km/h\nt_s,wind_kmh\n0,0\n5,36\n10,0\n")
    (d / "s.toml").write_text('[sim]\nt_end = 10.0\n[wind.speed]\nunit = "km/h"\ncsv = "wind.csv"\n')
    monkeypatch.chdir(tmp_path)  # not the scenario's folder
    c = compile_scenario(load_scenario("cases/s.toml"))
    assert c.sampled()["wind_mps"][500] == pytest.approx(10.0)
    # show resolves the path, so its output runs from anywhere
    text = scenario_to_toml(load_scenario("cases/s.toml"))
    out = tmp_path / "elsewhere" / "resolved.toml"
    out.parent.mkdir()
    out.write_text(text)
    monkeypatch.chdir(out.parent)
    c2 = compile_scenario(load_scenario(out))
    assert np.array_equal(c.sampled()["wind_mps"], c2.sampled()["wind_mps"])


# --------------------------------------------------------------------------- show round trip

@pytest.mark.parametrize("name", BUILTINS)
def test_show_is_accepted_back_unchanged(tmp_path, capsys, name):
    assert main(["show", name]) == EXIT_OK
    text = capsys.readouterr().out
    f = tmp_path / f"{name}.toml"
    f.write_text(text)
    assert main(["show", str(f)]) == EXIT_OK
    assert capsys.readouterr().out == text                      # a fixed point
    a, b = load_scenario(name), load_scenario(f)
    assert a == b                       # the same scenario (a CSV's path compared as the file it names)
    ca, cb = compile_scenario(a), compile_scenario(b)
    for k, v in ca.profiles.items():
        assert np.array_equal(np.asarray(v), np.asarray(cb.profiles[k])), k
    out = tmp_path / "o"
    assert main(["run", str(f), "--no-trace", "-q", "--out", str(out)]) == EXIT_OK
    m = json.loads((out / "metrics.json").read_text())
    from onepedal.records import metrics_for_json

    ref = metrics_for_json(onepedal.simulate(name, trace=False).metrics)  # as metrics.json writes them
    assert m["status"] == "ok"
    for k, v in ref.items():
        assert m[k] == v, k                                      # bit-identical results


def test_show_json_matches_toml(capsys):
    assert main(["show", "friction-step", "--json"]) == EXIT_OK
    data = json.loads(capsys.readouterr().out)
    assert data["road"]["friction"]["by"] == "position"
    assert load_scenario(data).model_dump() == load_scenario("friction-step").model_dump()
