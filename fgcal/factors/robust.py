"""Per-corner robust losses applied inside a factor (so one bad corner does not down-weight its image).

A whitened 2-D corner residual r (‖r‖ = a) is replaced by ``e = s(a) r`` with ``s(a) = sqrt(2 ρ(a)) / a``,
so that ``½‖e‖² = ρ(a)``: the optimiser sees the exact robust cost. The Jacobian handed to the optimiser is
the iteratively-reweighted one, ``de/dr ≈ s(a) I`` (what GTSAM's own robust noise models do): the exact
derivative ``s I + (s'(a) / a) r rᵀ`` (``exact=True``) has negative curvature on outliers and made LM crawl
(22 instead of 4 iterations on a 70-image solve); the reweighted form converges to the same minimum.
"""

from __future__ import annotations

import numpy as np

from fgcal.errors import InputError

LOSSES = ("none", "huber", "cauchy")


def robust_scale(a: np.ndarray, loss: str, k: float) -> tuple[np.ndarray, np.ndarray]:
    """(s(a), s'(a)) for residual norms ``a`` (k,) and threshold ``k`` [whitened units]."""
    a = np.asarray(a, dtype=float)
    if loss == "none":
        return np.ones_like(a), np.zeros_like(a)
    if loss == "huber":
        big = a > k
        ab = np.where(big, a, 2 * k)
        root = np.sqrt(2 * k * ab - k * k)
        s = np.where(big, root / ab, 1.0)
        ds = np.where(big, (k * k - k * ab) / (ab * ab * root), 0.0)
        return s, ds
    if loss == "cauchy":
        small = a < 1e-4 * k
        ab = np.where(small, 1.0, a)
        g = k * k * np.log1p(ab * ab / (k * k))
        root = np.sqrt(g)
        s = np.where(small, 1 - a * a / (4 * k * k), root / ab)
        dg = 2 * ab / (1 + ab * ab / (k * k))
        ds = np.where(small, -a / (2 * k * k), dg / (2 * root * ab) - root / (ab * ab))
        return s, ds
    raise InputError(f"robust loss must be one of {LOSSES}, got {loss!r}")


def apply_robust(r: np.ndarray, loss: str, k: float, exact: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """(K, 2) whitened corner residuals -> robust residuals (K, 2) and their Jacobians de/dr (K, 2, 2).

    ``exact=False`` (default) returns the reweighted Jacobian ``s(a) I``; ``exact=True`` the true derivative.
    """
    if loss == "none":
        return r, None
    a = np.linalg.norm(r, axis=1)
    s, ds = robust_scale(a, loss, k)
    J = s[:, None, None] * np.eye(2)
    if exact:
        safe = np.where(a > 0, a, 1.0)
        J = J + (ds / safe)[:, None, None] * (r[:, :, None] * r[:, None, :])
    return r * s[:, None], J


def whitened_reprojection(p_cam: np.ndarray, uv: np.ndarray, intrinsics: np.ndarray, sigma_px: np.ndarray | float,
                          loss: str = "none", loss_k: float = 3.0, jacobians: bool = False,
                          camera_model: str = "pinhole-radtan"):
    """The shared tail of every reprojection factor: project camera-frame points (K, 3) with a
    ``camera_model`` camera (:mod:`fgcal.factors.projection`), whiten by ``sigma_px`` (scalar or (K,)),
    apply the per-corner robust loss.

    Returns ``(e (2K,), D, D_intr)``: with ``jacobians`` the (K, 2, 3) Jacobian of e w.r.t. the point and
    the (K, 2, 4 + n) one w.r.t. the intrinsics (robust-reweighted), else ``(e, None, None)``. A point behind
    the camera (z ≤ 1e-9) gets the constant residual 1e3 and zero Jacobians.
    """
    from fgcal.factors.projection import project

    behind = p_cam[:, 2] <= 1e-9
    p_safe = np.where(behind[:, None], np.array([0.0, 0.0, 1.0]), p_cam)
    sig = np.broadcast_to(np.asarray(sigma_px, float), (len(p_cam),))
    out = project(p_safe, intrinsics, jacobians=jacobians, model=camera_model)
    pred = out[0] if jacobians else out
    r = (pred - uv) / sig[:, None]
    r[behind] = 1e3
    e, e_D_r = apply_robust(r, loss, loss_k)
    if not jacobians:
        return e.reshape(-1), None, None
    W = (1.0 / sig)[:, None, None]
    D, Di = out[1] * W, out[2] * W
    if e_D_r is not None:
        D, Di = e_D_r @ D, e_D_r @ Di
    D[behind] = 0.0
    Di[behind] = 0.0
    return e.reshape(-1), D, Di
