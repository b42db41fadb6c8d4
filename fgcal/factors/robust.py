"""Per-corner robust losses applied inside a factor (so one bad corner does not down-weight its image).

A whitened residual r (a 2-D corner, or a d-vector: a tracker measurement; ‖r‖ = a) is replaced by
``e = s(a) r`` with ``s(a) = sqrt(2 ρ(a)) / a``, so that ``½‖e‖² = ρ(a)``: the optimiser sees the exact robust
cost. The Jacobian ``de/dr`` handed to the optimiser (:func:`apply_robust`) is

    ``M = √w (I − r̂ r̂ᵀ) + c r̂ r̂ᵀ``,  ``w(a) = ρ'(a) / a`` (the IRLS weight),  ``c(a) = w / s``,

so that ``Mᵀ e = w r``: ``J_eᵀ e = (ρ'(a)/a) Jᵀ r`` is the **exact gradient** of ρ, and LM's fixed point is
a stationary point of the cost it reports. The Gauss–Newton curvature ``Mᵀ M`` is the IRLS weight ``w`` across
r (the exact Hessian there) and ``c² ≤ w`` along it (Huber: ``c = k / sqrt(2 k a − k²)``, between the exact
ρ'' = 0 and w; Cauchy likewise, positive where ρ'' < 0): positive definite, no negative-curvature crawl.
Inliers (a ≤ k for Huber) get ``M = I``.

From a far start, where most residuals are outliers, that curvature (``c² ≈ w/2`` along r) makes Gauss–Newton
overshoot and LM crawl (a tracker solve 16 mm off: 183 iterations instead of 6). So from a far start the solvers
converge in two phases: first with the former reweighted Jacobian ``s(a) I`` (:func:`reweighted_jacobian`: its
step is the IRLS step, fast from anywhere, but its fixed point is not the minimum) to a loose tolerance
(:data:`REWEIGHTED_TOLERANCE`), then, from there, with ``M`` to the minimum of the same cost
(:func:`fgcal.solvers.core.lm.levenberg_marquardt`, the tracker's ``fit_frames`` and ``fit_tracker``: when
more than :data:`FAR_START_OUTLIER_SHARE` of the robust residuals are outliers at the start, counted by
:func:`robust_census`; the control flow written once, :func:`robust_phases`). Every other linearisation
(covariances, one-step folds, noise estimates) uses ``M``. The Huber ρ is convex, so its minimum does not depend on
the path; Cauchy's is not.

History (docs/speed.md section 17): until 2026-12-25 the Jacobian was ``s(a) I``. Its model gradient
``s² Jᵀ r = (2ρ/a²) Jᵀ r`` is not ρ's (Huber outliers: ~2x too much weight), so LM "converged" where the
reported cost still had a gradient (real ChArUco hand-eye split 0: a Gauss–Newton step on the true gradient
predicted a cost decrease of 10.7 of 1462.7; the cost's minimum is 1442.34, now reached in 13 LM iterations
instead of the 16 to 1462.73) — the "slow Huber tail". The exact derivative
``s I + (s'(a)/a) r rᵀ`` (``exact=True``) has negative curvature on outliers and made LM crawl (22 instead of 4
iterations on a 70-image solve).
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from fgcal.errors import InputError
from fgcal.validate import Spelling, parse_member


class Loss(Spelling):
    """A per-residual robust loss ρ (module docstring): none (least squares), Huber or Cauchy with threshold k."""

    NONE = "none"
    HUBER = "huber"
    CAUCHY = "cauchy"


#: the spellings of :class:`Loss` (the options' ``loss`` and ``final_loss``)
LOSSES = tuple(m.value for m in Loss)
_LOSS_OF = {m.value: m for m in Loss}


def parse_loss(loss: str | Loss, where: str = "robust loss") -> Loss:
    """The :class:`Loss` of a spelling (a Loss is returned as it is); anything else is an :class:`InputError`
    naming ``where`` and :data:`LOSSES`."""
    if type(loss) is Loss:
        return loss
    member = _LOSS_OF.get(loss) if isinstance(loss, str) else None     # the hot path: one dict lookup
    return member if member is not None else parse_member(loss, Loss, where, InputError)

#: the first (reweighted-Jacobian) phase of a robust solve stops at this relative cost decrease: its fast part is
#: over by then, and its slow tail leads to its own fixed point, not to the minimum (module docstring)
REWEIGHTED_TOLERANCE = 1e-2

#: a robust solve starts with the reweighted phase only when more than this share of its robust residuals are
#: outliers at the start (a far start); nearer (a staged or warm start) the gradient-exact Jacobian from the start
#: converges faster (real ChArUco hand-eye splits 0 / 1: 12 / 12 LM iterations against 13 / 14 with both phases)
FAR_START_OUTLIER_SHARE = 0.5


@dataclass
class RobustCensus:
    """What :func:`apply_robust` saw within a :func:`robust_census` block: residuals with a robust loss, of them
    outliers (a > k), and whether the reweighted and gradient-exact Jacobians differed anywhere."""

    reweighted: bool = False
    n: int = 0
    n_outliers: int = 0
    differs: bool = False

    @property
    def outlier_share(self) -> float:
        return self.n_outliers / self.n if self.n else 0.0


_CENSUS: contextvars.ContextVar[RobustCensus | None] = contextvars.ContextVar("fgcal_robust_census", default=None)


@contextlib.contextmanager
def robust_census(reweighted: bool = False) -> Iterator[RobustCensus]:
    """Count what :func:`apply_robust` sees within the block; with ``reweighted`` it hands out the former
    reweighted Jacobian ``s(a) I`` there (the first phase of a solve from a far start, module docstring)."""
    census = RobustCensus(reweighted)
    token = _CENSUS.set(census)
    try:
        yield census
    finally:
        _CENSUS.reset(token)


def reweighted_jacobian() -> contextlib.AbstractContextManager[RobustCensus]:
    """:func:`robust_census` with the reweighted Jacobian."""
    return robust_census(reweighted=True)


@dataclass
class RobustPhases:
    """What :func:`robust_phases` ran: ``start()``'s value, the reweighted phase's outcome (``first``; None: a near
    start, not run), the gradient-exact phase's (``second``; None: not run — the first phase did not converge, no
    robust residual was beyond its threshold there (``differs`` False), or no iteration was left), and ``differs``
    (the reweighted and gradient-exact Jacobians differed somewhere in the first phase)."""

    start: Any
    first: Any | None
    second: Any | None
    differs: bool = False

    def outcomes(self) -> list[Any]:
        """The outcomes of the phases that ran, in order (the last is where the solve ended)."""
        return [out for out in (self.first, self.second) if out is not None]


def robust_phases(start: Callable[[], Any], run: Callable[[Any, int, float], Any], resume: Callable[[Any], Any],
                  ended: Callable[[Any], tuple[int, bool]], max_iterations: int, relative_tolerance: float,
                  near: bool = False) -> RobustPhases:
    """The two-phase robust solve of every iterative solver with robust factors (the module docstring): the one
    implementation behind :func:`fgcal.solvers.core.lm.levenberg_marquardt` (GTSAM's LM), the tracker's
    ``fit_frames`` (Gauss–Newton) and ``tracker_dense.dense_lm`` (dense LM).

    ``start()`` evaluates the cost at the start (its robust residuals counted by :func:`robust_census`; its value is
    the state a phase starts from). A far start — more than :data:`FAR_START_OUTLIER_SHARE` of them outliers, and not
    ``near`` — runs ``run(state, max_iterations, max(relative_tolerance, REWEIGHTED_TOLERANCE))`` inside
    :func:`reweighted_jacobian`, then, when ``ended(outcome)`` = (iterations used, converged) says it converged, its
    Jacobians differed and iterations are left, ``run(resume(outcome), the iterations left, relative_tolerance)`` with
    the gradient-exact Jacobian. A near start runs the latter alone, from ``start()``'s state with every iteration.
    """
    with robust_census() as census:
        state = start()
    if near or census.outlier_share <= FAR_START_OUTLIER_SHARE:
        return RobustPhases(state, None, run(state, int(max_iterations), relative_tolerance))
    with reweighted_jacobian() as outliers:
        first = run(state, int(max_iterations), max(relative_tolerance, REWEIGHTED_TOLERANCE))
    used, converged = ended(first)
    if not (converged and outliers.differs) or used >= int(max_iterations):
        return RobustPhases(state, first, None, outliers.differs)
    return RobustPhases(state, first, run(resume(first), int(max_iterations) - used, relative_tolerance), True)


def robust_scale(a: np.ndarray, loss: str | Loss, k: float) -> tuple[np.ndarray, np.ndarray]:
    """(s(a), s'(a)) for residual norms ``a`` (k,) and threshold ``k`` [whitened units]."""
    a = np.asarray(a, dtype=float)
    loss = parse_loss(loss)
    if loss is Loss.NONE:
        return np.ones_like(a), np.zeros_like(a)
    if loss is Loss.HUBER:
        big = a > k
        ab = np.where(big, a, 2 * k)
        root = np.sqrt(2 * k * ab - k * k)
        s = np.where(big, root / ab, 1.0)
        ds = np.where(big, (k * k - k * ab) / (ab * ab * root), 0.0)
        return s, ds
    # Loss.CAUCHY
    small = a < 1e-4 * k
    ab = np.where(small, 1.0, a)
    g = k * k * np.log1p(ab * ab / (k * k))
    root = np.sqrt(g)
    s = np.where(small, 1 - a * a / (4 * k * k), root / ab)
    dg = 2 * ab / (1 + ab * ab / (k * k))
    ds = np.where(small, -a / (2 * k * k), dg / (2 * root * ab) - root / (ab * ab))
    return s, ds


def robust_weight(a: np.ndarray, loss: str | Loss, k: float) -> np.ndarray:
    """The IRLS weight ``w(a) = ρ'(a) / a`` for residual norms ``a`` (k,) and threshold ``k`` [whitened units]."""
    a = np.asarray(a, dtype=float)
    loss = parse_loss(loss)
    if loss is Loss.NONE:
        return np.ones_like(a)
    if loss is Loss.HUBER:
        return np.where(a > k, k / np.where(a > k, a, 1.0), 1.0)
    return 1.0 / (1.0 + (a / k) ** 2)     # Loss.CAUCHY


def apply_robust(r: np.ndarray, loss: str | Loss, k: float,
                 exact: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """(K, d) whitened residuals (a corner: d = 2) -> robust residuals (K, d) and their Jacobians (K, d, d).

    ``exact=False`` (default) returns the gradient-exact Jacobian ``M`` of the module docstring
    (``Mᵀ e = (ρ'(a)/a) r``), or ``s(a) I`` inside :func:`reweighted_jacobian`; ``exact=True`` the true
    derivative ``de/dr``. ``loss="none"``: (r, None).
    """
    loss = parse_loss(loss)
    if loss is Loss.NONE:
        return r, None
    d = r.shape[1]
    a = np.linalg.norm(r, axis=1)
    s, ds = robust_scale(a, loss, k)
    safe = np.where(a > 0, a, 1.0)
    rr = r[:, :, None] * r[:, None, :] / (safe * safe)[:, None, None]          # r̂ r̂ᵀ (0 at r = 0)
    census = _CENSUS.get()
    if census is not None:
        census.n += len(a)
        census.n_outliers += int(np.count_nonzero(a > k))
        census.differs = census.differs or bool(np.any(s < 1))
    if exact:
        J = s[:, None, None] * np.eye(d) + (ds * safe)[:, None, None] * rr
    elif census is not None and census.reweighted:
        J = s[:, None, None] * np.eye(d)
    else:
        w = robust_weight(a, loss, k)
        sw = np.sqrt(w)
        J = sw[:, None, None] * np.eye(d) + (w / s - sw)[:, None, None] * rr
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
