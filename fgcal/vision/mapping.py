"""Building blocks of marker-map estimation (the estimation itself: :mod:`fgcal.solvers.camera.marker_map`).

Single-marker poses by IPPE (the lower-error solution of the two) and the error of an estimated map against a
true one.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fgcal.errors import InputError
from fgcal.kinematics.lie import inv_se3, kabsch, log_so3
from fgcal.vision.camera import Camera
from fgcal.vision.pnp import opencv_pixels, transform_from_rvec_tvec
from fgcal.vision.targets import MarkerMap, marker_corners_local


def single_marker_poses(corners_px: np.ndarray, marker_length: float, camera: Camera
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IPPE_SQUARE pose of each marker, choosing the lower-error of the two solutions.

    Args:
        corners_px: (N, 4, 2) corners [px] in OpenCV order.
    Returns:
        T_cam_marker (N, 4, 4) [m], rms_px (N,) of the chosen solution, ambiguity (N,) = chosen / other
        reprojection error (near 1: the two solutions are equally good, the pose is ambiguous).
    """
    corners_px = np.asarray(corners_px, float).reshape(-1, 4, 2)
    local = marker_corners_local(marker_length)
    corners_cv, K, dist = opencv_pixels(camera, corners_px)     # a fisheye's undistorted pixels
    n = len(corners_px)
    T = np.tile(np.eye(4), (n, 1, 1))
    err = np.full(n, np.inf)
    amb = np.ones(n)
    for k in range(n):  # one C call per marker (not per corner)
        _, rvecs, tvecs, errs = cv2.solvePnPGeneric(local, corners_cv[k], K, dist,
                                                    flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if not rvecs:
            continue
        e = np.asarray(errs, float).ravel()
        best = int(np.argmin(e))
        T[k] = transform_from_rvec_tvec(rvecs[best], tvecs[best])
        err[k] = e[best]
        if len(e) > 1:
            amb[k] = e[best] / max(float(np.max(e)), 1e-12)
    return T, err, amb


@dataclass
class MarkerMapError:
    """Per-marker error of an estimated map against the truth.

    Attributes:
        ids: (n,) markers in both maps; position_error_m: (n,) centre distance [m];
        angle_error_rad: (n,) rotation angle of the relative rotation [rad].
    """

    ids: np.ndarray
    position_error_m: np.ndarray
    angle_error_rad: np.ndarray

    @property
    def max_position_m(self) -> float:
        return float(np.max(self.position_error_m)) if len(self.ids) else 0.0

    @property
    def max_angle_rad(self) -> float:
        return float(np.max(self.angle_error_rad)) if len(self.ids) else 0.0


def marker_map_error(estimated: MarkerMap, truth: MarkerMap, align: str = "reference") -> MarkerMapError:
    """Compare two maps after aligning their frames.

    Args:
        align: ``"reference"``: both maps expressed in the estimated map's reference marker frame;
            ``"corners"``: the rigid transform best fitting all common corners (Kabsch), which spreads the
            reference marker's own error over the map.
    """
    common = sorted(set(estimated.ids) & set(truth.ids))
    if not common:
        raise InputError("marker_map_error: the maps share no marker")
    T_e = np.stack([estimated.T_target_marker[i] for i in common])
    T_t = np.stack([truth.T_target_marker[i] for i in common])
    if align == "reference":
        ref = estimated.reference_marker
        if ref not in truth.T_target_marker or ref not in estimated.T_target_marker:
            raise InputError(f"marker_map_error: reference marker {ref} missing from one map")
        T_e = inv_se3(estimated.T_target_marker[ref]) @ T_e
        T_t = inv_se3(truth.T_target_marker[ref]) @ T_t
    elif align == "corners":
        P = estimated.corners_target(common).reshape(-1, 3)
        Q = truth.corners_target(common).reshape(-1, 3)
        T_e = kabsch(Q, P) @ T_e    # maps estimated into truth
    else:
        raise InputError(f"align must be 'reference' or 'corners', got {align!r}")
    dpos = np.linalg.norm(T_e[:, :3, 3] - T_t[:, :3, 3], axis=-1)
    dang = np.linalg.norm(log_so3(np.swapaxes(T_t[:, :3, :3], -1, -2) @ T_e[:, :3, :3]), axis=-1)
    return MarkerMapError(np.array(common), dpos, dang)
