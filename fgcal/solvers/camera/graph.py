"""The joint solve: one GTSAM factor graph over twists, joint values, hand-eye, marker map and intrinsics.

Variables (keys in :mod:`fgcal.factors.keys`):
  * the twist ``[ω, v]`` of every joint (Vector6, additive), around the nominal model;
  * the base-side and tool-side hand-eye poses (eye-to-hand: T_base_cam, T_tool_target; eye-in-hand:
    T_base_target, T_tool_cam) (Pose3);
  * the pose T_target_marker of every marker but the reference one, which fixes the target frame (optional);
  * the intrinsics ``[fx, fy, cx, cy, k1, k2, p1, p2, k3]`` (Vector9, optional);
  * the true joint values of every calibration configuration (Vector n, optional).
  * the marker-corner scale s of a ChArUco ``features: both`` board (Vector1: marker corners at
    ``centre + s (corner - centre)``; when saddle corners and marker corners are seen).
Factors: the reprojection of every detected corner (one factor per image, per-corner sigma and robust loss),
encoder priors tying joint values to readings, priors on the twists (around nominal), on the marker map
(around its nominal geometry) and on the intrinsics, and the gauge factor (:mod:`fgcal.factors.gauge`).

Kinematic error model (``GraphOptions.model``, :mod:`fgcal.kinematics.error_model`): ``poe`` (the
twists above; the default for robots with a prismatic joint), ``dh`` (the default for all-revolute robots, by the
camera cross-validation evidence of docs/error-models.md) or ``frames`` / ``offsets`` / ``+compliance`` /
``+gains``, where one Vector variable δ
(the model's minimal parameters, Gaussian prior ``model_prior_scale`` x the documented sigmas) replaces the
twists; its Jacobian is chained from the twist / joint Jacobians of the reprojection factor
(``J_ξ ∂ξ/∂δ + Σ_b J_q,b ∂q_eff,b/∂δ``) and its gauge directions (:meth:`ErrorModel.gauge`) with the hand-eye
compensations ``δX_b = Ad(X_b⁻¹) a``, ``δX_t = −Ad(X_t⁻¹) b`` are pinned by the gauge factor.

Gauge: the home pose T_st(0) is held at its nominal value (the tool-side pose absorbs any home error: the
camera cannot tell them apart), the reference marker fixes the target frame, and the 6-dof base gauge is
removed by the gauge factor. Solved by Levenberg–Marquardt with diagonal damping, iterated here so that
every iteration is recorded and a failed or non-decreasing solve is reported as not converged.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace

import gtsam
import numpy as np

from fgcal.errors import InputError, SolveError
from fgcal.factors import keys as K
from fgcal.factors.gauge import gauge_directions, gauge_factor, model_gauge_basis
from fgcal.factors.projection import camera_from_intrinsics, intrinsics_names, intrinsics_vector
from fgcal.factors.reprojection import (
    ChainJacobianMap,
    ChainState,
    CornerBatch,
    SharedEvaluation,
    blocks_of_rows,
    reprojection_residual,
    reprojection_rows,
)
from fgcal.factors.robust import Loss, parse_loss
from fgcal.io.dataset import Kind
from fgcal.kinematics.error_model import ErrorModel, parse_model
from fgcal.kinematics.lie import pose_parameters
from fgcal.kinematics.robot import Robot
from fgcal.kinematics.setup import Setup
from fgcal.records.model_values import ModelValues
from fgcal.records.problem import VisionProblem
from fgcal.records.result import CalibrationResult, Residuals
from fgcal.records.solve_state import SolveState
from fgcal.solvers.core import noise, rounds
from fgcal.solvers.core.lm import is_indeterminate, levenberg_marquardt
from fgcal.solvers.core.model_choice import DEFAULT_MODEL, resolve_model_name
from fgcal.vision.camera import FISHEYE, RADTAN, RATIONAL, Camera
from fgcal.vision.observations import FEATURE_KINDS, ImageCorners

log = logging.getLogger(__name__)

#: prior std of the marker-corner scale around 1 [-] (ChArUco features: both; response biases of edge-refined
#: corners are ~1-2.5 %, docs/targets.md): wide, the saddle corners determine it
MARKER_CORNER_SCALE_PRIOR_SIGMA = 0.05

#: LM's initial damping of the joint graph
LAMBDA_INITIAL = 1e-7

#: intrinsics prior std when nothing better is known: [fx, fy, cx, cy] [px], k1, k2, p1, p2, k3
GENERIC_INTRINSICS_SIGMAS = (20.0, 20.0, 20.0, 20.0, 0.1, 0.1, 0.01, 0.01, 0.1)
#: the same per lens model (``Camera.intrinsics`` order): rational adds k4 k5 k6, fisheye has k1..k4
_GENERIC_SIGMAS_BY_MODEL = {RADTAN: GENERIC_INTRINSICS_SIGMAS, RATIONAL: (*GENERIC_INTRINSICS_SIGMAS, 0.1, 0.1, 0.1),
                            FISHEYE: (20.0, 20.0, 20.0, 20.0, 0.1, 0.1, 0.1, 0.1)}


#: the generic prior std of fx, fy, cx, cy as a fraction of the focal length (a declared camera from a datasheet,
#: another focus or another lens setting is off by a few %; 20 px, 2 % of a 950 px webcam, pulled a 5 % wrong fx
#: back by 2.3 px on a rendered hand-eye set: 1.5 mm on T_tool_cam, 4x the clean error)
GENERIC_PIXEL_SIGMA_OF_FOCAL = 0.1


def generic_intrinsics_sigmas(model: str = RADTAN, camera: Camera | None = None) -> np.ndarray:
    """The generic intrinsics prior std of a lens model (:data:`GENERIC_INTRINSICS_SIGMAS` for pinhole-radtan);
    with ``camera``, fx, fy, cx, cy get max(20 px, :data:`GENERIC_PIXEL_SIGMA_OF_FOCAL` x its focal length)."""
    s = np.array(_GENERIC_SIGMAS_BY_MODEL[model], float)
    if camera is not None:
        s[:4] = np.maximum(s[:4], GENERIC_PIXEL_SIGMA_OF_FOCAL * max(float(camera.fx), float(camera.fy)))
    return s


def intrinsics_prior_sigmas_checked(sigmas, camera: Camera) -> np.ndarray:  # noqa: ANN001
    """User-given intrinsics prior sigmas as an array of the camera's ``4 + n`` values, or an InputError."""
    s = np.asarray(sigmas, float).ravel()
    names = camera.lens.intrinsics_names
    if len(s) != len(names):
        raise InputError(f"intrinsics_prior_sigmas: a {camera.model} camera needs {len(names)} values "
                         f"({', '.join(names)}), got {len(s)}")
    return s

