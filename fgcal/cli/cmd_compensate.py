"""``fgcal compensate``: corrected joint commands (and predicted real poses) from a calibration."""

from __future__ import annotations

import argparse
import csv
import itertools
import logging
import math
from collections.abc import Iterator
from contextlib import nullcontext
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
#: largest |joint value| a command may hold [rad or m] (16 turns; far beyond it fk overflows into NaN)
MAX_JOINT_VALUE = 100.0
#: largest |x|, |y|, |z| of a desired tool position [m]
MAX_POSITION_M = 1000.0
#: largest |component| of a quaternion before its unit-norm check (larger ones overflow the norm)
MAX_QUATERNION_COMPONENT = 2.0
#: documented bounds of the numeric options: dest -> (low, high, integer) [unit of the option]
BOUNDS = {"position_tol_mm": (1e-12, 1e3, False), "rotation_tol_deg": (1e-12, 180.0, False),
          "singular_threshold_mm": (0.0, 1e6, False)}

log = logging.getLogger(__name__)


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


#: rows read, compensated and written at a time: memory stays bounded for any input length (~30 MB per chunk)
CHUNK_ROWS = 20_000


def _text_rows(path: str) -> Iterator[list[str]]:
    """The non-blank CSV rows of a file (``-``: standard input; header first), read as they are needed."""
    import sys

    from fgcal.errors import InputError

    if not str(path).strip():
        raise InputError("empty file name: give a CSV file, or '-' for standard input")
    try:
        with (nullcontext(sys.stdin) if path == STDIO else open(path, encoding="utf-8", newline="")) as fh:
            reader = csv.reader(fh)
            try:
                for r in reader:
                    if r and any(c.strip() for c in r):
                        yield r
            except csv.Error as exc:          # a NUL byte, a field over csv's limit, bad quoting
                raise InputError(f"{path} line {reader.line_num}: not valid CSV ({exc})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read ({getattr(exc, 'strerror', None) or exc})") from None


def iter_table(path: str, chunk_rows: int | None = None
               ) -> tuple[list[str], Iterator[tuple[int, list[list[str]]]]]:
    """A CSV file -> (header, chunks of ``(first row number, data rows as text)``), read chunk by chunk (of
    ``chunk_rows``, default :data:`CHUNK_ROWS`); other columns (image names, split, ...) may be anything. Row
    numbers count data rows from 1 (blank rows skipped)."""
    from fgcal.errors import InputError

    chunk_rows = chunk_rows or CHUNK_ROWS
    rows = _text_rows(path)
    header = next(rows, None)
    first = list(itertools.islice(rows, chunk_rows))
    if header is None or not first:
        raise InputError(f"{path}: expected a header row and at least one data row")
    header = [h.strip() for h in header]

    def chunks() -> Iterator[tuple[int, list[list[str]]]]:
        chunk, row0 = first, 1
        while chunk:
            for i, r in enumerate(chunk):
                if len(r) != len(header):
                    raise InputError(f"{path} row {row0 + i}: expected {len(header)} values (header), got {len(r)}")
            yield row0, chunk
            row0 += len(chunk)
            chunk = list(itertools.islice(rows, chunk_rows))

    return header, chunks()


def read_table(path: str) -> tuple[list[str], list[list[str]]]:
    """A CSV file (``-``: standard input) -> (header, all data rows as text) (:func:`iter_table` in one piece)."""
    header, chunks = iter_table(path)
    return header, [r for _, chunk in chunks for r in chunk]


def columns(header: list[str], rows: list[list[str]], names: list[str], path: str, what: str,
            first_row: int = 1, bound: float = MAX_JOINT_VALUE, unit: str = "rad or m") -> np.ndarray:
    """The named columns as finite floats (m, len(names)) of magnitude at most ``bound`` [``unit``]; errors name the
    file, row (``first_row`` is the number of ``rows[0]``) and column."""
    from fgcal.errors import InputError

    missing = [c for c in names if c not in header]
    if missing:
        raise InputError(f"{path}: missing column(s) {missing} ({what}); header is {header}")
    idx = [header.index(c) for c in names]
    try:
        out = np.column_stack([np.array([r[k] for r in rows], dtype=float) for k in idx]).reshape(len(rows), -1)
    except ValueError:
        out = None
    for i, r in enumerate(rows) if out is None or not np.isfinite(out).all() else ():
        for k in idx:
            try:
                v = float(r[k])
            except ValueError:
                raise InputError(f"{path} row {first_row + i} column {header[k]!r}: {r[k]!r} is not a number"
                                 ) from None
            if not math.isfinite(v):
                raise InputError(f"{path} row {first_row + i} column {header[k]!r}: NaN or inf")
    big = np.argwhere(np.abs(out) > bound)
    if len(big):
        i, j = (int(x) for x in big[0])
        raise InputError(f"{path} row {first_row + i} column {names[j]!r}: {rows[i][idx[j]].strip()[:40]} is "
                         f"outside -{bound:g} .. {bound:g} [{unit}]")
    return out


