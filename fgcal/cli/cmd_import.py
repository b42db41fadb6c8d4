"""``fgcal import``: convert other tools' data into fgcal dataset folders."""

from __future__ import annotations

import argparse

HELP = ("Import external data into an fgcal dataset folder: 'rosbag' (a ROS 1 .bag or ROS 2 bag folder, sqlite3 or "
        "mcap: images, camera_info and joint_states or tf, one sample where the robot stood still; "
        "docs/real-robot.md), 'ical-charuco' (ROS-Industrial test_set_charuco: real ChArUco images with "
        "robot-reported tool poses), 'ical-circlegrid' (ROS-Industrial test_set_10x10: a wrist camera and a "
        "modified circle grid, eye-in-hand), 'ipa-ur10' (a UR10 laser-tracker series, mm/deg converted to m/rad) or "
        "'ical-positioner' (ROS-Industrial's 2-axis positioner seen by a fixed camera: camera -> target poses as "
        "measurements, blocked validation split by joint-1 sweep).")

#: the rosbag options (dest names): given with another source they are an error
ROSBAG_OPTIONS = ("setup", "target", "robot", "base_frame", "tool_frame", "image_topic", "camera_info_topic",
                  "camera", "joint_states_topic", "joint_names", "ignore_joints", "still_velocity",
                  "still_velocity_m_s", "dwell", "max_skew", "frames_per_stop", "stamps", "name")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from fgcal.io.importers.rosbag.stops import StillSettings

    d = StillSettings()
    p.add_argument("kind", choices=("rosbag", "ical-charuco", "ical-circlegrid", "ipa-ur10", "ical-positioner"),
                   help="source format")
    p.add_argument("source", help="rosbag: the .bag file or ROS 2 bag folder; ical-charuco: test_set_charuco/; "
                                  "ical-circlegrid: test_set_10x10/; ipa-ur10: a Series_* folder; "
                                  "ical-positioner: kinematic_calibration/")
    p.add_argument("--out", required=True, help="dataset folder to write")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    g = p.add_argument_group("rosbag", "fgcal import rosbag BAG --out DS --setup S --target T (--robot R | "
                                       "--base-frame B --tool-frame F) [...]")
    g.argument_default = argparse.SUPPRESS     # not set unless given (the help names each default)
    g.add_argument("--setup", choices=("eye-in-hand", "eye-to-hand"), help="camera on the tool or fixed in the cell")
    g.add_argument("--target", help="the target: fgcal target's target.yaml, a dataset.yaml, or a target mapping")
    g.add_argument("--robot", help="robot file: joints from joint_states, matched to its joints by name")
    g.add_argument("--base-frame", help="tf frame of the robot base (tool poses from /tf + /tf_static, not joints)")
    g.add_argument("--tool-frame", help="tf frame of the tool flange, e.g. tool0 (with --base-frame)")
    g.add_argument("--image-topic", help="sensor_msgs/Image or CompressedImage topic (default: the only one)")
    g.add_argument("--camera-info-topic", help="sensor_msgs/CameraInfo topic (default: the only one, or the image "
                                               "topic's sibling camera_info)")
    g.add_argument("--camera", help="intrinsics file (OpenCV or ROS camera_info YAML) instead of camera_info")
    g.add_argument("--joint-states-topic", help="sensor_msgs/JointState topic (default: the only one, or "
                                                "/joint_states)")
    g.add_argument("--joint-names", help="the JointState names in the robot file's joint order, comma separated "
                                         "(default: matched by name: N, N_joint, or a prefix + N)")
    g.add_argument("--ignore-joints", help="JointState names that are not the robot's (e.g. gripper joints)")
    g.add_argument("--still-velocity", type=float, help=f"still below this joint / tool rotation speed [rad/s] "
                                                        f"(default {d.velocity_rad_s:g})")
    g.add_argument("--still-velocity-m-s", type=float, help="still below this prismatic joint / tool translation "
                                                            f"speed [m/s] (default {d.velocity_m_s:g})")
    g.add_argument("--dwell", type=float, help=f"shortest stop [s] (default {d.dwell_s:g})")
    g.add_argument("--max-skew", type=float, help="largest time between an image and its joint / pose message [s] "
                                                  f"(default {d.max_skew_s:g})")
    g.add_argument("--frames-per-stop", type=int, help="images kept per stop, sharing one pose_id (default "
                                                       f"{d.frames_per_stop})")
    g.add_argument("--stamps", choices=("header", "bag"), help="message times: header.stamp (default) or the "
                                                               "recorder's receive time")
    g.add_argument("--name", help="dataset name (default: the bag's name)")
    p.set_defaults(run=run)


