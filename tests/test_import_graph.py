"""Dependencies point one way: the package import graph has no cycle, and sufia.records is a leaf.

The graph is read from the source with ``ast`` (every import, lazy ones inside functions too: a
dependency taken late is still a dependency), one node per package: sim, tasks, planner, store,
replay, reports, records, llm, perception, cli, and the top-level modules of sufia.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# Where each installed package's source lives (pyproject.toml's package-dir).
SOURCE_DIRS = {"sufia": ROOT / "sufia", "sufia.store": ROOT / "store", "sufia.replay": ROOT / "replay",
               "sufia.reports": ROOT / "reports"}


def modules() -> dict[str, Path]:
    found = {}
    for package, directory in SOURCE_DIRS.items():
        for path in directory.rglob("*.py"):
            parts = [p for p in path.relative_to(directory).with_suffix("").parts if p != "__init__"]
            found[".".join([package, *parts])] = path
    return found


def imported_modules(module: str, path: Path) -> set[str]:
    """Absolute names of the sufia modules ``module`` imports (relative imports resolved)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                names.add(".".join(base + ([node.module] if node.module else [])))
            elif node.module:
                names.add(node.module)
    return {name for name in names if name == "sufia" or name.startswith("sufia.")}


def node_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "sufia"


def package_graph() -> dict[str, dict[str, set[tuple[str, str]]]]:
    """node -> node it imports -> the (importer, imported) module pairs behind the edge."""
    graph: dict[str, dict[str, set[tuple[str, str]]]] = defaultdict(lambda: defaultdict(set))
    for module, path in modules().items():
        for target in imported_modules(module, path):
            if node_of(target) != node_of(module):
                graph[node_of(module)][node_of(target)].add((module, target))
    return graph


def cycles(graph) -> list[list[str]]:
    """Strongly connected components of more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for target in graph.get(node, {}):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in list(graph):
        if node not in index:
            visit(node)
    return found


def describe(graph, component: list[str]) -> str:
    return "; ".join(f"{a} -> {b} ({', '.join(sorted(f'{m} imports {t}' for m, t in graph[a][b])[:3])})"
                     for a in component for b in component if b in graph.get(a, {}))


def test_the_graph_is_read_from_every_package():
    graph = package_graph()
    assert {"sim", "tasks", "planner", "store", "replay", "reports", "records"} <= set(graph) | {"records"}
    assert "records" in graph["store"] and "records" in graph["sim"] and "store" in graph["replay"]


def test_the_package_import_graph_has_no_cycle():
    graph = package_graph()
    found = cycles(graph)
    assert not found, "import cycles: " + " | ".join(describe(graph, c) for c in found)


def test_the_cycle_finder_finds_a_cycle():
    graph = {"sim": {"tasks": {("sufia.sim.a", "sufia.tasks.b")}}, "tasks": {"sim": {("sufia.tasks.b", "sufia.sim.c")}},
             "store": {"records": set()}}
    assert cycles(graph) == [["sim", "tasks"]]
    assert "sim -> tasks (sufia.sim.a imports sufia.tasks.b)" in describe(graph, ["sim", "tasks"])


@pytest.mark.parametrize("low", ["records", "store"])
def test_lower_layers_do_not_import_the_ones_above(low):
    above = {"records": {"sim", "tasks", "planner", "store", "replay", "reports", "llm", "perception", "cli", "runner",
                         "errors"},
             "store": {"sim", "tasks", "planner", "replay", "reports", "llm", "perception", "cli", "runner"}}[low]
    graph = package_graph()
    assert not above & set(graph.get(low, {})), {b: sorted(graph[low][b]) for b in above & set(graph.get(low, {}))}


def test_records_is_a_leaf_at_run_time_too():
    """Importing sufia.records loads no other sufia module (and neither numpy's nor pydantic's users)."""
    loaded = subprocess.run(
        [sys.executable, "-c", "import sys, sufia.records; print('\\n'.join(sorted(sys.modules)))"],
        capture_output=True, text=True, check=True).stdout.split()
    ours = [m for m in loaded if m == "sufia" or m.startswith("sufia.")]
    assert ours and all(m == "sufia" or m.startswith("sufia.records") for m in ours), ours
    assert not {"mujoco", "mcap", "sqlalchemy", "rosbags"} & set(loaded)
