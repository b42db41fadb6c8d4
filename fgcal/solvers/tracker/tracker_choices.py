"""The tracker graph's data-dependent defaults, decided on the calibration rows by fast grouped cross-validation.

The same table as :func:`fgcal.solvers.core.model_selection.select_model` (grouped k-fold and blocked joint-range
splits of the calibration rows, one row per error model and prior scale, the same rule), but no fold is
re-fitted: every candidate is fitted once on all calibration rows (dense LM, :func:`fit_tracker`, warm-started
from the nested candidate fitted before it), its cost is linearised at that solution, and each fold's
parameters are one Gauss–Newton step of that linear system without the fold's rows. At the full solution the
gradient of the remaining rows is minus that of the left-out ones, so this step lands, to first order, on the
fold's own solution (as :func:`fgcal.solvers.camera.graph.leave_out_residuals` does for the camera graph). Other prior
scales of the chosen model are one step from its scale-1 solution with the new prior (the data part of the
linear system is shared). The validation rows of the dataset take no part.

Rule (:func:`fgcal.solvers.core.model_selection.pick`): candidates ordered from the robot file as declared
(``frames``: no kinematic change) to the most free parameters; the first whose blocked-CV mean is within one
paired standard error (over the blocked folds) of the best is chosen; then, for that model, the strongest prior
within one paired standard error of the best scale (a stronger prior stays closer to the declared robot).
Optionally the whitening sigmas: declared (baseline) against their variance-component estimate, by the same
folds. Every choice is recorded as a :class:`fgcal.records.choices.Choice` (unit mm).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from fgcal.errors import FgcalError, InputError
from fgcal.factors.tracker import check_measurements, declared_sigmas, noise_groups, whitening
from fgcal.io.dataset import NOISE_DEFAULTS
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.robot import Robot
from fgcal.kinematics.setup import MeasurementType
from fgcal.records.choices import Choice
from fgcal.records.noise_estimate import NoiseEstimate
from fgcal.solvers.core.model_selection import (
    DEFAULT_CANDIDATES,
    DEFAULT_PRIOR_SCALES,
    SPLIT_KINDS,
    Linearisation,
    SelectionResult,
    Split,
    TrackerFit,
    blocked_splits,
    candidate_models,
    fit_tracker,
    grouped_kfold,
    linearise,
    pick,
    rank_cond,
    retract,
    selection_reason,
)
from fgcal.solvers.core.noise import statistics_of
from fgcal.solvers.tracker.tracker import WARM_START_TOLERANCE, HeldOutRows, fit_frames
from fgcal.validate import AUTO, Auto

log = logging.getLogger(__name__)

#: relative cost decrease at which the candidates' dense fits stop (the graph accepts such a start as converged)
FIT_TOLERANCE = WARM_START_TOLERANCE
#: fewest calibration configurations for a cross-validated choice (else the declared default is kept)
MIN_CONFIGURATIONS = 10
RULE = ("grouped cross-validation on the calibration rows (5 random folds and blocked folds holding out the "
        "lowest / highest 20 % of joints 1-3; one Gauss–Newton step per fold from each candidate's solution): "
        "the first candidate, from the declared robot (fewest free parameters, strongest prior) on, whose "
        "blocked-fold mean position error is within one paired standard error of the best")


@dataclass
class FoldSystem:
    """The normal equations of a linearised fit, whole and per split (the rows each split leaves out)."""

    H: np.ndarray
    g: np.ndarray
    H_out: list[np.ndarray]
    g_out: list[np.ndarray]

    @staticmethod
    def of(lin: Linearisation, splits: Sequence[Split]) -> FoldSystem:
        H, g = lin.A.T @ lin.A, lin.A.T @ lin.e
        H_out, g_out = [], []
        for sp in splits:
            rows = np.repeat(sp.validation, lin.d)
            A, e = lin.A[rows], lin.e[rows]
            H_out.append(A.T @ A)
            g_out.append(A.T @ e)
        return FoldSystem(H, g, H_out, g_out)

    def step(self, fit: TrackerFit, robot: Robot, prior_w: np.ndarray, fold: int | None = None) -> TrackerFit:
        """One Gauss–Newton step from ``fit`` on the rows without split ``fold`` (None: all rows) with the prior
        weights ``prior_w`` (p,) on δ (the gauge, if the prior leaves one, takes the minimum-norm step)."""
        H, g = self.H.copy(), self.g.copy()
        if fold is not None:
            H -= self.H_out[fold]
            g -= self.g_out[fold]
        p = fit.model.n_params
        if p:
            H[:p, :p] += np.diag(prior_w**2)
            g[:p] += prior_w**2 * fit.delta
        s = np.sqrt(np.maximum(np.diag(H), 1e-300))
        dx = -np.linalg.lstsq(H / np.outer(s, s), g / s, rcond=1e-12)[0] / s
        return retract(fit, robot, dx)


@dataclass
class Candidate:
    """One (model, prior scale) of the table: its fit on all calibration rows (a one-step fit for a prior scale
    derived from another), the left-out position errors of every split's validation rows [mm] and its row."""

    fit: TrackerFit
    prior_scale: float | None
    row: dict
    left_out_mm: list[np.ndarray] = field(default_factory=list, repr=False)


