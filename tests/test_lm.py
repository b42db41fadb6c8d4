"""The Python-driven Levenberg–Marquardt (fgcal.solvers.core.lm.DampedLM) against GTSAM's own optimizer, and the
property its speed rests on: a Python-owned Values reaches a CustomFactor callback without a copy."""

import gtsam
import numpy as np
import pytest

from fgcal.factors.robust import REWEIGHTED_TOLERANCE, apply_robust, reweighted_jacobian, robust_phases
from fgcal.kinematics.lie import exp_se3
from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.camera.graph import LAMBDA_INITIAL, GraphOptions, build_graph
from fgcal.solvers.core.lm import DampedLM, levenberg_marquardt
from fgcal.testing import numerical_jacobian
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
    with reweighted_jacobian():    # the first phase of levenberg_marquardt (fast from this far start)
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
    values, history, status, _ = levenberg_marquardt(graph, values0, 3, 1e-8, LAMBDA_INITIAL)
    with reweighted_jacobian():    # not converged in 3: all of them the first phase's
        ours = DampedLM(graph, values0, LAMBDA_INITIAL, 1e-8)
        costs = [graph.error(values0)]
        for _ in range(3):
            ours.iterate()
            costs.append(ours.error)
    assert status == "max_iterations"        # 5 cm off: not converged in 3 iterations, and said so
    assert [h.cost for h in history] == pytest.approx(costs, rel=1e-12)
    assert history[-1].cost == pytest.approx(graph.error(values), rel=1e-12)
    assert all(h.info["solver"] == "MULTIFRONTAL_CHOLESKY" for h in history[1:])
    # both phases: one history, numbered on, the cost never up
    values, history, status, _ = levenberg_marquardt(graph, values0, 50, 1e-8, LAMBDA_INITIAL)
    assert status == "converged" and [h.iteration for h in history] == list(range(len(history)))
    assert all(b.cost <= a.cost for a, b in zip(history, history[1:], strict=False))
    assert history[-1].cost == pytest.approx(graph.error(values), rel=1e-12)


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


def _robust_line_graph(rng, loss):
    """A 2-D point fitted to 40 points, 8 of them outliers, per-point robust factors (whitened, k = 1)."""
    y = rng.normal(size=(40, 2))
    y[:8] += rng.normal(size=(8, 2)) * 30
    graph = gtsam.NonlinearFactorGraph()
    for yi in y:
        def error(this, values, H, yi=yi):
            e, M = apply_robust((values.atVector(1) - yi)[None], loss, 1.0)
            if H is not None:
                H[0] = M[0]
            return e[0]
        graph.add(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(2), [1], error))
    values = gtsam.Values()
    values.insert(1, np.array([40.0, -40.0]))
    return graph, values, y


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_levenberg_marquardt_ends_at_a_stationary_point_of_the_robust_cost(rng, loss):
    """The cost LM reports has zero gradient (central differences) where LM converged; the reweighted Jacobian
    alone (phase 1) stops where it does not (Huber: the outliers weighted 2ρ/a² instead of ρ'/a)."""
    graph, values0, y = _robust_line_graph(rng, loss)

    def gradient(values):
        x = values.atVector(1)
        def f(v):
            vals = gtsam.Values()
            vals.insert(1, v)
            return np.array([graph.error(vals)])
        return numerical_jacobian(f, x)[0]

    values, history, status, _ = levenberg_marquardt(graph, values0, 100, 1e-12, LAMBDA_INITIAL)
    assert status == "converged"
    scale = np.abs(np.clip(y - values.atVector(1), -1, 1)).sum()     # the gradients' sizes, summed over the points
    assert np.linalg.norm(gradient(values)) < 1e-5 * scale
    with reweighted_jacobian():
        old, _, status_old, _ = levenberg_marquardt(graph, values0, 100, 1e-12, LAMBDA_INITIAL)
    assert status_old == "converged"
    assert np.linalg.norm(gradient(old)) > 1e-3 * scale
    assert graph.error(values) < graph.error(old)


@pytest.mark.parametrize("start_norm, used, converged, phases", [
    (0.5, 3, True, [(0, 10, 1e-9, "exact")]),                                       # near: the exact Jacobian only
    (5.0, 3, True, [(0, 10, REWEIGHTED_TOLERANCE, "reweighted"), (1, 7, 1e-9, "exact")]),   # far: both, one budget
    (5.0, 3, False, [(0, 10, REWEIGHTED_TOLERANCE, "reweighted")]),                 # phase 1 did not converge
    (5.0, 10, True, [(0, 10, REWEIGHTED_TOLERANCE, "reweighted")]),                 # no iteration left
])
def test_robust_phases_runs_the_reweighted_phase_from_a_far_start_only(start_norm, used, converged, phases):
    """The one two-phase robust start of LM, fit_frames and dense_lm (fgcal.factors.robust.robust_phases): which
    phases run, with which Jacobian, tolerance and share of the iteration budget."""
    outliers = np.full((8, 2), 5.0)                    # beyond the Huber threshold 3: the two Jacobians differ
    calls = []

    def run(state, budget, tolerance):
        _, J = apply_robust(outliers, "huber", 3.0)
        calls.append((state, budget, tolerance, "reweighted" if np.allclose(J[0], J[0, 0, 0] * np.eye(2)) else "exact"))
        return state + 1, used, converged

    out = robust_phases(lambda: apply_robust(np.full((8, 2), start_norm), "huber", 3.0) and 0, run,
                        lambda o: o[0], lambda o: (o[1], o[2]), 10, 1e-9)
    assert calls == phases
    assert (out.first is None) == (start_norm < 3) and (out.second is None) == (len(phases) == 1 and start_norm > 3)
    assert out.differs == (start_norm > 3)
