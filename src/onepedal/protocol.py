"""Controllers written in Python: the protocol, and the paper's FC written in it.

A Python controller is any object with ``reset()`` and ``step(inputs) -> dict``, given to
``onepedal.simulate(scenario, controller=obj)``. The C core runs the plant, the sensor, estimator, driver
and actuator stages as usual and calls ``step`` once per controller tick (the slower path, for
prototyping a law before it is written as a C stage: docs/extending.md measures its cost per tick).

``inputs`` has the knowledge channels (``t_s``, ``x_m``, ``v_mps``, ``omega_f_radps``, ``omega_r_radps``,
``a_mps2``, ``T_hub_Nm``, ``grade_rad``, ``Fa_N``, ``Fx_r_N``, ``Fz_f_N``, ``mu_peak``, ``T_brake_r_Nm``, ``T_hub_r_Nm``, ``Fz_r_N``, ``kappa_1pm``
(the path's curvature), ``Fy_f_N``, ``Fy_r_N`` (the lateral forces), ``mu_hat``,
``mu_conf``: what the estimator says, NaN where it says nothing), the reference ``x_ref_m``,
``v_ref_mps``, ``a_ref_mps2``, ``T_applied_Nm`` (the torque the actuator applied over the previous tick),
``dt_s``, a driver's ``demand`` (bool) and ``T_dem_Nm``, and ``brake_rear`` (bool: the actuator can brake the
rear axle with friction brakes). ``step`` returns ``T_req_Nm`` and, where the law has them, the rear friction
brakes' request ``T_rear_Nm`` (<= 0; default 0: the driven axle only) and the rear axle's bound ``Fmax_r_N``
(default NaN), and the diagnostics ``Fxf_cmd_N``, ``Fmax_N``, ``F_N``, ``gain_N``, ``error`` (its tracking
error, trace column ``error_known``) and ``saturated`` (bool); the missing ones are NaN (0 for
``saturated``). An exception stops the run and is raised from ``simulate``.

With ``controller.friction_limit = "capacity"`` the core holds the law's request within the capacity FCTS
uses (``controller.mu_source``, ``controller.mu_usable``, ``controller.slip_feedback``), as FCTS arbitrates a
driver's demand: the front's force within mu F_zf, braking beyond it asked of the rear friction brakes. The
law's ``T_applied_Nm`` at the next tick is the held request, so its anti-windup sees the limit.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Protocol, runtime_checkable

from ._core import tanh as _tanh  # the C laws' tanh (op_tanh.h): their numbers on every platform

__all__ = ["PythonController", "PyFC"]


@runtime_checkable
class PythonController(Protocol):
    """What ``simulate(..., controller=obj)`` calls: ``reset()`` before the run, ``step(inputs)`` every tick.

    A protocol (``typing.Protocol``): any object with these two methods is one; there is nothing to
    subclass or construct.
    """

    def reset(self) -> None:
        """Forget the state of a previous run (called once before the first tick)."""
        ...

    def step(self, inputs: Mapping[str, Any]) -> Mapping[str, Any]:
        """Compute this tick's request.

        Parameters
        ----------
        inputs : Mapping[str, Any]
            What the controller knows this tick: the knowledge channels, the reference, ``dt_s`` and a
            driver's demand (the module docstring lists them).

        Returns
        -------
        Mapping[str, Any]
            ``T_req_Nm`` [N m] and, where the law has them, the diagnostics (the module docstring).
        """
        ...


class PyFC:
    """The paper's FC (Eqs 12, 17 and the inverse dynamics of Eq. 3, speed mode), written in Python
    operation for operation as core/src/fc.c and control.c, so that it gives the C stage's results
    exactly: the check that the protocol passes what a C stage gets.

    Parameters
    ----------
    params : Mapping
        The `fc` stage's fields as the core gets them (``onepedal.stages.stage_params(sc, "controller", "fc")``).
    """

    def __init__(self, params: Mapping[str, float]):
        if int(params["mode"]) != 0:
            raise ValueError("PyFC is the speed law (mode = 'speed')")
        if int(params["fz_source"]) != 0:
            raise ValueError("PyFC reads the estimator's front load (controller.fz_source = 'ideal')")
        self.p = dict(params)
        self.reset()

    def reset(self) -> None:
        """Forget the cached grade (as ``op_grade_cache_reset``)."""
        self._grade, self._sin, self._cos = 0.0, 0.0, 1.0  # op_grade_cache_reset

    def step(self, inputs: Mapping[str, Any]) -> dict:
        """FC's request for this tick (Eqs 12, 17, 3), as the C stage computes it.

        Parameters
        ----------
        inputs : Mapping[str, Any]
            The protocol's channels (the module docstring).

        Returns
        -------
        dict
            ``T_req_Nm``, ``Fxf_cmd_N``, ``F_N``, ``gain_N``, ``error``, ``saturated``.
        """
        p, k = self.p, inputs
        m, g, r = p["m_kg"], p["g_mps2"], p["r_w_m"]
        if k["grade_rad"] != self._grade:  # op_grade_cache_update
            self._grade = k["grade_rad"]
            self._sin, self._cos = math.sin(self._grade), math.cos(self._grade)
        ev = k["v_mps"] - k["v_ref_mps"]
        F = -k["Fx_r_N"] + k["Fa_N"] + m * g * self._sin + m * k["a_ref_mps2"]  # Eq. 17
        gain = m * p["K_mps2"]
        Fxf = F - gain * _tanh(ev / p["e_scale"])  # Eq. 12
        a = k["a_ref_mps2"] + (Fxf - F) / m
        u = r * k["omega_f_radps"] / p["v_roll_eps_mps"]
        s = u / math.sqrt(1.0 + u * u)
        T = p["J_w_kgm2"] * a / r + r * Fxf + r * p["f_roll"] * k["Fz_f_N"] * self._cos * s  # Eq. 3
        return {"T_req_Nm": T, "Fxf_cmd_N": Fxf, "F_N": F, "gain_N": gain, "error": ev, "saturated": False}
