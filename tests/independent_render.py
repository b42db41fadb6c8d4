"""Independent renders: datasets made WITHOUT fgcal's renderer, to test fgcal on images it did not draw.

Nothing here imports fgcal's rendering or camera code (``fgcal/sim/render.py``, ``fgcal.vision.camera``):
the images come from OpenCV and numpy only, from the documented conventions (docs/conventions.md,
docs/targets.md), and fgcal is used only for the robot model (``fgcal.load_robot``, FK, the paper's eq. 46
error injection ``fgcal.sim.robots.perturb_robot``) and to write the dataset files.

Renderer (:func:`render_board`):
1. board texture: ``cv2.aruco.CharucoBoard.generateImage`` (ChArUco) or a numpy chessboard, an integer number
   of texture pixels per square, one square of white margin; texture pixel centre ``i`` is board coordinate
   ``(i + 0.5 - margin) / px_per_m`` (OpenCV's board frame: origin at the outer top-left corner of the top-left
   square, x right, y down, z into the board);
2. the exact plane-to-image homography ``K_s [r1 r2 t] A`` (``A``: texture pixels -> board metres) applied with
   ``cv2.warpPerspective`` into an ideal (undistorted) canvas at ``supersample`` x resolution;
3. lens distortion: for every supersampled *distorted* pixel its undistorted position (``cv2.undistortPoints``
   run to convergence, checked against ``cv2.projectPoints``), applied with ``cv2.remap``;
4. ``cv2.resize(INTER_AREA)`` back to the camera resolution (box antialiasing), an uneven illumination gain
   (linear ramp + vignetting), Gaussian blur (in linear light), a gamma, sensor noise, uint8, optional JPEG.
True corner pixels are ``cv2.projectPoints`` of the board corners (ChArUco: ``getChessboardCorners()``).

Datasets (``make``): (a) eye-in-hand 9x6 chessboard fixed in the cell, joints; (b) eye-to-hand 7x5 ChArUco on
the tool, joints; (c) hand-eye only, eye-in-hand 9x7 ChArUco, KUKA ``x y z a b c`` [mm, deg] tool poses;
(d) hand-eye only, eye-to-hand 9x6 chessboard on the tool, UR rotation vectors of T_tool_base [m, rad];
(e) hand-eye only, eye-in-hand 5x4 ArUco grid (marker features), fgcal's default x y z qw qx qy qz [m];
(f) eye-to-hand, the same grid printed flat but declared as a ``marker-map`` (the paper's target type; target
frame = marker 0's: centre, z out of the print), joints.
``evaluate`` scores a ``fgcal solve`` result folder against this script's truth; ``detect`` scores fgcal's
detector on the images against the true projections. Numbers: docs/independent-renders.md.

    .venv/bin/python tests/independent_render.py make --out out/indep [--which a b c] [--jpeg 92]
    .venv/bin/python tests/independent_render.py detect out/indep/a
    .venv/bin/python tests/independent_render.py evaluate out/indep/a out/indep/a-graph
    .venv/bin/python tests/independent_render.py gamma-study
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

# ---------------------------------------------------------------------------------------------------------
# small SE(3) helpers (numpy / OpenCV only, so the truth does not share fgcal's lie.py)


def make_T(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def rodrigues(rvec) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(rvec, float).reshape(3, 1))[0]


def inv_T(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    return make_T(R.T, -R.T @ t)


def pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(translation error [mm], rotation angle of R_est R_trueᵀ [deg])."""
    dR = T_est[:3, :3] @ T_true[:3, :3].T
    ang = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
    return float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]) * 1e3), float(ang)


def mat_yaml(T: np.ndarray) -> dict:
    return {"matrix": [[float(x) for x in row] for row in T]}


def yaml_pose(d: dict) -> np.ndarray:
    """A documented pose mapping ({matrix} or {xyz, quat_wxyz}) -> 4x4, read without fgcal."""
    if "matrix" in d:
        return np.array(d["matrix"], float)
    w, x, y, z = d["quat_wxyz"]
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    return make_T(R, d["xyz"])


# ---------------------------------------------------------------------------------------------------------
# boards (textures + true corners in OpenCV's board frame)


@dataclass(frozen=True)
class Board:
    """A printed board: its texture, the texture's scale and the true saddle corners in the board frame."""

    kind: str                 # "chessboard" | "charuco" | "aruco-grid"
    squares_x: int            # aruco-grid: markers_x
    squares_y: int            # aruco-grid: markers_y
    square_length: float      # [m]; aruco-grid: the marker side
    marker_length: float = 0.0
    dictionary: str = "DICT_5X5_100"
    px_per_square: int = 160  # texture resolution (aruco-grid: per marker side)
    separation: float = 0.0   # aruco-grid: gap between markers [m] (an integer number of texture pixels)

    @property
    def margin_px(self) -> int:
        return self.px_per_square          # one square of white margin

    @property
    def px_per_m(self) -> float:
        return self.px_per_square / self.square_length

    def cv_board(self) -> cv2.aruco.CharucoBoard:
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_length, self.marker_length, d)

    def cv_grid(self) -> cv2.aruco.GridBoard:
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.GridBoard((self.squares_x, self.squares_y), self.square_length, self.separation, d,
                                   np.arange(self.squares_x * self.squares_y, dtype=np.int32))

    @property
    def size_m(self) -> tuple[float, float]:
        g = self.separation
        return (self.squares_x * self.square_length + (self.squares_x - 1) * g,
                self.squares_y * self.square_length + (self.squares_y - 1) * g)

    def texture(self) -> np.ndarray:
        """float32 reflectance image (0 black .. 1 white) of the board with its margin."""
        p, m = self.px_per_square, self.margin_px
        w, h = (int(round(v * self.px_per_m)) + 2 * m for v in self.size_m)
        if self.kind == "aruco-grid":
            img = self.cv_grid().generateImage((w, h), marginSize=m, borderBits=1)
        elif self.kind == "charuco":
            img = self.cv_board().generateImage((w, h), marginSize=m, borderBits=1)
        else:   # numpy chessboard, top-left square black (docs/targets.md)
            i = (np.arange(w) - m) // p
            j = (np.arange(h) - m) // p
            inside = ((i[None, :] >= 0) & (i[None, :] < self.squares_x)
                      & (j[:, None] >= 0) & (j[:, None] < self.squares_y))
            img = np.where(inside & ((i[None, :] + j[:, None]) % 2 == 0), 0, 255).astype(np.uint8)
        return img.astype(np.float32) / 255.0

    def corners(self) -> np.ndarray:
        """(N, 3) true inner corners in the board frame [m], id = row * (squares_x - 1) + column;
        aruco-grid: (4 M, 3) the marker corners, marker by marker in OpenCV order (``getObjPoints()``)."""
        if self.kind == "aruco-grid":
            return np.asarray(self.cv_grid().getObjPoints(), float).reshape(-1, 3)
        if self.kind == "charuco":
            return np.asarray(self.cv_board().getChessboardCorners(), float).reshape(-1, 3)
        s = self.square_length
        gx, gy = np.meshgrid(np.arange(1, self.squares_x), np.arange(1, self.squares_y))
        return np.column_stack([gx.ravel() * s, gy.ravel() * s, np.zeros(gx.size)])

    def outline(self) -> np.ndarray:
        """(4, 3) outer corners of the squares / markers (without margin) [m]."""
        w, h = self.size_m
        return np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0]], float)

    def target_yaml(self) -> dict:
        if self.kind == "aruco-grid":
            return {"type": "aruco-grid", "markers_x": self.squares_x, "markers_y": self.squares_y,
                    "marker_length": self.square_length, "marker_separation": self.separation,
                    "dictionary": self.dictionary, "first_id": 0}
        if self.kind == "charuco":
            return {"type": "charuco", "squares_x": self.squares_x, "squares_y": self.squares_y,
                    "square_length": self.square_length, "marker_length": self.marker_length,
                    "dictionary": self.dictionary}
        return {"type": "chessboard", "squares_x": self.squares_x, "squares_y": self.squares_y,
                "square_length": self.square_length}


