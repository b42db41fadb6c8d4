"""Robot programs from a plan (fgcal plan --program urscript | ros-trajectory | csv): what is written is parsed
back: every pose in order, in radians, standing still for the dwell, moves within the joint limits' speeds."""

from __future__ import annotations

import re
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from fgcal.cli.main import main
from fgcal.errors import InputError
from fgcal.io.robot_file import load_robot
from fgcal.plan import read_poses_csv
from fgcal.plan.program import ProgramOptions, joint_speeds, move_time_s, ros_trajectory_text, schedule, urscript_text
from tests.conftest import REPO

SIM_CONFIG = REPO / "configs" / "sim" / "paper_ur5_ram.yaml"
UR5 = load_robot(REPO / "configs" / "robots" / "ur5.yaml")
FLOAT = r"-?\d+(?:\.\d+)?(?:e-?\d+)?"


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan")
    assert main(["plan", str(SIM_CONFIG), "-n", "5", "--candidates", "200", "--out", str(out), "-q", "--program",
                 "urscript", "--program", "ros-trajectory", "--program", "csv", "--dwell", "3"]) == 0
    return out, read_poses_csv(out / "poses.csv", 6)


def _urscript_statements(text: str) -> list[str]:
    """The program's statements; fails on a line that is not one of the forms the writer uses (syntax check)."""
    forms = [r"def \w+\((\w+)?\):", r"end", r"\w+ = " + FLOAT, rf"movej\(\[{FLOAT}(, {FLOAT}){{5}}\], a=a, v=v\)",
             r"sleep\((settle|dwell - settle)\)", r"fgcal_capture\(\d+\)", r'textmsg\("[^"]*"(, k)?\)',
             r"fgcal_calibration\(\)"]
    out, depth = [], 0
    for line in text.splitlines():
        code = line.split("#", 1)[0].rstrip()
        if not code:
            continue
        stmt = code.strip()
        assert any(re.fullmatch(f, stmt) for f in forms), line
        depth -= stmt == "end"
        assert code == "  " * depth + stmt, f"indentation: {line!r}"
        depth += stmt.startswith("def ")
        assert depth >= 0
        out.append(stmt)
    assert depth == 0
    return out


def test_urscript_moves_through_every_pose_in_order(planned):
    out, Q = planned
    stmts = _urscript_statements((out / "program.script").read_text())
    moves = [s for s in stmts if s.startswith("movej")]
    Q_script = np.array([[float(x) for x in re.findall(FLOAT, m.split("]")[0])] for m in moves])
    np.testing.assert_allclose(Q_script, Q, atol=1e-8)                  # radians, as poses.csv
    assert [s for s in stmts if s.startswith("fgcal_capture(")] == [f"fgcal_capture({k})" for k in range(1, 6)]
    # each move is followed by the settle, the capture and the rest of the dwell
    i = stmts.index(moves[2])
    assert stmts[i + 1:i + 4] == ["sleep(settle)", "fgcal_capture(3)", "sleep(dwell - settle)"]
    assert "dwell = 3.0" in stmts and stmts[-1] == "fgcal_calibration()" and stmts[0] == "def fgcal_calibration():"


