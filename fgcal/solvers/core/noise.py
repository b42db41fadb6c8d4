"""Variance-component estimation: the noise of each measurement group from the solution's residuals.

The solvers weight every residual with a declared sigma (corner ``pixel_sigma``, encoder ``joint_sigma_rad``,
the hand-eye graph's tool-pose prior ``tool_sigma_m`` / ``tool_sigma_rad``). When a declaration is wrong the
weights between the groups are wrong (the solution is not the best one) and the covariance is wrong by the same
factor. This module estimates them from the data, by the iterated estimate of Förstner / Helmert:

    s_g² = (e_gᵀ e_g) / r_g,     r_g = n_g − Σ_{i∈g} h_ii,     H = A (AᵀA)⁺ Aᵀ,

where ``e_g`` are the group's whitened residuals at the solution (whitened with the sigmas used in that solve),
``A`` the whitened Jacobian of the whole graph (all factors, priors included) and ``r_g`` the group's
redundancy (its share of the degrees of freedom; Σ_g r_g = n − rank). The new sigma is ``s_g`` times the old
one. Solve → re-estimate → re-solve, at most ``max_rounds`` times, until every ``s_g`` is within ``tolerance``
of 1; the last solve (and so its covariance) uses the estimated sigmas. A group whose redundancy is below
``MIN_REDUNDANCY`` (or below 5 % of its size) is not identifiable from the data: its declared sigma is kept and
the result says so.

Groups (factor → group by its type and keys, :func:`label_rows`): reprojection factors (a CustomFactor with a
unit noise model, whitened inside) → ``corners``; encoder priors (on the joint keys) → ``encoder``; the
hand-eye graph's tool-pose priors (on the tool-pose keys) → ``tool_rotation`` (rows 0-2) and ``tool_position``
(rows 3-5). A ChArUco board with ``features: both`` splits the corners by feature kind (:func:`corner_groups`):
saddle corners ``corners``, marker corners ``corners_edge`` / ``corners_subpix`` (the solver names the group of
each row, :func:`keep`). Every other factor (twist / marker / intrinsics priors, gauge) is a fixed
pseudo-observation: it
takes part in the hat matrix but its sigma is not estimated. With a robust loss the residuals and Jacobian rows
carry the IRLS weights of the solution (the estimate then describes the inliers).

The solvers keep their graph and solution on the result (its ``solve_state``, :func:`keep`); this module never
changes a solver, it re-runs it with new sigmas (:func:`iterate`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import gtsam
import numpy as np

from fgcal.errors import InputError
from fgcal.factors import keys as K
from fgcal.factors.tracker import declared_sigmas, noise_groups
from fgcal.kinematics.setup import MeasurementType, get_measurement_type
from fgcal.records.noise_estimate import UNITS, NoiseEstimate
from fgcal.records.result import CalibrationResult
from fgcal.records.solve_state import SolveState
from fgcal.solvers.core import redundancy, rounds
from fgcal.validate import AUTO

log = logging.getLogger(__name__)

#: a group with fewer redundant observations than this keeps its declared sigma
MIN_REDUNDANCY = 3.0
#: units of each group's sigma (SI)
_JOINT_CHR = gtsam.Symbol(K.joints(0)).chr()
_TOOL_CHR = gtsam.Symbol(K.tool_pose(0)).chr()
_TRACKER_KEY = K.T_TRACKER_BASE


#: the feature kinds that are marker corners (their own noise group when a problem also has saddle corners)
MARKER_CORNER_KINDS = ("edge", "subpix")


def corner_groups(kinds: set[str] | np.ndarray) -> dict[str, str]:
    """Feature kind -> noise group of the corners of a problem with these kinds: ``corners`` for all, except
    in a problem with saddle corners *and* marker corners (a ChArUco board with ``features: both``), whose marker
    corners form one group per refinement outcome, ``corners_edge`` / ``corners_subpix`` (the saddle corners stay
    ``corners``)."""
    kinds = {str(k) for k in kinds}
    split = "saddle" in kinds and bool(kinds & set(MARKER_CORNER_KINDS))
    return {k: f"corners_{k}" if split and k in MARKER_CORNER_KINDS else "corners" for k in kinds}


def keep(result: CalibrationResult, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
         tracker: MeasurementType | None = None, row_groups: dict[int, list[str]] | None = None) -> None:
    """Keep a solver's graph and solution on its result (:attr:`~CalibrationResult.solve_state`, not saved) for
    :func:`group_statistics` (``tracker``: the measurement type of a tracker graph; ``row_groups``: graph factor
    index -> the noise group of each of its rows, for reprojection factors whose corners are in several groups), in
    place of a state kept before. A solver with a state of its own sets ``result.solve_state`` instead."""
    result.solve_state = SolveState(graph, values, tracker, row_groups)


def kept_values(result: CalibrationResult) -> gtsam.Values:
    """The solution a solver kept with :func:`keep`."""
    return _kept(result)[1]


def kept_graph(result: CalibrationResult) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The factor graph and the solution a solve kept on its result (:func:`keep`: what its noise estimate
    linearises), e.g. for one-step fold refits, redundancy numbers or an optimiser of one's own; InputError if the
    solver kept none."""
    return _kept(result)[:2]


