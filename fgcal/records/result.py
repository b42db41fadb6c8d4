"""One result type for every method (staged, graph), and its result folder.

Result folder (docs/conventions.md): ``robot.yaml`` (calibrated robot file), ``robot_nominal.yaml`` (the
starting model), ``calibration.yaml`` (method,
setup, hand-eye, marker map, camera, 1-sigma uncertainties, convergence, identifiability, metrics),
``residuals.csv`` (per corner or per measurement) and ``report.md``. The folder is written into a temporary
sibling and renamed into place, so an interrupted save leaves nothing half-written; an existing folder is
replaced only with ``force=True``.
"""

from __future__ import annotations

import csv
import io
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from fgcal import validate
from fgcal.errors import FgcalError, InputError
from fgcal.io.atomic import writing_folder
from fgcal.io.dataset import Kind
from fgcal.io.robot_file import load_robot, save_robot
from fgcal.io.yamlio import dump_yaml, pose_from_yaml, pose_to_yaml, read_yaml
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.robot import Robot
from fgcal.kinematics.setup import Setup, get_setup
from fgcal.metrics import ErrorSummary
from fgcal.records.identifiability import Identifiability
from fgcal.records.verdict import Verdict, verdict_for

RESULT_FORMAT = "fgcal-result/1"
log = logging.getLogger(__name__)


class ResultError(FgcalError):
    """A result folder is missing, incomplete or would be overwritten."""


#: cost definitions of the solvers' iteration histories: name -> unit
COSTS = {
    "whitened cost": "-",                      # GTSAM's ½ Σ ‖whitened, robust-weighted residual‖² (every graph)
    "mean calibration position error": "mm",   # (older result folders: the staged method's position error)
    "pose residual sum of squares": "rad^2 + m^2",  # the staged POE least squares Σ‖y_j‖² (paper, mixed units)
    "calibration position RMS squared": "mm^2",  # the staged POE least squares on tracker poses
}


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


#: the ``setup:`` of a tracker result in calibration.yaml (tracker data has no camera setup)
TRACKER_SETUP_TEXT = "tracker"


def parse_result_setup(text: str, where: str) -> tuple[Setup | None, Kind | None]:
    """The setup and kind of calibration.yaml's ``setup:`` text: ``tracker`` is tracker data (no setup), a camera
    setup's name is that setup (the kind then follows from the result's robot); else :class:`ResultError`."""
    if text == TRACKER_SETUP_TEXT:
        return None, Kind.TRACKER
    return get_setup(text, where, ResultError), None


def iteration_history(records: Sequence[dict], cost_name: str) -> list[Iteration]:
    """Typed records from dicts with ``iteration`` and ``cost`` (the rest goes to ``info``)."""
    out = []
    for r in records:
        d = dict(r)
        out.append(Iteration(int(d.pop("iteration")), float(d.pop("cost")), cost_name, "", d))
    return out


#: residual table columns per unit: vision residuals are du, dv [px]; tracker residuals the position error
#: [mm] and the orientation error [deg] per measurement
RESIDUAL_COLUMNS = {"px": ("du_px", "dv_px"), "mm_deg": ("position_error_mm", "orientation_error_deg")}


