"""The outlier refit threshold chosen by grouped cross-validation (fgcal.solvers.core.choices.choose_refit, issue 18).

Corner-level cells (tests/scenes.py, 18 calibration + 6 validation configurations, 0.3 px): a clean one (no corner
beyond any candidate threshold: no cross-validation runs) and one with 10 % of its calibration corners displaced
by 2–4 px (below the initial gate's 3 px floor, so the refit stage is what removes them).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.camera.graph import GraphOptions
from fgcal.solvers.core.outliers import OutlierOptions, refit
from fgcal.solvers.pipeline import SolveOptions, solve_problem
from fgcal.vision.observations import ImageCorners
from tests.scenes import small_scene

#: declared noise and camera: only the refit threshold is chosen (the other choices have their own tests)
OPTIONS = SolveOptions(graph=GraphOptions(estimate_intrinsics=False), estimate_noise=False)


@pytest.fixture(scope="module")
def cells():
    rng = np.random.default_rng(5)
    scene, Q = small_scene(rng, n=24)
    clean = simulate_corner_problem(scene, Q, np.arange(24) < 18, rng, pixel_sigma_px=0.3)
    return clean, displaced(clean, np.random.default_rng(15))


def displaced(problem, rng):
    """10 % of the calibration corners displaced by 2–4 px in a random direction."""
    obs = list(problem.observations)
    for i in problem.images_of(calibration=True):
        o = obs[i]
        bad = rng.random(o.corners_px.shape[:2]) < 0.1
        ang = rng.uniform(0, 2 * np.pi, bad.shape)
        shift = np.stack([np.cos(ang), np.sin(ang)], -1) * (rng.uniform(2, 4, bad.shape) * bad)[..., None]
        obs[i] = ImageCorners(o.marker_ids, o.corners_px + shift, o.sigma_px)
    return replace(problem, observations=obs)


def refit_choice(res) -> dict:
    return next(c for c in res.metrics["choices"] if c["what"] == "outlier refit")


def test_a_clean_cell_runs_no_refit_cross_validation(cells):
    res = solve_problem(cells[0], "graph", options=OPTIONS)
    c = refit_choice(res)
    assert c["chosen"] == c["baseline"] == "4 robust σ (declared)" and not c["rows"]
    assert "nothing to cross-validate" in c["note"]
    assert "refit" not in res.metrics["outliers"]["corners_dropped"]


def test_the_refit_threshold_is_cross_validated_on_the_same_corners(cells):
    res = solve_problem(cells[1], "graph", options=OPTIONS)
    c = refit_choice(res)
    names = [r["candidate"] for r in c["rows"]]
    assert names[0] == "4 robust σ (declared)" and "no refit" in names
    assert len({r["n_images"] for r in c["rows"]}) == 1              # every candidate scored on the same images
    dropped = res.metrics["outliers"]["corners_dropped"].get("refit", 0)
    assert (dropped > 0) == (c["chosen"] != "no refit")
    assert res.options["outliers"]["refit_k"] == {"4 robust σ (declared)": 4.0, "no refit": None,
                                                  "8 robust σ": 8.0}[c["chosen"]]
    # the other thresholds from the same robust solve: no refit keeps every corner the gate kept
    other = refit(res._refit_start, None)[0]                         # noqa: SLF001
    assert "refit" not in other.metrics["outliers"]["corners_dropped"]
    assert other.options["outliers"]["refit_k"] is None


def test_refit_cv_false_keeps_the_threshold_as_given(cells):
    res = solve_problem(cells[0], "graph", options=replace(OPTIONS, outliers=OutlierOptions(refit_cv=False)))
    assert all(c["what"] != "outlier refit" for c in res.metrics.get("choices", []))
    assert res.options["outliers"]["refit_k"] == 4.0
