"""Study: how fgcal's solves fare when the truth has what the model lacks (issue 18, part 3).

For every setup the simulator supports (eye-to-hand marker map = the paper's RAM, eye-in-hand chessboard,
eye-in-hand ChArUco, eye-to-hand ChArUco, hand-eye only with robot-reported tool poses), it simulates an
exact-model set and one set per unmodelled effect at a realistic size (:func:`fgcal.sim.variants.realistic_effects`,
sizes and reasons in docs/studies/study-unmodelled.md), solves each with ``fgcal.solve(ds, method, **options)``
for every
option variant given, and writes one row per solve: validation ΔP / ΔR against the truth (hand-eye only: the
hand-eye transforms against the truth), held-out and fit reprojection, the verdict with its reasons and the options
the solve chose. A failing solve is a row with its error. Progress lines go to stdout.

    .venv/bin/python studies/study_unmodelled.py --seeds 0 1 --variants default "estimate_noise=False" \\
        --json docs/studies/study-unmodelled.json --md docs/studies/study-unmodelled.md

``--md`` rewrites the part of the file between ``<!-- results -->`` and ``<!-- /results -->`` (the whole file if it
has no such markers). A variant is ``default`` or space-separated ``key=value`` options of ``fgcal.solve`` (values
are YAML: ``estimate_noise=False model=poe``). ``--mode images`` renders and detects instead (slow).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import yaml  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools"))

import fgcal  # noqa: E402
from fgcal import atomic_write_text, load_sim_config, log_so3  # noqa: E402
from fgcal.experiments import REALISTIC, make_variants, realistic_effects  # noqa: E402
from tools._machine import machine_line  # noqa: E402

#: setup name -> (config in configs/sim, overrides)
SETUPS = {
    "eye-to-hand-markers": ("paper_ur5_ram", {"calibration_images": 0}),
    "eye-in-hand-chessboard": ("eye_in_hand_chessboard", {}),
    "eye-in-hand-charuco": ("eye_in_hand_charuco", {}),
    "eye-to-hand-charuco": ("eye_to_hand_charuco", {}),
    "hand-eye-tool-poses": ("eye_in_hand_charuco", {"samples": "tool_poses"}),
}
#: options of a result worth showing as "what the solve chose"
CHOSEN = ("model", "pixel_sigma_px", "joint_sigma_rad", "estimate_intrinsics", "estimate_target_scale",
          "tool_pose_prior", "tool_sigma_m", "tool_sigma_rad")
MARK_BEGIN, MARK_END = "<!-- results -->", "<!-- /results -->"


def parse_variant(text: str) -> dict[str, Any]:
    """``"default"`` -> {}; ``"estimate_noise=False model=poe"`` -> keyword options (values YAML)."""
    if text.strip() in ("", "default"):
        return {}
    out = {}
    for item in text.split():
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--variants {text!r}: {item!r} is not key=value")
        out[key] = yaml.safe_load(value)
    return out


def _pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(position [mm], rotation [deg]) of T_est against T_true."""
    dp = 1e3 * float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))
    return dp, float(np.degrees(np.linalg.norm(log_so3(T_true[:3, :3].T @ T_est[:3, :3]))))


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.floating | np.integer | np.bool_):
        return v.item()
    return v


def scores(res, ds) -> dict:  # noqa: ANN001 - a CalibrationResult and its Dataset
    """The row of one solve: accuracy against the truth, reprojection, verdict, chosen options."""
    v = res.get_verdict()
    ev = res.camera_evaluation
    row: dict[str, Any] = {"status": v.status, "reasons": list(v.reasons)[:4], "converged": bool(res.converged),
                           "fit_px": res.reprojection_rms_px, "heldout_px": ev.reprojection_rms_px}
    tv = ev.vs_truth
    if tv:
        row.update(dP_mm=tv.position_mean_mm, dR_deg=tv.orientation_mean_deg)
        nom, cell = ev.vs_truth_nominal_model, ev.vs_truth_cell
        row["nominal_dP_mm"] = None if nom is None else nom.position_mean_mm
        row["cell_dP_mm"] = None if cell is None else cell.position_mean_mm
    elif ds.truth is not None and res.robot is None:     # hand-eye only: the transforms against the truth
        for name, T in ds.truth.transforms.items():
            if name in res.transforms:
                dp, dr = _pose_error(res.transforms[name], T)
                row[f"{name}_mm"], row[f"{name}_deg"] = dp, dr
        tool = next((k for k in ("T_tool_cam", "T_tool_target") if f"{k}_mm" in row), None)
        if tool:
            row.update(dP_mm=row[f"{tool}_mm"], dR_deg=row[f"{tool}_deg"])
    chosen = {k: res.options[k] for k in CHOSEN if res.options.get(k) is not None}
    if res.choices:                                       # the CV-chosen defaults
        chosen["choices"] = [c.to_dict() for c in res.choices]
    if res.model_values is not None:
        chosen["model"] = res.model_values.model
    row["chosen"] = _jsonable(chosen)
    return row


