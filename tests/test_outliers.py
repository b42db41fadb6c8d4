"""Outlier stages around the graph (issue 12): gating by the initial solution, refit, marker rejection."""

from dataclasses import replace

import numpy as np
import pytest

from fgcal.errors import InputError
from fgcal.factors.robust import Loss
from fgcal.kinematics.setup import MeasurementType
from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.core.outliers import DROPPED_SIGMA_PX, OutlierOptions, Rejections, reject_image, robust_sigma
from fgcal.solvers.pipeline import SolveOptions, solve_problem
from fgcal.vision.observations import ImageCorners
from tests.scenes import small_scene

POSE = MeasurementType.POSE


def contaminate(problem, fraction, rng):
    """Displace ``fraction`` of the calibration corners by 20–50 px (random direction)."""
    obs, n = list(problem.observations), 0
    for i in problem.images_of(calibration=True):
        o = obs[i]
        bad = rng.random(o.corners_px.shape[:2]) < fraction
        ang = rng.uniform(0, 2 * np.pi, bad.shape)
        shift = np.stack([np.cos(ang), np.sin(ang)], -1) * (rng.uniform(20, 50, bad.shape) * bad)[..., None]
        obs[i] = ImageCorners(o.marker_ids, o.corners_px + shift, o.sigma_px)
        n += int(bad.sum())
    return replace(problem, observations=obs), n


@pytest.fixture(scope="module")
def solved():
    """A clean cell and the same with 20 % of its calibration corners displaced; the dirty one solved by the
    graph alone (Huber) and with the default outlier stages, from one shared staged solve."""
    rng = np.random.default_rng(5)
    scene, Q = small_scene(rng, n=24)
    clean = simulate_corner_problem(scene, Q, np.arange(24) < 18, rng, pixel_sigma_px=0.3)
    dirty, n_bad = contaminate(clean, 0.2, np.random.default_rng(6))
    staged = solve_problem(dirty, "staged")
    return (solve_problem(clean, "graph"),
            solve_problem(dirty, "graph", staged=staged, options=SolveOptions(outliers=None)),
            solve_problem(dirty, "graph", staged=staged), n_bad)


def test_outlier_stages_bring_20_percent_back_near_clean(solved):
    ref, huber, robust, n_bad = solved
    e = {k: r.camera_evaluation.vs_truth.position_mean_mm for k, r in
         (("clean", ref), ("huber", huber), ("robust", robust))}
    assert e["robust"] < 1.3 * e["clean"] and e["robust"] < e["huber"]
    dropped = robust.metrics["outliers"]["corners_dropped"]
    assert 0.9 * n_bad <= sum(dropped.values()) <= 1.1 * n_bad          # about every displaced corner, few others
    assert any("initial gate" in why for _, why in robust.skipped)


def test_clean_data_lose_nothing(solved):
    assert solved[0].metrics["outliers"] == {"corners_dropped": {}, "markers_dropped": 0}


def test_reject_zero_weights_corners_and_drops_markers():
    obs = ImageCorners(np.array([3, 7]), np.zeros((2, 4, 2)), np.full((2, 4), 0.5))
    rej = Rejections({}, 0, [])
    residuals = {(3, 0): 40.0, (7, 0): 30.0, (7, 1): 25.0, (7, 2): 9.0}
    # marker 7 keeps 2 of 4 corners (< 3): dropped whole; marker 3 keeps 3: its bad corner gets zero weight
    out = reject_image(obs, residuals, 10.0, "img", "test", 3, rej)
    assert out.marker_ids.tolist() == [3]
    assert out.sigma_px[0, 0] == DROPPED_SIGMA_PX and np.all(out.sigma_px[0, 1:] == 0.5)
    assert rej.corners == {"test": 3} and rej.markers == 1 and len(rej.skipped) == 2
    # without marker rejection both markers stay, 3 corners at zero weight
    kept = reject_image(obs, residuals, 10.0, "img", "test", 0, Rejections({}, 0, []))
    assert kept.marker_ids.tolist() == [3, 7] and int((kept.sigma_px == DROPPED_SIGMA_PX).sum()) == 3


def test_robust_sigma_and_options():
    r = np.hypot(*np.random.default_rng(0).normal(0, 1.0, (2, 20000)))
    assert robust_sigma(r) == pytest.approx(1.4826 * 1.1774, rel=0.03)     # Rayleigh median = 1.1774 σ
    with pytest.raises(InputError, match="OutlierOptions.refit_k must be > 0"):
        OutlierOptions(refit_k=-1)
    with pytest.raises(InputError, match=r"final_loss must be one of \('none', 'huber', 'cauchy'\), got 'tukey'"):
        OutlierOptions(final_loss="tukey")
    assert OutlierOptions(final_loss="none").final_loss is Loss.NONE     # plain least squares on what the refit kept


# ---------------------------------------------------------------------------------------------------------
# the hand-eye-only graph (corners and reported tool poses) and the tracker graph

def _hand_eye_error_mm(res, truth) -> float:
    return float(np.mean([1e3 * np.linalg.norm(res.transforms[k][:3, 3] - T[:3, 3]) for k, T in truth.items()]))


