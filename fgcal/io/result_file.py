"""The result folder's file format (``calibration.yaml`` ``format: fgcal-result/1``, ``residuals.csv``, the robot
files) on plain typed fields: :class:`ResultFile` and its reader / writer.

:class:`fgcal.records.result.CalibrationResult` (one layer up) converts itself to a :class:`ResultFile`
(``to_file``) and back (``from_file``); its ``save`` and :func:`fgcal.records.result.load_result` go through
:func:`write_result_folder` and :func:`read_result_folder`. The records above io call this module directly, so no
writer is registered (as :meth:`fgcal.kinematics.robot.Robot.save` needs: kinematics sits below io).

Result folder (docs/conventions.md): ``robot.yaml`` (calibrated robot file), ``robot_nominal.yaml`` (the
starting model), ``calibration.yaml`` (method, setup, hand-eye, marker map, camera, 1-sigma uncertainties,
convergence, identifiability, metrics), ``residuals.csv`` (per corner or per measurement) and ``report.md``. The
folder is written into a temporary sibling and renamed into place, so an interrupted save leaves nothing
half-written; an existing folder is replaced only with ``force=True``. Every key of calibration.yaml is read by a
typed reader (:mod:`fgcal.validate`); a malformed value is a one-line :class:`ResultError` naming calibration.yaml
and the key (``parameters[3].sigma``, ...).
"""

from __future__ import annotations

import csv
import io
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fgcal import validate
from fgcal.errors import FgcalError, InputError
from fgcal.io.atomic import output_error, writing_folder
from fgcal.io.dataset import Kind
from fgcal.io.robot_file import CALIBRATION_STATUSES, load_robot, robot_text
from fgcal.io.yamlio import dump_yaml, pose_from_yaml, pose_to_yaml, read_yaml
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.robot import Robot
from fgcal.kinematics.setup import Setup, get_setup

RESULT_FORMAT = "fgcal-result/1"
log = logging.getLogger(__name__)


class ResultError(FgcalError):
    """A result folder is missing, incomplete or would be overwritten."""


#: cost definitions of the solvers' iteration histories (``history[*].cost_name``): name -> unit
COSTS = {
    "whitened cost": "-",                      # GTSAM's ½ Σ ‖whitened, robust-weighted residual‖² (every graph)
    "mean calibration position error": "mm",   # (older result folders: the staged method's position error)
    "pose residual sum of squares": "rad^2 + m^2",  # the staged POE least squares Σ‖y_j‖² (paper, mixed units)
    "calibration position RMS squared": "mm^2",  # the staged POE least squares on tracker poses
}

#: the ``setup:`` of a tracker result in calibration.yaml (tracker data has no camera setup)
TRACKER_SETUP_TEXT = "tracker"


