"""Forward selection of joint-harmonic pairs for the tracker CV (fgcal/solvers/tracker/tracker_harmonics.py)."""

from __future__ import annotations

import numpy as np
import pytest

from fgcal import load_dataset
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.setup import MeasurementType
from fgcal.sim.effects import JointPeriodic
from fgcal.solvers.core.model_selection import fit_tracker
from fgcal.solvers.tracker.tracker_choices import decide
from fgcal.solvers.tracker.tracker_harmonics import forward_harmonics, with_pairs
from tests.tracker_sets import tracker_set

POSE = MeasurementType.POSE
SIG = (1e-5, 5e-5)     # the renders' declared whitening


def _rows(path):
    ds = load_dataset(path)
    return ds.robot, ds.samples.joints, ds.samples.measured, ds.samples.pose_id


@pytest.fixture(scope="module")
def k21(tmp_path_factory):
    amp = np.zeros((6, 21))
    amp[0, 20] = 2e-4                                   # 0.2 mrad at 21 cycles per revolution of shoulder_pan
    return _rows(tracker_set(tmp_path_factory.mktemp("h21"), m=120, seed=3, repeats=0,
                             periodic=JointPeriodic(amp, np.full((6, 21), 0.7))).path)


def test_finds_an_injected_21st_harmonic_and_stops(k21):
    robot, Q, M, pid = k21
    f = fit_tracker(ErrorModel.from_name("dh", robot), robot, Q, M, POSE, *SIG, 1.0)
    sel = forward_harmonics(f, robot, Q, M, pid, POSE, *SIG, kmax=40)
    assert sel.model == "dh+periodic[1]k21"
    assert [s["kept"] for s in sel.steps] == [True, False]
    assert sel.steps[0]["fold_picks"] == [[1, 21]] * 5
    np.testing.assert_allclose(np.hypot(*sel.fit.robot.joint_periodic[0, 20]), 2e-4, rtol=0.1)


def test_keeps_nothing_on_an_exact_model(tmp_path):
    robot, Q, M, pid = _rows(tracker_set(tmp_path / "clean", m=120, seed=3, repeats=0).path)
    f = fit_tracker(ErrorModel.from_name("dh", robot), robot, Q, M, POSE, *SIG, 1.0)
    sel = forward_harmonics(f, robot, Q, M, pid, POSE, *SIG, kmax=40)
    assert sel.model == "dh" and len(sel.steps) == 1 and not sel.steps[0]["kept"]


def test_decide_records_the_harmonics_choice(k21):
    robot, Q, M, pid = k21
    out = decide(robot, Q, M, pid, POSE, *SIG, noise=False, prior_scale=1.0, candidates=("dh",), harmonics=True)
    assert out.model == "dh+periodic[1]k21"
    assert [c.what for c in out.choices] == ["model", "harmonics"]
    assert [r["chosen"] for r in out.choices[1].rows] == [True, False]
    assert decide(robot, Q, M, pid, POSE, *SIG, noise=False, prior_scale=1.0, candidates=("dh",)).model == "dh"


def test_with_pairs_adds_to_a_product_term():
    m = ErrorModel("dh", 6, (1, 2), periodic=(0,), harmonics=2)
    assert with_pairs(m, tuple(sorted(set(m.pairs) | {(2, 17)}))).name == "dh+compliance[2,3]+periodic[1k1,1k2,3k17]"
