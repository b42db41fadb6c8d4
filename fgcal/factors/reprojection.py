"""Reprojection of marker corners through the whole kinematic chain, for a batch of images at once.

Eye-to-hand:  p_cam = T_base_cam⁻¹ · FK(q; ξ) · T_tool_target · T_target_marker · c
Eye-in-hand:  p_cam = T_tool_cam⁻¹ · FK(q; ξ)⁻¹ · T_base_target · T_target_marker · c

A factor holds the corners of a small batch of images (one Python call per batch, vectorised over every
corner); each corner is whitened by its own sigma [px] and passed through a per-corner robust loss
(:mod:`fgcal.factors.robust`), so a bad corner does not down-weight its image. Pose blocks use GTSAM's right
perturbation ``T ⊕ δ = T · Exp(δ)``, ``δ = [ω, v]``; twist and joint blocks are additive.
:func:`reprojection_residual` is pure numpy and is checked against central differences in the tests.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from fgcal.factors.robust import whitened_reprojection
from fgcal.kinematics.chain import identification_jacobian, prefix_products, space_jacobian
from fgcal.kinematics.lie import skew
from fgcal.kinematics.setup import EYE_TO_HAND, Setup
from fgcal.vision.observations import FEATURE_KINDS, ImageCorners


@dataclass(frozen=True)
class CornerBatch:
    """The corners of B images flattened to K corners.

    Attributes:
        n_images: B, the number of configuration slots (rows of ``ChainState.Q``).
        marker_ids: (M,) the markers seen in the batch; config_slot: (K,) configuration slot 0..B-1 of each
        corner (its row of ``ChainState.Q``); marker_index: (K,) index into ``marker_ids`` (and into
        ``ChainState.T_target_marker``); corner_local: (K, 3) corner in its marker frame [m];
        uv: (K, 2) measured pixels; sigma: (K,) noise [px]; kind: (K,) each corner's feature kind
        (:data:`fgcal.vision.observations.FEATURE_KINDS`); scale_offset: (K, 3) each corner's offset from its
        ArUco marker's centre in the target frame [m] (ChArUco ``features: both`` marker corners,
        :func:`fgcal.vision.boards.marker_corner_offsets`; 0 for saddle corners), what
        ``ChainState.marker_corner_scale`` moves; None: no marker-corner scale.
    """

    n_images: int
    marker_ids: np.ndarray
    config_slot: np.ndarray
    marker_index: np.ndarray
    corner_local: np.ndarray
    uv: np.ndarray
    sigma: np.ndarray
    kind: np.ndarray | None = None
    scale_offset: np.ndarray | None = None

    @staticmethod
    def from_images(images: Sequence[ImageCorners], corners_local: np.ndarray,
                    config_slot: Sequence[int] | None = None) -> CornerBatch:
        """Flatten images (each (k_b, P) corners) with the (P, 3) feature template (P = 4 marker corners,
        P = 1 for a saddle corner: the template is the feature frame's origin).

        ``config_slot[b]`` is the row of ``ChainState.Q`` image b was taken at (default: b); repeated
        frames of one configuration share a slot.
        """
        marker_ids = [np.asarray(o.marker_ids, int) for o in images]
        all_ids = np.concatenate(marker_ids)
        ids = np.unique(all_ids)
        slots = np.arange(len(images)) if config_slot is None else np.array([int(c) for c in config_slot], int)
        if len(slots) != len(images):
            raise ValueError(f"CornerBatch.from_images: {len(images)} images but {len(slots)} configuration slots")
        P = len(corners_local)
        counts = np.array([len(m) for m in marker_ids], int)
        if all(o.kind is None for o in images):
            kind = np.full(len(all_ids), FEATURE_KINDS[0], dtype=object)
        else:
            kind = np.concatenate([o.kinds().astype(object) for o in images])
        n_corners = P * len(all_ids)
        return CornerBatch(int(slots.max()) + 1, ids, np.repeat(slots, P * counts),
                           np.repeat(np.searchsorted(ids, all_ids), P),
                           np.tile(corners_local, (n_corners // P, 1)),
                           np.concatenate([np.asarray(o.corners_px, float).reshape(-1, 2) for o in images]),
                           np.concatenate([np.asarray(o.sigma_px, float).reshape(-1) for o in images]),
                           np.repeat(kind, P))

    @staticmethod
    def concatenate(batches: Sequence[CornerBatch]) -> CornerBatch:
        """One batch of the corners of ``batches`` in order (their configuration slots one after another, their
        markers merged), e.g. to evaluate several factors' batches at once."""
        ids = np.unique(np.concatenate([b.marker_ids for b in batches]))
        starts = np.cumsum([0] + [b.n_images for b in batches])
        slot = np.concatenate([b.config_slot + s for b, s in zip(batches, starts[:-1], strict=True)])
        marker = np.concatenate([np.searchsorted(ids, b.marker_ids)[b.marker_index] for b in batches])

        def joined(name: str) -> np.ndarray | None:
            parts = [getattr(b, name) for b in batches]
            if all(p is None for p in parts):
                return None
            if any(p is None for p in parts):
                raise ValueError(f"CornerBatch.concatenate: {name} is set in some batches only")
            return np.concatenate(parts)

        return CornerBatch(int(starts[-1]), ids, slot, marker, joined("corner_local"), joined("uv"), joined("sigma"),
                           joined("kind"), joined("scale_offset"))


@dataclass
class ChainState:
    """Values of everything a batch's reprojection depends on (numpy, SI units).

    ``cam_side`` is T_base_cam (eye-to-hand) or T_tool_cam (eye-in-hand); ``target_side`` is T_tool_target
    (eye-to-hand) or T_base_target (eye-in-hand); ``T_target_marker`` holds the batch's M markers.
    """

    twists: np.ndarray          # (n, 6)
    T_home: np.ndarray          # (4, 4) fixed home pose
    Q: np.ndarray               # (B, n)
    T_cam_side: np.ndarray      # (4, 4)
    T_target_side: np.ndarray   # (4, 4)
    T_target_marker: np.ndarray  # (M, 4, 4)
    intrinsics: np.ndarray      # (4 + n,) [fx, fy, cx, cy, *coefficients] of camera_model
    target_scale: float = 1.0   # printed marker size / nominal (a printer's scaling)
    #: True: the scale acts on the whole target about its origin (a rigid board printed at the wrong scale:
    #: every feature position and corner scales); False: on each marker's corners about its centre (a marker map
    #: whose marker poses are estimated)
    scale_whole_target: bool = False
    camera_model: str = "pinhole-radtan"   # the lens model of ``intrinsics`` (fgcal.vision.camera)
    #: s of the marker corners about their marker centres (``CornerBatch.scale_offset``): the response bias of
    #: edge-refined marker corners (ChArUco ``features: both``); 1: none
    marker_corner_scale: float = 1.0


def _point_D_pose(R: np.ndarray, p_local: np.ndarray) -> np.ndarray:
    """d(T·Exp(δ)·p)/dδ at δ = 0 for points p_local (K, 3) and rotation(s) R: R·[-p̂, I] -> (K, 3, 6)."""
    out = np.empty((len(p_local), 3, 6))
    out[:, :, :3] = -R @ skew(p_local)
    out[:, :, 3:] = R
    return out


def _space_point_D(p: np.ndarray) -> np.ndarray:
    """A(p) = [-p̂, I] (K, 3, 6): how a space-frame twist perturbation exp(η̂)·p moves the point p."""
    out = np.empty((len(p), 3, 6))
    out[:, :, :3] = -skew(p)
    out[:, :, 3:] = np.eye(3)
    return out


def chain_points(state: ChainState, batch: CornerBatch, setup: Setup, jacobians: bool):
    """Camera-frame corner points (K, 3) and, if asked, their Jacobians (K, 3, d) w.r.t. every block."""
    p_cam, jac = _chain_points(state, batch, setup, jacobians)
    if jac is None:
        return p_cam, None
    chain, per_config = jac.pop("chain"), jac.pop("chain_configs")
    for name, G in per_config.items():
        jac[name] = chain @ G[batch.config_slot]
    return p_cam, jac


#: ``chain_map(J_twists (B, 6, 6n), J_q (B, 6, n))`` -> {name: (B, 6, d)}: what the space-twist perturbation of
#: the chain at each configuration means for other variables (e.g. an error model's δ and joint variables)
ChainJacobianMap = Callable[[np.ndarray, np.ndarray], dict[str, np.ndarray]]


def _chain_points(state: ChainState, batch: CornerBatch, setup: Setup, jacobians: bool,
                  chain_map: ChainJacobianMap | None = None):
    """:func:`chain_points` with the chain's Jacobians factored: ``jac["chain"]`` (K, 3, 6) moves a corner by a
    space twist of the chain at its configuration, ``jac["chain_configs"]`` {name: (B, 6, d)} that twist's
    Jacobian per configuration (``twists``, ``q``, or ``chain_map`` of those two), so that a row block is
    ``chain @ G[config_slot]`` and per-corner work stays at 6 columns until the last product."""
    camera_on_tool = setup.camera_on_tool
    Tm = state.T_target_marker[batch.marker_index]                                     # (K, 4, 4)
    whole = state.scale_whole_target
    c = batch.corner_local if whole else batch.corner_local * state.target_scale
    p_nominal = (Tm[:, :3, :3] @ c[:, :, None])[..., 0] + Tm[:, :3, 3]
    off = batch.scale_offset
    if off is not None:                     # marker corners at centre + s (corner - centre)
        p_nominal = p_nominal + (state.marker_corner_scale - 1.0) * off
    p_target = p_nominal * state.target_scale if whole else p_nominal
    P = prefix_products(state.twists, state.Q)                                 # (B, n + 1, 4, 4)
    T_fk = P[:, -1] @ state.T_home
    R_fk, t_fk = T_fk[batch.config_slot, :3, :3], T_fk[batch.config_slot, :3, 3]         # (K, 3, 3), (K, 3)
    R_c, t_c = state.T_cam_side[:3, :3], state.T_cam_side[:3, 3]
    R_t, t_t = state.T_target_side[:3, :3], state.T_target_side[:3, 3]
    if not camera_on_tool:
        p_tool = p_target @ R_t.T + t_t
        p_base = (R_fk @ p_tool[:, :, None])[..., 0] + t_fk
        p_cam = (p_base - t_c) @ R_c
    else:
        p_base = p_target @ R_t.T + t_t
        p_tool = (np.swapaxes(R_fk, 1, 2) @ (p_base - t_fk)[:, :, None])[..., 0]
        p_cam = (p_tool - t_c) @ R_c
    if not jacobians:
        return p_cam, None
    J_tw = identification_jacobian(state.twists, None, state.Q, P)                      # (B, 6, 6n)
    J_q = space_jacobian(state.twists, P)                                               # (B, 6, n)
    A = _space_point_D(p_base)
    pc_D_cam_side = np.empty((len(p_cam), 3, 6))                               # d(X·Exp(δ))⁻¹p / dδ
    pc_D_cam_side[:, :, :3] = skew(p_cam)
    pc_D_cam_side[:, :, 3:] = -np.eye(3)
    if not camera_on_tool:
        pc_D_pbase = R_c.T                                                      # (3, 3)
        pc_D_chain = pc_D_pbase                                                 # of a space twist on p_base
        pc_D_ptarget = pc_D_pbase @ R_fk @ R_t                                  # (K, 3, 3)
        pc_D_target_side = (pc_D_pbase @ R_fk) @ _point_D_pose(R_t, p_target)
    else:
        pc_D_chain = R_c.T @ (-np.swapaxes(R_fk, 1, 2))                         # (K, 3, 3)
        pc_D_pbase = R_c.T @ np.swapaxes(R_fk, 1, 2)
        pc_D_ptarget = pc_D_pbase @ R_t
        pc_D_target_side = pc_D_pbase @ _point_D_pose(R_t, p_target)
    M_ = pc_D_chain @ A                                                          # (K, 3, 6)
    pt_D_marker = (Tm[:, :3, :3] @ _space_point_D(c)) * (state.target_scale if whole else 1.0)
    pt_D_scale = p_nominal[:, :, None] if whole else Tm[:, :3, :3] @ batch.corner_local[:, :, None]   # (K, 3, 1)
    per_config = {"twists": J_tw, "q": J_q} if chain_map is None else chain_map(J_tw, J_q)
    jac = {"chain": M_, "chain_configs": per_config, "cam_side": pc_D_cam_side, "target_side": pc_D_target_side,
           "markers": pc_D_ptarget @ pt_D_marker, "scale": pc_D_ptarget @ pt_D_scale}
    if off is not None:
        jac["marker_corner_scale"] = pc_D_ptarget @ (off * (state.target_scale if whole else 1.0))[:, :, None]
    return p_cam, jac


def reprojection_rows(state: ChainState, batch: CornerBatch, setup: Setup = EYE_TO_HAND, loss: str = "none",
                      loss_k: float = 1.345, jacobians: bool = False, chain_map: ChainJacobianMap | None = None
                      ) -> tuple[np.ndarray, dict | None]:
    """Whitened, robustified corner residuals (2K,) of a batch and, if asked, their Jacobians per corner.

    The Jacobians are (K, 2, d) blocks, each corner's two rows w.r.t. ``twists`` (6n), ``q`` (n: its own
    configuration's joints), ``cam_side`` and ``target_side`` (6), ``markers`` (6: its own marker), ``intrinsics``
    (4 + n), ``scale`` (1) and with ``batch.scale_offset`` ``marker_corner_scale`` (1): the compact form that
    :func:`blocks_of_rows` spreads over the batch's configurations and markers (:func:`reprojection_residual`).
    ``chain_map`` (:data:`ChainJacobianMap`): the rows of what it returns per configuration instead of
    ``twists`` / ``q`` (the chain rule applied to those rows afterwards, at a fraction of the per-corner work).
    """
    p_cam, jac = _chain_points(state, batch, setup, jacobians, chain_map)
    e, D, Di = whitened_reprojection(p_cam, batch.uv, state.intrinsics, batch.sigma, loss, loss_k, jacobians,
                                     state.camera_model)
    if not jacobians:
        return e, None
    chain, per_config = D @ jac.pop("chain"), jac.pop("chain_configs")     # (K, 2, 6)
    rows = {name: D @ block for name, block in jac.items()}
    for name, G in per_config.items():
        rows[name] = chain @ G[batch.config_slot]
    rows["intrinsics"] = Di
    return e, rows


def _per_group(block: np.ndarray, group: np.ndarray, n_groups: int) -> np.ndarray:
    """(K, 2, d) rows of corners -> (n_groups, 2K, d): group g's block holds the rows of its corners, 0 elsewhere."""
    K = len(block)
    out = np.zeros((n_groups, K, 2, block.shape[-1]))
    out[group, np.arange(K)] = block
    return out.reshape(n_groups, 2 * K, -1)


def blocks_of_rows(rows: dict, batch: CornerBatch) -> dict:
    """The per-corner Jacobians of :func:`reprojection_rows` (and any other (K, 2, d) entry) as residual Jacobians
    (2K rows): ``q`` (B, 2K, n) one block per configuration slot, ``markers`` (M, 2K, 6) one per marker, every
    other entry (2K, d)."""
    K = len(batch.config_slot)
    out = {name: block.reshape(2 * K, -1) for name, block in rows.items() if name not in ("q", "markers")}
    out["q"] = _per_group(rows["q"], batch.config_slot, batch.n_images)
    out["markers"] = _per_group(rows["markers"], batch.marker_index, len(batch.marker_ids))
    return out


def reprojection_residual(state: ChainState, batch: CornerBatch, setup: Setup = EYE_TO_HAND,
                          loss: str = "none", loss_k: float = 1.345, jacobians: bool = False):
    """Whitened, robustified corner residuals (2K,) of a batch; with Jacobians if asked.

    Jacobians (2K rows): ``twists`` (2K, 6n), ``q`` (B, 2K, n) (one block per image), ``cam_side`` (2K, 6),
    ``target_side`` (2K, 6), ``markers`` (M, 2K, 6) (one block per marker), ``intrinsics`` (2K, 4 + n),
    ``scale`` (2K, 1) (the target-scale factor of the marker corners), and with ``batch.scale_offset``
    ``marker_corner_scale`` (2K, 1).
    A corner behind the camera gets a large constant residual with zero gradient.
    """
    e, rows = reprojection_rows(state, batch, setup, loss, loss_k, jacobians)
    return e, (None if rows is None else blocks_of_rows(rows, batch))


class SharedEvaluation:
    """The error functions of many factors computed together, a chunk of factors at a time.

    GTSAM calls a graph's factors one after another with the same ``Values`` (``graph.linearize(v)``,
    ``graph.error(v)``: a Python-owned ``v`` reaches every callback as the same object). The first factor of a
    chunk computes the whole chunk at once (``compute(values, members, jacobians)``: vectorised over all their
    corners, returning ``get`` with ``get(j)`` = member j's result) and the chunk's other factors take their part
    when they are called with that same ``values`` object; the chunk is released after its last factor.
    Everything else — a factor called on its own, with another ``Values`` (GTSAM's own optimizers pass copies) or
    with Jacobians the chunk did not compute — is computed for that factor alone by the same ``compute``. The
    first factor of a chunk always recomputes, so a ``Values`` changed in place between two passes is never served
    from an old chunk; one changed in place *within* a pass (between two factors' callbacks) would be.
    """

    def __init__(self, chunks: Sequence[Sequence[int]], compute) -> None:  # noqa: ANN001 - Callable
        self._chunks = [list(c) for c in chunks]
        self._where = {i: (c, j) for c, members in enumerate(self._chunks) for j, i in enumerate(members)}
        self._compute = compute
        self._cache: tuple | None = None        # (chunk, values, jacobians, get)
        self.chunk_computations = 0             # counters (tests, diagnostics)
        self.single_computations = 0

    def evaluate(self, i: int, values: object, jacobians: bool):  # noqa: ANN201 - what compute's get returns
        """Factor ``i``'s result at ``values``."""
        c, j = self._where[i]
        members = self._chunks[c]
        cache = self._cache
        if j == 0 and len(members) > 1:
            self._cache = cache = None
            try:
                cache = (c, values, jacobians, self._compute(values, members, jacobians))
                self.chunk_computations += 1
            except RuntimeError:     # e.g. a Values with this factor's variables only: computed alone below
                cache = None
            self._cache = cache
        if cache is None or cache[0] != c or cache[1] is not values or (jacobians and not cache[2]):
            self.single_computations += 1
            return self._compute(values, [i], jacobians)(0)
        if j == len(members) - 1:
            self._cache = None
        return cache[3](j)