# ---------------------------------------------------------------------------------------------------------
# camera and renderer


@dataclass(frozen=True)
class Cam:
    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray      # k1 k2 p1 p2 k3

    def project(self, T_cam_board: np.ndarray, pts: np.ndarray) -> np.ndarray:
        rvec = cv2.Rodrigues(T_cam_board[:3, :3])[0]
        px, _ = cv2.projectPoints(np.asarray(pts, np.float64).reshape(-1, 1, 3), rvec, T_cam_board[:3, 3],
                                  self.K, self.dist)
        return px.reshape(-1, 2)

    def to_yaml(self) -> dict:
        return {"width": self.width, "height": self.height, "fx": float(self.K[0, 0]), "fy": float(self.K[1, 1]),
                "cx": float(self.K[0, 2]), "cy": float(self.K[1, 2]), "dist": [float(x) for x in self.dist]}


@dataclass(frozen=True)
class Look:
    """Image formation settings (grey levels are of the 0..255 output)."""

    supersample: int = 4
    black: float = 30.0
    white: float = 225.0
    background: float = 0.45        # reflectance outside the board
    gradient: float = 0.35          # illumination gain varies by this fraction across the image
    vignetting: float = 0.25        # gain loss at the image corners
    blur_sigma_px: float = 0.8
    gamma: float = 0.8              # output = 255 (linear / 255) ** gamma
    noise_sigma: float = 2.0        # grey levels, plus shot noise
    jpeg_quality: int | None = None


def _undistort_points(pts: np.ndarray, K: np.ndarray, dist: np.ndarray, P: np.ndarray | None,
                      crit: tuple) -> np.ndarray:
    """cv2.undistortPoints with iteration criteria: OpenCV 4.x spells it undistortPointsIter, 5.x undistortPoints."""
    if hasattr(cv2, "undistortPointsIter"):
        return cv2.undistortPointsIter(pts, K, dist, None, P, crit)
    return cv2.undistortPoints(pts, K, dist, None, None, P, crit)


_MAP_CACHE: dict = {}


def _distortion_maps(cam: Cam, S: int):
    """(map_x, map_y, K_canvas, canvas_size): for each supersampled distorted pixel, its position in an ideal
    (undistorted) canvas whose camera matrix is K_canvas. Pixel centres are integers at both scales:
    x_1 = (x_S + 0.5) / S - 0.5."""
    key = (cam.width, cam.height, cam.K.tobytes(), cam.dist.tobytes(), S)
    if key in _MAP_CACHE:
        return _MAP_CACHE[key]
    W, H = cam.width * S, cam.height * S
    xs = (np.arange(W, dtype=np.float64) + 0.5) / S - 0.5
    ys = (np.arange(H, dtype=np.float64) + 0.5) / S - 0.5
    gx, gy = np.meshgrid(xs, ys)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    und = _undistort_points(pts, cam.K, cam.dist, cam.K, crit).reshape(-1, 2)
    # check: distorting the undistorted points again must give the pixel back
    idx = np.linspace(0, len(und) - 1, 20000).astype(int)
    norm = (und[idx] - cam.K[:2, 2]) / np.diag(cam.K)[:2]
    back, _ = cv2.projectPoints(np.column_stack([norm, np.ones(len(idx))]).reshape(-1, 1, 3), np.zeros(3),
                                np.zeros(3), cam.K, cam.dist)
    err = np.abs(back.reshape(-1, 2) - pts.reshape(-1, 2)[idx]).max()
    if err > 1e-4:
        raise RuntimeError(f"undistortPoints did not converge: {err:.2e} px")
    US = S * (und + 0.5) - 0.5                      # supersampled ideal coordinates
    lo = np.floor(US.min(axis=0)) - 4
    hi = np.ceil(US.max(axis=0)) + 4
    size = (int(hi[0] - lo[0]), int(hi[1] - lo[1]))
    K_canvas = np.array([[S * cam.K[0, 0], 0, S * (cam.K[0, 2] + 0.5) - 0.5 - lo[0]],
                         [0, S * cam.K[1, 1], S * (cam.K[1, 2] + 0.5) - 0.5 - lo[1]], [0, 0, 1]])
    mx = (US[:, 0] - lo[0]).reshape(H, W).astype(np.float32)
    my = (US[:, 1] - lo[1]).reshape(H, W).astype(np.float32)
    _MAP_CACHE.clear()
    _MAP_CACHE[key] = (mx, my, K_canvas, size)
    return _MAP_CACHE[key]


def _illumination(cam: Cam, look: Look, rng: np.random.Generator) -> np.ndarray:
    """(H, W) gain: a random-direction linear ramp and a radial vignetting."""
    H, W = cam.height, cam.width
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    a = rng.uniform(0, 2 * np.pi)
    u = ((x - W / 2) * np.cos(a) + (y - H / 2) * np.sin(a)) / np.hypot(W, H)
    r2 = ((x - W / 2) ** 2 + (y - H / 2) ** 2) / ((W / 2) ** 2 + (H / 2) ** 2)
    return (1 + look.gradient * u) * (1 - look.vignetting * r2)


