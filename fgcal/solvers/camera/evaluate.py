"""Scoring a calibration on its validation configurations (same code for every method).

* Without truth: the reprojection error of the validation images predicted by the calibrated model from
  the joint readings alone (no per-image pose is fitted) — measurable on real data.
* With truth (simulated data): the paper's ΔP / ΔR (eqs. 37–38), RMS, max and per-axis errors of the tool
  pose predicted from the readings against the true tool pose. The base and tool frames are conventions
  that no camera measurement fixes (the gauge), so predictions and truth are compared after a rigid
  base / tool registration ``T_true ≈ G · T_pred · H``. Two registrations are reported:

  - ``validation_vs_truth`` (the kinematic accuracy): G and H are fitted on the *calibration*
    configurations only (true vs. predicted poses, AX = ZB) and applied unchanged to the validation
    configurations — no validation data enter the registration;
  - ``validation_vs_truth_cell``: G and H come from the method's own hand-eye estimate
    (``G = T_base_cam_true · T_base_cam_est⁻¹``, ``H = T_tool_target_est · T_tool_target_true⁻¹``), i.e.
    what the calibrated cell predicts about where the target goes (hand-eye errors included).

  The nominal model is scored with the same registrations.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from fgcal.factors.keys import MARKER_CORNER_SCALE_NAME
from fgcal.factors.projection import intrinsics_vector
from fgcal.factors.reprojection import ChainState, CornerBatch, reprojection_residual
from fgcal.kinematics.lie import inv_se3, log_so3
from fgcal.kinematics.setup import Setup
from fgcal.metrics import per_axis_orientation_errors_deg, per_axis_position_errors_mm, summarize_errors
from fgcal.records.camera_evaluation import CameraEvaluation, PredictedError, TruthErrors
from fgcal.records.problem import VisionProblem
from fgcal.records.result import CalibrationResult
from fgcal.records.scales import MarkerCornerScale


def _sides(result: CalibrationResult, setup: Setup) -> tuple[np.ndarray, np.ndarray]:
    """(camera side, target side) transforms of a result."""
    return result.transforms[setup.camera_side], result.transforms[setup.target_side]


def estimated_marker_corner_scale(result: CalibrationResult) -> tuple[float, float] | None:
    """(s, its 1σ) of a solve that estimated the marker-corner scale (ChArUco ``features: both``: the parameter
    ``marker_corner_scale``; σ NaN before the covariance), else None."""
    names = list(getattr(result, "parameter_names", []) or [])
    if MARKER_CORNER_SCALE_NAME not in names:
        return None
    k = names.index(MARKER_CORNER_SCALE_NAME)
    sig = result.parameter_sigmas[k] if len(result.parameter_sigmas) > k else float("nan")
    return float(result.parameter_values[k]), float(sig)


def estimated_scale_metrics(result: CalibrationResult, **extra: Any) -> MarkerCornerScale | None:
    """The marker-corner scale of a solve that estimated it (its estimate and 1σ; ``extra``: more fields of
    :class:`~fgcal.records.scales.MarkerCornerScale`), None if it did not."""
    est = estimated_marker_corner_scale(result)
    if est is None:
        return None
    s, sig = est
    return MarkerCornerScale(scale=s, scale_percent=100.0 * (s - 1.0), sigma=sig, sigma_percent=100.0 * sig,
                             estimated=True, **extra)


def predicting_marker_map(result: CalibrationResult):  # noqa: ANN201 - MarkerMap
    """The target map a result predicts with: its marker map, with the estimated marker-corner scale applied to
    the marker corners (:func:`fgcal.vision.boards.scaled_marker_map`)."""
    from fgcal.vision.boards import scaled_marker_map

    est = estimated_marker_corner_scale(result)
    return result.marker_map if est is None else scaled_marker_map(result.marker_map, est[0])


def prediction_residuals(result: CalibrationResult, problem: VisionProblem, images: Sequence[int]
                         ) -> dict[int, np.ndarray]:
    """Residuals [px] of images predicted from their joint readings alone by a calibrated model.

    No per-image pose and no joint correction is fitted: the corners are predicted by the result's robot (FK of
    the readings, with its compliance), hand-eye, marker map (with its estimated printed size) and camera.
    Corners of markers the result's map does not hold, and corners an outlier stage left out (zero weight),
    are not scored. An estimated marker-corner scale moves the marker corners (:func:`predicting_marker_map`).
    Returns image index -> (k, 2) predicted minus measured [px] (images without a usable corner are absent). All
    images in one vectorised batch.
    """
    from fgcal.vision.observations import DROPPED_SIGMA_PX, ImageCorners

    if result.marker_map is None or result.robot is None or not len(images):
        return {}
    camera = result.camera if result.camera is not None else problem.camera
    local = result.marker_map.feature_points_local()   # the estimated printed size, if any
    mm = predicting_marker_map(result)
    units, kept, usable = [], [], []
    for i in images:
        obs = problem.observations[i]
        known = np.isin(obs.marker_ids, result.marker_map.ids)
        if not known.any():
            continue
        # unit sigmas: the residual comes back in pixels (reprojection_residual whitens by the batch's sigma)
        units.append(ImageCorners(obs.marker_ids[known], obs.corners_px[known], np.ones(obs.sigma_px[known].shape)))
        usable.append(obs.sigma_px[known].reshape(-1) < DROPPED_SIGMA_PX)
        kept.append(int(i))
    if not units:
        return {}
    Q = problem.joints[[problem.config_of_image[i] for i in kept]]
    r, batch = _chain_residuals(units, local, mm, result.robot, Q, _sides(result, problem.setup), camera,
                                problem.setup)
    usable = np.concatenate(usable)
    mine = [(batch.config_slot == b) & usable for b in range(len(kept))]      # one slot per image
    return {i: r[m] for i, m in zip(kept, mine, strict=True) if m.any()}


def _chain_residuals(units: list, local: np.ndarray, marker_map, robot, Q: np.ndarray,  # noqa: ANN001
                     sides: tuple[np.ndarray, np.ndarray], camera, setup: Setup) -> tuple[np.ndarray, CornerBatch]:
    """(K, 2) predicted minus measured [px] of the corners of ``units`` (ImageCorners with unit sigmas, one
    configuration slot each, joints ``Q`` (B, n)) through the whole chain, and their batch."""
    batch = CornerBatch.from_images(units, local)
    st = ChainState(robot.twists, robot.T_home, robot.effective_joints(Q), sides[0], sides[1],
                    np.stack([marker_map.T_target_marker[m] for m in batch.marker_ids]),
                    intrinsics_vector(camera), camera_model=camera.model)
    r, _ = reprojection_residual(st, batch, setup, "none")
    return r.reshape(-1, 2), batch


def corner_residuals(problem: VisionProblem, images: Sequence[int], robot, transforms: dict,  # noqa: ANN001
                     *, camera=None, marker_map=None, joints: np.ndarray | None = None  # noqa: ANN001
                     ) -> dict[int, np.ndarray]:
    """Residuals [px] of every corner of ``images`` for a model given outright, e.g. the truth of a simulation.

    The corners are predicted through the whole chain: ``robot`` (its compliance included) at ``joints`` ((number
    of configurations, n) per configuration; default the problem's readings), the two hand-eye poses of
    ``transforms`` by name (``problem.setup.hand_eye_names``, e.g. ``problem.truth``), ``marker_map`` and ``camera``
    (default the problem's). No pose is fitted. Unlike :func:`prediction_residuals` nothing is left out: image i ->
    (k, P, 2) predicted minus measured in the order of ``problem.observations[i].corners_px`` (corners an outlier
    stage left out included, see :meth:`fgcal.vision.observations.ImageCorners.kept`).

    Raises:
        InputError: an image holds a marker that ``marker_map`` does not.
    """
    from fgcal.errors import InputError
    from fgcal.vision.observations import ImageCorners

    camera = problem.camera if camera is None else camera
    marker_map = problem.marker_map if marker_map is None else marker_map
    images = [int(i) for i in images]
    if not images:
        return {}
    obs = [problem.observations[i] for i in images]
    for i, o in zip(images, obs, strict=True):
        unknown = sorted(set(np.asarray(o.marker_ids).tolist()) - set(np.asarray(marker_map.ids).tolist()))
        if unknown:
            raise InputError(f"corner_residuals: image {i} holds markers {unknown[:5]} that the marker map does not")
    units = [ImageCorners(o.marker_ids, o.corners_px, np.ones(o.sigma_px.shape)) for o in obs]
    Q = np.asarray(problem.joints if joints is None else joints, float)[[problem.config_of_image[i] for i in images]]
    sides = (transforms[problem.setup.camera_side], transforms[problem.setup.target_side])
    r, batch = _chain_residuals(units, marker_map.feature_points_local(), marker_map, robot, Q, sides, camera,
                                problem.setup)
    return {i: r[batch.config_slot == b].reshape(np.shape(o.corners_px))            # one slot per image
            for b, (i, o) in enumerate(zip(images, obs, strict=True))}


def per_image_rms_px(residuals: dict[int, np.ndarray]) -> dict[int, float]:
    """RMS [px] of each image's residual vectors' lengths."""
    return {i: float(np.sqrt(np.mean(np.sum(r * r, axis=1)))) for i, r in residuals.items()}


def validation_reprojection(result: CalibrationResult, problem: VisionProblem) -> CameraEvaluation | None:
    """Reprojection [px] of the validation images predicted from their readings with the calibrated model:
    overall RMS, median per-image RMS, and the per-image RMS by image name (None without validation corners)."""
    res = prediction_residuals(result, problem, problem.images_of(calibration=False))
    if not res:
        return None
    cat = np.concatenate(list(res.values()))
    rms = per_image_rms_px(res)
    return CameraEvaluation(float(np.sqrt(np.mean(np.sum(cat * cat, axis=1)))), float(np.median(list(rms.values()))),
                            len(rms), {problem.image_names[i]: v for i, v in rms.items()})


def _scored_rows(result: CalibrationResult, problem: VisionProblem, i: int) -> np.ndarray:
    """(n,) indices into image i's features of the rows :func:`prediction_residuals` scores (P = 1 targets)."""
    from fgcal.vision.observations import DROPPED_SIGMA_PX

    obs = problem.observations[i]
    usable = np.isin(obs.marker_ids, result.marker_map.ids) & (obs.sigma_px.max(axis=1) < DROPPED_SIGMA_PX)
    return np.flatnonzero(usable)


def reprojection_by_kind(result: CalibrationResult, problem: VisionProblem, images: Sequence[int]
                         ) -> dict[str, float]:
    """Predicted-from-readings reprojection RMS [px] of ``images`` per feature kind (``saddle``, ``edge``,
    ``subpix``) of a target with single-point features of several kinds (ChArUco ``features: both``); {} else."""
    if result.marker_map is None or result.marker_map.points_per_feature != 1:
        return {}
    kinds = {str(k) for i in images for k in problem.observations[i].kinds()}
    if len(kinds) < 2:
        return {}
    sq: dict[str, list[np.ndarray]] = {}
    for i, r in prediction_residuals(result, problem, images).items():
        rows = _scored_rows(result, problem, i)
        if len(rows) != len(r):
            continue
        for kind in set(problem.observations[i].kinds()[rows]):
            sq.setdefault(str(kind), []).append(np.sum(r[problem.observations[i].kinds()[rows] == kind] ** 2, axis=1))
    return {k: float(np.sqrt(np.mean(np.concatenate(v)))) for k, v in sorted(sq.items())}


def quad_scale(measured: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    """Least-squares scale terms of measured marker quads about the reference quads' centres: (Σ (m − c)·(r − c),
    Σ |r − c|²) over the quads (k, 4, 2); their ratio is the pooled scale (measured / reference size)."""
    c = reference.mean(axis=1, keepdims=True)
    return float(np.sum((measured - c) * (reference - c))), float(np.sum((reference - c) ** 2))


def marker_corner_scale(result: CalibrationResult, problem: VisionProblem, images: Sequence[int]
                        ) -> MarkerCornerScale | None:
    """The response bias of marker corners (ChArUco ``features: both``): the scale of each measured marker quad
    about its predicted centre against the predicted quad (:func:`quad_scale`), pooled by least squares over every
    marker of ``images`` whose 4 corners are scored. With the board's pose carried by the saddle corners, a value
    below 1 is marker corners that come out too close to the marker centre (the shrink of edge-refined corners
    under a non-linear camera response, docs/targets.md). None without marker corners.

    Returns a :class:`~fgcal.records.scales.MarkerCornerScale` (``scale``, ``scale_percent``, ``n_markers``,
    ``estimated``, ...): with the scale a variable of the solve
    (:func:`estimated_marker_corner_scale`) ``scale`` is the estimate, with ``sigma`` / ``sigma_percent`` its 1σ,
    and ``residual_scale_percent`` what the measured quads still differ by after it (about 0); else ``scale`` is
    the measured quads' scale against the predicted ones (scale [-]: measured / predicted size) and ``note`` says
    why it was not estimated. Also ``edge_shift_px`` (:func:`edge_shift_px`: the scale as one shift b of every
    marker's size in pixels, scale = 1 + b / side, over the quads weighted as the solve weighs them: size² / σ²),
    ``median_side_px`` (the predicted quads' mean side) and
    ``residual_scale_percent_by_outcome`` (``edge``: quads of 4 edge-refined corners, ``subpix``: with a subpix
    fallback; what each still differs by, docs/targets.md: the fallback corners shrink more)."""
    from fgcal.vision.boards import is_marker_corner_id, marker_of_corner_id

    if result.marker_map is None or result.marker_map.points_per_feature != 1:
        return None
    num = den = 0.0
    n = 0
    sides, dens, outcome, nums, wts = [], [], [], [], []
    for i, r in prediction_residuals(result, problem, images).items():
        rows = _scored_rows(result, problem, i)
        obs = problem.observations[i]
        if len(rows) != len(r):
            continue
        ids = obs.marker_ids[rows]
        meas = obs.corners_px[rows, 0, :]
        is_m = is_marker_corner_id(ids)
        markers, counts = np.unique(marker_of_corner_id(ids[is_m]), return_counts=True)
        kinds = obs.kinds()[rows]
        for m in markers[counts == 4]:
            sel = is_m & (marker_of_corner_id(ids) == m)
            pred = meas[sel] + r[sel]
            a, b = quad_scale(meas[sel][None], pred[None])
            num, den, n = num + a, den + b, n + 1
            sides.append(float(np.mean(np.linalg.norm(pred - np.roll(pred, 1, axis=0), axis=1))))
            nums.append(a)
            dens.append(b)
            wts.append(b / float(np.mean(obs.sigma_px[rows][sel] ** 2)))     # the solve's weight of the quad
            outcome.append("edge" if np.all(kinds[sel] == "edge") else "subpix")
    if n == 0 or den <= 0:
        return None
    measured = num / den
    side, d, a_q, kind, w = np.array(sides), np.array(dens), np.array(nums), np.array(outcome), np.array(wts)
    by_outcome = {k: 100.0 * (float(a_q[kind == k].sum() / d[kind == k].sum()) - 1.0)
                  for k in ("edge", "subpix") if np.any(kind == k) and d[kind == k].sum() > 0}
    extra = {"median_side_px": float(np.median(side)), "residual_scale_percent_by_outcome": by_outcome}
    est = estimated_scale_metrics(result, n_markers=n, residual_scale_percent=100.0 * (measured - 1.0), **extra)
    if est is None:
        saddle = any(np.any(~is_marker_corner_id(problem.observations[i].marker_ids)) for i in images)
        why = ("measured after the solve, not a variable of it (the staged PnP, or estimate_marker_corner_scale="
               "False)" if saddle else
               "measured after the solve; not estimated: without saddle corners the marker corners alone do not "
               "determine it (held at 1)")
        return MarkerCornerScale(scale=measured, scale_percent=100.0 * (measured - 1.0), n_markers=n, estimated=False,
                                 edge_shift_px=edge_shift_px(measured, side, w), **extra, note=why)
    return replace(est, edge_shift_px=edge_shift_px(est.scale, side, w))


def edge_shift_px(scale: float, side_px: np.ndarray, weight: np.ndarray) -> float:
    """A marker-corner scale as one shift b [px] of every marker's size (scale = 1 + b / side: each edge moved by
    b / 2 px whatever the marker's size in the image — a response bias of constant width, as the renders show it,
    docs/targets.md): b = (scale − 1) / the weighted mean of 1 / side over the quads (side_px: each quad's mean side
    [px]; weight: its weight in the pooled scale, :func:`quad_scale`'s second term). A marker of side L then shrinks
    by about b / L."""
    inv = float(np.sum(weight / side_px) / np.sum(weight))
    return float((scale - 1.0) / inv)


def _registration_from_handeye(result: CalibrationResult, problem: VisionProblem) -> tuple[np.ndarray, np.ndarray]:
    truth, s = problem.truth, problem.setup
    base_est, tool_est = result.transforms[s.base_side], result.transforms[s.tool_side]
    return truth[s.base_side] @ inv_se3(base_est), tool_est @ inv_se3(truth[s.tool_side])


def registration_to_truth(robot, problem: VisionProblem) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """G, H with FK_true(q_true) ≈ G · FK_pred(q_read) · H on the calibration configurations (AX = ZB)."""
    from fgcal.solvers.core.handeye import handeye_eye_to_hand

    cal = np.nonzero(problem.is_calibration)[0]
    A = robot.fk(problem.joints[cal])
    B = problem.truth["robot"].fk(problem.truth["joints"][cal])
    G, H_inv, _ = handeye_eye_to_hand(B, A, refine=True, sigma_position_m=1e-4, sigma_rotation_rad=1e-4)
    return G, inv_se3(H_inv)


def _score(T_true: np.ndarray, T_pred: np.ndarray) -> dict:
    s = summarize_errors(T_true, T_pred)
    axis = np.abs(per_axis_position_errors_mm(T_true, T_pred)).mean(axis=0)
    about = np.abs(per_axis_orientation_errors_deg(T_true, T_pred)).mean(axis=0)
    return {**s.to_dict(), "position_mean_abs_xyz_mm": axis.tolist(), "orientation_mean_abs_xyz_deg": about.tolist()}


def tool_pose_errors(result: CalibrationResult, problem: VisionProblem, robot=None,
                     registration: str = "fitted") -> dict | None:
    """Validation ΔP / ΔR against truth (see module docstring); None without truth or validation configs.

    ``registration``: ``"fitted"`` (on the calibration configurations) or ``"handeye"`` (the method's own).
    """
    truth = problem.truth
    if not truth or "robot" not in truth or "joints" not in truth:
        return None
    val = np.nonzero(~problem.is_calibration)[0]
    if len(val) == 0:
        return None
    robot = result.robot if robot is None else robot
    if registration == "fitted":
        G, H = registration_to_truth(robot, problem)
    else:
        G, H = _registration_from_handeye(result, problem)
    T_pred = G @ robot.fk(problem.joints[val]) @ H
    out = _score(truth["robot"].fk(truth["joints"][val]), T_pred)
    if registration == "handeye":
        out["hand_eye_error_position_mm"] = float(1e3 * np.linalg.norm(G[:3, 3]))
        out["hand_eye_error_rotation_deg"] = float(np.degrees(np.linalg.norm(log_so3(G[:3, :3]))))
    return out


def _error_model(result: CalibrationResult, problem: VisionProblem):
    """The result's error model when its parameters are not the twists themselves (``free_twists``), else None."""
    model = result.error_model
    return None if model is None or model.free_twists else model


def predicted_tool_position_sigma_mm(result: CalibrationResult, problem: VisionProblem) -> dict | None:
    """Predicted 1-sigma [mm] of where the tool (the target origin) is seen in the camera frame at each
    validation reading, from the covariance of twists and hand-eye: the gauge-free prediction of the cell.

    ``σ = sqrt(tr(J Σ Jᵀ))`` with J the Jacobian of the target origin in the camera frame w.r.t. the twists
    and the two hand-eye poses (the chain of :mod:`fgcal.factors.reprojection`).
    """
    from fgcal.factors.reprojection import chain_points

    val = np.nonzero(~problem.is_calibration)[0]
    if result.covariance is None or result.robot is None or len(val) == 0:
        return None
    model = _error_model(result, problem)
    n6 = 6 * result.robot.n_joints if model is None else model.n_params
    C = result.covariance[: n6 + 12, : n6 + 12]
    cam_side, target_side = _sides(result, problem.setup)
    ref = problem.marker_map.reference_marker
    batch = CornerBatch(len(val), np.array([ref]), np.arange(len(val)), np.zeros(len(val), int),
                        np.zeros((len(val), 3)), np.zeros((len(val), 2)), np.ones(len(val)))
    st = ChainState(result.robot.twists, result.robot.T_home, result.robot.effective_joints(problem.joints[val]),
                    cam_side, target_side, np.eye(4)[None], np.zeros(9))
    _, jac = chain_points(st, batch, problem.setup, jacobians=True)
    if model is not None:   # an error model's δ instead of the twists: chain its Jacobian (docs/error-models.md)
        d = np.asarray(result.parameter_values[: model.n_params], float)
        jac["twists"] = jac["twists"] @ model.twist_jacobian(problem.robot, d) + np.einsum(
            "kin,knp->kip", jac["q"], model.joint_parameter_jacobian(problem.robot, d, problem.joints[val]))
    # parameter order of the graph: twists, base-side pose, tool-side pose
    base_side, tool_side = ("target_side", "cam_side") if problem.setup.camera_on_tool else \
        ("cam_side", "target_side")
    J = np.concatenate([jac["twists"], jac[base_side], jac[tool_side]], axis=2)   # (m, 3, 6n + 12)
    sig = 1e3 * np.sqrt(np.clip(np.einsum("mij,jk,mik->m", J, C, J), 0, None))
    return {"mean_mm": float(sig.mean()), "max_mm": float(sig.max()), "per_pose_mm": sig.tolist()}


def predicted_validation_error_mm(result: CalibrationResult, problem: VisionProblem) -> dict | None:
    """The registered validation ΔP the solve's covariance predicts (:mod:`fgcal.solvers.core.prediction`, the quantity
    ``fgcal plan`` predicts): ``{mean_mm, max_mm, per_pose_mm}`` at the validation readings, the registration
    fitted on the calibration readings; None without a covariance of the kinematic parameters or validation data.
    ``mean_mm`` is comparable with ``validation_vs_truth.position_mean_mm``."""
    from fgcal.kinematics.chain import identification_jacobian, prefix_products
    from fgcal.solvers.core.prediction import QUANTITY, predicted_validation_error

    val, cal = np.nonzero(~problem.is_calibration)[0], np.nonzero(problem.is_calibration)[0]
    if result.covariance is None or result.robot is None or len(val) == 0 or len(cal) == 0:
        return None
    model = _error_model(result, problem)
    robot = result.robot
    if model is None:
        names = [f"{j}.{c}" for j in robot.joint_names for c in ("wx", "wy", "wz", "vx", "vy", "vz")]

        def jacobian(Q: np.ndarray) -> np.ndarray:
            Qe = robot.effective_joints(Q)
            return identification_jacobian(robot.twists, None, Qe, prefix_products(robot.twists, Qe))
    else:
        names = model.parameter_names(problem.robot)
        d = np.asarray(result.parameter_values[: model.n_params], float)

        def jacobian(Q: np.ndarray) -> np.ndarray:
            return model.jacobian(problem.robot, d, Q)
    p = len(names)
    if list(result.parameter_names[:p]) != names or result.covariance.shape[0] < p:
        return None
    C = result.covariance[:p, :p]
    out = predicted_validation_error(robot, jacobian, (C + C.T) / 2, problem.joints[cal], problem.joints[val],
                                     problem.joint_sigma_rad)
    return {**out, "quantity": QUANTITY}


def evaluate(result: CalibrationResult, problem: VisionProblem) -> CalibrationResult:
    """Record the scores of :func:`camera_evaluation` on ``result`` (in place) and return it."""
    result.set_camera_evaluation(camera_evaluation(result, problem))
    return result


def camera_evaluation(result: CalibrationResult, problem: VisionProblem) -> CameraEvaluation:
    """The scores beside the fit: the validation images' reprojection (:func:`validation_reprojection`, by corner
    kind), the calibration images' marker-corner scale, the predicted validation errors, the errors against the
    truth and the marker map's error against it (those a problem without truth or validation data has not: None)."""
    rep = validation_reprojection(result, problem) or CameraEvaluation()
    sigma = predicted_tool_position_sigma_mm(result, problem)
    pve = predicted_validation_error_mm(result, problem)
    tp = tool_pose_errors(result, problem)
    truth = {} if tp is None else {
        "vs_truth": TruthErrors.from_dict(tp),
        "vs_truth_nominal_model": TruthErrors.from_dict(tool_pose_errors(result, problem, problem.robot)),
        "vs_truth_cell": TruthErrors.from_dict(tool_pose_errors(result, problem, registration="handeye"))}
    return replace(rep, rms_px_by_kind=reprojection_by_kind(result, problem, problem.images_of(calibration=False))
                   or None,
                   marker_corner_scale=marker_corner_scale(result, problem, problem.images_of(calibration=True)),
                   predicted_position_sigma=None if sigma is None else PredictedError.from_dict(sigma),
                   predicted_error=None if pve is None else PredictedError.from_dict(pve),
                   marker_map_position_error_rms_mm=marker_map_position_error_rms_mm(result, problem), **truth)


def marker_map_position_error_rms_mm(result: CalibrationResult, problem: VisionProblem) -> float | None:
    """RMS [mm] of the estimated marker positions against the truth's (None without both)."""
    if not problem.truth.get("markers") or result.marker_map is None:
        return None
    errs = [np.linalg.norm(result.marker_map.T_target_marker[m][:3, 3] - T[:3, 3])
            for m, T in problem.truth["markers"].items() if m in result.marker_map.T_target_marker]
    return float(1e3 * np.sqrt(np.mean(np.square(errs)))) if errs else None
