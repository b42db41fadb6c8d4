"""Joint-angle-periodic errors: ``Δq_j(q) = Σ_k (a_jk sin(k q_j) + b_jk cos(k q_j))`` [rad], harmonics k = 1..K.

Gear run-out and a ring encoder mounted off-centre make a joint's true angle differ from its reading by a periodic
function of that reading (one cycle per revolution for an eccentric encoder, two for an elliptic one). The
coefficients are an (n, K, 2) array ``C[j, k-1] = (a_jk, b_jk)`` of sine and cosine amplitudes [rad], linear in
the error, so a solver estimates them as plain linear parameters. One implementation for every user: the robot
(:meth:`fgcal.kinematics.robot.Robot.effective_joints`), the error model's ``+periodic`` term
(:mod:`fgcal.kinematics.error_model`) and the simulator's ``joint_periodic`` effect (:mod:`fgcal.sim.effects`,
amplitude / phase: ``A sin(k q + φ) = A cos φ sin(k q) + A sin φ cos(k q)``).
"""

from __future__ import annotations

import numpy as np

from fgcal.errors import InputError


def periodic_basis(q: np.ndarray, harmonics: int | tuple[int, ...]) -> np.ndarray:
    """(..., K, 2) ``[sin(k q), cos(k q)]`` for k = 1..K (``harmonics`` an int K) or for the listed harmonic numbers
    (a tuple, e.g. ``(21,)``) of joint values ``q`` (...) [rad]."""
    ks = np.arange(1, int(harmonics) + 1) if np.ndim(harmonics) == 0 else np.asarray(harmonics, float)
    kq = np.asarray(q, float)[..., None] * ks
    return np.stack([np.sin(kq), np.cos(kq)], axis=-1)


def periodic_error(coefficients: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """(m, n) ``Δq`` [rad] of the (n, K, 2) coefficients at joint readings Q (m, n)."""
    C = np.asarray(coefficients, float)
    return np.einsum("mnkc,nkc->mn", periodic_basis(Q, C.shape[1]), C)


def periodic_rate(coefficients: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """(m, n) ``∂Δq_j/∂q_j`` = Σ_k k (a_jk cos(k q_j) − b_jk sin(k q_j)) at joint readings Q (m, n)."""
    C = np.asarray(coefficients, float)
    B = periodic_basis(Q, C.shape[1])
    k = np.arange(1, C.shape[1] + 1)
    return np.einsum("mnk,nk->mn", B[..., 1] * k, C[..., 0]) - np.einsum("mnk,nk->mn", B[..., 0] * k, C[..., 1])


def check_coefficients(value: np.ndarray, n_joints: int, where: str) -> np.ndarray:
    """The coefficients as a read-only (n, K, 2) float array (K >= 1, finite), or an InputError naming ``where``."""
    C = np.asarray(value, dtype=float)
    if C.ndim != 3 or C.shape[0] != n_joints or C.shape[1] < 1 or C.shape[2] != 2 or not np.all(np.isfinite(C)):
        raise InputError(f"{where}: periodic joint errors must be finite numbers of shape ({n_joints}, K >= 1, 2) "
                         f"(sine, cosine amplitude [rad] per joint and harmonic), got shape {C.shape}")
    C = C.copy()
    C.setflags(write=False)
    return C


def padded(coefficients: np.ndarray | None, n_joints: int, harmonics: int) -> np.ndarray:
    """(n, max(K, harmonics), 2) copy of ``coefficients`` (None: zeros), zero-padded to at least ``harmonics``."""
    if coefficients is None:
        return np.zeros((n_joints, int(harmonics), 2))
    C = np.asarray(coefficients, float)
    out = np.zeros((n_joints, max(C.shape[1], int(harmonics)), 2))
    out[:, : C.shape[1]] = C
    return out


__all__ = ["check_coefficients", "padded", "periodic_basis", "periodic_error", "periodic_rate"]
