"""External-tracker measurement factors: a batch of tracker poses (6-D) or probe points (3-D) per factor.

Model (docs/conventions.md): the tracker sees the probe at ``T_tracker_probe(q) = X_b · FK(q; ξ) · X_t`` with
``X_b = T_tracker_base``, ``X_t = T_tool_probe`` and ``FK(q; ξ) = exp(ξ_1 q_1) ··· exp(ξ_n q_n) · T_st(0)``
(home pose held fixed). Residuals, whitened (``σ_rot`` [rad], ``σ_xyz`` [m]):

* pose: ``r = Log(M⁻¹ · X_b F X_t)`` ([ω, v], the error in the probe frame) divided by ``[σ_rot]*3 + [σ_xyz]*3``;
* point: ``r = (X_b F t_p − p_meas) / σ_xyz`` with ``t_p`` the translation of ``X_t`` (its rotation is unseen).

Analytic Jacobians: twists through He et al.'s identification Jacobian (``δF F⁻¹ = (J_id δξ)^``, base frame),
joint values through the space Jacobian, the two Pose3s for GTSAM's right perturbation ``X · Exp(δ)``. For a
pose, ``Log(Exp(r) Exp(δ)) ≈ r + J_r⁻¹(r) δ`` and a base-frame perturbation η maps to the probe frame by
``Ad((F X_t)⁻¹)``. A per-measurement robust loss (``huber`` / ``cauchy`` on the whitened residual norm,
gradient-exact Jacobian as in :mod:`fgcal.factors.robust`) is applied inside the factor, so one bad
measurement does not down-weight its batch.

With an error model (:mod:`fgcal.kinematics.error_model`, :func:`model_tracker_residual` /
:func:`model_tracker_factor`) the kinematics are one parameter vector δ: twists ``ξ(δ)`` and effective joints
``q_eff = q + θ + c ⊙ τ(q)``; its Jacobian is ``J_ξ ∂ξ/∂δ + J_q ∂q_eff/∂δ`` and the joint-value Jacobian
``J_q ∂q_eff/∂q``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from fgcal.errors import InputError
from fgcal.factors.robust import apply_robust, parse_loss
from fgcal.kinematics.chain import identification_jacobian, prefix_products, space_jacobian
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.lie import adjoint, inv_se3, left_jacobian_se3, log_se3, skew
from fgcal.kinematics.robot import Robot
from fgcal.kinematics.setup import MEASUREMENT_TYPES, MeasurementType

POSE = MeasurementType.POSE


def residual_dim(kind: MeasurementType) -> int:
    """6 for a pose, 3 for a point; anything but a :class:`MeasurementType` (its spelling too) is an error."""
    if not isinstance(kind, MeasurementType):
        raise InputError(f"measurement type must be a MeasurementType {list(MEASUREMENT_TYPES)}, got {kind!r}")
    return kind.residual_dim


def check_measurements(Q: np.ndarray, measured: np.ndarray, kind: MeasurementType, n_joints: int
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Validate (m, n) joint readings and (m, 4, 4) poses / (m, 3) points [m]; returns float arrays."""
    residual_dim(kind)
    Q = np.asarray(Q, dtype=float)
    M = np.asarray(measured, dtype=float)
    if Q.ndim != 2 or Q.shape[1] != n_joints:
        raise InputError(f"joint readings must have shape (m, {n_joints}), got {Q.shape}")
    want = (len(Q), 4, 4) if kind is POSE else (len(Q), 3)
    if M.shape != want:
        raise InputError(f"{kind.value} measurements must have shape {want} (one per joint reading), got {M.shape}")
    for arr, what in ((Q, "joint readings"), (M, "measurements")):
        if not np.all(np.isfinite(arr)):
            row = int(np.argwhere(~np.isfinite(arr.reshape(len(arr), -1)))[0, 0])
            raise InputError(f"{what} contain NaN or inf (row {row})")
    return Q, M


def whitening(kind: MeasurementType, sigma_xyz: float, sigma_rot: float) -> np.ndarray:
    """(d,) inverse sigmas: ``[1/σ_rot]*3 + [1/σ_xyz]*3`` (pose) or ``[1/σ_xyz]*3`` (point)."""
    residual_dim(kind)
    for name, s in (("sigma_xyz", sigma_xyz), ("sigma_rot", sigma_rot)):
        if not (np.isfinite(s) and s > 0):
            raise InputError(f"{name} must be a finite number > 0, got {s!r}")
    w_xyz = np.full(3, 1.0 / sigma_xyz)
    return np.concatenate([np.full(3, 1.0 / sigma_rot), w_xyz]) if kind is POSE else w_xyz


