"""The layering of docs/architecture.md, checked on the imports (ast) of every module.

Every ``import`` and ``from ... import`` anywhere in a module counts, including the ones inside
functions: a lazy import is still a dependency. Three rules, each with a test that feeds the
checker a synthetic module breaking it:

1. a module imports only its own package ("room") and what :data:`RULES` allows it, and every
   allowed room is on a lower floor (:data:`FLOORS`): no import runs up a layer;
2. no private name (``_x``: a module or an object) is imported from another package;
3. no import circles among egress modules.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("continuum", "discrete", "comparison", "figures", "scenes")

STUDY_LEVEL = ("comparison.models", "comparison.stats", "comparison.columns", "comparison.records",
               "comparison.pipeline", "comparison.runs", "comparison.calibrate", "comparison.analysis",
               "comparison.reports", "continuum", "discrete", "figures")

# (module prefix, the egress modules it may import besides its own package); the longest prefix
# that matches a module decides. "comparison.columns" is a leaf of column-name constants that every
# layer shares (it imports nothing of egress).
RULES: dict[str, tuple[str, ...]] = {
    "figures": (),
    "scenes": (),
    "continuum": (),
    "discrete": ("continuum", "comparison.columns"),
    "comparison": ("comparison.columns",),
    "comparison.columns": (),
    "comparison.stats": ("comparison.columns",),
    # the base of the run machinery: scene schema, progress protocol, store, report sections
    "comparison.pipeline": ("continuum.validate",),
    # records: shipped datasets, loaders, exporters (atomic writes through the store), replays
    "comparison.records": ("comparison.columns", "comparison.stats", "comparison.pipeline.store", "discrete"),
    # analyses of records and runs: numbers from tables (no simulation)
    "comparison.analysis": ("comparison.columns", "comparison.stats", "comparison.records", "comparison.pipeline",
                            "continuum", "discrete"),
    # the report sections' text (Markdown from a study's tables and fits)
    "comparison.reports": ("comparison.columns", "comparison.stats", "comparison.records", "comparison.analysis",
                           "comparison.pipeline", "continuum", "figures"),
    "comparison.models": ("comparison.pipeline.scene", "comparison.pipeline.progress", "comparison.columns",
                          "comparison.stats", "comparison.records", "continuum", "discrete"),
    # running scenes: one run, sweeps, executors, a study's task pool (above the models)
    "comparison.runs": ("comparison.models", "comparison.pipeline", "comparison.columns"),
    "comparison.calibrate": ("comparison.stats", "comparison.columns", "comparison.records", "comparison.pipeline",
                             "comparison.runs", "continuum", "discrete", "figures"),
    "comparison.studies": STUDY_LEVEL,
    # the command line: anything; nothing imports it
    "comparison.commands": ("comparison", "continuum", "discrete", "figures"),
}
TOP_FLOOR = "comparison.commands"

# The floors, low to high: a room may import only rooms on lower floors (and its own). Rooms on one
# floor know nothing of each other.
FLOORS: dict[str, int] = {
    "continuum": 0, "figures": 0, "scenes": 0, "comparison.columns": 0,
    "discrete": 1, "comparison.stats": 1, "comparison.pipeline": 1, "comparison": 1,
    "comparison.records": 2,
    "comparison.models": 3, "comparison.analysis": 3,
    "comparison.runs": 4, "comparison.reports": 4,
    "comparison.calibrate": 5,
    "comparison.studies": 6,
    "comparison.commands": 7,
}

# Violations known when this test was written, each to be removed by the owner of the module.
PENDING: set[tuple[str, str]] = {
    # the calibration report's renderers live in the study (issue 23 moves them to calibrate/report.py)
    ("comparison.commands.calibrate", "comparison.studies.calibration._comp_md"),
    ("comparison.commands.calibrate", "comparison.studies.calibration._fit_md"),
}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


MODULES = _modules()


def _import_targets(name: str, path: Path, source: str | None = None):
    """Every (module, imported name or None) pair of ``name``'s import statements, relative imports
    resolved (``import a.b``: ("a.b", None); ``from a import b``: ("a", "b"))."""
    tree = ast.parse(path.read_text() if source is None else source, filename=str(path))
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from ((a.name, None) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base[: len(base) - node.level + (1 if is_pkg else 0)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            yield from ((mod, a.name) for a in node.names)


def _imports(name: str, path: Path, source: str | None = None) -> set[str]:
    """Egress modules imported by a module (``from pkg import mod`` counts as ``pkg.mod``)."""
    found = {mod if obj is None else (f"{mod}.{obj}" if f"{mod}.{obj}" in MODULES else mod)
             for mod, obj in _import_targets(name, path, source)}
    return {m for m in found if m.split(".")[0] in PACKAGES}


def _rule(name: str) -> str:
    return max((p for p in RULES if name == p or name.startswith(p + ".")), key=len)


def _within(target: str, prefixes) -> bool:
    return any(target == p or target.startswith(p + ".") for p in prefixes)


def _own_package(name: str) -> str:
    rule = _rule(name)
    return rule if rule != "comparison" else name


def _private_imports(name: str, path: Path, source: str | None = None) -> set[str]:
    """Private names (a module or object ``_x``; dunders aside) that ``name`` imports from
    another package, as dotted ``module.name`` strings."""
    own = _own_package(name)
    out = set()
    for mod, obj in _import_targets(name, path, source):
        t = mod if obj is None else f"{mod}.{obj}"
        if t.split(".")[0] not in PACKAGES or _within(t, (own,)):
            continue
        if any(part.startswith("_") and not part.startswith("__") for part in t.split(".")):
            out.add(t)
    return out


def test_every_module_is_covered():
    assert {"comparison.commands.main", "comparison.models.shell", "continuum.shell_model", "figures.fig2"} <= set(MODULES)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_follow_the_layers(name):
    rule = _rule(name)
    allowed = RULES[rule] + (_own_package(name),)
    bad = sorted(t for t in _imports(name, MODULES[name])
                 if not _within(t, allowed) and (name, t) not in PENDING)
    assert not bad, f"{name} (layer {rule!r}) imports {bad}; allowed: {sorted(allowed)} (docs/architecture.md)"


def test_every_room_has_a_floor_and_allows_only_lower_floors():
    assert set(RULES) == set(FLOORS)
    for room, allowed in RULES.items():
        for target in allowed:
            t_room = _rule(target)
            assert FLOORS[t_room] < FLOORS[room], (f"{room} (floor {FLOORS[room]}) may import {target} "
                                                   f"(floor {FLOORS[t_room]}): an import up a layer")


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_private_name_crosses_a_package(name):
    bad = sorted(t for t in _private_imports(name, MODULES[name]) if (name, t) not in PENDING)
    assert not bad, f"{name} imports private names of another package: {bad} (make them public there)"


def test_the_checker_sees_an_upward_and_a_private_import():
    """A synthetic model adapter importing a study (three floors up) and a private kernel of
    discrete: both rules report it; a private module of its own package is fine."""
    src = ("from comparison.columns import PARTICLE\n"
           "def f():\n    from comparison.studies.hopper import run_tasks\n"
           "    from discrete._hopper_kernels import overlaps\n    from . import _helpers\n")
    fake = ROOT / "comparison" / "models" / "fake.py"
    found = _imports("comparison.models.fake", fake, src)
    allowed = RULES[_rule("comparison.models.fake")] + (_own_package("comparison.models.fake"),)
    assert sorted(t for t in found if not _within(t, allowed)) == ["comparison.studies.hopper"]
    assert FLOORS[_rule("comparison.studies.hopper")] > FLOORS["comparison.models"]
    assert _private_imports("comparison.models.fake", fake, src) == {"discrete._hopper_kernels.overlaps"}


def test_nothing_imports_the_cli():
    importers = sorted(f"{n} -> {t}" for n, p in MODULES.items() if not _within(n, (TOP_FLOOR,))
                       for t in _imports(n, p) if _within(t, (TOP_FLOOR,)) and (n, t) not in PENDING)
    assert not importers, f"{importers}: {TOP_FLOOR} is the top floor, nothing below imports it"


def test_the_checker_sees_a_lazy_upward_import():
    src = "import numpy\n\ndef f():\n    from ..commands.main import main\n    from continuum import solver\n"
    found = _imports("comparison.models.fake", ROOT / "comparison" / "models" / "fake.py", src)
    assert found == {"comparison.commands.main", "continuum.solver"}
    assert not _within("comparison.commands.main", RULES["comparison.models"])


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative): every import
    circle among the given modules, each as a sorted list of its members."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in graph:
                    continue
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    x = stack.pop()
                    on.discard(x)
                    comp.append(x)
                    if x == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def _import_graph() -> dict[str, set[str]]:
    return {n: {t for t in _imports(n, p) if t in MODULES and t != n} for n, p in MODULES.items()}


def test_no_import_circles():
    # lazy imports count (as above): a circle through a function-level import is still a circle
    circles = _cycles(_import_graph())
    assert not circles, "import circles among egress modules (move what both sides share into its own module): " \
        + "; ".join(" <-> ".join(c) for c in circles)


def test_the_cycle_finder_sees_a_circle():
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": {"f"}, "f": set()}
    assert _cycles(g) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []
    # the real graph plus one upward edge closes a circle the checker must report
    g = _import_graph()
    g["comparison.stats"] = set(g["comparison.stats"]) | {"comparison.studies.calibration"}
    assert any("comparison.studies.calibration" in c and "comparison.stats" in c for c in _cycles(g))