def parse_result_setup(text: str, where: str) -> tuple[Setup | None, Kind | None]:
    """The setup and kind of calibration.yaml's ``setup:`` text: ``tracker`` is tracker data (no setup), a camera
    setup's name is that setup (the kind then follows from the result's robot); else :class:`ResultError`."""
    if text == TRACKER_SETUP_TEXT:
        return None, Kind.TRACKER
    return get_setup(text, where, ResultError), None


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
        n_markers = np.array([len(ids) for _, ids, _ in per_image], int)
        n_points = np.array([np.asarray(r).size // 2 for _, _, r in per_image], int)
        P = np.where(n_markers > 0, n_points // np.maximum(n_markers, 1), 4)      # points per marker, per image
        per_marker = np.repeat(P, n_markers)
        names = np.repeat(np.array([n for n, _, _ in per_image]), P * n_markers)
        ids = np.repeat(np.concatenate([np.asarray(ids, int).reshape(-1) for _, ids, _ in per_image]), per_marker)
        corner = np.arange(len(ids)) - np.repeat(np.cumsum(per_marker) - per_marker, per_marker)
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


@dataclass(frozen=True)
class ResultFile:
    """What a result folder holds, on plain typed fields (the typed records of the result are one layer up).

    Attributes:
        method, setup (None: tracker data, written ``setup: tracker``), converged, status, message: as in
            :class:`~fgcal.records.result.CalibrationResult`; kind: :attr:`Kind.TRACKER` for ``setup: tracker``,
            else None (read; not written).
        robot: robot.yaml (the calibrated robot, with its ``calibration:`` status block); robot_nominal:
            robot_nominal.yaml.
        transforms, marker_map, camera, parameter_names / values / sigmas, correlation, error_model, residuals
            (residuals.csv), skipped, timings (``timings_s``): typed values.
        identifiability, history (one mapping per iteration: ``iteration``, ``cost``, ``cost_name`` and
            ``cost_unit`` when written, the info), metrics, options, verdict: plain mappings (YAML-ready).
    """

    method: str
    setup: Setup | None
    converged: bool
    status: str
    message: str = ""
    kind: Kind | None = None
    robot: Robot | None = None
    robot_nominal: Robot | None = None
    transforms: dict[str, np.ndarray] = field(default_factory=dict)
    marker_map: Any = None
    camera: Any = None
    parameter_names: list[str] = field(default_factory=list)
    parameter_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    parameter_sigmas: np.ndarray = field(default_factory=lambda: np.zeros(0))
    correlation: np.ndarray | None = None
    identifiability: dict | None = None
    history: list[dict] = field(default_factory=list)
    metrics: dict = field(default_factory=dict)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    verdict: dict | None = None
    error_model: ErrorModel | None = None
    residuals: Residuals | None = None

    def to_mapping(self) -> dict:
        """calibration.yaml's mapping (the keys of :data:`RESULT_KEYS`, in that order)."""
        from fgcal.vision.targets import marker_map_to_dict

        return {
            "format": RESULT_FORMAT,
            "method": self.method,
            "setup": TRACKER_SETUP_TEXT if self.setup is None else self.setup.name,
            "converged": bool(self.converged),
            "status": self.status,
            "message": self.message,
            "transforms": {k: pose_to_yaml(T, exact=True) for k, T in self.transforms.items()},
            "marker_map": None if self.marker_map is None else marker_map_to_dict(self.marker_map),
            "camera": None if self.camera is None else self.camera.to_dict(),
            "parameters": [{"name": n, "value": float(v), "sigma": float(s)} for n, v, s in
                           zip(self.parameter_names, self.parameter_values, self.parameter_sigmas, strict=True)],
            "correlation": None if self.correlation is None else [[float(x) for x in r] for r in self.correlation],
            "identifiability": self.identifiability,
            "history": self.history,
            "metrics": self.metrics,
            "skipped": [{"item": str(a), "reason": str(b)} for a, b in self.skipped],
            "timings_s": {k: float(v) for k, v in self.timings.items()},
            "options": self.options,
            "verdict": self.verdict,
            "error_model": None if self.error_model is None else self.error_model.name,
        }


#: the keys of calibration.yaml (:meth:`ResultFile.to_mapping`); any other is an error
RESULT_KEYS = ("format", "method", "setup", "converged", "status", "message", "transforms", "marker_map", "camera",
               "parameters", "correlation", "identifiability", "history", "metrics", "skipped", "timings_s",
               "options", "verdict", "error_model")
#: largest parameter count a result file may declare (a POE robot has 6 per joint plus poses and intrinsics)
MAX_PARAMETERS = 100_000


def write_result_folder(folder: str | Path, content: ResultFile, report_md: str, force: bool = False) -> Path:
    """Write the result folder atomically (temp folder + rename): the robot files, calibration.yaml, residuals.csv
    and ``report_md`` as report.md; refuses to replace an existing folder without ``force``."""
    folder = Path(folder)
    if folder.exists() and not force:
        raise ResultError(f"{folder} exists; pass force=True (CLI: --force) to replace it")
    with writing_folder(folder, replace=force) as tmp:
        write_files(tmp, result_folder_files(content, report_md))
    return folder


def result_folder_files(content: ResultFile, report_md: str) -> dict[str, str]:
    """The files of a result folder (name -> text), as :func:`write_result_folder` writes them."""
    files = {}
    if content.robot is not None:
        files["robot.yaml"] = robot_text(content.robot)
    if content.robot_nominal is not None:
        files["robot_nominal.yaml"] = robot_text(content.robot_nominal)
    files["calibration.yaml"] = dump_yaml(content.to_mapping())
    if content.residuals is not None:
        files["residuals.csv"] = content.residuals.to_csv()
    files["report.md"] = report_md
    return files


def write_files(folder: Path, files: dict[str, str]) -> None:
    """Write ``files`` (name -> text, UTF-8) into the existing ``folder``; an ``OSError`` (disk full, ...) is one
    :class:`~fgcal.errors.OutputError` line naming the file."""
    for name, text in files.items():
        try:
            (folder / name).write_text(text, encoding="utf-8")
        except OSError as exc:
            raise output_error(folder / name, exc) from None


def read_result_folder(folder: str | Path) -> ResultFile:
    """Read a result folder written by :func:`write_result_folder` (every key checked; :class:`ResultError`)."""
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
    return ResultFile(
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
        history=_history(data.get("history"), f"{w} history"),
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


def _identifiability(value: Any, where: str) -> dict | None:
    """``n_parameters``, ``rank``, ``singular_values``, ``condition_number`` and ``rcond``, checked (the other keys
    written, ``full_rank`` and ``unidentifiable_directions``, follow from them and the Jacobian)."""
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
    return {"n_parameters": n, "rank": rank, "singular_values": sv, "condition_number": cond, "rcond": rcond}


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


def _history(value: Any, where: str) -> list[dict]:
    """One checked mapping per iteration: ``iteration``, ``cost``, ``cost_name`` and ``cost_unit`` when written
    (files written before them have neither), then the solver's info."""
    out = []
    for k, h in enumerate(validate.sequence(value or [], where, ResultError)):
        hw = f"{where}[{k}]"
        h = dict(validate.mapping(h, hw, ResultError))
        if "iteration" not in h or "cost" not in h:
            raise ResultError(f"{hw}: expected a mapping with iteration and cost, got {validate.show(h)}")
        it = validate.integer(h.pop("iteration"), f"{hw}.iteration", ResultError, low=0, high=validate.MAX_COUNT)
        cost = _maybe_number(h.pop("cost"), f"{hw}.cost")
        named = {"iteration": it, "cost": cost}
        if "cost_name" in h:
            named["cost_name"] = validate.choice(h.pop("cost_name"), tuple(COSTS), f"{hw}.cost_name", ResultError)
        if "cost_unit" in h:
            named["cost_unit"] = validate.text(h.pop("cost_unit"), f"{hw}.cost_unit", ResultError, max_len=64,
                                               allow_empty=True)
        out.append({**named, **h})
    return out


def _skipped(value: Any, where: str) -> list[tuple[str, str]]:
    out = []
    for k, s in enumerate(validate.sequence(value or [], where, ResultError)):
        sw = f"{where}[{k}]"
        validate.mapping(s, sw, ResultError, known=("item", "reason"))
        out.append((_text(s.get("item", ""), f"{sw}.item", True), _text(s.get("reason", ""), f"{sw}.reason", True)))
    return out


def _verdict(value: Any, where: str) -> dict | None:
    """The checked ``verdict:`` mapping (status, reasons, advice, predicted errors, bootstrap, checks)."""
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
    return {**d, "status": status, **lists, **nums, "bootstrap": boot, "checks": checks}


def _residual_unit(header: list[str], path: Path) -> str:
    """The unit of a residuals.csv from its value column names (also the older ``du_<unit>`` form)."""
    for unit, names in RESIDUAL_COLUMNS.items():
        if list(header) in (list(names), [f"du_{unit}", f"dv_{unit}"]):
            return unit
    raise ResultError(f"{path}: expected the value columns of one of {list(RESIDUAL_COLUMNS.values())}, "
                      f"got {header}")


