"""What a graph solve keeps of its factor graph for later work in the same process (:class:`SolveState`).

A graph solver puts it on its result (:attr:`fgcal.records.result.CalibrationResult.solve_state`, set when the
result is made): the graph, its solution and what the noise estimate needs to group its rows
(:mod:`fgcal.solvers.core.noise`), and for the hand-eye graph which image each reprojection factor is of (the
one-step folds of :func:`fgcal.solvers.hand_eye.hand_eye_only.leave_out_image_rms`). It holds GTSAM objects: a
result file does not save it and a pickled result (sent to or from a worker) leaves it behind.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from fgcal.kinematics.setup import MeasurementType


@dataclass(eq=False)
class SolveState:
    """A solve's factor graph at its solution (not saved, not pickled).

    Attributes:
        graph: the factor graph solved; values: its solution.
        tracker: the measurement type of a tracker graph (its rows' noise groups), None otherwise.
        row_groups: graph factor index -> the noise group of each of its rows, for reprojection factors whose
            corners are in several groups (None: by factor type, :func:`fgcal.solvers.core.noise.label_rows`).
        image_factors: graph factor index -> the image name of each reprojection factor (the hand-eye graph's
            one-step folds leave an image's factors out), None when not recorded.
        left_out: the one-step fold scores computed on this solution, by (folds, scored problem): (image index ->
            RMS [px], the folds' one-step solutions); a result shared by two cross-validations is scored once.
        fold_steps: the one-step solution of each fold (a frozenset of image names) of the last scoring, where
            :func:`fgcal.solvers.hand_eye.hand_eye_only.resolved_image_rms` starts the re-solved folds.
        provisional: a solve stopped at a looser tolerance, only to be scored (the hand-eye outlier stages' refit
            candidates: solved again if returned).
        linear: the graph linearised at the solution when the solver has it already; else :meth:`linearized`
            computes it on first use.
        inputs: what the graph was built from, ``(problem, options, init)``, for solves that rebuild it (the camera
            graph's one-step folds and its target-scale check), None when not recorded.
        refit_start: the outlier stages' robust solve this result was refitted from
            (:class:`fgcal.solvers.core.outliers.RefitStart`: the refit CV solves other thresholds from it).
        rows_kept: bool (m,), the measurement rows an outlier refit kept (tracker graph; its refit CV scores on them).
        covariance_pending: the covariance is not computed yet (a solve inside
            :func:`fgcal.solvers.core.rounds.deferred_covariance`); :meth:`compute_covariance` computes it.
    """

    graph: gtsam.NonlinearFactorGraph = field(repr=False)     # (GTSAM's repr prints every factor)
    values: gtsam.Values = field(repr=False)
    tracker: MeasurementType | None = None
    row_groups: dict[int, list[str]] | None = None
    image_factors: dict[int, str] | None = None
    left_out: dict = field(default_factory=dict, repr=False)
    fold_steps: dict[frozenset, gtsam.Values] | None = field(default=None, repr=False)
    provisional: bool = False
    linear: gtsam.GaussianFactorGraph | None = field(default=None, repr=False)
    inputs: tuple | None = field(default=None, repr=False)
    refit_start: object | None = field(default=None, repr=False)
    rows_kept: np.ndarray | None = field(default=None, repr=False)
    covariance_pending: bool = False

    def linearized(self) -> gtsam.GaussianFactorGraph:
        """The graph linearised at the solution, computed on first use (read-only: the marginals, the one-step
        folds)."""
        if self.linear is None:
            self.linear = self._linearize()
        return self.linear

    def compute_covariance(self, result: object) -> None:
        """Compute ``result``'s marginal covariances into it (a solver whose covariance can wait overrides it)."""
        raise NotImplementedError(f"{type(self).__name__} computes no covariance")

    def _linearize(self) -> gtsam.GaussianFactorGraph:
        """``graph.linearize(values)``; a solver whose linearisations are shared between solves overrides it."""
        return self.graph.linearize(self.values)
