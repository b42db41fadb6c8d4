"""Verification poses for a drift check (``fgcal plan --check ROBOT -n 8``): the few poses most sensitive to the
changes the check tests (:mod:`fgcal.solvers.drift.drift_hypotheses`).

Candidates are sampled as for a calibration plan (:mod:`fgcal.plan.candidates`) in the calibrated cell (its robot,
hand-eye, intrinsics and the markers whose pose it estimated). Each candidate's corners are predicted by the
calibration, and the drift check's own residual function gives their Jacobian with respect to the parameters of
every hypothesis at once (camera and target poses, intrinsics, joint offsets, link lengths, thermal strain; central
differences, exactly what the check differentiates). The information of candidate i on them is

    F_i = A_iᵀ A_i − (A_iᵀ J_i) (σ_q⁻² I + J_iᵀ J_i)⁻¹ (J_iᵀ A_i)

(whitened corners; the encoder noise σ_q of its joint readings eliminated: J_i is the corners' joint Jacobian, which
is the joint-offset hypotheses' columns). Directions no candidate determines — changes that are the same
measurement, e.g. joint 1's offset and a rotation of an eye-to-hand camera about joint 1's axis, or a thermal growth
and the sum of its link lengths — are projected out, and the poses are chosen D-optimally (greedy + exchange,
:mod:`fgcal.plan.design`) on what is left: the poses that make every tested change determinable together, which is
what telling them apart takes. The calibration's own parameter uncertainty is left out of the design (it couples
the poses); the check includes it.

Output: the poses in a short joint-space tour and, per hypothesis, the smallest change these poses detect with 90 %
power at the check's default false-alarm rate (next to the same for random feasible poses).
"""

from __future__ import annotations

import csv
import io
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fgcal.errors import InputError
from fgcal.io.atomic import atomic_write_text
from fgcal.io.dataset import NOISE_DEFAULTS
from fgcal.plan.candidates import Candidates, Feasibility, check_candidates, sample_candidates
from fgcal.plan.cell import PlanCell
from fgcal.plan.design import select
from fgcal.plan.tour import joint_space_tour, tour_length
from fgcal.records.problem import VisionProblem
from fgcal.records.result import CalibrationResult, plain
from fgcal.solvers.drift.drift import CheckOptions, calibration_noise, detectable, residual_jacobian
from fgcal.solvers.drift.drift_hypotheses import Hypothesis, hypotheses
from fgcal.solvers.drift.drift_models import calibrated_markers, camera_check_data
from fgcal.vision.corner_quality import NOISE_MODEL
from fgcal.vision.observations import ImageCorners

log = logging.getLogger(__name__)

#: prior std per parameter unit of the design's weak prior (makes the start invertible; far above any drift)
PRIOR_SIGMA = {"rad": 0.05, "m": 0.05, "px": 50.0, "-": 1e-2}
#: components of each candidate's information kept (its rank: 6 for the tool pose + 4 intrinsics, with margin)
FACTOR_RANK = 12


@dataclass(frozen=True)
class CheckPlanOptions:
    """How to plan check poses.

    Attributes:
        n_candidates: feasible candidates to sample. rules: feasibility (:class:`~fgcal.plan.candidates.Feasibility`).
        box: (n, 2) joint box to sample [rad] (default: the robot's limits). seed: sampling seed.
        exchange: refine the greedy choice by exchanges. time_budget_s: of the selection [s].
        check: the check's options (its false-alarm rate and power define the detectable changes reported).
        n_random: random feasible sets of the same size scored for comparison (0: none).
    """

    n_candidates: int = 3000
    rules: Feasibility = field(default_factory=Feasibility)
    box: np.ndarray | None = None
    seed: int = 0
    exchange: bool = True
    time_budget_s: float = 15.0
    check: CheckOptions = field(default_factory=CheckOptions)
    n_random: int = 5


