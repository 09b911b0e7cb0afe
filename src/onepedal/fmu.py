"""FMI 2.0 and 3.0 co-simulation FMUs of the closed loop, the plant and the controller.

An FMU is built from the same C core as ``onepedal run`` (``core/``) and the FMU
layer ``core/fmu/`` (the model, op_fmu*.c, and the FMI wrappers fmi2.c, fmi3.c). The
scenario goes into the FMU's resources (``resources/onepedal.txt``): its stages, its
signals as knots, and one parameter per scenario key the core reads, named by the key
(``vehicle.mass``, ``tire.D``, ``controller.fc.K``) with the unit, range and start value
of the scenario schema. Each C field is computed in the FMU from its key as the field
tables name it (``vehicle.mass*controller.model_mass_factor``), so setting
``vehicle.mass`` in the FMU is the override ``--set vehicle.mass=...`` of ``onepedal run``.

The binary is compiled by FMPy's own build (``fmpy.build.build_platform_binary``, the
command ``fmpy compile`` runs) from the sources the FMU carries, so the binary in the
FMU is what a user on another platform gets from ``fmpy compile``. The FMI headers
come from the FMPy package (the standard's release headers it ships), not written here.
Compiling needs a C compiler; the binary is cached per source hash (docs/fmu.md).
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import io
import math
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from . import _core
from . import stages as stg
from .scenario import load_scenario
from .compile import LAYOUTS, POWERTRAIN_KEYS, VEHICLE_KEYS, compile_scenario, reference_constants
from .schema import CROSS_KEY_RULES, MAX_STEPS, Scenario, model_at, param_meta
from .version import __version__

__all__ = ["KINDS", "FmuError", "Parameter", "export_fmu", "cosimulate", "parameters", "variables",
           "sources_dir", "build_binary"]

#: FMU kinds, as op_fmu.h numbers them.
KINDS = {"closed-loop": 0, "plant": 1, "controller": 2}
#: Destinations of a target (op_fmu_dest).
_DEST = dict(vehicle=0, powertrain=1, stage=2, config=3, x0=4, ref_x0=5, ref_v0=6, grade_offset=7,
             env_source=8, ref_source=9)
_ROLE_INDEX = {r: i for i, r in enumerate(stg.ROLES)}
#: Slots of the resource file's signals (op_fmu_load.c).
_SLOTS = (("ref", 0), ("grade", 1), ("wind", 2), ("aero", 3), ("mu", 4), ("pedal", 5), ("curv", 6))
_RESOURCE = "onepedal.txt"
#: The FMU layer's files (core/fmu/, docs/architecture.md): the model, which needs no FMI header (the fuzz
#: harness builds it alone), then the instance lifecycle and the FMI 2 and FMI 3 wrappers over it.
_FMU_MODEL_FILES = ("op_fmu.h", "op_fmu_internal.h", "op_fmu_fail.c", "op_fmu_vars.c", "op_fmu_load.c", "op_fmu_params.c",
                    "op_fmu_lifecycle.c", "op_fmu_closed_loop.c", "op_fmu_plant.c", "op_fmu_controller.c")
_FMU_FILES = _FMU_MODEL_FILES + ("op_fmu_instance.h", "op_fmu_instance.c", "fmi2.c", "fmi3.c")


class FmuError(ValueError):
    """An FMU that cannot be exported as asked (the message says why and what to do)."""


@dataclass
class Parameter:
    """One FMU parameter: a scenario key with its schema metadata and start value.

    Attributes
    ----------
    key : str
        The dotted scenario key, the FMU variable's name (``vehicle.mass``).
    start : float
        The scenario's value, the FMU's start value.
    unit : str
        The schema's unit.
    lo, hi : float or None
        The allowed range (None: unbounded).
    lo_open, hi_open : bool
        Whether the ends are excluded.
    is_int : bool
        An Integer variable (a choice such as ``controller.mu_source``, as its index).
    desc : str
        The schema's description.
    source : str
        Where the default comes from (paper table, paper text, assumption).
    tunable : bool
        May change between communication steps (a gain only the controller stage reads).
    locked : str
        Non-empty: the value cannot change in this FMU, and why.
    """

    key: str
    start: float
    unit: str
    lo: float | None
    hi: float | None
    lo_open: bool
    hi_open: bool
    is_int: bool
    desc: str
    source: str = ""
    tunable: bool = False
    locked: str = ""  # non-empty: the value cannot change in this FMU, and why


def sources_dir() -> Path:
    """The C sources an FMU carries: the installed package's copy (``onepedal/_csrc``), else the checkout's."""
    here = Path(__file__).resolve().parent
    installed = here / "_csrc"
    if (installed / "fmu" / "op_fmu_lifecycle.c").is_file():
        return installed
    root = here.parents[1] / "core"  # a source checkout: src/onepedal -> core
    if (root / "fmu" / "op_fmu_lifecycle.c").is_file():
        return root
    raise FmuError("the FMU sources are missing from this installation (reinstall onepedal)")


def _fmi_headers(fmi: int) -> list[Path]:
    try:
        import fmpy
    except ImportError:
        raise FmuError("exporting an FMU needs FMPy: pip install 'onepedal[fmu]' (or 'onepedal[all]')") from None
    d = Path(fmpy.__file__).parent / "c-code"
    names = (["fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"],
             ["fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"])
    files = [d / n for group in names for n in group]
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise FmuError(f"FMPy's FMI headers are missing: {', '.join(missing)}")
    return files


def variables(kind: str) -> dict:
    """Inputs and outputs of an FMU kind (from op_fmu.h).

    Parameters
    ----------
    kind : {"closed-loop", "plant", "controller"}
        What the FMU holds.

    Returns
    -------
    dict
        ``inputs``: ``(name, unit, start, desc)`` tuples; ``outputs``: ``(name, unit, desc)`` tuples.
    """
    if kind not in KINDS:
        raise FmuError(f"unknown FMU kind '{kind}' (one of {', '.join(KINDS)})")
    return _core.fmu_variables(KINDS[kind])


# --------------------------------------------------------------------------- parameters

def _model_and_name(key: str):
    return model_at(key)


def _param_for(sc: Any, key: str, choices: tuple = ()) -> Parameter:
    model, name = _model_and_name(key)
    meta = param_meta(model, name)
    field = model.model_fields[name]
    desc = field.description or ""
    v = stg.resolve_key(sc, key)
    if isinstance(v, str):
        if v not in choices:
            raise FmuError(f"{key}: '{v}' is not one of {', '.join(choices)}")
        return Parameter(key, float(choices.index(v)), "", 0.0, float(len(choices) - 1), False, False, True,
                         f"{desc} ({', '.join(f'{i} = {c}' for i, c in enumerate(choices))})", meta.get("source", ""))
    if isinstance(v, (bool, np.bool_)):
        return Parameter(key, float(bool(v)), "", 0.0, 1.0, False, False, True, f"{desc} (0 = false, 1 = true)",
                         meta.get("source", ""))
    is_int = isinstance(v, (int, np.integer))
    lo, hi = meta.get("lo"), meta.get("hi")
    return Parameter(key, float(v), meta.get("unit", "") if meta.get("unit") not in (None, "-") else "",
                     None if lo is None else float(lo), None if hi is None else float(hi),
                     bool(meta.get("lo_open")), bool(meta.get("hi_open")), is_int, desc, meta.get("source", ""))


def _factors(expr: str) -> list[tuple[str, float]]:
    """``a*b`` -> [(a, 1), (b, 1)]; ``a/b`` -> [(a, 1), (b, -1)] (the field tables' key forms)."""
    if "/" in expr:
        num, den = expr.split("/", 1)
        return _factors(num) + [(k, -p) for k, p in _factors(den)]
    return [(k, 1.0) for k in expr.split("*")]


def _plan(sc: Any, kind: str, c: Any) -> tuple[list[Parameter], list[tuple]]:
    """The FMU's parameters and the targets that fill the core's structs from them."""
    params: list[Parameter] = []
    index: dict[str, int] = {}
    targets: list[tuple] = []

    def param(key: str, choices: tuple = ()) -> int:
        if key not in index:
            index[key] = len(params)
            params.append(_param_for(sc, key, choices))
        return index[key]

    def target(dest: str, role: int, name: str, expr: str | None, *, scale: float = 1.0, rnd: bool = False,
               choices: tuple = ()) -> None:
        fs = [] if expr is None else [(param(k, choices), p) for k, p in _factors(expr)]
        targets.append((_DEST[dest], role, name, int(rnd), scale, fs))

    for name, key in VEHICLE_KEYS.items():
        target("vehicle", 0, name, key)
    for name, key in POWERTRAIN_KEYS.items():
        target("powertrain", 0, name, key, choices=LAYOUTS if name == "layout" else ())
    for role in stg.ROLES:
        st = stg.stage(role, c.loop[role]["kind"])
        for f in st.fields:
            target("stage", _ROLE_INDEX[role], f.name, f.key, choices=f.choices)
    for f in stg.CONFIG_FIELDS:
        if f.name == "trace_every":
            target("config", 0, f.name, None, scale=0.0)  # an FMU keeps no trace: its outputs are the row
        elif f.name == "mu_margin_road":
            # the usable friction of the metrics: mu_margin where the scenario knows or estimates the friction
            target("config", 0, f.name, f.key if sc.controller.mu_source != "constant" else None,
                   scale=1.0 if sc.controller.mu_source != "constant" else 0.0)
        else:
            target("config", 0, f.name, f.key, rnd=f.name == "n_steps", choices=f.choices)
    target("x0", 0, "0", "initial.x0")
    target("x0", 0, "1", "initial.v0")
    for i in range(2, _core.NX):
        target("x0", 0, str(i), None, scale=0.0)
    xr, vr = reference_constants(sc.reference.kind, "X0", "V0")
    target("ref_x0", 0, "-", "initial.x0" if isinstance(xr, str) else None, scale=1.0 if isinstance(xr, str) else 0.0)
    target("ref_v0", 0, "-", "initial.v0" if isinstance(vr, str) else None, scale=1.0 if isinstance(vr, str) else 0.0)
    target("grade_offset", 0, "-", "road.grade_offset", scale=math.pi / 180.0)

    if kind == "plant":
        params.append(Parameter("fmu.environment", 0.0, "", 0.0, 1.0, False, False, True,
                                "where the plant's road comes from: 0 = the scenario's signals (grade, wind, aero "
                                "factor, friction), 1 = the inputs env_grade, env_wind, env_aero_factor, env_mu_scale",
                                "convention: the scenario's road"))
        targets.append((_DEST["env_source"], 0, "-", 0, 1.0, [(len(params) - 1, 1.0)]))
    if kind == "controller":
        params.append(Parameter("fmu.reference", 0.0, "", 0.0, 1.0, False, False, True,
                                "what the controller tracks: 0 = the scenario's reference (and pedal), 1 = the inputs "
                                "ref_x, ref_v, ref_a (and ref_pedal)", "convention: the scenario's reference"))
        targets.append((_DEST["ref_source"], 0, "-", 0, 1.0, [(len(params) - 1, 1.0)]))

    # tunable: a real controller key that only the controller stage reads (a gain between two steps)
    readers: dict[int, list[tuple]] = {}
    for t in targets:
        for pi, _ in t[5]:
            readers.setdefault(pi, []).append(t)
    ctl = _ROLE_INDEX["controller"]
    for pi, p in enumerate(params):
        ts = readers.get(pi, [])
        p.tunable = (not p.is_int and p.key.startswith("controller.") and p.key != "controller.sample_time"
                     and bool(ts) and all(t[0] == _DEST["stage"] and t[1] == ctl for t in ts))
    # what the exported knots fix
    if "controller.sample_time" in index:
        params[index["controller.sample_time"]].locked = (
            "the signals' knots were placed on this tick grid at export: re-export with "
            "--set controller.sample_time=...")
    if sc.road.friction.unit == "mu" and "tire.D" in index:
        params[index["tire.D"]].locked = (
            "the road friction is given as mu (road.friction.unit = 'mu'), turned into a scale on this D at "
            "export: re-export with --set tire.D=...")
    return params, targets


#: The schema's cross-key checks (Scenario._consistency) the FMU repeats at initialization, as
#: (kind, key a, key b, c, message): 0 a + b <= c, 1 a < b, 2 a <= b, 3 a / b <= c, 4 a / b whole.
#: tests/test_fmu.py checks each against load_scenario on a scenario that breaks it.
def _rules() -> list[tuple]:
    """The schema's cross-key rules (:data:`onepedal.schema.CROSS_KEY_RULES`); a stage's own rules are its C check,
    which the FMU runs as the core does (op_loop_check_why)."""
    return list(CROSS_KEY_RULES)


def parameters(kind: str, scenario: Any = "paper-speed", *, controller: str | None = None,
               overrides: Mapping[str, Any] | None = None) -> list[Parameter]:
    """The parameters an FMU of ``kind`` exposes for a scenario (names, units, ranges, start values).

    Parameters
    ----------
    kind : {"closed-loop", "plant", "controller"}
        What the FMU holds.
    scenario : str, Path, Mapping or Scenario
        The scenario whose values are the start values.
    controller : str, optional
        Overrides ``controller.kind``.
    overrides : Mapping[str, Any], optional
        Dotted keys applied first.

    Returns
    -------
    list of Parameter
        In the order of the FMU's modelDescription.xml.
    """
    sc = load_scenario(scenario, overrides)
    c = compile_scenario(sc, controller=controller, trace=False)
    return _plan(sc, kind, c)[0]


# --------------------------------------------------------------------------- files

def _g(v: float) -> str:
    return repr(float(v))


def _resource_text(kind: str, c: Any, params: list[Parameter], targets: list[tuple]) -> str:
    out = ["# onepedal FMU scenario (written by onepedal.fmu; read by core/fmu/op_fmu_load.c)", "onepedal-fmu 1",
           f"kind {KINDS[kind]}"]
    for role in stg.ROLES:
        out.append(f"stage {_ROLE_INDEX[role]} {c.loop[role]['kind']}")
    for p in params:
        unit = p.unit.replace(" ", "") or "-"
        out.append(" ".join(["param", str(int(p.is_int)), str(int(p.tunable)), _g(p.start),
                             str(int(p.lo is not None)), _g(p.lo if p.lo is not None else 0.0), str(int(p.lo_open)),
                             str(int(p.hi is not None)), _g(p.hi if p.hi is not None else 0.0), str(int(p.hi_open)),
                             unit, p.key]))
    for i, p in enumerate(params):
        if p.locked:
            out.append(f"lock {i} {p.locked}")
    index = {p.key: i for i, p in enumerate(params)}
    for rk, a, b, cst, msg in _rules():
        if a in index and b in index:  # a rule on keys this FMU has (the stages it holds read them)
            out.append(f"rule {rk} {index[a]} {index[b]} {_g(cst)} {msg}")
    for dest, role, name, rnd, scale, fs in targets:
        out.append(" ".join(["target", str(dest), str(role), name, str(rnd), _g(scale), str(len(fs))]
                            + [f"{pi} {_g(pw)}" for pi, pw in fs]))
    pr = c.profiles
    out.append(f"refkind {int(pr['ref_kind'])}")
    for name, slot in _SLOTS:
        if f"{name}_s" not in pr:
            continue
        s, y = np.asarray(pr[f"{name}_s"], float), np.asarray(pr[f"{name}_y"], float)
        by = int(pr.get(f"{name}_by", 0))
        out.append(f"signal {slot} {by} {len(s)}")
        out.extend(f"{_g(a)} {_g(b)}" for a, b in zip(s, y))
    out.append("end")
    return "\n".join(out) + "\n"


def _source_files(fmi: int) -> list[tuple[Path, str]]:
    """(file, path inside sources/) of everything the FMU's binary is built from."""
    src = sources_dir()
    files = [(f, f"src/{f.name}") for f in sorted((src / "src").glob("*.c"))]
    files += [(f, f"src/{f.name}") for f in sorted((src / "src").glob("*.h"))]  # the core's internal headers
    files += [(f, f"onepedal/{f.name}") for f in sorted((src / "include" / "onepedal").glob("*.h"))]
    files += [(src / "fmu" / n, n) for n in _FMU_FILES]
    files += [(h, h.name) for h in _fmi_headers(fmi)]
    return files


def _c_sources(files: list[tuple[Path, str]]) -> list[str]:
    return [arc for _, arc in files if arc.endswith(".c")]


def _build_description(files: list[tuple[Path, str]], model_id: str) -> str:
    srcs = "\n".join(f'      <SourceFile name="{escape(a)}"/>' for a in _c_sources(files))
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiBuildDescription fmiVersion="3.0">
  <BuildConfiguration modelIdentifier="{model_id}" description="onepedal's C99 core and its FMU layer">
    <SourceFileSet language="C99">
{srcs}
      <PreprocessorDefinition name="_XOPEN_SOURCE" value="600"/>
      <PreprocessorDefinition name="_USE_MATH_DEFINES"/>
      <IncludeDirectory name="."/>
    </SourceFileSet>
    <Library name="m" description="the C maths library (POSIX)"/>
  </BuildConfiguration>
</fmiBuildDescription>
"""


def _unit_ok(u: str) -> bool:
    return bool(u) and u != "-" and " " not in u


def _attr(name: str, v: Any) -> str:
    return f" {name}={quoteattr(str(v))}"


def _model_description(fmi: int, kind: str, model_id: str, token: str, sc: Any, c: Any,
                       params: list[Parameter], files: list[tuple[Path, str]], description: str) -> str:
    var = variables(kind)
    outs, ins = var["outputs"], var["inputs"]
    dt = float(c.config["dt_s"])
    t_end = float(c.config["n_steps"]) * dt
    discrete = kind == "controller"
    units = sorted({u for _, u, *_ in outs if _unit_ok(u)} | {u for _, u, _, _ in ins if _unit_ok(u)}
                   | {p.unit for p in params if _unit_ok(p.unit)})
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    vary = "true" if kind != "controller" else "false"
    lines = ['<?xml version="1.0" encoding="UTF-8"?>']
    common = (_attr("modelName", f"onepedal_{kind.replace('-', '_')}") + _attr("description", description)
              + _attr("generationTool", f"onepedal {__version__}") + _attr("generationDateAndTime", now)
              + _attr("variableNamingConvention", "structured"))
    n_out, n_in = len(outs), len(ins)
    if fmi == 2:
        lines.append(f'<fmiModelDescription fmiVersion="2.0"{common} guid="{token}" numberOfEventIndicators="0">')
        srcs = "\n".join(f'      <File name="{escape(a)}"/>' for a in _c_sources(files))
        lines.append(f'  <CoSimulation modelIdentifier="{model_id}" canHandleVariableCommunicationStepSize="{vary}" '
                     'canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" '
                     'canSerializeFMUstate="false" providesDirectionalDerivative="false">')
        lines.append(f"    <SourceFiles>\n{srcs}\n    </SourceFiles>")
        lines.append("  </CoSimulation>")
    else:
        lines.append(f'<fmiModelDescription fmiVersion="3.0"{common} instantiationToken="{token}">')
        step = f' fixedInternalStepSize="{_g(dt)}"' if kind != "plant" else ""
        lines.append(f'  <CoSimulation modelIdentifier="{model_id}" canHandleVariableCommunicationStepSize="{vary}"'
                     f'{step} canGetAndSetFMUState="false" canSerializeFMUState="false" '
                     'providesDirectionalDerivatives="false" providesAdjointDerivatives="false" '
                     'providesIntermediateUpdate="false" hasEventMode="false"/>')
    if units:
        lines.append("  <UnitDefinitions>")
        lines.extend(f"    <Unit{_attr('name', u)}/>" for u in units)
        lines.append("  </UnitDefinitions>")
    lines.append(f'  <DefaultExperiment startTime="0.0" stopTime="{_g(t_end)}" stepSize="{_g(dt)}"/>')
    lines.append("  <ModelVariables>")

    def real(name: str, vr: int, causality: str, variability: str, unit: str, desc: str, *, start: Any = None,
             lo: Any = None, hi: Any = None, is_int: bool = False, initial: str | None = None) -> None:
        a = _attr("name", name) + _attr("valueReference", vr)
        if desc:
            a += _attr("description", desc)
        a += _attr("causality", causality) + _attr("variability", variability)
        if initial:
            a += _attr("initial", initial)
        extra = ""
        if start is not None:
            extra += _attr("start", str(int(start)) if is_int else _g(start))
        if lo is not None and math.isfinite(lo):
            extra += _attr("min", str(int(math.ceil(lo))) if is_int else _g(lo))
        if hi is not None and math.isfinite(hi):
            extra += _attr("max", str(int(math.floor(hi))) if is_int else _g(hi))
        if _unit_ok(unit) and not is_int:
            extra += _attr("unit", unit)
        if fmi == 2:
            lines.append(f"    <ScalarVariable{a}>\n      <{'Integer' if is_int else 'Real'}{extra}/>\n    </ScalarVariable>")
        else:
            lines.append(f"    <{'Int32' if is_int else 'Float64'}{a}{extra}/>")

    if fmi == 3:
        lines.append('    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" '
                     'description="simulation time"/>')
    for i, (name, unit, desc) in enumerate(outs):
        real(name, 1 + i, "output", "discrete" if discrete else "continuous", unit, desc)
    for i, (name, unit, start, desc) in enumerate(ins):
        real(name, 1 + n_out + i, "input", "discrete" if discrete else "continuous", unit, desc, start=start)
    for i, p in enumerate(params):
        lo = p.lo if p.lo is not None else None
        hi = p.hi if p.hi is not None else None
        d = p.desc + (f" [source: {p.source}]" if p.source else "")
        if p.lo_open or p.hi_open:
            d += " (" + ", ".join(b for b, o in (("the lower bound excluded", p.lo_open),
                                                  ("the upper bound excluded", p.hi_open)) if o) + ")"
        if p.locked:
            d += f"; fixed in this FMU: {p.locked}"
        real(p.key, 1 + n_out + n_in + i, "parameter", "tunable" if p.tunable else "fixed", p.unit, d,
             start=p.start, lo=lo, hi=hi, is_int=p.is_int)
    lines.append("  </ModelVariables>")
    lines.append("  <ModelStructure>")
    if fmi == 2:
        lines.append("    <Outputs>")
        lines.extend(f'      <Unknown index="{1 + i}"/>' for i in range(n_out))
        lines.append("    </Outputs>")
        lines.append("    <InitialUnknowns>")
        lines.extend(f'      <Unknown index="{1 + i}"/>' for i in range(n_out))
        lines.append("    </InitialUnknowns>")
    else:
        lines.extend(f'    <Output valueReference="{1 + i}"/>' for i in range(n_out))
        lines.extend(f'    <InitialUnknown valueReference="{1 + i}"/>' for i in range(n_out))
    lines.append("  </ModelStructure>")
    lines.append("</fmiModelDescription>")
    return "\n".join(lines) + "\n"


def _platform_dir(fmi: int) -> str:
    import fmpy

    return fmpy.platform if fmi == 2 else fmpy.platform_tuple


def _cache_dir() -> Path:
    base = os.environ.get("ONEPEDAL_CACHE") or os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "onepedal" / "fmu"


def _sources_hash(files: list[tuple[Path, str]]) -> str:
    import fmpy

    h = hashlib.sha256()
    for f, arc in files:
        h.update(arc.encode())
        h.update(f.read_bytes())
    h.update(f"{fmpy.__version__} {sys.platform} {sysconfig.get_platform()}".encode())
    return h.hexdigest()[:20]


def build_binary(unzipdir: Path) -> None:
    """Compile the FMU unpacked in ``unzipdir`` with FMPy's build (what ``fmpy compile`` runs).

    The CMake FMPy calls is the one FMPy depends on (the ``cmake`` package); its scripts directory
    goes first on PATH so that a venv's console script finds it.

    Parameters
    ----------
    unzipdir : Path
        The FMU's unpacked folder (with ``sources/``); the binary goes into its ``binaries/``.
    """
    from fmpy.build import build_platform_binary

    scripts = sysconfig.get_path("scripts")
    old = os.environ.get("PATH", "")
    os.environ["PATH"] = scripts + os.pathsep + old
    try:
        with tempfile.TemporaryDirectory() as bd:
            # CMake writes to the process's own stdout: keep it in a file, shown when the build fails
            log = Path(bd) / "build.log"
            (Path(bd) / "build").mkdir()
            saved = os.dup(1)
            try:
                with open(log, "w") as fh, contextlib.redirect_stdout(io.StringIO()):
                    sys.stdout.flush()
                    os.dup2(fh.fileno(), 1)
                    try:
                        build_platform_binary(unzipdir, build_dir=Path(bd) / "build")
                    finally:
                        os.dup2(saved, 1)
            except (subprocess.CalledProcessError, FileNotFoundError) as exc:
                tail = log.read_text(errors="replace")[-2000:] if log.is_file() else ""
                raise FmuError(f"compiling the FMU failed ({exc}); a C compiler and CMake are needed "
                               f"(or export with --source-only and compile it where they are)\n{tail}") from None
            finally:
                os.close(saved)
    finally:
        os.environ["PATH"] = old


def export_fmu(kind: str, out: Any, *, scenario: Any = "paper-speed", controller: str | None = None,
               fmi: int = 2, overrides: Mapping[str, Any] | None = None, source_only: bool = False) -> Path:
    """Write an FMU of the closed loop, the plant or the controller of a scenario.

    Parameters
    ----------
    kind : {"closed-loop", "plant", "controller"}
        What the FMU holds (docs/fmu.md: inputs, outputs and step semantics of each).
    out : str or Path
        The ``.fmu`` file to write.
    scenario : str, Path, Mapping or Scenario
        The scenario whose stages, signals and parameter values the FMU starts from.
    controller : str, optional
        A registered controller overriding ``controller.kind``.
    fmi : {2, 3}
        FMI version.
    overrides : Mapping[str, Any], optional
        Dotted keys set on the scenario first (as ``onepedal run --set``).
    source_only : bool
        Leave the binary out (the FMU then carries only its sources; ``fmpy compile`` builds it).

    Returns
    -------
    Path
        The FMU written.

    Raises
    ------
    FmuError
        An unknown kind or FMI version, a controller on the Python protocol (no C code to put in
        an FMU), FMPy missing, or a failed compilation.
    ScenarioError
        A scenario or override that does not validate.
    """
    if kind not in KINDS:
        raise FmuError(f"unknown FMU kind '{kind}' (one of {', '.join(KINDS)})")
    if fmi not in (2, 3):
        raise FmuError(f"--fmi must be 2 or 3, got {fmi!r}")
    if controller is not None and not isinstance(controller, str):
        raise FmuError("an FMU holds the C core: a controller written in Python (the protocol) cannot go into one")
    if controller == "mpc":
        raise FmuError("the MPC runs on the Python protocol (OSQP), not in the C core: it cannot go into an FMU")
    out = Path(out)
    if out.suffix != ".fmu":
        raise FmuError(f"the FMU's file name must end in .fmu, got '{out.name}'")
    sc = load_scenario(scenario, overrides)
    c = compile_scenario(sc, controller=controller, trace=False)
    params, targets = _plan(sc, kind, c)
    files = _source_files(fmi)
    model_id = re.sub(r"[^A-Za-z0-9_]", "_", out.stem) or "onepedal"
    if model_id[0].isdigit():
        model_id = "_" + model_id
    resource = _resource_text(kind, c, params, targets)
    token = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "onepedal:" + hashlib.sha256(resource.encode()).hexdigest())) + "}"
    label = getattr(sc, "_source", None) or sc.name
    desc = (f"onepedal {kind} of scenario '{sc.name}' ({label}), controller {c.loop['controller']['kind']}, "
            f"{sc.mode} mode")
    md = _model_description(fmi, kind, model_id, token, sc, c, params, files, desc)
    with tempfile.TemporaryDirectory() as td:
        root = Path(td)
        (root / "sources").mkdir()
        for f, arc in files:
            dst = root / "sources" / arc
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(f, dst)
        (root / "sources" / "buildDescription.xml").write_text(_build_description(files, model_id))
        (root / "resources").mkdir()
        (root / "resources" / _RESOURCE).write_text(resource)
        (root / "modelDescription.xml").write_text(md)
        (root / "documentation").mkdir()
        (root / "documentation" / "index.html").write_text(
            f"<html><body><h1>{escape(desc)}</h1><p>Built by onepedal from its C core. Inputs, outputs and the "
            "call order are described in the project's docs/fmu.md.</p></body></html>\n")
        if not source_only:
            _add_binary(root, files, model_id, fmi)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".part")
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for p in sorted(root.rglob("*")):
                if p.is_file():
                    zf.write(p, p.relative_to(root).as_posix())
        os.replace(tmp, out)  # never a half-written FMU under the asked name
    return out


def _add_binary(root: Path, files: list[tuple[Path, str]], model_id: str, fmi: int) -> None:
    """The platform binary: built once per source hash (by FMPy's build) and copied under the model's name."""
    ext = {"win32": ".dll", "darwin": ".dylib"}.get(sys.platform, ".so")
    plat = _platform_dir(fmi)
    cache = _cache_dir() / _sources_hash(files)
    lib = cache / f"onepedal{ext}"
    if not lib.is_file():
        with tempfile.TemporaryDirectory() as bt:
            b = Path(bt)
            shutil.copytree(root / "sources", b / "sources")
            (b / "modelDescription.xml").write_text((root / "modelDescription.xml").read_text())
            build_binary(b)
            built = list((b / "binaries").rglob(f"*{ext}"))
            if not built:
                raise FmuError("compiling the FMU gave no binary")
            cache.mkdir(parents=True, exist_ok=True)
            part = cache / f"onepedal{ext}.{os.getpid()}.part"
            shutil.copyfile(built[0], part)
            os.replace(part, lib)
    dst = root / "binaries" / plat / f"{model_id}{ext}"
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(lib, dst)


# --------------------------------------------------------------------------- a master

def _slave(path: Path, name: str):
    from fmpy import extract, read_model_description

    md = read_model_description(str(path))
    d = extract(str(path))
    if md.fmiVersion.startswith("2"):
        from fmpy.fmi2 import FMU2Slave

        f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=name)
        f.instantiate()
        get, put = f.getReal, f.setReal
    else:
        from fmpy.fmi3 import FMU3Slave

        f = FMU3Slave(guid=md.instantiationToken, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=name)
        f.instantiate()
        get, put = f.getFloat64, f.setFloat64
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return md, d, f, vr, get, put


def cosimulate(plant: Any, controller: Any, *, stop_time: float | None = None,
               start_values: Mapping[str, float] | None = None) -> dict:
    """Connect a plant FMU and a controller FMU by name and step them as the closed loop does.

    A Gauss-Seidel master on FMPy's ``FMU2Slave`` / ``FMU3Slave``: at each tick t_k the plant's
    outputs go to the controller's inputs of the same name; ``controller.doStep(t_k, dt)`` computes
    the command held over [t_k, t_k + dt); its ``torque_request``, ``brake_f`` and ``brake_r`` go to
    the plant, whose outputs at t_k are then read (they include sim.torque_steady_init's start
    torque at t = 0), and ``plant.doStep(t_k, dt)`` integrates to t_k + dt. This is the order of
    ``onepedal run``, so the traces agree with it (docs/fmu.md).

    Parameters
    ----------
    plant, controller : str or Path
        FMUs written by :func:`export_fmu` (``plant`` and ``controller`` kinds), FMI 2 or 3.
    stop_time : float, optional
        End of the run [s] (default: the controller FMU's default experiment).
    start_values : Mapping[str, float], optional
        Parameters set in both FMUs where they have them (``vehicle.mass``), before initialization.

    Returns
    -------
    dict
        ``t`` (n + 1 points), every plant output (n + 1 values) and every controller output (n values:
        the command over each tick), as numpy arrays.
    """
    pm, pdir, p, pvr, pget, pput = _slave(Path(plant), "plant")
    cm, cdir, c, cvr, cget, cput = _slave(Path(controller), "controller")
    try:
        dt = float(cm.defaultExperiment.stepSize)
        t_end = float(stop_time if stop_time is not None else cm.defaultExperiment.stopTime)
        n = int(round(t_end / dt))
        for f, vr, put, md in ((p, pvr, pput, pm), (c, cvr, cput, cm)):
            if md.fmiVersion.startswith("2"):
                f.setupExperiment(startTime=0.0)
                f.enterInitializationMode()
            else:
                f.enterInitializationMode(startTime=0.0)
            for k, v in (start_values or {}).items():
                if k in vr:
                    put([vr[k]], [float(v)])
            f.exitInitializationMode()
        pouts = [v.name for v in pm.modelVariables if v.causality == "output"]
        couts = [v.name for v in cm.modelVariables if v.causality == "output"]
        links = [v.name for v in cm.modelVariables if v.causality == "input" and v.name in pvr]
        back = [k for k in ("torque_request", "brake_f", "brake_r") if k in pvr and k in cvr]
        pv, cv = [pvr[k] for k in pouts], [cvr[k] for k in couts]
        lp, lc = [pvr[k] for k in links], [cvr[k] for k in links]
        bp = [pvr[k] for k in back]
        P = np.empty((n + 1, len(pouts)))
        C = np.empty((n, len(couts)))
        for k in range(n):
            t = k * dt
            cput(lc, pget(lp))
            c.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
            C[k] = cget(cv)
            pput(bp, [C[k][couts.index(x)] for x in back])
            P[k] = pget(pv)
            p.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
        P[n] = pget(pv)
        out = {"t": np.arange(n + 1) * dt}
        out.update({k: P[:, i] for i, k in enumerate(pouts)})
        out.update({f"controller.{k}" if k in out else k: C[:, i] for i, k in enumerate(couts)})
        return out
    finally:
        for f in (p, c):
            try:
                f.terminate()
            except Exception:  # noqa: BLE001 - a failed FMU may refuse terminate; free it anyway
                pass
            f.freeInstance()
        shutil.rmtree(pdir, ignore_errors=True)
        shutil.rmtree(cdir, ignore_errors=True)
