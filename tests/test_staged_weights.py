"""The staged pipeline weights every corner by its noise (issue 11 follow-up): markers whose edge fit failed
keep biased, noisy subpix corners (flagged fallback, sigma from the subpix model); with uniform weights they
pulled the staged marker map and PnP (demo: 0.217 -> 1.92 mm)."""

from dataclasses import replace

import numpy as np
import pytest

from fgcal.errors import InputError
from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.camera.staged import StagedOptions, solve_staged
from fgcal.solvers.pipeline import SolveOptions, solve_problem
from fgcal.vision.observations import ImageCorners
from fgcal.vision.pnp import pnp_marker_map, solve_pnp
from tests.scenes import small_scene

SHARP_PX, FALLBACK_PX = 0.05, 1.0


def with_fallback_markers(problem, fraction, rng):
    """Give ``fraction`` of the calibration markers subpix-fallback-like corners: shrunk by 3 % about the
    marker centre (the measured subpix scale bias on oblique markers) plus 1 px noise, sigma 1 px."""
    obs, n = list(problem.observations), 0
    for i in problem.images_of(calibration=True):
        o = obs[i]
        bad = rng.random(len(o.marker_ids)) < fraction
        c = o.corners_px.copy()
        centre = c[bad].mean(axis=1, keepdims=True)
        c[bad] = centre + 0.97 * (c[bad] - centre) + rng.normal(0, FALLBACK_PX, c[bad].shape)
        sigma = np.where(bad[:, None], FALLBACK_PX, o.sigma_px)
        obs[i] = ImageCorners(o.marker_ids, c, sigma)
        n += int(bad.sum())
    return replace(problem, observations=obs), n


@pytest.fixture(scope="module")
def problems():
    rng = np.random.default_rng(21)
    scene, Q = small_scene(rng, n=24)
    clean = simulate_corner_problem(scene, Q, np.arange(24) < 18, rng, pixel_sigma_px=SHARP_PX)
    mixed, n_bad = with_fallback_markers(clean, 0.2, np.random.default_rng(22))
    assert n_bad > 15
    return clean, mixed


def dP(result):
    return result.camera_evaluation.vs_truth.position_mean_mm


def test_staged_weighted_by_corner_noise_ignores_fallback_bias(problems):
    clean, mixed = problems
    ref = dP(solve_problem(clean, "staged"))
    weighted = dP(solve_problem(mixed, "staged"))                       # the default: weight_corners=True
    uniform = dP(solve_problem(mixed, "staged", options=SolveOptions(staged=StagedOptions(weight_corners=False))))
    assert weighted < 1.3 * ref
    assert uniform > 3 * weighted          # the paper's uniform weights: the biased corners pull the map and PnP


def test_uniform_sigmas_give_the_unweighted_answer(problems):
    clean, _ = problems
    a = solve_staged(clean, StagedOptions(weight_corners=True))
    b = solve_staged(clean, StagedOptions(weight_corners=False))
    assert np.allclose(a.parameter_values, b.parameter_values, atol=1e-12, rtol=0)


def test_weighted_pnp_follows_the_sharp_corners(problems):
    _, mixed = problems
    truth = mixed.truth
    k = max(mixed.images_of(calibration=True), key=lambda i: len(mixed.observations[i].marker_ids))
    o = mixed.observations[k]
    mm = replace(mixed.marker_map, T_target_marker=truth["markers"])
    bad = o.sigma_px[:, 0] > SHARP_PX
    assert bad.any() and (~bad).sum() >= 2
    sharp = pnp_marker_map(o.marker_ids[~bad], o.corners_px[~bad], mm, mixed.camera)
    weighted = pnp_marker_map(o.marker_ids, o.corners_px, mm, mixed.camera, sigma_px=o.sigma_px)
    uniform = pnp_marker_map(o.marker_ids, o.corners_px, mm, mixed.camera)
    d_w = np.linalg.norm(weighted.T_cam_target[:3, 3] - sharp.T_cam_target[:3, 3])
    d_u = np.linalg.norm(uniform.T_cam_target[:3, 3] - sharp.T_cam_target[:3, 3])
    assert d_w < 0.2 * d_u
    assert weighted.residuals_px.shape == (4 * len(o.marker_ids), 2)


def test_pnp_sigma_bad_input():
    with pytest.raises(InputError, match="sigma_px needs 4 finite values"):
        solve_pnp(np.random.default_rng(0).normal(size=(4, 3)), np.zeros((4, 2)),
                  small_scene(np.random.default_rng(0), n=1)[0].camera, sigma_px=np.array([1.0, 0.0, 1.0, 1.0]))


def test_staged_damping_option_reaches_the_poe_iteration(problems):
    from unittest import mock

    import fgcal.solvers.camera.staged as staged

    clean, _ = problems
    for damping in (False, True):
        with mock.patch.object(staged, "identify", wraps=staged.identify) as ident:
            res = solve_staged(clean, StagedOptions(damping=damping))
        assert ident.call_args.kwargs["damping"] is damping and res.options["damping"] is damping
