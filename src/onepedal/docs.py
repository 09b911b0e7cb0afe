"""Generate the reference pages from their one source of truth.

* ``docs/scenarios.md`` from the pydantic scenario models (:mod:`onepedal.schema`):
  every key with its type, unit, default, range, source and description.
* ``docs/cli.md`` from the argparse parser of :mod:`onepedal.cli` (help texts and
  epilogs), with the output files' metrics and trace columns from the C core.
* ``docs/stages.md`` from the C core's stage registry (``_core.stages()``): every
  stage kind of the loop with its field table (C name, scenario key, unit, range).

Run ``python -m onepedal.docs`` (``make docs``) after changing the schema or the
CLI; ``python -m onepedal.docs --check`` exits 1 when a page is stale. A test
regenerates the pages in memory and compares.
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib
import inspect
import re
import sys
import typing
from pathlib import Path
from typing import Any, Iterable

from pydantic import BaseModel

from . import schema as S
from . import cli
from .batch import BATCH_KEYS
from .cycles import CYCLES
from .profiles import MAX_CSV_BYTES
from .records import METRICS, TRACE_COLUMNS
from .scenario import MAX_SCENARIO_BYTES, list_scenarios
from .stages import CAP_NAMES, CONFIG_FIELDS, REGISTRY, ROLES, kinds_giving, needs
from .sweep import ParamSpec, SweepSpec, TraceSpec

__all__ = ["scenario_reference", "cli_reference", "stage_reference", "pages", "write", "main"]

_HELP_WIDTH = 100  # fixed, so that the page does not depend on the terminal


# --------------------------------------------------------------------------- helpers

def _cell(text: Any) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _fmt_value(v: Any) -> str:
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "`true`" if v else "`false`"
    if isinstance(v, float):
        return f"`{v!r}`"
    if isinstance(v, int):
        return f"`{v}`"
    if isinstance(v, str):
        return f'`"{v}"`'
    if isinstance(v, list):
        return "`[]`" if not v else f"`{v!r}`"
    return f"`{v!r}`"


def _num(x: float) -> str:
    return f"{x:g}"


def _interval(meta: dict) -> str:
    lo, hi = meta.get("lo"), meta.get("hi")
    left = "(" if (lo is None or meta.get("lo_open")) else "["
    right = ")" if (hi is None or meta.get("hi_open")) else "]"
    return f"{left}{'-inf' if lo is None else _num(lo)}, {'inf' if hi is None else _num(hi)}{right}"


def _strip_optional(ann: Any) -> Any:
    if typing.get_origin(ann) is typing.Union:
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return ann


def _type_name(ann: Any) -> str:
    ann = _strip_optional(ann)
    origin = typing.get_origin(ann)
    if origin is typing.Literal:
        return "choice"
    if origin in (list, typing.List):
        return "array of tables"
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return "table"
    return {float: "float", int: "integer", bool: "boolean", str: "string"}.get(ann, str(ann))


def _choices(ann: Any) -> list | None:
    ann = _strip_optional(ann)
    if typing.get_origin(ann) is typing.Literal:
        return list(typing.get_args(ann))
    return None


def _meta(field) -> dict:
    return dict(field.json_schema_extra) if isinstance(field.json_schema_extra, dict) else {}


def _default(field) -> Any:
    if field.is_required():
        return "required"
    if field.default_factory is not None:
        v = field.default_factory()
        return "(table)" if isinstance(v, BaseModel) else _fmt_value(v)
    return _fmt_value(field.default)


def _key(field_name: str, field) -> str:
    return field.alias or field_name


def _table(rows: Iterable[list[str]]) -> list[str]:
    out = ["| key | type | unit | default | range | source | description |",
           "|---|---|---|---|---|---|---|"]
    out += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return out


def _rows(model: type[BaseModel], prefix: str, *, profile: type[S.ProfileBase] | None = None) -> list[list[str]]:
    rows = []
    for name, f in model.model_fields.items():
        ann = f.annotation
        meta = _meta(f)
        key = f"`{prefix}{_key(name, f)}`"
        typ = _type_name(ann)
        ch = _choices(ann)
        if "unit" in meta:
            unit, rng = meta["unit"], _interval(meta)
        elif ch is not None:
            unit, rng = "-", ", ".join(f"`{c}`" for c in ch)
        elif typ == "float" and profile is not None:
            unit = "`unit`"
            rng = "; ".join(f"{u}: {_interval(profile.value_meta(u))}" for u in profile.VALUE_RANGES)
        elif typ == "float":  # segment values: in the unit of their profile
            unit, rng = "profile `unit`", "see the profile"
        elif typ == "boolean":
            unit, rng = "-", "`true`, `false`"
        elif typ == "array of tables":
            unit, rng = "-", f"at most {f.metadata[0].max_length if f.metadata else S.MAX_SEGMENTS} segments"
        else:
            unit, rng = "-", "-"
        if name == "cycle":
            rng = ", ".join(f"`{c}`" for c in CYCLES)
        source = meta.get("source", "-")
        rows.append([key, typ, unit, _default(f), rng, source, f.description or ""])
    return rows


def _sub_models(model: type[BaseModel]) -> list[tuple[str, type[BaseModel]]]:
    out = []
    for name, f in model.model_fields.items():
        ann = _strip_optional(f.annotation)
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            out.append((_key(name, f), ann))
    return out


# --------------------------------------------------------------------------- scenarios.md

def _consistency() -> list:
    """The cross-key checks: the schema's rule table, each chosen stage's own check, what stages need of each other,
    and the profiles' rules."""
    out = [f"{text}." for _, _, _, _, text in S.CROSS_KEY_RULES]
    out.append(f"A traced run at most {S.MAX_TRACE_ROWS:,} trace rows (raise `sim.trace_every`, 0 for none, or run "
               "without a trace: a metrics-only run of any length uses the same memory).")
    checked = [f"`{role}.kind = \"{n}\"`" for role in ROLES for n, st in REGISTRY[role].items() if st.has_check]
    out.append("Each chosen stage checks its own keys beyond their ranges (the core's check, which names the key): "
               + ", ".join(checked) + ". A stage the scenario does not choose is not checked.")
    for cap in CAP_NAMES:
        need = [f"`{role}.kind = \"{n}\"`" for role in ROLES for n in REGISTRY[role] if cap in needs(role, n)]
        give = [f"`{role}.kind` {', '.join(kinds_giving(role, cap))}" for role in ROLES if kinds_giving(role, cap)]
        if need:
            out.append(f"{', '.join(need)} needs `{cap}`, which {' or '.join(give)} give.")
    out.append("`controller.mu_source = \"estimated\"` needs `mu_hat`, which "
               + " or ".join(f"`{role}.kind` {', '.join(kinds_giving(role, 'mu_hat'))}" for role in ROLES
                             if kinds_giving(role, "mu_hat")) + " give.")
    return out + _PROFILE_RULES


