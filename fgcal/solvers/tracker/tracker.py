"""Calibration from an external tracker (laser tracker / CMM): a GTSAM graph and a staged baseline.

Model: ``T_tracker_probe(q) = X_b · FK(q; δ) · X_t`` (:mod:`fgcal.factors.tracker`), with ``X_b =
T_tracker_base`` and ``X_t = T_tool_probe`` unknown and the kinematics an error model of
:mod:`fgcal.kinematics.error_model` (``TrackerOptions.model``: ``frames`` / ``offsets`` / ``dh`` / ``poe``,
``+compliance``, ``+gains``). Graph variables: the model's parameter vector δ (one Vector), ``X_b``, ``X_t``
(Pose3) and optionally the true joint values of every configuration. Factors: batched tracker factors
(per-measurement Huber loss inside), a Gaussian prior on δ (``prior_scale`` x the documented sigmas), encoder
priors, and the gauge factor.

Gauge: the home pose T_st(0) is held at nominal (``X_t`` absorbs any home error: ``F X_t`` only appears as a
product). The model's gauge directions (:meth:`ErrorModel.gauge`: the base redefinition for ``dh`` / ``poe``,
the first / last joint offsets for ``offsets``) with their compensating frame moves are pinned by one linear
factor (:func:`model_gauge_factor`). LM with diagonal damping is iterated one step at a time (history, status as
in :mod:`fgcal.solvers.camera.graph`).

Staged baseline: fit ``X_b``, ``X_t`` with the nominal model (small robust Gauss-Newton), convert the tracker
poses to base-frame tool poses ``X_b⁻¹ M X_t⁻¹`` and run the paper's :func:`fgcal.identify`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace

import gtsam
import numpy as np

from fgcal.errors import InputError, SolveError
from fgcal.factors import keys as K
from fgcal.factors.gauge import gauge_factor, model_gauge_basis
from fgcal.factors.robust import Loss, parse_loss, robust_phases
from fgcal.factors.tracker import (
    check_measurements,
    frame_residual,
    model_tracker_factor,
    predict,
    residual_dim,
    whitening,
)
from fgcal.io.dataset import Kind
from fgcal.kinematics.chain import prefix_products
from fgcal.kinematics.error_model import ErrorModel, parse_model
from fgcal.kinematics.gravity import MassModel, gravity_torque
from fgcal.kinematics.lie import exp_se3, inv_se3, pose_parameters
from fgcal.kinematics.robot import Robot
from fgcal.kinematics.setup import MeasurementType, get_measurement_type
from fgcal.metrics import (
    orientation_errors_deg,
    per_axis_orientation_errors_deg,
    per_axis_position_errors_mm,
    position_errors_mm,
)
from fgcal.records.identifiability import DEFAULT_RCOND, CovarianceSummary, analyse
from fgcal.records.model_values import ModelValues
from fgcal.records.result import CalibrationResult, Iteration, Residuals
from fgcal.records.validation import Validation
from fgcal.solvers.camera.graph_covariance import (
    identifiability_from_information,
    inverse_on_identifiable_subspace,
    schur_information,
)
from fgcal.solvers.core import noise
from fgcal.solvers.core.lm import levenberg_marquardt
from fgcal.solvers.core.model_choice import DEFAULT_MODEL, resolve_model_name
from fgcal.solvers.tracker.tracker_dense import dense_lm

POSE = MeasurementType.POSE
log = logging.getLogger(__name__)

FRAME_NAMES = ("T_tracker_base", "T_tool_probe")
#: LM's initial damping of the tracker graph
LAMBDA_INITIAL = 1e-5
#: a warm start within this relative cost of its minimum is accepted as converged when LM cannot decrease the cost
#: (the dense fits of the cross-validation stop here: 1e-6 of a cost of thousands of whitened squares is a small
#: fraction of a sigma on any parameter)
WARM_START_TOLERANCE = 1e-6


@dataclass(frozen=True)
class TrackerOptions:
    """Settings of :func:`solve_tracker` (units in the names; sigmas > 0).

    Attributes:
        model: kinematic error model (:mod:`fgcal.kinematics.error_model`): ``frames``, ``offsets``, ``dh``
            (4 numbers per joint: unit axis, zero pitch — DH-equivalent), ``poe`` (He et al.'s 6 per joint),
            optionally ``+compliance`` (gravity compliance; the robot needs a mass model) and ``+gains``.
            Default (None): ``dh+compliance`` when the robot has a mass model, else ``dh`` — the smallest models
            within one standard error of the best blocked cross-validation score on the UR10 data and the
            ones that extrapolate on compliant simulated truth (docs/error-models.md); the name used is
            recorded in ``metrics["model"]``. ``fgcal select-model`` / ``--model auto`` choose per dataset.
        prior_scale: Gaussian prior on the model's deviations with std ``prior_scale`` x the documented
            :data:`fgcal.kinematics.error_model.PRIOR_SIGMAS`; None: no prior (only the gauge is fixed).
        loss, loss_k: per-measurement robust loss and threshold [whitened sigmas].
        estimate_joints, joint_sigma_rad: true joint values as variables with encoder priors (slow for
            thousands of configurations: GTSAM copies Values into every factor call).
        max_iterations, relative_tolerance: LM stopping rules (relative cost decrease).
        gauge_sigma: std of the gauge factor; measurements_per_factor: batch size of one tracker factor.
        compute_covariance: marginal sigmas + identifiability at the solution.
    """

    model: str | None = None
    prior_scale: float | None = 1.0
    loss: Loss = Loss.HUBER
    loss_k: float = 3.0
    estimate_joints: bool = False
    joint_sigma_rad: float = 1e-5
    max_iterations: int = 50
    relative_tolerance: float = 1e-9
    gauge_sigma: float = 1e-6
    measurements_per_factor: int = 32
    compute_covariance: bool = True

    def __post_init__(self) -> None:
        for name in ("loss_k", "joint_sigma_rad", "relative_tolerance", "gauge_sigma", "prior_scale"):
            v = getattr(self, name)
            if v is None and name == "prior_scale":
                continue
            if not (np.isfinite(float(v)) and float(v) > 0):
                raise InputError(f"TrackerOptions.{name} must be > 0, got {v!r}")
        object.__setattr__(self, "loss", parse_loss(self.loss, "TrackerOptions.loss"))
        if int(self.max_iterations) < 1 or int(self.measurements_per_factor) < 1:
            raise InputError("TrackerOptions.max_iterations and measurements_per_factor must be >= 1")
        if self.model is not None:
            parse_model(self.model)


def at_minimum(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
               relative_tolerance: float = WARM_START_TOLERANCE) -> bool:
    """Whether a Gauss–Newton step from ``values`` would decrease the cost of ``graph`` by less than
    ``relative_tolerance`` of it: LM that cannot decrease the cost from there started at the minimum."""
    return _graph_minimum(graph, values, relative_tolerance) is not None


def _graph_minimum(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, relative_tolerance: float
                   ) -> tuple[float, gtsam.GaussianFactorGraph] | None:
    """(cost, linearisation) of ``graph`` at ``values`` when a Gauss–Newton step from there would decrease the cost
    by at most ``relative_tolerance`` of it (:func:`at_minimum`), else None."""
    cost = float(graph.error(values))
    lin = graph.linearize(values)
    try:
        step = lin.optimize()
    except RuntimeError:      # an indeterminate linear system: not a minimum to accept
        return None
    return (cost, lin) if cost - float(lin.error(step)) <= relative_tolerance * max(cost, 1e-300) else None


def default_model(robot: Robot) -> str:
    """The tracker's default error model for ``robot``: ``dh+compliance`` with a mass model, else ``dh``
    (:func:`fgcal.solvers.core.model_choice.resolve_model_name`)."""
    return resolve_model_name(DEFAULT_MODEL, robot, Kind.TRACKER)


# ---------------------------------------------------------------------------------------------------------
# initial values and the frames-only fit

def kabsch(p_a: np.ndarray, p_b: np.ndarray) -> np.ndarray:
    """(4, 4) rigid ``T_a_b`` minimising Σ‖p_a − T_a_b p_b‖² for (m, 3) point pairs [m] (m >= 3, not collinear)."""
    from fgcal.kinematics.lie import kabsch as kabsch_lie

    s = np.linalg.svd((p_a - p_a.mean(axis=0)).T @ (p_b - p_b.mean(axis=0)), compute_uv=False)
    if len(p_a) < 3 or s[1] < 1e-9 * max(s[0], 1e-300):
        raise SolveError("Kabsch: need at least 3 non-collinear probe positions to place the tracker")
    return kabsch_lie(p_a, p_b)


def initial_tracker_base(robot: Robot, Q: np.ndarray, measured: np.ndarray, T_tool_probe: np.ndarray,
                         count: int | None = 50) -> np.ndarray:
    """Closed-form ``T_tracker_base`` from the first ``count`` measurements: Kabsch on nominal probe positions."""
    sl = slice(None) if count is None else slice(0, max(int(count), 3))
    p_meas = (measured[:, :3, 3] if measured.ndim == 3 else measured)[sl]
    p_base = (robot.fk(Q[sl]) @ T_tool_probe)[:, :3, 3]
    return kabsch(p_meas, p_base)


@dataclass(frozen=True)
class FrameFit:
    """Result of :func:`fit_frames`: the two frames [m], GN iterations and the final whitened cost."""

    T_tracker_base: np.ndarray
    T_tool_probe: np.ndarray
    iterations: int
    cost: float
    converged: bool


def fit_frames(robot: Robot, Q: np.ndarray, measured: np.ndarray, kind: MeasurementType | str, sigma_xyz: float,
               sigma_rot: float, T_tracker_base: np.ndarray | None = None, T_tool_probe: np.ndarray | None = None,
               estimate_base: bool = True, estimate_probe: bool = True, loss: str = "huber", loss_k: float = 3.0,
               max_iterations: int = 50, relative_tolerance: float = 1e-12) -> FrameFit:
    """Fit ``T_tracker_base`` and/or ``T_tool_probe`` with the kinematics of ``robot`` held fixed.

    Robust Gauss-Newton with step halving on the whitened tracker residuals (12 or 6 unknowns; two phases of
    the robust Jacobian as :func:`fgcal.solvers.core.lm.levenberg_marquardt`); a missing
    ``T_tracker_base`` starts from :func:`initial_tracker_base`, a missing ``T_tool_probe`` from identity; stops
    when a step decreases the cost by less than ``relative_tolerance``; ``kind``: a :class:`MeasurementType` or
    its spelling (``"pose"`` / ``"point"``).
    """
    kind = get_measurement_type(kind)
    Q, measured = check_measurements(Q, measured, kind, robot.n_joints)
    w = whitening(kind, sigma_xyz, sigma_rot)
    Xt = np.eye(4) if T_tool_probe is None else np.asarray(T_tool_probe, float)
    Xb = initial_tracker_base(robot, Q, measured, Xt) if T_tracker_base is None else np.asarray(T_tracker_base, float)
    blocks = [b for b, on in (("base", estimate_base), ("probe", estimate_probe)) if on]
    if not blocks:
        raise InputError("fit_frames: nothing to estimate (estimate_base and estimate_probe are both False)")
    if len(Q) * len(w) < 6 * len(blocks):
        raise SolveError(f"fit_frames: {len(Q)} measurements are too few for {6 * len(blocks)} unknowns")
    # the kinematics are held: T_base_tool of every measurement once (with the gravity compliance of a calibrated
    # robot, constants here), not in every residual
    F = prefix_products(robot.twists, robot.effective_joints(Q))[:, -1] @ robot.T_home

    def cost_of(Xb_, Xt_):
        e, _ = frame_residual(F, Xb_, Xt_, measured, kind, w, loss, loss_k)
        return float(e @ e)

    def gauss_newton(Xb, Xt, cost, n, relative_tolerance=relative_tolerance):  # noqa: ANN001, ANN202 - one phase
        converged, it = False, 0
        for _ in range(n):
            it += 1
            e, J = frame_residual(F, Xb, Xt, measured, kind, w, loss, loss_k, jacobians=True)
            A = np.concatenate([J[b] for b in blocks], axis=1)
            dx = np.linalg.lstsq(A, -e, rcond=1e-12)[0]
            step = 1.0
            while step > 1e-6:
                d = step * dx
                Xb_n = Xb @ exp_se3(d[:6]) if estimate_base else Xb
                Xt_n = Xt @ exp_se3(d[-6:]) if estimate_probe else Xt
                c = cost_of(Xb_n, Xt_n)
                if c <= cost:
                    break
                step *= 0.5
            else:
                converged = True   # no decrease possible: at the minimum
                break
            rel = (cost - c) / max(cost, 1e-300)
            Xb, Xt, cost = Xb_n, Xt_n, c
            if rel < relative_tolerance or np.linalg.norm(d) < 1e-12:
                converged = True
                break
        return Xb, Xt, cost, converged, it

    # from a far start two phases (fgcal.factors.robust): the reweighted Jacobian, then the gradient-exact one
    phases = robust_phases(lambda: (Xb, Xt, cost_of(Xb, Xt)), lambda st, n, tol: gauss_newton(*st, n, tol),
                           lambda out: out[:3], lambda out: (out[4], out[3]), max_iterations, relative_tolerance)
    ran = phases.outcomes()
    Xb, Xt, cost, converged, _ = ran[-1]
    return FrameFit(Xb, Xt, sum(out[4] for out in ran), cost, converged)


# ---------------------------------------------------------------------------------------------------------
# graph pieces

def _pose_params(T: np.ndarray) -> list[float]:
    return pose_parameters(T)   # the one definition: fgcal.kinematics.lie.pose_parameters


def _parameter_names(robot: Robot) -> list[str]:
    comps = ("wx", "wy", "wz", "vx", "vy", "vz")
    pose = ("rx_rad", "ry_rad", "rz_rad", "x_m", "y_m", "z_m")
    return [f"{j}.{c}" for j in robot.joint_names for c in comps] + [f"{f}.{c}" for f in FRAME_NAMES for c in pose]


# ---------------------------------------------------------------------------------------------------------
# solvers

def _check_common(robot: Robot, Q, measured, kind, sigma_xyz, sigma_rot):
    Q, M = check_measurements(Q, measured, kind, robot.n_joints)
    whitening(kind, sigma_xyz, sigma_rot)
    d = residual_dim(kind)
    if any(j.type != "revolute" for j in robot.joints):
        raise InputError("the tracker solvers support revolute joints only")
    return Q, M, d


def model_gauge_factor(model: ErrorModel, robot: Robot, values0: gtsam.Values, sigma: float
                       ) -> gtsam.CustomFactor | None:
    """The gauge factor (:func:`fgcal.factors.gauge.gauge_factor`) holding the model's gauge directions with the
    tracker's two frames at ``values0``.

    A direction ``(dδ, a, b)`` of :meth:`ErrorModel.gauge` is compensated by ``δX_b = −a`` and
    ``δX_t = −Ad(X_t⁻¹) b`` (right perturbations of ``T_tracker_base`` and ``T_tool_probe``).
    """
    p = model.n_params
    delta0 = values0.atVector(K.MODEL_PARAMS) if p else np.zeros(0)
    Xb0, Xt0 = values0.atPose3(K.T_TRACKER_BASE).matrix(), values0.atPose3(K.T_TOOL_PROBE).matrix()
    N = model_gauge_basis(model.gauge(robot, delta0, base_free=True, tool_free=True), Xb0, Xt0, tracker=True)
    if N is None:
        return None
    return gauge_factor(N, [K.MODEL_PARAMS] if p else [], [K.T_TRACKER_BASE, K.T_TOOL_PROBE], values0, sigma)


def _check_enough(model: ErrorModel, robot: Robot, delta0: np.ndarray, m: int, d: int, kind: MeasurementType
                  ) -> None:
    """A SolveError when m measurements (d equations each) cannot determine the model and the two frames."""
    n_free = model.n_params + 12 - model.gauge(robot, delta0).count
    if d * m < n_free + 6:
        raise SolveError(f"solve_tracker: {m} {kind.value} measurements give {d * m} equations for "
                         f"about {n_free} unknowns; need at least {int(np.ceil((n_free + 6) / d))} measurements")


def _initial_frames(start: Robot, Q: np.ndarray, M: np.ndarray, kind: MeasurementType, sigma_xyz: float,
                    sigma_rot: float, init: dict, opts: TrackerOptions) -> tuple[np.ndarray, np.ndarray]:
    """(T_tracker_base, T_tool_probe) to start from: both given in ``init``, or a :func:`fit_frames` with the
    starting model ``start``."""
    if "T_tracker_base" in init and "T_tool_probe" in init:
        return np.asarray(init["T_tracker_base"], float), np.asarray(init["T_tool_probe"], float)
    ff = fit_frames(start, Q, M, kind, sigma_xyz, sigma_rot, init.get("T_tracker_base"), init.get("T_tool_probe"),
                    loss=opts.loss, loss_k=opts.loss_k)
    return ff.T_tracker_base, ff.T_tool_probe


def _dense_start(model: ErrorModel, robot: Robot, Q: np.ndarray, M: np.ndarray, kind: MeasurementType,
                 sigma_xyz: float, sigma_rot: float, opts: TrackerOptions, delta0: np.ndarray, Xb0: np.ndarray,
                 Xt0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A warm start (δ, both frames) taken to the minimum of the same cost by the dense LM
    (:func:`fgcal.solvers.tracker.tracker_dense.dense_lm`, as the CV's ``fit_tracker``; the graph's tolerance; it
    only accepts steps that decrease the cost): the graph then confirms it (:func:`_graph_minimum`) instead of
    taking its steps itself (a graph iteration costs several dense ones)."""
    prior_w = 1.0 / model.prior_sigmas(robot, opts.prior_scale) if opts.prior_scale is not None else model.zero()
    delta, Xb, Xt, *_ = dense_lm(model, robot, Q, M, kind, whitening(kind, sigma_xyz, sigma_rot), opts.loss,
                                 opts.loss_k, prior_w, np.asarray(delta0, float).copy(), Xb0, Xt0,
                                 min(int(opts.max_iterations), 30), opts.relative_tolerance, near=True)
    return delta, Xb, Xt


def _tracker_graph(model: ErrorModel, robot: Robot, Q: np.ndarray, M: np.ndarray, kind: MeasurementType,
                   sigma_xyz: float, sigma_rot: float, opts: TrackerOptions, delta0: np.ndarray,
                   frames0: tuple[np.ndarray, np.ndarray], pose_id: np.ndarray):
    """(graph, data graph (measurements + gauge), initial values, joint keys by pose id) of a tracker solve."""
    n, p = robot.n_joints, model.n_params
    Xb0, Xt0 = frames0
    values = gtsam.Values()
    graph = gtsam.NonlinearFactorGraph()
    data_graph = gtsam.NonlinearFactorGraph()
    if p:
        values.insert(K.MODEL_PARAMS, delta0.copy())
        if opts.prior_scale is not None:
            graph.add(gtsam.PriorFactorVector(K.MODEL_PARAMS, model.zero(), gtsam.noiseModel.Diagonal.Sigmas(
                model.prior_sigmas(robot, opts.prior_scale))))
    values.insert(K.T_TRACKER_BASE, gtsam.Pose3(Xb0))
    values.insert(K.T_TOOL_PROBE, gtsam.Pose3(Xt0))
    if kind is MeasurementType.POINT:   # the probe's orientation is not observed by points: pin it
        graph.add(gtsam.PriorFactorPose3(K.T_TOOL_PROBE, gtsam.Pose3(Xt0),
                                         gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-6] * 3 + [10.0] * 3))))
    joint_keys: dict[int, int] = {}
    if opts.estimate_joints:
        for pid in np.unique(pose_id):
            first = int(np.nonzero(pose_id == pid)[0][0])
            joint_keys[int(pid)] = K.joints(int(pid))
            values.insert(joint_keys[int(pid)], Q[first].copy())
            f = gtsam.PriorFactorVector(joint_keys[int(pid)], Q[first],
                                        gtsam.noiseModel.Isotropic.Sigma(n, opts.joint_sigma_rad))
            graph.add(f)
            data_graph.add(f)
    B = int(opts.measurements_per_factor)
    for start in range(0, len(Q), B):
        sl = slice(start, start + B)
        jk = [joint_keys[int(q)] for q in pose_id[sl]] if joint_keys else None
        f = model_tracker_factor(model, robot, K.MODEL_PARAMS, K.T_TRACKER_BASE, K.T_TOOL_PROBE, Q[sl], M[sl],
                                 kind, sigma_xyz, sigma_rot, opts.loss, opts.loss_k, jk)
        graph.add(f)
        data_graph.add(f)
    g = model_gauge_factor(model, robot, values, opts.gauge_sigma)
    if g is not None:
        graph.add(g)
        data_graph.add(g)
    return graph, data_graph, values, joint_keys


