"""Marker-map estimation from images (after Muñoz-Salinas et al., "Mapping and localization from planar
markers", the paper's ref. [54]). A bundle adjustment, so it sits in solvers (it was ``fgcal.vision.mapping``).

Stages:
1. per image and marker, ``T_cam_marker`` from ``SOLVEPNP_IPPE_SQUARE``; of its two solutions the one
   with the lower reprojection error is kept;
2. relative poses ``T_markerA_markerB`` of co-visible markers, averaged per pair (chordal rotation mean
   with outliers > ``edge_outlier_deg`` dropped, mean translation);
3. a minimum spanning tree over the pair graph from the reference marker (edge cost: mean single-marker
   reprojection error / sqrt(number of observations)) gives every marker's initial ``T_target_marker``;
4. per-image ``T_cam_target`` by PnP on all mapped markers at once;
5. bundle adjustment of all corners over the marker poses (reference fixed at identity: that and the
   known marker side fix the gauge) and the per-image target poses, with ``scipy.optimize.least_squares``,
   a sparse Jacobian structure and a robust loss. Given per-corner noise (``sigma_px``), every corner is
   weighted by it in steps 4-5 (relative to the median sigma, so the robust loss keeps its scale in px).
"""

from __future__ import annotations

import heapq
import logging
from dataclasses import dataclass, field

import numpy as np

from fgcal.errors import InputError, SolveError
from fgcal.factors.marker_ba import marker_ba_residual
from fgcal.factors.projection import intrinsics_vector
from fgcal.kinematics.lie import average_pose, inv_se3
from fgcal.vision.camera import Camera
from fgcal.vision.detect import Detections
from fgcal.vision.mapping import single_marker_poses
from fgcal.vision.pnp import pnp_marker_map
from fgcal.vision.targets import MarkerMap, marker_corners_local

log = logging.getLogger(__name__)


@dataclass
class MarkerMapResult:
    """Result of :func:`estimate_marker_map`.

    Attributes:
        marker_map: the estimated map in the reference marker's frame (its pose is the identity).
        T_cam_target: image index -> (4, 4) target pose in that image [m].
        rms_px: RMS corner residual length after bundle adjustment [px].
        rms_initial_px: the same before bundle adjustment [px].
        per_image_rms_px: image index -> RMS [px].
        n_corners: corners used in the adjustment.
        skipped_images: image index -> reason it was not used.
        unmapped_markers: detected ids not connected to the reference marker through co-visibility.
        ba_status: ``scipy.optimize.least_squares`` status message.
    """

    marker_map: MarkerMap
    T_cam_target: dict[int, np.ndarray]
    rms_px: float
    rms_initial_px: float
    per_image_rms_px: dict[int, float] = field(default_factory=dict)
    n_corners: int = 0
    skipped_images: dict[int, str] = field(default_factory=dict)
    unmapped_markers: list[int] = field(default_factory=list)
    ba_status: str = ""


