"""Which observations of a ChArUco board calibrate best: saddle corners or ArUco marker corners (subpix / edge)?

Solves an imported ChArUco dataset (``fgcal import ical-charuco ... --out DIR``) with every feature choice,
both methods and several random calibration / validation splits, and prints the held-out (validation)
reprojection RMS [px] of each, plus the detection counts (features, edge fallbacks to subpix).

    .venv/bin/python studies/board_features_study.py DIR [--seeds 0 1 2 3 4] [--estimate-intrinsics]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import fgcal  # noqa: E402
from tools._machine import cpu_model  # noqa: E402

VARIANTS = (("saddle corners", "corners", "subpix"), ("marker corners, subpix", "markers", "subpix"),
            ("marker corners, edge (+subpix fallback)", "markers", "edge"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--estimate-intrinsics", action="store_true", help="graph: refine the intrinsics too")
    args = ap.parse_args(argv)
    ds0 = fgcal.load_dataset(args.dataset)
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    print(f"# {ds0.name}: {len(ds0.samples)} images; {cpu_model()}; {when}")
    print("| features | method | validation reprojection RMS [px], per seed | mean | features used | fallbacks |")
    print("|---|---|---|---|---|---|")
    for label, features, refine in VARIANTS:
        ds = replace(ds0, target=replace(ds0.target, features=features))
        for method in ("staged", "graph"):
            vals, n_feat, n_fb = [], 0, 0
            for seed in args.seeds:
                opts = {"estimate_intrinsics": True} if args.estimate_intrinsics and method == "graph" else {}
                res = fgcal.solve(ds, method, refine=refine, split_seed=seed, workers=2, **opts)
                m = res.metrics
                v = res.validation_reprojection_rms_px
                vals.append(float("nan") if v is None else v)
                n_feat = m.get("features_detected", 0)
                n_fb = m.get("markers_refine_fallback", 0)
            cells = " ".join(f"{v:.2f}" for v in vals)
            print(f"| {label} | {method} | {cells} | {np.nanmean(vals):.2f} | {n_feat} | {n_fb} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
