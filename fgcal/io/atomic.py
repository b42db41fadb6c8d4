"""Safe outputs: the one file writer and the one folder writer every fgcal output goes through.

Files (:func:`atomic_writer`, in one piece :func:`atomic_write_bytes`), by what the output path is:

- missing or a regular file: a temp file in the same folder (fsync, the umask's mode) renamed onto it, so
  readers see the old file or the whole new one; with ``replace=False`` the rename refuses an existing file
  (a hard link, atomic), so two writers of one new file cannot silently replace each other;
- ``-``: standard output;
- a FIFO or a character / block device, also behind a symbolic link (``/dev/stdout``): written through,
  never replaced;
- any other symbolic link (to a file, a folder, nowhere): refused — the CLI's ``--follow-symlinks`` passes
  the link's target instead (:func:`follow_link`);
- a folder or a socket: refused.

Folders (:func:`writing_folder`): a temp sibling folder renamed onto the path at the end, so a crash or a
``kill -9`` never leaves a half-written folder there; an existing folder is replaced only when asked and
only by one of the same kind (:data:`FOLDER_MARKERS`). Temp folders of killed runs are removed by the next
write to the same path. Every ``OSError`` of an output (disk full, read-only file system, permission
denied, ...) becomes one :class:`OutputError` line naming the path.
"""

from __future__ import annotations

import codecs
import contextlib
import errno
import os
import re
import shutil
import socket
import stat
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from fgcal.errors import FgcalError

#: the output (and input) path that means standard output (standard input)
STDIO = "-"

#: the file that marks each kind of folder fgcal writes (checked in this order)
FOLDER_MARKERS = (("dataset", "dataset.yaml"), ("result", "calibration.yaml"), ("report", "summary.json"),
                  ("export", "export_report.yaml"), ("batch", "solve-many.json"))

#: what the common output errors mean, for the one-line message
_ERRNO_HINTS = {errno.ENOSPC: "disk full", errno.EDQUOT: "disk quota exceeded", errno.EROFS: "read-only file system",
                errno.EACCES: "permission denied", errno.EPERM: "operation not permitted"}


class OutputError(FgcalError):
    """An output location cannot be written: it exists (no ``--force``), is a file, a link or a folder of
    another kind (``--force`` replaces only a folder fgcal wrote of the same kind), or writing failed (disk full,
    read-only, permission denied)."""


def output_kind(path: str | Path) -> str:
    """What an output path is now: ``"stdout"`` (``-``), ``"missing"``, ``"file"`` (regular), ``"stream"``
    (FIFO / device, directly or behind a link), ``"link"`` (any other symbolic link), ``"folder"`` or
    ``"other"`` (a socket)."""
    if str(path) == STDIO:
        return "stdout"
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return "missing"
    except OSError:
        return "other"
    if stat.S_ISLNK(st.st_mode):
        try:
            target = os.stat(path)
        except OSError:
            return "link"                                   # dangling or a loop
        return "stream" if _is_stream(target.st_mode) else "link"
    if stat.S_ISREG(st.st_mode):
        return "file"
    if stat.S_ISDIR(st.st_mode):
        return "folder"
    return "stream" if _is_stream(st.st_mode) else "other"


def _is_stream(mode: int) -> bool:
    return stat.S_ISFIFO(mode) or stat.S_ISCHR(mode) or stat.S_ISBLK(mode)


def _link_refusal(path: Path) -> str:
    try:
        target = os.readlink(path)
    except OSError:
        target = "?"
    return (f"{path} is a symbolic link (to {target}); fgcal does not replace links: give the target path, or "
            "pass --follow-symlinks to write the file it points to")


def follow_link(path: str | Path) -> str | Path:
    """``path`` itself, or the file a symbolic link points to (the CLI's ``--follow-symlinks``)."""
    if str(path) != STDIO and os.path.islink(path):
        return Path(os.path.realpath(path))
    return path


