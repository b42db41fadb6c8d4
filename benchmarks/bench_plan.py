"""Acceptance benchmark of the pose planner (issue 14): planned vs random feasible pose sets.

Two corner-level simulated cells (projected corners + 0.3 px white noise, encoder noise 1e-4 rad; no rendering,
which is too slow for 5 seeds x 3 sizes x 2 sets x 2 cells on the shared machine):

* ``eye-to-hand``: the paper's cell (configs/sim/paper_ur5_ram.yaml: UR5, RAM target on the tool, fixed
  1280x720 camera), a new actual robot / as-built map per seed, poses in q_center ± q_spread;
* ``eye-in-hand``: the same UR5 with the camera on the tool and a 5x4 ArUco grid board (40 mm markers) fixed
  0.6 m in front of it.

The simulator's visibility rules are set to the planner's (60° from the normal, >= 15 px sides), so both agree
on what is seen. Per seed and N: the planner's D-optimal set (from ``--candidates`` feasible candidates) and N
random feasible configurations, each solved by the joint graph (``solve_problem``, staged initialisation) and
scored on the same 30 random feasible validation configurations (``validation_vs_truth``: registration fitted
on the calibration poses). The predicted error is :func:`fgcal.plan.planner.predict_validation_error` on those
validation configurations. ``--part staged``: the staged baseline at small N (planned vs random); ``--part
rendered``: the paper cell through rendered images (``simulate(poses=...)``, true intrinsics, detection with edge
corners, ``fgcal.solve``), planned vs random feasible, the same 30 random validation poses, with diagnostics per set
(the model at the true joints, the true model at the readings, corner errors vs truth: :func:`rendered_diagnostics`);
``--part timing``:
planning 30 poses from 20 000 candidates.

    .venv/bin/python benchmarks/bench_plan.py --part study --cells eye-to-hand [--seeds 5] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fgcal import (  # noqa: E402
    Feasibility,
    PlanOptions,
    cell_from_scene,
    exp_so3,
    make_transform,
    plan_poses,
    predict_validation_error,
    sample_candidates,
    sampling_box,
)

SIM_CONFIG = REPO / "configs" / "sim" / "paper_ur5_ram.yaml"
EIH_SPREAD = np.array([0.3, 0.25, 0.25, 0.35, 0.35, 0.8])


def make_cell(kind: str, seed: int):
    """(scene with truth, planning rules, joint box) of one simulated cell."""
    from fgcal import load_sim_config

    cfg = load_sim_config(SIM_CONFIG, {"seed": seed})
    scene = cfg.scene
    if kind == "eye-to-hand":
        rules = Feasibility(min_markers=3)
        centre, spread = cfg.q_center, cfg.q_spread
    else:
        from fgcal import GridBoardSpec, board_as_marker_map

        rules = Feasibility(min_markers=4)
        board = board_as_marker_map(GridBoardSpec(5, 4, 0.04, 0.01))
        mid = np.mean([T[:3, 3] for T in board.T_target_marker.values()], axis=0)
        centre, spread = cfg.q_center, EIH_SPREAD
        T_tool_cam = make_transform(exp_so3([0.0, 0.0, np.pi / 2]), [0.0, 0.03, 0.06])
        T_base_target = (scene.robot_nominal.fk(centre) @ T_tool_cam @ make_transform(exp_so3([np.pi, 0, 0]),
                         [0, 0, 0.6]) @ make_transform(np.eye(3), -mid))
        scene = replace(scene, setup="eye-in-hand", T_base_cam=T_tool_cam, T_tool_target=T_base_target,
                        marker_map_nominal=board, marker_map_true=board)
    scene = replace(scene, max_view_angle_rad=rules.max_view_angle_rad, min_marker_side_px=rules.min_marker_side_px,
                    border_px=rules.border_px)
    cell = cell_from_scene(scene)
    return scene, cell, rules, sampling_box(cell, centre, spread)


def solve_set(scene, Q_cal: np.ndarray, Q_val: np.ndarray, seed: int, method: str = "graph") -> dict:
    from fgcal import FgcalError, simulate_corner_problem, solve_problem

    Q = np.vstack([Q_cal, Q_val])
    problem = simulate_corner_problem(scene, Q, np.arange(len(Q)) < len(Q_cal), np.random.default_rng(seed),
                                      pixel_sigma_px=0.3)
    try:
        res = solve_problem(problem, method)
    except FgcalError as exc:
        return {"converged": False, "error_mm": float("nan"), "failure": str(exc)}
    v = res.camera_evaluation.vs_truth
    nominal = res.camera_evaluation.vs_truth_nominal_model.position_mean_mm
    ident = res.identifiability.full_rank if res.identifiability is not None else True
    return {"converged": bool(res.converged), "identifiable": bool(ident), "error_mm": v.position_mean_mm,
            "nominal_mm": nominal}


def study(kinds: list[str], seeds: int, sizes: list[int], n_candidates: int, criterion: str = "D") -> list[dict]:
    rows = []
    for kind in kinds:
        for seed in range(seeds):
            scene, cell, rules, box = make_cell(kind, seed)
            pool = sample_candidates(cell, 30 + 3 * max(sizes), np.random.default_rng(100 + seed), rules, box).Q
            Q_val = pool[:30]
            for N in sizes:
                t0 = time.perf_counter()
                plan = plan_poses(cell, N, PlanOptions(n_candidates=n_candidates, box=box, rules=rules, seed=seed,
                                                       criterion=criterion))
                t_plan = time.perf_counter() - t0
                Q_rand = pool[30: 30 + N] if N <= len(pool) - 30 else pool[30:]
                for name, Qc in (("planned", plan.Q), ("random", Q_rand)):
                    r = solve_set(scene, Qc, Q_val, 1000 * seed + N)
                    r.update(cell=kind, seed=seed, N=N, set=name, criterion=criterion,
                             predicted_mm=predict_validation_error(cell, Qc, Q_val, rules=rules))
                    if name == "planned":
                        r["plan_s"] = t_plan
                    rows.append(r)
                    print(json.dumps(r), flush=True)
    return rows


def staged_study(kinds: list[str], seeds: int, sizes: list[int], n_candidates: int) -> list[dict]:
    rows = []
    for kind in kinds:
        for seed in range(seeds):
            scene, cell, rules, box = make_cell(kind, seed)
            pool = sample_candidates(cell, 30 + max(sizes), np.random.default_rng(200 + seed), rules, box).Q
            for N in sizes:
                plan = plan_poses(cell, N, PlanOptions(n_candidates=n_candidates, box=box, rules=rules, seed=seed,
                                                       exact_prediction=False))
                for name, Qc in (("planned", plan.Q), ("random", pool[30: 30 + N])):
                    r = solve_set(scene, Qc, pool[:30], 1000 * seed + N, method="staged")
                    # solvable: converged, identifiable, and at least halves the nominal model's error
                    ok = bool(r["converged"] and r.get("identifiable", False))
                    r["solvable"] = ok and r["error_mm"] < 0.5 * r.get("nominal_mm", np.inf)
                    r["improves_on_nominal"] = ok and r["error_mm"] < r.get("nominal_mm", np.inf)
                    r.update(cell=kind, seed=seed, N=N, set=name)
                    rows.append(r)
                    print(json.dumps(r), flush=True)
    return rows


def rendered_diagnostics(run, res) -> dict:  # noqa: ANN001 - CalibrationRun, CalibrationResult
    """Split the validation error of a rendered solve into its parts (truth needed).

    ``error_true_joints_mm``: the calibrated model evaluated (and registered) at the TRUE joint values of
    truth.yaml, i.e. the model's own error without the encoder noise of the readings; ``floor_true_model_mm``: the
    TRUE robot evaluated at the validation readings with the standard registration, i.e. what the encoder noise of
    the validation readings alone costs — no calibration can go below it. Corner statistics of the calibration
    images against the rendered truth (edge-fitted markers only): RMS, mean marker scale error, and the marker
    view angles / sides; whether the solve used the true intrinsics.
    """
    from fgcal import corner_errors_against_truth, tool_pose_errors

    p, ds = run.problem, run.ds
    out = {"error_true_joints_mm": tool_pose_errors(res, replace(p, joints=p.truth["joints"]))["position_mean_mm"],
           "floor_true_model_mm": tool_pose_errors(res, p, robot=p.truth["robot"])["position_mean_mm"],
           "intrinsics_are_true": bool(all(np.allclose(getattr(p.camera, k), getattr(ds.truth.camera, k))
                                           for k in ("fx", "fy", "cx", "cy", "dist"))),
           "markers_refine_fallback": run.info.get("markers_refine_fallback", 0)}
    cal = {str(n) for n, c in zip(p.image_names, p.config_of_image, strict=True) if p.is_calibration[c]}
    P = p.marker_map.points_per_feature
    det = {str(n): (np.asarray(o.marker_ids), np.asarray(o.corners_px).reshape(len(o.marker_ids), P, 2))
           for o, n in zip(p.observations, p.image_names, strict=True) if str(n) in cal}
    q = corner_errors_against_truth(ds, det)
    out.update(corner_rms_px=float(np.sqrt(np.mean(np.square(q["rms_px"])))),
               marker_scale_bias_percent=q["scale_bias_percent"],   # saddle boards: the board's scale as seen
               by_angle={f"{lo:g}-{hi:g}": v for (lo, hi), v in q["by_angle"].items()})
    return out


def rendered(seeds: list[int], n_poses: int, n_candidates: int, workdir: Path, config: Path = SIM_CONFIG,
             max_view_angle_deg: float = 45.0, scale_noise: bool = True) -> list[dict]:
    """Planned vs random feasible poses through rendered images, detection (edge corners) and fgcal.solve.

    ``config``: a simulation config; the planner needs as many features as the config's ``min_markers`` (the
    paper's RAM config: 3), and the whole target in view. Planned sets count markers within
    ``max_view_angle_deg`` (the CLI's default for marker targets with edge corners, 45°; 60° for saddle corners)
    with the marker-scale noise
    (``scale_noise``); the random sets are feasible under the simulator's rules (60°), as a user's random poses.
    """
    import fgcal
    from fgcal import CalibrationRun, load_sim_config, simulate

    rows = []
    for seed in seeds:
        cfg = load_sim_config(config, {"seed": seed, "n_validation": 30, "calibration_images": 0})
        cell = replace(cell_from_scene(cfg.scene), noise_model="edge", scale_noise=scale_noise)
        k = 3 if config == SIM_CONFIG else cfg.min_markers
        rules = Feasibility(min_markers=k)
        angle = max_view_angle_deg if cell.models_marker_scale else 60.0   # as the CLI's default
        plan_rules = Feasibility(min_markers=k, max_view_angle_rad=float(np.radians(angle)))
        box = sampling_box(cell, cfg.q_center, cfg.q_spread)
        plan = plan_poses(cell, n_poses, PlanOptions(n_candidates=n_candidates, box=box, rules=plan_rules,
                                                     seed=seed))
        pool = sample_candidates(cell, n_poses, np.random.default_rng(300 + seed), rules, box).Q
        for name, Qc in (("planned", plan.Q), ("random", pool)):
            out = workdir / f"{name}-{seed}"
            simulate(cfg, out, force=True, poses=Qc)   # same seed: the same 30 random validation poses
            t0 = time.perf_counter()
            run = CalibrationRun(fgcal.load_dataset(out))
            res = run.solve("graph")
            v = res.camera_evaluation.vs_truth
            Q_val = np.unique(run.ds.truth.joints[run.ds.split_mask("validation")], axis=0)
            r = {"cell": f"{cfg.name} (rendered)", "seed": seed, "N": n_poses, "set": name,
                 "max_view_angle_deg": angle if name == "planned" else 60.0,
                 "scale_noise": scale_noise, "converged": bool(res.converged), "error_mm": v.position_mean_mm,
                 "solve_s": time.perf_counter() - t0,
                 "predicted_mm": predict_validation_error(cell, Qc, Q_val, rules=rules),
                 "predicted_planning_mm": predict_validation_error(cell, Qc, Q_val, rules=rules, exact=False)}
            r["predicted_constant_0.3px_mm"] = predict_validation_error(replace(cell, noise_model=None), Qc, Q_val,
                                                                        rules=rules)
            r.update(rendered_diagnostics(run, res))
            rows.append(r)
            print(json.dumps(r), flush=True)
    return rows


def timing(n_candidates: int = 20_000, n_poses: int = 30) -> dict:
    _, cell, rules, box = make_cell("eye-to-hand", 0)
    plan = plan_poses(cell, n_poses, PlanOptions(n_candidates=n_candidates, box=box, rules=rules))
    out = {"n_candidates": plan.n_candidates, "n_sampled": plan.n_sampled, "n_poses": n_poses,
           "exchange_swaps": plan.swaps, **{f"{k}_s": v for k, v in plan.timings.items()}}
    print(json.dumps(out), flush=True)
    return out


def main() -> None:
    from tools._machine import cpu_model

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", choices=("study", "staged", "rendered", "timing"), default="study")
    ap.add_argument("--cells", nargs="+", default=["eye-to-hand", "eye-in-hand"])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--sizes", type=int, nargs="+")
    ap.add_argument("--candidates", type=int, default=5000, help="feasible candidates per plan (study parts)")
    ap.add_argument("--criterion", choices=("D", "A"), default="D", help="design criterion of the study's plans")
    ap.add_argument("--config", help="--part rendered: simulation config (default: the paper's RAM cell)")
    ap.add_argument("--seed-list", type=int, nargs="+", help="--part rendered: these seeds instead of 0..seeds-1")
    ap.add_argument("--max-view-angle-deg", type=float, default=45.0, help="--part rendered: the planner's limit")
    ap.add_argument("--white-corners", action="store_true", help="--part rendered: plan without the scale noise")
    ap.add_argument("--out", help="write the rows as JSON here")
    args = ap.parse_args()
    t0 = time.perf_counter()
    if args.part == "study":
        rows = study(args.cells, args.seeds, args.sizes or [10, 20, 30], args.candidates, args.criterion)
    elif args.part == "staged":
        rows = staged_study(args.cells, args.seeds, args.sizes or [8, 10, 12, 15, 20], args.candidates)
    elif args.part == "rendered":
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            seeds = args.seed_list or list(range(args.seeds))
            rows = rendered(seeds, (args.sizes or [20])[0], args.candidates, Path(tmp),
                            Path(args.config) if args.config else SIM_CONFIG, args.max_view_angle_deg,
                            not args.white_corners)
    else:
        rows = [timing()]
    meta = {"machine": cpu_model(), "date": time.strftime("%Y-%m-%d"), "wall_s": time.perf_counter() - t0,
            "part": args.part, "candidates": args.candidates}
    print(json.dumps(meta))
    if args.out:
        Path(args.out).write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
