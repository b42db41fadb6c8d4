"""GTSAM keys of the joint graph, from one place (like ``gtsam.symbol_shorthand``)."""

from __future__ import annotations

import gtsam


def twist(i: int) -> int:
    """Twist ``[ω, v]`` of joint i (Vector6)."""
    return gtsam.symbol("x", i)


def joints(j: int) -> int:
    """True joint values of configuration j (Vector n)."""
    return gtsam.symbol("q", j)


def marker(marker_id: int) -> int:
    """Pose T_target_marker of a marker (Pose3)."""
    return gtsam.symbol("m", marker_id)


def tool_pose(j: int) -> int:
    """T_base_tool of configuration j when the robot reports poses instead of joints (Pose3)."""
    return gtsam.symbol("e", j)


T_BASE_CAM = gtsam.symbol("b", 0)        # eye-to-hand: camera in the base frame
T_TOOL_TARGET = gtsam.symbol("t", 0)     # eye-to-hand: target on the tool
T_TOOL_CAM = gtsam.symbol("c", 0)        # eye-in-hand: camera on the tool
T_BASE_TARGET = gtsam.symbol("w", 0)     # eye-in-hand: target in the cell
T_TRACKER_BASE = gtsam.symbol("r", 0)    # external tracker: robot base in the tracker frame
T_TOOL_PROBE = gtsam.symbol("p", 0)      # external tracker: probe on the tool
MODEL_PARAMS = gtsam.symbol("d", 0)      # error-model parameter vector δ (fgcal.kinematics.error_model)
INTRINSICS = gtsam.symbol("k", 0)        # [fx, fy, cx, cy, k1, k2, p1, p2, k3] (Vector9)
TARGET_SCALE = gtsam.symbol("s", 0)     # printed marker size / nominal (Vector1)
MARKER_CORNER_SCALE = gtsam.symbol("s", 1)   # ChArUco features: both: marker corners about their centres (Vector1)
#: the marker-corner scale's parameter name in results (joint graph and hand-eye-only graph)
MARKER_CORNER_SCALE_NAME = "marker_corner_scale"

#: the fixed transforms by their names in results (a Setup's base_side / tool_side, the tracker's frames)
TRANSFORMS = {"T_base_cam": T_BASE_CAM, "T_tool_target": T_TOOL_TARGET, "T_tool_cam": T_TOOL_CAM,
              "T_base_target": T_BASE_TARGET, "T_tracker_base": T_TRACKER_BASE, "T_tool_probe": T_TOOL_PROBE}