def _data_part(lin: gtsam.GaussianFactorGraph, graph: gtsam.NonlinearFactorGraph,
               data_graph: gtsam.NonlinearFactorGraph) -> gtsam.GaussianFactorGraph | None:
    """The data graph's factors of ``lin`` (``graph`` linearised): the graph's last ``data_graph.size()`` factors
    when they are the data graph's (as :func:`_tracker_graph` builds them), else None."""
    n0 = graph.size() - data_graph.size()
    if n0 < 0 or lin.size() != graph.size():
        return None
    wrappers = [graph.at(i) for i in range(graph.size())]      # alive: pybind11 returns these same objects below
    if any(data_graph.at(j) is not wrappers[n0 + j] for j in range(data_graph.size())):
        return None
    out = gtsam.GaussianFactorGraph()
    for i in range(n0, lin.size()):
        out.push_back(lin.at(i))
    return out


def _tracker_covariance(res: CalibrationResult, graph: gtsam.NonlinearFactorGraph,
                        data_graph: gtsam.NonlinearFactorGraph, result: gtsam.Values, p: int,
                        nuisance: list[int], lin: gtsam.GaussianFactorGraph | None = None) -> None:
    """Marginal covariance (GTSAM's, or the Schur complement's pseudo-inverse with joint variables or when it
    fails), sigmas, correlation and identifiability of a tracker solve, stored in ``res``. ``lin``: ``graph``
    linearised at ``result`` if known (then neither graph is linearised again: the data graph's factors are the
    graph's last ones, :func:`_tracker_graph`)."""
    pkeys = ([K.MODEL_PARAMS] if p else []) + [K.T_TRACKER_BASE, K.T_TOOL_PROBE]
    data_lin = _data_part(lin, graph, data_graph) if lin is not None and not nuisance else None
    try:
        cov = None
        if not nuisance:
            jm = gtsam.Marginals(graph if data_lin is None else lin, result).jointMarginalCovariance(pkeys)
            cov = np.block([[jm.at(a, b) for b in pkeys] for a in pkeys])
            res.set_covariance_summary(CovarianceSummary("marginals"))
    except RuntimeError:
        cov = None
    if cov is None:
        cov, _ = inverse_on_identifiable_subspace(schur_information(graph, result, pkeys, nuisance))
        res.set_covariance_summary(CovarianceSummary("schur-pinv"))
    sig = np.sqrt(np.clip(np.diag(cov), 0, None))
    res.parameter_sigmas = sig
    safe = np.where(sig > 0, sig, 1.0)
    res.covariance = cov
    res.correlation = cov / safe[:, None] / safe[None, :]
    data_info = schur_information(data_graph, result, pkeys, nuisance) if data_lin is None else \
        np.asarray(data_lin.hessian(gtsam.Ordering(pkeys))[0])
    res.identifiability = identifiability_from_information(data_info, res.parameter_names, DEFAULT_RCOND)
    res.set_model_values(res.model_values.with_compliance_sigmas(res.parameter_names, sig))


