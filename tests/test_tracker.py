"""Laser-tracker calibration: IPA importer, tracker factors (Jacobians), graph / staged solves, bad input."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import gtsam
import numpy as np
import pytest

from fgcal.errors import DatasetError, InputError, SolveError
from fgcal.factors import keys as K
from fgcal.factors.gauge import tracker_gauge_directions
from fgcal.factors.tracker import (
    TrackerKeys,
    frame_residual,
    model_tracker_factor,
    model_tracker_residual,
    predict,
    tracker_factor,
    tracker_residual,
    whitening,
)
from fgcal.io.dataset import Kind, load_dataset
from fgcal.io.importers.ipa_ur10 import euler_xyz_intrinsic, import_ipa_series, load_ipa_series
from fgcal.io.robot_file import load_robot
from fgcal.kinematics.chain import prefix_products
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.lie import adjoint, exp_se3, inv_se3
from fgcal.kinematics.setup import MEASUREMENT_TYPES, MeasurementType, get_measurement_type
from fgcal.sim.robots import perturb_robot, random_configurations
from fgcal.solvers.tracker.tracker import (
    TrackerOptions,
    evaluate,
    fit_frames,
    model_gauge_factor,
    solve_staged_tracker,
    solve_tracker,
)
from fgcal.testing import assert_jacobian_close, numerical_jacobian

POINT, POSE = MeasurementType.POINT, MeasurementType.POSE
ROOT = Path(__file__).resolve().parents[1]
UR10 = ROOT / "configs" / "robots" / "ur10.yaml"
DATA = ROOT.parent / "shared" / "datasets" / "ipa-ur10-lasertracker"


@pytest.fixture(scope="module")
def robot():
    return load_robot(UR10)


def _scene(robot, m=6, seed=1, noise=2e-2):
    rng = np.random.default_rng(seed)
    tw = robot.twists + rng.normal(0, 1e-2, robot.twists.shape)
    Q = rng.uniform(-3, 3, (m, robot.n_joints))
    Xb, Xt = exp_se3(rng.normal(0, 1, 6)), exp_se3(rng.normal(0, 0.3, 6))
    T = predict(tw, robot.T_home, Q, Xb, Xt) @ exp_se3(rng.normal(0, noise, (m, 6)))
    return tw, Q, Xb, Xt, T


# ---------------------------------------------------------------------------------------------------------
# factor Jacobians

@pytest.mark.parametrize("kind", [POSE, POINT])
def test_residual_jacobians_match_central_differences(robot, kind):
    tw, Q, Xb, Xt, T = _scene(robot)
    M = T if kind is POSE else T[:, :3, 3]
    w = whitening(kind, 1e-3, 1e-2)
    Th = robot.T_home
    _, J = tracker_residual(tw, Th, Q, Xb, Xt, M, kind, w, jacobians=True)
    tol = {"atol": 1e-5, "rtol": 1e-5}
    assert_jacobian_close(J["twists"], numerical_jacobian(
        lambda x: tracker_residual(x.reshape(tw.shape), Th, Q, Xb, Xt, M, kind, w)[0], tw.ravel()), **tol,
        what="twists")
    assert_jacobian_close(J["base"], numerical_jacobian(
        lambda x: tracker_residual(tw, Th, Q, Xb @ exp_se3(x), Xt, M, kind, w)[0], np.zeros(6)), **tol, what="base")
    assert_jacobian_close(J["probe"], numerical_jacobian(
        lambda x: tracker_residual(tw, Th, Q, Xb, Xt @ exp_se3(x), M, kind, w)[0], np.zeros(6)), **tol, what="probe")
    d = len(w)
    for b in range(len(Q)):
        def f(x, b=b):
            Q2 = Q.copy()
            Q2[b] = x
            return tracker_residual(tw, Th, Q2, Xb, Xt, M, kind, w)[0]
        Jn = numerical_jacobian(f, Q[b]).reshape(len(Q), d, -1)
        assert_jacobian_close(J["q"][b], Jn[b], **tol, what=f"q[{b}]")
        assert np.abs(np.delete(Jn, b, axis=0)).max() < 1e-9   # a measurement depends only on its own joints


@pytest.mark.parametrize("kind", [POSE, POINT])
def test_frame_residual_is_the_tracker_residual_with_the_kinematics_held(robot, kind):
    """fit_frames' residual from T_base_tool computed once: tracker_residual's residuals and base / probe Jacobians
    (with a robust loss too), and without a loss those Jacobians match central differences."""
    tw, Q, Xb, Xt, T = _scene(robot, noise=0.2)
    M = T if kind is POSE else T[:, :3, 3]
    w = whitening(kind, 1e-3, 1e-2)
    F = prefix_products(tw, Q)[:, -1] @ robot.T_home
    e0, J0 = tracker_residual(tw, robot.T_home, Q, Xb, Xt, M, kind, w, "huber", 3.0, jacobians=True)
    e1, J1 = frame_residual(F, Xb, Xt, M, kind, w, "huber", 3.0, jacobians=True)
    assert set(J1) == {"base", "probe"}
    assert np.allclose(e1, e0, rtol=1e-12, atol=1e-12)
    for b in ("base", "probe"):
        assert np.allclose(J1[b], J0[b], rtol=1e-12, atol=1e-12), b
    _, J = frame_residual(F, Xb, Xt, M, kind, w, jacobians=True)     # no loss: the Jacobian of e itself
    tol = {"atol": 1e-5, "rtol": 1e-5}
    assert_jacobian_close(J["base"], numerical_jacobian(
        lambda x: frame_residual(F, Xb @ exp_se3(x), Xt, M, kind, w)[0], np.zeros(6)), **tol, what="base")
    assert_jacobian_close(J["probe"], numerical_jacobian(
        lambda x: frame_residual(F, Xb, Xt @ exp_se3(x), M, kind, w)[0], np.zeros(6)), **tol, what="probe")


def test_huber_is_applied_per_measurement(robot):
    tw, Q, Xb, Xt, T = _scene(robot)
    w = whitening(POSE, 1e-3, 1e-2)
    e0, J0 = tracker_residual(tw, robot.T_home, Q, Xb, Xt, T, POSE, w, jacobians=True)
    e1, J1 = tracker_residual(tw, robot.T_home, Q, Xb, Xt, T, POSE, w, "huber", 3.0, jacobians=True)
    a = np.linalg.norm(e0.reshape(-1, 6), axis=1)
    rho = np.where(a > 3, 3 * a - 4.5, 0.5 * a * a)
    assert np.allclose(0.5 * np.sum(e1.reshape(-1, 6) ** 2, axis=1), rho)     # exact robust cost
    assert np.any(a > 3)
    # the gradient of the robust cost is the exact one: J1ᵀ e1 = Σ (ρ'(a)/a) J0ᵀ e0 (not the old s² J0ᵀ e0)
    wgt = np.where(a > 3, 3 / a, 1.0).repeat(6)
    np.testing.assert_allclose(J1["twists"].T @ e1, J0["twists"].T @ (wgt * e0), rtol=1e-9,
                               atol=1e-9 * np.abs(J0["twists"].T @ e0).max())


def _central_check(factor: gtsam.NonlinearFactor, values: gtsam.Values, eps: float = 1e-6) -> None:
    """The factor's linearisation equals central differences of its whitened error through values.retract."""
    A, b = factor.linearize(values).jacobian()
    keys = list(factor.keys())
    dims = [6 if gtsam.Symbol(k).chr() in (ord("r"), ord("p")) else len(values.atVector(k)) for k in keys]
    col = 0
    for key, dim in zip(keys, dims, strict=True):
        for k in range(dim):
            plus, minus = gtsam.VectorValues(), gtsam.VectorValues()
            for other, odim in zip(keys, dims, strict=True):
                z = np.zeros(odim)
                if other == key:
                    z[k] = eps
                plus.insert(other, z)
                minus.insert(other, -z)
            num = (factor.whitenedError(values.retract(plus)) - factor.whitenedError(values.retract(minus))) / (2 * eps)
            assert_jacobian_close(A[:, col], num, atol=1e-5, rtol=1e-5,
                                  what=f"key {gtsam.DefaultKeyFormatter(key)} column {k}")
            col += 1
    assert col == A.shape[1]
    assert np.allclose(-b, factor.whitenedError(values))


