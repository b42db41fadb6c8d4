"""The output of the budget benchmarks (``bench_hand_eye.py``, ``bench_tracker.py``): the JSON files and the check of
the default solves' fingerprints against a ``--save`` file of an earlier run."""

from __future__ import annotations

import json
from pathlib import Path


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
