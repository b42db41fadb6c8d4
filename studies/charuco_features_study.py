"""ChArUco feature kinds on datasets with truth: saddle corners, marker corners, or both, solved by the default graph.

    .venv/bin/python studies/charuco_features_study.py DATASET_DIR [DATASET_DIR ...] [--features ...]

For every dataset (``fgcal simulate`` output of configs/sim/*_charuco.yaml) and every ``features`` value it prints
one row: the validation tool-pose error against the renderer's truth (position mean [mm]), the held-out reprojection
of the saddle corners [px] (the one score every row shares), the estimated noise groups and, for ``both``, the
marker-corner scale (``metrics.marker_corner_scale``); for ``auto`` the kinds the CV chose and its
table
(``features_cv_px``: mean left-out saddle-corner RMS per candidate). docs/targets.md has the measured tables.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import fgcal  # noqa: E402


def rendered_bias(dataset: Path) -> dict:
    """The marker-corner scale the renders really show (the reference of the estimated scale): the pipeline's
    ``features: both`` detections (edge-refined marker corners, subpix fallback) of every calibration image
    against the true projection of the board (truth.yaml: the actual robot at the true joint values, the true
    hand-eye and camera), each marker quad scaled about its true centre and pooled by least squares
    (fgcal.experiments.quad_scale, the estimator of metrics.marker_corner_scale). Also the per-image scales'
    mean / spread and the saddle corners' RMS against truth (the check that the true projection is right)."""
    import numpy as np

    from fgcal import CalibrationRun, corner_residuals, is_marker_corner_id, marker_of_corner_id
    from fgcal.experiments import quad_scale

    ds0 = fgcal.load_dataset(dataset)
    p = CalibrationRun(replace(ds0, target=replace(ds0.target, features="both"))).problem
    t = p.truth
    images = [int(i) for i in p.images_of(calibration=True)]
    # true minus detected [px] (every feature is one point: ChArUco saddle corners and single marker corners)
    r = corner_residuals(p, images, t["robot"], t, camera=t.get("camera"), joints=np.asarray(t["joints"]))
    num = den = wnum = wden = 0.0
    per_image, saddle, quads = [], [], []          # quads: (true side [px], scale - 1, radial shift [px])
    errs = []                                      # per quad: (4, 2) detected minus true [px], its scale removed
    for i in images:
        o = p.observations[i]
        ri, ids, meas = r[i][:, 0], o.marker_ids, o.corners_px[:, 0]
        ok = o.kept().all(axis=1)
        is_m = is_marker_corner_id(ids)
        saddle.append(ri[~is_m & ok])
        a_i = b_i = 0.0
        markers, counts = np.unique(marker_of_corner_id(ids[is_m & ok]), return_counts=True)
        for m in markers[counts == 4]:
            sel = is_m & ok & (marker_of_corner_id(ids) == m)
            a, d = quad_scale(meas[sel][None], (meas[sel] + ri[sel])[None])
            a_i, b_i = a_i + a, b_i + d
            w = 1.0 / float(np.mean(o.sigma_px[sel] ** 2))       # the solve's weight of this marker's corners
            wnum, wden = wnum + w * a, wden + w * d
            true = meas[sel] + ri[sel]
            rad_t = np.linalg.norm(true - true.mean(axis=0), axis=1)
            rad_m = np.linalg.norm(meas[sel] - true.mean(axis=0), axis=1)
            edge = bool(np.all(o.kinds()[sel] == "edge"))          # else one corner or more is a subpix fallback
            quads.append((float(np.mean(np.linalg.norm(true - np.roll(true, 1, axis=0), axis=1))), a / d - 1.0,
                          float(np.mean(rad_m - rad_t)), a, d, float(edge)))
            c = true.mean(axis=0)
            errs.append(meas[sel] - (c + (a / d) * (true - c)))
        if b_i > 0:
            per_image.append(a_i / b_i)
            num, den = num + a_i, den + b_i
    sad = np.concatenate(saddle)
    per = 100.0 * (np.array(per_image) - 1.0)
    side, rel, shift, qa, qd, edge = np.array(quads).T
    small = side < np.median(side)
    by_outcome = {k: bias_model(side[m], qa[m], qd[m]) for k, m in (("edge", edge == 1), ("subpix", edge == 0))
                  if m.sum() >= 3}
    return {"dataset": dataset.name, "rendered_scale_percent": 100.0 * (num / den - 1.0),
            "rendered_scale_sigma_weighted_percent": 100.0 * (wnum / wden - 1.0),
            "per_image_mean_percent": float(per.mean()), "per_image_sd_percent": float(per.std(ddof=1)),
            "n_images": len(per_image), "saddle_vs_truth_rms_px": float(np.sqrt(np.mean(np.sum(sad ** 2, axis=1)))),
            # how the bias depends on the marker's size in the image: a relative scale, or a shift in pixels?
            "n_quads": len(side), "median_side_px": float(np.median(side)),
            "scale_percent_small_large": [float(100 * rel[small].mean()), float(100 * rel[~small].mean())],
            "shift_px_small_large": [float(shift[small].mean()), float(shift[~small].mean())],
            # the same per refinement outcome (quads with 4 edge-refined corners / with a subpix fallback)
            "by_outcome": by_outcome,
            **within_marker(np.array(errs))}


