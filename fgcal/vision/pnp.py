"""Pose of a whole target per image: PnP on all visible corners at once, then Levenberg–Marquardt.

Initialisation: ``SOLVEPNP_IPPE`` when the points are coplanar (one marker, a ChArUco board),
``SOLVEPNP_SQPNP`` otherwise; then ``cv2.solvePnPRefineLM`` on the full distortion model. Given per-point
noise (``sigma_px``), a weighted Gauss-Newton refinement follows (OpenCV's PnP weights every point alike), so
corners of a noisier refinement (e.g. the subpix fallback of the edge fit) count for what they are worth.
OpenCV's pinhole PnP cannot model a fisheye lens: a fisheye camera's pixels are first undistorted with the
camera's own model (:meth:`~fgcal.vision.camera.Camera.pinhole_from_pixels`), OpenCV solves on those, and the
Gauss-Newton refinement then minimises the error in the image's own pixels.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from fgcal.errors import InputError
from fgcal.kinematics.lie import exp_so3, skew
from fgcal.vision.camera import Camera
from fgcal.vision.targets import MarkerMap

_LM_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-12)


def transform_from_rvec_tvec(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """OpenCV ``rvec, tvec`` (object -> camera) -> (4, 4) ``T_cam_object``."""
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, float).reshape(3, 1))[0]
    T[:3, 3] = np.asarray(tvec, float).ravel()
    return T


def rvec_tvec_from_transform(T_cam_object: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(4, 4) ``T_cam_object`` -> OpenCV ``rvec (3, 1), tvec (3, 1)``."""
    T = np.asarray(T_cam_object, float)
    return cv2.Rodrigues(T[:3, :3])[0], T[:3, 3].reshape(3, 1).copy()


def reprojection_residuals(T_cam_object: np.ndarray, points_object: np.ndarray, points_px: np.ndarray,
                           camera: Camera) -> np.ndarray:
    """(..., 2) projected minus measured pixel coordinates [px] for (..., 3) object points [m]."""
    T = np.asarray(T_cam_object, float)
    p_cam = np.asarray(points_object, float) @ T[:3, :3].T + T[:3, 3]
    return camera.project(p_cam) - np.asarray(points_px, float)


def _is_planar(points: np.ndarray, rel_tol: float = 1e-9) -> bool:
    centred = points - points.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    return bool(s[2] <= rel_tol * max(s[0], 1e-300))


@dataclass
class PnPResult:
    """Pose of a target in one image.

    Attributes:
        T_cam_target: (4, 4) pose [m], or None when no pose could be computed (see ``reason``).
        residuals_px: (M, 2) projected minus measured corners [px] (M used points).
        rms_px: RMS of the residual vectors' lengths [px] (NaN without a pose).
        n_points: number of 2D-3D correspondences used.
        marker_ids: ids of the markers used (marker-map PnP only).
        n_unknown_markers: markers detected that the map does not define (ignored).
        reason: why ``T_cam_target`` is None ("" otherwise).
    """

    T_cam_target: np.ndarray | None
    residuals_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    rms_px: float = float("nan")
    n_points: int = 0
    marker_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    n_unknown_markers: int = 0
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.T_cam_target is not None


