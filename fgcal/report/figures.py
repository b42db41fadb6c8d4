"""The report's figures (matplotlib, no display needed: ``matplotlib.figure.Figure`` + the Agg canvas).

Each ``plot_*`` function draws one figure of a :class:`~fgcal.records.comparison.Comparison` into a PNG and
returns False when the comparison has nothing to show for it. Colours are fixed per method so every figure
reads the same way: staged (orange), graph (teal), nominal model (grey), truth (black).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from fgcal.records.comparison import Comparison

if TYPE_CHECKING:
    from matplotlib.figure import Figure

COLORS = {"staged": "#d95f02", "graph": "#1b9e77", "nominal": "#8c8c8c", "truth": "#000000"}
LABELS = {"staged": "staged (paper)", "graph": "joint graph", "nominal": "nominal model", "truth": "truth"}
MARKERS = {"staged": "o", "graph": "s"}
REFERENCE_TEXT = {"truth": "vs. true tool pose", "camera": "vs. camera-measured tool pose",
                  "tracker": "vs. laser-tracker measurement"}
#: references next to which the nominal model (scored the same way) is drawn for scale
NOMINAL_REFERENCES = ("truth", "tracker")
DPI = 110


@dataclass(frozen=True)
class FigureFile:
    """One written figure: key (file stem), path, title and a one-sentence caption."""

    key: str
    path: Path
    title: str
    caption: str


def _color(m: str) -> str:
    return COLORS.get(m, "#1f77b4")


def _label(m: str) -> str:
    return LABELS.get(m, m)


def _new(ncols: int = 1, nrows: int = 1, width: float = 10.0, height: float = 4.0,
         layout: str | None = "constrained") -> tuple[Figure, np.ndarray]:
    fig = _figure(figsize=(width, height), dpi=DPI, layout=layout)
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.set_axisbelow(True)
        for side in ("top", "right"):
            ax.spines[side].set_visible(False)
    return fig, axes


def _figure(**kwargs: object) -> Figure:
    """A matplotlib Figure; matplotlib is imported at the first (a process that only hands the figures to a
    cluster's workers, ``fgcal compare --workers N``, does not import it: 0.3-0.5 s of the report's tail)."""
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def warm_up() -> None:
    """Import matplotlib and draw a labelled 1x1-inch PNG (Agg, the fonts): what a process's first figure would
    otherwise pay (0.4-0.5 s on 2026-12-25's machine), e.g. on a cluster worker that has finished its solves while
    the other still solves (``fgcal compare --workers N``, docs/speed.md section 21)."""
    import io

    fig = _figure(figsize=(1, 1))
    fig.add_subplot().set_title("fgcal")
    fig.savefig(io.BytesIO(), format="png")


def _save(fig: Figure, path: Path) -> None:
    fig.savefig(path)


def _finite(x: float | None) -> bool:
    return x is not None and isinstance(x, int | float) and math.isfinite(x)


def _bars(ax, groups: list[str], series: list[tuple[str, list[float]]], unit: str) -> None:
    """Grouped bars with value labels; series = (key, values per group)."""
    n = len(series)
    width = 0.8 / max(n, 1)
    x = np.arange(len(groups))
    for k, (key, vals) in enumerate(series):
        v = np.array([x if _finite(x) else np.nan for x in vals], float)
        bars = ax.bar(x + (k - (n - 1) / 2) * width, np.nan_to_num(v), width, color=_color(key), label=_label(key),
                      alpha=0.55 if key == "nominal" else 0.9)
        ax.bar_label(bars, labels=[f"{y:.3g}" if math.isfinite(y) else "" for y in v], fontsize=7, padding=1)
    ax.set_xticks(x, groups)
    ax.set_ylabel(unit)
    ax.margins(y=0.15)


def _accuracy_series(comp: Comparison, ref: str, keys: list[str]) -> list[tuple[str, list[float]]]:
    series = []
    for m, run in comp.runs.items():
        if ref in run.accuracy:
            series.append((m, [run.accuracy[ref].get(k, math.nan) for k in keys]))
    nominal = next((r.accuracy["nominal"] for r in comp.runs.values() if "nominal" in r.accuracy), None)
    if ref in NOMINAL_REFERENCES and nominal is not None:
        series.append(("nominal", [nominal.get(k, math.nan) for k in keys]))
    return series


def plot_accuracy(comp: Comparison, path: Path) -> bool:
    """Validation position / orientation error (mean, RMS, max) per method, the nominal model for scale."""
    ref = comp.accuracy_reference
    if ref is None:
        return False
    fig, (a, b) = _new(2, 1, 10, 3.8)
    _bars(a, ["mean", "RMS", "max"], _accuracy_series(comp, ref, ["position_mean_mm", "position_rms_mm",
                                                                   "position_max_mm"]), "position error [mm]")
    _bars(b, ["mean", "RMS", "max"], _accuracy_series(comp, ref, ["orientation_mean_deg", "orientation_rms_deg",
                                                                   "orientation_max_deg"]), "orientation error [deg]")
    a.set_title("Position (eq. 37)")
    b.set_title("Orientation (eq. 38)")
    a.legend(frameon=False, fontsize=8)
    fig.suptitle(f"Validation accuracy {REFERENCE_TEXT[ref]}")
    _save(fig, path)
    return True


def plot_per_axis(comp: Comparison, path: Path) -> bool:
    """Mean |error| along / about the base x, y, z axes per method (the paper's Figs. 16–17 at the full set)."""
    ref = comp.accuracy_reference
    if ref is None:
        return False
    pos = _accuracy_series(comp, ref, ["position_mean_abs_xyz_mm"])
    ori = _accuracy_series(comp, ref, ["orientation_mean_abs_xyz_deg"])
    pos = [(k, v[0]) for k, v in pos if isinstance(v[0], list)]
    ori = [(k, v[0]) for k, v in ori if isinstance(v[0], list)]
    if not pos:
        return False
    fig, (a, b) = _new(2, 1, 10, 3.8)
    _bars(a, ["x", "y", "z"], pos, "mean |position error| [mm]")
    a.set_title("Position error along the base axes")
    if ori:
        _bars(b, ["x", "y", "z"], ori, "mean |orientation error| [deg]")
        b.set_title("Orientation error about the base axes")
    else:
        b.set_axis_off()
    a.legend(frameon=False, fontsize=8)
    fig.suptitle(f"Per-axis validation errors {REFERENCE_TEXT[ref]}")
    _save(fig, path)
    return True


def plot_reprojection(comp: Comparison, path: Path) -> bool:
    """Histogram of per-corner reprojection residual lengths [px] per method (methods with pixel residuals: a
    tracker result's are position / orientation errors)."""
    data = {m: r.result.residuals.norm for m, r in comp.runs.items()
            if r.result.residuals is not None and r.result.residuals.unit == "px" and len(r.result.residuals.du)}
    if not data:
        return False
    hi = max(float(np.percentile(v, 99.5)) for v in data.values())
    bins = np.linspace(0.0, max(hi, 1e-6), 40)
    fig, (ax,) = _new(1, 1, 10, 3.8)
    for m, v in data.items():
        rms = float(np.sqrt(np.mean(v**2)))
        ax.hist(np.clip(v, 0, bins[-1]), bins, histtype="stepfilled", alpha=0.25, color=_color(m))
        ax.hist(np.clip(v, 0, bins[-1]), bins, histtype="step", lw=1.6, color=_color(m),
                label=f"{_label(m)}: RMS {rms:.3f} px, n = {len(v)}")
        ax.axvline(rms, color=_color(m), ls="--", lw=1)
    ax.set_xlabel("reprojection residual length per corner [px] (last bin: ≥ 99.5th percentile)")
    ax.set_ylabel("corners")
    ax.legend(frameon=False, fontsize=8)
    ax.set_title("Reprojection residuals of the calibration images (dashed: RMS)")
    _save(fig, path)
    return True


def plot_parameters(comp: Comparison, path: Path) -> bool:
    """Estimated twists minus nominal with 1-sigma bars per method, and the truth where known."""
    tables = {m: r.parameters for m, r in comp.runs.items()
              if r.parameters is not None and np.isfinite(r.parameters.nominal).all()}
    if not tables:
        return False
    names = next(iter(tables.values())).names
    fig, axes = _new(1, 2, 11, 6.2)
    n_m = len(tables)
    panels = ((slice(0, 3), 1e3, r"$\omega - \omega_\mathrm{nominal}$ [$10^{-3}$]"),
              (slice(3, 6), 1e3, r"$v - v_\mathrm{nominal}$ [mm]"))
    for row, (comp_idx, scale, unit) in enumerate(panels):
        ax = axes[row]
        idx = np.array([k for k in range(len(names)) if k % 6 in range(6)[comp_idx]])
        x = np.arange(len(idx))
        for j, (m, t) in enumerate(tables.items()):
            off = (j - (n_m - 1) / 2) * 0.22
            dev = scale * (t.estimate[idx] - t.nominal[idx])
            sig = scale * t.sigma[idx]
            has_sigma = np.isfinite(sig).any()
            ax.errorbar(x + off, dev, yerr=np.where(np.isfinite(sig), sig, 0) if has_sigma else None, fmt=MARKERS.get(
                m, "o"), ms=4, color=_color(m), capsize=2, lw=1,
                label=_label(m) + ("" if has_sigma else " (no σ)"))
        truth = next((t for t in tables.values() if t.truth is not None), None)
        if truth is not None:
            ax.plot(x, scale * (truth.truth[idx] - truth.nominal[idx]), "x", color=COLORS["truth"], ms=7, mew=1.5,
                    label="truth")
        ax.axhline(0, color="#444444", lw=0.8)
        ax.set_xticks(x, [names[k] for k in idx], rotation=60, ha="right", fontsize=7)
        ax.set_ylabel(unit)
        for b in range(3, len(idx), 3):
            ax.axvline(b - 0.5, color="#cccccc", lw=0.8)
    reg = any(t.registered for t in tables.values())
    axes[0].set_title("Joint twists: deviation from nominal (error bars: 1σ)"
                      + (" — estimates in the true base frame" if reg else ""))
    axes[0].legend(frameon=False, fontsize=8, ncol=4)
    _save(fig, path)
    return True


def _blocks(names: list[str]) -> list[tuple[str, int, int]]:
    """Consecutive parameter blocks (joint, T_*, markers, intrinsics): (label, start, stop)."""
    out: list[tuple[str, int, int]] = []
    for k, n in enumerate(names):
        head = n.split(".", 1)[0]
        label = "markers" if head.startswith("marker") else head
        if out and out[-1][0] == label:
            out[-1] = (label, out[-1][1], k + 1)
        else:
            out.append((label, k, k + 1))
    return out


def plot_correlation(comp: Comparison, path: Path) -> bool:
    """The correlation matrix of the graph's estimate (or of the first method that has one)."""
    run = next((r for m, r in comp.runs.items() if m == "graph" and r.result.correlation is not None), None)
    run = run or next((r for r in comp.runs.values() if r.result.correlation is not None), None)
    if run is None:
        return False
    C = np.asarray(run.result.correlation, float)
    names = list(run.result.parameter_names)[: len(C)]
    fig = _figure(figsize=(8.4, 7.4), dpi=DPI, layout="constrained")
    ax = fig.subplots()
    im = ax.imshow(np.nan_to_num(C), cmap="RdBu_r", vmin=-1, vmax=1, interpolation="nearest")
    blocks = _blocks(names)
    for _, a, _stop in blocks[1:]:
        ax.axhline(a - 0.5, color="k", lw=0.4)
        ax.axvline(a - 0.5, color="k", lw=0.4)
    ticks = [(a + b - 1) / 2 for _, a, b in blocks]
    labels = [lab for lab, _, _ in blocks]
    ax.set_xticks(ticks, labels, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(ticks, labels, fontsize=7)
    fig.colorbar(im, ax=ax, shrink=0.8, label="correlation [-]")
    ax.set_title(f"Correlation of the {_label(run.method)} estimate ({len(C)} parameters)")
    _save(fig, path)
    return True


def plot_singular_values(comp: Comparison, path: Path) -> bool:
    """Normalised singular values of the column-equilibrated Jacobian per method (identifiability)."""
    runs = {m: r.result.identifiability for m, r in comp.runs.items() if r.result.identifiability is not None
            and len(r.result.identifiability.singular_values)}
    if not runs:
        return False
    fig, (ax,) = _new(1, 1, 10, 3.8)
    for m, ident in runs.items():
        s = np.asarray(ident.singular_values, float)
        ax.semilogy(np.arange(1, len(s) + 1), s / s.max(), MARKERS.get(m, "o") + "-", ms=3, lw=1, color=_color(m),
                    label=f"{_label(m)}: rank {ident.rank}/{ident.n_parameters}, "
                          f"condition {ident.condition_number:.3g}")
    rcond = min(i.rcond for i in runs.values())
    lowest = min(float(np.min(i.singular_values) / np.max(i.singular_values)) for i in runs.values())
    if rcond > lowest / 1e3:
        ax.axhline(rcond, color="#aa0000", ls=":", lw=1)
        ax.text(1, rcond * 2, "rank threshold (rcond)", color="#aa0000", fontsize=7)
    else:
        ax.set_ylim(bottom=max(lowest / 10, 1e-16))
        ax.text(0.01, 0.03, f"rank threshold rcond = {rcond:.0e} is below the plot: every direction is determined",
                transform=ax.transAxes, color="#aa0000", fontsize=7)
    ax.set_xlabel("singular value index")
    ax.set_ylabel("s_k / s_max [-]")
    ax.legend(frameon=False, fontsize=8)
    ax.set_title("Identifiability: singular values of the equilibrated Jacobian")
    _save(fig, path)
    return True


_COST_LABEL = {"staged": "identification: mean position error [mm]",
               "graph": "graph cost ½Σ‖r/σ‖² [-]"}


def plot_convergence(comp: Comparison, path: Path) -> bool:
    """Cost per iteration, one panel per method (their costs have different units)."""
    runs = {m: r.result.history for m, r in comp.runs.items() if r.result.history}
    if not runs:
        return False
    labels = {**_COST_LABEL, **getattr(comp, "cost_labels", {})}
    fig, axes = _new(len(runs), 1, 10, 3.6)
    for ax, (m, hist) in zip(axes, runs.items(), strict=True):
        it = [h.iteration for h in hist]
        cost = np.array([h.cost for h in hist], float)
        ax.plot(it, cost, MARKERS.get(m, "o") + "-", color=_color(m), ms=4)
        if np.all(cost[np.isfinite(cost)] > 0):
            ax.set_yscale("log")
        ax.set_xlabel("iteration")
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(labels.get(m, "cost"))
        ax.set_title(f"{_label(m)}: {comp.runs[m].result.status}")
    fig.suptitle("Convergence")
    _save(fig, path)
    return True


def plot_timings(comp: Comparison, path: Path) -> bool:
    """Run time per stage of each method [s] (stacked horizontal bars)."""
    runs = {m: {k: v for k, v in r.result.timings.items() if k not in ("total", "wall_total") and _finite(v)}
            for m, r in comp.runs.items()}
    runs = {m: t for m, t in runs.items() if t}
    if not runs:
        return False
    fig, (ax,) = _new(1, 1, 10, 1.2 + 0.8 * len(runs))
    cmap = ["#4c72b0", "#55a868", "#c44e52", "#8172b2", "#ccb974", "#64b5cd", "#937860"]
    stages = list(dict.fromkeys(k for t in runs.values() for k in t))
    seen: set[str] = set()

    def label_once(name: str) -> str | None:
        if name in seen:
            return None
        seen.add(name)
        return name

    for y, (m, t) in enumerate(runs.items()):
        left = 0.0
        init = comp.runs[m].result.metrics.get("staged_initialisation_s")
        if m == "graph" and _finite(init):
            ax.barh(y, init, left=left, color=_color("staged"), alpha=0.5, label=label_once("staged initialisation"))
            left += init
        for k, st in enumerate(stages):
            if st in t:
                ax.barh(y, t[st], left=left, color=cmap[k % len(cmap)], label=label_once(st))
                left += t[st]
        ax.text(left, y, f"  {left:.2f} s", va="center", fontsize=8)
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles, strict=False))
    ax.legend(uniq.values(), uniq.keys(), frameon=False, fontsize=7, ncol=4, loc="upper center",
              bbox_to_anchor=(0.5, -0.35))
    ax.set_yticks(range(len(runs)), [_label(m) for m in runs])
    ax.set_xlabel("time [s]")
    ax.margins(x=0.12)
    ax.set_title("Run time per stage")
    _save(fig, path)
    return True


def _curve_axes(comp: Comparison, axes, keys: list[tuple[str, int | None, str, str]]) -> list[str]:
    """Draw learning-curve panels; returns the 'failed at n = ...' notes."""
    lc = comp.learning_curve
    notes: list[str] = []
    nominal = next((r.accuracy["nominal"] for r in comp.runs.values() if "nominal" in r.accuracy), None)
    for ax, (key, axis, ylabel, title) in zip(axes, keys, strict=True):
        failed: list[str] = []
        for m in comp.methods:
            xs, ys = lc.series(m, key, axis)
            ok = np.isfinite(ys)
            ax.plot(xs[ok], ys[ok], MARKERS.get(m, "o") + "-", color=_color(m), ms=4, lw=1.5, label=_label(m))
            if (~ok).any():
                failed.append(f"{_label(m)} failed at n = {', '.join(str(x) for x in xs[~ok])}")
        if nominal is not None and lc.reference in NOMINAL_REFERENCES:
            v = nominal.get(key)
            v = v[axis] if axis is not None and isinstance(v, list) else v
            if _finite(v):
                ax.axhline(v, color=COLORS["nominal"], ls="--", lw=1.2, label="nominal model")
        notes += [f for f in failed if f not in notes]
        ax.set_xlabel("calibration poses")
        if len(lc.sizes) and max(lc.sizes) > 20 * min(lc.sizes):     # e.g. tracker sizes 10 ... 1000+
            ax.set_xscale("log")
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=10)
        ax.set_ylim(bottom=0)
    return notes