@dataclass(frozen=True)
class GraphOptions:
    """Settings of the joint solve (units in the names; every sigma must be > 0).

    Attributes:
        estimate_intrinsics, estimate_marker_map, estimate_joints: switch variable blocks on / off;
            ``estimate_intrinsics=None`` (default) estimates them when they come from fgcal's ChArUco
            calibration (the problem carries their sigma): the graph then refines them with that prior, which
            on rendered data cut the validation error by 15–25 % (docs/studies/study.md); intrinsics given in
            dataset.yaml are kept fixed.
        pixel_sigma_px, joint_sigma_rad: measurement noise (None: the problem's / dataset's values).
        twist_prior_sigma: prior std of every twist component around nominal [-] for ω, [m] for v.
        marker_prior_sigma_rad, marker_prior_sigma_m: prior std of each marker pose around its nominal pose.
        intrinsics_prior_sigmas: prior std of [fx, fy, cx, cy [px], *coefficients] (``Camera.intrinsics`` order:
            k1, k2, p1, p2, k3 for pinhole-radtan; checked against the camera when the graph is built); None: 3x the
            ChArUco calibration's own std (OpenCV's std assumes white corner noise and is optimistic: the
            focal length of rendered calibrations is off by ~2.3 of its sigmas), or
            :data:`GENERIC_INTRINSICS_SIGMAS` when the intrinsics came from dataset.yaml.
        loss, loss_k: per-corner robust loss ("huber", "cauchy", "none") and its threshold [sigmas].
        max_iterations, relative_tolerance: LM stopping rules (relative decrease of the cost).
        gauge_sigma: std of the gauge factor (pins the 6 base-gauge directions; the data carry no
            information along them, so the value does not bias the fit).
        compute_covariance: compute marginal covariances and the identifiability report.
        configs_per_factor: configurations whose images share one reprojection factor (one vectorised
            Python call each; 1 = a factor per configuration).
        twist_prior_sigma_v_m: prior std of the twists' v components [m] (the robot's nominal dimensions,
            a metric reference); None: ``twist_prior_sigma``.
        estimate_target_scale, target_scale_prior_sigma: a scale factor of the printed markers (printers
            scale by ~1 %; biased corners shrink markers by ~1 %), prior 1 ± sigma [-]; it needs another
            metric reference: set ``twist_prior_sigma_v_m`` (e.g. 0.002 m, the robot's nominal dimensions).
            Off by default: with unbiased (edge) corners and a measured marker length, the marker length is
            the better reference (docs/joint-graph.md).
        length_prior_sigma_m: caps the error model's joint-line length sigmas [m] (the robot's nominal
            dimensions as the metric reference of a free target scale; angles keep ``model_prior_scale``).
        model, model_prior_scale: the kinematic error model (docs/error-models.md) and its prior strength;
            ``"default"``: ``dh`` for an all-revolute robot (the camera cross-validation evidence,
            docs/error-models.md), else ``poe`` (the free twists).
        kind_pixel_sigma_px: feature kind -> the sigma [px] that takes the place of ``pixel_sigma_px`` for the
            corners of that kind (``edge``, ``subpix``: the marker corners of a ChArUco board with ``features:
            both``, their own noise groups, fgcal.solvers.core.noise.corner_groups); each corner's own sigma is scaled
            by it over the problem's pixel sigma. Empty: every kind uses ``pixel_sigma_px``.
        estimate_marker_corner_scale, marker_corner_scale_prior_sigma: the marker-corner scale s of a ChArUco
            ``features: both`` board (marker corner at ``centre + s (corner - centre)``: edge-refined corners shrink
            or grow under a non-linear camera response), one Vector1 variable with prior 1 ± sigma [-]; None
            (default): estimated when the calibration images hold saddle corners (which carry the board's scale)
            and marker corners; without saddle corners it stays 1 (fgcal.solvers.camera.graph._marker_corner_offsets).
    """

    estimate_intrinsics: bool | None = None
    estimate_marker_map: bool = True
    estimate_joints: bool = True
    pixel_sigma_px: float | None = None
    joint_sigma_rad: float | None = None
    twist_prior_sigma: float = 0.05
    marker_prior_sigma_rad: float = 0.02
    marker_prior_sigma_m: float = 0.003
    intrinsics_prior_sigmas: tuple[float, ...] | None = None
    loss: Loss = Loss.HUBER
    loss_k: float = 3.0
    max_iterations: int = 100
    relative_tolerance: float = 1e-8
    gauge_sigma: float = 1e-6
    compute_covariance: bool = True
    configs_per_factor: int = 2
    twist_prior_sigma_v_m: float | None = None
    estimate_target_scale: bool = False
    target_scale_prior_sigma: float = 0.02
    model: str = "default"
    model_prior_scale: float = 1.0
    length_prior_sigma_m: float | None = None
    kind_pixel_sigma_px: tuple[tuple[str, float], ...] = ()
    estimate_marker_corner_scale: bool | None = None
    marker_corner_scale_prior_sigma: float = MARKER_CORNER_SCALE_PRIOR_SIGMA

    def __post_init__(self) -> None:
        for name in ("twist_prior_sigma", "marker_prior_sigma_rad", "marker_prior_sigma_m", "loss_k",
                     "relative_tolerance", "gauge_sigma", "marker_corner_scale_prior_sigma"):
            if not float(getattr(self, name)) > 0:
                raise InputError(f"GraphOptions.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("pixel_sigma_px", "joint_sigma_rad", "twist_prior_sigma_v_m", "length_prior_sigma_m"):
            v = getattr(self, name)
            if v is not None and not float(v) > 0:
                raise InputError(f"GraphOptions.{name} must be > 0, got {v!r}")
        if self.intrinsics_prior_sigmas is not None and (len(self.intrinsics_prior_sigmas) not in (8, 9, 12)
                                                         or min(self.intrinsics_prior_sigmas) <= 0):
            raise InputError("GraphOptions.intrinsics_prior_sigmas needs 9 values > 0 (fx, fy, cx, cy [px], k1, k2, "
                             "p1, p2, k3; rational: 12 with k4 k5 k6, fisheye: 8 with k1..k4)")
        object.__setattr__(self, "loss", parse_loss(self.loss, "GraphOptions.loss"))
        if int(self.configs_per_factor) < 1:
            raise InputError(f"GraphOptions.configs_per_factor must be >= 1, got {self.configs_per_factor}")
        if int(self.max_iterations) < 1:
            raise InputError(f"GraphOptions.max_iterations must be >= 1, got {self.max_iterations}")
        if self.model != DEFAULT_MODEL:
            parse_model(self.model)
        if not (np.isfinite(self.model_prior_scale) and self.model_prior_scale > 0):
            raise InputError(f"GraphOptions.model_prior_scale must be > 0, got {self.model_prior_scale!r}")
        object.__setattr__(self, "kind_pixel_sigma_px", tuple((str(k), float(v)) for k, v in
                                                              dict(self.kind_pixel_sigma_px).items()))
        for k, v in self.kind_pixel_sigma_px:
            if k not in FEATURE_KINDS or not (np.isfinite(v) and v > 0):
                raise InputError(f"GraphOptions.kind_pixel_sigma_px: expected feature kind ({FEATURE_KINDS}) -> "
                                 f"sigma > 0 [px], got {k!r}: {v!r}")


@dataclass
class _Layout:
    """Which quantities are variables, their keys, and the constant values of the others."""

    n: int
    twist_keys: list[int]
    base_key: int
    tool_key: int
    marker_keys: dict[int, int]                 # marker id -> key (estimated markers only)
    marker_const: dict[int, np.ndarray]         # marker id -> fixed pose
    intr_key: int | None
    intr_const: np.ndarray
    scale_key: int | None
    joint_keys: dict[int, int]                  # config -> key
    joints_const: np.ndarray                    # (c, n) readings (used when joints are not variables)
    T_home: np.ndarray
    setup: Setup
    images: list[int] = field(default_factory=list)
    obs: list[ImageCorners] = field(default_factory=list)
    left_out: set[int] = field(default_factory=set)   # markers seen in one calibration image: not in the result
    model: ErrorModel | None = None             # set by _layout; free_twists (poe): the twists, else one δ
    robot: object = None                        # its chart centre (the nominal robot)
    camera_model: str = RADTAN                  # the lens model of the intrinsics (fgcal.vision.camera)
    memo: dict = field(default_factory=dict, repr=False)   # name -> (δ bytes, value): see _of_delta
    factor_configs: list[tuple[int, ...]] = field(default_factory=list)   # graph factor -> its configurations
    scale_whole_target: bool = False            # a rigid board: the target scale acts on the whole board
    row_groups: dict[int, list[str]] = field(default_factory=dict)   # graph factor -> noise group per row
    mc_scale_key: int | None = None             # the marker-corner scale (ChArUco features: both)
    mc_offsets: dict[int, np.ndarray] = field(default_factory=dict)   # feature id -> offset from its marker centre

    @property
    def kin_keys(self) -> list[int]:
        """Keys of the kinematic variables: the twists, or the error model's δ (none for ``frames``)."""
        if self.model.free_twists:
            return list(self.twist_keys)
        return [K.MODEL_PARAMS] if self.model.n_params else []

    def param_keys(self) -> list[int]:
        out = [*self.kin_keys, self.base_key, self.tool_key, *self.marker_keys.values()]
        out += [self.intr_key] if self.intr_key is not None else []
        out += [self.scale_key] if self.scale_key is not None else []
        return out + ([self.mc_scale_key] if self.mc_scale_key is not None else [])


def _joint_values(values: gtsam.Values, L: _Layout, configs: list[int]) -> np.ndarray:
    """(B, n) joint values of ``configs``: their variables, or the readings where joints are not variables."""
    return np.stack([values.atVector(L.joint_keys[c]) if c in L.joint_keys else L.joints_const[c] for c in configs])


def _state(values: gtsam.Values, L: _Layout, configs: list[int], marker_ids: np.ndarray,
           Q: np.ndarray | None = None) -> ChainState:
    """The chain state of a batch (cam / target sides already arranged for the setup; with an error model the
    twists of δ and the effective joint angles); ``Q``: the configurations' joint values if already read."""
    Q = _joint_values(values, L, configs) if Q is None else Q
    if L.model.free_twists:
        twists = np.stack([values.atVector(k) for k in L.twist_keys])
    else:
        d = _delta(values, L)
        twists, Q = _of_delta(L, "twists", d), L.model.effective_joints(L.robot, d, Q)
    Tm = np.stack([values.atPose3(L.marker_keys[i]).matrix() if i in L.marker_keys else L.marker_const[i]
                   for i in marker_ids])
    intr = values.atVector(L.intr_key) if L.intr_key is not None else L.intr_const
    Xb, Xt = values.atPose3(L.base_key).matrix(), values.atPose3(L.tool_key).matrix()
    cam, tgt = L.setup.split(Xb, Xt)
    scale = float(values.atVector(L.scale_key)[0]) if L.scale_key is not None else 1.0
    mcs = float(values.atVector(L.mc_scale_key)[0]) if L.mc_scale_key is not None else 1.0
    return ChainState(twists, L.T_home, Q, cam, tgt, Tm, intr, scale, L.scale_whole_target, L.camera_model, mcs)


def _with_offsets(L: _Layout, batch: CornerBatch) -> CornerBatch:
    """``batch`` with each corner's offset from its marker centre when the layout estimates the marker-corner
    scale (the one place batches get them: the factors, the CV predictions, the residuals)."""
    if L.mc_scale_key is None:
        return batch
    off = np.stack([L.mc_offsets.get(int(m), np.zeros(3)) for m in batch.marker_ids])
    return replace(batch, scale_offset=off[batch.marker_index])


def _marker_corner_offsets(problem: VisionProblem, opts: GraphOptions, images: list) -> dict[int, np.ndarray]:
    """feature id -> offset from its marker centre [m] of the marker corners, when the marker-corner scale is a
    variable: asked for, or (``estimate_marker_corner_scale=None``) a ChArUco ``features: both`` map whose
    calibration images hold saddle corners and marker corners (the saddle corners carry the board's scale; with
    marker corners alone s would rest on the marker pitch only, and it stays 1). {} otherwise."""
    from fgcal.vision.boards import determines_marker_corner_scale, is_marker_corner_id, marker_corner_offsets

    mm, asked = problem.marker_map, opts.estimate_marker_corner_scale
    if asked is False:
        return {}
    seen = any(is_marker_corner_id(o.marker_ids).any() for _, o in images) and mm.points_per_feature == 1
    if asked and not seen:
        raise InputError("estimate_marker_corner_scale: the calibration images show no marker corners (it needs a "
                         "ChArUco board with features: both)")
    if asked is None and not determines_marker_corner_scale(o.marker_ids for _, o in images):
        return {}
    off = marker_corner_offsets(mm, mm.ids)
    return {int(f): d for f, d in zip(mm.ids, off, strict=True) if np.any(d != 0)}


def _delta(values: gtsam.Values, L: _Layout) -> np.ndarray:
    return values.atVector(K.MODEL_PARAMS) if L.model.n_params else np.zeros(0)


def _of_delta(L: _Layout, name: str, d: np.ndarray) -> np.ndarray:
    """``L.model.<name>(L.robot, d)`` (``twists`` or ``twist_jacobian``: functions of δ alone), kept for the last δ:
    every batch factor of one linearisation (and every image of :func:`_assemble`) asks for the same δ, and the
    model's per-joint geometry is the costliest Python of the error function. Read-only (shared between calls)."""
    key = np.asarray(d, float).tobytes()
    hit = L.memo.get(name)
    if hit is None or hit[0] != key:
        value = np.asarray(getattr(L.model, name)(L.robot, d))
        value.flags.writeable = False
        hit = L.memo[name] = (key, value)
    return hit[1]


def _batch_blocks(L: _Layout, configs: list[int], marker_ids: np.ndarray
                  ) -> list[tuple[int, Callable[[dict], np.ndarray]]]:
    """The variables of a batch's reprojection factor, in order, each with the function that picks its Jacobian
    block from :func:`blocks_of_rows` of the batch's rows (:func:`reprojection_rows`, :func:`_chain_model`): the one
    place that ties the factor's keys to its Jacobian slots."""
    out: list[tuple[int, Callable[[dict], np.ndarray]]] = []
    if L.model.free_twists:
        out += [(k, lambda J, i=i: J["twists"][:, 6 * i: 6 * i + 6]) for i, k in enumerate(L.twist_keys)]
    elif L.model.n_params:
        out.append((K.MODEL_PARAMS, lambda J: J["delta"]))
    base, tool = ("target_side", "cam_side") if L.setup.camera_on_tool else ("cam_side", "target_side")
    out += [(L.base_key, lambda J: J[base]), (L.tool_key, lambda J: J[tool])]
    out += [(L.joint_keys[c], lambda J, b=b: J["q"][b]) for b, c in enumerate(configs) if c in L.joint_keys]
    out += [(L.marker_keys[m], lambda J, b=b: J["markers"][b]) for b, m in enumerate(marker_ids)
            if m in L.marker_keys]
    if L.intr_key is not None:
        out.append((L.intr_key, lambda J: J["intrinsics"]))
    if L.scale_key is not None:
        out.append((L.scale_key, lambda J: J["scale"]))
    if L.mc_scale_key is not None:
        out.append((L.mc_scale_key, lambda J: J["marker_corner_scale"]))
    return out


#: corners whose reprojection factors are computed together (:class:`SharedEvaluation`): a bound on the memory of
#: one vectorised evaluation (~3 KB of Jacobians and temporaries per corner), not a tuning of the speed
CHUNK_CORNERS = 16384


def _reprojection_factors(L: _Layout, batches: list[tuple[list[int], CornerBatch]], loss: str,
                          loss_k: float) -> list[gtsam.CustomFactor]:
    """One factor per batch (the corners of the images taken at its ``configs``, one slot each), their error
    functions computed a chunk of about :data:`CHUNK_CORNERS` corners at a time (:class:`SharedEvaluation`):
    the same factors, keys and residuals as one factor computed at a time, with one vectorised call per chunk."""
    chunks: list[list[int]] = []
    corners = 0
    for i, (_, batch) in enumerate(batches):
        size = len(batch.uv)
        if chunks and corners + size <= CHUNK_CORNERS:
            chunks[-1].append(i)
            corners += size
        else:
            chunks.append([i])
            corners = size
    merged: dict[tuple[int, ...], tuple[list[int], CornerBatch, np.ndarray]] = {}
    for members in chunks:
        if len(members) > 1:
            parts = [batches[i] for i in members]
            ends = np.cumsum([0] + [len(bt.uv) for _, bt in parts])
            merged[tuple(members)] = ([c for cs, _ in parts for c in cs],
                                      CornerBatch.concatenate([bt for _, bt in parts]), ends)

    def compute(values: gtsam.Values, members: list[int], jacobians: bool):  # noqa: ANN202 - the getter
        if len(members) == 1:
            configs, batch = batches[members[0]]
            ends = np.array([0, len(batch.uv)])
        else:
            configs, batch, ends = merged[tuple(members)]
        Q = _joint_values(values, L, configs)
        chain_map = None if L.model.free_twists else _chain_model(L, values, Q)
        e, R = reprojection_rows(_state(values, L, configs, batch.marker_ids, Q), batch, L.setup, loss, loss_k,
                                 jacobians, chain_map)

        def get(j: int) -> tuple[np.ndarray, dict | None]:
            a, b = int(ends[j]), int(ends[j + 1])
            if R is None:
                return e[2 * a: 2 * b], None
            return e[2 * a: 2 * b], blocks_of_rows({k: v[a:b] for k, v in R.items()}, batches[members[j]][1])

        return get

    shared = SharedEvaluation(chunks, compute)
    return [_reprojection_factor(shared, i, _batch_blocks(L, configs, batch.marker_ids), len(batch.uv))
            for i, (configs, batch) in enumerate(batches)]


def _reprojection_factor(shared: SharedEvaluation, index: int, blocks: list[tuple[int, Callable[[dict], np.ndarray]]],
                         n_corners: int) -> gtsam.CustomFactor:
    """The CustomFactor of batch ``index`` of ``shared`` over the variables ``blocks`` (:func:`_batch_blocks`)."""

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        e, J = shared.evaluate(index, values, H is not None)
        if H is not None:
            for k, (_, block) in enumerate(blocks):
                H[k] = block(J)
        return e

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(2 * n_corners), [k for k, _ in blocks], error)


