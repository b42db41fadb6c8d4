"""The camera models of fgcal: one pinhole camera (fx, fy, cx, cy, no skew) with one of three lens models,
vectorised in numpy — projection, its Jacobians, undistortion — the one implementation every layer uses.

========================  ==========================================  ===================  =====================
model (``Camera.model``)  coefficients (``Camera.dist``, this order)  OpenCV               ROS ``distortion_model``
========================  ==========================================  ===================  =====================
``pinhole-radtan``        k1 k2 p1 p2 k3                              calibrateCamera      plumb_bob
``rational``              k1 k2 p1 p2 k3 k4 k5 k6                     CALIB_RATIONAL_MODEL rational_polynomial
``fisheye``               k1 k2 k3 k4 (equidistant, Kannala-Brandt)   cv2.fisheye          equidistant
========================  ==========================================  ===================  =====================

With normalised pinhole coordinates (x, y) = (X/Z, Y/Z), r² = x² + y²:

* ``pinhole-radtan`` (Brown–Conrady): ``x_d = x·(1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2x²)``, y alike;
* ``rational``: the radial factor is ``(1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)``;
* ``fisheye``: ``θ = atan(r)``, ``θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)``, ``x_d = (θ_d / r) x`` (OpenCV's
  ``cv2.fisheye`` with skew α = 0; points must be in front of the camera, z > 0).

Pixels: ``u = fx x_d + cx``, ``v = fy y_d + cy`` (OpenCV's convention, integer coordinates at pixel centres).
gtsam's ``Cal3DS2`` has no k3 and a free skew: fgcal's factors project with this module (k3 and the other
models included, s = 0). A non-zero ``skew``, OpenCV's thin-prism / tilted terms and other lens models
(omnidirectional, double sphere) are errors naming the key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fgcal import validate
from fgcal.errors import FgcalError, InputError

#: largest image side a camera file may declare [px]
MAX_IMAGE_SIDE_PX = 100_000

RADTAN, RATIONAL, FISHEYE = "pinhole-radtan", "rational", "fisheye"


@dataclass(frozen=True)
class LensModel:
    """One lens model: its name, its coefficients (OpenCV's order) and its names elsewhere."""

    name: str
    coefficients: tuple[str, ...]
    ros_name: str            # ROS camera_info distortion_model
    description: str

    @property
    def n_coefficients(self) -> int:
        return len(self.coefficients)

    @property
    def intrinsics_names(self) -> tuple[str, ...]:
        """Names of the intrinsics vector ``[fx, fy, cx, cy, *coefficients]``."""
        return ("fx", "fy", "cx", "cy", *self.coefficients)


LENS_MODELS: dict[str, LensModel] = {
    RADTAN: LensModel(RADTAN, ("k1", "k2", "p1", "p2", "k3"), "plumb_bob",
                      "pinhole + Brown-Conrady k1 k2 p1 p2 k3 (OpenCV's default)"),
    RATIONAL: LensModel(RATIONAL, ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"), "rational_polynomial",
                        "pinhole + OpenCV's rational model k1..k6, p1 p2 (CALIB_RATIONAL_MODEL)"),
    FISHEYE: LensModel(FISHEYE, ("k1", "k2", "k3", "k4"), "equidistant",
                       "equidistant fisheye k1..k4 (cv2.fisheye, Kalibr's pinhole-equi)"),
}
#: the lens model names (``--camera-model``, dataset.yaml ``camera.model``)
CAMERA_MODELS = tuple(LENS_MODELS)
#: other names of the three models (dataset.yaml ``camera.model``, ROS / Kalibr files)
MODEL_ALIASES = {"pinhole": RADTAN, "plumb_bob": RADTAN, "radtan": RADTAN, "brown_conrady": RADTAN, "brown": RADTAN,
                 "opencv": RADTAN, "rational_polynomial": RATIONAL, "equidistant": FISHEYE, "pinhole-equi": FISHEYE,
                 **{m: m for m in LENS_MODELS}}
#: models people use that fgcal does not implement, with what they are
UNSUPPORTED_MODELS = {"kannala_brandt": "Kannala-Brandt (if it is the 4-coefficient form, that is model: fisheye)",
                      "omni": "omnidirectional (Mei)", "double_sphere": "double-sphere fisheye",
                      "eucm": "extended unified camera model", "fov": "field-of-view (ATAN) model"}
#: names of OpenCV's distortion coefficients in its 14-vector
_OPENCV_COEFFS = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tau_x", "tau_y")
_CAMERA_KEYS = ("width", "height", "fx", "fy", "cx", "cy", "dist", "skew", "model")
_FISHEYE_SERIES_R = 1e-3     # below this r the fisheye factor θ_d / r is evaluated by its Taylor series
_OPENCV_UNDISTORT_CRITERIA = (3, 30, 1e-12)    # cv2.TERM_CRITERIA_COUNT + EPS: the start of the Newton inversion


def lens_model(name: str, where: str = "camera model", error: type[FgcalError] = InputError) -> LensModel:
    """The :class:`LensModel` of a model name or alias (:data:`MODEL_ALIASES`); ``error`` names the others."""
    key = str(name).strip().lower()
    if key in MODEL_ALIASES:
        return LENS_MODELS[MODEL_ALIASES[key]]
    if key in UNSUPPORTED_MODELS:
        raise error(f"{where}: {name!r} ({UNSUPPORTED_MODELS[key]}) is not supported; fgcal's camera models are "
                    f"{', '.join(CAMERA_MODELS)} (docs/vision.md)")
    aliases = ", ".join(sorted(set(MODEL_ALIASES) - set(CAMERA_MODELS)))
    raise error(f"{where}: expected one of {list(CAMERA_MODELS)} (or {aliases}), got {validate.show(name)}")


# ---------------------------------------------------------------------------------------------------------
# The three lens models on normalised coordinates: distorted coordinates and their Jacobians
# ---------------------------------------------------------------------------------------------------------
def distort_normalized(x: np.ndarray, y: np.ndarray, dist: np.ndarray, model: str = RADTAN
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Normalised pinhole coordinates (x, y) -> distorted normalised coordinates of ``model``."""
    xd, yd, _, _ = distortion(np.asarray(x, float), np.asarray(y, float), dist, model, jacobians=False)
    return xd, yd


def distortion(x: np.ndarray, y: np.ndarray, dist: np.ndarray, model: str = RADTAN, jacobians: bool = True,
               coefficients: bool = True, split: bool = False):
    """Distorted normalised coordinates (xd, yd) of ``model`` and, with ``jacobians``, ``d(xd, yd)/d(x, y)``
    (..., 2, 2) and (if ``coefficients``, else None) ``d(xd, yd)/d coefficients`` (..., 2, n); else None, None.
    ``split``: the point Jacobian as its four entries (d xd/dx, d xd/dy, d yd/dx, d yd/dy), each a contiguous
    array of x's shape (the same values)."""
    if model == FISHEYE:
        return _fisheye(x, y, np.asarray(dist, float), jacobians, coefficients, split)
    if model in (RADTAN, RATIONAL):
        return _radtan_rational(x, y, np.asarray(dist, float), model == RATIONAL, jacobians, coefficients, split)
    raise InputError(f"camera model must be one of {CAMERA_MODELS}, got {model!r}")


def _point_jacobian(j00: np.ndarray, j01: np.ndarray, j10: np.ndarray, j11: np.ndarray, split: bool):
    """The (..., 2, 2) Jacobian of its entries, or (``split``) the entries themselves."""
    if split:
        return j00, j01, j10, j11
    J = np.empty((*np.shape(j00), 2, 2))
    J[..., 0, 0], J[..., 0, 1], J[..., 1, 0], J[..., 1, 1] = j00, j01, j10, j11
    return J


def _radtan_rational(x: np.ndarray, y: np.ndarray, d: np.ndarray, rational: bool, jacobians: bool,
                     coefficients: bool, split: bool = False):
    k1, k2, p1, p2, k3 = d[:5]
    r2 = x * x + y * y
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    if rational:
        k4, k5, k6 = d[5:8]
        den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        radial = num / den
    else:
        radial = num
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    if not jacobians:
        return xd, yd, None, None
    d_num = k1 + r2 * (2 * k2 + 3 * k3 * r2)                     # d num / d r2
    if rational:
        d_den = k4 + r2 * (2 * k5 + 3 * k6 * r2)
        d_radial = (d_num * den - num * d_den) / (den * den)
    else:
        d_radial = d_num
    j01 = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y
    J = _point_jacobian(radial + 2 * x * x * d_radial + 2 * p1 * y + 6 * p2 * x, j01, j01,
                        radial + 2 * y * y * d_radial + 6 * p1 * y + 2 * p2 * x, split)
    if not coefficients:
        return xd, yd, J, None
    C = np.empty((*np.shape(x), 2, 8 if rational else 5))
    r4 = r2 * r2
    inv_den = 1.0 / den if rational else 1.0
    for col, rk in ((0, r2), (1, r4), (4, r4 * r2)):
        C[..., 0, col], C[..., 1, col] = x * rk * inv_den, y * rk * inv_den
    C[..., 0, 2], C[..., 1, 2] = 2 * x * y, r2 + 2 * y * y
    C[..., 0, 3], C[..., 1, 3] = r2 + 2 * x * x, 2 * x * y
    if rational:
        for col, rk in ((5, r2), (6, r4), (7, r4 * r2)):
            g = -radial * rk * inv_den
            C[..., 0, col], C[..., 1, col] = x * g, y * g
    return xd, yd, J, C


def _fisheye(x: np.ndarray, y: np.ndarray, d: np.ndarray, jacobians: bool, coefficients: bool, split: bool = False):
    k1, k2, k3, k4 = d[:4]
    r = np.hypot(x, y)
    small = r < _FISHEYE_SERIES_R
    r_safe = np.where(small, 1.0, r)
    th = np.arctan(r)
    t2 = th * th
    poly = 1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))
    # scale = θ_d / r, with its Taylor series 1 + (k1 - 1/3) r² + (1/5 - k1 + k2) r⁴ near the axis
    series = 1 + (k1 - 1.0 / 3.0) * r * r + (0.2 - k1 + k2) * r ** 4
    th_over_r = np.where(small, 1 - r * r / 3.0, th / r_safe)
    scale = np.where(small, series, th_over_r * poly)
    xd, yd = scale * x, scale * y
    if not jacobians:
        return xd, yd, None, None
    d_thd = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))   # d θ_d / d θ
    # g = (d scale / d r) / r
    exact = (d_thd / (1 + r * r) * r - th * poly) / (r_safe ** 3)
    g = np.where(small, 2 * (k1 - 1.0 / 3.0) + 4 * (0.2 - k1 + k2) * r * r, exact)
    j01 = g * x * y
    J = _point_jacobian(scale + g * x * x, j01, j01, scale + g * y * y, split)
    if not coefficients:
        return xd, yd, J, None
    C = np.empty((*np.shape(x), 2, 4))
    tp = th_over_r * t2                                              # θ³ / r
    for col in range(4):
        C[..., 0, col], C[..., 1, col] = x * tp, y * tp
        tp = tp * t2
    return xd, yd, J, C