def _poses(xyzq: np.ndarray, path: str, first_row: int = 1) -> np.ndarray:
    from fgcal.errors import InputError
    from fgcal.kinematics.lie import matrix_from_quat_wxyz

    norms = np.linalg.norm(xyzq[:, 3:], axis=1)
    bad = np.flatnonzero(np.abs(norms - 1) > 1e-3)
    if len(bad):
        raise InputError(f"{path} row {first_row + bad[0]}: quaternion norm {norms[bad[0]]:.6g}, expected 1 "
                         "(qw qx qy qz)")
    T = np.zeros((len(xyzq), 4, 4))
    T[:, :3, :3] = matrix_from_quat_wxyz(xyzq[:, 3:])
    T[:, :3, 3] = xyzq[:, :3]
    T[:, 3, 3] = 1.0
    return T


def _load_models(args: argparse.Namespace):  # noqa: ANN202 - (nominal, calibrated)
    from fgcal.cli.guards import require_calibrated
    from fgcal.errors import InputError
    from fgcal.io.robot_file import load_robot
    from fgcal.records.result import load_result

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
    from fgcal.cli.progress import progress_for
    from fgcal.errors import InputError
    from fgcal.io.atomic import atomic_writer, check_output_file

    check_bounds(args, BOUNDS)
    out = check_output_file(output_path(args), args.force, InputError)
    nominal, calibrated = _load_models(args)
    n = calibrated.n_joints
    qcols = [f"q{i + 1}" for i in range(n)]
    opts = {"position_tol_m": args.position_tol_mm * 1e-3, "rotation_tol_rad": math.radians(args.rotation_tol_deg),
            "singular_threshold_m": args.singular_threshold_mm * 1e-3, "respect_limits": not args.no_limits}
    src = args.joints if args.joints is not None else args.poses
    header, chunks = iter_table(src)
    seed = None
    if args.poses and not all(c in header for c in qcols):
        if not args.seed:
            raise InputError(f"{src}: no seed joint columns {qcols[0]}..{qcols[-1]}; pass --seed q1,...,q{n} "
                             "(the configuration branch the controller uses)")
        seed = _parse_seed(args.seed, n)
    progress = progress_for(args)
    total = _count_rows(src) if progress.enabled and src != STDIO else 0
    counts: dict[str, int] = {}
    rows = solved = 0
    worst_m = float("nan")
    with atomic_writer(out, replace=args.force, error=InputError) as fh:   # rows stream through; a file appears whole
        for row0, data in chunks:
            res, extra = (_compensate_joints(nominal, calibrated, header, data, src, row0, qcols, opts) if args.joints
                          else _compensate_poses(nominal, calibrated, header, data, src, row0, qcols, seed, opts))
            fh.write(_table(res, qcols, extra, row0, header=row0 == 1).encode("utf-8"))
            for k, v in res.counts().items():
                counts[k] = counts.get(k, 0) + v
            rows += len(res.q)
            solved += int(res.converged.sum())
            if res.converged.any():
                worst_m = np.fmax(worst_m, res.position_error_m[res.converged].max())
            progress("compensate", rows, max(total, rows))
            log.info("compensate: %d rows done", rows)
    progress.close()
    counts = {k: v for k, v in counts.items() if v}
    print(f"{rows} rows: {counts}; solved {solved}, worst residual {worst_m * 1e3:.3g} mm; wrote {out}",
          file=summary_stream(out))
    return 0