def _chain_model(L: _Layout, values: gtsam.Values, Q: np.ndarray) -> ChainJacobianMap:
    """The error model's chain rule at the configurations of the joint readings / variables ``Q`` (B, n), for
    :func:`reprojection_rows`: the chain's space-twist Jacobian per configuration -> ``delta`` (B, 6, p: through
    the twists and the effective joint angles) and ``q`` (B, 6, n: through ∂q_eff/∂q)."""
    d = _delta(values, L)

    def chain_map(J_twists: np.ndarray, J_q: np.ndarray) -> dict[str, np.ndarray]:
        return {"delta": J_twists @ _of_delta(L, "twist_jacobian", d)
                + J_q @ L.model.joint_parameter_jacobian(L.robot, d, Q),
                "q": J_q @ L.model.joint_jacobian(L.robot, d, Q)}

    return chain_map


def _batches(L: _Layout, problem: VisionProblem, size: int, corners_local: np.ndarray,
             groups: dict[int, int] | None = None):
    """Group the layout's images into batches of about ``size`` configurations: (configs, CornerBatch).

    ``groups`` (configuration -> group, e.g. a cross-validation fold): no batch mixes two groups."""
    by_config: dict[int, list[int]] = {}
    for pos, i in enumerate(L.images):
        by_config.setdefault(int(problem.config_of_image[i]), []).append(pos)
    group_of = groups or {}
    cfgs = sorted(by_config, key=lambda c: (group_of.get(c, -1), c))
    chunks: list[list[int]] = []
    for c in cfgs:
        if chunks and len(chunks[-1]) < size and group_of.get(chunks[-1][0], -1) == group_of.get(c, -1):
            chunks[-1].append(c)
        else:
            chunks.append([c])
    for chunk in chunks:
        images, slots = [], []
        for slot, c in enumerate(chunk):
            for pos in by_config[c]:
                images.append(L.obs[pos])
                slots.append(slot)
        yield chunk, _with_offsets(L, CornerBatch.from_images(images, corners_local, slots))