def _refine_weighted(obj: np.ndarray, img: np.ndarray, camera: Camera, rvec: np.ndarray, tvec: np.ndarray,
                     sigma_px: np.ndarray, iterations: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton on the pose minimising sum(|projected - measured|² / sigma²) (sigma (M,) [px]) in the image's
    pixels, with the camera model's own Jacobian (rotation perturbed on the left: R <- Exp(δω) R, t <- t + δt)."""
    w = np.repeat(1.0 / sigma_px, 2)
    R = cv2.Rodrigues(np.asarray(rvec, float).reshape(3, 1))[0]
    t = np.asarray(tvec, float).reshape(3)
    for _ in range(iterations):
        p_cam = obj @ R.T + t
        if not np.all(p_cam[:, 2] > 0):
            break
        r = w * (camera.project(p_cam) - img).reshape(-1)
        J_p = camera.project_jacobian(p_cam)                                   # (M, 2, 3)
        J = np.concatenate([J_p @ -skew(p_cam), J_p], axis=-1).reshape(-1, 6)  # d p / d(δω, δt) = [-p̂, I]
        step = np.linalg.lstsq(w[:, None] * J, -r, rcond=None)[0]
        R, t = exp_so3(step[:3]) @ R, t + step[3:]
        if np.linalg.norm(step) < 1e-12:
            break
    return cv2.Rodrigues(R)[0], t.reshape(3, 1)


def opencv_pixels(camera: Camera, points_px: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Pixels and ``(K, dist)`` to hand OpenCV's pinhole functions (solvePnP, ...): the pixels as they are for
    the pinhole models, undistorted pinhole pixels (the camera's own inverse) and no distortion for a fisheye."""
    K, dist = camera.opencv_pinhole()
    img = np.asarray(points_px, float)
    if dist is None:
        img = np.ascontiguousarray(camera.pinhole_from_pixels(img))
    return img, K, dist


def solve_pnp(points_target: np.ndarray, points_px: np.ndarray, camera: Camera,
              T_cam_target_guess: np.ndarray | None = None, sigma_px: np.ndarray | None = None) -> PnPResult:
    """Pose of a rigid point set from (M, 3) target points [m] and (M, 2) pixels [px].

    Needs M >= 4 (M == 3 is ambiguous). With ``T_cam_target_guess`` the initial PnP is skipped.
    ``sigma_px`` (M,): per-point noise [px]; when the points differ in it, each is weighted by 1/sigma² in a
    final refinement (None or all equal: OpenCV's unweighted fit only).
    """
    obj = np.ascontiguousarray(np.asarray(points_target, float).reshape(-1, 3))
    img = np.ascontiguousarray(np.asarray(points_px, float).reshape(-1, 2))
    if len(obj) != len(img):
        raise InputError(f"solve_pnp: {len(obj)} target points but {len(img)} pixels")
    sig = None if sigma_px is None else np.asarray(sigma_px, float).reshape(-1)
    if sig is not None and (len(sig) != len(obj) or not np.all(np.isfinite(sig) & (sig > 0))):
        raise InputError(f"solve_pnp: sigma_px needs {len(obj)} finite values > 0 [px], got "
                         f"{np.array2string(sig, precision=3, threshold=6)}")
    if len(obj) < 4:
        return PnPResult(None, n_points=len(obj), reason=f"need at least 4 points, got {len(obj)}")
    img_cv, K, dist = opencv_pixels(camera, img)
    if T_cam_target_guess is not None:
        rvec, tvec = rvec_tvec_from_transform(T_cam_target_guess)
    else:
        flag = cv2.SOLVEPNP_IPPE if _is_planar(obj) else cv2.SOLVEPNP_SQPNP
        ok, rvec, tvec = cv2.solvePnP(obj, img_cv, K, dist, flags=flag)
        if not ok:
            return PnPResult(None, n_points=len(obj), reason="cv2.solvePnP failed")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img_cv, K, dist, rvec, tvec, criteria=_LM_CRITERIA)
    if sig is not None and np.ptp(sig) > 1e-12 * sig.max():
        rvec, tvec = _refine_weighted(obj, img, camera, rvec, tvec, sig)
    elif dist is None:               # OpenCV fitted undistorted pixels: finish in the image's own pixels
        rvec, tvec = _refine_weighted(obj, img, camera, rvec, tvec, np.ones(len(obj)))
    T = transform_from_rvec_tvec(rvec, tvec)
    res = reprojection_residuals(T, obj, img, camera)
    if not np.all(np.isfinite(res)):
        return PnPResult(None, n_points=len(obj), reason="pose puts points behind the camera")
    rms = float(np.sqrt(np.mean(np.sum(res**2, axis=-1))))
    return PnPResult(T, res, rms, len(obj))


def pnp_marker_map(ids: np.ndarray, corners_px: np.ndarray, marker_map: MarkerMap, camera: Camera,
                   T_cam_target_guess: np.ndarray | None = None, outlier_px: float = 4.0,
                   sigma_px: np.ndarray | None = None) -> PnPResult:
    """T_cam_target from all detected markers of one image at once.

    Corners whose residual exceeds ``max(outlier_px, 5 · median)`` [px] after a first solve are left out and
    the pose is solved again (twice at most), so one displaced corner does not spoil the pose.

    Args:
        ids: (N,) detected marker ids; corners_px: (N, P, 2) their corners [px] (P points per feature:
            4 per marker, 1 per saddle corner).
        marker_map: the target; detections of ids it does not define are ignored and counted.
        sigma_px: (N, P) per-corner noise [px] (e.g. ``ImageCorners.sigma_px``): the pose is then weighted
            by it (:func:`solve_pnp`); outliers are still judged in pixels.
    Returns:
        :class:`PnPResult` with ``residuals_px`` of shape (4 * n_markers, 2), marker by marker (outliers
        included); ``n_points`` counts the corners used.
    """
    ids = np.asarray(ids, np.int64).ravel()
    corners_px = np.asarray(corners_px, float).reshape(-1, marker_map.points_per_feature, 2)
    known = np.isin(ids, np.array(marker_map.ids, np.int64))
    n_unknown = int(np.count_nonzero(~known))
    if not np.any(known):
        return PnPResult(None, n_unknown_markers=n_unknown,
                         reason=f"no marker of the map visible ({n_unknown} unknown markers)")
    used = ids[known]
    obj = marker_map.corners_target([int(i) for i in used]).reshape(-1, 3)
    img = corners_px[known].reshape(-1, 2)
    sig = None if sigma_px is None else \
        np.broadcast_to(np.asarray(sigma_px, float).reshape(len(ids), -1), corners_px.shape[:2])[known].reshape(-1)
    res = solve_pnp(obj, img, camera, T_cam_target_guess, sig)
    if res.ok and len(obj) >= 8 and np.linalg.norm(res.residuals_px, axis=1).max() > outlier_px:
        # gross corner errors can pull the first solve into a wrong pose: let RANSAC find the inliers
        img_cv, K, dist = opencv_pixels(camera, img)
        ok, rvec, tvec, inl = cv2.solvePnPRansac(obj, img_cv, K, dist, iterationsCount=200,
                                                 reprojectionError=outlier_px, confidence=0.999,
                                                 flags=cv2.SOLVEPNP_SQPNP)
        if ok and inl is not None and len(inl) >= 6:
            inl = np.asarray(inl).ravel()
            cand = solve_pnp(obj[inl], img[inl], camera, transform_from_rvec_tvec(rvec, tvec),
                             None if sig is None else sig[inl])
            if cand.ok:
                cand_all = reprojection_residuals(cand.T_cam_target, obj, img, camera)
                n_old = int(np.sum(np.linalg.norm(res.residuals_px, axis=1) <= outlier_px))
                if int(np.sum(np.linalg.norm(cand_all, axis=1) <= outlier_px)) > n_old:
                    res = PnPResult(cand.T_cam_target, cand_all, cand.rms_px, cand.n_points)
    for _ in range(2):
        if not res.ok:
            break
        err = np.linalg.norm(res.residuals_px, axis=1)
        inlier = err <= max(outlier_px, 5 * float(np.median(err)))
        if inlier.all() or inlier.sum() < 6:
            break
        again = solve_pnp(obj[inlier], img[inlier], camera, res.T_cam_target,
                          None if sig is None else sig[inlier])
        if not again.ok:
            break
        all_res = reprojection_residuals(again.T_cam_target, obj, img, camera)
        res = PnPResult(again.T_cam_target, all_res, again.rms_px, again.n_points)
    res.marker_ids = used
    res.n_unknown_markers = n_unknown
    return res
