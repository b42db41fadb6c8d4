"""Reprojection with robot-reported tool poses (no joints), for either camera setup.

Used for hand-eye-only datasets (samples.csv with x, y, z, qw, qx, qy, qz): each image's T_base_tool is a
Pose3 variable tied to the robot's report by a prior, so the reported poses' errors are estimated too. The
chain is the :class:`fgcal.kinematics.setup.Setup`'s::

    eye-to-hand:  p_cam = inv(T_base_cam) · T_base_tool · T_tool_target · p
    eye-in-hand:  p_cam = inv(T_tool_cam) · inv(T_base_tool) · T_base_target · p

with the *base side* (T_base_cam / T_base_target) and the *tool side* (T_tool_target / T_tool_cam) as the
two unknown fixed transforms. All three poses use GTSAM's right perturbation ``T · Exp(δ)``; Jacobians are
exact and tested against central differences.
"""

from __future__ import annotations

import numpy as np

from fgcal.factors.robust import whitened_reprojection
from fgcal.kinematics.lie import skew
from fgcal.kinematics.setup import EYE_TO_HAND, Setup


def _A(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """d(R·Exp(δ)·p)/dδ = R · [-p̂, I] for points p (K, 3) -> (K, 3, 6)."""
    out = np.empty((len(p), 3, 6))
    out[:, :, :3] = -R @ skew(p)
    out[:, :, 3:] = R
    return out


def _inv_d(p: np.ndarray) -> np.ndarray:
    """d(Exp(δ)⁻¹·p)/dδ = [p̂, -I] for points p (K, 3) -> (K, 3, 6) (the point seen from a perturbed frame)."""
    out = np.empty((len(p), 3, 6))
    out[:, :, :3] = skew(p)
    out[:, :, 3:] = -np.eye(3)
    return out


def tool_pose_points(T_base_side: np.ndarray, T_base_tool: np.ndarray, T_tool_side: np.ndarray,
                     points_target: np.ndarray, setup: Setup = EYE_TO_HAND, jacobians: bool = False):
    """Camera-frame points (K, 3) of target points (K, 3) [m]; with ``jacobians`` also d p_cam / dδ (K, 3, 6)
    for ``base_side``, ``tool`` and ``tool_side``."""
    R_e, t_e = T_base_tool[:3, :3], T_base_tool[:3, 3]
    R_b, t_b = T_base_side[:3, :3], T_base_side[:3, 3]
    R_s, t_s = T_tool_side[:3, :3], T_tool_side[:3, 3]
    if setup.camera_on_tool:
        p_base = points_target @ R_b.T + t_b
        p_tool = (p_base - t_e) @ R_e
        p_cam = (p_tool - t_s) @ R_s
        if not jacobians:
            return p_cam, None
        RsT = R_s.T
        return p_cam, {"tool_side": _inv_d(p_cam), "tool": RsT @ _inv_d(p_tool),
                       "base_side": RsT @ R_e.T @ _A(R_b, points_target)}
    p_tool = points_target @ R_s.T + t_s
    p_base = p_tool @ R_e.T + t_e
    p_cam = (p_base - t_b) @ R_b
    if not jacobians:
        return p_cam, None
    RbT = R_b.T
    return p_cam, {"base_side": _inv_d(p_cam), "tool": RbT @ _A(R_e, p_tool),
                   "tool_side": RbT @ R_e @ _A(R_s, points_target)}


def tool_pose_residual(T_base_side: np.ndarray, T_base_tool: np.ndarray, T_tool_side: np.ndarray,
                       points_target: np.ndarray, uv: np.ndarray, intrinsics: np.ndarray, sigma_px: float,
                       loss: str = "none", loss_k: float = 3.0, jacobians: bool = False,
                       setup: Setup = EYE_TO_HAND, camera_model: str = "pinhole-radtan",
                       point_offsets: np.ndarray | None = None):
    """Whitened residuals (2K,) of K target points [m] seen at ``uv`` (K, 2) [px] by a ``camera_model`` camera.

    With ``jacobians``: (2K, 6) blocks ``base_side``, ``tool`` and ``tool_side`` (right perturbations) and
    ``intrinsics`` (2K, 4 + n), and with ``point_offsets`` (K, 3) [m] ``point_offset`` (2K, 1): the residuals'
    derivative when every point moves by ``s · point_offsets`` (the marker-corner scale s of a ChArUco
    ``features: both`` board: the caller passes the points at the current s); else None.
    """
    p_cam, dp = tool_pose_points(T_base_side, T_base_tool, T_tool_side, points_target, setup, jacobians)
    e, D, Di = whitened_reprojection(p_cam, uv, intrinsics, sigma_px, loss, loss_k, jacobians, camera_model)
    if not jacobians:
        return e, None
    K = len(uv)
    jac = {k: (D @ v).reshape(2 * K, 6) for k, v in dp.items()}
    jac["intrinsics"] = Di.reshape(2 * K, -1)
    if point_offsets is not None:
        R_b, R_e, R_s = T_base_side[:3, :3], T_base_tool[:3, :3], T_tool_side[:3, :3]
        R = R_s.T @ R_e.T @ R_b if setup.camera_on_tool else R_b.T @ R_e @ R_s       # d p_cam / d p_target
        jac["point_offset"] = (D @ (point_offsets @ R.T)[:, :, None]).reshape(2 * K, 1)
    return e, jac
