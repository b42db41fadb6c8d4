"""The drift check (fgcal/solvers/drift*.py): link segments, hypotheses, the calibration covariance's Jacobians, and
end-to-end on corner-level cells — no drift is STILL GOOD, each simulated drift is named with its size, a hand-eye
drift is answered by a refit, too few poses is NOT ENOUGH DATA; tracker checks refit the base. The 20-seed study
is studies/study_drift.py (docs/history.md)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fgcal.kinematics.lie import exp_se3
from fgcal.kinematics.links import link_segments, stretched
from fgcal.kinematics.setup import EYE_TO_HAND, MeasurementType
from fgcal.sim.corners import simulate_corner_problem
from fgcal.sim.drift import DriftSizes, drifted
from fgcal.solvers.drift.drift import NOT_ENOUGH_DATA, STILL_GOOD, CheckOptions, check_data
from fgcal.solvers.drift.drift_hypotheses import hypotheses
from fgcal.solvers.drift.drift_models import calibrated_markers, camera_check_data
from fgcal.solvers.pipeline import SolveOptions, solve_problem
from tests.scenes import eye_in_hand_board_scene, small_scene

POSE = MeasurementType.POSE

PX, JS = 0.05, 2e-5          # edge-refined corners [px], an encoder of a few µrad [rad] (docs/history.md)


def test_ur5_link_segments_are_its_dh_lengths(ur5):
    segs = link_segments(ur5)
    lengths = sorted(round(s.length_m, 4) for s in segs)
    assert len(segs) == 4 and lengths[-2:] == [0.3923, 0.425]     # forearm, upper arm (DH a3, a2)
    assert "joint 2 (shoulder_lift) and joint 3 (elbow)" in segs[0].name


def test_stretching_a_segment_lengthens_exactly_that_segment(ur5, rng):
    segs = link_segments(ur5)
    for k in range(len(segs)):
        d = np.zeros(len(segs))
        d[k] = 1e-3
        tw, home = stretched(ur5.twists, ur5.T_home, segs, d)
        after = link_segments(ur5.with_twists(tw, home))
        assert [round(s.length_m - t.length_m, 9) for s, t in zip(after, segs, strict=True)] == \
            [round(x, 9) for x in d]
    # and it is the product of exponentials with Trans(Δu) inserted after the joint
    s = segs[0]
    tw, home = stretched(ur5.twists, ur5.T_home, segs, np.eye(len(segs))[0] * 2e-3)
    Q = rng.uniform(-2, 2, (5, 6))
    T_ins = np.eye(4)
    T_ins[:3, 3] = 2e-3 * s.direction
    from fgcal.kinematics.chain import prefix_products

    P = prefix_products(ur5.twists, Q)
    expect = np.stack([P[i, s.after_joint + 1] @ T_ins @ np.linalg.inv(P[i, s.after_joint + 1]) @ P[i, -1]
                       @ ur5.T_home for i in range(len(Q))])
    assert np.allclose(prefix_products(tw, Q)[:, -1] @ home, expect, atol=1e-12)


def test_thermal_growth_scales_every_translation(ur5, rng):
    h = next(h for h in hypotheses(ur5, EYE_TO_HAND, True) if h.key == "thermal")
    from fgcal.solvers.drift.drift_hypotheses import Chain

    c = h.apply(Chain(ur5.twists, ur5.T_home, np.zeros(6), np.eye(4), np.eye(4)), np.array([1e-3]))
    Q = rng.uniform(-2, 2, (5, 6))
    from fgcal.kinematics.chain import prefix_products

    T0, T1 = ur5.fk(Q), prefix_products(c.twists, Q)[:, -1] @ c.T_home
    assert np.allclose(T1[:, :3, :3], T0[:, :3, :3], atol=1e-12)
    assert np.allclose(T1[:, :3, 3], 1.001 * T0[:, :3, 3], atol=1e-12)


def _calibrate(scene, Q, seed):
    rng = np.random.default_rng(seed)
    prob = simulate_corner_problem(scene, Q, np.ones(len(Q), bool), rng, pixel_sigma_px=PX, joint_sigma_rad=JS)
    return solve_problem(prob, "graph", options=SolveOptions.from_keywords(estimate_noise=False, outliers=None))


@pytest.fixture(scope="module")
def eye_to_hand():
    scene, Q = small_scene(np.random.default_rng(3), 38)
    return scene, _calibrate(scene, Q[:30], 3), Q[30:]


def _check(scene, res, Q, case, seed, sizes=None, options=None):
    rng = np.random.default_rng(seed)
    sc, offset, truth = drifted(scene, case, rng, sizes)
    chk = simulate_corner_problem(sc, Q, np.ones(len(Q), bool), rng, pixel_sigma_px=PX, joint_sigma_rad=JS)
    chk = replace(chk, joints=chk.joints + offset[None])
    return check_data(res, camera_check_data(res, chk, 1.0, JS), options), truth


def test_calibration_covariance_jacobians_match_central_differences(eye_to_hand):
    """The analytic columns ∂r/∂θ that carry the calibration's covariance into the check (the dh model's δ through
    its chart, the hand-eye's right perturbations, the intrinsics, a marker pose) against central differences."""
    scene, res, Q = eye_to_hand
    chk = simulate_corner_problem(scene, Q, np.ones(len(Q), bool), np.random.default_rng(0), pixel_sigma_px=PX,
                                  joint_sigma_rad=JS)
    cols = camera_check_data(res, chk, 1.0, JS).parameter_columns
    from fgcal.kinematics.error_model import ErrorModel

    model = ErrorModel.from_name(res.metrics["model"]["model"], res.robot_nominal)
    names = res.parameter_names
    k_delta = [names.index(n) for n in model.parameter_names(res.robot_nominal)]
    delta = res.parameter_values[k_delta]
    bare = replace(res, parameter_sigmas=np.full(len(names), np.nan))

    def residual(r):
        d = camera_check_data(r, chk, 1.0, JS)
        return d.residual(d.chain)

    def numeric(move, h):
        return (residual(move(h)) - residual(move(-h))) / (2 * h)

    checked = 0
    for j in range(0, len(k_delta), 3):
        e = np.eye(len(k_delta))[j]
        num = numeric(lambda h, e=e: replace(bare, robot=model.apply(res.robot_nominal, delta + h * e)), 1e-6)
        assert np.allclose(cols[names[k_delta[j]]], num, atol=1e-5 * max(1.0, np.abs(num).max())), names[k_delta[j]]
        checked += 1
    for pose in res.transforms:
        for j, c in enumerate(("rx_rad", "ry_rad", "rz_rad", "x_m", "y_m", "z_m")):
            xi = np.eye(6)[j]
            num = numeric(lambda h, p=pose, xi=xi: replace(bare, transforms={**res.transforms,
                                                                               p: res.transforms[p] @ exp_se3(h * xi)}),
                          1e-6)
            assert np.allclose(cols[f"{pose}.{c}"], num, atol=1e-5 * max(1.0, np.abs(num).max())), (pose, c)
            checked += 1
    num = numeric(lambda h: replace(bare, camera=replace(res.camera, fx=res.camera.fx + h)), 1e-3)
    assert np.allclose(cols["fx"], num, atol=1e-6 * max(1.0, np.abs(num).max()))
    m = next(n.split(".")[0] for n in names if n.startswith("marker") and np.abs(cols[n]).max() > 0)
    mid = int(m[6:])
    num = numeric(lambda h: replace(bare, marker_map=replace(res.marker_map, T_target_marker={
        **res.marker_map.T_target_marker, mid: res.marker_map.T_target_marker[mid] @ exp_se3([0, 0, 0, h, 0, 0])})),
        1e-6)
    assert np.allclose(cols[f"{m}.x_m"], num, atol=1e-5 * max(1.0, np.abs(num).max()))
    assert checked > 10


