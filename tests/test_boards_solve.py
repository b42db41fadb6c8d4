"""End to end on simulated board corners: chessboard and ChArUco saddle corners, circle-grid centres (P = 1 point
per feature)."""

import numpy as np
import pytest

from fgcal.kinematics.lie import exp_so3, inv_se3, make_transform
from fgcal.kinematics.setup import EYE_IN_HAND, EYE_TO_HAND
from fgcal.records.problem import VisionProblem
from fgcal.solvers.camera.graph import GraphOptions, solve_graph
from fgcal.solvers.pipeline import SolveOptions, solve_problem
from fgcal.vision.boards import CharucoBoardSpec, ChessboardSpec, CircleGridSpec, board_target
from fgcal.vision.observations import ImageCorners
from tests.reprojection_checks import check_reprojection_jacobians
from tests.scenes import Q_CENTER, Q_SPREAD, small_scene


def board_problem(board, seed: int, n: int = 36, sigma_px: float = 0.2, whole_board: bool = False):
    """Eye-to-hand cell of tests.scenes with ``board`` on the tool, its printed side towards the camera."""
    rng = np.random.default_rng(seed)
    scene, _ = small_scene(rng, n=1)
    mm = board_target(board)
    w, h = board.size_m
    # the board frame's z points into the board: turn it by 180° about x so the print faces the camera
    T_tool_board = scene.T_tool_target @ make_transform(exp_so3([np.pi, 0.0, 0.0]), [0, 0, 0]) \
        @ make_transform(np.eye(3), [-w / 2, -h / 2, 0.0])
    pts = mm.corners_target()[:, 0]                                   # (N, 3)
    cam = scene.camera
    Q, obs = [], []
    while len(Q) < n:
        q = Q_CENTER + rng.uniform(-1, 1, 6) * Q_SPREAD * 0.6
        T = inv_se3(scene.T_base_cam) @ scene.robot_actual.fk(q) @ T_tool_board
        normal = -T[:3, 2]                                            # printed side's normal in the camera
        if normal @ (-T[:3, 3]) / np.linalg.norm(T[:3, 3]) < np.cos(np.radians(65)):
            continue
        px = cam.project(pts @ T[:3, :3].T + T[:3, 3])
        inside = np.all((px > 3) & (px < [cam.width - 4, cam.height - 4]), axis=1)
        if (whole_board and not inside.all()) or inside.sum() < 12:
            continue
        ids = np.nonzero(inside)[0]
        Q.append(q)
        uv = px[ids][:, None, :] + rng.normal(0, sigma_px, (len(ids), 1, 2))
        obs.append(ImageCorners(ids, uv, np.full((len(ids), 1), sigma_px)))
    Q = np.array(Q)
    readings = Q + rng.normal(0, 1e-4, Q.shape)
    truth = {"robot": scene.robot_actual, "T_base_cam": scene.T_base_cam, "T_tool_target": T_tool_board,
             "joints": Q, "camera": cam}
    return VisionProblem("eye-to-hand", scene.robot_nominal, cam, mm, [f"c{j}" for j in range(n)], np.arange(n),
                         readings, np.arange(n) < int(0.75 * n), obs, joint_sigma_rad=1e-4, pixel_sigma_px=sigma_px,
                         truth=truth)


BOARDS = {"chessboard": (ChessboardSpec(9, 6, 0.03), True),
          "charuco-corners": (CharucoBoardSpec(7, 5, 0.04, 0.03, "DICT_4X4_50", "corners"), False),
          "circle-grid": (CircleGridSpec("modified", 7, 8, 0.03), True)}


