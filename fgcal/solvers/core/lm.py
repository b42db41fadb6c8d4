"""Levenberg–Marquardt iterated one step at a time, with the convergence checks every fgcal graph needs.

The iteration is GTSAM's ``LevenbergMarquardtOptimizer`` (4.3, the classic path: diagonal damping, a fixed lambda
factor of 10, COLAMD ordering of the graph computed once, multifrontal Cholesky or QR) driven from Python
(:class:`DampedLM`), so that every iteration's cost is recorded (and shown as progress) and — the reason it is not
GTSAM's own optimizer object — the graph is only ever linearised and evaluated at Python-owned ``Values``: GTSAM's
optimizer hands its internal copy to every ``CustomFactor`` callback, which pybind11 copies whole for each call
(~0.5 µs per variable per call, i.e. quadratic in the configurations when each has a joint variable: a
10,000-configuration solve took 50.2 s CPU with it, 26.7 s without, docs/speed.md section 6), while a Python-owned
``Values`` reaches the callback as the same object. Tested against GTSAM's optimizer (same iterates) in
tests/test_lm.py.

Silent failure modes (docs/pitfalls.md: Cholesky refusing a poorly conditioned system and LM then returning the
initial values) become explicit statuses: ``converged`` (relative decrease below the tolerance),
``max_iterations``, ``no_decrease``, ``diverged`` or ``linear_solve_failed`` (Cholesky is retried with
multifrontal QR first).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gtsam
import numpy as np

from fgcal.records.result import Iteration

#: GTSAM's LevenbergMarquardtParams defaults (4.3) that fgcal keeps: lambda factor, upper / lower bound, the
#: minimal model fidelity of an accepted step and the clamp of the Hessian diagonal used for damping
LAMBDA_FACTOR = 10.0
LAMBDA_UPPER_BOUND = 1e5
LAMBDA_LOWER_BOUND = 0.0
MIN_MODEL_FIDELITY = 1e-3
MIN_DIAGONAL, MAX_DIAGONAL = 1e-6, 1e32


def is_indeterminate(exc: RuntimeError) -> bool:
    """Whether ``exc`` is GTSAM's refusal of an indeterminate (or nearly so) linear system."""
    return "ndetermina" in str(exc)    # GTSAM's Indeterminate(Linear)SystemException, as pybind11 passes it on


