"""Variance-component estimation (fgcal.solvers.core.noise): the sigmas of the noise groups from the residuals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import fgcal
from fgcal.errors import InputError
from fgcal.kinematics.setup import MeasurementType
from fgcal.records.result import CalibrationResult
from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.camera.graph import GraphOptions
from fgcal.solvers.core import noise
from fgcal.solvers.pipeline import SolveOptions, solve_problem
from fgcal.validate import AUTO
from tests.scenes import small_scene
from tests.test_handeye_only import make_dataset

POSE = MeasurementType.POSE


@pytest.fixture(scope="module")
def corner_cell():
    rng = np.random.default_rng(3)
    scene, Q = small_scene(rng, n=40)
    return scene, simulate_corner_problem(scene, Q, np.arange(40) < 30, rng, pixel_sigma_px=0.3)


def marker_z(scene, res: CalibrationResult) -> np.ndarray:
    """Marker position errors vs truth over the result's 1-sigma (~ N(0, 1) when the covariance is right)."""
    z = []
    for m in scene.marker_map_true.ids:
        if m == 0:
            continue
        i = res.parameter_names.index(f"marker{m}.x_m")
        d = np.linalg.inv(res.marker_map.T_target_marker[m]) @ scene.marker_map_true.T_target_marker[m]
        z.append(d[:3, 3] / res.parameter_sigmas[i:i + 3])
    return np.concatenate(z)


def test_corner_sigma_5x_wrong_is_recovered_and_the_covariance_follows(corner_cell):
    scene, problem = corner_cell
    # the declared camera (no intrinsics CV) and no trust checks: the noise estimate and its covariance are under
    # test here, and these two solves alone decide them (the CV candidates and the verdict's extra target-scale
    # solve took 2/3 of the test's time)
    declared = GraphOptions(pixel_sigma_px=1.5, model="poe", estimate_intrinsics=False)   # 5x the true 0.3 px
    staged = solve_problem(problem, "staged", options=SolveOptions(check_camera=False, trust_checks=False))
    plain = solve_problem(problem, "graph", staged=staged, options=SolveOptions(
        graph=declared, outliers=None, estimate_noise=False, trust_checks=False))
    est = solve_problem(problem, "graph", staged=staged, options=SolveOptions(
        graph=declared, outliers=None, estimate_noise=True, trust_checks=False))
    g = est.metrics["noise_estimation"]["groups"]["corners"]
    assert g["declared"] == 1.5 and g["identifiable"]
    assert abs(g["estimated"] / 0.3 - 1) < 0.10
    assert 0.8 * g["n"] < g["redundancy"] < g["n"]
    rounds = est.metrics["noise_estimation"]["rounds"]
    assert 2 <= len(rounds) <= 8 and rounds[0]["sigmas"]["corners"] == 1.5
    # the declared sigma's covariance is ~5x too wide; the estimated one matches the actual errors
    assert np.sqrt(np.mean(marker_z(scene, plain) ** 2)) < 0.4
    assert 0.6 < np.sqrt(np.mean(marker_z(scene, est) ** 2)) < 1.6
    assert "noise_estimation" not in plain.metrics


def test_hand_eye_tool_pose_sigmas_are_recovered(tmp_path: Path):
    root, _ = make_dataset(tmp_path / "he", m=45, seed=1, sigma_px=0.2, tool_noise_m=5e-4,
                           yaml_extra={"noise": {"pixel_sigma": 1.0, "tool_sigma_m": 2e-3, "tool_sigma_rad": 1e-3}})
    res = fgcal.solve(fgcal.load_dataset(root), "graph", estimate_noise=True)
    g = res.metrics["noise_estimation"]["groups"]
    assert abs(g["corners"]["estimated"] / 0.2 - 1) < 0.10
    assert abs(g["tool_position"]["estimated"] / 5e-4 - 1) < 0.25      # 30 poses x 3 axes
    assert g["tool_position"]["unit"] == "m" and g["tool_position"]["n"] == 90
    assert g["tool_rotation"]["estimated"] < 0.5e-3                     # true 0.2 mrad, declared 1 mrad
    assert res.options["estimate_noise"] is True


def test_bad_input_is_named():
    def solve(_sigmas):
        return CalibrationResult("graph", "eye-to-hand", None, None, True, "converged")

    with pytest.raises(InputError, match="max_rounds must be >= 1"):
        noise.iterate(solve, {"corners": 0.3}, max_rounds=0)
    with pytest.raises(InputError, match="finite and > 0.*corners"):
        noise.iterate(solve, {"corners": -0.3})
    with pytest.raises(InputError, match="did not keep its graph"):
        noise.iterate(solve, {"corners": 0.3})


