"""``fgcal solve``: calibrate a dataset with the staged baseline or the joint graph; write a result folder."""

from __future__ import annotations

import argparse
import contextlib
import math

HELP = ("Calibrate a dataset folder and write a result folder (robot.yaml, calibration.yaml, residuals.csv, "
        "report.md). Detection runs in parallel and is cached in DATASET/.fgcal-cache. Exit code 2 when the "
        "verdict is not CALIBRATED: the solve did not converge, its parameters are not all identifiable, or the "
        "data refute it (NOT TRUSTED: held-out images, the nominal robot, the marker scale; docs/trust.md).")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", help="dataset folder (with dataset.yaml)")
    p.add_argument("--method", choices=("graph", "staged"), default="graph",
                   help="joint factor graph or the paper's staged pipeline")
    p.add_argument("--out", required=True, help="result folder to write")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    from fgcal.cli.cluster import add_scheduler_argument, add_workers_argument

    add_workers_argument(p, "--bootstrap runs")
    add_scheduler_argument(p)
    p.add_argument("--refine", "--corner-refine", dest="refine", default="auto",
                   choices=("auto", "edge", "subpix", "contour", "apriltag", "none"),
                   help="marker corner refinement; auto: the measured default of the target type (docs/vision.md)")
    p.add_argument("--split-seed", type=int, help="re-split calibration/validation configurations with this seed")
    add_camera_model_argument(p)
    p.add_argument("--bootstrap", type=int, metavar="N",
                   help="also solve N bootstrap resamplings of the calibration configurations (pose_ids) and report "
                        "the run-to-run spread of the parameters and of the predicted tool position next to the "
                        "covariance's (costs N solves)")
    p.add_argument("--history", metavar="ROBOT",
                   help="on success (verdict CALIBRATED) add the result to this robot's history (CELL/ROBOT; "
                        "docs/history.md)")
    p.add_argument("--db", help="history file for --history (default: $FGCAL_HISTORY, else the XDG data dir)")
    add_solver_arguments(p)
    p.set_defaults(run=run)


def add_camera_model_argument(p: argparse.ArgumentParser) -> None:
    """``--camera-model`` (fgcal solve, compare, detect): the lens model of intrinsics fgcal calibrates."""
    p.add_argument("--camera-model", choices=("pinhole-radtan", "rational", "fisheye", "auto"), default=None,
                   help="lens model of the intrinsics calibrated from calibration/ board images (docs/vision.md): "
                        "pinhole-radtan (k1 k2 p1 p2 k3), rational (k1..k6, p1 p2), fisheye (equidistant k1..k4) or "
                        "auto (the one with the lowest held-out reprojection, grouped CV over the board images); "
                        "default: pinhole-radtan, or the camera given in dataset.yaml")


