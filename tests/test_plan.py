"""Pose planning (fgcal.plan): visibility, information, design, tour, predictions, CLI and bad input."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fgcal.errors import InputError
from fgcal.kinematics.lie import exp_se3, exp_so3, make_transform
from fgcal.plan import Feasibility, PlanOptions, cell_from_scene, plan_poses, read_poses_csv, sampling_box
from fgcal.plan.candidates import observe, sample_candidates
from fgcal.plan.design import _gains, criterion_value, select
from fgcal.plan.information import information_factors, parameter_model, pose_information
from fgcal.plan.tour import joint_space_tour, tour_length
from fgcal.testing import numerical_jacobian
from tests.conftest import REPO, use_quick_figures
from tests.scenes import Q_CENTER, Q_SPREAD, small_scene

SIM_CONFIG = REPO / "configs" / "sim" / "paper_ur5_ram.yaml"
RULES = Feasibility(min_markers=2)


def _matching(scene, rules=RULES):
    return replace(scene, max_view_angle_rad=rules.max_view_angle_rad, min_marker_side_px=rules.min_marker_side_px,
                   border_px=rules.border_px)


def _eye_to_hand(seed=0):
    scene, _ = small_scene(np.random.default_rng(seed), n=1)
    return _matching(scene), Q_SPREAD


def _eye_in_hand(seed=0):
    """Camera on the tool, a 5x4 ArUco grid board fixed in the cell 0.6 m in front of it at Q_CENTER."""
    from fgcal.vision.boards import GridBoardSpec
    from fgcal.vision.target_map import board_as_marker_map

    scene, _ = small_scene(np.random.default_rng(seed), n=1)
    board = board_as_marker_map(GridBoardSpec(5, 4, 0.04, 0.01))
    centre = np.mean([T[:3, 3] for T in board.T_target_marker.values()], axis=0)
    T_tool_cam = make_transform(exp_so3([0.0, 0.0, np.pi / 2]), [0.0, 0.03, 0.06])
    T_base_cam = scene.robot_nominal.fk(Q_CENTER) @ T_tool_cam
    T_base_target = T_base_cam @ make_transform(exp_so3([np.pi, 0, 0]), [0, 0, 0.6]) @ make_transform(
        np.eye(3), -centre)
    cell = replace(scene, setup="eye-in-hand", T_base_cam=T_tool_cam, T_tool_target=T_base_target,
                   marker_map_nominal=board, marker_map_true=board)
    return _matching(cell), np.array([0.3, 0.25, 0.25, 0.35, 0.35, 0.8])


@pytest.mark.parametrize("make", [_eye_to_hand, _eye_in_hand], ids=["eye-to-hand", "eye-in-hand"])
def test_visibility_matches_the_simulator(make):
    """The planner's vectorised visibility is Scene.visible_corners' rule set, marker by marker."""
    scene, spread = make()
    cell = cell_from_scene(scene)
    scene = replace(scene, robot_actual=scene.robot_nominal, marker_map_true=scene.marker_map_nominal)
    Q = Q_CENTER + np.random.default_rng(1).uniform(-1, 1, (150, 6)) * spread
    ob = observe(cell, Q, RULES)
    ids = np.array(cell.marker_map.ids)
    n_seen = 0
    for q, vis, px in zip(Q, ob["visible"], ob["corners_px"], strict=True):
        expected = scene.visible_corners(scene.T_cam_target(q)[0])
        assert set(ids[vis]) == set(expected)
        for k in np.nonzero(vis)[0]:
            np.testing.assert_allclose(px[k], expected[int(ids[k])], atol=1e-9)
        n_seen += vis.sum()
    assert n_seen > 100   # the test looked at real views


def _pixels(cell, theta, q):
    """Pixels [px] of every marker at parameter perturbation θ = [δtwists, δbase, δtool] and joints q."""
    n6 = 6 * cell.robot.n_joints
    robot = cell.robot.with_twists(cell.robot.twists + theta[:n6].reshape(-1, 6))
    Xb = cell.X_base_side @ exp_se3(theta[n6: n6 + 6])
    Xt = cell.X_tool_side @ exp_se3(theta[n6 + 6:])
    moved = replace(cell, X_base_side=Xb, X_tool_side=Xt)
    T = moved.T_cam_target(robot.fk(q)[None])[0]
    c = cell.marker_map.corners_target(cell.marker_map.ids) @ T[:3, :3].T + T[:3, 3]
    return cell.camera.project(c).ravel()


@pytest.mark.parametrize("make", [_eye_to_hand, _eye_in_hand], ids=["eye-to-hand", "eye-in-hand"])
@pytest.mark.parametrize("noise", [None, "edge-white", "edge"])
def test_information_matches_central_differences(make, noise):
    """BᵀB equals the joint-value Schur complement of the central-difference Jacobian of the whitened corners
    (constant corner noise; the edge detector's per-marker noise model, white or with its correlated
    marker-scale error, whitened here by the Cholesky factor of each marker's full 8x8 covariance)."""
    scene, spread = make()
    cell = replace(cell_from_scene(scene), noise_model=noise and noise.split("-")[0], scale_noise=noise == "edge")
    assert cell.models_marker_scale == (noise == "edge")
    model = parameter_model(cell, "poe")
    Q = sample_candidates(cell, 2, np.random.default_rng(3), RULES, sampling_box(cell, Q_CENTER, spread)).Q
    ob = observe(cell, Q, RULES)
    B = information_factors(cell, model, Q, ob["visible"])
    P = B.shape[2]
    for q, vis, px, Bi in zip(Q, ob["visible"], ob["corners_px"], B, strict=True):
        rows = np.repeat(vis, 8)   # 4 corners x (u, v) per marker
        sig, s_scale = cell.corner_sigmas(px[vis]), cell.marker_scale_sigmas(px[vis])
        blocks = []
        for k, c in enumerate(px[vis]):
            r = (c - c.mean(axis=0)).ravel()
            C = sig[k] ** 2 * np.eye(8) + (0.0 if s_scale is None else s_scale[k] ** 2) * np.outer(r, r)
            blocks.append(np.linalg.inv(np.linalg.cholesky(C)))
        W = np.zeros((8 * len(blocks), 8 * len(blocks)))
        for k, b in enumerate(blocks):
            W[8 * k: 8 * k + 8, 8 * k: 8 * k + 8] = b
        Jp = W @ numerical_jacobian(lambda th, q=q: _pixels(cell, th, q), np.zeros(P))[rows]
        Jq = W @ numerical_jacobian(lambda qq: _pixels(cell, np.zeros(P), qq), q)[rows]
        S = Jq.T @ Jq + np.eye(6) / cell.joint_sigma_rad ** 2
        info = Jp.T @ Jp - Jp.T @ Jq @ np.linalg.solve(S, Jq.T @ Jp)
        assert np.abs(Bi.T @ Bi - info).max() < 1e-5 * np.abs(info).max()
    if noise is not None:
        assert cell.corner_sigmas(ob["corners_px"][0][ob["visible"][0]]).max() < 0.5 * cell.pixel_sigma_px
    if noise == "edge":   # the scale error only removes information, and it matters (depth from marker size)
        lam, lam_white = (pose_information(c, Q, ob["visible"]) for c in (cell, replace(cell, scale_noise=False)))
        for a, b in zip(lam, lam_white, strict=True):    # generalised eigenvalues of (Λ, Λ_white): in (0, 1]
            L = np.linalg.cholesky(b)
            ev = np.linalg.eigvalsh(np.linalg.solve(L, np.linalg.solve(L, a).T))
            assert ev.max() < 1 + 1e-6 and ev.min() < 0.99


def test_gains_match_brute_force():
    rng = np.random.default_rng(0)
    B = rng.normal(size=(20, 6, 9))
    A = rng.normal(size=(9, 9))
    M = A @ A.T + np.eye(9)
    W = np.diag(rng.uniform(0.1, 2, 9))
    for crit in ("D", "A"):
        g = _gains(B, M, crit, W)
        brute = [criterion_value(M + b.T @ b, crit, W) - criterion_value(M, crit, W) for b in B]
        np.testing.assert_allclose(g, brute if crit == "D" else -np.array(brute), rtol=1e-8, atol=1e-10)


def test_exchange_improves_on_greedy_and_random_subsets():
    rng = np.random.default_rng(1)
    B = rng.normal(size=(200, 6, 12)) * rng.uniform(0.1, 3, (200, 1, 12))
    M0 = np.eye(12) * 1e-2

    def logdet(idx):
        return criterion_value(M0 + np.einsum("mip,miq->pq", B[idx], B[idx]), "D", None)

    greedy = select(B, M0, 5, exchange=False)
    exch = select(B, M0, 5, exchange=True)
    assert len(set(exch.chosen)) == 5
    assert logdet(exch.chosen) >= logdet(greedy.chosen) - 1e-9
    assert logdet(exch.chosen) > max(logdet(rng.choice(200, 5, replace=False)) for _ in range(200))


def test_tour_is_a_short_permutation():
    rng = np.random.default_rng(2)
    Q = rng.uniform(-2, 2, (25, 6))
    order = joint_space_tour(Q)
    assert sorted(order) == list(range(25))
    assert tour_length(Q, order) < 0.7 * tour_length(Q, np.arange(25))
    line = np.outer(rng.permutation(10), np.ones(6)).astype(float)   # points on a line: the tour sweeps it
    o = joint_space_tour(line, start=line.min(axis=0))
    assert np.all(np.diff(line[o, 0]) == 1)


def test_planned_poses_beat_random_ones_and_the_prediction_holds():
    """End to end on corner-level data: planned 12 poses vs 12 random feasible ones, solved by the graph."""
    from fgcal.plan.planner import predict_validation_error
    from fgcal.sim.corners import simulate_corner_problem
    from fgcal.solvers.camera.graph import GraphOptions
    from fgcal.solvers.pipeline import SolveOptions, solve_problem

    scene, spread = _eye_to_hand(seed=4)
    cell = cell_from_scene(scene)
    box = sampling_box(cell, Q_CENTER, spread)
    plan = plan_poses(cell, 12, PlanOptions(n_candidates=1500, box=box, rules=RULES, seed=1))
    pool = sample_candidates(cell, 60, np.random.default_rng(9), RULES, box).Q
    Q_val, Q_rand = pool[:30], pool[30:42]
    errors, predicted = {}, {}
    for name, Qc in (("planned", plan.Q), ("random", Q_rand)):
        Q = np.vstack([Qc, Q_val])
        problem = simulate_corner_problem(scene, Q, np.arange(len(Q)) < 12, np.random.default_rng(5))
        res = solve_problem(problem, "graph", options=SolveOptions(graph=GraphOptions(model="poe")))  # as planned
        assert res.converged or name == "random"   # 12 random poses can leave the graph poorly conditioned
        assert res.error_model.free_twists and res.metrics["model"]["model"] == "poe"   # the twists as variables
        errors[name] = res.camera_evaluation.vs_truth.position_mean_mm
        predicted[name] = predict_validation_error(cell, Qc, Q_val, rules=RULES)
    assert predicted["planned"] < 0.6 * predicted["random"] and errors["planned"] < errors["random"]
    assert 1 / 1.5 < predicted["planned"] / errors["planned"] < 1.5   # one noise draw (study: benchmarks/bench_plan.py)
    assert plan.Q.shape == (12, 6) and np.all(plan.markers_in_view >= 2)
    assert np.all(plan.max_view_angle_deg <= 60.0 + 1e-9) and np.all(plan.min_marker_side_px >= 15.0)
    assert plan.tour_length_rad <= plan.tour_length_unordered_rad + 1e-12
    assert plan.unobservable == [] and plan.observability["O3"] > 0


@pytest.mark.parametrize("model", ["dh", "offsets", "frames"])
def test_other_error_models_plan(model):
    scene, spread = _eye_to_hand()
    cell = cell_from_scene(scene)
    plan = plan_poses(cell, 8, PlanOptions(n_candidates=300, box=sampling_box(cell, Q_CENTER, spread), model=model,
                                           rules=RULES, exact_prediction=False))
    assert plan.model.startswith(model) and np.isfinite(plan.predicted_error_mm) and plan.unobservable == []


def test_a_optimal_plan_predicts_less_error_than_random():
    from fgcal.plan.planner import predict_validation_error

    scene, spread = _eye_in_hand()
    cell = cell_from_scene(scene)
    box = sampling_box(cell, Q_CENTER, spread)
    plan = plan_poses(cell, 10, PlanOptions(n_candidates=800, box=box, rules=RULES, criterion="A"))
    pool = sample_candidates(cell, 40, np.random.default_rng(4), RULES, box).Q
    rand = predict_validation_error(cell, pool[:10], pool[10:], rules=RULES, exact=False)
    assert predict_validation_error(cell, plan.Q, pool[10:], rules=RULES, exact=False) < rand


def test_a_joint_that_cannot_move_is_named_up_front():
    scene, spread = _eye_to_hand()
    cell = cell_from_scene(scene)
    box = sampling_box(cell, Q_CENTER, spread)
    box[5] = [0.3, 0.3 + 1e-9]   # the wrist_3 joint is stuck
    plan = plan_poses(cell, 8, PlanOptions(n_candidates=300, box=box, rules=RULES, exact_prediction=False))
    assert plan.unobservable and all("wrist_3" in d for d in plan.unobservable)


def test_bad_requests_say_what_to_change():
    scene, spread = _eye_to_hand()
    cell = cell_from_scene(scene)
    box = sampling_box(cell, Q_CENTER, spread)
    away = replace(cell, X_base_side=cell.X_base_side @ make_transform(exp_so3([0, np.pi, 0]), [0, 0, 0]))
    with pytest.raises(InputError, match=r"behind the camera .* turn the camera towards the target"):
        plan_poses(away, 5, PlanOptions(n_candidates=50, box=box))
    with pytest.raises(InputError, match=r"never seen well .* relax --min-markers \(20\)"):
        plan_poses(cell, 5, PlanOptions(n_candidates=50, box=box, rules=Feasibility(min_markers=20)))
    few = replace(cell.robot.joints[0], limits=(0.0, 1e-9))
    with pytest.raises(InputError, match=r"only \d+ feasible configurations .* lower the number of poses"):
        from fgcal.plan.candidates import check_candidates

        c = sample_candidates(cell, 30, np.random.default_rng(0), RULES, box, max_samples=20)
        check_candidates(c, 30, cell, RULES)
    with pytest.raises(InputError, match=r"model 'scara'"):
        plan_poses(cell, 5, PlanOptions(n_candidates=50, box=box, model="scara"))
    with pytest.raises(InputError, match=r"outside the robot's limits"):
        sampling_box(replace(cell, robot=replace(cell.robot, joints=(few, *cell.robot.joints[1:]))),
                     Q_CENTER + 1.0, np.full(6, 0.1))
    with pytest.raises(InputError, match=r"number of poses must be >= 1"):
        plan_poses(cell, 0)
    with pytest.raises(InputError, match=r"noise_model \(--corner-noise\) must be None"):
        replace(cell, noise_model="magic")


def test_cli_plan_target_and_existing(tmp_path, monkeypatch):
    from fgcal.cli.main import main
    from fgcal.sim.simulate import load_sim_config, simulate

    out = tmp_path / "plan"
    assert main(["plan", str(SIM_CONFIG), "-n", "6", "--candidates", "200", "--out", str(out), "-q"]) == 0
    Q = read_poses_csv(out / "poses.csv", 6)
    assert Q.shape == (6, 6) and (out / "plan.png").stat().st_size > 10_000
    header = (out / "poses.csv").read_text().splitlines()[0]
    assert header.endswith("markers_in_view,corners_in_view,min_marker_side_px,max_view_angle_deg,contribution_mm")
    import csv

    with open(out / "poses.csv", encoding="utf-8") as f:   # the config's min_markers (4) is honoured
        assert all(int(r["markers_in_view"]) >= 4 for r in csv.DictReader(f))
    use_quick_figures(monkeypatch)      # the figure was drawn and checked above: the next plans build theirs only
    assert main(["plan", str(SIM_CONFIG), "-n", "6", "--out", str(out)]) == 1            # no --force
    assert main(["plan", str(SIM_CONFIG), "--target-mm", "2.0", "--candidates", "200", "--out", str(out),
                 "--force"]) == 0
    import yaml

    summary = yaml.safe_load((out / "plan.yaml").read_text())
    assert summary["predicted_mean_validation_error_planning_mm"] <= 2.0 and summary["n_poses"] < 30
    cfg = load_sim_config(SIM_CONFIG, {"mode": "corners", "n_calibration": 5, "n_validation": 1,
                                       "calibration_images": 0})
    ds = simulate(cfg, tmp_path / "ds")
    assert main(["plan", str(SIM_CONFIG), "-n", "4", "--candidates", "200", "--existing", str(ds), "--out",
                 str(out), "--force"]) == 0
    e = yaml.safe_load((out / "plan.yaml").read_text())["existing"]
    assert e["n_existing"] == 5 and e["predicted_gain_mm"] > 0
    assert main(["plan", str(SIM_CONFIG), "-n", "4", "--min-markers", "40", "--out", str(tmp_path / "x")]) == 1


def test_simulate_renders_exactly_the_planned_poses(tmp_path, quick_figures):
    import fgcal
    from fgcal.cli.main import main

    out = tmp_path / "plan"
    assert main(["plan", str(SIM_CONFIG), "-n", "5", "--candidates", "200", "--out", str(out), "-q"]) == 0
    ds_dir = tmp_path / "ds"
    assert main(["simulate", str(SIM_CONFIG), "--mode", "corners", "--poses", str(out / "poses.csv"),
                 "--n-validation", "2", "--out", str(ds_dir), "-q"]) == 0
    ds = fgcal.load_dataset(ds_dir)
    cal = ds.split_mask("calibration")
    np.testing.assert_allclose(ds.truth.joints[cal], read_poses_csv(out / "poses.csv", 6), atol=1e-8)
    assert cal.sum() == 5 and (~cal).sum() == 2
    bad = tmp_path / "bad.csv"
    bad.write_text("q1,q2\n0,0\n")
    assert main(["simulate", str(SIM_CONFIG), "--mode", "corners", "--poses", str(bad), "--out",
                 str(tmp_path / "ds2")]) == 1


def test_frustum_candidates_solved_by_ik_are_feasible():
    from fgcal.plan.candidates import frustum_candidates

    scene, _ = _eye_in_hand()
    cell = cell_from_scene(scene)
    c = frustum_candidates(cell, 20, np.random.default_rng(0), RULES, chunk=256)
    assert len(c) == 20 and cell.robot.within_limits(c.Q).all()
    ob = observe(cell, c.Q, RULES)
    assert np.all(ob["visible"].sum(axis=1) >= RULES.min_markers) and ob["in_view"].all()
    plan = plan_poses(cell, 6, PlanOptions(n_candidates=60, ik_candidates=30, rules=RULES, exact_prediction=False))
    assert plan.n_candidates == 60 and np.isfinite(plan.predicted_error_mm)


def test_saddle_corner_board_visibility_and_information():
    """Point features (a chessboard's inner corners, P = 1): visibility as the simulator's, information vs
    central differences, and a plan with partial views allowed."""
    from fgcal.plan import load_cell
    from fgcal.sim.simulate import load_sim_config

    path = REPO / "configs" / "sim" / "eye_in_hand_chessboard.yaml"
    cell, hints = load_cell(path)
    rules = Feasibility(min_markers=12, min_marker_side_px=0.0, whole_target=False)
    scene = load_sim_config(path).scene
    scene = replace(scene, robot_actual=scene.robot_nominal, marker_map_true=scene.marker_map_nominal,
                    max_view_angle_rad=rules.max_view_angle_rad, border_px=rules.border_px)
    box = sampling_box(cell, hints["q_center"], hints["q_spread"])
    Q = np.random.default_rng(2).uniform(box[:, 0], box[:, 1], (40, 6))
    ob = observe(cell, Q, rules)
    ids = np.array(cell.marker_map.ids)
    for q, vis in zip(Q, ob["visible"], strict=True):
        assert set(ids[vis]) == set(scene.visible_corners(scene.T_cam_target(q)[0]))
    assert ob["visible"].sum() > 100
    q = sample_candidates(cell, 1, np.random.default_rng(3), rules, box).Q
    vis = observe(cell, q, rules)["visible"]
    B = information_factors(cell, parameter_model(cell, "poe"), q, vis)[0]
    P = B.shape[1]
    rows = np.repeat(vis[0], 2)
    sigma = cell.point_sigma_px if cell.noise_model else cell.pixel_sigma_px   # an image cell: the saddle noise
    assert cell.corner_sigmas(np.zeros((3, 1, 2))).tolist() == [sigma] * 3
    Jp = numerical_jacobian(lambda th: _pixels(cell, th, q[0]), np.zeros(P))[rows] / sigma
    Jq = numerical_jacobian(lambda qq: _pixels(cell, np.zeros(P), qq), q[0])[rows] / sigma
    info = Jp.T @ Jp - Jp.T @ Jq @ np.linalg.solve(Jq.T @ Jq + np.eye(6) / cell.joint_sigma_rad ** 2, Jq.T @ Jp)
    assert np.abs(B.T @ B - info).max() < 1e-5 * np.abs(info).max()
    plan = plan_poses(cell, 8, PlanOptions(n_candidates=300, box=box, rules=rules, exact_prediction=False))
    assert np.all(plan.markers_in_view >= 12) and plan.corners_in_view[0] == plan.markers_in_view[0]