_PROFILE_RULES = [
    "`reference.cycle` is required when `reference.kind = \"cycle\"`.",
    "Road friction: `tire.D` times every scale (or every `mu` value) of `road.friction` in (0, 1.5].",
    "Grade: the grade profile plus `road.grade_offset` within [-45, 45] deg (checked on its knots).",
    "A profile gives `segments` or `csv`, not both.",
]


def scenario_reference() -> str:
    """The scenario reference page (Markdown), generated from the schema models."""
    L: list[str] = []
    L += ["<!-- generated by `python -m onepedal.docs` from src/onepedal/schema.py; do not edit -->",
          "# Scenario reference", "",
          "A scenario is a TOML file (or a built-in name, or a Python mapping) with the keys below. Every key is",
          "optional: a missing key takes its default, so `onepedal show NAME` prints the fully resolved scenario",
          "and `onepedal run` accepts that output back unchanged. Dotted overrides (`--set vehicle.mass=1500`,",
          "`simulate(..., overrides={...})`) get exactly the checks a file gets.", "",
          "Checked at the edge (`onepedal validate FILE`, exit 2 with one line per problem, naming the file,",
          "the key, the value and the allowed range):", "",
          "- unknown or misspelled keys are refused, with the closest key suggested;",
          "- types are strict: a string (`\"1.5\"`) or a boolean is not a number, and `\"true\"` or `1` is not a",
          "  boolean; an integer key (`sim.substeps`) refuses `2.0`;",
          "- numbers must be finite (TOML's `nan` and `inf` are refused) and inside the range given below;",
          "  `(` `)` exclude the bound, `[` `]` include it;",
          "- duplicate keys and malformed TOML are refused with the line quoted;",
          f"- a scenario file may be at most {MAX_SCENARIO_BYTES:,} bytes (1 MiB), a CSV profile at most "
          f"{MAX_CSV_BYTES:,} bytes.", "",
          "Units are SI unless a profile's `unit` key says otherwise. *Source* says where a default comes from:",
          "a table or section of the paper, `assumption: why` for values the paper leaves open",
          "(`docs/paper-notes.md n` is item n of docs/paper-notes.md, the errata and open values of the paper), or `convention`.", ""]

    L += ["## Top level", ""]
    top = [r for r in _rows(S.Scenario, "") if r[1] != "table"]
    L += _table(top) + [""]
    L += ["Tables: " + ", ".join(f"[`{k}`](#{k})" for k, _ in _sub_models(S.Scenario)) + ".", ""]

    for key, model in _sub_models(S.Scenario):
        L += [f"## {key}", "", (model.__doc__ or "").strip().splitlines()[0], ""]
        own = [r for r in _rows(model, f"{key}.") if r[1] != "table"]
        if own:
            L += _table(own) + [""]
        for sub, sm in _sub_models(model):
            if issubclass(sm, S.ProfileBase):
                L += _profile_section(f"{key}.{sub}", sm)
            else:  # a stage's own table, [controller.pid]: read only when the scenario chooses that stage
                L += [f"### `{key}.{sub}`", "", (sm.__doc__ or "").strip().splitlines()[0], ""]
                L += _table(_rows(sm, f"{key}.{sub}.")) + [""]

    names = [f"`{k}`" for k in S.PROFILE_MODELS]
    L += ["## Profiles", "",
          ", ".join(names[:-1]) + " and",
          names[-1] + " are profiles: a `base` value, plus either step/ramp `segments` or a `csv` series.",
          "", "### Segments", "",
          "`segments` is an array of tables; each one is a step `{ start, end, value }` or a ramp",
          "`{ start, end, from, to }` over `[start, end)`, in time [s] or position [m] after the profile's `by`.",
          "A later segment overrides an earlier one where they overlap; outside every segment the profile is",
          f"`base`. At most {S.MAX_SEGMENTS} segments per profile (use a CSV series for more).", "",
          "The core evaluates every profile from its knots at each controller tick (nothing is sampled",
          "ahead). A profile in time takes its value from the left at the last tick, so a segment that ends",
          "at `sim.t_end` holds to the end of the run; a profile in position is read at the car's position.",
          "Past its first and last knot a profile holds its end values. The reference speed and position",
          "come from the profile by exact integration: `x_ref` is `initial.x0` plus the integral of `v_ref`",
          "(speed, cycle and acceleration references), and `v_ref` is `initial.v0` plus the integral of",
          "`a_ref` (acceleration references).", ""]
    L += _table(_rows(S.Segment, "segments[].")) + [""]
    L += ["### CSV series", "",
          "`csv = \"path.csv\"` replaces `segments` (a relative path is relative to the scenario file; the",
          "built-ins' to their folder). The file has one header row and at least two data rows:", "",
          "```text", "t_s,v_kmh        # by = \"time\": first column t_s [s]; by = \"position\": x_m [m]",
          "0,0", "10,50", "30,50", "```", "",
          "The value column is in the profile's `unit`; a column name that states another unit by its last",
          "`_` part (`v_kmh` for km/h, `_mps`, `_mps2`, `_deg`, `_rad`, `_pct`, `_mu`, `_scale`) while the",
          "profile's `unit` says otherwise is refused (set `unit` or rename the column; the example above needs",
          "`unit = \"km/h\"`). Between rows the profile is linear, beyond",
          "the ends it holds the first or last value. Refused, with the file and line named: a UTF-8",
          "byte-order mark, `;` or tab separators, decimal commas (`1,5`), empty cells, non-numeric, NaN or",
          "infinite cells, a time (or position) that is not strictly increasing (duplicates included), a header",
          "only, more than one value column, files over the size limit. CRLF line ends and `#` comment lines",
          "are accepted.", ""]

    L += ["## Cross-key checks", ""] + [f"- {c}" for c in _consistency()] + [""]

    L += ["## Built-in scenarios", "", "| name | purpose |", "|---|---|"]
    L += [f"| `{n}` | {_cell(d)} |" for n, d in list_scenarios().items()] + [""]
    L += _presets_section()
    L += ["## Drive cycles", "", "`reference.kind = \"cycle\"` with `reference.cycle` = one of:", "",
          "| cycle | description |", "|---|---|"]
    L += [f"| `{n}` | {_cell(d)} |" for n, d in CYCLES.items()] + [""]
    L += ["## Example", "", "A dry road with an ice patch tied to position (built-in `friction-step`):", "",
          "```toml", "name = \"ice\"", "mode = \"speed\"", "", "[tire]", "D = 1.0", "", "[controller]",
          "mu_usable = 0.9", "", "[initial]", "v0 = 25.0", "", "[sim]", "t_end = 30.0", "", "[road.friction]",
          "by = \"position\"", "unit = \"mu\"", "segments = [{ start = 300.0, end = 400.0, value = 0.1 }]", "```", ""]
    return "\n".join(L)


