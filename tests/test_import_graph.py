"""The package's import graph, read from the source with ``ast`` (nothing is imported): no circle, no import up a
floor, no private name taken from another module, and imports inside functions only of optional or heavy packages.

The floors below are the package's layout (docs/architecture.md, where things are): a module imports, at module
level, only modules of its own floor or of floors below it. A new module gets a floor here (the test says so).
"""
from __future__ import annotations

import ast
import fnmatch
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parent.parent / "src"
PKG = "onepedal"

#: Floors, from the ground up: (what the floor is, its modules; ``*`` matches a subpackage's modules).
FLOORS: list[tuple[str, list[str]]] = [
    ("the compiled core and what reads only it: the stage registry, profiles, cycles, progress bars, the Python "
     "controller protocol, what a run records, the version",
     ["onepedal._core", "onepedal.version", "onepedal.stages", "onepedal.profiles", "onepedal.cycles",
      "onepedal.progress", "onepedal.protocol", "onepedal.records"]),
    ("the scenario schema", ["onepedal.schema"]),
    ("scenarios: load and validate", ["onepedal.scenario"]),
    ("scenarios: compile for the core", ["onepedal.compile"]),
    ("beside a run: warnings, files, the MPC, the error bounds, the FMU, the trace invariants",
     ["onepedal.checks", "onepedal.store", "onepedal.mpc", "onepedal.bounds", "onepedal.fmu", "onepedal.invariants"]),
    ("the result records and their loaders", ["onepedal.results"]),
    ("the runs", ["onepedal.simulate", "onepedal.batch"]),
    ("studies of runs: figures, the league table, campaigns", ["onepedal.plots", "onepedal.compare", "onepedal.campaign"]),
    ("the sweep: spec", ["onepedal.sweep.spec"]),
    ("the sweep: plan", ["onepedal.sweep.planning"]),
    ("the sweep: the study directory", ["onepedal.sweep.store"]),
    ("the sweep: running the chunks", ["onepedal.sweep.run"]),
    ("the sweep's face", ["onepedal.sweep"]),
    ("the package's face", ["onepedal"]),
    ("the report: the paper's numbers", ["onepedal.report.data"]),
    ("the report: how it decides and prints", ["onepedal.report.rules"]),
    ("the report's sections, the assumption study, the sweep's report",
     ["onepedal.report.bounds", "onepedal.report.friction", "onepedal.report.league", "onepedal.report.pedal",
      "onepedal.report.study", "onepedal.report.sweep", "onepedal.report.vehicles", "onepedal.report.curves"]),
    ("the report", ["onepedal.report.build"]),
    ("the report's face", ["onepedal.report"]),
    ("front ends: the command line, the generated pages", ["onepedal.cli", "onepedal.docs"]),
]

#: Compiled extension modules of the package (no .py source).
EXTENSIONS = {"onepedal._core"}

#: The only packages a function may import inside its body, and why.
LAZY_OK = {
    "pyarrow": "optional (the parquet extra): Parquet tables, sweeps",
    "pandas": "optional (not a dependency): Result.to_pandas, BatchResult.to_pandas",
    "dask": "optional (the dask extra): sweeps on a cluster",
    "fmpy": "optional (the fmu extra): FMU export and co-simulation",
    "osqp": "optional (the mpc extra): the MPC's QP solver",
    "matplotlib": "heavy (about 0.8 s to import): loaded at the first figure",
    "scipy": "heavy (0.5-1.3 s to import): only the bound LPs, the MPC, a sweep's sampling and ranks",
}

#: Private names still taken across modules (none: a name another module needs is public); no entry may be added.
PRIVATE_PENDING: set = set()


def _modules(src: Path = SRC) -> dict[str, tuple[Path, bool]]:
    """Module name -> (file, is a package's __init__) of every .py file of the package."""
    out = {}
    for p in sorted((src / PKG).rglob("*.py")):
        parts = list(p.relative_to(src).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_pkg else parts)] = (p, is_pkg)
    return out


