"""Markdown tables for the files fgcal writes (a result folder's report.md, the report layer's report.md).

One cell format for every table: 4 significant digits, ``—`` for a missing or non-finite value, ``yes`` / ``no``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np


def format_cell(v: Any) -> str:
    """A table cell as text: 4 significant digits, '—' for missing / non-finite values."""
    if v is None:
        return "—"
    if isinstance(v, bool | np.bool_):
        return "yes" if v else "no"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return f"{float(v):.4g}" if math.isfinite(v) else "—"
    text = str(v)
    return text if text else "—"


def escape(text: str) -> str:
    """A cell's text with the table's separators (``|``, line breaks) escaped."""
    return text.replace("|", "\\|").replace("\n", " ")


def markdown_table(columns: Sequence[str], rows: Sequence[Sequence[Any]], title: str = "", note: str = "") -> str:
    """GitHub-flavoured Markdown: optional bold title, header, rows, optional italic note. The first column and
    columns of text are left-aligned, columns of numbers right-aligned."""
    def numeric(k: int) -> bool:
        vals = [r[k] for r in rows if k < len(r) and r[k] is not None and r[k] != ""]
        return bool(vals) and all(isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)
                                  for v in vals)

    lines = [f"**{title}**", ""] if title else []
    lines += ["| " + " | ".join(escape(c) for c in columns) + " |",
              "|" + "|".join("---:" if k and numeric(k) else "---" for k in range(len(columns))) + "|"]
    lines += ["| " + " | ".join(escape(format_cell(v)) for v in row) + " |" for row in rows]
    if note:
        lines += ["", f"*{note}*"]
    return "\n".join(lines)
