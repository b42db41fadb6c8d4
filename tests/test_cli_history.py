"""CLI of the calibration history and the drift check: simulate -> solve --history -> plan --check -> simulate the
check poses -> check -> history list / show / report; bad inputs are one line with exit 1."""

from __future__ import annotations

import sqlite3

import pytest

from fgcal.cli.main import main
from tests.conftest import REPO

CONFIG = str(REPO / "configs" / "sim" / "paper_ur5_ram.yaml")


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """A calibrated corner-level cell in a fresh history: (tmp folder, history file)."""
    tmp = tmp_path_factory.mktemp("history")
    db = tmp / "h.sqlite"
    assert main(["simulate", CONFIG, "--out", str(tmp / "cal"), "--mode", "corners", "--n-calibration", "25",
                 "--n-validation", "5", "-q"]) == 0
    assert main(["solve", str(tmp / "cal"), "--out", str(tmp / "res"), "--history", "cell-1/ur5", "--db", str(db),
                 "-q"]) == 0
    return tmp, db


def test_solve_adds_to_the_history_and_list_show_it(cell, capsys):
    tmp, db = cell
    capsys.readouterr()
    assert main(["history", "list", "--db", str(db)]) == 0
    assert "cell-1/ur5: 1 calibration(s), 0 check(s); in force: entry 1" in capsys.readouterr().out
    assert main(["history", "show", "cell-1/ur5", "--db", str(db)]) == 0
    out = capsys.readouterr().out
    assert "entry 1 (calibration, in force)" in out and "T_base_cam: xyz" in out and "sha256:" in out
    assert main(["history", "add", str(tmp / "res"), "--robot", "cell-1/ur5", "--db", str(db),
                 "--date", "2020-01-01"]) == 0
    assert "added entry 2" in capsys.readouterr().out
    assert main(["history", "list", "cell-1/ur5", "--db", str(db)]) == 0
    out = capsys.readouterr().out
    assert "#2   2020-01-01T00:00:00Z" in out and "* #1" in out       # the older date is not in force


def test_plan_check_simulate_check_and_report(cell, capsys, quick_figures):
    tmp, db = cell
    plan = tmp / "plan"
    assert main(["plan", "--check", "cell-1/ur5", "--db", str(db), "-n", "6", "--candidates", "150", "--min-markers",
                 "3", "--out", str(plan)]) == 0
    assert "planned 6 check poses" in capsys.readouterr().out
    assert (plan / "poses.csv").is_file() and (plan / "check_plan.yaml").is_file()
    import fgcal
    from fgcal.plan import read_poses_csv

    Q_cal = fgcal.load_dataset(tmp / "cal").samples.joints           # planned inside the calibrated region
    Q = read_poses_csv(plan / "poses.csv", 6)
    assert (Q >= Q_cal.min(axis=0) - 1e-9).all() and (Q <= Q_cal.max(axis=0) + 1e-9).all()
    # the same simulated cell (config + seed: same truth), at the planned poses: nothing changed
    assert main(["simulate", CONFIG, "--out", str(tmp / "chk"), "--mode", "corners", "--poses",
                 str(plan / "poses.csv"), "--n-validation", "1", "-q"]) == 0
    rc = main(["check", "cell-1/ur5", str(tmp / "chk"), "--db", str(db), "--tolerance-mm", "5",
               "--out", str(tmp / "check.yaml"), "-v"])
    out = capsys.readouterr().out
    assert rc == 0 and out.startswith("STILL GOOD"), out
    assert "recorded as check 1" in out and "false-alarm rate 1 %" in out
    assert "verdict: STILL GOOD" in (tmp / "check.yaml").read_text()
    assert main(["history", "report", "cell-1/ur5", "--db", str(db), "--out", str(tmp / "rep")]) == 0
    html = (tmp / "rep" / "report.html").read_text()
    assert "Calibration history: cell-1/ur5" in html and "STILL GOOD" in html and "data:image/png;base64" in html
    assert (tmp / "rep" / "data" / "parameters.csv").is_file()
    assert main(["history", "report", "cell-1/ur5", "--db", str(db), "--out", str(tmp / "rep")]) == 1
    assert "exists" in capsys.readouterr().err


def test_bad_history_inputs_are_one_line(cell, tmp_path, capsys):
    tmp, db = cell
    foreign = tmp_path / "other.sqlite"
    con = sqlite3.connect(foreign)
    con.execute("CREATE TABLE t (x)")
    con.commit()
    con.close()
    cases = [
        (["history", "list", "--db", str(tmp_path / "none.sqlite")], "no history file here"),
        (["history", "show", "cell-9/x", "--db", str(db)], "no robot 'cell-9/x'"),
        (["history", "add", str(tmp / "res"), "--robot", "bad id", "--db", str(db)], "robot id 'bad id'"),
        (["history", "list", "--db", str(foreign)], "not an fgcal history database"),
        (["history", "add", str(tmp / "res"), "--robot", "r", "--db", str(db), "--date", "yesterday"], "ISO 8601"),
        (["check", "cell-1/ur5", str(tmp_path / "nope"), "--db", str(db)], "nope"),
        (["solve", str(tmp / "cal"), "--out", str(tmp_path / "r"), "--db", str(db)], "--db applies only with"),
        (["plan", "--check", "cell-1/ur5", "--db", str(db), "--target-mm", "1", "--out", str(tmp_path / "p")],
         "--check plans -n N"),
    ]
    for argv, message in cases:
        assert main(argv) == 1, argv
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (argv, err)
    assert foreign.read_bytes()[:16] == b"SQLite format 3\x00"
