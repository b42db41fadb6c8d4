"""Every analytic Jacobian of the factors against central differences (and the GTSAM wrappers)."""

import copy

import gtsam
import numpy as np
import pytest

from fgcal.factors import keys as K
from fgcal.factors.gauge import gauge_directions, gauge_factor
from fgcal.factors.projection import camera_from_intrinsics, intrinsics_vector, project
from fgcal.factors.reprojection import ChainState, CornerBatch, chain_points, reprojection_residual
from fgcal.factors.robust import apply_robust, robust_scale, robust_weight
from fgcal.kinematics.lie import exp_se3
from fgcal.kinematics.setup import EYE_IN_HAND, EYE_TO_HAND
from fgcal.testing import assert_jacobian_close, numerical_jacobian
from fgcal.vision.observations import ImageCorners
from fgcal.vision.targets import marker_corners_local
from tests.reprojection_checks import check_reprojection_jacobians

INTR = np.array([900.0, 910.0, 640.0, 360.0, -0.2, 0.1, 0.001, -0.002, 0.05])


def test_projection_matches_camera_and_its_jacobians(rng):
    P = rng.normal(size=(20, 3)) * 0.3 + [0, 0, 1.2]
    cam = camera_from_intrinsics(INTR, 1280, 720)
    np.testing.assert_allclose(intrinsics_vector(cam), INTR)
    uv, D_p, D_k = project(P, INTR, jacobians=True)
    np.testing.assert_allclose(uv, cam.project(P), atol=1e-10)
    for k in range(len(P)):
        assert_jacobian_close(D_p[k], numerical_jacobian(lambda p, k=k: project(p[None], INTR)[0], P[k]),
                              atol=1e-5, what="uv_D_point")
        assert_jacobian_close(D_k[k], numerical_jacobian(lambda i, k=k: project(P[k:k + 1], i)[0], INTR, eps=1e-7),
                              atol=1e-5, rtol=1e-4, what="uv_D_intrinsics")


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_robust_cost_and_exact_derivative(rng, loss):
    r = rng.normal(size=(200, 2)) * 3
    k = 1.5
    e, _ = apply_robust(r, loss, k)
    a = np.linalg.norm(r, axis=1)
    rho = np.where(a <= k, a**2 / 2, k * a - k**2 / 2) if loss == "huber" else k**2 / 2 * np.log1p(a**2 / k**2)
    np.testing.assert_allclose(0.5 * np.sum(e**2, axis=1), rho, rtol=1e-10, atol=1e-14)
    for i in range(0, 200, 23):
        _, J = apply_robust(r[i:i + 1], loss, k, exact=True)
        numeric = numerical_jacobian(lambda x: apply_robust(x[None], loss, k)[0][0], r[i])
        assert_jacobian_close(J[0], numeric, atol=1e-7, what=f"{loss} de/dr")
    s, ds = robust_scale(np.array([0.0, 1e-9, 1e-5]), loss, k)  # the small-residual branch is smooth
    assert np.all(np.abs(s - 1) < 1e-9) and np.all(np.abs(ds) < 1e-5)


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
@pytest.mark.parametrize("d", [2, 3, 6])
def test_robust_jacobian_gives_the_exact_gradient(rng, loss, d):
    """Mᵀ e is the gradient of ρ(‖r‖) (central differences), inliers and outliers; MᵀM is positive definite with the
    IRLS weight across r. The former Jacobian s(a) I fails this (its Mᵀ e = s² r: Huber outliers ~2x too much)."""
    k = 1.5
    u = rng.normal(size=(60, d))
    r = u / np.linalg.norm(u, axis=1, keepdims=True) * rng.uniform(0, 6 * k, 60)[:, None]
    e, M = apply_robust(r, loss, k)
    a = np.linalg.norm(r, axis=1)
    assert np.any(a > 3 * k) and np.any(a < k)
    for i in range(len(r)):
        grad = numerical_jacobian(lambda x: np.array([0.5 * np.sum(apply_robust(x[None], loss, k)[0] ** 2)]), r[i])[0]
        np.testing.assert_allclose(M[i].T @ e[i], grad, rtol=1e-6, atol=1e-8)
        H = M[i].T @ M[i]
        assert np.linalg.eigvalsh(H).min() > 0
        perp = np.linalg.svd(r[i][None])[2][1]                      # a unit vector across r
        np.testing.assert_allclose(perp @ H @ perp, robust_weight(a[i:i + 1], loss, k)[0], rtol=1e-9)
    inl = a < k if loss == "huber" else a < 1e-4 * k
    np.testing.assert_allclose(M[inl], np.broadcast_to(np.eye(d), M[inl].shape), atol=1e-12)


