"""``fgcal history report``: a robot's calibrations and checks over time, as one self-contained HTML page.

Report folder (written atomically, like the compare report)::

    report.html   summary.json   figures/<key>.png
    data/calibrations.csv  data/checks.csv  data/parameters.csv (every parameter of every entry with its 1σ)

Figures: held-out errors over time; hand-eye (or tracker frames) relative to the first entry with 1σ bands;
intrinsics likewise; the kinematic parameters that moved most (in units of their 1σ); checks (measured / predicted
residual, coloured by verdict). The calibration in force is marked (filled), hand-eye refits are diamonds.
"""

from __future__ import annotations

import csv
import html
import io
import json
import math
from pathlib import Path

import numpy as np

from fgcal.errors import FgcalError
from fgcal.io.atomic import writing_folder
from fgcal.io.history_db import CalibrationEntry, CheckEntry, HistoryDB, parameter_series
from fgcal.kinematics.lie import log_so3
from fgcal.records.comparison import Table
from fgcal.report.figures import FigureFile
from fgcal.report.html import CSS, figure_html, html_table

#: kinematic parameters shown: those whose change from the first entry is largest in units of its 1σ
N_KINEMATIC_PANELS = 6


class HistoryReportError(FgcalError):
    """A history report cannot be written (no calibrations, output folder)."""


def _dates(values: list[str]) -> np.ndarray:
    return np.array([np.datetime64(v.rstrip("Z")) for v in values])


def _heldout(e: CalibrationEntry) -> tuple[float, float, float]:
    h = e.record.get("heldout") or {}
    pos = (h.get("validation") or h.get("validation_vs_truth") or {}).get("position_mean_mm")
    px = h.get("validation_reprojection_rms_px")
    pred = e.record.get("predicted_position_error_mm")
    return tuple(math.nan if x is None else float(x) for x in (pos, px, pred))


def _in_force(entries: list[CalibrationEntry]) -> int | None:
    good = [e for e in entries if e.status == "calibrated"]
    return good[-1].id if good else None


def _series(entries: list[CalibrationEntry], name: str, unit: str, values: np.ndarray, sigmas: np.ndarray):  # noqa: ANN202
    from fgcal.report.history_figures import Series

    return Series(name, unit, _dates([e.date_utc for e in entries]), values, sigmas, [e.id for e in entries],
                  _in_force(entries), {e.id for e in entries if e.kind != "calibration"})


def _transform_series(entries: list[CalibrationEntry]) -> list[list]:
    """Per transform two panels: x, y, z [mm] relative to the first entry, and the rotation from the first [deg]
    (1σ: each entry's own)."""
    out = []
    for name in (entries[0].record.get("transforms") or {}):
        recs = [(e.record.get("transforms") or {}).get(name) for e in entries]
        ref = next(r for r in recs if r is not None)
        R0 = np.array(ref["matrix"], float)[:3, :3]
        xyz = []
        for k, ax in enumerate("xyz"):
            v = np.array([np.nan if r is None else 1e3 * (r["xyz_m"][k] - ref["xyz_m"][k]) for r in recs])
            s = np.array([np.nan if r is None or r["sigma"][3 + k] is None else 1e3 * r["sigma"][3 + k] for r in recs])
            xyz.append(_series(entries, f"{name} {ax}", "mm, from the first entry", v, s))
        rot = np.array([np.nan if r is None else np.degrees(np.linalg.norm(
            log_so3(np.array(r["matrix"], float)[:3, :3] @ R0.T))) for r in recs])
        rs = np.array([np.nan if r is None or any(x is None for x in r["sigma"][:3]) else
                       np.degrees(np.linalg.norm(r["sigma"][:3])) for r in recs])
        out += [xyz, [_series(entries, f"{name} rotation from the first entry", "deg", rot, rs)]]
    return out


def _intrinsics_series(entries: list[CalibrationEntry]) -> list[list]:
    """Two panels: fx, fy and cx, cy [px] (each with its 1σ)."""
    series = []
    for k in ("fx", "fy", "cx", "cy"):
        v = np.array([np.nan if not e.record.get("intrinsics") else float(e.record["intrinsics"][k]) for e in entries])
        s = np.array([np.nan if not e.record.get("intrinsics") else
                      float((e.record["intrinsics"].get("sigma") or {}).get(k, np.nan) or np.nan) for e in entries])
        series.append(_series(entries, k, "px", v, s))
    return [series[:2], series[2:]]


