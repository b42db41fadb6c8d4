"""Damped least-squares inverse kinematics on a POE :class:`Robot`, vectorised over many targets, and the
joint-command compensation built on it.

:func:`solve_ik` runs one damped Gauss–Newton (Levenberg) iteration per step for all rows at once:

* error of row j: ``e = [log(R_target R(q)ᵀ), p_target - p(q)]`` (rotation vector [rad] in the base frame,
  position [m]); the rotation part is weighted by ``length_scale_m`` so both parts are metres;
* Jacobian: the space Jacobian with its linear rows moved to the tool point, ``J_p = J_v - [p]× J_ω``;
* step: ``Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e`` (the minimum-norm step for redundant arms), at most ``max_step`` per
  joint, then clamped to the joint limits.

Every row ends with a status (see :data:`STATUSES`); a row whose status is not ``ok`` is never a silent
answer: its residual and the reason are returned with it.

Compensation (:func:`compensate_joints`, :func:`compensate_poses`): the controller's *nominal* model turns a
desired tool pose into joint commands; the *calibrated* model says where those commands really put the tool.
The corrected commands are the calibrated model's IK of the desired pose, started from the nominal solution.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from fgcal.errors import InputError
from fgcal.kinematics.lie import log_so3, skew
from fgcal.kinematics.robot import Robot

log = logging.getLogger(__name__)

STATUS_OK = "ok"
STATUS_UNREACHABLE = "unreachable"
STATUS_SINGULAR = "near_singularity"
STATUS_LIMIT = "limit"
STATUSES = (STATUS_OK, STATUS_UNREACHABLE, STATUS_SINGULAR, STATUS_LIMIT)
"""``ok``: converged within the limits, away from singularities. ``near_singularity``: converged, but the
smallest singular value of the Jacobian at the answer is below ``singular_threshold_m`` (the command is right,
small pose changes need large joint motions there); or not converged from a start within 10x that threshold of
a singularity. ``limit``: not converged with a joint held at its limit (the model reaches the pose only
outside the limits). ``unreachable``: not converged otherwise (out of reach, or the start is too far)."""


@dataclass(frozen=True)
class IKResult:
    """Per-row outcome of :func:`solve_ik` (m rows, n joints).

    Attributes:
        q: (m, n) best joint values found [rad] or [m] (within the limits).
        converged: (m,) both residuals below their tolerances.
        status: (m,) one of :data:`STATUSES`.
        position_error_m: (m,) ‖p_target - p(q)‖ [m].
        rotation_error_rad: (m,) rotation angle of ``R_target R(q)ᵀ`` [rad].
        iterations: (m,) steps taken.
        sigma_min_m: (m,) smallest singular value of the (length-weighted) Jacobian at ``q`` [m/rad].
    """

    q: np.ndarray
    converged: np.ndarray
    status: np.ndarray
    position_error_m: np.ndarray
    rotation_error_rad: np.ndarray
    iterations: np.ndarray
    sigma_min_m: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        """(m,) True where the status is ``ok``."""
        return self.status == STATUS_OK

    def counts(self) -> dict[str, int]:
        """Number of rows per status."""
        return {s: int(np.sum(self.status == s)) for s in STATUSES}


def pose_error(T_target: np.ndarray, T: np.ndarray, length_scale_m: float = 1.0) -> np.ndarray:
    """(m, 4, 4) targets and poses -> (m, 6) error ``[L · log(R_t Rᵀ), p_t - p]`` [m]."""
    w = log_so3(T_target[:, :3, :3] @ np.swapaxes(T[:, :3, :3], -1, -2))
    return np.concatenate([length_scale_m * w, T_target[:, :3, 3] - T[:, :3, 3]], axis=-1)


def point_jacobian(robot: Robot, Q: np.ndarray, T: np.ndarray, length_scale_m: float = 1.0) -> np.ndarray:
    """(m, 6, n) Jacobian of :func:`pose_error`'s quantities: rows ``[L · J_ω, J_v - [p]× J_ω]``."""
    Js = robot.space_jacobian(Q)
    Jw, Jv = Js[:, :3], Js[:, 3:]
    Jp = Jv - skew(T[:, :3, 3]) @ Jw
    return np.concatenate([length_scale_m * Jw, Jp], axis=1)


