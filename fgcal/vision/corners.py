"""Marker corner refinement by straight-line fits to the four outer edges of the black square.

Why: OpenCV 5.1's ``CORNER_REFINE_SUBPIX`` corners are biased towards the marker centre (markers come out
~1 % too small, more when seen obliquely; docs/corner-accuracy.md). The corner of a blurred square is
rounded, so a corner detector is pulled inwards; the *edges* of the square are not. This module locates
sub-pixel points on each edge, fits a line to each edge and intersects adjacent lines.

Algorithm of :func:`refine_corners_edge`, vectorised over all markers of an image:

1. Start from the given (OpenCV) corners; undistort them into pinhole pixels of the same K with the camera's
   own lens model (:meth:`fgcal.vision.camera.Camera.pinhole_from_pixels`) when a camera is given, so that edges
   are straight.
2. On each edge place ``profiles_per_edge`` profile centres (``early_pass_profiles`` in the passes before the last,
   whose lines only centre the next pass's profiles), away from the corners, in the undistorted
   image; map them (and the edge tangent) back into the image with the camera model. Each profile runs
   perpendicular to the local edge, from inside the black border to the white quiet zone, over a
   half-length of ``profile_fraction`` of a cell (clipped to ``[min_half_px, max_half_px]``), and is
   sampled with bilinear interpolation (one ``cv2.remap`` of a float32 crop per image for all its profiles).
3. Per profile: black level = mean of the innermost samples, white level = mean of the outermost; the
   edge position is where the profile crosses 50 % between them, computed from the *area* under the
   normalised profile (``x0 = s_b - integral_{s_a}^{s_b} q(s) ds``). For a symmetrically blurred step
   this equals the 50 % crossing, uses all samples (less noise than interpolating between two), has no
   pixel-phase bias (trapezoid sums of a blurred step are exact to ~1e-5 px) and adapts to local
   illumination because the levels are per profile. It assumes grey values linear in light: a gamma
   encoding or clipped whites move it towards the dark side (markers too small, docs/corner-accuracy.md);
   ``EdgeRefineOptions.response`` linearises the samples first with a declared exponent (``"gamma"``) or
   an exponent estimated per image from the symmetry of the profiles (``"auto"``, experimental).
4. The edge points are undistorted; one total-least-squares line per edge, with iterative outlier
   rejection (``outlier_k`` robust sigmas, MAD-based, at least ``min_outlier_px``).
5. Adjacent lines are intersected; the intersections are re-distorted. Steps 2-5 run ``iterations``
   times, the later runs centre the profiles on the fitted lines.

:func:`refine_corners_edge_many` runs these steps once over the markers of several images (the detection workers'
batches): each image gets the result it gets alone, bit for bit, at a fraction of the per-call cost.

Rejected markers (``ok = False``) keep their input corners; the reason is returned. Reasons: too small,
touching the image border, low contrast, an edge with too few inliers (occluded / not straight), a poor
line fit, nearly parallel adjacent edges, or corners that moved implausibly far. Callers that want only
reliable corners drop ``~ok`` markers; callers that want every marker keep the (OpenCV) input corners.

Pixel convention: OpenCV's, integer coordinates at pixel centres.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from functools import lru_cache
from typing import Any

import cv2
import numpy as np

from fgcal.errors import InputError
from fgcal.validate import Spelling, parse_member
from fgcal.vision.camera import Camera

logger = logging.getLogger(__name__)


class Refine(Spelling):
    """A marker-corner refinement (:func:`fgcal.vision.detect.refine`): fgcal's edge fit, OpenCV's, or none."""

    EDGE = "edge"
    SUBPIX = "subpix"
    CONTOUR = "contour"
    APRILTAG = "apriltag"
    NONE = "none"


#: the spellings of :class:`Refine`
REFINE_METHODS = tuple(m.value for m in Refine)
_IMAGE_DTYPES = (np.uint8, np.uint16, np.float32, np.float64)
_EDGE_NAMES = ("top (TL-TR)", "right (TR-BR)", "bottom (BR-BL)", "left (BL-TL)")


class EdgeResponse(Spelling):
    """How grey values relate to light (:class:`EdgeRefineOptions` ``response``): linear, a declared gamma, or an
    exponent estimated per image (``auto``)."""

    LINEAR = "linear"
    GAMMA = "gamma"
    AUTO = "auto"


_RESPONSES = tuple(r.value for r in EdgeResponse)
_MAX_RESPONSE_PROFILES = 2048        # profiles per image used to estimate the response (evenly subsampled)
_RECENTRE_STEPS = 4                  # re-centrings of a profile on its crossing before its asymmetry is measured


def as_grey_image(image: np.ndarray) -> np.ndarray:
    """Validate an image: (H, W) or (H, W, 3|4) BGR(A) of uint8/uint16/float32/float64 -> (H, W) array.

    Raises:
        InputError: on any other shape or dtype.
    """
    img = np.asarray(image)
    if img.dtype not in _IMAGE_DTYPES:
        raise InputError(f"image dtype must be uint8, uint16, float32 or float64, got {img.dtype}")
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if img.ndim != 2 or min(img.shape) < 2:
        raise InputError(f"image must be a grey (H, W) or BGR (H, W, 3) array with H, W >= 2, "
                         f"got shape {np.shape(image)}")
    return img


def as_corners(corners_px: np.ndarray) -> np.ndarray:
    """(k, 4, 2) float marker corners [px], or an :class:`InputError`."""
    c = np.asarray(corners_px, dtype=float)
    if c.size == 0:
        return np.zeros((0, 4, 2))
    if c.ndim < 2 or c.shape[-2:] != (4, 2) or c.size % 8:
        raise InputError(f"corners_px must have shape (k, 4, 2) [px], got {np.shape(corners_px)}")
    c = c.reshape(-1, 4, 2)
    if not np.all(np.isfinite(c)):
        raise InputError("corners_px must be finite [px]")
    return c


def undistort_px(points_px: np.ndarray, camera: Camera | None, guess_px: np.ndarray | None = None) -> np.ndarray:
    """(..., 2) distorted pixels -> undistorted pinhole pixels [px] (same K) with the camera's own lens model;
    identity without camera. ``guess_px``: undistorted start values (a close guess: a few Newton steps)."""
    p = np.asarray(points_px, float)
    if camera is None or camera.is_pinhole or p.size == 0:
        return p.copy()
    return camera.pinhole_from_pixels(p, guess_px)


def distort_px(points_px: np.ndarray, camera: Camera | None) -> np.ndarray:
    """(..., 2) undistorted pinhole pixels -> distorted image pixels [px]; identity without camera."""
    p = np.asarray(points_px, float)
    if camera is None or camera.is_pinhole or p.size == 0:
        return p.copy()
    return camera.pixels_from_pinhole(p)


def _distort_xy(u: np.ndarray, v: np.ndarray, camera: Camera | None) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted pinhole pixels (u, v) -> distorted pixels [px] (the camera's lens model)."""
    if camera is None or camera.is_pinhole:
        return u, v
    return camera.pixels_from_pinhole_xy(u, v)


