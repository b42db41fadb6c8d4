"""What a person reads first about a result: the verdict, its checks, the defaults' choices, the numbers that
matter as tables, and the next commands — or, when the result is not usable, what to fix.

Used by the result folder's ``report.md`` (:meth:`fgcal.records.result.CalibrationResult.save`) and by the report
layer (``fgcal report`` / ``fgcal compare``: their Verdict section). The raw keys stay in ``calibration.yaml``.
Duck-typed on :class:`~fgcal.records.result.CalibrationResult` (this module imports nothing of result.py, which
imports it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fgcal.io.markdown import markdown_table
from fgcal.kinematics.lie import log_so3
from fgcal.records.choices import Choice
from fgcal.records.noise_estimate import UNITS
from fgcal.records.scales import MarkerCornerScale

#: per-image rows shown in report.md (worst first); the full list is in calibration.yaml
WORST_IMAGES = 5


@dataclass(frozen=True)
class NextSteps:
    """What to do with a result.

    Attributes:
        usable: the verdict is CALIBRATED (fgcal export / compensate accept the result).
        fixes: for a result that is not usable: what to change, cause first (the verdict's advice, from its
            failed checks).
        commands: shell commands to run next (export and compensate; or the re-solve after the fixes).
    """

    usable: bool
    fixes: list[str] = field(default_factory=list)
    commands: list[str] = field(default_factory=list)

    def markdown(self) -> list[str]:
        """Markdown lines: the fixes as a numbered list, the commands as a shell block."""
        out: list[str] = []
        if self.fixes:
            out += ["Fix first (the verdict's checks, most likely cause first):", ""]
            out += [f"{k + 1}. {f}" for k, f in enumerate(self.fixes)] + [""]
            out += ["then solve again:" if self.commands else "", ""]
        if self.commands:
            out += ["```", *self.commands, "```", ""]
        return out


def _shell(path: str) -> str:
    """A path as a shell word (quoted when it needs to be)."""
    import shlex

    return shlex.quote(str(path))


def next_steps(result: Any, folder: str = "RESULT", dataset: str | None = None) -> NextSteps:
    """The next commands for a result saved in ``folder``: ``fgcal export`` (and ``fgcal compensate`` when there is
    a calibrated robot) when the verdict is CALIBRATED; otherwise the verdict's advice, cause first, and the
    re-solve (``dataset``: the dataset folder, else ``DATASET``)."""
    v = result.get_verdict()
    f = _shell(folder)
    if v.ok:
        cmds = [f"fgcal export {f} --format all --out {_shell(str(folder).rstrip('/') + '-deploy')}"]
        if result.robot is not None:
            cmds.append(f"fgcal compensate {f} --joints commands.csv --out corrected.csv   "
                        "# commands.csv: your nominal joint commands q1..qn [rad]")
        return NextSteps(True, [], cmds)
    fixes = list(dict.fromkeys(a for a in v.advice if a))
    if not fixes:
        fixes = ["see the reasons above; the verdict's numbers are in calibration.yaml (verdict:)"]
    fixes.append("fgcal export / fgcal compensate refuse this result (--allow-uncalibrated overrides that: the "
                 "model may be wrong)")
    ds = _shell(dataset) if dataset else "DATASET"
    return NextSteps(False, fixes, [f"fgcal solve {ds} --out {f} --force"])


def checks_rows(verdict: Any) -> list[list[Any]]:
    """Rows ``[check, result, measured, reason / what to do]`` of the verdict's checks (failed ones first)."""
    rows = []
    for c in verdict.checks:
        todo = " — ".join(x for x in (c.reason, c.advice) if x)
        rows.append([c.name.replace("_", " "), c.status.upper() if c.status in ("fail", "warn") else c.status,
                     c.summary, todo or None])
    return rows


CHECKS_COLUMNS = ["check", "result", "measured", "reason / what to do"]
CHOICES_COLUMNS = ["choice", "chosen", "baseline", "left-out RMS per candidate [px] (± paired SE; tracker: mean mm)",
                   "note"]


