"""``fgcal paper-sim``: the paper's simulation experiment (Table 1) with our identification."""

from __future__ import annotations

import argparse
import json
import math

HELP = ("Reproduce the paper's simulation experiment (Sec. 4.2.1, Table 1): calibrate the nominal UR5 "
        "against Table 1's actual twists and print the errors per iteration and the identified twists.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--n-calibration", type=int, default=50, help="number of calibration poses")
    p.add_argument("--n-validation", type=int, default=50, help="number of validation poses")
    p.add_argument("--seed", type=int, default=0, help="seed of the configurations and the noise")
    p.add_argument("--noise-mm", type=float, default=0.0,
                   help="std of the measured tool position per axis [mm]")
    p.add_argument("--noise-deg", type=float, default=0.0,
                   help="std of the measured tool rotation per axis [deg]")
    p.add_argument("--max-iterations", type=int, default=10, help="iteration limit of the least squares")
    p.add_argument("--json", metavar="FILE", help="also write the per-iteration numbers as JSON to FILE")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from fgcal.errors import InputError
    from fgcal.experiments.paper import format_experiment, run_paper_experiment
    from fgcal.io.atomic import atomic_write_text, check_output_file

    if args.json:                                   # before the work: a link, a folder or '-' is refused
        check_output_file(args.json, True, InputError, stdout=False)

    for name in ("n_calibration", "n_validation"):
        if getattr(args, name) < 1:
            raise InputError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.noise_mm < 0 or args.noise_deg < 0:
        raise InputError("--noise-mm and --noise-deg must be >= 0")
    exp = run_paper_experiment(args.n_calibration, args.n_validation, args.seed, args.noise_mm * 1e-3,
                               math.radians(args.noise_deg), args.max_iterations)
    print(format_experiment(exp) if not args.quiet else format_experiment(exp).split("\n\nTwists")[0])
    if args.json:
        data = {"seed": args.seed, "noise_mm": args.noise_mm, "noise_deg": args.noise_deg,
                "status": exp.result.status, "history": [h.to_dict() for h in exp.result.history],
                "identifiability": exp.result.identifiability.to_dict(),
                "twists": exp.result.robot.twists.tolist()}
        atomic_write_text(args.json, json.dumps(data, indent=2))
    return 0 if exp.result.converged else 2
