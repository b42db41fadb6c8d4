"""From a dataset folder to a :class:`~fgcal.records.problem.VisionProblem`: the dataset's target and camera
(intrinsics calibrated from calibration/ images when not given), the detections (cached), the problem.

Everything before a solve; :mod:`fgcal.solvers.pipeline` runs the solves on what this builds.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fgcal.errors import DatasetError, FgcalError, InputError, SolveError
from fgcal.io.corners_file import read_corners_csv
from fgcal.io.dataset import Dataset, calibration_rows
from fgcal.records.problem import VisionProblem
from fgcal.validate import AUTO, Auto, parse_auto
from fgcal.vision.camera import CAMERA_MODELS, RADTAN, Camera
from fgcal.vision.observations import ImageCorners
from fgcal.vision.target_map import as_marker_map
from fgcal.vision.targets import MarkerMap

log = logging.getLogger(__name__)

#: the problem builder's reason for an image without a feature of the target (dropped when the detector has
#: listed the image already)
NO_TARGET_FEATURE = "no marker of the target detected"


def dataset_marker_map(ds: Dataset) -> MarkerMap:
    """The dataset's target as a marker map (boards converted, :func:`fgcal.vision.target_map.as_marker_map`)."""
    if ds.target is None:
        raise DatasetError(f"{ds.root}: the dataset has no target")
    return as_marker_map(ds.target, f"{ds.root}: target")


@dataclass(frozen=True)
class CameraStage:
    """The camera of a dataset: given in dataset.yaml, or calibrated from its calibration/ images.

    Attributes:
        camera: the intrinsics; source: ``"dataset.yaml"`` or the calibration board's kind.
        rms_px: calibration RMS [px] (NaN when given); n_images_used: calibration images used;
        sigma: (4 + n,) 1-sigma of the intrinsics [fx, fy, cx, cy [px], *coefficients] (``Camera.intrinsics``
            order) of the calibration (None when given).
        per_image: one row per calibration image (:meth:`fgcal.vision.intrinsics.IntrinsicsResult.per_image_table`:
            image, status used / rejected / skipped, rms_px, corners, corners_rejected, reason).
        rms_all_px: RMS of the first calibration on every detected image and corner [px] (before rejection).
        model_selection: the lens-model cross-validation table (:meth:`~fgcal.solvers.camera.lens_model_selection.
            LensSelection.to_dict`; None when it did not run); model_warning: why the kept lens model misfits
            the images ("" when it fits).
        features: a ChArUco calibration board with ``features: both`` / ``auto``: which features the intrinsics
            used and the joint fit's scale and noise groups, ``auto``'s CV table under ``cv``
            (:func:`fgcal.solvers.camera.intrinsics_features.calibrate_board_features`); None otherwise.
    """

    camera: Camera
    source: str
    rms_px: float = float("nan")
    n_images_used: int = 0
    sigma: np.ndarray | None = None
    per_image: tuple[dict, ...] = ()
    rms_all_px: float = float("nan")
    model_selection: dict | None = None
    model_warning: str = ""
    features: dict | None = None

    def metrics(self) -> dict:
        """Plain numbers for ``CalibrationResult.metrics`` (calibration.yaml): the lens model, RMS, image counts,
        the per-image table ``intrinsics_per_image`` (issue 19), the lens-model CV table and, for a ChArUco board
        of ``features: both`` / ``auto``, ``intrinsics_features`` (the features used, the joint fit, auto's CV)."""
        out: dict[str, Any] = {"intrinsics": self.source, "camera_model": self.camera.model}
        if self.sigma is not None:
            rows = [dict(r) for r in self.per_image]
            out.update(intrinsics_rms_px=float(self.rms_px), intrinsics_images_used=int(self.n_images_used),
                       intrinsics_images_rejected=sum(r["status"] == "rejected" for r in rows),
                       intrinsics_images_skipped=sum(r["status"] == "skipped" for r in rows),
                       intrinsics_corners_rejected=sum(int(r.get("corners_rejected", 0)) for r in rows),
                       intrinsics_rms_before_rejection_px=float(self.rms_all_px), intrinsics_per_image=rows)
        if self.model_selection is not None:
            out["camera_model_selection"] = self.model_selection
        if self.model_warning:
            out["camera_model_warning"] = self.model_warning
        if self.features is not None:
            out["intrinsics_features"] = self.features
        return out


