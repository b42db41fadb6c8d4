"""``fgcal import``: convert other tools' data into fgcal dataset folders."""

from __future__ import annotations

import argparse

HELP = ("Import external data into an fgcal dataset folder: 'ical-charuco' (ROS-Industrial test_set_charuco: "
        "real ChArUco images with robot-reported tool poses), 'ical-circlegrid' (ROS-Industrial test_set_10x10: "
        "a wrist camera and a modified circle grid, eye-in-hand) or 'ipa-ur10' (a UR10 laser-tracker series, "
        "mm/deg converted to m/rad).")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("kind", choices=("ical-charuco", "ical-circlegrid", "ipa-ur10"), help="source format")
    p.add_argument("source", help="source folder (test_set_charuco/, test_set_10x10/ or a Series_* folder)")
    p.add_argument("--out", required=True, help="dataset folder to write")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from fgcal.errors import DatasetError
    from fgcal.io.atomic import check_output_folder

    check_output_folder(args.out, args.force, "dataset", DatasetError)
    if args.kind == "ical-charuco":
        from fgcal.io.importers.ical_charuco import import_ical_charuco

        out = import_ical_charuco(args.source, args.out, force=args.force)
    elif args.kind == "ical-circlegrid":
        from fgcal.io.importers.ical_circlegrid import import_ical_circlegrid

        out = import_ical_circlegrid(args.source, args.out, force=args.force)
    else:
        from fgcal.io.importers.ipa_ur10 import import_ipa_series

        out = import_ipa_series(args.source, args.out, force=args.force)
    if not args.quiet:
        print(f"wrote {out}")
    return 0