def _contaminate_hand_eye(p, fraction: float, rng, what: str):
    """Displace ``fraction`` of the calibration corners by 20–50 px, or move ``fraction`` of the reported tool
    poses by 20–50 mm and 2–5° (a gross controller / synchronisation error)."""
    from fgcal.kinematics.lie import exp_se3

    if what == "corners":
        corners = list(p.corners_px)
        for i in p.indices(calibration=True):
            c = corners[i]
            bad = rng.random(c.shape[:2]) < fraction
            ang = rng.uniform(0, 2 * np.pi, bad.shape)
            shift = np.stack([np.cos(ang), np.sin(ang)], -1) * (rng.uniform(20, 50, bad.shape) * bad)[..., None]
            corners[i] = c + shift
        return replace(p, corners_px=corners)
    T = p.T_base_tool.copy()
    for i in p.indices(calibration=True):
        if rng.random() < fraction:
            w, v = rng.normal(size=3), rng.normal(size=3)
            T[i] = T[i] @ exp_se3(np.r_[np.radians(rng.uniform(2, 5)) * w / np.linalg.norm(w),
                                        rng.uniform(0.02, 0.05) * v / np.linalg.norm(v)])
    return replace(p, T_base_tool=T)


@pytest.mark.parametrize("what", ["corners", "tool poses"])
def test_hand_eye_graph_at_20_percent_outliers_within_1_5x_of_clean(tmp_path, what):
    """Mean over 3 seeds of the hand-eye position error vs truth: the default outlier stages at 20 % gross
    outliers stay within 1.5x of the clean solve; the graph without them does not."""
    import fgcal
    from fgcal.solvers.core.outliers import OutlierOptions, solve_hand_eye_robust
    from fgcal.solvers.hand_eye.hand_eye_frames import consistency
    from fgcal.solvers.hand_eye.hand_eye_only import hand_eye_problem, solve_hand_eye_graph, solve_hand_eye_staged
    from tests.test_handeye_only import make_dataset

    errs = {"clean": [], "robust": [], "huber": []}
    for seed in range(3):
        root, truth = make_dataset(tmp_path / f"{what}-{seed}", "eye-in-hand", m=30, seed=seed)
        p, _ = hand_eye_problem(fgcal.load_dataset(root))
        dirty = _contaminate_hand_eye(p, 0.2, np.random.default_rng(100 + seed), what)

        def graph(q, check=True):
            return solve_hand_eye_graph(q, estimate_noise=False, check_frames=check)
        errs["clean"].append(_hand_eye_error_mm(graph(p), truth))
        errs["huber"].append(_hand_eye_error_mm(graph(dirty, False), truth))   # its PnP start fails the frame check
        robust = solve_hand_eye_robust(dirty, graph, lambda q: solve_hand_eye_staged(q, "shah", False).result,
                                       consistency, OutlierOptions())
        errs["robust"].append(_hand_eye_error_mm(robust, truth))
        assert robust.metrics["outliers"]["images_dropped" if what == "tool poses" else "corners_dropped"]
        assert any("left out" in why for _, why in robust.skipped)
        assert set(robust.residuals.corner.tolist()) <= {0, 1, 2, 3} and robust.marker_map is p.marker_map
    e = {k: float(np.mean(v)) for k, v in errs.items()}
    assert e["robust"] < 1.5 * e["clean"], e
    assert e["huber"] > e["robust"], e


def test_tracker_graph_at_20_percent_outliers_within_1_5x_of_clean():
    """20 % of the tracker measurements off by 5–20 mm and 1–3° (a lost beam, a probe re-seated): the refit
    stage leaves them out (named by row in skipped) and the validation error vs truth stays within 1.5x of
    the clean solve; the Huber graph alone does not."""
    from fgcal.io.robot_file import load_robot
    from fgcal.kinematics.lie import exp_se3
    from fgcal.sim.robots import random_configurations
    from fgcal.solvers.core.outliers import solve_tracker_robust
    from fgcal.solvers.tracker.tracker import TrackerOptions, evaluate, predict, solve_tracker
    from tests.conftest import REPO
    from tests.test_tracker import _synthetic

    robot = load_robot(REPO / "configs" / "robots" / "ur10.yaml")
    actual, Q, M, Xb, Xt = _synthetic(robot, 100, 4, 5e-5, 1e-4)
    rng = np.random.default_rng(7)
    bad = rng.random(len(Q)) < 0.2
    D = M.copy()
    for i in np.flatnonzero(bad):
        w, v = rng.normal(size=3), rng.normal(size=3)
        D[i] = D[i] @ exp_se3(np.r_[np.radians(rng.uniform(1, 3)) * w / np.linalg.norm(w),
                                    rng.uniform(0.005, 0.02) * v / np.linalg.norm(v)])
    Qv = random_configurations(robot, 40, np.random.default_rng(8), limits=np.tile([-3.0, 3.0], (6, 1)))
    Tv = predict(actual.twists, actual.T_home, Qv, Xb, Xt)
    init = {"T_tool_probe": Xt @ exp_se3(np.array([0, 0, 0.01, 0, 0, -0.016]))}
    opts = TrackerOptions(model="dh", compute_covariance=False)

    def solve(Mx, keep=slice(None)):
        return solve_tracker(robot, Q[keep], Mx[keep], POSE, 2.5e-4, 5e-4, opts, init)

    def err(res) -> float:
        return evaluate(res.robot, res.transforms["T_tracker_base"], res.transforms["T_tool_probe"], Qv,
                        Tv)["position_mean_mm"]

    rows = [f"samples.csv line {i + 2}" for i in range(len(Q))]
    clean, huber = err(solve(M)), err(solve(D))
    robust = solve_tracker_robust(lambda k: solve(D, k), Q, D, POSE, rows, OutlierOptions())
    assert err(robust) < 1.5 * clean < huber, (clean, err(robust), huber)
    left_out = {item for item, why in robust.skipped if "measurement beyond" in why}
    assert left_out == {rows[i] for i in np.flatnonzero(bad)}
    assert robust.metrics["outliers"] == {"measurements_dropped": int(bad.sum())}
    again = solve_tracker_robust(lambda k: solve(M, k), Q, M, POSE, rows, OutlierOptions())
    assert again.metrics["outliers"] == {"measurements_dropped": 0} and err(again) == pytest.approx(clean)
