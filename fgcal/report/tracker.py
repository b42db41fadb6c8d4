"""Laser-tracker (measurement-only) datasets: nominal model vs. staged baseline vs. tracker graph on one split.

::

    from fgcal.report import write_report
    from fgcal.report.tracker import compare_tracker
    comp = compare_tracker(fgcal.load_dataset("datasets/ipa-ur10-b"))   # nominal, staged, graph + learning curve
    write_report(comp, "out/tracker-report")

All three models see the same calibration rows and are scored on the same validation rows (the ``split``
column of samples.csv, or :func:`fgcal.solvers.tracker.split_by_pose` with a seed; repeated measurements of
one configuration stay on one side):

* ``nominal``: the nominal kinematics with only ``T_tracker_base`` and ``T_tool_probe`` fitted
  (:func:`fgcal.solvers.tracker.fit_frames`) — what the robot does without calibration.
* ``staged``: :func:`fgcal.solvers.tracker.solve_staged_tracker` (frames from the nominal fit, then the paper's
  POE identification on base-frame tool poses).
* ``graph``: :func:`fgcal.solvers.tracker.solve_tracker` (twists and both frames jointly).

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
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from fgcal.errors import FgcalError, InputError
from fgcal.io.dataset import Dataset
from fgcal.kinematics.lie import inv_se3, log_so3
from fgcal.metrics import orientation_repeatability_deg, position_repeatability_mm
from fgcal.records.result import CalibrationResult
from fgcal.report.compare import (
    Comparison,
    LearningCurve,
    MethodRun,
    ParameterTable,
    PoseErrors,
    Progress,
    RepeatabilityRow,
    Table,
    learning_curve_sizes,
    report_tables,
)

#: Default learning-curve sizes [calibration configurations], capped at the dataset (plus the full set).
TRACKER_SIZES: tuple[int, ...] = (10, 20, 50, 100, 200, 500)
TRACKER_METHODS: tuple[str, ...] = ("staged", "graph")
REFERENCE = "tracker"
FRAMES = ("T_tracker_base", "T_tool_probe")
_NAME = {"staged": "staged (paper)", "graph": "joint graph", "nominal": "nominal model"}


@dataclass
class TrackerComparison(Comparison):
    """A :class:`Comparison` of a tracker dataset (accuracy reference ``"tracker"``).

    Attributes (besides those of :class:`Comparison`):
        measurement_type: ``"pose"`` or ``"point"``.
        frames: model (``nominal``, ``staged``, ``graph``) -> {``T_tracker_base``, ``T_tool_probe``} (4, 4) [m].
        nominal_wall_s: time of the nominal frame fit [s].
        repeatability: per configuration measured more than once: spread of the tracker-measured probe pose in
            the graph's base frame (eqs. 39, 42–44), independent of any kinematic model.
        cost_labels: method -> what the ``cost`` of its history is (for the convergence plot).
    """

    measurement_type: str = "pose"
    frames: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    nominal_wall_s: float = math.nan
    repeatability: list[RepeatabilityRow] = field(default_factory=list)
    cost_labels: dict[str, str] = field(default_factory=lambda: {
        "staged": "identification: RMS position error² [mm²]", "graph": "tracker graph cost ½Σ‖r/σ‖² [-]"})

    @property
    def accuracy_reference(self) -> str | None:
        """Always ``"tracker"`` when any method was scored on validation rows."""
        return REFERENCE if any(REFERENCE in r.accuracy for r in self.runs.values()) else None

    def to_dict(self) -> dict:
        """summary.json: :meth:`Comparison.to_dict` without reprojection (no images), plus nominal and frames."""
        from fgcal.report.compare import _jsonable

        out = super().to_dict()
        for run in out["runs"].values():
            run.pop("reprojection", None)
        nominal = next((r.accuracy["nominal"] for r in self.runs.values() if "nominal" in r.accuracy), None)
        out.update(kind="tracker", measurement_type=self.measurement_type, nominal={
            "accuracy": nominal, "wall_s": self.nominal_wall_s},
            frames={m: {k: np.asarray(T).tolist() for k, T in f.items()} for m, f in self.frames.items()},
            repeatability=[{"config": x.config, "label": x.label, "n_frames": x.n_frames, "PR_mm": x.position_mm,
                            "OR_abc_deg": list(x.orientation_abc_deg)} for x in self.repeatability])
        return _jsonable(out)


# ---- split and subsets ----------------------------------------------------------------------------------
def tracker_split(ds: Dataset, split_seed: int | None = None, calibration_fraction: float = 0.8) -> np.ndarray:
    """(m,) True for calibration rows: the split column, or a seeded split by configuration (seed 0 if the
    column is empty), exactly as :func:`fgcal.solvers.pipeline.solve_measurements` splits."""
    from fgcal.io.dataset import calibration_rows
    from fgcal.solvers.tracker import split_by_pose

    s = ds.samples
    return calibration_rows(s.split, s.pose_id, split_seed, where=str(ds.root / "samples.csv"),
                            draw=lambda seed: split_by_pose(s.pose_id, calibration_fraction, seed)[0])


def with_split(ds: Dataset, is_calibration: np.ndarray, rows: np.ndarray | None = None) -> Dataset:
    """The dataset restricted to ``rows`` (bool mask, default all) with the split column set explicitly."""
    rows = np.ones(len(ds.samples), bool) if rows is None else np.asarray(rows, bool)
    s = ds.samples.select(rows)
    split = np.where(np.asarray(is_calibration, bool)[rows], "calibration", "validation")
    return replace(ds, samples=replace(s, split=split))


# ---- per-measurement errors ---------------------------------------------------------------------------
def validation_errors(robot: Any, T_tracker_base: np.ndarray, T_tool_probe: np.ndarray, Q: np.ndarray,
                      measured: np.ndarray, labels: Sequence[str], kind: str = "pose") -> PoseErrors:
    """Errors of the predicted probe poses against the tracker measurements, expressed in the base frame
    (:func:`fgcal.solvers.tracker.prediction_errors`, the one tracker evaluation), as report rows.

    Args:
        robot: the model; T_tracker_base, T_tool_probe: its fitted frames (4, 4) [m].
        Q: (m, n) joint readings [rad]; measured: (m, 4, 4) poses or (m, 3) points in the tracker frame [m].
    Returns:
        :class:`PoseErrors` (reference ``"tracker"``): norms [mm] / [deg] (frame-independent) and signed errors
        along / about the base x, y, z axes; orientation NaN for point measurements.
    """
    from fgcal.solvers.tracker import prediction_errors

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
    if ds.measurement is None or ds.measurement.type != "pose":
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


# ---- solving ------------------------------------------------------------------------------------------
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
    from fgcal.solvers.tracker import TrackerOptions, fit_frames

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
    from fgcal.solvers import parallel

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
        **graph_options: fields of :class:`fgcal.solvers.tracker.TrackerOptions` for the graph.
    Raises:
        InputError: not a measurement dataset, or no calibration rows; SolveError: a main solve failed.
    """
    if ds.measurement is None:
        raise InputError(f"{ds.root}: not a measurement (tracker) dataset; use fgcal.report.compare")
    is_cal = tracker_split(ds, split_seed, calibration_fraction)
    if not is_cal.any():
        raise InputError(f"{ds.root}: no calibration rows")
    split_ds = with_split(ds, is_cal)
    kind = ds.measurement.type
    methods = [m for m in TRACKER_METHODS if m == "graph" or kind == "pose"]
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
    facts = {"setup": "tracker", "robot": ds.robot.name, "measurement": f"{kind} ({ds.measurement.frame})",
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


# ---- tables ---------------------------------------------------------------------------------------------
def _stats_row(name: str, s: dict) -> list[Any]:
    return [name, s["n"], *[s[k] for k in ("position_mean_mm", "position_rms_mm", "position_max_mm",
                                           "orientation_mean_deg", "orientation_rms_deg", "orientation_max_deg")]]


def _axes_row(name: str, s: dict) -> list[Any]:
    return [name, *s["position_mean_abs_xyz_mm"], *s["orientation_mean_abs_xyz_deg"]]


def _percentile_rows(comp: TrackerComparison) -> list[list[Any]]:
    rows = []
    for m, e in error_sets(comp).items():
        for what, v, unit in (("position", e.position_mm, "mm"), ("orientation", e.orientation_deg, "deg")):
            if np.isfinite(v).all():
                rows.append([_NAME.get(m, m), f"{what} [{unit}]", *np.percentile(v, [50, 90, 95, 99]).tolist()])
    return rows


def error_sets(comp: Comparison) -> dict[str, PoseErrors]:
    """method -> its validation errors vs. the tracker, the nominal model last (empty without validation)."""
    out = {m: r.errors[REFERENCE] for m, r in comp.runs.items() if REFERENCE in r.errors}
    nominal = next((r.errors["nominal"] for r in comp.runs.values() if "nominal" in r.errors), None)
    if nominal is not None:
        out["nominal"] = nominal
    return out


def _frame_rows(comp: TrackerComparison) -> list[list[Any]]:
    rows = []
    for m, f in comp.frames.items():
        for name, T in f.items():
            scale = 1e3 if name == "T_tool_probe" else 1.0
            rows.append([_NAME.get(m, m), name, *(scale * np.asarray(T)[:3, 3]).tolist(),
                         *np.degrees(log_so3(np.asarray(T)[:3, :3])).tolist()])
    graph = comp.runs.get("graph")
    if graph is not None and len(graph.result.parameter_sigmas):
        index = {n: k for k, n in enumerate(graph.result.parameter_names)}
        sig = graph.result.parameter_sigmas
        for name in FRAMES:
            scale = 1e3 if name == "T_tool_probe" else 1.0
            t = [scale * sig[index[f"{name}.{c}_m"]] for c in "xyz"]
            r = [math.degrees(sig[index[f"{name}.r{c}_rad"]]) for c in "xyz"]
            rows.append(["joint graph 1σ", name, *t, *r])
    return rows


def tracker_tables(comp: TrackerComparison) -> list[Table]:
    """The report's tables (the generic status, parameter, identifiability and timing tables of
    :func:`fgcal.report.compare.report_tables`, plus the tracker's accuracy, error, frame, learning-curve and
    repeatability tables)."""
    generic = {t.key: t for t in report_tables(replace(comp, learning_curve=None))}
    tables = [replace(generic["overview"]), *[generic[k] for k in ("verdict", "checks", "choices") if k in generic],
              replace(generic["status"], note="Final cost: staged = RMS position error² of the POE identification "
                                              "[mm²]; graph = ½Σ‖r/σ‖² over all whitened tracker residuals [-].")]
    sets = error_sets(comp)
    sums = {m: e.summary() for m, e in sets.items()}
    if sums:
        tables.append(Table("accuracy", "Validation accuracy vs. the laser tracker (eqs. 37–38)",
                            ["model", "measurements", "ΔP mean [mm]", "RMS [mm]", "max [mm]", "ΔR mean [deg]",
                             "RMS [deg]", "max [deg]"], [_stats_row(_NAME.get(m, m), s) for m, s in sums.items()],
                            "Every model with its own frames fitted on the calibration rows; nominal model = nominal "
                            "kinematics, frames fitted only."))
        tables.append(Table("per_axis", "Per-axis validation errors (robot base frame)",
                            ["model", "|x| [mm]", "|y| [mm]", "|z| [mm]", "about x [deg]", "about y [deg]",
                             "about z [deg]"], [_axes_row(_NAME.get(m, m), s) for m, s in sums.items()],
                            "Mean absolute error along / about the x, y, z axes of the robot base frame."))
        tables.append(Table("error_percentiles", "Distribution of the validation errors",
                            ["model", "error", "median", "90th pct", "95th pct", "99th pct"], _percentile_rows(comp)))
    for key in ("parameters", "error_model", "model_parameters", "identifiability"):
        if key in generic:
            tables.append(generic[key])
    tables += [t for k, t in generic.items() if k.startswith("model_selection_")]
    tables.append(Table("frames", "Fitted frames: T_tracker_base [m] and T_tool_probe [mm], rotation vectors [deg]",
                        ["model", "frame", "x", "y", "z", "rx [deg]", "ry [deg]", "rz [deg]"], _frame_rows(comp),
                        "Translation of T_tracker_base in m, of T_tool_probe in mm; rotation vector log(R) in deg. "
                        "Graph 1σ: marginal sigmas in the tangent space (translation along the frame's own axes)."))
    t = generic["timings"]
    keep = [k for k, c in enumerate(t.columns) if c != "wall_total [s]"]   # = the wall column
    rows = [[row[k] for k in keep] for row in t.rows]
    rows.append([_NAME["nominal"], *([math.nan] * (len(keep) - 2)), comp.nominal_wall_s])
    tables.append(replace(t, columns=[t.columns[k] for k in keep], rows=rows,
                          note="Wall time includes scoring on the validation rows; the nominal model is the frame fit "
                               "only."))
    lc = comp.learning_curve
    if lc is not None:
        cols = ["calibration configurations", "measurements"]
        for m in comp.methods:
            cols += [f"{_NAME.get(m, m)} ΔP [mm]", f"{_NAME.get(m, m)} ΔR [deg]", f"{_NAME.get(m, m)} status"]
        rows, reasons = [], {}
        for n in lc.sizes:
            pts = {r["method"]: r for r in lc.rows if r["n_poses"] == n}
            row: list[Any] = [n, next(iter(pts.values()))["n_measurements"]]
            for m in comp.methods:
                r = pts.get(m, {})
                status = r.get("status", "—")
                if status.startswith("failed"):
                    reasons.setdefault(_NAME.get(m, m), status.removeprefix("failed: "))
                    status = "failed"
                row += [r.get("position_mean_mm", math.nan), r.get("orientation_mean_deg", math.nan), status]
            rows.append(row)
        tables.append(Table("learning_curve", "Learning curve (validation vs. the laser tracker)", cols, rows,
                            "Nested subsets of the calibration configurations in a seeded random order; every point "
                            "uses the same validation rows." + "".join(f" {m} failed: {why}."
                                                                       for m, why in reasons.items())))
    if comp.repeatability:
        rows = [[x.config, x.label, x.n_frames, x.position_mm, *[f"±{v:.4g}" for v in x.orientation_abc_deg]]
                for x in comp.repeatability]
        pr = np.array([x.position_mm for x in comp.repeatability])
        orr = np.array([x.orientation_abc_deg for x in comp.repeatability]).mean(axis=0)
        rows.append(["mean", "—", int(sum(x.n_frames for x in comp.repeatability)), float(pr.mean()),
                     *[f"±{v:.4g}" for v in orr]])
        tables.append(Table("repeatability", "Repeatability measured by the tracker (Table 2 layout)",
                            ["configuration (pose_id)", "first row", "measurements", "PR [mm]", "OR_a [deg]",
                             "OR_b [deg]", "OR_c [deg]"], rows,
                            "Eq. 39 (PR) and eqs. 42–44 (OR about the base x, y, z axes) over the repeated "
                            "measurements of each configuration, tracker poses in the graph's base frame."))
    return tables


#: The tracker report's sections (same item syntax as :data:`fgcal.report.compare.SECTIONS`).
TRACKER_SECTIONS: list[tuple[str, list[str]]] = [
    ("Verdict", ["table:verdict", "table:checks", "table:choices"]),
    ("Summary", ["table:status", "table:accuracy", "figure:accuracy"]),
    ("Learning curve", ["figure:learning_curve", "figure:learning_curve_axes", "table:learning_curve"]),
    ("Per-axis errors", ["table:per_axis", "figure:per_axis"]),
    ("Error distribution", ["figure:error_histogram", "table:error_percentiles"]),
    ("Estimated parameters", ["figure:parameters", "table:parameters", "table:frames"]),
    ("Kinematic error model", ["table:error_model", "table:model_parameters", "tables:model_selection_"]),
    ("Identifiability and correlation", ["table:identifiability", "figure:singular_values", "figure:correlation"]),
    ("Convergence and run times", ["figure:convergence", "table:timings", "figure:timings"]),
    ("Repeatability", ["table:repeatability"]),
    ("Dataset", ["table:overview"]),
]


def error_histogram_bins(values: Sequence[np.ndarray], n_bins: int = 40) -> np.ndarray:
    """Common bin edges from 0 to the largest 99.5th percentile of the value sets (last bin: clipped outliers)."""
    hi = max(float(np.percentile(v, 99.5)) for v in values)
    return np.linspace(0.0, max(hi, 1e-9), n_bins + 1)


def tracker_figure_data(comp: TrackerComparison) -> dict[str, tuple[list[str], list[list[Any]]]]:
    """Numbers behind the error histograms: (header, rows) of ``data/error_histogram.csv``."""
    rows = []
    sets = error_sets(comp)
    for what, attr, unit in (("position", "position_mm", "mm"), ("orientation", "orientation_deg", "deg")):
        vals = {m: getattr(e, attr) for m, e in sets.items() if np.isfinite(getattr(e, attr)).all()}
        if not vals:
            continue
        bins = error_histogram_bins(list(vals.values()))
        for m, v in vals.items():
            counts, _ = np.histogram(np.clip(v, 0, bins[-1]), bins)
            rows += [[m, what, unit, float(bins[k]), float(bins[k + 1]), int(c)] for k, c in enumerate(counts)]
    return {"error_histogram": (["model", "error", "unit", "bin_low", "bin_high", "measurements"], rows)} if rows \
        else {}


__all__ = ["TRACKER_SECTIONS", "TRACKER_SIZES", "TrackerComparison", "compare_tracker", "error_histogram_bins",
           "error_sets", "tracker_figure_data",
           "tracker_learning_curve", "tracker_repeatability", "tracker_split", "tracker_tables", "validation_errors",
           "with_split"]
