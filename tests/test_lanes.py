"""Runs side by side (core/include/onepedal/op_lanes.h): a batch advances its runs in groups of lanes, the plant's
right-hand side and step in SIMD lanes where the CPU has AVX2, the paper's loops and the metrics too; every number is
the scalar path's, bit for bit.

Every built-in as a batch of runs that differ (nine masses: a group of eight and a group of one), with the vector
kernel and with the scalar step in every lane, and each run against ``simulate``; the C test (tests/c/test_lanes.c)
covers the step control, the fallbacks and masking over random states.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import onepedal
from onepedal import _core

BUILTINS = list(onepedal.list_scenarios())
MASSES = [1200.0, 1250.0, 1346.0, 1350.0, 1400.0, 1450.0, 1500.0, 1550.0, 1600.0]


def _batch(name, simd):
    orig = _core.run_batch
    _core.run_batch = lambda *a, **k: orig(*a, simd=simd)
    try:
        return onepedal.simulate_batch(name, {"vehicle.mass": MASSES}, workers=1)
    finally:
        _core.run_batch = orig


def _same(a, b):
    return a == b or (math.isnan(a) and math.isnan(b))


@pytest.mark.parametrize("name", BUILTINS)
def test_a_batch_in_lanes_is_the_scalar_batch_and_each_single_run(name):
    vec, sca = _batch(name, True), _batch(name, False)
    for k in vec.metrics:
        assert np.array_equal(vec.metrics[k], sca.metrics[k], equal_nan=True), k
    assert np.array_equal(vec.status, sca.status)
    for i in (0, 2, 8):  # a lane of the first group, the paper's own mass, the second group's one lane
        r = onepedal.simulate(name, overrides={"vehicle.mass": MASSES[i]}, trace=False)
        for k, v in r.metrics.items():
            assert _same(vec.metrics[k][i], v), (name, i, k, vec.metrics[k][i], v)


def test_the_cpu_is_named_and_the_lanes_are_eight():
    assert _core.LANES == 8 and isinstance(_core.lanes_simd(), bool)


# The laws and options the loop in lanes takes (core/src/lanes_loop.c: FCTS, FC, the PID and pid-tc, their friction
# bounds, the friction estimator, the position laws, other ticks): a batch of nine is each single run, bit for bit.
LOOP_CASES = [
    ("paper-speed", "fc", {}),
    ("paper-speed", "pid", {}),
    ("paper-position", "fc", {"controller.friction_limit": "capacity"}),
    ("paper-position", "pid", {"controller.friction_limit": "capacity"}),
    ("paper-speed-wind", "fcts", {"controller.mu_source": "known"}),
    ("friction-step", "fcts", {"controller.sample_time": 0.001, "sim.t_end": 20.0}),
    ("cycle-udds", "pid", {"controller.sample_time": 0.02}),
    ("wind-gusts", "fcts", {"controller.fz_source": "static"}),
    ("friction-step", "pid-tc", {}),
    ("paper-speed-highmu", "pid-tc", {"controller.friction_limit": "capacity"}),
    ("ice-step-drive", "fc", {"controller.friction_limit": "capacity"}),  # the friction estimator's capacity
    ("ice-to-dry", "pid", {"controller.friction_limit": "capacity", "controller.mu_confidence_min": 0.9}),
]


@pytest.mark.parametrize("name,controller,over", LOOP_CASES)
def test_the_loops_in_lanes_are_the_single_runs(name, controller, over):
    b = onepedal.simulate_batch(name, {"vehicle.mass": MASSES}, controller=controller, overrides=over, workers=1)
    for i in range(len(MASSES)):
        r = onepedal.simulate(name, controller=controller, overrides={**over, "vehicle.mass": MASSES[i]}, trace=False)
        assert b.status[i] == r.status
        for k, v in r.metrics.items():
            assert _same(b.metrics[k][i], v), (name, controller, i, k, b.metrics[k][i], v)


def test_runs_that_share_the_road_with_their_own_grade_offset_are_the_single_runs():
    # the benchmark's batch shape: one road's signals, each run its own grade offset and start speed (a lane adds its
    # own offset to the signals its group evaluates once)
    off = [-3.0, -1.5, 0.0, 0.7, 2.2, 3.0, -0.4, 1.1, 2.9]
    v0 = [5.0, 7.5, 10.0, 12.5, 15.0, 6.0, 9.0, 11.0, 14.0]
    b = onepedal.simulate_batch("paper-speed", {"road.grade_offset": off, "initial.v0": v0}, workers=1)
    for i in range(len(off)):
        r = onepedal.simulate("paper-speed", overrides={"road.grade_offset": off[i], "initial.v0": v0[i]}, trace=False)
        assert b.status[i] == r.status
        for k, v in r.metrics.items():
            assert _same(b.metrics[k][i], v), (i, k, b.metrics[k][i], v)
