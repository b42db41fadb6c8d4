"""Board intrinsics from a ChArUco board's saddle corners AND its ArUco marker corners (``features: both``).

OpenCV's calibrateCamera weighs every point alike; the two kinds of a ChArUco board do not deserve that (the edge
refinement's marker corners are several times more precise than the saddle corners on clean images, and biased
inwards under a non-linear camera response, docs/targets.md "Marker-corner scale s"). So the joint fit here is
fgcal's own weighted Levenberg-Marquardt over the intrinsics, one pose per image and the marker-corner scale s,
started from the saddle-corner calibration (:func:`fgcal.vision.intrinsics.calibrate_observed`):

* observations (:func:`observe_marker_corners`): the marker corners of every image the saddle calibration used,
  edge-refined with that calibration's camera (the edge points are undistorted with it), the subpix corners kept
  where the edge fit fails; markers seen beyond :data:`fgcal.vision.corner_quality.DEFAULT_MAX_VIEW_ANGLE_RAD`
  dropped;
* noise groups, as the joint graph's (:func:`fgcal.solvers.core.noise.corner_groups`): ``corners`` (saddle, one
  sigma), ``corners_edge`` and ``corners_subpix`` (the refinement's modelled per-corner sigma,
  :func:`fgcal.vision.corner_quality.corner_sigma_px`, times one factor per group); each group's level is
  estimated from its residuals with the redundancy correction (variance components: sum r² / sum of the
  redundancy numbers 1 - h_ii), re-solved until the levels change by less than 1 %;
* marker corner c of marker m at ``centre_m + s (corner - centre_m)`` in the board frame, one s (prior 1 ± 0.05,
  as the graph's ``marker_corner_scale_prior_sigma``);
* marker corners whose residual exceeds 4.5 of their group's sigmas are dropped (the saddle corners keep the
  saddle calibration's outlier rejection).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import cv2
import numpy as np

from fgcal.kinematics.lie import exp_so3, skew
from fgcal.vision.camera import Camera, project_points
from fgcal.vision.intrinsics import grey_uint8

#: the noise groups of the joint fit (the joint graph's names, :func:`fgcal.solvers.core.noise.corner_groups`)
GROUPS = ("corners", "corners_edge", "corners_subpix")
#: a marker corner is an outlier beyond this many sigmas of its group (2-D residual length)
MARKER_OUTLIER_SIGMAS = 4.5
#: prior sigma of the marker-corner scale (the joint graph's default ``marker_corner_scale_prior_sigma``)
SCALE_PRIOR_SIGMA = 0.05


@dataclass
class MarkerCornerObservations:
    """Marker corners of a ChArUco board in the images of a saddle-corner calibration (one entry per image).

    Attributes:
        centres: per image (K_i, 3) the centre of each corner's marker in the board frame [m];
        offsets: (K_i, 3) corner - centre [m] (what the scale s multiplies); points_px: (K_i, 2) [px];
        subpix: (K_i,) True where the edge fit failed and the subpix corner was kept;
        sigma_px: (K_i,) the refinement's modelled sigma of the corner [px] (size, obliqueness).
    """

    centres: list[np.ndarray]
    offsets: list[np.ndarray]
    points_px: list[np.ndarray]
    subpix: list[np.ndarray]
    sigma_px: list[np.ndarray]

    def subset(self, idx: Sequence[int]) -> MarkerCornerObservations:
        return MarkerCornerObservations(*[[getattr(self, a)[i] for i in idx] for a in
                                          ("centres", "offsets", "points_px", "subpix", "sigma_px")])

    @property
    def n_corners(self) -> int:
        return int(sum(len(p) for p in self.points_px))


def _grey(item: str | Path | np.ndarray) -> np.ndarray:
    return grey_uint8(cv2.imread(str(item), cv2.IMREAD_GRAYSCALE) if isinstance(item, (str, Path))
                      else np.asarray(item))


def observe_marker_corners(images: Sequence[str | Path | np.ndarray], board, used: Sequence[int],  # noqa: ANN001
                           camera: Camera, image_gamma: float | None = None,
                           max_view_angle_rad: float | None = None) -> MarkerCornerObservations:
    """The ArUco marker corners of ``board`` (a ChArUco spec) in ``images[k]`` for every ``k`` in ``used``,
    edge-refined with ``camera`` (``image_gamma``: the images hold light^(1/gamma), the edge profiles are
    linearised); markers beyond the view-angle limit dropped (module docstring)."""
    from fgcal.vision.corner_quality import DEFAULT_MAX_VIEW_ANGLE_RAD, corner_sigma_px, marker_view_geometry
    from fgcal.vision.detect import DetectorSettings, detect_refined_markers

    ids_b, quads_b = board.marker_corners_board()
    where = {int(m): j for j, m in enumerate(ids_b)}
    settings = DetectorSettings(board.dictionary, refine="edge", image_gamma=image_gamma)
    found = detect_refined_markers([partial(_grey, images[k]) for k in used], settings, camera)
    limit = DEFAULT_MAX_VIEW_ANGLE_RAD if max_view_angle_rad is None else max_view_angle_rad
    out = MarkerCornerObservations([], [], [], [], [])
    for ids, quads, fb in found:
        keep = np.array([int(m) in where for m in ids], bool)
        if len(ids):
            side, angle = marker_view_geometry(quads)
            keep &= angle <= limit
            sig = np.where(fb, corner_sigma_px(angle, side, "subpix"), corner_sigma_px(angle, side, "edge"))
        ids, quads, fb = ids[keep], quads[keep], fb[keep]
        board_q = quads_b[[where[int(m)] for m in ids]] if len(ids) else np.zeros((0, 4, 3))
        centre = board_q.mean(axis=1, keepdims=True)
        out.centres.append(np.repeat(centre, 4, axis=1).reshape(-1, 3))
        out.offsets.append((board_q - centre).reshape(-1, 3))
        out.points_px.append(np.asarray(quads, float).reshape(-1, 2))
        out.subpix.append(np.repeat(np.asarray(fb, bool), 4))
        out.sigma_px.append(np.repeat(sig[keep], 4) if len(ids) else np.zeros(0))
    return out


@dataclass
class JointIntrinsicsFit:
    """The joint fit of :func:`fit_intrinsics_joint`.

    Attributes:
        camera; T_cam_board: (n, 4, 4); scale, scale_sigma: the marker-corner scale s and its 1-sigma;
        sigma_px: group -> the group's estimated level: ``corners`` its sigma [px], the marker groups the factor on
        their modelled sigmas; rms_px: group -> RMS of its residuals [px]; n: group -> points used;
        std_intrinsics: (4 + n,) 1-sigma of ``camera.intrinsics`` at the estimated levels;
        per_image_rms_px: (n,) RMS of each image's saddle corners [px]; rms_saddle_px: their overall RMS;
        marker_masks: per image (K_i,) True for the marker corners kept; iterations: noise rounds.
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

    def to_dict(self) -> dict:
        return {"scale": self.scale, "scale_sigma": self.scale_sigma, "scale_percent": 100.0 * (self.scale - 1.0),
                "sigma": dict(self.sigma_px), "rms_px": dict(self.rms_px), "n": dict(self.n),
                "noise_rounds": self.iterations}


