"""Shared fixtures: repository paths, the shared real datasets (skip when absent), robots."""

from __future__ import annotations

import os

# fgcal's dense problems are small (tens to hundreds of columns): OpenBLAS threads only add overhead there, and on
# a loaded 2-core machine they made small SVDs and products 10-35x slower (measured 2026-12-15). Set before numpy
# is imported; an explicit setting in the environment wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def shared_datasets() -> Path:
    path = SHARED / "datasets"
    if not path.is_dir():
        pytest.skip("../shared/datasets is not present")
    return path


@pytest.fixture(scope="session")
def ur5():
    from fgcal import load_robot

    return load_robot(REPO / "configs" / "robots" / "ur5.yaml")


_QUICK_PNG: list[bytes] = []


def quick_savefig(fig, fname, *args, **kwargs) -> None:  # noqa: ANN001, ARG001 - Figure.savefig's signature
    """``Figure.savefig`` without the drawing: the figure's artists are built as before (every plotting function
    runs on the test's data), but constrained layout and rasterisation, ~3/4 of a report's figure time, are left
    out; the file gets one small real PNG (drawn once per process). Only for tests that do not look at the images:
    tests/test_report.py and tests/test_report_tracker.py keep drawing every figure of each report kind."""
    if not _QUICK_PNG:
        import io

        from matplotlib.figure import Figure

        small = Figure(figsize=(2, 1), dpi=100)
        small.add_subplot().set_title("fgcal test figure")
        buf = io.BytesIO()
        _REAL_SAVEFIG[0](small, buf, format="png")
        _QUICK_PNG.append(buf.getvalue())
    if hasattr(fname, "write"):
        fname.write(_QUICK_PNG[0])
    else:
        Path(fname).write_bytes(_QUICK_PNG[0])


_REAL_SAVEFIG: list = []


def use_quick_figures(mp: pytest.MonkeyPatch) -> None:
    """Patch :func:`quick_savefig` in with ``mp`` (a test's monkeypatch, or ``pytest.MonkeyPatch.context()`` in a
    module-scoped fixture)."""
    from matplotlib.figure import Figure

    if not _REAL_SAVEFIG:
        _REAL_SAVEFIG.append(Figure.savefig)
    mp.setattr(Figure, "savefig", quick_savefig)


@pytest.fixture
def quick_figures(monkeypatch):
    """Report and plan figures built but not drawn in this test (:func:`quick_savefig`)."""
    use_quick_figures(monkeypatch)


#: what may appear in the checkout while the suite runs (the wheel build of tests/test_install.py, caches)
_BUILD_ARTIFACTS = {"build", "dist", "fgcal.egg-info", ".pytest_cache", ".ruff_cache", ".venv", ".fgcal-cache"}


@pytest.fixture(scope="session", autouse=True)
def _nothing_written_into_the_checkout():
    """Tests write only under their tmp folders: a file that appears in the checkout's root during the session
    (e.g. a command whose mutated ``--out`` is a relative path) fails the session."""
    before = set(os.listdir(REPO))
    yield
    new = sorted(set(os.listdir(REPO)) - before - _BUILD_ARTIFACTS)
    assert not new, f"the suite wrote into the checkout {REPO}: {new[:10]}"


#: Wall seconds per test file in a full run at load ~6 (2026-12-25 12:28-12:41 UTC, per-test durations summed by
#: file; the files that take the quick_figures fixture since then scaled by their measured CPU), the files over ~15 s.
#: Only their ranking matters: with ``--dist loadfile`` one file runs on one worker, and xdist's default order (files
#: with the most tests first) left heavy files with few tests (test_report_tracker, test_cli_pipeline,
#: test_error_model_camera) to the end, where one worker ran them while the other idled. Heaviest file first
#: (longest-processing-time scheduling) keeps both workers busy to the end. A file not listed keeps its collection
#: order after these; a stale entry only costs balance, never coverage. Refresh from a full run's durations
#: (docs/testing.md).
FILE_COST_S = {
    "test_cli_pipeline.py": 98, "test_parallel.py": 92, "test_report_tracker.py": 76, "test_solve_end_to_end.py": 54,
    "test_fuzz.py": 53, "test_outliers.py": 51, "test_report.py": 47, "test_error_model_camera.py": 47,
    "test_camera_models.py": 43, "test_rosbag_import.py": 42, "test_plan.py": 38, "test_trust.py": 35,
    "test_handeye_compare.py": 31, "test_intrinsics_rejection.py": 29, "test_identify.py": 28,
    "test_tracker_choices.py": 27, "test_drift.py": 26, "test_hand_eye_cv.py": 25, "test_eye_in_hand_render.py": 24,
    "test_refit_cv.py": 23, "test_ical_positioner.py": 22, "test_handeye_only.py": 21, "test_board_detect.py": 21,
    "test_charuco_both.py": 21, "test_sim_effects.py": 20, "test_cli_history.py": 19, "test_report_digest.py": 19,
    "test_boards_solve.py": 19, "test_input_surfaces.py": 18, "test_outputs.py": 17, "test_model_selection.py": 17,
    "test_deploy_exports.py": 17, "test_layers.py": 17, "test_robot.py": 16, "test_install.py": 16,
    "test_noise.py": 15,
}


def pytest_configure(config):
    """xdist reorders the files by test count unless told not to: keep the order of
    :func:`pytest_collection_modifyitems` (the same as ``--no-loadscope-reorder``; an explicit flag is the same)."""
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(items):
    """Heaviest files of :data:`FILE_COST_S` first, the rest in collection order (a stable sort on the file name
    only: deterministic, so every xdist worker collects the same order; tests within a file keep theirs)."""
    items.sort(key=lambda item: -FILE_COST_S.get(item.path.name, 0))
