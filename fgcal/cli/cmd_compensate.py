"""``fgcal compensate``: corrected joint commands (and predicted real poses) from a calibration."""

from __future__ import annotations

import argparse
import csv
import io
import math
from pathlib import Path

import numpy as np

from fgcal.cli.guards import add_allow_argument
from fgcal.cli.outputs import add_follow_symlinks, output_path, summary_stream
from fgcal.io.atomic import STDIO

HELP = ("Corrected joint commands from a result folder: for desired tool poses (--poses) or the nominal joint "
        "commands a controller would send (--joints), the commands that make the CALIBRATED model reach the "
        "pose (damped least-squares IK started from the nominal solution, joint limits respected), with a "
        "per-row status (ok / unreachable / near_singularity / limit) and residual; rows that are not solved "
        "get empty joint cells, never a wrong command. --joints also writes the predicted real pose of the "
        "nominal commands (pred_x ... pred_qz).")

POSE_COLUMNS = ("x", "y", "z", "qw", "qx", "qy", "qz")
#: most data rows one call reads (IK runs ~1000-3000 rows/s on one core: 100,000 rows are about a minute)
MAX_ROWS = 100_000
#: largest |joint value| a command may hold [rad or m] (16 turns; beyond it fk overflows into NaN long before)
MAX_JOINT_VALUE = 100.0
#: largest |x|, |y|, |z| of a desired tool position [m]
MAX_POSITION_M = 1000.0
#: documented bounds of the numeric options: dest -> (low, high, integer) [unit of the option]
BOUNDS = {"position_tol_mm": (1e-12, 1e3, False), "rotation_tol_deg": (1e-12, 180.0, False),
          "singular_threshold_mm": (0.0, 1e6, False)}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("result", metavar="RESULT_DIR", help="result folder (robot.yaml = the calibrated robot)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--poses", metavar="CSV",
                     help="desired T_base_tool per row: columns x y z [m] qw qx qy qz; optional seed joints "
                          "q1..qn [rad] (the branch to stay on; else --seed); '-' = standard input")
    src.add_argument("--joints", metavar="CSV", help="nominal joint commands per row: columns q1..qn [rad or m]; "
                                                     "'-' = standard input")
    p.add_argument("--nominal", metavar="ROBOT_FILE",
                   help="the controller's nominal robot file (default: RESULT_DIR/robot_nominal.yaml)")
    p.add_argument("--seed", metavar="Q", help="--poses without q columns: one start configuration for every "
                                               "row, comma-separated [rad], e.g. 0,-1.57,1.57,0,1.57,0")
    p.add_argument("--out", required=True, help="output CSV ('-' = standard output; the summary then goes to stderr)")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    add_allow_argument(p)
    add_follow_symlinks(p)
    p.add_argument("--position-tol-mm", type=float, default=1e-6, help="IK position tolerance [mm] (at most 1000)")
    p.add_argument("--rotation-tol-deg", type=float, default=1e-7, help="IK rotation tolerance [deg] (at most 180)")
    p.add_argument("--singular-threshold-mm", type=float, default=1.0,
                   help="flag rows whose smallest Jacobian singular value is below this [mm/rad] (0 .. 1e6)")
    p.add_argument("--no-limits", action="store_true", help="ignore the joint limits of the robot file")
    p.set_defaults(run=run)


def read_table(path: str, max_rows: int | None = None) -> tuple[list[str], list[list[str]]]:
    """A CSV file (``-``: standard input) -> (header, data rows as text); other columns (image names, split, ...)
    may be anything. At most ``max_rows`` (default :data:`MAX_ROWS`) data rows and
    :data:`fgcal.validate.MAX_TEXT_BYTES` bytes; fields of at most :data:`fgcal.validate.MAX_CSV_FIELD`
    characters (errors name the file and line)."""
    import sys
    import tempfile

    from fgcal import validate
    from fgcal.errors import InputError

    if path == STDIO:
        data = sys.stdin.buffer.read(validate.MAX_TEXT_BYTES + 1) if hasattr(sys.stdin, "buffer") else \
            sys.stdin.read(validate.MAX_TEXT_BYTES + 1).encode("utf-8")
        if len(data) > validate.MAX_TEXT_BYTES:
            raise InputError(f"{path}: standard input of more than {validate.MAX_TEXT_BYTES} bytes")
        with tempfile.TemporaryDirectory(prefix="fgcal-stdin-") as tmp:   # one reader for files and stdin
            (Path(tmp) / "stdin.csv").write_bytes(data)
            found = validate.read_csv(Path(tmp) / "stdin.csv", InputError, what="CSV table")
    else:
        found = validate.read_csv(Path(path), InputError, what="CSV table")
    rows = [r for _, r in found]
    max_rows = MAX_ROWS if max_rows is None else max_rows
    if len(rows) < 2:
        raise InputError(f"{path}: expected a header row and at least one data row")
    if len(rows) - 1 > max_rows:
        raise InputError(f"{path}: {len(rows) - 1} data rows, more than the {max_rows} one call reads; split the file")
    header = [h.strip() for h in rows[0]]
    for i, r in enumerate(rows[1:]):
        if len(r) != len(header):
            raise InputError(f"{path} row {i + 1}: expected {len(header)} values (header), got {len(r)}")
    return header, rows[1:]


