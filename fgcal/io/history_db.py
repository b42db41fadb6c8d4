"""The calibration history of a robot: an SQLite file (stdlib ``sqlite3``) holding every calibration and check.

One file holds the history of any number of robots, each named by a cell and a robot id (``cell-3/ur10-a``; a
bare ``ur10-a`` is in cell ``default``). Per calibration it stores what a person asks about later (date,
dataset fingerprint, method, error model, verdict, parameters with 1σ, hand-eye, intrinsics, held-out figures:
a JSON record) and the result folder's files themselves (compressed), so a check can run against it after the
folder is gone; per check its verdict, the hypothesis that explained it and its numbers.

Safety (docs/history.md):

* **versioned schema** (``PRAGMA user_version``) with forward migrations, applied in one transaction when an
  older file is opened; a file of a newer schema is refused, never rewritten;
* **WAL journal** and **one writer at a time**: every write is ``BEGIN IMMEDIATE`` with a busy timeout, so two
  processes adding at once both succeed, one after the other;
* **atomic**: a write is one transaction; a process killed mid-write (``kill -9``) leaves the file as it was
  before that transaction (SQLite's journal), never half a record;
* **foreign or corrupt files** (not SQLite, another program's database, a failed integrity check) are a one-line
  :class:`HistoryError` and are left exactly as they are.
"""

from __future__ import annotations

import json
import os
import re
import sqlite3
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fgcal.errors import FgcalError

#: ``PRAGMA application_id`` of an fgcal history file ("FGCH")
APPLICATION_ID = 0x46474348
#: the current schema version (``PRAGMA user_version``); :data:`MIGRATIONS` leads from 0 to it
SCHEMA_VERSION = 2
#: environment variable naming the default history file
ENV_VAR = "FGCAL_HISTORY"
#: how long a writer waits for another one to finish [s]
BUSY_TIMEOUT_S = 30.0
#: kinds of calibration entries
KINDS = ("calibration", "hand-eye refit")

_SQLITE_MAGIC = b"SQLite format 3\x00"
_ID_PART = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")

#: schema migrations: (version reached, SQL run inside the migrating transaction). Never edit a released one:
#: add the next version instead (an old file must migrate through every step).
MIGRATIONS: tuple[tuple[int, str], ...] = (
    (1, """
        CREATE TABLE robots (
            id INTEGER PRIMARY KEY,
            cell TEXT NOT NULL,
            name TEXT NOT NULL,
            created_utc TEXT NOT NULL,
            UNIQUE (cell, name));
        CREATE TABLE calibrations (
            id INTEGER PRIMARY KEY,
            robot_id INTEGER NOT NULL REFERENCES robots(id),
            added_utc TEXT NOT NULL,
            date_utc TEXT NOT NULL,
            source TEXT NOT NULL,
            dataset TEXT,
            dataset_fingerprint TEXT,
            method TEXT NOT NULL,
            setup TEXT NOT NULL,
            error_model TEXT,
            status TEXT NOT NULL,
            record TEXT NOT NULL);
        CREATE INDEX calibrations_by_robot ON calibrations (robot_id, date_utc);
    """),
    (2, """
        ALTER TABLE calibrations ADD COLUMN kind TEXT NOT NULL DEFAULT 'calibration';
        ALTER TABLE calibrations ADD COLUMN parent_id INTEGER REFERENCES calibrations(id);
        CREATE TABLE result_files (
            calibration_id INTEGER NOT NULL REFERENCES calibrations(id),
            name TEXT NOT NULL,
            data BLOB NOT NULL,
            PRIMARY KEY (calibration_id, name));
        CREATE TABLE checks (
            id INTEGER PRIMARY KEY,
            robot_id INTEGER NOT NULL REFERENCES robots(id),
            calibration_id INTEGER NOT NULL REFERENCES calibrations(id),
            added_utc TEXT NOT NULL,
            date_utc TEXT NOT NULL,
            dataset TEXT,
            dataset_fingerprint TEXT,
            verdict TEXT NOT NULL,
            hypothesis TEXT,
            summary TEXT NOT NULL,
            refit_id INTEGER REFERENCES calibrations(id));
        CREATE INDEX checks_by_robot ON checks (robot_id, date_utc);
    """),
)


class HistoryError(FgcalError):
    """A history file is missing, foreign, corrupt, of a newer schema, or a robot id / entry is unknown."""


