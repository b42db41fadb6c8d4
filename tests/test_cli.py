"""CLI smoke tests: help, the paper-sim default job, robot inspection, exit codes and one-line errors."""

import json
import subprocess
import sys

import pytest

from fgcal.cli.main import main


def test_help_lists_subcommands(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "paper-sim" in out and "robot" in out and "Exit codes" in out


def test_paper_sim_prints_the_table(capsys, tmp_path):
    out_json = tmp_path / "paper.json"
    assert main(["paper-sim", "--json", str(out_json)]) == 0
    out = capsys.readouterr().out
    assert "nominal" in out and "ξ6" in out and "T1 actual" in out and "rank 42/42" in out
    data = json.loads(out_json.read_text())
    assert data["status"] == "converged"
    assert data["history"][-1]["validation"]["position_mean_mm"] < 1e-6


def test_paper_sim_bad_flag_value(capsys):
    assert main(["paper-sim", "--n-calibration", "0"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--n-calibration must be >= 1" in err


def test_paper_sim_too_few_poses_is_a_solve_failure(capsys):
    assert main(["paper-sim", "--n-calibration", "3"]) == 2
    assert "need at least 7 poses" in capsys.readouterr().err


def test_paper_sim_iteration_limit_exit_code(capsys):
    assert main(["paper-sim", "--max-iterations", "1", "-q"]) == 2


def test_robot_command(capsys, tmp_path, repo):
    src = repo / "configs" / "robots" / "ur5.yaml"
    out = tmp_path / "ur5_poe.yaml"
    assert main(["robot", str(src), "--out", str(out)]) == 0
    assert "shoulder_pan" in capsys.readouterr().out and out.exists()
    assert main(["robot", str(src), "--out", str(out)]) == 1
    assert "pass --force" in capsys.readouterr().err
    assert main(["robot", str(src), "--out", str(out), "--force", "-q"]) == 0
    assert main(["robot", str(tmp_path / "missing.yaml")]) == 1
    assert "missing.yaml: file not found" in capsys.readouterr().err


def test_console_script_runs():
    proc = subprocess.run([sys.executable, "-m", "fgcal.cli.main", "paper-sim", "-q"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "status: converged" in proc.stdout


def test_the_cli_runs_with_one_blas_thread_unless_told_otherwise(monkeypatch):
    import contextlib

    from threadpoolctl import threadpool_info

    from fgcal.cli.main import BLAS_THREAD_VARIABLES, _blas_threads
    from fgcal.errors import InputError

    for v in (*BLAS_THREAD_VARIABLES, "FGCAL_BLAS_THREADS"):
        monkeypatch.delenv(v, raising=False)
    with _blas_threads():
        assert all(p["num_threads"] == 1 for p in threadpool_info() if p["user_api"] == "blas")
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")           # the user's own setting is left alone
    assert isinstance(_blas_threads(), contextlib.nullcontext)
    monkeypatch.setenv("FGCAL_BLAS_THREADS", "2")
    assert not isinstance(_blas_threads(), contextlib.nullcontext)
    monkeypatch.setenv("FGCAL_BLAS_THREADS", "many")
    with pytest.raises(InputError, match="FGCAL_BLAS_THREADS: expected a positive integer, got 'many'"):
        _blas_threads()


def test_progress_is_log_lines_when_stderr_is_not_a_terminal(capsys, monkeypatch):
    """No terminal (CI, a pipe): plain lines, the first after FIRST_LINE_S, then at most one per LINE_INTERVAL_S,
    and the last one of a logged stage; a short stage prints nothing; --quiet prints nothing."""
    from fgcal.cli import progress

    clock = iter([0.0, 1.0, 2.5, 3.0, 8.0, 9.0, 0.0, 0.5])
    monkeypatch.setattr(progress.time, "perf_counter", lambda: next(clock))
    bar = progress.StageProgress(True)
    bar.tty = False
    for done in range(1, 7):
        bar("detect", done, 6)
    lines = capsys.readouterr().err.splitlines()
    assert lines == ["fgcal: detect 3/6 (50 %), 2.5 s", "fgcal: detect 5/6 (83 %), 8.0 s",
                     "fgcal: detect 6/6 (100 %), 9.0 s"]
    bar("render", 1, 2)
    bar("render", 2, 2)              # a stage shorter than FIRST_LINE_S: silent
    assert capsys.readouterr().err == ""
    quiet = progress.StageProgress(False)
    quiet("detect", 1, 1)
    assert capsys.readouterr().err == ""