@dataclass
class TrackerSelection:
    """Outcome of :func:`select_model_fast`: the table (a :class:`SelectionResult`, method ``one-step``), the
    chosen candidate and every candidate by ``(model name, prior scale)``."""

    selection: SelectionResult
    chosen: Candidate
    candidates: dict[tuple[str, float | None], Candidate]
    splits: list[Split]
    frames: TrackerFit | None = None
    finish: Callable[[], TrackerSelection] | None = field(default=None, repr=False)
    held_out: list[HeldOutRows] = field(default_factory=list, repr=False)

    def complete(self) -> TrackerSelection:
        """The selection with its prior-scale rows (``select_model_fast(..., defer_ridge=True)`` leaves them to
        this call; otherwise itself)."""
        return self if self.finish is None else self.finish()


def _prior_weights(model: ErrorModel, robot: Robot, scale: float | None) -> np.ndarray:
    return 1.0 / model.prior_sigmas(robot, scale) if scale is not None else np.zeros(model.n_params)


def _scores(fit: TrackerFit, system: FoldSystem, prior_w: np.ndarray, robot: Robot, splits: Sequence[Split],
            held_out: Sequence[HeldOutRows]) -> tuple[dict, list[np.ndarray]]:
    """Per split kind ``{mean_mm, se_mm, rms_mm, max_mm, folds_mm}`` (as select_model's rows) and the left-out
    position errors [mm] of each split's validation rows (``held_out``: :meth:`HeldOutRows.of_splits` of the splits)."""
    errs = []
    for k, rows in enumerate(held_out):
        f = system.step(fit, robot, prior_w, k)
        errs.append(rows.position_mm(f.robot, f.T_tracker_base, f.T_tool_probe))
    per_kind = {}
    for sk in SPLIT_KINDS:
        idx = [k for k, sp in enumerate(splits) if sp.kind == sk]
        if not idx:
            continue
        means = [float(errs[k].mean()) for k in idx]
        e = np.concatenate([errs[k] for k in idx])
        per_kind[sk] = {"mean_mm": float(np.mean(means)),
                        "se_mm": float(np.std(means, ddof=1) / np.sqrt(len(means))) if len(means) > 1 else 0.0,
                        "rms_mm": float(np.sqrt(np.mean(e**2))), "max_mm": float(e.max()), "folds_mm": means}
    return per_kind, errs