def _presets_section() -> list[str]:
    """The vehicle presets (src/onepedal/data/vehicles.toml): each key a preset sets, its value and its source."""
    L = ["## Vehicle presets", "",
         "`vehicle.preset = NAME` makes the scenario's keys default to the preset's: a key the scenario gives (in the "
         "file, the mapping or with `--set`) wins, and a key the preset does not set keeps the paper car's default. "
         "Derived values say how they were derived; the published consumption figure of each is what "
         "docs/model.md compares a simulation with.", ""]
    for name, p in S.PRESETS.items():
        L += [f"### `{name}`", "", _cell(p["description"]), ""]
        keys = p.get("keys", {})
        if keys:
            L += ["| key | value | source |", "|---|---|---|"]
            L += [f"| `{k}` | `{e['value']!r}` | {_cell(e['source'])} |" for k, e in keys.items()]
            L += [""]
        pub = p.get("published")
        if pub:
            cyc = ", ".join(f"{c} {w:g}" for c, w in pub["cycles"].items())
            L += [f"Published consumption: {pub['value']:g} {pub['unit']} ({_cell(pub['basis'])}; cycles {cyc}): "
                  f"{_cell(pub['source'])}.", ""]
    return L


def _profile_section(key: str, model: type[S.ProfileBase]) -> list[str]:
    L = [f"### {key}", "", (model.__doc__ or "").strip().splitlines()[0] + " Values of `base`, the segments "
         "and the CSV value column are in `unit`, within: "
         + "; ".join(f"`{u}` {_interval(model.value_meta(u))}" for u in model.VALUE_RANGES) + ".", ""]
    L += _table(_rows(model, f"{key}.", profile=model)) + [""]
    return L