def _failure_note(fig: Figure, notes: list[str]) -> None:
    if notes:
        fig.supxlabel("; ".join(notes) + " (no point drawn; see the learning-curve table)", fontsize=8,
                      color="#aa0000")


def plot_learning_curve(comp: Comparison, path: Path) -> bool:
    """Validation ΔP [mm] and ΔR [deg] against the number of calibration poses (the paper's Figs. 14–15)."""
    if comp.learning_curve is None or not comp.learning_curve.rows:
        return False
    fig, axes = _new(2, 1, 10, 4.0)
    notes = _curve_axes(comp, axes, [("position_mean_mm", None, "mean position error ΔP [mm]", "Position (Fig. 14)"),
                             ("orientation_mean_deg", None, "mean orientation error ΔR [deg]",
                              "Orientation (Fig. 15)")])
    _failure_note(fig, notes)
    axes[0].legend(frameon=False, fontsize=8)
    fig.suptitle(f"Learning curve: validation accuracy {REFERENCE_TEXT[comp.learning_curve.reference]}")
    _save(fig, path)
    return True


def plot_learning_curve_axes(comp: Comparison, path: Path) -> bool:
    """Mean |error| per base axis against the number of calibration poses (the paper's Figs. 16–17)."""
    if comp.learning_curve is None or not comp.learning_curve.rows:
        return False
    fig, axes = _new(3, 2, 11, 6.4)
    keys = [("position_mean_abs_xyz_mm", k, f"|error along {a}| [mm]", f"Position, {a} axis (Fig. 16{'abc'[k]})")
            for k, a in enumerate("xyz")]
    keys += [("orientation_mean_abs_xyz_deg", k, f"|error about {a}| [deg]",
              f"Orientation, {a} axis (Fig. 17{'abc'[k]})") for k, a in enumerate("xyz")]
    _failure_note(fig, _curve_axes(comp, axes, keys))
    axes[0].legend(frameon=False, fontsize=7)
    fig.suptitle(f"Learning curve per base axis {REFERENCE_TEXT[comp.learning_curve.reference]}")
    _save(fig, path)
    return True


