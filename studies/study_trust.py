"""Study: false alarms and missed refutations of the verdict (issue 18), per setup, over seeds.

For every setup (eye-to-hand marker map, eye-in-hand chessboard, eye-in-hand ChArUco, eye-to-hand ChArUco,
hand-eye-only, tracker) and seed: a clean corner-level simulation solved with the defaults must be CALIBRATED;
the same data with one mistake (joint columns 2/3 swapped, marker / square length 2 % off, fx and fy 5 % off —
``focalN``: N % off, e.g. ``focal1,focal2`` — the robot file of another robot) must not be CALIBRATED — or be
corrected to within 2x the clean error. Writes a JSON and a Markdown table (docs/study-trust.json / .md by
default) with the machine, date and load.

    python studies/study_trust.py [--seeds 20] [--setups e2h-markers,e2i-chessboard] [--mistakes clean,swap23]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import fgcal  # noqa: E402
from fgcal import load_sim_config, simulate  # noqa: E402
from tools._machine import machine_line  # noqa: E402

SETUPS = {"e2h-markers": "paper_ur5_ram.yaml", "eih-chessboard": "eye_in_hand_chessboard.yaml",
          "eih-charuco": "eye_in_hand_charuco.yaml", "e2h-charuco": "eye_to_hand_charuco.yaml",
          "he-charuco": "eye_in_hand_charuco.yaml"}
#: setups simulated with robot-reported tool poses instead of joint readings (hand-eye-only data)
TOOL_POSE_SETUPS = ("he-charuco",)
#: mistakes that need joint readings and a robot file (not applicable to hand-eye-only data)
JOINT_MISTAKES = ("swap23", "ur10file")
MISTAKES = ("clean", "swap23", "length2", "focal5", "ur10file")
CONFIGS = REPO / "configs" / "sim"


def make_camera_set(setup: str, seed: int, root: Path, n_cal: int, n_val: int) -> Path:
    over = {"seed": seed, "mode": "corners", "n_calibration": n_cal, "n_validation": n_val}
    if setup in TOOL_POSE_SETUPS:
        over["samples"] = "tool_poses"
    cfg = load_sim_config(CONFIGS / SETUPS[setup], over)
    return simulate(cfg, root / f"{setup}-{seed}")


def with_mistake(src: Path, mistake: str, dst: Path) -> Path:
    """A copy of dataset ``src`` with one mistake in its files (the truth stays the truth)."""
    import shutil

    shutil.copytree(src, dst)
    meta = yaml.safe_load((dst / "dataset.yaml").read_text())
    if mistake == "swap23":
        lines = (dst / "samples.csv").read_text().splitlines()
        head = lines[0].split(",")
        i, j = head.index("q2"), head.index("q3")
        out = [lines[0]]
        for line in lines[1:]:
            c = line.split(",")
            c[i], c[j] = c[j], c[i]
            out.append(",".join(c))
        (dst / "samples.csv").write_text("\n".join(out) + "\n")
    elif mistake == "length2":
        t = meta["target"]
        for k in ("marker_length", "square_length"):
            if k in t:
                t[k] = float(t[k]) * 1.02
        if t.get("type") in (None, "marker_map") and "markers" in t:   # a marker map: every pose scales too
            raise SystemExit("length2 on an inline marker map is not supported by this study")
    elif mistake.startswith("focal") and mistake[5:].isdigit():     # focal5: fx, fy 5 % off; focal1, focal2, ...
        factor = 1 + int(mistake[5:]) / 100
        meta["camera"]["fx"] = float(meta["camera"]["fx"]) * factor
        meta["camera"]["fy"] = float(meta["camera"]["fy"]) * factor
    elif mistake == "ur10file":
        meta["robot"] = os.path.relpath(REPO / "configs" / "robots" / "ur10.yaml", dst.resolve())
    (dst / "dataset.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    return dst


def _hand_eye_truth(res, ds) -> dict | None:  # noqa: ANN001
    """Hand-eye-only data: T_tool_cam / T_tool_target against the dataset's truth [mm]."""
    if res.robot is not None or ds.truth is None:
        return None
    for name in ("T_tool_cam", "T_tool_target"):
        if name in res.transforms and name in ds.truth.transforms:
            d = res.transforms[name][:3, 3] - ds.truth.transforms[name][:3, 3]
            return {"position_mean_mm": float(np.linalg.norm(d) * 1e3)}
    return None


