"""Noise-estimation study: declared vs estimated sigmas (fgcal.solvers.core.noise) on held-out data.

Usage: ``python studies/study_noise.py PART [...]`` with PART one of

- ``ical``: the real ChArUco hand-eye set, 5 held-out splits (the protocol of studies/ical_charuco_handeye.py):
  fgcal graph with the declared and with the estimated noise vs the best OpenCV closed form + refinement.
- ``corner``: corner-level simulation (``fgcal simulate --mode corners`` of a sim config), the declared corner
  sigma right, 5x too big and 5x too small; graph validation error vs truth with and without the estimate.
- ``rendered CONFIG [CONFIG ...]``: rendered images of sim configs (small: ``--n-calibration``, ``--n-validation``,
  ``--seeds``); graph vs truth with the declared (config) sigma and with the estimate; staged for reference.
- ``tracker``: the IPA UR10 laser-tracker Series B (80/20 split by configuration, seed 0, as
  studies/study_error_models.py), held-out B 20 % and B -> D with T_tracker_base re-fitted.

Prints one JSON line per run (``--json FILE`` appends them). Sets OPENBLAS_NUM_THREADS=1.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import fgcal  # noqa: E402

ICAL = Path("/work/shared/datasets/ical-charuco-static/test_set_charuco")
IPA = Path("/work/shared/datasets/ipa-ur10-lasertracker")
FGCAL = str(ROOT / ".venv" / "bin" / "fgcal")


def _groups(res) -> dict:
    ne = res.noise_estimation
    if ne is None:
        return {}
    return {k: {"estimated": ne.estimated[k], "n": ne.n.get(k, 0), "redundancy": round(ne.redundancy.get(k, 0.0), 1),
                "identifiable": ne.identifiable.get(k, False)} for k in ne.declared}


def _rounds(res) -> int:
    return 0 if res.noise_estimation is None else len(res.noise_estimation.rounds)


def ical(emit, n_splits: int = 5) -> None:
    from fgcal import hand_eye_problem, import_ical_charuco, solve_hand_eye_graph
    from fgcal.experiments import compare_hand_eye

    with tempfile.TemporaryDirectory() as tmp:
        ds = fgcal.load_dataset(import_ical_charuco(ICAL, Path(tmp) / "ical"))
        for seed in range(n_splits):
            out = {"part": "ical", "split_seed": seed}
            for est in (False, True):
                t0 = time.perf_counter()
                comp = compare_hand_eye(ds, refine="subpix", split_seed=seed, options={"estimate_noise": est})
                rows = {r.name: r for r in comp.rows}
                key = "estimated" if est else "declared"
                out[f"graph_{key}_px"] = rows["fgcal graph"].validation_reprojection_px
                out[f"graph_{key}_dP_mm"] = rows["fgcal graph"].validation.get("position_mean_mm")
                out[f"graph_{key}_intrinsics_px"] = rows["fgcal graph, intrinsics refined"].validation_reprojection_px
                out[f"seconds_{key}"] = round(time.perf_counter() - t0, 1)
                if est:
                    out["noise"] = _groups(comp.results["graph"])
                    out["rounds"] = _rounds(comp.results["graph"])
            # the noise the data give once the camera model can fit (intrinsics + distortion refined)
            p, _ = hand_eye_problem(ds, refine="subpix", split_seed=seed)
            gk = solve_hand_eye_graph(p, estimate_intrinsics=True, estimate_noise=True)
            out["noise_intrinsics_refined"] = _groups(gk)
            best = comp.best("OpenCV + refinement")
            out.update(best_refined=best.name, best_refined_px=best.validation_reprojection_px,
                       best_refined_dP_mm=best.validation.get("position_mean_mm"))
            emit(out)


def _simulate(config: Path, folder: Path, seed: int, mode: str, n_cal: int, n_val: int) -> None:
    subprocess.run([FGCAL, "simulate", "-q", str(config), "--out", str(folder), "--seed", str(seed), "--mode", mode,
                    "--n-calibration", str(n_cal), "--n-validation", str(n_val), "--force"], check=True)


def _truth_mm(res) -> float:
    return float(res.camera_evaluation.vs_truth.position_mean_mm)


def corner(emit, config: Path, seeds, n_cal: int, n_val: int, model: str | None = None) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            _simulate(config, Path(tmp) / "ds", seed, "corners", n_cal, n_val)
            ds = fgcal.load_dataset(Path(tmp) / "ds")
            true = float(ds.noise["pixel_sigma"])
            for factor in (1.0, 5.0, 0.2):
                out = {"part": "corner", "config": config.name, "seed": seed, "true_px": true,
                       "declared_px": true * factor}
                for est in (False, True):
                    res = fgcal.solve(ds, "graph", pixel_sigma_px=true * factor, estimate_noise=est,
                                      **({} if model is None else {"model": model}))
                    out["model"] = res.options.get("model")
                    out["estimated" if est else "declared"] = _truth_mm(res)
                    if est:
                        out["noise"], out["rounds"] = _groups(res), _rounds(res)
                emit(out)


def rendered(emit, configs, seeds, n_cal: int, n_val: int, declared_px: float | None = None,
             model: str | None = None) -> None:
    """Per dataset: the graph at the dataset's declared sigma and at ``declared_px`` (default 0.3 px, the old
    simulate value), each with and without the estimate, all in one process (same code, same images)."""
    with tempfile.TemporaryDirectory() as tmp:
        for config in configs:
            for seed in seeds:
                t0 = time.perf_counter()
                _simulate(config, Path(tmp) / "ds", seed, "images", n_cal, n_val)
                ds = fgcal.load_dataset(Path(tmp) / "ds")
                own = float(ds.noise.get("pixel_sigma", float("nan")))
                out = {"part": "rendered", "config": config.name, "seed": seed, "n_calibration": n_cal,
                       "dataset_px": own, "staged_mm": _truth_mm(fgcal.solve(ds, "staged"))}
                for px in dict.fromkeys([own, declared_px or 0.3]):
                    for est in (False, True):
                        res = fgcal.solve(ds, "graph", estimate_noise=est, pixel_sigma_px=px,
                                          **({} if model is None else {"model": model}))
                        out[f"{'estimated' if est else 'declared'}@{px:g}"] = _truth_mm(res)
                        out["model"] = res.options.get("model")
                        if est:
                            out[f"noise@{px:g}"], out[f"rounds@{px:g}"] = _groups(res), _rounds(res)
                out["seconds"] = round(time.perf_counter() - t0, 1)
                emit(out)


def tracker(emit) -> None:
    from fgcal import (
        TrackerOptions,
        estimate_tracker_noise,
        evaluate_tracker,
        fit_frames,
        load_ipa_series,
        load_robot,
        solve_tracker,
        split_by_pose,
    )

    sig = (2.5e-4, 5e-4)    # the declared whitening (model-error level, docs/tracker.md)
    robot = load_robot(ROOT / "configs" / "robots" / "ur10.yaml")
    B, D = load_ipa_series(IPA / "Series_B"), load_ipa_series(IPA / "Series_D")
    cal, val = split_by_pose(B.pose_id, 0.8, 0)
    opts = TrackerOptions(compute_covariance=False)
    init = {"T_tool_probe": B.T_tool_probe_init}

    def run(sx, sr, _sj=None):
        return solve_tracker(robot, B.Q[cal], B.T_tracker_probe[cal], "pose", sx, sr, opts, init)

    for est in (False, True):
        t0 = time.perf_counter()
        res = estimate_tracker_noise("pose", *sig, None, run) if est else run(*sig)
        Xb, Xt = res.transforms["T_tracker_base"], res.transforms["T_tool_probe"]
        ev = evaluate_tracker(res.robot, Xb, Xt, B.Q[val], B.T_tracker_probe[val])
        ff = fit_frames(res.robot, D.Q, D.T_tracker_probe, "pose", *sig, None, Xt, estimate_probe=False)
        evd = evaluate_tracker(res.robot, ff.T_tracker_base, ff.T_tool_probe, D.Q, D.T_tracker_probe)
        mv = res.model_values
        out = {"part": "tracker", "noise_estimated": est, "model": None if mv is None else mv.model,
               "B_20_mean_mm": ev["position_mean_mm"], "B_20_orientation_mean_deg": ev["orientation_mean_deg"],
               "B_to_D_mean_mm": evd["position_mean_mm"], "seconds": round(time.perf_counter() - t0, 1)}
        if est:
            out["noise"], out["rounds"] = _groups(res), _rounds(res)
        emit(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("part", choices=("ical", "corner", "rendered", "tracker"))
    ap.add_argument("configs", nargs="*", type=Path, help="sim configs (corner: the first; rendered: all)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--n-calibration", type=int, default=30)
    ap.add_argument("--n-validation", type=int, default=15)
    ap.add_argument("--declared-px", type=float, help="rendered: declare this corner sigma instead of the dataset's")
    ap.add_argument("--model", help="corner / rendered: the graph's error model (default: the solver's)")
    ap.add_argument("--json", type=Path, help="append the rows to this file (JSON lines)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")

    def emit(row: dict) -> None:
        line = json.dumps(row, default=float)
        print(line, flush=True)
        if args.json:
            with args.json.open("a", encoding="utf-8") as f:
                f.write(line + "\n")

    if args.part == "ical":
        if not (ICAL / "cal_data.yaml").exists():
            print(f"skipped: {ICAL} not found")
            return 0
        ical(emit)
    elif args.part == "corner":
        corner(emit, (args.configs or [ROOT / "configs" / "sim" / "paper_ur5_ram.yaml"])[0], args.seeds,
               args.n_calibration, args.n_validation, args.model)
    elif args.part == "rendered":
        rendered(emit, args.configs, args.seeds, args.n_calibration, args.n_validation, args.declared_px, args.model)
    else:
        if not (IPA / "Series_B").exists():
            print(f"skipped: {IPA} not found")
            return 0
        tracker(emit)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
