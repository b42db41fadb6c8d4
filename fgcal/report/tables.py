"""The comparison report's tables (raw cell values, shared by the Markdown and HTML writers and the CSV files)
and its sections, from a typed :class:`~fgcal.records.comparison.Comparison`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fgcal.records.comparison import Comparison, Table, _method_name, reprojection_stats
from fgcal.records.digest import (
    CHECKS_COLUMNS,
    CHOICES_COLUMNS,
    VERDICT_COLUMNS,
    checks_rows,
    choices_rows,
    verdict_summary_rows,
)


def _get(d: dict | None, key: str, axis: int | None = None) -> float:
    if not d or key not in d or d[key] is None:
        return math.nan
    v = d[key]
    if axis is not None:
        return float(v[axis]) if isinstance(v, list | tuple) and len(v) > axis else math.nan
    return float(v)


_REF_NAME = {"truth": "true tool pose", "camera": "camera-measured tool pose"}


def verdict_tables(comp: Comparison) -> list[Table]:
    """The verdict of each method, its checks and the defaults' cross-validated choices (what to read first)."""
    runs = [(_method_name(m), r.result) for m, r in comp.runs.items()]
    tables = [Table("verdict", "Verdict", VERDICT_COLUMNS, verdict_summary_rows(runs),
                    "CALIBRATED / NOT TRUSTED / NOT CONVERGED / NOT IDENTIFIABLE (docs/trust.md); predicted: the "
                    "mean validation ΔP after the base / tool registration, from the covariance (what fgcal plan "
                    "predicts).")]
    checks = [[name, *row] for name, res in runs for row in checks_rows(res.get_verdict())]
    if checks:
        tables.append(Table("checks", "Checks", ["method", *CHECKS_COLUMNS], checks,
                            "The checks of the result against its data, failed ones first (docs/trust.md)."))
    choices = [[name, *row] for name, res in runs for row in choices_rows(res.choices)]
    if choices:
        tables.append(Table("choices", "Choices", ["method", *CHOICES_COLUMNS], choices,
                            "Defaults decided on this dataset by grouped cross-validation over the calibration "
                            "configurations (baseline first; another candidate only when better by more than one "
                            "paired SE)."))
    return tables


def _status_table(comp: Comparison) -> list[Table]:
    """Solver status per method (final cost with its name and unit)."""
    tables: list[Table] = []
    rows = []
    for m, r in comp.runs.items():
        res = r.result
        rows.append([_method_name(m), res.status, "yes" if res.converged else "no",
                     len(res.history) - 1 if res.history else math.nan,
                     res.history[-1].cost if res.history else math.nan, r.wall_s,
                     res.message or "—"])
    last = {m: r.result.history[-1] for m, r in comp.runs.items() if r.result.history}
    costs = sorted(f"{_method_name(m)}: {h.cost_name} [{h.cost_unit}]"
                   for m, h in last.items())
    tables.append(Table("status", "Solver status", ["method", "status", "converged", "iterations", "final cost",
                                                    "wall time [s]", "message"], rows,
                        "Final cost: " + "; ".join(costs) + " (whitened cost: ½Σ‖r/σ‖² over all whitened "
                        "residuals)."))
    return tables


