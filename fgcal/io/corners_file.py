"""corners.csv: the detected (or simulated) corners of a corner-level dataset, one row per corner (read and
written here only).

Header ``image,marker_id,corner,u,v``. Marker targets have corners 0..3 per marker; saddle-corner boards one
row per corner (``corner`` 0, ``marker_id`` the board's corner id). Pixels ``u, v`` [px].
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from fgcal import validate
from fgcal.errors import DatasetError
from fgcal.io.atomic import atomic_write_text

HEADER = ["image", "marker_id", "corner", "u", "v"]


def read_corners_csv(path: str | Path, points_per_feature: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """image name -> (marker ids (k,), corners (k, P, 2) [px]) with P = ``points_per_feature``, ids sorted.

    Raises :class:`DatasetError` naming the file (and line) for a wrong header, a malformed row, a corner
    index outside 0..P-1, non-finite pixels or a marker with some of its corners missing.
    """
    path = Path(path)
    P = int(points_per_feature)
    per: dict[str, dict[int, np.ndarray]] = {}
    rows = validate.read_csv(path, DatasetError)   # size, encoding and field-length limits
    header = rows[0][1] if rows else None
    if header != HEADER:
        raise DatasetError(f"{path}: expected the header {','.join(HEADER)}, got {header}")
    for lineno, row in rows[1:]:
        try:
            name, mid, c, u, v = row[0], int(row[1]), int(row[2]), float(row[3]), float(row[4])
        except (ValueError, IndexError):
            raise DatasetError(f"{path} line {lineno}: expected image,marker_id,corner,u,v; got {row}") from None
        if not 0 <= c < P or not (np.isfinite(u) and np.isfinite(v)):
            raise DatasetError(f"{path} line {lineno}: corner must be 0..{P - 1} and u, v finite; got {row}")
        per.setdefault(name, {}).setdefault(mid, np.full((P, 2), np.nan))[c] = (u, v)
    out = {}
    for name, markers in per.items():
        ids = np.array(sorted(markers), dtype=int)
        corners = np.stack([markers[i] for i in ids])
        if np.isnan(corners).any():
            raise DatasetError(f"{path}: image {name}: a marker is missing some of its {P} corners")
        out[name] = (ids, corners)
    return out


def write_corners_csv(path: str | Path, corners: Mapping[str, tuple[Sequence[int], Sequence[np.ndarray]]]) -> Path:
    """Write ``corners.csv`` (atomically): image name -> (marker ids (k,), corners (k, P, 2) [px]), the layout
    :func:`read_corners_csv` reads; rows in the given order, pixels with 6 decimals (1e-6 px)."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(HEADER)
    for name, (ids, points) in corners.items():
        for mid, pts in zip(ids, points, strict=True):
            for c, (u, v) in enumerate(np.asarray(pts, float)):
                w.writerow([name, int(mid), c, f"{u:.6f}", f"{v:.6f}"])
    return atomic_write_text(path, out.getvalue())
