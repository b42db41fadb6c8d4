"""Safe outputs (fgcal.io.atomic and the CLI's write paths, docs/reliability.md "Outputs"): symbolic links
refused, FIFOs and devices written through, '-' for stdin / stdout, the umask's mode for every file, folders
renamed into place whole (also after kill -9), concurrent writers that fail instead of replacing each other,
and full / read-only file systems as one line naming the path."""

from __future__ import annotations

import errno
import io
import os
import stat
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from fgcal.cli.main import main
from fgcal.io.atomic import OutputError, atomic_write_text, output_kind, writing_folder

REPO = Path(__file__).resolve().parents[1]
UR10 = REPO / "configs" / "robots" / "ur10.yaml"


def _one_line(text: str, *needles: str) -> None:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, text
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.fixture(scope="module")
def result_dir(tmp_path_factory):
    """A saved UR10 result (a perturbed robot), enough for compensate and export."""
    from fgcal.io.robot_file import load_robot
    from fgcal.records.result import CalibrationResult
    from fgcal.sim.robots import perturb_robot

    nominal = load_robot(UR10)
    robot = perturb_robot(nominal, np.random.default_rng(1), sigma_home_rad=1e-3, sigma_home_m=1e-3)
    folder = tmp_path_factory.mktemp("res") / "result"
    CalibrationResult(method="staged", setup="eye-to-hand", robot=robot, robot_nominal=nominal, converged=True,
                      status="converged").save(folder)
    return folder


@pytest.fixture
def joints_csv(tmp_path) -> Path:
    path = tmp_path / "cmds.csv"
    path.write_text("q1,q2,q3,q4,q5,q6\n0.1,-1.2,1.3,-0.5,1.4,0.2\n0.3,-1.0,1.1,-0.7,1.2,-0.4\n")
    return path


# ---- files: links, FIFOs, devices, '-' -----------------------------------------------------------------

def test_a_symlink_is_refused_and_left_as_it_was(tmp_path):
    target = tmp_path / "mine.txt"
    target.write_text("mine")
    link = tmp_path / "link.txt"
    link.symlink_to(target)
    with pytest.raises(OutputError, match=r"link.txt is a symbolic link \(to .*mine.txt\).*--follow-symlinks"):
        atomic_write_text(link, "new")
    assert link.is_symlink() and target.read_text() == "mine"
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "nowhere")
    with pytest.raises(OutputError, match="symbolic link"):
        atomic_write_text(dangling, "new")
    assert dangling.is_symlink() and not (tmp_path / "nowhere").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling", "link.txt", "mine.txt"]   # no temp left


def test_a_fifo_and_a_device_are_written_through(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    atomic_write_text(fifo, "a,b\n1,2\n")
    reader.join(20)
    assert got == [b"a,b\n1,2\n"] and stat.S_ISFIFO(os.lstat(fifo).st_mode)
    null = tmp_path / "null"                      # a link to a device, as /dev/stdout is: written through
    null.symlink_to("/dev/null")
    assert output_kind(null) == "stream"
    atomic_write_text(null, "x")
    assert null.is_symlink() and stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_cli_compensate_link_fifo_and_stdio(tmp_path, result_dir, joints_csv, capfd, monkeypatch):
    target = tmp_path / "old.csv"
    target.write_text("keep")
    link = tmp_path / "out.csv"
    link.symlink_to(target)
    args = ["compensate", str(result_dir), "--joints", str(joints_csv), "--out", str(link)]
    assert main(args) == 1
    _one_line(capfd.readouterr().err, "out.csv is a symbolic link", "--follow-symlinks")
    assert target.read_text() == "keep"
    assert main([*args, "--force"]) == 1                       # --force replaces files, never links
    assert target.read_text() == "keep"
    assert main([*args, "--force", "--follow-symlinks", "-q"]) == 0
    assert link.is_symlink() and target.read_text().startswith("row,status,")

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()))
    reader.start()
    assert main(["compensate", str(result_dir), "--joints", str(joints_csv), "--out", str(fifo), "-q"]) == 0
    reader.join(20)
    assert got and got[0].startswith("row,status,") and stat.S_ISFIFO(os.lstat(fifo).st_mode)

    capfd.readouterr()
    monkeypatch.setattr(sys, "stdin", io.StringIO(joints_csv.read_text()))
    assert main(["compensate", str(result_dir), "--joints", "-", "--out", "-"]) == 0
    out, err = capfd.readouterr()
    rows = out.strip().splitlines()
    assert rows[0].startswith("row,status,") and len(rows) == 3      # only the CSV on stdout
    assert "2 rows" in err and "wrote -" in err                       # the summary on stderr


