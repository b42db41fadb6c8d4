"""The tracker graph's outlier refit threshold chosen by grouped cross-validation on the calibration rows (issue 18).

The refit stage (:func:`fgcal.solvers.core.outliers.solve_tracker_robust`) leaves out measurements beyond ``refit_k``
robust sigmas of the robust solve's errors. Which threshold, if any, is decided on the calibration rows like every
other default (:func:`fgcal.solvers.core.choices.choose_refit_threshold`): the declared ``refit_k`` (the baseline),
no refit and a looser threshold, each from the same robust solve; each candidate scored by 5 grouped folds of
configurations, each fold one Gauss–Newton step from the candidate's solution on its dense system without the
fold's rows (:class:`fgcal.solvers.tracker.tracker_choices.FoldSystem`, as the error-model choice does), and the
left-out rows predicted from their joint readings — on the rows the declared threshold keeps, so a candidate that
keeps a bad row is judged by how it predicts the others. The paired one-standard-error rule of
:func:`fgcal.solvers.core.choices.choose` decides, in mm of left-out position error.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import replace
from functools import partial

import numpy as np

from fgcal.factors.tracker import whitening
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.robot import Robot
from fgcal.kinematics.setup import MeasurementType
from fgcal.records.choices import Choice
from fgcal.records.result import CalibrationResult
from fgcal.solvers.core.choices import FOLDS, choose_refit_threshold
from fgcal.solvers.core.model_selection import Split, TrackerFit, grouped_kfold, linearise
from fgcal.solvers.tracker.tracker import default_model, prediction_errors
from fgcal.solvers.tracker.tracker_choices import MIN_CONFIGURATIONS, FoldSystem, _prior_weights

log = logging.getLogger(__name__)

#: how the tracker graph's outlier refit threshold is chosen (:func:`refit_choice`)
RULE = ("grouped 5-fold cross-validation over the calibration rows (configurations; one Gauss–Newton step per fold "
        "from each candidate's solution on its dense system; left-out rows predicted from their joint readings, "
        "scored on the rows the declared threshold keeps); the first candidate, baseline first, within one paired "
        "standard error of the best mean position error")


def left_out_position_mm(result: CalibrationResult, robot: Robot, Q: np.ndarray, M: np.ndarray,
                         kind: MeasurementType, splits: Sequence[Split], scored: np.ndarray) -> dict[int, float]:
    """Row index -> position error [mm] of that calibration row predicted by the fold that left it out, for the
    rows ``scored`` (bool (m,)). ``result``: a tracker graph solve on the rows it keeps (its solve state's
    ``rows_kept``, all rows without); each fold is one Gauss–Newton step from its solution without the fold's rows
    (the model, prior scale, whitening and loss of ``result.options``)."""
    o = result.options
    keep = None if result.solve_state is None else result.solve_state.rows_kept
    keep = np.ones(len(Q), bool) if keep is None else np.asarray(keep, bool)
    model = ErrorModel.from_name(o.get("model") or default_model(robot), robot)
    delta = np.asarray(result.parameter_values[:model.n_params], float)
    Xb, Xt = result.transforms["T_tracker_base"], result.transforms["T_tool_probe"]
    w = whitening(kind, o["sigma_xyz"], o["sigma_rot"])
    lin = linearise(model, robot, delta, Xb, Xt, Q[keep], M[keep], kind, w, o["loss"], o["loss_k"])
    system = FoldSystem.of(lin, [replace(sp, calibration=sp.calibration[keep], validation=sp.validation[keep])
                                 for sp in splits])
    fit = TrackerFit(model, delta, Xb, Xt, 0, float("nan"), True, model.apply(robot, delta, checked=False))
    prior_w = _prior_weights(model, robot, o.get("prior_scale"))
    out: dict[int, float] = {}
    for f, sp in enumerate(splits):
        moved = system.step(fit, robot, prior_w, f)
        rows = np.flatnonzero(sp.validation & scored)
        if len(rows):
            e = prediction_errors(moved.robot, moved.T_tracker_base, moved.T_tool_probe, Q[rows], M[rows], kind)
            out.update(zip(rows.tolist(), e.position_mm.tolist(), strict=True))
    return out


def refit_choice(k0: float, refit_at: Callable, robot: Robot, Q: np.ndarray, M: np.ndarray, kind: MeasurementType,
                 pose_id: np.ndarray, left_out: dict[int, float] | None = None) -> tuple[Choice, float | None]:
    """The tracker graph's outlier refit threshold by cross-validation (``choose`` of
    :func:`fgcal.solvers.core.outliers.solve_tracker_robust`; module doc). ``Q``, ``M``, ``pose_id``: the calibration
    rows the robust solve used; ``refit_at(k)``: a :class:`fgcal.solvers.core.outliers.TrackerRefit`. Returns
    (Choice, chosen k); ``left_out`` (if given) receives the chosen candidate's left-out position errors [mm] by row
    index (the held-out check's reference)."""
    base = refit_at(k0)
    declared = base.solve()
    enough = len(np.unique(pose_id)) >= max(MIN_CONFIGURATIONS, FOLDS) and declared.converged
    splits = grouped_kfold(pose_id, FOLDS, 0) if enough else None
    rows = [str(i) for i in range(len(Q))]
    scorer = partial(left_out_position_mm, robot=robot, Q=Q, M=M, kind=kind, splits=splits or [], scored=base.keep)
    c, _, ms, k = choose_refit_threshold(k0, declared, base.key, lambda k: (refit_at(k).key, refit_at(k).solve),
                                         splits, rows, what="the measurement rows", scorer=scorer, unit="mm",
                                         rule=RULE)
    if left_out is not None:
        left_out.update({int(i): float(np.sqrt(v)) for i, v in ms.items()})
    log.info("tracker: %s", c.line())
    return c, k


__all__ = ["RULE", "left_out_position_mm", "refit_choice"]
