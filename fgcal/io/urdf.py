"""URDF serial chains -> POE robots.

A URDF describes a tree of links joined by joints. Each joint carries ``<origin xyz rpy>`` (the pose of the
joint frame in the parent link's frame, metres and radians; URDF's rpy is fixed-axis roll-pitch-yaw, so
``R = Rz(yaw) · Ry(pitch) · Rx(roll)``), an ``<axis xyz>`` in the joint frame (default ``1 0 0``) and, for
revolute / prismatic joints, ``<limit lower upper>``. The child link frame is the joint frame moved by the
joint value: ``T_parent_child(q) = T_origin · exp(axis q)``.

:func:`robot_from_urdf` walks the chain from ``base_link`` to ``tool_link``, folds fixed joints into the
transforms and writes each movable joint's axis at q = 0 in the base-link frame as a unit twist
``[ω, -ω × p]`` (revolute, continuous) or ``[0, d]`` (prismatic); the home pose is the q = 0 transform
``T_base_tool``. :func:`urdf_fk` is the link-by-link reference forward kinematics used by the tests.

Every problem raises :class:`fgcal.errors.RobotFileError` naming the file and the joint or link.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgcal import validate
from fgcal.errors import InputError, RobotFileError
from fgcal.kinematics.lie import exp_so3
from fgcal.kinematics.robot import Joint, Robot, prismatic_twist, revolute_twist

SUPPORTED_TYPES = ("revolute", "continuous", "prismatic", "fixed")
_URDF_TYPES = (*SUPPORTED_TYPES, "floating", "planar")
_CONTINUOUS_LIMITS = (-2 * np.pi, 2 * np.pi)


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint.

    Attributes:
        name: joint name.
        type: one of ``revolute``, ``continuous``, ``prismatic``, ``fixed``, ``floating``, ``planar``.
        parent, child: link names.
        T_parent_joint: (4, 4) pose of the joint frame in the parent link frame (``<origin>``) [m].
        axis: (3,) unit joint axis in the joint frame (``<axis>``).
        limits: (lower, upper) [rad] or [m]; None where the URDF gives none (fixed, floating, planar).
        mimic: True if the joint has a ``<mimic>`` element.
        velocity, effort: ``<limit velocity effort>`` [rad/s or m/s, Nm or N]; None when absent or 0 (unknown).
    """

    name: str
    type: str
    parent: str
    child: str
    T_parent_joint: np.ndarray
    axis: np.ndarray
    limits: tuple[float, float] | None
    mimic: bool = False
    velocity: float | None = None
    effort: float | None = None

    @property
    def movable(self) -> bool:
        return self.type != "fixed"


@dataclass(frozen=True)
class UrdfModel:
    """A parsed URDF: its links and joints (``joint_by_child`` maps a link to the joint above it)."""

    path: str
    name: str
    links: frozenset[str]
    joint_by_child: dict[str, UrdfJoint]


def parse_urdf(path: str | Path) -> UrdfModel:
    """Read and check a URDF file; raises :class:`RobotFileError` naming the file and the element."""
    where = str(path)
    try:
        if "\x00" in where:
            raise RobotFileError(f"{where}: a path cannot contain a NUL byte")
        if Path(path).stat().st_size > validate.MAX_TEXT_BYTES:
            raise RobotFileError(f"{where}: URDF larger than {validate.MAX_TEXT_BYTES} bytes")
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise RobotFileError(f"{where}: URDF file not found") from None
    except ET.ParseError as exc:
        line, col = exc.position
        raise RobotFileError(f"{where} line {line} column {col}: not valid XML ({exc})") from None
    except OSError as exc:
        raise RobotFileError(f"{where}: cannot read URDF ({exc.strerror})") from None
    if root.tag != "robot":
        raise RobotFileError(f"{where}: a URDF's root element must be <robot>, got <{root.tag}>")
    validate.xml_depth(root, where, RobotFileError)     # ElementTree's writer (fgcal export) recurses per level

    links: set[str] = set()
    for i, el in enumerate(root.findall("link")):
        name = el.get("name")
        if not name:
            raise RobotFileError(f"{where}: <link> number {i + 1} has no name attribute")
        if name in links:
            raise RobotFileError(f"{where}: link {name!r} is defined twice")
        links.add(name)

    joint_by_child: dict[str, UrdfJoint] = {}
    names: set[str] = set()
    for i, el in enumerate(root.findall("joint")):
        joint = _parse_joint(el, i, where, links)
        if joint.name in names:
            raise RobotFileError(f"{where}: joint {joint.name!r} is defined twice")
        if joint.child in joint_by_child:
            other = joint_by_child[joint.child].name
            raise RobotFileError(f"{where}: joint {joint.name!r}: link {joint.child!r} already has parent "
                                 f"joint {other!r}; a URDF must be a tree")
        names.add(joint.name)
        joint_by_child[joint.child] = joint
    cycle = validate.tree_cycle({child: j.parent for child, j in joint_by_child.items()})
    if cycle:
        joints = [joint_by_child[link].name for link in cycle]
        raise RobotFileError(f"{where}: joints {', '.join(map(repr, joints))} form a cycle (links "
                             f"{' <- '.join(cycle)} <- {cycle[0]}); a URDF must be a tree")
    return UrdfModel(path=where, name=root.get("name", ""), links=frozenset(links),
                     joint_by_child=joint_by_child)