def default_path() -> Path:
    """The history file used without ``--db``: ``$FGCAL_HISTORY``, else ``$XDG_DATA_HOME/fgcal/history.sqlite``
    (``~/.local/share/fgcal/history.sqlite`` when XDG_DATA_HOME is unset)."""
    env = os.environ.get(ENV_VAR, "").strip()
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_DATA_HOME", "").strip() or str(Path.home() / ".local" / "share")
    return Path(base) / "fgcal" / "history.sqlite"


def parse_robot_id(text: str) -> tuple[str, str]:
    """``"cell/robot"`` -> (cell, robot); ``"robot"`` -> ("default", robot). Each part: letters, digits, ``.``,
    ``_``, ``-`` (1-64 characters, starting with a letter or digit)."""
    parts = str(text).strip().split("/")
    if len(parts) == 1:
        parts = ["default", parts[0]]
    if len(parts) != 2 or not all(_ID_PART.fullmatch(p) for p in parts):
        raise HistoryError(f"robot id {text!r}: expected CELL/ROBOT or ROBOT, each 1-64 letters, digits, '.', '_' "
                           "or '-' (starting with a letter or digit)")
    return parts[0], parts[1]


def robot_label(cell: str, name: str) -> str:
    return f"{cell}/{name}"


@dataclass(frozen=True)
class CalibrationEntry:
    """One calibration in the history (what :meth:`HistoryDB.calibrations` returns).

    Attributes:
        id: entry number (unique in the file); robot: ``cell/robot``; kind: ``"calibration"`` or
        ``"hand-eye refit"`` (a check's refit, ``parent_id`` the entry it refitted); date_utc: when the
        calibration was made (ISO 8601); added_utc: when it was added; source: the result folder it came from;
        dataset, dataset_fingerprint: the calibration dataset and the hash of its files (None if unknown);
        method, setup, error_model, status (the verdict: calibrated / not converged / ...);
        record: the JSON record (parameters, hand-eye, intrinsics, held-out figures; docs/history.md).
        has_files: the result folder's files are stored (entries migrated from schema 1 have none).
    """

    id: int
    robot: str
    kind: str
    parent_id: int | None
    date_utc: str
    added_utc: str
    source: str
    dataset: str | None
    dataset_fingerprint: str | None
    method: str
    setup: str
    error_model: str | None
    status: str
    record: dict
    has_files: bool


@dataclass(frozen=True)
class CheckEntry:
    """One drift check: against ``calibration_id``, its verdict and explaining hypothesis, the full summary, and the
    hand-eye refit it recorded (``refit_id``, or None)."""

    id: int
    robot: str
    calibration_id: int
    date_utc: str
    added_utc: str
    dataset: str | None
    dataset_fingerprint: str | None
    verdict: str
    hypothesis: str | None
    summary: dict
    refit_id: int | None


