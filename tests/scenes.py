"""Small simulated cells shared by tests (corner-level, fast)."""

from __future__ import annotations

import numpy as np

from fgcal.io.robot_file import load_robot
from fgcal.kinematics.lie import make_transform
from fgcal.sim.robots import perturb_robot
from fgcal.sim.scene import Scene, look_at, perturb_marker_map
from fgcal.vision.camera import Camera
from fgcal.vision.targets import rhombicuboctahedron_target
from tests.conftest import REPO

Q_CENTER = np.array([0.0, -1.2, 1.8, -0.6, 1.57, 0.0])
Q_SPREAD = np.array([0.5, 0.4, 0.4, 0.6, 0.6, 1.5])


def small_scene(rng: np.random.Generator, n: int = 30, dist=(0.05, -0.1, 0.0, 0.0, 0.0)):
    """The paper-like cell: UR5, RAM target (30 mm markers) on the tool, a 1280x720 camera ~1.1 m away."""
    nominal = load_robot(REPO / "configs" / "robots" / "ur5.yaml")
    actual = perturb_robot(nominal, rng, 2e-3, 5e-4)
    camera = Camera(1280, 720, 950.0, 950.0, 640.0, 360.0, np.array(dist, float))
    mm = rhombicuboctahedron_target(0.03, 0.04)
    T_tool_target = make_transform(np.eye(3), [0.0, 0.0, 0.06])
    T = nominal.fk(Q_CENTER) @ T_tool_target
    T_base_cam = look_at(T[:3, 3] + 1.1 * nominal.fk(Q_CENTER)[:3, 2] + [0, 0, 0.25], T[:3, 3])
    scene = Scene(nominal, actual, camera, mm, perturb_marker_map(mm, rng, 2e-3, 3e-4), T_base_cam, T_tool_target)
    return scene, scene.sample_configurations(n, rng, Q_CENTER, Q_SPREAD)


def small_corner_problem(n: int, seed: int = 0):
    """A corner-level VisionProblem of :func:`small_scene` (0.3 px noise) whose hand-eye start is off by 0.3 deg /
    5 mm (the joint graph's benchmark problem; the start a solve has to move from)."""
    from fgcal.kinematics.lie import exp_se3
    from fgcal.sim.corners import simulate_corner_problem

    rng = np.random.default_rng(seed)
    scene, Q = small_scene(rng, n=n)
    problem = simulate_corner_problem(scene, Q, np.ones(n, bool), rng, pixel_sigma_px=0.3)
    d = np.r_[np.radians([0.3, -0.2, 0.2]), 0.005, -0.003, 0.004]
    problem.initial = {"T_base_cam": scene.T_base_cam @ exp_se3(d), "T_tool_target": scene.T_tool_target @ exp_se3(-d)}
    return problem


def eye_in_hand_board_scene(rng: np.random.Generator, n: int = 30):
    """The same UR5 with the camera on the flange looking at a 5x4 ArUco grid board (40 mm markers) fixed 0.6 m
    in front of it at Q_CENTER (as benchmarks/bench_plan.py's eye-in-hand cell)."""
    from dataclasses import replace

    from fgcal.kinematics.lie import exp_so3
    from fgcal.vision.boards import GridBoardSpec
    from fgcal.vision.target_map import board_as_marker_map

    scene, _ = small_scene(rng, 1)
    board = board_as_marker_map(GridBoardSpec(5, 4, 0.04, 0.01))
    mid = np.mean([T[:3, 3] for T in board.T_target_marker.values()], axis=0)
    T_tool_cam = make_transform(exp_so3([0.0, 0.0, np.pi / 2]), [0.0, 0.03, 0.06])
    T_base_target = (scene.robot_nominal.fk(Q_CENTER) @ T_tool_cam @ make_transform(exp_so3([np.pi, 0, 0]),
                     [0, 0, 0.6]) @ make_transform(np.eye(3), -mid))
    scene = replace(scene, setup="eye-in-hand", T_base_cam=T_tool_cam, T_tool_target=T_base_target,
                    marker_map_nominal=board, marker_map_true=board, max_view_angle_rad=float(np.radians(60.0)),
                    min_marker_side_px=15.0)
    spread = np.array([0.3, 0.25, 0.25, 0.35, 0.35, 0.8])
    return scene, scene.sample_configurations(n, rng, Q_CENTER, spread, min_markers=4)


#: a 640 x 480 camera with distortion for rendered board views (tests/test_intrinsics_markers.py)
BOARD_VIEW_CAMERA = Camera(640, 480, 560.0, 560.0, 322.0, 238.0, np.array([-0.15, 0.08, 4e-4, -3e-4, 0.0]))


def board_views(board, n: int, seed: int, gamma: float = 1.0, camera: Camera = BOARD_VIEW_CAMERA,  # noqa: ANN001
                distance=(0.30, 0.40)) -> list[np.ndarray]:
    """``n`` rendered views of ``board`` (a board spec) by ``camera``, tilted 15–45° in varied directions at
    ``distance`` [m], with a ``gamma`` camera response (:class:`fgcal.sim.render.RenderSettings`)."""
    from fgcal.kinematics.lie import exp_so3
    from fgcal.sim.render import RenderSettings, render_board

    rng = np.random.default_rng(seed)
    w, h = board.size_m
    out = []
    for k in range(n):
        axis = np.r_[rng.normal(size=2), 0.0]
        R = exp_so3(axis / np.linalg.norm(axis) * np.radians(15 + 30 * k / n)) @ exp_so3([0, 0, rng.uniform(-.3, .3)])
        t = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.02, 0.02), rng.uniform(*distance)])
        out.append(render_board(camera, board, make_transform(R, t - R @ [w / 2, h / 2, 0]), int(rng.integers(1 << 30)),
                                RenderSettings(gamma=gamma))[0])
    return out
