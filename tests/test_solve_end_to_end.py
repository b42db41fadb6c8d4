"""End-to-end: simulated cells with injected kinematic errors, solved by both methods."""

import numpy as np
import pytest

from fgcal.errors import SolveError
from fgcal.records.result import ResultError, load_result
from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.camera.graph import GraphOptions, solve_graph
from fgcal.solvers.pipeline import SolveOptions, solve_problem
from fgcal.vision.observations import ImageCorners
from tests.scenes import small_scene


@pytest.fixture(scope="module")
def cell():
    rng = np.random.default_rng(3)
    scene, Q = small_scene(rng, n=40)
    problem = simulate_corner_problem(scene, Q, np.arange(40) < 30, rng, pixel_sigma_px=0.3)
    return scene, problem


@pytest.fixture(scope="module")
def solved(cell):
    _, problem = cell
    return solve_problem(problem, "staged"), solve_problem(problem, "graph")


def test_both_methods_converge_and_the_graph_wins(solved):
    staged, graph = solved
    assert staged.converged and graph.converged and graph.status == "converged"
    g, s = graph.camera_evaluation.vs_truth, staged.camera_evaluation.vs_truth
    nominal = graph.camera_evaluation.vs_truth_nominal_model
    assert g.position_mean_mm < 0.6 * nominal.position_mean_mm
    assert g.position_mean_mm < s.position_mean_mm
    assert g.orientation_mean_deg < s.orientation_mean_deg
    # the residuals match the injected corner noise: 0.3 px per axis -> 0.42 px per corner
    assert 0.35 < graph.metrics["reprojection_rms_px"] < 0.5
    assert graph.identifiability.full_rank
    assert graph.metrics["covariance_method"] == "marginals"


def test_graph_recovers_the_marker_map_within_its_uncertainty(cell, solved):
    scene, _ = cell
    graph = solved[1]
    z = []
    for m in scene.marker_map_true.ids:
        if m == 0:
            continue
        i = graph.parameter_names.index(f"marker{m}.x_m")
        d = np.linalg.inv(graph.marker_map.T_target_marker[m]) @ scene.marker_map_true.T_target_marker[m]
        z.append(d[:3, 3] / graph.parameter_sigmas[i:i + 3])
    z = np.concatenate(z)
    assert np.sqrt(np.mean(z**2)) < 2.0 and np.abs(z).max() < 4.5   # normalised errors ~ N(0, 1)


def test_gauge_is_the_only_null_space(cell):
    """Without the gauge factor the data leave exactly 6 directions (the base frame) undetermined."""
    from fgcal.solvers.camera import graph as G

    _, problem = cell
    problem = problem.__class__(**{**problem.__dict__, "initial": {"T_base_cam": cell[0].T_base_cam,
                                                                   "T_tool_target": cell[0].T_tool_target}})
    opts = GraphOptions(gauge_sigma=1e6, model="poe")  # a gauge factor this weak carries no information
    res = G.solve_graph(problem, opts, {"twists": cell[0].robot_actual.twists,
                                        "markers": cell[0].marker_map_true.T_target_marker})
    assert res.identifiability.n_parameters - res.identifiability.rank == 6


def test_robust_loss_survives_corrupted_corners(cell, solved):
    scene, problem = cell
    rng = np.random.default_rng(11)
    bad_obs = []
    for o in problem.observations:
        c = o.corners_px.copy()
        hit = rng.random(c.shape[:2]) < 0.05
        shift = rng.uniform(20, 50, c.shape) * rng.choice([-1, 1], c.shape)
        c[hit] += shift[hit]
        bad_obs.append(ImageCorners(o.marker_ids, c, o.sigma_px))
    corrupted = problem.__class__(**{**problem.__dict__, "observations": bad_obs})
    robust = solve_problem(corrupted, "graph")
    clean = solved[1].camera_evaluation.vs_truth.position_mean_mm
    assert robust.converged
    assert robust.camera_evaluation.vs_truth.position_mean_mm < 1.5 * clean
    plain = solve_problem(corrupted, "graph",              # no loss and no outlier stages
                          options=SolveOptions(graph=GraphOptions(loss="none"), outliers=None))
    assert plain.camera_evaluation.vs_truth.position_mean_mm > robust.camera_evaluation.vs_truth.position_mean_mm


