"""Test recordings: a dataset folder written as a real ROS 1 / ROS 2 (sqlite3, mcap) bag with rosbags' writers.

The robot moves from one sample's joints to the next (a cosine blend over ``move_s``, joint_states at
``rate_hz`` with velocities), stands still for ``stop_s`` with one image in the middle of the stop (exposure
stamp in the header, received 30 ms later), and shows one more image while moving (which an import must not
take). tf: /tf_static world -> base_link and flange -> tool0, /tf base_link -> flange from the nominal FK.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from fgcal.kinematics.lie import exp_so3, inv_se3, log_so3, make_transform, quat_wxyz_from_matrix

#: ur_description's joint names, published in alphabetical order like the UR driver does
UR_NAMES = {"shoulder_pan": "shoulder_pan_joint", "shoulder_lift": "shoulder_lift_joint", "elbow": "elbow_joint",
            "wrist_1": "wrist_1_joint", "wrist_2": "wrist_2_joint", "wrist_3": "wrist_3_joint"}
T_WORLD_BASE = make_transform(exp_so3([0.0, 0.0, 0.3]), [0.5, -0.2, 0.8])
T_FLANGE_TOOL0 = make_transform(exp_so3([0.0, 0.0, np.pi / 2]), [0.0, 0.0, 0.0])
IMAGE_LATENCY_NS = 30_000_000


@dataclass
class Recording:
    """What to write (see the module docstring); ``frames`` are the images' pixels (gray or BGR)."""

    Q: np.ndarray                       # (m, n) joint readings [rad] at the stops
    T_base_tool: np.ndarray             # (m, 4, 4) tool0 in base_link at the stops
    frames: list[np.ndarray]
    camera: object                      # fgcal Camera
    joint_names: list[str]              # bag names in the robot's order
    encoding: str = "mono8"             # mono8 | bgr8 | rgb8 | mono16 | compressed-png | compressed-jpeg | ...
    rate_hz: float = 50.0
    stop_s: float = 1.5
    move_s: float = 1.0
    start_ns: int = 1_700_000_000_000_000_000
    extra_joint_messages: bool = False  # a gripper publishing its own JointState on /joint_states
    camera_info: dict = field(default_factory=dict)   # overrides of the CameraInfo fields
    image_topic: str = "/camera/image_raw"
    images_per_stop: int = 1            # evenly spread over the stop
    image_clock_offset_ns: int = 0      # added to the images' header stamps (a camera on another clock)


def _typestore(storage: str):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if storage != "rosbag1":
        return get_typestore(Stores.LATEST)
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    return ts


