"""Laser-tracker (measurement-only) datasets: nominal model vs. staged baseline vs. tracker graph on one split.

::

    from fgcal.experiments import compare_tracker
    from fgcal.report import write_report
    comp = compare_tracker(fgcal.load_dataset("datasets/ipa-ur10-b"))   # nominal, staged, graph + learning curve
    write_report(comp, "out/tracker-report")

All three models see the same calibration rows and are scored on the same validation rows (the ``split``
column of samples.csv, or :func:`fgcal.solvers.tracker.tracker.split_by_pose` with a seed; repeated measurements of
one configuration stay on one side):

* ``nominal``: the nominal kinematics with only ``T_tracker_base`` and ``T_tool_probe`` fitted
  (:func:`fgcal.solvers.tracker.tracker.fit_frames`) — what the robot does without calibration.
* ``staged``: :func:`fgcal.solvers.tracker.tracker.solve_staged_tracker` (frames from the nominal fit, then the paper's
  POE identification on base-frame tool poses).
* ``graph``: :func:`fgcal.solvers.tracker.tracker.solve_tracker` (twists and both frames jointly).

Validation error (reference ``"tracker"``): the probe pose each model predicts from the joint readings
through its own fitted frames against the tracker measurement, eqs. 37–38 (the numbers equal
``result.metrics["validation"]`` of :func:`fgcal.solvers.pipeline.solve_measurements`). Per-axis errors are
expressed in the robot **base frame** of each model (the tracker-frame error rotated by ``T_tracker_base⁻¹``).

Units: positions in mm, angles in deg, times in s; twists ω unitless, v in m.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from fgcal.errors import FgcalError, InputError
from fgcal.experiments.compare import Progress, learning_curve_sizes
from fgcal.io.dataset import Dataset, Kind
from fgcal.kinematics.lie import inv_se3
from fgcal.kinematics.setup import MeasurementType
from fgcal.metrics import orientation_repeatability_deg, position_repeatability_mm
from fgcal.records.comparison import (
    FRAMES,
    REFERENCE,
    LearningCurve,
    MethodRun,
    ParameterTable,
    PoseErrors,
    RepeatabilityRow,
    TrackerComparison,
)
from fgcal.records.result import CalibrationResult

#: Default learning-curve sizes [calibration configurations], capped at the dataset (plus the full set).
TRACKER_SIZES: tuple[int, ...] = (10, 20, 50, 100, 200, 500)


TRACKER_METHODS: tuple[str, ...] = ("staged", "graph")






def tracker_split(ds: Dataset, split_seed: int | None = None, calibration_fraction: float = 0.8) -> np.ndarray:
    """(m,) True for calibration rows: the split column, or a seeded split by configuration (seed 0 if the
    column is empty), exactly as :func:`fgcal.solvers.pipeline.solve_measurements` splits."""
    from fgcal.io.dataset import calibration_rows
    from fgcal.solvers.tracker.tracker import split_by_pose

    s = ds.samples
    return calibration_rows(s.split, s.pose_id, split_seed, where=str(ds.root / "samples.csv"),
                            draw=lambda seed: split_by_pose(s.pose_id, calibration_fraction, seed)[0])


def with_split(ds: Dataset, is_calibration: np.ndarray, rows: np.ndarray | None = None) -> Dataset:
    """The dataset restricted to ``rows`` (bool mask, default all) with the split column set explicitly."""
    rows = np.ones(len(ds.samples), bool) if rows is None else np.asarray(rows, bool)
    s = ds.samples.select(rows)
    split = np.where(np.asarray(is_calibration, bool)[rows], "calibration", "validation")
    return replace(ds, samples=replace(s, split=split))


def validation_errors(robot: Any, T_tracker_base: np.ndarray, T_tool_probe: np.ndarray, Q: np.ndarray,
                      measured: np.ndarray, labels: Sequence[str], kind: MeasurementType = MeasurementType.POSE
                      ) -> PoseErrors:
    """Errors of the predicted probe poses against the tracker measurements, expressed in the base frame
    (:func:`fgcal.solvers.tracker.tracker.prediction_errors`, the one tracker evaluation), as report rows.

    Args:
        robot: the model; T_tracker_base, T_tool_probe: its fitted frames (4, 4) [m].
        Q: (m, n) joint readings [rad]; measured: (m, 4, 4) poses or (m, 3) points in the tracker frame [m].
    Returns:
        :class:`PoseErrors` (reference ``"tracker"``): norms [mm] / [deg] (frame-independent) and signed errors
        along / about the base x, y, z axes; orientation NaN for point measurements.
    """
    from fgcal.solvers.tracker.tracker import prediction_errors

    e = prediction_errors(robot, T_tracker_base, T_tool_probe, Q, measured, kind)
    return PoseErrors(REFERENCE, [str(x) for x in labels], e.position_mm, e.orientation_deg, e.position_xyz_mm,
                      e.orientation_xyz_deg)


def _parameters(result: CalibrationResult, nominal: Any) -> ParameterTable:
    """Twist table of one tracker result (1σ from the result where it has them, else NaN)."""
    comps = ("wx", "wy", "wz", "vx", "vy", "vz")
    names = [f"{j}.{c}" for j in nominal.joint_names for c in comps]
    index = {n: k for k, n in enumerate(result.parameter_names)}
    sig = np.array([result.parameter_sigmas[index[n]] if n in index and index[n] < len(result.parameter_sigmas)
                    else np.nan for n in names], float)
    return ParameterTable(names, nominal.twists.ravel(), result.robot.twists.ravel(), sig, None, False)


def tracker_repeatability(ds: Dataset, T_tracker_base: np.ndarray) -> list[RepeatabilityRow]:
    """Repeatability of every configuration measured at least twice (eqs. 39, 42–44; Table 2 layout).

    The tracker-measured probe poses are moved into the base frame by ``T_tracker_base`` (orientation spread
    about the base axes); no kinematic model is involved.
    """
    s = ds.samples
    if ds.kind is not Kind.TRACKER or ds.measurement.type is not MeasurementType.POSE:
        return []
    rows = []
    ids, counts = np.unique(s.pose_id, return_counts=True)
    B = inv_se3(T_tracker_base)
    for pid in ids[counts >= 2]:
        k = np.nonzero(s.pose_id == pid)[0]
        T = B @ s.measured[k]
        o = orientation_repeatability_deg(T)
        rows.append(RepeatabilityRow(int(pid), f"line {int(s.line[k[0]])}" if len(s.line) else str(k[0]), len(k),
                                     position_repeatability_mm(T[:, :3, 3]), (float(o[0]), float(o[1]), float(o[2]))))
    return rows


def _solve(ds: Dataset, method: str, graph_options: dict, frames: tuple[np.ndarray, np.ndarray] | None = None
           ) -> CalibrationResult:
    """:func:`~fgcal.solvers.pipeline.solve_measurements` on the split of ``ds``; ``frames`` (the nominal fit
    of the same rows) start both frames there, which is where either method's own first step ends up anyway
    (the graph's initial frame fit is exactly that fit), so it is only not repeated."""
    from fgcal.solvers.pipeline import solve_measurements

    if frames is not None:
        ds = replace(ds, initial={**ds.initial, "T_tracker_base": frames[0], "T_tool_probe": frames[1]})
    return solve_measurements(ds, method, **(graph_options if method == "graph" else {}))


def _fit_nominal(ds: Dataset, sigma_xyz: float, sigma_rot: float) -> tuple[np.ndarray, np.ndarray]:
    """Frames of the nominal model fitted on the calibration rows of ``ds`` (split column set) [m]."""
    from fgcal.solvers.tracker.tracker import TrackerOptions, fit_frames

    cal = ds.samples.split == "calibration"
    opts = TrackerOptions()
    ff = fit_frames(ds.robot, ds.samples.joints[cal], ds.samples.measured[cal], ds.measurement.type, sigma_xyz,
                    sigma_rot, ds.initial.get("T_tracker_base"), ds.initial.get("T_tool_probe"), loss=opts.loss,
                    loss_k=opts.loss_k)
    return ff.T_tracker_base, ff.T_tool_probe


def _errors_on(ds: Dataset, robot: Any, Xb: np.ndarray, Xt: np.ndarray) -> PoseErrors:
    s = ds.samples
    val = s.split == "validation"
    labels = [f"line {int(x)}" for x in s.line[val]] if len(s.line) else [str(k) for k in np.nonzero(val)[0]]
    return validation_errors(robot, Xb, Xt, s.joints[val], s.measured[val], labels, ds.measurement.type)


def _sigmas(result: CalibrationResult) -> tuple[float, float]:
    """The whitening sigmas [m], [rad] the solver used (so the nominal fit uses the same ones)."""
    return float(result.options["sigma_xyz"]), float(result.options["sigma_rot"])


def tracker_learning_curve(ds: Dataset, is_calibration: np.ndarray, sizes: Sequence[int] | None = TRACKER_SIZES,
                           methods: Sequence[str] = TRACKER_METHODS, seed: int = 0,
                           progress: Progress | None = None, sigmas: tuple[float, float] | None = None,
                           full: dict[str, MethodRun] | None = None) -> LearningCurve:
    """Each method calibrated on nested seeded subsets of the calibration configurations, scored on the same
    validation rows.

    Args:
        is_calibration: (m,) calibration rows (the rest is the fixed validation set).
        sizes: numbers of calibration configurations (pose_id), capped, plus the full set.
        seed: seed of the order in which configurations enter the subsets.
        sigmas: whitening sigmas [m], [rad] of the nominal frame fit that starts each subset's solves (default:
            no shared start); full: the main runs on all calibration rows, reused for the full-set point.
    Returns:
        :class:`LearningCurve` with reference ``"tracker"``; ``n_poses`` counts configurations, rows also hold
        ``n_measurements``. The graph points skip the covariance.
    """
    from fgcal.solvers.core import parallel

    s = ds.samples
    cal_ids = np.unique(s.pose_id[is_calibration])
    order = np.random.default_rng(seed).permutation(cal_ids)
    ns = learning_curve_sizes(len(cal_ids), TRACKER_SIZES if sizes is None else sizes)
    todo = [n for n in ns if not (full and n == len(cal_ids))]            # the full set: from the main runs
    points = dict(zip(todo, parallel.run_tasks(
        _tracker_point, todo, [f"learning curve n={n}" for n in todo],
        shared=(ds, is_calibration, order, tuple(methods), sigmas, None), stage="learning curve",
        progress=progress), strict=True))
    if len(todo) < len(ns):
        reuse = {m: full[m] for m in methods if m in full}
        points[len(cal_ids)] = _tracker_point(ds, is_calibration, order, tuple(methods), sigmas, reuse, len(cal_ids))
    rows = [r for n in ns for r in points[n]]
    return LearningCurve(REFERENCE, ns, rows, [int(x) for x in order])


def _tracker_point(ds: Dataset, is_calibration: np.ndarray, order: np.ndarray, methods: tuple[str, ...],
                   sigmas: tuple[float, float] | None, reuse: dict[str, MethodRun] | None, n: int) -> list[dict]:
    """One learning-curve point (a task): every method on the first ``n`` configurations of ``order``. ``reuse``
    (the full set's point): the main runs' results to take instead of solving, and no shared nominal start."""
    s = ds.samples
    keep = ~is_calibration | (is_calibration & np.isin(s.pose_id, order[:n]))
    sub = with_split(ds, is_calibration, keep)
    frames = None
    if sigmas is not None and reuse is None:
        try:
            frames = _fit_nominal(sub, *sigmas)
        except FgcalError:
            frames = None          # each method then reports its own failure
    rows: list[dict] = []
    for m in methods:
        row: dict[str, Any] = {"method": m, "n_poses": int(n), "n_measurements": int((keep & is_calibration).sum())}
        t0 = time.perf_counter()
        try:
            if reuse is not None and m in reuse:
                res, t0 = reuse[m].result, t0 - reuse[m].wall_s
            else:
                res = _solve(sub, m, {"compute_covariance": False}, frames)
        except FgcalError as exc:
            row.update(status=f"failed: {exc}", converged=False, solve_s=math.nan)
        else:
            err = _errors_on(sub, res.robot, res.transforms["T_tracker_base"], res.transforms["T_tool_probe"])
            row.update(status=res.status, converged=bool(res.converged), solve_s=time.perf_counter() - t0,
                       **err.summary())
        rows.append(row)
    return rows


def compare_tracker(ds: Dataset, *, split_seed: int | None = None, calibration_fraction: float = 0.8,
                    learning_curve_sizes: Sequence[int] | None = TRACKER_SIZES, seed: int = 0,
                    progress: Progress | None = None, title: str | None = None, info: dict | None = None,
                    **graph_options: Any) -> TrackerComparison:
    """Nominal model, staged baseline and tracker graph on one split of a measurement dataset.

    Args:
        ds: a dataset with ``measurement:`` (laser tracker).
        split_seed: re-split by configuration at random with this seed (default: the split column, or seed 0
            when it is empty); calibration_fraction: share of configurations used for calibration then.
        learning_curve_sizes: calibration-set sizes in configurations (None: no learning curve).
        seed: order in which configurations enter the learning-curve subsets.
        progress: ``f(stage, done, total)``; title, info: report title and extra facts.
        **graph_options: fields of :class:`fgcal.solvers.tracker.tracker.TrackerOptions` for the graph.
    Raises:
        InputError: not a measurement dataset, or no calibration rows; SolveError: a main solve failed.
    """
    if ds.kind is not Kind.TRACKER:
        raise InputError(f"{ds.root}: not a measurement (tracker) dataset; use fgcal.experiments.compare")
    is_cal = tracker_split(ds, split_seed, calibration_fraction)
    if not is_cal.any():
        raise InputError(f"{ds.root}: no calibration rows")
    split_ds = with_split(ds, is_cal)
    kind = ds.measurement.type
    methods = [m for m in TRACKER_METHODS if m == "graph" or kind is MeasurementType.POSE]
    notes: list[str] = []
    if "staged" not in methods:
        notes.append("Point measurements: the staged baseline needs 6-D poses (the paper's LSQ) and is skipped; "
                     "orientation errors are not observed.")
    runs: dict[str, MethodRun] = {}
    nominal_wall = math.nan
    Xb0 = Xt0 = None
    for m in ("graph", "staged"):        # the graph first: its sigmas serve the nominal fit that starts staged
        if m not in methods:
            continue
        if progress is not None:
            progress(f"solve {m}", 0, 1)
        t0 = time.perf_counter()
        res = _solve(split_ds, m, graph_options, None if Xb0 is None else (Xb0, Xt0))
        if m == "staged" and {"frames", "total"} <= set(res.timings):   # the identification has no stage of its own
            res.timings["identify"] = res.timings["total"] - res.timings["frames"]
        runs[m] = MethodRun(m, res, time.perf_counter() - t0, parameters=_parameters(res, ds.robot))
        if progress is not None:
            progress(f"solve {m}", 1, 1)
        if m == "graph":
            t0 = time.perf_counter()
            Xb0, Xt0 = _fit_nominal(split_ds, *_sigmas(res))
            nominal_wall = time.perf_counter() - t0
    runs = {m: runs[m] for m in methods}
    frames = {"nominal": {"T_tracker_base": Xb0, "T_tool_probe": Xt0}}
    has_val = bool((~is_cal).any())
    nominal = _errors_on(split_ds, ds.robot, Xb0, Xt0) if has_val else None
    for m, run in runs.items():
        Xb, Xt = (run.result.transforms[k] for k in FRAMES)
        frames[m] = {"T_tracker_base": Xb, "T_tool_probe": Xt}
        if nominal is not None:
            run.errors = {REFERENCE: _errors_on(split_ds, run.result.robot, Xb, Xt), "nominal": nominal}
            run.accuracy = {k: v.summary() for k, v in run.errors.items()}
    s = ds.samples
    n_cfg = len(np.unique(s.pose_id))
    facts = {"setup": "tracker", "robot": ds.robot.name, "measurement": f"{kind.value} ({ds.measurement.frame})",
             "n_measurements": len(s), "n_configurations": n_cfg,
             "n_calibration_measurements": int(is_cal.sum()), "n_validation_measurements": int((~is_cal).sum()),
             "n_calibration_configurations": len(np.unique(s.pose_id[is_cal])),
             "n_validation_configurations": len(np.unique(s.pose_id[~is_cal])),
             "max_measurements_per_configuration": int(np.unique(s.pose_id, return_counts=True)[1].max()),
             "split": ("samples.csv" if split_seed is None and not np.all(s.split == "") else
                       f"random by configuration, seed {0 if split_seed is None else split_seed}, "
                       f"{calibration_fraction:.0%} calibration"),
             "whitening_sigma_xyz_m": _sigmas(runs["graph"].result)[0],
             "whitening_sigma_rot_rad": _sigmas(runs["graph"].result)[1],
             "per_axis_frame": "robot base frame (each model's own T_tracker_base)",
             "learning_curve_seed": seed, **(info or {})}
    notes += [
        "Validation error: the probe pose each model predicts from the joint readings, through its own "
        "T_tracker_base and T_tool_probe fitted on the calibration rows, against the tracker measurement of the "
        "validation rows (eqs. 37–38). Per-axis errors are along / about the axes of the robot base frame.",
        "Nominal model: the nominal kinematics with only the two frames fitted (what the robot does uncalibrated).",
        "The graph starts from the nominal frame fit, not from the staged result; the staged identification also "
        "re-estimates the home pose, so its twists absorb part of what the graph puts into T_tool_probe.",
    ]
    if not has_val:
        notes.append("No validation rows: accuracy on held-out measurements is not available.")
    lc = None
    if learning_curve_sizes is not None and has_val:
        lc = tracker_learning_curve(ds, is_cal, learning_curve_sizes, methods, seed, progress,
                                    _sigmas(runs["graph"].result), runs)
    rep = tracker_repeatability(ds, frames["graph"]["T_tracker_base"])
    return TrackerComparison(title or f"fgcal compare: {ds.root.name}", methods, runs, lc, facts, notes,
                             measurement_type=kind, frames=frames, nominal_wall_s=nominal_wall, repeatability=rep)
