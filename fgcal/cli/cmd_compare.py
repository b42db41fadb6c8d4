"""``fgcal compare``: both methods on one dataset, same detections and split -> a comparison report folder."""

from __future__ import annotations

import argparse
import sys

HELP = ("Calibrate a dataset with the paper's staged pipeline and the joint factor graph on the same detections "
        "and calibration/validation split, and write a report folder (report.md, self-contained report.html, "
        "figures/*.png, data/*.csv, summary.json, results/<method>/). Errors in mm / deg, reprojection in px. "
        "Laser-tracker (measurement) datasets: the nominal model (frames fitted only), the staged tracker baseline "
        "and the tracker graph on one split, errors vs. the tracker.")


#: what the tasks of ``--workers N`` import (the workers import it as they start: cli.main starts their fork server):
#: compare's module and the solvers its tasks run (the command itself, which runs no solve on N > 1, does not import
#: them; without them here each worker imported them, 0.4 s CPU, at its first task: docs/speed.md section 15).
#: Not matplotlib: 0.4 s CPU more in the fork server, whose imports already take about as long as the command's own
#: before its first task (docs/speed.md sections 12, 15); each worker imports it at its first figure.
WORKER_PRELOAD = ("fgcal.experiments.compare", "fgcal.solvers.camera.staged", "fgcal.solvers.camera.graph",
                  "fgcal.solvers.core.outliers")

#: what the learning-curve tasks of a tracker dataset import (the workers, as they start, while this process runs
#: the main solves; their fork server, started before the dataset was read, has the camera solvers' modules)
TRACKER_PRELOAD = ("fgcal.experiments.tracker",)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.set_defaults(worker_preload=WORKER_PRELOAD)
    p.add_argument("dataset", help="dataset folder (dataset.yaml, samples.csv, images/ or corners.csv)")
    p.add_argument("--out", required=True, metavar="DIR", help="report folder to write")
    p.add_argument("--force", action="store_true", help="replace an existing report folder")
    from fgcal.cli.cluster import add_scheduler_argument, add_workers_argument
    from fgcal.cli.cmd_solve import add_camera_model_argument, add_solver_arguments

    add_workers_argument(p, "the main solve and the learning-curve points")
    add_scheduler_argument(p)
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the order in which calibration poses enter the learning-curve subsets")
    p.add_argument("--split-seed", type=int, default=None,
                   help="re-split calibration / validation configurations at random with this seed "
                        "(default: the split column of samples.csv; tracker datasets without one: seed 0, 80 %% "
                        "calibration)")
    p.add_argument("--no-learning-curve", action="store_true",
                   help="skip the learning curve (one solve per method only)")
    p.add_argument("--sizes", default=None, metavar="N,N,...",
                   help="learning-curve calibration-set sizes (default: the paper's S = 6, 10, ..., 70; tracker "
                        "datasets: 10, 20, 50, 100, 200, 500 configurations; capped at the number of calibration "
                        "poses, plus the full set)")
    p.add_argument("--refine", "--corner-refine", dest="refine", default="auto",
                   choices=("auto", "edge", "subpix", "contour", "apriltag", "none"),
                   help="marker corner refinement; auto: the measured default of the target type (as fgcal solve)")
    add_camera_model_argument(p)
    add_solver_arguments(p)   # the same solve options as fgcal solve, for every method and the learning curve
    p.set_defaults(run=run)


def parse_sizes(text: str | None) -> tuple[int, ...] | None:
    """``"6,10,20"`` -> (6, 10, 20); None stays None (the paper's S)."""
    from fgcal.errors import InputError

    if text is None:
        return None
    try:
        sizes = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise InputError(f"--sizes: expected comma-separated integers like 6,10,20, got {text!r}") from None
    if not sizes or min(sizes) < 1:
        raise InputError(f"--sizes: expected positive integers, got {text!r}")
    return sizes