def columns(header: list[str], rows: list[list[str]], names: list[str], path: str, what: str,
            bound: float = MAX_JOINT_VALUE, unit: str = "rad or m") -> np.ndarray:
    """The named columns as finite floats (m, len(names)) of magnitude at most ``bound`` [``unit``]; errors name
    the file, row and column."""
    from fgcal.errors import InputError

    missing = [c for c in names if c not in header]
    if missing:
        raise InputError(f"{path}: missing column(s) {missing} ({what}); header is {header}")
    idx = [header.index(c) for c in names]
    out = np.empty((len(rows), len(names)))
    for i, r in enumerate(rows):
        for j, k in enumerate(idx):
            try:
                out[i, j] = float(r[k])
            except ValueError:
                raise InputError(f"{path} row {i + 1} column {header[k]!r}: {r[k]!r} is not a number") from None
            if not np.isfinite(out[i, j]):
                raise InputError(f"{path} row {i + 1} column {header[k]!r}: NaN or inf")
            if abs(out[i, j]) > bound:
                raise InputError(f"{path} row {i + 1} column {header[k]!r}: {r[k].strip()[:40]} is outside "
                                 f"-{bound:g} .. {bound:g} [{unit}]")
    return out


def _poses(xyzq: np.ndarray, path: str) -> np.ndarray:
    from fgcal.errors import InputError
    from fgcal.kinematics.lie import make_transform, matrix_from_quat_wxyz

    norms = np.linalg.norm(xyzq[:, 3:], axis=1)
    bad = np.flatnonzero(np.abs(norms - 1) > 1e-3)
    if len(bad):
        raise InputError(f"{path} row {bad[0] + 1}: quaternion norm {norms[bad[0]]:.6g}, expected 1 (qw qx qy qz)")
    return np.stack([make_transform(matrix_from_quat_wxyz(r[3:]), r[:3]) for r in xyzq])


def _load_models(args: argparse.Namespace):  # noqa: ANN202 - (nominal, calibrated)
    from fgcal.cli.guards import require_calibrated
    from fgcal.errors import InputError
    from fgcal.io.robot_file import load_robot
    from fgcal.solvers.result import load_result

    res = load_result(args.result)
    require_calibrated(res, args.result, args.allow_uncalibrated, "fgcal compensate")
    if res.robot is None:
        raise InputError(f"{args.result}: this result has no calibrated robot (a hand-eye-only solve)")
    nominal_path = Path(args.nominal) if args.nominal else Path(args.result) / "robot_nominal.yaml"
    if not nominal_path.is_file():
        raise InputError(f"{nominal_path}: nominal robot file not found; pass --nominal ROBOT_FILE (the model "
                         "the controller uses)")
    nominal = load_robot(nominal_path)
    return nominal, res.robot


