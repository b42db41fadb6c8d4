"""Study: the paper's staged pipeline vs. the joint graph, against the Cramér–Rao bound, over seeds.

For each seed a dataset of the paper's setup (configs/sim/paper_ur5_ram.yaml: UR5, RAM target, 1280x720
camera, default render noise, 70 calibration + 30 validation configurations) is simulated — rendered images
(`--mode images`, detection included) or projected corners with white noise (`--mode corners`) — and solved by
both methods with each corner refinement. Reported per method: validation ΔP / ΔR (eqs. 37–38, fitted
registration on the calibration configurations, see fgcal.solvers.camera.evaluate), gauge-free twist errors; and for
the graph the normalised errors against the bound (z RMS, 1 = efficient) and the ratio of its validation ΔP
to the ΔP expected at the bound.

    .venv/bin/python studies/study_staged_vs_graph.py --mode images --seeds 0 1 2 --refine subpix edge \
        --out docs/studies/study-staged-vs-graph.md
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

from fgcal import (  # noqa: E402
    GraphOptions,
    SolveOptions,
    load_dataset,
    load_sim_config,
    prepare,
    simulate,
    solve_problem,
)
from fgcal.experiments import crb_covariance, crb_ratio, crb_validation_error  # noqa: E402
from tools._machine import cpu_model  # noqa: E402

CONFIG = REPO / "configs" / "sim" / "paper_ur5_ram.yaml"


def run_seed(seed: int, mode: str, refine: str, tmp: Path, n_cal: int, n_val: int, joint_noise: float | None,
             graph_options: dict) -> dict:
    ds_dir = tmp / f"ds-{mode}-{seed}"
    if not ds_dir.exists():
        over = {"seed": seed, "mode": mode, "n_calibration": n_cal, "n_validation": n_val}
        if joint_noise is not None:
            over["joint_noise_rad"] = joint_noise
        cfg = load_sim_config(CONFIG, over)
        simulate(cfg, ds_dir, workers=2)
    ds = load_dataset(ds_dir)
    problem, info = prepare(ds, workers=2, refine=refine)
    row = {"seed": seed, "mode": mode, "refine": refine if mode == "images" else "-",
           "intrinsics_rms_px": info.get("intrinsics_rms_px", float("nan"))}
    for method in ("staged", "graph"):
        t0 = time.perf_counter()
        res = solve_problem(problem, method, options=SolveOptions(graph=GraphOptions(**graph_options)))
        v = res.camera_evaluation.vs_truth
        row[method] = {"dP_mm": v.position_mean_mm, "dR_deg": v.orientation_mean_deg,
                       "converged": res.converged, "seconds": time.perf_counter() - t0,
                       "nominal_dP_mm": res.camera_evaluation.vs_truth_nominal_model.position_mean_mm}
        if method == "graph":
            opts = GraphOptions(**graph_options)
            z = crb_ratio(res, problem, opts)
            cov, _ = crb_covariance(problem, opts)
            crb_val = crb_validation_error(problem, cov)
            row["graph"].update({"z_rms_twists": z["z_rms_twists"], "z_rms_markers": z["z_rms_markers"],
                                 "z_rms_all": z["z_rms_all"], "crb_dP_mm": crb_val["position_mean_mm"],
                                 "crb_dR_deg": crb_val["orientation_mean_deg"]})
    return row


def table(rows: list[dict]) -> str:
    out = ["| mode | refine | seed | nominal ΔP [mm] | staged ΔP [mm] / ΔR [deg] | graph ΔP [mm] / ΔR [deg] | "
           "staged / graph | CRB ΔP [mm] | graph / CRB | z RMS (twists, markers) |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s, g = r["staged"], r["graph"]
        out.append(f"| {r['mode']} | {r['refine']} | {r['seed']} | {g['nominal_dP_mm']:.3f} | {s['dP_mm']:.3f} / "
                   f"{s['dR_deg']:.4f} | {g['dP_mm']:.3f} / {g['dR_deg']:.4f} | {s['dP_mm'] / g['dP_mm']:.1f}x | "
                   f"{g['crb_dP_mm']:.3f} | {g['dP_mm'] / g['crb_dP_mm']:.2f} | {g['z_rms_twists']:.2f}, "
                   f"{g['z_rms_markers']:.2f} |")
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["mode"], r["refine"]), []).append(r)
    out += ["", "Means over seeds:", "",
            "| mode | refine | seeds | staged ΔP [mm] | graph ΔP [mm] | staged / graph | graph / CRB |",
            "|---|---|---|---|---|---|---|"]
    for (mode, ref), rs in groups.items():
        s = np.mean([r["staged"]["dP_mm"] for r in rs])
        g = np.mean([r["graph"]["dP_mm"] for r in rs])
        c = np.mean([r["graph"]["crb_dP_mm"] for r in rs])
        out.append(f"| {mode} | {ref} | {len(rs)} | {s:.3f} | {g:.3f} | {s / g:.1f}x | {g / c:.2f} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", choices=("images", "corners"), default="images")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--refine", nargs="+", default=["subpix", "edge"])
    ap.add_argument("--n-calibration", type=int, default=70)
    ap.add_argument("--n-validation", type=int, default=30)
    ap.add_argument("--joint-noise-rad", type=float, help="override the config's encoder noise [rad]")
    ap.add_argument("--target-scale", action="store_true",
                    help="graph: estimate the target scale with a 2 mm robot-dimension prior")
    ap.add_argument("--out", help="write the tables (Markdown) and the raw rows (.json) here")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            for refine in (args.refine if args.mode == "images" else ["subpix"]):
                t0 = time.perf_counter()
                gopts = {"estimate_target_scale": True, "twist_prior_sigma_v_m": 0.002} if args.target_scale else {}
                row = run_seed(seed, args.mode, refine, Path(tmp), args.n_calibration, args.n_validation,
                               args.joint_noise_rad, gopts)
                rows.append(row)
                print(f"seed {seed} {args.mode} {refine}: staged {row['staged']['dP_mm']:.3f} mm, graph "
                      f"{row['graph']['dP_mm']:.3f} mm, CRB {row['graph']['crb_dP_mm']:.3f} mm "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)
    text = table(rows)
    print(text)
    if args.out:
        cpu = cpu_model()
        head = (f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on {cpu}, "
                f"{subprocess.run(['nproc'], capture_output=True, text=True).stdout.strip()} cores, "
                f"Python {platform.python_version()}; `{' '.join(sys.argv)}`\n\n")
        Path(args.out).write_text(head + text + "\n")
        Path(args.out).with_suffix(".json").write_text(json.dumps(rows, indent=1, default=float))


if __name__ == "__main__":
    main()
