"""The staged least squares with a chosen error model (an option of :func:`fgcal.identify`).

The paper's :func:`fgcal.solvers.core.identify.identify` fits He et al.'s free POE (6n + 6 numbers) and stays the
default. ``identify(..., model="dh+compliance")`` comes here: the same cost ``Σ‖log(T_a T_n⁻¹)‖²`` (eq. 10,
mixed rad / m as in the paper) over the parameters δ of a :class:`fgcal.kinematics.error_model.ErrorModel`
with the home pose estimated (``estimate_home=True``: the staged poses are base-frame tool poses, there is no
other tool-side transform), minimised by Levenberg–Marquardt on the identifiable subspace (the model's gauge,
e.g. the last joint's offset against the home pose, is left out by the SVD, as in the paper's step).
"""

from __future__ import annotations

import numpy as np

from fgcal.errors import InputError, SolveError
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.robot import Robot, pose_cost_rounding, pose_error_space
from fgcal.metrics import summarize_errors
from fgcal.records.identifiability import DEFAULT_RCOND, analyse, solve_identifiable


def identify_with_model(robot: Robot, Q: np.ndarray, T_a: np.ndarray, model: str, result_types: tuple, *,
                        max_iterations: int = 20, tol: float = 1e-12, rcond: float = DEFAULT_RCOND,
                        validation: tuple[np.ndarray, np.ndarray] | None = None, callback=None):
    """Identify the parameters of error model ``model`` (a name, e.g. ``"dh+compliance"``) from tool poses.

    Arguments and result as :func:`fgcal.solvers.core.identify.identify` (``parameters`` are the model's δ; the
    returned robot is ``model.apply(robot, δ)``, with its compliance when the model has one);
    ``result_types`` = (IdentificationResult, IterationRecord) of :mod:`fgcal.solvers.core.identify`, passed in so
    that this module does not import it back (identify dispatches here).
    """
    IdentificationResult, IterationRecord = result_types  # noqa: N806 - classes
    em = ErrorModel.from_name(model, robot, estimate_home=True)
    if max_iterations < 1:
        raise InputError(f"max_iterations must be >= 1, got {max_iterations}")
    if 6 * len(Q) < em.n_params:
        raise SolveError(f"identify({em.name}): {len(Q)} poses give {6 * len(Q)} equations for {em.n_params} "
                         "parameters")
    names = em.parameter_names(robot)

    def cost_of(d):
        y = pose_error_space(T_a, em.fk(robot, d, Q)).reshape(-1)
        return float(y @ y), y

    def record(d, it, step, rank, cost, lam=0.0):
        rob = em.apply(robot, d, checked=False)
        val = None if validation is None else summarize_errors(validation[1], rob.fk(validation[0]))
        rec = IterationRecord(it, summarize_errors(T_a, rob.fk(Q)), val, step, rank, cost, 1.0, lam)
        if callback is not None:
            callback(rec)
        return rec

    d = em.zero()
    cost, y = cost_of(d)
    history, status, lam = [record(d, 0, 0.0, 0, cost)], "max_iterations", 0.0
    ident = None
    for it in range(1, int(max_iterations) + 1):
        J = em.jacobian(robot, d, Q).reshape(len(y), -1)
        while True:
            A = J if lam == 0 else np.concatenate([J, np.sqrt(lam) * np.diag(np.linalg.norm(J, axis=0))])
            b = y if lam == 0 else np.concatenate([y, np.zeros(em.n_params)])
            step = solve_identifiable(A, b, rcond, names)
            c, y_n = cost_of(d + step.x)
            lower = c < cost - pose_cost_rounding(cost, T_a)    # a decrease beyond rounding
            if lower or lam > 1e6:
                break
            lam = max(lam * 10, 1e-8)
        if not lower:
            status = "converged"    # no damped step lowers the cost: a minimum
            break
        rel = (cost - c) / max(cost, 1e-300)
        d, cost, y = d + step.x, c, y_n
        ident = step.identifiability
        history.append(record(d, it, float(np.linalg.norm(step.x)), ident.rank, cost, lam))
        lam = lam / 10 if lam > 1e-7 else 0.0
        if rel < tol or np.linalg.norm(step.x) < tol * (1 + np.linalg.norm(d)):
            status = "converged"
            break
    if ident is None:
        ident = analyse(em.jacobian(robot, d, Q).reshape(len(y), -1), rcond, names)
    calibrated = em.apply(robot, d)
    return IdentificationResult(robot=calibrated, converged=status == "converged", status=status, history=history,
                                identifiability=ident, parameters_initial=em.zero(), parameters=d)


__all__ = ["identify_with_model"]
