"""Corner accuracy against known truth: bias (marker scale, centre shift) and noise, per refinement method.

Two sources of truth:

* rendered images (:func:`fgcal.sim.render.render_marker_map` with ``return_info=True``) give the exact
  corner pixels, view angles and marker sizes — :func:`measure_renders`;
* real ChArUco images: the chessboard (saddle) corners, which OpenCV locates without bias, fix the board
  pose (PnP with the given intrinsics) or a local homography around each marker; the projected ArUco
  corners of the board are then the reference for the detected ones — :func:`measure_charuco`.

Per matched marker the error ``detected - true`` (4, 2) [px] is split into
``scale`` (mean corner distance to the centre, detected / true - 1 [1]: negative = marker too small),
``centre_shift_px`` (mean of the 4 corners) and ``residual_px`` (what is left after removing the best 2D
similarity, 4 of 8 degrees of freedom; ``noise_px`` scales its RMS by sqrt(2) to a per-corner sigma).

Also the per-corner noise model :func:`corner_sigma_px` (fitted from docs/corner-accuracy.md's
measurements) and the default obliqueness limit :data:`DEFAULT_MAX_VIEW_ANGLE_RAD`.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from fgcal.errors import InputError
from fgcal.vision.boards import CharucoBoardSpec
from fgcal.vision.camera import Camera
from fgcal.vision.corners import REFINE_METHODS
from fgcal.vision.detect import detect_refined, make_detector

ANGLE_BINS_DEG = (0.0, 30.0, 50.0, 60.0, 70.0, 90.0)
SIZE_BINS_PX = (0.0, 30.0, 45.0, 60.0, 90.0, 150.0, np.inf)

#: Markers seen more obliquely than this (angle between marker normal and viewing ray) should be dropped
#: [rad]: beyond 70° every method's corners degrade (docs/corner-accuracy.md).
DEFAULT_MAX_VIEW_ANGLE_RAD = float(np.deg2rad(70.0))


@dataclass
class CornerErrors:
    """Corner errors of one refinement method, one row per true marker (detected or not).

    Attributes:
        method: refinement method name.
        image_index, marker_id: (n,) which image / marker.
        view_angle_rad: (n,) angle between the marker normal and the ray to the camera [rad].
        side_px: (n,) mean true side length [px].
        detected: (n,) the detector found the marker; ok: (n,) detected and the refinement accepted it.
        errors_px: (n, 4, 2) detected - true corners [px] (NaN where not detected).
        scale: (n,) detected / true marker size - 1 [1] (size = mean corner distance to the centre).
        centre_shift_px: (n, 2) detected - true centre [px].
        residual_px: (n, 4, 2) error after removing the best per-marker 2D similarity [px].
        reasons: (n,) refinement reason strings ("ok", "not detected", or why it was skipped).
        seconds: total detection + refinement time [s]; n_detections: markers the detector returned.
    """

    method: str
    image_index: np.ndarray
    marker_id: np.ndarray
    view_angle_rad: np.ndarray
    side_px: np.ndarray
    detected: np.ndarray
    ok: np.ndarray
    errors_px: np.ndarray
    scale: np.ndarray
    centre_shift_px: np.ndarray
    residual_px: np.ndarray
    reasons: list[str] = field(default_factory=list)
    seconds: float = 0.0
    n_detections: int = 0

    def select(self, mask: np.ndarray) -> CornerErrors:
        """The rows where ``mask`` is True (timing fields kept)."""
        m = np.asarray(mask, bool)
        return CornerErrors(self.method, self.image_index[m], self.marker_id[m], self.view_angle_rad[m],
                            self.side_px[m], self.detected[m], self.ok[m], self.errors_px[m], self.scale[m],
                            self.centre_shift_px[m], self.residual_px[m],
                            [r for r, k in zip(self.reasons, m, strict=True) if k], self.seconds, self.n_detections)


def marker_size_px(corners_px: np.ndarray) -> np.ndarray:
    """(..., 4, 2) corners -> (...) mean distance of the corners to their centre [px]."""
    c = np.asarray(corners_px, float)
    return np.linalg.norm(c - c.mean(axis=-2, keepdims=True), axis=-1).mean(axis=-1)


def marker_view_geometry(corners_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(side [px], view angle [rad]) of each detected marker (k, 4, 2), from its image quad alone.

    A square seen at angle θ is foreshortened along one axis: area ≈ side_max² · cos θ.
    """
    edges = np.roll(corners_px, -1, axis=1) - corners_px
    sides = np.linalg.norm(edges, axis=2)
    x, y = corners_px[..., 0], corners_px[..., 1]
    area = 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1))
    cos_t = np.clip(area / np.maximum(sides.max(axis=1) ** 2, 1e-9), 0.0, 1.0)
    return sides.mean(axis=1), np.arccos(cos_t)