def _resolve(mod: str, is_pkg: bool, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _is_module(name: str, mods) -> bool:
    return name in mods or name in EXTENSIONS


def _owner(name: str, mods) -> str | None:
    """The package module that an imported dotted name lives in."""
    while name and not _is_module(name, mods):
        name = name.rpartition(".")[0]
    return name or None


def _in_function(node, parents) -> bool:
    while node in parents:
        node = parents[node]
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            return True
    return False


def _type_checking_only(node, parents) -> bool:
    while node in parents:
        node = parents[node]
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            return True
    return False


def read_graph(src: Path = SRC) -> dict:
    """The package's imports: module-level edges, imports inside functions, private names taken from other modules.

    Returns a dict with ``modules`` (name -> file), ``edges`` (module -> the package modules it imports at
    module level), ``lazy`` ((module, line, imported name) inside a function body) and ``private``
    ((importer, source module, name) of every private name imported, or read as an attribute of an imported
    module, from another package module).
    """
    mods = _modules(src)
    edges: dict[str, set[str]] = {m: set() for m in mods}
    lazy, private = [], set()
    for mod, (path, is_pkg) in mods.items():
        tree = ast.parse(path.read_text(), str(path))
        parents = {c: n for n in ast.walk(tree) for c in ast.iter_child_nodes(n)}
        module_names: dict[str, str] = {}  # local name -> package module it is bound to
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [(a.name, None, a.asname) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(mod, is_pkg, node)
                targets = [(base, a.name, a.asname) for a in node.names]
            else:
                continue
            inside = _in_function(node, parents)
            for base, name, asname in targets:
                full = f"{base}.{name}" if name else base
                if inside:
                    lazy.append((mod, node.lineno, full))
                if base != PKG and not base.startswith(PKG + "."):
                    continue
                is_mod = _is_module(full, mods)
                owner = full if is_mod else _owner(base, mods)
                if is_mod:
                    module_names[asname or (name or full.split(".")[0])] = full
                elif name and name.startswith("_") and not name.startswith("__") and owner != mod:
                    private.add((mod, owner, name))
                if not inside and not _type_checking_only(node, parents) and owner and owner != mod \
                        and owner not in EXTENSIONS:
                    edges[mod].add(owner)
        for node in ast.walk(tree):  # module._name of a module imported above
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in module_names and node.attr.startswith("_")
                    and not node.attr.startswith("__") and module_names[node.value.id] not in EXTENSIONS):
                private.add((mod, module_names[node.value.id], node.attr))
    return {"modules": mods, "edges": edges, "lazy": lazy, "private": private}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The circles of a graph: its strongly connected components of more than one node (Tarjan), or a node
    importing itself."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in edges.get(v, ()):
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def floor_of(mod: str) -> int | None:
    """The floor (index into FLOORS) of a module, or None when it has none."""
    for i, (_, pats) in enumerate(FLOORS):
        if any(fnmatch.fnmatchcase(mod, p) for p in pats):
            return i
    return None


def upward(edges: dict[str, set[str]]) -> list[tuple[str, str]]:
    """Module-level imports from a lower floor up to a higher one: (importer, imported)."""
    return sorted((a, b) for a, bs in edges.items() for b in bs
                  if floor_of(a) is not None and floor_of(b) is not None and floor_of(b) > floor_of(a))


@pytest.fixture(scope="module")
def graph():
    return read_graph()


def test_every_module_has_one_floor(graph):
    names = set(graph["modules"]) | EXTENSIONS
    homeless = sorted(m for m in names if floor_of(m) is None)
    assert not homeless, f"give these modules a floor in FLOORS: {homeless}"
    twice = sorted(m for m in names if sum(any(fnmatch.fnmatchcase(m, p) for p in pats) for _, pats in FLOORS) > 1)
    assert not twice, f"on more than one floor: {twice}"


def test_no_import_circle(graph):
    assert not cycles(graph["edges"]), f"modules that import each other in a loop: {cycles(graph['edges'])}"


def test_no_import_up_a_floor(graph):
    up = upward(graph["edges"])
    assert not up, "imports from a lower floor up to a higher one (importer -> imported): " + ", ".join(
        f"{a} -> {b}" for a, b in up)


def test_imports_inside_functions_are_of_optional_or_heavy_packages_only(graph):
    bad = [(m, line, name) for m, line, name in graph["lazy"] if name.split(".")[0] not in LAZY_OK]
    assert not bad, ("imports inside a function of what is neither optional nor heavy (import it at the top of "
                     f"the module): {bad}")


def test_no_private_name_crosses_modules(graph):
    new = sorted(graph["private"] - PRIVATE_PENDING)
    assert not new, ("private names taken from another module (make the name public: no underscore, in the "
                     f"module's __all__, with a docstring; or move it where both can import it): {new}")
    gone = sorted(PRIVATE_PENDING - graph["private"])
    assert not gone, f"made public or gone: strike from PRIVATE_PENDING: {gone}"


def test_the_checks_see_a_circle_and_an_upward_import():
    """The graph reader itself: a circle made through a chain, and an import up a floor, are found."""
    edges = {"onepedal.records": {"onepedal.schema"}, "onepedal.schema": {"onepedal.scenario"},
             "onepedal.scenario": {"onepedal.records"}}
    assert cycles(edges) == [["onepedal.records", "onepedal.scenario", "onepedal.schema"]]
    assert ("onepedal.records", "onepedal.schema") in upward(edges)