@dataclass(frozen=True)
class Residuals:
    """Per-corner (or per-measurement) residuals at the solution.

    Attributes:
        image: (N,) image name (or sample index as text); marker_id: (N,) (-1 for measurements);
        corner: (N,) corner index 0..3 (-1 for measurements);
        du, dv: (N,) with ``unit="px"``: the corner residual [px]; with ``unit="mm_deg"`` (tracker): the
            position error [mm] and the orientation error [deg] (:attr:`column_names` says which).
    """

    image: np.ndarray
    marker_id: np.ndarray
    corner: np.ndarray
    du: np.ndarray
    dv: np.ndarray
    unit: str = "px"

    @staticmethod
    def from_markers(per_image: list[tuple[str, np.ndarray, np.ndarray]], unit: str = "px") -> Residuals:
        """From ``(image name, marker ids (k,), residuals (Pk, 2))`` per image, corners in OpenCV order
        (P = 4 points per marker, 1 per saddle corner; P is taken from the shapes)."""
        if not per_image:
            return Residuals(np.zeros(0, str), np.zeros(0, int), np.zeros(0, int), np.zeros(0), np.zeros(0), unit)
        P = [np.asarray(r).size // (2 * len(ids)) if len(ids) else 4 for _, ids, r in per_image]
        rows = list(zip(per_image, P, strict=True))
        names = np.concatenate([np.repeat(np.array([n]), p * len(ids)) for (n, ids, _), p in rows])
        ids = np.concatenate([np.repeat(np.asarray(ids, int), p) for (_, ids, _), p in rows])
        corner = np.concatenate([np.tile(np.arange(p), len(ids_)) for (_, ids_, _), p in rows])
        r = np.concatenate([np.asarray(r, float).reshape(-1, 2) for _, _, r in per_image])
        return Residuals(names, ids, corner, r[:, 0], r[:, 1], unit)

    @property
    def column_names(self) -> tuple[str, str]:
        """Names (with units) of the two value columns, e.g. ``("du_px", "dv_px")``."""
        if self.unit not in RESIDUAL_COLUMNS:
            raise InputError(f"residual unit must be one of {sorted(RESIDUAL_COLUMNS)}, got {self.unit!r}")
        return RESIDUAL_COLUMNS[self.unit]

    def columns(self) -> dict[str, np.ndarray]:
        """The two value columns by their unit-tagged names."""
        a, b = self.column_names
        return {a: self.du, b: self.dv}

    @property
    def norm(self) -> np.ndarray:
        """(N,) residual length [px] of each corner (pixel residuals only)."""
        self._require_px("norm")
        return np.hypot(self.du, self.dv)

    def rms(self) -> float:
        """RMS corner residual length [px] (pixel residuals only; tracker residuals: :meth:`rms_by_column`)."""
        self._require_px("rms")
        return float(np.sqrt(np.mean(self.du**2 + self.dv**2))) if len(self.du) else float("nan")

    def rms_by_column(self) -> dict[str, float]:
        """RMS of each value column, by its unit-tagged name."""
        return {k: float(np.sqrt(np.mean(v**2))) if len(v) else float("nan") for k, v in self.columns().items()}

    def _require_px(self, what: str) -> None:
        if self.unit != "px":
            raise InputError(f"Residuals.{what}: a corner residual length needs pixel residuals, these are "
                             f"{self.column_names} (use rms_by_column)")

    def to_csv(self) -> str:
        """residuals.csv: ``image, marker_id, corner`` and the two value columns (%.6g), column by column (each
        image name is CSV-quoted once, as :mod:`csv` would quote it)."""
        head = _csv_line(["image", "marker_id", "corner", *self.column_names])
        names, inverse = np.unique(np.asarray(self.image, dtype=str), return_inverse=True)
        quoted = [_csv_line([n, ""])[:-2] for n in names.tolist()]        # the field as csv.writer writes it
        cells = ([quoted[i] for i in inverse.ravel().tolist()], np.asarray(self.marker_id, int).astype(str).tolist(),
                 np.asarray(self.corner, int).astype(str).tolist(),
                 [f"{x:.6g}" for x in np.asarray(self.du, float).tolist()],
                 [f"{x:.6g}" for x in np.asarray(self.dv, float).tolist()])
        return head + "".join(",".join(r) + "\n" for r in zip(*cells, strict=True))


def _csv_line(fields: list[str]) -> str:
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerow(fields)
    return out.getvalue()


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
            ``poe``), None without a robot; ``metrics["model"]`` holds its physical values.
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
        """Names of what a solver attached for later in-process work (private attributes that are not fields: a
        GTSAM graph for the noise estimate, a deferred covariance, the outlier refit's robust start)."""
        names = {f.name for f in fields(self)}
        return [k for k in vars(self) if k.startswith("_") and k not in names]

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
        d = self.metrics.get(self.ACCURACY_KEYS[reference])
        if not isinstance(d, dict) or "position_mean_mm" not in d:   # e.g. no validation pose could be measured
            return None
        return ErrorSummary.from_dict(d, f"metrics.{self.ACCURACY_KEYS[reference]}")

    @property
    def reprojection_rms_px(self) -> float | None:
        """RMS corner residual [px] on the calibration images (None without images)."""
        v = self.metrics.get("reprojection_rms_px")
        return None if v is None else float(v)

    @property
    def validation_reprojection_rms_px(self) -> float | None:
        """RMS corner residual [px] of the validation images predicted from the joint readings (or None)."""
        v = self.metrics.get("validation_reprojection_rms_px")
        return None if v is None else float(v)

    def sigma(self, name: str) -> float:
        """1-sigma of one named parameter."""
        try:
            return float(self.parameter_sigmas[self.parameter_names.index(name)])
        except ValueError:
            raise InputError(f"no parameter named {name!r}") from None

    # ---- result folder -------------------------------------------------------------------------
    def to_mapping(self) -> dict:
        from fgcal.vision.targets import marker_map_to_dict

        return {
            "format": RESULT_FORMAT,
            "method": self.method,
            "setup": self.setup_name,
            "converged": bool(self.converged),
            "status": self.status,
            "message": self.message,
            "transforms": {k: pose_to_yaml(T, exact=True) for k, T in self.transforms.items()},
            "marker_map": None if self.marker_map is None else marker_map_to_dict(self.marker_map),
            "camera": None if self.camera is None else self.camera.to_dict(),
            "parameters": [{"name": n, "value": float(v), "sigma": float(s)} for n, v, s in
                           zip(self.parameter_names, self.parameter_values, self.parameter_sigmas, strict=True)],
            "correlation": None if self.correlation is None else [[float(x) for x in r] for r in self.correlation],
            "identifiability": None if self.identifiability is None else self.identifiability.to_dict(),
            "history": plain(self.history),
            "metrics": plain(self.metrics),
            "skipped": [{"item": str(a), "reason": str(b)} for a, b in self.skipped],
            "timings_s": {k: float(v) for k, v in self.timings.items()},
            "options": plain(self.options),
            "verdict": plain(self.get_verdict().to_dict()),
            "error_model": None if self.error_model is None else self.error_model.name,
        }

    def save(self, folder: str | Path, force: bool = False) -> Path:
        """Write the result folder atomically (temp folder + rename); refuses to replace one without ``force``."""
        folder = Path(folder)
        if folder.exists() and not force:
            raise ResultError(f"{folder} exists; pass force=True (CLI: --force) to replace it")
        with writing_folder(folder, replace=force) as tmp:
            if self.robot is not None:
                save_robot(self.robot_with_status(), tmp / "robot.yaml")
            if self.robot_nominal is not None:
                save_robot(self.robot_nominal, tmp / "robot_nominal.yaml")
            (tmp / "calibration.yaml").write_text(dump_yaml(self.to_mapping()), encoding="utf-8")
            if self.residuals is not None:
                (tmp / "residuals.csv").write_text(self.residuals.to_csv(), encoding="utf-8")
            (tmp / "report.md").write_text(self.summary_markdown(folder, self.options.get("dataset")),
                                           encoding="utf-8")
        return folder

    def summary_markdown(self, folder: str | Path = ".", dataset: str | None = None) -> str:
        """The result folder's report.md (:func:`fgcal.records.digest.result_markdown`): verdict, next commands
        (``folder``: the result folder they name; ``dataset``: the dataset of a re-solve), checks, choices and
        the numbers as tables."""
        from fgcal.records.digest import result_markdown

        return result_markdown(self, str(folder), dataset)