#: values of the ``camera_model`` input option: a lens model, ``auto`` (chosen by CV), None (the dataset's /
#: pinhole-radtan)
CAMERA_MODEL_CHOICES = (*CAMERA_MODELS, "auto")


def camera_stage(ds: Dataset, camera_model: str | None = None, cache: bool = True) -> CameraStage:
    """The dataset's camera, or intrinsics calibrated from its calibration/ ChArUco, chessboard or circle-grid images
    (paper stage 1) with the lens model ``camera_model`` (:data:`CAMERA_MODEL_CHOICES`; None: pinhole-radtan;
    ``"auto"``: :func:`fgcal.solvers.camera.lens_model_selection.select_lens_model`). A camera given in dataset.yaml
    keeps its own model: another ``camera_model`` is an InputError.

    Calibrated intrinsics are checked against the other lens models by the same cross-validation (when the
    images allow it, :func:`fgcal.solvers.camera.lens_model_selection.can_select`; the table is in the metrics): when
    the default pinhole-radtan misfits the images
    (:meth:`~fgcal.solvers.camera.lens_model_selection.LensSelection.misfit`,
    e.g. a fisheye lens) the stage refuses with a SolveError naming the better model; a model the user chose
    is kept, with the misfit in ``model_warning``.

    ``cache``: calibrated intrinsics are kept in ``<dataset>/.fgcal-cache/intrinsics-<key>.json`` and taken from there
    while the calibration images, the board, its detection method and ``camera_model`` stay the same
    (:func:`_camera_cache_path`): ``fgcal detect`` then ``fgcal solve`` calibrate once (the lens-model CV alone is
    ~15 calibrations). A refusal (SolveError) is not cached.
    """
    camera_model = parse_auto(camera_model)
    if camera_model not in (None, AUTO) and camera_model not in CAMERA_MODEL_CHOICES:
        raise InputError(f"camera model must be one of {CAMERA_MODEL_CHOICES}, got {camera_model!r}")
    if ds.camera is not None:
        if camera_model not in (None, ds.camera.model):
            raise InputError(f"{ds.root / 'dataset.yaml'}: the camera is given ({ds.camera.model}); --camera-model "
                             f"{camera_model} applies when fgcal calibrates the intrinsics from calibration/ images "
                             "(set camera.model in dataset.yaml to change a given camera's model)")
        return CameraStage(ds.camera, "dataset.yaml")
    if not cache:
        return _calibrate_camera(ds, camera_model)
    path = _camera_cache_path(ds, camera_model)
    cached = _read_camera_cache(path)
    if cached is not None:
        log.info("intrinsics taken from the cache %s", path)
        return cached
    stage = _calibrate_camera(ds, camera_model)
    _write_camera_cache(path, stage)
    return stage


#: what a cached camera stage holds; bump when CameraStage or the intrinsics calibration changes its numbers
CAMERA_CACHE_FORMAT = 2


def _camera_cache_path(ds: Dataset, camera_model: str | Auto | None) -> Path:
    """``<dataset>/.fgcal-cache/intrinsics-<key>.json``: the key is a SHA-256 over the cache format, the fgcal version,
    the calibration board, its detection method, the lens model asked for, the images' gamma (the edge refinement of
    a ChArUco board's marker corners linearises with it) and every calibration image's path, size and mtime
    (:func:`fgcal.vision.detect.file_key`) — any change of these calibrates again."""
    import hashlib
    from importlib.metadata import PackageNotFoundError, version

    from fgcal.vision.detect import file_key

    try:
        fgcal_version = version("fgcal")
    except PackageNotFoundError:      # a checkout on sys.path, not installed
        fgcal_version = "unknown"
    h = hashlib.sha256(repr((CAMERA_CACHE_FORMAT, fgcal_version, ds.calibration_board,
                             ds.detection.get("calibration_method", "auto"), camera_model, ds.image_gamma)).encode())
    for p in ds.calibration_images:
        h.update(f"\n{p}:{file_key(p)}".encode())
    return ds.root / ".fgcal-cache" / f"intrinsics-{h.hexdigest()[:24]}.json"