# --------------------------------------------------------------------------- cli.md

def _fixed_width(parser: argparse.ArgumentParser) -> None:
    fc = parser.formatter_class
    parser.formatter_class = functools.partial(fc, width=_HELP_WIDTH, max_help_position=32)


def cli_reference() -> str:
    """The command-line reference page (Markdown), from the argparse parser's help and epilogs."""
    parser = cli.build_parser()
    _fixed_width(parser)
    subs = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            subs = dict(action.choices)
    L = ["<!-- generated by `python -m onepedal.docs` from src/onepedal/cli.py; do not edit -->",
         "# Command line: `onepedal`", "",
         "Every command prints its examples with `--help`. Exit codes: "
         f"`{cli.EXIT_OK}` ok, `{cli.EXIT_BAD_INPUT}` bad input (scenario, key, value, file: nothing is written), "
         f"`{cli.EXIT_DIVERGED}` the run diverged or stopped early (results up to then are written), "
         f"`{cli.EXIT_CHECK}` `run --check` found a physical invariant violated (results are written), "
         f"`{cli.EXIT_ERROR}` unexpected error.", "",
         "Scenario keys, units, ranges and defaults: [scenarios.md](scenarios.md).", "",
         "```text", parser.format_help().rstrip(), "```", ""]
    for name, sp in subs.items():
        _fixed_width(sp)
        L += [f"## onepedal {name}", "", "```text", sp.format_help().rstrip(), "```", ""]
    L += ["## Output files", "",
          "`onepedal run` writes `OUT/metrics.json`, a flat JSON object: `scenario`, `mode`, `controller`,",
          "`status` (`ok`, `diverged`, `nonfinite`, `wheel_lift`, `off_path`), `t_end` [s] and the metrics below (SI units).",
          "", "| metric | unit | description |", "|---|---|---|"]
    L += [f"| `{n}` | {_cell(u)} | {_cell(d)} |" for n, u, d in METRICS] + [""]
    L += ["`OUT/trace.csv` (or `trace.parquet` with `--format parquet`) has one header row and one row per",
          "controller tick (`sim.trace_every`), with these columns:", "",
          "| column | unit | description |", "|---|---|---|"]
    L += [f"| `{n}` | {_cell(u)} | {_cell(d)} |" for n, u, d in TRACE_COLUMNS] + [""]
    return "\n".join(L)