def _names(text: str | None) -> tuple[str, ...] | None:
    return None if text is None else tuple(n.strip() for n in text.split(",") if n.strip())


def _import_rosbag(args: argparse.Namespace):  # noqa: ANN202
    from dataclasses import replace

    args = argparse.Namespace(**{**{o: None for o in ROSBAG_OPTIONS}, **vars(args)})

    from fgcal.errors import InputError
    from fgcal.io.camera_file import load_camera_file
    from fgcal.io.importers.rosbag import RosbagImportOptions, StillSettings, import_rosbag
    from fgcal.io.importers.rosbag.importer import target_from_file
    from fgcal.io.robot_file import load_robot

    for opt in ("setup", "target"):
        if getattr(args, opt) is None:
            raise InputError(f"fgcal import rosbag needs --{opt}")
    still = {k: v for k, v in (("velocity_rad_s", args.still_velocity), ("velocity_m_s", args.still_velocity_m_s),
                               ("dwell_s", args.dwell), ("max_skew_s", args.max_skew),
                               ("frames_per_stop", args.frames_per_stop)) if v is not None}
    opts = RosbagImportOptions(
        setup=args.setup, target=target_from_file(args.target),
        robot=None if args.robot is None else load_robot(args.robot),
        base_frame=args.base_frame, tool_frame=args.tool_frame, image_topic=args.image_topic,
        camera_info_topic=args.camera_info_topic, joint_states_topic=args.joint_states_topic,
        camera=None if args.camera is None else load_camera_file(args.camera),
        joint_names=_names(args.joint_names), ignore_joints=_names(args.ignore_joints) or (),
        still=replace(StillSettings(), **still), **({"stamps": args.stamps} if args.stamps else {}), name=args.name)
    return import_rosbag(args.source, args.out, opts, force=args.force)


def run(args: argparse.Namespace) -> int:
    from fgcal.errors import DatasetError, InputError
    from fgcal.io.atomic import check_output_folder

    check_output_folder(args.out, args.force, "dataset", DatasetError)
    if args.kind == "rosbag":
        r = _import_rosbag(args)
        if not args.quiet:
            print(f"wrote {r.out}: {r.n_samples} samples from {r.n_stops - r.stops_without_images} stops "
                  f"({r.stops_without_images} stops without an image, {r.images_while_moving} of {r.images_total} "
                  f"images taken while moving; largest skew {r.max_skew_s * 1e3:.1f} ms)")
        return 0
    given = [f"--{o.replace('_', '-')}" for o in ROSBAG_OPTIONS if getattr(args, o, None) is not None]
    if given:
        raise InputError(f"{', '.join(given)}: only for fgcal import rosbag, not {args.kind}")
    if args.kind == "ical-charuco":
        from fgcal.io.importers.ical_charuco import import_ical_charuco

        out = import_ical_charuco(args.source, args.out, force=args.force)
    elif args.kind == "ical-circlegrid":
        from fgcal.io.importers.ical_circlegrid import import_ical_circlegrid

        out = import_ical_circlegrid(args.source, args.out, force=args.force)
    elif args.kind == "ical-positioner":
        from fgcal.io.importers.ical_positioner import import_ical_positioner

        out = import_ical_positioner(args.source, args.out, force=args.force)
    else:
        from fgcal.io.importers.ipa_ur10 import import_ipa_series

        out = import_ipa_series(args.source, args.out, force=args.force)
    if not args.quiet:
        print(f"wrote {out}")
    return 0
