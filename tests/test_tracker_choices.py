"""The tracker graph's defaults decided by fast grouped cross-validation (fgcal.solvers.tracker.tracker_choices,
issue 18)."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from fgcal.errors import InputError
from fgcal.io.dataset import load_dataset, write_dataset_files
from fgcal.io.robot_file import load_robot
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.setup import MeasurementType
from fgcal.records.digest import choices_rows
from fgcal.solvers.core.choices import Choice
from fgcal.solvers.core.model_selection import select_model
from fgcal.solvers.pipeline import solve_measurements
from fgcal.solvers.tracker.tracker import HeldOutRows, default_model, evaluate
from fgcal.solvers.tracker.tracker_choices import MIN_CONFIGURATIONS, decide, select_model_fast
from tests.tracker_sets import T_TOOL_PROBE, T_TRACKER_BASE, UR10, tracker_set

POSE = MeasurementType.POSE

ROOT = Path(__file__).resolve().parents[1]
UR5 = ROOT / "configs" / "robots" / "ur5.yaml"


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:
    """60 configurations (+ 5 repeats) of a perturbed UR10 (tests/tracker_sets.py)."""
    return tracker_set(tmp_path_factory.mktemp("trk") / "s", m=60, seed=0, repeats=5).path


@pytest.fixture(scope="module")
def small_default(small):
    return solve_measurements(load_dataset(small))


def test_default_solve_records_every_choice_with_its_cv_evidence(small_default):
    res = small_default
    choices = [Choice.from_dict(c) for c in res.metrics["choices"]]
    assert [c.what for c in choices] == ["model", "harmonics", "prior scale", "noise", "outlier refit"]
    model, prior = choices[0], choices[2]
    assert choices[1].chosen == model.chosen      # an exact-model render: no joint harmonic kept
    assert model.unit == "mm" and model.baseline == "frames" and len(model.rows) >= 5
    assert sum(r["chosen"] for r in model.rows) == 1
    assert all({"candidate", "mean_mm", "se_mm", "kfold_mean_mm", "n_folds"} <= set(r) for r in model.rows)
    # the solve uses what the CV chose; the table is the model-selection table of --model auto, one-step method
    assert res.options["model"] == model.chosen
    assert prior.chosen == ("none" if res.options["prior_scale"] is None else f"{res.options['prior_scale']:g}")
    assert res.model_selection.timings["method"] == "one-step" and res.model_selection.chosen_model == model.chosen
    assert "left-out mean mm" in model.line()
    # a perturbed-geometry truth: a geometric model (not the frames alone) is chosen; the fit reaches the noise
    assert model.chosen.startswith(("dh", "poe"))
    assert res.validation.position_mean_mm < 0.05 and res.validation.n > 0
    assert res.verdict.status == "calibrated", res.verdict.headline()
    held = next(c for c in res.verdict.checks if c.name == "held_out")
    assert held.values["reference"] == "cross-validation on the calibration rows"
    assert res.timings["choices"] > 0
    # the report's Choices table lists every candidate with its left-out mean [mm]
    rows = {r[0]: r for r in choices_rows(res.choices)}
    assert rows["model"][1] == model.chosen and "frames" in rows["model"][3] and " mm" in rows["model"][3]


def test_options_given_are_not_cross_validated(small):
    res = solve_measurements(load_dataset(small), model="dh", prior_scale=1.0, estimate_noise=False)
    # only the outlier refit threshold, which was not given, is still decided (nothing to cross-validate here)
    assert [c["what"] for c in res.metrics["choices"]] == ["outlier refit"] and res.options["model"] == "dh"
    assert res.verdict.status == "calibrated"
    held = next(c for c in res.verdict.checks if c.name == "held_out")
    assert held.values["reference"] == "the calibration rows"


def test_candidates_are_the_models_the_cv_chooses_from(small):
    ds = load_dataset(small)
    res = solve_measurements(ds, candidates=("frames", "dh"), prior_scale=1.0, estimate_noise=False)
    model = Choice.from_dict(res.metrics["choices"][0])
    assert model.what == "model" and [r["candidate"] for r in model.rows] == ["frames", "dh"]
    assert res.options["model"] == model.chosen
    with pytest.raises(InputError, match="candidates applies to the tracker graph"):
        solve_measurements(ds, "staged", candidates=("dh",))


def test_too_few_configurations_keep_the_declared_defaults():
    robot = load_robot(UR10)
    n = MIN_CONFIGURATIONS - 1
    Q = np.zeros((n, 6)) + np.linspace(0, 1, n)[:, None]
    out = decide(robot, Q, np.tile(np.eye(4), (n, 1, 1)), np.arange(n), POSE, 2.5e-4, 5e-4)
    assert out.model == default_model(robot) and out.prior_scale == 1.0 and out.sigma_xyz == 2.5e-4
    assert [c.what for c in out.choices] == ["model", "prior scale", "noise"]
    assert all(c.chosen == "declared" and "too few" in c.note for c in out.choices)
    assert not out.start and not out.left_out_mm


def test_one_step_folds_agree_with_refitted_folds(tmp_path):
    s = tracker_set(tmp_path / "c", m=60, seed=3, repeats=0, truth="compliant")
    ds = load_dataset(s.path)
    Q, M, pid = ds.samples.joints, ds.samples.measured, ds.samples.pose_id
    args = (ds.robot, Q, M, pid, POSE, 2.5e-4, 5e-4, ("dh", "dh+compliance", "poe"), (1.0,))
    kw = {"k": 3, "blocked_joints": (1,), "T_tool_probe0": T_TOOL_PROBE}
    fast = select_model_fast(*args, **kw).selection
    slow = select_model(*args, **kw)
    assert fast.chosen_model == slow.chosen_model == "dh+compliance[2,3]"
    for a, b in zip(fast.rows, slow.rows, strict=True):
        assert a.model == b.model
        for kind in ("kfold", "blocked"):
            assert a.scores(kind).mean == pytest.approx(b.scores(kind).mean, rel=0.15), (a.model, kind)


def _with_robot(src: Path, dst: Path, robot: Path) -> Path:
    shutil.copytree(src, dst)
    meta = yaml.safe_load((dst / "dataset.yaml").read_text())
    meta["robot"] = str(robot)
    (dst / "dataset.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    return dst


def test_a_wrong_robot_file_is_not_trusted(small, tmp_path):
    res = solve_measurements(load_dataset(_with_robot(small, tmp_path / "ur5", UR5)))
    assert res.verdict.status == "not trusted", res.verdict.headline()
    assert {"plausibility", "scale"} & {c.name for c in res.verdict.checks if c.status == "fail"}


def test_swapped_joint_columns_are_not_trusted(small, tmp_path):
    ds = load_dataset(small)
    J = ds.samples.joints.copy()
    J[:, [1, 2]] = J[:, [2, 1]]
    meta = yaml.safe_load((small / "dataset.yaml").read_text())
    meta["robot"] = str(UR10)
    path = write_dataset_files(tmp_path / "swap", meta, replace(ds.samples, joints=J))
    res = solve_measurements(load_dataset(path))
    assert res.verdict.status == "not trusted", res.verdict.headline()


def test_cv_blocked_joints_sets_the_blocked_folds_the_rule_decides_on(small, small_default):
    def n_folds(res) -> set[int]:
        return {r["n_folds"] for r in Choice.from_dict(res.metrics["choices"][0]).rows}

    six = solve_measurements(load_dataset(small), cv_blocked_joints=range(6))
    assert max(n_folds(six)) > max(n_folds(small_default))     # low / high folds of joints 4-6 too
    for bad in ((), (0, 0), (6,), "012", (1.0,)):
        with pytest.raises(InputError, match=r"cv_blocked_joints must be distinct joint indices 0\.\.5"):
            solve_measurements(load_dataset(small), cv_blocked_joints=bad)
    with pytest.raises(InputError, match="cv_blocked_joints applies to the tracker graph's model choice only"):
        solve_measurements(load_dataset(small), "staged", cv_blocked_joints=(0,))


def test_cv_harmonics_is_a_bool_of_the_graph_only(small):
    for bad in ("no", 0, None):
        with pytest.raises(InputError, match="cv_harmonics must be True or False"):
            solve_measurements(load_dataset(small), cv_harmonics=bad)
    with pytest.raises(InputError, match="cv_harmonics applies to the tracker graph's model choice only"):
        solve_measurements(load_dataset(small), "staged", cv_harmonics=False)


def test_held_out_rows_give_evaluates_position_errors(small):
    """:class:`HeldOutRows` (how the CV folds score a candidate) gives :func:`evaluate`'s position errors for robots
    with and without compliance and periodic terms, its gravity torques kept per mass model."""
    ds = load_dataset(small)
    robot, Q, M = ds.robot, ds.samples.joints[:25], ds.samples.measured[:25]
    rows = HeldOutRows(Q, M, POSE)
    rng = np.random.default_rng(3)
    for name in ("dh", "dh+compliance", "dh+compliance+periodic x2", "offsets"):
        model = ErrorModel.from_name(name, robot)
        for _ in range(2):
            rob = model.apply(robot, 1e-4 * rng.standard_normal(model.n_params))
            want = evaluate(rob, T_TRACKER_BASE, T_TOOL_PROBE, Q, M, POSE)["position_errors_mm"]
            np.testing.assert_allclose(rows.position_mm(rob, T_TRACKER_BASE, T_TOOL_PROBE), want, rtol=1e-12)
    assert len(rows._torques) == 1      # one mass model: its torques at these rows computed once
    points = HeldOutRows(Q, M[:, :3, 3], MeasurementType.POINT)
    np.testing.assert_allclose(points.position_mm(robot, T_TRACKER_BASE, T_TOOL_PROBE), evaluate(
        robot, T_TRACKER_BASE, T_TOOL_PROBE, Q, M[:, :3, 3], MeasurementType.POINT)["position_errors_mm"], rtol=1e-12)
    with pytest.raises(InputError, match="joints"):
        HeldOutRows(Q[:, :5], M, POSE).position_mm(robot, T_TRACKER_BASE, T_TOOL_PROBE)
