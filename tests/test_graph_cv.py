"""Cross-validation of the joint graph by one Gauss–Newton step per fold, and the choices made with it."""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.camera.evaluate import prediction_residuals
from fgcal.solvers.camera.graph import GraphOptions, leave_out_residuals, solve_graph
from fgcal.solvers.camera.staged import solve_staged
from fgcal.solvers.core import choices, rounds
from fgcal.solvers.pipeline import SolveOptions, solve_problem
from tests.scenes import small_scene


@pytest.fixture(scope="module")
def solved():
    rng = np.random.default_rng(5)
    scene, Q = small_scene(rng, n=24)
    p = simulate_corner_problem(scene, Q, np.arange(24) < 20, rng, pixel_sigma_px=0.3)
    st = solve_staged(p)
    p = replace(p, initial={**p.initial, **st.transforms})
    init = {"markers": st.marker_map.T_target_marker}
    opts = GraphOptions(compute_covariance=False)
    return p, init, opts, solve_graph(p, opts, init)


def test_one_step_fold_refit_matches_full_re_solves(solved):
    p, init, opts, res = solved
    folds = choices.config_folds(p, k=4)
    one = leave_out_residuals(res, folds)
    full = {}
    for f in folds:
        cal = p.is_calibration.copy()
        cal[f] = False
        q = replace(p, is_calibration=cal)
        r = solve_graph(q, opts, init)
        full.update(prediction_residuals(r, q, [i for i in range(len(q.observations))
                                                if q.config_of_image[i] in set(f.tolist())]))
    assert sorted(one) == sorted(full) and len(one) == int(p.is_calibration.sum())
    rms = lambda d: np.array([np.sqrt(np.mean(np.sum(d[i] ** 2, axis=1))) for i in sorted(d)])   # noqa: E731
    a, b = rms(one), rms(full)
    assert np.median(np.abs(a / b - 1)) < 0.01
    assert abs(np.sqrt(np.mean(a ** 2)) / np.sqrt(np.mean(b ** 2)) - 1) < 0.03


def test_folds_group_configurations_and_need_enough_of_them(solved):
    p = solved[0]
    folds = choices.config_folds(p)
    assert sum(len(f) for f in folds) == int(p.is_calibration.sum())
    assert len(set(np.concatenate(folds))) == int(p.is_calibration.sum())
    few = replace(p, is_calibration=np.arange(p.n_configs) < 5)
    assert choices.config_folds(few) is None


def test_the_baseline_is_kept_unless_a_candidate_is_clearly_better(solved):
    p, init, opts, res = solved
    folds = choices.config_folds(p)
    same = solve_graph(p, opts, init, start=solution_of(res))
    c, chosen, ms = choices.choose("noise", [("declared", res), ("estimated", same)], folds, p.image_names)
    assert c.chosen == "declared" and chosen is res and len(ms) == int(p.is_calibration.sum())
    worse = solve_graph(p, replace(opts, joint_sigma_rad=1e-2), init)   # encoder prior 100x too loose
    c2, chosen2, _ = choices.choose("noise", [("loose", worse), ("declared", res)], folds, p.image_names)
    assert c2.chosen == "declared" and chosen2 is res
    rows = {r["candidate"]: r for r in c2.rows}
    assert rows["loose"]["mean_px"] > rows["declared"]["mean_px"] + rows["loose"]["se_px"]
    note = choices.choose("noise", [("declared", res)], None, p.image_names)[0]
    assert note.chosen == "declared" and "too few" in note.note


def solution_of(res):
    from fgcal.solvers.core.noise import kept_values

    return kept_values(res)


