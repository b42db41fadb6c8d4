"""Bit-identity recorder for refactors (issue 21): the same small solves before and after a change, every number
as ``repr`` of its float, so a refactor that moves code without changing it leaves the JSON byte for byte equal.

Three cells, each through the user entry points only (``fgcal.solve`` and the ``fgcal`` commands, which do not
move in a refactor):

* ``demo``: the demo's setup (bundled ``sim/paper_ur5_ram.yaml``: UR5, RAM target, eye-to-hand) in corner mode,
  30 + 10 configurations — ``fgcal.solve`` staged and graph, then ``fgcal compare --sizes 10,20`` (the
  comparison's solves, the learning curve).
* ``hand_eye``: the same cell with robot-reported tool poses (``samples: tool_poses``, no joints) —
  ``fgcal.solve`` staged and graph, then ``fgcal compare`` (OpenCV's hand-eye methods next to fgcal's).
* ``tracker``: ../shared IPA UR10 Series B, first 200 rows (the ipa-ur10 importer's ``max_rows``), else skipped —
  ``fgcal.solve`` staged and graph, then ``fgcal compare --sizes 40,80``.

For each solve: the parameters (the robot's twists, the named transforms, intrinsics), their sigmas, the verdict
and the cost history, the result folder it saves (calibration.yaml and report.md as text, timing values masked;
residuals.csv's SHA-256) and the result loaded back from it; for each comparison the report's ``summary.json``
(every number in it).

    python benchmarks/refactor_fingerprint.py --out docs/refactor-fingerprints/HEAD.json
    python benchmarks/refactor_fingerprint.py --check docs/refactor-fingerprints/main.json

The recorder runs with ``PYTHONHASHSEED=0`` (it starts itself again with it when the variable is not 0): with
a random string-hash seed the hand-eye graph's held-out ratio (its saved verdict) differed in the last digit
between runs of the same code (4 of 17 runs; 0 of 32 with a fixed seed, AMD EPYC, 2026-12-25).

``--check`` exits 1 and names the first differing key when the numbers are not bit-identical. ``--models
poe,poe+compliance`` adds the demo cell solved by the graph with those error models (key ``demo_models``; the
default cells use the default model, ``dh``, and never take the graph's free-twist path). ``--keys-unordered``
(for a step that moves metrics keys, docs/refactor-fingerprints.md): ``--check`` compares each saved
calibration.yaml by its values with its mappings' keys sorted; everything else as always.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import hashlib
import io
import json
import logging
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))   # this checkout's fgcal (as the ``python -m fgcal`` subprocesses, run in ROOT)

import fgcal  # noqa: E402

#: the shared real data beside the checkout (a worktree may sit one folder deeper)
SHARED = next((p / "shared" for p in ROOT.parents if (p / "shared" / "datasets").is_dir()), ROOT.parent / "shared")
SERIES_B = SHARED / "datasets" / "ipa-ur10-lasertracker" / "Series_B"
log = logging.getLogger("refactor_fingerprint")


def _is_timing(key: str) -> bool:
    """Keys of wall / CPU times (``solve_s``, ``wall_s``, ``timings``, ``seconds``): left out, they differ per run."""
    return key.endswith("_s") or key in ("timings", "seconds", "wall_total")


def exact(x: Any) -> Any:
    """Numbers as repr strings (bit-exact), containers recursively; other objects by their repr; timings left out."""
    if isinstance(x, dict):
        return {str(k): exact(v) for k, v in sorted(x.items(), key=lambda kv: str(kv[0])) if not _is_timing(str(k))}
    if isinstance(x, (list, tuple)):
        return [exact(v) for v in x]
    if isinstance(x, np.ndarray):
        return [exact(v) for v in x.tolist()] if x.ndim else exact(x.item())
    if isinstance(x, (bool, np.bool_)) or x is None or isinstance(x, str):
        return x if not isinstance(x, np.bool_) else bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return repr(float(x))
    if hasattr(x, "to_dict"):
        return exact(x.to_dict())
    return repr(x)


def result_record(res: Any) -> dict:
    """Parameters, sigmas, verdict and cost history of one CalibrationResult."""
    rec = {"method": res.method, "converged": res.converged, "status": res.status,
           "robot": exact(res.robot.parameters()) if res.robot is not None else None,
           "transforms": exact(dict(res.transforms)),
           "parameters": dict(zip(res.parameter_names, exact(res.parameter_values), strict=True)),
           "sigmas": dict(zip(res.parameter_names, exact(res.parameter_sigmas), strict=True)),
           "history": [exact(it.to_dict()) for it in res.history],
           "metrics": exact(res.metrics)}
    if res.camera is not None:
        rec["camera"] = exact(res.camera.to_dict())
    return rec


#: a timing line of calibration.yaml (``total_s: 1.25``, ``staged_initialisation_s: ...``): its value masked
_TIMING_LINE = re.compile(r"^(\s*-?\s*[\w]+(?:_s|_ms_per_image)): .*$", re.MULTILINE)


def saved_record(res: Any, folder: Path) -> dict:
    """The result folder as saved (calibration.yaml and report.md as text, timing values masked: the result saved
    without its timings table; residuals.csv's SHA-256) and the record of the result loaded back from it."""
    dataclasses.replace(res, timings={}).save(folder, force=True)
    text = {name: _TIMING_LINE.sub(r"\1: <time>", (folder / name).read_text()) for name in
            ("calibration.yaml", "report.md")}
    residuals = folder / "residuals.csv"
    text["residuals.csv sha256"] = hashlib.sha256(residuals.read_bytes()).hexdigest() if residuals.is_file() else None
    return {"files": text, "loaded": result_record(fgcal.load_result(folder))}


def _fgcal(*args: str) -> None:
    """One ``fgcal`` command in a subprocess (quiet); its failure ends the run with its stderr."""
    cmd = [sys.executable, "-m", "fgcal", *args, "-q"]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if p.returncode not in (0, 2):   # 2: a result that is not CALIBRATED is still a result to compare
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-2000:]}")


