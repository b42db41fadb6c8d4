"""The dataset folder of docs/conventions.md: dataset.yaml, samples.csv, images/, calibration/, truth.yaml.

``load_dataset(path)`` validates everything it reads and raises :class:`fgcal.errors.DatasetError` naming the
file, key or line (``samples.csv line 18: expected 6 joint values q1..q6, got 5``). Missing image files are
not an error at load time: they are listed in ``Dataset.missing_images`` and skipped (and counted) by the
solvers.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from fgcal import validate
from fgcal.errors import DatasetError, FgcalError, InputError
from fgcal.io.atomic import atomic_write_text
from fgcal.io.robot_file import load_robot, robot_to_mapping
from fgcal.io.yamlio import as_float_array, dump_yaml, pose_from_yaml, pose_to_yaml, read_yaml
from fgcal.kinematics.lie import make_transform, matrix_from_quat_wxyz, quat_wxyz_from_matrix
from fgcal.kinematics.robot import Robot
from fgcal.kinematics.setup import MEASUREMENT_TYPES, MeasurementType, Setup, get_measurement_type, get_setup
from fgcal.kinematics.setup import SETUPS as _SETUP_TYPES
from fgcal.vision.camera import Camera
from fgcal.vision.targets import MAX_FEATURE_IDS

FORMAT = "fgcal-dataset/1"
SETUPS = tuple(_SETUP_TYPES)   # the setup names of fgcal.kinematics.setup
SPLITS = ("calibration", "validation")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
TOOL_POSE_COLUMNS = ("x", "y", "z", "qw", "qx", "qy", "qz")
MEAS_POINT_COLUMNS = ("meas_x", "meas_y", "meas_z")
MEAS_POSE_COLUMNS = MEAS_POINT_COLUMNS + ("meas_qw", "meas_qx", "meas_qy", "meas_qz")
#: largest magnitude of a number in samples.csv (joint values [rad or m], poses [m]): beyond it FK is meaningless
MAX_ABS_VALUE = 1e4
#: hand-eye pairs per setup: (camera-side transform, target-side transform)
HANDEYE_KEYS = {s.name: (s.camera_side, s.target_side) for s in _SETUP_TYPES.values()}
#: the keys of dataset.yaml (any other is an error naming the closest, :func:`fgcal.validate.allowed_keys`);
#: ``source`` / ``simulation`` / ``temperature_c`` are provenance written by the importers and ``fgcal simulate``
DATASET_KEYS = ("format", "name", "setup", "robot", "camera", "target", "calibration_board", "initial", "noise",
                "measurement", "tool_poses", "payload", "images", "source", "simulation", "temperature_c",
                "detection", "recording")
#: the keys of ``recording:`` (provenance written by ``fgcal import rosbag``; docs/conventions.md)
RECORDING_KEYS = ("importer", "bag", "storage", "mode", "topics", "stamps", "joint_names", "messages",
                  "messages_of_other_joints", "reported_velocity", "tf_topics", "frames", "poses",
                  "stamps_without_all_edges", "still", "stops", "images", "max_skew_s", "samples")
#: the keys of ``images:`` (how the image files encode light; docs/corner-accuracy.md)
IMAGES_KEYS = ("gamma",)
#: the keys of ``detection:`` (board detection: a forced method of the target / calibration board cascade,
#: circle-grid centres; docs/targets.md)
DETECTION_KEYS = ("method", "calibration_method", "circle_centres")
#: the keys of ``noise:`` [rad], [px], [m], [rad]
NOISE_KEYS = ("joint_sigma", "pixel_sigma", "tool_sigma_m", "tool_sigma_rad")
#: the tool-pose sigmas of hand-eye-only data: both 0 = the reported poses held exactly; absent = chosen by CV
TOOL_SIGMA_KEYS = ("tool_sigma_m", "tool_sigma_rad")
#: the keys of ``measurement:``
MEASUREMENT_KEYS = ("type", "frame", "sigma_xyz", "sigma_rot")
#: the keys of ``simulation:`` (written by ``fgcal simulate``)
SIMULATION_KEYS = ("config", "seed", "mode")
#: the transforms ``initial:`` may give (both setups' hand-eye pair, the tracker's frames)
INITIAL_KEYS = tuple(sorted({k for pair in HANDEYE_KEYS.values() for k in pair} | {"T_tracker_base", "T_tool_probe"}))


@dataclass(frozen=True)
class NoiseDefaults:
    """The sigmas of data that does not declare them — the one place these fallbacks live. The loader fills each
    dataset's :class:`DatasetNoise` and its tracker :class:`Measurement` with them; the records, the planner and
    the solvers read typed fields, never a ``.get(key, fallback)``.

    Attributes:
        pixel_sigma_px: corner detection noise [px] (``noise.pixel_sigma``).
        joint_sigma_rad: encoder noise of the joint readings [rad] (``noise.joint_sigma``).
        tracker_sigma_xyz_m, tracker_sigma_rot_rad: a laser tracker's position [m] / rotation [rad] std
            (``measurement.sigma_xyz`` / ``sigma_rot``).
        tracker_whitening_xyz_m, tracker_whitening_rot_rad: the smallest sigmas a tracker solve whitens with, the
            level of the remaining model error (docs/tracker.md): the tracker's own sigma would make every
            measurement an outlier for the robust loss (:meth:`Measurement.whitening_sigmas`).

    Tool-pose sigmas (``noise.tool_sigma_m`` / ``tool_sigma_rad``) have no fallback: absent means "not declared"
    (the hand-eye graph then chooses them by cross-validation).
    """

    pixel_sigma_px: float = 0.5
    joint_sigma_rad: float = 1e-4
    tracker_sigma_xyz_m: float = 1e-5
    tracker_sigma_rot_rad: float = 1e-4
    tracker_whitening_xyz_m: float = 2.5e-4
    tracker_whitening_rot_rad: float = 5e-4


#: the fallback sigmas (:class:`NoiseDefaults`)
NOISE_DEFAULTS = NoiseDefaults()


@dataclass(frozen=True)
class DatasetNoise:
    """The ``noise:`` of dataset.yaml, typed, with :data:`NOISE_DEFAULTS` where it declares nothing.

    Attributes:
        joint_sigma_rad: encoder noise [rad]; pixel_sigma_px: corner noise [px];
        tool_sigma_m, tool_sigma_rad: std of robot-reported tool poses [m], [rad]: both 0 holds them exactly,
            None (not declared) lets the hand-eye graph choose them by cross-validation.
    """

    joint_sigma_rad: float = NOISE_DEFAULTS.joint_sigma_rad
    pixel_sigma_px: float = NOISE_DEFAULTS.pixel_sigma_px
    tool_sigma_m: float | None = None
    tool_sigma_rad: float | None = None


@dataclass(frozen=True)
class Measurement:
    """An external measuring device (``measurement:`` in dataset.yaml), e.g. a laser tracker.

    Attributes:
        type: pose (6-D) or point (3-D) measurements of the tool probe (``pose`` / ``point`` on disk).
        frame: name of the device frame (e.g. ``"tracker"``).
        sigma_xyz: position std [m]; sigma_rot: rotation std [rad] (pose only).
    """

    type: MeasurementType
    frame: str = "tracker"
    sigma_xyz: float = NOISE_DEFAULTS.tracker_sigma_xyz_m
    sigma_rot: float = NOISE_DEFAULTS.tracker_sigma_rot_rad

    def __post_init__(self) -> None:   # a Measurement built by hand: its type's spelling parsed here
        object.__setattr__(self, "type", get_measurement_type(self.type, "measurement.type", DatasetError))

    def whitening_sigmas(self) -> tuple[float, float]:
        """(position [m], rotation [rad]) sigmas a tracker solve whitens with: the device's, but at least the
        model-error level (:class:`NoiseDefaults`)."""
        return (max(self.sigma_xyz, NOISE_DEFAULTS.tracker_whitening_xyz_m),
                max(self.sigma_rot, NOISE_DEFAULTS.tracker_whitening_rot_rad))


@dataclass(frozen=True)
class Samples:
    """The rows of samples.csv, as arrays in file order (m rows).

    Attributes:
        image: (m,) image file names under images/ (empty strings for measurement-only datasets).
        pose_id: (m,) configuration ids (repeated frames share one); defaults to the row index.
        split: (m,) ``"calibration"`` / ``"validation"`` / ``""`` (unspecified).
        joints: (m, n) joint readings [rad or m], or None (hand-eye only).
        T_base_tool: (m, 4, 4) robot-reported tool poses [m], or None.
        measured: (m, 3) points or (m, 4, 4) poses in the device frame [m], or None.
        line: (m,) line numbers in samples.csv (header = line 1), for messages.
        tool_pose_alternatives: the tool poses under common column mistakes
            (:func:`fgcal.io.pose_formats.alternative_readings`; for the hand-eye frame check).
    """

    image: np.ndarray
    pose_id: np.ndarray
    split: np.ndarray
    joints: np.ndarray | None = None
    T_base_tool: np.ndarray | None = None
    measured: np.ndarray | None = None
    line: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    tool_pose_alternatives: tuple = ()

    def __len__(self) -> int:
        return len(self.pose_id)

    def select(self, mask: np.ndarray) -> Samples:
        """The rows where ``mask`` (bool (m,) or index array) holds."""
        def pick(a):
            return None if a is None else a[mask]
        return Samples(self.image[mask], self.pose_id[mask], self.split[mask], pick(self.joints),
                       pick(self.T_base_tool), pick(self.measured), self.line[mask])


@dataclass(frozen=True)
class Truth:
    """truth.yaml of a simulated dataset (every field optional)."""

    robot: Robot | None = None
    transforms: dict[str, np.ndarray] = field(default_factory=dict)   # T_base_cam, T_tool_target, ...
    markers: dict[int, np.ndarray] = field(default_factory=dict)      # true T_target_marker
    camera: Camera | None = None
    joints: np.ndarray | None = None                                   # (m, n) true joint values
    extra: dict = field(default_factory=dict)


class Kind(StrEnum):
    """What a dataset measures, decided once by the loader (:func:`dataset_kind`); the solvers and experiments
    dispatch on it (each kind has its folder in ``fgcal/solvers/``) and never look at the columns again."""

    CAMERA = "camera"        # joint readings + images / corners of a camera: kinematic calibration
    HAND_EYE = "hand_eye"    # robot-reported tool poses + images / corners, no joints: hand-eye only
    TRACKER = "tracker"      # joint readings + laser-tracker measurements, no images


def dataset_kind(samples: Samples, measurement: Measurement | None) -> Kind:
    """The kind of a dataset from what samples.csv and dataset.yaml hold (the one place that looks)."""
    if measurement is not None:
        return Kind.TRACKER
    return Kind.HAND_EYE if samples.joints is None else Kind.CAMERA


@dataclass(frozen=True)
class Dataset:
    """A validated dataset folder. Paths are absolute; arrays follow samples.csv's row order.

    ``kind``: what it measures (:class:`Kind`), set by the loader; a Dataset built by hand gets it from its
    samples and measurement."""

    root: Path
    name: str
    setup: Setup                           # parsed from dataset.yaml's ``setup:`` (a name is parsed here too)
    samples: Samples
    robot: Robot | None = None
    camera: Camera | None = None
    target: Any = None                     # MarkerMap | CharucoBoardSpec | GridBoardSpec | None
    calibration_board: Any = None          # CharucoBoardSpec | ChessboardSpec | None
    calibration_images: tuple[Path, ...] = ()
    initial: dict[str, np.ndarray] = field(default_factory=dict)
    noise: DatasetNoise = field(default_factory=DatasetNoise)
    measurement: Measurement | None = None
    truth: Truth | None = None
    missing_images: tuple[str, ...] = ()
    image_gamma: float | None = None       # images: {gamma}: pixel values are (light)^(1/gamma); None: linear
    detection: dict[str, str] = field(default_factory=dict)   # detection: {method, calibration_method, circle_centres}
    raw: dict = field(default_factory=dict, repr=False)
    kind: Kind | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "setup", get_setup(self.setup, f"{self.root}: setup"))
        if self.kind is None:
            object.__setattr__(self, "kind", dataset_kind(self.samples, self.measurement))

    @property
    def image_paths(self) -> list[Path]:
        return [self.root / "images" / name for name in self.samples.image]

    @property
    def has_images(self) -> bool:
        return self.kind is not Kind.TRACKER and bool(len(self.samples)) and bool(self.samples.image[0])

    def split_mask(self, split: str, split_seed: int | None = None, validation_fraction: float = 0.3
                   ) -> np.ndarray:
        """Boolean mask of the rows in ``split`` by the one split rule (:func:`calibration_rows`)."""
        if split not in SPLITS:
            raise InputError(f"split must be one of {SPLITS}, got {split!r}")
        is_cal = calibration_rows(self.samples.split, self.samples.pose_id, split_seed,
                                  validation_fraction=validation_fraction, where=str(self.root / "samples.csv"))
        return is_cal if split == "calibration" else ~is_cal


def random_split_by_pose(pose_id: np.ndarray, validation_fraction: float, seed: int) -> np.ndarray:
    """(m,) True for calibration rows: ``round(validation_fraction · n)`` of the n pose ids (sorted) held out,
    chosen by a seeded permutation; the frames of one pose id stay on one side."""
    if not 0 <= validation_fraction < 1:
        raise InputError(f"validation_fraction must be in [0, 1), got {validation_fraction}")
    ids, of_row = np.unique(pose_id, return_inverse=True)
    is_cal = np.ones(len(ids), bool)
    is_cal[np.random.default_rng(seed).permutation(len(ids))[:int(round(validation_fraction * len(ids)))]] = False
    return is_cal[of_row]


def calibration_rows(split: np.ndarray, pose_id: np.ndarray, split_seed: int | None = None, *,
                     validation_fraction: float = 0.3, where: str = "samples.csv",
                     draw: Any = None) -> np.ndarray:
    """(m,) True for the calibration rows of a dataset: the one split rule of fgcal.

    - ``split_seed`` given: a seeded random split by pose id (the split column is ignored);
    - the split column labels every row: it decides;
    - it labels no row: a random split by pose id with seed 0;
    - it labels some rows only: :class:`DatasetError` (an empty cell does not silently mean calibration).

    ``draw(seed) -> (m,) bool`` replaces :func:`random_split_by_pose` (the tracker keeps its own draw).
    """
    split = np.asarray(split).astype(str)
    labelled = split != ""
    if split_seed is None and labelled.any() and not labelled.all():
        row = int(np.nonzero(~labelled)[0][0])
        raise DatasetError(f"{where}: the split column labels {int(labelled.sum())} of {len(split)} rows; label "
                           f"every row calibration / validation or none (data row {row + 1} has none)")
    if split_seed is None and labelled.all() and len(split):
        return split == "calibration"
    seed = 0 if split_seed is None else int(split_seed)
    return draw(seed) if draw is not None else random_split_by_pose(pose_id, validation_fraction, seed)


def require_calibration_data(root: Path, split: np.ndarray, is_cal_rows: np.ndarray, n_usable: int,
                             skipped: Sequence[tuple[str, str]] = (), what: str = "images") -> None:
    """A solve needs calibration data: :class:`DatasetError` in one line naming the dataset, which split is
    empty (no calibration rows in ``samples.csv``, or calibration rows none of whose ``what`` is usable) and what
    to do. ``split``: the samples' split column; ``is_cal_rows``: (m,) the rows the split rule made calibration
    rows; ``n_usable``: calibration images (or rows) the problem kept; ``skipped``: (name, reason) of dropped ones.
    """
    where = Path(root) / "samples.csv"
    m, n_cal = len(is_cal_rows), int(np.count_nonzero(is_cal_rows))
    if n_cal == 0:
        split = np.asarray(split).astype(str)
        if m and np.all(split != ""):
            raise DatasetError(f"{where}: no calibration rows: the split column marks all {m} rows 'validation'; "
                               "mark some rows 'calibration' (or leave the column empty for a random split by "
                               "pose_id)")
        raise DatasetError(f"{where}: no calibration rows ({m} rows, {len(np.unique(split))} split value(s)): the "
                           "random split left none for calibration; record more configurations or label the split "
                           "column")
    if n_usable == 0:
        first = f"; first skipped: {skipped[0][0]}: {skipped[0][1]}" if skipped else ""
        raise DatasetError(f"{where}: none of the {n_cal} calibration rows gave usable {what} ({len(skipped)} "
                           f"skipped{first}); check the images / corners of the calibration rows")


# ---------------------------------------------------------------------------------------------------------
# loading

def load_dataset(path: str | Path) -> Dataset:
    """Load and validate a dataset folder (or the path of its dataset.yaml)."""
    root = Path(path)
    if root.is_file() and root.name == "dataset.yaml":
        root = root.parent
    if not root.is_dir():
        raise DatasetError(f"{root}: dataset folder not found")
    root = root.resolve()
    yaml_path = root / "dataset.yaml"
    if not yaml_path.is_file():
        raise DatasetError(f"{root}: no dataset.yaml in this folder (is it a dataset?)")
    data = read_yaml(yaml_path, DatasetError)
    where = str(yaml_path)
    if not isinstance(data, dict):
        raise DatasetError(f"{where}: expected a mapping, got {type(data).__name__}")
    fmt = data.get("format")
    if fmt != FORMAT:
        raise DatasetError(f"{where}: format: expected {FORMAT!r}, got {fmt!r}")
    _check_keys(data, where)
    setup = get_setup(data.get("setup", "eye-to-hand"), f"{where}: setup", DatasetError)

    robot = _load_robot_entry(data.get("robot"), where, root)
    if "payload" in data:   # the payload of this recording overrides the robot file's (docs/conventions.md)
        robot = apply_payload(robot, data["payload"], f"{where}: payload")
    measurement = _parse_measurement(data.get("measurement"), where)
    camera = _parse_camera(data["camera"], f"{where}: camera", root) if "camera" in data else None
    target = _parse_target(data["target"], f"{where}: target") if "target" in data else None
    board = None
    if "calibration_board" in data:
        board = calibration_board(data["calibration_board"], f"{where}: calibration_board")
    calib_dir = root / "calibration"
    calib_images = tuple(sorted(p for p in calib_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)) \
        if calib_dir.is_dir() else ()
    if measurement is None:
        if target is None:
            raise DatasetError(f"{where}: missing key 'target' (the marker target seen by the camera)")
        if camera is None and not (calib_images and board is not None):
            raise DatasetError(f"{where}: missing key 'camera' (intrinsics); it may be omitted only when "
                               "calibration/ images and a calibration_board are given")
    initial = {k: pose_from_yaml(v, f"{where}: initial.{k}", DatasetError)
               for k, v in validate.mapping(data.get("initial", {}), f"{where}: initial", DatasetError,
                                            known=INITIAL_KEYS).items()}
    noise = _parse_noise(data.get("noise", {}), f"{where}: noise")
    image_gamma = _parse_image_gamma(data.get("images"), f"{where}: images")
    detection = _parse_detection(data.get("detection"), f"{where}: detection", target, board)
    from fgcal.io.pose_formats import parse_tool_pose_format

    tool_format = parse_tool_pose_format(data.get("tool_poses"), f"{where}: tool_poses")
    samples = _read_samples(root / "samples.csv", robot, measurement, tool_format)
    missing = ()
    corner_level = (root / "corners.csv").is_file() and not (root / "images").is_dir()
    if measurement is None and not corner_level:   # corner-level datasets carry corners.csv instead of images
        missing = tuple(name for name in samples.image if not (root / "images" / name).is_file())
    truth = _load_truth(root / "truth.yaml", root, len(samples)) if (root / "truth.yaml").is_file() else None
    _check_setup_keys(initial, setup, f"{where}: initial")
    if truth is not None:
        _check_setup_keys(truth.transforms, setup, str(root / "truth.yaml"))
    return Dataset(root=root, name=str(data.get("name", root.name)), setup=setup, samples=samples, robot=robot,
                   camera=camera, target=target, calibration_board=board, calibration_images=calib_images,
                   initial=initial, noise=noise, measurement=measurement, truth=truth, missing_images=missing,
                   image_gamma=image_gamma, detection=detection, raw=data, kind=dataset_kind(samples, measurement))


def _check_keys(data: dict, where: str) -> None:
    """Every key of dataset.yaml and of its fgcal-defined blocks is known (camera, target, boards, robot and
    tool_poses are checked by their own parsers); one message naming the file, the key and the closest."""
    validate.allowed_keys(data, DATASET_KEYS, where, DatasetError)
    for block, keys in (("noise", NOISE_KEYS), ("measurement", MEASUREMENT_KEYS), ("initial", INITIAL_KEYS),
                        ("simulation", SIMULATION_KEYS), ("images", IMAGES_KEYS), ("detection", DETECTION_KEYS),
                        ("recording", RECORDING_KEYS)):
        if data.get(block) is not None:
            validate.mapping(data[block], f"{where}: {block}", DatasetError, known=keys)


def _check_setup_keys(transforms: dict, setup: Setup, where: str) -> None:
    """Hand-eye transforms of the other setup (``T_base_target`` under ``setup: eye-to-hand``) mean the setup
    is wrong: an error, not a solve that fails later or ignores them."""
    other = next(s for s in _SETUP_TYPES.values() if s is not setup)
    wrong = [k for k in transforms if k in other.hand_eye_names]
    if wrong:
        raise DatasetError(f"{where}: {', '.join(wrong)} belong(s) to an {other.name} setup but dataset.yaml says "
                           f"setup: {setup.name} (which uses {setup.camera_side} and {setup.target_side}); fix setup "
                           "or the keys")


def _mapping(value: Any, where: str) -> dict:
    if not isinstance(value, dict):
        raise DatasetError(f"{where}: expected a mapping, got {value!r}")
    return value


def _load_robot_entry(value: Any, where: str, root: Path) -> Robot | None:
    if value is None:
        return None
    try:
        if isinstance(value, dict):
            return load_robot(value, base_dir=root)
        path = Path(validate.text(value, f"{where}: robot (a robot file path or an inline robot mapping)",
                                  DatasetError, max_len=1024))
        return load_robot(path if path.is_absolute() else root / path)
    except FgcalError as exc:
        raise DatasetError(f"{where}: robot: {exc}") from None


def _parse_camera(value: Any, where: str, root: Path | None = None) -> Camera:
    """``camera:`` inline (:meth:`Camera.from_dict`) or ``{file: cam.yaml}``: an OpenCV FileStorage or ROS
    camera_info YAML file (:mod:`fgcal.io.camera_file`), absolute or relative to the dataset folder."""
    if isinstance(value, dict) and "file" in value:
        from fgcal.io.camera_file import load_camera_file

        if set(value) != {"file"}:
            raise DatasetError(f"{where}: with 'file' no other key is allowed, got {sorted(map(str, value))}")
        path = Path(validate.text(value["file"], f"{where}.file", DatasetError, max_len=1024))
        if not path.is_absolute() and root is not None:
            path = root / path
        try:
            return load_camera_file(path)
        except FgcalError as exc:
            raise DatasetError(f"{where}.file: {exc}") from None
    return Camera.from_dict(value, where, DatasetError)


def calibration_board(value: Any, where: str) -> Any:
    """``calibration_board:`` (intrinsics images): ``type: charuco`` (the default, for old files),
    ``type: chessboard`` (no marker keys) or ``type: circle-grid`` (any layout: intrinsics need no orientation);
    an ArUco grid cannot calibrate intrinsics here."""
    from fgcal.vision.boards import CharucoBoardSpec, ChessboardSpec, CircleGridSpec

    value = _mapping(value, where)
    kind = validate.kind(value.get("type", "charuco"), ("charuco", "chessboard", "circle-grid"), f"{where}.type",
                         DatasetError)
    if kind == "chessboard":
        return ChessboardSpec.from_dict(value, where, DatasetError)
    if kind == "circle-grid":
        return CircleGridSpec.from_dict(value, where, DatasetError)
    return CharucoBoardSpec.from_dict({"type": "charuco", **value}, where, DatasetError)


def parse_target(value: Any, where: str) -> Any:
    """``target:`` of dataset.yaml -> a MarkerMap or board spec (DatasetError naming ``where`` otherwise)."""
    return _parse_target(value, where)


def _parse_target(value: Any, where: str) -> Any:
    from fgcal.vision.boards import BOARD_TYPES

    value = _mapping(value, where)
    kind = validate.kind(value.get("type", "marker-map"), ("marker-map", *BOARD_TYPES), f"{where}.type",
                         DatasetError)
    if kind == "marker-map":
        from fgcal.vision.boards import aruco_dictionary
        from fgcal.vision.targets import marker_map_from_dict

        mm = marker_map_from_dict(value, where, DatasetError)
        try:
            n_ids = int(aruco_dictionary(mm.dictionary).bytesList.shape[0])
        except InputError as exc:
            raise DatasetError(f"{where}.dictionary: {exc}") from None
        if mm.points_per_feature == 4:   # ArUco markers (saddle-corner ids are not ArUco ids)
            for i in mm.ids:
                validate.marker_id(i, f"{where}.markers", DatasetError, n_ids, mm.dictionary)
        return mm
    from fgcal.vision.boards import board_spec_from_dict

    return board_spec_from_dict(value, where, DatasetError)


#: the keys of ``payload:`` (the tool + probe / target of this recording; COM in the tool frame)
PAYLOAD_KEYS = ("mass_kg", "com_m")


def apply_payload(robot: Robot | None, value: Any, where: str) -> Robot:
    """``robot`` with its mass model's payload replaced by ``payload: {mass_kg, com_m: [x, y, z]}`` (COM in the
    tool frame [m]); the gravity torques of the compliance term (tracker and camera solvers) then include it."""
    from dataclasses import replace

    value = validate.mapping(value, where, DatasetError, known=PAYLOAD_KEYS)
    if "mass_kg" not in value:
        raise DatasetError(f"{where}: missing key 'mass_kg' (the payload mass [kg]; com_m: its COM in the tool "
                           "frame [m])")
    mass = float(as_float_array(value["mass_kg"], (), f"{where}.mass_kg", DatasetError))
    if not (np.isfinite(mass) and mass >= 0):
        raise DatasetError(f"{where}.mass_kg: expected a mass >= 0 kg, got {value['mass_kg']!r}")
    com = as_float_array(value.get("com_m", [0.0, 0.0, 0.0]), (3,), f"{where}.com_m", DatasetError)
    if not np.all(np.isfinite(com)):
        raise DatasetError(f"{where}.com_m: expected 3 finite numbers [m] (tool frame), got {com.tolist()}")
    if robot is None or robot.mass_model is None:
        raise DatasetError(f"{where}: a payload needs the robot's mass model (robot-file key 'mass_model': link "
                           "masses and centres of mass), which " + ("there is no robot to carry" if robot is None
                                                                     else f"robot {robot.name!r} has not"))
    return replace(robot, mass_model=robot.mass_model.with_payload(mass, com))


def _parse_measurement(value: Any, where: str) -> Measurement | None:
    if value is None:
        return None
    value = validate.mapping(value, f"{where}: measurement", DatasetError, known=MEASUREMENT_KEYS)
    kind = validate.kind(value.get("type"), MEASUREMENT_TYPES, f"{where}: measurement.type", DatasetError)
    sig = {}
    for key, default in (("sigma_xyz", NOISE_DEFAULTS.tracker_sigma_xyz_m),
                         ("sigma_rot", NOISE_DEFAULTS.tracker_sigma_rot_rad)):
        s = float(as_float_array(value.get(key, default), (), f"{where}: measurement.{key}", DatasetError))
        if not s > 0:
            raise DatasetError(f"{where}: measurement.{key}: must be > 0, got {s}")
        sig[key] = s
    frame = validate.text(value.get("frame", "tracker"), f"{where}: measurement.frame", DatasetError, max_len=128)
    return Measurement(kind, frame, **sig)


def _parse_image_gamma(value: Any, where: str) -> float | None:
    """``images: {gamma: g}``: the files hold light^(1/g) (2.2 for sRGB-like PNG renders and cameras with gamma
    on); the edge corner refinement linearises with v^g. None: linear (the default)."""
    if value is None:
        return None
    g = validate.mapping(value, where, DatasetError, known=IMAGES_KEYS).get("gamma")
    if g is None:
        return None
    g = validate.number(g, f"{where}.gamma", DatasetError)
    if not 0.2 <= g <= 5.0:
        raise DatasetError(f"{where}.gamma: expected 0.2 .. 5 (2.2 for sRGB-like images, 1 for linear), got {g}")
    return None if g == 1.0 else g


def _parse_detection(value: Any, where: str, target: Any, board: Any) -> dict[str, str]:
    """``detection: {method, calibration_method, circle_centres}``: force one method of the target's (the
    calibration board's) detection cascade instead of ``auto``; circle grids: ``conic`` or ``blob`` centres."""
    if value is None:
        return {}
    from fgcal.vision.board_detect import CIRCLE_CENTRES, check_board_method

    d = validate.mapping(value, where, DatasetError, known=DETECTION_KEYS)
    out: dict[str, str] = {}
    for key, what, name in (("method", target, "target"), ("calibration_method", board, "calibration_board")):
        if key in d:
            if what is None:
                raise DatasetError(f"{where}.{key}: the dataset has no {name}")
            out[key] = check_board_method(what, validate.text(d[key], f"{where}.{key}", DatasetError, max_len=64),
                                          f"{where}.{key}", DatasetError)
    if "circle_centres" in d:
        if getattr(target, "kind", "") != "circle-grid":
            raise DatasetError(f"{where}.circle_centres: applies to a circle-grid target, not "
                               f"{getattr(target, 'kind', 'marker-map')}")
        cc = validate.text(d["circle_centres"], f"{where}.circle_centres", DatasetError, max_len=16)
        if cc not in CIRCLE_CENTRES:
            raise DatasetError(f"{where}.circle_centres: expected one of {list(CIRCLE_CENTRES)} (conic: the "
                               f"perspective bias removed; blob: the dots' centroids), got {cc!r}")
        out["circle_centres"] = cc
    return out


