"""The cell a pose plan is made for: robot, setup, camera, target and rough hand-eye, and how they are read.

A :class:`PlanCell` holds *nominal* (rough) values only: planning happens before any data is recorded. It is
built directly, from a dataset folder (``dataset.yaml`` with ``camera:`` and both ``initial:`` hand-eye poses)
or from a simulation config (``format: fgcal-sim/1``, whose nominal scene it takes).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgcal.errors import InputError
from fgcal.io.dataset import NOISE_DEFAULTS
from fgcal.kinematics.robot import Robot
from fgcal.kinematics.setup import Setup, get_setup
from fgcal.solvers.core.inputs import dataset_marker_map
from fgcal.vision.camera import Camera
from fgcal.vision.corner_quality import NOISE_MODEL, corner_sigma_px, marker_view_geometry
from fgcal.vision.targets import MarkerMap

#: RMS of a marker's scale error (all four corners off along the rays from its centre, one number per marker)
#: vs the view angle, ``a / cos(angle) ** q`` [-], per refinement method. Measured by PLAN2 (2026-12-15) on the
#: rendered RAM cell (configs/sim/paper_ur5_ram.yaml, seeds 0-2, 2 x 20 + 30 images each, 1 104 edge-fitted
#: markers against truth): 0.030 % RMS below 20°, 0.071 % at 35-45°, 0.137 % at 45-55°, 0.214 % at 55-60°;
#: least-squares fit a = 3.2e-4, q = 3. It is correlated over the marker's corners, so white corner noise
#: does not describe it: a marker's apparent size (its depth) is less certain than its corners suggest.
MARKER_SCALE_NOISE = {"edge": (3.2e-4, 3.0)}

#: per-axis noise [px] of OpenCV's saddle-corner refinement (chessboard / ChArUco corners) on images, used for
#: point features when the cell has an image noise model: docs/vision.md measures 0.064 / 0.084 px (chessboard)
#: and 0.066 / 0.059 px (ChArUco) RMS against truth on renders (0.04 px on the eye-in-hand chessboard config)
SADDLE_SIGMA_PX = 0.06


@dataclass(frozen=True)
class PlanCell:
    """A calibration cell as far as it is known before calibrating.

    Attributes:
        robot: nominal robot (its joint limits bound the candidates).
        setup: the camera setup (eye-to-hand: camera fixed, target on the tool; eye-in-hand; a name is parsed on
            construction).
        camera: intrinsics. marker_map: the target as a marker map (boards converted).
        X_base_side: T_base_cam (eye-to-hand) or T_base_target (eye-in-hand), rough [m].
        X_tool_side: T_tool_target (eye-to-hand) or T_tool_cam (eye-in-hand), rough [m].
        pixel_sigma_px: corner noise [px]; joint_sigma_rad: encoder noise [rad].
        noise_model: None (every corner has ``pixel_sigma_px``) or a corner refinement method (``"edge"``,
            ``"subpix"``, ...): each marker's corners then get that detector's measured noise for its size and
            obliqueness (:func:`fgcal.vision.corner_quality.corner_sigma_px`), as ``fgcal solve`` weights them.
        scale_noise: with a noise model that has a measured :data:`MARKER_SCALE_NOISE` (``edge``), add each
            marker's correlated scale error to its corner covariance (rank one per marker); False: white corners.
        point_sigma_px: per-axis noise [px] of point features (saddle corners) when a noise model is set
            (default :data:`SADDLE_SIGMA_PX`, measured; ``--pixel-sigma`` sets it too).
    """

    robot: Robot
    setup: Setup
    camera: Camera
    marker_map: MarkerMap
    X_base_side: np.ndarray
    X_tool_side: np.ndarray
    pixel_sigma_px: float = NOISE_DEFAULTS.pixel_sigma_px
    joint_sigma_rad: float = NOISE_DEFAULTS.joint_sigma_rad
    noise_model: str | None = None
    scale_noise: bool = True
    point_sigma_px: float = SADDLE_SIGMA_PX

    def __post_init__(self) -> None:
        object.__setattr__(self, "setup", get_setup(self.setup))   # InputError naming the known setups
        if not self.pixel_sigma_px > 0 or not self.joint_sigma_rad > 0:
            raise InputError(f"the corner noise (pixel sigma, --pixel-sigma) and the encoder noise must be > 0, got "
                             f"{self.pixel_sigma_px} px and {self.joint_sigma_rad} rad")
        for name in ("X_base_side", "X_tool_side"):
            T = np.asarray(getattr(self, name), float)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise InputError(f"{name} must be a finite 4x4 transform, got shape {T.shape}")
            object.__setattr__(self, name, T)
        if self.noise_model is not None and self.noise_model not in NOISE_MODEL:
            raise InputError(f"noise_model (--corner-noise) must be None ('constant') or one of {sorted(NOISE_MODEL)}, "
                             f"got {self.noise_model!r}")

    def corner_sigmas(self, corners_px: np.ndarray) -> np.ndarray:
        """(k,) per-axis noise [px] of features observed at pixels (k, P, 2): the noise model for markers
        (P = 4), ``point_sigma_px`` for point features (saddle corners) of an image cell, the constant
        ``pixel_sigma_px`` without a noise model."""
        if self.noise_model is not None and np.ndim(corners_px) == 3 and np.shape(corners_px)[1] == 1:
            return np.full(len(corners_px), self.point_sigma_px)
        if self.noise_model is None or len(corners_px) == 0 or np.shape(corners_px)[1] != 4:
            return np.full(len(corners_px), self.pixel_sigma_px)
        side, angle = marker_view_geometry(np.asarray(corners_px, float))
        return corner_sigma_px(angle, side, self.noise_model)

    @property
    def models_marker_scale(self) -> bool:
        """True when the markers' correlated scale error is part of the corner noise (see ``scale_noise``)."""
        return bool(self.scale_noise and self.noise_model in MARKER_SCALE_NOISE
                    and self.marker_map.points_per_feature == 4)

    def marker_scale_sigmas(self, corners_px: np.ndarray) -> np.ndarray | None:
        """(k,) RMS scale error [-] of markers observed at pixels (k, 4, 2) (:data:`MARKER_SCALE_NOISE`), or None
        when the cell models white corners only (no noise model, no measured scale error, or points)."""
        if not self.models_marker_scale or np.shape(corners_px)[1:2] != (4,):
            return None
        a, q = MARKER_SCALE_NOISE[self.noise_model]
        _, angle = marker_view_geometry(np.asarray(corners_px, float))
        return a / np.maximum(np.cos(np.minimum(np.abs(angle), np.pi / 2)), 1e-9) ** q

    @property
    def hand_eye(self) -> dict[str, np.ndarray]:
        """The rough hand-eye pair by its names in results."""
        return self.setup.named(self.X_base_side, self.X_tool_side)

    def T_cam_target(self, T_base_tool: np.ndarray) -> np.ndarray:
        """(m, 4, 4) target pose in the camera for tool poses (m, 4, 4) [m]."""
        return self.setup.T_cam_target(T_base_tool, self.X_base_side, self.X_tool_side)


