"""The paper's POE iteration must not run away (issue 12): shortened / damped steps, best iterate kept."""

import numpy as np
import pytest

from fgcal.io.robot_file import load_robot
from fgcal.kinematics.lie import exp_se3
from fgcal.kinematics.robot import pose_error_space
from fgcal.sim.robots import noisy_poses, perturb_robot
from fgcal.solvers.core.identify import identify
from tests.conftest import REPO

Q_CENTER = np.array([0.0, -1.2, 1.8, -0.6, 1.57, 0.0])
Q_SPREAD = np.array([0.5, 0.4, 0.4, 0.6, 0.6, 1.5])


def pose_set(seed: int, spread: float, flipped: float, angle_rad: float, m: int = 30):
    """Tool poses of a UR5 with paper-size errors, 1 mm / 1 mrad noise and a fraction of flipped poses
    (what a one-marker PnP ambiguity gives), over joint ranges ``spread`` x the paper's."""
    rng = np.random.default_rng(seed)
    nominal = load_robot(REPO / "configs" / "robots" / "ur5.yaml")
    actual = perturb_robot(nominal, rng, 3e-3, 1.5e-3)
    Q = Q_CENTER + rng.uniform(-1, 1, (m, 6)) * Q_SPREAD * spread
    T = noisy_poses(actual.fk(Q), rng, 1e-3, 1e-3)
    for i in np.nonzero(rng.random(m) < flipped)[0]:
        w = rng.normal(size=3)
        T[i] = T[i] @ exp_se3(np.r_[angle_rad * w / np.linalg.norm(w), 0, 0, 0])
    return nominal, Q, T


@pytest.fixture(scope="module")
def unstable():
    """Poorly excited joints + 10 % flipped poses: the plain iteration's fixed point has ρ ≈ 4 (study)."""
    return pose_set(1, 0.05, 0.10, 0.5)


def test_plain_iteration_runs_away_on_the_unstable_set(unstable):
    nominal, Q, T = unstable
    plain = identify(nominal, Q, T, max_iterations=8, damping=False)
    costs = [h.cost for h in plain.history]
    assert plain.status == "diverged" and costs[-1] > 1e3 * costs[0]
    # the best iterate is handed back, never the runaway one
    y = pose_error_space(T, plain.robot.fk(Q))
    assert float(np.sum(y * y)) == pytest.approx(min(costs), rel=1e-9)


def test_damped_iteration_never_raises_the_cost(unstable):
    nominal, Q, T = unstable
    res = identify(nominal, Q, T, max_iterations=20)
    costs = np.array([h.cost for h in res.history])
    assert np.all(np.diff(costs) < 0)
    assert costs[-1] < 0.97 * costs[0]
    assert any(h.step_fraction < 1 or h.damping > 0 for h in res.history[1:])   # the plain step was refused


def test_the_damped_solution_repels_the_plain_iteration(unstable):
    """Why it ran away: started at the damped solution, the plain step leaves it and grows (ρ > 1)."""
    nominal, Q, T = unstable
    damped = identify(nominal, Q, T, max_iterations=20)
    again = identify(damped.robot, Q, T, max_iterations=3, damping=False)
    assert again.history[1].cost > 10 * again.history[0].cost


def test_well_posed_data_take_the_papers_plain_steps():
    nominal, Q, T = pose_set(0, 1.0, 0.0, 0.0)
    damped = identify(nominal, Q, T)
    plain = identify(nominal, Q, T, damping=False)
    assert damped.converged and plain.converged
    assert all(h.step_fraction == 1.0 and h.damping == 0.0 for h in damped.history)
    np.testing.assert_allclose(damped.parameters, plain.parameters, atol=1e-6)   # µm / µrad


def test_ill_conditioned_set_converges_to_the_plain_fixed_point():
    """Overshooting first steps (joint ranges x0.02) are shortened; the end point is the same minimum."""
    nominal, Q, T = pose_set(2, 0.02, 0.0, 0.0)
    damped = identify(nominal, Q, T, max_iterations=40)
    plain = identify(nominal, Q, T, max_iterations=40, damping=False)
    assert damped.converged and plain.converged
    assert damped.history[-1].cost == pytest.approx(plain.history[-1].cost, rel=1e-6)