def _sim_config(tmp: Path, name: str, **changes: Any) -> Path:
    cfg = yaml.safe_load((ROOT / "configs" / "sim" / "paper_ur5_ram.yaml").read_text())
    cfg.update({"robot": str(ROOT / "configs" / "robots" / "ur5.yaml"), "mode": "corners",
                "calibration_images": 0, "name": name})
    cfg["configurations"].update({"n_calibration": 30, "n_validation": 10})
    cfg.update(changes)
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _summary(folder: Path) -> Any:
    return exact(json.loads((folder / "summary.json").read_text()))


def cell(name: str, dataset: Path, tmp: Path, compare_args: list[str]) -> dict:
    t0 = time.process_time()
    ds = fgcal.load_dataset(dataset)
    rec: dict[str, Any] = {}
    with contextlib.redirect_stdout(io.StringIO()):
        for method in ("staged", "graph"):
            res = fgcal.solve(ds, method)
            rec[method] = result_record(res)
            rec[f"{method}_saved"] = saved_record(res, tmp / f"{name}-{method}-result")
    out = tmp / f"{name}-report"
    _fgcal("compare", str(dataset), "--out", str(out), "--force", "--workers", "1", *compare_args)
    summary = out / "summary.json"
    rec["compare"] = _summary(out) if summary.is_file() else sorted(p.name for p in out.iterdir())
    log.info("%s: %.1f s CPU in this process", name, time.process_time() - t0)
    return rec