def _undistort_xy(u: np.ndarray, v: np.ndarray, camera: Camera | None) -> tuple[np.ndarray, np.ndarray]:
    if camera is None or camera.is_pinhole:
        return u, v
    out = undistort_px(np.stack([u, v], axis=-1), camera)
    return out[..., 0], out[..., 1]


def _undistort_near(qx: np.ndarray, qy: np.ndarray, p: _Profiles, camera: Camera | None,
                    tol_px: float = 1e-7, max_steps: int = 6, used: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted pixels of image points (qx, qy) near the profile centres: the centres' inverse Jacobian applied
    to the offset, then Newton corrections with that same Jacobian until they move less than ``tol_px`` (one for
    a typical lens at sub-pixel offsets, a few for a strong fisheye at 6 px; tests/test_corner_refine.py). Each
    point stops on its own (its result never depends on the others'); points outside ``used`` get the first step
    only (their profiles are not used in the line fits)."""
    if p.jac is None:
        return qx, qy
    a, b, c, d = p.jac
    det = a * d - b * c
    ex, ey = qx - p.cx, qy - p.cy
    ux = p.ucx + (d * ex - b * ey) / det
    uy = p.ucy + (a * ey - c * ex) / det
    rx, ry = camera.pixels_from_pinhole_xy(ux, uy)                   # the first step moves every point
    ex, ey = rx - qx, ry - qy
    sx, sy = (d * ex - b * ey) / det, (a * ey - c * ex) / det
    ux, uy = ux - sx, uy - sy
    active = (np.abs(sx) >= tol_px) | (np.abs(sy) >= tol_px)
    if used is not None:
        active &= used
    idx = np.flatnonzero(active)
    if not idx.size:
        return ux, uy
    # the further steps on the points still moving only (per point: its result never depends on the others')
    fx, fy = ux.reshape(-1), uy.reshape(-1)
    a, b, c, d, det = (v.reshape(-1)[idx] for v in (a, b, c, d, det))
    qx, qy = qx.reshape(-1)[idx], qy.reshape(-1)[idx]
    for _ in range(max_steps - 1):
        px, py = fx[idx], fy[idx]
        rx, ry = camera.pixels_from_pinhole_xy(px, py)
        ex, ey = rx - qx, ry - qy
        sx, sy = (d * ex - b * ey) / det, (a * ey - c * ex) / det
        fx[idx], fy[idx] = px - sx, py - sy
        keep = (np.abs(sx) >= tol_px) | (np.abs(sy) >= tol_px)
        if not keep.any():
            break
        idx, a, b, c, d, det, qx, qy = (v[keep] for v in (idx, a, b, c, d, det, qx, qy))
    return ux, uy


def _bilinear_taps(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The four neighbours (4, ...) of float coordinates (clamped to the image) as float64 and the weights
    (fx, fy): :func:`_interpolate` combines them, after a response linearisation if wanted."""
    h, w = img.shape
    x = np.clip(x, 0.0, w - 1.000001)
    y = np.clip(y, 0.0, h - 1.000001)
    x0 = x.astype(np.intp)
    y0 = y.astype(np.intp)
    flat = img.reshape(-1)
    i00 = y0 * w + x0
    taps = np.stack([flat[i00], flat[i00 + 1], flat[i00 + w], flat[i00 + w + 1]]).astype(float)
    return taps, x - x0, y - y0


def _interpolate(taps: np.ndarray, fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of :func:`_bilinear_taps`' neighbours."""
    top = taps[0] + fx * (taps[1] - taps[0])
    bot = taps[2] + fx * (taps[3] - taps[2])
    return top + fy * (bot - top)


def _fit_lines(x: np.ndarray, y: np.ndarray, valid: np.ndarray, outlier_k: float, min_outlier_px: float,
               rounds: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Robust total-least-squares lines through the points (x, y) of shape (..., N).

    Returns the unit normal (nx, ny) and offset c of each line (n·p = c), the inlier mask (..., N) and the
    inlier RMS distance [px].
    """
    shape, n = x.shape[:-1], x.shape[-1]
    # centre on a reference point of each line so that the moment sums are well conditioned
    ox, oy = x[..., n // 2], y[..., n // 2]
    x = x - ox[..., None]
    y = y - oy[..., None]
    feats = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y])     # (6, ..., N): contiguous copies
    n_valid = valid.sum(-1)
    mid = (np.maximum(n_valid - 1, 0) // 2).reshape(-1)
    rows = np.arange(mid.size)
    w = valid.astype(float)
    inl = valid
    for r in range(rounds + 1):
        mom = np.einsum("...n,j...n->...j", w, feats)
        sw = np.maximum(mom[..., 0], 1e-12)
        mx, my = mom[..., 1] / sw, mom[..., 2] / sw
        sxx = mom[..., 3] / sw - mx * mx
        sxy = mom[..., 4] / sw - mx * my
        syy = mom[..., 5] / sw - my * my
        theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)        # direction of largest spread = the line
        nx, ny = -np.sin(theta), np.cos(theta)
        c = nx * mx + ny * my
        res = x * nx[..., None] + y * ny[..., None] - c[..., None]
        if r == rounds:
            break
        absr = np.abs(res)
        srt = np.sort(np.where(valid, absr, np.inf), axis=-1).reshape(-1, n)
        sigma = 1.4826 * srt[rows, mid].reshape(shape)     # robust sigma from the (lower) median |residual|
        inl = valid & (absr <= np.maximum(outlier_k * sigma, min_outlier_px)[..., None])
        w = inl.astype(float)
    rms = np.sqrt((w * res * res).sum(-1) / np.maximum(w.sum(-1), 1.0))
    return nx, ny, c + nx * ox + ny * oy, inl, rms


_NEXT = np.array([1, 2, 3, 0])
_OPP = np.array([2, 3, 0, 1])
_PREV = np.array([3, 0, 1, 2])


@dataclass(frozen=True)
class EdgeRefineOptions:
    """Settings of :func:`refine_corners_edge` (defaults measured in docs/corner-accuracy.md).

    Attributes:
        n_cells: cells across a marker, black border included (bits + 2: 6 for DICT_4X4, 8 for DICT_6X6).
        profiles_per_edge: profiles (edge points) per edge.
        early_pass_profiles: profiles per edge in the passes before the last, whose lines only centre the next
            pass's profiles (the corners are the last pass's lines): 12 give the accuracy of 24 against the
            renderer's truth at half those passes' cost (docs/speed.md section 13); None: ``profiles_per_edge``.
            Not with ``response="auto"``, whose exponent is estimated from the first pass's profiles.
        samples_per_profile: samples per profile (odd).
        profile_fraction: profile half-length as a fraction of the local cell width (the marker's extent
            perpendicular to the edge / n_cells) in the first pass; must stay inside the black border (1 cell)
            and the white quiet zone around the marker. refine_fraction: the same in later passes.
        min_half_px, max_half_px: limits of the profile half-length [px].
        corner_margin_px: profiles keep this far (plus two half-lengths) from the corners [px].
        iterations: line-fit passes; passes after the first centre the profiles on the fitted lines.
        min_cell_px: markers whose extent perpendicular to any edge is below ``n_cells * min_cell_px`` [px]
            are skipped as too small.
        border_margin_px: markers whose profiles come closer than this to the image border are skipped [px].
        min_contrast: white minus black level a profile needs [grey levels of the input image]; profiles
            below 40 % of the marker's median contrast are dropped as well.
        level_tolerance: profiles whose black or white level differs from the median of their edge by more
            than this fraction of the edge's contrast, or that fall by more than this fraction on the way
            from black to white, are dropped (occluders, stains, hot spots).
        min_inlier_fraction: fraction of an edge's profiles that must fit its line, else the marker is
            skipped (occluded or not straight).
        outlier_k, min_outlier_px: edge points farther than ``max(outlier_k * robust sigma, min_outlier_px)``
            [px] from the line are outliers.
        max_line_rms_px: inlier RMS an edge line may have [px].
        max_shift_cells: refined corners may move at most this many cells (at least 1 px) from the input.
        response: how grey values relate to light before the 50 % crossing is taken. ``"linear"`` (default):
            as they are; ``"gamma"``: linearised as ``(v / max) ** response_gamma`` (2.2 for sRGB-like
            encoding; a known response removes the gamma bias, docs/corner-accuracy.md); ``"auto"``
            (experimental, opt-in): the exponent is estimated per image, within ``response_bounds``, as the
            one that makes the profiles most point-symmetric, from at least ``min_response_profiles`` clean,
            unclipped profiles (else linear, with a warning). Measured: it removes ~90 % of a true gamma's
            bias on renders with many large markers, but lighting gradients, hot spots and small cells also
            make profiles asymmetric, and there it is worse than ``"linear"`` (fgcal's renders, real ChArUco).
    """

    n_cells: int = 6
    profiles_per_edge: int = 24
    early_pass_profiles: int | None = 12
    samples_per_profile: int = 15
    profile_fraction: float = 0.45
    refine_fraction: float = 0.3
    min_half_px: float = 1.0
    max_half_px: float = 6.0
    corner_margin_px: float = 1.5
    iterations: int = 3
    min_cell_px: float = 3.5
    border_margin_px: float = 1.0
    min_contrast: float = 8.0
    level_tolerance: float = 0.12
    min_inlier_fraction: float = 0.6
    outlier_k: float = 3.0
    min_outlier_px: float = 0.1
    max_line_rms_px: float = 0.5
    max_shift_cells: float = 0.35
    response: EdgeResponse = EdgeResponse.LINEAR      # a spelling is parsed on construction
    response_gamma: float = 1.0
    response_bounds: tuple[float, float] = (0.3, 3.0)
    min_response_profiles: int = 48

    def __post_init__(self) -> None:
        early = self.profiles_per_edge if self.early_pass_profiles is None else self.early_pass_profiles
        if (int(self.n_cells) < 3 or min(int(self.profiles_per_edge), int(early)) < 4
                or int(self.samples_per_profile) < 7 or int(self.iterations) < 1):
            raise InputError("refine_corners_edge: need n_cells >= 3, profiles_per_edge and early_pass_profiles >= 4, "
                             "samples_per_profile >= 7, iterations >= 1")
        object.__setattr__(self, "response", parse_member(self.response, EdgeResponse, "refine_corners_edge: response",
                                                          InputError))
        if not (np.isfinite(self.response_gamma) and self.response_gamma > 0):
            raise InputError(f"refine_corners_edge: response_gamma must be a positive exponent, "
                             f"got {self.response_gamma}")
        lo, hi = self.response_bounds
        if not 0 < lo < 1 < hi:
            raise InputError(f"refine_corners_edge: response_bounds must satisfy 0 < low < 1 < high, "
                             f"got {self.response_bounds}")
        if not 0 < self.profile_fraction < 1:
            raise InputError(f"profile_fraction must be in (0, 1) cells, got {self.profile_fraction}")

    def profiles_in_pass(self, last: bool) -> int:
        """Profiles per edge of a pass (``last``: the last pass, whose lines give the corners)."""
        if not last and self.early_pass_profiles is not None and self.response is not EdgeResponse.AUTO:
            return int(self.early_pass_profiles)
        return int(self.profiles_per_edge)

    @classmethod
    def from_keywords(cls, **settings: Any) -> EdgeRefineOptions:
        """From keyword settings (``detect_refined(..., **edge_options)``, ``refine(...)``); a name that is not
        a field is an :class:`InputError` naming it."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(settings) - known)
        if unknown:
            raise InputError(f"refine_corners_edge: unknown setting(s) {unknown}; known: {sorted(known)}")
        return cls(**settings)


class _Rejections:
    """Which markers are still refined (``ok``) and why the others were skipped (the first reason wins)."""

    def __init__(self, k: int) -> None:
        self.ok = np.ones(k, bool)
        self.reasons = ["ok"] * k

    def __call__(self, mask: np.ndarray, text: str | dict[int, str]) -> None:
        if not mask.any():
            return
        for i in np.flatnonzero(mask & self.ok):
            self.reasons[i] = text if isinstance(text, str) else text[int(i)]
        self.ok[mask] = False

    def subset(self, idx: np.ndarray) -> _RejectionsOf:
        """The rejections of the markers ``idx`` (their index i in the subset is marker ``idx[i]``)."""
        return _RejectionsOf(self, idx)


class _RejectionsOf:
    """:class:`_Rejections` of a subset of the markers (the ones still refined in a pass), indexed within it."""

    def __init__(self, parent: _Rejections, idx: np.ndarray) -> None:
        self.parent, self.idx = parent, idx

    @property
    def ok(self) -> np.ndarray:
        return self.parent.ok[self.idx]

    def __call__(self, mask: np.ndarray, text: str | dict[int, str]) -> None:
        if not mask.any():
            return
        full = np.zeros(len(self.parent.ok), bool)
        full[self.idx[mask]] = True
        self.parent(full, text if isinstance(text, str) else {int(self.idx[i]): t for i, t in text.items()})


@dataclass
class _Profiles:
    """Sampling profiles across the four edges of k markers: P profiles of ns samples per edge [px]; sample j of a
    profile lies at ``(cx, cy) + s[j] * (nx, ny)``."""

    cx: np.ndarray      # (k, 4, P) profile centres in the image
    cy: np.ndarray
    nx: np.ndarray      # (k, 4, P) outward unit normals in the image
    ny: np.ndarray
    s: np.ndarray       # (k, 4, 1, ns) offsets along the normal (- inside, + outside)
    half: np.ndarray    # (k, 4) profile half-lengths
    ucx: np.ndarray     # (k, 4, P) profile centres in the undistorted image
    ucy: np.ndarray
    jac: tuple | None   # d(image)/d(undistorted) at the centres, (a, b, c, d) each (k, 4, P); None: no distortion
    _ends: tuple | None = field(default=None, init=False, repr=False)

    @property
    def ends(self) -> tuple[np.ndarray, np.ndarray]:
        """(k, 4, P) offsets of the profiles' outer ends from their centres, half * (nx, ny) [px] (computed once)."""
        if self._ends is None:
            half = self.half[..., None]
            self._ends = half * self.nx, half * self.ny
        return self._ends

    @property
    def px(self) -> np.ndarray:
        """(k, 4, P, ns) sample positions in the image (x) [px]."""
        return self.cx[..., None] + self.s * self.nx[..., None]

    @property
    def py(self) -> np.ndarray:
        return self.cy[..., None] + self.s * self.ny[..., None]


def _edge_geometry(ux: np.ndarray, uy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per edge i (corner i -> corner i+1) of the undistorted corners (ux, uy) (k, 4): its length, unit direction
    (dx, dy) and the marker's extent perpendicular to it [px]."""
    vx, vy = ux[:, _NEXT] - ux, uy[:, _NEXT] - uy
    length = np.maximum(np.hypot(vx, vy), 1e-9)                      # (k, 4)
    dx, dy = vx / length, vy / length
    extent = np.minimum(np.abs((ux[:, _OPP] - ux) * dy - (uy[:, _OPP] - uy) * dx),
                        np.abs((ux[:, _PREV] - ux) * dy - (uy[:, _PREV] - uy) * dx))
    return length, dx, dy, extent


def _reject_small(ux: np.ndarray, uy: np.ndarray, opts: EdgeRefineOptions, reject: _Rejections) -> None:
    """Markers whose extent perpendicular to an edge is below ``n_cells * min_cell_px`` are too small."""
    min_extent = opts.n_cells * opts.min_cell_px
    short = _edge_geometry(ux, uy)[3].min(axis=1)
    small = short < min_extent
    if small.any():
        reject(small, {i: f"too small: {short[i]:.1f} px across < {min_extent:.1f} px ({opts.min_cell_px:g} "
                          f"px per cell x {opts.n_cells} cells)" for i in np.flatnonzero(small)})


def _edge_profiles(ux: np.ndarray, uy: np.ndarray, centroid: tuple[np.ndarray, np.ndarray], first: bool,
                   opts: EdgeRefineOptions, camera: Camera | None, last: bool = True) -> _Profiles:
    """Profiles across each edge of the undistorted corners (ux, uy) (k, 4), placed in the image (``first``: the
    first pass's half-length; ``last``: the last pass's number of profiles)."""
    n_prof = opts.profiles_in_pass(last)
    ns = int(opts.samples_per_profile) | 1
    t_unit, s_unit = _unit_grids(n_prof, ns)
    ax, ay = ux, uy                                                  # edge i: corner i -> corner i+1
    # local cell width seen by edge i's profiles: the marker's extent perpendicular to edge i / n_cells
    length, dx, dy, extent = _edge_geometry(ux, uy)
    cell = extent / opts.n_cells
    half = np.clip((opts.profile_fraction if first else opts.refine_fraction) * cell, opts.min_half_px,
                   opts.max_half_px)
    margin = np.minimum(2.0 * half + opts.corner_margin_px, 0.3 * length)   # keep away from the corners
    t = margin[..., None] + t_unit * (length - 2 * margin)[..., None]  # (k, 4, P) [px along the edge]
    dx3, dy3 = dx[..., None], dy[..., None]
    cxu = ax[..., None] + t * dx3
    cyu = ay[..., None] + t * dy3
    if camera is None or camera.is_pinhole:
        cx, cy, jac = cxu, cyu, None
        tx, ty = np.broadcast_to(dx3, cx.shape), np.broadcast_to(dy3, cx.shape)   # local edge tangent
    else:
        cx, cy, jac = camera.pixels_from_pinhole_xy(cxu, cyu, jacobian=True)    # profile centres in the image
        a, b, c, d = jac
        tx, ty = a * dx3 + b * dy3, c * dx3 + d * dy3                 # the edge direction in the image
    tn = np.maximum(np.hypot(tx, ty), 1e-12)
    nx, ny = ty / tn, -tx / tn                                        # normal, made outward below
    flip = np.where((cx - centroid[0][:, None, None]) * nx + (cy - centroid[1][:, None, None]) * ny < 0,
                    -1.0, 1.0)
    nx, ny = nx * flip, ny * flip
    s = half[..., None, None] * s_unit                                 # (k, 4, 1, ns), - inside, + outside
    return _Profiles(cx, cy, nx, ny, s, half, cxu, cyu, jac)


@lru_cache(maxsize=8)
def _unit_grids(n_prof: int, ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Profile positions along an edge (fractions) and sample offsets along a profile (-1..1), read-only."""
    t_unit, s_unit = (np.arange(n_prof) + 0.5) / n_prof, np.linspace(-1.0, 1.0, ns)
    t_unit.flags.writeable = s_unit.flags.writeable = False
    return t_unit, s_unit


def _area_crossing(vals: np.ndarray, s: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edge position of profiles ``vals`` (ns, ...) (sample-major) sampled at uniform offsets ``s`` (ns, ...)
    (broadcastable): the 50 % crossing from the area under the profile normalised between its end levels (module
    docstring, step 3) [px along the normal]; also the black level and the contrast."""
    ns = len(vals)
    black = vals[:m].sum(0, dtype=float) / m
    contrast = vals[-m:].sum(0, dtype=float) / m - black
    inner = vals[m - 1:ns - m + 1]
    raw = inner.sum(0, dtype=float) - 0.5 * (inner[0] + inner[-1])   # trapezoid sum of the samples
    area = (s[1] - s[0]) * (raw - (ns - 2 * m + 1) * black) / np.where(contrast > 0, contrast, 1.0)
    return s[ns - m] - area, black, contrast


def _linearised(taps: np.ndarray, scale: float, gamma: float) -> np.ndarray:
    """Response linearisation ``(v / scale) ** gamma`` of grey values (negative ones clipped to 0)."""
    return np.maximum(taps / scale, 0.0) ** gamma


def _asymmetry(img: np.ndarray, cx: np.ndarray, cy: np.ndarray, nx: np.ndarray, ny: np.ndarray, s: np.ndarray,
               m: int, scale: float, gamma: float) -> float:
    """How far profiles linearised with ``gamma`` are from point symmetry about their edge: each profile is
    re-sampled centred on its own crossing (a window off the edge pulls the crossing towards its centre, so
    a few times); then sum over the offsets d of (mean over profiles of q(d) + q(-d) - 1) ** 2, q the profile
    normalised between its end levels (zero for a linear response and a symmetric blur)."""
    def sample(shift: np.ndarray) -> np.ndarray:
        u = s + shift[:, None]
        taps, fx, fy = _bilinear_taps(img, cx[:, None] + u * nx[:, None], cy[:, None] + u * ny[:, None])
        return _interpolate(_linearised(taps, scale, gamma), fx, fy)
    x0 = np.zeros(len(cx))
    for _ in range(_RECENTRE_STEPS):
        x0 = np.clip(x0 + _area_crossing(sample(x0).T, s.T, m)[0], s[:, m - 1], s[:, -m])
    vals = sample(x0)
    black, contrast = vals[:, :m].mean(-1), vals[:, -m:].mean(-1) - vals[:, :m].mean(-1)
    q = (vals - black[:, None]) / np.where(contrast > 0, contrast, 1.0)[:, None]
    ns = vals.shape[-1]
    r = (q[:, :ns // 2] + q[:, ::-1][:, :ns // 2] - 1.0).mean(axis=0)
    return float(np.sum(r ** 2))


def estimate_response_gamma(img: np.ndarray, cx: np.ndarray, cy: np.ndarray, nx: np.ndarray, ny: np.ndarray,
                            s: np.ndarray, m: int, bounds: tuple[float, float] = (0.3, 3.0)) -> float:
    """The exponent ``gamma`` of the linearisation ``(v / max) ** gamma`` that makes edge profiles most
    point-symmetric (:func:`_asymmetry`).

    Args:
        img: grey image; cx, cy, nx, ny: (n,) profile centres and unit normals [px]; s: (n, ns) sample offsets
            along the normals [px], symmetric about 0; m: level samples at each end.
        bounds: search interval of gamma.

    Returns:
        gamma: the minimiser in ``bounds`` (a 9-point grid in log gamma, then golden-section search between
        the neighbours of the best grid point).
    """
    scale = max(float(img.max()), 1e-12)
    def cost(lg: float) -> float:
        return _asymmetry(img, cx, cy, nx, ny, s, m, scale, float(np.exp(lg)))
    grid = np.linspace(np.log(bounds[0]), np.log(bounds[1]), 9)
    j = int(np.argmin([cost(g) for g in grid]))
    a, b = grid[max(j - 1, 0)], grid[min(j + 1, len(grid) - 1)]
    ratio = (np.sqrt(5.0) - 1.0) / 2.0
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = cost(c), cost(d)
    while b - a > 0.01:                                                # golden section in log gamma
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = cost(c)
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = cost(d)
    return float(np.exp(0.5 * (a + b)))


@dataclass(frozen=True)
class ImageCrop:
    """The part of a grey image around its markers, for :func:`refine_corners_edge_many` (which samples it as it
    would the whole image, bit for bit): ``pixels`` = image[y0:y0 + h, x0:x0 + w] of an image of ``shape`` (H, W).
    The detection workers keep one per image instead of the decoded image (freed at once: the next decode reuses its
    memory). ``full``: the whole image again (e.g. decoded from its file) if a pass samples outside the crop (a
    marker whose corners moved far, logged); None: an InputError then."""

    pixels: np.ndarray
    x0: int
    y0: int
    shape: tuple[int, int]
    full: Callable[[], np.ndarray] | None = None

    @property
    def dtype(self) -> np.dtype:
        return self.pixels.dtype

    def region(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """image[y0:y1, x0:x1] (inside the image)."""
        h, w = self.pixels.shape
        if self.x0 <= x0 and self.y0 <= y0 and x1 <= self.x0 + w and y1 <= self.y0 + h:
            return self.pixels[y0 - self.y0:y1 - self.y0, x0 - self.x0:x1 - self.x0]
        if self.full is None:
            raise InputError(f"edge refinement: samples at x {x0}..{x1}, y {y0}..{y1} px are outside the image crop "
                             f"(x {self.x0}..{self.x0 + w}, y {self.y0}..{self.y0 + h}) and there is no whole image")
        logger.debug("edge refinement: samples at x %d..%d, y %d..%d px outside the crop: whole image read again",
                     x0, x1, y0, y1)
        return self.whole()[y0:y1, x0:x1]

    def whole(self) -> np.ndarray:
        """The whole image (``full()``), checked against the crop's shape."""
        if self.full is None:
            raise InputError("edge refinement: a non-linear response needs the whole image, not a crop")
        img = as_grey_image(self.full())
        if img.shape != tuple(self.shape):
            raise InputError(f"edge refinement: the whole image is {img.shape[1]}x{img.shape[0]} px, its crop was "
                             f"taken from {self.shape[1]}x{self.shape[0]} px")
        return img


def crop_around(image: np.ndarray, corners_px: np.ndarray, options: EdgeRefineOptions | None = None,
                full: Callable[[], np.ndarray] | None = None) -> ImageCrop:
    """The part of ``image`` (grey) that :func:`refine_corners_edge_many` samples for markers ``corners_px``
    (k, 4, 2): their corners' box grown by the longest profile half-length, the sampler's margin and a tenth of the
    largest marker side (lens curvature, corners that move), clipped to the image; ``full``: see
    :class:`ImageCrop`. The crop is a copy: the image may be freed or overwritten."""
    img = as_grey_image(image)
    c = as_corners(corners_px)
    h, w = img.shape
    if not len(c):
        return ImageCrop(img[:0, :0], 0, 0, (h, w), full)
    opts = options or EdgeRefineOptions()
    side = math.sqrt(float(np.square(c[:, _NEXT] - c).sum(-1).max()))
    pad = opts.max_half_px + _Sampler._MARGIN + 3.0 + 0.1 * side
    (xmin, ymin), (xmax, ymax) = c.reshape(-1, 2).min(0).tolist(), c.reshape(-1, 2).max(0).tolist()
    x0, y0 = min(max(math.floor(xmin - pad), 0), w), min(max(math.floor(ymin - pad), 0), h)
    x1, y1 = min(max(math.ceil(xmax + pad) + 1, 0), w), min(max(math.ceil(ymax + pad) + 1, 0), h)
    return ImageCrop(img[y0:y1, x0:x1].copy(), x0, y0, (h, w), full)


class _Sampler:
    """Bilinear samples of the profiles of markers in several images: per image one float32 copy of the part of it
    the profiles sample (cv2.remap interpolates float32 images with float weights, uint8 ones with rounded results),
    kept across the passes while it covers them, and one ``cv2.remap`` per image into the samples of its markers."""

    _MARGIN = 4                  # extra pixels around the first passes' samples (later passes move < 1 px)

    def __init__(self, imgs: Sequence[np.ndarray | ImageCrop]) -> None:
        self.imgs = imgs
        self.hw = np.array([im.shape for im in imgs], np.int64).reshape(-1, 2)
        self.box = np.zeros((len(imgs), 4), np.int64)     # per image x0, y0, x1, y1 (exclusive) of its crop
        self.crops: list[np.ndarray | None] = [None] * len(imgs)

    def covering(self, images: np.ndarray, xmin: np.ndarray, ymin: np.ndarray, xmax: np.ndarray, ymax: np.ndarray
                 ) -> None:
        """Crops of ``images`` holding every bilinear neighbour of samples in their boxes (x and y limits [px]; not
        finite: the whole image)."""
        h, w = self.hw[images, 0], self.hw[images, 1]
        lim = np.stack([xmin, ymin, xmax, ymax], axis=1)                 # (m, 4)
        lim[~np.isfinite(lim).all(axis=1)] = (-np.inf, -np.inf, np.inf, np.inf)
        need = np.floor(np.clip(lim, -1.0, (np.maximum(h, w) + 1.0)[:, None])).astype(np.int64)
        need[:, :2] = np.maximum(need[:, :2], 0)
        need[:, 2:] = np.minimum(need[:, 2:] + 2, np.stack([w, h], axis=1))
        have = self.box[images]
        known = np.array([self.crops[i] is not None for i in images], bool)
        grow = ~known | (need[:, :2] < have[:, :2]).any(axis=1) | (need[:, 2:] > have[:, 2:]).any(axis=1)
        m = self._MARGIN
        for j in np.flatnonzero(grow):
            i = images[j]
            x0, y0 = max(need[j, 0] - m, 0), max(need[j, 1] - m, 0)
            x1, y1 = max(min(need[j, 2] + m, w[j]), x0 + 1), max(min(need[j, 3] + m, h[j]), y0 + 1)
            self.box[i] = x0, y0, x1, y1
            src = self.imgs[i]
            region = src.region(x0, y0, x1, y1) if isinstance(src, ImageCrop) else src[y0:y1, x0:x1]
            self.crops[i] = region.astype(np.float32)

    def sample(self, p: _Profiles, image_of: np.ndarray, lims: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
               ) -> np.ndarray:
        """Samples (ns, n) float32 of the n = k * 4 * P profiles of ``p``, sample-major (equal to
        :func:`_interpolate` of :func:`_bilinear_taps` to float32 rounding; outside the image the border pixels
        repeat, as the clamping there does); ``image_of``: each marker's image (ascending); ``lims``: each
        marker's sample limits (xmin, ymin, xmax, ymax) [px]."""
        k, _, n_prof = p.cx.shape
        ns = p.s.shape[-1]
        starts = np.flatnonzero(np.r_[True, image_of[1:] != image_of[:-1]])
        ends = np.r_[starts[1:], k]
        images = image_of[starts]
        self.covering(images, *(np.minimum.reduceat(v, starts) for v in lims[:2]),
                      *(np.maximum.reduceat(v, starts) for v in lims[2:]))
        per = 4 * n_prof
        origin = self.box[image_of, :2].astype(float)                  # (k, 2) each marker's crop origin
        s_unit = _unit_grids(n_prof, ns)[1].astype(np.float32)
        end_x, end_y = p.ends
        mx = np.multiply.outer(s_unit, end_x.reshape(-1).astype(np.float32))   # (ns, n)
        mx += (p.cx - origin[:, :1, None]).reshape(-1).astype(np.float32)
        my = np.multiply.outer(s_unit, end_y.reshape(-1).astype(np.float32))
        my += (p.cy - origin[:, 1:, None]).reshape(-1).astype(np.float32)
        vals = np.empty((ns, k * per), np.float32)
        for i, a, b in zip(images, starts * per, ends * per, strict=True):
            cv2.remap(self.crops[i], mx[:, a:b], my[:, a:b], cv2.INTER_LINEAR, dst=vals[:, a:b],
                      borderMode=cv2.BORDER_REPLICATE)
        return vals


def _edge_points(img: np.ndarray, p: _Profiles, opts: EdgeRefineOptions, camera: Camera | None,
                 reject: _Rejections | _RejectionsOf, clip_level: float, gamma: float | None,
                 vals: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The 50 % black-to-white crossing of every clean profile: undistorted edge points (ex, ey) (k, 4, P),
    which profiles are usable (``good``) and the response exponent used. The crossing is taken on the
    profiles linearised with ``(v / max) ** gamma``; ``gamma`` None (``response="auto"``, first pass):
    :func:`estimate_response_gamma` from the clean profiles whose samples stay below ``clip_level``.
    Samples are held sample-major, ``vals`` (ns, n) for n = k * 4 * P profiles (:meth:`_Sampler.sample`; None: a
    non-linear response, sampled here from ``img``, its one image)."""
    shape = p.cx.shape
    k, n_prof = shape[0], shape[2]
    ns = p.s.shape[-1]
    m = max(2, ns // 5)                                               # level samples at each end
    taps = None
    if vals is None:                                                   # the taps are linearised below
        taps, fx, fy = _bilinear_taps(img, p.px, p.py)                 # (4, k, 4, P, ns)
        vals = _interpolate(taps, fx, fy).reshape(-1, ns).T            # (ns, n)
    s = np.moveaxis(p.s, -1, 0)                                       # (ns, k, 4, 1)
    x0, black, contrast = _area_crossing(vals.reshape(ns, *shape), s, m)   # 50 % crossing [px along n]
    white = black + contrast
    med = np.partition(contrast.reshape(k, -1), 2 * n_prof, axis=1)[:, 2 * n_prof]   # median contrast per marker
    dim = med < opts.min_contrast
    if dim.any():
        reject(dim, {i: f"low contrast: {med[i]:.1f} < {opts.min_contrast:g} grey levels"
                     for i in np.flatnonzero(dim)})
    # profiles whose black or white level departs from their edge's median are occluded or damaged
    mid_p = n_prof // 2
    edge_black = np.partition(black, mid_p, axis=-1)[..., mid_p:mid_p + 1]
    edge_white = np.partition(white, mid_p, axis=-1)[..., mid_p:mid_p + 1]
    tol = opts.level_tolerance * (edge_white - edge_black)
    good = ((contrast >= opts.min_contrast) & (contrast >= 0.4 * med[:, None, None])
            & (np.abs(black - edge_black) <= tol) & (np.abs(white - edge_white) <= tol))
    # a clean edge profile rises monotonically from black to white; a dip (of the profile normalised between its
    # levels, by more than level_tolerance) means a blob edge or a stain
    good &= _largest_dip(vals).reshape(shape) <= opts.level_tolerance * np.maximum(contrast, 1e-9)
    if gamma is None:
        use = good & reject.ok[:, None, None] & (vals.max(axis=0).reshape(shape) < clip_level)
        gamma = 1.0
        if use.sum() < opts.min_response_profiles:
            logger.warning("edge refinement, response='auto': only %d clean unclipped profiles (< %d): "
                           "treating the image as linear", int(use.sum()), opts.min_response_profiles)
        else:
            s_prof = np.broadcast_to(p.s, (*shape, ns))                # (k, 4, P, ns)
            pick = np.flatnonzero(use.ravel())[::max(1, int(use.sum()) // _MAX_RESPONSE_PROFILES)]
            sel = np.unravel_index(pick, use.shape)
            gamma = estimate_response_gamma(img, p.cx[sel], p.cy[sel], p.nx[sel], p.ny[sel], s_prof[sel], m,
                                            opts.response_bounds)
        logger.debug("edge refinement: response gamma %.3f from %d profiles", gamma, int(use.sum()))
    if gamma != 1.0:
        if taps is None:
            taps, fx, fy = _bilinear_taps(img, p.px, p.py)
        vals = _interpolate(_linearised(taps, max(float(img.max()), 1e-12), gamma), fx, fy).reshape(-1, ns).T
        x0 = _area_crossing(vals.reshape(ns, *shape), s, m)[0]
    s_lo, s_hi = p.s[..., m - 1], p.s[..., ns - m]                     # (k, 4, 1)
    good &= (x0 > s_lo) & (x0 < s_hi)
    # (k, 4, P) undistorted edge points (those not used in the line fits: one Newton step)
    ex, ey = _undistort_near(p.cx + x0 * p.nx, p.cy + x0 * p.ny, p, camera, used=good)
    return ex, ey, good, gamma


def _largest_dip(vals: np.ndarray) -> np.ndarray:
    """Per profile of ``vals`` (ns, n), the largest fall below its running maximum, ``max_j (max_{i <= j} v_i - v_j)``
    (0 for a monotonic rise): one row at a time, in place (half the time of whole-array running maxima)."""
    top = vals[0].copy()
    dip = np.zeros_like(top)
    fall = np.empty_like(top)
    for row in vals[1:]:
        np.maximum(top, row, out=top)
        np.subtract(top, row, out=fall)
        np.maximum(dip, fall, out=dip)
    return dip


def _corners_from_edges(ex: np.ndarray, ey: np.ndarray, good: np.ndarray, ux: np.ndarray, uy: np.ndarray,
                        opts: EdgeRefineOptions, reject: _Rejections) -> tuple[np.ndarray, np.ndarray]:
    """A line through each edge's points; corner i = line of edge i-1 x line of edge i (undistorted)."""
    n_prof = ex.shape[-1]
    lnx, lny, lc, inl, rms = _fit_lines(ex, ey, good, opts.outlier_k, opts.min_outlier_px)
    frac = inl.sum(-1) / n_prof                                        # (k, 4)
    worst = np.argmin(frac, axis=1)
    few = frac.min(axis=1) < opts.min_inlier_fraction
    reject(few, {i: f"edge {_EDGE_NAMES[worst[i]]}: only {100 * frac[i, worst[i]]:.0f} % of the profiles fit a "
                    f"line (< {100 * opts.min_inlier_fraction:.0f} %): occluded, low contrast or not straight"
                 for i in np.flatnonzero(few)})
    worst_rms = np.argmax(rms, axis=1)
    rough = rms.max(axis=1) > opts.max_line_rms_px
    reject(rough, {i: f"edge {_EDGE_NAMES[worst_rms[i]]}: line residual {rms[i, worst_rms[i]]:.2f} px RMS "
                      f"> {opts.max_line_rms_px:g} px" for i in np.flatnonzero(rough)})
    # corner i = line of edge i-1 (corner i-1 -> i) x line of edge i (corner i -> i+1)
    pnx, pny, pc = lnx[:, _PREV], lny[:, _PREV], lc[:, _PREV]
    det = pnx * lny - pny * lnx
    parallel = np.abs(det) < np.sin(np.deg2rad(10.0))
    reject(parallel.any(axis=1), "adjacent edges nearly parallel (< 10 deg)")
    det = np.where(parallel, 1.0, det)
    keep = reject.ok[:, None]
    return np.where(keep, (pc * lny - lc * pny) / det, ux), np.where(keep, (pnx * lc - lnx * pc) / det, uy)


def refine_corners_edge(image: np.ndarray, corners_px: np.ndarray, camera: Camera | None = None,
                        options: EdgeRefineOptions | None = None) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Refine marker corners by fitting straight lines to the four outer edges (see the module docstring).

    Each pass places profiles across the edges (:func:`_edge_profiles`), finds their black-to-white
    crossings (:func:`_edge_points`) and intersects the fitted lines (:func:`_corners_from_edges`).

    Args:
        image: grey (H, W) or BGR image; uint8, uint16, float32 or float64.
        corners_px: (k, 4, 2) initial corners [px] in OpenCV order (TL, TR, BR, BL), e.g. from
            ``detect_markers``; must be within ~1 px of the truth (OpenCV's are).
        camera: intrinsics with distortion; None treats the image as undistorted (lines are then fitted
            in the distorted image, which is only right without lens distortion).
        options: :class:`EdgeRefineOptions` (None: the defaults; keyword settings become one with
            :meth:`EdgeRefineOptions.from_keywords`).

    Returns:
        corners_px: (k, 4, 2) refined corners [px] (the input corners where ``ok`` is False);
        ok: (k,) bool; reasons: k strings, ``"ok"`` or why the marker was skipped.

    Raises:
        InputError: bad image dtype/shape, corners not (k, 4, 2) or not finite, bad option values.
    """
    return refine_corners_edge_many([image], [corners_px], camera, options)[0]


def refine_corners_edge_many(images: Sequence[np.ndarray | ImageCrop], corners_px: Sequence[np.ndarray],
                             camera: Camera | None = None, options: EdgeRefineOptions | None = None
                             ) -> list[tuple[np.ndarray, np.ndarray, list[str]]]:
    """:func:`refine_corners_edge` of several images (one camera) in one set of array operations over all their
    markers: the same result for each image as alone, bit for bit (every step is per marker; only the sampling
    is per image), at a fraction of the per-call cost (docs/vision.md "Detection speed"). With
    ``response="gamma"`` or ``"auto"`` the images are refined one by one (their samples are linearised per image).
    An image may be given as an :class:`ImageCrop` around its markers (:func:`crop_around`): the same result.

    Returns:
        per image, ``(corners_px, ok, reasons)`` as :func:`refine_corners_edge` returns them.

    Raises:
        InputError: as :func:`refine_corners_edge`; also when ``images`` and ``corners_px`` differ in length.
    """
    if len(images) != len(corners_px):
        raise InputError(f"refine_corners_edge_many: {len(images)} images but {len(corners_px)} corner arrays")
    imgs = [im if isinstance(im, ImageCrop) else as_grey_image(im) for im in images]
    inits = [as_corners(c) for c in corners_px]
    opts = options or EdgeRefineOptions()
    if opts.response is not EdgeResponse.LINEAR:       # the linearisation samples the whole image
        imgs = [im.whole() if isinstance(im, ImageCrop) else im for im in imgs]
    if opts.response is not EdgeResponse.LINEAR and len(imgs) > 1:
        return [_refine_batch([im], [c], camera, opts)[0] for im, c in zip(imgs, inits, strict=True)]
    return _refine_batch(imgs, inits, camera, opts)


def _refine_batch(imgs: list[np.ndarray | ImageCrop], inits: list[np.ndarray], camera: Camera | None,
                  opts: EdgeRefineOptions) -> list[tuple[np.ndarray, np.ndarray, list[str]]]:
    """The passes of :func:`refine_corners_edge` over the markers of all ``imgs`` (one image if the response is not
    linear)."""
    counts = [len(c) for c in inits]
    bounds = np.concatenate([[0], np.cumsum(counts)]).astype(int)
    k = int(bounds[-1])
    if k == 0:
        return [(np.zeros((0, 4, 2)), np.zeros(0, bool), []) for _ in imgs]
    init = np.concatenate(inits)
    sizes = np.array([im.shape for im in imgs], float)[np.repeat(np.arange(len(imgs)), counts)]   # (k, 2) H, W
    reject = _Rejections(k)
    img = imgs[0]                                                        # the image of a non-linear response
    clip_level = float(np.iinfo(img.dtype).max) - 1.0 if img.dtype.kind == "u" else np.inf
    ux, uy = _undistort_xy(init[..., 0], init[..., 1], camera)          # (k, 4) undistorted corners
    ux, uy = np.array(ux), np.array(uy)                                  # (updated per pass below)
    centroid = init[..., 0].mean(1), init[..., 1].mean(1)
    # None: estimate (EdgeResponse.AUTO)
    gamma = {EdgeResponse.LINEAR: 1.0, EdgeResponse.GAMMA: float(opts.response_gamma)}.get(opts.response)
    lo = opts.border_margin_px
    hi_x, hi_y = sizes[:, 1] - 1 - opts.border_margin_px, sizes[:, 0] - 1 - opts.border_margin_px
    image_of = np.repeat(np.arange(len(imgs)), counts)
    sampler = _Sampler(imgs)
    _reject_small(ux, uy, opts, reject)
    for it in range(int(opts.iterations)):
        # each pass refines the markers not rejected yet (a rejected marker keeps its input corners and first reason)
        idx = np.flatnonzero(reject.ok)
        if not idx.size:
            break
        sub = reject.subset(idx)
        p = _edge_profiles(ux[idx], uy[idx], (centroid[0][idx], centroid[1][idx]), it == 0, opts, camera,
                           last=it == int(opts.iterations) - 1)
        # the samples' extremes are the profile ends, centre -+ half * normal (the same floats as the samples')
        ext_x, ext_y = (np.abs(v).reshape(len(idx), -1) for v in p.ends)
        cx, cy = p.cx.reshape(len(idx), -1), p.cy.reshape(len(idx), -1)
        xmin, xmax = (cx - ext_x).min(axis=1), (cx + ext_x).max(axis=1)
        ymin, ymax = (cy - ext_y).min(axis=1), (cy + ext_y).max(axis=1)
        sub(~((xmin >= lo) & (xmax <= hi_x[idx]) & (ymin >= lo) & (ymax <= hi_y[idx])), "touches the image border")
        vals = sampler.sample(p, image_of[idx], (xmin, ymin, xmax, ymax)) if gamma in (None, 1.0) else None
        ex, ey, good, gamma = _edge_points(img, p, opts, camera, sub, clip_level, gamma, vals)  # gamma: once
        ux[idx], uy[idx] = _corners_from_edges(ex, ey, good, ux[idx], uy[idx], opts, sub)

    rx, ry = _distort_xy(ux, uy, camera)
    refined = np.stack([rx, ry], axis=-1)
    shift = np.hypot(rx - init[..., 0], ry - init[..., 1]).max(axis=1)
    side = np.hypot(*(init[:, _NEXT] - init).transpose(2, 0, 1)).min(axis=1)
    limit = np.maximum(opts.max_shift_cells * side / opts.n_cells, 1.0)
    moved = ~np.isfinite(shift) | (shift > limit)
    reject(moved, {i: f"corner moved {shift[i]:.2f} px from its initial estimate (> {limit[i]:.2f} px)"
                   for i in np.flatnonzero(moved)})
    out = np.where(reject.ok[:, None, None], refined, init)
    return [(out[a:b], reject.ok[a:b], reject.reasons[a:b]) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def n_cells_of(dictionary: str | None, default: int = 6) -> int:
    """Cells across a marker of ``dictionary`` (its bits + the black border), ``default`` without one."""
    if dictionary is None:
        return default
    from fgcal.vision.boards import marker_bits

    return marker_bits(dictionary) + 2
