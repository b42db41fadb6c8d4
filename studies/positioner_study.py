"""The 2-axis positioner (ROS-Industrial's kinematic calibration data) as fgcal real-data evidence.

Usage: ``python studies/positioner_study.py [--src DIR] [--json docs/studies/study-positioner.json]``.

Imports the shared source folder with ``fgcal import ical-positioner`` (blocked split: joint-1 sweeps 2, 6, 10
held out), then on the held-out sweeps: the nominal model with both frames fitted on the calibration sweeps,
``fgcal solve`` graph (default model) and staged, ``--model auto`` (the CLI, then — if it fails — the same
selection with the blocked splits restricted to the robot's two joints, through the library), every candidate
error model, the declared sigmas x 0.5 / 2 / 4, and an extrapolation split (the outermost joint-1 sweeps,
±30°, held out). ``fgcal select-model --calibration-only --blocked-joints 1,2`` prints its table.
Sets OPENBLAS_NUM_THREADS=1 before numpy is imported (small dense problems; 2 shared cores).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import fgcal  # noqa: E402
from fgcal import evaluate_tracker, fit_frames, positioner_sweeps, run_cli  # noqa: E402
from fgcal.experiments import select_model  # noqa: E402
from tools._machine import machine_line  # noqa: E402

DEFAULT_SRC = ROOT.parent / "shared" / "datasets" / "ical-charuco-static" / "kinematic_calibration"
MODELS = ("frames", "offsets", "dh", "dh+gains", "poe")


def pnp_crb(distances_m=(0.55, 1.0, 1.4), tilts_deg=(0, 30, 45), sigma_px: float = 0.3) -> list[dict]:
    """Cramér-Rao σ of a single-frame PnP pose: the sibling test_set_charuco's board (7x5 ChArUco, 36.195 mm
    squares: 4x6 inner corners) and camera (fx 1352, fy 1356 px) facing the camera at ``distances_m``, tilted
    about x by ``tilts_deg``; σ of the board centre along the camera axes [mm] and about the board axes [deg]."""
    from fgcal import exp_se3, make_transform, numerical_jacobian

    sq, f = 0.036195, np.array([1352.03, 1356.14])
    P = np.array([[(i + 1) * sq, (j + 1) * sq, 0.0] for i in range(4) for j in range(6)])
    P -= P.mean(axis=0)
    out = []
    for d in distances_m:
        for tilt in tilts_deg:
            T = make_transform(exp_se3(np.r_[np.radians(tilt), 0, 0, 0, 0, 0])[:3, :3], [0, 0, d])

            def uv(xi, T=T):
                T_cam_board = T @ exp_se3(xi)
                p = T_cam_board[:3, :3] @ P.T + T_cam_board[:3, 3:4]
                return (f[:, None] * p[:2] / p[2]).T.ravel()

            J = numerical_jacobian(uv, np.zeros(6))
            C = sigma_px**2 * np.linalg.inv(J.T @ J)
            R = T[:3, :3]
            out.append({"distance_m": d, "tilt_deg": tilt,
                        "position_sigma_mm": (np.sqrt(np.diag(R @ C[3:, 3:] @ R.T)) * 1e3).round(3).tolist(),
                        "rotation_sigma_deg": np.degrees(np.sqrt(np.diag(C[:3, :3]))).round(3).tolist()})
    return out


def residual_structure(ds) -> dict:
    """The nominal model with both frames fitted on all samples: residual RMS along the camera axes [mm] and
    about the target axes [deg], correlations of the position residuals at lag 1 (the next joint-2 step) and
    lag 16 (the same joint-2 angle one sweep on), and the variance share one harmonic of q2 explains."""
    from fgcal import inv_se3, log_so3

    s = ds.samples
    ff = fit_frames(ds.robot, s.joints, s.measured, "pose", ds.measurement.sigma_xyz, ds.measurement.sigma_rot,
                    ds.initial["T_tracker_base"], ds.initial["T_tool_probe"])
    pred = ff.T_tracker_base @ ds.robot.fk(s.joints) @ ff.T_tool_probe
    dp = (s.measured[:, :3, 3] - pred[:, :3, 3]) * 1e3
    dr = np.array([log_so3((inv_se3(a) @ b)[:3, :3]) for a, b in zip(pred, s.measured, strict=True)])
    q2 = s.joints[:, 1]
    A = np.column_stack([np.ones_like(q2), np.cos(q2), np.sin(q2)])
    rest = dp - A @ np.linalg.lstsq(A, dp, rcond=None)[0]
    return {"position_rms_mm_cam_xyz": np.sqrt((dp**2).mean(axis=0)).round(3).tolist(),
            "rotation_rms_deg_target_xyz": np.degrees(np.sqrt((dr**2).mean(axis=0))).round(4).tolist(),
            **{f"lag{k}_correlation_xyz": [round(float(np.corrcoef(dp[:-k, j], dp[k:, j])[0, 1]), 2) for j in range(3)]
               for k in (1, 16)},
            "q2_first_harmonic_variance_share": round(float(1 - (rest**2).sum() / (dp**2).sum()), 3)}


def _row(name: str, res_or_eval, seconds: float, status: str = "") -> dict:
    v = res_or_eval.validation.to_dict() if hasattr(res_or_eval, "metrics") else res_or_eval
    return {"case": name, "status": status or getattr(res_or_eval, "status", "ok"),
            "val_mean_mm": v["position_mean_mm"], "val_rms_mm": v["position_rms_mm"],
            "val_max_mm": v["position_max_mm"], "val_mean_deg": v["orientation_mean_deg"],
            "val_max_deg": v["orientation_max_deg"], "time_s": seconds,
            "model": _model_name(res_or_eval) if hasattr(res_or_eval, "metrics") else None}


def _model_name(res) -> str | None:  # noqa: ANN001 - a CalibrationResult
    return None if res.model_values is None else res.model_values.model


def _nominal(ds) -> dict:
    s, cal = ds.samples, ds.samples.split == "calibration"
    t0 = time.perf_counter()
    ff = fit_frames(ds.robot, s.joints[cal], s.measured[cal], "pose", ds.measurement.sigma_xyz,
                    ds.measurement.sigma_rot, ds.initial["T_tracker_base"], ds.initial["T_tool_probe"])
    ev = evaluate_tracker(ds.robot, ff.T_tracker_base, ff.T_tool_probe, s.joints[~cal], s.measured[~cal])
    return _row("nominal (frames fitted)", ev, time.perf_counter() - t0)


def _solve(name: str, ds, **options) -> dict:
    t0 = time.perf_counter()
    res = fgcal.solve(ds, **options)
    return _row(name, res, time.perf_counter() - t0)


def _cli(args: list[str]) -> tuple[int, str, str]:
    """``fgcal ARGS`` in-process: (exit code, stdout, the last line of stderr or of a traceback)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = run_cli(args)
        except Exception:   # a traceback is what a user would see: record where it came from
            tb = traceback.extract_tb(sys.exc_info()[2])[-1]
            where = os.path.relpath(tb.filename, ROOT)
            return -1, out.getvalue(), f"{traceback.format_exc().strip().splitlines()[-1]} at {where}:{tb.lineno}"
    return rc, out.getvalue(), (err.getvalue().strip().splitlines() or [""])[-1]