#: key -> (function, title, caption); the order is the report's order.
FIGURES: dict[str, tuple[Callable[[Comparison, Path], bool], str, str]] = {
    "learning_curve": (plot_learning_curve, "Learning curve (Figs. 14–15)",
                       "Mean validation position and orientation error of each method calibrated on growing nested "
                       "subsets of the calibration poses; the dashed line is the uncalibrated nominal model."),
    "learning_curve_axes": (plot_learning_curve_axes, "Learning curve per axis (Figs. 16–17)",
                            "Mean absolute validation error along / about the base x, y, z axes."),
    "accuracy": (plot_accuracy, "Validation accuracy",
                 "Mean (eqs. 37–38), RMS and max validation errors with all calibration poses."),
    "per_axis": (plot_per_axis, "Per-axis errors",
                 "Mean absolute validation error along / about the base axes with all calibration poses."),
    "reprojection": (plot_reprojection, "Reprojection residuals",
                     "Per-corner residual lengths of the calibration images."),
    "parameters": (plot_parameters, "Estimated twists",
                   "Twist components minus nominal with 1-sigma bars (the staged pipeline gives no sigma)."),
    "correlation": (plot_correlation, "Correlation matrix",
                    "Correlation of the joint estimate: joints, hand-eye transforms, marker poses."),
    "singular_values": (plot_singular_values, "Identifiability",
                        "Singular values of the column-equilibrated Jacobian relative to the largest; values "
                        "below rcond count as zero (undetermined directions)."),
    "convergence": (plot_convergence, "Convergence", "Cost per iteration of each solver."),
    "timings": (plot_timings, "Run times", "Seconds per stage of each method."),
}


