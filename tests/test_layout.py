"""The driven axle (powertrain.layout): the rear-driven car against closed forms, the loop's axle frame, the
front ends, and the lift-off on ice that makes rear regen dangerous.

The loop's channels name the driven axle 'f' and the free one 'r' (docs/model.md, the driven axle), so every law,
estimator and sensor serves either layout; the plant's trace columns stay the car's front and rear.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

import onepedal
from onepedal import _core
from onepedal.checks import peak_slip
from onepedal.compile import compile_scenario
from onepedal.records import STATUS_NAMES
from onepedal.scenario import ScenarioError, load_scenario
from onepedal.stages import caps

RWD = {"powertrain.layout": "rwd"}

#: A steady cruise on a flat road at 20 m/s (the speed law holds v_ref = v0).
CRUISE = {"name": "cruise", "mode": "speed", "initial": {"v0": 20.0}, "sim": {"t_end": 30.0},
          "reference": {"kind": "speed", "speed": {"base": 20.0}}}


def test_the_layout_is_the_actuators_and_refused_beyond_its_choices():
    assert "drive_rear" in caps("actuator", "torque-limit", {"T_max_Nm": 2500.0, "T_min_Nm": -2000.0,
                                                             "omega_max_radps": 200.0, "layout": 1,
                                                             "rear_scale": 1.0})
    assert "drive_rear" not in caps("actuator", "torque-limit")  # the paper's car: the front driven
    with pytest.raises(ScenarioError) as exc:
        load_scenario("paper-speed", {"powertrain.layout": "4wd"})
    assert "powertrain.layout" in str(exc.value) and "'fwd', 'rwd' or 'awd'" in str(exc.value)
    c = compile_scenario(load_scenario("paper-speed", RWD))
    assert c.powertrain["layout"] == 1.0 and c.loop["actuator"]["layout"] == 1


def test_cruise_torque_is_the_closed_form_for_either_axle():
    """At steady cruise the driven wheel carries every resistance: T = r (F_a + f m g) (rolling resistance of both
    axles), through the front or through the rear; the driven wheel's slip drives, the free one's only rolls."""
    out = {}
    for layout in ("fwd", "rwd"):
        r = onepedal.simulate(CRUISE, overrides={"powertrain.layout": layout})
        sc, tr = r.scenario, r.trace
        v = sc.vehicle
        u = 20.0 / v.v_roll_eps
        T_cf = v.wheel_radius * (0.5 * v.rho * v.cd * v.area * 400.0 + v.f_roll * v.mass * v.g * u / np.sqrt(1 + u * u))
        assert tr["torque"][-1] == pytest.approx(T_cf, rel=1e-5), layout
        drive, free = ("slip_f", "slip_r") if layout == "fwd" else ("slip_r", "slip_f")
        assert tr[drive][-1] > 0.0 > tr[free][-1], layout
        out[layout] = tr
    assert out["fwd"]["Fz_f"][-1] == pytest.approx(out["rwd"]["Fz_f"][-1], rel=1e-6)  # the same car's loads


def test_the_loop_sees_the_driven_axle_as_f():
    """With ideal sensing the controller's 'f' wheel and load are the rear's where the rear is driven."""
    r = onepedal.simulate("rwd-accel-ice")
    tr = r.trace
    assert np.array_equal(tr["omega_f_meas"], tr["omega_r"])
    assert np.array_equal(tr["Fz_f_hat"], tr["Fz_r"])
    # FCTS's bound is the driven rear's: Fx_max = mu_usable F_zr
    np.testing.assert_allclose(tr["Fx_max"], r.scenario.controller.mu_usable * tr["Fz_r"], rtol=1e-12)


def test_accelerating_moves_load_onto_the_driven_rear():
    """2 m/s^2 asked on ice: FCTS holds the driven tire at mu_usable of its load; accelerating moves load from the
    front to the rear, so the rear-driven car accelerates harder than the front-driven one (Eqs 4-5)."""
    a = {}
    for layout in ("fwd", "rwd"):
        r = onepedal.simulate("rwd-accel-ice", overrides={"powertrain.layout": layout})
        tr, k = r.trace, r.trace["t"] > 3.0
        mu = np.abs(tr["mu_r"] if layout == "rwd" else tr["mu_f"])
        assert np.max(mu) <= 1.01 * r.scenario.controller.mu_usable
        a[layout] = float(np.mean(tr["a"][k]))
    assert a["rwd"] > 1.05 * a["fwd"], a


def test_rwd_liftoff_on_ice_raw_locks_the_rear_fcts_holds_it():
    """The lift-off regen brakes the rear: raw locks it; FCTS with the estimated friction keeps |slip_r| below the
    tire's peak slip and, with regen alone, decelerates within 10 % of what the rear's capacity allows."""
    peak = peak_slip(25.0, 1.5)
    raw = onepedal.simulate("rwd-liftoff-ice", controller="raw")
    assert raw.metrics["max_abs_slip_rear"] > 0.9 and raw.metrics["time_past_peak_slip"] > 5.0
    fcts = onepedal.simulate("rwd-liftoff-ice")
    assert fcts.metrics["max_abs_slip_rear"] < peak and fcts.metrics["time_past_peak_slip"] == 0.0
    regen = onepedal.simulate("rwd-liftoff-ice", overrides={"actuator.motor.brake_torque_max": 0.0})
    tr, sc = regen.trace, regen.scenario
    assert regen.metrics["max_abs_slip_rear"] < peak
    k = tr["t"] > 2.0  # after the lift-off and the estimate's convergence
    # what the rear's capacity allows: its usable friction mu_margin D F_zr plus the resistances (the free
    # front's rolling, the aero force), over the mass
    a_cap = -(sc.controller.mu_margin * sc.tire.D * tr["Fz_r"] - tr["Fx_f"] + tr["Fa"]) / sc.vehicle.mass
    ratio = float(np.mean(tr["a"][k]) / np.mean(a_cap[k]))
    assert abs(ratio - 1.0) <= 0.10, ratio  # measured: 1.001 (mu_hat within 1 % of the ice)


def test_the_unbounded_brake_balance_keeps_the_rear_below_the_front():
    """A law without a friction bound braking a rear-driven car with friction brakes on the front: the rear's
    adhesion utilisation 0.8 of the front's (ECE R13-H), so on a road that carries the braking the rear does
    not lock first."""
    sc = {"name": "brake", "mode": "speed", "initial": {"v0": 20.0}, "sim": {"t_end": 5.0},
          "controller": {"kind": "fc"}, "actuator": {"kind": "motor", "motor": {"brake_torque_max": 4000.0}},
          "reference": {"kind": "acceleration", "acceleration": {"segments": [{"start": 1.0, "end": 4.0,
                                                                              "value": -3.0}]}}}
    r = onepedal.simulate(sc, overrides=RWD)
    tr = r.trace
    k = (tr["t"] > 1.5) & (tr["t"] < 4.0)
    u_r, u_f = np.abs(tr["mu_r"][k]), np.abs(tr["mu_f"][k])
    assert np.all(u_r <= u_f * 1.05), (np.max(u_r / u_f))
    assert r.metrics["time_past_peak_slip"] == 0.0


def test_observer_gives_the_driven_rear_its_load():
    """The car's sensors and the observer on the rear-driven car: the model's load is the rear's (Eqs 4-5 with
    the transfer's sign turned), within 3 % over the paper's maneuver, as the front's is on the front-driven car."""
    errs = {}
    for layout in ("fwd", "rwd"):
        r = onepedal.simulate("paper-speed-sensors", overrides={"powertrain.layout": layout})
        tr = r.trace
        truth = tr["Fz_r"] if layout == "rwd" else tr["Fz_f"]
        errs[layout] = float(np.max(np.abs(tr["Fz_f_hat"] - truth) / truth))
        assert r.ok
    # measured: 2.0 % (rwd) and 2.5 % (fwd) at worst; the other axle's load is about 40 % away (lf 1.56 m,
    # lr 1.04 m: a 40/60 static split)
    assert errs["rwd"] < 0.03 and errs["rwd"] <= 1.2 * errs["fwd"], errs


