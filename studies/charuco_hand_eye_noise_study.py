"""The hand-eye-only graph of a ChArUco ``features: both`` dataset with the noise estimated: one corner group per
feature kind (saddle ``corners``, marker ``corners_edge`` / ``corners_subpix``) against one group for all (issue 25).

    .venv/bin/python studies/charuco_hand_eye_noise_study.py DATASET [--splits 5]

Per split seed: the ``features: both`` problem solved by the default hand-eye graph with ``estimate_noise=True``,
once with the kinds apart (the default since 2026-12-25) and once with every corner in one group (the problem's
``corner_kinds`` removed: the graph before), and the saddle corners alone (``features: corners``, noise estimated);
each scored on the same held-out saddle corners (the ``corners`` problem's validation images, through the reported
tool poses). Prints the estimated sigmas and the marker-corner scale. docs/targets.md "The hand-eye-only graph's noise
groups" has the measured table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import fgcal  # noqa: E402
from fgcal import (  # noqa: E402
    check_hand_eye_options,
    get_setup,
    hand_eye_problem,
    hand_eye_reprojection,
    solve_hand_eye_problem,  # noqa: E402
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--splits", type=int, default=5)
    a = ap.parse_args(argv)
    ds0 = fgcal.load_dataset(a.dataset)
    opts = check_hand_eye_options({"estimate_noise": True})
    for seed in range(a.splits):
        ref, _ = hand_eye_problem(replace(ds0, target=replace(ds0.target, features="corners")), split_seed=seed)
        both, _ = hand_eye_problem(replace(ds0, target=replace(ds0.target, features="both")), split_seed=seed)
        for label, p in (("both, kinds apart", both), ("both, one group", replace(both, corner_kinds=None)),
                         ("corners", ref)):
            t0 = time.perf_counter()
            res = solve_hand_eye_problem(p, "graph", opts)
            s = get_setup(p.setup)
            r = hand_eye_reprojection(ref, res.transforms[s.base_side], res.transforms[s.tool_side],
                                      ref.indices(False), camera=res.camera or p.camera)
            ne = res.noise_estimation
            scale = res.camera_evaluation.marker_corner_scale
            print(json.dumps({"split_seed": seed, "solve": label, "status": res.status,
                              "val_saddle_rms_px": float(np.sqrt(np.mean(r.du ** 2 + r.dv ** 2))),
                              "sigmas": {} if ne is None else dict(ne.estimated),
                              "marker_scale_percent": None if scale is None else scale.scale_percent,
                              "seconds": time.perf_counter() - t0}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
