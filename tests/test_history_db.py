"""The history file (fgcal/io/history_db.py): schema and migrations, one writer at a time across processes, kill -9
mid-write, foreign / corrupt / newer files refused and left untouched, robot ids, fingerprints."""

from __future__ import annotations

import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import pytest

from fgcal.io.history_db import (
    APPLICATION_ID,
    MIGRATIONS,
    SCHEMA_VERSION,
    HistoryDB,
    HistoryError,
    dataset_fingerprint,
    default_path,
    parse_robot_id,
)
from tests.conftest import REPO


def _entry(k: int = 0, status: str = "calibrated", date: str = "2026-01-01T00:00:00Z") -> dict:
    return {"date_utc": date, "source": f"result{k}", "method": "graph", "setup": "eye-to-hand",
            "error_model": "dh", "status": status, "record": {"k": k, "parameters": []}}


def test_add_query_in_force_and_files(tmp_path):
    with HistoryDB(tmp_path / "h.sqlite") as db:
        assert db.schema_version == SCHEMA_VERSION
        a = db.add_calibration("cell-1/ur5", _entry(1, date="2026-01-01T00:00:00Z"), {"calibration.yaml": b"x" * 1000})
        b = db.add_calibration("cell-1/ur5", _entry(2, "not converged", "2026-02-01T00:00:00Z"), {})
        c = db.add_calibration("ur10", _entry(3), {})
        assert db.robots() == ["cell-1/ur5", "default/ur10"]
        got = db.calibrations("cell-1/ur5")
        assert [e.id for e in got] == [a, b] and got[0].record == {"k": 1, "parameters": []}
        assert db.in_force("cell-1/ur5").id == a             # the later one is not calibrated
        assert db.files(a) == {"calibration.yaml": b"x" * 1000} and db.files(b) == {}
        chk, refit = db.add_check("cell-1/ur5", a, {"date_utc": "2026-03-01T00:00:00Z", "verdict": "DRIFTED",
                                                    "hypothesis": "camera", "summary": {"n": 8}},
                                  (_entry(4, date="2026-03-01T00:00:00Z"), {"calibration.yaml": b"y"}))
        assert db.in_force("cell-1/ur5").id == refit and db.calibration(refit).parent_id == a
        assert db.calibration(refit).kind == "hand-eye refit"
        assert [(k.id, k.refit_id, k.summary) for k in db.checks("cell-1/ur5")] == [(chk, refit, {"n": 8})]
        with pytest.raises(HistoryError, match="entry 1 is not a calibration of robot ur10"):
            db.add_check("ur10", a, {"date_utc": "x", "verdict": "STILL GOOD", "summary": {}})
        with pytest.raises(HistoryError, match="no robot 'cell-9/x' in the history"):
            db.calibrations("cell-9/x")
        assert c


@pytest.mark.parametrize("bad", ["", "a/b/c", "cell/", "-x", "x y", "a" * 65, "cell/ü"])
def test_robot_ids_are_checked(bad):
    with pytest.raises(HistoryError, match="robot id"):
        parse_robot_id(bad)


def test_robot_ids():
    assert parse_robot_id("ur5") == ("default", "ur5")
    assert parse_robot_id(" cell-3/ur10.a_2 ") == ("cell-3", "ur10.a_2")


def test_default_location(monkeypatch, tmp_path):
    monkeypatch.setenv("FGCAL_HISTORY", str(tmp_path / "mine.sqlite"))
    assert default_path() == tmp_path / "mine.sqlite"
    monkeypatch.delenv("FGCAL_HISTORY")
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert default_path() == tmp_path / "xdg" / "fgcal" / "history.sqlite"


def test_missing_file_is_not_created_for_reading(tmp_path):
    with pytest.raises(HistoryError, match="no history file here"):
        HistoryDB(tmp_path / "none.sqlite", create=False)
    assert not (tmp_path / "none.sqlite").exists()


def test_foreign_corrupt_and_newer_files_are_refused_untouched(tmp_path):
    text = tmp_path / "notes.sqlite"
    text.write_bytes(b"my notes, not a database\n" * 20)
    foreign = tmp_path / "other.sqlite"
    con = sqlite3.connect(foreign)
    con.execute("CREATE TABLE orders (id INTEGER)")
    con.commit()
    con.close()
    newer = tmp_path / "newer.sqlite"
    HistoryDB(newer).close()
    con = sqlite3.connect(newer)
    con.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    con.commit()
    con.close()
    corrupt = tmp_path / "corrupt.sqlite"
    with HistoryDB(corrupt) as db:
        for k in range(30):
            db.add_calibration("r", _entry(k), {"calibration.yaml": bytes(range(256)) * 40})
    data = bytearray(corrupt.read_bytes())
    data[4096:12288] = b"\xff" * 8192                        # garbage over pages after the header
    corrupt.write_bytes(bytes(data))
    for path, message in ((text, "not an SQLite file"), (foreign, "another program"),
                          (newer, "newer fgcal"), (corrupt, "corrupt|integrity")):
        before = path.read_bytes()
        with pytest.raises(HistoryError, match=message):
            HistoryDB(path)
        assert path.read_bytes() == before, path


