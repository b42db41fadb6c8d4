"""The information each candidate configuration carries about the calibration, as a rank-6 factor.

Every corner of an image depends on the unknowns only through the pose of the tool, perturbed in the base
frame: ``T_base_tool -> exp(y) · T_base_tool`` (y = [ω, v], 6 numbers). So one image's corners give a 6x6
information Λ on y (whitened by the corner noise); eliminating the joint-reading error (y_q = J_s(q) δq,
encoder noise σ_q) gives ``Λ̃ = (Λ⁻¹ + σ_q² J_s J_sᵀ)⁻¹`` — the joint-value Schur complement of the graph. The
parameters enter y linearly::

    y = J_model(q) δθ_model − Ad(X_base_side) δ_base + Ad(T_base_tool(q) X_tool_side) δ_tool

(GTSAM right perturbations of the two hand-eye poses; eye-to-hand and eye-in-hand alike), so the information
of configuration i on θ = [θ_model, δ_base, δ_tool] is ``B_iᵀ B_i`` with ``B_i = F_i G_i`` (6 x P),
``F_iᵀ F_i = Λ̃_i``. This is exactly the graph's information for these blocks with the marker map held at its
nominal value (a test checks it against the reprojection factor's Jacobians); the marker map is added for the
chosen set only (:func:`fgcal.plan.predict.graph_covariance`).

Error models: ``poe`` (the graph's: 6 free twist numbers per joint, home pose fixed, its twist prior) and every
model of :mod:`fgcal.kinematics.error_model` (``frames``, ``offsets``, ``dh``, ``+compliance``, ``+gains``) with
its parameter Jacobian and prior. Gauge directions (a base redefinition; the first / last joint offset against
a free hand-eye) are removed by working on the slice orthogonal to them, as the graph's gauge factor does.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fgcal.errors import InputError
from fgcal.factors.gauge import gauge_directions
from fgcal.factors.projection import intrinsics_vector, project
from fgcal.kinematics.chain import identification_jacobian, prefix_products
from fgcal.kinematics.error_model import MODEL_KINDS, ErrorModel
from fgcal.kinematics.lie import adjoint, inv_se3, skew
from fgcal.kinematics.setup import Setup
from fgcal.plan.cell import PlanCell
from fgcal.solvers.camera.graph import GraphOptions

#: prior std of the hand-eye poses in the planning information [rad, m] (rough placement, weak)
HAND_EYE_PRIOR_SIGMA = (0.5, 0.5)


@dataclass(frozen=True)
class ParameterModel:
    """An error model as the planner needs it.

    Attributes:
        name: ``"poe"``, ``"offsets"``, ``"dh"``, ...; names: its parameter names.
        prior_sigma: (p,) prior std of each parameter (for ``poe`` the graph's twist prior).
        jacobian: ``f(Q) -> (m, 6, p)`` pose error y (space frame) per parameter at configurations Q.
        gauge: (p + 12, k) directions of θ = [model, base-side pose, tool-side pose] that change no
            measurement (a base redefinition, the first / last joint offset against a free hand-eye), or None.
    """

    name: str
    names: list[str]
    prior_sigma: np.ndarray
    jacobian: Callable[[np.ndarray], np.ndarray]
    gauge: np.ndarray | None


def _poe_model(cell: PlanCell, em: ErrorModel) -> ParameterModel:
    """The joint graph's model of a free-twist ``em`` (``poe``): the twists (home fixed), the graph's twist prior and
    gauge directions."""
    r = cell.robot
    tw = r.twists
    g = GraphOptions()
    sig = np.tile([g.twist_prior_sigma] * 3 + [g.twist_prior_sigma_v_m or g.twist_prior_sigma] * 3, r.n_joints)
    names = [f"{j}.{c}" for j in r.joint_names for c in ("wx", "wy", "wz", "vx", "vy", "vz")]
    N = gauge_directions(tw, r.T_home, cell.X_base_side, cell.X_tool_side)

    def jac(Q: np.ndarray) -> np.ndarray:   # at the effective joints: a robot's compliance bends the chain
        Qe = r.effective_joints(Q)
        return identification_jacobian(tw, None, Qe, prefix_products(tw, Qe))

    return ParameterModel(em.name, names, sig, jac, N)


def _error_model(cell: PlanCell, em: ErrorModel) -> ParameterModel:
    """A model of :mod:`fgcal.kinematics.error_model` with one δ (``frames``, ``offsets``, ``dh``, ``+compliance``,
    ...)."""
    r = cell.robot
    zero = em.zero()
    G = em.gauge(r, zero, base_free=True, tool_free=True)
    N = None
    if G.count:
        # T(δ + ε dδ) = Exp(ε a) T Exp(ε b) is cancelled by δ_base = Ad(X_b⁻¹) a, δ_tool = −Ad(X_t⁻¹) b
        N = np.vstack([G.delta, adjoint(inv_se3(cell.X_base_side)) @ G.base,
                       -adjoint(inv_se3(cell.X_tool_side)) @ G.tool])
    return ParameterModel(em.name, em.parameter_names(r), em.prior_sigmas(r), lambda Q: em.jacobian(r, zero, Q), N)


def parameter_model(cell: PlanCell, name: str) -> ParameterModel:
    """The :class:`ParameterModel` called ``name`` for the cell's robot (``poe``: the joint graph's; other names:
    :class:`fgcal.kinematics.error_model.ErrorModel`, e.g. ``dh``, ``offsets``, ``dh+compliance``)."""
    try:
        em = ErrorModel.from_name(name, cell.robot)
        return _poe_model(cell, em) if em.free_twists else _error_model(cell, em)
    except InputError as exc:
        raise InputError(f"model {name!r}: {exc} (known: poe, {', '.join(MODEL_KINDS)}, with +compliance / +gains)"
                         ) from None


def hand_eye_names(setup: Setup) -> list[str]:
    comps = ("rx_rad", "ry_rad", "rz_rad", "x_m", "y_m", "z_m")
    return [f"{n}.{c}" for n in setup.hand_eye_names for c in comps]


def pose_information(cell: PlanCell, Q: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """(m, 6, 6) information on the space-frame tool-pose error y of each configuration, joint noise folded in."""
    mm = cell.marker_map
    ids = mm.ids
    m = len(Q)
    T_fk = cell.robot.fk(Q)
    corners_t = mm.corners_target(ids)                                           # (k, P, 3)
    if cell.setup.camera_on_tool:
        T_bt = np.broadcast_to(cell.X_base_side, (m, 4, 4))
        T_cb = np.linalg.inv(T_fk @ cell.X_tool_side)
        sign = -1.0
    else:
        T_bt = T_fk @ cell.X_tool_side                                           # base <- target
        T_cb = np.broadcast_to(np.linalg.inv(cell.X_base_side), (m, 4, 4))
        sign = 1.0
    P = corners_t.shape[1]                                                       # points per feature
    mi, ki = np.nonzero(visible)
    p_base = (np.einsum("nij,ncj->nci", T_bt[mi, :3, :3], corners_t[ki]) + T_bt[mi, None, :3, 3]).reshape(-1, 3)
    cfg = np.repeat(mi, P)
    R_cb = T_cb[cfg, :3, :3]
    p_cam = np.einsum("nij,nj->ni", R_cb, p_base) + T_cb[cfg, :3, 3]
    uv, uv_D_p, _ = project(p_cam, intrinsics_vector(cell.camera), jacobians=True,   # (K, 2), (K, 2, 3)
                            model=cell.camera.model)
    sigma = np.repeat(cell.corner_sigmas(uv.reshape(-1, P, 2)), P)                  # (K,) [px]
    A = np.empty((len(p_base), 3, 6))
    A[:, :, :3] = -skew(p_base)
    A[:, :, 3:] = np.eye(3)
    J = sign * (uv_D_p @ R_cb @ A) / sigma[:, None, None]                           # (K, 2, 6)
    info = np.zeros((m, 6, 6))
    s_scale = cell.marker_scale_sigmas(uv.reshape(-1, P, 2)) if len(mi) else None
    if s_scale is None:
        np.add.at(info, cfg, np.einsum("kri,krj->kij", J, J))
    else:   # corner covariance σ²I + σ_s² r rᵀ per marker (r: corners from its centre): Sherman–Morrison
        Jm = J.reshape(len(mi), 2 * P, 6)
        uvm = uv.reshape(-1, P, 2)
        w = ((uvm - uvm.mean(axis=1, keepdims=True)).reshape(len(mi), 2 * P)
             * (s_scale / sigma[::P])[:, None])                                  # whitened scale direction
        g = np.einsum("nr,nri->ni", w, Jm)
        per = np.einsum("nri,nrj->nij", Jm, Jm) - g[:, :, None] * g[:, None, :] / (1 + np.sum(w * w, 1))[:, None, None]
        np.add.at(info, mi, per)
    Js = cell.robot.space_jacobian(Q)                                             # (m, 6, n)
    LJ = info @ Js
    S = np.eye(Js.shape[2]) / cell.joint_sigma_rad ** 2 + np.swapaxes(Js, 1, 2) @ LJ
    return info - LJ @ np.linalg.solve(S, np.swapaxes(LJ, 1, 2))


def parameter_jacobian(cell: PlanCell, model: ParameterModel, Q: np.ndarray) -> np.ndarray:
    """(m, 6, P) G: y per parameter θ = [model, base-side pose, tool-side pose] (module docstring)."""
    m = len(Q)
    T_fk = cell.robot.fk(Q)
    G_b = np.broadcast_to(-adjoint(cell.X_base_side), (m, 6, 6))
    G_t = adjoint(T_fk @ cell.X_tool_side)
    return np.concatenate([model.jacobian(Q), G_b, G_t], axis=2)


def information_factors(cell: PlanCell, model: ParameterModel, Q: np.ndarray, visible: np.ndarray,
                        chunk: int = 2048) -> np.ndarray:
    """(m, 6, P) B with ``Bᵀ B`` the information of each configuration on θ (full coordinates)."""
    out = []
    for s in range(0, len(Q), chunk):
        q, v = Q[s: s + chunk], visible[s: s + chunk]
        lam = pose_information(cell, q, v)
        w, V = np.linalg.eigh((lam + np.swapaxes(lam, 1, 2)) / 2)
        F = np.sqrt(np.clip(w, 0, None))[:, :, None] * np.swapaxes(V, 1, 2)
        out.append(F @ parameter_jacobian(cell, model, q))
    return np.concatenate(out) if out else np.zeros((0, 6, len(model.names) + 12))


@dataclass(frozen=True)
class DesignSpace:
    """Gauge-free coordinates z of θ = U z and the prior information there.

    Attributes:
        names: parameter names of θ (model, then base-side and tool-side pose components).
        U: (P, r) orthonormal basis of the slice orthogonal to the gauge directions (identity without gauge).
        prior: (r, r) prior information in z. n_model: number of model parameters (first columns of θ).
        prior_sigma: (P,) prior std of each entry of θ [rad, m, or the model's unit].
    """

    names: list[str]
    U: np.ndarray
    prior: np.ndarray
    n_model: int
    prior_sigma: np.ndarray

    def reduce(self, B: np.ndarray) -> np.ndarray:
        return B @ self.U


def design_space(cell: PlanCell, model: ParameterModel) -> DesignSpace:
    """The :class:`DesignSpace` of a model in a cell (priors: the model's, and a weak hand-eye prior)."""
    p = len(model.names)
    sig = np.concatenate([model.prior_sigma, np.tile(np.repeat(HAND_EYE_PRIOR_SIGMA, 3), 2)])
    P = p + 12
    if model.gauge is not None and model.gauge.shape[1]:
        N, _ = np.linalg.qr(model.gauge)
        k = np.linalg.matrix_rank(N)
        Qf, _ = np.linalg.qr(np.column_stack([N[:, :k], np.eye(P)]))
        U = Qf[:, k:P]
    else:
        U = np.eye(P)
    prior = U.T @ np.diag(1.0 / sig ** 2) @ U
    return DesignSpace([*model.names, *hand_eye_names(cell.setup)], U, prior, p, sig)