def _gauge_factor(L: _Layout, values0: gtsam.Values, sigma: float) -> gtsam.CustomFactor | None:
    """The gauge factor (:func:`fgcal.factors.gauge.gauge_factor`) at ``values0``: the 6 base-gauge directions
    of the twists, or an error model's gauge directions with their hand-eye compensations (None if it has none)."""
    Xb0, Xt0 = values0.atPose3(L.base_key).matrix(), values0.atPose3(L.tool_key).matrix()
    if L.model.free_twists:
        twists0 = np.stack([values0.atVector(k) for k in L.twist_keys])
        N = gauge_directions(twists0, L.T_home, Xb0, Xt0)   # (6n + 12, 6)
    else:
        N = model_gauge_basis(L.model.gauge(L.robot, _delta(values0, L)), Xb0, Xt0)
        if N is None:
            return None
    return gauge_factor(N, L.kin_keys, [L.base_key, L.tool_key], values0, sigma)


def initial_hand_eye(problem: VisionProblem) -> tuple[np.ndarray, np.ndarray]:
    """(base-side, tool-side) initial poses from ``problem.initial`` (raises if they are missing)."""
    b, t = problem.setup.hand_eye_names
    missing = [k for k in (b, t) if k not in problem.initial]
    if missing:
        raise SolveError(f"the graph needs initial values for {missing} (from the staged pipeline or "
                         "dataset.yaml 'initial:')")
    return problem.initial[b], problem.initial[t]


def _estimate_intrinsics(opts: GraphOptions, problem: VisionProblem) -> bool:
    if opts.estimate_intrinsics is None:
        return problem.camera_sigma is not None
    return bool(opts.estimate_intrinsics)