@pytest.mark.parametrize("kind", [POSE, POINT])
def test_custom_factor_linearisation(robot, kind):
    tw, Q, Xb, Xt, T = _scene(robot, m=4)
    M = T if kind is POSE else T[:, :3, 3]
    tk = TrackerKeys([K.twist(i) for i in range(6)], K.T_TRACKER_BASE, K.T_TOOL_PROBE)
    jkeys = [K.joints(0), K.joints(1), K.joints(0), K.joints(2)]         # a repeated configuration
    Q[2] = Q[0]
    values = gtsam.Values()
    for i, k in enumerate(tk.twists):
        values.insert(k, tw[i])
    values.insert(K.T_TRACKER_BASE, gtsam.Pose3(Xb))
    values.insert(K.T_TOOL_PROBE, gtsam.Pose3(Xt))
    for j, k in enumerate([K.joints(0), K.joints(1), K.joints(2)]):
        values.insert(k, Q[[0, 1, 3][j]])
    _central_check(tracker_factor(tk, robot.T_home, Q, M, kind, 1e-3, 1e-2, "none", joint_keys=jkeys), values)
    _central_check(tracker_factor(tk, robot.T_home, Q, M, kind, 1e-3, 1e-2, "none"), values)


def test_gauge_directions_leave_predictions_unchanged(robot):
    tw, Q, Xb, Xt, T = _scene(robot)
    w = whitening(POSE, 1e-3, 1e-2)
    _, J = tracker_residual(tw, robot.T_home, Q, Xb, Xt, T, POSE, w, jacobians=True)
    N = tracker_gauge_directions(tw, robot.T_home, Xt)
    A = np.concatenate([J["twists"], J["base"], J["probe"]], axis=1)
    assert np.abs(A @ N).max() < 1e-6 * np.abs(A).max()