def noise_groups(kind: MeasurementType) -> list[str]:
    """The noise group of each residual row of one measurement (the sigmas a noise estimate gives):
    ``[tracker_rotation]*3 + [tracker_position]*3`` (pose: [ω, v]) or ``[tracker_position]*3`` (point)."""
    return ["tracker_rotation"] * 3 + ["tracker_position"] * 3 if kind is POSE else ["tracker_position"] * 3


def declared_sigmas(kind: MeasurementType, sigma_xyz: float, sigma_rot: float) -> dict[str, float]:
    """The declared sigma of each noise group of :func:`noise_groups`: position [m], and for a pose rotation [rad]."""
    return {"tracker_position": sigma_xyz} | ({"tracker_rotation": sigma_rot} if kind is POSE else {})


def predict(twists: np.ndarray, T_home: np.ndarray, Q: np.ndarray, X_b: np.ndarray, X_t: np.ndarray) -> np.ndarray:
    """(m, 4, 4) predicted ``T_tracker_probe = X_b · FK(q) · X_t`` [m]."""
    return X_b @ prefix_products(twists, Q)[:, -1] @ T_home @ X_t


def raw_errors(T_pred: np.ndarray, measured: np.ndarray, kind: MeasurementType) -> np.ndarray:
    """Unwhitened residuals: (m, 6) ``Log(M⁻¹ T_pred)`` or (m, 3) position differences [m]."""
    if kind is POSE:
        return log_se3(inv_se3(measured) @ T_pred)
    return T_pred[:, :3, 3] - measured


def tracker_residual(twists: np.ndarray, T_home: np.ndarray, Q: np.ndarray, X_b: np.ndarray, X_t: np.ndarray,
                     measured: np.ndarray, kind: MeasurementType, weights: np.ndarray, loss: str = "none",
                     loss_k: float = 3.0, jacobians: bool = False) -> tuple[np.ndarray, dict[str, np.ndarray] | None]:
    """Whitened, robustified residuals of m measurements and (optionally) their Jacobians.

    Args:
        twists: (n, 6) joint twists; T_home: (4, 4) fixed home pose; Q: (m, n) joint values [rad].
        X_b, X_t: (4, 4) ``T_tracker_base`` and ``T_tool_probe`` [m].
        measured: (m, 4, 4) poses or (m, 3) points in the tracker frame [m]; kind: pose / point.
        weights: (d,) inverse sigmas from :func:`whitening`; loss, loss_k: robust loss and threshold [sigmas].

    Returns:
        e: (m * d,) residual vector (measurement-major); J: None or a dict with ``twists`` (m d, 6n),
        ``q`` (m, d, n) (each measurement's own joints), ``base`` (m d, 6) and ``probe`` (m d, 6).
    """
    m, n = Q.shape
    P = prefix_products(twists, Q)
    e, parts = _frame_terms(P[:, -1] @ T_home, X_b, X_t, measured, kind, weights, loss, loss_k, jacobians)
    if parts is None:
        return e, None
    G, scale, J = parts
    d = len(weights)
    Jid = identification_jacobian(twists, None, Q, P)       # (m, 6, 6n): base-frame perturbation per δξ
    Js = space_jacobian(twists, P)                          # (m, 6, n)
    return e, {"twists": scale(G @ Jid).reshape(m * d, 6 * n), "q": scale(G @ Js), **J}


def frame_residual(T_base_tool: np.ndarray, X_b: np.ndarray, X_t: np.ndarray, measured: np.ndarray,
                   kind: MeasurementType, weights: np.ndarray, loss: str = "none", loss_k: float = 3.0,
                   jacobians: bool = False) -> tuple[np.ndarray, dict[str, np.ndarray] | None]:
    """:func:`tracker_residual` with the kinematics held: from the (m, 4, 4) ``T_base_tool`` of the measurements
    (computed once by a caller that fits only the frames, e.g. ``fit_frames``), the same residuals and the
    ``base`` / ``probe`` Jacobians only (no joint-twist or joint Jacobians)."""
    e, parts = _frame_terms(T_base_tool, X_b, X_t, measured, kind, weights, loss, loss_k, jacobians)
    return e, None if parts is None else parts[2]


