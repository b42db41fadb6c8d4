"""The hand-eye graph's tool-pose prior chosen by grouped k-fold CV on the calibration images (solvers.hand_eye_cv).

Corner-level simulated hand-eye-only problems (tests/test_handeye_only.py's grid target and views) with known
tool-pose noise: CV picks a stiff prior when the reported poses are nearly exact. With really noisy poses it
picks a loose one on this seed — not on every seed (docs/hand-eye.md: with 3 mm / 3 mrad of pose noise seeds 0
and 1 pick 1e-5, the held-out score through the noisy reported poses barely separates the priors).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fgcal.errors import InputError
from fgcal.kinematics.lie import exp_se3
from fgcal.kinematics.setup import get_setup
from fgcal.solvers.hand_eye.hand_eye_cv import one_standard_error, select_tool_prior
from fgcal.solvers.hand_eye.hand_eye_only import HandEyeProblem, refine_reprojection, solve_hand_eye_graph
from tests.test_handeye_only import CAMERA, TRUTH, grid_target, observe, target_views


def problem(seed: int, pose_sigma: float, m: int = 18, n_val: int = 4) -> HandEyeProblem:
    """Eye-to-hand, 0.2 px corners, reported poses with ``pose_sigma`` [m and rad] of noise per axis; the
    declared prior is 1 mm / 1 mrad whatever the truth (as the importers declare)."""
    rng = np.random.default_rng(seed)
    s, mm = get_setup("eye-to-hand"), grid_target()
    T_ct = target_views(rng, m)
    T_bt = s.T_base_tool(T_ct, *TRUTH["eye-to-hand"])
    T_report = T_bt @ exp_se3(rng.normal(0, pose_sigma, (m, 6)))
    ids, corners = [], []
    for T in T_ct:
        obs = observe(mm, T, rng, 0.2)
        ids.append(np.array(sorted(obs)))
        corners.append(np.stack([obs[i] for i in sorted(obs)]))
    return HandEyeProblem(s, CAMERA, mm, [f"img_{k}" for k in range(m)], T_report, ids, corners,
                          np.arange(m) < m - n_val, 0.2, 1e-3, 1e-3)


def test_nearly_exact_poses_get_a_stiff_prior():
    res = solve_hand_eye_graph(problem(0, 1e-5), loss="none", tool_pose_prior="cv")
    cv = res.tool_pose_prior_cv
    assert cv.chosen <= 1e-4                   # true 1e-5; the declared 1e-3 is 100x too loose
    assert res.options["tool_pose_prior"] == "cv" and res.options["tool_sigma_m"] == cv.chosen
    assert cv.mean_px[0] < cv.mean_px[-1]           # the loosest prior overfits the poses


def test_really_noisy_poses_do_not_get_the_stiffest_prior():
    res = solve_hand_eye_graph(problem(3, 3e-3), loss="none", tool_pose_prior="cv")
    cv = res.tool_pose_prior_cv
    assert cv.chosen >= 1e-3                   # true 3e-3
    assert cv.mean_px[-1] < cv.mean_px[0] - cv.se_px[0]


def test_declared_sigmas_are_used_by_default_and_add_no_cv():
    res = solve_hand_eye_graph(problem(4, 1e-4, m=8, n_val=2), loss="none")
    assert res.tool_pose_prior_cv is None and res.options["tool_sigma_m"] == 1e-3


def test_undeclared_sigmas_are_chosen_by_cv_by_default():
    p = replace(problem(4, 1e-4, m=14, n_val=2), tool_sigma_m=None, tool_sigma_rad=None)
    res = solve_hand_eye_graph(p, loss="none")
    assert res.options["tool_pose_prior"] == "cv"
    assert res.options["tool_sigma_m"] == res.metrics["tool_pose_prior_cv"]["chosen_sigma"]


def test_held_tool_poses_are_the_reprojection_refinement():
    """Sigma 0 keeps the reported poses as constants: the graph is then the closed form + refinement estimator
    (the same minimum from the same start), and its poses do not move."""
    p = replace(problem(5, 3e-4, m=10, n_val=2), tool_sigma_m=0.0, tool_sigma_rad=0.0)
    res = solve_hand_eye_graph(p, loss="none")
    s = p.setup
    X_b, X_t, info = refine_reprojection(p, res.transforms[s.base_side] @ exp_se3(np.full(6, 1e-3)),
                                         res.transforms[s.tool_side], loss="none")
    assert res.metrics["tool_poses_held"] and res.metrics["tool_pose_correction_mean_mm"] == 0.0
    assert info["status"] == "converged"
    np.testing.assert_allclose(X_b, res.transforms[s.base_side], atol=1e-7)
    np.testing.assert_allclose(X_t, res.transforms[s.tool_side], atol=1e-7)
    loose = solve_hand_eye_graph(replace(p, tool_sigma_m=1e-3, tool_sigma_rad=1e-3), loss="none")
    assert loose.metrics["tool_pose_correction_mean_mm"] > 1e-3     # a real prior lets them move


def test_paired_one_standard_error_rule_prefers_the_stronger_prior():
    rng = np.random.default_rng(0)
    common = rng.normal(5.0, 2.0, 40)                      # per-image spread shared by every candidate
    noisy = np.stack([common + 0.02 + np.tile([0.3, -0.3], 20), common, common + 0.5])
    best, chosen, mean, se = one_standard_error(noisy)
    assert (best, chosen) == (1, 0) and se[1] == 0      # 0.02 px worse, paired SE ~0.05: the stronger prior
    best, chosen, _, _ = one_standard_error(np.stack([common + 0.5, common, common + 0.6]))
    assert (best, chosen) == (1, 1)                     # a consistent 0.5 px loss is not within noise


def test_bad_input_is_named():
    p = problem(2, 1e-4, m=6, n_val=2)
    with pytest.raises(InputError, match="tool_pose_prior must be one of"):
        solve_hand_eye_graph(p, tool_pose_prior="bogus")
    with pytest.raises(InputError, match="choose one"):
        solve_hand_eye_graph(p, tool_pose_prior="cv", estimate_noise=True)
    res = solve_hand_eye_graph(p, tool_pose_prior="cv", loss="none")       # 4 calibration images: 4 folds of 1
    assert res.metrics["tool_pose_prior_cv"]["k"] == 4
    small = problem(2, 1e-4, m=5, n_val=2)                                   # 3: no CV possible
    res = solve_hand_eye_graph(small, tool_pose_prior="cv", loss="none")
    assert res.options["tool_sigma_m"] == 0 and "tool_pose_prior_cv" not in res.metrics
    assert any("too few to choose it by cross-validation" in w for w in res.warnings)
    assert res.warnings.codes == ("tool_pose_prior_held",) and res.metrics["warning_codes"] == list(res.warnings.codes)
    with pytest.raises(InputError, match="calibration images are too few"):
        select_tool_prior(lambda s: None, lambda r: {}, p.image_names, None)
    with pytest.raises(InputError, match="finite and >= 0"):
        select_tool_prior(lambda s: None, lambda r: {}, p.image_names, [()] * 4, grid=(1e-3, -1e-4))
    undeclared = replace(p, tool_sigma_m=None, tool_sigma_rad=None)
    with pytest.raises(InputError, match="declares no tool-pose sigmas"):
        solve_hand_eye_graph(undeclared, tool_pose_prior="declared")
    with pytest.raises(InputError, match="held exactly"):
        solve_hand_eye_graph(replace(p, tool_sigma_m=0.0, tool_sigma_rad=0.0), estimate_noise=True)


def test_cli_option_reaches_the_result_file(tmp_path):
    import yaml

    from fgcal.cli.main import main
    from tests.test_handeye_only import make_dataset

    root, _ = make_dataset(tmp_path / "he", m=9, seed=2, declare_tool_sigma=False)
    # the tool-pose prior is the point: the intrinsics are kept (no intrinsics CV, half the time)
    assert main(["solve", str(root), "--out", str(tmp_path / "r"), "--fixed-intrinsics", "-q"]) == 0   # auto -> cv
    data = yaml.safe_load((tmp_path / "r" / "calibration.yaml").read_text())
    cv = data["metrics"]["tool_pose_prior_cv"]
    assert cv["chosen_sigma"] in cv["sigmas"] and len(cv["mean_px"]) == 8 and cv["sigmas"][0] == 0.0
    assert data["options"]["tool_pose_prior"] == "cv"
    declared, _ = make_dataset(tmp_path / "he2", m=9, seed=2)
    assert main(["solve", str(declared), "--out", str(tmp_path / "r2"), "--tool-pose-prior", "cv", "--fixed-intrinsics",
                 "-q"]) == 0
    assert yaml.safe_load((tmp_path / "r2" / "calibration.yaml").read_text())["options"]["tool_pose_prior"] == "cv"


def test_cv_folds_keep_the_images_of_one_pose_together():
    from fgcal.solvers.hand_eye.hand_eye_only import image_folds

    p = replace(problem(1, 1e-4, m=14, n_val=2), pose_id=np.repeat(np.arange(7), 2))    # two images per robot pose
    folds = image_folds(p)
    pose = dict(zip(p.image_names, p.pose_id, strict=True))
    assert len(folds) == 5 and sorted(n for f in folds for n in f) == sorted(p.image_names[:12])
    assert all(not ({pose[n] for n in a} & {pose[n] for n in b}) for a in folds for b in folds if a is not b)


def test_the_cv_runs_once_per_solve_and_the_outlier_stages_reuse_its_choice(monkeypatch):
    import fgcal.solvers.hand_eye.hand_eye_only as he

    calls = []
    real = he.select_tool_prior
    monkeypatch.setattr(he, "select_tool_prior", lambda *a, **k: calls.append(1) or real(*a, **k))
    p = replace(problem(6, 1e-4, m=14, n_val=2), tool_sigma_m=None, tool_sigma_rad=None)
    T = p.T_base_tool.copy()
    T[3] = T[3] @ exp_se3(np.r_[0.05, 0, 0, 0.04, 0, 0])        # a gross pose error: the refit runs
    res = he.solve_hand_eye_problem(replace(p, T_base_tool=T), "graph", {"loss": "none"})
    out = res.metrics["outliers"]
    assert out.get("images_dropped") or out.get("images_kept_after_cv")      # the refit and its check did solve
    assert len(calls) == 1 and res.options["tool_pose_prior"] == "cv"
    assert res.metrics["tool_pose_prior_cv"]["chosen_sigma"] == res.options["tool_sigma_m"]


def test_options_a_method_cannot_honour_are_named():
    from fgcal.solvers.core.outliers import OutlierOptions
    from fgcal.solvers.hand_eye.hand_eye_only import check_hand_eye_options, solve_hand_eye_problem

    p = problem(7, 1e-4, m=8, n_val=2)
    with pytest.raises(InputError, match=r"option\(s\) loss='cauchy', max_iterations=5 apply to the hand-eye graph "
                                         r"only, not to method 'staged'"):
        solve_hand_eye_problem(p, "staged", {"loss": "cauchy", "max_iterations": 5})
    assert isinstance(check_hand_eye_options({"outliers": True})["outliers"], OutlierOptions)
    with pytest.raises(InputError, match="outliers must be an OutlierOptions, True .* got 'yes'"):
        check_hand_eye_options({"outliers": "yes"})


def test_images_put_back_keep_their_original_order():
    from fgcal.solvers.core.outliers import Rejections, _drop_images, _restore_images

    p = problem(8, 1e-4, m=8, n_val=2)
    rej = Rejections({}, 0, [])
    drop = np.zeros(8, bool)
    drop[[1, 4]] = True
    q = _drop_images(p, drop, rej)
    assert len(q.image_names) == 6 and list(q.pose_id) == [0, 2, 3, 5, 6, 7]
    back = _restore_images(q, rej.dropped, list(p.image_names))
    assert back.image_names == p.image_names and list(back.pose_id) == list(p.pose_id)
    np.testing.assert_array_equal(back.T_base_tool, p.T_base_tool)
    np.testing.assert_array_equal(back.is_calibration, p.is_calibration)
    assert all(np.array_equal(a, b) for a, b in zip(back.marker_ids, p.marker_ids, strict=True))


def test_noise_estimation_without_declared_tool_sigmas_starts_from_a_millimetre():
    p = replace(problem(9, 3e-4, m=12, n_val=2), tool_sigma_m=None, tool_sigma_rad=None)
    res = solve_hand_eye_graph(p, loss="none", estimate_noise=True)
    est = res.metrics["noise_estimation"]
    assert "tool_pose_prior_cv" not in res.metrics
    assert est["groups"]["tool_position"]["declared"] == 1e-3       # the documented start
    assert res.options["tool_sigma_m"] == est["groups"]["tool_position"]["estimated"]


def test_fold_solves_from_the_shared_start_reach_their_own_minimum():
    """The CV's fold solves start from one held-pose refinement of all calibration images (fold_settings): each
    fold still converges to its own minimum — its cost no higher than from the fold's own staged start — and
    a given start is refused where the result would be reported (frames to check)."""
    from fgcal.solvers.hand_eye.hand_eye_only import GraphSettings, fold_settings

    p = problem(7, 2e-4, m=16, n_val=3)
    settings = GraphSettings(loss="none")
    fold = fold_settings(p, settings)
    assert fold.start is not None and fold_settings(p, fold) is fold
    mask = p.is_calibration & (np.arange(len(p.image_names)) >= 4)         # a fold: the first 4 images left out
    q = replace(p, is_calibration=mask)
    own, shared = settings.solve(q), fold.solve(q)
    assert own.converged and shared.converged and len(shared.history) <= len(own.history)
    assert shared.history[-1].cost <= own.history[-1].cost * (1 + 1e-6)
    assert "staged_reprojection_rms_px" not in shared.metrics and "staged_reprojection_rms_px" in own.metrics
    with pytest.raises(InputError, match="start is for internal solves only"):
        solve_hand_eye_graph(q, start=fold.start, check_frames=True)


@pytest.mark.parametrize("case", ["held poses", "free poses", "refined intrinsics", "an image kept"])
def test_one_step_folds_agree_with_re_solved_folds(case):
    """Each hand-eye CV (tool-pose prior: held / free poses; intrinsics: refined; image rejections: a graph with an
    image the folds never leave out) scores a fold by one Gauss–Newton step from the candidate's solution
    (leave_out_image_rms): within 2 % of the fold solved again from scratch."""
    from fgcal.solvers.hand_eye.hand_eye_only import image_folds, image_scores, leave_out_image_rms

    p = problem(8, 1e-4, m=14, n_val=2)
    sigma = 0.0 if case == "held poses" else 1e-3
    p = replace(p, tool_sigma_m=sigma, tool_sigma_rad=sigma)
    intr = case == "refined intrinsics"
    score = p
    if case == "an image kept":     # the score problem leaves out image 0: it stays in every fold's training set
        score = replace(p, is_calibration=p.is_calibration & (np.arange(len(p.image_names)) != 0))

    def solve(q):  # noqa: ANN001, ANN202
        return solve_hand_eye_graph(q, loss="none", estimate_noise=False, tool_pose_prior="declared",
                                    estimate_intrinsics=intr, check_frames=None if q is not p else True)
    res = solve(p)
    folds = image_folds(score)
    one, full = leave_out_image_rms(res, score, folds), {}
    if case == "held poses":    # an internal solve (a given start) is linearised by its folds, then keeps only that
        inner = solve_hand_eye_graph(p, loss="none", estimate_noise=False, tool_pose_prior="declared",
                                     check_frames=None,
                                     start=(res.transforms[p.setup.base_side], res.transforms[p.setup.tool_side]))
        assert inner.solve_state.linear is None and inner.solve_state.hand_eye_graph is not None
        assert leave_out_image_rms(inner, score, folds).keys() == one.keys()
        assert inner.solve_state.linear is not None and inner.solve_state.hand_eye_graph is None
    for f in folds:
        fold = solve(replace(p, is_calibration=p.is_calibration & ~np.isin(p.image_names, list(f))))
        idx = [i for i, n in enumerate(p.image_names) if n in f]
        full.update(zip(idx, image_scores(p, fold, idx), strict=True))
    assert sorted(one) == sorted(full) == list(score.indices(calibration=True))
    rel = np.array([one[i] / full[i] - 1 for i in one])
    assert np.max(np.abs(rel)) < 0.02, rel


def test_a_borderline_declared_camera_margin_is_scored_on_re_solved_folds(monkeypatch):
    """The intrinsics trust check's ratio and bound: from the one-step folds, but re-scored on re-solved folds
    (resolved_image_rms) when the bound is close enough to 1 that the one-step folds' bias (1-6 % low on the real
    ChArUco set) could decide the verdict; the choice itself is not touched."""
    import fgcal.solvers.hand_eye.hand_eye_only as H

    assert H._margin_is_borderline({"declared_over_refined": 1.9, "declared_over_refined_lower": 0.995})
    assert not H._margin_is_borderline({"declared_over_refined": 1.9, "declared_over_refined_lower": 1.2})
    assert not H._margin_is_borderline({"declared_over_refined": 1.2, "declared_over_refined_lower": 1.0})
    wrong = replace(CAMERA, fx=1.05 * CAMERA.fx, fy=1.05 * CAMERA.fy)
    p = replace(problem(3, 1e-5, m=10, n_val=2), camera=wrong)
    scores: list[dict] = []
    resolved = H.resolved_image_rms
    monkeypatch.setattr(H, "_margin_is_borderline", lambda margin: True)
    monkeypatch.setattr(H, "resolved_image_rms", lambda *a: scores.append(resolved(*a)) or scores[-1])
    c, _ = H.intrinsics_cv(p, H.GraphSettings(), 0.0, 0.0)
    row = c.rows[1]
    assert c.chosen == "refined intrinsics" and row["declared_margin_folds"] == "re-solved" and len(scores) == 2
    common = sorted(set(scores[0]) & set(scores[1]))
    ref = H.declared_margin(np.array([[s[i] for i in common] for s in scores]))
    assert row["declared_over_refined"] == pytest.approx(ref["declared_over_refined"], rel=1e-9)
    assert row["declared_over_refined_lower_one_step"] != row["declared_over_refined_lower"]


def test_the_shared_computations_of_one_solve_change_no_result():
    """hand_eye_memo: a default solve shares PnP per image, the staged solves and converged LM solutions between
    its variants; warm starts move a solution only within LM's tolerance. The same solve without sharing (each
    internal solve from its own start, as before) gives the same choices and hand-eye."""
    import fgcal.solvers.hand_eye.hand_eye_only as H
    from fgcal.solvers.hand_eye.hand_eye_memo import SolveMemo

    class _Sink(dict):
        def __setitem__(self, key: object, value: object) -> None:
            pass

    class Forgetful(SolveMemo):     # keeps nothing: every lookup misses, nothing warm-starts
        def get(self, cache: str, key: bytes) -> None:
            return None

        def __setattr__(self, name: str, value: object) -> None:
            super().__setattr__(name, _Sink() if name in ("pnp", "staged", "lm", "starts", "warm") else value)

    p = problem(5, 2e-4, m=10, n_val=2)
    memo = SolveMemo()
    shared = H.solve_hand_eye_problem(replace(p, memo=memo), "graph", {"outliers": None})
    assert memo.counts["pnp hit"] > 0 and memo.counts["lm hit"] > 0
    alone = H.solve_hand_eye_problem(replace(p, memo=Forgetful()), "graph", {"outliers": None})
    assert [c["chosen"] for c in shared.metrics["choices"]] == [c["chosen"] for c in alone.metrics["choices"]]
    for name in shared.transforms:
        assert np.allclose(shared.transforms[name], alone.transforms[name], atol=1e-6), name
    assert shared.validation_reprojection_rms_px == pytest.approx(
        alone.validation_reprojection_rms_px, abs=1e-4)


@pytest.mark.parametrize("case", ["noisy poses", "camera misfit"])
def test_free_pose_candidates_by_one_gauss_newton_step_agree_with_converged_ones(monkeypatch, case):
    """The tool-pose prior CV's sigma > 0 candidates are one Gauss–Newton step each from the held-pose solution
    (one linearisation for all, hand_eye_sigma_steps): their CV table within 2 % of converged candidates' (each an
    LM solve), the same choice, and the final solve at the chosen sigma the same converged LM."""
    import fgcal.solvers.hand_eye.hand_eye_only as H

    p = replace(problem(10, 1e-3, m=8, n_val=1), tool_sigma_m=None, tool_sigma_rad=None)
    if case == "camera misfit":     # the declared fx, fy 5 % off: the free poses absorb it, far from their reports
        p = replace(problem(3, 1e-5, m=9, n_val=1), tool_sigma_m=None, tool_sigma_rad=None,
                    camera=replace(CAMERA, fx=1.05 * CAMERA.fx, fy=1.05 * CAMERA.fy))
    steps = solve_hand_eye_graph(p, tool_pose_prior="cv", check_frames=None)
    monkeypatch.setattr(H, "SIGMA_STEPS", False)
    lm = solve_hand_eye_graph(p, tool_pose_prior="cv", check_frames=None)
    a, b = steps.metrics["tool_pose_prior_cv"], lm.metrics["tool_pose_prior_cv"]
    assert a["sigmas"] == b["sigmas"] and a["chosen_sigma"] == b["chosen_sigma"]
    assert a["mean_px"][0] == b["mean_px"][0]                      # sigma 0: the converged held solve in both
    np.testing.assert_allclose(a["mean_px"], b["mean_px"], rtol=0.02)
    assert np.max(np.abs(np.array(a["mean_px"]) / b["mean_px"] - 1)) > 1e-6    # the steps ran (not LM again)
    assert steps.converged
    for name in steps.transforms:
        np.testing.assert_allclose(steps.transforms[name], lm.transforms[name], atol=1e-6)


def test_a_sigma_step_that_cannot_be_solved_is_a_failed_candidate():
    """hand_eye_sigma_steps: an indeterminate step (gtsam refuses the linear system) is a candidate that did not
    converge (choose lists it, never picks it), not an exception; sigma 0 is the held solve, not a step."""
    from fgcal.solvers.hand_eye.hand_eye_sigma_steps import SigmaSteps

    class Indeterminate:
        def optimize(self) -> None:
            raise RuntimeError("Indeterminant linear system detected while working near variable 1")

    steps = SigmaSteps.__new__(SigmaSteps)      # only the step's linear system matters here
    steps.values0, steps.linear0 = None, None
    steps._at = lambda linear, sigma: Indeterminate()
    step = steps.candidate(1e-3)
    assert not step.converged and step.sigma == 1e-3
    with pytest.raises(ValueError, match="needs sigma > 0, got 0"):
        steps.candidate(0.0)


def test_re_solved_folds_stop_at_a_looser_tolerance_and_restore_the_solvers_own(monkeypatch):
    """resolved_image_rms with the problem's memo: each fold's LM stopped at RESOLVED_FOLD_TOLERANCE (the left-out
    images' RMS within 1 % of folds solved to the solver's 1e-8 from their own start, without a memo); the memo's
    tolerance restored afterwards, for the solves after the CV."""
    import fgcal.solvers.hand_eye.hand_eye_only as H
    from fgcal.solvers.hand_eye.hand_eye_memo import SolveMemo

    wrong = replace(CAMERA, fx=1.03 * CAMERA.fx, fy=1.03 * CAMERA.fy)
    p = replace(problem(3, 1e-5, m=10, n_val=2), camera=wrong, tool_sigma_m=0.0, tool_sigma_rad=0.0)
    folds = H.image_folds(p)
    settings = H.GraphSettings(estimate_intrinsics=True)
    q = replace(p, memo=SolveMemo())
    fold = H.fold_settings(q, settings)
    fold.solve(q)                   # the candidate: the first fold starts at its solution
    tols: list[float] = []
    lm = H.levenberg_marquardt
    monkeypatch.setattr(H, "levenberg_marquardt", lambda g, v, n, tol, *a: tols.append(tol) or lm(g, v, n, tol, *a))
    loose = H.resolved_image_rms(q, fold.solve, folds)
    assert tols and set(tols) == {H.RESOLVED_FOLD_TOLERANCE} and H.RESOLVED_FOLD_TOLERANCE > 1e-8
    assert q.memo.relative_tolerance == 1e-8
    tols.clear()
    fold.solve(replace(q, tool_sigma_m=1e-4, tool_sigma_rad=1e-4))     # a solve after the CV: the solver's stop
    assert set(tols) == {1e-8}
    tols.clear()
    tight = H.resolved_image_rms(p, settings.solve, folds)
    assert set(tols) == {1e-8} and sorted(loose) == sorted(tight) and loose
    rel = np.array([loose[i] / tight[i] - 1 for i in loose])
    assert np.max(np.abs(rel)) < 0.01, rel