def add_solver_arguments(p: argparse.ArgumentParser) -> None:
    """The solve options (``fgcal solve`` and ``fgcal compare``). Every default is None: an option the user
    did not give is not passed, so the solver's own default applies and a given option that does not apply to
    the dataset or method is an error instead of being ignored."""
    p.add_argument("--init", choices=("staged", "nominal", "hand-eye"), default="staged",
                   help="graph initialisation (default: %(default)s)")
    intr = p.add_mutually_exclusive_group()
    intr.add_argument("--estimate-intrinsics", dest="estimate_intrinsics", action="store_const", const=True,
                      help="graph: estimate the camera intrinsics (default: only when fgcal calibrated them from "
                           "calibration/ ChArUco images, with that calibration's sigma as the prior)")
    intr.add_argument("--fixed-intrinsics", dest="estimate_intrinsics", action="store_const", const=False,
                      help="graph: keep the intrinsics fixed")
    p.add_argument("--fixed-marker-map", action="store_true", help="keep the nominal marker map (both methods)")
    p.add_argument("--fixed-joints", action="store_true", help="graph: take the joint readings as exact")
    p.add_argument("--pixel-sigma", type=float, help="corner noise [px] (default: dataset.yaml noise.pixel_sigma)")
    p.add_argument("--joint-sigma-deg", type=float,
                   help="encoder noise [deg] (default: dataset.yaml noise.joint_sigma)")
    p.add_argument("--loss", choices=("huber", "cauchy", "none"), help="per-corner robust loss (default: huber)")
    p.add_argument("--loss-k", type=float, help="robust loss threshold [sigmas] (default: 3)")
    p.add_argument("--max-iterations", type=int, help="Levenberg-Marquardt iteration limit (default: 100; the "
                                                      "staged identification: 20)")
    p.add_argument("--estimate-target-scale", action="store_true",
                   help="graph: estimate the printed markers' scale, with the robot's nominal dimensions as the "
                        "metric reference (see --robot-dimension-sigma-mm)")
    p.add_argument("--robot-dimension-sigma-mm", type=float,
                   help="prior std of the twists' v components [mm] with --estimate-target-scale (default: 2)")
    p.add_argument("--model", help="kinematic error model (docs/error-models.md): frames, offsets, dh, poe, with "
                                   "+compliance, +gains; 'auto': chosen by cross-validation on the calibration rows "
                                   "(tracker) or configurations (camera graph) (default: camera graph dh for "
                                   "all-revolute robots, else poe; tracker dh+compliance, dh when the robot file has "
                                   "no mass model)")
    noise = p.add_mutually_exclusive_group()
    noise.add_argument("--estimate-noise", dest="estimate_noise", action="store_const", const=True,
                       help="graph: estimate the corner / encoder / tool-pose sigmas from the residuals (iterated "
                            "variance components, docs/noise-estimation.md) and re-solve with them; neither flag: "
                            "the solver's default — the camera graph estimates them and keeps the estimate only "
                            "when cross-validation on the calibration configurations prefers it (docs/trust.md); "
                            "hand-eye-only and tracker solves keep the declared sigmas")
    noise.add_argument("--no-estimate-noise", dest="estimate_noise", action="store_const", const=False,
                       help="graph: use the declared sigmas as they are")
    p.add_argument("--tool-pose-prior", choices=["auto", "declared", "cv"], default=None,
                   help="hand-eye-only graph: the reported tool poses' prior sigma from dataset.yaml (declared; 0 "
                        "holds them) or chosen by grouped k-fold CV on the calibration images (cv); default auto: "
                        "declared when dataset.yaml declares noise.tool_sigma_m/_rad, else cv (docs/hand-eye.md)")
    p.add_argument("--no-outlier-rejection", action="store_true",
                   help="graph: no corner gating by the staged solution, refit or marker rejection (the robust "
                        "loss alone; docs/reliability-solvers.md)")


def solver_keywords(args: argparse.Namespace) -> dict:
    """The solve options the user gave, as keyword options of :func:`fgcal.solve` (SI units)."""
    from fgcal.errors import InputError

    opts: dict = {}
    if args.fixed_marker_map:
        opts["estimate_marker_map"] = False
    if args.fixed_joints:
        opts["estimate_joints"] = False
    if args.estimate_intrinsics is not None:
        opts["estimate_intrinsics"] = args.estimate_intrinsics
    for key in ("loss", "loss_k", "max_iterations"):
        if getattr(args, key) is not None:
            opts[key] = getattr(args, key)
    if args.pixel_sigma is not None:
        opts["pixel_sigma_px"] = args.pixel_sigma
    if getattr(args, "estimate_noise", None) is not None:
        opts["estimate_noise"] = args.estimate_noise
    if getattr(args, "tool_pose_prior", None) is not None:
        opts["tool_pose_prior"] = args.tool_pose_prior
    if getattr(args, "no_outlier_rejection", False):
        opts["outliers"] = None
    if getattr(args, "model", None) is not None:
        opts["model"] = args.model
    if getattr(args, "bootstrap", None) is not None:
        opts["bootstrap"] = args.bootstrap
    if args.joint_sigma_deg is not None:
        opts["joint_sigma_rad"] = math.radians(args.joint_sigma_deg)
    if args.estimate_target_scale:
        opts["estimate_target_scale"] = True
        opts["twist_prior_sigma_v_m"] = (2.0 if args.robot_dimension_sigma_mm is None
                                         else args.robot_dimension_sigma_mm) * 1e-3
    elif args.robot_dimension_sigma_mm is not None:
        raise InputError("--robot-dimension-sigma-mm applies only with --estimate-target-scale")
    return opts