def _warm_start(model: ErrorModel, robot: Robot, fitted: Sequence[TrackerFit], frames: TrackerFit) -> TrackerFit:
    """A start for ``model``: the fitted candidate whose parameters are a subset of ``model``'s (by name, hence by
    meaning) with the most of them, its values copied (the rest zero), its frames; else the frames-only fit."""
    names = model.parameter_names(robot)
    best, best_n = frames, 0
    for f in fitted:
        other = f.model.parameter_names(robot)
        if f.model.n_params > best_n and set(other) <= set(names):
            best, best_n = f, f.model.n_params
    delta = model.delta_from(best.model, robot, best.delta) if best_n else model.zero()
    return TrackerFit(model, delta, best.T_tracker_base, best.T_tool_probe, 0, float("nan"), False)


def select_model_fast(robot: Robot, Q: np.ndarray, measured: np.ndarray, pose_id: np.ndarray,
                      kind: MeasurementType = MeasurementType.POSE,
                      sigma_xyz: float = NOISE_DEFAULTS.tracker_whitening_xyz_m,
                      sigma_rot: float = NOISE_DEFAULTS.tracker_whitening_rot_rad,
                      candidates: Sequence[str] = DEFAULT_CANDIDATES,
                      prior_scales: Sequence[float | None] = DEFAULT_PRIOR_SCALES, k: int = 5, seed: int = 0,
                      blocked_joints: Sequence[int] = (0, 1, 2), blocked_share: float = 0.2, loss: str = "huber",
                      loss_k: float = 3.0, T_tool_probe0: np.ndarray | None = None,
                      T_tracker_base0: np.ndarray | None = None, choose_prior: bool = True,
                      fold_splits: Callable[..., list[Split]] = blocked_splits, frames: TrackerFit | None = None,
                      starts: Sequence[TrackerFit] = (), defer_ridge: bool = False) -> TrackerSelection:
    """The model-selection table of :func:`fgcal.solvers.core.model_selection.select_model` by one Gauss–Newton step
    per fold (module doc), and the choice by the same rule.

    Candidates needing a mass model are skipped without one; a candidate whose fit fails is left out of the table
    (logged). ``choose_prior`` False: the chosen model's prior scale is ``prior_scales[0]`` (no ridge rule).
    ``fold_splits``: the blocked folds the rule decides on, ``(Q, pose_id, blocked_joints, blocked_share,
    joint_names) -> [Split]`` (default :func:`~fgcal.solvers.core.model_selection.blocked_splits`; a study of other
    fold schemes passes its own). ``frames``: the nominal-model frames fit of these rows from an earlier call
    (:attr:`TrackerSelection.frames`, the same inputs: not fitted again); ``starts``: fits of these rows to
    warm-start the candidates from (as the nested candidates fitted before them do). ``defer_ridge``: the chosen
    model's other prior scales are left to :meth:`TrackerSelection.complete` (the selection returned has the models'
    scale-1 rows, its candidate the chosen model at scale 1): a caller that may move on to another model (the joint
    harmonics) scores them only if it does not.
    """
    t0 = time.perf_counter()
    Q, M = check_measurements(Q, measured, kind, robot.n_joints)
    pose_id = np.asarray(pose_id)
    if pose_id.shape != (len(Q),):
        raise InputError(f"pose_id must have shape ({len(Q)},), got {pose_id.shape}")
    if not choose_prior and len(prior_scales) != 1:
        raise InputError("select_model_fast: a fixed prior scale needs exactly one entry in prior_scales")
    splits = grouped_kfold(pose_id, k, seed) + fold_splits(Q, pose_id, blocked_joints, blocked_share,
                                                          robot.joint_names)
    held_out = HeldOutRows.of_splits(Q, M, kind, splits)
    w = whitening(kind, sigma_xyz, sigma_rot)
    if frames is None:
        ff = fit_frames(robot, Q, M, kind, sigma_xyz, sigma_rot, T_tracker_base0, T_tool_probe0, loss=loss,
                        loss_k=loss_k, relative_tolerance=FIT_TOLERANCE)
        frames = TrackerFit(ErrorModel.from_name("frames", robot), np.zeros(0), ff.T_tracker_base, ff.T_tool_probe, 0,
                            ff.cost, ff.converged)
    models = candidate_models(candidates, robot, Q, "fast model selection", M, kind, w,
                              (frames.T_tracker_base, frames.T_tool_probe), loss, loss_k)
    if not models:
        raise InputError("select_model_fast: no candidate model applies to this robot")
    fitted: list[TrackerFit] = list(starts)
    table: dict[tuple[str, float | None], Candidate] = {}
    systems: dict[str, tuple[FoldSystem, tuple[int, float]]] = {}   # per model: folds, (rank, cond) of its Jacobian

    def add(fit: TrackerFit, scale: float | None, center: TrackerFit) -> dict:
        """Score ``fit`` (at prior ``scale``): the folds are steps from ``center``, where the system was taken."""
        system, (rank, cond) = systems[fit.model.name]
        per_kind, errs = _scores(center, system, _prior_weights(fit.model, robot, scale), robot, splits, held_out)
        gauge = fit.model.gauge(robot, fit.delta).count
        row = {"model": fit.model.name, "prior_scale": scale, "free_parameters": fit.model.n_params + 12 - gauge,
               "rank": rank, "cond": cond, **per_kind}
        table[(fit.model.name, scale)] = Candidate(fit, scale, row, errs)
        return row

    for model in sorted(models, key=lambda m: m.n_params):     # nested candidates warm-start the larger ones
        try:
            fit = fit_tracker(model, robot, Q, M, kind, sigma_xyz, sigma_rot, 1.0, loss, loss_k,
                              relative_tolerance=FIT_TOLERANCE, start=_warm_start(model, robot, fitted, frames))
            lin = fit.linearisation or linearise(model, robot, fit.delta, fit.T_tracker_base, fit.T_tool_probe, Q,
                                                 M, kind, w, loss, loss_k)
            systems[model.name] = (FoldSystem.of(lin, splits), rank_cond(lin.A))
            add(fit, 1.0, fit)
        except FgcalError as exc:   # e.g. a fold's payload mass below zero: the data do not support the model
            log.info("fast model selection: %s left out (%s)", model.name, exc)
            continue
        fitted.append(fit)
    if not table:
        raise InputError("select_model_fast: no candidate model could be fitted")
    order = [table[(m.name, 1.0)].row for m in models if (m.name, 1.0) in table]
    best, chosen = pick(order, key=lambda r: r["free_parameters"])
    base = table[(chosen["model"], 1.0)]
    split_names = {sk: [x.name for x in splits if x.kind == sk] for sk in SPLIT_KINDS}

    def finish() -> TrackerSelection:
        ridge = [base.row]
        if base.fit.model.n_params:
            for s in prior_scales:
                if s == 1.0:
                    continue
                # the same linear system with another prior: one step from the scale-1 solution, all rows and folds
                try:
                    f = systems[chosen["model"]][0].step(base.fit, robot, _prior_weights(base.fit.model, robot, s))
                    ridge.append(add(f, s, base.fit))
                except FgcalError as exc:
                    log.info("fast model selection: %s at prior scale %s left out (%s)", chosen["model"], s, exc)
        if choose_prior:
            rbest, rchosen = pick(ridge, key=lambda r: np.inf if r["prior_scale"] is None else r["prior_scale"])
        else:
            rchosen = rbest = next((r for r in ridge if r["prior_scale"] == prior_scales[0]), ridge[0])
        sel = SelectionResult.of_rows(order + ridge[1:], chosen["model"], rchosen["prior_scale"],
                                      selection_reason(best, chosen, rbest, rchosen), split_names,
                                      {"total_s": time.perf_counter() - t0, "folds": len(splits),
                                       "method": "one-step"})
        return TrackerSelection(sel, table[(rchosen["model"], rchosen["prior_scale"])], table, splits, frames,
                                held_out=held_out)
    if not defer_ridge:
        return finish()
    first = SelectionResult.of_rows(order, chosen["model"], 1.0, selection_reason(best, chosen, base.row, base.row),
                                    split_names, {"total_s": time.perf_counter() - t0, "folds": len(splits),
                                                  "method": "one-step"})
    return TrackerSelection(first, base, table, splits, frames, finish, held_out)