def _residuals(k: np.ndarray, s: float, T: np.ndarray, model: str, obj: list[np.ndarray], px: list[np.ndarray],
               mk: MarkerCornerObservations, masks: list[np.ndarray], jac: bool) -> list[list[tuple]]:
    """Per image: saddle (r (M, 2), J_k, J_s, J_pose) and marker (r, J_k, J_s, J_pose) blocks (``jac`` False:
    (r,) alone); every point of every image projected in one call."""
    sets, p_cam, d_cam = [], [], []
    for i, Ti in enumerate(T):
        R, t = Ti[:3, :3], Ti[:3, 3]
        m = masks[i]
        for o, q, d in ((obj[i], px[i], None), (mk.centres[i][m] + s * mk.offsets[i][m], mk.points_px[i][m],
                                                mk.offsets[i][m])):
            sets.append(q)
            p_cam.append(o @ R.T + t)
            d_cam.append(np.zeros((len(o), 3)) if d is None else d @ R.T)
    n = np.cumsum([0, *[len(q) for q in sets]])
    P = np.concatenate(p_cam)
    if not jac:
        uv = project_points(P, k, model)
        r = [uv[a:b] - q for a, b, q in zip(n[:-1], n[1:], sets, strict=True)]
        return [[(r[2 * i],), (r[2 * i + 1],)] for i in range(len(T))]
    uv, J_p, J_k = project_points(P, k, model, jacobians=True)
    J_pose = np.concatenate([J_p @ -skew(P), J_p], axis=-1)
    J_s = J_p @ np.concatenate(d_cam)[:, :, None]
    blocks = [(uv[a:b] - q, J_k[a:b], J_s[a:b], J_pose[a:b]) for a, b, q in zip(n[:-1], n[1:], sets, strict=True)]
    return [[blocks[2 * i], blocks[2 * i + 1]] for i in range(len(T))]