def _chain_fixture(rng, ur5, setup, n_images=3):
    Q = rng.uniform(-1, 1, 6) + rng.normal(0, 0.05, (n_images, 6))   # nearby configurations: one view
    st = ChainState(ur5.twists.copy(), ur5.T_home, Q, exp_se3(rng.normal(size=6) * 0.3),
                    exp_se3(rng.normal(size=6) * 0.1), np.stack([exp_se3(rng.normal(size=6) * 0.05) for _ in range(4)]),
                    INTR.copy())
    local = marker_corners_local(0.04)
    images = [ImageCorners(np.array(ids), np.zeros((len(ids), 4, 2)), np.full((len(ids), 4), 0.5))
              for ids in ([0, 1, 2], [1, 3], [0, 2, 3])[:n_images]]
    batch = CornerBatch.from_images(images, local)
    # move the camera so that every corner is about 1 m in front of it
    pc, _ = chain_points(st, batch, setup, False)
    st.T_cam_side = st.T_cam_side @ exp_se3(np.r_[0, 0, 0, pc.mean(0) - [0, 0, 1.0]])
    pc, _ = chain_points(st, batch, setup, False)
    assert np.all(pc[:, 2] > 0.2)
    uv = project(pc, INTR) + rng.normal(size=(len(pc), 2)) * 4
    batch = CornerBatch(batch.n_images, batch.marker_ids, batch.config_slot, batch.marker_index, batch.corner_local, uv,
                        batch.sigma)
    return st, batch


@pytest.mark.parametrize("setup", [EYE_TO_HAND, EYE_IN_HAND], ids=str)
def test_reprojection_jacobians_against_central_differences(rng, ur5, setup):
    st, batch = _chain_fixture(rng, ur5, setup)
    e, _ = reprojection_residual(st, batch, setup, "none")
    assert e.shape == (2 * len(batch.uv),)
    check_reprojection_jacobians(st, batch, setup)


@pytest.mark.parametrize("setup", [EYE_TO_HAND, EYE_IN_HAND], ids=str)
def test_whole_target_scale_jacobians_against_central_differences(rng, ur5, setup):
    """A rigid board printed at the wrong scale: the scale acts on every feature position about the target origin
    (scale_whole_target), away from 1, with every other block."""
    st, batch = _chain_fixture(rng, ur5, setup)
    st.scale_whole_target, st.target_scale = True, 1.03
    check_reprojection_jacobians(st, batch, setup)
    p_whole, _ = chain_points(st, batch, setup, False)
    st.target_scale = 1.0
    p_one, _ = chain_points(st, batch, setup, False)
    assert np.abs(p_whole - p_one).max() > 1e-3            # the scale moves the features, not only the corners


@pytest.mark.parametrize("setup", [EYE_TO_HAND, EYE_IN_HAND], ids=str)
def test_marker_corner_scale_jacobians_against_central_differences(rng, ur5, setup):
    """ChArUco features: both: the marker-corner scale s moves each corner along its offset from its marker centre
    (zero offset: a saddle corner stays), away from 1, with a whole-target scale and every other block."""
    from dataclasses import replace

    st, batch = _chain_fixture(rng, ur5, setup)
    off = rng.normal(size=(len(batch.uv), 3)) * 0.01
    off[::3] = 0.0                                          # saddle corners: not moved by s
    batch = replace(batch, scale_offset=off)
    st.marker_corner_scale, st.scale_whole_target, st.target_scale = 0.97, True, 1.01
    check_reprojection_jacobians(st, batch, setup)
    p_s, _ = chain_points(st, batch, setup, False)
    st.marker_corner_scale = 1.0
    p_one, _ = chain_points(st, batch, setup, False)
    moved = np.linalg.norm(p_s - p_one, axis=1)
    np.testing.assert_allclose(moved, 0.03 * 1.01 * np.linalg.norm(off, axis=1), rtol=1e-9, atol=1e-15)


