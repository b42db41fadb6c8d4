"""A true lens beyond fgcal's camera model: OpenCV's rational (k4 k5 k6) and thin-prism (s1..s4) terms.

Simulation truth only (``unmodelled: {lens: ...}`` of a simulation config, docs/rendering.md): the dataset's
camera keeps fgcal's 5-coefficient model (:class:`fgcal.vision.camera.Camera`), the images and corners are made
with the lens below. Its projection is ``cv2.projectPoints`` with the full distortion vector, so the truth is
OpenCV's model exactly; the numpy forward model and its Jacobian (:func:`distort_full`) serve the renderer's
inverse map (:func:`undistort_full`) and are tested against ``cv2.projectPoints``.

OpenCV's formula (normalised coordinates x, y; r² = x² + y²)::

    x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶) + 2 p1 x y + p2 (r² + 2 x²) + s1 r² + s2 r⁴
    y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶) + p1 (r² + 2 y²) + 2 p2 x y + s3 r² + s4 r⁴

A decentred lens (``centre_offset_px``) distorts about a centre away from the principal point, which no OpenCV
model has: the normalised point is shifted by the offset, distorted by the formula above (``cv2.projectPoints``
with an identity camera matrix) and shifted back. The tilted-sensor terms (τx, τy, coefficients 13 and 14) are
not simulated and must be 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from fgcal.errors import InputError
from fgcal.vision.camera import Camera

#: names of OpenCV's distortion coefficients, in its order
DIST_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tau_x", "tau_y")
#: lengths of a distortion vector OpenCV accepts
DIST_SIZES = (4, 5, 8, 12, 14)


def full_distortion(dist: np.ndarray, where: str = "dist") -> np.ndarray:
    """OpenCV distortion coefficients (4, 5, 8, 12 or 14) as the 12 ``[k1 .. k6, s1 .. s4]`` (zeros filled);
    non-zero tilt terms are an InputError naming ``where``."""
    d = np.asarray(dist, float).ravel()
    if d.size not in DIST_SIZES or not np.all(np.isfinite(d)):
        raise InputError(f"{where}: expected 4, 5, 8, 12 or 14 finite distortion coefficients in OpenCV's order "
                         f"{list(DIST_NAMES)}, got {d.tolist()}")
    if d.size == 14 and np.any(d[12:] != 0):
        raise InputError(f"{where}: the tilted-sensor terms tau_x, tau_y are not simulated; give 12 coefficients")
    out = np.zeros(12)
    out[: min(12, d.size)] = d[:12]
    return out


def distort_full(x: np.ndarray, y: np.ndarray, dist: np.ndarray, jacobian: bool = False):
    """OpenCV's distortion of normalised coordinates with the 12 coefficients of :func:`full_distortion`.

    Returns ``(xd, yd)``, or with ``jacobian`` ``(xd, yd, (dxd_dx, dxd_dy, dyd_dx, dyd_dy))``.
    """
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = dist
    r2 = x * x + y * y
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    radial = num / den
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + r2 * (s1 + s2 * r2)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + r2 * (s3 + s4 * r2)
    if not jacobian:
        return xd, yd
    d_num = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    d_den = k4 + r2 * (2 * k5 + 3 * k6 * r2)
    d_radial = (d_num * den - num * d_den) / (den * den)          # d radial / d r²
    px = s1 + 2 * s2 * r2                                          # d prism_x / d r²
    py = s3 + 2 * s4 * r2
    a = radial + 2 * x * x * d_radial + 2 * p1 * y + 6 * p2 * x + 2 * x * px
    b = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y + 2 * y * px
    c = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y + 2 * x * py
    d = radial + 2 * y * y * d_radial + 6 * p1 * y + 2 * p2 * x + 2 * y * py
    return xd, yd, (a, b, c, d)


def undistort_full(dist: np.ndarray, xd: np.ndarray, yd: np.ndarray, iterations: int = 40
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Newton inversion of :func:`distort_full`: distorted normalised (xd, yd) -> (x, y, det(Jacobian)).

    Where Newton does not converge the returned point does not reproduce (xd, yd); callers check the residual.
    """
    x, y = np.array(xd, float), np.array(yd, float)
    det = np.ones_like(x)
    for _ in range(iterations):
        fx, fy, (a, b, c, d) = distort_full(x, y, dist, jacobian=True)
        fx, fy = fx - xd, fy - yd
        det = a * d - b * c
        safe = np.where(np.abs(det) > 1e-12, det, 1e-12)
        x -= np.clip((d * fx - b * fy) / safe, -0.5, 0.5)
        y -= np.clip((a * fy - c * fx) / safe, -0.5, 0.5)
        if max(np.abs(fx).max(initial=0.0), np.abs(fy).max(initial=0.0)) < 1e-13:
            break
    return x, y, det


