"""The paper's iterative least squares (eqs. 30–32, 45): recovery, rank handling, convergence, bad input."""

import numpy as np
import pytest

from fgcal import InputError, SolveError, identify
from fgcal.experiments.paper import TABLE1_ACTUAL, run_paper_experiment
from fgcal.records.identifiability import analyse, solve_identifiable
from fgcal.sim.robots import noisy_poses, perturb_robot, random_configurations


def test_paper_experiment_noise_free_recovers_table1_exactly():
    exp = run_paper_experiment(seed=0)
    res = exp.result
    assert res.converged and res.status == "converged"
    assert res.identifiability.rank == 42 and res.identifiability.full_rank
    nominal, final = res.history[0].validation, res.history[-1].validation
    assert nominal.position_mean_mm > 1.0 and nominal.orientation_mean_deg > 0.1
    assert final.position_mean_mm < 1e-6 and final.orientation_mean_deg < 1e-7
    np.testing.assert_allclose(res.robot.twists, TABLE1_ACTUAL, atol=1e-12)
    # the paper: "almost zero after the second iteration"
    assert res.history[2].validation.position_mean_mm < 1e-3


def test_paper_experiment_with_noise_reduces_error_to_the_noise_level():
    sigma_m, sigma_rad = 1e-4, np.radians(0.01)
    exp = run_paper_experiment(seed=1, sigma_position_m=sigma_m, sigma_rotation_rad=sigma_rad)
    res = exp.result
    nominal, final = res.history[0].validation, res.history[-1].validation
    assert res.converged
    assert final.position_mean_mm < nominal.position_mean_mm / 20
    # 50 poses x 6 equations for 42 parameters: the fitted model averages the noise down, so the
    # validation error sits below the per-pose measurement noise (|n| ~ 1.6 σ for 3-D noise).
    assert final.position_mean_mm < 1.6 * sigma_m * 1e3
    assert final.orientation_mean_deg < 1.6 * np.degrees(sigma_rad)
    # the calibration residual cannot fall far below the noise it was fitted to (no over-fitting to zero)
    assert res.history[-1].calibration.position_mean_mm > 0.3 * sigma_m * 1e3


def test_perturbed_robot_satisfies_the_papers_conditions(ur5, rng):
    actual = perturb_robot(ur5, rng)
    w, v = actual.twists[:, :3], actual.twists[:, 3:]
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(np.sum(w * v, axis=1), 0.0, atol=1e-15)
    assert np.abs(actual.twists - ur5.twists).max() > 1e-4


def test_random_perturbation_recovered_with_home_error(ur5, rng):
    actual = perturb_robot(ur5, rng, sigma_home_rad=2e-3, sigma_home_m=1e-3)
    Q = random_configurations(ur5, 30, rng)
    res = identify(ur5, Q, actual.fk(Q))
    assert res.converged
    np.testing.assert_allclose(res.robot.fk(Q), actual.fk(Q), atol=1e-10)


def test_rank_deficient_data_are_reported_and_solved_on_the_identifiable_subspace(ur5, rng):
    """Only joints 1 and 2 move: most twist parameters are not determined by these poses."""
    actual = perturb_robot(ur5, rng)
    Q = np.zeros((40, 6))
    Q[:, :2] = rng.uniform(-3, 3, (40, 2))
    res = identify(ur5, Q, actual.fk(Q))
    ident = res.identifiability
    assert not ident.full_rank and ident.rank < 42
    assert ident.unidentifiable.shape == (42 - ident.rank, 42)
    assert len(ident.describe_directions()) == 42 - ident.rank
    assert np.all(np.isfinite(res.parameters))
    assert res.history[-1].calibration.position_mean_mm < 1e-6    # the data are still fitted
    # and the undetermined directions were not moved: the update is orthogonal to the null space
    step = res.parameters - res.parameters_initial
    assert np.abs(ident.unidentifiable @ step).max() < 1e-6


def test_solve_identifiable_never_inverts_a_singular_matrix(rng):
    J = rng.normal(size=(20, 5))
    J[:, 4] = J[:, 0] + J[:, 1]            # exactly redundant column
    y = rng.normal(size=20)
    sol = solve_identifiable(J, y)
    assert sol.identifiability.rank == 4 and np.isfinite(sol.x).all()
    d = sol.identifiability.unidentifiable[0]
    np.testing.assert_allclose(np.abs(d) / np.abs(d).max(), [1, 1, 0, 0, 1], atol=1e-9)
    full = analyse(rng.normal(size=(20, 5)))
    assert full.full_rank and np.isfinite(full.condition_number)


def test_iteration_limit_is_reported_as_not_converged(ur5, rng):
    actual = perturb_robot(ur5, rng)
    Q = random_configurations(ur5, 20, rng)
    res = identify(ur5, Q, actual.fk(Q), max_iterations=1)
    assert not res.converged and res.status == "max_iterations" and res.iterations == 1
    records = []
    identify(ur5, Q, actual.fk(Q), callback=records.append)
    assert records[0].iteration == 0 and records[-1].update_norm < 1e-9


def test_identify_bad_input(ur5, rng):
    Q = random_configurations(ur5, 10, rng)
    T = ur5.fk(Q)
    with pytest.raises(SolveError, match=r"3 poses give 18 equations for 42 parameters"):
        identify(ur5, Q[:3], T[:3])
    with pytest.raises(InputError, match=r"joint readings must have shape \(m, 6\)"):
        identify(ur5, Q[:, :5], T)
    with pytest.raises(InputError, match=r"expected 10 tool poses"):
        identify(ur5, Q, T[:9])
    T_bad = T.copy()
    T_bad[4, 0, 3] = np.nan
    with pytest.raises(InputError, match=r"tool poses contain NaN or inf \(row 4\)"):
        identify(ur5, Q, T_bad)
    with pytest.raises(InputError, match="max_iterations must be >= 1"):
        identify(ur5, Q, T, max_iterations=0)


def test_noisy_poses_statistics(rng):
    T = np.repeat(np.eye(4)[None], 20000, axis=0)
    noisy = noisy_poses(T, rng, sigma_position_m=1e-3, sigma_rotation_rad=1e-3)
    assert abs(noisy[:, :3, 3].std() - 1e-3) < 3e-5
    np.testing.assert_allclose(noisy[:, 3], T[:, 3])
