"""Synthetic camera images of marker targets and boards, with the true (distorted) corner pixels.

How an image is made (docs/rendering.md has the details and the measured speed):

1. Faces are culled (back-facing, behind the camera) and sorted far to near (painter's algorithm).
2. They are drawn into a supersampled (default 4x) canvas of the *undistorted* pinhole image over the
   target's bounding box: each face filled with its grey level, each marker (and a ChArUco board's
   chessboard) warped in with ``warpPerspective`` + ``INTER_NEAREST`` from a one-pixel-per-cell texture,
   which point-samples the exact cell geometry.
3. Lens distortion is applied exactly by ``cv2.remap``: every supersampled pixel of the distorted image
   looks up its undistorted position, from a per-camera map (the lens model's own Newton inversion,
   ``Camera.normalized_from_pixels``, cached) interpolated to the supersampled grid; the result is
   box-filtered down to 1x (anti-aliasing). Any lens model of :mod:`fgcal.vision.camera` renders this way.
4. Optional occluding blobs, then uneven illumination (random gradient, vignetting, soft hot spots; per
   face Lambertian shading was applied in 2), Gaussian lens blur and Gaussian sensor noise.

The returned corners are ``camera.project`` of the true 3D corners, so they are exactly where an ideal
detector should find them. Pixel convention: OpenCV's, integer coordinates at pixel centres.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import cv2
import numpy as np

from fgcal.errors import InputError
from fgcal.vision.boards import BoardSpec, CharucoBoardSpec, aruco_dictionary, dictionary_size, marker_bits
from fgcal.vision.camera import Camera
from fgcal.vision.targets import MarkerMap, marker_corners_local, target_faces

_NEAR_M = 1e-3  # faces with a vertex closer than this to the camera plane [m] are not drawn


@dataclass(frozen=True)
class RenderSettings:
    """How images are rendered. Grey levels are 0-255; defaults match docs/pitfalls.md's setup.

    Attributes:
        supersample: supersampling factor per axis (anti-aliasing), >= 1.
        blur_sigma_px: Gaussian lens blur [px]; 0 disables.
        noise_sigma: Gaussian sensor noise [grey levels]; 0 disables.
        illumination: apply uneven illumination (gradient, vignetting, hot spots, face shading).
        gradient_strength: brightness change of the random linear gradient from image centre to corner
            (relative, drawn uniformly in [0, value]).
        vignetting: relative brightness loss at the image corners.
        hotspots: number of soft bright/dark Gaussian spots; hotspot_strength: their peak relative change.
        shading: strength of the per-face Lambertian shading for a random light near the camera
            (0: every face equally bright; 1: faces turned away from the light go black).
        white_level, black_level: grey levels of the marker's white and black cells (and of white faces).
        face_level: grey level of faces without a marker; background_level: grey level behind the target.
        occlusion_blobs: number of random occluding ellipses over the target (0: none).
        occlusion_radius_px: (min, max) radius of an occluding ellipse [px].
        max_view_angle_rad: markers seen more obliquely than this (angle between the marker normal and
            the ray to the camera) are not reported visible [rad]; SUBPIX corners degrade beyond ~70°.
        min_cell_px: markers whose shortest side in the image is below this many pixels per cell
            (bits + 2 cells, the black border included; 6 for DICT_4X4) are not reported visible [px].
        border_margin_px: markers with a corner closer than this to the image border are not
            reported visible [px].
        gamma: camera response: the image holds 255·(light/255)^(1/gamma) (2.2: sRGB-like; 1: linear, the
            default). Applied after the sensor noise, before rounding; dataset.yaml does not declare it
            (``images: {gamma}`` would).
        jpeg_quality: JPEG-compress every image at this quality (1..100) and decode it again (0: lossless).
    """

    supersample: int = 4
    blur_sigma_px: float = 0.7
    noise_sigma: float = 1.5
    illumination: bool = True
    gradient_strength: float = 0.3
    vignetting: float = 0.25
    hotspots: int = 2
    hotspot_strength: float = 0.2
    shading: float = 0.35
    white_level: float = 225.0
    black_level: float = 25.0
    face_level: float = 140.0
    background_level: float = 95.0
    occlusion_blobs: int = 0
    occlusion_radius_px: tuple[float, float] = (8.0, 30.0)
    max_view_angle_rad: float = float(np.deg2rad(70.0))
    min_cell_px: float = 3.0
    border_margin_px: float = 3.0
    gamma: float = 1.0
    jpeg_quality: int = 0

    def __post_init__(self) -> None:
        if int(self.supersample) != self.supersample or not 1 <= int(self.supersample) <= 16:
            raise InputError(f"supersample must be an integer in 1..16, got {self.supersample!r}")
        for name in ("blur_sigma_px", "noise_sigma", "gradient_strength", "vignetting", "hotspot_strength",
                     "shading", "min_cell_px", "border_margin_px"):
            if not float(getattr(self, name)) >= 0:
                raise InputError(f"RenderSettings.{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0.1 <= float(self.gamma) <= 10:
            raise InputError(f"RenderSettings.gamma must be in 0.1..10, got {self.gamma!r}")
        if int(self.jpeg_quality) != self.jpeg_quality or not 0 <= int(self.jpeg_quality) <= 100:
            raise InputError(f"RenderSettings.jpeg_quality must be an integer in 0..100 (0: no JPEG), "
                             f"got {self.jpeg_quality!r}")
        lo, hi = self.occlusion_radius_px
        if not 0 < lo <= hi:
            raise InputError(f"occlusion_radius_px must be 0 < min <= max [px], got {self.occlusion_radius_px}")


@dataclass
class RenderInfo:
    """What the renderer knows about each marker (returned with ``return_info=True``).

    Attributes:
        status: marker id -> ``"visible"`` or why not: ``"behind-camera"``, ``"back-facing"``,
            ``"oblique"``, ``"occluded"`` (by a nearer face), ``"out-of-image"``, ``"too-small"``,
            ``"occluded-by-blob"``.
        view_angle_rad: marker id -> angle between the marker's normal and the ray to the camera [rad]
            (> π/2 when back-facing; NaN when behind the camera).
        corners_px: marker id -> (4, 2) projected corners of every marker in front of the camera [px],
            visible or not.
        board_corners_px: ChArUco boards only: corner id -> (2,) true pixel of each visible chessboard corner.
        light_dir_cam: (3,) unit direction towards the light in the camera frame (face shading).
    """

    status: dict[int, str] = field(default_factory=dict)
    view_angle_rad: dict[int, float] = field(default_factory=dict)
    corners_px: dict[int, np.ndarray] = field(default_factory=dict)
    board_corners_px: dict[int, np.ndarray] = field(default_factory=dict)
    light_dir_cam: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))


def default_camera(dist: np.ndarray | None = None) -> Camera:
    """A 1280x720 camera with f = 950 px and the principal point at the centre (docs/pitfalls.md setup)."""
    return Camera(1280, 720, 950.0, 950.0, 640.0, 360.0, np.zeros(5) if dist is None else np.asarray(dist))


# ---------------------------------------------------------------------------------------------------------
# Cached per-camera undistortion map and marker textures
# ---------------------------------------------------------------------------------------------------------

_MAPS: OrderedDict[tuple, tuple[np.ndarray, np.ndarray, tuple[float, float, float, float]]] = OrderedDict()


def _undistort_maps(camera: Camera) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float, float]]:
    """For every pixel of the distorted image, its position in the undistorted pinhole image [px].

    Returns (map_u, map_v) float32 (H, W) — invalid pixels (no preimage: Newton did not converge or the
    distortion folds over) hold -1e6 — and the valid extent (u_min, u_max, v_min, v_max) [px].
    """
    key = (camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy, camera.model,
           *camera.dist.tolist(), *getattr(camera, "centre_offset_px", ()))   # (+ a true lens's decentring)
    if key in _MAPS:
        _MAPS.move_to_end(key)
        return _MAPS[key]
    W, H = int(camera.width), int(camera.height)
    ud, vd = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    if camera.is_pinhole:
        maps = (ud.astype(np.float32), vd.astype(np.float32), (0.0, W - 1.0, 0.0, H - 1.0))
    else:
        xy, ok = camera.normalized_from_pixels(np.stack([ud, vd], axis=-1))   # the lens model's own inverse
        x, y = xy[..., 0], xy[..., 1]
        res = camera.pixels_from_normalized(xy) - np.stack([ud, vd], axis=-1)
        valid = ok & (np.abs(res).max(axis=-1) < 1e-3)
        map_u = np.where(valid, camera.fx * x + camera.cx, -1e6).astype(np.float32)
        map_v = np.where(valid, camera.fy * y + camera.cy, -1e6).astype(np.float32)
        if not valid.any():
            raise InputError("camera distortion has no valid region inside the image")
        extent = (float(map_u[valid].min()), float(map_u[valid].max()),
                  float(map_v[valid].min()), float(map_v[valid].max()))
        maps = (map_u, map_v, extent)
    _MAPS[key] = maps
    while len(_MAPS) > 4:
        _MAPS.popitem(last=False)
    return maps


def unfolded(camera: Any, px: np.ndarray, points_cam: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """(k,) True where pixels ``px`` (k, 2) of camera points (k, 3) come from the lens's principal branch (its
    inverse, Newton from the distorted point, gives the point back within ``tol`` in normalised coordinates);
    False for points folded into the image from beyond the field of view, which no camera sees there."""
    xy, ok = camera.normalized_from_pixels(np.asarray(px, float))
    p = np.asarray(points_cam, float)
    return ok & (np.hypot(xy[:, 0] - p[:, 0] / p[:, 2], xy[:, 1] - p[:, 1] / p[:, 2]) < tol)


_TEXTURES: dict[tuple[str, int], np.ndarray] = {}


def _marker_texture(dictionary: str, marker_id: int) -> np.ndarray:
    """(n, n) uint8 0/255 marker image with one pixel per cell (n = bits + 2, black border included)."""
    key = (dictionary, int(marker_id))
    if key not in _TEXTURES:
        n = marker_bits(dictionary) + 2
        if not 0 <= marker_id < dictionary_size(dictionary):
            raise InputError(f"marker id {marker_id} is not in {dictionary} "
                             f"(ids 0..{dictionary_size(dictionary) - 1})")
        _TEXTURES[key] = cv2.aruco.generateImageMarker(aruco_dictionary(dictionary), int(marker_id), n,
                                                       borderBits=1)
    return _TEXTURES[key]


# ---------------------------------------------------------------------------------------------------------
# The core: planar faces in the camera frame -> radiance image
# ---------------------------------------------------------------------------------------------------------


@dataclass
class _Face:
    """A convex planar face in the camera frame; ``layers`` are binary textures with their 3D corners."""

    polygon_cam: np.ndarray                       # (N, 3), counter-clockwise about the outward normal
    level: float                                  # grey level of the bare face
    layers: list[tuple[np.ndarray, np.ndarray]]   # (texture 0/255, (4, 3) corners TL TR BR BL in cam)

    normal_cam: np.ndarray = field(init=False)    # (3,) outward unit normal

    def __post_init__(self) -> None:
        n = _cross(self.polygon_cam, np.roll(self.polygon_cam, -1, axis=0)).sum(axis=0)
        self.normal_cam = n / np.linalg.norm(n)

    def front_facing(self) -> bool:
        return float(self.normal_cam @ self.polygon_cam.mean(axis=0)) < 0


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (np.cross is slow on small arrays)."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1], a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def _check_pose(T: np.ndarray, name: str) -> np.ndarray:
    from fgcal.kinematics.lie import check_transform

    return check_transform(T, name)


def _light_direction(rng: np.random.Generator) -> np.ndarray:
    """Random unit vector towards the light in the camera frame, within ~50° of the camera's position."""
    v = np.array([0.0, 0.0, -1.0]) + rng.normal(scale=0.6, size=3) * np.array([1.0, 1.0, 0.3])
    return v / np.linalg.norm(v)