def _check_header(path: Path) -> None:
    """A non-empty file must start with SQLite's magic bytes (else it is not ours: refuse before sqlite opens it)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(_SQLITE_MAGIC))
    except OSError as exc:
        raise HistoryError(f"{path}: cannot read the history file ({exc.strerror})") from None
    if head and head != _SQLITE_MAGIC:
        raise HistoryError(f"{path}: not an fgcal history database (not an SQLite file); it was left untouched — "
                           "pass another --db")


class HistoryDB:
    """An open history file. Use as a context manager (``with HistoryDB(path) as db: ...``).

    Args:
        path: the SQLite file. create: create it (and its folder) when missing; without it a missing file is a
            :class:`HistoryError`. busy_timeout_s: how long a write waits for another writer [s].
    """

    def __init__(self, path: str | Path, create: bool = True, busy_timeout_s: float = BUSY_TIMEOUT_S) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise HistoryError(f"{self.path}: is a folder, not a history file")
        if not self.path.exists():
            if not create:
                raise HistoryError(f"{self.path}: no history file here (add a calibration first: fgcal history add "
                                   "RESULT --robot ID; or pass --db)")
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise HistoryError(f"{self.path}: cannot create its folder ({exc.strerror})") from None
        else:
            _check_header(self.path)
        try:
            self._con = sqlite3.connect(str(self.path), timeout=busy_timeout_s, isolation_level=None)
        except sqlite3.Error as exc:
            raise HistoryError(f"{self.path}: cannot open the history file ({exc})") from None
        try:
            self._con.execute(f"PRAGMA busy_timeout = {int(busy_timeout_s * 1000)}")
            self._con.execute("PRAGMA foreign_keys = ON")
            self._open_schema()
        except sqlite3.DatabaseError as exc:
            self._con.close()
            raise HistoryError(f"{self.path}: the history database is corrupt or unreadable ({exc}); it was left "
                               "untouched") from None
        except BaseException:
            self._con.close()
            raise

    # ---- opening, schema -------------------------------------------------------------------------
    def _state(self) -> tuple[int, int, int]:
        """(application_id, user_version, number of schema objects), read in one transaction: three separate reads
        could straddle another process's creation of the schema (application_id 0 read before its commit, its tables
        after) and take a new fgcal file for another program's."""
        own = not self._con.in_transaction
        if own:
            self._con.execute("BEGIN")
        try:
            app = int(self._con.execute("PRAGMA application_id").fetchone()[0])
            version = int(self._con.execute("PRAGMA user_version").fetchone()[0])
            objects = int(self._con.execute("SELECT count(*) FROM sqlite_master").fetchone()[0])
        finally:
            if own:
                self._con.execute("COMMIT")
        return app, version, objects

    def _refuse_foreign(self, app: int, version: int, objects: int) -> None:
        if app != APPLICATION_ID and (objects or version):
            raise HistoryError(f"{self.path}: not an fgcal history database (an SQLite file of another program: "
                               f"application_id {app:#x}); it was left untouched — pass another --db")
        if version > SCHEMA_VERSION:
            raise HistoryError(f"{self.path}: written by a newer fgcal (history schema {version}, this fgcal reads up "
                               f"to {SCHEMA_VERSION}); upgrade fgcal — the file was left untouched")

    def _open_schema(self) -> None:
        app, version, objects = self._state()
        self._refuse_foreign(app, version, objects)
        if objects:
            row = self._con.execute("PRAGMA quick_check").fetchone()
            if row is None or row[0] != "ok":
                raise HistoryError(f"{self.path}: the history database failed SQLite's integrity check "
                                   f"({row[0] if row else 'no answer'}); it was left untouched")
        self._con.execute("PRAGMA synchronous = FULL")
        if version == SCHEMA_VERSION:
            return
        mode = self._con.execute("PRAGMA journal_mode = WAL").fetchone()[0]
        if str(mode).lower() != "wal":
            raise HistoryError(f"{self.path}: SQLite cannot use a write-ahead log here (journal mode {mode}); put the "
                               "history on a local file system")
        with self._writing():
            app, version, objects = self._state()        # again, inside the lock: another process may have migrated
            self._refuse_foreign(app, version, objects)
            if version == 0:
                self._con.execute(f"PRAGMA application_id = {APPLICATION_ID}")
            for target, sql in MIGRATIONS:
                if target > version:
                    for statement in (s.strip() for s in sql.split(";")):
                        if statement:
                            self._con.execute(statement)
                    self._con.execute(f"PRAGMA user_version = {target}")

    @property
    def schema_version(self) -> int:
        return int(self._con.execute("PRAGMA user_version").fetchone()[0])

    def close(self) -> None:
        self._con.close()

    def __enter__(self) -> HistoryDB:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextmanager
    def _writing(self) -> Iterator[sqlite3.Connection]:
        """One write transaction: ``BEGIN IMMEDIATE`` (waits up to the busy timeout for another writer), committed
        on success, rolled back on any error or interrupt."""
        try:
            self._con.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as exc:
            raise HistoryError(f"{self.path}: could not get the write lock ({exc}): another fgcal process is writing; "
                               "try again") from None
        try:
            yield self._con
            self._con.execute("COMMIT")
        except BaseException:
            self._con.execute("ROLLBACK")
            raise

    # ---- writing -----------------------------------------------------------------------------------
    def _robot_key(self, con: sqlite3.Connection, robot: str, create: bool) -> int | None:
        cell, name = parse_robot_id(robot)
        row = con.execute("SELECT id FROM robots WHERE cell = ? AND name = ?", (cell, name)).fetchone()
        if row is not None:
            return int(row[0])
        if not create:
            return None
        cur = con.execute("INSERT INTO robots (cell, name, created_utc) VALUES (?, ?, ?)", (cell, name, _now()))
        return int(cur.lastrowid)

    def _insert_calibration(self, con: sqlite3.Connection, robot: str, entry: dict[str, Any],
                            files: dict[str, bytes]) -> int:
        kind = entry.get("kind", "calibration")
        if kind not in KINDS:
            raise HistoryError(f"calibration kind must be one of {KINDS}, got {kind!r}")
        rid = self._robot_key(con, robot, create=True)
        cur = con.execute(
            "INSERT INTO calibrations (robot_id, added_utc, date_utc, source, dataset, dataset_fingerprint, method, "
            "setup, error_model, status, record, kind, parent_id) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (rid, _now(), entry["date_utc"], entry["source"], entry.get("dataset"), entry.get("dataset_fingerprint"),
             entry["method"], entry["setup"], entry.get("error_model"), entry["status"],
             json.dumps(entry["record"], allow_nan=True), kind, entry.get("parent_id")))
        cid = int(cur.lastrowid)
        con.executemany("INSERT INTO result_files (calibration_id, name, data) VALUES (?, ?, ?)",
                        [(cid, n, zlib.compress(d, 6)) for n, d in sorted(files.items())])
        return cid

    def add_calibration(self, robot: str, entry: dict[str, Any], files: dict[str, bytes]) -> int:
        """Add one calibration (``entry``: date_utc, source, dataset, dataset_fingerprint, method, setup,
        error_model, status, record, optional kind / parent_id; ``files``: result-folder file name -> bytes) in one
        transaction; returns its entry number."""
        with self._writing() as con:
            return self._insert_calibration(con, robot, entry, files)

    def add_check(self, robot: str, calibration_id: int, check: dict[str, Any],
                  refit: tuple[dict[str, Any], dict[str, bytes]] | None = None) -> tuple[int, int | None]:
        """Add a check of ``calibration_id`` (``check``: date_utc, dataset, dataset_fingerprint, verdict, hypothesis,
        summary) and, if given, the hand-eye refit it made (entry, files) — both in one transaction. Returns
        (check id, refit entry id or None)."""
        with self._writing() as con:
            rid = self._robot_key(con, robot, create=False)
            owner = con.execute("SELECT robot_id FROM calibrations WHERE id = ?", (int(calibration_id),)).fetchone()
            if rid is None or owner is None or int(owner[0]) != rid:
                raise HistoryError(f"{self.path}: entry {calibration_id} is not a calibration of robot {robot}")
            refit_id = None
            if refit is not None:
                refit_id = self._insert_calibration(con, robot, {**refit[0], "parent_id": int(calibration_id),
                                                                 "kind": "hand-eye refit"}, refit[1])
            cur = con.execute(
                "INSERT INTO checks (robot_id, calibration_id, added_utc, date_utc, dataset, dataset_fingerprint, "
                "verdict, hypothesis, summary, refit_id) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (rid, int(calibration_id), _now(), check["date_utc"], check.get("dataset"),
                 check.get("dataset_fingerprint"), check["verdict"], check.get("hypothesis"),
                 json.dumps(check["summary"], allow_nan=True), refit_id))
            return int(cur.lastrowid), refit_id

    # ---- reading -----------------------------------------------------------------------------------
    def robots(self) -> list[str]:
        """Every robot id (``cell/robot``) in the file, sorted."""
        return [robot_label(c, n) for c, n in self._con.execute("SELECT cell, name FROM robots ORDER BY cell, name")]

    def _require_robot(self, robot: str) -> int:
        rid = self._robot_key(self._con, robot, create=False)
        if rid is None:
            known = ", ".join(self.robots()[:10]) or "none yet"
            raise HistoryError(f"{self.path}: no robot {robot!r} in the history (known: {known})")
        return rid

    _CAL_COLUMNS = ("c.id, r.cell, r.name, c.kind, c.parent_id, c.date_utc, c.added_utc, c.source, c.dataset, "
                    "c.dataset_fingerprint, c.method, c.setup, c.error_model, c.status, c.record, "
                    "EXISTS (SELECT 1 FROM result_files f WHERE f.calibration_id = c.id)")

    def calibrations(self, robot: str | None = None) -> list[CalibrationEntry]:
        """Calibration entries (of one robot, or all), oldest first (by date, then entry number)."""
        sql = f"SELECT {self._CAL_COLUMNS} FROM calibrations c JOIN robots r ON r.id = c.robot_id"
        args: tuple = ()
        if robot is not None:
            sql += " WHERE c.robot_id = ?"
            args = (self._require_robot(robot),)
        return [self._calibration(row) for row in self._con.execute(sql + " ORDER BY c.date_utc, c.id", args)]

    def calibration(self, entry_id: int) -> CalibrationEntry:
        row = self._con.execute(f"SELECT {self._CAL_COLUMNS} FROM calibrations c JOIN robots r ON r.id = c.robot_id "
                                "WHERE c.id = ?", (int(entry_id),)).fetchone()
        if row is None:
            raise HistoryError(f"{self.path}: no calibration entry {entry_id}")
        return self._calibration(row)

    def _calibration(self, row: tuple) -> CalibrationEntry:
        return CalibrationEntry(int(row[0]), robot_label(row[1], row[2]), row[3], row[4], row[5], row[6], row[7],
                                row[8], row[9], row[10], row[11], row[12], row[13], self._json(row[14], row[0]),
                                bool(row[15]))

    def _json(self, text: str, entry: int) -> dict:
        try:
            out = json.loads(text)
        except (TypeError, ValueError):
            raise HistoryError(f"{self.path}: entry {entry}: its record is not valid JSON (the file was edited or is "
                               "damaged)") from None
        if not isinstance(out, dict):
            raise HistoryError(f"{self.path}: entry {entry}: its record is not a mapping")
        return out

    def files(self, entry_id: int) -> dict[str, bytes]:
        """The result-folder files of a calibration entry (name -> bytes); empty for entries without them."""
        out = {}
        for name, data in self._con.execute("SELECT name, data FROM result_files WHERE calibration_id = ?",
                                            (int(entry_id),)):
            try:
                out[str(name)] = zlib.decompress(data)
            except zlib.error:
                raise HistoryError(f"{self.path}: entry {entry_id}: stored file {name} is damaged") from None
        return out

    def checks(self, robot: str | None = None) -> list[CheckEntry]:
        """Check entries (of one robot, or all), oldest first."""
        sql = ("SELECT k.id, r.cell, r.name, k.calibration_id, k.date_utc, k.added_utc, k.dataset, "
               "k.dataset_fingerprint, k.verdict, k.hypothesis, k.summary, k.refit_id FROM checks k "
               "JOIN robots r ON r.id = k.robot_id")
        args: tuple = ()
        if robot is not None:
            sql += " WHERE k.robot_id = ?"
            args = (self._require_robot(robot),)
        return [CheckEntry(int(r[0]), robot_label(r[1], r[2]), int(r[3]), r[4], r[5], r[6], r[7], r[8], r[9],
                           self._json(r[10], r[0]), r[11]) for r in self._con.execute(sql + " ORDER BY k.date_utc, "
                                                                                          "k.id", args)]

    def in_force(self, robot: str) -> CalibrationEntry | None:
        """The calibration in force: the latest (by date, then entry number) whose verdict is ``calibrated``."""
        good = [c for c in self.calibrations(robot) if c.status == "calibrated"]
        return good[-1] if good else None