def test_robust_reprojection_jacobian_is_the_gradient_exact_one(rng, ur5):
    st, batch = _chain_fixture(rng, ur5, EYE_TO_HAND)
    e0, J0 = reprojection_residual(st, batch, EYE_TO_HAND, "none", jacobians=True)
    e, J = reprojection_residual(st, batch, EYE_TO_HAND, "huber", 1.0, jacobians=True)
    s, _ = robust_scale(np.linalg.norm(e0.reshape(-1, 2), axis=1), "huber", 1.0)
    np.testing.assert_allclose(e, (e0.reshape(-1, 2) * s[:, None]).ravel())
    _, M = apply_robust(e0.reshape(-1, 2), "huber", 1.0)
    np.testing.assert_allclose(J["twists"], (M @ J0["twists"].reshape(len(M), 2, -1)).reshape(J0["twists"].shape))
    assert np.any(s < 1)


def test_corners_behind_the_camera_are_flagged_not_nan(rng, ur5):
    st, batch = _chain_fixture(rng, ur5, EYE_TO_HAND)
    st.T_cam_side = st.T_cam_side @ exp_se3(np.r_[0, 0, 0, 0, 0, 5.0])  # camera moved 5 m forward
    e, J = reprojection_residual(st, batch, EYE_TO_HAND, "none", jacobians=True)
    assert np.all(np.isfinite(e)) and np.all(np.abs(e) == 1e3)
    assert np.all(J["twists"] == 0)


def test_gauge_directions_leave_every_corner_unchanged(rng, ur5):
    """Moving the base frame along a gauge direction changes no measurement (first order)."""
    from fgcal.kinematics.lie import adjoint, inv_se3

    st, batch = _chain_fixture(rng, ur5, EYE_TO_HAND)
    N = gauge_directions(st.twists, ur5.T_home, st.T_cam_side, st.T_target_side)
    assert N.shape == (6 * 6 + 12, 6)
    np.testing.assert_allclose(N.T @ N, np.eye(6), atol=1e-12)
    e0, _ = reprojection_residual(st, batch)
    for k in range(6):
        eta = np.eye(6)[k] * 1e-6
        G = exp_se3(eta)
        s2 = copy.copy(st)
        s2.twists = (adjoint(G)[None] @ st.twists[:, :, None])[..., 0]
        s2.T_cam_side = G @ st.T_cam_side
        s2.T_target_side = inv_se3(ur5.T_home) @ G @ ur5.T_home @ st.T_target_side
        assert np.abs(reprojection_residual(s2, batch)[0] - e0).max() < 1e-9


def test_gtsam_factor_wrapper_jacobians(rng, ur5):
    """The CustomFactor blocks GTSAM receives equal central differences through Values.retract."""
    from fgcal.sim.corners import simulate_corner_problem
    from fgcal.solvers.camera.graph import GraphOptions, build_graph
    from tests.scenes import small_scene

    scene, Q = small_scene(rng, n=6)
    problem = simulate_corner_problem(scene, Q, np.ones(len(Q), bool), rng)
    problem.initial = {"T_base_cam": scene.T_base_cam, "T_tool_target": scene.T_tool_target}
    # exact losses here: with a robust loss the factor hands GTSAM the reweighted Jacobian (tested above)
    # the twist graph (model "poe"); the error-model δ blocks: tests/test_error_model.py
    for setup_opts in (GraphOptions(estimate_intrinsics=True, configs_per_factor=4, loss="none", model="poe"),
                       GraphOptions(loss="none", estimate_marker_map=False, model="poe")):
        graph, _, values, _, _ = build_graph(problem, setup_opts)
        for idx in range(graph.size()):
            f = graph.at(idx)
            if not isinstance(f, gtsam.CustomFactor):
                continue
            lin = f.linearize(values)
            A, b = lin.jacobian()
            keys = list(f.keys())
            dims = [values.atVector(k).size if chr(gtsam.Symbol(k).chr()) in "xqks" else 6 for k in keys]
            total = sum(dims)

            def err(delta, f=f, keys=keys, dims=dims, values=values):
                vv = gtsam.VectorValues()
                off = 0
                for kk, d in zip(keys, dims, strict=True):
                    vv.insert(kk, delta[off: off + d])
                    off += d
                v2 = values.retract(vv)
                return f.whitenedError(v2)

            numeric = numerical_jacobian(err, np.zeros(total), eps=1e-7)
            # JacobianFactor.jacobian() returns (A, b): A the whitened Jacobian, b the negative whitened error
            assert_jacobian_close(A, numeric, atol=2e-4, rtol=1e-4, what=f"factor {idx}")
            np.testing.assert_allclose(b, -f.whitenedError(values), atol=1e-9)