def _frame_terms(F: np.ndarray, X_b: np.ndarray, X_t: np.ndarray, measured: np.ndarray, kind: MeasurementType,
                 weights: np.ndarray, loss: str, loss_k: float, jacobians: bool) -> tuple[np.ndarray, tuple | None]:
    """The residuals at ``T_base_tool`` = F and, with ``jacobians``, (G: base-frame η -> error, the whitening and
    robust row scaling, the ``base`` / ``probe`` Jacobians): what :func:`tracker_residual` and
    :func:`frame_residual` share."""
    loss = parse_loss(loss)
    m = len(F)
    FXt = F @ X_t
    T_pred = X_b @ FXt
    r = raw_errors(T_pred, measured, kind)                  # (m, d)
    e, M = apply_robust(r * weights, loss, loss_k)          # M: (m, d, d) de/d(whitened r), None without a loss
    if not jacobians:
        return e.ravel(), None
    d = e.shape[1]

    def scale(X: np.ndarray) -> np.ndarray:                  # (m, d, p): whiten the rows, then the robust M
        X = weights[None, :, None] * X
        return X if M is None else M @ X
    if kind is POSE:
        Jr_inv = np.linalg.inv(left_jacobian_se3(-r))       # right-Jacobian inverse J_r⁻¹(r) = J_l(−r)⁻¹
        G = Jr_inv @ adjoint(inv_se3(FXt))                  # (m, 6, 6): base-frame η -> probe-frame error
        J_probe = Jr_inv
    else:
        y = FXt[:, :3, 3]                                   # probe position in the base frame
        G = X_b[:3, :3] @ np.concatenate([-skew(y), np.broadcast_to(np.eye(3), (m, 3, 3))], axis=2)  # (m, 3, 6)
        J_probe = np.zeros((m, 3, 6))
        J_probe[:, :, 3:] = FXt[:, :3, :3]  # δt_p = R_t v  ->  X_b R_F R_t v
        J_probe = X_b[:3, :3] @ J_probe
    J = {"base": scale(G).reshape(m * d, 6),    # X_b Exp(δ) F X_t: δ is already a base-frame η
         "probe": scale(J_probe).reshape(m * d, 6)}
    return e.ravel(), (G, scale, J)


@dataclass(frozen=True)
class TrackerKeys:
    """GTSAM keys of the twists (Vector6 each), ``T_tracker_base`` and ``T_tool_probe`` (Pose3)."""

    twists: Sequence[int]
    base: int
    probe: int


def _joint_slots(joint_keys: Sequence[int] | None, m: int) -> tuple[list[int], np.ndarray]:
    """(distinct joint keys in order, (m,) slot of each measurement); ([], zeros) without joint variables."""
    uniq: list[int] = []
    slot = np.zeros(m, dtype=int)
    if joint_keys is not None:
        if len(joint_keys) != m:
            raise InputError(f"joint_keys: expected {m} keys (one per measurement), got {len(joint_keys)}")
        for b, k in enumerate(joint_keys):
            if k not in uniq:
                uniq.append(k)
            slot[b] = uniq.index(k)
    return uniq, slot


def _joint_blocks(Jq: np.ndarray, slot: np.ndarray, count: int) -> list[np.ndarray]:
    """(m, d, n) per-measurement joint Jacobians -> one (m d, n) block per joint variable (zeros elsewhere)."""
    m, d, n = Jq.shape
    out = []
    for u in range(count):
        block = np.zeros((m, d, n))
        block[slot == u] = Jq[slot == u]
        out.append(block.reshape(m * d, n))
    return out


def tracker_factor(keys: TrackerKeys, T_home: np.ndarray, Q: np.ndarray, measured: np.ndarray,
                   kind: MeasurementType, sigma_xyz: float, sigma_rot: float, loss: str = "huber", loss_k: float = 3.0,
                   joint_keys: Sequence[int] | None = None) -> gtsam.CustomFactor:
    """One CustomFactor over a batch of m measurements (residual m · d, unit noise: whitened inside).

    ``joint_keys`` (m keys, repeats allowed for repeated configurations) makes the joint values variables
    (Vector n); otherwise the readings ``Q`` are used as constants.
    """
    n = len(keys.twists)
    Q, measured = check_measurements(Q, measured, kind, n)
    w = whitening(kind, sigma_xyz, sigma_rot)
    d = len(w)
    m = len(Q)
    uniq, slot = _joint_slots(joint_keys, m)
    all_keys = [*keys.twists, keys.base, keys.probe, *uniq]
    T_home = np.asarray(T_home, dtype=float)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        tw = np.stack([values.atVector(k) for k in keys.twists])
        Qv = np.stack([values.atVector(k) for k in uniq])[slot] if uniq else Q
        Xb = values.atPose3(keys.base).matrix()
        Xt = values.atPose3(keys.probe).matrix()
        e, J = tracker_residual(tw, T_home, Qv, Xb, Xt, measured, kind, w, loss, loss_k, jacobians=H is not None)
        if H is not None:
            for i in range(n):
                H[i] = np.ascontiguousarray(J["twists"][:, 6 * i: 6 * i + 6])
            H[n] = J["base"]
            H[n + 1] = J["probe"]
            for u, block in enumerate(_joint_blocks(J["q"], slot, len(uniq))):
                H[n + 2 + u] = block
        return e

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(m * d), all_keys, error)