def test_tracker_position_and_rotation_sigmas_are_recovered():
    from fgcal.io.robot_file import load_robot
    from fgcal.kinematics.lie import exp_se3
    from fgcal.solvers.tracker.tracker import TrackerOptions, solve_tracker
    from tests.test_tracker import UR10, _synthetic

    robot = load_robot(UR10)
    _, Q, M, _, Xt = _synthetic(robot, 100, 4, 1e-5, 5e-5)
    init = {"T_tool_probe": Xt @ exp_se3(np.array([0, 0, 0.01, 0, 0, -0.016]))}
    opts = TrackerOptions(model="poe", compute_covariance=False)
    res = noise.solve_tracker(POSE, 1e-4, 5e-4, None, lambda sx, sr, _sj: solve_tracker(
        robot, Q, M, POSE, sx, sr, opts, init))                       # declared 10x the truth
    g = res.metrics["noise_estimation"]["groups"]
    assert abs(g["tracker_position"]["estimated"] / 1e-5 - 1) < 0.15
    assert abs(g["tracker_rotation"]["estimated"] / 5e-5 - 1) < 0.15
    assert g["tracker_position"]["n"] == 300 and "corners" not in g


def test_estimate_noise_on_a_staged_solve_is_an_error():
    with pytest.raises(InputError, match="estimate_noise applies to the graph only"):
        SolveOptions.from_keywords(method="staged", estimate_noise=True)


def test_rendered_datasets_declare_the_measured_corner_noise_of_their_target():
    from fgcal.sim.simulate import rendered_pixel_sigma
    from fgcal.vision.boards import CharucoBoardSpec, ChessboardSpec, GridBoardSpec

    assert rendered_pixel_sigma(ChessboardSpec(9, 6, 0.04)) == 0.06          # saddle corners
    assert rendered_pixel_sigma(CharucoBoardSpec(7, 5, 0.04, 0.03, "DICT_4X4_50", "corners")) == 0.06
    assert rendered_pixel_sigma(CharucoBoardSpec(7, 5, 0.04, 0.03, "DICT_4X4_50", "markers")) == 0.3
    assert rendered_pixel_sigma(GridBoardSpec(4, 3, 0.05, 0.01)) == 0.3
    assert rendered_pixel_sigma(None) == 0.3                                  # marker map


def test_defaults_follow_the_study():
    from fgcal.solvers.pipeline import SolveOptions

    # the camera graph estimates its noise and keeps the estimate only when CV confirms it (docs/trust.md)
    assert noise.DEFAULTS == {"graph": AUTO, "hand_eye": False, "tracker": AUTO}
    assert SolveOptions().estimate_noise is AUTO and SolveOptions(estimate_noise="auto").estimate_noise is AUTO
    assert SolveOptions.from_keywords(estimate_noise=False).estimate_noise is False
    assert SolveOptions.from_keywords(estimate_noise=True).estimate_noise is True
    with pytest.raises(InputError, match="estimate_noise"):
        SolveOptions(estimate_noise="sometimes")


def test_cli_flag_reaches_the_result_file(tmp_path: Path):
    import argparse

    import yaml

    from fgcal.cli.cmd_solve import add_solver_arguments, solver_keywords
    from fgcal.cli.main import main

    root, _ = make_dataset(tmp_path / "he", m=18, seed=2)
    assert main(["solve", str(root), "--out", str(tmp_path / "r"), "--estimate-noise", "-q"]) == 0
    data = yaml.safe_load((tmp_path / "r" / "calibration.yaml").read_text())
    groups = data["metrics"]["noise_estimation"]["groups"]
    assert set(groups) == {"corners", "tool_position", "tool_rotation"}
    assert groups["corners"]["unit"] == "px" and groups["corners"]["redundancy"] > 0
    p = argparse.ArgumentParser()
    add_solver_arguments(p)
    assert solver_keywords(p.parse_args(["--no-estimate-noise"]))["estimate_noise"] is False
    assert "estimate_noise" not in solver_keywords(p.parse_args([]))
    with pytest.raises(SystemExit):     # the two flags exclude each other
        p.parse_args(["--estimate-noise", "--no-estimate-noise"])