def test_warm_start_extends_to_a_new_variable():
    v0 = gtsam.Values()
    v0.insert(1, np.zeros(3))
    v0.insert(2, gtsam.Pose3())
    v0.insert(3, np.array([1.0]))
    start = gtsam.Values()
    start.insert(1, np.ones(3))
    start.insert(2, gtsam.Pose3(gtsam.Rot3(), np.array([0.1, 0, 0])))
    w = rounds.warm_start(v0, start)
    assert np.allclose(w.atVector(1), 1.0) and np.allclose(w.atPose3(2).translation(), [0.1, 0, 0])
    assert np.allclose(w.atVector(3), 1.0)                    # the new variable keeps its initial value
    other = gtsam.Values()
    other.insert(9, np.zeros(3))
    assert rounds.warm_start(v0, other) is None               # not a subset: cold start


def test_default_solve_records_its_choices_and_estimate(solved):
    p = solved[0]
    # one staged start for the three graphs (what solve_problem would solve three times); the two option cases
    # below test which choices run, not the verdict: no trust checks (their target-scale solve)
    staged = solve_problem(p, "staged", options=SolveOptions(check_camera=False, trust_checks=False))
    res = solve_problem(p, "graph", staged=staged)
    what = [c["what"] for c in res.metrics["choices"]]
    assert what == ["noise", "intrinsics", "outlier refit"]
    assert "used" in res.metrics["noise_estimation"]
    assert res.target_scale_evidence.sigma > 0
    quick = {"trust_checks": False}
    declared = solve_problem(p, "graph", staged=staged, options=replace(SolveOptions.from_keywords(
        estimate_noise=False, estimate_intrinsics=False), **quick))
    assert [c["what"] for c in declared.metrics["choices"]] == ["outlier refit"]
    asked = solve_problem(p, "graph", staged=staged, options=replace(SolveOptions.from_keywords(
        estimate_intrinsics=False), **quick))
    assert [c["what"] for c in asked.metrics["choices"]] == ["noise", "outlier refit"]   # intrinsics asked for


def test_replayed_choices_solve_like_the_default_without_its_cross_validation(solved):
    """A learning curve solves parts of a dataset with the choices made on all of it (replay_options): on the
    same problem the replay must give the default's solution, with no cross-validation run."""
    p = solved[0]
    rng = np.random.default_rng(1)                      # corners 3x noisier than declared: the estimate moves
    p = replace(p, observations=[replace(o, corners_px=o.corners_px + rng.normal(0, 0.85, o.corners_px.shape))
                                 for o in p.observations])
    options = SolveOptions(estimate_noise=True)         # the estimate used, whatever a CV would say
    res = solve_problem(p, "graph", options=options)
    chosen = {c["what"]: c["chosen"] for c in res.metrics["choices"]}
    assert chosen["noise"] == "estimated" and chosen["intrinsics"] == "declared camera", chosen
    assert res.replay.graph.pixel_sigma_px > 0.6 and res.replay.graph.estimate_intrinsics is False
    assert res.replay.refit_k == options.outliers.refit_k
    again = solve_problem(p, "graph", options=choices.replay_options(options, res.replay))
    assert again.metrics["choices"] == [] and "noise_estimation" not in again.metrics
    diff = np.abs(again.parameter_values - res.parameter_values) / res.parameter_sigmas
    assert np.nanmax(diff) < 0.01, np.nanmax(diff)


def test_a_failing_refined_intrinsics_candidate_loses_instead_of_crashing_the_solve(solved):
    """On data the readings do not fit, LM can drive the refined candidate's fy through zero (seen on rows shifted by
    one: InputError from the camera's own check); the declared camera must then stay, with the failure noted."""
    from fgcal.errors import InputError

    p, init, opts, _ = solved

    def graph_solve(g):  # noqa: ANN001, ANN202
        if g.estimate_intrinsics:
            raise InputError("camera fy must be > 0 [px], got -2067.6")
        return solve_graph(p, g, init)

    options = SolveOptions(estimate_noise=False, outliers=None, graph=opts)
    res, _, _ = choices.solve_graph_with_choices(p, options, graph_solve)
    c = next(c for c in res.metrics["choices"] if c["what"] == "intrinsics")
    assert c["chosen"] == "declared camera" and "fy must be > 0" in c["note"], c
    assert res.converged and res.replay.graph.estimate_intrinsics is False