def _parse_joint(el: ET.Element, index: int, where: str, links: set[str]) -> UrdfJoint:
    name = el.get("name")
    if not name:
        raise RobotFileError(f"{where}: <joint> number {index + 1} has no name attribute")
    w = f"{where}: joint {name!r}"
    jtype = el.get("type")
    if jtype not in _URDF_TYPES:
        raise RobotFileError(f"{w}: type must be one of {list(_URDF_TYPES)}, got {jtype!r}")
    ends = {}
    for tag in ("parent", "child"):
        sub = el.find(tag)
        link = sub.get("link") if sub is not None else None
        if not link:
            raise RobotFileError(f"{w}: missing <{tag} link=\"...\"/>")
        if link not in links:
            raise RobotFileError(f"{w}: {tag} link {link!r} is not defined by any <link>")
        ends[tag] = link

    origin = el.find("origin")
    xyz = _vector3(origin, "xyz", (0.0, 0.0, 0.0), f"{w}: <origin>")
    rpy = _vector3(origin, "rpy", (0.0, 0.0, 0.0), f"{w}: <origin>")
    T = np.eye(4)
    T[:3, :3] = rotation_from_rpy(rpy)
    T[:3, 3] = xyz

    axis = _vector3(el.find("axis"), "xyz", (1.0, 0.0, 0.0), f"{w}: <axis>")
    norm = np.linalg.norm(axis)
    if jtype != "fixed" and norm < 1e-12:
        raise RobotFileError(f"{w}: <axis xyz> must be a non-zero direction, got {axis.tolist()}")
    axis = axis / norm if norm >= 1e-12 else np.array([1.0, 0.0, 0.0])

    limits: tuple[float, float] | None = None
    if jtype == "continuous":
        limits = _CONTINUOUS_LIMITS
    elif jtype in ("revolute", "prismatic"):
        lim = el.find("limit")
        if lim is None:
            raise RobotFileError(f"{w}: a {jtype} joint needs <limit lower=\"...\" upper=\"...\"/>")
        lo = _scalar(lim, "lower", 0.0, f"{w}: <limit>")
        hi = _scalar(lim, "upper", 0.0, f"{w}: <limit>")
        if not lo < hi:
            raise RobotFileError(f"{w}: <limit> needs lower < upper, got lower={lo}, upper={hi}")
        limits = (lo, hi)
    rates = _rates(el.find("limit"), f"{w}: <limit>") if jtype != "fixed" else (None, None)
    return UrdfJoint(name=name, type=jtype, parent=ends["parent"], child=ends["child"], T_parent_joint=T,
                     axis=axis, limits=limits, mimic=el.find("mimic") is not None, velocity=rates[0],
                     effort=rates[1])


def _rates(lim: ET.Element | None, where: str) -> tuple[float | None, float | None]:
    """``velocity`` and ``effort`` of a ``<limit>`` element: None when absent or 0 (ROS-Industrial's "unknown")."""
    out = []
    for attr in ("velocity", "effort"):
        value = _scalar(lim, attr, 0.0, where) if lim is not None else 0.0
        if value < 0:
            raise RobotFileError(f"{where}: {attr}=\"{lim.get(attr)}\" must be >= 0")
        out.append(value if value > 0 else None)
    return out[0], out[1]


def _vector3(el: ET.Element | None, attr: str, default: tuple[float, float, float], where: str) -> np.ndarray:
    text = el.get(attr) if el is not None else None
    if text is None:
        return np.array(default, dtype=float)
    try:
        values = np.array([float(s) for s in text.split()])
    except ValueError:
        raise RobotFileError(f"{where}: {attr}=\"{text}\" is not 3 numbers") from None
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise RobotFileError(f"{where}: {attr}=\"{text}\": expected 3 finite numbers")
    return values


def _scalar(el: ET.Element, attr: str, default: float, where: str) -> float:
    text = el.get(attr)
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError:
        raise RobotFileError(f"{where}: {attr}=\"{text}\" is not a number") from None
    if not np.isfinite(value):
        raise RobotFileError(f"{where}: {attr}=\"{text}\" must be finite")
    return value