def bias_model(side: np.ndarray, a: np.ndarray, d: np.ndarray) -> dict:
    """The rendered bias of a set of marker quads as one scale and as one edge shift. Per quad: its true mean side
    [px] and the :func:`fgcal.experiments.quad_scale` terms (a, d): scale a / d. ``scale_percent``:
    pooled by least squares (weights d, the quad scale's); ``shift_px``: b of the model scale = 1 + b / side (a shift
    of every edge by b / 2 px, whatever the marker's size: a response bias of constant width in the image), fitted
    with the same weights; the weighted RMS of the per-quad scales about each model [%] (the smaller fits better);
    ``tercile_shift_px``: scale − 1 times side in the thirds of the quads by size (constant for a pure shift)."""
    rel = a / d - 1.0
    x = 1.0 / side
    b = float(np.sum(d * x * rel) / np.sum(d * x * x))
    pooled = float(np.sum(d * rel) / np.sum(d))
    q = np.quantile(side, [1 / 3, 2 / 3])
    bins = [side < q[0], (side >= q[0]) & (side < q[1]), side >= q[1]]
    return {"n_quads": int(len(side)), "median_side_px": float(np.median(side)), "scale_percent": 100.0 * pooled,
            "shift_px": b, "rms_about_scale_percent": float(100 * np.sqrt(np.sum(d * (rel - pooled) ** 2) / d.sum())),
            "rms_about_shift_percent": float(100 * np.sqrt(np.sum(d * (rel - b * x) ** 2) / d.sum())),
            "tercile_shift_px": [float(np.sum(d[k] * rel[k] * side[k]) / np.sum(d[k])) for k in bins if k.any()]}


def within_marker(errs: np.ndarray) -> dict:
    """How much of the marker corners' error (Q, 4, 2: detected minus true [px], each quad's scale removed) one
    marker's 4 corners share: ``R`` = 4 var(quad mean) / var(corner) per axis (1: independent corners, 4: one
    common shift; the noise groups assume 1) and the intraclass correlation (R − 1) / 3; the RMS of the corners and
    of the quads' common shift [px]."""
    v_all = float(np.mean(errs ** 2))
    v_mean = float(np.mean(errs.mean(axis=1) ** 2))
    R = 4.0 * v_mean / v_all
    return {"marker_error_rms_px": float(np.sqrt(2 * v_all)), "marker_common_shift_rms_px": float(np.sqrt(2 * v_mean)),
            "within_marker_R": R, "within_marker_icc": (R - 1.0) / 3.0}


def run(dataset: Path, features: list[str]) -> list[dict]:
    """One dict of numbers per features value (units in the keys)."""
    ds0 = fgcal.load_dataset(dataset)
    rows = []
    for feat in features:
        ds = replace(ds0, target=replace(ds0.target, features=feat))
        t0 = time.perf_counter()
        r = fgcal.solve(ds, "graph")
        ev = r.camera_evaluation
        by_kind = ev.rms_px_by_kind or {}
        choice = next((c for c in r.choices if c.what == "features"), None)
        kind = choice.chosen if choice else feat          # features: auto solves on the kinds it chose
        saddle = by_kind.get("saddle", ev.reprojection_rms_px if kind == "corners" else None)
        ne = r.noise_estimation
        scale = ev.marker_corner_scale
        rows.append({"dataset": dataset.name, "features": feat, "status": r.status,
                     "dP_mean_mm": None if ev.vs_truth is None else ev.vs_truth.position_mean_mm,
                     "val_rms_px": ev.reprojection_rms_px, "val_saddle_rms_px": saddle,
                     "val_by_kind_px": by_kind,
                     "noise_px": {} if ne is None else {g: round(v, 4) for g, v in ne.estimated.items()
                                                        if g.startswith("corners")},
                     "marker_scale_percent": None if scale is None else scale.scale_percent,
                     "marker_scale_sigma_percent": None if scale is None else scale.sigma_percent,
                     "marker_scale_estimated": None if scale is None else scale.estimated,
                     "choices": [(c.what, c.chosen) for c in r.choices],
                     "features_cv_px": {r["candidate"]: r["mean_px"] for r in choice.rows} if choice else None,
                     "features_cv_se_px": {r["candidate"]: r["se_px"] for r in choice.rows} if choice else None,
                     "features_note": choice.note if choice else None,
                     "seconds": time.perf_counter() - t0})
    return rows