def _weights(mk: MarkerCornerObservations, masks: list[np.ndarray], level: dict[str, float]) -> list[np.ndarray]:
    """Per image (K_i kept,) the marker corners' sigma [px]: modelled sigma x its group's factor."""
    return [np.where(mk.subpix[i][m], level["corners_subpix"], level["corners_edge"]) * mk.sigma_px[i][m]
            for i, m in enumerate(masks)]


def _system(k: np.ndarray, s: float, T: np.ndarray, model: str, obj: list[np.ndarray], px: list[np.ndarray],
            markers: MarkerCornerObservations, masks: list[np.ndarray], level: dict[str, float],
            estimate_scale: bool) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """The whitened least-squares blocks at intrinsics ``k``, scale ``s`` and poses ``T``: per image and kind
    (columns of the parameters it touches — intrinsics, s, its pose — (rows, columns) Jacobian, (rows,)
    residuals, (rows,) group: 0 saddle, 1 edge, 2 subpix), then the scale's prior (group -1)."""
    n_k = len(k)
    sig_m = _weights(markers, masks, level)
    out = []
    for i, (sad, mar) in enumerate(_residuals(k, s, T, model, obj, px, markers, masks, True)):
        cols = np.r_[np.arange(n_k + 1), n_k + 1 + 6 * i + np.arange(6)]
        for (r, Jk, Js, Jp), sig, g in ((sad, np.full(len(sad[0]), level["corners"]), None),
                                        (mar, sig_m[i], markers.subpix[i][masks[i]])):
            if not len(r):
                continue
            J = np.concatenate([Jk, Js if estimate_scale else np.zeros_like(Js), Jp], axis=2)
            w = 1.0 / sig[:, None]
            lab = np.zeros(len(r), int) if g is None else np.where(g, 2, 1)
            out.append((cols, (J * w[:, :, None]).reshape(-1, len(cols)), (r * w).reshape(-1), np.repeat(lab, 2)))
    prior = np.array([[1.0 / SCALE_PRIOR_SIGMA if estimate_scale else 1.0]])
    out.append((np.array([n_k]), prior, np.array([(s - 1.0) / SCALE_PRIOR_SIGMA]), np.array([-1])))
    return out


