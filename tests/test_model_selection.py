"""Model selection: folds never split a configuration, blocked splits, the choice on simulated truth, CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fgcal.cli.main import main
from fgcal.errors import InputError
from fgcal.io.robot_file import load_robot
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.lie import exp_se3, quat_wxyz_from_matrix
from fgcal.kinematics.setup import MeasurementType
from fgcal.solvers.core.model_selection import blocked_splits, fit_tracker, grouped_kfold, select_model
from fgcal.solvers.tracker.tracker import TrackerOptions, evaluate, solve_tracker

POSE = MeasurementType.POSE


UR10 = Path(__file__).resolve().parents[1] / "configs" / "robots" / "ur10.yaml"


@pytest.fixture(scope="module")
def scene():
    """UR10 truth with unit gains, zero pitch and gravity compliance; 70 configurations, some repeated."""
    robot = load_robot(UR10)
    rng = np.random.default_rng(5)
    model = ErrorModel.from_name("dh+compliance", robot)
    truth = model.apply(robot, np.concatenate([rng.normal(0, 1e-3, 24), [12e-6, 15e-6]]))
    Q = rng.uniform([-3, -2.6, -2.5, -3, -3, -3], [3, -0.4, 2.5, 3, 3, 3], size=(70, 6))
    pose_id = np.arange(70)
    Q, pose_id = np.concatenate([Q, Q[:10]]), np.concatenate([pose_id, pose_id[:10]])   # repeats
    Xb = exp_se3(np.array([0.1, -0.2, 1.5, 2.0, -3.0, 0.2]))
    Xt = exp_se3(np.array([0.01, 0.02, -1.57, 0.0, 0.001, 0.093]))
    noise = np.concatenate([rng.normal(0, 2e-5, (len(Q), 3)), rng.normal(0, 1e-5, (len(Q), 3))], axis=1)
    M = Xb @ truth.fk(Q) @ Xt @ exp_se3(noise)
    return robot, Q, M, pose_id, Xt


def test_grouped_kfold_never_splits_a_configuration(scene):
    _, _, _, pose_id, _ = scene
    folds = grouped_kfold(pose_id, 4, seed=1)
    seen = np.zeros(len(pose_id), int)
    for f in folds:
        assert not set(pose_id[f.calibration]) & set(pose_id[f.validation])
        seen += f.validation
    assert np.all(seen == 1)                                    # every row validated exactly once
    with pytest.raises(InputError, match="k-fold"):
        grouped_kfold(pose_id, 1)


def test_blocked_splits_hold_out_the_joint_extremes(scene):
    robot, Q, _, pose_id, _ = scene
    splits = blocked_splits(Q, pose_id, (1, 2), 0.2, robot.joint_names)
    assert [s.name for s in splits] == ["shoulder_lift low 20 %", "shoulder_lift high 20 %", "elbow low 20 %",
                                        "elbow high 20 %"]
    for s, (j, side) in zip(splits, [(1, "low"), (1, "high"), (2, "low"), (2, "high")], strict=True):
        assert not set(pose_id[s.calibration]) & set(pose_id[s.validation])
        qv, qc = Q[s.validation, j], Q[s.calibration, j]
        assert (qv.max() < qc.min()) if side == "low" else (qv.min() > qc.max())
        assert 0.15 < len(np.unique(pose_id[s.validation])) / 70 < 0.3
    with pytest.raises(InputError, match="share"):
        blocked_splits(Q, pose_id, (1,), 0.6)
    with pytest.raises(InputError, match="joint indices"):
        blocked_splits(Q, pose_id, (-1,), 0.2)


def test_blocked_splits_skip_joints_a_small_robot_does_not_have(scene):
    """The default joints q1..q3 on a 2-axis positioner (it crashed with an IndexError)."""
    _, Q, _, pose_id, _ = scene
    two = blocked_splits(Q[:, :2], pose_id, (0, 1, 2), 0.2)
    assert [s.name for s in two] == ["q1 low 20 %", "q1 high 20 %", "q2 low 20 %", "q2 high 20 %"]


def test_dense_fit_reaches_the_graph_minimum(scene):
    robot, Q, M, _, Xt = scene
    model = ErrorModel.from_name("dh+compliance", robot)
    fit = fit_tracker(model, robot, Q, M, POSE, 1e-5, 2e-5, 1.0, "none", T_tool_probe0=Xt)
    opts = TrackerOptions(model="dh+compliance", loss="none", compute_covariance=False)
    res = solve_tracker(robot, Q, M, POSE, 1e-5, 2e-5, opts, init={"T_tool_probe": Xt})
    assert fit.converged and res.converged
    a = evaluate(fit.robot, fit.T_tracker_base, fit.T_tool_probe, Q, M)["position_errors_mm"]
    Xb, Xt = res.transforms["T_tracker_base"], res.transforms["T_tool_probe"]
    b = evaluate(res.robot, Xb, Xt, Q, M)["position_errors_mm"]
    np.testing.assert_allclose(a, b, atol=1e-4)                # same cost: same predictions to 0.1 µm


def test_selection_picks_compliance_on_compliant_truth(scene):
    robot, Q, M, pose_id, Xt = scene
    sel = select_model(robot, Q, M, pose_id, POSE, 1e-5, 2e-5, ("dh", "dh+compliance", "poe"), (None,), k=3,
                       blocked_joints=(1,), loss="none", T_tool_probe0=Xt)
    assert sel.chosen_model == "dh+compliance[2,3]", sel.markdown()
    row = {(r.model, r.prior_scale): r for r in sel.rows}
    assert row[("dh+compliance[2,3]", 1.0)].blocked.mean < 0.5 * row[("poe", 1.0)].blocked.mean
    assert row[("dh", 1.0)].free_parameters == 30 and row[("poe", 1.0)].free_parameters == 42
    assert "within one paired standard error" in sel.reason and "| dh+compliance[2,3] |" in sel.markdown()
    assert len(sel.rows) == 4 and sel.chosen_prior_scale in (None, 1.0)


def _write_dataset(folder: Path, Q, M, pose_id) -> Path:
    folder.mkdir()
    (folder / "dataset.yaml").write_text(
        f"format: fgcal-dataset/1\nname: sim-tracker\nrobot: {UR10}\n"
        "measurement: {type: pose, frame: tracker, sigma_xyz: 1.0e-5, sigma_rot: 2.0e-5}\n")
    rows = ["pose_id,q1,q2,q3,q4,q5,q6,meas_x,meas_y,meas_z,meas_qw,meas_qx,meas_qy,meas_qz"]
    for pid, q, T in zip(pose_id, Q, M, strict=True):
        vals = [*q, *T[:3, 3], *quat_wxyz_from_matrix(T[:3, :3])]
        rows.append(f"{pid}," + ",".join(f"{v:.12g}" for v in vals))
    (folder / "samples.csv").write_text("\n".join(rows) + "\n")
    return folder


def test_cli_select_model(scene, tmp_path, capsys):
    robot, Q, M, pose_id, _ = scene
    ds = _write_dataset(tmp_path / "ds", Q[:50], M[:50], pose_id[:50])
    out = tmp_path / "cv.md"
    rc = main(["select-model", str(ds), "--models", "dh,dh+compliance", "--prior-scales", "none", "--folds", "3",
               "--blocked-joints", "2", "--out", str(out), "-q"])
    assert rc == 0
    assert "chosen: dh+compliance[2,3]" in out.read_text()
    assert main(["select-model", str(ds), "--prior-scales", "x"]) == 1
    assert "--prior-scales: expected numbers" in capsys.readouterr().err


def test_cli_solve_with_model_auto(scene, tmp_path, monkeypatch):
    import functools

    import yaml

    import fgcal.solvers.core.model_selection as ms

    # the wiring is under test here, not the candidate list: two candidates keep it fast
    monkeypatch.setattr(ms, "select_model", functools.partial(ms.select_model, candidates=("dh", "dh+compliance"),
                                                              prior_scales=(None,)))
    robot, Q, M, pose_id, _ = scene
    ds = _write_dataset(tmp_path / "ds", Q[:36], M[:36], pose_id[:36])
    assert main(["solve", str(ds), "--model", "auto", "--out", str(tmp_path / "res"), "-q"]) in (0, 2)
    cal = yaml.safe_load((tmp_path / "res" / "calibration.yaml").read_text())
    assert cal["metrics"]["model_selection"]["chosen_model"] == cal["metrics"]["model"]["model"]
    assert main(["solve", str(ds), "--model", "dh+gains", "--out", str(tmp_path / "r2"), "-q"]) in (0, 2)
    assert main(["solve", str(ds), "--model", "dhx", "--out", str(tmp_path / "r3"), "-q"]) == 1


def test_fold_fit_from_the_full_fits_linearisation_equals_linearising_the_fold(scene):
    """select_model's folds start from the full fit's linearisation restricted to the fold's rows (no linearisation
    of their own there) and stop at the warm-start tolerance: the same fit as linearising the fold at the start,
    and held-out errors within 1e-3 mm of the 1e-8 rule (docs/speed.md "select-model (2026-12-25)")."""
    from fgcal.solvers.core import model_selection as ms

    robot, Q, M, pose_id, Xt = scene
    Q, M = Q[:60], M[:60]          # a cheap fit: 60 rows (robust loss on, as select_model)
    model = ErrorModel.from_name("dh", robot)
    full = fit_tracker(model, robot, Q, M, POSE, 1e-5, 2e-5, 1.0, "huber", T_tool_probe0=Xt)
    if full.linearisation is None:
        full.linearisation = ms.linearise(model, robot, full.delta, full.T_tracker_base, full.T_tool_probe, Q, M,
                                          POSE, ms.whitening(POSE, 1e-5, 2e-5), "huber", 3.0)
    rows = np.arange(60) % 4 != 0
    args = (model, robot, Q, M, POSE, (1e-5, 2e-5), 1.0, "huber", 3.0, full, rows)
    calls = []
    real = ms.linearise

    def counting(*a, **k):  # noqa: ANN002, ANN003, ANN202
        calls.append(1)
        return real(*a, **k)

    from fgcal.solvers.tracker import tracker_dense as td  # the LM core (fit_tracker's) linearises there

    ms.linearise = td.linearise = counting
    try:
        reused = ms.fold_fit(*args, rule=ms.FoldFit(1e-8, reuse_start=True))
        n_reused = len(calls)
        own = ms.fold_fit(*args, rule=ms.FoldFit(1e-8, reuse_start=False))
    finally:
        ms.linearise = td.linearise = real
    assert n_reused < len(calls) - n_reused              # the start's linearisation saved
    np.testing.assert_allclose(reused.delta, own.delta, rtol=1e-7, atol=1e-10)
    default = ms.fold_fit(*args)
    assert ms.FOLD_FIT.relative_tolerance == 1e-6 and default.iterations <= own.iterations
    val = ~rows

    def held_out(f):  # noqa: ANN001, ANN202
        return evaluate(f.robot, f.T_tracker_base, f.T_tool_probe, Q[val], M[val])["position_errors_mm"]

    np.testing.assert_allclose(held_out(default), held_out(own), atol=1e-3)
