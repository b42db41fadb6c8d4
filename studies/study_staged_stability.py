"""Study: why the paper's plain POE iteration (eq. 32 + eq. 45) runs away, and what the damped one does.

For simulated tool-pose sets (UR5 of configs/robots/ur5.yaml with paper-size kinematic errors, tool poses
with white pose noise, optionally a fraction of grossly wrong poses as a one-marker PnP flip gives them) this
script

1. solves with :func:`fgcal.solvers.core.identify.identify` (damped: shortened / LM step whenever the paper's step
   raises the cost) and with the plain iteration (``damping=False``);
2. at the damped solution P*, differentiates the plain iteration map ``G(P) = P + J(P)⁺ y(P)`` by central
   differences and reports its spectral radius ρ (ρ > 1: the fixed point repels the plain iteration, which
   then grows by ~ρ per iteration from any iterate near it);
3. splits the cause: the first-order mismatch ``‖∂y/∂P + J‖ / ‖J‖`` (J is the derivative of a *left*
   perturbation of the model pose, while y = log(T_a T_n⁻¹) needs ``J_r⁻¹(y) J``), and the spectral radius of
   the exact Gauss–Newton map that uses the numerical ∂y/∂P instead of J.

    .venv/bin/python studies/study_staged_stability.py --seeds 0 1 2 --out docs/studies/study-staged-stability.json

``--rendered``: the issue's case on rendered images instead (:data:`RENDERED`: cube targets and a sparse RAM
target seen with 1–3 markers per image, few configurations, subpixel corners): ``fgcal simulate`` +
detection, then the staged pipeline with the old plain iteration (``identify(..., damping=False)``) and the
new damped one on the same detections; per iteration the mean calibration position error and the cost.

    .venv/bin/python studies/study_staged_stability.py --rendered --seeds 0 1 2 3 4 5 6 7 8 9 \
        --out docs/studies/study-staged-rendered.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")     # small SVDs: BLAS threads only contend on a shared machine

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fgcal import (  # noqa: E402
    exp_se3,
    identify,
    load_robot,
    noisy_poses,
    perturb_robot,
    pose_error_space,
    solve_identifiable,
)
from tools._machine import cpu_model  # noqa: E402

Q_CENTER = np.array([0.0, -1.2, 1.8, -0.6, 1.57, 0.0])
Q_SPREAD = np.array([0.5, 0.4, 0.4, 0.6, 0.6, 1.5])

#: (name, joint-spread factor, pose noise [m and rad], fraction of flipped poses, flip angle [rad], poses)
SCENARIOS = [
    ("paper spread, 1 mm / 1 mrad", 1.0, 1e-3, 0.0, 0.0, 30),
    ("paper spread, 5 mm / 5 mrad", 1.0, 5e-3, 0.0, 0.0, 30),
    ("spread x0.1, 1 mm / 1 mrad", 0.1, 1e-3, 0.0, 0.0, 30),
    ("spread x0.05, 5 mm / 5 mrad", 0.05, 5e-3, 0.0, 0.0, 30),
    ("spread x0.02, 5 mm / 5 mrad", 0.02, 5e-3, 0.0, 0.0, 30),
    ("spread x0.15, 5 % poses flipped by 1 rad", 0.15, 1e-3, 0.05, 1.0, 25),
    ("paper spread, 15 % poses flipped by 1 rad", 1.0, 1e-3, 0.15, 1.0, 30),
    ("spread x0.05, 10 % poses flipped by 0.5 rad", 0.05, 1e-3, 0.10, 0.5, 30),
    ("spread x0.1, 20 mm / 20 mrad", 0.1, 2e-2, 0.0, 0.0, 30),
    ("spread x0.05, 20 mm / 20 mrad", 0.05, 2e-2, 0.0, 0.0, 30),
]


def make_case(seed: int, spread: float, noise: float, frac: float, angle: float, m: int):
    rng = np.random.default_rng(seed)
    nominal = load_robot(REPO / "configs" / "robots" / "ur5.yaml")
    actual = perturb_robot(nominal, rng, 3e-3, 1.5e-3)
    Q = Q_CENTER + rng.uniform(-1, 1, (m, 6)) * Q_SPREAD * spread
    T = noisy_poses(actual.fk(Q), rng, noise, noise)
    for i in np.nonzero(rng.random(m) < frac)[0]:
        w = rng.normal(size=3)
        T[i] = T[i] @ exp_se3(np.r_[angle * w / np.linalg.norm(w), 0, 0, 0])
    return nominal, actual, Q, T


def residual(robot, P, Q, T):
    return pose_error_space(T, robot.with_parameters(P).fk(Q)).reshape(-1)


def numerical_dy(robot, P, Q, T, h):
    cols = []
    for k in range(len(P)):
        e = np.zeros(len(P))
        e[k] = h[k]
        cols.append((residual(robot, P + e, Q, T) - residual(robot, P - e, Q, T)) / (2 * h[k]))
    return np.stack(cols, axis=1)


def iteration_map(robot, P, Q, T, exact: bool, h=None):
    y = residual(robot, P, Q, T)
    J = -numerical_dy(robot, P, Q, T, h) if exact else robot.with_parameters(P).identification_jacobian(Q).reshape(
        len(y), -1)
    return P + solve_identifiable(J, y).x


def spectral_radius(robot, P, Q, T, exact: bool) -> float:
    h = 1e-6 * (1 + np.abs(P))
    cols = []
    for k in range(len(P)):
        e = np.zeros(len(P))
        e[k] = h[k]
        cols.append((iteration_map(robot, P + e, Q, T, exact, h) - iteration_map(robot, P - e, Q, T, exact, h))
                    / (2 * h[k]))
    return float(np.abs(np.linalg.eigvals(np.stack(cols, axis=1))).max())


def plain_growth(robot, P, Q, T, iterations: int = 8) -> float:
    """Median ratio of successive plain-step lengths ‖P_{k+1} − P_k‖ / ‖P_k − P_{k−1}‖, started 1e-6 away from
    P* (> 1: the plain iteration leaves P*, growing by about this factor per iteration)."""
    rng = np.random.default_rng(0)
    Pi = P + 1e-6 * rng.normal(size=len(P)) * (1 + np.abs(P))
    steps = []
    for _ in range(iterations):
        Pn = iteration_map(robot, Pi, Q, T, exact=False)
        steps.append(np.linalg.norm(Pn - Pi))
        Pi = Pn
        if not np.all(np.isfinite(Pi)) or steps[-1] > 1e3:
            break
    s = np.array(steps)
    ok = s[:-1] > 1e-12
    return float(np.median(s[1:][ok] / s[:-1][ok])) if ok.any() else 0.0


def run_case(seed: int, scenario) -> dict:
    name, spread, noise, frac, angle, m = scenario
    nominal, actual, Q, T = make_case(seed, spread, noise, frac, angle, m)
    damped = identify(nominal, Q, T, max_iterations=60)
    plain = identify(nominal, Q, T, max_iterations=20, damping=False)
    P = damped.parameters
    h = 1e-6 * (1 + np.abs(P))
    J = damped.robot.identification_jacobian(Q).reshape(6 * m, -1)
    mismatch = float(np.linalg.norm(numerical_dy(nominal, P, Q, T, h) + J) / np.linalg.norm(J))
    y = residual(nominal, P, Q, T)
    plain_step = float(np.linalg.norm(iteration_map(nominal, P, Q, T, exact=False) - P))
    return {"scenario": name, "seed": seed, "damped_status": damped.status, "damped_iterations": damped.iterations,
            "damped_cost": float(y @ y), "plain_status": plain.status,
            "plain_history_mm": [round(r.calibration.position_mean_mm, 4) for r in plain.history],
            "damped_history_mm": [round(r.calibration.position_mean_mm, 4) for r in damped.history],
            "rotation_residual_rms_rad": float(np.sqrt(np.mean(y.reshape(-1, 6)[:, :3] ** 2))),
            "condition_number": float(damped.identifiability.condition_number),
            "jacobian_mismatch_rel": mismatch,
            "plain_step_at_solution": plain_step,
            "rho_plain": spectral_radius(nominal, P, Q, T, exact=False),
            "rho_exact_gauss_newton": spectral_radius(nominal, P, Q, T, exact=True),
            "plain_growth_per_iteration": plain_growth(nominal, P, Q, T)}


_CUBE_12 = {"type": "cube", "marker_length": 0.05, "edge_length": 0.12}
_Q_SPREAD = [0.5, 0.4, 0.4, 0.6, 0.6, 1.5]
#: rendered stand-ins of the issue's set (2–3 markers per image): (name, target, calibration configs, more
#: overrides of configs/sim/paper_ur5_ram.yaml)
RENDERED = [
    ("cube 5 cm side, 4 cm markers, 12 configs", {"type": "cube", "marker_length": 0.04, "edge_length": 0.05}, 12, {}),
    ("cube 12 cm side, 5 cm markers, 12 configs", _CUBE_12, 12, {}),
    ("cube 12 cm side, 5 cm markers, 8 configs", _CUBE_12, 8, {}),
    ("cube 12 cm, 6 configs", _CUBE_12, 6, {}),
    ("cube 12 cm, joint spread x0.3, 12 configs", _CUBE_12, 12, {"q_spread": [0.3 * x for x in _Q_SPREAD]}),
    ("cube 12 cm, camera at 1.8 m, 10 configs", _CUBE_12, 10, {"camera_placement": {"distance_m": 1.8, "up_m": 0.25}}),
    ("RAM target, 12 cm faces, camera at 1.8 m, 8 configs",
     {"type": "rhombicuboctahedron", "marker_length": 0.05, "edge_length": 0.12}, 8,
     {"camera_placement": {"distance_m": 1.8, "up_m": 0.25}}),
    ("cube 5 cm, 3 cm markers, camera at 1.8 m, 20 configs",
     {"type": "cube", "marker_length": 0.03, "edge_length": 0.05}, 20,
     {"camera_placement": {"distance_m": 1.8, "up_m": 0.25}}),
    ("cube 12 cm, joint spread x0.1, 20 configs", _CUBE_12, 20, {"q_spread": [0.1 * x for x in _Q_SPREAD]}),
]


def rendered_case(seed: int, case, work: Path, refine: str = "subpix") -> dict:
    """Render the paper's cell with a cube target (1–3 markers per image), detect with ``refine``, and run the
    staged pipeline with the plain (old) and the damped (new) POE iteration on the same detections."""
    import fgcal
    from fgcal import SolveOptions, StagedOptions, load_sim_config, prepare, simulate, solve_problem

    name, target, n_cal, more = case
    path = REPO / "configs" / "sim" / "paper_ur5_ram.yaml"
    over = {"seed": seed, "n_calibration": n_cal, "n_validation": 10, "calibration_images": 0, "min_markers": 2,
            "target": {**target, "dictionary": "DICT_4X4_50"}}
    if "q_spread" in more:
        import yaml

        over["configurations"] = {**yaml.safe_load(path.read_text())["configurations"], "q_spread": more["q_spread"],
                                  "n_calibration": n_cal, "n_validation": 10, "min_markers": 2}
    over.update({k: v for k, v in more.items() if k != "q_spread"})
    try:
        folder = simulate(load_sim_config(path, over), work / f"r{seed}-{abs(hash(name)) % 10**6}", force=True)
    except fgcal.FgcalError as exc:      # e.g. too few configurations that show 2 markers
        return {"part": "rendered", "case": name, "seed": seed, "simulation_error": str(exc)[:200],
                "markers_per_image_mean": float("nan"), "markers_per_image_max": 0}
    problem, _ = prepare(fgcal.load_dataset(folder), refine=refine)
    markers = [len(o.marker_ids) for o in problem.observations]
    row = {"part": "rendered", "case": name, "seed": seed, "refine": refine, "n_images": len(markers),
           "markers_per_image_mean": float(np.mean(markers)), "markers_per_image_max": int(np.max(markers))}
    for label, damping in (("old", False), ("new", True)):
        try:
            res = solve_problem(problem, "staged", options=SolveOptions(staged=StagedOptions(damping=damping)))
        except fgcal.FgcalError as exc:
            row[f"{label}_status"], row[f"{label}_error"] = "error", str(exc)[:200]
            continue
        row[f"{label}_status"] = res.status
        row[f"{label}_iterations"] = len(res.history) - 1
        row[f"{label}_position_mean_mm_by_iteration"] = [round(h.info["position_mean_mm"], 4) for h in res.history]
        row[f"{label}_cost_by_iteration"] = [float(h.cost) for h in res.history]
        row[f"{label}_validation_vs_truth_mm"] = res.camera_evaluation.vs_truth.position_mean_mm
        row[f"{label}_verdict"] = res.get_verdict().status
        row["nominal_validation_vs_truth_mm"] = res.camera_evaluation.vs_truth_nominal_model.position_mean_mm
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--out", type=Path, help="JSON file for the rows")
    ap.add_argument("--rendered", action="store_true",
                    help="the rendered part instead: cube targets (1-3 markers per image), old vs new iteration")
    ap.add_argument("--work", type=Path, default=Path("/tmp/study-staged-rendered"))
    ap.add_argument("--cases", type=int, nargs="+", help="indices into RENDERED (default: all)")
    args = ap.parse_args(argv)
    if args.rendered:
        return main_rendered(args)
    t0 = time.time()
    rows = []
    for scenario in SCENARIOS:
        for seed in args.seeds:
            r = run_case(seed, scenario)
            rows.append(r)
            print(f"{r['scenario']:<44} seed {seed}: plain {r['plain_status']:<14} damped {r['damped_status']:<14}"
                  f" cond {r['condition_number']:8.3g}  mismatch {r['jacobian_mismatch_rel']:.2e}  "
                  f"|J+y| at P* {r['plain_step_at_solution']:8.2e}  "
                  f"rho plain {r['rho_plain']:6.3f}  rho exact-GN {r['rho_exact_gauss_newton']:6.3f}  "
                  f"growth {r['plain_growth_per_iteration']:6.3f}", flush=True)
    return _write(rows, t0, args.out)


def _write(rows: list[dict], t0: float, out: Path | None) -> int:
    """Print the machine line and write the rows (with it) as JSON to ``out``."""
    meta = {"machine": f"{cpu_model()}, shared", "date": time.strftime("%Y-%m-%d"),
            "seconds": round(time.time() - t0, 1)}
    print(meta)
    if out:
        out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1), encoding="utf-8")
    return 0


def main_rendered(args: argparse.Namespace) -> int:
    t0 = time.time()
    rows = []
    args.work.mkdir(parents=True, exist_ok=True)
    for case in [RENDERED[i] for i in (args.cases or range(len(RENDERED)))]:
        for seed in args.seeds:
            r = rendered_case(seed, case, args.work)
            rows.append(r)
            print(f"{r['case']:<44} seed {seed}: markers/image {r['markers_per_image_mean']:.2f} "
                  f"(max {r['markers_per_image_max']}); old {r.get('old_status')} "
                  f"{r.get('old_position_mean_mm_by_iteration', [])[:6]} val {r.get('old_validation_vs_truth_mm')}; "
                  f"new {r.get('new_status')} val {r.get('new_validation_vs_truth_mm')}", flush=True)
    return _write(rows, t0, args.out)


if __name__ == "__main__":
    raise SystemExit(main())