# ---------------------------------------------------------------------------------------------------------
# the whitening: declared against its variance-component estimate

#: an estimated sigma within this relative change of its declaration counts as unchanged (no candidate)
SAME_SIGMA = 0.05


def _groups(kind: MeasurementType, m: int, p: int) -> np.ndarray:
    """The noise group of every row of the linear system (measurements, then the p prior rows: fixed)."""
    return np.array(noise_groups(kind) * m + [""] * p, dtype=object)


def estimate_whitening(fit: TrackerFit, robot: Robot, Q: np.ndarray, M: np.ndarray, kind: MeasurementType,
                       sigma_xyz: float, sigma_rot: float, prior_scale: float | None, loss: str, loss_k: float,
                       max_rounds: int = 4, tolerance: float = 0.02
                       ) -> tuple[TrackerFit, NoiseEstimate, tuple[float, float]]:
    """The tracker's position / rotation sigmas by iterated variance components (:func:`fgcal.solvers.core.noise.
    statistics_of` on the dense linear system, the prior rows fixed), each round re-fitted from the last.
    Returns the last fit, the estimate and the estimated (sigma_xyz [m], sigma_rot [rad])."""
    declared = declared_sigmas(kind, sigma_xyz, sigma_rot)
    est = NoiseEstimate(dict(declared))
    sig = dict(declared)
    p = fit.model.n_params
    pw = _prior_weights(fit.model, robot, prior_scale)
    for k in range(int(max_rounds)):
        w = whitening(kind, sig["tracker_position"], sig.get("tracker_rotation", sigma_rot))
        if k:
            fit = fit_tracker(fit.model, robot, Q, M, kind, sig["tracker_position"],
                              sig.get("tracker_rotation", sigma_rot), prior_scale, loss, loss_k,
                              relative_tolerance=FIT_TOLERANCE, start=fit)
        lin = fit.linearisation or linearise(fit.model, robot, fit.delta, fit.T_tracker_base, fit.T_tool_probe, Q, M,
                                             kind, w, loss, loss_k)
        A = np.concatenate([lin.A, np.c_[np.diag(pw), np.zeros((p, 12))]]) if p else lin.A
        b = np.concatenate([lin.e, pw * fit.delta])
        stats = statistics_of(A, b, _groups(kind, len(Q), p))
        scales = {g: s.scale for g, s in stats.items()}
        est.rounds.append({"round": k + 1, "sigmas": dict(sig), "scales": scales,
                           "redundancy": {g: s.redundancy for g, s in stats.items()}})
        est.n = {g: s.n for g, s in stats.items()}
        est.redundancy = {g: s.redundancy for g, s in stats.items()}
        est.identifiable = {g: stats[g].identifiable for g in declared}
        if all(abs(scales[g] - 1.0) <= tolerance for g in sig):
            est.converged = True
            break
        if k + 1 < int(max_rounds):
            sig = {g: v * scales[g] for g, v in sig.items()}
    est.estimated = dict(sig)
    return fit, est, (sig["tracker_position"], sig.get("tracker_rotation", sigma_rot))


