"""Staged baseline vs. joint graph on one prepared problem: accuracy, learning curves, repeatability.

Both methods see the same detections and the same calibration / validation split. Everything a report shows
is computed here and kept in a :class:`Comparison` (numbers only, no plotting); :func:`fgcal.report.write_report`
turns it into a report folder.

Accuracy references (validation configurations only):

* ``truth`` (simulated data): the tool pose the calibrated model predicts from the joint readings against
  the true tool pose, after the rigid base / tool registration fitted on the *calibration* configurations
  (the same registration as :mod:`fgcal.solvers.camera.evaluate`: base and tool frames are a gauge no camera fixes).
* ``camera`` (always available, the paper's real-world metric, Sec. 4.2.2): the predicted tool pose against
  the tool pose the camera measures in each validation image (marker-map PnP through the method's own
  hand-eye, eq. 36).

Units: positions in mm, angles in deg, reprojection in px, times in s.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from fgcal.errors import FgcalError, InputError
from fgcal.kinematics.lie import adjoint
from fgcal.metrics import (
    orientation_repeatability_deg,
    position_repeatability_mm,
)
from fgcal.records.comparison import (
    Comparison,
    LearningCurve,
    MethodRun,
    ParameterTable,
    PoseErrors,
    RepeatabilityRow,
)
from fgcal.records.problem import VisionProblem
from fgcal.records.result import CalibrationResult
from fgcal.solvers.camera.evaluate import registration_to_truth
from fgcal.solvers.core import parallel
from fgcal.solvers.core.choices import replay_options
from fgcal.solvers.core.inputs import skip_counts
from fgcal.solvers.pipeline import (
    METHODS,
    Init,
    MethodOutcome,
    SolveOptions,
    solve_problem,
    staged_start,
    staged_verdict,
)

#: The paper's calibration-set sizes S (Sec. 4.2.2, Figs. 14–17).
PAPER_SIZES: tuple[int, ...] = (6, 10, 12, 15, 17, 20, 22, 25, 27, 30, 32, 35, 37, 40, 42, 45, 47, 50, 52, 55, 57,
                                60, 62, 64, 66, 68, 70)
#: The learning-curve sizes of ``fgcal demo`` (its dataset has 70 calibration configurations; ``--sizes``).
DEMO_SIZES: tuple[int, ...] = (6, 10, 15, 20, 30, 40, 50, 60, 70)
Progress = Callable[[str, int, int], None]
log = logging.getLogger(__name__)


# ---- per-pose errors ----------------------------------------------------------------------------------------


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
    setup = problem.setup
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
    model = result.error_model
    n6 = 6 * nominal.n_joints
    if model is None or model.free_twists or result.covariance is None:
        return np.full(n6, np.nan)
    p = model.n_params
    if p == 0 or result.covariance.shape[0] < p or len(result.parameter_values) < p:
        return np.full(n6, np.nan)
    D = model.twist_jacobian(nominal, np.asarray(result.parameter_values[:p], float))
    D = np.kron(np.eye(nominal.n_joints), adjoint(G)) @ D
    return np.sqrt(np.clip(np.einsum("ij,jk,ik->i", D, result.covariance[:p, :p], D), 0, None))


# ---- repeatability ----------------------------------------------------------------------------------------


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
        options: the solve options (covariances are skipped on the subsets; the subsets replay the full set's
            cross-validated choices, :func:`_run_curve`); a subset too small for the staged identification starts
            the graph from the hand-eye on the nominal model.
        client: a ``distributed.Client``: the sizes are solved as parallel tasks (default: the enclosing
            :func:`fgcal.solvers.core.parallel.using`'s; None: here, one after the other; the same rows either way).
    """
    plan = _compare_plan(problem, methods, sizes, seed, options)
    by_size = _run_curve(problem, plan, False, client, "learning curve", progress)[2]
    return LearningCurve(plan.reference, plan.sizes, [r for n in plan.sizes for r in by_size[n]], plan.order)