def model_tracker_residual(model: ErrorModel, robot: Robot, delta: np.ndarray, Q: np.ndarray, X_b: np.ndarray,
                           X_t: np.ndarray, measured: np.ndarray, kind: MeasurementType, weights: np.ndarray,
                           loss: str = "none", loss_k: float = 3.0, jacobians: bool = False,
                           joint_jacobian: bool = True, effective_joint_jacobian: bool = False
                           ) -> tuple[np.ndarray, dict[str, np.ndarray] | None]:
    """:func:`tracker_residual` with the kinematics of ``model`` at ``delta`` around ``robot``.

    Returns e (m d,) and, with ``jacobians``, ``delta`` (m d, p), ``base`` and ``probe`` (m d, 6), (with
    ``joint_jacobian``) ``q`` (m, d, n) w.r.t. the joint readings and (with ``effective_joint_jacobian``) ``q_eff``
    (m, d, n) w.r.t. the model's effective joint values.
    """
    tw = model.twists(robot, delta)
    Qe = model.effective_joints(robot, delta, Q)
    e, J = tracker_residual(tw, model.home(robot, delta), Qe, X_b, X_t, measured, kind, weights, loss, loss_k,
                            jacobians)
    if J is None:
        return e, None
    m, d, n = J["q"].shape
    Jd = J["twists"] @ model.twist_jacobian(robot, delta)
    Jd += (J["q"] @ model.joint_parameter_jacobian(robot, delta, Q)).reshape(m * d, -1)
    if model.estimate_home:
        raise InputError("model_tracker_residual: the tracker's T_tool_probe already absorbs the home pose")
    out = {"delta": Jd, "base": J["base"], "probe": J["probe"]}
    if joint_jacobian:
        out["q"] = J["q"] @ model.joint_jacobian(robot, delta, Q)
    if effective_joint_jacobian:
        out["q_eff"] = J["q"]
    return e, out


def model_tracker_factor(model: ErrorModel, robot: Robot, delta_key: int, base_key: int, probe_key: int,
                         Q: np.ndarray, measured: np.ndarray, kind: MeasurementType, sigma_xyz: float,
                         sigma_rot: float, loss: str = "huber", loss_k: float = 3.0,
                         joint_keys: Sequence[int] | None = None) -> gtsam.CustomFactor:
    """One CustomFactor over a batch of m measurements with the error model's parameter vector (Vector p) as
    the kinematic variable; ``joint_keys`` as in :func:`tracker_factor`."""
    n = robot.n_joints
    Q, measured = check_measurements(Q, measured, kind, n)
    w = whitening(kind, sigma_xyz, sigma_rot)
    uniq, slot = _joint_slots(joint_keys, len(Q))

    p = model.n_params   # a model without parameters ("frames") has no δ variable
    lead = [delta_key] if p else []

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        delta = values.atVector(delta_key) if p else np.zeros(0)
        Qv = np.stack([values.atVector(k) for k in uniq])[slot] if uniq else Q
        e, J = model_tracker_residual(model, robot, delta, Qv, values.atPose3(base_key).matrix(),
                                      values.atPose3(probe_key).matrix(), measured, kind, w, loss, loss_k,
                                      jacobians=H is not None, joint_jacobian=bool(uniq))
        if H is not None:
            if p:
                H[0] = np.ascontiguousarray(J["delta"])
            H[len(lead)], H[len(lead) + 1] = J["base"], J["probe"]
            for u, block in enumerate(_joint_blocks(J["q"], slot, len(uniq)) if uniq else []):
                H[len(lead) + 2 + u] = block
        return e

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(len(Q) * len(w)), [*lead, base_key, probe_key, *uniq], error)