def run(args: argparse.Namespace) -> list[dict]:
    variants = {t: parse_variant(t) for t in args.variants}
    rows: list[dict] = []
    tmp_root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="study-unmodelled-"))
    jobs = []
    for setup in args.setups:
        config, overrides = SETUPS[setup]
        ov = {**overrides, "mode": args.mode, "n_calibration": args.n_cal, "n_validation": args.n_val}
        base = REPO / "configs" / "sim" / f"{config}.yaml"
        effects = {"exact": {}, **realistic_effects(load_sim_config(base, ov))}
        if args.effects != ["all"]:
            effects = {k: v for k, v in effects.items() if k in args.effects or k == "exact"}
        jobs.append((setup, base, ov, effects))
    n_total = sum(len(e) for *_, e in jobs) * len(args.seeds) * len(variants)
    k = 0
    for setup, base, ov, effects in jobs:
        t0 = time.perf_counter()
        try:
            made = make_variants(base, effects, args.seeds, tmp_root / setup, overrides=ov, workers=args.workers,
                                 force=True)
        except Exception as exc:   # noqa: BLE001 - a study reports, it does not crash
            print(f"{setup}: simulation failed: {type(exc).__name__}: {exc}", flush=True)
            rows.append({"setup": setup, "error": f"simulation: {type(exc).__name__}: {exc}"})
            k += sum(1 for _ in effects) * len(args.seeds) * len(variants)
            continue
        print(f"{setup}: simulated {len(made)} datasets in {time.perf_counter() - t0:.1f} s", flush=True)
        for v in made:
            ds = fgcal.load_dataset(v.path)
            for label, opts in variants.items():
                k += 1
                row: dict[str, Any] = {"setup": setup, "effect": v.name, "seed": v.seed, "method": args.method,
                                       "variant": label}
                t1 = time.perf_counter()
                try:
                    res = fgcal.solve(ds, args.method, workers=args.workers, **opts)
                    row.update(scores(res, ds))
                except Exception as exc:   # noqa: BLE001 - one failing solve is a row, not a crash
                    row["error"] = f"{type(exc).__name__}: {str(exc)[:300]}"
                row["seconds"] = round(time.perf_counter() - t1, 2)
                rows.append(row)
                what = row.get("error") or (f"{row['status']}, dP {_fmt(row.get('dP_mm'))} mm, held-out "
                                            f"{_fmt(row.get('heldout_px'))} px")
                print(f"[{k}/{n_total}] {setup} {v.name} seed {v.seed} {label}: {what} ({row['seconds']} s)",
                      flush=True)
    return rows


def _fmt(x: Any, digits: int = 3) -> str:
    return "–" if x is None else f"{x:.{digits}g}" if isinstance(x, float) else str(x)


def _median(rows: list[dict], key: str) -> float | None:
    vals = [r[key] for r in rows if isinstance(r.get(key), float | int)]
    return float(np.median(vals)) if vals else None


