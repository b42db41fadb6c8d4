"""Universal Robots per-robot kinematics file (the one ur_calibration writes and ur_description loads).

Layout (``kinematics_parameters_file`` of ur_description)::

    kinematics:
      shoulder:  {x: ..., y: ..., z: ..., roll: ..., pitch: ..., yaw: ...}
      upper_arm: {...}
      forearm:   {...}
      wrist_1:   {...}
      wrist_2:   {...}
      wrist_3:   {...}
      hash: calib_...

Segment i is the ``<origin xyz rpy>`` of UR's joint i (``shoulder_pan_joint`` ... ``wrist_3_joint``), each
turning about its own z axis, in the chain ``base_link_inertia -> shoulder_link -> ... -> wrist_3_link``.
``base_link_inertia`` is the controller's Base frame (ur_description's ``base``; fgcal's UR robot files use
it), and ur_description's ``tool0`` coincides with ``wrist_3_link`` (its flange / tool0 rotations cancel).
So the file is exact for a robot with unit, zero-pitch twists whose tool frame lies on the last axis with z
along it (every DH model, UR's own calibration). A calibrated tool off the last axis cannot be in the file;
:func:`write_ur_pair` moves it into the tool-mounted frames (``T_tool0_cam``, ``T_tool0_target``) and checks the
pair, and the file alone reports it as a TCP offset. The numbers
are split as ur_calibration splits them: joint frame i at the foot of the common normal to axis i+1 (for the
nominal UR10 this gives back ur_description's default file).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fgcal.errors import RobotFileError
from fgcal.io.export.common import (
    UR_JOINT_NAMES,
    ExportError,
    ExportReport,
    proper_robot,
    rigid_joint,
    rpy_from_matrix,
    workspace_sample,
    write_checked,
)
from fgcal.io.urdf import rotation_from_rpy
from fgcal.io.yamlio import dump_yaml, read_yaml
from fgcal.kinematics.dh_fit import normal_frames
from fgcal.kinematics.lie import inv_se3, log_so3, make_transform
from fgcal.kinematics.robot import Robot

SEGMENTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
KEYS = ("x", "y", "z", "roll", "pitch", "yaw")


def ur_segments(robot: Robot) -> tuple[np.ndarray, list[str]]:
    """(6, 4, 4) segment transforms of a 6-axis revolute robot, and the approximations of the file alone."""
    segments, offset, notes = _ur_chain(robot)
    return segments, [*notes, *_offset_note(offset, None)]


def ur_joint_frames(rigid: Robot) -> np.ndarray:
    """(6, 4, 4) UR joint frames at q = 0 in the base frame of a 6-axis robot with unit, zero-pitch twists.

    UR's split: joint frame i at the foot of the common normal to axis i+1 (Craig's frame), axes closer than
    1 deg taken as parallel so near-parallel calibrated axes keep compact numbers (exact either way: a joint
    frame may sit anywhere on its axis); the last frame on axis 6 at the foot of the tool origin.
    """
    if rigid.n_joints != 6 or any(j.type != "revolute" for j in rigid.joints):
        raise ExportError(f"robot {rigid.name!r}: the UR kinematics file needs 6 revolute joints, got "
                          f"{[j.type for j in rigid.joints]}")
    return normal_frames(rigid, parallel_tol_rad=np.radians(1.0))[0][1:]


def _ur_chain(robot: Robot) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(segments (6, 4, 4), T_tool0_tool (4, 4), notes on what the rigid UR chain drops: gains, pitch, ...)."""
    ur_joint_frames(robot)                                   # the 6-revolute check, before any arithmetic
    rigid, notes = proper_robot(robot)
    F = ur_joint_frames(rigid)
    prev = np.vstack([np.eye(4)[None], F[:-1]])
    return inv_se3(prev) @ F, inv_se3(F[5]) @ rigid.T_home, notes