def test_gauge_factor_jacobian_and_null_space(rng):
    """The one gauge factor (graph twists, error-model δ, tracker frames): its linearisation matches central
    differences over Vector and Pose3 keys, and it is zero at its initial values."""
    from tests.test_tracker import _central_check

    values0 = gtsam.Values()
    vec_keys = [K.twist(0), K.twist(1)]
    for k in vec_keys:
        values0.insert(k, rng.normal(size=6))
    pose_keys = [K.T_TRACKER_BASE, K.T_TOOL_PROBE]   # Pose3 keys the central check knows
    for k in pose_keys:
        values0.insert(k, gtsam.Pose3(exp_se3(rng.normal(size=6))))
    N = np.linalg.qr(rng.normal(size=(24, 5)))[0]
    factor = gauge_factor(N, vec_keys, pose_keys, values0, 0.5)
    assert np.abs(factor.whitenedError(values0)).max() < 1e-12
    values = gtsam.Values(values0)
    moved = gtsam.VectorValues()
    for k in vec_keys + pose_keys:
        moved.insert(k, 0.1 * rng.normal(size=6))
    _central_check(factor, values.retract(moved))


@pytest.mark.parametrize("model, intr", [
    ("rational", np.r_[900.0, 905.0, 640.0, 360.0, 2.0, 0.5, 4e-4, -2e-4, 0.01, 2.3, 1.0, 0.1]),
    ("fisheye", np.r_[420.0, 421.0, 640.5, 359.5, 0.05, -0.02, 0.004, -0.001])])
def test_reprojection_jacobians_with_each_lens_model(rng, ur5, model, intr):
    """The graph's factor with a rational / fisheye camera: every block against central differences, the
    intrinsics block (12 / 8 columns) included; the robot-reported-pose factor's intrinsics block too."""
    from fgcal.factors.tool_pose import tool_pose_residual

    st, batch = _chain_fixture(rng, ur5, EYE_TO_HAND)
    st.intrinsics, st.camera_model = intr, model
    pc, _ = chain_points(st, batch, EYE_TO_HAND, False)
    batch = CornerBatch(batch.n_images, batch.marker_ids, batch.config_slot, batch.marker_index, batch.corner_local,
                        project(pc, intr, model=model) + rng.normal(size=(len(pc), 2)), batch.sigma)
    _, J = reprojection_residual(st, batch, EYE_TO_HAND, "none", jacobians=True)
    assert J["intrinsics"].shape == (2 * len(pc), len(intr))
    check_reprojection_jacobians(st, batch, EYE_TO_HAND)
    pts = rng.normal(0, 0.05, (6, 3))
    T_b, T_e, T_t = exp_se3(np.r_[0.1, 0.2, 0.0, 0.0, 0.0, -1.0]), np.eye(4), np.eye(4)
    uv = rng.normal([640, 360], 50, (6, 2))
    _, Jt = tool_pose_residual(T_b, T_e, T_t, pts, uv, intr, 0.5, jacobians=True, camera_model=model)
    num = numerical_jacobian(lambda x: tool_pose_residual(T_b, T_e, T_t, pts, uv, x, 0.5, camera_model=model)[0],
                             intr, eps=1e-7)
    assert_jacobian_close(Jt["intrinsics"], num, atol=1e-5, rtol=1e-4, what=f"{model} tool-pose intrinsics")
