"""One result type for every method (staged, graph), and its result folder.

The result folder's file format (``calibration.yaml``, ``residuals.csv``, the robot files) is
:mod:`fgcal.io.result_file`: :meth:`CalibrationResult.to_file` / :meth:`CalibrationResult.from_file` convert
between this typed record and that module's plain :class:`~fgcal.io.result_file.ResultFile`;
:meth:`CalibrationResult.save` and :func:`load_result` write and read the folder through it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from fgcal.errors import InputError
from fgcal.io.dataset import Kind
from fgcal.io.result_file import (  # noqa: F401 - the format's names, also read from here
    COSTS,
    MAX_PARAMETERS,
    RESIDUAL_COLUMNS,
    RESULT_FORMAT,
    RESULT_KEYS,
    TRACKER_SETUP_TEXT,
    Residuals,
    ResultError,
    ResultFile,
    parse_result_setup,
    read_result_folder,
    result_folder_files,
    write_result_folder,
)
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.robot import Robot
from fgcal.kinematics.setup import Setup, get_setup
from fgcal.metrics import ErrorSummary
from fgcal.records.bootstrap_summary import BootstrapSummary
from fgcal.records.camera_evaluation import SAVED_KEYS, CameraEvaluation
from fgcal.records.choices import Choice
from fgcal.records.frame_check import FrameCheck
from fgcal.records.identifiability import CovarianceSummary, Identifiability
from fgcal.records.model_selection import SelectionResult
from fgcal.records.model_values import ModelValues
from fgcal.records.noise_estimate import NoiseEstimate
from fgcal.records.outlier_summary import OutlierSummary
from fgcal.records.scales import TargetScaleEvidence
from fgcal.records.solve_state import SolveState
from fgcal.records.tool_prior import ToolPriorSelection
from fgcal.records.validation import SplitCounts, Validation
from fgcal.records.verdict import Verdict, verdict_for
from fgcal.records.warnings import CODES_KEY, Warnings
from fgcal.validate import Spelling, show


@dataclass(frozen=True)
class Iteration:
    """One iteration of a solver: its cost, what that cost is, and solver-specific numbers.

    :meth:`to_dict` is its record in result files (``iteration``, ``cost``, ``cost_name``, ``cost_unit`` and the info).

    Attributes:
        iteration: 0 = the start; cost: the value [cost_unit]; cost_name: a key of :data:`COSTS`;
        cost_unit: its unit; info: more numbers (``lambda``, ``solver``, ``position_mean_mm``, ``event``, ...).
    """

    iteration: int
    cost: float
    cost_name: str
    cost_unit: str = ""
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.cost_name not in COSTS:
            raise InputError(f"unknown cost {self.cost_name!r}; known: {sorted(COSTS)}")
        if not self.cost_unit:
            object.__setattr__(self, "cost_unit", COSTS[self.cost_name])

    def to_dict(self) -> dict:
        return {"iteration": self.iteration, "cost": self.cost, "cost_name": self.cost_name,
                "cost_unit": self.cost_unit, **self.info}

    @staticmethod
    def from_dict(d: dict, default_cost: str) -> Iteration:
        """From a saved record; a record without ``cost_name`` (files written before it existed) gets
        ``default_cost``, the cost its method records."""
        d = dict(d)
        it, cost = int(d.pop("iteration")), d.pop("cost")
        name, unit = d.pop("cost_name", default_cost), d.pop("cost_unit", "")
        return Iteration(it, float("nan") if cost is None else float(cost), str(name), str(unit), d)


def method_cost(method: str, kind: Kind | None) -> str:
    """The cost a method's history records (:data:`COSTS`) on data of ``kind``."""
    if method != "staged":
        return "whitened cost"
    return "calibration position RMS squared" if kind is Kind.TRACKER else "mean calibration position error"


def iteration_history(records: Sequence[dict], cost_name: str) -> list[Iteration]:
    """Typed records from dicts with ``iteration`` and ``cost`` (the rest goes to ``info``)."""
    out = []
    for r in records:
        d = dict(r)
        out.append(Iteration(int(d.pop("iteration")), float(d.pop("cost")), cost_name, "", d))
    return out