class DampedLM:
    """GTSAM's Levenberg–Marquardt with diagonal damping, one :meth:`iterate` at a time, on Python-owned values.

    ``solver``: ``MULTIFRONTAL_CHOLESKY`` (GTSAM's EliminatePreferCholesky) or ``MULTIFRONTAL_QR``. Attributes
    after each :meth:`iterate`: ``values``, ``error`` (½ Σ ‖whitened residual‖²), ``lam`` (the damping) and
    ``trials`` (damped solves so far). ``error``: the graph's error at ``values`` if known (saves one evaluation).
    """

    def __init__(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, lambda_initial: float,
                 relative_tolerance: float, solver: str = "MULTIFRONTAL_CHOLESKY", error: float | None = None) -> None:
        if solver not in ("MULTIFRONTAL_CHOLESKY", "MULTIFRONTAL_QR"):
            raise ValueError(f"DampedLM: unknown solver {solver!r}")
        self.graph, self.values = graph, values
        self.error = float(graph.error(values)) if error is None else float(error)
        self.trials = 0
        self.lam = float(lambda_initial)
        self.relative_tolerance = float(relative_tolerance)
        self.qr = solver == "MULTIFRONTAL_QR"
        self.ordering = gtsam.Ordering.ColamdNonlinearFactorGraph(graph)
        zero = values.zeroVectors()
        self._dims = {int(k): int(zero.at(k).size) for k in values.keys()}
        self._columns: list[np.ndarray] | None = None   # per linear factor: its columns in the flat diagonal
        self._slices: dict[int, slice] = {}

    def _sqrt_hessian_diagonal(self, linear: gtsam.GaussianFactorGraph) -> dict[int, np.ndarray]:
        """√ of the clamped diagonal of the linearised system's Hessian per variable of its factors (GTSAM's
        ``hessianDiagonal``; the linearised factors are whitened)."""
        if self._columns is None or len(self._columns) != linear.size():
            start = dict(zip(self._dims, np.cumsum([0, *self._dims.values()])[:-1].tolist(), strict=True))
            factor_keys = [[int(k) for k in linear.at(i).keys()] for i in range(linear.size())]
            self._columns = [np.concatenate([np.arange(start[k], start[k] + self._dims[k]) for k in keys])
                             if keys else np.zeros(0, int) for keys in factor_keys]
            seen = {k for keys in factor_keys for k in keys}
            self._slices = {k: slice(start[k], start[k] + self._dims[k]) for k in self._dims if k in seen}
        diag = np.zeros(sum(self._dims.values()))
        for i, cols in enumerate(self._columns):
            A = linear.at(i).jacobian()[0]
            diag[cols] += np.einsum("ij,ij->j", A, A)
        diag = np.sqrt(np.clip(diag, MIN_DIAGONAL, MAX_DIAGONAL))
        return {k: diag[s] for k, s in self._slices.items()}

    def _damped(self, linear: gtsam.GaussianFactorGraph, sqrt_diag: dict[int, np.ndarray]
                ) -> gtsam.GaussianFactorGraph:
        damped = gtsam.GaussianFactorGraph()
        damped.push_back(linear)
        models: dict[int, Any] = {}
        for k, d in sqrt_diag.items():
            model = models.get(d.size)
            if model is None:
                model = models[d.size] = gtsam.noiseModel.Isotropic.Sigma(d.size, 1.0 / np.sqrt(self.lam))
            damped.push_back(gtsam.JacobianFactor(k, np.diag(d), np.zeros(d.size), model))
        return damped

    def iterate(self) -> None:
        """One outer iteration: linearise, then raise lambda until a step is accepted (or give up at the bound)."""
        linear = self.graph.linearize(self.values)
        sqrt_diag = self._sqrt_hessian_diagonal(linear)
        old_lin = float(linear.error(self.values.zeroVectors()))   # ½‖b‖²: the linearised cost at δ = 0
        while not self._try_lambda(linear, sqrt_diag, old_lin):
            pass

    def _try_lambda(self, linear: gtsam.GaussianFactorGraph, sqrt_diag: dict[int, np.ndarray], old_lin: float
                    ) -> bool:
        self.trials += 1
        damped = self._damped(linear, sqrt_diag)
        try:
            delta = damped.optimize(self.ordering, gtsam.EliminateQR) if self.qr else damped.optimize(self.ordering)
            solved = True
        except RuntimeError as exc:
            if not is_indeterminate(exc):
                raise
            solved = False
        success = stop = False
        if solved:
            lin_change = old_lin - float(linear.error(delta))
            if lin_change >= 0:
                new_values = self.values.retract(delta)
                new_error = float(self.graph.error(new_values))
                change = self.error - new_error
                if lin_change > np.finfo(float).eps * old_lin:
                    success = change / lin_change > MIN_MODEL_FIDELITY
                if abs(change) < self.relative_tolerance * self.error:
                    stop = True
        if success:
            self.values, self.error = new_values, new_error
            self.lam = max(LAMBDA_LOWER_BOUND, self.lam / LAMBDA_FACTOR)
            return True
        if stop:
            return True
        self.lam *= LAMBDA_FACTOR
        return self.lam >= LAMBDA_UPPER_BOUND


