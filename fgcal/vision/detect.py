"""ArUco marker detection over many images, with a vectorised result container and an ``.npz`` cache.

OpenCV 5.1 API (docs/pitfalls.md): ``cv2.aruco.ArucoDetector``; ids come back as (N,), corners as N
arrays of (1, 4, 2) or (4, 2) — both are reshaped here to ``(N, 4, 2)``. Corner order is OpenCV's
(top-left, top-right, bottom-right, bottom-left seen from the front), the order of
:func:`fgcal.vision.targets.marker_corners_local`.

Parallelism: ``detect_images(workers=k)`` detects in this process and k - 1 helper processes, each decoding its own
images and holding its own detector, OpenCV single-threaded in each (``cv2.setNumThreads(1)``) so k workers use k
cores; ``workers=1`` detects in this process alone. Every worker takes the images one at a time from a shared
counter, each just before decoding it (this process starts while the helpers start), up to :data:`BATCH_IMAGES`
per batch, so that the workers finish within about one image of each other; each image is decoded and detected in
turn, then the batch's edge refinements run as one (``refine_corners_edge_many``: the result of an image does not
depend on its batch). Threads did not scale: the edge refinement is numpy code that holds the GIL (1.28x on 2
cores). Helpers are forked (a few ms to start) when this process runs no other Python thread, else started by a
fork server (a clean process, ~0.5 s once, from a thread while this process detects); either way the results are
those of ``workers=1``, bit for bit (docs/vision.md "Detection speed").
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import multiprocessing.connection
import os
import tempfile
import threading
import time
import warnings
import zipfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache, partial
from pathlib import Path

import cv2
import numpy as np

from fgcal.errors import DetectionError, FgcalError, InputError
from fgcal.validate import parse_member
from fgcal.vision.board_detect import BoardDetector, check_board_method
from fgcal.vision.boards import aruco_dictionary, is_point_board
from fgcal.vision.camera import Camera
from fgcal.vision.corners import (
    REFINE_METHODS,
    EdgeRefineOptions,
    EdgeResponse,
    ImageCrop,
    Refine,
    as_corners,
    as_grey_image,
    crop_around,
    n_cells_of,
    refine_corners_edge,
    refine_corners_edge_many,
)

CACHE_FORMAT = "fgcal-detections/3"  # 3: edge corners with half the profiles before the last pass (2026-12-25)

_REFINE = {
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
}


#: the measured default corner refinement per target type (docs/vision.md, "Which refinement where"):
#: ArUco marker corners (marker maps, grids, ChArUco ``features: markers``): ``edge`` with the per-marker subpix
#: fallback (renders: 0.09 vs 0.25 px RMS against truth and -0.08 vs -0.97 % marker scale on boards; real ChArUco
#: images: held-out reprojection within +-0.15 px of subpix either way). Saddle-corner boards (chessboard,
#: ChArUco ``features: corners``, the ChArUco default: 2.34 vs 2.9 px held out on the real set) always use
#: OpenCV's own sub-pixel saddle fit (:func:`resolve_refine` names it ``"subpix"``).
DEFAULT_REFINE = {"marker-map": "edge", "aruco-grid": "edge", "charuco": "edge"}


def resolve_refine(target, refine: str | None = "auto") -> str:  # noqa: ANN001 - MarkerMap or a board spec
    """``refine`` itself, or for ``None`` / ``"auto"`` the measured default of the target's type.

    A board observed through its saddle corners has one refinement, the saddle fit of its detection cascade
    (named ``"subpix"``): ``auto`` and ``subpix`` give it; a circle grid has its own centres (``"auto"``); any
    other choice is an InputError instead of being ignored.
    """
    if getattr(target, "features", "markers") == "centres":
        if refine in (None, "auto"):
            return "auto"
        raise InputError(f"refine {refine!r} refines ArUco marker corners; a circle grid's centres are the dots' "
                         "centroids with their perspective bias removed (dataset.yaml detection: {circle_centres}): "
                         "use refine auto")
    if getattr(target, "features", "markers") == "corners":
        if refine in (None, "auto", "subpix"):
            return "subpix"
        raise InputError(f"refine {refine!r} refines ArUco marker corners; a {target.kind} observed through its "
                         "saddle corners uses the saddle fit of its detection cascade (docs/targets.md): use refine "
                         "auto (or subpix), or set the target's features: markers")
    if refine not in (None, "auto"):
        return str(refine)
    return DEFAULT_REFINE.get(getattr(target, "kind", "marker-map"), "edge")


@dataclass(frozen=True)
class DetectorSettings:
    """Everything that changes what the detector returns (part of the cache key).

    Attributes:
        dictionary: OpenCV predefined dictionary name.
        refine: corner refinement, ``"edge"`` (fgcal's line fit to the marker edges, docs/corner-accuracy.md:
            unbiased; a marker it cannot refine keeps its subpix corners and is flagged in
            ``Detections.fallback_reason``), ``"subpix"``, ``"contour"``, ``"apriltag"`` or ``"none"``.
            ``"apriltag"`` is slow with noise (~200 ms) and biased by ~0.45 px (docs/pitfalls.md).
            Saddle-corner boards (``board_key``) use OpenCV's own sub-pixel saddle fit (see :func:`resolve_refine`).
        camera_key: the intrinsics used by ``"edge"`` (to undistort edge points), as JSON; part of the key.
        subpix_win_size: half size of the ``cornerSubPix`` search window [px]; the window is
            (2w+1) x (2w+1). 5 suits markers of 40-150 px; keep it below a quarter of a marker side.
        subpix_max_iterations: iteration limit of ``cornerSubPix``.
        subpix_min_accuracy: stop when a corner moves less than this [px].
        min_marker_distance_rate: OpenCV's default 0.125 merges a marker's outline with a white
            border's and drops ~1 % of squarely-facing markers; 0.05 finds them (docs/pitfalls.md).
        board_key: the board (JSON of its spec) when saddle corners are detected instead of markers.
        image_gamma: ``"edge"``: the images hold light^(1/gamma) and the edge profiles are linearised with
            v^gamma (``EdgeRefineOptions(response="gamma")``, docs/corner-accuracy.md); None: linear images.
        board_method: point boards: ``"auto"`` (the detection cascade) or one method
            (:data:`fgcal.vision.board_detect.BOARD_METHODS`; dataset.yaml ``detection: {method}``).
        circle_centres: circle grids: ``"conic"`` (perspective bias removed with the camera) or ``"blob"``.
    """

    dictionary: str
    refine: str = "subpix"
    subpix_win_size: int = 5
    subpix_max_iterations: int = 30
    subpix_min_accuracy: float = 0.01
    min_marker_distance_rate: float = 0.05
    camera_key: str = ""
    board_key: str = ""
    image_gamma: float | None = None
    board_method: str = "auto"
    circle_centres: str = "conic"

    def edge_options(self) -> EdgeRefineOptions:
        """The edge refinement of these settings: the dictionary's cells across a marker, the image response."""
        response = {} if self.image_gamma is None else {"response": "gamma", "response_gamma": self.image_gamma}
        return EdgeRefineOptions(n_cells=n_cells_of(self.dictionary), **response)

    def key(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)