def test_iteration_limit_is_not_reported_as_converged(cell):
    _, problem = cell
    res = solve_problem(problem, "graph", options=SolveOptions.from_keywords(max_iterations=1))  # staged too
    assert not res.converged and res.status == "max_iterations"


def test_too_few_configurations(cell):
    _, problem = cell
    few = problem.subset([0, 1])
    with pytest.raises(SolveError, match="only 2 calibration images gave a PnP pose"):
        solve_problem(few, "staged")


def test_result_folder_round_trip(solved, tmp_path):
    graph = solved[1]
    out = graph.save(tmp_path / "res")
    assert {p.name for p in out.iterdir()} == {"robot.yaml", "robot_nominal.yaml", "calibration.yaml",
                                               "residuals.csv", "report.md"}
    back = load_result(out)
    np.testing.assert_array_equal(back.robot.twists, graph.robot.twists)
    # load_result returns what was saved: the starting model too, and history records that name their cost
    np.testing.assert_array_equal(back.robot_nominal.twists, graph.robot_nominal.twists)
    assert not np.array_equal(back.robot_nominal.twists, back.robot.twists)
    assert [h.cost for h in back.history] == pytest.approx([h.cost for h in graph.history])
    assert {(h.cost_name, h.cost_unit) for h in back.history} == {("whitened cost", "-")}
    assert back.accuracy("truth") == graph.accuracy("truth") and back.accuracy("truth").position_mean_mm > 0
    assert back.residuals.column_names == ("du_px", "dv_px")
    np.testing.assert_array_equal(back.transforms["T_base_cam"], graph.transforms["T_base_cam"])
    np.testing.assert_allclose(back.parameter_sigmas, graph.parameter_sigmas)
    assert back.converged and back.residuals.rms() == pytest.approx(graph.residuals.rms(), rel=1e-5)
    with pytest.raises(ResultError, match="exists; pass force=True"):
        graph.save(out)
    graph.save(out, force=True)
    assert not list(tmp_path.glob(".res.*"))   # no temp folders left behind


def test_joint_variables_off_and_intrinsics_on(cell):
    _, problem = cell
    init = problem.__class__(**{**problem.__dict__, "initial": {"T_base_cam": cell[0].T_base_cam,
                                                                "T_tool_target": cell[0].T_tool_target}})
    fixed = solve_graph(init, GraphOptions(estimate_joints=False, estimate_intrinsics=True))
    assert fixed.converged and "fx" in fixed.parameter_names
    assert "joint_correction_rms_rad" not in fixed.metrics
    assert abs(fixed.camera.fx - problem.camera.fx) < 5.0


def test_predicted_tool_uncertainty_matches_the_errors(solved):
    graph = solved[1]
    pred = graph.camera_evaluation.predicted_position_sigma
    cell = graph.camera_evaluation.vs_truth_cell.position_rms_mm
    assert len(pred.per_pose_mm) == 10 and 0.3 < cell / pred.mean_mm < 3.0


def test_marginals_fallback_gives_the_same_sigmas(cell, solved, monkeypatch):
    import fgcal.solvers.camera.graph_covariance as gc

    def refuse(*args, **kwargs):
        raise RuntimeError("Indeterminant linear system (simulated)")

    monkeypatch.setattr(gc.gtsam, "Marginals", refuse)
    _, problem = cell
    res = solve_problem(problem, "graph")
    assert res.metrics["covariance_method"] == "schur-pinv"
    np.testing.assert_allclose(res.parameter_sigmas, solved[1].parameter_sigmas, rtol=0.02)


@pytest.mark.parametrize("kwargs, message", [
    ({"pixel_sigma_px": 0.0}, r"pixel_sigma_px must be > 0"),
    ({"joint_sigma_rad": -1.0}, r"joint_sigma_rad must be > 0"),
    ({"loss": "tukey"}, r"loss must be one of"),
    ({"intrinsics_prior_sigmas": (1.0,) * 7}, r"needs 9 values"),
    ({"max_iterations": 0}, r"max_iterations must be >= 1"),
])
def test_graph_options_bad_input(kwargs, message):
    from fgcal.errors import InputError

    with pytest.raises(InputError, match=message):
        GraphOptions(**kwargs)


