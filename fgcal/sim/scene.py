"""A simulated calibration cell: true robot, camera, target, hand-eye, and what the camera sees.

Used by ``fgcal simulate`` (rendered images or corner-level data) and by studies and tests that need
corner observations with known truth but no images.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fgcal.errors import InputError
from fgcal.kinematics.lie import exp_se3, make_transform
from fgcal.kinematics.robot import Robot
from fgcal.kinematics.setup import EYE_TO_HAND, Setup, get_setup
from fgcal.sim.render import unfolded
from fgcal.vision.camera import Camera
from fgcal.vision.targets import MarkerMap, face_normals_target


def look_at(eye_m: np.ndarray, target_m: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """T_base_cam of a camera at ``eye_m`` looking at ``target_m`` (OpenCV frame: z forward, y down)."""
    eye, tgt = np.asarray(eye_m, float), np.asarray(target_m, float)
    z = tgt - eye
    if np.linalg.norm(z) < 1e-9:
        raise InputError("look_at: eye and target coincide")
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.column_stack([x, y, z]), eye)


@dataclass(frozen=True)
class Scene:
    """Everything true about a simulated cell, either setup (:class:`fgcal.kinematics.setup.Setup`).

    Attributes:
        robot_nominal, robot_actual: the model given to the solvers and the robot that moves.
        camera: true intrinsics. marker_map_nominal / marker_map_true: the target as designed / as built.
        T_base_cam, T_tool_target: true hand-eye [m]. For ``setup=EYE_IN_HAND`` they hold the mirrored
            pair: ``T_base_cam`` is T_tool_cam (camera on the tool) and ``T_tool_target`` is T_base_target;
            :attr:`T_base_side` / :attr:`T_tool_side` name them by the setup.
        max_view_angle_rad: markers seen more obliquely are not observed; border_px: image margin [px].
        board: the printed board (chessboard / ChArUco / ArUco grid spec) when the target is one, else None;
            T_board_target: the solvers' target frame in the board's own (OpenCV) frame.
        lens: the true lens when it has terms beyond ``camera``'s model (:class:`fgcal.sim.lens.TrueLens`),
            else None: true pixels are ``lens.project``, ``camera`` is then its closest 5-coefficient camera.
        points_true_target: feature id -> (P, 3) exact true points in the target frame when the target is not
            what ``marker_map_true``'s rigid poses say (a bent or rescaled board, :mod:`fgcal.sim.effects`).
    """

    robot_nominal: Robot
    robot_actual: Robot
    camera: Camera
    marker_map_nominal: MarkerMap
    marker_map_true: MarkerMap
    T_base_cam: np.ndarray
    T_tool_target: np.ndarray
    setup: Setup = EYE_TO_HAND             # a name is parsed on construction
    max_view_angle_rad: float = float(np.radians(70.0))
    border_px: float = 3.0
    min_marker_side_px: float = 10.0
    board: Any = None
    T_board_target: np.ndarray | None = None
    lens: Any = None
    points_true_target: dict[int, np.ndarray] | None = None

    @property
    def true_camera(self) -> Any:
        """What true pixels are projected with: the lens if set, else the camera (both have ``project``)."""
        return self.camera if self.lens is None else self.lens

    def __post_init__(self) -> None:
        object.__setattr__(self, "setup", get_setup(self.setup))

    @property
    def T_base_side(self) -> np.ndarray:
        """T_base_cam (eye-to-hand) or T_base_target (eye-in-hand) [m]."""
        return self.T_tool_target if self.setup.camera_on_tool else self.T_base_cam

    @property
    def T_tool_side(self) -> np.ndarray:
        """T_tool_target (eye-to-hand) or T_tool_cam (eye-in-hand) [m]."""
        return self.T_base_cam if self.setup.camera_on_tool else self.T_tool_target

    def T_cam_target(self, q_true: np.ndarray) -> np.ndarray:
        """(m, 4, 4) true target poses in the camera for true joint values (m, n)."""
        T = self.robot_actual.fk(np.atleast_2d(q_true))
        return self.setup.T_cam_target(T, self.T_base_side, self.T_tool_side)

    @property
    def hand_eye(self) -> dict[str, np.ndarray]:
        """The true hand-eye pair by its names in results (setup-dependent)."""
        return self.setup.named(self.T_base_side, self.T_tool_side)

    def _normals_target(self, ids: list[int]) -> np.ndarray:
        """(k, 3) outward normals of the features: the printed side of a board, else each marker's z."""
        if self.T_board_target is not None:   # OpenCV board frame: the printed side faces -z
            n = self.T_board_target[:3, :3].T @ np.array([0.0, 0.0, -1.0])
            return np.tile(n, (len(ids), 1))
        normals = face_normals_target(self.marker_map_true)
        return np.stack([normals[i] for i in ids])

    def visible_corners(self, T_cam_target: np.ndarray) -> dict[int, np.ndarray]:
        """Feature id -> (P, 2) true pixels of the features (markers: 4 corners; saddle corners: 1) the camera
        can observe in one pose.

        A feature is observed when it faces the camera within ``max_view_angle_rad``, all its points are in
        the image (with ``border_px`` margin) and, for markers, its shortest side is at least
        ``min_marker_side_px``, and every point's pixel comes from the lens's principal branch (not folded in from
        beyond the field of view, :func:`fgcal.sim.render.unfolded`). The targets are convex, so front-facing
        markers never hide each other. In a map of both ChArUco feature kinds (``features: both`` / ``auto``,
        every marker corner its own feature) a marker's corners are observed together or not at all, as a
        detector finds a marker.
        """
        mm = self.marker_map_true
        ids = mm.ids
        if self.points_true_target is None:
            corners_t = mm.corners_target(ids)                                # (k, P, 3)
        else:
            corners_t = np.stack([self.points_true_target[i] for i in ids])
        R, t = T_cam_target[:3, :3], T_cam_target[:3, 3]
        corners_c = corners_t @ R.T + t
        normals = self._normals_target(ids) @ R.T                            # (k, 3)
        centres = corners_c.mean(axis=1)
        view = -centres / np.linalg.norm(centres, axis=1, keepdims=True)
        cos_angle = np.sum(normals * view, axis=1)
        ok = (cos_angle > np.cos(self.max_view_angle_rad)) & np.all(corners_c[:, :, 2] > 0.05, axis=1)
        cam, b = self.true_camera, self.border_px
        cand = np.nonzero(ok)[0]
        px = cam.project(corners_c[cand])                                    # (c, P, 2), per point as one by one
        inside = np.all((px[..., 0] >= b) & (px[..., 0] <= self.camera.width - 1 - b)
                        & (px[..., 1] >= b) & (px[..., 1] <= self.camera.height - 1 - b), axis=1)
        # a point far outside the field of view can be folded into the image by the distortion polynomial
        if inside.any():
            P = px.shape[1]
            inside[inside] = np.all(unfolded(cam, px[inside].reshape(-1, 2), corners_c[cand[inside]].reshape(-1, 3))
                                    .reshape(-1, P), axis=1)
        side = (np.linalg.norm(np.roll(px, -1, axis=1) - px, axis=2).min(axis=1) if px.shape[1] > 1
                else np.full(len(cand), np.inf))
        keep = inside & (side >= self.min_marker_side_px)
        out = {int(ids[k]): px[j] for j, k in enumerate(cand) if keep[j]}
        return _whole_marker_quads(out)

    def sample_configurations(self, m: int, rng: np.random.Generator, q_center: np.ndarray,
                              q_spread: np.ndarray, min_markers: int = 4, max_tries: int = 200) -> np.ndarray:
        """(m, n) true joint values around ``q_center`` (± ``q_spread``, uniform, within limits) in which at
        least ``min_markers`` markers are observed. Raises InputError if the acceptance rate is too low."""
        q_center, q_spread = np.asarray(q_center, float), np.asarray(q_spread, float)
        n = self.robot_actual.n_joints
        if q_center.shape != (n,) or q_spread.shape != (n,):
            raise InputError(f"q_center and q_spread need {n} values each")
        lim = self.robot_actual.limits
        out: list[np.ndarray] = []
        tries = 0
        while len(out) < m:
            tries += 1
            if tries > max_tries * max(m, 1):
                raise InputError(f"only {len(out)} of {m} random configurations show >= {min_markers} markers "
                                 f"after {tries} tries: move the camera or widen/narrow the joint spread")
            batch = q_center + rng.uniform(-1, 1, (64, n)) * q_spread
            batch = batch[np.all((batch >= lim[:, 0]) & (batch <= lim[:, 1]), axis=1)]
            for q, T in zip(batch, self.T_cam_target(batch), strict=True):
                if len(out) < m and len(self.visible_corners(T)) >= min_markers:
                    out.append(q)
        return np.array(out)


