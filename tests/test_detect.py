"""Marker detection, the detections cache, ChArUco intrinsics (synthetic images drawn with OpenCV)."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

import fgcal.vision.detect as detect_mod
from fgcal.errors import DetectionError, InputError
from fgcal.kinematics.lie import exp_so3
from fgcal.vision.detect import Detections, DetectorSettings, detect_images, detect_markers, make_detector
from fgcal.vision.intrinsics import calibrate_charuco, charuco_board

DICT = "DICT_4X4_50"
MARKER_PX = 80


def marker_canvas(ids: list[int], positions: list[tuple[int, int]], size=(480, 640), blur=0.8):
    """White canvas with markers pasted at integer top-left positions; returns image and true corners."""
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    img = np.full(size, 255, np.uint8)
    corners = []
    for mid, (x0, y0) in zip(ids, positions, strict=True):
        img[y0:y0 + MARKER_PX, x0:x0 + MARKER_PX] = cv2.aruco.generateImageMarker(d, mid, MARKER_PX)
        # pixel (i, j) covers [i - 0.5, i + 0.5]: the black square's corners sit on pixel boundaries
        a, b = x0 - 0.5, y0 - 0.5
        corners.append([[a, b], [a + MARKER_PX, b], [a + MARKER_PX, b + MARKER_PX], [a, b + MARKER_PX]])
    img = cv2.GaussianBlur(img, (0, 0), blur)
    return img, np.array(corners, float)


def test_detect_markers_on_drawn_canvas():
    ids_true = [3, 7, 12]
    img, corners_true = marker_canvas(ids_true, [(60, 60), (300, 90), (150, 300)])
    ids, corners_px = detect_markers(img, make_detector(DICT))
    assert ids.shape == (3,) and corners_px.shape == (3, 4, 2)
    order = np.argsort(ids)
    assert ids[order].tolist() == ids_true
    err = np.linalg.norm(corners_px[order] - corners_true, axis=-1)
    assert err.max() < 0.3, err  # subpixel corners on a clean, slightly blurred render
    # a BGR image gives the same answer
    ids_bgr, corners_bgr = detect_markers(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), make_detector(DICT))
    assert np.allclose(np.sort(ids_bgr), ids_true)


def test_detect_markers_empty_image():
    ids, corners = detect_markers(np.full((100, 100), 255, np.uint8), make_detector(DICT))
    assert ids.shape == (0,) and corners.shape == (0, 4, 2)


def test_wrong_dictionary_name():
    with pytest.raises(InputError, match="unknown ArUco dictionary 'DICT_4X4_5000'"):
        make_detector("DICT_4X4_5000")
    with pytest.raises(InputError, match="unknown ArUco dictionary"):
        detect_images([], "not_a_dictionary")
    with pytest.raises(InputError, match="refine must be one of"):
        make_detector(DICT, refine="magic")


@pytest.fixture
def image_folder(tmp_path):
    paths = []
    for k in range(4):
        img, _ = marker_canvas([k, k + 10], [(40, 40), (300, 200)])
        p = tmp_path / f"img{k}.png"
        cv2.imwrite(str(p), img)
        paths.append(p)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((120, 160), 255, np.uint8))
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"this is not a png")
    return paths + [blank, broken, tmp_path / "missing.png"]


def test_detect_images_skips_bad_files(image_folder):
    seen = []
    det = detect_images(image_folder, DICT, progress=lambda done, total: seen.append((done, total)))
    assert det.n_images == 7 and len(det.marker_id) == 8
    assert det.skipped == {4: "no markers", 5: "unreadable: not an image", 6: "unreadable: missing file"}
    assert det.images_with_markers().tolist() == [0, 1, 2, 3]
    ids, corners = det.for_image(2)
    assert sorted(ids.tolist()) == [2, 12] and corners.shape == (2, 4, 2)
    assert seen[-1] == (7, 7)
    assert np.all(det.seconds > 0)


def test_parallel_equals_serial(image_folder, monkeypatch):
    """Worker processes give the serial result bit for bit (edge refinement included), bad files included."""
    started = []
    context = detect_mod._process_context
    monkeypatch.setattr(detect_mod, "_process_context", lambda: started.append(1) or context())
    paths = image_folder * 2                     # 14 images: enough for two workers
    settings = DetectorSettings(DICT, refine="edge")
    camera = None
    a = detect_images(paths, DICT, workers=1, settings=settings, camera=camera)
    assert not started
    seen = []
    b = detect_images(paths, DICT, workers=2, settings=settings, camera=camera,
                      progress=lambda done, total: seen.append((done, total)))
    assert started and seen[-1] == (14, 14)
    assert np.array_equal(a.image_index, b.image_index) and np.array_equal(a.marker_id, b.marker_id)
    assert np.array_equal(a.corners_px, b.corners_px) and a.skipped == b.skipped
    assert a.fallback_reason.tolist() == b.fallback_reason.tolist()
    # the helper, not waited for once it said it is done, exits on its own (reaped by multiprocessing)
    import multiprocessing
    import time

    deadline = time.monotonic() + 10.0
    while any(p.name == "fgcal-detect" for p in multiprocessing.active_children()) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not [p for p in multiprocessing.active_children() if p.name == "fgcal-detect"]


def test_a_failing_or_dying_helper_process_is_an_error(image_folder, monkeypatch, tmp_path):
    """Two workers are this process and a helper: an exception of the helper's job is raised here (the same type),
    and a helper that dies is a DetectionError naming its exit code, never a silently shorter result. (This
    process is held on its first batch so that the helper takes one.)"""
    import time

    parent = os.getpid()
    call = detect_mod._DetectJob.__call__
    paths = image_folder[:4] * 3                   # 12 readable images, 6 batches on two workers

    def failing(exit_helper: bool, after_taking: int = 0):
        def job(self, items):
            if os.getpid() == parent:
                time.sleep(0.3)
            else:
                items = iter(items)
                for _ in range(after_taking):          # images this helper took (they never come back)
                    next(items)
                if exit_helper:
                    os._exit(3)
                raise InputError("helper job failed")
            return call(self, items)
        return job

    if detect_mod._process_context().get_start_method() != "fork":
        # the patched job reaches the helper only when it is forked, and this process is not forked from while
        # other threads run (an earlier test's dask IO loop stays): the test itself in a fresh interpreter
        _run_in_a_fresh_interpreter("test_a_failing_or_dying_helper_process_is_an_error", tmp_path)
        return
    monkeypatch.setattr(detect_mod._DetectJob, "__call__", failing(False))
    with pytest.raises(InputError, match="helper job failed"):
        detect_images(paths, DICT, workers=2)
    for taken in (0, 2):                           # dead before taking an image, or with two taken
        monkeypatch.setattr(detect_mod._DetectJob, "__call__", failing(True, taken))
        with pytest.raises(DetectionError, match="worker process died \\(exit code 3\\)"):
            detect_images(paths, DICT, workers=2)


def _run_in_a_fresh_interpreter(test: str, tmp_path) -> None:  # noqa: ANN001 - pytest's tmp_path
    """Run one test of this file in a new Python process (one thread: detection forks its helper there)."""
    import subprocess
    import sys

    if os.environ.get("FGCAL_TEST_FRESH_INTERPRETER"):
        pytest.fail(f"{test}: a fresh interpreter cannot fork the detection helper either")
    env = {**os.environ, "FGCAL_TEST_FRESH_INTERPRETER": "1"}
    run = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:xdist", "-p", "no:cacheprovider",
                          "--basetemp", str(tmp_path / "fresh"), f"{__file__}::{test}"],
                         capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    assert "1 passed" in run.stdout, run.stdout[-2000:]


def test_workers_take_images_one_at_a_time_in_batches():
    """Workers share one counter: each batch takes an image only when it asks for the next one (after detecting the
    previous), at most BATCH_IMAGES per batch; interleaved batches take every image once, in order, and a batch
    started when none is left is empty."""
    import multiprocessing

    items = list(range(20))
    counter = multiprocessing.get_context("fork" if os.name == "posix" else "spawn").Value("i", 0)
    a, b = detect_mod._claims(counter, items), detect_mod._claims(counter, items)
    taken = [next(a), next(b), next(b), next(a)]
    assert taken == [0, 1, 2, 3] and counter.value == 4          # nothing taken before it is asked for
    rest_a = list(a)
    assert len(taken[::3] + rest_a) == detect_mod.BATCH_IMAGES    # a's batch: full, the images not yet taken
    rest = list(b) + [i for batch in iter(lambda: list(detect_mod._claims(counter, items)), []) for i in batch]
    assert sorted(taken + rest_a + rest) == items
    assert list(detect_mod._claims(counter, items)) == []


def test_cache_round_trip_and_hit(image_folder, tmp_path, monkeypatch):
    cache = tmp_path / "cache" / "detections.npz"
    first = detect_images(image_folder, DICT, cache_path=cache)
    assert cache.exists() and not list(cache.parent.glob("*.tmp*"))
    loaded = Detections.load(cache)
    assert loaded.image_paths == first.image_paths and loaded.skipped == first.skipped
    assert np.array_equal(loaded.corners_px, first.corners_px) and loaded.settings_key == first.settings_key

    # Second run: nothing is detected again (the detector would raise).
    def boom(*_args, **_kw):
        raise AssertionError("detect_markers called on a cache hit")

    monkeypatch.setattr(detect_mod, "detect_markers", boom)
    second = detect_images(image_folder, DICT, cache_path=cache)
    assert np.array_equal(second.corners_px, first.corners_px) and second.skipped == first.skipped
    monkeypatch.undo()

    # Touch one image: only that one is detected again.
    st = os.stat(image_folder[1])
    os.utime(image_folder[1], ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    calls = []
    real = detect_mod.detect_markers
    monkeypatch.setattr(detect_mod, "detect_markers", lambda img, d: calls.append(1) or real(img, d))
    third = detect_images(image_folder, DICT, cache_path=cache)
    # image 1 plus the two unreadable/missing files (never cached)
    assert len(calls) == 1 and np.isfinite(third.seconds[1]) and np.isnan(third.seconds[0])
    assert np.array_equal(third.marker_id, first.marker_id)

    # Other detector settings: a cache miss.
    calls.clear()
    detect_images(image_folder, DICT, cache_path=cache, settings=DetectorSettings(DICT, subpix_win_size=3))
    assert len(calls) == 5


def test_bad_cache_file(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"nope")
    with pytest.raises(DetectionError, match="not a readable detections cache"):
        Detections.load(bad)


# ---------------------------------------------------------------- ChArUco intrinsics

BOARD = dict(squares_x=7, squares_y=5, square_length=0.04, marker_length=0.03, dictionary="DICT_5X5_100")


def render_charuco_views(n: int, rng: np.random.Generator, K: np.ndarray, size=(960, 720)):
    board = charuco_board(**BOARD)
    px_per_m = 2500.0
    tex = board.generateImage((int(7 * 0.04 * px_per_m), int(5 * 0.04 * px_per_m)))
    A = np.array([[1 / px_per_m, 0, 0.5 / px_per_m], [0, 1 / px_per_m, 0.5 / px_per_m], [0, 0, 1]])
    centre = np.array([0.14, 0.10, 0.0])
    images = []
    for _ in range(n):
        R = exp_so3(rng.normal(0, 0.35, 3))
        t = np.array([rng.normal(0, 0.03), rng.normal(0, 0.03), rng.uniform(0.45, 0.6)]) - R @ centre
        H = K @ np.column_stack([R[:, 0], R[:, 1], t]) @ A
        images.append(cv2.warpPerspective(tex, H, size, flags=cv2.INTER_AREA, borderValue=255))
    return images


def test_charuco_intrinsics_on_rendered_board():
    rng = np.random.default_rng(0)
    K = np.array([[900.0, 0, 480.0], [0, 900.0, 360.0], [0, 0, 1]])
    images = render_charuco_views(8, rng, K)
    res = calibrate_charuco(images, **BOARD, flags=cv2.CALIB_FIX_K3)
    assert res.n_images_used >= 7 and res.per_image_rms_px.shape == (res.n_images_used,)
    assert res.rms_px < 0.5
    cam = res.camera
    assert (cam.width, cam.height) == (960, 720)
    assert abs(cam.fx - 900) < 9 and abs(cam.fy - 900) < 9
    assert abs(cam.cx - 480) < 8 and abs(cam.cy - 360) < 8


def test_too_few_charuco_images():
    blank = [np.full((480, 640), 255, np.uint8)] * 3
    with pytest.raises(DetectionError, match="only 0 usable images of 3, need at least 4; skipped: image 0: no "
                                             "ChArUco corners; image 1"):
        calibrate_charuco(blank, **BOARD)
    with pytest.raises(InputError, match="marker_length"):
        charuco_board(7, 5, 0.03, 0.04, "DICT_5X5_100")


def test_edge_refinement_never_drops_a_marker(tmp_path):
    """A marker the edge fit cannot refine (too small) keeps its subpix corners and is flagged with the reason
    (before, ``refine="edge"`` dropped it without a word)."""
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    img, _ = marker_canvas([3], [(60, 60)])
    img[300:318, 400:418] = cv2.GaussianBlur(cv2.aruco.generateImageMarker(d, 9, 18), (0, 0), 0.6)
    path = tmp_path / "two.png"
    cv2.imwrite(str(path), img)
    cache = tmp_path / "det.npz"
    det = detect_images([path], DICT, settings=DetectorSettings(DICT, refine="edge"), cache_path=cache)
    assert sorted(det.marker_id.tolist()) == [3, 9]
    small = det.marker_id == 9
    assert det.fallback.tolist() == small.tolist()
    assert "too small" in det.fallback_reason[small][0] and "subpix corners kept" in det.fallback_reason[small][0]
    assert det.fallback_counts() == {next(iter(det.fallback_counts())): 1}
    # the kept corners are OpenCV's subpix corners of that marker
    sub = detect_images([path], DICT, settings=DetectorSettings(DICT, refine="subpix"))
    assert np.allclose(det.corners_px[small], sub.corners_px[sub.marker_id == 9])
    # the flags survive the cache
    again = Detections.load(cache)
    assert again.fallback.tolist() == det.fallback.tolist()
    assert list(again.fallback_reason) == list(det.fallback_reason)


def test_count_reasons_groups_numbers():
    from fgcal.vision.detect import count_reasons

    assert count_reasons(["too small: 12 px", "too small: 9.5 px", "low contrast"]) == {
        "too small: # px": 2, "low contrast": 1}


def test_detections_of_saddle_corners_have_one_point_each():
    det = Detections.from_lists([np.array([0, 1]), np.zeros(0, int)], [np.zeros((2, 1, 2)), np.zeros((0, 4, 2))])
    assert det.corners_px.shape == (2, 1, 2) and det.skipped == {1: "no markers"}


def test_fgcal_detect_prints_fallbacks_by_reason(tmp_path, capsys):
    import yaml

    from fgcal.cli.main import main

    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    img, _ = marker_canvas([0], [(60, 60)])
    img[300:318, 400:418] = cv2.GaussianBlur(cv2.aruco.generateImageMarker(d, 1, 18), (0, 0), 0.6)
    (tmp_path / "images").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "a.png"), img)
    target = {"type": "marker-map", "dictionary": DICT, "marker_length": 0.03,
              "markers": {0: {"xyz": [0, 0, 0], "quat_wxyz": [1, 0, 0, 0]},
                          1: {"xyz": [0.1, 0, 0], "quat_wxyz": [1, 0, 0, 0]}}}
    (tmp_path / "dataset.yaml").write_text(yaml.safe_dump({
        "format": "fgcal-dataset/1", "target": target,
        "camera": {"width": 640, "height": 480, "fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0}}))
    (tmp_path / "samples.csv").write_text("image,x,y,z,qw,qx,qy,qz\na.png,0,0,0,1,0,0,0\n")
    assert main(["detect", str(tmp_path), "--no-cache"]) == 0
    out = capsys.readouterr().out
    assert "2 markers (refine edge)" in out
    assert "1 of 2 markers kept their subpix corners because the edge fit failed (none dropped)" in out
    assert "1 x edge fit failed (too small: # px across" in out


def test_dataset_detection_refines_edges_with_the_dictionarys_cells_and_the_declared_response():
    """The detection path of datasets used 6 cells (DICT_4X4's) for every dictionary; the tools measured with
    the dictionary's own. images: {gamma} reaches the edge refinement and the cache key."""
    assert DetectorSettings("DICT_4X4_50").edge_options().n_cells == 6
    assert DetectorSettings("DICT_6X6_250").edge_options().n_cells == 8
    assert DetectorSettings("DICT_5X5_100").edge_options().response == "linear"
    o = DetectorSettings("DICT_5X5_100", image_gamma=2.2).edge_options()
    assert (o.n_cells, o.response, o.response_gamma) == (7, "gamma", 2.2)
    assert DetectorSettings("DICT_5X5_100", image_gamma=2.2).key() != DetectorSettings("DICT_5X5_100").key()


def test_images_decoded_into_one_buffer_are_those_decoded_alone(tmp_path):
    """A batch decodes into the previous image's buffer when the sizes match; another size, a file that is not an
    image (OpenCV would hand back the buffer unchanged) and a truncated one decode as cv2.imread alone does."""
    a, _ = marker_canvas([1], [(40, 40)])
    b, _ = marker_canvas([2], [(200, 100)])
    small, _ = marker_canvas([3], [(20, 20)], size=(200, 240))
    paths = {}
    for name, img in (("a", a), ("b", b), ("small", small)):
        paths[name] = str(tmp_path / f"{name}.png")
        cv2.imwrite(paths[name], img)
    (tmp_path / "text.png").write_text("not an image")
    buffer = detect_mod._decode(paths["a"], None)
    assert np.array_equal(buffer, a)
    into = detect_mod._decode(paths["b"], buffer)
    assert np.shares_memory(into, buffer) and np.array_equal(into, b)
    assert np.array_equal(detect_mod._decode(paths["small"], buffer), small)
    assert detect_mod._decode(str(tmp_path / "text.png"), buffer) is None
    data = (tmp_path / "b.png").read_bytes()
    for n in (60, 300, len(data) // 2):                # cut in the header, in the first chunk, in the pixels
        (tmp_path / "cut.png").write_bytes(data[:n])
        assert detect_mod._decode(str(tmp_path / "cut.png"), buffer) is None
    from PIL import Image

    for orientation in (3, 6):                         # EXIF-rotated JPEGs: 180 deg (the same size), 90 deg (not)
        jpg = Image.fromarray(b)
        exif = jpg.getexif()
        exif[0x0112] = orientation
        jpg.save(tmp_path / "rotated.jpg", exif=exif.tobytes(), quality=95)
        alone = cv2.imread(str(tmp_path / "rotated.jpg"), cv2.IMREAD_GRAYSCALE)
        assert np.array_equal(detect_mod._decode(str(tmp_path / "rotated.jpg"), buffer.copy()), alone)
    marked = a.copy()
    marked[-1] = detect_mod._row_mark(a.shape[1])       # an image with the mark itself: decoded again, the same
    cv2.imwrite(paths["a"], marked)
    assert np.array_equal(detect_mod._decode(paths["a"], buffer), marked)