def _compensate_joints(nominal, calibrated, header: list[str], data: list[list[str]], src: str, row0: int,  # noqa: ANN001
                       qcols: list[str], opts: dict):  # noqa: ANN202 - (IKResult, extra columns)
    """One chunk of ``--joints``: the corrected commands and the predicted real poses of the nominal ones."""
    from fgcal.kinematics.ik import compensate_joints, predict_poses

    Q_nom = columns(header, data, qcols, src, f"nominal joint commands [rad or m] of {len(qcols)} joints", row0)
    res = compensate_joints(nominal, calibrated, Q_nom, **opts)
    T_pred = predict_poses(calibrated, Q_nom)
    T_des = nominal.fk(Q_nom)
    extra = _pose_columns("pred_", T_pred)
    extra["pred_error_mm"] = np.linalg.norm(T_pred[:, :3, 3] - T_des[:, :3, 3], axis=1) * 1e3
    return res, extra


def _compensate_poses(nominal, calibrated, header: list[str], data: list[list[str]], src: str, row0: int,  # noqa: ANN001
                      qcols: list[str], seed: np.ndarray | None, opts: dict):  # noqa: ANN202
    """One chunk of ``--poses``: the nominal IK from the seed, then the calibrated IK from it."""
    from fgcal.kinematics.ik import compensate_poses

    what = "T_base_tool: x y z [m], qw qx qy qz"
    columns(header, data, list(POSE_COLUMNS), src, what, row0, np.inf)      # every pose column present
    xyzq = np.hstack([columns(header, data, list(POSE_COLUMNS[:3]), src, what, row0, MAX_POSITION_M, "m"),
                      columns(header, data, list(POSE_COLUMNS[3:]), src, what, row0, MAX_QUATERNION_COMPONENT,
                              "a unit quaternion")])
    T_des = _poses(xyzq, src, row0)
    if seed is None:
        seed = columns(header, data, qcols, src, "seed joints", row0)
    nom, res = compensate_poses(nominal, calibrated, T_des, seed, **opts)
    extra = {f"nominal_{c}": np.where(nom.converged[:, None], nom.q, np.nan)[:, k] for k, c in enumerate(qcols)}
    extra["nominal_status"] = nom.status
    return res, extra


def _count_rows(path: str) -> int:
    """About the number of data rows (lines − 1), for the progress bar only."""
    lines = 0
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            lines += block.count(b"\n")
    return max(lines - 1, 1)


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

    quat = quat_wxyz_from_matrix(T[:, :3, :3])
    cols = {f"{prefix}{c}": T[:, :3, 3][:, k] for k, c in enumerate("xyz")}
    cols.update({f"{prefix}{c}": quat[:, k] for k, c in enumerate(("qw", "qx", "qy", "qz"))})
    return cols


def _table(res, qcols: list[str], extra: dict[str, np.ndarray], first_row: int = 1,  # noqa: ANN001 - IKResult
           header: bool = True) -> str:
    """The output rows (and the header line) as CSV text, column by column: ``repr`` of every joint value of a
    converged row (empty otherwise), %.6g errors [mm, deg], extra columns (text as is, floats by ``repr``, NaN
    empty). No cell holds a comma, quote or newline, so no cell needs CSV quoting."""
    conv = res.converged.tolist()
    cells = [[str(i) for i in range(first_row, first_row + len(conv))], [str(s) for s in res.status],
             ["1" if c else "0" for c in conv], _g6(res.position_error_m * 1e3),
             [f"{math.degrees(x):.6g}" for x in res.rotation_error_rad.tolist()], _g6(res.sigma_min_m * 1e3)]
    cells += [[repr(x) if c else "" for x, c in zip(col, conv, strict=True)] for col in res.q.T.tolist()]
    cells += [_cells(v) for v in extra.values()]
    head = ",".join(["row", "status", "converged", "position_error_mm", "rotation_error_deg", "sigma_min_mm", *qcols,
                     *extra]) + "\n" if header else ""
    return head + "".join(",".join(r) + "\n" for r in zip(*cells, strict=True))


def _g6(values: np.ndarray) -> list[str]:
    return [f"{x:.6g}" for x in values.tolist()]


def _cells(values: np.ndarray) -> list[str]:
    """A column of text (as is) or of floats (``repr``; NaN / inf as empty cells)."""
    if values.dtype.kind in "USO":
        return [str(v) for v in values.tolist()]
    return [repr(x) if math.isfinite(x) else "" for x in np.asarray(values, float).tolist()]
