"""Print files for a target: one PNG per marker face at its physical size, board images, target.yaml.

Every PNG carries its resolution in a ``pHYs`` chunk (pixels per metre, i.e. the DPI; written and read by
Pillow), so printing it at 100 % scale ("actual size", no fit-to-page) gives the physical size. Sizes are
rounded to whole pixels: at 300 dpi a marker side is within half a pixel (0.042 mm) of the requested
length; the printed lengths are written to target.yaml. Measure the print with a caliper before trusting it.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image

from fgcal.errors import InputError
from fgcal.io.atomic import atomic_write_bytes, atomic_write_text
from fgcal.io.yamlio import dump_yaml
from fgcal.vision.boards import CharucoBoardSpec, ChessboardSpec, CircleGridSpec, GridBoardSpec
from fgcal.vision.printable import M_PER_INCH, marker_face_image
from fgcal.vision.targets import MarkerMap


def png_bytes(image: np.ndarray, dpi: float) -> bytes:
    """uint8 grey image -> PNG bytes with a ``pHYs`` chunk for ``dpi`` [dots per inch]."""
    buf = io.BytesIO()
    try:
        Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).save(buf, format="PNG", dpi=(dpi, dpi))
    except (TypeError, ValueError, OSError) as exc:
        raise InputError(f"could not encode the image as PNG: {exc}") from None
    return buf.getvalue()


def png_dpi(path: str | Path) -> float | None:
    """DPI stored in a PNG's ``pHYs`` chunk (None if absent or not in metres)."""
    with Image.open(path) as img:
        dpi = img.info.get("dpi")
    return None if dpi is None else float(dpi[0])


def write_printable_target(target: MarkerMap | CharucoBoardSpec | GridBoardSpec, out_dir: str | Path,
                           dpi: float = 300.0, force: bool = False) -> list[Path]:
    """Write the print files of a marker map or board into ``out_dir``; returns the written paths.

    Marker map: ``marker_<id>.png`` per marker (its whole face, cut line included, marker centred);
    board: ``board.png`` with a white margin of one square (ChArUco, chessboard), one marker gap (grid) or one
    spacing (circle grid; its board frame has its origin at circle 0's centre, docs/targets.md). Both get
    ``target.yaml``: the ``target:`` mapping for dataset.yaml (nominal marker poses, faces) and a
    ``print:`` section (dpi, files, printed marker side [m]). Existing files are not overwritten unless
    ``force``. Print at 100 % scale.
    """
    if not float(dpi) > 0:
        raise InputError(f"dpi must be > 0, got {dpi}")
    out = Path(out_dir)
    images: dict[str, np.ndarray] = {}
    ppm = dpi / M_PER_INCH
    if isinstance(target, MarkerMap):
        printed = {}
        for i in target.ids:
            images[f"marker_{i:03d}.png"], printed[i] = marker_face_image(target, i, dpi)
        side = float(np.mean(list(printed.values())))
        doc = {"format": "fgcal-target/1", "target": target.to_dict(include_faces=True),
               "print": {"dpi": float(dpi), "files": {int(i): f"marker_{i:03d}.png" for i in target.ids},
                         "printed_marker_length": side}}
    elif isinstance(target, CharucoBoardSpec | GridBoardSpec | ChessboardSpec | CircleGridSpec):
        margin = target.marker_separation if isinstance(target, GridBoardSpec) else \
            target.spacing if isinstance(target, CircleGridSpec) else target.square_length
        margin_px = int(round(margin * ppm))
        images["board.png"] = target.image(px_per_m=ppm, margin_px=margin_px)
        w_px = images["board.png"].shape[1] - 2 * margin_px
        doc = {"format": "fgcal-target/1", "target": target.to_dict(),
               "print": {"dpi": float(dpi), "files": {"board": "board.png"},
                         "printed_width": w_px / ppm, "width": target.size_m[0]}}
    else:
        raise InputError(f"write_printable_target needs a MarkerMap or a board spec (charuco, aruco-grid, "
                         f"chessboard, circle-grid), got {type(target).__name__}")
    doc["print"]["note"] = ("print at 100 % scale (actual size, no fit-to-page); check the printed black "
                            "square with a caliper and correct marker_length if it differs")
    if isinstance(target, CircleGridSpec):
        doc["print"]["note"] = ("print at 100 % scale (actual size, no fit-to-page); measure the distance between "
                                "the first and last circle of a row with a caliper and correct spacing if it differs")
    paths = [out / name for name in images] + [out / "target.yaml"]
    existing = [str(p) for p in paths if p.exists()]
    if existing and not force:
        raise InputError(f"{len(existing)} file(s) exist already, e.g. {existing[0]}; pass force=True "
                         "(CLI: --force) to overwrite")
    for name, img in images.items():
        atomic_write_bytes(out / name, png_bytes(img, dpi))
    atomic_write_text(out / "target.yaml", dump_yaml(doc))
    return paths
