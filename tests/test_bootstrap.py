"""Bootstrap over configurations (issue 12): resampling grouped by pose_id, spreads next to the covariance's."""

from dataclasses import replace

import numpy as np
import pytest

from fgcal.errors import InputError
from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.camera.staged import StagedOptions
from fgcal.solvers.core.bootstrap import attach, bootstrap, predicted_tool_positions_m, resample_configurations
from fgcal.solvers.pipeline import SolveOptions, solve_problem
from tests.scenes import small_scene

#: the nominal marker map (no bundle adjustment): keeps each run well under a second
FAST = SolveOptions(staged=StagedOptions(estimate_marker_map=False))


@pytest.fixture(scope="module")
def cell():
    rng = np.random.default_rng(11)
    scene, Q = small_scene(rng, n=20)
    problem = simulate_corner_problem(scene, Q, np.arange(20) < 15, rng, pixel_sigma_px=0.3, repeats=2)
    return problem, solve_problem(problem, "staged", options=FAST)


def test_resampling_keeps_frames_of_a_configuration_together(cell):
    problem, _ = cell
    r = resample_configurations(problem, np.random.default_rng(0))
    assert r.n_configs == problem.n_configs and int(r.is_calibration.sum()) == 15
    # every configuration keeps both of its frames, copies get their own configuration index and image names
    assert np.all(np.bincount(r.config_of_image) == 2) and len(set(r.image_names)) == len(r.image_names)
    np.testing.assert_array_equal(r.joints[~r.is_calibration], problem.joints[~problem.is_calibration])
    drawn = r.joints[r.is_calibration]
    assert len(np.unique(drawn, axis=0)) < 15        # with replacement: some configurations twice


def test_staged_bootstrap_spreads(cell):
    problem, staged = cell
    b = bootstrap(problem, staged, 3, lambda p: solve_problem(p, "staged", options=FAST), seed=1)
    assert b.n_runs + b.n_failed == 3 and b.n_runs >= 2
    assert b.parameter_std.shape == (36,) and np.all(np.isfinite(b.parameter_std)) and b.parameter_std.max() > 0
    assert b.position_spread_mm.shape == (5,) and np.all(b.position_spread_mm > 0)
    s = b.summary()
    assert s.covariance_position_sigma_mean_mm is None          # the staged method has no covariance
    assert s.position_spread_mean_mm == pytest.approx(float(b.position_spread_mm.mean()))
    res = replace(staged, metrics=dict(staged.metrics))
    attach(res, problem, 2, lambda p: staged)       # what a solve records (every run: the same result)
    assert res.bootstrap.n_runs + res.bootstrap.n_failed == 2 and "bootstrap" not in staged.metrics
    assert res.verdict is None or res.verdict.bootstrap == res.bootstrap


def test_predicted_positions_are_the_target_origin_in_the_camera(cell):
    problem, staged = cell
    Q = problem.joints[:3]
    p = predicted_tool_positions_m(staged, Q)
    T = np.linalg.inv(staged.transforms["T_base_cam"]) @ staged.robot.fk(Q) @ staged.transforms["T_tool_target"]
    np.testing.assert_allclose(p, T[:, :3, 3], atol=1e-12)


def test_bad_run_counts_are_errors(cell):
    problem, staged = cell
    with pytest.raises(InputError, match="at least 2 runs"):
        bootstrap(problem, staged, 1, lambda p: solve_problem(p, "staged", options=FAST))
    with pytest.raises(InputError, match="bootstrap must be 0"):
        SolveOptions(bootstrap=1)
