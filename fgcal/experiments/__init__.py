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

Only :mod:`.compare` is imported with the package (``fgcal compare`` and its workers need it, and its function
``compare`` is the package's attribute of that name, not the module); every other name is imported on first use
(:data:`_LAZY`, as ``fgcal/__init__``'s): the package's eager re-exports took 0.42 s of ``fgcal compare``'s start
and of its workers' fork server (docs/speed.md section 15).
"""

from __future__ import annotations

from fgcal.experiments.compare import (
    DEMO_SIZES,
    PAPER_SIZES,
    compare,
    learning_curve,
    learning_curve_sizes,
    restrict_calibration,
)

#: Names imported on first use (module, attribute); tests/test_experiments_lazy.py keeps it and ``__all__`` in step.
_LAZY: dict[str, tuple[str, str]] = {
    "solve_many": ("fgcal.experiments.batch", "solve_many"),
    "compare_hand_eye": ("fgcal.experiments.hand_eye", "compare_hand_eye"),
    "run_paper_experiment": ("fgcal.experiments.paper", "run_paper_experiment"),
    "TRACKER_SIZES": ("fgcal.experiments.tracker", "TRACKER_SIZES"),
    "compare_tracker": ("fgcal.experiments.tracker", "compare_tracker"),
    # re-exported for studies
    "tracker_whitening": ("fgcal.factors.tracker", "whitening"),
    "DRIFT_CASES": ("fgcal.sim.drift", "CASES"),
    "DriftSizes": ("fgcal.sim.drift", "DriftSizes"),
    "drifted": ("fgcal.sim.drift", "drifted"),
    "JointPeriodic": ("fgcal.sim.effects", "JointPeriodic"),
    "REALISTIC": ("fgcal.sim.variants", "REALISTIC"),
    "make_variants": ("fgcal.sim.variants", "make_variants"),
    "realistic_effects": ("fgcal.sim.variants", "realistic_effects"),
    "CAMERA_CANDIDATES": ("fgcal.solvers.camera.camera_model_selection", "CAMERA_CANDIDATES"),
    "select_camera_model": ("fgcal.solvers.camera.camera_model_selection", "select_camera_model"),
    "crb_covariance": ("fgcal.solvers.camera.crb", "crb_covariance"),
    "crb_ratio": ("fgcal.solvers.camera.crb", "crb_ratio"),
    "crb_validation_error": ("fgcal.solvers.camera.crb", "crb_validation_error"),
    "quad_scale": ("fgcal.solvers.camera.evaluate", "quad_scale"),
    "calibrate_board_features": ("fgcal.solvers.camera.intrinsics_features", "calibrate_board_features"),
    "select_lens_model": ("fgcal.solvers.camera.lens_model_selection", "select_lens_model"),
    "DEFAULT_CANDIDATES": ("fgcal.solvers.core.model_selection", "DEFAULT_CANDIDATES"),
    "DEFAULT_PRIOR_SCALES": ("fgcal.solvers.core.model_selection", "DEFAULT_PRIOR_SCALES"),
    "PERIODIC_CANDIDATES": ("fgcal.solvers.core.model_selection", "PERIODIC_CANDIDATES"),
    "Split": ("fgcal.solvers.core.model_selection", "Split"),
    "blocked_splits": ("fgcal.solvers.core.model_selection", "blocked_splits"),
    "candidate_models": ("fgcal.solvers.core.model_selection", "candidate_models"),
    "fit_tracker": ("fgcal.solvers.core.model_selection", "fit_tracker"),
    "select_model": ("fgcal.solvers.core.model_selection", "select_model"),
    "selection_markdown": ("fgcal.solvers.core.model_selection", "selection_markdown"),
    "hat_diagonal": ("fgcal.solvers.core.redundancy", "hat_diagonal"),
    "whitened_system": ("fgcal.solvers.core.redundancy", "whitened_system"),
    "evaluate_across_series": ("fgcal.solvers.tracker.tracker", "evaluate_across_series"),
    "evaluate_within_series": ("fgcal.solvers.tracker.tracker", "evaluate_within_series"),
    "select_model_fast": ("fgcal.solvers.tracker.tracker_choices", "select_model_fast"),
    "corner_quality": ("fgcal.vision.corner_quality", ""),     # the module itself
    # the load-term / joint-harmonic study (studies/study_load_terms.py)
    "grouped_kfold": ("fgcal.solvers.core.model_selection", "grouped_kfold"),
    "model_tracker_residual": ("fgcal.factors.tracker", "model_tracker_residual"),
    "prefix_products": ("fgcal.kinematics.chain", "prefix_products"),
    "raw_errors": ("fgcal.factors.tracker", "raw_errors"),
    "robust_scale": ("fgcal.factors.robust", "robust_scale"),
    "space_jacobian": ("fgcal.kinematics.chain", "space_jacobian"),
    "subtree_moments": ("fgcal.kinematics.gravity", "subtree_moments"),
}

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



def __getattr__(name: str):  # noqa: ANN202 - names imported on first use
    from fgcal._lazy import lazy_attribute

    return lazy_attribute(globals(), "fgcal.experiments", name, _LAZY)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