def render_board(cam: Cam, board: Board, texture: np.ndarray, T_cam_board: np.ndarray, rng: np.random.Generator,
                 look: Look = Look()) -> np.ndarray:
    """uint8 grey image of the board at pose ``T_cam_board`` [m] (module docstring for the steps)."""
    S = look.supersample
    mx, my, K_canvas, size = _distortion_maps(cam, S)
    m, ppm = board.margin_px, board.px_per_m
    A = np.array([[1 / ppm, 0, (0.5 - m) / ppm], [0, 1 / ppm, (0.5 - m) / ppm], [0, 0, 1]])
    R, t = T_cam_board[:3, :3], T_cam_board[:3, 3]
    Hm = K_canvas @ np.column_stack([R[:, 0], R[:, 1], t]) @ A
    ideal = cv2.warpPerspective(texture, Hm, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                borderValue=look.background)
    _mask_behind_camera(ideal, K_canvas, R, t, look.background)
    distorted = cv2.remap(ideal, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=look.background)
    refl = cv2.resize(distorted, (cam.width, cam.height), interpolation=cv2.INTER_AREA)
    linear = look.black + (look.white - look.black) * refl * _illumination(cam, look, rng)
    if look.blur_sigma_px > 0:
        linear = cv2.GaussianBlur(linear, (0, 0), look.blur_sigma_px)
    out = 255.0 * np.clip(linear / 255.0, 0, 1) ** look.gamma
    out = out + rng.normal(0, 1, out.shape) * np.sqrt(look.noise_sigma ** 2 + 0.02 * out)
    img = np.clip(np.round(out), 0, 255).astype(np.uint8)
    if look.jpeg_quality:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(look.jpeg_quality)])
        img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    return img


def _mask_behind_camera(ideal: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray, value: float) -> None:
    """Canvas pixels whose ray meets the board plane behind the camera show the background, not the board."""
    n = R[:, 2]
    d = float(n @ t)                                  # plane: n · p = d
    H, W = ideal.shape
    Ki = np.linalg.inv(K)
    corners = np.array([[0, 0, 1], [W - 1, 0, 1], [0, H - 1, 1], [W - 1, H - 1, 1]], float) @ Ki.T
    if np.all((corners @ n) * d > 0):
        return
    y, x = np.mgrid[0:H, 0:W]
    rays_n = (Ki[0, 0] * x + Ki[0, 2]) * n[0] + (Ki[1, 1] * y + Ki[1, 2]) * n[1] + n[2]
    ideal[rays_n * d <= 0] = value


def visible(cam: Cam, T_cam_board: np.ndarray, pts: np.ndarray, border: float = 4.0) -> np.ndarray:
    """(N,) points in front of the camera and inside the image with ``border`` px margin."""
    pc = pts @ T_cam_board[:3, :3].T + T_cam_board[:3, 3]
    px = cam.project(T_cam_board, pts)
    return (pc[:, 2] > 0.05) & np.all((px >= border) & (px <= [cam.width - 1 - border, cam.height - 1 - border]),
                                      axis=1)


def view_angle_deg(T_cam_board: np.ndarray, board: Board) -> float:
    """Angle between the board's printed-side normal (-z) and the direction to the camera [deg]."""
    c = np.r_[board.outline().mean(axis=0), 1.0]
    centre = (T_cam_board @ c)[:3]
    normal = -T_cam_board[:3, 2]
    return float(np.degrees(np.arccos(np.clip(normal @ (-centre) / np.linalg.norm(centre), -1, 1))))


# ---------------------------------------------------------------------------------------------------------
# scenes and datasets

CAMERA = Cam(1280, 720, np.array([[962.4, 0.0, 643.7], [0.0, 958.1, 357.2], [0.0, 0.0, 1.0]]),
             np.array([-0.11, 0.09, 0.0006, -0.0004, -0.02]))


@dataclass(frozen=True)
class Scenario:
    """One dataset: setup, board, where things are, how the robot moves, how the images look."""

    name: str
    setup: str                     # eye-in-hand | eye-to-hand
    board: Board
    q_center: tuple
    q_spread: tuple
    T_tool_side: np.ndarray        # T_tool_cam (eye-in-hand) or T_tool_board (eye-to-hand)
    T_cam_board_center: np.ndarray  # the board in the camera at q_center (places the base-side transform)
    samples: str = "joints"        # joints | kuka_abc
    min_corners: int = 12
    whole_board: bool = False
    max_view_deg: float = 60.0
    look: Look = Look()
    as_marker_map: bool = False    # aruco-grid printed, declared as a marker-map (target frame = marker 0's)


def _centred(board: Board, rvec, depth: float) -> np.ndarray:
    """T_cam_board with the board centre on the optical axis at ``depth`` [m], rotated by ``rvec``."""
    R = rodrigues(rvec)
    return make_T(R, np.array([0.0, 0.0, depth]) - R @ board.outline().mean(axis=0))


