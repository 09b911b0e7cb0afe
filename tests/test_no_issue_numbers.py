"""Users do not know the project's issue numbers: no product text cites one (scenarios, docs, output,
sources, benchmarks). Generated pages come from these sources, so they are covered too."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PATTERN = re.compile(r"\b[Ii]ssues? ?#?\d+|\([Ii]ssue[:)]")
PLACES = ["src/onepedal", "core", "docs", "examples", "benchmarks", "tools", "README.md"]
SUFFIXES = {".py", ".toml", ".md", ".c", ".h", ".cpp", ".txt", ".csv"}


def _files():
    for place in PLACES:
        p = ROOT / place
        for f in ([p] if p.is_file() else sorted(p.rglob("*"))):
            if f.is_file() and f.suffix in SUFFIXES and "_build" not in f.parts:
                yield f


@pytest.mark.parametrize("path", list(_files()), ids=lambda f: str(f.relative_to(ROOT)))
def test_no_issue_number(path):
    bad = [f"{path.relative_to(ROOT)}:{i}: {line.strip()[:120]}"
           for i, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1)
           if PATTERN.search(line)]
    assert not bad, "\n".join(bad)