def rotation_from_rpy(rpy: np.ndarray) -> np.ndarray:
    """URDF fixed-axis roll, pitch, yaw [rad] -> (3, 3) ``Rz(yaw) · Ry(pitch) · Rx(roll)``."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def urdf_chain(model: UrdfModel, base_link: str, tool_link: str) -> list[UrdfJoint]:
    """The joints from ``base_link`` to ``tool_link`` (base first), checked to be supported."""
    for role, link in (("base_link", base_link), ("tool_link", tool_link)):
        if link not in model.links:
            known = ", ".join(sorted(model.links))
            raise RobotFileError(f"{model.path}: {role} {link!r} is not a link of this URDF (links: {known})")
    chain: list[UrdfJoint] = []
    link = tool_link
    seen = {tool_link}
    while link != base_link:
        joint = model.joint_by_child.get(link)
        if joint is None:
            raise RobotFileError(f"{model.path}: no chain from {base_link!r} to {tool_link!r}: {tool_link!r} "
                                 f"does not descend from {base_link!r} (walking up from it ends at root "
                                 f"{link!r})")
        chain.append(joint)
        link = joint.parent
        if link in seen:
            raise RobotFileError(f"{model.path}: the joints above {tool_link!r} form a cycle through link "
                                 f"{link!r} ({' <- '.join(j.name for j in chain)}); a URDF must be a tree")
        seen.add(link)
    chain.reverse()
    for joint in chain:
        if joint.type not in SUPPORTED_TYPES:
            raise RobotFileError(f"{model.path}: joint {joint.name!r}: type {joint.type!r} is not supported "
                                 f"(supported: {', '.join(SUPPORTED_TYPES)})")
        if joint.mimic and joint.movable:
            raise RobotFileError(f"{model.path}: joint {joint.name!r}: <mimic> joints are not supported in "
                                 "the calibrated chain (each movable joint must have its own reading)")
    return chain


def robot_from_urdf(path: str | Path | UrdfModel, base_link: str, tool_link: str,
                    name: str = "robot") -> Robot:
    """Convert the URDF chain ``base_link`` -> ``tool_link`` to a POE :class:`Robot` (unit twists).

    Args:
        path: URDF file (or an already parsed :class:`UrdfModel`).
        base_link: link whose frame is the robot's base frame.
        tool_link: link whose frame is the tool frame; ``T_home = T_base_tool(q = 0)``.
        name: robot name.
    """
    model = path if isinstance(path, UrdfModel) else parse_urdf(path)
    chain = urdf_chain(model, base_link, tool_link)
    T = np.eye(4)
    joints = []
    for uj in chain:
        T = T @ uj.T_parent_joint  # the joint frame at q = 0 in the base-link frame
        if not uj.movable:
            continue
        w, p = T[:3, :3] @ uj.axis, T[:3, 3]
        if uj.type == "prismatic":
            twist, jtype = prismatic_twist(w), "prismatic"
        else:
            twist, jtype = revolute_twist(w, p), "revolute"
        try:
            joints.append(Joint(uj.name, jtype, twist, uj.limits, uj.velocity, uj.effort))
        except InputError as exc:
            raise RobotFileError(f"{model.path}: joint {uj.name!r}: {exc}") from None
    if not joints:
        raise RobotFileError(f"{model.path}: the chain from {base_link!r} to {tool_link!r} has no movable "
                             "joint")
    source = f"URDF {Path(model.path).name}: chain {base_link} -> {tool_link}"
    return Robot(name=name, joints=tuple(joints), T_home=T, source=source)


def urdf_fk(path_or_parsed: str | Path | UrdfModel, base_link: str, tool_link: str,
            q: np.ndarray) -> np.ndarray:
    """Reference FK, link by link: ``∏ origin_i · exp(axis_i q_i)``; q (n,) -> (4, 4), Q (m, n) -> (m, 4, 4).

    ``n`` is the number of movable joints in the chain, in base-to-tool order; values in [rad] or [m].
    """
    model = path_or_parsed if isinstance(path_or_parsed, UrdfModel) else parse_urdf(path_or_parsed)
    chain = urdf_chain(model, base_link, tool_link)
    movable = [j for j in chain if j.movable]
    q = np.asarray(q, dtype=float)
    Q = q[None] if q.ndim == 1 else q
    if Q.ndim != 2 or Q.shape[1] != len(movable):
        raise InputError(f"{model.path}: chain {base_link} -> {tool_link} has {len(movable)} movable joints, "
                         f"got joint values of shape {q.shape}")
    T = np.broadcast_to(np.eye(4), (len(Q), 4, 4)).copy()
    k = 0
    for uj in chain:
        T = T @ uj.T_parent_joint
        if not uj.movable:
            continue
        motion = np.broadcast_to(np.eye(4), (len(Q), 4, 4)).copy()
        if uj.type == "prismatic":
            motion[:, :3, 3] = Q[:, k, None] * uj.axis
        else:
            motion[:, :3, :3] = exp_so3(Q[:, k, None] * uj.axis)
        T = T @ motion
        k += 1
    return T[0] if q.ndim == 1 else T