#: ``render(fn, keys, shared[, stage, label])``: starts ``fn(*shared, key)`` for every key elsewhere (e.g. on the
#: workers of a cluster; ``stage`` and ``label`` name them in progress and errors, default the figures') and
#: returns a function that waits for the values, in key order
Renderer = Callable[..., Callable[[], list]]


def make_figures(comp: Comparison, folder: str | Path,
                 spec: dict[str, tuple[Callable[[Comparison, Path], bool], str, str]] | None = None,
                 render: Renderer | None = None) -> list[FigureFile]:
    """Write every figure of ``spec`` (default :data:`FIGURES`) the comparison has data for as ``<key>.png``.

    ``render``: the figures are drawn by :func:`figure_png` tasks it runs (their PNG bytes written here, the same
    files); :func:`start_figures` lets the caller do other work meanwhile."""
    return start_figures(comp, folder, spec, render)()


def start_figures(comp: Comparison, folder: str | Path,
                  spec: dict[str, tuple[Callable[[Comparison, Path], bool], str, str]] | None = None,
                  render: Renderer | None = None) -> Callable[[], list[FigureFile]]:
    """:func:`make_figures` in two steps: this one starts the drawing when there is a ``render`` (else it does
    nothing yet); the function it returns writes the figures and returns them."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    items = list((FIGURES if spec is None else spec).items())
    tracker = spec is TRACKER_FIGURES
    if render is None or (spec is not None and not tracker):
        def draw_here() -> list[FigureFile]:
            out = []
            for key, (fn, title, caption) in items:
                path = folder / f"{key}.png"
                if fn(comp, path):
                    out.append(FigureFile(key, path, title, caption))
            return out
        return draw_here
    wait = render(figure_png, [key for key, _ in items], (comp, tracker))
    return lambda: write_figures(folder, spec, dict(zip([key for key, _ in items], wait(), strict=True)))


def write_figures(folder: str | Path,
                  spec: dict[str, tuple[Callable[[Comparison, Path], bool], str, str]] | None,
                  pngs: dict[str, bytes | None]) -> list[FigureFile]:
    """The figures of ``spec`` (default :data:`FIGURES`) drawn elsewhere (``pngs``: key -> :func:`figure_png`'s
    bytes, None: nothing to show) written as ``<key>.png`` in ``folder``, in the spec's order."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for key, (_, title, caption) in (FIGURES if spec is None else spec).items():
        png = pngs.get(key)
        if png is not None:
            path = folder / f"{key}.png"
            path.write_bytes(png)
            out.append(FigureFile(key, path, title, caption))
    return out


