"""DH / MDH / URDF -> POE conversion, the shipped robot files, and the errors of bad robot models."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from fgcal.errors import RobotFileError
from fgcal.io.robot_file import load_robot
from fgcal.io.urdf import parse_urdf, robot_from_urdf, rotation_from_rpy, urdf_fk
from fgcal.io.yamlio import pose_from_yaml
from fgcal.kinematics.dh import DHRow, dh_fk, robot_from_dh
from fgcal.kinematics.lie import exp_se3
from fgcal.kinematics.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ROOT / "configs" / "robots"
DATA = Path(__file__).resolve().parent / "data"
TEST_URDF = DATA / "test_arm.urdf"
ROBOT_FILES = sorted(ROBOTS.glob("*.yaml"))
N_CONFIGS = 200
TOL = 1e-12


def _read(path: Path) -> dict:
    return yaml.safe_load(path.read_text(encoding="utf-8"))


def _dh_files() -> list[Path]:
    return [p for p in ROBOT_FILES if any(k in _read(p) for k in ("dh", "mdh"))]


def _random_q(limits: np.ndarray, rng: np.random.Generator, m: int = N_CONFIGS) -> np.ndarray:
    """(m, n) joint values drawn uniformly inside (n, 2) limits."""
    return rng.uniform(limits[:, 0], limits[:, 1], size=(m, len(limits)))


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    return exp_se3(np.concatenate([rng.uniform(-np.pi, np.pi, 3) / np.sqrt(3), rng.uniform(-0.5, 0.5, 3)]))


def _unit_axes(robot: Robot) -> bool:
    """True if every revolute joint has a unit ω and every prismatic joint a unit v."""
    tw = robot.twists
    rev = np.array([j.type == "revolute" for j in robot.joints])
    axes = np.where(rev[:, None], tw[:, :3], tw[:, 3:])
    return bool(np.allclose(np.linalg.norm(axes, axis=1), 1.0))


def _max_err(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.abs(np.asarray(A) - np.asarray(B)).max())


# ---- DH / MDH -> POE ---------------------------------------------------------------------------

@pytest.mark.parametrize("path", _dh_files(), ids=lambda p: p.stem)
def test_robot_file_dh_table_matches_dh_fk(path: Path) -> None:
    data = _read(path)
    convention = "dh" if "dh" in data else "mdh"
    kin = [{k: v for k, v in r.items() if k not in ("velocity", "effort")} for r in data[convention]]
    rows = [DHRow(**{**r, "limits": tuple(r["limits"])} if "limits" in r else r) for r in kin]
    T_base = pose_from_yaml(data["base"], "base", RobotFileError) if "base" in data else None
    T_tool = pose_from_yaml(data["tool"], "tool", RobotFileError) if "tool" in data else None
    robot = load_robot(path)
    assert robot.n_joints == len(rows)
    Q = _random_q(robot.limits, np.random.default_rng(0))
    T_ref = np.stack([dh_fk(rows, q, convention, T_base, T_tool) for q in Q])
    assert _max_err(robot.fk(Q), T_ref) < TOL


@pytest.mark.parametrize("convention", ["dh", "mdh"])
def test_random_dh_tables_match_dh_fk(convention: str) -> None:
    rng = np.random.default_rng(0)
    for n in (1, 3, 6, 7):
        types = rng.choice(["revolute", "prismatic"], size=n, p=[0.7, 0.3])
        types[n // 2] = "prismatic"  # every table has a prismatic row (the 1-row table is only one)
        rows = [DHRow(name=f"j{i + 1}", d=rng.uniform(-0.5, 0.5), theta=rng.uniform(-np.pi, np.pi),
                      a=rng.uniform(-0.5, 0.5), alpha=rng.uniform(-np.pi, np.pi), type=str(t),
                      limits=(-0.4, 0.6) if t == "prismatic" else (-np.pi, np.pi))
                for i, t in enumerate(types)]
        T_base, T_tool = _random_pose(rng), _random_pose(rng)
        robot = robot_from_dh(rows, convention, T_base_link0=T_base, T_flange_tool=T_tool)
        assert [j.type for j in robot.joints] == list(types)
        assert _unit_axes(robot)
        Q = _random_q(robot.limits, rng)
        T_ref = np.stack([dh_fk(rows, q, convention, T_base, T_tool) for q in Q])
        assert _max_err(robot.fk(Q), T_ref) < TOL
        assert _max_err(robot.fk(np.zeros(n)), robot.T_home) < TOL


# ---- URDF -> POE -------------------------------------------------------------------------------

@pytest.mark.parametrize(("base_link", "tool_link", "n"),
                         [("base_link", "tool0", 6), ("link2", "link6", 4), ("base_link", "link3b", 3)])
def test_urdf_matches_urdf_fk(base_link: str, tool_link: str, n: int) -> None:
    robot = robot_from_urdf(TEST_URDF, base_link, tool_link, name="test_arm")
    assert robot.n_joints == n
    assert _unit_axes(robot)
    Q = _random_q(robot.limits, np.random.default_rng(0))
    assert _max_err(robot.fk(Q), urdf_fk(TEST_URDF, base_link, tool_link, Q)) < TOL
    assert _max_err(robot.T_home, urdf_fk(TEST_URDF, base_link, tool_link, np.zeros(n))) < TOL


def test_urdf_joint_types_limits_and_axes() -> None:
    model = parse_urdf(TEST_URDF)
    robot = robot_from_urdf(model, "base_link", "tool0")
    assert robot.joint_names == ["j1", "j2", "j3", "j4", "j5", "j6"]
    assert [j.type for j in robot.joints] == ["revolute"] * 3 + ["prismatic"] + ["revolute"] * 2
    np.testing.assert_allclose(robot.limits[2], [-2 * np.pi, 2 * np.pi])  # continuous
    np.testing.assert_allclose(robot.limits[3], [0.0, 0.3])
    np.testing.assert_allclose(robot.twists[0], [0, 0, 1, 0, 0, 0], atol=1e-15)  # j1 through the origin
    np.testing.assert_allclose(robot.twists[3, :3], 0.0)  # prismatic: ω = 0
    np.testing.assert_allclose(model.joint_by_child["link5"].axis, [0, 1 / np.sqrt(2), 1 / np.sqrt(2)])
    np.testing.assert_allclose(model.joint_by_child["link6"].axis, [1, 0, 0])  # default axis
    assert "test_arm.urdf" in robot.source


def test_rpy_is_fixed_axis_roll_pitch_yaw() -> None:
    r, p, y = 0.3, -0.7, 1.1
    Rx = exp_se3(np.array([r, 0, 0, 0, 0, 0]))[:3, :3]
    Ry = exp_se3(np.array([0, p, 0, 0, 0, 0]))[:3, :3]
    Rz = exp_se3(np.array([0, 0, y, 0, 0, 0]))[:3, :3]
    np.testing.assert_allclose(rotation_from_rpy(np.array([r, p, y])), Rz @ Ry @ Rx, atol=1e-15)


def test_urdf_robot_file_entry() -> None:
    mapping = {"format": "fgcal-robot/1", "name": "arm", "source": "synthetic test arm",
               "urdf": "test_arm.urdf", "base_link": "base_link", "tool_link": "tool0"}
    robot = load_robot(mapping, base_dir=DATA)
    assert (robot.name, robot.source, robot.n_joints) == ("arm", "synthetic test arm", 6)
    assert _max_err(robot.T_home, robot_from_urdf(TEST_URDF, "base_link", "tool0").T_home) == 0.0


def test_abb_irb120_dh_file_matches_dimension_urdf() -> None:
    robot = load_robot(ROBOTS / "abb_irb120.yaml")
    Q = _random_q(robot.limits, np.random.default_rng(0))
    assert _max_err(robot.fk(Q), urdf_fk(DATA / "abb_irb120_dims.urdf", "base_link", "tool0", Q)) < TOL


# ---- shipped robot files -----------------------------------------------------------------------

@pytest.mark.parametrize("path", ROBOT_FILES, ids=lambda p: p.stem)
def test_every_robot_file_loads(path: Path) -> None:
    robot = load_robot(path)
    assert robot.source.strip(), f"{path.name} needs a non-empty 'source'"
    assert robot.n_joints >= 1
    assert _max_err(robot.fk(np.zeros(robot.n_joints)), robot.T_home) < TOL
    assert np.all(robot.limits[:, 0] < robot.limits[:, 1])


def test_expected_robot_files_are_shipped() -> None:
    names = {p.stem for p in ROBOT_FILES}
    assert {"ur10", "ur16e", "abb_irb120", "franka_panda"} <= names
    assert load_robot(ROBOTS / "franka_panda.yaml").n_joints == 7


def test_ur10_reach() -> None:
    reach = np.linalg.norm(load_robot(ROBOTS / "ur10.yaml").fk(np.zeros(6))[:3, 3])
    assert 1.2 <= reach <= 1.4


# ---- bad input ---------------------------------------------------------------------------------

def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


_MINI_URDF = """<robot name="mini">
  <link name="a"/><link name="b"/>
  <joint name="j" type="{type}">
    <parent link="a"/><child link="b"/>
    <origin xyz="{xyz}" rpy="0 0 0"/><axis xyz="{axis}"/>{limit}
  </joint>
