"""Hand-eye-only comparison (``fgcal compare`` on a dataset with tool poses and no joints).

On one split (the dataset's ``split`` column or a seeded random one) and the same detections, side by side:

* OpenCV's closed forms: ``calibrateHandEye`` (TSAI, PARK, HORAUD, ANDREFF, DANIILIDIS) and
  ``calibrateRobotWorldHandEye`` (SHAH, LI), each alone and followed by a reprojection refinement of both
  hand-eye transforms with the tool poses fixed at the robot's report
  (:func:`fgcal.solvers.hand_eye.hand_eye_only.refine_reprojection`);
* fgcal's staged (PnP + AX = ZB, refined on pose consistency) and graph (corners + tool-pose variables) with the
  dataset's intrinsics, and the graph with the intrinsics refined next to the OpenCV closed forms + a refinement
  of the hand-eye and the intrinsics (a family of its own). The verdict compares like with like; within 0.1 % is
  a tie. A note says which row `fgcal solve` gives with the same options.
* when the outlier stages of ``fgcal solve`` (its default) leave images or corners out, that result too, as
  "fgcal graph, outlier stages" outside the verdict (every other row uses the same images).

Every row is scored the same way on the calibration and on the held-out validation images: reprojection through
the reported tool poses [px] and consistency of the camera-implied tool pose with the reported one [mm, deg].
The report folder has report.md, report.html (self-contained), data/hand_eye_methods.csv, summary.json and
results/<staged|graph|graph_outlier_stages>/.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from fgcal.errors import SolveError
from fgcal.records.comparison import HandEyeComparison, HandEyeRow
from fgcal.records.result import CalibrationResult
from fgcal.solvers.core.handeye import OPENCV_METHODS, opencv_hand_eye
from fgcal.solvers.hand_eye.hand_eye_frames import consistency
from fgcal.solvers.hand_eye.hand_eye_only import (
    GraphSettings,
    HandEyeProblem,
    check_hand_eye_options,
    hand_eye_intrinsics_sigmas,
    hand_eye_problem,
    intrinsics_cv,
    refine_reprojection,
    reprojection,
    solve_hand_eye_problem,
    solve_hand_eye_staged,
    validation_metrics,
)


def _score(p: HandEyeProblem, T_ct_cal: np.ndarray, used: np.ndarray, X_b: np.ndarray, X_t: np.ndarray,
           camera=None) -> tuple[dict, dict]:
    """(calibration scores, validation scores) of one hand-eye pair."""
    dp, dr = consistency(p.setup, p.T_base_tool[used], T_ct_cal, X_b, X_t)
    cal = {"reprojection_rms_px": reprojection(p, X_b, X_t, used, camera).rms(), "position_mean_mm": float(dp.mean()),
           "orientation_mean_deg": float(dr.mean())}
    return cal, validation_metrics(p, X_b, X_t, camera)


def _opencv_rows(p: HandEyeProblem, T_ct: np.ndarray, used: np.ndarray,
                 intrinsics_sigmas: np.ndarray | None = None) -> list[HandEyeRow]:
    """Each OpenCV closed form alone and + the reprojection refinement; with ``intrinsics_sigmas`` also + the
    refinement of both transforms and the intrinsics (the family the graph with intrinsics refined is
    compared with)."""
    s = p.setup
    rows = []
    for method in OPENCV_METHODS:
        t0 = time.perf_counter()
        try:
            X_b, X_t = opencv_hand_eye(s, p.T_base_tool[used], T_ct, method)
        except (SolveError, ValueError) as exc:
            rows.append(HandEyeRow(method, "OpenCV closed form", status=f"failed: {exc}"))
            continue
        t1 = time.perf_counter()
        rows.append(HandEyeRow(method, "OpenCV closed form", s.named(X_b, X_t), *_score(p, T_ct, used, X_b, X_t),
                               seconds=t1 - t0))
        R_b, R_t, info = refine_reprojection(p, X_b, X_t)
        rows.append(HandEyeRow(f"{method} + reprojection", "OpenCV + refinement", s.named(R_b, R_t),
                               *_score(p, T_ct, used, R_b, R_t), seconds=time.perf_counter() - t0,
                               status="ok" if info["status"] == "converged" else info["status"]))
        if intrinsics_sigmas is not None:
            t2 = time.perf_counter()
            R_b, R_t, info = refine_reprojection(p, X_b, X_t, intrinsics_sigmas=intrinsics_sigmas)
            rows.append(HandEyeRow(f"{method} + reprojection, intrinsics refined",
                                   "OpenCV + refinement (intrinsics refined)", s.named(R_b, R_t),
                                   *_score(p, T_ct, used, R_b, R_t, info["camera"]),
                                   seconds=time.perf_counter() - t2 + (t1 - t0),
                                   status="ok" if info["status"] == "converged" else info["status"]))
    return rows


def compare_hand_eye(ds: Any, *, workers: int = 1, progress: Callable[[str, int, int], None] | None = None,
                     refine: str = "auto", split_seed: int | None = None, options: dict | None = None,
                     title: str | None = None, camera_model: str | None = None) -> HandEyeComparison:
    """All hand-eye methods on one split of a hand-eye-only dataset (see module docstring).

    ``options``: the hand-eye solve options (:data:`fgcal.solvers.hand_eye.hand_eye_only.HAND_EYE_OPTIONS`; any other
    is an
    InputError). The fgcal rows are :func:`~fgcal.solvers.hand_eye.hand_eye_only.solve_hand_eye_problem` on the same
    images as the OpenCV rows (no outlier stages); when the default outlier stages of ``fgcal solve`` leave
    something out, their result is an extra row ("fgcal graph, outlier stages") outside the verdict. The frame
    check runs first: a dataset whose tool poses look inverted or in millimetres raises
    :class:`~fgcal.errors.SolveError`.
    """
    opts = check_hand_eye_options(dict(options or {}))
    p, info = hand_eye_problem(ds, workers=workers, progress=progress, refine=refine, split_seed=split_seed,
                               pixel_sigma_px=opts.get("pixel_sigma_px"), camera_model=camera_model)
    info = {"dataset": str(ds.root), "n_calibration": int(p.is_calibration.sum()),
            "n_validation": int((~p.is_calibration).sum()),
            **{k: v for k, v in info.items() if isinstance(v, int | float | str)}}
    t0 = time.perf_counter()
    st = solve_hand_eye_staged(p, str(opts.get("handeye_method", "shah")), bool(opts.get("check_frames", True)))
    staged, T_ct, used = st.result, st.T_cam_target, st.used
    t1 = time.perf_counter()
    same_images = {**opts, "outliers": None}
    graph = solve_hand_eye_problem(p, "graph", {**same_images, "estimate_intrinsics": False})
    t2 = time.perf_counter()
    refined = solve_hand_eye_problem(p, "graph", {**same_images, "estimate_intrinsics": True})
    t3 = time.perf_counter()
    # both families, each compared like for like: the dataset's intrinsics, and intrinsics refined by every method
    rows = _opencv_rows(p, T_ct, used, hand_eye_intrinsics_sigmas(p, True, opts.get("intrinsics_prior_sigmas")))
    s = p.setup
    rows += [_fgcal_row(p, T_ct, used, "fgcal staged", "fgcal", staged, t1 - t0),
             _fgcal_row(p, T_ct, used, "fgcal graph", "fgcal", graph, t2 - t1),
             _fgcal_row(p, T_ct, used, "fgcal graph, intrinsics refined", "fgcal (intrinsics refined)", refined,
                        t3 - t2)]
    refines = hand_eye_intrinsics_sigmas(p, opts.get("estimate_intrinsics"), None) is not None
    choice = None
    if opts.get("estimate_intrinsics") is None and p.camera_sigma is None:   # the default decides by CV
        choice, _ = intrinsics_cv(p, GraphSettings(handeye_method=str(opts.get("handeye_method", "shah"))),
                                  graph.options.get("tool_sigma_m"), graph.options.get("tool_sigma_rad"),
                                  graph.converged)
        refines = choice.chosen == "refined intrinsics"
    default, default_row = (refined, "fgcal graph, intrinsics refined") if refines else (graph, "fgcal graph")
    notes = list(dict.fromkeys([*staged.warnings, *default.warnings]))
    notes.append(_tool_prior_note(default))
    results = {"staged": staged, "graph": default}
    solve_row = default_row
    if opts.get("outliers", True):
        t4 = time.perf_counter()
        robust = solve_hand_eye_problem(p, "graph", opts)
        out = robust.metrics.get("outliers", {})
        left_out = [f"{n}: {why}" for n, why in robust.skipped if "left out" in why]
        if left_out:
            rows.append(_fgcal_row(p, T_ct, used, "fgcal graph, outlier stages", "fgcal (outlier stages)", robust,
                                   time.perf_counter() - t4))
            results["graph_outlier_stages"] = robust
            solve_row = "fgcal graph, outlier stages"
            notes.append("the outlier stages of `fgcal solve` (its default) left out " + "; ".join(left_out)
                         + " — row 'fgcal graph, outlier stages', outside the verdict (the other rows use every "
                         "image)")
        else:
            notes.append("the outlier stages of `fgcal solve` (its default) left nothing out"
                         + (f" ({out['images_kept_after_cv']} image rejection(s) undone by cross-validation)"
                            if out.get("images_kept_after_cv") else "") + f": it returns the '{default_row}' row")
    why_refined = ("cross-validation on the calibration images chose to refine the declared camera ("
                   + choice.line() + ")" if choice is not None else
                   "it refines the intrinsics: fgcal calibrated them or estimate_intrinsics was asked")
    why_kept = ("cross-validation kept the declared camera (" + choice.line() + ")" if choice is not None else
                "the dataset's intrinsics are kept")
    notes.append(f"`fgcal solve` with these options gives the '{solve_row}' row (" +
                 (why_refined if refines else why_kept) + f"); results/graph/ holds the '{default_row}' row"
                 + (", results/graph_outlier_stages/ the outlier-stage one" if solve_row != default_row else ""))
    for name, why in p.skipped:
        notes.append(f"skipped {name}: {why}")
    return HandEyeComparison(title or f"fgcal compare (hand-eye only): {ds.root.name}", s, rows, results, info,
                             notes)


def _fgcal_row(p: HandEyeProblem, T_ct: np.ndarray, used: np.ndarray, name: str, family: str,
               res: CalibrationResult, seconds: float) -> HandEyeRow:
    s = p.setup
    cal, val = _score(p, T_ct, used, res.transforms[s.base_side], res.transforms[s.tool_side], res.camera)
    return HandEyeRow(name, family, dict(res.transforms), cal, val, seconds, "ok" if res.converged else res.status)


def _tool_prior_note(graph: CalibrationResult) -> str:
    """Which tool-pose prior the fgcal graph used, in words."""
    o, cv = graph.options, graph.tool_pose_prior_cv
    sig = o.get("tool_sigma_m")
    if graph.noise_estimation is not None:
        return (f"fgcal graph: tool-pose sigmas estimated from the residuals (estimate_noise): {sig:g} m / "
                f"{o.get('tool_sigma_rad'):g} rad")
    what = ("held at the robot's report (sigma 0)" if sig == 0 else
            f"prior sigma {sig:g} m / {o.get('tool_sigma_rad'):g} rad")
    if cv:
        return (f"fgcal graph: tool poses {what}, chosen by {cv.k}-fold cross-validation on the calibration "
                f"images (best mean {min(cv.mean_px):.3f} px at sigma {cv.best:g}; rule: the strongest "
                "prior within one paired standard error)")
    return f"fgcal graph: tool poses {what}, as declared in dataset.yaml"
