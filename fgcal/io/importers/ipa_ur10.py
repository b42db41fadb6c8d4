"""Importer for the IPA UR10 + Leica laser-tracker series (``christianlandgraf/ipa-robot-accuracy``).

A series folder holds one ``measurements_*.csv`` (``;`` separated, ``,`` decimal mark, header row) with the
UR10 joint readings ``shoulder_pan_joint … wrist_3_joint`` [rad] and the tracker's 6-DoF pose of the T-Mac
probe ``measurement_x, _y, _z`` [mm] and ``measurement_rx, _ry, _rz`` [deg, intrinsic X-Y-Z Euler angles:
``R = Rx(rx) · Ry(ry) · Rz(rz)``], plus ``Trafo_TM_F_init.txt``, a 4x4 [mm] initial guess of the probe
mounting in a mixed convention, checked against the data (all three series): its rotation is that of
``T_tool_probe`` (−90° about z; the fitted probe rotation is within 0.3° of it, of its transpose 180° off), its
translation that of the inverse, ``T_probe_tool`` (−109 mm along z). The initial ``T_tool_probe`` is therefore
``[R_file | −R_fileᵀ t_file]``: the probe 109 mm out along the flange z axis (the data put it ~93 mm out).

:func:`load_ipa_series` parses a series into SI arrays; :func:`import_ipa_series` writes it as a
measurement-only dataset folder (``measurement: {type: pose, frame: tracker}``, columns ``meas_x … meas_qz``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgcal import validate
from fgcal.errors import DatasetError
from fgcal.io.atomic import check_output_folder, writing_folder
from fgcal.io.dataset import Samples, write_dataset_files
from fgcal.io.importers.common import dataset_robot, pose_ids
from fgcal.io.yamlio import pose_to_yaml
from fgcal.kinematics.lie import check_transform

JOINT_COLUMNS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
                 "wrist_3_joint")
POSE_COLUMNS = ("measurement_x", "measurement_y", "measurement_z", "measurement_rx", "measurement_ry",
                "measurement_rz")
STD_COLUMNS = tuple(c.replace("measurement_", "measurement_std_") for c in POSE_COLUMNS)
#: the robot file used when none is given: fgcal's bundled UR10 (written inline into the dataset)
DEFAULT_ROBOT = ("robots", "ur10.yaml")
#: tracker noise from PROVENANCE.md: ~0.01 mm and ~0.003 deg
TRACKER_SIGMA_XYZ_M = 1e-5
TRACKER_SIGMA_ROT_RAD = float(np.radians(0.003))
#: largest magnitude of any number in the series files ([mm], [deg], [rad])
MAX_ABS_VALUE = 1e7
#: joint readings closer than this [rad] in every joint count as the same configuration (one pose_id)
REPEAT_TOLERANCE_RAD = 1e-4


@dataclass(frozen=True)
class IpaSeries:
    """One series in SI units (m rows, file order).

    Attributes:
        name: series folder name (e.g. ``"Series_B"``); source: the measurements CSV.
        Q: (m, 6) joint readings [rad]; T_tracker_probe: (m, 4, 4) measured probe poses [m].
        std_xyz_m, std_rot_rad: (m, 3) tracker standard deviations, or None when the file has none.
        temperature_c: (m,) [°C]; pose_id: (m,) repeated configurations share one; line: (m,) CSV line numbers.
        T_tool_probe_init: (4, 4) initial probe mounting from ``Trafo_TM_F_init.txt`` [m].
    """

    name: str
    source: Path
    Q: np.ndarray
    T_tracker_probe: np.ndarray
    std_xyz_m: np.ndarray | None
    std_rot_rad: np.ndarray | None
    temperature_c: np.ndarray
    pose_id: np.ndarray
    line: np.ndarray
    T_tool_probe_init: np.ndarray

    def __len__(self) -> int:
        return len(self.Q)

    def select(self, idx: np.ndarray) -> IpaSeries:
        """The rows ``idx`` (index or bool array)."""
        def pick(a):
            return None if a is None else a[idx]
        return IpaSeries(self.name, self.source, self.Q[idx], self.T_tracker_probe[idx], pick(self.std_xyz_m),
                         pick(self.std_rot_rad), self.temperature_c[idx], self.pose_id[idx], self.line[idx],
                         self.T_tool_probe_init)


def euler_xyz_intrinsic(angles_rad: np.ndarray) -> np.ndarray:
    """(m, 3) intrinsic X-Y-Z Euler angles [rad] -> (m, 3, 3) rotations ``Rx(a) · Ry(b) · Rz(c)``."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("XYZ", np.asarray(angles_rad, dtype=float).reshape(-1, 3)).as_matrix()


