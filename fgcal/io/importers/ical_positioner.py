"""Importer for ROS-Industrial's two-axis positioner data (``industrial_calibration``, ``examples/data/
kinematic_calibration``): a fixed camera measures the pose of a target on a 2-axis part positioner.

The source folder holds ``measurements.yaml`` (one entry per sample, keyed by a Unix timestamp: the positioner's
``target_joints`` [rad], an empty ``camera_joints`` list and the measured camera -> target ``pose``: ``x y z``
[m], quaternion ``qw qx qy qz``) and ``pose_initial_guesses.yaml`` (``camera_mount_to_camera_guess``,
``target_mount_to_target_guess``). The source project models (examples/kinematic_calibration.cpp)

    T_cam_target(q) = inv(T_mount_cam) · T_mount_base0 · L_1(q_1) · L_2(q_2) · T_flange_target,

with the camera mount the cell ("world") frame, ``T_mount_cam`` = camera_mount_to_camera, ``T_mount_base0`` the
fixed base offset of its positioner chain (``Trans(2.2, 0, 1.6) · Rot_x(π/2)``, :data:`SOURCE_BASE_OFFSET`) and
``T_flange_target`` = target_mount_to_target. In fgcal's measurement (tracker) form ``T_tracker_probe(q) =
T_tracker_base · FK(q) · T_tool_probe`` the camera is the tracker and the target the probe, so

    T_tracker_base = inv(camera_mount_to_camera) · SOURCE_BASE_OFFSET,   T_tool_probe = target_mount_to_target,

with FK the robot file ``configs/robots/ical_positioner_2axis.yaml`` (the source's DH rows, base frame = DH
frame 0). :func:`load_ical_positioner` parses the folder into SI arrays; :func:`import_ical_positioner` writes a
measurement dataset (``measurement: {type: pose, frame: camera}``) with a blocked validation split
(:func:`blocked_validation`; docs/positioner.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fgcal import validate
from fgcal.errors import DatasetError
from fgcal.io.atomic import check_output_folder, writing_folder
from fgcal.io.bundled import bundled_config
from fgcal.io.dataset import Samples, write_dataset_files
from fgcal.io.importers.common import dataset_robot, ical_pose, pose_ids
from fgcal.io.robot_file import load_robot
from fgcal.io.yamlio import pose_to_yaml, read_yaml
from fgcal.kinematics.lie import inv_se3

DEFAULT_ROBOT = ("robots", "ical_positioner_2axis.yaml")   # bundled (fgcal.io.bundled); written inline
MEASUREMENTS_FILE = "measurements.yaml"
GUESSES_FILE = "pose_initial_guesses.yaml"
#: the keys of one sample in measurements.yaml
SAMPLE_KEYS = ("target_joints", "camera_joints", "pose")
#: the keys of pose_initial_guesses.yaml
GUESS_KEYS = ("camera_mount_to_camera_guess", "target_mount_to_target_guess")
#: ``T_mount_base0``: the positioner chain's fixed base offset in the source (createTwoAxisPositioner():
#: translate (2.2, 0, 1.6) m, then rotate pi/2 about x)
SOURCE_BASE_OFFSET = np.array([[1.0, 0.0, 0.0, 2.2],
                               [0.0, 0.0, -1.0, 0.0],
                               [0.0, 1.0, 0.0, 1.6],
                               [0.0, 0.0, 0.0, 1.0]])
#: declared camera-pose noise per axis, position [m] and rotation [rad]: between a single-frame board PnP's
#: Cramér-Rao bound at 1 m (~1 mm in depth, ~0.1 deg) and the nominal model's whole residual on these data
#: (~0.27 mm, ~0.03 deg per axis, an upper bound of the noise); the derivation is in docs/positioner.md
CAMERA_SIGMA_XYZ_M = 5e-4
CAMERA_SIGMA_ROT_RAD = 1e-3
#: consecutive samples whose joint 1 stays within this of the block's first sample [rad] form one sweep
SWEEP_TOLERANCE_RAD = 0.01
#: every VALIDATION_EVERY-th sweep, starting at sweep VALIDATION_OFFSET (0-based), is held out for validation
VALIDATION_EVERY = 4
VALIDATION_OFFSET = 2
#: joint readings closer than this [rad] in every joint count as the same configuration (one pose_id)
REPEAT_TOLERANCE_RAD = 1e-4


@dataclass(frozen=True)
class PositionerSet:
    """The source folder in SI units (m samples, file order).

    Attributes:
        source: the measurements file; keys: (m,) the samples' keys (Unix timestamps in the source).
        Q: (m, n) positioner joint readings [rad]; T_cam_target: (m, 4, 4) measured target poses [m].
        T_mount_cam: camera_mount_to_camera guess; T_flange_target: target_mount_to_target guess (4, 4) [m].
    """

    source: Path
    keys: tuple[str, ...]
    Q: np.ndarray
    T_cam_target: np.ndarray
    T_mount_cam: np.ndarray
    T_flange_target: np.ndarray

    def __len__(self) -> int:
        return len(self.Q)

    @property
    def T_tracker_base_init(self) -> np.ndarray:
        """Initial ``T_tracker_base`` = ``T_cam_base0`` = inv(camera_mount_to_camera) · the source's base offset."""
        return inv_se3(self.T_mount_cam) @ SOURCE_BASE_OFFSET

    @property
    def T_tool_probe_init(self) -> np.ndarray:
        """Initial ``T_tool_probe`` = target_mount_to_target (the target in the positioner's last DH frame)."""
        return self.T_flange_target


