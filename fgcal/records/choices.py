"""The record of one data-dependent choice of a solve and its cross-validation evidence (:class:`Choice`).

The choices are made by :mod:`fgcal.solvers.core.choices` (the camera graph, the hand-eye-only graph) and
:mod:`fgcal.solvers.tracker.tracker_choices`; a result holds them in ``metrics["choices"]`` (one mapping per
choice, :meth:`Choice.to_dict`), written through :meth:`fgcal.records.result.CalibrationResult.add_choices` and
read typed by :attr:`fgcal.records.result.CalibrationResult.choices`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from fgcal.errors import InputError
from fgcal.validate import show

#: the camera graph's rule (the default of :attr:`Choice.rule`)
RULE = ("grouped 5-fold cross-validation over the calibration configurations (one Gauss–Newton step per fold from "
        "each candidate's solution; left-out images predicted from their joint readings); the first candidate, "
        "baseline first, within one paired standard error of the best mean per-image RMS")


@dataclass
class Choice:
    """One data-dependent choice of a solve and its evidence.

    Attributes:
        what: what was chosen (``noise``, ``intrinsics``, ...); baseline: the "as declared" candidate;
        chosen: the candidate used. rows: per candidate ``{candidate, mean_px, se_px, n_images, chosen, note}``
        (mean left-out per-image RMS [px], the standard error of its paired difference to the best; with
        ``unit`` "mm" (the tracker): ``mean_mm``, ``se_mm`` of the mean left-out position error).
        rule: how; note: why the baseline was kept without a CV (too few configurations), if so.
    """

    what: str
    baseline: str
    chosen: str
    rows: list[dict] = field(default_factory=list)
    rule: str = RULE
    note: str = ""
    unit: str = "px"

    def to_dict(self) -> dict:
        return {"what": self.what, "baseline": self.baseline, "chosen": self.chosen, "rows": self.rows,
                "rule": self.rule, "note": self.note, "unit": self.unit}

    @staticmethod
    def from_dict(d: Mapping, where: str = "choice") -> Choice:
        """From :meth:`to_dict` output; a record without ``what``, ``baseline`` or ``chosen`` (e.g. a hand-edited
        result file) is an :class:`~fgcal.errors.InputError` naming ``where``."""
        if not isinstance(d, Mapping) or any(k not in d for k in ("what", "baseline", "chosen")):
            raise InputError(f"{where}: expected a mapping with what, baseline and chosen, got {show(d)}")
        return Choice(str(d["what"]), str(d["baseline"]), str(d["chosen"]), list(d.get("rows") or []),
                      str(d.get("rule", RULE)), str(d.get("note", "")), str(d.get("unit", "px")))

    def line(self) -> str:
        """One line for summaries: ``noise: declared (CV 0.452 px; estimated 0.455 ± 0.003 px)``."""
        if not self.rows:
            return f"{self.what}: {self.chosen} ({self.note or 'no cross-validation'})"
        u = self.unit
        parts = [f"{r['candidate']} {r[f'mean_{u}']:.3f}" + (f" ± {r[f'se_{u}']:.3f}" if r[f'se_{u}'] else "")
                 for r in self.rows]
        what = "left-out RMS px" if u == "px" else f"left-out mean {u}"
        return f"{self.what}: {self.chosen} ({what}: {'; '.join(parts)})"
