"""Robot programs that visit a pose plan and stand still at each pose: URScript, a ROS JointTrajectory, a CSV.

Every program visits the poses of poses.csv in their order (the plan's short tour), stops at each for
``dwell_s`` and calls a capture hook ``settle_s`` after arriving. Recording the camera and joint_states into a
bag meanwhile is enough for ``fgcal import rosbag``, which finds the stops itself (docs/real-robot.md); the hook
is for triggering a camera or telling a PC instead.

Timing (the ROS trajectory and the CSV; URScript leaves it to the controller's ``movej``): each move is a cubic
with zero velocity at both ends, whose duration is the smallest that keeps every joint below its speed and
acceleration limits, ``T = max_j max(1.5 |Δq_j| / v_j, sqrt(6 |Δq_j| / a_j))`` (peak speed 1.5 Δq / T and peak
acceleration 6 Δq / T² of that cubic). The speed of a joint is ``speed_fraction`` times its rated velocity
(the robot file's ``velocity:``, when it has one), else ``joint_speed_rad_s``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgcal.errors import InputError
from fgcal.io.atomic import atomic_write_text
from fgcal.kinematics.robot import Robot

#: program kind -> file written into the plan folder
PROGRAM_FILES = {"urscript": "program.script", "ros-trajectory": "trajectory.yaml", "csv": "program.csv"}


@dataclass(frozen=True)
class ProgramOptions:
    """How a program moves between the planned poses (units in the names).

    Attributes:
        dwell_s: time standing still at each pose [s] (longer than the import's --dwell, default 0.5 s).
        settle_s: time after arriving before the capture hook runs [s] (< dwell_s).
        speed_fraction: fraction of each joint's rated velocity used (robot files with ``velocity:``) [-].
        joint_speed_rad_s: joint speed where the robot file gives no rated velocity, or for every joint when
            ``speed_fraction`` is None [rad/s or m/s].
        joint_acceleration_rad_s2: joint acceleration limit [rad/s² or m/s²].
        lead_in_s: time_from_start of the first pose in the ROS trajectory (the move from wherever the robot
            is; start near pose 1) [s].
        ros_joint_names: the controller's joint names in the robot file's order (default: each robot-file name
            with ``_joint`` appended unless it already contains ``joint``, as ur_description / ROS-Industrial).
    """

    dwell_s: float = 2.0
    settle_s: float = 0.5
    speed_fraction: float | None = 0.25
    joint_speed_rad_s: float = 0.35
    joint_acceleration_rad_s2: float = 0.7
    lead_in_s: float = 10.0
    ros_joint_names: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        for name in ("dwell_s", "joint_speed_rad_s", "joint_acceleration_rad_s2", "lead_in_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"program: {name} must be a finite number > 0, got {v!r}")
        if not (np.isfinite(self.settle_s) and 0 <= self.settle_s < self.dwell_s):
            raise InputError(f"program: settle_s must be in [0, dwell_s = {self.dwell_s:g}), got {self.settle_s!r}")
        if self.speed_fraction is not None and not 0 < self.speed_fraction <= 1:
            raise InputError(f"program: speed_fraction must be in (0, 1], got {self.speed_fraction!r}")


@dataclass(frozen=True)
class Schedule:
    """When each pose is reached and left [s from the program's start] (N,), and the joint speeds used (n,)."""

    arrive_s: np.ndarray
    leave_s: np.ndarray
    speeds: np.ndarray
    speed_source: str


def joint_speeds(robot: Robot, opts: ProgramOptions) -> tuple[np.ndarray, str]:
    """(n,) joint speed limits of the program [rad/s or m/s] and where they come from (for the file header)."""
    rated = [getattr(j, "velocity", None) for j in robot.joints]
    if opts.speed_fraction is None or any(v is None for v in rated):
        why = "" if opts.speed_fraction is None else " (the robot file gives no rated joint velocities)"
        return np.full(robot.n_joints, opts.joint_speed_rad_s), f"{opts.joint_speed_rad_s:g} rad/s per joint{why}"
    return opts.speed_fraction * np.asarray(rated, float), f"{opts.speed_fraction:g} x the rated joint velocities"


def move_time_s(dq: np.ndarray, speeds: np.ndarray, accel: float) -> float:
    """Duration [s] of the rest-to-rest cubic over ``dq`` (n,) within ``speeds`` (n,) and ``accel``."""
    d = np.abs(np.asarray(dq, float))
    return float(np.max(np.maximum(1.5 * d / speeds, np.sqrt(6.0 * d / accel)), initial=0.0))


def schedule(Q: np.ndarray, robot: Robot, opts: ProgramOptions) -> Schedule:
    """Arrival and departure times of the poses ``Q`` (N, n) for the ROS trajectory and the CSV."""
    Q = _check_poses(Q, robot)
    speeds, source = joint_speeds(robot, opts)
    arrive, leave = np.empty(len(Q)), np.empty(len(Q))
    t = opts.lead_in_s
    for k in range(len(Q)):
        if k:
            t = leave[k - 1] + move_time_s(Q[k] - Q[k - 1], speeds, opts.joint_acceleration_rad_s2)
        arrive[k], leave[k] = t, t + opts.dwell_s
    return Schedule(arrive, leave, speeds, source)


def _check_poses(Q: np.ndarray, robot: Robot) -> np.ndarray:
    Q = np.asarray(Q, float)
    if Q.ndim != 2 or Q.shape[1] != robot.n_joints or not len(Q):
        raise InputError(f"program: expected (N, {robot.n_joints}) joint values, got shape {Q.shape}")
    if not np.all(np.isfinite(Q)):
        raise InputError("program: joint values must be finite")
    lo, hi = np.array([j.limits for j in robot.joints]).T
    bad = np.argwhere((Q < lo - 1e-9) | (Q > hi + 1e-9))
    if len(bad):
        k, j = bad[0]
        raise InputError(f"program: pose {k + 1} joint {robot.joints[j].name} = {Q[k, j]:.6g} is outside its limits "
                         f"[{lo[j]:.6g}, {hi[j]:.6g}]")
    return Q


def ros_joint_names(robot: Robot, opts: ProgramOptions) -> list[str]:
    if opts.ros_joint_names is not None:
        if len(opts.ros_joint_names) != robot.n_joints:
            raise InputError(f"program: {len(opts.ros_joint_names)} ROS joint names for {robot.n_joints} joints")
        return list(opts.ros_joint_names)
    return [j.name if "joint" in j.name else f"{j.name}_joint" for j in robot.joints]


def _floats(q: np.ndarray) -> str:
    return "[" + ", ".join(repr(float(x)) for x in q) + "]"


def check_programs(kinds: list[str], robot: Robot, opts: ProgramOptions) -> None:
    """Refuse, before any planning, programs that cannot be written for ``robot``."""
    unknown = [k for k in kinds if k not in PROGRAM_FILES]
    if unknown:
        raise InputError(f"program: unknown kind(s) {unknown}; expected {list(PROGRAM_FILES)}")
    if "urscript" in kinds and robot.n_joints != 6:
        raise InputError(f"program: URScript drives 6-joint UR arms; robot {robot.name!r} has {robot.n_joints} joints")
    if "ros-trajectory" in kinds:
        ros_joint_names(robot, opts)


def urscript_text(Q: np.ndarray, robot: Robot, opts: ProgramOptions, source: str) -> str:
    """A URScript program: one ``movej`` per pose (radians, in order), the dwell and the capture hook."""
    check_programs(["urscript"], robot, opts)
    Q = _check_poses(Q, robot)
    v, source_v = joint_speeds(robot, opts)
    head = [f"# fgcal calibration program: {len(Q)} poses of {source}, robot {robot.name}",
            "# Joint values in radians, base to wrist 3, in the plan's order (poses.csv). Run it from the teach",
            "# pendant or send it to the controller's port 30002; record the camera and joint_states meanwhile",
            "# (docs/real-robot.md). Edit fgcal_capture to trigger a camera or tell a PC at each pose.",
            f"# Joint speed v: the slowest joint's limit, from {source_v};",
            "# movej moves all joints together (a trapezoid at v and a, stopping at each pose).",
            "def fgcal_calibration():",
            "  # ---- edit: what happens at each pose once the robot stands still (k = 1 .. N) -----------------",
            "  def fgcal_capture(k):",
            "    textmsg(\"fgcal pose \", k)",
            "    # a camera trigger on digital output 0:",
            "    #   set_standard_digital_out(0, True)",
            "    #   sleep(0.05)",
            "    #   set_standard_digital_out(0, False)",
            "    # or a line to a PC (open the socket once, before the first pose):",
            "    #   socket_send_line(to_str(k), \"fgcal\")",
            "  end",
            "  # ---------------------------------------------------------------------------------------------",
            f"  v = {float(np.min(v))!r}    # joint speed [rad/s]",
            f"  a = {opts.joint_acceleration_rad_s2!r}    # joint acceleration [rad/s^2]",
            f"  settle = {opts.settle_s!r}    # still time before the capture [s]",
            f"  dwell = {opts.dwell_s!r}    # still time at each pose [s]"]
    body = []
    for k, q in enumerate(Q, start=1):
        body += [f"  # pose {k}", f"  movej({_floats(q)}, a=a, v=v)", "  sleep(settle)", f"  fgcal_capture({k})",
                 "  sleep(dwell - settle)"]
    return "\n".join(head + body + ["  textmsg(\"fgcal calibration program done\")", "end", "fgcal_calibration()",
                                     ""])


def _duration(t: float) -> str:
    ns = int(round(t * 1e9))
    return f"{{sec: {ns // 10**9}, nanosec: {ns % 10**9}}}"


def ros_trajectory_text(Q: np.ndarray, robot: Robot, opts: ProgramOptions, source: str) -> str:
    """A trajectory_msgs/JointTrajectory (ROS 2 field names) as YAML: each pose twice (arrival and departure,
    zero velocities) so the robot stands still for the dwell in between."""
    sched = schedule(Q, robot, opts)
    Q = np.asarray(Q, float)
    zeros = _floats(np.zeros(robot.n_joints))
    lines = [f"# fgcal calibration trajectory: {len(Q)} poses of {source}, robot {robot.name}",
             "# trajectory_msgs/msg/JointTrajectory (ROS 2; ROS 1: time_from_start {secs, nsecs}). Positions [rad],",
             f"# each pose reached and left with zero velocity, {opts.dwell_s:g} s apart; moves are timed for "
             f"{sched.speed_source}",
             f"# and {opts.joint_acceleration_rad_s2:g} rad/s^2. The first pose is reached {opts.lead_in_s:g} s "
             "after the start: start near it.",
             f"# Total {sched.leave_s[-1]:.1f} s. ros2 topic pub --once /scaled_joint_trajectory_controller/"
             "joint_trajectory trajectory_msgs/msg/JointTrajectory \"$(cat trajectory.yaml)\"",
             "joint_names: [" + ", ".join(ros_joint_names(robot, opts)) + "]",
             "points:"]
    for k, q in enumerate(Q):
        for t in (sched.arrive_s[k], sched.leave_s[k]):
            lines += [f"  - positions: {_floats(q)}", f"    velocities: {zeros}",
                      f"    time_from_start: {_duration(t)}"]
    return "\n".join(lines) + "\n"


def program_csv_text(Q: np.ndarray, robot: Robot, opts: ProgramOptions, source: str) -> str:
    """pose, arrive_s, leave_s, then one column per joint (robot-file names) [rad or m]."""
    sched = schedule(Q, robot, opts)
    rows = ["pose,arrive_s,leave_s," + ",".join(j.name for j in robot.joints)]
    for k, q in enumerate(np.asarray(Q, float)):
        times = f"{float(sched.arrive_s[k])!r},{float(sched.leave_s[k])!r}"
        rows.append(f"{k + 1},{times}," + ",".join(repr(float(x)) for x in q))
    return "\n".join(rows) + "\n"


WRITERS = {"urscript": urscript_text, "ros-trajectory": ros_trajectory_text, "csv": program_csv_text}


def write_programs(kinds: list[str], folder: str | Path, Q: np.ndarray, robot: Robot, opts: ProgramOptions,
                   source: str = "poses.csv") -> list[Path]:
    """Write each program of ``kinds`` (keys of :data:`PROGRAM_FILES`) into ``folder``; every text is built
    before the first file is written."""
    check_programs(kinds, robot, opts)
    texts = {PROGRAM_FILES[k]: WRITERS[k](Q, robot, opts, source) for k in dict.fromkeys(kinds)}
    return [atomic_write_text(Path(folder) / name, text) for name, text in texts.items()]
