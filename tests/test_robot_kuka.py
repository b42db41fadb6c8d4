"""configs/robots/kuka_kr6_r900_sixx.yaml against numbers that do not come from its DH table: the joint origins and
axes of ROS-Industrial's description (kuka_kr6_support kr6r900sixx_macro.xacro, written out below) and KUKA's
datasheet (reach, working ranges, A1's direction)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

import fgcal
from tests.conftest import REPO

KR6 = REPO / "configs" / "robots" / "kuka_kr6_r900_sixx.yaml"
#: ROS-Industrial's joints: origin xyz [m] in the parent link (rpy 0), axis; tool0 at rpy (0, 90 deg, 0) in link_6
ROS_I_JOINTS = [((0, 0, 0.400), (0, 0, -1)), ((0.025, 0, 0), (0, 1, 0)), ((0.455, 0, 0), (0, 1, 0)),
                ((0, 0, 0.035), (-1, 0, 0)), ((0.420, 0, 0), (0, 1, 0)), ((0.080, 0, 0), (-1, 0, 0))]
#: KUKA's axis data [deg]
DATASHEET_RANGES_DEG = [(-170, 170), (-190, 45), (-120, 156), (-185, 185), (-120, 120), (-350, 350)]


def ros_i_fk(q: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    for (xyz, axis), qi in zip(ROS_I_JOINTS, q, strict=True):
        step = np.eye(4)
        step[:3, :3] = Rotation.from_rotvec(np.array(axis, float) * qi).as_matrix()
        step[:3, 3] = xyz
        T = T @ step
    tool0 = np.eye(4)
    tool0[:3, :3] = Rotation.from_euler("xyz", [0, np.pi / 2, 0]).as_matrix()
    return T @ tool0


def test_fk_matches_the_ros_industrial_description():
    robot = fgcal.load_robot(KR6)
    assert [j.name for j in robot.joints] == [f"joint_a{k}" for k in range(1, 7)]   # the names ROS publishes
    lo, hi = np.array([j.limits for j in robot.joints]).T
    Q = np.random.default_rng(0).uniform(lo, hi, (200, 6))
    np.testing.assert_allclose(robot.fk(Q), np.stack([ros_i_fk(q) for q in Q]), atol=1e-12)


def test_datasheet_numbers():
    robot = fgcal.load_robot(KR6)
    np.testing.assert_allclose(np.degrees([j.limits for j in robot.joints]), DATASHEET_RANGES_DEG, atol=1e-9)
    np.testing.assert_allclose(np.degrees([j.velocity for j in robot.joints]), [360, 300, 360, 381, 388, 615])
    # the wrist point (A4 / A5 / A6 axes' intersection) is 80 mm behind the flange, along tool0's z
    def wrist(q):
        T = robot.fk(np.asarray(q, float))
        return T[:3, 3] - 0.080 * T[:3, 2]

    reach = max(np.hypot(*wrist([0, 0, a3, 0, 0, 0])[:2]) for a3 in np.radians(np.linspace(-10, 10, 4001)))
    assert abs(reach - 0.9015) < 5e-5                              # "maximum reach 901.5 mm"
    np.testing.assert_allclose(wrist(np.zeros(6)), [0.900, 0.0, 0.435], atol=1e-12)
    # A1 positive turns the arm clockwise seen from above (KUKA's direction): +90 deg brings it to -y
    np.testing.assert_allclose(wrist([np.pi / 2, 0, 0, 0, 0, 0]), [0.0, -0.900, 0.435], atol=1e-12)
    # A2 = -90 deg (KUKA's usual home) raises the upper arm to vertical
    assert wrist([0, -np.pi / 2, 0, 0, 0, 0])[2] > 0.400 + 0.455
