"""POE robot model: forward kinematics, Jacobians (against central differences), robot files."""

import numpy as np
import pytest
import scipy.linalg

from fgcal import RobotFileError, load_robot
from fgcal.errors import InputError
from fgcal.kinematics.lie import exp_se3, hat, inv_se3, log_se3
from fgcal.kinematics.robot import Joint, Robot, prismatic_twist, revolute_twist
from fgcal.sim.robots import perturb_robot, random_configurations
from fgcal.testing import assert_jacobian_close, numerical_jacobian


def _mixed_robot(rng) -> Robot:
    """A 5-joint robot with a prismatic joint and non-unit, non-zero-pitch twists (as after calibration)."""
    joints = [Joint("j1", "revolute", revolute_twist([0, 0, 1.001], [0, 0, 0])),
              Joint("j2", "revolute", revolute_twist([0, -1, 0.01], [0.05, 0, 0.3]) + [0, 0, 0, 1e-3, 0, 0]),
              Joint("j3", "prismatic", prismatic_twist([0.02, 0, 0.999]), (-0.2, 0.4)),
              Joint("j4", "revolute", revolute_twist([1, 0, 0], [0.2, 0.1, 0.6]) * 0.998),
              Joint("j5", "revolute", revolute_twist([0, 0.6, 0.8], [0.3, 0.1, 0.7]))]
    T_home = exp_se3(np.array([0.3, -1.2, 0.5, 0.4, 0.1, 0.8]))
    return Robot("mixed", tuple(joints), T_home)


@pytest.fixture(params=["ur5", "mixed", "ur5-perturbed"])
def robot(request, ur5, rng):
    if request.param == "ur5":
        return ur5
    if request.param == "mixed":
        return _mixed_robot(rng)
    return perturb_robot(ur5, rng, sigma_omega=1e-2, sigma_v_m=1e-3, sigma_home_rad=1e-2, sigma_home_m=1e-3)


def test_fk_at_zero_is_home(robot):
    np.testing.assert_array_equal(robot.fk(np.zeros(robot.n_joints)), robot.T_home)


def test_fk_is_product_of_matrix_exponentials(robot, rng):
    Q = random_configurations(robot, 30, rng)
    T = robot.fk(Q)
    assert T.shape == (30, 4, 4)
    for q, Tq in zip(Q, T, strict=True):
        ref = np.eye(4)
        for j, qi in zip(robot.joints, q, strict=True):
            ref = ref @ scipy.linalg.expm(hat(j.twist) * qi)
        np.testing.assert_allclose(Tq, ref @ robot.T_home, atol=1e-12)
        np.testing.assert_allclose(robot.fk(q), Tq, atol=1e-15)


def test_space_jacobian_against_central_differences(robot, rng):
    for q in random_configurations(robot, 10, rng):
        T_inv = inv_se3(robot.fk(q))
        numeric = numerical_jacobian(lambda x, T_inv=T_inv: log_se3(robot.fk(x) @ T_inv), q)
        assert_jacobian_close(robot.space_jacobian(q), numeric, atol=1e-8, what="space Jacobian")
    assert robot.space_jacobian(random_configurations(robot, 7, rng)).shape == (7, 6, robot.n_joints)


@pytest.mark.parametrize("joint_offsets", [False, True])
def test_identification_jacobian_against_central_differences(robot, rng, joint_offsets):
    """Eq. (27) / (24): y = log(T(P + x) T(P)⁻¹)^∨ ≈ J x, for additive twist and ξ_st updates."""
    n = robot.n_joints
    P0 = robot.parameters()
    for q in random_configurations(robot, 6, rng):
        T_inv = inv_se3(robot.fk(q))

        def pose_error(x, q=q, T_inv=T_inv):
            if joint_offsets:  # x = [δξ_1, δq_1, ..., δξ_n, δq_n, δξ_st]
                blocks = x[:7 * n].reshape(n, 7)
                P = P0 + np.concatenate([blocks[:, :6].ravel(), x[7 * n:]])
                return log_se3(robot.with_parameters(P).fk(q + blocks[:, 6]) @ T_inv)
            return log_se3(robot.with_parameters(P0 + x).fk(q) @ T_inv)

        width = 7 * n + 6 if joint_offsets else 6 * n + 6
        numeric = numerical_jacobian(pose_error, np.zeros(width), eps=1e-6)
        analytic = robot.identification_jacobian(q, joint_offsets=joint_offsets)
        assert_jacobian_close(analytic, numeric, atol=1e-7, what="identification Jacobian")
    Q = random_configurations(robot, 4, rng)
    stacked = robot.identification_jacobian(Q)
    np.testing.assert_allclose(stacked[2], robot.identification_jacobian(Q[2]), atol=1e-15)