def _kinematic_series(entries: list[CalibrationEntry]) -> list:
    """The kinematic parameters (not poses, markers, intrinsics) that changed most in units of their 1σ."""
    skip = ("T_", "marker", "fx", "fy", "cx", "cy", "k1", "k2", "k3", "p1", "p2", "target_scale")
    names = [p["name"] for p in entries[0].record.get("parameters", []) if not p["name"].startswith(skip)]
    scored = []
    for n in names:
        v, s = parameter_series(entries, n)
        if np.isfinite(v).sum() < 1:
            continue
        d = np.abs(v - v[np.isfinite(v)][0])
        score = float(np.nanmax(d / np.where(np.isfinite(s) & (s > 0), s, np.inf))) if len(v) > 1 else 0.0
        scored.append((score, n, v, s))
    scored.sort(key=lambda x: -x[0])
    return [[_series(entries, n, "model unit", v, s)] for _, n, v, s in scored[:N_KINEMATIC_PANELS]]


def check_ratio(summary: dict) -> float:
    """Measured / predicted RMS residual of a check (in px, else mm: a tracker's position rows)."""
    meas, pred = summary.get("measured_rms") or {}, summary.get("predicted_rms") or {}
    unit = next((u for u in ("px", "mm") if u in meas), next(iter(meas), ""))
    return meas[unit] / pred[unit] if meas.get(unit) is not None and pred.get(unit) else math.nan


def _tables(entries: list[CalibrationEntry], checks: list[CheckEntry]) -> list[Table]:
    force = _in_force(entries)
    cal_rows = []
    for e in entries:
        pos, px, pred = _heldout(e)
        cal_rows.append([e.id, e.date_utc, e.kind, e.method, e.error_model or "", e.status,
                         "yes" if e.id == force else "", pos, px, pred, e.dataset_fingerprint or "", e.source])
    chk_rows = []
    for c in checks:
        s = c.summary
        chk_rows.append([c.id, c.date_utc, c.calibration_id, c.verdict, (s.get("reasons") or [""])[0],
                         s.get("n_poses"), check_ratio(s), s.get("p_value"), c.refit_id or "",
                         c.dataset_fingerprint or ""])
    return [Table("calibrations", "Calibrations",
                  ["entry", "date (UTC)", "kind", "method", "error model", "verdict", "in force",
                   "held-out ΔP mean [mm]", "held-out reprojection RMS [px]", "predicted ΔP [mm]",
                   "dataset fingerprint", "source"], cal_rows,
                  "Held-out: the calibration's own validation set (measured tool poses, or the simulated truth)."),
            Table("checks", "Checks", ["check", "date (UTC)", "of entry", "verdict", "what the check found",
                                       "poses", "measured / predicted RMS", "p (no change)", "refit entry",
                                       "dataset fingerprint"], chk_rows,
                  "A check scores a few new poses against the calibration in force (docs/history.md).")]


def _csv(header: list[str], rows: list[list]) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow(["" if isinstance(v, float) and not math.isfinite(v) else (f"{v:.9g}" if isinstance(v, float)
                                                                               else v) for v in r])
    return out.getvalue()


def _figures(entries: list[CalibrationEntry], checks: list[CheckEntry], folder: Path) -> list[FigureFile]:
    from fgcal.report.history_figures import plot_checks, plot_series_grid

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    pos = np.array([_heldout(e)[0] for e in entries])
    px = np.array([_heldout(e)[1] for e in entries])
    pred = np.array([_heldout(e)[2] for e in entries])
    held = [[_series(entries, "held-out ΔP mean (band: predicted ΔP)", "mm", pos, pred)],
            [_series(entries, "held-out reprojection RMS", "px", px, np.full(len(px), np.nan))]]
    specs = [("heldout", held, "Held-out errors over time", "Each calibration's error on its own held-out set; "
              "the band is the validation ΔP its covariance predicts (entries solved before 2026-12-24: the "
              "camera-frame 1σ of the target position)."),
             ("transforms", _transform_series(entries), "Hand-eye (tracker frames) over time",
              "Relative to the first entry, with each entry's 1σ; a bumped camera or target shows as a step."),
             ("intrinsics", _intrinsics_series(entries), "Intrinsics over time", "fx, fy, cx, cy with 1σ."),
             ("kinematics", _kinematic_series(entries), "Kinematic parameters that moved most",
              f"The {N_KINEMATIC_PANELS} error-model parameters whose change from the first entry is largest in units "
              "of their 1σ.")]
    for key, series, title, caption in specs:
        path = folder / f"{key}.png"
        if plot_series_grid(series, path, title, ncols=2 if key in ("heldout", "intrinsics", "transforms") else 3):
            out.append(FigureFile(key, path, title, caption))
    if checks:
        ratio = [check_ratio(c.summary) for c in checks]
        path = folder / "checks.png"
        if plot_checks(_dates([c.date_utc for c in checks]), np.array(ratio), [c.verdict for c in checks],
                       [f"check {c.id}" + (f": {c.hypothesis}" if c.hypothesis else "") for c in checks], path,
                       (_dates([e.date_utc for e in entries]), [e.id for e in entries])):
            out.append(FigureFile("checks", path, "Checks over time", "Measured / predicted RMS residual of each "
                                  "check set against the calibration it checked (1: as predicted)."))
    return out


