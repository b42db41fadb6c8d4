"""Lens models on rendered calibration images: each true lens (pinhole-radtan, rational, fisheye) rendered as
ChArUco views over the whole 1280x720 field (``calibration_coverage: field``), the corners detected as fgcal does,
then every model fitted and cross-validated (docs/vision.md "Camera models").

Per true lens: the detected corners' RMS against the renderer's truth (the render's noise level), each model's
fit RMS, its mean held-out RMS of the grouped 5-fold CV (:func:`fgcal.solvers.camera.lens_model_selection.
select_lens_model`), the model ``--camera-model auto`` chooses and whether the default pinhole-radtan would be
refused (:meth:`~fgcal.solvers.camera.lens_model_selection.LensSelection.misfit`).

    .venv/bin/python studies/study_lens_models.py [--images 20]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fgcal import (  # noqa: E402
    FISHEYE,
    RADTAN,
    RATIONAL,
    Camera,
    CharucoBoardSpec,
    RenderSettings,
    calibration_board_poses,
    fit_intrinsics,
    observe_board,
    render_board,
)
from fgcal.experiments import select_lens_model  # noqa: E402
from tools._machine import machine_line  # noqa: E402

CAMERAS = {
    RADTAN: Camera(1280, 720, 950.0, 950.0, 640.0, 360.0, np.array([0.0497, -0.1873, 0.0005, -0.0003, -0.0026])),
    RATIONAL: Camera(1280, 720, 700.0, 705.0, 642.0, 361.0, np.array([2.0, 0.5, 4e-4, -2e-4, 0.01, 2.3, 1.0, 0.1]),
                     RATIONAL),
    FISHEYE: Camera(1280, 720, 480.0, 481.0, 640.5, 359.5, np.array([0.05, -0.02, 0.004, -0.001]), FISHEYE),
}
BOARD = CharucoBoardSpec.from_dict({"type": "charuco", "squares_x": 7, "squares_y": 5, "square_length": 0.06,
                                    "marker_length": 0.045, "dictionary": "DICT_5X5_100"})


def study(name: str, cam: Camera, n: int) -> list[str]:
    t0 = time.perf_counter()
    images, truth = [], []
    for k, T in enumerate(calibration_board_poses(cam, BOARD, np.random.default_rng(0), n, "field")):
        img, _, info = render_board(cam, BOARD, T, k, RenderSettings(), return_info=True)
        images.append(img)
        truth.append(info.board_corners_px)
    obs = observe_board(images, BOARD)
    err = np.concatenate([np.linalg.norm(px[:, None] - np.array(list(truth[i].values()))[None], axis=-1).min(axis=1)
                          for i, px in zip(obs.used, obs.points_px, strict=True)])
    t1 = time.perf_counter()
    sel = select_lens_model(obs)
    t2 = time.perf_counter()
    fits = {m: fit_intrinsics(obs.points_board, obs.points_px, obs.size, m).rms_px for m in sel.models}
    rows = []
    for i, m in enumerate(sel.models):
        worst = float(np.max(sel.images_px[i]))
        rows.append(f"| {name} | {m} | {fits[m]:.3f} | {sel.mean_px[i]:.3f} | {worst:.3f} |")
    rows.append(f"| {name} | → auto: **{sel.chosen}**; default radtan "
                f"{'refused' if sel.misfit(RADTAN) else 'kept'} | corners vs truth {np.sqrt(np.mean(err ** 2)):.3f} "
                f"px ({len(obs.used)} images, {sum(len(p) for p in obs.points_px)} corners) | CV {t2 - t1:.1f} s | "
                f"render + detect {t1 - t0:.1f} s |")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=20)
    args = ap.parse_args()
    print(machine_line(), f"load average {os.getloadavg()[0]:.2f}")
    print("| true lens | fitted model | fit RMS [px] | held-out RMS, mean [px] | held-out, worst image [px] |")
    print("|---|---|---|---|---|")
    for name, cam in CAMERAS.items():
        for row in study(name, cam, args.images):
            print(row, flush=True)


if __name__ == "__main__":
    main()
