"""Edge-line corner refinement: accuracy and bias on renders, skipped markers with reasons, bad input,
the per-corner noise model."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fgcal.errors import InputError
from fgcal.kinematics.lie import exp_so3, make_transform
from fgcal.sim.render import RenderSettings, default_camera, render_marker_map
from fgcal.vision.corner_quality import (
    DEFAULT_MAX_VIEW_ANGLE_RAD,
    NOISE_MODEL,
    corner_sigma_px,
    decompose_errors,
    measure_renders,
    summarize,
)
from fgcal.vision.corners import REFINE_METHODS, refine_corners_edge
from fgcal.vision.detect import detect_refined, refine
from fgcal.vision.targets import MarkerMap

DIST = np.array([-0.12, 0.05, 0.0005, -0.0003, 0.0])
CAM = default_camera(DIST)
FACING = np.diag([1.0, -1.0, -1.0])  # marker z towards the camera, its y up in the image


def _grid_map(marker_length: float = 0.03, pitch: float = 0.05) -> MarkerMap:
    poses = {i: make_transform(np.eye(3), [pitch * (i % 3 - 1), pitch * (i // 3 - 0.5), 0.0]) for i in range(6)}
    return MarkerMap("DICT_4X4_50", marker_length, poses)


def _facing_samples(n: int, seed: int, z: float = 0.5, settings: RenderSettings | None = None) -> list:
    """Renders of a 3 x 2 marker grid facing the camera within ~25°, default RenderSettings."""
    rng = np.random.default_rng(seed)
    mm = _grid_map()
    out = []
    for k in range(n):
        R = FACING @ exp_so3(rng.normal(size=3) * np.array([0.25, 0.25, 1.0]))
        T = make_transform(R, [rng.uniform(-0.05, 0.05), rng.uniform(-0.03, 0.03), z])
        out.append(render_marker_map(CAM, mm, T, rng=seed * 100 + k, settings=settings, return_info=True))
    return out


@pytest.fixture(scope="module")
def facing_renders() -> list:
    return _facing_samples(6, 1)


@pytest.fixture(scope="module")
def facing_errors(facing_renders: list) -> dict:
    return measure_renders(facing_renders, "DICT_4X4_50", ["edge", "subpix"], CAM)


def test_edge_refinement_accurate_and_unbiased(facing_errors: dict) -> None:
    edge = summarize(facing_errors["edge"])[0]
    sub = summarize(facing_errors["subpix"])[0]
    assert edge["n_markers"] >= 30 and edge["ok_pct"] == 100.0
    assert edge["rms_px"] <= 0.08, edge
    assert abs(edge["scale_pct"]) <= 0.1, edge
    assert edge["centre_bias_px"] <= 0.05
    # OpenCV's SUBPIX makes markers ~1 % too small; the edge fit removes that bias and most of the error
    assert sub["scale_pct"] < -0.3
    assert abs(edge["scale_pct"]) < abs(sub["scale_pct"]) / 5
    assert edge["rms_px"] < sub["rms_px"] / 2


def test_refine_dispatcher_methods() -> None:
    image, visible, _ = _facing_samples(1, 3)[0]
    ids, corners, ok, _ = detect_refined(image, "DICT_4X4_50", "none")
    assert len(ids) == len(visible) and ok.all()
    same, ok_none, _ = refine(image, corners, "none")
    np.testing.assert_array_equal(same, corners)
    for method in ("edge", "subpix", "contour"):
        out, good, reasons = refine(image, corners, method, CAM, ids=ids, dictionary="DICT_4X4_50")
        assert good.all(), reasons
        truth = np.stack([visible[int(i)] for i in ids])
        assert np.sqrt(np.mean((out - truth) ** 2)) < (0.08 if method == "edge" else 0.6)
    with pytest.raises(InputError, match="pass ids= and dictionary="):
        refine(image, corners, "subpix")
    with pytest.raises(InputError, match="must be one of"):
        refine(image, corners, "harris")
    assert set(REFINE_METHODS) == {"edge", "subpix", "contour", "apriltag", "none"}


def test_marker_touching_border_is_skipped() -> None:
    image, visible, _ = _facing_samples(1, 4)[0]
    ids = sorted(visible)
    corners = np.stack([visible[i] for i in ids])
    x0 = int(np.floor(corners[0, :, 0].min())) - 1        # crop so that marker 0 starts 1 px from the border
    crop = np.ascontiguousarray(image[:, x0:])
    shifted = corners - [x0, 0]
    cam = None  # the crop changes the principal point; lens-free refinement is enough for this check
    out, ok, reasons = refine_corners_edge(crop, shifted[:1], cam)
    assert not ok[0] and reasons[0] == "touches the image border"
    np.testing.assert_array_equal(out[0], shifted[0])   # skipped markers keep their input corners


def test_occluded_edge_is_skipped() -> None:
    image, visible, _ = _facing_samples(1, 5)[0]
    ids = sorted(visible)
    corners = np.stack([visible[i] for i in ids])
    painted = image.copy()
    tl, tr = corners[0, 0], corners[0, 1]
    a = tl + 0.15 * (tr - tl)
    b = tl + 0.85 * (tr - tl)
    cv2.line(painted, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)), 128, thickness=9)
    _, ok, reasons = refine_corners_edge(painted, corners, CAM)
    assert not ok[0]
    assert reasons[0].startswith("edge top (TL-TR)"), reasons[0]
    assert ok[1:].all(), reasons


def test_occlusion_blobs_never_give_bad_corners() -> None:
    """With random occluders, accepted markers stay accurate; damaged ones are skipped with a reason."""
    settings = RenderSettings(occlusion_blobs=6, occlusion_radius_px=(6.0, 14.0))
    rng = np.random.default_rng(11)
    mm = _grid_map()
    errs, skipped = [], 0
    for k in range(4):
        R = FACING @ exp_so3(rng.normal(size=3) * 0.2)
        image, _, info = render_marker_map(CAM, mm, make_transform(R, [0.0, 0.0, 0.5]), rng=k, settings=settings,
                                           return_info=True)
        ids = np.array(sorted(info.corners_px))
        truth = np.stack([info.corners_px[i] for i in ids])
        out, ok, reasons = refine_corners_edge(image, truth + rng.normal(0, 0.3, truth.shape), CAM)
        errs.append((out - truth)[ok])
        skipped += int((~ok).sum())
        assert all(r != "ok" for r, o in zip(reasons, ok, strict=True) if not o)
    e = np.concatenate(errs)
    assert skipped >= 1
    assert np.sqrt(np.mean(e ** 2)) < 0.1


def test_tiny_marker_is_skipped() -> None:
    mm = MarkerMap("DICT_4X4_50", 0.03, {0: np.eye(4)})
    image, visible, info = render_marker_map(CAM, mm, make_transform(FACING, [0.0, 0.0, 1.6]), rng=0,
                                             return_info=True)
    corners = info.corners_px[0][None]
    assert np.linalg.norm(corners[0, 1] - corners[0, 0]) < 20
    _, ok, reasons = refine_corners_edge(image, corners, CAM)
    assert not ok[0] and reasons[0].startswith("too small"), reasons


def test_bad_input_raises() -> None:
    corners = np.zeros((1, 4, 2)) + 10
    with pytest.raises(InputError, match="dtype"):
        refine_corners_edge(np.zeros((20, 20), bool), corners)
    with pytest.raises(InputError, match="dtype"):
        refine_corners_edge(np.zeros((20, 20), np.int32), corners)
    with pytest.raises(InputError, match="shape"):
        refine_corners_edge(np.zeros(400, np.uint8), corners)
    with pytest.raises(InputError, match="shape"):
        refine_corners_edge(np.zeros((20, 20, 2), np.uint8), corners)
    with pytest.raises(InputError, match=r"corners_px must have shape \(k, 4, 2\)"):
        refine_corners_edge(np.zeros((20, 20), np.uint8), np.zeros((3, 2)))
    with pytest.raises(InputError, match="finite"):
        refine_corners_edge(np.zeros((20, 20), np.uint8), np.full((1, 4, 2), np.nan))
    out, ok, reasons = refine_corners_edge(np.zeros((20, 20), np.uint8), np.zeros((0, 4, 2)))
    assert out.shape == (0, 4, 2) and ok.shape == (0,) and reasons == []
    # keyword settings of refine / detect_refined become EdgeRefineOptions once; a misspelt one is named
    with pytest.raises(InputError, match=r"unknown setting\(s\) \['n_cell'\]"):
        refine(np.zeros((20, 20), np.uint8), corners, "edge", n_cell=6)


def test_decompose_errors_scale_shift_residual() -> None:
    true = np.array([[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]]) + 50
    centre = true.mean(axis=1, keepdims=True)
    det = (true - centre) * 1.01 + centre + [0.2, -0.1]
    scale, shift, res = decompose_errors(det, true)
    np.testing.assert_allclose(scale, [0.01], atol=1e-12)
    np.testing.assert_allclose(shift, [[0.2, -0.1]], atol=1e-12)
    np.testing.assert_allclose(res, 0.0, atol=1e-12)


def test_noise_model_monotonic() -> None:
    angles = np.deg2rad(np.linspace(0, 89, 60))
    sides = np.linspace(15, 300, 60)
    for method in NOISE_MODEL:
        s_angle = corner_sigma_px(angles, 60.0, method)
        s_size = corner_sigma_px(0.3, sides, method)
        assert np.all(np.diff(s_angle) >= 0) and np.all(np.diff(s_size) <= 0), method
        assert np.all(s_angle > 0) and np.isinf(corner_sigma_px(np.pi / 2, 60.0, method))
    # the edge method is the most accurate at every angle up to the drop limit
    a = np.deg2rad(np.linspace(0, 70, 8))
    for method in ("subpix", "contour", "apriltag", "none"):
        assert np.all(corner_sigma_px(a, 50.0, "edge") < corner_sigma_px(a, 50.0, method))
    assert np.isclose(DEFAULT_MAX_VIEW_ANGLE_RAD, np.deg2rad(70.0))
    with pytest.raises(InputError, match="unknown method"):
        corner_sigma_px(0.1, 50.0, "harris")
    with pytest.raises(InputError, match="> 0"):
        corner_sigma_px(0.1, 0.0, "edge")


def test_edge_refinement_gives_the_corners_of_before_the_speed_up() -> None:
    """tests/data/edge_refine_golden.npz: a crop of a render, OpenCV's subpix corners and the corners the edge
    refinement gave before its speed-up (main at d1fdda0: float64 samples, cv2.undistortPoints). Now: float32
    bilinear samples, edge points undistorted from their profile centre; the same corners to 1e-4 px (measured
    2e-5 px on 50 renders of the demo cell). With all profiles in every pass as then (the passes before the last have
    half of them by default since 2026-12-25, accuracy against truth unchanged: docs/speed.md section 13)."""
    from pathlib import Path

    from fgcal.vision.camera import Camera
    from fgcal.vision.corners import EdgeRefineOptions

    z = np.load(Path(__file__).parent / "data" / "edge_refine_golden.npz")
    fx, fy, cx, cy, *dist = z["camera"]
    cam = Camera(1280, 720, fx, fy, cx, cy, np.array(dist))
    out, ok, _ = refine_corners_edge(z["image"], z["corners_in"], cam, EdgeRefineOptions(n_cells=6,
                                                                                         early_pass_profiles=None))
    assert ok.tolist() == z["ok"].tolist() and ok.all()
    assert np.abs(out - z["corners_out"]).max() < 1e-4


def test_fast_sampling_and_undistortion_match_the_exact_ones() -> None:
    """The profiles' sampler (one cv2.remap of a float32 crop) against the float64 bilinear taps, also where the
    profiles leave the image (clamped there), and the edge points' undistortion from their profile centre against
    the camera's full Newton inversion."""
    from fgcal.vision.camera import Camera
    from fgcal.vision.corners import (
        EdgeRefineOptions,
        _bilinear_taps,
        _edge_profiles,
        _interpolate,
        _Sampler,
        _undistort_near,
    )

    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (60, 80)).astype(np.uint8)
    for ux, uy in ((np.array([[20.0, 50.3, 52.0, 21.0]]), np.array([[15.0, 16.2, 45.0, 44.1]])),
                   (np.array([[-2.0, 30.0, 31.0, -1.0]]), np.array([[40.0, 41.0, 70.0, 69.0]]))):   # half outside
        p = _edge_profiles(ux, uy, (ux.mean(1), uy.mean(1)), True, EdgeRefineOptions(), None)
        exact = _interpolate(*_bilinear_taps(img, p.px, p.py)).reshape(-1, p.s.shape[-1]).T
        box = tuple(np.array([v]) for v in (p.px.min(), p.py.min(), p.px.max(), p.py.max()))
        fast = _Sampler([img]).sample(p, np.zeros(1, int), box)
        assert fast.shape == exact.shape and np.abs(fast - exact).max() < 1e-3    # grey levels (float32)
    for cam in (CAM, Camera(1280, 720, 420.0, 421.0, 640.5, 359.5, np.array([0.05, -0.02, 0.004, -0.001]),
                            "fisheye")):
        ux = np.array([[300.0, 400.0, 410.0, 310.0]])
        uy = np.array([[200.0, 205.0, 300.0, 295.0]])
        p = _edge_profiles(ux, uy, (ux.mean(1), uy.mean(1)), True, EdgeRefineOptions(), cam)
        off = rng.uniform(-6, 6, p.cx.shape)              # up to the longest profile half-length [px]
        qx, qy = p.cx + off * p.nx, p.cy + off * p.ny
        ex, ey = _undistort_near(qx, qy, p, cam)
        full = cam.pinhole_from_pixels(np.stack([qx, qy], axis=-1))
        assert np.abs(np.stack([ex, ey], axis=-1) - full).max() < 1e-6, cam.model   # [px], at up to 6 px


