"""The package structure: imports go down the layers only (no package cycle), no product file is
longer than 500 lines, and nothing points outside the repository (docs/architecture.md)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Each package and the packages it may import (docs/architecture.md draws the same picture).
LAYERS: dict[str, set[str]] = {
    "runtime": set(),
    "protocol": {"runtime"},
    "topologies": set(),
    "environment": {"runtime", "protocol"},
    "agent": {"runtime", "protocol", "topologies", "environment"},
    "config": {"runtime", "protocol", "topologies", "environment", "agent"},
    "processes": {"runtime", "protocol", "topologies", "environment", "agent", "config"},
    "coordinator": {"runtime", "protocol", "topologies", "environment", "agent", "config"},
    "experiments": {"runtime", "protocol", "topologies", "environment", "agent", "config", "coordinator"},
    "swarm": {"runtime", "protocol", "topologies", "environment", "agent", "config", "processes", "coordinator",
              "experiments"},
}
PRODUCT_FILES = sorted(p for package in LAYERS for p in (ROOT / package).rglob("*.py"))
PACKAGE = "consensus_swarm"  # the one installed name: consensus_swarm.agent is agent/, and so on (pyproject.toml)
FOLDERS = {*LAYERS, "webview"}


def imported_packages(path: Path) -> set[str]:
    """The project packages ``path`` imports (``if TYPE_CHECKING:`` blocks, type hints only, aside)."""
    tree = ast.parse(path.read_text(), str(path))
    skip = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING"
            for n in ast.walk(node)}
    found = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            found |= {_package(a.name) for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module == PACKAGE:
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(_package(node.module))
    return found & set(LAYERS)


def _package(module: str) -> str:
    """The project package a module path names (``consensus_swarm.agent.ppo``: agent); a bare
    ``agent.ppo`` names none (what is installed is ``consensus_swarm`` alone)."""
    parts = module.split(".")
    return parts[1] if parts[0] == PACKAGE and len(parts) > 1 else f"<bare {parts[0]}>"


def bare_imports(path: Path) -> list[str]:
    """Imports of a project package by its folder's name instead of ``consensus_swarm.NAME``."""
    tree = ast.parse(path.read_text(), str(path))
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 0 and n.module]
    return sorted(m for m in names if m.split(".")[0] in FOLDERS)


def _python_files(root: Path, skip: frozenset[str] = frozenset({".venv", ".git", "build"})) -> list[Path]:
    """Every ``*.py`` under ``root``, not descending into ``skip`` (a virtual environment holds tens
    of thousands of files: walking it cost every test worker most of a second of its collection)."""
    found = []
    for folder, dirs, files in os.walk(root):
        dirs[:] = [d for d in dirs if d not in skip]
        found += [Path(folder) / f for f in files if f.endswith(".py")]
    return sorted(found)


EVERY_FILE = _python_files(ROOT)


def test_every_import_of_the_project_is_by_its_one_name():
    """Product code, tests, benchmarks, examples and docs' scripts import ``consensus_swarm.X``,
    never the folder ``X`` (which an installed copy does not have, and a user's own ``config.py``
    or ``agent/`` would shadow)."""
    wrong = {str(p.relative_to(ROOT)): bare for p in EVERY_FILE if (bare := bare_imports(p))}
    assert not wrong, wrong


@pytest.mark.parametrize("path", PRODUCT_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_go_down_the_layers_only(path):
    package = path.relative_to(ROOT).parts[0]
    wrong = imported_packages(path) - LAYERS[package] - {package}
    assert not wrong, f"{path.relative_to(ROOT)} ({package}) imports {sorted(wrong)}, which are not below it"


def test_the_layers_have_no_cycle():
    seen: set[str] = set()
    order = []
    while len(order) < len(LAYERS):
        ready = [p for p in LAYERS if p not in seen and LAYERS[p] <= seen]
        assert ready, f"a cycle among {sorted(set(LAYERS) - seen)}"
        seen |= set(ready)
        order += ready


def imported_modules(path: Path) -> set[str]:
    """The project modules ``path`` imports anywhere in it (in functions too), by dotted name."""
    tree = ast.parse(path.read_text(), str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names}
    return {name for name in found if name.split(".")[0] in LAYERS}


def module_graph() -> dict[str, set[str]]:
    """Every product module and the product modules it imports (anywhere in it, in functions too)."""
    name = {p: ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__") for p in PRODUCT_FILES}
    imports = {name[p]: imported_modules(p) for p in PRODUCT_FILES}
    return {a: {b for b in found if b != a and b in imports} for a, found in imports.items()}


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles of ``graph``, of any length: its strongly connected components of more
    than one module (Tarjan's algorithm, without recursion), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    top = stack.pop()
                    on_stack.discard(top)
                    component.append(top)
                    if top == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def test_circles_of_any_length_are_found():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"d"}, "d": {"a"}, "e": {"a"}}) == [["a", "b", "c", "d"]]
    assert circles({"a": {"b"}, "b": {"a"}, "c": set()}) == [["a", "b"]]
    assert circles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_no_modules_import_each_other_in_a_circle():
    """Of any length, and not even from inside a function (swarm.cli and swarm.nodes did, through
    the fork server; experiments.data, records, figures and measures did, four in a circle)."""
    found = circles(module_graph())
    assert not found, f"modules that import each other in a circle: {found}"


# experiments/'s packages and the ones of them each may import: storage at the bottom, the yardsticks
# (evaluation) and the grids (running) on it, reports on top.
STUDY_LAYERS = {"store": set(), "evaluation": {"store"}, "running": {"store"}, "reports": {"store", "running", "evaluation"}}


@pytest.mark.parametrize("package", sorted(STUDY_LAYERS))
def test_experiments_packages_import_down_only(package):
    """experiments.store (records, data) imports no figure, yardstick or report; evaluation and running no
    report, nor each other."""
    wrong = set()
    for path in sorted((ROOT / "experiments" / package).glob("*.py")):
        used = {(name.split(".") + [""])[1] for name in imported_modules(path) if name.split(".")[0] == "experiments"}
        assert used <= set(STUDY_LAYERS), f"{path.name} imports experiments' top level"
        wrong |= {f"{path.name} -> {u}" for u in used - STUDY_LAYERS[package] - {package}}
    assert not wrong, f"experiments.{package} imports above it: {sorted(wrong)}"


@pytest.mark.parametrize("path", PRODUCT_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_product_file_is_over_500_lines(path):
    assert len(path.read_text().splitlines()) <= 500


def test_nothing_points_outside_the_repository():
    texts = [*PRODUCT_FILES, *(ROOT / "tests").glob("*.py"), ROOT / "README.md", *(ROOT / "docs").glob("*.md"),
             *(ROOT / "deploy").rglob("*.md")]
    for path in texts:
        if path == Path(__file__):
            continue
        text = path.read_text()
        for needle in ("../shared", "REFERENCE.md", "/work/"):
            assert needle not in text, f"{path.relative_to(ROOT)} points outside the repository ({needle})"


def test_ruff_finds_nothing():
    """pyproject.toml's [tool.ruff]: unused and unsorted imports, syntax, and lines over its line-length."""
    result = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", str(ROOT)], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-500:]
