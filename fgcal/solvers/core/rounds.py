"""One problem solved several times over (noise re-estimation rounds, the outlier refit): warm starts and the
covariance of the last solve only.

The noise estimate (:mod:`fgcal.solvers.core.noise`) re-solves the joint graph with new sigmas, a few times; each of
its rounds is the outlier stages' Huber solve and refit (:mod:`fgcal.solvers.core.outliers`). Two things in those
repeated solves are wasted work, and this module lets the graph skip them without changing what it computes:

* **where LM starts**: inside :func:`rounds`, every graph solve of a round (the Huber solve and the refit)
  starts Levenberg–Marquardt from the final solution of the previous round (the same problem with slightly
  different sigmas) when that has the same variables; the first round's refit starts from its Huber solve's
  solution. The graph itself — its priors and its gauge factor, anchored at the caller's initial values —
  is built exactly as before; what changes is the number of iterations and, within LM's own stopping
  tolerance, where it stops (with the reweighted robust Jacobian LM stops where its steps stop decreasing the
  cost, which moves with the start: on the demo by up to 0.04 sigma, as much as a 1e-4 change of the cold
  start moves it; docs/joint-graph.md). Only converged solutions are warm starts; a warm-started solve that
  does not converge is repeated from the caller's values.
* **the covariance**: inside :func:`deferred_covariance` the graph keeps the covariance computation of each
  result pending on its solve state instead of running it; the caller runs it for the one result it returns with
  :func:`finish_covariance` (the others are discarded).

Both travel in context variables, because the solves are reached through callbacks that fix their arguments
(``pipeline.solve_problem`` → ``noise.solve_joint_graph`` → ``outliers.solve_graph_robust`` →
``graph.solve_graph``); a thread starts without either.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from typing import TYPE_CHECKING

import gtsam

if TYPE_CHECKING:
    from fgcal.records.result import CalibrationResult


@dataclass
class Rounds:
    """The final solution of the previous round and the latest one of the current round (None: none, or that solve
    did not converge)."""

    previous: gtsam.Values | None = None
    current: gtsam.Values | None = None

    def next_round(self) -> None:
        """Start a new round: the current round's final solution becomes the warm start of the new round's solves."""
        self.previous, self.current = self.current, None


_ROUNDS: ContextVar[Rounds | None] = ContextVar("fgcal_solve_rounds", default=None)
_DEFER: ContextVar[int] = ContextVar("fgcal_defer_covariance", default=0)


@contextmanager
def rounds() -> Iterator[Rounds]:
    """Graph solves inside start from the previous round's final solution (call ``next_round()`` per round)."""
    r = Rounds()
    token = _ROUNDS.set(r)
    try:
        yield r
    finally:
        _ROUNDS.reset(token)


@contextmanager
def starting_from(values: gtsam.Values | None) -> Iterator[Rounds]:
    """Graph solves inside start LM from ``values`` (a converged solution of a related solve, e.g. another
    candidate's) when they have the same variables — one round whose previous solution is ``values``."""
    with rounds() as r:
        r.current = values
        r.next_round()
        yield r


def same_variables(a: gtsam.Values, b: gtsam.Values) -> bool:
    """Whether two Values hold the same keys with the same dimensions."""
    return sorted(a.keys()) == sorted(b.keys()) and a.dim() == b.dim()


def warm_start(values0: gtsam.Values, start: gtsam.Values | None = None) -> gtsam.Values | None:
    """Where a graph solve with initial values ``values0`` starts LM: the previous round's final solution (inside
    :func:`rounds`), else ``start`` (a converged solution the caller has), if it has the same variables — or a
    subset of them (a solve that adds a variable, e.g. the intrinsics: the others start at ``start``, the new
    ones at ``values0``) — else None (at ``values0``)."""
    r = _ROUNDS.get()
    if r is not None and r.previous is not None:
        start = r.previous
    if start is None:
        return None
    if same_variables(start, values0):
        return start
    return _extended(values0, start)


def _extended(values0: gtsam.Values, start: gtsam.Values) -> gtsam.Values | None:
    """``values0`` with the values of ``start`` where ``start``'s keys are a non-empty subset of its own with the
    same dimensions (None otherwise)."""
    dims0, dims = values0.dims(), start.dims()
    if not len(dims) or not set(dims) <= set(dims0) or len(dims) == len(dims0) or \
            any(dims[k] != dims0[k] for k in dims):
        return None
    out = gtsam.Values(values0)
    for k in dims:
        try:
            out.update(k, start.atPose3(k))
        except RuntimeError:          # not a Pose3: the graph's other variables are vectors
            out.update(k, start.atVector(k))
    return out


def record(values: gtsam.Values | None) -> None:
    """A graph solve's converged solution, or None (inside :func:`rounds`: the last one of a round is the warm
    start of the next round's solves)."""
    r = _ROUNDS.get()
    if r is not None:
        r.current = values


@contextmanager
def deferred_covariance() -> Iterator[None]:
    """Graph results made inside keep their covariance computation for :func:`finish_covariance` (nestable)."""
    token = _DEFER.set(_DEFER.get() + 1)
    try:
        yield
    finally:
        _DEFER.reset(token)


def covariance(result: CalibrationResult) -> None:
    """Compute a result's covariance (its :class:`~fgcal.records.solve_state.SolveState`'s ``compute_covariance``)
    now, or mark it pending on the state when deferred."""
    result.solve_state.covariance_pending = True
    if not _DEFER.get():
        finish_covariance(result)


def finish_covariance(result: CalibrationResult) -> None:
    """Compute the covariance a result's solve state has pending (no-op if none, or while still inside a deferring
    context); its time is added to ``result.timings``."""
    state = result.solve_state
    if state is None or not state.covariance_pending or _DEFER.get():
        return
    t0 = time.perf_counter()
    state.compute_covariance(result)
    state.covariance_pending = False
    dt = time.perf_counter() - t0
    result.timings["covariance"] = result.timings.get("covariance", 0.0) + dt
    result.timings["total"] = result.timings.get("total", 0.0) + dt
