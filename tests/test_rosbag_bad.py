"""fgcal import rosbag on bad recordings and bad options: one clear line each, and nothing written."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fgcal.cli.main import main
from fgcal.errors import DatasetError, FgcalError
from fgcal.io.camera_file import CameraFileError
from fgcal.io.importers.rosbag import RosbagImportOptions, StillSettings, import_rosbag
from fgcal.io.robot_file import load_robot
from fgcal.vision.camera import Camera
from tests.conftest import REPO
from tests.rosbag_writer import UR_NAMES, Recording, write_bag

TARGET = {"type": "charuco", "squares_x": 5, "squares_y": 4, "square_length": 0.04, "marker_length": 0.03,
          "dictionary": "DICT_4X4_50"}
ROBOT = load_robot(REPO / "configs" / "robots" / "ur5.yaml")


def _recording(**kw) -> Recording:
    """Three stops of a UR5, 64x48 noise images (nothing to detect: these tests stop before any solve)."""
    rng = np.random.default_rng(0)
    Q = np.array([[0.0, -1.6, 1.6, -1.6, -1.57, 0.0]]) + rng.uniform(-0.2, 0.2, (3, 6))
    cam = Camera(64, 48, 60.0, 60.0, 32.0, 24.0, np.zeros(5))
    frames = [rng.integers(0, 255, (48, 64), dtype=np.uint8) for _ in Q]
    base = {"rate_hz": 20.0, "stop_s": 1.0, "move_s": 0.5}
    return Recording(Q, ROBOT.fk(Q), frames, cam, [UR_NAMES[j.name] for j in ROBOT.joints], **{**base, **kw})


def _bag(tmp_path, storage="mcap", topics=("image", "camera_info", "joint_states", "tf"), **kw):
    return write_bag(_recording(**kw), tmp_path / ("b.bag" if storage == "rosbag1" else "b"), storage, topics=topics)


def _import(bag, tmp_path, **kw):
    opts = {"setup": "eye-in-hand", "target": TARGET, "robot": ROBOT, **kw}
    return import_rosbag(bag, tmp_path / "ds", RosbagImportOptions(**opts))


def test_a_small_good_bag_imports(tmp_path):
    r = _import(_bag(tmp_path, "sqlite3"), tmp_path)
    assert (r.n_samples, r.n_stops, r.images_while_moving) == (3, 3, 2)


@pytest.mark.parametrize("storage", ["rosbag1", "mcap"])
def test_no_image_topic(tmp_path, storage):
    bag = _bag(tmp_path, storage, topics=("camera_info", "joint_states"))
    with pytest.raises(DatasetError, match=r"no image topic \(sensor_msgs/Image or CompressedImage\); topics: "
                                           r"/camera/camera_info, /joint_states"):
        _import(bag, tmp_path)
    assert not (tmp_path / "ds").exists()


def test_no_stops_when_the_robot_never_dwells(tmp_path):
    with pytest.raises(DatasetError, match=r"no stops found in /joint_states: the robot never stood still .* for "
                                           r"the dwell of 0.5 s \(longest still interval 0.30 s in 38 messages\); "
                                           r"lower --dwell"):
        _import(_bag(tmp_path, stop_s=0.3), tmp_path)


def test_unknown_encoding(tmp_path):
    with pytest.raises(DatasetError, match=r"image at .* s: image encoding '32FC1' is not supported; supported: "
                                           r"mono8"):
        _import(_bag(tmp_path, encoding="32FC1"), tmp_path)
    assert not (tmp_path / "ds").exists() and not list(tmp_path.glob(".ds.*"))


def test_skew_too_large(tmp_path):
    with pytest.raises(DatasetError, match=r"is 0.001 s from the nearest /joint_states message of its stop "
                                           r"\(--max-skew 0.0005 s\): the state is published too rarely"):
        _import(_bag(tmp_path), tmp_path, still=StillSettings(max_skew_s=0.0005))


def test_no_image_inside_any_stop_names_the_clocks(tmp_path):
    bag = _bag(tmp_path, image_clock_offset_ns=100 * 10**9)     # the camera's clock runs 100 s ahead
    with pytest.raises(DatasetError, match=r"none of the 3 stops in /joint_states \(.* s\) has an image on "
                                           r"/camera/image_raw \(5 images, .*\); do the camera's and the robot's "
                                           r"clocks agree\? \(--stamps bag uses the recorder's receive times\)"):
        _import(bag, tmp_path)
    r = _import(bag, tmp_path, stamps="bag")
    assert r.n_samples == 3 and r.max_skew_s == pytest.approx(0.02)   # received 30 ms after, 20 Hz


def test_frames_per_stop_share_a_pose_id(tmp_path):
    import fgcal

    bag = _bag(tmp_path, images_per_stop=3)
    r = _import(bag, tmp_path, still=StillSettings(frames_per_stop=2))
    ds = fgcal.load_dataset(r.out)
    assert r.n_samples == 6 and ds.samples.pose_id.tolist() == [0, 0, 1, 1, 2, 2]
    assert ds.samples.image.tolist()[:2] == ["stop_0000_0.png", "stop_0000_1.png"]
    assert ds.raw["recording"]["images"] == {"total": 11, "while_moving": 2, "in_stops_not_kept": 3}
    np.testing.assert_array_equal(ds.samples.joints[0], ds.samples.joints[1])


def test_missing_tf_frames(tmp_path):
    bag = _bag(tmp_path)
    kw = {"robot": None, "base_frame": "base_link"}
    with pytest.raises(DatasetError, match=r"tf has no frame 'camera_link' \(--tool-frame\); frames in /tf and "
                                           r"/tf_static: base_link, flange, tool0, world"):
        _import(bag, tmp_path, tool_frame="camera_link", **kw)
    with pytest.raises(DatasetError, match=r"no /tf or /tf_static topic"):
        _import(_bag(tmp_path / "b2", topics=("image", "camera_info", "joint_states")), tmp_path, tool_frame="tool0",
                **kw)


def test_missing_and_extra_joints(tmp_path):
    names = [UR_NAMES[j.name] for j in ROBOT.joints]
    rec = _recording()
    five = write_bag(replace(rec, Q=rec.Q[:, :5], joint_names=names[:5]), tmp_path / "five", "mcap")
    with pytest.raises(DatasetError, match=r"robot joint\(s\) \['wrist_3'\] not found in the JointState names "
                                           r"\(shoulder_pan_joint, .*\); give the names in the robot's order"):
        _import(five, tmp_path)
    seven = write_bag(replace(rec, Q=np.hstack([rec.Q, rec.Q[:, :1] * 0]), joint_names=names + ["finger_joint"]),
                      tmp_path / "seven", "mcap")
    with pytest.raises(DatasetError, match=r"JointState joint\(s\) \['finger_joint'\] are not joints of the robot "
                                           r".*; leave them out with --ignore-joints finger_joint"):
        _import(seven, tmp_path)
    assert _import(seven, tmp_path, ignore_joints=("finger_joint",)).n_samples == 3


@pytest.mark.parametrize(("override", "error", "match"), [
    ({"distortion_model": "kannala-brandt-9", "d": np.zeros(9)}, CameraFileError,
     r"/camera/camera_info: distortion_model: expected one of .* got 'kannala-brandt-9'"),
    ({"k": np.zeros(9)}, DatasetError, r"camera_info has no calibration \(K is all zero\)"),
    ({"binning_x": 2, "binning_y": 2}, DatasetError, r"binning 2x2 .* record full-resolution images"),
    ({"width": 640}, DatasetError, r"image at .* s: 64x48 px, but the camera is 640x48 px"),
])
def test_bad_camera_info(tmp_path, override, error, match):
    with pytest.raises(error, match=match):
        _import(_bag(tmp_path, camera_info=override), tmp_path)


def test_an_equidistant_camera_info_is_read_as_a_fisheye(tmp_path):
    """ROS's equidistant model is the fisheye camera model (fgcal.vision.camera), not refused."""
    import fgcal

    r = _import(_bag(tmp_path, camera_info={"distortion_model": "equidistant", "d": np.zeros(4)}), tmp_path)
    assert fgcal.load_dataset(r.out).camera.model == "fisheye"


