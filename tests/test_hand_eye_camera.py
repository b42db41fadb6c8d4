"""Hand-eye-only graph with a declared camera the images refute (issue 18: fx, fy 5 % off).

Refined from the hand-eye images alone, the focal lengths trade against the hand-eye translation along the optical
axis, so the graph's refinement does not restore the clean accuracy (docs/trust.md): the verdict must be NOT
TRUSTED, naming the camera file — and a clean set must stay CALIBRATED. Corner-level eye-in-hand problems (the
grid target and views of tests/test_handeye_only.py), 12 calibration + 4 validation images (seeds 0-5: with fx +5 %
the declared camera predicts left-out images 2.2-3.1x worse, lower bound 1.4-1.7; clean 0.98-1.03).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fgcal.kinematics.lie import exp_se3
from fgcal.kinematics.setup import get_setup
from fgcal.records.choices import Choice
from fgcal.records.verdict import CALIBRATED, NOT_TRUSTED
from fgcal.solvers.core import trust
from fgcal.solvers.hand_eye.hand_eye_only import HandEyeProblem, check_hand_eye_options, solve_hand_eye_problem
from tests.test_handeye_only import CAMERA, TRUTH, grid_target, observe, target_views


def problem(seed: int, focal_scale: float, m: int = 16, n_val: int = 4) -> HandEyeProblem:
    """Eye-in-hand, 0.2 px corners, tool poses with 0.2 mm / 0.2 mrad of noise (declared), the camera declared
    with fx, fy ``focal_scale`` times the truth."""
    rng = np.random.default_rng(seed)
    s, mm = get_setup("eye-in-hand"), grid_target()
    T_ct = target_views(rng, m)
    T_report = s.T_base_tool(T_ct, *TRUTH["eye-in-hand"]) @ exp_se3(rng.normal(0, 2e-4, (m, 6)))
    ids, corners = [], []
    for T in T_ct:
        obs = observe(mm, T, rng, 0.2)
        ids.append(np.array(sorted(obs)))
        corners.append(np.stack([obs[i] for i in sorted(obs)]))
    cam = replace(CAMERA, fx=CAMERA.fx * focal_scale, fy=CAMERA.fy * focal_scale)
    return HandEyeProblem(s, cam, mm, [f"img_{k}" for k in range(m)], T_report, ids, corners,
                          np.arange(m) < m - n_val, 0.2, 2e-4, 2e-4)


@pytest.mark.parametrize("focal_scale", [1.05, 1.0])
def test_a_declared_camera_the_images_refute_is_not_trusted_and_a_right_one_is_calibrated(focal_scale):
    res = solve_hand_eye_problem(problem(2, focal_scale), "graph", check_hand_eye_options({}))
    v = res.get_verdict()
    check = next(c for c in v.checks if c.name == "intrinsics")
    choice = next(c for c in res.metrics["choices"] if c["what"] == "intrinsics")
    if focal_scale == 1.0:
        assert v.status == CALIBRATED, v.reasons
        assert choice["chosen"] == "declared camera" and check.status == "pass"
        return
    assert v.status == NOT_TRUSTED and check.status == "fail"
    assert choice["chosen"] == "refined intrinsics"         # the result still uses the best the images give
    assert "refute the camera of dataset.yaml" in v.reasons[0]
    assert "fx, fy" in check.advice and "calibration/" in check.advice
    rows = {r["candidate"]: r for r in choice["rows"]}
    # the CV's evidence and what the refinement costs: the hand-eye translation 1σ of each candidate
    assert rows["refined intrinsics"]["declared_over_refined"] > trust.DECLARED_CAMERA_FAIL
    assert rows["refined intrinsics"]["hand_eye_sigma_mm"]["T_tool_cam"] > \
        rows["declared camera"]["hand_eye_sigma_mm"]["T_tool_cam"]


def _choice(ratio: float, lower: float, chosen: str = "refined intrinsics") -> Choice:
    return Choice("intrinsics", "declared camera", chosen, [
        {"candidate": "declared camera", "mean_px": 0.7 * ratio, "se_px": 0.05},
        {"candidate": "refined intrinsics", "mean_px": 0.7, "se_px": 0.0, "declared_over_refined": ratio,
         "declared_over_refined_lower": lower, "n_pairs": 20}])


def test_only_a_wide_margin_beyond_chance_fails():
    assert trust.declared_camera(_choice(2.3, 1.5)).status == "fail"
    assert trust.declared_camera(_choice(1.8, 0.97)).status == "warn"        # large but within chance
    assert trust.declared_camera(_choice(1.05, 1.01)).status == "warn"       # beyond chance but small: refined
    assert trust.declared_camera(_choice(1.0, 0.9, "declared camera")).status == "pass"
    skipped = trust.declared_camera(Choice("intrinsics", "declared camera", "declared camera", note="too few"))
    assert skipped.status == "skip" and "too few" in skipped.summary