def test_no_drift_is_still_good(eye_to_hand):
    scene, res, Q = eye_to_hand
    out, _ = _check(scene, res, Q, "none", 10)
    assert out.verdict == STILL_GOOD, out.lines()
    assert 0.7 < out.measured_rms["px"] / out.predicted_rms["px"] < 1.3
    assert out.fit("camera").detectable["translation_mm"] < 1.0


@pytest.mark.parametrize("case, key", [("camera", "camera"), ("offset", "offset:2"), ("intrinsics", "intrinsics")])
def test_each_drift_is_named_with_its_size(eye_to_hand, case, key):
    scene, res, Q = eye_to_hand
    out, truth = _check(scene, res, Q, case, 11)
    assert out.verdict == "DRIFTED" and out.best == key and out.explained, out.lines()
    size = out.fit(key).size
    for q, v in truth.items():
        if q in size:
            assert abs(size[q][0] - v) < 3 * size[q][1] + 1e-9, (q, size[q], v)
    if case == "camera":                       # answered by a hand-eye refit that fits the check set
        assert out.refit is not None and "hand_eye_refit" in out.refit.metrics
        again = check_data(out.refit, camera_check_data(out.refit, _check_problem(scene, Q, case, 11), 1.0, JS))
        assert again.verdict == STILL_GOOD, again.lines()
    else:
        assert out.refit is None


