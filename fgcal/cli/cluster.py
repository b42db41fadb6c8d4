"""``--workers`` / ``--scheduler``: where the many independent solves of a command run (fgcal.solvers.core.parallel)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager


def cpu_cores() -> int:
    """The cores this process may run on (its CPU affinity)."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:           # not on Linux
        return max(1, os.cpu_count() or 1)


class DefaultWorkers(int):
    """The default of ``--workers`` (an int: the cores of this machine, for detection). Solves then run in this
    process: a LocalCluster costs seconds to start (4.3 s wall for 2 workers here), so it runs only when asked
    for with an explicit ``--workers N``."""


def add_workers_argument(p: argparse.ArgumentParser, tasks: str = "") -> None:
    """``--workers``, the one meaning: worker processes for whatever the command runs in parallel — detection
    first, then its solves (``tasks`` says which; a dask LocalCluster of N processes when N > 1)."""
    cores = cpu_cores()
    p.add_argument("--workers", type=int, default=DefaultWorkers(cores),
                   help="parallel worker processes for whatever runs in parallel: detection, then the solves"
                        + (f" ({tasks})" if tasks else "") + " on a dask LocalCluster when N > 1; 1: all in this "
                        f"process; default: detection on the {cores} core(s) of this machine, the solves in this "
                        "process. Results are the same for any number")


def solve_workers(args: argparse.Namespace) -> int:
    """The processes ``--workers`` gives the solves: 1 (this process) unless N was given."""
    workers = getattr(args, "workers", 1)
    return 1 if isinstance(workers, DefaultWorkers) else int(workers)


def add_scheduler_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the solves on an existing dask cluster (e.g. tcp://10.0.0.5:8786, started with `dask "
                        "scheduler` and `dask worker`) instead of --workers local processes")


@contextmanager
def execution_for(args: argparse.Namespace, stage: str = "", preload: Sequence[str] = (),
                  idle: Callable[[], object] | None = None) -> Iterator[object]:
    """The command's execution layer: a LocalCluster of ``--workers`` processes, the ``--scheduler`` cluster, or
    this process (``--workers 1`` or not given). Library calls inside use it; at the end one line per stage of
    tasks goes to stderr (``9 of 9 learning curve tasks done on 2 workers in 12.3 s``), unless ``--quiet``.
    ``preload``: modules the LocalCluster's workers import as they start (``parallel.cluster``); ``idle``: what
    each worker runs once when a stage has nothing left for it (``parallel.Execution.idle``)."""
    from fgcal.errors import InputError
    from fgcal.solvers.core import parallel

    workers = solve_workers(args)
    if workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    scheduler = getattr(args, "scheduler", None)
    with parallel.cluster(workers, scheduler, preload=preload) as client, parallel.using(client, idle) as ex:
        try:
            yield ex
        finally:
            if not getattr(args, "quiet", False):
                for line in ex.summary():
                    print(f"fgcal {args.command}: {line}", file=sys.stderr)


def figure_renderer() -> Callable | None:
    """``write_report``'s ``render`` for the enclosing :func:`execution_for`'s cluster (None in this process): the
    report's figures and result folders as one list of tasks on its workers, longest first, started in a thread of
    this process so that it writes the tables meanwhile (``fgcal.report.report_part``)."""
    import contextvars
    from concurrent.futures import ThreadPoolExecutor

    from fgcal.solvers.core import parallel

    client = parallel.current_client()
    if client is None:
        return None

    def render(fn: Callable, keys: list[str], shared: tuple, stage: str = "report figures", label: str = "figure"
               ) -> Callable[[], list]:
        pool = ThreadPoolExecutor(1, thread_name_prefix="fgcal-report")
        future = pool.submit(contextvars.copy_context().run, parallel.run_tasks, fn, keys,
                             [f"{label} {k}" for k in keys], shared=shared, client=client, stage=stage)
        pool.shutdown(wait=False)
        return future.result
    return render