def check_output_file(path: str | Path, force: bool, error: type[FgcalError] = OutputError,
                      stdout: bool = True) -> str | Path:
    """Check before any long work that ``path`` can be written as a file; raise ``error`` with one line otherwise.

    Allowed: ``-`` (unless ``stdout=False``: a command whose own report goes to standard output), a FIFO / device,
    a missing file in a folder that can be written, an existing regular file with ``force``. Refused: a symbolic
    link (see :func:`follow_link`), a folder, a socket, an existing file without ``force``.
    """
    if str(path) == STDIO:
        if not stdout:
            raise error("'-' (standard output) carries this command's report; give a file name")
        return path
    path = Path(path)
    if "\x00" in str(path):
        raise error(f"{path}: a path cannot contain a NUL byte")
    kind = output_kind(path)
    if kind == "stream":
        return path
    if kind == "link":
        raise error(_link_refusal(path))
    if kind == "folder":
        raise error(f"{path} is a folder; give a file name")
    if kind == "other":
        raise error(f"{path} is not a regular file (a socket?); give another file name")
    if kind == "file" and not force:
        raise error(f"{path} exists; pass --force to overwrite it")
    _check_parent(path, error)
    return path


def _check_parent(path: Path, error: type[FgcalError]) -> None:
    parent = path.absolute().parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise error(f"{path}: cannot create it, {parent} is a file")
    _check_writable(path, parent, error)


def _check_writable(path: Path, folder: Path, error: type[FgcalError]) -> None:
    try:
        read_only = bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except (OSError, AttributeError):                       # no statvfs (Windows): os.access decides
        read_only = False
    if read_only:
        raise error(f"cannot write {path}: {folder} is on a read-only file system")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise error(f"cannot write {path}: permission denied in {folder}")


def output_error(path: str | Path, exc: OSError, error: type[FgcalError] = OutputError) -> FgcalError:
    """One line for an ``OSError`` writing ``path``: ``cannot write PATH: No space left on device (disk full)``."""
    why = exc.strerror or str(exc)
    hint = _ERRNO_HINTS.get(exc.errno)
    return error(f"cannot write {path}: {why}" + (f" ({hint})" if hint and hint.lower() != why.lower() else ""))


class Sink:
    """What :func:`atomic_writer` yields: ``write(bytes)``; an ``OSError`` while writing (disk full, a closed
    pipe, ...) becomes one ``error`` line naming the output, not the temp file."""

    def __init__(self, fh: IO[bytes], path: str | Path, error: type[FgcalError]) -> None:
        self._fh, self._path, self._error = fh, path, error

    def write(self, data: bytes) -> int:
        try:
            return self._fh.write(data)
        except OSError as exc:
            raise output_error(self._path, exc, self._error) from None

    def flush(self) -> None:
        try:
            self._fh.flush()
        except OSError as exc:
            raise output_error(self._path, exc, self._error) from None


class _TextStdout:
    """A text-only standard output (an embedding's StringIO) behind the binary interface."""

    def __init__(self) -> None:
        self._decode = codecs.getincrementaldecoder("utf-8")()

    def write(self, data: bytes) -> int:
        sys.stdout.write(self._decode.decode(data))
        return len(data)

    def flush(self) -> None:
        sys.stdout.flush()


@contextmanager
def atomic_writer(path: str | Path, *, replace: bool = True,
                  error: type[FgcalError] = OutputError) -> Iterator[Sink]:
    """The one file writer: yields a :class:`Sink` for output written in pieces (a streamed table), by the rules
    of this module. A regular file is a temp file in the same folder, put at ``path`` (``replace=False``: only if
    ``path`` still does not exist, atomically) when the block ends without an error and removed otherwise, so
    readers see the old file or the whole new one, never a part (mode 0666 & ~umask). ``-`` and a FIFO / device
    are written through as the pieces come."""
    if str(path) == STDIO:
        sys.stdout.flush()
        binary = getattr(sys.stdout, "buffer", None)        # None: a text-only stdout (an embedding's StringIO)
        sink = Sink(binary if binary is not None else _TextStdout(), STDIO, error)
        yield sink
        sink.flush()
        return
    path = Path(path)
    kind = output_kind(path)
    if kind == "stream":
        try:
            fh = open(path, "wb")                              # a FIFO / device: through it, never replaced
        except OSError as exc:
            raise output_error(path, exc, error) from None
        try:
            yield Sink(fh, path, error)
            _close(fh, path, error)
        finally:
            _discard(fh)
        return
    if kind == "link":
        raise error(_link_refusal(path))
    if kind in ("folder", "other"):
        raise error(f"{path} is {'a folder' if kind == 'folder' else 'not a regular file'}; it was not replaced")
    if kind == "file" and not replace:
        raise error(f"{path} exists; pass --force to overwrite it")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise output_error(path, exc, error) from None
    fh = os.fdopen(fd, "wb")
    try:
        yield Sink(fh, path, error)      # an OSError of the caller's own (reading its input) passes unchanged
        _close(fh, path, error, sync=True)
        try:
            os.chmod(tmp, 0o666 & ~_umask())   # mkstemp's 0600 would make the file private to its writer
            if replace:
                os.replace(tmp, path)
            else:
                _link_new(tmp, path, error)
        except OSError as exc:
            raise output_error(path, exc, error) from None
    finally:
        _discard(fh)
        Path(tmp).unlink(missing_ok=True)