def fingerprint(tmp: Path, series_b: Path = SERIES_B, models: list[str] | None = None) -> dict:
    if Path(fgcal.__file__).resolve().parents[1] != ROOT:
        raise SystemExit(f"imported {fgcal.__file__}, not this checkout's fgcal ({ROOT})")
    out: dict[str, Any] = {}
    demo = tmp / "demo"
    _fgcal("simulate", str(_sim_config(tmp, "demo")), "--out", str(demo), "--force")
    out["demo"] = cell("demo", demo, tmp, ["--sizes", "10,20"])
    if models:
        ds = fgcal.load_dataset(demo)
        with contextlib.redirect_stdout(io.StringIO()):
            out["demo_models"] = {m: result_record(fgcal.solve(ds, "graph", model=m)) for m in models}
    he = tmp / "hand_eye"
    _fgcal("simulate", str(_sim_config(tmp, "hand_eye", samples="tool_poses")), "--out", str(he), "--force")
    out["hand_eye"] = cell("hand_eye", he, tmp, [])
    if series_b.is_dir():
        tr = tmp / "tracker"
        fgcal.import_ipa_series(series_b, tr, max_rows=200)   # the importer's row limit (no CLI flag)
        out["tracker"] = cell("tracker", tr, tmp, ["--sizes", "40,80"])
    else:
        out["tracker"] = "skipped: ../shared/datasets/ipa-ur10-lasertracker/Series_B not present"
    return out


def unordered_yaml(fp: Any) -> Any:
    """``fp`` with each saved calibration.yaml text written again with sorted keys (the same values, text for text:
    the values' YAML spellings are kept, only the keys' order is dropped)."""
    if isinstance(fp, dict):
        return {k: yaml.safe_dump(yaml.safe_load(v), sort_keys=True) if k == "calibration.yaml" else unordered_yaml(v)
                for k, v in fp.items()}
    return [unordered_yaml(v) for v in fp] if isinstance(fp, list) else fp


def first_difference(a: Any, b: Any, path: str = "") -> str | None:
    if type(a) is not type(b):
        return f"{path or '/'}: {type(a).__name__} vs {type(b).__name__}"
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{path}/{k}: only in {'the record' if k in a else 'this run'}"
            d = first_difference(a[k], b[k], f"{path}/{k}")
            if d:
                return d
        return None
    if isinstance(a, list):
        if len(a) != len(b):
            return f"{path}: length {len(a)} vs {len(b)}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            d = first_difference(x, y, f"{path}[{i}]")
            if d:
                return d
        return None
    return None if a == b else f"{path}: {a!r} vs {b!r}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, help="write the fingerprint JSON here")
    p.add_argument("--check", type=Path, help="compare with this recorded fingerprint (exit 1 on a difference)")
    p.add_argument("--series-b", type=Path, default=SERIES_B,
                   help="the IPA UR10 Series_B folder (default: ../shared/datasets/ipa-ur10-lasertracker/Series_B)")
    p.add_argument("--models", help="also solve the demo cell by the graph with these error models (comma list)")
    p.add_argument("--keys-unordered", action="store_true",
                   help="--check compares calibration.yaml's mappings by key, not in order (a step that moves keys)")
    args = p.parse_args(argv)
    if argv is None and os.environ.get("PYTHONHASHSEED") != "0":
        # one string-hash seed (set iteration order) for this process and the fgcal subprocesses: with a random
        # seed the hand-eye graph's held-out ratio differed in its last digit between runs of the same code
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, "PYTHONHASHSEED": "0"})
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    with tempfile.TemporaryDirectory(prefix="fgcal-fingerprint-") as tmp:
        fp = fingerprint(Path(tmp), args.series_b, args.models.split(",") if args.models else None)
        text = json.dumps(fp, indent=1, sort_keys=True).replace(tmp, "<tmp>") + "\n"   # no run-specific paths
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        part = args.out.with_name(args.out.name + ".part")
        part.write_text(text)
        part.replace(args.out)
    if args.check:
        record, run = json.loads(args.check.read_text()), json.loads(text)
        if args.keys_unordered:
            record, run = unordered_yaml(record), unordered_yaml(run)
        diff = first_difference(record, run)
        if diff:
            print(f"NOT bit-identical to {args.check}: {diff}", file=sys.stderr)
            return 1
        print(f"bit-identical to {args.check}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