def solve_tracker(robot: Robot, Q: np.ndarray, measured: np.ndarray,
                  measurement_type: MeasurementType | str = POSE,
                  sigma_xyz: float = 1e-5, sigma_rot: float = 5e-5, options: TrackerOptions | None = None,
                  init: dict[str, np.ndarray] | None = None, pose_id: np.ndarray | None = None,
                  progress: Callable[[int, float], None] | None = None) -> CalibrationResult:
    """Calibrate the error model, ``T_tracker_base`` and ``T_tool_probe`` from tracker data with the GTSAM graph.

    Args:
        robot: nominal model, the chart centre of the error model (its home pose is held fixed; with a
            ``+compliance`` model it needs a mass model). Q: (m, n) joint readings [rad].
        measured: (m, 4, 4) probe poses or (m, 3) probe points in the tracker frame [m].
        measurement_type: pose or point (a :class:`MeasurementType` or its spelling ``"pose"`` / ``"point"``);
            sigma_xyz [m], sigma_rot [rad]: measurement std used for whitening (use the model-error level on real
            data, the Huber threshold is in these units).
        init: optional ``T_tracker_base``, ``T_tool_probe`` (4x4) and ``delta`` (model parameters) starting
            values; the frames default to a nominal-model :func:`fit_frames` from a Kabsch start.
        pose_id: (m,) configuration ids (repeats share joint variables with ``estimate_joints``).

    Returns:
        :class:`CalibrationResult` (method ``"graph"``, kind tracker, no camera setup); ``residuals`` per measurement
        hold the position error [mm] in ``du`` and the orientation error [deg] in ``dv`` (unit ``"mm_deg"``);
        ``metrics["model"]`` the model's name and physical values (compliance in µrad/Nm with sigmas).
    """
    opts = options or TrackerOptions()
    t0 = time.perf_counter()
    kind = get_measurement_type(measurement_type)
    Q, M, d = _check_common(robot, Q, measured, kind, sigma_xyz, sigma_rot)
    model = ErrorModel.from_name(opts.model or default_model(robot), robot)
    p = model.n_params
    init = dict(init or {})
    delta0 = np.asarray(init.get("delta", model.zero()), float)
    _check_enough(model, robot, delta0, len(Q), d, kind)
    Xb0, Xt0 = _initial_frames(model.apply(robot, delta0), Q, M, kind, sigma_xyz, sigma_rot, init, opts)
    dense = "delta" in init and p and kind is POSE and not opts.estimate_joints
    if dense:
        delta0, Xb0, Xt0 = _dense_start(model, robot, Q, M, kind, sigma_xyz, sigma_rot, opts, delta0, Xb0, Xt0)
    pose_id = np.arange(len(Q)) if pose_id is None else np.asarray(pose_id, int)
    if pose_id.shape != (len(Q),):
        raise InputError(f"pose_id must have shape ({len(Q)},), got {pose_id.shape}")

    graph, data_graph, values, joint_keys = _tracker_graph(model, robot, Q, M, kind, sigma_xyz,
                                                           sigma_rot, opts, delta0, (Xb0, Xt0), pose_id)
    t_build = time.perf_counter() - t0

    at_start = _graph_minimum(graph, values, opts.relative_tolerance) if dense else None
    lin = None                # the graph linearised at the result, when known
    if at_start is not None:  # the dense start is the graph's minimum to its tolerance: LM would not move
        cost0, lin = at_start
        result, history, status, message = values, [Iteration(0, cost0, "whitened cost", "-", {})], "converged", \
            "the dense warm start is at the graph's minimum (no Gauss-Newton decrease above the tolerance)"
    else:
        result, history, status, message = levenberg_marquardt(graph, values, opts.max_iterations,
                                                               opts.relative_tolerance, LAMBDA_INITIAL, progress)
    if "delta" in init and status != "converged":      # a warm start (e.g. the cross-validated dense solution)
        if status == "no_decrease" and at_minimum(graph, values):
            status, message = "converged", "the warm start is at the minimum (no Gauss-Newton decrease left)"
        else:
            log.info("tracker graph: the warm-started solve ended %s; solving again from the nominal model", status)
            return solve_tracker(robot, Q, measured, kind, sigma_xyz, sigma_rot, options,
                                 {k: v for k, v in init.items() if k != "delta"}, pose_id, progress)
    t_solve = time.perf_counter() - t0 - t_build
    delta = result.atVector(K.MODEL_PARAMS) if p else np.zeros(0)
    Xb, Xt = result.atPose3(K.T_TRACKER_BASE).matrix(), result.atPose3(K.T_TOOL_PROBE).matrix()
    calibrated = replace(model.apply(robot, delta),
                         source=f"calibrated by fgcal (tracker graph, model {model.name}) from {robot.name}")
    Q_used = np.stack([result.atVector(joint_keys[int(q)]) for q in pose_id]) if joint_keys else Q
    res = _result("graph", robot, calibrated, Xb, Xt, Q_used, M, kind, status, message, history,
                  asdict(opts) | {"sigma_xyz": sigma_xyz, "sigma_rot": sigma_rot}, model, delta, solve_stats=True)
    noise.keep(res, graph, result, tracker=kind)   # variance components (solvers/core/noise.py)
    t2 = time.perf_counter()
    if opts.compute_covariance:
        _tracker_covariance(res, graph, data_graph, result, p, list(joint_keys.values()), lin)
    res.timings = {"build": t_build, "solve": t_solve, "covariance": time.perf_counter() - t2,
                   "total": time.perf_counter() - t0}
    return res