def test_parameters_round_trip(robot):
    P = robot.parameters()
    assert P.shape == (robot.n_parameters,) == (len(robot.parameter_names()),)
    back = robot.with_parameters(P)
    np.testing.assert_array_equal(back.twists, robot.twists)
    np.testing.assert_allclose(back.T_home, robot.T_home, atol=1e-14)


def test_calibrated_robot_written_and_read_back_is_identical(robot, tmp_path):
    path = robot.save(tmp_path / "calibrated.yaml")
    back = load_robot(path)
    assert back.name == robot.name and back.joint_names == robot.joint_names
    np.testing.assert_array_equal(back.twists, robot.twists)
    np.testing.assert_array_equal(back.T_home, robot.T_home)
    np.testing.assert_array_equal(back.limits, robot.limits)
    assert [j.type for j in back.joints] == [j.type for j in robot.joints]
    assert back.save(tmp_path / "again.yaml").read_text() == path.read_text()


def test_fk_rejects_bad_joint_vectors(ur5):
    with pytest.raises(InputError, match=r"6 joints: expected joint values of shape \(6,\)"):
        ur5.fk(np.zeros(5))
    with pytest.raises(InputError, match=r"NaN or inf \(row 1, joint 3\)"):
        Q = np.zeros((2, 6))
        Q[1, 2] = np.nan
        ur5.fk(Q)
    with pytest.raises(InputError, match="NaN or inf"):
        ur5.identification_jacobian(np.full(6, np.inf))


def test_joint_validation():
    with pytest.raises(InputError, match="revolute joint needs ω ≠ 0"):
        Joint("j", "revolute", [0, 0, 0, 1, 0, 0])
    with pytest.raises(InputError, match="twist must have 6 numbers"):
        Joint("j", "revolute", [0, 0, 1, 0, 0])
    with pytest.raises(InputError, match="type must be one of"):
        Joint("j", "spherical", [0, 0, 1, 0, 0, 0])
    with pytest.raises(InputError, match="limits must be finite with lower < upper"):
        Joint("j", "revolute", [0, 0, 1, 0, 0, 0], (1.0, -1.0))



def test_unchecked_copy_equals_the_checked_one_and_still_refuses_nan(ur5):
    """``with_twists(checked=False)`` (the error models' per-step copy) builds the same robot as the checked copy,
    read-only like it, and still refuses non-finite numbers and a compliance without a mass model; the checked copy
    (every user path) still refuses a home pose that is not rigid."""
    tw = ur5.twists * 1.001
    T = ur5.T_home @ exp_se3(np.array([0.01, 0, 0, 0.002, 0, 0]))
    fast, full = ur5.with_twists(tw, T, checked=False), ur5.with_twists(tw, T)
    np.testing.assert_array_equal(fast.parameters(), full.parameters())
    assert [(j.name, j.type, j.limits, j.velocity) for j in fast.joints] == [
        (j.name, j.type, j.limits, j.velocity) for j in full.joints]
    np.testing.assert_array_equal(fast.fk(np.full(6, 0.3)), full.fk(np.full(6, 0.3)))
    assert not fast.T_home.flags.writeable and not fast.joints[2].twist.flags.writeable
    assert ur5.with_twists(tw, checked=False).T_home is ur5.T_home
    bad = tw.copy()
    bad[1, 4] = np.nan
    with pytest.raises(InputError, match="NaN or inf"):
        ur5.with_twists(bad, checked=False)
    with pytest.raises(InputError, match="NaN or inf"):
        ur5.with_twists(tw, np.full((4, 4), np.inf), checked=False)
    with pytest.raises(InputError, match="compliance needs a mass model"):
        Robot("bare", ur5.joints, ur5.T_home).with_twists(tw, checked=False, compliance=np.full(6, 1e-6))
    with pytest.raises(InputError, match="not a rigid transform"):
        ur5.with_twists(tw, np.diag([1.0, 2.0, 1.0, 1.0]))
    with pytest.raises(TypeError, match=r"cannot set: \['joints'\]"):     # as the checked copy refuses it
        ur5.with_twists(tw, checked=False, joints=ur5.joints)