def test_staged_history_carries_the_least_squares_cost(tmp_path):
    """result.history of the staged method: IterationRecord's Σ‖y‖² with its name and unit (it used to store
    the mean position error in mm as 'cost'); the position error stays as an extra number."""
    from fgcal.records.result import load_result
    from fgcal.sim.corners import simulate_corner_problem
    from fgcal.solvers.pipeline import solve_problem
    from tests.scenes import small_scene

    rng = np.random.default_rng(3)
    scene, Q = small_scene(rng, n=14)
    res = solve_problem(simulate_corner_problem(scene, Q, np.arange(14) < 10, rng, pixel_sigma_px=0.3), "staged")
    assert {(h.cost_name, h.cost_unit) for h in res.history} == {("pose residual sum of squares", "rad^2 + m^2")}
    costs = np.array([h.cost for h in res.history])
    assert np.all(np.isfinite(costs)) and costs[-1] == costs.min() and costs[-1] < costs[0]
    assert all(h.info["position_mean_mm"] > 0 for h in res.history)
    res.save(tmp_path / "r")
    back = load_result(tmp_path / "r")
    assert [(h.cost, h.cost_name) for h in back.history] == [(h.cost, h.cost_name) for h in res.history]


def test_where_the_plain_iteration_converges_after_an_excursion_its_end_point_is_kept(monkeypatch):
    """Without the watchdog the damped iteration refuses the plain step that overshoots (cost x26) and no
    damped step of the first-order Jacobian lowers the cost: alone it would stop at the start. The plain
    iteration recovers and converges there, to a cost 15x lower: identify returns that end point."""
    import fgcal.solvers.core.identify as ident_mod

    nominal, Q, T = pose_set(2, 0.02, 0.0, 0.0)
    plain = identify(nominal, Q, T, max_iterations=20, damping=False)
    assert plain.converged and plain.history[1].cost > 10 * plain.history[0].cost     # the excursion
    monkeypatch.setattr(ident_mod, "_WATCHDOG", 0)
    res = identify(nominal, Q, T, max_iterations=20)
    assert res.converged and res.history[-1].cost == pytest.approx(plain.history[-1].cost, rel=1e-9)
    assert res.history[-1].cost < plain.history[0].cost / 10


def test_last_bit_noise_in_the_cost_changes_nothing(monkeypatch):
    """What differs between CPUs (AMD vs Intel, BLAS builds): the rounding of each cost evaluation. With every
    cost perturbed by 1e-13 relative (the size of the FK's rounding here), the well-posed set still takes only
    the paper's plain steps and ends at the same parameters: a step counts as lowering the cost only beyond
    rounding (pose_cost_rounding). With exact comparisons it took a damped step (damping 1e4) in 2 of 5 runs,
    as on AMD EPYC."""
    import fgcal.solvers.core.identify as ident_mod

    nominal, Q, T = pose_set(0, 1.0, 0.0, 0.0)
    clean = identify(nominal, Q, T)
    real_cost = ident_mod._cost
    rng = np.random.default_rng(5)

    def jittered(robot, P, Q_, T_):
        c, model = real_cost(robot, P, Q_, T_)
        return c * (1 + 1e-13 * rng.uniform(-1, 1)), model

    monkeypatch.setattr(ident_mod, "_cost", jittered)
    for _ in range(5):
        res = identify(nominal, Q, T)
        assert res.converged
        assert all(h.step_fraction == 1.0 and h.damping == 0.0 for h in res.history)
        np.testing.assert_allclose(res.parameters, clean.parameters, atol=1e-9)


def test_cost_rounding_scales_with_the_cost_and_the_pose_size():
    from fgcal.kinematics.robot import pose_cost_rounding

    _, _, T = pose_set(0, 1.0, 0.0, 0.0)
    small, large = pose_cost_rounding(1e-20, T), pose_cost_rounding(1e-4, T)
    assert 0 < small < large < 1e-4 * 1e-10          # far below any real decrease of the cost
    T2 = T.copy()
    T2[:, :3, 3] *= 10
    assert pose_cost_rounding(1e-4, T2) > 5 * large   # poses 10x as far from the origin round 10x coarser
    assert pose_cost_rounding(float("inf"), T) == 0.0