def _page(robot: str, db_path: Path, entries: list[CalibrationEntry], checks: list[CheckEntry],
          figures: list[FigureFile], tables: list[Table], files: list[str]) -> str:
    force = _in_force(entries)
    last = checks[-1] if checks else None
    e = next((x for x in entries if x.id == force), None)
    cards = [f"<div><span>calibration in force</span><b>{'entry ' + str(force) if force else 'none'}</b>"
             f"<span>{html.escape(e.date_utc if e else '')}</span></div>",
             f"<div><span>latest check</span><b>{html.escape(last.verdict) if last else 'none'}</b>"
             f"<span>{html.escape(last.date_utc if last else '')}</span></div>",
             f"<div><span>history</span><b>{len(entries)} calibration(s)</b><span>{len(checks)} check(s)</span></div>"]
    body = [f'<div class="kpi">{"".join(cards)}</div>']
    if last is not None and last.verdict != "STILL GOOD" and (last.refit_id is None or last.refit_id != force):
        body.append(f'<div class="notes">The latest check ({html.escape(last.date_utc)}) says '
                    f"<b>{html.escape(last.verdict)}</b>: {html.escape('; '.join(last.summary.get('reasons') or []))}"
                    f" — to do: {html.escape('; '.join(last.summary.get('advice') or []))}</div>")
    sections = [("Summary", body + [html_table(tables[0])]), ("Checks", [html_table(tables[1])]),
                ("Over time", [figure_html(f) for f in figures])]
    out = []
    for k, (title, parts) in enumerate(sections):
        out.append(f'<section id="s{k}"><h2>{html.escape(title)}</h2>{"".join(parts)}</section>')
    out.append('<section id="files"><h2>Files</h2><ul>' + "".join(f"<li><code>{html.escape(f)}</code></li>"
                                                                  for f in files) + "</ul></section>")
    title = f"Calibration history: {robot}"
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>"
            f"<header><h1>{html.escape(title)}</h1><p>History file <code>{html.escape(str(db_path))}</code></p>"
            "</header><nav>" + "".join(f'<a href="#s{k}">{t}</a>' for k, (t, _) in enumerate(sections)) +
            f'<a href="#files">Files</a></nav><main>{"".join(out)}</main></body></html>\n')


def write_history_report(db: HistoryDB, robot: str, out_dir: str | Path, force: bool = False) -> Path:
    """Write the report folder of one robot's history (module docstring); returns the folder."""
    out = Path(out_dir)
    if out.exists() and not force:
        raise HistoryReportError(f"{out} exists; pass --force to replace it")
    entries, checks = db.calibrations(robot), db.checks(robot)
    if not entries:
        raise HistoryReportError(f"{db.path}: robot {robot} has no calibrations to report")
    with writing_folder(out) as tmp:
        figures = _figures(entries, checks, tmp / "figures")
        tables = _tables(entries, checks)
        (tmp / "data").mkdir()
        files = []
        for t in tables:
            (tmp / "data" / f"{t.key}.csv").write_text(_csv(t.columns, t.rows), encoding="utf-8")
            files.append(f"data/{t.key}.csv")
        params = [[e.id, e.date_utc, p["name"], p.get("value"), p.get("sigma")] for e in entries
                  for p in e.record.get("parameters", [])]
        (tmp / "data" / "parameters.csv").write_text(_csv(["entry", "date (UTC)", "parameter", "value", "sigma"],
                                                          params), encoding="utf-8")
        files.append("data/parameters.csv")
        summary = {"robot": robot, "history": str(db.path), "in_force": _in_force(entries),
                   "calibrations": [t for t in tables[0].rows], "checks": [c.summary | {"id": c.id, "date_utc":
                                                                                      c.date_utc} for c in checks]}
        (tmp / "summary.json").write_text(json.dumps(summary, indent=1, default=str), encoding="utf-8")
        files += ["summary.json"] + [f"figures/{f.path.name}" for f in figures]
        (tmp / "report.html").write_text(_page(robot, db.path, entries, checks, figures, tables, files),
                                         encoding="utf-8")
    return out


__all__ = ["HistoryReportError", "write_history_report"]