def choices_rows(choices: Sequence[Choice]) -> list[list[Any]]:
    """Rows of a result's choices (:attr:`~fgcal.records.result.CalibrationResult.choices`): each data-dependent
    default and its cross-validation evidence."""
    rows = []
    for c in choices:
        cands = []
        u = c.unit or "px"   # the tracker's choices are in mm (left-out mean position error)
        for r in c.rows:
            try:
                text = f"{r['candidate']} {float(r[f'mean_{u}']):.3f}"
                if r.get(f"se_{u}"):
                    text += f" ± {float(r[f'se_{u}']):.3f}"
                if u != "px":
                    text += f" {u}"
            except (KeyError, TypeError, ValueError):
                continue
            cands.append(text + (" (chosen)" if r.get("chosen") else ""))
        rows.append([c.what, c.chosen, c.baseline, "; ".join(cands) or None, c.note or None])
    return rows


def _num(d: Any, key: str) -> float:
    if not isinstance(d, Mapping) or d.get(key) is None:
        return math.nan
    try:
        return float(d[key])
    except (TypeError, ValueError):
        return math.nan


def accuracy_rows(result: Any) -> list[list[Any]]:
    """Rows ``[what, poses, ΔP mean, RMS, max [mm], ΔR mean, max [deg], |x| |y| |z| [mm]]``."""
    rows = []
    v = result.get_verdict()
    if v.predicted_position_error_mm is not None:
        rows.append(["predicted (covariance; what fgcal plan predicts)", None, v.predicted_position_error_mm,
                     None, v.predicted_position_error_max_mm, *[None] * 8])
    ev = result.camera_evaluation
    for errors, label in ((ev.vs_truth, "calibrated model vs true tool pose (registration on the calibration poses)"),
                          (ev.vs_truth_nominal_model, "nominal model vs true tool pose"),
                          (ev.vs_truth_cell, "calibrated cell vs true tool pose (its own hand-eye)"),
                          (result.validation, "calibrated model vs validation measurements")):
        if errors is None or errors.position_mean_mm is None:
            continue
        axes = [_three(getattr(errors, "position_mean_abs_xyz_mm", None)),
                _three(getattr(errors, "orientation_mean_abs_xyz_deg", None))]
        rows.append([label, errors.n, *(_float(getattr(errors, k)) for k in (
            "position_mean_mm", "position_rms_mm", "position_max_mm", "orientation_mean_deg", "orientation_max_deg")),
            *axes[0], *axes[1]])
    return rows


def _float(v: Any) -> float:
    """``v`` as a float, NaN for None."""
    return math.nan if v is None else float(v)


ACCURACY_COLUMNS = ["validation", "poses", "ΔP mean [mm]", "RMS [mm]", "max [mm]", "ΔR mean [deg]", "max [deg]",
                    "|x| [mm]", "|y| [mm]", "|z| [mm]", "about x [deg]", "about y [deg]", "about z [deg]"]


def _three(v: Any) -> list[float]:
    """Three per-axis numbers (NaN when missing: results saved before the key existed)."""
    try:
        out = [float(x) for x in v][:3]
    except (TypeError, ValueError):
        out = []
    return out + [math.nan] * (3 - len(out))


def _worst_images(per_image: Any, n: int) -> list[tuple[str, float]]:
    if not isinstance(per_image, Mapping):
        return []
    vals = [(str(k), float(v)) for k, v in per_image.items() if isinstance(v, int | float)]
    return sorted(vals, key=lambda x: -x[1])[:n]


def image_rows(result: Any) -> tuple[list[list[Any]], str]:
    """Rows ``[set, images, RMS, median, worst images]`` of the per-image RMS and a note on where the rest is."""
    rows = []
    ev = result.camera_evaluation
    for per, label, total in ((result.per_image_rms_px, "calibration", result.reprojection_rms_px),
                              (ev.per_image_rms_px, "validation (predicted from the joint readings)",
                               ev.reprojection_rms_px)):
        if not isinstance(per, Mapping) or not per:
            continue
        vals = np.array([float(v) for v in per.values() if isinstance(v, int | float)])
        worst = ", ".join(f"{k} {x:.3f}" for k, x in _worst_images(per, WORST_IMAGES))
        rows.append([label, len(vals), _float(total), float(np.median(vals)) if len(vals) else math.nan,
                     worst])
    return rows, "Per-image RMS of every image: calibration.yaml (metrics: per_image_rms_px, " \
                 "validation_per_image_rms_px)."


