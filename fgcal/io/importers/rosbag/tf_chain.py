"""The tf tree of a recording (/tf and /tf_static) and the chained pose of one frame in another over time.

Every ``geometry_msgs/TransformStamped`` gives ``T_parent_child`` (header.frame_id = parent, child_frame_id =
child; p_parent = T_parent_child @ p_child). Frame names are compared without a leading ``/`` (ROS 1 tf).
The pose ``T_base_tool`` is chained through the lowest common ancestor of the two frames; it is sampled at the
stamps of the moving (``/tf``) edge of that chain with the most messages, and each other moving edge takes
its message nearest in time, which must be within the largest skew.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fgcal.errors import DatasetError
from fgcal.kinematics.lie import inv_se3


def frame_name(name: str) -> str:
    return str(name).lstrip("/")


def nearest(sorted_ns: np.ndarray, query_ns: np.ndarray) -> np.ndarray:
    """Index into ``sorted_ns`` (ascending, non-empty) of the stamp nearest to each of ``query_ns``."""
    t = np.asarray(sorted_ns, np.int64)
    q = np.asarray(query_ns, np.int64)
    hi = np.clip(np.searchsorted(t, q), 0, len(t) - 1)
    lo = np.maximum(hi - 1, 0)
    return np.where(np.abs(t[lo] - q) <= np.abs(t[hi] - q), lo, hi)


@dataclass
class _Edge:
    parent: str
    static: bool
    stamps_ns: list[int] = field(default_factory=list)
    T: list[np.ndarray] = field(default_factory=list)


@dataclass(frozen=True)
class ChainedPoses:
    """``T_base_tool`` (m, 4, 4) [m] at ``stamps_ns`` (m,), the chain's frames, and what was dropped."""

    stamps_ns: np.ndarray
    T_base_tool: np.ndarray
    chain: tuple[str, ...]
    moving_edges: tuple[str, ...]
    dropped_stamps: int


class TfTree:
    """Transforms by child frame; ``where`` (the bag) names the source in error messages."""

    def __init__(self, where: str) -> None:
        self.where = where
        self.edges: dict[str, _Edge] = {}

    def add(self, parent: str, child: str, stamp_ns: int, T_parent_child: np.ndarray, static: bool) -> None:
        parent, child = frame_name(parent), frame_name(child)
        e = self.edges.get(child)
        if e is None:
            e = self.edges[child] = _Edge(parent, static)
        elif e.parent != parent:
            raise DatasetError(f"{self.where}: tf frame {child!r} has two parents, {e.parent!r} and {parent!r} "
                               "(a tf tree gives each frame one parent)")
        elif e.static != static:
            raise DatasetError(f"{self.where}: tf edge {parent!r} -> {child!r} is published on both /tf and "
                               "/tf_static")
        if static:                      # the latest static transform holds (tf_static is latched)
            e.stamps_ns, e.T = [int(stamp_ns)], [T_parent_child]
        else:
            e.stamps_ns.append(int(stamp_ns))
            e.T.append(T_parent_child)

    @property
    def frames(self) -> list[str]:
        return sorted(set(self.edges) | {e.parent for e in self.edges.values()})

    def _ancestors(self, frame: str) -> list[str]:
        out = [frame]
        while out[-1] in self.edges:
            out.append(self.edges[out[-1]].parent)
            if len(out) > len(self.edges) + 1:
                raise DatasetError(f"{self.where}: tf has a loop through frame {frame!r}")
        return out

    def chain(self, base: str, tool: str) -> tuple[list[str], list[str]]:
        """The frames from ``base`` and from ``tool`` up to their lowest common ancestor (both included)."""
        base, tool = frame_name(base), frame_name(tool)
        known = self.frames
        for what, f in (("base", base), ("tool", tool)):
            if f not in known:
                shown = ", ".join(known[:12]) + (" ..." if len(known) > 12 else "")
                raise DatasetError(f"{self.where}: tf has no frame {f!r} (--{what}-frame); frames in /tf and "
                                   f"/tf_static: {shown or 'none'}")
        up_base, up_tool = self._ancestors(base), self._ancestors(tool)
        common = next((f for f in up_base if f in up_tool), None)
        if common is None:
            raise DatasetError(f"{self.where}: tf frames {base!r} and {tool!r} are not connected (roots "
                               f"{up_base[-1]!r} and {up_tool[-1]!r}); a static transform between the trees is missing")
        return up_base[:up_base.index(common) + 1], up_tool[:up_tool.index(common) + 1]

    def poses(self, base: str, tool: str, max_skew_s: float) -> ChainedPoses:
        """``T_base_tool`` over time (see the module docstring)."""
        up_base, up_tool = self.chain(base, tool)
        children = up_base[:-1] + up_tool[:-1]
        moving = [c for c in children if not self.edges[c].static]
        if not moving:
            raise DatasetError(f"{self.where}: every tf edge between {frame_name(base)!r} and {frame_name(tool)!r} is "
                               "static (/tf_static): the tool does not move in this recording's tf")
        lead = max(moving, key=lambda c: len(self.edges[c].stamps_ns))
        stamps = np.array(sorted(set(self.edges[lead].stamps_ns)), np.int64)
        keep = np.ones(len(stamps), bool)
        value: dict[str, np.ndarray] = {}
        for c in children:
            e = self.edges[c]
            if e.static:
                value[c] = np.broadcast_to(e.T[0], (len(stamps), 4, 4))
                continue
            order = np.argsort(e.stamps_ns, kind="stable")
            t = np.asarray(e.stamps_ns, np.int64)[order]
            T = np.stack(e.T)[order]
            j = nearest(t, stamps)
            keep &= np.abs(t[j] - stamps) <= max_skew_s * 1e9
            value[c] = T[j]
        if not keep.any():
            raise DatasetError(f"{self.where}: the moving tf edges between {frame_name(base)!r} and "
                               f"{frame_name(tool)!r} ({', '.join(moving)}) have no common stamps within "
                               f"--max-skew {max_skew_s:g} s")
        m = len(stamps)
        T_anc_base = np.tile(np.eye(4), (m, 1, 1))
        for c in up_base[:-1]:
            T_anc_base = value[c] @ T_anc_base       # T_parent_child @ T_child_base
        T_anc_tool = np.tile(np.eye(4), (m, 1, 1))
        for c in up_tool[:-1]:
            T_anc_tool = value[c] @ T_anc_tool
        T = inv_se3(T_anc_base[keep]) @ T_anc_tool[keep]
        return ChainedPoses(stamps[keep], T, tuple(up_base + up_tool[::-1][1:]), tuple(moving),
                            int((~keep).sum()))
