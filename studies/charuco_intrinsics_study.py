"""Board intrinsics from a ChArUco board's saddle corners alone, both kinds, and ``auto``'s CV choice (issue 25).

    .venv/bin/python studies/charuco_intrinsics_study.py [--gammas 1 2.2] [--seeds 0 1 2] [--n-images 15]
    .venv/bin/python studies/charuco_intrinsics_study.py --real ../shared/datasets/ical-charuco-static

Renders: ``--n-images`` views of a 7 x 5 ChArUco board (30 / 22 mm, DICT_5X5_100) by a 640 x 480 camera with
distortion (tests/scenes.py's ``board_views``), with a linear or gamma camera response (not declared to the
detector, as on a real camera); per render one row: the intrinsics' error against the rendered camera (fx, cx [px]),
the saddle-corner RMS of each fit against OpenCV's calibrateCamera on the same saddle corners, the marker-corner
scale, the noise groups, and ``auto``'s CV (left-out saddle-corner RMS of ``corners`` / ``both``, the choice).
``--real``: the same on the real ChArUco set's 16 images (no truth: the RMS ratios and the CV). Times: the
features' part (the marker corners, the joint fit, auto's CV) beyond the saddle calibration. docs/targets.md
"Board intrinsics with both kinds" has the measured tables.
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

from fgcal import Camera, CharucoBoardSpec  # noqa: E402
from fgcal.experiments import calibrate_board_features  # noqa: E402
from tests.scenes import BOARD_VIEW_CAMERA, board_views  # noqa: E402

CAM = BOARD_VIEW_CAMERA


def views(board: CharucoBoardSpec, n: int, seed: int, gamma: float) -> list[np.ndarray]:
    return board_views(board, n, seed, gamma)


def row(images: list, board_args: tuple, truth: Camera | None) -> dict:
    out: dict = {}
    for feat in ("both", "auto"):
        board = CharucoBoardSpec(*board_args, features=feat)
        t0 = time.perf_counter()
        saddle = calibrate_board_features(images, CharucoBoardSpec(*board_args, features="corners"))
        t1 = time.perf_counter()
        res = calibrate_board_features(images, board)
        out[feat] = {"s": time.perf_counter() - t1 - (t1 - t0), "saddle_s": t1 - t0, "res": res}
    both, auto = out["both"]["res"], out["auto"]["res"]
    cv = auto.features["cv"]
    d = {"ratio": both.rms_px / saddle.rms_px, "rms_saddle": saddle.rms_px, "rms_both": both.rms_px,
         "scale": both.features["scale_percent"], "scale_sigma": 100 * both.features["scale_sigma"],
         "levels": both.features["sigma"], "rms": both.features["rms_px"], "n": both.features["n"],
         "cv": cv.get("mean_px"), "se": max(cv.get("se_px", [0.0])), "chosen": cv["chosen"],
         "t_both": out["both"]["s"], "t_auto": out["auto"]["s"], "t_saddle": out["auto"]["saddle_s"]}
    if truth is not None:
        d["err_saddle"] = saddle.camera.intrinsics[:4] - truth.intrinsics[:4]
        d["err_both"] = both.camera.intrinsics[:4] - truth.intrinsics[:4]
        d["std_saddle"], d["std_both"] = saddle.std_intrinsics[:4], both.std_intrinsics[:4]
    return d


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gammas", type=float, nargs="+", default=[1.0, 2.2])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--n-images", type=int, default=15)
    ap.add_argument("--real", type=Path, default=None, help="the ical-charuco-static folder")
    a = ap.parse_args(argv)
    if a.real is not None:
        images = sorted((a.real / "test_set_charuco" / "images").glob("*.png"))
        d = row(images, (5, 7, 0.036195, 0.018256, "DICT_6X6_250"), None)
        print(f"real set: {d}")
        return 0
    print("| render | fx / cx error saddle [px] (sd) | fx / cx error both [px] (sd) | saddle RMS both / OpenCV | s [%] "
          "| levels saddle [px] / edge / subpix [x model] | CV corners / both [px] (SE) | auto chose | time both / "
          "auto / saddle [s] |")
    for gamma in a.gammas:
        for seed in a.seeds:
            board_args = (7, 5, 0.03, 0.022, "DICT_5X5_100")
            d = row(views(CharucoBoardSpec(*board_args), a.n_images, seed, gamma), board_args, CAM)
            es, eb, ss, sb = d["err_saddle"], d["err_both"], d["std_saddle"], d["std_both"]
            lv = d["levels"]
            print(f"| γ {gamma:g}, seed {seed} | {es[0]:+.2f} / {es[2]:+.2f} ({ss[0]:.2f} / {ss[2]:.2f}) | "
                  f"{eb[0]:+.2f} / {eb[2]:+.2f} ({sb[0]:.2f} / {sb[2]:.2f}) | {d['ratio']:.3f} | "
                  f"{d['scale']:+.2f} ± {d['scale_sigma']:.2f} | {lv['corners']:.3f} / {lv['corners_edge']:.2f} / "
                  f"{lv['corners_subpix']:.2f} | {d['cv'][0]:.4f} / {d['cv'][1]:.4f} ({d['se']:.4f}) | {d['chosen']} | "
                  f"{d['t_both']:.1f} / {d['t_auto']:.1f} / {d['t_saddle']:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
