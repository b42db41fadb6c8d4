"""Intrinsic calibration from ChArUco, chessboard or circle-grid images (OpenCV 5.1: the board detection
cascade of :mod:`fgcal.vision.board_detect` + calibrateCamera / fisheye.calibrate, with outlier rejection).

One path (:func:`calibrate_board`): :func:`observe_board` (the board's features in every image) ->
:func:`calibrate_observed` (rounds of :func:`fit_intrinsics` and outlier rejection, :func:`calibrate_points`).
The lens-model cross-validation (:mod:`fgcal.solvers.camera.lens_model_selection`) works on the same observations.
:func:`calibrate_board` takes a board spec (:mod:`fgcal.vision.boards`); :func:`calibrate_charuco` takes a
ChArUco board by plain values: ``squares_x`` columns and ``squares_y`` rows of chessboard squares (OpenCV's
``CharucoBoard((squares_x, squares_y), ...)``), square and marker side [m], dictionary name. The model is
one of fgcal's camera models (docs/vision.md "Camera model"): fx, fy, cx, cy, no skew and the lens model's
coefficients (``pinhole-radtan`` k1 k2 p1 p2 k3 by default, ``rational`` k1..k6 p1 p2, ``fisheye`` k1..k4).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import cv2
import numpy as np

from fgcal.errors import DetectionError, InputError, SolveError
from fgcal.kinematics.lie import skew
from fgcal.vision.boards import aruco_dictionary, has_both_features
from fgcal.vision.camera import FISHEYE, LENS_MODELS, RADTAN, RATIONAL, Camera, project_points
from fgcal.vision.detect import read_image_size
from fgcal.vision.pnp import reprojection_residuals, solve_pnp, transform_from_rvec_tvec

log = logging.getLogger(__name__)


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


@dataclass(frozen=True)
class OutlierRejection:
    """How :func:`calibrate_board` drops outlier images and corners (robust statistics, no fixed px limit).

    Attributes:
        image_mad: an image is an outlier when its typical corner residual (the median length in the image)
            exceeds the median over the images by more than ``image_mad`` robust sigmas (1.4826 x the median
            absolute deviation over the images) ...
        image_ratio: ... and is more than ``image_ratio`` x that median (so that a tight set does not lose good
            images over a few hundredths of a pixel). The median, not the RMS: one bad corner raises an image's
            RMS but is a corner outlier, dropped alone (below); a mis-detected image has most corners off.
        corner_factor: a corner is an outlier when its residual length exceeds ``corner_factor`` x the 90th
            percentile of the residual lengths over all kept corners (8.6 sigmas for Gaussian noise; real and
            rendered corners have heavier tails, up to ~3 x the 90th percentile) ...
        corner_fraction: ... and at most this fraction of its image's corners are (else the image is judged).
        max_rounds: calibrate -> reject rounds at most (each re-calibrates without the rejected data).
        enabled: False: keep everything (OpenCV's calibrateCamera on all detections).
    """

    image_mad: float = 5.0
    image_ratio: float = 2.0
    corner_factor: float = 4.0
    corner_fraction: float = 0.2
    max_rounds: int = 8
    enabled: bool = True


#: a ChArUco board of ``features: both`` / ``auto`` keeps its images' markers (their crops) from the first pass up to
#: about this many bytes of pixels (:attr:`BoardObservations.markers`); the images past it are decoded again
KEPT_MARKER_BYTES = 512 * 2**20


@dataclass
class IntrinsicsResult:
    """Result of :func:`calibrate_board` / :func:`calibrate_charuco`.

    Attributes:
        camera: the calibrated intrinsics (its ``model``: the lens model asked for).
        rms_px: overall RMS reprojection error [px] of the final calibration (kept images and corners).
        per_image_rms_px: (n_images_used,) RMS per used image [px], in ``used`` order.
        n_images_used: images in the final calibration.
        used: indices (into the input list) of the used images.
        skipped: input index -> why the image was not used: unreadable, no board, too few corners, or an
            outlier image (``rejected`` has those too).
        std_intrinsics: (4 + n,) 1-sigma of ``camera.intrinsics`` (fx, fy, cx, cy [px], the model's coefficients);
            OpenCV's for pinhole-radtan / rational, from the fit's Jacobian for a fisheye (:func:`fit_intrinsics`).
        rejected: input index -> reason, the images dropped as outliers (their RMS far above the others').
        corners_rejected: input index -> number of corners dropped as outliers in that (used) image.
        n_corners: input index -> corners of each used image in the final calibration.
        rms_all_px: RMS [px] of the first calibration on every detected image and corner (before rejection).
        labels: per input the label used in messages (the file name, or ``image <k>`` for arrays).
        corner_masks: input index -> (M,) True for the features of that (used) image kept in the calibration.
        features: ChArUco boards of ``features: both`` / ``auto`` after
            :func:`fgcal.solvers.camera.intrinsics_features.calibrate_board_features`: which features were used,
            the joint fit's marker-corner scale, noise groups and their RMS (``rms_px`` / ``per_image_rms_px``
            are then the saddle corners' under the joint fit), ``auto``'s CV; empty otherwise.
    """

    camera: Camera
    rms_px: float
    per_image_rms_px: np.ndarray
    n_images_used: int
    used: list[int]
    skipped: dict[int, str] = field(default_factory=dict)
    std_intrinsics: np.ndarray = field(default_factory=lambda: np.zeros(9))
    rejected: dict[int, str] = field(default_factory=dict)
    corners_rejected: dict[int, int] = field(default_factory=dict)
    n_corners: dict[int, int] = field(default_factory=dict)
    rms_all_px: float = float("nan")
    labels: list[str] = field(default_factory=list)
    corner_masks: dict[int, np.ndarray] = field(default_factory=dict)
    features: dict = field(default_factory=dict)

    def per_image_table(self) -> list[dict]:
        """One row per input image: ``image`` (label), ``status`` (used / rejected / skipped), ``rms_px`` (used
        images), ``corners`` (used: kept corners), ``corners_rejected``, ``reason`` (not used)."""
        rms = dict(zip(self.used, (float(v) for v in self.per_image_rms_px), strict=True))
        rows = []
        for k, label in enumerate(self.labels):
            if k in rms:
                rows.append({"image": label, "status": "used", "rms_px": rms[k], "corners": self.n_corners.get(k, 0),
                             "corners_rejected": self.corners_rejected.get(k, 0)})
            else:
                rows.append({"image": label, "status": "rejected" if k in self.rejected else "skipped",
                             "reason": self.skipped.get(k, "")})
        return rows


@dataclass
class BoardObservations:
    """Board corners found in a list of calibration images (what a calibration fits).

    Attributes:
        points_board: per used image (M_i, 3) corners in the board frame [m]; points_px: per used image
            (M_i, 2) [px]; used: input indices of those images; skipped: input index -> reason;
        size: (width, height) of the images [px] (None when no image was used); what: the board's kind
        ("ChArUco", "chessboard", "circle-grid") for messages; labels: per input image its label in messages
        and the per-image table (the file name, or ``image <k>`` for arrays); circles: the circle-grid spec when
        the points are dot centres (their perspective bias is corrected in the calibration), else None;
        markers: a ChArUco board of ``features: both`` / ``auto``: input index -> its ArUco markers found in the
        same decode (:meth:`fgcal.vision.detect.MarkerFinder.find`: ids, corners, what their edge refinement
        samples), for :func:`fgcal.vision.intrinsics_markers.observe_marker_corners` (empty otherwise, or past
        :data:`KEPT_MARKER_BYTES`); marker_settings: the :class:`~fgcal.vision.detect.DetectorSettings` key they
        were found with.
    """

    points_board: list[np.ndarray]
    points_px: list[np.ndarray]
    used: list[int]
    skipped: dict[int, str]
    size: tuple[int, int] | None
    what: str = "board"
    labels: list[str] = field(default_factory=list)
    circles: object | None = None
    markers: dict[int, tuple] = field(default_factory=dict, repr=False)
    marker_settings: str = ""

    def kept(self, result: IntrinsicsResult) -> BoardObservations:
        """The images and features a calibration of these observations kept (:attr:`IntrinsicsResult.used`,
        :attr:`IntrinsicsResult.corner_masks`); ``skipped`` gains its rejected images (``markers`` stay here: what
        the kept observations go to, the lens-model and features CVs, holds no image crops)."""
        pos = {k: j for j, k in enumerate(self.used)}
        masks = [result.corner_masks.get(k, np.ones(len(self.points_px[pos[k]]), bool)) for k in result.used]
        return BoardObservations([self.points_board[pos[k]][m] for k, m in zip(result.used, masks, strict=True)],
                                 [self.points_px[pos[k]][m] for k, m in zip(result.used, masks, strict=True)],
                                 list(result.used), {**self.skipped, **result.rejected}, self.size, self.what,
                                 self.labels, self.circles)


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


def observe_board(images: Sequence[str | Path | np.ndarray], board, min_corners: int = 6,  # noqa: ANN001
                  method: str = "auto", image_gamma: float | None = None, find_markers: bool = False
                  ) -> BoardObservations:
    """The features of a ChArUco (corners), chessboard or circle-grid spec in every image that shows at least
    ``min_corners`` of them (what :func:`calibrate_observed` fits; the lens-model selection cross-validates on it).

    The board is found by its detection cascade (:class:`fgcal.vision.board_detect.BoardDetector`; ``method``
    forces one method); a ChArUco board of any ``features`` but ``markers``: its saddle corners (the marker
    corners of ``both`` / ``auto`` are edge-refined once a camera is known, :mod:`fgcal.vision.intrinsics_markers`;
    ``find_markers``: their markers found in the same decode, ``markers``, with ``image_gamma``, the images'
    response, as the edge refinement will take it). Chessboards and circle grids count only when the whole board is
    found; every image that is not used is in ``skipped`` with the reason. Circle grids: the blob centres (corrected
    in the calibration).
    """
    from fgcal.vision.board_detect import BoardDetector
    from fgcal.vision.detect import DetectorSettings, MarkerFinder

    if getattr(board, "kind", "") not in ("charuco", "chessboard", "circle-grid") or board.features == "markers":
        raise InputError(f"intrinsics need a ChArUco (corners), chessboard or circle-grid calibration board, got "
                         f"{getattr(board, 'kind', type(board).__name__)!r}")
    points = board.corners_board()
    detector = BoardDetector(board, method, circle_centres="blob")

    def detect(img: np.ndarray) -> tuple[np.ndarray, np.ndarray, str | None]:
        found = detector.detect(img)
        return points[found.ids], found.corners_px.reshape(-1, 2), found.reason

    what = {"charuco": "ChArUco", "chessboard": "chessboard", "circle-grid": "circle-grid"}[board.kind]
    markers: dict[int, tuple] = {}
    settings = DetectorSettings(board.dictionary, refine="edge", image_gamma=image_gamma) \
        if find_markers and has_both_features(board) else None
    finder = MarkerFinder(settings) if settings is not None else None
    kept_bytes = 0

    def keep_markers(k: int, img: np.ndarray, item: str | Path | np.ndarray) -> None:
        nonlocal kept_bytes
        if finder is None or kept_bytes > KEPT_MARKER_BYTES:
            return
        again = partial(read_grey, item)
        markers[k] = found = finder.find(img, again)
        kept_bytes += 0 if found[2] is None else int(np.asarray(getattr(found[2], "pixels", found[2])).nbytes)

    obs = _observe(images, detect, what, max(6, min_corners), keep_markers)
    obs.circles = board if board.kind == "circle-grid" else None
    obs.markers, obs.marker_settings = markers, "" if settings is None else settings.key()
    return obs


def calibrate_board(images: Sequence[str | Path | np.ndarray], board, *, min_images: int = 4,  # noqa: ANN001
                    min_corners: int = 6, flags: int = 0, method: str = "auto",
                    rejection: OutlierRejection | None = None, model: str = RADTAN) -> IntrinsicsResult:
    """Calibrate a ``model`` camera (:data:`fgcal.vision.camera.CAMERA_MODELS`) from images of a ChArUco,
    chessboard or circle-grid spec (:mod:`fgcal.vision.boards`): :func:`observe_board` then
    :func:`calibrate_observed`.

    Outlier images and corners are dropped by ``rejection`` (:class:`OutlierRejection`); every image that is not
    used is in ``skipped`` with the reason. Circle-grid centres are corrected for their perspective bias with
    each view's pose once the camera is known (two re-calibrations). ChArUco boards: the saddle corners, whatever
    their ``features``; the marker corners of ``both`` / ``auto`` are added by
    :func:`fgcal.solvers.camera.intrinsics_features.calibrate_board_features` (the camera stage of a solve).
    """
    obs = observe_board(images, board, min_corners, method)
    return calibrate_observed(obs, model, min_images=min_images, flags=flags, rejection=rejection,
                              min_corners=max(6, min_corners))


def calibrate_observed(obs: BoardObservations, model: str = RADTAN, *, min_images: int = 4, flags: int = 0,
                       rejection: OutlierRejection | None = None, min_corners: int = 6) -> IntrinsicsResult:
    """A ``model`` camera from board features already found (:func:`observe_board`), with outlier rejection
    (:func:`calibrate_points`); indices in the result refer to the input images. DetectionError when fewer
    than ``min_images`` images show the board."""
    labels = obs.labels or [f"image {k}" for k in range(max([*obs.used, *obs.skipped, -1]) + 1)]
    if len(obs.used) < max(int(min_images), 1):
        listed = "; ".join(f"{labels[k]}: {r}" for k, r in sorted(obs.skipped.items())[:8])
        more = f" (and {len(obs.skipped) - 8} more)" if len(obs.skipped) > 8 else ""
        raise DetectionError(f"{obs.what} calibration: only {len(obs.used)} usable images of {len(labels)}, need "
                             f"at least {min_images}; skipped: {listed}{more}")
    assert obs.size is not None
    res = calibrate_points(obs.points_board, obs.points_px, obs.size, model=model, flags=flags, rejection=rejection,
                           min_images=min_images, min_corners=min_corners, circles=obs.circles)
    used = obs.used
    skipped = dict(obs.skipped)
    for j, why in res.rejected.items():
        skipped[used[j]] = why
    return IntrinsicsResult(res.camera, res.rms_px, res.per_image_rms_px, len(res.used), [used[j] for j in res.used],
                            skipped, res.std_intrinsics, {used[j]: r for j, r in res.rejected.items()},
                            {used[j]: n for j, n in res.corners_rejected.items()},
                            {used[j]: n for j, n in res.n_corners.items()}, res.rms_all_px, list(labels),
                            {used[j]: m for j, m in res.corner_masks.items()})


def _label(item: str | Path | np.ndarray, k: int) -> str:
    return Path(item).name if isinstance(item, (str, Path)) else f"image {k}"


def grey_uint8(img: np.ndarray) -> np.ndarray:
    """A grey uint8 image of a grey or BGR image of any depth (min-max normalised when it is not uint8)."""
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.dtype != np.uint8:
        img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return img


def read_grey(item: str | Path | np.ndarray) -> np.ndarray:
    """:func:`grey_uint8` of an image file (decoded grey) or array."""
    return grey_uint8(cv2.imread(str(item), cv2.IMREAD_GRAYSCALE) if isinstance(item, (str, Path))
                      else np.asarray(item))


def _observe(images: Sequence[str | Path | np.ndarray], detect, what: str,  # noqa: ANN001
             min_corners: int, also: Callable[[int, np.ndarray, str | Path | np.ndarray], None] | None = None
             ) -> BoardObservations:
    """The board features of every image where ``detect(grey) -> (obj (M, 3), px (M, 2), why)`` finds at least
    ``min_corners`` of them (``also(k, grey, item)``: called for each such image while it is decoded)."""
    obj_pts: list[np.ndarray] = []
    img_pts: list[np.ndarray] = []
    used: list[int] = []
    skipped: dict[int, str] = {}
    size: tuple[int, int] | None = None
    labels = [_label(item, k) for k, item in enumerate(images)]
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
        img = grey_uint8(img)
        hw = (int(img.shape[1]), int(img.shape[0]))
        if size is not None and hw != size:
            skipped[k] = f"size {hw[0]}x{hw[1]} differs from {size[0]}x{size[1]}"
            continue
        obj, px, why = detect(img)
        if len(px) < min_corners:
            skipped[k] = why or f"{len(px)} {what} corners (< {min_corners})"
            continue
        size = hw
        obj_pts.append(np.asarray(obj, np.float64).reshape(-1, 3))
        img_pts.append(np.asarray(px, np.float64).reshape(-1, 2))
        used.append(k)
        if also is not None:
            also(k, img, item)
    return BoardObservations(obj_pts, img_pts, used, skipped, size, what, labels)


def _image_outliers(typical: np.ndarray, rej: OutlierRejection) -> np.ndarray:
    """Indices of views whose typical residual is far above the others' (:class:`OutlierRejection`)."""
    med = float(np.median(typical))
    sigma = 1.4826 * float(np.median(np.abs(typical - med)))
    return np.flatnonzero((typical > med + rej.image_mad * sigma) & (typical > rej.image_ratio * med))


def calibrate_points(obj_pts: Sequence[np.ndarray], img_pts: Sequence[np.ndarray], size: tuple[int, int], *,
                     model: str = RADTAN, flags: int = 0, rejection: OutlierRejection | None = None,
                     min_images: int = 4, min_corners: int = 6, circles=None) -> IntrinsicsResult:  # noqa: ANN001
    """A ``model`` camera from board points (M_i, 3) [m] and their pixels (M_i, 2) [px] per view, with outlier
    rejection.

    Rounds of: calibrate (:func:`fit_intrinsics`) -> drop the few corners of a view whose residuals are far above
    all others' (a view keeps at least ``min_corners``) -> else drop the views whose typical residual is far above
    the others' (never below ``min_images``) -> until nothing changes (``rejection.max_rounds``). ``circles`` (a
    circle-grid spec): the pixels are dot centres, corrected for their perspective bias at each view's pose after
    the first calibration. Indices in the result refer to the views as given; ``skipped`` holds the rejected
    views with their reasons.
    """
    rej = rejection or OutlierRejection()
    obj = [np.asarray(o, np.float64).reshape(-1, 3) for o in obj_pts]
    measured = [np.asarray(p, np.float64).reshape(-1, 2) for p in img_pts]
    keep_corners = [np.ones(len(p), bool) for p in measured]
    views = list(range(len(obj)))
    rejected: dict[int, str] = {}
    offsets = [np.zeros_like(p) for p in measured]
    rms_all = float("nan")
    for round_ in range(max(1, int(rej.max_rounds)) + (2 if circles is not None else 0)):
        o = [obj[v][keep_corners[v]] for v in views]
        p = [(measured[v] - offsets[v])[keep_corners[v]] for v in views]
        fit = fit_intrinsics(o, p, size, model, flags)
        rms_all = fit.rms_px if round_ == 0 else rms_all
        changed = False
        if circles is not None and round_ < 2:              # perspective bias of the dot centres at each pose
            offsets = _circle_offsets(circles, obj, views, fit, offsets)
            changed = True
        if rej.enabled and not changed:
            changed = _reject(rej, views, fit, o, p, keep_corners, rejected, min_images, min_corners)
        if not changed:
            break
    n_corners = {v: int(keep_corners[v].sum()) for v in views}
    corners_rejected = {v: int((~keep_corners[v]).sum()) for v in views if not keep_corners[v].all()}
    return IntrinsicsResult(fit.camera, fit.rms_px, fit.per_image_rms_px, len(views), views, dict(rejected),
                            fit.std_intrinsics, dict(rejected), corners_rejected, n_corners, rms_all,
                            [f"image {k}" for k in range(len(obj))], {v: keep_corners[v].copy() for v in views})


def _circle_offsets(board, obj: list[np.ndarray], views: list[int], fit: IntrinsicsFit,  # noqa: ANN001
                    offsets: list[np.ndarray]) -> list[np.ndarray]:
    """Per view the ellipse-centre offsets of every dot at the calibrated pose (:mod:`fgcal.vision.circle_centres`)."""
    from fgcal.vision.circle_centres import centre_offsets_px

    out = list(offsets)
    for j, v in enumerate(views):          # a circle grid is found whole: obj[v] is every dot in id order
        out[v] = centre_offsets_px(fit.T_cam_board[j], obj[v], board.radii(), fit.camera)
    return out


def _corner_outliers(o: np.ndarray, p: np.ndarray, T: np.ndarray, camera: Camera, limit_px: float,
                     most: int) -> np.ndarray | None:
    """(M,) True for the corners of one view that stay beyond ``limit_px`` when the view's pose is re-fitted
    without them (worst first, at most ``most``); None when more would have to go (the view is off as a whole)."""
    far = np.zeros(len(p), bool)
    while True:
        res = np.linalg.norm(reprojection_residuals(T, o, p, camera), axis=1)
        res[far | ~np.isfinite(res)] = -1.0
        worst = int(np.argmax(res))
        if res[worst] <= limit_px:
            return far
        if far.sum() >= most:
            return None
        far[worst] = True
        refit = solve_pnp(o[~far], p[~far], camera, T)
        T = refit.T_cam_target if refit.ok else T


def _reject(rej: OutlierRejection, views: list[int], fit: IntrinsicsFit, o: list[np.ndarray], p: list[np.ndarray],
            keep_corners: list[np.ndarray], rejected: dict[int, str], min_images: int, min_corners: int) -> bool:
    """One rejection step, in place; True when something was dropped.

    Corners first: a corner far off (``rej.corner_factor``) pulls its view's pose and so every
    residual of the view; removed one at a time (worst first, the view's pose re-fitted each time), at most
    ``rej.corner_fraction`` of a view's corners go. Only when no corner went: the views whose typical residual
    is far above the others' (a mis-detected view has more corners off than the fraction).
    """
    camera, per_view = fit.camera, fit.per_image_rms_px
    res = [reprojection_residuals(fit.T_cam_board[j], o[j], p[j], camera) for j in range(len(views))]
    limit = rej.corner_factor * float(np.percentile(np.linalg.norm(np.concatenate(res), axis=1), 90))
    changed = False
    for j, v in enumerate(views):
        most = min(int(rej.corner_fraction * len(p[j])), len(p[j]) - int(min_corners))
        far = _corner_outliers(o[j], p[j], fit.T_cam_board[j], camera, limit, max(most, 0))
        if far is not None and far.any():
            idx = np.flatnonzero(keep_corners[v])
            keep_corners[v][idx[far]] = False
            changed = True
    if changed:
        return True
    typical = np.array([np.median(np.linalg.norm(r, axis=1)) for r in res])
    bad = _image_outliers(typical, rej)
    if not len(bad) or len(views) - len(bad) < max(int(min_images), 1):
        return False
    med, med_rms = float(np.median(typical)), float(np.median(per_view))
    for j in sorted(bad, reverse=True):
        rejected[views[j]] = (f"outlier image: median corner residual {typical[j]:.3f} px against "
                              f"{med:.3f} px over the images (RMS {per_view[j]:.3f} px, median {med_rms:.3f})")
        log.info("intrinsics: %s", rejected[views[j]])
        del views[j]
    return True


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

    The board is found by the ChArUco detection cascade and outliers are rejected as in
    :func:`calibrate_board` (a legacy-pattern board: OpenCV's detector with its defaults only).
    """
    if not legacy_pattern:
        from fgcal.vision.boards import CharucoBoardSpec

        spec = CharucoBoardSpec(squares_x, squares_y, square_length, marker_length, dictionary)
        return calibrate_board(images, spec, min_images=min_images, min_corners=min_corners, flags=flags,
                               model=model)
    board = charuco_board(squares_x, squares_y, square_length, marker_length, dictionary, legacy_pattern)
    detector = cv2.aruco.CharucoDetector(board)

    def detect(img: np.ndarray) -> tuple[np.ndarray, np.ndarray, str | None]:
        view = detect_charuco(img, board, detector)
        return view.points_board, view.corners_px, None

    obs = _observe(images, detect, "ChArUco", max(6, min_corners))
    return calibrate_observed(obs, model, min_images=min_images, flags=flags, min_corners=max(6, min_corners))
