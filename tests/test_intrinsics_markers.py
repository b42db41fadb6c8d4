"""Board intrinsics from a ChArUco board's saddle corners and marker corners together (issue 25): each kind its own
noise group, the marker-corner scale, ``auto``'s held-out choice; against OpenCV on the saddle corners alone."""

from __future__ import annotations

import numpy as np
import pytest

from fgcal.solvers.camera.intrinsics_features import calibrate_board_features
from fgcal.vision.boards import CharucoBoardSpec
from fgcal.vision.camera import Camera
from fgcal.vision.intrinsics import calibrate_board, calibrate_observed, observe_board
from tests.scenes import BOARD_VIEW_CAMERA, board_views

CAM = BOARD_VIEW_CAMERA
BOARD = CharucoBoardSpec(7, 5, 0.03, 0.022, "DICT_5X5_100", features="both")


def views(n: int, seed: int, gamma: float = 1.0) -> list[np.ndarray]:
    return board_views(BOARD, n, seed, gamma)


def calibrate(images, board=BOARD):
    """The camera stage's path: the saddle calibration, then the board's features (both / auto)."""
    obs = observe_board(images, board, find_markers=True)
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


@pytest.mark.parametrize("model", ["pinhole-radtan", "rational", "fisheye"])
def test_the_joint_fit_factor_jacobians_match_central_differences(model):
    from fgcal.kinematics.lie import exp_se3
    from fgcal.solvers.camera.intrinsics_joint import board_residual
    from fgcal.testing import assert_jacobian_close, numerical_jacobian

    rng = np.random.default_rng(7)
    n_c = {"pinhole-radtan": 5, "rational": 8, "fisheye": 4}[model]
    intr = np.r_[560.0, 555.0, 322.0, 238.0, rng.normal(0, 0.02, n_c)]
    T = np.stack([exp_se3(np.r_[0.2, -0.1, 0.05, 0.02, -0.01, 0.5]), exp_se3(np.r_[-0.1, 0.2, 0.1, 0.0, 0.03, 0.6])])
    image = np.array([0, 1, 0, 1, 1, 0, 1])                 # a factor holds the points of a batch of images
    pts, off = rng.uniform(-0.08, 0.08, (7, 3)), rng.normal(0, 0.01, (7, 3))
    pts[:, 2], off[:3] = 0.0, 0.0                        # three saddle corners: no offset
    uv, sig, s = rng.uniform(200, 400, (7, 2)), rng.uniform(0.05, 0.3, 7), 0.98
    e, J = board_residual(T, image, pts, off, s, uv, intr, sig, model, True)
    assert e.shape == (14,) and np.all(np.abs(e) < 1e4) and np.shape(J["pose"]) == (2, 14, 6)

    def moved(b, d):
        out = T.copy()
        out[b] = T[b] @ exp_se3(d)
        return out

    f = {"intrinsics": (lambda k: board_residual(T, image, pts, off, s, uv, k, sig, model)[0], intr),
         "scale": (lambda v: board_residual(T, image, pts, off, v[0], uv, intr, sig, model)[0], np.array([s]))}
    for name, (fn, x0) in f.items():
        assert_jacobian_close(J[name], numerical_jacobian(fn, x0), atol=1e-4, rtol=1e-5, what=name)
    for b in range(2):
        num = numerical_jacobian(
            lambda d, b=b: board_residual(moved(b, d), image, pts, off, s, uv, intr, sig, model)[0], np.zeros(6))
        assert_jacobian_close(J["pose"][b], num, atol=1e-4, rtol=1e-5, what=f"pose {b}")
        assert np.all(J["pose"][b].reshape(7, 2, 6)[image != b] == 0.0)
    assert np.all(J["scale"].reshape(7, 2)[:3] == 0.0)


