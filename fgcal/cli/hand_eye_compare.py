"""The hand-eye-only branch of ``fgcal compare`` (datasets with tool poses and no joints): OpenCV's closed forms,
each with a reprojection refinement, next to fgcal's staged and graph on one split (fgcal.report.hand_eye)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def run_hand_eye(args: argparse.Namespace, ds: Any, out: Path, progress: Any) -> int:
    """Compare, write the report folder, print one line per method; exit 2 when an fgcal method did not converge."""
    from fgcal.errors import InputError
    from fgcal.experiments.hand_eye import compare_hand_eye
    from fgcal.report.hand_eye import write_hand_eye_report
    from fgcal.solvers.hand_eye.hand_eye_only import check_hand_eye_options

    if args.sizes is not None or args.seed != 0:
        raise InputError("--sizes and --seed (the learning curve) do not apply to a hand-eye-only dataset")
    from fgcal.cli.cmd_solve import solver_keywords

    keywords = solver_keywords(args)
    if getattr(args, "init", "staged") != "staged":
        raise InputError("--init nominal does not apply to a hand-eye-only dataset (the graph starts from staged)")
    comp = compare_hand_eye(ds, workers=args.workers, progress=progress, refine=getattr(args, "refine", "auto"),
                            camera_model=getattr(args, "camera_model", None),
                            split_seed=args.split_seed, options=check_hand_eye_options(keywords))
    progress.close()
    folder = write_hand_eye_report(comp, out, force=args.force)
    if not args.quiet:
        for r in comp.rows:
            v = r.validation
            line = f"{r.name:>26}: {r.status}"
            if v:
                line += (f", validation reprojection {v['reprojection_rms_px']:.3f} px, ΔP "
                         f"{v.get('position_mean_mm', float('nan')):.3f} mm, ΔR "
                         f"{v.get('orientation_mean_deg', float('nan')):.3f} deg")
            print(line)
        print(comp.verdict())
        if args.verbose:
            for n in comp.notes:
                print(f"note: {n}")
    print(f"report: {folder / 'report.html'}")
    if not comp.converged:
        bad = [m for m, r in comp.results.items() if not r.converged]
        print(f"fgcal compare: {', '.join(bad)} did not converge (see the report)", file=sys.stderr)
        return 2
    return 0
