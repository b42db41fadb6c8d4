"""Time the corner refinement methods: detection per image, and the edge refinement's extra cost per marker.

Usage: .venv/bin/python benchmarks/bench_corners.py [--repeats 20]

Renders one 1280x720 image (default RenderSettings, mild distortion) of a 8 x 4 grid of 40 mm markers at
0.8 m, then times (a) ``detect_refined`` per method on the whole image and (b) ``refine_corners_edge`` alone
on 1, 4, 8 and all detected markers, so the fixed cost per call and the cost per marker can be read off.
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

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from fgcal import (  # noqa: E402
    REFINE_METHODS,
    MarkerMap,
    default_camera,
    detect_markers,
    detect_refined,
    exp_so3,
    make_detector,
    make_transform,
    refine_corners_edge,
    render_marker_map,
)
from tools._machine import cpu_model  # noqa: E402


def _time(fn, repeats: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - t0) / repeats


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20, help="timing repeats (default: %(default)s)")
    args = ap.parse_args(argv)
    camera = default_camera([-0.12, 0.05, 0.0005, -0.0003, 0.0])
    poses = {i: make_transform(np.eye(3), [0.06 * (i % 8) - 0.21, 0.06 * (i // 8) - 0.09, 0.0]) for i in range(32)}
    mm = MarkerMap("DICT_4X4_50", 0.04, poses)
    image, _ = render_marker_map(camera, mm, make_transform(exp_so3([np.pi + 0.3, 0.2, 0.0]), [0, 0, 0.8]), rng=0)
    ids, corners = detect_markers(image, make_detector("DICT_4X4_50"))
    print(f"machine: {cpu_model()}, nproc {os.cpu_count()}, OpenCV {cv2.__version__}, numpy {np.__version__}, "
          f"{datetime.datetime.now().isoformat(timespec='minutes')}; {len(ids)} markers of ~48 px in the image")
    print("\n| method | ms per image | ms per marker |\n|---|---|---|")
    for method in REFINE_METHODS:
        det = make_detector("DICT_4X4_50", "subpix" if method == "edge" else method)
        reps = max(2, args.repeats // 10) if method == "apriltag" else args.repeats
        dt = _time(lambda det=det, method=method: detect_refined(image, "DICT_4X4_50", method, camera,
                                                                 detector=det), reps)
        print(f"| {method} | {1e3 * dt:.1f} | {1e3 * dt / len(ids):.2f} |")
    print("\n| markers refined per call | ms per call | ms per marker |\n|---|---|---|")
    for k in (1, 4, 8, len(ids)):
        dt = _time(lambda k=k: refine_corners_edge(image, corners[:k], camera), args.repeats)
        print(f"| {k} | {1e3 * dt:.2f} | {1e3 * dt / k:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