def decompose_errors(detected_px: np.ndarray, true_px: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split (n, 4, 2) corner errors into scale [1], centre shift (n, 2) [px] and similarity residual [px].

    The similarity is the least-squares 2D rotation + scale + translation mapping the true corners onto
    the detected ones (closed form in complex numbers).
    """
    d = np.asarray(detected_px, float)
    t = np.asarray(true_px, float)
    if d.shape != t.shape or d.shape[-2:] != (4, 2):
        raise InputError(f"decompose_errors: need two (n, 4, 2) arrays, got {d.shape} and {t.shape}")
    scale = marker_size_px(d) / marker_size_px(t) - 1.0
    shift = d.mean(axis=-2) - t.mean(axis=-2)
    zd = d[..., 0] + 1j * d[..., 1]
    zt = t[..., 0] + 1j * t[..., 1]
    zd = zd - zd.mean(-1, keepdims=True)
    zt = zt - zt.mean(-1, keepdims=True)
    a = (np.conj(zt) * zd).sum(-1) / (np.abs(zt) ** 2).sum(-1)
    r = zd - a[..., None] * zt
    return scale, shift, np.stack([r.real, r.imag], axis=-1)


def _errors_from_rows(method: str, rows: list[tuple], seconds: float, n_det: int) -> CornerErrors:
    n = len(rows)
    img = np.array([r[0] for r in rows], int)
    mid = np.array([r[1] for r in rows], int)
    ang = np.array([r[2] for r in rows], float)
    true = np.array([r[3] for r in rows], float).reshape(n, 4, 2)
    det = np.array([r[4] for r in rows], float).reshape(n, 4, 2)
    found = np.array([r[5] for r in rows], bool)
    ok = np.array([r[6] for r in rows], bool)
    reasons = [r[7] for r in rows]
    side = np.linalg.norm(np.roll(true, -1, axis=1) - true, axis=-1).mean(axis=1) if n else np.zeros(0)
    scale, shift, res = decompose_errors(det, true) if n else (np.zeros(0), np.zeros((0, 2)), np.zeros((0, 4, 2)))
    return CornerErrors(method, img, mid, ang, side, found, ok, det - true, scale, shift, res, reasons, seconds,
                        n_det)


def _match(ids: np.ndarray, corners: np.ndarray, ok: np.ndarray, reasons: list[str], truth: dict[int, np.ndarray]
           ) -> dict[int, tuple[np.ndarray, bool, str]]:
    """Detections by id, the one nearest to the true centre when an id repeats."""
    out: dict[int, tuple[np.ndarray, bool, str]] = {}
    for i, c, o, r in zip(np.asarray(ids, int), corners, ok, reasons, strict=True):
        if int(i) not in truth:
            continue
        t = truth[int(i)]
        if int(i) in out and (np.linalg.norm(out[int(i)][0].mean(0) - t.mean(0)) < np.linalg.norm(c.mean(0)
                                                                                                  - t.mean(0))):
            continue
        out[int(i)] = (c, bool(o), r)
    return out


def measure_renders(samples: Sequence[tuple[np.ndarray, dict[int, np.ndarray], object]], dictionary: str,
                    methods: Iterable[str] = REFINE_METHODS, camera: Camera | None = None,
                    **edge_options: float) -> dict[str, CornerErrors]:
    """Detect every rendered image with each method and compare with the true corners.

    Args:
        samples: ``(image, visible, info)`` triples from ``render_marker_map(..., return_info=True)``;
            ``visible`` maps marker id -> (4, 2) true corners [px]; ``info.view_angle_rad`` the view angles.
        dictionary: the target's dictionary.
        methods: refinement methods (see :data:`fgcal.vision.corners.REFINE_METHODS`).
        camera: intrinsics with distortion, used by the ``edge`` method to straighten the edges.
        edge_options: passed to :func:`fgcal.vision.corners.refine_corners_edge`.

    Returns:
        method -> :class:`CornerErrors` with one row per visible marker.
    """
    out = {}
    for method in methods:
        if method not in REFINE_METHODS:
            raise InputError(f"unknown corner refinement {method!r}; expected one of {', '.join(REFINE_METHODS)}")
        detector = make_detector(dictionary, "subpix" if method == "edge" else method)
        rows: list[tuple] = []
        seconds, n_det = 0.0, 0
        for k, (image, visible, info) in enumerate(samples):
            t0 = time.perf_counter()
            ids, corners, ok, reasons = detect_refined(image, dictionary, method, camera, detector=detector,
                                                       **edge_options)
            seconds += time.perf_counter() - t0
            n_det += len(ids)
            found = _match(ids, corners, ok, reasons, visible)
            for i, truth in visible.items():
                angle = float(getattr(info, "view_angle_rad", {}).get(i, np.nan))
                if i in found:
                    c, o, r = found[i]
                    rows.append((k, i, angle, truth, c, True, o, r))
                else:
                    rows.append((k, i, angle, truth, np.full((4, 2), np.nan), False, False, "not detected"))
        out[method] = _errors_from_rows(method, rows, seconds, n_det)
    return out


def _bin_labels(edges: Sequence[float], unit: str) -> list[str]:
    labels = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        labels.append(f">{lo:g} {unit}" if not np.isfinite(hi) or hi >= 90 and unit == "deg" and lo >= 70
                      else f"{lo:g}-{hi:g} {unit}")
    return labels


def summarize(errors: CornerErrors, by: str | None = None, edges: Sequence[float] | None = None,
              only_ok: bool = True) -> list[dict]:
    """Rows of statistics, overall (``by=None``), per view angle (``"angle"``, degrees) or size (``"size"``, px).

    Each row: ``bin``, ``n_markers`` (true markers in the bin), ``detected_pct``, ``ok_pct`` (of the true
    markers), ``rms_px`` (per axis), ``scale_pct`` (mean), ``scale_std_pct``, ``centre_bias_px`` (norm of
    the mean centre shift), ``centre_rms_px`` (per axis), ``noise_px`` (per-axis sigma after removing the
    similarity, sqrt(2)-corrected). ``only_ok`` restricts the error statistics to accepted markers.
    """
    if by is None:
        keys = np.zeros(len(errors.marker_id), int)
        labels = ["all"]
    elif by in ("angle", "size"):
        edges = list(edges if edges is not None else (ANGLE_BINS_DEG if by == "angle" else SIZE_BINS_PX))
        value = np.degrees(errors.view_angle_rad) if by == "angle" else errors.side_px
        keys = np.digitize(value, edges[1:-1])
        labels = _bin_labels(edges, "deg" if by == "angle" else "px")
    else:
        raise InputError(f"summarize: by must be None, 'angle' or 'size', got {by!r}")
    rows = []
    for b, label in enumerate(labels):
        sel = keys == b
        n = int(sel.sum())
        use = sel & (errors.ok if only_ok else errors.detected)
        e = errors.errors_px[use]
        row = {"bin": label, "n_markers": n,
               "detected_pct": 100.0 * errors.detected[sel].mean() if n else np.nan,
               "ok_pct": 100.0 * errors.ok[sel].mean() if n else np.nan, "n_used": int(use.sum())}
        if use.any():
            shift = errors.centre_shift_px[use]
            row.update(rms_px=float(np.sqrt(np.mean(e ** 2))), scale_pct=100.0 * float(errors.scale[use].mean()),
                       scale_std_pct=100.0 * float(errors.scale[use].std()),
                       centre_bias_px=float(np.linalg.norm(shift.mean(axis=0))),
                       centre_rms_px=float(np.sqrt(np.mean(shift ** 2))),
                       noise_px=float(np.sqrt(2.0 * np.mean(errors.residual_px[use] ** 2))))
        else:
            row.update(rms_px=np.nan, scale_pct=np.nan, scale_std_pct=np.nan, centre_bias_px=np.nan,
                       centre_rms_px=np.nan, noise_px=np.nan)
        rows.append(row)
    return rows


def format_table(rows: list[dict], columns: Sequence[str] | None = None, first: str = "bin") -> str:
    """A markdown table of :func:`summarize` rows (numbers rounded for reading)."""
    columns = list(columns or [c for c in rows[0] if c != first]) if rows else []
    head = f"| {first} | " + " | ".join(columns) + " |"
    sep = "|" + "---|" * (len(columns) + 1)
    lines = [head, sep]
    for r in rows:
        cells = []
        for c in columns:
            v = r.get(c, "")
            if isinstance(v, float):
                cells.append("–" if not np.isfinite(v) else (f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}"))
            else:
                cells.append(str(v))
        lines.append(f"| {r[first]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------------------
# Real ChArUco images
# ---------------------------------------------------------------------------------------------------------


def _view_angles(T_cam_board: np.ndarray, centres_board: np.ndarray) -> np.ndarray:
    p = centres_board @ T_cam_board[:3, :3].T + T_cam_board[:3, 3]
    n = T_cam_board[:3, 2]
    cosang = np.abs(p @ n) / np.linalg.norm(p, axis=1)
    return np.arccos(np.clip(cosang, 0.0, 1.0))


def charuco_references(image: np.ndarray, spec: CharucoBoardSpec, camera: Camera, min_corners: int = 8,
                       local_radius_squares: float = 1.6
                       ) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray], dict[int, float], float]:
    """Reference marker corners of one ChArUco image from its saddle corners.

    Returns ``(pnp, local, view_angle_rad, rms_px)``: marker id -> (4, 2) projected corners [px] from the
    board pose (PnP with ``camera``) and from a homography fitted to the saddle corners within
    ``local_radius_squares`` of the marker centre (robust to unmodelled distortion; only markers with >= 4
    such corners), the view angle of every marker [rad], and the PnP reprojection RMS of the saddles [px].
    Empty when fewer than ``min_corners`` saddles are found.
    """
    from fgcal.vision.intrinsics import detect_charuco
    from fgcal.vision.pnp import solve_pnp

    board = spec.to_cv()
    view = detect_charuco(image, board)
    if len(view.corner_ids) < min_corners:
        return {}, {}, {}, np.nan
    res = solve_pnp(view.points_board, view.corners_px, camera)
    if not res.ok:
        return {}, {}, {}, np.nan
    ids, corners_board = spec.marker_corners_board()
    T = res.T_cam_target
    p_cam = corners_board.reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
    proj = camera.project(p_cam).reshape(-1, 4, 2)
    centres = corners_board.mean(axis=1)
    angles = _view_angles(T, centres)
    pnp = {int(i): proj[k] for k, i in enumerate(ids)}
    ang = {int(i): float(angles[k]) for k, i in enumerate(ids)}
    local: dict[int, np.ndarray] = {}
    sq = spec.square_length
    for k, i in enumerate(ids):
        near = np.linalg.norm(view.points_board[:, :2] - centres[k, :2], axis=1) < local_radius_squares * sq
        xy = view.points_board[near, :2]
        if near.sum() >= 4 and len(np.unique(np.round(xy[:, 0] / sq))) >= 2 and len(
                np.unique(np.round(xy[:, 1] / sq))) >= 2:
            Hm, _ = cv2.findHomography(view.points_board[near, :2], view.corners_px[near], 0)
            if Hm is not None:
                q = np.c_[corners_board[k, :, :2], np.ones(4)] @ Hm.T
                c_local = q[:, :2] / q[:, 2:]
                # a homography from few, nearly collinear saddles can blow up: keep it near the PnP projection
                if np.all(np.isfinite(c_local)) and np.abs(c_local - proj[k]).max() < 0.2 * marker_size_px(proj[k]):
                    local[int(i)] = c_local
    return pnp, local, ang, float(res.rms_px)


def measure_charuco(images: Sequence[np.ndarray], spec: CharucoBoardSpec, camera: Camera,
                    methods: Iterable[str] = REFINE_METHODS, reference: str = "pnp",
                    **edge_options: float) -> dict[str, CornerErrors]:
    """Marker corner errors on real ChArUco images against the saddle-corner reference (see module doc).

    Args:
        images: grey images of the board.
        spec: the board; camera: its intrinsics (used for PnP and by the ``edge`` method).
        reference: ``"pnp"`` (board pose) or ``"local"`` (homography of the nearby saddle corners).
    """
    if reference not in ("pnp", "local"):
        raise InputError(f"reference must be 'pnp' or 'local', got {reference!r}")
    refs = [charuco_references(img, spec, camera) for img in images]
    out = {}
    for method in methods:
        detector = make_detector(spec.dictionary, "subpix" if method == "edge" else method)
        rows: list[tuple] = []
        seconds, n_det = 0.0, 0
        for k, img in enumerate(images):
            pnp, local, ang, _ = refs[k]
            truth = pnp if reference == "pnp" else local
            if not truth:
                continue
            t0 = time.perf_counter()
            ids, corners, ok, reasons = detect_refined(img, spec.dictionary, method, camera, detector=detector,
                                                       **edge_options)
            seconds += time.perf_counter() - t0
            n_det += len(ids)
            found = _match(ids, corners, ok, reasons, truth)
            for i, c_true in truth.items():
                if i in found:
                    c, o, r = found[i]
                    rows.append((k, i, ang[i], c_true, c, True, o, r))
                else:
                    rows.append((k, i, ang[i], c_true, np.full((4, 2), np.nan), False, False, "not detected"))
        out[method] = _errors_from_rows(method, rows, seconds, n_det)
    return out


# ---------------------------------------------------------------------------------------------------------
# Per-corner noise model
# ---------------------------------------------------------------------------------------------------------

#: sigma = a * (side / 60 px) ** -p / cos(angle) ** q [px] per method: (a [px], p, q), fitted by
#: :func:`fit_noise_model` to the per-corner RMS (bias included) of studies/corner_quality.py's default
#: renders (100 images, seed 0), accepted markers facing < 70°, sides 20-90 px (docs/corner-accuracy.md).
#: Outside that size range the formula is an extrapolation.
NOISE_MODEL: dict[str, tuple[float, float, float]] = {
    "edge": (0.013, 1.03, 1.09),
    "subpix": (0.134, 0.84, 0.95),
    "contour": (0.565, 0.02, 0.20),
    "apriltag": (0.446, 0.07, 0.08),
    "none": (0.581, 0.0, 0.24),
}
_MODEL_SIDE_RANGE_PX = (15.0, 150.0)


def corner_sigma_px(view_angle_rad: float | np.ndarray, marker_side_px: float | np.ndarray,
                    method: str = "edge") -> np.ndarray:
    """Per-corner, per-axis sigma [px] of ``method`` for markers seen at ``view_angle_rad`` [rad] with side
    ``marker_side_px`` [px]: ``a * (side / 60) ** -p / cos(angle) ** q`` (coefficients :data:`NOISE_MODEL`).

    Non-decreasing in the angle and non-increasing in the size (the side is clamped to the measured range,
    15-150 px, so the model does not extrapolate); infinite at and beyond 90°. The model
    includes the bias left by the method (it is fitted to the total error), so it is an honest weight,
    not a Cramér-Rao bound. Markers beyond :data:`DEFAULT_MAX_VIEW_ANGLE_RAD` should be dropped rather than
    down-weighted.
    """
    if method not in NOISE_MODEL:
        raise InputError(f"corner_sigma_px: unknown method {method!r}; expected one of {', '.join(NOISE_MODEL)}")
    a, p, q = NOISE_MODEL[method]
    ang = np.abs(np.asarray(view_angle_rad, float))
    side = np.asarray(marker_side_px, float)
    if np.any(side <= 0):
        raise InputError("corner_sigma_px: marker_side_px must be > 0 [px]")
    side = np.clip(side, *_MODEL_SIDE_RANGE_PX)
    c = np.cos(np.minimum(ang, np.pi / 2))
    return np.where(c > 1e-9, a * (side / 60.0) ** (-p) / np.maximum(c, 1e-9) ** q, np.inf)


def fit_noise_model(errors: CornerErrors, max_view_angle_rad: float = DEFAULT_MAX_VIEW_ANGLE_RAD,
                    min_markers: int = 8) -> tuple[float, float, float]:
    """Fit ``(a, p, q)`` of :func:`corner_sigma_px` to per-bin RMS errors (angle x size bins, ok markers).

    Log-linear least squares of ``log rms = log a - p log(side/60) - q log cos(angle)`` over bins with
    at least ``min_markers`` markers, weighted by the square root of the count; p and q clipped at >= 0 so
    the model stays monotonic.
    """
    use = errors.ok & (errors.view_angle_rad < max_view_angle_rad) & np.isfinite(errors.view_angle_rad)
    ak = np.digitize(np.degrees(errors.view_angle_rad), np.array([15, 30, 40, 50, 60, 70]))
    sk = np.digitize(errors.side_px, np.array([30, 45, 60, 90, 150]))
    X, y, w = [], [], []
    for a_bin in np.unique(ak[use]):
        for s_bin in np.unique(sk[use]):
            sel = use & (ak == a_bin) & (sk == s_bin)
            if sel.sum() < min_markers:
                continue
            rms = np.sqrt(np.mean(errors.errors_px[sel] ** 2))
            X.append([1.0, -np.log(np.median(errors.side_px[sel]) / 60.0),
                      -np.log(np.cos(np.median(errors.view_angle_rad[sel])))])
            y.append(np.log(rms))
            w.append(np.sqrt(sel.sum()))
    if len(y) < 3:
        raise InputError(f"fit_noise_model: only {len(y)} bins with >= {min_markers} markers; need 3")
    X, y, w = np.array(X), np.array(y), np.array(w)
    coef = np.linalg.lstsq(X * w[:, None], y * w, rcond=None)[0]
    p, q = max(coef[1], 0.0), max(coef[2], 0.0)
    a = float(np.exp(np.average(y - X[:, 1] * p - X[:, 2] * q, weights=w)))
    return a, float(p), float(q)
