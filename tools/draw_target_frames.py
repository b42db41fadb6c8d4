"""Draw every board target with its frame (docs/img/target_frames.png for docs/targets.md).

Each board is drawn from fgcal's own generator (fgcal.vision.boards: OpenCV's generateImage for ChArUco and
grids, fgcal's for chessboards and circle grids) and annotated from :func:`fgcal.vision.boards.board_target`:
the board frame's origin and x / y axes (z = x × y points into the page), the first feature ids, one marker's
own frame (z out of the printed face), and for the modified circle grid its origin dot and ROS-Industrial's
target frame.

    .venv/bin/python tools/draw_target_frames.py [--out docs/img/target_frames.png]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from fgcal.vision.boards import (  # noqa: E402
    CharucoBoardSpec,
    ChessboardSpec,
    CircleGridSpec,
    GridBoardSpec,
    board_target,
)

PX_PER_M = 2400.0
MARGIN_PX = 60
#: board frame origin in the drawn image [m] from the image's top-left margin corner (circle grids: circle 0's
#: centre is not at the sheet's corner)
_OFFSET_M = [0.0, 0.0]


def _px(xy_m):
    return (xy_m[0] + _OFFSET_M[0]) * PX_PER_M + MARGIN_PX, (xy_m[1] + _OFFSET_M[1]) * PX_PER_M + MARGIN_PX


def _axes(ax, origin_m, x_m, y_m, length_m, label, colour_x="red", colour_y="green", z_into=True,
          label_at=(-10, -14), ha="right"):
    o = _px(origin_m)
    for d, c, name in ((x_m, colour_x, "x"), (y_m, colour_y, "y")):
        tip = _px((origin_m[0] + length_m * d[0], origin_m[1] + length_m * d[1]))
        ax.annotate("", tip, o, arrowprops={"arrowstyle": "-|>", "color": c, "lw": 2.5})
        ax.text(tip[0] + 6 * d[0] + 4, tip[1] + 6 * d[1] + 4, name, color=c, fontsize=11, weight="bold")
    ax.plot(*o, "o", ms=12, mfc="white", mec="blue", mew=2)
    ax.plot(*o, "x" if z_into else ".", ms=8, color="blue", mew=2)
    ax.text(o[0] + label_at[0], o[1] + label_at[1], label, color="blue", fontsize=9, ha=ha,
            bbox={"facecolor": "white", "alpha": 0.8, "lw": 0})


def draw(ax, board, title: str) -> None:
    img = board.image(px_per_m=PX_PER_M, margin_px=MARGIN_PX)
    ax.imshow(img, cmap="gray", vmin=-60, vmax=255)
    mm = board_target(board)
    circles = isinstance(board, CircleGridSpec)
    _OFFSET_M[:] = [-board.extent_m()[0], -board.extent_m()[1]] if circles else [0.0, 0.0]
    _axes(ax, (0.0, 0.0), (1, 0), (0, 1), 0.05, "board origin (circle 0's centre)\nz into the page (⊗)" if circles
          else "board origin\nz into the page (⊗)")
    if circles and board.origin_id is not None:
        o = mm.corners_target()[board.origin_id, 0]
        _axes(ax, o[:2], (1, 0), (0, -1), 0.05, f"origin dot = circle {board.origin_id}: ROS-Industrial's target\n"
              "frame (y up, z out of the page ⊙)", "magenta", "cyan", z_into=False, label_at=(60, 40), ha="left")
    pts = mm.corners_target()
    if mm.points_per_feature == 1:
        for i in range(min(3, len(pts))):
            u, v = _px(pts[i, 0])
            ax.plot(u, v, "o", ms=4 if circles else 7, color="orange")
            ax.text(u + 4, v + 14, str(i), color="darkorange", fontsize=10, weight="bold")
        at = pts[0, 0] + ([0.6 * board.spacing, 0.45 * board.spacing, 0] if circles else 0)
        ax.text(*_px(at), f"   {'circle' if circles else 'corner'} ids 0, 1, 2 (x fastest)", color="darkorange",
                fontsize=8, va="top" if circles else "bottom", bbox={"facecolor": "white", "alpha": 0.8, "lw": 0})
    else:
        i0 = mm.ids[0]
        c = pts[0]
        for k in range(4):
            u, v = _px(c[k])
            ax.text(u + 3, v - 3, str(k), color="darkorange", fontsize=8, weight="bold")
        T = mm.T_target_marker[i0]
        _axes(ax, T[:2, 3], T[:2, 0], T[:2, 1], 0.6 * mm.marker_length,
              f"marker {i0}'s own frame: y up, z out of the print (⊙);\nits corners 0-3 in OpenCV order",
              "magenta", "cyan", z_into=False, label_at=(10, 70), ha="left")
    ax.set_title(title, fontsize=10)
    ax.set_axis_off()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "docs" / "img" / "target_frames.png"))
    args = ap.parse_args(argv)
    charuco = CharucoBoardSpec(5, 7, 0.036, 0.018, "DICT_6X6_250")
    boards = [(ChessboardSpec(9, 6, 0.025), "chessboard 9 x 6 squares (40 saddle corners)"),
              (charuco, "charuco 5 x 7, features: corners (24 saddle corners)"),
              (replace(charuco, features="markers"), "charuco 5 x 7, features: markers (17 markers)"),
              (GridBoardSpec(4, 3, 0.04, 0.01, "DICT_4X4_50"), "aruco-grid 4 x 3 (12 markers)"),
              (CircleGridSpec("modified", 7, 7, 0.025), "circle-grid, layout modified, 7 x 7 (origin dot: circle 42)"),
              (CircleGridSpec("asymmetric", 7, 4, 0.02), "circle-grid, layout asymmetric, 7 rows x 4 (OpenCV's)")]
    fig, axs = plt.subplots(3, 2, figsize=(13, 18))
    for ax, (board, title) in zip(axs.ravel(), boards, strict=True):
        draw(ax, board, title)
    fig.suptitle("fgcal board frames = OpenCV's board frames: origin at the outer top-left corner (circle grids: "
                 "circle 0's centre), x right, y down the print, z = x × y into the board", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.98))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