def test_not_a_bag(tmp_path):
    with pytest.raises(DatasetError, match=r"not a ROS bag: expected a ROS 1 .bag file or a ROS 2 bag folder"):
        _import(tmp_path, tmp_path)
    (tmp_path / "x.bag").write_bytes(b"#ROSBAG V2.0\n garbage")
    with pytest.raises(DatasetError, match=r"x.bag: cannot read the bag \("):
        _import(tmp_path / "x.bag", tmp_path)
    with pytest.raises(DatasetError, match=r"nope.bag: bag not found"):
        _import(tmp_path / "nope.bag", tmp_path)


def test_topic_options_are_checked(tmp_path):
    bag = _bag(tmp_path)
    with pytest.raises(DatasetError, match=r"no topic '/cam/image' \(--image-topic\); the bag has: "
                                           r"/camera/camera_info"):
        _import(bag, tmp_path, image_topic="/cam/image")
    with pytest.raises(DatasetError, match=r"topic /joint_states \(--image-topic\) is sensor_msgs/msg/JointState, "
                                           r"expected sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage"):
        _import(bag, tmp_path, image_topic="/joint_states")


@pytest.mark.parametrize(("kw", "match"), [
    ({"robot": None}, r"give either a robot file \(--robot: joints from joint_states\) or --base-frame and "
                      r"--tool-frame \(tool poses from tf\), not neither"),
    ({"base_frame": "base_link", "tool_frame": "tool0"}, r"not both"),
    ({"robot": None, "base_frame": "base_link"}, r"tool poses from tf need both --base-frame and --tool-frame"),
    ({"setup": "eye-on-hand"}, r"setup: expected one of \['eye-to-hand', 'eye-in-hand'\]"),
    ({"target": {"type": "charuco"}}, r"target: missing key"),
])
def test_bad_options(tmp_path, kw, match):
    with pytest.raises(FgcalError, match=match):
        _import(tmp_path / "never-opened", tmp_path, **kw)


