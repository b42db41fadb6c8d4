"""Chessboard detection on hard rendered views: fgcal's cascade against OpenCV's anchors in the same run.

Renders chessboards with fgcal's renderer (``fgcal.sim.render.render_board``, 1280x720, f = 950 px, lens
distortion) in five kinds of view — normal, steep (60-78°), partly outside the image, blurred (σ 2.5 px), dim
(contrast ~30 grey levels, noise σ 2.5) — and detects each image with:

- ``fgcal``: :class:`fgcal.vision.board_detect.BoardDetector` (the cascade classic -> sb -> sb-exhaustive);
- ``sb-exhaustive``: OpenCV's ``findChessboardCornersSB(CALIB_CB_EXHAUSTIVE)`` (the issue's anchor), and with
  ``NORMALIZE_IMAGE | EXHAUSTIVE | ACCURACY`` (the cascade's last step);
- ``before``: fgcal before the cascade, ``findChessboardCornersSB(NORMALIZE_IMAGE | ACCURACY)`` on every image.

It prints, per kind: boards found by each, boards an anchor found and fgcal did not (must be 0), the median
time per image where the board was found [ms] (detection on the decoded grey image, OpenCV on one thread;
PNG decoding timed apart), which cascade step found the board, and the RMS corner error against the renderer's
truth [px]. Times are the process's CPU time (``time.process_time``): on a shared machine the wall time of a
single-threaded call grows with the other jobs' load, its CPU time does not (the wall time is printed too).

    .venv/bin/python benchmarks/bench_board_detect.py [--per-kind 20] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from fgcal import (  # noqa: E402
    BoardDetector,
    ChessboardSpec,
    RenderSettings,
    default_camera,
    exp_so3,
    make_transform,
    orient_chessboard,
    render_board,
)
from tools._machine import machine_line  # noqa: E402

DIST = np.array([-0.12, 0.05, 5e-4, -3e-4, 0.0])
BOARD = ChessboardSpec(9, 6, 0.03)
KINDS = {
    "normal": RenderSettings(),
    "steep": RenderSettings(),
    "outside": RenderSettings(),
    "blurred": RenderSettings(blur_sigma_px=2.5),
    "dim": RenderSettings(white_level=42, black_level=12, noise_sigma=2.5, background_level=25, face_level=30),
}
ANCHORS = {"sb-exhaustive": cv2.CALIB_CB_EXHAUSTIVE,
           "sb-exhaustive+n+a": cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY,
           "before": cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY}


def hard_pose(rng: np.random.Generator, kind: str) -> np.ndarray:
    """T_cam_board of one view of ``kind`` (printed side towards the camera)."""
    w, h = BOARD.size_m
    tilt = np.radians(rng.uniform(60, 78) if kind == "steep" else rng.uniform(0, 50))
    axis = rng.normal(size=2)
    axis = np.r_[axis / np.linalg.norm(axis), 0.0]
    R = exp_so3(axis * tilt) @ exp_so3([0, 0, rng.uniform(-0.6, 0.6)])
    z = rng.uniform(0.4, 1.1)
    if kind == "outside":   # the board centre near an image edge: part of the board leaves the view
        x = rng.choice([-1, 1]) * rng.uniform(0.45, 0.62) * z
        y = rng.uniform(-0.2, 0.2) * z
    else:
        x, y = rng.uniform(-0.15, 0.15) * z, rng.uniform(-0.08, 0.08) * z
    return make_transform(R, np.array([x, y, z]) - R @ np.array([w / 2, h / 2, 0.0]))


def _anchor(img: np.ndarray, flags: int) -> tuple[np.ndarray | None, float]:
    cols, rows = BOARD.pattern_size
    t0 = time.process_time()
    found, c = cv2.findChessboardCornersSB(img, (cols, rows), flags=flags)
    dt = time.process_time() - t0
    if not found:
        return None, dt
    grid, _ = orient_chessboard(img, np.asarray(c, float).reshape(rows, cols, 2))
    return (None if grid is None else grid.reshape(-1, 2)), dt


def _load() -> str:
    try:
        return Path("/proc/loadavg").read_text().split()[0]
    except OSError:
        return "?"


def _errors(px: np.ndarray | None, truth: dict[int, np.ndarray]) -> np.ndarray | None:
    n = BOARD.pattern_size[0] * BOARD.pattern_size[1]
    if px is None or len(truth) != n:
        return None
    return px - np.array([truth[i] for i in range(n)])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-kind", type=int, default=20, help="images per kind of view")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    rng = np.random.default_rng(args.seed)
    cam = default_camera(DIST)
    fgcal_det = BoardDetector(BOARD)
    rows: dict[str, dict[str, list]] = {}
    decode_ms, wall_ms = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for kind, settings in KINDS.items():
            r = rows.setdefault(kind, {"truth": []} | {m: [] for m in ("fgcal", *ANCHORS)})
            for k in range(args.per_kind):
                img, _, info = render_board(cam, BOARD, hard_pose(rng, kind), rng, settings=settings,
                                            return_info=True)
                path = Path(tmp) / f"{kind}_{k}.png"
                cv2.imwrite(str(path), img)
                t0 = time.process_time()
                img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
                decode_ms.append(1e3 * (time.process_time() - t0))
                t0, w0 = time.process_time(), time.perf_counter()
                found = fgcal_det.detect(img)
                dt = time.process_time() - t0
                if found.found:
                    wall_ms.append(1e3 * (time.perf_counter() - w0))
                r["fgcal"].append((found.corners_px[:, 0] if found.found else None, dt, found.method))
                for name, flags in ANCHORS.items():
                    r[name].append((*_anchor(img, flags), ""))
                r["truth"].append(info.board_corners_px)
    print(f"# {args.per_kind} renders per kind, 1280x720, 9 x 6 squares of 30 mm at 0.4-1.1 m, seed {args.seed}; "
          f"{machine_line()}")
    print(f"# PNG decoding (cv2.imread): median {np.median(decode_ms):.1f} ms CPU per image, not in the times below; "
          f"fgcal's median wall time when found {np.median(wall_ms):.1f} ms (load: {_load()})")
    _table(rows)
    return 0


def _table(rows: dict[str, dict[str, list]]) -> None:
    methods = ("fgcal", *ANCHORS)
    print("| view | " + " | ".join(f"{m} found" for m in methods) + " | missed by fgcal | median CPU ms when found ("
          + ", ".join(methods) + ") | fgcal: found by | RMS vs truth [px] (fgcal / before) |")
    print("|---|" + "---|" * (len(methods) + 4))
    totals = {m: [] for m in methods}
    for kind, r in rows.items():
        found = {m: [x[0] is not None for x in r[m]] for m in methods}
        missed = sum(any(found[a][k] for a in ANCHORS) and not found["fgcal"][k] for k in range(len(r["truth"])))
        med = {m: np.median([x[1] for x in r[m] if x[0] is not None] or [np.nan]) * 1e3 for m in methods}
        steps: dict[str, int] = {}
        for px, _, method in r["fgcal"]:
            if px is not None:
                steps[method] = steps.get(method, 0) + 1
        errs = {m: [_errors(p[0], t) for p, t in zip(r[m], r["truth"], strict=True)] for m in ("fgcal", "before")}
        both = [k for k in range(len(r["truth"])) if errs["fgcal"][k] is not None and errs["before"][k] is not None]
        rms = []
        for m in ("fgcal", "before"):
            e = [errs[m][k] for k in both]
            rms.append(float(np.sqrt(np.mean(np.concatenate(e) ** 2))) if e else float("nan"))
            totals[m].extend(e)
        print(f"| {kind} | " + " | ".join(str(sum(found[m])) for m in methods) + f" | {missed} | "
              + " / ".join(f"{med[m]:.0f}" for m in methods) + " | "
              + ", ".join(f"{k} {v}" for k, v in sorted(steps.items())) + f" | {rms[0]:.3f} / {rms[1]:.3f} |")
    all_ms = [x[1] for r in rows.values() for x in r["fgcal"] if x[0] is not None]
    tot = [float(np.sqrt(np.mean(np.concatenate(totals[m]) ** 2))) for m in ("fgcal", "before")]
    print(f"all views: fgcal median {1e3 * np.median(all_ms):.1f} ms CPU per image when found; corner RMS vs truth "
          f"{tot[0]:.3f} px (before: {tot[1]:.3f} px) over the images both found with a full truth")


if __name__ == "__main__":
    raise SystemExit(main())