def _auto_workaround(ds) -> tuple[dict, object]:
    """What ``--model auto`` would run with the blocked splits on the robot's own joints (q1, q2)."""
    s, m = ds.samples, ds.measurement
    cal = s.split == "calibration"
    t0 = time.perf_counter()
    sel = select_model(ds.robot, s.joints[cal], s.measured[cal], s.pose_id[cal], "pose", m.sigma_xyz, m.sigma_rot,
                       blocked_joints=tuple(range(ds.robot.n_joints)), T_tool_probe0=ds.initial["T_tool_probe"])
    res = fgcal.solve(ds, method="graph", model=sel.chosen_model, prior_scale=sel.chosen_prior_scale)
    row = _row(f"auto, blocked q1 q2 (library): {sel.chosen_model}", res, time.perf_counter() - t0)
    return row, sel


def _with_split(ds, held: np.ndarray):
    return replace(ds, samples=replace(ds.samples, split=np.where(held, "validation", "calibration")))


def run(src: Path, work: Path) -> dict:
    out = work / "ds"
    rc, _, err = _cli(["import", "ical-positioner", str(src), "--out", str(out), "-q"])
    if rc != 0:
        raise SystemExit(f"import failed: {err}")
    ds = fgcal.load_dataset(out)
    rows = [_nominal(ds), _solve("graph, default", ds, method="graph"), _solve("staged", ds, method="staged")]
    cli = {}
    for name, args in (("solve --model auto", ["solve", str(out), "--model", "auto", "--out", str(work / "auto")]),
                       ("select-model (defaults)", ["select-model", str(out), "--calibration-only"]),
                       ("select-model --blocked-joints 1,2", ["select-model", str(out), "--calibration-only",
                                                              "--blocked-joints", "1,2"])):
        t0 = time.perf_counter()
        rc, text, err = _cli(args)
        cli[name] = {"exit": rc, "stdout": text, "error": err, "time_s": time.perf_counter() - t0}
    row, sel = _auto_workaround(ds)
    rows.append(row)
    rows += [_solve(f"graph, model {m}", ds, method="graph", model=m) for m in MODELS]
    m = ds.measurement
    rows += [_solve(f"graph, sigmas x {f:g}", ds, method="graph", sigma_xyz=f * m.sigma_xyz, sigma_rot=f * m.sigma_rot)
             for f in (0.5, 2.0, 4.0)]
    sweep = positioner_sweeps(ds.samples.joints)
    outer = _with_split(ds, (sweep == 0) | (sweep == sweep.max()))
    extra = [_nominal(outer), _solve("graph, default", outer, method="graph"),
             _solve("staged", outer, method="staged"), _solve("graph, model frames", outer, method="graph",
                                                             model="frames"),
             _solve("graph, model dh+gains", outer, method="graph", model="dh+gains")]
    load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    return {"machine": machine_line(), "uptime": load, "pnp_crb": pnp_crb(), "residuals": residual_structure(ds),
            "n": len(ds.samples),
            "n_validation": int((ds.samples.split == "validation").sum()), "held_out_sweeps": rows,
            "outer_sweeps_held_out": extra, "cli": cli, "selection": sel.to_dict()}