def test_cli_export_single_format_to_stdout(result_dir, capfd):
    assert main(["export", str(result_dir), "--format", "urdf", "--out", "-"]) == 0
    out, err = capfd.readouterr()
    assert "<robot" in out and "wrote -" not in out and "wrote -" in err


def test_a_symlink_as_output_folder_is_refused(tmp_path, result_dir, capsys):
    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "deploy"
    link.symlink_to(real)
    assert main(["export", str(result_dir), "--format", "all", "--out", str(link), "--force"]) == 1
    _one_line(capsys.readouterr().err, "deploy is a symbolic link")
    with pytest.raises(OutputError, match="symbolic link"):
        with writing_folder(link):
            pass
    assert link.is_symlink() and not any(real.iterdir()) and sorted(p.name for p in tmp_path.iterdir()) == \
        ["deploy", "real"]


# ---- modes, exclusive creation -------------------------------------------------------------------------

def test_exports_and_results_get_the_umask_mode(tmp_path, result_dir):
    old = os.umask(0o027)
    try:
        assert main(["export", str(result_dir), "--format", "all", "--out", str(tmp_path / "deploy"), "-q"]) == 0
        assert main(["export", str(result_dir), "--format", "urdf", "--out", str(tmp_path / "r.urdf"), "-q"]) == 0
    finally:
        os.umask(old)
    files = [tmp_path / "r.urdf", *sorted((tmp_path / "deploy").iterdir())]
    assert {"robot.urdf", "result.json", "export_report.yaml"} <= {p.name for p in files}
    assert {oct(p.stat().st_mode & 0o777) for p in files} == {oct(0o640)}
    assert (tmp_path / "deploy").stat().st_mode & 0o777 == 0o750


def test_a_file_created_meanwhile_is_not_replaced(tmp_path, monkeypatch):
    path = tmp_path / "x.csv"
    real_fsync = os.fsync

    def other_writer_first(fd):                   # another process creates the file between check and rename
        if not path.exists():
            path.write_text("theirs")
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", other_writer_first)
    with pytest.raises(OutputError, match="created by another process"):
        atomic_write_text(path, "ours", replace=False)
    assert path.read_text() == "theirs" and sorted(p.name for p in tmp_path.iterdir()) == ["x.csv"]


def test_concurrent_folder_writers_do_not_replace_each_other(tmp_path):
    out = tmp_path / "result"
    with pytest.raises(OutputError, match="written by another process"):
        with writing_folder(out, replace=False) as first:
            (first / "calibration.yaml").write_text("first")
            with writing_folder(out, replace=False) as second:   # finishes while the first still writes
                (second / "calibration.yaml").write_text("second")
    assert (out / "calibration.yaml").read_text() == "second"
    assert [p.name for p in tmp_path.iterdir()] == ["result"]


def test_two_concurrent_solves_to_one_out(tmp_path):
    """Two `fgcal solve --out X` (no --force) at once: exactly one writes X, the other exits 1 with one line."""
    ds = tmp_path / "ds"
    assert main(["simulate", str(REPO / "configs" / "sim" / "paper_ur5_ram.yaml"), "--out", str(ds), "--mode",
                 "corners", "--n-calibration", "10", "--n-validation", "3", "-q"]) == 0
    cmd = [sys.executable, "-m", "fgcal", "solve", str(ds), "--method", "staged", "--out", str(tmp_path / "r"), "-q"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
             for _ in range(2)]
    outs = [p.communicate(timeout=240) for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 1], outs
    err = next(e for p, (_, e) in zip(procs, outs, strict=True) if p.returncode == 1)
    _one_line(err, str(tmp_path / "r"))
    assert "exists" in err or "another process" in err
    assert (tmp_path / "r" / "calibration.yaml").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "r"]


# ---- export --format all: whole or nothing -------------------------------------------------------------

