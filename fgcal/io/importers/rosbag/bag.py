"""Opening a ROS 1 or ROS 2 bag through ``rosbags`` (pure Python, no ROS install) and choosing its topics.

A ROS 1 bag is a ``.bag`` file; a ROS 2 bag is a folder with ``metadata.yaml`` and its ``.db3`` (sqlite3) or
``.mcap`` storage files (the path of one storage file inside such a folder is taken as the folder). Message
types are read from the definitions the bag carries; ROS 2 bags without them (sqlite3 bags before Iron) use
rosbags' standard ROS 2 types, which hold sensor_msgs, geometry_msgs and tf2_msgs unchanged since Foxy.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from pathlib import Path

from fgcal.errors import DatasetError

log = logging.getLogger(__name__)

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CAMERA_INFO_TYPES = ("sensor_msgs/msg/CameraInfo",)
JOINT_STATE_TYPES = ("sensor_msgs/msg/JointState",)
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
TF_TOPICS = {"/tf": False, "/tf_static": True}      # topic -> static


def stamp_ns(msg: object) -> int:
    """``header.stamp`` of a message [ns] (0 when the publisher left it empty)."""
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def _bag_path(path: Path) -> tuple[Path, str]:
    """The path rosbags opens and the storage kind (``rosbag1``, ``rosbag2-sqlite3``, ``rosbag2-mcap``)."""
    if not path.exists():
        raise DatasetError(f"{path}: bag not found")
    if path.is_file() and path.suffix in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file():
        path = path.parent
    if path.is_file() and path.suffix == ".bag":
        return path, "rosbag1"
    if path.is_dir() and (path / "metadata.yaml").is_file():
        kinds = {p.suffix for p in path.iterdir()}
        return path, "rosbag2-mcap" if ".mcap" in kinds else "rosbag2-sqlite3"
    raise DatasetError(f"{path}: not a ROS bag: expected a ROS 1 .bag file or a ROS 2 bag folder (metadata.yaml "
                       "with .db3 or .mcap files)")


class Bag:
    """An open bag (a context manager): its topics and their messages, deserialized."""

    def __init__(self, path: str | Path) -> None:
        self.path, self.storage = _bag_path(Path(path))
        self._reader = None

    def __enter__(self) -> Bag:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        try:
            self._reader = AnyReader([self.path], default_typestore=get_typestore(Stores.LATEST))
            self._reader.open()
        except Exception as exc:   # rosbags raises its own errors, and OSError / ValueError on broken files
            self._reader = None
            raise DatasetError(f"{self.path}: cannot read the bag ({type(exc).__name__}: {exc})") from None
        return self

    def __exit__(self, *exc: object) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    @property
    def topics(self) -> dict[str, str]:
        """topic -> message type (rosbags' ``pkg/msg/Name`` form, also for ROS 1 bags)."""
        out: dict[str, str] = {}
        for c in self._reader.connections:
            if out.setdefault(c.topic, c.msgtype) != c.msgtype:
                raise DatasetError(f"{self.path}: topic {c.topic} carries two message types, {out[c.topic]} and "
                                   f"{c.msgtype}")
        return out

    def count(self, topic: str) -> int:
        return sum(c.msgcount for c in self._reader.connections if c.topic == topic)

    def choose(self, types: Sequence[str], given: str | None, option: str, what: str,
               prefer: str | None = None) -> str | None:
        """The topic of one of ``types``: ``given`` (checked), else the only one in the bag, else ``prefer`` if
        it is one of several; None when the bag has none (the caller decides whether that is an error)."""
        topics = self.topics
        if given is not None:
            if given not in topics:
                shown = ", ".join(f"{t} ({m})" for t, m in sorted(topics.items())[:12])
                raise DatasetError(f"{self.path}: no topic {given!r} ({option}); the bag has: {shown or 'no topics'}")
            if topics[given] not in types:
                raise DatasetError(f"{self.path}: topic {given} ({option}) is {topics[given]}, expected "
                                   f"{' or '.join(types)}")
            return given
        found = sorted(t for t, m in topics.items() if m in types)
        if len(found) == 1:
            return found[0]
        if not found:
            return None
        if prefer in found:
            return prefer
        raise DatasetError(f"{self.path}: {len(found)} {what} topics ({', '.join(found[:8])}); choose one with "
                           f"{option}")

    def messages(self, topics: Sequence[str]) -> Iterator[tuple[str, int, object]]:
        """(topic, bag time [ns], message) of ``topics`` in bag-time order."""
        conns = [c for c in self._reader.connections if c.topic in set(topics)]
        if not conns:
            return
        try:
            for c, t, raw in self._reader.messages(connections=conns):
                yield c.topic, int(t), self._reader.deserialize(raw, c.msgtype)
        except DatasetError:
            raise
        except Exception as exc:    # a truncated or corrupt message / chunk
            raise DatasetError(f"{self.path}: cannot read messages of {', '.join(topics)} "
                               f"({type(exc).__name__}: {exc})") from None