ROBOT_OK = """format: fgcal-robot/1
name: two
joints:
  - {name: a, type: revolute, twist: [0, 0, 1, 0, 0, 0], limits: [-3, 3]}
  - {name: b, type: revolute, twist: [0, 1, 0, -0.3, 0, 0]}
home: {xyz: [0.5, 0, 0.3], quat_wxyz: [1, 0, 0, 0]}
"""


@pytest.mark.parametrize("text, message", [
    (ROBOT_OK.replace("home: {xyz: [0.5, 0, 0.3], quat_wxyz: [1, 0, 0, 0]}\n", ""), r"bad.yaml: missing key 'home'"),
    (ROBOT_OK.replace("twist: [0, 1, 0, -0.3, 0, 0]", "twist: [0, 1, 0, -0.3, 0]"),
     r"bad.yaml: joints\[1\].twist: expected 6 numbers, got shape \(5,\)"),
    (ROBOT_OK.replace("twist: [0, 0, 1, 0, 0, 0]", "twist: [0, 0, 0, 0, 0, 0]"),
     r"bad.yaml: joints\[0\]: .*revolute joint needs ω ≠ 0"),
    (ROBOT_OK.replace("-0.3", "abc"), r"bad.yaml: joints\[1\].twist: expected numbers"),
    (ROBOT_OK.replace("[-3, 3]", "[3, -3]"), r"joints\[0\].limits: expected \[lower, upper\]"),
    (ROBOT_OK.replace("quat_wxyz: [1, 0, 0, 0]", "quat_wxyz: [2, 0, 0, 0]"), r"home.quat_wxyz: quaternion norm"),
    (ROBOT_OK.replace("xyz: [0.5, 0, 0.3]", "xyz: [.nan, 0, 0.3]"), r"home.xyz: contains NaN or inf"),
    (ROBOT_OK.replace("type: revolute, twist: [0, 0, 1", "type: screw, twist: [0, 0, 1"),
     r"joints\[0\].type: expected one of"),
    (ROBOT_OK.replace("fgcal-robot/1", "fgcal-robot/9"), r"format: expected 'fgcal-robot/1'"),
    ("joints: [", r"bad.yaml line \d+: not valid YAML"),
    ("- 1\n- 2\n", r"bad.yaml: a robot file must be a mapping"),
    (ROBOT_OK + "dh: []\n", r"give exactly one of 'joints'"),
])
def test_bad_robot_files(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(RobotFileError, match=message):
        load_robot(path)


def test_missing_robot_file(tmp_path):
    with pytest.raises(RobotFileError, match=r"nope.yaml: file not found"):
        load_robot(tmp_path / "nope.yaml")


def test_good_robot_file_and_inline_mapping(tmp_path):
    import yaml

    path = tmp_path / "two.yaml"
    path.write_text(ROBOT_OK)
    robot = load_robot(path)
    assert robot.n_joints == 2 and robot.joints[1].limits == (-2 * np.pi, 2 * np.pi)
    inline = load_robot(yaml.safe_load(ROBOT_OK))
    np.testing.assert_array_equal(inline.twists, robot.twists)


def test_effective_joints_take_the_callers_torque_of_the_same_mass_model():
    from fgcal.kinematics.gravity import gravity_torque
    from fgcal.sim.robots import compliant_robot
    from tests.conftest import REPO

    rng = np.random.default_rng(4)
    robot = compliant_robot(load_robot(REPO / "configs" / "robots" / "ur10.yaml"), rng)
    Q = random_configurations(robot, 5, rng)
    tau = gravity_torque(robot.mass_model, Q)
    assert np.array_equal(robot.effective_joints(Q, tau), robot.effective_joints(Q))
    assert np.array_equal(robot.effective_joints(Q[0], tau[0]), robot.effective_joints(Q[0]))
    assert not np.allclose(robot.effective_joints(Q, 2 * tau), robot.effective_joints(Q))    # the torque is used
