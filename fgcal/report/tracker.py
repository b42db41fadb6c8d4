"""The tables and figure data of a laser-tracker comparison (a :class:`~fgcal.records.comparison.TrackerComparison`
from :func:`fgcal.experiments.compare_tracker`): validation errors per model, percentiles, the fitted frames,
learning curve and run times.

Units: positions in mm, angles in deg, times in s; twists ω unitless, v in m.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from fgcal.kinematics.lie import log_so3
from fgcal.records.comparison import FRAMES, REFERENCE, Comparison, PoseErrors, Table, TrackerComparison
from fgcal.report.tables import report_tables

_NAME = {"staged": "staged (paper)", "graph": "joint graph", "nominal": "nominal model"}


# ---- tables ---------------------------------------------------------------------------------------------
def _stats_row(name: str, s: dict) -> list[Any]:
    return [name, s["n"], *[s[k] for k in ("position_mean_mm", "position_rms_mm", "position_max_mm",
                                           "orientation_mean_deg", "orientation_rms_deg", "orientation_max_deg")]]


def _axes_row(name: str, s: dict) -> list[Any]:
    return [name, *s["position_mean_abs_xyz_mm"], *s["orientation_mean_abs_xyz_deg"]]


def _percentile_rows(comp: TrackerComparison) -> list[list[Any]]:
    rows = []
    for m, e in error_sets(comp).items():
        for what, v, unit in (("position", e.position_mm, "mm"), ("orientation", e.orientation_deg, "deg")):
            if np.isfinite(v).all():
                rows.append([_NAME.get(m, m), f"{what} [{unit}]", *np.percentile(v, [50, 90, 95, 99]).tolist()])
    return rows


def error_sets(comp: Comparison) -> dict[str, PoseErrors]:
    """method -> its validation errors vs. the tracker, the nominal model last (empty without validation)."""
    out = {m: r.errors[REFERENCE] for m, r in comp.runs.items() if REFERENCE in r.errors}
    nominal = next((r.errors["nominal"] for r in comp.runs.values() if "nominal" in r.errors), None)
    if nominal is not None:
        out["nominal"] = nominal
    return out


def _frame_rows(comp: TrackerComparison) -> list[list[Any]]:
    rows = []
    for m, f in comp.frames.items():
        for name, T in f.items():
            scale = 1e3 if name == "T_tool_probe" else 1.0
            rows.append([_NAME.get(m, m), name, *(scale * np.asarray(T)[:3, 3]).tolist(),
                         *np.degrees(log_so3(np.asarray(T)[:3, :3])).tolist()])
    graph = comp.runs.get("graph")
    if graph is not None and len(graph.result.parameter_sigmas):
        index = {n: k for k, n in enumerate(graph.result.parameter_names)}
        sig = graph.result.parameter_sigmas
        for name in FRAMES:
            scale = 1e3 if name == "T_tool_probe" else 1.0
            t = [scale * sig[index[f"{name}.{c}_m"]] for c in "xyz"]
            r = [math.degrees(sig[index[f"{name}.r{c}_rad"]]) for c in "xyz"]
            rows.append(["joint graph 1σ", name, *t, *r])
    return rows


def tracker_tables(comp: TrackerComparison) -> list[Table]:
    """The report's tables (the generic status, parameter, identifiability and timing tables of
    :func:`fgcal.report.tables.report_tables`, plus the tracker's accuracy, error, frame, learning-curve and
    repeatability tables)."""
    generic = {t.key: t for t in report_tables(replace(comp, learning_curve=None))}
    tables = [replace(generic["overview"]), *[generic[k] for k in ("verdict", "checks", "choices") if k in generic],
              replace(generic["status"], note="Final cost: staged = RMS position error² of the POE identification "
                                              "[mm²]; graph = ½Σ‖r/σ‖² over all whitened tracker residuals [-].")]
    sets = error_sets(comp)
    sums = {m: e.summary() for m, e in sets.items()}
    if sums:
        tables.append(Table("accuracy", "Validation accuracy vs. the laser tracker (eqs. 37–38)",
                            ["model", "measurements", "ΔP mean [mm]", "RMS [mm]", "max [mm]", "ΔR mean [deg]",
                             "RMS [deg]", "max [deg]"], [_stats_row(_NAME.get(m, m), s) for m, s in sums.items()],
                            "Every model with its own frames fitted on the calibration rows; nominal model = nominal "
                            "kinematics, frames fitted only."))
        tables.append(Table("per_axis", "Per-axis validation errors (robot base frame)",
                            ["model", "|x| [mm]", "|y| [mm]", "|z| [mm]", "about x [deg]", "about y [deg]",
                             "about z [deg]"], [_axes_row(_NAME.get(m, m), s) for m, s in sums.items()],
                            "Mean absolute error along / about the x, y, z axes of the robot base frame."))
        tables.append(Table("error_percentiles", "Distribution of the validation errors",
                            ["model", "error", "median", "90th pct", "95th pct", "99th pct"], _percentile_rows(comp)))
    for key in ("parameters", "error_model", "model_parameters", "identifiability"):
        if key in generic:
            tables.append(generic[key])
    tables += [t for k, t in generic.items() if k.startswith("model_selection_")]
    tables.append(Table("frames", "Fitted frames: T_tracker_base [m] and T_tool_probe [mm], rotation vectors [deg]",
                        ["model", "frame", "x", "y", "z", "rx [deg]", "ry [deg]", "rz [deg]"], _frame_rows(comp),
                        "Translation of T_tracker_base in m, of T_tool_probe in mm; rotation vector log(R) in deg. "
                        "Graph 1σ: marginal sigmas in the tangent space (translation along the frame's own axes)."))
    t = generic["timings"]
    keep = [k for k, c in enumerate(t.columns) if c != "wall_total [s]"]   # = the wall column
    rows = [[row[k] for k in keep] for row in t.rows]
    rows.append([_NAME["nominal"], *([math.nan] * (len(keep) - 2)), comp.nominal_wall_s])
    tables.append(replace(t, columns=[t.columns[k] for k in keep], rows=rows,
                          note="Wall time includes scoring on the validation rows; the nominal model is the frame fit "
                               "only."))
    lc = comp.learning_curve
    if lc is not None:
        cols = ["calibration configurations", "measurements"]
        for m in comp.methods:
            cols += [f"{_NAME.get(m, m)} ΔP [mm]", f"{_NAME.get(m, m)} ΔR [deg]", f"{_NAME.get(m, m)} status"]
        rows, reasons = [], {}
        for n in lc.sizes:
            pts = {r["method"]: r for r in lc.rows if r["n_poses"] == n}
            row: list[Any] = [n, next(iter(pts.values()))["n_measurements"]]
            for m in comp.methods:
                r = pts.get(m, {})
                status = r.get("status", "—")
                if status.startswith("failed"):
                    reasons.setdefault(_NAME.get(m, m), status.removeprefix("failed: "))
                    status = "failed"
                row += [r.get("position_mean_mm", math.nan), r.get("orientation_mean_deg", math.nan), status]
            rows.append(row)
        tables.append(Table("learning_curve", "Learning curve (validation vs. the laser tracker)", cols, rows,
                            "Nested subsets of the calibration configurations in a seeded random order; every point "
                            "uses the same validation rows." + "".join(f" {m} failed: {why}."
                                                                       for m, why in reasons.items())))
    if comp.repeatability:
        rows = [[x.config, x.label, x.n_frames, x.position_mm, *[f"±{v:.4g}" for v in x.orientation_abc_deg]]
                for x in comp.repeatability]
        pr = np.array([x.position_mm for x in comp.repeatability])
        orr = np.array([x.orientation_abc_deg for x in comp.repeatability]).mean(axis=0)
        rows.append(["mean", "—", int(sum(x.n_frames for x in comp.repeatability)), float(pr.mean()),
                     *[f"±{v:.4g}" for v in orr]])
        tables.append(Table("repeatability", "Repeatability measured by the tracker (Table 2 layout)",
                            ["configuration (pose_id)", "first row", "measurements", "PR [mm]", "OR_a [deg]",
                             "OR_b [deg]", "OR_c [deg]"], rows,
                            "Eq. 39 (PR) and eqs. 42–44 (OR about the base x, y, z axes) over the repeated "
                            "measurements of each configuration, tracker poses in the graph's base frame."))
    return tables


#: The tracker report's sections (same item syntax as :data:`fgcal.report.tables.SECTIONS`).
TRACKER_SECTIONS: list[tuple[str, list[str]]] = [
    ("Verdict", ["table:verdict", "table:checks", "table:choices"]),
    ("Summary", ["table:status", "table:accuracy", "figure:accuracy"]),
    ("Learning curve", ["figure:learning_curve", "figure:learning_curve_axes", "table:learning_curve"]),
    ("Per-axis errors", ["table:per_axis", "figure:per_axis"]),
    ("Error distribution", ["figure:error_histogram", "table:error_percentiles"]),
    ("Estimated parameters", ["figure:parameters", "table:parameters", "table:frames"]),
    ("Kinematic error model", ["table:error_model", "table:model_parameters", "tables:model_selection_"]),
    ("Identifiability and correlation", ["table:identifiability", "figure:singular_values", "figure:correlation"]),
    ("Convergence and run times", ["figure:convergence", "table:timings", "figure:timings"]),
    ("Repeatability", ["table:repeatability"]),
    ("Dataset", ["table:overview"]),
]


def error_histogram_bins(values: Sequence[np.ndarray], n_bins: int = 40) -> np.ndarray:
    """Common bin edges from 0 to the largest 99.5th percentile of the value sets (last bin: clipped outliers)."""
    hi = max(float(np.percentile(v, 99.5)) for v in values)
    return np.linspace(0.0, max(hi, 1e-9), n_bins + 1)


def tracker_figure_data(comp: TrackerComparison) -> dict[str, tuple[list[str], list[list[Any]]]]:
    """Numbers behind the error histograms: (header, rows) of ``data/error_histogram.csv``."""
    rows = []
    sets = error_sets(comp)
    for what, attr, unit in (("position", "position_mm", "mm"), ("orientation", "orientation_deg", "deg")):
        vals = {m: getattr(e, attr) for m, e in sets.items() if np.isfinite(getattr(e, attr)).all()}
        if not vals:
            continue
        bins = error_histogram_bins(list(vals.values()))
        for m, v in vals.items():
            counts, _ = np.histogram(np.clip(v, 0, bins[-1]), bins)
            rows += [[m, what, unit, float(bins[k]), float(bins[k + 1]), int(c)] for k, c in enumerate(counts)]
    return {"error_histogram": (["model", "error", "unit", "bin_low", "bin_high", "measurements"], rows)} if rows \
        else {}


__all__ = ["TRACKER_SECTIONS", "error_histogram_bins", "error_sets", "tracker_figure_data", "tracker_tables"]
