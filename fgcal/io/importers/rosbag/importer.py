"""``import_rosbag``: a recording (images, camera_info, joint_states or tf) -> an fgcal dataset folder.

Two passes over the bag: the first reads the state stream (joint_states, or /tf + /tf_static), camera_info and
the image stamps; the stops and their images are chosen from those (:mod:`.stops`); the second pass writes only
the chosen images. Everything is checked before the dataset folder is created, and the folder appears whole or
not at all (:func:`fgcal.io.atomic.writing_folder`). docs/real-robot.md walks through a recording.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fgcal.errors import DatasetError
from fgcal.io.atomic import check_output_folder, writing_folder
from fgcal.io.dataset import SETUPS, Samples, parse_target, write_dataset_files
from fgcal.io.importers.rosbag import bag as bagio
from fgcal.io.importers.rosbag.images import compressed_image_file, raw_image_file
from fgcal.io.importers.rosbag.joints import match_joint_names, mentions_robot
from fgcal.io.importers.rosbag.stops import (
    Pairing,
    StillSettings,
    Stop,
    find_stops,
    longest_still_s,
    pair_images,
    speeds,
)
from fgcal.io.importers.rosbag.tf_chain import TfTree
from fgcal.io.robot_file import robot_to_mapping
from fgcal.kinematics.lie import log_so3, make_transform, matrix_from_quat_wxyz
from fgcal.kinematics.robot import Robot
from fgcal.vision.camera import Camera

log = logging.getLogger(__name__)

STAMP_SOURCES = ("header", "bag")


@dataclass(frozen=True)
class RosbagImportOptions:
    """What to take from a bag and how (units in the names; every field but ``setup`` / ``target`` optional).

    Attributes:
        setup: ``eye-in-hand`` or ``eye-to-hand``; target: the ``target:`` mapping of dataset.yaml.
        robot: the robot whose joints joint_states reports (joints mode); None for tool poses from tf.
        base_frame, tool_frame: tf frames of T_base_tool (tf mode; the tool frame is the flange / tool0).
        image_topic, camera_info_topic, joint_states_topic: topics (default: the only one of its type).
        camera: intrinsics to use instead of camera_info.
        joint_names: the JointState names in the robot's order (default: matched by name, :mod:`.joints`).
        ignore_joints: JointState names that are not the robot's (gripper fingers...).
        still: when the robot stands still and how images are paired (:class:`StillSettings`).
        stamps: ``header`` (the messages' header.stamp; a topic whose stamps are 0 falls back to the bag time)
            or ``bag`` (the time the recorder received each message, for every topic).
        name: the dataset's name (default: the bag's file name).
    """

    setup: str
    target: dict
    robot: Robot | None = None
    base_frame: str | None = None
    tool_frame: str | None = None
    image_topic: str | None = None
    camera_info_topic: str | None = None
    joint_states_topic: str | None = None
    camera: Camera | None = None
    joint_names: tuple[str, ...] | None = None
    ignore_joints: tuple[str, ...] = ()
    still: StillSettings = field(default_factory=StillSettings)
    stamps: str = "header"
    name: str | None = None

    def __post_init__(self) -> None:
        if self.setup not in SETUPS:
            raise DatasetError(f"setup: expected one of {list(SETUPS)}, got {self.setup!r}")
        if self.stamps not in STAMP_SOURCES:
            raise DatasetError(f"stamps: expected one of {list(STAMP_SOURCES)}, got {self.stamps!r}")
        tf = self.base_frame is not None or self.tool_frame is not None
        if tf and (self.base_frame is None or self.tool_frame is None):
            raise DatasetError("tool poses from tf need both --base-frame and --tool-frame")
        if tf == (self.robot is not None):
            raise DatasetError("give either a robot file (--robot: joints from joint_states) or --base-frame and "
                               "--tool-frame (tool poses from tf), not " + ("both" if tf else "neither"))
        if tf and (self.joint_states_topic or self.joint_names or self.ignore_joints):
            raise DatasetError("--joint-states-topic, --joint-names and --ignore-joints apply to joints from "
                               "joint_states (--robot), not to tool poses from tf")

    @property
    def mode(self) -> str:
        return "joints" if self.robot is not None else "tf"


@dataclass(frozen=True)
class RosbagImport:
    """What an import found and wrote (the same numbers are in dataset.yaml's ``recording:``)."""

    out: Path
    n_samples: int
    n_stops: int
    stops_without_images: int
    images_total: int
    images_while_moving: int
    max_skew_s: float


@dataclass(frozen=True)
class _State:
    """The state stream: stamps [ns] (m,), values (joints (m, n) or T_base_tool (m, 4, 4)), still mask (m,)."""

    stamps_ns: np.ndarray
    values: np.ndarray
    still: np.ndarray
    stamp_source: str
    info: dict


def _stamps(header_ns: list[int], bag_ns: list[int], source: str, topic: str) -> tuple[np.ndarray, str]:
    h = np.asarray(header_ns, np.int64)
    if source == "header" and len(h) and not np.any(h == 0):
        return h, "header"
    if source == "header" and len(h):
        log.warning("%s: %d messages have no header stamp; using the bag's receive times", topic, int((h == 0).sum()))
    return np.asarray(bag_ns, np.int64), "bag"


def _sorted(stamps: np.ndarray, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    order = np.argsort(stamps, kind="stable")
    return (stamps[order], *(a[order] for a in arrays))


def _joint_state(bag: bagio.Bag, topic: str, opts: RosbagImportOptions) -> _State:
    robot = opts.robot
    names = [j.name for j in robot.joints]
    where = f"{bag.path}: {topic}"
    index: dict[tuple[str, ...], np.ndarray | None] = {}
    hdr, rec, Q, V, skipped = [], [], [], [], 0
    for _, t, msg in bag.messages([topic]):
        key = tuple(str(n) for n in msg.name)
        if key not in index:
            index[key] = (match_joint_names(names, key, where, opts.joint_names, opts.ignore_joints)
                          if mentions_robot(names, key, opts.joint_names) else None)
        idx = index[key]
        if idx is None:
            skipped += 1
            continue
        pos = np.asarray(msg.position, float)
        if len(pos) != len(key):
            raise DatasetError(f"{where}: a JointState message at {t * 1e-9:.3f} s has {len(key)} names but "
                               f"{len(pos)} positions")
        vel = np.asarray(msg.velocity, float)
        hdr.append(bagio.stamp_ns(msg))
        rec.append(t)
        Q.append(pos[idx])
        V.append(vel[idx] if len(vel) == len(key) else np.full(len(idx), np.nan))
    if not Q:
        raise DatasetError(f"{where}: no JointState message names the robot's joints ({', '.join(names)})"
                           + (f"; {skipped} messages name other joints" if skipped else ""))
    stamps, source = _stamps(hdr, rec, opts.stamps, topic)
    stamps, Q, V = _sorted(stamps, np.asarray(Q), np.asarray(V))
    if not np.all(np.isfinite(Q)):
        k = int(np.argwhere(~np.isfinite(Q))[0, 0])
        raise DatasetError(f"{where}: joint position is not finite in the message at {stamps[k] * 1e-9:.3f} s")
    thr = np.array([opts.still.velocity_m_s if j.type == "prismatic" else opts.still.velocity_rad_s
                    for j in robot.joints])
    v = speeds(stamps, lambda i, j: np.abs(Q[i] - Q[j]))
    still = np.all(v < thr, axis=1) & np.all(~(np.abs(V) >= thr), axis=1)   # a reported velocity must agree
    info = {"joint_names": _bag_names(index), "messages": len(Q), "messages_of_other_joints": skipped,
            "reported_velocity": bool(np.isfinite(V).any())}
    return _State(stamps, Q, still, source, info)


def _bag_names(index: dict[tuple[str, ...], np.ndarray | None]) -> list[str]:
    """The JointState names of the robot's joints, in the robot's order (from the first matching message)."""
    key, idx = next((k, i) for k, i in index.items() if i is not None)
    return [key[i] for i in idx]


def _transform(t: object) -> np.ndarray:
    q = t.rotation
    quat = np.array([q.w, q.x, q.y, q.z], float)
    n = np.linalg.norm(quat)
    if not (np.isfinite(n) and abs(n - 1) < 1e-3):
        raise ValueError(f"quaternion (x y z w) {quat[[1, 2, 3, 0]].tolist()} has norm {n:.6g}, expected 1")
    return make_transform(matrix_from_quat_wxyz(quat / n), [t.translation.x, t.translation.y, t.translation.z])


def _tf_state(bag: bagio.Bag, opts: RosbagImportOptions) -> _State:
    topics = [t for t in bagio.TF_TOPICS if bag.topics.get(t) in bagio.TF_TYPES]
    if not topics:
        raise DatasetError(f"{bag.path}: no /tf or /tf_static topic (tf2_msgs/TFMessage): tool poses from tf need "
                           "the robot's tf recorded (ros2 bag record /tf /tf_static ...)")
    tree = TfTree(str(bag.path))
    header_zero = 0
    for topic, t, msg in bag.messages(topics):
        for ts in msg.transforms:
            h = bagio.stamp_ns(ts)
            header_zero += h == 0
            try:
                T = _transform(ts.transform)
            except ValueError as exc:
                raise DatasetError(f"{bag.path}: {topic}: transform {ts.header.frame_id!r} -> {ts.child_frame_id!r} "
                                   f"at {t * 1e-9:.3f} s: {exc}") from None
            stamp = h if opts.stamps == "header" and h != 0 else t    # no header stamp: the receive time
            tree.add(ts.header.frame_id, ts.child_frame_id, stamp, T, bagio.TF_TOPICS[topic])
    chained = tree.poses(opts.base_frame, opts.tool_frame, opts.still.max_skew_s)
    stamps, T = chained.stamps_ns, chained.T_base_tool
    if header_zero and opts.stamps == "header":
        log.warning("%s: %d tf transforms have no header stamp", bag.path, header_zero)
    v = speeds(stamps, lambda i, j: np.stack([np.linalg.norm(log_so3(np.swapaxes(T[j, :3, :3], 1, 2) @ T[i, :3, :3]),
                                                             axis=1),
                                              np.linalg.norm(T[i, :3, 3] - T[j, :3, 3], axis=1)], axis=1))
    still = (v[:, 0] < opts.still.velocity_rad_s) & (v[:, 1] < opts.still.velocity_m_s)
    info = {"tf_topics": topics, "frames": {"base": opts.base_frame, "tool": opts.tool_frame,
                                            "chain": list(chained.chain), "moving_edges": list(chained.moving_edges)},
            "poses": len(stamps), "stamps_without_all_edges": chained.dropped_stamps}
    return _State(stamps, T, still, opts.stamps, info)


def _field(msg: object, name: str) -> Any:
    """A CameraInfo field by its ROS 2 name (``k``, ``d``), also under its ROS 1 name (``K``, ``D``)."""
    return getattr(msg, name) if hasattr(msg, name) else getattr(msg, name.upper())


def _camera_info(bag: bagio.Bag, topic: str) -> Camera:
    """The one calibration that the camera_info messages carry, as a :class:`Camera`."""
    from fgcal.io.camera_file import camera_from_mapping

    where = f"{bag.path}: {topic}"
    seen: dict[tuple, object] = {}
    for _, _, msg in bag.messages([topic]):
        roi = msg.roi
        key = (int(msg.width), int(msg.height), str(msg.distortion_model), tuple(np.asarray(_field(msg, "k"), float)),
               tuple(np.asarray(_field(msg, "d"), float)), int(msg.binning_x), int(msg.binning_y),
               (int(roi.x_offset), int(roi.y_offset), int(roi.width), int(roi.height)))
        seen.setdefault(key, msg)
    if not seen:
        raise DatasetError(f"{where}: no camera_info message; record the camera's camera_info or give --camera FILE")
    if len(seen) > 1:
        raise DatasetError(f"{where}: the camera calibration changes during the recording ({len(seen)} different "
                           "camera_info contents); record with one calibration or give --camera FILE")
    (w, h, model, K, D, bx, by, roi), = seen
    if not any(K):
        raise DatasetError(f"{where}: camera_info has no calibration (K is all zero): calibrate the camera's "
                           "intrinsics first, or give them with --camera FILE")
    if max(bx, by) > 1 or roi[:2] != (0, 0) or roi[2:] not in ((0, 0), (w, h)):
        raise DatasetError(f"{where}: camera_info has binning {bx}x{by} / ROI {roi}: the images are binned or "
                           "cropped relative to the calibration; record full-resolution images")
    D = D or (0.0,) * 5                          # an empty D means no distortion
    if model == "" and not any(D):
        model = "plumb_bob"
    data = {"image_width": w, "image_height": h, "distortion_model": model,
            "camera_matrix": {"rows": 3, "cols": 3, "data": list(K)},
            "distortion_coefficients": {"rows": 1, "cols": len(D), "data": list(D)}}
    return camera_from_mapping(data, where)


def _image_stamps(bag: bagio.Bag, topic: str, source: str) -> tuple[np.ndarray, str]:
    hdr, rec = [], []
    for _, t, msg in bag.messages([topic]):
        hdr.append(bagio.stamp_ns(msg))
        rec.append(t)
    if not rec:
        raise DatasetError(f"{bag.path}: {topic}: no image messages")
    return _stamps(hdr, rec, source, topic)


def _no_stops_message(bag: bagio.Bag, state: _State, opts: RosbagImportOptions, what: str) -> str:
    s = opts.still
    longest = longest_still_s(state.stamps_ns, state.still, s.dwell_s / 2)
    return (f"{bag.path}: no stops found in {what}: the robot never stood still (speed below {s.velocity_rad_s:g} "
            f"rad/s and {s.velocity_m_s:g} m/s) for the dwell of {s.dwell_s:g} s (longest still interval "
            f"{longest:.2f} s in {len(state.stamps_ns)} messages); lower --dwell or raise --still-velocity")


def _choose_pairs(bag: bagio.Bag, state: _State, image_ns: np.ndarray, opts: RosbagImportOptions, what: str,
                  image_topic: str) -> tuple[list[Stop], list[Pairing], np.ndarray]:
    stops = find_stops(state.stamps_ns, state.still, opts.still.dwell_s)
    if not stops:
        raise DatasetError(_no_stops_message(bag, state, opts, what))
    pairs, inside = pair_images(stops, state.stamps_ns, image_ns, opts.still.frames_per_stop)
    if not pairs:
        def span(t: np.ndarray) -> str:
            return f"{t.min() * 1e-9:.3f} .. {t.max() * 1e-9:.3f} s"
        raise DatasetError(f"{bag.path}: none of the {len(stops)} stops in {what} ({span(state.stamps_ns)}) has an "
                           f"image on {image_topic} ({len(image_ns)} images, {span(image_ns)}); do the camera's and "
                           "the robot's clocks agree? (--stamps bag uses the recorder's receive times)")
    worst = max(pairs, key=lambda p: p.skew_s)
    if worst.skew_s > opts.still.max_skew_s:
        raise DatasetError(f"{bag.path}: the image at {image_ns[worst.image] * 1e-9:.3f} s is {worst.skew_s:.3f} s "
                           f"from the nearest {what} message of its stop (--max-skew {opts.still.max_skew_s:g} s): "
                           "the state is published too rarely; raise --max-skew or record it faster")
    return stops, pairs, inside


def _write_images(bag: bagio.Bag, topic: str, pairs: list[Pairing], pose_of_stop: dict[int, int], folder: Path,
                  camera: Camera) -> dict[int, str]:
    """Second pass: write the paired images into ``folder``; image index -> file name."""
    wanted = {p.image: p for p in pairs}
    per_stop = {p.stop: [q.image for q in pairs if q.stop == p.stop] for p in pairs}
    compressed = bag.topics[topic] == "sensor_msgs/msg/CompressedImage"
    names: dict[int, str] = {}
    folder.mkdir()
    for k, (_, t, msg) in enumerate(bag.messages([topic])):
        p = wanted.get(k)
        if p is None:
            continue
        where = f"{bag.path}: {topic}: image at {t * 1e-9:.3f} s"
        f = compressed_image_file(msg, where) if compressed else raw_image_file(msg, where)
        if (f.width, f.height) != (camera.width, camera.height):
            raise DatasetError(f"{where}: {f.width}x{f.height} px, but the camera is {camera.width}x{camera.height} px")
        frame = per_stop[p.stop].index(k)
        stem = f"stop_{pose_of_stop[p.stop]:04d}" + (f"_{frame}" if len(per_stop[p.stop]) > 1 else "")
        names[k] = stem + f.suffix
        (folder / names[k]).write_bytes(f.data)
        if len(names) == len(wanted):
            break
    return names


def _recording(bag: bagio.Bag, topics: dict, state: _State, image_source: str, opts: RosbagImportOptions,
               stops: list[Stop], pairs: list[Pairing], inside: np.ndarray, image_ns: np.ndarray,
               names: dict[int, str]) -> dict:
    """dataset.yaml's ``recording:``: where every sample came from (stamps [ns], skews [s])."""
    used = {p.stop for p in pairs}
    return {
        "importer": "fgcal import rosbag", "bag": str(Path(bag.path).resolve()), "storage": bag.storage,
        "mode": opts.mode, "topics": topics, "stamps": {"images": image_source, "state": state.stamp_source},
        **state.info, "still": opts.still.to_dict(),
        "stops": {"found": len(stops), "with_images": len(used), "without_images": len(stops) - len(used)},
        "images": {"total": int(len(image_ns)), "while_moving": int((~inside).sum()),
                   "in_stops_not_kept": int(inside.sum()) - len(pairs)},
        "max_skew_s": float(max(p.skew_s for p in pairs)),
        "samples": [{"image": names[p.image], "image_stamp_ns": int(image_ns[p.image]),
                     "state_stamp_ns": int(state.stamps_ns[p.state]), "skew_s": float(p.skew_s),
                     "stop_ns": [stops[p.stop].start_ns, stops[p.stop].end_ns]} for p in pairs],
    }


def _camera(bag: bagio.Bag, opts: RosbagImportOptions, image_topic: str, topics: dict) -> Camera:
    """The given intrinsics, or those of the camera_info topic (recorded in ``topics``)."""
    if opts.camera is not None:
        if opts.camera_info_topic is not None:
            raise DatasetError("give --camera FILE or --camera-info-topic, not both")
        return opts.camera
    sibling = image_topic.rsplit("/", 1)[0] + "/camera_info"
    info = bag.choose(bagio.CAMERA_INFO_TYPES, opts.camera_info_topic, "--camera-info-topic", "camera_info",
                      prefer=sibling)
    if info is None:
        raise DatasetError(f"{bag.path}: no camera_info topic (sensor_msgs/CameraInfo); record it or give the "
                           "intrinsics with --camera FILE")
    topics["camera_info"] = info
    return _camera_info(bag, info)


def _state(bag: bagio.Bag, opts: RosbagImportOptions, topics: dict) -> tuple[_State, str]:
    """The state stream (joint_states or tf) and its name for messages."""
    if opts.mode == "tf":
        return _tf_state(bag, opts), f"tf {opts.base_frame} -> {opts.tool_frame}"
    js = bag.choose(bagio.JOINT_STATE_TYPES, opts.joint_states_topic, "--joint-states-topic", "joint_states",
                    prefer="/joint_states")
    if js is None:
        raise DatasetError(f"{bag.path}: no joint_states topic (sensor_msgs/JointState); record it, or take tool "
                           "poses from tf with --base-frame and --tool-frame")
    topics["joint_states"] = js
    return _joint_state(bag, js, opts), js


def _dataset_yaml(bag: bagio.Bag, opts: RosbagImportOptions, camera: Camera, recording: dict) -> dict:
    dataset: dict[str, Any] = {"name": opts.name or Path(bag.path).stem, "setup": opts.setup}
    if opts.robot is not None:
        dataset["robot"] = robot_to_mapping(opts.robot)       # inline: the folder is self-contained
    dataset.update(camera=camera.to_dict(), target=dict(opts.target),
                   source=f"imported from {recording['bag']} by fgcal import rosbag", recording=recording)
    return dataset


def import_rosbag(bag_path: str | Path, out: str | Path, options: RosbagImportOptions, force: bool = False
                  ) -> RosbagImport:
    """Convert a ROS 1 / ROS 2 bag into the fgcal dataset folder ``out`` (see the module docstring).

    Joints mode (``options.robot``) writes q1..qn columns (the robot inlined in dataset.yaml); tf mode writes
    the tool poses T_base_tool (x y z qw qx qy qz, metres) of a hand-eye-only dataset.
    """
    out = Path(out)
    check_output_folder(out, force, "dataset", DatasetError)
    parse_target(options.target, "target")
    with bagio.Bag(bag_path) as bag:
        image_topic = bag.choose(bagio.IMAGE_TYPES, options.image_topic, "--image-topic", "image")
        if image_topic is None:
            raise DatasetError(f"{bag.path}: no image topic (sensor_msgs/Image or CompressedImage); topics: "
                               f"{', '.join(sorted(bag.topics)) or 'none'}")
        topics: dict[str, Any] = {"image": image_topic, "image_type": bag.topics[image_topic]}
        camera = _camera(bag, options, image_topic, topics)
        state, what = _state(bag, options, topics)
        image_ns, image_source = _image_stamps(bag, image_topic, options.stamps)
        stops, pairs, inside = _choose_pairs(bag, state, image_ns, options, what, image_topic)
        pose_of_stop = {s: k for k, s in enumerate(sorted({p.stop for p in pairs}))}
        with writing_folder(out, DatasetError) as tmp:
            names = _write_images(bag, image_topic, pairs, pose_of_stop, tmp / "images", camera)
            recording = _recording(bag, topics, state, image_source, options, stops, pairs, inside, image_ns, names)
            m = len(pairs)
            values = state.values[[p.state for p in pairs]]
            samples = Samples(np.array([names[p.image] for p in pairs]),
                              np.array([pose_of_stop[p.stop] for p in pairs]), np.array([""] * m),
                              values if options.mode == "joints" else None, values if options.mode == "tf" else None,
                              None, np.arange(m) + 2)
            write_dataset_files(tmp, _dataset_yaml(bag, options, camera, recording), samples)
    log.info("%s: %d samples from %d stops", out, m, len(pose_of_stop))
    return RosbagImport(out, m, len(stops), len(stops) - len(pose_of_stop), int(len(image_ns)), int((~inside).sum()),
                        recording["max_skew_s"])


def target_from_file(path: str | Path) -> dict:
    """The ``target:`` mapping of a file: ``fgcal target``'s target.yaml or a dataset.yaml (its ``target:`` key),
    or a file that is the mapping itself (with ``type:``); checked like dataset.yaml's."""
    from fgcal.io.yamlio import read_yaml

    path = Path(path)
    data = read_yaml(path, DatasetError)
    if isinstance(data, dict) and isinstance(data.get("target"), dict):
        data = data["target"]
    elif not (isinstance(data, dict) and "type" in data):
        raise DatasetError(f"{path}: expected a target: mapping (fgcal target's target.yaml, a dataset.yaml, or a "
                           "mapping with type: marker-map | charuco | chessboard | aruco-grid)")
    parse_target(data, f"{path}: target")
    return data
