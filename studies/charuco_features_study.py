"""ChArUco feature kinds on datasets with truth: saddle corners, marker corners, or both, solved by the default graph.

    .venv/bin/python studies/charuco_features_study.py DATASET_DIR [DATASET_DIR ...] [--features ...]

For every dataset (``fgcal simulate`` output of configs/sim/*_charuco.yaml) and every ``features`` value it prints
one row: the validation tool-pose error against the renderer's truth (position mean [mm]), the held-out reprojection
of the saddle corners [px] (the one score every row shares), the estimated noise groups and, for ``both``, the
marker-corner scale (fgcal.solvers.camera.evaluate.marker_corner_scale); for ``auto`` the kinds the CV chose and its
table
(``features_cv_px``: mean left-out saddle-corner RMS per candidate). docs/targets.md has the measured tables.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import fgcal  # noqa: E402
from fgcal.solvers.pipeline import solve  # noqa: E402


def run(dataset: Path, features: list[str]) -> list[dict]:
    """One dict of numbers per features value (units in the keys)."""
    ds0 = fgcal.load_dataset(dataset)
    rows = []
    for feat in features:
        ds = replace(ds0, target=replace(ds0.target, features=feat))
        t0 = time.perf_counter()
        r = solve(ds, "graph")
        m = r.metrics
        by_kind = m.get("validation_reprojection_rms_px_by_kind", {})
        choice = next((c for c in m.get("choices", []) if c.get("what") == "features"), None)
        kind = choice["chosen"] if choice else feat          # features: auto solves on the kinds it chose
        saddle = by_kind.get("saddle", m.get("validation_reprojection_rms_px") if kind == "corners" else None)
        groups = (m.get("noise_estimation") or {}).get("groups", {})
        rows.append({"dataset": dataset.name, "features": feat, "status": r.status,
                     "dP_mean_mm": (m.get("validation_vs_truth") or {}).get("position_mean_mm"),
                     "val_rms_px": m.get("validation_reprojection_rms_px"), "val_saddle_rms_px": saddle,
                     "val_by_kind_px": by_kind,
                     "noise_px": {g: round(d["estimated"], 4) for g, d in groups.items() if g.startswith("corners")},
                     "marker_scale_percent": (m.get("marker_corner_scale") or {}).get("scale_percent"),
                     "choices": [(c.get("what"), c.get("chosen")) for c in m.get("choices", [])],
                     "features_cv_px": {r["candidate"]: r["mean_px"] for r in choice["rows"]} if choice else None,
                     "seconds": time.perf_counter() - t0})
    return rows


def hand_eye_splits(dataset: Path, features: list[str], n_splits: int) -> list[dict]:
    """A hand-eye-only ChArUco dataset (e.g. the imported real ``test_set_charuco``): per split seed and features
    value, the default hand-eye graph (``fgcal solve``'s) and every solution scored on the same held-out saddle
    corners (the ``features: corners`` problem's validation images, predicted through the reported tool poses)."""
    import numpy as np

    from fgcal import get_setup
    from fgcal.solvers.hand_eye.hand_eye_only import (
        check_hand_eye_options,
        hand_eye_problem,
        reprojection,
        solve_hand_eye_problem,
    )

    ds0 = fgcal.load_dataset(dataset)
    rows = []
    for seed in range(n_splits):
        ref, _ = hand_eye_problem(replace(ds0, target=replace(ds0.target, features="corners")), split_seed=seed)
        val = ref.indices(False)
        for feat in features:
            t0 = time.perf_counter()
            p, _ = hand_eye_problem(replace(ds0, target=replace(ds0.target, features=feat)), split_seed=seed)
            res = solve_hand_eye_problem(p, "graph", check_hand_eye_options({}))
            s = get_setup(p.setup)
            r = reprojection(ref, res.transforms[s.base_side], res.transforms[s.tool_side], val,
                             camera=res.camera or p.camera)
            own = (res.metrics.get("validation") or {}).get("reprojection_rms_px")
            rows.append({"dataset": dataset.name, "split_seed": seed, "features": feat, "status": res.status,
                         "val_saddle_rms_px": float(np.sqrt(np.mean(r.du ** 2 + r.dv ** 2))), "val_own_rms_px": own,
                         "choices": [(c.get("what"), c.get("chosen")) for c in res.metrics.get("choices", [])],
                         "seconds": time.perf_counter() - t0})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("datasets", nargs="+", type=Path)
    ap.add_argument("--features", nargs="+", default=["corners", "markers", "both"])
    ap.add_argument("--hand-eye-splits", type=int, default=0, metavar="N",
                    help="hand-eye-only datasets (no joints): N random held-out splits (split seeds 0..N-1)")
    args = ap.parse_args(argv)
    if args.hand_eye_splits:
        for d in args.datasets:
            for row in hand_eye_splits(d, args.features, args.hand_eye_splits):
                print(json.dumps(row, default=float), flush=True)
        return 0
    for d in args.datasets:
        for row in run(d, args.features):
            print(json.dumps(row, default=float), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
