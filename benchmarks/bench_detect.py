"""Detection speed on default renders of the paper's setup (1280x720 PNG files), with its OpenCV anchor in the
same run (docs/vision.md "Detection speed").

Per image, one thread, decoded from the PNG file each time:

* anchor: ``cv2.imread`` + ``ArucoDetector.detectMarkers`` (no corner refinement) + ``cv2.cornerSubPix`` of all
  corners (fgcal's window and criteria), what an OpenCV user writes;
* fgcal: what a detection worker runs per image (``fgcal.vision.detect._DetectJob``): ``cv2.imread`` + detection
  with OpenCV's subpix + the edge refinement (``refine="edge"``, the default for marker targets).

Both are timed interleaved image by image, the minimum of ``--repeats`` runs each (other jobs on a shared
machine only ever add time); the components (decode, detector, cornerSubPix, edge refinement) likewise. Then
``detect_images`` on all files with 1 and with 2 worker processes, wall time including the pool's start (the
minimum of ``--repeats`` runs), and whether the two give the same detections bit for bit.

    .venv/bin/python benchmarks/bench_detect.py [--images 50] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fgcal import load_sim_config  # noqa: E402
from fgcal.sim.render import render_marker_map  # noqa: E402
from fgcal.vision.corners import refine_corners_edge  # noqa: E402
from fgcal.vision.detect import (  # noqa: E402
    DetectorSettings,
    _detection_settings,
    _DetectJob,
    detect_images,
    detect_markers,
    make_detector,
)
from tools._machine import machine_line  # noqa: E402


def render_files(n: int, folder: Path):  # noqa: ANN201 - (paths, camera, dictionary)
    cfg = load_sim_config(REPO / "configs" / "sim" / "paper_ur5_ram.yaml")
    sc = cfg.scene
    Q = sc.sample_configurations(n, np.random.default_rng(0), cfg.q_center, cfg.q_spread)
    paths = []
    for k, T in enumerate(sc.T_cam_target(Q)):
        p = folder / f"img{k:03d}.png"
        cv2.imwrite(str(p), render_marker_map(sc.camera, sc.marker_map_true, T, k)[0])
        paths.append(str(p))
    return paths, sc.camera, sc.marker_map_true.dictionary


def per_image_ms(fns: dict, n_images: int, repeats: int) -> dict[str, float]:
    """Mean over the images of the minimum over ``repeats`` of each ``fn(k)`` [ms], interleaved per image."""
    best = {name: np.full(n_images, np.inf) for name in fns}
    for k in range(n_images):
        for _ in range(repeats):
            for name, fn in fns.items():
                t0 = time.perf_counter()
                fn(k)
                best[name][k] = min(best[name][k], time.perf_counter() - t0)
    return {name: 1e3 * float(v.mean()) for name, v in best.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    print(machine_line(), f"load average {os.getloadavg()[0]:.2f} (start)")
    with tempfile.TemporaryDirectory() as tmp:
        paths, camera, dictionary = render_files(args.images, Path(tmp))
        cv2.setNumThreads(1)
        settings, _ = _detection_settings(DetectorSettings(dictionary, refine="edge"), camera, None)
        job = _DetectJob(settings, camera)
        raw = make_detector(dictionary, "none")
        sub = make_detector(dictionary, "subpix")
        win, crit = (5, 5), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)   # DetectorSettings'
        imgs = [cv2.imread(p, cv2.IMREAD_GRAYSCALE) for p in paths]
        found = [detect_markers(img, sub) for img in imgs]
        raw_found = [detect_markers(img, raw) for img in imgs]

        def anchor(k: int) -> None:
            img = cv2.imread(paths[k], cv2.IMREAD_GRAYSCALE)
            corners, ids, _ = raw.detectMarkers(img)
            if ids is not None and len(ids):
                cv2.cornerSubPix(img, np.concatenate(corners).reshape(-1, 1, 2), win, (-1, -1), crit)

        def subpix(k: int) -> None:
            c = raw_found[k][1]
            if len(c):
                cv2.cornerSubPix(imgs[k], c.reshape(-1, 1, 2).astype(np.float32), win, (-1, -1), crit)

        t = per_image_ms({"anchor": anchor, "fgcal": lambda k: job((k, paths[k], None)),
                          "decode": lambda k: cv2.imread(paths[k], cv2.IMREAD_GRAYSCALE),
                          "detector (no refinement)": lambda k: raw.detectMarkers(imgs[k]),
                          "detector (subpix)": lambda k: sub.detectMarkers(imgs[k]),
                          "cornerSubPix": subpix,
                          "edge refinement": lambda k: refine_corners_edge(imgs[k], found[k][1], camera,
                                                                           settings.edge_options())},
                         len(paths), args.repeats)
        markers = np.mean([len(ids) for ids, _ in found])
        print(f"{len(paths)} images 1280x720 PNG, {markers:.1f} markers per image, one thread, min of {args.repeats}:")
        for name, ms in t.items():
            print(f"  {name:26s} {ms:7.3f} ms per image")
        print(f"  fgcal / anchor:            {t['fgcal'] / t['anchor']:.3f}  (edge refinement "
              f"{t['edge refinement'] / markers:.3f} ms per marker)")
        walls = {}
        dets = {}
        for workers in (1, 2):
            best = np.inf
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                dets[workers] = detect_images(paths, dictionary, workers=workers, settings=settings, camera=camera)
                best = min(best, time.perf_counter() - t0)
            walls[workers] = best
        same = all(np.array_equal(getattr(dets[1], f), getattr(dets[2], f))
                   for f in ("image_index", "marker_id", "corners_px")) and \
            dets[1].fallback_reason.tolist() == dets[2].fallback_reason.tolist()
        print(f"detect_images, {len(paths)} files, wall (pool start included), min of {args.repeats}: 1 worker "
              f"{walls[1]:.3f} s, 2 workers {walls[2]:.3f} s: speed-up {walls[1] / walls[2]:.2f}x; "
              f"identical detections: {same}")
    print(f"load average {os.getloadavg()[0]:.2f} (end)")


if __name__ == "__main__":
    main()