def run(args: argparse.Namespace) -> int:
    import fgcal
    from fgcal.cli.progress import progress_for
    from fgcal.errors import InputError
    from fgcal.io.atomic import check_output_folder
    from fgcal.records.result import ResultError

    out = check_output_folder(args.out, args.force, "result", ResultError)   # before the solve, not after
    if args.history:
        from fgcal.io.history_db import parse_robot_id

        parse_robot_id(args.history)          # a bad robot id is an error before the solve
    elif args.db:
        raise InputError("--db applies only with --history")
    if args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    ds = fgcal.load_dataset(args.dataset)
    options = solver_keywords(args)   # only what the user gave: an option that does not apply is an error
    bar = progress_for(args)
    from fgcal.cli.cluster import execution_for

    if args.scheduler and not options.get("bootstrap"):
        raise InputError("--scheduler applies with --bootstrap N (its runs are what runs on a cluster)")
    try:
        # the bootstrap runs (if any) are tasks: --workers processes after the detection, or --scheduler's cluster
        with execution_for(args) if options.get("bootstrap") else contextlib.nullcontext():
            res = fgcal.solve(ds, args.method, workers=args.workers, progress=bar, refine=args.refine,
                              split_seed=args.split_seed, init=args.init, camera_model=args.camera_model, **options)
    finally:
        bar.close()
    res.save(out, force=args.force)
    print(summary_line(res, out))
    if args.verbose:
        print(res.summary_markdown())
    verdict = res.get_verdict()          # not converged and not identifiable are equally loud: exit 2
    if args.history and verdict.ok:
        e = fgcal.history.add(out, args.history, args.db, dataset=args.dataset)
        print(f"added to the history of {e.robot} as entry {e.id} ({e.date_utc})")
    elif args.history:
        print(f"fgcal solve: not added to the history of {args.history}: the verdict is {verdict.status}",
              file=__import__("sys").stderr)
    if not verdict.ok:
        todo = next((a for a in verdict.advice if a), "")
        print(f"fgcal solve: {verdict.headline()}" + (f"; to do: {todo}" if todo else ""),
              file=__import__("sys").stderr)
    return verdict.exit_code


def summary_line(res, out) -> str:  # noqa: ANN001
    m = res.metrics
    parts = [f"{res.method}: {res.get_verdict().status.upper()} (solver: {res.status})"]
    if res.reprojection_rms_px is not None:
        parts.append(f"reprojection RMS {res.reprojection_rms_px:.3f} px")
    if res.validation_reprojection_rms_px is not None:
        parts.append(f"validation reprojection RMS {res.validation_reprojection_rms_px:.3f} px")
    t, v = res.accuracy("measured"), res.accuracy("truth")
    if t is not None:
        # hand-eye only: the reported pose vs each held-out image's own PnP (its PnP noise included)
        label = "validation ΔP (reported pose vs single-image PnP)" if res.robot is None else "validation ΔP"
        parts.append(f"{label} mean {t.position_mean_mm:.3f} mm (RMS {t.position_rms_mm:.3f}, max "
                     f"{t.position_max_mm:.3f}), ΔR mean {t.orientation_mean_deg:.4f} deg")
    if v is not None:
        parts.append(f"validation vs truth ΔP {v.position_mean_mm:.3f} mm, ΔR {v.orientation_mean_deg:.4f} deg")
    verdict = res.get_verdict()
    if verdict.predicted_position_error_mm is not None:
        parts.append(f"predicted validation ΔP {verdict.predicted_position_error_mm:.3f} mm")
    from fgcal.records.digest import marker_corner_scale_text

    mcs = marker_corner_scale_text(res.camera_evaluation.marker_corner_scale)
    if mcs:
        parts.append(f"marker-corner scale {mcs}")
    chosen = [f"{c.what} {c.chosen}" for c in res.choices]
    if chosen:
        parts.append("chosen by cross-validation: " + ", ".join(chosen))
    if "bootstrap" in m:
        parts.append(f"run-to-run {m['bootstrap']['position_spread_mean_mm']:.3f} mm "
                     f"({m['bootstrap']['n_runs']} bootstrap runs)")
    if res.skipped:
        n_img, n_feat = m.get("n_images_skipped"), m.get("n_images_with_features_dropped")
        parts.append(f"{len(res.skipped)} item(s) skipped" if n_img is None else
                     f"{n_img} image(s) skipped" + (f", {n_feat} image(s) with features dropped" if n_feat else ""))
    return "; ".join(parts) + f" -> {out}"
