"""``fgcal.experiments`` imports its re-exports on first use: ``fgcal compare`` (and its workers' fork server)
import only the compare module (docs/speed.md section 15)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import fgcal.experiments as experiments

REPO = Path(__file__).resolve().parents[1]


def test_importing_the_package_leaves_the_other_experiments_and_studies_tools_unimported():
    lazy = sorted({module for module, _ in experiments._LAZY.values()})      # noqa: SLF001
    code = ("import sys, json; import fgcal.experiments; "
            f"print(json.dumps([m for m in {lazy!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    compare_needs = {"fgcal.factors.robust", "fgcal.factors.tracker", "fgcal.kinematics.chain",
                     "fgcal.kinematics.gravity", "fgcal.solvers.camera.evaluate", "fgcal.solvers.core.redundancy"}
    assert set(json.loads(out.stdout)) <= compare_needs     # not the model selection, the studies' tools, the rest
    assert "fgcal.experiments.tracker" in lazy and "fgcal.experiments.hand_eye" in lazy


def test_every_public_name_resolves_to_what_the_table_names():
    tree = ast.parse((REPO / "fgcal" / "experiments" / "__init__.py").read_text())
    eager = {a.asname or a.name for node in tree.body if isinstance(node, ast.ImportFrom)
             and node.module != "__future__" for a in node.names}
    assert sorted(eager | set(experiments._LAZY)) == sorted(experiments.__all__)     # noqa: SLF001
    import importlib

    for name, (module, attr) in experiments._LAZY.items():                           # noqa: SLF001
        target = importlib.import_module(module)
        assert getattr(experiments, name) is (getattr(target, attr) if attr else target), name
    assert callable(experiments.compare) and experiments.corner_quality.__name__ == "fgcal.vision.corner_quality"
    assert set(experiments.__all__) <= set(dir(experiments))


def test_an_unknown_name_is_an_attribute_error():
    import pytest

    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        experiments.not_a_name  # noqa: B018


def test_the_cli_entry_imports_no_numpy_before_it_can_start_the_fork_server():
    """``fgcal compare --workers N`` starts its workers' fork server from ``argv`` first thing: ``import fgcal`` (and
    ``fgcal.cli.main``) import neither numpy nor the kinematics; the entry points resolve on first use."""
    code = ("import sys; import fgcal.cli.main; import fgcal; heavy = [m for m in ('numpy', 'yaml', "
            "'fgcal.kinematics.robot', 'fgcal.io.robot_file') if m in sys.modules]; "
            "print(heavy, fgcal.Robot.__module__, fgcal.load_robot.__module__, fgcal.identify.__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO).stdout
    assert out.split() == ["[]", "fgcal.kinematics.robot", "fgcal.io.robot_file", "fgcal.solvers.core.identify"]


def test_both_packages_resolve_through_the_one_helper_and_keep_what_they_resolved():
    """``fgcal`` and ``fgcal.experiments`` share ``fgcal._lazy.lazy_attribute``: a table's name is stored in the
    package (the next lookup a plain attribute), a module entry ("" attribute: ``fgcal.history``) is the module."""
    import pytest

    import fgcal
    import fgcal.solvers.drift.calibration_history as history

    assert fgcal.history is history and vars(fgcal)["history"] is history
    assert fgcal.solve_hand_eye_problem is vars(fgcal)["solve_hand_eye_problem"]
    assert experiments.grouped_kfold is vars(experiments)["grouped_kfold"]
    with pytest.raises(AttributeError, match=r"^module 'fgcal' has no attribute 'not_a_name'$"):
        fgcal.not_a_name  # noqa: B018