def _typed_part(key: str, record: type, what: str) -> property:
    """A read-only view of ``metrics[key]`` as ``record`` (its ``from_dict``; a malformed one is an InputError naming
    ``metrics.<key>``), None when not recorded."""
    def get(self: CalibrationResult) -> Any:
        d = self.metrics.get(key)
        return None if d is None else record.from_dict(d, f"metrics.{key}")

    return property(get, doc=f"{what} (``metrics[\"{key}\"]``: :class:`{record.__name__}`), or None.")


def _part_setter(key: str, record: type) -> Any:
    """``set_<part>(value)``: record a ``record`` in ``metrics[key]`` (its ``to_dict``; in place of one recorded
    before)."""
    def set_part(self: CalibrationResult, value: Any) -> None:
        if not isinstance(value, record):
            raise InputError(f"set {key}: expected a {record.__name__}, got {type(value).__name__}")
        self.metrics[key] = value.to_dict()

    set_part.__doc__ = f"Record a :class:`{record.__name__}` in ``metrics[\"{key}\"]`` (in place of one before)."
    return set_part


@dataclass
class CalibrationResult:
    """What a calibration produced, for either method.

    Attributes:
        method: ``"staged"`` or ``"graph"``; setup: the camera setup (:class:`~fgcal.kinematics.setup.Setup`; a
            name is parsed on construction), None for tracker data.
        robot: the calibrated robot; robot_nominal: the starting model (both None for a hand-eye-only solve).
        converged: the solver met its convergence test; status: short code (``converged``,
            ``max_iterations``, ``no_decrease``, ``linear_solve_failed``, ...); message: one sentence.
        transforms: estimated fixed transforms by name (``T_base_cam``, ``T_tool_target``, ...) [m].
        marker_map: estimated marker map (or None); camera: intrinsics used / estimated (or None).
        parameter_names, parameter_values, parameter_sigmas: flat table of estimated quantities with 1-sigma
            (NaN where unknown); units are in the names (``*_m``, ``*_rad``, twists unitless / m).
        correlation: correlation matrix of ``parameter_values`` (or None).
        identifiability: rank / singular values at the solution.
        history: one :class:`Iteration` per iteration (its cost with ``cost_name`` and ``cost_unit``).
        residuals: per-corner residuals; metrics: nested dict of numbers; skipped: (item, reason) pairs;
        timings: seconds per stage; options: the settings used.
        kind: the kind of data solved (:class:`~fgcal.io.dataset.Kind`), set by the solver; a result built
            without it gets tracker for no setup, hand-eye for no robot, else camera.
        error_model: the kinematic error model the solver fitted (:class:`~fgcal.kinematics.error_model.ErrorModel`
            of ``robot_nominal``; ``free_twists`` for the twists themselves: the staged method, a graph with
            ``poe``), None without a robot; :attr:`model_values` (``metrics["model"]``) holds its physical values.
        solve_state: the factor graph at the solution (:class:`~fgcal.records.solve_state.SolveState`) for later
            in-process work (the noise estimate, one-step folds), set by a graph solver once the result is made;
            not saved, not pickled, and not carried by ``dataclasses.replace`` (a copy starts without it: the
            state is of the original's solution).
    """

    method: str
    setup: Setup | None
    robot: Robot | None
    robot_nominal: Robot | None
    converged: bool
    status: str
    message: str = ""
    transforms: dict[str, np.ndarray] = field(default_factory=dict)
    marker_map: Any = None
    camera: Any = None
    parameter_names: list[str] = field(default_factory=list)
    parameter_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    parameter_sigmas: np.ndarray = field(default_factory=lambda: np.zeros(0))
    correlation: np.ndarray | None = None
    covariance: np.ndarray | None = field(default=None, repr=False)   # of parameter_values (not saved)
    identifiability: Identifiability | None = None
    history: list[Iteration] = field(default_factory=list)
    residuals: Residuals | None = None
    metrics: dict = field(default_factory=dict)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    verdict: Verdict | None = None          # calibrated / not converged / not identifiable / not trusted
    #: what reproduces this result's data-dependent choices without cross-validating them again
    #: (:class:`fgcal.solvers.core.choices.ChosenSettings` of a default graph solve; None otherwise; not saved)
    replay: Any = field(default=None, repr=False, compare=False)
    kind: Kind | None = None
    error_model: ErrorModel | None = None
    solve_state: SolveState | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.setup is not None:
            self.setup = get_setup(self.setup)
        if self.kind is None:
            self.kind = Kind.TRACKER if self.setup is None else Kind.HAND_EYE if self.robot is None else Kind.CAMERA

    @property
    def setup_name(self) -> str:
        """The setup as results write it: the camera setup's name, ``tracker`` for tracker data."""
        return TRACKER_SETUP_TEXT if self.setup is None else self.setup.name

    def in_process_attachments(self) -> list[str]:
        """Names of what a solver keeps for later in-process work: :attr:`solve_state` when set (the graph, a
        deferred covariance, the outlier refit's robust start), and any private attribute that is not a field (fgcal
        sets none; a safety net for code that attaches one)."""
        names = {f.name for f in fields(self)}
        return ["solve_state"] * (self.solve_state is not None) + \
            [k for k in vars(self) if k.startswith("_") and k not in names]

    def __getstate__(self) -> dict:
        """A pickled result (sent to or from a worker) leaves its in-process attachments behind: they hold GTSAM
        objects that do not pickle and are meaningless in another process."""
        state = dict(vars(self))
        for name in self.in_process_attachments():
            state[name] = None
        return state

    def get_verdict(self) -> Verdict:
        """The verdict (computed from convergence + identifiability when the solve did not attach one)."""
        return self.verdict if self.verdict is not None else verdict_for(self)

    def robot_with_status(self) -> Robot:
        """The calibrated robot carrying its ``calibration:`` status block (what robot.yaml holds)."""
        from dataclasses import replace

        v = self.get_verdict()
        block = {"status": v.status, "method": self.method, "reasons": list(v.reasons),
                 "predicted_position_error_mm": v.predicted_position_error_mm, "solver_status": self.status}
        return replace(self.robot, extra={**self.robot.extra, "calibration": block})

    # ---- typed parts, and what builds them ---------------------------------------------------------
    @property
    def choices(self) -> list[Choice]:
        """The data-dependent choices of the solve with their cross-validation tables (``metrics["choices"]``)."""
        return [Choice.from_dict(c, f"metrics.choices[{k}]") for k, c in enumerate(self.metrics.get("choices") or [])]

    def add_choices(self, choices: Sequence[Choice], first: bool = False, replace: bool = False) -> None:
        """Record ``choices`` in ``metrics["choices"]`` (after the recorded ones, before them with ``first``,
        instead of them with ``replace``), as a new list: a result copied from this one keeps its own."""
        new = [c.to_dict() for c in choices]
        old = [] if replace else list(self.metrics.get("choices", []))
        self.metrics["choices"] = [*new, *old] if first else [*old, *new]

    # each typed part: read from metrics[key] by its record's from_dict (None when not recorded), written by set_*
    noise_estimation = _typed_part("noise_estimation", NoiseEstimate, "The noise estimation of the solve")
    outliers = _typed_part("outliers", OutlierSummary, "What the outlier stages left out")
    bootstrap = _typed_part("bootstrap", BootstrapSummary,
                            "The run-to-run spread of a bootstrap over the configurations")
    frame_check = _typed_part("frame_check", FrameCheck, "The hand-eye frame check of a hand-eye-only solve")
    model_selection = _typed_part("model_selection", SelectionResult,
                                  "The error-model selection by cross-validation that chose the model")
    model_values = _typed_part("model", ModelValues, "The fitted error model's name and physical values")
    validation = _typed_part("validation", Validation, "The scores on the validation rows or images")
    calibration_scores = _typed_part("calibration", Validation,
                                     "The scores on the calibration rows of a tracker solve (a Validation record)")
    tool_pose_prior_cv = _typed_part("tool_pose_prior_cv", ToolPriorSelection,
                                     "The hand-eye graph's tool-pose prior chosen by cross-validation")
    target_scale_evidence = _typed_part("target_scale_evidence", TargetScaleEvidence,
                                        "The printed target's scale against the robot's nominal dimensions")

    set_noise_estimation = _part_setter("noise_estimation", NoiseEstimate)
    set_outliers = _part_setter("outliers", OutlierSummary)
    set_frame_check = _part_setter("frame_check", FrameCheck)
    set_model_selection = _part_setter("model_selection", SelectionResult)
    set_model_values = _part_setter("model", ModelValues)
    set_validation = _part_setter("validation", Validation)
    set_calibration_scores = _part_setter("calibration", Validation)
    set_target_scale_evidence = _part_setter("target_scale_evidence", TargetScaleEvidence)
    set_tool_pose_prior_cv = _part_setter("tool_pose_prior_cv", ToolPriorSelection)

    @property
    def camera_evaluation(self) -> CameraEvaluation:
        """The scores beside a camera fit (:class:`~fgcal.records.camera_evaluation.CameraEvaluation`, the flat
        ``metrics`` keys of :data:`~fgcal.records.camera_evaluation.SAVED_KEYS`; every field None when not
        scored); a malformed one is an InputError naming ``metrics``."""
        return CameraEvaluation.from_metrics(self.metrics)

    def set_camera_evaluation(self, scores: CameraEvaluation) -> None:
        """Record ``scores`` in their ``metrics`` keys, in place of those recorded before (a key recorded again
        keeps its place, one ``scores`` has not is removed)."""
        new = scores.to_dict()
        for key in SAVED_KEYS.values():
            if key not in new:
                self.metrics.pop(key, None)
        for key, value in new.items():
            self.metrics[key] = value

    @property
    def warnings(self) -> Warnings:
        """What the solve warns of (``metrics["warnings"]`` and their codes ``metrics["warning_codes"]``:
        :class:`~fgcal.records.warnings.Warnings`, empty when none was recorded); not a list of texts is an
        InputError naming ``metrics.warnings``, codes that are not one per text one naming
        ``metrics.warning_codes``."""
        return Warnings.from_metrics(self.metrics)

    @property
    def split(self) -> SplitCounts | None:
        """The calibration / validation counts (``metrics["n_calibration"]``, ``n_validation``), or None."""
        return SplitCounts.from_metrics(self.metrics)

    def set_split(self, split: SplitCounts) -> None:
        """Record ``split``'s counts in ``metrics`` (in place of those before)."""
        for key, value in split.to_dict().items():
            self.metrics[key] = value

    def set_staged_initialisation_s(self, seconds: float) -> None:
        """Record the staged solve a graph started from took ``seconds`` (``metrics["staged_initialisation_s"]``)."""
        self.metrics["staged_initialisation_s"] = float(seconds)

    @property
    def covariance_summary(self) -> CovarianceSummary | None:
        """How the covariance was computed (``metrics["covariance_method"]``, ``covariance_rank``, ``target_scale*``,
        ``scale_determined``); None when it was not."""
        return CovarianceSummary.from_metrics(self.metrics)

    def set_covariance_summary(self, summary: CovarianceSummary) -> None:
        """Record ``summary``'s keys in ``metrics`` (once, when the covariance is computed)."""
        new = summary.to_dict()
        for key in set(CovarianceSummary.KEYS) - set(new):
            self.metrics.pop(key, None)
        for key, value in new.items():      # in place: a key written before keeps its position
            self.metrics[key] = value

    def set_warnings(self, warnings: Warnings) -> None:
        """Record ``warnings`` in ``metrics["warnings"]`` and their codes in ``metrics["warning_codes"]`` (in place
        of those before; no codes key when no warning has a code)."""
        new = warnings.to_metrics()
        if CODES_KEY not in new:
            self.metrics.pop(CODES_KEY, None)
        for key, value in new.items():      # in place: a key written before keeps its position
            self.metrics[key] = value

    def add_warning(self, code: str, text: str) -> None:
        """Record one more warning (``code``: a key of :data:`fgcal.records.warnings.CODES`) after those recorded
        (new lists: a result copied from this one keeps its own)."""
        self.set_warnings(self.warnings.added(code, text))

    def set_bootstrap(self, summary: BootstrapSummary) -> None:
        """Record ``summary`` in ``metrics["bootstrap"]`` and in the verdict when there is one."""
        self.metrics["bootstrap"] = summary.to_dict()
        if self.verdict is not None:
            from dataclasses import replace

            self.verdict = replace(self.verdict, bootstrap=summary)

    def note_options(self, **settings: Any) -> None:
        """Record settings the solve used in :attr:`options` (a new mapping: a result copied from this one keeps
        its own; a setting already recorded keeps its place)."""
        self.options = {**self.options, **settings}

    # ---- typed views of the metrics --------------------------------------------------------------
    #: metrics key of each accuracy reference: "truth" (simulated truth, after a base/tool registration),
    #: "truth_nominal" (the nominal model against the truth), "measured" (the validation measurements:
    #: laser-tracker poses or points)
    ACCURACY_KEYS = {"truth": "validation_vs_truth", "truth_nominal": "validation_vs_truth_nominal_model",
                     "measured": "validation"}

    def accuracy(self, reference: str) -> ErrorSummary | None:
        """Validation tool-pose errors against ``reference`` (a key of :attr:`ACCURACY_KEYS`), or None."""
        if reference not in self.ACCURACY_KEYS:
            raise InputError(f"reference must be one of {sorted(self.ACCURACY_KEYS)}, got {reference!r}")
        if reference == "measured":
            v = self.validation
            return None if v is None or v.position_mean_mm is None else ErrorSummary.from_dict(
                v.to_dict(), "metrics.validation")     # e.g. no validation pose could be measured
        ev = self.camera_evaluation
        truth = ev.vs_truth if reference == "truth" else ev.vs_truth_nominal_model
        return None if truth is None else truth.summary

    @property
    def reprojection_rms_px(self) -> float | None:
        """RMS corner residual [px] on the calibration images (None without images)."""
        v = self.metrics.get("reprojection_rms_px")
        return None if v is None else float(v)

    @property
    def per_image_rms_px(self) -> dict[str, float] | None:
        """RMS corner residual [px] of each calibration image by name (None when not recorded: a staged solve, a
        file written before it); not a mapping of numbers is an InputError naming ``metrics.per_image_rms_px``."""
        d = self.metrics.get("per_image_rms_px")
        if d is None:
            return None
        if not isinstance(d, dict) or not all(isinstance(v, int | float) for v in d.values()):
            raise InputError(f"metrics.per_image_rms_px: expected image name -> RMS [px], got {show(d)}")
        return {str(k): float(v) for k, v in d.items()}

    @property
    def validation_reprojection_rms_px(self) -> float | None:
        """RMS corner residual [px] of the validation images predicted from the joint readings (or None)."""
        v = self.camera_evaluation.reprojection_rms_px
        return None if v is None else float(v)

    def sigma(self, name: str) -> float:
        """1-sigma of one named parameter."""
        try:
            return float(self.parameter_sigmas[self.parameter_names.index(name)])
        except ValueError:
            raise InputError(f"no parameter named {name!r}") from None

    # ---- result folder -------------------------------------------------------------------------
    def to_file(self) -> ResultFile:
        """The result folder's content (:class:`~fgcal.io.result_file.ResultFile`): the robot with its status
        block, the verdict (computed when none is attached), the nested records as plain mappings."""
        return ResultFile(
            method=self.method, setup=self.setup, converged=self.converged, status=self.status, message=self.message,
            kind=self.kind, robot=None if self.robot is None else self.robot_with_status(),
            robot_nominal=self.robot_nominal, transforms=self.transforms, marker_map=self.marker_map,
            camera=self.camera, parameter_names=self.parameter_names, parameter_values=self.parameter_values,
            parameter_sigmas=self.parameter_sigmas, correlation=self.correlation,
            identifiability=None if self.identifiability is None else self.identifiability.to_dict(),
            history=plain(self.history), metrics=plain(self.metrics), skipped=self.skipped, timings=self.timings,
            options=plain(self.options), verdict=plain(self.get_verdict().to_dict()), error_model=self.error_model,
            residuals=self.residuals)

    @staticmethod
    def from_file(content: ResultFile) -> CalibrationResult:
        """The result of a read result folder (:func:`~fgcal.io.result_file.read_result_folder`)."""
        ident, verdict = content.identifiability, content.verdict
        return CalibrationResult(
            method=content.method, setup=content.setup, kind=content.kind, robot=content.robot,
            robot_nominal=content.robot_nominal, converged=content.converged, status=content.status,
            message=content.message, transforms=dict(content.transforms), marker_map=content.marker_map,
            camera=content.camera, parameter_names=list(content.parameter_names),
            parameter_values=content.parameter_values, parameter_sigmas=content.parameter_sigmas,
            correlation=content.correlation,
            identifiability=None if ident is None else Identifiability(
                ident["n_parameters"], ident["rank"], ident["singular_values"], ident["condition_number"],
                ident["rcond"], np.zeros((0, ident["n_parameters"]))),
            residuals=content.residuals,
            history=[Iteration.from_dict(h, method_cost(content.method, content.kind)) for h in content.history],
            metrics=content.metrics, options=content.options, error_model=content.error_model,
            skipped=list(content.skipped), timings=dict(content.timings),
            verdict=None if verdict is None else Verdict.from_dict(verdict))

    def to_mapping(self) -> dict:
        """calibration.yaml's mapping (:meth:`fgcal.io.result_file.ResultFile.to_mapping`)."""
        return self.to_file().to_mapping()

    def save(self, folder: str | Path, force: bool = False, named: str | Path | None = None) -> Path:
        """Write the result folder atomically (temp folder + rename); refuses to replace one without ``force``.
        ``named``: the folder report.md's next commands name (default ``folder``; a result written inside a
        temporary folder that is renamed afterwards, as a report's ``results/``, names where it will be)."""
        return write_result_folder(folder, self.to_file(), self._folder_report(folder if named is None else named),
                                   force)

    def folder_files(self, named: str | Path) -> dict[str, str]:
        """The files :meth:`save` writes (name -> text) for a result folder that will be at ``named`` (e.g. drawn
        up on a cluster's worker and written by the caller)."""
        return result_folder_files(self.to_file(), self._folder_report(named))

    def _folder_report(self, named: str | Path) -> str:
        return self.summary_markdown(Path(named), self.options.get("dataset"))

    def summary_markdown(self, folder: str | Path = ".", dataset: str | None = None) -> str:
        """The result folder's report.md (:func:`fgcal.records.digest.result_markdown`): verdict, next commands
        (``folder``: the result folder they name; ``dataset``: the dataset of a re-solve), checks, choices and
        the numbers as tables."""
        from fgcal.records.digest import result_markdown

        return result_markdown(self, str(folder), dataset)