def _result(method: str, nominal: Robot, calibrated: Robot, Xb: np.ndarray, Xt: np.ndarray, Q: np.ndarray,
            M: np.ndarray, kind: MeasurementType, status: str, message: str, history: list, options: dict,
            model: ErrorModel | None = None, delta: np.ndarray | None = None, solve_stats: bool = False
            ) -> CalibrationResult:
    """The tracker result (``solve_stats``: with the graph's ``iterations`` and ``final_cost``)."""
    ev = evaluate(calibrated, Xb, Xt, Q, M, kind)
    pos, rot = ev.pop("position_errors_mm"), ev.pop("orientation_errors_deg")
    resid = Residuals(np.array([str(k) for k in range(len(Q))]), np.full(len(Q), -1), np.full(len(Q), -1),
                      pos, rot if rot is not None else np.zeros(len(Q)), "mm_deg")
    pose = ("rx_rad", "ry_rad", "rz_rad", "x_m", "y_m", "z_m")
    frames = [f"{f}.{c}" for f in FRAME_NAMES for c in pose]
    if model is None:
        names = _parameter_names(calibrated)
        vals = np.array([*calibrated.twists.ravel(), *_pose_params(Xb), *_pose_params(Xt)])
    else:
        names = [*model.parameter_names(nominal), *frames]
        vals = np.array([*delta, *_pose_params(Xb), *_pose_params(Xt)])
    gains = np.linalg.norm(calibrated.twists[:, :3], axis=1)
    metrics = {"calibration": Validation.from_dict(ev).to_dict(), "n_measurements": len(Q),
               "joint_gain_ppm": ((gains - 1) * 1e6).tolist(),
               "pitch_m": np.einsum("ij,ij->i", calibrated.twists[:, :3], calibrated.twists[:, 3:]).tolist(),
               **({"iterations": len(history) - 1, "final_cost": history[-1].cost} if solve_stats else {})}
    res = CalibrationResult(method=method, setup=None, kind=Kind.TRACKER, robot=calibrated, robot_nominal=nominal,
                            converged=status == "converged", status=status, message=message,
                            transforms={"T_tracker_base": Xb, "T_tool_probe": Xt}, parameter_names=names,
                            parameter_values=vals, parameter_sigmas=np.full(len(vals), np.nan), history=history,
                            residuals=resid, metrics=metrics, options=options,
                            error_model=model if model is not None else ErrorModel("poe", nominal.n_joints))
    if model is not None:
        res.set_model_values(ModelValues.of(model, nominal, delta))
    return res


