"""The Python-driven Levenberg–Marquardt (fgcal.solvers.core.lm.DampedLM) against GTSAM's own optimizer, and the
property its speed rests on: a Python-owned Values reaches a CustomFactor callback without a copy."""

import gtsam
import numpy as np
import pytest

from fgcal.kinematics.lie import exp_se3
from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.camera.graph import LAMBDA_INITIAL, GraphOptions, build_graph
from fgcal.solvers.core.lm import DampedLM, levenberg_marquardt
from tests.scenes import small_scene


@pytest.fixture(scope="module")
def cell_graph():
    """A 12-configuration robust (Huber) graph started 5 cm / 3° off in hand-eye (LM has to reject steps)."""
    rng = np.random.default_rng(3)
    scene, Q = small_scene(rng, n=12)
    problem = simulate_corner_problem(scene, Q, np.ones(12, bool), rng, pixel_sigma_px=0.3)
    d = 10 * np.r_[np.radians([0.3, -0.2, 0.2]), 0.005, -0.003, 0.004]
    problem.initial = {"T_base_cam": scene.T_base_cam @ exp_se3(d), "T_tool_target": scene.T_tool_target @ exp_se3(-d)}
    graph, _, values0, _, _ = build_graph(problem, GraphOptions(model="poe", loss="huber"))
    return graph, values0


@pytest.mark.parametrize("solver", ["MULTIFRONTAL_CHOLESKY", "MULTIFRONTAL_QR"])
def test_damped_lm_takes_gtsam_s_steps(cell_graph, solver):
    graph, values0 = cell_graph
    params = gtsam.LevenbergMarquardtParams()
    params.setDiagonalDamping(True)
    params.setlambdaInitial(LAMBDA_INITIAL)
    params.setLinearSolverType(solver)
    params.setRelativeErrorTol(1e-8)
    params.setAbsoluteErrorTol(0.0)
    ref = gtsam.LevenbergMarquardtOptimizer(graph, values0, params)
    ours = DampedLM(graph, values0, LAMBDA_INITIAL, 1e-8, solver)
    prev = graph.error(values0)
    for _ in range(8):
        ref.iterate()
        ours.iterate()
        assert ours.error == pytest.approx(ref.error(), rel=1e-10)
        assert np.abs(ref.values().localCoordinates(ours.values).vector()).max() < 1e-10
        if prev - ref.error() < 1e-7 * prev:   # converged: how far λ is raised to prove it is a rounding-level tie
            break
        assert ours.lam == ref.lambda_()
        prev = ref.error()
    assert ours.error < 0.5 * graph.error(values0)
    if solver == "MULTIFRONTAL_CHOLESKY":   # Cholesky refuses the system at λ = 1e-9: λ raised again, as GTSAM does
        assert ours.trials > 8


def test_levenberg_marquardt_records_every_iteration(cell_graph):
    graph, values0 = cell_graph
    values, history, status, _ = levenberg_marquardt(graph, values0, 5, 1e-8, LAMBDA_INITIAL)
    ours = DampedLM(graph, values0, LAMBDA_INITIAL, 1e-8)
    costs = [graph.error(values0)]
    for _ in range(5):
        ours.iterate()
        costs.append(ours.error)
    assert status == "max_iterations"        # 5 cm off: not converged in 5 iterations, and said so
    assert [h.cost for h in history] == pytest.approx(costs, rel=1e-12)
    assert history[-1].cost == pytest.approx(graph.error(values), rel=1e-12)
    assert all(h.info["solver"] == "MULTIFRONTAL_CHOLESKY" for h in history[1:])


def test_a_python_owned_values_reaches_the_callback_as_the_same_object():
    seen = []

    def error(this, values, H):
        seen.append(values)
        if H is not None:
            H[0] = np.eye(2)
        return values.atVector(1)

    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(2), [1], error))
    values = gtsam.Values()
    values.insert(1, np.ones(2))
    graph.error(values)
    graph.linearize(values)
    assert len(seen) == 2 and all(v is values for v in seen)   # no copy: the cost stays linear in the variables
