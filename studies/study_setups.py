"""Study: both camera setups with board targets on rendered images, staged and graph against the Cramér–Rao bound.

Configs (configs/sim/): ``eye_in_hand_chessboard`` and ``eye_in_hand_charuco`` (camera on the UR5's flange, the
board fixed in the cell) and ``eye_to_hand_charuco`` (board on the flange, fixed camera); 70 calibration + 30
validation configurations each, rendered with the default noise, detected with fgcal's default refinement for
the target, solved by ``fgcal.solve`` with either method. Reported: validation ΔP / ΔR against truth
(eqs. 37–38), the graph's ΔP expected at the bound (twists drawn from the CRB, scored the same way) and the ratio
graph / CRB at the dataset's corner sigma (noise.pixel_sigma, 0.3 px for rendered images); then a second graph
solve at the corner sigma the first fit left (every corner's sigma scaled by the RMS of its whitened residuals,
a variance-component re-estimate from the data) and the bound at that sigma; and the normalised error RMS of the
first pass (z = δ / σ_CRB; 1 = efficient).

    .venv/bin/python studies/study_setups.py --seeds 0 --out docs/studies/study-setups.md
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import fgcal  # noqa: E402
from fgcal import (  # noqa: E402
    GraphOptions,
    load_sim_config,
    simulate,
)
from fgcal.experiments import crb_covariance, crb_ratio, crb_validation_error  # noqa: E402
from tools._machine import cpu_model  # noqa: E402

CONFIGS = ("eye_in_hand_chessboard", "eye_in_hand_charuco", "eye_to_hand_charuco")


def _prepare(ds):  # noqa: ANN001, ANN202 - the problem with truth, whichever module holds prepare()
    try:
        from fgcal import prepare
    except ImportError:
        from fgcal import prepare
    return prepare(ds, workers=2)


def _scores(res, t0: float) -> dict:  # noqa: ANN001 - a CalibrationResult
    v = res.camera_evaluation.vs_truth
    return {"dP_mm": v.position_mean_mm, "dR_deg": v.orientation_mean_deg, "converged": bool(res.converged),
            "setup": res.setup.name, "seconds": time.perf_counter() - t0}


def run(config: str, seed: int, tmp: Path, n_cal: int, n_val: int) -> dict:
    ds_dir = tmp / f"{config}-{seed}"
    t0 = time.perf_counter()
    cfg = load_sim_config(REPO / "configs" / "sim" / f"{config}.yaml",
                          {"seed": seed, "n_calibration": n_cal, "n_validation": n_val})
    simulate(cfg, ds_dir, workers=2)
    ds = fgcal.load_dataset(ds_dir)
    row = {"config": config, "seed": seed, "setup": ds.setup.name, "target": ds.target.to_dict()["type"],
           "simulate_s": time.perf_counter() - t0}
    problem, info = _prepare(ds)
    row["refine"] = info.get("refine", "")
    row["n_images"] = len(problem.image_names)
    for method in ("staged", "graph"):
        t1 = time.perf_counter()
        res = fgcal.solve(ds, method, workers=2)
        row[method] = _scores(res, t1)
        if method == "graph":
            opts = GraphOptions()
            z = crb_ratio(res, problem, opts)
            cov, _ = crb_covariance(problem, opts)
            crb = crb_validation_error(problem, cov)
            g = row["graph"]
            g.update({"crb_dP_mm": crb["position_mean_mm"], "crb_dR_deg": crb["orientation_mean_deg"],
                      "graph_over_crb": g["dP_mm"] / crb["position_mean_mm"],
                      "pixel_sigma_dataset_px": problem.pixel_sigma_px,
                      "z_rms_twists": z["z_rms_twists"], "z_rms_hand_eye": z["z_rms_hand_eye"]})
            # second pass at the corner noise the first fit left: every corner sigma scaled by the RMS of the
            # whitened residuals (final cost 0.5 Σ e², priors included, over 2 numbers per corner) — a
            # variance-component re-estimate from the data, not from the truth; the bound at that sigma
            n = sum(problem.observations[i].corners_px.size for i in problem.images_of(calibration=True))
            sigma_fit = problem.pixel_sigma_px * float(np.sqrt(2 * res.history[-1].cost / n))
            t2 = time.perf_counter()
            res2 = fgcal.solve(ds, "graph", workers=2, pixel_sigma_px=sigma_fit)
            cov_fit, _ = crb_covariance(problem, GraphOptions(pixel_sigma_px=sigma_fit))
            crb_fit = crb_validation_error(problem, cov_fit)
            row["graph_refit"] = {**_scores(res2, t2), "pixel_sigma_px": sigma_fit,
                                  "crb_dP_mm": crb_fit["position_mean_mm"]}
            row["graph_refit"]["graph_over_crb"] = row["graph_refit"]["dP_mm"] / crb_fit["position_mean_mm"]
    row["total_s"] = time.perf_counter() - t0
    return row


def table(rows: list[dict]) -> str:
    out = ["| config | setup | target | refine | seed | images | staged ΔP [mm] / ΔR [deg] | graph ΔP [mm] / ΔR [deg] "
           "(σ 0.30 px) | CRB ΔP [mm] | graph / CRB | graph, σ re-estimated: σ [px], ΔP [mm] | CRB at that σ [mm] | "
           "graph / CRB | z RMS twists, hand-eye (first pass) | run [s] |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s, g, h = r["staged"], r["graph"], r["graph_refit"]
        out.append(f"| {r['config']} | {r['setup']} | {r['target']} | {r['refine']} | {r['seed']} | {r['n_images']} | "
                   f"{s['dP_mm']:.3f} / {s['dR_deg']:.4f} | {g['dP_mm']:.3f} / {g['dR_deg']:.4f} | "
                   f"{g['crb_dP_mm']:.3f} | {g['graph_over_crb']:.2f} | {h['pixel_sigma_px']:.3f}, {h['dP_mm']:.3f} | "
                   f"{h['crb_dP_mm']:.3f} | {h['graph_over_crb']:.2f} | {g['z_rms_twists']:.2f}, "
                   f"{g['z_rms_hand_eye']:.2f} | {r['total_s']:.0f} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=CONFIGS)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--n-calibration", type=int, default=70)
    ap.add_argument("--n-validation", type=int, default=30)
    ap.add_argument("--out", help="write the table (Markdown) and the raw rows (.json) here")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for config in args.configs:
            for seed in args.seeds:
                row = run(config, seed, Path(tmp), args.n_calibration, args.n_validation)
                rows.append(row)
                g = row["graph"]
                h = row["graph_refit"]
                print(f"{config} seed {seed}: staged {row['staged']['dP_mm']:.3f} mm, graph {g['dP_mm']:.3f} mm, "
                      f"CRB {g['crb_dP_mm']:.3f} mm ({g['graph_over_crb']:.2f}x); σ {h['pixel_sigma_px']:.3f} px: "
                      f"graph {h['dP_mm']:.3f} mm, CRB {h['crb_dP_mm']:.3f} mm ({h['graph_over_crb']:.2f}x), "
                      f"{row['total_s']:.0f} s", flush=True)
    text = table(rows)
    print(text)
    if args.out:
        head = (f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on {cpu_model()}, "
                f"{subprocess.run(['nproc'], capture_output=True, text=True).stdout.strip()} cores (shared with other "
                f"jobs), Python {platform.python_version()}; `{' '.join(sys.argv)}`\n\n")
        Path(args.out).write_text(head + text + "\n")
        Path(args.out).with_suffix(".json").write_text(json.dumps(rows, indent=1, default=float))


if __name__ == "__main__":
    main()