def detector_parameters(settings: DetectorSettings) -> cv2.aruco.DetectorParameters:
    """``cv2.aruco.DetectorParameters`` tuned as described in :class:`DetectorSettings` (``"edge"`` detects
    with subpix first)."""
    if settings.refine not in _REFINE and settings.refine != "edge":
        raise InputError(f"refine must be one of {sorted([*_REFINE, 'edge'])}, got {settings.refine!r}")
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = _REFINE.get(settings.refine, cv2.aruco.CORNER_REFINE_SUBPIX)
    params.cornerRefinementWinSize = int(settings.subpix_win_size)
    params.cornerRefinementMaxIterations = int(settings.subpix_max_iterations)
    params.cornerRefinementMinAccuracy = float(settings.subpix_min_accuracy)
    params.minMarkerDistanceRate = float(settings.min_marker_distance_rate)
    return params


def make_detector(dictionary: str, refine: str = "subpix", *, subpix_win_size: int = 5,
                  subpix_max_iterations: int = 30, subpix_min_accuracy: float = 0.01,
                  min_marker_distance_rate: float = 0.05) -> cv2.aruco.ArucoDetector:
    """An ``ArucoDetector`` for ``dictionary`` with the settings of :class:`DetectorSettings`."""
    return _detector_from_settings(DetectorSettings(
        dictionary, refine, subpix_win_size, subpix_max_iterations, subpix_min_accuracy,
        min_marker_distance_rate))


def _detector_from_settings(settings: DetectorSettings) -> cv2.aruco.ArucoDetector:
    return cv2.aruco.ArucoDetector(aruco_dictionary(settings.dictionary), detector_parameters(settings))


def detect_markers(image: np.ndarray, detector: cv2.aruco.ArucoDetector) -> tuple[np.ndarray, np.ndarray]:
    """Detect markers in one image (grey or BGR).

    Returns:
        ids: (N,) int32 marker ids; corners_px: (N, 4, 2) float64 corners [px] in OpenCV order.
    """
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if img.ndim != 2 or img.size == 0:
        raise InputError(f"image must be a non-empty grey or BGR array, got shape {np.shape(image)}")
    corners, ids, _ = detector.detectMarkers(img)
    if ids is None or len(ids) == 0:
        return np.zeros(0, np.int32), np.zeros((0, 4, 2))
    return (np.asarray(ids, np.int32).ravel(),
            np.asarray(corners, dtype=float).reshape(-1, 4, 2))


