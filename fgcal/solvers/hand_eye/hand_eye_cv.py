"""The hand-eye graph's tool-pose prior chosen by grouped k-fold cross-validation on the calibration images.

The hand-eye-only graph lets every reported tool pose move under a prior (``tool_sigma_m`` / ``tool_sigma_rad``).
Too loose a prior lets the poses absorb camera-model misfit and overfit the calibration images; too tight a
prior cannot absorb real pose noise. Here the prior sigma (position [m] and rotation [rad] given the same
number) is chosen on the calibration images only: k folds of images (each image its own group,
:func:`fgcal.solvers.core.model_selection.grouped_kfold`), each fold left out of the calibration and scored by the
reprojection RMS of its left-out images predicted through their *reported* tool poses (what the validation
metric does on held-out images). Every calibration image is left out once, so each candidate has one score per
image. Rule: the strongest prior (smallest sigma) whose mean score is within one standard error of the best
(the one-standard-error rule toward the stiffer model), the standard error being that of the per-image
*paired* difference to the best: all candidates are scored on the same images, and the image-to-image spread
of the reported poses' own noise (which no prior can remove, and which dominates when the poses are noisy)
cancels in the difference (the unpaired fold spread made the rule pick the stiffest prior even for simulated
poses with 1 cm / 10 mrad of noise). The strongest candidate, sigma 0, holds the reported poses exactly: the
graph is then the usual "closed form + reprojection refinement" estimator, which the rule picks whenever
letting the poses move does not predict left-out images measurably better.

Each candidate is solved once on all the calibration images; each fold is one Gauss–Newton step from that
solution without the fold's images (issue 18's budget; the caller passes ``solve(sigma)`` and the scorer, this
module does not import the hand-eye solver).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

import numpy as np

from fgcal.errors import InputError
from fgcal.records.tool_prior import ToolPriorSelection
from fgcal.solvers.core.model_selection import grouped_kfold, one_standard_error

log = logging.getLogger(__name__)

#: candidate tool-pose prior sigmas (m and rad together): 0 = the reported poses held exactly (the usual
#: "closed form + reprojection refinement" estimator), then a half-decade grid 1e-5 .. 1e-2
DEFAULT_GRID: tuple[float, ...] = (0.0, 1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2)
#: images every CV fold must keep to calibrate on (the hand-eye needs 3 poses)
MIN_TRAIN_IMAGES = 3
#: accepted values of the ``tool_pose_prior`` option: "auto" = "declared" when dataset.yaml declares both
#: tool-pose sigmas, else "cv"
TOOL_POSE_PRIORS = ("auto", "declared", "cv")


def select_tool_prior(solve: Callable[[float], object], scorer: Callable[[object], dict[int, float]],
                      names: Sequence[str], folds: Sequence | None, grid: Sequence[float] = DEFAULT_GRID
                      ) -> ToolPriorSelection:
    """Choose the tool-pose prior sigma by grouped k-fold CV over the calibration images.

    Args:
        solve: ``sigma -> CalibrationResult``, the graph on all calibration images with that prior (m and rad).
        scorer: ``result -> {image index: left-out RMS [px]}``, each calibration image predicted through its
            reported tool pose by the fold that left it out (the hand-eye graph's one Gauss–Newton step per
            fold, :func:`fgcal.solvers.hand_eye.hand_eye_only.leave_out_image_rms`).
        names: the image names (indices of ``scorer`` into them); folds: the folds ``scorer`` leaves out (None:
            too few images, :func:`cv_folds`).
        grid: candidate sigmas (m and rad), >= 0 (0: the reported poses held); sorted strongest first here.

    The rule is the shared one (:func:`fgcal.solvers.core.choices.choose`, the strongest prior first).
    """
    from fgcal.solvers.core.choices import choose

    sigmas = np.sort(np.asarray(grid, float))
    if not len(sigmas) or not np.all(np.isfinite(sigmas)) or np.any(sigmas < 0):
        raise InputError(f"tool-pose prior grid: sigmas must be finite and >= 0, got {list(grid)}")
    if folds is None:
        raise InputError(f"tool-pose prior CV: the calibration images are too few (each fold must keep at least "
                         f"{MIN_TRAIN_IMAGES} images to calibrate on)")
    cache: dict[int, dict[int, float]] = {}
    cands = [(f"{s:g}", solve(float(s))) for s in sigmas]
    c, _, _ = choose("tool-pose prior", cands, folds, names, cache=cache, scorer=scorer)
    scored = [k for k, (_, r) in enumerate(cands) if cache.get(id(r))]
    if not c.rows or not scored:
        raise InputError("tool-pose prior CV: no candidate could be cross-validated (an image without corners?)")
    common = sorted(set.intersection(*(set(cache[id(cands[k][1])]) for k in scored)))
    by_name = {r["candidate"]: r for r in c.rows}
    mean = np.array([by_name[n]["mean_px"] for n, _ in cands])
    se = np.array([by_name[n]["se_px"] for n, _ in cands])
    images = np.full((len(sigmas), len(common)), np.nan)
    for k in scored:
        images[k] = [cache[id(cands[k][1])][i] for i in common]
    chosen = float(sigmas[[n for n, _ in cands].index(c.chosen)])
    best = float(sigmas[int(np.nanargmin(mean))])
    log.info("tool-pose prior CV (k=%d): %s -> %.0e", len(folds),
             ", ".join(f"{s:.0e}: {m:.3f}±{e:.3f} px" for s, m, e in zip(sigmas, mean, se, strict=True)), chosen)
    return ToolPriorSelection(sigmas, mean, se, images, chosen, best, len(folds))


def cv_folds(groups: np.ndarray, k: int = 5, seed: int = 0) -> list | None:
    """The grouped folds of the calibration images (``groups``: one entry per image): ``min(k, groups)`` folds,
    or None when that is fewer than 2 or a fold would keep fewer than :data:`MIN_TRAIN_IMAGES` images."""
    groups = np.asarray(groups)
    k = min(int(k), len(np.unique(groups)))
    if k < 2:
        return None
    splits = grouped_kfold(groups, k, seed)
    return splits if min(int(sp.calibration.sum()) for sp in splits) >= MIN_TRAIN_IMAGES else None


def can_cross_validate(groups: np.ndarray, k: int = 5) -> bool:
    """Whether :func:`select_tool_prior` can run on calibration images with these groups."""
    return cv_folds(groups, k) is not None


def check_tool_pose_prior(value: str) -> str:
    """The ``tool_pose_prior`` option, checked: ``"auto"``, ``"declared"`` (dataset.yaml's sigmas) or ``"cv"``."""
    if value not in TOOL_POSE_PRIORS:
        raise InputError(f"tool_pose_prior must be one of {TOOL_POSE_PRIORS}, got {value!r}")
    return value


__all__ = ["DEFAULT_GRID", "MIN_TRAIN_IMAGES", "TOOL_POSE_PRIORS", "ToolPriorSelection", "can_cross_validate",
           "check_tool_pose_prior", "cv_folds", "one_standard_error", "select_tool_prior"]
