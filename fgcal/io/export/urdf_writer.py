"""Calibrated kinematics as a URDF: a fresh serial chain, or an edited source URDF.

Fresh chain: links ``base_link``, one link per joint, ``tool0``; joint i turns about z of its joint frame
(:func:`fgcal.io.export.common.joint_frames`), a fixed joint places the tool. UR robots (joints named
``shoulder_pan`` ... ``wrist_3`` in the robot file) get UR's joint and link names (``shoulder_pan_joint``,
``shoulder_link``, ...).

Edited source URDF: every link, mesh, inertial, limit, name and off-chain joint is kept; only the ``<origin>``
of the chain's movable joints (and of the first fixed joint after the last movable one, which places the tool)
change. Each movable joint frame is the source's frame turned by the smallest rotation that carries its axis
onto the calibrated axis and moved onto the calibrated axis, so the ``<axis>`` element stays as written and
links (meshes) move only as much as the calibration says.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from fgcal.errors import FgcalError
from fgcal.io.export.common import (
    UR_JOINT_NAMES,
    ExportError,
    ExportReport,
    joint_frames,
    num,
    proper_robot,
    rpy_from_matrix,
    workspace_sample,
    write_checked,
)
from fgcal.io.urdf import parse_urdf, urdf_chain, urdf_fk
from fgcal.kinematics.lie import adjoint, exp_so3, inv_se3, make_transform
from fgcal.kinematics.robot import Robot

UR_LINKS = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")


def is_ur(robot: Robot) -> bool:
    """True when the robot file uses UR's joint names (short ``shoulder_pan`` or ROS ``shoulder_pan_joint``)."""
    names = tuple(n.removesuffix("_joint") for n in robot.joint_names)
    return names == UR_JOINT_NAMES


def urdf_names(robot: Robot) -> tuple[list[str], list[str]]:
    """(joint names, child link names) of a fresh chain: UR's own for UR robots, else the robot file's."""
    if is_ur(robot):
        return [f"{n}_joint" for n in UR_JOINT_NAMES], list(UR_LINKS)
    return list(robot.joint_names), [f"{n}_link" for n in robot.joint_names]


def _origin(T: np.ndarray) -> str:
    xyz = " ".join(num(x) for x in T[:3, 3])
    rpy = " ".join(num(x) for x in rpy_from_matrix(T[:3, :3]))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def _comment(lines: list[str]) -> str:
    body = "\n     ".join(line.replace("--", "- -") for line in lines)
    return f"<!-- {body} -->\n"


def _fixed(name: str, parent: str, child: str, T: np.ndarray) -> list[str]:
    return [f'  <joint name="{name}" type="fixed">', f"    {_origin(T)}", f'    <parent link="{parent}"/>',
            f'    <child link="{child}"/>', "  </joint>"]


def joint_rate_notes(robot: Robot) -> list[str]:
    """Refuse a fresh chain without joint velocities; one note when efforts are missing (written as 0).

    URDF's ``<limit>`` needs ``velocity`` and ``effort``; ``velocity="0"`` stops MoveIt's time parameterisation,
    so it is never written. ``effort="0"`` is what ROS-Industrial writes for unpublished torques.
    """
    no_velocity = [j.name for j in robot.joints if j.velocity is None]
    if no_velocity:
        raise ExportError(f"robot {robot.name!r}: joints {no_velocity} have no velocity: a URDF <limit> needs the "
                          "rated joint velocity (MoveIt's time parameterisation cannot use velocity=\"0\"); add "
                          "'velocity: <rad/s or m/s>' (and 'effort: <Nm or N>') to those joints of the robot file "
                          "(for a result folder: its robot.yaml), or pass your robot's own URDF (CLI: --source-urdf), "
                          "whose limits are kept")
    no_effort = [j.name for j in robot.joints if j.effort is None]
    if no_effort:
        return [f"joints {no_effort}: effort not in the robot file, written as effort=\"0\" (unknown, as "
                "ROS-Industrial writes it; MoveIt does not read it, a ros2_control effort interface does)"]
    return []


