"""Outlier rejection around the joint graph: what real calibration pipelines do, chosen by measurement.

Three stages (docs/reliability-solvers.md has the study that chose them and their defaults):

1. **gating by the initial solution**: every corner whose residual under the per-image PnP pose of the
   staged solution exceeds ``max(gate_min_px, gate_k · s_kind · σ)`` is left out before the graph sees it
   (σ: the corner's own sigma; s_kind: the robust scale, 1.4826 · median, of ``|r| / σ`` over the corners of its
   feature kind — edge, subpix fallback, saddle, declared —, :func:`kind_scales`);
2. **refit**: after the robust (Huber) solve, corners beyond ``refit_k · s_kind · σ`` of the graph's own
   residuals are left out and the graph is solved again from its solution (a hard-redescending last
   stage; ``final_loss="cauchy"`` uses a Cauchy loss instead, graduated from the Huber solution).
   Each kind judged by its own scale: a clean set loses < 1 % of its corners (one px threshold for a mix of
   0.035 px edge corners and 0.5 px subpix fallbacks dropped 27 % of the demo's corners before);
3. **marker-level rejection**: a marker that keeps fewer than ``marker_min_corners`` of its corners is
   dropped as a whole (one bad corner usually means a mis-detected marker).

A left-out corner keeps its place in the problem with a weight of zero (its sigma becomes
:data:`DROPPED_SIGMA_PX`), so residual tables still list it; every dropped corner and marker is counted, with
its reason, into ``result.skipped`` and ``result.metrics["outliers"]``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np

from fgcal.errors import InputError
from fgcal.factors.robust import Loss, parse_loss
from fgcal.kinematics.setup import MeasurementType
from fgcal.records.outlier_summary import OutlierSummary
from fgcal.records.problem import VisionProblem
from fgcal.solvers.core import rounds
from fgcal.vision.observations import DROPPED_SIGMA_PX, ImageCorners  # noqa: F401 - DROPPED_SIGMA_PX re-exported

log = logging.getLogger(__name__)

#: MAD -> standard deviation of a normal distribution
_MAD = 1.4826


@dataclass(frozen=True)
class OutlierOptions:
    """Settings of the outlier stages around the graph (None / 0 switches a stage off).

    Attributes:
        gate_k, gate_min_px: gating by the initial (staged PnP) solution: corners beyond
            ``max(gate_min_px, gate_k · robust σ)`` [px] are left out before the graph.
        refit_k: after the robust solve, corners beyond ``refit_k`` robust sigmas of the graph's
            residuals are left out and the graph solved again (None: no refit).
        final_loss: loss of the refit solve (a :class:`~fgcal.factors.robust.Loss`; Cauchy: graduated from the
            Huber solution, for what the refit threshold let through; none: plain least squares on what the refit
            kept).
        marker_min_corners: a marker keeping fewer corners than this is dropped whole (0: never, the
            default: with independent corner outliers it threw good corners away, docs/reliability-solvers.md).
        refit_cv: the graph chooses the refit threshold by grouped cross-validation on the calibration part
            (``refit_k`` the baseline, no refit, a looser one; :func:`fgcal.solvers.core.choices.
            choose_refit_threshold`: the camera graph, the hand-eye-only graph and the tracker graph); False:
            ``refit_k`` as given.
    """

    gate_k: float | None = 8.0
    gate_min_px: float = 3.0
    refit_k: float | None = 4.0
    final_loss: Loss = Loss.HUBER
    marker_min_corners: int = 0
    refit_cv: bool = True

    def __post_init__(self) -> None:
        for name in ("gate_k", "refit_k"):
            v = getattr(self, name)
            if v is not None and not float(v) > 0:
                raise InputError(f"OutlierOptions.{name} must be > 0 or None, got {v!r}")
        if not float(self.gate_min_px) >= 0:
            raise InputError(f"OutlierOptions.gate_min_px must be >= 0, got {self.gate_min_px!r}")
        object.__setattr__(self, "final_loss", parse_loss(self.final_loss, "OutlierOptions.final_loss"))
        if not 0 <= int(self.marker_min_corners) <= 4:
            raise InputError(f"OutlierOptions.marker_min_corners must be 0..4, got {self.marker_min_corners!r}")


@dataclass
class Rejections:
    """Corners and markers left out so far: counts by stage, and (item, reason) pairs for ``skipped``."""

    corners: dict[str, int]
    markers: int
    skipped: list[tuple[str, str]]
    images: int = 0          # whole images left out (hand-eye only: a reported tool pose the camera contradicts)
    #: hand-eye only: the images left out, as (name, T_base_tool, ids, corners, is_calibration), to put back
    dropped: list[tuple] = field(default_factory=list)
    images_kept: int = 0     # image rejections undone: leaving them out did not predict the others better (CV)
    image_cv: dict = field(default_factory=dict)     # the numbers of that check [px]

    def summary(self) -> OutlierSummary:
        """The counts as the result records them (``metrics["outliers"]``)."""
        return OutlierSummary(dict(self.corners), int(self.markers), int(self.images_kept), dict(self.image_cv),
                              int(self.images))

    def to_dict(self) -> dict:
        return self.summary().to_dict()

    def total(self) -> int:
        return sum(self.corners.values()) + self.markers + self.images


def robust_sigma(norms: np.ndarray) -> float:
    """1.4826 · median(|r|) of residual lengths [px] (0 when there are none)."""
    norms = np.asarray(norms, float)
    norms = norms[np.isfinite(norms)]
    return float(_MAD * np.median(norms)) if len(norms) else 0.0


def residual_lookup(residuals) -> dict[str, dict[tuple[int, int], float]]:  # noqa: ANN001 - Residuals
    """image name -> {(marker id, corner): residual length [px]} of a residual table."""
    out: dict[str, dict[tuple[int, int], float]] = {}
    for name, mid, c, n in zip(residuals.image, residuals.marker_id, residuals.corner, residuals.norm, strict=True):
        out.setdefault(str(name), {})[(int(mid), int(c))] = float(n)
    return out


def kind_scales(problem: VisionProblem, lookup: dict[str, dict[tuple[int, int], float]]) -> dict[str, float]:
    """Robust scale (:func:`robust_sigma`) of the whitened residual lengths ``|r| / σ`` of each feature kind
    (:data:`fgcal.vision.observations.FEATURE_KINDS`) over the calibration images: how far each kind's corners are
    from the fit in units of their own declared sigma. Each kind is judged by its own scale, so a few
    noisy fallback corners are not judged by the many precise edge corners (or the reverse)."""
    z: dict[str, list[float]] = {}
    for i in problem.images_of(calibration=True):
        res = lookup.get(problem.image_names[i])
        if not res:
            continue
        o = problem.observations[i]
        for m, kind, sig in zip(o.marker_ids, o.kinds(), o.sigma_px, strict=True):
            for c, s in enumerate(sig):
                r = res.get((int(m), c))
                if r is not None and s < DROPPED_SIGMA_PX:
                    z.setdefault(str(kind), []).append(r / s)
    return {k: robust_sigma(np.asarray(v)) for k, v in z.items()}


def reject(problem: VisionProblem, lookup: dict[str, dict[tuple[int, int], float]], k_sigma: float,
           floor_px: float, stage: str, marker_min_corners: int, rejections: Rejections) -> VisionProblem:
    """A copy of ``problem`` where the calibration corners with a residual above ``max(floor_px, k_sigma · s ·
    σ)`` (s: their kind's :func:`kind_scales`, σ: the corner's own sigma) have zero weight, and markers left with
    fewer than ``marker_min_corners`` usable corners are removed."""
    scales = kind_scales(problem, lookup)
    log.info("%s: corners beyond %g x their kind's robust scale (%s) are left out", stage, k_sigma,
             ", ".join(f"{k} {v:.2f} sigma" for k, v in sorted(scales.items())))
    obs = list(problem.observations)
    for i in problem.images_of(calibration=True):
        name = problem.image_names[i]
        if name in lookup:
            o = obs[i]
            scale = np.array([scales.get(str(k), 0.0) for k in o.kinds()])[:, None]
            limit = np.maximum(floor_px, k_sigma * scale * o.sigma_px)
            obs[i] = reject_image(o, lookup[name], limit, name, stage, marker_min_corners, rejections)
    return replace(problem, observations=obs)


def reject_image(o: ImageCorners, residual_px: dict[tuple[int, int], float], threshold_px: float | np.ndarray,
                 name: str, stage: str, marker_min_corners: int, rejections: Rejections) -> ImageCorners:
    """One image of :func:`reject`: ``residual_px`` maps (marker id, corner) to a residual length [px];
    ``threshold_px``: one threshold, or one per corner (shape of ``o.sigma_px``)."""
    r = np.array([[residual_px.get((int(m), c), 0.0) for c in range(o.corners_px.shape[1])]
                  for m in o.marker_ids]).reshape(o.sigma_px.shape)
    limit = np.broadcast_to(np.asarray(threshold_px, float), o.sigma_px.shape)
    bad = (r > limit) & (o.sigma_px < DROPPED_SIGMA_PX)
    if bad.any():
        rejections.corners[stage] = rejections.corners.get(stage, 0) + int(bad.sum())
        lo, hi = float(limit[bad].min()), float(limit[bad].max())
        where = f"{lo:.2f} px" if np.isclose(lo, hi) else f"their thresholds ({lo:.2f}–{hi:.2f} px)"
        rejections.skipped.append((name, f"{int(bad.sum())} corner(s) beyond {where} ({stage}) left out"))
    sigma = np.where(bad, DROPPED_SIGMA_PX, o.sigma_px)
    return _drop_markers(o.with_sigma(sigma), name, marker_min_corners, rejections)


def _drop_markers(o: ImageCorners, name: str, min_corners: int, rejections: Rejections) -> ImageCorners:
    if min_corners <= 0 or o.corners_px.shape[1] == 1:
        return o
    keep = (o.sigma_px < DROPPED_SIGMA_PX).sum(axis=1) >= min_corners
    if keep.all():
        return o
    rejections.markers += int((~keep).sum())
    rejections.skipped.append((name, f"marker(s) {o.marker_ids[~keep].tolist()} with fewer than {min_corners} "
                                     "consistent corners dropped"))
    if not keep.any():      # the image keeps its zero-weight markers so that it stays in the problem
        return o.with_sigma(np.full_like(o.sigma_px, DROPPED_SIGMA_PX))
    return o.select(keep)


def gate_by_initial(problem: VisionProblem, staged, opts: OutlierOptions,  # noqa: ANN001 - CalibrationResult
                    rejections: Rejections) -> VisionProblem:
    """Stage 1: leave out corners the staged solution's per-image PnP poses do not explain: beyond
    ``max(gate_min_px, gate_k · s · σ)`` (s: the corner kind's robust scale of ``|r| / σ``, σ: the corner's sigma)."""
    if opts.gate_k is None or staged is None or staged.residuals is None or not len(staged.residuals.du):
        return problem
    return reject(problem, residual_lookup(staged.residuals), opts.gate_k, opts.gate_min_px, "initial gate",
                  opts.marker_min_corners, rejections)


def solve_graph_robust(problem: VisionProblem, graph_opts, init: dict, staged,  # noqa: ANN001
                       opts: OutlierOptions, progress=None):  # noqa: ANN001
    """The graph with the outlier stages of :class:`OutlierOptions` around it (see module doc).

    ``staged`` is the staged result of ``problem`` (its PnP residuals gate stage 1; None: no gating). Returns
    the final :class:`~fgcal.records.result.CalibrationResult` and the problem it was solved on (with the
    rejected corners at zero weight). The result keeps what its refit acted on (:class:`RefitStart`, private), so
    that another refit threshold costs one solve (:func:`refit`, the threshold's cross-validation
    :func:`fgcal.solvers.core.choices.choose_refit`).
    """
    from fgcal.solvers.camera.graph import solve_graph

    rej = Rejections({}, 0, [])
    problem = gate_by_initial(problem, staged, opts, rej)
    with rounds.deferred_covariance():      # the covariance of the final solve only
        robust = solve_graph(problem, graph_opts, init, progress=progress)
        result, problem = refit(RefitStart(problem, rej, robust, graph_opts, opts, progress), opts.refit_k)
    rounds.finish_covariance(result)
    return result, problem


@dataclass(frozen=True)
class RefitStart:
    """What the refit stage of :func:`solve_graph_robust` acts on: the gated problem, the rejections so far, the
    robust (Huber) solve on it, its graph and outlier options and the progress callback."""

    problem: VisionProblem
    rejections: Rejections
    robust: object              # CalibrationResult
    graph_opts: object          # GraphOptions
    opts: OutlierOptions
    progress: object = None


def refit_rejections(start: RefitStart, k: float | None) -> tuple[VisionProblem, Rejections]:
    """The problem with the refit stage's rejections at ``k`` robust sigmas (None: none) and all rejections so far
    (a copy: ``start`` is not changed)."""
    rej = Rejections(dict(start.rejections.corners), start.rejections.markers, list(start.rejections.skipped))
    res = start.robust.residuals
    if k is None or res is None or not len(res.du):
        return start.problem, rej
    return reject(start.problem, residual_lookup(res), k, 0.0, "refit", start.opts.marker_min_corners, rej), rej


def refit(start: RefitStart, k: float | None, rejected: tuple[VisionProblem, Rejections] | None = None):  # noqa: ANN201
    """Stage 2 of :func:`solve_graph_robust` at ``k`` robust sigmas (None: no refit): corners beyond it left out
    and the graph solved again from the robust solution — unless nothing more was left out and the refit loss is
    the robust one (then the robust solve is the result). ``rejected``: :func:`refit_rejections` of the same ``k``,
    if already made. Returns (result, problem); the result's ``skipped``, ``metrics["outliers"]`` and
    ``options["outliers"]`` (with this ``k``) tell its rejections."""
    from fgcal.solvers.camera.graph import solution, solve_graph

    problem, rej = rejected or refit_rejections(start, k)
    result, graph_opts, opts = start.robust, start.graph_opts, start.opts
    if k is not None and (rej.total() > start.rejections.total() or opts.final_loss != graph_opts.loss):
        final = replace(graph_opts, loss=opts.final_loss)
        # built at the robust solve's values as before; LM starts at its full solution (incl. δ, joints)
        begin = solution(result) if result.status == "converged" else None
        result = solve_graph(problem, final, initial_values(result), progress=start.progress, start=begin)
    if result is not start.robust or result.solve_state.refit_start is None:   # the robust solve: finished once
        result.skipped = list(result.skipped) + rej.skipped
        result.set_outliers(rej.summary())
    result.note_options(outliers={**{f: getattr(opts, f) for f in opts.__dataclass_fields__}, "refit_k": k})
    result.solve_state.refit_start = start      # another threshold from the same robust solve
    return result, problem


def initial_values(result) -> dict:  # noqa: ANN001 - CalibrationResult
    """Init values for :func:`fgcal.solvers.camera.graph.solve_graph` from a graph result (warm start)."""
    init = {"twists": result.robot.twists, "markers": dict(result.marker_map.T_target_marker), **result.transforms}
    from fgcal.factors import keys as K
    from fgcal.solvers.core.noise import kept_values

    try:
        values = kept_values(result)
    except InputError:          # a result without its solved values (e.g. loaded from disk)
        values = None
    if values is not None and values.exists(K.MARKER_CORNER_SCALE):
        init["marker_corner_scale"] = float(values.atVector(K.MARKER_CORNER_SCALE)[0])
    if values is not None and values.exists(K.MODEL_PARAMS):
        # the error model's δ with the hand-eye it was solved with: the refit graph's gauge factor pins the gauge
        # at these initial values, so δ at the nominal robot beside the solved hand-eye would be an inconsistent
        # anchor
        init["delta"] = values.atVector(K.MODEL_PARAMS)
    if result.camera is not None:
        from fgcal.factors.projection import intrinsics_vector

        init["intrinsics"] = intrinsics_vector(result.camera)
    return init


# ---------------------------------------------------------------------------------------------------------
# the hand-eye-only graph: corners and robot-reported tool poses

def point_problem(p):  # noqa: ANN001, ANN201 - HandEyeProblem
    """``p`` with every marker corner as its own point feature (id ``4 · marker + corner``), so that single
    corners can be left out; a saddle-corner target (one point per feature) is returned unchanged."""
    from fgcal.vision.targets import MarkerMap

    mm = p.marker_map
    if mm.points_per_feature == 1:
        return p
    local = mm.feature_points_local()
    poses = {}
    for i, T in mm.T_target_marker.items():
        for c in range(len(local)):
            Tc = T.copy()
            Tc[:3, 3] = T[:3, :3] @ local[c] + T[:3, 3]
            poses[4 * i + c] = Tc
    points = MarkerMap(mm.dictionary, mm.marker_length, poses, 4 * mm.reference_marker, points_local=np.zeros((1, 3)),
                       rigid=True)
    ids = [np.repeat(4 * np.asarray(k, int), 4) + np.tile(np.arange(4), len(k)) for k in p.marker_ids]
    corners = [np.asarray(c, float).reshape(-1, 1, 2) for c in p.corners_px]
    return replace(p, marker_map=points, marker_ids=ids, corners_px=corners)


def _keep_points(p, bad: dict[int, np.ndarray]):  # noqa: ANN001, ANN202 - HandEyeProblem
    """``p`` (point features) without the points ``bad[i]`` (bool per point) of image i."""
    ids, corners = list(p.marker_ids), list(p.corners_px)
    for i, b in bad.items():
        ids[i], corners[i] = ids[i][~b], corners[i][~b]
    return replace(p, marker_ids=ids, corners_px=corners)


def _drop_images(p, drop: np.ndarray, rej: Rejections):  # noqa: ANN001, ANN202 - HandEyeProblem
    rej.dropped += [(p.image_names[i], p.T_base_tool[i], p.marker_ids[i], p.corners_px[i], bool(p.is_calibration[i]),
                     p.pose_id[i]) for i in np.flatnonzero(drop)]
    return _select_images(p, np.flatnonzero(~drop))


def _select_images(p, idx: np.ndarray):  # noqa: ANN001, ANN202 - HandEyeProblem
    """``p`` with only the images ``idx``, in that order."""
    return replace(p, image_names=[p.image_names[i] for i in idx], T_base_tool=p.T_base_tool[idx],
                   marker_ids=[p.marker_ids[i] for i in idx], corners_px=[p.corners_px[i] for i in idx],
                   is_calibration=p.is_calibration[idx], pose_id=p.pose_id[idx])


def _gate_points(p, residuals, threshold_px: float, stage: str, rej: Rejections):  # noqa: ANN001, ANN202
    """Leave out the calibration points whose residual (a table of ``p``'s images) exceeds the threshold."""
    lookup = residual_lookup(residuals)
    bad = {}
    for i in p.indices(calibration=True):
        name = p.image_names[i]
        if name not in lookup:
            continue
        r = np.array([lookup[name].get((int(f), 0), 0.0) for f in p.marker_ids[i]])
        if (r > threshold_px).any():
            bad[i] = r > threshold_px
            rej.corners[stage] = rej.corners.get(stage, 0) + int(bad[i].sum())
            rej.skipped.append((name, f"{int(bad[i].sum())} corner(s) beyond {threshold_px:.2f} px ({stage}) left out"))
    return _keep_points(p, bad)


def _gate_tool_poses(p, X_b: np.ndarray, X_t: np.ndarray, consistency, k: float, stage: str,  # noqa: ANN001
                     rej: Rejections, pnp=None):  # noqa: ANN001, ANN202
    """Leave out the calibration images whose reported tool pose disagrees with the camera (PnP + hand-eye)
    by more than ``k`` robust sigmas in position or in rotation. ``pnp(p) -> (T_cam_target, positions in the
    calibration images used)`` (None: :func:`~fgcal.solvers.camera.staged.pnp_per_image` of the calibration
    images; the hand-eye path passes its memoised one)."""
    from fgcal.solvers.camera.staged import pnp_per_image

    cal = p.indices(calibration=True)
    if pnp is not None:
        T_ct, used = pnp(p)
    else:
        T_ct, used, _ = pnp_per_image([p.image_names[i] for i in cal], [p.marker_ids[i] for i in cal],
                                      [p.corners_px[i] for i in cal], p.marker_map, p.camera, [])
    used = cal[used]
    if len(used) < 4:
        return p
    dp, dr = consistency(p.setup, p.T_base_tool[used], T_ct, X_b, X_t)
    tp, tr = k * robust_sigma(dp), k * robust_sigma(dr)
    bad = (dp > tp) | (dr > tr)
    drop = np.zeros(len(p.image_names), bool)
    drop[used[bad]] = True
    if len(used) - int(bad.sum()) < 3:
        return p
    rej.images += int(bad.sum())
    for i, a, b in zip(used[bad], dp[bad], dr[bad], strict=True):
        rej.skipped.append((p.image_names[i], f"reported tool pose {a:.2f} mm / {b:.3f} deg from the camera's "
                                              f"(beyond {tp:.2f} mm / {tr:.3f} deg, {stage}) left out"))
    return _drop_images(p, drop, rej)


def _restore_images(p, dropped: list[tuple], order: list[str]):  # noqa: ANN001, ANN202 - HandEyeProblem
    """``p`` with the images of ``Rejections.dropped`` put back, all in their ``order`` (the original problem's
    image order: the CV folds are drawn by position)."""
    if not dropped:
        return p
    names, T, ids, corners, cal, pose = zip(*dropped, strict=True)
    q = replace(p, image_names=list(p.image_names) + list(names),
                T_base_tool=np.concatenate([p.T_base_tool, np.stack(T)]),
                marker_ids=list(p.marker_ids) + list(ids), corners_px=list(p.corners_px) + list(corners),
                is_calibration=np.concatenate([p.is_calibration, np.array(cal, bool)]),
                pose_id=np.concatenate([p.pose_id, np.asarray(pose)]))
    rank = {n: k for k, n in enumerate(order)}
    return _select_images(q, np.argsort([rank[n] for n in q.image_names], kind="stable"))


def _confirm_image_drops(q, result, solve, confirm, rej: Rejections, order: list[str]):  # noqa: ANN001, ANN202
    """Undo the image rejections unless ``confirm(with the images, without them, result, result with them)``
    (-> (bool, numbers)) says leaving them out predicts the other calibration images better; returns (problem,
    result)."""
    if not rej.images or confirm is None:
        return q, result
    q_keep = _restore_images(q, rej.dropped, order)
    kept = solve(q_keep)        # a candidate of the check, and the result when the images are put back
    confirmed, rej.image_cv = confirm(q_keep, q, result, kept)
    if confirmed:
        return q, result
    names = {d[0] for d in rej.dropped}
    rej.skipped = [(n, why) for n, why in rej.skipped if not (n in names and why.startswith("reported tool pose"))]
    rej.images_kept, rej.images, rej.dropped = rej.images, 0, []
    log.info("hand-eye outliers: %d image rejection(s) undone: leaving them out did not predict the other "
             "calibration images better (cross-validation)", rej.images_kept)
    return q_keep, kept


def solve_hand_eye_robust(p, solve, staged, consistency, opts: OutlierOptions,  # noqa: ANN001, ANN201
                          confirm=None, choose=None, pnp=None, stop=None, candidate=None,  # noqa: ANN001
                          finish=None):  # noqa: ANN001
    """The hand-eye-only graph ``solve(problem) -> CalibrationResult`` with outlier stages around it.

    ``staged(problem)``: the staged (PnP + AX = ZB) result without the frame check; ``consistency``:
    :func:`fgcal.solvers.hand_eye.hand_eye_only.consistency` (passed in: hand_eye_only calls this module).

    1. gate by the initial (staged) solution: corners beyond ``max(gate_min_px, gate_k · robust σ)`` of their
       per-image PnP, then images whose reported tool pose disagrees with the camera (PnP + hand-eye
       consistency) beyond ``gate_k`` robust sigmas;
    2. refit: after the robust solve, images beyond ``refit_k`` robust sigmas of its tool-pose consistency, then
       corners beyond ``refit_k`` robust sigmas of the remaining images' residuals are left out, and it is solved
       again. ``choose(refit_k, refit_at) -> (Choice, k)`` (optional, with ``opts.refit_cv``) picks the threshold
       instead (:func:`fgcal.solvers.hand_eye.hand_eye_only.refit_choice`: cross-validation); ``refit_at(k)`` is
       the :class:`HandEyeRefit` at ``k``, every threshold from the same robust solve, each solved at most once.
       The choice is appended to ``result.metrics["choices"]``.

    3. ``confirm(problem with the left-out images, problem without them, result, the solve with them) -> (bool,
       dict)`` (optional): whole images stay out only when it says so (the hand-eye path: leaving them out must
       predict the other calibration images better in cross-validation); otherwise they are put back (the solve
       with them is returned).

    Corners are left out one by one (each marker corner becomes a point feature); everything left out is in
    ``result.skipped`` with its reason and counted in ``result.metrics["outliers"]``. ``pnp``: the tool-pose
    gates' per-image PnP (:func:`_gate_tool_poses`; None: their own). ``stop(robust result) -> bool`` (optional):
    True returns the robust solve as it is, before the refit and image stages (a caller that will not use this
    pipeline's result: the hand-eye path when its intrinsics CV, run there, refines the declared camera).
    ``candidate(problem)``: the solve of the refit candidates and of the problem with the rejected images put back
    (default ``solve``; the hand-eye path: looser and without the frame check, as they are only scored), and
    ``finish(problem, result) -> result`` the last step of the one returned (default: as it is; the hand-eye path
    solves a candidate again as ``solve`` would, from where it stopped).
    """
    original = p
    rej = Rejections({}, 0, [])
    q = point_problem(p)
    if opts.gate_k is not None:
        # gross corners bend the least-squares PnP poses: gate, re-fit, gate again (the frame check runs on the
        # gated corners, in the final solve)
        for _ in range(3):
            n_before = rej.total()
            st = staged(q)
            threshold = max(opts.gate_min_px, opts.gate_k * robust_sigma(st.residuals.norm))
            q = _gate_points(q, st.residuals, threshold, "initial gate", rej)
            if rej.total() == n_before:
                break
        st = staged(q)
        s = q.setup
        q = _gate_tool_poses(q, st.transforms[s.base_side], st.transforms[s.tool_side], consistency, opts.gate_k,
                             "initial gate", rej, pnp)
    result = solve(q)
    if stop is not None and stop(result):
        return result
    k, choice = opts.refit_k, None
    candidate = candidate or solve
    if k is not None:
        refit_at = _hand_eye_refits(q, result, candidate, consistency, rej, pnp)
        if choose is not None and opts.refit_cv:
            choice, k = choose(k, refit_at)
        chosen = refit_at(k)
        q, result, rej = chosen.problem, chosen.solve(), chosen.rejections
    q, result = _confirm_image_drops(q, result, candidate, confirm, rej, list(original.image_names))
    if finish is not None:
        result = finish(q, result)
    result = _as_markers(result, original, rej, replace(opts, refit_k=k))
    if choice is not None:
        result.add_choices([choice])
    return result


@dataclass
class HandEyeRefit:
    """The hand-eye refit stage at one threshold (:func:`solve_hand_eye_robust`): ``key`` (hashable: the features
    it keeps, per image), the ``problem`` after its image and corner rejections, all ``rejections`` so far, and
    ``solve()`` (memoised; the robust solve itself when the threshold leaves out nothing more)."""

    key: frozenset
    problem: object             # HandEyeProblem
    rejections: Rejections
    _solve: object              # () -> CalibrationResult
    _result: object = None

    def solve(self):  # noqa: ANN201 - CalibrationResult
        if self._result is None:
            self._result = self._solve()
        return self._result


def _hand_eye_refits(q, robust, solve, consistency, rej: Rejections, pnp=None):  # noqa: ANN001, ANN202
    """``refit_at(k) -> HandEyeRefit`` of the hand-eye refit stage at ``k`` robust sigmas (None: no refit), all from
    the robust solve ``robust`` of ``q`` (memoised per threshold)."""
    done: dict = {}

    def refit_at(k: float | None) -> HandEyeRefit:
        if k in done:
            return done[k]
        rk = Rejections(dict(rej.corners), rej.markers, list(rej.skipped), rej.images, list(rej.dropped))
        qk = q
        if k is not None:
            s = q.setup
            # tool poses first: a wrong pose held by a stiff prior shows as large residuals on all of its image's
            # corners, which the corner gate would otherwise take out one by one
            qk = _gate_tool_poses(q, robust.transforms[s.base_side], robust.transforms[s.tool_side], consistency, k,
                                  "refit", rk, pnp)
            r = robust.residuals
            still = np.isin(r.image, [qk.image_names[i] for i in qk.indices(calibration=True)])
            qk = _gate_points(qk, r, k * robust_sigma(r.norm[still]), "refit", rk)
        key = frozenset((n, int(f)) for n, ids in zip(qk.image_names, qk.marker_ids, strict=True) for f in ids)
        more = rk.total() > rej.total()
        done[k] = HandEyeRefit(key, qk, rk, (lambda: solve(qk)) if more else (lambda: robust))
        return done[k]
    return refit_at


def _as_markers(result, p, rej: Rejections, opts: OutlierOptions):  # noqa: ANN001, ANN202
    """The result in the original target's terms (marker map, residuals by marker and corner)."""
    from fgcal.records.result import Residuals

    r = result.residuals
    if r is not None and p.marker_map.points_per_feature == 4 and len(r.du):
        result.residuals = Residuals(r.image, r.marker_id // 4, r.marker_id % 4, r.du, r.dv, r.unit)
    result.marker_map = p.marker_map
    result.skipped = list(result.skipped) + rej.skipped
    result.set_outliers(rej.summary())
    result.note_options(outliers={k: getattr(opts, k) for k in opts.__dataclass_fields__})
    return result


# ---------------------------------------------------------------------------------------------------------
# the tracker graph: measurements

def solve_tracker_robust(solve_rows, robot_Q: np.ndarray, measured: np.ndarray, kind: MeasurementType,  # noqa: ANN001, ANN201
                         labels: list[str], opts: OutlierOptions, rounds: int = 2, choose=None):  # noqa: ANN001
    """The tracker graph ``solve_rows(keep) -> CalibrationResult`` (solved on the rows ``keep``, bool (m,)) with a
    refit stage: measurements whose position (or, for poses, orientation) error under the robust solve exceeds
    ``refit_k`` robust sigmas of all errors are left out and the graph solved again (up to ``rounds`` times;
    a row may come back when the new solution explains it). ``labels`` name the rows in ``result.skipped``.

    ``choose(refit_k, refit_at) -> (Choice, k)`` (optional, with ``opts.refit_cv``) picks the threshold instead
    (:func:`fgcal.solvers.tracker.tracker_refit.refit_choice`: cross-validation); ``refit_at(k)`` is the
    :class:`TrackerRefit` at ``k`` (None: no refit), every threshold from the same robust solve, each solved at most
    once. The choice is appended to ``result.metrics["choices"]``."""
    robust = solve_rows(np.ones(len(robot_Q), bool))
    if opts.refit_k is None:
        return robust
    refit_at = _tracker_refits(robust, solve_rows, robot_Q, measured, kind, rounds)
    k, choice = opts.refit_k, None
    if choose is not None and opts.refit_cv:
        choice, k = choose(k, refit_at)
    chosen = refit_at(k)
    result, keep = chosen.solve(), chosen.keep
    n = int((~keep).sum())
    lim = chosen.limit
    result.skipped = list(result.skipped) + [(labels[i], f"measurement beyond {lim} (refit) left out")
                                             for i in np.flatnonzero(~keep)]
    result.set_outliers(OutlierSummary(measurements_dropped=n))
    result.note_options(outliers={**{f: getattr(opts, f) for f in opts.__dataclass_fields__}, "refit_k": k})
    if choice is not None:
        result.add_choices([choice])
    return result


@dataclass
class TrackerRefit:
    """The tracker refit stage at one threshold (:func:`solve_tracker_robust`): ``key`` (hashable: the rows its first
    round leaves out — equal keys give the same rounds), and ``solve()`` (memoised; the robust solve itself when
    nothing is left out), after which ``keep`` (bool (m,): the rows kept) and ``limit`` (the last round's threshold,
    text) are set; the result's solve state keeps ``keep`` as ``rows_kept`` (the refit CV scores each candidate on
    its rows)."""

    key: bytes
    _solve: object              # () -> (CalibrationResult, keep, limit)
    keep: np.ndarray | None = None
    limit: str = ""
    _result: object = None

    def solve(self):  # noqa: ANN201 - CalibrationResult
        if self._result is None:
            self._result, self.keep, self.limit = self._solve()
            self._result.solve_state.rows_kept = self.keep      # the refit CV's rows
        return self._result


def _tracker_refits(robust, solve_rows, robot_Q: np.ndarray, measured: np.ndarray, kind: MeasurementType,  # noqa: ANN001, ANN202
                    rounds: int):
    """``refit_at(k) -> TrackerRefit`` of the tracker refit stage at ``k`` robust sigmas (None: no refit), from the
    robust solve ``robust`` of every row (memoised per threshold)."""
    from fgcal.solvers.tracker.tracker import prediction_errors

    done: dict = {}

    def rejected(result, k: float, keep: np.ndarray) -> tuple[np.ndarray, str]:  # noqa: ANN001
        e = prediction_errors(result.robot, result.transforms["T_tracker_base"], result.transforms["T_tool_probe"],
                              robot_Q, measured, kind)
        tp = k * robust_sigma(e.position_mm[keep])
        bad = e.position_mm > tp
        lim = f"{tp:.3f} mm"
        if kind is MeasurementType.POSE:
            tr = k * robust_sigma(e.orientation_deg[keep])
            bad |= e.orientation_deg > tr
            lim += f" / {tr:.4f} deg"
        return bad, lim

    def refit_rounds(k: float | None, first: np.ndarray | None, lim: str):  # noqa: ANN202
        keep, result = np.ones(len(robot_Q), bool), robust
        if k is None:
            return result, keep, ""
        bad = first
        for r in range(rounds):
            if r:
                bad, lim = rejected(result, k, keep)
            if np.array_equal(~bad, keep) or (~bad).sum() < 0.5 * len(keep):
                break
            keep = ~bad
            result = solve_rows(keep)
        return result, keep, lim

    def refit_at(k: float | None) -> TrackerRefit:
        if k not in done:
            first, lim = rejected(robust, k, np.ones(len(robot_Q), bool)) if k is not None else (None, "")
            nothing = first is None or not first.any() or (~first).sum() < 0.5 * len(first)
            key = b"" if nothing else np.packbits(first).tobytes()
            done[k] = TrackerRefit(key, lambda: refit_rounds(None if nothing else k, first, lim))
        return done[k]
    return refit_at