def dataset_fingerprint(root: str | Path) -> str:
    """``sha256:<hex>`` of a dataset folder's files: every file under ``root`` (sorted relative paths, each path
    and its bytes hashed), except hidden files and folders (``.fgcal-cache``: the detection cache). Two folders
    with the same files have the same fingerprint wherever they are."""
    import hashlib

    root = Path(root)
    if not root.is_dir():
        raise HistoryError(f"{root}: dataset folder not found (for its fingerprint)")
    h = hashlib.sha256()
    files = sorted(p for p in root.rglob("*") if p.is_file()
                   and not any(part.startswith(".") for part in p.relative_to(root).parts))
    for p in files:
        rel = p.relative_to(root).as_posix().encode("utf-8")
        h.update(len(rel).to_bytes(8, "little") + rel)
        try:
            with open(p, "rb") as fh:
                h.update(p.stat().st_size.to_bytes(8, "little"))
                for block in iter(lambda: fh.read(1 << 20), b""):
                    h.update(block)
        except OSError as exc:
            raise HistoryError(f"{p}: cannot read it for the dataset fingerprint ({exc.strerror})") from None
    return f"sha256:{h.hexdigest()}"


def _now() -> str:
    from datetime import UTC, datetime

    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def parameter_series(entries: list[CalibrationEntry], name: str) -> tuple[np.ndarray, np.ndarray]:
    """(values, 1σ) of one parameter over entries (NaN where an entry does not have it)."""
    vals, sigs = [], []
    for e in entries:
        p = {q["name"]: q for q in e.record.get("parameters", [])}.get(name)
        vals.append(np.nan if p is None or p.get("value") is None else float(p["value"]))
        sigs.append(np.nan if p is None or p.get("sigma") is None else float(p["sigma"]))
    return np.array(vals), np.array(sigs)


__all__ = ["APPLICATION_ID", "CalibrationEntry", "CheckEntry", "ENV_VAR", "HistoryDB", "HistoryError", "KINDS",
           "MIGRATIONS", "SCHEMA_VERSION", "dataset_fingerprint", "default_path", "parameter_series",
           "parse_robot_id"]