def _check_targets(robot: Robot, T_target: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    T = np.asarray(T_target, dtype=float)
    Q = np.asarray(q0, dtype=float)
    if T.ndim == 2:
        T = T[None]
    if Q.ndim == 1:
        Q = np.broadcast_to(Q, (len(T), Q.shape[0])).copy()
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise InputError(f"targets must be (m, 4, 4) T_base_tool poses, got shape {np.shape(T_target)}")
    if Q.shape != (len(T), robot.n_joints):
        raise InputError(f"start joints must be ({len(T)}, {robot.n_joints}) for {len(T)} targets and robot "
                         f"{robot.name!r}, got shape {np.shape(q0)}")
    for name, arr in (("targets", T), ("start joints", Q)):
        if not np.all(np.isfinite(arr)):
            row = int(np.argwhere(~np.isfinite(arr))[0][0])
            raise InputError(f"{name} row {row}: contains NaN or inf")
    return T, Q.copy()


def solve_ik(robot: Robot, T_target: np.ndarray, q0: np.ndarray, *, position_tol_m: float = 1e-10,
             rotation_tol_rad: float = 1e-10, max_iterations: int = 100, damping_m: float = 1e-4,
             max_step: float = 0.3, length_scale_m: float = 1.0, singular_threshold_m: float = 1e-3,
             respect_limits: bool = True) -> IKResult:
    """Damped least-squares IK for many targets at once.

    Args:
        robot: the model to invert (its ``fk`` and ``space_jacobian`` are used).
        T_target: (m, 4, 4) desired ``T_base_tool`` [m] (or one (4, 4)).
        q0: (m, n) start configurations (or one (n,) for every row), e.g. the nominal solution.
        position_tol_m, rotation_tol_rad: convergence tolerances on the residuals.
        max_iterations: steps per row.
        damping_m: λ of the damped step [m]; small values give Gauss–Newton speed near the answer.
        max_step: largest joint change per step [rad] or [m] (the step is scaled down to it).
        length_scale_m: weight of rotation errors [m per rad] in the step and in ``sigma_min_m``.
        singular_threshold_m: rows whose smallest Jacobian singular value is below this are flagged.
        respect_limits: clamp every iterate to the joint limits.

    Returns:
        An :class:`IKResult`; nothing is raised for rows that fail (their status says why).
    """
    T_target, Q = _check_targets(robot, T_target, q0)
    if max_iterations < 1 or damping_m < 0 or max_step <= 0 or length_scale_m <= 0:
        raise InputError("solve_ik: need max_iterations >= 1, damping_m >= 0, max_step > 0, length_scale_m > 0")
    m, n = Q.shape
    lim = robot.limits
    if respect_limits:
        Q = np.clip(Q, lim[:, 0], lim[:, 1])
    sigma_start = _sigma_min(robot, Q, length_scale_m)
    iterations = np.zeros(m, dtype=int)
    lam2 = np.full(m, damping_m**2)
    T = robot.fk(Q)                         # the pose at every row's current iterate (kept, not recomputed)
    E = pose_error(T_target, T, length_scale_m)
    cost = np.einsum("ij,ij->i", E, E)
    active = np.arange(m)
    for _ in range(max_iterations):
        e = E[active]
        done = ((np.linalg.norm(e[:, 3:], axis=1) <= position_tol_m)
                & (np.linalg.norm(e[:, :3], axis=1) <= rotation_tol_rad * length_scale_m))
        active = active[~done & (lam2[active] < 1e6)]
        if len(active) == 0:
            break
        Qa = Q[active]
        J = point_jacobian(robot, Qa, T[active], length_scale_m)
        A = J @ np.swapaxes(J, 1, 2) + lam2[active, None, None] * np.eye(6)
        dq = (np.swapaxes(J, 1, 2) @ np.linalg.solve(A, E[active, :, None]))[..., 0]
        scale = np.minimum(1.0, max_step / np.maximum(np.abs(dq).max(axis=1), 1e-300))
        Qn = Qa + dq * scale[:, None]
        if respect_limits:
            Qn = np.clip(Qn, lim[:, 0], lim[:, 1])
        Tn = robot.fk(Qn)
        En = pose_error(T_target[active], Tn, length_scale_m)
        cn = np.einsum("ij,ij->i", En, En)
        better = cn < cost[active]          # Levenberg: keep a step only if it lowers the error
        acc, rej = active[better], active[~better]
        Q[acc], T[acc], E[acc], cost[acc] = Qn[better], Tn[better], En[better], cn[better]
        lam2[acc] = np.maximum(lam2[acc] / 9.0, damping_m**2)
        lam2[rej] = np.maximum(lam2[rej], 1e-8) * 25.0
        iterations[active] += 1
    return _finish(robot, T_target, Q, iterations, sigma_start, position_tol_m, rotation_tol_rad, length_scale_m,
                   singular_threshold_m, respect_limits)


def _sigma_min(robot: Robot, Q: np.ndarray, length_scale_m: float) -> np.ndarray:
    """(m,) smallest singular value of the length-weighted point Jacobian (0 for robots with < 6 joints)."""
    if robot.n_joints < 6:
        return np.zeros(len(Q))
    J = point_jacobian(robot, Q, robot.fk(Q), length_scale_m)
    return np.linalg.svd(J, compute_uv=False)[:, -1]


def _finish(robot: Robot, T_target: np.ndarray, Q: np.ndarray, iterations: np.ndarray, sigma_start: np.ndarray,
            position_tol_m: float, rotation_tol_rad: float, length_scale_m: float, singular_threshold_m: float,
            respect_limits: bool) -> IKResult:
    T = robot.fk(Q)
    e = pose_error(T_target, T, 1.0)
    pos, rot = np.linalg.norm(e[:, 3:], axis=1), np.linalg.norm(e[:, :3], axis=1)
    converged = (pos <= position_tol_m) & (rot <= rotation_tol_rad)
    sigma_min = _sigma_min(robot, Q, length_scale_m)
    lim = robot.limits
    at_limit = np.any((Q <= lim[:, 0] + 1e-12) | (Q >= lim[:, 1] - 1e-12), axis=1) if respect_limits \
        else np.zeros(len(Q), bool)
    status = np.full(len(Q), STATUS_OK, dtype=object)
    status[converged & (sigma_min < singular_threshold_m)] = STATUS_SINGULAR
    status[~converged] = STATUS_UNREACHABLE
    status[~converged & (sigma_start < 10 * singular_threshold_m)] = STATUS_SINGULAR
    status[~converged & at_limit] = STATUS_LIMIT
    status = status.astype(str)
    if not np.all(status == STATUS_OK):
        log.info("IK on %s: %s", robot.name, {k: v for k, v in _counts(status).items() if v})
    return IKResult(q=Q, converged=converged, status=status, position_error_m=pos, rotation_error_rad=rot,
                    iterations=iterations, sigma_min_m=sigma_min)


def _counts(status: np.ndarray) -> dict[str, int]:
    return {s: int(np.sum(status == s)) for s in STATUSES}


# ---- compensation --------------------------------------------------------------------------------------

def _same_joints(nominal: Robot, calibrated: Robot) -> None:
    if nominal.n_joints != calibrated.n_joints:
        raise InputError(f"nominal robot {nominal.name!r} has {nominal.n_joints} joints, calibrated robot "
                         f"{calibrated.name!r} has {calibrated.n_joints}: they must describe the same arm")


def compensate_joints(nominal: Robot, calibrated: Robot, Q_nominal: np.ndarray, **ik_options: float) -> IKResult:
    """Corrected commands for nominal joint commands.

    ``Q_nominal`` (m, n) are what the controller's nominal model uses for the poses it wants
    (``T_desired = nominal.fk(Q_nominal)``); the answer's ``q`` makes the *calibrated* model reach those
    poses, found by :func:`solve_ik` started from ``Q_nominal``.
    """
    _same_joints(nominal, calibrated)
    Q = np.atleast_2d(np.asarray(Q_nominal, dtype=float))
    with np.errstate(over="ignore", invalid="ignore"):   # huge commands: non-finite targets, refused by solve_ik
        T = nominal.fk(Q)
    return solve_ik(calibrated, T, Q, **ik_options)


def compensate_poses(nominal: Robot, calibrated: Robot, T_desired: np.ndarray, Q_seed: np.ndarray,
                     **ik_options: float) -> tuple[IKResult, IKResult]:
    """Corrected commands for desired tool poses: (nominal IK from ``Q_seed``, calibrated IK from it).

    The first result is the nominal model's solution (what the controller would command on its own, the
    branch chosen by ``Q_seed``); the second is the command to send, with its own per-row status.
    """
    _same_joints(nominal, calibrated)
    nom = solve_ik(nominal, T_desired, Q_seed, **ik_options)
    return nom, solve_ik(calibrated, T_desired, nom.q, **ik_options)


def predict_poses(calibrated: Robot, Q_nominal: np.ndarray) -> np.ndarray:
    """Forward direction: the predicted real ``T_base_tool`` (m, 4, 4) of commands ``Q_nominal`` (m, n)."""
    return calibrated.fk(np.atleast_2d(np.asarray(Q_nominal, dtype=float)))
