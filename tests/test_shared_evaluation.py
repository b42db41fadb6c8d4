"""The joint graph's reprojection factors computed a chunk at a time (factors.reprojection.SharedEvaluation) give
what each factor computed on its own gives: linearisations, errors and the solved parameters."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from fgcal.solvers.camera import graph as graph_module
from fgcal.solvers.camera.graph import GraphOptions, build_graph, solve_graph


def _problem(n: int = 12, seed: int = 3):
    from tests.scenes import small_corner_problem

    return small_corner_problem(n, seed)


def _moved(values: gtsam.Values, seed: int = 5) -> gtsam.Values:
    """``values`` moved a little along every variable (so that robust weights and model terms are not at rest)."""
    zero = values.zeroVectors()
    vv = gtsam.VectorValues()
    rng = np.random.default_rng(seed)
    for k in values.keys():
        vv.insert(k, 1e-3 * rng.standard_normal(zero.at(k).size))
    return values.retract(vv)


class _Recording(graph_module.SharedEvaluation):
    made: list = []

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        _Recording.made.append(self)


@pytest.mark.parametrize("opts", [
    GraphOptions(model="poe", loss="huber", loss_k=1.0, configs_per_factor=2, estimate_intrinsics=True),
    GraphOptions(model="dh+compliance", loss="none", configs_per_factor=3),
])
def test_chunked_linearisation_equals_each_factor_on_its_own(monkeypatch, opts):
    _Recording.made = []
    monkeypatch.setattr(graph_module, "SharedEvaluation", _Recording)
    graph, _, values0, _, _ = build_graph(_problem(), opts)
    values = _moved(values0)
    shared = _Recording.made[0]
    lin = graph.linearize(values)                           # one pass: the chunked path
    assert shared.chunk_computations >= 1 and shared.single_computations == 0
    n_repro = 0
    for i in range(graph.size()):
        f = graph.at(i)
        if not isinstance(f, gtsam.CustomFactor) or f.dim() == 6:   # the gauge factor is 6 rows
            continue
        n_repro += 1
        alone = f.linearize(gtsam.Values(values))           # another Values object: this factor computed alone
        A, b = lin.at(i).jacobian()
        A1, b1 = alone.jacobian()
        np.testing.assert_allclose(A, A1, rtol=1e-10, atol=1e-10 * np.abs(A1).max())
        np.testing.assert_allclose(b, b1, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(f.error(values), f.error(gtsam.Values(values)), rtol=1e-12)
    assert n_repro >= 4 and shared.single_computations >= 2 * n_repro
    chunks_before, singles_before = shared.chunk_computations, shared.single_computations
    total = graph.error(values)
    assert shared.chunk_computations == chunks_before + 1 and shared.single_computations == singles_before
    np.testing.assert_allclose(total, sum(graph.at(i).error(gtsam.Values(values)) for i in range(graph.size())),
                               rtol=1e-12)


def test_a_values_changed_in_place_between_passes_is_recomputed():
    graph, _, values0, L, _ = build_graph(_problem(), GraphOptions(model="poe", loss="none", configs_per_factor=2))
    values = gtsam.Values(values0)
    before = graph.error(values)
    key = L.twist_keys[1]
    values.update(key, values.atVector(key) + np.r_[0, 0, 0, 0.002, 0, 0])
    after = graph.error(values)
    assert after != before
    np.testing.assert_allclose(after, sum(graph.at(i).error(gtsam.Values(values)) for i in range(graph.size())),
                               rtol=1e-12)


def test_chunked_solve_gives_the_per_factor_solution(monkeypatch):
    problem = _problem(n=16)
    opts = GraphOptions(model="dh", loss="huber", configs_per_factor=2, compute_covariance=False)
    chunked = solve_graph(problem, opts)
    monkeypatch.setattr(graph_module, "CHUNK_CORNERS", 1)    # every chunk one factor: each computed on its own
    alone = solve_graph(problem, opts)
    assert chunked.status == alone.status == "converged"
    assert len(chunked.history) == len(alone.history)
    np.testing.assert_allclose(chunked.parameter_values, alone.parameter_values, rtol=1e-9,
                               atol=1e-9 * np.abs(alone.parameter_values).max())
    np.testing.assert_allclose(chunked.history[-1].cost, alone.history[-1].cost, rtol=1e-10)


@pytest.mark.parametrize(("model", "intrinsics", "method"), [("dh", True, "marginals"), ("poe", False, "marginals"),
                                                         ("dh+compliance", True, "schur-pinv")])
def test_covariance_from_one_linearisation_equals_the_two_linearisations(monkeypatch, model, intrinsics, method):
    from fgcal.solvers.camera import graph_covariance

    if method == "schur-pinv":   # Marginals refusing (an ill-conditioned graph): the pseudo-inverse fallback
        def refuse(*a):
            raise RuntimeError("Indeterminant linear system")
        monkeypatch.setattr(graph_covariance.gtsam, "Marginals", refuse)
    problem = _problem(n=14)
    opts = GraphOptions(model=model, loss="huber", configs_per_factor=2, estimate_intrinsics=intrinsics)
    shared = solve_graph(problem, opts)
    monkeypatch.setattr(graph_covariance, "shared_schur", lambda *a: None)   # the graph and the data graph apart
    apart = solve_graph(problem, opts)
    assert shared.metrics["covariance_method"] == apart.metrics["covariance_method"] == method
    np.testing.assert_allclose(shared.parameter_sigmas, apart.parameter_sigmas, rtol=1e-6)
    np.testing.assert_allclose(shared.correlation, apart.correlation, atol=1e-6)
    a, b = shared.identifiability, apart.identifiability
    assert a.rank == b.rank
    np.testing.assert_allclose(a.singular_values, b.singular_values, rtol=1e-6, atol=1e-9 * b.singular_values[0])
