"""The result's typed error model (issue 21 step 4): ``poe`` is an ErrorModel (``free_twists``), a result carries
the model its solver fitted in ``CalibrationResult.error_model``, calibration.yaml writes it as ``error_model:`` and
files written before that key still load (the name from ``metrics.model.model``, the staged method's free POE)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from fgcal.io.robot_file import load_robot
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.setup import MeasurementType
from fgcal.records.result import CalibrationResult, ResultError, load_result

POSE = MeasurementType.POSE


REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ur10():
    return load_robot(REPO / "configs" / "robots" / "ur10.yaml")


def _saved(folder: Path, robot, method: str = "graph", model: ErrorModel | None = None) -> Path:
    metrics = {} if model is None else {"model": {"model": model.name, "n_parameters": model.n_params}}
    CalibrationResult(method=method, setup="eye-to-hand", robot=robot, robot_nominal=robot, converged=True,
                      status="converged", metrics=metrics, error_model=model).save(folder)
    return folder


def _rewrite(folder: Path, change) -> None:
    path = folder / "calibration.yaml"
    data = yaml.safe_load(path.read_text())
    change(data)
    path.write_text(yaml.safe_dump(data))


def test_poe_alone_is_the_free_twists(ur10):
    assert ErrorModel.from_name("poe", ur10).free_twists
    assert ErrorModel("poe", 6).n_params == 36
    for name in ("poe+compliance", "dh", "offsets", "frames", "dh+gains"):
        assert not ErrorModel.from_name(name, ur10).free_twists, name


@pytest.mark.parametrize("name", ["dh+compliance", "poe", "offsets"])
def test_a_saved_result_keeps_its_typed_error_model(tmp_path, ur10, name):
    model = ErrorModel.from_name(name, ur10)
    folder = _saved(tmp_path / "r", ur10, model=model)
    assert yaml.safe_load((folder / "calibration.yaml").read_text())["error_model"] == model.name
    back = load_result(folder).error_model
    assert isinstance(back, ErrorModel)
    assert (back.name, back.n_params, back.free_twists) == (model.name, model.n_params, name == "poe")
    assert back.compliance == model.compliance


def test_a_result_without_a_model_saves_none(tmp_path, ur10):
    folder = _saved(tmp_path / "r", ur10)
    assert yaml.safe_load((folder / "calibration.yaml").read_text())["error_model"] is None
    assert load_result(folder).error_model is None


def test_an_old_result_file_without_the_key_still_loads(tmp_path, ur10):
    """Files written before ``error_model:``: the model named in ``metrics.model.model``; the staged method's
    results (no model record) are its free POE; any other method without a record has none."""
    dh = _saved(tmp_path / "dh", ur10, model=ErrorModel.from_name("dh+compliance", ur10))
    staged = _saved(tmp_path / "staged", ur10, method="staged")
    bare = _saved(tmp_path / "bare", ur10)
    for folder in (dh, staged, bare):
        _rewrite(folder, lambda d: d.pop("error_model"))
        assert "error_model" not in yaml.safe_load((folder / "calibration.yaml").read_text())
    assert load_result(dh).error_model.name == "dh+compliance[2,3]"
    assert load_result(staged).error_model.free_twists
    assert load_result(bare).error_model is None
    # a model name this version cannot rebuild does not make the old file unreadable
    _rewrite(dh, lambda d: d["metrics"]["model"].update(model="helix+spin"))
    res = load_result(dh)
    assert res.error_model is None and res.metrics["model"]["model"] == "helix+spin"


def test_a_bad_error_model_is_a_one_line_error_naming_the_key(tmp_path, ur10):
    folder = _saved(tmp_path / "r", ur10, model=ErrorModel.from_name("dh", ur10))
    _rewrite(folder, lambda d: d.update(error_model="helix"))
    with pytest.raises(ResultError, match=r"calibration.yaml: error_model: error model 'helix'") as exc:
        load_result(folder)
    assert "\n" not in str(exc.value)


def test_the_solvers_set_the_typed_model(ur10):
    """Staged (camera and tracker) results are the free POE; the tracker graph's is the model it fitted."""
    from fgcal.solvers.tracker.tracker import TrackerOptions, solve_staged_tracker, solve_tracker

    rng = np.random.default_rng(0)
    lim = np.clip(ur10.limits, -np.pi, np.pi)
    Q = rng.uniform(0.5 * lim[:, 0], 0.5 * lim[:, 1], size=(12, 6))
    M = ur10.fk(Q)
    staged = solve_staged_tracker(ur10, Q, M, max_iterations=2)
    assert staged.error_model.free_twists and staged.error_model.n_joints == 6
    graph = solve_tracker(ur10, Q, M, POSE, 1e-5, 1e-4, TrackerOptions(model="offsets", compute_covariance=False))
    assert graph.error_model.name == graph.metrics["model"]["model"] == "offsets"
