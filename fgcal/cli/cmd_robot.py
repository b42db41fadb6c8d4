"""``fgcal robot``: inspect a robot file and write it in POE form."""

from __future__ import annotations

import argparse

import numpy as np

from fgcal.cli.outputs import add_follow_symlinks, output_path

HELP = ("Show a robot file (POE, DH, MDH or URDF form): joints, twists [ω, v], home pose, FK at q = 0; "
        "optionally write it as a POE robot file.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("robot", help="robot file (YAML)")
    p.add_argument("--out", help="write the robot in POE form to this file")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    add_follow_symlinks(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from fgcal.errors import InputError
    from fgcal.io.atomic import check_output_file
    from fgcal.io.robot_file import load_robot

    robot = load_robot(args.robot)
    if not args.quiet:
        print(f"{robot.name}: {robot.n_joints} joints; source: {robot.source or '-'}")
        with np.printoptions(precision=6, suppress=True):
            for j in robot.joints:
                print(f"  {j.name:<16} {j.type:<9} twist {j.twist}  limits {np.array(j.limits)}")
            print(f"  home T_base_tool(0):\n{robot.T_home}")
    if args.out:
        out = check_output_file(output_path(args), args.force, InputError, stdout=False)
        robot.save(out)
        print(f"wrote {out}")
    return 0