def _close(fh: IO[bytes], path: Path, error: type[FgcalError], sync: bool = False) -> None:
    """Flush (and fsync) and close ``fh``; an ``OSError`` (disk full on the last block) is one ``error`` line."""
    try:
        fh.flush()
        if sync:
            os.fsync(fh.fileno())
        fh.close()
    except OSError as exc:
        raise output_error(path, exc, error) from None


def _discard(fh: IO[bytes]) -> None:
    """Close ``fh`` after an error (its buffered rest cannot be written either: that error is not the news)."""
    if not fh.closed:
        with contextlib.suppress(OSError):
            fh.close()


def atomic_write_bytes(path: str | Path, data: bytes, *, replace: bool = True,
                       error: type[FgcalError] = OutputError) -> Path:
    """Write ``data`` to ``path`` by the rules of this module (:func:`atomic_writer` in one piece: a regular file:
    readers see the old file or the whole new one); ``replace=False`` refuses an existing file, atomically.
    Returns ``path``."""
    with atomic_writer(path, replace=replace, error=error) as fh:
        fh.write(data)
    return Path(STDIO) if str(path) == STDIO else Path(path)


def _link_new(tmp: str, path: Path, error: type[FgcalError]) -> None:
    """Put ``tmp`` at ``path`` only if ``path`` does not exist (no silent replace between check and write)."""
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise error(f"{path} was created by another process while fgcal wrote it; it was not replaced (pass "
                    "--force to replace it)") from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV):
            raise
        if os.path.lexists(path):                           # no hard links here: check, then rename
            raise error(f"{path} exists; pass --force to overwrite it") from None
        os.replace(tmp, path)


def atomic_write_text(path: str | Path, text: str, *, replace: bool = True,
                      error: type[FgcalError] = OutputError) -> Path:
    """UTF-8 text version of :func:`atomic_write_bytes`."""
    return atomic_write_bytes(path, text.encode("utf-8"), replace=replace, error=error)


def folder_kind(path: str | Path) -> str | None:
    """``"dataset"``, ``"result"``, ``"report"``, ``"export"`` or ``"batch"`` (``fgcal solve-many``) for a folder
    fgcal wrote (by its marker file)."""
    path = Path(path)
    for kind, marker in FOLDER_MARKERS:
        if (path / marker).is_file():
            return kind
    return None


def check_output_folder(path: str | Path, force: bool, kind: str,
                        error: type[FgcalError] = OutputError) -> Path:
    """Check before any long work that ``path`` can become a ``kind`` folder (``"result"``, ``"report"``,
    ``"dataset"``, ``"export"``, ``"batch"``); raise ``error`` with one line otherwise.

    Refused: an existing path without ``force``; a file; a symbolic link; a non-empty folder that is not a
    ``kind`` folder (with or without ``force``: a dataset, a result or the user's own files are never replaced
    by another kind); a location whose parent is a file or cannot be written.
    """
    path = Path(path)
    if "\x00" in str(path):
        raise error(f"{path}: a path cannot contain a NUL byte")
    if path.is_symlink():
        raise error(f"{path} is a symbolic link (to {os.readlink(path)}); fgcal does not replace links: give the "
                    "folder it points to, or another output folder")
    if path.exists():
        if not path.is_dir():
            raise error(f"{path} is a file, not a {kind} folder; choose another output folder")
        if not force:
            raise error(f"{path} already exists; pass --force to replace it")
        _check_replaceable(path, kind, error)
        _check_writable(path, path.resolve().parent, error)
    else:
        _check_parent(path, error)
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