def test_many_images_refined_as_one_equal_each_alone() -> None:
    """refine_corners_edge_many (the detection workers' batches) gives every image the result it gets alone, bit for
    bit: every step is per marker (the undistortion's Newton steps stop per point), only the sampling is per image.
    Also with a strong lens model (not the renders': Newton then needs different step counts per image; with one
    stopping rule for all points the images differed by up to 3e-11 px)."""
    from fgcal.vision.camera import Camera
    from fgcal.vision.corners import refine_corners_edge_many

    images = [s[0] for s in _facing_samples(3, 5)] + [np.full((720, 1280), 128, np.uint8)]
    corners = [detect_refined(im, "DICT_4X4_50", "none")[1] for im in images]
    assert len(corners[-1]) == 0
    strong = Camera(1280, 720, 900.0, 901.0, 640.5, 359.5, np.array([-0.35, 0.15, 0.001, -0.001, -0.03]))
    for cam in (CAM, strong):
        alone = [refine_corners_edge(im, c, cam) for im, c in zip(images, corners, strict=True)]
        together = refine_corners_edge_many(images, corners, cam)
        assert sum(int(ok.sum()) for _, ok, _ in alone) >= 15
        for (a, ok_a, why_a), (b, ok_b, why_b) in zip(alone, together, strict=True):
            assert np.array_equal(a, b) and np.array_equal(ok_a, ok_b) and why_a == why_b
    with pytest.raises(InputError, match="2 images but 1 corner arrays"):
        refine_corners_edge_many(images[:2], corners[:1], CAM)


