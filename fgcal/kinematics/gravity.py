"""Gravity torques of a serial robot from a mass model, and their joint-space Jacobian.

Used by the gravity-compliance term of :mod:`fgcal.kinematics.error_model`: the effective joint angle is
``q_eff = q + c ⊙ τ(q)`` with ``c_j`` [rad/Nm] and ``τ(q)`` [Nm] the torque gravity exerts on each joint.

The mass model carries its own reference kinematics (the nominal twists and home pose that move the links),
so τ does not change while the geometry is being calibrated, and a calibrated robot file reproduces it
exactly. Link i is the body moved by joints 1..i; its centre of mass (COM) is given in the base frame at
q = 0 and moves as ``c_i(q) = P_i(q) c_i(0)`` with ``P_i = exp(ξ_1 q_1) ··· exp(ξ_i q_i)``. The payload (tool +
probe / target) rides on the last link, its COM given in the tool frame.

With ``J_j = [ω_j, v_j]`` the space-Jacobian column of joint j, ``∂c_i/∂q_j = ω_j × c_i + v_j`` (j <= i), so

    τ_j(q) = Σ_{i>=j} m_i g·∂c_i/∂q_j = g·(ω_j × S_j) + M_j g·v_j,   S_j = Σ_{i>=j} m_i c_i,  M_j = Σ_{i>=j} m_i,

where g [m/s²] is the gravity vector in the base frame (default ``[0, 0, −9.80665]``). The Jacobian ∂τ/∂q uses
``∂J_j/∂q_k = ad(J_k) J_j`` (k < j) and ``∂S_j/∂q_k = ω_k × S_{max(j,k)} + M_{max(j,k)} v_k``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fgcal.errors import InputError
from fgcal.kinematics.chain import prefix_products, space_jacobian

STANDARD_GRAVITY = 9.80665  # [m/s²]


@dataclass(frozen=True)
class MassModel:
    """Masses and centres of mass of the links (and a payload) with the kinematics that move them.

    Attributes:
        masses_kg: (n,) link masses [kg], link i moved by joints 1..i.
        coms_home_m: (n, 3) link COMs in the base frame at q = 0 [m].
        twists: (n, 6) reference twists ``[ω, v]`` that move the links (the nominal kinematics).
        T_home: (4, 4) reference home pose ``T_base_tool(q = 0)`` (carries the payload COM).
        payload_mass_kg: payload mass [kg] (tool + probe / target), on the last link.
        payload_com_tool_m: (3,) payload COM in the tool frame [m].
        gravity_base: (3,) gravity vector in the base frame [m/s²].
        source: where the numbers come from.
    """

    masses_kg: np.ndarray
    coms_home_m: np.ndarray
    twists: np.ndarray
    T_home: np.ndarray
    payload_mass_kg: float = 0.0
    payload_com_tool_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gravity_base: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -STANDARD_GRAVITY]))
    source: str = ""

    def __post_init__(self) -> None:
        arrays = {"masses_kg": np.asarray(self.masses_kg, float), "coms_home_m": np.asarray(self.coms_home_m, float),
                  "twists": np.asarray(self.twists, float), "T_home": np.asarray(self.T_home, float),
                  "payload_com_tool_m": np.asarray(self.payload_com_tool_m, float),
                  "gravity_base": np.asarray(self.gravity_base, float)}
        n = arrays["masses_kg"].shape[0] if arrays["masses_kg"].ndim == 1 else -1
        want = {"masses_kg": (n,), "coms_home_m": (n, 3), "twists": (n, 6), "T_home": (4, 4),
                "payload_com_tool_m": (3,), "gravity_base": (3,)}
        for name, arr in arrays.items():
            if n < 1 or arr.shape != want[name]:
                raise InputError(f"mass model: {name} must have shape {want[name]}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise InputError(f"mass model: {name} has NaN or inf: {arr.tolist()}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        mp = float(self.payload_mass_kg)
        if np.any(arrays["masses_kg"] < 0) or not (np.isfinite(mp) and mp >= 0):
            raise InputError(f"mass model: masses must be >= 0 kg, got links {arrays['masses_kg'].tolist()}, "
                             f"payload {self.payload_mass_kg!r}")
        object.__setattr__(self, "payload_mass_kg", mp)

    @property
    def n_joints(self) -> int:
        return len(self.masses_kg)

    def with_payload(self, mass_kg: float, com_tool_m: np.ndarray) -> MassModel:
        """A copy with another payload (mass [kg], COM in the tool frame [m])."""
        from dataclasses import replace

        return replace(self, payload_mass_kg=float(mass_kg), payload_com_tool_m=np.asarray(com_tool_m, float))


def subtree_moments(mm: MassModel, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Space-Jacobian columns (m, n, 6), subtree first moments S (m, n, 3) [kg m] and masses M (n,) [kg] of everything
    beyond each joint (links + payload) at joint values Q (m, n): the gravity moment of the subtree about a point p is
    ``(S_j − M_j p) × g``."""
    P = prefix_products(mm.twists, Q)                                    # (m, n + 1, 4, 4)
    Js = np.swapaxes(space_jacobian(mm.twists, P), 1, 2)                 # (m, n, 6)
    c = (P[:, 1:, :3, :3] @ mm.coms_home_m[None, :, :, None])[..., 0] + P[:, 1:, :3, 3]  # (m, n, 3)
    first = mm.masses_kg[None, :, None] * c
    masses = mm.masses_kg.copy()
    if mm.payload_mass_kg > 0:
        Tt = P[:, -1] @ mm.T_home
        cp = (Tt[:, :3, :3] @ mm.payload_com_tool_m) + Tt[:, :3, 3]
        first[:, -1] += mm.payload_mass_kg * cp
        masses[-1] += mm.payload_mass_kg
    S = np.cumsum(first[:, ::-1], axis=1)[:, ::-1]                      # Σ_{i>=j}
    M = np.cumsum(masses[::-1])[::-1]
    return Js, S, M


