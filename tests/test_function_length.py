"""Functions a maintainer can hold in their head: none in the Python package over 120 lines, docstring
included (the C core's longest, op_fmu_load at 183 lines, is still to split)."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 120


def test_no_python_function_is_longer_than_the_limit():
    long = []
    for p in sorted((ROOT / "src" / "onepedal").rglob("*.py")):
        for n in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.end_lineno - n.lineno + 1 > MAX_LINES:
                long.append(f"{p.name}:{n.name} ({n.end_lineno - n.lineno + 1} lines)")
    assert not long, long