def _pinhole(camera: Camera, p_cam: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 2) undistorted pinhole pixels [px]."""
    return np.stack([camera.fx * p_cam[..., 0] / p_cam[..., 2] + camera.cx,
                     camera.fy * p_cam[..., 1] / p_cam[..., 2] + camera.cy], axis=-1)


def _draw_faces(camera: Camera, faces: list[_Face], shades: list[float], settings: RenderSettings
                ) -> tuple[np.ndarray | None, tuple[int, int, int, int]]:
    """Render the (already culled, far-to-near) faces; returns the distorted patch and its (x0, y0, x1, y1)."""
    W, H = int(camera.width), int(camera.height)
    map_u, map_v, (eu0, eu1, ev0, ev1) = _undistort_maps(camera)
    if not faces:
        return None, (0, 0, 0, 0)
    ss = int(settings.supersample)
    # distorted bounding box: project densely sampled face edges (edges bulge under distortion)
    t = np.linspace(0.0, 1.0, 17)[:, None, None]
    edge_pts = np.concatenate([(f.polygon_cam[None] * (1 - t) + np.roll(f.polygon_cam, -1, axis=0)[None] * t)
                               .reshape(-1, 3) for f in faces])
    pd = camera.project(edge_pts)
    dx0, dy0 = (int(v) for v in np.clip(np.floor(np.nanmin(pd, axis=0)) - 2, 0, [W - 1, H - 1]))
    dx1, dy1 = (int(v) for v in np.clip(np.ceil(np.nanmax(pd, axis=0)) + 3, 1, [W, H]))
    if dx1 <= dx0 or dy1 <= dy0:
        return None, (0, 0, 0, 0)
    # the undistorted canvas needs only what the distorted patch looks up (a wide-angle lens's pinhole image is
    # unbounded): the faces' extent within the map's values over the patch
    lu, lv = map_u[max(dy0 - 1, 0):dy1 + 1, max(dx0 - 1, 0):dx1 + 1], map_v[max(dy0 - 1, 0):dy1 + 1,
                                                                           max(dx0 - 1, 0):dx1 + 1]
    seen = lu > -1e5
    if not seen.any():
        return None, (0, 0, 0, 0)
    eu0, eu1, ev0, ev1 = max(eu0, lu[seen].min()), min(eu1, lu[seen].max()), max(ev0, lv[seen].min()), min(
        ev1, lv[seen].max())
    pts_u = np.concatenate([_pinhole(camera, f.polygon_cam) for f in faces])
    ux0 = int(np.floor(max(pts_u[:, 0].min(), eu0 - 2))) - 2
    ux1 = int(np.ceil(min(pts_u[:, 0].max(), eu1 + 2))) + 3
    uy0 = int(np.floor(max(pts_u[:, 1].min(), ev0 - 2))) - 2
    uy1 = int(np.ceil(min(pts_u[:, 1].max(), ev1 + 2))) + 3
    if ux1 <= ux0 or uy1 <= uy0:
        return None, (0, 0, 0, 0)
    if max(ux1 - ux0, uy1 - uy0) * ss >= 32767:          # cv2.remap's limit (SHRT_MAX)
        off_axis = np.degrees(np.arctan(np.hypot(*((pts_u - [camera.cx, camera.cy]) / [camera.fx, camera.fy]).T)))
        raise InputError(f"render: a face seen {off_axis.max():.0f}° off the optical axis needs an undistorted canvas "
                         "larger than OpenCV's remap allows; keep targets within ~80° of the axis")

    def to_canvas(p_cam: np.ndarray) -> np.ndarray:
        u = _pinhole(camera, p_cam)
        return (u - [ux0, uy0] + 0.5) * ss - 0.5

    canvas = np.full(((uy1 - uy0) * ss, (ux1 - ux0) * ss), round(settings.background_level), np.uint8)
    shift = 8
    for face, shade in zip(faces, shades, strict=True):
        poly = np.round(to_canvas(face.polygon_cam) * (1 << shift)).astype(np.int64)
        if np.abs(poly).max() >= 2**31:
            continue
        cv2.fillPoly(canvas, [poly.astype(np.int32)], int(round(face.level * shade)), cv2.LINE_8, shift)
        for texture, corners_cam in face.layers:
            _warp_layer(canvas, texture, to_canvas(corners_cam), settings, shade)
    # remap into the distorted image at sd = ss/2 resolution (bilinear reads of the point-sampled ss
    # canvas, then a box filter down to 1x): interpolate the 1x map, with a one-pixel margin, to sd
    sd = max(1, ss // 2)
    mx0, my0, mx1, my1 = max(dx0 - 1, 0), max(dy0 - 1, 0), min(dx1 + 1, W), min(dy1 + 1, H)
    # undistorted pixel -> canvas coordinate is affine, so it commutes with the linear interpolation:
    # apply it on the small 1x map (invalid entries, -1e6, stay far outside the canvas)
    sub_u = (map_u[my0:my1, mx0:mx1] - np.float32(ux0 - 0.5)) * np.float32(ss) - np.float32(0.5)
    sub_v = (map_v[my0:my1, mx0:mx1] - np.float32(uy0 - 0.5)) * np.float32(ss) - np.float32(0.5)
    size = ((mx1 - mx0) * sd, (my1 - my0) * sd)
    rows = slice((dy0 - my0) * sd, (dy1 - my0) * sd)
    cols = slice((dx0 - mx0) * sd, (dx1 - mx0) * sd)
    big_u = np.ascontiguousarray(cv2.resize(sub_u, size, interpolation=cv2.INTER_LINEAR)[rows, cols])
    big_v = np.ascontiguousarray(cv2.resize(sub_v, size, interpolation=cv2.INTER_LINEAR)[rows, cols])
    warped = cv2.remap(canvas, big_u, big_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                       borderValue=round(settings.background_level))
    patch = cv2.resize(warped, (dx1 - dx0, dy1 - dy0), interpolation=cv2.INTER_AREA) if sd > 1 else warped
    return patch, (dx0, dy0, dx1, dy1)


def _warp_layer(canvas: np.ndarray, texture: np.ndarray, corners_canvas: np.ndarray, settings: RenderSettings,
                shade: float) -> None:
    """Warp a binary texture onto its quad of the canvas, point-sampled (nearest), in place."""
    h, w = texture.shape
    lut = np.zeros(256, np.uint8)
    lut[:128] = round(settings.black_level * shade)
    lut[128:] = round(settings.white_level * shade)
    tex = lut[texture]
    x0 = int(max(np.floor(corners_canvas[:, 0].min()) - 1, 0))
    y0 = int(max(np.floor(corners_canvas[:, 1].min()) - 1, 0))
    x1 = int(min(np.ceil(corners_canvas[:, 0].max()) + 2, canvas.shape[1]))
    y1 = int(min(np.ceil(corners_canvas[:, 1].max()) + 2, canvas.shape[0]))
    if x1 <= x0 or y1 <= y0:
        return
    src = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]], np.float32)
    dst = (corners_canvas - [x0, y0]).astype(np.float32)
    M = cv2.getPerspectiveTransform(src, dst)
    roi = canvas[y0:y1, x0:x1].copy()
    roi = cv2.warpPerspective(tex, M, (x1 - x0, y1 - y0), dst=roi, flags=cv2.INTER_NEAREST,
                              borderMode=cv2.BORDER_TRANSPARENT)
    canvas[y0:y1, x0:x1] = roi


def _illumination_field(rng: np.random.Generator, W: int, H: int, settings: RenderSettings) -> np.ndarray:
    """Smooth random relative brightness (H, W) float32: gradient x vignetting x hot spots."""
    step = 16
    gx, gy = np.meshgrid(np.linspace(-1.0, 1.0, W // step + 2), np.linspace(-1.0, 1.0, H // step + 2))
    aspect = H / W
    angle = rng.uniform(0, 2 * np.pi)
    strength = rng.uniform(0, settings.gradient_strength)
    field_ = 1 + strength * (np.cos(angle) * gx + np.sin(angle) * gy * aspect) / np.hypot(1, aspect)
    r2 = (gx**2 + (gy * aspect) ** 2) / (1 + aspect**2)
    field_ *= 1 - settings.vignetting * r2
    for _ in range(int(settings.hotspots)):
        c = rng.uniform(-1, 1, size=2)
        s = rng.uniform(0.2, 0.6)
        a = rng.uniform(-1, 1) * settings.hotspot_strength
        field_ *= 1 + a * np.exp(-((gx - c[0]) ** 2 + ((gy - c[1]) * aspect) ** 2) / (2 * s * s))
    return cv2.resize(field_.astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)


def _draw_blobs(image: np.ndarray, bbox: tuple[int, int, int, int], rng: np.random.Generator,
                settings: RenderSettings) -> np.ndarray:
    """Random occluding ellipses inside ``bbox`` (drawn into ``image``); returns their uint8 mask."""
    mask = np.zeros(image.shape, np.uint8)
    x0, y0, x1, y1 = bbox
    if settings.occlusion_blobs <= 0 or x1 <= x0 or y1 <= y0:
        return mask
    lo, hi = settings.occlusion_radius_px
    for _ in range(int(settings.occlusion_blobs)):
        centre = (rng.uniform(x0, x1), rng.uniform(y0, y1))
        axes = rng.uniform(lo, hi, size=2)
        angle = rng.uniform(0, 180)
        level = int(rng.uniform(10, 250))
        shift = 4
        c = (int(round(centre[0] * 16)), int(round(centre[1] * 16)))
        ax = (int(round(axes[0] * 16)), int(round(axes[1] * 16)))
        cv2.ellipse(image, c, ax, angle, 0, 360, level, -1, cv2.LINE_AA, shift)
        cv2.ellipse(mask, c, ax, angle, 0, 360, 255, -1, cv2.LINE_8, shift)
    return cv2.dilate(mask, np.ones((3, 3), np.uint8))


_BUFFERS = threading.local()


def _noise_buffer(shape: tuple[int, int]) -> np.ndarray:
    """A per-thread float32 scratch array (reused: new 4 MB arrays cost page faults every call)."""
    buf = getattr(_BUFFERS, "noise", None)
    if buf is None or buf.shape != shape:
        buf = _BUFFERS.noise = np.empty(shape, np.float32)
    return buf


def _finish(radiance: np.ndarray, rng: np.random.Generator, settings: RenderSettings) -> np.ndarray:
    """Illumination, lens blur and sensor noise on a uint8 radiance image -> uint8 image (rounded, clipped)."""
    H, W = radiance.shape
    if settings.illumination:
        img = cv2.multiply(radiance, _illumination_field(rng, W, H, settings), dtype=cv2.CV_32F)
    else:
        img = radiance.astype(np.float32)
    if settings.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), float(settings.blur_sigma_px))
    if settings.noise_sigma > 0:
        noise = _noise_buffer((H, W))
        cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))  # cv2.randn is ~5x faster than numpy here
        cv2.randn(noise, 0.0, float(settings.noise_sigma))
        if settings.gamma == 1:
            out = cv2.add(img, noise, dtype=cv2.CV_8U)    # saturating, rounded conversion
        else:
            out = _camera_response(cv2.add(img, noise), settings.gamma)
    elif settings.gamma == 1:
        out = cv2.convertScaleAbs(np.maximum(img, 0))
    else:
        out = _camera_response(img, settings.gamma)
    return _jpeg(out, settings.jpeg_quality) if settings.jpeg_quality else out


def _camera_response(light: np.ndarray, gamma: float) -> np.ndarray:
    """float32 light [0..255] -> uint8 255·(light/255)^(1/gamma), clipped and rounded."""
    v = np.clip(light, 0, 255, out=light) / np.float32(255)
    return cv2.convertScaleAbs(np.power(v, np.float32(1 / gamma)), alpha=255.0)


def _jpeg(image: np.ndarray, quality: int) -> np.ndarray:
    """The image after JPEG compression at ``quality`` and decoding (grey)."""
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise InputError("JPEG encoding of a rendered image failed")
    return cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)


def _ray_occluded(samples_cam: np.ndarray, occluders: list[_Face]) -> bool:
    """True if a segment camera -> sample point crosses any of the convex ``occluders`` faces (cam)."""
    z_max = samples_cam[:, 2].max()
    ray = samples_cam[:, :2] / samples_cam[:, 2:]
    ray_lo, ray_hi = ray.min(axis=0), ray.max(axis=0)
    for face in occluders:
        poly = face.polygon_cam
        if poly[:, 2].min() >= z_max:
            continue  # entirely behind the samples
        if poly[:, 2].min() > 0:
            dirs = poly[:, :2] / poly[:, 2:]
            if np.any(dirs.max(axis=0) < ray_lo) or np.any(dirs.min(axis=0) > ray_hi):
                continue  # does not cover the samples' directions
        n = face.normal_cam
        denom = samples_cam @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (poly[0] @ n) / denom          # the ray s * p meets the face's plane at this s
        hit = (s > 1e-9) & (s < 1 - 1e-9)
        if not hit.any():
            continue
        q = samples_cam[hit] * s[hit, None]
        inward = _cross(n[None], np.roll(poly, -1, axis=0) - poly)  # (E, 3), points into the polygon
        side = np.einsum("ek,mek->me", inward, q[:, None, :] - poly[None])
        if np.any(np.all(side >= -1e-12, axis=1)):
            return True
    return False


def _marker_status(camera: Camera, corners_cam: np.ndarray, normal_cam: np.ndarray, occluders: list[_Face],
                   settings: RenderSettings, info: RenderInfo, marker_id: int, n_cells: int) -> bool:
    """Fill ``info`` for one marker; True when the detector should find it."""
    if corners_cam[:, 2].min() <= _NEAR_M:
        info.status[marker_id] = "behind-camera"
        info.view_angle_rad[marker_id] = float("nan")
        return False
    centre = corners_cam.mean(axis=0)
    angle = float(np.arccos(np.clip(-(normal_cam @ centre) / np.linalg.norm(centre), -1, 1)))
    info.view_angle_rad[marker_id] = angle
    px = camera.project(corners_cam)
    info.corners_px[marker_id] = px
    W, H, m = camera.width, camera.height, settings.border_margin_px
    if angle >= np.pi / 2:
        status = "back-facing"
    elif angle > settings.max_view_angle_rad:
        status = "oblique"
    elif np.any(px < m) or np.any(px[:, 0] > W - 1 - m) or np.any(px[:, 1] > H - 1 - m) or not _in_valid_region(
            camera, px, corners_cam):
        status = "out-of-image"
    elif np.linalg.norm(px - np.roll(px, -1, axis=0), axis=1).min() < settings.min_cell_px * n_cells:
        status = "too-small"
    else:
        g = np.linspace(0.0, 1.0, 5)
        a, b = np.meshgrid(g, g)
        # bilinear grid of samples over the marker quad, corners included
        samples = ((1 - a)[..., None] * (1 - b)[..., None] * corners_cam[0] + a[..., None] * (1 - b)[..., None]
                   * corners_cam[1] + a[..., None] * b[..., None] * corners_cam[2]
                   + (1 - a)[..., None] * b[..., None] * corners_cam[3]).reshape(-1, 3)
        status = "occluded" if _ray_occluded(samples, occluders) else "visible"
    info.status[marker_id] = status
    return status == "visible"


def _in_valid_region(camera: Camera, px: np.ndarray, corners_cam: np.ndarray) -> bool:
    """False if the distortion map has no (or another) preimage at these pixels (fold-over region)."""
    if camera.is_pinhole:
        return True
    map_u, map_v, _ = _undistort_maps(camera)
    ij = np.round(px).astype(int)
    u = np.stack([map_u[ij[:, 1], ij[:, 0]], map_v[ij[:, 1], ij[:, 0]]], axis=-1)
    return bool(np.abs(u - _pinhole(camera, corners_cam)).max() < 2.0)


def _blob_hits(mask: np.ndarray, px: np.ndarray) -> bool:
    """True if the quad ``px`` (4, 2) overlaps the blob mask."""
    x0, y0 = np.maximum(np.floor(px.min(axis=0)).astype(int) - 1, 0)
    x1, y1 = np.ceil(px.max(axis=0)).astype(int) + 2
    sub = mask[y0:y1, x0:x1]
    if not sub.any():
        return False
    quad = np.zeros_like(sub)
    cv2.fillConvexPoly(quad, np.round((px - [x0, y0]) * 16).astype(np.int32), 255, cv2.LINE_8, 4)
    return bool(np.any(quad & sub))


def _shades(faces: list[_Face], light_cam: np.ndarray, settings: RenderSettings) -> list[float]:
    if not settings.illumination or settings.shading <= 0:
        return [1.0] * len(faces)
    return [float(1 - settings.shading + settings.shading * max(0.0, f.normal_cam @ light_cam)) for f in faces]


def _cull_and_sort(faces: list[_Face]) -> list[_Face]:
    keep = [f for f in faces if f.polygon_cam[:, 2].min() > _NEAR_M and f.front_facing()]
    return sorted(keep, key=lambda f: -float(f.polygon_cam[:, 2].mean()))


# ---------------------------------------------------------------------------------------------------------
# Public renderers
# ---------------------------------------------------------------------------------------------------------


def _compose(camera: Camera, faces: list[_Face], rng: np.random.Generator, settings: RenderSettings):
    """Cull, sort and draw the faces, then blobs, illumination, blur and noise: (image, info, drawn, blobs)."""
    info = RenderInfo(light_dir_cam=_light_direction(rng))
    drawn = _cull_and_sort(faces)
    patch, bbox = _draw_faces(camera, drawn, _shades(drawn, info.light_dir_cam, settings), settings)
    radiance = np.full((camera.height, camera.width), round(settings.background_level), np.uint8)
    if patch is not None:
        radiance[bbox[1]:bbox[3], bbox[0]:bbox[2]] = patch
    blobs = _draw_blobs(radiance, bbox, rng, settings)
    return _finish(radiance, rng, settings), info, drawn, blobs


def render_marker_map(camera: Camera, marker_map: MarkerMap, T_cam_target: np.ndarray,
                      rng: np.random.Generator | int | None = None, settings: RenderSettings | None = None,
                      return_info: bool = False) -> Any:
    """Render a marker target seen by ``camera``.

    Args:
        camera: intrinsics and distortion (``Camera.project`` is the model rendered exactly).
        marker_map: the target; its ``faces`` (if any) are drawn too: marker faces white around the marker,
            bare faces grey. Without faces each marker sits on a white square 1.5x its size.
        T_cam_target: (4, 4) pose of the target in the camera frame [m].
        rng: numpy Generator or seed; the same seed gives the same image.
        settings: :class:`RenderSettings` (default: its defaults).
        return_info: also return a :class:`RenderInfo` (view angles and why markers are not visible).

    Returns:
        ``(image, visible)`` — uint8 (H, W) image and marker id -> (4, 2) true distorted corner pixels [px]
        of every marker the detector should find — or ``(image, visible, info)`` with ``return_info``.
    """
    settings = RenderSettings() if settings is None else settings
    rng = _as_rng(rng)
    T = _check_pose(T_cam_target, "T_cam_target")
    R, p = T[:3, :3], T[:3, 3]
    faces_t = target_faces(marker_map)
    faces, owner = [], {}
    for k, f in enumerate(faces_t):
        layers = []
        if f.marker_id is not None:
            corners = marker_map.corners_target([f.marker_id])[0] @ R.T + p
            layers.append((_marker_texture(marker_map.dictionary, f.marker_id), corners))
            owner[f.marker_id] = k
        level = settings.white_level if f.marker_id is not None else settings.face_level
        faces.append(_Face(f.polygon_target @ R.T + p, level, layers))
    # markers without a face of their own (a map whose faces do not cover every marker): white squares
    local = marker_corners_local(1.5 * marker_map.marker_length)[::-1]
    for i in marker_map.ids:
        if i not in owner:
            Tm = T @ marker_map.T_target_marker[i]
            corners = marker_map.corners_target([i])[0] @ R.T + p
            owner[i] = len(faces)
            faces.append(_Face(local @ Tm[:3, :3].T + Tm[:3, 3], settings.white_level,
                               [(_marker_texture(marker_map.dictionary, i), corners)]))
    image, info, drawn, blobs = _compose(camera, faces, rng, settings)

    visible: dict[int, np.ndarray] = {}
    n_cells = marker_bits(marker_map.dictionary) + 2
    for i in marker_map.ids:
        k = owner[i]
        corners = faces[k].layers[0][1]
        occluders = [f for j, f in enumerate(faces) if j != k]
        if _marker_status(camera, corners, faces[k].normal_cam, occluders, settings, info, i, n_cells):
            if settings.occlusion_blobs and _blob_hits(blobs, info.corners_px[i]):
                info.status[i] = "occluded-by-blob"
            else:
                visible[i] = info.corners_px[i]
    return (image, visible, info) if return_info else (image, visible)


def render_board(camera: Camera, board_spec: BoardSpec, T_cam_board: np.ndarray,
                 rng: np.random.Generator | int | None = None, settings: RenderSettings | None = None,
                 return_info: bool = False, surface: Callable[[np.ndarray], np.ndarray] | None = None) -> Any:
    """Render a chessboard, ChArUco or ArUco-grid board (printed on a white sheet with a margin of one square /
    gap).

    ``T_cam_board`` is the pose of OpenCV's board frame (fgcal.vision.boards: printed side towards -z).
    Returns ``(image, visible)`` with marker id -> (4, 2) true corner pixels [px] (none for a chessboard), or
    ``(image, visible, info)``; for chessboards and ChArUco boards ``info.board_corners_px`` holds the true
    pixel of every visible inner (saddle) corner (id = OpenCV's corner id, x fastest), for circle grids
    (:class:`~fgcal.vision.boards.CircleGridSpec`, dark dots warped in as exact perspective images of circles)
    the projection of every visible circle centre (not the centre of its ellipse: docs/targets.md).

    ``surface``: a sheet that is not flat — (N, 3) board-frame points of the flat sheet -> (N, 3) where they
    are. Every square is then warped onto its own 4 displaced corners and every marker onto its own, so saddle
    and marker corners are exactly the projections of their displaced points (:mod:`fgcal.sim.effects`; not
    for circle grids).
    """
    settings = RenderSettings() if settings is None else settings
    rng = _as_rng(rng)
    T = _check_pose(T_cam_board, "T_cam_board")
    R, p = T[:3, :3], T[:3, 3]
    if getattr(board_spec, "kind", "") == "circle-grid":
        if surface is not None:
            raise InputError("render_board: a circle grid is rendered flat (no surface: board non-flatness is not "
                             "simulated for circle grids)")
        return _render_circle_grid(camera, board_spec, R, p, rng, settings, return_info)
    chessboard = getattr(board_spec, "kind", "") == "chessboard"
    if chessboard:
        ids, marker_corners = np.zeros(0, int), np.zeros((0, 4, 3))
    else:
        ids, marker_corners = board_spec.marker_corners_board()
    has_squares = chessboard or isinstance(board_spec, CharucoBoardSpec)
    chess = _square_colours(board_spec, chessboard, marker_corners) if has_squares else None
    build = _flat_board_face if surface is None else partial(_bent_board_face, surface=surface)
    face, marker_cam = build(board_spec, R, p, settings, chess, ids, marker_corners)
    image, info, drawn, blobs = _compose(camera, [face], rng, settings)

    visible: dict[int, np.ndarray] = {}
    normal = face.normal_cam
    if not chessboard:
        n_cells = marker_bits(board_spec.dictionary) + 2
        for k, i in enumerate(ids):
            if _marker_status(camera, marker_cam[k], normal, [], settings, info, int(i), n_cells):
                if settings.occlusion_blobs and _blob_hits(blobs, info.corners_px[int(i)]):
                    info.status[int(i)] = "occluded-by-blob"
                else:
                    visible[int(i)] = info.corners_px[int(i)]
    if has_squares:
        pts = board_spec.corners_board()
        pts_cam = (pts if surface is None else surface(pts)) @ R.T + p
        _saddle_corners(camera, pts_cam, normal, settings, blobs, info)
    return (image, visible, info) if return_info else (image, visible)


#: most texels along a circle-grid texture's long side; texels per canvas pixel aimed at
_MAX_TEXTURE_PX, _TEXELS_PER_CANVAS_PX = 4096, 2.0


def _render_circle_grid(camera: Camera, spec: Any, R: np.ndarray, p: np.ndarray, rng: np.random.Generator,
                        settings: RenderSettings, return_info: bool) -> Any:
    """A circle grid on a white sheet (margin: one spacing): the dots as one texture, point-sampled at about
    two texels per supersampled canvas pixel (at most 4096 texels per side), so each dot's outline is the
    exact projected circle to ~1/8 px."""
    x0, y0, x1, y1 = spec.extent_m()
    m = spec.spacing
    sheet = np.array([[x0 - m, y0 - m, 0], [x0 - m, y1 + m, 0], [x1 + m, y1 + m, 0], [x1 + m, y0 - m, 0]])
    depth = max(float((sheet @ R.T + p)[:, 2].min()), _NEAR_M)
    ppm = min(_TEXELS_PER_CANVAS_PX * settings.supersample * max(camera.fx, camera.fy) / depth,
              _MAX_TEXTURE_PX / max(x1 - x0, y1 - y0))
    texture, (tx0, ty0, tx1, ty1) = spec.texture(ppm)
    rect = np.array([[tx0, ty0, 0], [tx1, ty0, 0], [tx1, ty1, 0], [tx0, ty1, 0]])
    face = _Face(sheet @ R.T + p, settings.white_level, [(texture, rect @ R.T + p)])
    image, info, _, blobs = _compose(camera, [face], rng, settings)
    _saddle_corners(camera, spec.corners_board() @ R.T + p, face.normal_cam, settings, blobs, info)
    visible: dict[int, np.ndarray] = {}
    return (image, visible, info) if return_info else (image, visible)


def _square_colours(board_spec: Any, chessboard: bool, marker_corners: np.ndarray) -> np.ndarray:
    """(squares_y, squares_x) uint8 0/255 square colours of a chessboard or ChArUco board."""
    s = board_spec.square_length
    r, c = np.mgrid[:board_spec.squares_y, :board_spec.squares_x]
    if chessboard:   # black top-left square (fgcal.vision.boards.chessboard_image)
        return np.where((r + c) % 2 == 0, 0, 255).astype(np.uint8)
    chess = np.zeros((board_spec.squares_y, board_spec.squares_x), np.uint8)   # ChArUco: markers in white squares
    centres = marker_corners.mean(axis=1)
    chess[(centres[:, 1] // s).astype(int), (centres[:, 0] // s).astype(int)] = 255
    return chess


def _sheet_margin(board_spec: Any, has_squares: bool) -> float:
    return board_spec.square_length if has_squares else board_spec.marker_separation


def _flat_board_face(board_spec: Any, R: np.ndarray, p: np.ndarray, settings: RenderSettings,
                     chess: np.ndarray | None, ids: np.ndarray, marker_corners: np.ndarray
                     ) -> tuple[_Face, list[np.ndarray]]:
    """The flat sheet as one face (the squares as one texture layer, then one layer per marker) and the
    markers' corners in the camera frame."""
    width, height = board_spec.size_m
    margin = _sheet_margin(board_spec, chess is not None)
    sheet = np.array([[-margin, -margin, 0], [-margin, height + margin, 0], [width + margin, height + margin, 0],
                      [width + margin, -margin, 0]])  # counter-clockwise about the printed side's normal (-z)
    layers = []
    if chess is not None:
        rect = np.array([[0, 0, 0], [width, 0, 0], [width, height, 0], [0, height, 0]])
        layers.append((chess, rect @ R.T + p))
    marker_cam = []
    for i, c in zip(ids, marker_corners, strict=True):
        marker_cam.append(c @ R.T + p)
        layers.append((_marker_texture(board_spec.dictionary, int(i)), marker_cam[-1]))
    return _Face(sheet @ R.T + p, settings.white_level, layers), marker_cam


_BLACK, _WHITE = np.zeros((1, 1), np.uint8), np.full((1, 1), 255, np.uint8)


def _bent_board_face(board_spec: Any, R: np.ndarray, p: np.ndarray, settings: RenderSettings,
                     chess: np.ndarray | None, ids: np.ndarray, marker_corners: np.ndarray,
                     surface: Callable[[np.ndarray], np.ndarray]) -> tuple[_Face, list[np.ndarray]]:
    """A sheet on a curved ``surface`` as one face: its outline through the displaced edge nodes, each square a
    1x1 texture layer on its 4 displaced corners (point-sampled warps partition the squares exactly: no fill
    overlaps a neighbour), then the markers on theirs. Returns the face and the markers' corners (camera)."""
    width, height = board_spec.size_m
    margin = _sheet_margin(board_spec, chess is not None)
    if chess is not None:
        sq = board_spec.square_length
        xs = np.r_[-margin, np.arange(board_spec.squares_x + 1) * sq, width + margin]
        ys = np.r_[-margin, np.arange(board_spec.squares_y + 1) * sq, height + margin]
    else:
        xs = np.unique(np.r_[-margin, marker_corners[:, :, 0].ravel(), width + margin])
        ys = np.unique(np.r_[-margin, marker_corners[:, :, 1].ravel(), height + margin])
    x0, x1, y0, y1 = xs[0], xs[-1], ys[0], ys[-1]
    outline = np.concatenate([np.column_stack([np.full(len(ys), x0), ys]),            # counter-clockwise about
                              np.column_stack([xs[1:], np.full(len(xs) - 1, y1)]),    # the printed side's normal
                              np.column_stack([np.full(len(ys) - 1, x1), ys[::-1][1:]]),
                              np.column_stack([xs[::-1][1:-1], np.full(len(xs) - 2, y0)])])
    to_cam = lambda pts: surface(pts) @ R.T + p   # noqa: E731
    layers = []
    if chess is not None:
        for r in range(board_spec.squares_y):
            for c in range(board_spec.squares_x):
                quad = np.array([[c, r, 0.0], [c + 1, r, 0.0], [c + 1, r + 1, 0.0], [c, r + 1, 0.0]]) * [sq, sq, 1]
                layers.append((_BLACK if chess[r, c] == 0 else _WHITE, to_cam(quad)))      # TL TR BR BL
    marker_cam = []
    for i, c in zip(ids, marker_corners, strict=True):
        marker_cam.append(to_cam(np.asarray(c, float)))
        layers.append((_marker_texture(board_spec.dictionary, int(i)), marker_cam[-1]))
    sheet = to_cam(np.column_stack([outline, np.zeros(len(outline))]))
    return _Face(sheet, settings.white_level, layers), marker_cam


def _saddle_corners(camera: Camera, pts_cam: np.ndarray, normal: np.ndarray, settings: RenderSettings,
                    blobs: np.ndarray, info: RenderInfo) -> None:
    """Fill ``info.board_corners_px`` with the true pixel of every visible inner corner (points in the camera)."""
    angle = np.arccos(np.clip(-(pts_cam @ normal) / np.linalg.norm(pts_cam, axis=1), -1, 1))
    if pts_cam[:, 2].min() > _NEAR_M and np.all(angle <= settings.max_view_angle_rad):
        px = camera.project(pts_cam)
        m = settings.border_margin_px
        inside = ((px[:, 0] >= m) & (px[:, 1] >= m) & (px[:, 0] <= camera.width - 1 - m)
                  & (px[:, 1] <= camera.height - 1 - m))
        inside[inside] &= unfolded(camera, px[inside], pts_cam[inside])
        for j in np.flatnonzero(inside):
            ij = np.round(px[j]).astype(int)
            if settings.occlusion_blobs and blobs[ij[1], ij[0]]:
                continue
            info.board_corners_px[int(j)] = px[j]
