"""Marker-map PnP and marker-map estimation on synthetic corners (Camera.project + seeded noise)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize._numdiff import approx_derivative

from fgcal.errors import InputError
from fgcal.kinematics.lie import exp_se3, exp_so3, inv_se3, log_so3, make_transform
from fgcal.solvers.camera.marker_map import estimate_marker_map
from fgcal.vision.camera import Camera
from fgcal.vision.detect import Detections
from fgcal.vision.mapping import marker_map_error, single_marker_poses
from fgcal.vision.pnp import pnp_marker_map, solve_pnp
from fgcal.vision.targets import MarkerMap

CAM = Camera(1280, 720, 950.0, 948.0, 642.0, 358.0, np.array([-0.12, 0.08, 0.001, -0.0015, -0.01]))
L = 0.06     # marker side [m]
H = 0.045    # half the cube side [m]


def cube_map() -> MarkerMap:
    """Five markers on a cube (top = reference marker 0, four sides), target frame = marker 0."""
    c = np.array([0.0, 0.0, -H])
    Rx = lambda a: exp_so3(np.array([a, 0.0, 0.0]))  # noqa: E731
    Ry = lambda a: exp_so3(np.array([0.0, a, 0.0]))  # noqa: E731
    poses = {0: np.eye(4),
             1: make_transform(Ry(np.pi / 2), c + [H, 0, 0]), 2: make_transform(Ry(-np.pi / 2), c + [-H, 0, 0]),
             3: make_transform(Rx(-np.pi / 2), c + [0, H, 0]), 4: make_transform(Rx(np.pi / 2), c + [0, -H, 0])}
    return MarkerMap("DICT_4X4_50", L, poses, 0)


def look_at(position: np.ndarray, target: np.ndarray, roll: float) -> np.ndarray:
    """T_cam_target of a camera at ``position`` (target frame) looking at ``target``."""
    z = target - position
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    R_target_cam = np.column_stack([x, np.cross(z, x), z]) @ exp_so3(np.array([0, 0, roll]))
    return inv_se3(make_transform(R_target_cam, position))


def synthetic_views(mm: MarkerMap, n: int, rng: np.random.Generator, noise_px: float = 0.0):
    """Views from above and around the cube; each sees the top and one or two sides."""
    centre = np.array([0.0, 0.0, -H])
    T_list, ids_list, corners_list = [], [], []
    while len(T_list) < n:
        az, el = rng.uniform(0, 2 * np.pi), rng.uniform(np.deg2rad(35), np.deg2rad(60))
        pos = centre + rng.uniform(0.45, 0.7) * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                                                         np.sin(el)])
        T = look_at(pos, centre + rng.normal(0, 0.01, 3), rng.uniform(-0.5, 0.5))
        ids = np.array(mm.ids)
        T_cm = T @ np.stack([mm.T_target_marker[i] for i in ids])
        view_dir = -T_cm[:, :3, 3] / np.linalg.norm(T_cm[:, :3, 3], axis=1)[:, None]
        facing = np.einsum("ni,ni->n", T_cm[:, :3, 2], view_dir)
        vis = ids[facing > np.cos(np.deg2rad(72))]
        if len(vis) < 2:
            continue
        p = mm.corners_target(vis.tolist()) @ T[:3, :3].T + T[:3, 3]
        px = CAM.project(p) + rng.normal(0, noise_px, (len(vis), 4, 2))
        T_list.append(T)
        ids_list.append(vis)
        corners_list.append(px)
    return T_list, ids_list, corners_list


# ---------------------------------------------------------------- PnP

def test_pnp_noise_free_and_noisy():
    rng = np.random.default_rng(1)
    mm = cube_map()
    Ts, ids, corners = synthetic_views(mm, 10, rng)
    for T, i, c in zip(Ts, ids, corners, strict=True):
        res = pnp_marker_map(i, c, mm, CAM)
        assert res.ok and res.n_points == 4 * len(i) and res.residuals_px.shape == (4 * len(i), 2)
        assert np.abs(res.T_cam_target[:3, 3] - T[:3, 3]).max() < 1e-6
        assert np.abs(res.T_cam_target[:3, :3] - T[:3, :3]).max() < 1e-6
        assert res.rms_px < 1e-6
    Ts, ids, corners = synthetic_views(mm, 20, rng, noise_px=0.3)
    dpos, dang = [], []
    for T, i, c in zip(Ts, ids, corners, strict=True):
        res = pnp_marker_map(i, c, mm, CAM)
        dpos.append(np.linalg.norm(res.T_cam_target[:3, 3] - T[:3, 3]))
        dang.append(np.linalg.norm(log_so3(T[:3, :3].T @ res.T_cam_target[:3, :3])))
        assert 0.15 < res.rms_px < 0.5
    assert np.median(dpos) < 2e-3 and np.median(dang) < np.deg2rad(0.3)


def test_pnp_unknown_and_missing_markers():
    rng = np.random.default_rng(2)
    mm = cube_map()
    Ts, ids, corners = synthetic_views(mm, 1, rng)
    ids_plus = np.concatenate([ids[0], [33]])
    corners_plus = np.concatenate([corners[0], corners[0][:1] + 50])
    res = pnp_marker_map(ids_plus, corners_plus, mm, CAM)
    assert res.ok and res.n_unknown_markers == 1 and 33 not in res.marker_ids
    assert np.abs(res.T_cam_target - Ts[0]).max() < 1e-6
    # one marker (4 coplanar corners) is enough
    one = pnp_marker_map(ids[0][:1], corners[0][:1], mm, CAM)
    assert one.ok and np.abs(one.T_cam_target[:3, 3] - Ts[0][:3, 3]).max() < 1e-6
    none = pnp_marker_map(np.array([40, 41]), corners[0][:2], mm, CAM)
    assert none.T_cam_target is None and "no marker of the map" in none.reason and none.n_unknown_markers == 2
    few = solve_pnp(np.zeros((3, 3)), np.zeros((3, 2)), CAM)
    assert not few.ok and "at least 4 points" in few.reason
    with pytest.raises(InputError, match="target points but"):
        solve_pnp(np.zeros((4, 3)), np.zeros((5, 2)), CAM)


def test_single_marker_poses_pick_the_right_solution():
    rng = np.random.default_rng(3)
    mm = cube_map()
    Ts, ids, corners = synthetic_views(mm, 5, rng)
    for T, i, c in zip(Ts, ids, corners, strict=True):
        T_cm, err, amb = single_marker_poses(c, L, CAM)
        truth = T @ np.stack([mm.T_target_marker[k] for k in i])
        assert np.abs(T_cm - truth).max() < 1e-6 and np.all(err < 1e-6) and np.all(amb < 1)


# ---------------------------------------------------------------- Jacobians

def test_pixel_jacobian_numerically():
    rng = np.random.default_rng(4)
    p = rng.normal([0, 0, 1.0], [0.3, 0.2, 0.1], (20, 3))
    J = CAM.project_jacobian(p)
    for k in range(len(p)):
        Jn = approx_derivative(lambda q: CAM.project(q), p[k], method="3-point")
        assert np.allclose(J[k], Jn, rtol=1e-6, atol=1e-4)


def test_bundle_adjustment_jacobian_numerically():
    """The marker-map BA factor (fgcal.factors.marker_ba) against central differences."""
    from fgcal.factors.marker_ba import marker_ba_residual
    from fgcal.factors.projection import intrinsics_vector
    from fgcal.kinematics.lie import exp_se3
    from fgcal.testing import assert_jacobian_close, numerical_jacobian
    from fgcal.vision.targets import marker_corners_local

    rng = np.random.default_rng(5)
    mm = cube_map()
    T_ct = exp_se3(np.r_[rng.normal(0, 0.2, 3), 0.0, 0.0, 0.6])
    Tm = np.stack([mm.T_target_marker[i] for i in (1, 2, 3)])
    local = marker_corners_local(L)
    intr = intrinsics_vector(CAM)
    meas = rng.normal(640, 100, (3, 4, 2))
    for loss in ("none",):
        e, J = marker_ba_residual(T_ct, Tm, local, meas, intr, 0.5, loss, jacobians=True)
        num = numerical_jacobian(lambda d: marker_ba_residual(T_ct @ exp_se3(d), Tm, local, meas, intr, 0.5)[0],
                                 np.zeros(6))
        assert_jacobian_close(J["image"], num, atol=1e-4, rtol=1e-5, what="d/d T_cam_target")
        for b in range(3):
            def f(d, b=b):
                T2 = Tm.copy()
                T2[b] = T2[b] @ exp_se3(d)
                return marker_ba_residual(T_ct, T2, local, meas, intr, 0.5)[0]
            assert_jacobian_close(J["markers"][b], numerical_jacobian(f, np.zeros(6)), atol=1e-4, rtol=1e-5,
                                  what=f"d/d marker {b}")


# ---------------------------------------------------------------- mapping

def test_mapping_recovers_cube_noise_free():
    rng = np.random.default_rng(7)
    mm = cube_map()
    Ts, ids, corners = synthetic_views(mm, 20, rng)
    res = estimate_marker_map(Detections.from_lists(ids, corners), CAM, L, "DICT_4X4_50", 0)
    err = marker_map_error(res.marker_map, mm)
    assert err.ids.tolist() == [0, 1, 2, 3, 4]
    assert err.max_position_m < 1e-6 and err.max_angle_rad < 1e-6
    assert np.allclose(res.marker_map.T_target_marker[0], np.eye(4))
    assert res.rms_px < 1e-6 and len(res.T_cam_target) == 20
    for i, T in res.T_cam_target.items():
        assert np.abs(T - Ts[i]).max() < 1e-6


def test_mapping_with_noise_and_perturbed_start():
    rng = np.random.default_rng(8)
    mm = cube_map()
    Ts, ids, corners = synthetic_views(mm, 25, rng, noise_px=0.3)
    # a different target frame for the truth: the error is measured after aligning reference frames
    T_shift = exp_se3(np.array([0.1, -0.2, 0.3, 0.01, 0.02, 0.03]))
    truth_shifted = MarkerMap(mm.dictionary, L, {k: T_shift @ v for k, v in mm.T_target_marker.items()}, 0)
    det = Detections.from_lists(ids, corners)
    res = estimate_marker_map(det, CAM, L, "DICT_4X4_50", reference_marker=0)
    err = marker_map_error(res.marker_map, truth_shifted)
    assert err.max_position_m < 0.6e-3 and err.max_angle_rad < np.deg2rad(0.6)
    assert res.rms_px < res.rms_initial_px and 0.2 < res.rms_px < 0.45
    err_c = marker_map_error(res.marker_map, truth_shifted, align="corners")
    assert err_c.max_position_m < 1.5e-3
    # the sparse LSMR path gives the same answer as the dense one
    res_sparse = estimate_marker_map(det, CAM, L, "DICT_4X4_50", 0, dense_max_params=0)
    for k in mm.ids:
        assert np.abs(res_sparse.marker_map.T_target_marker[k] - res.marker_map.T_target_marker[k]).max() < 1e-6


def test_mapping_bad_input():
    mm = cube_map()
    _, ids, corners = synthetic_views(mm, 3, np.random.default_rng(9))
    with pytest.raises(InputError, match="reference marker 17 is never detected"):
        estimate_marker_map(Detections.from_lists(ids, corners), CAM, L, "DICT_4X4_50", 17)
    with pytest.raises(InputError, match="share no marker"):
        marker_map_error(mm, MarkerMap("DICT_4X4_50", L, {9: np.eye(4)}, 9))


def test_mapping_from_rendered_images():
    """End to end on rendered images (only where fgcal.sim.render exists): render -> detect -> map."""
    render = pytest.importorskip("fgcal.sim.render")
    from fgcal.vision.detect import detect_markers, make_detector

    rng = np.random.default_rng(10)
    mm = cube_map()
    Ts, _, _ = synthetic_views(mm, 12, rng)
    detector = make_detector("DICT_4X4_50")
    ids_list, corners_list, errors = [], [], []
    for k, T in enumerate(Ts):
        image, visible = render.render_marker_map(CAM, mm, T, rng=k)
        ids, corners = detect_markers(image, detector)
        assert set(visible) <= set(ids.tolist())
        errors += [np.linalg.norm(c - visible[int(i)], axis=-1) for i, c in zip(ids, corners, strict=True)
                   if int(i) in visible]
        ids_list.append(ids)
        corners_list.append(corners)
    assert np.sqrt(np.mean(np.concatenate(errors) ** 2)) < 0.5
    res = estimate_marker_map(Detections.from_lists(ids_list, corners_list), CAM, L, "DICT_4X4_50", 0)
    err = marker_map_error(res.marker_map, mm)
    assert err.max_position_m < 1.5e-3 and err.max_angle_rad < np.deg2rad(0.5) and res.rms_px < 0.5