def _accuracy_tables(comp: Comparison) -> list[Table]:
    """Validation accuracy and per-axis errors against each reference."""
    tables: list[Table] = []
    acc, axes = [], []
    for ref in ("truth", "camera"):
        per = [(m, r.accuracy[ref]) for m, r in comp.runs.items() if ref in r.accuracy]
        nominal = next((r.accuracy["nominal"] for r in comp.runs.values() if "nominal" in r.accuracy), None)
        if ref == "truth" and nominal is not None and per:
            per.append(("nominal", nominal))
        for m, s in per:
            acc.append([_method_name(m), _REF_NAME[ref], int(_get(s, "n")) if _finite(_get(s, "n")) else math.nan,
                        *[_get(s, k) for k in ("position_mean_mm", "position_rms_mm", "position_max_mm",
                                               "orientation_mean_deg", "orientation_rms_deg", "orientation_max_deg")]])
            axes.append([_method_name(m), _REF_NAME[ref],
                         *[_get(s, "position_mean_abs_xyz_mm", k) for k in range(3)],
                         *[_get(s, "orientation_mean_abs_xyz_deg", k) for k in range(3)]])
    if acc:
        tables.append(Table("accuracy", "Validation accuracy (eqs. 37–38)",
                            ["method", "reference", "poses", "ΔP mean [mm]", "RMS [mm]", "max [mm]", "ΔR mean [deg]",
                             "RMS [deg]", "max [deg]"], acc,
                            "Against the true tool pose after a base/tool registration fitted on the calibration "
                            "poses; against the camera in each method's own hand-eye frames."))
        tables.append(Table("per_axis", "Per-axis validation errors (Figs. 16–17)",
                            ["method", "reference", "|x| [mm]", "|y| [mm]", "|z| [mm]", "about x [deg]",
                             "about y [deg]", "about z [deg]"], axes, "Mean absolute error along / about the base "
                            "axes."))
    return tables


def _reprojection_table(comp: Comparison) -> list[Table]:
    """Reprojection error statistics per method [px]."""
    tables: list[Table] = []
    rows = []
    for m, r in comp.runs.items():
        s = reprojection_stats(r.result)
        rows.append([_method_name(m), s["n_corners"], s["rms_px"], s["median_px"], s["p95_px"], s["max_px"],
                     s["validation_rms_px"]])
    tables.append(Table("reprojection", "Reprojection error", ["method", "corners", "RMS [px]", "median [px]",
                                                                "95th pct [px]", "max [px]", "validation RMS [px]"],
                        rows, "Calibration images; validation RMS: validation corners predicted from the joint "
                        "readings by the calibrated model."))
    return tables


def _parameter_table(comp: Comparison) -> list[Table]:
    """Estimated twists (deviations from nominal when a nominal exists)."""
    tables: list[Table] = []
    ptabs = {m: r.parameters for m, r in comp.runs.items() if r.parameters is not None}
    if ptabs:
        first = next(iter(ptabs.values()))
        truth = next((t.truth for t in ptabs.values() if t.truth is not None), None)
        has_nominal = bool(np.isfinite(first.nominal).all())
        if has_nominal:
            cols = ["parameter", "nominal"] + (["truth − nominal"] if truth is not None else [])
            for m in ptabs:
                cols += [f"{_method_name(m)} − nominal", f"{_method_name(m)} 1σ"]
            rows = []
            for k, name in enumerate(first.names):
                row: list[Any] = [name, first.nominal[k]]
                row += [1e3 * (truth[k] - first.nominal[k])] if truth is not None else []
                for t in ptabs.values():
                    row += [1e3 * (t.estimate[k] - t.nominal[k]), 1e3 * t.sigma[k]]
                rows.append(row)
            title = "Estimated joint twists: deviations from nominal [×10⁻³ for ω, mm for v]"
        else:
            cols = ["parameter"] + [c for m in ptabs for c in (f"{_method_name(m)}", f"{_method_name(m)} 1σ")]
            rows = [[name, *[x for t in ptabs.values() for x in (t.estimate[k], t.sigma[k])]]
                    for k, name in enumerate(first.names)]
            title = "Estimated joint twists [ω unitless, v in m]"
        reg = any(t.registered for t in ptabs.values())
        tables.append(Table("parameters", title, cols, rows,
                            "Estimates registered to the true base frame (twists are defined up to the base gauge); "
                            "nominal in [-] / [m]; the staged pipeline gives no 1σ." if reg else
                            "Twists in each method's base frame; nominal in [-] / [m]."))
    return tables