def _parse_noise(value: Any, where: str) -> DatasetNoise:
    """``noise:`` of dataset.yaml, checked, with :data:`NOISE_DEFAULTS` for what it does not declare."""
    out: dict[str, float] = {}
    for key, v in validate.mapping(value, where, DatasetError, known=NOISE_KEYS).items():
        key = validate.text(key, f"{where}: key {validate.show(key)}", DatasetError, max_len=64)
        s = validate.number(v, f"{where}.{key}", DatasetError)
        if s == 0 and key == "joint_sigma":
            raise DatasetError(f"{where}.joint_sigma: 0 (exact encoders) cannot weight a measurement; write a "
                               "tiny sigma such as 1.0e-7 [rad], or keep your sigma and solve with --fixed-joints "
                               "(graph: joint readings taken as exact)")
        if key in TOOL_SIGMA_KEYS and s == 0:
            out[key] = s            # the reported tool poses held exactly (docs/hand-eye.md)
            continue
        if not s > 0:
            raise DatasetError(f"{where}.{key}: a sigma must be > 0, got {s}")
        out[key] = s
    given = [k for k in TOOL_SIGMA_KEYS if k in out]
    if len(given) == 1:
        other = next(k for k in TOOL_SIGMA_KEYS if k not in given)
        raise DatasetError(f"{where}.{given[0]}: the tool-pose sigmas go together: declare {other} too (or "
                           "neither: the hand-eye graph then chooses them by cross-validation)")
    held = [k for k in TOOL_SIGMA_KEYS if out.get(k) == 0]
    if held and len(held) != len(TOOL_SIGMA_KEYS):
        other = next(k for k in TOOL_SIGMA_KEYS if k not in held)
        raise DatasetError(f"{where}.{held[0]}: 0 holds the reported tool poses exactly, which needs "
                           f"{other}: 0 too (got {out.get(other, 'nothing')})")
    return DatasetNoise(joint_sigma_rad=out.get("joint_sigma", NOISE_DEFAULTS.joint_sigma_rad),
                        pixel_sigma_px=out.get("pixel_sigma", NOISE_DEFAULTS.pixel_sigma_px),
                        tool_sigma_m=out.get("tool_sigma_m"), tool_sigma_rad=out.get("tool_sigma_rad"))


