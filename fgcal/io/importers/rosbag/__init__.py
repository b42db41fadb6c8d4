"""ROS bag import (``fgcal import rosbag``): ROS 1 bags and ROS 2 bags (sqlite3, mcap) read through ``rosbags``.

Modules: :mod:`.bag` (opening, topics), :mod:`.stops` (when the robot stands still, image pairing),
:mod:`.joints` (JointState names to the robot's joints), :mod:`.tf_chain` (tool poses from /tf + /tf_static),
:mod:`.images` (Image / CompressedImage to files), :mod:`.importer` (:func:`import_rosbag`). docs/real-robot.md.
"""

from __future__ import annotations

from fgcal.io.importers.rosbag.importer import RosbagImport, RosbagImportOptions, import_rosbag
from fgcal.io.importers.rosbag.stops import StillSettings

__all__ = ["RosbagImport", "RosbagImportOptions", "StillSettings", "import_rosbag"]