def _joints(value: Any, where: str, limits: np.ndarray) -> np.ndarray:
    """The joint readings [rad]: one finite value per row of ``limits`` ((n, 2) [rad]), inside its limits."""
    q = validate.float_array(validate.sequence(value, where, DatasetError), (None,), where, DatasetError)
    if len(q) != len(limits):
        raise DatasetError(f"{where}: expected {len(limits)} joint values [rad] (one per positioner joint), "
                           f"got {len(q)}")
    out = np.flatnonzero((q < limits[:, 0]) | (q > limits[:, 1]))
    if len(out):
        j = int(out[0])
        raise DatasetError(f"{where}: joint {j + 1} = {q[j]:.6g} is outside the robot's limits [{limits[j, 0]:.6g}, "
                           f"{limits[j, 1]:.6g}] rad (degrees instead of radians, or the wrong robot file?)")
    return q


def _sample(key: str, value: Any, where: str, limits: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(joint readings, T_cam_target) of one sample of measurements.yaml."""
    d = validate.mapping(value, where, DatasetError, known=SAMPLE_KEYS)
    for k in ("target_joints", "pose"):
        if k not in d:
            raise DatasetError(f"{where}: missing key {k!r} (expected target_joints [rad] and pose)")
    cam = validate.sequence(d.get("camera_joints", []), f"{where}: camera_joints", DatasetError)
    if cam:
        raise DatasetError(f"{where}: camera_joints has {len(cam)} value(s); only a fixed camera (an empty list) "
                           "can be imported (fgcal's measurement datasets have one kinematic chain)")
    return _joints(d["target_joints"], f"{where}: target_joints", limits), ical_pose(d["pose"], f"{where}: pose")


def load_ical_positioner(src: str | Path, limits: np.ndarray | None = None) -> PositionerSet:
    """Parse ``src`` (the folder with measurements.yaml and pose_initial_guesses.yaml), see :class:`PositionerSet`.

    Every sample needs ``target_joints`` with one finite value per joint, inside ``limits`` ((n, 2) [rad];
    default: the limits of :data:`DEFAULT_ROBOT`), and a ``pose``; a one-line :class:`DatasetError` names the
    file and the sample key otherwise.
    """
    limits = load_robot(bundled_config(*DEFAULT_ROBOT)).limits if limits is None else np.asarray(limits, float)
    d = Path(src)
    if not d.is_dir():
        raise DatasetError(f"{d}: source folder not found (expected the folder with {MEASUREMENTS_FILE} and "
                           f"{GUESSES_FILE})")
    path = d / MEASUREMENTS_FILE
    data = validate.mapping(read_yaml(path, DatasetError), str(path), DatasetError)
    if not data:
        raise DatasetError(f"{path}: no samples")
    keys, Q, T = [], [], []
    for key, value in data.items():
        key = validate.text(str(key), f"{path}: a sample key", DatasetError, max_len=128)
        q, T_cam_target = _sample(key, value, f"{path}: sample {key!r}", limits)
        keys.append(key)
        Q.append(q)
        T.append(T_cam_target)
    gpath = d / GUESSES_FILE
    guesses = validate.mapping(read_yaml(gpath, DatasetError), str(gpath), DatasetError, known=GUESS_KEYS)
    for k in GUESS_KEYS:
        if k not in guesses:
            raise DatasetError(f"{gpath}: missing key {k!r} (expected {' and '.join(GUESS_KEYS)})")
    return PositionerSet(path, tuple(keys), np.array(Q), np.stack(T),
                         ical_pose(guesses[GUESS_KEYS[0]], f"{gpath}: {GUESS_KEYS[0]}"),
                         ical_pose(guesses[GUESS_KEYS[1]], f"{gpath}: {GUESS_KEYS[1]}"))


def sweeps(Q: np.ndarray, tol: float = SWEEP_TOLERANCE_RAD) -> np.ndarray:
    """(m,) sweep index of each sample: a new sweep starts where joint 1 leaves ``tol`` [rad] of the current
    sweep's first sample (the source records one joint-2 revolution per joint-1 setting)."""
    out = np.zeros(len(Q), dtype=int)
    start = 0
    for i in range(1, len(Q)):
        if abs(Q[i, 0] - Q[start, 0]) > tol:
            start = i
            out[i] = out[i - 1] + 1
        else:
            out[i] = out[i - 1]
    return out


def blocked_validation(sweep: np.ndarray) -> np.ndarray:
    """(m,) True for the validation samples: whole sweeps, every :data:`VALIDATION_EVERY`-th from sweep
    :data:`VALIDATION_OFFSET` on (held-out joint-1 settings, never seen in calibration). With fewer sweeps
    than that (no sweep structure), every 5th sample instead."""
    held = (sweep % VALIDATION_EVERY) == VALIDATION_OFFSET
    if not held.any() or held.all():
        held = (np.arange(len(sweep)) % 5) == 4
    return held


def import_ical_positioner(src: str | Path, out_dir: str | Path, force: bool = False,
                           robot_path: str | Path | None = None) -> Path:
    """Write the source folder as a measurement dataset (dataset.yaml + samples.csv, SI units, atomic).

    ``robot:`` in dataset.yaml is ``robot_path`` relative to ``out_dir`` (without it: the bundled positioner file,
    written inline, so the dataset does not point into an installed package); the joint count is checked against it.
    Refuses an existing ``out_dir`` without ``force``, and anything but an fgcal dataset folder even with it.
    Returns ``out_dir``.
    """
    out = check_output_folder(out_dir, force, "dataset", DatasetError)
    robot, robot_ref = dataset_robot(robot_path, DEFAULT_ROBOT, out)
    s = load_ical_positioner(src, robot.limits)
    m = len(s)
    sweep = sweeps(s.Q)
    split = np.where(blocked_validation(sweep), "validation", "calibration")
    samples = Samples(image=np.array([""] * m), pose_id=pose_ids(s.Q, REPEAT_TOLERANCE_RAD), split=split,
                      joints=s.Q, measured=s.T_cam_target, line=np.arange(m) + 2)
    meta = {
        "name": "ical-positioner-2axis",
        "source": (f"ros-industrial/industrial_calibration (Apache-2.0), examples/data/kinematic_calibration "
                   f"({s.source.name}: {m} samples, keys {s.keys[0]} .. {s.keys[-1]}; {GUESSES_FILE}); converted "
                   "by fgcal.io.importers.ical_positioner: camera = measurement frame, target = probe, "
                   "T_tracker_base = inv(camera_mount_to_camera_guess) * source base offset Trans(2.2, 0, 1.6) "
                   "Rot_x(pi/2), T_tool_probe = target_mount_to_target_guess; split: every "
                   f"{VALIDATION_EVERY}th joint-1 sweep from sweep {VALIDATION_OFFSET} held out "
                   f"({int((split == 'validation').sum())} of {m} samples, {sweep.max() + 1} sweeps); sigmas: "
                   "assumed ChArUco PnP noise (docs/positioner.md)"),
        "robot": robot_ref,
        "measurement": {"type": "pose", "frame": "camera", "sigma_xyz": CAMERA_SIGMA_XYZ_M,
                        "sigma_rot": CAMERA_SIGMA_ROT_RAD},
        "initial": {"T_tracker_base": pose_to_yaml(s.T_tracker_base_init, exact=True),
                    "T_tool_probe": pose_to_yaml(s.T_tool_probe_init, exact=True)},
    }
    with writing_folder(out, DatasetError, replace=force) as tmp:   # a sibling of out: the relative robot path holds
        write_dataset_files(tmp, meta, samples)
    return out