def _movable(j, name: str, parent: str, child: str, T: np.ndarray) -> list[str]:  # noqa: ANN001 - Joint
    lo, hi = j.limits
    effort = num(j.effort) if j.effort is not None else "0"
    return [f'  <joint name="{name}" type="{j.type}">', f"    {_origin(T)}", f'    <parent link="{parent}"/>',
            f'    <child link="{child}"/>', '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{num(lo)}" upper="{num(hi)}" effort="{effort}" velocity="{num(j.velocity)}"/>',
            "  </joint>"]


#: ur_description's fixed frames: ``base_link`` (REP-103, x forward) -> ``base_link_inertia`` and ``base`` (the
#: controller's Base, which fgcal's UR robot files use) are turned by pi about z; ``flange`` -> ``tool0``
UR_BASE_LINK_BASE = np.diag([-1.0, -1.0, 1.0, 1.0])
UR_FLANGE_TOOL0_RPY = (np.pi / 2, 0.0, np.pi / 2)


def fresh_urdf_text(robot: Robot, header: list[str], base_link: str = "base_link", tool_link: str = "tool0") -> str:
    """URDF text of a fresh chain for a robot with unit, zero-pitch twists (see :func:`proper_robot`).

    A UR robot gets ur_description's frames: ``base_link`` -> ``base_link_inertia`` (pi about z, the robot
    file's base) -> UR's joints with the UR kinematics file's joint frames -> ``wrist_3_link`` -> ``flange``
    (placed so that ``tool0`` is the calibrated tool) -> ``tool0``, and a ``base`` link as ur_description has.
    """
    joints, links = urdf_names(robot)
    ur = is_ur(robot)
    root = [base_link, "base_link_inertia", "base"] if ur else [base_link]
    ends = ["flange", tool_link] if ur else [tool_link]
    all_links = [*root, *links, *ends]
    if len(set(all_links)) != len(all_links):
        raise ExportError(f"URDF link names are not unique: {all_links}")
    out = ['<?xml version="1.0"?>', _comment([f"fgcal: calibrated kinematics of {robot.name!r} as a URDF chain "
                                              f"{base_link} -> {tool_link}", *header]).rstrip(),
           f'<robot name="{robot.name}">']
    out += [f'  <link name="{n}"/>' for n in all_links]
    if ur:
        from fgcal.io.export.ur_kinematics import ur_joint_frames
        from fgcal.io.urdf import rotation_from_rpy

        F = ur_joint_frames(robot)
        out += _fixed(f"{base_link}-base_link_inertia", base_link, "base_link_inertia", UR_BASE_LINK_BASE)
        out += _fixed(f"{base_link}-base_fixed_joint", base_link, "base", UR_BASE_LINK_BASE)
        T_flange_tool0 = make_transform(rotation_from_rpy(UR_FLANGE_TOOL0_RPY), np.zeros(3))
        tail = [("wrist_3-flange", links[-1], "flange", inv_se3(F[-1]) @ robot.T_home @ inv_se3(T_flange_tool0)),
                ("flange-tool0", "flange", tool_link, T_flange_tool0)]
        parents = ["base_link_inertia", *links[:-1]]
    else:
        F = joint_frames(robot)
        tail = [(f"{tool_link}_fixed_joint", links[-1], tool_link, inv_se3(F[-1]) @ robot.T_home)]
        parents = [base_link, *links[:-1]]
    prev = np.eye(4)
    for i, (j, name) in enumerate(zip(robot.joints, joints, strict=True)):
        out += _movable(j, name, parents[i], links[i], inv_se3(prev) @ F[i])
        prev = F[i]
    for name, parent, child, T in tail:
        out += _fixed(name, parent, child, T)
    return "\n".join([*out, "</robot>", ""])


