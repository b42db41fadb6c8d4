"""Usage errors are bad input like any other: one line on stderr, exit 1 (issue 24); --help is unchanged; the
exit-code table is stated once; `fgcal target` works with each type's own defaults (issue 20 item 7)."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from fgcal.cli.main import EXIT_CODES, main


@pytest.mark.parametrize("argv, needle", [
    (["solve", "DS", "--method", "magic"], "argument --method: invalid choice: 'magic'"),
    (["solve"], "the following arguments are required: dataset"),
    (["export", "R", "--format", "all"], "the following arguments are required: --out"),
    (["compensate", "R", "--out", "x.csv", "--joints", "a", "--poses", "b"], "not allowed with argument"),
    (["paper-sim", "--seed", "one"], "argument --seed: invalid int value: 'one'"),
    (["no-such-command"], "invalid choice: 'no-such-command'"),
    ([], "the following arguments are required: COMMAND"),
    (["solve", "DS", "--out", "R", "--no-such-flag"], "unrecognized arguments: --no-such-flag"),
])
def test_usage_errors_are_one_line_and_exit_1(argv, needle, capsys):
    assert main(argv) == 1
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and lines[0].startswith("fgcal: usage error: "), captured.err
    assert "--help'" in lines[0] and captured.out == ""


def test_usage_error_exit_code_of_the_process():
    proc = subprocess.run([sys.executable, "-m", "fgcal", "solve", "--method", "magic"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 1 and len(proc.stderr.strip().splitlines()) == 1 and "usage:" not in proc.stderr


def test_help_is_unchanged_and_states_the_exit_codes(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["solve", "--help"])
    assert exc.value.code == 0 and "usage: fgcal solve" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert exc.value.code == 0 and EXIT_CODES in out
    for code in ("0 success", "1 bad input", "2 solve failed", "130 interrupted"):
        assert code in EXIT_CODES


@pytest.mark.parametrize("kind, expected", [
    ("charuco", {"type": "charuco", "squares_x": 7, "squares_y": 5, "square_length": 0.04, "marker_length": 0.03}),
    ("chessboard", {"type": "chessboard", "squares_x": 9, "squares_y": 6, "square_length": 0.04}),
    ("aruco-grid", {"type": "aruco-grid"}),
    ("cube", {"type": "marker-map"}),
])
def test_target_works_with_its_own_defaults(kind, expected, tmp_path):
    out = tmp_path / kind
    assert main(["target", kind, "--out", str(out), "-q"]) == 0
    target = yaml.safe_load((out / "target.yaml").read_text())["target"]
    assert {k: target.get(k) for k in expected} == expected
    assert any(p.suffix == ".png" for p in out.iterdir())


def test_target_options_still_override_the_defaults(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["target", "charuco", "--out", str(out), "--squares", "5", "4", "--square-length", "0.05",
                 "--marker-length", "0.04", "-q"]) == 0
    target = yaml.safe_load((out / "target.yaml").read_text())["target"]
    assert (target["squares_x"], target["squares_y"], target["square_length"], target["marker_length"]) == \
        (5, 4, 0.05, 0.04)
    assert main(["target", "charuco", "--out", str(tmp_path / "bad"), "--marker-length", "0.05", "-q"]) == 1
    assert "smaller than square_length" in capsys.readouterr().err
