"""residuals.csv written and read column by column (fgcal.io.result_file.Residuals): the same bytes and the same
one-line errors as the row-by-row code it replaced."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pytest

from fgcal.io.result_file import Residuals, ResultError, _load_residuals

NAMES = np.array(["img_001.png", "a,b.png", 'say "cheese".png', " lead space.png", "", "two\nlines.png", "ü.png"])


def row_by_row_csv(r: Residuals) -> str:
    """The reference: the writer before (csv.writer, one row at a time)."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["image", "marker_id", "corner", *r.column_names])
    for row in zip(r.image, r.marker_id, r.corner, r.du, r.dv, strict=True):
        w.writerow([row[0], int(row[1]), int(row[2]), f"{row[3]:.6g}", f"{row[4]:.6g}"])
    return out.getvalue()


def _table(rng: np.random.Generator, n: int, unit: str = "px") -> Residuals:
    r = Residuals(NAMES[rng.integers(0, len(NAMES), n)], rng.integers(-1, 60, n), rng.integers(-1, 4, n),
                  rng.normal(size=n) * 10.0 ** rng.integers(-9, 9, n), rng.normal(size=n), unit)
    r.du[rng.random(n) < 0.05] = np.nan
    return r


@pytest.mark.parametrize("unit", ["px", "mm_deg"])
def test_same_bytes_as_the_row_by_row_writer_and_a_round_trip(tmp_path: Path, unit: str):
    rng = np.random.default_rng(0)
    for n in (0, 1, 500):
        r = _table(rng, n, unit)
        text = r.to_csv()
        assert text == row_by_row_csv(r)
        path = tmp_path / f"r{n}.csv"
        path.write_text(text, encoding="utf-8")
        back = _load_residuals(path)
        assert back.unit == unit and len(back.du) == n
        assert back.image.tolist() == r.image.tolist()
        assert back.marker_id.tolist() == r.marker_id.tolist() and back.corner.tolist() == r.corner.tolist()
        assert np.allclose(back.du, r.du, rtol=1e-5, atol=0, equal_nan=True)
        assert back.to_csv() == text                                   # %.6g is a fixed point of read + write


@pytest.mark.parametrize(("cell", "column", "message"), [
    (3, "1.5", "line 4: marker_id: expected an integer, got 1.5"),
    (4, "x", "line 4: corner: expected an integer, got 'x'"),
    (5, "inf", r"line 4: du_px: expected a number \(finite\), got 'inf'"),
    (5, "-nan", r"line 4: du_px: expected a number \(finite\)"),
    (6, "1" * 70, "line 4: dv_px: expected a number"),
    (3, "1e300", "line 4: marker_id: integer too large"),
])
def test_a_bad_cell_is_named_by_line_and_column(tmp_path: Path, cell: int, column: str, message: str):
    lines = _table(np.random.default_rng(1), 6).to_csv().splitlines()
    head, body = lines[0], [ln for ln in lines[1:] if ln.count(",") == 4 and '"' not in ln][:5]
    fields = body[2].split(",")
    fields[cell - 2] = column
    body[2] = ",".join(fields)
    path = tmp_path / "residuals.csv"
    path.write_text("\n".join([head, *body]) + "\n", encoding="utf-8")
    with pytest.raises(ResultError, match=message):
        _load_residuals(path)


def test_a_short_row_and_nan_cells(tmp_path: Path):
    path = tmp_path / "residuals.csv"
    path.write_text("image,marker_id,corner,du_px,dv_px\na.png,1,0, NaN ,0.5\nb.png,1,2,0.1\n", encoding="utf-8")
    with pytest.raises(ResultError, match=r"residuals\.csv line 3: expected 5 fields, got 4"):
        _load_residuals(path)
    path.write_text("image,marker_id,corner,du_px,dv_px\na.png,1,0, NaN ,0.5\n", encoding="utf-8")
    r = _load_residuals(path)
    assert np.isnan(r.du[0]) and r.dv[0] == 0.5 and r.marker_id.dtype.kind == "i"
