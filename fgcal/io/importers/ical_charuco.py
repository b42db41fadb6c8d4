"""Importer for ROS-Industrial's ``test_set_charuco`` (real ChArUco images, board on the tool, robot-reported
tool poses, no joints) into an fgcal dataset folder (hand-eye only: tool-pose columns x..qz)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from fgcal import validate
from fgcal.errors import DatasetError
from fgcal.io.atomic import check_output_folder, writing_folder
from fgcal.io.dataset import Samples, write_dataset_files
from fgcal.io.importers.common import ical_pose
from fgcal.io.yamlio import read_yaml
from fgcal.vision.boards import board_spec_from_dict
from fgcal.vision.camera import Camera

#: OpenCV dictionary ids used by the ROS-Industrial target finder
DICTIONARIES = {0: "DICT_4X4_50", 1: "DICT_4X4_100", 2: "DICT_4X4_250", 3: "DICT_4X4_1000", 4: "DICT_5X5_50",
                5: "DICT_5X5_100", 6: "DICT_5X5_250", 7: "DICT_5X5_1000", 8: "DICT_6X6_50", 9: "DICT_6X6_100",
                10: "DICT_6X6_250", 11: "DICT_6X6_1000"}


def _pose(path: Path) -> np.ndarray:
    return ical_pose(read_yaml(path, DatasetError), str(path))


def _source(cal: dict, where: str) -> tuple[dict, dict, list]:
    """The checked ``target_finder``, ``intrinsics`` and ``data`` entries of cal_data.yaml."""
    for key in ("target_finder", "intrinsics", "data"):
        if key not in cal:
            raise DatasetError(f"{where}: missing key {key!r} (expected target_finder, intrinsics and data)")
    tf = validate.mapping(cal["target_finder"], f"{where}: target_finder", DatasetError)
    intr = validate.mapping(cal["intrinsics"], f"{where}: intrinsics", DatasetError)
    entries = validate.sequence(cal["data"], f"{where}: data", DatasetError, low=1)
    for k, e in enumerate(entries):
        e = validate.mapping(e, f"{where}: data[{k}]", DatasetError)
        for key in ("image", "pose"):
            if key not in e:
                raise DatasetError(f"{where}: data[{k}]: missing key {key!r}")
    return tf, intr, entries


def read_image_pose_pairs(src: Path, entries: list, where: str) -> tuple[list[Path], list[np.ndarray], tuple[int, int]]:
    """The images and robot-reported T_base_tool of cal_data.yaml's ``data`` entries, checked: every image exists,
    decodes and has the first image's size, no file name repeats. Returns (images, poses, (width, height))."""
    import cv2

    from fgcal.vision.detect import read_image_size

    images, poses, size = [], [], None
    for k, e in enumerate(entries):
        w = f"{where}: data[{k}]"
        img = validate.relative_path(e["image"], src, f"{w}.image", DatasetError)
        if not img.is_file():
            raise DatasetError(f"{w}: image {img} not found")
        wh = read_image_size(img, DatasetError)
        if cv2.imread(str(img), cv2.IMREAD_GRAYSCALE) is None:   # the header may be fine and the pixels not
            raise DatasetError(f"{img}: the image cannot be decoded (corrupt file?)")
        if size is not None and wh != size:
            raise DatasetError(f"{img}: image is {wh[0]}x{wh[1]} px, the first image {size[0]}x{size[1]} px")
        size = wh
        images.append(img)
        poses.append(_pose(validate.relative_path(e["pose"], src, f"{w}.pose", DatasetError)))
    names = [img.name for img in images]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DatasetError(f"{where}: image file name(s) {dup} used more than once")
    assert size is not None
    return images, poses, size


def write_tool_pose_dataset(out: Path, images: list[Path], poses: list[np.ndarray], dataset: dict,
                            force: bool = False) -> Path:
    """An fgcal dataset folder at ``out`` (atomically; ``force``: replacing an existing one): the images copied,
    samples.csv with the tool poses."""
    with writing_folder(out, DatasetError, replace=force) as tmp:
        (tmp / "images").mkdir()
        for img in images:
            shutil.copy2(img, tmp / "images" / img.name)
        m = len(images)
        samples = Samples(np.array([img.name for img in images]), np.arange(m), np.array([""] * m), None,
                          np.stack(poses), None, np.arange(m) + 2)
        write_dataset_files(tmp, dataset, samples)
    return out


def import_ical_charuco(src: str | Path, out: str | Path, force: bool = False) -> Path:
    """Convert ``src`` (the folder with cal_data.yaml, images/, poses/) to an fgcal dataset at ``out``.

    Every image's size is read from its header (all must agree, none may be corrupt) before anything is
    written; ``out`` must be new, or with ``force`` an fgcal dataset folder.
    """
    src, out = Path(src), Path(out)
    check_output_folder(out, force, "dataset", DatasetError)
    where = str(src / "cal_data.yaml")
    cal = validate.mapping(read_yaml(src / "cal_data.yaml", DatasetError), where, DatasetError)
    tf, intr, entries = _source(cal, where)
    dictionary = DICTIONARIES.get(validate.integer(tf.get("dictionary"), f"{where}: target_finder.dictionary",
                                                   DatasetError))
    if dictionary is None:
        raise DatasetError(f"{where}: target_finder.dictionary: expected one of {sorted(DICTIONARIES)}, got "
                           f"{tf.get('dictionary')!r}")
    images, poses, (w, h) = read_image_pose_pairs(src, entries, where)
    camera = Camera.from_dict({"width": w, "height": h, **{k: intr[k] for k in ("fx", "fy", "cx", "cy") if k in intr}},
                              f"{where}: intrinsics", DatasetError)
    # ROS-I "rows: 7, cols: 5" is OpenCV's CharucoBoard((squares_x=cols, squares_y=rows))
    board = board_spec_from_dict({"type": "charuco", "squares_x": tf.get("cols"), "squares_y": tf.get("rows"),
                                  "square_length": tf.get("chessboard_dim"),
                                  "marker_length": tf.get("aruco_marker_dim"), "dictionary": dictionary},
                                 f"{where}: target_finder (rows, cols, chessboard_dim, aruco_marker_dim)", DatasetError)
    dataset = {
        "name": "ical-charuco-static", "setup": "eye-to-hand",
        "source": f"imported from {src} (ROS-Industrial industrial_calibration examples, Apache-2.0)",
        # the source gives pinhole intrinsics without distortion
        "camera": camera.to_dict(),
        "target": board.to_dict(),
        # the source states no tool-pose accuracy: no tool_sigma_m / _rad, so the hand-eye graph chooses
        # the tool-pose prior by cross-validation (docs/hand-eye.md)
        "noise": {"pixel_sigma": 0.5},
    }
    return write_tool_pose_dataset(out, images, poses, dataset, force)
