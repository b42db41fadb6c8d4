"""The typed results of a comparison (what :mod:`fgcal.experiments` computes and :mod:`fgcal.report` renders):
per-pose errors, parameter tables, repeatability, learning curves, one method's run, the camera
:class:`Comparison`, the :class:`TrackerComparison` and the hand-eye-only :class:`HandEyeComparison`, and the
report's :class:`Table` (raw cell values).

Units: positions in mm, angles in deg, reprojection in px, times in s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fgcal.kinematics.setup import MeasurementType, Setup, get_setup
from fgcal.metrics import (
    orientation_errors_deg,
    per_axis_orientation_errors_deg,
    per_axis_position_errors_mm,
    position_errors_mm,
)
from fgcal.records.digest import NextSteps, next_steps
from fgcal.records.result import CalibrationResult, plain


@dataclass(frozen=True)
class PoseErrors:
    """Errors of predicted tool poses against a reference, one row per validation pose.

    Attributes:
        reference: ``"truth"`` or ``"camera"`` (see module docstring).
        labels: (m,) configuration index (truth) or image name (camera) of each row.
        position_mm: (m,) ‖P_ref - P_pred‖ [mm]; orientation_deg: (m,) ‖log(R_ref⁻¹ R_pred)‖ [deg].
        position_xyz_mm: (m, 3) signed error along the base x, y, z axes [mm] (Fig. 16).
        orientation_xyz_deg: (m, 3) error rotation about the base x, y, z axes [deg] (Fig. 17).
    """

    reference: str
    labels: list[str]
    position_mm: np.ndarray
    orientation_deg: np.ndarray
    position_xyz_mm: np.ndarray
    orientation_xyz_deg: np.ndarray

    @classmethod
    def between(cls, reference: str, labels: Sequence[str], T_ref: np.ndarray, T_pred: np.ndarray) -> PoseErrors:
        """Errors of (m, 4, 4) predicted poses against (m, 4, 4) reference poses [m]."""
        return cls(reference, [str(x) for x in labels], position_errors_mm(T_ref, T_pred),
                   orientation_errors_deg(T_ref, T_pred), per_axis_position_errors_mm(T_ref, T_pred),
                   per_axis_orientation_errors_deg(T_ref, T_pred))

    def summary(self) -> dict:
        """n, mean / RMS / max of position [mm] and orientation [deg], mean |error| per axis."""
        p, r = self.position_mm, self.orientation_deg
        return {"n": len(p), "position_mean_mm": float(p.mean()), "position_rms_mm": float(np.sqrt(np.mean(p**2))),
                "position_max_mm": float(p.max()), "orientation_mean_deg": float(r.mean()),
                "orientation_rms_deg": float(np.sqrt(np.mean(r**2))), "orientation_max_deg": float(r.max()),
                "position_mean_abs_xyz_mm": np.abs(self.position_xyz_mm).mean(axis=0).tolist(),
                "orientation_mean_abs_xyz_deg": np.abs(self.orientation_xyz_deg).mean(axis=0).tolist()}



@dataclass(frozen=True)
class ParameterTable:
    """Joint twists of one method next to the nominal and (if known) true twists.

    With truth the estimate is moved into the true base frame (twist' = Ad(G) · twist with the registration G
    of :func:`registration_to_truth`), because twists are only defined up to the base gauge; the 1-sigma
    values are those of the unregistered estimate (G is within mm / mrad of identity).

    Attributes:
        names: (p,) ``"<joint>.<wx|wy|wz|vx|vy|vz>"``; ω components unitless, v components [m].
        nominal, estimate, sigma, truth: (p,) values (sigma NaN where the method gives none; truth None).
        registered: True when ``estimate`` was registered to the true base frame.
    """

    names: list[str]
    nominal: np.ndarray
    estimate: np.ndarray
    sigma: np.ndarray
    truth: np.ndarray | None
    registered: bool



@dataclass(frozen=True)
class RepeatabilityRow:
    """Repeatability of one configuration measured by the camera (eqs. 39, 42–44; the paper's Table 2).

    Attributes:
        config: configuration index; label: its first image's name; n_frames: images used.
        position_mm: PR [mm]; orientation_abc_deg: (3,) ±OR_a, OR_b, OR_c about base x, y, z [deg].
    """

    config: int
    label: str
    n_frames: int
    position_mm: float
    orientation_abc_deg: tuple[float, float, float]



@dataclass(frozen=True)
class LearningCurve:
    """Validation accuracy of each method calibrated on growing nested subsets of the calibration poses.

    Attributes:
        reference: ``"truth"`` or ``"camera"``; sizes: numbers of calibration configurations used.
        rows: one dict per (method, size): ``method``, ``n_poses``, ``status``, ``converged``, ``solve_s``,
            the :meth:`PoseErrors.summary` keys (NaN when the solve failed), ``validation_reprojection_rms_px``.
        order: the seeded order of calibration configurations; the first n are the subset of size n.
    """

    reference: str
    sizes: list[int]
    rows: list[dict]
    order: list[int]

    def series(self, method: str, key: str, axis: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(sizes, values) of one method and one summary key (``axis`` picks x / y / z of a per-axis key)."""
        xs, ys = [], []
        for r in self.rows:
            if r["method"] != method:
                continue
            v = r.get(key, float("nan"))
            v = v[axis] if axis is not None and isinstance(v, list | tuple) else v
            xs.append(r["n_poses"])
            ys.append(float(v) if v is not None else float("nan"))
        return np.array(xs, int), np.array(ys, float)



@dataclass
class MethodRun:
    """One method's full solve and everything the report derives from it.

    Attributes:
        method: ``"staged"`` / ``"graph"``; result: the scored :class:`CalibrationResult`; wall_s: wall time [s]
            including the staged initialisation of the graph.
        accuracy: reference (``"truth"``, ``"camera"``, ``"nominal"`` = nominal model vs truth) -> summary dict
            (:meth:`PoseErrors.summary` keys); errors: the same references -> per-pose :class:`PoseErrors`
            (empty for a loaded result).
        parameters: twist table (or None); repeatability: Table 2 rows (empty without repeated frames).
    """

    method: str
    result: CalibrationResult
    wall_s: float = math.nan
    accuracy: dict[str, dict] = field(default_factory=dict)
    errors: dict[str, PoseErrors] = field(default_factory=dict)
    parameters: ParameterTable | None = None
    repeatability: list[RepeatabilityRow] = field(default_factory=list)



@dataclass
class Comparison:
    """Everything a comparison report shows (see :func:`compare`).

    Attributes:
        title: report title; methods: methods in order; runs: method -> :class:`MethodRun`.
        learning_curve: or None; info: dataset facts (counts, setup, seeds, ...); notes: sentences for the reader.
        folders: method -> its saved result folder (the next commands name it; default ``results/<method>``).
    """

    title: str
    methods: list[str]
    runs: dict[str, MethodRun]
    learning_curve: LearningCurve | None = None
    info: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    folders: dict[str, str] = field(default_factory=dict)

    def next_steps(self) -> dict[str, NextSteps]:
        """Method -> what to do with its result (:func:`fgcal.records.digest.next_steps`)."""
        ds = self.info.get("dataset")
        return {m: next_steps(r.result, self.folders.get(m, f"results/{m}"), str(ds) if ds else None)
                for m, r in self.runs.items()}

    def next_markdown(self) -> list[str]:
        """Markdown lines of the next steps, one block per method (no method heading for a single one)."""
        out: list[str] = []
        for m, steps in self.next_steps().items():
            if len(self.runs) > 1:
                out += [f"**{_method_name(m)}** ({'usable' if steps.usable else 'not usable'}):", ""]
            out += steps.markdown()
        return out

    @property
    def converged(self) -> bool:
        """True when every method's main solve converged."""
        return all(r.result.converged for r in self.runs.values())

    @property
    def calibrated(self) -> bool:
        """True when every method's verdict is "calibrated" (converged and identifiable, fgcal.records.verdict)."""
        return all(r.result.get_verdict().ok for r in self.runs.values())

    def verdict_lines(self) -> list[str]:
        """One line per method that is not calibrated: ``graph: NOT IDENTIFIABLE: joint 6 ... barely moves``."""
        return [f"{m}: {r.result.get_verdict().headline()}" for m, r in self.runs.items()
                if not r.result.get_verdict().ok]

    @property
    def accuracy_reference(self) -> str | None:
        """The main accuracy reference shown first: ``"truth"`` if available, else ``"camera"`` (or None)."""
        for ref in ("truth", "camera"):
            if any(ref in r.accuracy for r in self.runs.values()):
                return ref
        return None

    def to_dict(self) -> dict:
        """Plain-Python summary of all numbers (summary.json); NaN becomes None."""
        runs = {}
        for m, r in self.runs.items():
            res = r.result
            ident = res.identifiability
            runs[m] = {
                "status": res.status, "converged": bool(res.converged), "message": res.message,
                "verdict": res.get_verdict().to_dict(),
                "wall_s": r.wall_s, "timings_s": dict(res.timings), "accuracy": r.accuracy,
                "metrics": {k: v for k, v in res.metrics.items() if k != "per_image_rms_px"},
                "reprojection": reprojection_stats(res),
                "identifiability": None if ident is None else ident.to_dict(),
                "iterations": len(res.history) - 1 if res.history else None,
                "final_cost": res.history[-1].cost if res.history else None,
                "repeatability": [{"config": x.config, "label": x.label, "n_frames": x.n_frames,
                                   "PR_mm": x.position_mm, "OR_abc_deg": list(x.orientation_abc_deg)}
                                  for x in r.repeatability],
            }
        lc = None
        if self.learning_curve is not None:
            lc = {"reference": self.learning_curve.reference, "sizes": self.learning_curve.sizes,
                  "rows": self.learning_curve.rows}
        return _jsonable({"format": "fgcal-comparison/1", "title": self.title, "methods": self.methods,
                          "info": self.info, "notes": self.notes, "runs": runs, "learning_curve": lc})



def reprojection_stats(result: CalibrationResult) -> dict:
    """RMS, median, 95th percentile and max of the per-corner residual length [px] (NaN without residuals)."""
    nan = math.nan
    out = {"n_corners": 0, "rms_px": nan, "median_px": nan, "p95_px": nan, "max_px": nan,
           "validation_rms_px": nan if result.validation_reprojection_rms_px is None
           else result.validation_reprojection_rms_px}
    r = result.residuals
    if r is not None and r.unit == "px" and len(r.du):   # tracker residuals (mm, deg) are no reprojection
        n = r.norm
        out.update(n_corners=len(n), rms_px=r.rms(), median_px=float(np.median(n)),
                   p95_px=float(np.percentile(n, 95)), max_px=float(n.max()))
    return out



def _jsonable(obj: Any) -> Any:
    return plain(obj, nan_as_none=True)



def comparison_from_results(results: Sequence[CalibrationResult], title: str = "fgcal result",
                            info: dict | None = None, folders: dict[str, str] | None = None) -> Comparison:
    """A comparison of saved results (no problem: accuracy from their stored metrics, no per-pose data);
    ``folders``: method -> the result folder it was loaded from (named by the next commands)."""
    runs = {}
    for res in results:
        run = MethodRun(res.method, res, float(res.timings.get("wall_total", math.nan)))
        ev = res.camera_evaluation
        for errors, ref in ((ev.vs_truth, "truth"), (ev.vs_truth_nominal_model, "nominal")):
            if errors is not None:
                run.accuracy[ref] = errors.to_dict()
        if res.robot is not None:
            comps = ("wx", "wy", "wz", "vx", "vy", "vz")
            names = [f"{j}.{c}" for j in res.robot.joint_names for c in comps]
            index = {n: k for k, n in enumerate(res.parameter_names)}
            sig = np.array([res.parameter_sigmas[index[n]] if n in index else np.nan for n in names], float)
            run.parameters = ParameterTable(names, np.full(len(names), np.nan), res.robot.twists.ravel(), sig,
                                            None, False)
        runs[res.method] = run
    notes = ["Rendered from a saved result folder: per-pose errors, repeatability and learning curves need the "
             "dataset (run `fgcal compare`)."]
    return Comparison(title, list(runs), runs, None, dict(info or {}), notes, dict(folders or {}))



@dataclass
class Table:
    """One report table: raw cell values (str / int / float; NaN or None = not available).

    Attributes:
        key: file stem of its CSV (``data/<key>.csv``); title; columns (units in the names); rows; note.
    """

    key: str
    title: str
    columns: list[str]
    rows: list[list[Any]]
    note: str = ""



_METHOD_NAME = {"staged": "staged (paper)", "graph": "joint graph", "nominal": "nominal model"}



def _method_name(m: str) -> str:
    return _METHOD_NAME.get(m, m)


# ---- tracker comparison ----------------------------------------------------------------------------------
REFERENCE = "tracker"
#: the two frames every tracker model fits
FRAMES = ("T_tracker_base", "T_tool_probe")


@dataclass
class TrackerComparison(Comparison):
    """A :class:`Comparison` of a tracker dataset (accuracy reference ``"tracker"``).

    Attributes (besides those of :class:`Comparison`):
        measurement_type: pose or point (``"pose"`` / ``"point"`` in summary.json).
        frames: model (``nominal``, ``staged``, ``graph``) -> {``T_tracker_base``, ``T_tool_probe``} (4, 4) [m].
        nominal_wall_s: time of the nominal frame fit [s].
        repeatability: per configuration measured more than once: spread of the tracker-measured probe pose in
            the graph's base frame (eqs. 39, 42–44), independent of any kinematic model.
        cost_labels: method -> what the ``cost`` of its history is (for the convergence plot).
    """

    measurement_type: MeasurementType = MeasurementType.POSE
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
        out = super().to_dict()
        for run in out["runs"].values():
            run.pop("reprojection", None)
        nominal = next((r.accuracy["nominal"] for r in self.runs.values() if "nominal" in r.accuracy), None)
        out.update(kind="tracker", measurement_type=self.measurement_type.value, nominal={
            "accuracy": nominal, "wall_s": self.nominal_wall_s},
            frames={m: {k: np.asarray(T).tolist() for k, T in f.items()} for m, f in self.frames.items()},
            repeatability=[{"config": x.config, "label": x.label, "n_frames": x.n_frames, "PR_mm": x.position_mm,
                            "OR_abc_deg": list(x.orientation_abc_deg)} for x in self.repeatability])
        return _jsonable(out)


# ---- hand-eye-only comparison ----------------------------------------------------------------------------
#: held-out reprojection RMS this close (relative) are reported as a tie
TIE_RELATIVE = 1e-3


@dataclass
class HandEyeRow:
    """One method's hand-eye and its scores (units in the names).

    Attributes:
        name: e.g. ``"TSAI"``, ``"TSAI + reprojection"``, ``"fgcal graph"``; family: ``"OpenCV closed form"``,
            ``"OpenCV + refinement"`` or ``"fgcal"``.
        transforms: the hand-eye pair by the setup's names [m].
        calibration: {reprojection_rms_px, position_mean_mm, orientation_mean_deg} on the calibration images.
        validation: :func:`fgcal.solvers.hand_eye.hand_eye_only.validation_metrics` on the held-out images.
        seconds: solve time [s]; status: ``ok`` or why the method failed.
    """

    name: str
    family: str
    transforms: dict[str, np.ndarray] = field(default_factory=dict)
    calibration: dict = field(default_factory=dict)
    validation: dict = field(default_factory=dict)
    seconds: float = math.nan
    status: str = "ok"

    @property
    def validation_reprojection_px(self) -> float:
        return float(self.validation.get("reprojection_rms_px", math.inf))


@dataclass
class HandEyeComparison:
    """The rows of one hand-eye comparison, the fgcal results and what the split was."""

    title: str
    setup: Setup
    rows: list[HandEyeRow]
    results: dict[str, CalibrationResult]
    info: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.setup = get_setup(self.setup)   # a name is parsed here

    @property
    def converged(self) -> bool:
        return all(r.converged for r in self.results.values())

    def best(self, family: str) -> HandEyeRow | None:
        """The row of ``family`` with the lowest held-out reprojection."""
        rows = [r for r in self.rows if r.family == family and r.status == "ok"]
        return min(rows, key=lambda r: r.validation_reprojection_px) if rows else None

    def verdict(self) -> str:
        """One line: fgcal's best held-out reprojection against the best OpenCV closed form + refinement, like
        for like (dataset intrinsics; and, when present, both with the intrinsics refined). Held-out RMS within
        :data:`TIE_RELATIVE` of each other are a tie ("=")."""
        f, o = self.best("fgcal"), self.best("OpenCV + refinement")
        if f is None or o is None or not self.info.get("n_validation"):
            return "no held-out images: nothing to compare"
        line = (f"held-out reprojection: {f.name} {f.validation_reprojection_px:.3f} px "
                f"{_relation(f, o)} best OpenCV closed form + refinement ({o.name}) "
                f"{o.validation_reprojection_px:.3f} px")
        k, ok = self.best("fgcal (intrinsics refined)"), self.best("OpenCV + refinement (intrinsics refined)")
        if k is not None and ok is not None:
            line += (f"; intrinsics refined: {k.name} {k.validation_reprojection_px:.3f} px {_relation(k, ok)} "
                     f"{ok.name} {ok.validation_reprojection_px:.3f} px")
        return line

    def table(self) -> Table:
        cols = ["method", "family", "validation reprojection RMS [px]", "validation ΔP mean [mm]",
                "validation ΔR mean [deg]", "validation ΔP max [mm]", "calibration reprojection RMS [px]",
                "calibration ΔP mean [mm]", "calibration ΔR mean [deg]", "time [s]", "status"]
        rows = [[r.name, r.family, r.validation.get("reprojection_rms_px", math.nan),
                 r.validation.get("position_mean_mm", math.nan), r.validation.get("orientation_mean_deg", math.nan),
                 r.validation.get("position_max_mm", math.nan), r.calibration.get("reprojection_rms_px", math.nan),
                 r.calibration.get("position_mean_mm", math.nan), r.calibration.get("orientation_mean_deg", math.nan),
                 r.seconds, r.status] for r in self.rows]
        note = ("Reprojection: corners predicted through the robot-reported tool pose and the hand-eye (the "
                "verdict's measure). ΔP / ΔR: reported tool pose vs. the one the camera implies (single-image PnP + "
                "eq. 36): it includes each image's own PnP error (large for views with few corners), so it ranks "
                "methods less reliably than the reprojection. Validation images are not used by any method.")
        return Table("hand_eye_methods", f"Hand-eye methods on one split ({self.setup.name})", cols, rows, note)

    def to_dict(self) -> dict:
        return plain({"title": self.title, "setup": self.setup.name, "info": self.info, "notes": self.notes,
                      "verdict": self.verdict(),
                      "rows": [{"name": r.name, "family": r.family, "status": r.status, "seconds": r.seconds,
                                "calibration": r.calibration,
                                "validation": {k: v for k, v in r.validation.items() if k != "images"},
                                "transforms": {k: T.tolist() for k, T in r.transforms.items()}} for r in self.rows]},
                     nan_as_none=True)


def _relation(a: HandEyeRow, b: HandEyeRow) -> str:
    """"<", "=" (within TIE_RELATIVE) or ">" between two rows' held-out reprojection."""
    x, y = a.validation_reprojection_px, b.validation_reprojection_px
    return "=" if abs(x - y) <= TIE_RELATIVE * max(abs(y), 1e-12) else "<" if x < y else ">"
