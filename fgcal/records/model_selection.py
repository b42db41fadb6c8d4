"""The record of an error-model selection by cross-validation (:class:`SelectionResult`): one table row per
(model, prior scale) with its k-fold and blocked scores, the choice and why.

:func:`fgcal.solvers.core.model_selection.select_model` (tracker data), ``select_model_fast`` and the camera's
``select_camera_model`` compute it; a result holds it in ``metrics["model_selection"]``
(:meth:`SelectionResult.to_dict`), written through
:meth:`fgcal.records.result.CalibrationResult.set_model_selection` and read typed by
:attr:`fgcal.records.result.CalibrationResult.model_selection`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from fgcal.errors import InputError
from fgcal.validate import show

#: the split kinds of a row's scores, in the order rows hold them
SPLIT_KINDS = ("kfold", "blocked")


@dataclass(frozen=True)
class FoldScores:
    """One split kind's held-out scores of a candidate, in ``unit`` (``mm``: tracker position error; ``px``: camera
    held-out reprojection).

    Attributes:
        unit: of the scores; mean, se, rms, max [unit]: over the folds (mean and its standard error of the fold means,
            RMS and max of the held-out errors); folds [unit]: each fold's mean.
        truth_position_mean_mm: camera rows with a simulated truth: the folds' tool-position error against it [mm].
    """

    unit: str
    mean: float
    se: float
    rms: float
    max: float
    folds: list[float]
    truth_position_mean_mm: float | None = None

    def to_dict(self) -> dict:
        """As rows store it: ``mean_<unit>``, ``se_<unit>``, ``rms_<unit>``, ``max_<unit>``, ``folds_<unit>`` (and
        ``truth_position_mean_mm``)."""
        u = self.unit
        out = {f"mean_{u}": self.mean, f"se_{u}": self.se, f"rms_{u}": self.rms, f"max_{u}": self.max,
               f"folds_{u}": self.folds}
        return out if self.truth_position_mean_mm is None else {**out, "truth_position_mean_mm":
                                                                 self.truth_position_mean_mm}

    @staticmethod
    def from_dict(d: Mapping, unit: str, where: str = "kfold") -> FoldScores:
        """From :meth:`to_dict` output in ``unit``; another key or a missing one is an
        :class:`~fgcal.errors.InputError` naming ``where``."""
        keys = [f"{k}_{unit}" for k in ("mean", "se", "rms", "max", "folds")]
        if (not isinstance(d, Mapping) or any(k not in d for k in keys)
                or any(k not in (*keys, "truth_position_mean_mm") for k in d)):
            raise InputError(f"{where}: expected a mapping of {keys} (and truth_position_mean_mm), got {show(d)}")
        return FoldScores(unit, *(d[k] for k in keys[:4]), list(d[keys[4]]), d.get("truth_position_mean_mm"))


@dataclass(frozen=True)
class SelectionRow:
    """One candidate of a selection table.

    Attributes:
        model: the error model's name; prior_scale: its ridge scale (None: no prior); free_parameters: what the data
            fit (its parameters + the two frames − the gauge); rank, cond: numerical rank and condition number of the
            column-normalised data Jacobian; kfold, blocked: the held-out scores by split kind (None: not scored).
    """

    model: str
    prior_scale: float | None
    free_parameters: int
    rank: int
    cond: float
    kfold: FoldScores | None = None
    blocked: FoldScores | None = None

    def scores(self, split_kind: str) -> FoldScores | None:
        """The scores of ``split_kind`` (a name of :data:`SPLIT_KINDS`)."""
        return {"kfold": self.kfold, "blocked": self.blocked}[split_kind]

    def to_dict(self) -> dict:
        """As selections store it: the candidate, then the split kinds scored (in :data:`SPLIT_KINDS` order)."""
        head = {"model": self.model, "prior_scale": self.prior_scale, "free_parameters": self.free_parameters,
                "rank": self.rank, "cond": self.cond}
        return {**head, **{k: self.scores(k).to_dict() for k in SPLIT_KINDS if self.scores(k) is not None}}

    @staticmethod
    def from_dict(d: Mapping, unit: str, where: str = "rows[0]") -> SelectionRow:
        """From :meth:`to_dict` output with scores in ``unit``; another key or a missing one is an
        :class:`~fgcal.errors.InputError` naming ``where``."""
        head = ("model", "prior_scale", "free_parameters", "rank", "cond")
        if (not isinstance(d, Mapping) or any(k not in d for k in head)
                or any(k not in (*head, *SPLIT_KINDS) for k in d)):
            raise InputError(f"{where}: expected a mapping of {[*head, *SPLIT_KINDS]}, got {show(d)}")
        scores = {k: FoldScores.from_dict(d[k], unit, f"{where}.{k}") for k in SPLIT_KINDS if k in d}
        return SelectionRow(*(d[k] for k in head), **scores)


@dataclass
class SelectionResult:
    """Outcome of a model selection: one table row per (model, prior scale), the choice and why.

    Attributes:
        rows: one :class:`SelectionRow` per candidate (scores in :attr:`unit`); chosen_model, chosen_prior_scale
            (None: no prior): the choice; reason: why.
        splits: split kind (``kfold`` / ``blocked``) -> its folds' names; timings: what the selection took.
        unit: of the validation scores: ``"mm"`` (tracker: position error) or ``"px"`` (camera: held-out
            reprojection).
    """

    rows: list[SelectionRow]
    chosen_model: str
    chosen_prior_scale: float | None
    reason: str
    splits: dict[str, list[str]]
    timings: dict = field(default_factory=dict)
    unit: str = "mm"

    @staticmethod
    def of_rows(rows: Sequence[Mapping], chosen_model: str, chosen_prior_scale: float | None, reason: str,
                splits: dict[str, list[str]], timings: dict, unit: str = "mm") -> SelectionResult:
        """A selection from the table rows as the selections build them (:meth:`SelectionRow.to_dict` form)."""
        return SelectionResult([SelectionRow.from_dict(r, unit, f"rows[{k}]") for k, r in enumerate(rows)],
                               chosen_model, chosen_prior_scale, reason, splits, timings, unit)

    def markdown(self) -> str:
        """The table as Markdown (:func:`selection_markdown`)."""
        return selection_markdown(self)

    def to_dict(self) -> dict:
        return {"rows": [r.to_dict() for r in self.rows], "chosen_model": self.chosen_model,
                "chosen_prior_scale": self.chosen_prior_scale, "reason": self.reason, "splits": self.splits,
                "timings": self.timings, "unit": self.unit}

    @staticmethod
    def from_dict(d: Mapping, where: str = "model_selection") -> SelectionResult:
        """From :meth:`to_dict` output; one without rows, chosen_model or reason, a malformed row (or not a mapping)
        is an :class:`~fgcal.errors.InputError` naming ``where``."""
        if not isinstance(d, Mapping) or any(k not in d for k in ("rows", "chosen_model", "reason")):
            raise InputError(f"{where}: expected a mapping with rows, chosen_model and reason, got {show(d)}")
        scale, unit = d.get("chosen_prior_scale"), str(d.get("unit", "mm"))
        return SelectionResult([SelectionRow.from_dict(r, unit, f"{where}.rows[{k}]") for k, r in enumerate(d["rows"])],
                               str(d["chosen_model"]), None if scale is None else float(scale), str(d["reason"]),
                               {str(k): list(v) for k, v in (d.get("splits") or {}).items()},
                               dict(d.get("timings") or {}), unit)


def selection_markdown(sel: SelectionResult | Mapping) -> str:
    """A selection's table (or its :meth:`SelectionResult.to_dict`, as stored in a result's metrics) as Markdown.
    Errors in its ``unit``; camera rows with truth add the blocked-CV tool-position error against the truth [mm]."""
    if isinstance(sel, Mapping):
        sel = SelectionResult.from_dict(sel)
    u = sel.unit
    truth = any(r.blocked is not None and r.blocked.truth_position_mean_mm is not None for r in sel.rows)
    head = (f"| model | prior scale | free params | rank | cond | kfold mean [{u}] | kfold RMS | kfold max | "
            f"blocked mean [{u}] | blocked SE | blocked RMS | blocked max |" + (" blocked truth ΔP [mm] |" if truth
                                                                              else ""))
    lines = [head, "|" + "---|" * (13 if truth else 12)]
    for r in sel.rows:
        k, b = r.kfold, r.blocked
        ps = "none" if r.prior_scale is None else f"{r.prior_scale:g}"
        line = (f"| {r.model} | {ps} | {r.free_parameters} | {r.rank} | {r.cond:.3g} | "
                f"{k.mean:.3f} | {k.rms:.3f} | {k.max:.3f} | {b.mean:.3f} | {b.se:.3f} | {b.rms:.3f} | {b.max:.3f} |")
        if truth:
            t = b.truth_position_mean_mm
            line += f" {float('nan') if t is None else t:.3f} |"
        lines.append(line)
    return "\n".join(lines)
