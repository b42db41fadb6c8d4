"""Experiments: what runs many solves and returns a typed record for the report layer to render.

* :mod:`.compare` — staged vs graph on one prepared problem, with the learning curve (:func:`compare`,
  :func:`learning_curve`) -> :class:`~fgcal.records.comparison.Comparison`;
* :mod:`.tracker` — nominal / staged / graph on a laser-tracker dataset (:func:`compare_tracker`);
* :mod:`.hand_eye` — OpenCV's hand-eye methods next to fgcal's on a hand-eye-only dataset (:func:`compare_hand_eye`);
* :mod:`.paper` — the paper's simulation experiment (Table 1, :func:`run_paper_experiment`);
* :mod:`.batch` — ``fgcal solve-many``: one solve per dataset (:func:`solve_many`).

Re-exported for studies (public names of code that lives in the layers below, docs/python-api.md): error-model,
camera-model and lens-model selection by held-out validation, the Cramér–Rao predictions of the joint solve, the
tracker's within / across-series evaluation, the simulated study families (unmodelled-effect variants, periodic
joint errors, drift cases), the corner-accuracy measurements (:mod:`fgcal.vision.corner_quality`, as a module), the
marker-quad scale terms of the marker-corner scale and the redundancy numbers of the noise estimate (the diagonal of
the hat matrix of a whitened graph, :mod:`fgcal.solvers.core.redundancy`), a ChArUco board's intrinsics with its
marker corners (``features: both`` / ``auto``), the tracker defaults' fast model-selection CV with its fold builders
(:func:`select_model_fast` takes other blocked folds: ``fold_splits``).

Above solvers, below plan and report (docs/architecture.md).
"""

from __future__ import annotations

from fgcal.experiments.batch import solve_many
from fgcal.experiments.compare import (
    DEMO_SIZES,
    PAPER_SIZES,
    compare,
    learning_curve,
    learning_curve_sizes,
    restrict_calibration,
)
from fgcal.experiments.hand_eye import compare_hand_eye
from fgcal.experiments.paper import run_paper_experiment
from fgcal.experiments.tracker import TRACKER_SIZES, compare_tracker
from fgcal.factors.robust import robust_scale
from fgcal.factors.tracker import model_tracker_residual, raw_errors
from fgcal.factors.tracker import whitening as tracker_whitening
from fgcal.kinematics.chain import prefix_products, space_jacobian
from fgcal.kinematics.gravity import subtree_moments
from fgcal.sim.drift import CASES as DRIFT_CASES
from fgcal.sim.drift import DriftSizes, drifted
from fgcal.sim.effects import JointPeriodic
from fgcal.sim.variants import REALISTIC, make_variants, realistic_effects
from fgcal.solvers.camera.camera_model_selection import CAMERA_CANDIDATES, select_camera_model
from fgcal.solvers.camera.crb import crb_covariance, crb_ratio, crb_validation_error
from fgcal.solvers.camera.evaluate import quad_scale
from fgcal.solvers.camera.intrinsics_features import calibrate_board_features
from fgcal.solvers.camera.lens_model_selection import select_lens_model
from fgcal.solvers.core.model_selection import (
    DEFAULT_CANDIDATES,
    DEFAULT_PRIOR_SCALES,
    PERIODIC_CANDIDATES,
    Split,
    blocked_splits,
    candidate_models,
    fit_tracker,
    grouped_kfold,
    select_model,
    selection_markdown,
)
from fgcal.solvers.core.redundancy import hat_diagonal, whitened_system
from fgcal.solvers.tracker.tracker import evaluate_across_series, evaluate_within_series
from fgcal.solvers.tracker.tracker_choices import select_model_fast
from fgcal.vision import corner_quality

__all__ = ["DEMO_SIZES", "PAPER_SIZES", "TRACKER_SIZES", "compare", "compare_hand_eye", "compare_tracker",
           "learning_curve", "learning_curve_sizes", "restrict_calibration", "run_paper_experiment", "solve_many",
           # re-exported for studies
           "CAMERA_CANDIDATES", "DEFAULT_CANDIDATES", "DEFAULT_PRIOR_SCALES", "DRIFT_CASES", "DriftSizes",
           "JointPeriodic", "PERIODIC_CANDIDATES", "REALISTIC", "Split", "blocked_splits", "calibrate_board_features",
           "candidate_models", "corner_quality",
           "crb_covariance", "crb_ratio",
           "crb_validation_error", "drifted", "evaluate_across_series", "evaluate_within_series", "fit_tracker",
           "hat_diagonal", "make_variants", "quad_scale", "realistic_effects", "select_camera_model",
           "select_lens_model", "select_model", "select_model_fast", "selection_markdown", "tracker_whitening",
           "whitened_system",
           # the load-term / joint-harmonic study (studies/study_load_terms.py)
           "grouped_kfold", "model_tracker_residual", "prefix_products", "raw_errors", "robust_scale",
           "space_jacobian", "subtree_moments"]
