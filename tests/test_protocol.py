"""Controllers written in Python (onepedal.protocol): the C loop calls them every tick; a law written
both ways gives the same numbers."""
from __future__ import annotations

import math

import numpy as np
import pytest

import onepedal
from onepedal.protocol import PyFC, PythonController
from onepedal.scenario import load_scenario
from onepedal.stages import stage_params


def _pyfc(name, overrides=None):
    return PyFC(stage_params(load_scenario(name, overrides), "controller", "fc"))


@pytest.mark.parametrize("name", ["paper-speed", "hill-start-hold", "cycle-udds", "ice-step-drive"])
def test_the_paper_fc_written_in_python_gives_the_c_stages_numbers(name):
    """Every metric and every trace column bit for bit (the same operations in the same order)."""
    py = onepedal.simulate(name, controller=_pyfc(name))
    c = onepedal.simulate(name, controller="fc")
    assert py.controller == "python:PyFC" and py.status == c.status
    assert py.metrics == c.metrics
    for col in c.trace:
        np.testing.assert_array_equal(py.trace[col], c.trace[col], err_msg=col)


def test_with_the_vehicle_sensors_too():
    o = {"sensor.kind": "vehicle", "estimator.kind": "observer", "sim.t_end": 30.0}
    py = onepedal.simulate("paper-speed", controller=_pyfc("paper-speed", o), overrides=o, trace=False)
    c = onepedal.simulate("paper-speed", controller="fc", overrides=o, trace=False)
    assert py.metrics == c.metrics


class _Counting:
    def __init__(self):
        self.resets, self.steps, self.seen = 0, 0, None

    def reset(self):
        self.resets += 1
        self.steps = 0

    def step(self, inputs):
        self.steps += 1
        self.seen = dict(inputs)
        return {"T_req_Nm": 0.0}


def test_reset_before_every_run_and_a_step_per_tick():
    ctl = _Counting()
    assert isinstance(ctl, PythonController)
    for _ in range(2):
        r = onepedal.simulate("paper-speed", controller=ctl, overrides={"sim.t_end": 2.0}, trace=False)
        assert r.ok and ctl.steps == 201
    assert ctl.resets == 2
    keys = {"t_s", "x_m", "v_mps", "omega_f_radps", "omega_r_radps", "a_mps2", "T_hub_Nm", "grade_rad", "Fa_N",
            "Fx_r_N", "Fz_f_N", "mu_peak", "T_brake_r_Nm", "T_hub_r_Nm", "Fz_r_N", "kappa_1pm",
            "Fy_f_N", "Fy_r_N", "mu_hat", "mu_conf", "x_ref_m",
            "v_ref_mps", "a_ref_mps2",
            "T_applied_Nm", "dt_s", "demand", "T_dem_Nm", "brake_rear"}
    assert set(ctl.seen) == keys and ctl.seen["demand"] is False and math.isnan(ctl.seen["T_dem_Nm"])


class _Raising(_Counting):
    def step(self, inputs):
        if inputs["t_s"] > 0.5:
            raise ValueError("my law broke at t > 0.5 s")
        return {"T_req_Nm": 0.0}


class _NoTorque(_Counting):
    def step(self, inputs):
        return {"torque": 1.0}


def test_errors_of_a_python_law_are_raised_not_swallowed():
    with pytest.raises(RuntimeError, match="my law broke at t > 0.5 s"):
        onepedal.simulate("paper-speed", controller=_Raising(), overrides={"sim.t_end": 2.0})
    with pytest.raises(RuntimeError, match="T_req_Nm"):
        onepedal.simulate("paper-speed", controller=_NoTorque(), overrides={"sim.t_end": 2.0})
    with pytest.raises(TypeError, match="reset"):
        onepedal.simulate("paper-speed", controller=object())


def test_batches_refuse_a_python_controller_with_a_reason():
    with pytest.raises(TypeError, match="runs through onepedal.simulate"):
        onepedal.simulate_batch("paper-speed", {"tire.D": [0.5, 0.6]}, controller=_Counting())
    with pytest.raises(TypeError, match="runs through onepedal.simulate"):
        onepedal.simulate_many(["paper-speed"], controller=_Counting())


@pytest.mark.parametrize("name", ["paper-speed", "brake-wet-motor"])
def test_the_friction_limit_holds_a_python_law_as_it_holds_the_c_stage(name):
    """controller.friction_limit = "capacity" for a law written in Python: the core treats its torque as a
    demand and arbitrates it within the capacity FCTS uses; the paper's FC written in Python then gives the C
    stage's FC with the friction limit (the same bound, the rear's braking shared the same way), to the
    rounding of the inverse dynamics' two directions."""
    o = {"controller.friction_limit": "capacity"}
    py = onepedal.simulate(name, controller=_pyfc(name, o), overrides=o)
    c = onepedal.simulate(name, controller="fc", overrides=o)
    assert py.ok and c.ok
    mp, mc = py.metrics, c.metrics
    for k in ("tracking_error_integral", "peak_mu_front", "max_abs_slip_rear", "brake_energy"):
        assert mp[k] == pytest.approx(mc[k], rel=1e-6, abs=1e-9), k
    # and it holds: abs(mu_f) within the one tolerance of mu_usable (FC without the limit spins on paper-speed)
    assert mp["time_above_mu_usable"] <= 0.1
    free = onepedal.simulate(name, controller=_pyfc(name, {}), trace=False).metrics
    if name == "paper-speed":
        assert free["time_past_peak_slip"] > 10.0


def test_the_mpc_takes_the_friction_limit():
    """The MPC (a Python law) with the friction limit on the first 25 s of paper-speed: within the capacity, the
    law_bound invariant holds (its command never beyond Fx_max)."""
    from onepedal.invariants import check

    o = {"controller.friction_limit": "capacity", "sim.t_end": 25.0}
    r = onepedal.simulate("paper-speed", controller="mpc", overrides=o)
    rep = check(r)
    assert r.ok and rep.ok and "law_bound" in rep.checked
    assert r.metrics["peak_mu_front"] <= 0.45 * 1.01
