"""The whole result as one JSON file, for scripts in other languages.

Layout: ``{"format": "fgcal-export/1", "robot": <robot mapping (POE, home as an exact matrix) or null>,
"calibration": <the calibration.yaml mapping: transforms, camera, parameters with sigmas, metrics, ...>}``.
Numbers are written with Python's shortest round-trip repr, so the POE model reads back bit-exactly; NaN / inf
are not JSON, so the caller passes them as null (``records.result.plain(..., nan_as_none=True)``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fgcal.io.atomic import atomic_write_text
from fgcal.io.export.common import ExportError, ExportReport, fk_residual, workspace_sample
from fgcal.io.robot_file import robot_from_mapping, robot_to_mapping
from fgcal.io.yamlio import pose_from_yaml
from fgcal.kinematics.robot import Robot

FORMAT = "fgcal-export/1"


def write_result_json(robot: Robot | None, calibration: dict, path: str | Path,
                      sample: np.ndarray | None = None) -> ExportReport:
    """Write ``robot`` and the ``calibration`` mapping (plain Python, no NaN) as JSON; checks the round trip over
    ``sample`` (m, n) joint configurations [rad] (default: 200 of the workspace)."""
    data = {"format": FORMAT, "robot": None if robot is None else robot_to_mapping(robot), "calibration": calibration}
    try:
        text = json.dumps(data, indent=1, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ExportError(f"{path}: the result is not plain JSON ({exc}); pass NaN as None and numpy as Python "
                          "numbers") from None
    residual = None
    if robot is not None:
        Q = workspace_sample(robot, 200) if sample is None else np.asarray(sample, float)
        residual = fk_residual(robot.fk(Q), _robot(json.loads(text), str(path)).fk(Q))
    atomic_write_text(path, text + "\n")
    return ExportReport(path=Path(path), format="json", exact=residual is None or residual.exact, residual=residual)


def _robot(data: dict, where: str) -> Robot | None:
    if data.get("robot") is None:
        return None
    return robot_from_mapping(data["robot"], f"{where}: robot", Path(where).parent)


def read_result_json(path: str | Path) -> tuple[Robot | None, dict[str, np.ndarray], dict]:
    """Read a file of :func:`write_result_json` -> (robot or None, transforms by name (4, 4), calibration)."""
    where = str(path)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ExportError(f"{where}: file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ExportError(f"{where}: not a readable JSON file ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ExportError(f"{where}: not an fgcal export (expected \"format\": {FORMAT!r})")
    cal = data.get("calibration")
    if not isinstance(cal, dict):
        raise ExportError(f"{where}: calibration: missing (a mapping)")
    tf = cal.get("transforms") or {}
    if not isinstance(tf, dict):
        raise ExportError(f"{where}: calibration.transforms: expected a mapping name -> pose")
    transforms = {k: pose_from_yaml(v, f"{where}: calibration.transforms.{k}", ExportError) for k, v in tf.items()}
    return _robot(data, where), transforms, cal
