"""Comparison reports: a typed comparison (:mod:`fgcal.records.comparison`, computed by :mod:`fgcal.experiments`)
rendered into a report folder; the report layer runs no solve.

::

    from fgcal.experiments import compare
    from fgcal.report import write_report
    problem, info = fgcal.solvers.core.inputs.prepare(fgcal.load_dataset("datasets/ur5-ram-sim"))
    comp = compare(problem)                      # both methods, learning curve, repeatability
    write_report(comp, "out/report")             # report.md, report.html, figures/, data/, summary.json

Report folder::

    report.md  report.html (self-contained)  summary.json
    figures/<key>.png   data/<table or figure>.csv   results/<method>/ (result folders, ``fgcal report``-able)

matplotlib is needed only by :func:`write_report` (the ``report`` extra).
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fgcal.errors import FgcalError
from fgcal.io.atomic import writing_folder
from fgcal.io.result_file import write_files

if TYPE_CHECKING:
    from fgcal.report.figures import Renderer
from fgcal.records.comparison import Comparison, TrackerComparison
from fgcal.report.tables import report_tables

__all__ = ["ReportError", "report_tables", "write_report"]


class ReportError(FgcalError):
    """A report folder would be overwritten or cannot be written."""


def _csv_text(header: list[str], rows: list[list[Any]]) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow(["" if isinstance(v, float) and not math.isfinite(v) else
                    (f"{v:.9g}" if isinstance(v, float) else v) for v in row])
    return out.getvalue()


def _flat(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, list | tuple) and len(v) == 3 and k.endswith(("_xyz_mm", "_xyz_deg")):
            unit = k.rsplit("_", 1)[1]
            stem = k[: -len("_xyz_" + unit)]
            for a, x in zip("xyz", v, strict=True):
                out[f"{stem}_{a}_{unit}"] = x
        else:
            out[k] = v
    return out


def _figure_data(comp: Comparison) -> dict[str, tuple[list[str], list[list[Any]]]]:
    """Numbers behind the figures that no table holds (per pose, per iteration, per singular value, ...)."""
    data: dict[str, tuple[list[str], list[list[Any]]]] = {}
    rows = []
    for m, r in comp.runs.items():
        for ref, e in r.errors.items():
            for k, lab in enumerate(e.labels):
                rows.append([m, ref, lab, e.position_mm[k], e.orientation_deg[k], *e.position_xyz_mm[k],
                             *e.orientation_xyz_deg[k]])
    if rows:
        data["validation_poses"] = (["method", "reference", "pose", "position_mm", "orientation_deg", "dx_mm",
                                     "dy_mm", "dz_mm", "rx_deg", "ry_deg", "rz_deg"], rows)
    if comp.learning_curve is not None:
        flat = [_flat(x) for x in comp.learning_curve.rows]
        keys = list(dict.fromkeys(k for x in flat for k in x))
        data["learning_curve_points"] = (keys, [[x.get(k, math.nan) for k in keys] for x in flat])
    rows = [[m, k + 1, float(s), float(s / r.result.identifiability.singular_values[0])]
            for m, r in comp.runs.items() if r.result.identifiability is not None
            for k, s in enumerate(r.result.identifiability.singular_values)]
    if rows:
        data["singular_values"] = (["method", "index", "singular_value", "relative"], rows)
    rows = [[m, h.iteration, h.cost] for m, r in comp.runs.items() for h in r.result.history]
    if rows:
        data["convergence"] = (["method", "iteration", "cost"], rows)
    norms = {m: r.result.residuals.norm for m, r in comp.runs.items()
             if r.result.residuals is not None and r.result.residuals.unit == "px" and len(r.result.residuals.du)}
    if norms:
        hi = max(float(np.percentile(v, 99.5)) for v in norms.values())
        bins = np.linspace(0.0, max(hi, 1e-6), 40)
        rows = []
        for m, v in norms.items():
            counts, _ = np.histogram(np.clip(v, 0, bins[-1]), bins)
            rows += [[m, float(bins[k]), float(bins[k + 1]), int(c)] for k, c in enumerate(counts)]
        data["reprojection_histogram"] = (["method", "bin_low_px", "bin_high_px", "corners"], rows)
    for m, r in comp.runs.items():
        C = r.result.correlation
        if C is not None:
            names = list(r.result.parameter_names)[: len(C)]
            data[f"correlation_{m}"] = (["parameter", *names], [[n, *map(float, row)] for n, row in zip(names, C,
                                                                                                         strict=True)])
    return data


def result_files(comparison: Comparison, out_dir: str, method: str) -> dict[str, str]:
    """The files of ``method``'s result folder under the report folder ``out_dir`` (``results/<method>``), as
    :func:`write_report` writes them (a task of its ``render``)."""
    return comparison.runs[method].result.folder_files(Path(out_dir) / "results" / method)


#: CPU seconds of each task of :func:`write_report`'s ``render`` (a figure by its key, a result folder by
#: ``results:<method>``) on the demo (AMD EPYC, 2026-12-25, docs/speed.md section 15); what orders them, longest
#: first, so that a long one does not start last while the other worker has nothing left (unlisted: 0.3 s)
PART_SECONDS = {"learning_curve_axes": 1.0, "parameters": 0.65, "convergence": 0.6, "learning_curve": 0.5,
                "singular_values": 0.45, "correlation": 0.45, "per_axis": 0.45, "accuracy": 0.4,
                "results:graph": 0.38, "timings": 0.25, "reprojection": 0.2, "results:staged": 0.05}


def report_part(comparison: Comparison, tracker: bool, out_dir: str, part: str) -> bytes | dict[str, str] | None:
    """One task of :func:`write_report`'s ``render``: ``figure:<key>`` -> the figure's PNG bytes
    (:func:`~fgcal.report.figures.figure_png`), ``results:<method>`` -> the method's result folder files
    (:func:`result_files`)."""
    from fgcal.report.figures import figure_png

    kind, key = part.split(":", 1)
    return figure_png(comparison, tracker, key) if kind == "figure" else result_files(comparison, out_dir, key)


def _render_parts(comparison: Comparison, tracker: bool, out_dir: str, save_results: bool, render: Renderer
                  ) -> tuple[list[str], Any]:
    """Start every figure and (``save_results``) result folder of the report as one list of tasks of ``render``,
    longest first (:data:`PART_SECONDS`; one list, so that the comparison is sent to the workers once and two
    workers get two tasks at a time, not four); returns the figure keys and a function that waits for
    ``(figure PNGs in key order, result files in method order)``."""
    from fgcal.report.figures import FIGURES, TRACKER_FIGURES

    keys = list(TRACKER_FIGURES if tracker else FIGURES)
    parts = [f"figure:{k}" for k in keys] + ([f"results:{m}" for m in comparison.runs] if save_results else [])
    order = sorted(parts, key=lambda p: -PART_SECONDS.get(p.removeprefix("figure:"), 0.3))   # stable: ties in order
    wait = render(report_part, order, (comparison, tracker, out_dir), "report", "report part")

    def values() -> tuple[list, list]:
        got = dict(zip(order, wait(), strict=True))
        return ([got[f"figure:{k}"] for k in keys],
                [got[f"results:{m}"] for m in comparison.runs] if save_results else [])
    return keys, values


def write_report(comparison: Comparison, out_dir: str | Path, force: bool = False, save_results: bool = True,
                 render: Renderer | None = None) -> Path:
    """Write the report folder atomically (temp folder + rename); an existing folder is replaced only with ``force``.

    Returns the report folder. ``save_results`` also writes each method's result folder under ``results/``.
    A :class:`~fgcal.records.comparison.TrackerComparison` gets the tracker report's figures, tables and sections.
    ``render``: the figures and the result folders' files are drawn up by the tasks it runs (e.g. on a cluster's
    workers; :func:`make_figures`, :func:`result_files`) while this process writes the tables; the same files.
    """
    from fgcal.report.figures import TRACKER_FIGURES, make_figures, write_figures
    from fgcal.report.html import render_html
    from fgcal.report.markdown import render_markdown
    from fgcal.report.tracker import TRACKER_SECTIONS, tracker_figure_data, tracker_tables

    tracker = isinstance(comparison, TrackerComparison)
    if save_results and not comparison.folders:       # the next commands name the saved result folders
        from dataclasses import replace

        comparison = replace(comparison, folders={m: str(Path(out_dir) / "results" / m) for m in comparison.runs})

    out = Path(out_dir)
    if out.exists() and not force:
        raise ReportError(f"{out} exists; pass force=True (CLI: --force) to replace it")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReportError(f"{out}: cannot create the report folder ({exc.strerror})") from None
    with writing_folder(out, replace=force) as tmp:
        spec = TRACKER_FIGURES if tracker else None
        if render is None:
            figures = make_figures(comparison, tmp / "figures", spec)
        else:
            figure_keys, parts = _render_parts(comparison, tracker, str(out), save_results, render)
        tables = tracker_tables(comparison) if tracker else report_tables(comparison)
        (tmp / "data").mkdir()
        files = []
        for t in tables:
            (tmp / "data" / f"{t.key}.csv").write_text(_csv_text(t.columns, t.rows), encoding="utf-8")
            files.append(f"data/{t.key}.csv")
        extra = tracker_figure_data(comparison) if tracker else {}
        for key, (header, rows) in {**_figure_data(comparison), **extra}.items():
            (tmp / "data" / f"{key}.csv").write_text(_csv_text(header, rows), encoding="utf-8")
            files.append(f"data/{key}.csv")
        (tmp / "summary.json").write_text(json.dumps(comparison.to_dict(), indent=1, allow_nan=False),
                                          encoding="utf-8")
        files.append("summary.json")
        pngs, drawn_up = parts() if render is not None else ([], [None] * len(comparison.runs))
        if save_results:
            for (m, r), texts in zip(comparison.runs.items(), drawn_up, strict=True):
                if texts is None:
                    r.result.save(tmp / "results" / m, named=out / "results" / m)
                else:
                    (tmp / "results" / m).mkdir(parents=True)
                    write_files(tmp / "results" / m, texts)
                files.append(f"results/{m}/")
        if render is not None:
            figures = write_figures(tmp / "figures", spec, dict(zip(figure_keys, pngs, strict=True)))
        files += [f"figures/{f.path.name}" for f in figures]
        sections = TRACKER_SECTIONS if tracker else None
        (tmp / "report.md").write_text(render_markdown(comparison, figures, tables, files, sections),
                                       encoding="utf-8")
        (tmp / "report.html").write_text(render_html(comparison, figures, tables, files, sections),
                                         encoding="utf-8")
    return out
