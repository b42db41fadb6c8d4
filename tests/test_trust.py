"""NOT TRUSTED: what the data refute (fgcal.solvers.core.trust, issue 18's table), and no false alarm on clean data.

Corner-level cells (tests/scenes.py: UR5, RAM target, 30 calibration + 10 validation configurations) with one
mistake each; every case must end not CALIBRATED with a reason that names the cause, or be corrected to within 2x
the clean error. The clean cell must be CALIBRATED.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fgcal.io.robot_file import load_robot
from fgcal.records.noise_estimate import NoiseEstimate
from fgcal.records.scales import TargetScaleEvidence
from fgcal.records.verdict import CALIBRATED, NOT_TRUSTED
from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.core import trust
from fgcal.solvers.pipeline import SolveOptions, solve_problem
from tests.conftest import REPO
from tests.scenes import small_scene


def scaled_map(mm, s: float):
    """The marker map as if every length were ``s`` times the printed one (a wrong declared marker length)."""
    T = {m: np.vstack([np.c_[X[:3, :3], s * X[:3, 3]], [0, 0, 0, 1]]) for m, X in mm.T_target_marker.items()}
    return replace(mm, marker_length=mm.marker_length * s, T_target_marker=T)


@pytest.fixture(scope="module")
def cell():
    rng = np.random.default_rng(3)
    scene, Q = small_scene(rng, n=40)
    return simulate_corner_problem(scene, Q, np.arange(40) < 30, rng, pixel_sigma_px=0.3)


@pytest.fixture(scope="module")
def clean(cell):
    return {m: solve_problem(cell, m) for m in ("graph", "staged")}


def dP(res) -> float:
    return res.camera_evaluation.vs_truth.position_mean_mm


def reasons(res) -> str:
    return " ".join(res.get_verdict().reasons)


def test_clean_cell_is_calibrated_by_both_methods(clean):
    for m, res in clean.items():
        v = res.get_verdict()
        assert v.status == CALIBRATED, (m, v.reasons)
        names = {c.name: c.status for c in v.checks}
        assert names["held_out"] == names["kinematic_fit"] == names["plausibility"] == names["scale"] == "pass", names
    # the graph's choices are recorded with their evidence
    choices = {c["what"]: c for c in clean["graph"].metrics["choices"]}
    assert choices["intrinsics"]["chosen"] == "declared camera" and len(choices["intrinsics"]["rows"]) == 2


def test_swapped_joint_columns_are_not_calibrated(cell, clean):
    J = cell.joints.copy()
    J[:, [1, 2]] = J[:, [2, 1]]
    for m in ("graph", "staged"):
        res = solve_problem(replace(cell, joints=J), m)
        assert res.get_verdict().status != CALIBRATED, m
        assert dP(res) > 10 * dP(clean[m])
        assert "joint" in reasons(res) and ("robot file" in reasons(res) or "samples.csv" in reasons(res)), reasons(res)


def test_joints_shifted_by_one_row_are_not_calibrated(cell):
    J = cell.joints.copy()
    J[:-1] = J[1:].copy()
    # declared noise and camera: the verdict's checks are the same, the CV candidates on garbage readings cost 45 s
    # (studies/study_trust.py runs the default on such mistakes)
    opts = SolveOptions.from_keywords(estimate_noise=False, estimate_intrinsics=False)
    res = solve_problem(replace(cell, joints=J), "graph", options=opts)
    assert res.get_verdict().status != CALIBRATED


@pytest.mark.parametrize("scale", [1.02, 1.10])
def test_a_wrong_marker_length_is_named(cell, scale):
    res = solve_problem(replace(cell, marker_map=scaled_map(cell.marker_map, scale)), "graph")
    v = res.get_verdict()
    assert v.status == NOT_TRUSTED, v.reasons
    assert "marker length" in v.reasons[0]
    check = next(c for c in v.checks if c.name == "scale")
    assert check.status == "fail" and check.values["scale"] < 1 - 0.005


def test_a_wrong_focal_length_is_corrected_by_the_graph_and_refuted_for_staged(cell, clean):
    cam = replace(cell.camera, fx=cell.camera.fx * 1.05, fy=cell.camera.fy * 1.05)
    graph = solve_problem(replace(cell, camera=cam), "graph")
    choice = next(c for c in graph.metrics["choices"] if c["what"] == "intrinsics")
    assert choice["chosen"] == "refined intrinsics"
    assert dP(graph) < 2 * dP(clean["graph"])
    staged = solve_problem(replace(cell, camera=cam), "staged")
    v = staged.get_verdict()
    assert v.status == NOT_TRUSTED and "refute the declared camera" in reasons(staged)


def test_the_robot_file_of_another_robot_is_named(cell):
    res = solve_problem(replace(cell, robot=load_robot(REPO / "configs" / "robots" / "ur10.yaml")), "graph")
    v = res.get_verdict()
    assert v.status == NOT_TRUSTED
    assert any("robot file" in a for a in v.advice) and "ur10" in reasons(res)


def test_a_staged_solve_on_one_to_three_markers_per_image_is_not_calibrated(cell):
    rng = np.random.default_rng(7)
    obs = [o.select(np.sort(rng.permutation(len(o.marker_ids))[:rng.integers(1, 4)])) for o in cell.observations]
    res = solve_problem(replace(cell, observations=obs), "staged")
    assert res.get_verdict().status != CALIBRATED


# ---------------------------------------------------------------------------------------------------------
# each check: a case that must trip it and a clean case that must not

def test_ratio_bound_does_not_trip_on_samples_of_one_distribution():
    rng = np.random.default_rng(0)
    trips = 0
    for _ in range(200):
        a, b = rng.chisquare(8, 8) / 8, rng.chisquare(8, 30) / 8
        trips += trust.rms_ratio_bound(a, b).lower > 1.0
    assert trips <= 3      # 0.1 % one-sided: 0.2 expected in 200


def test_ratio_bound_finds_a_doubled_rms():
    rng = np.random.default_rng(1)
    b = trust.rms_ratio_bound(4 * rng.chisquare(8, 10) / 8, rng.chisquare(8, 30) / 8)
    assert b.lower > 1.2 and b.lower < b.ratio < b.upper
    assert trust.rms_ratio_bound([1.0, 2.0], [1.0, 1.0, 1.0]) is None     # too few samples


def test_held_out_check_trips_on_validation_images_that_do_not_belong(cell):
    rng = np.random.default_rng(2)
    ref = {f"c{k}": float(v) for k, v in enumerate(rng.chisquare(8, 30) / 8 * 0.2)}
    good = {f"v{k}": float(v) for k, v in enumerate(rng.chisquare(8, 10) / 8 * 0.2)}
    bad = {k: 25 * v for k, v in good.items()}
    assert trust.held_out(good, ref, "the calibration images", "px").status == "pass"
    c = trust.held_out(bad, ref, "the calibration images", "px")
    assert c.status == "fail" and "v0" in c.reason and 4 < c.values["ratio"] < 6


def test_kinematic_fit_check_trips_when_readings_do_not_explain_the_images():
    floor = {f"i{k}": 0.09 for k in range(20)}
    near = {k: v * 1.2 for k, v in floor.items()}
    far = {k: v * 400 for k, v in floor.items()}
    assert trust.kinematic_fit(near, floor).status == "pass"
    c = trust.kinematic_fit(far, floor)
    assert c.status == "fail" and "joint columns" in c.advice


def test_noise_inflation_warns_and_clean_noise_passes():
    def est(s):
        return NoiseEstimate({"corners": 0.3, "encoder": 1e-4}, {"corners": 0.3, "encoder": s * 1e-4},
                             identifiable={"corners": True, "encoder": True})
    assert trust.noise_inflation(est(1.1)).status == "pass"
    c = trust.noise_inflation(est(13.0), used=False)
    assert c.status == "warn" and "encoder" in c.reason and "declared" in c.reason


def test_intrinsics_rms_far_above_the_corner_noise_fails():
    assert trust.intrinsics_fit(0.16, 0.3, "calibration images").status == "pass"
    c = trust.intrinsics_fit(1.15, 0.3, "calibration images")
    assert c.status == "fail" and "per-image RMS" in c.advice


def test_target_scale_check_needs_size_and_significance():
    E = TargetScaleEvidence
    assert trust.target_scale(E(0.98, 0.002), None, "the marker length").status == "fail"
    assert trust.target_scale(E(0.996, 0.001), None, "x").status == "pass"    # within 0.5 %
    assert trust.target_scale(E(0.98, 0.01), None, "x").status == "pass"      # not significant
    assert trust.target_scale(E(0.98, 0.002), {"scale": 0.05}, "x").status == "pass"   # robot file
    assert trust.target_scale(None, None, "x").status == "skip"


def test_plausibility_passes_a_calibrated_robot_and_fails_another_robot(cell, clean):
    Q = cell.joints[cell.is_calibration]
    ok = trust.plausibility(cell.robot, clean["graph"].robot, Q)[0]
    assert ok.status == "pass"
    other = trust.plausibility(cell.robot, load_robot(REPO / "configs" / "robots" / "ur10.yaml"), Q)[0]
    assert other.status == "fail" and other.values["rigid_mean_mm"] > 20
    tolerant = trust.plausibility(cell.robot, load_robot(REPO / "configs" / "robots" / "ur10.yaml"), Q,
                                  {"position_mm": 1e4})[0]
    assert tolerant.status == "pass"


def test_plausibility_and_scale_skip_with_the_reason_when_the_poses_cannot_register():
    ur10 = load_robot(REPO / "configs" / "robots" / "ur10.yaml")
    few = trust.plausibility(ur10, ur10, np.zeros((3, 6)))[0]
    assert few.status == "skip" and "too few configurations (3 < 4)" in few.summary
    Q = np.zeros((20, 6))
    Q[:, 1:3] = [-1.2, 1.1]
    Q[:, 0] = np.linspace(-1.0, 1.0, 20)     # the tool turns about the base z axis only (as a tracker series that
    for check in (trust.plausibility(ur10, ur10, Q)[0],     # holds the tool orientation): no registration
                  trust.kinematic_scale(ur10, ur10, Q, None, "")):
        assert check.status == "skip" and "registration to the nominal robot failed" in check.summary, check
        assert "about one axis" in check.summary


def test_a_refuted_lens_model_fails_and_an_unrefuted_one_passes():
    assert trust.lens_model("").status == "pass"
    c = trust.lens_model("pinhole-radtan kept: the calibration images are predicted 13x better by fisheye")
    assert c.status == "fail" and "--camera-model" in c.advice
    order = [x.name for x in trust.diagnose([trust.Check("scale", "fail", "s"), c,
                                             trust.Check("held_out", "pass", "h")])]
    assert order[:2] == ["lens_model", "scale"]


def test_pose_floor_never_above_the_prediction():
    """A PnP that fits an image worse than the prediction (a planar board's mirrored pose) cannot be the floor:
    the kinematic-fit check must not fail a clean result on it."""
    rng = np.random.default_rng(3)
    pred = {f"{i}.png": float(v) for i, v in enumerate(0.25 * (1 + 0.1 * rng.random(12)))}
    pnp = {k: 0.9 * v for k, v in pred.items()}
    pnp["0.png"] = 140.0                                   # the mirrored pose
    floor = trust._best_pose_floor(pnp, pred)
    assert floor["0.png"] == pred["0.png"] and floor["1.png"] == pnp["1.png"]
    assert trust.kinematic_fit(pred, floor).status == trust.PASS
    assert trust.kinematic_fit(pred, pnp).status == trust.PASS    # one image: the paired bound holds anyway
    bad = {k: 400 * v for k, v in pred.items()}            # predicted 20x worse than the free poses: still fails
    assert trust.kinematic_fit(bad, trust._best_pose_floor(pnp, bad)).status == trust.FAIL


def test_tool_pose_check_trips_on_poses_moved_far_beyond_their_accuracy():
    """Hand-eye-only data: a 2 % wrong board length moved the reported poses by ~1.04 mm / 0.038° against a declared
    0.2 mm / 0.2 mrad (a rendered set); clean sets move them by ~0.23 mm / 0.009°."""
    clean = trust.tool_pose_consistency(0.23, 0.0087, 2e-4, 2e-4, "declared")
    wrong = trust.tool_pose_consistency(1.04, 0.038, 2e-4, 2e-4, "declared")
    assert clean.status == trust.PASS and clean.values["ratio_position"] < 1
    assert wrong.status == trust.FAIL and "marker / square length" in wrong.advice
    assert trust.tool_pose_consistency(0.55, 0.001, 2e-4, 2e-4, "declared").status == trust.WARN   # x1.5-2
    # a CV-chosen or held prior is no declared accuracy: nothing to test against
    assert trust.tool_pose_consistency(1.04, 0.038, 1e-3, 1e-3, "cv").status == trust.SKIP
    assert trust.tool_pose_consistency(0.0, 0.0, 0.0, 0.0, "declared").status == trust.SKIP