def cell_from_dataset(ds) -> PlanCell:  # noqa: ANN001 - fgcal.io.dataset.Dataset
    """The cell of a dataset: its robot, setup, camera, target and ``initial:`` hand-eye poses."""
    where = ds.root / "dataset.yaml"
    if ds.robot is None:
        raise InputError(f"{where}: no robot given; planning needs the robot model")
    if ds.camera is None:
        raise InputError(f"{where}: planning needs the intrinsics under 'camera:' (rough values are enough)")
    b, t = ds.setup.hand_eye_names
    missing = [k for k in (b, t) if k not in ds.initial]
    if missing:
        raise InputError(f"{where}: planning needs rough hand-eye poses: add {missing} under 'initial:'")
    noise_model = "edge" if (ds.root / "images").is_dir() else None   # fgcal solve's default refinement
    return PlanCell(ds.robot, ds.setup, ds.camera, dataset_marker_map(ds), ds.initial[b], ds.initial[t],
                    float(ds.noise.pixel_sigma_px), float(ds.noise.joint_sigma_rad), noise_model)


def cell_from_scene(scene) -> PlanCell:  # noqa: ANN001 - fgcal.sim.scene.Scene
    """The nominal cell of a simulated scene (nominal robot and map; the scene's hand-eye as rough values)."""
    return PlanCell(scene.robot_nominal, scene.setup, scene.camera, scene.marker_map_nominal, scene.T_base_side,
                    scene.T_tool_side)


def load_cell(path: str | Path) -> tuple[PlanCell, dict]:
    """A cell from a dataset folder / its dataset.yaml, or from a simulation config.

    Returns the cell and hints for sampling (``q_center``, ``q_spread``, ``min_markers`` — markers / features
    every pose must show — and ``max_view_angle_deg``, the simulator's view-angle rule that count is made with, of a
    simulation config, else empty).
    """
    from fgcal.io.yamlio import read_yaml

    p = Path(path)
    if p.is_dir() or p.name == "dataset.yaml":
        from fgcal.io.dataset import load_dataset

        return cell_from_dataset(load_dataset(p)), {}
    data = read_yaml(p, InputError)
    if isinstance(data, dict) and data.get("format") == "fgcal-sim/1":
        from fgcal.sim.simulate import load_sim_config

        cfg = load_sim_config(p)
        cell = cell_from_scene(cfg.scene)
        cell = PlanCell(cell.robot, cell.setup, cell.camera, cell.marker_map, cell.X_base_side, cell.X_tool_side,
                        cfg.pixel_noise_px, cfg.joint_noise_rad, "edge" if cfg.mode == "images" else None)
        return cell, {"q_center": cfg.q_center, "q_spread": cfg.q_spread, "min_markers": cfg.min_markers,
                      "max_view_angle_deg": float(np.degrees(cfg.scene.max_view_angle_rad))}
    raise InputError(f"{p}: expected a dataset folder, its dataset.yaml, or a simulation config "
                     "(format: fgcal-sim/1)")
