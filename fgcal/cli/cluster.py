"""``--workers`` / ``--scheduler``: where the many independent solves of a command run (fgcal.solvers.parallel)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from contextlib import contextmanager

#: the one meaning of --workers (detection and solves share it: they run one after the other)
WORKERS_HELP = ("parallel worker processes for whatever runs in parallel (detection; solves: a dask LocalCluster "
                "when N > 1); 1: in this process")


def add_scheduler_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the solves on an existing dask cluster (e.g. tcp://10.0.0.5:8786, started with `dask "
                        "scheduler` and `dask worker`) instead of --workers local processes")


@contextmanager
def execution_for(args: argparse.Namespace, stage: str = "") -> Iterator[object]:
    """The command's execution layer: a LocalCluster of ``--workers`` processes, the ``--scheduler`` cluster, or
    this process (``--workers 1``). Library calls inside use it; at the end one line per stage of tasks goes to
    stderr (``9 of 9 learning curve tasks done on 2 workers in 12.3 s``), unless ``--quiet``."""
    from fgcal.errors import InputError
    from fgcal.solvers import parallel

    workers = getattr(args, "workers", 1)
    if workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    scheduler = getattr(args, "scheduler", None)
    with parallel.cluster(workers, scheduler) as client, parallel.using(client) as ex:
        try:
            yield ex
        finally:
            if not getattr(args, "quiet", False):
                for line in ex.summary():
                    print(f"fgcal {args.command}: {line}", file=sys.stderr)