@dataclass(frozen=True)
class TrueLens:
    """A camera whose lens has OpenCV terms beyond k1 k2 p1 p2 k3 (the simulation's truth).

    Duck-types :class:`fgcal.vision.camera.Camera` for the simulator and the renderer (``width``, ``height``,
    ``fx`` .. ``cy``, ``dist``, ``model``, ``is_pinhole``, ``K``, ``project``, ``pixels_from_normalized``,
    ``normalized_from_pixels``); ``dist`` is the (12,) vector of :func:`full_distortion`;
    ``centre_offset_px``: (2,) the distortion centre minus the principal point [px] (a decentred lens).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: np.ndarray = field(default_factory=lambda: np.zeros(12))
    centre_offset_px: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "dist", full_distortion(self.dist, "lens.dist"))
        off = np.asarray(self.centre_offset_px, float).ravel()
        if off.shape != (2,) or not np.all(np.isfinite(off)):
            raise InputError(f"lens.centre_offset_px: expected 2 finite numbers [px], got {off.tolist()}")
        object.__setattr__(self, "centre_offset_px", (float(off[0]), float(off[1])))
        if not (self.fx > 0 and self.fy > 0 and self.width > 0 and self.height > 0):
            raise InputError(f"lens: size and focal lengths must be > 0, got {self.width}x{self.height}, "
                             f"fx {self.fx}, fy {self.fy}")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    #: names the lens in the renderer's map cache (not one of fgcal's camera models)
    model = "opencv-full-simulated"

    @property
    def is_pinhole(self) -> bool:
        """True without any distortion (a decentring of no distortion is none)."""
        return not np.any(self.dist)

    def pixels_from_normalized(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) normalised pinhole coordinates -> (..., 2) pixels [px] by the numpy model (equal to
        :meth:`project` to 1e-9 px, tested; ~10x faster on a whole image: the renderer's map check)."""
        p = np.asarray(xy, float)
        xd, yd = self.distort_normalized(p[..., 0], p[..., 1])
        return np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=-1)

    def normalized_from_pixels(self, points_px: np.ndarray, guess: np.ndarray | None = None
                               ) -> tuple[np.ndarray, np.ndarray]:
        """(..., 2) pixels -> (..., 2) normalised pinhole coordinates and (...,) ``ok`` (Newton from the distorted
        point converged with a locally invertible lens); ``guess`` is not used (the interface of Camera's)."""
        p = np.asarray(points_px, float)
        xd, yd = (p[..., 0] - self.cx) / self.fx, (p[..., 1] - self.cy) / self.fy
        x, y, det = self.undistort_normalized(xd, yd)
        back_x, back_y = self.distort_normalized(x, y)
        ok = (det > 0) & (np.hypot(back_x - xd, back_y - yd) < 1e-10)
        return np.stack([x, y], axis=-1), ok

    @property
    def _centre(self) -> np.ndarray:
        """The distortion centre's offset in normalised coordinates."""
        return np.array([self.centre_offset_px[0] / self.fx, self.centre_offset_px[1] / self.fy])

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """(..., 3) points in the camera frame [m] -> (..., 2) pixels [px] by ``cv2.projectPoints`` with the full
        distortion vector (about the decentred centre); points with z <= 0 give NaN (as :meth:`Camera.project`)."""
        p = np.asarray(points_cam, dtype=float)
        flat = p.reshape(-1, 3)
        out = np.full((len(flat), 2), np.nan)
        front = flat[:, 2] > 0
        if front.any():
            c = self._centre
            q = np.column_stack([flat[front, :2] / flat[front, 2:] - c, np.ones(int(front.sum()))])
            xd, _ = cv2.projectPoints(q.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), np.eye(3), self.dist)
            out[front] = (xd.reshape(-1, 2) + c) * [self.fx, self.fy] + [self.cx, self.cy]
        return out.reshape(p.shape[:-1] + (2,))

    def distort_normalized(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The lens on normalised coordinates in numpy (:func:`distort_full` about the decentred centre)."""
        cx, cy = self._centre
        xd, yd = distort_full(x - cx, y - cy, self.dist)
        return xd + cx, yd + cy

    def undistort_normalized(self, xd: np.ndarray, yd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Inverse of :meth:`distort_normalized`: (x, y, det(Jacobian)) by :func:`undistort_full`."""
        cx, cy = self._centre
        x, y, det = undistort_full(self.dist, xd - cx, yd - cy)
        return x + cx, y + cy, det

    def to_dict(self) -> dict:
        """The lens as a mapping (truth.yaml ``unmodelled.lens``): camera keys + the 12 coefficients."""
        return {"width": int(self.width), "height": int(self.height), "fx": float(self.fx), "fy": float(self.fy),
                "cx": float(self.cx), "cy": float(self.cy), "dist": [float(v) for v in self.dist],
                "centre_offset_px": list(self.centre_offset_px)}


@dataclass(frozen=True)
class LensFit:
    """The 5-coefficient camera closest to a :class:`TrueLens` and what it leaves unmodelled.

    Attributes:
        camera: fgcal's camera (fx, fy, cx, cy, k1 k2 p1 p2 k3) fitted to the lens over the image.
        rms_px, max_px: residual of that fit over the grid of image points [px] (the unmodelled part).
    """

    camera: Camera
    rms_px: float
    max_px: float


def fit_camera_model(lens: TrueLens, grid: tuple[int, int] = (33, 19), margin_px: float = 5.0) -> LensFit:
    """Least-squares 5-coefficient camera reproducing ``lens`` on a ``grid`` of pixels over the image.

    Each grid pixel is back-projected through the lens (its ray), the camera's fx fy cx cy k1 k2 p1 p2 k3 fitted
    so that it projects every ray to its pixel: what a careful OpenCV calibration with the default model reaches
    on views that fill the image. Raises InputError if the lens folds over inside the image.
    """
    from scipy.optimize import least_squares

    u, v = np.meshgrid(np.linspace(margin_px, lens.width - 1 - margin_px, grid[0]),
                       np.linspace(margin_px, lens.height - 1 - margin_px, grid[1]))
    x, y, det = lens.undistort_normalized((u.ravel() - lens.cx) / lens.fx, (v.ravel() - lens.cy) / lens.fy)
    rays = np.column_stack([x, y, np.ones_like(x)])
    target = np.column_stack([u.ravel(), v.ravel()])
    if np.abs(lens.project(rays) - target).max() > 1e-6 or np.any(det <= 0):
        raise InputError("lens: the distortion folds over or cannot be inverted inside the image; use smaller terms")

    def camera(p: np.ndarray) -> Camera:
        return Camera(lens.width, lens.height, p[0], p[1], p[2], p[3], p[4:9])

    def residual(p: np.ndarray) -> np.ndarray:
        return (camera(p).project(rays) - target).ravel()

    p0 = np.r_[lens.fx, lens.fy, lens.cx, lens.cy, lens.dist[:5]]
    sol = least_squares(residual, p0, x_scale=np.r_[[lens.fx] * 4, [0.1] * 5], xtol=1e-14, ftol=1e-14, gtol=1e-14)
    r = sol.fun.reshape(-1, 2)
    err = np.linalg.norm(r, axis=1)
    return LensFit(camera(sol.x), float(np.sqrt(np.mean(err**2))), float(err.max()))