#: error-model parameter suffix -> (unit label, factor from SI) for the model-parameter table
_MODEL_UNITS = {"axis_a1": ("mrad", 1e3), "axis_a2": ("mrad", 1e3), "line_t1": ("mm", 1e3), "line_t2": ("mm", 1e3),
                "offset": ("mrad", 1e3), "gain": ("ppm", 1e6), "compliance": ("µrad/Nm", 1e6),
                "payload.mass": ("kg", 1.0), "gravity.tilt_a1": ("mrad", 1e3), "gravity.tilt_a2": ("mrad", 1e3),
                **{f"periodic_{f}{k}": ("µrad", 1e6) for f in ("sin", "cos") for k in range(1, 9)}}


def _model_unit(name: str) -> tuple[str, float] | None:
    return next((u for suffix, u in _MODEL_UNITS.items() if name == suffix or name.endswith("." + suffix)), None)


def model_tables(comp: Comparison) -> list[Table]:
    """The kinematic error model of each method (docs/error-models.md): its name and physical values
    (compliances in µrad/Nm with 1σ), its parameters with 1σ in physical units (the ``poe`` twists are in the
    parameter table), and the cross-validation table when ``--model auto`` / select-model ran."""
    tables: list[Table] = []
    rows, prows = [], []
    for m, r in comp.runs.items():
        mod = r.result.model_values
        if mod is None:
            continue
        sig = mod.compliance_sigma_urad_per_nm or {}
        comp_txt = "; ".join(f"{j} {v:.2f} ± {sig[j]:.2f}" if j in sig else f"{j} {v:.2f}"
                             for j, v in (mod.compliance_urad_per_nm or {}).items())
        gains = mod.joint_gain_ppm or []
        name = r.result.error_model.name if r.result.error_model is not None else mod.model
        rows.append([_method_name(m), name, mod.n_parameters, comp_txt or "—",
                     float(np.max(np.abs(gains))) if len(gains) else math.nan,
                     math.nan if mod.payload_kg is None else mod.payload_kg,
                     math.nan if mod.gravity_tilt_mrad is None else mod.gravity_tilt_mrad])
        res = r.result
        for k, name in enumerate(res.parameter_names):
            unit = _model_unit(name)
            if unit is None or k >= len(res.parameter_values):
                continue
            sd = res.parameter_sigmas[k] if k < len(res.parameter_sigmas) else math.nan
            prows.append([_method_name(m), name, unit[0], unit[1] * float(res.parameter_values[k]),
                          unit[1] * float(sd)])
    if rows:
        tables.append(Table("error_model", "Kinematic error model", ["method", "model", "parameters",
                                                                    "compliance [µrad/Nm] (1σ)", "max |gain| [ppm]",
                                                                    "payload [kg]", "gravity tilt [mrad]"], rows,
                            "docs/error-models.md; compliance sigmas are marginals assuming the measurement sigmas; "
                            "gains are ‖ω‖ − 1 of the calibrated twists."))
    if prows:
        tables.append(Table("model_parameters", "Error-model parameters (deviations from the nominal robot)",
                            ["method", "parameter", "unit", "estimate", "1σ"], prows,
                            "dh: axis tilts and line shifts per joint; offsets; compliance c [µrad/Nm]; 1σ from the "
                            "graph's marginal covariance (— without one)."))
    for m, r in comp.runs.items():
        sel = r.result.model_selection
        if sel is None:
            continue
        u = sel.unit
        truth = any(x.blocked is not None and x.blocked.truth_position_mean_mm is not None for x in sel.rows)
        cols = ["model", "prior scale", "free params", "rank", "cond", f"k-fold mean [{u}]", f"blocked mean [{u}]",
                f"blocked SE [{u}]", f"blocked max [{u}]"] + (["blocked truth ΔP [mm]"] if truth else [])
        srows = [[x.model, "none" if x.prior_scale is None else x.prior_scale, x.free_parameters, x.rank, x.cond,
                  x.kfold.mean, x.blocked.mean, x.blocked.se, x.blocked.max]
                 + ([math.nan if x.blocked.truth_position_mean_mm is None else x.blocked.truth_position_mean_mm]
                    if truth else [])
                 for x in sel.rows]
        tables.append(Table(f"model_selection_{m}", f"Model selection by cross-validation ({_method_name(m)}): "
                            f"chosen {sel.chosen_model}, prior scale {sel.chosen_prior_scale}", cols, srows,
                            f"{sel.reason}. Splits grouped by configuration: k-fold and blocked (held-out joint-"
                            "range extremes); " + ("held-out reprojection RMS [px]." if u == "px" else
                                                   "held-out position error [mm].")))
    return tables