def project_points(points_cam: np.ndarray, intrinsics: np.ndarray, model: str = RADTAN, jacobians: bool = False):
    """Project (k, 3) camera-frame points [m] with the intrinsics vector ``[fx, fy, cx, cy, *coefficients]``
    of ``model`` to (k, 2) pixels [px]; with ``jacobians`` also ``uv_D_point`` (k, 2, 3) and ``uv_D_intr``
    (k, 2, 4 + n). Points must have z > 0 (the caller filters them)."""
    P = np.asarray(points_cam, dtype=float)
    intr = np.asarray(intrinsics, float)
    n = LENS_MODELS[model].n_coefficients if model in LENS_MODELS else -1
    if intr.shape != (4 + n,):
        raise InputError(f"intrinsics of a {model} camera need {4 + n} values [fx, fy, cx, cy, "
                         f"{', '.join(LENS_MODELS[model].coefficients) if n >= 0 else '...'}], got {intr.shape}")
    fx, fy, cx, cy = intr[:4]
    inv_z = 1.0 / P[:, 2]
    x, y = P[:, 0] * inv_z, P[:, 1] * inv_z
    xd, yd, J, C = distortion(x, y, intr[4:], model, jacobians)
    uv = np.stack([fx * xd + cx, fy * yd + cy], axis=1)
    if not jacobians:
        return uv
    k = len(P)
    f = np.array([fx, fy])[None, :, None]
    dxy_dP = np.zeros((k, 2, 3))
    dxy_dP[:, 0, 0] = inv_z
    dxy_dP[:, 0, 2] = -x * inv_z
    dxy_dP[:, 1, 1] = inv_z
    dxy_dP[:, 1, 2] = -y * inv_z
    uv_D_point = (f * J) @ dxy_dP
    uv_D_intr = np.zeros((k, 2, 4 + n))
    uv_D_intr[:, 0, 0] = xd
    uv_D_intr[:, 1, 1] = yd
    uv_D_intr[:, 0, 2] = 1.0
    uv_D_intr[:, 1, 3] = 1.0
    uv_D_intr[:, :, 4:] = f * C
    return uv, uv_D_point, uv_D_intr


