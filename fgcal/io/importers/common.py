"""Helpers shared by the importers: configuration ids from joint readings, ROS-Industrial pose mappings, the
dataset's robot (a given file, or a bundled one written inline)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from fgcal import validate
from fgcal.errors import DatasetError
from fgcal.io.bundled import bundled_config
from fgcal.io.robot_file import load_robot, robot_to_mapping
from fgcal.kinematics.lie import make_transform, matrix_from_quat_wxyz
from fgcal.kinematics.robot import Robot

#: the keys of a ROS-Industrial (industrial_calibration) pose mapping: position [m], quaternion (any key order)
ICAL_POSE_KEYS = ("x", "y", "z", "qw", "qx", "qy", "qz")


def dataset_robot(robot_path: str | Path | None, bundled: tuple[str, str], out: Path) -> tuple[Robot, str | dict]:
    """The robot of an imported dataset and its ``robot:`` value in dataset.yaml: ``robot_path`` relative to the
    dataset folder ``out``; without it, the bundled file ``bundled`` (:func:`fgcal.io.bundled.bundled_config`)
    written inline, so the dataset needs nothing outside its folder and never points into an installed package."""
    if robot_path is None:
        robot = load_robot(bundled_config(*bundled))
        return robot, robot_to_mapping(robot)
    robot_path = Path(robot_path)
    if not robot_path.is_file():
        raise DatasetError(f"{robot_path}: robot file not found")
    return load_robot(robot_path), os.path.relpath(robot_path.resolve(), out.absolute().resolve())


def pose_ids(Q: np.ndarray, tol: float) -> np.ndarray:
    """Configuration ids: rows whose joints round to the same multiple of ``tol`` [rad] share one (first-seen order)."""
    key = np.round(Q / tol).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[inv.ravel()]


def ical_pose(value: Any, where: str) -> np.ndarray:
    """A ROS-Industrial pose mapping ``{x, y, z [m], qw, qx, qy, qz}`` -> (4, 4) transform; ``where`` names the
    file and entry in the one-line :class:`DatasetError` (missing key, non-finite number, quaternion norm)."""
    d = validate.mapping(value, where, DatasetError, known=ICAL_POSE_KEYS)
    missing = [k for k in ICAL_POSE_KEYS if k not in d]
    if missing:
        raise DatasetError(f"{where}: missing key(s) {missing}; expected x, y, z [m] and qx, qy, qz, qw")
    q = validate.unit_quaternion([d[k] for k in ("qw", "qx", "qy", "qz")], f"{where}: qw, qx, qy, qz", DatasetError)
    xyz = [validate.number(d[k], f"{where}: {k}", DatasetError, unit="m") for k in ("x", "y", "z")]
    return make_transform(matrix_from_quat_wxyz(q), xyz)
