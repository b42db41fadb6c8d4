"""Camera intrinsics files: OpenCV FileStorage YAML (as ``calibrateCamera`` users save it) and ROS camera_info YAML.

OpenCV FileStorage XML (``<?xml ...><opencv_storage>``, what OpenCV's calibration sample writes by default) is
read too, with the same keys, through ``cv2.FileStorage``.

Both hold a pinhole matrix and OpenCV's distortion vector of the camera's lens model
(:mod:`fgcal.vision.camera`): ``[k1, k2, p1, p2, k3]`` (``pinhole-radtan``, ROS ``plumb_bob``), ``[k1, k2, p1, p2,
k3, k4, k5, k6]`` (``rational``, ROS ``rational_polynomial``) or ``[k1, k2, k3, k4]`` (``fisheye``, ROS
``equidistant``; OpenCV files mark it ``fisheye_model: 1`` as OpenCV's calibration sample does)::

    %YAML:1.0                          # OpenCV FileStorage (cv2.FileStorage writes this header and the tags)
    ---
    image_width: 1280
    image_height: 720
    camera_matrix: !!opencv-matrix
       rows: 3
       cols: 3
       dt: d
       data: [fx, 0., cx, 0., fy, cy, 0., 0., 1.]
    distortion_coefficients: !!opencv-matrix
       rows: 1
       cols: 5
       dt: d
       data: [k1, k2, p1, p2, k3]

    image_width: 1280                  # ROS camera_info (camera_calibration_parsers)
    image_height: 720
    camera_name: camera
    camera_matrix: {rows: 3, cols: 3, data: [...]}
    distortion_model: plumb_bob
    distortion_coefficients: {rows: 1, cols: 5, data: [...]}
    rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}
    projection_matrix: {rows: 3, cols: 4, data: [fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0]}

:func:`load_camera_file` reads either (also the common key variants ``cameraMatrix`` / ``K``, ``distCoeffs`` /
``D``, a plain list for the coefficients); :func:`save_camera_file` writes either. What fgcal does not have —
other lens models (omnidirectional, double sphere), thin-prism (12) or tilted (14) coefficients that are not
all zero, terms a declared model does not have, skew — raises :class:`CameraFileError` naming the key.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fgcal import validate
from fgcal.errors import FgcalError
from fgcal.io.atomic import atomic_write_text
from fgcal.io.yamlio import parse_yaml
from fgcal.vision.camera import FISHEYE, RADTAN, RATIONAL, Camera, distortion_coefficients, lens_model

FORMATS = ("opencv", "ros")
_MATRIX_KEYS = ("camera_matrix", "cameraMatrix", "K", "intrinsic_matrix")
_DIST_KEYS = ("distortion_coefficients", "distortion_coefficents", "dist_coeffs", "distCoeffs", "D")
_MODEL_KEYS = ("distortion_model", "camera_model", "model")


class CameraFileError(FgcalError):
    """A camera intrinsics file is missing, unreadable, invalid, or uses a model fgcal does not support."""


def _parse_xml(text: str, path: Path) -> dict:
    """An OpenCV FileStorage XML file (OpenCV's calibration sample writes these) -> the mapping of the YAML form."""
    import cv2

    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
        ok = fs.isOpened()
    except (cv2.error, SystemError) as exc:   # the binding wraps a parse error into a SystemError
        cause = exc.__cause__ or exc
        raise CameraFileError(f"{path}: not a readable OpenCV FileStorage XML file "
                              f"({str(cause).strip().splitlines()[-1][:200]})") from None
    if not ok:
        raise CameraFileError(f"{path}: not a readable OpenCV FileStorage XML file")
    try:
        data = {key: _node_value(fs.getNode(key), f"{path}: {key}", 0) for key in fs.root().keys()}
    finally:
        fs.release()
    return data


#: most numbers one FileStorage node may hold (a 64 x 64 matrix); nesting depth of maps / sequences read
_XML_MAX_ITEMS = 64 * 64
_XML_MAX_DEPTH = 4


def _node_value(node: Any, where: str, depth: int) -> Any:
    """A ``cv2.FileNode`` -> plain Python (int, float, str, list, dict), bounded in size and depth.

    Matrices (``type_id="opencv-matrix"``) come out as their ``{rows, cols, dt, data}`` mapping, so
    :func:`_matrix` checks the count of ``data`` against rows x cols before anything is reshaped:
    ``FileNode.mat()`` asserts (a raw ``cv2.error``) when they differ."""
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return float(node.real())
    if node.isString():
        return node.string()
    if node.isMap() or node.isSeq():
        if depth >= _XML_MAX_DEPTH:
            raise CameraFileError(f"{where}: nested deeper than {_XML_MAX_DEPTH} levels")
        if node.size() > _XML_MAX_ITEMS:
            raise CameraFileError(f"{where}: {node.size()} items, more than the {_XML_MAX_ITEMS} a camera file "
                                  "holds")
        if node.isMap():
            return {k: _node_value(node.getNode(k), f"{where}.{k}", depth + 1) for k in node.keys()}
        return [_node_value(node.at(i), where, depth + 1) for i in range(node.size())]
    return None


def _parse(path: Path) -> dict:
    text = validate.read_text(path, CameraFileError, what="camera file")
    if text.lstrip().startswith(("<?xml", "<opencv_storage")):
        return _parse_xml(text, path)
    text = re.sub(r"^%YAML[: ]\d\.\d\s*\n", "", text)           # OpenCV's non-standard directive
    text = text.replace("!!opencv-matrix", "")                   # and its matrix tag
    data = parse_yaml(text, path, CameraFileError)              # size, nesting, alias and integer limits
    if not isinstance(data, dict):
        raise CameraFileError(f"{path}: expected a mapping with image_width, image_height, camera_matrix, "
                              "distortion_coefficients")
    return data


def _find(data: dict, keys: tuple[str, ...], path: Path, what: str) -> tuple[str, Any]:
    for k in keys:
        if k in data:
            return k, data[k]
    raise CameraFileError(f"{path}: missing key {keys[0]!r} ({what}; also accepted: {', '.join(keys[1:])})")


def _matrix(value: Any, key: str, path: Path) -> np.ndarray:
    """A ``{rows, cols, data}`` node (or a plain list / nested list) -> float array (rows, cols) or (k,)."""
    if isinstance(value, dict):
        for k in ("rows", "cols", "data"):
            if k not in value:
                raise CameraFileError(f"{path}: {key}.{k}: missing (a matrix is {{rows, cols, data}})")
        rows, cols = (validate.count(value[k], f"{path}: {key}.{k}", CameraFileError, high=64)
                      for k in ("rows", "cols"))
        arr = _floats(value["data"], f"{key}.data", path)
        if arr.size != rows * cols:
            raise CameraFileError(f"{path}: {key}.data: {arr.size} numbers for rows x cols = {rows} x {cols}")
        return arr.reshape(rows, cols)
    return _floats(value, key, path)


def _floats(value: Any, key: str, path: Path) -> np.ndarray:
    if isinstance(value, list):      # counted before numpy sees it (a YAML alias bomb cannot allocate GiBs)
        nested = bool(value) and isinstance(value[0], list)
        value = validate.float_array(value, (None, None) if nested else (None,), f"{path}: {key}", CameraFileError)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CameraFileError(f"{path}: {key}: expected numbers, got {value!r}") from None
    if arr.ndim == 0 or not np.all(np.isfinite(arr)):
        raise CameraFileError(f"{path}: {key}: expected finite numbers, got {value!r}")
    return arr


def _size(data: dict, path: Path) -> tuple[int, int]:
    out = []
    for keys in (("image_width", "width"), ("image_height", "height")):
        key, v = _find(data, keys, path, "image size [px]")
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise CameraFileError(f"{path}: {key}: expected a positive integer [px], got {v!r}")
        out.append(v)
    return out[0], out[1]


def _declared_model(data: dict, path: Path) -> str | None:
    """The lens model the file declares (``distortion_model`` / ``model`` / ``camera_model`` / OpenCV's
    ``fisheye_model: 1``), or None. ``camera_model: pinhole`` (Kalibr's projection) declares none."""
    found: dict[str, str] = {}
    for key in _MODEL_KEYS:
        if key not in data:
            continue
        name = str(data[key]).strip().lower()
        if key == "camera_model" and name == "pinhole":
            continue
        found[key] = lens_model(name, f"{path}: {key}", CameraFileError).name
    if "fisheye_model" in data:
        flag = data["fisheye_model"]
        if flag not in (0, 1, True, False):
            raise CameraFileError(f"{path}: fisheye_model: expected 0 or 1 (OpenCV's calibration sample), got {flag!r}")
        if flag:
            found["fisheye_model"] = FISHEYE
    if len(set(found.values())) > 1:
        raise CameraFileError(f"{path}: the file declares different lens models: "
                              + ", ".join(f"{k}: {v}" for k, v in found.items()))
    return next(iter(found.values()), None)


def load_camera_file(path: str | Path) -> Camera:
    """Read an OpenCV FileStorage (YAML or XML) or ROS camera_info YAML file into a :class:`Camera`.

    The lens model is the declared one (ROS ``distortion_model: plumb_bob | rational_polynomial | equidistant``,
    Kalibr's ``distortion_model: radtan | equidistant``, OpenCV's ``fisheye_model: 1``); without a declaration it
    is OpenCV's reading of the vector: ``rational`` when any of k4 k5 k6 is non-zero, else ``pinhole-radtan``.
    """
    path = Path(path)
    return camera_from_mapping(_parse(path), path)


def camera_from_mapping(data: dict, path: str | Path) -> Camera:
    """A :class:`Camera` from the parsed mapping of a camera file (the keys of :func:`load_camera_file`; also what
    the rosbag importer builds from a sensor_msgs/CameraInfo message); ``path`` names the source in messages."""
    model = _declared_model(data, path)
    width, height = _size(data, path)
    kkey, kval = _find(data, _MATRIX_KEYS, path, "3x3 camera matrix [px]")
    K = _matrix(kval, kkey, path)
    if K.size != 9:
        raise CameraFileError(f"{path}: {kkey}: expected a 3x3 matrix, got {K.size} numbers")
    K = K.reshape(3, 3)
    if abs(K[0, 1]) > 1e-12:
        raise CameraFileError(f"{path}: {kkey}: skew {K[0, 1]:.6g} is not supported (fgcal's camera has none)")
    if np.abs(K[[1, 2, 2], [0, 0, 1]]).max() > 1e-12 or abs(K[2, 2] - 1) > 1e-12:
        raise CameraFileError(f"{path}: {kkey}: not a camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]")
    dkey, dval = _find(data, _DIST_KEYS, path, "distortion k1 k2 p1 p2 [k3]")
    dist = _matrix(dval, dkey, path).ravel()
    if model is None:
        if dist.size not in (4, 5, 8, 12, 14):
            raise CameraFileError(f"{path}: {dkey}: expected 4 or 5 coefficients (k1 k2 p1 p2 [k3]; 8 with the "
                                  f"rational k4 k5 k6), got {dist.size}")
        model = RATIONAL if np.any(dist[5:8] != 0) else RADTAN
    coeffs = distortion_coefficients(dist, model, f"{path}: {dkey}", CameraFileError)
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise CameraFileError(f"{path}: {kkey}: fx and fy must be > 0 [px], got {K[0, 0]}, {K[1, 1]}")
    return Camera(width, height, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), coeffs, model)