def estimate_marker_map(detections: Detections, camera: Camera, marker_length: float, dictionary: str,
                        reference_marker: int | None = None, *, min_markers_per_image: int = 2,
                        edge_outlier_deg: float = 5.0, loss: str = "cauchy", f_scale_px: float = 1.0,
                        max_nfev: int = 200, dense_max_params: int = 1500,
                        max_marker_rms_px: float = 2.0, initial_map: MarkerMap | None = None,
                        sigma_px: np.ndarray | None = None) -> MarkerMapResult:
    """Estimate every marker's pose in the reference marker's frame from marker detections.

    Args:
        detections: marker corners per image (:class:`fgcal.vision.detect.Detections`).
        camera: intrinsics (held fixed).
        marker_length: marker side [m]; dictionary: its OpenCV name (stored in the map).
        reference_marker: id whose frame is the target frame; default the most-observed marker.
        min_markers_per_image: images with fewer mapped markers are not used.
        edge_outlier_deg: relative-pose observations farther from the pair's mean are dropped [deg].
        loss, f_scale_px: robust loss of the bundle adjustment and its scale [px].
        max_nfev: iteration limit of the bundle adjustment; dense_max_params: unused (kept for compatibility).
        max_marker_rms_px: single-marker poses with a larger IPPE reprojection RMS [px] are not used to
            initialise the map (the bundle adjustment still sees their corners, through its robust loss).
        initial_map: a nominal map (e.g. the CAD geometry of the target) to start the bundle adjustment
            from instead of the co-visibility pose graph (steps 1-3 are skipped); its reference marker is used.
        sigma_px: (N, 4) per-corner noise [px] of the N detections (e.g. the problem's noise model): the
            target-pose PnP and the bundle adjustment weight each corner by it. None: all corners alike.
    """
    ids_all = detections.marker_id
    if len(ids_all) == 0:
        raise SolveError("marker mapping: no detections")
    # Drop ids seen twice in one image (ambiguous).
    key = detections.image_index * (int(ids_all.max()) + 1) + ids_all
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    keep = cnt[inv] == 1
    img_idx, mk_id, corners = detections.image_index[keep], ids_all[keep], detections.corners_px[keep]
    weight = _relative_sigma(sigma_px, len(ids_all))
    weight = None if weight is None else weight[keep]

    uniq_ids, n_seen = np.unique(mk_id, return_counts=True)
    ref = int(uniq_ids[np.argmax(n_seen)]) if reference_marker is None else int(reference_marker)
    if ref not in set(uniq_ids.tolist()):
        raise InputError(f"reference marker {ref} is never detected (seen: {uniq_ids.tolist()})")

    if initial_map is not None:
        init_map = MarkerMap(dictionary, marker_length, {int(k): v for k, v in initial_map.T_target_marker.items()},
                             int(initial_map.reference_marker))
        ref = init_map.reference_marker
        unmapped = sorted(set(uniq_ids.tolist()) - set(init_map.ids))
        return _map_from_initial(init_map, ref, unmapped, detections, img_idx, mk_id, corners, camera,
                                 marker_length, dictionary, min_markers_per_image, loss, f_scale_px, max_nfev,
                                 weight)

    # 1. single-marker poses
    T_cm, err1, _ = single_marker_poses(corners, marker_length, camera)
    # a marker whose own 4 corners do not fit a square (a displaced corner) would spoil the pose graph
    good = np.isfinite(err1) & (err1 < max_marker_rms_px)

    # 2. relative poses per co-visible pair, averaged
    pairs: dict[tuple[int, int], list[tuple[np.ndarray, float]]] = {}
    for i in np.unique(img_idx):
        rows = np.nonzero((img_idx == i) & good)[0]
        if len(rows) < 2:
            continue
        T_inv = inv_se3(T_cm[rows])
        a, b = np.triu_indices(len(rows), 1)
        T_ab = T_inv[a] @ T_cm[rows][b]
        for k in range(len(a)):
            ra, rb = rows[a[k]], rows[b[k]]
            ia, ib = int(mk_id[ra]), int(mk_id[rb])
            T = T_ab[k] if ia < ib else inv_se3(T_ab[k])
            pairs.setdefault((min(ia, ib), max(ia, ib)), []).append((T, float(err1[ra] + err1[rb])))
    edges: dict[tuple[int, int], tuple[np.ndarray, float]] = {}
    for pair, obs in pairs.items():
        T_mean, n_inl = average_pose(np.stack([o[0] for o in obs]), np.deg2rad(edge_outlier_deg))
        cost = (np.mean([o[1] for o in obs]) + 1e-6) / np.sqrt(n_inl)
        edges[pair] = (T_mean, float(cost))

    # 3. minimum spanning tree from the reference (Prim)
    adj: dict[int, list[tuple[float, int, np.ndarray]]] = {}
    for (a, b), (T, c) in edges.items():
        adj.setdefault(a, []).append((c, b, T))            # T = T_a_b
        adj.setdefault(b, []).append((c, a, inv_se3(T)))
    T_target_marker: dict[int, np.ndarray] = {ref: np.eye(4)}
    heap = [(c, ref, nb, k) for k, (c, nb, _) in enumerate(adj.get(ref, []))]
    heapq.heapify(heap)
    while heap:
        _, parent, child, k = heapq.heappop(heap)
        if child in T_target_marker:
            continue
        T_target_marker[child] = T_target_marker[parent] @ adj[parent][k][2]
        for k2, (c2, nb2, _) in enumerate(adj.get(child, [])):
            if nb2 not in T_target_marker:
                heapq.heappush(heap, (c2, child, nb2, k2))
    unmapped = sorted(set(uniq_ids.tolist()) - set(T_target_marker))
    init_map = MarkerMap(dictionary, marker_length, T_target_marker, ref)

    return _map_from_initial(init_map, ref, unmapped, detections, img_idx, mk_id, corners, camera, marker_length,
                             dictionary, min_markers_per_image, loss, f_scale_px, max_nfev, weight)


def _relative_sigma(sigma_px: np.ndarray | None, n: int) -> np.ndarray | None:
    """(n, 4) corner sigmas divided by their median (None when not given or all alike)."""
    if sigma_px is None:
        return None
    sig = np.asarray(sigma_px, float)
    if sig.shape != (n, 4) or not np.all(np.isfinite(sig) & (sig > 0)):
        raise InputError(f"marker mapping: sigma_px must be ({n}, 4) finite values > 0 [px], got shape {sig.shape}")
    if np.ptp(sig) <= 1e-12 * sig.max():
        return None
    return sig / float(np.median(sig))


