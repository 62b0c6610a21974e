"""The package graph stays a stack (issue 26.1): no package imports another that imports it
back, at module level or inside a function, and the layers docs/architecture.md draws hold."""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from pathlib import Path

from .conftest import REPO

PACKAGE_ROOT = REPO / "backend" / "imulab"

# Each package may import only packages of a lower layer or its own (docs/architecture.md).
LAYERS: list[set[str]] = [
    {"paths", "versioned_json", "so3"},  # file places, versioned JSON, rotations
    {"rig"},  # the rig's config and kinematics
    {"data"},  # the sweep, its documents, plans, mountings
    {"calibration"},  # the fits and their contract
    {"devices", "storage", "noise", "fusion"},
    {"acquisition", "jobs", "interop"},  # the sweep executor; jobs; other tools' formats
    {"service", "learning"},  # the run engine; the neural routes
    {"server"},
    {"commands"},  # the CLI's sub-commands (`serve` starts the server)
    {"cli"},
]


def package_of(path: Path) -> str:
    parts = path.relative_to(PACKAGE_ROOT).parts
    return parts[0] if len(parts) > 1 else parts[0].removesuffix(".py")


def is_module(name: str) -> bool:
    return (PACKAGE_ROOT / name).is_dir() or (PACKAGE_ROOT / f"{name}.py").is_file()


def imported_packages(path: Path) -> set[str]:
    """The imulab packages `path` imports anywhere in it (functions and TYPE_CHECKING too)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names: list[str] = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
            if node.module == "imulab":  # `from imulab import jobs`, not `__version__`
                names = [f"imulab.{a.name}" for a in node.names if is_module(a.name)]
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        found |= {n.split(".")[1] for n in names if n.startswith("imulab.")}
    return found


def package_graph() -> dict[str, dict[str, list[str]]]:
    """package → imported package → the files that import it."""
    graph: dict[str, dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
    for path in sorted(PACKAGE_ROOT.rglob("*.py")):
        here = package_of(path)
        for there in imported_packages(path) - {here}:
            graph[here][there].append(str(path.relative_to(PACKAGE_ROOT)))
    return graph


def test_no_package_imports_one_that_imports_it_back() -> None:
    graph = package_graph()

    def reaches(start: str, goal: str) -> bool:
        seen, todo = set(), [start]
        while todo:
            node = todo.pop()
            if node == goal:
                return True
            if node not in seen:
                seen.add(node)
                todo.extend(graph.get(node, {}))
        return False

    cycles = [
        f"{a} → {b} ({', '.join(files)}) and back"
        for a, targets in graph.items()
        for b, files in targets.items()
        if reaches(b, a)
    ]
    assert cycles == [], "\n".join(cycles)


def test_each_package_imports_only_from_the_layers_below_it() -> None:
    layer_of = {package: k for k, layer in enumerate(LAYERS) for package in layer}
    graph = package_graph()
    assert set(graph) <= set(layer_of), f"packages with no layer: {set(graph) - set(layer_of)}"
    upward = [
        f"{a} (layer {layer_of[a]}) imports {b} (layer {layer_of[b]}) in {', '.join(files)}"
        for a, targets in graph.items()
        for b, files in targets.items()
        if layer_of[b] >= layer_of[a]
    ]
    assert upward == [], "\n".join(upward)


def test_the_graph_reader_sees_function_level_imports(tmp_path: Path) -> None:
    """The check itself: an import hidden in a function still counts."""
    source = tmp_path / "hidden.py"
    source.write_text("def f():\n    from imulab.server.app import create_app\n")
    assert imported_packages(source) == {"server"}


def test_every_file_docs_architecture_names_exists() -> None:
    """The map cannot rot: each `path` it names is a file or folder of the package (or the
    repository)."""
    text = (REPO / "docs" / "architecture.md").read_text()
    named = {m for m in re.findall(r"`([\w./*-]+)`", text) if "/" in m or m.endswith(".py")}
    missing = [
        name
        for name in sorted(named)
        if not any(
            list(base.glob(name.rstrip("/")))
            for base in (PACKAGE_ROOT, REPO, PACKAGE_ROOT / "server", PACKAGE_ROOT / "storage")
        )
    ]
    assert len(named) > 30 and missing == [], missing
