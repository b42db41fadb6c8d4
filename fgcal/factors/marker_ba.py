"""Bundle adjustment of a marker map: one image's corners, ``p_cam = T_cam_target · T_target_marker · c``.

Both poses use GTSAM's right perturbation; one factor per image (all its corners), exact Jacobians,
whitened by ``sigma_px`` inside the factor (unit noise model) and a per-corner robust loss.
"""

from __future__ import annotations

import numpy as np

from fgcal.factors.robust import whitened_reprojection
from fgcal.kinematics.lie import skew


def marker_ba_residual(T_cam_target: np.ndarray, T_target_marker: np.ndarray, corners_local: np.ndarray,
                       corners_px: np.ndarray, intrinsics: np.ndarray, sigma_px: float, loss: str = "none",
                       loss_k: float = 3.0, jacobians: bool = False, camera_model: str = "pinhole-radtan"):
    """Residuals (8k,) of k markers (T_target_marker (k, 4, 4), corners_px (k, 4, 2)) seen in one image by a
    ``camera_model`` camera with ``intrinsics`` (:mod:`fgcal.factors.projection`).

    Jacobians: ``image`` (8k, 6) w.r.t. T_cam_target and ``markers`` (k, 8k, 6) w.r.t. each marker pose.
    """
    k = len(T_target_marker)
    c = np.tile(corners_local, (k, 1))                                           # (4k, 3)
    Rm = np.repeat(T_target_marker[:, :3, :3], 4, axis=0)
    p_t = (Rm @ c[:, :, None])[..., 0] + np.repeat(T_target_marker[:, :3, 3], 4, axis=0)
    R, t = T_cam_target[:3, :3], T_cam_target[:3, 3]
    p_c = p_t @ R.T + t
    e, D, _ = whitened_reprojection(p_c, corners_px.reshape(-1, 2), intrinsics, sigma_px, loss, loss_k, jacobians,
                                    camera_model)
    if not jacobians:
        return e, None
    A_img = np.concatenate([-R @ skew(p_t), np.broadcast_to(R, (4 * k, 3, 3))], axis=-1)       # (4k, 3, 6)
    A_mk = (R @ Rm) @ np.concatenate([-skew(c), np.broadcast_to(np.eye(3), (4 * k, 3, 3))], axis=-1)
    J_img = (D @ A_img).reshape(8 * k, 6)
    full = (D @ A_mk).reshape(k, 4, 2, 6)
    J_mk = np.zeros((k, k, 4, 2, 6))
    J_mk[np.arange(k), np.arange(k)] = full
    return e, {"image": J_img, "markers": J_mk.reshape(k, 8 * k, 6)}
