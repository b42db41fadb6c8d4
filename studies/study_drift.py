"""Acceptance study of the drift check (issue 23): does ``fgcal check`` name the part that moved?

The drifts are :func:`fgcal.sim.drift.drifted`'s. Per setup (the eye-to-hand paper cell with the RAM target;
the eye-in-hand UR5 with a 5x4 ArUco grid board, the cells of benchmarks/bench_plan.py) and seed: a corner-level
calibration (``--n-cal`` random feasible poses, the default graph solve), ``--n-check`` check poses planned for
it (:func:`fgcal.plan.check_poses.plan_check_poses`), and the check set simulated at those poses for each case:

* ``none``: nothing changed (plus ``--repeats`` more noise draws of the check set, for the false-alarm rate);
* ``camera``: the camera bumped by 1 mm and 0.2° (random directions, in the camera's own frame);
* ``offset``: joint ``--joint``'s zero moved by +0.3 mrad (the encoder reads 0.3 mrad less);
* ``intrinsics``: fx +0.5 %;
* ``heating``: the whole arm 0.1 mm longer on its longest link (every length scaled by the same strain).

Scored: the verdict, the hypothesis named (right: ``camera`` / ``offset:<joint>`` / ``intrinsics`` / family
``kinematics``), its size against the truth (within 2σ), and for ``none`` STILL GOOD.

    .venv/bin/python studies/study_drift.py --seeds 20 --out docs/studies/study-drift.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.bench_plan import make_cell  # noqa: E402
from fgcal import (  # noqa: E402
    CheckOptions,
    CheckPlanOptions,
    camera_check_data,
    check_data,
    plan_check_poses,
    sample_candidates,
    simulate_corner_problem,
    solve_problem,
)
from fgcal.experiments import (  # noqa: E402
    DRIFT_CASES,  # noqa: E402
    DriftSizes,
    drifted,
)


def right(case: str, best: str | None, family: str | None, joint: int) -> bool:
    return {"none": best is None, "camera": best == "camera", "offset": best == f"offset:{joint}",
            "intrinsics": best == "intrinsics", "heating": family == "kinematics"}[case]


def within(case: str, fit, truth: dict) -> bool | None:  # noqa: ANN001 - HypothesisFit
    """The named hypothesis' size within 2σ of the truth (None where it does not apply)."""
    if fit is None or case == "none" or not right(case, fit.key, fit.family, truth.get("joint", 2)):
        return None
    keys = {"camera": ("translation_mm", "rotation_deg"), "offset": ("offset_mrad",), "intrinsics": ("fx_px",),
            "heating": ("strain_ppm",) if fit.key == "thermal" else ()}[case]
    if not keys:
        return None
    return all(abs(fit.size[k][0] - truth[k]) <= 2 * fit.size[k][1] for k in keys)


def run_seed(kind: str, seed: int, args: argparse.Namespace) -> list[dict]:
    scene, cell, rules, box = make_cell(kind, seed)
    rng = np.random.default_rng(seed)
    Q_cal = sample_candidates(cell, args.n_cal, rng, rules, box).Q
    t0 = time.perf_counter()
    prob = simulate_corner_problem(scene, Q_cal, np.ones(len(Q_cal), bool), rng, pixel_sigma_px=args.pixel_sigma,
                                   joint_sigma_rad=args.joint_sigma)
    res = solve_problem(prob, "graph")
    t_cal = time.perf_counter() - t0
    ne = res.noise_estimation
    scale = ne.estimated["corners"] / ne.declared["corners"]
    jsig = ne.estimated.get("encoder", args.joint_sigma)
    t0 = time.perf_counter()
    if args.random_poses:
        Q_chk = sample_candidates(cell, args.n_check, np.random.default_rng(500 + seed), rules, box).Q
    else:
        Q_chk = plan_check_poses(res, args.n_check, CheckPlanOptions(n_candidates=args.candidates, rules=rules,
                                                                     box=box, seed=seed, n_random=0)).Q
    t_plan = time.perf_counter() - t0
    opts = CheckOptions(false_alarm=args.false_alarm)
    rows = []
    draws = [(c, 0) for c in args.cases] + [("none", k) for k in range(1, args.repeats + 1)]
    for case, draw in draws:
        crng = np.random.default_rng([seed, DRIFT_CASES.index(case), draw])
        sc, offset, truth = drifted(scene, case, crng, DriftSizes(joint=args.joint))
        chk = simulate_corner_problem(sc, Q_chk, np.ones(len(Q_chk), bool), crng, pixel_sigma_px=args.pixel_sigma,
                                      joint_sigma_rad=args.joint_sigma)
        chk = replace(chk, joints=chk.joints + offset[None])
        t0 = time.perf_counter()
        out = check_data(res, camera_check_data(res, chk, scale, jsig), opts)
        fit = out.fit(out.best) if out.best else None
        row = {"cell": kind, "seed": seed, "case": case, "draw": draw, "verdict": out.verdict, "best": out.best,
               "family": None if fit is None else fit.family, "explained": out.explained,
               "right": right(case, out.best, None if fit is None else fit.family, args.joint),
               "size_within_2sigma": within(case, fit, truth), "truth": truth,
               "size": None if fit is None else {k: list(v) for k, v in fit.size.items()},
               "indistinguishable": out.indistinguishable, "chi2": out.chi2, "dof": out.dof,
               "p_value": out.p_value, "measured_rms_px": out.measured_rms.get("px"),
               "predicted_rms_px": out.predicted_rms.get("px"),
               "camera_detectable": out.fit("camera").detectable,
               "detectable": {k: out.fit(k).detectable for k in ("camera", "intrinsics", f"offset:{args.joint}",
                                                                  "length:1", "thermal")},
               "check_s": time.perf_counter() - t0,
               "calibration_s": t_cal, "plan_s": t_plan, "n_poses": out.n_poses,
               "ranking": [(h.key, round(h.criterion, 2), round(h.lr, 2), h.dof) for h in
                           sorted((h for h in out.hypotheses if h.dof), key=lambda h: h.criterion)[:5]]}
        if case == "camera" and row["right"]:       # the multivariate "within 2σ": a 6-D Mahalanobis distance
            from scipy import stats

            err = fit.estimate - np.array(truth["phi"])
            d2 = float(err @ np.linalg.pinv(fit.covariance) @ err)
            row["mahalanobis2_6d"] = d2
            row["within_2sigma_6d"] = d2 <= float(stats.chi2.ppf(stats.chi2.cdf(4, 1), 6))
        if case == "heating":
            th = out.fit("thermal")
            row["thermal"] = {"size": {k: list(v) for k, v in th.size.items()}, "significant": th.significant}
        rows.append(row)
        if draw == 0:
            print(json.dumps({k: row[k] for k in ("cell", "seed", "case", "verdict", "best", "right",
                                                  "size_within_2sigma", "ranking")}), flush=True)
    return rows


