"""Error-model study: model selection by CV on UR10 Series B, then held-out series; a compliant simulation.

Usage: ``python studies/study_error_models.py [--data DIR] [--out docs/studies/study-error-models.md] [--quick]``.

1. Real data (skipped when the IPA folder is missing): :func:`fgcal.solvers.core.model_selection.select_model` on the
   80 % calibration part of Series B (the split by configuration of docs/tracker.md, seed 0; grouped 5-fold +
   blocked joint-range splits, one-standard-error rule, ridge scales) — nothing is chosen with the held-out
   20 % or another series. Then every candidate is calibrated on the 80 % (validated on the 20 %) and on all
   of B (validated on the held-out series with only ``T_tracker_base`` re-fitted: B -> D, B -> A, A a random
   1500-row subsample). The chosen model is also solved by the GTSAM tracker graph (with marginals:
   compliance sigmas).
2. Simulation: UR10 truth with unit gains, zero pitch and gravity compliance (12, 15 µrad/Nm); calibration
   configurations with the shoulder in [-150°, -35°], validation on the other side ([-30°, +25°]); dh+compliance,
   dh, poe and poe+compliance compared.
3. Corner-level camera simulation (the paper-like UR5 cell of tests/scenes.py, truth as in 2): 50 calibration
   images with the shoulder in [-91°, -69°], 20 validation images at [-54°, -49°]; the camera graph with each
   model, validation tool-pose error against the truth.

Sets OPENBLAS_NUM_THREADS=1 before numpy is imported: on a loaded 2-core machine OpenBLAS threads make the
small dense products of the fits ~30x slower.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fgcal import (  # noqa: E402
    ErrorModel,
    TrackerOptions,
    evaluate_tracker,  # noqa: E402
    exp_se3,
    fit_frames,
    load_ipa_series,
    load_robot,
    solve_tracker,
    split_by_pose,
)
from fgcal.experiments import DEFAULT_CANDIDATES, DEFAULT_PRIOR_SCALES, fit_tracker, select_model  # noqa: E402
from tools._machine import machine_line  # noqa: E402

DEFAULT_DATA = ROOT.parent / "shared" / "datasets" / "ipa-ur10-lasertracker"
SIG = (2.5e-4, 5e-4)   # whitening at the model-error level, as docs/tracker.md



def _transfer(robot_cal, fit_probe, S) -> dict:
    ff = fit_frames(robot_cal, S.Q, S.T_tracker_probe, "pose", *SIG, None, fit_probe, estimate_probe=False)
    ev = evaluate_tracker(robot_cal, ff.T_tracker_base, ff.T_tool_probe, S.Q, S.T_tracker_probe)
    return {k: ev[k] for k in ("position_mean_mm", "position_rms_mm", "position_max_mm", "orientation_mean_deg")}


def real_data(data: Path, candidates, scales, log) -> dict:
    robot = load_robot(ROOT / "configs" / "robots" / "ur10.yaml")
    B, D = load_ipa_series(data / "Series_B"), load_ipa_series(data / "Series_D")
    A = load_ipa_series(data / "Series_A", max_rows=1500, seed=0)
    t = time.perf_counter()
    cal, val = split_by_pose(B.pose_id, 0.8, 0)
    sel = select_model(robot, B.Q[cal], B.T_tracker_probe[cal], B.pose_id[cal], "pose", *SIG, candidates, scales,
                       T_tool_probe0=B.T_tool_probe_init, progress=lambda m: log(f"  CV {m}"))
    log(f"selection {time.perf_counter() - t:.0f} s: {sel.chosen_model}, prior {sel.chosen_prior_scale}")
    held = {}
    for r in sel.rows:
        model = ErrorModel.from_name(r.model, robot)
        f = fit_tracker(model, robot, B.Q, B.T_tracker_probe, "pose", *SIG, r.prior_scale,
                        T_tool_probe0=B.T_tool_probe_init)
        f80 = fit_tracker(model, robot, B.Q[cal], B.T_tracker_probe[cal], "pose", *SIG, r.prior_scale, start=f)
        ev80 = evaluate_tracker(f80.robot, f80.T_tracker_base, f80.T_tool_probe, B.Q[val], B.T_tracker_probe[val])
        key = f"{r.model}|{r.prior_scale}"
        held[key] = {
            "B_cal_mean_mm": evaluate_tracker(f.robot, f.T_tracker_base, f.T_tool_probe, B.Q, B.T_tracker_probe)[
                "position_mean_mm"],
            "B_80_20_mean_mm": ev80["position_mean_mm"], "B_to_D": _transfer(f.robot, f.T_tool_probe, D),
            "B_to_A": _transfer(f.robot, f.T_tool_probe, A),
            "compliance_urad_per_nm": model.values(robot, f.delta)["compliance_urad_per_nm"]}
        log(f"  held-out {key}: B -> D {held[key]['B_to_D']['position_mean_mm']:.3f} mm")
    # the chosen model through the GTSAM graph, with marginal sigmas
    t = time.perf_counter()
    opts = TrackerOptions(model=sel.chosen_model, prior_scale=sel.chosen_prior_scale)
    g = solve_tracker(robot, B.Q, B.T_tracker_probe, "pose", *SIG, opts, init={"T_tool_probe": B.T_tool_probe_init})
    g80 = solve_tracker(robot, B.Q[cal], B.T_tracker_probe[cal], "pose", *SIG, replace_cov(opts),
                        init={"T_tool_probe": B.T_tool_probe_init})
    graph = {"model": sel.chosen_model, "prior_scale": sel.chosen_prior_scale, "status": g.status,
             "iterations": g.metrics["iterations"], "time_s": time.perf_counter() - t,
             "B_cal_mean_mm": g.calibration_scores.position_mean_mm,
             "B_80_20_mean_mm": evaluate_tracker(g80.robot, g80.transforms["T_tracker_base"],
                                                 g80.transforms["T_tool_probe"], B.Q[val],
                                                 B.T_tracker_probe[val])["position_mean_mm"],
             "B_to_D": _transfer(g.robot, g.transforms["T_tool_probe"], D),
             "B_to_A": _transfer(g.robot, g.transforms["T_tool_probe"], A),
             "compliance_urad_per_nm": g.model_values.compliance_urad_per_nm,
             "compliance_sigma_urad_per_nm": (g.model_values.compliance_sigma_urad_per_nm or {}),
             "probe_mm": float(1e3 * np.linalg.norm(g.transforms["T_tool_probe"][:3, 3]))}
    return {"selection": sel.to_dict(), "selection_markdown": sel.markdown(), "held_out": held, "graph": graph}


def replace_cov(opts: TrackerOptions) -> TrackerOptions:
    from dataclasses import replace

    return replace(opts, compute_covariance=False)


def simulation(log) -> list[dict]:
    robot = load_robot(ROOT / "configs" / "robots" / "ur10.yaml")
    rng = np.random.default_rng(7)
    truth = ErrorModel.from_name("dh+compliance", robot).apply(
        robot, np.concatenate([rng.normal(0, 1e-3, 24), [12e-6, 15e-6]]))
    lo, hi = np.array([-3, -2.6, -2.5, -3, -3, -3]), np.array([3, -0.6, 2.5, 3, 3, 3])
    Q = rng.uniform(lo, hi, size=(300, 6))
    Qv = rng.uniform(lo, hi, size=(150, 6))
    Qv[:, 1] = rng.uniform(-0.52, 0.44, 150)       # shoulder outside the calibrated range
    Xb = exp_se3(np.array([0.1, -0.2, 1.5, 2.0, -3.0, 0.2]))
    Xt = exp_se3(np.array([0.01, 0.02, -1.57, 0.0, 0.001, 0.093]))
    noise = np.concatenate([rng.normal(0, 2e-5, (300, 3)), rng.normal(0, 1e-5, (300, 3))], axis=1)
    M, Mv = Xb @ truth.fk(Q) @ Xt @ exp_se3(noise), Xb @ truth.fk(Qv) @ Xt
    out = []
    for name in ("dh+compliance", "dh", "poe", "poe+compliance"):
        res = solve_tracker(robot, Q, M, "pose", 1e-5, 2e-5, TrackerOptions(model=name, loss="none"),
                            init={"T_tool_probe": Xt})
        ff = fit_frames(res.robot, Qv, Mv, "pose", 1e-5, 2e-5, None, res.transforms["T_tool_probe"],
                        estimate_probe=False)
        ev = evaluate_tracker(res.robot, ff.T_tracker_base, ff.T_tool_probe, Qv, Mv)
        c = res.model_values.compliance_urad_per_nm
        out.append({"model": res.model_values.model, "status": res.status,
                    "cal_mean_mm": res.calibration_scores.position_mean_mm,
                    "extrapolation_mean_mm": ev["position_mean_mm"], "extrapolation_max_mm": ev["position_max_mm"],
                    "compliance_urad_per_nm": c,
                    "compliance_sigma_urad_per_nm": (res.model_values.compliance_sigma_urad_per_nm or {})})
        log(f"  sim {name}: {out[-1]['extrapolation_mean_mm']:.4f} mm, c {c}")
    return out


def camera_simulation(log) -> list[dict]:
    from dataclasses import replace

    from fgcal import GraphOptions, SolveOptions, simulate_corner_problem, solve_problem
    from tests.scenes import Q_CENTER, Q_SPREAD, small_scene

    rng = np.random.default_rng(21)
    scene, _ = small_scene(rng, n=2)
    nominal = scene.robot_nominal
    truth = ErrorModel.from_name("dh+compliance", nominal).apply(
        nominal, np.concatenate([rng.normal(0, 1e-3, 24), [12e-6, 15e-6]]))
    scene = replace(scene, robot_actual=truth)
    shift = np.array([0, 1.0, 0, 0, 0, 0])
    Qc = scene.sample_configurations(50, rng, Q_CENTER - 0.2 * shift, Q_SPREAD * np.where(shift > 0, 0.5, 1.0))
    Qv = scene.sample_configurations(20, rng, Q_CENTER + 0.3 * shift, Q_SPREAD * np.where(shift > 0, 0.1, 1.0))
    problem = simulate_corner_problem(scene, np.concatenate([Qc, Qv]), np.arange(70) < 50, rng, pixel_sigma_px=0.3)
    out = []
    for name in ("dh+compliance", "dh", "poe", "poe+compliance"):
        res = solve_problem(problem, "graph", options=SolveOptions(graph=GraphOptions(model=name)))
        v = res.camera_evaluation.vs_truth
        out.append({"model": res.model_values.model, "status": res.status,
                    "val_position_mean_mm": v.position_mean_mm,
                    "val_orientation_mean_deg": v.orientation_mean_deg,
                    "compliance_urad_per_nm": (res.model_values.compliance_urad_per_nm or {}),
                    "compliance_sigma_urad_per_nm": (res.model_values.compliance_sigma_urad_per_nm or {})})
        log(f"  camera sim {name}: {v.position_mean_mm:.4f} mm")
    return out


def markdown(res: dict) -> str:
    lines = [f"Machine: {res['machine']}; total {res['total_s']:.0f} s (`python studies/study_error_models.py`).", ""]
    if "real" in res:
        r = res["real"]
        sel = r["selection"]
        lines += ["## UR10 Series B: cross-validation on the 80 % calibration part of B (split by configuration, "
                  "seed 0)", "",
                  f"Splits: kfold = {', '.join(sel['splits']['kfold'])}; blocked = "
                  f"{', '.join(sel['splits']['blocked'])}. Errors: validation position [mm].", "",
                  r["selection_markdown"], "",
                  f"**Chosen: {sel['chosen_model']}, prior scale {sel['chosen_prior_scale']}** — {sel['reason']}.",
                  "", "## Held-out series (calibrated on all of B; only T_tracker_base re-fitted on the other series)",
                  "", "| model | prior scale | B cal mean | B 80/20 val mean | B -> D mean | B -> D RMS | B -> D max | "
                  "B -> A mean | B -> A RMS | compliance [µrad/Nm] |", "|" + "---|" * 10]
        for key, h in r["held_out"].items():
            m, s = key.split("|")
            c = ", ".join(f"{k} {v:.1f}" for k, v in h["compliance_urad_per_nm"].items()) or "-"
            lines.append(f"| {m} | {s} | {h['B_cal_mean_mm']:.3f} | {h['B_80_20_mean_mm']:.3f} | "
                         f"{h['B_to_D']['position_mean_mm']:.3f} | {h['B_to_D']['position_rms_mm']:.3f} | "
                         f"{h['B_to_D']['position_max_mm']:.3f} | {h['B_to_A']['position_mean_mm']:.3f} | "
                         f"{h['B_to_A']['position_rms_mm']:.3f} | {c} |")
        g = r["graph"]
        cs = ", ".join(f"{k} {v:.2f} ± {g['compliance_sigma_urad_per_nm'].get(k, float('nan')):.2f}"
                       for k, v in g["compliance_urad_per_nm"].items()) or "-"
        lines += ["", f"GTSAM tracker graph, chosen model {g['model']} (prior scale {g['prior_scale']}): status "
                  f"{g['status']}, {g['iterations']} iterations, {g['time_s']:.0f} s for the two solves; B cal "
                  f"{g['B_cal_mean_mm']:.3f} mm, B 80/20 held-out {g['B_80_20_mean_mm']:.3f} mm, "
                  f"B -> D {g['B_to_D']['position_mean_mm']:.3f} mm, B -> A {g['B_to_A']['position_mean_mm']:.3f} mm; "
                  f"compliance [µrad/Nm] {cs} (marginal 1-sigma, assuming the whitening sigmas); probe "
                  f"{g['probe_mm']:.1f} mm from the flange.", ""]
    lines += ["## Simulation: unit gains + compliance (12, 15 µrad/Nm), validation on the other shoulder side", "",
              "| model | status | cal mean [mm] | extrapolation mean [mm] | extrapolation max [mm] | "
              "compliance [µrad/Nm] |", "|---|---|---|---|---|---|"]
    for s in res["simulation"]:
        c = ", ".join(f"{k} {v:.2f} ± {s['compliance_sigma_urad_per_nm'].get(k, float('nan')):.2f}"
                      for k, v in s["compliance_urad_per_nm"].items()) or "-"
        lines.append(f"| {s['model']} | {s['status']} | {s['cal_mean_mm']:.4f} | {s['extrapolation_mean_mm']:.4f} | "
                     f"{s['extrapolation_max_mm']:.4f} | {c} |")
    if res.get("camera_simulation"):
        lines += ["", "## Corner-level camera simulation (UR5 cell, truth: unit gains + compliance 12, 15 µrad/Nm)",
                  "", "50 calibration images with the shoulder in [-91°, -69°], 20 validation images at [-54°, -49°], "
                  "0.3 px corner noise; validation tool-pose error against the truth.", "",
                  "| model | status | val ΔP mean [mm] | val ΔR mean [deg] | compliance [µrad/Nm] |",
                  "|---|---|---|---|---|"]
        for s in res["camera_simulation"]:
            c = ", ".join(f"{k} {v:.1f} ± {s['compliance_sigma_urad_per_nm'].get(k, float('nan')):.1f}"
                          for k, v in s["compliance_urad_per_nm"].items()) or "-"
            lines.append(f"| {s['model']} | {s['status']} | {s['val_position_mean_mm']:.4f} | "
                         f"{s['val_orientation_mean_deg']:.4f} | {c} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "study-error-models.md")
    ap.add_argument("--quick", action="store_true", help="three candidates, two ridge scales (smoke run)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    res: dict = {"machine": machine_line()}
    cands = ("dh", "dh+compliance", "poe") if args.quick else DEFAULT_CANDIDATES
    scales = (None, 0.1) if args.quick else DEFAULT_PRIOR_SCALES
    if (args.data / "Series_B").is_dir():
        res["real"] = real_data(args.data, cands, scales, log)
    else:
        log(f"real data skipped: {args.data} not found")
    res["simulation"] = simulation(log)
    res["camera_simulation"] = camera_simulation(log)
    res["total_s"] = time.perf_counter() - t0
    text = markdown(res)
    args.out.write_text(text)
    args.out.with_suffix(".json").write_text(json.dumps(res, indent=1, default=float))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