#: the keys of calibration.yaml (:meth:`CalibrationResult.to_mapping`); any other is an error
RESULT_KEYS = ("format", "method", "setup", "converged", "status", "message", "transforms", "marker_map", "camera",
               "parameters", "correlation", "identifiability", "history", "metrics", "skipped", "timings_s",
               "options", "verdict", "error_model")
#: largest parameter count a result file may declare (a POE robot has 6 per joint plus poses and intrinsics)
MAX_PARAMETERS = 100_000


def load_result(folder: str | Path) -> CalibrationResult:
    """Load a result folder written by :meth:`CalibrationResult.save`.

    Every key of calibration.yaml is read by a typed reader (:mod:`fgcal.validate`); a malformed value is a
    one-line :class:`ResultError` naming calibration.yaml and the key (``parameters[3].sigma``, ...)."""
    from fgcal.vision.camera import Camera
    from fgcal.vision.targets import marker_map_from_dict

    folder = Path(folder)
    if not folder.is_dir():
        raise ResultError(f"{folder}: result folder not found")
    path = folder / "calibration.yaml"
    data = read_yaml(path, ResultError)
    if not isinstance(data, dict) or data.get("format") != RESULT_FORMAT:
        raise ResultError(f"{path}: not an fgcal result (format {RESULT_FORMAT!r} expected)")
    w = f"{path}:"
    validate.allowed_keys(data, RESULT_KEYS, str(path), ResultError)
    missing = [k for k in ("method", "setup", "converged", "status") if k not in data]
    if missing:
        raise ResultError(f"{path}: missing key(s) {missing}")
    robot = load_robot(folder / "robot.yaml") if (folder / "robot.yaml").is_file() else None
    # the starting model (result folders written before it was saved: None, not the calibrated robot)
    nominal_path = folder / "robot_nominal.yaml"
    robot_nominal = load_robot(nominal_path) if nominal_path.is_file() else None
    method = _text(data["method"], f"{w} method")
    setup, kind = parse_result_setup(_text(data["setup"], f"{w} setup"), f"{w} setup")
    if not isinstance(data["converged"], bool):
        raise ResultError(f"{w} converged: expected true or false, got {validate.show(data['converged'])}")
    names, values, sigmas = _parameters(data.get("parameters"), f"{w} parameters")
    mm, cam = data.get("marker_map"), data.get("camera")
    metrics = _optional_mapping(data, "metrics", w)
    return CalibrationResult(
        method=method, setup=setup, kind=kind, robot=robot, robot_nominal=robot_nominal, converged=data["converged"],
        status=_text(data["status"], f"{w} status"),
        message=_text(data.get("message", ""), f"{w} message", allow_empty=True),
        transforms={validate.text(k, f"{w} transforms key", ResultError, max_len=128):
                    pose_from_yaml(v, f"{w} transforms.{k}", ResultError)
                    for k, v in _optional_mapping(data, "transforms", w).items()},
        marker_map=None if not mm else marker_map_from_dict(mm, f"{w} marker_map", ResultError),
        camera=None if not cam else Camera.from_dict(cam, f"{w} camera", ResultError),
        parameter_names=names, parameter_values=values, parameter_sigmas=sigmas,
        correlation=_correlation(data.get("correlation"), len(names), f"{w} correlation"),
        identifiability=_identifiability(data.get("identifiability"), f"{w} identifiability"),
        residuals=_load_residuals(folder / "residuals.csv"),
        history=_history(data.get("history"), method_cost(method, kind), f"{w} history"),
        metrics=metrics, options=_optional_mapping(data, "options", w),
        error_model=_error_model(data, metrics, method, robot if robot_nominal is None else robot_nominal, w),
        skipped=_skipped(data.get("skipped"), f"{w} skipped"),
        timings={validate.text(k, f"{w} timings_s key", ResultError, max_len=128):
                 validate.number(v, f"{w} timings_s.{k}", ResultError, nonnegative=True, unit="s")
                 for k, v in _optional_mapping(data, "timings_s", w).items()},
        verdict=_verdict(data.get("verdict"), f"{w} verdict"))