def board_frame_offset(board: Any, marker_map: MarkerMap) -> np.ndarray:
    """T_board_target: the frame of ``marker_map`` (the board as the solvers see it) in the board's own frame.

    Fitted to the features' points (saddle corners: ``board.corners_board()`` by id; markers: the marker
    corners; a ChArUco ``features: both`` / ``auto`` map: both by their ids), so it holds whichever frame
    convention the board-to-map conversion uses.
    """
    from fgcal.vision.boards import is_marker_corner_id, marker_corner_ids

    ids = marker_map.ids
    pts_t = marker_map.corners_target(ids)                    # (k, P, 3)
    if pts_t.shape[1] == 1:      # saddle corners by id (and a ChArUco both map's marker corners by their ids)
        ids_a = np.asarray(ids, int)
        is_m = is_marker_corner_id(ids_a)
        pts = np.zeros((len(ids_a), 3))
        pts[~is_m] = np.asarray(board.corners_board(), float)[ids_a[~is_m]]
        if is_m.any():
            bid, bc = board.marker_corners_board()
            lookup = dict(zip(marker_corner_ids(bid).ravel().tolist(), np.asarray(bc, float).reshape(-1, 3),
                              strict=True))
            pts[is_m] = np.stack([lookup[int(i)] for i in ids_a[is_m]])
        pts_b = pts[:, None, :]
    else:
        bid, bc = board.marker_corners_board()
        lookup = {int(i): c for i, c in zip(bid, bc, strict=True)}
        pts_b = np.stack([lookup[i] for i in ids])
    a, b = pts_t.reshape(-1, 3), pts_b.reshape(-1, 3)
    from fgcal.kinematics.lie import kabsch

    T = kabsch(b, a)
    if np.abs(a @ T[:3, :3].T + T[:3, 3] - b).max() > 1e-6:
        raise InputError("board_frame_offset: the marker map is not a rigid copy of the board")
    return T


def perturb_marker_map(mm: MarkerMap, rng: np.random.Generator, sigma_rad: float, sigma_m: float) -> MarkerMap:
    """The target "as built": every non-reference marker moved by a small random pose error."""
    from dataclasses import replace

    poses = {}
    for i, T in mm.T_target_marker.items():
        if i == mm.reference_marker:
            poses[i] = T.copy()
        else:
            d = np.concatenate([rng.normal(0, sigma_rad, 3), rng.normal(0, sigma_m, 3)])
            poses[i] = T @ exp_se3(d)
    return replace(mm, T_target_marker=poses)


def _whole_marker_quads(seen: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
    """``seen`` without the marker corners (``features: both`` ids) whose marker is not seen with all 4 corners."""
    from fgcal.vision.boards import is_marker_corner_id, marker_of_corner_id

    ids = np.array(sorted(seen), int)
    corner_ids = ids[is_marker_corner_id(ids)]
    markers = marker_of_corner_id(corner_ids)
    m, n = np.unique(markers, return_counts=True)      # a marker's corner ids are distinct: 4 means all seen
    drop = set(corner_ids[np.isin(markers, m[n < 4])].tolist())
    return {i: px for i, px in seen.items() if i not in drop} if drop else seen