@dataclass
class Detections:
    """Feature detections of a list of images, one row per detected marker (P = 4) or saddle corner (P = 1).

    Attributes:
        image_paths: (n_images,) the images, in input order (str paths, or labels for in-memory images).
        image_index: (N,) index into ``image_paths`` of each detection.
        marker_id: (N,) marker id (or board corner id).
        corners_px: (N, P, 2) corners [px], OpenCV order.
        seconds: (n_images,) wall time of read + detect per image [s] (NaN when taken from the cache).
        skipped: image index -> reason (unreadable file, no markers).
        settings_key: the detector settings these came from (JSON).
        fallback_reason: (N,) ``""`` where the requested refinement was applied, else why the marker kept
            its subpix corners instead (the edge fit's reason); never a silent drop.
        board_method: point boards: image index -> the detection method that found the board
            (:data:`fgcal.vision.board_detect.BOARD_METHODS`); images where none did are in ``skipped``.
    """

    image_paths: list[str]
    image_index: np.ndarray
    marker_id: np.ndarray
    corners_px: np.ndarray
    seconds: np.ndarray = field(default_factory=lambda: np.zeros(0))
    skipped: dict[int, str] = field(default_factory=dict)
    settings_key: str = ""
    file_keys: list[str] = field(default_factory=list)
    fallback_reason: np.ndarray | None = None
    board_method: dict[int, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.image_index = np.asarray(self.image_index, np.int64).ravel()
        self.marker_id = np.asarray(self.marker_id, np.int64).ravel()
        c = np.asarray(self.corners_px, float)
        self.corners_px = c.reshape(-1, c.shape[-2] if c.ndim == 3 else 4, 2)
        n = len(self.image_index)
        if len(self.marker_id) != n or len(self.corners_px) != n:
            raise InputError(f"Detections: image_index, marker_id, corners_px lengths differ "
                             f"({n}, {len(self.marker_id)}, {len(self.corners_px)})")
        if len(self.seconds) != len(self.image_paths):
            self.seconds = np.full(len(self.image_paths), np.nan)
        fb = np.full(n, "", dtype=object) if self.fallback_reason is None else \
            np.asarray(self.fallback_reason, dtype=object).ravel()
        if len(fb) != n:
            raise InputError(f"Detections: fallback_reason has {len(fb)} entries for {n} detections")
        self.fallback_reason = fb

    @property
    def fallback(self) -> np.ndarray:
        """(N,) True where the requested refinement failed and the subpix corners were kept."""
        return self.fallback_reason != ""

    def board_method_counts(self) -> dict[str, int]:
        """Detection method -> number of images whose board it found (point boards; empty otherwise)."""
        out: dict[str, int] = {}
        for m in self.board_method.values():
            out[m] = out.get(m, 0) + 1
        return dict(sorted(out.items()))

    def fallback_counts(self) -> dict[str, int]:
        """Reason (without numbers) -> number of markers that fell back to subpix."""
        return count_reasons(self.fallback_reason[self.fallback])

    @classmethod
    def from_lists(cls, ids_per_image: Sequence[np.ndarray], corners_per_image: Sequence[np.ndarray],
                   image_paths: Sequence[str] | None = None) -> Detections:
        """Build from per-image ``ids (n_i,)`` and ``corners_px (n_i, 4, 2)`` (e.g. synthetic data)."""
        n = len(ids_per_image)
        paths = list(image_paths) if image_paths is not None else [f"image{i}" for i in range(n)]
        counts = [len(np.ravel(ids)) for ids in ids_per_image]
        return cls(paths, np.repeat(np.arange(n), counts),
                   np.concatenate([np.ravel(i) for i in ids_per_image]) if n else np.zeros(0),
                   _stack_corners(corners_per_image),
                   skipped={i: "no markers" for i, c in enumerate(counts) if c == 0})

    @property
    def n_images(self) -> int:
        return len(self.image_paths)

    def for_image(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(ids (n,), corners_px (n, P, 2)) of image ``i``."""
        sel = self.image_index == i
        return self.marker_id[sel], self.corners_px[sel]

    def images_with_markers(self) -> np.ndarray:
        """Sorted indices of the images with at least one detection."""
        return np.unique(self.image_index)

    def save(self, path: str | Path) -> Path:
        """Write one ``.npz`` file atomically (temp file in the same folder + ``os.replace``)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".npz", dir=path.parent)
        os.close(fd)
        try:
            np.savez_compressed(
                tmp, format=np.array(CACHE_FORMAT), image_paths=np.array(self.image_paths, dtype=str),
                image_index=self.image_index, marker_id=self.marker_id, corners_px=self.corners_px,
                seconds=self.seconds, skipped_index=np.array(sorted(self.skipped), np.int64),
                skipped_reason=np.array([self.skipped[k] for k in sorted(self.skipped)], dtype=str),
                settings_key=np.array(self.settings_key), file_keys=np.array(self.file_keys, dtype=str),
                fallback_reason=np.array(self.fallback_reason.tolist(), dtype=str).reshape(-1),
                board_method_index=np.array(sorted(self.board_method), np.int64),
                board_method=np.array([self.board_method[k] for k in sorted(self.board_method)], dtype=str))
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    @classmethod
    def load(cls, path: str | Path) -> Detections:
        """Read a file written by :meth:`save`; DetectionError if it is not one."""
        try:
            with np.load(path, allow_pickle=False) as z:
                if str(z["format"]) != CACHE_FORMAT:
                    raise DetectionError(f"{path}: format {z['format']!s}, expected {CACHE_FORMAT}")
                reasons = [str(r) for r in z["skipped_reason"]]
                methods = dict(zip((int(i) for i in z["board_method_index"]), (str(m) for m in z["board_method"]),
                                   strict=True)) if "board_method" in z else {}
                return cls([str(p) for p in z["image_paths"]], z["image_index"], z["marker_id"],
                           z["corners_px"], z["seconds"],
                           dict(zip((int(i) for i in z["skipped_index"]), reasons, strict=True)),
                           str(z["settings_key"]), [str(k) for k in z["file_keys"]],
                           np.array([str(r) for r in z["fallback_reason"]], dtype=object), methods)
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:  # a corrupt cache is rebuilt
            raise DetectionError(f"{path}: not a readable detections cache ({exc})") from exc


def _stack_corners(corners: Sequence[np.ndarray]) -> np.ndarray:
    """Concatenate per-image (n_i, P, 2) corner arrays (empty ones may have any P) -> (N, P, 2)."""
    arrs = [np.asarray(c, float) for c in corners]
    full = [a.reshape(-1, a.shape[-2] if a.ndim == 3 else 4, 2) for a in arrs if a.size]
    if not full:
        return np.zeros((0, 4, 2))
    if len({a.shape[1] for a in full}) > 1:
        raise InputError("Detections: images mix features with different numbers of points")
    return np.concatenate(full)


def count_reasons(reasons: Sequence[str]) -> dict[str, int]:
    """Reason -> count, with numbers replaced by ``#`` so that e.g. all "too small: 12 px" count together."""
    import re

    out: dict[str, int] = {}
    for r in reasons:
        key = re.sub(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?", "#", str(r))
        out[key] = out.get(key, 0) + 1
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


#: largest image fgcal decodes [px]; a larger size in the file header is refused before decoding
MAX_IMAGE_PIXELS = 200_000_000


def read_image_size(path: str | Path, error: type[FgcalError] = DetectionError) -> tuple[int, int]:
    """(width, height) [px] of an image file from its header only (Pillow), without decoding the pixels.

    Raises ``error`` if the file is missing or not an image, or declares more than :data:`MAX_IMAGE_PIXELS`.
    """
    size = _image_header(path)
    if isinstance(size, str):
        raise error(f"{path}: {size}")
    return size


def _image_header(path: str | Path) -> tuple[int, int] | str:
    """(width, height) from the header, or the reason the file cannot be decoded."""
    from PIL import Image, UnidentifiedImageError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                w, h = (int(v) for v in im.size)
    except FileNotFoundError:
        return "missing file"
    except Image.DecompressionBombError:
        return f"too large: the header declares more than {MAX_IMAGE_PIXELS} px (not decoded)"
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError, EOFError):
        return "not an image"
    if w * h > MAX_IMAGE_PIXELS or w < 1 or h < 1:
        return f"too large: the header declares {w}x{h} px, at most {MAX_IMAGE_PIXELS} px (not decoded)"
    return w, h


def _header_problems(paths: Sequence[str], keys: Sequence[str], camera) -> dict[int, str]:  # noqa: ANN001
    """Index -> skip reason for images that are missing, not images or too large (headers only, no decoding).

    An image whose header size differs from ``camera``'s width x height raises DetectionError: that is a
    wrong camera (or a wrong image), and solving on would give a silently wrong answer.
    """
    out: dict[int, str] = {}
    for i, p in enumerate(paths):
        if keys[i] == "missing":
            out[i] = "unreadable: missing file"
            continue
        size = _image_header(p)
        if isinstance(size, str):
            out[i] = f"unreadable: {size}"
            continue
        w, h = size
        if camera is not None and (w, h) != (int(camera.width), int(camera.height)):
            raise DetectionError(f"{p}: image is {w}x{h} px but the camera is {camera.width}x{camera.height} px "
                                 "(dataset.yaml camera: width, height); fix the camera or the images")
    return out


def file_key(path: str | Path) -> str:
    """``"<size>:<mtime_ns>"`` of a file, or ``"missing"``: changes when the file does."""
    try:
        st = os.stat(path)
    except OSError:
        return "missing"
    return f"{st.st_size}:{st.st_mtime_ns}"


def cache_key(paths: Sequence[str | Path], settings: DetectorSettings) -> str:
    """SHA-256 over the detector settings and every image's path, size and mtime."""
    h = hashlib.sha256(settings.key().encode())
    for p in paths:
        h.update(f"\n{p}\t{file_key(p)}".encode())
    return h.hexdigest()


def detect_images(paths: Sequence[str | Path], dictionary: str, workers: int = 1,
                  progress: Callable[[int, int], None] | None = None,
                  cache_path: str | Path | None = None,
                  settings: DetectorSettings | None = None, camera=None,  # noqa: ANN001
                  board=None) -> Detections:  # noqa: ANN001
    """Detect markers (or a board's saddle corners) in many image files.

    Args:
        paths: image files (png, jpg, bmp, ...).
        dictionary: OpenCV dictionary name (ignored if ``settings`` is given).
        workers: number of worker processes (1: this process; see the module docstring).
        progress: called as ``progress(done, total)`` after each image.
        cache_path: ``.npz`` cache; images whose path, size and mtime and the detector settings match
            the cache are taken from it instead of being detected again.
        settings: detector settings (default ``DetectorSettings(dictionary)``).
        camera: intrinsics for ``refine="edge"`` (a :class:`fgcal.vision.camera.Camera`; None: no undistortion).
        board: a point board (chessboard, ChArUco with ``features == "corners"``, circle grid;
            :mod:`fgcal.vision.boards`): detect its saddle corners / circle centres (P = 1) with its detection
            cascade (:class:`fgcal.vision.board_detect.BoardDetector`; ``settings.board_method``) instead of
            ArUco markers; circle centres are corrected for their perspective bias with ``camera``.

    Returns:
        :class:`Detections`; unreadable images and images without markers are listed in ``skipped``
        with the reason (never raised). With ``refine="edge"`` a marker whose edge fit fails keeps its
        subpix corners and its reason is in ``fallback_reason``; a board's method per image in ``board_method``.
    """
    settings, corners_board = _detection_settings(settings or DetectorSettings(dictionary), camera, board)
    paths = [str(p) for p in paths]
    keys = [file_key(p) for p in paths]
    cached = _cached_detections(cache_path, settings)
    bad_header = _header_problems(paths, keys, camera)
    if paths and len(bad_header) == len(paths):
        first = min(bad_header)
        raise DetectionError(f"none of the {len(paths)} images can be read ({paths[first]}: {bad_header[first]}); "
                             "is the images/ folder there?")
    todo = [i for i, (p, k) in enumerate(zip(paths, keys, strict=True)) if (p, k) not in cached]
    # per image: ids, corners, skip reason, seconds, fallback reasons, board method
    results: dict[int, tuple] = {}
    for i, (p, k) in enumerate(zip(paths, keys, strict=True)):
        if (p, k) in cached:
            ids, corners, skip, fb, method = cached[(p, k)]
            results[i] = (ids, corners, skip, np.nan, fb, method)
    if progress is not None and results:
        progress(len(results), len(paths))
    if todo:
        job = _DetectJob(settings, camera, board if corners_board else None)
        _run_workers(job, [(i, paths[i], bad_header.get(i)) for i in todo], workers, results, progress, len(paths))
    det = _assemble(paths, keys, results, settings)
    if cache_path is not None and todo:
        det.save(cache_path)
    return det


def _detection_settings(settings: DetectorSettings, camera, board) -> tuple[DetectorSettings, bool]:  # noqa: ANN001
    """The settings the cache is keyed on (a point board's with its method and, for conic circle centres, the
    camera; the camera of an edge refinement) and whether a point board is detected; the dictionary, method
    and settings are checked before any work."""
    corners_board = board is not None and is_point_board(board)
    if corners_board:
        check_board_method(board, settings.board_method, "board_method")
        circles = board.kind == "circle-grid"
        conic = circles and camera is not None and settings.circle_centres == "conic"
        settings = replace(settings, refine="auto" if circles else "subpix",
                           camera_key=json.dumps(camera.to_dict(), sort_keys=True) if conic else "",
                           circle_centres=settings.circle_centres if circles else "",
                           board_key=json.dumps(board.to_dict(), sort_keys=True))
    if settings.refine == "edge" and camera is not None and not settings.camera_key:
        settings = replace(settings, camera_key=json.dumps(camera.to_dict(), sort_keys=True))
    if not corners_board:
        _detector_from_settings(settings)  # validate the dictionary and settings before any work
    return settings, corners_board


def _cached_detections(cache_path: str | Path | None, settings: DetectorSettings) -> dict[tuple[str, str], tuple]:
    """(path, file key) -> (ids, corners, skip reason, fallback reasons, board method) of a cache made with these
    settings."""
    cached: dict[tuple[str, str], tuple] = {}
    if cache_path is None or not Path(cache_path).exists():
        return cached
    try:
        old = Detections.load(cache_path)
    except DetectionError:
        return cached
    if old.settings_key == settings.key() and len(old.file_keys) == old.n_images:
        for i, (p, k) in enumerate(zip(old.image_paths, old.file_keys, strict=True)):
            if k != "missing":
                ids, corners = old.for_image(i)
                cached[(p, k)] = (ids, corners, old.skipped.get(i), old.fallback_reason[old.image_index == i],
                                  old.board_method.get(i, ""))
    return cached


def _detect_many(images: Iterable[tuple[np.ndarray | None, str | None, Callable[[], np.ndarray] | None]],
                 detector, settings: DetectorSettings, camera) -> list[tuple]:  # noqa: ANN001
    """Per image (decoded, or None with the header's problem; and how to decode it again, or None): (ids, corners,
    skip reason or None, fallback reasons, board method or ""); ``detector`` an ArUco detector or a
    :class:`BoardDetector`. Each image is detected as it comes (``images`` may decode lazily: an image is detected
    while it is still in the cache); then only what its edge refinement samples is kept
    (:func:`fgcal.vision.corners.crop_around`, the image itself freed: the next decode reuses its memory), and the
    images' edge refinements run as one (:func:`fgcal.vision.corners.refine_corners_edge_many`: per image the result
    alone, bit for bit)."""
    out: list = []
    markers = settings.refine == "edge" and not isinstance(detector, BoardDetector)
    options = settings.edge_options() if markers else None
    keep: dict[int, np.ndarray | ImageCrop] = {}         # what the edge refinement of image j samples
    for j, (img, header_problem, again) in enumerate(images):
        if img is None:
            out.append((np.zeros(0, np.int32), np.zeros((0, 4, 2)), header_problem or "unreadable: not an image",
                        np.zeros(0, object), ""))
        elif isinstance(detector, BoardDetector):
            found = detector.detect(img)
            out.append((found.ids, found.corners_px, found.reason, np.full(len(found.ids), "", dtype=object),
                        found.method))
        else:
            ids, corners, kept = _find_markers(img, detector, options, again)
            out.append((ids, corners, None if len(ids) else "no markers", np.full(len(ids), "", dtype=object), ""))
            if kept is not None:
                keep[j] = kept
        del img
    _refine_kept(out, keep, camera, options)
    return out


def _find_markers(img: np.ndarray, detector: cv2.aruco.ArucoDetector, options: EdgeRefineOptions | None,
                  again: Callable[[], np.ndarray] | None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray | ImageCrop | None]:
    """One grey image's markers (ids, corners) and, with edge ``options``, what their edge refinement samples (None
    without markers): a linear response only the part around them (:func:`crop_around`, ``again``: the whole image
    when a pass samples outside it), a non-linear one the whole image (it is linearised)."""
    ids, corners = detect_markers(img, detector)
    if options is None or not len(ids):
        return ids, corners, None
    return ids, corners, crop_around(img, corners, options, again) if options.response is EdgeResponse.LINEAR else img


def _refine_kept(out: list[tuple], keep: dict[int, np.ndarray | ImageCrop], camera: Camera | None,
                 options: EdgeRefineOptions | None) -> None:
    """The edge refinement of the images ``keep`` holds (index into ``out``, :func:`_detect_many`'s rows), as one
    (:func:`fgcal.vision.corners.refine_corners_edge_many`), written into ``out``; ``keep`` is emptied."""
    if not keep:
        return
    todo = sorted(keep)
    refined = refine_corners_edge_many([keep.pop(j) for j in todo], [out[j][1] for j in todo], camera, options)
    for j, (new, ok, reasons) in zip(todo, refined, strict=True):
        ids, corners, skip, fallback, method = out[j]
        # a marker the edge fit rejects keeps its subpix corners, flagged with the reason (never dropped)
        fallback[~ok] = [f"edge fit failed ({reasons[k]}): subpix corners kept" for k in np.nonzero(~ok)[0]]
        out[j] = (ids, np.where(ok[:, None, None], new, corners), skip, fallback, method)


class MarkerFinder:
    """ArUco markers found in grey images now and edge-refined later, once a camera is known (what
    :func:`detect_images` does with ``settings.refine == "edge"`` in one go): :meth:`find` one image — (ids,
    corners, what the refinement samples: a crop around the markers, the whole image for a non-linear response) —,
    :meth:`refine` those of many images with a camera. The same markers and corners, bit for bit, as detecting and
    refining each image from its file (the board intrinsics find them in the first pass over the calibration images,
    with the board, and refine them with its camera: one decode per image)."""

    def __init__(self, settings: DetectorSettings) -> None:
        if settings.refine != "edge":
            raise InputError(f"MarkerFinder refines edges, got refine {settings.refine!r}")
        self.settings, self.options = settings, settings.edge_options()
        self._detector = _detector_from_settings(settings)

    def find(self, img: np.ndarray, again: Callable[[], np.ndarray] | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray | ImageCrop | None]:
        """Grey uint8 ``img``'s markers and what their refinement samples (``again``: the whole image, if asked)."""
        return _find_markers(img, self._detector, self.options, again)

    def refine(self, found: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray | ImageCrop | None]],
               camera: Camera | None) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """:meth:`find`'s results refined with ``camera``'s distortion: per image (ids (N,), corners (N, 4, 2) [px],
        fallback (N,) True where the edge fit failed and the subpix corners were kept)."""
        out = [(ids, corners, None, np.full(len(ids), "", dtype=object), "") for ids, corners, _ in found]
        _refine_kept(out, {j: f[2] for j, f in enumerate(found) if f[2] is not None}, camera, self.options)
        return [(np.asarray(ids, int), np.asarray(c, float).reshape(-1, 4, 2),
                 np.array([bool(f) for f in fb], bool)) for ids, c, _, fb, _ in out]