def _error_model(data: dict, metrics: dict, method: str, robot: Robot | None, w: str) -> ErrorModel | None:
    """The result's error model: ``error_model:`` (a model name, or null); in files written before that key, the
    name in ``metrics.model.model``, and for the staged method the free twists (``poe``: its only model)."""
    if robot is None:
        return None
    if "error_model" in data:
        if data["error_model"] is None:
            return None
        name = validate.text(data["error_model"], f"{w} error_model", ResultError, max_len=256)
        try:
            return ErrorModel.from_name(name, robot)
        except InputError as exc:
            raise ResultError(f"{w} error_model: {exc}") from None
    recorded = metrics.get("model")
    name = recorded.get("model") if isinstance(recorded, dict) else None
    if not isinstance(name, str) or not name:
        return ErrorModel("poe", robot.n_joints) if method == "staged" else None
    try:
        return ErrorModel.from_name(name, robot)
    except InputError as exc:   # an older file's model this version cannot rebuild: the file still loads
        log.info("%s metrics.model.model %r is not an error model of this version (%s)", w, name, exc)
        return None


def _text(value: Any, where: str, allow_empty: bool = False) -> str:
    return validate.text(value, where, ResultError, max_len=100_000, allow_empty=allow_empty)


def _optional_mapping(data: dict, key: str, w: str) -> dict:
    value = data.get(key)
    return {} if value is None else dict(validate.mapping(value, f"{w} {key}", ResultError))


def _maybe_number(value: Any, where: str) -> float:
    """A number, or NaN / inf / None (written for "not available", e.g. the staged method's sigmas)."""
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return float("nan") if value is None else float(value)
    return validate.number(value, where, ResultError)