def test_target_scale_recovers_a_printer_scaling():
    """Markers printed 1 % too large: the target-scale variable finds it, with the robot's dimensions as the
    metric reference; without it the solve absorbs the error as a wrong-sized cell."""
    from dataclasses import replace

    rng = np.random.default_rng(5)
    scene, Q = small_scene(rng, n=40)
    big = replace(scene.marker_map_true, marker_length=scene.marker_map_true.marker_length * 1.01)
    scene = replace(scene, marker_map_true=big)
    problem = simulate_corner_problem(scene, Q, np.arange(40) < 30, rng, pixel_sigma_px=0.1)
    fixed = solve_problem(problem, "graph")
    free = solve_problem(problem, "graph", options=SolveOptions(
        graph=GraphOptions(estimate_target_scale=True, twist_prior_sigma_v_m=0.002)))
    s, sig = free.metrics["target_scale"], free.metrics["target_scale_sigma"]
    assert abs(s - 1.01) < max(3 * sig, 1e-3) and sig < 0.005 and free.metrics["scale_determined"]
    assert free.camera_evaluation.vs_truth.position_mean_mm < fixed.camera_evaluation.vs_truth.position_mean_mm


def test_eye_in_hand_cell_is_calibrated_by_both_methods():
    """Camera on the tool, target fixed in the cell: the mirrored chain, end to end."""
    from dataclasses import replace

    from fgcal.kinematics.lie import exp_so3, make_transform
    from tests.scenes import Q_CENTER

    rng = np.random.default_rng(8)
    scene, _ = small_scene(rng, n=1)
    T_tool_cam = make_transform(exp_so3([0.0, 0.0, np.pi / 2]), [0.0, 0.03, 0.06])
    T_base_cam = scene.robot_nominal.fk(Q_CENTER) @ T_tool_cam
    T_base_target = T_base_cam @ make_transform(exp_so3([np.pi, 0.0, 0.0]), [0.0, 0.0, 0.9])
    cell = replace(scene, setup="eye-in-hand", T_base_cam=T_tool_cam, T_tool_target=T_base_target)
    Q = cell.sample_configurations(40, rng, Q_CENTER, np.array([0.3, 0.2, 0.2, 0.3, 0.3, 0.8]))
    problem = simulate_corner_problem(cell, Q, np.arange(40) < 30, rng, pixel_sigma_px=0.3)
    staged = solve_problem(problem, "staged")
    graph = solve_problem(problem, "graph")
    assert staged.converged and graph.converged and set(graph.transforms) == {"T_base_target", "T_tool_cam"}
    # a camera on the tool sees the fixed target only over small joint ranges: the problem is poorly
    # conditioned, so the test asks for what the data allow — errors at the Cramér–Rao bound, better than staged
    from fgcal.solvers.camera.crb import crb_ratio

    assert graph.camera_evaluation.vs_truth.position_mean_mm < staged.camera_evaluation.vs_truth.position_mean_mm
    assert crb_ratio(graph, problem)["z_rms_all"] < 2.0
    assert graph.identifiability.full_rank
    assert graph.metrics["reprojection_rms_px"] < 0.5


def test_gram_threshold_sits_above_the_rounding_of_the_normal_equations():
    """Singular values taken as sqrt(eig(AᵀA)) are exact only to ~sqrt(n eps) s_max: the threshold is raised to
    10 sqrt(n eps), so a null direction that rounding puts at 1e-8 (seen on AMD EPYC) does not count as rank."""
    from fgcal.solvers.camera.graph_covariance import gram_rcond, identifiability_from_information

    rng = np.random.default_rng(0)
    A = rng.normal(size=(400, 60))
    A[:, -3:] = A[:, :3] @ rng.normal(size=(3, 3))         # 3 exact dependencies
    info = A.T @ A
    info += 1e-15 * np.abs(info).max() * rng.normal(size=info.shape)   # rounding of the elimination
    info = (info + info.T) / 2
    ident = identifiability_from_information(info, [f"p{k}" for k in range(60)], 1e-8)
    assert ident.rank == 57 and ident.rcond == gram_rcond(1e-8, 60) > 1e-7
    assert gram_rcond(1e-3, 60) == 1e-3                   # a coarser threshold is kept as asked
