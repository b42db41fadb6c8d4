"""Board intrinsics from a ChArUco board's saddle corners and marker corners together (issue 25): each kind its own
noise group, the marker-corner scale, ``auto``'s held-out choice; against OpenCV on the saddle corners alone."""

from __future__ import annotations

import numpy as np
import pytest

from fgcal.solvers.camera.intrinsics_features import calibrate_board_features
from fgcal.vision.boards import CharucoBoardSpec
from fgcal.vision.intrinsics import calibrate_board, calibrate_observed, observe_board
from tests.scenes import BOARD_VIEW_CAMERA, board_views

CAM = BOARD_VIEW_CAMERA
BOARD = CharucoBoardSpec(7, 5, 0.03, 0.022, "DICT_5X5_100", features="both")


def views(n: int, seed: int, gamma: float = 1.0) -> list[np.ndarray]:
    return board_views(BOARD, n, seed, gamma)


def calibrate(images, board=BOARD):
    """The camera stage's path: the saddle calibration, then the board's features (both / auto)."""
    obs = observe_board(images, board)
    return calibrate_board_features(images, board, obs, calibrate_observed(obs, "pinhole-radtan"))


@pytest.fixture(scope="module")
def linear():
    return views(8, seed=3)


def test_both_kinds_calibrate_with_their_own_noise_groups(linear):
    saddle = calibrate_board(linear, CharucoBoardSpec(7, 5, 0.03, 0.022, "DICT_5X5_100", features="corners"))
    res = calibrate(linear)
    f = res.features
    assert f["features"] == "both" and f["n"]["corners"] == sum(saddle.n_corners.values())
    assert f["n"]["corners_edge"] > 2 * f["n"]["corners"]          # 4 corners per marker, most edge-refined
    # the saddle corners' sigma [px] and the marker groups' factors on their modelled sigmas: estimated apart
    assert 0.02 < f["sigma"]["corners"] < 0.2 and f["sigma"]["corners_edge"] != pytest.approx(1.0, abs=0.05)
    assert abs(f["scale_percent"]) < 0.5 and f["scale_sigma"] < 0.001      # linear response: no shrink
    assert res.rms_px <= 1.2 * saddle.rms_px                                # issue 19: within 1.2x of OpenCV's
    assert np.all(res.std_intrinsics[:4] < 0.7 * saddle.std_intrinsics[:4])   # the marker corners inform
    assert np.all(np.abs(res.camera.intrinsics[:4] - CAM.intrinsics[:4]) < 1.5)


def test_a_gamma_response_is_taken_up_by_the_marker_corner_scale():
    res = calibrate(views(6, seed=5, gamma=2.2))
    assert -2.5 < res.features["scale_percent"] < -0.7                       # the edges move inwards (~0.5 px)


def test_auto_chooses_by_the_left_out_saddle_corners(linear):
    board = CharucoBoardSpec(7, 5, 0.03, 0.022, "DICT_5X5_100", features="auto")
    obs = observe_board(linear, board)
    res = calibrate_observed(obs, "pinhole-radtan")
    assert calibrate_board(linear, board).features == {}                  # the vision layer: saddle corners
    out = calibrate_board_features(linear, board, obs, res, k=3)
    cv = out.features["cv"]
    assert cv["candidates"] == ["corners", "both"] and cv["chosen"] in cv["candidates"]
    assert np.shape(cv["images_px"]) == (2, 8) and np.isfinite(cv["images_px"]).all()
    assert out.features["features"] == cv["chosen"] and out.features["asked"] == "auto"
