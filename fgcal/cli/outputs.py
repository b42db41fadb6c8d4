"""What every command that writes one file shares: ``-`` for standard output, ``--follow-symlinks``, and where
its own summary goes (stderr when the data go to stdout). The writing itself is :mod:`fgcal.io.atomic`'s."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TextIO

from fgcal.io.atomic import STDIO, follow_link


def add_follow_symlinks(p: argparse.ArgumentParser) -> None:
    """``--follow-symlinks``: write the file a symbolic link --out points to (by default a link is refused)."""
    p.add_argument("--follow-symlinks", action="store_true",
                   help="if --out is a symbolic link, write the file it points to (without this flag a link is "
                        "refused, never replaced)")


def output_path(args: argparse.Namespace, name: str = "out") -> str | Path:
    """The output path of ``args.<name>``: ``-`` kept, a link's target with ``--follow-symlinks``."""
    value = getattr(args, name)
    return follow_link(value) if getattr(args, "follow_symlinks", False) else value


def summary_stream(out: str | Path | None) -> TextIO:
    """Where a command prints what it did: stderr when its data go to standard output (``-``), else stdout."""
    return sys.stderr if out is not None and str(out) == STDIO else sys.stdout
