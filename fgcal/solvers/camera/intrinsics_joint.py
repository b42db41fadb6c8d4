"""Board intrinsics from a ChArUco board's saddle corners AND its ArUco marker corners (``features: both``).

OpenCV's calibrateCamera weighs every point alike; the two kinds of a ChArUco board do not deserve that (the edge
refinement's marker corners are several times more precise than the saddle corners on clean images, and biased
inwards under a non-linear camera response, docs/targets.md "Marker-corner scale s"). So the joint fit here is a
factor graph over the intrinsics (``K``, :data:`fgcal.factors.keys.INTRINSICS`), one camera pose per image
(``i<n>``, Pose3) and the marker-corner scale s (``S``, :data:`fgcal.factors.keys.MARKER_CORNER_SCALE`), started
from the saddle-corner calibration (:func:`fgcal.vision.intrinsics.calibrate_observed`) and solved by fgcal's one
Levenberg-Marquardt (:func:`fgcal.solvers.core.lm.levenberg_marquardt`):

* observations (:func:`fgcal.vision.intrinsics_markers.observe_marker_corners`): the marker corners of every image
  the saddle calibration used, edge-refined with that calibration's camera, the subpix corners kept where the edge
  fit fails; markers seen beyond :data:`fgcal.vision.corner_quality.DEFAULT_MAX_VIEW_ANGLE_RAD` dropped;
* one factor per :data:`IMAGES_PER_FACTOR` images (:func:`board_residual`: their saddle and marker corners, each
  whitened by its own sigma inside the factor, exact Jacobians); noise groups as the joint graph's
  (:func:`fgcal.solvers.core.noise.corner_groups`): ``corners`` (saddle, one sigma [px]), ``corners_edge`` and
  ``corners_subpix`` (the refinement's modelled per-corner sigma,
  :func:`fgcal.vision.corner_quality.corner_sigma_px`, times one factor per group); the levels estimated by the
  generic variance-component rounds (:func:`fgcal.solvers.core.noise.iterate`, tolerance
  :data:`NOISE_TOLERANCE`), each round's LM started from the previous round's solution;
* marker corner c of marker m at ``centre_m + s (corner - centre_m)`` in the board frame, one s (prior
  1 ± :data:`fgcal.solvers.camera.graph.MARKER_CORNER_SCALE_PRIOR_SIGMA`, as the joint graph's);
* marker corners whose residual exceeds :data:`MARKER_OUTLIER_SIGMAS` of their group's sigma are dropped before
  each round (at that round's levels, from the previous solution); the rounds go on until the levels converge
  with the dropped set unchanged (the saddle corners keep the saddle calibration's outlier rejection).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import gtsam
import numpy as np

from fgcal.errors import SolveError
from fgcal.factors import keys as K
from fgcal.factors.robust import whitened_reprojection
from fgcal.io.dataset import Kind
from fgcal.kinematics.lie import skew
from fgcal.records.result import CalibrationResult
from fgcal.solvers.camera.graph import MARKER_CORNER_SCALE_PRIOR_SIGMA
from fgcal.solvers.core import noise, redundancy
from fgcal.solvers.core.lm import levenberg_marquardt
from fgcal.vision.camera import Camera, project_points
from fgcal.vision.intrinsics_markers import MarkerCornerObservations, observe_marker_corners

#: the noise groups of the joint fit (the joint graph's names, :func:`fgcal.solvers.core.noise.corner_groups`)
GROUPS = ("corners", "corners_edge", "corners_subpix")
#: a marker corner is an outlier beyond this many sigmas of its group (2-D residual length)
MARKER_OUTLIER_SIGMAS = 4.5
#: the noise rounds stop when every group's level changes by less than this (relative; or half its own relative
#: standard error, :func:`fgcal.solvers.core.noise.iterate`)
NOISE_TOLERANCE = 0.01
#: LM: relative cost decrease that ends a round's solve, and the start of the damping (x the Hessian's diagonal)
RELATIVE_TOLERANCE = 1e-7
LAMBDA_INITIAL = 1e-4
#: images per factor (one Python call evaluates them together, vectorised; a factor per image made the fit ~2x
#: slower than a dense numpy LM on 15-20 images, docs/targets.md)
IMAGES_PER_FACTOR = 8


def pose_key(i: int) -> int:
    """The camera pose T_cam_board of image ``i`` (Pose3)."""
    return gtsam.symbol("i", int(i))


def board_residual(T_cam_board: np.ndarray, image: np.ndarray, points: np.ndarray, offsets: np.ndarray, scale: float,
                   uv: np.ndarray, intrinsics: np.ndarray, sigma_px: np.ndarray | float, model: str,
                   jacobians: bool = False):
    """Whitened residuals (2K,) of K board points ``points + scale * offsets`` (K, 3) [m] (saddle corners: offset
    0; marker corners: their marker's centre and corner - centre) seen at ``uv`` (K, 2) [px] by a ``model`` camera
    with ``intrinsics``, point k in image ``image[k]`` of the batch, at ``T_cam_board[image[k]]`` ((B, 4, 4), GTSAM's
    right perturbation ``T · Exp(δ)``, δ = [ω, v]), each divided by its ``sigma_px``. Jacobians: ``pose`` (B arrays
    (2K, 6): image b's rows only), ``intrinsics`` (2K, 4 + n), ``scale`` (2K, 1)."""
    R, t = T_cam_board[image, :3, :3], T_cam_board[image, :3, 3]
    p_b = points + scale * offsets
    p_cam = (R @ p_b[:, :, None])[..., 0] + t
    e, D, Di = whitened_reprojection(p_cam, uv, intrinsics, sigma_px, "none", 3.0, jacobians, model)
    if not jacobians:
        return e, None
    n = len(p_b)
    J = (D @ np.concatenate([-R @ skew(p_b), R], axis=-1)).reshape(2 * n, 6)
    rows = np.repeat(image, 2)
    pose = [np.where((rows == b)[:, None], J, 0.0) for b in range(len(T_cam_board))]
    return e, {"pose": pose, "intrinsics": Di.reshape(2 * n, -1),
               "scale": (D @ (R @ offsets[:, :, None])).reshape(2 * n, 1)}


@dataclass
class JointIntrinsicsFit:
    """The joint fit of :func:`fit_intrinsics_joint`.

    Attributes:
        camera; T_cam_board: (n, 4, 4); scale, scale_sigma: the marker-corner scale s and its 1-sigma;
        sigma_px: group -> the group's estimated level: ``corners`` its sigma [px], the marker groups the factor on
        their modelled sigmas; rms_px: group -> RMS of its residuals [px]; n: group -> points used;
        std_intrinsics: (4 + n,) 1-sigma of ``camera.intrinsics`` at the estimated levels;
        per_image_rms_px: (n,) RMS of each image's saddle corners [px]; rms_saddle_px: their overall RMS;
        marker_masks: per image (K_i,) True for the marker corners kept; iterations: noise rounds (graph solves);
        status: the last solve's LM status (:func:`fgcal.solvers.core.lm.levenberg_marquardt`).
    """

    camera: Camera
    T_cam_board: np.ndarray
    scale: float
    scale_sigma: float
    sigma_px: dict[str, float]
    rms_px: dict[str, float]
    n: dict[str, int]
    std_intrinsics: np.ndarray
    per_image_rms_px: np.ndarray
    rms_saddle_px: float
    marker_masks: list[np.ndarray] = field(default_factory=list)
    iterations: int = 0
    status: str = ""

    def to_dict(self) -> dict:
        return {"scale": self.scale, "scale_sigma": self.scale_sigma, "scale_percent": 100.0 * (self.scale - 1.0),
                "sigma": dict(self.sigma_px), "rms_px": dict(self.rms_px), "n": dict(self.n),
                "noise_rounds": self.iterations}


class _JointGraph:
    """The points of the joint fit (per image: saddle corners, then its marker corners) and the graph of one
    round: the marker corners of ``masks``, whitened at the groups' ``levels``."""

    def __init__(self, obj: list[np.ndarray], px: list[np.ndarray], markers: MarkerCornerObservations, model: str,
                 estimate_scale: bool) -> None:
        self.obj, self.px, self.markers, self.model = obj, px, markers, model
        self.estimate_scale = estimate_scale

    def points(self, i: int, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Image ``i``'s (board points, offsets, pixels, group per point: 0 saddle, 1 edge, 2 subpix) with its
        marker corners of ``mask``."""
        mk = self.markers
        n_s = len(self.obj[i])
        return (np.concatenate([self.obj[i], mk.centres[i][mask]]),
                np.concatenate([np.zeros((n_s, 3)), mk.offsets[i][mask]]),
                np.concatenate([self.px[i], mk.points_px[i][mask]]),
                np.concatenate([np.zeros(n_s, int), np.where(mk.subpix[i][mask], 2, 1)]))

    def sigmas(self, i: int, mask: np.ndarray, levels: dict[str, float]) -> np.ndarray:
        """Image ``i``'s per-point sigma [px] (saddle: the ``corners`` level; marker corners: their modelled sigma x
        their group's factor)."""
        mk = self.markers
        marker = np.where(mk.subpix[i][mask], levels.get("corners_subpix", 1.0),
                          levels.get("corners_edge", 1.0)) * mk.sigma_px[i][mask]
        return np.concatenate([np.full(len(self.obj[i]), levels["corners"]), marker])

    def build(self, masks: list[np.ndarray], levels: dict[str, float]
              ) -> tuple[gtsam.NonlinearFactorGraph, dict[int, list[str]]]:
        """The graph at these marker masks and levels (one factor per :data:`IMAGES_PER_FACTOR` images), and each
        factor's rows' noise groups."""
        graph, row_groups = gtsam.NonlinearFactorGraph(), {}
        if self.estimate_scale:
            graph.add(gtsam.PriorFactorVector(K.MARKER_CORNER_SCALE, np.ones(1), gtsam.noiseModel.Isotropic.Sigma(
                1, MARKER_CORNER_SCALE_PRIOR_SIGMA)))
        for b0 in range(0, len(masks), IMAGES_PER_FACTOR):
            batch = list(range(b0, min(b0 + IMAGES_PER_FACTOR, len(masks))))
            parts = [self.points(i, masks[i]) for i in batch]
            pts, off, uv, grp = (np.concatenate([p[a] for p in parts]) for a in range(4))
            image = np.repeat(np.arange(len(batch)), [len(p[0]) for p in parts])
            sig = np.concatenate([self.sigmas(i, masks[i], levels) for i in batch])
            row_groups[graph.size()] = [GROUPS[g] for g in grp for _ in range(2)]
            keys = [pose_key(i) for i in batch] + [K.INTRINSICS] + ([K.MARKER_CORNER_SCALE] if self.estimate_scale
                                                                    else [])
            graph.add(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(2 * len(uv)), keys,
                                         self._error(batch, image, pts, off, uv, sig)))
        return graph, row_groups

    def _error(self, batch: list[int], image: np.ndarray, pts: np.ndarray, off: np.ndarray, uv: np.ndarray,
               sig: np.ndarray):  # noqa: ANN202
        def error(this, v, H):  # noqa: ANN001, ANN202 - gtsam's CustomFactor callback
            s = float(v.atVector(K.MARKER_CORNER_SCALE)[0]) if self.estimate_scale else 1.0
            T = np.stack([v.atPose3(pose_key(i)).matrix() for i in batch])
            e, J = board_residual(T, image, pts, off, s, uv, v.atVector(K.INTRINSICS), sig, self.model, H is not None)
            if H is not None:
                for b in range(len(batch)):
                    H[b] = J["pose"][b]
                H[len(batch)] = J["intrinsics"]
                if self.estimate_scale:
                    H[len(batch) + 1] = J["scale"]
            return e
        return error

    def residuals(self, values: gtsam.Values, i: int, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image ``i``'s (pixel residuals (K, 2) [px], group per point) at ``values``."""
        pts, off, uv, grp = self.points(i, mask)
        s = float(values.atVector(K.MARKER_CORNER_SCALE)[0]) if self.estimate_scale else 1.0
        T = values.atPose3(pose_key(i)).matrix()
        uv_hat = project_points((pts + s * off) @ T[:3, :3].T + T[:3, 3], values.atVector(K.INTRINSICS), self.model)
        return uv_hat - uv, grp

    def outlier_masks(self, values: gtsam.Values, levels: dict[str, float]) -> list[np.ndarray]:
        """Per image the marker corners within :data:`MARKER_OUTLIER_SIGMAS` of their group's sigma at ``levels``."""
        out = []
        for i, pts in enumerate(self.markers.points_px):
            every = np.ones(len(pts), bool)
            r, _ = self.residuals(values, i, every)
            n_s = len(self.obj[i])
            out.append(np.linalg.norm(r[n_s:], axis=1) <= MARKER_OUTLIER_SIGMAS * self.sigmas(i, every, levels)[n_s:])
        return out


def _start_levels(graph: _JointGraph, values: gtsam.Values) -> dict[str, float]:
    """The groups' levels at the start: the saddle corners' RMS [px] (per coordinate), the marker groups' robust
    level against their modelled sigmas (median 2-D residual length / 1.1774, a 2-D Gaussian's median length)."""
    res = [graph.residuals(values, i, np.ones(len(p), bool)) for i, p in enumerate(graph.markers.points_px)]
    r = np.concatenate([a[g == 0] for a, g in res])
    level = {"corners": float(np.sqrt(np.mean(r**2)))}
    sig = np.concatenate([graph.markers.sigma_px[i] for i in range(len(res))])
    z = np.concatenate([np.linalg.norm(a[g > 0], axis=1) for a, g in res]) / np.where(sig > 0, sig, 1.0)
    grp = np.concatenate([g[g > 0] for _, g in res])
    for gi, name in ((1, "corners_edge"), (2, "corners_subpix")):
        if np.any(grp == gi):
            level[name] = max(float(np.median(z[grp == gi])) / 1.1774, 1e-6)
    return level


def fit_intrinsics_joint(obj: Sequence[np.ndarray], px: Sequence[np.ndarray], markers: MarkerCornerObservations,
                         camera: Camera, T_cam_board: np.ndarray, *, estimate_scale: bool = True,
                         max_rounds: int = 8, max_iterations: int = 30,
                         levels: dict[str, float] | None = None) -> JointIntrinsicsFit:
    """Intrinsics, poses and the marker-corner scale from saddle corners ``obj`` (M_i, 3) [m] / ``px`` (M_i, 2)
    [px] and ``markers`` of the same images, started from a saddle calibration's ``camera`` and ``T_cam_board``
    (n, 4, 4); noise groups and outliers as in the module docstring (``levels``: the groups' start levels, e.g. a
    fit of more images of the same camera; default :func:`_start_levels`; rounds cut short then log no warning); at
    most ``max_rounds`` graph solves of at most ``max_iterations`` LM iterations each. SolveError when LM fails
    (linear solve, divergence)."""
    g = _JointGraph([np.asarray(o, float).reshape(-1, 3) for o in obj],
                    [np.asarray(p, float).reshape(-1, 2) for p in px], markers, camera.model, estimate_scale)
    n_img = len(g.obj)
    values = gtsam.Values()
    values.insert(K.INTRINSICS, np.array(camera.intrinsics, float))
    if estimate_scale:
        values.insert(K.MARKER_CORNER_SCALE, np.ones(1))
    for i in range(n_img):
        values.insert(pose_key(i), gtsam.Pose3(np.asarray(T_cam_board[i], float)))
    present = {"corners"} | {GROUPS[2] if s else GROUPS[1] for f in markers.subpix for s in np.asarray(f, bool)}
    declared = {k: v for k, v in {**_start_levels(g, values), **(levels or {})}.items() if k in present}
    state = {"values": values, "masks": [np.ones(len(p), bool) for p in markers.points_px], "solved": False}

    def solve(sigmas: dict[str, float]) -> CalibrationResult:
        if state["solved"]:       # the marker-corner outliers at this round's levels, from the last solution
            state["masks"] = g.outlier_masks(state["values"], sigmas)
        graph, row_groups = g.build(state["masks"], sigmas)
        vals, _, status, message = levenberg_marquardt(graph, state["values"], max_iterations, RELATIVE_TOLERANCE,
                                                       LAMBDA_INITIAL)
        if status in ("linear_solve_failed", "diverged"):
            raise SolveError(f"board intrinsics with the marker corners: {message}")
        state.update(values=vals, solved=True, graph=graph)
        res = CalibrationResult("intrinsics", None, None, None, status != "max_iterations", status, message,
                                kind=Kind.CAMERA)
        noise.keep(res, graph, vals, row_groups=row_groups)
        return res

    rounds = 0
    while True:       # noise rounds; again from the estimate while a round's levels drop other marker corners
        result, est = noise.iterate(solve, declared, max_rounds - rounds, NOISE_TOLERANCE, warn=levels is None)
        rounds += len(est.rounds)
        declared = est.estimated
        same = all(np.array_equal(a, b) for a, b in zip(g.outlier_masks(state["values"], declared), state["masks"],
                                                          strict=True))
        if same or rounds >= max_rounds:
            break
    vals, masks = state["values"], state["masks"]
    # the covariance from the dense normal matrix (~10 + 6 n columns; gtsam.Marginals' Cholesky refuses the
    # rational lens model's nearly dependent coefficients)
    system = redundancy.whitened_system(state["graph"], vals)
    cov = np.linalg.inv((system.A.T @ system.A).toarray())
    a, b = system.columns[K.INTRINSICS]
    std_k = np.sqrt(np.maximum(np.diag(cov)[a:b], 0.0))
    s = float(vals.atVector(K.MARKER_CORNER_SCALE)[0]) if estimate_scale else 1.0
    s_sigma = float(np.sqrt(cov[(c := system.columns[K.MARKER_CORNER_SCALE][0]), c])) if estimate_scale else 0.0
    res_img = [g.residuals(vals, i, masks[i]) for i in range(n_img)]
    per = np.array([np.sqrt(np.mean(np.sum(r[grp == 0] ** 2, axis=1))) for r, grp in res_img])
    by = {name: np.concatenate([r[grp == gi] for r, grp in res_img]) for gi, name in enumerate(GROUPS)}
    rms = {name: float(np.sqrt(np.mean(np.sum(v**2, axis=1)))) if len(v) else float("nan") for name, v in by.items()}
    levels_out = {name: float(declared.get(name, 1.0)) for name in GROUPS}
    k = vals.atVector(K.INTRINSICS)
    cam = Camera(camera.width, camera.height, *[float(v) for v in k[:4]], np.array(k[4:], float), camera.model)
    T = np.stack([vals.atPose3(pose_key(i)).matrix() for i in range(n_img)])
    return JointIntrinsicsFit(cam, T, s, s_sigma, levels_out, rms, {name: len(v) for name, v in by.items()},
                              std_k, per, rms["corners"], masks, rounds,
                              result.status)


def calibrate_with_marker_corners(images: Sequence[str | Path | np.ndarray], board, kept,  # noqa: ANN001
                                  result, start, image_gamma: float | None = None,  # noqa: ANN001
                                  markers: MarkerCornerObservations | None = None,
                                  fit: JointIntrinsicsFit | None = None):  # noqa: ANN201
    """The saddle calibration ``result`` (an :class:`fgcal.vision.intrinsics.IntrinsicsResult`; ``kept``: the
    :class:`~fgcal.vision.intrinsics.BoardObservations` of ``images`` it kept; ``start``: the
    :class:`~fgcal.vision.intrinsics.IntrinsicsFit` of those) re-fitted with the board's marker corners too
    (``markers``, or :func:`~fgcal.vision.intrinsics_markers.observe_marker_corners` with the start's camera;
    ``fit``, or :func:`fit_intrinsics_joint` from its poses): (the new result — ``camera``, ``std_intrinsics``, and
    ``rms_px`` / ``per_image_rms_px`` of the saddle corners under the joint fit, the rest as ``result``'s;
    ``features`` the joint fit's summary —, the joint fit)."""
    if markers is None:
        markers = observe_marker_corners(images, board, kept.used, start.camera, image_gamma)
    if fit is None:
        fit = fit_intrinsics_joint(kept.points_board, kept.points_px, markers, start.camera, start.T_cam_board)
    summary = {"features": "both", **fit.to_dict(), "rms_saddle_px_saddle_only": float(start.rms_px)}
    return replace(result, camera=fit.camera, rms_px=fit.rms_saddle_px, per_image_rms_px=fit.per_image_rms_px,
                   std_intrinsics=fit.std_intrinsics, features=summary), fit


__all__ = ["GROUPS", "IMAGES_PER_FACTOR", "LAMBDA_INITIAL", "MARKER_OUTLIER_SIGMAS", "NOISE_TOLERANCE",
           "RELATIVE_TOLERANCE", "JointIntrinsicsFit", "board_residual", "calibrate_with_marker_corners",
           "fit_intrinsics_joint", "pose_key"]