def write_urdf(robot: Robot, path: str | Path, *, source: str | Path | None = None, base_link: str = "base_link",
               tool_link: str = "tool0", robot_base_link: str | None = None, approximate: bool = False,
               sample: np.ndarray | None = None) -> ExportReport:
    """Write ``robot`` as a URDF (fresh chain, or ``source`` edited) and check it by reading it back.

    Args:
        robot: the calibrated robot.
        path: URDF file to write.
        source: a URDF to edit (its chain ``base_link`` -> ``tool_link`` must have the robot's joints in order).
        base_link, tool_link: the chain's ends (fresh chain: the names of its first and last links).
        robot_base_link: the source link that is the robot file's base frame, when it is not ``base_link``
            (UR: ``base``, which ``base_link`` holds by a fixed joint); fixed joints only between them.
        approximate: write even when the URDF cannot reproduce the model exactly (the notes say why).
        sample: (m, n) joint values for the residual (default: 500 uniform within the limits).
    """
    Q = workspace_sample(robot) if sample is None else np.asarray(sample, dtype=float)
    rigid, notes = proper_robot(robot)
    if source is None:
        notes += joint_rate_notes(robot)

        def render(header: list[str]) -> str:
            return fresh_urdf_text(rigid, header, base_link, tool_link)
        T_ref = (UR_BASE_LINK_BASE @ robot.fk(Q)) if is_ur(robot) else robot.fk(Q)
    else:
        render, T_bl_rb = _edited_renderer(rigid, source, base_link, tool_link, robot_base_link, notes)
        T_ref = T_bl_rb @ robot.fk(Q)
    return write_checked(path, render, "urdf", lambda p, Q: urdf_fk(p, base_link, tool_link, Q), T_ref, Q, notes,
                         approximate)


def _fixed_transform(model, base_link: str, link: str | None) -> np.ndarray:  # noqa: ANN001 - UrdfModel
    if link is None or link == base_link:
        return np.eye(4)
    chain = urdf_chain(model, base_link, link)
    moving = [j.name for j in chain if j.movable]
    if moving:
        raise ExportError(f"{model.path}: robot_base_link {link!r} hangs below movable joint(s) {moving}; it must "
                          f"be fixed to {base_link!r}")
    T = np.eye(4)
    for j in chain:
        T = T @ j.T_parent_joint
    return T


def _in_frame(robot: Robot, T_bl_rb: np.ndarray) -> Robot:
    """``robot`` with its base frame moved to the URDF's base link (``T_bl_rb``: robot base in base_link)."""
    return robot.with_twists((adjoint(T_bl_rb) @ robot.twists.T).T, T_bl_rb @ robot.T_home)


def _axes_agree(robot: Robot, chain: list) -> bool:
    """Every calibrated joint axis within 60 deg of the URDF's (the check of :func:`_calibrated_frame`)."""
    P, k = np.eye(4), 0
    for uj in chain:
        P = P @ uj.T_parent_joint
        if uj.movable:
            j = robot.joints[k]
            w = j.twist[:3] if j.type == "revolute" else j.twist[3:]
            if (P[:3, :3] @ uj.axis) @ w < 0.5:
                return False
            k += 1
    return True


def _base_link_hint(model, robot: Robot, chain: list, base_link: str) -> str | None:  # noqa: ANN001 - UrdfModel
    """A link fixed to ``base_link`` (e.g. ur_description's ``base``) in which every calibrated axis matches."""
    for link in sorted(model.links - {base_link}):
        try:
            T = _fixed_transform(model, base_link, link)
        except (ExportError, FgcalError):
            continue
        if _axes_agree(_in_frame(robot, T), chain):
            return link
    return None


