"""The three lens models (fgcal.vision.camera): projection equal to OpenCV's, analytic Jacobians against central
differences, undistortion, camera files and the factors' projection with each model."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fgcal.factors.projection import intrinsics_names, project
from fgcal.io.camera_file import load_camera_file, save_camera_file
from fgcal.testing import assert_jacobian_close, numerical_jacobian
from fgcal.vision.camera import CAMERA_MODELS, FISHEYE, RADTAN, RATIONAL, Camera, distortion, undistort_normalized

#: one camera per model, with strong distortion (a wide-angle lens of each kind)
CAMS = {
    RADTAN: Camera(1280, 720, 950.0, 940.0, 641.0, 359.0, np.array([-0.22, 0.06, 5e-4, -3e-4, -0.01])),
    RATIONAL: Camera(1280, 720, 700.0, 705.0, 642.0, 361.0,
                     np.array([0.8, -0.3, 4e-4, -2e-4, 0.02, 1.1, -0.1, 0.05]), RATIONAL),
    FISHEYE: Camera(1280, 720, 420.0, 421.0, 640.5, 359.5, np.array([0.05, -0.02, 0.004, -0.001]), FISHEYE),
}


def points(rng: np.random.Generator, n: int = 60, half_fov: float = 1.0) -> np.ndarray:
    """Points in front of the camera within ``half_fov`` [rad] of the axis."""
    theta = rng.uniform(0, half_fov, n)
    phi = rng.uniform(-np.pi, np.pi, n)
    d = rng.uniform(0.4, 2.0, n)
    return d[:, None] * np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])


def opencv_project(cam: Camera, p: np.ndarray) -> np.ndarray:
    if cam.model == FISHEYE:
        out = cv2.fisheye.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, cam.dist)[0]
        return out.reshape(-1, 2)
    return cv2.projectPoints(p, np.zeros(3), np.zeros(3), cam.K, cam.dist)[0].reshape(-1, 2)


@pytest.mark.parametrize("model", CAMERA_MODELS)
def test_projection_equals_opencv(model):
    cam = CAMS[model]
    p = points(np.random.default_rng(0), half_fov=1.1 if model == FISHEYE else 0.55)
    ref = opencv_project(cam, p)
    assert np.abs(cam.project(p) - ref).max() < 1e-8
    assert np.abs(project(p, cam.intrinsics, model=model) - ref).max() < 1e-8
    assert np.abs(cam.project(np.array([[0.0, 0.0, 1.0]])) - [cam.cx, cam.cy]).max() < 1e-12   # the axis


@pytest.mark.parametrize("model", CAMERA_MODELS)
def test_projection_jacobians_numerically(model):
    cam = CAMS[model]
    rng = np.random.default_rng(1)
    P = np.r_[points(rng, 12, 1.1 if model == FISHEYE else 0.55), [[1e-5, -2e-5, 1.0], [0.0, 0.0, 0.7]]]
    intr = cam.intrinsics
    uv, D_p, D_k = project(P, intr, jacobians=True, model=model)
    assert D_k.shape == (len(P), 2, len(intrinsics_names(model)))
    for k in range(len(P)):
        assert_jacobian_close(D_p[k], numerical_jacobian(lambda q, k=k: project(q[None], intr, model=model)[0], P[k]),
                              atol=1e-4, rtol=1e-6, what=f"{model} d uv / d point {k}")
        assert_jacobian_close(D_k[k], numerical_jacobian(lambda i, k=k: project(P[k:k + 1], i, model=model)[0], intr,
                                                         eps=1e-7), atol=1e-4, rtol=1e-6, what=f"{model} d uv / d intr")
    assert_jacobian_close(cam.project_jacobian(P), D_p, atol=1e-12, what="Camera.project_jacobian")


@pytest.mark.parametrize("model", CAMERA_MODELS)
def test_undistortion_inverts_the_model_and_matches_opencv(model):
    cam = CAMS[model]
    p = points(np.random.default_rng(2), half_fov=1.1 if model == FISHEYE else 0.55)
    px = cam.project(p)
    xy, ok = cam.normalized_from_pixels(px)
    assert ok.all()
    assert np.abs(xy - p[:, :2] / p[:, 2:]).max() < 1e-10
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    und = (cv2.fisheye.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.dist, criteria=crit) if model == FISHEYE
           else cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.dist, None, None, None, crit)).reshape(-1, 2)
    assert np.abs(xy - und).max() < 1e-6
    # a close start (a neighbour's solution) converges to the same point
    near, ok2 = cam.normalized_from_pixels(px, xy + 1e-3)
    assert ok2.all() and np.abs(near - xy).max() < 1e-10
    back = cam.pixels_from_pinhole(cam.pinhole_from_pixels(px))
    assert np.abs(back - px).max() < 1e-8


def test_fisheye_beyond_ninety_degrees_is_not_ok():
    cam = CAMS[FISHEYE]
    rd = np.array([np.pi / 2 * 1.05 * (1 + 0.05 * (np.pi / 2) ** 2)])   # beyond θ = 90°
    _, _, ok = undistort_normalized(rd, np.zeros(1), cam.dist, FISHEYE)
    assert not ok.any()


def test_fisheye_series_near_the_axis_is_continuous():
    d = CAMS[FISHEYE].dist
    r = np.array([0.9999e-3, 1.0001e-3])
    xd, _, J, C = distortion(r, np.zeros(2), d, FISHEYE)
    assert abs(xd[1] / r[1] - xd[0] / r[0]) < 1e-9 and np.abs(np.diff(J[:, 0, 0])) < 1e-9
    assert np.abs(np.diff(C[:, 0, :], axis=0)).max() < 1e-9


@pytest.mark.parametrize("model", CAMERA_MODELS)
@pytest.mark.parametrize("fmt", ["opencv", "ros"])
def test_camera_files_round_trip_each_model(tmp_path, model, fmt):
    cam = CAMS[model]
    path = save_camera_file(cam, tmp_path / "cam.yaml", fmt)
    text = path.read_text()
    assert f"cols: {cam.lens.n_coefficients}" in text
    if fmt == "ros":
        assert f"distortion_model: {cam.lens.ros_name}" in text
    back = load_camera_file(path)
    assert back.to_dict() == cam.to_dict()


def test_opencv_written_fisheye_and_rational_files(tmp_path):
    """Files as OpenCV writes them: 8 coefficients are the rational model; a fisheye carries fisheye_model: 1."""
    for model, extra in ((RATIONAL, {}), (FISHEYE, {"fisheye_model": 1})):
        cam = CAMS[model]
        fs = cv2.FileStorage(str(tmp_path / f"{model}.yaml"), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", cam.width)
        fs.write("image_height", cam.height)
        for k, v in extra.items():
            fs.write(k, v)
        fs.write("camera_matrix", cam.K)
        fs.write("distortion_coefficients", cam.dist.reshape(-1, 1))
        fs.release()
        assert load_camera_file(tmp_path / f"{model}.yaml").to_dict() == cam.to_dict()