def _drop_single_view_markers(images: list, ref: int, names: list[str], skipped: list) -> tuple[list, set[int]]:
    """Leave out (and list in ``skipped``) the corners of an estimated marker seen in one calibration image only:
    its 6 pose unknowns would rest on that image's 8 residuals alone (undetermined in rotation when the marker
    is small or oblique), and they say almost nothing about the robot. Returns (images, the markers left out);
    the result's marker map does not contain them (validation images do not score them at a guessed pose)."""
    count: dict[int, int] = {}
    for _, o in images:
        for m in set(int(x) for x in o.marker_ids):
            count[m] = count.get(m, 0) + 1
    single = {m for m, c in count.items() if c == 1 and m != ref}
    if not single:
        return images, single
    out = []
    for i, o in images:
        drop = np.isin(o.marker_ids, list(single))
        for m in o.marker_ids[drop]:
            skipped.append((names[i], f"marker {int(m)} left out: seen in only 1 calibration image, its pose "
                                      "would rest on that image alone"))
        if not drop.all():
            out.append((i, o.select(~drop)))
    return out, single


def _calibration_images(problem: VisionProblem, opts: GraphOptions, skipped: list) -> tuple[list, set[int]]:
    """(image index, its corners with the solve's sigma) of every calibration image showing a marker of the
    target, and the estimated markers left out because one image alone sees them (both listed in ``skipped``)."""
    mm = problem.marker_map
    pix = opts.pixel_sigma_px or problem.pixel_sigma_px
    images = []
    target = {int(m) for m in mm.ids}
    for i in problem.images_of(calibration=True):
        obs = problem.observations[i]
        known = np.fromiter((int(m) in target for m in obs.marker_ids), bool, len(obs.marker_ids))
        if not known.all():
            skipped.append((problem.image_names[i], f"{int((~known).sum())} marker(s) not in the target ignored"))
        if not known.any():
            skipped.append((problem.image_names[i], "no known marker"))
            continue
        scale = np.full(len(obs.marker_ids), pix / problem.pixel_sigma_px)
        for kind, s_k in opts.kind_pixel_sigma_px:
            scale[obs.kinds() == kind] = s_k / problem.pixel_sigma_px
        sigma = obs.sigma_px * scale[:, None]
        images.append((i, obs.with_sigma(sigma).select(known)))
    if not images:
        raise SolveError("no calibration image shows a marker of the target")
    if not _estimates_marker_map(opts, problem):
        return images, set()
    return _drop_single_view_markers(images, mm.reference_marker, problem.image_names, skipped)


def _estimates_marker_map(opts: GraphOptions, problem: VisionProblem) -> bool:
    # a rigid board's geometry is known: no feature pose variables, and its own frame is the target frame
    return opts.estimate_marker_map and not problem.marker_map.rigid


def _layout(problem: VisionProblem, opts: GraphOptions, images: list, left_out: set[int],
            markers0: dict[int, np.ndarray], intr0: np.ndarray) -> _Layout:
    """Which quantities are variables (and their keys) for these calibration images, after the checks that
    the target frame and the options are defined."""
    robot, mm, setup = problem.robot, problem.marker_map, problem.setup
    estimate_map = _estimates_marker_map(opts, problem)
    configs = sorted({int(problem.config_of_image[i]) for i, _ in images})
    seen = sorted({int(m) for _, o in images for m in o.marker_ids})
    if mm.reference_marker not in seen and estimate_map:
        raise SolveError(f"the reference marker {mm.reference_marker} is never seen: the target frame is undefined")
    mc_offsets = _marker_corner_offsets(problem, opts, images)
    return _Layout(
        n=robot.n_joints, twist_keys=[K.twist(i) for i in range(robot.n_joints)],
        base_key=K.TRANSFORMS[setup.base_side], tool_key=K.TRANSFORMS[setup.tool_side],
        marker_keys={m: K.marker(m) for m in seen if m != mm.reference_marker} if estimate_map else {},
        marker_const={m: markers0[m] for m in mm.ids},
        intr_key=K.INTRINSICS if _estimate_intrinsics(opts, problem) else None,
        intr_const=intr0, scale_key=K.TARGET_SCALE if opts.estimate_target_scale else None,
        joint_keys={c: K.joints(c) for c in configs} if opts.estimate_joints else {},
        joints_const=problem.joints, T_home=robot.T_home, setup=setup,
        images=[i for i, _ in images], obs=[o for _, o in images], left_out=left_out,
        model=ErrorModel.from_name(model_name(opts, robot), robot),
        robot=robot, scale_whole_target=bool(mm.rigid), camera_model=problem.camera.model,
        mc_offsets=mc_offsets, mc_scale_key=K.MARKER_CORNER_SCALE if mc_offsets else None)


def model_name(opts: GraphOptions, robot: Robot) -> str:
    """The error model the graph uses: ``opts.model``, or for ``"default"`` the camera default
    (:func:`fgcal.solvers.core.model_choice.resolve_model_name`: ``dh`` for an all-revolute robot, ``poe`` with a
    prismatic joint or with ``twist_prior_sigma_v_m`` given, a prior on the free twists)."""
    return resolve_model_name(opts.model, robot, Kind.CAMERA, twist_prior_v=opts.twist_prior_sigma_v_m is not None)


def _add_kinematic_priors(graph: gtsam.NonlinearFactorGraph, data_graph: gtsam.NonlinearFactorGraph,
                          values: gtsam.Values, L: _Layout, opts: GraphOptions, init: dict) -> None:
    """The twists (or the error model's δ) and the target scale: initial values and priors."""
    robot = L.robot
    twists0 = np.asarray(init.get("twists", robot.twists), float)
    sig_v = opts.twist_prior_sigma if opts.twist_prior_sigma_v_m is None else opts.twist_prior_sigma_v_m
    twist_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([opts.twist_prior_sigma] * 3 + [sig_v] * 3))
    if L.model.free_twists:
        for i, key in enumerate(L.twist_keys):
            values.insert(key, twists0[i])
            graph.add(gtsam.PriorFactorVector(key, robot.twists[i], twist_noise))
    elif L.model.n_params:   # δ starts at the nominal robot (a staged init's twists are not in the model's chart)
        values.insert(K.MODEL_PARAMS, np.asarray(init.get("delta", L.model.zero()), float))
        graph.add(gtsam.PriorFactorVector(K.MODEL_PARAMS, L.model.zero(), gtsam.noiseModel.Diagonal.Sigmas(
            L.model.prior_sigmas(robot, opts.model_prior_scale, opts.length_prior_sigma_m))))
    if L.scale_key is not None:
        values.insert(L.scale_key, np.array([float(init.get("target_scale", 1.0))]))
        f = gtsam.PriorFactorVector(L.scale_key, np.array([1.0]),
                                    gtsam.noiseModel.Isotropic.Sigma(1, opts.target_scale_prior_sigma))
        graph.add(f)
        # the scale prior is the explicit metric reference of the target: the identifiability analysis keeps
        # it (without it, a free target scale always leaves the uniform scale of the scene undetermined);
        # how well the data + the robot-dimension prior actually fix the scale is target_scale_sigma
        data_graph.add(f)
    if L.mc_scale_key is not None:   # its prior only in the graph: the saddle corners must determine it
        values.insert(L.mc_scale_key, np.array([float(init.get("marker_corner_scale", 1.0))]))
        graph.add(gtsam.PriorFactorVector(L.mc_scale_key, np.array([1.0]), gtsam.noiseModel.Isotropic.Sigma(
            1, opts.marker_corner_scale_prior_sigma)))