def _parameters(value: Any, where: str) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(names, values, 1-sigmas) of ``parameters: [{name, value, sigma}, ...]``."""
    names, values, sigmas = [], [], []
    for k, p in enumerate(validate.sequence(value or [], where, ResultError, high=MAX_PARAMETERS)):
        pw = f"{where}[{k}]"
        validate.mapping(p, pw, ResultError, known=("name", "value", "sigma"))
        if "name" not in p or "value" not in p:
            raise ResultError(f"{pw}: expected {{name, value, sigma}}, got {validate.show(p)}")
        names.append(validate.text(p["name"], f"{pw}.name", ResultError, max_len=256))
        values.append(validate.number(p["value"], f"{pw}.value", ResultError))
        sigmas.append(_maybe_number(p.get("sigma"), f"{pw}.sigma"))
    return names, np.array(values, dtype=float), np.array(sigmas, dtype=float)


def _correlation(value: Any, n: int, where: str) -> np.ndarray | None:
    if value is None:
        return None
    rows = validate.sequence(value, where, ResultError, low=n, high=n)
    return np.array([[_maybe_number(x, f"{where}[{i}]") for x in
                      validate.sequence(r, f"{where}[{i}]", ResultError, low=n, high=n)] for i, r in enumerate(rows)])


def _identifiability(value: Any, where: str) -> Identifiability | None:
    if not value:
        return None
    d = validate.mapping(value, where, ResultError, known=("n_parameters", "rank", "full_rank", "condition_number",
                                                          "rcond", "singular_values", "unidentifiable_directions"))
    missing = [k for k in ("n_parameters", "rank", "singular_values", "condition_number", "rcond") if k not in d]
    if missing:
        raise ResultError(f"{where}: missing key(s) {missing}")
    n = validate.count(d["n_parameters"], f"{where}.n_parameters", ResultError, high=MAX_PARAMETERS)
    rank = validate.integer(d["rank"], f"{where}.rank", ResultError, low=0, high=n)
    sv = validate.float_array(d["singular_values"], (None,), f"{where}.singular_values", ResultError)
    if len(sv) > n:
        raise ResultError(f"{where}.singular_values: {len(sv)} values for {n} parameters")
    cond = _maybe_number(d["condition_number"], f"{where}.condition_number")
    rcond = validate.number(d["rcond"], f"{where}.rcond", ResultError, nonnegative=True)
    return Identifiability(n, rank, sv, cond, rcond, np.zeros((0, n)))


def _load_residuals(rpath: Path) -> Residuals | None:
    """residuals.csv (image, marker_id, corner, two value columns), every cell a checked number (column by column;
    a table with a bad cell is read again cell by cell for the one-line error that names it)."""
    if not rpath.is_file():
        return None
    rows = validate.read_csv(rpath, ResultError) or [(1, [])]
    unit = _residual_unit(rows[0][1][3:5], rpath)
    body = [r for _, r in rows[1:]]
    table = _residual_columns(body, unit)
    return table if table is not None else _residuals_cell_by_cell(rpath, rows, unit)


def _residual_columns(body: list[list[str]], unit: str) -> Residuals | None:
    """The table's columns, converted at once; None when any cell would fail a check (then read cell by cell)."""
    if any(len(r) != 5 for r in body):
        return None
    if not body:
        return Residuals(np.array([]), np.zeros(0, int), np.zeros(0, int), np.zeros(0), np.zeros(0), unit)
    image, mid, corner, a, b = (list(c) for c in zip(*body, strict=True))
    if max(max(map(len, col)) for col in (mid, corner, a, b)) > 64:          # number_cell's length limit
        return None
    try:
        ints = np.array([mid, corner], dtype=float)
        values = np.array([a, b], dtype=float)
    except ValueError:
        return None
    whole = np.isfinite(ints).all() and (ints == np.floor(ints)).all() and np.abs(ints).max() <= validate.MAX_INT
    bad = np.argwhere(~np.isfinite(values))                                # only "nan" cells may be non-finite
    if not whole or any((a, b)[j][i].strip().lower() != "nan" for j, i in bad.tolist()):
        return None
    return Residuals(np.array(image), ints[0].astype(int), ints[1].astype(int), values[0], values[1], unit)


def _residuals_cell_by_cell(rpath: Path, rows: list[tuple[int, list[str]]], unit: str) -> Residuals:
    image, mid, corner, a, b = [], [], [], [], []
    for line, r in rows[1:]:
        where = f"{rpath} line {line}"
        if len(r) != 5:
            raise ResultError(f"{where}: expected 5 fields, got {len(r)}")
        image.append(r[0])
        mid.append(validate.integer_cell(r[1], f"{where}: marker_id", ResultError))
        corner.append(validate.integer_cell(r[2], f"{where}: corner", ResultError))
        a.append(_residual_cell(r[3], f"{where}: {rows[0][1][3]}"))
        b.append(_residual_cell(r[4], f"{where}: {rows[0][1][4]}"))
    return Residuals(np.array(image), np.array(mid, dtype=int), np.array(corner, dtype=int), np.array(a, float),
                     np.array(b, float), unit)