def _normal(blocks: list, n_par: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(J^T J, J^T r, r^T r) of :func:`_system`'s blocks."""
    H, g, cost = np.zeros((n_par, n_par)), np.zeros(n_par), 0.0
    for cols, J, r, _ in blocks:
        H[np.ix_(cols, cols)] += J.T @ J
        g[cols] += J.T @ r
        cost += float(r @ r)
    return H, g, cost


def fit_intrinsics_joint(obj: Sequence[np.ndarray], px: Sequence[np.ndarray], markers: MarkerCornerObservations,
                         camera: Camera, T_cam_board: np.ndarray, *, estimate_scale: bool = True,
                         max_rounds: int = 8, max_iterations: int = 30,
                         levels: dict[str, float] | None = None) -> JointIntrinsicsFit:
    """Intrinsics, poses and the marker-corner scale from saddle corners ``obj`` (M_i, 3) [m] / ``px`` (M_i, 2)
    [px] and ``markers`` of the same images, started from a saddle calibration's ``camera`` and ``T_cam_board``
    (n, 4, 4); noise groups and outliers as in the module docstring (``levels``: the groups' start levels, e.g. a
    fit of more images of the same camera; default from the start's residuals)."""
    obj = [np.asarray(o, float).reshape(-1, 3) for o in obj]
    px = [np.asarray(p, float).reshape(-1, 2) for p in px]
    model, k, s = camera.model, np.array(camera.intrinsics, float), 1.0
    T = np.array(T_cam_board, float)
    n_img, n_k = len(obj), len(k)
    masks = [np.ones(len(p), bool) for p in markers.points_px]
    # start levels: the saddle corners' RMS, the marker corners' robust level against their modelled sigmas
    res0 = _residuals(k, s, T, model, obj, px, markers, masks, False)
    r_s = np.concatenate([b[0][0] for b in res0])
    level = {"corners": float(np.sqrt(np.mean(r_s**2))), "corners_edge": 1.0, "corners_subpix": 1.0}
    for g, flag in (("corners_edge", False), ("corners_subpix", True)):
        z = np.concatenate([np.linalg.norm(b[1][0], axis=1)[markers.subpix[i][masks[i]] == flag]
                            / markers.sigma_px[i][masks[i]][markers.subpix[i][masks[i]] == flag]
                            for i, b in enumerate(res0)])
        if len(z):
            level[g] = max(float(np.median(z)) / 1.1774, 1e-6)      # median of a 2-D Gaussian's length: 1.1774 σ
    level.update(levels or {})
    n_par = n_k + 1 + 6 * n_img
    rounds = 0
    for round_ in range(1, max_rounds + 1):
        rounds = round_
        lam = 1e-4
        blocks = _system(k, s, T, model, obj, px, markers, masks, level, estimate_scale)
        H, g, cost = _normal(blocks, n_par)
        for _ in range(max_iterations):
            dx = np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), -g)
            k_n, s_n = k + dx[:n_k], s + (dx[n_k] if estimate_scale else 0.0)
            T_n = T.copy()
            for i in range(n_img):
                d = dx[n_k + 1 + 6 * i: n_k + 7 + 6 * i]
                Rw = exp_so3(d[:3])
                T_n[i, :3, :3] = Rw @ T[i, :3, :3]
                T_n[i, :3, 3] = Rw @ T[i, :3, 3] + d[3:]
            blocks_n = _system(k_n, s_n, T_n, model, obj, px, markers, masks, level, estimate_scale)
            H_n, g_n, cost_n = _normal(blocks_n, n_par)
            if cost_n < cost:
                small = cost - cost_n < 1e-7 * cost
                k, s, T, blocks, H, g, cost = k_n, s_n, T_n, blocks_n, H_n, g_n, cost_n
                lam = max(lam / 10.0, 1e-12)
                if small:
                    break
            else:
                lam *= 10.0
                if lam > 1e8:
                    break
        # variance components: each group's level from its residuals and redundancy numbers 1 - h_ii
        Hinv = np.linalg.inv(H)
        new = dict(level)
        ss, red = np.zeros(3), np.zeros(3)
        for cols, J, r, grp in blocks:
            h = np.sum((J @ Hinv[np.ix_(cols, cols)]) * J, axis=1)
            for gi in range(3):
                sel = grp == gi
                ss[gi] += float(np.sum(r[sel] ** 2))
                red[gi] += float(np.sum(1.0 - h[sel]))
        for gi, name in enumerate(GROUPS):
            if red[gi] > 4.0:
                new[name] = level[name] * float(np.sqrt(ss[gi] / red[gi]))
        # marker-corner outliers at the new levels
        blocks = _residuals(k, s, T, model, obj, px, markers, [np.ones(len(p), bool) for p in markers.points_px],
                            False)
        sig_all = _weights(markers, [np.ones(len(p), bool) for p in markers.points_px], new)
        new_masks = [np.linalg.norm(b[1][0], axis=1) <= MARKER_OUTLIER_SIGMAS * sig_all[i] for i, b in
                     enumerate(blocks)]
        changed = any(not np.array_equal(a, b) for a, b in zip(masks, new_masks, strict=True))
        done = all(abs(new[g] / level[g] - 1.0) < 0.01 for g in GROUPS) and not changed
        level, masks = new, new_masks
        if done:
            break
    cov = np.linalg.inv(_normal(_system(k, s, T, model, obj, px, markers, masks, level, estimate_scale), n_par)[0])
    blocks = _residuals(k, s, T, model, obj, px, markers, masks, False)
    per = np.array([np.sqrt(np.mean(np.sum(b[0][0] ** 2, axis=1))) for b in blocks])
    res = {"corners": np.concatenate([b[0][0] for b in blocks])}
    m_r = [b[1][0] for b in blocks]
    sub = [markers.subpix[i][masks[i]] for i in range(n_img)]
    res["corners_edge"] = np.concatenate([a[~b] for a, b in zip(m_r, sub, strict=True)])
    res["corners_subpix"] = np.concatenate([a[b] for a, b in zip(m_r, sub, strict=True)])
    rms = {g: float(np.sqrt(np.mean(np.sum(v**2, axis=1)))) if len(v) else float("nan") for g, v in res.items()}
    cam = Camera(camera.width, camera.height, *[float(v) for v in k[:4]], k[4:].copy(), model)
    return JointIntrinsicsFit(cam, T, float(s), float(np.sqrt(cov[n_k, n_k])) if estimate_scale else 0.0,
                              {g: float(v) for g, v in level.items()}, rms, {g: len(v) for g, v in res.items()},
                              np.sqrt(np.maximum(np.diag(cov)[:n_k], 0.0)), per, rms["corners"], masks, rounds)