def _plain(x: Any) -> Any:
    """JSON-ready copy of a camera stage's tables (numpy scalars and arrays to numbers and lists)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    return x


def _read_camera_cache(path: Path) -> CameraStage | None:
    """The cached stage, or None (no cache, or one that does not read: calibrated again)."""
    import json

    try:
        d = json.loads(path.read_text(encoding="utf-8"))
        c = d["camera"]
        cam = Camera(int(c["width"]), int(c["height"]), float(c["fx"]), float(c["fy"]), float(c["cx"]),
                     float(c["cy"]), np.asarray(c["dist"], float), str(c["model"]))
        return CameraStage(cam, str(d["source"]), float(d["rms_px"]), int(d["n_images_used"]),
                           np.asarray(d["sigma"], float), tuple(d["per_image"]), float(d["rms_all_px"]),
                           d["model_selection"], str(d["model_warning"]), d.get("features"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError, KeyError, TypeError, FgcalError) as exc:
        log.info("intrinsics cache %s not used (%s)", path, exc)
        return None


def _write_camera_cache(path: Path, stage: CameraStage) -> None:
    """Write the stage's JSON atomically; a dataset folder that is not writable keeps no cache."""
    import json

    from fgcal.io.atomic import atomic_write_text

    c = stage.camera
    d = {"format": CAMERA_CACHE_FORMAT, "camera": {"width": c.width, "height": c.height, "fx": c.fx, "fy": c.fy,
                                                   "cx": c.cx, "cy": c.cy, "dist": c.dist, "model": c.model},
         "source": stage.source, "rms_px": stage.rms_px, "n_images_used": stage.n_images_used, "sigma": stage.sigma,
         "per_image": stage.per_image, "rms_all_px": stage.rms_all_px, "model_selection": stage.model_selection,
         "model_warning": stage.model_warning, "features": stage.features}
    try:
        path.parent.mkdir(exist_ok=True)
        atomic_write_text(path, json.dumps(_plain(d)))
    except (OSError, FgcalError) as exc:
        log.info("intrinsics not cached (%s)", exc)


def _calibrate_camera(ds: Dataset, camera_model: str | Auto | None) -> CameraStage:
    """Intrinsics from the calibration/ images (:func:`camera_stage` without its cache)."""
    from fgcal.solvers.camera.intrinsics_features import calibrate_board_features
    from fgcal.solvers.camera.lens_model_selection import can_select, select_lens_model
    from fgcal.vision.intrinsics import calibrate_observed, observe_board

    b = ds.calibration_board
    obs = observe_board([str(p) for p in ds.calibration_images], b,
                        method=ds.detection.get("calibration_method", "auto"), image_gamma=ds.image_gamma,
                        find_markers=True)
    # one path: outlier images / corners rejected under the model calibrated -> the lens-model CV on what that
    # calibration kept -> another model (auto's choice) calibrated with its own rejection
    model, sel, warning = RADTAN if camera_model is None or camera_model is AUTO else camera_model, None, ""
    res = calibrate_observed(obs, model)
    if camera_model is AUTO or can_select(res.n_images_used):
        sel = select_lens_model(obs.kept(res))
        log.info("camera model cross-validation: %s", sel.reason)
    if camera_model is AUTO:
        if sel.chosen != model:
            model = sel.chosen
            res = calibrate_observed(obs, model)
    elif sel is not None and (why := sel.misfit(model)):
        if camera_model is None:
            raise SolveError(f"{ds.root / 'calibration'}: intrinsics: {why}; calibrate with --camera-model "
                             f"{sel.best} (or auto), or force --camera-model {model}")
        warning = why
        log.warning("intrinsics: %s (kept: --camera-model %s)", why, model)
    res = calibrate_board_features([str(p) for p in ds.calibration_images], b, obs, res, ds.image_gamma)
    log.info("%s intrinsics from %d %s images: RMS %.3f px (%d outlier images, %d outlier corners rejected)",
             model, res.n_images_used, b.kind, res.rms_px, len(res.rejected), sum(res.corners_rejected.values()))
    return CameraStage(res.camera, b.kind, float(res.rms_px), int(res.n_images_used),
                       np.asarray(res.std_intrinsics, float), tuple(res.per_image_table()), float(res.rms_all_px),
                       None if sel is None else sel.to_dict(), warning, res.features or None)


