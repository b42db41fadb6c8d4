"""``fgcal target``: print files for a marker target or board, and its nominal marker poses (YAML)."""

from __future__ import annotations

import argparse

HELP = ("Write what is needed to build a target: each marker (or the board) as a PNG at its physical size "
        "(DPI in the file), and target.yaml with the nominal marker poses for dataset.yaml. Lengths in metres.")

#: the defaults of the options that depend on the target type (each type works with its own defaults)
KIND_DEFAULTS = {
    "rhombicuboctahedron": {"marker_length": 0.05},
    "cube": {"marker_length": 0.05},
    "charuco": {"squares": (7, 5), "square_length": 0.04, "marker_length": 0.03},   # markers 75 % of a square
    "aruco-grid": {"squares": (7, 5), "marker_length": 0.05},
    "chessboard": {"squares": (9, 6), "square_length": 0.04},      # one odd, one even: no 180° ambiguity
    "circle-grid": {},                                   # --grid / --spacing / --layout carry their own defaults
}


def _default_help(option: str) -> str:
    def text(v: object) -> str:
        return " x ".join(map(str, v)) if isinstance(v, tuple) else str(v)
    return "default: " + ", ".join(f"{k} {text(d[option])}" for k, d in KIND_DEFAULTS.items() if option in d)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("kind", choices=("rhombicuboctahedron", "cube", "charuco", "aruco-grid", "chessboard",
                                    "circle-grid"), help="target type")
    p.add_argument("--out", required=True, help="folder to write")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.add_argument("--marker-length", type=float, default=argparse.SUPPRESS,
                   help=f"marker side [m] ({_default_help('marker_length')})")
    p.add_argument("--edge-length", type=float, default=0.06, help="polyhedron face edge / cube side [m]")
    p.add_argument("--dictionary", default="DICT_4X4_50", help="OpenCV ArUco dictionary")
    p.add_argument("--squares", type=int, nargs=2, metavar=("X", "Y"), default=argparse.SUPPRESS,
                   help="charuco, chessboard: squares (chessboard: one odd, one even, e.g. 9 6); aruco-grid: "
                        f"markers along x and y ({_default_help('squares')})")
    p.add_argument("--square-length", type=float, default=argparse.SUPPRESS,
                   help=f"charuco, chessboard square side [m] ({_default_help('square_length')})")
    p.add_argument("--separation", type=float, default=0.01, help="aruco-grid gap between markers [m]")
    p.add_argument("--layout", choices=("symmetric", "asymmetric", "modified"), default="modified",
                   help="circle-grid: OpenCV's symmetric / asymmetric grid or ROS-Industrial's modified grid (one "
                        "larger origin dot; the only symmetric one usable as a hand-eye target)")
    p.add_argument("--grid", type=int, nargs=2, default=(10, 10), metavar=("ROWS", "COLS"),
                   help="circle-grid: rows and circles per row")
    p.add_argument("--spacing", type=float, default=0.02,
                   help="circle-grid: distance between neighbouring centres [m] (asymmetric: OpenCV's squareSize)")
    p.add_argument("--diameter", type=float, help="circle-grid: circle diameter [m] (default: half the distance "
                                                  "between neighbours in a row)")
    p.add_argument("--dpi", type=float, default=300.0, help="print resolution [dots per inch]")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from fgcal.io.printable import write_printable_target
    from fgcal.vision.boards import CharucoBoardSpec, ChessboardSpec, CircleGridSpec, GridBoardSpec
    from fgcal.vision.targets import cube_target, rhombicuboctahedron_target

    for option, value in KIND_DEFAULTS[args.kind].items():
        if getattr(args, option, None) is None:        # SUPPRESS: absent unless given
            setattr(args, option, value)
    if args.kind == "rhombicuboctahedron":
        target = rhombicuboctahedron_target(args.marker_length, args.edge_length, args.dictionary)
    elif args.kind == "cube":
        target = cube_target(args.marker_length, args.edge_length, args.dictionary)
    elif args.kind == "charuco":
        target = CharucoBoardSpec(args.squares[0], args.squares[1], args.square_length, args.marker_length,
                                  args.dictionary)
    elif args.kind == "chessboard":
        target = ChessboardSpec(args.squares[0], args.squares[1], args.square_length)
    elif args.kind == "circle-grid":
        target = CircleGridSpec(args.layout, args.grid[0], args.grid[1], args.spacing, args.diameter)
    else:
        target = GridBoardSpec(args.squares[0], args.squares[1], args.marker_length, args.separation, args.dictionary)
    paths = write_printable_target(target, args.out, dpi=args.dpi, force=args.force)
    if not args.quiet:
        print(f"wrote {len(paths)} file(s) to {args.out} (print at 100 % scale, {args.dpi:g} dpi)")
    return 0