def _add_scene_priors(graph: gtsam.NonlinearFactorGraph, data_graph: gtsam.NonlinearFactorGraph,
                      values: gtsam.Values, L: _Layout, problem: VisionProblem, opts: GraphOptions,
                      hand_eye0: tuple[np.ndarray, np.ndarray], markers0: dict[int, np.ndarray]) -> None:
    """The hand-eye poses, the marker map, the intrinsics and the joint values: initial values and priors
    (the encoder priors are measurements: also in ``data_graph``)."""
    mm = problem.marker_map
    values.insert(L.base_key, gtsam.Pose3(hand_eye0[0]))
    values.insert(L.tool_key, gtsam.Pose3(hand_eye0[1]))
    marker_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([opts.marker_prior_sigma_rad] * 3
                                                             + [opts.marker_prior_sigma_m] * 3))
    for m, key in L.marker_keys.items():
        values.insert(key, gtsam.Pose3(markers0[m]))
        graph.add(gtsam.PriorFactorPose3(key, gtsam.Pose3(mm.T_target_marker[m]), marker_noise))
    if L.intr_key is not None:
        values.insert(L.intr_key, L.intr_const)
        if opts.intrinsics_prior_sigmas is not None:
            sig_k = intrinsics_prior_sigmas_checked(opts.intrinsics_prior_sigmas, problem.camera)
        elif problem.camera_sigma is not None:
            sig_k = np.maximum(3.0 * np.asarray(problem.camera_sigma, float), 1e-6)
        else:
            sig_k = generic_intrinsics_sigmas(problem.camera.model, problem.camera)
        graph.add(gtsam.PriorFactorVector(L.intr_key, intrinsics_vector(problem.camera),
                                          gtsam.noiseModel.Diagonal.Sigmas(sig_k)))
    jsig = opts.joint_sigma_rad or problem.joint_sigma_rad
    for c, key in L.joint_keys.items():
        values.insert(key, problem.joints[c].copy())
        f = gtsam.PriorFactorVector(key, problem.joints[c], gtsam.noiseModel.Isotropic.Sigma(L.n, jsig))
        graph.add(f)
        data_graph.add(f)


def build_graph(problem: VisionProblem, opts: GraphOptions, init: dict | None = None,
                batch_groups: dict[int, int] | None = None):
    """The factor graph, initial values and layout for the calibration images of ``problem``.

    ``init`` may hold ``twists`` (n, 6), ``markers`` (id -> 4x4), ``intrinsics`` (9,), ``marker_corner_scale`` and
    the two hand-eye poses by name; missing entries start from the nominal model / ``problem.initial``.
    ``batch_groups`` (configuration -> group): no reprojection factor mixes configurations of two groups (for
    :func:`leave_out_residuals`). Returns (graph, data graph (measurements + gauge only, for the
    identifiability), values, layout, skipped); ``layout.factor_configs[k]`` are the configurations graph factor
    k belongs to (empty for the shared priors and the gauge).
    """
    init = dict(init or {})
    b_name, t_name = problem.setup.hand_eye_names
    Xb0, Xt0 = init.get(b_name), init.get(t_name)
    if Xb0 is None or Xt0 is None:
        Xb0, Xt0 = initial_hand_eye(problem)
    markers0 = {**problem.marker_map.T_target_marker, **init.get("markers", {})}
    intr0 = np.asarray(init.get("intrinsics", intrinsics_vector(problem.camera)), float)
    skipped: list[tuple[str, str]] = []
    images, left_out = _calibration_images(problem, opts, skipped)
    L = _layout(problem, opts, images, left_out, markers0, intr0)

    values = gtsam.Values()
    graph = gtsam.NonlinearFactorGraph()
    data_graph = gtsam.NonlinearFactorGraph()
    _add_kinematic_priors(graph, data_graph, values, L, opts, init)
    _add_scene_priors(graph, data_graph, values, L, problem, opts, (Xb0, Xt0), markers0)
    corners_local = problem.marker_map.feature_points_local()
    joint_config = {k: c for c, k in L.joint_keys.items()}
    L.factor_configs = [tuple(joint_config[k] for k in graph.at(i).keys() if k in joint_config)
                        for i in range(graph.size())]
    group_of = noise.corner_groups({str(k) for o in L.obs for k in o.kinds()})
    batches = list(_batches(L, problem, opts.configs_per_factor, corners_local, batch_groups))
    for (configs_b, batch), f in zip(batches, _reprojection_factors(L, batches, opts.loss, opts.loss_k), strict=True):
        if len(set(group_of.values())) > 1:
            L.row_groups[graph.size()] = np.repeat([group_of[str(k)] for k in batch.kind], 2).tolist()
        graph.add(f)
        data_graph.add(f)
        L.factor_configs.append(tuple(configs_b))
    g = _gauge_factor(L, values, opts.gauge_sigma)
    if g is not None:
        graph.add(g)
        data_graph.add(g)
        L.factor_configs.append(())
    return graph, data_graph, values, L, skipped


def solve_graph(problem: VisionProblem, options: GraphOptions | None = None, init: dict | None = None,
                progress: Callable[[int, float], None] | None = None,
                start: gtsam.Values | None = None) -> CalibrationResult:
    """Calibrate from the calibration images of ``problem`` with the joint factor graph (see module doc).

    The graph (priors, gauge factor) is built at ``init``; ``start`` (e.g. :func:`solution` of an earlier solve
    of the same variables) is only where LM starts. Inside :func:`fgcal.solvers.core.rounds.rounds` the previous
    round's solution takes its place; inside :func:`~fgcal.solvers.core.rounds.deferred_covariance` the covariance
    waits for :func:`~fgcal.solvers.core.rounds.finish_covariance`.
    """
    opts = options or GraphOptions()
    t0 = time.perf_counter()
    graph, data_graph, values0, L, skipped = build_graph(problem, opts, init)
    n_dof = sum(f.dim() for f in (data_graph.at(k) for k in range(data_graph.size())))
    n_var = values0.dim()
    t_build = time.perf_counter() - t0
    result, history, status, message = _minimise(graph, values0, rounds.warm_start(values0, start), opts, progress)
    rounds.record(result if status == "converged" else None)
    t_solve = time.perf_counter() - t0 - t_build
    out = _assemble(problem, opts, L, result, history, status, message, skipped,
                    {"n_residuals": int(n_dof), "n_variables": int(n_var)})
    # kept for the variance-component estimate (core/noise.py), the one-step folds and a deferred covariance
    out.solve_state = GraphState(graph, result, row_groups=L.row_groups, inputs=(problem, opts, init),
                                 data_graph=data_graph, layout=L)
    out.timings = {"build": t_build, "solve": t_solve, "covariance": 0.0, "total": time.perf_counter() - t0}
    if opts.compute_covariance:
        rounds.covariance(out)
    return out


@dataclass(eq=False)
class GraphState(SolveState):
    """The camera graph's :class:`~fgcal.records.solve_state.SolveState`, with what its covariance needs: the graph
    of the data factors alone (``data_graph``) and the variables' layout."""

    data_graph: gtsam.NonlinearFactorGraph | None = field(default=None, repr=False)
    layout: _Layout | None = field(default=None, repr=False)

    def compute_covariance(self, result: CalibrationResult) -> None:
        _covariance(result, self.graph, self.data_graph, self.values, self.layout)


