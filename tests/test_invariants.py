"""The physical invariants module (onepedal.invariants), `run --check` and the randomized campaign.

Named checks in the style of a maneuver suite: every built-in scenario under every controller holds
every invariant; a seeded campaign of random scenarios over the documented ranges holds them through
simulate and simulate_many; and each invariant, shown a run that breaks it, says so.
"""
from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

import onepedal
from onepedal import invariants
from onepedal.campaign import random_scenario, run_campaign
from onepedal.cli import EXIT_CHECK, EXIT_OK, main

TRACKING = ("fcts", "fc", "pid", "pid-tc", "smc")


def _builtins():
    out = []
    for name in onepedal.list_scenarios():
        sc = onepedal.load_scenario(name)
        ctls = ("fcts", "raw") if sc.driver.kind == "pedal-map" else (
            (sc.controller.kind,) if sc.driver.kind != "reference" else TRACKING)
        out += [(name, c) for c in ctls]
    return out


@pytest.mark.parametrize("name,controller", _builtins(), ids=[f"{n}-{c}" for n, c in _builtins()])
def test_builtin_holds_every_invariant(name, controller):
    r = onepedal.simulate(name, controller=controller)
    rep = onepedal.check(r)
    assert rep.ok, rep.violations
    assert {"finite", "mu_within_road", "metrics_match_trace", "x_is_integral_of_v"} <= set(rep.checked)


def test_campaign_through_simulate_holds_every_invariant():
    """300 seeded random scenarios (ticks 1-20 ms, sensors, estimators, friction steps, grades, masses,
    references, pedal drivers, controllers, actuators): no invariant violated, none refused."""
    res = run_campaign(300, seed=11, progress=False)
    assert res.refused == 0, res.refusals
    assert res.counts == {}, {k: v[:1] for k, v in res.examples.items()}
    assert res.status == {"ok": 300}
    # the campaign reaches every invariant, the conditional ones included
    assert all(res.checked.get(name, 0) > 0 for name in invariants.INVARIANTS), res.checked


def test_campaign_through_the_batch_is_the_same():
    """The same scenarios through simulate_many: the same metrics and the same (empty) violations."""
    a = run_campaign(60, seed=5, progress=False)
    b = run_campaign(60, seed=5, batch=True, progress=False)
    assert a.counts == b.counts == {} and a.checked == b.checked and a.status == b.status
    rng = np.random.default_rng(5)
    d = random_scenario(rng)
    single = onepedal.simulate(d)
    many = onepedal.simulate_many([d])
    for k, v in single.metrics.items():
        assert many.metrics[k][0] == v or (np.isnan(v) and np.isnan(many.metrics[k][0])), k


def test_campaign_is_seeded():
    r1, r2 = np.random.default_rng(3), np.random.default_rng(3)
    assert [random_scenario(r1) for _ in range(20)] == [random_scenario(r2) for _ in range(20)]


# --------------------------------------------------------------------------- each invariant can fail

def _broken(r, **trace):
    tr = {k: v.copy() for k, v in r.trace.items()}
    for k, f in trace.items():
        tr[k] = f(tr[k])
    return dataclasses.replace(r, trace=tr)


@pytest.fixture(scope="module")
def speed_run():
    return onepedal.simulate("paper-speed")


def test_finite_sees_a_nan(speed_run):
    bad = _broken(speed_run, v=lambda a: np.where(np.arange(len(a)) == 5, np.nan, a))
    assert "finite" in onepedal.check(bad).violations


def test_x_integral_sees_a_drift(speed_run):
    """x drifting 0.5 m from the integral of v over the run (4e-5 m a tick, as the rectangle rule on v errs
    by dt^2 a / 2 at 1 m/s^2); the bound is the integrator's own (sim.tol 1e-4: about 1e-5 m a tick)."""
    bad = _broken(speed_run, x=lambda a: a + 0.5 * np.arange(len(a)) / len(a))
    assert "x_is_integral_of_v" in onepedal.check(bad).violations


def test_x_ref_integral_sees_a_rectangle_rule(speed_run):
    """x_ref integrated by the rectangle rule (a mutant of the reference's integration)."""
    dt = speed_run.scenario.controller.sample_time
    vr = speed_run.trace["v_ref"]
    bad = _broken(speed_run, x_ref=lambda a: a[0] + np.concatenate([[0.0], np.cumsum(vr[:-1] * dt)]))
    assert "x_ref_is_integral_of_v_ref" in onepedal.check(bad).violations


