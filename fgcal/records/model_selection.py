"""The record of an error-model selection by cross-validation (:class:`SelectionResult`): one table row per
(model, prior scale) with its k-fold and blocked scores, the choice and why.

:func:`fgcal.solvers.core.model_selection.select_model` (tracker data), ``select_model_fast`` and the camera's
``select_camera_model`` compute it; a result holds it in ``metrics["model_selection"]``
(:meth:`SelectionResult.to_dict`), written through
:meth:`fgcal.records.result.CalibrationResult.set_model_selection` and read typed by
:attr:`fgcal.records.result.CalibrationResult.model_selection`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from fgcal.errors import InputError
from fgcal.validate import show


@dataclass
class SelectionResult:
    """Outcome of a model selection: one table row per (model, prior scale), the choice and why.

    Attributes:
        rows: per candidate ``{model, prior_scale, free_parameters, rank, cond, kfold: {...}, blocked: {...}}``
            (scores in :attr:`unit`); chosen_model, chosen_prior_scale (None: no prior): the choice; reason: why.
        splits: split kind (``kfold`` / ``blocked``) -> its folds' names; timings: what the selection took.
        unit: of the validation scores: ``"mm"`` (tracker: position error) or ``"px"`` (camera: held-out
            reprojection).
    """

    rows: list[dict]
    chosen_model: str
    chosen_prior_scale: float | None
    reason: str
    splits: dict[str, list[str]]
    timings: dict = field(default_factory=dict)
    unit: str = "mm"

    def markdown(self) -> str:
        """The table as Markdown (:func:`selection_markdown`)."""
        return selection_markdown(self.to_dict())

    def to_dict(self) -> dict:
        return {"rows": self.rows, "chosen_model": self.chosen_model, "chosen_prior_scale": self.chosen_prior_scale,
                "reason": self.reason, "splits": self.splits, "timings": self.timings, "unit": self.unit}

    @staticmethod
    def from_dict(d: Mapping, where: str = "model_selection") -> SelectionResult:
        """From :meth:`to_dict` output; one without rows, chosen_model or reason (or not a mapping) is an
        :class:`~fgcal.errors.InputError` naming ``where``."""
        if not isinstance(d, Mapping) or any(k not in d for k in ("rows", "chosen_model", "reason")):
            raise InputError(f"{where}: expected a mapping with rows, chosen_model and reason, got {show(d)}")
        scale = d.get("chosen_prior_scale")
        return SelectionResult([dict(r) for r in d["rows"]], str(d["chosen_model"]),
                               None if scale is None else float(scale), str(d["reason"]),
                               {str(k): list(v) for k, v in (d.get("splits") or {}).items()},
                               dict(d.get("timings") or {}), str(d.get("unit", "mm")))


def selection_markdown(sel: dict) -> str:
    """A :meth:`SelectionResult.to_dict` (as stored in a result's metrics) as a Markdown table. Errors in its
    ``unit``; camera rows with truth add the blocked-CV tool-position error against the truth [mm]."""
    u = sel.get("unit", "mm")
    truth = any("truth_position_mean_mm" in r.get("blocked", {}) for r in sel["rows"])
    head = (f"| model | prior scale | free params | rank | cond | kfold mean [{u}] | kfold RMS | kfold max | "
            f"blocked mean [{u}] | blocked SE | blocked RMS | blocked max |" + (" blocked truth ΔP [mm] |" if truth
                                                                              else ""))
    lines = [head, "|" + "---|" * (13 if truth else 12)]
    for r in sel["rows"]:
        k, b = r["kfold"], r["blocked"]
        ps = "none" if r["prior_scale"] is None else f"{r['prior_scale']:g}"
        line = (f"| {r['model']} | {ps} | {r['free_parameters']} | {r['rank']} | {r['cond']:.3g} | "
                f"{k[f'mean_{u}']:.3f} | {k[f'rms_{u}']:.3f} | {k[f'max_{u}']:.3f} | {b[f'mean_{u}']:.3f} | "
                f"{b[f'se_{u}']:.3f} | {b[f'rms_{u}']:.3f} | {b[f'max_{u}']:.3f} |")
        if truth:
            line += f" {b.get('truth_position_mean_mm', float('nan')):.3f} |"
        lines.append(line)
    return "\n".join(lines)
