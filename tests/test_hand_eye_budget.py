"""What keeps the default hand-eye-only solve within issue 18's budget (docs/hand-eye.md, docs/speed.md section 16)
without moving what it returns: refit candidates solved provisionally (a looser LM stop that must end their solves,
and the returned one solved again to the solver's 1e-8 with its frame check), the intrinsics CV run before the
declared camera's refit stage (skipped when refined intrinsics win), the CVs' held-pose start reused as the
sigma-0 / declared candidate, and left-out images scored without residual tables.
"""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

import fgcal
import fgcal.solvers.hand_eye.hand_eye_only as H
from fgcal.solvers.hand_eye.hand_eye_memo import SolveMemo
from tests.test_hand_eye_cv import problem
from tests.test_handeye_only import CAMERA, make_dataset
from tests.test_refit_cv import HAND_EYE, refit_choice
from tests.test_refit_cv import hand_eye as hand_eye  # noqa: F401 - the contaminated refit fixture


def record_lm(monkeypatch) -> list[tuple[float, list, object]]:
    """Every LM solve of the hand-eye graph: (tolerance, cost history, the initial values)."""
    calls: list[tuple[float, list, object]] = []
    lm = H.levenberg_marquardt

    def recorded(graph, values, n, tol, *a):  # noqa: ANN001, ANN202
        out = lm(graph, values, n, tol, *a)
        calls.append((tol, [h.cost for h in out[1]], values))
        return out
    monkeypatch.setattr(H, "levenberg_marquardt", recorded)
    return calls


def test_refit_candidates_stop_early_and_the_returned_one_is_solved_to_the_solvers_tolerance(hand_eye, monkeypatch):  # noqa: F811
    """The contaminated set keeps the 4 σ refit: its candidates (4 σ, 8 σ) are solved to CANDIDATE_TOLERANCE — the
    stop trips (the candidates' last relative decrease is below it but above 1e-8: a 1e-8 solve would have gone on)
    — and the returned 4 σ candidate is solved again to 1e-8 from there (the stop does not apply to it), with its
    frame check: the same result as candidates solved to 1e-8 (the reference), within 1e-6 relative."""
    opts = H.check_hand_eye_options(HAND_EYE)
    calls = record_lm(monkeypatch)
    res = H.solve_hand_eye_problem(hand_eye[1], "graph", opts)
    loose = [h for tol, h, _ in calls if tol == H.CANDIDATE_TOLERANCE]
    assert H.CANDIDATE_TOLERANCE > 1e-8 and loose
    last = [(h[-2] - h[-1]) / h[-2] for h in loose if len(h) > 2]
    assert any(1e-8 < d < H.CANDIDATE_TOLERANCE for d in last), last            # the loose stop ended a solve
    h = [it.cost for it in res.history]
    assert res.converged and (h[-2] - h[-1]) / h[-2] <= 1e-8 and res.frame_check is not None
    assert not res.solve_state.provisional
    assert refit_choice(res)["chosen"] == "4 robust σ (declared)" and res.metrics["outliers"]["corners_dropped"]
    monkeypatch.setattr(H, "CANDIDATE_TOLERANCE", 1e-8)
    ref = H.solve_hand_eye_problem(hand_eye[1], "graph", opts)
    assert refit_choice(ref)["chosen"] == refit_choice(res)["chosen"]
    assert res.metrics["outliers"] == ref.metrics["outliers"]
    for k in ("reprojection_rms_px", "validation_reprojection_rms_px"):
        assert res.metrics[k] == pytest.approx(ref.metrics[k], rel=1e-6)
    for name, T in res.transforms.items():
        assert np.allclose(T, ref.transforms[name], atol=1e-7), name
    rows, ref_rows = refit_choice(res)["rows"], refit_choice(ref)["rows"]
    assert [r["mean_px"] for r in rows] == pytest.approx([r["mean_px"] for r in ref_rows], rel=1e-4)


@pytest.fixture(scope="module")
def wrong_camera(tmp_path_factory):
    """The bench's rendered eye-in-hand set with the declared fx, fy 5 % off (refined intrinsics win)."""
    wrong = {**CAMERA.to_dict(), "fx": 1.05 * CAMERA.fx, "fy": 1.05 * CAMERA.fy}
    root, _ = make_dataset(tmp_path_factory.mktemp("fx5"), m=24, seed=0, declare_tool_sigma=False,
                           yaml_extra={"camera": wrong})
    return fgcal.hand_eye_problem(fgcal.load_dataset(root))[0]


def test_refined_intrinsics_chosen_first_skip_the_declared_cameras_refit(wrong_camera, monkeypatch):
    """The intrinsics CV runs right after the declared camera's robust solve; refined intrinsics chosen, the
    declared camera's refit stage is not run (fewer LM solves) and the result is the one of the pipeline run to
    its end — the choice, its CV table and the returned solution identical; only the declared row's hand-eye 1σ
    comes from the robust solve (within 5 % here)."""
    calls = record_lm(monkeypatch)
    res = H.solve_hand_eye_problem(wrong_camera, "graph", {})
    n_early = len(calls)
    first = H._intrinsics_first

    def never_stop(*a) -> bool:  # noqa: ANN002
        first(*a)
        return False
    monkeypatch.setattr(H, "_intrinsics_first", never_stop)
    calls.clear()
    full = H.solve_hand_eye_problem(wrong_camera, "graph", {})
    assert n_early < len(calls)
    c, c_full = ({c["what"]: c for c in r.metrics["choices"]}["intrinsics"] for r in (res, full))
    assert c["chosen"] == c_full["chosen"] == "refined intrinsics"
    for r, r_full in zip(c["rows"], c_full["rows"], strict=True):
        for k in ("mean_px", "se_px", "declared_over_refined", "declared_over_refined_lower"):
            assert r.get(k) == r_full.get(k), k
    assert c["rows"][1]["hand_eye_sigma_mm"] == c_full["rows"][1]["hand_eye_sigma_mm"]
    sd, sd_full = c["rows"][0]["hand_eye_sigma_mm"], c_full["rows"][0]["hand_eye_sigma_mm"]
    assert sd.keys() == sd_full.keys() and all(abs(sd[k] / sd_full[k] - 1) < 0.05 for k in sd)
    assert res.validation_reprojection_rms_px == full.validation_reprojection_rms_px
    assert res.verdict.status == full.verdict.status
    for name, T in res.transforms.items():
        assert np.array_equal(T, full.transforms[name]), name


