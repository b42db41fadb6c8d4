"""Camera intrinsics files (fgcal.io.camera_file): OpenCV FileStorage and ROS camera_info YAML, both ways."""

from __future__ import annotations

import numpy as np
import pytest

from fgcal.io.camera_file import CameraFileError, camera_file_text, load_camera_file, save_camera_file
from fgcal.vision.camera import Camera

CAM = Camera(1280, 720, 901.5, 899.25, 641.1, 359.9, np.array([-0.1, 0.05, 1e-4, -2e-4, 0.01]))

ROS_TEXT = """image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [415.1, 0., 320.5, 0., 410.5, 240.1, 0., 0., 1.]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.017, -0.007, 0.0057, -0.0001, 0.]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1., 0., 0., 0., 1., 0., 0., 0., 1.]
projection_matrix:
  rows: 3
  cols: 4
  data: [415.1, 0., 320.5, 0., 0., 410.5, 240.1, 0., 0., 0., 1., 0.]
"""


def _same(a: Camera, b: Camera) -> bool:
    return a.to_dict() == b.to_dict()


@pytest.mark.parametrize("fmt", ["opencv", "ros"])
def test_round_trip(tmp_path, fmt):
    path = save_camera_file(CAM, tmp_path / f"{fmt}.yaml", fmt, camera_name="cam0")
    assert _same(load_camera_file(path), CAM)


def _write_filestorage(cv2, path, dist_shape=(1, 5)):  # noqa: ANN001
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)   # as calibrateCamera users save it
    fs.write("image_width", 1280)
    fs.write("image_height", 720)
    fs.write("camera_matrix", CAM.K)
    fs.write("distortion_coefficients", CAM.dist.reshape(dist_shape))
    fs.release()


def test_opencv_filestorage_both_ways(tmp_path):
    cv2 = pytest.importorskip("cv2")
    _write_filestorage(cv2, tmp_path / "cv.yaml")
    assert _same(load_camera_file(tmp_path / "cv.yaml"), CAM)
    save_camera_file(CAM, tmp_path / "ours.yaml", "opencv")
    fs = cv2.FileStorage(str(tmp_path / "ours.yaml"), cv2.FILE_STORAGE_READ)       # OpenCV reads ours
    assert np.array_equal(fs.getNode("camera_matrix").mat(), CAM.K)
    assert np.array_equal(fs.getNode("distortion_coefficients").mat().ravel(), CAM.dist)
    assert int(fs.getNode("image_width").real()) == 1280
    fs.release()


def test_ros_camera_info_and_key_variants(tmp_path):
    (tmp_path / "ros.yaml").write_text(ROS_TEXT)
    cam = load_camera_file(tmp_path / "ros.yaml")
    assert (cam.width, cam.height, cam.fx, cam.cy) == (640, 480, 415.1, 240.1)
    variant = ROS_TEXT.replace("distortion_coefficients:\n  rows: 1\n  cols: 5\n  data:", "D:")
    variant = variant.replace("camera_matrix:", "K:").replace("distortion_model", "camera_model")
    (tmp_path / "v.yaml").write_text(variant)
    assert _same(load_camera_file(tmp_path / "v.yaml"), cam)
    four = ROS_TEXT.replace("cols: 5\n  data: [-0.017, -0.007, 0.0057, -0.0001, 0.]",
                            "cols: 4\n  data: [-0.017, -0.007, 0.0057, -0.0001]")
    (tmp_path / "four.yaml").write_text(four)
    assert _same(load_camera_file(tmp_path / "four.yaml"), cam)
    eight = ROS_TEXT.replace("cols: 5\n  data: [-0.017, -0.007, 0.0057, -0.0001, 0.]",
                             "cols: 8\n  data: [-0.017, -0.007, 0.0057, -0.0001, 0., 0., 0., 0.]")
    (tmp_path / "eight.yaml").write_text(eight)
    assert _same(load_camera_file(tmp_path / "eight.yaml"), cam)       # k4..k6 all zero: the same model