def solve_staged_tracker(robot: Robot, Q: np.ndarray, measured: np.ndarray, sigma_xyz: float = 1e-5,
                         sigma_rot: float = 5e-5, init: dict[str, np.ndarray] | None = None, loss: str = "huber",
                         loss_k: float = 3.0, max_iterations: int = 20) -> CalibrationResult:
    """Staged baseline: nominal-model fit of both frames, then the paper's LSQ on base-frame tool poses.

    Pose measurements only ((m, 4, 4) [m]). The returned robot has a new home pose (identify estimates ξ_st);
    the two frames stay those of the nominal fit (any error in them is absorbed by the identified model).
    """
    from fgcal.solvers.core.identify import identify

    t0 = time.perf_counter()
    Q, M, _ = _check_common(robot, Q, measured, POSE, sigma_xyz, sigma_rot)
    if len(Q) < robot.n_joints + 2:
        raise SolveError(f"solve_staged_tracker: {len(Q)} poses are too few (need >= {robot.n_joints + 2})")
    init = dict(init or {})
    ff = fit_frames(robot, Q, M, POSE, sigma_xyz, sigma_rot, init.get("T_tracker_base"),
                    init.get("T_tool_probe"), loss=loss, loss_k=loss_k)
    t_frames = time.perf_counter() - t0
    T_base_tool = inv_se3(ff.T_tracker_base) @ M @ inv_se3(ff.T_tool_probe)
    ident = identify(robot, Q, T_base_tool, max_iterations=max_iterations)
    calibrated = replace(ident.robot, source=f"calibrated by fgcal (tracker staged) from {robot.name}")
    history = [Iteration(r.iteration, r.calibration.position_rms_mm ** 2, "calibration position RMS squared",
                         "mm^2", {"position_mean_mm": r.calibration.position_mean_mm, "update_norm": r.update_norm,
                                  "rank": r.rank})
               for r in ident.history]
    status = ident.status
    msg = f"frames: {ff.iterations} GN iterations; identify: {ident.iterations} iterations ({status})"
    res = _result("staged", robot, calibrated, ff.T_tracker_base, ff.T_tool_probe, Q, M, POSE, status, msg,
                  history, {"sigma_xyz": sigma_xyz, "sigma_rot": sigma_rot, "loss": loss, "loss_k": loss_k,
                            "max_iterations": max_iterations})
    res.identifiability = ident.identifiability
    res.timings = {"frames": t_frames, "total": time.perf_counter() - t0}
    return res


