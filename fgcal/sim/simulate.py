"""``fgcal simulate``: a simulation config (``format: fgcal-sim/1``) -> a dataset folder with known truth.

The dataset has rendered images (``mode: images``, the real detector must work on them) or, for fast
studies, projected corners with white noise (``mode: corners``: ``corners.csv`` instead of images), plus
rendered ChArUco images for the intrinsics, ``truth.yaml`` with every true value, and joint readings with
encoder noise. Deterministic for a given seed. See configs/sim/paper_ur5_ram.yaml for every key.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from fgcal import validate
from fgcal.errors import FgcalError, InputError
from fgcal.io.atomic import writing_folder
from fgcal.io.corners_file import write_corners_csv
from fgcal.io.dataset import Samples, truth_to_mapping, write_dataset_files
from fgcal.io.robot_file import load_robot, robot_to_mapping
from fgcal.io.yamlio import as_float_array, pose_from_yaml, read_yaml
from fgcal.kinematics.lie import exp_se3, make_transform
from fgcal.kinematics.setup import EYE_IN_HAND, EYE_TO_HAND, Setup, get_setup
from fgcal.sim.effects import (
    EffectContext,
    Unmodelled,
    parse_unmodelled,
    printed_board,
    true_board_target,
    true_marker_map,
)
from fgcal.sim.robots import noisy_poses, perturb_robot
from fgcal.sim.scene import Scene, board_frame_offset, look_at, perturb_marker_map
from fgcal.vision.camera import Camera
from fgcal.vision.targets import cube_target, marker_map_to_dict, rhombicuboctahedron_target

FORMAT = "fgcal-sim/1"


class SimConfigError(InputError):
    """A simulation config is invalid (the message names the file and key)."""


@dataclass
class SimConfig:
    """A parsed simulation config (see configs/sim/paper_ur5_ram.yaml for the meaning of every key)."""

    path: Path
    raw: dict
    name: str
    seed: int
    scene: Scene
    q_center: np.ndarray
    q_spread: np.ndarray
    n_calibration: int
    n_validation: int
    repeats: int
    min_markers: int
    joint_noise_rad: float
    mode: str
    pixel_noise_px: float
    render: dict
    calibration_images: int
    calibration_board: dict | None
    robot_ref: Any
    samples: str = "joints"
    tool_pose_noise: tuple[float, float] = (2e-4, 2e-4)    # reported tool poses: (sigma_m, sigma_rad)
    calibration_coverage: str = "centre"    # where calibration board poses are drawn (CALIBRATION_COVERAGES)
    effects: Unmodelled = field(default_factory=Unmodelled)   # unmodelled: effects in the truth only
    camera_declared: Camera | None = None   # the dataset's camera (None: the scene's camera)


def _get(d: dict, key: str, where: str, default: Any = ...) -> Any:
    validate.mapping(d, where, SimConfigError)
    if key in d:
        return d[key]
    if default is ...:
        raise SimConfigError(f"{where}: missing key {key!r}")
    return default


def _num(d: dict, key: str, where: str, default: Any = ..., positive: bool = False, integer: bool = False,
         nonnegative: bool = False, limit: float | None = None) -> float:
    v = _get(d, key, where, default)
    x = float(as_float_array(v, (), f"{where}.{key}", SimConfigError))
    if limit is not None and abs(x) > limit:
        raise SimConfigError(f"{where}.{key}: must be within -{limit:g} .. {limit:g}, got {v!r}")
    if positive and not x > 0:
        raise SimConfigError(f"{where}.{key}: must be > 0, got {v!r}")
    if nonnegative and not x >= 0:
        raise SimConfigError(f"{where}.{key}: must be >= 0, got {v!r}")
    if integer:
        if x != int(x) or x < 0 or x > validate.MAX_COUNT:
            raise SimConfigError(f"{where}.{key}: must be an integer in 0..{validate.MAX_COUNT}, got {v!r}")
        return int(x)
    return x + 0.0          # -0.0 -> 0.0 (numpy's random draws refuse a negative-zero scale)


#: the top-level keys of a simulation config (any other is an error, :func:`fgcal.validate.allowed_keys`)
SIM_KEYS = ("format", "name", "seed", "robot", "actual_robot", "camera", "target", "configurations", "setup",
            "T_tool_target", "T_tool_cam", "camera_placement", "target_placement", "mode", "calibration_board",
            "calibration_images", "joint_noise_rad", "pixel_noise_px", "render", "samples", "tool_pose_noise",
            "calibration_coverage", "unmodelled")
#: the keys of its nested blocks
SIM_BLOCK_KEYS = {"actual_robot": ("sigma_omega", "sigma_v_m"),
                  "configurations": ("q_center", "q_spread", "n_calibration", "n_validation", "repeats", "min_markers"),
                  "camera_placement": ("distance_m", "up_m"), "target_placement": ("distance_m",),
                  "tool_pose_noise": ("sigma_m", "sigma_rad")}
#: the keys of a marker target (``type: cube`` / ``rhombicuboctahedron``) and of its ``build_error``
SIM_MARKER_TARGET_KEYS = ("type", "marker_length", "edge_length", "dictionary", "build_error")
SIM_BUILD_ERROR_KEYS = ("sigma_rad", "sigma_m")


def _check_sim_keys(data: dict, where: str) -> None:
    validate.allowed_keys(data, SIM_KEYS, where, SimConfigError)
    for block, keys in SIM_BLOCK_KEYS.items():
        if block in data:
            validate.mapping(data[block], f"{where}: {block}", SimConfigError, known=keys)
    if data.get("calibration_board") is not None:   # checked now, even when no calibration images are asked for
        from fgcal.vision.boards import CharucoBoardSpec

        cb = validate.mapping(data["calibration_board"], f"{where}: calibration_board", SimConfigError)
        CharucoBoardSpec.from_dict({"type": "charuco", **cb}, f"{where}: calibration_board", SimConfigError)
    if isinstance(data.get("render"), dict):
        from fgcal.sim.render import RenderSettings

        validate.allowed_keys(data["render"], [f.name for f in fields(RenderSettings)], f"{where}: render",
                              SimConfigError)


#: declared corner noise of rendered images [px]: saddle corners (chessboard, ChArUco ``features: corners``)
#: measured 0.06-0.08 px RMS per axis against truth on these renders (docs/vision.md); circle centres (circle
#: grids, perspective bias removed) 0.02-0.03 px (docs/targets.md); ArUco marker corners keep 0.3 px (measured
#: 0.09 px for ChArUco markers to 0.52 px for the small oblique RAM markers)
#: (both / auto: the saddle corners' sigma; their marker corners are weighted by the refinement's noise model)
RENDERED_PIXEL_SIGMA_PX = {"corners": 0.06, "centres": 0.05, "markers": 0.3, "both": 0.06, "auto": 0.06}


def rendered_pixel_sigma(board) -> float:
    """The ``noise.pixel_sigma`` written for rendered images of this board (None: a marker map)."""
    return RENDERED_PIXEL_SIGMA_PX["markers" if board is None else board.features]


def load_sim_config(path: str | Path, overrides: dict | None = None) -> SimConfig:
    """Read and validate a simulation config; ``overrides`` replace top-level / configurations keys (an
    ``unmodelled`` or ``render`` override is merged key by key into the config's block)."""
    path = Path(path)
    data = read_yaml(path, SimConfigError)
    where = str(path)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise SimConfigError(f"{where}: expected a mapping with format: {FORMAT}")
    data = dict(data)
    for k, v in (overrides or {}).items():
        if k in ("n_calibration", "n_validation", "repeats", "min_markers"):
            data["configurations"] = {**data.get("configurations", {}), k: v}
        elif k in ("unmodelled", "render") and isinstance(data.get(k), dict) and isinstance(v, dict):
            data[k] = {**data[k], **v}
        else:
            data[k] = v
    _check_sim_keys(data, where)
    seed = int(_num(data, "seed", where, 0, integer=True))
    rng = np.random.default_rng(seed)
    robot_ref = _get(data, "robot", where)
    robot_path = robot_ref if isinstance(robot_ref, dict) else (path.parent / str(robot_ref))
    try:
        robot = load_robot(robot_path, base_dir=path.parent)
    except FgcalError as exc:
        raise SimConfigError(f"{where}: robot: {exc}") from None
    ar = _get(data, "actual_robot", where, {})
    actual = perturb_robot(robot, rng, _num(ar, "sigma_omega", f"{where}: actual_robot", 2e-3, nonnegative=True),
                           _num(ar, "sigma_v_m", f"{where}: actual_robot", 5e-4, nonnegative=True))
    c = _get(data, "camera", where)
    cw = f"{where}: camera"
    camera = Camera.from_dict(c, cw, SimConfigError)
    board, mm, mm_true, T_board_target = _parse_target(_get(data, "target", where), f"{where}: target", rng)
    samples, tool_noise = _parse_samples(data, where)
    effects = parse_unmodelled(data.get("unmodelled"), f"{where}: unmodelled", SimConfigError,
                               EffectContext(robot, camera, board, samples, seed))
    if effects.compliance is not None:
        actual = effects.compliance.apply(actual)
    points_true = None
    if board is not None:
        mm_true, points_true = true_board_target(board, T_board_target, effects, mm_true)
    else:
        mm_true = true_marker_map(mm_true, effects)
    lens, camera_declared = None, None
    if effects.lens is not None:
        lens, camera, camera_declared = effects.lens.lens, effects.lens.fit.camera, effects.lens.declared_camera
    cfg = _get(data, "configurations", where)
    cwh = f"{where}: configurations"
    n = robot.n_joints
    q_center = as_float_array(_get(cfg, "q_center", cwh), (n,), f"{cwh}.q_center", SimConfigError)
    q_spread = as_float_array(_get(cfg, "q_spread", cwh), (n,), f"{cwh}.q_spread", SimConfigError)
    for key, q in (("q_center", q_center), ("q_spread", q_spread)):    # fk of 1e300 overflows
        if np.abs(q).max() > 100:
            raise SimConfigError(f"{cwh}.{key}: joint values must be within -100 .. 100 [rad or m], got "
                                 f"{validate.show(q.tolist())}")
    setup = _parse_setup(data, where)
    X_base, X_tool = _place(data, where, setup, robot.fk(q_center), board, T_board_target)
    cam_side, target_side = setup.split(X_base, X_tool)
    # Scene keeps (camera-side, target-side) in its T_base_cam / T_tool_target fields (see Scene)
    scene = Scene(robot, actual, camera, mm, mm_true, cam_side, target_side, setup=setup,
                  max_view_angle_rad=float(np.radians(70.0)), board=board, T_board_target=T_board_target,
                  lens=lens, points_true_target=points_true)
    mode = str(data.get("mode", "images"))
    if mode not in ("images", "corners"):
        raise SimConfigError(f"{where}: mode: expected 'images' or 'corners', got {mode!r}")
    board = data.get("calibration_board")
    coverage = str(data.get("calibration_coverage", "centre"))
    if coverage not in CALIBRATION_COVERAGES:
        raise SimConfigError(f"{where}: calibration_coverage: expected one of {CALIBRATION_COVERAGES}, got "
                             f"{validate.show(data['calibration_coverage'])}")
    return SimConfig(path, data, str(data.get("name", path.stem)), seed, scene, q_center, q_spread,
                     int(_num(cfg, "n_calibration", cwh, integer=True)),
                     int(_num(cfg, "n_validation", cwh, integer=True)),
                     max(1, int(_num(cfg, "repeats", cwh, 1, integer=True))),
                     int(_num(cfg, "min_markers", cwh, 4, integer=True)),
                     _num(data, "joint_noise_rad", where, 1e-4, nonnegative=True), mode,
                     _num(data, "pixel_noise_px", where, 0.3, nonnegative=True),
                     dict(validate.mapping(data.get("render", {}), f"{where}: render", SimConfigError)),
                     int(_num(data, "calibration_images", where, 0, integer=True)),
                     board, robot_ref, samples, tool_noise, coverage, effects, camera_declared)


def _parse_samples(data: dict, where: str) -> tuple[str, tuple[float, float]]:
    """``samples: joints`` (default: joint readings, kinematic calibration) or ``tool_poses`` (robot-reported
    T_base_tool of the actual robot with ``tool_pose_noise: {sigma_m, sigma_rad}``: a hand-eye-only dataset)."""
    samples = str(data.get("samples", "joints"))
    if samples not in ("joints", "tool_poses"):
        raise SimConfigError(f"{where}: samples: expected 'joints' or 'tool_poses', got {samples!r}")
    if samples == "joints" and "tool_pose_noise" in data:
        raise SimConfigError(f"{where}: tool_pose_noise applies only with samples: tool_poses")
    tn = data.get("tool_pose_noise", {})
    tw = f"{where}: tool_pose_noise"
    return samples, (_num(tn, "sigma_m", tw, 2e-4, nonnegative=True), _num(tn, "sigma_rad", tw, 2e-4, nonnegative=True))


MARKER_TARGETS = ("rhombicuboctahedron", "cube")
BOARD_TARGETS = ("charuco", "aruco-grid", "chessboard", "circle-grid")


def _parse_target(t: Any, tw: str, rng: np.random.Generator):
    """(board or None, nominal map, true map, T_board_target or None) of the ``target:`` mapping."""
    if not isinstance(t, dict):
        raise SimConfigError(f"{tw}: expected a mapping, got {t!r}")
    kind = validate.kind(_get(t, "type", tw), MARKER_TARGETS + BOARD_TARGETS, f"{tw}.type", SimConfigError)
    if kind in BOARD_TARGETS:
        from fgcal.vision.boards import board_spec_from_dict
        from fgcal.vision.target_map import as_marker_map

        if "build_error" in t:
            raise SimConfigError(f"{tw}.build_error: a printed board is rigid (exactly known); remove the key")
        board = board_spec_from_dict(dict(t), tw, SimConfigError)
        mm = as_marker_map(board, tw)
        return board, mm, mm, board_frame_offset(board, mm)
    validate.allowed_keys(t, SIM_MARKER_TARGET_KEYS, f"{tw} ({kind} target)", SimConfigError)
    if "build_error" in t:
        validate.mapping(t["build_error"], f"{tw}.build_error", SimConfigError, known=SIM_BUILD_ERROR_KEYS)
    ml, edge = _num(t, "marker_length", tw, positive=True), _num(t, "edge_length", tw, positive=True)
    dictionary = str(t.get("dictionary", "DICT_4X4_50"))
    try:
        mm = (rhombicuboctahedron_target if kind == "rhombicuboctahedron" else cube_target)(ml, edge, dictionary)
    except InputError as exc:
        raise SimConfigError(f"{tw}: {exc}") from None
    be = t.get("build_error", {})
    mm_true = perturb_marker_map(mm, rng, _num(be, "sigma_rad", f"{tw}.build_error", 0.0, nonnegative=True),
                                 _num(be, "sigma_m", f"{tw}.build_error", 0.0, nonnegative=True))
    return None, mm, mm_true, None


#: keys of each setup: (the tool-side transform, the placement of the base side); the other setup's are errors
_SETUP_KEYS = {EYE_TO_HAND: ("T_tool_target", "camera_placement"), EYE_IN_HAND: ("T_tool_cam", "target_placement")}


def _parse_setup(data: dict, where: str) -> Setup:
    setup = get_setup(str(data.get("setup", "eye-to-hand")), f"{where}: setup", SimConfigError)
    other = [k for s, keys in _SETUP_KEYS.items() if s is not setup for k in keys if k in data]
    if other:
        raise SimConfigError(f"{where}: key(s) {other} belong to the other setup; setup {setup.name} takes "
                             f"{list(_SETUP_KEYS[setup])}")
    return setup


def _facing(T_board_target: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(centre, outward normal) of the target's observed side in the target frame: a board's printed side
    (-z of OpenCV's board frame), else marker 0's face (+z of the target frame)."""
    if T_board_target is None:
        return np.zeros(3), np.array([0.0, 0.0, 1.0])
    T_tb = np.linalg.inv(T_board_target)
    return T_tb[:3, 3], T_tb[:3, :3] @ np.array([0.0, 0.0, -1.0])


def _place(data: dict, where: str, setup: Setup, T_base_tool_center: np.ndarray, board: Any,
           T_board_target: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(base side, tool side) true hand-eye: the tool side from the config, the base side placed so that the
    camera sees the target squarely at ``q_center``.

    Eye-to-hand: ``T_tool_target`` (a board's: of its OpenCV frame) and ``camera_placement: {distance_m,
    up_m}``. Eye-in-hand: ``T_tool_cam`` and ``target_placement: {distance_m}`` (the target's observed side
    faces the camera at that distance along its optical axis).
    """
    tool_key, place_key = _SETUP_KEYS[setup]
    X_tool = pose_from_yaml(_get(data, tool_key, where), f"{where}: {tool_key}", SimConfigError)
    place = _get(data, place_key, where, {})
    pw = f"{where}: {place_key}"
    centre, normal = _facing(T_board_target)
    if not setup.camera_on_tool:
        if board is not None:
            X_tool = X_tool @ T_board_target
        T_t = T_base_tool_center @ X_tool
        c, n = T_t[:3, :3] @ centre + T_t[:3, 3], T_t[:3, :3] @ normal
        eye = c + _num(place, "distance_m", pw, 1.0, limit=1e3) * n + [0, 0, _num(place, "up_m", pw, 0.25, limit=1e3)]
        try:
            return look_at(eye, c), X_tool
        except InputError as exc:   # e.g. a robot whose q_center pose puts the target at the camera
            raise SimConfigError(f"{pw}: cannot place the camera ({exc})") from None
    d = _num(place, "distance_m", pw, 0.6, positive=True, limit=1e3)
    # target frame in the camera: observed side towards the camera (normal along -z_cam), centred at depth d
    z = -normal
    x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    R_target_cam = np.column_stack([x, np.cross(z, x), z])          # camera axes in the target frame
    T_cam_target = np.linalg.inv(make_transform(R_target_cam, centre))
    T_cam_target[:3, 3] += [0.0, 0.0, d]
    return T_base_tool_center @ X_tool @ T_cam_target, X_tool


def _render_settings(d: dict):
    from fgcal.sim.render import RenderSettings

    names = {f.name for f in fields(RenderSettings)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise SimConfigError(f"render: unknown key(s) {unknown}; known: {sorted(names)}")
    return RenderSettings(**d)


#: where the calibration board poses are drawn (``calibration_coverage``): ``centre`` within ±0.25 / ±0.15 of the
#: optical axis (per metre of distance), ``field`` anywhere in the image, through the lens model (wide-angle lenses)
CALIBRATION_COVERAGES = ("centre", "field")


#: ``field`` coverage keeps the board within this angle of the optical axis (a wide-angle lens sees farther, but
#: the renderer's undistorted canvas grows like tan(angle))
_MAX_BOARD_ANGLE_RAD = np.radians(78.0)


def calibration_board_poses(camera: Camera, board, rng: np.random.Generator, n: int, coverage: str = "centre"
                            ) -> list[np.ndarray]:
    """Varied board poses filling the view at 0.35–0.7 m, tilted up to ~40° (good intrinsics coverage).

    The ``n`` poses ``T_cam_board`` (4, 4) of the calibration images ``fgcal simulate`` renders (``calibration_images``,
    ``calibration_coverage``), drawn from ``rng``, each with the whole ``board`` (a board spec with ``size_m``,
    e.g. :class:`fgcal.vision.boards.CharucoBoardSpec`) at least 5 px inside the image of ``camera``.
    ``coverage="centre"`` (:data:`CALIBRATION_COVERAGES`): the board centre within ±0.25 / ±0.15 of the optical axis
    per metre of distance. ``coverage="field"``: the board centre on the ray of a random pixel of the whole image (the
    lens model's inverse), facing the camera, so that a wide-angle lens is calibrated out to its image border.
    """
    w, h = board.size_m
    poses = []
    while len(poses) < n:
        z = rng.uniform(0.35, 0.7)
        if coverage == "field":
            pixel = rng.uniform([0, 0], [camera.width - 1, camera.height - 1])
            rot = rng.normal(0, 0.35, 3)
            xy, ok = camera.normalized_from_pixels(pixel)
            if not ok or np.hypot(*xy) > np.tan(_MAX_BOARD_ANGLE_RAD):
                continue
            ray = np.r_[xy, 1.0] / np.linalg.norm(np.r_[xy, 1.0])
            R_face = _rotation_z_to(ray)               # the board's normal along the ray, then tilted
            T = make_transform(R_face, z * ray) @ exp_se3(np.r_[rot, 0, 0, 0])
        else:
            x = rng.uniform(-0.25, 0.25) * z
            y = rng.uniform(-0.15, 0.15) * z
            rot = rng.normal(0, 0.35, 3)
            # board frame: origin at a corner, printed side towards -z (fgcal.vision.boards), i.e. towards a
            # camera looking along +z when the rotation is small; centred on (x, y, z) and tilted by `rot`
            T = make_transform(np.eye(3), [x, y, z]) @ exp_se3(np.r_[rot, 0, 0, 0])
        T = T @ make_transform(np.eye(3), [-w / 2, -h / 2, 0])
        corners = np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0]]) @ T[:3, :3].T + T[:3, 3]
        off_axis = np.arccos(np.clip(corners[:, 2] / np.linalg.norm(corners, axis=1), -1, 1))
        if np.all(corners[:, 2] > 0.1) if coverage == "centre" else np.all(off_axis < _MAX_BOARD_ANGLE_RAD):
            px = camera.project(corners)
            if np.all((px >= 5) & (px <= [camera.width - 6, camera.height - 6])):
                poses.append(T)
    return poses


def _rotation_z_to(direction: np.ndarray) -> np.ndarray:
    """The smallest rotation taking the z axis to the unit vector ``direction``."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, direction)
    s, c = np.linalg.norm(axis), float(z @ direction)
    if s < 1e-12:
        return np.eye(3)
    return exp_se3(np.r_[axis / s * np.arctan2(s, c), 0, 0, 0])[:3, :3]


def simulate(config: SimConfig, out_dir: str | Path, force: bool = False, workers: int = 1,
             progress: Callable[[int, int], None] | None = None, poses: np.ndarray | None = None) -> Path:
    """Write the simulated dataset folder (atomically: a temp folder renamed into place).

    ``poses`` (k, n): render exactly these true calibration configurations (e.g. ``fgcal plan``'s poses.csv)
    instead of ``n_calibration`` random ones; the validation configurations are still drawn at random.
    """
    out = Path(out_dir)
    if out.exists() and not force:
        raise InputError(f"{out} exists; pass --force to replace it")
    rng = np.random.default_rng(config.seed + 1)
    sc = config.scene
    n_cal = config.n_calibration if poses is None else len(poses)
    if poses is not None and np.shape(poses) != (n_cal, sc.robot_nominal.n_joints):
        raise InputError(f"poses: expected ({n_cal}, {sc.robot_nominal.n_joints}) joint values, got {np.shape(poses)}")
    m = n_cal + config.n_validation
    if m == 0:
        raise SimConfigError(f"{config.path}: configurations: need at least one configuration")
    n_random = m - (0 if poses is None else n_cal)
    Q_true = sc.sample_configurations(n_random, rng, config.q_center, config.q_spread, config.min_markers)
    if poses is not None:
        Q_true = np.vstack([np.asarray(poses, float), Q_true.reshape(n_random, sc.robot_nominal.n_joints)])
    readings = Q_true + rng.normal(0, config.joint_noise_rad, Q_true.shape)
    fx = config.effects
    Q_read = Q_true     # the angles exact encoders read; Q_true: where the joints are (periodic errors, backlash)
    if fx.changes_joints:
        Q_true = fx.true_joints(Q_read)
    split_cfg = np.array(["calibration"] * n_cal + ["validation"] * config.n_validation)
    n_img = m * config.repeats
    cfg_of = np.repeat(np.arange(m), config.repeats)
    names = [f"img_{k:05d}.png" for k in range(n_img)]
    T_ct = sc.T_cam_target(Q_true)
    cam = sc.true_camera
    with writing_folder(out, replace=force) as tmp:
        seeds = rng.integers(0, 2**31, n_img)
        total = n_img + (config.calibration_images if config.mode == "images" else 0)
        done = [0]

        def tick():
            done[0] += 1
            if progress is not None:
                progress(done[0], total)

        if config.mode == "images":
            from fgcal.sim.render import render_board, render_marker_map

            settings = _render_settings(config.render)
            (tmp / "images").mkdir()
            mm_render = sc.marker_map_true
            printed = printed_board(sc.board, sc.T_board_target, fx) if sc.board is not None else None

            def render_one(k: int) -> None:
                if sc.board is not None:
                    T_cam_board = T_ct[cfg_of[k]] @ np.linalg.inv(sc.T_board_target)
                    if fx.print_scale != 1:
                        T_cam_board = T_cam_board @ printed.T_board_F
                    img, _ = render_board(cam, printed.spec, T_cam_board, int(seeds[k]), settings,
                                          surface=printed.surface)
                else:
                    img, _ = render_marker_map(cam, mm_render, T_ct[cfg_of[k]], int(seeds[k]), settings)
                ok, buf = cv2.imencode(".png", img)
                (tmp / "images" / names[k]).write_bytes(buf.tobytes())
                tick()

            with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
                list(pool.map(render_one, range(n_img)))
        else:
            per_image = {}
            for k in range(n_img):
                vis = sc.visible_corners(T_ct[cfg_of[k]])
                ids = sorted(vis)
                per_image[names[k]] = (ids, [vis[mid] + rng.normal(0, config.pixel_noise_px, vis[mid].shape)
                                             for mid in ids])
                tick()
            write_corners_csv(tmp / "corners.csv", per_image)
        dataset: dict[str, Any] = {"name": config.name, "setup": sc.setup.name}
        if config.samples == "joints":
            dataset["robot"] = robot_to_mapping(sc.robot_nominal)   # inline: the folder is self-contained
        board_d = None
        if config.mode == "images" and config.calibration_images > 0:
            from fgcal.sim.render import render_board
            from fgcal.vision.boards import CharucoBoardSpec

            board = CharucoBoardSpec.from_dict({"type": "charuco", **(config.calibration_board or {})},
                                               f"{config.path}: calibration_board", SimConfigError)
            (tmp / "calibration").mkdir()
            settings = _render_settings(config.render)
            for k, T in enumerate(calibration_board_poses(cam, board, rng, config.calibration_images,
                                                          config.calibration_coverage)):
                img, _ = render_board(cam, board, T, int(rng.integers(2**31)), settings)
                ok, buf = cv2.imencode(".png", img)
                (tmp / "calibration" / f"charuco_{k:03d}.png").write_bytes(buf.tobytes())
                tick()
            board_d = {k: v for k, v in board.to_dict().items() if k != "type"}
            dataset["calibration_board"] = board_d
        else:
            dataset["camera"] = (config.camera_declared or sc.camera).to_dict()
        if fx.compliance is not None and config.samples == "joints":   # the payload is known, the compliance not
            dataset["payload"] = fx.compliance.payload_yaml()
        dataset["target"] = sc.board.to_dict() if sc.board is not None else marker_map_to_dict(sc.marker_map_nominal)
        dataset["initial"] = {}
        dataset["noise"] = {"joint_sigma": float(config.joint_noise_rad),
                            "pixel_sigma": float(config.pixel_noise_px if config.mode == "corners"
                                                 else rendered_pixel_sigma(sc.board))}
        dataset["simulation"] = {"config": str(config.path), "seed": config.seed, "mode": config.mode}
        if config.samples == "tool_poses":   # hand-eye only: what the controller reports, no joints
            sm, sr = config.tool_pose_noise
            # the controller reports its rigid kinematics at its encoder angles: none of the joint effects
            rigid = sc.robot_actual if fx.compliance is None else replace(sc.robot_actual, compliance=None)
            T_report = noisy_poses(rigid.fk(Q_read), np.random.default_rng(config.seed + 2), sm, sr)
            T_report = fx.jitter_poses(T_report)
            dataset["noise"].update(tool_sigma_m=max(sm, 1e-6), tool_sigma_rad=max(sr, 1e-6))
            samples = Samples(np.array(names), cfg_of, split_cfg[cfg_of], None, T_report[cfg_of], None,
                              np.arange(n_img) + 2)
        else:
            samples = Samples(np.array(names), cfg_of, split_cfg[cfg_of], readings[cfg_of], None, None,
                              np.arange(n_img) + 2)
        extra = {}
        if sc.board is not None:   # the board's OpenCV frame in the solvers' target frame (docs/rendering.md)
            from fgcal.io.yamlio import pose_to_yaml

            extra["T_target_board"] = pose_to_yaml(np.linalg.inv(sc.T_board_target), exact=True)
        if fx.active:
            extra["unmodelled"] = fx.to_yaml()
        truth = truth_to_mapping(sc.robot_actual, sc.hand_eye, sc.marker_map_true.T_target_marker, sc.camera,
                                 Q_true[cfg_of], **extra)
        write_dataset_files(tmp, dataset, samples, truth)
    return out