def test_ros_trajectory_matches_the_poses(planned):
    out, Q = planned
    text = (out / "trajectory.yaml").read_text()
    traj = yaml.safe_load(text)
    assert traj["joint_names"] == ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
                                   "wrist_2_joint", "wrist_3_joint"]
    pts = traj["points"]
    assert len(pts) == 2 * len(Q)
    P = np.array([p["positions"] for p in pts])
    np.testing.assert_allclose(P[0::2], Q, atol=1e-8)
    np.testing.assert_array_equal(P[0::2], P[1::2])                       # arrival and departure: standing still
    assert all(p["velocities"] == [0.0] * 6 for p in pts)
    t = np.array([p["time_from_start"]["sec"] + p["time_from_start"]["nanosec"] * 1e-9 for p in pts])
    assert t[0] == 10.0 and np.all(np.diff(t) > 0)
    np.testing.assert_allclose(t[1::2] - t[0::2], 3.0)
    # every move keeps the cubic's peak speed (1.5 dq / T) within 25 % of the UR5's rated 180 deg/s and its peak
    # acceleration (6 dq / T^2) within the default 0.7 rad/s^2
    v = 0.25 * np.array([j.velocity for j in UR5.joints])
    dq, T = np.abs(np.diff(P[0::2], axis=0)), (t[2::2] - t[1:-1:2])[:, None]
    assert np.all(1.5 * dq / T <= v + 1e-9) and np.all(6 * dq / T**2 <= 0.7 + 1e-9)
    assert np.any(np.isclose(1.5 * dq / T, v) | np.isclose(6 * dq / T**2, 0.7))   # and no slower than needed
    # the fields are those of the real message: rosbags builds and serializes a JointTrajectory from them
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.LATEST)
    M = ts.types
    msg = M["trajectory_msgs/msg/JointTrajectory"](
        header=M["std_msgs/msg/Header"](stamp=M["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""),
        joint_names=traj["joint_names"],
        points=[M["trajectory_msgs/msg/JointTrajectoryPoint"](
            positions=np.array(p["positions"]), velocities=np.array(p["velocities"]), accelerations=np.zeros(0),
            effort=np.zeros(0), time_from_start=M["builtin_interfaces/msg/Duration"](**p["time_from_start"]))
            for p in pts])
    back = ts.deserialize_cdr(ts.serialize_cdr(msg, msg.__msgtype__), msg.__msgtype__)
    assert back.points[-1].time_from_start.sec == int(t[-1])


def test_program_csv(planned):
    out, Q = planned
    rows = (out / "program.csv").read_text().splitlines()
    assert rows[0] == "pose,arrive_s,leave_s,shoulder_pan,shoulder_lift,elbow,wrist_1,wrist_2,wrist_3"
    vals = np.array([[float(x) for x in r.split(",")] for r in rows[1:]])
    assert vals[:, 0].tolist() == [1, 2, 3, 4, 5]
    np.testing.assert_allclose(vals[:, 3:], Q, atol=1e-8)
    np.testing.assert_allclose(vals[:, 2] - vals[:, 1], 3.0)


@pytest.mark.parametrize("seed", range(3))
def test_move_time_is_the_shortest_within_both_limits(seed):
    rng = np.random.default_rng(seed)
    for _ in range(50):
        dq, v, a = rng.normal(0, 1, 6), rng.uniform(0.1, 2, 6), rng.uniform(0.2, 3)
        T = move_time_s(dq, v, a)
        speed, accel = 1.5 * np.abs(dq) / T, 6 * np.abs(dq) / T**2
        assert np.all(speed <= v * (1 + 1e-12)) and np.all(accel <= a * (1 + 1e-12))
        assert np.isclose(speed / v, 1).any() or np.isclose(accel, a).any()
    assert move_time_s(np.zeros(6), np.ones(6), 1.0) == 0.0


def test_rated_velocities_are_used_when_the_robot_file_has_them():
    joints = [SimpleNamespace(name=f"j{k}", velocity=v, limits=(-3, 3)) for k, v in enumerate([2.0, 2.0, 3.0])]
    robot = SimpleNamespace(joints=joints, n_joints=3, name="r")
    speeds, source = joint_speeds(robot, ProgramOptions(speed_fraction=0.5))
    assert speeds.tolist() == [1.0, 1.0, 1.5] and source == "0.5 x the rated joint velocities"
    unrated = SimpleNamespace(joints=[SimpleNamespace(name="j", velocity=None, limits=(-3, 3))] * 3, n_joints=3)
    speeds, source = joint_speeds(unrated, ProgramOptions())
    assert np.all(speeds == 0.35) and "gives no rated joint velocities" in source
    speeds, source = joint_speeds(UR5, ProgramOptions(speed_fraction=None))
    assert np.all(speeds == 0.35) and source == "0.35 rad/s per joint"
    s = schedule(np.zeros((2, 3)) + [[0, 0, 0], [1.0, 0, 1.5]], robot, ProgramOptions(speed_fraction=0.5,
                                                                                       joint_acceleration_rad_s2=100))
    assert s.arrive_s[1] - s.leave_s[0] == pytest.approx(1.5)            # 1.5 * 1 rad / 1 rad/s, both joints


def test_program_problems(tmp_path):
    with pytest.raises(InputError, match=r"pose 1 joint elbow = 4 is outside its limits \[-3.1416, 3.1416\]"):
        urscript_text(np.array([[0, 0, 4.0, 0, 0, 0]]), UR5, ProgramOptions(), "x")
    with pytest.raises(InputError, match=r"program: 2 ROS joint names for 6 joints"):
        ros_trajectory_text(np.zeros((1, 6)), UR5, ProgramOptions(ros_joint_names=("a", "b")), "x")
    with pytest.raises(InputError, match=r"settle_s must be in \[0, dwell_s = 1\)"):
        ProgramOptions(dwell_s=1.0, settle_s=1.0)
    panda = load_robot(REPO / "configs" / "robots" / "franka_panda.yaml")
    with pytest.raises(InputError, match=r"URScript drives 6-joint UR arms; robot 'franka_panda' has 7 joints"):
        urscript_text(np.zeros((1, 7)), panda, ProgramOptions(), "x")
    assert main(["plan", str(SIM_CONFIG), "-n", "3", "--out", str(tmp_path / "p"), "--dwell", "2"]) == 1
    assert main(["plan", str(SIM_CONFIG), "-n", "3", "--out", str(tmp_path / "p"), "--program", "ros-trajectory",
                 "--ros-joint-names", "a,b"]) == 1
    assert not (tmp_path / "p").exists()                              # refused before planning