def _check_problem(scene, Q, case, seed):
    rng = np.random.default_rng(seed)
    sc, offset, _ = drifted(scene, case, rng)
    chk = simulate_corner_problem(sc, Q, np.ones(len(Q), bool), rng, pixel_sigma_px=PX, joint_sigma_rad=JS)
    return replace(chk, joints=chk.joints + offset[None])


def test_heating_is_named_a_kinematic_change(eye_to_hand):
    scene, res, Q = eye_to_hand
    out, truth = _check(scene, res, Q, "heating", 12, DriftSizes(heating_mm=0.3))
    assert out.verdict == "DRIFTED" and out.fit(out.best).family == "kinematics", out.lines()
    th = out.fit("thermal").size["strain_ppm"]
    assert abs(th[0] - truth["strain_ppm"]) < 3 * th[1]


def test_too_few_poses_is_not_enough_data(eye_to_hand):
    scene, res, Q = eye_to_hand
    out, _ = _check(scene, res, Q[:2], "camera", 13)
    assert out.verdict == NOT_ENOUGH_DATA and "at least 4" in out.reasons[0]
    weak, _ = _check(scene, res, Q[:5], "none", 13, options=CheckOptions(tolerance_mm=1e-4))
    assert weak.verdict == NOT_ENOUGH_DATA and "could not see" in weak.reasons[0]


def test_markers_the_calibration_did_not_estimate_are_left_out(eye_to_hand):
    _, res, _ = eye_to_hand
    known = calibrated_markers(res)
    est = {int(n.split(".")[0][6:]) for n in res.parameter_names if n.startswith("marker")}
    assert set(known) == est | {res.marker_map.reference_marker}


def test_eye_in_hand_camera_bump():
    scene, Q = eye_in_hand_board_scene(np.random.default_rng(4), 26)
    res = _calibrate(scene, Q[:20], 4)
    out, truth = _check(scene, res, Q[20:], "camera", 14)
    assert out.best == "camera" and out.fit("camera").label.startswith("the camera") and "T_tool_cam" in \
        out.fit("camera").label, out.lines()
    t = out.fit("camera").size["translation_mm"]
    assert abs(t[0] - truth["translation_mm"]) < 3 * t[1]


def test_tracker_check_refits_the_base_and_names_a_moved_probe(ur5):
    from fgcal.solvers.drift.drift_models import tracker_check_data
    from fgcal.solvers.tracker.tracker import TrackerOptions, solve_tracker

    rng = np.random.default_rng(5)
    from fgcal.sim.robots import perturb_robot

    actual = perturb_robot(ur5, rng, 2e-3, 5e-4)
    X_b, X_t = exp_se3([0.1, -0.2, 0.3, 1.0, 0.5, -0.2]), exp_se3([0.0, 0.0, 0.1, 0.0, 0.0, 0.09])
    Q = rng.uniform(-1.5, 1.5, (80, 6))
    sig = (5e-5, 1e-4)                                   # [m], [rad]

    def measure(robot, Xb, Xt, Qm):
        from fgcal.sim.robots import noisy_poses

        return noisy_poses(Xb @ robot.fk(Qm) @ Xt, rng, sig[0], sig[1])

    res = solve_tracker(ur5, Q[:60], measure(actual, X_b, X_t, Q[:60]), POSE, sig[0], sig[1],
                        TrackerOptions(model="dh"), init={"T_tool_probe": X_t})
    moved_base = exp_se3([0.0, 0.0, 1.0, 2.0, -1.0, 0.0]) @ X_b       # a new tracker placement
    Qc = Q[60:]
    still = check_data(res, tracker_check_data(res, Qc, measure(actual, moved_base, X_t, Qc), POSE, *sig))
    assert still.verdict == STILL_GOOD, still.lines()
    assert still.fit("offset:1").dof == 0                # absorbed by the refitted base
    probe = X_t @ exp_se3([0.0, 0.0, 0.0, 0.0, 0.0, 5e-4])            # the probe 0.5 mm further out
    out = check_data(res, tracker_check_data(res, Qc, measure(actual, moved_base, probe, Qc), POSE, *sig))
    assert out.best == "probe" and out.refit is not None, out.lines()
    t = out.fit("probe").size["translation_mm"]
    assert abs(t[0] - 0.5) < 3 * t[1]