def scenarios(jpeg: int | None = None) -> dict[str, Scenario]:
    chess = Board("chessboard", 9, 6, 0.04)
    ch75 = Board("charuco", 7, 5, 0.04, 0.03, "DICT_5X5_100")
    ch97 = Board("charuco", 9, 7, 0.04, 0.03, "DICT_5X5_100")
    grid = Board("aruco-grid", 5, 4, 0.04, 0.0, "DICT_4X4_50", separation=0.01)
    T_tool_grid = make_T(rodrigues([np.pi, 0, 0]) @ rodrigues([-0.04, 0.03, 0.5]), [0.0, 0.0, 0.0])
    T_tool_grid[:3, 3] = np.array([-0.01, 0.005, 0.025]) - T_tool_grid[:3, :3] @ grid.outline().mean(axis=0)
    q_eih = (0.0, -1.6, 1.6, -1.6, -1.57, 0.0)
    T_tool_cam = make_T(rodrigues([0.02, -0.03, 0.015]), [0.012, 0.063, 0.047])
    T_tool_board = make_T(rodrigues([np.pi, 0, 0]) @ rodrigues([0.03, -0.02, 0.12]), [0.0, 0.0, 0.0])
    T_tool_board[:3, 3] = np.array([0.004, -0.006, 0.021]) - T_tool_board[:3, :3] @ ch75.outline().mean(axis=0)
    # hand-eye-only sets: a camera rolled by ~90 deg and a board turned on the flange (a transpose or
    # axis-order mistake anywhere shows as degrees, not hundredths)
    T_tool_cam_rolled = make_T(rodrigues([0.1, -0.2, 1.5]), [-0.03, 0.07, 0.05])
    T_tool_chess = make_T(rodrigues([np.pi, 0, 0]) @ rodrigues([0.05, 0.08, -0.9]), [0.0, 0.0, 0.0])
    T_tool_chess[:3, 3] = np.array([0.01, 0.02, 0.03]) - T_tool_chess[:3, :3] @ chess.outline().mean(axis=0)
    return {
        "a": Scenario("indep-a-eih-chessboard", "eye-in-hand", chess, q_eih, (0.25, 0.2, 0.2, 0.25, 0.25, 1.2),
                      T_tool_cam, _centred(chess, [0.05, -0.04, 0.25], 0.62), min_corners=40, whole_board=True,
                      max_view_deg=50.0, look=Look(jpeg_quality=jpeg)),
        "b": Scenario("indep-b-eth-charuco", "eye-to-hand", ch75, (0.0, -1.2, 1.8, -0.6, 1.57, 0.0),
                      (0.4, 0.3, 0.3, 0.4, 0.4, 1.2), T_tool_board, _centred(ch75, [0.12, -0.18, 0.3], 0.8),
                      look=Look(blur_sigma_px=0.9, noise_sigma=2.5, jpeg_quality=jpeg or 92)),
        "c": Scenario("indep-c-handeye-kuka", "eye-in-hand", ch97, q_eih, (0.35, 0.25, 0.25, 0.4, 0.4, 1.4),
                      T_tool_cam_rolled, _centred(ch97, [-0.04, 0.06, -0.2], 0.6), samples="kuka_abc",
                      look=Look(blur_sigma_px=1.0, gamma=0.7, jpeg_quality=jpeg)),
        "d": Scenario("indep-d-handeye-eth-chessboard-urrotvec", "eye-to-hand", chess,
                      (0.0, -1.2, 1.8, -0.6, 1.57, 0.0), (0.4, 0.3, 0.3, 0.4, 0.4, 1.4), T_tool_chess,
                      _centred(chess, [0.1, 0.15, -0.35], 0.85), samples="ur_rotvec_T_tool_base", min_corners=40,
                      whole_board=True, max_view_deg=55.0, look=Look(gradient=0.6, vignetting=0.4, jpeg_quality=jpeg)),
        "f": Scenario("indep-f-eth-planar-marker-map", "eye-to-hand", grid, (0.0, -1.2, 1.8, -0.6, 1.57, 0.0),
                      (0.4, 0.3, 0.3, 0.4, 0.4, 1.2), T_tool_grid, _centred(grid, [-0.1, 0.12, 0.25], 0.7),
                      min_corners=32, as_marker_map=True, look=Look(blur_sigma_px=0.7, jpeg_quality=jpeg)),
        "e": Scenario("indep-e-handeye-eih-grid-quat", "eye-in-hand", grid, q_eih, (0.35, 0.25, 0.25, 0.4, 0.4, 1.4),
                      T_tool_cam_rolled, _centred(grid, [0.08, 0.02, 0.4], 0.65), samples="quat_wxyz", min_corners=32,
                      look=Look(blur_sigma_px=0.7, noise_sigma=1.5, jpeg_quality=jpeg)),
    }


def T_cam_board_of(sc: Scenario, T_base_tool: np.ndarray, T_base_side: np.ndarray) -> np.ndarray:
    """The true chain (docs/conventions.md "Setups"), written out here rather than taken from fgcal."""
    if sc.setup == "eye-in-hand":        # T_base_side = T_base_board
        return inv_T(T_base_tool @ sc.T_tool_side) @ T_base_side
    return inv_T(T_base_side) @ T_base_tool @ sc.T_tool_side   # T_base_side = T_base_cam


def acceptable(sc: Scenario, cam: Cam, T_cam_board: np.ndarray) -> bool:
    b = sc.board
    if view_angle_deg(T_cam_board, b) > sc.max_view_deg:
        return False
    if sc.whole_board and not visible(cam, T_cam_board, b.outline(), border=12).all():
        return False
    corners = b.corners()
    return int(visible(cam, T_cam_board, corners).sum()) >= sc.min_corners and _in_fov(cam, T_cam_board, corners)


def _in_fov(cam: Cam, T: np.ndarray, pts: np.ndarray) -> bool:
    """Guard against the distortion polynomial folding far-away points back into the image: the visible points'
    undistorted (pinhole) projections must lie within 1.3x the image."""
    pc = pts @ T[:3, :3].T + T[:3, 3]
    pin = (pc[:, :2] / pc[:, 2:]) * np.diag(cam.K)[:2] + cam.K[:2, 2]
    lim = np.array([cam.width, cam.height])
    return bool(np.all(np.abs(pin - lim / 2) < 0.65 * lim * 1.3))


def kuka_abc_deg(R: np.ndarray) -> tuple[float, float, float]:
    """KUKA A, B, C [deg] with R = Rz(A) Ry(B) Rx(C) (written out, not fgcal's pose_formats)."""
    b = np.arcsin(-np.clip(R[2, 0], -1, 1))
    a = np.arctan2(R[1, 0], R[0, 0])
    c = np.arctan2(R[2, 1], R[2, 2])
    return float(np.degrees(a)), float(np.degrees(b)), float(np.degrees(c))


def marker_map_of(board: Board) -> tuple[dict, np.ndarray, dict]:
    """A flat grid as a documented ``marker-map``: (target mapping, T_board_target, true T_target_marker).

    Marker frame (docs/conventions.md): centre, z out of the printed face, TL corner at (-s/2, s/2, 0); in the
    board frame (y down, z into the board) that is R = Rx(pi) at the marker centre. Target = marker 0's frame.
    """
    ids = np.arange(board.squares_x * board.squares_y)
    c = board.corners().reshape(-1, 4, 3)
    T_board_marker = {int(i): make_T(rodrigues([np.pi, 0, 0]), c[k].mean(axis=0)) for k, i in enumerate(ids)}
    T_board_target = T_board_marker[0]
    T_target_marker = {i: inv_T(T_board_target) @ T for i, T in T_board_marker.items()}
    target = {"type": "marker-map", "dictionary": board.dictionary, "marker_length": board.square_length,
              "reference_marker": 0,
              "markers": {i: {"xyz": [float(x) for x in T[:3, 3]], "quat_wxyz": list(quat_wxyz(T[:3, :3]))}
                          for i, T in T_target_marker.items()}}
    return target, T_board_target, T_target_marker


