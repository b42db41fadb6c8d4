"""SolveOptions.trust_checks=False (compare's learning-curve points): the same calibration, without the verdict's
trust checks and the target-scale evidence solve."""

from dataclasses import replace

import numpy as np

from fgcal.kinematics.lie import exp_se3
from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.camera.graph import GraphOptions
from fgcal.solvers.pipeline import SolveOptions, solve_problem
from tests.scenes import small_scene


def test_without_trust_checks_the_calibration_is_the_same():
    rng = np.random.default_rng(5)
    scene, Q = small_scene(rng, n=9)
    problem = simulate_corner_problem(scene, Q, np.arange(9) < 7, rng, pixel_sigma_px=0.3)
    d = np.r_[np.radians([0.3, -0.2, 0.2]), 0.005, -0.003, 0.004]
    problem.initial = {"T_base_cam": scene.T_base_cam @ exp_se3(d), "T_tool_target": scene.T_tool_target @ exp_se3(-d)}
    base = SolveOptions(graph=GraphOptions(compute_covariance=False), init="nominal", outliers=None,
                        estimate_noise=False)
    on = solve_problem(problem, "graph", options=base)
    off = solve_problem(problem, "graph", options=replace(base, trust_checks=False))
    assert on.converged and off.converged
    np.testing.assert_array_equal(off.parameter_values, on.parameter_values)
    assert off.validation_reprojection_rms_px == on.validation_reprojection_rms_px
    assert on.verdict.checks and "target_scale_evidence" in on.metrics
    assert not off.verdict.checks and "target_scale_evidence" not in off.metrics