@dataclass
class CheckPlan:
    """Planned check poses.

    Attributes:
        Q: (N, n) joint values in tour order [rad]. joint_names. markers_in_view, corners_in_view: (N,) predicted.
        min_marker_side_px, max_view_angle_deg: (N,) of the observed markers.
        detectable: hypothesis key -> the smallest detectable change of each of its sizes with these poses
            (``translation_mm``, ``rotation_deg``, ``offset_mrad``, ...); detectable_random: the median over
            random feasible sets of N poses. not_determined: hypotheses no candidate can test.
        n_candidates, n_sampled, rejected: the candidate pool. tour_length_rad; timings [s].
    """

    Q: np.ndarray
    joint_names: list[str]
    markers_in_view: np.ndarray
    corners_in_view: np.ndarray
    min_marker_side_px: np.ndarray
    max_view_angle_deg: np.ndarray
    detectable: dict
    detectable_random: dict
    not_determined: list[str]
    n_candidates: int
    n_sampled: int
    rejected: dict
    tour_length_rad: float
    timings: dict

    def summary(self) -> dict:
        return plain({"n_poses": len(self.Q), "detectable": self.detectable,
                      "detectable_random_median": self.detectable_random, "not_determined": self.not_determined,
                      "n_candidates": self.n_candidates, "n_sampled": self.n_sampled, "rejected": self.rejected,
                      "tour_length_rad": self.tour_length_rad, "timings_s": self.timings})

    def to_csv(self) -> str:
        """poses.csv in the columns of ``fgcal plan`` (order, q1..qn [rad], markers / corners in view, smallest
        marker [px], most oblique marker [deg]), readable by ``fgcal simulate --poses``."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        n = self.Q.shape[1]
        w.writerow(["order", *[f"q{j + 1}" for j in range(n)], "markers_in_view", "corners_in_view",
                    "min_marker_side_px", "max_view_angle_deg"])
        for k, q in enumerate(self.Q):
            w.writerow([k + 1, *[f"{x:.8f}" for x in q], int(self.markers_in_view[k]), int(self.corners_in_view[k]),
                        f"{self.min_marker_side_px[k]:.1f}", f"{self.max_view_angle_deg[k]:.1f}"])
        return buf.getvalue()

    def write_csv(self, path: str | Path) -> Path:
        path = Path(path)
        atomic_write_text(path, self.to_csv())
        return path


def check_cell(result: CalibrationResult) -> PlanCell:
    """The calibrated cell as a :class:`PlanCell`: robot, setup, intrinsics, marker map and hand-eye of the result,
    its corner noise (the refinement's noise model scaled as the calibration estimated, or a constant sigma) and its
    encoder noise."""
    if result.setup is None or result.camera is None or result.marker_map is None:
        raise InputError(f"planning check poses needs a camera calibration with a marker map (this one is "
                         f"{result.setup_name!r}); a tracker check can use any well-spread configurations")
    if result.robot is None:
        raise InputError("planning check poses needs a calibrated robot (this result is hand-eye only)")
    s = result.setup
    noise = calibration_noise(result)
    refine = result.metrics.get("refine")
    model = refine if refine in NOISE_MODEL and result.metrics.get("detection") != "corners.csv" else None
    ne = result.noise_estimation
    sigma = float((None if ne is None else ne.estimated.get("corners")) or result.options.get("pixel_sigma_px")
                  or NOISE_DEFAULTS.pixel_sigma_px)
    return PlanCell(result.robot, result.setup, result.camera, result.marker_map, result.transforms[s.base_side],
                    result.transforms[s.tool_side], sigma if model is None else 0.3,
                    float(noise["joint_sigma_rad"] or NOISE_DEFAULTS.joint_sigma_rad), model, scale_noise=False,
                    point_sigma_px=sigma if model is None else 0.06 * noise["corner_scale"])


def _problem(cell: PlanCell, cands: Candidates, known: np.ndarray, corner_scale: float) -> VisionProblem:
    """The candidates as a check set: each one image of the corners the calibration predicts (known markers)."""
    ids = np.asarray(cell.marker_map.ids, int)
    obs, names = [], []
    for i in range(len(cands.Q)):
        vis = cands.visible[i] & np.isin(ids, known)
        px = cands.corners_px[i, vis]
        sig = cell.corner_sigmas(px) * (corner_scale if cell.noise_model is not None else 1.0)
        obs.append(ImageCorners(ids[vis], px, np.repeat(sig[:, None], px.shape[1], axis=1)))
        names.append(f"candidate{i}")
    return VisionProblem(cell.setup, cell.robot, cell.camera, cell.marker_map, names, np.arange(len(cands.Q)),
                         cands.Q, np.ones(len(cands.Q), bool), obs, joint_sigma_rad=cell.joint_sigma_rad,
                         pixel_sigma_px=cell.pixel_sigma_px)


def candidate_information(result: CalibrationResult, cell: PlanCell, cands: Candidates, hyps: list[Hypothesis]
                          ) -> np.ndarray:
    """(m, P, P) information of each candidate on the stacked parameters of ``hyps`` (module docstring)."""
    known = calibrated_markers(result)
    problem = _problem(cell, cands, known, calibration_noise(result)["corner_scale"])
    data = camera_check_data(result, problem, 1.0, cell.joint_sigma_rad, with_noise=False)
    A = residual_jacobian(data, hyps, np.zeros(sum(h.dim for h in hyps)))
    cols = np.cumsum([0] + [h.dim for h in hyps])
    joint_cols = [int(cols[k]) for k, h in enumerate(hyps) if h.family == "offset"]
    rows_of = np.full(len(cands.Q), -1)
    configs = sorted({int(c) for c, o in zip(problem.config_of_image, problem.observations, strict=True)
                      if len(o.marker_ids)})
    for slot, c in enumerate(configs):
        rows_of[c] = slot
    info = np.zeros((len(cands.Q), A.shape[1], A.shape[1]))
    bounds = np.searchsorted(data.pose_of_row, np.arange(len(configs) + 1))
    inv_var = 1.0 / cell.joint_sigma_rad ** 2
    for c, slot in enumerate(rows_of):
        if slot < 0:
            continue
        Ai = A[bounds[slot]: bounds[slot + 1]]
        Ji = Ai[:, joint_cols]
        AJ = Ai.T @ Ji
        info[c] = Ai.T @ Ai - AJ @ np.linalg.solve(inv_var * np.eye(len(joint_cols)) + Ji.T @ Ji, AJ.T)
    return info


def _factors(info: np.ndarray, rank: int = FACTOR_RANK) -> np.ndarray:
    """(m, rank, P) B with BᵀB ≈ info (its largest eigen-directions)."""
    w, V = np.linalg.eigh((info + np.swapaxes(info, 1, 2)) / 2)
    w, V = w[:, ::-1][:, :rank], V[:, :, ::-1][:, :, :rank]
    return np.sqrt(np.clip(w, 0, None))[:, :, None] * np.swapaxes(V, 1, 2)


def _testable_space(pooled: np.ndarray) -> np.ndarray:
    """(P, r) orthonormal basis of the directions the pooled information determines (equilibrated, 1e-9)."""
    d = np.sqrt(np.clip(np.diag(pooled), 1e-300, None))
    w, V = np.linalg.eigh(pooled / d[:, None] / d[None, :])
    keep = w > 1e-9 * w.max()
    U, _ = np.linalg.qr(V[:, keep] / d[:, None])
    return U


def _detectable_all(hyps: list[Hypothesis], info: np.ndarray, opts: CheckOptions) -> dict:
    """Per hypothesis (its own block of ``info``: the check fits each alone) its minimal detectable changes."""
    cols = np.cumsum([0] + [h.dim for h in hyps])
    ranks = []
    for k in range(len(hyps)):
        block = info[cols[k]: cols[k + 1], cols[k]: cols[k + 1]]
        ranks.append(int(np.sum(np.linalg.eigvalsh(block) > 1e-12 * max(np.abs(block).max(), 1e-300))))
    level = opts.false_alarm / (sum(r > 0 for r in ranks) + 1)
    out = {}
    for k, h in enumerate(hyps):
        if ranks[k]:
            out[h.key] = detectable(h, info[cols[k]: cols[k + 1], cols[k]: cols[k + 1]], ranks[k], level,
                                    opts.power)
    return out


def plan_check_poses(result: CalibrationResult, n: int, options: CheckPlanOptions | None = None) -> CheckPlan:
    """``n`` check poses for a camera calibration (module docstring)."""
    opts = options or CheckPlanOptions()
    if not 1 <= int(n) <= 100:
        raise InputError(f"number of check poses must be 1..100, got {n}")
    t0 = time.perf_counter()
    cell = check_cell(result)
    rng = np.random.default_rng(opts.seed)
    cands = sample_candidates(cell, max(opts.n_candidates, n), rng, opts.rules, opts.box)
    check_candidates(cands, n, cell, opts.rules)
    t1 = time.perf_counter()
    hyps = hypotheses(result.robot, result.setup, True, result.robot_nominal)
    info = candidate_information(result, cell, cands, hyps)
    t2 = time.perf_counter()
    pooled = info.sum(axis=0)
    U = _testable_space(pooled)
    sig = np.concatenate([[PRIOR_SIGMA[u] for u in h.units] for h in hyps])
    M0 = U.T @ np.diag(1.0 / sig ** 2) @ U
    sel = select(_factors(info) @ U, M0, int(n), "D", exchange=opts.exchange, time_budget_s=opts.time_budget_s)
    t3 = time.perf_counter()
    chosen = sel.chosen[joint_space_tour(cands.Q[sel.chosen])]
    det = _detectable_all(hyps, info[chosen].sum(axis=0), opts.check)
    rand = [_detectable_all(hyps, info[rng.choice(len(cands.Q), int(n), replace=False)].sum(axis=0), opts.check)
            for _ in range(int(opts.n_random))]
    median = {k: {q: float(np.median([r[k][q] for r in rand if k in r])) for q in det[k]} for k in det
              if all(k in r for r in rand)} if rand else {}
    cols = np.cumsum([0] + [h.dim for h in hyps])
    blocks = [info.sum(axis=0)[cols[k]: cols[k + 1], cols[k]: cols[k + 1]] for k in range(len(hyps))]
    missing = [h.key for h, b in zip(hyps, blocks, strict=True) if not np.abs(b).max() > 0]
    sides = cands.min_side_px[chosen]
    return CheckPlan(cands.Q[chosen], list(result.robot.joint_names), cands.visible[chosen].sum(axis=1),
                     cands.visible[chosen].sum(axis=1) * cell.marker_map.points_per_feature, sides,
                     np.degrees(cands.max_angle_rad[chosen]), det, median, missing, len(cands.Q), cands.n_sampled,
                     dict(cands.rejected), tour_length(cands.Q, chosen),
                     {"sampling": t1 - t0, "information": t2 - t1, "selection": t3 - t2,
                      "total": time.perf_counter() - t0})


__all__ = ["CheckPlan", "CheckPlanOptions", "candidate_information", "check_cell", "plan_check_poses"]
