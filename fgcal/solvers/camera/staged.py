"""The paper's staged pipeline (Sec. 3, Fig. 5), the baseline fgcal is measured against.

1. intrinsics: given (calibrated beforehand from ChArUco images, see :mod:`fgcal.vision.intrinsics`);
2. marker map from the calibration images (co-visible markers -> pose graph -> bundle adjustment,
   :func:`fgcal.solvers.camera.marker_map.estimate_marker_map`), in the reference marker's frame;
3. PnP of the whole map per image -> T_cam_target;
4. hand-eye AX = ZB with the *nominal* kinematics (Shah's method + refinement, :mod:`fgcal.solvers.core.handeye`);
5. tool poses in the base frame (eq. 36), averaged over repeated frames of one configuration;
6. the iterative least squares on He et al.'s POE error model (:func:`fgcal.solvers.core.identify.identify`).

A ChArUco ``features: both`` map: step 3 places the marker corners at the marker-corner scale s (the joint graph's
variable, docs/targets.md), estimated between PnP passes; the result's map stays unscaled (the graph starts from
it) and s is its parameter ``marker_corner_scale`` (predictions apply it).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from fgcal.errors import SolveError
from fgcal.factors.keys import MARKER_CORNER_SCALE_NAME
from fgcal.io.dataset import Kind
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.lie import average_pose
from fgcal.records.problem import VisionProblem
from fgcal.records.result import CalibrationResult, Iteration, Residuals
from fgcal.solvers.camera.marker_map import estimate_marker_map
from fgcal.solvers.core.handeye import handeye_for_setup
from fgcal.solvers.core.identify import identify
from fgcal.vision.boards import (
    determines_marker_corner_scale,
    is_marker_corner_id,
    marker_corner_offsets,
    scaled_marker_map,
)
from fgcal.vision.camera import project_points
from fgcal.vision.detect import Detections
from fgcal.vision.pnp import pnp_marker_map


@dataclass(frozen=True)
class StagedOptions:
    """Settings of the staged pipeline.

    Attributes:
        estimate_marker_map: map the markers from the images (True, the paper) or use the nominal map.
        handeye_method: closed-form hand-eye initialisation, ``"shah"`` or ``"li"``.
        max_iterations: iteration limit of the POE least squares.
        min_markers: images with fewer detected markers of the map are not used for PnP.
        weight_corners: weight every corner by its noise (``ImageCorners.sigma_px``, the problem's noise
            model) in the marker-map bundle adjustment and the PnP (True), or all corners alike (False, the
            paper; only right when all corners come from one refinement, see docs/corner-accuracy.md).
        damping: the POE least squares shortens or damps a step that raises the cost (True); False: the paper's
            plain iteration, which can run away (for studies, :func:`fgcal.solvers.core.identify.identify`'s
            ``damping``; docs/reliability-solvers.md).
        estimate_marker_corner_scale: a ChArUco ``features: both`` map: the marker corners' board coordinates
            scaled about their marker centres by s (the graph's marker-corner scale), s estimated between PnP
            passes (:func:`staged_marker_corner_scale`); None (default): when the calibration images hold saddle
            corners and marker corners (the saddle corners carry the board's scale); False: s = 1.
    """

    estimate_marker_map: bool = True
    handeye_method: str = "shah"
    max_iterations: int = 20
    min_markers: int = 1
    weight_corners: bool = True
    damping: bool = True
    estimate_marker_corner_scale: bool | None = None


def pnp_per_image(names: list[str], marker_ids: list[np.ndarray], corners_px: list[np.ndarray], marker_map,
                  camera, skipped: list[tuple[str, str]], min_markers: int = 1,
                  sigma_px: list[np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, Residuals]:
    """Whole-map PnP of every image: (T_cam_target (u, 4, 4), indices of the u used images, PnP residuals).

    Images with fewer than ``min_markers`` markers or a failed PnP are appended to ``skipped`` with the reason.
    ``sigma_px``: per image the (k, P) corner noise [px] that weights its PnP (None: unweighted).
    """
    poses, used, per_image = [], [], []
    sigmas = sigma_px if sigma_px is not None else [None] * len(names)
    for i, (name, ids, corners, sig) in enumerate(zip(names, marker_ids, corners_px, sigmas, strict=True)):
        if len(ids) < min_markers:
            skipped.append((name, f"fewer than {min_markers} markers"))
            continue
        pnp = pnp_marker_map(ids, corners, marker_map, camera, sigma_px=sig)
        if not pnp.ok:
            skipped.append((name, f"PnP failed: {pnp.reason}"))
            continue
        poses.append(pnp.T_cam_target)
        used.append(i)
        per_image.append((name, pnp.marker_ids, pnp.residuals_px))
    T = np.stack(poses) if poses else np.zeros((0, 4, 4))
    return T, np.array(used, int), Residuals.from_markers(per_image)


#: PnP passes of the staged marker-corner scale at most (s re-estimated between them); stop when s moves less
STAGED_SCALE_PASSES = 4
STAGED_SCALE_TOLERANCE = 1e-5


def marker_corner_scale_step(observations: list, T_cam_target: np.ndarray, marker_map, camera,  # noqa: ANN001
                             scale: float, weighted: bool = True) -> tuple[float, int]:
    """The Gauss-Newton step of the marker-corner scale s at fixed per-image poses: (ds, marker corners used).

    Marker corner c of marker m sits at ``centre_m + s (corner - centre_m)`` (:func:`fgcal.vision.boards.
    marker_corner_offsets`); the step minimises the (``weighted``: 1/σ²) squared reprojection residuals of the
    marker corners of ``observations`` (one per pose of ``T_cam_target``) over s alone. Corners beyond 5x their
    image's median residual (a PnP outlier) are left out."""
    num = den = 0.0
    n = 0
    known = set(marker_map.T_target_marker)
    for o, T in zip(observations, T_cam_target, strict=True):
        ids = np.asarray(o.marker_ids, int)
        sel = is_marker_corner_id(ids) & np.isin(ids, list(known))
        if not sel.any():
            continue
        ids_m = ids[sel]
        d = marker_corner_offsets(marker_map, ids_m)
        pts = marker_map.corners_target(ids_m.tolist())[:, 0] + (scale - 1.0) * d
        p_cam = pts @ T[:3, :3].T + T[:3, 3]
        front = p_cam[:, 2] > 0
        uv, J_p, _ = project_points(p_cam[front], camera.intrinsics, camera.model, jacobians=True)
        r = uv - o.corners_px[sel][front, 0]
        J_s = (J_p @ (d[front] @ T[:3, :3].T)[:, :, None])[:, :, 0]
        length = np.linalg.norm(r, axis=1)
        ok = length <= 5.0 * max(float(np.median(length)), 1e-9)
        w = 1.0 / np.asarray(o.sigma_px[sel][front, 0], float) ** 2 if weighted else np.ones(len(r))
        w = w[ok]
        num += float(np.sum(w[:, None] * J_s[ok] * r[ok]))
        den += float(np.sum(w[:, None] * J_s[ok] ** 2))
        n += int(ok.sum())
    return (-num / den if den > 0 else 0.0), n


def staged_marker_corner_scale(problem: VisionProblem, cal_images: np.ndarray, marker_map, opts: StagedOptions,  # noqa: ANN001
                               sigmas: list | None) -> float | None:
    """The staged pipeline's marker-corner scale s (a ChArUco ``features: both`` map): whole-map PnP per image
    with the marker corners at s, s re-estimated at those poses (:func:`marker_corner_scale_step`), until it moves
    by less than :data:`STAGED_SCALE_TOLERANCE` (:data:`STAGED_SCALE_PASSES` PnP passes at most). None when s is
    not estimated (``opts.estimate_marker_corner_scale`` False, or None and the calibration images do not hold
    both kinds: :func:`fgcal.vision.boards.determines_marker_corner_scale`)."""
    obs = [problem.observations[i] for i in cal_images]
    asked = opts.estimate_marker_corner_scale
    if asked is False or marker_map.points_per_feature != 1 or not determines_marker_corner_scale(
            o.marker_ids for o in obs):
        return None
    scale = 1.0
    names = [problem.image_names[i] for i in cal_images]
    for _ in range(STAGED_SCALE_PASSES):
        T, used, _ = pnp_per_image(names, [o.marker_ids for o in obs], [o.corners_px for o in obs],
                                   scaled_marker_map(marker_map, scale), problem.camera, [], opts.min_markers, sigmas)
        ds, _ = marker_corner_scale_step([obs[j] for j in used], T, marker_map, problem.camera, scale,
                                         opts.weight_corners)
        scale += ds
        if abs(ds) < STAGED_SCALE_TOLERANCE:
            break
    return float(scale)


def solve_staged(problem: VisionProblem, options: StagedOptions | None = None) -> CalibrationResult:
    """Run the paper's staged pipeline on the calibration images of ``problem``."""
    opts = options or StagedOptions()
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    cal_images = problem.images_of(calibration=True)
    if not len(cal_images):
        raise SolveError("staged: the problem has no calibration images (every image is a validation image or was "
                         "skipped); mark some samples.csv rows 'calibration'")
    skipped: list[tuple[str, str]] = list(problem.skipped)
    cam = problem.camera
    mm = problem.marker_map
    sigmas = [problem.observations[i].sigma_px for i in cal_images] if opts.weight_corners else None
    # 2. marker map
    if opts.estimate_marker_map and not mm.rigid:   # a rigid board's geometry is known: whole-board PnP only
        det = Detections.from_lists([problem.observations[i].marker_ids for i in cal_images],
                                    [problem.observations[i].corners_px for i in cal_images],
                                    [problem.image_names[i] for i in cal_images])
        # the nominal (designed) geometry starts the bundle adjustment: the co-visibility pose graph of small,
        # far markers is too noisy to start from (it left the BA in a local minimum at 3x the corner noise)
        mres = estimate_marker_map(det, cam, mm.marker_length, mm.dictionary, reference_marker=mm.reference_marker,
                                   initial_map=mm, sigma_px=None if sigmas is None else np.concatenate(sigmas))
        marker_map = replace(mm, T_target_marker={**mm.T_target_marker, **mres.marker_map.T_target_marker})
        map_rms = mres.rms_px
    else:
        marker_map, map_rms = mm, float("nan")
    timings["marker_map"] = time.perf_counter() - t0
    # 3. PnP per image (a ChArUco both map: the marker corners at the estimated marker-corner scale)
    t1 = time.perf_counter()
    mc_scale = staged_marker_corner_scale(problem, cal_images, marker_map, opts, sigmas)
    T_cam_target, used, residuals = pnp_per_image(
        [problem.image_names[i] for i in cal_images], [problem.observations[i].marker_ids for i in cal_images],
        [problem.observations[i].corners_px for i in cal_images],
        marker_map if mc_scale is None else scaled_marker_map(marker_map, mc_scale), cam, skipped, opts.min_markers,
        sigmas)
    used = cal_images[used]
    if len(used) < 3:
        raise SolveError(f"staged: only {len(used)} calibration images gave a PnP pose; need at least 3")
    timings["pnp"] = time.perf_counter() - t1
    # 4. hand-eye with the nominal kinematics
    t2 = time.perf_counter()
    configs = problem.config_of_image[used]
    Q = problem.joints[configs]
    T_base_tool_nominal = problem.robot.fk(Q)
    setup = problem.setup
    T_base_side, T_tool_side, he = handeye_for_setup(setup, T_base_tool_nominal, T_cam_target, opts.handeye_method)
    transforms = setup.named(T_base_side, T_tool_side)
    # 5. eq. (36), either setup
    T_meas = setup.T_base_tool(T_cam_target, T_base_side, T_tool_side)
    timings["hand_eye"] = time.perf_counter() - t2
    # average repeated frames of one configuration
    uniq = np.unique(configs)
    T_cfg = np.stack([average_pose(T_meas[configs == c])[0] for c in uniq])
    Q_cfg = problem.joints[uniq]
    # 6. the paper's identification
    t3 = time.perf_counter()
    ident = identify(problem.robot, Q_cfg, T_cfg, max_iterations=opts.max_iterations, damping=opts.damping)
    timings["identification"] = time.perf_counter() - t3
    timings["total"] = time.perf_counter() - t0
    robot = replace(ident.robot, source=f"calibrated by fgcal (staged) from {problem.robot.name}")
    names = robot.parameter_names()
    values, sig = ident.parameters, np.full(len(names), np.nan)
    if mc_scale is not None:     # the map stays unscaled (the graph's start); predictions apply s by this name
        names, values, sig = [*names, MARKER_CORNER_SCALE_NAME], np.r_[values, mc_scale], np.r_[sig, np.nan]
    history = [Iteration(h.iteration, h.cost, "pose residual sum of squares", "rad^2 + m^2",
                         {"position_mean_mm": h.calibration.position_mean_mm,
                          "orientation_mean_deg": h.calibration.orientation_mean_deg, "update_norm": h.update_norm,
                          "step_fraction": h.step_fraction, "damping": h.damping})
               for h in ident.history]
    return CalibrationResult(
        method="staged", setup=problem.setup, kind=Kind.CAMERA, robot=robot, robot_nominal=problem.robot,
        converged=ident.converged, status=ident.status,
        message=f"POE least squares: {ident.status} after {ident.iterations} iterations",
        transforms=transforms, marker_map=marker_map, camera=cam, parameter_names=names,
        parameter_values=values, parameter_sigmas=sig,
        identifiability=ident.identifiability, history=history, residuals=residuals,
        metrics={"reprojection_rms_px": residuals.rms(), "marker_map_rms_px": map_rms,
                 "hand_eye_consistency_mean_mm": float(he.mean_position_mm),
                 "hand_eye_consistency_mean_deg": float(he.mean_rotation_deg),
                 "n_images": len(used), "n_configurations": len(uniq),
                 "corner_weights": "noise model" if opts.weight_corners else "uniform",
                 "identification_residual_mean_mm": ident.history[-1].calibration.position_mean_mm},
        skipped=skipped, timings=timings, options=asdict(opts), error_model=ErrorModel("poe", robot.n_joints))
