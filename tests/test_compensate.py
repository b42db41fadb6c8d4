"""Damped least-squares IK (fgcal.kinematics.ik), joint-command compensation and `fgcal compensate`."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fgcal import load_robot
from fgcal.cli.main import main
from fgcal.errors import InputError
from fgcal.kinematics.ik import STATUSES, compensate_joints, compensate_poses, point_jacobian, predict_poses, solve_ik
from fgcal.kinematics.lie import log_so3
from fgcal.kinematics.robot import Robot
from fgcal.sim.robots import perturb_robot, random_configurations
from fgcal.testing import assert_jacobian_close, numerical_jacobian

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ur10():
    return load_robot(ROOT / "configs" / "robots" / "ur10.yaml")


@pytest.fixture(scope="module")
def truth(ur10):
    return perturb_robot(ur10, np.random.default_rng(1), sigma_home_rad=1e-3, sigma_home_m=1e-3)


def _away_from_singularities(robot, Q, threshold_m=0.02):
    J = point_jacobian(robot, Q, robot.fk(Q))
    return Q[np.linalg.svd(J, compute_uv=False)[:, -1] > threshold_m]


def test_point_jacobian_matches_central_differences(ur10, rng):
    for q0 in random_configurations(ur10, 5, rng):
        T0 = ur10.fk(q0)

        def f(q, T0=T0):
            T = ur10.fk(q)
            return np.concatenate([log_so3(T[:3, :3] @ T0[:3, :3].T), T[:3, 3]])

        assert_jacobian_close(point_jacobian(ur10, q0[None], T0[None])[0], numerical_jacobian(f, q0), atol=1e-8)


def test_ik_recovers_random_configurations(ur10, rng):
    Q = _away_from_singularities(ur10, random_configurations(ur10, 300, rng, limits=np.tile([-2.5, 2.5], (6, 1))))
    start = Q + rng.normal(0, 0.05, Q.shape)
    res = solve_ik(ur10, ur10.fk(Q), start)
    assert res.ok.mean() > 0.98, res.counts()
    assert res.position_error_m[res.converged].max() <= 1e-10
    T = ur10.fk(res.q[res.converged])
    assert np.abs(T - ur10.fk(Q[res.converged])).max() < 1e-9
    assert set(res.status) <= set(STATUSES)


def test_compensated_commands_reach_the_pose_on_the_true_robot(ur10, truth, rng):
    Q = _away_from_singularities(ur10, random_configurations(ur10, 300, rng))
    res = compensate_joints(ur10, truth, Q)
    ok = res.ok
    assert ok.mean() > 0.95, res.counts()
    desired = ur10.fk(Q[ok])
    nominal_error = np.linalg.norm(truth.fk(Q[ok])[:, :3, 3] - desired[:, :3, 3], axis=1)
    compensated_error = np.linalg.norm(truth.fk(res.q[ok])[:, :3, 3] - desired[:, :3, 3], axis=1)
    assert nominal_error.mean() > 1e-3            # the perturbation matters (mm level)
    assert compensated_error.max() < 1e-9
    assert np.allclose(predict_poses(truth, Q), truth.fk(Q))


def test_compensation_includes_gravity_compliance(ur10, rng):
    if getattr(ur10, "mass_model", None) is None:
        pytest.skip("robot file has no mass model")
    loaded = replace(ur10, compliance=np.r_[0.0, 2e-5, 3e-5, 0.0, 0.0, 0.0])   # [rad/Nm]
    Q = _away_from_singularities(ur10, random_configurations(ur10, 100, rng, limits=np.tile([-2.5, 2.5], (6, 1))))
    res = compensate_joints(ur10, loaded, Q)
    ok = res.ok
    assert ok.mean() > 0.9, res.counts()
    sag = np.linalg.norm(loaded.fk(Q)[:, :3, 3] - ur10.fk(Q)[:, :3, 3], axis=1)
    assert sag.max() > 5e-4                                    # the compliance moves the tool (mm level)
    assert np.abs(loaded.fk(res.q[ok]) - ur10.fk(Q[ok])).max() < 1e-9


def test_compensate_poses_keeps_the_seed_branch(ur10, truth, rng):
    Q = _away_from_singularities(ur10, random_configurations(ur10, 50, rng, limits=np.tile([-2.5, 2.5], (6, 1))))
    nom, cal = compensate_poses(ur10, truth, ur10.fk(Q), Q + 0.01)
    assert nom.ok.all() and np.abs(nom.q - Q).max() < 1e-8
    assert cal.ok.mean() > 0.95
    assert np.abs(truth.fk(cal.q[cal.ok]) - ur10.fk(Q[cal.ok])).max() < 1e-9


def test_unreachable_limit_and_singular_rows_are_flagged(ur10):
    q = np.array([0.3, -1.2, 1.4, -0.5, 1.2, 0.4])
    far = ur10.fk(q).copy()
    far[:3, 3] += [5.0, 0.0, 0.0]                              # 5 m beyond the reach
    res = solve_ik(ur10, far, q)
    assert res.status[0] == "unreachable" and not res.converged[0] and res.position_error_m[0] > 2.0

    narrow = replace(ur10, joints=(replace(ur10.joints[0], limits=(-0.1, 0.1)), *ur10.joints[1:]))
    res = solve_ik(narrow, ur10.fk(q), np.r_[0.0, q[1:]])      # needs q1 = 0.3, outside [-0.1, 0.1]
    assert res.status[0] == "limit" and not res.converged[0] and abs(res.q[0, 0] - 0.1) < 1e-12

    q_wrist = q.copy()
    q_wrist[4] = 0.0                                           # wrist singularity: axes 4 and 6 aligned
    res = solve_ik(ur10, ur10.fk(q_wrist), q_wrist)
    assert res.status[0] == "near_singularity" and res.sigma_min_m[0] < 1e-6


def test_ik_bad_inputs(ur10):
    with pytest.raises(InputError, match=r"targets must be \(m, 4, 4\)"):
        solve_ik(ur10, np.eye(3), np.zeros(6))
    with pytest.raises(InputError, match=r"start joints must be \(2, 6\)"):
        solve_ik(ur10, np.stack([np.eye(4)] * 2), np.zeros((3, 6)))
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(InputError, match="targets row 0: contains NaN"):
        solve_ik(ur10, bad, np.zeros(6))
    with pytest.raises(InputError, match="must describe the same arm"):
        compensate_joints(ur10, Robot("five", ur10.joints[:5], ur10.T_home), np.zeros((1, 6)))


# ---- CLI -----------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def result_dir(tmp_path_factory, truth):
    from fgcal.records.result import CalibrationResult

    folder = tmp_path_factory.mktemp("cmp") / "result"
    CalibrationResult(method="staged", setup="eye-to-hand", robot=truth, robot_nominal=None, converged=True,
                      status="converged").save(folder)
    return folder


def _write_csv(path: Path, header: list[str], rows: np.ndarray) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows([[repr(float(x)) for x in r] for r in rows])
    return path


def _read_csv(path: Path) -> list[dict]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_cli_compensate_joints_and_poses(tmp_path, result_dir, ur10, truth, rng, capsys):
    from fgcal.kinematics.lie import quat_wxyz_from_matrix

    nominal = str(ROOT / "configs" / "robots" / "ur10.yaml")
    Q = _away_from_singularities(ur10, random_configurations(ur10, 20, rng, limits=np.tile([-2.5, 2.5], (6, 1))))
    cmds = _write_csv(tmp_path / "cmds.csv", [f"q{i}" for i in range(1, 7)], Q)
    out = tmp_path / "out.csv"
    assert main(["compensate", str(result_dir), "--joints", str(cmds), "--nominal", nominal, "--out", str(out)]) == 0
    rows = _read_csv(out)
    assert [r["status"] for r in rows] == ["ok"] * len(Q)
    q_new = np.array([[float(r[f"q{i}"]) for i in range(1, 7)] for r in rows])
    assert np.abs(truth.fk(q_new)[:, :3, 3] - ur10.fk(Q)[:, :3, 3]).max() < 1e-9
    pred = np.array([[float(r[f"pred_{c}"]) for c in "xyz"] for r in rows])
    assert np.abs(pred - truth.fk(Q)[:, :3, 3]).max() < 1e-12
    assert f"{len(Q)} rows" in capsys.readouterr().out

    T = ur10.fk(Q)
    poses = np.column_stack([T[:, :3, 3], [quat_wxyz_from_matrix(R) for R in T[:, :3, :3]], Q + 0.01])
    pcsv = _write_csv(tmp_path / "poses.csv", ["x", "y", "z", "qw", "qx", "qy", "qz", *[f"q{i}" for i in range(1, 7)]],
                      poses)
    out2 = tmp_path / "out2.csv"
    assert main(["compensate", str(result_dir), "--poses", str(pcsv), "--nominal", nominal, "--out", str(out2)]) == 0
    rows2 = _read_csv(out2)
    q2 = np.array([[float(r[f"q{i}"]) for i in range(1, 7)] for r in rows2])
    assert np.abs(q2 - q_new).max() < 1e-8

    one = _write_csv(tmp_path / "one.csv", ["x", "y", "z", "qw", "qx", "qy", "qz"], poses[:1, :7])
    seed = ",".join(repr(float(x)) for x in Q[0] + 0.01)
    out3 = tmp_path / "out3.csv"
    assert main(["compensate", str(result_dir), "--poses", str(one), "--seed", seed, "--nominal", nominal,
                 "--out", str(out3)]) == 0
    row = _read_csv(out3)[0]
    assert row["status"] == "ok" and abs(float(row["q1"]) - q_new[0, 0]) < 1e-8


def test_cli_compensate_uses_the_saved_nominal_robot(tmp_path, ur10, truth, rng):
    from fgcal.records.result import CalibrationResult

    folder = tmp_path / "result"
    CalibrationResult(method="staged", setup="eye-to-hand", robot=truth, robot_nominal=ur10, converged=True,
                      status="converged").save(folder)
    if not (folder / "robot_nominal.yaml").is_file():
        pytest.skip("this result folder version does not save the nominal robot")
    Q = _away_from_singularities(ur10, random_configurations(ur10, 5, rng, limits=np.tile([-2.5, 2.5], (6, 1))))
    cmds = _write_csv(tmp_path / "cmds.csv", [f"q{i}" for i in range(1, 7)], Q)
    assert main(["compensate", str(folder), "--joints", str(cmds), "--out", str(tmp_path / "o.csv")]) == 0
    q = np.array([[float(r[f"q{i}"]) for i in range(1, 7)] for r in _read_csv(tmp_path / "o.csv")])
    assert np.abs(truth.fk(q)[:, :3, 3] - ur10.fk(Q)[:, :3, 3]).max() < 1e-9


def test_cli_compensate_bad_inputs(tmp_path, result_dir, capsys):
    nominal = str(ROOT / "configs" / "robots" / "ur10.yaml")
    out = str(tmp_path / "o.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("q1,q2,q3,q4,q5\n0,0,0,0,0\n")
    assert main(["compensate", str(result_dir), "--joints", str(bad), "--nominal", nominal, "--out", out]) == 1
    assert "missing column(s) ['q6']" in capsys.readouterr().err
    bad.write_text("q1,q2,q3,q4,q5,q6\n0,0,nan,0,0,0\n")
    assert main(["compensate", str(result_dir), "--joints", str(bad), "--nominal", nominal, "--out", out]) == 1
    assert "row 1 column 'q3': NaN or inf" in capsys.readouterr().err
    bad.write_text("x,y,z,qw,qx,qy,qz\n0.5,0,0.5,1,0,0,0\n")
    assert main(["compensate", str(result_dir), "--poses", str(bad), "--nominal", nominal, "--out", out]) == 1
    assert "pass --seed" in capsys.readouterr().err
    assert main(["compensate", str(result_dir), "--poses", str(bad), "--out", out]) == 1
    assert "pass --nominal" in capsys.readouterr().err


def test_cli_compensate_streams_in_chunks_with_the_same_bytes(tmp_path, result_dir, ur10, rng, monkeypatch, capsys):
    """Chunks of 3 rows (issue 22: bounded memory) give the same file as one chunk; errors name the file's row."""
    from fgcal.cli import cmd_compensate
    from fgcal.kinematics.lie import quat_wxyz_from_matrix

    nominal = str(ROOT / "configs" / "robots" / "ur10.yaml")
    Q = random_configurations(ur10, 11, rng)                 # some rows unreachable / at a limit / singular
    T = ur10.fk(Q)
    poses = np.column_stack([T[:, :3, 3], quat_wxyz_from_matrix(T[:, :3, :3])])
    cases = {"joints": _write_csv(tmp_path / "j.csv", [f"q{i}" for i in range(1, 7)], Q),
             "poses": _write_csv(tmp_path / "p.csv", ["x", "y", "z", "qw", "qx", "qy", "qz"], poses)}
    seed = ["--seed", "0,-1.57,1.57,0,1.57,0"]
    outputs = {}
    for chunk in (None, 3):
        if chunk:
            monkeypatch.setattr(cmd_compensate, "CHUNK_ROWS", chunk)
        for kind, src in cases.items():
            out = tmp_path / f"{kind}-{chunk}.csv"
            args = ["compensate", str(result_dir), f"--{kind}", str(src), "--nominal", nominal, "--out", str(out)]
            assert main(args + (seed if kind == "poses" else []) + ["-q"]) == 0
            outputs[kind, chunk] = out.read_bytes()
    for kind in cases:
        assert outputs[kind, 3] == outputs[kind, None]
        assert outputs[kind, None].count(b"\n") == len(Q) + 1
    bad = tmp_path / "bad.csv"
    lines = (tmp_path / "j.csv").read_text().splitlines()
    lines[8] = lines[8].replace(lines[8].split(",")[2], "x", 1)          # data row 8, in the third chunk
    bad.write_text("\n".join(lines) + "\n")
    out = tmp_path / "o.csv"
    capsys.readouterr()
    assert main(["compensate", str(result_dir), "--joints", str(bad), "--nominal", nominal, "--out", str(out)]) == 1
    assert "bad.csv row 8 column 'q3': 'x' is not a number" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".o.csv.*"))    # nothing half-written is left
    bad.write_text("\n".join(lines[:7] + ["0,0,0"] + lines[9:]) + "\n")
    with pytest.raises(InputError, match=r"bad\.csv row 7: expected 6 values \(header\), got 3"):
        cmd_compensate.read_table(str(bad))
