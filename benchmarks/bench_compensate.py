"""Simulation benchmark of joint-command compensation (fgcal.kinematics.ik): accuracy and speed.

A perturbed robot (fgcal.sim.robots.perturb_robot: twists per the paper's eq. 46, plus a home-pose error) is
the truth; the controller knows only the nominal model. Targets are the nominal FK of configurations drawn
uniformly within the joint limits, so the nominal IK solution of every target is that configuration.

* nominal: command the nominal solution; the true robot misses by the nominal-model error.
* noise-free calibration: compensate with the true robot as the "calibration".
* noisy calibration: compensate with fgcal.identify on noisy simulated tool poses (calibration set), whose own
  validation accuracy (calibrated vs true FK on held-out configurations) is printed next to it.
* speed: compensated rows per second on one thread (BLAS / OpenMP pinned to 1 thread).

    .venv/bin/python benchmarks/bench_compensate.py [--robot configs/robots/ur10.yaml] [--targets 1000]
        [--out docs/benchmarks/bench-compensate.json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools"))


def errors_mm(T_true: np.ndarray, T_desired: np.ndarray) -> np.ndarray:
    return np.linalg.norm(T_true[:, :3, 3] - T_desired[:, :3, 3], axis=1) * 1e3


def stats(e: np.ndarray) -> dict:
    return {"mean_mm": float(e.mean()), "rms_mm": float(np.sqrt(np.mean(e**2))), "max_mm": float(e.max())}


def run(robot_path: str, n_targets: int, n_calibration: int, seed: int, sigma_position_m: float,
        sigma_rotation_rad: float) -> dict:
    import fgcal
    from fgcal import compensate_joints, noisy_poses, perturb_robot, random_configurations

    rng = np.random.default_rng(seed)
    nominal = fgcal.load_robot(robot_path)
    truth = perturb_robot(nominal, rng, sigma_home_rad=1e-3, sigma_home_m=1e-3)
    Q = random_configurations(nominal, n_targets, rng)
    T_desired = nominal.fk(Q)
    out: dict = {"robot": nominal.name, "targets": n_targets, "seed": seed,
                 "nominal": stats(errors_mm(truth.fk(Q), T_desired))}

    compensate_joints(nominal, truth, Q[:50])                        # warm-up
    t0 = time.perf_counter()
    res = compensate_joints(nominal, truth, Q)
    dt = time.perf_counter() - t0
    ok = res.ok
    out["noise_free"] = {"counts": res.counts(), **stats(errors_mm(truth.fk(res.q[ok]), T_desired[ok])),
                         "seconds": dt, "poses_per_second": n_targets / dt,
                         "iterations_median": float(np.median(res.iterations)),
                         "iterations_max": int(res.iterations.max())}

    Q_cal = random_configurations(nominal, n_calibration, rng)
    Q_val = random_configurations(nominal, 200, rng)
    T_meas = noisy_poses(truth.fk(Q_cal), rng, sigma_position_m, sigma_rotation_rad)
    ident = fgcal.identify(nominal, Q_cal, T_meas)
    validation = stats(errors_mm(truth.fk(Q_val), ident.robot.fk(Q_val)))
    res_n = compensate_joints(nominal, ident.robot, Q)
    ok_n = res_n.ok
    out["noisy"] = {"calibration_poses": n_calibration, "sigma_position_mm": sigma_position_m * 1e3,
                    "sigma_rotation_deg": float(np.degrees(sigma_rotation_rad)), "identify_status": ident.status,
                    "validation": validation, "counts": res_n.counts(),
                    **stats(errors_mm(truth.fk(res_n.q[ok_n]), T_desired[ok_n]))}
    return out


def main() -> None:
    from tools._machine import cpu_model

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default=str(REPO / "configs" / "robots" / "ur10.yaml"))
    ap.add_argument("--targets", type=int, default=1000)
    ap.add_argument("--calibration-poses", type=int, default=60)
    ap.add_argument("--sigma-position-mm", type=float, default=0.05)
    ap.add_argument("--sigma-rotation-deg", type=float, default=0.005)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="write the numbers as JSON here")
    args = ap.parse_args()
    out = run(args.robot, args.targets, args.calibration_poses, args.seed, args.sigma_position_mm * 1e-3,
              np.radians(args.sigma_rotation_deg))
    out["machine"] = cpu_model()
    out["date"] = datetime.date.today().isoformat()
    nf, nz = out["noise_free"], out["noisy"]
    print(f"{out['robot']}, {out['targets']} targets, {out['machine']}, {out['date']}")
    nom = out["nominal"]
    print(f"nominal commands:               mean {nom['mean_mm']:.3f} mm, max {nom['max_mm']:.3f} mm")
    print(f"compensated, true robot:        mean {nf['mean_mm']:.2e} mm, max {nf['max_mm']:.2e} mm over "
          f"{nf['counts']['ok']} ok rows; {nf['counts']}")
    print(f"compensated, noisy calibration: mean {nz['mean_mm']:.4f} mm, max {nz['max_mm']:.4f} mm; the calibration's "
          f"own validation error: mean {nz['validation']['mean_mm']:.4f} mm, max {nz['validation']['max_mm']:.4f} mm")
    print(f"speed: {nf['poses_per_second']:.0f} poses/s (one thread); median {nf['iterations_median']:.0f} "
          f"iterations, max {nf['iterations_max']}")
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
