"""The verdict (issue 12): calibrated / not converged / not identifiable, loud everywhere, on degenerate data."""

import logging

import numpy as np
import pytest

from fgcal.errors import RobotFileError
from fgcal.io.robot_file import load_robot
from fgcal.kinematics.lie import exp_so3
from fgcal.records.comparison import comparison_from_results
from fgcal.records.result import load_result
from fgcal.records.verdict import (
    CALIBRATED,
    NOT_CONVERGED,
    NOT_IDENTIFIABLE,
    Verdict,
    camera_rotation,
    joint_motion,
)
from fgcal.report.markdown import render_markdown
from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.pipeline import SolveOptions, solve_problem
from tests.conftest import REPO
from tests.scenes import small_scene


@pytest.fixture(scope="module")
def frozen_wrist():
    """A cell whose joint 6 never moves (readings differ only by encoder noise), solved by the graph."""
    rng = np.random.default_rng(3)
    scene, Q = small_scene(rng, n=18)
    Q[:, 5] = 0.3
    problem = simulate_corner_problem(scene, Q, np.arange(18) < 14, rng, pixel_sigma_px=0.3)
    return problem, solve_problem(problem, "graph", options=SolveOptions.from_keywords(max_iterations=30))


def test_a_joint_that_never_moves_is_not_calibrated(frozen_wrist):
    _, res = frozen_wrist
    v = res.verdict
    assert v.status in (NOT_IDENTIFIABLE, NOT_CONVERGED) and not v.ok and v.exit_code == 2
    assert v.reasons[0].startswith("joint 6 (wrist_3) barely moves")
    assert "rotate joint 6 over >= 90°" in v.advice[0]
    assert v.headline().startswith(v.status.upper() + ": joint 6 (wrist_3) barely moves")


def test_the_result_folder_and_robot_file_carry_the_status(frozen_wrist, tmp_path, caplog):
    _, res = frozen_wrist
    res.save(tmp_path / "r")
    report = (tmp_path / "r" / "report.md").read_text(encoding="utf-8")
    assert report.splitlines()[2] == f"## Verdict: **{res.verdict.status.upper()}**"
    # not usable: what to fix (the verdict's advice, cause first) and the re-solve, no export / compensate
    nxt = report.split("## Next", 1)[1].split("\n## ", 1)[0]
    assert "1. rotate joint 6 over >= 90°" in nxt and "fgcal solve " in nxt and "--force" in nxt
    assert "fgcal export" not in nxt.replace("fgcal export / fgcal compensate refuse", "")
    back = load_result(tmp_path / "r")
    assert back.verdict.status == res.verdict.status and back.verdict.reasons == res.verdict.reasons
    with caplog.at_level(logging.WARNING, logger="fgcal.io.robot_file"):
        robot = load_robot(tmp_path / "r" / "robot.yaml")
    assert robot.extra["calibration"]["status"] == res.verdict.status
    assert "barely moves" in caplog.text
    # a saved robot round-trips its block; a bad block is an error naming the key
    robot.save(tmp_path / "again.yaml")
    assert load_robot(tmp_path / "again.yaml").extra["calibration"]["method"] == "graph"
    text = (tmp_path / "again.yaml").read_text(encoding="utf-8").replace(f"status: {res.verdict.status}",
                                                                         "status: fine")
    (tmp_path / "bad.yaml").write_text(text, encoding="utf-8")
    with pytest.raises(RobotFileError, match="calibration: expected a mapping with status"):
        load_robot(tmp_path / "bad.yaml")


def test_compare_summary_and_exit_code_are_loud(frozen_wrist, tmp_path, capsys):
    from fgcal.cli.cmd_compare import _finish

    _, res = frozen_wrist
    comp = comparison_from_results([res])
    assert not comp.calibrated
    md = render_markdown(comp, [], [], [])
    assert "All calibrated (converged and identifiable): **no**" in md and "joint 6 (wrist_3) barely moves" in md
    assert comp.to_dict()["runs"]["graph"]["verdict"]["status"] == res.verdict.status
    assert _finish(comp, tmp_path) == 2
    assert "barely moves" in capsys.readouterr().err


def test_cli_solve_exits_2_and_says_why(tmp_path, capsys):
    """`fgcal solve` on a simulated dataset whose wrist never turns: exit 2, the reason on stderr and in robot.yaml."""
    from fgcal.cli.main import main

    cfg = (REPO / "configs" / "sim" / "paper_ur5_ram.yaml").read_text(encoding="utf-8")
    cfg = cfg.replace("q_spread: [0.5, 0.4, 0.4, 0.6, 0.6, 1.5]", "q_spread: [0.5, 0.4, 0.4, 0.6, 0.6, 0.0]")
    cfg = cfg.replace("n_calibration: 70", "n_calibration: 16").replace("n_validation: 30", "n_validation: 4")
    cfg = cfg.replace("mode: images", "mode: corners").replace("robot: ../robots/ur5.yaml",
                                                               f"robot: {REPO / 'configs' / 'robots' / 'ur5.yaml'}")
    (tmp_path / "sim.yaml").write_text(cfg, encoding="utf-8")
    assert main(["simulate", str(tmp_path / "sim.yaml"), "--out", str(tmp_path / "ds")]) == 0
    capsys.readouterr()
    assert main(["solve", str(tmp_path / "ds"), "--method", "staged", "--out", str(tmp_path / "res")]) == 2
    out, err = capsys.readouterr()
    assert out.startswith("staged: NOT ") and "joint 6 (wrist_3) barely moves" in err
    assert load_robot(tmp_path / "res" / "robot.yaml").extra["calibration"]["status"] != CALIBRATED