def _flow(values: np.ndarray) -> str:
    return "[" + ", ".join(repr(float(x)) for x in values) + "]"


def camera_file_text(camera: Camera, format: str = "opencv", camera_name: str = "camera") -> str:
    """The text of :func:`save_camera_file`: the model's coefficients (5, 8 or 4); a fisheye's OpenCV file
    carries ``fisheye_model: 1`` (as OpenCV's calibration sample writes it), a ROS file the model's
    ``distortion_model`` (``plumb_bob``, ``rational_polynomial``, ``equidistant``)."""
    K = camera.K.ravel()
    d = np.asarray(camera.dist, dtype=float)
    if format == "opencv":
        def mat(name: str, rows: int, cols: int, v: np.ndarray) -> str:
            return f"{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: {_flow(v)}\n"
        return (f"%YAML:1.0\n---\nimage_width: {int(camera.width)}\nimage_height: {int(camera.height)}\n"
                + ("fisheye_model: 1\n" if camera.model == FISHEYE else "")
                + mat("camera_matrix", 3, 3, K) + mat("distortion_coefficients", 1, len(d), d))
    if format == "ros":
        P = np.hstack([camera.K, np.zeros((3, 1))]).ravel()
        def mat(name: str, rows: int, cols: int, v: np.ndarray) -> str:  # noqa: E306
            return f"{name}:\n  rows: {rows}\n  cols: {cols}\n  data: {_flow(v)}\n"
        return (f"image_width: {int(camera.width)}\nimage_height: {int(camera.height)}\n"
                f"camera_name: {yaml.safe_dump(camera_name).splitlines()[0]}\n" + mat("camera_matrix", 3, 3, K)
                + f"distortion_model: {camera.lens.ros_name}\n" + mat("distortion_coefficients", 1, len(d), d)
                + mat("rectification_matrix", 3, 3, np.eye(3).ravel()) + mat("projection_matrix", 3, 4, P))
    raise CameraFileError(f"camera file format must be one of {FORMATS}, got {format!r}")


def save_camera_file(camera: Camera, path: str | Path, format: str = "opencv", camera_name: str = "camera") -> Path:
    """Write ``camera`` as an OpenCV FileStorage (``"opencv"``) or ROS camera_info (``"ros"``) YAML file."""
    return atomic_write_text(path, camera_file_text(camera, format, camera_name))
