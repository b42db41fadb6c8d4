"""``fgcal check``: is a robot's calibration still good? A short verification set scored without re-calibrating."""

from __future__ import annotations

import argparse

HELP = ("Check 5-10 new poses (images + joints, or tracker rows) against a robot's calibration in force without "
        "re-calibrating: STILL GOOD / DRIFTED / NOT ENOUGH DATA at a stated false-alarm rate, which part moved "
        "(camera or target bumped, intrinsics, a joint offset, a link length or thermal growth) with its size and 1σ, "
        "and what to do; a drift a hand-eye refit explains is answered by that refit, recorded in the history. "
        "Exit code 0 when STILL GOOD, 2 otherwise (docs/history.md).")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from fgcal.cli.cmd_history import add_db_argument

    p.add_argument("robot", help="CELL/ROBOT of the history (its calibration in force), or a result folder")
    p.add_argument("dataset", help="the check set: a dataset folder (camera with joint readings, or tracker rows)")
    add_db_argument(p)
    p.add_argument("--entry", type=int, help="check against this history entry instead of the one in force")
    p.add_argument("--false-alarm", type=float, default=0.01,
                   help="probability that a check of an unchanged cell says DRIFTED")
    p.add_argument("--tolerance-mm", type=float, default=1.0,
                   help="a check that could not detect a camera (probe) shift of this size says NOT ENOUGH DATA "
                        "instead of STILL GOOD [mm]")
    p.add_argument("--min-poses", type=int, default=4, help="fewer check poses: NOT ENOUGH DATA")
    p.add_argument("--no-refit", action="store_true", help="do not answer a hand-eye drift by a refit")
    p.add_argument("--no-record", action="store_true", help="do not store the check in the history")
    p.add_argument("--date", help="the check's date, ISO 8601 (default: now)")
    p.add_argument("--out", help="also write the check's numbers to this YAML file")
    p.add_argument("--workers", type=int, default=1, help="parallel detector threads")
    p.add_argument("--refine", default="auto", choices=("auto", "edge", "subpix", "contour", "apriltag", "none"),
                   help="marker corner refinement (as fgcal solve)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import fgcal
    from fgcal.cli.progress import progress_for
    from fgcal.errors import InputError
    from fgcal.solvers.drift.drift import CheckOptions

    if args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    opts = CheckOptions(false_alarm=args.false_alarm, min_poses=args.min_poses, tolerance_mm=args.tolerance_mm,
                        refit=not args.no_refit)
    bar = progress_for(args)
    try:
        out = fgcal.check(args.robot, args.dataset, db=args.db, entry=args.entry, options=opts,
                          record=not args.no_record, date=args.date, workers=args.workers, refine=args.refine,
                          progress=bar)
    finally:
        bar.close()
    if args.out:
        from fgcal.io.atomic import atomic_write_text
        from fgcal.io.yamlio import dump_yaml

        atomic_write_text(args.out, dump_yaml({"format": "fgcal-check/1", **out.to_dict()}))
    print("\n".join(out.lines(detail=args.verbose)))
    if out.check_id is not None:
        print(f"recorded as check {out.check_id}" + (f"; hand-eye refit recorded as entry {out.refit_id} (in force)"
                                                      if out.refit_id else ""))
    return out.exit_code
