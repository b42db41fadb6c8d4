"""Examples, benchmarks and studies use fgcal as a user does: ``fgcal``'s public names (``fgcal.__all__``) and
``fgcal.experiments`` only (issue 21, docs/architecture.md "Product and studies"; the names: docs/python-api.md).

What the older scripts still import from inside the package is listed in ``KNOWN_INTERNAL`` (a debt, as
``KNOWN_CYCLES`` in test_layers.py): the test fails on any other internal import and on an entry no longer used,
so the list only shrinks. Examples have none.
"""

from __future__ import annotations

import ast
from pathlib import Path

import fgcal

REPO = Path(__file__).resolve().parents[1]
FOLDERS = ("examples", "benchmarks", "studies")
ALLOWED_PACKAGES = ("fgcal.experiments",)

#: script -> internal fgcal modules it still imports (each a debt: move what it needs behind a public name).
#: 31 scripts / 142 imports on 2026-12-24; 7 / 15 on 2026-12-25 (docs/python-api.md). What is left measures or patches
#: an internal on purpose, or belongs to another owner:
KNOWN_INTERNAL: dict[str, set[str]] = {
    # now public as fgcal.atomic_write_text / render_marker_map / refine_corners_edge / detect_markers /
    # make_detector; still internal: refine_corners_edge_many and the detection job internals it times
    "benchmarks/bench_detect.py": {
        "fgcal.io.atomic", "fgcal.sim.render", "fgcal.vision.corners", "fgcal.vision.detect",
    },
    # times the graph's build (build_graph), the redundancy numbers and noise._kept against their dense forms
    "benchmarks/bench_solve.py": {"fgcal.solvers.camera.graph", "fgcal.solvers.core"},
    "benchmarks/bench_suite.py": {"fgcal.cli.cmd_demo"},   # fgcal demo's learning-curve sizes (DEMO_SIZES)
    "benchmarks/refactor_fingerprint.py": {"fgcal.io.importers.ipa_ur10"},   # now public: fgcal.import_ipa_series
    # evaluates the reprojection factor itself, per corner kind (ChainState, CornerBatch, quad_scale)
    "studies/charuco_features_study.py": {
        "fgcal.factors.projection", "fgcal.factors.reprojection", "fgcal.solvers.camera.evaluate",
        "fgcal.vision.boards", "fgcal.vision.observations",
    },
    # swaps the tracker CV's candidate list (before / now) and renders the effect
    "studies/study_periodic.py": {"fgcal.solvers.tracker.tracker_choices"},
    # patches the staged pipeline's POE iteration (plain vs damped) with unittest.mock
    "studies/study_staged_stability.py": {"fgcal.solvers.camera.staged"},
}


def _fgcal_imports(path: Path) -> list[tuple[str, list[str]]]:
    """(module, names) of every fgcal import in a script, wherever it sits (``import fgcal.x``: names [])."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names if a.name.split(".")[0] == "fgcal"]
        elif isinstance(node, ast.ImportFrom) and not node.level and (node.module or "").split(".")[0] == "fgcal":
            out.append((node.module, [a.name for a in node.names]))
    return out


def internal_imports(path: Path) -> set[str]:
    """The fgcal modules a script imports that are neither ``fgcal`` (public names) nor ``fgcal.experiments``."""
    bad = set()
    public = set(fgcal.__all__)
    for module, names in _fgcal_imports(path):
        if module == "fgcal":
            bad |= {f"fgcal.{n}" for n in names if n not in public and f"fgcal.{n}" not in ALLOWED_PACKAGES}
        elif not any(module == p or module.startswith(p + ".") for p in ALLOWED_PACKAGES):
            bad.add(module)
    return bad


def _scripts() -> list[Path]:
    return sorted(p for folder in FOLDERS for p in (REPO / folder).glob("*.py"))


def test_scripts_import_only_public_names() -> None:
    new, stale = [], []
    for path in _scripts():
        key = str(path.relative_to(REPO))
        found = internal_imports(path)
        known = KNOWN_INTERNAL.get(key, set())
        new += [f"{key}: imports {m} (use a public fgcal name or fgcal.experiments)" for m in sorted(found - known)]
        stale += [f"{key}: {m} is no longer imported; remove it from KNOWN_INTERNAL" for m in sorted(known - found)]
    missing = sorted(set(KNOWN_INTERNAL) - {str(p.relative_to(REPO)) for p in _scripts()})
    assert not new + stale + missing, "\n".join(new + stale + [f"{m}: no such script" for m in missing])


def test_examples_have_no_debt() -> None:
    assert not [k for k in KNOWN_INTERNAL if k.startswith("examples/")]


def test_the_rule_sees_internal_imports(tmp_path: Path) -> None:
    script = tmp_path / "s.py"
    script.write_text("import fgcal\nfrom fgcal import compare, not_public\nfrom fgcal.experiments.compare import x\n"
                      "def f():\n    from fgcal.solvers.camera.graph import GraphOptions\n"
                      "    import fgcal.vision.camera\n")
    assert internal_imports(script) == {"fgcal.not_public", "fgcal.solvers.camera.graph", "fgcal.vision.camera"}


def test_public_names_resolve() -> None:
    missing = [n for n in fgcal.__all__ if n != "__version__" and getattr(fgcal, n, None) is None]
    assert not missing


def _experiments_all() -> list[str]:
    tree = ast.parse((REPO / "fgcal" / "experiments" / "__init__.py").read_text())
    return next([e.value for e in node.value.elts] for node in tree.body if isinstance(node, ast.Assign)
                and any(getattr(t, "id", "") == "__all__" for t in node.targets))


def test_every_public_name_has_a_line_in_the_api_page() -> None:
    """docs/python-api.md (generated by tools/python_api.py) lists exactly the public names, once each."""
    rows = [line.split("`")[1] for line in (REPO / "docs" / "python-api.md").read_text().splitlines()
            if line.startswith("| `")]
    public = [n for n in fgcal.__all__ if n != "__version__"] + _experiments_all()
    missing = sorted(set(public) - set(rows))
    extra = sorted(set(rows) - set(public))
    twice = sorted({n for n in rows if rows.count(n) > 1 and public.count(n) < 2})
    assert not missing + extra + twice, (f"docs/python-api.md: missing {missing}, not public {extra}, twice {twice}; "
                                          "run python tools/python_api.py --write")