def undistort_normalized(xd: np.ndarray, yd: np.ndarray, dist: np.ndarray, model: str = RADTAN,
                         guess: tuple[np.ndarray, np.ndarray] | None = None, iterations: int = 30,
                         tol: float = 1e-13) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Invert :func:`distortion`: distorted normalised (xd, yd) -> (x, y) and ``ok`` (converged to ``tol`` with
    a locally invertible model: det > 0; fisheye: θ < 90° on the rising part of θ_d(θ)).

    Newton's method from ``guess`` (default: the distorted coordinates themselves; a close guess, e.g. a
    neighbouring point's solution, converges in 2–3 steps). Steps are clipped to 0.5 (normalised units).
    """
    xd, yd = np.asarray(xd, float), np.asarray(yd, float)
    if model == FISHEYE:
        return _undistort_fisheye(xd, yd, np.asarray(dist, float), guess, iterations, tol)
    x, y = (xd.copy(), yd.copy()) if guess is None else (np.array(guess[0], float), np.array(guess[1], float))
    det = np.ones_like(x)
    fx = fy = np.zeros_like(x)
    for _ in range(int(iterations)):
        px, py, J, _ = distortion(x, y, dist, model, jacobians=True, coefficients=False)
        fx, fy = px - xd, py - yd
        a, b, c, d = J[..., 0, 0], J[..., 0, 1], J[..., 1, 0], J[..., 1, 1]
        det = a * d - b * c
        active = (np.abs(fx) >= tol) | (np.abs(fy) >= tol)   # per point: a point's result never depends on others'
        if not active.any():
            break
        safe = np.where(np.abs(det) > 1e-12, det, 1e-12)
        dx = np.clip((d * fx - b * fy) / safe, -0.5, 0.5)
        dy = np.clip((a * fy - c * fx) / safe, -0.5, 0.5)
        x, y = np.where(active, x - dx, x), np.where(active, y - dy, y)
    px, py, _, _ = distortion(x, y, dist, model, jacobians=False)
    ok = (np.abs(px - xd) < max(tol, 1e-9)) & (np.abs(py - yd) < max(tol, 1e-9)) & (det > 0)
    return x, y, ok


def _undistort_fisheye(xd: np.ndarray, yd: np.ndarray, d: np.ndarray, guess: tuple[np.ndarray, np.ndarray] | None,
                       iterations: int, tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fisheye inversion is radial: solve θ_d(θ) = r_d for θ (Newton, 1-D), then r = tan θ."""
    k1, k2, k3, k4 = d[:4]
    rd = np.hypot(xd, yd)
    if guess is None:
        th = np.minimum(rd, 1.5)
    else:
        th = np.arctan(np.hypot(np.asarray(guess[0], float), np.asarray(guess[1], float)))
    slope = np.ones_like(th)
    for _ in range(int(iterations)):
        t2 = th * th
        f = th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - rd
        slope = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
        active = np.abs(f) >= tol                              # per point, as in undistort_normalized
        if not active.any():
            break
        th = np.where(active, np.clip(th - np.clip(f / np.where(np.abs(slope) > 1e-12, slope, 1e-12), -0.2, 0.2),
                                      0.0, np.pi / 2), th)
    t2 = th * th
    res = th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - rd
    ok = (np.abs(res) < max(tol, 1e-9)) & (slope > 0) & (th < np.pi / 2 - 1e-6)
    r = np.tan(np.minimum(th, np.pi / 2 - 1e-6))
    small = rd < 1e-12
    s = np.where(small, 1.0, r / np.where(small, 1.0, rd))
    return xd * s, yd * s, ok


