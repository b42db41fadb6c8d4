"""The outlier refit threshold chosen by grouped cross-validation (fgcal.solvers.core.choices.choose_refit_threshold,
issue 18), for the three graphs.

Camera graph: corner-level cells (tests/scenes.py, 18 calibration + 6 validation configurations, 0.3 px): a clean one
(no corner beyond any candidate threshold: no cross-validation runs) and one with 10 % of its calibration corners
displaced by 2–4 px (below the initial gate's 3 px floor, so the refit stage is what removes them).

Hand-eye-only graph: tests/test_hand_eye_cv.py's eye-to-hand problem (12 + 4 images, 0.2 px, nearly exact reported
poses, held), clean and with 20 % of its calibration corners displaced by 1–2.8 px (below the gate's floor).
Tracker graph: tests/tracker_sets.py's perturbed UR10 (60 + 5 configurations), clean and with 10 % of its rows off
by 0.5–1.5 mm and 0.02–0.05° (within what the Huber loss only down-weights).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import yaml

from fgcal.io.dataset import load_dataset, write_dataset_files
from fgcal.kinematics.lie import exp_se3
from fgcal.records.result import load_result
from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.camera.graph import GraphOptions
from fgcal.solvers.core.outliers import OutlierOptions, refit
from fgcal.solvers.hand_eye.hand_eye_only import (
    check_hand_eye_options,
    image_folds,
    image_scores,
    leave_out_image_rms,
    solve_hand_eye_graph,
    solve_hand_eye_problem,
)
from fgcal.solvers.pipeline import SolveOptions, solve_measurements, solve_problem
from fgcal.vision.observations import ImageCorners
from tests.scenes import small_scene
from tests.test_hand_eye_cv import problem as hand_eye_problem
from tests.test_handeye_only import TRUTH
from tests.tracker_sets import UR10, tracker_set, truth_error_mm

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
    other = refit(res.solve_state.refit_start, None)[0]
    assert "refit" not in other.metrics["outliers"]["corners_dropped"]
    assert other.options["outliers"]["refit_k"] is None


def test_refit_cv_false_keeps_the_threshold_as_given(cells):
    res = solve_problem(cells[0], "graph", options=replace(OPTIONS, outliers=OutlierOptions(refit_cv=False)))
    assert all(c["what"] != "outlier refit" for c in res.metrics.get("choices", []))
    assert res.options["outliers"]["refit_k"] == 4.0


# ---------------------------------------------------------------------------------------------------------
# the hand-eye-only graph

#: the declared camera kept (its own CV has its tests): only the refit threshold is chosen
HAND_EYE = {"estimate_intrinsics": False}


@pytest.fixture(scope="module")
def hand_eye():
    p = replace(hand_eye_problem(1, 1e-5, m=16, n_val=4), tool_sigma_m=0.0, tool_sigma_rad=0.0)
    rng = np.random.default_rng(51)
    corners = list(p.corners_px)
    for i in p.indices(calibration=True):
        c = corners[i]
        bad = rng.random(c.shape[:2]) < 0.2
        ang = rng.uniform(0, 2 * np.pi, bad.shape)
        shift = np.stack([np.cos(ang), np.sin(ang)], -1) * (rng.uniform(1.0, 2.8, bad.shape) * bad)[..., None]
        corners[i] = c + shift
    return p, replace(p, corners_px=corners)


def hand_eye_error_mm(res) -> float:
    return float(np.mean([1e3 * np.linalg.norm(res.transforms[k][:3, 3] - T[:3, 3])
                          for k, T in zip(("T_base_cam", "T_tool_target"), TRUTH["eye-to-hand"], strict=True)]))


def test_hand_eye_refit_is_cross_validated_and_kept_where_it_helps(hand_eye, tmp_path):
    res = solve_hand_eye_problem(hand_eye[1], "graph", check_hand_eye_options(HAND_EYE))
    c = refit_choice(res)
    assert [r["candidate"] for r in c["rows"]][:2] == ["4 robust σ (declared)", "no refit"]
    assert len({r["n_images"] for r in c["rows"]}) == 1 and c["unit"] == "px"
    assert c["chosen"] != "no refit" and res.metrics["outliers"]["corners_dropped"]["refit"] > 0
    assert res.options["outliers"]["refit_k"] == {"4 robust σ (declared)": 4.0, "8 robust σ": 8.0}[c["chosen"]]
    none = solve_hand_eye_problem(hand_eye[1], "graph", check_hand_eye_options(
        {**HAND_EYE, "outliers": OutlierOptions(refit_k=None)}))
    # the refit is worth keeping here (0.069 against 0.092 mm; before the robust solve reached the Huber minimum,
    # fgcal.factors.robust, its outliers weighted ~2x too much: 0.075 against 0.150 mm)
    assert hand_eye_error_mm(res) < 0.85 * hand_eye_error_mm(none)
    # the choice is in the saved result and loads again
    loaded = load_result(res.save(tmp_path / "he"))
    assert refit_choice(loaded) == c


def test_a_clean_hand_eye_set_keeps_the_declared_threshold(hand_eye):
    res = solve_hand_eye_problem(hand_eye[0], "graph", check_hand_eye_options(HAND_EYE))
    c = refit_choice(res)
    assert c["chosen"] == c["baseline"] == "4 robust σ (declared)" and not c["rows"]
    assert "nothing to cross-validate" in c["note"] and "refit" not in res.metrics["outliers"]["corners_dropped"]
    off = solve_hand_eye_problem(hand_eye[0], "graph", check_hand_eye_options(
        {**HAND_EYE, "outliers": OutlierOptions(refit_cv=False)}))
    assert all(c["what"] != "outlier refit" for c in off.metrics.get("choices", []))


@pytest.mark.parametrize("held", [True, False])
def test_hand_eye_one_step_folds_agree_with_refitted_folds(hand_eye, held):
    p = hand_eye[0] if held else replace(hand_eye[0], tool_sigma_m=1e-3, tool_sigma_rad=1e-3)
    res = solve_hand_eye_graph(p, estimate_noise=False, tool_pose_prior="declared", estimate_intrinsics=False)
    folds = image_folds(p)
    one, full = leave_out_image_rms(res, p, folds), {}
    for f in folds:
        fold = solve_hand_eye_graph(replace(p, is_calibration=p.is_calibration & ~np.isin(p.image_names, list(f))),
                                    estimate_noise=False, tool_pose_prior="declared", estimate_intrinsics=False,
                                    check_frames=None)
        idx = [i for i, n in enumerate(p.image_names) if n in f]
        full.update(zip(idx, image_scores(p, fold, idx), strict=True))
    assert sorted(one) == sorted(full) == list(p.indices(calibration=True))
    rel = np.array([one[i] / full[i] - 1 for i in one])
    assert np.max(np.abs(rel)) < 0.02, rel


# ---------------------------------------------------------------------------------------------------------
# the tracker graph

#: error model, prior and whitening given (their CV has its tests): only the refit threshold is chosen
TRACKER = {"model": "dh", "prior_scale": 1.0, "estimate_noise": False}


@pytest.fixture(scope="module")
def tracker(tmp_path_factory):
    s = tracker_set(tmp_path_factory.mktemp("trk") / "clean", m=60, seed=4, repeats=5)
    ds = load_dataset(s.path)
    rng = np.random.default_rng(3)
    M = ds.samples.measured.copy()
    for i in np.flatnonzero(rng.random(len(M)) < 0.1):
        w, v = rng.normal(size=3), rng.normal(size=3)
        M[i] = M[i] @ exp_se3(np.r_[np.radians(rng.uniform(0.02, 0.05)) * w / np.linalg.norm(w),
                                    rng.uniform(0.5e-3, 1.5e-3) * v / np.linalg.norm(v)])
    meta = {k: v for k, v in yaml.safe_load((s.path / "dataset.yaml").read_text()).items() if k != "format"}
    dirty = write_dataset_files(s.path.parent / "dirty", {**meta, "robot": str(UR10)}, replace(ds.samples, measured=M))
    return s, ds, load_dataset(dirty)


def test_tracker_refit_is_cross_validated_and_kept_where_it_helps(tracker, tmp_path):
    s, _, dirty = tracker
    res = solve_measurements(dirty, **TRACKER)
    c = refit_choice(res)
    assert c["unit"] == "mm" and [r["candidate"] for r in c["rows"]][:2] == ["4 robust σ (declared)", "no refit"]
    assert len({r["n_rows"] for r in c["rows"]}) == 1
    assert c["chosen"] != "no refit" and res.metrics["outliers"]["measurements_dropped"] > 0
    none = solve_measurements(dirty, **TRACKER, outliers=OutlierOptions(refit_k=None))
    rows = np.arange(len(s.joints))
    assert truth_error_mm(res, s, rows) < 0.7 * truth_error_mm(none, s, rows)
    loaded = load_result(res.save(tmp_path / "trk"))
    assert refit_choice(loaded) == c


def test_a_clean_tracker_set_keeps_the_declared_threshold(tracker):
    res = solve_measurements(tracker[1], **TRACKER)
    c = refit_choice(res)
    assert c["chosen"] == c["baseline"] and not c["rows"] and "nothing to cross-validate" in c["note"]
    assert res.metrics["outliers"]["measurements_dropped"] == 0