@pytest.mark.parametrize(("name", "kind"), [("dh+compliance", POSE), ("offsets+compliance+gains", POINT),
                                          ("poe", POSE)])
def test_model_factor_linearisation(robot, name, kind):
    tw, Q, Xb, Xt, T = _scene(robot, m=4)
    M = T if kind is POSE else T[:, :3, 3]
    model = ErrorModel.from_name(name, robot)
    Q[2] = Q[0]
    jkeys = [K.joints(0), K.joints(1), K.joints(0), K.joints(2)]
    values = gtsam.Values()
    values.insert(K.MODEL_PARAMS, 1e-3 * np.random.default_rng(2).standard_normal(model.n_params) + 2e-5)
    values.insert(K.T_TRACKER_BASE, gtsam.Pose3(Xb))
    values.insert(K.T_TOOL_PROBE, gtsam.Pose3(Xt))
    for j, k in enumerate([K.joints(0), K.joints(1), K.joints(2)]):
        values.insert(k, Q[[0, 1, 3][j]])
    args = (model, robot, K.MODEL_PARAMS, K.T_TRACKER_BASE, K.T_TOOL_PROBE, Q, M, kind, 1e-3, 1e-2, "none")
    _central_check(model_tracker_factor(*args, joint_keys=jkeys), values)
    _central_check(model_tracker_factor(*args), values)