def stage_reference() -> str:
    """Markdown reference of the loop's registered stages, from the C registry (op_loop.h)."""
    def rows(fields) -> list[str]:
        out = ["| field (C) | filled from | unit | range | description |", "|---|---|---|---|---|"]
        for f in fields:
            rng = ", ".join(f"{i} = {c}" for i, c in enumerate(f.choices)) if f.choices else f.range_text()
            out.append(f"| `{f.name}` | `{f.key}` | {_cell(f.unit)} | {_cell(rng)} | {_cell(f.desc)} |")
        return out

    L = ["# Stages of the control loop", "",
         "Generated by `python -m onepedal.docs` from the C core's registry (`core/include/onepedal/op_loop.h`);",
         "do not edit. Each tick runs sensor -> estimator -> driver -> controller -> actuator (the paper's Fig. 7",
         "with the driver, who says what the controller is asked for, between); a scenario picks each stage by",
         "name (`sensor.kind`, `estimator.kind`, `driver.kind`, `controller.kind`, `actuator.kind`) and the",
         "fields are filled from the scenario keys in the second column (a product",
         "`a*b` multiplies two keys). An unknown name is refused with the registered names; a value outside a",
         "field's range is refused by the core as well as by the schema. Adding a stage: docs/extending.md.", ""]
    for role in ROLES:
        L += [f"## {role}", ""]
        for name, st in REGISTRY[role].items():
            L += [f"### `{name}`", "", st.summary + ".", ""]
            L += (rows(st.fields) if st.fields else ["No parameters."]) + [""]
    L += ["## run configuration (`op_sim_config`)", "",
          "Not a stage: the runner's own settings, filled by `compile_scenario` (the ranges are the core's",
          "preconditions; the scenario schema's are narrower).", ""]
    L += rows(CONFIG_FIELDS) + [""]
    return "\n".join(L)


# --------------------------------------------------------------------------- writing