@dataclass(frozen=True)
class _SampleTable:
    """samples.csv as read: the header, its column index, the stripped cells (m, c) and their line numbers."""

    path: Path
    header: list[str]
    col: dict[str, int]
    cells: np.ndarray
    lines: np.ndarray

    def where(self, i: int) -> str:
        return f"{self.path} line {self.lines[i]}"

    def numeric(self, columns: list[str], what: str) -> np.ndarray:
        """(m, len(columns)) finite numbers within ±MAX_ABS_VALUE, or a DatasetError naming the line and column."""
        m = len(self.cells)
        out = np.empty((m, len(columns)))
        for j, c in enumerate(columns):
            for i in range(m):
                try:
                    out[i, j] = float(self.cells[i, self.col[c]])
                except ValueError:
                    raise DatasetError(f"{self.where(i)}: column {c!r}: expected a number ({what}), "
                                       f"got {self.cells[i, self.col[c]]!r}") from None
        for bad, rule in ((~np.isfinite(out), "must be finite"), (np.abs(out) > MAX_ABS_VALUE,
                                                                  f"must be within ±{MAX_ABS_VALUE:g}")):
            if bad.any():
                i, j = np.argwhere(bad)[0]
                raise DatasetError(f"{self.where(i)}: column {columns[j]!r} is {self.cells[i, self.col[columns[j]]]} "
                                   f"({what} {rule})")
        return out