# ---------------------------------------------------------------------------------------------------------
# the defaults of a tracker solve

@dataclass
class TrackerDefaults:
    """What :func:`decide` chose for the tracker graph.

    Attributes:
        model, prior_scale, sigma_xyz [m], sigma_rot [rad]: the options to solve with.
        choices: every choice with its CV table (:class:`Choice`, unit mm).
        start: the chosen candidate's dense solution on all calibration rows (``delta``, ``T_tracker_base``,
            ``T_tool_probe``): the graph's initial values; empty when nothing was cross-validated.
        left_out_mm: calibration row index -> its position error [mm] predicted by the k-fold fold that left it out
            (the chosen candidate): the held-out check's reference.
        selection: the model-selection table (None: not cross-validated); noise_estimation: the whitening's
            estimate (:class:`~fgcal.records.noise_estimate.NoiseEstimate`, with ``used``; None: not estimated).
        time_s: wall time of the decision.
    """

    model: str
    prior_scale: float | None
    sigma_xyz: float
    sigma_rot: float
    choices: list[Choice] = field(default_factory=list)
    start: dict = field(default_factory=dict)
    left_out_mm: dict[int, float] = field(default_factory=dict)
    selection: SelectionResult | None = None
    noise_estimation: NoiseEstimate | None = None
    time_s: float = 0.0


