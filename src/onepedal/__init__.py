"""onepedal: friction-aware longitudinal control of electric vehicles.

The paper's 3-DOF EV model, FCTS controllers and FC baseline in a C99 core,
driven from Python one bulk call per simulation.
"""
from .scenario import ScenarioError, list_scenarios, load_scenario
from .schema import Scenario
from . import simulate as _simulate
from . import stages as _stages
from .simulate import Result, load_result, simulate
from .batch import BatchResult, load_batch, simulate_batch, simulate_many
from .store import ResultError
from . import invariants
from .invariants import check

#: Metrics of every run, as (name, unit, description), in the C core's order (op_sim.h).
METRICS = _simulate.METRICS
#: Columns of every trace, as (name, unit, description), in the C core's order (op_sim.h).
TRACE_COLUMNS = _simulate.TRACE_COLUMNS
#: Registered stages: role (sensor, estimator, controller, actuator, driver) -> name -> Stage.
STAGES = _stages.REGISTRY

__version__ = "0.1.0"

#: Registered controllers: name -> one-line summary (from the core's registry, op_loop.h).
CONTROLLERS = {name: st.summary for name, st in STAGES["controller"].items()}

__all__ = ["simulate", "simulate_batch", "simulate_many", "BatchResult", "Result", "load_result", "load_batch",
           "ResultError", "Scenario", "ScenarioError", "load_scenario", "list_scenarios", "CONTROLLERS", "STAGES",
           "METRICS", "TRACE_COLUMNS", "check", "__version__"]