def _read_table(path: Path) -> _SampleTable:
    """The rows of samples.csv: a header without duplicates and at least one row, each with the header's length."""
    if not path.exists():
        raise DatasetError(f"{path}: file not found (one row per image or measurement is required)")
    rows = validate.read_csv(path, DatasetError)
    if not rows:
        raise DatasetError(f"{path}: empty file; expected a header row and one row per sample")
    header = [c.strip() for c in rows[0][1]]
    body = rows[1:]
    if not body:
        raise DatasetError(f"{path}: no sample rows after the header")
    dup = sorted({c for c in header if header.count(c) > 1})
    if dup:
        raise DatasetError(f"{path}: duplicate column(s) {dup}")
    for lineno, r in body:
        if len(r) != len(header):
            raise DatasetError(f"{path} line {lineno}: expected {len(header)} fields like the header, got {len(r)}")
    return _SampleTable(path, header, {c: k for k, c in enumerate(header)},
                        np.array([[c.strip() for c in r] for _, r in body], dtype=object),
                        np.array([lineno for lineno, _ in body]))


def _image_names(t: _SampleTable, measurement: Measurement | None) -> np.ndarray:
    """The image column (file names under images/, relative, inside the dataset); empty names for tracker data."""
    if measurement is not None:
        return np.array([""] * len(t.cells))
    if "image" not in t.col:
        raise DatasetError(f"{t.path}: missing column 'image' (file name under images/)")
    image = t.cells[:, t.col["image"]].astype(str)
    empty = np.nonzero(image == "")[0]
    if len(empty):
        raise DatasetError(f"{t.where(empty[0])}: empty image name")
    for i, name in enumerate(image):
        validate.relative_path(name, t.path.parent / "images", f"{t.where(i)}: image", DatasetError)
    return image


