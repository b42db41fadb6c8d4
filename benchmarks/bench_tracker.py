"""Budget of the default tracker solve (issue 18): its CPU time over one graph solve of the model it chose.

For each UR10 laser-tracker series in ``../shared`` (``--series``, default B and A; imported once with
``fgcal.import_ipa_series``), back to back in this process, ``--repeats`` times each:

* default: ``solve_measurements(ds)``, what ``fgcal solve`` runs on a tracker dataset (error model, joint harmonics,
  prior scale and whitening by CV on the calibration rows, the graph, the outlier refit, the trust checks);
* graph: one graph solve of the model the default chose, with its prior scale and whitening
  (``solve_measurements(ds, model=..., prior_scale=..., sigma_xyz=..., sigma_rot=..., estimate_noise=False,
  outliers=False)``): nothing chosen, no refit.

CPU time (``time.process_time``) of this process, median of the repeats (after one untimed pair: ``--no-warmup``
to time the first solves too); the ratio of the medians default / graph and each repeat's ratio are printed and
written to ``--out`` (JSON) with the load average. Run it with one BLAS thread (``OPENBLAS_NUM_THREADS=1``; set
here when unset, before numpy is imported). ``--save FILE`` writes each default solve's choices (model with its
harmonic pairs, prior scale, sigmas, each harmonic step: pair and kept) and held-out error; ``--against FILE`` prints
the differences from such a file (a speed change must not move the choices):

    .venv/bin/python benchmarks/bench_tracker.py --series B A --repeats 3 --out /tmp/bench-tracker.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks._budget_report import add_output_arguments, finish  # noqa: E402

DATA = REPO.parent / "shared" / "datasets" / "ipa-ur10-lasertracker"
#: the budget of issue 18: the default solve at most this many graph solves
BUDGET = 3.0


def graph_options(result) -> dict:  # noqa: ANN001 - CalibrationResult
    """One graph solve of what ``result`` (a default solve) chose: nothing decided, no outlier refit."""
    o = result.options
    return {"model": o["model"], "prior_scale": o["prior_scale"], "sigma_xyz": o["sigma_xyz"],
            "sigma_rot": o["sigma_rot"], "estimate_noise": False, "outliers": False}


def fingerprint(result) -> dict:  # noqa: ANN001 - CalibrationResult
    """What a budget change must not move: the choices (harmonic steps with their fold picks) and the held-out
    error."""
    o = result.options
    choices = {c.what: c.chosen for c in result.choices}
    harm = next((c for c in result.choices if c.what == "harmonics"), None)
    return {"model": o.get("model"), "prior_scale": o.get("prior_scale"), "sigma_xyz": o.get("sigma_xyz"),
            "sigma_rot": o.get("sigma_rot"), "choices": choices,
            "harmonic_steps": [[r["candidate"], r["chosen"]] for r in harm.rows] if harm else [],
            "held_out_mm": result.validation.position_mean_mm,
            "verdict": result.verdict.status if result.verdict is not None else None}


def time_pair(ds, repeats: int, warmup: bool = True) -> dict:  # noqa: ANN001 - Dataset
    """Default and graph back to back ``repeats`` times (after an untimed pair with ``warmup``): CPU seconds each,
    medians, ratio, the last default."""
    from fgcal import solve_measurements

    default, graph, res = [], [], None
    if warmup:      # the process's one-time imports and caches (both sides' first solve pays them): not timed
        solve_measurements(ds, **graph_options(solve_measurements(ds)))
    for _ in range(repeats):
        t0 = time.process_time()
        res = solve_measurements(ds)
        t1 = time.process_time()
        g = solve_measurements(ds, **graph_options(res))
        t2 = time.process_time()
        default.append(t1 - t0)
        graph.append(t2 - t1)
    md, mg = statistics.median(default), statistics.median(graph)
    return {"default_s": default, "graph_s": graph, "default_median_s": md, "graph_median_s": mg,
            "ratio": md / mg, "ratios": [d / g for d, g in zip(default, graph, strict=True)],
            "graph_held_out_mm": g.validation.position_mean_mm, "fingerprint": fingerprint(res)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--series", nargs="*", default=["B", "A"], help="IPA UR10 series letters")
    ap.add_argument("--data", type=Path, default=DATA, help="the ipa-ur10-lasertracker folder")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--warmup", action=argparse.BooleanOptionalAction, default=True,
                    help="an untimed default + graph solve per series first (one-time imports and caches)")
    add_output_arguments(ap)
    args = ap.parse_args(argv)
    import fgcal

    load0 = os.getloadavg()
    rows: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for s in args.series:
            src = next(args.data.rglob(f"Series_{s}"), None)
            if src is None:
                print(f"Series_{s}: not under {args.data}; skipped")
                continue
            ds = fgcal.load_dataset(fgcal.import_ipa_series(src, Path(tmp) / s))
            rows[s] = r = time_pair(ds, args.repeats, args.warmup)
            print(f"Series {s}: default {r['default_median_s']:.2f} s, graph {r['graph_median_s']:.2f} s CPU "
                  f"(median of {args.repeats}) -> {r['ratio']:.2f}x (runs "
                  + ", ".join(f"{x:.2f}x" for x in r["ratios"]) + f"; budget {BUDGET:g}x); load "
                  f"{os.getloadavg()[0]:.1f}; {json.dumps(r['fingerprint'], default=str)}", flush=True)
    finish(args, load0, rows, "series", BUDGET, "held_out_mm", "mm",
           {"warmup": args.warmup, "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS")})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