# ---------------------------------------------------------------------------------------------------------
# The camera
# ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Camera:
    """Intrinsics of one camera in the OpenCV optical frame (x right, y down, z forward).

    Attributes:
        width, height: image size [px].
        fx, fy: focal lengths [px]; cx, cy: principal point [px].
        dist: the lens model's coefficients in OpenCV's order (``pinhole-radtan``: (5,) ``[k1, k2, p1, p2, k3]``;
            ``rational``: (8,) ``[k1, k2, p1, p2, k3, k4, k5, k6]``; ``fisheye``: (4,) ``[k1, k2, k3, k4]``); fewer
            values are padded with zeros.
        model: the lens model, one of :data:`CAMERA_MODELS` (module docstring).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    model: str = RADTAN

    def __post_init__(self) -> None:
        if self.model not in LENS_MODELS:
            raise InputError(f"camera model must be one of {CAMERA_MODELS}, got {self.model!r}")
        lens = LENS_MODELS[self.model]
        n = lens.n_coefficients
        dist = np.zeros(n)
        d = np.asarray(self.dist, dtype=float).ravel()
        if d.size > n or not np.all(np.isfinite(d)):
            raise InputError(f"camera dist ({self.model}) must be up to {n} finite numbers "
                             f"[{', '.join(lens.coefficients)}], got {d.tolist()}")
        dist[: d.size] = d
        object.__setattr__(self, "dist", dist)
        for name in ("fx", "fy"):
            if not float(getattr(self, name)) > 0:
                raise InputError(f"camera {name} must be > 0 [px], got {getattr(self, name)}")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise InputError(f"camera size must be positive, got {self.width}x{self.height}")

    @property
    def lens(self) -> LensModel:
        return LENS_MODELS[self.model]

    @property
    def K(self) -> np.ndarray:
        """(3, 3) camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def is_pinhole(self) -> bool:
        """True when pixels are an affine map of (X/Z, Y/Z): no lens distortion at all (a fisheye never is)."""
        return self.model != FISHEYE and not np.any(self.dist)

    @property
    def intrinsics(self) -> np.ndarray:
        """(4 + n,) ``[fx, fy, cx, cy, *dist]``, the order of ``self.lens.intrinsics_names``."""
        return np.array([self.fx, self.fy, self.cx, self.cy, *self.dist], dtype=float)

    @classmethod
    def from_intrinsics(cls, intrinsics: np.ndarray, width: int, height: int, model: str = RADTAN) -> Camera:
        """Inverse of :attr:`intrinsics`."""
        v = np.asarray(intrinsics, float).ravel()
        return cls(width, height, float(v[0]), float(v[1]), float(v[2]), float(v[3]), v[4:], model)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """(..., 3) points in the camera frame [m] -> (..., 2) distorted pixel coordinates [px].

        Points must be in front of the camera (z > 0); behind-camera points give NaN.
        """
        p = np.asarray(points_cam, dtype=float)
        z = np.where(p[..., 2] > 0, p[..., 2], np.nan)
        xd, yd = distort_normalized(p[..., 0] / z, p[..., 1] / z, self.dist, self.model)
        return np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=-1)

    def project_jacobian(self, points_cam: np.ndarray) -> np.ndarray:
        """(..., 2, 3) Jacobian of :meth:`project` at (..., 3) points [px/m]."""
        p = np.asarray(points_cam, float)
        _, J, _ = project_points(p.reshape(-1, 3), self.intrinsics, self.model, jacobians=True)
        return J.reshape(*p.shape[:-1], 2, 3)

    def pixels_from_normalized(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) normalised pinhole coordinates (X/Z, Y/Z) -> (..., 2) image pixels [px]."""
        p = np.asarray(xy, float)
        xd, yd = distort_normalized(p[..., 0], p[..., 1], self.dist, self.model)
        return np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=-1)

    def normalized_from_pixels(self, points_px: np.ndarray, guess: np.ndarray | None = None
                               ) -> tuple[np.ndarray, np.ndarray]:
        """(..., 2) image pixels -> (..., 2) normalised pinhole coordinates and (...,) ``ok`` (the inversion
        converged, :func:`undistort_normalized`); ``guess`` (..., 2): normalised start values."""
        p = np.asarray(points_px, float)
        xd, yd = (p[..., 0] - self.cx) / self.fx, (p[..., 1] - self.cy) / self.fy
        if self.is_pinhole:
            return np.stack([xd, yd], axis=-1), np.ones(xd.shape, bool)
        if guess is None and self.model != FISHEYE and p.size:
            # OpenCV's own iteration of the same model (C, one call) as the start: Newton then confirms it in a step
            import cv2

            if hasattr(cv2, "undistortPointsIter"):   # OpenCV 4.x (5.x moved the criteria into undistortPoints)
                guess = cv2.undistortPointsIter(p.reshape(-1, 1, 2), self.K, self.dist, None, None,
                                                _OPENCV_UNDISTORT_CRITERIA).reshape(p.shape)
            else:
                guess = cv2.undistortPoints(p.reshape(-1, 1, 2), self.K, self.dist, None, None, None,
                                            _OPENCV_UNDISTORT_CRITERIA).reshape(p.shape)
        g = None if guess is None else (np.asarray(guess)[..., 0], np.asarray(guess)[..., 1])
        x, y, ok = undistort_normalized(xd, yd, self.dist, self.model, g)
        return np.stack([x, y], axis=-1), ok

    def pinhole_from_pixels(self, points_px: np.ndarray, guess_px: np.ndarray | None = None) -> np.ndarray:
        """(..., 2) image pixels -> undistorted pinhole pixels [px] (the same K, no lens distortion);
        ``guess_px``: undistorted start values [px] (a close one makes it a few Newton steps)."""
        g = None if guess_px is None else self._normalize(np.asarray(guess_px, float))
        xy, _ = self.normalized_from_pixels(points_px, g)
        return self._denormalize(xy)

    def pixels_from_pinhole(self, points_px: np.ndarray) -> np.ndarray:
        """(..., 2) undistorted pinhole pixels [px] -> image pixels [px] (inverse of :meth:`pinhole_from_pixels`)."""
        p = np.asarray(points_px, float)
        if self.is_pinhole:
            return p.copy()
        return self.pixels_from_normalized(self._normalize(p))

    def pixels_from_pinhole_xy(self, u: np.ndarray, v: np.ndarray, jacobian: bool = False):
        """:meth:`pixels_from_pinhole` on separate coordinate arrays [px] (no stacking: the edge refinement's hot
        path); with ``jacobian`` also the 2x2 pixel Jacobian ``d(image)/d(pinhole)`` as four arrays (a, b, c, d) =
        (du/du', du/dv', dv/du', dv/dv')."""
        x, y = (u - self.cx) / self.fx, (v - self.cy) / self.fy
        xd, yd, J, _ = distortion(x, y, self.dist, self.model, jacobians=jacobian, coefficients=False, split=True)
        ud, vd = self.fx * xd + self.cx, self.fy * yd + self.cy
        if not jacobian:
            return ud, vd
        r = self.fx / self.fy
        j00, j01, j10, j11 = J
        return ud, vd, (j00, j01 * r, j10 / r, j11)

    def _normalize(self, px: np.ndarray) -> np.ndarray:
        return np.stack([(px[..., 0] - self.cx) / self.fx, (px[..., 1] - self.cy) / self.fy], axis=-1)

    def _denormalize(self, xy: np.ndarray) -> np.ndarray:
        return np.stack([self.fx * xy[..., 0] + self.cx, self.fy * xy[..., 1] + self.cy], axis=-1)

    def opencv_pinhole(self) -> tuple[np.ndarray, np.ndarray | None]:
        """``(K, dist)`` for OpenCV's pinhole functions (solvePnP, projectPoints, ...) on image pixels, or
        ``(K, None)`` for a fisheye, which they cannot model: give them :meth:`pinhole_from_pixels` instead."""
        return self.K, None if self.model == FISHEYE else self.dist

    @classmethod
    def from_dict(cls, data: Any, where: str = "camera", error: type[FgcalError] = InputError) -> Camera:
        """Inverse of :meth:`to_dict`, every value checked by :mod:`fgcal.validate` (sizes are integers
        1..100000 px, focal lengths > 0, principal point finite, ``dist`` the model's coefficients).

        Optional keys: ``skew`` (must be 0: the shared model has none), ``model`` (one of
        :data:`CAMERA_MODELS` or an alias; absent: ``pinhole-radtan``). ``dist`` of ``pinhole-radtan`` and
        ``rational`` may have 4, 5, 8, 12 or 14 coefficients (OpenCV's vector) when the terms the model does
        not have are all 0; a fisheye has 4. Any other key, lens model or a non-zero skew / extra term is an
        error raised as ``error`` naming ``where`` (e.g. ``dataset.yaml: camera.width``).
        """
        data = validate.mapping(data, where, error)
        validate.allowed_keys(data, _CAMERA_KEYS, where, error)   # (or {file: cam.yaml} in dataset.yaml)
        lens = lens_model(data.get("model", RADTAN), f"{where}.model", error)
        if "skew" in data:
            skew = validate.number(data["skew"], f"{where}.skew", error, unit="px")
            if skew != 0:
                raise error(f"{where}.skew: {skew:g} px is not supported; the camera model gtsam and OpenCV share "
                            "has no skew (OpenCV's calibrateCamera and projectPoints ignore it): use skew 0")
        missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy") if k not in data]
        if missing:
            raise error(f"{where}: missing key(s) {missing}")
        size = {k: validate.count(data[k], f"{where}.{k}", error, high=MAX_IMAGE_SIDE_PX) for k in ("width", "height")}
        f = {k: validate.number(data[k], f"{where}.{k}", error, positive=True, unit="px") for k in ("fx", "fy")}
        c = {k: validate.number(data[k], f"{where}.{k}", error, unit="px") for k in ("cx", "cy")}
        dist = data.get("dist", [0.0] * lens.n_coefficients)
        lengths = (4,) if lens.name == FISHEYE else (4, 5, 8, 12, 14)
        if not isinstance(dist, list) or len(dist) not in lengths:
            expected = "4 numbers [k1, k2, k3, k4]" if lens.name == FISHEYE else (
                "4 or 5 numbers [k1, k2, p1, p2(, k3)]" if lens.name == RADTAN else
                "8 numbers [k1, k2, p1, p2, k3, k4, k5, k6]")
            raise error(f"{where}.dist: expected {expected} for model {lens.name}, got {validate.show(dist)}")
        d = validate.float_array(dist, (len(dist),), f"{where}.dist", error)
        d = distortion_coefficients(d, lens.name, f"{where}.dist", error)
        try:
            return cls(size["width"], size["height"], f["fx"], f["fy"], c["cx"], c["cy"], d, lens.name)
        except InputError as exc:
            raise error(f"{where}: {exc}") from None

    def to_dict(self) -> dict:
        """The ``camera:`` mapping of dataset.yaml (no skew; ``model`` only when not ``pinhole-radtan``)."""
        out = {"width": int(self.width), "height": int(self.height), "fx": float(self.fx), "fy": float(self.fy),
               "cx": float(self.cx), "cy": float(self.cy), "dist": [float(x) for x in self.dist]}
        if self.model != RADTAN:
            out["model"] = self.model
        return out


def distortion_coefficients(dist: np.ndarray, model: str = RADTAN, where: str = "dist",
                            error: type[FgcalError] = InputError) -> np.ndarray:
    """An OpenCV distortion vector as the coefficients of ``model`` (:attr:`Camera.dist`).

    ``pinhole-radtan`` / ``rational``: OpenCV's vector of 4, 5, 8, 12 or 14 ``[k1 k2 p1 p2 k3 k4 k5 k6 s1..s4
    tau_x tau_y]``; the terms the model does not have must be exactly 0, else ``error`` names them (dropping them
    would be a silently wrong camera). ``fisheye``: exactly 4 ``[k1 k2 k3 k4]``.
    """
    d = np.asarray(dist, float).ravel()
    lens = LENS_MODELS[model]
    if model == FISHEYE:
        if d.size != 4:
            raise error(f"{where}: a fisheye camera has 4 coefficients [k1, k2, k3, k4], got {d.size}")
        return d.copy()
    if d.size not in (4, 5, 8, 12, 14):
        raise error(f"{where}: expected 4, 5, 8, 12 or 14 distortion coefficients (OpenCV's order), got {d.size}")
    n = lens.n_coefficients
    nonzero = [f"{_OPENCV_COEFFS[k]} = {v:g}" for k, v in enumerate(d) if k >= n and v != 0]
    if nonzero:
        fix = ("set the camera's model: rational (OpenCV's CALIB_RATIONAL_MODEL)" if model == RADTAN
               and all(k < 8 for k, v in enumerate(d) if k >= n and v != 0) else
               "recalibrate without CALIB_THIN_PRISM_MODEL / CALIB_TILTED_MODEL")
        raise error(f"{where}: {d.size} coefficients with {', '.join(nonzero)}: the {model} model has "
                    f"{' '.join(lens.coefficients)} (docs/vision.md): {fix}")
    out = np.zeros(n)
    out[: min(n, d.size)] = d[:n]
    return out


def distortion_5(dist: np.ndarray, where: str = "dist", error: type[FgcalError] = InputError) -> np.ndarray:
    """OpenCV distortion coefficients as ``pinhole-radtan``'s five ``[k1, k2, p1, p2, k3]``
    (:func:`distortion_coefficients`)."""
    return distortion_coefficients(dist, RADTAN, where, error)