class _Msgs:
    """Message constructors for one typestore (ROS 1 Header has seq, CameraInfo uppercase K, D, R, P)."""

    def __init__(self, ts, ros1: bool) -> None:
        self.ts, self.ros1 = ts, ros1
        self.T = ts.types

    def header(self, stamp_ns: int, frame: str = ""):
        t = self.T["builtin_interfaces/msg/Time"](sec=int(stamp_ns // 10**9), nanosec=int(stamp_ns % 10**9))
        extra = {"seq": 0} if self.ros1 else {}
        return self.T["std_msgs/msg/Header"](**extra, stamp=t, frame_id=frame)

    def joint_state(self, stamp_ns: int, names: list[str], q: np.ndarray, v: np.ndarray):
        return self.T["sensor_msgs/msg/JointState"](header=self.header(stamp_ns), name=list(names),
                                                    position=np.ascontiguousarray(q, float),
                                                    velocity=np.ascontiguousarray(v, float), effort=np.zeros(0))

    def camera_info(self, stamp_ns: int, camera, overrides: dict):
        K = camera.K.ravel()
        P = np.hstack([camera.K, np.zeros((3, 1))]).ravel()
        roi = self.T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        f = {"height": camera.height, "width": camera.width, "distortion_model": "plumb_bob",
             "d": np.asarray(camera.dist, float), "k": K, "r": np.eye(3).ravel(), "p": P, "binning_x": 0,
             "binning_y": 0, "roi": roi, **overrides}
        if self.ros1:
            f = {k.upper() if k in ("d", "k", "r", "p") else k: v for k, v in f.items()}
        return self.T["sensor_msgs/msg/CameraInfo"](header=self.header(stamp_ns, "camera"), **f)

    def image(self, stamp_ns: int, pixels: np.ndarray, encoding: str):
        if encoding.startswith("compressed-"):
            ext = {"compressed-png": ".png", "compressed-jpeg": ".jpg"}[encoding]
            ok, buf = cv2.imencode(ext, pixels)
            return self.T["sensor_msgs/msg/CompressedImage"](header=self.header(stamp_ns, "camera"),
                                                             format=ext[1:].replace("jpg", "jpeg"),
                                                             data=np.frombuffer(buf.tobytes(), np.uint8))
        gray = pixels if pixels.ndim == 2 else cv2.cvtColor(pixels, cv2.COLOR_BGR2GRAY)
        bgr = pixels if pixels.ndim == 3 else cv2.cvtColor(pixels, cv2.COLOR_GRAY2BGR)
        arr = {"mono8": gray, "bgr8": bgr, "rgb8": bgr[:, :, ::-1], "mono16": gray.astype(np.uint16) * 257,
               "bgra8": cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA)}.get(encoding, gray)
        arr = np.ascontiguousarray(arr)
        h, w = arr.shape[:2]
        data = arr.view(np.uint8).reshape(h, -1)
        return self.T["sensor_msgs/msg/Image"](header=self.header(stamp_ns, "camera"), height=h, width=w,
                                               encoding=encoding, is_bigendian=0, step=data.shape[1],
                                               data=data.ravel())

    def tf(self, items: list[tuple[int, str, str, np.ndarray]]):
        M = self.T
        out = []
        for stamp_ns, parent, child, T in items:
            w, x, y, z = quat_wxyz_from_matrix(T[:3, :3])
            tr = M["geometry_msgs/msg/Transform"](translation=M["geometry_msgs/msg/Vector3"](x=T[0, 3], y=T[1, 3],
                                                                                              z=T[2, 3]),
                                                  rotation=M["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w))
            out.append(M["geometry_msgs/msg/TransformStamped"](header=self.header(stamp_ns, parent),
                                                               child_frame_id=child, transform=tr))
        return M["tf2_msgs/msg/TFMessage"](transforms=out)


def _blend(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    return a + (b - a) * s


def _blend_pose(A: np.ndarray, B: np.ndarray, s: float) -> np.ndarray:
    return make_transform(A[:3, :3] @ exp_so3(s * log_so3(A[:3, :3].T @ B[:3, :3])), _blend(A[:3, 3], B[:3, 3], s))


def timeline(rec: Recording) -> list[tuple[str, int, object]]:
    """(kind, bag time [ns], payload) events: ("joints", t, (q, v, T)), ("image", t, (k, header_ns)), ..."""
    ev: list[tuple[str, int, object]] = []
    dt = int(1e9 / rec.rate_hz)
    t = rec.start_ns
    q_prev, T_prev = rec.Q[0], rec.T_base_tool[0]
    for k in range(len(rec.Q)):
        n_move = int(rec.move_s * rec.rate_hz)
        for i in range(n_move if k else 0):
            s = (1 - np.cos(np.pi * i / n_move)) / 2
            ds = np.pi / 2 * np.sin(np.pi * i / n_move) / rec.move_s
            ev.append(("joints", t, (_blend(q_prev, rec.Q[k], s), (rec.Q[k] - q_prev) * ds,
                                     _blend_pose(T_prev, rec.T_base_tool[k], s))))
            if i == n_move // 2:
                ev.append(("image", t + IMAGE_LATENCY_NS, ((k + 1) % len(rec.Q), t)))   # while moving
            t += dt
        n_stop = int(rec.stop_s * rec.rate_hz)
        for i in range(n_stop):
            ev.append(("joints", t, (rec.Q[k], np.zeros_like(rec.Q[k]), rec.T_base_tool[k])))
            if i in {n_stop * (f + 1) // (rec.images_per_stop + 1) for f in range(rec.images_per_stop)}:
                ev.append(("image", t + IMAGE_LATENCY_NS, (k, t + rec.image_clock_offset_ns)))
            if rec.extra_joint_messages and i == 3:
                ev.append(("gripper", t + 1000, None))
            t += dt
        q_prev, T_prev = rec.Q[k], rec.T_base_tool[k]
    return sorted(ev, key=lambda e: e[1])


def write_bag(rec: Recording, path: Path, storage: str, *, topics: tuple[str, ...] = ("image", "camera_info",
              "joint_states", "tf")) -> Path:
    """Write ``rec`` as a bag at ``path``: ``storage`` rosbag1 (a .bag file) | sqlite3 | mcap (a ROS 2 folder)."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    ts = _typestore(storage)
    ros1 = storage == "rosbag1"
    msgs = _Msgs(ts, ros1)
    img_type = "sensor_msgs/msg/CompressedImage" if rec.encoding.startswith("compressed-") else "sensor_msgs/msg/Image"
    types = {"image": (rec.image_topic, img_type), "camera_info": ("/camera/camera_info", "sensor_msgs/msg/CameraInfo"),
             "joint_states": ("/joint_states", "sensor_msgs/msg/JointState"), "tf": ("/tf", "tf2_msgs/msg/TFMessage"),
             "tf_static": ("/tf_static", "tf2_msgs/msg/TFMessage")}
    wanted = list(topics) + (["tf_static"] if "tf" in topics else [])
    if ros1:
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    serialize = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    with writer:
        conns = {k: writer.add_connection(types[k][0], types[k][1], typestore=ts) for k in wanted}

        def put(kind: str, t: int, msg) -> None:
            if kind in conns:
                writer.write(conns[kind], t, serialize(msg, types[kind][1]))

        put("tf_static", rec.start_ns, msgs.tf([(rec.start_ns, "world", "base_link", T_WORLD_BASE),
                                                (rec.start_ns, "flange", "tool0", T_FLANGE_TOOL0)]))
        for kind, t, payload in timeline(rec):
            if kind == "joints":
                q, v, T = payload
                put("joint_states", t, msgs.joint_state(t - 10**6, rec.joint_names, q, v))
                put("tf", t, msgs.tf([(t - 10**6, "base_link", "flange", T @ inv_se3(T_FLANGE_TOOL0))]))
            elif kind == "gripper":
                put("joint_states", t, msgs.joint_state(t, ["finger_joint"], [0.01], [0.0]))
            else:
                k, header_ns = payload
                put("image", t, msgs.image(header_ns, rec.frames[k], rec.encoding))
                put("camera_info", t, msgs.camera_info(header_ns, rec.camera, rec.camera_info))
    return path


def recording_from_dataset(ds, encoding: str = "mono8", order: list[str] | None = None, **kw) -> Recording:
    """A :class:`Recording` of a loaded joints dataset (``order``: the bag's joint-name order, default
    alphabetical like the UR driver)."""
    names = [UR_NAMES.get(j.name, j.name) for j in ds.robot.joints]
    order = sorted(names) if order is None else order
    perm = [names.index(n) for n in order]
    Q = ds.samples.joints
    frames = [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in ds.image_paths]
    rec = Recording(Q[:, perm], ds.robot.fk(Q), frames, ds.camera, order, encoding, **kw)
    return rec
