"""The predicted validation error: what :func:`fgcal.solvers.camera.evaluate.tool_pose_errors` will measure, from a
parameter covariance — one definition for ``fgcal plan`` (before the data: the Cramér–Rao bound of the planned
poses) and ``fgcal solve`` (after: the solve's own covariance).

The tool pose predicted from the calibrated model at validation readings is compared with the truth after a rigid
base / tool registration fitted on the calibration configurations. To first order the error at validation
configuration v is ``E_v δθ + P_v J_s(q_v) δq`` with ``E_v = P_v (J_v − R_v K J_cal)`` — J the model Jacobian
(space-frame pose error per model parameter), R = [I, Ad(T(q))] the registration's base / tool directions, K its
least-squares fit on the calibration configurations, P_v the tool-origin position rows — so with δθ ~ N(0, Σ) and
encoder noise σ_q its mean norm is computed exactly per configuration (a fixed set of normal samples, no randomness
between calls). The hand-eye and the marker map enter through Σ only (the registration removes what they share
with the base and tool frames), so this is the registered validation ΔP mean, not the camera-frame 1σ.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fgcal.kinematics.lie import adjoint, skew
from fgcal.kinematics.robot import Robot

_Z = np.random.default_rng(12345).normal(size=(3, 512))   # fixed normal samples for the mean norm

#: what both predictions are: the same words in plan.yaml, calibration.yaml and every report
QUANTITY = ("predicted validation tool-position error (mean ΔP at the validation configurations after the "
            "base / tool registration, as the validation metric)")


def _pose_rows(T: np.ndarray) -> np.ndarray:
    """(m, 6, 6) maps a space-frame pose error y to [rotation; tool-origin position] errors."""
    out = np.zeros((len(T), 6, 6))
    out[:, :3, :3] = np.eye(3)
    out[:, 3:, :3] = -skew(T[:, :3, 3])
    out[:, 3:, 3:] = np.eye(3)
    return out


def validation_error_maps(robot: Robot, jacobian: Callable[[np.ndarray], np.ndarray], Q_cal: np.ndarray,
                          Q_val: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(E (V, 3, p), N (V, 3, n)): validation tool-position error [m] per model parameter (registration on the
    calibration readings ``Q_cal`` removed) and per validation joint-reading error [rad].

    ``jacobian(Q) -> (m, 6, p)``: the space-frame pose error y = [ω, v] of ``T_base_tool`` per model parameter."""
    T_c, T_v = robot.fk(Q_cal), robot.fk(Q_val)
    Pc, Pv = _pose_rows(T_c), _pose_rows(T_v)
    Rc = Pc @ np.concatenate([np.broadcast_to(np.eye(6), (len(T_c), 6, 6)), adjoint(T_c)], axis=2)
    Rv = np.concatenate([np.broadcast_to(np.eye(6), (len(T_v), 6, 6)), adjoint(T_v)], axis=2)
    Jc = Pc @ jacobian(Q_cal)
    K = np.linalg.pinv(Rc.reshape(-1, 12), rcond=1e-10) @ Jc.reshape(6 * len(Jc), Jc.shape[2])   # (12, p)
    E6 = jacobian(Q_val) - Rv @ K
    E = (Pv @ E6)[:, 3:]
    Nq = (Pv @ robot.space_jacobian(Q_val))[:, 3:]
    return E, Nq


def error_norms_mm(E: np.ndarray, Nq: np.ndarray, cov_model: np.ndarray, joint_sigma_rad: float) -> np.ndarray:
    """(V,) expected validation tool-position error norm [mm] per configuration for model covariance ``cov_model``."""
    S = E @ cov_model @ np.swapaxes(E, 1, 2) + joint_sigma_rad ** 2 * (Nq @ np.swapaxes(Nq, 1, 2))
    w, V = np.linalg.eigh((S + np.swapaxes(S, 1, 2)) / 2)
    L = V * np.sqrt(np.clip(w, 0, None))[:, None, :]
    return 1e3 * np.linalg.norm(L @ _Z, axis=1).mean(axis=1)


def mean_error_mm(E: np.ndarray, Nq: np.ndarray, cov_model: np.ndarray, joint_sigma_rad: float) -> float:
    """Mean validation tool-position error [mm] (expected mean ΔP) for model covariance ``cov_model`` (p, p)."""
    return float(error_norms_mm(E, Nq, cov_model, joint_sigma_rad).mean())


def predicted_validation_error(robot: Robot, jacobian: Callable[[np.ndarray], np.ndarray], cov_model: np.ndarray,
                               Q_cal: np.ndarray, Q_val: np.ndarray, joint_sigma_rad: float) -> dict:
    """``{mean_mm, max_mm, per_pose_mm}``: the expected registered validation error (module docstring)."""
    E, Nq = validation_error_maps(robot, jacobian, Q_cal, Q_val)
    e = error_norms_mm(E, Nq, cov_model, joint_sigma_rad)
    return {"mean_mm": float(e.mean()), "max_mm": float(e.max()), "per_pose_mm": e.tolist()}
