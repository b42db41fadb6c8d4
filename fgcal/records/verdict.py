"""A verdict a person can trust: calibrated / not converged / not identifiable / not trusted, with reasons in the
robot's terms.

Built from the solver's convergence, the identifiability of its parameters (rank of the data-only Jacobian,
:mod:`fgcal.records.identifiability`), the checks of :mod:`fgcal.solvers.core.trust` (held-out data, a free pose per
image, the nominal robot, the noise: a converged, identifiable result the data refute is NOT TRUSTED) and what
the data show of the robot's motion:

* joint ranges over the calibration configurations: a joint that barely moves leaves its twist undetermined
  ("joint 6 (wrist_3) barely moves (0.0° range): rotate it over >= 90°");
* the rotation of the target in the camera frame about each camera axis: hand-eye needs rotation about two
  axes ("too little rotation about the camera's x axis (±0.8°): tilt the tool about it by >= 15°");
* the unidentifiable parameter directions, named by what they belong to (a joint, the camera placement, the
  target mounting, a marker, the intrinsics).

It also carries the predicted validation tool-position error [mm] from the solve's covariance: the mean ΔP at the
validation configurations after the base / tool registration, the quantity the validation metric measures and
``fgcal plan`` predicts (:mod:`fgcal.solvers.core.prediction`) and, after :mod:`fgcal.solvers.core.bootstrap`, the
run-to-run spread.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fgcal.kinematics.lie import log_so3
from fgcal.records.bootstrap_summary import BootstrapSummary

CALIBRATED, NOT_CONVERGED, NOT_IDENTIFIABLE, NOT_TRUSTED = ("calibrated", "not converged", "not identifiable",
                                                          "not trusted")
STATUSES = (CALIBRATED, NOT_CONVERGED, NOT_IDENTIFIABLE, NOT_TRUSTED)

#: a revolute joint moving less than this over the calibration configurations "barely moves" [deg]
MIN_JOINT_RANGE_DEG = 10.0
#: ... and is asked to move at least this much [deg]
ADVISED_JOINT_RANGE_DEG = 90.0
#: a prismatic joint moving less than this barely moves [m]
MIN_PRISMATIC_RANGE_M = 0.01
#: rotation spread (std) of the target in the camera frame below this about an axis is "too little" [deg]
MIN_CAMERA_ROTATION_DEG = 3.0
#: condition number above which a nominally full rank is worth saying is weak
WEAK_CONDITION = 1e4
#: a median corner residual above max(this [px], FIT_SIGMA_FACTOR x the corner noise) is a failed fit: the
#: solver stopped in a wrong minimum (seen: 161 px RMS "converged" after PnP failed on partial board views)
MAX_FIT_MEDIAN_PX = 5.0
FIT_SIGMA_FACTOR = 10.0
#: a staged identification that ends with calibration tool positions this much worse than its start (and by at
#: least MIN_POSITION_REGRESSION_MM) traded position for rotation: seen with flipped one-marker PnP poses
POSITION_REGRESSION_FACTOR = 1.5
MIN_POSITION_REGRESSION_MM = 0.5
#: a direction component counts when it carries this share of the direction's squared norm
_SHARE = 0.15

_AXES = "xyz"


#: the outcomes of one check of a result against its data (:mod:`fgcal.solvers.core.trust`)
PASS, WARN, FAIL, SKIP = "pass", "warn", "fail", "skip"


@dataclass(frozen=True)
class Check:
    """One check of a result against its data.

    Attributes:
        name: ``held_out``, ``kinematic_fit``, ``plausibility``, ``scale``, ``noise``, ``intrinsics``, ...
        status: ``pass``, ``warn`` (CALIBRATED with a warning), ``fail`` (NOT TRUSTED) or ``skip`` (no data).
        summary: one line with the measured and the expected numbers.
        reason, advice: for ``warn`` / ``fail``: what the data show in the user's terms, and what to do.
        values: the numbers behind it (plain floats, lists, names).
    """

    name: str
    status: str
    summary: str
    reason: str = ""
    advice: str = ""
    values: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"name": self.name, "status": self.status, "summary": self.summary, "reason": self.reason,
                "advice": self.advice, "values": _plain(self.values)}

    @staticmethod
    def from_dict(d: Mapping) -> Check:
        return Check(str(d.get("name", "")), str(d.get("status", SKIP)), str(d.get("summary", "")),
                     str(d.get("reason", "")), str(d.get("advice", "")), dict(d.get("values") or {}))


def _plain(x: Any) -> Any:
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple | np.ndarray):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


#: which failed check names the cause first: data that the robot model and readings cannot explain, then
#: new data that refute the fit, the camera, the metric scale, the robot against its nominal model
_PRIORITY = ("kinematic_fit", "held_out", "lens_model", "intrinsics", "tool_poses", "scale", "plausibility", "noise")
#: a failed scale explains a failed plausibility when the change left after removing the scale is within this
#: many times the position tolerance (the kinematic prior keeps a calibration from scaling the robot exactly)
_SCALE_EXPLAINS = 2.0


def diagnose(checks: Sequence[Check]) -> list[Check]:
    """The checks ordered by what most likely caused the failures (:data:`_PRIORITY`), the scale check's reason
    qualified when something else explains it better: the joint readings do not explain the images either (the
    scale is then a symptom), or the robot's change from nominal is far more than a uniform scale (a robot file of
    another robot: the plausibility failure comes first)."""
    by = {c.name: c for c in checks}
    kin, plaus = by.get("kinematic_fit"), by.get("plausibility")
    scale_first = True
    out = []
    for c in checks:
        if c.name == "scale" and c.status == FAIL:
            if kin is not None and kin.status in (WARN, FAIL):
                c = _qualified(c, f"but the joint readings do not explain the images either "
                                  f"(x{kin.values.get('ratio', float('nan')):.1f} a free pose per image): check the "
                                  "joint columns and the robot file before the marker length")
            elif plaus is not None and plaus.status == FAIL and plaus.values.get("scaled_mean_mm", 0.0) > \
                    _SCALE_EXPLAINS * plaus.values.get("position_tolerance_mm", float("inf")):
                scale_first = False
                c = _qualified(c, "or the robot file is another robot's: a uniform scale explains only part of the "
                                  f"change from the nominal model ({plaus.values['scaled_mean_mm']:.1f} mm are left)")
        out.append(c)
    order = _PRIORITY if scale_first else tuple(n for n in _PRIORITY if n != "scale") + ("scale",)
    rank = {n: k for k, n in enumerate(order)}
    return sorted(out, key=lambda c: (c.status != FAIL, rank.get(c.name, len(rank))))


def _qualified(c: Check, note: str) -> Check:
    return Check(c.name, c.status, c.summary, f"{c.reason}; {note}", c.advice, c.values)


@dataclass(frozen=True)
class Verdict:
    """The plain answer to "is my calibration good?".

    Attributes:
        status: ``"calibrated"``, ``"not converged"``, ``"not identifiable"`` or ``"not trusted"`` (converged and
            identifiable, but the data refute it: a :mod:`fgcal.solvers.core.trust` check failed).
        reasons: why not (or warnings when calibrated), each in the robot's terms.
        advice: what to do, one sentence per reason.
        checks: every :class:`fgcal.solvers.core.trust.Check` run on the result (passed ones too, with their numbers).
        predicted_position_error_mm: predicted validation tool-position error [mm] (expected mean ΔP at the
            validation configurations after the base / tool registration, from the covariance;
            :mod:`fgcal.solvers.core.prediction`), or None when the method has no covariance.
        predicted_position_error_max_mm: the largest expected ΔP of one validation configuration (or None).
        bootstrap: run-to-run repeatability (:class:`BootstrapSummary` of
            :func:`fgcal.solvers.core.bootstrap.bootstrap`, or None).
    """

    status: str
    reasons: list[str] = field(default_factory=list)
    advice: list[str] = field(default_factory=list)
    predicted_position_error_mm: float | None = None
    predicted_position_error_max_mm: float | None = None
    bootstrap: BootstrapSummary | None = None
    checks: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status == CALIBRATED

    @property
    def exit_code(self) -> int:
        """0 when calibrated, 2 otherwise (the CLI's documented code for an unusable result)."""
        return 0 if self.ok else 2

    def headline(self) -> str:
        """One line: ``CALIBRATED`` / ``NOT CONVERGED`` / ``NOT IDENTIFIABLE`` / ``NOT TRUSTED`` and the first
        reason."""
        head = self.status.upper()
        if not self.ok and self.reasons:
            head += f": {self.reasons[0]}"
        if self.predicted_position_error_mm is not None and np.isfinite(self.predicted_position_error_mm):
            head += f" (predicted validation ΔP {self.predicted_position_error_mm:.3f} mm)"
        return head

    def prediction_text(self) -> str:
        """One sentence on the predicted validation error ('' without one)."""
        if self.predicted_position_error_mm is None or not np.isfinite(self.predicted_position_error_mm):
            return ""
        mx = self.predicted_position_error_max_mm
        return (f"predicted validation tool-position error (mean ΔP at the validation configurations after the "
                f"base / tool registration, from the covariance; what fgcal plan predicts): "
                f"{self.predicted_position_error_mm:.3f} mm"
                + (f" (worst configuration {mx:.3f} mm)" if mx is not None and np.isfinite(mx) else ""))

    def lines(self) -> list[str]:
        """Markdown bullet lines: the headline, reasons with their advice, predicted error, bootstrap."""
        out = [f"**{self.status.upper()}**"]
        for k, r in enumerate(self.reasons):
            todo = f" — {self.advice[k]}" if k < len(self.advice) and self.advice[k] else ""
            out.append(f"- {'warning: ' if self.ok else ''}{r}{todo}")
        if self.predicted_position_error_mm is not None:
            out.append(f"- {self.prediction_text()}")
        for c in self.checks:
            if c.status in ("pass", "warn", "fail"):
                out.append(f"- check {c.name} ({c.status}): {c.summary}")
        if self.bootstrap is not None:
            out.append(f"- {self.bootstrap.text()}")
        return out

    def to_dict(self) -> dict:
        return {"status": self.status, "calibrated": self.ok, "reasons": list(self.reasons),
                "advice": list(self.advice), "predicted_position_error_mm": self.predicted_position_error_mm,
                "predicted_position_error_max_mm": self.predicted_position_error_max_mm,
                "bootstrap": None if self.bootstrap is None else self.bootstrap.to_dict(),
                "checks": [c.to_dict() for c in self.checks]}

    @staticmethod
    def from_dict(d: dict) -> Verdict:
        def num(key: str) -> float | None:
            v = d.get(key)
            return None if v is None else float(v)

        boot = d.get("bootstrap")
        return Verdict(str(d.get("status", NOT_CONVERGED)), [str(x) for x in d.get("reasons") or []],
                       [str(x) for x in d.get("advice") or []], num("predicted_position_error_mm"),
                       num("predicted_position_error_max_mm"),
                       BootstrapSummary.from_dict(boot, "verdict.bootstrap") if boot else None,
                       [Check.from_dict(c) for c in d.get("checks") or []])


def joint_motion(robot: Any, Q: np.ndarray) -> list[tuple[str, str]]:
    """(reason, advice) for every joint that barely moves over the configurations ``Q`` (m, n)."""
    out = []
    if len(Q) == 0:
        return out
    span = Q.max(axis=0) - Q.min(axis=0)
    for i, j in enumerate(robot.joints):
        if j.type == "revolute" and np.degrees(span[i]) < MIN_JOINT_RANGE_DEG:
            out.append((f"joint {i + 1} ({j.name}) barely moves ({np.degrees(span[i]):.1f}° range)",
                        f"rotate joint {i + 1} over >= {ADVISED_JOINT_RANGE_DEG:.0f}° across the poses"))
        elif j.type == "prismatic" and span[i] < MIN_PRISMATIC_RANGE_M:
            out.append((f"joint {i + 1} ({j.name}) barely moves ({1e3 * span[i]:.1f} mm range)",
                        f"move joint {i + 1} over most of its stroke across the poses"))
    return out


def camera_rotation(R_cam_target: np.ndarray) -> list[tuple[str, str]]:
    """(reason, advice) for each camera axis about which the target (or camera) rotates too little.

    ``R_cam_target`` (m, 3, 3): rotation of the target in the camera frame at each configuration; the
    spread is the std of ``log(R_i R_ref⁻¹)`` per camera axis (left perturbations act in camera axes).
    """
    if len(R_cam_target) < 2:
        return []
    d = log_so3(R_cam_target @ R_cam_target[0].T[None])     # std: about the mean of these
    std = np.degrees(d.std(axis=0))
    return [(f"too little rotation about the camera's {_AXES[k]} axis (±{std[k]:.1f}° std)",
             f"tilt the tool about the camera's {_AXES[k]} axis by >= 15° across the poses")
            for k in range(3) if std[k] < MIN_CAMERA_ROTATION_DEG]


def _owner(name: str, joint_index: dict[str, int]) -> str:
    """What a parameter belongs to, in the robot's terms (``joint 2 (shoulder_lift)``, ``the camera placement``)."""
    head = name.split(".", 1)[0]
    if head in joint_index:
        return f"joint {joint_index[head] + 1} ({head})"
    if head == "home":
        return "the tool's home pose"
    if head in ("T_base_cam", "T_tool_cam"):
        return "the camera placement"
    if head in ("T_tool_target", "T_base_target"):
        return "the target placement"
    if head.startswith("marker"):
        return f"marker {head[6:]}'s pose"
    if head == "target_scale":
        return "the target scale"
    return "the camera intrinsics"


def undetermined(identifiability: Any, robot: Any) -> list[str]:
    """The unidentifiable directions as lists of what they mix, e.g. 'joint 6 (wrist_3) with the target placement'."""
    names = identifiability.parameter_names or []
    if not names or robot is None:
        return [f"{identifiability.n_parameters - identifiability.rank} parameter combination(s)"]
    index = {j.name: i for i, j in enumerate(robot.joints)}
    out = []
    for d in identifiability.unidentifiable:
        w = d * d / max(float(d @ d), 1e-300)
        share: dict[str, float] = {}
        for k in np.nonzero(w > 1e-3)[0]:
            o = _owner(names[k], index)
            share[o] = share.get(o, 0.0) + float(w[k])
        parts = [o for o, s in sorted(share.items(), key=lambda x: -x[1]) if s >= _SHARE] or [max(share, key=share.get)]
        text = parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + f" with {parts[-1]}"
        if text not in out:
            out.append(text)
    return out


def camera_target_poses(result: Any, Q: np.ndarray) -> np.ndarray | None:
    """(m, 4, 4) T_cam_target predicted by a result's robot and hand-eye at the readings ``Q`` [m] (None without
    a robot, a camera setup or its hand-eye): where the camera sees the target, a gauge-free prediction."""
    setup = result.setup
    t = result.transforms
    if result.robot is None or len(Q) == 0 or setup is None or not all(k in t for k in setup.hand_eye_names):
        return None
    return setup.T_cam_target(result.robot.fk(Q), t[setup.base_side], t[setup.tool_side])


def fit_quality(result: Any, problem: Any = None) -> list[tuple[str, str]]:
    """(reason, advice) when the corner residuals at the solution are far beyond the corner noise.

    The median residual norm is used (robust to the outliers the losses down-weight); Gaussian corners of
    σ px per axis have a median norm of ~1.18 σ.
    """
    r = result.residuals
    if r is None or r.unit != "px" or len(r.du) == 0:
        return []
    median = float(np.median(r.norm))
    sigma = float(getattr(problem, "pixel_sigma_px", 0.5) or 0.5)
    limit = max(MAX_FIT_MEDIAN_PX, FIT_SIGMA_FACTOR * sigma)
    if not median > limit:
        return []
    return [(f"the solution does not explain the corners: median corner residual {median:.1f} px "
             f"(> {limit:.1f} px for ~{sigma:.2f} px corner noise) — a wrong minimum",
             "check the setup, the target geometry and the initial hand-eye (initial: in dataset.yaml); "
             "images whose PnP failed (partial or tiny target views) can send the solve there")]


def position_regression(result: Any) -> list[tuple[str, str]]:
    """(reason, advice) when an identification's history ends with the calibration tool positions clearly worse
    than where it started (``position_mean_mm`` of the first and last history records, as the staged method
    writes them): the least-squares cost (rad² + m²) went down by giving up position accuracy."""
    h = result.history
    if len(h) < 2:
        return []
    start, end = (getattr(x, "info", {}).get("position_mean_mm") for x in (h[0], h[-1]))
    if start is None or end is None or not (np.isfinite(start) and np.isfinite(end)):
        return []
    if not (end > POSITION_REGRESSION_FACTOR * start and end - start > MIN_POSITION_REGRESSION_MM):
        return []
    return [(f"the identification made the calibration tool positions worse than its starting model "
             f"({end:.2f} mm vs {start:.2f} mm mean): it traded position for rotation, usually because of "
             "wrong (flipped) per-image tool poses",
             "use images that show more markers (PnP of one small marker can flip), or the graph method")]


def verdict_for(result: Any, problem: Any = None, checks: list | None = None,
                extra_checks: list | None = None) -> Verdict:
    """The verdict of a :class:`~fgcal.records.result.CalibrationResult` (``problem``: its VisionProblem, for the
    joint ranges and camera rotations of the calibration configurations; ``checks``: the trust checks of
    :mod:`fgcal.solvers.core.trust` the caller ran on it — :func:`~fgcal.solvers.core.trust.camera_checks`,
    ``hand_eye_only.hand_eye_checks``, ``tracker_checks`` —, ``extra_checks`` more of them; without checks it rests on
    convergence, identifiability and the motion alone)."""
    Q = np.zeros((0, 0))
    if problem is not None and getattr(problem, "joints", None) is not None:
        Q = problem.joints[np.nonzero(problem.is_calibration)[0]]
    motion = joint_motion(result.robot_nominal or result.robot, Q) if len(Q) and result.robot is not None else []
    T_ct = camera_target_poses(result, Q) if len(Q) else None
    rotation = camera_rotation(T_ct[:, :3, :3]) if T_ct is not None else []
    ident = result.identifiability
    reasons, advice = [], []
    bad_fit = (fit_quality(result, problem) + position_regression(result)) if result.converged else []
    checks = diagnose(list(checks or []) + list(extra_checks or []))
    failed = [c for c in checks if c.status == "fail"]
    if not result.converged:
        status = NOT_CONVERGED
        reasons.append(f"solver not converged ({result.status}): {result.message}".rstrip(": "))
        advice.append("more iterations (--max-iterations), a better start (--init) or removing bad images "
                      "usually helps; the history is in calibration.yaml")
    elif bad_fit:
        status = NOT_CONVERGED
        reasons, advice = [r for r, _ in bad_fit], [a for _, a in bad_fit]
    elif ident is not None and not ident.full_rank:
        status = NOT_IDENTIFIABLE
        what = undetermined(ident, result.robot)
        reasons.append(f"the data do not determine {len(what)} parameter combination(s): {'; '.join(what)}")
        advice.append("add poses that move what is named; these parameters kept their prior / nominal values")
    elif motion or rotation:
        # rank is nominally full (encoder / pixel noise makes the columns independent) but what the poses do
        # not excite is fitted to that noise
        status = NOT_IDENTIFIABLE
    elif failed:
        status = NOT_TRUSTED
    else:
        status = CALIBRATED
    causes = motion + rotation
    if status != CALIBRATED:                         # the cause in the robot's terms goes first
        trust = [(c.reason, c.advice) for c in failed]
        first = trust + causes if status == NOT_TRUSTED else causes + trust
        reasons = [r for r, _ in first] + reasons
        advice = [a for _, a in first] + advice
        if (status == NOT_IDENTIFIABLE and ident is not None and ident.full_rank
                and ident.condition_number > WEAK_CONDITION):
            reasons.append(f"the rank is nominally full, but the weakest parameter combination is "
                           f"{1 / ident.condition_number:.1e} of the strongest: noise decides it")
            advice.append("add poses that move the weakest combination (the identifiability table names it)")
    else:
        reasons += [r for r, _ in causes]
        advice += [a for _, a in causes]
    warnings = [c for c in checks if c.status == "warn"]
    reasons += [c.reason for c in warnings]
    advice += [c.advice for c in warnings]
    pred = result.camera_evaluation.predicted_error
    return Verdict(status, reasons, advice, None if pred is None else float(pred.mean_mm),
                   None if pred is None else float(pred.max_mm), checks=list(checks))