def _run_curve(problem: VisionProblem, plan: _ComparePlan, with_main: bool, client: Any, stage: str,
               progress: Progress | None
               ) -> tuple[dict[str, MethodOutcome] | None, dict[str, MethodRun] | None, dict[int, list[dict]]]:
    """The learning-curve points (and with ``with_main`` the main solve): the full calibration set first, with the
    defaults' cross-validated choices — with ``with_main`` its rows are the main solve's, not solved again — then
    every smaller set with those choices replayed (:func:`fgcal.solvers.core.choices.replay_options`: a point
    measures what fewer poses do to the method as it is configured on this dataset, not what the CV would pick on
    6 poses), the largest first. Returns the main solve's outcomes and runs (None without ``with_main``) and the
    rows by size.

    One graph of tasks (:func:`fgcal.solvers.core.parallel.run_graph`): the full set's staged start, then its
    graph (the longest chain; first in priority); next to them every smaller point's staged part (it needs no
    choices) and the main staged verdict; each smaller point's graph part when its staged part and the full set's
    choices are there. Serially the same tasks in list order: the same numbers."""
    full, rest = max(plan.sizes), sorted(plan.sizes, reverse=True)[1:]
    head = 0 if with_main else full
    tasks, at = _main_tasks(plan, head)
    replay = None
    if rest and "graph" in plan.methods:
        replay = len(tasks)
        tasks.append(parallel.Task("choices of the full set", _replay_task, (parallel.After(at["graph"]),), MAIN))
    points = {}
    for k, n in enumerate(rest):      # the largest (longest) first among the ready ones
        if _needs_staged(plan, n):
            tasks.append(parallel.Task(f"learning curve n={n} staged", _staged_point_task, (n,), len(rest) - k))
        staged = parallel.After(len(tasks) - 1) if _needs_staged(plan, n) else None
        points[n] = len(tasks)
        tasks.append(parallel.Task(f"learning curve n={n}", _point_task,
                                   (n, staged, None if replay is None else parallel.After(replay)),
                                   MAIN // 2 + len(rest) - k))
    values = _run(tasks, problem, plan, client, stage, progress)
    if with_main:
        main, runs = _main_outcomes(plan, values, at), _main_runs(values, at)
        rows = _curve_rows(problem, plan, full, main)[0]
    else:
        main, runs, rows = None, None, values[at["graph"]][0] if "graph" in at else values[at["point"]][0]
    by_size = {full: rows}
    by_size.update((n, values[i][0]) for n, i in points.items())
    return main, runs, by_size


#: the priority of the chain the learning curve waits for (the full set's staged start -> graph -> its choices); the
#: curve points' graph parts come next (largest first), then the main staged verdict, then the points' staged parts
MAIN = 1000


def _run(tasks: list[parallel.Task], problem: VisionProblem, plan: _ComparePlan, client: Any, stage: str,
         progress: Progress | None) -> list[Any]:
    """The tasks on ``client`` with ``(problem, plan)`` sent once (the order of the list is a serial order: every
    task after those it needs)."""
    return parallel.run_graph(tasks, shared=(problem, plan), client=client, stage=stage, progress=progress)


def _needs_staged(plan: _ComparePlan, n: int) -> bool:
    options = plan.options if n == 0 else plan.curve_options
    return "staged" in plan.methods or options.init is Init.STAGED


def _main_tasks(plan: _ComparePlan, n: int) -> tuple[list[parallel.Task], dict[str, int]]:
    """The tasks of the solve of the whole calibration set: ``n == 0`` the main solve (its staged start, its graph,
    the staged verdict next to the graph, then each method's report numbers, :func:`method_run`), ``n > 0`` the
    full set's learning-curve point with the curve options (its staged part, its graph part with the
    cross-validated choices). Returns the tasks and their indices by part (``staged``, ``graph``, ``verdict``,
    ``run graph``, ``run staged``; ``graph`` is the part whose value carries the choices)."""
    tasks: list[parallel.Task] = []
    at: dict[str, int] = {}
    if n > 0:
        if _needs_staged(plan, n):
            at["staged"] = len(tasks)
            tasks.append(parallel.Task(f"learning curve n={n} staged", _staged_point_task, (n,), MAIN))
        at["graph" if "graph" in plan.methods else "point"] = len(tasks)
        staged = parallel.After(at["staged"]) if "staged" in at else None
        tasks.append(parallel.Task(f"learning curve n={n}", _point_task, (n, staged, None), MAIN))
        return tasks, at
    if _needs_staged(plan, 0):
        at["staged"] = len(tasks)
        tasks.append(parallel.Task("solve staged", _main_staged_task, (0,), MAIN))
    staged = parallel.After(at["staged"]) if "staged" in at else None
    if "graph" in plan.methods:
        at["graph"] = len(tasks)
        start = staged if plan.options.init is Init.STAGED else None
        tasks.append(parallel.Task("solve graph", _main_graph_task, (start,), MAIN))
    if "staged" in plan.methods:
        at["verdict"] = len(tasks)
        tasks.append(parallel.Task("staged verdict", _main_verdict_task, (staged,), MAIN // 4))
    for m, part in (("graph", "graph"), ("staged", "verdict")):     # in the worker that has the result
        if part in at:
            at[f"run {m}"] = len(tasks)
            tasks.append(parallel.Task(f"report numbers {m}", _method_run_task, (parallel.After(at[part]),),
                                       MAIN // 4))
    return tasks, at


def _main_outcomes(plan: _ComparePlan, values: list[Any], at: dict[str, int]) -> dict[str, MethodOutcome]:
    """{method: MethodOutcome} of the main solve from its tasks' values (as :func:`solve_methods` returns them)."""
    out = {"staged": values[at["verdict"]] if "verdict" in at else None,
           "graph": values[at["graph"]] if "graph" in at else None}
    return {m: out[m] for m in plan.methods if out[m] is not None}


def _main_runs(values: list[Any], at: dict[str, int]) -> dict[str, MethodRun]:
    """{method: MethodRun} of the main solve (in the order of the methods' outcomes) from its tasks' values."""
    return {m: values[at[f"run {m}"]] for m in ("staged", "graph") if f"run {m}" in at}


def _method_run_task(problem: VisionProblem, plan: _ComparePlan, outcome: MethodOutcome) -> MethodRun:
    """The report's numbers of one main result (:func:`method_run`)."""
    return method_run(outcome.result, problem, outcome.wall_s)


def _main_staged_task(problem: VisionProblem, plan: _ComparePlan, _: int) -> tuple[CalibrationResult, float]:
    """The main solve's staged start (:func:`fgcal.solvers.pipeline.staged_start`) and its wall time [s]."""
    t0 = time.perf_counter()
    staged = staged_start(problem, plan.options)
    return staged, time.perf_counter() - t0


def _main_verdict_task(problem: VisionProblem, plan: _ComparePlan, staged: tuple[CalibrationResult, float]
                       ) -> MethodOutcome:
    """The main staged result with its verdict (:func:`fgcal.solvers.pipeline.staged_verdict`), as the staged
    method's outcome (its wall time: start + verdict)."""
    result, secs = staged
    t0 = time.perf_counter()
    staged_verdict(problem, plan.options, result)
    result.note_options(init=plan.options.init.value)
    return MethodOutcome(parallel.detach(result), secs + time.perf_counter() - t0)


def _main_graph_task(problem: VisionProblem, plan: _ComparePlan, staged: tuple[CalibrationResult, float] | None
                     ) -> MethodOutcome:
    """The main graph solve from the staged start (or as ``plan.options.init`` says), result detached."""
    start, secs = staged if staged is not None else (None, 0.0)
    t0 = time.perf_counter()
    graph = solve_problem(problem, "graph", options=plan.options, staged=start)
    return MethodOutcome(parallel.detach(graph), secs + time.perf_counter() - t0)


def _replay_task(problem: VisionProblem, plan: _ComparePlan, solved: Any) -> Any:
    """The full set's cross-validated choices (:class:`~fgcal.solvers.core.choices.ChosenSettings` or None) from
    its graph task's value (the main graph's MethodOutcome or a point's (rows, choices))."""
    if isinstance(solved, MethodOutcome):
        return solved.result.replay if solved.result is not None else None
    return solved[1]


def _staged_point_task(problem: VisionProblem, plan: _ComparePlan, n: int) -> MethodOutcome:
    """The staged part of the learning-curve point of ``n`` configurations: as :func:`solve_methods` with
    ``fallback`` (a failure recorded: the graph part then starts from the hand-eye)."""
    sub = restrict_calibration(problem, np.sort(np.asarray(plan.order)[:n]))
    t0 = time.perf_counter()
    try:
        staged = solve_problem(sub, "staged", options=plan.curve_options)
    except FgcalError as exc:
        log.info("staged solve failed (%s); the graph starts from the hand-eye on the nominal model", exc)
        return MethodOutcome(None, error=str(exc))
    return MethodOutcome(parallel.detach(staged), time.perf_counter() - t0)


def _point_task(problem: VisionProblem, plan: _ComparePlan, n: int, staged: MethodOutcome | None, replay: Any
                ) -> tuple[list[dict], Any]:
    """The learning-curve point of ``n`` configurations from its staged part: the graph part (with the full set's
    choices ``replay``, when given) -> (its rows, the graph's ChosenSettings or None)."""
    sub = restrict_calibration(problem, np.sort(np.asarray(plan.order)[:n]))
    if replay is not None:
        plan = replace(plan, curve_options=replay_options(plan.curve_options, replay), replayed=True)
    options = plan.curve_options
    solved: dict[str, MethodOutcome] = {}
    if staged is not None:
        solved["staged"] = staged
        if staged.result is None:
            options = replace(options, init=Init.HAND_EYE)
    if "graph" in plan.methods:
        start = staged.result if staged is not None and options.init is Init.STAGED else None
        t0 = time.perf_counter()
        try:
            graph = solve_problem(sub, "graph", options=options, staged=start)
            wall = (staged.wall_s if start is not None else 0.0) + time.perf_counter() - t0
            solved["graph"] = MethodOutcome(graph, wall)
        except FgcalError as exc:
            solved["graph"] = MethodOutcome(None, error=str(exc))
    return _curve_rows(sub, plan, n, {m: solved[m] for m in plan.methods if m in solved})


@dataclass(frozen=True)
class _ComparePlan:
    """What the tasks of a comparison need (sent to the workers once): the methods, the main solve's options,
    the learning curve's sizes, the seeded order of calibration configurations, its accuracy reference and its
    options (covariances, the camera check and the trust checks off: a point reports accuracy only); replayed:
    the curve options carry the full set's choices (:func:`_run_curve`)."""

    methods: tuple[str, ...]
    options: SolveOptions
    sizes: list[int]
    order: list[int]
    reference: str
    curve_options: SolveOptions
    replayed: bool = False


def _compare_plan(problem: VisionProblem, methods: Sequence[str], sizes: Sequence[int] | None, seed: int,
                  options: SolveOptions | None) -> _ComparePlan:
    options = options or SolveOptions()
    cal = np.nonzero(problem.is_calibration)[0]
    order = np.random.default_rng(seed).permutation(cal)
    return _ComparePlan(tuple(methods), options, learning_curve_sizes(len(cal), sizes), [int(c) for c in order],
                        "truth" if _has_truth(problem) else "camera",
                        replace(options, graph=replace(options.graph, compute_covariance=False), check_camera=False,
                                trust_checks=False))


def _curve_rows(sub: VisionProblem, plan: _ComparePlan, n: int, solved: dict[str, MethodOutcome]
                ) -> tuple[list[dict], Any]:
    """The learning-curve rows of the methods ``solved`` on ``sub`` (``n`` calibration configurations) and the
    graph's :class:`~fgcal.solvers.core.choices.ChosenSettings` (or None)."""
    rows: list[dict] = []
    for m in plan.methods:
        row: dict[str, Any] = {"method": m, "n_poses": int(n)}
        outcome = solved.get(m)
        if outcome is not None and outcome.result is not None:
            res, secs = outcome.result, outcome.wall_s
            row["init"] = res.options.get("init", "staged") if m == "graph" else ""
            row["choices"] = ("replayed" if plan.replayed else "cross-validated") if m == "graph" else ""
            err = errors_vs_truth(res.robot, sub) if plan.reference == "truth" else errors_vs_camera(res, sub)
            row.update(status=res.status, converged=bool(res.converged), solve_s=float(secs))
            row.update(err.summary() if err is not None else {})
            rms = res.validation_reprojection_rms_px
            row["validation_reprojection_rms_px"] = math.nan if rms is None else rms
        else:
            row.update(status=f"failed: {outcome.error if outcome is not None else 'not run'}",
                       converged=False, solve_s=math.nan)
        rows.append(row)
    graph = solved.get("graph")
    return rows, (graph.result.replay if graph is not None and graph.result is not None else None)


# ---- the comparison -------------------------------------------------------------------------------------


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
        problem: from :func:`fgcal.solvers.core.inputs.prepare` (or the corner simulator).
        methods: any of ``"staged"``, ``"graph"``.
        learning_curve_sizes: calibration-set sizes (default the paper's S, capped at the number of calibration
            configurations, plus the full set); None: no learning curve.
        seed: seed of the order in which calibration configurations enter the learning-curve subsets.
        progress: ``f("compare", done, total)`` per finished task (the main solve, each learning-curve point).
        title, info: report title and extra dataset facts (e.g. the dataset path).
        options: the solve options of every method (refinement, loss, init, ...; default: the defaults), the
            same for the main solves and the learning curve.
        client: a ``distributed.Client``: the main solve and the learning-curve points run as parallel tasks
            (default: the enclosing :func:`fgcal.solvers.core.parallel.using`'s; None: here, in order; the same
            numbers).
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
    # the main solve (one staged solve, shared by the graph; also the full set's point), then the smaller points
    curve = learning_curve_sizes is not None and n_val > 0
    plan = _compare_plan(problem, methods, learning_curve_sizes if curve else (), seed, options)
    if curve:
        solved, runs, by_size = _run_curve(problem, plan, True, client, "compare", progress)
    else:
        tasks, at = _main_tasks(plan, 0)
        values = _run(tasks, problem, plan, client, "compare", progress)
        solved, runs, by_size = _main_outcomes(plan, values, at), _main_runs(values, at), {}
    runs = {m: runs[m] for m in solved}      # the order of the outcomes (the methods')
    sizes = sorted(by_size)
    counts = np.bincount(problem.config_of_image, minlength=problem.n_configs)
    facts = {"setup": problem.setup.name, "robot": problem.robot.name, "n_configurations": problem.n_configs,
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


# ---- tables ---------------------------------------------------------------------------------------------


