"""Detection speed on default renders of the paper's setup (1280x720 PNG files), with its OpenCV anchor in the
same run (docs/vision.md "Detection speed").

Per image, one thread, decoded from the PNG file each time:

* anchor: ``cv2.imread`` + ``ArucoDetector.detectMarkers`` (no corner refinement) + ``cv2.cornerSubPix`` of all
  corners (fgcal's window and criteria), what an OpenCV user writes;
* fgcal: what a detection worker runs (``fgcal.vision.detect._DetectJob`` on a batch of
  ``detect.BATCH_IMAGES`` files): ``cv2.imread`` + detection with OpenCV's subpix per image + the edge refinement
  of the batch's markers as one (``refine="edge"``, the default for marker targets).

Wall time: both timed interleaved batch by batch (the anchor on the same files one by one), the minimum of
``--repeats`` runs each (other jobs on a shared machine only ever add time); the components (decode, detector,
cornerSubPix, edge refinement) likewise. Then ``detect_images`` on all files with 1 and with 2 worker processes,
wall time including the pool's start, and whether the two give the same detections bit for bit; next to them,
in the same loop, the machine's own two-core speed-up for this work: the anchor on all files in this process vs
the anchor on half of them in this process and on the other half in a forked process (an even static split,
the best case an OpenCV user gets from two processes). The four are run in turn ``--worker-repeats`` times (a
load change hits all four); printed: the minimum and the median of each, and the CPU time of the 2-worker run
with its helper's (waited for after the wall time is taken). The last lines are the acceptance numbers of issue
19: fgcal / anchor per image (target <= 1.1x) and the 2-worker speed-up of the minima and of the medians
(target >= 1.8x), with the anchor's two-process speed-up beside it (what the machine allows); on an idle machine.
``--instructions``: also instructions per image (``valgrind --tool=callgrind``, a run with N images minus a run
with none, so start-up cancels; not affected by the machine's load).

    .venv/bin/python benchmarks/bench_detect.py [--images 48] [--repeats 5] [--worker-repeats 11] [--instructions]
        [--out docs/bench-detect.json]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fgcal import DETECTION_BATCH_IMAGES as BATCH_IMAGES  # noqa: E402
from fgcal import DetectionJob as _DetectJob  # noqa: E402
from fgcal import (  # noqa: E402
    DetectorSettings,
    atomic_write_text,
    detect_images,
    detect_markers,
    load_sim_config,
    make_detector,
    refine_corners_edge_many,
    render_marker_map,
)
from fgcal import detection_settings as _detection_settings  # noqa: E402
from tools._machine import machine_line  # noqa: E402

WIN, CRIT = (5, 5), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)   # DetectorSettings' cornerSubPix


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


def anchor_image(path: str, detector: cv2.aruco.ArucoDetector) -> None:
    """What an OpenCV user writes: decode, detect, cornerSubPix of all corners."""
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    corners, ids, _ = detector.detectMarkers(img)
    if ids is not None and len(ids):
        cv2.cornerSubPix(img, np.concatenate(corners).reshape(-1, 1, 2), WIN, (-1, -1), CRIT)


def anchor_processes(paths: list[str], detector: cv2.aruco.ArucoDetector, processes: int) -> float:
    """Wall time [s] of the anchor over ``paths``: in this process (``processes`` 1), or half of them here and the
    other half in a forked process (started first, waited for: its start and exit included)."""
    t0 = time.perf_counter()
    if processes == 1:
        for p in paths:
            anchor_image(p, detector)
        return time.perf_counter() - t0
    pid = os.fork()
    if pid == 0:                                     # the child: the second half, then out without clean-up
        try:
            for p in paths[1::2]:
                anchor_image(p, detector)
        finally:
            os._exit(0)
    for p in paths[0::2]:
        anchor_image(p, detector)
    os.waitpid(pid, 0)
    return time.perf_counter() - t0


def per_image_ms(fns: dict, batches: list[list[int]], repeats: int) -> tuple[dict[str, float], dict[str, float]]:
    """Per image [ms], wall and CPU time of this thread: the sum over the batches of the minimum over ``repeats`` of
    each ``fn(batch)``, interleaved batch by batch, divided by the images."""
    best = {name: np.full(len(batches), np.inf) for name in fns}
    best_cpu = {name: np.full(len(batches), np.inf) for name in fns}
    for b, batch in enumerate(batches):
        for _ in range(repeats):
            for name, fn in fns.items():
                t0, c0 = time.perf_counter(), time.thread_time()
                fn(batch)
                best[name][b] = min(best[name][b], time.perf_counter() - t0)
                best_cpu[name][b] = min(best_cpu[name][b], time.thread_time() - c0)
    n = sum(len(b) for b in batches)
    return ({name: 1e3 * float(v.sum()) / n for name, v in best.items()},
            {name: 1e3 * float(v.sum()) / n for name, v in best_cpu.items()})


def instructions(folder: str, n_images: int) -> dict[str, float]:
    """Instructions per image [M] of the anchor and of fgcal (callgrind: N images minus none; the four runs at once,
    counts do not depend on the load)."""
    runs = {(mode, n): subprocess.Popen(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
                                         sys.executable, __file__, "--run-only", mode, "--folder", folder,
                                         "--images", str(n)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                        text=True)
            for mode in ("anchor", "fgcal") for n in (0, n_images)}
    counts = {}
    for key, run in runs.items():
        err = run.communicate()[1]
        if run.returncode:
            raise RuntimeError(f"valgrind run {key} failed: {err[-500:]}")
        counts[key] = int(next(line for line in err.splitlines() if "Collected" in line).split()[-1])
    return {mode: (counts[(mode, n_images)] - counts[(mode, 0)]) / n_images / 1e6 for mode in ("anchor", "fgcal")}


def run_only(mode: str, folder: str, n: int) -> None:
    """One pipeline over the first ``n`` files of ``folder`` (for :func:`instructions`)."""
    cv2.setNumThreads(1)
    paths = sorted(str(p) for p in Path(folder).glob("img*.png"))[:max(n, 1)]
    camera, dictionary = _scene()
    settings, _ = _detection_settings(DetectorSettings(dictionary, refine="edge"), camera, None)
    job, raw = _DetectJob(settings, camera), make_detector(dictionary, "none")
    warm = paths[:1]
    anchor_image(warm[0], raw) if mode == "anchor" else job([(0, warm[0], None)])
    if n == 0:
        return
    if mode == "anchor":
        for p in paths:
            anchor_image(p, raw)
    else:
        for j in range(0, len(paths), BATCH_IMAGES):
            job([(i, p, None) for i, p in enumerate(paths[j:j + BATCH_IMAGES], start=j)])


def _scene():  # noqa: ANN202 - (camera, dictionary)
    sc = load_sim_config(REPO / "configs" / "sim" / "paper_ur5_ram.yaml").scene
    return sc.camera, sc.marker_map_true.dictionary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=48)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--worker-repeats", type=int, default=11, help="runs of each of the 1 / 2 worker timings")
    ap.add_argument("--instructions", action="store_true", help="also count instructions (valgrind)")
    ap.add_argument("--out", help="write the numbers as JSON (e.g. docs/bench-detect.json)")
    ap.add_argument("--run-only", choices=("anchor", "fgcal"), help=argparse.SUPPRESS)
    ap.add_argument("--folder", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.run_only:
        run_only(args.run_only, args.folder, args.images)
        return
    info = {"machine": machine_line(), "load_start": os.getloadavg()[0]}
    print(info["machine"], f"load average {info['load_start']:.2f} (start)")
    with tempfile.TemporaryDirectory() as tmp:
        paths, camera, dictionary = render_files(args.images, Path(tmp))
        cv2.setNumThreads(1)
        settings, _ = _detection_settings(DetectorSettings(dictionary, refine="edge"), camera, None)
        job = _DetectJob(settings, camera)
        raw = make_detector(dictionary, "none")
        sub = make_detector(dictionary, "subpix")
        imgs = [cv2.imread(p, cv2.IMREAD_GRAYSCALE) for p in paths]
        found = [detect_markers(img, sub) for img in imgs]
        raw_found = [detect_markers(img, raw) for img in imgs]
        batches = [list(range(j, min(j + BATCH_IMAGES, len(paths)))) for j in range(0, len(paths), BATCH_IMAGES)]

        def subpix(batch: list[int]) -> None:
            for k in batch:
                c = raw_found[k][1]
                if len(c):
                    cv2.cornerSubPix(imgs[k], c.reshape(-1, 1, 2).astype(np.float32), WIN, (-1, -1), CRIT)

        t, t_cpu = per_image_ms({
            "anchor": lambda b: [anchor_image(paths[k], raw) for k in b],
            "fgcal": lambda b: job([(k, paths[k], None) for k in b]),
            "decode": lambda b: [cv2.imread(paths[k], cv2.IMREAD_GRAYSCALE) for k in b],
            "detector (no refinement)": lambda b: [raw.detectMarkers(imgs[k]) for k in b],
            "detector (subpix)": lambda b: [sub.detectMarkers(imgs[k]) for k in b],
            "cornerSubPix": subpix,
            "edge refinement": lambda b: refine_corners_edge_many([imgs[k] for k in b], [found[k][1] for k in b],
                                                                  camera, settings.edge_options()),
        }, batches, args.repeats)
        markers = float(np.mean([len(ids) for ids, _ in found]))
        print(f"{len(paths)} images 1280x720 PNG, {markers:.1f} markers per image, one thread, batches of "
              f"{BATCH_IMAGES}, min of {args.repeats}:")
        for name, ms in t.items():
            print(f"  {name:26s} {ms:7.3f} ms per image")
        print(f"  fgcal / anchor:            {t['fgcal'] / t['anchor']:.3f}  (edge refinement "
              f"{t['edge refinement'] / markers:.3f} ms per marker); CPU time of the thread: anchor "
              f"{t_cpu['anchor']:.3f}, fgcal {t_cpu['fgcal']:.3f} ms per image, {t_cpu['fgcal'] / t_cpu['anchor']:.3f}")
        runs = {key: [] for key in ("fgcal 1", "fgcal 2", "anchor 1", "anchor 2")}
        cpus, dets = {1: [], 2: []}, {}
        for _ in range(args.worker_repeats):        # the four in turn (a load change hits all of them)
            for workers in (1, 2):
                t0, c0 = time.perf_counter(), _cpu_seconds()
                dets[workers] = detect_images(paths, dictionary, workers=workers, settings=settings, camera=camera)
                runs[f"fgcal {workers}"].append(time.perf_counter() - t0)
                _reap_helpers()
                cpus[workers].append(_cpu_seconds() - c0)
                runs[f"anchor {workers}"].append(anchor_processes(paths, raw, workers))
        same = all(np.array_equal(getattr(dets[1], f), getattr(dets[2], f))
                   for f in ("image_index", "marker_id", "corners_px")) and \
            dets[1].fallback_reason.tolist() == dets[2].fallback_reason.tolist()
        walls = {key: float(np.min(v)) for key, v in runs.items()}
        medians = {key: float(np.median(v)) for key, v in runs.items()}
        speed = {"min": walls["fgcal 1"] / walls["fgcal 2"], "median": medians["fgcal 1"] / medians["fgcal 2"],
                 "anchor min": walls["anchor 1"] / walls["anchor 2"],
                 "anchor median": medians["anchor 1"] / medians["anchor 2"]}
        print(f"{len(paths)} files, wall, min / median of {args.worker_repeats}: detect_images 1 worker "
              f"{walls['fgcal 1']:.3f} / {medians['fgcal 1']:.3f} s, 2 workers (pool start included) "
              f"{walls['fgcal 2']:.3f} / {medians['fgcal 2']:.3f} s: speed-up {speed['min']:.2f} / "
              f"{speed['median']:.2f}x; identical detections: {same}")
        print(f"  CPU time of the run (this process and its helper), median: 1 worker {np.median(cpus[1]):.3f} s, "
              f"2 workers {np.median(cpus[2]):.3f} s ({np.median(cpus[2]) / np.median(cpus[1]):.3f}x)")
        print(f"  the anchor, 1 process {walls['anchor 1']:.3f} / {medians['anchor 1']:.3f} s, 2 processes (half "
              f"each) {walls['anchor 2']:.3f} / {medians['anchor 2']:.3f} s: speed-up {speed['anchor min']:.2f} / "
              f"{speed['anchor median']:.2f}x (what two processes get on this machine)")
        ins = instructions(tmp, len(paths)) if args.instructions and shutil.which("valgrind") else {}
        if ins:
            print(f"instructions per image (callgrind): anchor {ins['anchor']:.1f} M, fgcal {ins['fgcal']:.1f} M: "
                  f"{ins['fgcal'] / ins['anchor']:.3f}x")
    info["load_end"] = os.getloadavg()[0]
    print(f"load average {info['load_end']:.2f} (end)")
    print("acceptance (issue 19):")
    print(f"  per image, fgcal / like-for-like OpenCV anchor: {t['fgcal'] / t['anchor']:.3f}x  (target <= 1.1x)")
    print(f"  detect_images, 2 workers / 1 worker speed-up:   {speed['min']:.2f}x of the minima, "
          f"{speed['median']:.2f}x of the medians  (target >= 1.8x; the anchor on 2 processes "
          f"{speed['anchor min']:.2f}x / {speed['anchor median']:.2f}x)")
    if args.out:
        out = {**info, "images": len(paths), "markers_per_image": markers, "batch_images": BATCH_IMAGES,
               "repeats": args.repeats, "ms_per_image": t, "fgcal_over_anchor": t["fgcal"] / t["anchor"],
               "cpu_ms_per_image": t_cpu, "cpu_fgcal_over_anchor": t_cpu["fgcal"] / t_cpu["anchor"],
               "worker_repeats": args.worker_repeats, "wall_s": runs, "wall_s_min": walls, "wall_s_median": medians,
               "cpu_s_with_helpers": cpus, "speed_up_2_workers": speed["min"],
               "speed_up_2_workers_median": speed["median"], "speed_up_anchor_2_processes": speed["anchor min"],
               "speed_up_anchor_2_processes_median": speed["anchor median"],
               "identical_1_vs_2_workers": same, "instructions_M_per_image": ins,
               "instructions_fgcal_over_anchor": ins["fgcal"] / ins["anchor"] if ins else None}
        atomic_write_text(args.out, json.dumps(out, indent=1) + "\n")


def _reap_helpers() -> None:
    """Wait for the helper processes of the last ``detect_images`` to exit (it does not wait for them) so that
    their CPU time is in :func:`_cpu_seconds`."""
    while multiprocessing.active_children():
        time.sleep(0.001)


def _cpu_seconds() -> float:
    """CPU time of this process and its finished children [s]."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


if __name__ == "__main__":
    main()
