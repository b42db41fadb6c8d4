"""``fgcal`` entry point: subcommands, one-line errors, exit codes.

Exit codes (:data:`EXIT_CODES`): 0 success; 1 bad input, usage errors included (one clear line on stderr);
2 a solve failed, did not converge, is not identifiable or not trusted; 130 interrupted.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import errno
import logging
import os
import sys
from collections.abc import Callable, Sequence

from fgcal.errors import FgcalError, InputError, SolveError
from fgcal.solvers.core.parallel import BLAS_THREAD_VARIABLES  # a user's thread count is left alone

EXIT_OK, EXIT_BAD_INPUT, EXIT_NOT_CONVERGED, EXIT_INTERRUPTED = 0, 1, 2, 130
#: the exit codes as ``fgcal --help`` and the README state them
EXIT_CODES = ("Exit codes: 0 success; 1 bad input (a usage error, a bad file or value: one line on stderr); "
              "2 solve failed, not converged, not identifiable or not trusted; 130 interrupted.")


class UsageError(InputError):
    """A command line argparse rejects (unknown option, bad choice, missing argument): one line, exit 1."""


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors as :class:`UsageError` (one line, exit 1) instead of a usage block and
    exit 2 (2 is fgcal's "solve failed"); ``--help`` and ``--version`` are unchanged."""

    def error(self, message: str):  # noqa: ANN201 - NoReturn
        raise UsageError(f"{' '.join(message.split())}; see '{self.prog} --help'")


def _commands() -> list[tuple[str, str, Callable[[argparse.ArgumentParser], None]]]:
    import importlib

    out = []
    for name in ("demo", "simulate", "target", "import", "detect", "solve", "compare", "report", "paper-sim",
                 "robot", "select-model", "export", "compensate", "plan", "history", "check", "solve-many"):
        try:
            mod = importlib.import_module(f"fgcal.cli.cmd_{name.replace('-', '_')}")
        except ModuleNotFoundError as exc:  # a subcommand whose module is not there (yet)
            if exc.name != f"fgcal.cli.cmd_{name.replace('-', '_')}":
                raise
            continue
        out.append((name, mod.HELP, mod.add_arguments))
    return out