@pytest.mark.parametrize("name", ["dh", "poe", "offsets+compliance", "dh+compliance[1,2,3]"])
def test_model_gauge_is_annihilated_by_the_measurement_jacobian(robot, name):
    tw, Q, Xb, Xt, T = _scene(robot, m=10)
    model = ErrorModel.from_name(name, robot)
    delta = 1e-3 * np.random.default_rng(3).standard_normal(model.n_params)
    _, J = model_tracker_residual(model, robot, delta, Q, Xb, Xt, T, POSE, whitening(POSE, 1e-3, 1e-2),
                                  jacobians=True)
    g = model.gauge(robot, delta)
    N = np.concatenate([g.delta, -g.base, -adjoint(inv_se3(Xt)) @ g.tool])
    assert g.count >= 2
    A = np.concatenate([J["delta"], J["base"], J["probe"]], axis=1)
    assert np.abs(A @ N).max() < 1e-6 * np.abs(A).max()
    values = gtsam.Values()
    values.insert(K.MODEL_PARAMS, delta)
    values.insert(K.T_TRACKER_BASE, gtsam.Pose3(Xb))
    values.insert(K.T_TOOL_PROBE, gtsam.Pose3(Xt))
    _central_check(model_gauge_factor(model, robot, values, 1.0), values)


def test_dh_compliance_recovers_compliance_and_extrapolates(robot):
    """Truth: unit gains, zero pitch, gravity compliance. dh+compliance recovers c within 10 % and beats poe on
    configurations outside the calibration joint ranges (the other shoulder branch)."""
    rng = np.random.default_rng(11)
    truth_model = ErrorModel.from_name("dh+compliance", robot)
    d = np.concatenate([rng.normal(0, 1e-3, 24), [12e-6, 15e-6]])
    truth = truth_model.apply(robot, d)
    lim_cal = np.array([[-3, 3], [-2.6, -0.6], [-2.5, 2.5], [-3, 3], [-3, 3], [-3, 3]])
    Q = rng.uniform(lim_cal[:, 0], lim_cal[:, 1], size=(150, 6))
    Qv = rng.uniform(lim_cal[:, 0], lim_cal[:, 1], size=(60, 6))
    Qv[:, 1] = rng.uniform(-0.5, 0.4, 60)       # shoulder outside the calibrated range
    Xb = exp_se3(np.array([0.1, -0.2, 1.5, 2.0, -3.0, 0.2]))
    Xt = exp_se3(np.array([0.01, 0.02, -1.57, 0.0, 0.001, 0.093]))
    noise = np.concatenate([rng.normal(0, 2e-5, (len(Q), 3)), rng.normal(0, 1e-5, (len(Q), 3))], axis=1)
    M = Xb @ truth.fk(Q) @ Xt @ exp_se3(noise)
    Mv = Xb @ truth.fk(Qv) @ Xt
    out = {}
    for name in ("dh+compliance", "poe"):
        res = solve_tracker(robot, Q, M, POSE, 1e-5, 2e-5, TrackerOptions(model=name, loss="none"))
        assert res.converged, res.message
        ff = fit_frames(res.robot, Qv, Mv, POSE, 1e-5, 2e-5, None, res.transforms["T_tool_probe"],
                        estimate_probe=False)
        out[name] = evaluate(res.robot, ff.T_tracker_base, ff.T_tool_probe, Qv, Mv)["position_mean_mm"]
        if name == "dh+compliance":
            c = res.metrics["model"]["compliance_urad_per_nm"]
            assert c["shoulder_lift"] == pytest.approx(12.0, rel=0.1) and c["elbow"] == pytest.approx(15.0, rel=0.1)
            assert 0 < res.metrics["model"]["compliance_sigma_urad_per_nm"]["elbow"] < 1.5
            np.testing.assert_allclose(res.robot.fk(Qv[:3]), truth_model.apply(robot, res.parameter_values[:26]).fk(
                Qv[:3]))
    assert out["dh+compliance"] < 0.5 * out["poe"], out


# ---------------------------------------------------------------------------------------------------------
# synthetic recovery