@pytest.mark.parametrize("name", ["rwd-liftoff-ice", "rwd-accel-ice", "rwd-hill-start"])
def test_rear_driven_builtins_are_the_same_through_batch_and_cli(name, tmp_path):
    single = onepedal.simulate(name, trace=False)
    batch = onepedal.simulate_batch(name, {"vehicle.mass": [single.scenario.vehicle.mass]})
    for k, v in single.metrics.items():
        assert batch.metrics[k][0] == v, k
    from onepedal.cli import main
    assert main(["run", name, "--no-trace", "--out", str(tmp_path / "o")]) == 0
    got = json.loads((tmp_path / "o" / "metrics.json").read_text())
    for k, v in single.metrics.items():
        assert got["metrics"][k] == v if "metrics" in got else got[k] == v, k


def test_the_core_refuses_a_plant_and_an_actuator_that_disagree():
    """The plant's driven axle comes from the same key as the actuator's: a caller that gives them apart is
    refused by the core (status bad_input), never run with the wheels swapped."""
    c = compile_scenario(load_scenario("paper-speed", RWD), trace=False)
    pt = dict(c.powertrain, layout=0.0)
    out = _core.run(c.vehicle, pt, c.loop, c.config, c.profiles, c.x0, None)
    assert STATUS_NAMES[int(out["status"])] == "bad_input"