def run(args: argparse.Namespace) -> int:
    import fgcal
    from fgcal.cli.cmd_solve import solver_keywords
    from fgcal.cli.progress import progress_for
    from fgcal.errors import InputError
    from fgcal.io.atomic import check_output_folder
    from fgcal.report import ReportError

    out = check_output_folder(args.out, args.force, "report", ReportError)   # before the solves, not after
    if args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    progress = progress_for(args)
    ds = fgcal.load_dataset(args.dataset)
    from fgcal.io.dataset import Kind

    if ds.kind is Kind.TRACKER:     # its learning-curve points on --workers processes (or --scheduler's cluster)
        from contextlib import nullcontext

        from fgcal.cli.cluster import execution_for

        # its main solves run here: without a learning curve there are no tasks for a cluster
        with nullcontext() if args.no_learning_curve else execution_for(args, preload=TRACKER_PRELOAD):
            return run_tracker(args, ds, out, progress)
    if ds.kind is Kind.HAND_EYE:      # hand-eye only (tool poses): OpenCV's closed forms next to fgcal's
        from fgcal.cli.hand_eye_compare import run_hand_eye

        return run_hand_eye(args, ds, out, progress)
    given_sizes = parse_sizes(args.sizes)
    keywords = solver_keywords(args)
    from fgcal.cli.cluster import execution_for, figure_renderer

    # the main solve and the learning-curve points: --workers processes, started now (their fork server runs since
    # the command's start, cli.main), so that they register while this process imports what it needs and prepares
    # the problem (docs/speed.md section 15)
    with execution_for(args, preload=WORKER_PRELOAD, idle=warm_figures):   # on a worker done with its solves
        from fgcal.experiments.compare import PAPER_SIZES, compare
        from fgcal.report import write_report
        from fgcal.solvers.core.model_choice import wants_auto
        from fgcal.solvers.pipeline import CalibrationRun, InputOptions, SolveOptions

        sizes = given_sizes or PAPER_SIZES
        run_ = CalibrationRun(ds, InputOptions(args.workers, args.refine, args.split_seed, args.camera_model),
                              progress)
        auto = wants_auto(keywords)     # the model chosen once by camera CV, used by every graph solve
        options = SolveOptions.from_keywords(args.init, **{k: v for k, v in keywords.items()
                                                           if not (auto and k == "model")})
        problem, info = run_.problem, run_.info
        selection = None
        if auto:
            from fgcal.solvers.pipeline import choose_camera_model

            options, selection = choose_camera_model(problem, options)
        facts = {"dataset": str(ds.root), "split": "samples.csv" if args.split_seed is None else
                 f"random, seed {args.split_seed}", **{k: v for k, v in info.items()
                                                        if isinstance(v, int | float | str)}}
        comp = compare(problem, learning_curve_sizes=None if args.no_learning_curve else sizes, seed=args.seed,
                       progress=progress, title=f"fgcal compare: {ds.root.name}", info=facts, options=options)
        progress.close()
        if selection is not None and "graph" in comp.runs:
            comp.runs["graph"].result.set_model_selection(selection)
        # the figures drawn on the workers (while this process writes the tables and results)
        folder = write_report(comp, out, force=args.force, render=figure_renderer())
    if not args.quiet:
        ref = comp.accuracy_reference
        for m, r in comp.runs.items():
            v = r.result.get_verdict()
            line = f"{m:>7}: {r.result.status}" if v.ok else f"{m:>7}: {v.status.upper()} (solver: {r.result.status})"
            if ref and ref in r.accuracy:
                a = r.accuracy[ref]
                line += (f", validation vs {ref}: ΔP {a['position_mean_mm']:.3f} mm, "
                         f"ΔR {a['orientation_mean_deg']:.3f} deg")
            line += f", {r.wall_s:.1f} s"
            print(line)
        if args.verbose:
            for n in comp.notes:
                print(f"note: {n}")
            for name, why in problem.skipped:
                print(f"skipped {name}: {why}")
    return _finish(comp, folder)


def warm_figures() -> None:
    """What a worker runs when compare's solves have nothing left for it: matplotlib and a first figure
    (``fgcal.report.figures.warm_up``), before the report's figures come (by reference: this module is light)."""
    from fgcal.report.figures import warm_up

    warm_up()


def run_tracker(args: argparse.Namespace, ds, out, progress) -> int:  # noqa: ANN001 - Dataset, Path, StageProgress
    """The tracker branch of ``fgcal compare``: nominal / staged / graph, report, one line per model."""
    from fgcal.experiments.tracker import TRACKER_SIZES, compare_tracker
    from fgcal.report import write_report

    sizes = parse_sizes(args.sizes) or TRACKER_SIZES
    from fgcal.cli.cmd_solve import solver_keywords
    from fgcal.errors import InputError

    if args.init != "staged" or args.refine != "auto" or args.camera_model is not None:
        raise InputError("--init, --refine and --camera-model do not apply to a laser-tracker dataset")
    comp = compare_tracker(ds, split_seed=args.split_seed, learning_curve_sizes=None if args.no_learning_curve
                           else sizes, seed=args.seed, progress=progress, info={"dataset": str(ds.root)},
                           **solver_keywords(args))
    progress.close()
    folder = write_report(comp, out, force=args.force)
    if not args.quiet:
        first = next(iter(comp.runs.values()))
        lines = [(m, r.result.status, r.accuracy.get("tracker"), r.wall_s) for m, r in comp.runs.items()]
        lines.append(("nominal", "frames fitted", first.accuracy.get("nominal"), comp.nominal_wall_s))
        for m, status, a, wall in lines:
            line = f"{m:>7}: {status}"
            if a:
                line += (f", validation vs tracker: ΔP {a['position_mean_mm']:.3f} mm "
                         f"(RMS {a['position_rms_mm']:.3f}), ΔR {a['orientation_mean_deg']:.4f} deg")
            print(line + f", {wall:.1f} s")
        if args.verbose:
            for n in comp.notes:
                print(f"note: {n}")
    return _finish(comp, folder)


def _finish(comp, folder) -> int:  # noqa: ANN001 - Comparison, Path
    """Print where the report is; exit code 2 when a method did not converge or is not identifiable."""
    print(f"report: {folder / 'report.html'}")
    if not comp.converged:
        bad = [m for m, r in comp.runs.items() if not r.result.converged]
        print(f"fgcal compare: {', '.join(bad)} did not converge (see the report)", file=sys.stderr)
    for line in comp.verdict_lines():       # not identifiable is as loud as not converged
        print(f"fgcal compare: {line}", file=sys.stderr)
    return 0 if comp.converged and comp.calibrated else 2
