"""Kinematic error-model selection on camera datasets (corners seen at joint readings) by held-out validation.

The same splits and rule as the tracker selection (:mod:`fgcal.solvers.core.model_selection`): grouped k-fold over
the calibration configurations (a configuration — all its images — is never on both sides) and *blocked*
splits that hold out the lowest / highest ``share`` of joints 1–3. Each fold is a camera-graph solve
(:func:`fgcal.solvers.camera.graph.solve_graph`) of the candidate model on the fold's calibration configurations,
scored by the held-out reprojection RMS [px] of the fold's validation configurations (corners predicted from
the joint readings with the calibrated kinematics, hand-eye, marker map and intrinsics) and, when the problem
carries the truth, by the held-out tool-position error against the truth [mm].

Cost: the problem is prepared once (detection, marker map, PnP); the staged solution of all calibration
configurations is computed once and is the start of every fold's graph solve (a start only — each fold's
minimum is its own; the staged start saw the fold's validation images, the graph solve does not). Covariances
are not computed in the folds. So one row costs ``folds`` graph solves (11 with the defaults: 5 k-fold +
6 blocked), and the selection ``(candidates + ridge scales − 1) x folds`` solves.

Rule: the model with the fewest free parameters whose blocked-CV mean reprojection error is within one
standard error of the best; then, for that model, the strongest ridge (``GraphOptions.model_prior_scale``)
within one standard error of the best scale. ``poe`` is the graph's twist model (its prior is
``twist_prior_sigma``, no ridge scale); ``poe+compliance`` is the error-model variable (ridge x 0.02).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from fgcal.errors import InputError
from fgcal.io.dataset import NOISE_DEFAULTS
from fgcal.kinematics.error_model import ErrorModel, parse_model
from fgcal.kinematics.setup import MeasurementType
from fgcal.records.problem import VisionProblem
from fgcal.records.result import CalibrationResult
from fgcal.solvers.camera.evaluate import tool_pose_errors, validation_reprojection
from fgcal.solvers.camera.graph import GraphOptions, solve_graph
from fgcal.solvers.core import parallel
from fgcal.solvers.core.model_selection import (
    SPLIT_KINDS,
    SelectionResult,
    Split,
    TrackerFit,
    _pick,
    blocked_splits,
    grouped_kfold,
    jacobian_rank_cond,
)

log = logging.getLogger(__name__)

CAMERA_CANDIDATES = ("frames", "offsets", "dh", "dh+compliance", "poe", "poe+compliance")
#: ridge strengths of the camera graph's model prior (x the documented sigmas; the graph needs a prior > 0)
CAMERA_PRIOR_SCALES: tuple[float, ...] = (1.0, 10.0, 0.1, 0.01)


def calibration_only(problem: VisionProblem) -> VisionProblem:
    """The problem restricted to its calibration configurations (and their images), all marked calibration:
    the validation configurations of the dataset take no part in a model selection."""
    cal = np.nonzero(problem.is_calibration)[0]
    remap = np.full(problem.n_configs, -1)
    remap[cal] = np.arange(len(cal))
    keep = [i for i, c in enumerate(problem.config_of_image) if problem.is_calibration[c]]
    truth = dict(problem.truth)
    if "joints" in truth:
        truth["joints"] = np.asarray(truth["joints"])[cal]
    return replace(problem, image_names=[problem.image_names[i] for i in keep],
                   config_of_image=remap[np.asarray(problem.config_of_image)[keep]], joints=problem.joints[cal],
                   is_calibration=np.ones(len(cal), bool), observations=[problem.observations[i] for i in keep],
                   truth=truth)


def _rank_cond(model: ErrorModel, problem: VisionProblem) -> tuple[int, int, float]:
    """(free parameters, rank, condition number) of the tool-pose Jacobian of the model with both hand-eye
    sides free, at the nominal robot over the calibration configurations (a pose-level proxy of the camera
    chain: both hand-eye sides enter it as a base-side and a tool-side transform)."""
    r = problem.robot
    Q = problem.joints
    fit = TrackerFit(model, model.zero(), np.eye(4), np.eye(4), 0, 0.0, True, r)
    return jacobian_rank_cond(fit, r, Q, model.fk(r, model.zero(), Q), MeasurementType.POSE,
                              NOISE_DEFAULTS.tracker_whitening_xyz_m, NOISE_DEFAULTS.tracker_whitening_rot_rad)


def _fold_score(res: CalibrationResult, prob: VisionProblem) -> tuple[float, float | None]:
    """(validation reprojection RMS [px], truth tool-position mean error [mm] or None) of a fold."""
    v = validation_reprojection(res, prob)
    if v is None:
        raise InputError("camera model selection: a fold has no validation corners to score")
    tp = tool_pose_errors(res, prob)
    return v.reprojection_rms_px, None if tp is None else tp["position_mean_mm"]


def _score(name: str, scale: float, cal: VisionProblem, splits: list[Split], staged: CalibrationResult,
           graph: GraphOptions) -> dict:
    opts = replace(graph, model=name, model_prior_scale=scale, compute_covariance=False)
    start = {"markers": staged.marker_map.T_target_marker}
    per_kind: dict[str, dict] = {}
    for sk in SPLIT_KINDS:
        means, truth = [], []
        for sp in (s for s in splits if s.kind == sk):
            prob = replace(cal, is_calibration=sp.calibration, initial={**cal.initial, **staged.transforms})
            res = solve_graph(prob, opts, start)
            rms, tmm = _fold_score(res, prob)
            means.append(rms)
            if tmm is not None:
                truth.append(tmm)
        if not means:
            continue
        per_kind[sk] = {"mean_px": float(np.mean(means)),
                        "se_px": float(np.std(means, ddof=1) / np.sqrt(len(means))) if len(means) > 1 else 0.0,
                        "rms_px": float(np.sqrt(np.mean(np.square(means)))), "max_px": float(np.max(means)),
                        "folds_px": [float(x) for x in means],
                        **({"truth_position_mean_mm": float(np.mean(truth))} if truth else {})}
    return per_kind


@dataclass(frozen=True)
class _CameraRowContext:
    """What every row of a camera selection needs (sent to the workers once)."""

    cal: VisionProblem
    splits: tuple[Split, ...]
    staged: CalibrationResult
    graph: GraphOptions


def _camera_row_task(c: _CameraRowContext, item: tuple[ErrorModel, float]) -> dict:
    """One table row: rank / condition of the model and its k-fold and blocked scores (a graph solve per fold)."""
    model, scale = item
    free, rank, cond = _rank_cond(model, c.cal)
    return {"model": model.name, "prior_scale": None if model.free_twists else scale, "free_parameters": free,
            "rank": rank, "cond": cond, **_score(model.name, scale, c.cal, list(c.splits), c.staged, c.graph)}


def select_camera_model(problem: VisionProblem, candidates: Sequence[str] = CAMERA_CANDIDATES,
                        prior_scales: Sequence[float] = CAMERA_PRIOR_SCALES, k: int = 5, seed: int = 0,
                        blocked_joints: Sequence[int] = (0, 1, 2), blocked_share: float = 0.2,
                        graph: GraphOptions | None = None, staged: CalibrationResult | None = None,
                        progress: Callable[[str], None] | None = None, client: Any = None) -> SelectionResult:
    """Cross-validate candidate error models on a camera problem's calibration configurations and pick one.

    Args:
        problem: a prepared :class:`VisionProblem`; only its calibration configurations are used.
        candidates, prior_scales: model names and ridge scales (for the chosen model; ``poe`` has none).
        k, seed, blocked_joints (0-based), blocked_share: the splits (module docstring).
        graph: the camera graph's other options (model and prior scale are set per row).
        staged: the staged solution of ``calibration_only(problem)``, if already computed (the folds' start).
        progress: ``f("3 of 6 rows")`` as rows finish; client: each (model, prior scale) row is a task on it
            (default: the enclosing :func:`fgcal.solvers.core.parallel.using`'s; None: here, in order).

    Returns:
        a :class:`SelectionResult` with ``unit == "px"`` (scores: held-out reprojection RMS).
    """
    from fgcal.solvers.camera.staged import solve_staged

    t0 = time.perf_counter()
    cal = calibration_only(problem)
    ids = np.arange(cal.n_configs)
    splits = grouped_kfold(ids, k, seed) + blocked_splits(cal.joints, ids, blocked_joints, blocked_share,
                                                          cal.robot.joint_names)
    graph = graph or GraphOptions()
    models = []
    for name in candidates:
        if parse_model(name).compliance is not False and cal.robot.mass_model is None:
            log.info("select_camera_model: skipping %s (robot %s has no mass model)", name, cal.robot.name)
            continue
        models.append(ErrorModel.from_name(name, cal.robot))
    if not models:
        raise InputError("select_camera_model: no candidate model applies to this robot")
    if staged is None:
        staged = solve_staged(cal)
    t_start = time.perf_counter() - t0

    ctx = _CameraRowContext(cal, tuple(splits), parallel.detach(staged), graph)

    def rows_of(items: list[tuple[ErrorModel, float]]) -> list[dict]:
        """The table rows of (model, prior scale) pairs: one task each (parallel.run_tasks; in order)."""
        return parallel.run_tasks(_camera_row_task, items, [f"{m.name} (prior scale {s:g})" for m, s in items],
                                  shared=(ctx,), client=client, stage="select-model",
                                  progress=None if progress is None else
                                  lambda _stage, done, total: progress(f"{done} of {total} rows"))

    rows = rows_of([(m, 1.0) for m in models])
    metric, se = "mean_px", "se_px"
    best, chosen = _pick(rows, key=lambda r: r["free_parameters"], metric=metric, se=se)
    reason = (f"{chosen['model']}: the fewest free parameters ({chosen['free_parameters']}) among the models whose "
              f"blocked-CV held-out reprojection is within one standard error of the best ("
              + (f"it is the best: {best['blocked'][metric]:.3f} ± {best['blocked'][se]:.3f} px)" if best is chosen
                 else f"{best['model']}: {best['blocked'][metric]:.3f} ± {best['blocked'][se]:.3f} px; "
                      f"{chosen['model']}: {chosen['blocked'][metric]:.3f} px)"))
    cm = next(m for m in models if m.name == chosen["model"])
    scale = 1.0
    if not cm.free_twists and cm.n_params:
        ridge = [chosen] + rows_of([(cm, s) for s in prior_scales if s != 1.0])
        rows += ridge[1:]
        rbest, rchosen = _pick(ridge, key=lambda r: r["prior_scale"], metric=metric, se=se)
        scale = rchosen["prior_scale"]
        reason += (f"; prior scale {scale:g}: the strongest prior within one standard error of the best scale "
                   f"({rbest['prior_scale']:g}: {rbest['blocked'][metric]:.3f} px; {scale:g}: "
                   f"{rchosen['blocked'][metric]:.3f} px)")
    n_solves = sum(1 for r in rows for sk in SPLIT_KINDS if sk in r for _ in r[sk]["folds_px"])
    return SelectionResult.of_rows(rows, chosen["model"], scale, reason,
                           {s.kind: [x.name for x in splits if x.kind == s.kind] for s in splits},
                           {"total_s": time.perf_counter() - t0, "staged_start_s": t_start, "folds": len(splits),
                            "graph_solves": n_solves}, unit="px")


__all__ = ["CAMERA_CANDIDATES", "CAMERA_PRIOR_SCALES", "calibration_only", "select_camera_model"]