def _joint_values(t: _SampleTable, robot: Robot | None) -> np.ndarray | None:
    """(m, n) joint readings from the columns q1..qn (None without such columns), n matching the robot."""
    q_cols = sorted((c for c in t.header if c.startswith("q") and c[1:].isdigit()), key=lambda c: int(c[1:]))
    if not q_cols:
        return None
    if q_cols != [f"q{k}" for k in range(1, len(q_cols) + 1)]:
        raise DatasetError(f"{t.path}: joint columns must be q1..qn without gaps, got {q_cols}")
    if robot is not None and len(q_cols) != robot.n_joints:
        raise DatasetError(f"{t.path}: {len(q_cols)} joint columns {q_cols[0]}..{q_cols[-1]} but the robot "
                           f"{robot.name!r} has {robot.n_joints} joints")
    return t.numeric(q_cols, "joint value [rad or m]")


def _tool_poses(t: _SampleTable, tool_format: Any) -> tuple[np.ndarray | None, tuple]:
    """(m, 4, 4) robot-reported tool poses [m] in the declared (or default) format (None without its columns),
    and the same columns under common mistakes (for the frame check)."""
    from fgcal.io.pose_formats import ToolPoseFormat, alternative_readings, tool_poses_from_columns

    tf = tool_format or ToolPoseFormat()
    if all(c in t.col for c in tf.columns):
        vals = t.numeric(list(tf.columns), f"tool pose ({tf.format}, {tf.units})")
        return tool_poses_from_columns(tf, vals, t.lines, str(t.path)), tuple(alternative_readings(tf, vals))
    if tf.declared:
        missing = [c for c in tf.columns if c not in t.col]
        raise DatasetError(f"{t.path}: dataset.yaml declares tool_poses format {tf.format!r}, which needs the "
                           f"column(s) {missing}")
    return None, ()