def test_a_rejected_marker_changes_no_other_marker() -> None:
    """Each pass refines only the markers not rejected yet: a tiny marker far from the others (rejected as too small
    before the first pass) leaves the other markers' corners unchanged bit for bit (their samples and crop are the
    same); a marker rejected in a pass (low contrast) only widens that pass's crop (float32 sample positions: < 1e-4
    px); both keep their input corners, with their reasons."""
    image = _facing_samples(1, 7)[0][0]
    corners = detect_refined(image, "DICT_4X4_50", "none")[1]
    alone, ok, _ = refine_corners_edge(image, corners, CAM)
    assert ok.sum() >= 4
    k = len(corners)
    tiny = np.array([[[30.0, 20.0], [38.0, 20.0], [38.0, 28.0], [30.0, 28.0]]])   # 8 px across, above left
    out, ok2, why = refine_corners_edge(image, np.concatenate([corners, tiny]), CAM)
    assert np.array_equal(out[:k], alone) and np.array_equal(ok2[:k], ok)
    assert not ok2[k] and why[k].startswith("too small") and np.array_equal(out[k], tiny[0])
    blank = corners[:1] + np.array([-400.0, 250.0])        # a marker-sized quad on a flat part of the image
    out, ok2, why = refine_corners_edge(image, np.concatenate([corners, blank]), CAM)
    assert np.abs(out[:k] - alone).max() < 1e-4 and np.array_equal(ok2[:k], ok)
    assert not ok2[k] and why[k].startswith("low contrast") and np.array_equal(out[k], blank[0])


