"""Which tool-pose prior should the hand-eye-only graph use when dataset.yaml declares none?

Corner-level simulated eye-to-hand problems (the grid target, views and truth of tests/test_handeye_only.py,
0.2 px corners) with known noise on the robot-reported tool poses, solved four ways:

* ``held``: the reported poses held exactly (sigma 0, the "closed form + reprojection refinement" estimator);
* ``guess``: a 1 mm / 1 mrad prior whatever the truth (what the ROS-Industrial importer declared before);
* ``true``: the prior at the true pose noise (a user who measured it);
* ``cv``: the default for undeclared sigmas, chosen by grouped k-fold CV on the calibration images
  (fgcal.solvers.hand_eye.hand_eye_cv, grid 0, 1e-5 .. 1e-2).

Scenarios: i.i.d. pose noise of 1e-5 .. 3e-3 (m and rad per axis) with the right camera, and a misspecified
camera (true k1 = -0.15, solved as distortion-free) with 1e-4 pose noise — systematic misfit, as on real data.
Scores: error of T_base_cam against the truth [mm] and the held-out reprojection through the reported poses
[px] (the validation metric).

    .venv/bin/python studies/study_tool_pose_prior.py [--seeds 0 1 2] [--calibration 18] [--validation 100]

The held-out set is large on purpose: with a handful of held-out images the reprojection through noisy reported
poses is dominated by those images' own pose noise and ranks the priors almost at random.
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

from fgcal import (  # noqa: E402
    Camera,
    HandEyeProblem,
    exp_se3,
    get_setup,
    hand_eye_validation,  # noqa: E402
    solve_hand_eye_graph,
)
from tests.test_handeye_only import CAMERA, TRUTH, grid_target, target_views  # noqa: E402

SCENARIOS = {"iid 1e-5": (1e-5, 0.0), "iid 3e-4": (3e-4, 0.0), "iid 1e-3": (1e-3, 0.0), "iid 3e-3": (3e-3, 0.0),
             "k1 -0.15 unmodelled, iid 1e-4": (1e-4, -0.15)}
PRIORS = ("held", "guess", "true", "cv")


def problem(seed: int, pose_sigma: float, k1: float, m: int, n_val: int) -> HandEyeProblem:
    """One eye-to-hand problem; the corners are projected with ``k1`` but the problem's camera has none."""
    rng = np.random.default_rng(seed)
    s, mm = get_setup("eye-to-hand"), grid_target()
    true_cam = Camera(CAMERA.width, CAMERA.height, CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy,
                      np.array([k1, 0, 0, 0, 0]))
    T_ct = target_views(rng, m)
    T_report = s.T_base_tool(T_ct, *TRUTH["eye-to-hand"]) @ exp_se3(rng.normal(0, pose_sigma, (m, 6)))
    ids, corners = [], []
    for T in T_ct:
        c = mm.corners_target(list(mm.ids)) @ T[:3, :3].T + T[:3, 3]
        px = true_cam.project(c.reshape(-1, 3)).reshape(-1, 4, 2) + rng.normal(0, 0.2, (len(mm.ids), 4, 2))
        inside = np.all((px > 3) & (px < [CAMERA.width - 4, CAMERA.height - 4]), axis=(1, 2))
        ids.append(np.asarray(mm.ids)[inside])
        corners.append(px[inside])
    return HandEyeProblem(s, CAMERA, mm, [f"img_{k}" for k in range(m)], T_report, ids, corners,
                          np.arange(m) < m - n_val, 0.2, None, None)


def solve(p: HandEyeProblem, prior: str, true_sigma: float):
    if prior == "cv":
        return solve_hand_eye_graph(p, loss="none")          # undeclared sigmas: the default is CV
    sigma = {"held": 0.0, "guess": 1e-3, "true": true_sigma}[prior]
    return solve_hand_eye_graph(replace(p, tool_sigma_m=sigma, tool_sigma_rad=sigma), loss="none")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--calibration", type=int, default=18, help="calibration images per problem")
    ap.add_argument("--validation", type=int, default=100, help="held-out images per problem (scored only)")
    args = ap.parse_args(argv)
    print(f"{args.calibration} calibration + {args.validation} held-out images, seeds {args.seeds}; "
          "mean over the seeds")
    print("| scenario | " + " | ".join(f"{k}: T_base_cam error [mm] / held-out [px]" for k in PRIORS)
          + " | cv chose |")
    print("|---|" + "---|" * (len(PRIORS) + 1))
    for name, (sigma, k1) in SCENARIOS.items():
        err = {k: [] for k in PRIORS}
        px = {k: [] for k in PRIORS}
        chosen = []
        for seed in args.seeds:
            p = problem(seed, sigma, k1, args.calibration + args.validation, args.validation)
            for k in PRIORS:
                r = solve(p, k, sigma)
                X_b = r.transforms["T_base_cam"]
                err[k].append(1e3 * np.linalg.norm(X_b[:3, 3] - TRUTH["eye-to-hand"][0][:3, 3]))
                px[k].append(hand_eye_validation(p, X_b, r.transforms["T_tool_target"])["reprojection_rms_px"])
                if k == "cv":
                    chosen.append(f"{r.options['tool_sigma_m']:.0e}")
        cells = [f"{np.mean(err[k]):.3f} / {np.mean(px[k]):.3f}" for k in PRIORS]
        print(f"| {name} | " + " | ".join(cells) + f" | {', '.join(chosen)} |", flush=True)
    return 0


if __name__ == "__main__":
    t0 = time.perf_counter()
    rc = main()
    print(f"{time.perf_counter() - t0:.0f} s")
    raise SystemExit(rc)
