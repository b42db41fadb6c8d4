"""Choosing the kinematic error model by held-out validation: grouped k-fold and blocked joint-space splits.

Random folds reward overfitting (a free POE fits a series as well as DH but extrapolates worse), so every
candidate model is scored on two kinds of split of the calibration data, both grouped by configuration
(``pose_id``: repeated measurements of one configuration are never on both sides):

* ``kfold`` — k random folds of configurations;
* ``blocked`` — for each of the largest joints (default: joints 1–3), the configurations in the lowest and the
  highest ``share`` (20 %) of that joint's range are held out in turn: validation outside the joint range
  the fold calibrated on, like a new series that leaves the calibration set's joint ranges.

Each fold is a full calibration (error model + ``T_tracker_base`` + ``T_tool_probe``) with the same residuals,
robust loss and prior as the tracker graph (:func:`fgcal.factors.tracker.model_tracker_residual`), solved by a
dense Levenberg–Marquardt (:func:`fit_tracker`: ~0.5 s per fold on 1200 poses instead of seconds for the GTSAM
graph; same cost function, so the same minimum). Per model the table has free parameters, rank and condition
number of the data Jacobian on all calibration data, and mean / RMS / max validation position error per split
type. Rule: the smallest model (fewest free parameters) whose blocked-CV score (mean over blocked folds of
the fold's mean error) is within one standard error of the best; then the ridge (prior scale) of that model:
the strongest prior within one standard error of the best scale.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fgcal.errors import InputError
from fgcal.factors.tracker import check_measurements, model_tracker_residual, whitening
from fgcal.io.dataset import NOISE_DEFAULTS
from fgcal.kinematics.error_model import ErrorModel, parse_model
from fgcal.kinematics.lie import exp_se3
from fgcal.kinematics.robot import Robot
from fgcal.kinematics.setup import MeasurementType, get_measurement_type
from fgcal.records.identifiability import block_independence
from fgcal.records.model_selection import SPLIT_KINDS, SelectionResult, selection_markdown  # noqa: F401 - re-exported
from fgcal.solvers.core import parallel
from fgcal.solvers.tracker.tracker import WARM_START_TOLERANCE, evaluate, fit_frames
from fgcal.solvers.tracker.tracker_dense import Linearisation, dense_lm, linearise, normal_equations

log = logging.getLogger(__name__)

DEFAULT_CANDIDATES = ("frames", "offsets", "offsets+compliance", "dh", "dh+compliance", "dh+gains",
                      "dh+compliance+gains", "poe", "poe+compliance")
#: opt-in candidates (``fgcal select-model --models``, ``--model``): periodic joint errors. Not in the default list:
#: on the one real series (UR10 B) the CV picks them with a shoulder_pan amplitude 2.7x the gear catalogue's bound
#: and the calibration transfers worse to the other series (docs/error-models.md "Default candidates")
PERIODIC_CANDIDATES = ("dh+compliance+periodic x1", "dh+compliance+periodic x2")
#: ridge strengths (x the documented prior sigmas of the geometric deviations), a half-decade grid; 1 is the
#: candidates' own row
DEFAULT_PRIOR_SCALES: tuple[float | None, ...] = (None, 1.0, 0.1, 0.03, 0.01, 0.003)


@dataclass(frozen=True)
class Split:
    """One fold: boolean calibration / validation masks over the rows, its kind and a description."""

    kind: str
    name: str
    calibration: np.ndarray
    validation: np.ndarray


def grouped_kfold(pose_id: np.ndarray, k: int = 5, seed: int = 0) -> list[Split]:
    """k random folds of configurations: rows sharing a ``pose_id`` always land in the same fold."""
    pose_id = np.asarray(pose_id)
    ids = np.unique(pose_id)
    if not 2 <= int(k) <= len(ids):
        raise InputError(f"k-fold: need 2 <= k <= {len(ids)} (the number of configurations), got k = {k}")
    perm = np.random.default_rng(seed).permutation(ids)
    out = []
    for f, chunk in enumerate(np.array_split(perm, int(k))):
        val = np.isin(pose_id, chunk)
        out.append(Split("kfold", f"fold {f + 1}/{k}", ~val, val))
    return out


def blocked_splits(Q: np.ndarray, pose_id: np.ndarray, joints: Sequence[int] = (0, 1, 2), share: float = 0.2,
                   joint_names: Sequence[str] | None = None) -> list[Split]:
    """Hold out the configurations in the lowest / highest ``share`` of each joint's range (by configuration).

    A configuration's joint values are those of its first row; the threshold is the ``share`` quantile of
    the joint over the configurations, so each fold holds out about ``share`` of them. Joints the robot does not
    have (the default q1–q3 on a 2-axis positioner) are skipped; a joint index below 0 is an error.
    """
    if not 0 < share < 0.5:
        raise InputError(f"blocked splits: share must be in (0, 0.5), got {share}")
    Q, pose_id = np.asarray(Q, float), np.asarray(pose_id)
    if any(int(j) < 0 for j in joints):
        raise InputError(f"blocked splits: joint indices must be >= 0, got {list(joints)}")
    joints = [int(j) for j in joints if int(j) < Q.shape[1]]
    ids, first = np.unique(pose_id, return_index=True)
    out = []
    for j in joints:
        qj = Q[first, j]
        name = joint_names[j] if joint_names is not None else f"q{j + 1}"
        for side, held in (("low", qj <= np.quantile(qj, share)), ("high", qj >= np.quantile(qj, 1 - share))):
            val = np.isin(pose_id, ids[held])
            if 0 < val.sum() < len(val):
                out.append(Split("blocked", f"{name} {side} {int(share * 100)} %", ~val, val))
    return out


#: a ``+periodic`` candidate keeps a joint when its harmonics' block independence in the candidate's data Jacobian
#: (:func:`fgcal.records.identifiability.block_independence`) is at least this: the weakest combination of that
#: joint's harmonics has at most 100 times the variance it would have alone (variance inflation ≤ 100)
MIN_PERIODIC_INDEPENDENCE = 0.1


def periodic_joints(model: ErrorModel, robot: Robot, Q: np.ndarray, measured: np.ndarray, kind: MeasurementType,
                    weights: np.ndarray, frames: tuple[np.ndarray, np.ndarray], loss: str = "huber",
                    loss_k: float = 3.0, threshold: float = MIN_PERIODIC_INDEPENDENCE
                    ) -> tuple[tuple[int, ...], dict[str, float]]:
    """The joints of ``model``'s ``+periodic`` term the data determine beside everything else the model and the two
    frames estimate, and each joint's block independence at the exit of the joint (name -> value).

    The tracker cost is linearised at δ = 0 and ``frames`` (``T_tracker_base``, ``T_tool_probe``); each periodic
    joint's 2K columns form a block; the joint with the lowest independence below ``threshold`` is dropped and the
    rest re-evaluated, until every joint left is at or above it (a harmonic of a joint that moves over a short range
    is a constant plus a slope there: a joint offset, which ``dh`` has, and a gain; over a partial range it can also
    be close to what other joints' geometry or the compliance do)."""
    joints = list(model.periodic)
    seen: dict[str, float] = {}
    w = 2 * model.harmonics
    while joints:
        m = ErrorModel(model.kind, model.n_joints, model.compliance, model.gains, model.estimate_home, model.payload,
                       model.gravity, tuple(joints), model.orders)
        lin = linearise(m, robot, m.zero(), frames[0], frames[1], Q, measured, kind, weights, loss, loss_k)
        i0 = m.n_params - 2 * m.harmonics * len(joints)
        ind = block_independence(lin.A, [list(range(i0 + w * i, i0 + w * (i + 1))) for i in range(len(joints))])
        for j, v in zip(joints, ind, strict=True):
            seen[robot.joint_names[j]] = float(v)
        worst = int(np.argmin(ind))
        if ind[worst] >= threshold:
            break
        joints.pop(worst)
    return tuple(joints), seen


def candidate_models(candidates: Sequence[str], robot: Robot, Q: np.ndarray, what: str,
                     measured: np.ndarray | None = None, kind: MeasurementType = MeasurementType.POSE,
                     weights: np.ndarray | None = None, frames: tuple[np.ndarray, np.ndarray] | None = None,
                     loss: str = "huber", loss_k: float = 3.0) -> list[ErrorModel]:
    """The candidate error models that apply to ``robot`` and the calibration rows (Q (m, n), ``measured``), each
    once.

    A ``+compliance`` candidate is skipped when the robot has no mass model. A ``+periodic`` candidate without
    joints (every revolute joint) keeps the joints the data determine (:func:`periodic_joints` at ``frames``, the
    nominal-model fit of both frames; needs ``measured`` and ``weights``); none left: skipped. Logged (``what``
    names the caller)."""
    out: list[ErrorModel] = []
    for name in candidates:
        spec = parse_model(name)
        if spec.compliance is not False and robot.mass_model is None:
            log.info("%s: skipping %s (robot %s has no mass model)", what, name, robot.name)
            continue
        model = ErrorModel.from_name(name, robot)
        if spec.periodic is None:
            if measured is None or weights is None or frames is None:
                raise InputError(f"{what}: candidate {name!r} chooses its periodic joints from the data: give the "
                                 "measurements, weights and frames")
            joints, ind = periodic_joints(model, robot, Q, measured, kind, weights, frames, loss, loss_k)
            dropped = {k: round(v, 3) for k, v in ind.items() if robot.joint_names.index(k) not in joints}
            if dropped:
                log.info("%s: %s without %s (block independence below %s: the data do not determine their "
                         "harmonics beside the rest of the model)", what, name, dropped, MIN_PERIODIC_INDEPENDENCE)
            if not joints:
                continue
            model = ErrorModel(model.kind, model.n_joints, model.compliance, model.gains, model.estimate_home,
                               model.payload, model.gravity, joints, model.orders)
        if all(m.name != model.name for m in out):
            out.append(model)
    return out


@dataclass
class TrackerFit:
    """Result of :func:`fit_tracker`: model parameters, the two frames [m], iterations, final cost, status, and
    the cost linearised at the solution (``linearisation``: None when only the reweighted first phase of a far start
    ran, :func:`fgcal.factors.robust.robust_phases`)."""

    model: ErrorModel
    delta: np.ndarray
    T_tracker_base: np.ndarray
    T_tool_probe: np.ndarray
    iterations: int
    cost: float
    converged: bool
    robot: Robot = field(repr=False, default=None)
    linearisation: Linearisation | None = field(repr=False, default=None)


def retract(fit: TrackerFit, robot: Robot, dx: np.ndarray) -> TrackerFit:
    """``fit`` moved by a step ``dx`` = (δ step, base twist, probe twist) (right perturbations of the frames)."""
    p = fit.model.n_params
    delta = fit.delta + dx[:p]
    return TrackerFit(fit.model, delta, fit.T_tracker_base @ exp_se3(dx[p: p + 6]),
                      fit.T_tool_probe @ exp_se3(dx[p + 6:]), fit.iterations, float("nan"), fit.converged,
                      fit.model.apply(robot, delta, checked=False))


def fit_tracker(model: ErrorModel, robot: Robot, Q: np.ndarray, measured: np.ndarray, kind: MeasurementType | str,
                sigma_xyz: float, sigma_rot: float, prior_scale: float | None = 1.0, loss: str = "huber",
                loss_k: float = 3.0, T_tool_probe0: np.ndarray | None = None, max_iterations: int = 30,
                relative_tolerance: float = 1e-8, start: TrackerFit | None = None,
                first: Linearisation | None = None, near: bool = False) -> TrackerFit:
    """Dense LM on the tracker graph's cost (same residuals, robust loss, prior on δ; the gauge is left to
    the damping and the minimum-norm step: it changes no prediction).

    Starts from ``start`` (a fit of the same model, e.g. on all data: a warm start for the folds) or from a
    nominal-model :func:`fit_frames`. Stops when a step, or the Gauss–Newton model's predicted decrease, is
    below ``relative_tolerance`` of the cost; the linearisation at the solution is kept in the result. ``kind``: a
    :class:`MeasurementType` or its spelling. Robust Jacobian (:mod:`fgcal.factors.robust`): the reweighted one
    first when most residuals are outliers at the start, then the gradient-exact one; ``near`` (or ``first``): the
    start is near the minimum (a fold from the full fit), the gradient-exact one only.
    """
    kind = get_measurement_type(kind)
    Q, M = check_measurements(Q, measured, kind, robot.n_joints)
    w = whitening(kind, sigma_xyz, sigma_rot)
    p = model.n_params
    if start is not None:
        delta, Xb, Xt = start.delta.copy(), start.T_tracker_base, start.T_tool_probe
    else:
        ff = fit_frames(robot, Q, M, kind, sigma_xyz, sigma_rot, None, T_tool_probe0, loss=loss, loss_k=loss_k)
        delta, Xb, Xt = model.zero(), ff.T_tracker_base, ff.T_tool_probe
    prior_w = 1.0 / model.prior_sigmas(robot, prior_scale) if prior_scale is not None else np.zeros(p)

    delta, Xb, Xt, iterations, cost, converged, lin = dense_lm(model, robot, Q, M, kind, w, loss, loss_k, prior_w,
                                                              delta, Xb, Xt, max_iterations, relative_tolerance,
                                                              first, near)
    return TrackerFit(model, delta, Xb, Xt, iterations, cost, converged, model.apply(robot, delta, checked=False), lin)


def jacobian_rank_cond(fit: TrackerFit, robot: Robot, Q: np.ndarray, measured: np.ndarray, kind: MeasurementType,
                       sigma_xyz: float, sigma_rot: float, rcond: float = 1e-10) -> tuple[int, int, float]:
    """(free parameters p + 12 − gauge, numerical rank, condition number) of the column-normalised data
    Jacobian at ``fit`` (no prior)."""
    w = whitening(kind, sigma_xyz, sigma_rot)
    _, J = model_tracker_residual(fit.model, robot, fit.delta, Q, fit.T_tracker_base, fit.T_tool_probe, measured,
                                  kind, w, jacobians=True, joint_jacobian=False)
    A = np.concatenate([J["delta"], J["base"], J["probe"]], axis=1)
    return (fit.model.n_params + 12 - fit.model.gauge(robot, fit.delta).count, *rank_cond(A, rcond))


def rank_cond(A: np.ndarray, rcond: float = 1e-10) -> tuple[int, float]:
    """(numerical rank, condition number on that rank) of the column-normalised matrix ``A``."""
    norms = np.linalg.norm(A, axis=0)
    s = np.linalg.svd(A / np.where(norms > 0, norms, 1.0), compute_uv=False)
    rank = int(np.sum(s > rcond * s[0]))
    return rank, float(s[0] / s[rank - 1])


@dataclass(frozen=True)
class FoldFit:
    """How :func:`select_model` re-fits a fold from the fit on all rows (warm start): ``relative_tolerance`` of
    :func:`fit_tracker` (its three stopping tests: the Gauss–Newton model's predicted decrease, a damped step's
    predicted decrease, an accepted step's decrease, each against this fraction of the cost); ``reuse_start``: the
    first step from the full fit's linearisation restricted to the fold's rows (the same numbers as linearising the
    fold there, without the work)."""

    relative_tolerance: float = 1e-8
    reuse_start: bool = True


#: the folds' rule: near the full fit the reweighted (Huber) Gauss–Newton model predicts decreases the cost does
#: not show, so the 1e-8 gain test was reached only after λ had been raised several times (2-7 linearisations and
#: 6-15 cost evaluations per fold); the folds stop at the warm-start tolerance instead (``WARM_START_TOLERANCE``,
#: 1e-6 of the cost, as the tracker graph's warm start and the fast CV). Tracker B: every fold score within
#: 8e-4 mm of the 1e-8 rule's, the blocked means within 4e-4 mm, the same choices (docs/speed.md)
FOLD_FIT = FoldFit(relative_tolerance=WARM_START_TOLERANCE)


def fold_fit(model: ErrorModel, robot: Robot, Q: np.ndarray, M: np.ndarray, kind: MeasurementType,
             sig: tuple[float, float], prior_scale: float | None, loss: str, loss_k: float, start: TrackerFit,
             rows: np.ndarray, rule: FoldFit | None = None) -> TrackerFit:
    """The fit of ``model`` on the calibration ``rows`` (boolean mask over Q, M) of a fold, warm-started from
    ``start`` (the fit on all rows; its :class:`Linearisation` is used when it has one), stopped by ``rule``
    (default :data:`FOLD_FIT`)."""
    rule = FOLD_FIT if rule is None else rule
    first = None
    if rule.reuse_start and start.linearisation is not None:
        sel = np.repeat(rows, start.linearisation.d)
        first = Linearisation(start.linearisation.e[sel], start.linearisation.A[sel], start.linearisation.d)
    return fit_tracker(model, robot, Q[rows], M[rows], kind, *sig, prior_scale, loss, loss_k, start=start,
                       relative_tolerance=rule.relative_tolerance, first=first, near=True)


def _kind_scores(fits_errors: list[tuple[float, np.ndarray]]) -> dict:
    """``{mean_mm, se_mm, rms_mm, max_mm, folds_mm}`` of one split kind from each fold's (mean, errors) [mm]."""
    means = [m for m, _ in fits_errors]
    e = np.concatenate([x for _, x in fits_errors])
    return {"mean_mm": float(np.mean(means)),
            "se_mm": float(np.std(means, ddof=1) / np.sqrt(len(means))) if len(means) > 1 else 0.0,
            "rms_mm": float(np.sqrt(np.mean(e**2))), "max_mm": float(e.max()), "folds_mm": [float(x) for x in means]}


def pick(rows: list[dict], key: Callable[[dict], float], metric: str = "mean_mm", se: str = "se_mm",
         paired: bool = True) -> tuple[dict, dict]:
    """(best row by blocked ``metric``, the row chosen by the one-standard-error rule with ``key`` as 'smallest').

    ``paired``: a row is within reach of the best when its blocked mean exceeds the best's by at most the standard
    error of their per-fold difference (``folds_mm``: the same blocked folds for every row); else by at most the
    best row's own standard error over the folds (the rule before issue 18, still the camera selection's).
    """
    best = min(rows, key=lambda r: r["blocked"][metric])
    if paired:
        ref = np.asarray(best["blocked"]["folds_mm"], float)

        def reach(r: dict) -> float:
            d = np.asarray(r["blocked"]["folds_mm"], float) - ref
            return float(np.std(d, ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0
    else:
        def reach(r: dict) -> float:
            return best["blocked"][se]
    ok = [r for r in rows if r["blocked"][metric] - best["blocked"][metric] <= reach(r)]
    if paired:   # ties in ``key`` go to the earlier row (the candidates' order: the simpler first)
        return best, min(ok, key=key)
    return best, min(ok, key=lambda r: (key(r), r["blocked"][metric]))


def _pick(rows: list[dict], key: Callable[[dict], float], metric: str = "mean_mm", se: str = "se_mm"
          ) -> tuple[dict, dict]:
    """:func:`pick` with the unpaired reach (the camera model selection's rule)."""
    return pick(rows, key, metric, se, paired=False)


def selection_reason(best: dict, chosen: dict, rbest: dict, rchosen: dict) -> str:
    """Why the rule chose ``chosen`` (model) and ``rchosen`` (its prior scale), in one sentence."""
    b, c = best["blocked"], chosen["blocked"]
    return (f"{chosen['model']}: the fewest free parameters ({chosen['free_parameters']}) among the models whose "
            "blocked-CV mean error is within one paired standard error of the best ("
            + (f"it is the best: {b['mean_mm']:.3f} mm)" if best is chosen else
               f"{best['model']}: {b['mean_mm']:.3f} mm; {chosen['model']}: {c['mean_mm']:.3f} mm)")
            + f"; prior scale {rchosen['prior_scale']}: the strongest prior within one paired standard error of the "
              f"best scale ({rbest['prior_scale']}: {rbest['blocked']['mean_mm']:.3f} mm; "
              f"{rchosen['prior_scale']}: {rchosen['blocked']['mean_mm']:.3f} mm)")


@dataclass(frozen=True)
class _RowContext:
    """What every row of a tracker selection needs (sent to the workers once)."""

    robot: Robot
    Q: np.ndarray
    M: np.ndarray
    kind: MeasurementType
    sig: tuple[float, float]
    splits: tuple[Split, ...]
    loss: str
    loss_k: float
    T_tool_probe0: np.ndarray | None
    #: the nominal-model fit of both frames on all rows (:func:`fit_frames`), every row's start: the same for all
    frames: tuple[np.ndarray, np.ndarray] | None = None


def _full_task(c: _RowContext, item: tuple[ErrorModel, float | None]) -> tuple[dict, TrackerFit]:
    """A row's fit on all rows (from the nominal-model frames, as every row: a start from another row's fit would
    change where the reweighted LM stops), linearised at its solution, and the row's head: free parameters, rank and
    condition number of the data Jacobian."""
    model, scale = item
    start = None if c.frames is None else TrackerFit(model, model.zero(), *c.frames, 0, float("nan"), False)
    full = fit_tracker(model, c.robot, c.Q, c.M, c.kind, *c.sig, scale, c.loss, c.loss_k, c.T_tool_probe0,
                       start=start)
    free, rank, cond = jacobian_rank_cond(full, c.robot, c.Q, c.M, c.kind, *c.sig)
    if full.linearisation is None and FOLD_FIT.reuse_start:   # it stopped after a step: linearise there once
        full.linearisation = linearise(model, c.robot, full.delta, full.T_tracker_base, full.T_tool_probe, c.Q, c.M,
                                       c.kind, whitening(c.kind, *c.sig), c.loss, c.loss_k)
    return {"model": model.name, "prior_scale": scale, "free_parameters": free, "rank": rank, "cond": cond}, full


def _folds_task(c: _RowContext, head: tuple[dict, TrackerFit], scale: float | None, kind: str) -> dict:
    """The scores of one split kind (``kfold`` / ``blocked``) of a row: every fold of that kind re-fitted from the
    row's full fit (``head``: :func:`_full_task`'s value; :func:`fold_fit`) and validated on its held-out rows."""
    full = head[1]
    out = []
    for sp in (s for s in c.splits if s.kind == kind):
        fit = fold_fit(full.model, c.robot, c.Q, c.M, c.kind, c.sig, scale, c.loss, c.loss_k, full, sp.calibration)
        ev = evaluate(fit.robot, fit.T_tracker_base, fit.T_tool_probe, c.Q[sp.validation], c.M[sp.validation],
                      c.kind)
        out.append((ev["position_mean_mm"], ev["position_errors_mm"]))
    return _kind_scores(out)


def select_model(robot: Robot, Q: np.ndarray, measured: np.ndarray, pose_id: np.ndarray,
                 kind: MeasurementType | str = MeasurementType.POSE,
                 sigma_xyz: float = NOISE_DEFAULTS.tracker_whitening_xyz_m,
                 sigma_rot: float = NOISE_DEFAULTS.tracker_whitening_rot_rad,
                 candidates: Sequence[str] = DEFAULT_CANDIDATES,
                 prior_scales: Sequence[float | None] = DEFAULT_PRIOR_SCALES, k: int = 5, seed: int = 0,
                 blocked_joints: Sequence[int] = (0, 1, 2), blocked_share: float = 0.2, loss: str = "huber",
                 loss_k: float = 3.0, T_tool_probe0: np.ndarray | None = None,
                 progress: Callable[[str], None] | None = None, client: Any = None) -> SelectionResult:
    """Cross-validate candidate error models on tracker data and pick one (module docstring: the rule).

    Candidates needing a mass model (``+compliance``) are skipped, with a log message, when the robot has none.
    Each (model, prior scale) row's fit on all rows and its folds of each split kind are tasks (``client``: on it;
    default: the enclosing :func:`fgcal.solvers.core.parallel.using`'s; None: here, in order; the same table either
    way); ``progress``: ``f("3 of 27 fits / folds")`` as tasks finish. ``kind``: a :class:`MeasurementType` or its
    spelling.
    """
    t0 = time.perf_counter()
    kind = get_measurement_type(kind)
    Q, M = check_measurements(Q, measured, kind, robot.n_joints)
    pose_id = np.asarray(pose_id)
    if pose_id.shape != (len(Q),):
        raise InputError(f"pose_id must have shape ({len(Q)},), got {pose_id.shape}")
    splits = grouped_kfold(pose_id, k, seed) + blocked_splits(Q, pose_id, blocked_joints, blocked_share,
                                                             robot.joint_names)
    sig = (sigma_xyz, sigma_rot)
    # the nominal-model frames: every row's start (fit_tracker's own cold start, computed once) and where the
    # periodic joints are judged
    ff = fit_frames(robot, Q, M, kind, sigma_xyz, sigma_rot, None, T_tool_probe0, loss=loss, loss_k=loss_k)
    frames = (ff.T_tracker_base, ff.T_tool_probe)
    models = candidate_models(candidates, robot, Q, "select_model", M, kind, whitening(kind, sigma_xyz, sigma_rot),
                              frames, loss, loss_k)
    if not models:
        raise InputError("select_model: no candidate model applies to this robot")

    ctx = _RowContext(robot, Q, M, kind, sig, tuple(splits), loss, loss_k, T_tool_probe0, frames)

    kinds = [k for k in SPLIT_KINDS if any(sp.kind == k for sp in splits)]

    def rows_of(items: list[tuple[ErrorModel, float | None]]) -> list[dict]:
        """The table rows of (model, prior scale) pairs (in order): one graph of tasks
        (:func:`fgcal.solvers.core.parallel.run_graph`) — each row's fit on all rows, and after it one task per split
        kind (its folds, warm-started from that fit), so a row's folds start as soon as its fit is there while other
        rows' fits run on the other workers, and no worker waits for the slowest fit of a stage; the blocked folds
        (about twice the k folds' work) before the k folds, the fits before both (the same numbers serial or on a
        cluster)."""
        names = [f"{m.name} (prior scale {s})" for m, s in items]
        tasks: list[parallel.Task] = []
        for (m, s), name in zip(items, names, strict=True):
            tasks.append(parallel.Task(name, _full_task, ((m, s),), 3))
            full = parallel.After(len(tasks) - 1)
            tasks += [parallel.Task(f"{name}: {k} folds", _folds_task, (full, s, k), 1 + (k == "blocked"))
                      for k in kinds]
        say = None if progress is None else (lambda _stage, done, total: progress(f"{done} of {total} fits / folds"))
        values = parallel.run_graph(tasks, shared=(ctx,), client=client, stage="select-model", progress=say)
        step = 1 + len(kinds)
        return [{**values[i * step][0], **dict(zip(kinds, values[i * step + 1:(i + 1) * step], strict=True))}
                for i in range(len(items))]

    rows = rows_of([(m, 1.0) for m in models])
    best, chosen = pick(rows, key=lambda r: r["free_parameters"])
    cm = next(m for m in models if m.name == chosen["model"])
    ridge = [chosen] + rows_of([(cm, s) for s in prior_scales if s != 1.0 and cm.n_params])
    rows += ridge[1:]
    rbest, rchosen = pick(ridge, key=lambda r: np.inf if r["prior_scale"] is None else r["prior_scale"])
    reason = selection_reason(best, chosen, rbest, rchosen)
    return SelectionResult.of_rows(rows, chosen["model"], rchosen["prior_scale"], reason,
                           {s.kind: [x.name for x in splits if x.kind == s.kind] for s in splits},
                           {"total_s": time.perf_counter() - t0, "folds": len(splits)})


def one_standard_error(scores: np.ndarray) -> tuple[int, int, np.ndarray, np.ndarray]:
    """The paired one-standard-error rule on ``scores`` (n_candidates, n_samples), candidates ordered strongest
    first: (index of the best mean, index of the first candidate whose mean exceeds the best by at most the
    standard error of its paired difference, means, those standard errors)."""
    mean = scores.mean(axis=1)
    best = int(np.argmin(mean))
    se = (scores - scores[best]).std(axis=1, ddof=1) / np.sqrt(scores.shape[1])
    return best, int(np.flatnonzero(mean - mean[best] <= se)[0]), mean, se


__all__ = ["DEFAULT_CANDIDATES", "DEFAULT_PRIOR_SCALES", "Linearisation", "MIN_PERIODIC_INDEPENDENCE",
           "PERIODIC_CANDIDATES", "SelectionResult", "Split", "TrackerFit", "blocked_splits", "candidate_models",
           "fit_tracker", "grouped_kfold", "jacobian_rank_cond", "linearise", "normal_equations", "one_standard_error",
           "periodic_joints", "pick", "rank_cond", "retract", "select_model", "selection_markdown", "selection_reason"]