def _residual_cell(cell: str, where: str) -> float:
    """A residual value: a finite number, or ``nan`` (a point that did not project)."""
    return float("nan") if cell.strip().lower() == "nan" else validate.number_cell(cell, where, ResultError)


def _history(value: Any, default_cost: str, where: str) -> list[Iteration]:
    out = []
    for k, h in enumerate(validate.sequence(value or [], where, ResultError)):
        hw = f"{where}[{k}]"
        h = dict(validate.mapping(h, hw, ResultError))
        if "iteration" not in h or "cost" not in h:
            raise ResultError(f"{hw}: expected a mapping with iteration and cost, got {validate.show(h)}")
        it = validate.integer(h.pop("iteration"), f"{hw}.iteration", ResultError, low=0, high=validate.MAX_COUNT)
        cost = _maybe_number(h.pop("cost"), f"{hw}.cost")
        name = validate.choice(h.pop("cost_name", default_cost), tuple(COSTS), f"{hw}.cost_name", ResultError)
        unit = validate.text(h.pop("cost_unit", ""), f"{hw}.cost_unit", ResultError, max_len=64, allow_empty=True)
        out.append(Iteration(it, cost, name, unit, h))
    return out


def _skipped(value: Any, where: str) -> list[tuple[str, str]]:
    out = []
    for k, s in enumerate(validate.sequence(value or [], where, ResultError)):
        sw = f"{where}[{k}]"
        validate.mapping(s, sw, ResultError, known=("item", "reason"))
        out.append((_text(s.get("item", ""), f"{sw}.item", True), _text(s.get("reason", ""), f"{sw}.reason", True)))
    return out


def _verdict(value: Any, where: str) -> Verdict | None:
    from fgcal.io.robot_file import CALIBRATION_STATUSES

    if value is None:
        return None
    d = validate.mapping(value, where, ResultError, known=("status", "calibrated", "reasons", "advice",
                                                          "predicted_position_error_mm",
                                                          "predicted_position_error_max_mm", "bootstrap", "checks"))
    status = validate.choice(d.get("status"), CALIBRATION_STATUSES, f"{where}.status", ResultError)
    lists = {k: [_text(x, f"{where}.{k}[{i}]") for i, x in
                 enumerate(validate.sequence(d.get(k) or [], f"{where}.{k}", ResultError))]
             for k in ("reasons", "advice")}
    nums = {k: None if d.get(k) is None else validate.number(d[k], f"{where}.{k}", ResultError, nonnegative=True,
                                                             unit="mm")
            for k in ("predicted_position_error_mm", "predicted_position_error_max_mm")}
    boot = d.get("bootstrap")
    if boot is not None:
        validate.mapping(boot, f"{where}.bootstrap", ResultError)
    checks = []
    for k, c in enumerate(validate.sequence(d.get("checks") or [], f"{where}.checks", ResultError)):
        cw = f"{where}.checks[{k}]"
        validate.mapping(c, cw, ResultError, known=("name", "status", "summary", "reason", "advice", "values"))
        validate.choice(c.get("status"), ("pass", "warn", "fail", "skip"), f"{cw}.status", ResultError)
        if c.get("values") is not None:
            validate.mapping(c["values"], f"{cw}.values", ResultError)
        checks.append({**c, **{f: _text(c.get(f, ""), f"{cw}.{f}", True) for f in ("name", "summary", "reason",
                                                                               "advice")}})
    return Verdict.from_dict({**d, "status": status, **lists, **nums, "bootstrap": boot, "checks": checks})


def _residual_unit(header: list[str], path: Path) -> str:
    """The unit of a residuals.csv from its value column names (also the older ``du_<unit>`` form)."""
    for unit, names in RESIDUAL_COLUMNS.items():
        if list(header) in (list(names), [f"du_{unit}", f"dv_{unit}"]):
            return unit
    raise ResultError(f"{path}: expected the value columns of one of {list(RESIDUAL_COLUMNS.values())}, "
                      f"got {header}")


def plain(obj: Any, nan_as_none: bool = False) -> Any:
    """Convert numpy scalars / arrays inside nested containers to plain Python (for YAML; for JSON with
    ``nan_as_none``, non-finite floats become None)."""
    if isinstance(obj, Iteration):
        obj = obj.to_dict()
    if isinstance(obj, Setup):
        return obj.name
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
