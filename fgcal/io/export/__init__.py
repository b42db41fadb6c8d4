"""Exports of a calibration to the files robot software loads, each with a reader for the round trip.

* :mod:`.urdf_writer` — URDF serial chain (fresh, or an edited source URDF that keeps links, meshes, limits);
* :mod:`.dh_table` — DH / modified DH table as an fgcal robot file (fitted, with its residual);
* :mod:`.ur_kinematics` — the ``kinematics:`` file of ur_description / ur_calibration, and the tool-mounted
  frames relative to UR's tool0 with it (an exact pair);
* :mod:`.ros_tf` — a hand-eye transform as a ROS static transform (xyz + quaternion xyzw, frame ids) and a
  ROS 2 launch file of static_transform_publisher nodes;
* :mod:`.controller_frames` — tool / base frames as KUKA KRL ``FRAME`` (X Y Z A B C) and ABB RAPID
  ``tooldata`` / ``wobjdata``;
* :mod:`.json_result` — the whole result as JSON.

Every writer returns an :class:`ExportReport` with the forward-kinematics residual of the file *as read back*
against the calibrated robot over a workspace sample. A model a format cannot express (a joint gain ‖ω‖ ≠ 1,
a screw pitch ω·v ≠ 0, a gravity compliance, DH offsets beyond twice the arm's reach) raises
:class:`ExportError` unless ``approximate=True``, and then the approximation is named in the report's notes
and in the file's header, with its measured residual.
"""

from fgcal.io.export.common import ExportError, ExportReport, FitResidual

__all__ = ["ExportError", "ExportReport", "FitResidual"]
