"""docs/architecture.md holds what the code holds (issue 21 step 7): one line per module of ``fgcal/`` and no line for
a module that is gone; the "Adding a fourth measurement kind" table names exactly the files the tracker wires outside
its own folder and factors; tools/architecture.py's layer order is tests/test_layers.py's. Reads files only (ast)."""

from __future__ import annotations

import functools
import importlib.util
import sys
from pathlib import Path

from tests import test_layers

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "architecture.md"
FIX = "run python tools/architecture.py --write (and edit the fourth-kind table by hand)"


@functools.cache
def _tool():  # noqa: ANN202 - the module
    spec = importlib.util.spec_from_file_location("_architecture_tool", REPO / "tools" / "architecture.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module      # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)
    return module


def _section(text: str, title: str) -> str:
    start = text.index(f"\n## {title}")
    end = text.find("\n## ", start + 1)
    return text[start: end if end > 0 else len(text)]


def _first_code_cells(section: str, column: int) -> list[str]:
    """The backquoted name of table column ``column`` (0-based) of every table row of a section."""
    out = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| ") and len(cells) > column and cells[column].startswith("`"):
            out.append(cells[column].strip("`"))
    return out


def test_every_module_has_one_line() -> None:
    tool = _tool()
    listed = _first_code_cells(_section(DOC.read_text(), "Modules"), 1)
    code = [tool.shown(rel) for rel in tool.module_files()]
    missing = sorted(set(code) - set(listed))
    gone = sorted(set(listed) - set(code))
    twice = sorted({m for m in listed if listed.count(m) > 1})
    assert not missing + gone + twice, (f"docs/architecture.md modules: missing {missing}, gone {gone}, "
                                        f"twice {twice}; {FIX}")


def test_the_fourth_kind_table_is_the_trackers_footprint() -> None:
    tool = _tool()
    tracker = next(k for k in tool.KINDS if k.name == "tracker")
    listed = _first_code_cells(_section(DOC.read_text(), "Adding a fourth measurement kind"), 0)
    code = tool.footprint(tracker)
    assert sorted(listed) == sorted(code), (f"the tracker now wires {sorted(set(code) - set(listed))} and no longer "
                                            f"{sorted(set(listed) - set(code))}; {FIX}")


def test_the_footprint_sees_a_kind_wired_in(tmp_path: Path) -> None:
    """The rule behind the table: a file outside the kind's folder that names its Kind member or one of its
    definitions belongs to the kind; a file that only mentions it in a docstring does not."""
    tool = _tool()
    tracker = next(k for k in tool.KINDS if k.name == "tracker")
    package = tmp_path / "fgcal"
    (package / "solvers" / "core").mkdir(parents=True)
    (package / "solvers" / "core" / "a.py").write_text("def f(ds):\n    return ds.kind is Kind.TRACKER\n")
    (package / "solvers" / "core" / "b.py").write_text('"""Not Kind.TRACKER: a docstring."""\n')
    (package / "solvers" / "core" / "c.py").write_text("def solve_tracker_robust():\n    pass\n")
    (package / "solvers" / "core" / "d.py").write_text("from fgcal.solvers.tracker.tracker import fit_frames\n")
    old = tool.PACKAGE
    try:
        tool.PACKAGE = package
        assert tool.footprint(tracker) == ["solvers/core/a.py", "solvers/core/c.py", "solvers/core/d.py"]
    finally:
        tool.PACKAGE = old


def test_the_tool_uses_the_layer_order_of_test_layers() -> None:
    assert _tool().LAYERS == test_layers.LAYERS and _tool().IN_LAYER == test_layers.IN_LAYER