def _map_from_initial(init_map, ref, unmapped, detections, img_idx, mk_id, corners, camera, marker_length,
                      dictionary, min_markers_per_image, loss, f_scale_px, max_nfev,
                      weight=None) -> MarkerMapResult:
    """Steps 4-5: per-image target poses by PnP on the initial map, then the bundle adjustment."""
    # 4. per-image target poses
    skipped: dict[int, str] = {}
    T_ct0: dict[int, np.ndarray] = {}
    mapped = np.array(init_map.ids)
    for i in range(detections.n_images):
        sel = (img_idx == i) & np.isin(mk_id, mapped)
        n_m = int(np.count_nonzero(sel))
        if n_m < min_markers_per_image:
            skipped[i] = f"{n_m} mapped markers (< {min_markers_per_image})"
            continue
        res = pnp_marker_map(mk_id[sel], corners[sel], init_map, camera,
                             sigma_px=None if weight is None else weight[sel])
        if not res.ok:
            skipped[i] = res.reason
            continue
        T_ct0[i] = res.T_cam_target
    if not T_ct0:
        raise SolveError(f"marker mapping: no image has {min_markers_per_image} mapped markers")

    # 5. bundle adjustment of every corner over marker poses and per-image target poses (GTSAM LM)
    images = np.array(sorted(T_ct0))
    marker_ids = np.array(init_map.ids)
    T_ct, T_tm, rms0, rms, per_img, n_corners, status = _bundle_adjust(
        images, marker_ids, ref, img_idx, mk_id, corners, T_ct0, init_map, camera, marker_length, loss,
        f_scale_px, max_nfev, weight)
    out_map = MarkerMap(dictionary, marker_length,
                        {int(m): T_tm[k] for k, m in enumerate(marker_ids)}, ref)
    return MarkerMapResult(out_map, {int(i): T_ct[k] for k, i in enumerate(images)}, rms, rms0, per_img,
                           n_corners, skipped, unmapped, status)


def _bundle_adjust(images, marker_ids, ref, img_idx, mk_id, corners, T_ct0, init_map, camera, marker_length,
                   loss, f_scale_px, max_iterations, weight=None):
    """GTSAM Levenberg–Marquardt over T_cam_target (per image) and T_target_marker (all but the reference).

    ``weight`` (N, 4): relative corner sigmas (1 = a typical corner) or None; the reported RMS are in px.
    """
    import gtsam

    intr = intrinsics_vector(camera)
    local = marker_corners_local(marker_length)
    loss_name = "none" if loss == "linear" else loss
    values = gtsam.Values()
    graph = gtsam.NonlinearFactorGraph()
    mkey = {int(m): gtsam.symbol("m", int(m)) for m in marker_ids if int(m) != ref}
    for m, key in mkey.items():
        values.insert(key, gtsam.Pose3(init_map.T_target_marker[m]))
    obs_rows = []
    for i in images:
        ikey = gtsam.symbol("i", int(i))
        values.insert(ikey, gtsam.Pose3(T_ct0[int(i)]))
        sel = np.nonzero((img_idx == i) & np.isin(mk_id, marker_ids))[0]
        ids = mk_id[sel].astype(int)
        meas = corners[sel]
        sig = 1.0 if weight is None else weight[sel].reshape(-1)
        obs_rows.append((int(i), ikey, ids, meas))
        free = [b for b, m in enumerate(ids) if m in mkey]

        def error(this, v, H, ikey=ikey, ids=ids, meas=meas, free=free, sig=sig):
            Tm = np.stack([v.atPose3(mkey[m]).matrix() if m in mkey else np.eye(4) for m in ids])
            e, J = marker_ba_residual(v.atPose3(ikey).matrix(), Tm, local, meas, intr, sig, loss_name,
                                      f_scale_px, H is not None, camera.model)
            if H is not None:
                H[0] = J["image"]
                for k, b in enumerate(free):
                    H[1 + k] = J["markers"][b]
            return e

        graph.add(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(8 * len(ids)),
                                     [ikey, *[mkey[int(ids[b])] for b in free]], error))

    def residuals(v):
        out = {}
        for i, ikey, ids, meas in obs_rows:
            Tm = np.stack([v.atPose3(mkey[m]).matrix() if m in mkey else np.eye(4) for m in ids])
            r, _ = marker_ba_residual(v.atPose3(ikey).matrix(), Tm, local, meas, intr, 1.0, camera_model=camera.model)
            out[i] = r.reshape(-1, 2)
        return out

    def rms_of(res):
        cat = np.concatenate(list(res.values()))
        return float(np.sqrt(np.mean(np.sum(cat**2, axis=1))))

    r0 = residuals(values)
    params = gtsam.LevenbergMarquardtParams()
    params.setlambdaInitial(1e-3)
    params.setMaxIterations(int(max_iterations))
    params.setRelativeErrorTol(1e-10)
    try:
        opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
        result = opt.optimize()
        status = f"LM: {opt.iterations()} iterations, cost {graph.error(values):.6g} -> {graph.error(result):.6g}"
    except RuntimeError as exc:
        result, status = values, f"LM failed: {str(exc).splitlines()[0]}"
    log.debug("marker-map bundle adjustment: %s", status)
    r1 = residuals(result)
    T_ct = np.stack([result.atPose3(gtsam.symbol("i", int(i))).matrix() for i in images])
    T_tm = np.stack([result.atPose3(mkey[int(m)]).matrix() if int(m) in mkey else np.eye(4) for m in marker_ids])
    per_img = {i: float(np.sqrt(np.mean(np.sum(r**2, axis=1)))) for i, r in r1.items()}
    n_corners = sum(len(r) for r in r1.values())
    return T_ct, T_tm, rms_of(r0), rms_of(r1), per_img, n_corners, status
