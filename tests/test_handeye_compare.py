"""fgcal compare on hand-eye-only datasets: OpenCV's closed forms (+ reprojection refinement) next to fgcal's."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fgcal.cli.main import main
from fgcal.errors import InputError
from fgcal.kinematics.lie import exp_se3, inv_se3
from fgcal.kinematics.setup import SETUPS
from fgcal.solvers.handeye import OPENCV_METHODS, opencv_hand_eye
from tests.test_handeye import random_tool_poses
from tests.test_handeye_only import make_dataset


@pytest.mark.parametrize("setup_name", sorted(SETUPS))
@pytest.mark.parametrize("method", sorted(OPENCV_METHODS))
def test_opencv_closed_forms_recover_both_setups(setup_name, method):
    s = SETUPS[setup_name]
    rng = np.random.default_rng(5)
    T_bt = random_tool_poses(rng, 12)
    X_b = exp_se3(np.array([0.4, -2.6, 0.3, 1.1, 0.3, 1.4]))
    X_t = exp_se3(np.array([0.3, 0.2, -0.4, 0.03, 0.05, 0.12]))
    T_ct = s.T_cam_target(T_bt, X_b, X_t)
    U, V = opencv_hand_eye(s, T_bt, T_ct, method)
    tol = 1e-3 if method == "ANDREFF" else 1e-6      # ANDREFF's linear solve is the least exact
    assert np.abs(U - X_b).max() < tol and np.abs(V - X_t).max() < tol
    with pytest.raises(InputError, match="must be one of"):
        opencv_hand_eye(s, T_bt, T_ct, "tsai")
    # inverted poses fit the other setup exactly (why the frame check names both)
    other = SETUPS["eye-to-hand" if s.camera_on_tool else "eye-in-hand"]
    U2, V2 = opencv_hand_eye(other, inv_se3(T_bt), T_ct, "SHAH")
    assert np.abs(other.T_cam_target(inv_se3(T_bt), U2, V2) - T_ct).max() < 1e-6


def test_compare_cli_on_hand_eye_only_data(tmp_path, capsys):
    setup = "eye-in-hand"       # both setups' OpenCV conventions are checked above
    root, _ = make_dataset(tmp_path / "ds", setup, m=18)
    out = tmp_path / "rep"
    assert main(["compare", str(root), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "use fgcal.solve_hand_eye" not in printed and "held-out reprojection: fgcal" in printed
    for f in ("report.md", "report.html", "summary.json", "data/hand_eye_methods.csv",
              "results/graph/calibration.yaml"):
        assert (out / f).is_file(), f
    summary = json.loads((out / "summary.json").read_text())
    names = [r["name"] for r in summary["rows"]]
    assert len(names) == 24 and "TSAI + reprojection" in names and "LI + reprojection, intrinsics refined" in names
    assert names[-3:] == ["fgcal staged", "fgcal graph", "fgcal graph, intrinsics refined"]
    assert summary["setup"] == setup and summary["info"]["n_validation"] == 6
    rows = {r["name"]: r for r in summary["rows"]}
    # on clean synthetic data every refined method lands close to the graph
    g = rows["fgcal graph"]["validation"]["reprojection_rms_px"]
    assert g < 1.2
    assert rows["SHAH + reprojection"]["validation"]["reprojection_rms_px"] < 1.5 * g
    assert rows["SHAH + reprojection, intrinsics refined"]["family"] == "OpenCV + refinement (intrinsics refined)"
    assert "intrinsics refined: fgcal graph, intrinsics refined" in summary["verdict"]
    assert any("fgcal graph: tool poses" in n for n in summary["notes"])
    assert main(["compare", str(root), "--out", str(out)]) == 1            # exists, no --force
    assert main(["compare", str(root), "--out", str(tmp_path / "r2"), "--sizes", "6,10"]) == 1
    assert "do not apply to a hand-eye-only dataset" in capsys.readouterr().err


def test_verdict_calls_a_tie_within_a_tenth_of_a_percent():
    from fgcal.report.hand_eye import HandEyeComparison, HandEyeRow

    def row(name, family, px):
        return HandEyeRow(name, family, {}, {}, {"reprojection_rms_px": px}, 0.0, "ok")

    def verdict(fgcal_px, opencv_px):
        rows = [row("fgcal graph", "fgcal", fgcal_px), row("LI + reprojection", "OpenCV + refinement", opencv_px),
                row("LI", "OpenCV closed form", 1.0)]
        return HandEyeComparison("t", "eye-to-hand", rows, {}, {"n_validation": 3}, []).verdict()

    assert " = best OpenCV" in verdict(4.6005, 4.6)
    assert " < best OpenCV" in verdict(4.59, 4.6)
    assert " > best OpenCV" in verdict(4.61, 4.6)
    assert "intrinsics refined" not in verdict(4.59, 4.6)      # no such rows: nothing claimed for them
