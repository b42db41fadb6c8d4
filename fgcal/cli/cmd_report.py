"""``fgcal report``: render the report of saved result folders (no dataset needed)."""

from __future__ import annotations

import argparse

HELP = ("Render a report (report.md, self-contained report.html, figures, CSV/JSON) for one or more saved result "
        "folders written by `fgcal solve` / `fgcal compare` (results/<method>/). Per-pose errors, learning curves "
        "and repeatability need the dataset: use `fgcal compare` for those.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("results", nargs="+", metavar="RESULT_DIR", help="result folder(s) (calibration.yaml, ...)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="report folder to write (default: RESULT_DIR/report of the first result)")
    p.add_argument("--force", action="store_true", help="replace an existing report folder")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fgcal.io.atomic import check_output_folder
    from fgcal.records.comparison import comparison_from_results
    from fgcal.records.result import load_result
    from fgcal.report import ReportError, write_report

    out = check_output_folder(Path(args.out) if args.out else Path(args.results[0]) / "report", args.force,
                              "report", ReportError)
    results = [load_result(r) for r in args.results]
    methods = [r.method for r in results]
    if len(set(methods)) != len(methods):
        raise ReportError(f"two result folders of the same method ({', '.join(methods)}); give one per method")
    comp = comparison_from_results(results, title=f"fgcal report: {', '.join(Path(r).name for r in args.results)}",
                                   info={"results": ", ".join(str(Path(r)) for r in args.results)},
                                   folders={res.method: str(r) for res, r in zip(results, args.results, strict=True)})
    folder = write_report(comp, out, force=args.force, save_results=False)
    print(f"report: {folder / 'report.html'}")
    return 0