def _synthetic(robot, m, seed, sx=0.0, sr=0.0, kind=POSE):
    rng = np.random.default_rng(seed)
    actual = perturb_robot(robot, rng, sigma_omega=2e-3, sigma_v_m=1e-3)
    Q = random_configurations(robot, m, rng, limits=np.tile([-3.0, 3.0], (6, 1)))
    Xb = exp_se3(np.array([0.1, -0.2, 1.5, 2.0, -3.0, 0.2]))
    Xt = exp_se3(np.array([0.01, 0.02, -1.57, 0.0, 0.001, 0.093]))
    T = predict(actual.twists, actual.T_home, Q, Xb, Xt)
    T = T @ exp_se3(np.concatenate([rng.normal(0, sr, (m, 3)), rng.normal(0, sx, (m, 3))], axis=1))
    return actual, Q, (T if kind is POSE else T[:, :3, 3]), Xb, Xt


@pytest.mark.parametrize("kind", [POSE, POINT])
def test_graph_recovers_perturbed_ur10_noise_free(robot, kind):
    actual, Q, M, Xb, Xt = _synthetic(robot, 60, 3, kind=kind)
    Xt0 = Xt @ exp_se3(np.array([0.0, 0.0, 0.02, 0.002, -0.003, -0.015]))     # file-like initial probe
    res = solve_tracker(robot, Q, M, kind, 1e-5, 5e-5, TrackerOptions(model="poe", loss="none",
                                                                      relative_tolerance=1e-14, prior_scale=None),
                        init={"T_tool_probe": Xt0})
    assert res.converged, res.message
    Qv = random_configurations(robot, 40, np.random.default_rng(9), limits=np.tile([-3.0, 3.0], (6, 1)))
    Tv = predict(actual.twists, actual.T_home, Qv, Xb, Xt)
    ev = evaluate(res.robot, res.transforms["T_tracker_base"], res.transforms["T_tool_probe"], Qv,
                  Tv if kind is POSE else Tv[:, :3, 3], kind)
    assert ev["position_max_mm"] < 1e-3                       # ~1e-6 m
    assert res.identifiability is not None and res.residuals is not None
    assert np.all(np.isfinite(res.parameter_sigmas))


def test_graph_and_staged_with_noise_reach_noise_level(robot, tmp_path):
    sx, sr = 1e-5, 5e-5
    actual, Q, M, Xb, Xt = _synthetic(robot, 120, 4, sx, sr)
    Qv = random_configurations(robot, 50, np.random.default_rng(8), limits=np.tile([-3.0, 3.0], (6, 1)))
    Tv = predict(actual.twists, actual.T_home, Qv, Xb, Xt)
    init = {"T_tool_probe": Xt @ exp_se3(np.array([0, 0, 0.01, 0, 0, -0.016]))}
    g = solve_tracker(robot, Q, M, POSE, sx, sr, TrackerOptions(model="poe"), init=init)
    s = solve_staged_tracker(robot, Q, M, sx, sr, init=init)
    for res in (g, s):
        assert res.converged, (res.method, res.message)
        ev = evaluate(res.robot, res.transforms["T_tracker_base"], res.transforms["T_tool_probe"], Qv, Tv)
        assert ev["position_mean_mm"] < 0.03, res.method          # noise 0.01 mm per axis
        assert ev["orientation_mean_deg"] < 0.005, res.method
    d = solve_tracker(robot, Q, M, POSE, sx, sr, init=init, options=TrackerOptions(compute_covariance=False))
    assert d.metrics["model"]["model"] == "dh+compliance[2,3]"     # the default with a mass model (UR10 file)
    nomass = solve_tracker(replace(robot, mass_model=None), Q, M, POSE, sx, sr, init=init,
                           options=TrackerOptions(compute_covariance=False))
    assert nomass.metrics["model"]["model"] == "dh"
    assert abs(np.linalg.norm(d.robot.twists[:, :3], axis=1) - 1).max() < 1e-12  # unit twists
    assert np.abs(np.einsum('ij,ij->i', d.robot.twists[:, :3], d.robot.twists[:, 3:])).max() < 1e-12  # zero pitch
    assert g.method == "graph" and g.setup is None and g.kind is Kind.TRACKER and s.method == "staged"
    g.save(tmp_path / "res")