@pytest.mark.parametrize("name", sorted(BOARDS))
def test_board_corners_solved_by_both_methods(name, tmp_path):
    board, whole = BOARDS[name]
    problem = board_problem(board, seed=5, whole_board=whole)
    staged = solve_problem(problem, "staged")
    graph = solve_problem(problem, "graph", options=SolveOptions(graph=GraphOptions(compute_covariance=False)))
    assert staged.converged and graph.converged
    # a rigid board adds no feature-pose variables: its geometry is known
    assert not any(p.startswith("marker") for p in graph.parameter_names)
    nominal = graph.camera_evaluation.vs_truth_nominal_model.position_mean_mm
    g = graph.camera_evaluation.vs_truth.position_mean_mm
    s = staged.camera_evaluation.vs_truth.position_mean_mm
    assert g < 0.6 * nominal and g < s
    # residuals match the injected noise: 0.2 px per axis -> 0.28 px per corner
    assert 0.22 < graph.metrics["reprojection_rms_px"] < 0.34
    assert graph.validation_reprojection_rms_px < 1.0
    # hand-eye recovered in the board frame
    T = graph.transforms["T_tool_target"]
    assert np.linalg.norm(T[:3, 3] - problem.truth["T_tool_target"][:3, 3]) < 5e-3
    assert graph.residuals.corner.max() == 0          # one point per feature
    if name == "chessboard":                          # the result folder keeps the rigid point-feature map
        from fgcal.records.result import load_result

        back = load_result(graph.save(tmp_path / "res"))
        assert back.marker_map.rigid and back.marker_map.points_per_feature == 1 and back.marker_map.dictionary == ""
        np.testing.assert_allclose(back.marker_map.corners_target(), graph.marker_map.corners_target())


def test_rigid_board_target_scale_scales_the_whole_board():
    """A chessboard declared 3 % larger than printed: with the robot's nominal dimensions as the metric reference,
    the graph's target scale (acting on every board corner about the board origin) finds the print scale."""
    from dataclasses import replace

    problem = board_problem(BOARDS["chessboard"][0], seed=1, n=24, whole_board=True)
    problem.initial.update({"T_base_cam": problem.truth["T_base_cam"], "T_tool_target": problem.truth["T_tool_target"]})
    mm = problem.marker_map
    big = replace(mm, marker_length=1.03 * mm.marker_length, T_target_marker={
        m: np.vstack([np.c_[T[:3, :3], 1.03 * T[:3, 3]], [0, 0, 0, 1]]) for m, T in mm.T_target_marker.items()})
    opts = GraphOptions(estimate_target_scale=True, model="poe", twist_prior_sigma_v_m=2e-3)
    for board, expected in ((mm, 1.0), (big, 1 / 1.03)):
        res = solve_graph(replace(problem, marker_map=board), opts)
        s, sig = res.metrics["target_scale"], res.metrics["target_scale_sigma"]
        assert res.converged and abs(s - expected) < max(3 * sig, 2e-3), (s, sig, expected)
        assert sig < 0.005


@pytest.mark.parametrize("setup", [EYE_TO_HAND, EYE_IN_HAND], ids=str)
def test_point_feature_batch_jacobians_against_central_differences(setup):
    """The reprojection factor on P = 1 features (saddle corners: fixed poses, zero template) keeps its
    analytic Jacobians (the generalised CornerBatch path)."""

    from fgcal.factors.projection import project
    from fgcal.factors.reprojection import ChainState, CornerBatch, chain_points
    from fgcal.io.robot_file import load_robot
    from fgcal.kinematics.lie import exp_se3
    from tests.conftest import REPO

    rng = np.random.default_rng(4)
    robot = load_robot(REPO / "configs" / "robots" / "ur5.yaml")
    mm = board_target(ChessboardSpec(5, 4, 0.05))
    ids = np.array(mm.ids)
    Tm = np.stack([mm.T_target_marker[i] for i in ids])
    intr = np.array([900.0, 905.0, 640.0, 360.0, -0.1, 0.03, 1e-3, -1e-3, 0.01])
    Q = rng.uniform(-1, 1, 6) + rng.normal(0, 0.05, (2, 6))
    st = ChainState(robot.twists.copy(), robot.T_home, Q, exp_se3(rng.normal(size=6) * 0.3),
                    exp_se3(rng.normal(size=6) * 0.1), Tm, intr)
    obs = [ImageCorners(ids[:7], np.zeros((7, 1, 2)), np.full((7, 1), 0.3)),
           ImageCorners(ids[3:], np.zeros((len(ids) - 3, 1, 2)), np.full((len(ids) - 3, 1), 0.3))]
    batch = CornerBatch.from_images(obs, mm.feature_points_local())
    assert len(batch.uv) == 7 + len(ids) - 3 and np.all(batch.corner_local == 0)
    pc, _ = chain_points(st, batch, setup, False)
    st.T_cam_side = st.T_cam_side @ exp_se3(np.r_[0, 0, 0, pc.mean(0) - [0, 0, 1.0]])
    pc, _ = chain_points(st, batch, setup, False)
    assert np.all(pc[:, 2] > 0.2)
    uv = project(pc, intr) + rng.normal(size=(len(pc), 2)) * 3
    batch = CornerBatch(batch.n_images, batch.marker_ids, batch.config_slot, batch.marker_index, batch.corner_local, uv,
                        batch.sigma)
    check_reprojection_jacobians(st, batch, setup, markers=False, scale=False)


