"""The camera model gtsam and OpenCV share (fx fy cx cy, no skew, k1 k2 p1 p2 k3) and its input checks."""

from __future__ import annotations

import cv2
import gtsam
import numpy as np
import pytest

from fgcal.errors import DatasetError
from fgcal.factors.projection import intrinsics_vector, project
from fgcal.vision.camera import Camera, distortion_5

BASE = {"width": 640, "height": 480, "fx": 500.0, "fy": 510.0, "cx": 320.0, "cy": 240.0}
CAM = Camera(1280, 720, 950.0, 940.0, 641.0, 359.0, np.array([-0.12, 0.05, 5e-4, -3e-4, 0.01]))


def points(rng: np.random.Generator, n: int = 50) -> np.ndarray:
    return np.column_stack([rng.uniform(-0.3, 0.3, (n, 2)), rng.uniform(0.5, 1.5, n)])


def test_projection_equals_opencv_with_k3():
    p = points(np.random.default_rng(0))
    ref = cv2.projectPoints(p, np.zeros(3), np.zeros(3), CAM.K, CAM.dist)[0].reshape(-1, 2)
    assert np.abs(CAM.project(p) - ref).max() < 1e-9
    uv = project(p, intrinsics_vector(CAM))           # the factors' projection (with k3)
    assert np.abs(uv - ref).max() < 1e-9


def test_gtsam_cal3ds2_is_the_same_model_without_k3():
    """gtsam's Cal3DS2 (fx, fy, s, u0, v0, k1, k2, p1, p2) equals the model with s = 0 and k3 = 0 only."""
    p = points(np.random.default_rng(1), 20)
    d = CAM.dist.copy()
    d[4] = 0.0
    cam = Camera(CAM.width, CAM.height, CAM.fx, CAM.fy, CAM.cx, CAM.cy, d)
    cal = gtsam.Cal3DS2(cam.fx, cam.fy, 0.0, cam.cx, cam.cy, *d[:4])
    ours = cam.project(p)
    for q, uv in zip(p, ours, strict=True):
        g = gtsam.PinholeCameraCal3DS2(gtsam.Pose3(), cal).project(gtsam.Point3(*q))
        assert np.abs(np.asarray(g) - uv).max() < 1e-6
    assert np.abs(CAM.project(p) - ours).max() > 1e-3     # k3 matters: Cal3DS2 alone could not hold CAM


def test_skew_is_an_error_not_ignored():
    """Before: ``skew: 0.5`` was accepted and silently dropped from the model."""
    with pytest.raises(DatasetError, match=r"camera\.skew: 0\.5 px is not supported"):
        Camera.from_dict({**BASE, "skew": 0.5}, "camera", DatasetError)
    assert Camera.from_dict({**BASE, "skew": 0}, "camera", DatasetError).fx == 500.0


@pytest.mark.parametrize("n", [8, 12, 14])
def test_extra_distortion_terms_are_errors_naming_them(n):
    dist = [0.1, -0.05, 0.0, 0.0, 0.01] + [0.0] * (n - 5)
    assert np.allclose(Camera.from_dict({**BASE, "dist": dist}, "camera", DatasetError).dist, dist[:5])
    dist[5] = 0.3
    with pytest.raises(DatasetError, match=rf"camera\.dist: {n} coefficients with k4 = 0\.3.*model: rational"):
        Camera.from_dict({**BASE, "dist": dist}, "camera", DatasetError)
    with pytest.raises(DatasetError, match="expected 4 or 5 numbers"):
        Camera.from_dict({**BASE, "dist": [0.1] * 6}, "camera", DatasetError)
    if n > 8:     # the rational model has k4..k6, not the thin-prism / tilted terms
        assert Camera.from_dict({**BASE, "dist": dist, "model": "rational"}, "camera", DatasetError).dist[5] == 0.3
        dist[9] = 1e-3
        with pytest.raises(DatasetError, match=r"s2 = 0\.001: the rational model has .*THIN_PRISM"):
            Camera.from_dict({**BASE, "dist": dist, "model": "rational"}, "camera", DatasetError)


def test_lens_models_and_unknown_keys():
    cam = Camera.from_dict({**BASE, "model": "fisheye", "dist": [0.1, 0.01, 0, 0]}, "camera", DatasetError)
    assert cam.model == "fisheye" and cam.to_dict()["model"] == "fisheye" and cam.dist.tolist() == [0.1, 0.01, 0, 0]
    assert Camera.from_dict({**BASE, "model": "equidistant", "dist": [0] * 4}, "c", DatasetError).model == "fisheye"
    assert Camera.from_dict({**BASE, "model": "rational_polynomial", "dist": [0] * 8}, "c", DatasetError).model \
        == "rational"
    assert "model" not in Camera.from_dict(BASE, "camera", DatasetError).to_dict()      # absent = pinhole-radtan
    with pytest.raises(DatasetError, match=r"camera\.dist: expected 4 numbers \[k1, k2, k3, k4\] for model fisheye"):
        Camera.from_dict({**BASE, "model": "fisheye", "dist": [0.1] * 5}, "camera", DatasetError)
    with pytest.raises(DatasetError, match=r"camera\.model: 'omni' \(omnidirectional"):
        Camera.from_dict({**BASE, "model": "omni"}, "camera", DatasetError)
    with pytest.raises(DatasetError, match=r"camera\.model: expected one of"):
        Camera.from_dict({**BASE, "model": "magic"}, "camera", DatasetError)
    with pytest.raises(DatasetError, match=r"unknown key 'k3'; allowed keys: cx, cy, dist"):
        Camera.from_dict({**BASE, "k3": 0.1}, "camera", DatasetError)
    assert Camera.from_dict({**BASE, "model": "plumb_bob"}, "camera", DatasetError).cx == 320.0


def test_distortion_5_reads_opencv_vectors():
    assert distortion_5(np.array([0.1, 0.2, 0.0, 0.0])).tolist() == [0.1, 0.2, 0.0, 0.0, 0.0]
    with pytest.raises(DatasetError, match="tau_x = 0.001"):
        distortion_5(np.r_[np.zeros(12), 1e-3, 0.0], "dist", DatasetError)


def test_dataset_camera_from_opencv_and_ros_files(tmp_path):
    import yaml

    from fgcal.io.camera_file import save_camera_file
    from fgcal.io.dataset import load_dataset

    for fmt in ("opencv", "ros"):
        root = tmp_path / fmt
        root.mkdir()
        save_camera_file(CAM, root / "cam.yaml", fmt)
        data = {"format": "fgcal-dataset/1", "camera": {"file": "cam.yaml"},
                "target": {"type": "chessboard", "squares_x": 9, "squares_y": 6, "square_length": 0.03}}
        (root / "dataset.yaml").write_text(yaml.safe_dump(data))
        (root / "samples.csv").write_text("image,x,y,z,qw,qx,qy,qz\na.png,0,0,0,1,0,0,0\n")
        cam = load_dataset(root).camera
        assert cam.width == 1280 and np.allclose(cam.dist, CAM.dist) and cam.fx == CAM.fx
    data["camera"] = {"file": "missing.yaml"}
    (root / "dataset.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(DatasetError, match=r"camera\.file: .*not found"):
        load_dataset(root)
    data["camera"] = {"file": "cam.yaml", "fx": 3.0}
    (root / "dataset.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(DatasetError, match="no other key"):
        load_dataset(root)
