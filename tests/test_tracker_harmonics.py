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


def _direct_scan(system, Q: np.ndarray, joints, kmin: int, kmax: int,  # noqa: ANN001 - a _System
                 rows: np.ndarray | None = None) -> list[tuple[float, int, int]]:
    """The reference for :meth:`_System.scan_folds`: [(decrease, joint, k)] of adding sin / cos(k q_j) to the
    linearised cost of ``rows`` (None: all), best first, formed directly on those rows."""
    from fgcal.kinematics.error_model import PRIOR_SIGMAS

    sel = np.ones(len(Q), bool) if rows is None else rows
    H, g = system.normal(rows)
    Hp = np.linalg.pinv(H, rcond=1e-12)
    Hg = Hp @ g
    m, d = int(sel.sum()), system.d
    A = system.A[np.repeat(sel, d)].reshape(m, d, -1)
    e = system.e[np.repeat(sel, d)].reshape(m, d)
    ks = np.arange(kmin, kmax + 1)
    pt = 1.0 / PRIOR_SIGMAS["periodic_rad"] ** 2
    out = []
    for j in joints:
        col = system.Jq[sel][:, :, j]                                    # (m, d) ∂e/∂q_eff,j
        B = np.concatenate([np.sin(np.outer(Q[sel, j], ks)), np.cos(np.outer(Q[sel, j], ks))], axis=1)  # (m, 2K)
        C = np.einsum("md,mdp->mp", col, A).T @ B                        # (p', 2K) Aᵀ Jt
        cc = np.einsum("md,md->m", col, col)
        b = np.einsum("md,md->m", col, e) @ B - C.T @ Hg                 # (2K,)
        Z = Hp @ C
        K = len(ks)
        s, c = B[:, :K], B[:, K:]
        S11 = cc @ (s * s) + pt - np.einsum("pk,pk->k", C[:, :K], Z[:, :K])
        S22 = cc @ (c * c) + pt - np.einsum("pk,pk->k", C[:, K:], Z[:, K:])
        S12 = cc @ (s * c) - np.einsum("pk,pk->k", C[:, :K], Z[:, K:])
        b1, b2 = b[:K], b[K:]
        dec = (S22 * b1**2 - 2 * S12 * b1 * b2 + S11 * b2**2) / (S11 * S22 - S12**2)
        out += [(float(v), int(j), int(k)) for v, k in zip(dec, ks, strict=True)]
    return sorted(out, reverse=True)


def test_fold_scan_equals_the_per_rows_scan(k21, monkeypatch):
    """The scan of all rows and of every fold at once (block sums) picks what the direct scan of each row set
    picks, with the same decreases to 1e-8 relative (a 60-row render, harmonics 3..40)."""
    from fgcal.factors.tracker import whitening
    from fgcal.solvers.core.model_selection import grouped_kfold
    from fgcal.solvers.tracker import tracker_harmonics as th
    from fgcal.solvers.tracker.tracker_harmonics import _FoldBasis, _System

    robot, Q, M, pid = k21
    Q, M, pid = Q[:60], M[:60], pid[:60]
    f = fit_tracker(ErrorModel.from_name("dh", robot), robot, Q, M, POSE, *SIG, 1.0)
    system = _System(f, robot, Q, M, POSE, whitening(POSE, *SIG), "huber", 3.0)
    splits, joints, ks = grouped_kfold(pid, 5, 0), tuple(range(6)), np.arange(3, 41)
    taken = {(0, 21)}
    fast = system.scan_folds(_FoldBasis(Q, joints, ks, splits), taken)
    exact = [next(t for t in _direct_scan(system, Q, joints, 3, 40, rows) if t[1:] not in taken)
             for rows in [None] + [sp.calibration for sp in splits]]
    assert [t[1:] for t in fast] == [t[1:] for t in exact]
    assert len({t[1:] for t in exact[1:]}) > 1       # the folds do not all agree: the test sees each fold's sums
    np.testing.assert_allclose([t[0] for t in fast], [t[0] for t in exact], rtol=1e-8)
    monkeypatch.setattr(th, "BASIS_CACHE_BYTES", 0)       # a large set: the basis formed per joint and scan
    assert system.scan_folds(_FoldBasis(Q, joints, ks, splits), taken) == fast
    with pytest.raises(ValueError, match="partition"):
        _FoldBasis(Q, joints, ks, splits[:4])
