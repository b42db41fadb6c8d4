"""Link lengths of a POE robot and the kinematics with one of them (or all: thermal growth) changed.

A *segment* is a length of the arm between two joint axes, found from the joint lines at q = 0:

* between consecutive axes that are not parallel: their common normal (the DH ``a``), when it is longer than
  :data:`MIN_SEGMENT_M` (a UR's shoulder and wrist axes intersect: no segment there);
* between consecutive parallel axes (a UR's shoulder, elbow and wrist 1): their distance (DH ``a``: upper arm,
  forearm);
* along a group of parallel axes (one axis or several): the distance along them from where the common normal
  with the previous axis meets them to where the one with the next axis leaves (DH ``d``: a UR's wrist offsets).

The first group's along-axis part (the base height) and everything after the last axis (the flange) are not
segments: a solver's base-side and tool-side transforms absorb them.

Changing segment s by Δ inserts ``Trans(Δ u_s)`` after joint ``k_s`` (u_s its direction at q = 0):
``exp(ξ_1 q_1)…exp(ξ_k q_k) Trans(Δu) exp(ξ_{k+1} q_{k+1})…T_st = Π exp(ξ'_j q_j) T'_st`` with
``ξ'_j = Ad(Trans(Δu)) ξ_j`` for j > k and ``T'_st = Trans(Δu) T_st`` — exact for any Δ. A translation along a
group's common axis direction commutes with rotations about every axis of the group, so where in the group it is
inserted does not matter. Thermal growth by ε scales every segment: Δ_s = ε L_s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgcal.kinematics.robot import Robot

#: segments shorter than this are not lengths of the arm (numerically intersecting axes) [m]
MIN_SEGMENT_M = 0.005
#: axes whose directions differ by less than this are parallel [rad] (a calibrated robot's nominally parallel axes
#: are a few mrad apart: their common normal would be metres away)
PARALLEL_RAD = 0.02


@dataclass(frozen=True)
class Segment:
    """One length of the arm.

    Attributes:
        name: what it is, e.g. ``"link between joint 2 (shoulder_lift) and joint 3 (elbow)"``.
        after_joint: 0-based joint after which the length sits (joints after it move when it changes).
        direction: (3,) unit vector of the length in the base frame at q = 0.
        length_m: its length at q = 0 [m].
    """

    name: str
    after_joint: int
    direction: np.ndarray
    length_m: float


def _lines(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions (n, 3) and foot points (n, 3) of the joint axes at q = 0 (revolute joints)."""
    tw = robot.twists
    w, v = tw[:, :3], tw[:, 3:]
    s = np.linalg.norm(w, axis=1)
    return w / s[:, None], np.cross(w, v) / (s ** 2)[:, None]


def _closest(u1: np.ndarray, p1: np.ndarray, u2: np.ndarray, p2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest points on two non-parallel lines."""
    w0 = p1 - p2
    b = u1 @ u2
    d, e = u1 @ w0, u2 @ w0
    den = 1.0 - b * b
    t1, t2 = (b * e - d) / den, (e - b * d) / den
    return p1 + t1 * u1, p2 + t2 * u2


def _joint(robot: Robot, i: int) -> str:
    return f"joint {i + 1} ({robot.joints[i].name})"


def link_segments(robot: Robot) -> list[Segment]:
    """The segments of a robot (module docstring); empty when a joint is prismatic."""
    if any(j.type != "revolute" for j in robot.joints):
        return []
    u, p = _lines(robot)
    n = robot.n_joints
    groups: list[list[int]] = [[0]]
    for i in range(1, n):
        if np.linalg.norm(np.cross(u[groups[-1][-1]], u[i])) < PARALLEL_RAD:
            groups[-1].append(i)
        else:
            groups.append([i])
    out: list[Segment] = []
    feet_in: dict[int, np.ndarray] = {}      # group -> where the normal from the previous group meets it
    feet_out: dict[int, np.ndarray] = {}     # group -> where the normal to the next group leaves it
    for g in range(len(groups) - 1):
        a, b = groups[g][-1], groups[g + 1][0]
        c1, c2 = _closest(u[a], p[a], u[b], p[b])
        feet_out[g], feet_in[g + 1] = c1, c2
        if np.linalg.norm(c2 - c1) > MIN_SEGMENT_M:
            d = c2 - c1
            out.append(Segment(f"link between {_joint(robot, a)} and {_joint(robot, b)}", a, d / np.linalg.norm(d),
                               float(np.linalg.norm(d))))
    for g, members in enumerate(groups):
        for a, b in zip(members[:-1], members[1:], strict=True):      # parallel neighbours
            d = p[b] - p[a]
            d = d - (d @ u[a]) * u[a]
            if np.linalg.norm(d) > MIN_SEGMENT_M:
                out.append(Segment(f"link between {_joint(robot, a)} and {_joint(robot, b)}", a,
                                   d / np.linalg.norm(d), float(np.linalg.norm(d))))
        if g in feet_in and g in feet_out:                             # along the group's axes
            along = float((feet_out[g] - feet_in[g]) @ u[members[0]])
            if abs(along) > MIN_SEGMENT_M:
                span = _joint(robot, members[0]) if len(members) == 1 else \
                    f"joints {members[0] + 1}-{members[-1] + 1} ({robot.joints[members[0]].name}-" \
                    f"{robot.joints[members[-1]].name})"
                out.append(Segment(f"offset along the axis of {span}", members[0], np.sign(along) * u[members[0]],
                                   abs(along)))
    return sorted(out, key=lambda s: s.after_joint)


def stretched(twists: np.ndarray, T_home: np.ndarray, segments: list[Segment], deltas_m: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """(twists, home) of the chain with segment s longer by ``deltas_m[s]`` [m] (exact, module docstring)."""
    tw = np.array(twists, float, copy=True)
    shift = np.zeros((len(tw), 3))                        # translation inserted before joint j, base frame at q = 0
    total = np.zeros(3)
    for s, d in zip(segments, np.asarray(deltas_m, float), strict=True):
        shift[s.after_joint + 1:] += d * s.direction
        total += d * s.direction
    tw[:, 3:] += np.cross(shift, tw[:, :3])               # Ad(Trans(t)) [ω, v] = [ω, v + t × ω]
    home = np.array(T_home, float, copy=True)
    home[:3, 3] += total
    return tw, home


__all__ = ["MIN_SEGMENT_M", "Segment", "link_segments", "stretched"]