# --------------------------------------------------------------------------- all-wheel drive

AWD = {"powertrain.layout": "awd"}


def test_all_wheel_drive_is_the_actuators_two_motors():
    assert "drive_both" in caps("actuator", "torque-limit", {"T_max_Nm": 2500.0, "T_min_Nm": -2000.0,
                                                             "omega_max_radps": 200.0, "layout": 2,
                                                             "rear_scale": 1.5})
    c = compile_scenario(load_scenario("paper-speed", AWD), trace=False)
    assert c.powertrain["layout"] == 2.0 and len(c.x0) == _core.NX == 8


def test_cruise_torque_of_two_motors_is_the_closed_form_shared_by_the_loads():
    """At steady cruise the two motors together carry every resistance, T + T2 = r (F_a + f m g); the laws share the
    tire force by the axles' loads (equal utilisation), so each motor's torque is r mu F_z + its axle's rolling."""
    r = onepedal.simulate(CRUISE, overrides=AWD)
    sc, tr = r.scenario, r.trace
    v = sc.vehicle
    u = 20.0 / v.v_roll_eps
    s = u / np.sqrt(1 + u * u)
    T_cf = v.wheel_radius * (0.5 * v.rho * v.cd * v.area * 400.0 + v.f_roll * v.mass * v.g * s)
    T, T2 = tr["torque"][-1], tr["torque2"][-1]
    assert T + T2 == pytest.approx(T_cf, rel=1e-5)
    # equal utilisation: mu_f = mu_r (to the slip's rounding at this tiny force)
    assert tr["mu_f"][-1] == pytest.approx(tr["mu_r"][-1], rel=1e-3)
    assert tr["slip_f"][-1] > 0.0 and tr["slip_r"][-1] > 0.0  # both wheels drive


