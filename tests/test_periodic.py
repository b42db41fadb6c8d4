"""The ``+periodic`` error-model term: grammar, Jacobians, robot files, the simulator's effect, recovery on a rendered
tracker set and the cross-validation's choice (it is picked when the truth has it, not when it does not)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fgcal.errors import InputError, RobotFileError
from fgcal.factors.tracker import whitening
from fgcal.io.robot_file import load_robot, save_robot
from fgcal.kinematics.error_model import PRIOR_SIGMAS, ErrorModel, parse_model
from fgcal.kinematics.lie import log_se3
from fgcal.kinematics.periodic import periodic_error, periodic_rate
from fgcal.kinematics.setup import MeasurementType
from fgcal.records.identifiability import block_independence
from fgcal.sim.effects import JointPeriodic
from fgcal.solvers.core.model_selection import MIN_PERIODIC_INDEPENDENCE, fit_tracker, periodic_joints
from fgcal.solvers.tracker.tracker_choices import select_model_fast
from fgcal.testing import assert_jacobian_close, numerical_jacobian
from tests.tracker_sets import tracker_set

POSE = MeasurementType.POSE

REPO = Path(__file__).resolve().parents[1]
UR10 = REPO / "configs" / "robots" / "ur10.yaml"
#: a rendered eccentricity on every joint: 1st harmonic 0.2 mrad, 2nd 0.06 mrad (the simulator's realistic 1e-4 /
#: 3e-5 rad doubled, so a small set determines them well)
AMPLITUDE = np.tile([2e-4, 6e-5], (6, 1))


@pytest.fixture(scope="module")
def ur10():
    return load_robot(UR10)


def test_names_round_trip_and_ranges(ur10):
    m = ErrorModel.from_name("dh+compliance[2,3]+periodic[1-3,5]x3", ur10)
    assert m.name == "dh+compliance[2,3]+periodic[1-3,5]x3"
    assert (m.periodic, m.harmonics) == ((0, 1, 2, 4), 3)
    assert ErrorModel.from_name(m.name, ur10).name == m.name
    assert m.n_params == 24 + 2 + 4 * 3 * 2
    assert ErrorModel.from_name("dh+periodic", ur10).name == "dh+periodic[1-6]x2"     # every revolute joint, K = 2
    assert parse_model("dh + Periodic[2,3] x1").periodic == (1, 2)
    names = m.parameter_names(ur10)
    assert names[26:28] == ["shoulder_pan.periodic_sin1", "shoulder_pan.periodic_cos1"]
    assert set(m.parameter_units(ur10)[26:]) == {"rad"}
    # its own physical sigma (0.2 mrad), which the ridge scale does not shrink (nor the offsets' 10 mrad x the ridge)
    assert np.all(m.prior_sigmas(ur10, 0.1)[26:] == pytest.approx(2e-4))
    assert np.all(m.prior_sigmas(ur10, 0.01)[26:] == pytest.approx(2e-4))


@pytest.mark.parametrize(("text", "match"), [
    ("dh+periodic[0]", "not a 1-based joint"), ("dh+periodic[3-2]", "not a 1-based joint"),
    ("dh+periodic[]", "no joint listed"), ("dh+periodic[7]", "within 1..6"), ("dh+periodic x0", "1..8"),
    ("dh+periodic x9", "1..8"), ("dh+periodicx", "cannot read"), ("dh+periodic[2]+periodic[3]", "given twice"),
    ("dh+periodic(2)", "cannot read"), ("dh+compliance[a]", "not a 1-based joint")])
def test_bad_periodic_names(ur10, text, match):
    with pytest.raises(InputError, match=match):
        ErrorModel.from_name(text, ur10)


def test_periodic_rate_and_the_reference_robots_own_term_vs_central_differences(ur10, rng):
    """∂Δq/∂q analytic vs numeric, and a reference robot that already carries periodic errors keeps them (its
    coefficients plus δ's; the Jacobians include them)."""
    C = 1e-3 * rng.standard_normal((6, 3, 2))
    q = rng.uniform(-np.pi, np.pi, 6)
    num = numerical_jacobian(lambda x: periodic_error(C, x[None])[0], q)
    np.testing.assert_allclose(np.diag(num), periodic_rate(C, q[None])[0], atol=1e-9)
    ref = replace(ur10, joint_periodic=C)
    model = ErrorModel.from_name("dh+periodic[2,4]x2", ur10)
    d0 = 1e-3 * rng.standard_normal(model.n_params)
    assert_jacobian_close(model.joint_jacobian(ref, d0, q)[0],
                          numerical_jacobian(lambda x: model.effective_joints(ref, d0, x)[0], q), atol=1e-9)
    assert_jacobian_close(model.joint_parameter_jacobian(ref, d0, q)[0],
                          numerical_jacobian(lambda d: model.effective_joints(ref, d, q)[0], d0), atol=1e-9)
    Q = rng.uniform(-np.pi, np.pi, (5, 6))
    np.testing.assert_allclose(model.apply(ref, d0).fk(Q), model.fk(ref, d0, Q), atol=1e-12)
    np.testing.assert_allclose(ErrorModel.from_name("dh", ur10).fk(ref, np.zeros(24), Q), ref.fk(Q), atol=1e-12)


def test_robot_file_round_trip_and_errors(ur10, rng, tmp_path):
    robot = ErrorModel.from_name("dh+periodic[1,2]x2", ur10).apply(ur10, 1e-4 * rng.standard_normal(32))
    path = save_robot(robot, tmp_path / "calibrated.yaml")
    back = load_robot(path)
    np.testing.assert_array_equal(back.joint_periodic, robot.joint_periodic)
    Q = rng.uniform(-np.pi, np.pi, (4, 6))
    np.testing.assert_allclose(back.fk(Q), robot.fk(Q), atol=1e-15)
    text = path.read_text().replace("cos_rad:", "cosine_rad:")
    (tmp_path / "bad.yaml").write_text(text)
    with pytest.raises(RobotFileError, match="joint_periodic"):
        load_robot(tmp_path / "bad.yaml")


def test_simulator_effect_is_the_same_function(rng):
    amp, phase = rng.uniform(0, 1e-3, (6, 2)), rng.uniform(0, 2 * np.pi, (6, 2))
    Q = rng.uniform(-np.pi, np.pi, (7, 6))
    k = np.arange(1, 3)
    direct = np.sum(amp * np.sin(Q[..., None] * k + phase), axis=-1)
    np.testing.assert_allclose(JointPeriodic(amp, phase).error_rad(Q), direct, atol=1e-15)


def test_block_independence(rng):
    A = rng.standard_normal((200, 4))
    A[:, 3] = A[:, 0] + 1e-6 * rng.standard_normal(200)     # column 3 is (almost) column 0
    ind = block_independence(A, [[0], [1], [2, 3], [3]])
    assert ind[1] > 0.8 and ind[2] < 1e-4 and ind[3] < 1e-4


def test_periodic_joints_drops_a_joint_that_barely_moves(tmp_path):
    """Wrist 3 moving over 11° only: its harmonics are an offset (which dh has) plus a slope there."""
    s = tracker_set(tmp_path / "narrow", m=80, seed=3, repeats=0)
    ds, Q, M, _ = _rows(s)
    Q = Q.copy()
    Q[:, 5] = 0.3 + np.random.default_rng(0).uniform(-0.1, 0.1, len(Q))
    model = ErrorModel.from_name("dh+periodic x2", ds.robot)
    joints, ind = periodic_joints(model, ds.robot, Q, M, POSE, whitening(POSE, 1e-5, 5e-5),
                                  (s.T_tracker_base, s.T_tool_probe))
    assert joints == (0, 1, 2, 3, 4)
    assert ind["wrist_3"] < MIN_PERIODIC_INDEPENDENCE < min(ind[n] for n in ds.robot.joint_names[:5])


@pytest.fixture(scope="module")
def periodic_set(tmp_path_factory):
    phase = np.random.default_rng(7).uniform(0, 2 * np.pi, AMPLITUDE.shape)
    return tracker_set(tmp_path_factory.mktemp("periodic"), m=120, seed=3, repeats=0,
                       periodic=JointPeriodic(AMPLITUDE, phase))


def _rows(s):
    from fgcal import load_dataset

    ds = load_dataset(s.path)
    return ds, ds.samples.joints, ds.samples.measured, ds.samples.pose_id


def test_recovers_an_injected_periodic_error(periodic_set):
    ds, Q, M, _ = _rows(periodic_set)
    model = ErrorModel.from_name("dh+periodic x2", ds.robot)
    fit = fit_tracker(model, ds.robot, Q, M, POSE, 1e-5, 5e-5, None, "huber", 3.0)
    est = fit.robot.joint_periodic
    true = periodic_set.truth.joint_periodic
    assert np.abs(est - true).max() < 1.5e-5           # rad, against amplitudes of 60-200 µrad
    rigid = fit_tracker(ErrorModel.from_name("dh", ds.robot), ds.robot, Q, M, POSE, 1e-5, 5e-5, None, "huber", 3.0)
    assert fit.cost < 0.1 * rigid.cost


def test_its_physical_prior_barely_biases_amplitudes_of_its_size(periodic_set, monkeypatch):
    """At the strongest ridge of the grid (0.01: the geometry's prior shrunk 100x) the periodic coefficients keep
    their own 0.2 mrad prior: amplitudes of 60-200 µrad come back within 20 µrad; a prior of 10 µrad instead shrinks
    them (so the bound can fail)."""
    ds, Q, M, _ = _rows(periodic_set)
    model = ErrorModel.from_name("dh+periodic x2", ds.robot)
    true = periodic_set.truth.joint_periodic
    err = {}
    for sig in (PRIOR_SIGMAS["periodic_rad"], 1e-5):
        monkeypatch.setitem(PRIOR_SIGMAS, "periodic_rad", sig)
        fit = fit_tracker(model, ds.robot, Q, M, POSE, 1e-5, 5e-5, 0.01, "huber", 3.0)
        err[sig] = np.abs(fit.robot.joint_periodic - true).max()
    assert err[2e-4] < 2e-5
    assert err[1e-5] > 3 * err[2e-4]


CANDIDATES = ("dh", "dh+periodic x1", "dh+periodic x2")


def test_cross_validation_picks_it_when_the_truth_has_it(periodic_set):
    ds, Q, M, pid = _rows(periodic_set)
    sel = select_model_fast(ds.robot, Q, M, pid, POSE, 1e-5, 5e-5, CANDIDATES, (1.0,), choose_prior=False)
    assert sel.selection.chosen_model == "dh+periodic[1-6]x2"


@pytest.mark.parametrize("candidates", [CANDIDATES, ("dh", "dh+periodic[1]k21")])   # harmonics 1..2; harmonic 21
def test_cross_validation_does_not_pick_it_on_an_exact_model(tmp_path, candidates):
    ds, Q, M, pid = _rows(tracker_set(tmp_path / "clean", m=120, seed=3, repeats=0))
    sel = select_model_fast(ds.robot, Q, M, pid, POSE, 1e-5, 5e-5, candidates, (1.0,), choose_prior=False)
    assert sel.selection.chosen_model == "dh"


# ---- harmonic numbers (``kN``): one error at N cycles per revolution (docs/tracker.md "Higher joint harmonics")

def test_harmonic_numbers_names_layout_and_errors(ur10):
    m = ErrorModel.from_name("dh+compliance[2,3]+periodic[1]k21", ur10)
    assert (m.name, m.periodic, m.orders, m.harmonics) == ("dh+compliance[2,3]+periodic[1]k21", (0,), (21,), 1)
    assert m.n_params == 24 + 2 + 2
    assert m.parameter_names(ur10)[26:] == ["shoulder_pan.periodic_sin21", "shoulder_pan.periodic_cos21"]
    m2 = ErrorModel.from_name("dh+periodic[1,4] k[21,19-20,3]", ur10)
    assert m2.name == "dh+periodic[1,4]k[3,19-21]" and m2.orders == (3, 19, 20, 21)
    assert ErrorModel.from_name(m2.name, ur10).name == m2.name
    assert ErrorModel.from_name("dh+periodic[2]k[1-2]", ur10).name == "dh+periodic[2]x2"   # 1..K is xK
    m3 = ErrorModel.from_name("dh+periodic[5k3, 1k17,3k17]", ur10)         # joint-harmonic pairs
    assert (m3.name, m3.pairs, m3.n_params) == ("dh+periodic[1k17,3k17,5k3]", ((0, 17), (2, 17), (4, 3)), 24 + 6)
    assert m3.parameter_names(ur10)[24:26] == ["shoulder_pan.periodic_sin17", "shoulder_pan.periodic_cos17"]
    assert ErrorModel.from_name("dh+periodic[1k3,2k3]", ur10).name == "dh+periodic[1,2]k3"   # a product: kN
    for text, match in (("dh+periodic[1]k0", "harmonic numbers must be 1..1000"), ("dh+periodic[1]k1001", "1..1000"),
                        ("dh+periodic[1]k[]", "no joint listed"), ("dh+periodic[1]k2x", "cannot read"),
                        ("dh+periodic[1k0]", "not a pair JkN"), ("dh+periodic[1k3,2]", "not a pair JkN"),
                        ("dh+periodic[1k3]x2", "no xK / kN after it"), ("dh+periodic[7k3]", "within 1..6")):
        with pytest.raises(InputError, match=match):
            ErrorModel.from_name(text, ur10)


def _check_jacobians(model, ref, rng):
    """∂q_eff/∂q, ∂q_eff/∂δ and the space-frame pose Jacobian of ``model`` on ``ref`` against central differences."""
    d0 = 1e-4 * rng.standard_normal(model.n_params)
    q = rng.uniform(-np.pi, np.pi, 6)
    assert_jacobian_close(model.joint_jacobian(ref, d0, q)[0],
                          numerical_jacobian(lambda x: model.effective_joints(ref, d0, x)[0], q), atol=1e-8)
    assert_jacobian_close(model.joint_parameter_jacobian(ref, d0, q)[0],
                          numerical_jacobian(lambda d: model.effective_joints(ref, d, q)[0], d0), atol=1e-8)
    Q = rng.uniform(-np.pi, np.pi, (4, 6))
    J = model.jacobian(ref, d0, Q)     # space frame: T(δ + dδ) T(δ)⁻¹ ≈ Exp(J dδ)
    T0inv = np.linalg.inv(model.fk(ref, d0, Q))
    for i in (24, model.n_params - 1):
        e = np.zeros(model.n_params)
        e[i] = 1e-6
        num = (log_se3(model.fk(ref, d0 + e, Q) @ T0inv) - log_se3(model.fk(ref, d0 - e, Q) @ T0inv)) / 2e-6
        np.testing.assert_allclose(J[:, :, i], num, atol=1e-6)
    return d0


def test_harmonic_numbers_jacobians_vs_central_differences_and_apply(ur10, rng, tmp_path):
    """Harmonic numbers (3 and 21 on two joints) and joint-harmonic pairs on a reference robot that carries its own
    (K = 2) periodic errors: Jacobians against central differences; apply() gives the same kinematics; the robot file
    keeps them (21 columns)."""
    ref = replace(ur10, joint_periodic=1e-4 * rng.standard_normal((6, 2, 2)))
    _check_jacobians(ErrorModel.from_name("dh+compliance[2,3]+periodic[1k17,4k3]", ur10), ref, rng)
    model = ErrorModel.from_name("dh+compliance[2,3]+periodic[2,4]k[3,21]", ur10)
    d0 = _check_jacobians(model, ref, rng)
    Q = rng.uniform(-np.pi, np.pi, (5, 6))
    robot = model.apply(ref, d0)
    assert robot.joint_periodic.shape == (6, 21, 2)
    np.testing.assert_allclose(robot.fk(Q), model.fk(ref, d0, Q), atol=1e-12)
    back = load_robot(save_robot(robot, tmp_path / "k21.yaml"))
    np.testing.assert_allclose(back.fk(Q), robot.fk(Q), atol=1e-15)
    amp = model.values(ref, d0)["periodic_amplitude_urad"]["shoulder_lift"]    # harmonics 3 and 21 (with ref's own)
    C = robot.joint_periodic[1]
    np.testing.assert_allclose(amp, 1e6 * np.hypot(C[[2, 20], 0], C[[2, 20], 1]))


K21 = ("dh", "dh+periodic[1]k21")


@pytest.fixture(scope="module")
def k21_set(tmp_path_factory):
    amp = np.zeros((6, 21))
    amp[0, 20] = 2e-4                                   # 0.2 mrad at 21 cycles per revolution of joint 1
    return tracker_set(tmp_path_factory.mktemp("k21"), m=120, seed=3, repeats=0,
                       periodic=JointPeriodic(amp, np.full((6, 21), 0.7)))


def test_recovers_an_injected_21st_harmonic_and_the_cv_picks_it(k21_set):
    ds, Q, M, pid = _rows(k21_set)
    model = ErrorModel.from_name("dh+periodic[1]k21", ds.robot)
    fit = fit_tracker(model, ds.robot, Q, M, POSE, 1e-5, 5e-5, None, "huber", 3.0)
    np.testing.assert_allclose(fit.robot.joint_periodic[0, 20], k21_set.truth.joint_periodic[0, 20], atol=1e-5)
    sel = select_model_fast(ds.robot, Q, M, pid, POSE, 1e-5, 5e-5, K21, (1.0,), choose_prior=False)
    assert sel.selection.chosen_model == "dh+periodic[1]k21"
