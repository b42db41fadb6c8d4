"""Board targets: frames equal OpenCV's board frames, chessboard orientation, saddle-corner detection,
dataset.yaml keys, intrinsics from chessboard images."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
import yaml

from fgcal.errors import DatasetError, InputError
from fgcal.vision.board_detect import detect_board, orient_chessboard
from fgcal.vision.boards import CharucoBoardSpec, ChessboardSpec, GridBoardSpec, board_target, chessboard_image

CHESS = ChessboardSpec(9, 6, 0.03)
CHARUCO = CharucoBoardSpec(7, 5, 0.04, 0.03, "DICT_4X4_50", "corners")
PX_PER_M = 2500.0
MARGIN = 30


def board_px(board, points_board: np.ndarray) -> np.ndarray:
    """Pixel (OpenCV convention) of board points [m] in ``board.image(px_per_m=PX_PER_M, margin_px=MARGIN)``."""
    return points_board[:, :2] * PX_PER_M + MARGIN - 0.5


def warped(board, quad: np.ndarray, size=(900, 700)):
    """The board image warped so its outer corners land on ``quad`` (4, 2); returns image and homography."""
    img = board.image(px_per_m=PX_PER_M, margin_px=MARGIN)
    h, w = img.shape
    H = cv2.getPerspectiveTransform(np.float32([[0, 0], [w, 0], [w, h], [0, h]]) - 0.5,
                                    np.float32(quad) - 0.5)
    out = cv2.warpPerspective(img, H, size, flags=cv2.INTER_LINEAR, borderValue=255)
    return cv2.GaussianBlur(out, (0, 0), 0.7), H


def test_board_frames_equal_opencv_board_frames():
    # ChArUco saddle corners: OpenCV's getChessboardCorners, in OpenCV's id order
    mm = board_target(CHARUCO)
    assert mm.rigid and mm.points_per_feature == 1
    assert np.allclose(mm.corners_target()[:, 0], np.asarray(CHARUCO.to_cv().getChessboardCorners()))
    # ChArUco and grid marker corners: OpenCV's getObjPoints
    for board in (replace(CHARUCO, features="markers"), GridBoardSpec(3, 2, 0.04, 0.01)):
        mm = board_target(board)
        cv = board.to_cv()
        assert mm.rigid and mm.points_per_feature == 4
        ids = np.asarray(cv.getIds()).ravel().tolist()
        assert np.allclose(mm.corners_target(ids), np.asarray(cv.getObjPoints()).reshape(-1, 4, 3), atol=1e-12)
        # a marker's own frame has z out of the printed face: the board frame's z points into the board
        assert np.allclose(mm.T_target_marker[ids[0]][:3, 2], [0, 0, -1])
    # chessboard: corner (0, 0) one square from the outer top-left corner, x along the rows
    pts = board_target(CHESS).corners_target()[:, 0]
    assert np.allclose(pts[0], [0.03, 0.03, 0]) and np.allclose(pts[1], [0.06, 0.03, 0])
    assert np.allclose(pts[8], [0.03, 0.06, 0]) and len(pts) == 40


def test_symmetric_chessboard_is_refused():
    with pytest.raises(InputError, match="180°-symmetric"):
        ChessboardSpec(8, 6, 0.03)
    with pytest.raises(InputError, match="squares, not inner corners"):
        ChessboardSpec(2, 5, 0.03)


def test_chessboard_image_top_left_square_is_black():
    img = chessboard_image(5, 4, (0.05, 0.04), px_per_m=1000)
    assert img.shape == (40, 50) and img[5, 5] == 0 and img[5, 15] == 255 and img[15, 5] == 255
    assert CHESS.image(px_per_m=1000, margin_px=10)[5, 5] == 255   # white margin


@pytest.mark.parametrize("turn", [0, 1, 2, 3])
def test_chessboard_corners_in_board_order_whatever_the_view(turn):
    """The detector's order is fixed by handedness and square colour: a board turned by 90° steps in the image
    still gives every corner its own id (a symmetric board could not tell 0° from 180°)."""
    quad = np.roll(np.array([[120, 90], [820, 130], [790, 610], [140, 580]], float), turn, axis=0)
    img, H = warped(CHESS, quad)
    found = detect_board(img, CHESS)
    ids, corners = found.ids, found.corners_px
    assert found.reason is None and ids.tolist() == list(range(40)) and corners.shape == (40, 1, 2)
    truth = cv2.perspectiveTransform(board_px(CHESS, CHESS.corners_board()).reshape(-1, 1, 2), H).reshape(-1, 2)
    assert np.abs(corners[:, 0] - truth).max() < 0.5


def test_orientation_fix_handles_a_mirrored_order():
    img, H = warped(CHESS, np.array([[120, 90], [820, 130], [790, 610], [140, 580]], float))
    truth = cv2.perspectiveTransform(board_px(CHESS, CHESS.corners_board()).reshape(-1, 1, 2), H).reshape(5, 8, 2)
    for scrambled in (truth[:, ::-1], truth[::-1, ::-1], truth[::-1]):
        fixed, why = orient_chessboard(img, scrambled)
        assert why == "" and np.allclose(fixed, truth)
    flat = np.full_like(img, 128)
    assert orient_chessboard(flat, truth)[0] is None


def test_charuco_saddle_corners_detected_with_opencv_ids():
    img, H = warped(CHARUCO, np.array([[100, 80], [800, 120], [780, 640], [120, 600]], float))
    found = detect_board(img, CHARUCO)
    ids, corners = found.ids, found.corners_px
    assert found.reason is None and found.method == "charuco" and len(ids) >= 20
    truth = cv2.perspectiveTransform(board_px(CHARUCO, board_target(CHARUCO).corners_target(list(ids))[:, 0])
                                     .reshape(-1, 1, 2), H).reshape(-1, 2)
    assert np.abs(corners[:, 0] - truth).max() < 0.5
    blank = detect_board(np.full((200, 200), 255, np.uint8), CHARUCO)
    assert blank.reason == "no ChArUco corners" and blank.tried == ("charuco", "charuco-refine")
    blank = detect_board(np.full((200, 200), 255, np.uint8), CHESS)
    assert "whole board" in blank.reason and blank.tried == ("classic", "sb", "sb-exhaustive") and not blank.method


def write_dataset(root, target: dict, extra: dict | None = None):
    root.mkdir(parents=True, exist_ok=True)
    data = {"format": "fgcal-dataset/1", "setup": "eye-to-hand",
            "camera": {"width": 640, "height": 480, "fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0},
            "target": target, **(extra or {})}
    (root / "dataset.yaml").write_text(yaml.safe_dump(data))
    (root / "samples.csv").write_text("image,x,y,z,qw,qx,qy,qz\na.png,0,0,0,1,0,0,0\n")
    return root


def test_dataset_yaml_board_targets(tmp_path):
    from fgcal.io.dataset import load_dataset

    ds = load_dataset(write_dataset(tmp_path / "c", CHESS.to_dict()))
    assert ds.target == CHESS
    ds = load_dataset(write_dataset(tmp_path / "a", {**CHARUCO.to_dict(), "features": "markers"}))
    assert ds.target.features == "markers"
    with pytest.raises(DatasetError, match="features must be one of"):
        load_dataset(write_dataset(tmp_path / "b", {**CHARUCO.to_dict(), "features": "saddles"}))
    with pytest.raises(DatasetError, match="180°-symmetric"):
        load_dataset(write_dataset(tmp_path / "s", {**CHESS.to_dict(), "squares_x": 8}))
    with pytest.raises(DatasetError, match="'chessboard'"):
        load_dataset(write_dataset(tmp_path / "u", {"type": "circles"}))
    # intrinsics from chessboard images: no marker keys needed
    ds = load_dataset(write_dataset(tmp_path / "k", CHESS.to_dict(), {"calibration_board": CHESS.to_dict()}))
    assert ds.calibration_board == CHESS
    with pytest.raises(DatasetError, match="calibration_board.type"):
        load_dataset(write_dataset(tmp_path / "g", CHESS.to_dict(), {"calibration_board": {"type": "aruco-grid"}}))


def test_intrinsics_from_chessboard_images():
    from fgcal.vision.intrinsics import calibrate_board

    rng = np.random.default_rng(2)
    K = np.array([[800.0, 0, 450], [0, 800, 350], [0, 0, 1]])
    img = CHESS.image(px_per_m=PX_PER_M, margin_px=MARGIN)
    h, w = img.shape
    # board image pixel -> board point [m] (z = 0), then the camera's homography K [r1 r2 t]
    A = np.array([[1 / PX_PER_M, 0, -(MARGIN - 0.5) / PX_PER_M], [0, 1 / PX_PER_M, -(MARGIN - 0.5) / PX_PER_M],
                  [0, 0, 1]])
    views = []
    for _ in range(5):
        R = cv2.Rodrigues(rng.normal(0, 0.35, 3))[0]
        t = np.array([-0.13, -0.09, 0.0]) @ R.T + [0, 0, 0.55] + rng.normal(0, 0.02, 3)
        H = K @ np.column_stack([R[:, 0], R[:, 1], t]) @ A
        views.append(cv2.GaussianBlur(cv2.warpPerspective(img, H, (900, 700), borderValue=255), (0, 0), 0.7))
    views.append(np.full((700, 900), 255, np.uint8))
    res = calibrate_board(views, CHESS, flags=cv2.CALIB_FIX_K3)
    assert res.n_images_used == 5 and "whole board" in res.skipped[5]
    assert abs(res.camera.fx - 800) < 8 and abs(res.camera.cx - 450) < 8 and res.rms_px < 0.5


def test_printable_chessboard(tmp_path):
    from fgcal.io.printable import write_printable_target

    paths = write_printable_target(CHESS, tmp_path, dpi=254.0)        # 10 px per mm
    img = cv2.imread(str(tmp_path / "board.png"), cv2.IMREAD_GRAYSCALE)
    assert {p.name for p in paths} == {"board.png", "target.yaml"}
    assert img.shape == (1800 + 2 * 300, 2700 + 2 * 300)              # one square of white margin each side
    assert img[305, 305] == 0 and img[295, 295] == 255
    assert yaml.safe_load((tmp_path / "target.yaml").read_text())["target"] == CHESS.to_dict()


def test_marker_refinement_on_a_saddle_board_is_an_error_not_ignored():
    from fgcal.vision.detect import resolve_refine

    assert resolve_refine(CHESS, "auto") == resolve_refine(CHARUCO, "subpix") == "subpix"
    assert resolve_refine(replace(CHARUCO, features="markers"), "auto") == "edge"
    assert resolve_refine(GridBoardSpec(3, 2, 0.04, 0.01), "subpix") == "subpix"
    with pytest.raises(InputError, match="refine 'edge' refines ArUco marker corners; a chessboard"):
        resolve_refine(CHESS, "edge")
