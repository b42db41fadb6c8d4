"""Tool poses in robot-controller formats (dataset.yaml tool_poses:): conversions, declaration, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import fgcal
from fgcal.errors import DatasetError
from fgcal.io.pose_formats import (
    FORMATS,
    ToolPoseFormat,
    columns_from_tool_poses,
    parse_tool_pose_format,
    tool_poses_from_columns,
)
from fgcal.kinematics.lie import exp_se3
from tests.test_handeye_only import make_dataset, pose_error


def _random_poses(rng, m=20):
    return exp_se3(np.c_[rng.normal(0, 1.0, (m, 3)), rng.normal(0, 0.5, (m, 3))])


@pytest.mark.parametrize("fmt", sorted(FORMATS))
@pytest.mark.parametrize("units", ["m", "mm"])
@pytest.mark.parametrize("frame", ["T_base_tool", "T_tool_base"])
def test_round_trip(fmt, units, frame):
    rng = np.random.default_rng(1)
    T = _random_poses(rng)
    f = ToolPoseFormat(fmt, units, frame)
    cols = columns_from_tool_poses(f, T)
    assert cols.shape == (20, len(f.columns))
    np.testing.assert_allclose(tool_poses_from_columns(f, cols), T, atol=1e-10)


def test_conventions_against_scipy():
    rng = np.random.default_rng(2)
    angles = rng.uniform(-170, 170, (10, 3)) * [1, 0.5, 1]        # B / P within ±85°
    xyz = rng.uniform(-500, 500, (10, 3))
    # KUKA A B C: intrinsic z-y'-x''
    T = tool_poses_from_columns(ToolPoseFormat("kuka_abc", "mm"), np.c_[xyz, angles])
    np.testing.assert_allclose(T[:, :3, :3], Rotation.from_euler("ZYX", angles, degrees=True).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(T[:, :3, 3], xyz * 1e-3)
    # Fanuc W P R: fixed x, y, z
    T = tool_poses_from_columns(ToolPoseFormat("fanuc_wpr"), np.c_[xyz, angles])
    np.testing.assert_allclose(T[:, :3, :3], Rotation.from_euler("xyz", angles, degrees=True).as_matrix(), atol=1e-12)
    # UR rotation vector [rad]
    rv = rng.normal(0, 1, (10, 3))
    T = tool_poses_from_columns(ToolPoseFormat("ur_rotvec"), np.c_[xyz, rv])
    np.testing.assert_allclose(T[:, :3, :3], Rotation.from_rotvec(rv).as_matrix(), atol=1e-12)
    # ABB q1..q4 = w x y z (scipy: x y z w)
    q = Rotation.random(10, random_state=3).as_quat()
    T = tool_poses_from_columns(ToolPoseFormat("abb_quat"), np.c_[xyz, q[:, [3, 0, 1, 2]]])
    np.testing.assert_allclose(T[:, :3, :3], Rotation.from_quat(q).as_matrix(), atol=1e-12)
    # quat_xyzw = scipy's (and ROS's) scalar-last order, columns qx qy qz qw
    f = ToolPoseFormat("quat_xyzw")
    assert f.columns == ("x", "y", "z", "qx", "qy", "qz", "qw")
    T = tool_poses_from_columns(f, np.c_[xyz, q])
    np.testing.assert_allclose(T[:, :3, :3], Rotation.from_quat(q).as_matrix(), atol=1e-12)
    back = columns_from_tool_poses(f, T)[:, 3:]
    np.testing.assert_allclose(np.abs(np.sum(back * q, axis=1)), 1.0)   # the same x y z w quaternion (up to sign)


def _rewrite_samples(root, f: ToolPoseFormat):
    """Rewrite samples.csv of a dataset (tool poses in fgcal's default format) into format ``f``."""
    ds = fgcal.load_dataset(root)
    cols = columns_from_tool_poses(f, ds.samples.T_base_tool)
    lines = [",".join(["image", "pose_id", "split", *f.columns])]
    for k in range(len(ds.samples)):
        lines.append(",".join([ds.samples.image[k], str(ds.samples.pose_id[k]), ds.samples.split[k],
                               *(repr(float(v)) for v in cols[k])]))
    (root / "samples.csv").write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("fmt", ["ur_rotvec", "kuka_abc"])
def test_declared_format_is_converted_on_load(tmp_path, fmt):
    f = ToolPoseFormat(fmt, "mm", "T_tool_base")
    root, truth = make_dataset(tmp_path / "ds", "eye-in-hand")
    _rewrite_samples(root, f)
    with (root / "dataset.yaml").open("a") as fh:
        fh.write(f"tool_poses: {{format: {fmt}, units: mm, frame: T_tool_base}}\n")
    text = (root / "samples.csv").read_text()
    assert "qw" not in text.splitlines()[0]
    res = fgcal.solve(fgcal.load_dataset(root), "staged")
    for name, T in truth.items():
        dp, da = pose_error(res.transforms[name], T)
        assert dp < 3.0 and da < 0.3
    # without the declaration the same file is an error naming the missing columns
    (root / "dataset.yaml").write_text((root / "dataset.yaml").read_text().replace("tool_poses:", "# tool_poses:"))
    with pytest.raises(DatasetError, match="tool-pose columns"):
        fgcal.load_dataset(root)


def test_bad_declarations(tmp_path):
    with pytest.raises(DatasetError, match=r"tool_poses.format: expected one of"):
        parse_tool_pose_format({"format": "yaskawa"}, "dataset.yaml: tool_poses")
    with pytest.raises(DatasetError,
                       match=r"tool_poses: unknown key 'unit' \(did you mean 'units'\?\); "
                             r"allowed keys: angles, format, frame, units"):
        parse_tool_pose_format({"unit": "mm"}, "dataset.yaml: tool_poses")
    with pytest.raises(DatasetError, match=r"tool_poses.units: expected one of \['m', 'mm'\]"):
        parse_tool_pose_format({"units": "inch"}, "dataset.yaml: tool_poses")
    with pytest.raises(DatasetError, match=r"tool_poses.frame"):
        parse_tool_pose_format({"frame": "T_cam_tool"}, "dataset.yaml: tool_poses")
    root, _ = make_dataset(tmp_path / "ds", "eye-in-hand", m=6, yaml_extra={"tool_poses": {"format": "fanuc_wpr"}})
    with pytest.raises(DatasetError, match=r"declares tool_poses format 'fanuc_wpr', which needs the column\(s\) "
                                           r"\['w', 'p', 'r'\]"):
        fgcal.load_dataset(root)
    f = ToolPoseFormat("abb_quat")
    with pytest.raises(DatasetError, match=r"line 7: quaternion \(q1, q2, q3, q4\) has norm 2"):
        tool_poses_from_columns(f, np.array([[0, 0, 0, 2.0, 0, 0, 0]]), np.array([7]))


def test_angles_in_the_wrong_unit_are_refused():
    rng = np.random.default_rng(4)
    T = _random_poses(rng)
    rad = columns_from_tool_poses(ToolPoseFormat("kuka_abc", angles="rad"), T)
    assert np.abs(rad[:, 3:]).max() <= np.pi
    # radians read as KUKA's degrees: refused, and the message says how to declare them
    with pytest.raises(DatasetError, match=r"samples.csv: every a b c value lies within ±π .* look like radians, "
                                           r"but kuka_abc angles are degrees; declare tool_poses: \{angles: rad\}"):
        tool_poses_from_columns(ToolPoseFormat("kuka_abc"), rad)
    np.testing.assert_allclose(tool_poses_from_columns(ToolPoseFormat("kuka_abc", angles="rad"), rad), T, atol=1e-10)
    # radians printed with 3 decimals: 180 deg reads 3.142, just past pi
    printed = np.c_[np.zeros((3, 3)), [[3.142, 0.2, -1.1], [-3.142, 0.5, 0.9], [1.571, -0.4, 0.0]]]
    with pytest.raises(DatasetError, match="look like radians"):
        tool_poses_from_columns(ToolPoseFormat("kuka_abc"), printed)
    # really degrees, all within ±3 deg: accepted once declared
    small = np.c_[np.zeros((3, 3)), [[0.5, -2.0, 3.0], [1.0, 0.0, -3.0], [0.0, 1.0, 0.0]]]
    with pytest.raises(DatasetError, match="look like radians"):
        tool_poses_from_columns(ToolPoseFormat("fanuc_wpr"), small)
    assert tool_poses_from_columns(ToolPoseFormat("fanuc_wpr", angles="deg"), small).shape == (3, 4, 4)
    # degrees declared as radians, and a UR rotation vector in degrees
    deg = columns_from_tool_poses(ToolPoseFormat("fanuc_wpr"), T)
    with pytest.raises(DatasetError, match=r"line 7: w p r value -150.1 beyond ±2π with tool_poses.angles: rad"):
        tool_poses_from_columns(ToolPoseFormat("fanuc_wpr", angles="rad"), deg, np.arange(2, 22))
    rv = np.c_[np.zeros((2, 3)), [[0.1, 0.2, 0.3], [90.0, 0.0, 45.0]]]
    with pytest.raises(DatasetError, match=r"line 9: rotation vector \(rx ry rz\) of length 100.6, beyond 2π: "
                                           r"degrees\? ur_rotvec is in radians"):
        tool_poses_from_columns(ToolPoseFormat("ur_rotvec"), rv, np.array([8, 9]))
    with pytest.raises(DatasetError, match=r"tool_poses.angles: only the Euler-angle formats"):
        parse_tool_pose_format({"format": "ur_rotvec", "angles": "rad"}, "dataset.yaml: tool_poses")
    with pytest.raises(DatasetError, match=r"tool_poses.angles: expected one of \['deg', 'rad'\]"):
        parse_tool_pose_format({"format": "kuka_abc", "angles": "grad"}, "dataset.yaml: tool_poses")
    assert parse_tool_pose_format({"format": "kuka_abc", "angles": "rad"}, "x").angle_unit == "rad"


@pytest.mark.parametrize("mistake", ["xyzw", "wxyz", "fanuc_as_kuka"])
def test_the_frame_check_names_a_column_mistake(tmp_path, mistake):
    """Quaternions written x y z w under qw qx qy qz (ROS output pasted into fgcal's header), w x y z under
    qx qy qz qw (the reverse, with quat_xyzw declared), or Fanuc W P R angles declared as KUKA A B C: the solve
    refuses and says which reading fits (it returned a wrong hand-eye or a hopeless-consistency error before)."""
    from fgcal.errors import SolveError

    root, _ = make_dataset(tmp_path / "ds", "eye-in-hand")
    if mistake in ("xyzw", "wxyz"):
        ds = fgcal.load_dataset(root)
        f = ToolPoseFormat("quat_wxyz" if mistake == "xyzw" else "quat_xyzw")
        cols = columns_from_tool_poses(f, ds.samples.T_base_tool)
        cols[:, 3:] = cols[:, [4, 5, 6, 3]] if mistake == "xyzw" else cols[:, [6, 3, 4, 5]]   # the other order
        header = ["image", "pose_id", "split", *f.columns]
        lines = [",".join(header)] + [",".join([ds.samples.image[k], str(ds.samples.pose_id[k]), ds.samples.split[k],
                                               *(repr(float(v)) for v in cols[k])]) for k in range(len(cols))]
        (root / "samples.csv").write_text("\n".join(lines) + "\n")
        if mistake == "wxyz":
            with (root / "dataset.yaml").open("a") as fh:
                fh.write("tool_poses: {format: quat_xyzw}\n")
        named = " ".join(f.columns[3:])
        expected = (rf"with the quaternion values pasted {' '.join(mistake)} under the names {named} they fit .*: "
                    rf"the values are in {' '.join(mistake)} order")
    else:
        _rewrite_samples(root, ToolPoseFormat("fanuc_wpr"))
        text = (root / "samples.csv").read_text().replace(",w,p,r", ",a,b,c", 1)
        (root / "samples.csv").write_text(text)
        with (root / "dataset.yaml").open("a") as fh:
            fh.write("tool_poses: {format: kuka_abc}\n")
        expected = (r"with the angles \(a b c\) read as fanuc_wpr \(w p r\) they fit .*"
                    r"declare tool_poses: \{format: fanuc_wpr\}")
    with pytest.raises(SolveError, match=expected):
        fgcal.solve(fgcal.load_dataset(root), "staged")