def calibrate_with_marker_corners(images: Sequence[str | Path | np.ndarray], board, kept,  # noqa: ANN001
                                  result, start, image_gamma: float | None = None,  # noqa: ANN001
                                  markers: MarkerCornerObservations | None = None,
                                  fit: JointIntrinsicsFit | None = None):  # noqa: ANN201
    """The saddle calibration ``result`` (an :class:`fgcal.vision.intrinsics.IntrinsicsResult`; ``kept``: the
    :class:`~fgcal.vision.intrinsics.BoardObservations` of ``images`` it kept; ``start``: the
    :class:`~fgcal.vision.intrinsics.IntrinsicsFit` of those) re-fitted with the board's marker corners too
    (``markers``, or :func:`observe_marker_corners` with the start's camera; ``fit``, or
    :func:`fit_intrinsics_joint` from its poses): (the new result — ``camera``, ``std_intrinsics``, and ``rms_px``
    / ``per_image_rms_px`` of the saddle corners under the joint fit, the rest as ``result``'s; ``features`` the
    joint fit's summary —, the joint fit)."""
    from dataclasses import replace

    if markers is None:
        markers = observe_marker_corners(images, board, kept.used, start.camera, image_gamma)
    if fit is None:
        fit = fit_intrinsics_joint(kept.points_board, kept.points_px, markers, start.camera, start.T_cam_board)
    summary = {"features": "both", **fit.to_dict(), "rms_saddle_px_saddle_only": float(start.rms_px)}
    return replace(result, camera=fit.camera, rms_px=fit.rms_saddle_px, per_image_rms_px=fit.per_image_rms_px,
                   std_intrinsics=fit.std_intrinsics, features=summary), fit


__all__ = ["GROUPS", "MARKER_OUTLIER_SIGMAS", "SCALE_PRIOR_SIGMA", "JointIntrinsicsFit", "MarkerCornerObservations",
           "calibrate_with_marker_corners", "fit_intrinsics_joint", "observe_marker_corners"]
