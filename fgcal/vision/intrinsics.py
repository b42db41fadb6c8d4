"""Intrinsic calibration from ChArUco or chessboard images (OpenCV 5.1: CharucoDetector /
findChessboardCornersSB + calibrateCamera).

:func:`calibrate_board` takes a board spec (:mod:`fgcal.vision.boards`); :func:`calibrate_charuco` takes a
ChArUco board by plain values: ``squares_x`` columns and ``squares_y`` rows of chessboard squares (OpenCV's
``CharucoBoard((squares_x, squares_y), ...)``), square and marker side [m], dictionary name. The model is
one of fgcal's camera models (docs/vision.md "Camera model"): fx, fy, cx, cy, no skew and the lens model's
coefficients (``pinhole-radtan`` k1 k2 p1 p2 k3 by default, ``rational`` k1..k6 p1 p2, ``fisheye`` k1..k4).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from fgcal.errors import DetectionError, InputError, SolveError
from fgcal.kinematics.lie import skew
from fgcal.vision.boards import aruco_dictionary
from fgcal.vision.camera import FISHEYE, LENS_MODELS, RADTAN, RATIONAL, Camera, project_points
from fgcal.vision.detect import read_image_size
from fgcal.vision.pnp import transform_from_rvec_tvec


def charuco_board(squares_x: int, squares_y: int, square_length: float, marker_length: float,
                  dictionary: str, legacy_pattern: bool = False) -> cv2.aruco.CharucoBoard:
    """An OpenCV ChArUco board; ``legacy_pattern`` for boards made before OpenCV 4.6 with even rows."""
    if not 0 < marker_length < square_length:
        raise InputError(f"ChArUco board: need 0 < marker_length ({marker_length}) < square_length "
                         f"({square_length}) [m]")
    if int(squares_x) < 2 or int(squares_y) < 2:
        raise InputError(f"ChArUco board needs at least 2x2 squares, got {squares_x}x{squares_y}")
    board = cv2.aruco.CharucoBoard((int(squares_x), int(squares_y)), float(square_length),
                                   float(marker_length), aruco_dictionary(dictionary))
    board.setLegacyPattern(bool(legacy_pattern))
    return board


@dataclass
class CharucoView:
    """ChArUco corners found in one image.

    Attributes:
        corner_ids: (M,) chessboard corner ids; corners_px: (M, 2) [px];
        points_board: (M, 3) the same corners in the board frame [m] (z = 0 plane);
        n_markers: ArUco markers found.
    """

    corner_ids: np.ndarray
    corners_px: np.ndarray
    points_board: np.ndarray
    n_markers: int


def detect_charuco(image: np.ndarray, board: cv2.aruco.CharucoBoard,
                   detector: cv2.aruco.CharucoDetector | None = None) -> CharucoView:
    """ChArUco corners of one grey or BGR image (no corners -> M = 0, never an exception)."""
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    detector = detector or cv2.aruco.CharucoDetector(board)
    cc, ci, _, mi = detector.detectBoard(img)
    n_markers = 0 if mi is None else len(mi)
    if ci is None or len(ci) == 0:
        return CharucoView(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 3)), n_markers)
    corners = np.asarray(cc, float).reshape(-1, 2)
    ids = np.asarray(ci, np.int64).ravel()
    obj, _ = board.matchImagePoints(np.asarray(cc, np.float32).reshape(-1, 1, 2), ids.astype(np.int32))
    return CharucoView(ids, corners, np.asarray(obj, float).reshape(-1, 3), n_markers)


@dataclass
class IntrinsicsResult:
    """Result of :func:`calibrate_charuco`.

    Attributes:
        camera: the calibrated intrinsics (its ``model``: the lens model asked for).
        rms_px: overall RMS reprojection error [px] as returned by ``calibrateCamera``.
        per_image_rms_px: (n_images_used,) RMS per used image [px].
        n_images_used: images with at least ``min_corners`` corners.
        used: indices (into the input list) of the used images.
        skipped: input index -> reason.
        std_intrinsics: (4 + n,) 1-sigma of ``camera.intrinsics`` (fx, fy, cx, cy [px], the model's coefficients);
            OpenCV's for pinhole-radtan / rational, from the fit's Jacobian for a fisheye (:func:`fit_intrinsics`).
    """

    camera: Camera
    rms_px: float
    per_image_rms_px: np.ndarray
    n_images_used: int
    used: list[int]
    skipped: dict[int, str] = field(default_factory=dict)
    std_intrinsics: np.ndarray = field(default_factory=lambda: np.zeros(9))


@dataclass
class BoardObservations:
    """Board corners found in a list of calibration images (what a calibration fits).

    Attributes:
        points_board: per used image (M_i, 3) corners in the board frame [m]; points_px: per used image
            (M_i, 2) [px]; used: input indices of those images; skipped: input index -> reason;
        size: (width, height) of the images [px] (None when no image was used); what: the board's kind
        ("ChArUco", "chessboard") for messages; names: per input index, the image file (or ``image k`` for an
        array) that messages name.
    """

    points_board: list[np.ndarray]
    points_px: list[np.ndarray]
    used: list[int]
    skipped: dict[int, str]
    size: tuple[int, int] | None
    what: str = "board"
    names: list[str] = field(default_factory=list)

    def skipped_text(self, limit: int = 4) -> str:
        """The skipped images by file name with their reasons, the first ``limit`` of them (for one-line messages):
        ``calibration/: img_000.png (unreadable), img_001.png (3 ChArUco corners (< 6)) and 7 more``."""
        def name(k: int) -> str:
            return Path(self.names[k]).name if k < len(self.names) else f"image {k}"

        folders = {str(Path(self.names[k]).parent) for k in self.skipped if k < len(self.names)} - {"."}
        head = f"in {folders.pop()}/: " if len(folders) == 1 else ""
        items = [f"{name(k)} ({why})" for k, why in list(self.skipped.items())[:limit]]
        more = f" and {len(self.skipped) - limit} more" if len(self.skipped) > limit else ""
        return head + ", ".join(items) + more if items else "none"


@dataclass
class IntrinsicsFit:
    """One fit of the intrinsics to board corners (:func:`fit_intrinsics`).

    Attributes:
        camera: the fitted camera; rms_px: RMS over all corners [px]; per_image_rms_px: (n,) [px];
        std_intrinsics: (4 + n_coefficients,) 1-sigma of ``camera.intrinsics``; T_cam_board: (n, 4, 4) board poses [m].
    """

    camera: Camera
    rms_px: float
    per_image_rms_px: np.ndarray
    std_intrinsics: np.ndarray
    T_cam_board: np.ndarray


#: OpenCV flags of each lens model's calibration (cv2.calibrateCamera / cv2.fisheye.calibrate)
MODEL_FLAGS = {RADTAN: 0, RATIONAL: cv2.CALIB_RATIONAL_MODEL,
               FISHEYE: cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW}
_FISHEYE_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)


def fit_intrinsics(points_board: Sequence[np.ndarray], points_px: Sequence[np.ndarray], size: tuple[int, int],
                   model: str = RADTAN, flags: int = 0) -> IntrinsicsFit:
    """Calibrate a ``model`` camera (:mod:`fgcal.vision.camera`) from per-image board corners [m] and pixels [px].

    ``pinhole-radtan`` / ``rational``: ``cv2.calibrateCameraExtended`` (``rational`` adds CALIB_RATIONAL_MODEL);
    ``fisheye``: ``cv2.fisheye.calibrate`` (RECOMPUTE_EXTRINSIC | FIX_SKEW), whose per-image RMS and intrinsics
    sigmas fgcal computes itself (:func:`intrinsics_sigmas`). ``flags``: extra OpenCV flags of that function.
    Raises SolveError naming the model when OpenCV fails (e.g. an ill-conditioned fisheye view).
    """
    lens = LENS_MODELS[model]
    obj = [np.asarray(o, np.float64).reshape(-1, 3) for o in points_board]
    img = [np.asarray(q, np.float64).reshape(-1, 2) for q in points_px]
    try:
        if model == FISHEYE:
            _, K, D, rvecs, tvecs = cv2.fisheye.calibrate([o[None] for o in obj], [q[None] for q in img], size,
                                                          None, None, flags=MODEL_FLAGS[model] | int(flags),
                                                          criteria=_FISHEYE_CRITERIA)
        else:
            rms, K, D, rvecs, tvecs, std, _, per_view = cv2.calibrateCameraExtended(
                [o.astype(np.float32) for o in obj], [q.astype(np.float32) for q in img], size, None, None,
                flags=MODEL_FLAGS[model] | int(flags))
    except cv2.error as exc:
        raise SolveError(f"{model} intrinsics calibration: OpenCV failed on {len(obj)} images "
                         f"({str(exc).strip().splitlines()[-1][:200]})") from None
    camera = Camera(size[0], size[1], K[0, 0], K[1, 1], K[0, 2], K[1, 2],
                    np.asarray(D, float).ravel()[: lens.n_coefficients], model)
    T = np.stack([transform_from_rvec_tvec(r, t) for r, t in zip(rvecs, tvecs, strict=True)])
    if model == FISHEYE:
        res = [camera.project(o @ Ti[:3, :3].T + Ti[:3, 3]) - q for o, q, Ti in zip(obj, img, T, strict=True)]
        per = np.array([np.sqrt(np.mean(np.sum(r * r, axis=1))) for r in res])
        allr = np.concatenate(res)
        return IntrinsicsFit(camera, float(np.sqrt(np.mean(np.sum(allr * allr, axis=1)))), per,
                             intrinsics_sigmas(obj, img, camera, T), T)
    std = np.asarray(std, float).ravel()
    return IntrinsicsFit(camera, float(rms), np.asarray(per_view, float).ravel(), std[: 4 + lens.n_coefficients], T)


def intrinsics_sigmas(points_board: Sequence[np.ndarray], points_px: Sequence[np.ndarray], camera: Camera,
                      T_cam_board: np.ndarray) -> np.ndarray:
    """1-sigma of ``camera.intrinsics`` of a converged board calibration, as OpenCV computes it: the inverse of
    the Gauss-Newton information of intrinsics and board poses (poses eliminated, Schur complement), scaled by
    the residual variance ``sum r² / (2N - parameters)``; Jacobians from :meth:`Camera.project` (analytic)."""
    n_k = len(camera.intrinsics)
    info = np.zeros((n_k, n_k))
    rss, n_obs = 0.0, 0
    for o, q, T in zip(points_board, points_px, T_cam_board, strict=True):
        p_cam = o @ T[:3, :3].T + T[:3, 3]
        uv, J_p, J_k = project_points(p_cam, camera.intrinsics, camera.model, jacobians=True)
        r = (uv - q).reshape(-1)
        J_pose = np.concatenate([J_p @ -skew(p_cam), J_p], axis=-1).reshape(-1, 6)
        J_k = J_k.reshape(-1, n_k)
        A, B, C = J_k.T @ J_k, J_k.T @ J_pose, J_pose.T @ J_pose
        info += A - B @ np.linalg.solve(C, B.T)
        rss += float(r @ r)
        n_obs += len(r)
    dof = max(n_obs - n_k - 6 * len(points_board), 1)
    return np.sqrt(np.maximum(np.diag(np.linalg.pinv(info)), 0.0) * rss / dof)


def _calibrate(images: Sequence[str | Path | np.ndarray], detect, what: str, min_images: int,  # noqa: ANN001
               min_corners: int, flags: int, model: str = RADTAN) -> IntrinsicsResult:
    """:func:`fit_intrinsics` on the images where ``detect(grey) -> (obj (M, 3), px (M, 2), why)`` finds at least
    ``min_corners`` points."""
    return calibrate_observed(_observe(images, detect, what, min_corners), model, min_images=min_images, flags=flags)


def calibrate_observed(obs: BoardObservations, model: str = RADTAN, *, min_images: int = 4,
                       flags: int = 0) -> IntrinsicsResult:
    """:func:`fit_intrinsics` of a ``model`` camera on board corners already found (:func:`observe_board`);
    DetectionError when fewer than ``min_images`` images show the board."""
    if len(obs.used) < max(int(min_images), 1):
        raise DetectionError(f"{obs.what} calibration: only {len(obs.used)} usable images of {len(obs.names)}, need "
                             f"at least {min_images}; skipped {obs.skipped_text()}")
    assert obs.size is not None
    fit = fit_intrinsics(obs.points_board, obs.points_px, obs.size, model, flags)
    return IntrinsicsResult(fit.camera, fit.rms_px, fit.per_image_rms_px, len(obs.used), obs.used, obs.skipped,
                            fit.std_intrinsics)


def _observe(images: Sequence[str | Path | np.ndarray], detect, what: str,  # noqa: ANN001
             min_corners: int) -> BoardObservations:
    """The board corners of every image where ``detect`` finds at least ``min_corners`` of them."""
    obj_pts: list[np.ndarray] = []
    img_pts: list[np.ndarray] = []
    used: list[int] = []
    skipped: dict[int, str] = {}
    size: tuple[int, int] | None = None
    names = [str(item) if isinstance(item, (str, Path)) else f"image {k}" for k, item in enumerate(images)]
    for k, item in enumerate(images):
        if isinstance(item, (str, Path)):
            try:
                read_image_size(item)      # the header first: a decompression bomb is never decoded
            except DetectionError as exc:
                skipped[k] = f"unreadable ({str(exc).removeprefix(f'{item}: ')})"
                continue
        img = cv2.imread(str(item), cv2.IMREAD_GRAYSCALE) if isinstance(item, (str, Path)) else item
        if img is None:
            skipped[k] = "unreadable"
            continue
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        hw = (int(img.shape[1]), int(img.shape[0]))
        if size is not None and hw != size:
            skipped[k] = f"size {hw[0]}x{hw[1]} differs from {size[0]}x{size[1]}"
            continue
        obj, px, why = detect(img)
        if len(px) < min_corners:
            skipped[k] = why or f"{len(px)} {what} corners (< {min_corners})"
            continue
        size = hw
        obj_pts.append(np.asarray(obj, np.float64))
        img_pts.append(np.asarray(px, np.float64))
        used.append(k)
    return BoardObservations(obj_pts, img_pts, used, skipped, size, what, names)


def calibrate_board(images: Sequence[str | Path | np.ndarray], board, *, min_images: int = 4,  # noqa: ANN001
                    min_corners: int = 6, flags: int = 0, model: str = RADTAN) -> IntrinsicsResult:
    """Calibrate a ``model`` camera (:data:`fgcal.vision.camera.CAMERA_MODELS`) from images of a ChArUco or
    chessboard spec (:mod:`fgcal.vision.boards`).

    Chessboard images count only when the whole board is found (``findChessboardCornersSB``); every image
    that is not used is in ``skipped`` with the reason.
    """
    detect, what = _board_detector(board)
    return _calibrate(images, detect, what, min_images, max(6, min_corners), flags, model)


def observe_board(images: Sequence[str | Path | np.ndarray], board, min_corners: int = 6  # noqa: ANN001
                  ) -> BoardObservations:
    """The corners of a ChArUco or chessboard spec in every image that shows at least ``min_corners`` of them
    (what :func:`calibrate_board` fits; the lens-model selection cross-validates on it)."""
    detect, what = _board_detector(board)
    return _observe(images, detect, what, max(6, min_corners))


def _board_detector(board):  # noqa: ANN001, ANN202
    """``(detect(grey) -> (obj (M, 3), px (M, 2), why), what)`` of a ChArUco or chessboard spec."""
    if board.kind == "charuco":
        return _charuco_detect(charuco_board(board.squares_x, board.squares_y, board.square_length,
                                             board.marker_length, board.dictionary)), "ChArUco"
    if board.kind != "chessboard":
        raise InputError(f"intrinsics need a ChArUco or chessboard calibration board, got {board.kind!r}")
    from fgcal.vision.detect import detect_board_corners

    points = board.corners_board()

    def detect(img: np.ndarray) -> tuple[np.ndarray, np.ndarray, str | None]:
        ids, corners, why = detect_board_corners(img, board)
        return points[ids], corners.reshape(-1, 2), why

    return detect, "chessboard"


def _charuco_detect(board: cv2.aruco.CharucoBoard):  # noqa: ANN202
    detector = cv2.aruco.CharucoDetector(board)

    def detect(img: np.ndarray) -> tuple[np.ndarray, np.ndarray, str | None]:
        view = detect_charuco(img, board, detector)
        return view.points_board, view.corners_px, None

    return detect


def calibrate_charuco(images: Sequence[str | Path | np.ndarray], squares_x: int, squares_y: int,
                      square_length: float, marker_length: float, dictionary: str, *,
                      min_images: int = 4, min_corners: int = 6, legacy_pattern: bool = False,
                      flags: int = 0, model: str = RADTAN) -> IntrinsicsResult:
    """Calibrate a ``model`` camera (default pinhole + k1 k2 p1 p2 k3) from ChArUco images.

    Args:
        images: image file paths or grey/BGR arrays (all the same size).
        squares_x, squares_y: squares per row / per column; square_length, marker_length: [m].
        dictionary: OpenCV dictionary name, e.g. ``"DICT_6X6_250"``.
        min_images: DetectionError when fewer images have ``min_corners`` corners.
        min_corners: corners an image needs to be used (>= 6, non-collinear are checked by OpenCV).
        flags: extra ``cv2.CALIB_*`` flags (``cv2.fisheye.CALIB_*`` for a fisheye).
        model: the lens model (:data:`fgcal.vision.camera.CAMERA_MODELS`).
    """
    board = charuco_board(squares_x, squares_y, square_length, marker_length, dictionary, legacy_pattern)
    return _calibrate(images, _charuco_detect(board), "ChArUco", min_images, max(6, min_corners), flags, model)
