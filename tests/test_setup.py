"""The setup type: names and chain composition for eye-to-hand and eye-in-hand (seeded properties)."""

import ast
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

import fgcal
from fgcal.errors import InputError
from fgcal.kinematics.lie import exp_se3, inv_se3
from fgcal.kinematics.setup import EYE_IN_HAND, EYE_TO_HAND, get_setup


def _poses(rng, m):
    return exp_se3(rng.normal(size=(m, 6)))


def test_names():
    assert EYE_TO_HAND.hand_eye_names == ("T_base_cam", "T_tool_target")
    assert EYE_IN_HAND.hand_eye_names == ("T_base_target", "T_tool_cam")
    assert (EYE_TO_HAND.camera_side, EYE_TO_HAND.target_side) == ("T_base_cam", "T_tool_target")
    assert (EYE_IN_HAND.camera_side, EYE_IN_HAND.target_side) == ("T_tool_cam", "T_base_target")
    assert get_setup("eye-in-hand") is EYE_IN_HAND and get_setup(EYE_TO_HAND) is EYE_TO_HAND


@pytest.mark.parametrize("setup", [EYE_TO_HAND, EYE_IN_HAND])
def test_chain_matches_conventions_and_inverts(rng, setup):
    T_fk, Xb, Xt = _poses(rng, 20), _poses(rng, 1)[0], _poses(rng, 1)[0]
    T_ct = setup.T_cam_target(T_fk, Xb, Xt)
    if setup.camera_on_tool:      # conventions.md: inv(FK · T_tool_cam) · T_base_target
        expected = inv_se3(T_fk @ Xt) @ Xb
    else:                         # inv(T_base_cam) · FK · T_tool_target
        expected = inv_se3(Xb) @ T_fk @ Xt
    np.testing.assert_allclose(T_ct, expected, atol=1e-12)
    np.testing.assert_allclose(setup.T_base_tool(T_ct, Xb, Xt), T_fk, atol=1e-10)
    cam, tgt = setup.split(Xb, Xt)
    assert setup.named(Xb, Xt)[setup.camera_side] is cam and setup.named(Xb, Xt)[setup.target_side] is tgt


def test_unknown_setup_is_an_error():
    with pytest.raises(InputError, match="setup: expected one of"):
        get_setup("eye-on-hand")


def test_a_setup_travels_as_itself_and_is_written_by_name(tmp_path, ur5):
    """Parsed once: a pickled / copied setup (worker processes) is the module's constant, records take it typed,
    and a result writes its name (the tracker's result, no camera setup: ``tracker``) and reads it back."""
    import copy
    import pickle

    from fgcal.io.dataset import Kind
    from fgcal.records.result import CalibrationResult, load_result

    assert pickle.loads(pickle.dumps(EYE_IN_HAND)) is EYE_IN_HAND and copy.deepcopy(EYE_TO_HAND) is EYE_TO_HAND
    assert str(EYE_IN_HAND) == "eye-in-hand"
    robot = ur5
    cam = CalibrationResult("staged", "eye-in-hand", robot, robot, True, "converged")
    assert cam.setup is EYE_IN_HAND and cam.kind is Kind.CAMERA and cam.setup_name == "eye-in-hand"
    tracker = CalibrationResult("graph", None, robot, robot, True, "converged", kind=Kind.TRACKER)
    hand_eye = CalibrationResult("graph", EYE_TO_HAND, None, None, True, "converged")
    assert hand_eye.kind is Kind.HAND_EYE and tracker.setup_name == "tracker"
    for res, name in ((cam, "cam"), (tracker, "tracker")):
        back = load_result(res.save(tmp_path / name))
        assert (back.setup, back.kind) == (res.setup, res.kind)
    with pytest.raises(InputError, match="setup: expected one of"):
        CalibrationResult("graph", "tracker", robot, robot, True, "converged")   # tracker is a kind, not a setup


#: a setup, dataset-kind or tracker measurement-type spelling compared as text (``x == "pose"``, ``"tracker" != y``)
_SPELLING_COMPARED = re.compile(r"""[=!]=\s*["'](pose|point|eye-to-hand|eye-in-hand|tracker|hand_eye)["']"""
                                r"""|["'](pose|point|eye-to-hand|eye-in-hand|tracker|hand_eye)["']\s*[=!]=""")


def test_no_spelling_compared_below_the_loaders():
    """Parsed once (io's loaders, the cli's arguments, :mod:`fgcal.kinematics.setup`): below them the code
    compares the types (``kind is MeasurementType.POSE``, ``setup.camera_on_tool``, ``ds.kind is Kind.TRACKER``)."""
    package = Path(fgcal.__file__).parent
    hits = [f"{p.relative_to(package)}:{n}: {line.strip()}" for p in sorted(package.rglob("*.py"))
            if p.parts[len(package.parts)] not in ("io", "cli") and p.name != "setup.py"
            for n, line in enumerate(p.read_text().splitlines(), 1) if _SPELLING_COMPARED.search(line)]
    assert not hits, hits
    assert _SPELLING_COMPARED.search('if kind == "pose":') and _SPELLING_COMPARED.search("'tracker' != s")


#: option values the options' parse functions turn into types (``"auto"``: :data:`fgcal.validate.AUTO`), and the
#: names of error models, DH conventions, losses, drift cases, refinements and inits, parsed the same way
_OPTION_SPELLINGS = {"auto", "default", "dh", "mdh", "poe", "huber", "cauchy", "none", "hand-eye"}
#: functions that parse an option (the boundary): they may compare its spelling
_PARSE_FUNCTIONS = ("parse_", "resolve_", "check_", "from_keywords", "__post_init__", "from_name", "from_dict")


def _spellings_compared(tree: ast.AST) -> list[tuple[str, str]]:
    """(function, spelling) of each comparison with an option spelling (``x == "auto"``, ``y in ("dh", "mdh")``)
    outside the parse functions."""
    hits = []

    def visit(node: ast.AST, function: str) -> None:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            function = node.name
        if isinstance(node, ast.Compare) and not function.startswith(_PARSE_FUNCTIONS):
            for side in (node.left, *node.comparators):
                items = side.elts if isinstance(side, ast.Tuple | ast.List | ast.Set) else [side]
                hits.extend((function, c.value) for c in items if isinstance(c, ast.Constant) and c.value in
                            _OPTION_SPELLINGS)
        for child in ast.iter_child_nodes(node):
            visit(child, function)

    visit(tree, "")
    return hits


def test_no_option_spelling_compared_below_the_parse_functions():
    """``"auto"`` is parsed once (:func:`fgcal.validate.parse_auto` in the options' classes and entries): below
    them the code asks ``value is AUTO``; the names (losses, DH conventions, error-model kinds, board features, ...)
    are :class:`fgcal.validate.Spelling` members parsed at their entry and compared with ``is``. Nothing is exempt."""
    package = Path(fgcal.__file__).parent
    found: Counter = Counter()
    for p in sorted(package.rglob("*.py")):
        if p.parts[len(package.parts)] in ("io", "cli"):
            continue
        found.update((p.relative_to(package).as_posix(), *hit) for hit in _spellings_compared(ast.parse(p.read_text())))
    assert not found, sorted(found.elements())
    assert _spellings_compared(ast.parse('def f(x):\n    return x == "auto" or x in ("dh", "mdh")')) == [
        ("f", "auto"), ("f", "dh"), ("f", "mdh")]
    assert not _spellings_compared(ast.parse('def parse_x(x):\n    return x == "auto"'))