IMAGE_COLUMNS = ["images", "count", "RMS [px]", "median image RMS [px]", f"worst {WORST_IMAGES} (image RMS [px])"]


def _solve_rows(result: Any) -> list[list[Any]]:
    m = result.metrics
    state = result.status if result.converged else f"{result.status} (not converged)"
    rows: list[list[Any]] = [["solver status", state + (f": {result.message}" if result.message else "")]]
    if result.history:
        h = result.history[-1]
        rows.append(["iterations / final cost", f"{len(result.history) - 1} / {h.cost:.6g} ({h.cost_name}"
                                                + (f" [{h.cost_unit}])" if h.cost_unit not in ("", "-") else ")")])
    if result.error_model is not None:
        rows.append(["error model", f"{result.error_model.name} ({result.error_model.n_params} parameters)"])
    counts = (("calibration configurations", m.get("n_configurations")), ("calibration images", m.get("n_images")),
              ("validation images", result.camera_evaluation.n_images), ("images skipped", m.get("n_images_skipped")),
              ("camera model", m.get("camera_model")), ("intrinsics from", m.get("intrinsics")),
              ("corner refinement", m.get("refine")), ("covariance", m.get("covariance_method")))
    rows += [[label, value] for label, value in counts if value is not None]
    ident = result.identifiability
    if ident is not None:
        rows.append(["identifiability", f"rank {ident.rank} / {ident.n_parameters}, condition number "
                                        f"{ident.condition_number:.3g}"])
    if result.residuals is not None and len(result.residuals.du):
        rms = ", ".join(f"{k} {v:.4g}" for k, v in result.residuals.rms_by_column().items())
        rows.append(["residual RMS per column", f"{rms} ({len(result.residuals.du)} residuals)"])
    noise = result.noise_estimation
    if noise is not None:
        parts = [f"{g} {float(noise.estimated[g]):.4g} {UNITS.get(g, '')} (declared {float(d):.4g})"
                 for g, d in noise.declared.items()]
        rows.append(["noise estimate" + (" (used)" if noise.used else " (not used)"), "; ".join(parts)])
    scale = result.target_scale_evidence
    if scale is not None:
        rows.append(["target scale", f"{float(scale.scale):.5f} ± {float(scale.sigma):.5f}"])
    mcs = marker_corner_scale_text(result.camera_evaluation.marker_corner_scale)
    if mcs:
        rows.append(["marker-corner scale", mcs])
    return rows


def marker_corner_scale_text(mcs: MarkerCornerScale | None) -> str:
    """A marker-corner scale (:attr:`~fgcal.records.camera_evaluation.CameraEvaluation.marker_corner_scale`,
    ChArUco ``features: both``) in words: the estimated scale of the marker corners about their marker centres with
    its 1σ [%], or the measured one and why it was not estimated; "" without marker corners (None)."""
    if mcs is None:
        return ""
    pct = float(mcs.scale_percent)
    if mcs.estimated:
        sig = math.nan if mcs.sigma_percent is None else float(mcs.sigma_percent)
        return (f"{pct:+.3f} %" + (f" ± {sig:.3f} %" if math.isfinite(sig) else "")
                + f" (estimated, {'?' if mcs.n_markers is None else mcs.n_markers} calibration markers)")
    return f"{pct:+.3f} % ({mcs.note or 'measured after the solve'})"


def _transform_rows(result: Any) -> list[list[Any]]:
    rows = []
    for name, T in result.transforms.items():
        T = np.asarray(T, float)
        rv = np.degrees(log_so3(T[None, :3, :3])[0])
        rows.append([name, *(1e3 * T[:3, 3]).tolist(), *rv.tolist()])
    return rows


def _sigma_of(result: Any, name: str) -> tuple[float, float]:
    """(position, rotation) 1σ of a transform from the parameter sigmas [mm, deg] (NaN when not estimated)."""
    idx = {n: k for k, n in enumerate(result.parameter_names)}
    pos = [result.parameter_sigmas[idx[f"{name}.{c}"]] for c in ("x_m", "y_m", "z_m") if f"{name}.{c}" in idx]
    rot = [result.parameter_sigmas[idx[f"{name}.{c}"]] for c in ("rx_rad", "ry_rad", "rz_rad") if f"{name}.{c}" in idx]
    return (1e3 * float(np.sqrt(np.sum(np.square(pos)))) if len(pos) == 3 else math.nan,
            float(np.degrees(np.sqrt(np.sum(np.square(rot))))) if len(rot) == 3 else math.nan)


