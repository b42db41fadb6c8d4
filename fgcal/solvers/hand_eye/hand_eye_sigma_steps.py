"""The tool-pose prior CV's free-pose candidates by one Gauss–Newton step each (issue 18's budget).

The tool-pose prior CV (:func:`fgcal.solvers.hand_eye.hand_eye_cv.select_tool_prior`) scores every candidate sigma
by one-step folds from that candidate's solution. The solutions used to be converged LM solves of the free-pose
graph, one per sigma (2–5 LM iterations each from the previous sigma's solution, the largest part of the default
solve's time). The graphs of all free-pose candidates differ only in the tool-pose priors' weight 1/sigma², and
at the held-pose solution (every reported pose at its report) each prior's residual is zero: one linearisation of
the free-pose graph there serves every sigma, the reprojection rows as they are and each prior's rows scaled by
1/sigma (its Jacobian does not depend on sigma). Each candidate is then

* its solution: one Gauss–Newton step from the held-pose solution on that linear system (a sparse solve), and
* its folds: linearised once more at that step and, per fold, one Gauss–Newton step without the fold's
  reprojection factors (the left-out poses keep their priors and so their reports) — the usual one-step folds of
  :func:`fgcal.solvers.hand_eye.hand_eye_only.leave_out_image_rms`, from the approximate solution.

An approximation of the converged candidates: tests/test_hand_eye_cv.py checks it against them, docs/hand-eye.md
("The free-pose σ candidates by one Gauss–Newton step") gives the CV tables of both on the bench sets. The
final solve at the chosen sigma stays a converged LM (the caller's). This module gets the graph, its solution and
the scorer from the caller; it does not import the hand-eye solver.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass

import gtsam

log = logging.getLogger(__name__)

#: the tool-pose sigma the free-pose graph handed to :class:`SigmaSteps` is built with (its priors' rows are
#: rescaled from this one to each candidate's)
REFERENCE_SIGMA = 1.0


def tool_prior_factors(graph: gtsam.NonlinearFactorGraph) -> list[int]:
    """Indices of the hand-eye graph's tool-pose priors: the factors on one key, a tool pose ``e<i>``."""
    out = []
    for f in range(graph.size()):
        keys = graph.at(f).keys()
        if len(keys) == 1 and chr(gtsam.Symbol(keys[0]).chr()) == "e":
            out.append(f)
    return out


@dataclass
class SigmaStep:
    """One free-pose candidate: ``values`` its approximate solution (one Gauss–Newton step from the held-pose
    solution), ``linear`` its graph linearised there (reprojection rows and its tool priors at ``sigma``).
    ``converged``: True, so that :func:`fgcal.solvers.core.choices.choose` takes it as it takes a converged solve;
    False when the step's linear system could not be solved (listed, never chosen)."""

    sigma: float
    values: gtsam.Values
    linear: gtsam.GaussianFactorGraph
    converged: bool = True


def _scaled(factor: gtsam.JacobianFactor, s: float) -> gtsam.JacobianFactor:
    """A whitened unary Jacobian factor with its rows multiplied by ``s``."""
    keys = factor.keys()
    A, b = factor.getA(), factor.getb()
    return gtsam.JacobianFactor(keys[0], s * A, s * b, gtsam.noiseModel.Unit.Create(len(b)))


class SigmaSteps:
    """The free-pose candidates of one tool-pose prior CV from one linearisation (see the module docstring).

    Args:
        graph: the free-pose hand-eye graph built with tool-pose sigma :data:`REFERENCE_SIGMA` (m and rad).
        values: the held-pose solution with every tool pose at its report (where each prior's residual is 0).
        image_factors: graph factor index -> image name of each reprojection factor (folds leave these out).
    """

    def __init__(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, image_factors: dict[int, str]
                 ) -> None:
        self.graph, self.values0, self.image_factors = graph, values, image_factors
        self.priors = set(tool_prior_factors(graph))
        self.linear0 = graph.linearize(values)

    def _at(self, linear: gtsam.GaussianFactorGraph, sigma: float) -> gtsam.GaussianFactorGraph:
        """``linear`` (the graph linearised with the reference sigma) with its tool priors at ``sigma``."""
        out = gtsam.GaussianFactorGraph()
        s = REFERENCE_SIGMA / sigma
        for f in range(linear.size()):
            out.push_back(_scaled(linear.at(f), s) if f in self.priors else linear.at(f))
        return out

    def candidate(self, sigma: float, relinearize: bool = True) -> SigmaStep:
        """The candidate ``sigma`` (> 0): one Gauss–Newton step from the held-pose solution, linearised there
        (``relinearize`` False: the folds step from the held-pose solution's linearisation instead)."""
        if not sigma > 0:
            raise ValueError(f"SigmaSteps: a free-pose candidate needs sigma > 0, got {sigma}")
        linear = self._at(self.linear0, sigma)
        if not relinearize:
            return SigmaStep(float(sigma), self.values0, linear)
        try:
            delta = linear.optimize()
        except RuntimeError as exc:     # gtsam: an indeterminate system; listed as a failed candidate, never chosen
            log.info("tool-pose prior CV: the sigma %g step failed (%s)", sigma, str(exc).splitlines()[0])
            return SigmaStep(float(sigma), self.values0, linear, converged=False)
        values = self.values0.retract(delta)
        return SigmaStep(float(sigma), values, self._at(self.graph.linearize(values), sigma))

    def left_out(self, step: SigmaStep, folds: Sequence[Collection[str]],
                 score_fold: Callable[[gtsam.Values, Collection[str]], dict[int, float]]) -> dict[int, float]:
        """The candidate's one-step folds: per fold, one Gauss–Newton step from ``step.values`` without the fold's
        reprojection factors, ``score_fold(moved values, fold)`` -> image index -> left-out RMS [px]."""
        out: dict[int, float] = {}
        for fold in folds:
            g = gtsam.GaussianFactorGraph()
            for f in range(step.linear.size()):
                if self.image_factors.get(f) not in fold:
                    g.push_back(step.linear.at(f))
            out.update(score_fold(step.values.retract(g.optimize()), fold))
        return out


__all__ = ["REFERENCE_SIGMA", "SigmaStep", "SigmaSteps", "tool_prior_factors"]
