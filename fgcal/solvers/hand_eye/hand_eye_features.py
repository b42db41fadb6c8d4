"""ChArUco ``features: auto`` in the hand-eye-only graph: the saddle corners alone or both kinds, chosen by CV.

The joint camera graph chooses the feature kinds by cross-validation (:func:`fgcal.solvers.core.choices.
choose_features`); this is the hand-eye-only graph's counterpart. Two candidates are solved as ``fgcal solve`` solves
them (:func:`fgcal.solvers.hand_eye.hand_eye_only.solve_hand_eye_problem`, the outlier stages and the intrinsics
choice included): the saddle corners (``corners``, the baseline) and both kinds (``both``, with the marker-corner
scale). Each is cross-validated by the hand-eye graph's grouped 5-fold CV (one Gauss–Newton step per fold,
:func:`fgcal.solvers.hand_eye.hand_eye_only.leave_out_image_rms`) and **both are scored on the same left-out saddle
corners** (those of the ``corners`` problem), so a kind is not rewarded for predicting its own corners; the paired
one-standard-error rule keeps the baseline unless ``both`` predicts them better by more than one paired SE.

Why ``corners`` is the baseline here (``both`` in the camera graph): the hand-eye graph's default solve weighs every
corner with one ``pixel_sigma`` — its per-kind noise groups (:meth:`fgcal.solvers.hand_eye.hand_eye_only.HandEyeProblem.
corner_groups`) are estimated only with ``estimate_noise`` (off by default there) and there is no balance of the kinds
(:func:`fgcal.solvers.core.choices.balance_kinds`), so ``both`` there is the marker corners at the saddle corners'
weight and has to show that it predicts better.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from functools import partial

from fgcal.records.result import CalibrationResult
from fgcal.solvers.hand_eye.hand_eye_only import (
    HAND_EYE_CV_RULE,
    hand_eye_problem,
    image_folds,
    leave_out_image_rms,
    solve_hand_eye_problem,
)

log = logging.getLogger(__name__)

#: the candidates, baseline first
HAND_EYE_FEATURES = ("corners", "both")


def solve_hand_eye_features(ds, method: str, opts: dict, **problem_kw  # noqa: ANN001
                            ) -> tuple[CalibrationResult, dict, object]:
    """``features: auto`` of a ChArUco hand-eye-only dataset ``ds``: the chosen candidate's result (with the
    ``features`` choice in ``metrics.choices``), its problem's info (:func:`hand_eye_problem`'s second value) and
    the problem (a HandEyeProblem).
    ``method`` "staged" solves the saddle corners only (no CV there; the choice is recorded without rows).
    ``problem_kw``: :func:`fgcal.solvers.hand_eye.hand_eye_only.hand_eye_problem`'s keywords (workers, split_seed,
    ...)."""
    from fgcal.errors import FgcalError
    from fgcal.records.choices import Choice
    from fgcal.solvers.core.choices import choose

    def problem(features: str):  # noqa: ANN202
        return hand_eye_problem(replace(ds, target=replace(ds.target, features=features)), **problem_kw)

    p_c, info_c = problem("corners")
    r_c = solve_hand_eye_problem(p_c, method, opts)
    folds = image_folds(p_c) if method == "graph" else None
    if folds is None:
        why = ("the staged hand-eye keeps the saddle corners" if method != "graph" else
               "too few calibration images to cross-validate the feature kinds; the saddle corners are kept")
        r_c.add_choices([Choice("features", "corners", "corners", note=why)])
        return r_c, info_c, p_c
    p_b, info_b = problem("both")
    try:
        r_b: CalibrationResult | None = solve_hand_eye_problem(p_b, method, opts)
    except (FgcalError, RuntimeError) as exc:
        log.info("features: auto (hand-eye): the both candidate failed (%s)", str(exc).splitlines()[0])
        r_b = None
    c, chosen, _ = choose("features", [("corners", r_c), ("both", r_b)], folds, p_c.image_names, cache={},
                          scorer=partial(leave_out_image_rms, score=p_c, folds=folds), rule=HAND_EYE_CV_RULE,
                          note="both candidates scored on the same left-out saddle corners")
    log.info("features: auto (hand-eye): %s", ", ".join(f"{r['candidate']} {r['mean_px']:.3f} px"
                                                        for r in c.rows if r.get("mean_px") is not None))
    chosen.add_choices([c])
    return (chosen, info_b, p_b) if c.chosen == "both" else (chosen, info_c, p_c)