def test_an_older_schema_migrates_and_keeps_its_rows(tmp_path):
    path = tmp_path / "v1.sqlite"
    con = sqlite3.connect(path, isolation_level=None)   # a file as the first release wrote it: schema 1 only
    con.execute(f"PRAGMA application_id = {APPLICATION_ID}")
    version, sql = MIGRATIONS[0]
    for statement in filter(None, (s.strip() for s in sql.split(";"))):
        con.execute(statement)
    con.execute(f"PRAGMA user_version = {version}")
    con.execute("INSERT INTO robots (cell, name, created_utc) VALUES ('c', 'r', '2025-01-01T00:00:00Z')")
    con.execute("INSERT INTO calibrations (robot_id, added_utc, date_utc, source, method, setup, status, record) "
                "VALUES (1, '2025-01-01T00:00:00Z', '2025-01-01T00:00:00Z', 'old', 'graph', 'eye-to-hand', "
                "'calibrated', '{\"old\": true}')")
    con.close()
    with HistoryDB(path) as db:
        assert db.schema_version == SCHEMA_VERSION
        (old,) = db.calibrations("c/r")
        assert old.record == {"old": True} and old.kind == "calibration" and not old.has_files
        new = db.add_calibration("c/r", _entry(1, date="2026-01-01T00:00:00Z"), {"robot.yaml": b"r"})
        assert db.in_force("c/r").id == new
        db.add_check("c/r", old.id, {"date_utc": "2026-02-01T00:00:00Z", "verdict": "STILL GOOD", "summary": {}})


_WRITER = textwrap.dedent("""
    import random, sys
    sys.path.insert(0, {repo!r})
    from fgcal.io.history_db import HistoryDB
    path, tag, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    blob = random.Random(0).randbytes(20000)         # incompressible: the file grows by ~20 kB per add
    with HistoryDB(path, busy_timeout_s=60) as db:
        for k in range(n):
            db.add_calibration("cell/r", {{"date_utc": "2026-01-01T00:00:00Z", "source": f"{{tag}}-{{k}}",
                                          "method": "graph", "setup": "eye-to-hand", "status": "calibrated",
                                          "record": {{"k": k}}}}, {{"calibration.yaml": blob}})
""")


def test_two_processes_adding_at_once_keep_both(tmp_path):
    path = tmp_path / "h.sqlite"
    script = tmp_path / "writer.py"
    script.write_text(_WRITER.format(repo=str(REPO)))
    procs = [subprocess.Popen([sys.executable, str(script), str(path), tag, "20"], stderr=subprocess.PIPE)
             for tag in ("a", "b")]
    for p in procs:
        assert p.wait(timeout=120) == 0, p.stderr.read().decode()
    with HistoryDB(path) as db:
        sources = sorted(e.source for e in db.calibrations("cell/r"))
    assert sources == sorted([f"a-{k}" for k in range(20)] + [f"b-{k}" for k in range(20)])


_KILLED = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {repo!r})
    from fgcal.io.history_db import HistoryDB
    db = HistoryDB(sys.argv[1])
    with db._writing() as con:             # one add, stopped between its statements
        rid = db._robot_key(con, "cell/r", create=True)
        db._insert_calibration(con, "cell/r", {{"date_utc": "2026-01-02T00:00:00Z", "source": "half",
                                               "method": "graph", "setup": "eye-to-hand", "status": "calibrated",
                                               "record": {{}}}}, {{"calibration.yaml": b"y" * 50000}})
        print("inside", flush=True)
        time.sleep(60)
""")


def test_kill_during_an_add_leaves_a_valid_file_without_the_half_entry(tmp_path):
    path = tmp_path / "h.sqlite"
    with HistoryDB(path) as db:
        kept = db.add_calibration("cell/r", _entry(1), {"calibration.yaml": b"z"})
    script = tmp_path / "killed.py"
    script.write_text(_KILLED.format(repo=str(REPO)))
    p = subprocess.Popen([sys.executable, str(script), str(path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert p.stdout.readline().strip() == b"inside", p.stderr.read().decode()
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    with HistoryDB(path) as db:                   # opens (integrity check passes) and writes again
        assert [e.id for e in db.calibrations("cell/r")] == [kept]
        db.add_calibration("cell/r", _entry(2), {})
        assert len(db.calibrations("cell/r")) == 2


def test_kill_at_a_random_moment_of_many_adds_leaves_a_valid_file(tmp_path):
    path = tmp_path / "h.sqlite"
    script = tmp_path / "writer.py"
    script.write_text(_WRITER.format(repo=str(REPO)))
    p = subprocess.Popen([sys.executable, str(script), str(path), "k", "100000"], stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (path.exists() and path.stat().st_size > 200_000):
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    import random

    blob = random.Random(0).randbytes(20000)
    with HistoryDB(path) as db:
        entries = db.calibrations("cell/r")
        assert entries and all(db.files(e.id) == {"calibration.yaml": blob} for e in entries)


def test_dataset_fingerprint_hashes_the_files_not_the_cache(tmp_path):
    a = tmp_path / "a"
    (a / "images").mkdir(parents=True)
    (a / "dataset.yaml").write_text("format: fgcal-dataset/1\n")
    (a / "images" / "0.png").write_bytes(b"\x89PNG...")
    fp = dataset_fingerprint(a)
    (a / ".fgcal-cache").mkdir()
    (a / ".fgcal-cache" / "detections.npz").write_bytes(b"cache")
    assert dataset_fingerprint(a) == fp and fp.startswith("sha256:")
    (a / "images" / "0.png").write_bytes(b"\x89PNG..!")
    assert dataset_fingerprint(a) != fp
    with pytest.raises(HistoryError, match="dataset folder not found"):
        dataset_fingerprint(tmp_path / "nope")