# ---------------------------------------------------------------------------------------------------------
# evaluation

@dataclass(frozen=True)
class TrackerErrors:
    """Per-measurement prediction errors of a calibrated model against tracker measurements.

    Attributes:
        position_mm: (m,) ‖p_measured − p_predicted‖ [mm]; orientation_deg: (m,) ‖log(R_measured⁻¹ R_predicted)‖
            [deg] (NaN for point measurements). Both are frame-independent.
        position_xyz_mm: (m, 3) signed position error along the robot base x, y, z axes [mm];
        orientation_xyz_deg: (m, 3) error rotation about the base axes [deg] (NaN for points).
    """

    position_mm: np.ndarray
    orientation_deg: np.ndarray
    position_xyz_mm: np.ndarray
    orientation_xyz_deg: np.ndarray


def prediction_errors(robot: Robot, T_tracker_base: np.ndarray, T_tool_probe: np.ndarray, Q: np.ndarray,
                      measured: np.ndarray, kind: MeasurementType = POSE) -> TrackerErrors:
    """The one evaluation of a tracker calibration: predicted probe poses (the robot's compliance applied)
    against the measurements, expressed in the robot base frame.

    Args:
        robot: the model; T_tracker_base, T_tool_probe: its fitted frames (4, 4) [m].
        Q: (m, n) joint readings [rad]; measured: (m, 4, 4) poses or (m, 3) points in the tracker frame [m].
    """
    Q, M = check_measurements(Q, measured, kind, robot.n_joints)
    T = predict(robot.twists, robot.T_home, robot.effective_joints(Q), T_tracker_base, T_tool_probe)
    T_ref, T_pred = _in_base(T, M, T_tracker_base, kind)
    if kind is POSE:
        return TrackerErrors(position_errors_mm(T_ref, T_pred), orientation_errors_deg(T_ref, T_pred),
                             per_axis_position_errors_mm(T_ref, T_pred), per_axis_orientation_errors_deg(T_ref, T_pred))
    return TrackerErrors(np.linalg.norm(T_pred, axis=1), np.full(len(Q), np.nan), T_pred, np.full((len(Q), 3), np.nan))


