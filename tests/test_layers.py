"""The package's layer order holds: every import in ``fgcal/`` (module level or inside a function) goes to the
same layer or an earlier one, and the sub-package import graph has no cycles (docs/architecture.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "fgcal"

#: errors < kinematics < metrics < vision < factors < io < records < sim < solvers < experiments < plan < report < cli
#: (``validate``, the typed readers of user input, sits with errors so vision's and io's parsers can share it)
LAYERS = ["errors", "validate", "kinematics", "metrics", "vision", "factors", "io", "records", "sim", "solvers",
          "experiments", "plan", "report", "cli"]
RANK = {name: i for i, name in enumerate(LAYERS)}
#: Earlier layers a layer must not import all the same: the report renders typed records (``fgcal.records``) and runs
#: no solve, so it imports neither the solvers nor the experiments that run them (issue 21).
SKIPPED = {"report": {"solvers", "experiments"}}
#: Outside the order: ``fgcal/__init__.py``, the package's public face (imports any layer; only ``cli`` may
#: import it back), and ``fgcal/testing.py``, the Jacobian-check helpers of the tests (import nothing of fgcal).
OUTSIDE = {"__init__", "testing"}
#: Modules at the top that belong to a layer: ``fgcal/__main__.py`` (``python -m fgcal``) is the CLI;
#: ``fgcal/_lazy.py`` (the packages' import-on-first-use ``__getattr__``, standard library only) sits with errors
IN_LAYER = {"__main__": "cli", "_lazy": "errors"}
#: Cycles between modules of one layer that are known and owned elsewhere; each entry is a debt (remove it
#: when the cycle is gone: the test then keeps it gone).
KNOWN_CYCLES: set[tuple[str, str]] = set()   # none left (issue 9 broke the last two)


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_module(name: str) -> bool:
    rel = PACKAGE.parent.joinpath(*name.split("."))
    return rel.with_suffix(".py").is_file() or (rel / "__init__.py").is_file()


def _imports(path: Path, source: str | None = None) -> list[tuple[int, str]]:
    """(line, absolute module name) of every ``fgcal`` import in a file, wherever it sits."""
    tree = ast.parse(path.read_text() if source is None else source, filename=str(path))
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "fgcal"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.split(".")[0] != "fgcal":
                continue
            # from package import x: x may be a module of its own
            subs = [f"{name}.{a.name}" for a in node.names if _is_module(f"{name}.{a.name}")]
            found += [(node.lineno, n) for n in subs] or [(node.lineno, name)]
    return found


def _layer(module: str) -> str | None:
    """Top-level part of an fgcal module name (``fgcal.io.dataset`` -> ``io``); None for the package itself."""
    parts = module.split(".")
    return IN_LAYER.get(parts[1], parts[1]) if len(parts) > 1 else None


def _edges() -> list[tuple[str, int, str, str]]:
    edges = []
    for path in sorted(PACKAGE.rglob("*.py")):
        src = _layer(_module_name(path)) or "__init__"
        for line, target in _imports(path):
            dst = _layer(target) or "__init__"
            edges.append((str(path.relative_to(PACKAGE.parent)), line, src, dst))
    return edges


def test_every_module_has_a_layer() -> None:
    layers = {_layer(_module_name(p)) or "__init__" for p in PACKAGE.rglob("*.py")}
    assert layers - set(RANK) - OUTSIDE == set(), "add new top-level modules to LAYERS in docs and this test"


def test_imports_follow_the_layer_order() -> None:
    bad = []
    for file, line, src, dst in _edges():
        if src in OUTSIDE:
            if src == "testing":  # the Jacobian helpers stay free of the package
                bad.append(f"{file}:{line}: fgcal.testing imports fgcal.{dst}")
            continue
        if dst == "__init__" and src == "cli":
            continue
        if dst in OUTSIDE:
            bad.append(f"{file}:{line}: {src} imports fgcal.{dst} (outside the layers)")
        elif RANK[dst] > RANK[src]:
            bad.append(f"{file}:{line}: {src} imports {dst} (a later layer)")
        elif dst in SKIPPED.get(src, ()):
            bad.append(f"{file}:{line}: {src} imports {dst} (the report renders records; it runs no solve)")
    assert not bad, "imports against the layer order:\n" + "\n".join(bad)


def test_no_module_import_cycles() -> None:
    """No cycle among modules (a cycle inside one layer is as hard to follow as one across layers)."""
    graph: dict[str, set[str]] = {}
    modules = {_module_name(p) for p in PACKAGE.rglob("*.py")}
    for path in PACKAGE.rglob("*.py"):
        src = _module_name(path)
        for _, target in _imports(path):
            while target not in modules and "." in target:  # from fgcal.x.y import name -> fgcal.x.y
                target = target.rpartition(".")[0]
            if target != src and target in modules and not src.startswith(target + "."):
                graph.setdefault(src, set()).add(target)
    cycles = []
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                loop = stack[stack.index(nxt):]
                if tuple(sorted(loop)) not in KNOWN_CYCLES:
                    cycles.append(" -> ".join(loop + [nxt]))
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


@pytest.mark.parametrize("source, expected", [
    ("from fgcal.io.dataset import load_dataset\n", ["fgcal.io.dataset"]),
    ("def f():\n    from ..solvers import pipeline\n", ["fgcal.solvers.pipeline"]),
    ("import fgcal.report.html as h\n", ["fgcal.report.html"]),
    ("from . import camera\n", ["fgcal.vision.camera"]),
    ("from fgcal import __version__\n", ["fgcal"]),
    ("import numpy\n", []),
])
def test_the_parser_sees_every_import_form(source: str, expected: list[str]) -> None:
    assert [name for _, name in _imports(PACKAGE / "vision" / "probe.py", source)] == expected
