"""Repeated graph solves (fgcal.solvers.core.rounds): warm starts across noise rounds / the outlier refit, and the
covariance of the returned solve only, compared with cold solves on the same problem."""

from dataclasses import replace

import numpy as np
import pytest

from fgcal.kinematics.lie import exp_se3
from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.camera import graph as G
from fgcal.solvers.core import rounds
from fgcal.solvers.pipeline import SolveOptions, solve_problem
from fgcal.vision.observations import ImageCorners
from tests.scenes import small_scene


@pytest.fixture(scope="module")
def cell():
    """A 24-configuration corner-level cell with 5 % of its corners 2.5 px off (below the initial gate: the
    outlier refit has work to do) and its staged solve."""
    rng = np.random.default_rng(11)
    scene, Q = small_scene(rng, n=24)
    problem = simulate_corner_problem(scene, Q, np.arange(24) < 18, rng, pixel_sigma_px=0.3)
    obs = list(problem.observations)
    for i in problem.images_of(calibration=True):
        o = obs[i]
        bad = rng.random(o.corners_px.shape[:2]) < 0.05
        obs[i] = ImageCorners(o.marker_ids, o.corners_px + 2.5 * bad[..., None], o.sigma_px)
    problem = replace(problem, observations=obs)
    return problem, solve_problem(problem, "staged")


def _count_lm(monkeypatch) -> list[int]:
    """Record the iterations of every LM run of the graph."""
    counts: list[int] = []
    lm = G.levenberg_marquardt

    def counting(*args, **kwargs):
        out = lm(*args, **kwargs)
        counts.append(len(out[1]) - 1)
        return out

    monkeypatch.setattr(G, "levenberg_marquardt", counting)
    return counts


def test_warm_started_default_solve_matches_the_cold_one_in_fewer_iterations(cell, monkeypatch):
    problem, staged = cell
    # 2x the true 0.3 px: noise rounds (estimated and used, not the CV choice among candidates)
    opts = SolveOptions(graph=G.GraphOptions(model="poe", pixel_sigma_px=0.6, estimate_intrinsics=False),
                        estimate_noise=True)
    counts = _count_lm(monkeypatch)
    warm = solve_problem(problem, "graph", options=opts, staged=staged)
    n_warm = sum(counts)
    counts.clear()
    monkeypatch.setattr(rounds, "warm_start", lambda values0, start=None: None)   # every solve from its init
    cold = solve_problem(problem, "graph", options=opts, staged=staged)
    n_cold = sum(counts)
    assert warm.converged and cold.converged
    assert len(warm.metrics["noise_estimation"]["rounds"]) >= 2       # the rounds did warm-start something
    # 29 vs 47 when written; 31 vs 36 since LM reaches the Huber minimum (fgcal.factors.robust): the cold solves
    # lost their slow tail, and warm and cold now end at the same point (z 1e-4, was 0.03)
    assert n_warm < n_cold, (n_warm, n_cold)
    z = np.abs(warm.parameter_values - cold.parameter_values) / cold.parameter_sigmas
    assert z.max() < 0.01                                              # LM's stopping tolerance, not a new answer
    np.testing.assert_allclose(warm.parameter_sigmas, cold.parameter_sigmas, rtol=1e-2)
    for g, est in warm.metrics["noise_estimation"]["groups"].items():
        assert est["estimated"] == pytest.approx(cold.metrics["noise_estimation"]["groups"][g]["estimated"],
                                                 rel=1e-2)
    assert warm.metrics["outliers"] == cold.metrics["outliers"]
    assert warm.camera_evaluation.vs_truth.position_mean_mm == pytest.approx(
        cold.camera_evaluation.vs_truth.position_mean_mm, rel=1e-2)


def test_deferred_covariance_is_the_immediate_one(cell):
    problem, staged = cell
    problem = replace(problem, initial={**problem.initial, **staged.transforms})
    now = G.solve_graph(problem, G.GraphOptions(model="poe"))
    with rounds.deferred_covariance():
        with rounds.deferred_covariance():     # nested: only the outermost exit lets it run
            later = G.solve_graph(problem, G.GraphOptions(model="poe"))
        rounds.finish_covariance(later)
        assert np.isnan(later.parameter_sigmas).all()
    rounds.finish_covariance(later)
    np.testing.assert_allclose(later.parameter_sigmas, now.parameter_sigmas, rtol=1e-9)
    np.testing.assert_allclose(later.identifiability.singular_values, now.identifiability.singular_values, rtol=1e-9)
    assert later.timings["covariance"] > 0
    rounds.finish_covariance(later)            # once only
    np.testing.assert_allclose(later.parameter_sigmas, now.parameter_sigmas, rtol=1e-9)


def test_a_warm_start_that_does_not_converge_is_solved_again_cold(cell):
    problem, staged = cell
    problem = replace(problem, initial={**problem.initial, **staged.transforms})
    opts = G.GraphOptions(model="poe", max_iterations=2, compute_covariance=False)
    graph, _, values0, L, _ = G.build_graph(problem, opts, {})
    far = values0.retract(values0.zeroVectors())
    far.update(L.base_key, values0.atPose3(L.base_key).compose(
        G.gtsam.Pose3(exp_se3(np.r_[0.3, -0.2, 0.1, 0.2, 0.1, -0.1]))))
    cold = G.levenberg_marquardt(graph, values0, 2, opts.relative_tolerance, G.LAMBDA_INITIAL)
    out = G._minimise(graph, values0, far, opts, None)      # 2 iterations from 0.3 rad / 0.2 m away: not converged
    assert out[2] == cold[2] and "warm start" not in out[3]
    assert [h.cost for h in out[1]] == [h.cost for h in cold[1]]
    assert rounds.warm_start(values0, far) is far
    assert rounds.warm_start(values0, G.gtsam.Values()) is None               # other variables: no warm start
