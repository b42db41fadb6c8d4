"""Importer for ROS-Industrial's ``test_set_10x10`` (real images of a 10 x 10 modified circle grid from a wrist
camera, robot-reported tool poses, no joints) into an fgcal dataset folder: eye-in-hand, hand-eye only (tool-pose
columns x..qz), the target ``{type: circle-grid, layout: modified}`` (docs/targets.md "Circle grids")."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fgcal import validate
from fgcal.errors import DatasetError
from fgcal.io.atomic import check_output_folder
from fgcal.io.importers.common import ical_pose
from fgcal.io.importers.ical_charuco import _source, read_image_pose_pairs, write_tool_pose_dataset
from fgcal.io.yamlio import pose_to_yaml, read_yaml
from fgcal.kinematics.lie import make_transform
from fgcal.vision.boards import CircleGridSpec, board_spec_from_dict
from fgcal.vision.camera import Camera

#: the target finder this importer reads
FINDER = "ModifiedCircleGridTargetFinder"


def rosi_from_board(board: CircleGridSpec) -> np.ndarray:
    """T_rosi_board: fgcal's board frame of a modified grid in ROS-Industrial's target frame (origin at the origin
    dot, x along its row, y towards row 0, z out of the print): a 180° turn about x and a shift by (rows - 1)
    spacings along y."""
    return make_transform(np.diag([1.0, -1.0, -1.0]), [0.0, (board.rows - 1) * board.spacing, 0.0])


def _guess(cal: dict, key: str, where: str) -> np.ndarray | None:
    """A ``{x, y, z, qx, qy, qz, qw}`` guess of cal_data.yaml as a 4x4 transform (None when absent)."""
    if key not in cal:
        return None
    return ical_pose(cal[key], f"{where}: {key}")


def import_ical_circlegrid(src: str | Path, out: str | Path, force: bool = False) -> Path:
    """Convert ``src`` (cal_data.yaml with a ModifiedCircleGridTargetFinder, images/, poses/) to an fgcal
    dataset at ``out``: eye-in-hand (``static_camera: false``), the source's nominal pinhole intrinsics, the
    robot-reported poses as T_base_tool, the source's mount guesses as ``initial`` (T_tool_cam, and
    T_base_target converted to fgcal's board frame: :func:`rosi_from_board`).

    The source's blob-detector parameters are not imported: fgcal's circle-grid cascade finds the grid in
    every image of the set with its own (docs/targets.md).
    """
    src, out = Path(src), Path(out)
    check_output_folder(out, force, "dataset", DatasetError)
    where = str(src / "cal_data.yaml")
    cal = validate.mapping(read_yaml(src / "cal_data.yaml", DatasetError), where, DatasetError)
    tf, intr, entries = _source(cal, where)
    if tf.get("type") != FINDER:
        raise DatasetError(f"{where}: target_finder.type: expected {FINDER!r}, got {tf.get('type')!r} (a ChArUco "
                           "set: fgcal import ical-charuco)")
    if cal.get("static_camera", False) is not False:
        raise DatasetError(f"{where}: static_camera: this importer reads wrist-camera (eye-in-hand) sets, got "
                           f"{cal.get('static_camera')!r}")
    board = board_spec_from_dict({"type": "circle-grid", "layout": "modified", "rows": tf.get("rows"),
                                  "cols": tf.get("cols"), "spacing": tf.get("spacing")},
                                 f"{where}: target_finder (rows, cols, spacing)", DatasetError)
    images, poses, (w, h) = read_image_pose_pairs(src, entries, where)
    camera = Camera.from_dict({"width": w, "height": h, **{k: intr[k] for k in ("fx", "fy", "cx", "cy") if k in intr}},
                              f"{where}: intrinsics", DatasetError)
    initial = {}
    T_tool_cam = _guess(cal, "camera_mount_to_camera_guess", where)
    T_base_rosi = _guess(cal, "target_mount_to_target_guess", where)
    if T_tool_cam is not None:
        initial["T_tool_cam"] = pose_to_yaml(T_tool_cam)
    if T_base_rosi is not None:
        initial["T_base_target"] = pose_to_yaml(T_base_rosi @ rosi_from_board(board))
    dataset = {
        "name": "ical-circlegrid-10x10", "setup": "eye-in-hand",
        "source": f"imported from {src} (ROS-Industrial industrial_calibration examples, Apache-2.0)",
        # the source gives nominal (uncalibrated) pinhole intrinsics without distortion
        "camera": camera.to_dict(),
        "target": board.to_dict(),
        # the source states no tool-pose accuracy: the hand-eye graph chooses the tool-pose prior by CV
        "noise": {"pixel_sigma": 0.5},
        **({"initial": initial} if initial else {}),
    }
    return write_tool_pose_dataset(out, images, poses, dataset, force)