def _measurements(t: _SampleTable, measurement: Measurement) -> np.ndarray:
    """Tracker measurements: (m, 4, 4) poses or (m, 3) points [m]."""
    pose = measurement.type is MeasurementType.POSE
    cols = MEAS_POSE_COLUMNS if pose else MEAS_POINT_COLUMNS
    missing = [c for c in cols if c not in t.col]
    if missing:
        raise DatasetError(f"{t.path}: measurement type {measurement.type.value!r} needs column(s) {missing}")
    vals = t.numeric(list(cols), "measurement [m]")
    return _poses_from_rows(vals, t.path, t.lines, "meas_q*") if pose else vals


def _pose_ids_and_split(t: _SampleTable) -> tuple[np.ndarray, np.ndarray]:
    """The pose_id column (default: one configuration per row) and the split column (default: empty)."""
    m = len(t.cells)
    if "pose_id" in t.col:
        pose_id = np.array([validate.integer_cell(t.cells[i, t.col["pose_id"]], f"{t.where(i)}: pose_id",
                                                  DatasetError, low=0, high=validate.MAX_INT) for i in range(m)])
    else:
        pose_id = np.arange(m)
    split = t.cells[:, t.col["split"]].astype(str) if "split" in t.col else np.array([""] * m)
    bad = np.nonzero(~np.isin(split, (*SPLITS, "")))[0]
    if len(bad):
        raise DatasetError(f"{t.where(bad[0])}: split must be 'calibration' or 'validation', got {split[bad[0]]!r}")
    return pose_id, split


