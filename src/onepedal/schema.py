"""Scenario schema: the one source of truth for every scenario key.

Every physical parameter carries a unit, a default with its source (paper
table, paper text, or "assumption: why"), a valid range and a description.
The validation (:mod:`onepedal.scenario`) and the reference page
``docs/scenarios.md`` (:func:`onepedal.docs.scenario_reference`) are both
generated from the models below.
"""
from __future__ import annotations

import difflib
import json
import math
import sys
from importlib.resources import files
from pathlib import Path
from typing import Any, ClassVar, Dict, List, Literal, Optional, Tuple

from pydantic import (BaseModel, ConfigDict, Field, PrivateAttr, ValidationInfo, create_model, field_validator,
                      model_validator)
from pydantic_core import PydanticCustomError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from .cycles import CYCLES
from .stages import DEFAULT_KIND_SOURCES, DEFAULT_KINDS, ROLES as STAGE_ROLES, Field as StageField, kind_description, \
    REGISTRY, kinds_giving, loop_params, loop_problems, owned_fields, names as stage_names, resolve_key, values

__all__ = [
    "Scenario",
    "Vehicle",
    "Tire",
    "Powertrain",
    "Controller",
    "Sensor",
    "Estimator",
    "Actuator",
    "Initial",
    "Sim",
    "Reference",
    "Road",
    "Wind",
    "Segment",
    "AccelProfile",
    "SpeedProfile",
    "GradeProfile",
    "FrictionProfile",
    "WindProfile",
    "AeroFactorProfile",
    "PROFILE_MODELS",
    "param_meta",
    "model_at",
    "MOVED_KEYS",
    "moved_text",
    "CROSS_KEY_RULES",
    "range_text",
    "MAX_STEPS",
    "MAX_TRACE_ROWS",
    "MAX_SEGMENTS",
]


#: Largest number of controller ticks of one run (guards absurd durations and the memory of the
#: sampled profiles: about 8 arrays of 8 bytes per tick, 640 MB at the limit).
MAX_STEPS = 10_000_000


