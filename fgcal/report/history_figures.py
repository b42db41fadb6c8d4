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
    """One quantity over the calibration entries: dates (datetime64), values and 1σ (NaN where unknown), the entry
    numbers, which entry is in force, and which are hand-eye refits."""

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


def _draw(ax, s: Series) -> None:  # noqa: ANN001
    ok = np.isfinite(s.values)
    if not ok.any():
        ax.text(0.5, 0.5, "not available", ha="center", va="center", transform=ax.transAxes, color="#888")
        return
    d, v, sg = s.dates[ok], s.values[ok], np.nan_to_num(s.sigmas[ok])
    ax.fill_between(d, v - sg, v + sg, color=_ENTRY_COLOR, alpha=0.18, step=None, label="±1σ")
    ax.plot(d, v, "-", color=_ENTRY_COLOR, lw=1.2)
    for di, vi, si, e in zip(d, v, sg, np.asarray(s.entries)[ok], strict=True):
        marker = "D" if e in s.refits else "o"
        filled = e == s.in_force
        ax.errorbar([di], [vi], yerr=[si], fmt=marker, color=_ENTRY_COLOR, mfc=_ENTRY_COLOR if filled else "white",
                    ms=7 if filled else 5, capsize=2)
        ax.annotate(f"#{e}", (di, vi), textcoords="offset points", xytext=(4, 4), fontsize=7, color="#444")
    ax.set_title(f"{s.name} [{s.unit}]", fontsize=9)
    _dates_axis(ax)


def plot_series_grid(series: list[Series], path: Path, title: str, ncols: int = 3) -> bool:
    """Small multiples: one panel per series (value and its 1σ band over time)."""
    series = [s for s in series if np.isfinite(s.values).any()]
    if not series:
        return False
    nrows = math.ceil(len(series) / ncols)
    fig, axes = _new(ncols, nrows, width=4.0 * ncols, height=2.6 * nrows)
    for ax, s in zip(axes, series, strict=False):
        _draw(ax, s)
    for ax in axes[len(series):]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=11)
    _save(fig, path)
    return True


def plot_checks(dates: np.ndarray, ratio: np.ndarray, verdicts: list[str], labels: list[str], path: Path) -> bool:
    """Checks over time: measured / predicted RMS residual, coloured by verdict (1 = as the calibration predicts)."""
    if not len(dates):
        return False
    fig, axes = _new(1, 1, width=10.0, height=3.4)
    ax = axes[0]
    ax.axhline(1.0, color="#888", lw=1, ls="--")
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