def _identifiability_table(comp: Comparison) -> list[Table]:
    """Rank, condition number and undetermined directions per method."""
    tables: list[Table] = []
    rows = []
    for m, r in comp.runs.items():
        i = r.result.identifiability
        if i is None:
            continue
        dirs = i.describe_directions() if len(i.unidentifiable) else []
        rows.append([_method_name(m), i.n_parameters, i.rank, i.condition_number,
                     float(np.min(i.singular_values)) if len(i.singular_values) else math.nan,
                     "; ".join(dirs) if dirs else "none"])
    if rows:
        tables.append(Table("identifiability", "Identifiability", ["method", "parameters", "rank",
                                                                   "condition number", "smallest s [-]",
                                                                   "undetermined directions"], rows))
    return tables


def _timings_table(comp: Comparison) -> list[Table]:
    """Run time per stage and method [s]."""
    tables: list[Table] = []
    stages = list(dict.fromkeys(k for r in comp.runs.values() for k in r.result.timings))
    rows = [[_method_name(m), *[r.result.timings.get(s, math.nan) for s in stages], r.wall_s]
            for m, r in comp.runs.items()]
    tables.append(Table("timings", "Run times [s]", ["method", *[f"{s} [s]" for s in stages], "wall [s]"], rows,
                        "Wall time includes scoring; the graph's includes its staged initialisation."))
    return tables


def parse_hand_eye_init(row: dict) -> bool:
    """Whether a learning-curve row's graph started from a PnP hand-eye (its ``init`` spelling ``"hand-eye"``,
    :class:`fgcal.solvers.pipeline.Init` ``HAND_EYE``; the report imports no solver): read once per row."""
    return row.get("init") == "hand-eye"


def _learning_curve_table(comp: Comparison) -> list[Table]:
    """The learning curve as a table (empty without one)."""
    tables: list[Table] = []
    lc = comp.learning_curve
    if lc is not None:
        hand_eye = [parse_hand_eye_init(r) for r in lc.rows]
        cols = ["calibration poses"]
        for m in comp.methods:
            cols += [f"{_method_name(m)} ΔP [mm]", f"{_method_name(m)} ΔR [deg]", f"{_method_name(m)} status"]
        rows = []
        reasons: dict[str, str] = {}
        for n in lc.sizes:
            row = [n]
            for m in comp.methods:
                k = next((k for k, x in enumerate(lc.rows) if x["method"] == m and x["n_poses"] == n), None)
                r = {} if k is None else lc.rows[k]
                status = r.get("status", "—")
                if status.startswith("failed"):
                    reasons.setdefault(_method_name(m), status.removeprefix("failed: "))
                    status = "failed"
                status += " (hand-eye init)" if k is not None and hand_eye[k] else ""
                row += [_get(r, "position_mean_mm"), _get(r, "orientation_mean_deg"), status]
            rows.append(row)
        tables.append(Table("learning_curve", f"Learning curve (validation vs. {_REF_NAME[lc.reference]})", cols,
                            rows, "Nested subsets in a seeded random order; every point uses the same validation "
                            "poses." + "".join(f" {m} failed: {why}." for m, why in reasons.items())
                            + (" Hand-eye init: the graph started from nominal twists and a PnP hand-eye because the "
                               "staged pipeline had too few poses." if any(hand_eye) else "")))
    return tables