def _label(scale: float | None) -> str:
    return "none" if scale is None else f"{scale:g}"


def _choice(what: str, rows: Sequence[dict], names: Sequence[str], chosen: dict, rule: str = RULE) -> Choice:
    """A :class:`Choice` from table rows (in the rule's order; baseline first) by their blocked-fold means and the
    paired standard error of each against the best."""
    best = min(rows, key=lambda r: r["blocked"]["mean_mm"])
    ref = np.asarray(best["blocked"]["folds_mm"], float)
    out = []
    for r, n in zip(rows, names, strict=True):
        d = np.asarray(r["blocked"]["folds_mm"], float) - ref
        out.append({"candidate": n, "mean_mm": r["blocked"]["mean_mm"],
                    "se_mm": float(np.std(d, ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0,
                    "kfold_mean_mm": r["kfold"]["mean_mm"], "n_folds": len(d), "chosen": r is chosen})
    return Choice(what, names[0], names[[r is chosen for r in rows].index(True)], out, rule, unit="mm")


def decide(robot: Robot, Q: np.ndarray, M: np.ndarray, pose_id: np.ndarray, kind: MeasurementType, sigma_xyz: float,
           sigma_rot: float, *, model: str | None = None, prior_scale: float | None | Auto = AUTO,
           noise: bool = True, loss: str = "huber", loss_k: float = 3.0, init: dict | None = None,
           blocked_joints: Sequence[int] = (0, 1, 2), candidates: Sequence[str] | None = None,
           harmonics: bool = False) -> TrackerDefaults:
    """The tracker graph's error model, prior scale and whitening, each decided on the calibration rows by the
    fast cross-validation of the module doc unless given.

    Args:
        Q, M, pose_id: the calibration rows only. model: None = choose among ``candidates`` (None:
            :data:`DEFAULT_CANDIDATES`); prior_scale: :data:`~fgcal.validate.AUTO` = choose.
        noise: also decide the whitening (declared against its variance-component estimate).
        init: ``T_tool_probe`` / ``T_tracker_base`` starting guesses.
        harmonics: after the model choice, add the joint-harmonic pairs the calibration rows support
            (:func:`fgcal.solvers.tracker.tracker_harmonics.forward_harmonics`, a ``harmonics`` choice), then choose
            the prior scale of that model (``solve_measurements``' default; docs/tracker.md "Load-dependent terms
            and higher joint harmonics").
    """
    from fgcal.solvers.tracker.tracker import default_model

    t0 = time.perf_counter()
    init = dict(init or {})
    fixed_model = model if model is not None else default_model(robot)
    fixed_prior = 1.0 if prior_scale is AUTO else prior_scale
    out = TrackerDefaults(fixed_model, fixed_prior, sigma_xyz, sigma_rot)
    wanted = [w for w, on in (("model", model is None), ("prior scale", prior_scale is AUTO), ("noise", noise))
              if on]
    if not wanted:
        return out
    if len(np.unique(pose_id)) < MIN_CONFIGURATIONS:
        note = (f"{len(np.unique(pose_id))} calibration configurations are too few to cross-validate "
                f"(need {MIN_CONFIGURATIONS}): kept as declared")
        out.choices = [Choice(w, "declared", "declared", note=note, unit="mm") for w in wanted]
        return out
    sel = select_model_fast(robot, Q, M, pose_id, kind, sigma_xyz, sigma_rot,
                            (DEFAULT_CANDIDATES if candidates is None else tuple(candidates)) if model is None
                            else (model,),
                            DEFAULT_PRIOR_SCALES if prior_scale is AUTO else (fixed_prior,), loss=loss,
                            loss_k=loss_k, T_tool_probe0=init.get("T_tool_probe"),
                            T_tracker_base0=init.get("T_tracker_base"), choose_prior=prior_scale is AUTO,
                            blocked_joints=blocked_joints, defer_ridge=harmonics and model is None)
    out.selection, out.model, out.prior_scale = sel.selection, sel.chosen.fit.model.name, sel.chosen.prior_scale
    if harmonics and model is None:
        sel = _with_harmonics(out, sel, robot, Q, M, pose_id, kind, sigma_xyz, sigma_rot, prior_scale, fixed_prior,
                              loss, loss_k, init, blocked_joints)
    rows = [r.to_dict() for r in sel.selection.rows]     # the working form of the choices' tables
    n_models = len({r["model"] for r in rows})
    if model is None and not any(c.what == "model" for c in out.choices):     # _with_harmonics records it first
        models = rows[:n_models]
        chosen = next(r for r in models if r["model"] == out.model)
        out.choices.append(_choice("model", models, [r["model"] for r in models], chosen))
    if prior_scale is AUTO:
        ridge = [r for r in rows if r["model"] == out.model]
        ridge.sort(key=lambda r: np.inf if r["prior_scale"] is None else r["prior_scale"])   # strongest first
        chosen = next(r for r in ridge if r["prior_scale"] == out.prior_scale)
        out.choices.append(_choice("prior scale", ridge, [_label(r["prior_scale"]) for r in ridge],
                                   chosen))
    best = sel.chosen
    if noise:
        best = _decide_noise(out, sel, robot, Q, M, kind, loss, loss_k)
    out.start = {"delta": best.fit.delta, "T_tracker_base": best.fit.T_tracker_base,
                 "T_tool_probe": best.fit.T_tool_probe}
    for sp, e in zip(sel.splits, best.left_out_mm, strict=True):
        if sp.kind == "kfold":
            out.left_out_mm.update(zip(np.flatnonzero(sp.validation).tolist(), e.tolist(), strict=True))
    out.time_s = time.perf_counter() - t0
    log.info("tracker defaults by cross-validation (%.1f s): %s", out.time_s, "; ".join(c.line() for c in out.choices))
    return out


def _with_harmonics(out: TrackerDefaults, sel: TrackerSelection, robot: Robot, Q: np.ndarray, M: np.ndarray,
                    pose_id: np.ndarray, kind: MeasurementType, sigma_xyz: float, sigma_rot: float,
                    prior_scale: float | None | Auto, fixed_prior: float | None, loss: str, loss_k: float, init: dict,
                    blocked_joints: Sequence[int]) -> TrackerSelection:
    """The default-list choice (its model row recorded first), then the forward joint-harmonic step on its scale-1
    fit and, when it kept a pair, the prior scale of the extended model by the same CV; updates ``out``."""
    from fgcal.solvers.tracker.tracker_harmonics import forward_harmonics

    rows = [r.to_dict() for r in sel.selection.rows]     # the working form of the choices' tables
    models = rows[:len({r["model"] for r in rows})]
    chosen = next(r for r in models if r["model"] == out.model)
    out.choices.append(_choice("model", models, [r["model"] for r in models], chosen))

    def without() -> TrackerSelection:     # no pair kept: the default-list choice with its prior-scale rows
        done = sel.complete()
        out.selection, out.model, out.prior_scale = done.selection, done.chosen.fit.model.name, done.chosen.prior_scale
        return done
    if any(j.type != "revolute" for j in robot.joints) or ErrorModel.from_name(out.model, robot).kind == "frames":
        return without()
    c1 = sel.candidates.get((out.model, 1.0))     # the scale-1 fit (a full LM fit; the other scales are steps)
    start = c1.fit if c1 is not None else None
    if start is None:
        start = fit_tracker(ErrorModel.from_name(out.model, robot), robot, Q, M, kind, sigma_xyz, sigma_rot, 1.0,
                            loss, loss_k, T_tool_probe0=init.get("T_tool_probe"))
    h = forward_harmonics(start, robot, Q, M, pose_id, kind, sigma_xyz, sigma_rot, loss, loss_k)
    steps = [{"candidate": f"+periodic[{s['joint']}k{s['k']}]", "mean_mm": s["nested_mm"], "se_mm": s["paired_se_mm"],
              "kfold_mean_mm": s["current_mm"], "n_folds": len(s["fold_picks"]), "chosen": s["kept"]}
             for s in h.steps]
    out.choices.append(Choice("harmonics", out.model, h.model, steps,
                              "forward: the best joint-harmonic pair of a scan, kept while the k-fold CV of the scan "
                              "(re-run in each fold) beats the model by more than one paired standard error",
                              unit="mm"))
    if h.model == out.model:
        return without()
    sel = select_model_fast(robot, Q, M, pose_id, kind, sigma_xyz, sigma_rot, (h.model,),
                            DEFAULT_PRIOR_SCALES if prior_scale is AUTO else (fixed_prior,), loss=loss,
                            loss_k=loss_k, T_tool_probe0=init.get("T_tool_probe"),
                            T_tracker_base0=init.get("T_tracker_base"), choose_prior=prior_scale is AUTO,
                            blocked_joints=blocked_joints, frames=sel.frames, starts=(h.fit,))
    out.selection, out.model, out.prior_scale = sel.selection, sel.chosen.fit.model.name, sel.chosen.prior_scale
    return sel


def _decide_noise(out: TrackerDefaults, sel: TrackerSelection, robot: Robot, Q: np.ndarray, M: np.ndarray,
                  kind: MeasurementType, loss: str, loss_k: float) -> Candidate:
    """Declared whitening (the chosen candidate) against the estimated one, by the same folds; updates ``out``
    (sigmas, the noise choice, ``noise_estimation``) and returns the candidate used."""
    c = sel.chosen
    fit, est, (sx, sr) = estimate_whitening(c.fit, robot, Q, M, kind, out.sigma_xyz, out.sigma_rot, c.prior_scale,
                                            loss, loss_k)
    changed = [g for g in est.declared if abs(est.estimated[g] / est.declared[g] - 1.0) > SAME_SIGMA]
    if not changed:
        out.choices.append(Choice("noise", "declared", "declared", unit="mm", note=(
            "the estimated whitening is within 5 % of the declared one")))
        out.noise_estimation = replace(est, used=False)
        return c
    w = whitening(kind, sx, sr)
    lin = fit.linearisation or linearise(fit.model, robot, fit.delta, fit.T_tracker_base, fit.T_tool_probe, Q, M,
                                         kind, w, loss, loss_k)
    per_kind, errs = _scores(fit, FoldSystem.of(lin, sel.splits), _prior_weights(fit.model, robot, c.prior_scale),
                             robot, sel.splits, sel.held_out or HeldOutRows.of_splits(Q, M, kind, sel.splits))
    cand = Candidate(fit, c.prior_scale, {**c.row, **per_kind}, errs)
    rows = [c.row, cand.row]
    _, chosen = pick(rows, key=lambda r: 0 if r is c.row else 1)
    out.choices.append(_choice("noise", rows, ["declared", "estimated"], chosen))
    used = chosen is cand.row
    out.noise_estimation = replace(est, used=used)
    if used:
        out.sigma_xyz, out.sigma_rot = sx, sr
        return cand
    return c


__all__ = ["FIT_TOLERANCE", "MIN_CONFIGURATIONS", "RULE", "SAME_SIGMA", "Candidate", "FoldSystem", "TrackerDefaults",
           "TrackerSelection", "decide", "estimate_whitening", "select_model_fast"]
