"""``fgcal plan``: calibration poses that are visible and informative; the next best poses; how many are needed."""

from __future__ import annotations

import argparse
import math

HELP = ("Plan calibration poses for a cell (a dataset folder with camera: and initial: hand-eye poses, or a "
        "simulation config): feasible configurations (target in view, enough markers seen squarely and large "
        "enough, inside limits, away from singularities), chosen D- or A-optimally for the error model and the "
        "hand-eye, in a short joint-space tour. Writes OUT/poses.csv, OUT/plan.yaml and OUT/plan.png.")


#: most candidates one plan samples (10x the default): each costs ~6 kB and ~4 ms (measured 2026-12-24 on AMD EPYC,
#: 2 loaded cores: 20,000 candidates 345 MB peak, 80 s), so 200,000 are ~1.4 GB and ~15 min
MAX_CANDIDATES = 200_000
#: most poses one plan chooses (-n, --max-poses)
MAX_POSES = 1000
#: documented bounds of the numeric options: dest -> (low, high, integer); checked before any work
BOUNDS: dict[str, tuple[float | None, float | None, bool]] = {
    "n_poses": (1, MAX_POSES, True), "target_mm": (1e-6, 1e4, False), "candidates": (1, MAX_CANDIDATES, True),
    "ik_candidates": (0, MAX_CANDIDATES, True), "seed": (0, 2**32 - 1, True), "max_poses": (1, MAX_POSES, True),
    "min_markers": (1, 10_000, True), "max_view_angle_deg": (1e-3, 90.0, False), "min_marker_px": (0.0, 1e4, False),
    "margin_px": (-1e4, 1e4, False), "min_distance_m": (0.0, 1e3, False), "min_singular_value": (0.0, 1e3, False),
    "pixel_sigma": (1e-6, 1e3, False), "dwell": (0.0, 3600.0, False), "joint_speed_deg_s": (1e-3, 3600.0, False),
}