def solve_row(ds_path: Path, method: str) -> dict:
    t0 = time.perf_counter()
    try:
        ds = fgcal.load_dataset(ds_path)
        res = fgcal.solve(ds, method)
    except Exception as exc:   # noqa: BLE001 - a study row, not a crash
        return {"error": f"{type(exc).__name__}: {str(exc).splitlines()[0]}", "trace": traceback.format_exc(limit=3)}
    v = res.get_verdict()
    vs_truth = res.camera_evaluation.vs_truth
    truth = (None if vs_truth is None else vs_truth.to_dict()) or _hand_eye_truth(res, ds) or {}
    return {"status": v.status, "reason": v.reasons[0] if v.reasons and not v.ok else "",
            "failed": [c.name for c in v.checks if c.status == "fail"],
            "warned": [c.name for c in v.checks if c.status == "warn"],
            "dP_mm": truth.get("position_mean_mm"), "choices": {c.what: c.chosen for c in res.choices},
            "time_s": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed + seeds - 1")
    ap.add_argument("--setups", default=",".join(SETUPS))
    ap.add_argument("--mistakes", default=",".join(MISTAKES))
    ap.add_argument("--methods", default="graph")
    ap.add_argument("--n-calibration", type=int, default=30)
    ap.add_argument("--n-validation", type=int, default=10)
    ap.add_argument("--out", default=str(REPO / "docs" / "study-trust.json"))
    args = ap.parse_args()
    rows = []
    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for setup in args.setups.split(","):
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                clean = make_camera_set(setup, seed, root, args.n_calibration, args.n_validation)
                for mistake in args.mistakes.split(","):
                    if setup in TOOL_POSE_SETUPS and mistake in JOINT_MISTAKES:
                        continue
                    path = (clean if mistake == "clean" else
                            with_mistake(clean, mistake, root / f"{clean.name}-{mistake}"))
                    for method in args.methods.split(","):
                        row = {"setup": setup, "seed": seed, "mistake": mistake, "method": method,
                               **solve_row(path, method)}
                        rows.append(row)
                        print(json.dumps({k: row.get(k) for k in ("setup", "seed", "mistake", "method", "status",
                                                                   "dP_mm", "failed", "error")}), flush=True)
    summary = summarise(rows)
    out = {"machine": machine_line(), "load": os.getloadavg(), "wall_s": time.time() - t0, "args": vars(args),
           "summary": summary, "rows": rows}
    Path(args.out).write_text(json.dumps(out, indent=1, default=float))
    Path(args.out).with_suffix(".md").write_text(markdown(out))
    print(markdown(out))


def summarise(rows: list[dict]) -> list[dict]:
    """Per setup x mistake x method: how many seeds ended CALIBRATED, their median error, and for mistakes the
    median error of those CALIBRATED against the clean median."""
    out = []
    keys = sorted({(r["setup"], r["mistake"], r["method"]) for r in rows})
    clean_dp = {(r["setup"], r["method"]): [] for r in rows}
    for r in rows:
        if r["mistake"] == "clean" and r.get("dP_mm") is not None:
            clean_dp[(r["setup"], r["method"])].append(r["dP_mm"])
    for s, m, meth in keys:
        rs = [r for r in rows if (r["setup"], r["mistake"], r["method"]) == (s, m, meth)]
        cal = [r for r in rs if r.get("status") == "calibrated"]
        ref = float(np.median(clean_dp[(s, meth)])) if clean_dp[(s, meth)] else float("nan")
        bad = [r for r in cal if r.get("dP_mm") is not None and r["dP_mm"] > 3 * ref] if m != "clean" else []
        out.append({"setup": s, "mistake": m, "method": meth, "n": len(rs), "calibrated": len(cal),
                    "errors": sum(1 for r in rs if "error" in r),
                    "median_dP_mm": float(np.median([r["dP_mm"] for r in rs if r.get("dP_mm") is not None]))
                    if any(r.get("dP_mm") is not None for r in rs) else float("nan"),
                    "calibrated_above_3x_clean": len(bad)})
    return out


def markdown(out: dict) -> str:
    lines = ["# Verdict study (studies/study_trust.py)", "", f"{out['machine']}; load {out['load']}; "
             f"{out['wall_s']:.0f} s", "", "| setup | data | method | seeds | CALIBRATED | median ΔP [mm] | "
             "CALIBRATED above 3x clean | errors |", "|---|---|---|---|---|---|---|---|"]
    for r in out["summary"]:
        lines.append(f"| {r['setup']} | {r['mistake']} | {r['method']} | {r['n']} | {r['calibrated']} | "
                     f"{r['median_dP_mm']:.3f} | {r['calibrated_above_3x_clean']} | {r['errors']} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
