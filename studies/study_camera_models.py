"""Camera error-model study: camera model selection (fgcal select-model) on simulated camera data.

Usage: ``python studies/study_camera_models.py [--out docs/studies/study-camera-models.md] [--parts corners,rendered]``.

Two truths, each on two simulators:

* ``realistic`` — unit gains, zero pitch, moved axis lines (1 mrad / 1 mm) and gravity compliance 12, 15 µrad/Nm
  on shoulder and elbow (:func:`fgcal.sim.robots.compliant_robot`);
* ``eq46`` — the paper's preset errors (eq. 46, :func:`fgcal.sim.robots.perturb_robot`: perturbed unit,
  zero-pitch twists, no compliance).

``corners``: the paper-like UR5 cell of tests/scenes.py (eye-to-hand, RAM target), corner-level simulation,
50 calibration configurations with the shoulder in the lower part of the range and 20 validation
configurations beyond it (extrapolation). ``rendered``: configs/sim/eye_in_hand_chessboard.yaml rendered to
images (40 calibration + 15 validation, same joint box), detected and prepared as ``fgcal solve`` does.

For each: :func:`fgcal.solvers.camera.camera_model_selection.select_camera_model` on the calibration configurations
only, then every candidate solved by the camera graph on all calibration configurations and scored on the
validation configurations (held-out reprojection RMS [px], tool-position error against the truth [mm]).

Sets OPENBLAS_NUM_THREADS=1 before numpy is imported (small dense products; threads are slower here).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fgcal import (  # noqa: E402
    GraphOptions,
    SolveOptions,
    compliant_robot,
    solve_problem,
)
from fgcal.experiments import (  # noqa: E402
    CAMERA_CANDIDATES,
    select_camera_model,
    selection_markdown,
)
from tools._machine import machine_line  # noqa: E402


def _held_out(problem, sel, log) -> list[dict]:  # noqa: ANN001
    out = []
    runs = [(name, 1.0) for name in CAMERA_CANDIDATES if "compliance" not in name or problem.robot.mass_model]
    if sel.chosen_model != "poe" and sel.chosen_prior_scale != 1.0:   # the chosen ridge too
        runs.append((sel.chosen_model, sel.chosen_prior_scale))
    for name, scale in runs:
        graph = GraphOptions(model=name, model_prior_scale=scale)
        res = solve_problem(problem, "graph", options=SolveOptions(graph=graph))
        v = res.camera_evaluation.vs_truth
        mv = res.model_values
        out.append({"model": mv.model, "prior_scale": scale,
                    "status": res.status, "val_reprojection_rms_px": res.validation_reprojection_rms_px,
                    "val_position_mean_mm": None if v is None else v.position_mean_mm,
                    "compliance_urad_per_nm": mv.compliance_urad_per_nm or {}})
        log(f"    held-out {out[-1]['model']}: {out[-1]['val_reprojection_rms_px']:.4f} px, "
            f"{out[-1]['val_position_mean_mm']:.4f} mm")
    return out


def _case(label: str, problem, log) -> dict:  # noqa: ANN001
    t0 = time.perf_counter()
    sel = select_camera_model(problem, progress=lambda m: log(f"  {label}: CV {m}"))
    t_sel = time.perf_counter() - t0
    log(f"  {label}: chosen {sel.chosen_model} ({sel.chosen_prior_scale}) in {t_sel:.1f} s")
    held = _held_out(problem, sel, log)
    best = min(held, key=lambda h: h["val_reprojection_rms_px"])
    chosen_cv = next(r for r in sel.rows if r.model == sel.chosen_model and
                     r.prior_scale == (None if sel.chosen_model == "poe" else sel.chosen_prior_scale))
    return {"label": label, "selection": sel.to_dict(), "selection_s": t_sel, "held_out": held,
            "n_calibration": int(problem.is_calibration.sum()), "n_validation": int((~problem.is_calibration).sum()),
            "n_images": len(problem.observations),
            "chosen_cv_px": chosen_cv["blocked"]["mean_px"], "best_held_out_px": best["val_reprojection_rms_px"],
            "best_held_out_model": best["model"]}


def corners(log) -> list[dict]:  # noqa: ANN001
    from fgcal import simulate_corner_problem
    from tests.scenes import Q_CENTER, Q_SPREAD, small_scene

    out = []
    for truth_kind in ("realistic", "eq46"):
        rng = np.random.default_rng(21)
        scene, _ = small_scene(rng, n=2)
        if truth_kind == "realistic":
            scene = replace(scene, robot_actual=compliant_robot(scene.robot_nominal, rng))
        shift = np.array([0, 1.0, 0, 0, 0, 0])
        Qc = scene.sample_configurations(50, rng, Q_CENTER - 0.2 * shift, Q_SPREAD * np.where(shift > 0, 0.5, 1.0))
        Qv = scene.sample_configurations(20, rng, Q_CENTER + 0.3 * shift, Q_SPREAD * np.where(shift > 0, 0.1, 1.0))
        problem = simulate_corner_problem(scene, np.concatenate([Qc, Qv]), np.arange(70) < 50, rng,
                                          pixel_sigma_px=0.3)
        out.append(_case(f"corners/{truth_kind}", problem, log))
    return out


def rendered(log) -> list[dict]:  # noqa: ANN001
    import fgcal
    from fgcal import CalibrationRun, load_sim_config, simulate

    out = []
    for truth_kind in ("realistic", "eq46"):
        cfg = load_sim_config(ROOT / "configs" / "sim" / "eye_in_hand_chessboard.yaml")
        cfg = replace(cfg, n_calibration=40, n_validation=15)
        if truth_kind == "realistic":
            truth = compliant_robot(cfg.scene.robot_nominal, np.random.default_rng(5))
            cfg = replace(cfg, scene=replace(cfg.scene, robot_actual=truth))
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            folder = simulate(cfg, Path(tmp) / "ds", workers=2)
            problem = CalibrationRun(fgcal.load_dataset(folder)).problem
            log(f"  rendered/{truth_kind}: rendered + prepared in {time.perf_counter() - t0:.1f} s")
            out.append(_case(f"rendered/{truth_kind}", problem, log))
    return out


def markdown(res: dict) -> str:
    lines = ["# Camera error-model study (generated by studies/study_camera_models.py)", "",
             f"Machine: {res['machine']}; total {res['total_s']:.0f} s.", ""]
    for c in res["cases"]:
        sel = c["selection"]
        lines += [f"## {c['label']}: {c['n_calibration']} calibration / {c['n_validation']} validation "
                  f"configurations ({c['n_images']} images)", "",
                  f"Selection ({c['selection_s']:.0f} s, {sel['timings']['graph_solves']} graph solves): "
                  f"**{sel['chosen_model']}**, prior scale {sel['chosen_prior_scale']}. {sel['reason']}.", "",
                  selection_markdown(sel), "",
                  "Held out (calibrated on all calibration configurations, scored on the validation ones):", "",
                  "| model | prior scale | status | val reprojection RMS [px] | val ΔP vs truth mean [mm] | "
                  "compliance [µrad/Nm] |", "|---|---|---|---|---|---|"]
        for h in c["held_out"]:
            comp = ", ".join(f"{k} {v:.1f}" for k, v in h["compliance_urad_per_nm"].items()) or "-"
            lines.append(f"| {h['model']} | {h['prior_scale']:g} | {h['status']} | "
                         f"{h['val_reprojection_rms_px']:.4f} | {h['val_position_mean_mm']:.4f} | {comp} |")
        lines += ["", f"Chosen model's blocked-CV score {c['chosen_cv_px']:.4f} px vs the best candidate's held-out "
                  f"error {c['best_held_out_px']:.4f} px ({c['best_held_out_model']}): "
                  f"{100 * (c['chosen_cv_px'] / c['best_held_out_px'] - 1):+.1f} %.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "study-camera-models.md")
    ap.add_argument("--parts", default="corners,rendered")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    res: dict = {"machine": machine_line(), "cases": []}
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    if "corners" in parts:
        res["cases"] += corners(log)
    if "rendered" in parts:
        res["cases"] += rendered(log)
    res["total_s"] = time.perf_counter() - t0
    text = markdown(res)
    args.out.write_text(text)
    args.out.with_suffix(".json").write_text(json.dumps(res, indent=1, default=float))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
