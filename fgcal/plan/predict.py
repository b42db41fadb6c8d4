"""What a chosen set of poses predicts: validation tool-position error, observability indices, and which
parameters no pose in the cell can determine.

Predicted validation error: :mod:`fgcal.solvers.core.prediction` (what
:func:`fgcal.solvers.camera.evaluate.tool_pose_errors`
measures on simulated data, the same quantity ``fgcal solve`` predicts from its own covariance), here from the
covariance of the planned poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgcal.kinematics.error_model import ErrorModel
from fgcal.plan.cell import PlanCell
from fgcal.plan.information import DesignSpace, ParameterModel
from fgcal.records.identifiability import Identifiability
from fgcal.solvers.camera.graph import GraphOptions
from fgcal.solvers.core import prediction
from fgcal.vision.observations import ImageCorners


def validation_error_maps(cell: PlanCell, model: ParameterModel, Q_cal: np.ndarray, Q_val: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray]:
    """(E (V, 3, p), N (V, 3, n)): validation tool-position error per model parameter (registration removed)
    and per validation joint-reading error (:func:`fgcal.solvers.core.prediction.validation_error_maps`)."""
    return prediction.validation_error_maps(cell.robot, model.jacobian, Q_cal, Q_val)


def model_covariance(space: DesignSpace, info_z: np.ndarray) -> np.ndarray:
    """(p, p) covariance of the model parameters from the information in gauge-free coordinates."""
    cov_z = np.linalg.inv(info_z)
    cov = space.U @ cov_z @ space.U.T
    p = space.n_model
    return (cov[:p, :p] + cov[:p, :p].T) / 2


def a_weight(space: DesignSpace, E: np.ndarray) -> np.ndarray:
    """(r, r) W with tr(W Σ_z) = mean over validation configurations of E[‖E_v δθ‖²] [m²]."""
    p = space.n_model
    Wm = np.einsum("vip,viq->pq", E, E) / len(E)
    Up = space.U[:p]
    return Up.T @ Wm @ Up


def observability_indices(space: DesignSpace, data_info_z: np.ndarray, n_poses: int) -> dict:
    """Classical observability indices of a pose set (Sun & Hollerbach's O1..O5) from the singular values σ of
    its whitened Jacobian, with every parameter scaled by its prior std (dimensionless; gauge removed).

    O1 = (∏σ)^(1/L)/√m (Borm & Menq), O2 = σ_min/σ_max (Driels & Pathre), O3 = σ_min (Nahvi),
    O4 = σ_min²/σ_max (noise amplification, Nahvi & Hollerbach), O5 = 1/Σ(1/σ) (Sun & Hollerbach).
    """
    sig = space.prior_sigma
    info = sig[:, None] * (space.U @ data_info_z @ space.U.T) * sig[None, :]
    w = np.sort(np.linalg.eigvalsh((info + info.T) / 2))[::-1][: space.U.shape[1]]
    s = np.sqrt(np.clip(np.sort(w)[::-1], 0, None))
    L = len(s)
    with np.errstate(divide="ignore"):
        o1 = float(np.exp(np.mean(np.log(s))) / np.sqrt(n_poses)) if s[-1] > 0 else 0.0
        o5 = float(1.0 / np.sum(1.0 / s)) if s[-1] > 0 else 0.0
    return {"O1": o1, "O2": float(s[-1] / s[0]), "O3": float(s[-1]), "O4": float(s[-1] ** 2 / s[0]),
            "O5": o5, "n_parameters": L, "sigma_max": float(s[0]), "sigma_min": float(s[-1])}


def unobservable(space: DesignSpace, total_info_z: np.ndarray, rcond: float = 1e-6) -> Identifiability:
    """Which parameter directions no configuration of the candidate pool determines (gauge removed).

    Eigen-analysis of the column-equilibrated information of all candidates together; directions with a
    singular value below ``rcond`` of the largest are named in θ (model + hand-eye) coordinates.
    """
    d = np.sqrt(np.clip(np.diag(total_info_z), 1e-300, None))
    w, V = np.linalg.eigh(total_info_z / d[:, None] / d[None, :])
    order = np.argsort(w)[::-1]
    s = np.sqrt(np.clip(w[order], 0, None))
    V = V[:, order]
    keep = s > rcond * s[0]
    null = (space.U @ (V[:, ~keep] / d[:, None])).T
    if len(null):
        null /= np.linalg.norm(null, axis=1, keepdims=True)
    rank = int(keep.sum())
    cond = float(s[0] / s[keep][-1]) if rank else float("inf")
    return Identifiability(len(s), rank, s, cond, rcond, null, space.names)


@dataclass(frozen=True)
class GraphPrediction:
    """The joint graph's Cramér–Rao covariance of a pose set at the nominal cell (marker map estimated)."""

    cov_model: np.ndarray   # (p, p) of the error model's parameters (poe: the 6n twists)
    n_parameters: int


def graph_covariance(cell: PlanCell, Q: np.ndarray, visible: np.ndarray, corners_px: np.ndarray,
                     estimate_marker_map: bool = True, model: str = "poe") -> GraphPrediction:
    """Covariance of the error model's parameters in the joint graph (:func:`fgcal.solvers.camera.crb.crb_covariance`;
    ``poe``: the twists) for poses Q observed as predicted (noise-free corners at the nominal cell), marker map
    included: the planner's exact check."""
    from fgcal.records.problem import VisionProblem
    from fgcal.solvers.camera.crb import crb_covariance

    ids = np.array(cell.marker_map.ids)
    obs = [ImageCorners(ids[v], c[v], np.repeat(cell.corner_sigmas(c[v])[:, None], c.shape[1], axis=1))
           for v, c in zip(visible, corners_px, strict=True)]
    b, t = cell.setup.hand_eye_names
    m = len(Q)
    truth = {"robot": cell.robot, b: cell.X_base_side, t: cell.X_tool_side,
             "markers": cell.marker_map.T_target_marker, "joints": np.asarray(Q, float), "camera": cell.camera}
    problem = VisionProblem(cell.setup, cell.robot, cell.camera, cell.marker_map, [f"p{k}" for k in range(m)],
                            np.arange(m), np.asarray(Q, float), np.ones(m, bool), obs,
                            joint_sigma_rad=cell.joint_sigma_rad, pixel_sigma_px=cell.pixel_sigma_px,
                            initial=dict(cell.hand_eye), truth=truth)
    cov, _ = crb_covariance(problem, GraphOptions(estimate_intrinsics=False, estimate_marker_map=estimate_marker_map,
                                                  model=model))
    p = ErrorModel.from_name(model, cell.robot).n_params   # poe: the 6n twists
    return GraphPrediction(cov[:p, :p], len(cov))
