"""``fgcal select-model``: choose the kinematic error model of a dataset with joint readings by held-out validation.

A laser-tracker (measurement) dataset: :func:`fgcal.solvers.core.model_selection.select_model` on its rows, scored by
the held-out position error [mm]. A camera dataset with joint readings: the problem is prepared once (detection,
split), then :func:`fgcal.solvers.camera.camera_model_selection.select_camera_model` on its calibration
configurations, scored by the held-out reprojection RMS [px]. A hand-eye-only dataset (no joints) has no kinematic
model to select: an InputError."""

from __future__ import annotations

import argparse

from fgcal.cli.outputs import add_follow_symlinks

HELP = ("Cross-validate kinematic error models (frames, offsets, dh, poe, +compliance, +gains) on a measurement "
        "(laser-tracker) dataset or a camera dataset with joint readings: grouped k-fold by configuration and "
        "blocked splits that hold out the extreme 20 %% of a joint's range, scored by the held-out position "
        "error [mm] (tracker) or reprojection RMS [px] (camera); print the table and the chosen model (the "
        "smallest within one standard error of the best blocked-CV score) and its prior strength.")


#: what the tasks of ``--workers N`` import on a tracker dataset (cli.main starts their fork server with it)
WORKER_PRELOAD = ("fgcal.solvers.core.model_selection",)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.set_defaults(worker_preload=WORKER_PRELOAD)
    p.add_argument("dataset", help="dataset folder: a 'measurement' (tracker) dataset, or images + joint readings")
    p.add_argument("--models", help="comma-separated candidates (default tracker: frames, offsets, offsets+compliance, "
                                    "dh, dh+compliance, dh+gains, dh+compliance+gains, poe, poe+compliance; "
                                    "opt-in: dh+compliance+periodic x1, dh+compliance+periodic x2, periodic on the "
                                    "joints the data determine); camera: "
                                    "frames, offsets, dh, dh+compliance, poe, poe+compliance)")
    p.add_argument("--prior-scales", help="ridge strengths tried for the chosen model (x the documented prior "
                                          "sigmas; none = no prior, tracker only; default tracker "
                                          "none,1,0.1,0.03,0.01,0.003, camera 1,10,0.1,0.01)")
    from fgcal.cli.cluster import add_scheduler_argument, add_workers_argument

    add_workers_argument(p, "each (model, prior scale) row of the grid")
    add_scheduler_argument(p)
    p.add_argument("--folds", type=int, default=5, help="k of the grouped k-fold")
    p.add_argument("--seed", type=int, default=0, help="seed of the k-fold assignment")
    p.add_argument("--blocked-share", type=float, default=0.2, help="share of a joint's range held out per block")
    p.add_argument("--blocked-joints", default="1,2,3", help="1-based joints whose range extremes are held out")
    p.add_argument("--calibration-only", action="store_true",
                   help="use only the rows of split 'calibration' (default: all rows)")
    p.add_argument("--out", help="write the table + choice to this file (.md or .json)")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    add_follow_symlinks(p)
    p.set_defaults(run=run)


def _scales(text: str) -> tuple[float | None, ...]:
    from fgcal.errors import InputError

    out: list[float | None] = []
    for tok in (t.strip() for t in text.split(",") if t.strip()):
        if tok.lower() == "none":
            out.append(None)
            continue
        try:
            v = float(tok)
        except ValueError:
            raise InputError(f"--prior-scales: expected numbers or 'none', got {tok!r}") from None
        if not v > 0:
            raise InputError(f"--prior-scales: scales must be > 0, got {tok!r}")
        out.append(v)
    return tuple(out)


def _camera(args: argparse.Namespace, ds, joints: tuple[int, ...], progress):  # noqa: ANN001, ANN202
    """The camera branch: prepare the problem once (detection, split), then camera CV on its calibration configs."""
    from fgcal.errors import InputError
    from fgcal.io.dataset import Kind
    from fgcal.kinematics.error_model import split_model_list
    from fgcal.solvers.camera.camera_model_selection import CAMERA_CANDIDATES, CAMERA_PRIOR_SCALES, select_camera_model
    from fgcal.solvers.pipeline import CalibrationRun, InputOptions

    if ds.kind is Kind.HAND_EYE or ds.robot is None:
        raise InputError(f"{ds.root}: select-model needs joint readings and a robot (this is a hand-eye-only "
                         "dataset: there is no kinematic model to select)")
    if args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    if args.calibration_only:
        raise InputError("--calibration-only applies to tracker datasets; a camera selection always uses the "
                         "calibration configurations only")
    scales = _scales(args.prior_scales) if args.prior_scales else CAMERA_PRIOR_SCALES
    if None in scales:
        raise InputError("--prior-scales: 'none' applies to tracker datasets; the camera graph needs a prior > 0")
    models = tuple(split_model_list(args.models)) if args.models else CAMERA_CANDIDATES
    problem = CalibrationRun(ds, InputOptions(workers=args.workers)).problem
    return select_camera_model(problem, models, scales, args.folds, args.seed, joints, args.blocked_share,
                               progress=progress)


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    import fgcal
    from fgcal.cli.cluster import execution_for
    from fgcal.cli.outputs import output_path
    from fgcal.errors import InputError
    from fgcal.io.atomic import atomic_write_text, check_output_file

    out = Path(check_output_file(output_path(args), args.force, InputError, stdout=False)) if args.out else None
    ds = fgcal.load_dataset(args.dataset)
    try:
        joints = tuple(int(j) - 1 for j in args.blocked_joints.split(",") if j.strip())
    except ValueError:
        raise InputError(f"--blocked-joints: expected 1-based joint numbers, got {args.blocked_joints!r}") from None
    progress = None if args.quiet else (lambda msg: print(f"  cross-validated {msg}", flush=True))
    from fgcal.io.dataset import Kind

    # the rows of the grid: --workers processes (importing the selection's module as they start, while this process
    # fits the nominal frames), or --scheduler's cluster
    preload = WORKER_PRELOAD if ds.kind is Kind.TRACKER else ()
    with execution_for(args, preload=preload):
        sel = _select(args, ds, joints, progress)
    text = (sel.markdown() + f"\n\nchosen: {sel.chosen_model} (prior scale {sel.chosen_prior_scale})\n"
            f"why: {sel.reason}\n")
    print(text)
    if out is not None:
        body = json.dumps(sel.to_dict(), indent=2) if out.suffix == ".json" else text
        atomic_write_text(out, body)
        print(f"wrote {out}")
    return 0


def _select(args: argparse.Namespace, ds, joints: tuple[int, ...], progress):  # noqa: ANN001, ANN202
    from fgcal.io.dataset import Kind
    from fgcal.kinematics.error_model import split_model_list
    from fgcal.solvers.core.model_selection import DEFAULT_CANDIDATES, select_model

    if ds.kind is not Kind.TRACKER:
        sel = _camera(args, ds, joints, progress)
    else:
        s = ds.samples
        rows = s.split != "validation" if args.calibration_only else slice(None)
        models = tuple(split_model_list(args.models)) if args.models else DEFAULT_CANDIDATES
        meas = ds.measurement
        sel = select_model(ds.robot, s.joints[rows], s.measured[rows], s.pose_id[rows], meas.type,
                           *meas.whitening_sigmas(), models,
                           _scales(args.prior_scales or "none,1,0.1,0.03,0.01,0.003"), args.folds, args.seed,
                           joints, args.blocked_share, T_tool_probe0=ds.initial.get("T_tool_probe"),
                           progress=progress)
    return sel
