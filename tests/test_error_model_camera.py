"""Issue 10, second part: camera model selection, dataset payload, gravity direction, compliance in planning."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

import fgcal
from fgcal.cli.main import main
from fgcal.errors import DatasetError, InputError
from fgcal.io.robot_file import load_robot
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.lie import exp_se3, inv_se3, log_se3, quat_wxyz_from_matrix
from fgcal.kinematics.setup import MeasurementType
from fgcal.sim.robots import compliant_robot
from fgcal.solvers.camera.camera_model_selection import calibration_only, select_camera_model
from fgcal.solvers.core.model_selection import blocked_splits, fit_tracker, grouped_kfold
from fgcal.testing import assert_jacobian_close, numerical_jacobian
from tests.conftest import REPO

POSE = MeasurementType.POSE

UR10 = REPO / "configs" / "robots" / "ur10.yaml"


@pytest.fixture(scope="module")
def camera_problem():
    """The paper-like UR5 cell (corner level), realistic truth (unit gains + compliance), 24 + 6 configurations."""
    from fgcal.sim.corners import simulate_corner_problem
    from tests.scenes import Q_CENTER, Q_SPREAD, small_scene

    rng = np.random.default_rng(3)
    scene, _ = small_scene(rng, n=2)
    scene = replace(scene, robot_actual=compliant_robot(scene.robot_nominal, rng))
    Q = scene.sample_configurations(30, rng, Q_CENTER, Q_SPREAD)
    return simulate_corner_problem(scene, Q, np.arange(30) < 24, rng, pixel_sigma_px=0.3)


def test_compliant_robot_has_unit_gains_zero_pitch_and_compliance():
    nominal = load_robot(UR10)
    r = compliant_robot(nominal, np.random.default_rng(0))
    w, v = r.twists[:, :3], r.twists[:, 3:]
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", w, v), 0.0, atol=1e-12)
    np.testing.assert_allclose(r.compliance, [0, 12e-6, 15e-6, 0, 0, 0])
    assert np.abs(r.twists - nominal.twists).max() > 1e-4        # the lines did move


def test_camera_selection_folds_and_table(camera_problem):
    cal = calibration_only(camera_problem)
    assert cal.n_configs == 24 and cal.is_calibration.all() and len(cal.observations) == 24
    assert set(cal.config_of_image) == set(range(24)) and cal.truth["joints"].shape == (24, 6)
    ids = np.arange(cal.n_configs)
    for sp in grouped_kfold(ids, 3) + blocked_splits(cal.joints, ids, (1,), 0.2):
        assert not (sp.calibration & sp.validation).any() and (sp.calibration | sp.validation).all()
    sel = select_camera_model(camera_problem, ("frames", "dh"), (1.0, 0.1), k=3, blocked_joints=(1,))
    rows = {(r.model, r.prior_scale): r for r in sel.rows}
    assert set(rows) == {("frames", 1.0), ("dh", 1.0), ("dh", 0.1)} and sel.unit == "px"
    # the nominal kinematics cannot predict held-out corners as well as a calibrated dh model
    assert rows[("dh", 1.0)].blocked.mean < 0.8 * rows[("frames", 1.0)].blocked.mean
    assert sel.chosen_model == "dh" and "within one standard error" in sel.reason
    assert rows[("dh", 1.0)].free_parameters == 30 and rows[("dh", 1.0)].blocked.truth_position_mean_mm is not None
    md = sel.markdown()
    assert "blocked mean [px]" in md and "blocked truth ΔP [mm]" in md
    assert sel.timings["graph_solves"] == 3 * (3 + 2)


@pytest.fixture(scope="module")
def camera_dataset(tmp_path_factory):
    from fgcal.sim.simulate import load_sim_config, simulate

    cfg = load_sim_config(REPO / "configs" / "sim" / "paper_ur5_ram.yaml",
                          {"mode": "corners", "n_calibration": 14, "n_validation": 4})
    return simulate(cfg, tmp_path_factory.mktemp("cam") / "ds")


def test_cli_camera_select_model_solve_auto_and_report(camera_dataset, tmp_path, monkeypatch, capsys,
                                                        quick_figures):
    import functools

    import fgcal.solvers.camera.camera_model_selection as cms

    out = tmp_path / "cv.json"
    assert main(["select-model", str(camera_dataset), "--models", "dh,poe", "--prior-scales", "1", "--folds", "2",
                 "--blocked-joints", "2", "--out", str(out), "-q"]) == 0
    sel = yaml.safe_load(out.read_text())
    assert sel["unit"] == "px" and sel["chosen_model"] in ("dh", "poe") and len(sel["rows"]) == 2
    assert main(["select-model", str(camera_dataset), "--prior-scales", "none", "-q"]) == 1
    assert "camera graph needs a prior" in capsys.readouterr().err
    # the wiring is under test here, not the candidate list: two candidates, few folds keep it fast
    monkeypatch.setattr(cms, "select_camera_model", functools.partial(
        cms.select_camera_model, candidates=("frames", "dh"), prior_scales=(1.0,), k=2, blocked_joints=(1,)))
    assert main(["solve", str(camera_dataset), "--model", "auto", "--out", str(tmp_path / "res"), "-q",
                 "--no-estimate-noise"]) in (0, 2)
    cal = yaml.safe_load((tmp_path / "res" / "calibration.yaml").read_text())
    assert cal["metrics"]["model_selection"]["unit"] == "px"
    assert cal["metrics"]["model_selection"]["chosen_model"] == cal["metrics"]["model"]["model"]
    assert main(["compare", str(camera_dataset), "--model", "auto", "--no-learning-curve", "--no-estimate-noise",
                 "--out", str(tmp_path / "rep"), "-q"]) in (0, 2)
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "## Kinematic error model" in md and "Model selection by cross-validation (joint graph)" in md
    assert "axis_a1" in md and "held-out reprojection RMS [px]" in md
    with pytest.raises(InputError, match="graph method only"):
        fgcal.solve(fgcal.load_dataset(camera_dataset), "staged", model="auto")


def _tracker_dataset(folder: Path, payload: str | None) -> Path:
    robot = load_robot(UR10)
    rng = np.random.default_rng(2)
    truth = compliant_robot(robot, rng)
    Q = rng.uniform([-3, -2.6, -2.5, -3, -3, -3], [3, -0.4, 2.5, 3, 3, 3], size=(40, 6))
    M = exp_se3(np.array([0.1, -0.2, 1.5, 2.0, -3.0, 0.2])) @ truth.fk(Q)
    folder.mkdir()
    text = f"format: fgcal-dataset/1\nname: t\nrobot: {UR10}\nmeasurement: {{type: pose}}\n"
    (folder / "dataset.yaml").write_text(text + (f"payload: {payload}\n" if payload else ""))
    rows = ["pose_id,q1,q2,q3,q4,q5,q6,meas_x,meas_y,meas_z,meas_qw,meas_qx,meas_qy,meas_qz"]
    rows += [f"{i}," + ",".join(f"{v:.12g}" for v in [*q, *T[:3, 3], *quat_wxyz_from_matrix(T[:3, :3])])
             for i, (q, T) in enumerate(zip(Q, M, strict=True))]
    (folder / "samples.csv").write_text("\n".join(rows) + "\n")
    return folder


def test_dataset_payload_reaches_the_solvers(tmp_path):
    ds = fgcal.load_dataset(_tracker_dataset(tmp_path / "a", "{mass_kg: 2.5, com_m: [0, 0, 0.1]}"))
    mm = ds.robot.mass_model
    assert mm.payload_mass_kg == 2.5 and np.allclose(mm.payload_com_tool_m, [0, 0, 0.1])
    plain = load_robot(UR10)
    m = ErrorModel.from_name("dh+compliance", plain)
    d = np.r_[np.zeros(24), 12e-6, 15e-6]
    q = np.array([[0.3, -1.0, 1.2, 0.0, 1.0, 0.0]])
    assert np.abs(m.effective_joints(ds.robot, d, q) - m.effective_joints(plain, d, q)).max() > 1e-6
    res = fgcal.solve(ds, "graph", model="dh+compliance", compute_covariance=False)
    assert res.robot.mass_model.payload_mass_kg == 2.5           # the calibrated robot carries it


@pytest.mark.parametrize(("payload", "match"), [
    ("{mass_kg: -1.0}", r"payload\.mass_kg: expected a mass >= 0 kg"),
    ("{mass_kg: .nan}", r"payload\.mass_kg"),
    ("{mass_kg: 1.0, com_m: [0, 0]}", r"payload\.com_m"),
    ("{mass_kg: 1.0, com_m: [0, .nan, 0]}", r"payload\.com_m"),
    ("{mass: 1.0}", r"payload.*mass"),
    ("[1.0]", r"payload: expected a mapping"),
])
def test_bad_dataset_payload(tmp_path, payload, match):
    with pytest.raises(DatasetError, match=match):
        fgcal.load_dataset(_tracker_dataset(tmp_path / "b", payload))


def test_payload_needs_a_mass_model(tmp_path):
    folder = _tracker_dataset(tmp_path / "c", "{mass_kg: 1.0}")
    robot = yaml.safe_load(UR10.read_text())
    robot.pop("mass_model")
    robot.pop("compliance", None)
    (folder / "robot.yaml").write_text(yaml.safe_dump(robot))
    text = (folder / "dataset.yaml").read_text().replace(str(UR10), "robot.yaml")
    (folder / "dataset.yaml").write_text(text)
    with pytest.raises(DatasetError, match=r"payload: a payload needs the robot's mass model"):
        fgcal.load_dataset(folder)
    shutil.rmtree(folder)


def test_gravity_direction_is_recovered_through_the_compliance():
    """A tilted base (50 mrad) seen only through the compliance deflection: the +gravity term recovers it."""
    robot = load_robot(UR10)
    rng = np.random.default_rng(5)
    m = ErrorModel.from_name("dh+compliance+gravity", robot)
    tilt = np.array([0.05, -0.025])
    truth = m.apply(robot, np.r_[rng.normal(0, 1e-3, 24), 12e-6, 15e-6, tilt])
    assert np.allclose(np.linalg.norm(truth.mass_model.gravity_base), 9.80665)
    Q = rng.uniform([-3, -2.6, -2.5, -3, -3, -3], [3, -0.4, 2.5, 3, 3, 3], size=(150, 6))
    Xt = exp_se3(np.array([0.01, 0.02, -1.57, 0.0, 0.001, 0.093]))
    noise = np.concatenate([rng.normal(0, 1e-5, (150, 3)), rng.normal(0, 2e-5, (150, 3))], axis=1)
    M = exp_se3(np.array([0.1, -0.2, 1.5, 2.0, -3.0, 0.2])) @ truth.fk(Q) @ Xt @ exp_se3(noise)
    fit = fit_tracker(m, robot, Q, M, POSE, 1e-5, 2e-5, 1.0, "none", T_tool_probe0=Xt, max_iterations=60)
    got = fit.delta[-2:]
    assert fit.converged and np.abs(got - tilt).max() < 0.15 * np.abs(tilt).max(), got
    assert abs(m.values(robot, fit.delta)["gravity_tilt_mrad"] - 1e3 * np.linalg.norm(tilt)) < 8
    with pytest.raises(InputError, match=r"\+gravity needs \+compliance"):
        ErrorModel.from_name("dh+gravity", robot)


def test_planning_poe_jacobian_follows_the_compliance():
    """plan.information's poe model linearises at the effective joints of a compliant robot."""
    from fgcal.plan import cell_from_scene
    from fgcal.plan.information import parameter_model
    from tests.scenes import Q_CENTER, small_scene

    scene, _ = small_scene(np.random.default_rng(0), n=1)
    cell = cell_from_scene(scene)
    robot = replace(cell.robot, compliance=np.array([0, 2e-4, 3e-4, 0, 0, 0]))   # exaggerated: visible
    cell = replace(cell, robot=robot)
    Q = Q_CENTER[None] + np.array([[0.1, 0.2, -0.1, 0.0, 0.1, 0.0]])
    J = parameter_model(cell, "poe").jacobian(Q)[0]
    T0 = robot.fk(Q)[0]
    num = numerical_jacobian(lambda d: log_se3(robot.with_twists(robot.twists + d.reshape(6, 6)).fk(Q)[0]
                                               @ inv_se3(T0)), np.zeros(36))
    assert_jacobian_close(J, num, atol=1e-7, rtol=1e-5, what="poe planning Jacobian with compliance")
