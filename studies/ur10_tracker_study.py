"""UR10 + laser tracker study on the IPA series: nominal vs staged vs graph, within and across series.

Usage: ``python studies/ur10_tracker_study.py [--data DIR] [--rows-a 1500] [--seed 0]``. Prints a Markdown table
of validation errors (mean / RMS / max position [mm], mean orientation [deg]); skips cleanly when the data
folder is missing.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fgcal import TrackerOptions, load_ipa_series, load_robot  # noqa: E402
from fgcal.experiments import evaluate_across_series, evaluate_within_series  # noqa: E402
from tools._machine import cpu_model  # noqa: E402

DEFAULT_DATA = ROOT.parent / "shared" / "datasets" / "ipa-ur10-lasertracker"
#: whitening at the level of the remaining model error (per axis), not the tracker's 0.01 mm: the Huber
#: threshold (3 sigma) then flags the ~2 mm outliers and not every measurement
SIGMA_XYZ_M = 2.5e-4
SIGMA_ROT_RAD = 5e-4

VARIANTS = {
    "graph": TrackerOptions(model="dh", compute_covariance=False),             # unit axis, zero pitch
    "graph, free pitch": TrackerOptions(model="poe", compute_covariance=False),  # He et al.'s 6 per joint
    "graph, free gains + pitch": TrackerOptions(model="poe+gains", compute_covariance=False),
}


def _machine() -> str:
    cpu = cpu_model()
    date = subprocess.run(["date", "-u"], capture_output=True, text=True).stdout.strip()
    return f"{os.cpu_count()} cores, {cpu}, Python {platform.python_version()}, {date}"


def _rows(label: str, results: dict) -> list[str]:
    out = []
    for method, r in results.items():
        c, v = r["calibration"], r["validation"]
        out.append(f"| {label} | {method} | {c['position_mean_mm']:.3f} | {v['position_mean_mm']:.3f} | "
                   f"{v['position_rms_mm']:.3f} | {v['position_max_mm']:.3f} | {v['orientation_mean_deg']:.4f} | "
                   f"{r['status']} | {r['time_s']:.1f} |")
    return out


def _run(fn, *args, **kw) -> dict:
    res = fn(*args, methods=("nominal", "staged", "graph"), **kw)
    for name, opts in VARIANTS.items():
        if name == "graph":
            continue
        res[name] = fn(*args, methods=("graph",), options=opts, **kw)["graph"]
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder with Series_A, Series_B, Series_D")
    ap.add_argument("--rows-a", type=int, default=1500, help="random subsample of Series A (11,910 rows)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if not (args.data / "Series_B").is_dir():
        print(f"skipped: data folder {args.data} not found")
        return 0
    robot = load_robot(ROOT / "configs" / "robots" / "ur10.yaml")
    t0 = time.perf_counter()
    series = {"A": load_ipa_series(args.data / "Series_A", max_rows=args.rows_a, seed=args.seed),
              "B": load_ipa_series(args.data / "Series_B"), "D": load_ipa_series(args.data / "Series_D")}
    sig = (SIGMA_XYZ_M, SIGMA_ROT_RAD)
    lines = [f"machine: {_machine()}", f"whitening: sigma_xyz {sig[0] * 1e3:g} mm, sigma_rot {sig[1]:g} rad, "
             "Huber k = 3", "",
             "| validation | method | cal mean [mm] | val mean [mm] | val RMS [mm] | val max [mm] | "
             "val mean [deg] | status | time [s] |", "|---|---|---|---|---|---|---|---|---|"]
    for name, s in series.items():
        res = _run(evaluate_within_series, robot, s.Q, s.T_tracker_probe, s.pose_id, s.T_tool_probe_init, *sig,
                   calibration_fraction=0.8, seed=args.seed)
        lines += _rows(f"{name} 80/20 (n={len(s)})", res)
    # D keeps the probe axis within 0.3 deg of one direction: its axial probe offset is not determined (the
    # nominal fit puts the probe at 222 mm), so D -> B refits the probe as well as the base
    for a, b, probe in (("B", "D", False), ("B", "A", False), ("D", "B", True)):
        sa, sb = series[a], series[b]
        res = _run(evaluate_across_series, robot, sa.Q, sa.T_tracker_probe, sb.Q, sb.T_tracker_probe,
                   sa.T_tool_probe_init, *sig, refit_probe=probe)
        lines += _rows(f"cal {a} -> {b} ({'base + probe' if probe else 'base'} refit)", res)
    lines.append("")
    lines.append(f"total {time.perf_counter() - t0:.0f} s")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
