"""Every public function and argument has a docstring entry (as python-control's test_docstrings).

The public API is onepedal.docs.API, the list docs/api.md is generated from. Named checks:
- every function, method and property of it has a docstring;
- every argument of a function or method is in its numpydoc "Parameters" (or "Other Parameters"),
  and nothing is documented there that the signature lacks;
- every field of a record (a dataclass) is under its "Attributes"; every field of a pydantic
  model has a description (the generated pages show it);
- an exception documents its constructor's arguments;
- docs/api.md is not stale.
"""
from __future__ import annotations

import dataclasses
import inspect
from pathlib import Path

import pytest

numpydoc = pytest.importorskip("numpydoc.docscrape")
from numpydoc.docscrape import NumpyDocString  # noqa: E402
from pydantic import BaseModel  # noqa: E402

from onepedal import docs  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
API = docs.api_names()


def _documented(doc: str, sections=("Parameters", "Other Parameters")) -> set[str]:
    nd = NumpyDocString(doc)
    out = set()
    for sec in sections:
        for p in nd[sec]:
            for name in p.name.split(","):
                out.add(name.strip())
    return out


def _check_callable(qual: str, fn, skip_first: bool) -> list[str]:
    doc = inspect.getdoc(fn)
    if not doc:
        return [f"{qual}: no docstring"]
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):  # a builtin without a signature
        return []
    params = list(sig.parameters.values())[1 if skip_first else 0:]
    want = {("*" if p.kind == p.VAR_POSITIONAL else "**" if p.kind == p.VAR_KEYWORD else "") + p.name for p in params}
    have = _documented(doc)
    out = [f"{qual}: argument '{n}' has no entry under Parameters" for n in sorted(want - have)]
    out += [f"{qual}: '{n}' is documented but not an argument" for n in sorted(have - want)]
    return out


def _own_members(cls):
    for name, member in vars(cls).items():
        if name.startswith("_"):
            continue
        yield name, member


def problems_of(modname: str, name: str, obj) -> list[str]:
    qual = f"{modname}.{name}"
    out: list[str] = []
    if inspect.isclass(obj):
        doc = inspect.getdoc(obj)
        if not doc:
            return [f"{qual}: no docstring"]
        if dataclasses.is_dataclass(obj):
            have = _documented(doc, ("Attributes", "Parameters"))
            out += [f"{qual}: field '{f.name}' has no entry under Attributes" for f in dataclasses.fields(obj)
                    if f.name not in have]
        elif issubclass(obj, BaseModel):
            for fname, f in obj.model_fields.items():
                meta = f.json_schema_extra if isinstance(f.json_schema_extra, dict) else {}
                if not (f.description or meta.get("desc") or meta.get("description")):
                    out.append(f"{qual}: field '{fname}' has no description")
        elif issubclass(obj, BaseException) or "__init__" in vars(obj):
            if not getattr(obj, "_is_protocol", False):
                out += _check_callable(qual, obj, skip_first=False)
        for mname, member in _own_members(obj):
            if issubclass(obj, BaseModel) and (mname.startswith("model_") or mname in obj.model_fields):
                continue
            if isinstance(member, property):
                if not member.__doc__:
                    out.append(f"{qual}.{mname}: property without a docstring")
            elif isinstance(member, (classmethod, staticmethod)):
                out += _check_callable(f"{qual}.{mname}", member.__func__, isinstance(member, classmethod))
            elif inspect.isfunction(member):
                out += _check_callable(f"{qual}.{mname}", member, skip_first=True)
    elif callable(obj):
        out += _check_callable(qual, obj, skip_first=False)
    return out


def test_the_api_list_names_real_objects():
    assert len(API) > 40
    assert {"simulate", "simulate_batch", "load_result", "load_batch", "plot_runs", "sweep", "export_fmu"} <= \
        {n for _, n, _ in API}


@pytest.mark.parametrize("modname, name, obj", API, ids=[f"{m}.{n}" for m, n, _ in API])
def test_public_name_is_documented(modname, name, obj):
    bad = problems_of(modname, name, obj)
    assert not bad, "\n".join(bad)


def test_the_checker_finds_a_missing_argument():
    def f(a, b):
        """Do.

        Parameters
        ----------
        a : int
            A.
        c : int
            Not an argument.
        """

    assert problems_of("x", "f", f) == ["x.f: argument 'b' has no entry under Parameters",
                                        "x.f: 'c' is documented but not an argument"]

    def g(a):
        pass

    assert problems_of("x", "g", g) == ["x.g: no docstring"]


def test_api_md_is_not_stale():
    page = (ROOT / "docs" / "api.md").read_text(encoding="utf-8")
    assert page == docs.api_reference(), "docs/api.md is stale: run `python -m onepedal.docs`"