_KILL_DURING_EXPORT = """
import os, signal, sys
import fgcal.io.export.urdf_writer as urdf
real = urdf.write_urdf
def write_then_die(*a, **k):
    real(*a, **k)                         # result.json and robot.urdf are written by now
    os.kill(os.getpid(), signal.SIGKILL)
urdf.write_urdf = write_then_die
from fgcal.cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def test_kill_during_export_all_leaves_nothing(tmp_path, result_dir):
    out = tmp_path / "deploy"
    proc = subprocess.run([sys.executable, "-c", _KILL_DURING_EXPORT, "export", str(result_dir), "--format", "all",
                           "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == -9, proc.stderr
    assert not out.exists()                                      # no half-written deploy/
    left = [p.name for p in tmp_path.iterdir()]
    assert len(left) == 1 and left[0].startswith(".deploy.tmp-")   # only the killed run's hidden temp folder
    assert main(["export", str(result_dir), "--format", "all", "--out", str(out), "-q"]) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["deploy"]    # the next run removed it
    assert (out / "export_report.yaml").is_file() and (out / "robot.urdf").is_file()


def test_export_all_force_replaces_only_an_export_folder(tmp_path, result_dir, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("my notes")
    assert main(["export", str(result_dir), "--format", "all", "--out", str(mine), "--force"]) == 1
    _one_line(capsys.readouterr().err, "a folder fgcal did not write")
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]
    out = tmp_path / "deploy"
    assert main(["export", str(result_dir), "--format", "all", "--out", str(out), "-q"]) == 0
    assert main(["export", str(result_dir), "--format", "all", "--out", str(out), "-q"]) == 1
    assert main(["export", str(result_dir), "--format", "all", "--out", str(out), "--force", "-q"]) == 0
    report = (out / "export_report.yaml").read_text()
    assert str(out / "robot.urdf") in report                             # final paths, not the temp folder's
    assert not [p.name for p in out.iterdir() if ".tmp-" in p.read_text(errors="replace")]


# ---- full and read-only file systems ---------------------------------------------------------------------

@pytest.fixture
def small_tmpfs(tmp_path):
    """A 64 KiB tmpfs under tmp_path (root on Linux); skipped where mounting is not allowed."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                                           capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root and CAP_SYS_ADMIN)")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=True)


def _fill(folder: Path) -> None:
    try:
        with open(folder / "filler", "wb") as fh:
            fh.write(b"\0" * (1 << 20))
    except OSError as exc:
        assert exc.errno == errno.ENOSPC


def test_full_disk_is_one_line_naming_the_path(small_tmpfs, result_dir, joints_csv, capsys):
    _fill(small_tmpfs)
    before = sorted(p.name for p in small_tmpfs.iterdir())
    out = small_tmpfs / "deploy"
    assert main(["export", str(result_dir), "--format", "all", "--out", str(out)]) == 1
    _one_line(capsys.readouterr().err, f"cannot write {out}/", "No space left on device")
    csv_out = small_tmpfs / "c.csv"
    assert main(["compensate", str(result_dir), "--joints", str(joints_csv), "--out", str(csv_out)]) == 1
    _one_line(capsys.readouterr().err, f"cannot write {csv_out}", "No space left on device")
    assert main(["export", str(result_dir), "--format", "urdf", "--out", str(small_tmpfs / "r.urdf")]) == 1
    _one_line(capsys.readouterr().err, "r.urdf", "No space left on device")
    from fgcal.records.result import load_result

    with pytest.raises(OutputError, match=f"cannot write {small_tmpfs / 'r'}/robot.yaml: No space left on device"):
        load_result(result_dir).save(small_tmpfs / "r")               # what fgcal solve --out does at the end
    assert sorted(p.name for p in small_tmpfs.iterdir()) == before     # no temp file or folder left


def test_read_only_file_system_is_one_line(small_tmpfs, result_dir, joints_csv, capsys):
    subprocess.run(["mount", "-o", "remount,ro", str(small_tmpfs)], check=True)
    out = small_tmpfs / "deploy"
    assert main(["export", str(result_dir), "--format", "all", "--out", str(out)]) == 1
    _one_line(capsys.readouterr().err, str(out), "read-only file system")
    assert main(["compensate", str(result_dir), "--joints", str(joints_csv), "--out", str(small_tmpfs / "c")]) == 1
    _one_line(capsys.readouterr().err, "read-only file system")
    assert main(["solve", str(result_dir), "--out", str(small_tmpfs / "r")]) == 1   # checked before loading
    _one_line(capsys.readouterr().err, "read-only file system")
    with pytest.raises(OutputError, match="Read-only file system"):       # the writer itself, past the check
        atomic_write_text(small_tmpfs / "x.txt", "x")


def test_permission_denied_is_one_line(tmp_path, monkeypatch):
    """Root ignores permission bits, so the errno is simulated where the writer creates its temp file."""
    import tempfile

    def denied(*_a, **_k):
        raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path))

    monkeypatch.setattr(tempfile, "mkstemp", denied)
    monkeypatch.setattr(tempfile, "mkdtemp", denied)
    with pytest.raises(OutputError, match=r"^cannot write .*a.txt: Permission denied$"):
        atomic_write_text(tmp_path / "a.txt", "x")
    with pytest.raises(OutputError, match=r"^cannot write .*folder: Permission denied$"):
        with writing_folder(tmp_path / "folder"):
            pass