def _read_samples(path: Path, robot: Robot | None, measurement: Measurement | None, tool_format: Any = None
                  ) -> Samples:
    """samples.csv: the table, then its image, joint, tool-pose, measurement, pose-id and split columns."""
    t = _read_table(path)
    image = _image_names(t, measurement)
    joints = _joint_values(t, robot)
    T_tool, alternatives = _tool_poses(t, tool_format)
    if joints is None and T_tool is None:
        raise DatasetError(f"{path}: needs joint columns q1..qn or tool-pose columns {', '.join(TOOL_POSE_COLUMNS)}")
    if joints is not None and robot is None:
        raise DatasetError(f"{path}: has joint columns but dataset.yaml names no robot")
    measured = _measurements(t, measurement) if measurement is not None else None
    pose_id, split = _pose_ids_and_split(t)
    if measurement is None:
        dup = [n for n in set(image.tolist()) if (image == n).sum() > 1]
        if dup:
            raise DatasetError(f"{path}: image {sorted(dup)[0]!r} is listed more than once")
    return Samples(image, pose_id, split, joints, T_tool, measured, t.lines, alternatives)


def _poses_from_rows(vals: np.ndarray, path: Path, lines: np.ndarray, qname: str) -> np.ndarray:
    q = vals[:, 3:7]
    norm = np.linalg.norm(q, axis=1)
    bad = np.nonzero(np.abs(norm - 1) > 1e-3)[0]
    if len(bad):
        raise DatasetError(f"{path} line {lines[bad[0]]}: quaternion ({qname}) has norm {norm[bad[0]]:.6g}, "
                           "expected 1 (w, x, y, z order)")
    return np.stack([make_transform(matrix_from_quat_wxyz(qi), p) for qi, p in zip(q, vals[:, :3], strict=True)])