def test_awd_accelerates_on_ice_at_the_usable_friction_of_both_axles():
    """2 m/s^2 asked on D 0.15: FCTS with a motor on each axle reaches at least 90 % of mu_usable g net of the
    resistances (both tires at mu_usable), against the front-driven car's front-axle share."""
    a = {}
    for layout in ("fwd", "awd"):
        r = onepedal.simulate("awd-accel-ice", overrides={"powertrain.layout": layout})
        tr, sc = r.trace, r.scenario
        k = tr["t"] > 3.0
        a[layout] = float(np.mean(tr["a"][k]))
        if layout == "awd":
            net = sc.controller.mu_usable * sc.vehicle.g - float(np.mean(tr["Fa"][k])) / sc.vehicle.mass
            assert a["awd"] >= 0.9 * net, (a["awd"], net)
            assert np.max(np.abs(tr["mu_f"])) <= 1.01 * sc.controller.mu_usable
            assert np.max(np.abs(tr["mu_r"])) <= 1.01 * sc.controller.mu_usable
    assert a["awd"] > 2.5 * a["fwd"], a  # measured 1.28 against 0.40 m/s^2


def test_a_law_for_one_axle_has_its_request_shared_by_the_motors():
    """raw passes the driver's demand and leaves the rear to the actuator: the motors share it by their torque
    ranges, 1 : rear_motor_scale."""
    r = onepedal.simulate("rwd-liftoff-ice", controller="raw",
                          overrides={"powertrain.layout": "awd", "powertrain.rear_motor_scale": 1.5,
                                     "actuator.motor.brake_torque_max": 0.0})
    tr = r.trace
    k = (tr["t"] < 0.9) & (np.abs(tr["torque_request"]) > 10.0)  # cruising, within both motors' envelopes
    np.testing.assert_allclose(tr["torque_request2"][k], 1.5 * tr["torque_request"][k], rtol=1e-12)


ESTIMATED = {"controller.mu_source": "estimated", "controller.slip_feedback": "capacity",
             "estimator.friction.mu_prior": 0.5}


def test_the_friction_fit_reads_both_axles_with_a_motor_on_each():
    """awd-accel-ice with the friction estimator: both axles carry a force their inverters know; the fit finds the
    ice from the prior 0.5 and FCTS's bound then holds both tires at mu_usable."""
    r = onepedal.simulate("awd-accel-ice", overrides={**ESTIMATED, "estimator.kind": "friction"})
    tr, sc = r.trace, r.scenario
    k = tr["t"] >= 2.0
    assert np.max(np.abs(tr["mu_hat"][k] - 0.15)) <= 0.005  # measured 0.150 from t = 2 s
    assert r.metrics["time_past_peak_slip"] == 0.0
    assert max(r.metrics["peak_mu_front"], r.metrics["peak_mu_rear"]) <= 1.01 * sc.controller.mu_usable


@pytest.mark.parametrize("dt", [0.001, 0.002, 0.01, 0.02])
def test_the_observer_holds_the_speed_with_a_motor_on_each_axle(dt):
    """No wheel rolls free: the observer reads an axle's wheel only while it is lightly loaded and the accelerometer
    and GNSS carry the speed through the acceleration on ice. At every documented tick and three seeds the speed
    estimate stays within 0.25 m/s (measured at most 0.142), mu_hat within 0.04 of the road from t = 3 s (0.029),
    the tires past their peak slip at most 0.05 s (0.018)."""
    for seed in (0, 1, 2):
        over = {**ESTIMATED, "estimator.kind": "observer", "sensor.kind": "vehicle",
                "controller.sample_time": dt, "sensor.vehicle.seed": seed}
        r = onepedal.simulate("awd-accel-ice", overrides=over)
        m, tr = r.metrics, r.trace
        assert r.ok, (dt, seed, r.status)
        assert m["speed_estimate_max_abs_error"] <= 0.25, (dt, seed, m["speed_estimate_max_abs_error"])
        k = tr["t"] >= 3.0
        assert np.max(np.abs(tr["mu_hat"][k] - 0.15)) <= 0.04, (dt, seed)
        assert m["time_past_peak_slip"] <= 0.05, (dt, seed, m["time_past_peak_slip"])


