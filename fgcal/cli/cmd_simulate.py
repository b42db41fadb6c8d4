"""``fgcal simulate``: render (or corner-simulate) a dataset with known truth from a simulation config."""

from __future__ import annotations

import argparse

HELP = ("Make a synthetic dataset with known truth from a simulation config (configs/sim/*.yaml): a perturbed "
        "robot, a camera and a marker target; rendered images (or corners with --mode corners), ChArUco "
        "calibration images, truth.yaml. Deterministic for a given seed.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="simulation config (format: fgcal-sim/1)")
    p.add_argument("--out", required=True, help="dataset folder to write")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.add_argument("--seed", type=int, help="override the config's seed")
    p.add_argument("--mode", choices=("images", "corners"), help="override the config's mode")
    p.add_argument("--n-calibration", type=int, help="override the number of calibration configurations")
    p.add_argument("--n-validation", type=int, help="override the number of validation configurations")
    p.add_argument("--effect", action="append", default=[], metavar="KEY=VALUE",
                   help="an effect the solve does not model, in the truth only (repeatable; VALUE is YAML), e.g. "
                        "print_scale=1.005, 'flatness={shape: bend_x, amplitude_m: 5.0e-4}', gamma=2.2: a key of the "
                        "config's unmodelled: block or render gamma / jpeg_quality (docs/rendering.md)")
    p.add_argument("--workers", type=int, default=1, help="parallel render threads")
    p.add_argument("--poses", help="poses.csv (columns q1..qn [rad], e.g. from fgcal plan): render exactly these "
                                   "calibration configurations instead of --n-calibration random ones")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import time

    from fgcal.cli.progress import progress_for
    from fgcal.errors import InputError
    from fgcal.sim.simulate import load_sim_config, simulate
    from fgcal.sim.variants import check_effects_apply, effects_from_arguments, merge_overrides

    overrides = {k: v for k, v in (("seed", args.seed), ("mode", args.mode), ("n_calibration", args.n_calibration),
                                   ("n_validation", args.n_validation)) if v is not None}
    if args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    effects = effects_from_arguments(args.effect)
    cfg = load_sim_config(args.config, merge_overrides(overrides, effects))
    check_effects_apply(cfg, effects, "--effect")
    from fgcal.io.atomic import check_output_folder

    check_output_folder(args.out, args.force, "dataset", InputError)   # before rendering, not after
    bar = progress_for(args)
    t0 = time.perf_counter()
    try:
        poses = None
        if args.poses:
            from fgcal.plan import read_poses_csv

            poses = read_poses_csv(args.poses, cfg.scene.robot_nominal.n_joints)
        out = simulate(cfg, args.out, force=args.force, workers=args.workers, progress=bar.stage("render"),
                       poses=poses)
    finally:
        bar.close()
    n = (cfg.n_calibration if poses is None else len(poses)) + cfg.n_validation
    if not args.quiet:
        effects = f", unmodelled: {', '.join(cfg.effects.active)}" if cfg.effects.active else ""
        print(f"wrote {out}: {n} configurations x {cfg.repeats} frame(s), mode {cfg.mode}, "
              f"seed {cfg.seed}{effects}, {time.perf_counter() - t0:.1f} s")
    return 0