def _load_truth(path: Path, root: Path, m: int) -> Truth:
    data = _mapping(read_yaml(path, DatasetError), str(path))
    where = str(path)
    robot = _load_robot_entry(data.get("robot"), where, root) if "robot" in data else None
    def is_transform(k: Any) -> bool:
        return isinstance(k, str) and k.startswith("T_")

    transforms = {k: pose_from_yaml(v, f"{where}: {k}", DatasetError) for k, v in data.items() if is_transform(k)}
    markers = {}
    if "markers" in data:
        for k, v in _mapping(data["markers"], f"{where}: markers").items():
            i = validate.marker_id(k, f"{where}: markers", DatasetError, MAX_FEATURE_IDS, "a marker map")
            if i in markers:
                raise DatasetError(f"{where}: markers: marker id {i} given twice")
            markers[i] = pose_from_yaml(v, f"{where}: markers.{i}", DatasetError)
    camera = _parse_camera(data["camera"], f"{where}: camera") if "camera" in data else None
    joints = None
    if "joints" in data:
        joints = validate.float_array(data["joints"], (None, None), f"{where}: joints", DatasetError)
        if len(joints) != m:
            raise DatasetError(f"{where}: joints: expected {m} rows (one per sample), got shape {joints.shape}")
    known = {"robot", "markers", "camera", "joints"}
    extra = {k: v for k, v in data.items() if k not in known and not is_transform(k)}
    return Truth(robot, transforms, markers, camera, joints, extra)


# ---------------------------------------------------------------------------------------------------------
# writing

def samples_to_csv(samples: Samples) -> str:
    """samples.csv text for ``samples`` (numbers written with full precision)."""
    header: list[str] = []
    cols: list[np.ndarray] = []
    if samples.image.size and samples.image[0]:
        header.append("image")
        cols.append(samples.image.astype(object))
    header.append("pose_id")
    cols.append(samples.pose_id.astype(object))
    if np.any(samples.split != ""):
        header.append("split")
        cols.append(samples.split.astype(object))
    if samples.joints is not None:
        header += [f"q{k + 1}" for k in range(samples.joints.shape[1])]
        cols += [samples.joints[:, k] for k in range(samples.joints.shape[1])]
    for T, names in ((samples.T_base_tool, TOOL_POSE_COLUMNS), (samples.measured, MEAS_POSE_COLUMNS)):
        if T is None:
            continue
        if T.ndim == 2:  # measured points
            header += list(MEAS_POINT_COLUMNS)
            cols += [T[:, k] for k in range(3)]
            continue
        quat = np.stack([quat_wxyz_from_matrix(R) for R in T[:, :3, :3]])
        header += list(names)
        cols += [T[:, 0, 3], T[:, 1, 3], T[:, 2, 3]] + [quat[:, k] for k in range(4)]
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(header)
    for i in range(len(samples)):
        w.writerow([repr(float(c[i])) if isinstance(c[i], float | np.floating) else c[i] for c in cols])
    return out.getvalue()


def write_dataset_files(root: str | Path, dataset_yaml: dict, samples: Samples, truth: dict | None = None) -> Path:
    """Write dataset.yaml, samples.csv (and truth.yaml) into ``root`` atomically; images are written by the caller."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    atomic_write_text(root / "samples.csv", samples_to_csv(samples))
    if truth is not None:
        atomic_write_text(root / "truth.yaml", dump_yaml(truth))
    atomic_write_text(root / "dataset.yaml", dump_yaml({"format": FORMAT, **dataset_yaml}))
    return root


def truth_to_mapping(robot: Robot | None = None, transforms: dict[str, np.ndarray] | None = None,
                     markers: dict[int, np.ndarray] | None = None, camera: Camera | None = None,
                     joints: np.ndarray | None = None, **extra: Any) -> dict:
    """The truth.yaml mapping (exact matrices so the truth round-trips bit-exactly)."""
    out: dict[str, Any] = {}
    if robot is not None:
        out["robot"] = robot_to_mapping(robot)
    for k, T in (transforms or {}).items():
        out[k] = pose_to_yaml(T, exact=True)
    if markers:
        out["markers"] = {int(k): pose_to_yaml(T, exact=True) for k, T in sorted(markers.items())}
    if camera is not None:
        out["camera"] = camera.to_dict()
    if joints is not None:
        out["joints"] = [[float(x) for x in row] for row in joints]
    out.update(extra)
    return out