def test_a_crop_around_the_markers_gives_the_corners_of_the_whole_image() -> None:
    """The detection workers keep only a crop around each image's markers (crop_around): the edge refinement of the
    crop is that of the whole image bit for bit; a pass that samples outside the crop reads the whole image again
    (same corners), or without a way to do so is an InputError; a non-linear response takes the whole image."""
    from fgcal.vision.corners import EdgeRefineOptions, ImageCrop, crop_around, refine_corners_edge_many

    images = [_facing_samples(1, 4)[0][0]]
    corners = [detect_refined(im, "DICT_4X4_50", "none")[1] for im in images]
    whole = refine_corners_edge_many(images, corners, CAM)
    crops = [crop_around(im, c) for im, c in zip(images, corners, strict=True)]
    assert all(cr.pixels.size < 0.5 * im.size and not np.shares_memory(cr.pixels, im)
               for cr, im in zip(crops, images, strict=True))
    for (a, ok_a, why_a), (b, ok_b, why_b) in zip(whole, refine_corners_edge_many(crops, corners, CAM), strict=True):
        assert ok_a.sum() >= 4 and np.array_equal(a, b) and np.array_equal(ok_a, ok_b) and why_a == why_b
    reads = []
    small = ImageCrop(images[0][:10, :10].copy(), 0, 0, images[0].shape, lambda: reads.append(1) or images[0])
    assert np.array_equal(refine_corners_edge_many([small], corners[:1], CAM)[0][0], whole[0][0]) and reads
    with pytest.raises(InputError, match="outside the image crop"):
        refine_corners_edge_many([ImageCrop(small.pixels, 0, 0, small.shape)], corners[:1], CAM)
    gamma = EdgeRefineOptions(response="gamma", response_gamma=2.2)
    with pytest.raises(InputError, match="non-linear response needs the whole image"):
        refine_corners_edge_many([crops[0]], corners[:1], CAM, gamma)
    again = crop_around(images[0], corners[0], full=lambda: images[0])
    assert np.array_equal(refine_corners_edge_many([again], corners[:1], CAM, gamma)[0][0],
                          refine_corners_edge(images[0], corners[0], CAM, gamma)[0])