def _kept(result: CalibrationResult
          ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, MeasurementType | None, dict | None]:
    kept = result.solve_state
    if kept is None:
        raise InputError(f"noise estimation: the {result.method} solver did not keep its graph (solvers.noise.keep)")
    return kept.graph, kept.values, kept.tracker, kept.row_groups


def result_statistics(result: CalibrationResult) -> dict[str, GroupStatistics]:
    """:func:`group_statistics` at the solution a solver kept with :func:`keep`."""
    return group_statistics(*_kept(result))


def label_rows(factor: gtsam.NonlinearFactor, tracker: MeasurementType | None = None) -> list[str | None]:
    """The noise group of each row of a factor (None: a fixed prior / gauge, not estimated).

    ``tracker`` (a :class:`MeasurementType`): the graph is a tracker graph, whose measurement factors (unit noise,
    on ``T_tracker_base``) hold per measurement ``[rotation 3, position 3]`` or ``[position 3]`` rows.
    """
    d = factor.dim()
    if isinstance(factor, gtsam.CustomFactor):
        if not isinstance(factor.noiseModel(), gtsam.noiseModel.Unit):
            return [None] * d
        if tracker is None:
            return ["corners"] * d
        if _TRACKER_KEY not in factor.keys():
            return [None] * d
        per = noise_groups(tracker)
        return per * (d // len(per))
    chars = {gtsam.Symbol(k).chr() for k in factor.keys()}
    if isinstance(factor, gtsam.PriorFactorVector) and chars == {_JOINT_CHR}:
        return ["encoder"] * d
    if isinstance(factor, gtsam.PriorFactorPose3) and chars == {_TOOL_CHR}:
        return ["tool_rotation"] * 3 + ["tool_position"] * 3
    return [None] * d


@dataclass(frozen=True)
class GroupStatistics:
    """One group at one solution: ``n`` rows, ``sum_sq`` = Σ e² (whitened), ``redundancy`` r = n − tr(H_g)."""

    n: int
    sum_sq: float
    redundancy: float

    @property
    def identifiable(self) -> bool:
        return self.redundancy >= max(MIN_REDUNDANCY, 0.05 * self.n)

    @property
    def scale(self) -> float:
        """s_g: estimated / used sigma (1.0 when not identifiable)."""
        return float(np.sqrt(self.sum_sq / self.redundancy)) if self.identifiable else 1.0


def group_statistics(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                     tracker: MeasurementType | None = None, row_groups: dict[int, list[str]] | None = None
                     ) -> dict[str, GroupStatistics]:
    """Σ e² and the redundancy of every estimable group at ``values`` (the hat matrix's diagonal from the sparse
    whitened Jacobian of ``graph``, per-configuration variables eliminated first: :mod:`fgcal.solvers.core.redundancy`;
    the same numbers as the dense H = A (AᵀA)⁺ Aᵀ to ~1e-9, memory linear in the configurations)."""
    system = redundancy.whitened_system(graph, values)
    groups = row_groups or {}
    labels = np.array([lab or "" for k in range(graph.size())
                       for lab in (groups[k] if k in groups else label_rows(graph.at(k), tracker))], dtype=object)
    if len(labels) != system.A.shape[0]:
        raise InputError(f"noise estimation: {len(labels)} labelled rows for a {system.A.shape[0]}-row Jacobian")
    return _by_group(labels, system.b, redundancy.hat_diagonal(system))


def statistics_of(A: np.ndarray, b: np.ndarray, labels: np.ndarray) -> dict[str, GroupStatistics]:
    """Σ e² and the redundancy of every group of a small dense whitened linear system (the tracker's dense fit,
    fgcal.solvers.tracker.tracker_choices): Jacobian ``A`` (n, k), residuals ``b`` (n,), ``labels`` (n,) the group of
    each
    row (``""``: a fixed pseudo-observation, not estimated)."""
    N = A.T @ A
    w, V = np.linalg.eigh(N)
    keep_ = w > w.max() * 1e-12
    Ninv = (V[:, keep_] / w[keep_]) @ V[:, keep_].T
    return _by_group(np.asarray(labels, dtype=object), b, np.einsum("ij,ij->i", A @ Ninv, A))


def _by_group(labels: np.ndarray, b: np.ndarray, h: np.ndarray) -> dict[str, GroupStatistics]:
    """Per labelled group: rows, Σ b², redundancy (rows minus the sum of the hat matrix's diagonal ``h``)."""
    out = {}
    for g in sorted(set(labels) - {""}):
        m = labels == g
        out[g] = GroupStatistics(int(m.sum()), float(b[m] @ b[m]), float(m.sum() - h[m].sum()))
    return out


def _round_tolerance(tolerance: float, redundancy: float) -> float:
    """The change of a group's sigma that counts as converged: ``tolerance``, or half the estimate's own relative
    standard error ``1 / sqrt(2 r)`` when that is larger (a group with redundancy r ~ 10, e.g. the encoders of
    30 configurations, is known to ~20 %: iterating it to 2 % took all 8 rounds and changed nothing the data
    can tell)."""
    return max(float(tolerance), 0.5 / np.sqrt(2.0 * max(float(redundancy), 0.5)))


def iterate(solve: Callable[[dict[str, float]], CalibrationResult], declared: dict[str, float],
            max_rounds: int = 8, tolerance: float = 0.02, first: CalibrationResult | None = None,
            warn: bool = True) -> tuple[CalibrationResult, NoiseEstimate]:
    """Solve → re-estimate the sigmas → re-solve, until the scales are within ``tolerance`` of 1.

    Args:
        solve: runs the solver with these sigmas (by group name) and returns its result with :func:`keep`.
        declared: the starting sigma of each group the solver has (groups without rows are left alone).
        max_rounds: at most this many solves (≥ 1); tolerance: relative change that counts as converged (or
            half the group's own relative standard error, when larger: :func:`_round_tolerance`).
        first: the first round's result, when the caller already solved with the declared sigmas.
        warn: log a warning when ``max_rounds`` end before convergence (False: an info line, for callers that cut
            the rounds short on purpose, e.g. the cross-validation folds of the board intrinsics).

    Returns:
        the last result (solved with the final sigmas) with ``metrics["noise_estimation"]``, and the estimate.
    """
    if int(max_rounds) < 1 or not 0 < tolerance < 1:
        raise InputError(f"noise estimation: max_rounds must be >= 1 and 0 < tolerance < 1, got {max_rounds!r}, "
                         f"{tolerance!r}")
    bad = {g: s for g, s in declared.items() if not (np.isfinite(s) and s > 0)}
    if bad:
        raise InputError(f"noise estimation: declared sigmas must be finite and > 0, got {bad}")
    est = NoiseEstimate(dict(declared))
    sigmas, frozen = dict(declared), set()
    for k in range(int(max_rounds)):
        result = first if k == 0 and first is not None else solve(dict(sigmas))
        stats = {g: s for g, s in group_statistics(*_kept(result)).items() if g in sigmas}
        scales = {g: s.scale for g, s in stats.items()}
        est.rounds.append({"round": k + 1, "sigmas": dict(sigmas), "scales": scales, "status": result.status,
                           "redundancy": {g: s.redundancy for g, s in stats.items()}})
        log.info("noise round %d: %s", k + 1, ", ".join(
            f"{g} {sigmas[g]:.4g} {UNITS.get(g, '')} x{scales[g]:.3f} (n {s.n}, r {s.redundancy:.1f})"
            for g, s in stats.items()))
        est.n = {g: s.n for g, s in stats.items()}
        est.redundancy = {g: s.redundancy for g, s in stats.items()}
        # a group the data do not determine goes back to, and stays at, its declared sigma (decided from the
        # second round on: the first round's weights can be far off and hide a group)
        unknown = {g for g, s in stats.items() if not s.identifiable}
        frozen |= unknown if k else set()
        new = {g: declared[g] if g in frozen else v * scales.get(g, 1.0) for g, v in sigmas.items()}
        est.identifiable = {g: g in stats and g not in unknown | frozen for g in declared}
        if all(abs(new[g] / sigmas[g] - 1.0) <= _round_tolerance(tolerance, est.redundancy.get(g, 0.0))
               for g in sigmas):
            est.converged = True
            break
        if k + 1 < int(max_rounds):
            sigmas = new
    est.estimated = dict(sigmas)
    for g in sorted(g for g, ok in est.identifiable.items() if not ok):
        # informational: the declared value stays, and calibration.yaml records identifiable: false
        log.info("noise estimation: the %s sigma is not determined by the data (redundancy %.1f of %d "
                 "rows); the declared %.4g %s is kept", g, est.redundancy[g], est.n[g], declared[g],
                 UNITS.get(g, ""))
    if not est.converged:
        (log.warning if warn else log.info)("noise estimation: not converged after %d rounds (last scales %s)",
                                            max_rounds, est.rounds[-1]["scales"])
    result.set_noise_estimation(est)
    return result, est


#: whether each graph estimates its noise by default: the joint kinematic camera graph "auto" (estimated, and kept
#: when cross-validation on the calibration configurations confirms it, fgcal.solvers.core.choices; docs/trust.md);
#: the hand-eye-only graph no (on the real ChArUco set the estimate finds the
#: tool poses 2-3x noisier than declared because the camera model misfits, and held-out reprojection through the
#: reported poses gets worse); the tracker graph "auto" (the whitening estimated on the dense system and kept when the
#: same cross-validation as its error model confirms it, fgcal.solvers.tracker.tracker_choices; docs/tracker.md)
DEFAULTS = {"graph": AUTO, "hand_eye": False, "tracker": AUTO}


def solve_hand_eye(p, solve: Callable, max_rounds: int = 8) -> CalibrationResult:
    """The hand-eye-only graph with corner, tool-position and tool-rotation sigmas estimated (a ChArUco ``features:
    both`` board: one corner group per kind, :meth:`~fgcal.solvers.hand_eye.hand_eye_only.HandEyeProblem.
    corner_groups`).

    Args:
        p: a :class:`fgcal.solvers.hand_eye.hand_eye_only.HandEyeProblem` (its sigmas are the declared ones).
        solve: ``solve(problem) -> result`` (the graph with the caller's options).
    """
    from dataclasses import replace

    declared = {"corners": p.pixel_sigma_px, "tool_position": p.tool_sigma_m, "tool_rotation": p.tool_sigma_rad}
    # a ChArUco features: both board: the marker corners' groups (corners_edge, corners_subpix) apart, as in the
    # joint graph (corner_groups); their declared sigma is the problem's (the saddle corners' unless given)
    kinds = {g: p.kind_pixel_sigma_px.get(g, p.pixel_sigma_px) for g in set(p.corner_groups().values())
             if g != "corners"}
    declared.update(kinds)
    return iterate(lambda s: solve(replace(p, pixel_sigma_px=s["corners"], tool_sigma_m=s["tool_position"],
                                           tool_sigma_rad=s["tool_rotation"],
                                           kind_pixel_sigma_px={g: s[g] for g in kinds})), declared, max_rounds)[0]


def joint_graph_sigmas(problem, graph_options) -> dict[str, float]:  # noqa: ANN001
    """The declared sigma of each noise group of the joint kinematic graph (corners [px], encoder [rad])."""
    declared = {"corners": graph_options.pixel_sigma_px or problem.pixel_sigma_px}
    kinds = {str(k) for i in problem.images_of(calibration=True) for k in problem.observations[i].kinds()}
    given = dict(graph_options.kind_pixel_sigma_px)
    for kind, group in sorted(corner_groups(kinds).items()):
        if group != "corners":
            declared[group] = given.get(kind, problem.pixel_sigma_px)
    if graph_options.estimate_joints:
        declared["encoder"] = graph_options.joint_sigma_rad or problem.joint_sigma_rad
    return declared


def with_sigmas(graph_options, sigmas: dict[str, float]):  # noqa: ANN001, ANN201 - GraphOptions
    """``graph_options`` with the joint graph's group sigmas ``sigmas`` (see :func:`joint_graph_sigmas`)."""
    from dataclasses import replace

    kind = tuple((g.removeprefix("corners_"), float(v)) for g, v in sorted(sigmas.items()) if g.startswith("corners_"))
    return replace(graph_options, pixel_sigma_px=sigmas["corners"],
                   joint_sigma_rad=sigmas.get("encoder", graph_options.joint_sigma_rad),
                   kind_pixel_sigma_px=kind or graph_options.kind_pixel_sigma_px)


def solve_joint_graph(problem, graph_options, solve: Callable, max_rounds: int = 8,
                      first: CalibrationResult | None = None) -> tuple[CalibrationResult, NoiseEstimate]:
    """The joint kinematic graph with corner and encoder sigmas estimated.

    The graph solves of a round start LM from the previous round's final solution, and only the returned
    result's covariance is computed (:mod:`fgcal.solvers.core.rounds`; docs/joint-graph.md "Speed").

    Args:
        problem: the :class:`fgcal.records.problem.VisionProblem`; graph_options: its GraphOptions.
        solve: ``solve(graph_options) -> result`` (one graph solve, e.g. with the outlier gate around it).
        first: the solve with the declared sigmas, if the caller has it (the first round; its solution is the
            warm start of the second).
    Returns:
        the result solved with the estimated sigmas, and the estimate.
    """
    declared = joint_graph_sigmas(problem, graph_options)

    def one_round(s: dict[str, float]) -> CalibrationResult:
        r.next_round()
        return solve(with_sigmas(graph_options, s))

    # each round's solves start from the previous round's solutions; the covariance only of the returned one
    with rounds.rounds() as r, rounds.deferred_covariance():
        if first is not None:
            rounds.record(kept_values(first) if first.status == "converged" else None)
        result, est = iterate(one_round, declared, max_rounds, first=first)
    rounds.finish_covariance(result)
    return result, est


def solve_tracker(measurement_type: MeasurementType | str, sigma_xyz: float, sigma_rot: float,
                  joint_sigma_rad: float | None, solve: Callable, max_rounds: int = 8) -> CalibrationResult:
    """The tracker graph with its position / rotation (and, with joint variables, encoder) sigmas estimated.

    Args:
        measurement_type: pose or point (a :class:`MeasurementType` or its spelling); sigma_xyz [m], sigma_rot
            [rad]: the declared whitening.
        joint_sigma_rad: the encoder prior's sigma when the graph has joint variables (else None).
        solve: ``solve(sigma_xyz, sigma_rot, joint_sigma_rad) -> result`` (one tracker graph solve).
    """
    declared = declared_sigmas(get_measurement_type(measurement_type), sigma_xyz, sigma_rot)
    if joint_sigma_rad is not None:
        declared["encoder"] = joint_sigma_rad
    return iterate(lambda s: solve(s["tracker_position"], s.get("tracker_rotation", sigma_rot),
                                   s.get("encoder", joint_sigma_rad)), declared, max_rounds)[0]
