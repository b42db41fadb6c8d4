"""Exports (fgcal.io.export): every format read back, FK round trips, approximations named, bad inputs, CLI."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from fgcal import load_robot
from fgcal.cli.main import main
from fgcal.errors import RobotFileError
from fgcal.io.export import ExportError
from fgcal.io.export.dh_table import write_dh_table
from fgcal.io.export.json_result import read_result_json, write_result_json
from fgcal.io.export.ros_tf import read_static_transform, write_static_transform
from fgcal.io.export.ur_kinematics import read_ur_kinematics, robot_from_ur_kinematics, write_ur_kinematics
from fgcal.io.export.urdf_writer import UR_BASE_LINK_BASE, write_urdf
from fgcal.io.urdf import parse_urdf, robot_from_urdf, urdf_fk
from fgcal.kinematics.dh import DHRow, robot_from_dh
from fgcal.kinematics.dh_fit import fit_dh
from fgcal.kinematics.lie import exp_se3
from fgcal.sim.robots import perturb_robot, random_configurations

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ROOT / "configs" / "robots"
TEST_URDF = Path(__file__).resolve().parent / "data" / "test_arm.urdf"
TOL_M = 1e-9


def _robot(name: str):
    return load_robot(ROBOTS / f"{name}.yaml")


def _perturbed(robot, seed: int = 0):
    return perturb_robot(robot, np.random.default_rng(seed), sigma_home_rad=1e-3, sigma_home_m=1e-3)


def _free_poe(robot):
    """A calibrated-like free POE robot: a joint gain and a screw pitch (no URDF / DH / UR file holds them)."""
    tw = robot.twists.copy()
    tw[1] *= 1.0005
    tw[2, 3:] += 1e-4 * tw[2, :3]
    return robot.with_twists(tw)


def _max_dp(T1, T2) -> float:
    return float(np.abs(np.asarray(T1) - np.asarray(T2)).max())


@pytest.fixture(scope="module")
def arm():
    return robot_from_urdf(TEST_URDF, "base_link", "tool0", name="arm")


# ---- URDF ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["ur10", "franka_panda", "abb_irb120"])
def test_fresh_urdf_round_trip(tmp_path, name, rng):
    robot = _perturbed(_robot(name))
    rep = write_urdf(robot, tmp_path / "r.urdf")
    assert rep.exact and rep.residual.position_max_mm < 1e-6
    Q = random_configurations(robot, 200, rng)
    T_bl = UR_BASE_LINK_BASE if name.startswith("ur") else np.eye(4)     # ur_description: base_link = base turned pi
    assert _max_dp(urdf_fk(tmp_path / "r.urdf", "base_link", "tool0", Q), T_bl @ robot.fk(Q)) <= TOL_M
    back = robot_from_urdf(tmp_path / "r.urdf", "base_link", "tool0")
    assert np.allclose(back.limits, robot.limits)
    assert [j.velocity for j in back.joints] == [j.velocity for j in robot.joints]        # from the robot file
    assert all(j.velocity > 0 for j in back.joints)


def test_fresh_urdf_uses_ur_names(tmp_path):
    write_urdf(_robot("ur10"), tmp_path / "ur.urdf")
    model = parse_urdf(tmp_path / "ur.urdf")
    joints = sorted(j.name for j in model.joint_by_child.values() if j.movable)
    assert joints == sorted(["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
                             "wrist_2_joint", "wrist_3_joint"])
    assert {"shoulder_link", "wrist_3_link", "tool0"} <= model.links


def test_edited_urdf_keeps_everything_but_the_chain_origins(tmp_path, arm, rng):
    robot = _perturbed(arm)
    rep = write_urdf(robot, tmp_path / "cal.urdf", source=TEST_URDF)
    assert rep.exact
    Q = random_configurations(robot, 200, rng)
    assert _max_dp(urdf_fk(tmp_path / "cal.urdf", "base_link", "tool0", Q), robot.fk(Q)) <= TOL_M
    old, new = ET.parse(TEST_URDF).getroot(), ET.parse(tmp_path / "cal.urdf").getroot()
    assert [el.attrib for el in old.iter("link")] == [el.attrib for el in new.iter("link")]
    changed = set()
    for jo, jn in zip(old.iter("joint"), new.iter("joint"), strict=True):
        assert jo.get("name") == jn.get("name") and jo.get("type") == jn.get("type")
        for tag in ("parent", "child", "axis", "limit", "mimic"):
            a, b = jo.find(tag), jn.find(tag)
            assert (a is None and b is None) or a.attrib == b.attrib, (jo.get("name"), tag)
        if (jo.find("origin") is None) != (jn.find("origin") is None) or (
                jo.find("origin") is not None and jo.find("origin").attrib != jn.find("origin").attrib):
            changed.add(jo.get("name"))
    chain = {"j1", "j2", "j3", "j4", "j5", "j6", "flange"}
    assert changed <= chain and len(changed) >= 6                 # off-chain joints untouched
    assert "Synthetic 6-axis arm" in (tmp_path / "cal.urdf").read_text()  # comments kept


def _ur_description_like_urdf(path: Path) -> Path:
    """A flattened URDF with ur_description's frames (base_link, base_link_inertia and base turned by pi about
    z, wrist_3_link -> flange -> tool0) and its UR10 default kinematics segments."""
    segs = [(0, 0, 0.1273, 0, 0, 0), (0, 0, 0, np.pi / 2, 0, 0), (-0.612, 0, 0, 0, 0, 0),
            (-0.5723, 0, 0.163941, 0, 0, 0), (0, -0.1157, 0, np.pi / 2, 0, 0), (0, 0.0922, 0, np.pi / 2, np.pi, np.pi)]
    links = ["base_link_inertia", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
             "wrist_3_link"]
    names = ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"]

    def fixed(name, parent, child, rpy):
        return (f'<joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
                f'<origin xyz="0 0 0" rpy="{rpy}"/></joint>')
    out = ['<?xml version="1.0"?>', '<robot name="ur10">']
    out += [f'<link name="{n}"><visual><geometry><mesh filename="package://ur_description/meshes/{n}.dae"/>'
            "</geometry></visual></link>" for n in ["base_link", "base", "flange", "tool0", *links]]
    out.append(fixed("base_link-base_link_inertia", "base_link", "base_link_inertia", f"0 0 {np.pi}"))
    for i, (n, v) in enumerate(zip(names, segs, strict=True)):
        out.append(f'<joint name="{n}_joint" type="revolute"><parent link="{links[i]}"/><child link="{links[i + 1]}"/>'
                   f'<origin xyz="{v[0]} {v[1]} {v[2]}" rpy="{v[3]} {v[4]} {v[5]}"/><axis xyz="0 0 1"/>'
                   '<limit lower="-6.283185307179586" upper="6.283185307179586" effort="330" velocity="2.094"/>'
                   "</joint>")
    out.append(fixed("base_link-base_fixed_joint", "base_link", "base", f"0 0 {np.pi}"))
    out.append(fixed("wrist_3-flange", "wrist_3_link", "flange", f"0 {-np.pi / 2} {-np.pi / 2}"))
    out.append(fixed("flange-tool0", "flange", "tool0", f"{np.pi / 2} 0 {np.pi / 2}"))
    path.write_text("\n".join([*out, "</robot>", ""]))
    return path


def test_edit_a_ur_description_urdf(tmp_path, rng):
    src = _ur_description_like_urdf(tmp_path / "ur10.urdf")
    nominal = _robot("ur10")
    T_baselink_base = np.diag([-1.0, -1.0, 1.0, 1.0])           # base = base_link turned by pi about z
    Q = random_configurations(nominal, 100, rng)
    assert _max_dp(urdf_fk(src, "base_link", "tool0", Q), T_baselink_base @ nominal.fk(Q)) < 1e-12
    robot = _perturbed(nominal)
    rep = write_urdf(robot, tmp_path / "cal.urdf", source=src, base_link="base_link", tool_link="tool0",
                     robot_base_link="base")
    assert rep.exact
    assert _max_dp(urdf_fk(tmp_path / "cal.urdf", "base_link", "tool0", Q), T_baselink_base @ robot.fk(Q)) <= TOL_M
    assert "package://ur_description/meshes/wrist_3_link.dae" in (tmp_path / "cal.urdf").read_text()


def test_edited_urdf_bad_sources(tmp_path, arm):
    with pytest.raises(ExportError, match="has 6 movable joints, the robot 'franka_panda' has 7"):
        write_urdf(_robot("franka_panda"), tmp_path / "x.urdf", source=TEST_URDF)
    with pytest.raises(ExportError, match="joint 'j4' is prismatic, robot joint 'wrist_1' is revolute"):
        write_urdf(_robot("ur10"), tmp_path / "x.urdf", source=TEST_URDF)
    flipped = arm.with_twists(arm.twists * np.where(np.arange(6) == 0, -1.0, 1.0)[:, None])
    with pytest.raises(ExportError, match="joint 'j1': the calibrated axis of 'j1' is 180.0 deg from the URDF's"):
        write_urdf(flipped, tmp_path / "x.urdf", source=TEST_URDF)
    with pytest.raises(ExportError, match="hangs below movable joint"):
        write_urdf(arm, tmp_path / "x.urdf", source=TEST_URDF, robot_base_link="link2")
    with pytest.raises(RobotFileError, match="URDF file not found"):
        write_urdf(arm, tmp_path / "x.urdf", source=tmp_path / "missing.urdf")
    assert not (tmp_path / "x.urdf").exists()


def test_free_poe_robot_needs_approximate(tmp_path, rng):
    robot = _free_poe(_robot("ur10"))
    with pytest.raises(ExportError, match=r"gain ‖ω‖ = 1.0005 dropped.*pass approximate=True"):
        write_urdf(robot, tmp_path / "r.urdf")
    assert not (tmp_path / "r.urdf").exists()
    rep = write_urdf(robot, tmp_path / "r.urdf", approximate=True)
    assert not rep.exact and rep.residual.position_max_mm > 0.1
    assert any("screw pitch" in n for n in rep.notes)
    Q = random_configurations(robot, 300, np.random.default_rng(0))
    measured = np.linalg.norm(urdf_fk(tmp_path / "r.urdf", "base_link", "tool0", Q)[:, :3, 3]
                              - (UR_BASE_LINK_BASE @ robot.fk(Q))[:, :3, 3], axis=1).max() * 1e3
    assert measured <= rep.residual.position_max_mm * 1.5          # the stored residual is the real one
    assert "APPROXIMATION" in (tmp_path / "r.urdf").read_text()


def test_compliance_is_named_not_dropped(tmp_path):
    gravity = pytest.importorskip("fgcal.kinematics.gravity")
    robot = _robot("ur10")
    if "compliance" not in robot.__dataclass_fields__:
        pytest.skip("Robot has no compliance field yet")
    rng = np.random.default_rng(0)
    mm = gravity.MassModel(masses_kg=np.full(6, 5.0), coms_home_m=rng.uniform(-0.5, 0.5, (6, 3)),
                           twists=robot.twists, T_home=robot.T_home)
    loaded = replace(robot, compliance=np.r_[0, 2e-5, 2e-5, 0, 0, 0], mass_model=mm)
    with pytest.raises(ExportError, match="gravity compliance dropped"):
        write_urdf(loaded, tmp_path / "r.urdf")
    assert any("gravity compliance" in n for n in fit_dh(loaded, "dh", refine=False).notes)


# ---- DH / MDH ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("convention", ["dh", "mdh"])
@pytest.mark.parametrize("name", ["ur10", "franka_panda", "abb_irb120", "arm"])
def test_dh_fit_is_exact_for_dh_models(tmp_path, name, convention, arm, rng):
    # DH-expressible models (unit zero-pitch twists); UR10's and the IRB 120's parallel axes stay parallel here
    # (perturbed, they give offsets of metres: refused, tests/test_deploy_exports.py)
    robot = {"arm": arm, "franka_panda": _perturbed(_robot("franka_panda"))}.get(name) or _robot(name)
    rep, fit = write_dh_table(robot, tmp_path / "t.yaml", convention=convention)
    assert rep.exact and fit.position_max_m <= TOL_M and not fit.refined
    Q = random_configurations(robot, 200, rng)
    assert _max_dp(load_robot(tmp_path / "t.yaml").fk(Q), robot.fk(Q)) <= TOL_M
    assert convention in yaml.safe_load((tmp_path / "t.yaml").read_text())


def test_dh_fit_recovers_a_dh_table():
    rows = [DHRow("j1", d=0.3, a=0.05, alpha=np.pi / 2), DHRow("j2", a=0.4, theta=0.2), DHRow("j3", a=0.35),
            DHRow("j4", d=0.2, alpha=np.pi / 2), DHRow("j5", d=0.1, alpha=-np.pi / 2), DHRow("j6", d=0.08)]
    robot = robot_from_dh(rows, "dh")
    fit = fit_dh(robot, "dh")
    assert fit.position_max_m < 1e-12 and np.allclose(fit.T_base_link0, np.eye(4)) and np.allclose(
        fit.T_flange_tool, np.eye(4), atol=1e-12)
    for r, f in zip(rows, fit.rows, strict=True):      # the same numbers up to DH's sign conventions
        assert np.isclose(abs(r.d), abs(f.d)) and np.isclose(abs(r.a), abs(f.a))


def test_dh_fit_gives_back_urs_published_table():
    data = yaml.safe_load((ROBOTS / "ur10.yaml").read_text())
    fit = fit_dh(_robot("ur10"), "dh")
    got = np.array([[r.d, r.theta, r.a, r.alpha] for r in fit.rows])
    want = np.array([[r["d"], r["theta"], r["a"], r["alpha"]] for r in data["dh"]])
    assert np.abs(got - want).max() < 1e-12 and np.allclose(fit.T_flange_tool, np.eye(4), atol=1e-12)


def test_dh_fit_of_a_free_poe_robot_reports_its_residual(tmp_path):
    robot = _free_poe(_robot("ur10"))
    Q = random_configurations(robot, 60, np.random.default_rng(3))
    with pytest.raises(ExportError, match="gain"):
        write_dh_table(robot, tmp_path / "t.yaml", sample=Q)
    rep, fit = write_dh_table(robot, tmp_path / "t.yaml", approximate=True, sample=Q)
    assert fit.refined and not rep.exact
    assert 0.1 < rep.residual.position_max_mm < 10                 # measured, stored, not hidden
    assert abs(rep.residual.position_max_mm - fit.position_max_m * 1e3) < 1e-6
    assert "(APPROXIMATION)" in (tmp_path / "t.yaml").read_text().split("format:")[0]


def test_dh_parallel_tolerance_keeps_offsets_small(tmp_path):
    robot = _perturbed(_robot("ur10"))
    exact = fit_dh(robot, "dh")
    assert any("ill-conditioned" in n for n in exact.notes)        # near-parallel UR axes: huge d
    loose = fit_dh(robot, "dh", parallel_tol_rad=np.radians(1))
    assert max(abs(r.d) for r in loose.rows) < 1.0 and loose.position_max_m > 1e-4


# ---- UR kinematics -------------------------------------------------------------------------------------

def _perturbed_ur_dh(seed: int = 0):
    data = yaml.safe_load((ROBOTS / "ur10.yaml").read_text())
    r = np.random.default_rng(seed)
    last = len(data["dh"]) - 1          # a6 = alpha6 = 0: the flange stays on the last axis, as in UR's tables
    rows = [DHRow(row["name"], d=row["d"] + r.normal(0, 1e-3), theta=r.normal(0, 1e-3),
                  a=row["a"] + (i < last) * r.normal(0, 1e-3), alpha=row["alpha"] + (i < last) * r.normal(0, 1e-3),
                  limits=tuple(row["limits"])) for i, row in enumerate(data["dh"])]
    rated = load_robot(ROBOTS / "ur10.yaml").joints                 # velocity / effort as the robot file has them
    robot = robot_from_dh(rows, "dh", name="ur10-cal")
    return replace(robot, joints=tuple(replace(j, velocity=r.velocity, effort=r.effort)
                                       for j, r in zip(robot.joints, rated, strict=True)))


def test_ur_kinematics_round_trip_for_dh_models(tmp_path, rng):
    for robot in (_robot("ur10"), _perturbed_ur_dh()):
        rep = write_ur_kinematics(robot, tmp_path / "k.yaml")
        assert rep.exact
        data = yaml.safe_load((tmp_path / "k.yaml").read_text())
        assert list(data["kinematics"]) == ["shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3",
                                            "hash"]
        assert set(data["kinematics"]["wrist_2"]) == {"x", "y", "z", "roll", "pitch", "yaw"}
        Q = random_configurations(robot, 200, rng)
        assert _max_dp(robot_from_ur_kinematics(tmp_path / "k.yaml").fk(Q), robot.fk(Q)) <= TOL_M


def test_ur_kinematics_reads_the_ur_description_layout(tmp_path, rng):
    # segments in ur_description's own convention (d in the joint's segment, a in the next): the UR10 DH
    text = """kinematics:
  shoulder: {x: 0, y: 0, z: 0.1273, roll: 0, pitch: 0, yaw: 0}
  upper_arm: {x: 0, y: 0, z: 0, roll: 1.570796326794897, pitch: 0, yaw: 0}
  forearm: {x: -0.612, y: 0, z: 0, roll: 0, pitch: 0, yaw: 0}
  wrist_1: {x: -0.5723, y: 0, z: 0.163941, roll: 0, pitch: 0, yaw: 0}
  wrist_2: {x: 0, y: -0.1157, z: 0, roll: 1.570796326794897, pitch: 0, yaw: 0}
  wrist_3: {x: 0, y: 0.0922, z: 0, roll: 1.570796326794897, pitch: 3.141592653589793, yaw: 3.141592653589793}
  hash: calib_0
