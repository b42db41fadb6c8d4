"""From a dataset folder to a calibration: intrinsics, detection (cached), problem, solve, evaluation.

``fgcal.solve(ds, method="staged" | "graph", **options)`` is the library entry point (docs/conventions.md).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace
from enum import Enum
from functools import partial
from typing import Any

import numpy as np

from fgcal.errors import DatasetError, FgcalError, InputError, SolveError
from fgcal.io.dataset import Dataset, Kind, calibration_rows, require_calibration_data
from fgcal.kinematics.setup import MeasurementType
from fgcal.records.problem import VisionProblem
from fgcal.records.result import CalibrationResult
from fgcal.records.validation import SplitCounts, Validation
from fgcal.solvers.core import noise
from fgcal.solvers.core.inputs import CAMERA_MODEL_CHOICES, prepare, skip_counts
from fgcal.solvers.core.model_choice import wants_auto
from fgcal.validate import AUTO, Auto, parse_auto

log = logging.getLogger(__name__)

METHODS = ("staged", "graph")


class Init(Enum):
    """How the graph starts: the staged solution, the nominal model (+ dataset.yaml ``initial:``), or the nominal
    model with a hand-eye from PnP + AX = ZB on it (what a comparison falls back to when the staged solve fails).
    :class:`SolveOptions` parses the spelling (its ``value``) once; results record the spelling."""

    STAGED = "staged"
    NOMINAL = "nominal"
    HAND_EYE = "hand-eye"

    def __str__(self) -> str:
        return self.value


#: the spellings of :class:`Init`
INITS = tuple(i.value for i in Init)


def _staged_options(**kw: Any) -> Any:
    from fgcal.solvers.camera.staged import StagedOptions

    return StagedOptions(**kw)


def _outlier_options(**kw: Any) -> Any:
    from fgcal.solvers.core.outliers import OutlierOptions

    return OutlierOptions(**kw)


def _graph_options(**kw: Any) -> Any:
    from fgcal.solvers.camera.graph import GraphOptions

    return GraphOptions(**kw)


@dataclass(frozen=True)
class SolveOptions:
    """Every option of a vision solve, typed, from the caller to the solvers.

    Attributes:
        staged: :class:`fgcal.solvers.camera.staged.StagedOptions` (the staged method, and the graph's staged start).
        graph: :class:`fgcal.solvers.camera.graph.GraphOptions`.
        init: how the graph starts (:class:`Init`; its spelling, one of :data:`INITS`, is parsed on construction).
        outliers: :class:`fgcal.solvers.core.outliers.OutlierOptions` (corner gating / refit / marker rejection
            around the graph), or None for the graph alone.
        bootstrap: number of bootstrap resamplings of the calibration configurations after the solve
            (:mod:`fgcal.solvers.core.bootstrap`; 0: none), by :meth:`CalibrationRun.solve`.
        estimate_noise: ``"auto"`` (the default): estimate the corner and encoder sigmas of the graph from its
            residuals (iterated variance components, :mod:`fgcal.solvers.core.noise`) and keep the estimate only when
            cross-validation on the calibration configurations says it predicts left-out images better than the
            declared sigmas (:mod:`fgcal.solvers.core.choices`); True: use the estimate; False: the declared ones.
        check_camera: with method staged and a camera from dataset.yaml, cross-validate it against refined
            intrinsics (two graph solves; :func:`fgcal.solvers.core.choices.camera_refutation`): a refuted camera makes
            the result NOT TRUSTED. False skips it (learning curves, studies).
        trust_checks: run the verdict's trust checks (:func:`fgcal.solvers.core.trust.camera_checks`: held-out,
            kinematic fit, plausibility, ...) and the graph's target-scale evidence (one more graph solve); False: the
            verdict rests on convergence and identifiability alone (learning-curve points, which report accuracy
            only).
    """

    staged: Any = field(default_factory=_staged_options)
    graph: Any = field(default_factory=_graph_options)
    init: Init = Init.STAGED
    outliers: Any = field(default_factory=_outlier_options)
    bootstrap: int = 0
    estimate_noise: bool | Auto = noise.DEFAULTS["graph"]
    check_camera: bool = True
    trust_checks: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "estimate_noise", parse_auto(self.estimate_noise))
        if self.estimate_noise not in (True, False, AUTO):
            raise InputError(f"estimate_noise must be True, False or 'auto', got {self.estimate_noise!r}")
        if self.init not in INITS and not isinstance(self.init, Init):
            raise InputError(f"init must be one of {INITS}, got {self.init!r}")
        object.__setattr__(self, "init", Init(self.init))
        if self.bootstrap != 0 and not 2 <= int(self.bootstrap) <= 10000:
            raise InputError(f"bootstrap must be 0 (off) or 2..10000 runs, got {self.bootstrap!r}")

    @staticmethod
    def from_keywords(init: str = "staged", method: str | None = None, **options: Any) -> SolveOptions:
        """From keyword options (``fgcal.solve(ds, **options)``): fields of StagedOptions or GraphOptions; a
        key both know (``estimate_marker_map``, ``max_iterations``) goes to both. With ``method="staged"`` a
        key only the graph knows is an error (it would be ignored)."""
        from fgcal.solvers.camera.graph import GraphOptions
        from fgcal.solvers.camera.staged import StagedOptions

        outliers = options.pop("outliers", _outlier_options())   # OutlierOptions, or None / False: off
        n_boot = int(options.pop("bootstrap", 0) or 0)
        given_noise = "estimate_noise" in options
        est_noise = options.pop("estimate_noise", noise.DEFAULTS["graph"])
        est_noise = parse_auto(est_noise)
        est_noise = est_noise if est_noise is AUTO or est_noise is None else bool(est_noise)
        est_noise = noise.DEFAULTS["graph"] if est_noise is None else est_noise
        if method == "staged" and given_noise and est_noise is True:
            raise InputError("estimate_noise applies to the graph only, not to method 'staged'")
        g_names = {f.name for f in fields(GraphOptions)}
        s_names = {f.name for f in fields(StagedOptions)}
        unknown = sorted(set(options) - g_names - s_names)
        if unknown:
            raise InputError(f"unknown option(s) {unknown}; known: {sorted(g_names | s_names)}")
        graph_only = sorted(set(options) - s_names)
        if method == "staged" and graph_only:
            raise InputError(f"option(s) {graph_only} apply to the graph only, not to method 'staged'")
        return SolveOptions(StagedOptions(**{k: v for k, v in options.items() if k in s_names}),
                            GraphOptions(**{k: v for k, v in options.items() if k in g_names}), init,
                            outliers or None, n_boot, est_noise)


def handeye_initial(problem: VisionProblem) -> dict[str, np.ndarray]:
    """Hand-eye transforms from PnP on the nominal marker map and the nominal FK (the staged steps 3-4),
    by name (``{}`` with fewer than 3 usable calibration images)."""
    from fgcal.solvers.core.handeye import handeye_eye_in_hand, handeye_eye_to_hand
    from fgcal.vision.pnp import pnp_marker_map

    poses, configs = [], []
    for i in problem.images_of(calibration=True):
        obs = problem.observations[i]
        pnp = pnp_marker_map(obs.marker_ids, obs.corners_px, problem.marker_map, problem.camera)
        if pnp.ok:
            poses.append(pnp.T_cam_target)
            configs.append(problem.config_of_image[i])
    if len(poses) < 3:
        return {}
    setup = problem.setup
    T_base_tool = problem.robot.fk(problem.joints[configs])
    solver = handeye_eye_in_hand if setup.camera_on_tool else handeye_eye_to_hand
    camera_side, target_side, _ = solver(T_base_tool, np.stack(poses))
    return {setup.camera_side: camera_side, setup.target_side: target_side}


def staged_start(problem: VisionProblem, options: SolveOptions | None = None) -> CalibrationResult:
    """The staged pipeline on a prepared problem, scored on its validation configurations, without its verdict:
    what the graph starts from (``init="staged"``). :func:`solve_problem` is this + :func:`staged_verdict`; the two
    are separate calls so that a comparison can run the verdict next to the graph solve."""
    from fgcal.solvers.camera.evaluate import evaluate
    from fgcal.solvers.camera.staged import solve_staged

    options = options or SolveOptions()
    staged = solve_staged(problem, options.staged)
    evaluate(staged, problem)
    return staged


def staged_verdict(problem: VisionProblem, options: SolveOptions | None, staged: CalibrationResult
                   ) -> CalibrationResult:
    """The verdict of a :func:`staged_start` result, in place (returned): the declared camera's refutation (with a
    camera from dataset.yaml and ``check_camera``: two graph solves) and the trust checks (``trust_checks``)."""
    from fgcal.records.verdict import verdict_for
    from fgcal.solvers.core.trust import camera_checks

    options = options or SolveOptions()
    extra = []
    if options.check_camera and staged.converged and problem.camera_sigma is None \
            and options.graph.estimate_intrinsics is not False:
        # the staged pipeline keeps a declared camera: do the images refute it?
        from fgcal.solvers.core.choices import camera_refutation
        from fgcal.solvers.core.trust import camera_refuted

        choice = camera_refutation(problem, options, staged)
        staged.add_choices([choice], replace=True)
        extra = [camera_refuted(choice, "staged")]
    checks = camera_checks(staged, problem) if options.trust_checks else []
    staged.verdict = verdict_for(staged, problem, checks, extra)
    return staged


def solve_problem(problem: VisionProblem, method: str = "graph", *, options: SolveOptions | None = None,
                  staged: CalibrationResult | None = None, progress: Callable[[str, int, int], None] | None = None
                  ) -> CalibrationResult:
    """Solve a prepared problem with either method and score it on its validation configurations.

    Args:
        method: ``"staged"`` or ``"graph"``.
        options: every option, typed (None: the defaults, ``SolveOptions()``). Keyword options of a user
            (``fgcal.solve(ds, **options)``, the CLI) become one with :meth:`SolveOptions.from_keywords`.
        staged: the staged result of this same problem, if already solved (the graph starts from it with
            ``init="staged"`` instead of solving it again).
        progress: ``f("solve", iteration, max_iterations)`` of the graph.
    """
    from fgcal.records.verdict import verdict_for
    from fgcal.solvers.camera.evaluate import evaluate
    from fgcal.solvers.camera.graph import solve_graph
    from fgcal.solvers.core.choices import solve_graph_with_choices
    from fgcal.solvers.core.trust import camera_checks

    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}, got {method!r}")
    options = options or SolveOptions()
    log.info("solving %s (init %s) on %d images, %d calibration configurations", method, options.init,
             len(problem.observations), int(problem.is_calibration.sum()))
    if method == "staged" or options.init is Init.STAGED:
        if staged is None:      # the graph's start needs no verdict (it reads the staged solution only)
            staged = staged_start(problem, options)
            if method == "staged":
                staged_verdict(problem, options, staged)
        if method == "staged":
            staged.note_options(init=options.init.value)
            return staged
    init_values = {}
    if options.init is Init.STAGED:
        problem = replace(problem, initial={**problem.initial, **staged.transforms})
        init_values = {"markers": staged.marker_map.T_target_marker}
    elif options.init is Init.HAND_EYE:
        problem = replace(problem, initial={**problem.initial, **handeye_initial(problem)})
    max_it = options.graph.max_iterations
    cb = None if progress is None else (lambda it, cost: progress("solve", it, max_it))
    def graph_solve(g_opts: Any, problem: VisionProblem = problem) -> CalibrationResult:
        if options.outliers is not None:     # gating by the staged solution, refit, marker rejection
            from fgcal.solvers.core.outliers import solve_graph_robust

            return solve_graph_robust(problem, g_opts, init_values, staged, options.outliers, cb)[0]
        return solve_graph(problem, g_opts, init_values, progress=cb)
    result, cv_reference, problem = solve_graph_with_choices(problem, options, graph_solve)
    if options.init is Init.STAGED:
        result.set_staged_initialisation_s(staged.timings.get("total", float("nan")))
    evaluate(result, problem)
    checks = camera_checks(result, problem, cv_reference) if options.trust_checks else []
    result.verdict = verdict_for(result, problem, checks)
    result.note_options(init=options.init.value)
    log.info("graph: %s after %d iterations", result.status, max(len(result.history) - 1, 0))
    return result


@dataclass
class MethodOutcome:
    """One method's solve within :func:`solve_methods`: the result, or why there is none.

    Attributes:
        result: the scored result (None if the solve failed); wall_s: wall time [s], for the graph including
            its staged initialisation; error: the failure's message (None on success).
    """

    result: CalibrationResult | None
    wall_s: float = float("nan")
    error: str | None = None


def solve_methods(problem: VisionProblem, methods: Sequence[str] = METHODS, options: SolveOptions | None = None,
                  *, fallback: bool = False, progress: Callable[[str, int, int], None] | None = None
                  ) -> dict[str, MethodOutcome]:
    """Solve one problem with several methods, sharing one staged solve as the graph's start.

    ``fallback``: a failed staged solve (too few poses for its identification) is recorded instead of raised,
    and the graph then starts from ``init="hand-eye"``; a failed graph is recorded too. Without it errors
    propagate. ``progress``: ``f("solve <method>", 0 | 1, 1)``.
    """
    options = options or SolveOptions()
    methods = list(dict.fromkeys(methods))
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise InputError(f"methods must be a non-empty subset of {METHODS}, got {methods}")

    def tick(m: str, done: int) -> None:
        if progress is not None:
            progress(f"solve {m}", done, 1)

    out: dict[str, MethodOutcome] = {}
    staged, t_staged = None, 0.0
    if "staged" in methods or options.init is Init.STAGED:
        tick("staged", 0)
        t0 = time.perf_counter()
        try:
            staged = solve_problem(problem, "staged", options=options)
        except FgcalError as exc:
            if not fallback:
                raise
            log.info("staged solve failed (%s); the graph starts from the hand-eye on the nominal model", exc)
            out["staged"] = MethodOutcome(None, error=str(exc))
            options = replace(options, init=Init.HAND_EYE)
        t_staged = time.perf_counter() - t0
        if staged is not None:
            out["staged"] = MethodOutcome(staged, t_staged)
        tick("staged", 1)
    if "graph" in methods:
        tick("graph", 0)
        t1 = time.perf_counter()
        try:
            graph = solve_problem(problem, "graph", options=options, staged=staged)
            wall = (t_staged if options.init is Init.STAGED else 0.0) + time.perf_counter() - t1
            out["graph"] = MethodOutcome(graph, wall)
        except FgcalError as exc:
            if not fallback:
                raise
            out["graph"] = MethodOutcome(None, error=str(exc))
        tick("graph", 1)
    return {m: out[m] for m in methods if m in out}


@dataclass(frozen=True)
class InputOptions:
    """How a dataset becomes a problem.

    Attributes:
        workers: parallel detector threads; refine: corner refinement of the detector (``"auto"``: the
            measured default of the target type, :data:`fgcal.vision.detect.DEFAULT_REFINE`);
        split_seed: re-split calibration / validation configurations at random with this seed (None: the
            ``split`` column of samples.csv);
        camera_model: lens model of intrinsics calibrated from calibration/ images (``pinhole-radtan``,
            ``rational``, ``fisheye``, ``auto``: chosen by held-out reprojection; None: pinhole-radtan, or the
            dataset's camera), :func:`fgcal.solvers.core.inputs.camera_stage`.
    """

    workers: int = 1
    refine: str = "auto"
    split_seed: int | None = None
    camera_model: str | None = None

    def __post_init__(self) -> None:
        if int(self.workers) < 1:
            raise InputError(f"workers must be >= 1, got {self.workers}")
        if self.camera_model is not None and self.camera_model not in CAMERA_MODEL_CHOICES:
            raise InputError(f"camera_model must be one of {CAMERA_MODEL_CHOICES}, got {self.camera_model!r}")


class CalibrationRun:
    """One calibration run on a joint-reading vision dataset: load -> detect -> problem, then any solves.

    The problem is prepared once (on first use) and shared by every solve, so methods compare on the same
    detections and split::

        run = CalibrationRun(fgcal.load_dataset("datasets/ur5-ram-sim"))
        graph = run.solve("graph", SolveOptions.from_keywords(loss="cauchy"))
    """

    def __init__(self, ds: Dataset, inputs: InputOptions | None = None,
                 progress: Callable[[str, int, int], None] | None = None) -> None:
        self.ds = ds
        self.inputs = inputs or InputOptions()
        self.progress = progress
        self._prepared: tuple[VisionProblem, dict] | None = None

    def _prepare(self) -> tuple[VisionProblem, dict]:
        if self._prepared is None:
            i = self.inputs
            self._prepared = prepare(self.ds, workers=i.workers, progress=self.progress, refine=i.refine,
                                     split_seed=i.split_seed, camera_model=i.camera_model)
            p = self._prepared[0]
            if not len(p.images_of(calibration=True)):     # nothing to calibrate on: say which split is empty
                from fgcal.io.dataset import require_calibration_data

                require_calibration_data(self.ds.root, self.ds.samples.split,
                                         self.ds.split_mask("calibration", i.split_seed), 0, p.skipped)
        return self._prepared

    @property
    def problem(self) -> VisionProblem:
        """The prepared problem (intrinsics, detections, split)."""
        return self._prepare()[0]

    @property
    def info(self) -> dict:
        """Stage metrics of the preparation (intrinsics RMS, detection time, ...)."""
        return self._prepare()[1]

    def _finish(self, result: CalibrationResult, wall_s: float) -> CalibrationResult:
        result.metrics.update(self.info)
        problem = self.problem
        result.metrics.update(skip_counts(problem.image_names, problem.skipped, len(self.ds.samples)))
        result.timings["wall_total"] = wall_s
        i = self.inputs
        result.note_options(refine=self.info.get("refine", i.refine), split_seed=i.split_seed,
                            dataset=str(self.ds.root))
        return result

    def solve(self, method: str = "graph", options: SolveOptions | None = None) -> CalibrationResult:
        """Solve with one method (its wall time includes the preparation, if this solve triggered it)."""
        t0 = time.perf_counter()
        options = options or SolveOptions()
        result = solve_problem(self.problem, method, options=options, progress=self.progress)
        if options.bootstrap:       # run-to-run repeatability next to the covariance's spread
            from fgcal.solvers.core.bootstrap import attach

            once = replace(options, bootstrap=0)
            attach(result, self.problem, options.bootstrap,
                   lambda p: solve_problem(p, method, options=once), self.progress)
        return self._finish(result, time.perf_counter() - t0)

    def solve_methods(self, methods: Sequence[str] = METHODS, options: SolveOptions | None = None
                      ) -> dict[str, MethodOutcome]:
        """Several methods on the shared problem (see :func:`solve_methods`)."""
        out = solve_methods(self.problem, methods, options, progress=self.progress)
        for o in out.values():
            if o.result is not None:
                self._finish(o.result, o.wall_s)
        return out


def solve(ds: Dataset, method: str = "graph", *, workers: int = 1, progress: Callable[[str, int, int], None] | None
          = None, refine: str = "auto", split_seed: int | None = None, init: str = "staged",
          camera_model: str | None = None, **options: Any) -> CalibrationResult:
    """Calibrate a dataset with the paper's staged pipeline or the joint factor graph.

    Joint-reading vision datasets go through one :class:`CalibrationRun`; laser-tracker datasets to
    :func:`solve_measurements`, hand-eye-only datasets (tool poses, no joints) to :func:`solve_hand_eye`.

    Args:
        ds: a dataset from :func:`fgcal.load_dataset`.
        method: ``"staged"`` (the paper's baseline) or ``"graph"`` (the joint solve).
        workers: parallel detector threads; progress: ``f(stage, done, total)``.
        refine: corner refinement of the detector (``"auto"``: the measured default of the target type).
        split_seed: re-split calibration / validation configurations at random with this seed (default:
            the ``split`` column of samples.csv).
        init: graph initialisation, one of :data:`INITS`.
        camera_model: lens model of calibrated intrinsics (:class:`InputOptions`).
        **options: fields of :class:`fgcal.solvers.camera.graph.GraphOptions` or
            :class:`fgcal.solvers.camera.staged.StagedOptions` (see :meth:`SolveOptions.from_keywords`).
    """
    if ds.kind is Kind.TRACKER:
        return solve_measurements(ds, method, split_seed=split_seed, **options)
    if ds.kind is Kind.HAND_EYE:
        if init != "staged":
            raise InputError(f"init={init!r} does not apply to a hand-eye-only dataset (its graph starts from "
                             "the staged solve)")
        return solve_hand_eye(ds, method, workers=workers, progress=progress, refine=refine,
                              split_seed=split_seed, camera_model=camera_model, **options)
    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}, got {method!r}")
    auto = wants_auto(options)      # error model + ridge by camera CV on the calibration configs
    if auto:
        if method != "graph":
            raise InputError("model 'auto' applies to the graph method only (the staged pipeline is free POE)")
        options = {k: v for k, v in options.items() if k != "model"}
    opts = SolveOptions.from_keywords(init, method, **options)
    run = CalibrationRun(ds, InputOptions(workers, refine, split_seed, camera_model), progress)
    if not auto:
        return run.solve(method, opts)
    opts, selection = choose_camera_model(run.problem, opts)
    res = run.solve(method, opts)
    res.set_model_selection(selection)
    return res


def choose_camera_model(problem: VisionProblem, options: SolveOptions, **selection: Any) -> tuple[SolveOptions, Any]:
    """``--model auto`` on a camera problem: :func:`fgcal.solvers.camera.camera_model_selection.select_camera_model`
    on its calibration configurations (``**selection``: its keywords), and ``options`` with the chosen model and
    prior scale. Returns (options, SelectionResult)."""
    from fgcal.solvers.camera.camera_model_selection import select_camera_model

    sel = select_camera_model(problem, graph=options.graph, **selection)
    log.info("model selection: %s", sel.reason)
    graph = replace(options.graph, model=sel.chosen_model, model_prior_scale=sel.chosen_prior_scale)
    return replace(options, graph=graph), sel


def solve_hand_eye(ds: Dataset, method: str = "graph", *, workers: int = 1,
                   progress: Callable[[str, int, int], None] | None = None, refine: str = "auto",
                   split_seed: int | None = None, camera_model: str | None = None, **options: Any) -> CalibrationResult:
    """Hand-eye only (robot-reported tool poses, no joints), either setup, scored on the held-out images
    (see :func:`fgcal.solvers.hand_eye.hand_eye_dataset.solve_hand_eye_dataset`)."""
    from fgcal.solvers.hand_eye.hand_eye_dataset import solve_hand_eye_dataset

    return solve_hand_eye_dataset(ds, method, workers=workers, progress=progress, refine=refine,
                                  split_seed=split_seed, camera_model=camera_model, **options)


def solve_measurements(ds: Dataset, method: str = "graph", *, split_seed: int | None = None,
                       calibration_fraction: float = 0.8, **options: Any) -> CalibrationResult:
    """Measurement-only datasets (laser tracker: pose or point of a probe on the tool), see
    :mod:`fgcal.solvers.tracker.tracker`; scored on the validation rows (split column, or a seeded split by pose_id).

    ``options``: fields of :class:`fgcal.solvers.tracker.tracker.TrackerOptions`, ``sigma_xyz`` / ``sigma_rot``
    (the whitening), ``estimate_noise``, ``outliers``, and ``candidates``: the error models the graph's
    cross-validation chooses from when no ``model`` is given (default
    :data:`fgcal.solvers.core.model_selection.DEFAULT_CANDIDATES`; e.g. ``DEFAULT_CANDIDATES + PERIODIC_CANDIDATES``
    to let it pick the opt-in periodic terms; also the table of ``model="auto"``), and ``cv_blocked_joints``: the
    joints (0-based) whose lowest / highest 20 % the cross-validation's blocked folds hold out (default the first
    three; a study of other fold schemes, e.g. all six), and ``cv_harmonics`` (default True; only when no ``model`` is
    given): after the error-model choice, add the joint-harmonic pairs the calibration rows support by a nested grouped
    k-fold CV (docs/tracker.md "Load-dependent terms and higher joint harmonics"); False keeps the default list's
    choice."""
    from fgcal.solvers.tracker.tracker import evaluate, solve_staged_tracker, split_by_pose

    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}, got {method!r}")
    s, meas = ds.samples, ds.measurement
    if s.joints is None or ds.robot is None:
        raise DatasetError(f"{ds.root}: a measurement dataset needs a robot and joint columns q1..qn")
    cal = calibration_rows(s.split, s.pose_id, split_seed, where=str(ds.root / "samples.csv"),
                           draw=lambda seed: split_by_pose(s.pose_id, calibration_fraction, seed)[0])
    require_calibration_data(ds.root, s.split, cal, int(cal.sum()), what="measurements")
    val = ~cal
    t0 = time.perf_counter()
    init = {k: v for k, v in ds.initial.items() if k in ("T_tracker_base", "T_tool_probe")}
    # whitening at the model-error level (docs/tracker.md): the tracker's own sigma would make every
    # measurement an outlier for the robust loss
    white_xyz, white_rot = meas.whitening_sigmas()
    sig_xyz = float(options.pop("sigma_xyz", white_xyz))
    sig_rot = float(options.pop("sigma_rot", white_rot))
    given_noise = "estimate_noise" in options
    est_noise = options.pop("estimate_noise", noise.DEFAULTS["tracker"])
    est_noise = parse_auto(est_noise)
    est_noise = est_noise if est_noise is AUTO or est_noise is None else bool(est_noise)
    est_noise = noise.DEFAULTS["tracker"] if est_noise is None else est_noise
    outliers = options.pop("outliers", _outlier_options())   # the graph's refit stage; None / False: off
    candidates = options.pop("candidates", None)
    blocked = _blocked_joints(options.pop("cv_blocked_joints", None), ds.robot.n_joints)
    given_harmonics = "cv_harmonics" in options
    harmonics = options.pop("cv_harmonics", True)
    if not isinstance(harmonics, bool):
        raise InputError(f"cv_harmonics must be True or False, got {harmonics!r}")
    if method == "staged":
        if given_noise and est_noise is True:
            raise InputError("estimate_noise applies to the tracker graph only, not to method 'staged'")
        for name, given in (("candidates", candidates), ("cv_blocked_joints", blocked),
                            ("cv_harmonics", True if given_harmonics else None)):
            if given is not None:
                raise InputError(f"{name} applies to the tracker graph's model choice only, not to method 'staged'")
        if meas.type is not MeasurementType.POSE:
            raise SolveError("the staged tracker baseline needs pose measurements (the paper's LSQ uses 6-D poses)")
        res = solve_staged_tracker(ds.robot, s.joints[cal], s.measured[cal], sig_xyz, sig_rot, init)
        cv_mm = None
    else:
        res, cv_mm = _solve_tracker_graph(ds, cal, options, init, sig_xyz, sig_rot, est_noise, outliers, candidates,
                                          blocked, harmonics)
    ev = None
    if val.any():
        ev = evaluate(res.robot, res.transforms["T_tracker_base"], res.transforms["T_tool_probe"], s.joints[val],
                      s.measured[val], meas.type)
        res.set_validation(Validation.from_dict({k: v for k, v in ev.items()
                                                 if not k.endswith(("_errors_mm", "_errors_deg"))}))
    res.set_split(SplitCounts(int(cal.sum()), int(val.sum())))
    if res.converged and res.robot is not None:
        from fgcal.records.verdict import verdict_for
        from fgcal.solvers.core.trust import tracker_checks

        fit = evaluate(res.robot, res.transforms["T_tracker_base"], res.transforms["T_tool_probe"], s.joints[cal],
                       s.measured[cal], meas.type)
        lines = s.line if len(s.line) == len(s.image) else np.arange(len(s.image)) + 2
        label = np.array([f"samples.csv line {n}" for n in lines])
        res.verdict = verdict_for(res, None, checks=tracker_checks(
            res, s.joints[cal], dict(zip(label[cal], fit["position_errors_mm"], strict=True)),
            None if ev is None else dict(zip(label[val], ev["position_errors_mm"], strict=True)),
            None if not cv_mm else {label[cal][i]: e for i, e in cv_mm.items()}))
    res.timings["wall_total"] = time.perf_counter() - t0
    res.note_options(split_seed=split_seed, dataset=str(ds.root))
    return res


def _blocked_joints(value: Any, n_joints: int) -> tuple[int, ...] | None:
    """The ``cv_blocked_joints`` option: None, or distinct joint indices 0 .. n_joints - 1 (at least one)."""
    if value is None:
        return None
    joints = tuple(value) if isinstance(value, Sequence | range) and not isinstance(value, str) else None
    if not joints or any(not isinstance(j, int) or isinstance(j, bool) or not 0 <= j < n_joints for j in joints) \
            or len(set(joints)) != len(joints):
        raise InputError(f"cv_blocked_joints must be distinct joint indices 0..{n_joints - 1} (0-based), got "
                         f"{value!r}")
    return joints


def _solve_tracker_graph(ds: Dataset, cal: np.ndarray, options: dict, init: dict, sig_xyz: float, sig_rot: float,
                         est_noise: bool | Auto, outliers: Any, candidates: Sequence[str] | None = None,
                         blocked_joints: tuple[int, ...] | None = None, harmonics: bool = False
                         ) -> tuple[CalibrationResult, dict[int, float] | None]:
    """The tracker graph on the calibration rows ``cal`` with every option the user did not fix (error model among
    ``candidates`` (None: the default list), prior scale, whitening with ``est_noise="auto"``) decided by
    cross-validation on those rows (:func:`fgcal.solvers.tracker.tracker_choices.decide`). Returns the result and the
    calibration rows' left-out errors [mm] by row index within ``cal`` (the held-out check's reference; None without
    a CV)."""
    from fgcal.solvers.tracker.tracker import TrackerOptions, solve_tracker
    from fgcal.solvers.tracker.tracker_choices import decide

    s, meas = ds.samples, ds.measurement
    names = {f.name for f in fields(TrackerOptions)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise InputError(f"option(s) {unknown} do not apply to a tracker dataset; known: {sorted(names)}")
    Qc, Mc, Pc = s.joints[cal], s.measured[cal], s.pose_id[cal]
    blocked_joints = tuple(range(min(3, ds.robot.n_joints))) if blocked_joints is None else blocked_joints
    selection = None
    if wants_auto(options):   # the thorough table: error model + ridge by re-fitted folds
        from fgcal.solvers.core.model_selection import select_model

        more = {} if candidates is None else {"candidates": tuple(candidates)}
        selection = select_model(ds.robot, Qc, Mc, Pc, meas.type, sig_xyz, sig_rot,
                                 blocked_joints=blocked_joints,
                                 T_tool_probe0=init.get("T_tool_probe"), **more)
        options = {**options, "model": selection.chosen_model, "prior_scale": selection.chosen_prior_scale}
    t_opts = TrackerOptions(**options)
    chosen = decide(ds.robot, Qc, Mc, Pc, meas.type, sig_xyz, sig_rot, model=options.get("model"),
                    prior_scale=options["prior_scale"] if "prior_scale" in options else AUTO,
                    noise=est_noise is AUTO, loss=t_opts.loss, loss_k=t_opts.loss_k, init=init,
                    blocked_joints=blocked_joints, candidates=candidates, harmonics=harmonics)
    t_opts = replace(t_opts, model=chosen.model, prior_scale=chosen.prior_scale)
    start = {**init, **chosen.start}
    refit_mm: dict[int, float] = {}     # the refit CV's left-out errors of the solve returned last

    def tracker(sx: float, sr: float, sj: float | None) -> CalibrationResult:
        o = t_opts if sj is None else replace(t_opts, joint_sigma_rad=sj)
        if not outliers:
            return solve_tracker(ds.robot, Qc, Mc, meas.type, sx, sr, o, start, Pc)
        from fgcal.solvers.core.outliers import solve_tracker_robust
        from fgcal.solvers.tracker.tracker_refit import refit_choice

        lines = s.line if len(s.line) == len(s.image) else np.arange(len(s.image)) + 2
        rows = [f"{ds.root / 'samples.csv'} line {n}" for n in lines[cal]]
        refit_mm.clear()
        return solve_tracker_robust(lambda k: solve_tracker(ds.robot, Qc[k], Mc[k], meas.type, sx, sr, o, start,
                                                            Pc[k]), Qc, Mc, meas.type, rows, outliers,
                                    choose=partial(refit_choice, robot=ds.robot, Q=Qc, M=Mc, kind=meas.type,
                                                   pose_id=Pc, left_out=refit_mm))
    if est_noise is True:   # asked for: the graph's iterated variance components, used as estimated
        res = noise.solve_tracker(meas.type, sig_xyz, sig_rot, t_opts.joint_sigma_rad if t_opts.estimate_joints
                                  else None, tracker)
    else:
        res = tracker(chosen.sigma_xyz, chosen.sigma_rot, None)
        if chosen.noise_estimation is not None:
            res.set_noise_estimation(chosen.noise_estimation)
    selection = selection if selection is not None else chosen.selection   # the thorough table, else the fast one
    if selection is not None:
        res.set_model_selection(selection)
    if chosen.choices:      # the defaults decided before the solve, then its outlier refit's
        res.add_choices(chosen.choices, first=True)
    res.timings["choices"] = chosen.time_s
    return res, chosen.left_out_mm or dict(refit_mm) or None