def test_warm_start_at_the_minimum_is_confirmed_not_iterated(robot, monkeypatch):
    """A start with δ goes to the dense LM's minimum first; the graph there only confirms it (0 LM iterations) and its
    covariance / identifiability come from that one linearisation, equal to the ones of linearising again."""
    from fgcal.kinematics.error_model import ErrorModel
    from fgcal.solvers.core.model_selection import fit_tracker
    from fgcal.solvers.tracker import tracker as tr

    sx, sr = 1e-5, 5e-5
    _, Q, M, _, Xt = _synthetic(robot, 30, 5, sx, sr)
    f = fit_tracker(ErrorModel.from_name("dh", robot), robot, Q, M, POSE, sx, sr, 1.0, T_tool_probe0=Xt)
    near = {"delta": 0.9 * f.delta, "T_tracker_base": f.T_tracker_base, "T_tool_probe": f.T_tool_probe}
    opts = TrackerOptions(model="dh")
    warm = solve_tracker(robot, Q, M, POSE, sx, sr, opts, init=near)
    assert warm.converged and warm.metrics["iterations"] == 0 and "dense warm start" in warm.message
    at_f = evaluate(f.robot, f.T_tracker_base, f.T_tool_probe, Q, M)["position_errors_mm"]
    at_warm = evaluate(warm.robot, warm.transforms["T_tracker_base"], warm.transforms["T_tool_probe"], Q, M)
    np.testing.assert_allclose(at_warm["position_errors_mm"], at_f, atol=1e-4)     # the same minimum [mm]
    monkeypatch.setattr(tr, "_data_part", lambda *a: None)     # the covariance from linearising the graphs again
    again = solve_tracker(robot, Q, M, POSE, sx, sr, opts, init=near)
    np.testing.assert_allclose(warm.parameter_sigmas, again.parameter_sigmas, rtol=1e-9)
    np.testing.assert_allclose(warm.identifiability.singular_values, again.identifiability.singular_values, rtol=1e-9)
    assert warm.identifiability.rank == again.identifiability.rank


# ---------------------------------------------------------------------------------------------------------
# importer

