"""The tracker cost's dense Levenberg–Marquardt from a given start (issue 18): the core of
:func:`fgcal.solvers.core.model_selection.fit_tracker` (the cross-validation's fits) and of the tracker graph's
dense warm start (:func:`fgcal.solvers.tracker.tracker.solve_tracker`), one implementation for both.

Public API::

    from fgcal.solvers.tracker.tracker_dense import dense_lm, linearise
    delta, Xb, Xt, iterations, cost, converged, lin = dense_lm(model, robot, Q, M, kind, w, loss, loss_k, prior_w,
                                                              delta0, Xb0, Xt0, 30, 1e-8)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgcal.factors.robust import robust_phases
from fgcal.factors.tracker import model_tracker_residual
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.lie import exp_se3
from fgcal.kinematics.robot import Robot
from fgcal.kinematics.setup import MeasurementType


@dataclass(frozen=True)
class Linearisation:
    """The tracker cost linearised at a fit: whitened, robustified residuals ``e`` (m d,) and their Jacobian
    ``A`` (m d, p + 12) w.r.t. δ and right perturbations of ``T_tracker_base``, ``T_tool_probe`` (measurement-major,
    ``d`` rows per measurement; the prior is not included); ``Jq``: (m, d, n) ∂e/∂(effective joint values) at the
    same point (the joint-harmonic scan's columns; None if not kept)."""

    e: np.ndarray
    A: np.ndarray
    d: int
    Jq: np.ndarray | None = None


def linearise(model: ErrorModel, robot: Robot, delta: np.ndarray, T_tracker_base: np.ndarray,
              T_tool_probe: np.ndarray, Q: np.ndarray, measured: np.ndarray, kind: MeasurementType,
              weights: np.ndarray, loss: str, loss_k: float) -> Linearisation:
    """:class:`Linearisation` of the tracker cost at (δ, the two frames) (:func:`model_tracker_residual`)."""
    e, J = model_tracker_residual(model, robot, delta, Q, T_tracker_base, T_tool_probe, measured, kind, weights,
                                  loss, loss_k, jacobians=True, joint_jacobian=False, effective_joint_jacobian=True)
    return Linearisation(e, np.concatenate([J["delta"], J["base"], J["probe"]], axis=1), len(weights), J["q_eff"])


def normal_equations(lin: Linearisation, prior_w: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(H, g) of the linearised cost with the prior ``prior_w`` (p,) on δ: H = AᵀA + diag(prior_w², 0), g = Aᵀe +
    (prior_w² δ, 0) — half the cost's Hessian and gradient."""
    H, g = lin.A.T @ lin.A, lin.A.T @ lin.e
    p = len(delta)
    if p:
        H[:p, :p] += np.diag(prior_w**2)
        g[:p] += prior_w**2 * delta
    return H, g


def dense_lm(model: ErrorModel, robot: Robot, Q: np.ndarray, M: np.ndarray, kind: MeasurementType, w: np.ndarray,
             loss: str, loss_k: float, prior_w: np.ndarray, delta: np.ndarray, Xb: np.ndarray, Xt: np.ndarray,
             max_iterations: int, relative_tolerance: float, first: Linearisation | None = None, near: bool = False
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, float, bool, Linearisation | None]:
    """Dense LM on the tracker cost (whitening ``w``, robust ``loss``, the prior weights ``prior_w`` (p,) on δ) from
    (``delta``, ``Xb``, ``Xt``) on checked rows ``Q``, ``M``; the stopping rules, robust phases, ``first`` and ``near``
    of :func:`~fgcal.solvers.core.model_selection.fit_tracker`. Returns (δ, both frames, iterations, cost,
    converged, the linearisation at the solution or None)."""
    p = model.n_params

    def total(e: np.ndarray, d: np.ndarray) -> float:     # the cost of residuals e at δ = d, the prior included
        return float(e @ e + np.sum((prior_w * d) ** 2))

    def start() -> tuple:   # a phase's state: δ, both frames, the cost there and the cost linearised there (or None)
        if first is not None:
            return delta, Xb, Xt, total(first.e, delta), first
        if near:            # the gradient-exact Jacobian from the start: linearised there at once
            lin = linearise(model, robot, delta, Xb, Xt, Q, M, kind, w, loss, loss_k)
            return delta, Xb, Xt, total(lin.e, delta), lin
        e, _ = model_tracker_residual(model, robot, delta, Q, Xb, Xt, M, kind, w, loss, loss_k)
        return delta, Xb, Xt, total(e, delta), None

    def damped_gn(delta, Xb, Xt, cost, lin, n, relative_tolerance=relative_tolerance):  # noqa: ANN001, ANN202
        lam, converged, iterations = 1e-4, False, 0
        for _ in range(int(n)):
            iterations += 1
            if lin is None:
                lin = linearise(model, robot, delta, Xb, Xt, Q, M, kind, w, loss, loss_k)
            H, g = normal_equations(lin, prior_w, delta)
            dscale = np.sqrt(np.maximum(np.diag(H), 1e-12 * max(np.diag(H).max(), 1e-300)))
            gn = -np.linalg.lstsq(H, g, rcond=1e-14)[0]
            if -(g @ gn) <= relative_tolerance * cost:     # the quadratic model can gain no more: at the minimum
                converged = True
                break
            while True:
                dx = -np.linalg.lstsq(H + lam * np.diag(dscale**2), g, rcond=1e-14)[0]
                if -(2 * g @ dx + dx @ H @ dx) <= relative_tolerance * cost:
                    c = np.inf     # a step this damped cannot gain anything (Huber's reweighting is not exact)
                    break
                d_n = delta + dx[:p]
                b_n, t_n = Xb @ exp_se3(dx[p: p + 6]), Xt @ exp_se3(dx[p + 6:])
                # linearised at the trial point (its residuals give the cost): nearly every step is accepted, and
                # the next iteration linearises there (a rejected step costs one Jacobian in vain)
                trial = linearise(model, robot, d_n, b_n, t_n, Q, M, kind, w, loss, loss_k)
                c = total(trial.e, d_n)
                if c <= cost:
                    lam = max(lam / 10, 1e-12)
                    break
                lam *= 10
                if lam > 1e8:
                    break
            if c > cost:   # no step decreases the cost: at the minimum
                converged = True
                break
            rel = (cost - c) / max(cost, 1e-300)
            delta, Xb, Xt, cost, lin = d_n, b_n, t_n, c, trial
            if rel < relative_tolerance:
                converged = True
                break
        return delta, Xb, Xt, cost, lin, converged, iterations

    # from a far start two phases (fgcal.factors.robust): the reweighted Jacobian, then the gradient-exact one (from
    # the first phase's end, its reweighted linearisation not handed on)
    phases = robust_phases(start, lambda st, n, tol: damped_gn(*st, n, tol), lambda out: (*out[:4], None),
                           lambda out: (out[6], out[5]), max_iterations, relative_tolerance,
                           near=near or first is not None)
    ran = phases.outcomes()
    delta, Xb, Xt, cost, lin, converged, _ = ran[-1]
    return delta, Xb, Xt, sum(out[6] for out in ran), cost, converged, lin if phases.second is not None else None


__all__ = ["Linearisation", "dense_lm", "linearise", "normal_equations"]