def test_without_gnss_both_axles_driven_the_fit_holds_and_says_so():
    """Accelerating on ice with both axles driven and no GNSS, no wheel and no fix tells the speed: the filter's
    speed variance grows, the friction fit holds (mu_conf falls to 0: the estimate is not being confirmed) and the
    capacity slip feedback keeps the tires below their peak slip. The front-driven car's free rear keeps the fit
    confirmed."""
    over = {**ESTIMATED, "estimator.kind": "observer", "sensor.kind": "vehicle", "sensor.vehicle.gnss_rate": 0.0}
    awd = onepedal.simulate("awd-accel-ice", overrides=over)
    fwd = onepedal.simulate("awd-accel-ice", overrides={**over, "powertrain.layout": "fwd"})
    assert awd.trace["mu_conf"][-1] < 0.05 and fwd.trace["mu_conf"][-1] > 0.9  # measured 0.00 and 0.99
    assert awd.metrics["time_past_peak_slip"] == 0.0
    assert max(awd.metrics["max_abs_slip_front"], awd.metrics["max_abs_slip_rear"]) < 0.0693  # measured 0.055


def test_the_observer_with_the_powertrain_model_counts_both_motors():
    """estimator.observer.powertrain_model = true with a motor on each axle: the model's force is both hubs' (one
    hub's alone would read the other's force as a grade): the speed and the friction hold as without it."""
    over = {**ESTIMATED, "estimator.kind": "observer", "sensor.kind": "vehicle",
            "estimator.observer.powertrain_model": True}
    r = onepedal.simulate("awd-accel-ice", overrides=over)
    assert r.ok and r.metrics["speed_estimate_max_abs_error"] <= 0.25  # measured 0.078
    k = r.trace["t"] >= 3.0
    assert np.max(np.abs(r.trace["mu_hat"][k] - 0.15)) <= 0.04  # measured 0.011
    # the flat road reads nearly flat once the filter has settled (measured 0.019 rad; one hub's torque alone: 0.047)
    assert np.max(np.abs(r.trace["grade_hat"][r.trace["t"] >= 0.5])) < 0.03


def test_awd_with_the_car_sensors_through_batch_and_the_closed_loop_fmu(tmp_path):
    """The observer and the friction fit on both axles give the same numbers through simulate, simulate_batch
    (bit for bit) and the closed-loop FMU."""
    over = {**ESTIMATED, "estimator.kind": "observer", "sensor.kind": "vehicle"}
    single = onepedal.simulate("awd-accel-ice", overrides=over, trace=True)
    batch = onepedal.simulate_batch("awd-accel-ice", {"sensor.vehicle.seed": [0]}, overrides=over)
    for k, v in single.metrics.items():
        assert batch.metrics[k][0] == v or (np.isnan(v) and np.isnan(batch.metrics[k][0])), k
    fmpy = pytest.importorskip("fmpy")
    from onepedal import fmu as F
    p = F.export_fmu("closed-loop", tmp_path / "awd-obs.fmu", scenario="awd-accel-ice", overrides=over, fmi=3)
    last = fmpy.simulate_fmu(str(p), output_interval=0.01)[-1]
    for k, v in single.metrics.items():
        assert float(last[f"metrics.{k}"]) == pytest.approx(v, rel=1e-6, abs=1e-12), k


def test_awd_through_batch_cli_and_the_closed_loop_fmu(tmp_path):
    single = onepedal.simulate("awd-accel-ice", trace=True)
    batch = onepedal.simulate_batch("awd-accel-ice", {"tire.D": [0.15]})
    for k, v in single.metrics.items():
        assert batch.metrics[k][0] == v, k
    fmpy = pytest.importorskip("fmpy")
    from onepedal import fmu as F
    p = F.export_fmu("closed-loop", tmp_path / "awd.fmu", scenario="awd-accel-ice", fmi=3)
    res = fmpy.simulate_fmu(str(p), output_interval=0.01)
    last = res[-1]
    for k, v in single.metrics.items():
        got = float(last[f"metrics.{k}"])
        assert got == pytest.approx(v, rel=1e-6, abs=1e-12), k
    np.testing.assert_allclose(res["torque2"], single.trace["torque2"], rtol=1e-6, atol=1e-9)