def _minimise(graph: gtsam.NonlinearFactorGraph, values0: gtsam.Values, warm: gtsam.Values | None,
              opts: GraphOptions, progress: Callable[[int, float], None] | None) -> tuple:
    """LM from ``warm`` (if given) or ``values0``: (values, history, status, message).

    A warm start is a converged solution of the same variables (see :mod:`fgcal.solvers.core.rounds`). A warm-started
    LM that does not converge — including ``no_decrease``: with the reweighted robust Jacobian LM can stall at
    its start, which would leave the previous round's solution unchanged — is repeated from ``values0``, so that
    the result is what the cold solve computes whenever the warm one is in doubt."""
    if warm is not None:
        values, history, status, message = levenberg_marquardt(graph, warm, opts.max_iterations,
                                                               opts.relative_tolerance, LAMBDA_INITIAL, progress)
        if status == "converged":
            return values, history, status, f"{message} (warm start)"
        log.info("graph: the warm-started solve ended %s; solving again from the initial values", status)
    return levenberg_marquardt(graph, values0, opts.max_iterations, opts.relative_tolerance, LAMBDA_INITIAL,
                               progress)


def _covariance(out: CalibrationResult, graph: gtsam.NonlinearFactorGraph, data_graph: gtsam.NonlinearFactorGraph,
                values: gtsam.Values, L: _Layout) -> None:
    """Marginal covariances and the identifiability report of a solved graph, into ``out``."""
    from fgcal.solvers.camera.graph_covariance import covariance_and_identifiability

    covariance_and_identifiability(out, graph, data_graph, values, L)
    if L.model.compliance:   # compliance sigmas in the model's units
        out.set_model_values(out.model_values.with_compliance_sigmas(out.parameter_names, out.parameter_sigmas))


def graph_inputs(result: CalibrationResult) -> tuple:
    """``(problem, options, init)`` a camera graph result was solved from (:func:`solve_graph` keeps them on its
    solve state), ``(None, None, None)`` for another result."""
    state = result.solve_state
    return (None, None, None) if state is None or state.inputs is None else state.inputs


def leave_out_residuals(result: CalibrationResult, folds: Sequence[Sequence[int]],
                        score: VisionProblem | None = None) -> dict[int, np.ndarray]:
    """Cross-validation of a solved graph by one Gauss–Newton step per fold (no re-solve).

    For each fold (calibration configurations), the graph of ``result`` without the factors of those
    configurations (their images' corners and encoder priors) is linearised at ``result``'s solution and solved
    once: at the full solution the gradient of the remaining factors is minus that of the left-out ones, so this
    one step moves the parameters to (to first order) the solution without the fold. The fold's images are then
    predicted from their joint readings (no joint correction) with those parameters.

    ``score``: predict the fold's calibration images of this problem instead of the result's own observations (the
    same configurations and target map, other features: e.g. only the saddle corners of a ChArUco board, so that
    candidates observing other feature kinds are scored on the same corners; :func:`fgcal.solvers.core.choices.
    choose_features`); its image indices then key the result.

    Returns image index -> (k, 2) predicted minus measured corners [px] (corners an outlier stage left out are
    not scored). Measured against full re-solves of each fold in tests/test_graph_cv.py.
    """
    problem, opts, init = graph_inputs(result)
    if problem is None:
        raise InputError("leave_out_residuals: the result does not keep its graph (a result from solve_graph)")
    if score is not None:
        unknown = {int(m) for o in score.observations for m in o.marker_ids} - set(problem.marker_map.ids)
        if unknown or len(score.joints) != len(problem.joints):
            raise InputError("leave_out_residuals: the scored problem has other configurations or features "
                             f"({len(score.joints)} vs {len(problem.joints)} configurations, "
                             f"{len(unknown)} feature id(s) not in the result's target)")
    values = noise.kept_values(result)
    group = {int(c): k for k, fold in enumerate(folds) for c in fold}
    graph, _, _, L, _ = build_graph(problem, opts, init, batch_groups=group)
    lin = graph.linearize(values)
    fold_of_factor = [group.get(cs[0], -1) if cs else -1 for cs in L.factor_configs]
    out: dict[int, np.ndarray] = {}
    for k, fold in enumerate(folds):
        g = gtsam.GaussianFactorGraph()
        for i in range(lin.size()):
            if fold_of_factor[i] != k:
                g.push_back(lin.at(i))
        moved = values.retract(_fold_step(g))    # the left-out joint variables keep their values (unused)
        if score is None:
            items = [(L.images[p], L.obs[p]) for p in range(len(L.images))]
            cfg_of = problem.config_of_image
        else:
            items = [(int(i), score.observations[i]) for i in score.images_of(calibration=True)]
            cfg_of = score.config_of_image
        configs = {int(c) for c in fold}
        items = [(i, o) for i, o in items if int(cfg_of[i]) in configs and len(o.marker_ids)]
        out.update(_predict_from_readings(moved, L, problem, items, cfg_of))
    return out


def _fold_step(g: gtsam.GaussianFactorGraph) -> gtsam.VectorValues:
    """The Gauss–Newton step of a fold's linearised graph: multifrontal Cholesky, or where GTSAM's Cholesky refuses
    the system as indeterminate multifrontal QR (as the LM does: Cholesky also refuses some positive definite
    systems that the stiff gauge factor makes poorly conditioned, depending on the elimination order); a step that
    is not finite raises as an indeterminate system."""
    try:
        return g.optimize()
    except RuntimeError as exc:
        if not is_indeterminate(exc):
            raise
    step = g.optimize(gtsam.Ordering.ColamdGaussianFactorGraph(g), gtsam.EliminateQR)
    if not np.all(np.isfinite(step.vector())):
        raise RuntimeError("Indeterminate linear system: the fold's QR step is not finite")
    return step


def _predict_from_readings(values: gtsam.Values, L: _Layout, problem: VisionProblem,
                           items: list[tuple[int, ImageCorners]], cfg_of: np.ndarray) -> dict[int, np.ndarray]:
    """image index -> residuals [px] of the images ``items`` (index, corners; configuration ``cfg_of[index]``)
    predicted from the joint readings with the layout ``L``'s parameters ``values``."""
    from fgcal.vision.observations import DROPPED_SIGMA_PX

    if not items:
        return {}
    readings = replace(L, joint_keys={})          # joints at their readings: no joint variable is used
    cfgs = sorted({int(cfg_of[i]) for i, _ in items})
    slot = {c: s for s, c in enumerate(cfgs)}
    units = [ImageCorners(o.marker_ids, o.corners_px, np.ones_like(o.sigma_px)) for _, o in items]
    batch = _with_offsets(L, CornerBatch.from_images(units, problem.marker_map.feature_points_local(),
                                                     [slot[int(cfg_of[i])] for i, _ in items]))
    r, _ = reprojection_residual(_state(values, readings, cfgs, batch.marker_ids), batch, L.setup, "none")
    r = r.reshape(-1, 2)
    ends = np.cumsum([o.sigma_px.size for _, o in items])
    usable = np.concatenate([o.sigma_px.reshape(-1) < DROPPED_SIGMA_PX for _, o in items])
    out = {}
    for (i, _), rp, up in zip(items, np.split(r, ends[:-1]), np.split(usable, ends[:-1]), strict=True):
        if up.any():
            out[i] = rp[up]
    return out


