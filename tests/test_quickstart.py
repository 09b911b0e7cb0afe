"""docs/quickstart.md runs as written: every code block, in order, in an empty folder.

Shell blocks run in bash (-e: a failing command fails the test) with this interpreter's
``onepedal`` first on PATH; Python blocks run in one namespace; a TOML block is saved under the
file name of its first line (``# my-car.toml``). The install block (``text``) is the only one not
run: the suite itself was installed by it.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "quickstart.md"
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```\s*$", re.M | re.S)


def blocks() -> list[tuple[str, str]]:
    return [(m.group(1), m.group(2)) for m in FENCE.finditer(PAGE.read_text(encoding="utf-8"))]


def test_the_page_has_every_step_and_only_the_install_block_is_not_run():
    kinds = [k for k, _ in blocks()]
    assert kinds.count("text") == 1 and "make setup" in dict(blocks())["text"]
    assert set(kinds) <= {"text", "sh", "python", "toml"}, set(kinds)
    text = PAGE.read_text()
    for step in ("Run a scenario", "Change a parameter", "Write your own scenario", "A batch", "Plot", "Save and load"):
        assert f". {step}" in text, step


def test_quickstart_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    ns: dict = {"__name__": "__quickstart__"}
    ran = 0
    for i, (kind, body) in enumerate(blocks()):
        where = f"docs/quickstart.md block {i + 1} ({kind})"
        if kind == "sh":
            p = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", body], cwd=tmp_path, env=env,
                               capture_output=True, text=True, timeout=300)
            assert p.returncode == 0, f"{where} exited {p.returncode}:\n{body}\n{p.stdout}\n{p.stderr}"
        elif kind == "python":
            try:
                exec(compile(body, where, "exec"), ns)
            except Exception as exc:  # name the block, then fail with the traceback
                pytest.fail(f"{where} raised {type(exc).__name__}: {exc}\n{body}")
        elif kind == "toml":
            first = body.splitlines()[0]
            m = re.match(r"#\s*(\S+\.toml)\s*$", first)
            assert m, f"{where}: the first line names the file, e.g. '# my-car.toml'"
            (tmp_path / m.group(1)).write_text(body)
        else:
            continue
        ran += 1
    assert ran >= 12
    # what the page promises the reader ends up with
    for f in ("out/fcts/metrics.json", "out/fcts/scenario.toml", "out/fcts/trace.csv", "out/mine.png",
              "out/three.png", "out/mu-usable.csv", "out/estimated/metrics.json"):
        assert (tmp_path / f).is_file(), f
    assert not (tmp_path / "out" / "bad").exists()  # the refused run wrote nothing
