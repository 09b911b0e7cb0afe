"""Property-based fuzzing of the scenario loader (Hypothesis).

Random scenarios near the real ones (real, misspelled and random keys; values of random
types: nan, inf, huge, negative, zero, strings, booleans, arrays, nested tables), as
mappings and as TOML text (sometimes corrupted, sometimes with a random CSV profile), go
through ``load_scenario`` + ``compile_scenario``. The only exceptions allowed are
ScenarioError and CsvError; nothing may hang.
"""
from __future__ import annotations

import math
import tempfile
import typing
from pathlib import Path

import pytest

from conftest import no_hang
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

import tomli_w

from onepedal import schema
from onepedal.profiles import CsvError
from onepedal.scenario import ScenarioError, load_scenario
from onepedal.compile import compile_scenario


def _paths(model: type[BaseModel], prefix=()):
    for name, f in model.model_fields.items():
        key = prefix + (f.alias or name,)
        yield key
        ann = f.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            yield from _paths(ann, key)


PATHS = list(_paths(schema.Scenario))
SEG_KEYS = ["start", "end", "value", "from", "to", "vlaue", "form", "stop"]
WORDS = ["fcts", "fc", "speed", "position", "time", "deg", "percent", "mu", "scale", "km/h", "m/s", "cycle",
         "wltc3b", "us06", "nope", "", "1.5", "true", "nan", "x.csv", "p.csv", "../p.csv", "/nonexistent/x.csv"]

SPECIAL = [math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, 1.0, 0.5, 2.0, 1e-300, 1e300, -1e300, 1e9, -1e9,
           0.01, 0.1, 1e-4, 45.0, 100.0, 1346.0]

numbers = st.one_of(
    st.sampled_from(SPECIAL),
    st.floats(min_value=-1e3, max_value=1e3, allow_nan=False),
    st.integers(min_value=-10, max_value=2000),
    st.sampled_from([2**63 - 1, -(2**63), 10**400, 0]),
)
scalars = st.one_of(numbers, st.booleans(), st.sampled_from(WORDS), st.text(max_size=8))


def _segment():
    return st.dictionaries(st.sampled_from(SEG_KEYS), st.one_of(numbers, scalars), max_size=5)


values = st.recursive(
    st.one_of(scalars, st.lists(_segment(), max_size=4)),
    lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(st.sampled_from(WORDS + SEG_KEYS), inner,
                                                                          max_size=3)),
    max_leaves=8,
)


def _near(key: str) -> st.SearchStrategy[str]:
    """The key, or a misspelling of it."""
    return st.one_of(
        st.just(key),
        st.just(key[:-1]) if len(key) > 1 else st.just(key + "_"),
        st.just(key + "s"),
        st.just(key.upper()),
        st.text(alphabet="abcdefghijklmnopqrstuvwxyz_.", min_size=1, max_size=6),
    )


def _field(path):
    model = schema.Scenario
    f = None
    for part in path:
        if model is None:
            return None
        f = next((f for n, f in model.model_fields.items() if part in (n, f.alias)), None)
        if f is None:
            return None
        ann = f.annotation
        model = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
    return f


def _plausible(path) -> st.SearchStrategy:
    """A value of the right type, mostly inside the key's range: reaches compile more often."""
    f = _field(path)
    if f is None:
        return values
    meta = f.json_schema_extra if isinstance(f.json_schema_extra, dict) else {}
    ann = f.annotation
    args = [a for a in typing.get_args(ann) if a is not type(None)]
    if typing.get_origin(ann) is typing.Literal:
        return st.sampled_from(typing.get_args(ann))
    if path[-1] == "segments":
        seg = st.fixed_dictionaries({"start": st.floats(-10, 50), "end": st.floats(-10, 60)}).flatmap(
            lambda d: st.one_of(st.fixed_dictionaries({**{k: st.just(v) for k, v in d.items()},
                                                       "value": st.floats(-50, 50)}),
                                st.fixed_dictionaries({**{k: st.just(v) for k, v in d.items()},
                                                       "from": st.floats(-50, 50), "to": st.floats(-50, 50)})))
        return st.lists(seg, max_size=4)
    if "unit" in meta and meta.get("lo") is not None and meta.get("hi") is not None:
        lo, hi = float(meta["lo"]), float(meta["hi"])
        if ann is int:
            return st.integers(int(lo) - 1, min(int(hi), 10) + 1)
        return st.one_of(st.floats(lo, hi), st.sampled_from([lo, hi]))
    if ann is float or float in args:
        return st.floats(-5, 5)
    if ann is bool:
        return st.booleans()
    if ann is str or str in args:
        return st.sampled_from(WORDS)
    return values


