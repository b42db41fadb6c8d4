"""Time fgcal.sim.render on 1280x720 images and measure the corner accuracy of its renders.

Usage: .venv/bin/python benchmarks/bench_render.py [--images 100] [--seed 0]

Prints ms per image (median, 90th percentile) for the paper's RAM, a marker cube and a ChArUco board,
with distortion and the default RenderSettings, and the RMS / mean error of OpenCV 5.1 SUBPIX corners
against the returned truth, plus the machine it ran on.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # the checkout (fgcal, tools._machine)

from fgcal import (
    CharucoBoardSpec,
    RenderSettings,
    aruco_dictionary,
    cube_target,
    default_camera,
    exp_so3,
    make_transform,
    render_board,
    render_marker_map,
    rhombicuboctahedron_target,
)
from tools._machine import cpu_model  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=100, help="images per target (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    args = parser.parse_args()

    camera = default_camera([-0.12, 0.05, 0.0005, -0.0003, 0.0])
    settings = RenderSettings()
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.minMarkerDistanceRate = 0.05
    targets = {"RAM 40 mm markers, 50 mm edges, 0.5-1.2 m": (rhombicuboctahedron_target(0.04, 0.05), (0.5, 1.2)),
               "cube 75 mm markers, 90 mm side, 0.8-1.6 m": (cube_target(0.075, 0.09), (0.8, 1.6))}
    print(f"machine: {cpu_model()}, nproc {os.cpu_count()}, cv2 threads {cv2.getNumThreads()}, "
          f"OpenCV {cv2.__version__}, numpy {np.__version__}, {datetime.date.today().isoformat()}")
    print(f"camera {camera.width}x{camera.height}, dist {camera.dist.tolist()}, settings: supersample "
          f"{settings.supersample}, blur {settings.blur_sigma_px} px, noise {settings.noise_sigma}, illumination on")
    render_marker_map(camera, targets[next(iter(targets))][0], make_transform(np.eye(3), [0, 0, 1]))  # map cache
    for name, (target, z_range) in targets.items():
        detector = cv2.aruco.ArucoDetector(aruco_dictionary(target.dictionary), params)
        rng = np.random.default_rng(args.seed)
        times, errors, missed, n_visible = [], [], 0, 0
        for k in range(args.images):
            t = [rng.uniform(-0.25, 0.25), rng.uniform(-0.12, 0.12), rng.uniform(*z_range)]
            T_cam_target = make_transform(exp_so3(rng.normal(size=3)), t)
            t0 = time.perf_counter()
            image, visible = render_marker_map(camera, target, T_cam_target, rng=k, settings=settings)
            times.append(time.perf_counter() - t0)
            corners, ids, _ = detector.detectMarkers(image)
            found = {} if ids is None else {int(i): c.reshape(4, 2) for i, c in zip(np.ravel(ids), corners,
                                                                                      strict=True)}
            n_visible += len(visible)
            for i, truth in visible.items():
                if i in found:
                    errors.append(found[i] - truth)
                else:
                    missed += 1
        e = np.concatenate(errors)
        ms = 1000 * np.array(times)
        print(f"{name}: {np.median(ms):.1f} ms median, {np.percentile(ms, 90):.1f} ms p90 per image; "
              f"{n_visible} visible markers, {missed} not detected; corner error RMS "
              f"{np.sqrt(np.mean(e ** 2)):.3f} px (per axis), mean {np.round(e.mean(axis=0), 3).tolist()} px")
    spec = CharucoBoardSpec(7, 5, 0.04, 0.03, "DICT_5X5_100")
    charuco = cv2.aruco.CharucoDetector(spec.to_cv(), cv2.aruco.CharucoParameters(), params)
    rng = np.random.default_rng(args.seed)
    times, errors = [], []
    for k in range(args.images):
        R = exp_so3(rng.normal(size=3) * 0.4)
        T_cam_board = make_transform(R, -R @ np.array([0.14, 0.1, 0.0]) + [0, 0, rng.uniform(0.5, 0.9)])
        t0 = time.perf_counter()
        image, _, info = render_board(camera, spec, T_cam_board, rng=k, settings=settings, return_info=True)
        times.append(time.perf_counter() - t0)
        corners, ids, _, _ = charuco.detectBoard(image)
        if ids is not None:
            truth = info.board_corners_px
            errors += [c - truth[int(i)] for c, i in zip(corners.reshape(-1, 2), np.ravel(ids), strict=True)
                       if int(i) in truth]
    e = np.array(errors)
    ms = 1000 * np.array(times)
    print(f"ChArUco 7x5, 40 mm squares, 0.5-0.9 m: {np.median(ms):.1f} ms median, {np.percentile(ms, 90):.1f} ms "
          f"p90; ChArUco corner error RMS {np.sqrt(np.mean(e ** 2)):.3f} px over {len(e)} corners")


if __name__ == "__main__":
    main()