def sweep_spec_reference() -> str:
    """docs/sweep-spec.md: every key of a sweep spec (onepedal.sweep) and the keys a sweep may vary."""
    def typename(ann) -> str:
        ann = _strip_optional(ann)
        origin, args = typing.get_origin(ann), typing.get_args(ann)
        if origin in (list, typing.List):
            inner = {str: "strings", float: "numbers", int: "integers"}.get(args[0], "values")
            return f"array of {inner}"
        if origin in (dict, typing.Dict):
            return "table of `params.KEY` tables" if args and args[1] is ParamSpec else "table of scenario keys"
        return _type_name(ann)

    def rows(model, prefix: str) -> list[str]:
        out = ["| key | type | default | description |", "|---|---|---|---|"]
        for name, f in model.model_fields.items():
            ch = _choices(f.annotation)
            typ = ", ".join(f"`{c}`" for c in ch) if ch else typename(f.annotation)
            out.append(f"| `{prefix}{name}` | {_cell(typ)} | {_cell(_default(f))} | {_cell(f.description or '')} |")
        return out

    lines = ["# Sweep spec reference", "",
             "Generated from `onepedal.sweep` (`python -m onepedal.docs`); the walk-through is "
             "[sweeps.md](sweeps.md). A spec is TOML; an unknown key is refused, naming it.", "",
             "## Top level", ""] + rows(SweepSpec, "") + [
             "", "## `params.\"KEY\"`: how a key varies", "",
             "Give `values` (a list), a grid (`lo`, `hi`, `n`, with `sampler = \"grid\"`) or a distribution "
             "`dist` (sampled studies). Every value, bound and mean must lie in the key's range (below).", ""
             ] + rows(ParamSpec, "") + ["", "## `traces`", ""] + rows(TraceSpec, "traces.") + [
             "", "## Keys a sweep may vary", "",
             "The numeric keys of these tables, as `simulate_batch` varies them (units and ranges of "
             "[scenarios.md](scenarios.md)):", "", "| key | unit | range |", "|---|---|---|"]
    for k, meta in sorted(BATCH_KEYS.items()):
        lines.append(f"| `{k}` | {_cell(meta.get('unit', '-'))} | {_cell(_interval(meta))} |")
    return "\n".join(lines) + "\n"


#: The public Python API, module -> names (None: the module's ``__all__``), in the order of
#: docs/api.md. One list: the API page is generated from it, and tests/test_docstrings.py
#: checks that each of these has a docstring that documents every argument.
API: dict[str, list[str] | None] = {
    "onepedal": None,
    "onepedal.plots": ["plot_runs", "PLOT_WHAT", "RUN_COLORS"],
    "onepedal.compare": ["compare", "CompareResult", "respects_friction", "tracking_scenarios", "DEFAULT_CONTROLLERS"],
    "onepedal.sweep": ["sweep", "load_sweep", "load_spec", "plan", "SweepSpec", "ParamSpec", "TraceSpec", "SweepResult",
                       "SweepError"],
    "onepedal.report.sweep": ["sweep_report", "sensitivity"],
    "onepedal.invariants": ["check", "Invariant", "CheckReport", "INVARIANTS"],
    "onepedal.campaign": ["run_campaign", "random_scenario", "CampaignResult"],
    "onepedal.checks": ["run_flags", "flag_warnings", "FLAGS"],
    "onepedal.report": ["reproduce", "ReportData"],
    "onepedal.report.study": ["assumption_study", "check_fit_budget"],
    "onepedal.fmu": ["export_fmu", "cosimulate", "parameters", "variables", "Parameter", "build_binary", "sources_dir",
                     "FmuError"],
    "onepedal.protocol": ["PythonController", "PyFC"],
    "onepedal.mpc": ["MPC"],
    "onepedal.stages": ["REGISTRY", "names", "stage", "Stage", "Field", "UnknownStage"],
    "onepedal.scenario": ["scenario_to_toml", "apply_overrides", "parse_value"],
    "onepedal.compile": ["compile_scenario", "Compiled"],
    "onepedal.cycles": ["CYCLES", "list_cycles", "load_cycle", "DriveCycle"],
    "onepedal.bounds": ["ErrorBound", "traction_limits", "unconditional_bound", "conditional_bound"],
    "onepedal.progress": ["enabled", "bar"],
}


def api_names() -> list[tuple[str, str, Any]]:
    """(module, name, object) of every entry of :data:`API`, in order."""
    out = []
    for modname, names in API.items():
        mod = importlib.import_module(modname)
        for n in (names if names is not None else [n for n in mod.__all__ if not n.startswith("__")]):
            out.append((modname, n, getattr(mod, n)))
    return out


def api_records() -> list[str]:
    """Full names of the API's records: dataclasses, pydantic models and protocols.

    Their fields are documented under "Attributes" (dataclasses) or in the schema (pydantic), not
    as constructor "Parameters"; docs/conf.py tells numpydoc's validation so, and
    tests/test_docstrings.py checks the fields instead.
    """
    return [f"{m}.{n}" for m, n, obj in api_names() if inspect.isclass(obj) and (
        dataclasses.is_dataclass(obj) or issubclass(obj, BaseModel) or getattr(obj, "_is_protocol", False))]