def test_joint_motion_names_the_frozen_joint():
    robot = load_robot(REPO / "configs" / "robots" / "ur5.yaml")
    Q = np.random.default_rng(0).uniform(-1, 1, (20, 6))
    assert joint_motion(robot, Q) == []
    Q[:, 1] = 0.2 + np.radians(4.0) * np.linspace(0, 1, 20)
    (reason, advice), = joint_motion(robot, Q)
    assert reason == "joint 2 (shoulder_lift) barely moves (4.0° range)" and ">= 90°" in advice


def test_camera_rotation_only_about_the_optical_axis():
    rng = np.random.default_rng(1)
    base = exp_so3(np.array([0.3, -0.2, 0.1]))
    about_z = np.stack([exp_so3(np.array([0, 0, a])) @ base for a in rng.uniform(-1, 1, 15)])
    found = camera_rotation(about_z)
    assert [r.split(" (")[0] for r, _ in found] == ["too little rotation about the camera's x axis",
                                                   "too little rotation about the camera's y axis"]
    general = np.stack([exp_so3(rng.normal(0, 0.3, 3)) @ base for _ in range(15)])
    assert camera_rotation(general) == []


def test_verdict_dict_round_trip():
    v = Verdict(NOT_IDENTIFIABLE, ["joint 1 barely moves"], ["rotate it"], 0.25, 0.5)
    assert Verdict.from_dict(v.to_dict()) == v and v.exit_code == 2 and Verdict(CALIBRATED).exit_code == 0


def test_undetermined_directions_are_named_in_the_robots_terms():
    from fgcal.records.identifiability import Identifiability
    from fgcal.records.result import CalibrationResult
    from fgcal.records.verdict import undetermined, verdict_for

    robot = load_robot(REPO / "configs" / "robots" / "ur5.yaml")
    names = robot.parameter_names()[:36] + [f"T_tool_target.{c}" for c in ("rx_rad", "ry_rad", "rz_rad")]
    d = np.zeros(len(names))
    d[names.index("wrist_3.wz")], d[names.index("T_tool_target.rz_rad")] = 0.8, -0.6   # joint 6 vs the mounting
    ident = Identifiability(len(names), len(names) - 1, np.ones(len(names)), 1.0, 1e-8, d[None], names)
    assert undetermined(ident, robot) == ["joint 6 (wrist_3) with the target placement"]
    res = CalibrationResult("graph", "eye-to-hand", robot, robot, True, "converged", identifiability=ident)
    v = verdict_for(res)
    assert v.status == NOT_IDENTIFIABLE and v.reasons[0] == (
        "the data do not determine 1 parameter combination(s): joint 6 (wrist_3) with the target placement")


def test_a_converged_solve_whose_corners_are_far_off_is_not_calibrated(frozen_wrist):
    """A 'converged' solve in a wrong minimum (residuals ≫ corner noise) must not read as calibrated."""
    from dataclasses import replace

    from fgcal.records.verdict import fit_quality, verdict_for

    problem, res = frozen_wrist
    assert res.converged and fit_quality(res, problem) == []          # the real fit is fine
    r = res.residuals
    wrong = replace(res, residuals=replace(r, du=r.du * 0 + 40.0, dv=r.dv * 0 - 30.0))   # 50 px everywhere
    v = verdict_for(wrong, problem)
    assert v.status == NOT_CONVERGED and not v.ok
    assert any("does not explain the corners: median corner residual 50.0 px" in x for x in v.reasons)


def test_a_staged_fit_that_gives_up_position_accuracy_is_not_calibrated(frozen_wrist):
    """Seen on one-marker rendered sets: the damped staged fit 'converged' to 110-360 mm from a 1-3 mm start."""
    from dataclasses import replace

    from fgcal.records.result import Iteration
    from fgcal.records.verdict import position_regression, verdict_for

    problem, res = frozen_wrist
    def hist(start_mm, end_mm):
        return [Iteration(k, c, "pose residual sum of squares", info={"position_mean_mm": p})
                for k, (c, p) in enumerate([(1.0, start_mm), (0.5, end_mm)])]
    assert position_regression(replace(res, history=hist(2.0, 0.3))) == []        # a normal calibration
    assert position_regression(replace(res, history=hist(0.2, 0.35))) == []       # worse, but by < 0.5 mm
    v = verdict_for(replace(res, history=hist(1.9, 140.0)), problem)
    assert v.status == NOT_CONVERGED
    assert any("worse than its starting model (140.00 mm vs 1.90 mm mean)" in r for r in v.reasons)