@st.composite
def scenarios(draw):
    raw: dict = {"sim": {"t_end": 2.0}}  # short by default, so compile stays cheap
    for _ in range(draw(st.integers(min_value=0, max_value=6))):
        path = list(draw(st.sampled_from(PATHS)))
        if draw(st.integers(0, 3)) == 0:  # a misspelled or random key, one time in four
            path[-1] = draw(_near(path[-1]))
        node = raw
        for part in path[:-1]:
            nxt = node.get(part)
            if not isinstance(nxt, dict):
                nxt = node[part] = {}
            node = nxt
        leaf = path[-1]
        if draw(st.integers(0, 2)) > 0:  # a plausible value two times in three
            node[leaf] = draw(_plausible(tuple(path)))
        elif leaf == "segments":
            node[leaf] = draw(st.one_of(st.lists(_segment(), max_size=4), values))
        else:
            node[leaf] = draw(values)
    return raw


def _toml_text(raw: dict) -> str | None:
    try:
        return tomli_w.dumps(raw)
    except (TypeError, ValueError):  # a value TOML cannot hold (tomli_w refuses it)
        return None


CSV_BODIES = st.one_of(
    st.sampled_from([
        "t_s,v\n0,1\n1,2\n",
        "x_m,v\n0,1\n10,0.5\n",
        "t_s,v\n0,1\n0,2\n",
        "t_s;v\n0;1\n1;2\n",
        "t_s,v\n",
        "\ufefft_s,v\n0,1\n1,2\n",
        "t_s,v\r\n0,1\r\n1,2\r\n",
        "t_s,v\n0,1,5\n1,2,5\n",
        "t_s,v\n0,nan\n1,2\n",
        "t_s,v\n0,\n1,2\n",
        "t_s,v\n0,1e308\n1,-1e308\n",
    ]),
    st.text(alphabet="t_sxmv,;.0123456789-e\n\r #", max_size=60),
)


def _check(fn):
    try:
        sc = fn()
        compile_scenario(sc, trace=False)
    except (ScenarioError, CsvError):
        pass


@pytest.fixture(autouse=True)
def _no_hang():
    yield from no_hang(120)


FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                        HealthCheck.data_too_large])


@FUZZ
@given(raw=scenarios())
def test_random_mappings_raise_only_scenario_errors(raw):
    _check(lambda: load_scenario(raw))


@FUZZ
@given(raw=scenarios(), cut=st.integers(min_value=0, max_value=400), junk=st.sampled_from(
    ["", "=", "[", "]]", "\"", "\n[vehicle]\n", "\nmass = 1\nmass = 2\n", "\x00", "é", "{", "nan", "\t"]),
    csv=CSV_BODIES, use_csv=st.booleans(), prefix=st.sampled_from(["", "\ufeff"]))
def test_random_toml_files_raise_only_scenario_errors(raw, cut, junk, csv, use_csv, prefix):
    with tempfile.TemporaryDirectory() as d:
        if use_csv:
            Path(d, "p.csv").write_text(csv, encoding="utf-8")
            where = raw.setdefault("road", {})
            if isinstance(where, dict):
                prof = where.setdefault(("friction", "grade", "curvature")[cut % 3], {})
                if isinstance(prof, dict):
                    prof["csv"] = "p.csv"
                    prof.pop("segments", None)
                    if cut % 2 == 0:
                        prof["by"] = "position"
        text = _toml_text(raw)
        if text is None:
            return
        if junk:  # corrupt the document at a random place
            i = cut % (len(text) + 1)
            text = text[:i] + junk + text[i:]
        p = Path(d, "s.toml")
        p.write_text(prefix + text, encoding="utf-8")
        _check(lambda: load_scenario(p))


@FUZZ
@given(key=st.sampled_from(["/".join(p) for p in PATHS]), value=values)
def test_random_overrides_raise_only_scenario_errors(key, value):
    _check(lambda: load_scenario("paper-speed", {key.replace("/", "."): value, "sim.t_end": 2.0}))


def test_valid_random_profiles_compile():
    """A sanity anchor for the fuzz: a mapping that the strategies can produce is accepted."""
    sc = load_scenario({"sim": {"t_end": 2.0}, "road": {"grade": {"unit": "percent", "segments": [
        {"start": 0.0, "end": 1.0, "from": 0.0, "to": 10.0}]}}})
    c = compile_scenario(sc)
    # a ramp from 0% to 10% is 5% halfway (as the file says), i.e. atan(0.05), not half of atan(0.1)
    assert c.sampled()["grade_rad"][50] == pytest.approx(math.atan(0.05), abs=1e-7)