def figure_png(comp: Comparison, tracker: bool, key: str) -> bytes | None:
    """The figure ``key`` of :data:`FIGURES` (``tracker``: :data:`TRACKER_FIGURES`) as PNG bytes (None: the
    comparison has nothing to show for it): what :func:`make_figures` writes to ``<key>.png``."""
    import io

    buf = io.BytesIO()
    return buf.getvalue() if (TRACKER_FIGURES if tracker else FIGURES)[key][0](comp, buf) else None


# ---- laser-tracker reports (fgcal.report.tracker) -------------------------------------------------------
def plot_error_histogram(comp: Comparison, path: Path) -> bool:
    """Histograms of the per-measurement validation position [mm] and orientation [deg] errors per model."""
    from fgcal.report.tracker import error_histogram_bins, error_sets

    sets = error_sets(comp)
    if not sets:
        return False
    fig, axes = _new(2, 1, 10, 3.8)
    for ax, attr, unit, what in ((axes[0], "position_mm", "mm", "position"),
                                 (axes[1], "orientation_deg", "deg", "orientation")):
        vals = {m: getattr(e, attr) for m, e in sets.items() if np.isfinite(getattr(e, attr)).all()}
        if not vals:
            ax.set_axis_off()
            continue
        bins = error_histogram_bins(list(vals.values()))
        for m, v in vals.items():
            mean = float(v.mean())
            ax.hist(np.clip(v, 0, bins[-1]), bins, histtype="stepfilled", alpha=0.2, color=_color(m))
            ax.hist(np.clip(v, 0, bins[-1]), bins, histtype="step", lw=1.5, color=_color(m),
                    label=f"{_label(m)}: mean {mean:.3g} {unit}")
            ax.axvline(mean, color=_color(m), ls="--", lw=1)
        ax.set_xlabel(f"{what} error per validation measurement [{unit}]")
        ax.set_ylabel("measurements")
        ax.set_title(f"{what.capitalize()} (eq. {37 if what == 'position' else 38})")
        ax.legend(frameon=False, fontsize=8)
    n = len(next(iter(sets.values())).position_mm)
    fig.suptitle(f"Validation errors {REFERENCE_TEXT['tracker']}, n = {n} (dashed: mean; last bin: ≥ 99.5th "
                 "percentile)")
    _save(fig, path)
    return True