def summarise(rows: list[dict]) -> dict:
    out = {}
    for kind in dict.fromkeys(r["cell"] for r in rows):
        for case in DRIFT_CASES:
            sel = [r for r in rows if r["cell"] == kind and r["case"] == case and r["draw"] == 0]
            if not sel:
                continue
            s = {"n": len(sel), "right": sum(r["right"] for r in sel),
                 "verdicts": {v: sum(r["verdict"] == v for r in sel) for v in {r["verdict"] for r in sel}},
                 "named": {b: sum(r["best"] == b for r in sel) for b in {str(r["best"]) for r in sel}}}
            sized = [r["size_within_2sigma"] for r in sel if r["right"] and r["size_within_2sigma"] is not None]
            s["size_within_2sigma"] = f"{sum(sized)} of {len(sized)}"
            six = [r["within_2sigma_6d"] for r in sel if "within_2sigma_6d" in r]
            if six:
                s["within_2sigma_6d"] = f"{sum(six)} of {len(six)}"
            out[f"{kind} {case}"] = s
        extra = [r for r in rows if r["cell"] == kind and r["case"] == "none"]
        fa = sum(r["verdict"] == "DRIFTED" for r in extra)
        out[f"{kind} false alarms (all no-drift draws)"] = f"{fa} of {len(extra)}"
    return out


def main() -> None:
    from tools._machine import machine_line

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cells", nargs="+", default=["eye-to-hand", "eye-in-hand"])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--n-cal", type=int, default=50, help="calibration poses")
    ap.add_argument("--n-check", type=int, default=8, help="check poses")
    ap.add_argument("--candidates", type=int, default=2000, help="feasible candidates of the check plan")
    ap.add_argument("--random-poses", action="store_true", help="random feasible check poses instead of planned")
    ap.add_argument("--pixel-sigma", type=float, default=0.05, help="corner noise [px]")
    ap.add_argument("--joint-sigma", type=float, default=2e-5, help="encoder noise [rad]")
    ap.add_argument("--joint", type=int, default=2, help="1-based joint of the offset case")
    ap.add_argument("--cases", nargs="+", default=list(DRIFT_CASES), choices=DRIFT_CASES)
    ap.add_argument("--repeats", type=int, default=5, help="extra no-drift noise draws per seed (false alarms)")
    ap.add_argument("--false-alarm", type=float, default=0.01)
    ap.add_argument("--out", help="write rows + summary as JSON")
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows = []
    for kind in args.cells:
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            rows += run_seed(kind, seed, args)
    summary = summarise(rows)
    meta = {"machine": machine_line(), "wall_s": time.perf_counter() - t0, "args": vars(args)}
    print(json.dumps(summary, indent=1))
    print(json.dumps(meta))
    if args.out:
        Path(args.out).write_text(json.dumps({"meta": meta, "summary": summary, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
