"""Error models: Jacobians vs central differences, apply == fk, gauge directions, names and errors."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fgcal.errors import InputError
from fgcal.io.robot_file import load_robot
from fgcal.kinematics.error_model import ErrorModel, parse_model
from fgcal.kinematics.lie import adjoint, inv_se3, log_se3
from fgcal.testing import assert_jacobian_close, numerical_jacobian

REPO = Path(__file__).resolve().parents[1]
NAMES = ["frames", "offsets", "dh", "poe", "dh+compliance", "offsets+compliance+gains", "dh+gains",
         "poe+compliance[2,3,4]", "frames+gains", "dh+compliance+payload", "dh+compliance+gravity",
         "offsets+compliance+payload+gravity", "dh+periodic[1-6]x2", "offsets+periodic[2,3]x3", "poe+periodic x1"]


@pytest.fixture(scope="module")
def ur10():
    r = load_robot(REPO / "configs" / "robots" / "ur10.yaml")
    return replace(r, mass_model=r.mass_model.with_payload(1.0, [0, 0, 0.09]),
                   compliance=np.array([0, 5e-6, 0, 0, 0, 0]))


def _delta(model, rng):
    return 1e-3 * rng.standard_normal(model.n_params)


@pytest.mark.parametrize("name", NAMES + ["dh+home", "offsets+home", "dh+compliance+periodic[1-6]x2+home"])
def test_pose_jacobian_vs_central_differences(ur10, rng, name):
    model = ErrorModel.from_name(name.replace("+home", ""), ur10, estimate_home=name.endswith("+home"))
    Q = rng.uniform(-np.pi, np.pi, size=(3, 6))
    d0 = _delta(model, rng)
    T0 = model.fk(ur10, d0, Q)
    J = model.jacobian(ur10, d0, Q)
    num = numerical_jacobian(lambda d: log_se3(model.fk(ur10, d, Q) @ inv_se3(T0)), d0)
    assert_jacobian_close(J.reshape(len(Q) * 6, model.n_params), num, atol=1e-7, rtol=1e-5, what=name)
    assert_jacobian_close(model.twist_jacobian(ur10, d0),
                          numerical_jacobian(lambda d: model.twists(ur10, d), d0), atol=1e-8, what="dxi/ddelta")


@pytest.mark.parametrize("name", ["dh+compliance", "offsets+compliance[2,3,4,5]", "dh+compliance+payload",
                                  "dh+compliance+payload+gravity", "dh+compliance+periodic[1-6]x2",
                                  "dh+periodic[1,3]x3"])
def test_joint_jacobians_vs_central_differences(ur10, rng, name):
    model = ErrorModel.from_name(name, ur10)
    d0 = _delta(model, rng) * 1e-2
    q = rng.uniform(-np.pi, np.pi, 6)
    assert_jacobian_close(model.joint_jacobian(ur10, d0, q)[0],
                          numerical_jacobian(lambda x: model.effective_joints(ur10, d0, x)[0], q), atol=1e-9)
    assert_jacobian_close(model.joint_parameter_jacobian(ur10, d0, q)[0],
                          numerical_jacobian(lambda d: model.effective_joints(ur10, d, q)[0], d0), atol=1e-9)


@pytest.mark.parametrize("name", NAMES)
def test_apply_reproduces_the_model_fk(ur10, rng, name):
    model = ErrorModel.from_name(name, ur10)
    d = 10 * _delta(model, rng)
    if model.compliance:
        d[model.n_params - len(model.compliance):] = 1e-5
    Q = rng.uniform(-np.pi, np.pi, size=(6, 6))
    np.testing.assert_allclose(model.apply(ur10, d).fk(Q), model.fk(ur10, d, Q), atol=1e-12)
    np.testing.assert_allclose(model.fk(ur10, model.zero(), Q), ur10.fk(Q), atol=1e-12)


def test_dh_keeps_unit_axes_and_zero_pitch(ur10, rng):
    model = ErrorModel.from_name("dh", ur10)
    tw = model.twists(ur10, 0.05 * rng.standard_normal(model.n_params))
    np.testing.assert_allclose(np.linalg.norm(tw[:, :3], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", tw[:, :3], tw[:, 3:]), 0.0, atol=1e-12)
    assert np.linalg.matrix_rank(model.twist_jacobian(ur10, model.zero())) == 24


@pytest.mark.parametrize(("name", "base", "tool", "count"), [
    ("dh", True, True, 6), ("poe", True, True, 6), ("offsets", True, True, 2), ("offsets", False, True, 1),
    ("frames", True, True, 0), ("dh+compliance[1,2]", True, True, 7), ("dh", False, False, 0)])
def test_gauge_directions_leave_every_prediction_unchanged(ur10, rng, name, base, tool, count):
    """T(δ + ε dδ) = Exp(ε a) T Exp(ε b): the measurement Jacobian maps dδ to a + Ad(T) b for every q."""
    model = ErrorModel.from_name(name, ur10)
    d0 = _delta(model, rng)
    g = model.gauge(ur10, d0, base_free=base, tool_free=tool)
    assert g.count == count
    Q = rng.uniform(-np.pi, np.pi, size=(8, 6))
    J = model.jacobian(ur10, d0, Q)
    T = model.fk(ur10, d0, Q)
    for k in range(count):
        expect = g.base[:, k][None] + (adjoint(T) @ g.tool[:, k])
        np.testing.assert_allclose(J @ g.delta[:, k], expect, atol=1e-9)


def test_names_units_and_values(ur10):
    model = ErrorModel.from_name("dh+compliance+gains", ur10)
    assert model.name == "dh+compliance[2,3]+gains"     # from the UR10 mass model: shoulder and elbow
    names, units = model.parameter_names(ur10), model.parameter_units(ur10)
    assert len(names) == len(units) == model.n_params == 6 * 5 + 2
    assert names[-1] == "elbow.compliance" and units[-1] == "rad/Nm"
    d = model.zero()
    d[-1] = 15e-6
    v = model.values(ur10, d)
    assert v["compliance_urad_per_nm"] == pytest.approx({"shoulder_lift": 5.0, "elbow": 15.0})
    assert model.prior_sigmas(ur10, 2.0).shape == (model.n_params,)


@pytest.mark.parametrize("kind", ["dh", "poe"])
def test_length_prior_caps_lengths_only(ur10, kind):
    model = ErrorModel.from_name(kind, ur10)
    free, capped = model.prior_sigmas(ur10, 2.0), model.prior_sigmas(ur10, 2.0, length_sigma_m=2e-3)
    lengths = np.array([u == "m" for u in model.parameter_units(ur10)])
    assert lengths.any() and (~lengths).any()
    assert np.all(capped[lengths] == 2e-3) and np.all(free[lengths] > 2e-3)
    assert np.array_equal(capped[~lengths], free[~lengths])      # angles keep the ridge scale


@pytest.mark.parametrize(("text", "match"), [("dhx", "must start with one of"), ("dh+stiffness", "unknown term"),
                                             ("poe+gains", "already is a joint gain"),
                                             ("dh+compliance[7]", "within 1..6")])
def test_bad_model_names(ur10, text, match):
    with pytest.raises(InputError, match=match):
        ErrorModel.from_name(text, ur10)


def test_parse_and_missing_mass_model(ur10):
    assert parse_model("DH + Compliance[2,3]") == ("dh", (1, 2), False, False, False, False, 2, ())
    assert parse_model("dh+compliance+payload").payload
    with pytest.raises(InputError, match="needs \\+compliance"):
        parse_model("dh+payload")
    with pytest.raises(InputError, match="no mass model"):
        ErrorModel.from_name("dh+compliance[2]", replace(ur10, mass_model=None, compliance=None))


def test_staged_identify_with_a_model_recovers_compliance(ur10, rng):
    from fgcal.solvers.core.identify import identify

    robot = replace(ur10, compliance=None)
    truth_model = ErrorModel.from_name("dh+compliance", robot)
    truth = truth_model.apply(robot, np.concatenate([rng.normal(0, 1e-3, 24), [12e-6, 15e-6]]))
    Q = rng.uniform([-3, -2.6, -2.5, -3, -3, -3], [3, -0.6, 2.5, 3, 3, 3], size=(40, 6))
    res = identify(robot, Q, truth.fk(Q), model="dh+compliance")
    assert res.converged, res.status
    assert res.robot.compliance[1:3] * 1e6 == pytest.approx([12.0, 15.0], rel=0.01)
    Qv = rng.uniform(-3, 3, size=(20, 6))
    assert np.abs(res.robot.fk(Qv)[:, :3, 3] - truth.fk(Qv)[:, :3, 3]).max() < 1e-6
    assert res.history[-1].calibration.position_mean_mm < 1e-3


# ---------------------------------------------------------------------------------------------------------
# camera graph with an error model

def _camera_problem(seed=4, n=6):
    from fgcal.sim.corners import simulate_corner_problem
    from tests.scenes import small_scene

    rng = np.random.default_rng(seed)
    scene, Q = small_scene(rng, n=n)
    problem = simulate_corner_problem(scene, Q, np.ones(len(Q), bool), rng)
    problem.initial = {"T_base_cam": scene.T_base_cam, "T_tool_target": scene.T_tool_target}
    return scene, problem


def _dims(values, keys):
    import gtsam

    return [values.atVector(k).size if chr(gtsam.Symbol(k).chr()) in "xqksd" else 6 for k in keys]


@pytest.mark.parametrize("name", ["dh+compliance", "offsets+gains", "dh+compliance+periodic[2,3]x2"])
def test_camera_graph_model_factors_match_central_differences(name):
    import gtsam

    from fgcal.solvers.camera.graph import GraphOptions, build_graph

    _, problem = _camera_problem()
    graph, _, values, _, _ = build_graph(problem, GraphOptions(model=name, loss="none", configs_per_factor=3,
                                                               estimate_marker_map=False))
    d = values.atVector(gtsam.symbol("d", 0))
    values.update(gtsam.symbol("d", 0), d + 1e-4 * np.random.default_rng(1).standard_normal(d.size) + 3e-6)
    for idx in range(graph.size()):
        f = graph.at(idx)
        if not isinstance(f, gtsam.CustomFactor):
            continue
        A, b = f.linearize(values).jacobian()
        keys = list(f.keys())
        dims = _dims(values, keys)

        def err(delta, f=f, keys=keys, dims=dims):
            vv = gtsam.VectorValues()
            off = 0
            for kk, dd in zip(keys, dims, strict=True):
                vv.insert(kk, delta[off: off + dd])
                off += dd
            return f.whitenedError(values.retract(vv))

        assert_jacobian_close(A, numerical_jacobian(err, np.zeros(sum(dims)), eps=1e-7), atol=2e-4, rtol=1e-4,
                              what=f"{name} factor {idx}")


@pytest.mark.parametrize("name", ["dh", "offsets", "dh+compliance"])
def test_camera_graph_model_gauge_is_annihilated(name):
    import gtsam

    from fgcal.kinematics.lie import adjoint, inv_se3
    from fgcal.solvers.camera.graph import GraphOptions, build_graph

    _, problem = _camera_problem(n=8)
    opts = GraphOptions(model=name, loss="none", estimate_marker_map=False)
    _, data_graph, values, L, _ = build_graph(problem, opts)
    meas = gtsam.NonlinearFactorGraph()
    for idx in range(data_graph.size() - 1):          # the gauge factor is the last one
        meas.add(data_graph.at(idx))
    keys = [gtsam.symbol("d", 0), L.base_key, L.tool_key, *L.joint_keys.values()]
    A, _ = meas.linearize(values).jacobian(gtsam.Ordering(keys))
    g = L.model.gauge(L.robot, values.atVector(keys[0]))
    Xb, Xt = values.atPose3(L.base_key).matrix(), values.atPose3(L.tool_key).matrix()
    N = np.concatenate([g.delta, adjoint(inv_se3(Xb)) @ g.base, -adjoint(inv_se3(Xt)) @ g.tool,
                        np.zeros((A.shape[1] - g.delta.shape[0] - 12, g.count))])
    assert g.count >= 2
    assert np.abs(A @ N).max() < 1e-6 * np.abs(A).max()


def test_camera_graph_dh_solve():
    from fgcal.solvers.camera.graph import GraphOptions, solve_graph

    scene, problem = _camera_problem(seed=3, n=25)
    res = solve_graph(problem, GraphOptions(model="dh", compute_covariance=False))
    assert res.converged, res.message
    assert res.metrics["model"]["model"] == "dh" and res.metrics["model"]["n_parameters"] == 24
    assert res.error_model.name == "dh" and not res.error_model.free_twists    # the typed record of the same
    np.testing.assert_allclose(np.linalg.norm(res.robot.twists[:, :3], axis=1), 1.0, atol=1e-12)
    assert res.metrics["reprojection_rms_px"] < 1.5


def test_camera_graph_solves_a_periodic_model():
    """The camera graph shares the error model's joint path: ``+periodic`` solves there and the calibrated robot
    carries the estimated coefficients."""
    from fgcal.solvers.camera.graph import GraphOptions, solve_graph

    _, problem = _camera_problem(seed=3, n=25)
    res = solve_graph(problem, GraphOptions(model="dh+periodic[2,3]x1", compute_covariance=False))
    assert res.converged, res.message
    assert res.metrics["model"]["model"] == "dh+periodic[2,3]x1"
    assert res.robot.joint_periodic.shape == (6, 1, 2) and np.any(res.robot.joint_periodic[1:3] != 0)
    assert set(res.metrics["model"]["periodic_amplitude_urad"]) == {"shoulder_lift", "elbow"}


@pytest.mark.parametrize("name", ["dh+gains", "offsets+compliance", "dh+compliance+periodic x2", "poe"])
def test_apply_checks_the_robot_unless_told_not_to(ur10, rng, name):
    """``apply`` (public: validated as the constructor does) and ``apply(checked=False)`` (the solvers' trial steps)
    build the same robot; a δ whose chart zeroes a revolute joint's ω (a gain of -1) is refused only when checked."""
    model = ErrorModel.from_name(name, ur10)
    d = _delta(model, rng)
    if model.compliance:
        d[model.n_params - len(model.compliance):] = 1e-5
    fast, full = model.apply(ur10, d, checked=False), model.apply(ur10, d)
    np.testing.assert_array_equal(fast.parameters(), full.parameters())
    Q = rng.uniform(-np.pi, np.pi, size=(6, 6))
    np.testing.assert_array_equal(fast.fk(Q), full.fk(Q))
    if "gains" in name:
        d[model.parameter_names(ur10).index("shoulder_pan.gain")] = -1.0
        with pytest.raises(InputError, match="'shoulder_pan': a revolute joint needs ω ≠ 0"):
            model.apply(ur10, d)
        assert not np.any(model.apply(ur10, d, checked=False).twists[0, :3])


def test_negative_payload_estimate_is_refused(ur10):
    model = ErrorModel.from_name("dh+compliance+payload", ur10)
    d = model.zero()
    d[-1] = -2.0                                   # 1 kg reference payload - 2 kg
    with pytest.raises(InputError, match="payload mass is -1 kg < 0"):
        model.apply(ur10, d)


def test_camera_graph_reports_compliance_sigmas():
    from fgcal.solvers.camera.graph import GraphOptions, solve_graph

    _, problem = _camera_problem(seed=3, n=12)
    res = solve_graph(problem, GraphOptions(model="dh+compliance", max_iterations=5))
    sig = res.metrics["model"]["compliance_sigma_urad_per_nm"]
    assert set(sig) == {"shoulder_lift", "elbow"} and all(0 < v < 1e3 for v in sig.values())


def test_camera_validation_prediction_with_a_model():
    """Predicted tool sigma and validation numbers go through the model (not a twist-layout covariance)."""
    from fgcal.sim.corners import simulate_corner_problem
    from fgcal.solvers.camera.evaluate import evaluate
    from fgcal.solvers.camera.graph import GraphOptions, solve_graph
    from tests.scenes import small_scene

    rng = np.random.default_rng(6)
    scene, Q = small_scene(rng, n=16)
    problem = simulate_corner_problem(scene, Q, np.arange(16) < 12, rng, pixel_sigma_px=0.3)
    problem.initial = {"T_base_cam": scene.T_base_cam, "T_tool_target": scene.T_tool_target}
    sig = {}
    for m in ("poe", "dh+compliance"):
        res = evaluate(solve_graph(problem, GraphOptions(model=m, max_iterations=10)), problem)
        sig[m] = res.camera_evaluation.predicted_position_sigma.mean_mm
        assert 0 < sig[m] < 10.0, (m, sig[m])
        assert np.isfinite(res.camera_evaluation.vs_truth.position_mean_mm)
    assert 0.2 < sig["dh+compliance"] / sig["poe"] < 1.5     # fewer free numbers: a similar or smaller prediction