#: per thread: settings / board key -> detector (a worker process builds its own once)
_DETECTORS = threading.local()


@dataclass(frozen=True)
class _DetectJob:
    """Detection of a batch of image files, picklable for worker processes: ``job([(index, path, header problem),
    ...])`` -> ``[(index, (ids, corners, skip reason, seconds, fallback reasons, board method)), ...]``; seconds:
    decode + detect [s]; board method: the cascade's method that found a board ("" for markers)."""

    settings: DetectorSettings
    camera: Camera | None
    board: object = None           # a board spec: its saddle corners instead of markers

    def detector(self):  # noqa: ANN201 - ArucoDetector or BoardDetector
        cache = _DETECTORS.__dict__.setdefault("by_key", {})
        key = (self.settings.key(), self.settings.board_key)     # the key holds the camera when it matters
        if key not in cache:
            if self.board is None:
                cache[key] = _detector_from_settings(self.settings)
            else:
                cache[key] = BoardDetector(self.board, self.settings.board_method, self.camera,
                                           self.settings.circle_centres or "blob")
        return cache[key]

    def __call__(self, items: Iterable[tuple[int, str, str | None]]) -> list[tuple[int, tuple]]:
        """A batch of images (their edge refinements as one; ``items`` may be taken lazily, one image as the previous
        is detected: :func:`_claims`); seconds per image: its decode and detection plus its share (by markers) of the
        batch's refinement."""
        seconds: list[float] = []
        taken: list[tuple[int, str, str | None]] = []
        # markers keep only copies of what they need of an image (its crop), so the batch decodes into one buffer
        reuse = self.board is None and not (self.settings.refine == "edge" and self.settings.image_gamma is not None)

        def decode() -> Iterator[tuple[np.ndarray | None, str | None, Callable[[], np.ndarray] | None]]:
            buffer = None
            for item in items:
                taken.append(item)
                _, path, header_problem = item
                t1 = time.perf_counter()
                img = None if header_problem is not None else _decode(path, buffer)
                if reuse and img is not None:
                    buffer = img
                seconds.append(time.perf_counter() - t1)
                yield img, header_problem, partial(_read_again, path)
                del img

        t1 = time.perf_counter()
        found = _detect_many(decode(), self.detector(), self.settings, self.camera)
        if not found:
            return []
        rest = time.perf_counter() - t1 - sum(seconds)
        markers = np.array([max(len(f[0]), 1) for f in found], float)
        seconds = np.array(seconds) + rest * markers / markers.sum()
        return [(i, (ids, corners, skip, float(sec), fallback, method))
                for (i, _, _), (ids, corners, skip, fallback, method), sec in zip(taken, found, seconds, strict=True)]