def quat_wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (from the axis-angle of cv2.Rodrigues)."""
    rv = cv2.Rodrigues(np.asarray(R, float))[0].ravel()
    ang = float(np.linalg.norm(rv))
    axis = rv / ang if ang > 0 else np.zeros(3)
    q = np.r_[np.cos(ang / 2), np.sin(ang / 2) * axis]
    return tuple(float(x) for x in (q if q[0] >= 0 else -q))


def intrinsics_poses(cam: Cam, board: Board, rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """Board poses for an intrinsics calibration: 0.35-0.75 m, tilted up to ~45°, whole board in view."""
    out = []
    while len(out) < n:
        z = rng.uniform(0.35, 0.75)
        T = _centred(board, rng.normal(0, 0.4, 3) * [1, 1, 0.5], z)
        T[:2, 3] += rng.uniform(-0.3, 0.3, 2) * z * [1, 0.6]
        if view_angle_deg(T, board) < 50 and visible(cam, T, board.outline(), border=10).all() \
                and _in_fov(cam, T, board.outline()):
            out.append(T)
    return out


def make_dataset(sc: Scenario, out: Path, n_cal: int, n_val: int, seed: int, joint_sigma: float = 5e-5,
                 tool_sigma: tuple[float, float] = (5e-5, 5e-5), calibration_images: int = 0) -> dict:
    """Render one dataset folder ``out`` and return a summary; the per-image truth goes to ``out``.truth.npz.

    ``calibration_images`` > 0: also a calibration/ folder of ChArUco images and no ``camera:`` (fgcal then
    calibrates the intrinsics itself)."""
    import fgcal
    from fgcal.io.robot_file import robot_to_mapping
    from fgcal.sim.robots import perturb_robot

    rng = np.random.default_rng(seed)
    robot_path = REPO / "configs" / "robots" / "ur5.yaml"
    nominal = fgcal.load_robot(robot_path)
    actual = perturb_robot(nominal, rng, 3e-3, 1.5e-3)
    cam, b = CAMERA, sc.board
    qc = np.array(sc.q_center)
    T_c = actual.fk(qc)
    if sc.setup == "eye-in-hand":
        T_base_side = T_c @ sc.T_tool_side @ sc.T_cam_board_center          # T_base_board
    else:
        T_base_side = T_c @ sc.T_tool_side @ inv_T(sc.T_cam_board_center)   # T_base_cam
    Q, T_cb = [], []
    tries = 0
    while len(Q) < n_cal + n_val:
        tries += 1
        if tries > 200 * (n_cal + n_val):
            raise RuntimeError(f"{sc.name}: only {len(Q)} acceptable configurations")
        q = qc + rng.uniform(-1, 1, 6) * np.array(sc.q_spread)
        T = T_cam_board_of(sc, actual.fk(q), T_base_side)
        if acceptable(sc, cam, T):
            Q.append(q)
            T_cb.append(T)
    Q, T_cb = np.array(Q), np.array(T_cb)
    split = ["calibration"] * n_cal + ["validation"] * n_val
    (out / "images").mkdir(parents=True, exist_ok=True)
    tex = b.texture()
    ext = "jpg" if sc.look.jpeg_quality else "png"
    names = [f"img_{k:03d}.{ext}" for k in range(len(Q))]
    for k, T in enumerate(T_cb):
        img = render_board(cam, b, tex, T, rng, sc.look)
        params = [cv2.IMWRITE_JPEG_QUALITY, 100] if ext == "jpg" else []   # already JPEG-degraded once
        cv2.imwrite(str(out / "images" / names[k]), img, params)
    calib_board = None
    if calibration_images:
        calib_board = Board("charuco", 7, 5, 0.04, 0.03, "DICT_5X5_100")
        (out / "calibration").mkdir()
        ctex = calib_board.texture()
        for k, T in enumerate(intrinsics_poses(cam, calib_board, rng, calibration_images)):
            cv2.imwrite(str(out / "calibration" / f"charuco_{k:03d}.png"), render_board(cam, calib_board, ctex, T, rng,
                                                                                          sc.look))
    readings = Q + rng.normal(0, joint_sigma, Q.shape)
    T_tool_true = actual.fk(Q)
    rows, header = [], ["image", "pose_id", "split"]
    if sc.samples == "joints":
        header += [f"q{j + 1}" for j in range(6)]
        rows = [[names[k], k, split[k], *map(repr, map(float, readings[k]))] for k in range(len(Q))]
    else:   # robot-reported tool poses: the actual tool pose + small noise
        kuka = sc.samples == "kuka_abc"    # KUKA x y z [mm] a b c [deg], else UR x y z [m] rx ry rz of T_tool_base
        quat = sc.samples == "quat_wxyz"   # or fgcal's default columns x y z [m] qw qx qy qz
        header += (["x", "y", "z", "a", "b", "c"] if kuka else ["x", "y", "z", "qw", "qx", "qy", "qz"] if quat
                   else ["x", "y", "z", "rx", "ry", "rz"])
        rep = []
        for k, T in enumerate(T_tool_true):
            Tr = make_T(rodrigues(rng.normal(0, tool_sigma[1], 3)) @ T[:3, :3],
                        T[:3, 3] + rng.normal(0, tool_sigma[0], 3))
            rep.append(Tr)
            if kuka:
                vals = [*(float(x * 1e3) for x in Tr[:3, 3]), *kuka_abc_deg(Tr[:3, :3])]
            elif quat:
                vals = [*(float(x) for x in Tr[:3, 3]), *quat_wxyz(Tr[:3, :3])]
            else:
                Ti = inv_T(Tr)
                vals = [*(float(x) for x in Ti[:3, 3]), *(float(x) for x in cv2.Rodrigues(Ti[:3, :3])[0].ravel())]
            rows.append([names[k], k, split[k], *map(repr, vals)])
        T_tool_reported = np.array(rep)
    with open(out / "samples.csv", "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)
    base_key, tool_key = (("T_base_target", "T_tool_cam") if sc.setup == "eye-in-hand"
                          else ("T_base_cam", "T_tool_target"))
    ds = {"format": "fgcal-dataset/1", "name": sc.name, "setup": sc.setup,
          "source": "tests/independent_render.py (OpenCV/numpy renderer, not fgcal's)",
          "camera": cam.to_yaml(), "target": b.target_yaml(),
          "noise": {"pixel_sigma": 0.1}}
    if calib_board is not None:
        del ds["camera"]
        ds["calibration_board"] = {k: v for k, v in calib_board.target_yaml().items() if k != "type"}
    truth = {tool_key: mat_yaml(sc.T_tool_side), base_key: mat_yaml(T_base_side), "camera": cam.to_yaml()}
    T_board_target = np.eye(4)
    if sc.as_marker_map:
        ds["target"], T_board_target, T_tm = marker_map_of(b)
        side = tool_key if sc.setup == "eye-to-hand" else base_key
        truth[side] = mat_yaml(yaml_pose(truth[side]) @ T_board_target)
        truth["markers"] = {i: mat_yaml(T) for i, T in T_tm.items()}
    if sc.samples == "joints":
        ds["robot"] = os.path.relpath(robot_path, out)
        ds["noise"]["joint_sigma"] = float(joint_sigma)
        truth["robot"] = robot_to_mapping(actual)
        truth["joints"] = [[float(x) for x in q] for q in Q]
    else:
        if sc.samples == "kuka_abc":
            ds["tool_poses"] = {"format": "kuka_abc", "units": "mm", "frame": "T_base_tool"}
        elif sc.samples != "quat_wxyz":     # quat_wxyz in metres of T_base_tool: the default, undeclared
            ds["tool_poses"] = {"format": "ur_rotvec", "units": "m", "frame": "T_tool_base"}
    (out / "dataset.yaml").write_text(yaml.safe_dump(ds, sort_keys=False))
    (out / "truth.yaml").write_text(yaml.safe_dump(truth, sort_keys=False))
    extra = {"T_tool_reported": T_tool_reported} if sc.samples != "joints" else {}
    np.savez(str(out) + ".truth.npz", T_cam_board=T_cb, T_board_target=T_board_target,
             board_json=json.dumps(b.__dict__), Q_true=Q, readings=readings, T_base_tool=T_tool_true,
             split=np.array(split), names=np.array(names), T_base_side=T_base_side, T_tool_side=sc.T_tool_side,
             **extra)
    return {"name": sc.name, "images": len(Q), "tries": tries}


# ---------------------------------------------------------------------------------------------------------
# scoring


def _board_of(target: dict, z=None) -> Board:  # noqa: ANN001 - the .truth.npz
    """The rendered board: from the .truth.npz (it also holds marker-map renders) or the target mapping."""
    if z is not None and "board_json" in z:
        return Board(**json.loads(str(z["board_json"])))
    t = dict(target)
    kind = t.pop("type")
    if kind == "aruco-grid":
        return Board(kind, t["markers_x"], t["markers_y"], t["marker_length"], 0.0, t["dictionary"],
                     separation=t["marker_separation"])
    return Board(kind, t["squares_x"], t["squares_y"], t["square_length"], t.get("marker_length", 0.0),
                 t.get("dictionary", "DICT_5X5_100"))


def _load(dataset: Path) -> tuple[dict, dict, np.lib.npyio.NpzFile]:
    ds = yaml.safe_load((dataset / "dataset.yaml").read_text())
    truth = yaml.safe_load((dataset / "truth.yaml").read_text())
    return ds, truth, np.load(str(dataset) + ".truth.npz")


def score_detection(dataset: Path) -> dict:
    """fgcal's detector (the function its solvers use) on every image against the true projections."""
    from fgcal.vision.board_detect import detect_board
    from fgcal.vision.boards import board_spec_from_dict

    ds, truth, z = _load(dataset)
    spec = None if ds["target"]["type"] == "marker-map" else board_spec_from_dict(ds["target"])
    board, cam = _board_of(ds["target"], z), CAMERA
    markers = spec is None or spec.features == "markers"
    if markers:   # the ArUco path of fgcal solve: detect_images with the target's default refinement
        from types import SimpleNamespace

        from fgcal.vision.camera import Camera
        from fgcal.vision.detect import DetectorSettings, detect_images, resolve_refine

        dictionary = ds["target"]["dictionary"]
        settings = DetectorSettings(dictionary, resolve_refine(spec or SimpleNamespace(kind="marker-map"), "auto"))
        det = detect_images([dataset / "images" / str(n) for n in z["names"]], dictionary, settings=settings,
                            camera=Camera.from_dict(ds["camera"]))
    errs, found, vis_total, wrong, missed_images, reasons = [], 0, 0, 0, 0, {}
    for k, (name, T) in enumerate(zip(z["names"], z["T_cam_board"], strict=True)):
        true_px = cam.project(T, board.corners())
        vis = visible(cam, T, board.corners())
        if markers:   # one feature = 4 corners; visible = all 4 visible
            vis = vis.reshape(-1, 4).all(axis=1)
            mid, mc = det.for_image(k)
            ids, cc, why = mid, mc, det.skipped.get(k)
            true_px = true_px.reshape(-1, 4, 2)
        else:
            img = cv2.imread(str(dataset / "images" / str(name)), cv2.IMREAD_GRAYSCALE)
            bd = detect_board(img, spec)
            ids, cc, why = bd.ids, bd.corners_px, bd.reason
        vis_total += int(vis.sum())
        if why:
            missed_images += 1
            reasons[why] = reasons.get(why, 0) + 1
            continue
        found += len(ids)
        e = cc.reshape(-1, 2) - true_px[ids].reshape(-1, 2)
        bad = np.linalg.norm(e, axis=1) > 2.0          # a wrong id or a wrong orientation, not noise
        wrong += int(bad.sum())
        errs.append(e[~bad])
    e = np.concatenate(errs) if errs else np.zeros((0, 2))
    return {"images": len(z["names"]), "images_without_detection": missed_images, "reasons": reasons,
            "features": "markers (4 corners each)" if markers else "saddle corners",
            "corners_visible": vis_total, "corners_found": found, "corners_wrong_gt_2px": wrong,
            "rms_px_per_axis": float(np.sqrt((e ** 2).mean())) if len(e) else None,
            "mean_px": [float(v) for v in e.mean(axis=0)] if len(e) else None,
            "p95_px": float(np.percentile(np.linalg.norm(e, axis=1), 95)) if len(e) else None,
            "max_px": float(np.linalg.norm(e, axis=1).max()) if len(e) else None}


