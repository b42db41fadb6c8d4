"""Staged baseline vs. joint graph on one prepared problem: accuracy, learning curves, repeatability.

Both methods see the same detections and the same calibration / validation split. Everything a report shows
is computed here and kept in a :class:`Comparison` (numbers only, no plotting); :func:`fgcal.report.write_report`
turns it into a report folder.

Accuracy references (validation configurations only):

* ``truth`` (simulated data): the tool pose the calibrated model predicts from the joint readings against
  the true tool pose, after the rigid base / tool registration fitted on the *calibration* configurations
  (the same registration as :mod:`fgcal.solvers.evaluate`: base and tool frames are a gauge no camera fixes).
* ``camera`` (always available, the paper's real-world metric, Sec. 4.2.2): the predicted tool pose against
  the tool pose the camera measures in each validation image (marker-map PnP through the method's own
  hand-eye, eq. 36).

Units: positions in mm, angles in deg, reprojection in px, times in s.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from fgcal.errors import InputError
from fgcal.kinematics.lie import adjoint
from fgcal.kinematics.setup import get_setup
from fgcal.metrics import (
    orientation_errors_deg,
    orientation_repeatability_deg,
    per_axis_orientation_errors_deg,
    per_axis_position_errors_mm,
    position_errors_mm,
    position_repeatability_mm,
)
from fgcal.solvers import parallel
from fgcal.solvers.digest import (
    CHECKS_COLUMNS,
    CHOICES_COLUMNS,
    VERDICT_COLUMNS,
    NextSteps,
    checks_rows,
    choices_rows,
    next_steps,
    verdict_summary_rows,
)
from fgcal.solvers.evaluate import registration_to_truth
from fgcal.solvers.inputs import skip_counts
from fgcal.solvers.pipeline import METHODS, SolveOptions, solve_methods
from fgcal.solvers.problem import VisionProblem
from fgcal.solvers.result import CalibrationResult, plain

#: The paper's calibration-set sizes S (Sec. 4.2.2, Figs. 14–17).
PAPER_SIZES: tuple[int, ...] = (6, 10, 12, 15, 17, 20, 22, 25, 27, 30, 32, 35, 37, 40, 42, 45, 47, 50, 52, 55, 57,
                                60, 62, 64, 66, 68, 70)
Progress = Callable[[str, int, int], None]


# ---- per-pose errors ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PoseErrors:
    """Errors of predicted tool poses against a reference, one row per validation pose.

    Attributes:
        reference: ``"truth"`` or ``"camera"`` (see module docstring).
        labels: (m,) configuration index (truth) or image name (camera) of each row.
        position_mm: (m,) ‖P_ref - P_pred‖ [mm]; orientation_deg: (m,) ‖log(R_ref⁻¹ R_pred)‖ [deg].
        position_xyz_mm: (m, 3) signed error along the base x, y, z axes [mm] (Fig. 16).
        orientation_xyz_deg: (m, 3) error rotation about the base x, y, z axes [deg] (Fig. 17).
    """

    reference: str
    labels: list[str]
    position_mm: np.ndarray
    orientation_deg: np.ndarray
    position_xyz_mm: np.ndarray
    orientation_xyz_deg: np.ndarray

    @classmethod
    def between(cls, reference: str, labels: Sequence[str], T_ref: np.ndarray, T_pred: np.ndarray) -> PoseErrors:
        """Errors of (m, 4, 4) predicted poses against (m, 4, 4) reference poses [m]."""
        return cls(reference, [str(x) for x in labels], position_errors_mm(T_ref, T_pred),
                   orientation_errors_deg(T_ref, T_pred), per_axis_position_errors_mm(T_ref, T_pred),
                   per_axis_orientation_errors_deg(T_ref, T_pred))

    def summary(self) -> dict:
        """n, mean / RMS / max of position [mm] and orientation [deg], mean |error| per axis."""
        p, r = self.position_mm, self.orientation_deg
        return {"n": len(p), "position_mean_mm": float(p.mean()), "position_rms_mm": float(np.sqrt(np.mean(p**2))),
                "position_max_mm": float(p.max()), "orientation_mean_deg": float(r.mean()),
                "orientation_rms_deg": float(np.sqrt(np.mean(r**2))), "orientation_max_deg": float(r.max()),
                "position_mean_abs_xyz_mm": np.abs(self.position_xyz_mm).mean(axis=0).tolist(),
                "orientation_mean_abs_xyz_deg": np.abs(self.orientation_xyz_deg).mean(axis=0).tolist()}


def _has_truth(problem: VisionProblem) -> bool:
    return bool(problem.truth) and "robot" in problem.truth and "joints" in problem.truth


def errors_vs_truth(robot: Any, problem: VisionProblem) -> PoseErrors | None:
    """Validation tool-pose errors of ``robot`` against the truth (None without truth / validation poses)."""
    val = np.nonzero(~problem.is_calibration)[0]
    if not _has_truth(problem) or len(val) == 0:
        return None
    G, H = registration_to_truth(robot, problem)
    T_pred = G @ robot.fk(problem.joints[val]) @ H
    T_true = problem.truth["robot"].fk(problem.truth["joints"][val])
    return PoseErrors.between("truth", [str(c) for c in val], T_true, T_pred)


def camera_tool_poses(result: CalibrationResult, problem: VisionProblem, images: Sequence[int]
                      ) -> tuple[list[int], np.ndarray]:
    """Tool poses T_base_tool [m] the camera measures in the given images (PnP + the method's hand-eye, eq. 36).

    Returns the images that gave a PnP pose and their (k, 4, 4) tool poses.
    """
    from fgcal.vision.pnp import pnp_marker_map

    if result.marker_map is None or not result.transforms:
        return [], np.zeros((0, 4, 4))
    camera = result.camera if result.camera is not None else problem.camera
    setup = get_setup(problem.setup)
    X_base, X_tool = result.transforms[setup.base_side], result.transforms[setup.tool_side]
    used, poses = [], []
    for i in images:
        obs = problem.observations[i]
        pnp = pnp_marker_map(obs.marker_ids, obs.corners_px, result.marker_map, camera)
        if not pnp.ok:
            continue
        used.append(int(i))
        poses.append(setup.T_base_tool(pnp.T_cam_target, X_base, X_tool))   # eq. 36, either setup
    return used, (np.stack(poses) if poses else np.zeros((0, 4, 4)))


def errors_vs_camera(result: CalibrationResult, problem: VisionProblem) -> PoseErrors | None:
    """Validation tool-pose errors of the calibrated model against the camera-measured tool poses."""
    images, T_meas = camera_tool_poses(result, problem, problem.images_of(calibration=False))
    if not images or result.robot is None:
        return None
    T_pred = result.robot.fk(problem.joints[problem.config_of_image[images]])
    return PoseErrors.between("camera", [problem.image_names[i] for i in images], T_meas, T_pred)


# ---- parameters -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ParameterTable:
    """Joint twists of one method next to the nominal and (if known) true twists.

    With truth the estimate is moved into the true base frame (twist' = Ad(G) · twist with the registration G
    of :func:`registration_to_truth`), because twists are only defined up to the base gauge; the 1-sigma
    values are those of the unregistered estimate (G is within mm / mrad of identity).

    Attributes:
        names: (p,) ``"<joint>.<wx|wy|wz|vx|vy|vz>"``; ω components unitless, v components [m].
        nominal, estimate, sigma, truth: (p,) values (sigma NaN where the method gives none; truth None).
        registered: True when ``estimate`` was registered to the true base frame.
    """

    names: list[str]
    nominal: np.ndarray
    estimate: np.ndarray
    sigma: np.ndarray
    truth: np.ndarray | None
    registered: bool


def parameter_table(result: CalibrationResult, problem: VisionProblem) -> ParameterTable | None:
    """The twist table of one result (None for a hand-eye-only result)."""
    if result.robot is None:
        return None
    nominal = problem.robot
    comps = ("wx", "wy", "wz", "vx", "vy", "vz")
    names = [f"{j}.{c}" for j in nominal.joint_names for c in comps]
    twists = result.robot.twists
    registered = False
    truth = None
    if _has_truth(problem) and problem.truth["robot"].n_joints == nominal.n_joints:
        G, _ = registration_to_truth(result.robot, problem)
        twists = (adjoint(G) @ twists.T).T
        truth = problem.truth["robot"].twists.ravel()
        registered = True
    index = {n: k for k, n in enumerate(result.parameter_names)}
    sig = np.array([result.parameter_sigmas[index[n]] if n in index and len(result.parameter_sigmas) > index[n]
                    else np.nan for n in names], float)
    if not np.isfinite(sig).any():
        sig = _model_twist_sigmas(result, nominal, G if registered else np.eye(4))
    return ParameterTable(names, nominal.twists.ravel(), twists.ravel(), sig, truth, registered)


def _model_twist_sigmas(result: CalibrationResult, nominal: Any, G: np.ndarray) -> np.ndarray:
    """Twist 1σ of an error-model result (``dh``, ``offsets``, ...: δ instead of twists), chained from its δ
    covariance: Σ_ξ = A D Σ_δ Dᵀ Aᵀ (D = ∂ξ/∂δ, A = Ad(G) per joint for the registration); NaN without one."""
    from fgcal.kinematics.error_model import ErrorModel

    name = (result.metrics.get("model") or {}).get("model", "poe")
    n6 = 6 * nominal.n_joints
    if name == "poe" or result.covariance is None:
        return np.full(n6, np.nan)
    model = ErrorModel.from_name(name, nominal)
    p = model.n_params
    if p == 0 or result.covariance.shape[0] < p or len(result.parameter_values) < p:
        return np.full(n6, np.nan)
    D = model.twist_jacobian(nominal, np.asarray(result.parameter_values[:p], float))
    D = np.kron(np.eye(nominal.n_joints), adjoint(G)) @ D
    return np.sqrt(np.clip(np.einsum("ij,jk,ik->i", D, result.covariance[:p, :p], D), 0, None))


# ---- repeatability ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RepeatabilityRow:
    """Repeatability of one configuration measured by the camera (eqs. 39, 42–44; the paper's Table 2).

    Attributes:
        config: configuration index; label: its first image's name; n_frames: images used.
        position_mm: PR [mm]; orientation_abc_deg: (3,) ±OR_a, OR_b, OR_c about base x, y, z [deg].
    """

    config: int
    label: str
    n_frames: int
    position_mm: float
    orientation_abc_deg: tuple[float, float, float]


def repeatability(result: CalibrationResult, problem: VisionProblem) -> list[RepeatabilityRow]:
    """Table 2 rows for every configuration with at least 2 frames that gave a PnP pose."""
    rows = []
    for c in range(problem.n_configs):
        imgs = np.nonzero(problem.config_of_image == c)[0]
        if len(imgs) < 2:
            continue
        used, T = camera_tool_poses(result, problem, imgs)
        if len(used) < 2:
            continue
        o = orientation_repeatability_deg(T)
        rows.append(RepeatabilityRow(c, problem.image_names[imgs[0]], len(used),
                                     position_repeatability_mm(T[:, :3, 3]), (float(o[0]), float(o[1]), float(o[2]))))
    return rows


# ---- learning curve ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LearningCurve:
    """Validation accuracy of each method calibrated on growing nested subsets of the calibration poses.

    Attributes:
        reference: ``"truth"`` or ``"camera"``; sizes: numbers of calibration configurations used.
        rows: one dict per (method, size): ``method``, ``n_poses``, ``status``, ``converged``, ``solve_s``,
            the :meth:`PoseErrors.summary` keys (NaN when the solve failed), ``validation_reprojection_rms_px``.
        order: the seeded order of calibration configurations; the first n are the subset of size n.
    """

    reference: str
    sizes: list[int]
    rows: list[dict]
    order: list[int]

    def series(self, method: str, key: str, axis: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(sizes, values) of one method and one summary key (``axis`` picks x / y / z of a per-axis key)."""
        xs, ys = [], []
        for r in self.rows:
            if r["method"] != method:
                continue
            v = r.get(key, float("nan"))
            v = v[axis] if axis is not None and isinstance(v, list | tuple) else v
            xs.append(r["n_poses"])
            ys.append(float(v) if v is not None else float("nan"))
        return np.array(xs, int), np.array(ys, float)


def learning_curve_sizes(n_calibration: int, sizes: Sequence[int] | None = PAPER_SIZES) -> list[int]:
    """The sizes of ``sizes`` that fit into n calibration configurations, plus n itself (the full set)."""
    base = PAPER_SIZES if sizes is None else sizes
    out = sorted({int(s) for s in base if 0 < int(s) <= n_calibration})
    if n_calibration not in out and n_calibration >= (min(base) if len(base) else 1):
        out.append(int(n_calibration))
    return out


def restrict_calibration(problem: VisionProblem, keep: Sequence[int]) -> VisionProblem:
    """The problem with only the calibration configurations ``keep`` and all validation configurations.

    Unlike :meth:`VisionProblem.subset` the dropped configurations (and their images) are removed, so the
    validation set stays the same.
    """
    mask = ~problem.is_calibration.copy()
    keep = np.asarray(keep, int)
    if not np.all(problem.is_calibration[keep]):
        raise InputError("restrict_calibration: every kept configuration must be a calibration configuration")
    mask[keep] = True
    new_index = np.full(problem.n_configs, -1, int)
    new_index[mask] = np.arange(int(mask.sum()))
    images = [i for i in range(len(problem.observations)) if mask[problem.config_of_image[i]]]
    truth = dict(problem.truth)
    if "joints" in truth:
        truth["joints"] = np.asarray(truth["joints"])[mask]
    return replace(problem, image_names=[problem.image_names[i] for i in images],
                   config_of_image=new_index[problem.config_of_image[images]], joints=problem.joints[mask],
                   is_calibration=problem.is_calibration[mask], observations=[problem.observations[i] for i in images],
                   truth=truth)


def learning_curve(problem: VisionProblem, sizes: Sequence[int] | None = PAPER_SIZES,
                   methods: Sequence[str] = METHODS, seed: int = 0, progress: Progress | None = None,
                   options: SolveOptions | None = None, client: Any = None) -> LearningCurve:
    """Calibrate both methods on nested seeded subsets of the calibration configurations (Figs. 14–17).

    Args:
        sizes: subset sizes (default the paper's S), capped at the number of calibration configurations.
        seed: seed of the order in which calibration configurations enter the subsets.
        progress: ``f("learning curve", done, total)``.
        options: the solve options (covariances are skipped on the subsets); a subset too small for the
            staged identification starts the graph from the hand-eye on the nominal model.
        client: a ``distributed.Client``: the sizes are solved as parallel tasks (default: the enclosing
            :func:`fgcal.solvers.parallel.using`'s; None: here, one after the other; the same rows either way).
    """
    plan = _compare_plan(problem, methods, sizes, seed, options)
    big_first = sorted(plan.sizes, reverse=True)                     # the longest tasks first
    rows = parallel.run_tasks(_compare_task, big_first, [f"learning curve n={n}" for n in big_first],
                              shared=(problem, plan), client=client, stage="learning curve", progress=progress)
    by_size = dict(zip(big_first, rows, strict=True))
    return LearningCurve(plan.reference, plan.sizes, [r for n in plan.sizes for r in by_size[n]], plan.order)


@dataclass(frozen=True)
class _ComparePlan:
    """What the tasks of a comparison need (sent to the workers once): the methods, the main solve's options,
    the learning curve's sizes, the seeded order of calibration configurations, its accuracy reference and its
    options (covariances, the camera check and the trust checks off: a point reports accuracy only)."""

    methods: tuple[str, ...]
    options: SolveOptions
    sizes: list[int]
    order: list[int]
    reference: str
    curve_options: SolveOptions


def _compare_plan(problem: VisionProblem, methods: Sequence[str], sizes: Sequence[int] | None, seed: int,
                  options: SolveOptions | None) -> _ComparePlan:
    options = options or SolveOptions()
    cal = np.nonzero(problem.is_calibration)[0]
    order = np.random.default_rng(seed).permutation(cal)
    return _ComparePlan(tuple(methods), options, learning_curve_sizes(len(cal), sizes), [int(c) for c in order],
                        "truth" if _has_truth(problem) else "camera",
                        replace(options, graph=replace(options.graph, compute_covariance=False), check_camera=False,
                                trust_checks=False))


def _compare_task(problem: VisionProblem, plan: _ComparePlan, n: int) -> Any:
    """One task of :func:`compare`: ``n == 0`` solves every method on the whole problem -> {method:
    MethodOutcome} (results detached: picklable); ``n > 0`` the learning-curve point of ``n`` configurations ->
    its rows."""
    if n == 0:
        solved = solve_methods(problem, plan.methods, plan.options)
        for o in solved.values():
            if o.result is not None:
                parallel.detach(o.result)
        return solved
    methods = plan.methods
    sub = restrict_calibration(problem, np.sort(np.asarray(plan.order)[:n]))
    solved = solve_methods(sub, methods, plan.curve_options, fallback=True)
    rows: list[dict] = []
    for m in methods:
        row: dict[str, Any] = {"method": m, "n_poses": int(n)}
        outcome = solved.get(m)
        if outcome is not None and outcome.result is not None:
            res, secs = outcome.result, outcome.wall_s
            row["init"] = res.options.get("init", "staged") if m == "graph" else ""
            err = errors_vs_truth(res.robot, sub) if plan.reference == "truth" else errors_vs_camera(res, sub)
            row.update(status=res.status, converged=bool(res.converged), solve_s=float(secs))
            row.update(err.summary() if err is not None else {})
            row["validation_reprojection_rms_px"] = float(res.metrics.get("validation_reprojection_rms_px",
                                                                          math.nan))
        else:
            row.update(status=f"failed: {outcome.error if outcome is not None else 'not run'}",
                       converged=False, solve_s=math.nan)
        rows.append(row)
    return rows


# ---- the comparison -------------------------------------------------------------------------------------
@dataclass
class MethodRun:
    """One method's full solve and everything the report derives from it.

    Attributes:
        method: ``"staged"`` / ``"graph"``; result: the scored :class:`CalibrationResult`; wall_s: wall time [s]
            including the staged initialisation of the graph.
        accuracy: reference (``"truth"``, ``"camera"``, ``"nominal"`` = nominal model vs truth) -> summary dict
            (:meth:`PoseErrors.summary` keys); errors: the same references -> per-pose :class:`PoseErrors`
            (empty for a loaded result).
        parameters: twist table (or None); repeatability: Table 2 rows (empty without repeated frames).
    """

    method: str
    result: CalibrationResult
    wall_s: float = math.nan
    accuracy: dict[str, dict] = field(default_factory=dict)
    errors: dict[str, PoseErrors] = field(default_factory=dict)
    parameters: ParameterTable | None = None
    repeatability: list[RepeatabilityRow] = field(default_factory=list)


@dataclass
class Comparison:
    """Everything a comparison report shows (see :func:`compare`).

    Attributes:
        title: report title; methods: methods in order; runs: method -> :class:`MethodRun`.
        learning_curve: or None; info: dataset facts (counts, setup, seeds, ...); notes: sentences for the reader.
        folders: method -> its saved result folder (the next commands name it; default ``results/<method>``).
    """

    title: str
    methods: list[str]
    runs: dict[str, MethodRun]
    learning_curve: LearningCurve | None = None
    info: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    folders: dict[str, str] = field(default_factory=dict)

    def next_steps(self) -> dict[str, NextSteps]:
        """Method -> what to do with its result (:func:`fgcal.solvers.digest.next_steps`)."""
        ds = self.info.get("dataset")
        return {m: next_steps(r.result, self.folders.get(m, f"results/{m}"), str(ds) if ds else None)
                for m, r in self.runs.items()}

    def next_markdown(self) -> list[str]:
        """Markdown lines of the next steps, one block per method (no method heading for a single one)."""
        out: list[str] = []
        for m, steps in self.next_steps().items():
            if len(self.runs) > 1:
                out += [f"**{_method_name(m)}** ({'usable' if steps.usable else 'not usable'}):", ""]
            out += steps.markdown()
        return out

    @property
    def converged(self) -> bool:
        """True when every method's main solve converged."""
        return all(r.result.converged for r in self.runs.values())

    @property
    def calibrated(self) -> bool:
        """True when every method's verdict is "calibrated" (converged and identifiable, fgcal.solvers.verdict)."""
        return all(r.result.get_verdict().ok for r in self.runs.values())

    def verdict_lines(self) -> list[str]:
        """One line per method that is not calibrated: ``graph: NOT IDENTIFIABLE: joint 6 ... barely moves``."""
        return [f"{m}: {r.result.get_verdict().headline()}" for m, r in self.runs.items()
                if not r.result.get_verdict().ok]

    @property
    def accuracy_reference(self) -> str | None:
        """The main accuracy reference shown first: ``"truth"`` if available, else ``"camera"`` (or None)."""
        for ref in ("truth", "camera"):
            if any(ref in r.accuracy for r in self.runs.values()):
                return ref
        return None

    def to_dict(self) -> dict:
        """Plain-Python summary of all numbers (summary.json); NaN becomes None."""
        runs = {}
        for m, r in self.runs.items():
            res = r.result
            ident = res.identifiability
            runs[m] = {
                "status": res.status, "converged": bool(res.converged), "message": res.message,
                "verdict": res.get_verdict().to_dict(),
                "wall_s": r.wall_s, "timings_s": dict(res.timings), "accuracy": r.accuracy,
                "metrics": {k: v for k, v in res.metrics.items() if k != "per_image_rms_px"},
                "reprojection": reprojection_stats(res),
                "identifiability": None if ident is None else ident.to_dict(),
                "iterations": len(res.history) - 1 if res.history else None,
                "final_cost": res.history[-1].cost if res.history else None,
                "repeatability": [{"config": x.config, "label": x.label, "n_frames": x.n_frames,
                                   "PR_mm": x.position_mm, "OR_abc_deg": list(x.orientation_abc_deg)}
                                  for x in r.repeatability],
            }
        lc = None
        if self.learning_curve is not None:
            lc = {"reference": self.learning_curve.reference, "sizes": self.learning_curve.sizes,
                  "rows": self.learning_curve.rows}
        return _jsonable({"format": "fgcal-comparison/1", "title": self.title, "methods": self.methods,
                          "info": self.info, "notes": self.notes, "runs": runs, "learning_curve": lc})


def reprojection_stats(result: CalibrationResult) -> dict:
    """RMS, median, 95th percentile and max of the per-corner residual length [px] (NaN without residuals)."""
    nan = math.nan
    out = {"n_corners": 0, "rms_px": nan, "median_px": nan, "p95_px": nan, "max_px": nan,
           "validation_rms_px": float(result.metrics.get("validation_reprojection_rms_px", nan))}
    r = result.residuals
    if r is not None and r.unit == "px" and len(r.du):   # tracker residuals (mm, deg) are no reprojection
        n = r.norm
        out.update(n_corners=len(n), rms_px=r.rms(), median_px=float(np.median(n)),
                   p95_px=float(np.percentile(n, 95)), max_px=float(n.max()))
    return out


def _jsonable(obj: Any) -> Any:
    return plain(obj, nan_as_none=True)


def method_run(result: CalibrationResult, problem: VisionProblem, wall_s: float = math.nan) -> MethodRun:
    """Derive everything the report shows about one solved result."""
    run = MethodRun(result.method, result, wall_s)
    if result.robot is not None:
        e = errors_vs_truth(result.robot, problem)
        if e is not None:
            run.errors["truth"] = e
            nominal = errors_vs_truth(problem.robot, problem)
            if nominal is not None:
                run.errors["nominal"] = nominal
        e = errors_vs_camera(result, problem)
        if e is not None:
            run.errors["camera"] = e
    run.accuracy = {k: v.summary() for k, v in run.errors.items()}
    run.parameters = parameter_table(result, problem)
    run.repeatability = repeatability(result, problem)
    return run


def compare(problem: VisionProblem, methods: Sequence[str] = METHODS,
            learning_curve_sizes: Sequence[int] | None = PAPER_SIZES, seed: int = 0,
            progress: Progress | None = None, title: str = "fgcal comparison", info: dict | None = None,
            options: SolveOptions | None = None, client: Any = None) -> Comparison:
    """Run each method on the same problem (same detections, same split) and derive the report's numbers.

    Args:
        problem: from :func:`fgcal.solvers.inputs.prepare` (or the corner simulator).
        methods: any of ``"staged"``, ``"graph"``.
        learning_curve_sizes: calibration-set sizes (default the paper's S, capped at the number of calibration
            configurations, plus the full set); None: no learning curve.
        seed: seed of the order in which calibration configurations enter the learning-curve subsets.
        progress: ``f("compare", done, total)`` per finished task (the main solve, each learning-curve point).
        title, info: report title and extra dataset facts (e.g. the dataset path).
        options: the solve options of every method (refinement, loss, init, ...; default: the defaults), the
            same for the main solves and the learning curve.
        client: a ``distributed.Client``: the main solve and the learning-curve points run as parallel tasks
            (default: the enclosing :func:`fgcal.solvers.parallel.using`'s; None: here, in order; the same numbers).
    Raises:
        InputError: unknown method or no calibration configuration; SolveError: a main solve failed.
    """
    methods = list(dict.fromkeys(methods))
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise InputError(f"methods must be a non-empty subset of {METHODS}, got {methods}")
    n_cal = int(problem.is_calibration.sum())
    n_val = int(problem.n_configs - n_cal)
    if n_cal == 0:
        raise InputError("the problem has no calibration configuration")
    # the main solve (one staged solve, shared by the graph) and each learning-curve point: independent tasks
    curve = learning_curve_sizes is not None and n_val > 0
    plan = _compare_plan(problem, methods, learning_curve_sizes if curve else (), seed, options)
    big_first = sorted(plan.sizes if curve else [], reverse=True)   # the longest first: no idle worker at the end
    done = parallel.run_tasks(_compare_task, [0, *big_first], [f"solve {' + '.join(methods)}",
                                                               *(f"learning curve n={n}" for n in big_first)],
                              shared=(problem, plan), client=client, stage="compare", progress=progress)
    solved, by_size = done[0], dict(zip(big_first, done[1:], strict=True))
    sizes = sorted(by_size)
    runs = {m: method_run(o.result, problem, o.wall_s) for m, o in solved.items()}
    counts = np.bincount(problem.config_of_image, minlength=problem.n_configs)
    facts = {"setup": problem.setup, "robot": problem.robot.name, "n_configurations": problem.n_configs,
             "n_calibration_configurations": n_cal, "n_validation_configurations": n_val,
             "n_images": len(problem.observations), "max_frames_per_configuration": int(counts.max()),
             **skip_counts(problem.image_names, problem.skipped), "has_truth": _has_truth(problem),
             "pixel_sigma_px": problem.pixel_sigma_px, "joint_sigma_rad": problem.joint_sigma_rad,
             "learning_curve_seed": seed, **(info or {})}
    notes = []
    if n_val == 0:
        notes.append("The problem has no validation configuration: accuracy on held-out poses is not available.")
    if not _has_truth(problem):
        notes.append("No truth: accuracy is measured against the tool poses the camera sees in the validation "
                     "images (the paper's real-world metric), in each method's own frames.")
    if counts.max() < 2:
        notes.append("No configuration has repeated frames (several images with the same pose_id): the "
                     "repeatability table (the paper's Table 2) is skipped.")
    if "staged" in runs:
        notes.append("Staged reprojection residuals are those of a PnP pose fitted to each image; the graph's are "
                     "predicted by the calibrated model from the joint readings. The validation RMS (predicted "
                     "from the readings for both) is the comparable number.")
    lc = None
    if curve:
        lc = LearningCurve(plan.reference, sizes, [r for n in sizes for r in by_size[n]], plan.order)
    elif learning_curve_sizes is not None:
        notes.append("Learning curve skipped: it needs validation configurations.")
    return Comparison(title, methods, runs, lc, facts, notes)


def comparison_from_results(results: Sequence[CalibrationResult], title: str = "fgcal result",
                            info: dict | None = None, folders: dict[str, str] | None = None) -> Comparison:
    """A comparison of saved results (no problem: accuracy from their stored metrics, no per-pose data);
    ``folders``: method -> the result folder it was loaded from (named by the next commands)."""
    runs = {}
    for res in results:
        run = MethodRun(res.method, res, float(res.timings.get("wall_total", math.nan)))
        for key, ref in (("validation_vs_truth", "truth"), ("validation_vs_truth_nominal_model", "nominal")):
            if isinstance(res.metrics.get(key), dict):
                run.accuracy[ref] = dict(res.metrics[key])
        if res.robot is not None:
            comps = ("wx", "wy", "wz", "vx", "vy", "vz")
            names = [f"{j}.{c}" for j in res.robot.joint_names for c in comps]
            index = {n: k for k, n in enumerate(res.parameter_names)}
            sig = np.array([res.parameter_sigmas[index[n]] if n in index else np.nan for n in names], float)
            run.parameters = ParameterTable(names, np.full(len(names), np.nan), res.robot.twists.ravel(), sig,
                                            None, False)
        runs[res.method] = run
    notes = ["Rendered from a saved result folder: per-pose errors, repeatability and learning curves need the "
             "dataset (run `fgcal compare`)."]
    return Comparison(title, list(runs), runs, None, dict(info or {}), notes, dict(folders or {}))


# ---- tables ---------------------------------------------------------------------------------------------
@dataclass
class Table:
    """One report table: raw cell values (str / int / float; NaN or None = not available).

    Attributes:
        key: file stem of its CSV (``data/<key>.csv``); title; columns (units in the names); rows; note.
    """

    key: str
    title: str
    columns: list[str]
    rows: list[list[Any]]
    note: str = ""


def _get(d: dict | None, key: str, axis: int | None = None) -> float:
    if not d or key not in d or d[key] is None:
        return math.nan
    v = d[key]
    if axis is not None:
        return float(v[axis]) if isinstance(v, list | tuple) and len(v) > axis else math.nan
    return float(v)


_REF_NAME = {"truth": "true tool pose", "camera": "camera-measured tool pose"}
_METHOD_NAME = {"staged": "staged (paper)", "graph": "joint graph", "nominal": "nominal model"}


def _method_name(m: str) -> str:
    return _METHOD_NAME.get(m, m)


def verdict_tables(comp: Comparison) -> list[Table]:
    """The verdict of each method, its checks and the defaults' cross-validated choices (what to read first)."""
    runs = [(_method_name(m), r.result) for m, r in comp.runs.items()]
    tables = [Table("verdict", "Verdict", VERDICT_COLUMNS, verdict_summary_rows(runs),
                    "CALIBRATED / NOT TRUSTED / NOT CONVERGED / NOT IDENTIFIABLE (docs/trust.md); predicted: the "
                    "mean validation ΔP after the base / tool registration, from the covariance (what fgcal plan "
                    "predicts).")]
    checks = [[name, *row] for name, res in runs for row in checks_rows(res.get_verdict())]
    if checks:
        tables.append(Table("checks", "Checks", ["method", *CHECKS_COLUMNS], checks,
                            "The checks of the result against its data, failed ones first (docs/trust.md)."))
    choices = [[name, *row] for name, res in runs for row in choices_rows(res.metrics)]
    if choices:
        tables.append(Table("choices", "Choices", ["method", *CHOICES_COLUMNS], choices,
                            "Defaults decided on this dataset by grouped cross-validation over the calibration "
                            "configurations (baseline first; another candidate only when better by more than one "
                            "paired SE)."))
    return tables


def _status_table(comp: Comparison) -> list[Table]:
    """Solver status per method (final cost with its name and unit)."""
    tables: list[Table] = []
    rows = []
    for m, r in comp.runs.items():
        res = r.result
        rows.append([_method_name(m), res.status, "yes" if res.converged else "no",
                     len(res.history) - 1 if res.history else math.nan,
                     res.history[-1].cost if res.history else math.nan, r.wall_s,
                     res.message or "—"])
    last = {m: r.result.history[-1] for m, r in comp.runs.items() if r.result.history}
    costs = sorted(f"{_method_name(m)}: {h.cost_name} [{h.cost_unit}]"
                   for m, h in last.items())
    tables.append(Table("status", "Solver status", ["method", "status", "converged", "iterations", "final cost",
                                                    "wall time [s]", "message"], rows,
                        "Final cost: " + "; ".join(costs) + " (whitened cost: ½Σ‖r/σ‖² over all whitened "
                        "residuals)."))
    return tables


def _accuracy_tables(comp: Comparison) -> list[Table]:
    """Validation accuracy and per-axis errors against each reference."""
    tables: list[Table] = []
    acc, axes = [], []
    for ref in ("truth", "camera"):
        per = [(m, r.accuracy[ref]) for m, r in comp.runs.items() if ref in r.accuracy]
        nominal = next((r.accuracy["nominal"] for r in comp.runs.values() if "nominal" in r.accuracy), None)
        if ref == "truth" and nominal is not None and per:
            per.append(("nominal", nominal))
        for m, s in per:
            acc.append([_method_name(m), _REF_NAME[ref], int(_get(s, "n")) if _finite(_get(s, "n")) else math.nan,
                        *[_get(s, k) for k in ("position_mean_mm", "position_rms_mm", "position_max_mm",
                                               "orientation_mean_deg", "orientation_rms_deg", "orientation_max_deg")]])
            axes.append([_method_name(m), _REF_NAME[ref],
                         *[_get(s, "position_mean_abs_xyz_mm", k) for k in range(3)],
                         *[_get(s, "orientation_mean_abs_xyz_deg", k) for k in range(3)]])
    if acc:
        tables.append(Table("accuracy", "Validation accuracy (eqs. 37–38)",
                            ["method", "reference", "poses", "ΔP mean [mm]", "RMS [mm]", "max [mm]", "ΔR mean [deg]",
                             "RMS [deg]", "max [deg]"], acc,
                            "Against the true tool pose after a base/tool registration fitted on the calibration "
                            "poses; against the camera in each method's own hand-eye frames."))
        tables.append(Table("per_axis", "Per-axis validation errors (Figs. 16–17)",
                            ["method", "reference", "|x| [mm]", "|y| [mm]", "|z| [mm]", "about x [deg]",
                             "about y [deg]", "about z [deg]"], axes, "Mean absolute error along / about the base "
                            "axes."))
    return tables


def _reprojection_table(comp: Comparison) -> list[Table]:
    """Reprojection error statistics per method [px]."""
    tables: list[Table] = []
    rows = []
    for m, r in comp.runs.items():
        s = reprojection_stats(r.result)
        rows.append([_method_name(m), s["n_corners"], s["rms_px"], s["median_px"], s["p95_px"], s["max_px"],
                     s["validation_rms_px"]])
    tables.append(Table("reprojection", "Reprojection error", ["method", "corners", "RMS [px]", "median [px]",
                                                                "95th pct [px]", "max [px]", "validation RMS [px]"],
                        rows, "Calibration images; validation RMS: validation corners predicted from the joint "
                        "readings by the calibrated model."))
    return tables


def _parameter_table(comp: Comparison) -> list[Table]:
    """Estimated twists (deviations from nominal when a nominal exists)."""
    tables: list[Table] = []
    ptabs = {m: r.parameters for m, r in comp.runs.items() if r.parameters is not None}
    if ptabs:
        first = next(iter(ptabs.values()))
        truth = next((t.truth for t in ptabs.values() if t.truth is not None), None)
        has_nominal = bool(np.isfinite(first.nominal).all())
        if has_nominal:
            cols = ["parameter", "nominal"] + (["truth − nominal"] if truth is not None else [])
            for m in ptabs:
                cols += [f"{_method_name(m)} − nominal", f"{_method_name(m)} 1σ"]
            rows = []
            for k, name in enumerate(first.names):
                row: list[Any] = [name, first.nominal[k]]
                row += [1e3 * (truth[k] - first.nominal[k])] if truth is not None else []
                for t in ptabs.values():
                    row += [1e3 * (t.estimate[k] - t.nominal[k]), 1e3 * t.sigma[k]]
                rows.append(row)
            title = "Estimated joint twists: deviations from nominal [×10⁻³ for ω, mm for v]"
        else:
            cols = ["parameter"] + [c for m in ptabs for c in (f"{_method_name(m)}", f"{_method_name(m)} 1σ")]
            rows = [[name, *[x for t in ptabs.values() for x in (t.estimate[k], t.sigma[k])]]
                    for k, name in enumerate(first.names)]
            title = "Estimated joint twists [ω unitless, v in m]"
        reg = any(t.registered for t in ptabs.values())
        tables.append(Table("parameters", title, cols, rows,
                            "Estimates registered to the true base frame (twists are defined up to the base gauge); "
                            "nominal in [-] / [m]; the staged pipeline gives no 1σ." if reg else
                            "Twists in each method's base frame; nominal in [-] / [m]."))
    return tables


#: error-model parameter suffix -> (unit label, factor from SI) for the model-parameter table
_MODEL_UNITS = {"axis_a1": ("mrad", 1e3), "axis_a2": ("mrad", 1e3), "line_t1": ("mm", 1e3), "line_t2": ("mm", 1e3),
                "offset": ("mrad", 1e3), "gain": ("ppm", 1e6), "compliance": ("µrad/Nm", 1e6),
                "payload.mass": ("kg", 1.0), "gravity.tilt_a1": ("mrad", 1e3), "gravity.tilt_a2": ("mrad", 1e3)}


def _model_unit(name: str) -> tuple[str, float] | None:
    return next((u for suffix, u in _MODEL_UNITS.items() if name == suffix or name.endswith("." + suffix)), None)


def model_tables(comp: Comparison) -> list[Table]:
    """The kinematic error model of each method (docs/error-models.md): its name and physical values
    (compliances in µrad/Nm with 1σ), its parameters with 1σ in physical units (the ``poe`` twists are in the
    parameter table), and the cross-validation table when ``--model auto`` / select-model ran."""
    tables: list[Table] = []
    rows, prows = [], []
    for m, r in comp.runs.items():
        mod = r.result.metrics.get("model")
        if not mod:
            continue
        sig = mod.get("compliance_sigma_urad_per_nm", {})
        comp_txt = "; ".join(f"{j} {v:.2f} ± {sig[j]:.2f}" if j in sig else f"{j} {v:.2f}"
                             for j, v in mod.get("compliance_urad_per_nm", {}).items())
        gains = mod.get("joint_gain_ppm") or []
        rows.append([_method_name(m), mod.get("model", "poe"), mod.get("n_parameters", math.nan), comp_txt or "—",
                     float(np.max(np.abs(gains))) if len(gains) else math.nan, mod.get("payload_kg", math.nan),
                     mod.get("gravity_tilt_mrad", math.nan)])
        res = r.result
        for k, name in enumerate(res.parameter_names):
            unit = _model_unit(name)
            if unit is None or k >= len(res.parameter_values):
                continue
            sd = res.parameter_sigmas[k] if k < len(res.parameter_sigmas) else math.nan
            prows.append([_method_name(m), name, unit[0], unit[1] * float(res.parameter_values[k]),
                          unit[1] * float(sd)])
    if rows:
        tables.append(Table("error_model", "Kinematic error model", ["method", "model", "parameters",
                                                                    "compliance [µrad/Nm] (1σ)", "max |gain| [ppm]",
                                                                    "payload [kg]", "gravity tilt [mrad]"], rows,
                            "docs/error-models.md; compliance sigmas are marginals assuming the measurement sigmas; "
                            "gains are ‖ω‖ − 1 of the calibrated twists."))
    if prows:
        tables.append(Table("model_parameters", "Error-model parameters (deviations from the nominal robot)",
                            ["method", "parameter", "unit", "estimate", "1σ"], prows,
                            "dh: axis tilts and line shifts per joint; offsets; compliance c [µrad/Nm]; 1σ from the "
                            "graph's marginal covariance (— without one)."))
    for m, r in comp.runs.items():
        sel = r.result.metrics.get("model_selection")
        if not sel:
            continue
        u = sel.get("unit", "mm")
        truth = any("truth_position_mean_mm" in x.get("blocked", {}) for x in sel["rows"])
        cols = ["model", "prior scale", "free params", "rank", "cond", f"k-fold mean [{u}]", f"blocked mean [{u}]",
                f"blocked SE [{u}]", f"blocked max [{u}]"] + (["blocked truth ΔP [mm]"] if truth else [])
        srows = [[x["model"], "none" if x["prior_scale"] is None else x["prior_scale"], x["free_parameters"],
                  x["rank"], x["cond"], x["kfold"][f"mean_{u}"], x["blocked"][f"mean_{u}"], x["blocked"][f"se_{u}"],
                  x["blocked"][f"max_{u}"]] + ([x["blocked"].get("truth_position_mean_mm", math.nan)] if truth else [])
                 for x in sel["rows"]]
        tables.append(Table(f"model_selection_{m}", f"Model selection by cross-validation ({_method_name(m)}): "
                            f"chosen {sel['chosen_model']}, prior scale {sel['chosen_prior_scale']}", cols, srows,
                            f"{sel['reason']}. Splits grouped by configuration: k-fold and blocked (held-out joint-"
                            "range extremes); " + ("held-out reprojection RMS [px]." if u == "px" else
                                                   "held-out position error [mm].")))
    return tables


def _identifiability_table(comp: Comparison) -> list[Table]:
    """Rank, condition number and undetermined directions per method."""
    tables: list[Table] = []
    rows = []
    for m, r in comp.runs.items():
        i = r.result.identifiability
        if i is None:
            continue
        dirs = i.describe_directions() if len(i.unidentifiable) else []
        rows.append([_method_name(m), i.n_parameters, i.rank, i.condition_number,
                     float(np.min(i.singular_values)) if len(i.singular_values) else math.nan,
                     "; ".join(dirs) if dirs else "none"])
    if rows:
        tables.append(Table("identifiability", "Identifiability", ["method", "parameters", "rank",
                                                                   "condition number", "smallest s [-]",
                                                                   "undetermined directions"], rows))
    return tables


def _timings_table(comp: Comparison) -> list[Table]:
    """Run time per stage and method [s]."""
    tables: list[Table] = []
    stages = list(dict.fromkeys(k for r in comp.runs.values() for k in r.result.timings))
    rows = [[_method_name(m), *[r.result.timings.get(s, math.nan) for s in stages], r.wall_s]
            for m, r in comp.runs.items()]
    tables.append(Table("timings", "Run times [s]", ["method", *[f"{s} [s]" for s in stages], "wall [s]"], rows,
                        "Wall time includes scoring; the graph's includes its staged initialisation."))
    return tables


def _learning_curve_table(comp: Comparison) -> list[Table]:
    """The learning curve as a table (empty without one)."""
    tables: list[Table] = []
    lc = comp.learning_curve
    if lc is not None:
        cols = ["calibration poses"]
        for m in comp.methods:
            cols += [f"{_method_name(m)} ΔP [mm]", f"{_method_name(m)} ΔR [deg]", f"{_method_name(m)} status"]
        rows = []
        reasons: dict[str, str] = {}
        for n in lc.sizes:
            row = [n]
            for m in comp.methods:
                r = next((x for x in lc.rows if x["method"] == m and x["n_poses"] == n), {})
                status = r.get("status", "—")
                if status.startswith("failed"):
                    reasons.setdefault(_method_name(m), status.removeprefix("failed: "))
                    status = "failed"
                status += " (hand-eye init)" if r.get("init") == "hand-eye" else ""
                row += [_get(r, "position_mean_mm"), _get(r, "orientation_mean_deg"), status]
            rows.append(row)
        tables.append(Table("learning_curve", f"Learning curve (validation vs. {_REF_NAME[lc.reference]})", cols,
                            rows, "Nested subsets in a seeded random order; every point uses the same validation "
                            "poses." + "".join(f" {m} failed: {why}." for m, why in reasons.items())
                            + (" Hand-eye init: the graph started from nominal twists and a PnP hand-eye because the "
                               "staged pipeline had too few poses." if any(r.get("init") == "hand-eye"
                                                                             for r in lc.rows) else "")))
    return tables


def _repeatability_tables(comp: Comparison) -> list[Table]:
    """The paper's Table 2 per method (empty without repeated frames)."""
    tables: list[Table] = []
    for m, r in comp.runs.items():
        if not r.repeatability:
            continue
        rows = [[chr(ord("A") + k) if k < 26 else str(k + 1), x.label, x.n_frames, x.position_mm,
                 *[f"±{v:.4g}" for v in x.orientation_abc_deg]] for k, x in enumerate(r.repeatability)]
        pr = np.array([x.position_mm for x in r.repeatability])
        orr = np.array([x.orientation_abc_deg for x in r.repeatability])
        rows.append(["mean", "—", int(np.sum([x.n_frames for x in r.repeatability])), float(pr.mean()),
                     *[f"±{v:.4g}" for v in orr.mean(axis=0)]])
        tables.append(Table(f"repeatability_{m}", f"Repeatability measured with the {_method_name(m)} calibration "
                            "(Table 2 layout)", ["configuration", "first image", "frames", "PR [mm]",
                                                  "OR_a [deg]", "OR_b [deg]", "OR_c [deg]"], rows,
                            "Eq. 39 (PR) and eqs. 42–44 (OR about the base x, y, z axes) over the repeated frames "
                            "of each configuration, tool poses measured by PnP through the calibrated hand-eye."))
    return tables


def report_tables(comp: Comparison) -> list[Table]:
    """The report's tables in order (shared by the Markdown and HTML writers and the CSV files)."""
    tables = [Table("overview", "Dataset and setup", ["item", "value"],
                    [[k.replace("_", " "), v] for k, v in comp.info.items()])]
    for part in (verdict_tables, _status_table, _accuracy_tables, _reprojection_table, _parameter_table, model_tables,
                 _identifiability_table, _timings_table, _learning_curve_table, _repeatability_tables):
        tables += part(comp)
    return tables


def _finite(x: Any) -> bool:
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(x, bool) and math.isfinite(x)


#: The report's sections: (title, items); an item is ``"figure:<key>"``, ``"table:<key>"`` or
#: ``"tables:<prefix>"`` (every table whose key starts with the prefix). Missing items are left out.
SECTIONS: list[tuple[str, list[str]]] = [
    ("Verdict", ["table:verdict", "table:checks", "table:choices"]),
    ("Summary", ["table:status", "table:accuracy", "figure:accuracy"]),
    ("Learning curve", ["figure:learning_curve", "figure:learning_curve_axes", "table:learning_curve"]),
    ("Per-axis errors", ["table:per_axis", "figure:per_axis"]),
    ("Reprojection error", ["table:reprojection", "figure:reprojection"]),
    ("Estimated parameters", ["figure:parameters", "table:parameters"]),
    ("Kinematic error model", ["table:error_model", "table:model_parameters", "tables:model_selection_"]),
    ("Identifiability and correlation", ["table:identifiability", "figure:singular_values", "figure:correlation"]),
    ("Convergence and run times", ["figure:convergence", "table:timings", "figure:timings"]),
    ("Repeatability", ["tables:repeatability_"]),
    ("Dataset", ["table:overview"]),
]


def section_items(items: list[str], tables: dict[str, Table], figures: dict[str, Any]) -> list[tuple[str, Any]]:
    """Resolve one section's items to ``("table", Table)`` / ``("figure", FigureFile)`` pairs that exist."""
    out: list[tuple[str, Any]] = []
    for item in items:
        kind, key = item.split(":", 1)
        if kind == "table" and key in tables:
            out.append(("table", tables[key]))
        elif kind == "tables":
            out += [("table", t) for k, t in tables.items() if k.startswith(key)]
        elif kind == "figure" and key in figures:
            out.append(("figure", figures[key]))
    return out