"""
    (tmp_path / "k.yaml").write_text(text)
    robot = _robot("ur10")
    Q = random_configurations(robot, 100, rng)
    assert _max_dp(robot_from_ur_kinematics(tmp_path / "k.yaml").fk(Q), robot.fk(Q)) < 1e-9


def test_ur_kinematics_splits_the_numbers_as_ur_does(tmp_path):
    # ur_description's config/ur10/default_kinematics.yaml: shoulder z = d1, forearm x = a2, wrist_1 x = a3 and
    # z = d4, wrist_2 y = -d5, wrist_3 y = d6 (its rpy triples may differ but give the same rotations)
    write_ur_kinematics(_robot("ur10"), tmp_path / "k.yaml")
    seg = read_ur_kinematics(tmp_path / "k.yaml")
    want = [(0, 0, 0.1273), (0, 0, 0), (-0.612, 0, 0), (-0.5723, 0, 0.163941), (0, -0.1157, 0), (0, 0.0922, 0)]
    assert np.abs(seg[:, :3, 3] - np.array(want)).max() < 1e-12


def test_ur_kinematics_tool_off_axis_is_an_approximation(tmp_path):
    robot = _perturbed(_robot("ur10"))
    with pytest.raises(ExportError, match="tool0 is not on the last axis"):
        write_ur_kinematics(robot, tmp_path / "k.yaml")
    rep = write_ur_kinematics(robot, tmp_path / "k.yaml", approximate=True)
    assert not rep.exact and "rotation vector" in rep.notes[-1]
    with pytest.raises(ExportError, match="needs 6 revolute joints"):
        write_ur_kinematics(_robot("franka_panda"), tmp_path / "k2.yaml")


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.pop("kinematics"), "expected a mapping with key 'kinematics'"),
    (lambda d: d["kinematics"].pop("forearm"), r"kinematics.forearm: missing"),
    (lambda d: d["kinematics"]["wrist_1"].pop("yaw"), r"kinematics.wrist_1.yaw: missing"),
    (lambda d: d["kinematics"]["wrist_2"].update(x=float("nan")), r"kinematics.wrist_2.x: expected a finite number"),
    (lambda d: d["kinematics"]["shoulder"].update(z="abc"), r"kinematics.shoulder.z: expected a finite number"),
])
def test_ur_kinematics_bad_files(tmp_path, edit, match):
    write_ur_kinematics(_robot("ur10"), tmp_path / "k.yaml")
    data = yaml.safe_load((tmp_path / "k.yaml").read_text())
    edit(data)
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(RobotFileError, match=match):
        read_ur_kinematics(tmp_path / "bad.yaml")


# ---- ROS static transform, JSON ------------------------------------------------------------------------

def test_static_transform_round_trip_and_bad_files(tmp_path, rng):
    T = exp_se3(rng.normal(0, 0.5, 6))
    write_static_transform(T, tmp_path / "tf.yaml", "base", "camera_optical_frame")
    data = yaml.safe_load((tmp_path / "tf.yaml").read_text())
    assert list(data["transform"]["rotation"]) == ["x", "y", "z", "w"]
    T2, parent, child = read_static_transform(tmp_path / "tf.yaml")
    assert parent == "base" and child == "camera_optical_frame" and _max_dp(T, T2) < 1e-12
    cases = [(lambda d: d.pop("child_frame_id"), "child_frame_id: missing"),
             (lambda d: d["transform"]["rotation"].update(w=3.0), "quaternion norm"),
             (lambda d: d["transform"]["translation"].update(y=float("inf")), r"translation.y: expected a finite"),
             (lambda d: d.pop("transform"), "transform: missing")]
    for edit, match in cases:
        bad = yaml.safe_load((tmp_path / "tf.yaml").read_text())
        edit(bad)
        (tmp_path / "bad.yaml").write_text(yaml.safe_dump(bad))
        with pytest.raises(ExportError, match=match):
            read_static_transform(tmp_path / "bad.yaml")


def test_json_round_trip_and_bad_files(tmp_path, rng):
    robot = _free_poe(_perturbed(_robot("ur10")))                 # POE is exact for any robot
    T = exp_se3(rng.normal(0, 0.3, 6))
    cal = {"transforms": {"T_base_cam": {"matrix": T.tolist()}}, "metrics": {"x": None}}
    rep = write_result_json(robot, cal, tmp_path / "r.json")
    assert rep.exact
    back, transforms, cal2 = read_result_json(tmp_path / "r.json")
    Q = random_configurations(robot, 200, rng)
    assert _max_dp(back.fk(Q), robot.fk(Q)) == 0.0 and _max_dp(transforms["T_base_cam"], T) == 0.0
    with pytest.raises(ExportError, match="not plain JSON"):
        write_result_json(robot, {"x": float("nan")}, tmp_path / "nan.json")
    (tmp_path / "bad.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(ExportError, match="not an fgcal export"):
        read_result_json(tmp_path / "bad.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ExportError, match="not a readable JSON"):
        read_result_json(tmp_path / "bad.json")


# ---- CLI -----------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def result_dir(tmp_path_factory):
    from fgcal.records.result import CalibrationResult
    from fgcal.vision.camera import Camera

    folder = tmp_path_factory.mktemp("exp") / "result"
    cam = Camera(1280, 720, 900.0, 901.0, 640.5, 360.5, np.array([-0.1, 0.02, 1e-4, 2e-4, 0.0]))
    CalibrationResult(method="graph", setup="eye-to-hand", robot=_perturbed_ur_dh(), robot_nominal=None,
                      converged=True, status="converged", camera=cam, metrics={"rms": float("nan")},
                      transforms={"T_base_cam": exp_se3(np.r_[0.1, 0.2, 0.3, 1.0, 0.5, 1.2]),
                                  "T_tool_target": np.eye(4)}).save(folder)
    return folder


def test_cli_export_all(tmp_path, result_dir, capsys):
    out = tmp_path / "export"
    assert main(["export", str(result_dir), "--format", "all", "--out", str(out),
                 "--frame-id", "cam=camera_color_optical_frame"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"result.json", "robot.urdf", "robot_dh.yaml", "robot_mdh.yaml", "ur_kinematics.yaml", "hand_eye_tf.yaml",
            "camera_info.yaml", "camera_opencv.yaml", "export_report.yaml"} <= names
    report = yaml.safe_load((out / "export_report.yaml").read_text())
    assert report["skipped"] == {} and all(r["exact"] for r in report["written"])
    _, parent, child = read_static_transform(out / "hand_eye_tf.yaml")
    assert (parent, child) == ("base", "camera_color_optical_frame")
    assert "exact" in capsys.readouterr().out


def test_cli_export_residual_over_a_dataset_sample(tmp_path, result_dir, capsys):
    q = [",".join(f"{0.1 * i + 0.05 * k:.3f}" for k in range(6)) for i in range(7)]
    rows = ["image,split,q1,q2,q3,q4,q5,q6"] + [f"img{i}.png,calibration,{qi}" for i, qi in enumerate(q)]
    (tmp_path / "samples.csv").write_text("\n".join(rows) + "\n")
    out = tmp_path / "r.urdf"
    assert main(["export", str(result_dir), "--format", "urdf", "--sample", str(tmp_path / "samples.csv"),
                 "--out", str(out)]) == 0
    assert "over 7 configurations" in capsys.readouterr().out
    assert main(["export", str(result_dir), "--format", "json", "--sample", str(tmp_path / "samples.csv"),
                 "--out", str(tmp_path / "r.json")]) == 0
    assert "over 7 configurations" in capsys.readouterr().out           # JSON ignored --sample before
    assert main(["export", str(result_dir), "--format", "tf", "--sample", str(tmp_path / "samples.csv"),
                 "--out", str(tmp_path / "tf.yaml")]) == 1
    assert "--sample checks a robot model's FK; the tf export writes no robot" in capsys.readouterr().err
    (tmp_path / "samples.csv").write_text("image,q1,q2,q3,q4,q5,q6\na.png,0,0,x,0,0,0\n")
    assert main(["export", str(result_dir), "--format", "urdf", "--sample", str(tmp_path / "samples.csv"),
                 "--out", str(tmp_path / "r2.urdf")]) == 1
    assert "row 1 column 'q3': 'x' is not a number" in capsys.readouterr().err


def test_cli_export_errors(tmp_path, result_dir, capsys):
    out = str(tmp_path / "x.yaml")
    assert main(["export", str(result_dir), "--format", "tf", "--transform", "T_base_nothing", "--out", out]) == 1
    assert "no transform T_base_nothing" in capsys.readouterr().err
    assert main(["export", str(result_dir), "--format", "tf", "--frame-id", "cam", "--out", out]) == 1
    assert "expected FRAME=ID" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "nothing"), "--format", "json", "--out", out]) == 1
    assert "result folder not found" in capsys.readouterr().err