def _floats(text: str, what: str) -> list[float]:
    from fgcal import validate
    from fgcal.errors import InputError

    parts = text.replace(",", " ").split()
    if len(parts) > 1000:
        raise InputError(f"{what}: {len(parts)} numbers, expected a few (one or two per joint)")
    try:
        values = [float(x) for x in parts]
    except ValueError:
        raise InputError(f"{what}: expected numbers separated by commas or spaces, got {validate.show(text)}") from None
    return [validate.number(v, what, InputError, low=-1e6, high=1e6) for v in values]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("cell", nargs="?", help="dataset folder / dataset.yaml (camera:, target:, initial: T_base_cam + "
                                           "T_tool_target or T_base_target + T_tool_cam) or a simulation config "
                                           "(fgcal-sim/1); not with --check")
    p.add_argument("--check", metavar="ROBOT",
                   help="plan verification poses for a drift check of this robot's calibration in force (history; "
                        "docs/history.md) instead of calibration poses: the -n poses most sensitive to a bumped "
                        "camera / target, the intrinsics, joint offsets and link lengths, inside the joint ranges of "
                        "the calibration's dataset unless --limits-deg / --q-center-deg say otherwise (writes "
                        "OUT/poses.csv and OUT/check_plan.yaml)")
    p.add_argument("--db", help="history file for --check (default: $FGCAL_HISTORY, else the XDG data dir)")
    how = p.add_mutually_exclusive_group(required=True)
    how.add_argument("-n", "--n-poses", type=int, help="number of poses to plan (with --existing: to add)")
    how.add_argument("--target-mm", type=float,
                     help="plan as few poses as reach this predicted mean validation tool-position error [mm]")
    p.add_argument("--out", required=True, help="folder to write poses.csv, plan.yaml and plan.png into")
    p.add_argument("--force", action="store_true", help="replace files in --out")
    p.add_argument("--existing", help="dataset whose calibration configurations are already recorded: plan the "
                                      "next best poses to add and report the predicted gain")
    p.add_argument("--model", default="default",
                   help="error model to calibrate (docs/error-models.md: frames, offsets, dh, poe, +compliance...; "
                        "default: fgcal solve's default for the robot — dh for all-revolute robots, else poe)")
    p.add_argument("--criterion", choices=("D", "A"), default="D",
                   help="D: log det of the information; A: predicted mean squared validation position error")
    p.add_argument("--candidates", type=int, help="feasible candidate configurations to sample (default: 20000; "
                                                  f"with --check 3000; at most {MAX_CANDIDATES}: ~6 kB each)")
    p.add_argument("--ik-candidates", type=int, default=0,
                   help="of the candidates, how many to make from target poses in the camera's view solved by IK")
    p.add_argument("--no-exchange", action="store_true", help="greedy selection only")
    p.add_argument("--seed", type=int, default=0, help="sampling seed")
    p.add_argument("--max-poses", type=int, default=100, help="--target-mm: largest plan to consider")
    p.add_argument("--min-markers", type=int, default=None,
                   help="markers (saddle boards: corners) that must be seen in every pose (default: the simulation "
                        "config's configurations.min_markers, else 2)")
    p.add_argument("--max-view-angle-deg", type=float, default=None,
                   help="marker normal vs line of sight [deg] (default 45 for markers with edge corners, whose "
                        "scale error grows fast beyond it, docs/planning.md; 60 otherwise)")
    p.add_argument("--no-scale-noise", action="store_true",
                   help="treat corners as white noise (do not add the edge fit's measured marker-scale error)")
    p.add_argument("--min-marker-px", type=float, default=15.0, help="smallest projected marker side [px]")
    p.add_argument("--margin-px", type=float, default=20.0, help="margin of the whole target to the image edge [px]")
    p.add_argument("--partial-views", action="store_true",
                   help="accept views that show only part of the target (large ChArUco / chessboard boards)")
    p.add_argument("--min-distance-m", type=float, default=0.2, help="smallest camera-target distance [m]")
    p.add_argument("--min-singular-value", type=float, default=0.02,
                   help="smallest singular value of the space Jacobian (singularity distance)")
    p.add_argument("--workspace-box-m", help="xmin,ymin,zmin,xmax,ymax,zmax [m] the tool must stay in (base frame)")
    p.add_argument("--limits-deg", help="narrower joint limits lo1,hi1,lo2,hi2,... [deg]")
    p.add_argument("--q-center-deg", help="sample around this configuration [deg] (with --q-spread-deg)")
    p.add_argument("--q-spread-deg", help="± range around --q-center-deg [deg]")
    p.add_argument("--corner-noise", help="corner noise: 'constant' (the cell's pixel sigma for every corner) or a "
                                          "refinement method (edge, subpix, ...: that detector's measured noise by "
                                          "marker size and obliqueness); default: edge for image datasets / "
                                          "configs, constant for corner-level ones")
    p.add_argument("--pixel-sigma", type=float, help="constant corner noise [px] (default: the cell's noise)")
    prog = p.add_argument_group("robot programs (docs/real-robot.md)")
    prog.argument_default = argparse.SUPPRESS    # not set unless given (the help names each default)
    prog.add_argument("--program", action="append", choices=("urscript", "ros-trajectory", "csv"),
                      help="also write a program that visits the poses and stands still at each: OUT/program.script "
                           "(URScript movej list), OUT/trajectory.yaml (trajectory_msgs/JointTrajectory), "
                           "OUT/program.csv; repeat for several")
    prog.add_argument("--dwell", type=float, help="program: still time at each pose [s] (default 2)")
    prog.add_argument("--joint-speed-deg-s", type=float,
                      help="program: joint speed [deg/s] for every joint (default: 25 %% of the robot file's rated "
                           "velocities, or 20 deg/s without them)")
    prog.add_argument("--ros-joint-names", help="program: the controller's joint names in the robot file's order, "
                                                "comma separated (default: each name + _joint, as ur_description)")
    p.set_defaults(run=run)


def _box(args: argparse.Namespace, cell, hints: dict):  # noqa: ANN001, ANN202
    import numpy as np

    from fgcal.errors import InputError
    from fgcal.plan import sampling_box

    n = cell.robot.n_joints
    limits = None
    if args.limits_deg:
        v = _floats(args.limits_deg, "--limits-deg")
        if len(v) != 2 * n:
            raise InputError(f"--limits-deg: expected {2 * n} numbers (lower, upper per joint), got {len(v)}")
        limits = np.radians(np.reshape(v, (n, 2)))
    centre, spread = hints.get("q_center"), hints.get("q_spread")
    if args.q_center_deg or args.q_spread_deg:
        if not (args.q_center_deg and args.q_spread_deg):
            raise InputError("give --q-center-deg and --q-spread-deg together")
        centre = np.radians(_floats(args.q_center_deg, "--q-center-deg"))
        spread = np.radians(_floats(args.q_spread_deg, "--q-spread-deg"))
    try:
        return sampling_box(cell, centre, spread, limits)
    except InputError as exc:       # name where the ranges came from
        given = [f for f, v in (("--limits-deg", args.limits_deg), ("--q-center-deg / --q-spread-deg",
                                                                     args.q_center_deg)) if v]
        if hints.get("q_center") is not None and not args.q_center_deg:
            given.append(f"{args.cell or args.check}: the cell's q_center / q_spread")
        raise InputError(f"{' and '.join(given) or 'the joint ranges'}: {exc}") from None