def test_early_passes_with_fewer_profiles_give_the_accuracy_of_all(facing_renders: list) -> None:
    """The passes before the last only centre the next pass's profiles: with half the profiles there (the default)
    the corners are those of all profiles to a few hundredths of a pixel and as close to the renderer's truth; a
    single pass (the last) is the same either way, two passes are not (the option is used)."""
    from fgcal.vision.corners import EdgeRefineOptions
    from fgcal.vision.detect import detect_markers, make_detector

    assert EdgeRefineOptions().early_pass_profiles == 12
    det = make_detector("DICT_4X4_50", "subpix")
    err = {12: [], None: []}
    for image, visible, _ in facing_renders[:3]:
        ids, corners = detect_markers(image, det)
        truth = np.array([visible[int(i)] for i in ids])
        out = {n: refine_corners_edge(image, corners, CAM, EdgeRefineOptions(early_pass_profiles=n)) for n in err}
        assert out[12][1].all() and out[None][1].all()
        assert np.abs(out[12][0] - out[None][0]).max() < 0.03
        for n in err:
            err[n].append((out[n][0] - truth).ravel())
        for passes, differ in ((1, False), (2, True)):
            a, b = (refine_corners_edge(image, corners, CAM, EdgeRefineOptions(early_pass_profiles=n,
                                                                                iterations=passes))[0] for n in err)
            assert (np.abs(a - b).max() > 1e-3) == differ
    rms = {n: float(np.sqrt(np.mean(np.concatenate(e) ** 2))) for n, e in err.items()}
    assert rms[12] <= 1.1 * rms[None] + 0.005, rms
    with pytest.raises(InputError, match="early_pass_profiles >= 4"):
        EdgeRefineOptions(early_pass_profiles=3)
