"""The measurements of a drift check as the calibration predicts them: whitened residuals and their covariance.

A :class:`CheckData` holds, for one check set scored against one calibration (:class:`CalibrationResult`):

* ``residual(chain)``: the whitened residuals (M,) of the check measurements predicted by a (possibly changed)
  :class:`~fgcal.solvers.drift.drift_hypotheses.Chain` — corner reprojections [px / σ] of a camera check
  (:func:`fgcal.factors.reprojection.reprojection_residual`), probe pose errors of a tracker check
  (:func:`fgcal.factors.tracker.tracker_residual`);
* ``noise`` U (M, r): what those residuals scatter by when nothing changed, ``C = I + U Uᵀ`` — the measurement
  noise (identity after whitening by the calibration's own noise: its estimated corner sigma, its tracker
  whitening), the encoder noise of the check's joint readings (``σ_q J_q,b`` per pose) and the calibration's
  parameter uncertainty (``J_θ Σ_θ^½``, Σ_θ from the result's 1σ and correlation, mapped name by name onto
  analytic Jacobians). Kept as a low-rank factor: a tracker series has thousands of residuals;
* ``nuisance``: what is refitted in every hypothesis (a tracker's base: it is placed anew for every series).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from fgcal.errors import InputError
from fgcal.factors.projection import INTRINSICS_NAMES, intrinsics_vector
from fgcal.factors.reprojection import ChainState, CornerBatch, chain_points, reprojection_residual
from fgcal.factors.tracker import tracker_residual, whitening
from fgcal.io.dataset import Kind
from fgcal.kinematics.chain import prefix_products
from fgcal.kinematics.lie import exp_se3
from fgcal.kinematics.setup import MeasurementType, get_measurement_type
from fgcal.records.result import CalibrationResult
from fgcal.solvers.drift.drift_hypotheses import Chain, Hypothesis
from fgcal.vision.observations import ImageCorners

log = logging.getLogger(__name__)

_POSE = ("rx_rad", "ry_rad", "rz_rad", "x_m", "y_m", "z_m")


@dataclass
class CheckData:
    """A check set against a calibration (module docstring).

    Attributes:
        chain: the calibration's chain. residual: ``f(chain) -> (M,)`` whitened residuals.
        noise: (M, r) U with ``C = I + U Uᵀ`` the covariance of the residuals when nothing changed.
        nuisance: refitted in every hypothesis (or None).
        sigma: (M,) the whitening of each residual (raw units per whitened unit); unit: (M,) the raw unit of each
            residual (``px``; a tracker's ``mrad`` rotation and ``mm`` position rows).
        pose_of_row: (M,) the check pose (configuration) of each residual; n_poses: poses with measurements.
        covariance_source: what went into ``noise``; notes: what the check could not use.
        parameter_columns: the analytic ∂residual/∂θ of each calibration parameter propagated (by name).
    """

    chain: Chain
    residual: Callable[[Chain], np.ndarray]
    noise: np.ndarray
    nuisance: Hypothesis | None
    sigma: np.ndarray
    unit: np.ndarray
    pose_of_row: np.ndarray
    n_poses: int
    covariance_source: str
    notes: list[str] = field(default_factory=list)
    parameter_columns: dict[str, np.ndarray] = field(default_factory=dict, repr=False)


def chain_of(result: CalibrationResult) -> Chain:
    """The :class:`Chain` of a result (its calibrated robot, hand-eye or tracker frames, intrinsics)."""
    if result.robot is None:
        raise InputError("a drift check needs a calibrated robot (this result is hand-eye only: no robot)")
    names = ("T_tracker_base", "T_tool_probe") if result.setup is None else result.setup.hand_eye_names
    missing = [k for k in names if k not in result.transforms]
    if missing:
        raise InputError(f"the calibration has no {missing}: it cannot predict the check measurements")
    r = result.robot
    intr = None if result.camera is None or result.kind is Kind.TRACKER else intrinsics_vector(result.camera)
    return Chain(r.twists, r.T_home, np.zeros(r.n_joints), result.transforms[names[0]], result.transforms[names[1]],
                 intr)


# ---- the calibration's parameter covariance ----------------------------------------------------------------
def parameter_covariance(result: CalibrationResult) -> np.ndarray | None:
    """Σ_θ of the result's parameters (1σ x correlation x 1σ), or None when it has no finite 1σ."""
    s = np.asarray(result.parameter_sigmas, float)
    if not len(s) or not np.all(np.isfinite(s)):
        return None
    R = result.correlation if result.correlation is not None else np.eye(len(s))
    R = np.where(np.isfinite(R), R, 0.0)
    return s[:, None] * R * s[None, :]


def _kinematic_block(result: CalibrationResult, Q_readings: np.ndarray
                     ) -> tuple[list[str], np.ndarray, np.ndarray | None] | None:
    """(kinematic parameter names, ∂ξ/∂θ (6n, p), ∂q_eff/∂θ (B, n, p) at the readings or None) of the result's error
    model (poe: the twists themselves); None when the chart cannot be rebuilt (no nominal robot, unknown model, or
    it does not reproduce the calibrated robot)."""
    nominal, model = result.robot_nominal, result.error_model
    if nominal is None or model is None:
        return None
    Q = np.atleast_2d(Q_readings)
    if model.free_twists:
        names = [f"{j}.{c}" for j in nominal.joint_names for c in ("wx", "wy", "wz", "vx", "vy", "vz")]
        if not set(names) <= set(result.parameter_names):
            return None
        return names, np.eye(6 * nominal.n_joints), None
    names = model.parameter_names(nominal)
    if not set(names) <= set(result.parameter_names):
        return None
    idx = [result.parameter_names.index(n) for n in names]
    delta = np.asarray(result.parameter_values, float)[idx]
    fk_chart = prefix_products(model.twists(nominal, delta), model.effective_joints(nominal, delta, Q))[:, -1] \
        @ nominal.T_home
    if np.abs(fk_chart - result.robot.fk(Q)).max() > 1e-8:
        log.info("drift check: the %s chart does not reproduce the calibrated robot; its covariance is not used",
                 model.name)
        return None
    return names, model.twist_jacobian(nominal, delta), model.joint_parameter_jacobian(nominal, delta, Q)


def _propagated(result: CalibrationResult, columns: dict[str, np.ndarray], rows: int,
                ignore: tuple[str, ...] = ()) -> tuple[np.ndarray, str]:
    """U (rows, r) with ``U Uᵀ = J_θ Σ_θ J_θᵀ`` over the parameters with a known column, and a note on what was
    used."""
    cov = parameter_covariance(result)
    if cov is None:
        return np.zeros((rows, 0)), "noise only: the calibration has no parameter covariance"
    names = result.parameter_names
    use = [k for k, n in enumerate(names) if n in columns]
    left = [n for n in names if n not in columns and not n.startswith(ignore)]
    G = np.column_stack([columns[names[k]] for k in use]) if use else np.zeros((rows, 0))
    w, V = np.linalg.eigh(cov[np.ix_(use, use)])
    keep = w > 1e-14 * max(float(w.max(initial=0.0)), 1e-300)
    note = f"noise + the calibration's covariance ({len(use)} parameters)"
    if left:
        note += f"; {len(left)} parameter(s) not propagated ({', '.join(left[:3])}{', ...' if len(left) > 3 else ''})"
    return G @ (V[:, keep] * np.sqrt(w[keep])), note


def _name_columns(prefix: str, block: np.ndarray) -> dict[str, np.ndarray]:
    return {f"{prefix}.{c}": block[:, k] for k, c in enumerate(_POSE)}


# ---- camera checks -----------------------------------------------------------------------------------------
def calibrated_markers(result: CalibrationResult) -> np.ndarray:
    """Marker ids whose pose the calibration knows: all of its map when it held the map fixed (no marker
    parameters) or the target is a rigid board; else the reference marker and those it estimated."""
    mm = result.marker_map
    est = {int(n.split(".", 1)[0][6:]) for n in result.parameter_names
           if n.startswith("marker") and n.split(".", 1)[0][6:].isdigit()}
    if not est or mm.rigid:
        return np.asarray(mm.ids, int)
    return np.array(sorted(est | {int(mm.reference_marker)}), int)


def camera_check_data(result: CalibrationResult, problem, corner_scale: float, joint_sigma_rad: float,
                      with_noise: bool = True) -> CheckData:
    """The check set of a :class:`~fgcal.records.problem.VisionProblem` (every configuration, both splits) against a
    camera calibration. ``corner_scale``: the calibration's estimated / declared corner sigma (multiplies each
    corner's sigma); ``joint_sigma_rad``: its encoder noise; ``with_noise=False``: leave ``noise`` empty (the
    planner of check poses needs only the residual function)."""
    setup = result.setup
    chain = chain_of(result)
    mm = result.marker_map
    if mm is None:
        raise InputError("the calibration has no marker map: it cannot predict the check's corners")
    notes: list[str] = []
    known = calibrated_markers(result)
    configs = sorted({int(c) for c, o in zip(problem.config_of_image, problem.observations, strict=True)
                      if np.isin(o.marker_ids, known).any()})
    slot = {c: s for s, c in enumerate(configs)}
    images, slots = [], []
    left = set()
    for c, o in zip(problem.config_of_image, problem.observations, strict=True):
        keep = np.isin(o.marker_ids, known)
        if keep.any():
            images.append(ImageCorners(o.marker_ids[keep], o.corners_px[keep], o.sigma_px[keep] * corner_scale))
            slots.append(slot[int(c)])
        left |= {int(m) for m in o.marker_ids[~keep]}
    if left:
        notes.append(f"marker(s) {sorted(left)} left out: the calibration did not estimate their pose (its map holds "
                     "them at their nominal pose, off by the target's build error)")
    if not images:
        raise InputError("no check image shows a marker of the calibration's target")
    local = mm.feature_points_local()
    batch = CornerBatch.from_images(images, local, slots)
    Q_read = problem.joints[configs]
    Q_eff = result.robot.effective_joints(Q_read)
    T_m = np.stack([mm.T_target_marker[int(m)] for m in batch.marker_ids])

    def state(c: Chain) -> ChainState:
        cam, tgt = setup.split(c.X_base, c.X_tool)
        return ChainState(c.twists, c.T_home, Q_eff + c.offsets[None], cam, tgt, T_m, c.intrinsics, 1.0)

    p_cam, _ = chain_points(state(chain), batch, setup, jacobians=False)
    front = p_cam[:, 2] > 1e-3
    if not front.all():      # corners the calibration puts behind the camera cannot be scored
        notes.append(f"{int((~front).sum())} corner(s) predicted behind the camera left out")
        batch = replace(batch, config_slot=batch.config_slot[front], marker_index=batch.marker_index[front],
                        corner_local=batch.corner_local[front], uv=batch.uv[front], sigma=batch.sigma[front])

    def residual(c: Chain) -> np.ndarray:
        return reprojection_residual(state(c), batch, setup)[0]

    sigma = np.repeat(batch.sigma, 2)
    if not with_noise:
        return CheckData(chain, residual, np.zeros((len(sigma), 0)), None, sigma, np.full(len(sigma), "px"),
                         np.repeat(batch.config_slot, 2), len(configs), "not computed", sorted(set(notes)))
    e, J = reprojection_residual(state(chain), batch, setup, jacobians=True)
    rows = len(e)
    enc = joint_sigma_rad * np.concatenate(list(J["q"]), axis=1)          # (rows, B n): σ_q J_q,b per pose
    columns = {**_name_columns(setup.camera_side, J["cam_side"]), **_name_columns(setup.target_side, J["target_side"])}
    for m in mm.ids:                     # a marker the check does not see does not move its predictions
        columns.update(_name_columns(f"marker{int(m)}", np.zeros((rows, 6))))
    for k, m in enumerate(batch.marker_ids):
        columns.update(_name_columns(f"marker{int(m)}", J["markers"][k]))
    columns.update({n: J["intrinsics"][:, k] for k, n in enumerate(INTRINSICS_NAMES)})
    columns["target_scale"] = J["scale"][:, 0]
    kin = _kinematic_block(result, Q_read)
    if kin is not None:
        names, D_twist, D_joint = kin
        block = J["twists"] @ D_twist
        if D_joint is not None:
            block = block + np.einsum("brn,bnp->rp", J["q"], D_joint)
        columns.update(dict(zip(names, block.T, strict=True)))
    prop, source = _propagated(result, columns, rows)
    return CheckData(chain, residual, np.hstack([enc, prop]), None, sigma, np.full(rows, "px"),
                     np.repeat(batch.config_slot, 2), len(configs),
                     f"corner noise x{corner_scale:.3g} + encoder {joint_sigma_rad:.2g} rad + {source}",
                     sorted(set(notes)), columns)


# ---- tracker checks ----------------------------------------------------------------------------------------
def _base_nuisance() -> Hypothesis:
    def apply(c: Chain, eta: np.ndarray) -> Chain:
        return replace(c, X_base=c.X_base @ exp_se3(eta))

    return Hypothesis("tracker_base", "nuisance", "the tracker base (refitted for every series)",
                      tuple(f"T_tracker_base.{p}" for p in _POSE), ("rad",) * 3 + ("m",) * 3, apply)


def tracker_check_data(result: CalibrationResult, Q: np.ndarray, measured: np.ndarray, kind: MeasurementType | str,
                       sigma_xyz: float, sigma_rot: float) -> CheckData:
    """Tracker rows (joint readings (m, n), probe poses (m, 4, 4) or points (m, 3) in the tracker frame [m])
    against a tracker calibration; the tracker base is refitted first (a new placement) and stays a nuisance of
    every hypothesis. ``kind``: a :class:`MeasurementType` or its spelling; ``sigma_xyz`` [m], ``sigma_rot`` [rad]:
    the calibration's whitening."""
    from fgcal.solvers.tracker.tracker import initial_tracker_base

    kind = get_measurement_type(kind)
    chain = chain_of(result)
    Q = np.asarray(Q, float)
    Q_eff = result.robot.effective_joints(Q)
    w = whitening(kind, sigma_xyz, sigma_rot)
    d = len(w)

    def residual(c: Chain) -> np.ndarray:
        return tracker_residual(c.twists, c.T_home, Q_eff + c.offsets[None], c.X_base, c.X_tool, measured, kind,
                                w)[0]

    nuisance = _base_nuisance()
    X_b = initial_tracker_base(result.robot, Q, measured, chain.X_tool, count=None)
    chain = replace(chain, X_base=X_b)
    for _ in range(10):           # Gauss-Newton on the base alone (it moved between series: not a small change)
        e, J = tracker_residual(chain.twists, chain.T_home, Q_eff + chain.offsets[None], chain.X_base, chain.X_tool,
                                measured, kind, w, jacobians=True)
        step = np.linalg.lstsq(J["base"], -e, rcond=None)[0]
        chain = nuisance.apply(chain, step)
        if np.linalg.norm(step) < 1e-12:
            break
    e, J = tracker_residual(chain.twists, chain.T_home, Q_eff + chain.offsets[None], chain.X_base, chain.X_tool,
                            measured, kind, w, jacobians=True)
    rows = len(e)
    columns = _name_columns("T_tool_probe", J["probe"])
    kin = _kinematic_block(result, Q)
    if kin is not None:
        names, D_twist, D_joint = kin
        block = J["twists"] @ D_twist
        if D_joint is not None:                                          # each row's own joints
            block = block + np.einsum("idn,inp->idp", J["q"], D_joint).reshape(rows, -1)
        columns.update(dict(zip(names, block.T, strict=True)))
    prop, source = _propagated(result, columns, rows, ignore=("T_tracker_base.",))
    sigma = np.tile(1e3 / w, len(Q))                                     # [mrad] rotation rows, [mm] position rows
    unit = np.tile(["mrad"] * 3 + ["mm"] * 3 if kind is MeasurementType.POSE else ["mm"] * 3, len(Q))
    return CheckData(chain, residual, prop, nuisance, sigma, unit,
                     np.repeat(np.arange(len(Q)), d), len(Q),
                     f"tracker whitening {1e3 * sigma_xyz:.3g} mm / {1e3 * sigma_rot:.3g} mrad + {source}",
                     parameter_columns=columns)


__all__ = ["CheckData", "camera_check_data", "chain_of", "parameter_covariance", "tracker_check_data"]
