"""The hand-eye-only comparison's report (a :class:`~fgcal.records.comparison.HandEyeComparison` from
:func:`fgcal.experiments.compare_hand_eye`): report.md, report.html (self-contained), data/hand_eye_methods.csv,
summary.json and results/<staged|graph|graph_outlier_stages>/."""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from fgcal.errors import FgcalError
from fgcal.io.atomic import writing_folder
from fgcal.records.comparison import HandEyeComparison, Table


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return "—" if not math.isfinite(v) else f"{v:.4g}" if abs(v) < 1e4 else f"{v:.3e}"
    return str(v)


def _markdown(comp: HandEyeComparison, table: Table) -> str:
    out = [f"# {comp.title}", "", f"Dataset: `{comp.info.get('dataset', '')}`; setup **{comp.setup.name}**; split: "
           f"{comp.info.get('split', '')} ({comp.info.get('n_calibration')} calibration, "
           f"{comp.info.get('n_validation')} validation images); corner refinement {comp.info.get('refine', '')}.",
           "", f"- **{comp.verdict()}**"]
    out += [f"- {n}" for n in comp.notes]
    out += ["", f"## {table.title}", "", "| " + " | ".join(table.columns) + " |",
            "|" + "|".join("---" if k < 2 else "---:" for k in range(len(table.columns))) + "|"]
    out += ["| " + " | ".join(_cell(v).replace("|", "\\|") for v in row) + " |" for row in table.rows]
    out += ["", f"*{table.note}*", "", "## Hand-eye transforms", ""]
    for r in comp.rows:
        for k, T in r.transforms.items():
            out.append(f"- {r.name}: {k} = xyz {np.round(T[:3, 3], 5).tolist()} m")
    out += ["", "Files: data/hand_eye_methods.csv, summary.json, results/staged/, results/graph/", ""]
    return "\n".join(out)


def _html(comp: HandEyeComparison, table: Table) -> str:
    from fgcal.report.html import _CSS, html_table

    notes = "".join(f"<li>{html.escape(n)}</li>" for n in comp.notes)
    meta = (f"setup {comp.setup.name}; split {comp.info.get('split', '')}: {comp.info.get('n_calibration')} "
            "calibration, "
            f"{comp.info.get('n_validation')} validation images")
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(comp.title)}</title>"
            f"<style>{_CSS}</style></head><body><header><h1>{html.escape(comp.title)}</h1>"
            f"<p>{html.escape(str(comp.info.get('dataset', '')))}</p><p>{html.escape(meta)}</p></header><main>"
            f"<section><h2>Verdict</h2><p><b>{html.escape(comp.verdict())}</b></p><ul>{notes}</ul></section>"
            f"<section><h2>Hand-eye methods</h2>{html_table(table)}</section></main></body></html>")


class HandEyeReportError(FgcalError):
    """A hand-eye report folder would be overwritten."""


def write_hand_eye_report(comp: HandEyeComparison, out_dir: str | Path, force: bool = False) -> Path:
    """Write report.md, report.html, data/hand_eye_methods.csv, summary.json and results/<method>/ atomically."""
    import csv
    import io

    out = Path(out_dir)
    if out.exists() and not force:
        raise HandEyeReportError(f"{out} exists; pass force=True (CLI: --force) to replace it")
    table = comp.table()
    with writing_folder(out, replace=force) as tmp:
        (tmp / "data").mkdir()
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(table.columns)
        for row in table.rows:
            w.writerow(["" if isinstance(v, float) and not math.isfinite(v) else
                        (f"{v:.9g}" if isinstance(v, float) else v) for v in row])
        (tmp / "data" / "hand_eye_methods.csv").write_text(buf.getvalue(), encoding="utf-8")
        (tmp / "summary.json").write_text(json.dumps(comp.to_dict(), indent=1, allow_nan=False), encoding="utf-8")
        for m, r in comp.results.items():
            r.save(tmp / "results" / m, named=out / "results" / m)
        (tmp / "report.md").write_text(_markdown(comp, table), encoding="utf-8")
        (tmp / "report.html").write_text(_html(comp, table), encoding="utf-8")
    return out


__all__ = ["HandEyeReportError", "write_hand_eye_report"]