#: each ``metrics`` key that has a typed record or view -> the :class:`CalibrationResult` attribute that reads it
#: (what scripts read instead of the mapping: tests/test_public_imports.py)
TYPED_KEYS: dict[str, str] = {
    "choices": "choices", "noise_estimation": "noise_estimation", "outliers": "outliers", "bootstrap": "bootstrap",
    "frame_check": "frame_check", "model_selection": "model_selection", "model": "model_values",
    "validation": "validation", "calibration": "calibration_scores", "target_scale_evidence": "target_scale_evidence",
    "tool_pose_prior_cv": "tool_pose_prior_cv", "n_calibration": "split", "n_validation": "split",
    **{key: "covariance_summary" for key in CovarianceSummary.KEYS},
    "warnings": "warnings", CODES_KEY: "warnings", "reprojection_rms_px": "reprojection_rms_px",
    "per_image_rms_px": "per_image_rms_px",
    **{key: f"camera_evaluation.{name}" for name, key in SAVED_KEYS.items()}}


def load_result(folder: str | Path) -> CalibrationResult:
    """Load a result folder written by :meth:`CalibrationResult.save`.

    Every key of calibration.yaml is read by a typed reader (:mod:`fgcal.validate`); a malformed value is a
    one-line :class:`ResultError` naming calibration.yaml and the key (``parameters[3].sigma``, ...)."""
    return CalibrationResult.from_file(read_result_folder(folder))


def plain(obj: Any, nan_as_none: bool = False) -> Any:
    """Convert numpy scalars / arrays inside nested containers to plain Python (for YAML; for JSON with
    ``nan_as_none``, non-finite floats become None)."""
    if isinstance(obj, Iteration):
        obj = obj.to_dict()
    if isinstance(obj, Setup):
        return obj.name
    if isinstance(obj, Spelling):       # an option parsed to its member (a Loss): the file keeps the spelling
        return obj.value
    if isinstance(obj, dict):
        return {str(k): plain(v, nan_as_none) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [plain(v, nan_as_none) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist(), nan_as_none)
    if isinstance(obj, np.floating | float):
        return None if nan_as_none and not np.isfinite(obj) else float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj
