"""A hand-eye-only dataset solved end to end: the problem (ChArUco ``features: auto``: the kinds chosen by CV,
:mod:`fgcal.solvers.hand_eye.hand_eye_features`), the solve (:mod:`fgcal.solvers.hand_eye.hand_eye_only`), the
skipped images and the timings."""

from __future__ import annotations

import time

from fgcal.errors import InputError
from fgcal.records.result import CalibrationResult
from fgcal.solvers.core.inputs import skip_counts
from fgcal.solvers.hand_eye.hand_eye_features import solve_hand_eye_features
from fgcal.solvers.hand_eye.hand_eye_only import check_hand_eye_options, hand_eye_problem, solve_hand_eye_problem


def solve_hand_eye_dataset(ds, method: str = "graph", *, workers: int = 1, progress=None, refine: str = "auto",
                           split_seed: int | None = None, camera_model: str | None = None,
                           **options) -> CalibrationResult:
    """Hand-eye only (robot-reported tool poses, no joints), either setup, scored on held-out images.

    Args:
        ds: a dataset whose samples.csv has tool-pose columns (x, y, z, qw, qx, qy, qz or a declared
            ``tool_poses:`` format) and no joints.
        method: ``"staged"`` (PnP + AX = ZB) or ``"graph"`` (the joint graph on the corners).
        split_seed: re-split calibration / validation images at random (default: the ``split`` column; none:
            30 % held out with seed 0).
        **options: :data:`HAND_EYE_OPTIONS` (``check_frames=False`` returns a result even when the frame check
            finds a better-fitting convention; it is then listed in ``metrics["warnings"]``).
    """
    if method not in ("staged", "graph"):
        raise InputError(f"method must be one of ('staged', 'graph'), got {method!r}")
    opts = check_hand_eye_options(options)
    t0 = time.perf_counter()
    kw = {"workers": workers, "progress": progress, "refine": refine, "split_seed": split_seed,
          "pixel_sigma_px": opts.get("pixel_sigma_px"), "camera_model": camera_model}
    from fgcal.vision.boards import chooses_features

    if chooses_features(ds.target):
        result, info, p = solve_hand_eye_features(ds, method, opts, **kw)     # the kinds chosen by CV
    else:
        p, info = hand_eye_problem(ds, **kw)
        result = solve_hand_eye_problem(p, method, opts)
    result.metrics.update(info)
    result.metrics.update(skip_counts(p.image_names, p.skipped, len(ds.samples)))
    result.timings["wall_total"] = time.perf_counter() - t0
    result.note_options(**{"refine": info.get("refine", refine), "split_seed": split_seed, "dataset": str(ds.root),
                           **opts})
    return result
