"""Edge refinement under a non-linear camera response (EdgeRefineOptions.response): a gamma-encoded blurred
image makes the 50 % crossing move to the dark side (markers too small); a declared exponent removes it, the
experimental per-image estimate ("auto") removes most of it; linear images are unchanged."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from fgcal.errors import InputError
from fgcal.sim.render import RenderSettings
from fgcal.vision.corner_quality import decompose_errors
from fgcal.vision.corners import EdgeRefineOptions, refine_corners_edge
from fgcal.vision.detect import refine
from tests.test_corner_refine import CAM, _facing_samples

SRGB_LIKE = 2.2          # encoded = 255 (linear / 255) ** (1 / 2.2)


def _scenes(illumination: bool) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(gamma-encoded image, linear image, true corners) of two 3 x 2 marker grids, blur 1 px, seeded."""
    out = []
    for image, _, info in _facing_samples(2, 1, settings=RenderSettings(illumination=illumination,
                                                                         blur_sigma_px=1.0)):
        truth = np.stack([info.corners_px[i] for i in sorted(info.corners_px)])
        encoded = np.clip(np.round(255.0 * (image / 255.0) ** (1.0 / SRGB_LIKE)), 0, 255).astype(np.uint8)
        out.append((encoded, image, truth))
    return out


def _scale_pct(image: np.ndarray, truth: np.ndarray, **settings: object) -> float:
    """Mean marker scale error [%] of the edge refinement started 0.3 px (RMS) off the truth."""
    init = truth + np.random.default_rng(0).normal(0.0, 0.3, truth.shape)
    out, ok, reasons = refine_corners_edge(image, init, CAM, EdgeRefineOptions(**settings))
    assert ok.all(), reasons
    return float(100.0 * np.mean(decompose_errors(out, truth)[0]))


@pytest.fixture(scope="module")
def plain() -> list:
    return _scenes(illumination=False)


@pytest.fixture(scope="module")
def lit() -> list:
    return _scenes(illumination=True)


def test_declared_gamma_removes_the_bias_of_an_encoded_image(lit: list) -> None:
    for encoded, _, truth in lit:
        assert _scale_pct(encoded, truth) < -0.8                       # linear assumption: markers too small
        assert abs(_scale_pct(encoded, truth, response="gamma", response_gamma=SRGB_LIKE)) < 0.05


def test_auto_response_estimates_the_gamma_on_evenly_lit_markers(plain: list) -> None:
    for encoded, linear, truth in plain:
        assert abs(_scale_pct(encoded, truth, response="auto")) < 0.3   # vs -1.3 % with "linear"
        assert abs(_scale_pct(linear, truth, response="auto") - _scale_pct(linear, truth)) < 0.06


def test_linear_image_unchanged_by_default(lit: list) -> None:
    _, linear, truth = lit[0]
    init = truth + 0.2
    default, ok_d, reasons_d = refine_corners_edge(linear, init, CAM)
    same, ok_s, reasons_s = refine_corners_edge(linear, init, CAM, EdgeRefineOptions(response="gamma",
                                                                                     response_gamma=1.0))
    np.testing.assert_array_equal(default, same)
    assert (ok_d == ok_s).all() and reasons_d == reasons_s
    assert abs(_scale_pct(linear, truth)) < 0.02


def test_auto_with_too_few_profiles_warns_and_stays_linear(lit: list, caplog: pytest.LogCaptureFixture) -> None:
    encoded, _, truth = lit[0]
    with caplog.at_level(logging.WARNING, logger="fgcal.vision.corners"):
        auto, _, _ = refine(encoded, truth, "edge", CAM, response="auto", min_response_profiles=10_000)
    assert "treating the image as linear" in caplog.text
    # (auto keeps all profiles in the first pass, whose profiles estimate the exponent: EdgeRefineOptions)
    np.testing.assert_array_equal(auto, refine(encoded, truth, "edge", CAM, early_pass_profiles=None)[0])


def test_bad_response_settings_raise() -> None:
    with pytest.raises(InputError, match="response must be one of"):
        EdgeRefineOptions(response="srgb")
    with pytest.raises(InputError, match="response_gamma must be a positive exponent"):
        EdgeRefineOptions(response="gamma", response_gamma=0.0)
    with pytest.raises(InputError, match="response_bounds must satisfy"):
        EdgeRefineOptions(response="auto", response_bounds=(1.5, 3.0))