def _check(mm: MassModel, Q: np.ndarray) -> tuple[np.ndarray, bool]:
    Q = np.asarray(Q, dtype=float)
    single = Q.ndim == 1
    Q = Q[None] if single else Q
    if Q.ndim != 2 or Q.shape[1] != mm.n_joints:
        raise InputError(f"gravity torque: expected joint values of shape ({mm.n_joints},) or "
                         f"(m, {mm.n_joints}), got {Q.shape}")
    return Q, single


def gravity_torque(mm: MassModel, Q: np.ndarray) -> np.ndarray:
    """Gravity torque on each joint [Nm]: q (n,) -> (n,); Q (m, n) -> (m, n)."""
    Q, single = _check(mm, Q)
    Js, S, M = subtree_moments(mm, Q)
    g = mm.gravity_base
    tau = np.einsum("k,mjk->mj", g, np.cross(Js[..., :3], S)) + M[None] * (Js[..., 3:] @ g)
    return tau[0] if single else tau


def gravity_torque_jacobian(mm: MassModel, Q: np.ndarray) -> np.ndarray:
    """∂τ/∂q [Nm/rad]: q (n,) -> (n, n); Q (m, n) -> (m, n, n) with ``[.., j, k] = ∂τ_j/∂q_k``."""
    Q, single = _check(mm, Q)
    Js, S, M = subtree_moments(mm, Q)
    g = mm.gravity_base
    m, n = Q.shape
    w, v = Js[..., :3], Js[..., 3:]
    D = np.zeros((m, n, n))
    for j in range(n):
        for k in range(n):
            hi = max(j, k)
            dS = np.cross(w[:, k], S[:, hi]) + M[hi] * v[:, k]          # (m, 3)
            val = np.cross(w[:, j], dS) @ g
            if k < j:   # the axis of joint j moves with joint k
                dw = np.cross(w[:, k], w[:, j])
                dv = np.cross(w[:, k], v[:, j]) + np.cross(v[:, k], w[:, j])
                val = val + np.cross(dw, S[:, j]) @ g + M[j] * (dv @ g)
            D[:, j, k] = val
    return D[0] if single else D


__all__ = ["MassModel", "STANDARD_GRAVITY", "gravity_torque", "gravity_torque_jacobian", "subtree_moments"]