def build_parser() -> argparse.ArgumentParser:
    from fgcal import __version__

    parser = _Parser(
        prog="fgcal",
        description="Calibrate robot arms with one camera and ArUco markers: the paper's staged pipeline "
                    "and a joint factor graph. Units: metres, radians, pixels (mm / deg only where a flag "
                    "says so).",
        epilog=EXIT_CODES)
    parser.add_argument("--version", action="version", version=f"fgcal {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, help_text, add in _commands():
        p = sub.add_parser(name, help=help_text, description=help_text,
                           formatter_class=argparse.ArgumentDefaultsHelpFormatter)
        p.add_argument("-q", "--quiet", action="store_true", help="print only errors and the final summary")
        p.add_argument("-v", "--verbose", action="store_true", help="print more detail")
        add(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (also used as the process status by the console script)."""
    if argv is None:        # the process's own command line: the interpreter ends after it
        atexit.unregister(_no_collection_at_exit)      # once, however often main() is called
        atexit.register(_no_collection_at_exit)
    _start_workers_from_argv(sys.argv[1:] if argv is None else list(argv))
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        print(f"fgcal: usage error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    _configure_logging(args)
    try:
        _start_workers_early(args)
        with _blas_threads(), _warnings_logged():
            return int(args.run(args))
    except SolveError as exc:
        print(f"fgcal {args.command}: solve failed: {exc}", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    except FgcalError as exc:
        print(f"fgcal {args.command}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        if exc.errno not in OUTPUT_ERRNOS:
            raise
        print(f"fgcal {args.command}: {exc.filename or 'output'}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"fgcal {args.command}: interrupted; nothing half-written was left behind", file=sys.stderr)
        return EXIT_INTERRUPTED


#: file-system errors that are the environment's, not fgcal's: one line, not a traceback (a safety net; the
#: writers in fgcal.io.atomic already turn them into an OutputError naming the path)
OUTPUT_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM)




def _no_collection_at_exit() -> None:
    """An ``atexit`` handler of the CLI's process (registered as :func:`main` starts): ``gc.freeze()``, so that the
    interpreter's finalisation does not run the cyclic garbage collector over every object of the loaded modules
    (numpy, scipy, gtsam, cv2, dask, matplotlib: ~0.3 s CPU per command, docs/speed.md section 21). The handlers
    registered later (multiprocessing's and dask's finalisers) run before it, those of modules imported earlier
    (logging's flush) after it; neither needs a collection. The objects are still released by reference counting as
    the modules are cleared; only cyclic garbage left at exit is not collected, which the operating system frees
    with the process."""
    import gc

    gc.freeze()


def _start_workers_from_argv(argv: list[str]) -> None:
    """:func:`_start_workers_early` before the parser is built (0.1 s of the command's imports that the fork
    server's own then overlap): from a look at ``argv`` alone — ``COMMAND ... --workers N`` (N > 1), no
    ``--scheduler``, for the commands that declare ``WORKER_PRELOAD``. Anything it cannot read is left to
    :func:`_start_workers_early` after parsing (which keeps a server that runs already)."""
    if not argv or argv[0] not in ("compare", "select-model"):
        return
    peek = _Parser(add_help=False)
    peek.add_argument("--workers", type=int, default=0)
    peek.add_argument("--scheduler")
    try:
        known, _ = peek.parse_known_args(argv[1:])
    except UsageError:   # e.g. a bad --workers: the real parser says so
        return
    if known.workers <= 1 or known.scheduler:
        return
    import importlib

    from fgcal.solvers.core import parallel

    module = importlib.import_module(f"fgcal.cli.cmd_{argv[0].replace('-', '_')}")
    parallel.start_fork_server(module.WORKER_PRELOAD)


def _start_workers_early(args: argparse.Namespace) -> None:
    """A command whose solves run on ``--workers N`` local processes (``worker_preload``: what its tasks import)
    starts the fork server they are forked from now, so that its imports run next to the command's own."""
    preload = getattr(args, "worker_preload", None)
    if preload is None or getattr(args, "scheduler", None):
        return
    from fgcal.cli.cluster import solve_workers

    if solve_workers(args) > 1:
        from fgcal.solvers.core import parallel

        parallel.start_fork_server(preload)


def _blas_threads() -> contextlib.AbstractContextManager:
    """One BLAS thread for the command unless the user set a thread count in the environment.

    fgcal's numpy work is many small dense operations (3x3 .. 6x40 blocks per factor), for which OpenBLAS'
    thread hand-off costs more than it saves: ``fgcal solve`` on the bundled demo took 10.1 s with numpy's default
    threads and 3.8 s with one, on 2 cores with one other job (2026-12-15, docs/joint-graph.md). GTSAM's own
    linear algebra (Eigen, TBB) is not affected. ``FGCAL_BLAS_THREADS=N`` (or OPENBLAS_NUM_THREADS, ...) overrides.
    """
    from threadpoolctl import threadpool_limits

    n = os.environ.get("FGCAL_BLAS_THREADS", "").strip()
    if n and not (n.isdigit() and int(n) > 0):
        raise InputError(f"environment variable FGCAL_BLAS_THREADS: expected a positive integer, got {n!r}")
    if not n and any(os.environ.get(v) for v in BLAS_THREAD_VARIABLES):
        return contextlib.nullcontext()
    return threadpool_limits(limits=int(n or 1), user_api="blas")


@contextlib.contextmanager
def _warnings_logged():  # noqa: ANN202 - Iterator[None]
    """Python / numpy warnings raised while a command runs (``RuntimeWarning: overflow encountered in multiply``
    and its source line) become one debug line of the ``fgcal.warnings`` logger (shown with ``-v``) instead of
    two raw lines on stderr before fgcal's own message. Where fgcal expects an overflow it checks the result
    under ``np.errstate`` and raises its own one-line error; this is the safety net for the rest."""
    import warnings

    log = logging.getLogger("fgcal.warnings")

    def show(message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ANN001
        log.debug("%s at %s:%s: %s", category.__name__, os.path.basename(str(filename)), lineno,
                  " ".join(str(message).split()))

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


class _CliLogHandler(logging.StreamHandler):
    """The one handler the CLI puts on the ``fgcal`` logger (replaced, not stacked, on every ``main`` call)."""


def _configure_logging(args: argparse.Namespace) -> None:
    """Library diagnostics (module-level ``logging.getLogger(__name__)``) on stderr: warnings by default,
    info and debug with ``-v``, errors only with ``-q``. Results are printed by the commands, not logged."""
    log = logging.getLogger("fgcal")
    for h in [h for h in log.handlers if isinstance(h, _CliLogHandler)]:
        log.removeHandler(h)
    handler = _CliLogHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("fgcal: %(levelname)s %(name)s: %(message)s"))
    log.addHandler(handler)
    log.setLevel(logging.DEBUG if getattr(args, "verbose", False) else
                 logging.ERROR if getattr(args, "quiet", False) else logging.WARNING)
    log.propagate = False


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
