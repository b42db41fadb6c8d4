"""Eye-in-hand rendered end to end: fgcal simulate (camera on the flange, a board fixed in the cell) -> images ->
detection -> staged and graph, both scored against truth.yaml. A few images only (the study with 70 + 30
images is studies/study_setups.py, numbers in docs/hand-eye.md)."""

from __future__ import annotations

import numpy as np
import pytest

import fgcal
from fgcal.errors import InputError
from fgcal.kinematics.lie import log_so3
from fgcal.sim.simulate import SimConfigError, load_sim_config, simulate
from tests.conftest import REPO

CONFIGS = REPO / "configs" / "sim"


def _err(A, B):
    return 1e3 * np.linalg.norm(A[:3, 3] - B[:3, 3]), np.degrees(np.linalg.norm(log_so3(A[:3, :3].T @ B[:3, :3])))


@pytest.fixture(scope="module")
def charuco_eih(tmp_path_factory):
    cfg = load_sim_config(CONFIGS / "eye_in_hand_charuco.yaml", {"n_calibration": 12, "n_validation": 4})
    return simulate(cfg, tmp_path_factory.mktemp("eih") / "ds")


def test_truth_and_dataset_say_eye_in_hand(charuco_eih):
    ds = fgcal.load_dataset(charuco_eih)
    assert ds.setup.name == "eye-in-hand" and ds.target.kind == "charuco"
    assert {"T_tool_cam", "T_base_target"} <= set(ds.truth.transforms)
    assert "T_base_cam" not in ds.truth.transforms and len(list((charuco_eih / "images").glob("*.png"))) == 16


@pytest.mark.parametrize("method", ["staged", "graph"])
def test_both_methods_end_to_end(charuco_eih, method):
    ds = fgcal.load_dataset(charuco_eih)
    res = fgcal.solve(ds, method)
    assert res.setup.name == "eye-in-hand" and res.converged
    for name in ("T_tool_cam", "T_base_target"):
        dp, da = _err(res.transforms[name], ds.truth.transforms[name])
        # the hand-eye trades off against the free twists (base and tool gauge) and starts from nominal FK, so
        # only a sanity bound here (a wrong setup or frame is off by tens of degrees); accuracy is validated below
        assert dp < 30.0 and da < 1.5, (name, dp, da)
    v = res.camera_evaluation.vs_truth
    assert v.position_mean_mm < 2.0 and v.orientation_mean_deg < 0.2


def test_rendered_chessboard_corners_are_where_truth_says(tmp_path):
    from fgcal.sim.render import RenderSettings, render_board
    from fgcal.vision.boards import ChessboardSpec

    board = ChessboardSpec(9, 6, 0.04)
    cam = fgcal.vision.camera.Camera(1280, 720, 950.0, 950.0, 640.0, 360.0, np.zeros(5))
    T = np.eye(4)
    T[:3, 3] = [-0.18, -0.12, 0.6]
    img, visible, info = render_board(cam, board, T, 0, RenderSettings(), return_info=True)
    assert visible == {} and len(info.board_corners_px) == 40
    import cv2

    ok, corners = cv2.findChessboardCornersSB(img, board.pattern_size)
    assert ok
    truth = np.stack([info.board_corners_px[j] for j in range(40)])
    found = corners.reshape(-1, 2)
    # the detector may start at either end of this (non-symmetric) board; compare as sets
    d = np.linalg.norm(found[:, None] - truth[None], axis=2).min(axis=1)
    assert d.max() < 0.3


def test_setup_keys_are_checked(tmp_path):
    with pytest.raises(SimConfigError, match=r"belong to the other setup; setup eye-in-hand takes \['T_tool_cam'"):
        load_sim_config(CONFIGS / "eye_in_hand_charuco.yaml", {"T_tool_target": {"xyz": [0, 0, 0],
                                                                              "quat_wxyz": [1, 0, 0, 0]}})
    with pytest.raises(SimConfigError, match=r"setup: expected one of"):
        load_sim_config(CONFIGS / "eye_in_hand_charuco.yaml", {"setup": "eye-on-base"})
    with pytest.raises(SimConfigError, match=r"build_error: a printed board is rigid"):
        load_sim_config(CONFIGS / "eye_in_hand_charuco.yaml", {"target": {
            "type": "charuco", "squares_x": 5, "squares_y": 4, "square_length": 0.04, "marker_length": 0.03,
            "dictionary": "DICT_5X5_100", "build_error": {"sigma_m": 1e-4}}})
    assert issubclass(SimConfigError, InputError)


def test_rendered_hand_eye_only_both_methods(tmp_path):
    # samples: tool_poses -> the controller's (noisy) T_base_tool, no joints: the hand-eye-only path (eye-to-hand
    # and the chessboard: tests/test_handeye_only.py at corner level, studies/study_setups.py rendered)
    config = "eye_in_hand_charuco"
    cfg = load_sim_config(CONFIGS / f"{config}.yaml", {"n_calibration": 8, "n_validation": 3, "samples": "tool_poses"})
    ds = fgcal.load_dataset(simulate(cfg, tmp_path / "ds"))
    assert ds.samples.joints is None and ds.robot is None and ds.samples.T_base_tool.shape == (11, 4, 4)
    for method in ("staged", "graph"):
        res = fgcal.solve(ds, method)
        assert res.setup == ds.setup and res.converged and res.metrics["n_validation"] == 3
        for name, T in ds.truth.transforms.items():
            if name == "T_target_board":
                continue
            dp, da = _err(res.transforms[name], T)
            assert dp < 3.0 and da < 0.2, (method, name, dp, da)
        assert res.metrics["validation"]["reprojection_rms_px"] < 1.5
    with pytest.raises(SimConfigError, match="tool_pose_noise applies only with samples: tool_poses"):
        load_sim_config(CONFIGS / f"{config}.yaml", {"tool_pose_noise": {"sigma_m": 1e-3}})