def _in_base(T: np.ndarray, M: np.ndarray, T_tracker_base: np.ndarray, kind: MeasurementType
             ) -> tuple[np.ndarray | None, np.ndarray]:
    """Measured and predicted probe poses (m, 4, 4) in the robot base frame; for points (None, the (m, 3) position
    error [mm] along the base axes)."""
    B = inv_se3(T_tracker_base)
    if kind is POSE:
        return B @ M, B @ T
    return None, 1e3 * (T[:, :3, 3] - M) @ B[:3, :3].T


class HeldOutRows:
    """Rows evaluated for one model after another (a CV fold's validation rows): the position errors of
    :func:`prediction_errors` alone (the same arithmetic; the orientation and per-axis errors not formed), with the
    gravity torques of :meth:`Robot.effective_joints` at these rows computed once per mass model (a fold's robots
    share their mass model unless the error model moves it)."""

    #: mass models whose torques are kept (the latest)
    KEEP = 4

    def __init__(self, Q: np.ndarray, measured: np.ndarray, kind: MeasurementType | str = POSE) -> None:
        self.kind = get_measurement_type(kind)
        Q = np.asarray(Q, dtype=float)
        self.Q, self.M = check_measurements(Q, measured, self.kind, Q.shape[1] if Q.ndim == 2 else -1)
        self._torques: list[tuple[MassModel, np.ndarray]] = []

    def _torque(self, mass_model: MassModel) -> np.ndarray:
        for mm, tau in self._torques:
            if mm is mass_model:
                return tau
        tau = gravity_torque(mass_model, self.Q)
        self._torques = [*self._torques[-(self.KEEP - 1):], (mass_model, tau)]
        return tau

    def effective_joints(self, robot: Robot) -> np.ndarray:
        """``robot.effective_joints(Q)`` with the gravity torque of its mass model cached."""
        return robot.effective_joints(self.Q, self._torque(robot.mass_model) if robot.has_compliance else None)

    @classmethod
    def of_splits(cls, Q: np.ndarray, measured: np.ndarray, kind: MeasurementType, splits: Sequence
                  ) -> list[HeldOutRows]:
        """One per split (a :class:`fgcal.solvers.core.model_selection.Split`): its validation rows."""
        return [cls(Q[sp.validation], measured[sp.validation], kind) for sp in splits]

    def position_mm(self, robot: Robot, T_tracker_base: np.ndarray, T_tool_probe: np.ndarray) -> np.ndarray:
        """(m,) position errors [mm]: ``prediction_errors(robot, ...).position_mm`` of these rows."""
        if robot.n_joints != self.Q.shape[1]:
            raise InputError(f"robot {robot.name!r} has {robot.n_joints} joints, the rows {self.Q.shape[1]}")
        T = predict(robot.twists, robot.T_home, self.effective_joints(robot), T_tracker_base, T_tool_probe)
        T_ref, T_pred = _in_base(T, self.M, T_tracker_base, self.kind)
        return position_errors_mm(T_ref, T_pred) if self.kind is POSE else np.linalg.norm(T_pred, axis=1)


