"""Eye-to-hand hand-eye on real data: the ROS-Industrial ``test_set_charuco`` (16 images, board on the tool).

Default pipeline: ChArUco corners per image -> board PnP (IPPE + LM) -> ``handeye_eye_to_hand`` with the
robot-reported base -> tool poses. Prints the reprojection RMS and the hand-eye consistency.

    .venv/bin/python studies/ical_charuco_handeye.py [DATASET_DIR] [--method shah|li] [--self-calibrate]

The dataset gives pinhole intrinsics without distortion; ``--self-calibrate`` also calibrates
k1 k2 p1 p2 k3 from the same 16 images and repeats the hand-eye with them.

``--splits N`` instead imports the set (``fgcal import ical-charuco``) and runs the hand-eye comparison of
``fgcal compare`` (OpenCV's seven closed forms, each + a reprojection refinement, fgcal staged and graph;
fgcal.report.hand_eye) on N random held-out splits (30 % of the images, split seeds 0..N-1), and prints the
held-out reprojection of fgcal's graph against the best OpenCV closed form + refinement per split
(docs/hand-eye.md).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from fgcal import (  # noqa: E402
    Camera,
    calibrate_charuco,
    charuco_board,
    detect_charuco,
    handeye_eye_to_hand,
    make_transform,
    matrix_from_quat_wxyz,
    solve_pnp,
)

DEFAULT_DIR = Path("/work/shared/datasets/ical-charuco-static/test_set_charuco")
DICTIONARY_BY_ID = {10: "DICT_6X6_250"}
#: a relative difference this small is a tie (the compare report's verdict rule, fgcal.report.hand_eye)
TIE = 1e-3


def load_pose_yaml(path: Path) -> np.ndarray:
    """``poses/N.yaml`` (x y z [m], qx qy qz qw) -> (4, 4) T_base_tool."""
    d = yaml.safe_load(path.read_text())
    R = matrix_from_quat_wxyz([d["qw"], d["qx"], d["qy"], d["qz"]])
    return make_transform(R, [d["x"], d["y"], d["z"]])


def run(dataset_dir: Path, method: str = "shah", self_calibrate: bool = False,
        min_corners: int = 6) -> dict:
    """Run the pipeline; returns a dict of the measured numbers (units in the keys)."""
    cal = yaml.safe_load((dataset_dir / "cal_data.yaml").read_text())
    tf = cal["target_finder"]
    # ROS-I "rows: 7, cols: 5" -> OpenCV CharucoBoard((squares_x=cols, squares_y=rows), ...)
    spec = dict(squares_x=int(tf["cols"]), squares_y=int(tf["rows"]), square_length=float(tf["chessboard_dim"]),
                marker_length=float(tf["aruco_marker_dim"]), dictionary=DICTIONARY_BY_ID[int(tf["dictionary"])])
    board = charuco_board(**spec)
    detector = cv2.aruco.CharucoDetector(board)
    intr = cal["intrinsics"]
    entries = cal["data"]
    images = [cv2.imread(str(dataset_dir / e["image"]), cv2.IMREAD_GRAYSCALE) for e in entries]
    h, w = images[0].shape
    cam_given = Camera(w, h, intr["fx"], intr["fy"], intr["cx"], intr["cy"])

    t0 = time.perf_counter()
    views = [detect_charuco(img, board, detector) for img in images]
    detect_ms = 1e3 * (time.perf_counter() - t0) / len(images)
    T_base_tool_all = np.stack([load_pose_yaml(dataset_dir / e["pose"]) for e in entries])

    out: dict = {"n_images": len(images), "detect_ms_per_image": detect_ms,
                 "corners_per_image": [len(v.corner_ids) for v in views]}
    cameras = {"given": cam_given}
    if self_calibrate:
        ical = calibrate_charuco(images, **spec, min_corners=min_corners)
        cameras["self-calibrated"] = ical.camera
        out["self_calibration"] = {"rms_px": ical.rms_px, "n_images_used": ical.n_images_used,
                                   "fx": ical.camera.fx, "fy": ical.camera.fy, "cx": ical.camera.cx,
                                   "cy": ical.camera.cy, "dist": ical.camera.dist.tolist()}
    for name, cam in cameras.items():
        T_cam_target, keep, rms = [], [], []
        t0 = time.perf_counter()
        for i, v in enumerate(views):
            if len(v.corner_ids) < min_corners:
                continue
            res = solve_pnp(v.points_board, v.corners_px, cam)
            if res.ok:
                T_cam_target.append(res.T_cam_target)
                keep.append(i)
                rms.append(res.rms_px)
        pnp_ms = 1e3 * (time.perf_counter() - t0) / max(len(keep), 1)
        t0 = time.perf_counter()
        T_base_cam, T_tool_target, stats = handeye_eye_to_hand(T_base_tool_all[keep], np.stack(T_cam_target),
                                                               method)
        he_ms = 1e3 * (time.perf_counter() - t0)
        out[name] = {"images_used": keep, "pnp_rms_px": rms, "pnp_ms_per_image": pnp_ms,
                     "handeye_ms": he_ms, "stats": stats, "T_base_cam": T_base_cam,
                     "T_tool_target": T_tool_target}
    return out


def splits_study(dataset_dir: Path, n_splits: int = 5, refine: str = "subpix") -> list[dict]:
    """The hand-eye comparison on ``n_splits`` random held-out splits; one dict of numbers per split."""
    import tempfile
    from dataclasses import replace

    import fgcal
    from fgcal import hand_eye_problem, import_ical_charuco, solve_hand_eye_graph
    from fgcal.experiments import compare_hand_eye

    out = []
    with tempfile.TemporaryDirectory() as tmp:
        ds = fgcal.load_dataset(import_ical_charuco(dataset_dir, Path(tmp) / "ical"))
        for seed in range(n_splits):
            t0 = time.perf_counter()
            comp = compare_hand_eye(ds, refine=refine, split_seed=seed)
            rows = {r.name: r for r in comp.rows}
            # the graph with the reported tool poses held (almost) fixed, intrinsics refined: how much of the
            # gap is the tool-pose freedom (the importer's 1 mm / 1 mrad prior) rather than the intrinsics
            p, _ = hand_eye_problem(ds, refine=refine, split_seed=seed)
            held = solve_hand_eye_graph(replace(p, tool_sigma_m=1e-5, tool_sigma_rad=1e-5), estimate_intrinsics=True)
            # the graph with the 1 mm / 1 mrad tool-pose prior the importer declared before 2026-12-15 (the
            # default graph row now chooses the prior by grouped k-fold CV: the import declares none)
            guess = solve_hand_eye_graph(replace(p, tool_sigma_m=1e-3, tool_sigma_rad=1e-3))
            cv = comp.results["graph"]
            best_cf, best_ref = comp.best("OpenCV closed form"), comp.best("OpenCV + refinement")
            best_ref_k = comp.best("OpenCV + refinement (intrinsics refined)")
            cv_table = cv.tool_pose_prior_cv
            out.append({"split_seed": seed, "n_calibration": comp.info["n_calibration"],
                        "n_validation": comp.info["n_validation"],
                        "graph_px": rows["fgcal graph"].validation_reprojection_px,
                        # the default: the row the CV chose (declared camera or intrinsics refined)
                        "default_px": cv.validation.reprojection_rms_px,
                        "default_intrinsics": "refined intrinsics" if cv.options.get("estimate_intrinsics")
                        else "declared camera",
                        # fgcal solve's default (outlier stages): its own row only when they left something out
                        "solve_px": rows["fgcal graph, outlier stages"].validation_reprojection_px
                        if "fgcal graph, outlier stages" in rows else cv.validation.reprojection_rms_px,
                        "cv_sigma": float("nan") if cv_table is None else cv_table.chosen,
                        "cv_mean_px": [] if cv_table is None else cv_table.mean_px.tolist(),
                        "guess_px": guess.validation.reprojection_rms_px,
                        "staged_px": rows["fgcal staged"].validation_reprojection_px,
                        "graph_intrinsics_px": rows["fgcal graph, intrinsics refined"].validation_reprojection_px
                        if "fgcal graph, intrinsics refined" in rows else float("nan"),
                        "best_closed_form": best_cf.name, "best_closed_form_px": best_cf.validation_reprojection_px,
                        "best_refined": best_ref.name, "best_refined_px": best_ref.validation_reprojection_px,
                        "best_refined_intrinsics_px": best_ref_k.validation_reprojection_px
                        if best_ref_k is not None else float("nan"),
                        "graph_held_intrinsics_px": held.validation.reprojection_rms_px,
                        "graph_dP_mm": rows["fgcal graph"].validation.get("position_mean_mm", float("nan")),
                        "guess_dP_mm": _or_nan(guess.validation.position_mean_mm),
                        "best_refined_dP_mm": best_ref.validation.get("position_mean_mm", float("nan")),
                        "verdict": comp.verdict(), "seconds": time.perf_counter() - t0})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", nargs="?", type=Path, default=DEFAULT_DIR,
                    help="test_set_charuco folder (default: %(default)s)")
    ap.add_argument("--method", choices=["shah", "li"], default="shah",
                    help="closed-form hand-eye initialisation (default: %(default)s)")
    ap.add_argument("--self-calibrate", action="store_true",
                    help="also calibrate intrinsics with distortion from the same images")
    ap.add_argument("--splits", type=int, default=0, metavar="N",
                    help="run the fgcal compare hand-eye comparison on N random held-out splits instead")
    ap.add_argument("--refine", default="subpix", help="corner refinement for --splits (default: %(default)s)")
    args = ap.parse_args(argv)
    if not (args.dataset / "cal_data.yaml").exists():
        print(f"skipped: {args.dataset} (cal_data.yaml) not found")
        return 0
    if args.splits:
        rows = splits_study(args.dataset, args.splits, args.refine)
        print("| split seed | cal / val | fgcal graph (default: CV prior, chosen σ) [px] | graph, 1 mm / 1 mrad "
              "prior [px] | fgcal staged [px] | best closed form [px] | best closed form + refinement [px] | "
              "graph, intrinsics refined [px] | same, tool poses held (1e-5 prior) [px] | best closed form + "
              "refinement, intrinsics refined [px] | ΔP graph / 1 mm prior / best refined [mm] | fgcal solve "
              "default (outlier stages) [px] | s |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['split_seed']} | {r['n_calibration']} / {r['n_validation']} | {r['graph_px']:.3f} "
                  f"({r['cv_sigma']:.0e}) | {r['guess_px']:.3f} | {r['staged_px']:.3f} | "
                  f"{r['best_closed_form']} {r['best_closed_form_px']:.3f} | {r['best_refined']} "
                  f"{r['best_refined_px']:.3f} | {r['graph_intrinsics_px']:.3f} | "
                  f"{r['graph_held_intrinsics_px']:.3f} | "
                  f"{r['best_refined_intrinsics_px']:.3f} | {r['graph_dP_mm']:.2f} / {r['guess_dP_mm']:.2f} / "
                  f"{r['best_refined_dP_mm']:.2f} | {r['solve_px']:.3f} | {r['seconds']:.0f} |")
        for r in rows:
            print(f"split {r['split_seed']}: {r['verdict']}; CV mean px per σ: "
                  f"{', '.join(f'{v:.3f}' for v in r['cv_mean_px'])}")
        for r in rows:
            print(f"split {r['split_seed']}: default ({r['default_intrinsics']}) {r['default_px']:.3f} px")
        for key, name in (("default_px", "fgcal graph (default, intrinsics by CV)"),
                          ("graph_px", "fgcal graph (declared camera)"),
                          ("guess_px", "fgcal graph, 1 mm / 1 mrad prior")):
            wins = sum(r[key] <= r["best_refined_px"] * (1 + TIE) for r in rows)
            print(f"{name} <= best OpenCV closed form + refinement (ties within {TIE:.1%}) on {wins} of "
                  f"{len(rows)} splits")
        wins = sum(r["default_px"] <= r["best_refined_intrinsics_px"] * (1 + TIE) for r in rows)
        print(f"fgcal graph (default) <= best OpenCV closed form + refinement with intrinsics refined on {wins} of "
              f"{len(rows)} splits")
        return 0
    out = run(args.dataset, args.method, args.self_calibrate)
    print(f"{out['n_images']} images, ChArUco corners per image: {out['corners_per_image']}")
    print(f"detection: {out['detect_ms_per_image']:.1f} ms/image")
    if "self_calibration" in out:
        sc = out["self_calibration"]
        print(f"self-calibration: RMS {sc['rms_px']:.3f} px on {sc['n_images_used']} images, "
              f"fx {sc['fx']:.1f} fy {sc['fy']:.1f} cx {sc['cx']:.1f} cy {sc['cy']:.1f}, "
              f"dist {np.round(sc['dist'], 4).tolist()}")
    np.set_printoptions(precision=5, suppress=True)
    for name in ("given", "self-calibrated"):
        if name not in out:
            continue
        r = out[name]
        s = r["stats"]
        rms = np.asarray(r["pnp_rms_px"])
        print(f"[{name} intrinsics] {len(r['images_used'])} images used; PnP RMS mean {rms.mean():.3f} px, "
              f"max {rms.max():.3f} px ({r['pnp_ms_per_image']:.2f} ms/image)")
        print(f"  hand-eye ({r['handeye_ms']:.0f} ms): {s.summary()}")
        print(f"  closed form only: position mean {s.initial_position_error_mm.mean():.3f} / max "
              f"{s.initial_position_error_mm.max():.3f} mm, rotation mean {s.initial_rotation_deg.mean():.4f} "
              f"/ max {s.initial_rotation_deg.max():.4f} deg")
        print(f"  per-pose position error [mm]: {np.round(s.position_error_mm, 2).tolist()}")
        print(f"  T_base_cam:\n{r['T_base_cam']}\n  T_tool_target:\n{r['T_tool_target']}")
    return 0



def _or_nan(v: float | None) -> float:
    return float("nan") if v is None else v


if __name__ == "__main__":
    raise SystemExit(main())
