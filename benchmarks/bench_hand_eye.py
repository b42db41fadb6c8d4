"""Budget of the default hand-eye-only solve (issue 18): its CPU time over one plain hand-eye graph solve.

For each set the hand-eye problem is built once (detection, split), then, back to back in this process,
``--repeats`` times each:

* plain: one hand-eye graph solve of the calibration images — reported tool poses held, the declared camera,
  no outlier stages, no noise re-estimation, no CV (``solve_hand_eye_problem`` with those options);
* default: ``solve_hand_eye_problem(p, "graph", {})``, what ``fgcal solve`` runs on a hand-eye dataset (outlier
  gate + refit with its threshold CV, tool-pose prior CV, declared camera vs refined intrinsics CV, image
  rejection CV, trust checks).

CPU time (``time.process_time``) of this process, median of the repeats; the ratio default / plain is printed and
written to ``--out`` (JSON) with the load average, and beside it the ratio of the fastest repeats (``ratio_min``:
on a loaded machine a repeat's CPU time grows with the contention, by up to 2x here, the fastest least). Sets: the
real ROS-I ChArUco hand-eye set in ``../shared`` (``--splits``: split seeds) and a rendered corner-level eye-in-hand
set without declared tool sigmas (the tests' ``make_dataset``), clean and with the declared fx, fy 5 % off
(``--render``).

``--save FILE`` writes each default solve's choices, held-out reprojection and verdict; ``--against FILE`` prints
the differences from such a file (a change must not move them):

    .venv/bin/python benchmarks/bench_hand_eye.py --splits 0 1 2 3 4 --repeats 3 --out /tmp/bench-hand-eye.json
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

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks._budget_report import add_output_arguments, finish  # noqa: E402

REAL = REPO.parent / "shared" / "datasets" / "ical-charuco-static" / "test_set_charuco"
#: the budget of issue 18: the default solve at most this many plain solves
BUDGET = 3.0


def plain_options() -> dict:
    """The plain graph solve: poses held, declared camera, no outlier stages, no noise rounds."""
    return {"outliers": None, "estimate_intrinsics": False, "estimate_noise": False, "tool_pose_prior": "declared"}


def fingerprint(result) -> dict:  # noqa: ANN001 - CalibrationResult
    """What a budget change must not move: the choices, the held-out reprojection, the verdict."""
    choices = {c.what: c.chosen for c in result.choices}
    intr = next((c for c in result.choices if c.what == "intrinsics"), None)
    ratio = {}
    if intr and len(intr.rows) == 2:
        ratio = {k: intr.rows[1].get(k) for k in ("declared_over_refined", "declared_over_refined_lower")}
    return {"choices": choices, "tool_sigma": result.options.get("tool_sigma_m"),
            "validation_px": result.validation_reprojection_rms_px,
            "verdict": result.verdict.status if result.verdict is not None else None,
            "intrinsics_ratio": ratio, "outliers": {} if result.outliers is None else result.outliers.to_dict()}


def time_pair(p, repeats: int) -> dict:  # noqa: ANN001 - HandEyeProblem
    """Plain and default back to back ``repeats`` times: CPU seconds each, medians, ratio, the last default."""
    from dataclasses import replace

    from fgcal import solve_hand_eye_problem

    held = replace(p, tool_sigma_m=0.0, tool_sigma_rad=0.0)
    plain, default, res = [], [], None
    for _ in range(repeats):
        t0 = time.process_time()
        solve_hand_eye_problem(held, "graph", plain_options())
        t1 = time.process_time()
        res = solve_hand_eye_problem(p, "graph", {})
        t2 = time.process_time()
        plain.append(t1 - t0)
        default.append(t2 - t1)
    mp, md = statistics.median(plain), statistics.median(default)
    return {"plain_s": plain, "default_s": default, "plain_median_s": mp, "default_median_s": md,
            "ratio": md / mp, "ratio_min": min(default) / min(plain), "fingerprint": fingerprint(res)}


def real_problems(splits: list[int], tmp: Path, real: Path = REAL):  # noqa: ANN201
    import fgcal

    ds = fgcal.load_dataset(fgcal.import_ical_charuco(real, tmp / "ical"))
    for seed in splits:
        yield f"real split {seed}", fgcal.hand_eye_problem(ds, refine="subpix", split_seed=seed)[0]


def rendered_problems(tmp: Path):  # noqa: ANN201
    import fgcal
    from tests.test_handeye_only import CAMERA, make_dataset

    root, _ = make_dataset(tmp / "clean", m=24, seed=0, declare_tool_sigma=False)
    yield "rendered clean", fgcal.hand_eye_problem(fgcal.load_dataset(root))[0]
    wrong = {**CAMERA.to_dict(), "fx": 1.05 * CAMERA.fx, "fy": 1.05 * CAMERA.fy}
    root, _ = make_dataset(tmp / "fx5", m=24, seed=0, declare_tool_sigma=False, yaml_extra={"camera": wrong})
    yield "rendered fx fy +5 %", fgcal.hand_eye_problem(fgcal.load_dataset(root))[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--splits", type=int, nargs="*", default=[0, 1, 2, 3, 4], help="real set split seeds")
    ap.add_argument("--real", type=Path, default=REAL, help="the ROS-I test_set_charuco folder")
    ap.add_argument("--render", action=argparse.BooleanOptionalAction, default=True, help="the rendered sets too")
    ap.add_argument("--repeats", type=int, default=3)
    add_output_arguments(ap)
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    load0 = os.getloadavg()
    rows: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        sets = list(real_problems(args.splits, Path(tmp), args.real)) if args.splits and args.real.is_dir() else []
        if args.render:
            sets += list(rendered_problems(Path(tmp)))
        for name, p in sets:
            rows[name] = time_pair(p, args.repeats)
            r = rows[name]
            print(f"{name}: plain {r['plain_median_s']:.3f} s, default {r['default_median_s']:.3f} s CPU "
                  f"(median of {args.repeats}) -> {r['ratio']:.2f}x (budget {BUDGET:g}x; fastest repeats "
                  f"{r['ratio_min']:.2f}x); "
                  f"{json.dumps(r['fingerprint'], default=str)}", flush=True)
    finish(args, load0, rows, "sets", BUDGET, "validation_px", "px",
           tail="; fastest repeats " + ", ".join(f"{r['ratio_min']:.2f}x" for r in rows.values()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