def markdown(rows: list[dict], header: str) -> str:
    """The table: per setup, effect and variant the median over seeds, ΔP relative to the exact-model set."""
    lines = [header, "", "| setup | effect | variant | ΔP [mm] | ×exact | ΔR [deg] | fit [px] | held-out [px] | "
             "verdicts | chosen |", "|---|---|---|---|---|---|---|---|---|---|"]
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        if "effect" in r:
            groups.setdefault((r["setup"], r["effect"], r["variant"]), []).append(r)
    for (setup, effect, variant), rs in groups.items():
        ok = [r for r in rs if "error" not in r]
        dp = _median(ok, "dP_mm")
        exact = _median([r for r in groups.get((setup, "exact", variant), []) if "error" not in r], "dP_mm")
        ratio = f"{dp / exact:.2f}" if dp is not None and exact else "–"
        counts: dict[str, int] = {}
        for r in rs:
            s = "error" if "error" in r else r["status"]
            counts[s] = counts.get(s, 0) + 1
        verdicts = ", ".join(f"{n}/{len(rs)} {s}" for s, n in counts.items())
        chosen = ok[0]["chosen"] if ok else {}
        chosen_s = ", ".join(f"{k}={_fmt(v)}" for k, v in chosen.items() if not isinstance(v, dict | list))
        lines.append(f"| {setup} | {effect} | {variant} | {_fmt(dp)} | {ratio} | {_fmt(_median(ok, 'dR_deg'))} | "
                     f"{_fmt(_median(ok, 'fit_px'))} | {_fmt(_median(ok, 'heldout_px'))} | {verdicts} | {chosen_s} |")
    errors: dict[tuple, list[dict]] = {}
    for r in rows:
        if "error" in r:
            errors.setdefault((r["setup"], r.get("variant", ""), r["error"]), []).append(r)
    if errors:
        lines += ["", "Errors (identical ones together):", ""]
        for (setup, variant, err), rs in errors.items():
            which = ", ".join(f"{r.get('effect', '')} seed {r.get('seed', '')}" for r in rs)
            lines.append(f"- {setup}, variant {variant or '–'}, {len(rs)} solve(s) ({which}): {err}")
    return "\n".join(lines) + "\n"


def dump_json(meta: dict, rows: list[dict]) -> str:
    """The run as JSON text: the metadata indented, one line per row."""
    body = ",\n".join(json.dumps(_jsonable(r)) for r in rows)
    return f'{{"meta": {json.dumps(_jsonable(meta), indent=1)},\n"rows": [\n{body}\n]}}\n'


def write_markdown(path: Path, text: str) -> None:
    """Replace the results section of ``path`` (between the markers), or write the file."""
    block = f"{MARK_BEGIN}\n{text}{MARK_END}\n"
    if path.is_file():
        old = path.read_text()
        if MARK_BEGIN in old and MARK_END in old:
            head, rest = old.split(MARK_BEGIN, 1)
            atomic_write_text(path, head + block + rest.split(MARK_END, 1)[1].lstrip("\n"))
            return
    atomic_write_text(path, block)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--setups", nargs="+", default=list(SETUPS), choices=list(SETUPS))
    p.add_argument("--effects", nargs="+", default=["all"], help="effect names (realistic_effects) or all")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    p.add_argument("--n-cal", type=int, default=30, help="calibration configurations per set")
    p.add_argument("--n-val", type=int, default=10, help="validation configurations per set")
    p.add_argument("--mode", choices=("corners", "images"), default="corners")
    p.add_argument("--method", default="graph")
    p.add_argument("--variants", nargs="+", default=["default"], help='"default" or "key=value ..." per variant')
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--keep", help="keep the simulated datasets in this folder (default: a temporary one)")
    p.add_argument("--json", type=Path, help="write the rows here")
    p.add_argument("--md", type=Path, help="write the table here (the results section if it has the markers)")
    p.add_argument("--from-json", type=Path, help="only re-write the table of an earlier run's --json")
    args = p.parse_args()
    if args.from_json:
        data = json.loads(args.from_json.read_text())
        table = markdown(data["rows"], data["meta"]["header"])
        if args.md:
            write_markdown(args.md, table)
        print(table)
        return
    load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    machine = machine_line()
    print(f"{machine}; {load}", flush=True)
    t0 = time.perf_counter()
    rows = run(args)
    wall = time.perf_counter() - t0
    meta = {"machine": machine, "load_before": load, "load_after": subprocess.run(
        ["uptime"], capture_output=True, text=True).stdout.strip(), "wall_s": round(wall, 1),
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "realistic_sizes": REALISTIC}
    header = (f"{machine}; load before: `{meta['load_before']}`, after: `{meta['load_after']}`; "
              f"{wall / 60:.1f} min wall. Mode {args.mode}, {args.n_cal} + {args.n_val} configurations, seeds "
              f"{args.seeds}, method {args.method}. Medians over the seeds; ×exact = ΔP / ΔP of the exact-model set "
              "(same setup, seeds and variant). Hand-eye only: ΔP / ΔR = T_tool_cam against the truth.")
    meta["header"] = header
    if args.json:
        atomic_write_text(args.json, dump_json(meta, rows))
    table = markdown(rows, header)
    if args.md:
        write_markdown(args.md, table)
    print(table)


if __name__ == "__main__":
    main()