def test_the_rear_regen_limit_keeps_a_law_without_friction_awareness_off_a_locked_rear():
    """actuator.motor.rear_regen_slip (off by default): raw's lift-off on ice with the rear driven and regen alone,
    whose regen locks the rear without it, keeps the rear wheel below the tire's peak slip once it is on, and
    recovers more (a locked wheel brakes less). The production rule reads no friction value, only the wheels'
    speeds: where the front's friction brakes lock the front too, the two run alike and it cannot tell (no ABS)."""
    regen = {"actuator.motor.brake_torque_max": 0.0}
    off = onepedal.simulate("rwd-liftoff-ice", controller="raw", overrides=regen, trace=False).metrics
    on = onepedal.simulate("rwd-liftoff-ice", controller="raw",
                           overrides={**regen, "actuator.motor.rear_regen_slip": 0.01}, trace=False).metrics
    assert off["max_abs_slip_rear"] > 0.9
    assert on["max_abs_slip_rear"] < 0.0693 and on["time_past_peak_slip"] == 0.0  # measured 0.030
    assert on["regen_energy"] > 2.0 * off["regen_energy"]  # measured 63.8 against 16.5 kJ
    # the front-driven car does not read it (a warning says so)
    r = onepedal.simulate("liftoff-ice", controller="raw", overrides={"actuator.motor.rear_regen_slip": 0.01},
                          trace=False)
    assert any("rear_regen_slip" in w and "has no effect" in w for w in r.warnings), r.warnings


def test_the_mpc_models_the_driven_axle_and_refuses_two_motors():
    """The MPC's prediction model has one driven axle: on the rear-driven car its load transfer turns sign (the
    driven rear gains load as the car accelerates) and its friction constraint holds the rear tire at mu_usable;
    a motor on each axle is not in its model and is refused."""
    pytest.importorskip("osqp")
    from onepedal.mpc import MPC
    with pytest.raises(ValueError, match="one driven axle"):
        MPC("awd-accel-ice")
    r = onepedal.simulate("rwd-accel-ice", controller="mpc", trace=False)
    assert r.ok and r.metrics["peak_mu_rear"] <= 1.01 * 0.135 and r.metrics["time_past_peak_slip"] == 0.0
    assert r.metrics["peak_mu_front"] < 0.05  # the free front only rolls
    # the bound's load transfer: the same knowledge, the rear driven against the front driven; accelerating, the
    # driven rear's capacity grows with the torque, the front's falls (Eqs 4-5)
    k = {"grade_rad": 0.0, "Fz_f_N": 6000.0, "Fx_r_N": -100.0, "Fa_N": 50.0, "a_mps2": 0.0}  # from a steady speed
    rwd, fwd = MPC("rwd-accel-ice"), MPC("rwd-accel-ice")
    fwd.c_lt = -rwd.c_lt  # the front-driven car's sign, the same car
    assert rwd.c_lt < 0.0
    _, lo_r, hi_r, _, _ = rwd.torque_bounds(k)
    _, lo_f, hi_f, _, _ = fwd.torque_bounds(k)
    assert hi_r > hi_f and lo_r > lo_f  # more drive and less braking where the driven axle gains load with a


def test_the_league_by_driven_axle_counts_the_driven_tires():
    """onepedal compare on a rear-driven scenario: FCTS respects the friction on the driven rear (its peak |mu_r| at
    mu_usable), FC does not (it spins the rear); the table has both axles' friction."""
    from onepedal.compare import compare
    res = compare(["rwd-accel-ice"], ["fcts", "fc"], progress=False)
    by = {r["controller"]: r for r in res.rows}
    assert by["fcts"]["respects_friction"] and not by["fc"]["respects_friction"]
    assert by["fcts"]["peak_mu_rear"] <= 1.01 * 0.135 and by["fcts"]["peak_mu_front"] < 0.05
