"""Experiments: what runs many solves and returns a typed record for the report layer to render.

* :mod:`.compare` — staged vs graph on one prepared problem, with the learning curve (:func:`compare`,
  :func:`learning_curve`) -> :class:`~fgcal.records.comparison.Comparison`;
* :mod:`.tracker` — nominal / staged / graph on a laser-tracker dataset (:func:`compare_tracker`);
* :mod:`.hand_eye` — OpenCV's hand-eye methods next to fgcal's on a hand-eye-only dataset (:func:`compare_hand_eye`);
* :mod:`.paper` — the paper's simulation experiment (Table 1, :func:`run_paper_experiment`);
* :mod:`.batch` — ``fgcal solve-many``: one solve per dataset (:func:`solve_many`).

Above solvers, below plan and report (docs/architecture.md).
"""

from __future__ import annotations

from fgcal.experiments.batch import solve_many
from fgcal.experiments.compare import PAPER_SIZES, compare, learning_curve, learning_curve_sizes, restrict_calibration
from fgcal.experiments.hand_eye import compare_hand_eye
from fgcal.experiments.paper import run_paper_experiment
from fgcal.experiments.tracker import TRACKER_SIZES, compare_tracker

__all__ = ["PAPER_SIZES", "TRACKER_SIZES", "compare", "compare_hand_eye", "compare_tracker", "learning_curve",
           "learning_curve_sizes", "restrict_calibration", "run_paper_experiment", "solve_many"]
