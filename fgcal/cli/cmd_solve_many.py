"""``fgcal solve-many``: calibrate many datasets, each on its own, in parallel; a result per dataset + a summary."""

from __future__ import annotations

import argparse

HELP = ("Calibrate several dataset folders, each on its own (the same method and options for all), one dask task "
        "per dataset (--workers N local processes, or --scheduler ADDRESS of an existing cluster), and write a folder "
        "with one result folder per dataset (named after the dataset folder), summary.csv, summary.md and "
        "solve-many.json. A dataset that fails does not stop the others. Exit code 1 when a dataset had bad input, "
        "2 when one did not calibrate.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from fgcal.cli.cluster import add_scheduler_argument, add_workers_argument
    from fgcal.cli.cmd_solve import add_solver_arguments

    p.add_argument("datasets", nargs="+", metavar="DATASET", help="dataset folders (with dataset.yaml)")
    p.add_argument("--out", required=True, metavar="DIR", help="batch folder to write")
    p.add_argument("--force", action="store_true", help="replace --out if it is an fgcal batch folder")
    p.add_argument("--method", choices=("graph", "staged"), default="graph",
                   help="joint factor graph or the paper's staged pipeline")
    add_workers_argument(p, "one per dataset")
    add_scheduler_argument(p)
    add_solver_arguments(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from fgcal.cli.cluster import execution_for
    from fgcal.cli.cmd_solve import solver_keywords
    from fgcal.cli.progress import progress_for
    from fgcal.errors import InputError
    from fgcal.experiments.batch import exit_code, solve_many, write_batch
    from fgcal.io.atomic import check_output_folder

    out = check_output_folder(args.out, args.force, "batch", InputError)      # before the solves, not after
    options = solver_keywords(args)
    if args.init != "staged":
        options["init"] = args.init
    bar = progress_for(args)
    try:
        with execution_for(args):
            entries = solve_many(args.datasets, args.method, options, progress=bar)
    finally:
        bar.close()
    write_batch(entries, out, force=args.force)
    if not args.quiet:
        for e in entries:
            r = e.row()
            line = f"{e.name:>20}: {r['verdict'].upper()} ({r['status']}), {e.solve_s:.1f} s"
            print(line + (f": {e.error}" if e.error is not None else ""))
    print(f"wrote {out} ({sum(e.result is not None for e in entries)} of {len(entries)} solved)")
    return exit_code(entries)
