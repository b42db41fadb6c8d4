"""Where a recorded robot stands still, and which images were taken there (pure numpy; no bag reading).

A state stream (joint_states, or tool poses from tf) is a list of stamps [ns] with values. At each message the
speed of every channel is the change over the last :data:`VELOCITY_WINDOW_S` (so that encoder quantisation at a
high publishing rate does not look like motion); a message is *still* when every channel's speed is below its
threshold. A *stop* is a run of still messages, without a gap longer than half the dwell, that lasts at least
the dwell time. An image is paired with a stop when its stamp lies inside it: the ``frames_per_stop`` images
nearest the stop's middle are kept, each with the state message nearest to it in time (its *skew*).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fgcal.errors import DatasetError

#: the time base of the speed estimate [s]: the change since the message at least this long before
VELOCITY_WINDOW_S = 0.1


@dataclass(frozen=True)
class StillSettings:
    """When the robot counts as standing still, and how images are paired with its stops.

    Attributes:
        velocity_rad_s: speed below which a revolute joint (or the tool's rotation, tf) is still [rad/s].
        velocity_m_s: the same for prismatic joints and the tool's translation (tf) [m/s].
        dwell_s: shortest stop [s]; gaps in the state stream longer than ``dwell_s / 2`` end a stop.
        max_skew_s: largest time between an image and the state message paired with it [s].
        frames_per_stop: images kept per stop (nearest the stop's middle; several share one pose_id).
    """

    velocity_rad_s: float = 0.01
    velocity_m_s: float = 0.002
    dwell_s: float = 0.5
    max_skew_s: float = 0.05
    frames_per_stop: int = 1

    def __post_init__(self) -> None:
        for name in ("velocity_rad_s", "velocity_m_s", "dwell_s", "max_skew_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise DatasetError(f"still settings: {name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.frames_per_stop, int) and self.frames_per_stop >= 1):
            raise DatasetError(f"still settings: frames_per_stop must be an integer >= 1, got {self.frames_per_stop!r}")

    def to_dict(self) -> dict:
        return {"velocity_rad_s": self.velocity_rad_s, "velocity_m_s": self.velocity_m_s, "dwell_s": self.dwell_s,
                "max_skew_s": self.max_skew_s, "frames_per_stop": self.frames_per_stop,
                "velocity_window_s": VELOCITY_WINDOW_S}


@dataclass(frozen=True)
class Stop:
    """A still interval of the state stream: messages ``first .. last`` (indices), stamps [ns]."""

    first: int
    last: int
    start_ns: int
    end_ns: int

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    @property
    def middle_ns(self) -> int:
        return (self.start_ns + self.end_ns) // 2


@dataclass(frozen=True)
class Pairing:
    """One image of a stop: its index in the image stream, the paired state message, the skew [s]."""

    stop: int
    image: int
    state: int
    skew_s: float


def speeds(stamps_ns: np.ndarray, change: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> np.ndarray:
    """(m, c) speed of each channel at each message: ``change(i, j)`` ((k, c) absolute changes from messages j
    to i) over the time since the message at least :data:`VELOCITY_WINDOW_S` before (forward for the first)."""
    t = np.asarray(stamps_ns, np.int64)
    m = len(t)
    idx = np.arange(m)
    window = int(VELOCITY_WINDOW_S * 1e9)
    back = np.searchsorted(t, t - window, side="right") - 1          # latest j with t_j <= t_i - window
    fwd = np.minimum(np.searchsorted(t, t + window, side="left"), m - 1)
    other = np.where(back >= 0, back, fwd)
    other = np.where(other == idx, np.where(idx > 0, idx - 1, np.minimum(idx + 1, m - 1)), other)
    dt = np.abs(t - t[other]) * 1e-9
    d = np.asarray(change(idx, other), float).reshape(m, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = d / dt[:, None]
    v[dt == 0] = np.where(d[dt == 0] == 0, 0.0, np.inf)   # a lone message (m = 1) or duplicate stamps
    return v


def find_stops(stamps_ns: np.ndarray, still: np.ndarray, dwell_s: float, max_gap_s: float | None = None
               ) -> list[Stop]:
    """The runs of ``still`` messages without a gap longer than ``max_gap_s`` (default ``dwell_s / 2``) that
    last at least ``dwell_s``."""
    t = np.asarray(stamps_ns, np.int64)
    still = np.asarray(still, bool)
    gap = np.diff(t) > (dwell_s / 2 if max_gap_s is None else max_gap_s) * 1e9
    stops, k, m = [], 0, len(t)
    while k < m:
        if not still[k]:
            k += 1
            continue
        j = k
        while j + 1 < m and still[j + 1] and not gap[j]:
            j += 1
        if (t[j] - t[k]) >= dwell_s * 1e9:
            stops.append(Stop(k, j, int(t[k]), int(t[j])))
        k = j + 1
    return stops


def longest_still_s(stamps_ns: np.ndarray, still: np.ndarray, max_gap_s: float) -> float:
    """The longest run of still messages [s] without a gap longer than ``max_gap_s`` (for the 'no stops' message)."""
    runs = find_stops(stamps_ns, still, 0.0, max_gap_s)
    return max((s.duration_s for s in runs), default=0.0)


def pair_images(stops: list[Stop], state_ns: np.ndarray, image_ns: np.ndarray, frames_per_stop: int
                ) -> tuple[list[Pairing], np.ndarray]:
    """The images of each stop (the ``frames_per_stop`` nearest its middle, in time order) with their nearest
    state message inside the stop; and a (len(image_ns),) bool mask of the images inside any stop."""
    state_ns = np.asarray(state_ns, np.int64)
    image_ns = np.asarray(image_ns, np.int64)
    inside = np.zeros(len(image_ns), bool)
    out: list[Pairing] = []
    for k, s in enumerate(stops):
        cand = np.flatnonzero((image_ns >= s.start_ns) & (image_ns <= s.end_ns))
        inside[cand] = True
        if not len(cand):
            continue
        keep = cand[np.argsort(np.abs(image_ns[cand] - s.middle_ns), kind="stable")[:frames_per_stop]]
        window = state_ns[s.first:s.last + 1]
        for i in np.sort(keep):
            j = int(np.argmin(np.abs(window - image_ns[i])))
            out.append(Pairing(k, int(i), s.first + j, abs(int(window[j]) - int(image_ns[i])) * 1e-9))
    return out, inside