def _program_options(args: argparse.Namespace):  # noqa: ANN202
    """The program options given (an error when given without --program)."""
    from fgcal.errors import InputError
    from fgcal.plan.program import ProgramOptions

    given = {k: getattr(args, k) for k in ("dwell", "joint_speed_deg_s", "ros_joint_names") if hasattr(args, k)}
    if given and not getattr(args, "program", None):
        raise InputError(f"--{next(iter(given)).replace('_', '-')} applies to the programs: add --program")
    kw: dict = {}
    if "dwell" in given:
        kw["dwell_s"] = given["dwell"]
        kw["settle_s"] = min(ProgramOptions.settle_s, given["dwell"] / 4)
    if "joint_speed_deg_s" in given:
        kw.update(speed_fraction=None, joint_speed_rad_s=math.radians(given["joint_speed_deg_s"]))
    if "ros_joint_names" in given:
        kw["ros_joint_names"] = tuple(n.strip() for n in given["ros_joint_names"].split(",") if n.strip())
    return ProgramOptions(**kw)


def run_check_plan(args: argparse.Namespace) -> int:
    """``fgcal plan --check ROBOT -n N``: verification poses for a drift check (fgcal.plan.check_poses)."""
    from pathlib import Path

    import fgcal
    from fgcal.errors import InputError
    from fgcal.io.atomic import atomic_write_text
    from fgcal.io.yamlio import dump_yaml
    from fgcal.plan import Feasibility
    from fgcal.plan.check_poses import CheckPlanOptions, check_cell, plan_check_poses

    if args.n_poses is None or args.existing or args.target_mm is not None:
        raise InputError("--check plans -n N verification poses (not with --target-mm or --existing)")
    out = Path(args.out)
    files = [out / "poses.csv", out / "check_plan.yaml"]
    if any(f.exists() for f in files) and not args.force:
        raise InputError(f"{out} already holds a check plan; pass --force to replace it")
    import numpy as np

    entry, result = fgcal.history.calibration_for(args.check, args.db)
    cell = check_cell(result)
    hints = {}
    joint_range = entry.record.get("calibration_joint_range_rad")   # default: inside the calibrated region
    if joint_range and not args.limits_deg:
        lim = np.asarray(joint_range, float)
        hints = {"q_center": lim.mean(axis=1), "q_spread": (lim[:, 1] - lim[:, 0]) / 2}
    angle = args.max_view_angle_deg if args.max_view_angle_deg is not None else 60.0
    rules = Feasibility(2 if args.min_markers is None else args.min_markers, math.radians(angle), args.min_marker_px,
                        target_margin_px=args.margin_px,
                        min_distance_m=args.min_distance_m, min_singular_value=args.min_singular_value,
                        whole_target=not args.partial_views)
    plan = plan_check_poses(result, args.n_poses, CheckPlanOptions(
        n_candidates=args.candidates or 3000, rules=rules, box=_box(args, cell, hints), seed=args.seed,
        exchange=not args.no_exchange))
    out.mkdir(parents=True, exist_ok=True)
    plan.write_csv(files[0])
    atomic_write_text(files[1], dump_yaml({"format": "fgcal-check-plan/1", "robot": args.check,
                                           "calibration_entry": entry.id, **plan.summary()}))
    det = plan.detectable
    cam = det.get("camera", {})
    print(f"planned {len(plan.Q)} check poses for {args.check} (entry {entry.id}) from {plan.n_candidates} feasible "
          "candidates: they detect (90 % power, 1 % false alarms) a camera shift of "
          f"{cam.get('translation_mm', 0):.3f} "
          f"mm / {cam.get('rotation_deg', 0):.4f}°, fx {det.get('intrinsics', {}).get('fx_px', float('nan')):.3f} px, "
          f"a joint offset of {min(v['offset_mrad'] for k, v in det.items() if k.startswith('offset:')):.3f}"
          f"-{max(v['offset_mrad'] for k, v in det.items() if k.startswith('offset:')):.3f} mrad -> {out}")
    return 0


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np

    from fgcal.cli.guards import check_bounds

    check_bounds(args, BOUNDS)
    if args.check:
        if args.cell:
            from fgcal.errors import InputError

            raise InputError("give either a CELL or --check ROBOT, not both")
        return run_check_plan(args)
    if not args.cell:
        from fgcal.errors import InputError

        raise InputError("give a CELL (dataset folder or simulation config), or --check ROBOT")

    from fgcal.errors import InputError
    from fgcal.io.atomic import atomic_write_text
    from fgcal.io.yamlio import dump_yaml
    from fgcal.plan import Feasibility, PlanOptions, load_cell, plan_poses
    from fgcal.plan.planner import poses_needed
    from fgcal.plan.program import PROGRAM_FILES
    from fgcal.report.plan_figure import plot_plan

    out = Path(args.out)
    programs = getattr(args, "program", None) or []
    options = _program_options(args)
    files = [out / "poses.csv", out / "plan.yaml", out / "plan.png"] + [out / PROGRAM_FILES[k]
                                                                          for k in programs]
    if any(f.exists() for f in files) and not args.force:
        raise InputError(f"{out} already holds a plan; pass --force to replace it")
    cell, hints = load_cell(args.cell)
    if programs:
        from fgcal.plan.program import check_programs

        check_programs(programs, cell.robot, options)
    if args.corner_noise is not None or args.pixel_sigma is not None:
        from dataclasses import replace

        noise = cell.noise_model if args.corner_noise is None else (
            None if args.corner_noise == "constant" else args.corner_noise)
        sigma = cell.pixel_sigma_px if args.pixel_sigma is None else args.pixel_sigma
        cell = replace(cell, noise_model=noise, pixel_sigma_px=sigma,
                       point_sigma_px=cell.point_sigma_px if args.pixel_sigma is None else args.pixel_sigma)
    box = None
    if args.workspace_box_m:
        box = np.reshape(_floats(args.workspace_box_m, "--workspace-box-m"), (-1,))
        if box.size != 6:
            raise InputError(f"--workspace-box-m: expected 6 numbers, got {box.size}")
        box = box.reshape(2, 3)
    if args.no_scale_noise:
        from dataclasses import replace

        cell = replace(cell, scale_noise=False)
    angle_deg = args.max_view_angle_deg
    min_markers = args.min_markers if args.min_markers is not None else int(hints.get("min_markers", 2))
    if angle_deg is None and args.min_markers is None and "min_markers" in hints:
        # the config's min_markers counts markers with the simulator's view-angle rule: plan with the same rule
        angle_deg = hints["max_view_angle_deg"]
        if not args.quiet:          # -q: errors and the final summary only
            print(f"fgcal plan: the config's min_markers {min_markers} with its view-angle rule "
                  f"({angle_deg:.0f} deg; --min-markers / --max-view-angle-deg override them)",
                  file=__import__("sys").stderr)
    if angle_deg is None:
        angle_deg = 45.0 if cell.models_marker_scale else 60.0
    rules = Feasibility(min_markers, math.radians(angle_deg), args.min_marker_px,
                        target_margin_px=args.margin_px, min_distance_m=args.min_distance_m,
                        min_singular_value=args.min_singular_value, workspace_box_m=box,
                        whole_target=not args.partial_views)
    opts = PlanOptions(n_candidates=args.candidates or 20000, model=args.model, criterion=args.criterion,
                       exchange=not args.no_exchange, rules=rules, box=_box(args, cell, hints), seed=args.seed,
                       ik_candidates=args.ik_candidates)
    Q_existing = None
    if args.existing:
        import fgcal

        ds = fgcal.load_dataset(args.existing)
        from fgcal.io.dataset import Kind

        if ds.kind is Kind.HAND_EYE:
            raise InputError(f"{ds.root}: --existing needs a dataset with joint columns q1..qn")
        Q_existing = np.unique(ds.samples.joints[ds.split_mask("calibration")], axis=0)
    if args.target_mm is not None:
        plan = poses_needed(cell, args.target_mm, opts, args.max_poses, Q_existing)
    else:
        plan = plan_poses(cell, args.n_poses, opts, Q_existing)
    out.mkdir(parents=True, exist_ok=True)
    plan.write_csv(files[0])
    atomic_write_text(files[1], dump_yaml({"format": "fgcal-plan/1", **plan.summary()}))
    plot_plan(plan, files[2])
    if programs:
        from fgcal.plan.program import write_programs

        write_programs(programs, out, plan.Q, cell.robot, options, source=str(files[0]))
    if plan.unobservable:
        print(f"fgcal plan: not observable in this cell with model {plan.model!r} (no candidate pose determines "
              f"them): {'; '.join(plan.unobservable[:4])}", file=__import__("sys").stderr)
    # the final summary is printed even with --quiet
    msg = (f"planned {len(plan.Q)} poses ({plan.criterion}-optimal, model {plan.model}, {plan.n_candidates} "
           f"feasible candidates of {plan.n_sampled} sampled, >= {min_markers} markers per pose): predicted "
           "validation ΔP (mean, registered) "
           f"{plan.predicted_error_mm:.3f} mm; O1 {plan.observability['O1']:.3g}, O3 "
           f"{plan.observability['O3']:.3g}; tour {plan.tour_length_rad:.1f} rad")
    if plan.existing:
        e = plan.existing
        msg += (f"; with the {e['n_existing']} existing poses: {e['predicted_error_before_mm']:.3f} -> "
                f"{e['predicted_error_after_mm']:.3f} mm")
    print(f"{msg} -> {out}")
    return 0
