"""Hand-eye transforms as ROS static transforms (YAML): translation + quaternion in ROS's x y z w order.

Layout (one transform per file, as ``tf2_ros static_transform_publisher`` arguments and a
``geometry_msgs/TransformStamped`` take it)::

    header: {frame_id: base_link}          # parent
    child_frame_id: camera_color_optical_frame
    transform:
      translation: {x: ..., y: ..., z: ...}          # [m]
      rotation: {x: ..., y: ..., z: ..., w: ...}     # unit quaternion, ROS order x y z w

``T_parent_child`` maps child points into the parent frame (fgcal's ``T_base_cam``: parent base, child cam).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from fgcal.errors import InputError
from fgcal.io.atomic import atomic_write_text
from fgcal.io.export.common import ExportError, ExportReport
from fgcal.io.yamlio import dump_yaml, read_yaml
from fgcal.kinematics.lie import make_transform, matrix_from_quat_wxyz, quat_wxyz_from_matrix


def static_transform_mapping(T_parent_child: np.ndarray, parent: str, child: str) -> dict:
    """The TransformStamped-style mapping of a (4, 4) transform [m]."""
    T = np.asarray(T_parent_child, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"static transform {parent} -> {child}: expected a finite 4x4 matrix, got shape {T.shape}")
    if not parent or not child or parent == child:
        raise InputError(f"static transform: parent and child frame ids must be two non-empty names, got "
                         f"{parent!r}, {child!r}")
    w, x, y, z = quat_wxyz_from_matrix(T[:3, :3])
    t = T[:3, 3]
    return {"header": {"frame_id": parent}, "child_frame_id": child,
            "transform": {"translation": {"x": float(t[0]), "y": float(t[1]), "z": float(t[2])},
                          "rotation": {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}}}


def static_transform_arguments(T_parent_child: np.ndarray, parent: str, child: str) -> list[str]:
    """``tf2_ros static_transform_publisher`` arguments (ROS 2 Humble and later: named ``--x … --qw``)."""
    data = static_transform_mapping(T_parent_child, parent, child)
    tr, rot = data["transform"]["translation"], data["transform"]["rotation"]
    pairs = [(f"--{k}", tr[k]) for k in "xyz"] + [(f"--q{k}", rot[k]) for k in "xyzw"]
    return [*(a for key, v in pairs for a in (key, repr(v))), "--frame-id", parent, "--child-frame-id", child]


def write_static_transform(T_parent_child: np.ndarray, path: str | Path, parent: str, child: str,
                           name: str = "") -> ExportReport:
    """Write one static transform; the header comment gives the equivalent static_transform_publisher call."""
    data = static_transform_mapping(T_parent_child, parent, child)
    args = " ".join(static_transform_arguments(T_parent_child, parent, child))
    header = (f"# fgcal: {name or 'T_' + parent + '_' + child} as a ROS static transform (parent -> child, "
              "translation [m], quaternion x y z w)\n"
              f"# ros2 run tf2_ros static_transform_publisher {args}\n")
    atomic_write_text(path, header + dump_yaml(data))
    return ExportReport(path=Path(path), format="ros-static-transform", exact=True)


def launch_path(yaml_path: str | Path) -> Path:
    """The ROS 2 launch file written beside a static transform file: ``NAME.yaml`` -> ``NAME.launch.py``."""
    p = Path(yaml_path)
    return p.with_name(p.name.removesuffix(p.suffix) + ".launch.py")


def write_launch_file(path: str | Path, transforms: list[tuple[np.ndarray, str, str]], name: str = "") -> ExportReport:
    """A ROS 2 Python launch file that starts one ``static_transform_publisher`` per (T_parent_child, parent, child).

    ``ros2 launch PATH`` runs it (ros2 launch accepts a file path). :func:`read_launch_file` reads it back.
    """
    nodes = []
    for T, parent, child in transforms:
        node = "fgcal_" + re.sub(r"\W", "_", f"{parent}_to_{child}")
        args = ", ".join(f'"{a}"' for a in static_transform_arguments(T, parent, child))
        nodes.append(f'        Node(package="tf2_ros", executable="static_transform_publisher", name="{node}",\n'
                     f"             arguments=[{args}]),")
    text = (f"# fgcal: {name or 'static transforms'} (translation [m], quaternion x y z w); run: ros2 launch "
            f"{Path(path).name}\n"
            "from launch import LaunchDescription\nfrom launch_ros.actions import Node\n\n\n"
            "def generate_launch_description():\n    return LaunchDescription([\n" + "\n".join(nodes) + "\n    ])\n")
    atomic_write_text(path, text)
    return ExportReport(path=Path(path), format="ros2-launch", exact=True)


def read_launch_file(path: str | Path) -> list[tuple[np.ndarray, str, str]]:
    """Read the static transforms of a :func:`write_launch_file` file (parsed, never executed)."""
    import ast

    where = str(path)
    try:
        tree = ast.parse(Path(path).read_text(encoding="utf-8"), filename=where)
    except FileNotFoundError:
        raise ExportError(f"{where}: file not found") from None
    except (OSError, UnicodeDecodeError, SyntaxError) as exc:
        raise ExportError(f"{where}: not a readable Python launch file ({exc})") from None
    out = []
    for call in (n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", None) == "Node"):
        kw = {k.arg: k.value for k in call.keywords}
        try:
            args = ast.literal_eval(kw["arguments"])
        except (KeyError, ValueError) as exc:
            raise ExportError(f"{where} line {call.lineno}: Node(...) needs a literal list 'arguments' "
                              f"({exc})") from None
        out.append(_from_arguments(args, f"{where} line {call.lineno}"))
    if not out:
        raise ExportError(f"{where}: no static_transform_publisher Node(...) in this launch file")
    return out


def _from_arguments(args: object, where: str) -> tuple[np.ndarray, str, str]:
    if not isinstance(args, list) or len(args) % 2 or not all(isinstance(a, str) for a in args):
        raise ExportError(f"{where}: arguments: expected a list of '--name', 'value' strings")
    opts = dict(zip(args[::2], args[1::2], strict=True))
    values = {}
    for k in ("x", "y", "z", "qx", "qy", "qz", "qw"):
        try:
            values[k] = float(opts[f"--{k}"])
        except (KeyError, ValueError):
            raise ExportError(f"{where}: arguments: --{k} missing or not a number") from None
    mapping = {"header": {"frame_id": opts.get("--frame-id")}, "child_frame_id": opts.get("--child-frame-id"),
               "transform": {"translation": {k: values[k] for k in "xyz"},
                             "rotation": {k: values["q" + k] for k in "xyzw"}}}
    return _from_mapping(mapping, where)


def read_static_transform(path: str | Path) -> tuple[np.ndarray, str, str]:
    """Read a file of :func:`write_static_transform` -> (T_parent_child (4, 4), parent, child)."""
    return _from_mapping(read_yaml(path, ExportError), str(path))


def _from_mapping(data: object, where: str) -> tuple[np.ndarray, str, str]:
    if not isinstance(data, dict):
        raise ExportError(f"{where}: expected a mapping with header, child_frame_id, transform")
    parent = (data.get("header") or {}).get("frame_id") if isinstance(data.get("header"), dict) else None
    child = data.get("child_frame_id")
    for key, value in (("header.frame_id", parent), ("child_frame_id", child)):
        if not isinstance(value, str) or not value:
            raise ExportError(f"{where}: {key}: missing (a frame id string)")
    tf = data.get("transform")
    if not isinstance(tf, dict):
        raise ExportError(f"{where}: transform: missing (translation {{x, y, z}} and rotation {{x, y, z, w}})")
    t = _numbers(tf.get("translation"), "xyz", f"{where}: transform.translation")
    q = _numbers(tf.get("rotation"), "xyzw", f"{where}: transform.rotation")
    norm = np.linalg.norm(q)
    if abs(norm - 1) > 1e-6:
        raise ExportError(f"{where}: transform.rotation: quaternion norm {norm:.6g}, expected 1 (x y z w)")
    return make_transform(matrix_from_quat_wxyz([q[3], q[0], q[1], q[2]]), t), parent, child


def _numbers(obj: object, keys: str, where: str) -> np.ndarray:
    if not isinstance(obj, dict):
        raise ExportError(f"{where}: missing (a mapping with {', '.join(keys)})")
    out = []
    for k in keys:
        v = obj.get(k)
        if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
            raise ExportError(f"{where}.{k}: expected a finite number, got {v!r}")
        out.append(float(v))
    return np.array(out)
