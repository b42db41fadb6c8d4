"""Which features of a ChArUco calibration board the intrinsics calibration uses (``features: both`` / ``auto``).

``both``: the saddle corners and the marker corners, each kind its own noise group, with the marker-corner scale
(:func:`fgcal.solvers.camera.intrinsics_joint.calibrate_with_marker_corners`). ``auto`` (the default of a ChArUco
board): the held-out choice of the rest of fgcal (:func:`fgcal.solvers.core.choices.choose_features`, the hand-eye-only
graph's): grouped k-fold CV over the calibration images; per fold the candidates ``corners`` (OpenCV on the saddle
corners) and ``both`` (that calibration re-fitted jointly with the marker corners) are fitted on the other images,
and every left-out image is scored by the RMS [px] of its **saddle corners** after a PnP with the fold's intrinsics
(the same points for both candidates, so the marker corners are not rewarded for predicting themselves; 6 pose
parameters per image, as :mod:`fgcal.solvers.camera.lens_model_selection`). The paired one-standard-error rule keeps
``corners`` (the baseline: what OpenCV's calibrateCamera fits, issue 19's reference) unless ``both`` predicts the
left-out saddle corners better by more than one paired SE. The marker corners are found once for all images, in
the saddle corners' pass over them (:attr:`fgcal.vision.intrinsics.BoardObservations.markers`: one decode per
image), and edge-refined with the full saddle calibration's camera (which only undistorts their edge points).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fgcal.errors import FgcalError
from fgcal.solvers.camera.intrinsics_joint import calibrate_with_marker_corners, fit_intrinsics_joint
from fgcal.solvers.core.model_selection import grouped_kfold, one_standard_error
from fgcal.vision.boards import BoardFeatures, has_both_features
from fgcal.vision.camera import RADTAN
from fgcal.vision.intrinsics import (
    BoardObservations,
    IntrinsicsResult,
    calibrate_observed,
    fit_intrinsics,
    observe_board,
)
from fgcal.vision.intrinsics_markers import MarkerCornerObservations, observe_marker_corners
from fgcal.vision.pnp import solve_pnp

log = logging.getLogger(__name__)

#: the candidates of ``auto``, baseline first
INTRINSICS_FEATURE_CANDIDATES = ("corners", "both")
#: images each fold keeps to fit on
MIN_TRAIN_IMAGES = 4


#: noise rounds and Levenberg-Marquardt iterations per round of a fold's joint fit (it starts at the levels of the
#: fit on every image; the rational lens model's correlated coefficients take ~30 small steps to the last 0.5 % of
#: the cost, which changes no left-out score by more than its SE)
FOLD_NOISE_ROUNDS = 2
FOLD_ITERATIONS = 10


def _scores(kept: BoardObservations, markers: MarkerCornerObservations, model: str, train: np.ndarray,
            test: np.ndarray, levels: dict[str, float] | None) -> np.ndarray:
    """(2, len(test)) left-out saddle-corner RMS [px] of ``corners`` and ``both`` fitted on ``train``."""
    assert kept.size is not None
    fit = fit_intrinsics([kept.points_board[i] for i in train], [kept.points_px[i] for i in train], kept.size, model)
    joint = fit_intrinsics_joint([kept.points_board[i] for i in train], [kept.points_px[i] for i in train],
                                 markers.subset(train), fit.camera, fit.T_cam_board, levels=levels,
                                 max_rounds=FOLD_NOISE_ROUNDS if levels else 8, max_iterations=FOLD_ITERATIONS)
    out = np.full((2, len(test)), np.inf)
    for c, cam in enumerate((fit.camera, joint.camera)):
        for j, i in enumerate(test):
            r = solve_pnp(kept.points_board[i], kept.points_px[i], cam)
            if r.ok:
                out[c, j] = r.rms_px
    return out


def choose_intrinsics_features(kept: BoardObservations, markers: MarkerCornerObservations, model: str, k: int = 5,
                               seed: int = 0, levels: dict[str, float] | None = None) -> dict:
    """The CV of the module docstring on the images and corners a saddle calibration kept (``kept``) and their
    marker corners (``levels``: the noise groups' levels of the joint fit on all images, where each fold's fit
    starts, :data:`FOLD_NOISE_ROUNDS` rounds): ``{"chosen", "best", "candidates", "mean_px", "se_px",
    "images_px", "k", "rule", "reason"}``; ``chosen`` is ``corners`` (with a ``reason``) when there are too few
    images to cross-validate or a fit fails."""
    n = len(kept.used)
    cands = list(INTRINSICS_FEATURE_CANDIDATES)
    base = {"candidates": cands, "rule": "first of corners, both within one paired standard error of the best mean "
                                         "left-out saddle-corner RMS (grouped k-fold over the calibration images, "
                                         "PnP per left-out image)"}
    k = min(int(k), n)
    if k < 2 or n - int(np.ceil(n / k)) < MIN_TRAIN_IMAGES:
        return {**base, "chosen": "corners", "reason": f"{n} calibration images: too few to cross-validate"}
    if markers.n_corners == 0:
        return {**base, "chosen": "corners", "reason": "no marker corners found"}
    scores = np.full((2, n), np.inf)
    folds = grouped_kfold(np.arange(n), k, seed)
    try:
        for sp in folds:
            train, test = np.flatnonzero(sp.calibration), np.flatnonzero(sp.validation)
            scores[:, test] = _scores(kept, markers, model, train, test, levels)
    except (FgcalError, np.linalg.LinAlgError) as exc:
        return {**base, "chosen": "corners", "reason": f"a fold's fit failed ({exc})"}
    finite = np.isfinite(scores).all(axis=0)
    if finite.sum() < 2:
        return {**base, "chosen": "corners", "reason": "too few left-out images could be scored"}
    best, chosen, mean, se = one_standard_error(scores[:, finite])
    reason = (f"{cands[chosen]}: left-out saddle-corner RMS corners {mean[0]:.4f} px, both {mean[1]:.4f} px "
              f"(paired SE {max(se):.4f} px, {k}-fold CV over {n} images)")
    log.info("intrinsics features CV: %s", reason)
    return {**base, "chosen": cands[chosen], "best": cands[best], "k": k, "mean_px": [float(v) for v in mean],
            "se_px": [float(v) for v in se], "images_px": scores.tolist(), "reason": reason}


def calibrate_board_features(images: Sequence[str | Path | np.ndarray], board,  # noqa: ANN001
                             obs: BoardObservations | None = None, result: IntrinsicsResult | None = None,
                             image_gamma: float | None = None, k: int = 5, model: str = RADTAN) -> IntrinsicsResult:
    """``result`` (the saddle calibration of ``obs``; None: :func:`fgcal.vision.intrinsics.observe_board` and a
    ``model`` :func:`~fgcal.vision.intrinsics.calibrate_observed` of ``images``) for a ChArUco board of ``features:
    both`` (re-fitted with the marker corners) or ``auto`` (the CV of the module docstring decides; its table in
    ``result.features["cv"]``); other boards and features: ``result`` itself."""
    if obs is None or result is None:
        obs = observe_board(images, board, image_gamma=image_gamma, find_markers=True)
        result = calibrate_observed(obs, model)
    if not has_both_features(board):
        return result
    kept = obs.kept(result)
    assert kept.size is not None
    start = fit_intrinsics(kept.points_board, kept.points_px, kept.size, result.camera.model)
    # the markers obs found with the board (one decode per image), refined with the start's camera
    markers = observe_marker_corners(images, board, kept.used, start.camera, image_gamma, observed=obs)
    if board.features is BoardFeatures.BOTH:
        return calibrate_with_marker_corners(images, board, kept, result, start, image_gamma, markers)[0]
    full = fit_intrinsics_joint(kept.points_board, kept.points_px, markers, start.camera, start.T_cam_board) \
        if markers.n_corners else None
    cv = choose_intrinsics_features(kept, markers, result.camera.model, k, levels=full and full.sigma_px)
    if cv["chosen"] == "both":
        out = calibrate_with_marker_corners(images, board, kept, result, start, image_gamma, markers, full)[0]
        out.features = {**out.features, "asked": "auto", "cv": cv}
        return out
    result.features = {"features": "corners", "asked": "auto", "cv": cv}
    return result


__all__ = ["FOLD_ITERATIONS", "FOLD_NOISE_ROUNDS", "INTRINSICS_FEATURE_CANDIDATES", "MIN_TRAIN_IMAGES",
           "calibrate_board_features", "choose_intrinsics_features"]