def test_corner_level_chessboard_dataset_through_fgcal_solve(tmp_path):
    """A dataset folder with corners.csv of saddle corners (corner = 0 per feature) solves like images would."""
    import yaml

    import fgcal
    from tests.conftest import REPO

    problem = board_problem(ChessboardSpec(9, 6, 0.03), seed=7, n=24, whole_board=True)
    rows = ["image,marker_id,corner,u,v"]
    for name, o in zip(problem.image_names, problem.observations, strict=True):
        pts = zip(o.marker_ids, o.corners_px[:, 0], strict=True)
        rows += [f"{name}.png,{i},0,{float(u)!r},{float(v)!r}" for i, (u, v) in pts]
    rows.append("c0.png,77,0,100.0,100.0")          # an id the board does not have: counted, not silent
    (tmp_path / "corners.csv").write_text("\n".join(rows) + "\n")
    q = problem.joints
    lines = ["image,pose_id,split," + ",".join(f"q{k + 1}" for k in range(6))]
    for j, name in enumerate(problem.image_names):
        split = "calibration" if problem.is_calibration[j] else "validation"
        lines.append(f"{name}.png,{j},{split}," + ",".join(repr(float(x)) for x in q[j]))
    (tmp_path / "samples.csv").write_text("\n".join(lines) + "\n")
    cam = problem.camera
    (tmp_path / "dataset.yaml").write_text(yaml.safe_dump({
        "format": "fgcal-dataset/1", "setup": "eye-to-hand", "robot": str(REPO / "configs" / "robots" / "ur5.yaml"),
        "camera": cam.to_dict(), "target": ChessboardSpec(9, 6, 0.03).to_dict(), "noise": {"pixel_sigma": 0.2}}))
    ds = fgcal.load_dataset(tmp_path)
    graph = fgcal.solve(ds, "graph", compute_covariance=False)
    assert graph.converged and graph.metrics["features_dropped"] == {"id not in the target": 1}
    assert graph.validation_reprojection_rms_px < 1.0 and graph.camera_evaluation.n_images == 6
    assert not any(p.startswith("marker") for p in graph.parameter_names)
    with pytest.raises(fgcal.errors.DatasetError, match="corner must be 0..0"):
        (tmp_path / "corners.csv").write_text("image,marker_id,corner,u,v\nc0.png,1,2,1.0,1.0\n")
        fgcal.solve(fgcal.load_dataset(tmp_path), "staged")