def test_mu_within_road_sees_a_tire_beyond_its_peak(speed_run):
    bad = _broken(speed_run, mu_f=lambda a: a * 1.2)
    assert "mu_within_road" in onepedal.check(bad).violations


def test_law_bound_sees_a_command_beyond_fx_max(speed_run):
    bad = _broken(speed_run, Fx_f_cmd=lambda a: a * 1.01)
    assert "law_bound" in onepedal.check(bad).violations


def test_released_pedal_sees_a_drive():
    r = onepedal.simulate("liftoff-ice")
    assert onepedal.check(r).ok
    late = r.trace["t"] > 3.0
    bad = _broken(r, Fx_f_cmd=lambda a: np.where(late, 200.0, a), torque_request=lambda a: np.where(late, 60.0, a))
    assert "released_pedal_never_drives" in onepedal.check(bad).violations
    # a torque that spins a locked wheel back up with no tire force asked (Fx_f_cmd 0) is not driving
    spin = _broken(r, Fx_f_cmd=lambda a: np.where(late, 0.0, a), torque_request=lambda a: np.where(late, 60.0, a))
    assert "released_pedal_never_drives" not in onepedal.check(spin).violations


def test_peak_slip_time_sees_a_long_spin():
    r = onepedal.simulate("ice-step-drive")
    assert r.controller == "fcts" and onepedal.check(r).ok
    bad = dataclasses.replace(r, metrics=dict(r.metrics, time_past_peak_slip=2.0))
    v = onepedal.check(bad).violations
    assert "peak_slip_time_per_friction_change" in v


@pytest.mark.parametrize("metric,factor", [("torque_rate_rms", 1.055), ("tracking_error_integral", 1.001),
                                           ("position_estimate_max_abs_error", 1.5),
                                           ("speed_estimate_max_abs_error", 1.5), ("initial_error", 2.0)])
def test_metrics_match_trace_sees_a_wrong_metric(metric, factor):
    """torque_rate_rms 5.5 % off (the rectangle rule instead of the trapezoid: a mutant no test caught
    before, when the trace had no dT/dt column) and the other integrals and estimates' errors."""
    r = onepedal.simulate("paper-position-sensors", overrides={"sim.t_end": 20.0, "initial.v0": 10.0})
    M = dict(r.metrics)
    M[metric] = M[metric] * factor if M[metric] != 0 else 0.1
    assert "metrics_match_trace" in onepedal.check(dataclasses.replace(r, metrics=M)).violations


def test_unknown_invariant_is_refused(speed_run):
    with pytest.raises(KeyError, match="no invariant 'nope'; known: finite"):
        onepedal.check(speed_run, ["nope"])


def test_decimated_trace_skips_the_trace_invariants():
    r = onepedal.simulate("paper-speed", overrides={"sim.trace_every": 10})
    rep = onepedal.check(r)
    assert rep.ok and "metrics_match_trace" in rep.skipped and "x_is_integral_of_v" in rep.skipped


# --------------------------------------------------------------------------- run --check

def test_cli_check_reports_every_invariant(tmp_path, capsys):
    code = main(["run", "paper-speed", "--check", "--no-trace", "--out", str(tmp_path / "o"), "-q"])
    err = capsys.readouterr().err
    assert code == EXIT_OK
    for name in invariants.INVARIANTS:
        assert f"check: {name}:" in err
    assert not (tmp_path / "o" / "trace.csv").exists()  # --no-trace: checked in memory, not written


def test_cli_check_exits_4_on_a_violation(tmp_path, capsys, monkeypatch):
    broken = dict(invariants.INVARIANTS)
    broken["always"] = invariants.Invariant("always", "a test invariant that never holds", lambda r: ["it broke"])
    monkeypatch.setattr(invariants, "INVARIANTS", broken)
    code = main(["run", "paper-speed", "--check", "--out", str(tmp_path / "o"), "-q", "--set", "sim.t_end=2"])
    err = capsys.readouterr().err
    assert code == EXIT_CHECK == 4
    assert "check: always: VIOLATED: it broke" in err and "1 invariant violated" in err
    assert (tmp_path / "o" / "metrics.json").exists()  # the results are written all the same
