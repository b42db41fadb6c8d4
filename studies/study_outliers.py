"""Study: the joint graph with corner outliers (issue 12), and the outlier stages that fix it.

Corner-level sets of the paper's setup (configs/sim/paper_ur5_ram.yaml: UR5, RAM target, 1280x720 camera,
70 calibration + 30 validation configurations, 0.3 px corner noise); a fraction of the calibration corners is
displaced by 20–50 px in a random direction. Each variant is scored by the validation ΔP against truth (mean
[mm], fitted registration, :mod:`fgcal.solvers.camera.evaluate`); one staged solve per set is shared as the graph's
start and as the gate of :func:`fgcal.solvers.core.outliers.gate_by_initial`.

    .venv/bin/python studies/study_outliers.py --seeds 0 1 2 --fractions 0 0.05 0.1 0.2 \
        --out docs/studies/study-outliers.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")     # small dense solves: BLAS threads only contend

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fgcal import (  # noqa: E402
    GraphOptions,
    ImageCorners,
    OutlierOptions,
    evaluate_camera,  # noqa: E402
    load_sim_config,
    simulate_corner_problem,
    solve_graph,
    solve_graph_robust,
    solve_staged,
)
from tools._machine import cpu_model  # noqa: E402

CONFIG = REPO / "configs" / "sim" / "paper_ur5_ram.yaml"

#: name -> (graph loss, OutlierOptions or None)
VARIANTS = {
    "huber": ("huber", None),
    "cauchy": ("cauchy", None),
    "huber+gate": ("huber", OutlierOptions(refit_k=None)),
    "huber+refit": ("huber", OutlierOptions(gate_k=None)),
    "huber+gate+refit (default)": ("huber", OutlierOptions()),
    "huber+gate+refit, Cauchy refit": ("huber", OutlierOptions(final_loss="cauchy")),
    "huber+gate+refit+marker rejection": ("huber", OutlierOptions(marker_min_corners=3)),
}


def make_problem(seed: int, n_cal: int, n_val: int):
    cfg = load_sim_config(CONFIG, {"seed": seed, "mode": "corners", "n_calibration": n_cal, "n_validation": n_val})
    rng = np.random.default_rng(seed + 1)
    sc = cfg.scene
    Q = sc.sample_configurations(n_cal + n_val, rng, cfg.q_center, cfg.q_spread, cfg.min_markers)
    return simulate_corner_problem(sc, Q, np.arange(n_cal + n_val) < n_cal, rng, cfg.pixel_noise_px,
                                   cfg.joint_noise_rad)


def contaminate(problem, fraction: float, rng: np.random.Generator, lo_px: float = 20.0, hi_px: float = 50.0):
    """A copy with ``fraction`` of the calibration corners displaced by lo..hi px (random direction)."""
    obs = list(problem.observations)
    n_bad = 0
    for i in problem.images_of(calibration=True):
        o = obs[i]
        bad = rng.random(o.corners_px.shape[:2]) < fraction
        ang = rng.uniform(0, 2 * np.pi, bad.shape)
        d = rng.uniform(lo_px, hi_px, bad.shape)
        shift = np.stack([np.cos(ang), np.sin(ang)], axis=-1) * (d * bad)[..., None]
        obs[i] = ImageCorners(o.marker_ids, o.corners_px + shift, o.sigma_px)
        n_bad += int(bad.sum())
    return replace(problem, observations=obs), n_bad


def solve_variant(problem, staged, loss: str, opts: OutlierOptions | None):
    init = {"markers": staged.marker_map.T_target_marker}
    p = replace(problem, initial={**problem.initial, **staged.transforms})
    gopts = GraphOptions(loss=loss)
    if opts is None:
        res = solve_graph(p, gopts, init)
    else:
        res, _ = solve_graph_robust(p, gopts, init, staged, opts)
    evaluate_camera(res, problem)
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--fractions", type=float, nargs="+", default=[0.0, 0.05, 0.1, 0.2])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--n-calibration", type=int, default=70)
    ap.add_argument("--n-validation", type=int, default=30)
    ap.add_argument("--displacement-px", type=float, nargs=2, default=[20.0, 50.0], metavar=("LO", "HI"),
                    help="outlier displacement range [px]")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    t0 = time.time()
    rows = []
    for seed in args.seeds:
        clean = make_problem(seed, args.n_calibration, args.n_validation)
        for frac in args.fractions:
            problem, n_bad = contaminate(clean, frac, np.random.default_rng(100 + seed), *args.displacement_px)
            staged = solve_staged(problem)
            for name in args.variants:
                t1 = time.time()
                res = solve_variant(problem, staged, *VARIANTS[name])
                v = res.camera_evaluation.vs_truth
                row = {"seed": seed, "fraction": frac, "variant": name, "n_outliers": n_bad,
                       "position_mean_mm": v.position_mean_mm, "orientation_mean_deg": v.orientation_mean_deg,
                       "status": res.status, "seconds": time.time() - t1,
                       "outliers": None if res.outliers is None else res.outliers.to_dict(),
                       "iterations": len(res.history) - 1}
                rows.append(row)
                print(f"seed {seed} {100 * frac:4.0f} % ({n_bad:5d} corners) {name:<40} "
                      f"ΔP {row['position_mean_mm']:.3f} mm {row['orientation_mean_deg']:.4f} deg "
                      f"{row['iterations']:3d} it "
                      f"{res.status:<14} {row['outliers'] or ''} "
                      f"{row['seconds']:.1f} s", flush=True)
    summary = {}
    for name in args.variants:
        for frac in args.fractions:
            vals = [r["position_mean_mm"] for r in rows if r["variant"] == name and r["fraction"] == frac]
            summary[f"{name} @ {100 * frac:.0f} %"] = float(np.mean(vals))
    for k, v in summary.items():
        print(f"{k:<50} mean ΔP {v:.3f} mm")
    meta = {"machine": f"{cpu_model()}, 2 cores shared with other jobs", "date": time.strftime("%Y-%m-%d"),
            "seconds": round(time.time() - t0, 1), "seeds": args.seeds, "displacement_px": args.displacement_px}
    print(meta)
    if args.out:
        args.out.write_text(json.dumps({"meta": meta, "summary": summary, "rows": rows}, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