def _repeatability_tables(comp: Comparison) -> list[Table]:
    """The paper's Table 2 per method (empty without repeated frames)."""
    tables: list[Table] = []
    for m, r in comp.runs.items():
        if not r.repeatability:
            continue
        rows = [[chr(ord("A") + k) if k < 26 else str(k + 1), x.label, x.n_frames, x.position_mm,
                 *[f"±{v:.4g}" for v in x.orientation_abc_deg]] for k, x in enumerate(r.repeatability)]
        pr = np.array([x.position_mm for x in r.repeatability])
        orr = np.array([x.orientation_abc_deg for x in r.repeatability])
        rows.append(["mean", "—", int(np.sum([x.n_frames for x in r.repeatability])), float(pr.mean()),
                     *[f"±{v:.4g}" for v in orr.mean(axis=0)]])
        tables.append(Table(f"repeatability_{m}", f"Repeatability measured with the {_method_name(m)} calibration "
                            "(Table 2 layout)", ["configuration", "first image", "frames", "PR [mm]",
                                                  "OR_a [deg]", "OR_b [deg]", "OR_c [deg]"], rows,
                            "Eq. 39 (PR) and eqs. 42–44 (OR about the base x, y, z axes) over the repeated frames "
                            "of each configuration, tool poses measured by PnP through the calibrated hand-eye."))
    return tables


def report_tables(comp: Comparison) -> list[Table]:
    """The report's tables in order (shared by the Markdown and HTML writers and the CSV files)."""
    tables = [Table("overview", "Dataset and setup", ["item", "value"],
                    [[k.replace("_", " "), v] for k, v in comp.info.items()])]
    for part in (verdict_tables, _status_table, _accuracy_tables, _reprojection_table, _parameter_table, model_tables,
                 _identifiability_table, _timings_table, _learning_curve_table, _repeatability_tables):
        tables += part(comp)
    return tables


def _finite(x: Any) -> bool:
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(x, bool) and math.isfinite(x)


#: The report's sections: (title, items); an item is ``"figure:<key>"``, ``"table:<key>"`` or
#: ``"tables:<prefix>"`` (every table whose key starts with the prefix). Missing items are left out.
SECTIONS: list[tuple[str, list[str]]] = [
    ("Verdict", ["table:verdict", "table:checks", "table:choices"]),
    ("Summary", ["table:status", "table:accuracy", "figure:accuracy"]),
    ("Learning curve", ["figure:learning_curve", "figure:learning_curve_axes", "table:learning_curve"]),
    ("Per-axis errors", ["table:per_axis", "figure:per_axis"]),
    ("Reprojection error", ["table:reprojection", "figure:reprojection"]),
    ("Estimated parameters", ["figure:parameters", "table:parameters"]),
    ("Kinematic error model", ["table:error_model", "table:model_parameters", "tables:model_selection_"]),
    ("Identifiability and correlation", ["table:identifiability", "figure:singular_values", "figure:correlation"]),
    ("Convergence and run times", ["figure:convergence", "table:timings", "figure:timings"]),
    ("Repeatability", ["tables:repeatability_"]),
    ("Dataset", ["table:overview"]),
]


def section_items(items: list[str], tables: dict[str, Table], figures: dict[str, Any]) -> list[tuple[str, Any]]:
    """Resolve one section's items to ``("table", Table)`` / ``("figure", FigureFile)`` pairs that exist."""
    out: list[tuple[str, Any]] = []
    for item in items:
        kind, key = item.split(":", 1)
        if kind == "table" and key in tables:
            out.append(("table", tables[key]))
        elif kind == "tables":
            out += [("table", t) for k, t in tables.items() if k.startswith(key)]
        elif kind == "figure" and key in figures:
            out.append(("figure", figures[key]))
    return out
