"""The output of the budget benchmarks (``bench_hand_eye.py``, ``bench_tracker.py``): the JSON files and the check of
the default solves' fingerprints against a ``--save`` file of an earlier run."""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path


def add_output_arguments(ap: argparse.ArgumentParser) -> None:
    """``--out``, ``--save`` and ``--against`` (what :func:`finish` reads)."""
    ap.add_argument("--out", type=Path, help="write the numbers as JSON")
    ap.add_argument("--save", type=Path, help="write the default solves' fingerprints (JSON)")
    ap.add_argument("--against", type=Path, help="compare the fingerprints with a --save file")


def finish(args: argparse.Namespace, load0: tuple[float, float, float], rows: dict[str, dict], rows_key: str,
           budget: float, held_out_key: str, unit: str, extra: dict | None = None, tail: str = "") -> None:
    """The end of a budget benchmark: its JSON (the load before / after, ``args.repeats``, ``extra``, the budget, the
    date and ``rows`` under ``rows_key``), the summary line of the ratios (``tail`` appended), :func:`write_outputs`
    and, with ``--against``, :func:`check_against` on ``held_out_key`` [``unit``]."""
    out = {"machine_load_start": load0, "machine_load_end": os.getloadavg(), "repeats": args.repeats,
           **(extra or {}), "budget": budget, "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
           rows_key: rows}
    print(f"load average {load0[0]:.1f} -> {out['machine_load_end'][0]:.1f}; ratios "
          + ", ".join(f"{n} {r['ratio']:.2f}x" for n, r in rows.items()) + tail)
    write_outputs(args.out, args.save, out, rows)
    if args.against is not None:
        check_against(args.against, rows, held_out_key, unit)


def write_outputs(out_path: Path | None, save_path: Path | None, out: dict, rows: dict[str, dict]) -> None:
    """``out`` to ``out_path`` and the rows' fingerprints to ``save_path`` (each when given; atomic per file)."""
    for path, data in ((out_path, out), (save_path, {n: r["fingerprint"] for n, r in rows.items()})):
        if path is not None:
            tmp_path = path.with_suffix(path.suffix + ".tmp")
            tmp_path.write_text(json.dumps(data, indent=1, default=str) + "\n")
            tmp_path.replace(path)


def check_against(against: Path, rows: dict[str, dict], held_out_key: str, unit: str) -> None:
    """Print, per row, the held-out value ``held_out_key`` [``unit``] before -> now and every other fingerprint entry
    that changed (or that the choices and verdict are identical)."""
    before = json.loads(against.read_text())
    for n, r in rows.items():
        b, a = before.get(n), json.loads(json.dumps(r["fingerprint"], default=str))
        if b is None:
            print(f"{n}: not in {against}")
            continue
        diffs = [f"{k}: {b.get(k)} -> {a.get(k)}" for k in a if k != held_out_key and a.get(k) != b.get(k)]
        dv = abs((a[held_out_key] or 0) - (b[held_out_key] or 0))
        print(f"{n}: held-out {b[held_out_key]:.4f} -> {a[held_out_key]:.4f} {unit} (|d| {dv:.2e})"
              + ("; " + "; ".join(diffs) if diffs else "; choices and verdict identical"))
