"""Corner-quality report: bias (marker scale, centre) and noise of every corner refinement method.

Usage: .venv/bin/python studies/corner_quality.py [--images 100] [--seed 0] [--methods edge,subpix,...]
                                               [--charuco-dir DIR] [--no-render] [--no-charuco]

1. Renders default scenes (1280x720, f = 950 px, mild distortion, default RenderSettings; half the images
   the paper's RAM with 40 mm markers at 0.5-1.2 m, half a 90 mm cube with 75 mm markers at 0.8-1.6 m;
   random orientations, seeded), detects them with each method and prints tables against the rendered
   truth: overall (facing < 70°), per view-angle bin and per marker-size bin, plus time per marker and the
   fitted noise model (fgcal.vision.corner_quality.fit_noise_model).
2. On the real ROS-I ChArUco images (16 images, 1600x1200, DICT_6X6_250, 5 x 7 squares of 36.195 mm,
   18.256 mm markers, intrinsics from cal_data.yaml, no distortion given) measures the ArUco marker corners
   against the projection from the saddle-corner board pose (PnP) and from local saddle homographies.
RenderSettings.max_view_angle_rad is raised to 89.9° so that the > 70° bin is measured (the images are
the same; only the renderer's visibility report changes).
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
from pathlib import Path

import cv2
import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from fgcal import (  # noqa: E402
    REFINE_METHODS,
    Camera,
    CharucoBoardSpec,
    RenderSettings,
    cube_target,
    default_camera,
    exp_so3,
    make_transform,
    render_marker_map,
    rhombicuboctahedron_target,
)
from fgcal.experiments import corner_quality  # noqa: E402
from tools._machine import cpu_model  # noqa: E402

CHARUCO_DIR = Path("/work/shared/datasets/ical-charuco-static/test_set_charuco")
COLUMNS = ["n_markers", "ok_pct", "rms_px", "scale_pct", "scale_std_pct", "centre_bias_px", "noise_px"]


def default_scenes(n_images: int = 100, seed: int = 0) -> dict[str, tuple[str, list, Camera]]:
    """name -> (dictionary, [(image, visible, info)], camera) for the RAM and cube scenes."""
    camera = default_camera([-0.12, 0.05, 0.0005, -0.0003, 0.0])
    settings = RenderSettings(max_view_angle_rad=float(np.deg2rad(89.9)))
    targets = {"RAM 40 mm markers, 0.5-1.2 m": (rhombicuboctahedron_target(0.04, 0.05), (0.5, 1.2)),
               "cube 75 mm markers, 0.8-1.6 m": (cube_target(0.075, 0.09), (0.8, 1.6))}
    out = {}
    for j, (name, (target, z_range)) in enumerate(targets.items()):
        rng = np.random.default_rng(seed + 1000 * j)
        samples = []
        for k in range(n_images // len(targets)):
            t = [rng.uniform(-0.25, 0.25), rng.uniform(-0.12, 0.12), rng.uniform(*z_range)]
            T = make_transform(exp_so3(rng.normal(size=3)), t)
            samples.append(render_marker_map(camera, target, T, rng=seed + 1000 * j + k, settings=settings,
                                             return_info=True))
        out[name] = (target.dictionary, samples, camera)
    return out


def merge(parts: list[corner_quality.CornerErrors]) -> corner_quality.CornerErrors:
    """Concatenate the rows of several corner_quality.CornerErrors of one method (image indices offset per part)."""
    off, cat = 0, {}
    fields = ["image_index", "marker_id", "view_angle_rad", "side_px", "detected", "ok", "errors_px", "scale",
              "centre_shift_px", "residual_px"]
    for f in fields:
        cat[f] = []
    for p in parts:
        for f in fields:
            cat[f].append(getattr(p, f) + off if f == "image_index" else getattr(p, f))
        off += int(p.image_index.max()) + 1 if len(p.image_index) else 0
    return corner_quality.CornerErrors(parts[0].method, *(np.concatenate(cat[f]) for f in fields),
                        reasons=[r for p in parts for r in p.reasons], seconds=sum(p.seconds for p in parts),
                        n_detections=sum(p.n_detections for p in parts))


def report_renders(n_images: int, seed: int, methods: list[str]) -> dict[str, corner_quality.CornerErrors]:
    scenes = default_scenes(n_images, seed)
    per_method: dict[str, list[corner_quality.CornerErrors]] = {m: [] for m in methods}
    for name, (dictionary, samples, camera) in scenes.items():
        res = corner_quality.measure_renders(samples, dictionary, methods, camera)
        for m in methods:
            per_method[m].append(res[m])
        print(f"{name}: {len(samples)} images, {len(res[methods[0]].marker_id)} visible markers (facing < 90°)")
    merged = {m: merge(v) for m, v in per_method.items()}
    facing = np.deg2rad(70.0)
    print("\n### Rendered, overall (markers facing < 70°; error statistics over accepted markers)\n")
    rows = []
    for m, e in merged.items():
        r = corner_quality.summarize(e.select(e.view_angle_rad < facing))[0]
        r["bin"] = m
        r["ms_per_marker"] = 1e3 * e.seconds / max(e.n_detections, 1)
        rows.append(r)
    print(corner_quality.format_table(rows, COLUMNS + ["ms_per_marker"], first="bin"))
    for by in ("angle", "size"):
        print(f"\n### Rendered, per {'view angle' if by == 'angle' else 'marker side (facing < 70°)'}\n")
        for m, e in merged.items():
            sub = e if by == "angle" else e.select(e.view_angle_rad < facing)
            print(f"**{m}**\n")
            print(corner_quality.format_table(corner_quality.summarize(sub, by), COLUMNS))
            print()
    print("### Noise model fits (a [px], p, q) of sigma = a (side/60)^-p / cos(angle)^q, facing < 70°\n")
    for m, e in merged.items():
        try:
            fit = corner_quality.fit_noise_model(e, corner_quality.DEFAULT_MAX_VIEW_ANGLE_RAD)
            print(f"- {m}: {tuple(round(v, 3) for v in fit)}")
        except Exception as exc:  # noqa: BLE001 - report and go on
            print(f"- {m}: not fitted ({exc})")
    skipped: dict[str, int] = {}
    e = merged.get("edge")
    if e is not None:
        for r, d, a in zip(e.reasons, e.detected, e.view_angle_rad, strict=True):
            if d and r != "ok" and a < facing:
                key = r.split(":")[0]
                skipped[key] = skipped.get(key, 0) + 1
        print(f"\nedge: skipped detections facing < 70° by reason: {skipped}")
    return merged


def load_charuco(folder: Path) -> tuple[list[np.ndarray], CharucoBoardSpec, Camera]:
    cal = yaml.safe_load((folder / "cal_data.yaml").read_text())
    tf = cal["target_finder"]
    # ROS-I "rows: 7, cols: 5" -> OpenCV CharucoBoard((squares_x=cols, squares_y=rows), ...)
    spec = CharucoBoardSpec(int(tf["cols"]), int(tf["rows"]), float(tf["chessboard_dim"]),
                            float(tf["aruco_marker_dim"]), "DICT_6X6_250")
    images = [cv2.imread(str(folder / e["image"]), cv2.IMREAD_GRAYSCALE) for e in cal["data"]]
    h, w = images[0].shape
    intr = cal["intrinsics"]
    return images, spec, Camera(w, h, intr["fx"], intr["fy"], intr["cx"], intr["cy"])


def report_charuco(folder: Path, methods: list[str]) -> None:
    if not (folder / "cal_data.yaml").exists():
        print(f"\nskipped real ChArUco: {folder} not found")
        return
    images, spec, camera = load_charuco(folder)
    for reference in ("pnp", "local"):
        res = corner_quality.measure_charuco(images, spec, camera, methods, reference=reference)
        label = {"pnp": "board pose from the saddle corners (PnP, given intrinsics, no distortion)",
                 "local": "homography of the saddle corners within 1.6 squares of each marker"}[reference]
        print(f"\n### Real ChArUco ({len(images)} images), reference: {label}\n")
        rows = []
        common = np.logical_and.reduce([e.ok for e in res.values()])
        for m, e in res.items():
            r = corner_quality.summarize(e)[0]
            r["bin"] = m
            r["scale_common_pct"] = 100.0 * float(e.scale[common].mean()) if common.any() else np.nan
            r["mean_side_px"] = float(np.mean(e.side_px)) if len(e.side_px) else np.nan
            r["mean_angle_deg"] = float(np.degrees(np.mean(e.view_angle_rad))) if len(e.side_px) else np.nan
            r["ms_per_marker"] = 1e3 * e.seconds / max(e.n_detections, 1)
            rows.append(r)
        print(corner_quality.format_table(
            rows, COLUMNS + ["scale_common_pct", "mean_side_px", "mean_angle_deg", "ms_per_marker"], first="bin"))
        print(f"\nscale_common_pct: mean scale over the {int(common.sum())} markers every method accepted")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=100, help="rendered images in total (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    ap.add_argument("--methods", default=",".join(REFINE_METHODS),
                    help="comma-separated refinement methods (default: %(default)s)")
    ap.add_argument("--charuco-dir", type=Path, default=CHARUCO_DIR, help="test_set_charuco folder")
    ap.add_argument("--no-render", action="store_true", help="skip the rendered scenes")
    ap.add_argument("--no-charuco", action="store_true", help="skip the real ChArUco images")
    args = ap.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    print(f"machine: {cpu_model()}, nproc {os.cpu_count()}, cv2 threads {cv2.getNumThreads()}, OpenCV "
          f"{cv2.__version__}, numpy {np.__version__}, {datetime.datetime.now().isoformat(timespec='minutes')}")
    if not args.no_render:
        report_renders(args.images, args.seed, methods)
    if not args.no_charuco:
        report_charuco(args.charuco_dir, methods)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