@pytest.mark.parametrize("old, new, match", [
    ("camera_matrix:", "intrinsics:", r"missing key 'camera_matrix'"),
    ("image_width: 640", "image_width: -640", r"image_width: expected a positive integer"),
    ("image_height: 480\n", "", r"missing key 'image_height'"),
    ("data: [415.1, 0., 320.5, 0., 410.5, 240.1, 0., 0., 1.]", "data: [415.1, 0., 320.5, 0., 410.5, 240.1]",
     r"camera_matrix.data: 6 numbers for rows x cols = 3 x 3"),
    ("data: [415.1, 0., 320.5, 0., 410.5, 240.1, 0., 0., 1.]", "data: [.nan, 0., 320.5, 0., 410.5, 240.1, 0., 0., 1.]",
     r"camera_matrix.data: .*finite"),
    ("data: [415.1, 0., 320.5, 0., 410.5, 240.1, 0., 0., 1.]", "data: [415.1, 2., 320.5, 0., 410.5, 240.1, 0., 0., 1.]",
     r"camera_matrix: skew 2 is not supported"),
    ("distortion_model: plumb_bob", "distortion_model: equidistant",
     r"distortion_coefficients: a fisheye camera has 4 coefficients \[k1, k2, k3, k4\], got 5"),
    ("distortion_model: plumb_bob", "distortion_model: omni", r"distortion_model: 'omni' \(omnidirectional"),
    ("distortion_model: plumb_bob", "distortion_model: plumb_bob\nfisheye_model: 1",
     r"different lens models: distortion_model: pinhole-radtan, fisheye_model: fisheye"),
    ("cols: 5\n  data: [-0.017, -0.007, 0.0057, -0.0001, 0.]",
     "cols: 8\n  data: [-0.017, -0.007, 0.0057, -0.0001, 0., 0.1, 0., 0.]",
     r"distortion_coefficients: 8 coefficients with k4 = 0.1: the pinhole-radtan model .*model: rational"),
    ("cols: 5\n  data: [-0.017, -0.007, 0.0057, -0.0001, 0.]",
     "cols: 12\n  data: [-0.017, -0.007, 0.0057, -0.0001, 0., 0.1, 0., 0., 0.01, 0., 0., 0.]",
     r"12 coefficients with k4 = 0.1, s1 = 0.01: the pinhole-radtan model .*THIN_PRISM"),
    ("cols: 5\n  data: [-0.017, -0.007, 0.0057, -0.0001, 0.]", "cols: 3\n  data: [-0.017, -0.007, 0.0057]",
     r"distortion_coefficients: expected 4, 5, 8, 12 or 14 distortion coefficients"),
    ("  rows: 1\n  cols: 5\n", "  cols: 5\n", r"distortion_coefficients.rows: missing"),
    ("image_width: 640", "image_width: [640", r"not valid YAML"),
])
def test_bad_files(tmp_path, old, new, match):
    assert old in ROS_TEXT
    (tmp_path / "bad.yaml").write_text(ROS_TEXT.replace(old, new))
    with pytest.raises(CameraFileError, match=match):
        load_camera_file(tmp_path / "bad.yaml")


def test_missing_file_and_unknown_format(tmp_path):
    with pytest.raises(CameraFileError, match="camera file not found"):
        load_camera_file(tmp_path / "nope.yaml")
    with pytest.raises(CameraFileError, match=r"format must be one of \('opencv', 'ros'\)"):
        camera_file_text(CAM, "kalibr")


def test_opencv_filestorage_xml(tmp_path):
    """OpenCV's calibration sample writes XML by default; it was refused as 'expected a mapping'."""
    cv2 = pytest.importorskip("cv2")
    _write_filestorage(cv2, tmp_path / "cam.xml", (5, 1))
    assert _same(load_camera_file(tmp_path / "cam.xml"), CAM)
    text = (tmp_path / "cam.xml").read_text()
    (tmp_path / "broken.xml").write_text(text.replace("</opencv_storage>", ""))
    with pytest.raises(CameraFileError, match="broken.xml: not a readable OpenCV FileStorage XML file"):
        load_camera_file(tmp_path / "broken.xml")
    (tmp_path / "nosize.xml").write_text(text.replace("image_width", "imagewidth"))
    with pytest.raises(CameraFileError, match="nosize.xml: missing key 'image_width'"):
        load_camera_file(tmp_path / "nosize.xml")