def _rst_to_md(text: str) -> str:
    """A docstring's first line as Markdown: ``x`` and :role:`~a.b` as code spans."""
    text = re.sub(r":\w+:`~?([^`]+)`", lambda m: f"`{m.group(1)}`", text)
    return text.replace("``", "`")


def _data_comment(modname: str, name: str) -> str:
    """The ``#:`` comment above ``name = ...`` in a module's source (what autodoc shows for data)."""
    src = inspect.getsource(importlib.import_module(modname))
    m = re.search(rf"((?:^#:.*\n)+)^{re.escape(name)}\b[^=\n]*=", src, re.M)
    if not m:
        return ""
    return " ".join(line[2:].strip() for line in m.group(1).splitlines())


def api_reference() -> str:
    """docs/api.md: the autodoc directives of every name of :data:`API`."""
    lines = ["<!-- generated by `python -m onepedal.docs` from onepedal.docs.API; do not edit -->",
             "# Python API", "",
             "Every name below is imported as written (`import onepedal`, `from onepedal.sweep import sweep`). "
             "Units are SI unless a name or a docstring says otherwise; scenario keys, their units and ranges "
             "are in [scenarios.md](scenarios.md), the command line in [cli.md](cli.md).", ""]
    current = None
    entries = api_names()
    for modname, n, obj in entries:
        if modname != current:
            if current is not None:
                lines += ["```", ""]
            current = modname
            mod = importlib.import_module(modname)
            summary = (inspect.getdoc(mod) or "").strip().split("\n\n")[0].replace("\n", " ")
            # a table of the module's names: what a reader of this file (not the built page) sees first
            table = ["| name | what |", "|---|---|"]
            for m2, n2, o2 in entries:
                if m2 == modname:
                    doc = inspect.getdoc(o2) if (callable(o2) or inspect.isclass(o2)) else None
                    if doc is None:
                        doc = _data_comment(m2, n2)
                    first = doc.strip().split("\n\n")[0].replace("\n", " ")
                    table.append(f"| `{n2}` | {_cell(_rst_to_md(first))} |")
            lines += [f"## `{modname}`", "", summary, ""] + table + ["", "```{eval-rst}"]
        full = f"{modname}.{n}"
        if inspect.isclass(obj) and issubclass(obj, BaseException):
            lines.append(f".. autoexception:: {full}")
        elif inspect.isclass(obj):
            lines += [f".. autoclass:: {full}", "   :members:", "   :exclude-members: model_config, model_fields, "
                      "model_computed_fields, model_post_init", ""]
        elif callable(obj):
            lines.append(f".. autofunction:: {full}")
        else:
            lines += [f".. autodata:: {full}", "   :no-value:", ""]
    lines += ["```", ""]
    return "\n".join(lines)


def pages() -> dict[str, str]:
    """File name -> content of every generated page."""
    return {"scenarios.md": scenario_reference(), "cli.md": cli_reference(), "stages.md": stage_reference(),
            "sweep-spec.md": sweep_spec_reference(), "api.md": api_reference()}


def _default_dir() -> Path:
    root = Path(__file__).resolve().parents[2]  # source checkout: <root>/src/onepedal/docs.py
    if (root / "pyproject.toml").is_file():
        return root / "docs"
    return Path.cwd() / "docs"


def write(out_dir: str | Path | None = None) -> list[Path]:
    """Write the pages into ``out_dir`` (default: the checkout's ``docs/``); return the paths."""
    d = Path(out_dir) if out_dir is not None else _default_dir()
    d.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in pages().items():
        p = d / name
        p.write_text(text, encoding="utf-8")
        paths.append(p)
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m onepedal.docs", description="Generate docs/scenarios.md, docs/cli.md and docs/stages.md.")
    ap.add_argument("--out", help="output directory (default: the checkout's docs/)")
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 if a page is stale")
    args = ap.parse_args(argv)
    d = Path(args.out) if args.out else _default_dir()
    if args.check:
        stale = [n for n, t in pages().items() if not (d / n).is_file() or (d / n).read_text(encoding="utf-8") != t]
        for n in stale:
            print(f"{d / n} is stale: run python -m onepedal.docs", file=sys.stderr)
        return 1 if stale else 0
    for p in write(d):
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
