"""The ``+periodic`` error-model term (issue 18): does the tracker's cross-validation pick it where the truth has it,
leave it where it does not, and what does it do on the real UR10 series?

Usage: ``python studies/study_periodic.py [--data DIR] [--out docs/studies/study-periodic.json] [--seeds 10]
[--skip-series] [--skip-tried]``.

Each default solve runs twice: with the default candidates (``before``: :data:`DEFAULT_CANDIDATES`) and with the opt-in
periodic candidates added (``now``: + :data:`PERIODIC_CANDIDATES`). CPU times are ``time.process_time`` of this
process (the machine is shared; wall times vary 2x with the load).

1. Series B, the dataset's 80/20 split by configuration (seed 0, what ``fgcal solve`` does; the CV sees the 80 %
   only): the default, its CV table, held-out mean; then calibrated on all of B, only ``T_tracker_base`` re-fitted on
   D and on a 1500-row subsample of A (as studies/study_tracker_defaults.py). ``tried``: fixed models (no CV, declared
   whitening) to show what the periodic term can and cannot do on B — never used to choose anything.
2. Rendered tracker sets with the simulator's ``joint_periodic`` effect in the truth (tests/tracker_sets.py,
   ``compliant`` truth: line errors + compliance 12 / 15 µrad/Nm, plus harmonics 1 and 2 of 1e-4 / 3e-5 rad on every
   joint, phases from the seed — :data:`fgcal.sim.variants.REALISTIC`): what the CV picks, the amplitudes it
   recovers, the held-out error against the truth; and the periodic model given at ridges none / 1 / 0.01 (its own
   0.2 mrad prior at both): how much that prior shrinks amplitudes of 100 / 30 µrad.
3. Exact-model renders (``perturbed`` truth, no periodic error: the 20-seed table of docs/tracker.md): the CV must not
   pick the term, and the truth error must stay within 1.1x of ``before``.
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

import fgcal.solvers.tracker.tracker_choices as tracker_choices  # noqa: E402
from fgcal import (  # noqa: E402
    atomic_write_text,
    calibration_rows,
    import_ipa_series,
    load_dataset,
    load_ipa_series,
    solve_measurements,
    split_by_pose,
)
from fgcal.experiments import (  # noqa: E402
    DEFAULT_CANDIDATES,
    PERIODIC_CANDIDATES,
    REALISTIC,
    JointPeriodic,
)
from studies.study_tracker_defaults import _transfer  # noqa: E402 - B -> A / D with T_tracker_base re-fitted
from tests.tracker_sets import tracker_set, truth_error_mm  # noqa: E402
from tools._machine import machine_line  # noqa: E402

BEFORE = DEFAULT_CANDIDATES
WITH_PERIODIC = DEFAULT_CANDIDATES + PERIODIC_CANDIDATES
#: fixed models tried on B (no CV): the CV's periodic candidates at the scales the ridge grid has, the periodic term on
#: every joint but wrist 3 (which the identifiability check drops: the k-fold best) and a third harmonic
TRIED = (("dh+compliance[2,3]+periodic[1,3-5]x1", 1.0), ("dh+compliance[2,3]+periodic[1,3-5]x1", 0.01),
         ("dh+compliance[2,3]+periodic[3,4]x2", 1.0), ("dh+compliance[2,3]+periodic[3]x3", 1.0),
         ("dh+compliance[2,3]+periodic[1-5]x1", 0.01), ("dh+compliance[2,3]+periodic[1-5]x2", 1.0))


def _solve(ds, candidates: tuple[str, ...], **kw) -> tuple[object, float]:  # noqa: ANN001
    tracker_choices.DEFAULT_CANDIDATES = candidates
    t = time.process_time()
    try:
        res = solve_measurements(ds, **kw)
    finally:
        tracker_choices.DEFAULT_CANDIDATES = DEFAULT_CANDIDATES
    return res, time.process_time() - t


def _summary(res, cpu: float) -> dict:  # noqa: ANN001 - CalibrationResult
    val = res.metrics.get("validation") or {}
    return {"model": res.options.get("model"), "prior_scale": res.options.get("prior_scale"),
            "sigma_xyz": res.options.get("sigma_xyz"), "sigma_rot": res.options.get("sigma_rot"),
            "verdict": res.verdict.status if res.verdict else None, "held_out_mean_mm": val.get("position_mean_mm"),
            "cal_mean_mm": res.metrics["calibration"]["position_mean_mm"], "cpu_s": cpu,
            "choices_s": res.timings.get("choices"),
            "periodic_amplitude_urad": res.metrics.get("model", {}).get("periodic_amplitude_urad")}


def _table(res) -> list[dict]:  # noqa: ANN001
    rows = (res.metrics.get("model_selection") or {}).get("rows") or []
    return [{"model": r["model"], "prior_scale": r["prior_scale"], "free_parameters": r["free_parameters"],
             "blocked_mean_mm": r["blocked"]["mean_mm"], "kfold_mean_mm": r["kfold"]["mean_mm"]} for r in rows]


def series(data: Path, work: Path, tried: bool, log) -> dict:  # noqa: ANN001
    ds = load_dataset(import_ipa_series(data / "Series_B", work / "B"))
    all_cal = replace(ds, samples=replace(ds.samples, split=np.full(len(ds.samples.split), "calibration")))
    A, D = load_ipa_series(data / "Series_A", max_rows=1500, seed=0), load_ipa_series(data / "Series_D")
    out: dict = {}
    for name, cands in (("before", BEFORE), ("now", WITH_PERIODIC)):
        r, cpu = _solve(ds, cands)
        t, _ = _solve(all_cal, cands)
        out[name] = {**_summary(r, cpu), "cv_table": _table(r), "all_of_B_model": t.options.get("model"),
                     "B_to_D_mean_mm": _transfer(t, D), "B_to_A_mean_mm": _transfer(t, A)}
        o = out[name]
        log(f"  B {name}: {o['model']} {o['prior_scale']} held-out {o['held_out_mean_mm']:.4f} mm "
            f"(cal {o['cal_mean_mm']:.4f}), B -> D {o['B_to_D_mean_mm']:.3f}, B -> A {o['B_to_A_mean_mm']:.3f}, "
            f"CPU {cpu:.1f} s")
    if tried:
        out["tried"] = []
        for model, scale in TRIED:
            kw = {"model": model, "prior_scale": scale, "estimate_noise": False}
            r, cpu = _solve(ds, WITH_PERIODIC, **kw)
            t, _ = _solve(all_cal, WITH_PERIODIC, **kw)
            row = {**_summary(r, cpu), "B_to_D_mean_mm": _transfer(t, D), "B_to_A_mean_mm": _transfer(t, A)}
            out["tried"].append(row)
            log(f"  tried {model} {scale}: held-out {row['held_out_mean_mm']:.4f} (cal {row['cal_mean_mm']:.4f}), "
                f"B -> D {row['B_to_D_mean_mm']:.3f}, B -> A {row['B_to_A_mean_mm']:.3f}")
    return out


def _validation_rows(ds) -> np.ndarray:  # noqa: ANN001
    s = ds.samples
    return ~calibration_rows(s.split, s.pose_id, None, where="samples.csv",
                             draw=lambda seed: split_by_pose(s.pose_id, 0.8, seed)[0])


#: the rendered periodic truth fitted with the periodic model given at these ridges (None: no prior; the periodic
#: coefficients keep their own 0.2 mrad prior at every other scale): how much the prior shrinks amplitudes of its size
BIAS_SCALES = (None, 1.0, 0.01)
BIAS_MODEL = "dh+compliance[2,3]+periodic[1-6]x2"


def _prior_bias(ds, s, seed: int, log) -> dict:  # noqa: ANN001 - Dataset, TrackerSet
    out: dict = {"seed": seed}
    T = s.truth.joint_periodic
    for whitening, kw in (("estimated", {}), ("declared", {"estimate_noise": False})):
        for scale in BIAS_SCALES:
            r, _ = _solve(ds, DEFAULT_CANDIDATES, model=BIAS_MODEL, prior_scale=scale, **kw)
            C = r.robot.joint_periodic
            ratio = np.hypot(C[..., 0], C[..., 1]) / np.hypot(T[:, :2, 0], T[:, :2, 1])   # (joints, harmonics)
            key = f"{whitening} {scale}"
            out[key] = {"coefficient_error_urad": float(1e6 * np.abs(C - T[:, :2]).max()),
                        "amplitude_ratio": ratio.mean(axis=0).tolist(), "sigma_xyz": r.options.get("sigma_xyz")}
            log(f"  seed {seed} {BIAS_MODEL} {whitening} whitening (sigma_xyz {r.options.get('sigma_xyz')}), "
                f"prior scale {scale}: coef. error {out[key]['coefficient_error_urad']:.1f} µrad, amplitude est. / "
                f"truth per harmonic {np.round(ratio.mean(axis=0), 3).tolist()}")
    return out


def rendered(seeds: int, work: Path, log) -> dict:  # noqa: ANN001
    amp = np.tile(REALISTIC["periodic_amplitude_rad"], (6, 1))
    rows, bias = [], []
    for seed in range(seeds):
        phase = np.random.default_rng([seed, 101]).uniform(0, 2 * np.pi, amp.shape)
        sets = (("periodic", tracker_set(work / f"periodic{seed}", seed=seed, truth="compliant",
                                         periodic=JointPeriodic(amp, phase))),
                ("exact", tracker_set(work / f"exact{seed}", seed=seed)))
        for truth, s in sets:
            ds = load_dataset(s.path)
            val = _validation_rows(ds)
            for name, cands in (("before", BEFORE), ("now", WITH_PERIODIC)):
                r, cpu = _solve(ds, cands)
                row = {"seed": seed, "truth": truth, "candidates": name, **_summary(r, cpu),
                       "truth_error_mm": truth_error_mm(r, s, np.flatnonzero(val))}
                if truth == "periodic" and r.robot.joint_periodic is not None:
                    C, T = r.robot.joint_periodic, s.truth.joint_periodic
                    k = C.shape[1]
                    row["coefficient_error_urad"] = float(1e6 * np.abs(C - T[:, :k]).max())
                    row["amplitude_est_urad"] = (1e6 * np.hypot(C[..., 0], C[..., 1])).round(1).tolist()
                rows.append(row)
            if truth == "periodic":
                bias.append(_prior_bias(ds, s, seed, log))
                log(f"  seed {seed} {truth} {name}: {row['verdict']} {row['model']} {row['prior_scale']} truth error "
                    f"{row['truth_error_mm']:.4f} mm, held-out {row['held_out_mean_mm']:.4f} mm, "
                    f"coef. error {row.get('coefficient_error_urad', float('nan')):.1f} µrad ({cpu:.1f} s CPU)")
    summary = {}
    for truth in ("periodic", "exact"):
        now = [x for x in rows if x["truth"] == truth and x["candidates"] == "now"]
        before = [x for x in rows if x["truth"] == truth and x["candidates"] == "before"]
        ratio = [a["truth_error_mm"] / b["truth_error_mm"] for a, b in zip(now, before, strict=True)]
        summary[truth] = {"n": len(now), "periodic_chosen": sum("periodic" in x["model"] for x in now),
                          "calibrated": sum(x["verdict"] == "calibrated" for x in now),
                          "truth_error_now_median_mm": float(np.median([x["truth_error_mm"] for x in now])),
                          "truth_error_before_median_mm": float(np.median([x["truth_error_mm"] for x in before])),
                          "ratio_now_before_max": float(np.max(ratio)),
                          "ratio_now_before_median": float(np.median(ratio)),
                          "cpu_now_median_s": float(np.median([x["cpu_s"] for x in now])),
                          "cpu_before_median_s": float(np.median([x["cpu_s"] for x in before]))}
        log(f"  {truth}: {summary[truth]}")
    keys = [k for k in (bias[0] if bias else {}) if k != "seed"]
    summary["prior_bias"] = {
        k: {"coefficient_error_median_urad": float(np.median([b[k]["coefficient_error_urad"] for b in bias])),
            "coefficient_error_max_urad": float(np.max([b[k]["coefficient_error_urad"] for b in bias])),
            "amplitude_ratio_median": np.median([b[k]["amplitude_ratio"] for b in bias], axis=0).round(3).tolist()}
        for k in keys}
    log(f"  prior bias: {summary['prior_bias']}")
    return {"amplitude_rad": amp.tolist(), "rows": rows, "prior_bias": bias, "summary": summary}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "datasets" / "ipa-ur10-lasertracker")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "studies" / "study-periodic.json")
    ap.add_argument("--seeds", type=int, default=10, help="rendered seeds (0: skip the renders)")
    ap.add_argument("--skip-series", action="store_true")
    ap.add_argument("--skip-tried", action="store_true")
    args = ap.parse_args()
    t0 = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - t0:6.0f} s] {msg}", flush=True)

    out = {"machine": machine_line(), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
           "load_average": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        if not args.skip_series and (args.data / "Series_B").is_dir():
            out["series"] = series(args.data, Path(tmp), not args.skip_tried, log)
        if args.seeds > 0:
            out["rendered"] = rendered(args.seeds, Path(tmp), log)
    out["total_s"] = time.perf_counter() - t0
    atomic_write_text(args.out, json.dumps(out, indent=1, default=str) + "\n")
    log(f"wrote {args.out}")


if __name__ == "__main__":
    main()