def _rotation_between(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector u onto unit vector w (they must not be opposite)."""
    c = np.cross(u, w)
    s = np.linalg.norm(c)
    if s < 1e-15:
        return np.eye(3)
    return exp_so3(c / s * np.arctan2(s, float(u @ w)))


def _edited_renderer(robot: Robot, source: str | Path, base_link: str, tool_link: str, robot_base_link: str | None,
                     notes: list[str]):  # noqa: ANN202 - (render, T_base_link_robot_base)
    model = parse_urdf(source)
    chain = urdf_chain(model, base_link, tool_link)
    movable = [j for j in chain if j.movable]
    if len(movable) != robot.n_joints:
        raise ExportError(f"{source}: chain {base_link} -> {tool_link} has {len(movable)} movable joints, the robot "
                          f"{robot.name!r} has {robot.n_joints}")
    for uj, j in zip(movable, robot.joints, strict=True):
        if (uj.type == "prismatic") != (j.type == "prismatic"):
            raise ExportError(f"{source}: joint {uj.name!r} is {uj.type}, robot joint {j.name!r} is {j.type}")
    T_bl_rb = _fixed_transform(model, base_link, robot_base_link)
    try:
        new_origin = _new_origins(_in_frame(robot, T_bl_rb), chain, source, tool_link)
    except ExportError as exc:
        hint = _base_link_hint(model, robot, chain, base_link) if robot_base_link is None else None
        if hint is None:
            raise
        raise ExportError(f"{exc}; the robot file's base looks like link {hint!r} of {Path(source).name}, not "
                          f"{base_link!r}: pass robot_base_link={hint!r} (CLI: --robot-base-link {hint})") from None
    robot = _in_frame(robot, T_bl_rb)
    changed = [uj.name for uj in chain if uj.name in new_origin]
    notes.append(f"edited {Path(source).name}: origins of joints {changed} changed, everything else kept")

    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    root = ET.parse(source, parser=parser).getroot()
    by_name = {el.get("name"): el for el in root.findall("joint")}
    for name, T in new_origin.items():
        el = by_name[name]
        origin = el.find("origin")
        if origin is None:
            origin = ET.SubElement(el, "origin")
        origin.set("xyz", " ".join(num(x) for x in T[:3, 3]))
        origin.set("rpy", " ".join(num(x) for x in rpy_from_matrix(T[:3, :3])))
    body = ET.tostring(root, encoding="unicode")
    text = Path(source).read_text(encoding="utf-8")
    prolog = re.sub(r"<\?xml[^>]*\?>\s*", "", text[: text.find("<robot")])   # the source's leading comments

    def render(header: list[str]) -> str:
        return ('<?xml version="1.0"?>\n'
                + _comment([f"fgcal: {Path(source).name} with the calibrated kinematics of {robot.name!r}", *header])
                + prolog + body + "\n")
    return render, T_bl_rb


def _new_origins(robot: Robot, chain: list, source: str | Path, tool_link: str) -> dict[str, np.ndarray]:
    """Joint name -> new ``<origin>`` (4, 4) for the movable joints and the joint that places the tool."""
    last_movable = max(i for i, uj in enumerate(chain) if uj.movable)
    absorb = next((i for i in range(last_movable + 1, len(chain))), None)
    later = np.eye(4)
    if absorb is not None:
        for uj in chain[absorb + 1:]:
            later = later @ uj.T_parent_joint
    out: dict[str, np.ndarray] = {}
    P_nom, P, k = np.eye(4), np.eye(4), 0
    for i, uj in enumerate(chain):
        F_nom = P_nom @ uj.T_parent_joint
        P_nom = F_nom
        if uj.movable:
            F = _calibrated_frame(F_nom, uj, robot.joints[k], source)
            out[uj.name] = inv_se3(P) @ F
            P, k = F, k + 1
        elif i == absorb:
            out[uj.name] = inv_se3(P) @ robot.T_home @ inv_se3(later)
            P = P @ out[uj.name]
        else:
            P = P @ uj.T_parent_joint
    if absorb is None and np.abs(inv_se3(P) @ robot.T_home - np.eye(4)).max() > 1e-12:
        raise ExportError(f"{source}: tool link {tool_link!r} is the child of movable joint {chain[-1].name!r}, so "
                          "the calibrated tool frame cannot be placed; choose a tool link below a fixed joint "
                          "(e.g. tool0 or flange)")
    return out


def _calibrated_frame(F_nom: np.ndarray, uj, joint, source: str | Path) -> np.ndarray:  # noqa: ANN001
    u = F_nom[:3, :3] @ uj.axis
    w = joint.twist[:3] if joint.type == "revolute" else joint.twist[3:]
    if u @ w < 0.5:
        raise ExportError(f"{source}: joint {uj.name!r}: the calibrated axis of {joint.name!r} is "
                          f"{np.degrees(np.arccos(np.clip(u @ w, -1, 1))):.1f} deg from the URDF's: not the same "
                          "joint (order or sign differs)")
    F = np.eye(4)
    F[:3, :3] = _rotation_between(u, w) @ F_nom[:3, :3]
    if joint.type == "revolute":
        p0 = np.cross(w, joint.twist[3:])
        F[:3, 3] = p0 + w * (w @ (F_nom[:3, 3] - p0))
    else:
        F[:3, 3] = F_nom[:3, 3]
    return F