def _spec(key: str, caption: str | None = None) -> tuple[Callable[[Comparison, Path], bool], str, str]:
    fn, title, cap = FIGURES[key]
    return fn, title, cap if caption is None else caption


#: The tracker report's figures (the camera report's plots where they fit, tracker captions; no reprojection).
TRACKER_FIGURES: dict[str, tuple[Callable[[Comparison, Path], bool], str, str]] = {
    "learning_curve": _spec("learning_curve", "Mean validation position and orientation error of each method "
                            "calibrated on growing nested subsets of the calibration configurations (same validation "
                            "rows); the dashed line is the nominal model with its frames fitted on all of them."),
    "learning_curve_axes": _spec("learning_curve_axes", "Mean absolute validation error along / about the robot "
                                 "base x, y, z axes."),
    "accuracy": _spec("accuracy", "Mean (eqs. 37–38), RMS and max validation errors against the laser tracker with "
                      "all calibration rows; nominal model = frames fitted only."),
    "per_axis": _spec("per_axis", "Mean absolute validation error along / about the robot base axes."),
    "error_histogram": (plot_error_histogram, "Error distribution",
                        "Per-measurement validation errors of every model against the tracker."),
    "parameters": _spec("parameters", "Twist components minus nominal with 1-sigma bars (the staged baseline gives "
                        "no sigma), each in its own base frame."),
    "correlation": _spec("correlation", "Correlation of the graph estimate: joint twists, T_tracker_base, "
                         "T_tool_probe."),
    "singular_values": _spec("singular_values"),
    "convergence": _spec("convergence", "Cost per iteration: staged = RMS position error² of the identification, "
                         "graph = whitened tracker cost."),
    "timings": _spec("timings"),
}
