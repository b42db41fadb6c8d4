"""Atomic writes: files (temp file in the same folder, fsync, rename) and whole folders (temp folder, rename)."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from fgcal.errors import FgcalError


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` so that readers see either the old file or the whole new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())   # mkstemp's 0600 would make the file private to its writer
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """UTF-8 text version of :func:`atomic_write_bytes`."""
    return atomic_write_bytes(path, text.encode("utf-8"))


#: the file that marks each kind of folder fgcal writes (checked in this order)
FOLDER_MARKERS = (("dataset", "dataset.yaml"), ("result", "calibration.yaml"), ("report", "summary.json"),
                  ("batch", "solve-many.json"))


class OutputError(FgcalError):
    """An output location cannot be written: it exists (no ``--force``), is a file, is a folder of another kind
    (``--force`` replaces only a folder fgcal wrote of the same kind), or its parent cannot be written."""


def folder_kind(path: str | Path) -> str | None:
    """``"dataset"``, ``"result"`` or ``"report"`` for a folder fgcal wrote (by its marker file), else None."""
    path = Path(path)
    for kind, marker in FOLDER_MARKERS:
        if (path / marker).is_file():
            return kind
    return None


def check_output_folder(path: str | Path, force: bool, kind: str,
                        error: type[FgcalError] = OutputError) -> Path:
    """Check before any long work that ``path`` can become a ``kind`` folder (``"result"``, ``"report"``,
    ``"dataset"``); raise ``error`` with one line otherwise.

    Refused: an existing path without ``force``; a file; a non-empty folder that is not a ``kind`` folder
    (with or without ``force``: a dataset, a result or the user's own files are never replaced by another
    kind); a location whose parent is a file or cannot be written.
    """
    path = Path(path)
    if "\x00" in str(path):
        raise error(f"{path}: a path cannot contain a NUL byte")
    if path.exists() or path.is_symlink():
        if not path.is_dir():
            raise error(f"{path} is a file, not a {kind} folder; choose another output folder")
        if not force:
            raise error(f"{path} already exists; pass --force to replace it")
        _check_replaceable(path, kind, error)
        parent = path.resolve().parent
    else:
        parent = path.absolute().parent
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
        if not parent.is_dir():
            raise error(f"{path}: cannot create it, {parent} is a file")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise error(f"{path}: cannot write in {parent} (permission denied)")
    return path


def _check_replaceable(path: Path, kind: str | None, error: type[FgcalError]) -> None:
    found = folder_kind(path)
    if kind is not None and found == kind:
        return
    if not any(path.iterdir()):
        return
    what = f"an fgcal {found} folder" if found else "a folder fgcal did not write"
    raise error(f"{path} is {what}, not {'an fgcal ' + kind if kind else 'the same kind of'} folder: --force "
                "replaces only a folder of the same kind; choose another output folder")


def _umask() -> int:
    """The process umask, read without changing it (Linux: /proc/self/status; elsewhere 0o022)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return 0o022


@contextmanager
def writing_folder(path: str | Path, error: type[FgcalError] = OutputError) -> Iterator[Path]:
    """Write a whole folder atomically: yields a temp sibling folder, renamed onto ``path`` on success and
    removed on any error or interrupt, so that ``path`` is always either the old folder or the complete new one.

    An existing ``path`` is replaced only if it is an empty folder or a folder of the same kind as the new one
    (:func:`folder_kind`: dataset, result, report); a file or any other folder raises ``error`` and is left as
    it was. Whether replacing is allowed at all (``--force``) is the caller's decision.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
        os.chmod(tmp, 0o777 & ~_umask())   # mkdtemp's 0700 would make the result private to its writer
    except OSError as exc:
        raise error(f"{path}: cannot create the folder ({exc.strerror or exc})") from None
    try:
        yield tmp
        if path.exists() or path.is_symlink():
            if not path.is_dir():
                raise error(f"{path} is a file; it was not replaced (choose another output folder)")
            _check_replaceable(path, folder_kind(tmp), error)
            old = path.with_name(f".{path.name}.old-{os.getpid()}")
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextmanager
def atomic_writer(path: str | Path) -> Iterator[IO[bytes]]:
    """:func:`atomic_write_bytes` for output written in pieces (a streamed table): yields a binary file in the
    same folder, renamed onto ``path`` when the block ends without an error and removed otherwise (readers see
    the old file or the whole new one, never a part)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