def run(args: argparse.Namespace) -> int:
    from fgcal.cli.guards import check_bounds
    from fgcal.errors import InputError
    from fgcal.io.atomic import atomic_write_text, check_output_file
    from fgcal.kinematics.ik import compensate_joints, compensate_poses, predict_poses

    check_bounds(args, BOUNDS)
    out = check_output_file(output_path(args), args.force, InputError)
    nominal, calibrated = _load_models(args)
    n = calibrated.n_joints
    qcols = [f"q{i + 1}" for i in range(n)]
    opts = {"position_tol_m": args.position_tol_mm * 1e-3, "rotation_tol_rad": math.radians(args.rotation_tol_deg),
            "singular_threshold_m": args.singular_threshold_mm * 1e-3, "respect_limits": not args.no_limits}
    src = args.joints if args.joints is not None else args.poses
    if not src.strip():
        raise InputError(f"--{'joints' if args.joints is not None else 'poses'}: empty file name (a CSV file, or "
                         "'-' for standard input)")
    header, data = read_table(src)
    extra: dict[str, np.ndarray] = {}
    if args.joints:
        Q_nom = columns(header, data, qcols, src, f"nominal joint commands [rad or m] of {n} joints")
        res = compensate_joints(nominal, calibrated, Q_nom, **opts)
        T_pred = predict_poses(calibrated, Q_nom)
        T_des = nominal.fk(Q_nom)
        extra = _pose_columns("pred_", T_pred)
        extra["pred_error_mm"] = np.linalg.norm(T_pred[:, :3, 3] - T_des[:, :3, 3], axis=1) * 1e3
    else:
        what = "T_base_tool: x y z [m], qw qx qy qz"
        columns(header, data, list(POSE_COLUMNS), src, what, np.inf)       # every pose column present
        xyzq = np.hstack([columns(header, data, list(POSE_COLUMNS[:3]), src, what, MAX_POSITION_M, "m"),
                          columns(header, data, list(POSE_COLUMNS[3:]), src, what, 2.0, "a unit quaternion")])
        T_des = _poses(xyzq, src)
        if all(c in header for c in qcols):
            seed = columns(header, data, qcols, src, "seed joints")
        elif args.seed:
            seed = _parse_seed(args.seed, n)
        else:
            raise InputError(f"{src}: no seed joint columns {qcols[0]}..{qcols[-1]}; pass --seed q1,...,q{n} "
                             "(the configuration branch the controller uses)")
        nom, res = compensate_poses(nominal, calibrated, T_des, seed, **opts)
        extra = {f"nominal_{c}": np.where(nom.converged[:, None], nom.q, np.nan)[:, k] for k, c in enumerate(qcols)}
        extra["nominal_status"] = nom.status
    atomic_write_text(out, _table(res, qcols, extra), replace=args.force, error=InputError)
    counts = {k: v for k, v in res.counts().items() if v}
    solved = res.converged
    worst = res.position_error_m[solved].max() * 1e3 if solved.any() else float("nan")
    print(f"{len(res.q)} rows: {counts}; solved {int(solved.sum())}, worst residual {worst:.3g} mm; wrote {out}",
          file=summary_stream(out))
    return 0


def _parse_seed(text: str, n: int) -> np.ndarray:
    from fgcal.errors import InputError

    try:
        q = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise InputError(f"--seed {text!r}: expected {n} comma-separated numbers [rad]") from None
    if q.shape != (n,) or not np.all(np.isfinite(q)):
        raise InputError(f"--seed {text!r}: expected {n} finite comma-separated numbers [rad], got {q.size}")
    if np.abs(q).max() > MAX_JOINT_VALUE:
        raise InputError(f"--seed {text!r}: joint values must be within -{MAX_JOINT_VALUE:g} .. {MAX_JOINT_VALUE:g} "
                         "[rad or m]")
    return q


def _pose_columns(prefix: str, T: np.ndarray) -> dict[str, np.ndarray]:
    from fgcal.kinematics.lie import quat_wxyz_from_matrix

    quat = np.stack([quat_wxyz_from_matrix(R) for R in T[:, :3, :3]])
    cols = {f"{prefix}{c}": T[:, :3, 3][:, k] for k, c in enumerate("xyz")}
    cols.update({f"{prefix}{c}": quat[:, k] for k, c in enumerate(("qw", "qx", "qy", "qz"))})
    return cols


def _table(res, qcols: list[str], extra: dict[str, np.ndarray]) -> str:  # noqa: ANN001 - IKResult
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["row", "status", "converged", "position_error_mm", "rotation_error_deg", "sigma_min_mm",
                *qcols, *extra])
    for i in range(len(res.q)):
        q = [repr(float(x)) if res.converged[i] else "" for x in res.q[i]]
        more = [_cell(v[i]) for v in extra.values()]
        w.writerow([i + 1, res.status[i], int(res.converged[i]), f"{res.position_error_m[i] * 1e3:.6g}",
                    f"{math.degrees(res.rotation_error_rad[i]):.6g}", f"{res.sigma_min_m[i] * 1e3:.6g}", *q, *more])
    return buf.getvalue()


def _cell(v: object) -> str:
    if isinstance(v, str | np.str_):
        return str(v)
    return "" if not np.isfinite(v) else repr(float(v))
