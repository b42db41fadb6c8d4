"""Whether the data refute a calibration: the checks behind the verdict's NOT TRUSTED.

A solver can converge, its parameters can be identifiable, and the result can still be wrong: joint columns in
the wrong order that the joint variables absorb, a marker length 2 % off that every link length absorbs, a
robot file of another robot. Each check here compares what the data show with what the result's own model
says they should show, and fails only when the data contradict the result by more than a tolerance *and* by
more than chance allows (a one-sided confidence bound, so a clean set with few images does not trip it):

* **held-out**: the validation images (or tracker rows) predicted from their joint readings, against the
  calibration images predicted the same way (or their cross-validated prediction, when the solve ran one) —
  a calibration that explains its own data but not new data is refuted by them;
* **kinematic fit**: the calibration images predicted from their joint readings, against what each image alone
  allows (a per-image PnP of the same target and camera) — the robot model and the readings must explain the
  images nearly as well as a free pose per image does;
* **plausibility**: how far the calibrated kinematics moved from the nominal robot over the calibration
  configurations (after the base / tool registration the data cannot fix), and the uniform scale of that move
  (a wrong marker length or board square scales every link);
* **noise**: a noise group whose estimate is several times its declaration (model misfit taken for noise);
* **intrinsics**: an intrinsics calibration whose RMS is far above its corners' noise.

Each check returns a :class:`Check` (``pass`` / ``warn`` / ``fail`` / ``skip``) with the numbers, a reason in the
user's terms and what to do; :mod:`fgcal.records.verdict` turns failures into NOT TRUSTED. The tolerances are the
module constants below (docs/trust.md: what they are, why, and the evidence on real and simulated sets).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fgcal.records.choices import Choice
from fgcal.records.noise_estimate import NoiseEstimate
from fgcal.records.scales import TargetScaleEvidence
from fgcal.records.verdict import FAIL, PASS, SKIP, WARN, Check, diagnose  # noqa: F401 - re-exported

log = logging.getLogger(__name__)

#: one-sided confidence of every "worse than expected" bound (a clean set trips a check with at most this
#: probability, given the check's own tolerance factor on top)
CONFIDENCE = 0.999
#: held-out RMS over its reference: fail when the ratio's lower confidence bound exceeds this, warn above the other
HELD_OUT_FAIL, HELD_OUT_WARN = 2.0, 1.25
#: calibration images predicted from the readings over a free pose per image (RMS ratio, lower bound)
KINEMATIC_FIT_FAIL, KINEMATIC_FIT_WARN = 4.0, 2.0
#: an estimated noise sigma this many times its declared value is a model misfit taken for noise (warning)
NOISE_INFLATION_WARN = 3.0
#: an intrinsics calibration RMS this many times the corner noise (and at least INTRINSICS_RMS_MIN_PX) fails
INTRINSICS_RMS_FACTOR, INTRINSICS_RMS_MIN_PX = 3.0, 0.5
#: the calibrated robot may move from its nominal model by this much over the calibration configurations, after
#: the base / tool registration: max(position_mm, reach_fraction x reach); scale: |s - 1| (see plausibility)
PLAUSIBLE_POSITION_MM, PLAUSIBLE_REACH_FRACTION, PLAUSIBLE_SCALE = 5.0, 0.01, 0.005
#: hand-eye: the reported tool poses' mean correction over what their declared sigma allows (the mean norm of a
#: 3-D Gaussian, sqrt(8 / pi) sigma): fail / warn above (clean rendered sets 0.5-0.8; a 2 % wrong board length 3.3)
TOOL_POSE_FAIL, TOOL_POSE_WARN = 2.0, 1.5
#: hand-eye-only graph: a declared camera whose mean left-out RMS is this many times that of refined intrinsics
#: (and beyond chance) is wrong, not slightly off (clean rendered sets <= 1.02; fx, fy 5 % off 2.0-3.1; docs/trust.md)
DECLARED_CAMERA_FAIL = 1.25
#: at least this many samples on each side before a ratio bound is computed
MIN_SAMPLES = 3


@dataclass(frozen=True)
class RatioBound:
    """An RMS ratio (geometric mean over samples) with its one-sided lower and upper confidence bounds."""

    ratio: float
    lower: float
    upper: float
    n: int


def _t_quantile(df: float) -> float:
    from scipy.special import stdtrit  # Student's t quantile (scipy.stats costs ~1 s to import)

    return float(stdtrit(max(df, 1.0), CONFIDENCE))


def rms_ratio_bound(sample_ms: Sequence[float], reference_ms: Sequence[float] | None = None) -> RatioBound | None:
    """How many times the RMS of ``sample_ms`` is the reference's, with confidence bounds (level CONFIDENCE).

    Each entry is one sample's mean squared residual (one image, one tracker row); the comparison is made on
    their logarithms (per-image mean squares are skewed), so the ratio is a geometric mean. With a reference
    set: Welch's two-sample t on the log mean squares; without: ``sample_ms`` are already paired ratios
    (sample / reference of the same image) and the one-sample t is used. None with fewer than MIN_SAMPLES.
    """
    x = np.log(np.clip(np.asarray(sample_ms, float), 1e-300, None))
    x = x[np.isfinite(x)]
    if len(x) < MIN_SAMPLES:
        return None
    if reference_ms is None:
        d, var, df = float(x.mean()), float(x.var(ddof=1)) / len(x), len(x) - 1.0
    else:
        y = np.log(np.clip(np.asarray(reference_ms, float), 1e-300, None))
        y = y[np.isfinite(y)]
        if len(y) < MIN_SAMPLES:
            return None
        vx, vy = x.var(ddof=1) / len(x), y.var(ddof=1) / len(y)
        d, var = float(x.mean() - y.mean()), float(vx + vy)
        df = var**2 / max(vx**2 / (len(x) - 1) + vy**2 / (len(y) - 1), 1e-300)   # Welch–Satterthwaite
    half = _t_quantile(df) * np.sqrt(max(var, 0.0))
    # mean squares -> RMS: half the logarithm
    return RatioBound(float(np.exp(d / 2)), float(np.exp((d - half) / 2)), float(np.exp((d + half) / 2)),
                      int(len(x)))


def _grade(bound: RatioBound, fail: float, warn: float) -> str:
    return FAIL if bound.lower > fail else WARN if bound.lower > warn else PASS


def held_out(val_ms: Mapping[str, float], reference_ms: Mapping[str, float], reference: str, unit: str,
             what: str = "images") -> Check:
    """Validation samples predicted from their readings against the reference (see module doc).

    Args:
        val_ms, reference_ms: sample name -> mean squared residual [unit²] (validation; calibration or CV).
        reference: what the reference is (``"the calibration images"``, ``"cross-validation on the calibration
            images"``), for the message; unit: ``"px"`` or ``"mm"``; what: ``"images"`` or ``"rows"``.
    """
    b = rms_ratio_bound(list(val_ms.values()), list(reference_ms.values()))
    if b is None:
        return Check("held_out", SKIP, f"fewer than {MIN_SAMPLES} validation {what} or reference {what}")
    v_rms = float(np.sqrt(np.mean(list(val_ms.values()))))
    r_rms = float(np.sqrt(np.mean(list(reference_ms.values()))))
    status = _grade(b, HELD_OUT_FAIL, HELD_OUT_WARN)
    ref_hi = float(np.sqrt(np.quantile(list(reference_ms.values()), 0.9)))
    worst = sorted((n for n, m in val_ms.items() if np.sqrt(m) > HELD_OUT_FAIL * ref_hi),
                   key=lambda n: -val_ms[n])
    values = {"validation_rms": v_rms, "reference_rms": r_rms, "unit": unit, "ratio": b.ratio,
              "ratio_lower_bound": b.lower, "ratio_upper_bound": b.upper, "n_validation": b.n,
              "reference": reference, "confidence": CONFIDENCE, "fail_above": HELD_OUT_FAIL,
              "warn_above": HELD_OUT_WARN, "worst_validation": worst[:10]}
    summary = (f"validation {what} predicted from their readings: {v_rms:.3g} {unit} RMS vs {r_rms:.3g} {unit} for "
               f"{reference} (x{b.ratio:.2f}, at least x{b.lower:.2f} at {100 * CONFIDENCE:.1f} %)")
    if status == PASS:
        return Check("held_out", PASS, summary, values=values)
    named = (f"; worst: {', '.join(worst[:5])}" + (f" (+{len(worst) - 5} more)" if len(worst) > 5 else "")
             if worst else "")
    if status == FAIL:
        reason = (f"held-out {what} refute the calibration: predicted from their joint readings they are off by "
                  f"{v_rms:.3g} {unit} RMS, {b.ratio:.1f}x {reference} ({r_rms:.3g} {unit}){named}")
        advice = ("check that the validation rows belong to their images (row order, pose_id), that they were "
                  "recorded in the same session and cell as the calibration rows, and that they lie inside "
                  "the calibration poses' joint ranges")
    else:
        reason = (f"held-out {what} are predicted {b.ratio:.2f}x worse than {reference} ({v_rms:.3g} vs "
                  f"{r_rms:.3g} {unit}): the predicted uncertainty is optimistic by about that factor")
        advice = "more calibration poses spread over the workspace in use make the prediction hold"
    return Check("held_out", status, summary, reason, advice, values)


def kinematic_fit(pred_ms: Mapping[str, float], floor_ms: Mapping[str, float], unit: str = "px") -> Check:
    """Calibration images predicted from their readings against a free pose per image (paired per image).

    ``pred_ms``: image -> mean squared residual of the corners predicted by robot + hand-eye from the joint
    readings; ``floor_ms``: the same image's mean squared residual under its own best pose (PnP) with the same
    target and camera. A correct model with right readings is within encoder noise and estimation error of it.
    """
    names = [n for n in pred_ms if n in floor_ms and floor_ms[n] > 0]
    b = rms_ratio_bound([pred_ms[n] / floor_ms[n] for n in names])
    if b is None:
        return Check("kinematic_fit", SKIP, f"fewer than {MIN_SAMPLES} calibration images with a PnP pose")
    p = float(np.sqrt(np.mean([pred_ms[n] for n in names])))
    f = float(np.sqrt(np.mean([floor_ms[n] for n in names])))
    status = _grade(b, KINEMATIC_FIT_FAIL, KINEMATIC_FIT_WARN)
    worst = sorted(names, key=lambda n: -pred_ms[n] / floor_ms[n])[:5]
    values = {"predicted_rms": p, "per_image_pose_rms": f, "unit": unit, "ratio": b.ratio,
              "ratio_lower_bound": b.lower, "ratio_upper_bound": b.upper, "n_images": b.n,
              "confidence": CONFIDENCE, "fail_above": KINEMATIC_FIT_FAIL, "warn_above": KINEMATIC_FIT_WARN,
              "worst_images": worst}
    summary = (f"calibration images predicted from their joint readings: {p:.3g} {unit} RMS vs {f:.3g} {unit} with "
               f"a free pose per image (x{b.ratio:.2f}, at least x{b.lower:.2f})")
    if status == PASS:
        return Check("kinematic_fit", PASS, summary, values=values)
    if status == FAIL:
        reason = (f"the robot model and the joint readings do not explain the images: predicted from the readings "
                  f"the calibration images are off by {p:.3g} {unit} RMS, while each image alone fits at {f:.3g} "
                  f"{unit} ({b.ratio:.0f}x; worst: {', '.join(worst)})")
        advice = ("check the joint columns of samples.csv (order q1..qn as in the robot file, radians, no row "
                  "shifted against the images), that the robot file is this robot's, and the camera intrinsics")
    else:
        reason = (f"predicted from the joint readings the calibration images are {b.ratio:.1f}x worse than a free "
                  f"pose per image allows ({p:.3g} vs {f:.3g} {unit}): the kinematic model leaves something out")
        advice = "fgcal select-model compares error models on this data (e.g. gravity compliance)"
    return Check("kinematic_fit", status, summary, reason, advice, values)


def tool_pose_consistency(correction_mm: float, correction_deg: float, sigma_m: float | None,
                          sigma_rad: float | None, how: str) -> Check:
    """Hand-eye-only data: how far the solve had to move the reported tool poses (mean correction [mm], [deg])
    against their declared accuracy (``sigma_m`` [m], ``sigma_rad`` [rad] per axis). ``how``: the tool-pose prior
    (``declared``, ``cv``, ...) — only a declared accuracy is a reference (a CV-chosen one follows the data)."""
    if how != "declared" or not sigma_m or not sigma_rad or not np.isfinite(correction_mm):
        return Check("tool_poses", SKIP, "no declared tool-pose accuracy to test the corrections against"
                     + (f" (the tool-pose prior: {how})" if how else ""))
    mean_norm = float(np.sqrt(8.0 / np.pi))
    r_pos = correction_mm / (mean_norm * sigma_m * 1e3)
    r_rot = np.radians(correction_deg) / (mean_norm * sigma_rad)
    ratio = float(max(r_pos, r_rot))
    values = {"correction_mm": correction_mm, "correction_deg": correction_deg, "sigma_m": sigma_m,
              "sigma_rad": sigma_rad, "ratio_position": float(r_pos), "ratio_rotation": float(r_rot),
              "fail_above": TOOL_POSE_FAIL, "warn_above": TOOL_POSE_WARN}
    summary = (f"reported tool poses corrected by {correction_mm:.3g} mm / {correction_deg:.3g}° on average "
               f"against a declared {sigma_m * 1e3:.3g} mm / {np.degrees(sigma_rad):.3g}° (x{ratio:.2f} of what "
               "that accuracy allows)")
    if ratio <= TOOL_POSE_WARN:
        return Check("tool_poses", PASS, summary, values=values)
    reason = (f"the images and the reported tool poses disagree: the solve had to move the poses by "
              f"{correction_mm:.3g} mm / {correction_deg:.3g}° on average, {ratio:.1f}x what their declared "
              "accuracy allows")
    advice = ("check the marker / square length of the target, the camera intrinsics, the tool-pose units and "
              "order, and the declared noise.tool_sigma_m / tool_sigma_rad")
    return Check("tool_poses", FAIL if ratio > TOOL_POSE_FAIL else WARN, summary, reason, advice, values)


def noise_inflation(noise_estimation: NoiseEstimate | None, used: bool | None = None) -> Check:
    """A noise group estimated several times above its declared sigma: misfit taken for noise (a warning).

    ``noise_estimation``: the result's (:attr:`~fgcal.records.result.CalibrationResult.noise_estimation`);
    ``used``: whether the solve kept the estimated sigmas (the cross-validated choice), None if not decided.
    """
    ne = noise_estimation
    if ne is None or not ne.declared:
        return Check("noise", SKIP, "the noise was not estimated")
    inflated = {g: ne.estimated[g] / d for g, d in ne.declared.items()
                if ne.identifiable.get(g, False) and d > 0 and ne.estimated[g] / d > NOISE_INFLATION_WARN}
    groups = ", ".join(f"{g} x{s:.2f}" for g, s in ((g, ne.estimated[g] / d) for g, d in ne.declared.items()))
    if not inflated:
        return Check("noise", PASS, f"estimated / declared sigma: {groups}", values={"scales": groups})
    what = ", ".join(f"the {g} sigma {s:.1f}x its declared value" for g, s in inflated.items())
    use = ("" if used is None else " (cross-validation kept the estimate)" if used else
           " (cross-validation kept the declared sigmas)")
    return Check("noise", WARN, f"estimated / declared sigma: {groups}",
                 f"the residuals put {what}: more likely a model misfit than noise{use}",
                 "fgcal select-model compares error models; a robot whose errors the model lacks (compliance, "
                 "gear errors) shows this way", {"inflated": inflated})


def intrinsics_fit(rms_px: float | None, corner_sigma_px: float, source: str) -> Check:
    """The intrinsics calibration's RMS against its corners' noise (fgcal-calibrated intrinsics only)."""
    if rms_px is None or not np.isfinite(rms_px):
        return Check("intrinsics", SKIP, f"intrinsics from {source}: no calibration RMS to check")
    limit = max(INTRINSICS_RMS_MIN_PX, INTRINSICS_RMS_FACTOR * corner_sigma_px)
    summary = f"intrinsics calibration RMS {rms_px:.3f} px (limit {limit:.2f} px for {corner_sigma_px:.2f} px corners)"
    if rms_px <= limit:
        return Check("intrinsics", PASS, summary, values={"rms_px": rms_px, "limit_px": limit})
    return Check("intrinsics", FAIL, summary,
                 f"the intrinsics calibration fits its own images at {rms_px:.2f} px RMS, "
                 f"{rms_px / corner_sigma_px:.1f}x its corners' noise: an image with wrong corners, or a lens the "
                 "camera model lacks",
                 "look at the per-image RMS of the intrinsics images (calibration.yaml), remove the bad ones, or "
                 "give a camera model that fits the lens", {"rms_px": rms_px, "limit_px": limit})


# ---------------------------------------------------------------------------------------------------------
# plausibility of the calibrated kinematics against the nominal robot

def _similarity(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Umeyama: (s, R, t) minimising Σ‖b − (s R a + t)‖² for point sets (m, 3)."""
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    A, B = a - ma, b - mb
    U, S, Vt = np.linalg.svd(B.T @ A / len(a))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    var_a = float(np.mean(np.sum(A * A, axis=1)))
    s = float(np.trace(np.diag(S) @ D) / var_a) if var_a > 0 else 1.0
    return s, R, mb - s * R @ ma


@dataclass(frozen=True)
class KinematicChange:
    """How far a calibrated robot's tool positions moved from the nominal robot's (see :func:`kinematic_change`).

    Attributes:
        rigid_mean_mm, rigid_max_mm: position change after the best base / tool registration [mm].
        scale: uniform scale of the calibrated tool positions relative to the nominal ones (1: none).
        scaled_mean_mm: position change left after also removing that scale [mm].
        reach_m: the nominal robot's reach (largest distance of a tool position from the base) [m].
    """

    rigid_mean_mm: float
    rigid_max_mm: float
    scale: float
    scaled_mean_mm: float
    reach_m: float


def kinematic_change(nominal: Any, calibrated: Any, Q: np.ndarray) -> KinematicChange | str:
    """The change between two robots' forward kinematics at the configurations ``Q``, free of the gauge.

    No camera or tracker measurement fixes where the base frame is or where on the flange the tool frame sits,
    so the calibrated robot is first registered to the nominal one (``FK_nom ≈ G · FK_cal · H``, rigid G, H);
    what is left is the kinematic change the calibration made. A similarity on the registered tool positions
    gives its uniform scale. Returns why not (a text) with fewer than 4 configurations or when the registration
    fails (e.g. tool orientations all about one axis: a laser-tracker series that holds the tool orientation).
    """
    from fgcal.solvers.core.handeye import handeye_eye_to_hand

    if len(Q) < 4:
        return f"too few configurations ({len(Q)} < 4)"
    A = calibrated.fk(calibrated.effective_joints(Q)) if hasattr(calibrated, "effective_joints") else calibrated.fk(Q)
    B = nominal.fk(Q)
    try:
        G, H_inv, _ = handeye_eye_to_hand(B, A, refine=True, sigma_position_m=1e-4, sigma_rotation_rad=1e-4)
    except Exception as exc:   # noqa: BLE001 - e.g. a degenerate motion: nothing to register
        return f"the base / tool registration to the nominal robot failed on these poses ({str(exc).splitlines()[0]})"
    H = np.linalg.inv(H_inv)
    pred = G @ A @ H
    d = np.linalg.norm(pred[:, :3, 3] - B[:, :3, 3], axis=1)
    a_pts = (A @ H)[:, :3, 3]
    s, R, t = _similarity(a_pts, B[:, :3, 3])
    ds = np.linalg.norm((s * a_pts @ R.T + t) - B[:, :3, 3], axis=1)
    reach = float(np.max(np.linalg.norm(B[:, :3, 3], axis=1)))
    return KinematicChange(float(1e3 * d.mean()), float(1e3 * d.max()), s, float(1e3 * ds.mean()), reach)


def plausibility(nominal: Any, calibrated: Any, Q: np.ndarray, tolerance: Mapping | None = None) -> list[Check]:
    """The calibrated robot against its nominal model: a ``plausibility`` check (and the uniform ``scale`` of the
    change, :func:`kinematic_scale`, as a check of its own).

    ``tolerance``: the robot file's ``calibration_tolerance`` (``position_mm``, ``scale``) or None for the
    defaults (max(PLAUSIBLE_POSITION_MM, PLAUSIBLE_REACH_FRACTION x reach), PLAUSIBLE_SCALE).
    """
    ch = kinematic_change(nominal, calibrated, np.asarray(Q, float))
    if isinstance(ch, str):
        return [Check("plausibility", SKIP, f"not compared with the nominal robot: {ch}")]
    tol = dict(tolerance or {})
    pos_tol = float(tol.get("position_mm", max(PLAUSIBLE_POSITION_MM, PLAUSIBLE_REACH_FRACTION * 1e3 * ch.reach_m)))
    name = getattr(nominal, "name", "the nominal robot")
    values = {"rigid_mean_mm": ch.rigid_mean_mm, "rigid_max_mm": ch.rigid_max_mm, "scale": ch.scale,
              "scaled_mean_mm": ch.scaled_mean_mm, "reach_m": ch.reach_m, "position_tolerance_mm": pos_tol}
    summary = (f"calibrated vs nominal {name} over the calibration poses: {ch.rigid_mean_mm:.2f} mm mean "
               f"({ch.rigid_max_mm:.2f} mm max) after base / tool registration (tolerance {pos_tol:.1f} mm)")
    if ch.rigid_mean_mm <= pos_tol:
        return [Check("plausibility", PASS, summary, values=values)]
    return [Check(
        "plausibility", FAIL, summary,
        f"the calibration moved the tool {ch.rigid_mean_mm:.1f} mm on average from where nominal {name} puts it "
        f"(tolerance {pos_tol:.1f} mm; {ch.scaled_mean_mm:.1f} mm after removing a uniform scale of "
        f"{ch.scale:.3f}): more than a real {name} deviates from its model — the robot file or the joint columns "
        "of samples.csv (order, units, rows) are probably not this robot's",
        "check that the robot file is this robot's (model, joint order, zero offsets), the joint columns of "
        "samples.csv, and the marker length and intrinsics; a tolerance for this robot can be set in its "
        "robot file (calibration_tolerance: {position_mm: ..., scale: ...})", values)]


def kinematic_scale(nominal: Any, calibrated: Any, Q: np.ndarray, tolerance: Mapping | None, hint: str) -> Check:
    """The uniform scale of the calibrated tool positions against the nominal robot's (measurements in metres,
    e.g. a tracker: a scale beyond PLAUSIBLE_SCALE means a wrong length unit or robot file)."""
    ch = kinematic_change(nominal, calibrated, np.asarray(Q, float))
    if isinstance(ch, str):
        return Check("scale", SKIP, f"not measured: {ch}")
    tol = float(dict(tolerance or {}).get("scale", PLAUSIBLE_SCALE))
    name = getattr(nominal, "name", "the nominal robot")
    summary = f"uniform scale of the calibrated robot against nominal {name}: {ch.scale:.4f} (tolerance ±{tol:g})"
    if abs(ch.scale - 1) <= tol:
        return Check("scale", PASS, summary, values={"scale": ch.scale, "tolerance": tol})
    return Check("scale", FAIL, summary,
                 f"every length of the calibrated robot is {100 * (ch.scale - 1):+.1f} % of nominal {name}'s: "
                 f"{hint} or the robot file is off, not the robot",
                 "check the measurement unit and that the robot file is this robot's", {"scale": ch.scale,
                                                                                       "tolerance": tol})


def target_scale(evidence: TargetScaleEvidence | None, tolerance: Mapping | None, hint: str) -> Check:
    """The printed target's scale as the robot's nominal dimensions see it (:func:`fgcal.solvers.core.choices.
    target_scale_evidence`: ``scale`` ± ``sigma``) against 1: fails when it is off by more than the tolerance
    (PLAUSIBLE_SCALE, or the robot file's ``calibration_tolerance.scale``) and by more than chance allows."""
    if evidence is None:
        return Check("scale", SKIP, "no target-scale solve")
    s, sig = float(evidence.scale), float(evidence.sigma)
    tol = float(dict(tolerance or {}).get("scale", PLAUSIBLE_SCALE))
    z = (s - 1.0) / sig if sig > 0 else float("inf")
    limit = float(_normal_quantile())
    values = {"scale": s, "sigma": sig, "z": z, "tolerance": tol, "z_limit": limit,
              "robot_dimension_sigma_m": evidence.robot_dimension_sigma_m}
    summary = (f"target scale against the robot's nominal dimensions: {s:.4f} ± {sig:.4f} (tolerance ±{tol:g}, "
               f"|z| {abs(z):.1f} of {limit:.1f})")
    if abs(s - 1.0) <= tol or abs(z) <= limit:
        return Check("scale", PASS, summary, values=values)
    return Check(
        "scale", FAIL, summary,
        f"the images and the robot's nominal dimensions disagree on the metric scale by {100 * (s - 1):+.1f} % "
        f"(± {100 * sig:.1f} %): {hint} is probably off by that much — the calibration absorbed it into the "
        "kinematics and the hand-eye",
        "measure the printed target (marker length / square size) and correct dataset.yaml; wrong focal lengths "
        "(fx, fy) can do the same: --estimate-intrinsics", values)


def _camera_kept(choice: Choice, rows: dict) -> Check:
    """The intrinsics check when the CV did not refute the declared camera (or did not run: why in ``choice.note``)."""
    return Check("intrinsics", PASS if rows else SKIP, "the declared camera: " + (
        "refining its intrinsics does not predict left-out calibration images better" if rows else
        choice.note), values={"rows": list(rows.values())})


def camera_refuted(choice: Choice, method: str) -> Check:
    """A declared camera against cross-validation (``choice``: the ``intrinsics``
    :class:`~fgcal.records.choices.Choice`): when refining the intrinsics predicts left-out calibration images
    better by more than one paired standard error, the declared camera is refuted — a failure for a method that
    keeps it (staged)."""
    rows = {r["candidate"]: r for r in choice.rows}
    if choice.chosen != "refined intrinsics" or len(rows) < 2:
        return _camera_kept(choice, rows)
    d, r = rows.get("declared camera", {}), rows["refined intrinsics"]
    summary = (f"left-out calibration images: {d.get('mean_px', float('nan')):.3f} px with the declared camera, "
               f"{r['mean_px']:.3f} px with refined intrinsics (paired SE {d.get('se_px', float('nan')):.3f} px)")
    return Check("intrinsics", FAIL, summary,
                 f"the images refute the declared camera: with refined intrinsics the left-out calibration images "
                 f"are predicted at {r['mean_px']:.3f} px instead of {d.get('mean_px', float('nan')):.3f} px "
                 f"({method} keeps the camera of dataset.yaml)",
                 "recalibrate the camera, or let the graph refine it: fgcal solve --method graph (the default "
                 "refines a refuted camera) or --estimate-intrinsics", {"rows": list(rows.values())})


def declared_camera(choice: Choice, camera_file: str = "dataset.yaml") -> Check:
    """Hand-eye-only graph: a declared camera that the calibration images refute by a wide margin.

    ``choice``: the ``intrinsics`` :class:`~fgcal.records.choices.Choice`
    (:func:`fgcal.solvers.hand_eye.hand_eye_only.intrinsics_cv`), whose
    refined row carries the paired per-image ratio declared / refined of the left-out RMS (geometric mean) and its
    lower confidence bound (``declared_over_refined[_lower]``, ``n_pairs``) and, when solved, each candidate's
    hand-eye 1σ
    (``hand_eye_sigma_mm``). The graph then uses refined intrinsics, but without joint readings the images of a
    hand-eye set fix the focal lengths only as well as the hand-eye translation along the optical axis (the two
    trade against each other): refined from the hand-eye images the result is several times less accurate than
    with a right camera (docs/trust.md: 4x on a rendered set, the same when refined from the true camera). So a
    camera the images refute by more than DECLARED_CAMERA_FAIL in the ratio *and* beyond chance (the ratio's
    one-sided CONFIDENCE lower bound above 1, as the scale check's "off by > 0.5 % and by > 3.1 σ") is a wrong
    camera file, not a small misfit: a failure. A refutation the CV acted on that is smaller is a warning."""
    rows = {r["candidate"]: r for r in choice.rows}
    ref, dec = rows.get("refined intrinsics", {}), rows.get("declared camera", {})
    if choice.chosen != "refined intrinsics" or "declared_over_refined_lower" not in ref:
        return _camera_kept(choice, rows)
    ratio, lower, n = (float(ref["declared_over_refined"]), float(ref["declared_over_refined_lower"]),
                       int(ref["n_pairs"]))
    sig_d, sig_r = dec.get("hand_eye_sigma_mm") or {}, ref.get("hand_eye_sigma_mm") or {}
    precision = "".join(f"; {k} 1σ {sig_r[k]:.2g} mm with refined intrinsics vs {sig_d[k]:.2g} mm with the declared "
                        "camera" for k in sig_r if k in sig_d)
    values = {"rows": list(rows.values()), "ratio": ratio, "ratio_lower_bound": lower, "n_pairs": n,
              "confidence": CONFIDENCE, "fail_above": DECLARED_CAMERA_FAIL}
    summary = (f"left-out calibration images: {dec.get('mean_px', float('nan')):.3f} px with the camera of "
               f"{camera_file}, {ref['mean_px']:.3f} px with intrinsics refined from the hand-eye images "
               f"(x{ratio:.2f} per image, at least x{lower:.2f} at {100 * CONFIDENCE:.1f} %){precision}")
    advice = (f"check fx, fy, cx, cy and the distortion in {camera_file} (camera:) against this camera, or let "
              "fgcal calibrate it from board images: leave camera: out of dataset.yaml, declare calibration_board: "
              "and put 10–20 images of it in calibration/, then solve again")
    if not (ratio > DECLARED_CAMERA_FAIL and lower > 1.0):
        return Check("intrinsics", WARN, summary, "the calibration images prefer intrinsics refined from them to the "
                     f"camera of {camera_file} (x{ratio:.2f}); the result uses the refined intrinsics, which the "
                     "hand-eye images alone determine less well than a calibrated camera", advice, values)
    return Check("intrinsics", FAIL, summary,
                 f"the images refute the camera of {camera_file}: with intrinsics refined from them the left-out "
                 f"calibration images are predicted at {ref['mean_px']:.3f} px instead of "
                 f"{dec.get('mean_px', float('nan')):.3f} px (x{ratio:.1f}); refined from hand-eye images alone "
                 "the focal lengths trade against the hand-eye translation, so the result is not accurate", advice,
                 values)


def lens_model(warning: str) -> Check:
    """The intrinsics stage's lens-model cross-validation (fgcal.solvers.camera.lens_model_selection): a lens model kept
    although the calibration images prefer another one by far is a failure (the verdict's, not only a warning)."""
    if not warning:
        return Check("lens_model", PASS, "the lens model is not refuted by the intrinsics images")
    return Check("lens_model", FAIL, "the intrinsics images refute the lens model", warning,
                 "solve with the lens model they prefer (--camera-model NAME, or --camera-model auto)")


def _normal_quantile() -> float:
    from scipy.special import ndtri

    return float(ndtri(CONFIDENCE))


# ---------------------------------------------------------------------------------------------------------
# camera datasets with joint readings (staged and graph)

def _mean_squares(res: Mapping[int, np.ndarray], names: Sequence[str]) -> dict[str, float]:
    return {names[i]: float(np.mean(np.sum(r * r, axis=1))) for i, r in res.items() if len(r)}


def pose_floor_ms(result: Any, problem: Any, images: Sequence[int]) -> dict[str, float]:
    """image name -> mean squared residual [px²] of each image under its own best pose (PnP, weighted by the
    corner sigmas) with the result's marker map and camera: what no kinematic model can beat."""
    from fgcal.vision.observations import DROPPED_SIGMA_PX
    from fgcal.vision.pnp import pnp_marker_map

    cam = result.camera if result.camera is not None else problem.camera
    out = {}
    for i in images:
        o = problem.observations[i]
        use = (o.sigma_px < DROPPED_SIGMA_PX).all(axis=1) & np.isin(o.marker_ids, result.marker_map.ids)
        if not use.any():
            continue
        p = pnp_marker_map(o.marker_ids[use], o.corners_px[use], result.marker_map, cam, sigma_px=o.sigma_px[use])
        if p.ok and len(p.residuals_px):
            out[problem.image_names[i]] = float(np.mean(np.sum(p.residuals_px ** 2, axis=1)))
    return out


def _best_pose_floor(pnp_ms: Mapping[str, float], pred_ms: Mapping[str, float]) -> dict[str, float]:
    """The per-image floor: a free pose cannot fit worse than the predicted one, so a PnP that did (a planar
    board's mirrored pose, a local minimum) is replaced by the prediction's residual (logged)."""
    out = {}
    for k, v in pnp_ms.items():
        out[k] = min(v, pred_ms.get(k, v))
        if v > 1.5 * out[k]:
            log.info("kinematic-fit floor of %s: its PnP pose (%.3g px RMS) is worse than the prediction's "
                     "(%.3g px RMS); the prediction is kept", k, v ** 0.5, out[k] ** 0.5)
    return out


def camera_checks(result: Any, problem: Any, cv_ms: Mapping[str, float] | None = None) -> list[Check]:
    """Every check a joint-reading camera calibration (staged or graph) affords (see module doc).

    ``cv_ms``: image name -> mean squared residual [px²] of the calibration images predicted by the
    cross-validation folds that left them out (the held-out reference when the solve ran a CV; else the
    calibration images' in-sample prediction is). [] for a result that did not converge or has no robot.
    """
    if not result.converged or result.robot is None or result.marker_map is None:
        return []
    from fgcal.solvers.camera.evaluate import prediction_residuals

    cal, val = problem.images_of(calibration=True), problem.images_of(calibration=False)
    names = problem.image_names
    pred_cal = _mean_squares(prediction_residuals(result, problem, cal), names)
    checks = []
    if len(val):
        pred_val = _mean_squares(prediction_residuals(result, problem, val), names)
        ref, what = (cv_ms, "cross-validation on the calibration images") if cv_ms else \
            (pred_cal, "the calibration images predicted the same way")
        checks.append(held_out(pred_val, ref, what, "px"))
    else:
        checks.append(Check("held_out", SKIP, "no validation images"))
    checks.append(kinematic_fit(pred_cal, _best_pose_floor(pose_floor_ms(result, problem, cal), pred_cal)))
    Q = problem.joints[np.unique(problem.config_of_image[cal])] if len(cal) else problem.joints[:0]
    mm = problem.marker_map
    hint = (f"the marker length ({mm.marker_length:g} m)" if mm.points_per_feature == 4 else
            f"the board's square length ({mm.marker_length:g} m)")
    if result.robot is not None and result.robot_nominal is not None:
        tol = (getattr(result.robot_nominal, "extra", None) or {}).get("calibration_tolerance")
        checks += plausibility(result.robot_nominal, result.robot, Q, tol)
        checks.append(target_scale(result.target_scale_evidence, tol, hint))
    ne = result.noise_estimation
    checks.append(noise_inflation(ne, None if ne is None else ne.used))
    if getattr(problem, "camera_sigma", None) is not None:
        checks.append(intrinsics_fit(getattr(problem, "camera_rms_px", None), problem.pixel_sigma_px,
                                     "fgcal's calibration from the calibration images"))
        checks.append(lens_model(getattr(problem, "camera_warning", "")))
    return checks


# ---------------------------------------------------------------------------------------------------------
# laser-tracker (measurement) datasets

def tracker_checks(result: Any, Q_cal: np.ndarray, calibration_mm: Mapping[str, float],
                   validation_mm: Mapping[str, float] | None, cv_mm: Mapping[str, float] | None = None) -> list[Check]:
    """The checks of a tracker result: held-out rows (row label -> position error [mm] of the validation rows
    predicted from their readings) against the calibration rows' (their cross-validated errors ``cv_mm`` when the
    solve ran a CV, else their in-sample errors), the calibrated robot against its nominal model, the noise."""
    checks = []
    if validation_mm:
        val = {k: float(v) ** 2 for k, v in validation_mm.items()}
        ref, what = ((cv_mm, "cross-validation on the calibration rows") if cv_mm else
                     (calibration_mm, "the calibration rows"))
        checks.append(held_out(val, {k: float(v) ** 2 for k, v in ref.items()}, what, "mm", "rows"))
    else:
        checks.append(Check("held_out", SKIP, "no validation rows"))
    if result.robot_nominal is not None:
        tol = (getattr(result.robot_nominal, "extra", None) or {}).get("calibration_tolerance")
        checks += plausibility(result.robot_nominal, result.robot, Q_cal, tol)
        checks.append(kinematic_scale(result.robot_nominal, result.robot, Q_cal, tol, "the tracker's length unit"))
    ne = result.noise_estimation
    checks.append(noise_inflation(ne, None if ne is None else ne.used))
    return checks


def failed(checks: Sequence[Check]) -> list[Check]:
    return [c for c in checks if c.status == FAIL]


def warned(checks: Sequence[Check]) -> list[Check]:
    return [c for c in checks if c.status == WARN]


__all__ = ["CONFIDENCE", "FAIL", "PASS", "SKIP", "WARN", "Check", "KinematicChange", "RatioBound", "failed",
           "held_out", "intrinsics_fit", "kinematic_change", "kinematic_fit", "kinematic_scale", "noise_inflation",
           "plausibility", "rms_ratio_bound", "target_scale", "warned"]