def hand_eye_splits(dataset: Path, features: list[str], n_splits: int, first: int = 0) -> Iterator[dict]:
    """A hand-eye-only ChArUco dataset (e.g. the imported real ``test_set_charuco``): per split seed and features
    value, the default hand-eye graph (``fgcal solve``'s) and every solution scored on the same held-out saddle
    corners (the ``features: corners`` problem's validation images, predicted through the reported tool poses): one
    row per solve, as it ends. The estimated marker-corner scale of ``both``: ``marker_scale_percent`` (± its 1σ)."""
    import numpy as np

    from fgcal import check_hand_eye_options, get_setup, hand_eye_problem, hand_eye_reprojection, solve_hand_eye_problem

    ds0 = fgcal.load_dataset(dataset)
    for seed in range(first, n_splits):
        ref, _ = hand_eye_problem(replace(ds0, target=replace(ds0.target, features="corners")), split_seed=seed)
        val = ref.indices(False)
        auto_chose, last = None, {}
        for feat in features:
            t0 = time.perf_counter()
            ds = replace(ds0, target=replace(ds0.target, features=feat))
            if feat == auto_chose:      # features: auto solved this candidate as it is solved alone: its row
                yield {**last, "features": feat, "same_solve_as": "auto", "seconds": 0.0}
                continue
            if feat == "auto":          # fgcal solve's hand-eye features choice (saddle corners or both, by CV)
                res, p = fgcal.solve_hand_eye(ds, "graph", split_seed=seed), ref
                auto_chose = next(c for c in res.choices if c.what == "features").chosen
            else:
                p, _ = hand_eye_problem(ds, split_seed=seed)
                res = solve_hand_eye_problem(p, "graph", check_hand_eye_options({}))
            s = get_setup(p.setup)
            r = hand_eye_reprojection(ref, res.transforms[s.base_side], res.transforms[s.tool_side], val,
                                      camera=res.camera or p.camera)
            own = None if res.validation is None else res.validation.reprojection_rms_px
            scale = res.camera_evaluation.marker_corner_scale
            fc = next((c for c in res.choices if c.what == "features"), None)
            last = {"dataset": dataset.name, "split_seed": seed, "features": feat, "status": res.status,
                   "val_saddle_rms_px": float(np.sqrt(np.mean(r.du ** 2 + r.dv ** 2))), "val_own_rms_px": own,
                   "marker_scale_percent": None if scale is None else scale.scale_percent,
                   "marker_scale_sigma_percent": None if scale is None else scale.sigma_percent,
                   "edge_shift_px": None if scale is None else scale.edge_shift_px,
                   "choices": [(c.what, c.chosen) for c in res.choices],
                   "features_cv_px": {r["candidate"]: r.get("mean_px") for r in fc.rows} if fc else None,
                   "features_cv_se_px": {r["candidate"]: r.get("se_px") for r in fc.rows} if fc else None,
                   "seconds": time.perf_counter() - t0}
            yield last


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("datasets", nargs="+", type=Path)
    ap.add_argument("--features", nargs="+", default=["corners", "markers", "both"])
    ap.add_argument("--first-split", type=int, default=0, metavar="K", help="with --hand-eye-splits: start at seed K")
    ap.add_argument("--rendered-bias", action="store_true",
                    help="first a row per dataset with the marker-corner scale the renders show (against truth)")
    ap.add_argument("--hand-eye-splits", type=int, default=0, metavar="N",
                    help="hand-eye-only datasets (no joints): N random held-out splits (split seeds 0..N-1)")
    args = ap.parse_args(argv)
    if args.hand_eye_splits:
        for d in args.datasets:
            for row in hand_eye_splits(d, args.features, args.hand_eye_splits, args.first_split):
                print(json.dumps(row, default=float), flush=True)
        return 0
    for d in args.datasets:
        if args.rendered_bias:
            print(json.dumps(rendered_bias(d), default=float), flush=True)
        for row in run(d, args.features):
            print(json.dumps(row, default=float), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