def _number(cell: str, path: Path, lineno: int, column: str) -> float:
    text = cell.strip().replace(",", ".")
    try:
        value = float(text) if len(text) <= 64 else float("nan")
    except ValueError:
        raise DatasetError(f"{path} line {lineno}, column {column!r}: expected a number "
                           f"(',' or '.' decimal mark), got {cell.strip()!r}") from None
    if not np.isfinite(value) or abs(value) > MAX_ABS_VALUE:
        raise DatasetError(f"{path} line {lineno}, column {column!r}: value must be finite and within "
                           f"±{MAX_ABS_VALUE:g}, got {cell.strip()!r}")
    return value


def _read_table(path: Path, required: tuple[str, ...], optional: tuple[str, ...]) -> tuple[dict, np.ndarray]:
    """Columns (by name) of a ``;``-separated file as float arrays, and the line numbers of the data rows."""
    text = validate.read_text(path, DatasetError)
    if "\x00" in text:
        raise DatasetError(f"{path}: contains a NUL byte (not a text file?)")
    rows = [(k + 1, line) for k, line in enumerate(text.split("\n")) if line.strip()]
    if not rows:
        raise DatasetError(f"{path}: empty file; expected a ';'-separated header row and data rows")
    header = [c.strip() for c in rows[0][1].split(";")]
    missing = [c for c in required if c not in header]
    if missing:
        raise DatasetError(f"{path} line {rows[0][0]}: header lacks column(s) {missing} "
                           f"(is it ';'-separated?); found {header[:8]}{' ...' if len(header) > 8 else ''}")
    if len(rows) < 2:
        raise DatasetError(f"{path}: no data rows after the header")
    wanted = [c for c in (*required, *optional) if c in header]
    idx = [header.index(c) for c in wanted]
    lines = np.array([lineno for lineno, _ in rows[1:]], dtype=int)
    cells = [line.split(";") for _, line in rows[1:]]
    for lineno, c in zip(lines.tolist(), cells, strict=True):
        if len(c) != len(header):
            raise DatasetError(f"{path} line {lineno}: expected {len(header)} ';'-separated fields like the "
                               f"header, got {len(c)}")
    out = _columns(cells, idx)
    if out is None:                      # a bad cell: the first one (row by row) names its line and column
        for lineno, c in zip(lines.tolist(), cells, strict=True):
            for name, k in zip(wanted, idx, strict=True):
                _number(c[k], path, lineno, name)
    return {c: out[:, j] for j, c in enumerate(wanted)}, lines


def _columns(cells: list[list[str]], idx: list[int]) -> np.ndarray | None:
    """The columns ``idx`` as floats, column by column (None if a cell is not what :func:`_number` accepts)."""
    out = np.empty((len(cells), len(idx)))
    for j, k in enumerate(idx):
        texts = [c[k].strip().replace(",", ".") for c in cells]
        if max(map(len, texts), default=0) > 64:
            return None
        try:
            out[:, j] = np.array(texts, dtype=float)
        except ValueError:
            return None
    if not np.isfinite(out).all() or np.abs(out).max(initial=0.0) > MAX_ABS_VALUE:
        return None
    return out


def read_trafo_mm(path: Path) -> np.ndarray:
    """A 4x4 whitespace-separated transform file [mm] -> (4, 4) [m] (rotation checked)."""
    text = validate.read_text(Path(path), DatasetError, what="file (4x4 probe transform [mm])")
    rows = [ln.split() for ln in text.splitlines() if ln.strip()]
    if len(rows) != 4 or any(len(r) != 4 for r in rows):
        raise DatasetError(f"{path}: expected 4 rows of 4 numbers, got {[len(r) for r in rows]}")
    T = np.array([[_number(c, Path(path), i + 1, f"col {j + 1}") for j, c in enumerate(r)]
                  for i, r in enumerate(rows)])
    check_transform(T, str(path), DatasetError, tol=1e-5)   # loose: 8-digit rotations, re-orthonormalised below
    U, _, Vt = np.linalg.svd(T[:3, :3])
    T[:3, :3] = U @ Vt           # re-orthonormalise the 8-digit rotation
    T[:3, 3] *= 1e-3
    return T