def test_the_joint_fit_recovers_camera_scale_and_noise_levels_of_synthetic_points():
    """Point-level data (no rendering): saddle corners with 0.1 px noise, marker corners at 0.97 x their offsets
    with 2 x their modelled sigma; the fit from a perturbed camera finds the camera within 4 of its sigmas, s and
    the levels (the variance-component rounds)."""
    from fgcal.kinematics.lie import exp_se3
    from fgcal.solvers.camera.intrinsics_joint import fit_intrinsics_joint
    from fgcal.vision.intrinsics_markers import MarkerCornerObservations

    rng = np.random.default_rng(11)
    cam = CAM
    saddle = BOARD.corners_board()
    _, quads = BOARD.marker_corners_board()
    centre = np.repeat(quads.mean(axis=1, keepdims=True), 4, axis=1).reshape(-1, 3)
    offset = (quads - quads.mean(axis=1, keepdims=True)).reshape(-1, 3)
    obj, px, mk, T = [], [], MarkerCornerObservations([], [], [], [], []), []
    for _ in range(8):
        Ti = exp_se3(np.r_[rng.normal(0, 0.3, 3), rng.normal(0, 0.02, 2), 0.0])
        Ti[:3, 3] = [-0.09 + rng.normal(0, 0.02), -0.06 + rng.normal(0, 0.02), 0.45 + rng.normal(0, 0.05)]
        T.append(Ti)
        obj.append(saddle)
        px.append(cam.project(saddle @ Ti[:3, :3].T + Ti[:3, 3]) + rng.normal(0, 0.1, (len(saddle), 2)))
        sig = rng.uniform(0.02, 0.06, len(centre))
        sub = rng.uniform(size=len(centre)) < 0.2
        true_sig = np.where(sub, 3.0, 2.0) * sig
        p = centre + 0.97 * offset
        mk.centres.append(centre)
        mk.offsets.append(offset)
        noise = true_sig[:, None] * rng.normal(size=(len(p), 2))
        mk.points_px.append(cam.project(p @ Ti[:3, :3].T + Ti[:3, 3]) + noise)
        mk.subpix.append(sub)
        mk.sigma_px.append(sig)
    start = Camera(cam.width, cam.height, cam.fx + 3, cam.fy - 2, cam.cx + 2, cam.cy - 1, cam.dist * 0.9, cam.model)
    fit = fit_intrinsics_joint(obj, px, mk, start, np.array(T))
    assert np.all(np.abs(fit.camera.intrinsics - cam.intrinsics) < 4 * fit.std_intrinsics)
    assert abs(fit.scale - 0.97) < 4 * fit.scale_sigma < 0.002
    assert fit.sigma_px["corners"] == pytest.approx(0.1, rel=0.1)
    assert fit.sigma_px["corners_edge"] == pytest.approx(2.0, rel=0.1)
    assert fit.sigma_px["corners_subpix"] == pytest.approx(3.0, rel=0.15)
    assert fit.n["corners"] == 8 * len(saddle) and fit.status == "converged"


def test_the_markers_found_with_the_board_are_the_ones_found_again(linear):
    """observe_board finds a both board's markers in its one decode; their edge-refined corners are those of
    detecting them again from the images (bit for bit), and a corners board keeps none."""
    from dataclasses import replace

    from fgcal.vision.intrinsics import fit_intrinsics
    from fgcal.vision.intrinsics_markers import observe_marker_corners

    obs = observe_board(linear, BOARD, find_markers=True)
    assert sorted(obs.markers) == obs.used and observe_board(linear[:1], BOARD).markers == {}
    assert observe_board(linear[:1], CharucoBoardSpec(7, 5, 0.03, 0.022, "DICT_5X5_100", features="corners"),
                         find_markers=True).markers == {}
    kept = obs.kept(calibrate_observed(obs, "pinhole-radtan"))
    start = fit_intrinsics(kept.points_board, kept.points_px, kept.size, "pinhole-radtan")
    once = observe_marker_corners(linear, BOARD, kept.used, start.camera, observed=obs)
    again = observe_marker_corners(linear, BOARD, kept.used, start.camera)
    assert once.n_corners > 8 * 40 and once.n_corners == again.n_corners
    for a in ("points_px", "subpix", "sigma_px", "centres"):
        assert all(np.array_equal(x, y) for x, y in zip(getattr(once, a), getattr(again, a), strict=True)), a
    # found with other settings (another image_gamma): not used, the images are decoded again
    assert observe_board(linear[:1], BOARD, image_gamma=2.2, find_markers=True).marker_settings != obs.marker_settings
    other = replace(obs, markers={k: (m[0][:0], m[1][:0], None) for k, m in obs.markers.items()},
                    marker_settings="other")
    gam = observe_marker_corners(linear, BOARD, kept.used, start.camera, observed=other)
    assert all(np.array_equal(x, y) for x, y in zip(gam.points_px, again.points_px, strict=True))