def test_marker_seen_in_one_calibration_image_is_left_out_with_a_reason():
    """A marker-map marker seen once would add a pose the data cannot fix: the graph leaves its corners out,
    says so in ``skipped``, and the result's map does not carry a guessed pose for it."""
    from fgcal.sim.corners import simulate_corner_problem
    from fgcal.solvers.camera.graph import solve_graph

    rng = np.random.default_rng(3)
    scene, Q = small_scene(rng, n=12)
    problem = simulate_corner_problem(scene, Q, np.arange(12) < 9, rng, pixel_sigma_px=0.3)
    cal = problem.images_of(calibration=True)
    counts = {m: sum(m in problem.observations[i].marker_ids for i in cal) for m in scene.marker_map_nominal.ids}
    m = max((c, m) for m, c in counts.items() if m != scene.marker_map_nominal.reference_marker)[1]
    seen = [i for i in cal if m in problem.observations[i].marker_ids]
    assert len(seen) >= 2 and scene.marker_map_nominal.faces
    for i in seen[1:]:                       # keep marker m in one calibration image only
        o = problem.observations[i]
        k = o.marker_ids != m
        problem.observations[i] = ImageCorners(o.marker_ids[k], o.corners_px[k], o.sigma_px[k])
    problem.initial.update(scene.hand_eye)
    res = solve_graph(problem, GraphOptions(compute_covariance=False))
    assert (problem.image_names[seen[0]], f"marker {m} left out: seen in only 1 calibration image, its pose would "
            "rest on that image alone") in res.skipped
    assert m not in res.marker_map.T_target_marker and f"marker{m}.x_m" not in res.parameter_names
    assert m in res.metrics["markers_left_out_single_view"]
    assert [f.marker_id for f in res.marker_map.faces].count(m) == 0
    assert len(res.marker_map.faces) == len(scene.marker_map_nominal.faces)


def write_tool_pose_dataset(folder, problem: VisionProblem, corner_rows: list[str], target: dict,
                            pixel_sigma: float) -> None:
    """A hand-eye-only corner-level dataset in ``folder`` (eye-to-hand): ``corner_rows`` as corners.csv's rows
    (``image,marker_id,corner,u,v`` without the header), the tool poses of ``problem``'s truth as samples.csv."""
    import yaml

    from fgcal.kinematics.lie import quat_wxyz_from_matrix

    lines = ["image,pose_id,x,y,z,qw,qx,qy,qz"]
    T = problem.truth["robot"].fk(problem.truth["joints"])
    for j, name in enumerate(problem.image_names):
        q = quat_wxyz_from_matrix(T[j][:3, :3])
        lines.append(f"{name}.png,{j}," + ",".join(repr(float(x)) for x in (*T[j][:3, 3], *q)))
    (folder / "corners.csv").write_text("\n".join(["image,marker_id,corner,u,v", *corner_rows]) + "\n")
    (folder / "samples.csv").write_text("\n".join(lines) + "\n")
    (folder / "dataset.yaml").write_text(yaml.safe_dump({
        "format": "fgcal-dataset/1", "setup": "eye-to-hand", "camera": problem.camera.to_dict(), "target": target,
        "noise": {"pixel_sigma": pixel_sigma}}))


def test_hand_eye_only_board_dataset_counts_unknown_ids(tmp_path):
    """Tool poses + saddle corners (corners.csv): solved, and a detected id the board lacks is counted."""
    import fgcal

    problem = board_problem(ChessboardSpec(9, 6, 0.03), seed=9, n=12, whole_board=True)
    rows = ["c0.png,99,0,10.0,10.0"]
    for name, o in zip(problem.image_names, problem.observations, strict=True):
        rows += [f"{name}.png,{i},0,{float(u)!r},{float(v)!r}" for i, (u, v) in zip(o.marker_ids, o.corners_px[:, 0],
                                                                                     strict=True)]
    write_tool_pose_dataset(tmp_path, problem, rows, ChessboardSpec(9, 6, 0.03).to_dict(), 0.2)
    res = fgcal.solve(fgcal.load_dataset(tmp_path), "staged", split_seed=0)
    assert res.metrics["features_dropped"] == {"id not in the target": 1}
    assert ("c0.png", "id(s) [99] are not in the target (ignored)") in res.skipped
    assert np.linalg.norm(res.transforms["T_tool_target"][:3, 3] - problem.truth["T_tool_target"][:3, 3]) < 5e-3