def _offset_note(offset: np.ndarray, moved_into: list[str] | None) -> list[str]:
    """The note on the tool offset from axis 6: dropped (file alone), or moved into the tool-mounted frames."""
    d_mm = np.linalg.norm(offset[:3, 3]) * 1e3
    a_deg = np.degrees(np.linalg.norm(log_so3(offset[:3, :3])))
    if d_mm <= 1e-9 and a_deg <= 1e-9:
        return []
    what = f"offset {d_mm:.4g} mm, tilt {a_deg:.4g} deg from the wrist_3 frame"
    if moved_into:
        return [f"the calibrated tool is off UR's tool0 ({what}; UR's tool0 lies on the last axis): moved into "
                f"{', '.join(moved_into)}, so UR's tool0 -> those frames is exact with this file"]
    xyz = ", ".join(f"{x:.6g}" for x in offset[:3, 3] * 1e3)
    rv = ", ".join(f"{x:.6g}" for x in log_so3(offset[:3, :3]))
    return [f"tool0 is not on the last axis ({what}): the UR file cannot hold it and it is dropped; add it after "
            f"tool0 as a fixed transform / TCP: xyz [{xyz}] mm, rotation vector [{rv}] rad"]


def ur_kinematics_mapping(segments: np.ndarray) -> dict:
    """The ``kinematics:`` mapping of (6, 4, 4) segment transforms, with an fgcal hash of the numbers."""
    kin: dict[str, Any] = {}
    for name, T in zip(SEGMENTS, segments, strict=True):
        vals = [*T[:3, 3], *rpy_from_matrix(T[:3, :3])]
        kin[name] = {k: float(v) for k, v in zip(KEYS, vals, strict=True)}
    digest = hashlib.sha1(repr(sorted((k, tuple(v.values())) for k, v in kin.items())).encode()).hexdigest()
    kin["hash"] = f"fgcal_{digest[:16]}"
    return {"kinematics": kin}


def write_ur_kinematics(robot: Robot, path: str | Path, *, approximate: bool = False,
                        sample: np.ndarray | None = None) -> ExportReport:
    """Write the UR kinematics file of ``robot`` alone (a UR, in the controller's Base frame, tool = tool0).

    Raises :class:`ExportError` when the file cannot reproduce the robot exactly and ``approximate`` is
    False (see :mod:`fgcal.io.export.common`); a tool off the last axis is such a case, which
    :func:`write_ur_pair` makes exact by moving it into a tool-mounted frame.
    """
    segments, offset, notes = _ur_chain(robot)
    Q = workspace_sample(robot) if sample is None else np.asarray(sample, dtype=float)
    return _write_file(robot, path, segments, [*notes, *_offset_note(offset, None)], robot.fk(Q), Q,
                       lambda ur: ur.fk(Q), approximate)


@dataclass(frozen=True)
class ToolMount:
    """A frame carried by the tool for :func:`write_ur_pair`: ``T_tool_X`` written as ``T_tool0_X`` at ``path``.

    Attributes:
        name: fgcal's frame (``cam``, ``target``, ``probe``); T_tool_frame: (4, 4) [m]; path: static transform
        file; parent, child: its ROS frame ids (UR's ``tool0`` and e.g. ``camera_optical_frame``).
    """

    name: str
    T_tool_frame: np.ndarray
    path: Path
    parent: str
    child: str