def _host_tag() -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "_", socket.gethostname())[:32] or "host"


def _temp_prefix(path: Path, pid: int | str) -> str:
    return f".{path.name}.tmp-{_host_tag()}-{pid}-"


def _remove_stale_temps(path: Path) -> None:
    """Remove the temp folders that killed fgcal runs on this host left next to ``path`` (their pid is gone)."""
    pattern = re.compile(re.escape(_temp_prefix(path, "PID")).replace("PID", r"(\d+)"))
    try:
        siblings = list(path.parent.iterdir())
    except OSError:
        return
    for p in siblings:
        m = pattern.match(p.name)
        if m and p.is_dir() and not p.is_symlink() and not _pid_alive(int(m.group(1))):
            shutil.rmtree(p, ignore_errors=True)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:                                          # PermissionError: someone else's live process
        return True
    return True


@contextmanager
def writing_folder(path: str | Path, error: type[FgcalError] = OutputError, replace: bool = True) -> Iterator[Path]:
    """Write a whole folder atomically: yields a temp sibling folder, renamed onto ``path`` on success and
    removed on any error or interrupt, so that ``path`` is always either the old folder or the complete new one.

    An existing ``path`` is replaced only with ``replace`` (the caller's ``--force``) and only if it is an empty
    folder or a folder of the same kind as the new one (:func:`folder_kind`: dataset, result, report, export, batch); a
    file, a link or any other folder raises ``error`` and is left as it was. Without ``replace`` the final rename
    refuses a folder that another process wrote meanwhile (two concurrent runs to one new ``--out``: the second
    fails, nothing is replaced). An ``OSError`` while writing (disk full, ...) becomes one ``error`` line.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _remove_stale_temps(path)
        tmp = Path(tempfile.mkdtemp(prefix=_temp_prefix(path, os.getpid()), dir=path.parent))
        os.chmod(tmp, 0o777 & ~_umask())   # mkdtemp's 0700 would make the result private to its writer
    except OSError as exc:
        raise output_error(path, exc, error) from None
    try:
        try:
            yield tmp
        except OSError as exc:
            if exc.filename is None or str(exc.filename).startswith(str(tmp)):
                raise output_error(path, exc, error) from None
            raise
        except FgcalError as exc:                 # a writer's message names the final path, not the temp one
            if str(tmp) not in str(exc):
                raise
            raise type(exc)(str(exc).replace(str(tmp), str(path))) from None
        _commit_folder(tmp, path, error, replace)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _commit_folder(tmp: Path, path: Path, error: type[FgcalError], replace: bool) -> None:
    if path.is_symlink():
        raise error(f"{path} is a symbolic link; it was not replaced (give the folder it points to)")
    if path.exists() and not path.is_dir():
        raise error(f"{path} is a file; it was not replaced (choose another output folder)")
    try:
        if not path.exists():
            os.rename(tmp, path)          # onto an empty folder made meanwhile too; a non-empty one refuses
            return
        if not replace:
            if any(path.iterdir()):
                raise error(f"{path} was written by another process while fgcal wrote it; it was not replaced "
                            "(pass --force to replace it, or choose another output folder)")
            os.rename(tmp, path)
            return
        _check_replaceable(path, folder_kind(tmp), error)
        old = path.with_name(_temp_prefix(path, os.getpid()) + "old")
        os.replace(path, old)
        os.replace(tmp, path)
        shutil.rmtree(old, ignore_errors=True)
    except OSError as exc:
        if exc.errno in (errno.ENOTEMPTY, errno.EEXIST):
            raise error(f"{path} was written by another process while fgcal wrote it; it was not replaced "
                        "(pass --force to replace it, or choose another output folder)") from None
        raise output_error(path, exc, error) from None
