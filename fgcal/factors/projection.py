"""Projection with analytic Jacobians for the factors, vectorised over points (the math:
:func:`fgcal.vision.camera.project_points`, one implementation for every lens model).

Intrinsics vector: ``[fx, fy, cx, cy, *coefficients]`` ([px] for the first four) in the order of
:func:`intrinsics_names`: ``pinhole-radtan`` (9,) ``[fx, fy, cx, cy, k1, k2, p1, p2, k3]`` (:data:`INTRINSICS_NAMES`),
``rational`` (12,) with ``k4, k5, k6`` after k3, ``fisheye`` (8,) ``[fx, fy, cx, cy, k1, k2, k3, k4]``. Unlike
gtsam's Cal3DS2 this includes k3 and has no skew.
"""

from __future__ import annotations

import numpy as np

from fgcal.vision.camera import LENS_MODELS, RADTAN, Camera, project_points

INTRINSICS_NAMES = LENS_MODELS[RADTAN].intrinsics_names


def intrinsics_names(model: str = RADTAN) -> tuple[str, ...]:
    """Names of the intrinsics vector of a lens model (``fx, fy, cx, cy`` and its coefficients)."""
    return LENS_MODELS[model].intrinsics_names


def intrinsics_vector(camera: Camera) -> np.ndarray:
    """(4 + n,) intrinsics vector of a :class:`Camera` (:attr:`Camera.intrinsics`)."""
    return camera.intrinsics


def camera_from_intrinsics(intr: np.ndarray, width: int, height: int, model: str = RADTAN) -> Camera:
    """Inverse of :func:`intrinsics_vector`."""
    return Camera.from_intrinsics(intr, width, height, model)


def project(points_cam: np.ndarray, intr: np.ndarray, jacobians: bool = False, model: str = RADTAN):
    """Project (k, 3) camera-frame points [m] to (k, 2) pixels [px] with a ``model`` camera.

    With ``jacobians=True`` also returns ``uv_D_point`` (k, 2, 3) and ``uv_D_intr`` (k, 2, 4 + n).
    Points must have z > 0 (the caller filters them).
    """
    return project_points(points_cam, intr, model, jacobians)
