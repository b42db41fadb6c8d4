"""A batch of datasets, each calibrated on its own (``fgcal solve-many``): one task per dataset on the execution
layer (:mod:`fgcal.solvers.core.parallel`), one result per dataset and a summary table."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fgcal.errors import FgcalError, InputError, SolveError
from fgcal.records.result import CalibrationResult
from fgcal.solvers.core import parallel

#: the summary table's columns (units in the names)
SUMMARY_COLUMNS = ("name", "dataset", "verdict", "status", "converged", "iterations", "reprojection_rms_px",
                   "validation_reprojection_rms_px", "validation_position_mean_mm", "truth_position_mean_mm",
                   "truth_orientation_mean_deg", "solve_s", "error")


@dataclass(frozen=True)
class BatchEntry:
    """One dataset of a batch: its folder, the name of its result folder, the result (None when it failed) and
    the error (an :class:`~fgcal.errors.FgcalError` naming the dataset) otherwise."""

    dataset: Path
    name: str
    result: CalibrationResult | None
    error: BaseException | None
    solve_s: float

    def row(self) -> dict[str, Any]:
        """The summary table's row (:data:`SUMMARY_COLUMNS`; NaN / empty where not available)."""
        row: dict[str, Any] = {c: math.nan for c in SUMMARY_COLUMNS}
        row.update(name=self.name, dataset=str(self.dataset), solve_s=self.solve_s, error="")
        if self.result is None:
            row.update(verdict="failed", status="error", converged=False, error=str(self.error))
            return row
        r = self.result
        measured, truth = r.accuracy("measured"), r.accuracy("truth")
        row.update(verdict=r.get_verdict().status, status=r.status, converged=bool(r.converged),
                   iterations=max(len(r.history) - 1, 0),
                   reprojection_rms_px=_number(r.reprojection_rms_px),
                   validation_reprojection_rms_px=_number(r.validation_reprojection_rms_px),
                   validation_position_mean_mm=math.nan if measured is None else measured.position_mean_mm,
                   truth_position_mean_mm=math.nan if truth is None else truth.position_mean_mm,
                   truth_orientation_mean_deg=math.nan if truth is None else truth.orientation_mean_deg)
        return row


def _number(x: float | None) -> float:
    return math.nan if x is None else float(x)


def result_names(datasets: Sequence[str | Path]) -> list[str]:
    """A result folder name per dataset: its folder's name, made unique with ``-2``, ``-3``, ... in input order."""
    out: list[str] = []
    for d in datasets:
        base = Path(d).resolve().name or "dataset"
        name, k = base, 1
        while name in out:
            k += 1
            name = f"{base}-{k}"
        out.append(name)
    return out


def solve_dataset(method: str, options: dict, dataset: str) -> tuple[CalibrationResult, float]:
    """One task: load ``dataset`` and solve it with ``method`` and the keyword ``options`` of :func:`fgcal.solve`;
    returns the result (detached: picklable) and the solve's wall time [s]."""
    from fgcal.io.dataset import load_dataset
    from fgcal.solvers.pipeline import solve

    t0 = time.perf_counter()
    result = solve(load_dataset(dataset), method, **options)
    return parallel.detach(result), time.perf_counter() - t0


def solve_many(datasets: Sequence[str | Path], method: str = "graph", options: dict | None = None, *,
               client: Any = None, progress: Callable[[str, int, int], None] | None = None) -> list[BatchEntry]:
    """Calibrate every dataset (one task each, on ``client`` or here, in order); a dataset that fails does not stop
    the others: its entry carries the error. ``options``: keywords of :func:`fgcal.solve` (the same for all)."""
    if not datasets:
        raise InputError("solve-many: no dataset given")
    paths = [Path(d) for d in datasets]
    missing = [str(p) for p in paths if not (p / "dataset.yaml").is_file()]
    if missing:
        raise InputError(f"solve-many: not a dataset folder (no dataset.yaml): {', '.join(missing)}")
    names = result_names(paths)
    outcomes = parallel.map_tasks(solve_dataset, [str(p) for p in paths], [f"dataset {p}" for p in paths],
                                  shared=(method, dict(options or {})), client=client, stage="solve-many",
                                  progress=progress)
    entries = []
    for p, name, o in zip(paths, names, outcomes, strict=True):
        result, secs = o.value if o.ok else (None, o.seconds)
        entries.append(BatchEntry(p, name, result, o.error, secs))
    return entries


def write_batch(entries: Sequence[BatchEntry], out: str | Path, force: bool = False) -> Path:
    """The batch folder, written atomically: ``<name>/`` (a result folder per solved dataset), ``summary.csv``,
    ``summary.md`` and ``solve-many.json`` (the rows as JSON; the folder's marker)."""
    import csv
    import io
    import json

    from fgcal.io.atomic import writing_folder
    from fgcal.records.result import ResultError, plain

    out = Path(out)
    if out.exists() and not force:
        raise ResultError(f"{out} exists; pass force=True (CLI: --force) to replace it")
    rows = [e.row() for e in entries]
    with writing_folder(out, ResultError, replace=force) as tmp:   # without force: a folder made meanwhile stays
        for e in entries:
            if e.result is not None:
                e.result.save(tmp / e.name)
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows([{k: _cell(v) for k, v in r.items()} for r in rows])
        (tmp / "summary.csv").write_text(buf.getvalue(), encoding="utf-8")
        (tmp / "summary.md").write_text(summary_markdown(rows), encoding="utf-8")
        (tmp / "solve-many.json").write_text(json.dumps({"format": "fgcal-solve-many/1", "rows": plain(
            rows, nan_as_none=True)}, indent=1) + "\n", encoding="utf-8")
    return out


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.6g}"
    return str(v)


def summary_markdown(rows: Sequence[dict]) -> str:
    """The summary table as Markdown (one row per dataset; errors after the table)."""
    cols = [c for c in SUMMARY_COLUMNS if c not in ("dataset", "error")]
    lines = ["# fgcal solve-many", "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_cell(r[c]).replace("|", "\\|") for c in cols) + " |" for r in rows]
    errors = [f"- {r['name']} ({r['dataset']}): {r['error']}" for r in rows if r["error"]]
    return "\n".join(lines + ([""] + errors if errors else [])) + "\n"


def exit_code(entries: Sequence[BatchEntry]) -> int:
    """The CLI's exit code of a batch: 1 if a dataset had bad input, else 2 if one did not calibrate, else 0."""
    errors = [e.error for e in entries if e.error is not None]
    if any(isinstance(x, FgcalError) and not isinstance(x, SolveError) for x in errors):
        return 1
    if errors or any(e.result is not None and not e.result.get_verdict().ok for e in entries):
        return 2
    return 0
