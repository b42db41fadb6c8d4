"""The perspective bias of circle centres: the centre of an imaged circle is not the image of its centre.

A circle seen at an angle projects to an ellipse whose centre lies off the projection of the circle's centre
(towards the far side of the circle). A blob detector measures the ellipse centre (the centroid of the
dark region), the solvers model the projected centre. :func:`ellipse_centres_px` computes where the ellipse
centre lies for a given board pose (the circle's image conic, exact for the pinhole part; the lens
distortion is applied to the ellipse centre, which holds to first order over a circle), and
:func:`correct_circle_centres` removes the offset from measured centres by iterating pose -> offset ->
corrected centres -> pose (docs/targets.md "Circle grids", with the size of the effect on renders).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgcal.errors import InputError
from fgcal.vision.camera import Camera

_UNIT_CIRCLE = np.diag([1.0, 1.0, -1.0])


def ellipse_centres_px(T_cam_board: np.ndarray, centres_board: np.ndarray, radii_m: np.ndarray,
                       camera: Camera) -> np.ndarray:
    """(n, 2) pixels of the centres of the imaged circles [px] (where an unbiased blob detector finds them).

    Args:
        T_cam_board: (4, 4) board pose; centres_board: (n, 3) circle centres in the board plane z = 0 [m];
        radii_m: (n,) circle radii [m]; camera: the intrinsics.
    """
    T = np.asarray(T_cam_board, float)
    c = np.asarray(centres_board, float).reshape(-1, 3)
    r = np.broadcast_to(np.asarray(radii_m, float), (len(c),))
    R, t = T[:3, :3], T[:3, 3]
    centre_cam = c @ R.T + t
    # points of circle k: centre + r (a u + b v) with a² + b² = 1, i.e. the unit circle mapped by
    # H_k = [r u, r v, centre] onto normalised image coordinates; its image conic is H^-T diag(1,1,-1) H^-1
    H = np.empty((len(c), 3, 3))
    H[:, :, 0] = r[:, None] * R[:, 0]
    H[:, :, 1] = r[:, None] * R[:, 1]
    H[:, :, 2] = centre_cam
    Hinv = np.linalg.inv(H)
    Q = np.transpose(Hinv, (0, 2, 1)) @ _UNIT_CIRCLE @ Hinv
    # conic centre: the point where the gradient of x^T Q x vanishes in x and y
    xy = -np.linalg.solve(Q[:, :2, :2], Q[:, :2, 2:3])[..., 0]
    return camera.project(np.column_stack([xy, np.ones(len(c))]))


def centre_offsets_px(T_cam_board: np.ndarray, centres_board: np.ndarray, radii_m: np.ndarray,
                      camera: Camera) -> np.ndarray:
    """(n, 2) ellipse centre minus projected circle centre [px]: the bias of a blob detector's centres."""
    T = np.asarray(T_cam_board, float)
    c = np.asarray(centres_board, float).reshape(-1, 3)
    return ellipse_centres_px(T, c, radii_m, camera) - camera.project(c @ T[:3, :3].T + T[:3, 3])


@dataclass(frozen=True)
class CircleCorrection:
    """Result of :func:`correct_circle_centres`.

    Attributes:
        centres_px: (n, 2) corrected centres [px] (the measured ones when no pose could be found).
        offsets_px: (n, 2) the removed bias (ellipse centre - projected centre) [px]; zeros without a pose.
        T_cam_board: (4, 4) the last pose, or None (fewer than 4 points, PnP failed).
        reason: why no correction was made ("" when it was).
    """

    centres_px: np.ndarray
    offsets_px: np.ndarray
    T_cam_board: np.ndarray | None
    reason: str = ""


def correct_circle_centres(measured_px: np.ndarray, centres_board: np.ndarray, radii_m: np.ndarray,
                           camera: Camera, iterations: int = 3) -> CircleCorrection:
    """Measured ellipse centres (n, 2) [px] -> estimates of the projected circle centres.

    Each iteration solves the board pose from the current estimates (``solve_pnp``), computes every
    circle's offset at that pose (:func:`centre_offsets_px`) and subtracts it from the *measured* centres.
    The offset changes slowly with the pose, so 2-3 iterations converge (measured in docs/targets.md).
    """
    from fgcal.vision.pnp import solve_pnp

    px = np.asarray(measured_px, float).reshape(-1, 2)
    c = np.asarray(centres_board, float).reshape(-1, 3)
    if len(px) != len(c):
        raise InputError(f"correct_circle_centres: {len(px)} centres for {len(c)} board points")
    if int(iterations) < 1:
        raise InputError(f"correct_circle_centres: iterations must be >= 1, got {iterations}")
    estimate, offsets, T = px, np.zeros_like(px), None
    for _ in range(int(iterations)):
        res = solve_pnp(c, estimate, camera, T)
        if res.T_cam_target is None:
            return CircleCorrection(px, np.zeros_like(px), None, f"no board pose: {res.reason}")
        T = res.T_cam_target
        offsets = centre_offsets_px(T, c, radii_m, camera)
        estimate = px - offsets
    return CircleCorrection(estimate, offsets, T)