def probe_init_from_trafo(T_file: np.ndarray) -> np.ndarray:
    """Initial ``T_tool_probe`` [m] from ``Trafo_TM_F_init.txt`` (in m): rotation as is, translation inverted."""
    T = np.array(T_file, dtype=float)
    T[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return T


def find_measurement_file(series_dir: str | Path) -> Path:
    """The single ``measurements_*.csv`` of a series folder."""
    d = Path(series_dir)
    if not d.is_dir():
        raise DatasetError(f"{d}: series folder not found")
    files = sorted(d.glob("measurements*.csv"))
    if len(files) != 1:
        raise DatasetError(f"{d}: expected exactly one measurements*.csv, found {[f.name for f in files]}")
    return files[0]


def load_ipa_series(series_dir: str | Path, max_rows: int | None = None, seed: int = 0) -> IpaSeries:
    """Parse a series folder into SI arrays (see :class:`IpaSeries`).

    Args:
        series_dir: e.g. ``.../ipa-ur10-lasertracker/Series_B``.
        max_rows: keep a random subset of this many rows (sorted, reproducible with ``seed``); None keeps all.
    """
    d = Path(series_dir)
    path = find_measurement_file(d)
    cols, lines = _read_table(path, JOINT_COLUMNS + POSE_COLUMNS, STD_COLUMNS + ("measurement_temperature",))
    Q = np.stack([cols[c] for c in JOINT_COLUMNS], axis=1)
    xyz = np.stack([cols[c] for c in POSE_COLUMNS[:3]], axis=1) * 1e-3
    rot = np.radians(np.stack([cols[c] for c in POSE_COLUMNS[3:]], axis=1))
    T = np.tile(np.eye(4), (len(Q), 1, 1))
    T[:, :3, :3] = euler_xyz_intrinsic(rot)
    T[:, :3, 3] = xyz
    has_std = all(c in cols for c in STD_COLUMNS)
    std_xyz = np.stack([cols[c] for c in STD_COLUMNS[:3]], axis=1) * 1e-3 if has_std else None
    std_rot = np.radians(np.stack([cols[c] for c in STD_COLUMNS[3:]], axis=1)) if has_std else None
    temp = cols.get("measurement_temperature", np.full(len(Q), np.nan))
    pose_id = pose_ids(Q, REPEAT_TOLERANCE_RAD)
    X_t0 = probe_init_from_trafo(read_trafo_mm(d / "Trafo_TM_F_init.txt"))
    series = IpaSeries(d.name, path, Q, T, std_xyz, std_rot, temp, pose_id, lines, X_t0)
    if max_rows is not None and max_rows < len(series):
        if max_rows < 1:
            raise DatasetError(f"max_rows must be >= 1, got {max_rows}")
        idx = np.sort(np.random.default_rng(seed).choice(len(series), max_rows, replace=False))
        series = series.select(idx)
    return series


def import_ipa_series(series_dir: str | Path, out_dir: str | Path, force: bool = False,
                      robot_path: str | Path | None = None, max_rows: int | None = None,
                      seed: int = 0) -> Path:
    """Write a series as a measurement-only dataset folder (dataset.yaml + samples.csv, SI units, atomic).

    ``robot:`` in dataset.yaml is ``robot_path`` relative to ``out_dir``; without ``robot_path``, fgcal's
    bundled UR10 file written inline (the dataset then needs nothing outside its folder, as ``fgcal simulate``'s
    datasets, and does not point into an installed package). Refuses an existing ``out_dir``
    without ``force``, and anything but an fgcal dataset folder even with it (checked before reading the
    series). Returns ``out_dir``.
    """
    out = check_output_folder(out_dir, force, "dataset", DatasetError)
    _, robot_ref = dataset_robot(robot_path, DEFAULT_ROBOT, out)
    s = load_ipa_series(series_dir, max_rows=max_rows, seed=seed)
    m = len(s)
    samples = Samples(image=np.array([""] * m), pose_id=s.pose_id, split=np.array([""] * m), joints=s.Q,
                      measured=s.T_tracker_probe, line=s.line)
    meta = {
        "name": f"ipa-ur10-{s.name.lower().replace('_', '-')}",
        "source": f"christianlandgraf/ipa-robot-accuracy (MIT), {s.name}/{s.source.name}; "
                  "converted by fgcal.io.importers.ipa_ur10 (mm -> m, intrinsic XYZ deg -> quaternion wxyz)",
        "robot": robot_ref,
        "measurement": {"type": "pose", "frame": "tracker", "sigma_xyz": TRACKER_SIGMA_XYZ_M,
                        "sigma_rot": TRACKER_SIGMA_ROT_RAD},
        "initial": {"T_tool_probe": pose_to_yaml(s.T_tool_probe_init, exact=True)},
        "noise": {"joint_sigma": 1e-5},
    }
    if np.isfinite(s.temperature_c).any():
        meta["temperature_c"] = float(np.nanmean(s.temperature_c))
    with writing_folder(out, DatasetError, replace=force) as tmp:   # a sibling of out: the relative robot path holds
        write_dataset_files(tmp, meta, samples)
    return out