def _decode(path: str, buffer: np.ndarray | None) -> np.ndarray | None:
    """A grey image decoded from ``path`` (None: not decodable), into ``buffer`` when it has the image's size: the
    previous image's memory instead of fresh pages (a 1280 x 720 image is 225 pages that the system maps and zeroes
    anew each time it is freed and allocated again: 250 -> 55 page faults and ~1 ms CPU per image on the loaded
    machine; docs/vision.md "Detection speed"). OpenCV decodes into a given buffer only when the file is an image
    of its size: another size raises, and a file it cannot decode may leave the buffer as it was and return it. So
    the buffer's last row is marked first (a pattern no decoded row is expected to have), and if the call raises,
    fails or leaves the mark, the file is decoded again as ``cv2.imread`` alone does (the only answer used)."""
    if buffer is None or buffer.ndim != 2 or buffer.dtype != np.uint8 or not buffer.flags.c_contiguous:
        return cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    mark = _row_mark(buffer.shape[1])
    buffer[-1] = mark
    try:
        img = cv2.imread(path, buffer, cv2.IMREAD_GRAYSCALE)
    except cv2.error:                                   # another size than the buffer's
        img = None
    if img is None or img.shape != buffer.shape or np.array_equal(img[-1], mark):
        return cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    return img


@lru_cache(maxsize=4)
def _row_mark(width: int) -> np.ndarray:
    """The mark :func:`_decode` writes into a buffer's last row: 0, 255, 1, 254, ... (read-only)."""
    j = np.arange(width)
    mark = np.where(j % 2 == 0, j // 2 % 128, 255 - j // 2 % 128).astype(np.uint8)
    mark.flags.writeable = False
    return mark


def _read_again(path: str) -> np.ndarray:
    """An image file decoded again (an edge refinement that samples outside the crop kept of it)."""
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise DetectionError(f"{path}: unreadable when decoded again for its edge refinement (changed meanwhile?)")
    return img


#: fewest images per worker for which worker processes are started (fewer: detected in this process)
MIN_IMAGES_PER_WORKER = 4


#: most images per batch of a worker (their edge refinements run as one: fewer, larger array operations)
BATCH_IMAGES = 16


def _run_workers(job: _DetectJob, items: list[tuple[int, str, str | None]], workers: int,
                 results: dict[int, tuple], progress: Callable[[int, int], None] | None, total: int) -> None:
    """``job`` over batches of ``items``: in this process (``workers`` 1, or too few images: consecutive batches of
    :data:`BATCH_IMAGES`), else on this process and ``workers - 1`` helper processes that take the images one at a
    time from a shared counter, each just before decoding it, and refine what they took as one batch of up to
    :data:`BATCH_IMAGES` (this process starts on its first batch while the helpers start). So the workers finish
    within about one image of each other and every batch but each worker's last is a full one."""
    workers = min(int(workers), len(items) // MIN_IMAGES_PER_WORKER)

    def collect(found: list[tuple[int, tuple]]) -> None:
        for i, res in found:
            results[i] = res
        if progress is not None:
            progress(len(results), total)

    if workers <= 1:
        for j in range(0, len(items), BATCH_IMAGES):
            collect(job(items[j:j + BATCH_IMAGES]))
        return
    old_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)      # before forking: no OpenCV pool thread waits on a condition a child would inherit
    job.detector()            # built once here: a forked helper inherits it
    helpers = _Helpers(job, items, workers - 1)
    finished = False
    try:
        while found := job(helpers.claims()):
            helpers.mine(len(found))
            collect(found)
            for found in helpers.finished(block=False):
                collect(found)
        while helpers.pending():
            for found in helpers.finished(block=True):
                collect(found)
        for found in helpers.finished(block=False):    # a helper that died after all was done is still an error
            collect(found)
        finished = True
    finally:
        try:
            helpers.close(finished)
        finally:
            cv2.setNumThreads(old_threads)


class _Helpers:
    """Helper processes of :func:`_run_workers`: each takes the next image (``claims``: a counter shared with this
    process, one image at a time, up to :data:`BATCH_IMAGES` per batch), detects its batch and sends the results
    back through its own pipe; ``finished`` yields the results sent so far (``block``: waits for at least one
    message), ``pending`` says whether an image a helper took is still out. Forked when safe
    (:func:`_process_context`: tens of ms, started here), else started by a fork server (a clean process, ~0.5 s
    the first time: started from a thread, so this process detects meanwhile)."""

    def __init__(self, job: _DetectJob, items: list, n: int) -> None:
        ctx = _process_context()
        forked = ctx.get_start_method() == "fork"
        self.items = items
        self.next = ctx.Value("i", 0)                  # the next image to take (with its lock)
        self.done = 0                                  # images whose results arrived (this process's included)
        self.procs: list = []
        self.conns: list = []
        self.open: list = []                           # the pipes of helpers that have not said they are done
        for _ in range(n):
            recv, send = ctx.Pipe(duplex=False)
            self.conns.append(recv)
            self.open.append(recv)
            proc = ctx.Process(target=_helper_main, args=(job, items, self.next, send, not forked), daemon=True,
                               name="fgcal-detect")
            self.procs.append((proc, send))
        self._starter = None
        if forked:
            self._start()
        else:
            self._starter = threading.Thread(target=self._start, name="fgcal-detect-start", daemon=True)
            self._starter.start()

    def _start(self) -> None:
        for proc, send in self.procs:
            proc.start()
            send.close()

    def claims(self) -> Iterator[tuple[int, str, str | None]]:
        """This process's next batch, taken one image at a time (see :func:`_claims`)."""
        return _claims(self.next, self.items)

    def mine(self, n: int) -> None:
        """``n`` images this process detected."""
        self.done += n

    def pending(self) -> bool:
        return self.done < len(self.items)

    def finished(self, block: bool, timeout: float | None = None) -> Iterator[list[tuple[int, tuple]]]:
        if not self.open:
            if block:
                raise DetectionError("detection workers: images missing but no worker left (internal error)")
            return
        ready = multiprocessing.connection.wait(self.open, timeout=timeout if block else 0)
        for conn in ready:
            try:
                kind, payload = conn.recv()
            except EOFError:
                proc = self.procs[self.conns.index(conn)][0]
                proc.join(timeout=1.0)                 # its pipe closed: it has exited or is exiting
                code = proc.exitcode
                raise DetectionError(f"a detection worker process died (exit code {code}); detect in this process "
                                     "with --workers 1") from None
            if kind == "batch":
                self.done += len(payload)
                yield payload
            elif kind == "done":
                self.open.remove(conn)
            else:                                      # "error": the exception the job raised there
                raise payload

    def close(self, finished: bool = False) -> None:
        """Stop helpers (they take no more images). ``finished`` (every image's result is in): a helper yet to say it
        is done is given a second to say so, and a helper that said so exits on its own, not waited for here
        (multiprocessing reaps it later; waiting for its exit took 0.1-44 ms at the end of each run, load 8).
        Otherwise (an error), and for a helper that does not say so: reaped, terminated if it still runs; a
        helper still starting is terminated."""
        with self.next.get_lock():
            self.next.value = len(self.items)
        if self._starter is not None:
            self._starter.join()
        try:
            if finished:
                self._await_done(timeout=1.0)
        finally:
            for (proc, _), conn in zip(self.procs, self.conns, strict=True):
                if proc.pid is not None and (conn in self.open or not finished):
                    proc.join(timeout=0 if conn in self.open else 5.0)
                    if proc.exitcode is None:
                        proc.terminate()
                        proc.join()
                conn.close()

    def _await_done(self, timeout: float) -> None:
        """Up to ``timeout`` [s] for the helpers that have not said they are done (they have no image left); one
        whose pipe closes before it says so died: a DetectionError, as in :meth:`finished`."""
        deadline = time.monotonic() + timeout
        while self.open and (left := deadline - time.monotonic()) > 0:
            for found in self.finished(block=True, timeout=left):
                raise DetectionError(f"detection workers: {len(found)} results after all images were in "
                                     "(internal error)")


def _claims(counter, items: list, most: int | None = None) -> Iterator:  # noqa: ANN001 - a multiprocessing Value
    """The items of one batch: up to ``most`` (default :data:`BATCH_IMAGES`), each taken from ``counter`` (the index
    of the next item, incremented under its lock) only when the batch asks for it, i.e. after the previous one is
    detected; none once all are taken."""
    for _ in range(BATCH_IMAGES if most is None else most):
        with counter.get_lock():
            i = counter.value
            if i >= len(items):
                return
            counter.value = i + 1
        yield items[i]


def _helper_main(job: _DetectJob, items: list, counter, conn, clean: bool) -> None:  # noqa: ANN001
    """A helper process: batches of images taken from ``counter`` (:func:`_claims`) until none is left, each
    batch's results sent on ``conn`` as ``("batch", results)``, then ``("done", None)``; an exception of the job is
    sent as ``("error", exc)``. ``clean``: started clean (fork server, spawn), so OpenCV is made single-threaded
    here (a forked helper inherits that and must not reconfigure OpenCV's pool, see :func:`_process_context`)."""
    if clean:
        cv2.setNumThreads(1)
    try:
        while found := job(_claims(counter, items)):
            conn.send(("batch", found))
        conn.send(("done", None))
    except Exception as exc:  # noqa: BLE001 - handed to the parent, which raises it
        try:
            conn.send(("error", exc))
        except Exception:  # noqa: BLE001 - an exception that does not pickle: its text
            conn.send(("error", DetectionError(f"detection worker: {type(exc).__name__}: {exc}")))
    finally:
        conn.close()


def _process_context() -> multiprocessing.context.BaseContext:
    """``fork`` (workers start in tens of ms) when this process runs no other Python thread that could hold a
    lock in the child, else a fork server (a clean process). A forked worker inherits OpenCV single-threaded
    (set before the fork); it must not reconfigure OpenCV's thread pool: measured, ``cv2.setNumThreads`` in a
    forked child can wait forever on a condition variable of the parent's pool threads."""
    methods = multiprocessing.get_all_start_methods()
    if "fork" in methods and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    if ctx.get_start_method() == "forkserver":
        ctx.set_forkserver_preload(["fgcal.vision.detect"])
    return ctx


def _assemble(paths: list[str], keys: list[str], results: dict[int, tuple], settings: DetectorSettings
              ) -> Detections:
    order = range(len(paths))
    counts = [len(results[i][0]) for i in order]
    return Detections(
        paths, np.repeat(np.arange(len(paths)), counts),
        np.concatenate([results[i][0] for i in order]) if paths else np.zeros(0),
        _stack_corners([results[i][1] for i in order]),
        np.array([results[i][3] for i in order]),
        {i: results[i][2] for i in order if results[i][2] is not None},
        settings.key(), keys,
        np.concatenate([np.asarray(results[i][4], dtype=object) for i in order]) if paths else None,
        {i: results[i][5] for i in order if results[i][5]})


# ---- detection with a corner refinement -----------------------------------------------------------------
def detect_refined(image: np.ndarray, dictionary: str, method: str = "edge", camera: Camera | None = None,
                   *, initial: str = "subpix", detector: cv2.aruco.ArucoDetector | None = None,
                   **edge_options: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Detect markers and refine their corners with ``method`` (one of :data:`REFINE_METHODS`).

    OpenCV's methods set ``DetectorParameters.cornerRefinementMethod``; ``"edge"`` detects with
    ``initial`` (an OpenCV method) and then runs :func:`refine_corners_edge`.

    Returns:
        ids (k,), corners_px (k, 4, 2) [px], ok (k,), reasons (k strings). OpenCV's methods return
        ``ok = True`` for every detection.
    """
    img = as_grey_image(image)
    if method not in REFINE_METHODS:
        raise InputError(f"corner refinement must be one of {', '.join(REFINE_METHODS)}, got {method!r}")
    if img.dtype != np.uint8:
        img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    first = initial if method == "edge" else method
    if first not in REFINE_METHODS[1:]:
        raise InputError(f"initial must be an OpenCV method (subpix, contour, apriltag, none), got {first!r}")
    det = detector or make_detector(dictionary, first)
    ids, corners = detect_markers(img, det)
    if method != "edge":
        return ids, corners, np.ones(len(ids), bool), ["ok"] * len(ids)
    edge_options.setdefault("n_cells", n_cells_of(dictionary))
    refined, ok, reasons = refine_corners_edge(image, corners, camera, EdgeRefineOptions.from_keywords(**edge_options))
    return ids, refined, ok, reasons


def refine(image: np.ndarray, corners_px: np.ndarray, method: str | Refine = "edge", camera: Camera | None = None, *,
           ids: np.ndarray | None = None, dictionary: str | None = None,
           **edge_options: float) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Refine given marker corners with one of ``edge | subpix | contour | apriltag | none``.

    ``edge`` runs :func:`refine_corners_edge` on ``corners_px`` (``n_cells`` from ``dictionary`` if given).
    OpenCV's methods cannot be applied to given corners through its public API, so the image is detected
    again with that ``cornerRefinementMethod`` (needs ``ids`` and ``dictionary``) and the detections are
    matched to ``corners_px`` by id (nearest centre if an id repeats); markers OpenCV does not find again
    keep their input corners with ``ok = False``. ``none`` returns the input corners unchanged.

    Returns:
        corners_px (k, 4, 2) [px], ok (k,), reasons (k strings).
    """
    corners = as_corners(corners_px)
    k = len(corners)
    method = parse_member(method, Refine, "corner refinement", InputError)
    if method is Refine.NONE:
        as_grey_image(image)
        return corners.copy(), np.ones(k, bool), ["ok"] * k
    if method is Refine.EDGE:
        edge_options.setdefault("n_cells", n_cells_of(dictionary))
        return refine_corners_edge(image, corners, camera, EdgeRefineOptions.from_keywords(**edge_options))
    if ids is None or dictionary is None:
        raise InputError(f"refine(method={method!r}) re-detects with OpenCV: pass ids= and dictionary=")
    ids = np.asarray(ids, int).ravel()
    if len(ids) != k:
        raise InputError(f"refine: {len(ids)} ids for {k} markers")
    new_ids, new_corners, _, _ = detect_refined(image, dictionary, method.value)
    out = corners.copy()
    ok = np.zeros(k, bool)
    reasons = [f"not re-detected by OpenCV with refine={method}"] * k
    for j in range(k):
        cand = np.flatnonzero(new_ids == ids[j])
        if len(cand) == 0:
            continue
        dist = np.linalg.norm(new_corners[cand].mean(1) - corners[j].mean(0), axis=-1)
        best = cand[np.argmin(dist)]
        if dist.min() < 0.5 * np.linalg.norm(corners[j, 0] - corners[j, 2]):
            out[j], ok[j], reasons[j] = new_corners[best], True, "ok"
    return out, ok, reasons


# ---- the detection worker's steps, public (fgcal.DetectionJob, fgcal.detection_settings) ------------------------
#: what one worker of :func:`detect_images` runs on a batch of files (no cache, no header check), for a process pool
#: or a timing of one's own; ``settings`` as :func:`detection_settings` completes them
DetectionJob = _DetectJob


def detection_settings(settings: DetectorSettings, camera: Camera | None = None, board=None  # noqa: ANN001
                       ) -> tuple[DetectorSettings, bool]:
    """The settings :func:`detect_images` detects and keys its cache with: ``settings`` completed with the camera
    of an edge refinement, or for a point board (``board``) with its method, board and (conic circle centres) the
    camera; and whether ``board`` is a point board (its features are detected instead of ArUco markers). The
    dictionary, method and settings are checked (InputError) before any work."""
    return _detection_settings(settings, camera, board)