def _table(rows: list[dict]) -> str:
    lines = ["| case | status | val mean [mm] | val RMS [mm] | val max [mm] | val mean [deg] | val max [deg] "
             "| time [s] |", "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['case']} | {r['status']} | {r['val_mean_mm']:.3f} | {r['val_rms_mm']:.3f} | {r['val_max_mm']:.3f} "
              f"| {r['val_mean_deg']:.4f} | {r['val_max_deg']:.4f} | {r['time_s']:.1f} |" for r in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--src", type=Path, default=DEFAULT_SRC)
    p.add_argument("--json", type=Path, help="write the numbers here")
    a = p.parse_args(argv)
    if not a.src.is_dir():
        raise SystemExit(f"{a.src}: not found")
    with tempfile.TemporaryDirectory() as tmp:
        r = run(a.src, Path(tmp))
    print(r["machine"], "|", r["uptime"])
    print("\nsingle-frame PnP Cramér-Rao σ (0.3 px):")
    for c in r["pnp_crb"]:
        print(f"  {c['distance_m']} m, tilt {c['tilt_deg']}°: position {c['position_sigma_mm']} mm, "
              f"rotation {c['rotation_sigma_deg']} deg")
    print("\nnominal-fit residuals (all samples):", r["residuals"])
    print(f"\nheld-out sweeps 2, 6, 10 ({r['n_validation']} of {r['n']}):\n{_table(r['held_out_sweeps'])}")
    print(f"\nouter sweeps (q1 = ±30°) held out:\n{_table(r['outer_sweeps_held_out'])}")
    for name, c in r["cli"].items():
        print(f"\nfgcal {name}: exit {c['exit']} ({c['time_s']:.1f} s) {c['error']}\n{c['stdout'].strip()}")
    if a.json:
        a.json.write_text(json.dumps(r, indent=1, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
