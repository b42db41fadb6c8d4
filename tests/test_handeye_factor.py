"""The tool-pose reprojection factor of hand-eye-only solves: analytic Jacobians vs central differences."""

from __future__ import annotations

import numpy as np
import pytest

from fgcal.factors.projection import intrinsics_vector
from fgcal.factors.tool_pose import tool_pose_residual
from fgcal.kinematics.lie import exp_se3, make_transform
from fgcal.kinematics.setup import SETUPS
from fgcal.testing import assert_jacobian_close, numerical_jacobian
from fgcal.vision.camera import Camera


@pytest.mark.parametrize("setup_name", sorted(SETUPS))
def test_tool_pose_jacobians(setup_name):
    setup = SETUPS[setup_name]
    rng = np.random.default_rng(4)
    cam = Camera(1280, 720, 950.0, 940.0, 640.0, 360.0, np.array([0.05, -0.1, 1e-3, -1e-3, 0.01]))
    intr = intrinsics_vector(cam)
    T_e = make_transform(np.eye(3), [0.4, 0.1, 0.5]) @ exp_se3(rng.normal(0, 0.3, 6))
    T_ct = make_transform(np.eye(3), [0.02, -0.01, 0.7]) @ exp_se3(np.r_[np.pi, 0, 0, 0, 0, 0])
    T_s = exp_se3(rng.normal(0, 0.2, 6))
    # base side such that the target sits in front of the camera
    T_b = T_e @ T_s @ T_ct if setup.camera_on_tool else T_e @ T_s @ np.linalg.inv(T_ct)
    pts = rng.uniform(-0.05, 0.05, (6, 3))
    uv = rng.uniform(200, 600, (6, 2))
    e, J = tool_pose_residual(T_b, T_e, T_s, pts, uv, intr, 0.7, "none", 2.0, True, setup)
    assert np.all(np.abs(e) < 1e3)
    poses = {"base_side": T_b, "tool": T_e, "tool_side": T_s}
    for name, T0 in poses.items():
        def f(d, name=name, T0=T0):
            args = {**poses, name: T0 @ exp_se3(d)}
            return tool_pose_residual(args["base_side"], args["tool"], args["tool_side"], pts, uv, intr, 0.7,
                                      "none", 2.0, False, setup)[0]
        assert_jacobian_close(J[name], numerical_jacobian(f, np.zeros(6)), atol=1e-5, what=name)
    Ji = numerical_jacobian(lambda k: tool_pose_residual(T_b, T_e, T_s, pts, uv, k, 0.7, "none", 2.0, False,
                                                         setup)[0], intr, eps=1e-6)
    assert_jacobian_close(J["intrinsics"], Ji, atol=1e-4, rtol=1e-4, what="intrinsics")
    # the marker-corner scale s: every point moves by s · offset (ChArUco features: both), zero offsets stay
    off = rng.normal(0, 0.01, (6, 3))
    off[0] = 0.0
    _, J = tool_pose_residual(T_b, T_e, T_s, pts, uv, intr, 0.7, "none", 2.0, True, setup, point_offsets=off)
    Js = numerical_jacobian(lambda s: tool_pose_residual(T_b, T_e, T_s, pts + s[0] * off, uv, intr, 0.7, "none", 2.0,
                                                         False, setup)[0], np.zeros(1))
    assert_jacobian_close(J["point_offset"], Js, atol=1e-5, what="point offset")
    assert np.all(J["point_offset"][:2] == 0)