def test_cli_errors_are_one_line(tmp_path, capsys):
    bag = _bag(tmp_path)
    assert main(["import", "rosbag", str(bag), "--out", str(tmp_path / "ds"), "--target", "t.yaml"]) == 1
    assert capsys.readouterr().err.strip().endswith("fgcal import rosbag needs --setup")
    assert main(["import", "ipa-ur10", str(tmp_path), "--out", str(tmp_path / "ds"), "--dwell", "1"]) == 1
    assert "--dwell: only for fgcal import rosbag, not ipa-ur10" in capsys.readouterr().err
    target = tmp_path / "target.yaml"
    target.write_text("target: {type: charuco, squares_x: 5, squares_y: 4, square_length: 0.04, marker_length: "
                      "0.03, dictionary: DICT_4X4_50}\n")
    robot = REPO / "configs" / "robots" / "ur5.yaml"
    args = ["import", "rosbag", str(bag), "--out", str(tmp_path / "ds"), "--setup", "eye-in-hand", "--target",
            str(target), "--robot", str(robot)]
    assert main(args + ["--dwell", "-1"]) == 1
    assert "dwell_s must be a finite number > 0, got -1.0" in capsys.readouterr().err
    assert main(args + ["--dwell", "0.4", "--max-skew", "0.01"]) == 0
    assert "3 samples from 3 stops (0 stops without an image, 2 of 5 images taken while moving; largest skew " \
           "1.0 ms)" in capsys.readouterr().out
    assert main(args) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "already exists; pass --force" in err
