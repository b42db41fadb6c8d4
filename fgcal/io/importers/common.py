"""Helpers shared by the importers: configuration ids from joint readings, ROS-Industrial pose mappings."""

from __future__ import annotations

from typing import Any

import numpy as np

from fgcal import validate
from fgcal.errors import DatasetError
from fgcal.kinematics.lie import make_transform, matrix_from_quat_wxyz

#: the keys of a ROS-Industrial (industrial_calibration) pose mapping: position [m], quaternion (any key order)
ICAL_POSE_KEYS = ("x", "y", "z", "qw", "qx", "qy", "qz")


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
