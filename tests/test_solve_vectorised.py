"""The vectorised pieces of the joint graph's solve give what their per-corner / per-image forms give: the chain
rule of an error model applied per configuration (reprojection_rows' chain_map), the residual table and the
per-image RMS of the result."""

from __future__ import annotations

import numpy as np

from fgcal.factors.reprojection import ChainState, CornerBatch, reprojection_rows
from fgcal.records.result import Residuals
from fgcal.solvers.camera.graph import _rms_per_image


def test_chain_map_rows_equal_the_chain_rule_applied_per_corner():
    from tests.scenes import small_scene

    rng = np.random.default_rng(4)
    scene, Q = small_scene(rng, n=5)
    robot = scene.robot_actual
    n = robot.n_joints
    B, M = len(Q), 3
    slot = np.repeat(np.arange(B), 8)
    K = len(slot)
    batch = CornerBatch(B, np.arange(M), slot, rng.integers(0, M, K), 0.02 * rng.standard_normal((K, 3)),
                        rng.uniform(200, 400, (K, 2)), np.full(K, 0.5))
    Tm = np.stack([np.eye(4)] * M)
    Tm[:, :3, 3] = 0.05 * rng.standard_normal((M, 3))
    st = ChainState(robot.twists, robot.T_home, Q, scene.T_base_cam, scene.T_tool_target, Tm,
                    np.array([600.0, 600.0, 320.0, 240.0, 0.01, -0.02, 0.0, 0.0, 0.0]))
    P = rng.standard_normal((6 * n, 4))                     # a linear map of the twists
    S = rng.standard_normal((B, n, 4))                      # per configuration: joints -> parameters
    G = rng.standard_normal((B, n, n))                      # per configuration: joints -> joints

    def chain_map(J_twists, J_q):
        return {"delta": J_twists @ P + J_q @ S, "q": J_q @ G}

    e0, R0 = reprojection_rows(st, batch, jacobians=True)
    e1, R1 = reprojection_rows(st, batch, jacobians=True, chain_map=chain_map)
    np.testing.assert_array_equal(e0, e1)
    assert "twists" in R0 and "twists" not in R1
    scale = np.abs(R0["twists"]).max()
    np.testing.assert_allclose(R1["delta"], R0["twists"] @ P + R0["q"] @ S[slot], rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(R1["q"], R0["q"] @ G[slot], rtol=1e-12, atol=1e-12 * scale)
    for name in ("cam_side", "target_side", "markers", "intrinsics", "scale"):
        np.testing.assert_array_equal(R1[name], R0[name])


def _per_image(rng):
    return [("a", np.array([3, 5]), rng.normal(size=(8, 2))),            # 4 corners per marker
            ("bb", np.array([], int), np.zeros((0, 2))),                 # no corners
            ("c", np.array([7, 1, 2]), rng.normal(size=(3, 2))),          # saddle corners: 1 per feature
            ("d", np.array([9]), rng.normal(size=(4, 2)))]


def test_residual_table_from_markers_rows_in_image_marker_corner_order():
    per_image = _per_image(np.random.default_rng(0))
    res = Residuals.from_markers(per_image)
    assert res.image.tolist() == ["a"] * 8 + ["c"] * 3 + ["d"] * 4
    assert res.marker_id.tolist() == [3] * 4 + [5] * 4 + [7, 1, 2] + [9] * 4
    assert res.corner.tolist() == [0, 1, 2, 3] * 2 + [0, 0, 0] + [0, 1, 2, 3]
    r = np.concatenate([r for _, _, r in per_image])
    np.testing.assert_array_equal(res.du, r[:, 0])
    np.testing.assert_array_equal(res.dv, r[:, 1])


def test_rms_per_image_equals_each_image_on_its_own():
    per_image = _per_image(np.random.default_rng(1))
    rms = _rms_per_image(per_image)
    assert list(rms) == ["a", "bb", "c", "d"]
    assert np.isnan(rms["bb"])
    for name, _, r in per_image:
        if len(r):
            assert abs(rms[name] - np.sqrt(np.mean(np.sum(r * r, axis=1)))) < 1e-14 * rms[name]
    assert _rms_per_image([]) == {}


def test_the_solution_does_not_depend_on_the_configurations_per_factor():
    from fgcal.solvers.camera.graph import GraphOptions, solve_graph
    from tests.test_shared_evaluation import _problem

    problem = _problem(n=16)
    res = {cpf: solve_graph(problem, GraphOptions(model="dh", loss="huber", configs_per_factor=cpf,
                                                  compute_covariance=False)) for cpf in (1, 2, 8)}
    ref = res[8]
    for cpf in (1, 2):
        assert res[cpf].status == ref.status == "converged"
        assert len(res[cpf].history) == len(ref.history)
        np.testing.assert_allclose(res[cpf].parameter_values, ref.parameter_values, rtol=1e-9,
                                   atol=1e-9 * np.abs(ref.parameter_values).max())
        np.testing.assert_allclose(res[cpf].history[-1].cost, ref.history[-1].cost, rtol=1e-10)


def test_a_fold_step_cholesky_refuses_is_solved_by_qr_and_a_non_finite_one_raises(monkeypatch):
    import gtsam
    import pytest

    from fgcal.solvers.camera.graph import _fold_step

    class Refusing:       # GTSAM's Cholesky refusing, QR answering (``values``)
        def __init__(self, values: np.ndarray) -> None:
            self.values, self.calls = values, []

        def optimize(self, *args):
            self.calls.append(args)
            if not args:
                raise RuntimeError("\nIndeterminate linear system detected while working near variable t0")
            vv = gtsam.VectorValues()
            vv.insert(0, self.values)
            return vv

        def size(self) -> int:
            return 0

    g = Refusing(np.array([1.0, 2.0]))
    real = gtsam.GaussianFactorGraph()
    real.push_back(gtsam.JacobianFactor(0, np.eye(2), np.array([1.0, 2.0]), gtsam.noiseModel.Unit.Create(2)))
    ordering = gtsam.Ordering.ColamdGaussianFactorGraph
    monkeypatch.setattr(gtsam.Ordering, "ColamdGaussianFactorGraph", lambda graph: ordering(real))
    np.testing.assert_array_equal(_fold_step(g).at(0), [1.0, 2.0])
    assert len(g.calls) == 2 and g.calls[1][1] is gtsam.EliminateQR
    with pytest.raises(RuntimeError, match="Indeterminate"):
        _fold_step(Refusing(np.array([np.nan, 0.0])))
    np.testing.assert_allclose(_fold_step(real).at(0), [1.0, 2.0])     # Cholesky when it answers