</robot>"""


def _mini(tmp_path: Path, type: str = "revolute", xyz: str = "0 0 0.1", axis: str = "0 0 1",
          limit: str = '<limit lower="-1" upper="1"/>') -> Path:
    return _write(tmp_path, "mini.urdf", _MINI_URDF.format(type=type, xyz=xyz, axis=axis, limit=limit))


def test_mini_urdf_is_valid(tmp_path: Path) -> None:
    assert robot_from_urdf(_mini(tmp_path), "a", "b").n_joints == 1


def test_urdf_missing_file(tmp_path: Path) -> None:
    with pytest.raises(RobotFileError, match=r"nope\.urdf: URDF file not found"):
        robot_from_urdf(tmp_path / "nope.urdf", "a", "b")


def test_urdf_malformed_xml(tmp_path: Path) -> None:
    path = _write(tmp_path, "bad.urdf", "<robot name='x'><link name='a'></robot>")
    with pytest.raises(RobotFileError, match=r"bad\.urdf line 1 column \d+: not valid XML"):
        robot_from_urdf(path, "a", "b")


def test_urdf_root_must_be_robot(tmp_path: Path) -> None:
    path = _write(tmp_path, "root.urdf", "<model/>")
    with pytest.raises(RobotFileError, match=r"root\.urdf: .*must be <robot>"):
        parse_urdf(path)


def test_urdf_unknown_tool_link() -> None:
    with pytest.raises(RobotFileError, match=r"test_arm\.urdf: tool_link 'tool9' is not a link"):
        robot_from_urdf(TEST_URDF, "base_link", "tool9")


def test_urdf_no_chain() -> None:
    with pytest.raises(RobotFileError, match=r"test_arm\.urdf: no chain from 'link3' to 'camera_link'"):
        robot_from_urdf(TEST_URDF, "link3", "camera_link")


@pytest.mark.parametrize(("base_link", "tool_link", "message"),
                         [("link2", "stage", "joint 'stage_joint': type 'planar' is not supported"),
                          ("world", "tool0", "joint 'world_to_base': type 'floating' is not supported"),
                          ("tool0", "finger", "joint 'finger_joint': <mimic> joints are not supported")])
def test_urdf_unsupported_joints(base_link: str, tool_link: str, message: str) -> None:
    with pytest.raises(RobotFileError, match=re.escape(message)):
        robot_from_urdf(TEST_URDF, base_link, tool_link)


def test_urdf_unknown_joint_type(tmp_path: Path) -> None:
    message = r"mini\.urdf: joint 'j': type must be one of .* got 'spherical'"
    with pytest.raises(RobotFileError, match=message):
        robot_from_urdf(_mini(tmp_path, type="spherical"), "a", "b")


@pytest.mark.parametrize(("kwargs", "message"),
                         [({"xyz": "0 0"}, "joint 'j': <origin>: xyz=\"0 0\": expected 3 finite numbers"),
                          ({"xyz": "0 0 x"}, "joint 'j': <origin>: xyz=\"0 0 x\" is not 3 numbers"),
                          ({"axis": "0 0 0"}, "joint 'j': <axis xyz> must be a non-zero direction"),
                          ({"limit": ""}, "joint 'j': a revolute joint needs <limit"),
                          ({"limit": '<limit lower="1" upper="-1"/>'},
                           "joint 'j': <limit> needs lower < upper")])
def test_urdf_bad_joint_values(tmp_path: Path, kwargs: dict, message: str) -> None:
    with pytest.raises(RobotFileError, match=re.escape(message)):
        robot_from_urdf(_mini(tmp_path, **kwargs), "a", "b")


def test_urdf_fixed_only_chain_has_no_joint(tmp_path: Path) -> None:
    with pytest.raises(RobotFileError, match=r"has no movable joint"):
        robot_from_urdf(_mini(tmp_path, type="fixed", limit=""), "a", "b")


def _dh_file(tmp_path: Path, rows: object) -> Path:
    text = yaml.safe_dump({"format": "fgcal-robot/1", "name": "bad", "source": "test", "dh": rows})
    return _write(tmp_path, "bad_dh.yaml", text)


def test_dh_row_unknown_key(tmp_path: Path) -> None:
    path = _dh_file(tmp_path, [{"name": "j1", "d": 0.1, "offset": 0.2}])
    with pytest.raises(RobotFileError, match=r"bad_dh\.yaml: dh\[0\]: unknown key 'offset'; allowed keys: a, alpha, "
                                             r"d, effort, limits, name"):
        load_robot(path)


def test_dh_row_non_numeric_value(tmp_path: Path) -> None:
    path = _dh_file(tmp_path, [{"name": "j1", "d": 0.1}, {"name": "j2", "alpha": "pi/2"}])
    with pytest.raises(RobotFileError, match=r"bad_dh\.yaml: dh\[1\]\.alpha: expected numbers"):
        load_robot(path)


def test_dh_rows_empty(tmp_path: Path) -> None:
    with pytest.raises(RobotFileError, match=r"bad_dh\.yaml: dh: expected a non-empty list of rows"):
        load_robot(_dh_file(tmp_path, []))