def _chain_errors(T_pred: np.ndarray, T_true: np.ndarray, board: Board, cam: Cam, cam_est: Cam | None = None) -> dict:
    """Camera pose in the board frame: position [mm], rotation [deg]; the board corners where the calibration
    predicts them (predicted pose, estimated camera) vs. where they are (true pose, true camera) [px]."""
    cam_est = cam_est or cam
    pe = np.array([pose_error(inv_T(a), inv_T(b)) for a, b in zip(T_pred, T_true, strict=True)])
    px = np.array([np.linalg.norm(cam_est.project(a, board.corners()) - cam.project(b, board.corners()),
                                  axis=1).mean() for a, b in zip(T_pred, T_true, strict=True)])
    return {"dP_mean_mm": float(pe[:, 0].mean()), "dP_max_mm": float(pe[:, 0].max()),
            "dR_mean_deg": float(pe[:, 1].mean()), "reproj_mean_px": float(px.mean())}


def score_result(dataset: Path, result: Path, n_workspace: int = 200) -> dict:
    """A ``fgcal solve`` result folder against this script's truth (no fgcal truth reading involved)."""
    import fgcal

    ds, truth, z = _load(dataset)
    cal = yaml.safe_load((result / "calibration.yaml").read_text())
    tr = {k: yaml_pose(v) for k, v in cal["transforms"].items()}
    board, eih = _board_of(ds["target"], z), ds["setup"] == "eye-in-hand"
    T_target_board = inv_T(z["T_board_target"]) if "T_board_target" in z else np.eye(4)
    base_key, tool_key = ("T_base_target", "T_tool_cam") if eih else ("T_base_cam", "T_tool_target")
    out: dict = {"converged": cal.get("converged"), "status": cal.get("status")}
    for k in (base_key, tool_key):
        dp, dr = pose_error(tr[k], yaml_pose(truth[k]))
        out[f"{k}_err_mm"], out[f"{k}_err_deg"] = dp, dr
    val = z["split"] == "validation"
    cam_est = _cam(cal["camera"])

    def chain(T_base_tool: np.ndarray) -> np.ndarray:
        """Predicted T_cam_board (the target frame moved back to the rendered board's)."""
        if eih:
            return np.array([inv_T(T @ tr[tool_key]) @ tr[base_key] @ T_target_board for T in T_base_tool])
        return np.array([inv_T(tr[base_key]) @ T @ tr[tool_key] @ T_target_board for T in T_base_tool])

    if "robot" in ds:
        robot = fgcal.load_robot(result / "robot.yaml")
        out["validation"] = _chain_errors(chain(robot.fk(z["readings"][val])), z["T_cam_board"][val], board, CAMERA,
                                          cam_est)
        # kinematic recovery, gauge-free: the whole chain at random configurations of the working range with
        # exact joints, calibrated vs actual robot (hand-eye: each its own)
        actual = fgcal.load_robot(truth["robot"])
        rng = np.random.default_rng(7)
        lo, hi = z["Q_true"].min(axis=0), z["Q_true"].max(axis=0)
        Qw = lo + rng.uniform(0, 1, (n_workspace, 6)) * (hi - lo)
        T_true = np.array([T_cam_board_of_truth(eih, T, truth) @ T_target_board for T in actual.fk(Qw)])
        out["workspace"] = _chain_errors(chain(robot.fk(Qw)), T_true, board, CAMERA, cam_est)
        nominal = fgcal.load_robot(dataset / ds["robot"])
        Tn = np.array([T_cam_board_of_truth(eih, T, truth) @ T_target_board for T in nominal.fk(Qw)])
        out["workspace_nominal_true_handeye"] = _chain_errors(Tn, T_true, board, CAMERA)
    else:
        out["validation"] = _chain_errors(chain(z["T_tool_reported"][val]), z["T_cam_board"][val], board, CAMERA,
                                          cam_est)
    if "camera" not in ds:        # fgcal calibrated the intrinsics from calibration/
        out["intrinsics"] = intrinsics_errors(cal["camera"], truth["camera"])
    out["fgcal_metrics_validation"] = {k: v for k, v in (cal.get("metrics", {}).get("validation") or {}).items()
                                       if isinstance(v, int | float)}
    return out


