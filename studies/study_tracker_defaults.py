"""The tracker graph's cross-validated defaults (issue 18): UR10 Series B / A / D and rendered tracker seeds.

Usage: ``python studies/study_tracker_defaults.py [--data DIR] [--out docs/studies/study-tracker-defaults.json]
[--seeds 20]
[--repeats 2] [--quick]``.

1. Series B, the dataset's own 80/20 split by configuration (seed 0; what ``fgcal solve`` does): the default solve
   (error model, prior scale and whitening chosen by :func:`fgcal.solvers.tracker.tracker_choices.decide` on the 80 %),
   the same pipeline with the chosen options given (no cross-validation: "one graph solve"), today's
   ``--model auto`` (re-fitted folds, :func:`fgcal.solvers.core.model_selection.select_model`) and the fixed
   ``dh+compliance`` scale 1 of before. Held-out = the 20 %; times interleaved ``--repeats`` times (medians).
2. Transfers: the default and ``--model auto`` calibrated on all of B (split column: every row calibration), then
   only ``T_tracker_base`` re-fitted on D and on a 1500-row subsample of A (seed 0), as docs/error-models.md.
3. Rendered tracker sets (tests/tracker_sets.py: 160 configurations + 10 repeats, perturbed UR10 truth): the
   verdict on ``--seeds`` clean seeds, and on two mistakes per seed (the UR5 robot file; joint columns q2 / q3
   swapped).

Sets OPENBLAS_NUM_THREADS=1 before numpy is imported, as the CLI does (fgcal.cli.main._blas_threads).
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
    atomic_write_text,
    evaluate_tracker,  # noqa: E402
    fit_frames,
    import_ipa_series,
    load_dataset,
    load_ipa_series,
    solve_measurements,
)
from tests.tracker_sets import tracker_set  # noqa: E402
from tools._machine import machine_line  # noqa: E402

SIG = (2.5e-4, 5e-4)
UR5 = ROOT / "configs" / "robots" / "ur5.yaml"


def _summary(res) -> dict:  # noqa: ANN001 - CalibrationResult
    val = res.validation
    return {"model": res.options.get("model"), "prior_scale": res.options.get("prior_scale"),
            "sigma_xyz": res.options.get("sigma_xyz"), "sigma_rot": res.options.get("sigma_rot"),
            "verdict": res.verdict.status if res.verdict else None,
            "held_out_mean_mm": None if val is None else val.position_mean_mm,
            "cal_mean_mm": res.calibration_scores.position_mean_mm,
            "choices": [c.what + ": " + c.chosen for c in res.choices],
            "time_s": res.timings.get("wall_total"), "choices_s": res.timings.get("choices")}


def _timed(ds, **kw) -> tuple[object, float]:  # noqa: ANN001
    t = time.perf_counter()
    res = solve_measurements(ds, **kw)
    return res, time.perf_counter() - t


def _transfer(res, S) -> float:  # noqa: ANN001
    ff = fit_frames(res.robot, S.Q, S.T_tracker_probe, "pose", *SIG, None, res.transforms["T_tool_probe"],
                    estimate_probe=False)
    return evaluate_tracker(res.robot, ff.T_tracker_base, ff.T_tool_probe, S.Q, S.T_tracker_probe)["position_mean_mm"]


def series(data: Path, work: Path, repeats: int, log) -> dict:  # noqa: ANN001
    ds = load_dataset(import_ipa_series(data / "Series_B", work / "B"))
    out: dict = {"B_80_20": {}, "times_s": {"default": [], "fixed": [], "model_auto": [], "before": []}}
    for k in range(repeats):
        d, td = _timed(ds)
        fixed = {"model": d.options["model"], "prior_scale": d.options["prior_scale"], "estimate_noise": False,
                 "sigma_xyz": d.options.get("sigma_xyz", SIG[0]), "sigma_rot": d.options.get("sigma_rot", SIG[1])}
        f, tf = _timed(ds, **fixed)
        a, ta = _timed(ds, model="auto", estimate_noise=False)
        b, tb = _timed(ds, model="dh+compliance", prior_scale=1.0, estimate_noise=False)
        for key, t in (("default", td), ("fixed", tf), ("model_auto", ta), ("before", tb)):
            out["times_s"][key].append(t)
        log(f"  B timing round {k + 1}: default {td:.1f} s, fixed {tf:.1f} s, --model auto {ta:.1f} s, "
            f"before {tb:.1f} s")
    out["B_80_20"] = {"default": _summary(d), "fixed": _summary(f), "model_auto": _summary(a), "before": _summary(b)}
    out["B_80_20"]["default"]["choice_rows"] = [c.to_dict() for c in d.choices]
    med = {k: float(np.median(v)) for k, v in out["times_s"].items()}
    out["time_ratio_default_vs_fixed"] = med["default"] / med["fixed"]
    out["time_ratio_default_vs_before"] = med["default"] / med["before"]
    # transfers: calibrated on all of B
    all_cal = replace(ds, samples=replace(ds.samples, split=np.full(len(ds.samples.split), "calibration")))
    A, D = load_ipa_series(data / "Series_A", max_rows=1500, seed=0), load_ipa_series(data / "Series_D")
    out["transfer"] = {}
    for name, kw in (("default", {}), ("model_auto", {"model": "auto", "estimate_noise": False}),
                     ("before", {"model": "dh+compliance", "prior_scale": 1.0, "estimate_noise": False})):
        r = solve_measurements(all_cal, **kw)
        out["transfer"][name] = {**_summary(r), "B_to_D_mean_mm": _transfer(r, D), "B_to_A_mean_mm": _transfer(r, A)}
        t = out["transfer"][name]
        log(f"  all of B, {name}: {t['model']} {t['prior_scale']}: B -> D {t['B_to_D_mean_mm']:.3f}, "
            f"B -> A {t['B_to_A_mean_mm']:.3f}")
    return out


def _swap_q2_q3(src: Path, dst: Path) -> Path:
    ds = load_dataset(src)
    J = ds.samples.joints.copy()
    J[:, [1, 2]] = J[:, [2, 1]]
    import yaml

    from fgcal import write_dataset_files

    meta = yaml.safe_load((src / "dataset.yaml").read_text())
    meta["robot"] = str((src / meta["robot"]).resolve()) if isinstance(meta["robot"], str) else meta["robot"]
    return write_dataset_files(dst, meta, replace(ds.samples, joints=J))


def _other_robot(src: Path, dst: Path) -> Path:
    import shutil

    import yaml

    shutil.copytree(src, dst)
    meta = yaml.safe_load((dst / "dataset.yaml").read_text())
    meta["robot"] = str(UR5)
    (dst / "dataset.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    return dst


def rendered(seeds: int, work: Path, log) -> dict:  # noqa: ANN001
    rows = []
    for seed in range(seeds):
        s = tracker_set(work / f"clean{seed}", seed=seed)
        for mistake, path in (("clean", s.path), ("ur5 robot file", _other_robot(s.path, work / f"ur5_{seed}")),
                              ("q2/q3 swapped", _swap_q2_q3(s.path, work / f"swap{seed}"))):
            res, t = _timed(load_dataset(path))
            row = {"seed": seed, "mistake": mistake, **_summary(res), "time_s": t,
                   "failed": [c.name for c in (res.verdict.checks if res.verdict else []) if c.status == "fail"],
                   "warned": [c.name for c in (res.verdict.checks if res.verdict else []) if c.status == "warn"]}
            rows.append(row)
            log(f"  seed {seed} {mistake}: {row['verdict']} {row['model']} {row['prior_scale']} "
                f"held-out {row['held_out_mean_mm']:.4f} mm, failed {row['failed']}, warned {row['warned']} "
                f"({t:.1f} s)")
    summary = {}
    for mistake in ("clean", "ur5 robot file", "q2/q3 swapped"):
        r = [x for x in rows if x["mistake"] == mistake]
        summary[mistake] = {"n": len(r), "calibrated": sum(x["verdict"] == "calibrated" for x in r),
                            "not_trusted": sum(x["verdict"] == "not trusted" for x in r)}
    return {"rows": rows, "summary": summary}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "datasets" / "ipa-ur10-lasertracker")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "study-tracker-defaults.json")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--skip-series", action="store_true")
    args = ap.parse_args()
    t0 = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - t0:6.0f} s] {msg}", flush=True)

    out = {"machine": machine_line()}
    with tempfile.TemporaryDirectory() as tmp:
        if not args.skip_series and (args.data / "Series_B").is_dir():
            out["series"] = series(args.data, Path(tmp), args.repeats, log)
        out["rendered"] = rendered(args.seeds, Path(tmp), log)
    out["total_s"] = time.perf_counter() - t0
    atomic_write_text(args.out, json.dumps(out, indent=1, default=str) + "\n")
    log(f"wrote {args.out}")


if __name__ == "__main__":
    main()
