"""The hat matrix's diagonal by block elimination (fgcal.solvers.core.redundancy) against the dense formula."""

from __future__ import annotations

from pathlib import Path

import gtsam
import numpy as np
import pytest
import scipy.sparse as sp

import fgcal
from fgcal.kinematics.lie import exp_se3
from fgcal.kinematics.setup import MeasurementType
from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.camera.graph import GraphOptions, solve_graph
from fgcal.solvers.core import noise, redundancy
from tests.scenes import small_scene

POSE = MeasurementType.POSE

#: |Δ redundancy| between the two computations, relative to the group's row count (measured: <= 3e-12)
TOLERANCE = 1e-6


def dense_hat_diagonal(A: np.ndarray, rcond: float = 1e-12) -> np.ndarray:
    """The reference: h = diag(A (AᵀA)⁺ Aᵀ) from a full eigendecomposition (noise.group_statistics before)."""
    N = A.T @ A
    w, V = np.linalg.eigh(N)
    keep = w > w.max() * rcond
    return np.einsum("ij,ij->i", A @ ((V[:, keep] / w[keep]) @ V[:, keep].T), A)


def dense_group_statistics(graph, values, tracker=None, row_groups=None) -> dict[str, noise.GroupStatistics]:
    ordering = gtsam.Ordering()
    for key in values.keys():
        ordering.push_back(key)
    A, b = graph.linearize(values).jacobian(ordering)
    groups = row_groups or {}
    labels = np.array([lab or "" for k in range(graph.size())
                       for lab in (groups[k] if k in groups else noise.label_rows(graph.at(k), tracker))],
                      dtype=object)
    h = dense_hat_diagonal(A)
    return {g: noise.GroupStatistics(int((labels == g).sum()), float(b[labels == g] @ b[labels == g]),
                                     float((labels == g).sum() - h[labels == g].sum()))
            for g in sorted(set(labels) - {""})}


def assert_same(graph, values, tracker=None, row_groups=None) -> dict[str, noise.GroupStatistics]:
    new = noise.group_statistics(graph, values, tracker, row_groups)
    old = dense_group_statistics(graph, values, tracker, row_groups)
    assert set(new) == set(old) and new
    for g in old:
        assert new[g].n == old[g].n
        assert new[g].sum_sq == pytest.approx(old[g].sum_sq, rel=1e-12)
        assert abs(new[g].redundancy - old[g].redundancy) <= TOLERANCE * old[g].n, g
    return new


def _corner_graph(estimate_joints: bool, n: int = 14):
    rng = np.random.default_rng(5)
    scene, Q = small_scene(rng, n=n)
    problem = simulate_corner_problem(scene, Q, np.arange(n) < n - 4, rng, pixel_sigma_px=0.3)
    d = np.r_[np.radians([0.3, -0.2, 0.2]), 0.005, -0.003, 0.004]
    problem.initial = {"T_base_cam": scene.T_base_cam @ exp_se3(d), "T_tool_target": scene.T_tool_target @ exp_se3(-d)}
    res = solve_graph(problem, GraphOptions(compute_covariance=False, estimate_joints=estimate_joints))
    return noise._kept(res)   # noqa: SLF001 - the graph the noise estimate linearises


@pytest.mark.parametrize("estimate_joints", [True, False])
def test_camera_graph_matches_the_dense_hat_matrix(estimate_joints: bool):
    graph, values, tracker, row_groups = _corner_graph(estimate_joints)
    system = redundancy.whitened_system(graph, values)
    local = redundancy.local_variables(system.A, system.columns)
    chars = {chr(gtsam.Symbol(k).chr()) for k in local}
    # per-configuration joint values are eliminated; without them, the markers (no row sees two markers)
    assert ("q" if estimate_joints else "m") in chars
    stats = assert_same(graph, values, tracker, row_groups)
    assert set(stats) == ({"corners", "encoder"} if estimate_joints else {"corners"})


