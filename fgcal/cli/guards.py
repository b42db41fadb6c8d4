"""Checks a command makes before it works: a result that is not CALIBRATED is not deployed by accident, and
numeric options are within their documented bounds (``fgcal plan --candidates 1e8`` is one line, not a machine
that swaps)."""

from __future__ import annotations

import logging
from pathlib import Path

log = logging.getLogger(__name__)

#: the flag that lets ``fgcal export`` / ``fgcal compensate`` use a result whose verdict is not CALIBRATED
ALLOW_FLAG = "--allow-uncalibrated"


def add_allow_argument(p) -> None:  # noqa: ANN001 - argparse.ArgumentParser
    p.add_argument(ALLOW_FLAG, dest="allow_uncalibrated", action="store_true",
                   help="use a result whose verdict is NOT CONVERGED, NOT IDENTIFIABLE or NOT TRUSTED (refused "
                        "otherwise: its calibration.yaml says why)")


def require_calibrated(result, where: str | Path, allow: bool, what: str) -> None:  # noqa: ANN001
    """Refuse (InputError naming the verdict, its first reason and :data:`ALLOW_FLAG`) a result whose verdict is
    not CALIBRATED, unless ``allow``; with ``allow`` it is logged as a warning and used."""
    from fgcal.errors import InputError

    v = result.get_verdict()
    if v.ok:
        return
    why = f": {v.reasons[0]}" if v.reasons else ""
    if not allow:
        raise InputError(f"{where}: the result is {v.status.upper()}{why} — {what} refuses it; fix the calibration, "
                         f"or pass {ALLOW_FLAG} to use it anyway")
    log.warning("%s: using a result that is %s%s (%s)", where, v.status.upper(), why, ALLOW_FLAG)


def check_bounds(args, bounds: dict[str, tuple[float | None, float | None, bool]]) -> None:  # noqa: ANN001
    """Every option ``dest -> (low, high, integer)`` of ``bounds`` that was given (not None) is a finite number
    (an integer if ``integer``) within ``low .. high``; else InputError naming the option (``--candidates: must be
    an integer in 1..200000, got 100000000``)."""
    from fgcal import validate
    from fgcal.errors import InputError

    for dest, (low, high, integer) in bounds.items():
        value = getattr(args, dest, None)
        if value is None:
            continue
        where = f"--{dest.replace('_', '-')}"
        if integer:
            validate.integer(value, where, InputError, low=None if low is None else int(low),
                             high=None if high is None else int(high))
        else:
            validate.number(value, where, InputError, low=low, high=high)
