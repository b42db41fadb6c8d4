"""fgcal's board detection on images drawn by a renderer that is not fgcal's (tests/independent_render.py:
OpenCV's generateImage / a numpy chessboard, warpPerspective, undistortPoints + remap, blur, gamma, noise).

A convention shared by fgcal's renderer and its detector (half-pixel origin, board frame, corner order,
chessboard orientation) would pass fgcal's own render tests; here the truth is cv2.projectPoints of the
board corners in OpenCV's board frame (docs/targets.md), so such a bug fails the bias / id checks below.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from fgcal.vision.board_detect import detect_board
from fgcal.vision.boards import CharucoBoardSpec, ChessboardSpec

TOOL = Path(__file__).resolve().parent / "independent_render.py"   # test support: a renderer not fgcal's


@pytest.fixture(scope="module")
def ir():
    spec = importlib.util.spec_from_file_location("independent_render", TOOL)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["independent_render"] = mod        # dataclasses look their module up
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop("independent_render", None)


def _errors(ir, cam, board, spec, poses, rng, look):
    tex = board.texture()
    found = visible = 0
    errs = []
    for T in poses:
        img = ir.render_board(cam, board, tex, T, rng, look)
        det = detect_board(img, spec)
        ids, cc = det.ids, det.corners_px
        assert det.reason is None, det.reason
        vis = ir.visible(cam, T, board.corners())
        assert set(ids.tolist()) <= set(np.nonzero(vis)[0].tolist())   # no corner outside the view
        visible += int(vis.sum())
        found += len(ids)
        errs.append(cc.reshape(-1, 2) - cam.project(T, board.corners())[ids])
    return found, visible, np.concatenate(errs)


@pytest.mark.parametrize("kind", ["chessboard", "charuco"])
def test_detection_matches_independent_truth(ir, kind):
    cam = ir.Cam(640, 400, np.array([[620.0, 0, 323.4], [0, 617.5, 197.9], [0, 0, 1]]),
                 np.array([-0.12, 0.08, 0.0008, -0.0005, -0.02]))
    if kind == "chessboard":
        board, spec = ir.Board("chessboard", 9, 6, 0.03, px_per_square=80), ChessboardSpec(9, 6, 0.03)
    else:
        board = ir.Board("charuco", 7, 5, 0.04, 0.03, "DICT_5X5_100", px_per_square=80)
        spec = CharucoBoardSpec(7, 5, 0.04, 0.03, "DICT_5X5_100")
    rng = np.random.default_rng(1)
    poses = []
    # upright, turned by ~180° in the image (chessboard orientation) and tilted by ~35°
    for rvec in ([0.05, -0.04, 0.2], [0.1, 0.05, np.pi - 0.3], [0.6, -0.2, -0.5]):
        R = ir.rodrigues(rvec)
        poses.append(ir.make_T(R, np.array([0.01, -0.01, 0.5]) - R @ board.outline().mean(axis=0)))
    look = ir.Look(supersample=3, blur_sigma_px=0.8, noise_sigma=2.0, jpeg_quality=95)
    found, visible, e = _errors(ir, cam, board, spec, poses, rng, look)
    assert found >= (visible if kind == "chessboard" else 0.85 * visible)
    d = np.linalg.norm(e, axis=1)
    assert d.max() < 0.6, f"a corner {d.max():.2f} px from the truth (wrong id / order / orientation?)"
    assert np.sqrt((e ** 2).mean()) < 0.12                     # measured ~0.05 px (docs/independent-renders.md)
    assert np.abs(e.mean(axis=0)).max() < 0.03                  # a half-pixel convention slip is 0.5 px