def _cam(d: dict) -> Cam:
    return Cam(int(d["width"]), int(d["height"]), np.array([[d["fx"], 0, d["cx"]], [0, d["fy"], d["cy"]],
                                                           [0, 0, 1.0]]), np.asarray(d["dist"], float))


def intrinsics_errors(est: dict, true: dict) -> dict:
    """fx, fy, cx, cy differences [px] and the largest pixel displacement over the image between the two
    cameras for the same rays (the true camera's pixels, through the estimate) [px]."""
    ce, ct = _cam(est), _cam(true)
    gx, gy = np.meshgrid(np.linspace(0, ct.width - 1, 33), np.linspace(0, ct.height - 1, 19))
    px = np.column_stack([gx.ravel(), gy.ravel()]).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rays = _undistort_points(px, ct.K, ct.dist, None, crit).reshape(-1, 2)
    back = ce.project(np.eye(4), np.column_stack([rays, np.ones(len(rays))]))
    d = np.linalg.norm(back - px.reshape(-1, 2), axis=1)
    return {**{f"{k}_err_px": float(est[k] - true[k]) for k in ("fx", "fy", "cx", "cy")},
            "dist_est": [float(x) for x in est["dist"]], "pixel_displacement_max_px": float(d.max()),
            "pixel_displacement_mean_px": float(d.mean())}


def T_cam_board_of_truth(eih: bool, T_base_tool: np.ndarray, truth: dict) -> np.ndarray:
    if eih:
        return inv_T(T_base_tool @ yaml_pose(truth["T_tool_cam"])) @ yaml_pose(truth["T_base_target"])
    return inv_T(yaml_pose(truth["T_base_cam"])) @ T_base_tool @ yaml_pose(truth["T_tool_target"])


def gamma_study(n_images: int = 6, seed: int = 5) -> list[dict]:
    """Marker scale bias [%] of fgcal's marker corners (edge, subpix; edge on the image linearised with the true
    gamma) on a 5x4 grid at 0.7 m, for blur 0.5 / 0.8 / 1.2 px and gamma 1, 0.8, 1/2.2 (docs/independent-renders.md)."""
    from fgcal.vision.camera import Camera
    from fgcal.vision.detect import detect_markers, make_detector, refine

    cam = CAMERA
    fcam = Camera(cam.width, cam.height, cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2], cam.dist)
    b = Board("aruco-grid", 5, 4, 0.04, 0.0, "DICT_4X4_50", separation=0.01)
    tex, det, true_c = b.texture(), make_detector("DICT_4X4_50", "subpix"), b.corners().reshape(-1, 4, 3)
    rows = []
    for method in ("edge", "subpix", "edge-linearised"):
        for blur in (0.5, 0.8, 1.2):
            for gamma in (1.0, 0.8, 1 / 2.2):
                rng, bias = np.random.default_rng(seed), []
                for _ in range(n_images):
                    R = rodrigues(rng.normal(0, 0.3, 3))
                    T = make_T(R, np.array([0, 0, 0.7]) - R @ b.outline().mean(axis=0))
                    img = render_board(cam, b, tex, T, rng, Look(gamma=gamma, blur_sigma_px=blur, noise_sigma=1.0,
                                                                 gradient=0.2))
                    if method == "edge-linearised":
                        img = np.clip(np.round(255 * (img / 255.0) ** (1 / gamma)), 0, 255).astype(np.uint8)
                    ids, cc = detect_markers(img, det)
                    ok = np.ones(len(ids), bool)
                    if method != "subpix":
                        cc, ok, _ = refine(img, cc, "edge", fcam)
                    for i, c in zip(ids[ok], np.asarray(cc).reshape(-1, 4, 2)[ok], strict=True):
                        t = cam.project(T, true_c[i])
                        bias.append(np.linalg.norm(c - c.mean(0), axis=1).mean()
                                    / np.linalg.norm(t - t.mean(0), axis=1).mean() - 1)
                rows.append({"refine": method, "blur_px": blur, "gamma": round(gamma, 4),
                             "scale_bias_pct": float(100 * np.mean(bias)), "markers": len(bias)})
    return rows