def evaluate(robot: Robot, T_tracker_base: np.ndarray, T_tool_probe: np.ndarray, Q: np.ndarray,
             measured: np.ndarray, kind: MeasurementType | str = POSE) -> dict:
    """Summary of :func:`prediction_errors`: mean / RMS / max position [mm], mean / max orientation [deg].

    Also returns the per-measurement arrays ``position_errors_mm`` and ``orientation_errors_deg`` (None for points);
    ``kind``: a :class:`MeasurementType` or its spelling.
    """
    kind = get_measurement_type(kind)
    e = prediction_errors(robot, T_tracker_base, T_tool_probe, Q, measured, kind)
    pos, rot = e.position_mm, (e.orientation_deg if kind is POSE else None)
    out = {"n": int(len(pos)), "position_mean_mm": float(pos.mean()),
           "position_rms_mm": float(np.sqrt(np.mean(pos**2))),
           "position_max_mm": float(pos.max()),
           "orientation_mean_deg": float(rot.mean()) if rot is not None else float("nan"),
           "orientation_max_deg": float(rot.max()) if rot is not None else float("nan")}
    out["position_errors_mm"], out["orientation_errors_deg"] = pos, rot
    return out


def split_by_pose(pose_id: np.ndarray, calibration_fraction: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Random (calibration, validation) boolean masks; repeated configurations stay on one side."""
    if not 0 < calibration_fraction < 1:
        raise InputError(f"calibration_fraction must be in (0, 1), got {calibration_fraction}")
    ids = np.unique(pose_id)
    rng = np.random.default_rng(seed)
    cal_ids = rng.choice(ids, int(round(calibration_fraction * len(ids))), replace=False)
    cal = np.isin(pose_id, cal_ids)
    return cal, ~cal


METHODS = ("nominal", "staged", "graph")


def _calibrate(method: str, robot: Robot, Q, M, sigma_xyz, sigma_rot, options: TrackerOptions | None, X_t0):
    """(robot, T_tracker_base, T_tool_probe, result or None) for one method on calibration data."""
    opts = options or TrackerOptions()
    if method == "nominal":
        ff = fit_frames(robot, Q, M, POSE, sigma_xyz, sigma_rot, None, X_t0, loss=opts.loss, loss_k=opts.loss_k)
        return robot, ff.T_tracker_base, ff.T_tool_probe, None
    if method == "staged":
        res = solve_staged_tracker(robot, Q, M, sigma_xyz, sigma_rot, init={"T_tool_probe": X_t0},
                                   loss=opts.loss, loss_k=opts.loss_k)
    elif method == "graph":
        res = solve_tracker(robot, Q, M, POSE, sigma_xyz, sigma_rot, opts, init={"T_tool_probe": X_t0})
    else:
        raise InputError(f"method must be one of {METHODS}, got {method!r}")
    return res.robot, res.transforms["T_tracker_base"], res.transforms["T_tool_probe"], res


def _strip(ev: dict) -> dict:
    return {k: v for k, v in ev.items() if not k.endswith("_errors_mm") and not k.endswith("_errors_deg")}


def evaluate_within_series(robot: Robot, Q: np.ndarray, measured: np.ndarray, pose_id: np.ndarray,
                           T_tool_probe0: np.ndarray, sigma_xyz: float, sigma_rot: float,
                           calibration_fraction: float = 0.8, seed: int = 0, methods: tuple[str, ...] = METHODS,
                           options: TrackerOptions | None = None) -> dict[str, dict]:
    """Calibrate on a random part of one series (by configuration) and validate on the rest (pose data).

    Returns per method ``{"calibration": errors, "validation": errors, "status": ..., "time_s": ...}``.
    """
    cal, val = split_by_pose(pose_id, calibration_fraction, seed)
    out = {}
    for method in methods:
        t = time.perf_counter()
        rob, Xb, Xt, res = _calibrate(method, robot, Q[cal], measured[cal], sigma_xyz, sigma_rot, options,
                                      T_tool_probe0)
        out[method] = {"calibration": _strip(evaluate(rob, Xb, Xt, Q[cal], measured[cal])),
                       "validation": _strip(evaluate(rob, Xb, Xt, Q[val], measured[val])),
                       "status": "ok" if res is None else res.status, "time_s": time.perf_counter() - t,
                       "result": res}
    return out


def evaluate_across_series(robot: Robot, Q_cal: np.ndarray, M_cal: np.ndarray, Q_val: np.ndarray,
                           M_val: np.ndarray, T_tool_probe0: np.ndarray, sigma_xyz: float, sigma_rot: float,
                           methods: tuple[str, ...] = METHODS, options: TrackerOptions | None = None,
                           refit_probe: bool = False) -> dict:
    """Calibrate on one series, then on another re-estimate only ``T_tracker_base`` (kinematics and probe
    fixed; ``refit_probe=True`` re-estimates the probe too) and validate on all of it (6 or 12 unknowns against
    6 m residuals: negligible overfitting)."""
    opts = options or TrackerOptions()
    out = {}
    for method in methods:
        t = time.perf_counter()
        rob, Xb, Xt, res = _calibrate(method, robot, Q_cal, M_cal, sigma_xyz, sigma_rot, options, T_tool_probe0)
        ff = fit_frames(rob, Q_val, M_val, POSE, sigma_xyz, sigma_rot, None, Xt, estimate_probe=refit_probe,
                        loss=opts.loss, loss_k=opts.loss_k)
        status = ("ok" if res is None else res.status) + ("" if ff.converged else ", frame refit not converged")
        out[method] = {"calibration": _strip(evaluate(rob, Xb, Xt, Q_cal, M_cal)),
                       "validation": _strip(evaluate(rob, ff.T_tracker_base, ff.T_tool_probe, Q_val, M_val)),
                       "status": status, "time_s": time.perf_counter() - t, "result": res}
    return out


__all__ = ["FrameFit", "HeldOutRows", "METHODS", "TrackerErrors", "TrackerOptions", "analyse", "evaluate",
           "evaluate_across_series", "evaluate_within_series", "fit_frames", "initial_tracker_base", "kabsch",
           "prediction_errors", "solve_staged_tracker", "default_model", "model_gauge_factor", "solve_tracker",
           "split_by_pose"]
