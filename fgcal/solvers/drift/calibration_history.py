"""The calibration history as a library (``fgcal.history``): open, add, query, and check against it.

::

    import fgcal
    db = fgcal.history.open()                                   # $FGCAL_HISTORY or the XDG data dir
    entry = fgcal.history.add("out/graph", robot="cell-3/ur10-a", db=db)
    fgcal.history.query("cell-3/ur10-a", db=db)                 # CalibrationEntry list, oldest first
    res = fgcal.check("cell-3/ur10-a", "check-set/", db=db)     # CheckResult (recorded; a hand-eye refit too)

Storage is :mod:`fgcal.io.history_db`; the check is :mod:`fgcal.solvers.drift.drift`. Each calibration entry holds a
JSON
record (:func:`record_of`: what a person asks about later) and the result folder's files, so that checks and
reports work after the folder is gone.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from fgcal.errors import InputError
from fgcal.factors.projection import INTRINSICS_NAMES
from fgcal.io.history_db import (
    CalibrationEntry,
    CheckEntry,
    HistoryDB,
    HistoryError,
    dataset_fingerprint,
    default_path,
    parameter_series,
    parse_robot_id,
)
from fgcal.kinematics.lie import log_so3
from fgcal.records.noise_estimate import UNITS
from fgcal.records.result import CalibrationResult, load_result, plain

#: the files of a result folder a history entry keeps (residuals.csv is left out: large, and not needed)
RESULT_FILES = ("calibration.yaml", "robot.yaml", "robot_nominal.yaml", "report.md")
RECORD_FORMAT = "fgcal-history-record/1"
_POSE = ("rx_rad", "ry_rad", "rz_rad", "x_m", "y_m", "z_m")
_HELDOUT_KEYS = ("position_mean_mm", "position_rms_mm", "position_max_mm", "orientation_mean_deg", "n")


def open(path: str | Path | None = None, create: bool = True) -> HistoryDB:  # noqa: A001 - the face's name
    """The history file ``path`` (default :func:`fgcal.io.history_db.default_path`)."""
    return HistoryDB(default_path() if path is None else path, create=create)


@contextmanager
def _using(db: HistoryDB | str | Path | None, create: bool) -> Iterator[HistoryDB]:
    if isinstance(db, HistoryDB):
        yield db
        return
    with open(db, create) as opened:
        yield opened


def _pose_record(result: CalibrationResult, name: str) -> dict:
    T = result.transforms[name]
    names = result.parameter_names
    sig = [float(result.parameter_sigmas[names.index(f"{name}.{c}")]) if f"{name}.{c}" in names else float("nan")
           for c in _POSE]
    return {"xyz_m": T[:3, 3], "rotvec_rad": log_so3(T[:3, :3]), "sigma": sig, "matrix": T}


def record_of(result: CalibrationResult) -> dict:
    """The JSON record of a calibration: method, setup, error model, verdict, parameters with 1σ, hand-eye (or tracker
    frames) with 1σ, intrinsics with 1σ, held-out figures, estimated noise, predicted error."""
    v = result.get_verdict()
    names = list(result.parameter_names)
    intr = None
    if result.camera is not None:
        intr = {**result.camera.to_dict(), "sigma": {n: float(result.sigma(n)) for n in INTRINSICS_NAMES if n in names}}
    ev = result.camera_evaluation
    heldout: dict[str, Any] = {k: v for k, v in (("validation_reprojection_rms_px", ev.reprojection_rms_px),
                                                 ("reprojection_rms_px", result.reprojection_rms_px))
                               if v is not None}
    for key, scores in (("validation_vs_truth", ev.vs_truth), ("validation", result.validation)):
        summary = {} if scores is None else scores.to_dict()
        if "position_mean_mm" in summary:
            heldout[key] = {k: summary[k] for k in _HELDOUT_KEYS if k in summary}
    ne = result.noise_estimation
    return plain({
        "format": RECORD_FORMAT, "method": result.method, "setup": result.setup_name,
        "error_model": error_model_of(result), "verdict": v.status, "verdict_reasons": list(v.reasons),
        "converged": bool(result.converged), "solver_status": result.status, "message": result.message,
        "parameters": [{"name": n, "value": float(x), "sigma": float(s)} for n, x, s in
                       zip(names, result.parameter_values, result.parameter_sigmas, strict=True)],
        "transforms": {k: _pose_record(result, k) for k in result.transforms},
        "intrinsics": intr, "heldout": heldout,
        "noise": {} if ne is None else {g: {"estimated": v, "unit": UNITS.get(g, "")}
                                        for g, v in ne.estimated.items()},
        "predicted_position_error_mm": v.predicted_position_error_mm,
        "hand_eye_refit": result.metrics.get("hand_eye_refit"),
        "dataset": (result.options or {}).get("dataset")}, nan_as_none=True)


def error_model_of(result: CalibrationResult) -> str:
    """The name of a result's kinematic error model (:attr:`CalibrationResult.error_model`; the staged method: free
    POE, ``poe``), ``unknown`` without one (a hand-eye-only result)."""
    return result.error_model.name if result.error_model is not None else "unknown"


def _iso(t: datetime) -> str:
    return t.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def parse_date(text: str) -> str:
    """An ISO 8601 date or date-time (``2026-12-24``, ``2026-12-24T10:00``, ``...Z``) as UTC ``YYYY-MM-DDTHH:MM:SSZ``
    (a time without zone is taken as UTC)."""
    try:
        t = datetime.fromisoformat(str(text).strip().replace("Z", "+00:00"))
    except ValueError:
        raise InputError(f"date {text!r}: expected ISO 8601, e.g. 2026-12-24 or 2026-12-24T10:30:00Z") from None
    return _iso(t if t.tzinfo else t.replace(tzinfo=UTC))


def _folder_files(folder: Path) -> dict[str, bytes]:
    return {n: (folder / n).read_bytes() for n in RESULT_FILES if (folder / n).is_file()}


def _fingerprint(dataset: str | Path | None) -> tuple[str | None, str | None]:
    if not dataset:
        return None, None
    p = Path(dataset)
    if not p.is_dir():
        return str(dataset), None
    return str(p.resolve()), dataset_fingerprint(p)


def joint_range(dataset: str | Path | None) -> list[list[float]] | None:
    """[[low, high] per joint] [rad / m] of a dataset's joint readings (its region of joint space: check poses
    planned inside it are not an extrapolation of the calibration), or None (no dataset, no joints)."""
    if not dataset or not Path(dataset).is_dir():
        return None
    from fgcal.errors import FgcalError
    from fgcal.io.dataset import load_dataset

    try:
        Q = load_dataset(dataset).samples.joints
    except FgcalError:
        return None
    return None if Q is None or not len(Q) else np.column_stack([Q.min(axis=0), Q.max(axis=0)]).tolist()


def entry_of(result: CalibrationResult, source: str, date_utc: str, dataset: str | Path | None) -> dict:
    """The calibration entry :meth:`HistoryDB.add_calibration` stores for a result (its record with the dataset's
    joint range, ``calibration_joint_range_rad``)."""
    ds = dataset if dataset is not None else (result.options or {}).get("dataset")
    path, fp = _fingerprint(ds)
    record = {**record_of(result), "calibration_joint_range_rad": joint_range(path)}
    return {"date_utc": date_utc, "source": source, "dataset": path, "dataset_fingerprint": fp,
            "method": result.method, "setup": result.setup_name, "error_model": error_model_of(result),
            "status": result.get_verdict().status, "record": record}


def add(result: CalibrationResult | str | Path, robot: str, db: HistoryDB | str | Path | None = None, *,
        dataset: str | Path | None = None, date: str | None = None) -> CalibrationEntry:
    """Add a calibration to a robot's history: a result folder (its ``calibration.yaml`` time is the date unless
    ``date`` is given) or a :class:`CalibrationResult` (dated now). ``dataset``: the calibration dataset whose files
    are fingerprinted (default: the folder the result names in its options, if it still exists)."""
    parse_robot_id(robot)
    if isinstance(result, CalibrationResult):
        with tempfile.TemporaryDirectory(prefix="fgcal-history-") as tmp:
            folder = result.save(Path(tmp) / "result")
            files = _folder_files(folder)
        res, source, when = result, "(in memory)", datetime.now(UTC)
    else:
        folder = Path(result)
        res = load_result(folder)
        files = _folder_files(folder)
        source = str(folder.resolve())
        when = datetime.fromtimestamp((folder / "calibration.yaml").stat().st_mtime, UTC)
    entry = entry_of(res, source, parse_date(date) if date else _iso(when), dataset)
    with _using(db, create=True) as h:
        return h.calibration(h.add_calibration(robot, entry, files))


def query(robot: str | None = None, db: HistoryDB | str | Path | None = None) -> list[CalibrationEntry]:
    """Calibration entries of a robot (or of all), oldest first."""
    with _using(db, create=False) as h:
        return h.calibrations(robot)


def checks(robot: str | None = None, db: HistoryDB | str | Path | None = None) -> list[CheckEntry]:
    """Check entries of a robot (or of all), oldest first."""
    with _using(db, create=False) as h:
        return h.checks(robot)


def load(entry: CalibrationEntry, db: HistoryDB | str | Path | None = None) -> CalibrationResult:
    """The :class:`CalibrationResult` of a history entry, from its stored result files."""
    with _using(db, create=False) as h:
        files = h.files(entry.id)
    if "calibration.yaml" not in files:
        raise HistoryError(f"entry {entry.id} of {entry.robot} has no stored result files (added by an older fgcal): "
                           "add its result folder again")
    with tempfile.TemporaryDirectory(prefix="fgcal-history-") as tmp:
        for name, data in files.items():
            (Path(tmp) / name).write_bytes(data)
        return load_result(tmp)


def calibration_for(robot: str, db: HistoryDB | str | Path | None = None, entry: int | None = None
                    ) -> tuple[CalibrationEntry, CalibrationResult]:
    """The calibration in force of a robot (or entry ``entry``) and its result."""
    with _using(db, create=False) as h:
        if entry is not None:
            e = h.calibration(entry)
            if e.robot != "/".join(parse_robot_id(robot)):
                raise HistoryError(f"entry {entry} belongs to {e.robot}, not to {robot}")
        else:
            e = h.in_force(robot)
            if e is None:
                raise HistoryError(f"{h.path}: robot {robot} has no calibration with verdict 'calibrated' in its "
                                   "history")
        return e, load(e, h)


def _resolve(calibration: str | Path | CalibrationResult, db: Any, entry: int | None
             ) -> tuple[CalibrationResult, CalibrationEntry | None, str | None]:
    """(result, its history entry or None, robot id or None) of what :func:`check` was given."""
    if isinstance(calibration, CalibrationResult):
        return calibration, None, None
    p = Path(str(calibration))
    if p.is_dir() and (p / "calibration.yaml").is_file():
        return load_result(p), None, None
    e, res = calibration_for(str(calibration), db, entry)
    return res, e, e.robot


def check(calibration: str | Path | CalibrationResult, dataset: Any, *, db: HistoryDB | str | Path | None = None,
          entry: int | None = None, options: Any = None, record: bool = True, date: str | None = None,
          workers: int = 1, refine: str = "auto", progress: Any = None):  # noqa: ANN201 - drift.CheckResult
    """Check a dataset against a calibration (``fgcal.check``).

    Args:
        calibration: a robot id of the history (its calibration in force, or ``entry``), a result folder or a
            :class:`CalibrationResult`.
        dataset: a dataset folder or a loaded :class:`~fgcal.io.dataset.Dataset` (5-10 poses).
        options: :class:`fgcal.solvers.drift.drift.CheckOptions`. record: with a robot id, store the check (and a
        hand-eye
            refit that answers it) in the history. date: the check's date (ISO 8601; default now).
    """
    from fgcal.io.dataset import Dataset, load_dataset
    from fgcal.solvers.drift.drift import check_dataset

    result, e, robot = _resolve(calibration, db, entry)
    ds = dataset if isinstance(dataset, Dataset) else load_dataset(dataset)
    out = check_dataset(result, ds, options, workers=workers, refine=refine, progress=progress)
    if record and robot is not None:
        out.check_id, out.refit_id = record_check(robot, e, out, ds.root, db, date)
    return out


def record_check(robot: str, checked: CalibrationEntry, out: Any, dataset: Path, db: Any = None,
                 date: str | None = None) -> tuple[int, int | None]:
    """Store a check (and its hand-eye refit as a new entry) in one transaction: (check id, refit id or None)."""
    path, fp = _fingerprint(dataset)
    when = parse_date(date) if date else _iso(datetime.now(UTC))
    check = {"date_utc": when, "dataset": path, "dataset_fingerprint": fp, "verdict": out.verdict,
             "hypothesis": out.best, "summary": out.to_dict()}
    refit = None
    if out.refit is not None:
        with tempfile.TemporaryDirectory(prefix="fgcal-history-") as tmp:
            files = _folder_files(out.refit.save(Path(tmp) / "refit"))
        refit = ({**entry_of(out.refit, f"hand-eye refit of entry {checked.id} by a check", when, ""),
                  "dataset": checked.dataset, "dataset_fingerprint": checked.dataset_fingerprint}, files)
    with _using(db, create=False) as h:
        return h.add_check(robot, checked.id, check, refit)


__all__ = ["RESULT_FILES", "add", "calibration_for", "check", "checks", "entry_of", "error_model_of", "joint_range",
           "load", "open",
           "parameter_series", "parse_date", "query", "record_check", "record_of"]