def result_markdown(result: Any, folder: str = ".", dataset: str | None = None) -> str:
    """The result folder's report.md: verdict, next steps, checks, choices, accuracy, images, solve, transforms,
    skipped items, timings — tables, not key dumps (the raw keys are in calibration.yaml)."""
    v = result.get_verdict()
    out = [f"# fgcal result: {result.method} ({result.setup_name})", "", f"## Verdict: **{v.status.upper()}**", ""]
    for k, r in enumerate(v.reasons):
        todo = f" — {v.advice[k]}" if k < len(v.advice) and v.advice[k] else ""
        out.append(f"- {'warning: ' if v.ok else ''}{r}{todo}")
    if v.prediction_text():
        out.append(f"- {v.prediction_text()}")
    if v.bootstrap is not None:
        out.append(f"- {v.bootstrap.text(covariance=False)}")
    out += ["", "## Next", "", *next_steps(result, folder, dataset).markdown()]
    if v.checks:
        out += ["## Checks", "", markdown_table(CHECKS_COLUMNS, checks_rows(v),
                                                note="docs/trust.md: what each check measures and its thresholds."),
                ""]
    choices = choices_rows(result.choices)
    if choices:
        out += ["## Choices", "", markdown_table(CHOICES_COLUMNS, choices,
                                                 note="Defaults decided on this dataset by grouped cross-validation "
                                                      "over the calibration configurations (baseline first; another "
                                                      "candidate only when better by more than one paired SE)."),
                ""]
    acc = accuracy_rows(result)
    if acc:
        out += ["## Accuracy", "", markdown_table(ACCURACY_COLUMNS, acc, note="Against the truth only on simulated "
                                                  "data; per axis: mean absolute error along / about the base "
                                                  "axes."), ""]
    rows, note = image_rows(result)
    if rows:
        out += ["## Images", "", markdown_table(IMAGE_COLUMNS, rows, note=note), ""]
    out += ["## Solve", "", markdown_table(["item", "value"], _solve_rows(result)), ""]
    if result.identifiability is not None:
        dirs = result.identifiability.describe_directions()
        if dirs:
            out += ["Not determined by the data:", ""] + [f"- {d}" for d in dirs] + [""]
    if result.transforms:
        trows = []
        for row in _transform_rows(result):
            trows.append([*row, *_sigma_of(result, row[0])])
        out += ["## Transforms", "", markdown_table(["transform", "x [mm]", "y [mm]", "z [mm]", "rx [deg]", "ry [deg]",
                                                     "rz [deg]", "1σ position [mm]", "1σ rotation [deg]"], trows,
                                                    note="Translation and rotation vector (axis × angle); exact "
                                                         "values in calibration.yaml (transforms:)."), ""]
    if result.skipped:
        out += ["## Skipped", "", markdown_table(["item", "reason"], [[a, b] for a, b in result.skipped[:20]],
                                                 note=f"{len(result.skipped)} item(s); all in calibration.yaml "
                                                      "(skipped:)." if len(result.skipped) > 20 else ""), ""]
    if result.timings:
        out += ["## Timings", "", markdown_table(["stage", "seconds"],
                                                 [[k, float(x)] for k, x in result.timings.items()]), ""]
    out += ["All numbers: `calibration.yaml` (metrics:, verdict:), per-corner residuals: `residuals.csv`.", ""]
    return "\n".join(out)


def verdict_summary_rows(results: Sequence[tuple[str, Any]]) -> list[list[Any]]:
    """Rows ``[method, verdict, first reason, predicted validation ΔP [mm]]`` for the report layer."""
    rows = []
    for name, res in results:
        v = res.get_verdict()
        reason = v.reasons[0] if v.reasons else None
        if reason and not v.ok and v.advice and v.advice[0]:
            reason = f"{reason} — {v.advice[0]}"
        rows.append([name, v.status.upper(), reason, v.predicted_position_error_mm])
    return rows


VERDICT_COLUMNS = ["method", "verdict", "reason / what to do", "predicted validation ΔP [mm]"]