def levenberg_marquardt(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, max_iterations: int,
                        relative_tolerance: float, lambda_initial: float = 1e-7,
                        progress: Callable[[int, float], None] | None = None
                        ) -> tuple[gtsam.Values, list[Iteration], str, str]:
    """Minimise ``graph`` from ``values``; returns (values, history, status, message).

    The history's cost is GTSAM's ``graph.error``: ½ Σ ‖whitened (robust-weighted) residual‖² [-].

    Robust factors (:mod:`fgcal.factors.robust`) take the gradient-exact Jacobian, so LM ends at a stationary
    point of the cost it reports. From a far start (more than ``FAR_START_OUTLIER_SHARE`` of the robust residuals
    outliers at ``values``) LM first runs with the reweighted Jacobian (its IRLS steps are fast from there) to a
    relative decrease of ``REWEIGHTED_TOLERANCE``, then from there with the gradient-exact one; the iterations
    continue the history and ``max_iterations`` bounds both together. Phase 2 also runs when phase 1 ends
    ``no_decrease``.
    """
    from fgcal.factors.robust import robust_phases

    def start() -> tuple[gtsam.Values, float, int]:      # a phase's state: values, their cost, iterations before
        return values, float(graph.error(values)), 0

    def run(state: tuple[gtsam.Values, float, int], budget: int, tolerance: float
            ) -> tuple[gtsam.Values, list[Iteration], str, str]:
        at, cost, shift = state
        report = progress
        if progress is not None and shift:
            def report(it: int, cost: float) -> None:
                progress(it + shift, cost)
        return _levenberg_marquardt(graph, at, budget, tolerance, lambda_initial, report, cost)

    phases = robust_phases(start, run, lambda out: (out[0], out[1][-1].cost, len(out[1]) - 1),
                           lambda out: (len(out[1]) - 1, out[2] in ("converged", "no_decrease")), max_iterations,
                           relative_tolerance)
    if phases.first is None:
        return phases.second
    result, history, status, message = phases.first
    if phases.second is None:
        if status in ("converged", "no_decrease") and phases.differs:   # phase 1 stopped at its own, looser tolerance
            return result, history, "max_iterations", f"hit the iteration limit ({max_iterations})"
        return result, history, status, message
    shift = len(history) - 1
    result2, history2, status2, message2 = phases.second
    if status2 == "linear_solve_failed":
        return result, history, status, message
    history += [Iteration(h.iteration + shift, h.cost, h.cost_name, h.cost_unit, h.info) for h in history2[1:]]
    if status2 == "no_decrease":     # phase 1 ended at the minimum already
        status2, message2 = status, message
    return result2, history, status2, message2


def _levenberg_marquardt(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, max_iterations: int,
                         relative_tolerance: float, lambda_initial: float,
                         progress: Callable[[int, float], None] | None, cost0: float | None = None
                         ) -> tuple[gtsam.Values, list[Iteration], str, str]:
    """One LM run of :func:`levenberg_marquardt` (``cost0``: the graph's error at ``values`` if known)."""
    def record(iteration: int, cost: float, **info: Any) -> Iteration:
        return Iteration(iteration, cost, "whitened cost", "-", info)

    history = [record(0, float(graph.error(values)) if cost0 is None else cost0)]
    cost0 = history[0].cost
    for solver in ("MULTIFRONTAL_CHOLESKY", "MULTIFRONTAL_QR"):
        opt = DampedLM(graph, values, lambda_initial, relative_tolerance, solver, error=cost0)
        status, message = "max_iterations", f"hit the iteration limit ({max_iterations})"
        try:
            prev = cost0
            for it in range(1, int(max_iterations) + 1):
                opt.iterate()
                cost = opt.error
                history.append(record(it, cost, **{"lambda": opt.lam, "solver": solver}))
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
        result = opt.values
        final = opt.error
        if status == "converged" and len(history) <= 2 and final >= cost0 * (1 - 1e-12) and cost0 > 1e-18:
            # LM could not decrease the cost at all: either already optimal (gradient ~ 0) or stuck
            status, message = "no_decrease", "LM could not decrease the cost from the initial values"
        return result, history, status, message
    return values, history, "linear_solve_failed", "the linear solve failed with Cholesky and QR"
