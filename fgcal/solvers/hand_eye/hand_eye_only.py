"""Hand-eye calibration when the robot reports tool poses instead of joints (no kinematic calibration).

Both setups (:class:`fgcal.kinematics.setup.Setup`): eye-to-hand solves T_base_cam and T_tool_target,
eye-in-hand T_base_target and T_tool_cam (the *base side* and the *tool side*).

* ``staged``: PnP of the target per calibration image, then AX = ZB
(:func:`fgcal.solvers.core.handeye.handeye_for_setup`).
* ``graph``: one GTSAM graph over the two hand-eye transforms and every calibration image's T_base_tool (a
  Pose3 tied to the robot's report by a prior), with every detected corner as a reprojection factor — the raw
  corners, not the PnP poses, drive the estimate. Initialised from the staged solution.

Both are scored on the validation images (the dataset's ``split`` column, or a seeded random split), which do
not enter the solve: held-out reprojection with the *reported* tool poses [px], and the consistency of the
camera-implied tool pose (eq. 36) with the reported one [mm, deg].

Before a result is returned the frames are checked (:mod:`fgcal.solvers.hand_eye.hand_eye_frames`): when the hand-eye
consistency is poor and the inverted tool poses (T_tool_base), the other setup or millimetres fit clearly
better, a :class:`~fgcal.errors.SolveError` says which one fits instead of returning a silently wrong hand-eye.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Collection, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from functools import partial

import gtsam
import numpy as np

from fgcal.errors import InputError, SolveError
from fgcal.factors import keys as K
from fgcal.factors.projection import camera_from_intrinsics, intrinsics_vector
from fgcal.factors.robust import Loss, parse_loss
from fgcal.factors.tool_pose import tool_pose_residual
from fgcal.io.dataset import NOISE_DEFAULTS, Kind, require_calibration_data
from fgcal.kinematics.lie import inv_se3, log_so3
from fgcal.kinematics.setup import Setup, get_setup
from fgcal.records.camera_evaluation import CameraEvaluation
from fgcal.records.result import CalibrationResult, Residuals
from fgcal.records.solve_state import SolveState
from fgcal.records.validation import SplitCounts, Validation
from fgcal.records.warnings import Warnings
from fgcal.solvers.camera.evaluate import estimated_scale_metrics, predicting_marker_map
from fgcal.solvers.camera.staged import pnp_per_image
from fgcal.solvers.core import noise
from fgcal.solvers.core.handeye import handeye_for_setup
from fgcal.solvers.core.lm import levenberg_marquardt
from fgcal.solvers.hand_eye.hand_eye_cv import (
    can_cross_validate,
    check_tool_pose_prior,
    cv_folds,
    select_tool_prior,
)
from fgcal.solvers.hand_eye.hand_eye_frames import FrameCheck, check_frames_or_raise, consistency
from fgcal.solvers.hand_eye.hand_eye_memo import SolveMemo, digest
from fgcal.vision.boards import MARKER_CORNER_ID_BASE, chooses_features
from fgcal.vision.camera import Camera
from fgcal.vision.targets import MarkerMap

log = logging.getLogger(__name__)

@dataclass
class HandEyeProblem:
    """Images of a target with robot-reported tool poses, for either setup.

    Attributes:
        setup: the camera setup; camera: intrinsics; marker_map: the target.
        image_names, T_base_tool (m, 4, 4) [m], marker_ids (per image (k,)), corners_px (per image (k, 4, 2)).
        is_calibration: (m,) True for calibration images, False for held-out validation images.
        pixel_sigma_px: corner noise; tool_sigma_m / tool_sigma_rad: noise of the reported tool poses [m], [rad]
            (both 0: the poses held at the report; None: not declared, the graph chooses them by CV).
        camera_sigma: (4 + n,) std of the intrinsics (``Camera.intrinsics`` order) when fgcal calibrated them
            (else None).
        pose_id: (m,) the robot pose of each image (images at one pose stay together in every CV fold); None:
            each image its own pose.
        tool_pose_alternatives: per common column mistake (what, fix, image name -> T_base_tool [m]): the frame
            check tries them too (:func:`fgcal.io.pose_formats.alternative_readings`).
        memo: what the solves of this problem and its variants share (:mod:`fgcal.solvers.hand_eye.hand_eye_memo`;
            set by :func:`solve_hand_eye_problem` for one default solve; None: nothing is kept).
        corner_kinds: a ChArUco ``features: both`` board: image name -> feature id -> its kind (``saddle``, or
            ``edge`` / ``subpix`` for marker corners: the edge fit's outcome); keyed by name and id, so that any
            subset of the images and corners keeps it. None: every corner one kind.
        kind_pixel_sigma_px: the corner noise [px] of the marker-corner groups (``corners_edge``,
            ``corners_subpix``: :func:`fgcal.solvers.core.noise.corner_groups`) when the problem holds saddle and
            marker corners; a group not given has ``pixel_sigma_px`` (the saddle corners' ``corners`` group).
    """

    setup: Setup
    camera: Camera
    marker_map: MarkerMap
    image_names: list[str]
    T_base_tool: np.ndarray
    marker_ids: list[np.ndarray]
    corners_px: list[np.ndarray]
    is_calibration: np.ndarray | None = None
    pixel_sigma_px: float = NOISE_DEFAULTS.pixel_sigma_px
    tool_sigma_m: float | None = 1e-3
    tool_sigma_rad: float | None = 1e-3
    skipped: list[tuple[str, str]] = field(default_factory=list)
    camera_sigma: np.ndarray | None = None
    pose_id: np.ndarray | None = None
    tool_pose_alternatives: tuple = ()
    camera_warning: str = ""        # the intrinsics stage's lens-model misfit warning (CameraStage.model_warning)
    memo: SolveMemo | None = field(default=None, compare=False, repr=False)
    corner_kinds: dict[str, dict[int, str]] | None = None
    kind_pixel_sigma_px: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.setup = get_setup(self.setup)
        if self.is_calibration is None:
            self.is_calibration = np.ones(len(self.image_names), bool)
        self.is_calibration = np.asarray(self.is_calibration, bool)
        if self.pose_id is None:
            self.pose_id = np.arange(len(self.image_names))
        self.pose_id = np.asarray(self.pose_id)

    def indices(self, calibration: bool) -> np.ndarray:
        return np.flatnonzero(self.is_calibration == calibration)

    def corner_groups(self, images: Sequence[int] | None = None) -> dict[str, str]:
        """Corner kind -> noise group over ``images`` (default: the calibration images;
        :func:`fgcal.solvers.core.noise.corner_groups`: saddle and marker corners apart when both are there)."""
        if self.corner_kinds is None:
            return {"saddle": "corners"}
        idx = self.indices(calibration=True) if images is None else images
        kinds = {self.kind_of(i)[j] for i in idx for j in range(len(self.marker_ids[i]))}
        return noise.corner_groups(kinds)

    def kind_of(self, i: int) -> list[str]:
        """The kind of each feature of image ``i`` (``saddle`` where none is recorded)."""
        kinds = (self.corner_kinds or {}).get(self.image_names[i], {})
        return [kinds.get(int(f), "saddle") for f in self.marker_ids[i]]

    def corner_sigmas(self, i: int, groups: dict[str, str]) -> tuple[np.ndarray | float, list[str]]:
        """Image ``i``'s corner sigmas [px] (per corner, or the one ``pixel_sigma_px``) and each corner's group
        under ``groups`` (:meth:`corner_groups`)."""
        per = self.marker_map.points_per_feature
        names = [groups.get(k, "corners") for k in self.kind_of(i)] if self.corner_kinds is not None else \
            ["corners"] * len(self.marker_ids[i])
        names = [g for g in names for _ in range(per)]
        if all(g == "corners" for g in names):
            return self.pixel_sigma_px, names
        return np.array([self.pixel_sigma_px if g == "corners" else self.kind_pixel_sigma_px.get(
            g, self.pixel_sigma_px) for g in names]), names


# ---------------------------------------------------------------------------------------------------------
# validation

def reprojection(p: HandEyeProblem, T_base_side: np.ndarray, T_tool_side: np.ndarray, images: np.ndarray,
                 camera: Camera | None = None, marker_map: MarkerMap | None = None) -> Residuals:
    """Corner residuals [px] of the given images predicted through the *reported* tool poses and the hand-eye."""
    camera = camera or p.camera
    mm = marker_map or p.marker_map
    intr = intrinsics_vector(camera)
    per_image = []
    for i in images:
        if not len(p.marker_ids[i]):
            continue                    # every feature of this image rejected (outlier stage): nothing to score
        pts = _target_points(p, i, mm).reshape(-1, 3)
        r, _ = tool_pose_residual(T_base_side, p.T_base_tool[i], T_tool_side, pts, p.corners_px[i].reshape(-1, 2),
                                  intr, 1.0, setup=p.setup, camera_model=camera.model)
        per_image.append((p.image_names[i], p.marker_ids[i], r.reshape(-1, 2)))
    return Residuals.from_markers(per_image)


def _image_rms(p: HandEyeProblem, T_base_side: np.ndarray, T_tool_side: np.ndarray, i: int, camera: Camera,
               marker_map: MarkerMap) -> float:
    """``reprojection(p, T_base_side, T_tool_side, [i], camera, marker_map).rms()`` (the same arithmetic), without
    building the residual table: the CVs score their left-out images one at a time."""
    if not len(p.marker_ids[i]):
        return float("nan")
    r, _ = tool_pose_residual(T_base_side, p.T_base_tool[i], T_tool_side, _target_points(p, i, marker_map).reshape(
        -1, 3), p.corners_px[i].reshape(-1, 2), intrinsics_vector(camera), 1.0, setup=p.setup,
        camera_model=camera.model)
    r = r.reshape(-1, 2)
    return float(np.sqrt(np.mean(r[:, 0] ** 2 + r[:, 1] ** 2)))


def _target_points(p: HandEyeProblem, i: int, mm: MarkerMap | None = None) -> np.ndarray:
    """``mm.corners_target`` of image ``i``'s features (default: the problem's map), once per map and ids with
    ``p.memo`` (read-only: shared by every graph, memo key and score of the solve)."""
    mm = mm or p.marker_map
    ids = p.marker_ids[i]
    if p.memo is None:
        return mm.corners_target(list(ids))
    key = (id(mm), np.asarray(ids, np.int64).tobytes())
    hit = p.memo.points.get(key)
    if hit is None or hit[0] is not mm:
        pts = mm.corners_target(list(ids))
        pts.setflags(write=False)
        hit = p.memo.points[key] = (mm, pts)
    return hit[1]


def validation_metrics(p: HandEyeProblem, T_base_side: np.ndarray, T_tool_side: np.ndarray,
                       camera: Camera | None = None, marker_map: MarkerMap | None = None,
                       images: np.ndarray | None = None) -> dict:
    """Scores on the validation images (not used in the solve; ``images`` to score others), with the
    robot-reported tool poses.

    Keys: ``n_images``, ``images``; ``reprojection_rms_px`` (corners predicted through the reported tool pose
    and the hand-eye); ``position_*_mm`` / ``orientation_*_deg`` (mean, rms, max) between the reported tool
    pose and the one the camera implies (PnP + eq. 36). Empty dict without validation images.
    """
    camera = camera or p.camera
    mm = marker_map or p.marker_map
    val = p.indices(calibration=False) if images is None else np.asarray(images, int)
    if not len(val):
        return {}
    res = reprojection(p, T_base_side, T_tool_side, val, camera, mm)
    out = {"n_images": len(val), "images": [p.image_names[i] for i in val], "reprojection_rms_px": res.rms()}
    skipped: list[tuple[str, str]] = []
    T_ct, used, _ = _pnp(p, val, mm, camera, skipped)
    if len(used):
        dp, dr = consistency(p.setup, p.T_base_tool[val[used]], T_ct, T_base_side, T_tool_side)
        out.update(position_mean_mm=float(dp.mean()), position_rms_mm=float(np.sqrt(np.mean(dp**2))),
                   position_max_mm=float(dp.max()), orientation_mean_deg=float(dr.mean()),
                   orientation_rms_deg=float(np.sqrt(np.mean(dr**2))), orientation_max_deg=float(dr.max()),
                   n_pnp=len(used))
    return out


def _finish(res: CalibrationResult, p: HandEyeProblem, warnings: Warnings, fc: FrameCheck | None,
            validate: bool = True
            ) -> CalibrationResult:
    X_b, X_t = res.transforms[p.setup.base_side], res.transforms[p.setup.tool_side]
    v = validation_metrics(p, X_b, X_t, res.camera, predicting_marker_map(res)) if validate else {}
    if v:
        scores = Validation.from_dict(v)
        res.set_validation(scores)
        res.set_camera_evaluation(replace(res.camera_evaluation, reprojection_rms_px=scores.reprojection_rms_px))
    res.set_split(SplitCounts(int(p.is_calibration.sum()), int((~p.is_calibration).sum())))
    res.set_warnings(warnings)
    if fc is not None:
        res.set_frame_check(fc)
    return res


# ---------------------------------------------------------------------------------------------------------
# solvers

def _camera_key(camera: Camera) -> tuple:
    return camera.model, camera.width, camera.height, intrinsics_vector(camera)


def _image_key(p: HandEyeProblem, i: int, mm: MarkerMap | None = None) -> tuple:
    """What a solve reads of image ``i``: name, ids, corners, reported pose and the target points of its ids."""
    ids = np.asarray(p.marker_ids[i])
    pts = _target_points(p, i, mm) if len(ids) else None
    return p.image_names[i], ids, np.asarray(p.corners_px[i], float), p.T_base_tool[i], pts


def _pnp(p: HandEyeProblem, images: np.ndarray, mm: MarkerMap, camera: Camera, skipped: list[tuple[str, str]]
         ) -> tuple[np.ndarray, np.ndarray, Residuals]:
    """:func:`~fgcal.solvers.camera.staged.pnp_per_image` of the images ``images`` (indices into ``p``), each image
    solved once per content and camera (``p.memo``). Returns (T_cam_target, positions in ``images`` used,
    residuals)."""
    images = np.asarray(images, int)
    if p.memo is None:
        return pnp_per_image([p.image_names[i] for i in images], [p.marker_ids[i] for i in images],
                             [p.corners_px[i] for i in images], mm, camera, skipped)
    poses, used, parts = [], [], []
    cam = _camera_key(camera)
    for j, i in enumerate(images):
        name, ids, corners, _, pts = _image_key(p, i, mm)
        key = digest("pnp", name, ids, corners, pts, *cam)
        hit = p.memo.get("pnp", key)
        if hit is None:
            sk: list[tuple[str, str]] = []
            T, u, r = pnp_per_image([p.image_names[i]], [p.marker_ids[i]], [p.corners_px[i]], mm, camera, sk)
            hit = p.memo.pnp[key] = (T[0] if len(u) else None, r, tuple(sk))
        T_i, r, sk = hit
        skipped.extend(sk)
        if T_i is not None:
            poses.append(T_i)
            used.append(j)
            parts.append(r)
    if not parts:
        return np.zeros((0, 4, 4)), np.zeros(0, int), Residuals.from_markers([])
    res = Residuals(*(np.concatenate([getattr(r, f) for r in parts]) for f in ("image", "marker_id", "corner", "du",
                                                                                "dv")), parts[0].unit)
    return np.stack(poses), np.array(used, int), res


def _staged_core(p: HandEyeProblem, method: str, check_frames: bool | None, warnings: list[tuple[str, str]]):
    """PnP + AX = ZB (+ the frame check) of ``p``'s calibration images, once per content (``p.memo``)."""
    cal = p.indices(calibration=True)
    key = None
    if p.memo is not None:
        key = digest("staged", p.setup.name, method, check_frames, *_camera_key(p.camera), tuple(p.skipped),
                     id(p.tool_pose_alternatives) if check_frames is not None else None,
                     *(x for i in cal for x in _image_key(p, i)))
        hit = p.memo.get("staged", key)
        if hit is not None:
            *out, added = hit
            warnings.extend(added)
            X_b, X_t, stats, T_ct, used, residuals, skipped, fc = out
            return X_b, X_t, stats, T_ct, used, residuals, list(skipped), fc       # fc: a frozen record
    n_warnings = len(warnings)
    out = _staged_solve(p, cal, method, check_frames, warnings)
    if key is not None:
        p.memo.staged[key] = (*out, tuple(warnings[n_warnings:]))
        out = (*out[:6], list(out[6]), out[7])
    return out


def _staged_solve(p: HandEyeProblem, cal: np.ndarray, method: str, check_frames: bool | None,
                  warnings: list[tuple[str, str]]):
    skipped = list(p.skipped)
    T_ct, used, residuals = _pnp(p, cal, p.marker_map, p.camera, skipped)
    used = cal[used]
    if len(used) < 3:
        raise SolveError(f"hand-eye: only {len(used)} calibration images gave a target pose; need at least 3")
    T_bt = p.T_base_tool[used]
    fc = None
    if check_frames is not None:    # None: an internal solve on part of images whose frames the caller checks
        names = [p.image_names[i] for i in used]
        alternatives = {what: (np.stack([poses[n] for n in names]), fix)
                        for what, fix, poses in p.tool_pose_alternatives}
        fc = check_frames_or_raise(p.setup, T_bt, T_ct, method, check_frames, warnings, alternatives)
    X_b, X_t, stats = _handeye(p, T_bt, T_ct, method)
    return X_b, X_t, stats, T_ct, used, residuals, skipped, fc


def _handeye(p: HandEyeProblem, T_bt: np.ndarray, T_ct: np.ndarray, method: str):  # noqa: ANN202
    """:func:`~fgcal.solvers.core.handeye.handeye_for_setup` of these poses, once per content (``p.memo``): the
    staged solve with and without the frame check (the outlier gate's and the reported solve's) share it."""
    if p.memo is None:
        return handeye_for_setup(p.setup, T_bt, T_ct, method)
    key = digest("handeye", p.setup.name, method, T_bt, T_ct)
    hit = p.memo.get("staged", key)
    if hit is None:
        hit = p.memo.staged[key] = handeye_for_setup(p.setup, T_bt, T_ct, method)
    return hit


@dataclass(frozen=True)
class StagedHandEye:
    """What :func:`solve_hand_eye_staged` returns.

    Attributes:
        result: the calibration result (method ``"staged"``).
        T_cam_target: (u, 4, 4) the PnP target poses in the camera of the images used [m].
        used: (u,) indices (into the problem's images) of the calibration images that gave a PnP pose.
    """

    result: CalibrationResult
    T_cam_target: np.ndarray
    used: np.ndarray


def solve_hand_eye_staged(p: HandEyeProblem, method: str = "shah", check_frames: bool | None = True,
                          validate: bool = True) -> StagedHandEye:
    """PnP + AX = ZB on the calibration images (result, PnP poses and the images used: :class:`StagedHandEye`).
    Raises :class:`SolveError` when the frame check finds a better-fitting frame convention; ``check_frames=False``
    lists the diagnosis in the warnings instead, None skips the check (the internal solves of the CVs and the
    outlier gate, on images whose frames the returned solve checks). ``validate`` False: no validation metrics
    (a staged start or gate nobody scores: the graph's start, the outlier gates, the CVs' shared start)."""
    t0 = time.perf_counter()
    warnings: list[tuple[str, str]] = []      # (code, text)
    X_b, X_t, stats, T_ct, used, residuals, skipped, fc = _staged_core(p, method, check_frames, warnings)
    dp, dr = consistency(p.setup, p.T_base_tool[used], T_ct, X_b, X_t)
    res = CalibrationResult(
        method="staged", setup=p.setup, kind=Kind.HAND_EYE, robot=None, robot_nominal=None, converged=True,
        status="converged",
        message=f"PnP + hand-eye ({stats.method}) on {len(used)} calibration images",
        transforms=p.setup.named(X_b, X_t), marker_map=p.marker_map, camera=p.camera,
        residuals=residuals, skipped=skipped,
        metrics={"reprojection_rms_px": residuals.rms(), "n_images": len(used),
                 "hand_eye_consistency_mean_mm": float(dp.mean()), "hand_eye_consistency_max_mm": float(dp.max()),
                 "hand_eye_consistency_mean_deg": float(dr.mean()), "hand_eye_consistency_max_deg": float(dr.max())},
        timings={"total": time.perf_counter() - t0}, options={"handeye_method": method})
    return StagedHandEye(_finish(res, p, Warnings.of(warnings), fc, validate), T_ct, used)


def hand_eye_intrinsics_sigmas(p: HandEyeProblem, estimate: bool | None, sigmas) -> np.ndarray | None:
    """Prior std of the intrinsics, or None to keep them fixed (the rule of GraphOptions.estimate_intrinsics)."""
    from fgcal.solvers.camera.graph import generic_intrinsics_sigmas, intrinsics_prior_sigmas_checked

    if estimate is False or (estimate is None and p.camera_sigma is None):
        return None
    if sigmas is not None:
        return intrinsics_prior_sigmas_checked(sigmas, p.camera)
    if p.camera_sigma is not None:
        return 3.0 * np.maximum(np.asarray(p.camera_sigma, float), 1e-9)
    return generic_intrinsics_sigmas(p.camera.model, p.camera)


def solve_hand_eye_graph(p: HandEyeProblem, loss: str = "huber", loss_k: float = 3.0, max_iterations: int = 100,
                         estimate_intrinsics: bool | None = None, intrinsics_prior_sigmas=None,
                         method: str = "shah", check_frames: bool | None = True, estimate_noise: bool | None = None,
                         tool_pose_prior: str | None = None,
                         start: tuple[np.ndarray, np.ndarray] | None = None) -> CalibrationResult:
    """The joint hand-eye graph from the raw corners of the calibration images (see module docstring).

    ``tool_pose_prior``: ``"declared"`` (the problem's ``tool_sigma_m`` / ``tool_sigma_rad``; both 0 hold the
    reported poses exactly), ``"cv"`` (one sigma for both, 0 included, chosen by grouped k-fold CV on the
    calibration images, :mod:`fgcal.solvers.hand_eye.hand_eye_cv`) or ``"auto"`` (None, the default): ``"declared"``
    when the problem declares the sigmas, ``"cv"`` when they are None (dataset.yaml gives none).

    ``estimate_noise`` (None: ``fgcal.solvers.core.noise.DEFAULTS["hand_eye"]``) estimates the corner, tool-position and
    tool-rotation sigmas from the residuals and re-solves with them (:func:`fgcal.solvers.core.noise.solve_hand_eye`),
    starting from the declared sigmas (1e-3 m / 1e-3 rad when none are declared).

    ``check_frames``: as :func:`solve_hand_eye_staged` (True: refuse wrong-looking frames; False: warn; None: skip).

    ``estimate_intrinsics`` adds [fx, fy, cx, cy, k1, k2, p1, p2, k3] as a variable with a prior
    (``intrinsics_prior_sigmas``, default 3x fgcal's ChArUco calibration std, or the generic sigmas of
    :data:`fgcal.solvers.camera.graph.GENERIC_INTRINSICS_SIGMAS` for intrinsics from dataset.yaml); None estimates
    them only when fgcal calibrated them.

    ``start``: (base side, tool side) to start LM from instead of the staged solution — for internal solves
    (``check_frames`` None) only: the result then has no staged metrics, no parameter sigmas (NaN), no corner
    residuals (an empty table, the reprojection and tool-pose correction metrics NaN) and no validation metrics —
    it is scored by its one-step folds (:func:`fold_settings`, :func:`leave_out_image_rms`) or its left-out images
    (:func:`resolved_image_rms`).
    """
    if start is not None and check_frames is not None:
        raise InputError("hand-eye graph: a given start is for internal solves only (check_frames=None)")
    settings = GraphSettings(loss, loss_k, max_iterations, estimate_intrinsics, intrinsics_prior_sigmas, method,
                             start)
    estimate_noise = noise.DEFAULTS["hand_eye"] if estimate_noise is None else estimate_noise
    prior = resolve_tool_pose_prior(p, tool_pose_prior, bool(estimate_noise))
    if prior == "cv":
        return _solve_with_cv_prior(p, settings, check_frames)
    if estimate_noise:
        if p.tool_sigma_m is None:
            p = replace(p, tool_sigma_m=NOISE_START_TOOL_SIGMA, tool_sigma_rad=NOISE_START_TOOL_SIGMA)
        return noise.solve_hand_eye(p, lambda q: settings.solve(q, check_frames))
    return _solve_graph_once(p, loss, loss_k, max_iterations,
                             hand_eye_intrinsics_sigmas(p, estimate_intrinsics, intrinsics_prior_sigmas), method,
                             check_frames, start)


def _solve_graph_once(p: HandEyeProblem, loss: str, loss_k: float, max_iterations: int, sig_k: np.ndarray | None,
                      method: str, check_frames: bool | None, start: tuple[np.ndarray, np.ndarray] | None = None
                      ) -> CalibrationResult:
    """One LM solve of the hand-eye graph at the problem's sigmas, started from the staged solution (or from
    ``start``: an internal solve on every calibration image with corners, no staged metrics). With ``p.memo`` an
    internal solve of a graph solved before returns that solve's result (``SolveMemo.results``: the same LM
    solution, and its linearisation and one-step fold scores with it; shared, read-only)."""
    t0 = time.perf_counter()
    s = p.setup
    if start is None:
        st = solve_hand_eye_staged(p, method, check_frames, validate=False)
        staged, used = st.result, st.used
        X_b0, X_t0 = staged.transforms[s.base_side], staged.transforms[s.tool_side]
    else:
        staged, used = None, np.array([i for i in p.indices(calibration=True) if len(p.marker_ids[i])], int)
        X_b0, X_t0 = start
    keys = _lm_keys(p, used, sig_k, loss, loss_k, max_iterations) if p.memo is not None else None
    result_key = None
    if staged is None and keys is not None:
        result_key = _result_key(p, used, keys[1], method)
        hit = p.memo.get("results", result_key)
        if hit is not None and hit[0] is p.marker_map:
            return hit[1]
    g = _HandEyeGraph(p, used, X_b0, X_t0, sig_k, loss, loss_k)
    result, history, status, message = _solve_lm(g, used, sig_k, loss, loss_k, max_iterations, keys)
    X_b, X_t = result.atPose3(g.B).matrix(), result.atPose3(g.T).matrix()
    intr = result.atVector(g.K) if sig_k is not None else g.intrinsics
    if staged is None:      # an internal solve (CV candidates, fold solves): scored by its caller, not its residuals
        residuals, moved_mm, moved_deg = Residuals.from_markers([]), [np.nan], [np.nan]
    else:
        residuals, moved_mm, moved_deg = _residuals_and_corrections(g, result, used, X_b, X_t, intr)
    # one linearisation at the solution for the marginals and the one-step folds (leave_out_image_rms); an internal
    # solve (a given start: CV candidates, fold solves) is scored by its folds only: no sigmas, no validation, and
    # linearised only when one-step folds score it (a re-solved fold never is); once per graph and solution
    lin = _linearized(g, result, keys) if staged is not None else None
    sigmas = _hand_eye_sigmas(g, result, lin) if staged is not None else np.full(12 + (g.S is not None), np.nan)
    names = [f"{n}.{c}" for n in (s.base_side, s.tool_side)
             for c in ("rx_rad", "ry_rad", "rz_rad", "x_m", "y_m", "z_m")]
    vals = [*log_so3(X_b[:3, :3]), *X_b[:3, 3], *log_so3(X_t[:3, :3]), *X_t[:3, 3]]
    if g.S is not None:
        names.append(K.MARKER_CORNER_SCALE_NAME)
        vals.append(g.scale(result))
    state = _HandEyeSolveState(g.graph, result, row_groups=g.row_groups or None, image_factors=g.image_factors,
                               linear=lin, hand_eye_graph=g if lin is None else None, keys=keys)
    res = CalibrationResult(
        method="graph", setup=s, kind=Kind.HAND_EYE, robot=None, robot_nominal=None, converged=status == "converged",
        status=status, message=message, transforms=s.named(X_b, X_t), marker_map=p.marker_map,
        camera=camera_from_intrinsics(intr, p.camera.width, p.camera.height, p.camera.model), parameter_names=names,
        parameter_values=np.array(vals), parameter_sigmas=sigmas, history=history,
        residuals=residuals, skipped=list(p.skipped) if staged is None else staged.skipped,
        metrics={"reprojection_rms_px": residuals.rms(), "n_images": len(used),
                 "tool_pose_correction_mean_mm": float(np.mean(moved_mm)),
                 "tool_pose_correction_mean_deg": float(np.mean(moved_deg)),
                 "tool_poses_held": g.held, "intrinsics_estimated": sig_k is not None,
                 **({} if staged is None else {
                     "staged_reprojection_rms_px": staged.metrics["reprojection_rms_px"],
                     "staged_hand_eye_consistency_mean_mm": staged.metrics["hand_eye_consistency_mean_mm"]})},
        timings={"total": time.perf_counter() - t0},
        options={"loss": loss, "loss_k": loss_k, "max_iterations": max_iterations, "handeye_method": method,
                 "estimate_intrinsics": sig_k is not None, "tool_pose_prior": "declared",
                 "tool_sigma_m": p.tool_sigma_m, "tool_sigma_rad": p.tool_sigma_rad})
    res.solve_state = state
    scale = estimated_scale_metrics(res, n_markers=len({int(m) for i in used for m in p.marker_ids[i]
                                                        if m >= MARKER_CORNER_ID_BASE}) // 4)
    if scale is not None:
        res.set_camera_evaluation(CameraEvaluation(marker_corner_scale=scale))
    if staged is None:
        res.set_split(SplitCounts(int(p.is_calibration.sum()), int((~p.is_calibration).sum())))
        res.set_warnings(Warnings())
        if result_key is not None and status == "converged":    # as the memo's LM solution: the same result again
            p.memo.results[result_key] = (p.marker_map, res)
        return res
    return _finish(res, p, staged.warnings, staged.frame_check)


def _graph_key(p: HandEyeProblem, used, sig_k: np.ndarray | None, loss: str, loss_k: float, max_iterations: int
               ) -> bytes:
    """What the LM solution of the hand-eye graph of ``p``'s images ``used`` depends on besides its start: the
    corners and their target points (as point lists rounded to 1e-12 m, -0 as 0: a marker map and its per-corner
    point map, whose points differ in the last bit, give one key), the reported poses, the camera, the sigmas and
    the solve options."""
    parts: list = [p.setup.name, *_camera_key(p.camera), p.pixel_sigma_px, p.tool_sigma_m, p.tool_sigma_rad, sig_k,
                   loss, loss_k, max_iterations, _has_corner_scale(p, used)]
    groups = p.corner_groups()
    if set(groups.values()) != {"corners"}:       # kinds apart: their sigmas and each corner's group
        parts += [sorted(p.kind_pixel_sigma_px.items())]
    for i in used:
        name, _, corners, T, pts = _image_key(p, i)
        parts += [name, corners.reshape(-1, 2), T, None if pts is None else np.round(pts.reshape(-1, 3), 12) + 0.0]
        if set(groups.values()) != {"corners"}:
            parts += [p.corner_sigmas(i, groups)[1]]
    return digest("graph", *parts)


def _lm_keys(p: HandEyeProblem, used, sig_k: np.ndarray | None, loss: str, loss_k: float, max_iterations: int
             ) -> tuple[bytes, bytes]:
    """(the graph's key, its LM solution's key at ``p.memo``'s tolerance): :func:`_graph_key`, and that key with the
    tolerance when it is not the solver's 1e-8 (a looser stop is another solution)."""
    full = _graph_key(p, used, sig_k, loss, loss_k, max_iterations)
    tol = p.memo.relative_tolerance
    return full, full if tol == 1e-8 else digest("lm tolerance", full, tol)


def _result_key(p: HandEyeProblem, used, lm_key: bytes, method: str) -> bytes:
    """What an internal solve's result records besides its LM solution (``lm_key``, :func:`_lm_keys`): the feature
    ids of the images ``used`` (the marker-corner scale's marker count), the skipped images, the image counts and
    the hand-eye method; the marker map is the entry's (compared by identity)."""
    return digest("internal result", lm_key, method, tuple(p.skipped), len(p.image_names),
                  int(p.is_calibration.sum()), *(np.asarray(p.marker_ids[i], np.int64) for i in used))


@dataclass(eq=False)
class _HandEyeSolveState(SolveState):
    """The hand-eye graph's :class:`~fgcal.records.solve_state.SolveState`: linearised on first use by
    :func:`_linearized` (with the problem's memo once per graph content and solution; ``keys``: :func:`_lm_keys`).
    ``hand_eye_graph`` (and through it the problem and its memo) is kept only by a state not linearised yet: an
    internal solve's."""

    hand_eye_graph: _HandEyeGraph | None = field(default=None, repr=False)
    keys: tuple[bytes, bytes] | None = field(default=None, repr=False)

    def _linearize(self) -> gtsam.GaussianFactorGraph:
        if self.hand_eye_graph is None:
            return super()._linearize()
        lin = _linearized(self.hand_eye_graph, self.values, self.keys)
        self.hand_eye_graph = None      # linearised: the graph (the problem, its memo) is not needed any more
        return lin


def _linearized(g: _HandEyeGraph, values: gtsam.Values, keys: tuple[bytes, bytes] | None
                ) -> gtsam.GaussianFactorGraph:
    """``g``'s graph linearised at ``values``, an LM solution of it — with ``g.p.memo`` once per graph content and
    solution object (``SolveMemo.linear``, ``keys`` from :func:`_lm_keys`, with each image's target points to the
    bit: the graph key's rounded points let a marker map and its per-corner point map share an LM solution, not a
    linearisation unless their points are equal): the returned solve of a graph a CV candidate solved (or the
    reverse) shares the memo's LM solution, and so its linearisation, to the bit. Read-only (marginals, one-step
    folds)."""
    memo = g.p.memo
    if memo is None or keys is None:
        return g.graph.linearize(values)
    key = digest("linear", keys[0], *(g.points[i][0] for i in sorted(g.points)))
    hit = memo.linear.get(key)
    found = hit is not None and hit[0] is values
    memo.counts[f"linear {'hit' if found else 'miss'}"] += 1
    if found:
        return hit[1]
    lin = g.graph.linearize(values)
    memo.linear[key] = (values, lin)
    return lin


def _solve_lm(g: _HandEyeGraph, used, sig_k: np.ndarray | None, loss: str, loss_k: float, max_iterations: int,
              keys: tuple[bytes, bytes] | None = None) -> tuple[gtsam.Values, list, str, str]:
    """:func:`~fgcal.solvers.core.lm.levenberg_marquardt` of ``g`` from its values — or, with ``p.memo``, the solution
    of a graph with the same content solved before (exact), else from the last solution of the same structure
    (:func:`_warm_values`). A warm start LM cannot improve on is the minimum (``no_decrease`` -> converged).

    A looser stop (``p.memo.relative_tolerance`` above 1e-8: re-solved folds, refit candidates, only scored) is
    another solution, kept under its own key; it takes the graph's converged solution where there is one, and a
    later solve of the graph to 1e-8 starts where it stopped (``SolveMemo.loose``). ``keys``: :func:`_lm_keys`
    if the caller has them."""
    p = g.p
    if p.memo is None:
        return levenberg_marquardt(g.graph, g.values, max_iterations, 1e-8, 1e-7, None)
    tol = p.memo.relative_tolerance
    full, key = keys or _lm_keys(p, used, sig_k, loss, loss_k, max_iterations)
    hit = p.memo.get("lm", key) or (p.memo.get("lm", full) if key != full else None)
    if hit is not None:
        return hit
    structure = (g.held, sig_k is not None, g.S is not None)
    warm = (p.memo.loose.get(full) if key == full else None) or \
        p.memo.warm.get((*structure, p.tool_sigma_m, p.tool_sigma_rad)) or p.memo.warm.get(structure)
    values, history, status, message = levenberg_marquardt(g.graph, _warm_values(g, warm), max_iterations, tol,
                                                           1e-7, None)
    if warm and status == "no_decrease":
        status, message = "converged", "started at the minimum (the solution of a solve of the same structure)"
    if status == "converged":
        p.memo.lm[key] = (values, history, status, message)
        p.memo.warm[structure] = p.memo.warm[(*structure, p.tool_sigma_m, p.tool_sigma_rad)] = _warm_entry(g, values)
        if key != full:
            p.memo.loose[full] = p.memo.warm[structure]
    return values, history, status, message


def _warm_entry(g: _HandEyeGraph, values: gtsam.Values) -> dict:
    """A solution of ``g`` by variable and image name (the start of a later solve, :func:`_warm_values`)."""
    out = {k: values.atPose3(k).matrix() for k in (g.B, g.T)}
    out.update({k: values.atVector(k) for k in (g.K, g.S) if k is not None and values.exists(k)})
    if not g.held:
        out["tool"] = {g.p.image_names[i]: values.atPose3(gtsam.symbol("e", i)).matrix() for i in g.points}
    return out


def _warm_values(g: _HandEyeGraph, warm: dict | None) -> gtsam.Values:
    """``g``'s initial values with every variable a previous solve of the same structure solved (``warm``, from
    :func:`_warm_entry`: hand-eye, intrinsics, marker-corner scale, tool poses by image name) set to its solution:
    the next solve (a refit without a few corners, another tool-pose sigma, the outlier stages again with refined
    intrinsics) starts near the minimum it converges to (:mod:`fgcal.solvers.hand_eye.hand_eye_memo`)."""
    if not warm:
        return g.values
    v = gtsam.Values()
    for k in (g.B, g.T):
        v.insert(k, gtsam.Pose3(warm[k]))
    for k in (g.K, g.S):
        if k is not None and g.values.exists(k):
            v.insert(k, warm[k] if k in warm else g.values.atVector(k))
    tools = warm.get("tool", {})
    for i in g.points:
        e = gtsam.symbol("e", i)
        if g.values.exists(e):
            name = g.p.image_names[i]
            v.insert(e, gtsam.Pose3(tools[name]) if name in tools else g.values.atPose3(e))
    return v


def _residuals_and_corrections(g: _HandEyeGraph, values: gtsam.Values, used, X_b: np.ndarray, X_t: np.ndarray,
                               intr: np.ndarray) -> tuple[Residuals, list[float], list[float]]:
    """Corner residuals [px] at the solution, and how far each tool pose moved from the report [mm], [deg]."""
    p = g.p
    per_image, moved_mm, moved_deg = [], [], []
    for i in used:
        pts, uv = g.target_points(values, i)
        E_i = g.tool_pose(values, i)
        r, _ = tool_pose_residual(X_b, E_i, X_t, pts, uv, intr, 1.0, setup=p.setup, camera_model=p.camera.model)
        per_image.append((p.image_names[i], p.marker_ids[i], r.reshape(-1, 2)))
        d = inv_se3(p.T_base_tool[i]) @ E_i
        moved_mm.append(1e3 * np.linalg.norm(E_i[:3, 3] - p.T_base_tool[i][:3, 3]))
        moved_deg.append(np.degrees(np.linalg.norm(log_so3(d[:3, :3]))))
    return Residuals.from_markers(per_image), moved_mm, moved_deg


def _hand_eye_sigmas(g: _HandEyeGraph, values: gtsam.Values, linear: gtsam.GaussianFactorGraph) -> np.ndarray:
    """Marginal std of both hand-eye transforms ([rx ry rz x y z] each) and of the marker-corner scale if it is a
    variable, NaN when ill-conditioned (``linear``: the graph linearised at ``values``)."""
    keys = [g.B, g.T] + ([g.S] if g.S is not None else [])
    try:
        m = gtsam.Marginals(linear, values)
        return np.sqrt(np.concatenate([np.diag(m.marginalCovariance(k)) for k in keys]))
    except RuntimeError:
        log.info("hand-eye graph: marginals unavailable (ill-conditioned); sigmas left NaN")
        return np.full(12 + (g.S is not None), np.nan)


#: the hand-eye graph's tool-pose prior when none is asked for (docs/hand-eye.md: chosen by the evidence)
TOOL_POSE_PRIOR_DEFAULT = "auto"
#: where the noise estimate starts when dataset.yaml declares no tool-pose sigmas [m], [rad]
NOISE_START_TOOL_SIGMA = 1e-3


def resolve_tool_pose_prior(p: HandEyeProblem, tool_pose_prior: str | None, estimate_noise: bool) -> str:
    """``"declared"`` or ``"cv"``: the ``tool_pose_prior`` option for this problem (None: the default, "auto");
    an option the problem cannot honour is an :class:`~fgcal.errors.InputError`."""
    asked = check_tool_pose_prior(tool_pose_prior or TOOL_POSE_PRIOR_DEFAULT)
    declared = p.tool_sigma_m is not None and p.tool_sigma_rad is not None
    if asked == "declared" and not declared and not estimate_noise:
        raise InputError("tool_pose_prior='declared', but the dataset declares no tool-pose sigmas (dataset.yaml "
                         "noise.tool_sigma_m / noise.tool_sigma_rad; 0 holds the poses): declare them or use 'cv'")
    if asked == "cv" and estimate_noise:
        raise InputError("tool_pose_prior='cv' and estimate_noise=True both set the tool-pose sigmas; choose one")
    if estimate_noise and declared and p.tool_sigma_m == 0:
        raise InputError("estimate_noise: the tool poses are held exactly (tool sigmas 0), so their sigma cannot be "
                         "estimated; declare sigmas > 0 or solve without estimate_noise")
    if asked == "auto":
        return "declared" if declared or estimate_noise else "cv"
    return asked


def _has_corner_scale(p: HandEyeProblem, used) -> bool:
    """Whether the hand-eye graph of ``p``'s images ``used`` has the marker-corner scale (:class:`_HandEyeGraph`)."""
    from fgcal.vision.boards import determines_marker_corner_scale

    return p.marker_map.points_per_feature == 1 and determines_marker_corner_scale(p.marker_ids[i] for i in used)


class _HandEyeGraph:
    """The hand-eye factor graph: both hand-eye transforms (keys ``B``, ``T``), optionally the intrinsics (``K``),
    and one reprojection factor per image of ``used``. The image's T_base_tool is a variable tied to the
    robot's report by a prior of ``p.tool_sigma_rad`` / ``p.tool_sigma_m``, or (both 0: ``held``) the report
    itself, fixed — the "closed form + reprojection refinement" of hand-eye tools. A ChArUco ``features: both``
    board whose used images hold saddle and marker corners adds the marker-corner scale (``S``, Vector1, prior
    1 ± :data:`fgcal.solvers.camera.graph.MARKER_CORNER_SCALE_PRIOR_SIGMA`, as in the joint graph)."""

    def __init__(self, p: HandEyeProblem, used, X_b0: np.ndarray, X_t0: np.ndarray, sig_k: np.ndarray | None,
                 loss: str, loss_k: float) -> None:
        from fgcal.solvers.camera.graph import MARKER_CORNER_SCALE_PRIOR_SIGMA
        from fgcal.vision.boards import marker_corner_offsets

        self.B, self.T, self.K = gtsam.symbol("b", 0), gtsam.symbol("t", 0), gtsam.symbol("k", 0)
        self.p, self.intrinsics, self.points = p, intrinsics_vector(p.camera), {}
        self.S = K.MARKER_CORNER_SCALE if _has_corner_scale(p, used) else None
        self.offsets: dict[int, np.ndarray] = {}
        self.image_factors: dict[int, str] = {}     # graph factor index -> the image of that reprojection factor
        self.row_groups: dict[int, list[str]] = {}  # graph factor index -> each row's noise group (kinds apart)
        groups = p.corner_groups()
        self.held = p.tool_sigma_m == 0 and p.tool_sigma_rad == 0
        self.values, self.graph = gtsam.Values(), gtsam.NonlinearFactorGraph()
        self.values.insert(self.B, gtsam.Pose3(X_b0))
        self.values.insert(self.T, gtsam.Pose3(X_t0))
        if sig_k is not None:
            self.values.insert(self.K, self.intrinsics)
            self.graph.add(gtsam.PriorFactorVector(self.K, self.intrinsics, gtsam.noiseModel.Diagonal.Sigmas(sig_k)))
        if self.S is not None:
            self.values.insert(self.S, np.ones(1))
            self.graph.add(gtsam.PriorFactorVector(self.S, np.ones(1), gtsam.noiseModel.Isotropic.Sigma(
                1, MARKER_CORNER_SCALE_PRIOR_SIGMA)))
        if not self.held:
            tool_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([p.tool_sigma_rad] * 3 + [p.tool_sigma_m] * 3))
        for i in used:
            pts = _target_points(p, i).reshape(-1, 3)
            uv = p.corners_px[i].reshape(-1, 2)
            self.points[i] = (pts, uv)
            if self.S is not None:
                self.offsets[i] = np.repeat(marker_corner_offsets(p.marker_map, p.marker_ids[i]),
                                            p.marker_map.points_per_feature, axis=0)
            keys = [self.B, self.T] + ([] if self.held else [gtsam.symbol("e", i)]) + ([self.K] if sig_k is not None
                                                                                         else [])
            keys += [self.S] if self.S is not None else []
            if not self.held:
                self.values.insert(keys[2], gtsam.Pose3(p.T_base_tool[i]))
                self.graph.add(gtsam.PriorFactorPose3(keys[2], gtsam.Pose3(p.T_base_tool[i]), tool_noise))
            sig, names = p.corner_sigmas(i, groups)
            if len(set(names)) > 1 or names[:1] != ["corners"]:
                self.row_groups[self.graph.size()] = [g for g in names for _ in range(2)]
            self.image_factors[self.graph.size()] = p.image_names[i]
            self.graph.add(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(2 * len(uv)), keys,
                                              self._error(i, pts, uv, sig, sig_k is not None, loss, loss_k)))

    def tool_pose(self, values: gtsam.Values, i: int) -> np.ndarray:
        """Image ``i``'s T_base_tool in ``values`` (the report when held)."""
        return self.p.T_base_tool[i] if self.held else values.atPose3(gtsam.symbol("e", i)).matrix()

    def scale(self, values: gtsam.Values) -> float:
        """The marker-corner scale in ``values`` (1 when it is not a variable)."""
        return float(values.atVector(self.S)[0]) if self.S is not None else 1.0

    def target_points(self, values: gtsam.Values, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Image ``i``'s (target points at the marker-corner scale of ``values``, measured pixels)."""
        pts, uv = self.points[i]
        return (pts if self.S is None else pts + (self.scale(values) - 1.0) * self.offsets[i]), uv

    def _error(self, i: int, pts: np.ndarray, uv: np.ndarray, sigma_px: np.ndarray | float, with_k: bool, loss: str,
               loss_k: float):
        p = self.p

        def error(this, v, H):
            intr = v.atVector(self.K) if with_k else self.intrinsics
            pts_s, _ = self.target_points(v, i)
            e, J = tool_pose_residual(v.atPose3(self.B).matrix(), self.tool_pose(v, i), v.atPose3(self.T).matrix(),
                                      pts_s, uv, intr, sigma_px, loss, loss_k, H is not None, p.setup,
                                      p.camera.model, self.offsets.get(i))
            if H is not None:
                blocks = [J["base_side"], J["tool_side"]] + ([] if self.held else [J["tool"]])
                blocks += [J["intrinsics"]] if with_k else []
                for n, b in enumerate(blocks + ([J["point_offset"]] if self.S is not None else [])):
                    H[n] = b
            return e
        return error


def image_scores(p: HandEyeProblem, result: CalibrationResult, images) -> np.ndarray:
    """Per image of ``images`` (indices into ``p``): its reprojection RMS [px] through its *reported* tool pose
    and ``result``'s hand-eye and camera (what the CVs score a left-out image by)."""
    s = p.setup
    mm = predicting_marker_map(result)
    return np.array([_image_rms(p, result.transforms[s.base_side], result.transforms[s.tool_side], i, result.camera,
                                mm) for i in images])


def leave_out_image_rms(result: CalibrationResult, score: HandEyeProblem, folds: Sequence[Collection[str]]
                        ) -> dict[int, float]:
    """Cross-validation of a solved hand-eye graph by one Gauss–Newton step per fold (no re-solve), as the camera
    graph's :func:`fgcal.solvers.camera.graph.leave_out_residuals`: for each fold (a set of image names) the graph of
    ``result`` without those images' reprojection factors (their tool-pose priors stay: the left-out poses keep
    their reports) is linearised at the solution and solved once — to first order the solution without the fold.

    The fold's calibration images of ``score`` (a problem with the same images, e.g. the corners another
    candidate keeps) are then predicted through their *reported* tool poses (:func:`reprojection`). Returns image
    index into ``score`` -> left-out RMS [px]. ``result``: a hand-eye graph solve (it keeps its graph)."""
    state = result.solve_state
    if state is None or state.image_factors is None:
        raise InputError("leave_out_image_rms: the result does not keep its hand-eye graph")
    values, of_factor = state.values, state.image_factors
    key = None
    if score.memo is not None:      # a result shared by two CVs (SolveMemo.results) is scored once per score problem
        key = (tuple(tuple(sorted(f)) for f in folds), _score_key(score))
        hit = state.left_out.get(key)
        score.memo.counts[f"left-out {'hit' if hit is not None else 'miss'}"] += 1
        if hit is not None:
            state.fold_steps = hit[1]       # those folds' one-step solutions
            return dict(hit[0])
    lin = state.linearized()    # an internal solve: linearised here, once (with the memo: once per graph and solution)
    out: dict[int, float] = {}
    steps = state.fold_steps = {}       # where resolved_image_rms starts each fold
    for fold in folds:
        g = gtsam.GaussianFactorGraph()
        for f in range(lin.size()):
            if of_factor.get(f) not in fold:
                g.push_back(lin.at(f))
        moved = steps[frozenset(fold)] = values.retract(g.optimize())
        out.update(fold_image_rms(score, result.camera, result.marker_map, moved, fold))
    if key is not None:
        state.left_out[key] = (dict(out), steps)
    return out


def _score_key(score: HandEyeProblem) -> bytes:
    """What :func:`fold_image_rms` reads of the problem it scores: its images (names, calibration flags, feature ids,
    corners, reported poses), setup and image size / lens model (the scoring camera's intrinsics and target points
    come from the result)."""
    return digest("score", score.setup.name, score.camera.model, score.camera.width, score.camera.height,
                  score.image_names, score.is_calibration,
                  *(x for i in range(len(score.image_names)) for x in (np.asarray(score.marker_ids[i], np.int64),
                                                                       np.asarray(score.corners_px[i], float),
                                                                       score.T_base_tool[i])))


def fold_image_rms(score: HandEyeProblem, camera: Camera, marker_map: MarkerMap, moved: gtsam.Values,
                   fold: Collection[str]) -> dict[int, float]:
    """The fold's calibration images of ``score`` (image names ``fold``) predicted through their *reported* tool
    poses by the hand-eye (and intrinsics, marker-corner scale when variables) of ``moved``, a fold's one-step
    solution; ``camera`` / ``marker_map``: the solve's, where ``moved`` has no intrinsics / scale. Image index
    -> RMS [px] (:func:`leave_out_image_rms`)."""
    from fgcal.vision.boards import scaled_marker_map

    Kk = gtsam.symbol("k", 0)
    pos = {n: i for i, n in enumerate(score.image_names)}
    if moved.exists(Kk):
        camera = camera_from_intrinsics(moved.atVector(Kk), score.camera.width, score.camera.height,
                                        score.camera.model)
    mm = marker_map if not moved.exists(K.MARKER_CORNER_SCALE) else scaled_marker_map(
        marker_map, float(moved.atVector(K.MARKER_CORNER_SCALE)[0]))
    X_b, X_t = moved.atPose3(gtsam.symbol("b", 0)).matrix(), moved.atPose3(gtsam.symbol("t", 0)).matrix()
    out: dict[int, float] = {}
    for name in sorted(fold, key=lambda n: pos.get(n, -1)):   # image order, not the set's (hash-seed) order
        i = pos.get(name)
        if i is not None and score.is_calibration[i] and len(score.marker_ids[i]):
            out[i] = _image_rms(score, X_b, X_t, i, camera, mm)
    return out


def image_folds(p: HandEyeProblem, k: int = 5) -> list[set[str]] | None:
    """The grouped folds (by pose_id, :func:`fgcal.solvers.hand_eye.hand_eye_cv.cv_folds`) of ``p``'s calibration
    images that have corners, as sets of image names (None: too few to cross-validate)."""
    cal = [i for i in p.indices(calibration=True) if len(p.marker_ids[i])]
    splits = cv_folds(p.pose_id[cal], k)
    if splits is None:
        return None
    return [{p.image_names[cal[j]] for j in np.flatnonzero(sp.validation)} for sp in splits]


#: how the hand-eye graph's outlier refit threshold is chosen (:func:`refit_choice`)
HAND_EYE_REFIT_RULE = ("grouped 5-fold cross-validation over the calibration images (grouped by pose_id; one "
                       "Gauss–Newton step per fold from each candidate's solution; left-out images scored through "
                       "their reported tool poses on the corners the declared threshold keeps); the first candidate, "
                       "baseline first, within one paired standard error of the best mean per-image RMS")


def refit_choice(k0: float, refit_at: Callable, left_out: dict[str, float] | None = None):  # noqa: ANN201
    """The hand-eye graph's outlier refit threshold by cross-validation (``choose`` of
    :func:`fgcal.solvers.core.outliers.solve_hand_eye_robust`): the declared ``k0``, no refit and the looser one
    (:func:`fgcal.solvers.core.choices.choose_refit_threshold`), each scored by :func:`leave_out_image_rms` on the
    corners the declared threshold keeps. ``refit_at(k)``: a :class:`fgcal.solvers.core.outliers.HandEyeRefit`.
    Returns (Choice, chosen k);
    ``left_out`` (if given) receives the chosen candidate's left-out mean squares by image name [px²]."""
    from fgcal.solvers.core.choices import choose_refit_threshold

    base = refit_at(k0)
    q0, declared = base.problem, base.solve()
    folds = image_folds(q0) if declared.converged else None
    c, _, ms, k = choose_refit_threshold(
        k0, declared, base.key, lambda k: (refit_at(k).key, refit_at(k).solve), folds, q0.image_names,
        what="the corners and images", scorer=partial(leave_out_image_rms, score=q0, folds=folds or []),
        rule=HAND_EYE_REFIT_RULE)
    if left_out is not None:
        left_out.update(ms)
    log.info("hand-eye: %s", c.line())
    return c, k


def _solve_with_cv_prior(p: HandEyeProblem, settings: GraphSettings, check_frames: bool | None
                         ) -> CalibrationResult:
    """``settings.solve(problem, check_frames)`` with the tool-pose sigma chosen by CV on the calibration images:
    each candidate sigma solved once on all of them (from one shared start, :func:`fold_settings`), each fold one
    Gauss–Newton step from that solution (:func:`leave_out_image_rms`)."""
    solve = settings.solve
    cal = np.array([i for i in p.indices(calibration=True) if len(p.marker_ids[i])], int)
    if not can_cross_validate(p.pose_id[cal]):
        res = solve(replace(p, tool_sigma_m=0.0, tool_sigma_rad=0.0), check_frames)
        res.add_warning(
            "tool_pose_prior_held",
            f"tool-pose prior: {len(cal)} calibration images at {len(np.unique(p.pose_id[cal]))} poses are too few "
            "to choose it by cross-validation; the reported poses were held (sigma 0). Declare "
            "noise.tool_sigma_m / noise.tool_sigma_rad in dataset.yaml to use your own")
        res.note_options(tool_pose_prior="held (too few images for cv)")
        return res
    fold = fold_settings(p, settings)
    folds = image_folds(p)
    candidate, scorer, warm = _sigma_candidates(p, fold, folds)
    sel = select_tool_prior(candidate, scorer, p.image_names, folds)
    warm(sel.chosen)
    res = solve(replace(p, tool_sigma_m=sel.chosen, tool_sigma_rad=sel.chosen), check_frames)
    res.set_tool_pose_prior_cv(sel)
    res.note_options(tool_pose_prior="cv", tool_sigma_m=sel.chosen, tool_sigma_rad=sel.chosen)
    return res


#: the tool-pose prior CV's free-pose candidates (sigma > 0) by one Gauss–Newton step each from the held-pose
#: solution (:mod:`fgcal.solvers.hand_eye.hand_eye_sigma_steps`); False: each a converged LM solve (the reference)
SIGMA_STEPS = True


def _sigma_candidates(p: HandEyeProblem, fold: GraphSettings, folds: list[set[str]] | None
                      ) -> tuple[Callable, Callable, Callable[[float], None]]:
    """(candidate(sigma), scorer(candidate), warm(chosen sigma)) of the tool-pose prior CV on ``p`` (``fold``: the
    CV's settings with their shared start, :func:`fold_settings`): sigma 0 is the converged held-pose solve and
    its one-step folds (:func:`leave_out_image_rms`); every sigma > 0 one Gauss–Newton step from it and one-step
    folds from there (:class:`~fgcal.solvers.hand_eye.hand_eye_sigma_steps.SigmaSteps`, one linearisation of the
    free-pose graph for all of them) — or, with :data:`SIGMA_STEPS` off or the held solve failed, each a
    converged LM solve. ``warm(sigma)`` puts the chosen candidate's step where the final free-pose solve starts
    (``p.memo``; it still converges to its own minimum)."""
    from fgcal.solvers.hand_eye.hand_eye_sigma_steps import REFERENCE_SIGMA, SigmaStep, SigmaSteps

    def lm(sigma: float) -> CalibrationResult:
        return fold.solve(replace(p, tool_sigma_m=sigma, tool_sigma_rad=sigma))
    left_out = partial(leave_out_image_rms, score=p, folds=folds or [])
    held = lm(0.0) if SIGMA_STEPS and folds is not None else None
    if held is None or held.status not in ("converged", "no_decrease"):   # no_decrease: started at its minimum
        return lm, left_out, lambda sigma: None
    _, hv = noise.kept_graph(held)
    sig_k = hand_eye_intrinsics_sigmas(p, fold.estimate_intrinsics, fold.intrinsics_prior_sigmas)
    used = np.array([i for i in p.indices(calibration=True) if len(p.marker_ids[i])], int)
    g = _HandEyeGraph(replace(p, tool_sigma_m=REFERENCE_SIGMA, tool_sigma_rad=REFERENCE_SIGMA), used,
                      hv.atPose3(gtsam.symbol("b", 0)).matrix(), hv.atPose3(gtsam.symbol("t", 0)).matrix(), sig_k,
                      fold.loss, fold.loss_k)
    values = gtsam.Values(g.values)
    for k in (g.K, g.S):
        if k is not None and values.exists(k) and hv.exists(k):
            values.update(k, hv.atVector(k))
    steps = SigmaSteps(g.graph, values, g.image_factors)
    made: dict[float, SigmaStep] = {}

    def candidate(sigma: float) -> CalibrationResult | SigmaStep:
        if sigma == 0:
            return held
        made[sigma] = steps.candidate(sigma)
        return made[sigma]

    def scorer(r: CalibrationResult | SigmaStep) -> dict[int, float]:
        if isinstance(r, SigmaStep):
            return steps.left_out(r, folds, partial(fold_image_rms, p, held.camera, held.marker_map))
        return left_out(r)

    def warm(sigma: float) -> None:
        if sigma in made and p.memo is not None:
            p.memo.warm.setdefault((False, sig_k is not None, g.S is not None, sigma, sigma),
                                   _warm_entry(g, made[sigma].values))
    return candidate, scorer, warm


def refine_reprojection(p: HandEyeProblem, T_base_side: np.ndarray, T_tool_side: np.ndarray,
                        loss: str = "huber", loss_k: float = 3.0, max_iterations: int = 50,
                        intrinsics_sigmas: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Both hand-eye transforms refined on the corner reprojection of the calibration images, tool poses fixed
    at the robot's report (the usual "closed form + reprojection refinement" of hand-eye tools): the hand-eye
    graph with the poses held, and the intrinsics fixed unless ``intrinsics_sigmas`` (prior std of [fx, fy, cx,
    cy, k1, k2, p1, p2, k3] around the problem's camera) are given.

    Returns (base side, tool side, info with ``status`` and ``camera``).
    """
    used = [i for i in p.indices(calibration=True) if len(p.marker_ids[i])]
    g, (result, _, status, _) = _held_solve(p, used, T_base_side, T_tool_side, intrinsics_sigmas, loss, loss_k,
                                            max_iterations)
    camera = p.camera if intrinsics_sigmas is None else camera_from_intrinsics(
        result.atVector(g.K), p.camera.width, p.camera.height, p.camera.model)
    return result.atPose3(g.B).matrix(), result.atPose3(g.T).matrix(), {"status": status, "camera": camera}


# ---------------------------------------------------------------------------------------------------------
# datasets

#: options of fgcal.solve that a hand-eye-only solve honours (others are an error unless left at default)
HAND_EYE_OPTIONS = ("loss", "loss_k", "max_iterations", "pixel_sigma_px", "estimate_intrinsics",
                    "intrinsics_prior_sigmas", "handeye_method", "check_frames", "estimate_noise", "outliers",
                    "tool_pose_prior")


def split_images(split: np.ndarray, pose_id: np.ndarray, split_seed: int | None = None,
                 validation_fraction: float = 0.3) -> np.ndarray:
    """(m,) True for calibration rows: the ``split`` column, or (no column / ``split_seed``) a seeded random
    split by pose id, ``validation_fraction`` of the poses held out (the joint pipeline's rule)."""
    from fgcal.io.dataset import calibration_rows

    return calibration_rows(split, pose_id, split_seed, validation_fraction=validation_fraction)


def hand_eye_problem(ds, *, workers: int = 1, progress=None, refine: str = "auto", split_seed: int | None = None,
                     pixel_sigma_px: float | None = None, camera_model: str | None = None
                     ) -> tuple[HandEyeProblem, dict]:
    """Intrinsics, detection (cached) and split of a hand-eye-only dataset: (problem, stage metrics).

    A ChArUco ``features: auto`` board is observed through its saddle corners (the baseline; the choice by
    cross-validation is the joint camera graph's, :func:`fgcal.solvers.core.choices.choose_features`)."""
    from dataclasses import replace

    from fgcal.errors import DatasetError
    from fgcal.solvers.core.inputs import camera_stage, dataset_marker_map, detection_stage

    if chooses_features(ds.target):
        ds = replace(ds, target=replace(ds.target, features="corners"))
    s = ds.samples
    if s.T_base_tool is None:
        raise DatasetError(f"{ds.root / 'samples.csv'}: neither joint columns q1..qn nor tool-pose columns")
    from fgcal.vision.detect import resolve_refine

    refine = resolve_refine(ds.target, refine)      # "auto": the measured default of the target type
    cam = camera_stage(ds, camera_model)
    det = detection_stage(ds, workers, None if progress is None else (lambda d, t: progress("detect", d, t)),
                          refine, camera=cam.camera)
    mm = dataset_marker_map(ds)
    n_unknown = 0
    is_cal_all = split_images(s.split, s.pose_id, split_seed)
    names, poses, ids_l, corners_l, is_cal, pose_ids = [], [], [], [], [], []
    skipped = list(det.skipped)
    by_detector = {n for n, _ in det.skipped}
    for k, name in enumerate(s.image):
        name = str(name)
        if name in ds.missing_images:
            skipped.append((name, "image file missing"))
            continue
        ids, corners = det.detections.get(name, (np.zeros(0, int), np.zeros((0, 4, 2))))
        keep = np.isin(ids, mm.ids)
        n_unknown += int((~keep).sum())
        if not keep.all():
            skipped.append((name, f"id(s) {sorted(set(np.asarray(ids)[~keep].tolist()))} are not in the target "
                                  "(ignored)"))
        if not keep.any():
            if name not in by_detector:      # listed once, with the detector's reason
                skipped.append((name, "no feature of the target detected"))
            continue
        names.append(name)
        poses.append(s.T_base_tool[k])
        ids_l.append(np.asarray(ids)[keep])
        corners_l.append(np.asarray(corners)[keep])
        is_cal.append(bool(is_cal_all[k]))
        pose_ids.append(s.pose_id[k])
    require_calibration_data(ds.root, s.split, is_cal_all, sum(is_cal), skipped)
    if sum(is_cal) < 3:
        raise SolveError(f"{ds.root}: only {sum(is_cal)} calibration images show the target; hand-eye needs at "
                         "least 3")
    pix = float(pixel_sigma_px or ds.noise.pixel_sigma_px)
    kinds = _corner_kinds(ds, det, names, ids_l)
    p = HandEyeProblem(ds.setup, cam.camera, mm, names, np.stack(poses), ids_l, corners_l, np.array(is_cal), pix,
                       ds.noise.tool_sigma_m, ds.noise.tool_sigma_rad, skipped, cam.sigma,
                       np.asarray(pose_ids), _alternatives_by_image(s), cam.model_warning, corner_kinds=kinds)
    return p, {**cam.metrics(), **det.stats, "refine": refine,
               "features_dropped": {"id not in the target": n_unknown} if n_unknown else {},
               "split": "samples.csv" if split_seed is None and np.any(s.split != "") else
               f"random, seed {0 if split_seed is None else split_seed}"}


def _corner_kinds(ds, det, names: list[str], ids: list[np.ndarray]) -> dict[str, dict[int, str]] | None:  # noqa: ANN001
    """A ChArUco ``features: both`` board's corner kinds (:attr:`HandEyeProblem.corner_kinds`): saddle corners
    ``saddle``, marker corners ``edge`` or, where the detection's edge fit failed, ``subpix``; None otherwise."""
    from fgcal.vision.boards import has_both_features, is_marker_corner_id

    if not has_both_features(ds.target):
        return None
    out = {}
    for name, kept in zip(names, ids, strict=True):
        all_ids, _ = det.detections.get(name, (np.zeros(0, int), None))
        fb = (det.fallback or {}).get(name, np.zeros(len(all_ids), bool))
        by_id = {int(f): ("subpix" if b else "edge") if is_marker_corner_id(np.array([f]))[0] else "saddle"
                 for f, b in zip(np.asarray(all_ids, int), np.asarray(fb, bool), strict=True)}
        out[name] = {int(f): by_id.get(int(f), "saddle") for f in kept}
    return out


def _alternatives_by_image(samples) -> tuple:  # noqa: ANN001 - fgcal.io.dataset.Samples
    """The samples' tool poses under column mistakes as (what, fix, image name -> T_base_tool) (frame check)."""
    return tuple((a.what, a.fix, dict(zip(map(str, samples.image), a.T_base_tool, strict=True)))
                 for a in samples.tool_pose_alternatives)


def check_hand_eye_options(options: dict) -> dict:
    """The options a hand-eye-only solve honours; any other option given is an :class:`~fgcal.errors.InputError`
    (never silently ignored; callers pass only the options the user gave). ``estimate_marker_map=False``
    (``--fixed-marker-map``) is accepted: a fixed marker map is what the hand-eye solve does anyway."""
    from fgcal.solvers.core.outliers import OutlierOptions

    ignorable = {k for k, v in options.items() if k == "estimate_marker_map" and v is False}
    unknown = sorted(set(options) - set(HAND_EYE_OPTIONS) - ignorable)
    if unknown:
        raise InputError(f"option(s) {', '.join(f'{k}={options[k]!r}' for k in unknown)} do not apply to a "
                         f"hand-eye-only dataset (tool poses, no joints); it takes {', '.join(HAND_EYE_OPTIONS)}")
    out = {k: v for k, v in options.items() if k in HAND_EYE_OPTIONS}
    if "outliers" in out:
        o = out["outliers"]
        if o is True:
            out["outliers"] = OutlierOptions()
        elif not (o is None or o is False or isinstance(o, OutlierOptions)):
            raise InputError(f"outliers must be an OutlierOptions, True (the defaults) or None / False (no outlier "
                             f"stages), got {o!r}")
    return out


#: options only the hand-eye graph uses: given to method "staged" (not at their default) they are an error
GRAPH_ONLY_OPTIONS = ("loss", "loss_k", "max_iterations", "pixel_sigma_px", "estimate_intrinsics",
                      "intrinsics_prior_sigmas", "estimate_noise", "outliers", "tool_pose_prior")


def solve_hand_eye_problem(p: HandEyeProblem, method: str, opts: dict) -> CalibrationResult:
    """One hand-eye-only method on a built problem with checked options (:func:`check_hand_eye_options`): what
    ``fgcal solve`` returns and what every fgcal row of ``fgcal compare`` is. The graph runs inside the outlier
    stages (``opts["outliers"]``, default on; None / False: none), whose image rejections stand only when
    leaving the images out predicts the other calibration images better (:func:`image_drop_confirmation`)."""
    from fgcal.solvers.core.outliers import OutlierOptions, solve_hand_eye_robust

    he_method = str(opts.get("handeye_method", "shah"))
    check = bool(opts.get("check_frames", True))
    if p.memo is None:      # what this solve's many internal solves share (hand_eye_memo); the caller's p keeps none
        p = replace(p, memo=SolveMemo())
    if method == "staged":
        given = [k for k in GRAPH_ONLY_OPTIONS if k in opts and opts[k] not in (None, False)]
        if given:
            raise InputError(f"option(s) {', '.join(f'{k}={opts[k]!r}' for k in given)} apply to the hand-eye graph "
                             "only, not to method 'staged' (PnP + AX = ZB)")
        res = solve_hand_eye_staged(p, he_method, check).result
        extra = []
        if p.camera_sigma is None and res.converged:    # staged keeps the declared camera: do the images refute it?
            from fgcal.solvers.core.trust import camera_refuted

            held = (p.tool_sigma_m, p.tool_sigma_rad) if p.tool_sigma_m is not None else (0.0, 0.0)
            c, _ = intrinsics_cv(p, GraphSettings(handeye_method=he_method), *held)
            res.add_choices([c], replace=True)
            extra = [camera_refuted(c, "staged")]
        return _with_verdict(res, p, {}, extra)
    if method != "graph":
        raise InputError(f"method must be one of ('staged', 'graph'), got {method!r}")
    settings = GraphSettings(opts.get("loss", "huber"), opts.get("loss_k", 3.0), opts.get("max_iterations", 100),
                             opts.get("estimate_intrinsics"), opts.get("intrinsics_prior_sigmas"), he_method)
    chosen: dict = {}        # the CV's choice, made once: the outlier stages' later solves reuse it

    def graph_with(st: GraphSettings, provisional: bool = False) -> Callable[[HandEyeProblem], CalibrationResult]:
        """The outlier stages' graph solve with ``st``; ``provisional``: a refit candidate's or the images put
        back, only scored unless it is returned (then ``finish`` solves it again): no frame check, LM stopped
        at :data:`CANDIDATE_TOLERANCE` (``SolveMemo.loose``: the solve again starts where it stopped)."""
        def graph(q: HandEyeProblem) -> CalibrationResult:
            if provisional and not opts.get("estimate_noise"):
                with _memo_tolerance(q.memo, CANDIDATE_TOLERANCE):
                    r = once(q, None)
                r.solve_state.provisional = True        # finish() solves it again
                return r
            return once(q, check)

        def once(q: HandEyeProblem, check_frames: bool | None) -> CalibrationResult:
            if chosen:
                r = st.solve(replace(q, tool_sigma_m=chosen["sigma"], tool_sigma_rad=chosen["sigma"]), check_frames)
                r.set_tool_pose_prior_cv(chosen["table"])
                r.note_options(tool_pose_prior="cv")
                return r
            r = st.solve(q, check_frames, opts.get("estimate_noise"), opts.get("tool_pose_prior"))
            if "tool_pose_prior_cv" in r.metrics:
                chosen.update(sigma=r.options["tool_sigma_m"], table=r.tool_pose_prior_cv)
            return r
        return graph
    outliers = opts.get("outliers", OutlierOptions())
    refit_ms: dict[str, float] = {}     # the refit CV's left-out scores of the solve returned last

    def solve_with(st: GraphSettings, stop: Callable[[CalibrationResult], bool] | None = None) -> CalibrationResult:
        if not outliers:
            return graph_with(st)(p)
        refit_ms.clear()

        def finish(q: HandEyeProblem, r: CalibrationResult) -> CalibrationResult:
            return graph_with(st)(q) if r.solve_state is not None and r.solve_state.provisional else r
        return solve_hand_eye_robust(p, graph_with(st), lambda q: solve_hand_eye_staged(q, he_method, None,
                                                                                        False).result,
                                     consistency, outliers, image_drop_confirmation(),
                                     partial(refit_choice, left_out=refit_ms), _gate_pnp, stop,
                                     graph_with(st, provisional=True), finish)
    cv_ms: dict[str, float] = {}
    if opts.get("estimate_intrinsics") is None and p.camera_sigma is None:   # a declared camera: refine it?
        early: list = []
        result = solve_with(settings, partial(_intrinsics_first, p, settings, early)
                            if not opts.get("estimate_noise") else None)
        result, cv_ms = _choose_intrinsics(p, settings, result, solve_with, *early)
    else:
        result = solve_with(settings)
    log.debug("hand-eye graph: shared computations %s", dict(p.memo.counts))
    return _with_verdict(result, p, cv_ms or dict(refit_ms))


def _gate_pnp(q: HandEyeProblem) -> tuple[np.ndarray, np.ndarray]:
    """The outlier tool-pose gates' PnP of ``q``'s calibration images (:func:`_pnp`: through ``q.memo``, each image
    solved once per content and camera). Returns (T_cam_target, positions in the calibration images used)."""
    return _pnp(q, q.indices(calibration=True), q.marker_map, q.camera, [])[:2]


def _intrinsics_first(p: HandEyeProblem, settings: GraphSettings, early: list, robust: CalibrationResult) -> bool:
    """The ``stop`` of the declared camera's outlier pipeline (:func:`~fgcal.solvers.core.outliers.
    solve_hand_eye_robust`): the intrinsics CV (:func:`intrinsics_cv`) as soon as the robust solve has the tool-pose
    sigma — it reads only that sigma, not the refit — appended to ``early``. True (refined intrinsics chosen: the
    declared camera's refit and image stages would only make a result nobody uses) stops the pipeline there;
    False lets it go on from where it was (the memo's warm starts as before the CV: the same solves as without it)."""
    warm = dict(p.memo.warm) if p.memo is not None else None
    c, ms = intrinsics_cv(p, settings, robust.options.get("tool_sigma_m"), robust.options.get("tool_sigma_rad"),
                          robust.converged)
    early.append((c, ms, robust.converged))
    if c.chosen != c.baseline:
        return True
    if warm is not None:
        p.memo.warm.clear()
        p.memo.warm.update(warm)
    return False


def _choose_intrinsics(p: HandEyeProblem, settings: GraphSettings, declared: CalibrationResult, solve_with: Callable,
                       early: tuple | None = None) -> tuple[CalibrationResult, dict[str, float]]:
    """Keep the declared camera or refine its intrinsics (:func:`intrinsics_cv` at the result's tool-pose sigma;
    ``early``: its (Choice, scores, whether the robust solve converged), made by :func:`_intrinsics_first` after
    the declared camera's robust solve, which ``declared`` then is when the refined intrinsics won). Returns the
    chosen result (``solve_with`` the refined settings if they win) and its per-image left-out mean squares [px²]
    by image name."""
    if early is not None and (early[0].chosen != early[0].baseline or early[2] == declared.converged):
        c, ms, _ = early
    else:       # no early CV, or it ran on a robust solve that converged where the pipeline's result did not
        c, ms = intrinsics_cv(p, settings, declared.options.get("tool_sigma_m"),
                              declared.options.get("tool_sigma_rad"), declared.converged)
    result = declared if c.chosen == c.baseline else solve_with(replace(settings, estimate_intrinsics=True))
    if c.rows:      # what each candidate's hand-eye is worth: its translation 1σ (trust.declared_camera)
        c.rows[0]["hand_eye_sigma_mm"] = hand_eye_translation_sigma_mm(declared, p.setup)
        if result is not declared:
            c.rows[1]["hand_eye_sigma_mm"] = hand_eye_translation_sigma_mm(result, p.setup)
    result.add_choices([c])
    return result, ms


def hand_eye_translation_sigma_mm(result: CalibrationResult, setup: Setup) -> dict[str, float]:
    """Transform name -> the norm of its translation 1σ [mm] (both hand-eye transforms; {} without sigmas)."""
    s = np.asarray(result.parameter_sigmas, float)
    if s.shape != (12,) or not np.all(np.isfinite(s)):
        return {}
    return {name: float(1e3 * np.linalg.norm(s[6 * k + 3:6 * k + 6]))
            for k, name in enumerate((setup.base_side, setup.tool_side))}


def intrinsics_cv(p: HandEyeProblem, settings: GraphSettings, sigma_m: float | None, sigma_rad: float | None,
                  can: bool = True):  # noqa: ANN201 - (Choice, dict)
    """The declared camera against refined intrinsics: the graph solved both ways on all calibration images at the
    given tool-pose sigmas (from one start, :func:`fold_settings`), grouped k-fold CV by one Gauss–Newton step per
    fold from each solution (:func:`leave_out_image_rms`, left-out images scored through their reported poses),
    the paired one-standard-error rule with the declared camera first (:func:`fgcal.solvers.core.choices.choose`).
    Returns the :class:`~fgcal.solvers.core.choices.Choice` and the chosen candidate's per-image left-out mean
    squares [px²]."""
    from fgcal.records.choices import Choice
    from fgcal.solvers.core.choices import choose

    q = replace(p, tool_sigma_m=sigma_m, tool_sigma_rad=sigma_rad)
    folds = image_folds(q) if can else None
    what, names = "intrinsics", ("declared camera", "refined intrinsics")
    if folds is None:
        return Choice(what, names[0], names[0], note="too few calibration images (or no converged solve) to "
                                                     "cross-validate: the declared camera was kept"), {}
    fold = fold_settings(q, settings)
    cands = [(n, replace(fold, estimate_intrinsics=e).solve(q)) for n, e in zip(names, (False, True), strict=True)]
    cache: dict[int, dict[int, float]] = {}
    c, _, ms = choose(what, cands, folds, q.image_names, cache=cache,
                      scorer=partial(leave_out_image_rms, score=q, folds=folds), rule=HAND_EYE_CV_RULE)
    scored = [cache.get(id(r)) or {} for _, r in cands]
    common = sorted(set(scored[0]) & set(scored[1]))
    if len(c.rows) == 2 and common:
        margin = declared_margin(np.array([[sc[i] for i in common] for sc in scored]))
        c.rows[1].update(margin, declared_margin_folds="one-step")
        if c.chosen == names[1] and _margin_is_borderline(margin):
            # the trust check's verdict turns on this bound: score it on re-solved folds, the one-step folds'
            # reference (their ratios ran 1-6 % lower on the real ChArUco set, docs/hand-eye.md)
            scored = [resolved_image_rms(q, replace(fold, estimate_intrinsics=e).solve, folds,
                                         None if r.solve_state is None else r.solve_state.fold_steps)
                      for e, (_, r) in zip((False, True), cands, strict=True)]
            common = sorted(set(scored[0]) & set(scored[1]))
            if common:
                c.rows[1].update(declared_margin(np.array([[sc[i] for i in common] for sc in scored])),
                                 declared_margin_folds="re-solved",
                                 declared_over_refined_lower_one_step=margin.get("declared_over_refined_lower"))
    log.info("hand-eye: %s", c.line())
    return c, ms


#: a one-step lower bound of the declared / refined ratio within this factor of 1 is re-scored on re-solved folds
#: (the one-step and re-solved bounds differed by up to 6 % on the real ChArUco set; docs/hand-eye.md)
BORDERLINE_LOWER = 1.10


def _margin_is_borderline(margin: dict[str, float]) -> bool:
    """Whether :func:`fgcal.solvers.core.trust.declared_camera` could judge ``margin`` otherwise on re-solved folds:
    the ratio beyond its failure level and the lower bound within :data:`BORDERLINE_LOWER` of 1."""
    from fgcal.solvers.core.trust import DECLARED_CAMERA_FAIL

    lower = margin.get("declared_over_refined_lower")
    return (lower is not None and margin["declared_over_refined"] > DECLARED_CAMERA_FAIL
            and 1.0 / BORDERLINE_LOWER <= lower <= BORDERLINE_LOWER)


def resolved_image_rms(p: HandEyeProblem, solve: Callable[[HandEyeProblem], CalibrationResult],
                       folds: Sequence[Collection[str]], starts: dict[frozenset, gtsam.Values] | None = None
                       ) -> dict[int, float]:
    """Cross-validation by re-solving: for each fold (image names) ``solve`` on ``p`` without the fold's images
    (they become validation images), each left-out calibration image scored through its reported tool pose
    (:func:`image_scores`). Image index -> RMS [px]; a fold whose solve does not converge scores nothing. The
    reference of :func:`leave_out_image_rms`' one Gauss–Newton step (tests/test_hand_eye_cv.py). With the problem's
    memo each fold stops at :data:`RESOLVED_FOLD_TOLERANCE` (restored afterwards), warm-started at its entry of
    ``starts`` (fold as a
    frozenset of names -> values: the candidate's one-step solution of that fold, ``solve_state.fold_steps`` after
    :func:`leave_out_image_rms`) or else at the previous fold's solution."""
    out: dict[int, float] = {}
    with _memo_tolerance(p.memo, RESOLVED_FOLD_TOLERANCE):    # the fold solves only score their left-out images
        for fold in folds:
            q = replace(p, is_calibration=p.is_calibration & ~np.isin(p.image_names, list(fold)))
            start = (starts or {}).get(frozenset(fold))
            if p.memo is not None and start is not None:
                _warm_at(q, start)
            r = solve(q)
            idx = [i for i, n in enumerate(p.image_names)
                   if n in fold and p.is_calibration[i] and len(p.marker_ids[i])]
            if r.converged:
                out.update(zip(idx, image_scores(p, r, idx), strict=True))
    return out


@contextmanager
def _memo_tolerance(memo: SolveMemo | None, tolerance: float) -> Iterator[None]:
    """``memo``'s LM tolerance set for the solves inside, restored afterwards (no memo: nothing changes, the
    solver's 1e-8)."""
    if memo is None:
        yield
        return
    saved = memo.relative_tolerance
    memo.relative_tolerance = tolerance
    try:
        yield
    finally:
        memo.relative_tolerance = saved


def _warm_at(q: HandEyeProblem, values: gtsam.Values) -> None:
    """Make ``values`` (a hand-eye graph's variables: hand-eye, intrinsics, marker-corner scale, tool poses) the warm
    start of ``q``'s next solve of that structure (``q.memo``, :func:`_solve_lm`; at ``q``'s tool-pose sigmas)."""
    B, T, Kk = gtsam.symbol("b", 0), gtsam.symbol("t", 0), gtsam.symbol("k", 0)
    entry: dict = {k: values.atPose3(k).matrix() for k in (B, T)}
    entry.update({k: values.atVector(k) for k in (Kk, K.MARKER_CORNER_SCALE) if values.exists(k)})
    held = q.tool_sigma_m == 0 and q.tool_sigma_rad == 0
    if not held:
        entry["tool"] = {n: values.atPose3(gtsam.symbol("e", i)).matrix() for i, n in enumerate(q.image_names)
                         if values.exists(gtsam.symbol("e", i))}
    structure = (held, values.exists(Kk), values.exists(K.MARKER_CORNER_SCALE))
    q.memo.warm[structure] = q.memo.warm[(*structure, q.tool_sigma_m, q.tool_sigma_rad)] = entry


#: LM's relative cost decrease at which the outlier stages' refit candidates and the problem with the rejected images
#: put back stop (with a memo): they are scored by one-step folds, which step from near the minimum to the fold's
#: to first order; the one returned is solved again to 1e-8 from there (``finish`` of
#: :func:`~fgcal.solvers.core.outliers.solve_hand_eye_robust`, with its frame check)
CANDIDATE_TOLERANCE = 1e-4

#: LM's relative cost decrease at which a fold of :func:`resolved_image_rms` stops (with a memo; the solver's
#: 1e-8 otherwise): the fold solves only score their left-out images, and each starts at its one-step solution,
#: so most stop after one iteration. 1e-2 (1e-3 until docs/speed.md section 20): on the real split 2 and the five
#: borderline renders of docs/hand-eye.md the verdict's ratio and bound within 0.35 % of 1e-3's and 0.6 % of folds
#: solved to 1e-8, every grade the same; split 2's default solve 70 fewer Jacobian evaluations of 534
RESOLVED_FOLD_TOLERANCE = 1e-2


def declared_margin(scores: np.ndarray) -> dict[str, float]:
    """How many times worse the declared camera predicts the left-out images than refined intrinsics (``scores``:
    (2, n) left-out RMS [px] per image, declared first): the paired per-image RMS ratio as a geometric mean and
    its one-sided lower confidence bound (:func:`fgcal.solvers.core.trust.rms_ratio_bound`: Student's t on the
    logarithms, robust to the few images far off-centre that carry most of a focal-length error) — what
    :func:`fgcal.solvers.core.trust.declared_camera` judges. {} with too few images."""
    from fgcal.solvers.core.trust import rms_ratio_bound

    ok = np.all(np.isfinite(scores) & (scores > 0), axis=0)
    b = rms_ratio_bound(scores[0, ok] ** 2 / scores[1, ok] ** 2)
    return {} if b is None else {"declared_over_refined": b.ratio, "declared_over_refined_lower": b.lower,
                                 "n_pairs": b.n}


#: how the hand-eye graph's choices are made (:func:`_choose_intrinsics`)
HAND_EYE_CV_RULE = ("grouped 5-fold cross-validation over the calibration images (grouped by pose_id; one "
                    "Gauss–Newton step per fold from each candidate's solution; left-out images scored through "
                    "their reported tool poses); the first candidate, baseline first, within one paired standard "
                    "error of the best mean per-image RMS")


def hand_eye_checks(result: CalibrationResult, p: HandEyeProblem, cv_ms: dict[str, float] | None = None) -> list:
    """The trust checks of a hand-eye-only result (:mod:`fgcal.solvers.core.trust`): held-out images through their
    reported tool poses against the calibration images (their cross-validated scores when the solve ran a CV,
    ``cv_ms``: image name -> mean squared residual [px²]; else the calibration images through their reported
    poses), the noise, the tool-pose corrections against their declared accuracy, the lens model of
    fgcal-calibrated intrinsics, and (graph) a declared camera the intrinsics CV refuted
    (:func:`fgcal.solvers.core.trust.declared_camera`)."""
    from fgcal.solvers.core.trust import (
        SKIP,
        Check,
        declared_camera,
        held_out,
        lens_model,
        noise_inflation,
        tool_pose_consistency,
    )

    def ms(images) -> dict[str, float]:  # noqa: ANN001
        images = [i for i in images if len(p.marker_ids[i])]
        return {p.image_names[i]: float(v) ** 2 for i, v in zip(images, image_scores(p, result, images),
                                                                 strict=True) if np.isfinite(v)}

    val = list(p.indices(calibration=False))
    checks = []
    if val:
        ref, what = (cv_ms, "cross-validation on the calibration images") if cv_ms else \
            (ms(p.indices(calibration=True)), "the calibration images through their reported poses")
        checks.append(held_out(ms(val), ref, what, "px"))
    else:
        checks.append(Check("held_out", SKIP, "no validation images"))
    checks.append(noise_inflation(result.noise_estimation))
    m, o = result.metrics or {}, result.options or {}
    if "tool_pose_correction_mean_mm" in m:
        checks.append(tool_pose_consistency(float(m["tool_pose_correction_mean_mm"]),
                                            float(m["tool_pose_correction_mean_deg"]), o.get("tool_sigma_m"),
                                            o.get("tool_sigma_rad"), str(o.get("tool_pose_prior", ""))))
    if p.camera_sigma is not None:
        checks.append(lens_model(p.camera_warning))
    elif result.method == "graph":      # a declared camera the graph's CV refined (staged: trust.camera_refuted)
        c = next((c for c in result.choices if c.what == "intrinsics"), None)
        if c is not None:
            checks.append(declared_camera(c))
    return checks


def _with_verdict(result: CalibrationResult, p: HandEyeProblem, cv_ms: dict[str, float], extra: list | None = None
                  ) -> CalibrationResult:
    """The result with its verdict, with the hand-eye trust checks (:func:`hand_eye_checks`)."""
    from fgcal.records.verdict import verdict_for

    checks = hand_eye_checks(result, p, cv_ms) if result.converged else []
    result.verdict = verdict_for(result, None, checks=checks + list(extra or []))
    return result


@dataclass(frozen=True)
class GraphSettings:
    """The hand-eye graph's solve settings (the options of :func:`solve_hand_eye_graph` besides the problem)."""

    loss: Loss = Loss.HUBER
    loss_k: float = 3.0
    max_iterations: int = 100
    estimate_intrinsics: bool | None = None
    intrinsics_prior_sigmas: np.ndarray | None = None
    handeye_method: str = "shah"
    #: (base side, tool side) the graph starts from; None: its own staged solve (see :func:`fold_settings`)
    start: tuple[np.ndarray, np.ndarray] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "loss", parse_loss(self.loss, "loss"))

    def solve(self, q: HandEyeProblem, check_frames: bool | None = None, estimate_noise: bool | None = False,
              tool_pose_prior: str | None = "declared") -> CalibrationResult:
        """:func:`solve_hand_eye_graph` with these settings (default: the problem's sigmas, no frame check: an
        internal solve)."""
        return solve_hand_eye_graph(q, self.loss, self.loss_k, self.max_iterations, self.estimate_intrinsics,
                                    self.intrinsics_prior_sigmas, self.handeye_method, check_frames, estimate_noise,
                                    tool_pose_prior, self.start)


def fold_settings(p: HandEyeProblem, settings: GraphSettings) -> GraphSettings:
    """``settings`` for the many internal solves of a CV on ``p`` (folds, candidates): every solve starts from one
    solve of all of ``p``'s calibration images instead of its own staged one: PnP + AX = ZB refined on the
    corners with the reported poses held (:func:`refine_reprojection`). The start only seeds LM — each fold
    still converges to its own minimum — and saves one PnP + hand-eye solve and most LM iterations per fold and
    candidate. Settings that already carry a start are returned as they are."""
    if settings.start is not None:
        return settings
    key = None
    if p.memo is not None:
        key = digest("start", settings.handeye_method, settings.loss, settings.loss_k, settings.max_iterations,
                     _graph_key(replace(p, tool_sigma_m=0.0, tool_sigma_rad=0.0), p.indices(calibration=True), None,
                                settings.loss, settings.loss_k, 0))     # the start holds the poses at any sigma
        hit = p.memo.get("starts", key)
        if hit is not None:
            return replace(settings, start=hit)
    st = solve_hand_eye_staged(p, settings.handeye_method, None, validate=False).result
    held_p = replace(p, tool_sigma_m=0.0, tool_sigma_rad=0.0)
    used = np.array([i for i in p.indices(calibration=True) if len(p.marker_ids[i])], int)
    g, solved = _held_solve(held_p, used, st.transforms[p.setup.base_side], st.transforms[p.setup.tool_side],
                            None, settings.loss, settings.loss_k, settings.max_iterations)
    values, _, status, _ = solved
    X_b, X_t = (values.atPose3(g.B).matrix(), values.atPose3(g.T).matrix()) if status == "converged" else \
        (st.transforms[p.setup.base_side], st.transforms[p.setup.tool_side])
    if key is not None:
        p.memo.starts[key] = (X_b, X_t)
        if status == "converged":   # the minimum of the held graph: where its next solve starts
            held = (True, False, _has_corner_scale(p, p.indices(calibration=True)))
            p.memo.warm.setdefault(held, {gtsam.symbol("b", 0): X_b, gtsam.symbol("t", 0): X_t})
            if p.memo.relative_tolerance == 1e-8:
                # this is the converged held-pose solve of these images at the declared camera (the tool-pose prior
                # CV's sigma 0, the intrinsics CV's declared candidate, the final solve when they are chosen): kept
                # as that graph's LM solution, so that none of them runs LM again from its own minimum
                lm_key = _graph_key(held_p, used, None, settings.loss, settings.loss_k, settings.max_iterations)
                p.memo.lm.setdefault(lm_key, solved)
    return replace(settings, start=(X_b, X_t))


def _held_solve(p: HandEyeProblem, used, T_base_side: np.ndarray, T_tool_side: np.ndarray,
                intrinsics_sigmas: np.ndarray | None, loss: str, loss_k: float, max_iterations: int
                ) -> tuple[_HandEyeGraph, tuple[gtsam.Values, list, str, str]]:
    """LM of the hand-eye graph of ``p``'s images ``used`` with the poses held, from the given hand-eye (no memo):
    (the graph, (values, history, status, message))."""
    g = _HandEyeGraph(replace(p, tool_sigma_m=0.0, tool_sigma_rad=0.0), used, T_base_side, T_tool_side,
                      intrinsics_sigmas, loss, loss_k)
    return g, levenberg_marquardt(g.graph, g.values, max_iterations, 1e-8, 1e-7, None)


def image_drop_confirmation(k: int = 5) -> Callable:
    """``confirm(q_keep, q_drop, dropped, kept) -> (bool, cv numbers)`` for
    :func:`fgcal.solvers.core.outliers.solve_hand_eye_robust`: True when leaving the rejected images out predicts the
    *other* calibration images better.

    ``dropped`` / ``kept``: the graph solved on ``q_drop`` (without the rejected images) and on ``q_keep`` (with
    them). Grouped k-fold CV over the calibration images of ``q_drop`` (grouped by pose_id): each fold is one
    Gauss–Newton step from each solution without the fold's images (:func:`leave_out_image_rms`), and each left-out
    image is scored by its reprojection RMS through its reported tool pose. The rejection stands only when the
    mean score without the images is lower by more than one paired standard error
    (:func:`fgcal.solvers.core.choices.choose`, "kept" being the baseline). A wrong reported pose bends the
    hand-eye for every image; an image that only shows where the camera model is poor does not. Too few images to
    cross-validate: the images are kept (the rule's default).
    """
    from fgcal.solvers.core.choices import choose

    def confirm(q_keep: HandEyeProblem, q_drop: HandEyeProblem, dropped: CalibrationResult,
                kept: CalibrationResult) -> tuple[bool, dict]:
        folds = image_folds(q_drop, k)
        if folds is None:
            n = sum(1 for i in q_drop.indices(calibration=True) if len(q_drop.marker_ids[i]))
            log.info("hand-eye outliers: %d calibration images are too few to cross-validate the image "
                     "rejections; the images are kept", n)
            return False, {"too_few_images": n}
        c, _, _ = choose("image rejections", [("kept", kept), ("left out", dropped)], folds, q_drop.image_names,
                         cache={}, scorer=partial(leave_out_image_rms, score=q_drop, folds=folds),
                         rule=HAND_EYE_CV_RULE)
        rows = {r["candidate"]: r for r in c.rows}
        if len(rows) < 2:
            log.info("hand-eye outliers: the image rejections could not be cross-validated (%s); the images are "
                     "kept", c.note or "a candidate failed")
            return False, {"not_cross_validated": c.note or "a candidate failed"}
        w, wo = rows["kept"], rows["left out"]
        se = max(w["se_px"], wo["se_px"])
        log.info("hand-eye outliers: CV of the image rejections: with them %.3f px, without %.3f px (paired SE "
                 "%.3f) -> %s", w["mean_px"], wo["mean_px"], se, c.chosen)
        return c.chosen == "left out", {"cv_px_with_images": w["mean_px"], "cv_px_without_images": wo["mean_px"],
                                        "paired_se_px": se}
    return confirm
