"""Matching the joint names of sensor_msgs/JointState to the robot file's joints (by name, never by position).

A robot-file joint ``N`` matches the JointState name ``N``, else ``N_joint`` (ur_description, ROS-Industrial),
else one name ending in ``_N`` / ``/N`` / ``_N_joint`` / ``/N_joint`` (a tf prefix such as ``ur_``); or the
JointState names are given explicitly in the robot's order (``--joint-names``). A robot joint without a match,
an ambiguous match, or a JointState name that matches no robot joint and is not ignored (``--ignore-joints``:
e.g. gripper fingers published on the same topic) is an error naming them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fgcal.errors import DatasetError


def _candidates(robot_name: str, names: Sequence[str]) -> list[str]:
    for rule in (lambda n: n == robot_name, lambda n: n == f"{robot_name}_joint",
                 lambda n: n.endswith((f"_{robot_name}", f"/{robot_name}", f"_{robot_name}_joint",
                                       f"/{robot_name}_joint"))):
        found = [n for n in names if rule(n)]
        if found:
            return found
    return []


def match_joint_names(robot_names: Sequence[str], names: Sequence[str], where: str,
                      explicit: Sequence[str] | None = None, ignore: Sequence[str] = ()) -> np.ndarray:
    """Indices into ``names`` (one JointState message's names) of the robot's joints, in the robot's order."""
    names = [str(n) for n in names]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DatasetError(f"{where}: joint name(s) {dup} appear twice in one JointState message")
    if explicit is not None:
        if len(explicit) != len(robot_names):
            raise DatasetError(f"{where}: --joint-names gives {len(explicit)} names, the robot has "
                               f"{len(robot_names)} joints ({', '.join(robot_names)})")
        chosen = list(explicit)
        missing = [n for n in chosen if n not in names]
        if missing:
            raise DatasetError(f"{where}: joint(s) {missing} of --joint-names are not in the JointState message "
                               f"(it has {', '.join(names)})")
    else:
        chosen, missing = [], []
        for r in robot_names:
            found = _candidates(r, names)
            if len(found) > 1:
                raise DatasetError(f"{where}: robot joint {r!r} matches several JointState names {found}; give the "
                                   "names in the robot's order with --joint-names")
            if not found:
                missing.append(r)
            else:
                chosen.append(found[0])
        if missing:
            raise DatasetError(f"{where}: robot joint(s) {missing} not found in the JointState names "
                               f"({', '.join(names)}); give the names in the robot's order with --joint-names")
    extra = [n for n in names if n not in chosen and n not in ignore]
    if extra:
        raise DatasetError(f"{where}: JointState joint(s) {extra} are not joints of the robot "
                           f"({', '.join(robot_names)}); leave them out with --ignore-joints {','.join(extra)}")
    return np.array([names.index(n) for n in chosen], int)


def mentions_robot(robot_names: Sequence[str], names: Sequence[str], explicit: Sequence[str] | None = None) -> bool:
    """Whether a JointState message names any of the robot's joints (messages of other publishers on the same
    topic, e.g. a gripper's, name none and are skipped)."""
    names = [str(n) for n in names]
    if explicit is not None:
        return any(n in names for n in explicit)
    return any(_candidates(r, names) for r in robot_names)
