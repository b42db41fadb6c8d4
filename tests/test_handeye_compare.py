"""fgcal compare on hand-eye-only datasets: OpenCV's closed forms (+ reprojection refinement) next to fgcal's."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fgcal.cli.main import main
from fgcal.errors import InputError
from fgcal.kinematics.lie import exp_se3, inv_se3
from fgcal.kinematics.setup import SETUPS
from fgcal.solvers.core.handeye import OPENCV_METHODS, opencv_hand_eye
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


def test_compare_cli_on_hand_eye_only_data(tmp_path, capsys, quick_figures):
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
    assert any("outlier stages of `fgcal solve` (its default) left nothing out" in n for n in summary["notes"])
    assert main(["compare", str(root), "--out", str(out)]) == 1            # exists, no --force
    assert main(["compare", str(root), "--out", str(tmp_path / "r2"), "--sizes", "6,10"]) == 1
    assert "do not apply to a hand-eye-only dataset" in capsys.readouterr().err


def test_verdict_calls_a_tie_within_a_tenth_of_a_percent():
    from fgcal.records.comparison import HandEyeComparison, HandEyeRow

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


def _with_wrong_pose(tmp_path, image: int = 2):
    """A hand-eye-only dataset whose calibration image ``image`` has its reported pose 40 mm off (a gross
    pairing-type error), and the problem built from it."""
    import fgcal
    from fgcal.solvers.hand_eye.hand_eye_only import hand_eye_problem

    root, truth = make_dataset(tmp_path / "ds", "eye-in-hand", m=18, seed=3)
    lines = (root / "samples.csv").read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[1 + image].split(",")
    x = header.index("x")
    cells[x] = f"{float(cells[x]) + 0.04:.6f}"
    lines[1 + image] = ",".join(cells)
    (root / "samples.csv").write_text("\n".join(lines) + "\n")
    ds = fgcal.load_dataset(root)
    return ds, hand_eye_problem(ds)[0], truth


def test_image_rejection_stands_only_when_it_helps_the_other_images(tmp_path):
    from dataclasses import replace

    from fgcal.solvers.hand_eye.hand_eye_only import image_drop_confirmation, solve_hand_eye_graph

    _, p, _ = _with_wrong_pose(tmp_path)
    confirm = image_drop_confirmation()
    res = solve_hand_eye_graph(p, loss="none")

    def without(q, i):
        keep = np.arange(len(q.image_names)) != i
        return replace(q, image_names=[n for n, k in zip(q.image_names, keep, strict=True) if k],
                       T_base_tool=q.T_base_tool[keep], marker_ids=[m for m, k in zip(q.marker_ids, keep, strict=True)
                                                                      if k],
                       corners_px=[c for c, k in zip(q.corners_px, keep, strict=True) if k],
                       is_calibration=q.is_calibration[keep], pose_id=q.pose_id[keep])
    def check(i):  # noqa: ANN001, ANN202
        q = without(p, i)
        return confirm(p, q, solve_hand_eye_graph(q, loss="none", check_frames=None), res)
    ok, cv = check(2)            # the wrong pose: leaving it out predicts the others better
    assert ok and cv["cv_px_without_images"] < cv["cv_px_with_images"] - cv["paired_se_px"]
    ok, cv = check(5)            # a good image: no evidence to leave it out
    assert not ok


def test_compare_shows_the_outlier_stage_row_when_it_leaves_something_out(tmp_path):
    from fgcal.experiments.hand_eye import compare_hand_eye

    ds, _, _ = _with_wrong_pose(tmp_path)
    comp = compare_hand_eye(ds, options={"loss": "none"})
    rows = {r.name: r for r in comp.rows}
    robust = rows["fgcal graph, outlier stages"]
    assert robust.family == "fgcal (outlier stages)" and "graph_outlier_stages" in comp.results
    assert any("left out img_002.png: reported tool pose" in n for n in comp.notes)
    assert any("`fgcal solve` with these options gives the 'fgcal graph, outlier stages' row" in n for n in comp.notes)
    # the verdict is about the rows that use every image, like the OpenCV rows
    assert "fgcal graph, outlier stages" not in comp.verdict()
    with pytest.raises(InputError, match="do not apply to a hand-eye-only dataset"):
        compare_hand_eye(ds, options={"estimate_joints": False})
