"""Circle-grid centres on renders: the size of the perspective bias, what removing it gains, and the cascade.

Renders a 10 x 10 modified circle grid (20 mm spacing, 10 mm dots, 20 mm origin dot) and OpenCV's 4 x 11
asymmetric grid with fgcal's renderer (``fgcal.sim.render.render_board``: the dots are exact perspective images
of circles; 1280x720, f = 950 px, lens distortion, default blur / noise / illumination) at random poses, and
detects each image with fgcal's cascade twice: ``blob`` centres (the dots' centroids) and ``conic`` centres
(the perspective bias removed, :mod:`fgcal.vision.circle_centres`). Per tilt bin it prints the true bias (the
ellipse centre minus the projected centre at the true pose, mean length and largest), the RMS error against
the true projected centres of both, the PnP pose error against the true pose with both, and how far the
iterated correction is from the true offsets after 1, 2 and 3 iterations.

    .venv/bin/python studies/circle_grid_study.py [--images 60] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from fgcal import (  # noqa: E402
    BoardDetector,
    CircleGridSpec,
    centre_offsets_px,
    correct_circle_centres,
    default_camera,
    exp_so3,
    log_so3,
    make_transform,
    render_board,
    solve_pnp,
)
from tools._machine import machine_line  # noqa: E402

DIST = np.array([-0.12, 0.05, 5e-4, -3e-4, 0.0])
GRIDS = {"modified 10x10": CircleGridSpec("modified", 10, 10, 0.02),
         "asymmetric 4x11": CircleGridSpec("asymmetric", 11, 4, 0.02)}
BINS = ((0, 20), (20, 40), (40, 60))


def random_pose(rng: np.random.Generator, spec: CircleGridSpec, tilt_deg: float) -> np.ndarray:
    x0, y0, x1, y1 = spec.extent_m()
    axis = rng.normal(size=2)
    axis = np.r_[axis / np.linalg.norm(axis), 0.0]
    R = exp_so3(axis * np.radians(tilt_deg)) @ exp_so3([0, 0, rng.uniform(-np.pi, np.pi)])
    z = rng.uniform(0.35, 0.6)
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    return make_transform(R, np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.03, 0.03), z]) - R @ centre)


def pose_error(T: np.ndarray | None, T_true: np.ndarray) -> tuple[float, float]:
    if T is None:
        return float("nan"), float("nan")
    return (1e3 * float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])),
            float(np.degrees(np.linalg.norm(log_so3(T[:3, :3].T @ T_true[:3, :3])))))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=60, help="renders per grid")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    cam = default_camera(DIST)
    print(f"# {args.images} renders per grid, tilt 0-60°, 0.35-0.6 m, 1280x720, f = 950 px; {machine_line()}")
    print("| grid | tilt | images found / rendered | true bias mean / max [px] | RMS vs truth blob / conic [px] | "
          "PnP position error blob / conic [mm] | PnP angle error blob / conic [deg] | correction error after "
          "1 / 2 / 3 iterations [px] | found by |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, spec in GRIDS.items():
        blob, conic = BoardDetector(spec, circle_centres="blob"), BoardDetector(spec, camera=cam)
        rows = {b: {"n": 0, "found": 0, "bias": [], "e_blob": [], "e_conic": [], "pose": [], "iters": [],
                    "methods": {}} for b in BINS}
        t_detect = []
        for k in range(args.images):
            b = BINS[k % len(BINS)]
            T = random_pose(rng, spec, rng.uniform(*b))
            img, _, info = render_board(cam, spec, T, rng, return_info=True)
            r = rows[b]
            r["n"] += 1
            t0 = time.process_time()
            dc = conic.detect(img)
            t_detect.append(time.process_time() - t0)
            db = blob.detect(img)
            n = spec.rows * spec.cols
            if not (dc.found and db.found) or len(info.board_corners_px) != n:
                continue
            r["found"] += 1
            r["methods"][dc.method] = r["methods"].get(dc.method, 0) + 1
            truth = np.array([info.board_corners_px[i] for i in range(n)])
            true_off = centre_offsets_px(T, spec.corners_board(), spec.radii(), cam)
            r["bias"].append(np.linalg.norm(true_off, axis=1))
            r["e_blob"].append(db.corners_px[:, 0] - truth)
            r["e_conic"].append(dc.corners_px[:, 0] - truth)
            pts = spec.corners_board()
            r["pose"].append([*pose_error(solve_pnp(pts, db.corners_px[:, 0], cam).T_cam_target, T),
                              *pose_error(solve_pnp(pts, dc.corners_px[:, 0], cam).T_cam_target, T)])
            r["iters"].append([np.sqrt(np.mean((correct_circle_centres(db.corners_px[:, 0], pts, spec.radii(), cam,
                                                                       iterations=it).offsets_px - true_off) ** 2))
                               for it in (1, 2, 3)])
        for b, r in rows.items():
            if not r["found"]:
                print(f"| {name} | {b[0]}-{b[1]}° | 0 / {r['n']} | | | | | | |")
                continue
            bias = np.concatenate(r["bias"])
            rms = [float(np.sqrt(np.mean(np.concatenate(r[k]) ** 2))) for k in ("e_blob", "e_conic")]
            pose = np.nanmean(np.array(r["pose"]), axis=0)
            it = np.mean(np.array(r["iters"]), axis=0)
            print(f"| {name} | {b[0]}-{b[1]}° | {r['found']} / {r['n']} | {bias.mean():.3f} / {bias.max():.3f} | "
                  f"{rms[0]:.3f} / {rms[1]:.3f} | {pose[0]:.2f} / {pose[2]:.2f} | {pose[1]:.3f} / {pose[3]:.3f} | "
                  f"{it[0]:.4f} / {it[1]:.4f} / {it[2]:.4f} | "
                  + ", ".join(f"{m} {c}" for m, c in sorted(r["methods"].items())) + " |", flush=True)
        print(f"# {name}: detection with the conic correction, median {1e3 * np.median(t_detect):.0f} ms CPU per image")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