def P(default: Any, unit: str, lo: float | None, hi: float | None, source: str, desc: str,
      *, lo_open: bool = False, hi_open: bool = False) -> Any:
    """Declare a physical parameter.

    Parameters
    ----------
    default : float
        Default value, in ``unit``.
    unit : str
        SI unit of the value (``-`` for dimensionless).
    lo, hi : float or None
        Valid range; ``None`` means unbounded on that side.
    source : str
        Where the default comes from: ``Table 1``, ``paper Sec. 4`` or
        ``assumption: <why>``.
    desc : str
        One-line description.
    lo_open, hi_open : bool
        Whether the bound itself is excluded.
    """
    # strict: a string ("1.5", "true") or a boolean is refused for a number (no silent coercion)
    return Field(default, description=desc, strict=True, json_schema_extra={
        "unit": unit, "lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open, "source": source})


def Key(default: Any, source: str, desc: str, **kw: Any) -> Any:
    """Declare a non-numeric key (choice, flag, name or path): default, its source, description.

    Pass ``strict=True`` for a flag, a string or a number (a number is then not a
    string, and ``"true"`` or ``1`` is not a boolean); choices (``Literal``) match exactly anyway.
    """
    return Field(default, description=desc, json_schema_extra={"source": source}, **kw)


def StrictKey(default: Any, source: str, desc: str, **kw: Any) -> Any:
    """:func:`Key` with strict types (flags, strings, numbers whose unit comes from elsewhere)."""
    return Key(default, source, desc, strict=True, **kw)


def T(model: type, desc: str) -> Any:
    """Declare a sub-table (its keys carry their own metadata)."""
    return Field(default_factory=model, description=desc, json_schema_extra={"source": "table"})


def range_text(meta: dict) -> str:
    """Human-readable interval of a parameter, such as ``(0, 1e5] kg``."""
    lo, hi = meta.get("lo"), meta.get("hi")
    left = "(" if (lo is None or meta.get("lo_open")) else "["
    right = ")" if (hi is None or meta.get("hi_open")) else "]"
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    unit = meta.get("unit", "")
    return f"{left}{lo_s}, {hi_s}{right}" + (f" {unit}" if unit and unit != "-" else "")


def check_range(value: float, meta: dict) -> None:
    if isinstance(value, bool):
        raise ValueError(f"expected a number in {range_text(meta)}, got a boolean")
    try:
        value = float(value)
    except OverflowError:  # an integer beyond the float range
        raise ValueError(f"{str(value)[:20]}... is outside the allowed range {range_text(meta)}") from None
    if not math.isfinite(value):
        raise ValueError(f"must be a finite number in {range_text(meta)}, got {value}")
    lo, hi = meta.get("lo"), meta.get("hi")
    bad = False
    if lo is not None:
        bad |= value <= lo if meta.get("lo_open") else value < lo
    if hi is not None:
        bad |= value >= hi if meta.get("hi_open") else value > hi
    if bad:
        raise ValueError(f"{value:g} is outside the allowed range {range_text(meta)}")


class _Base(BaseModel):
    # allow_inf_nan: nan and inf are let through so that the range check names them;
    # populate_by_name is off so that only the documented key ('from', not 'from_') is accepted
    model_config = ConfigDict(extra="forbid", allow_inf_nan=True, validate_default=False,
                              populate_by_name=False)

    @field_validator("*", mode="after")
    @classmethod
    def _physical_range(cls, v: Any, info: ValidationInfo) -> Any:
        field = cls.model_fields.get(info.field_name)
        meta = field.json_schema_extra if field is not None else None
        if isinstance(meta, dict) and "unit" in meta and isinstance(v, (int, float)) and not isinstance(v, bool):
            check_range(v, meta)
        return v


def model_at(key: str, root: Optional[type] = None) -> Tuple[type, str]:
    """``(model, name)`` that holds a dotted key (``controller.pid-tc.kp``: the stage table's model and ``kp``).

    Raises
    ------
    KeyError
        A part that is not a table of the schema.
    """
    model, parts = root if root is not None else Scenario, key.split(".")
    for p in parts[:-1]:
        f = model.model_fields.get(p.replace("-", "_"))  # [controller.pid-tc]: the field pid_tc, alias pid-tc
        if f is None or not (isinstance(f.annotation, type) and issubclass(f.annotation, BaseModel)):
            raise KeyError(key)
        model = f.annotation
    return model, parts[-1]


def param_meta(model: type[BaseModel], name: str) -> dict:
    """Return the unit/range/source metadata of a field (empty if none)."""
    field = model.model_fields[name]
    meta = field.json_schema_extra
    return dict(meta) if isinstance(meta, dict) else {}


# --------------------------------------------------------------------------- blocks

#: Vehicle presets (src/onepedal/data/vehicles.toml): name -> {"description", "keys": {dotted key: {"value",
#: "source"}}, "published": the consumption figure to compare with}. The one list of presets.
PRESETS: Dict[str, dict] = tomllib.loads((files("onepedal") / "data" / "vehicles.toml").read_text(encoding="utf-8"))


class Vehicle(_Base):
    """Vehicle body and wheels (Table 1)."""

    preset: Literal[tuple(PRESETS)] = Key(  # type: ignore[valid-type]
        "paper", "convention: the paper's car (Table 1), whose values are every key's default",
        "vehicle preset: the scenario's keys default to the preset's, each still overridable (onepedal list; "
        "docs/scenarios.md, vehicle presets)")

    mass: float = P(1346.0, "kg", 0.0, 1e5, "Table 1", "vehicle mass m", lo_open=True)
    lf: float = P(1.56, "m", 0.0, 10.0, "Table 1 (front carries 40%, see docs/paper-notes.md 9)",
                  "CG to front axle l_f", lo_open=True)
    lr: float = P(1.04, "m", 0.0, 10.0, "Table 1 (see docs/paper-notes.md 9)", "CG to rear axle l_r", lo_open=True)
    h_cg: float = P(0.5, "m", 0.0, 5.0, "Table 1", "CG height h_CG")
    h_a: float = P(1.39, "m", 0.0, 10.0, "Table 1", "height of the aero force h_a")
    cd: float = P(0.335, "-", 0.0, 3.0, "Table 1", "drag coefficient C_d")
    area: float = P(2.0, "m^2", 0.0, 20.0, "Table 1", "frontal area A_F", lo_open=True)
    rho: float = P(1.225, "kg/m^3", 0.0, 2.0, "Table 1", "air density rho", lo_open=True)
    g: float = P(9.81, "m/s^2", 0.0, 30.0, "assumption: the usual 9.81 of vehicle-dynamics texts; the paper does not state it",
                 "gravitational acceleration", lo_open=True)
    wheel_radius: float = P(0.282, "m", 0.05, 2.0, "Table 1", "effective wheel radius r_w")
    wheel_inertia: float = P(3.264, "kg*m^2", 0.0, 100.0,
                             "Table 1, read as the inertia of one axle as Eq. 3 is written per axle (docs/paper-notes.md 5)",
                             "rotational inertia J_w of one axle (both wheels)", lo_open=True)
    f_roll: float = P(0.015, "-", 0.0, 0.1, "Table 1 ('f_r', docs/paper-notes.md 10)", "rolling resistance coefficient")
    v_roll_eps: float = P(0.1, "m/s", 0.0, 5.0,
                          "assumption: rolling resistance fades to zero over walking pace so it opposes rotation and vanishes smoothly at rest (docs/paper-notes.md 4)",
                          "fade speed of the rolling resistance through standstill", lo_open=True)
    brake_stick_speed: float = P(1e-3, "m/s", 0.0, 0.1,
                                 "assumption: Coulomb friction of the brakes regularised over 1 mm/s of rim speed, so a "
                                 "holding brake lets its wheel turn at under 1 mm/s (docs/model.md, friction brakes)",
                                 "rim speed over which a friction brake's torque reaches its full value through standstill",
                                 lo_open=True)


class Tire(_Base):
    """Magic Formula tire, the same on both axles (Table 1)."""

    B: float = P(25.0, "-", 0.0, 100.0, "Table 1", "stiffness factor B", lo_open=True)
    C: float = P(1.5, "-", 0.0, 2.0, "Table 1", "shape factor C (C > 2 makes mu change sign)", lo_open=True)
    D: float = P(0.5, "-", 0.0, 1.5, "Table 1 (low-friction road, paper Sec. 4)",
                 "peak friction coefficient D", lo_open=True)
    v_slip_eps: float = P(0.1, "m/s", 0.0, 2.0,
                          "assumption: slip denominator floor well below driving speeds (1.3e-5 relative effect at 20 m/s) that keeps slip finite through a stop (docs/paper-notes.md 3)",
                          "regularisation speed of the slip definition", lo_open=True)

# --------------------------------------------------------------------------- stage sections

def _stage_field(f: "StageField") -> Tuple[Any, Any]:
    """The pydantic (annotation, field) of a stage row that owns its key: its type, default, source, unit, range."""
    if f.choices == ("false", "true"):
        return bool, StrictKey(bool(f.default), f.source, f.desc)
    if f.choices:
        return Literal[f.choices], Key(f.choices[int(f.default)], f.source, f.desc)  # type: ignore[valid-type]
    if f.type == "int":
        return int, P(int(f.default), f.unit, f.lo, f.hi, f.source, f.desc, lo_open=f.lo_open, hi_open=f.hi_open)
    return float, P(float(f.default), f.unit, f.lo, f.hi, f.source, f.desc, lo_open=f.lo_open, hi_open=f.hi_open)


def _stage_section(section: str, base: type) -> type:
    """A scenario section: ``base``'s own keys, the role's ``kind`` and every key a stage row owns.

    The keys, units, ranges, defaults, sources and descriptions come from the C field tables
    (``onepedal.stages.owned_fields``, in registry order): this module restates none of them.
    """
    fields: Dict[str, Any] = {}
    if section in STAGE_ROLES:
        choices = tuple(stage_names(section))
        fields["kind"] = (Literal[choices], Key(DEFAULT_KINDS[section], DEFAULT_KIND_SOURCES[section],  # type: ignore[valid-type]
                                                kind_description(section)))
    fields.update({name: (f.annotation, f) for name, f in base.model_fields.items()})
    tables: Dict[str, Dict[str, Any]] = {}
    for key, f in owned_fields(section).items():
        rest = key.split(".", 1)[1]
        if "." in rest:  # a stage's own key: in its table [section.stage]
            table, name = rest.split(".", 1)
            tables.setdefault(table, {})[name] = _stage_field(f)
        else:            # a key the role's stages share (the friction capacity, the torque limits)
            fields[rest] = _stage_field(f)
    for table, sub in tables.items():
        fields[table.replace("-", "_")] = _stage_table(section, table, sub)
    model = create_model(section.capitalize(), __base__=_Base, __module__=__name__, **fields)
    model.__doc__ = base.__doc__
    return model


def _stage_table(section: str, table: str, fields: Dict[str, Any]) -> Tuple[type, Any]:
    """The sub-table ``[section.table]`` of the stage ``table``'s own keys (``[controller.pid]``)."""
    name = section.capitalize() + "".join(w.capitalize() for w in table.split("-"))
    model = create_model(name, __base__=_Base, __module__=__name__, **fields)
    st = REGISTRY[section][table]
    readers = sorted(n for n, s in REGISTRY[section].items() if any(f.key.startswith(f"{section}.{table}.")
                                                                   for f in s.fields))
    model.__doc__ = f"The keys of {section} '{table}' ({st.summary.split(':')[0]}); read by {', '.join(readers)}."
    alias = table if "-" in table else None
    return model, Field(default_factory=model, alias=alias, description=f"{section} '{table}': its own keys",
                        json_schema_extra={"source": "table"})


class _PowertrainKeys(_Base):
    """Powertrain lag (Eq. 10) and actuator limits."""

    omega_n: float = P(30.0, "rad/s", 0.0, 2000.0,
                       "assumption: about 5 Hz torque bandwidth of motor, inverter and half-shafts; the paper does not state it (docs/paper-notes.md 5)",
                       "natural frequency omega_n of Eq. 10", lo_open=True)
    zeta: float = P(1.0, "-", 0.0, 10.0,
                    "assumption: critically damped; an underdamped lag overshoots F_max at every step, the paper reports mu_f < 0.45 throughout (docs/paper-notes.md 5)",
                    "damping ratio xi of Eq. 10", lo_open=True)


Powertrain = _stage_section("powertrain", _PowertrainKeys)


class _SensorKeys(_Base):
    """Sensor stage: what the car measures of the plant (docs/extending.md)."""



Sensor = _stage_section("sensor", _SensorKeys)


class _EstimatorKeys(_Base):
    """Estimator stage: what the controller knows, from the measurements."""

    model_B_factor: float = P(1.0, "-", 0.5, 2.0, "assumption: the estimator knows the tire's shape (B)",
                              "friction estimator: model B / true tire.B")
    model_C_factor: float = P(1.0, "-", 0.5, 2.0, "assumption: the estimator knows the tire's shape (C)",
                              "friction estimator: model C / true tire.C")


Estimator = _stage_section("estimator", _EstimatorKeys)


class _ActuatorKeys(_Base):
    """Actuator stage: what becomes of the controller's torque request."""



Actuator = _stage_section("actuator", _ActuatorKeys)


class _ControllerKeys(_Base):
    """Longitudinal controller: a registered controller stage (FCTS and FC of the paper, docs/stages.md)."""

    sample_time: float = P(0.01, "s", 1e-4, 1.0, "assumption: 100 Hz, a usual ECU rate; the paper does not state it (docs/paper-notes.md 5)",
                           "controller sample time (zero-order hold)")
    model_mass_factor: float = P(1.0, "-", 0.2, 5.0, "assumption: the controller knows the mass (paper)",
                                 "controller's model mass / true mass")
    model_B_factor: float = P(1.0, "-", 0.5, 2.0, "assumption: the controller knows the tire's shape (B)",
                              "controller's model B / true tire.B (peak slip of the capacity feedback)")
    model_C_factor: float = P(1.0, "-", 0.5, 2.0, "assumption: the controller knows the tire's shape (C)",
                              "controller's model C / true tire.C")


Controller = _stage_section("controller", _ControllerKeys)


#: Drivers that demand a torque (the controller arbitrates it) rather than pass a reference on: the registry's
#: drivers that give the capability ``demand`` (op_stage.caps).
DEMANDING_DRIVERS = kinds_giving("driver", "demand")


class _DriverKeys(_Base):
    """Driver stage: what the controller is asked for (docs/model.md, one-pedal driving)."""



Driver = _stage_section("driver", _DriverKeys)


class Initial(_Base):
    """Initial conditions."""

    v0: float = P(10.0, "m/s", -70.0, 70.0,
                  "assumption: not stated (docs/paper-notes.md 5); 10 m/s keeps the paper speed maneuver between 36 and 126 km/h",
                  "initial speed (wheels start with zero slip)")
    x0: float = P(0.0, "m", -1e7, 1e7, "assumption: origin", "initial position")


class Sim(_Base):
    """Run settings."""

    t_end: float = P(120.0, "s", 0.0, 1e6, "paper Sec. 4 (120 s maneuvers)",
                     "duration; at most 10,000,000 controller ticks as well (1e5 s at the default 10 ms tick, 1e4 s "
                     "at 1 ms)", lo_open=True)
    substeps: int = P(1, "-", 1, 1024, "assumption: one L-stable Rosenbrock step per tick meets 1e-4 on the paper metrics",
                      "plant base integration steps per controller tick")
    jac_every: int = P(4, "-", 1, 100,
                       "assumption: ROS2 is a W-method (second order with any Jacobian); reusing it for 4 ticks is 14% faster and moves the paper metrics by < 1e-5; refreshed on environment changes and rejected steps",
                       "evaluate the plant Jacobian every N controller ticks")
    tol: float = P(1e-4, "m/s", 0.0, 1.0,
                   "assumption: halve a step while its error estimate exceeds 0.1 mm/s (x(1 + |speed|)); resolves slip transients beyond the tire's peak",
                   "step-halving tolerance on body and rim speeds (0 = fixed steps)")
    trace_every: int = P(1, "-", 0, 1_000_000, "assumption: keep every tick", "keep one trace row every N ticks (0 = no trace)")
    v_max: float = P(150.0, "m/s", 1.0, 1000.0, "assumption: beyond 540 km/h a run has diverged",
                     "speed bound that stops a diverged run")
    torque_steady_init: bool = StrictKey(True, "assumption: the paper's figures show no start-up transient",
                                  "start the powertrain at the first torque request (no start-up transient)")


# --------------------------------------------------------------------------- profiles

#: Largest number of segments of one profile (longer series belong in a CSV file).
MAX_SEGMENTS = 1000
#: Bound on segment start and end [s or m].
SEGMENT_BOUND = 1e7

_SEG_META = {"unit": "s or m", "lo": -SEGMENT_BOUND, "hi": SEGMENT_BOUND, "lo_open": False, "hi_open": False}


class Segment(_Base):
    """A piece of a profile: a step (``value``) or a ramp (``from`` -> ``to``) over [start, end)."""

    start: float = Field(..., strict=True, description="start of the segment (s or m, after the profile's 'by')",
                         json_schema_extra=dict(_SEG_META, source="required"))
    end: float = Field(..., strict=True, description="end of the segment, > start",
                       json_schema_extra=dict(_SEG_META, source="required"))
    value: Optional[float] = StrictKey(None, "step segments", "constant value over the segment (step), in the profile's unit")
    from_: Optional[float] = StrictKey(None, "ramp segments", "value at start (ramp), in the profile's unit", alias="from")
    to: Optional[float] = StrictKey(None, "ramp segments", "value at end (ramp), in the profile's unit")

    @model_validator(mode="after")
    def _shape(self) -> "Segment":
        # value, from and to are checked by the profile, against the range of its unit
        if not self.end > self.start:
            raise ValueError(f"end ({self.end:g}) must be greater than start ({self.start:g})")
        ramp = self.from_ is not None or self.to is not None
        if self.value is not None and ramp:
            raise ValueError("give either 'value' (step) or 'from' and 'to' (ramp), not both")
        if self.value is None and not (self.from_ is not None and self.to is not None):
            raise ValueError("give 'value' (step) or both 'from' and 'to' (ramp)")
        return self


def _problems(problems: List[Tuple[str, str]]) -> PydanticCustomError:
    """One validation error that carries several (sub-key, message) problems.

    :func:`onepedal.scenario._format_errors` prefixes each sub-key with the
    location of the model that raised it, so every message names its full key.
    """
    summary = "; ".join(f"{k}: {m}" if k else m for k, m in problems)
    return PydanticCustomError("onepedal_problems", "{summary}", {"summary": summary, "problems": problems})


class ProfileBase(_Base):
    """Common keys of a profile. Subclasses set ``VALUE_RANGES``: unit -> (lo, hi, lo_open, hi_open)."""

    VALUE_RANGES: ClassVar[Dict[str, Tuple[float, float, bool, bool]]] = {}

    by: Literal["time", "position"] = Key("time", "convention: profiles are in time unless a road feature is tied to a place",
                                        "segments (or the CSV's first column) are in time [s] or position [m]")
    base: float = StrictKey(0.0, "convention: no disturbance outside the segments", "value outside the segments, in 'unit'")
    segments: List[Segment] = Key([], "convention: none", "steps and ramps; a later segment overrides an earlier one "
                                "where they overlap", max_length=MAX_SEGMENTS)
    csv: Optional[str] = StrictKey(None, "convention: none",
                           "CSV series instead of segments: columns t_s (by = time) or x_m (by = position) and one "
                           "value column in 'unit'; a relative path is relative to the scenario file")

    @classmethod
    def value_meta(cls, unit: str) -> dict:
        lo, hi, lo_open, hi_open = cls.VALUE_RANGES[unit]
        return {"unit": unit, "lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open}

    @model_validator(mode="after")
    def _values(self) -> "ProfileBase":
        problems: List[Tuple[str, str]] = []
        if self.csv is not None and self.segments:
            problems.append(("csv", "give either 'segments' or 'csv', not both"))
        if self.csv is not None and not self.csv.strip():
            problems.append(("csv", "empty path"))
        meta = self.value_meta(getattr(self, "unit"))
        checks = [("base", self.base)] if self.base is not None else []
        for i, seg in enumerate(self.segments):
            checks += [(f"segments.{i}.{k}", v) for k, v in (("value", seg.value), ("from", seg.from_), ("to", seg.to))
                       if v is not None]
        for key, v in checks:
            try:
                check_range(v, meta)
            except ValueError as exc:
                problems.append((key, str(exc)))
        if problems:
            raise _problems(problems)
        return self


_DEG45 = math.pi / 4.0


class AccelProfile(ProfileBase):
    """Reference acceleration [m/s^2] against time."""

    VALUE_RANGES: ClassVar[Dict[str, Tuple[float, float, bool, bool]]] = {"m/s^2": (-30.0, 30.0, False, False)}
    unit: Literal["m/s^2"] = Key("m/s^2", "SI", "unit of base, segment values and the CSV value column")
    by: Literal["time"] = Key("time", "the reference is a trajectory in time", "reference profiles are in time")


class SpeedProfile(ProfileBase):
    """Reference speed against time."""

    VALUE_RANGES: ClassVar[Dict[str, Tuple[float, float, bool, bool]]] = {
        "m/s": (-100.0, 100.0, False, False), "km/h": (-360.0, 360.0, False, False)}
    unit: Literal["m/s", "km/h"] = Key("m/s", "SI", "unit of base, segment values and the CSV value column")
    by: Literal["time"] = Key("time", "the reference is a trajectory in time", "reference profiles are in time")


class PositionProfile(ProfileBase):
    """Reference position [m] against time (piecewise linear; the reference speed is its slope)."""

    VALUE_RANGES: ClassVar[Dict[str, Tuple[float, float, bool, bool]]] = {"m": (-1e7, 1e7, False, False)}
    unit: Literal["m"] = Key("m", "SI", "unit of base, segment values and the CSV value column")
    by: Literal["time"] = Key("time", "the reference is a trajectory in time", "reference profiles are in time")


class PedalProfile(ProfileBase):
    """Pedal position against time, 0 (released) to 1 (floored)."""

    VALUE_RANGES: ClassVar[Dict[str, Tuple[float, float, bool, bool]]] = {"-": (0.0, 1.0, False, False)}
    unit: Literal["-"] = Key("-", "dimensionless", "dimensionless: a fraction of the pedal's travel")
    by: Literal["time"] = Key("time", "the driver's input is a signal in time", "pedal profiles are in time")


class GradeProfile(ProfileBase):
    """Road slope, positive uphill."""

    VALUE_RANGES: ClassVar[Dict[str, Tuple[float, float, bool, bool]]] = {
        "deg": (-45.0, 45.0, False, False), "rad": (-_DEG45, _DEG45, False, False),
        "percent": (-100.0, 100.0, False, False)}
    unit: Literal["deg", "rad", "percent"] = Key("deg", "paper (grades in degrees, Sec. 4)",
                                               "unit of base, segment values and the CSV value column")


class FrictionProfile(ProfileBase):
    """Road friction as a scale on tire D (1 = the tire's D)."""

    VALUE_RANGES: ClassVar[Dict[str, Tuple[float, float, bool, bool]]] = {
        "scale": (0.0, 10.0, True, False), "mu": (0.0, 1.5, True, False)}
    base: Optional[float] = StrictKey(None, "convention: the tire's own D outside the segments (scale 1, or mu = tire.D)",
                                      "value outside the segments, in 'unit'; unset: the tire's D")
    unit: Literal["scale", "mu"] = Key("scale", "convention: 1 = the tire's D",
                                     "'scale' multiplies D; 'mu' gives the peak friction itself (divided by tire.D); "
                                     "either way D times the scale must lie in (0, 1.5]")


class CurvatureProfile(ProfileBase):
    """Curvature of the path the car follows, 1 / radius, positive to the left (docs/model.md, curves)."""

    VALUE_RANGES: ClassVar[Dict[str, Tuple[float, float, bool, bool]]] = {"1/m": (-0.5, 0.5, False, False)}
    unit: Literal["1/m"] = Key("1/m", "SI", "unit of base, segment values and the CSV value column (radius 2 m at "
                                          "most: a parking manoeuvre is beyond the steady single-track model)")


class WindProfile(ProfileBase):
    """Wind speed, positive = head wind (Eq. 2)."""

    VALUE_RANGES: ClassVar[Dict[str, Tuple[float, float, bool, bool]]] = {
        "m/s": (-100.0, 100.0, False, False), "km/h": (-360.0, 360.0, False, False)}
    unit: Literal["m/s", "km/h"] = Key("m/s", "SI", "unit of base, segment values and the CSV value column")


class AeroFactorProfile(ProfileBase):
    """Multiplier on the aero force (docs/paper-notes.md 6)."""

    VALUE_RANGES: ClassVar[Dict[str, Tuple[float, float, bool, bool]]] = {"-": (0.0, 10.0, False, False)}
    base: float = StrictKey(1.0, "convention: Eq. 2 unchanged outside the segments", "factor outside the segments")
    unit: Literal["-"] = Key("-", "dimensionless", "dimensionless")


#: Profile models by their place in a scenario.
PROFILE_MODELS = {
    "reference.acceleration": AccelProfile,
    "reference.speed": SpeedProfile,
    "reference.position": PositionProfile,
    "reference.pedal": PedalProfile,
    "road.grade": GradeProfile,
    "road.friction": FrictionProfile,
    "road.curvature": CurvatureProfile,
    "wind.speed": WindProfile,
    "wind.aero_factor": AeroFactorProfile,
}


def _cycle_names() -> List[str]:
    return list(CYCLES)


class Reference(_Base):
    """Reference trajectory (trajectory planner)."""

    kind: Literal["acceleration", "speed", "position", "cycle", "pedal"] = Key(
        "acceleration", "paper (Figs 8, 11 give acceleration profiles)",
        "acceleration profile (integrated exactly), speed profile, position profile, a standard drive cycle, or a "
        "pedal profile that a driver stage turns into a demand (driver.kind = \"pedal-map\"; no reference to track)")
    acceleration: AccelProfile = T(AccelProfile, "used when kind = acceleration")
    speed: SpeedProfile = T(SpeedProfile, "used when kind = speed")
    position: PositionProfile = T(PositionProfile, "used when kind = position (give dense samples for smooth motion: "
                                                   "the reference speed is the slope of each piece)")
    pedal: PedalProfile = T(PedalProfile, "used when kind = pedal: the one pedal's position, 0 released .. 1 floored")
    cycle: Optional[str] = StrictKey(None, "convention: none",
                             "drive cycle name when kind = cycle: " + ", ".join(CYCLES) + " (onepedal list)")

    @field_validator("cycle", mode="after")
    @classmethod
    def _known_cycle(cls, v: Optional[str]) -> Optional[str]:
        if v is None:
            return v
        names = _cycle_names()
        if v not in names:
            close = difflib.get_close_matches(v, names, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise ValueError(f"unknown drive cycle {v!r}{hint}; one of {', '.join(names)}")
        return v


class Road(_Base):
    """Road: grade, friction and the path's curvature."""

    grade: GradeProfile = T(GradeProfile, "road slope")
    friction: FrictionProfile = T(FrictionProfile, "road friction scale")
    curvature: CurvatureProfile = T(CurvatureProfile, "curvature of the path, 1 / radius (0: a straight road, the "
                                                      "paper's; docs/model.md, curves)")
    grade_offset: float = P(0.0, "deg", -45.0, 45.0, "assumption: none (the paper's roads are flat outside the grade segments)",
                            "constant grade added to the grade profile, positive uphill")


class Wind(_Base):
    """Aerodynamic disturbance: wind speed and/or a force factor (docs/paper-notes.md 6)."""

    speed: WindProfile = T(WindProfile, "wind speed, positive = head wind")
    aero_factor: AeroFactorProfile = T(AeroFactorProfile, "aero force multiplier")


class Scenario(_Base):
    """A complete scenario: vehicle, controller, maneuver and run settings.

    Two scenarios are equal when every key is, a CSV profile's path compared as the file it
    names (where the scenario was read from does not count).
    """

    def _canonical(self) -> dict:
        d = self.model_dump()
        for key in PROFILE_MODELS:
            table, name = key.split(".")
            p = d[table][name]
            if p.get("csv"):
                path = Path(p["csv"]).expanduser()
                base = getattr(self, "_base_dir", None)
                p["csv"] = str((Path(base) / path if base is not None and not path.is_absolute() else path).resolve())
        return d

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        return self._canonical() == other._canonical()

    __hash__ = None  # mutable, as every pydantic model

    name: str = StrictKey("custom", "convention", "scenario name", max_length=200)
    description: str = StrictKey("", "convention", "one-line purpose", max_length=1000)
    mode: Literal["speed", "position"] = Key("speed", "paper (Sec. 3.1 speed, Sec. 3.2 position)",
                                           "controller mode: speed (Eq. 29) or position (Eq. 38)")
    vehicle: Vehicle = T(Vehicle, "vehicle body and wheels")
    tire: Tire = T(Tire, "Magic Formula tire")
    powertrain: Powertrain = T(Powertrain, "powertrain lag and limits")
    controller: Controller = T(Controller, "controller")
    sensor: Sensor = T(Sensor, "sensor stage")
    estimator: Estimator = T(Estimator, "estimator stage")
    actuator: Actuator = T(Actuator, "actuator stage")
    driver: Driver = T(Driver, "driver stage (one-pedal map)")
    initial: Initial = T(Initial, "initial conditions")
    sim: Sim = T(Sim, "run settings")
    reference: Reference = T(Reference, "reference trajectory")
    road: Road = T(Road, "road grade and friction")
    wind: Wind = T(Wind, "aero disturbance")
    _base_dir: Any = PrivateAttr(None)  # directory of the TOML file, for relative CSV paths
    _source: Any = PrivateAttr(None)    # where the scenario came from (file, built-in name), for messages
    _overrides: Any = PrivateAttr(None) # dotted keys set by overrides (for "has no effect" warnings)

    @model_validator(mode="after")
    def _consistency(self) -> "Scenario":
        problems: List[Tuple[str, str]] = []
        problems += [(a, text) for a, text in rule_problems(self)]
        pedal_ref, pedal_map = self.reference.kind == "pedal", self.driver.kind == "pedal-map"
        if pedal_ref != pedal_map:
            problems.append(("driver.kind", "reference.kind = 'pedal' and driver.kind = 'pedal-map' go together: the map "
                             f"reads the pedal profile, and nothing else does (got reference.kind = '{self.reference.kind}', "
                             f"driver.kind = '{self.driver.kind}')"))
        if self.driver.kind in DEMANDING_DRIVERS and self.mode != "speed":
            problems.append(("mode", "a pedal drives the car: there is no position to track; use mode = 'speed'"))
        if self.reference.kind == "cycle" and not self.reference.cycle:
            problems.append(("reference.cycle", "must name a drive cycle (" + ", ".join(_cycle_names())
                             + ") when reference.kind = 'cycle'"))
        if not problems:  # the chosen stages' own checks and what each needs of the others: the core's (op_stage)
            problems += [(key, _with_value(self, key, text)) for key, text in loop_problems(loop_params(self))]
        # road friction: the peak friction D*scale the tire sees must be physical
        fr, D = self.road.friction, self.tire.D
        vals = ([("base", fr.base)] if fr.base is not None else []) + [(f"segments.{i}.{k}", v) for i, s in enumerate(fr.segments)
                                      for k, v in (("value", s.value), ("from", s.from_), ("to", s.to)) if v is not None]
        for key, v in vals:
            mu = v if fr.unit == "mu" else v * D
            if not 0.0 < mu <= 1.5:
                what = f"peak friction {mu:g}" if fr.unit == "mu" else f"peak friction tire.D * scale = {D:g} * {v:g} = {mu:g}"
                problems.append((f"road.friction.{key}", f"{what} is outside the allowed range (0, 1.5]"))
        if problems:
            raise _problems(problems)
        return self


#: Rules between keys of different tables, the one list the validator, the FMUs (their resource file) and the
#: docs use: (kind, key a, key b, c, sentence), kind 0: a + b <= c, 1: a < b, 2: a <= b, 3: a / b <= c,
#: 4: a / b a whole number. A stage's own rules are its C check (op_stage.check), not listed here; the road's
#: friction, D times each scale in (0, 1.5], is checked where the profiles are (it spans a profile's values).
CROSS_KEY_RULES = (
    (2, "controller.sample_time", "sim.t_end", 0.0,
     "controller.sample_time must not be larger than sim.t_end: the run needs at least one tick "
     "(allowed range [0.0001 s, sim.t_end])"),
    (4, "sim.t_end", "controller.sample_time", 0.0, "sim.t_end must be a whole number of controller.sample_time"),
    (3, "sim.t_end", "controller.sample_time", float(MAX_STEPS),
     f"sim.t_end / controller.sample_time ticks exceeds the limit of {MAX_STEPS} (allowed range [1, {MAX_STEPS}] ticks)"),
    (0, "vehicle.lf", "vehicle.lr", 10.0, "vehicle.lf + vehicle.lr (wheelbase) must be at most 10 m"),
)


def rule_holds(kind: int, a: float, b: float, c: float) -> bool:
    """Whether one of :data:`CROSS_KEY_RULES` holds for the values a, b (op_fmu_params.c evaluates the same)."""
    if kind == 0:
        return a + b <= c
    if kind == 1:
        return a < b
    if kind == 2:
        return a <= b
    if kind == 3:
        return a / b <= c
    n = a / b
    return abs(n - math.floor(n + 0.5)) <= 1e-6 * max(1.0, n)


def rule_problems(sc: Any) -> List[Tuple[str, str]]:
    """``[(key a, sentence with the values)]`` of the cross-key rules a scenario breaks (the first of a key)."""
    out: List[Tuple[str, str]] = []
    broken: set = set()
    got = values(sc, {k: k for _, ka, kb, _, _ in CROSS_KEY_RULES for k in (ka, kb)})
    for kind, ka, kb, c, text in CROSS_KEY_RULES:
        a, b = got[ka], got[kb]
        if frozenset((ka, kb)) not in broken and not rule_holds(kind, a, b, c):
            broken.add(frozenset((ka, kb)))  # the first rule a pair breaks says it (no tick: no tick count)
            out.append((ka, f"{text} (got {ka} = {a:g}, {kb} = {b:g})"))
    return out


#: Keys a stage alone reads moved into its own table ([controller.pid] kp, once controller.pid_kp): old -> new.
#: The record of that move, so that an old key is refused with its new name (never mapped onto it).
MOVED_KEYS: Dict[str, str] = json.loads((files("onepedal") / "data" / "moved_keys.json").read_text(encoding="utf-8"))


def moved_text(key: str) -> Optional[str]:
    """The refusal of a key that moved into its stage's table, naming the new key; None for any other key."""
    new = MOVED_KEYS.get(key)
    if new is None:
        return None
    return (f"'{key}' has moved to '{new}': a stage's own keys are in its table "
            f"[{new.rsplit('.', 1)[0]}]")


def _with_value(sc: "Scenario", key: str, text: str) -> str:
    """A core check's sentence for a key, led by the key's value where it is a number (``0.6 s: longer ...``)."""
    try:
        v = resolve_key(sc, key)
    except (AttributeError, ValueError):
        return text
    if not isinstance(v, (int, float)) or isinstance(v, bool):
        return text
    f = owned_fields(key.split(".")[0]).get(key)
    unit = f" {f.unit}" if f is not None and f.unit not in ("", "-") else ""
    return f"{v:g}{unit}: {text}"


#: Largest number of trace rows (31 columns of float64: about 250 MB).
MAX_TRACE_ROWS = 1_000_000