def test_the_held_start_is_the_sigma_0_candidates_solution(monkeypatch):
    """With a memo the CVs' held-pose start (fold_settings) is kept as the held graph's LM solution: the tool-pose
    prior CV's sigma 0 candidate does not run LM again from its own minimum (one held-pose LM solve in all)."""
    p = replace(problem(0, 1e-5, m=14, n_val=2), tool_sigma_m=None, tool_sigma_rad=None, memo=SolveMemo())
    calls = record_lm(monkeypatch)
    res = H.solve_hand_eye_graph(p, loss="none", tool_pose_prior="cv", check_frames=None)
    held = [h for _, h, v in calls if not any(chr(gtsam.Symbol(k).chr()) == "e" for k in v.keys())]
    assert len(held) == 1 and len(held[0]) > 2 and res.converged


def test_left_out_images_are_scored_as_their_residual_tables_are():
    """_image_rms is reprojection(...).rms() to the bit; the memo's target points are shared and read-only."""
    p = replace(problem(2, 1e-4, m=8, n_val=2), memo=SolveMemo())
    X_b, X_t = H.solve_hand_eye_staged(p).result.transforms.values()
    for i in range(len(p.image_names)):
        assert H._image_rms(p, X_b, X_t, i, p.camera, p.marker_map) == H.reprojection(p, X_b, X_t, [i]).rms()
    pts = H._target_points(p, 0)
    assert pts is H._target_points(p, 0) and not pts.flags.writeable
    assert np.array_equal(pts, p.marker_map.corners_target(list(p.marker_ids[0])))


def test_re_solved_folds_start_at_their_one_step_solution(monkeypatch):
    """resolved_image_rms with the candidate's one-step fold solutions as starts (leave_out_image_rms keeps them,
    ``solve_state.fold_steps``): fewer fold LM iterations than from the previous fold's solution, the left-out RMS
    within 1 % of folds solved to 1e-8 from their own start (no memo)."""
    wrong = replace(CAMERA, fx=1.03 * CAMERA.fx, fy=1.03 * CAMERA.fy)
    p = replace(problem(3, 1e-5, m=10, n_val=2), camera=wrong, tool_sigma_m=0.0, tool_sigma_rad=0.0)
    folds = H.image_folds(p)
    settings = H.GraphSettings(estimate_intrinsics=True)
    tight = H.resolved_image_rms(p, settings.solve, folds)
    runs = {}
    for started in (False, True):
        q = replace(p, memo=SolveMemo())
        fold = H.fold_settings(q, settings)
        cand = fold.solve(q)
        H.leave_out_image_rms(cand, q, folds)
        assert sorted(cand.solve_state.fold_steps) == sorted(frozenset(f) for f in folds)
        calls = record_lm(monkeypatch)
        runs[started] = H.resolved_image_rms(q, fold.solve, folds, cand.solve_state.fold_steps if started else None)
        runs[started, "iterations"] = sum(len(h) - 1 for _, h, _ in calls)
        monkeypatch.undo()
    assert runs[True, "iterations"] < runs[False, "iterations"]
    assert sorted(runs[True]) == sorted(tight) and tight
    rel = np.array([runs[True][i] / tight[i] - 1 for i in tight])
    assert np.max(np.abs(rel)) < 0.01, rel


def test_a_graph_solved_again_returns_its_result_and_its_linearisation():
    """SolveMemo.results / .linear (docs/speed.md section 20): an internal solve of a graph solved before returns that
    result (its one-step fold scores kept), and a returned solve linearises at a CV candidate's solution once. The
    default solve with them and with both built again each time: the same result to the bit."""
    class _Sink(dict):
        def __setitem__(self, key: object, value: object) -> None:
            pass

    class Rebuilds(SolveMemo):      # shares the LM solutions as before; results and linearisations built again
        def __setattr__(self, name: str, value: object) -> None:
            super().__setattr__(name, _Sink() if name in ("results", "linear") else value)

    p = replace(problem(0, 1e-5, m=8, n_val=2), tool_sigma_m=None, tool_sigma_rad=None)
    memo, again = SolveMemo(), Rebuilds()
    res = H.solve_hand_eye_problem(replace(p, memo=memo), "graph", {"outliers": None})
    ref = H.solve_hand_eye_problem(replace(p, memo=again), "graph", {"outliers": None})
    assert memo.counts["results hit"] >= 1 and memo.counts["left-out hit"] >= 1 and memo.counts["linear hit"] >= 1
    assert again.counts["results hit"] == again.counts["left-out hit"] == again.counts["linear hit"] == 0
    assert again.counts["linear miss"] > memo.counts["linear miss"]
    assert res.metrics["choices"] == ref.metrics["choices"]
    assert res.metrics["tool_pose_prior_cv"] == ref.metrics["tool_pose_prior_cv"]
    assert np.array_equal(res.parameter_sigmas, ref.parameter_sigmas)
    assert res.validation_reprojection_rms_px == ref.validation_reprojection_rms_px
    for name, T in res.transforms.items():
        assert np.array_equal(T, ref.transforms[name]), name
