"""The Examples sections of the API's docstrings run as doctests (the API reference shows them)."""
from __future__ import annotations

import doctest
import importlib

import pytest

from onepedal import docs

MODULES = sorted({m for m, _, _ in docs.api_names()} | {"onepedal.simulate", "onepedal.store", "onepedal.batch"})


@pytest.mark.parametrize("modname", MODULES)
def test_docstring_examples_run(modname, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    mod = importlib.import_module(modname)
    res = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert res.failed == 0, f"{modname}: {res.failed} of {res.attempted} examples failed (run it with -s to see)"


def test_some_examples_ran():
    n = sum(doctest.testmod(importlib.import_module(m), optionflags=doctest.ELLIPSIS, verbose=False).attempted
            for m in ("onepedal.simulate", "onepedal.store", "onepedal.cycles"))
    assert n >= 10