def _write_series(folder: Path, rows: list[str], header: str | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    cols = ["Timestamp", "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
            "wrist_2_joint", "wrist_3_joint", "measurement_temperature", "measurement_x", "measurement_y",
            "measurement_z", "measurement_rx", "measurement_ry", "measurement_rz"]
    (folder / "measurements_test.csv").write_text("\n".join([header or ";".join(cols), *rows]) + "\n")
    (folder / "Trafo_TM_F_init.txt").write_text("1 0 0 0\n0 1 0 0\n0 0 1 -109\n0 0 0 1\n")
    return folder


GOOD_ROW = "2,02E+13;0,1;-1,5;0,3;-1,2;1,1;0;22,1;383,76;-3240,87;201,93;-90,18;-20,12;-90,17"


def test_importer_parses_units_and_euler(tmp_path):
    d = _write_series(tmp_path / "S", [GOOD_ROW, GOOD_ROW.replace("0,1;", "0,2;", 1)])
    s = load_ipa_series(d)
    assert s.Q.shape == (2, 6) and np.isclose(s.Q[0, 0], 0.1)
    assert np.allclose(s.T_tracker_probe[0, :3, 3], [0.38376, -3.24087, 0.20193])
    R = euler_xyz_intrinsic(np.radians([[-90.18, -20.12, -90.17]]))[0]
    assert np.allclose(s.T_tracker_probe[0, :3, :3], R)
    assert np.allclose(s.T_tool_probe_init[:3, 3], [0, 0, 0.109])   # the file's translation, inverted
    # intrinsic X-Y-Z: rotate about x, then about the new y
    a, b = 0.3, -0.4
    Ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    assert np.allclose(euler_xyz_intrinsic(np.array([[a, b, 0.0]]))[0], Rx @ Ry)
    assert list(s.pose_id) == [0, 1]


def test_importer_bad_input(tmp_path):
    bad = GOOD_ROW.replace("-1,2;", "abc;")
    with pytest.raises(DatasetError, match=r"line 3, column 'wrist_1_joint': expected a number"):
        load_ipa_series(_write_series(tmp_path / "a", [GOOD_ROW, bad]))
    with pytest.raises(DatasetError, match=r"line 2: expected 14 ';'-separated fields like the header, got 13"):
        load_ipa_series(_write_series(tmp_path / "b", [GOOD_ROW.rsplit(";", 1)[0]]))
    with pytest.raises(DatasetError, match=r"header lacks column\(s\) \['elbow_joint'\]"):
        load_ipa_series(_write_series(tmp_path / "c", [GOOD_ROW], header="Timestamp;shoulder_pan_joint;"
                                      "shoulder_lift_joint;x;wrist_1_joint;wrist_2_joint;wrist_3_joint;t;"
                                      "measurement_x;measurement_y;measurement_z;measurement_rx;measurement_ry;"
                                      "measurement_rz"))
    with pytest.raises(DatasetError, match="expected exactly one measurements"):
        load_ipa_series(tmp_path)
    d = _write_series(tmp_path / "ok", [GOOD_ROW] * 3)
    out = import_ipa_series(d, tmp_path / "ds")
    with pytest.raises(DatasetError, match="exists; pass --force"):
        import_ipa_series(d, out)
    import_ipa_series(d, out, force=True)


def test_solver_bad_input(robot):
    actual, Q, M, Xb, Xt = _synthetic(robot, 20, 5)
    with pytest.raises(InputError, match="sigma_xyz must be a finite number > 0"):
        solve_tracker(robot, Q, M, "pose", 0.0, 1e-4)
    with pytest.raises(InputError, match="sigma_rot must be a finite number > 0"):
        solve_staged_tracker(robot, Q, M, 1e-5, -1.0)
    with pytest.raises(SolveError, match="need at least"):
        solve_tracker(robot, Q[:4], M[:4], "pose", 1e-5, 1e-4)
    with pytest.raises(SolveError, match="too few"):
        solve_staged_tracker(robot, Q[:5], M[:5], 1e-5, 1e-4)
    with pytest.raises(InputError, match=r"pose measurements must have shape \(20, 4, 4\)"):
        solve_tracker(robot, Q, M[:, :3, 3], "pose", 1e-5, 1e-4)
    with pytest.raises(InputError, match="measurement type must be one of"):
        solve_tracker(robot, Q, M, "sphere", 1e-5, 1e-4)
    with pytest.raises(InputError, match=r"measurement type must be a MeasurementType \['pose', 'point'\], got 'pose'"):
        whitening("pose", 1e-5, 1e-4)     # below the public entries a spelling is not parsed again
    with pytest.raises(InputError, match="prior_scale must be > 0"):
        TrackerOptions(prior_scale=0.0)
    with pytest.raises(InputError, match="error model 'dx'"):
        TrackerOptions(model="dx")
    with pytest.raises(InputError, match="no mass model"):
        solve_tracker(replace(robot, mass_model=None), Q, M, POSE, 1e-5, 1e-4, TrackerOptions(model="dh+compliance"))


@pytest.mark.skipif(not (DATA / "Series_B").is_dir(), reason="shared IPA UR10 data not present")
def test_real_series_b(robot, tmp_path):
    s = load_ipa_series(DATA / "Series_B")
    assert len(s) == 1495 and len(np.unique(s.pose_id)) < len(s)       # repeats share a pose_id
    p = s.T_tracker_probe[:, :3, 3]
    assert 1.0 < np.linalg.norm(p, axis=1).mean() < 10.0                   # metres, not millimetres
    assert np.all(s.std_xyz_m < 1e-3)
    sub = s.select(np.arange(0, len(s), 5))
    ff = fit_frames(robot, sub.Q, sub.T_tracker_probe, POSE, 2.5e-4, 5e-4, None, sub.T_tool_probe_init)
    ev = evaluate(robot, ff.T_tracker_base, ff.T_tool_probe, sub.Q, sub.T_tracker_probe)
    assert ev["position_mean_mm"] < 2.0                                    # ~1.0 mm (PROVENANCE), << 90 mm
    assert 0.085 < np.linalg.norm(ff.T_tool_probe[:3, 3]) < 0.100          # probe ~93 mm from the flange
    dR = sub.T_tool_probe_init[:3, :3].T @ ff.T_tool_probe[:3, :3]        # the file's rotation is right
    assert np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 1.0
    # the wrong (extrinsic x-y-z) convention leaves tens of millimetres
    Rw = np.swapaxes(euler_xyz_intrinsic(-_angles(sub)), 1, 2)   # Rz(c) Ry(b) Rx(a)
    Mw = sub.T_tracker_probe.copy()
    Mw[:, :3, :3] = Rw
    fw = fit_frames(robot, sub.Q, Mw, POSE, 2.5e-4, 5e-4, None, sub.T_tool_probe_init)
    assert evaluate(robot, fw.T_tracker_base, fw.T_tool_probe, sub.Q, Mw)["position_mean_mm"] > 10.0
    ds = load_dataset(import_ipa_series(DATA / "Series_B", tmp_path / "b", max_rows=200))
    assert ds.measurement.type is POSE and ds.samples.measured.shape == (200, 4, 4)
    assert np.allclose(ds.initial["T_tool_probe"], s.T_tool_probe_init)


def _angles(s) -> np.ndarray:
    """Intrinsic X-Y-Z angles [rad] back from the parsed rotations (for the wrong-convention check)."""
    R = s.T_tracker_probe[:, :3, :3]
    b = np.arcsin(np.clip(R[:, 0, 2], -1, 1))
    a = np.arctan2(-R[:, 1, 2], R[:, 2, 2])
    c = np.arctan2(-R[:, 0, 1], R[:, 0, 0])
    return np.stack([a, b, c], axis=1)


def test_probe_transform_file_rigid_check(tmp_path):
    """read_trafo_mm: the one rigid check with the file's 8-digit tolerance; the rotation is re-orthonormalised."""
    from fgcal.io.importers.ipa_ur10 import read_trafo_mm

    R = exp_se3(np.array([0.3, -0.2, 0.1, 0, 0, 0]))[:3, :3]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.round(R, 8), [10.0, -20.0, 30.0]
    (tmp_path / "ok.txt").write_text("\n".join(" ".join(f"{v:.8f}" for v in row) for row in T))
    out = read_trafo_mm(tmp_path / "ok.txt")
    assert np.abs(out[:3, :3].T @ out[:3, :3] - np.eye(3)).max() < 1e-12
    assert np.allclose(out[:3, 3], [0.01, -0.02, 0.03])
    T[:3, :3] *= 1.001
    (tmp_path / "bad.txt").write_text("\n".join(" ".join(f"{v:.8f}" for v in row) for row in T))
    with pytest.raises(DatasetError, match=r"bad.txt: not a rigid transform"):
        read_trafo_mm(tmp_path / "bad.txt")


def test_measurement_type_parsed_once():
    assert get_measurement_type("point") is POINT and get_measurement_type(POSE) is POSE
    assert (POSE.residual_dim, POINT.residual_dim) == (6, 3)
    assert MEASUREMENT_TYPES == ("pose", "point")    # the spellings on disk
    with pytest.raises(DatasetError, match=r"here must be one of \['pose', 'point'\], got 'Pose'"):
        get_measurement_type("Pose", "here", DatasetError)