def write_ur_pair(robot: Robot, path: str | Path, mounts: list[ToolMount], *, approximate: bool = False,
                  sample: np.ndarray | None = None) -> list[ExportReport]:
    """The UR kinematics file and, per tool-mounted frame, ``T_tool0_X`` as a static transform: an exact pair.

    ur_description's tool0 lies on the last axis, so a calibrated tool offset from it cannot be in the UR file;
    it is moved into the tool-mounted frames (``T_tool0_X = T_tool0_tool · T_tool_X``). The check is the
    pair's: ``FK_ur(q) · T_tool0_X`` (both files read back) against ``FK(q) · T_tool_X`` over the sample, for
    every mount; a pair that is not exact (joint gains, pitch, compliance) is refused unless ``approximate``.
    Returns the reports of the UR file and of each transform file.
    """
    from fgcal.io.export.ros_tf import read_static_transform, write_static_transform

    if not mounts:
        return [write_ur_kinematics(robot, path, approximate=approximate, sample=sample)]
    segments, offset, notes = _ur_chain(robot)
    Q = workspace_sample(robot) if sample is None else np.asarray(sample, dtype=float)
    T_tool0 = {m.name: offset @ np.asarray(m.T_tool_frame, float) for m in mounts}
    T_ref = np.concatenate([robot.fk(Q) @ m.T_tool_frame for m in mounts])
    files = [str(Path(m.path).name) for m in mounts]
    notes = [*notes, *_offset_note(offset, [f"T_tool0_{m.name} ({f})" for m, f in zip(mounts, files, strict=True)])]
    report = _write_file(robot, path, segments, notes, T_ref, Q,
                         lambda ur: np.concatenate([ur.fk(Q) @ T_tool0[m.name] for m in mounts]), approximate)
    reports = [report]
    for m in mounts:
        write_static_transform(T_tool0[m.name], m.path, m.parent, m.child,
                               f"T_tool0_{m.name} for {Path(path).name} (T_tool_{m.name} with the calibrated tool "
                               "offset from UR's tool0 folded in)")
        off = float(np.abs(read_static_transform(m.path)[0] - T_tool0[m.name]).max())
        if off > 1e-12:
            raise ExportError(f"{m.path}: the written transform reads back {off:.3g} off (a bug: please report it)")
        reports.append(ExportReport(path=Path(m.path), format="ros-static-transform", exact=report.exact,
                                    residual=report.residual,
                                    notes=(f"pair with {Path(path).name}: base -> tool0 -> {m.child} reproduces the "
                                           f"calibrated base -> {m.name}",)))
    return reports


def _write_file(robot: Robot, path: str | Path, segments: np.ndarray, notes: list[str], T_ref: np.ndarray,
                Q: np.ndarray, fk_of, approximate: bool) -> ExportReport:  # noqa: ANN001 - Robot -> (m, 4, 4)
    text = dump_yaml(ur_kinematics_mapping(segments))

    def render(header: list[str]) -> str:
        lines = [f"fgcal: calibrated kinematics of {robot.name!r} for ur_description (kinematics_parameters_file)",
                 *header]
        return "".join(f"# {line}\n" for line in lines) + text

    return write_checked(path, render, "ur-kinematics", lambda p, Q: fk_of(robot_from_ur_kinematics(p)), T_ref, Q,
                         notes, approximate)


def read_ur_kinematics(path: str | Path) -> np.ndarray:
    """Read a UR kinematics file -> (6, 4, 4) segment transforms; :class:`RobotFileError` naming the key."""
    data = read_yaml(path, RobotFileError)
    if not isinstance(data, dict) or not isinstance(data.get("kinematics"), dict):
        raise RobotFileError(f"{path}: expected a mapping with key 'kinematics' (segments {', '.join(SEGMENTS)})")
    kin = data["kinematics"]
    out = []
    for seg in SEGMENTS:
        if not isinstance(kin.get(seg), dict):
            raise RobotFileError(f"{path}: kinematics.{seg}: missing (a mapping with {', '.join(KEYS)})")
        vals = []
        for k in KEYS:
            where = f"{path}: kinematics.{seg}.{k}"
            if k not in kin[seg]:
                raise RobotFileError(f"{where}: missing (metres for x y z, radians for roll pitch yaw)")
            value = kin[seg][k]
            if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
                raise RobotFileError(f"{where}: expected a finite number, got {value!r}")
            vals.append(float(value))
        out.append(make_transform(rotation_from_rpy(vals[3:]), vals[:3]))
    return np.stack(out)


def robot_from_ur_kinematics(path: str | Path, name: str = "ur", limits: np.ndarray | None = None) -> Robot:
    """A POE robot from a UR kinematics file (base = the controller's Base, tool = tool0).

    Joint names are fgcal's UR names (``shoulder_pan`` ... ``wrist_3``); limits default to ±2π.
    """
    segments = read_ur_kinematics(path)
    lim = np.tile([-2 * np.pi, 2 * np.pi], (6, 1)) if limits is None else np.asarray(limits, dtype=float)
    F = np.eye(4)
    joints = []
    for i, T in enumerate(segments):
        F = F @ T
        joints.append(rigid_joint(UR_JOINT_NAMES[i], "revolute", F, (float(lim[i, 0]), float(lim[i, 1]))))
    return Robot(name=name, joints=tuple(joints), T_home=F, source=f"UR kinematics file {Path(path).name}")