def charuco_marker_scale(paths: list[Path], squares: tuple[int, int], square_m: float, marker_m: float,
                         dictionary: str) -> dict:
    """Marker scale bias of fgcal's edge-refined ArUco corners on ChArUco images *without truth* (real images):
    each inner marker's corners are predicted from the four saddle corners around its square (symmetric, so
    unbiased; a local homography) and compared in size with the refined ones [%]."""
    from fgcal.vision.detect import detect_markers, make_detector, refine

    sx, sy = squares
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    board = cv2.aruco.CharucoBoard((sx, sy), square_m, marker_m, d)
    cdet, mdet = cv2.aruco.CharucoDetector(board), make_detector(dictionary, "subpix")
    obj = np.asarray(board.getObjPoints(), float)            # (M, 4, 3) marker corners, board frame
    ids_board = np.asarray(board.getIds()).ravel()
    out: dict[str, list[float]] = {"edge": [], "subpix": []}
    for path in paths:
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        cc, ci, _, _ = cdet.detectBoard(img)
        if ci is None:
            continue
        saddle = dict(zip(np.asarray(ci).ravel().tolist(), np.asarray(cc, float).reshape(-1, 2), strict=True))
        mids, mc = detect_markers(img, mdet)
        ref, ok, _ = refine(img, mc, "edge", None, dictionary=dictionary)    # n_cells of the dictionary
        for name, corners in (("subpix", mc), ("edge", ref)):
            for mid, c, good in zip(mids, np.asarray(corners, float).reshape(-1, 4, 2), ok, strict=True):
                k = int(np.flatnonzero(ids_board == mid)[0]) if mid in ids_board else -1
                if k < 0 or (name == "edge" and not good):      # skipped markers keep their subpix corners
                    continue
                col, row = np.floor(obj[k].mean(axis=0)[:2] / square_m).astype(int)
                around = [(row - 1) * (sx - 1) + col - 1, (row - 1) * (sx - 1) + col,
                          row * (sx - 1) + col, row * (sx - 1) + col - 1]     # saddle ids TL TR BR BL of the square
                if min(col, row) < 1 or col > sx - 2 or row > sy - 2 or not all(a in saddle for a in around):
                    continue
                sq = np.array([[col, row], [col + 1, row], [col + 1, row + 1], [col, row + 1]], float) * square_m
                Hm = cv2.getPerspectiveTransform(sq.astype(np.float32),
                                                 np.array([saddle[a] for a in around], np.float32))
                pred = cv2.perspectiveTransform(obj[k][None, :, :2].astype(np.float64), Hm)[0]
                out[name].append(np.linalg.norm(c - c.mean(0), axis=1).mean()
                                 / np.linalg.norm(pred - pred.mean(0), axis=1).mean() - 1)
    return {k: {"markers": len(v), "scale_bias_pct": float(100 * np.mean(v)) if v else None,
                "sem_pct": float(100 * np.std(v) / np.sqrt(len(v))) if v else None} for k, v in out.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    mk = sub.add_parser("make", help="render the datasets")
    mk.add_argument("--out", type=Path, required=True)
    mk.add_argument("--which", nargs="+", default=list("abcdef"), choices=list("abcdef"))
    mk.add_argument("--n-cal", type=int, default=40)
    mk.add_argument("--n-val", type=int, default=15)
    mk.add_argument("--seed", type=int, default=0)
    mk.add_argument("--jpeg", type=int, default=None, help="JPEG quality for every dataset (default: b only, 92)")
    mk.add_argument("--gamma", type=float, default=None, help="override every scenario's gamma (1: linear images)")
    mk.add_argument("--calibration-images", type=int, default=0,
                    help="also render N ChArUco intrinsics images into calibration/ and omit camera:")
    de = sub.add_parser("detect", help="score fgcal's detector against the truth")
    de.add_argument("dataset", type=Path)
    ev = sub.add_parser("evaluate", help="score a fgcal solve result folder against the truth")
    ev.add_argument("dataset", type=Path)
    ev.add_argument("result", type=Path)
    sub.add_parser("gamma-study", help="marker scale bias of fgcal's corner refinements vs. gamma and blur")
    cm = sub.add_parser("charuco-marker-scale", help="marker scale bias on ChArUco images without truth")
    cm.add_argument("images", type=Path, nargs="+")
    cm.add_argument("--squares", type=int, nargs=2, required=True)
    cm.add_argument("--square-length", type=float, required=True)
    cm.add_argument("--marker-length", type=float, required=True)
    cm.add_argument("--dictionary", required=True)
    a = ap.parse_args(argv)
    if a.cmd == "make":
        scs = scenarios(a.jpeg)
        if a.gamma is not None:
            from dataclasses import replace

            scs = {k: replace(v, look=replace(v.look, gamma=a.gamma)) for k, v in scs.items()}
        for w in a.which:
            out = a.out / w
            if out.exists():
                raise SystemExit(f"{out} exists")
            print(json.dumps(make_dataset(scs[w], out, a.n_cal, a.n_val, a.seed + ord(w),
                                          calibration_images=a.calibration_images)))
    elif a.cmd == "gamma-study":
        for row in gamma_study():
            print(json.dumps(row))
    elif a.cmd == "charuco-marker-scale":
        print(json.dumps(charuco_marker_scale(a.images, tuple(a.squares), a.square_length, a.marker_length,
                                              a.dictionary)))
    elif a.cmd == "detect":
        print(json.dumps(score_detection(a.dataset), indent=1))
    else:
        print(json.dumps(score_result(a.dataset, a.result), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
