"""Is gravity compliance identifiable from a camera? A corner-level UR10 eye-to-hand cell with a payload.

Usage: ``python studies/study_camera_compliance.py [--seeds 0,1,2] [--out docs/studies/study-camera-compliance.json]``
(plus ``--n-cal``, ``--payload-kg``, ``--spread23``, ``--spread3``, ``--wrist-spread``, ``--camera-distance-m``,
``--repeats``, ``--models "a;b"`` to vary one factor; ``--scaling 300`` re-runs dh+compliance with more
configurations). Defaults: 100 calibration + 20 validation configurations, 3 kg payload; ~110 s on 2 shared cores.

The cell (issue 10's "physically realistic" camera simulation for a compliant UR10):

* true robot: ``configs/robots/ur10.yaml`` moved by :func:`fgcal.sim.robots.compliant_robot` (unit gains, zero
  pitch, axis lines moved by 1 mrad / 1 mm) with gravity compliance 12 / 15 µrad/Nm on shoulder / elbow;
* payload at the flange (target + bracket, COM 50 mm along the tool z) in the mass model of both the true and
  the nominal robot (as ``dataset.yaml``'s ``payload`` would give it);
* a RAM target (80 mm markers, 100 mm edges) on the tool, a 1280x720 camera (f = 950 px) ~2 m away
  (eye-to-hand);
* calibration configurations with the shoulder in the lower part of a wide shoulder / elbow box, validation
  configurations with the shoulder beyond it (extrapolation); 0.3 px corner noise, 1e-4 rad encoder noise;
* the existing corner-level simulator (:func:`fgcal.sim.corners.simulate_corner_problem`) and the camera graph
  (``solve_problem(problem, "graph", options=SolveOptions(graph=GraphOptions(model=...)))``), models
  ``dh+compliance[2,3]``, ``dh`` and ``poe``.

Reported per seed: c2, c3 ± 1σ (graph marginals) vs the truth, and the validation tool-position error against
the truth [mm]. Sets OPENBLAS_NUM_THREADS=1 before numpy is imported (small dense products; threads are slower).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fgcal import (  # noqa: E402
    Camera,
    GraphOptions,
    Scene,
    SolveOptions,
    VisionProblem,
    compliant_robot,
    load_robot,
    look_at,
    make_transform,
    perturb_marker_map,
    rhombicuboctahedron_target,
    simulate_corner_problem,
    solve_problem,
)
from tools._machine import machine_line  # noqa: E402

TRUE_C_URAD = (12.0, 15.0)
Q_CENTER = np.array([0.0, -1.5, 1.6, -1.6, -1.57, 0.0])
MODELS = ("dh+compliance[2,3]", "dh", "poe")


@dataclass(frozen=True)
class Cell:
    """One cell's knobs. ``spread23`` is the half-width of the shoulder / elbow box [rad]; the calibration
    shoulder is its lower 80 %, the validation shoulder a band above it; ``spread3`` (default ``spread23``)
    widens the elbow alone (the elbow torque's range)."""

    n_cal: int = 100
    n_val: int = 20
    payload_kg: float = 3.0
    spread23: float = 1.0
    spread3: float | None = 2.5
    pixel_sigma_px: float = 0.3
    joint_sigma_rad: float = 1e-4
    camera_distance_m: float = 2.0
    repeats: int = 1
    wrist_spread: float = 1.5


def ur10_cell(cell: Cell, seed: int) -> VisionProblem:
    """The corner-level problem of one seed (calibration + extrapolating validation configurations)."""
    rng = np.random.default_rng(seed)
    nominal = load_robot(ROOT / "configs" / "robots" / "ur10.yaml")
    nominal = replace(nominal, mass_model=nominal.mass_model.with_payload(cell.payload_kg, [0.0, 0.0, 0.05]))
    actual = compliant_robot(nominal, rng, compliance_rad_per_nm={1: TRUE_C_URAD[0] * 1e-6,
                                                                   2: TRUE_C_URAD[1] * 1e-6})
    camera = Camera(1280, 720, 950.0, 950.0, 640.0, 360.0, np.array([0.05, -0.1, 0.0, 0.0, 0.0]))
    mm = rhombicuboctahedron_target(0.08, 0.10)
    T_tool_target = make_transform(np.eye(3), [0.0, 0.0, 0.08])
    T = nominal.fk(Q_CENTER) @ T_tool_target
    eye = T[:3, 3] + cell.camera_distance_m * T[:3, 2] + [0.0, 0.0, 0.3]
    scene = Scene(nominal, actual, camera, mm, perturb_marker_map(mm, rng, 2e-3, 3e-4), look_at(eye, T[:3, 3]),
                  T_tool_target)
    s = cell.spread23
    w = cell.wrist_spread
    spread = np.array([0.5, s, s if cell.spread3 is None else cell.spread3, w, w, 1.5])
    sh = np.array([0, 1.0, 0, 0, 0, 0])
    # calibration: shoulder in [c - s, c + 0.6 s]; validation: shoulder in [c + 0.7 s, c + 0.9 s]
    Qc = scene.sample_configurations(cell.n_cal, rng, Q_CENTER - 0.2 * s * sh, np.where(sh > 0, 0.8 * s, spread))
    Qv = scene.sample_configurations(cell.n_val, rng, Q_CENTER + 0.8 * s * sh, np.where(sh > 0, 0.1 * s, spread))
    flags = np.arange(cell.n_cal + cell.n_val) < cell.n_cal
    return simulate_corner_problem(scene, np.concatenate([Qc, Qv]), flags, rng,
                                   pixel_sigma_px=cell.pixel_sigma_px, joint_sigma_rad=cell.joint_sigma_rad,
                                   repeats=cell.repeats)


def torque_range_nm(problem: VisionProblem) -> list[float]:
    """Spread (max - min) of the shoulder / elbow gravity torque over the calibration configurations [Nm]."""
    from fgcal import gravity_torque

    tau = gravity_torque(problem.robot.mass_model, problem.joints[problem.is_calibration])
    return [float(np.ptp(tau[:, j])) for j in (1, 2)]


def run(cell: Cell, seed: int, models: tuple[str, ...] = MODELS) -> dict:
    """Solve every model on one seed's cell; c ± σ and validation errors against the truth."""
    problem = ur10_cell(cell, seed)
    out: dict = {"seed": seed, "torque_range_nm": torque_range_nm(problem), "models": {}}
    for name in models:
        t0 = time.perf_counter()
        res = solve_problem(problem, "graph", options=SolveOptions(graph=GraphOptions(model=name)))
        v = res.camera_evaluation.vs_truth
        m = res.model_values
        out["models"][name] = {
            "status": res.status, "seconds": time.perf_counter() - t0,
            "val_position_mean_mm": None if v is None else v.position_mean_mm,
            "val_reprojection_rms_px": res.validation_reprojection_rms_px,
            "c_urad_per_nm": list((m.compliance_urad_per_nm or {}).values()),
            "c_sigma_urad_per_nm": list((m.compliance_sigma_urad_per_nm or {}).values())}
    return out



def _line(cell: Cell, r: dict) -> str:
    c = r["models"].get("dh+compliance[2,3]", {})
    cs = ", ".join(f"{a:.2f} ± {b:.2f}" for a, b in zip(c.get("c_urad_per_nm", []), c.get("c_sigma_urad_per_nm", []),
                                                         strict=False))
    errs = " / ".join(f"{r['models'][k]['val_position_mean_mm']:.3f}" for k in r["models"])
    return (f"n_cal {cell.n_cal}, payload {cell.payload_kg} kg, spread23 {cell.spread23} rad, spread3 {cell.spread3}, "
            f"cam {cell.camera_distance_m} m, repeats {cell.repeats}, wrist {cell.wrist_spread}, seed {r['seed']}: "
            f"Δτ2, Δτ3 {r['torque_range_nm'][0]:.0f}, {r['torque_range_nm'][1]:.0f} Nm; c = {cs} µrad/Nm; "
            f"val ΔP {' / '.join(r['models'])} = {errs} mm")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--n-cal", type=int, default=Cell.n_cal)
    ap.add_argument("--payload-kg", type=float, default=Cell.payload_kg)
    ap.add_argument("--spread23", type=float, default=Cell.spread23)
    ap.add_argument("--camera-distance-m", type=float, default=Cell.camera_distance_m)
    ap.add_argument("--repeats", type=int, default=1, help="frames per configuration")
    ap.add_argument("--wrist-spread", type=float, default=Cell.wrist_spread)
    ap.add_argument("--spread3", type=float, default=Cell.spread3)
    ap.add_argument("--models", default=";".join(MODELS), help="model names separated by ;")
    ap.add_argument("--scaling", default="300",
                    help="also run dh+compliance alone with these n_cal (comma list; '' for none)")
    ap.add_argument("--out", type=Path, default=None, help="JSON with every number")
    a = ap.parse_args(argv)
    cell = Cell(n_cal=a.n_cal, payload_kg=a.payload_kg, spread23=a.spread23, spread3=a.spread3,
                camera_distance_m=a.camera_distance_m, repeats=a.repeats, wrist_spread=a.wrist_spread)
    t0 = time.perf_counter()
    rows = []
    for seed in (int(s) for s in a.seeds.split(",")):
        rows.append(run(cell, seed, tuple(a.models.split(";"))))
        sys.stdout.write(_line(cell, rows[-1]) + "\n")
        sys.stdout.flush()
    scaling = []
    for n in (int(x) for x in a.scaling.split(",") if x.strip()):
        big = replace(cell, n_cal=n)
        for seed in (int(s) for s in a.seeds.split(",")):
            scaling.append({"n_cal": n, **run(big, seed, ("dh+compliance[2,3]",))})
            sys.stdout.write(_line(big, scaling[-1]) + "\n")
            sys.stdout.flush()
    res = {"machine": machine_line(), "seconds": time.perf_counter() - t0, "cell": cell.__dict__, "runs": rows,
           "scaling": scaling}
    sys.stdout.write(f"{res['machine']}; {res['seconds']:.0f} s\n")
    if a.out:
        a.out.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
