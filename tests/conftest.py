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
