"""fgcal.corner_residuals: a problem's corners predicted by a model given outright (the truth of a simulation) and
ImageCorners.kept (issue 21: the public names charuco_features_study.py needs)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fgcal import InputError, corner_residuals
from fgcal.sim.corners import simulate_corner_problem
from fgcal.vision.observations import DROPPED_SIGMA_PX
from tests.scenes import small_scene

SIGMA_PX = 0.3


@pytest.fixture(scope="module")
def problem():
    rng = np.random.default_rng(3)
    scene, Q = small_scene(rng, n=8)
    return simulate_corner_problem(scene, Q, np.arange(8) < 6, rng, pixel_sigma_px=SIGMA_PX)


def test_at_the_truth_the_residuals_are_the_pixel_noise(problem):
    t, images = problem.truth, list(range(len(problem.observations)))
    truth_map = replace(problem.marker_map, T_target_marker=t["markers"])
    r = corner_residuals(problem, images, t["robot"], t, camera=t["camera"], marker_map=truth_map,
                         joints=t["joints"])
    assert sorted(r) == images
    assert all(r[i].shape == problem.observations[i].corners_px.shape for i in images)
    e = np.concatenate([x.reshape(-1, 2) for x in r.values()])
    assert len(e) > 100 and 0.8 * SIGMA_PX < np.sqrt(np.mean(e ** 2)) < 1.2 * SIGMA_PX
    nominal = corner_residuals(problem, images, problem.robot, t)        # the nominal robot and map: far off
    assert np.sqrt(np.mean(np.concatenate([x.reshape(-1, 2) for x in nominal.values()]) ** 2)) > 3 * SIGMA_PX


def test_a_marker_the_map_does_not_hold_is_an_input_error(problem):
    t, obs = problem.truth, list(problem.observations)
    i = next(i for i, o in enumerate(obs) if len(o.marker_ids))
    ids = obs[i].marker_ids.copy()
    ids[0] = 999
    obs[i] = replace(obs[i], marker_ids=ids)
    with pytest.raises(InputError, match=r"image \d+ holds markers \[999\] that the marker map does not"):
        corner_residuals(replace(problem, observations=obs), [i], t["robot"], t)


def test_kept_marks_the_corners_an_outlier_stage_left_out(problem):
    o = next(o for o in problem.observations if len(o.marker_ids) >= 2)
    sigma = o.sigma_px.copy()
    sigma[1, 2] = DROPPED_SIGMA_PX
    kept = o.with_sigma(sigma).kept()
    assert kept.shape == sigma.shape and not kept[1, 2] and kept.sum() == kept.size - 1