def solution(result: CalibrationResult) -> gtsam.Values:
    """The solved values a :func:`solve_graph` result keeps (a warm start for a solve of the same variables)."""
    return noise.kept_values(result)


def _residuals_per_image(problem: VisionProblem, L: _Layout, values: gtsam.Values
                         ) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(image name, marker ids, (k, 2) residuals [px]) of every calibration image at the solution: raw pixels,
    before whitening / robust loss; all images in one vectorised batch (one slot per configuration)."""
    configs = sorted({int(problem.config_of_image[i]) for i in L.images})
    slot = {c: s for s, c in enumerate(configs)}
    units = [ImageCorners(o.marker_ids, o.corners_px, np.ones_like(o.sigma_px)) for o in L.obs]
    batch = _with_offsets(L, CornerBatch.from_images(units, problem.marker_map.feature_points_local(),
                                                     [slot[int(problem.config_of_image[i])] for i in L.images]))
    r, _ = reprojection_residual(_state(values, L, configs, batch.marker_ids), batch, L.setup, "none")
    ends = np.cumsum([o.corners_px.shape[0] * o.corners_px.shape[1] for o in L.obs])
    return [(problem.image_names[i], o.marker_ids, ri) for i, o, ri in
            zip(L.images, L.obs, np.split(r.reshape(-1, 2), ends[:-1]), strict=True)]


def _rms_per_image(per_image: list[tuple[str, np.ndarray, np.ndarray]]) -> dict[str, float]:
    """image name -> RMS [px] of its corners' residual norms (the rows of :func:`_residuals_per_image`), in one
    vectorised pass over all images (an image without corners: nan, as ``np.mean`` of nothing)."""
    counts = np.array([len(r) for _, _, r in per_image], int)
    if not len(counts):
        return {}
    r = np.concatenate([np.asarray(r, float).reshape(-1, 2) for _, _, r in per_image])
    sums = np.bincount(np.repeat(np.arange(len(counts)), counts), weights=np.sum(r * r, axis=1),
                       minlength=len(counts))
    with np.errstate(invalid="ignore"):
        rms = np.sqrt(sums / counts)
    return {name: float(x) for (name, _, _), x in zip(per_image, rms, strict=True)}


def _pose_params(T: np.ndarray) -> list[float]:
    return pose_parameters(T)   # the one definition: fgcal.kinematics.lie.pose_parameters


def _assemble(problem: VisionProblem, opts: GraphOptions, L: _Layout, values: gtsam.Values, history: list,
              status: str, message: str, skipped: list, sizes: dict[str, int]) -> CalibrationResult:
    """The result of a solved graph; ``sizes``: the graph's ``n_residuals`` and ``n_variables`` (its metrics)."""
    if L.model.free_twists:
        twists = np.stack([values.atVector(k) for k in L.twist_keys])
        robot = problem.robot.with_twists(twists)
    else:
        robot = L.model.apply(problem.robot, _delta(values, L))
        twists = robot.twists
    robot = replace(robot, source=f"calibrated by fgcal (graph, model {model_name(opts, problem.robot)}) from "
                                  f"{problem.robot.name}")
    b_name, t_name = problem.setup.hand_eye_names
    Xb, Xt = values.atPose3(L.base_key).matrix(), values.atPose3(L.tool_key).matrix()
    markers = {m: T for m, T in L.marker_const.items() if m not in L.left_out}
    for m, key in L.marker_keys.items():
        markers[m] = values.atPose3(key).matrix()
    scale = float(values.atVector(L.scale_key)[0]) if L.scale_key is not None else 1.0
    if L.scale_whole_target and scale != 1.0:       # a rigid board printed at another scale: every feature moves
        markers = {m: np.vstack([np.c_[T[:3, :3], scale * T[:3, 3]], [0, 0, 0, 1]]) for m, T in markers.items()}
    # an estimated target scale is reported as the printed marker length
    faces = tuple(f if f.marker_id not in L.left_out else replace(f, marker_id=None)
                  for f in problem.marker_map.faces)        # a left-out marker's face stays, unmarked
    marker_map = replace(problem.marker_map, T_target_marker=markers,
                         marker_length=problem.marker_map.marker_length * scale, faces=faces)
    intr = values.atVector(L.intr_key) if L.intr_key is not None else L.intr_const
    camera = camera_from_intrinsics(intr, problem.camera.width, problem.camera.height, problem.camera.model)
    names: list[str] = []
    vals: list[float] = []
    comps = ("wx", "wy", "wz", "vx", "vy", "vz")
    if L.model.free_twists:
        for j, tw in zip(problem.robot.joints, twists, strict=True):
            names += [f"{j.name}.{c}" for c in comps]
            vals += tw.tolist()
    else:
        names += L.model.parameter_names(problem.robot)
        vals += _delta(values, L).tolist()
    pose_comps = ("rx_rad", "ry_rad", "rz_rad", "x_m", "y_m", "z_m")
    for name, T in ((b_name, Xb), (t_name, Xt)):
        names += [f"{name}.{c}" for c in pose_comps]
        vals += _pose_params(T)
    for m in L.marker_keys:
        names += [f"marker{m}.{c}" for c in pose_comps]
        vals += _pose_params(markers[m])
    if L.intr_key is not None:
        names += list(intrinsics_names(problem.camera.model))
        vals += intr.tolist()
    if L.scale_key is not None:
        names.append("target_scale")
        vals.append(float(values.atVector(L.scale_key)[0]))
    if L.mc_scale_key is not None:
        names.append(K.MARKER_CORNER_SCALE_NAME)
        vals.append(float(values.atVector(L.mc_scale_key)[0]))
    per_image = _residuals_per_image(problem, L, values)
    per_image_rms = _rms_per_image(per_image)
    residuals = Residuals.from_markers(per_image)
    converged = status == "converged"
    model = (ModelValues.of(L.model) if L.model.free_twists    # the twists are in the parameter table
             else ModelValues.of(L.model, problem.robot, _delta(values, L)))
    left_out = {"markers_left_out_single_view": sorted(int(m) for m in L.left_out)} if L.left_out else {}
    joint_correction = {"joint_correction_rms_rad": float(np.sqrt(np.mean(
        [(values.atVector(k) - problem.joints[c]) ** 2 for c, k in L.joint_keys.items()])))} if L.joint_keys else {}
    return CalibrationResult(
        method="graph", setup=problem.setup, kind=Kind.CAMERA, robot=robot, robot_nominal=problem.robot,
        converged=converged, status=status, message=message, transforms={b_name: Xb, t_name: Xt}, marker_map=marker_map,
        camera=camera, parameter_names=names, parameter_values=np.array(vals),
        parameter_sigmas=np.full(len(vals), np.nan), history=history, residuals=residuals,
        metrics={"reprojection_rms_px": residuals.rms(), "n_images": len(L.images),
                 "n_configurations": len({int(problem.config_of_image[i]) for i in L.images}),
                 "final_cost": history[-1].cost if history else float("nan"),
                 "iterations": len(history) - 1, "per_image_rms_px": per_image_rms, **left_out,
                 "model": model.to_dict(), **joint_correction, **sizes},
        skipped=list(problem.skipped) + skipped, options=asdict(opts), error_model=L.model)


__all__ = ["GENERIC_INTRINSICS_SIGMAS", "GraphOptions", "build_graph", "solution", "solve_graph"]