def _is_corner_level(ds: Dataset) -> bool:
    """The dataset's corners come from its corners.csv (no images folder), not from detection."""
    return (ds.root / "corners.csv").is_file() and not (ds.root / "images").is_dir()


def _corners_csv(ds: Dataset) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Corner-level datasets: corners.csv -> image -> (ids, corners) (:func:`fgcal.io.corners_file.read_corners_csv`
    with the target's points per feature)."""
    return read_corners_csv(ds.root / "corners.csv", dataset_marker_map(ds).points_per_feature)


@dataclass(frozen=True)
class DetectionStage:
    """What detection found in a dataset's sample images.

    Attributes:
        detections: image name -> (feature ids (k,), corners (k, P, 2) [px]).
        stats: plain numbers for ``CalibrationResult.metrics`` (``detection_s``, ``detection_ms_per_image``,
            ``images_skipped_by_detector``, ``board_detection_methods`` (point boards: method -> images whose
            board it found), ...; ``detection: corners.csv`` for corner-level datasets).
        skipped: (image name, reason) of images the detector skipped (unreadable, no features).
        fallback: image name -> (k,) True where the edge fit failed and subpix corners were kept (None
            without images).
    """

    detections: dict[str, tuple[np.ndarray, np.ndarray]]
    stats: dict
    skipped: list[tuple[str, str]] = field(default_factory=list)
    fallback: dict[str, np.ndarray] | None = None


def detection_stage(ds: Dataset, workers: int = 1, progress: Callable[[int, int], None] | None = None,
                   refine: str = "auto", cache: bool = True, camera: Camera | None = None
                   ) -> DetectionStage:
    """Image name -> (feature ids (k,), corners (k, P, 2)) for every sample image, with detection stats.

    ``camera`` (default: the dataset's) undistorts the edge points of ``refine="edge"`` and removes the
    perspective bias of circle centres. Point boards (chessboard, ChArUco ``features: corners``, circle grids) are
    detected by their detection cascade (P = 1; dataset.yaml ``detection: {method, circle_centres}``); their
    ``refine`` must be auto (saddle boards: or subpix; :func:`fgcal.vision.detect.resolve_refine`).
    Markers whose edge fit failed keep their subpix corners: their count and reasons are in the stats
    (``markers_refine_fallback``, ``refine_fallback_reasons``) and ``fallback`` maps image name -> (k,) bool.
    """
    camera = camera if camera is not None else ds.camera
    if _is_corner_level(ds):
        return DetectionStage(_corners_csv(ds), {"detection": "corners.csv"})
    from fgcal.vision.boards import has_both_features, is_point_board

    if has_both_features(ds.target):
        return _both_detection_stage(ds, workers, progress, refine, cache, camera)
    from fgcal.vision.detect import DetectorSettings, detect_images, resolve_refine

    refine = resolve_refine(ds.target, refine)     # "auto": the measured default of the target type
    mm = dataset_marker_map(ds)
    board = ds.target if is_point_board(ds.target) else None
    settings = DetectorSettings(mm.dictionary, refine=refine, image_gamma=ds.image_gamma,
                                board_method=ds.detection.get("method", "auto"),
                                circle_centres=ds.detection.get("circle_centres", "conic"))
    cache_path = None
    if cache:
        cache_dir = ds.root / ".fgcal-cache"
        try:
            cache_dir.mkdir(exist_ok=True)
            cache_path = cache_dir / (f"detections-{ds.target.kind}-{ds.target.features}.npz" if board is not None
                                      else f"detections-{refine}.npz")
        except OSError:
            cache_path = None            # read-only dataset: detect without a cache
    paths = ds.image_paths
    t0 = time.perf_counter()
    det = detect_images(paths, mm.dictionary, workers=workers, progress=progress, cache_path=cache_path,
                        settings=settings, camera=camera, board=board)
    out, fallback = {}, {}
    for k, name in enumerate(ds.samples.image):
        ids, corners = det.for_image(k)
        out[str(name)] = (np.asarray(ids, int), np.asarray(corners, float))
        fallback[str(name)] = det.fallback[det.image_index == k]
    secs = det.seconds[np.isfinite(det.seconds)]
    stats = {"detection_s": time.perf_counter() - t0, "detection_ms_per_image": float(1e3 * secs.mean())
             if len(secs) else float("nan"), "images_skipped_by_detector": len(det.skipped),
             "features_detected": len(det.marker_id), "detected_features": DETECTED_FEATURES.get(
                 getattr(board, "features", ""), "markers"), "markers_refine_fallback": int(det.fallback.sum()),
             "refine_fallback_reasons": det.fallback_counts()}
    if board is not None:
        stats["board_detection_methods"] = det.board_method_counts()
    skipped = [(Path(det.image_paths[i]).name, r) for i, r in det.skipped.items()]
    return DetectionStage(out, stats, skipped, fallback)


#: what a detection stage's ``features_detected`` counts, by the target's ``features``
DETECTED_FEATURES = {"corners": "saddle corners", "centres": "circle centres",
                     "both": "saddle corners and marker corners", "auto": "saddle corners and marker corners"}


def _both_detection_stage(ds: Dataset, workers: int, progress: Callable[[int, int], None] | None, refine: str,
                          cache: bool, camera: Camera | None) -> DetectionStage:
    """A ``features: both`` ChArUco board: its saddle corners (the board cascade) and its ArUco marker corners
    (``refine``, default edge), each detected as for ``features: corners`` / ``markers`` (with their own caches),
    merged per image into single-point features (ids :func:`fgcal.vision.boards.marker_corner_ids` for the marker
    corners, 4 consecutive per marker). ``fallback`` is per feature: True for the 4 corners of a marker whose edge
    fit failed; an image is skipped only when neither kind was found."""
    from dataclasses import replace

    from fgcal.vision.boards import marker_corner_ids

    saddle = detection_stage(replace(ds, target=replace(ds.target, features="corners")), workers, progress,
                             "auto", cache, camera)
    markers = detection_stage(replace(ds, target=replace(ds.target, features="markers")), workers, progress,
                              refine, cache, camera)
    out, fallback = {}, {}
    for name in ds.samples.image:
        name = str(name)
        s_ids, s_c = saddle.detections.get(name, (np.zeros(0, int), np.zeros((0, 1, 2))))
        m_ids, m_c = markers.detections.get(name, (np.zeros(0, int), np.zeros((0, 4, 2))))
        m_fb = (markers.fallback or {}).get(name, np.zeros(len(m_ids), bool))
        ids = np.concatenate([np.asarray(s_ids, int), marker_corner_ids(m_ids).ravel()])
        corners = np.concatenate([np.asarray(s_c, float).reshape(-1, 1, 2), np.asarray(m_c, float).reshape(-1, 1, 2)])
        out[name] = (ids, corners)
        fallback[name] = np.concatenate([np.zeros(len(s_ids), bool), np.repeat(np.asarray(m_fb, bool), 4)])
    found = {n for n, (i, _) in out.items() if len(i)}
    skipped = [(n, r) for n, r in saddle.skipped + markers.skipped if n not in found]
    skipped = list(dict.fromkeys(skipped))
    ms = markers.stats
    stats = {"detection_s": saddle.stats["detection_s"] + ms["detection_s"],
             "detection_ms_per_image": saddle.stats["detection_ms_per_image"] + ms["detection_ms_per_image"],
             "images_skipped_by_detector": len({n for n, _ in skipped}),
             "features_detected": sum(len(i) for i, _ in out.values()),
             "saddle_corners_detected": saddle.stats["features_detected"],
             "markers_detected": ms["features_detected"], "detected_features": DETECTED_FEATURES["both"],
             "markers_refine_fallback": ms["markers_refine_fallback"],
             "refine_fallback_reasons": ms["refine_fallback_reasons"],
             "board_detection_methods": saddle.stats.get("board_detection_methods", {})}
    return DetectionStage(out, stats, skipped, fallback)


def skip_counts(used_images: Any, skipped: Any, n_images: int | None = None) -> dict[str, int]:
    """What ``skipped`` (image, reason) pairs count: images left out vs used images that lost some features.

    ``n_images_skipped``: images not in the solve (``n_images - len(used_images)`` when the number of sample
    images is given, else the listed images that are not used); ``n_images_with_features_dropped``: used images
    listed (markers not in the target, beyond the view-angle limit, ...; their features are counted in
    ``metrics.features_dropped``).
    """
    used = {str(n) for n in used_images}
    listed = {str(a) for a, _ in skipped}
    n_skipped = len(listed - used) if n_images is None else int(n_images) - len(used)
    return {"n_images_skipped": n_skipped, "n_images_with_features_dropped": len(listed & used)}


def _marker_sigmas(name: str, quads: np.ndarray, fb: np.ndarray, noise_model: str, max_view_angle_rad: float | None,
                   skipped: list, dropped: dict[str, int], features_per_marker: int) -> tuple[np.ndarray, np.ndarray]:
    """Per marker of one image (``quads``: (m, 4, 2) corners [px]; ``fb``: (m,) the edge fit failed): whether it
    is within the view-angle limit (the others are dropped, named in ``skipped`` and counted in ``dropped`` as
    ``features_per_marker`` features each) and the corner sigma [px] of the ``noise_model`` refinement from its
    size and obliqueness (the subpix fallback's where ``fb``)."""
    from fgcal.vision.corner_quality import DEFAULT_MAX_VIEW_ANGLE_RAD, corner_sigma_px, marker_view_geometry

    side, angle = marker_view_geometry(quads)
    limit = DEFAULT_MAX_VIEW_ANGLE_RAD if max_view_angle_rad is None else max_view_angle_rad
    ok = angle <= limit
    if not ok.all():
        skipped.append((name, f"{int((~ok).sum())} marker(s) beyond {np.degrees(limit):.0f}° dropped"))
        why = f"seen more obliquely than {np.degrees(limit):.0f}°"
        dropped[why] = dropped.get(why, 0) + features_per_marker * int((~ok).sum())
    sig = corner_sigma_px(angle, side, noise_model)
    if fb.any():
        sig[fb] = corner_sigma_px(angle[fb], side[fb], "subpix")
    return ok, sig


def _both_kinds(where: str, name: str, ids: np.ndarray, corners: np.ndarray, fb: np.ndarray, sigma: np.ndarray,
                kind: np.ndarray, noise_model: str | None, max_view_angle_rad: float | None,
                skipped: list, dropped: dict[str, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A ``features: both`` image: saddle corners keep ``noise.pixel_sigma`` and kind ``saddle``; marker corners
    (4 consecutive features per marker) get kind ``edge`` / ``subpix`` (``fb``: the edge fit failed) — or the
    refinement ``noise_model`` names — and, with a ``noise_model``, the sigma of that refinement from the marker's
    size and obliqueness (markers beyond the view-angle limit dropped, as for ``features: markers``); ``where``: the
    corners' source for messages (corners.csv or the images folder)."""
    from fgcal.vision.boards import MARKER_CORNER_ID_BASE, is_marker_corner_id

    is_m = is_marker_corner_id(ids)
    if not is_m.any():
        return ids, corners, sigma, kind
    m_pos = np.flatnonzero(is_m)
    if len(m_pos) % 4 or np.any(np.diff(ids[m_pos].reshape(-1, 4), axis=1) != 1):
        raise InputError(f"{where}: image {name}: features: both needs the 4 corners of each marker, ids "
                         f"{MARKER_CORNER_ID_BASE} + 4 x marker id + corner 0..3 in a row; got marker-corner ids "
                         f"{ids[m_pos].tolist()[:12]}")
    quads = corners[m_pos].reshape(-1, 4, 2)
    m_fb = np.asarray(fb, bool)[m_pos].reshape(-1, 4).any(axis=1)
    keep = np.ones(len(ids), bool)
    m_kind = np.where(m_fb, "subpix", noise_model or "edge")
    if noise_model is not None:
        ok, sig = _marker_sigmas(name, quads, m_fb, noise_model, max_view_angle_rad, skipped, dropped, 4)
        sigma = sigma.copy()
        sigma[m_pos, 0] = np.repeat(sig, 4)
        keep[m_pos] = np.repeat(ok, 4)
    kind = kind.copy()
    kind[m_pos] = np.repeat(m_kind, 4)
    return ids[keep], corners[keep], sigma[keep], kind[keep]


def problem_from_dataset(ds: Dataset, camera: Camera, detections: dict[str, tuple[np.ndarray, np.ndarray]],
                         split_seed: int | None = None, validation_fraction: float = 0.3,
                         noise_model: str | None = None, max_view_angle_rad: float | None = None,
                         fallback: dict[str, np.ndarray] | None = None) -> VisionProblem:
    """A :class:`VisionProblem` from a joint-reading dataset and its detections.

    ``noise_model`` (a refinement method) weights every marker corner by the measured noise model of that
    method (:func:`fgcal.vision.corner_quality.corner_sigma_px`, from the marker's size and obliqueness in the
    image) instead of one ``noise.pixel_sigma``; markers seen more obliquely than ``max_view_angle_rad``
    (default 70°, beyond which no refinement is reliable) are then dropped, each image's count in ``skipped``.
    ``fallback`` (image name -> (k,) bool, from :func:`detection_stage`): markers that kept their subpix
    corners because the edge fit failed are weighted with the subpix model. Saddle corners (P = 1) get
    ``noise.pixel_sigma``.
    """
    s = ds.samples
    if s.joints is None:
        raise SolveError(f"{ds.root}: samples.csv has no joint columns; kinematic calibration needs q1..qn "
                         "(tool-pose datasets are hand-eye only: use fgcal.solve_hand_eye or fgcal.solve)")
    if ds.robot is None:
        raise DatasetError(f"{ds.root / 'dataset.yaml'}: no robot given")
    mm = dataset_marker_map(ds)
    pose_ids, cfg_of_image = np.unique(s.pose_id, return_inverse=True)
    first = np.array([np.nonzero(cfg_of_image == c)[0][0] for c in range(len(pose_ids))])
    joints = s.joints[first]
    is_cal = calibration_rows(s.split, s.pose_id, split_seed, validation_fraction=validation_fraction,
                              where=str(ds.root / "samples.csv"))[first]
    pix = ds.noise.pixel_sigma_px
    names, cfgs, obs, skipped = [], [], [], []
    known = set(mm.ids)
    n_pts = mm.points_per_feature
    dropped: dict[str, int] = {}
    from fgcal.vision.boards import BoardFeatures, chooses_features, has_both_features

    both = has_both_features(ds.target)
    source = str(ds.root / ("corners.csv" if _is_corner_level(ds) else "images"))
    for k, name in enumerate(s.image):
        name = str(name)
        if name in ds.missing_images:
            skipped.append((name, "image file missing"))
            continue
        ids, corners = detections.get(name, (np.zeros(0, int), np.zeros((0, n_pts, 2))))
        fb = np.zeros(len(ids), bool) if fallback is None or name not in fallback else np.asarray(fallback[name])
        keep = np.array([i in known for i in ids], bool)
        if len(ids) and not keep.all():
            skipped.append((name, f"marker id(s) {sorted(set(ids[~keep].tolist()))} are not in the target (ignored)"))
            dropped["id not in the target"] = dropped.get("id not in the target", 0) + int((~keep).sum())
        ids, corners, fb = ids[keep], corners[keep], fb[keep]
        sigma = np.full((len(ids), n_pts), pix)
        kind = np.full(len(ids), "saddle" if n_pts == 1 else "declared", dtype=object)
        if both and len(ids):
            ids, corners, sigma, kind = _both_kinds(source, name, ids, corners, fb, sigma, kind, noise_model,
                                                    max_view_angle_rad, skipped, dropped)
        if noise_model is not None and len(ids) and n_pts == 4:
            ok, sig = _marker_sigmas(name, corners, fb, noise_model, max_view_angle_rad, skipped, dropped, 1)
            ids, corners, fb, sig = ids[ok], corners[ok], fb[ok], sig[ok]
            sigma = np.repeat(sig[:, None], 4, axis=1)
            kind = np.where(fb, "subpix", noise_model).astype(object)
        if len(ids) == 0:
            skipped.append((name, NO_TARGET_FEATURE))
            continue
        names.append(name)
        cfgs.append(int(cfg_of_image[k]))
        obs.append(ImageCorners(ids, corners, sigma, kind))
    if not obs:
        raise SolveError(f"{ds.root}: no image shows a marker of the target ({len(skipped)} skipped)")
    truth: dict[str, Any] = {}
    if ds.truth is not None:
        t = ds.truth
        if t.robot is not None:
            truth["robot"] = t.robot
        truth.update(t.transforms)
        if t.markers:
            truth["markers"] = t.markers
        if t.joints is not None:
            truth["joints"] = t.joints[first]
        if t.camera is not None:
            truth["camera"] = t.camera
    return VisionProblem(ds.setup, ds.robot, camera, mm, names, np.array(cfgs, int), joints, is_cal, obs,
                         joint_sigma_rad=ds.noise.joint_sigma_rad, pixel_sigma_px=pix,
                         initial=dict(ds.initial), truth=truth, skipped=skipped, dropped=dropped,
                         features=BoardFeatures.AUTO if chooses_features(ds.target) else "")


def prepare(ds: Dataset, *, workers: int = 1, progress: Callable[[str, int, int], None] | None = None,
            refine: str = "auto", split_seed: int | None = None, camera_model: str | None = None
            ) -> tuple[VisionProblem, dict]:
    """Intrinsics + detection (cached) + problem of a dataset: everything before a solve.

    ``camera_model``: the lens model of calibrated intrinsics (:func:`camera_stage`).
    Returns the problem and a dict of stage metrics (intrinsics RMS, detection time, ...).
    """
    def stage(name):
        return None if progress is None else (lambda done, total: progress(name, done, total))

    from fgcal.vision.detect import resolve_refine

    refine = resolve_refine(ds.target, refine)
    cam = camera_stage(ds, camera_model)
    det = detection_stage(ds, workers, stage("detect"), refine, camera=cam.camera)
    from_images = det.stats.get("detection") != "corners.csv"
    problem = problem_from_dataset(ds, cam.camera, det.detections, split_seed,
                                   noise_model=refine if from_images else None, fallback=det.fallback)
    # an image the detector skipped is listed once, with the detector's reason
    by_detector = {name for name, _ in det.skipped}
    problem.skipped = det.skipped + [(n, r) for n, r in problem.skipped
                                     if not (n in by_detector and r == NO_TARGET_FEATURE)]
    problem.camera_sigma = cam.sigma
    problem.camera_rms_px = None if cam.sigma is None else float(cam.rms_px)
    problem.camera_warning = cam.model_warning
    log.info("%s: %d images of %d configurations (%d calibration), %d skipped", ds.root, len(problem.observations),
             problem.n_configs, int(problem.is_calibration.sum()), len(problem.skipped))
    return problem, {**cam.metrics(), **det.stats, "refine": refine, "features_dropped": dict(problem.dropped)}
