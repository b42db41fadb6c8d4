"""Denavit–Hartenberg tables -> POE robots.

Two conventions, each row ``(d [m], theta [rad], a [m], alpha [rad])`` with the joint variable q added to
``theta`` (revolute) or to ``d`` (prismatic):

* ``"dh"`` — standard (distal) DH: link i is ``Rz(theta_i + q_i) · Tz(d_i) · Tx(a_i) · Rx(alpha_i)`` and
  joint i turns about the z axis of frame i-1.
* ``"mdh"`` — modified (proximal, Craig) DH: link i is ``Rx(alpha_i) · Tx(a_i) · Rz(theta_i + q_i) · Tz(d_i)``,
  where (alpha_i, a_i) of row i are Craig's (alpha_{i-1}, a_{i-1}); joint i turns about the z axis of frame i.

Forward kinematics of the table is ``T_base_link0 · L_1(q_1) ··· L_n(q_n) · T_flange_tool``; the POE form
reproduces it exactly (see :func:`dh_fk` and the tests).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fgcal.errors import InputError
from fgcal.kinematics.robot import Joint, Robot, prismatic_twist, revolute_twist
from fgcal.validate import Spelling, parse_member


class DHConvention(Spelling):
    """The two DH conventions of the module docstring (robot files' ``dh:`` / ``mdh:`` keys, the export's table)."""

    DH = "dh"
    MDH = "mdh"


#: the spellings of :class:`DHConvention`
CONVENTIONS = tuple(c.value for c in DHConvention)


def parse_dh_convention(convention: str | DHConvention) -> DHConvention:
    """The :class:`DHConvention` of a spelling (a member is returned as it is); anything else is an
    :class:`InputError` naming :data:`CONVENTIONS`."""
    return parse_member(convention, DHConvention, "DH convention", InputError)


@dataclass(frozen=True)
class DHRow:
    """One DH row; lengths in metres, angles in radians."""

    name: str
    d: float = 0.0
    theta: float = 0.0
    a: float = 0.0
    alpha: float = 0.0
    type: str = "revolute"
    limits: tuple[float, float] = (-np.pi, np.pi)


def _rot_z(t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _rot_x(t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _trans(x: float = 0.0, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[0, 3], T[2, 3] = x, z
    return T


def link_transform(row: DHRow, q: float, convention: str | DHConvention) -> np.ndarray:
    """(4, 4) transform of one DH link at joint value q."""
    convention = parse_dh_convention(convention)
    theta = row.theta + (q if row.type == "revolute" else 0.0)
    d = row.d + (q if row.type == "prismatic" else 0.0)
    if convention is DHConvention.DH:
        return _rot_z(theta) @ _trans(z=d) @ _trans(x=row.a) @ _rot_x(row.alpha)
    return _rot_x(row.alpha) @ _trans(x=row.a) @ _rot_z(theta) @ _trans(z=d)


def dh_fk(rows: Sequence[DHRow], q: Sequence[float], convention: str | DHConvention,
          T_base_link0: np.ndarray | None = None, T_flange_tool: np.ndarray | None = None) -> np.ndarray:
    """Reference forward kinematics of a DH table (link by link): (n,) joint values -> (4, 4)."""
    convention = parse_dh_convention(convention)
    T = np.eye(4) if T_base_link0 is None else np.asarray(T_base_link0, dtype=float).copy()
    for row, qi in zip(rows, q, strict=True):
        T = T @ link_transform(row, float(qi), convention)
    return T if T_flange_tool is None else T @ T_flange_tool


def robot_from_dh(rows: Sequence[DHRow], convention: str | DHConvention, name: str = "robot", source: str = "",
                  T_base_link0: np.ndarray | None = None, T_flange_tool: np.ndarray | None = None) -> Robot:
    """Convert a DH (``"dh"``) or modified DH (``"mdh"``) table to a POE :class:`Robot`.

    Each joint's axis is read off the q = 0 frames: for ``dh`` the z axis of frame i-1, for ``mdh`` the
    z axis of frame i (after its alpha / a part). Unit twists; the home pose is the table's FK at q = 0.
    """
    convention = parse_dh_convention(convention)
    if len(rows) == 0:
        raise InputError("a DH table needs at least one row")
    T = np.eye(4) if T_base_link0 is None else np.asarray(T_base_link0, dtype=float).copy()
    joints = []
    for row in rows:
        if convention is DHConvention.MDH:
            T_axis = T @ _rot_x(row.alpha) @ _trans(x=row.a)
        else:
            T_axis = T
        z, p = T_axis[:3, 2], T_axis[:3, 3]
        twist = revolute_twist(z, p) if row.type == "revolute" else prismatic_twist(z)
        joints.append(Joint(row.name, row.type, twist, row.limits))
        T = T @ link_transform(row, 0.0, convention)
    T_home = T if T_flange_tool is None else T @ T_flange_tool
    return Robot(name=name, joints=tuple(joints), T_home=T_home, source=source)
