"""Corner accuracy on rendered boards against the renderer's truth: saddle corners vs ArUco marker corners.

Renders a ChArUco board and a chessboard at random poses (``fgcal.sim.render.render_board``, default
RenderSettings: blur, noise, illumination) and measures, per feature type and refinement, the per-axis RMS
error against the true pixels and (markers) the mean marker scale error [%] — the bias that matters for
calibration (docs/corner-accuracy.md).

    .venv/bin/python studies/board_corner_accuracy.py [--images 40] [--seed 0]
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
    CharucoBoardSpec,
    ChessboardSpec,
    EdgeRefineOptions,
    default_camera,
    detect_board,
    detect_markers,
    exp_so3,
    make_detector,
    make_transform,
    refine_corners_edge,
    render_board,
)
from tools._machine import cpu_model  # noqa: E402

DIST = np.array([-0.12, 0.05, 5e-4, -3e-4, 0.0])


def random_pose(rng: np.random.Generator, board, max_tilt_deg: float) -> np.ndarray:
    """T_cam_board: board centred near the optical axis at 0.45-0.8 m, printed side towards the camera."""
    w, h = board.size_m
    tilt = np.radians(rng.uniform(0, max_tilt_deg))
    axis = rng.normal(size=2)
    axis = np.r_[axis / np.linalg.norm(axis), 0.0]
    R = exp_so3(axis * tilt) @ exp_so3([0, 0, rng.uniform(-0.4, 0.4)])
    centre = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.04, 0.04), rng.uniform(0.45, 0.8)])
    return make_transform(R, centre - R @ np.array([w / 2, h / 2, 0.0]))


def _saddle_errors(img: np.ndarray, board, info, out: list) -> None:  # noqa: ANN001
    """Append detected - true (2,) of every saddle corner the renderer saw."""
    found = detect_board(img, board)
    for i, c in zip(found.ids, found.corners_px[:, 0], strict=True):
        if int(i) in info.board_corners_px:
            out.append(c - info.board_corners_px[int(i)])


def _scale_pct(det: np.ndarray, true: np.ndarray) -> float:
    sd = np.linalg.norm(det - det.mean(0), axis=1).mean()
    st = np.linalg.norm(true - true.mean(0), axis=1).mean()
    return 100 * (sd / st - 1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-tilt-deg", type=float, default=60.0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    cam = default_camera(DIST)
    charuco = CharucoBoardSpec(7, 5, 0.04, 0.03, "DICT_4X4_50")
    chess = ChessboardSpec(9, 6, 0.03)
    det_sub = make_detector(charuco.dictionary, "subpix")
    err: dict[str, list[np.ndarray]] = {k: [] for k in ("charuco saddle", "chessboard saddle", "marker subpix",
                                                         "marker edge (+subpix fallback)", "marker edge only")}
    scale: dict[str, list[float]] = {"marker subpix": [], "marker edge (+subpix fallback)": [], "marker edge only": []}
    n_fb = n_mk = 0
    for _ in range(args.images):
        T = random_pose(rng, charuco, args.max_tilt_deg)
        img, visible, info = render_board(cam, charuco, T, rng, return_info=True)
        _saddle_errors(img, charuco, info, err["charuco saddle"])
        mids, mc = detect_markers(img, det_sub)
        keep = np.isin(mids, list(visible))
        mids, mc = mids[keep], mc[keep]
        if len(mids):
            edge, ok, _ = refine_corners_edge(img, mc, cam, EdgeRefineOptions(n_cells=6))
            both = np.where(ok[:, None, None], edge, mc)
            n_fb += int((~ok).sum())
            n_mk += len(mids)
            for k, i in enumerate(mids):
                t = visible[int(i)]
                for name, c in (("marker subpix", mc[k]), ("marker edge (+subpix fallback)", both[k])):
                    err[name].append(c - t)
                    scale[name].append(_scale_pct(c, t))
                if ok[k]:
                    err["marker edge only"].append(edge[k] - t)
                    scale["marker edge only"].append(_scale_pct(edge[k], t))
        T = random_pose(rng, chess, args.max_tilt_deg)
        img, _, info = render_board(cam, chess, T, rng, return_info=True)
        _saddle_errors(img, chess, info, err["chessboard saddle"])
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    print(f"# {args.images} renders per board, tilt <= {args.max_tilt_deg:g} deg, 0.45-0.8 m, f = 950 px; "
          f"{cpu_model()}; {when}")
    print("| features | points | RMS per axis [px] | max [px] | mean marker scale [%] |")
    print("|---|---|---|---|---|")
    for name, e in err.items():
        if not e:
            continue
        e = np.concatenate([np.reshape(x, (-1, 2)) for x in e])
        rms = np.sqrt(np.mean(e**2, axis=0))
        sc = f"{np.mean(scale[name]):+.3f}" if name in scale else "-"
        print(f"| {name} | {len(e)} | {rms[0]:.3f} / {rms[1]:.3f} | {np.abs(e).max():.2f} | {sc} |")
    print(f"edge fit failed (subpix kept) for {n_fb} of {n_mk} markers")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
