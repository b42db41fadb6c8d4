"""The real UR10 + laser-tracker series as a calibration history (issue 23): B calibrated, then A and D as checks.

Series (../shared/datasets/ipa-ur10-lasertracker, PROVENANCE.md): A (July 2020, 11 910 rows, 23.2 °C), B (Nov 2020,
1 495 rows, 22.1 °C), D (Mar 2021, 632 rows, 20.8 °C); the tracker was placed anew for each series, so every check
refits the tracker base (a nuisance of every hypothesis). Steps:

1. import the three series; calibrate B with ``fgcal.solve`` (defaults: model dh + gravity compliance, 80 / 20 split
   by pose); add it to a history file (dated Nov 2020);
2. check against B's calibration: B's own held-out 20 % (a self-check: what "unchanged" looks like on real data),
   all of D, all of A and a 1500-row subsample of A; the D and A checks are recorded (dated by their series);
3. quick checks as a user would make them: ``--subsets`` random sets of ``--rows`` rows of each series;
4. the history report (``--report DIR``).

    .venv/bin/python studies/history_ur10.py --out docs/benchmarks/history-ur10.json [--report /tmp/ur10-history]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import fgcal  # noqa: E402
from fgcal import (  # noqa: E402
    CheckOptions,
    calibration_noise,
    check_data,
    tracker_check_data,
)

DATA = REPO.parent / "shared" / "datasets" / "ipa-ur10-lasertracker"
DATES = {"A": "2020-07-15", "B": "2020-11-15", "D": "2021-03-15"}
TEMPERATURE_C = {"A": 23.2, "B": 22.1, "D": 20.8}


def summary(out) -> dict:  # noqa: ANN001 - CheckResult
    ranked = sorted((h for h in out.hypotheses if h.dof), key=lambda h: h.criterion)[:4]
    return {"verdict": out.verdict, "best": out.best, "explained": out.explained,
            "indistinguishable": out.indistinguishable, "reasons": out.reasons, "n_rows": out.n_poses,
            "chi2": out.chi2, "dof": out.dof, "p_value": out.p_value, "measured_rms": out.measured_rms,
            "predicted_rms": out.predicted_rms,
            "ranking": [{"key": h.key, "lr": h.lr, "dof": h.dof, "criterion": h.criterion, "text": h.text}
                        for h in ranked],
            "thermal": out.fit("thermal").size, "offsets_mrad": {h.key: h.size.get("offset_mrad") for h in
                                                                 out.hypotheses if h.family == "offset" and h.dof}}


def rows_check(res, ds, rows: np.ndarray, opts: CheckOptions):  # noqa: ANN001, ANN201
    noise = calibration_noise(res)
    data = tracker_check_data(res, ds.samples.joints[rows], ds.samples.measured[rows], ds.measurement.type,
                              noise["sigma_xyz"], noise["sigma_rot"])
    return check_data(res, data, opts)


def main() -> None:
    from fgcal import calibration_rows, import_ipa_series, split_by_pose
    from tools._machine import machine_line

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rows", type=int, default=8, help="rows of a quick check")
    ap.add_argument("--subsets", type=int, default=20, help="quick checks per series")
    ap.add_argument("--report", help="write the history report here")
    ap.add_argument("--out", help="write the numbers as JSON")
    args = ap.parse_args()
    t0 = time.perf_counter()
    opts = CheckOptions(refit=False)
    out: dict = {"machine": machine_line(), "dates": DATES, "temperature_c": TEMPERATURE_C}
    with tempfile.TemporaryDirectory(prefix="ur10-history-") as tmp:
        tmp = Path(tmp)
        ds = {}
        for s in "ABD":
            import_ipa_series(DATA / f"Series_{s}", tmp / s)
            ds[s] = fgcal.load_dataset(tmp / s)
        db = tmp / "history.sqlite"
        res = fgcal.solve(ds["B"])
        res.save(tmp / "result-B")
        entry = fgcal.history.add(tmp / "result-B", "ipa/ur10", db, date=DATES["B"])
        out["calibration"] = {"entry": entry.id, "model": entry.error_model, "validation": res.validation.to_dict()}
        s = ds["B"].samples
        held_out = ~calibration_rows(s.split, s.pose_id, None, where="B", draw=lambda seed: split_by_pose(
            s.pose_id, 0.8, seed)[0])
        checks = {"B held-out 20 %": rows_check(res, ds["B"], np.nonzero(held_out)[0], opts)}
        for name, series in (("D (all)", "D"), ("A (all)", "A")):
            checks[name] = fgcal.check("ipa/ur10", ds[series], db=db, options=opts, date=DATES[series])
        sub = np.sort(np.random.default_rng(0).choice(len(ds["A"].samples.joints), 1500, replace=False))
        checks["A (1500-row subsample)"] = rows_check(res, ds["A"], sub, opts)
        out["checks"] = {k: summary(v) for k, v in checks.items()}
        for k, v in checks.items():
            print(f"{k}: " + "\n  ".join(v.lines()), flush=True)
        quick = {}
        rng = np.random.default_rng(1)
        for name, (series, pool) in {"B held-out": ("B", np.nonzero(held_out)[0]),
                                     "D": ("D", np.arange(len(ds["D"].samples.joints))),
                                     "A": ("A", np.arange(len(ds["A"].samples.joints)))}.items():
            runs = [rows_check(res, ds[series], np.sort(rng.choice(pool, args.rows, replace=False)), opts)
                    for _ in range(args.subsets)]
            quick[name] = {"verdicts": dict(Counter(r.verdict for r in runs)),
                           "best": dict(Counter(str(r.best) for r in runs)),
                           "camera_or_probe_detectable_mm": float(np.median(
                               [r.fit("probe").detectable.get("translation_mm", np.nan) for r in runs]))}
            print(name, quick[name], flush=True)
        out["quick_checks"] = {"rows": args.rows, "subsets": args.subsets, **quick}
        if args.report:
            from fgcal import HistoryDB, write_history_report

            with HistoryDB(db) as h:
                write_history_report(h, "ipa/ur10", args.report, force=True)
    out["wall_s"] = time.perf_counter() - t0
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=1, default=float))
    print(json.dumps({k: out[k] for k in ("machine", "wall_s")}))


if __name__ == "__main__":
    main()
