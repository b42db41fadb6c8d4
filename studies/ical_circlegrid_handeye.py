"""The real ROS-Industrial circle-grid set (wrist camera, 10 x 10 modified circle grid) through fgcal, scored as the
source project scores its own solver, on held-out images.

Imports ``../shared/datasets/ical-circlegrid-10x10`` (``fgcal import ical-circlegrid``), then for split seeds
0..4 (30 % of the images held out) solves staged, graph with the nominal intrinsics and graph with
``estimate_intrinsics``, for circle centres with the perspective bias removed (``conic``, the default) and without
(``blob``), and prints per variant (mean over the splits):

- held-out reprojection through the robot-reported poses: fgcal's RMS (of the residual vectors' lengths), the
  per-axis RMS, and the source project's measure sqrt(cost / residuals) with Ceres' cost ½ Σ r² (= the
  per-axis RMS / √2; its unit test asks < 1.5 px, in-sample);
- camera -> target through the calibration against each image's own PnP (same intrinsics), in the source's
  target frame (origin at the origin dot): mean position [mm] and angle [deg] difference, held out and
  in-sample (the source's test: < 20 mm / 3° on average, in-sample).

    .venv/bin/python studies/ical_circlegrid_handeye.py [--source ../shared/datasets/ical-circlegrid-10x10]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from fgcal import (  # noqa: E402
    check_hand_eye_options,
    hand_eye_problem,
    hand_eye_reprojection,  # noqa: E402
    import_ical_circlegrid,
    load_dataset,
    log_so3,
    pnp_per_image,
    rosi_from_board,
    solve_hand_eye_problem,
)
from tools._machine import machine_line  # noqa: E402

VARIANTS = {"staged": ("staged", {}), "graph": ("graph", {}),
            "graph, intrinsics estimated": ("graph", {"estimate_intrinsics": True})}


def camera_target_errors(p, res, images: np.ndarray, T_rosi_board: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """Per image: |t| [mm] and angle [deg] between camera -> target through the calibration and the image's PnP
    (the result's intrinsics), both in the source's target frame."""
    X = res.transforms
    T_tool_cam, T_base_target = X["T_tool_cam"], X["T_base_target"]
    names = [p.image_names[i] for i in images]
    T_pnp, used, _ = pnp_per_image(names, [p.marker_ids[i] for i in images], [p.corners_px[i] for i in images],
                                   p.marker_map, res.camera, [])
    inv_rosi = np.linalg.inv(T_rosi_board)
    dp, dr = [], []
    for T_ct, k in zip(T_pnp, used, strict=True):
        i = images[k]
        chain = np.linalg.inv(p.T_base_tool[i] @ T_tool_cam) @ T_base_target @ inv_rosi
        pnp = T_ct @ inv_rosi
        dp.append(1e3 * np.linalg.norm(chain[:3, 3] - pnp[:3, 3]))
        dr.append(np.degrees(np.linalg.norm(log_so3(chain[:3, :3].T @ pnp[:3, :3]))))
    return np.array(dp), np.array(dr)


def scores(p, res, T_rosi_board: np.ndarray) -> dict:  # noqa: ANN001
    X_b, X_t = res.transforms["T_base_target"], res.transforms["T_tool_cam"]
    out = {}
    for split, images in (("held out", p.indices(calibration=False)), ("in-sample", p.indices(calibration=True))):
        r = hand_eye_reprojection(p, X_b, X_t, images, res.camera, res.marker_map)
        comp = np.concatenate([r.du, r.dv])
        dp, dr = camera_target_errors(p, res, images, T_rosi_board)
        out[split] = {"rms_px": float(np.sqrt(np.mean(r.du**2 + r.dv**2))),
                      "axis_px": float(np.sqrt(np.mean(comp**2))),
                      "rosi_px": float(np.sqrt(0.5 * np.mean(comp**2))),
                      "dp_mm": float(dp.mean()), "dr_deg": float(dr.mean())}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", default=str(REPO.parent / "shared" / "datasets" / "ical-circlegrid-10x10"))
    ap.add_argument("--seeds", type=int, default=5, help="split seeds 0..N-1")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        ds0 = load_dataset(import_ical_circlegrid(args.source, Path(tmp) / "ds"))
        T_rosi_board = rosi_from_board(ds0.target)
        print(f"# {args.source}: {len(ds0.samples)} images; {machine_line()}")
        print("| centres | variant | held-out RMS [px] (fgcal / per axis / source's) | held-out camera->target vs PnP "
              "[mm / deg] | in-sample source's RMS [px] | in-sample camera->target vs PnP [mm / deg] |")
        print("|---|---|---|---|---|---|")
        for centres in ("conic", "blob"):
            ds = replace(ds0, detection={"circle_centres": centres})
            for name, (method, opts) in VARIANTS.items():
                runs = []
                for seed in range(args.seeds):
                    p, _ = hand_eye_problem(ds, split_seed=seed)
                    res = solve_hand_eye_problem(p, method, check_hand_eye_options(dict(opts)))
                    runs.append(scores(p, res, T_rosi_board))
                h = {k: np.mean([r["held out"][k] for r in runs]) for k in runs[0]["held out"]}
                s = {k: np.mean([r["in-sample"][k] for r in runs]) for k in runs[0]["in-sample"]}
                print(f"| {centres} | {name} | {h['rms_px']:.3f} / {h['axis_px']:.3f} / {h['rosi_px']:.3f} | "
                      f"{h['dp_mm']:.1f} / {h['dr_deg']:.2f} | {s['rosi_px']:.3f} | {s['dp_mm']:.1f} / "
                      f"{s['dr_deg']:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
