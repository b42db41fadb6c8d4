"""Levenberg–Marquardt iterated one step at a time, with the convergence checks every fgcal graph needs.

GTSAM's optimizer is driven with ``iterate()`` so that every iteration's cost is recorded (and shown as
progress), and its silent failure modes (docs/pitfalls.md: Cholesky refusing a poorly conditioned system
and LM then returning the initial values) become explicit statuses: ``converged`` (relative decrease below
the tolerance), ``max_iterations``, ``no_decrease``, ``diverged`` or ``linear_solve_failed`` (Cholesky is
retried with multifrontal QR first).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gtsam
import numpy as np

from fgcal.records.result import Iteration


def levenberg_marquardt(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, max_iterations: int,
                        relative_tolerance: float, lambda_initial: float = 1e-7,
                        progress: Callable[[int, float], None] | None = None
                        ) -> tuple[gtsam.Values, list[Iteration], str, str]:
    """Minimise ``graph`` from ``values``; returns (values, history, status, message).

    The history's cost is GTSAM's ``graph.error``: ½ Σ ‖whitened (robust-weighted) residual‖² [-].
    """
    def record(iteration: int, cost: float, **info: Any) -> Iteration:
        return Iteration(iteration, cost, "whitened cost", "-", info)

    history = [record(0, float(graph.error(values)))]
    cost0 = history[0].cost
    for solver in ("MULTIFRONTAL_CHOLESKY", "MULTIFRONTAL_QR"):
        params = gtsam.LevenbergMarquardtParams()
        params.setDiagonalDamping(True)
        params.setlambdaInitial(lambda_initial)
        params.setLinearSolverType(solver)
        params.setRelativeErrorTol(relative_tolerance)
        params.setAbsoluteErrorTol(0.0)
        params.setMaxIterations(int(max_iterations))
        opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
        status, message = "max_iterations", f"hit the iteration limit ({max_iterations})"
        try:
            prev = cost0
            for it in range(1, int(max_iterations) + 1):
                opt.iterate()
                cost = float(opt.error())
                history.append(record(it, cost, **{"lambda": float(opt.lambda_()), "solver": solver}))
                if progress is not None:
                    progress(it, cost)
                if not np.isfinite(cost):
                    status, message = "diverged", "the cost became non-finite"
                    break
                if prev - cost <= relative_tolerance * max(prev, 1e-300):
                    status, message = "converged", f"relative cost decrease below {relative_tolerance:g}"
                    break
                prev = cost
        except RuntimeError as exc:   # gtsam's IndeterminantLinearSystemException and friends
            if solver == "MULTIFRONTAL_CHOLESKY":
                history.append(record(len(history), float("nan"), event=f"{solver} failed: {exc}"))
                continue
            return values, history, "linear_solve_failed", f"the linear solve failed: {str(exc).splitlines()[0]}"
        result = opt.values()
        final = float(graph.error(result))
        if status == "converged" and len(history) <= 2 and final >= cost0 * (1 - 1e-12) and cost0 > 1e-18:
            # LM could not decrease the cost at all: either already optimal (gradient ~ 0) or stuck
            status, message = "no_decrease", "LM could not decrease the cost from the initial values"
        return result, history, status, message
    return values, history, "linear_solve_failed", "the linear solve failed with Cholesky and QR"
