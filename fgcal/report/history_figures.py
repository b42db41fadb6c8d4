"""The history report's figures (matplotlib, Agg canvas): values over time with 1σ bands, and check results.

Each ``plot_*`` draws one PNG from plain series (built by :mod:`fgcal.report.history`) and returns False when
there is nothing to show. The calibration in force is drawn filled, the others hollow; hand-eye refits as
diamonds; checks coloured by verdict.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.dates import AutoDateLocator, ConciseDateFormatter

from fgcal.report.figures import DPI, _new, _save

VERDICT_COLORS = {"STILL GOOD": "#2e7d32", "DRIFTED": "#c62828", "NOT ENOUGH DATA": "#f9a825"}
_ENTRY_COLOR = "#1b9e77"


@dataclass(frozen=True)
class Series:
    """One quantity over the calibration entries: name, unit, dates (datetime64), values and 1σ (NaN where unknown),
    the entry numbers, which entry is in force, and which are hand-eye refits."""

    name: str
    unit: str
    dates: np.ndarray
    values: np.ndarray
    sigmas: np.ndarray
    entries: list[int]
    in_force: int | None
    refits: set[int]


def _dates_axis(ax) -> None:  # noqa: ANN001 - matplotlib Axes
    loc = AutoDateLocator()
    ax.xaxis.set_major_locator(loc)
    ax.xaxis.set_major_formatter(ConciseDateFormatter(loc))


_LINE_COLORS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a")


def _draw(ax, panel: list[Series]) -> None:  # noqa: ANN001
    """One panel: each series as a line with its ±1σ band (several series share the panel's unit)."""
    shown = False
    for k, s in enumerate(panel):
        ok = np.isfinite(s.values)
        if not ok.any():
            continue
        shown = True
        c = _LINE_COLORS[k % len(_LINE_COLORS)] if len(panel) > 1 else _ENTRY_COLOR
        d, v, sg = s.dates[ok], s.values[ok], np.nan_to_num(s.sigmas[ok])
        if len(d) > 1:
            ax.fill_between(d, v - sg, v + sg, color=c, alpha=0.15)
        ax.errorbar(d, v, yerr=sg, fmt="-", color=c, lw=1.2, elinewidth=0.8, capsize=2,
                    label=s.name if len(panel) > 1 else None)
        for di, vi, e in zip(d, v, np.asarray(s.entries)[ok], strict=True):
            filled = e == s.in_force
            ax.plot([di], [vi], "D" if e in s.refits else "o", color=c, mfc=c if filled else "white",
                    ms=7 if filled else 5)
            if k == 0:
                ax.annotate(f"#{e}", (di, vi), textcoords="offset points", xytext=(4, 4), fontsize=7, color="#444")
    if not shown:
        ax.text(0.5, 0.5, "not available", ha="center", va="center", transform=ax.transAxes, color="#888")
        return
    title = panel[0].name if len(panel) == 1 else panel[0].name.split(" ")[0]
    ax.set_title(f"{title} [{panel[0].unit}]", fontsize=9)
    if len(panel) > 1:
        ax.legend(fontsize=7, loc="best")
    _dates_axis(ax)


def plot_series_grid(panels: list[list[Series]], path: Path, title: str, ncols: int = 3) -> bool:
    """Small multiples: one panel per list of series (values and their 1σ bands over time)."""
    panels = [p for p in panels if any(np.isfinite(s.values).any() for s in p)]
    if not panels:
        return False
    ncols = min(ncols, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    # no constrained layout: it doubled the drawing time of these small multiples
    fig, axes = _new(ncols, nrows, width=4.2 * ncols, height=2.8 * nrows, layout=None)
    fig.subplots_adjust(left=0.07, right=0.98, top=1 - 0.45 / (2.8 * nrows), bottom=0.25 / nrows, hspace=0.55,
                        wspace=0.28)
    for ax, p in zip(axes, panels, strict=False):
        _draw(ax, p)
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=11)
    _save(fig, path)
    return True


def plot_checks(dates: np.ndarray, ratio: np.ndarray, verdicts: list[str], labels: list[str], path: Path,
                calibrations: tuple[np.ndarray, list[int]] = (np.zeros(0), [])) -> bool:
    """Checks over time: measured / predicted RMS residual, coloured by verdict (1 = as the calibration predicts);
    ``calibrations``: (dates, entry numbers) drawn as vertical lines."""
    if not len(dates):
        return False
    fig, axes = _new(1, 1, width=10.0, height=3.4)
    ax = axes[0]
    ax.axhline(1.0, color="#888", lw=1, ls="--")
    for d, e in zip(*calibrations, strict=True):
        ax.axvline(d, color=_ENTRY_COLOR, lw=1, ls=":")
        ax.annotate(f"#{e}", (d, 1.0), textcoords="offset points", xytext=(3, -12), fontsize=7, color=_ENTRY_COLOR)
    for d, r, v, lab in zip(dates, ratio, verdicts, labels, strict=True):
        ax.plot([d], [r], "o", color=VERDICT_COLORS.get(v, "#555"), ms=8)
        ax.annotate(lab, (d, r), textcoords="offset points", xytext=(5, 5), fontsize=7, color="#333")
    for v, c in VERDICT_COLORS.items():
        ax.plot([], [], "o", color=c, label=v)
    ax.legend(fontsize=8, loc="best")
    ax.set_ylabel("measured / predicted RMS residual")
    ax.set_title("checks of the calibration in force", fontsize=10)
    _dates_axis(ax)
    _save(fig, path)
    return True


__all__ = ["DPI", "VERDICT_COLORS", "Series", "plot_checks", "plot_series_grid"]