def test_hand_eye_and_tracker_graphs_match_the_dense_hat_matrix(tmp_path: Path):
    from fgcal.io.robot_file import load_robot
    from fgcal.solvers.tracker.tracker import TrackerOptions, solve_tracker
    from tests.test_handeye_only import make_dataset
    from tests.test_tracker import UR10, _synthetic

    root, _ = make_dataset(tmp_path / "he", m=14, seed=1)
    res = fgcal.solve(fgcal.load_dataset(root), "graph", estimate_noise=False)
    assert set(assert_same(*noise._kept(res))) == {"corners", "tool_position", "tool_rotation"}   # noqa: SLF001

    robot = load_robot(UR10)
    _, Q, M, _, Xt = _synthetic(robot, 30, 4, 1e-5, 5e-5)
    init = {"T_tool_probe": Xt @ exp_se3(np.array([0, 0, 0.01, 0, 0, -0.016]))}
    res = solve_tracker(robot, Q, M, POSE, 1e-4, 5e-4, TrackerOptions(model="dh", compute_covariance=False), init)
    assert set(assert_same(*noise._kept(res))) == {"tracker_position", "tracker_rotation"}   # noqa: SLF001


def _block_system(rng: np.random.Generator, n_local: int, d: int, G: int, deficient: bool
                  ) -> redundancy.WhitenedSystem:
    """A random Jacobian with the camera graph's structure: each row touches the G global columns and at most one
    of ``n_local`` local blocks of size d (some rows none); ``deficient``: a local block and a global column that
    the data do not determine (a zero and a duplicated column)."""
    rows = []
    for b in range(n_local):
        for _ in range(rng.integers(d, 3 * d)):
            r = np.zeros(G + n_local * d)
            r[:G] = rng.normal(size=G) * (rng.random(G) < 0.6)
            r[G + b * d: G + (b + 1) * d] = rng.normal(size=d)
            rows.append(r)
    for _ in range(3):
        r = np.zeros(G + n_local * d)
        r[:G] = rng.normal(size=G)
        rows.append(r)
    A = np.array(rows) * np.exp(rng.normal(size=(len(rows), 1)) * 2)   # row weights over a few decades
    if deficient:
        A[:, G + d] = 0.0                       # block 1: one direction without information
        A[:, 1] = A[:, 0]                       # two global columns that cannot be told apart
    columns = {1000 + j: (j, j + 1) for j in range(G)}
    columns.update({b: (G + b * d, G + (b + 1) * d) for b in range(n_local)})
    return redundancy.WhitenedSystem(sp.csr_matrix(A), np.zeros(len(A)), columns)


@pytest.mark.parametrize("deficient", [False, True])
def test_random_block_structured_systems(deficient: bool):
    rng = np.random.default_rng(0)
    for _ in range(20):
        system = _block_system(rng, int(rng.integers(2, 12)), int(rng.integers(1, 7)), int(rng.integers(2, 9)),
                               deficient)
        A = system.A.toarray()
        h = redundancy.hat_diagonal(system)
        U, s, _ = np.linalg.svd(A, full_matrices=False)                   # the accurate reference: no AᵀA
        rank = int(np.sum(s > s[0] * 1e-6))
        # measured over these draws: 9e-9 from the SVD's projector; the dense AᵀA formula is off by 3e-7
        assert np.allclose(h, np.sum(U[:, :rank] ** 2, axis=1), rtol=0, atol=1e-7)
        assert np.allclose(h, dense_hat_diagonal(A), rtol=0, atol=1e-6)
        assert np.all(h > -1e-12) and np.all(h < 1 + 1e-8)             # a projector's diagonal
        assert h.sum() == pytest.approx(rank, abs=1e-7)


def test_chunked_rows_give_the_same_diagonal(monkeypatch: pytest.MonkeyPatch):
    system = _block_system(np.random.default_rng(1), 30, 6, 8, False)
    full = redundancy.hat_diagonal(system)
    monkeypatch.setattr(redundancy, "ROW_CHUNK", 7)
    assert np.allclose(redundancy.hat_diagonal(system), full, atol=1e-12)
