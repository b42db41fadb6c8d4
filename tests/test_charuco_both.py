"""ChArUco ``features: both``: saddle corners and marker corners in one rigid map of single points, each kind its
own noise group, and the marker-corner scale (docs/targets.md)."""

import numpy as np
import pytest
import yaml

import fgcal
from fgcal.errors import InputError
from fgcal.vision.boards import (
    MARKER_CORNER_ID_BASE,
    CharucoBoardSpec,
    board_spec_from_dict,
    board_target,
    is_marker_corner_id,
    marker_corner_ids,
    marker_of_corner_id,
)
from tests.conftest import REPO
from tests.test_boards_solve import board_problem, write_tool_pose_dataset

BOTH = CharucoBoardSpec(7, 5, 0.04, 0.03, "DICT_4X4_50", features="both")


def test_both_map_holds_saddle_and_marker_corners_as_points():
    mm = board_target(BOTH)
    m_ids, m_corners = BOTH.marker_corners_board()
    assert mm.rigid and mm.points_per_feature == 1
    assert len(mm.ids) == 6 * 4 + 4 * len(m_ids)
    saddle = [i for i in mm.ids if i < MARKER_CORNER_ID_BASE]
    np.testing.assert_allclose(mm.corners_target(saddle)[:, 0], BOTH.corners_board())
    ids = marker_corner_ids(m_ids)
    np.testing.assert_allclose(mm.corners_target(ids.ravel().tolist())[:, 0], m_corners.reshape(-1, 3))
    assert is_marker_corner_id(ids).all() and (marker_of_corner_id(ids[:, 2]) == m_ids).all()
    back = board_spec_from_dict(BOTH.to_dict())
    assert back == BOTH and back.features == "both"
    with pytest.raises(InputError, match="features must be one of"):
        CharucoBoardSpec(7, 5, 0.04, 0.03, "DICT_4X4_50", features="all")


def _write_dataset(tmp, problem, shrink: float, drop_one_corner: bool = False, target=BOTH):
    """A corner-level dataset of ``problem`` (a features: both board) with every marker quad scaled by ``shrink``
    about its centre (the response bias of edge-refined corners)."""
    rows = ["image,marker_id,corner,u,v"]
    all_ids = np.array(problem.marker_map.ids)
    for name, o0 in zip(problem.image_names, problem.observations, strict=True):
        o = o0.select(np.arange(len(o0.marker_ids)))
        o = type(o)(all_ids[o.marker_ids], o.corners_px, o.sigma_px)   # board_problem numbers features 0..N-1
        uv = o.corners_px[:, 0].copy()
        is_m = is_marker_corner_id(o.marker_ids)
        for m in np.unique(marker_of_corner_id(o.marker_ids[is_m])):
            sel = is_m & (marker_of_corner_id(o.marker_ids) == m)
            if sel.sum() < 4:                      # a marker partly out of view: leave it out
                uv[sel] = np.nan
                continue
            c = uv[sel].mean(axis=0)
            uv[sel] = c + shrink * (uv[sel] - c)
        rows += [f"{name}.png,{i},0,{u!r},{v!r}" for i, (u, v) in zip(o.marker_ids, uv.tolist(), strict=True)
                 if np.isfinite(u)]
    if drop_one_corner:
        first = next(k for k, r in enumerate(rows) if f",{MARKER_CORNER_ID_BASE}" in r or
                     (k and int(r.split(",")[1]) >= MARKER_CORNER_ID_BASE))
        del rows[first]
    (tmp / "corners.csv").write_text("\n".join(rows) + "\n")
    lines = ["image,pose_id,split," + ",".join(f"q{k + 1}" for k in range(6))]
    for j, name in enumerate(problem.image_names):
        split = "calibration" if problem.is_calibration[j] else "validation"
        lines.append(f"{name}.png,{j},{split}," + ",".join(repr(float(x)) for x in problem.joints[j]))
    (tmp / "samples.csv").write_text("\n".join(lines) + "\n")
    (tmp / "dataset.yaml").write_text(yaml.safe_dump({
        "format": "fgcal-dataset/1", "setup": "eye-to-hand", "robot": str(REPO / "configs" / "robots" / "ur5.yaml"),
        "camera": problem.camera.to_dict(), "target": target.to_dict(), "noise": {"pixel_sigma": 0.2}}))


def test_features_both_dataset_reads_and_solves_with_a_noise_group_per_kind(tmp_path):
    problem = board_problem(BOTH, seed=3, n=14, sigma_px=0.1)
    _write_dataset(tmp_path, problem, shrink=0.99)
    ds = fgcal.load_dataset(tmp_path)
    assert ds.target.features == "both"
    res = fgcal.solve(ds, "graph", outliers=None, model="dh")
    assert res.converged
    groups = res.metrics["noise_estimation"]["groups"]
    assert {"corners", "corners_edge"} <= set(groups)        # saddle corners and marker corners apart
    by_kind = res.camera_evaluation.rms_px_by_kind
    assert set(by_kind) == {"saddle", "edge"} and by_kind["saddle"] < 1.0
    # the 1 % shrink of the marker quads is estimated as the marker-corner scale (the saddle corners carry the
    # board's scale), with its sigma; the measured quads then fit the predicted ones
    scale = res.camera_evaluation.marker_corner_scale
    assert scale.estimated and scale.n_markers > 50, scale
    assert abs(scale.scale_percent + 1.0) < 0.1 and 0 < scale.sigma_percent < 0.1, scale
    assert abs(scale.residual_scale_percent) < 0.05, scale
    assert res.parameter_names[-1] == "marker_corner_scale"
    assert "marker-corner scale" in res.summary_markdown()
    # the result folder loads again: its map holds the marker-corner ids (1_000_000 + 4 m + c)
    back = fgcal.load_result(res.save(tmp_path / "out"))
    assert set(back.marker_map.T_target_marker) == set(res.marker_map.T_target_marker)
    assert max(back.marker_map.T_target_marker) >= 1_000_000


def test_staged_pnp_places_the_marker_corners_at_the_estimated_scale(tmp_path):
    """The staged PnP of a both map: s estimated between PnP passes and applied to the marker corners' board
    coordinates (the result's map unscaled, s its parameter); held at 1 the shrink stays in the residuals."""
    problem = board_problem(BOTH, seed=3, n=10, sigma_px=0.1)
    _write_dataset(tmp_path, problem, shrink=0.97)
    from fgcal.solvers.camera.staged import StagedOptions, pnp_per_image, staged_marker_corner_scale
    from fgcal.solvers.pipeline import CalibrationRun, InputOptions, staged_start
    from fgcal.vision.boards import scaled_marker_map

    problem = CalibrationRun(fgcal.load_dataset(tmp_path), InputOptions()).problem
    res = staged_start(problem)                       # the staged solve without its verdict (two graph solves)
    scale = res.camera_evaluation.marker_corner_scale
    assert scale.estimated and res.parameter_names[-1] == "marker_corner_scale", scale
    assert abs(scale.scale_percent + 3.0) < 0.05 and abs(scale.residual_scale_percent) < 0.05, scale
    np.testing.assert_allclose(res.marker_map.corners_target(), problem.marker_map.corners_target())
    cal = problem.images_of(calibration=True)
    off = StagedOptions(estimate_marker_corner_scale=False)
    assert staged_marker_corner_scale(problem, cal, problem.marker_map, off, None) is None
    obs = [problem.observations[i] for i in cal]
    rms = [pnp_per_image([problem.image_names[i] for i in cal], [o.marker_ids for o in obs],
                         [o.corners_px for o in obs], mm, problem.camera, [])[2].rms()
           for mm in (problem.marker_map, scaled_marker_map(problem.marker_map, scale.scale))]
    assert rms[1] < 0.5 * rms[0] and res.metrics["reprojection_rms_px"] == pytest.approx(rms[1], rel=0.05)


def test_features_both_with_a_marker_missing_a_corner_is_refused(tmp_path):
    problem = board_problem(BOTH, seed=4, n=12, sigma_px=0.1)
    _write_dataset(tmp_path, problem, shrink=1.0, drop_one_corner=True)
    with pytest.raises(InputError, match=r"corners\.csv: image \S+: features: both needs the 4 corners of each marker"):
        fgcal.solve(fgcal.load_dataset(tmp_path), "staged")


AUTO = CharucoBoardSpec(7, 5, 0.04, 0.03, "DICT_4X4_50", features="auto")


def test_features_auto_scores_biased_marker_corners_on_the_saddle_corners(tmp_path):
    """A 10 % response bias of the marker quads: alone (``markers``, the scale held at 1: no saddle corners carry
    the board's scale) they predict the left-out saddle corners badly; with the saddle corners (``both``) the
    marker-corner scale takes the bias up and the marker corners help."""
    problem = board_problem(AUTO, seed=5, n=16, sigma_px=0.1)
    _write_dataset(tmp_path, problem, shrink=0.9, target=AUTO)
    ds = fgcal.load_dataset(tmp_path)
    assert ds.target.features == "auto"
    res = fgcal.solve(ds, "graph", compute_covariance=False, outliers=None, model="dh", estimate_noise=False)
    assert res.converged
    c = next(c for c in res.metrics["choices"] if c["what"] == "features")
    assert [r["candidate"] for r in c["rows"]] == ["both", "corners", "markers"] and c["baseline"] == "both"
    means = {r["candidate"]: r["mean_px"] for r in c["rows"]}
    assert means["markers"] > 1.5 * means["corners"] > 1.5 * means["both"], means   # the same left-out corners
    assert c["chosen"] == "both"
    assert abs(res.camera_evaluation.marker_corner_scale.scale - 0.9) < 0.002


def test_features_auto_weighs_the_kinds_by_their_residuals(tmp_path):
    """Marker corners 4x noisier than the saddle corners while both are declared alike: the ``both`` candidate
    rescales the marker-corner group until its residual level is the saddle corners' (features: auto,
    choices.balance_kinds), and the choice says so; the saddle corners' declared sigma stays."""
    import re

    problem = board_problem(AUTO, seed=8, n=14, sigma_px=0.05)
    _write_dataset(tmp_path, problem, shrink=1.0, target=AUTO)
    rng = np.random.default_rng(0)
    rows = (tmp_path / "corners.csv").read_text().splitlines()
    for k, row in enumerate(rows[1:], 1):
        name, fid, corner, u, v = row.split(",")
        if int(fid) >= MARKER_CORNER_ID_BASE:
            du, dv = rng.normal(0.0, 0.195, 2)
            rows[k] = f"{name},{fid},{corner},{float(u) + float(du)!r},{float(v) + float(dv)!r}"
    (tmp_path / "corners.csv").write_text("\n".join(rows) + "\n")
    res = fgcal.solve(fgcal.load_dataset(tmp_path), "graph", compute_covariance=False, outliers=None, model="dh",
                      estimate_noise=False)
    c = next(c for c in res.metrics["choices"] if c["what"] == "features")
    factor = float(re.search(r"corners_edge x([0-9.]+)", c["note"]).group(1))
    assert 3.0 < factor < 5.0, c["note"]       # sqrt(0.05² + 0.195²) / 0.05 ≈ 4


def test_marker_corners_alone_keep_the_scale_at_one(tmp_path):
    """Without saddle corners the marker-corner scale is not a variable: held at 1, measured after the solve and
    said so."""
    from dataclasses import replace

    from fgcal.solvers.camera.evaluate import evaluate
    from fgcal.solvers.camera.graph import GraphOptions, solve_graph
    from fgcal.solvers.core.choices import feature_subproblem
    from fgcal.solvers.pipeline import CalibrationRun

    problem = board_problem(BOTH, seed=6, n=12, sigma_px=0.1)
    _write_dataset(tmp_path, problem, shrink=0.98)
    p = CalibrationRun(fgcal.load_dataset(tmp_path)).problem
    p = replace(p, initial={k: problem.truth[k] for k in ("T_base_cam", "T_tool_target")})
    markers = feature_subproblem(p, "markers")
    res = evaluate(solve_graph(markers, GraphOptions(compute_covariance=False, model="dh")), markers)
    scale = res.camera_evaluation.marker_corner_scale
    assert "marker_corner_scale" not in res.parameter_names and not scale.estimated
    assert "without saddle corners" in scale.note
    with pytest.raises(InputError, match="show no marker corners"):
        solve_graph(feature_subproblem(p, "corners"), GraphOptions(estimate_marker_corner_scale=True))


def test_hand_eye_graph_estimates_the_marker_corner_scale():
    """The hand-eye-only graph (robot-reported tool poses) with a 1.5 % shrink of the marker quads."""
    from fgcal.kinematics.setup import get_setup
    from fgcal.solvers.hand_eye.hand_eye_only import HandEyeProblem, solve_hand_eye_graph

    problem = board_problem(BOTH, seed=7, n=14, sigma_px=0.1)
    all_ids = np.array(problem.marker_map.ids)
    ids, corners = [], []
    for o in problem.observations:
        i, uv = all_ids[o.marker_ids], o.corners_px[:, 0].copy()
        keep = ~is_marker_corner_id(i)
        for m in np.unique(marker_of_corner_id(i[~keep])):
            sel = is_marker_corner_id(i) & (marker_of_corner_id(i) == m)
            if sel.sum() == 4:
                uv[sel] = uv[sel].mean(axis=0) + 0.985 * (uv[sel] - uv[sel].mean(axis=0))
                keep |= sel
        ids.append(i[keep])
        corners.append(uv[keep][:, None])
    t = problem.truth
    T_bt = t["robot"].fk(t["joints"])
    p = HandEyeProblem(get_setup("eye-to-hand"), problem.camera, problem.marker_map, problem.image_names, T_bt, ids,
                       corners, problem.is_calibration, 0.1, 1e-4, 1e-4)
    res = solve_hand_eye_graph(p, loss="none", estimate_noise=False, check_frames=None)
    k = res.parameter_names.index("marker_corner_scale")
    assert abs(res.parameter_values[k] - 0.985) < 0.001 and 0 < res.parameter_sigmas[k] < 0.001
    assert res.validation.reprojection_rms_px < 0.3      # validation predicts the scaled corners


def test_hand_eye_graph_estimates_a_noise_group_per_corner_kind():
    """The hand-eye-only graph of a both board: saddle corners (0.1 px) and marker corners (0.1 px rendered + 0.5 px
    more) in their own noise groups, each sigma estimated from its residuals (as the joint graph's)."""
    from fgcal.kinematics.setup import get_setup
    from fgcal.solvers.hand_eye.hand_eye_only import HandEyeProblem, solve_hand_eye_graph

    problem = board_problem(BOTH, seed=7, n=10, sigma_px=0.1)
    rng = np.random.default_rng(3)
    all_ids = np.array(problem.marker_map.ids)
    ids, corners, kinds = [], [], {}
    for name, o in zip(problem.image_names, problem.observations, strict=True):
        i, uv = all_ids[o.marker_ids], o.corners_px[:, 0].copy()
        is_m = is_marker_corner_id(i)
        uv[is_m] += rng.normal(0.0, 0.5, (int(is_m.sum()), 2))
        ids.append(i)
        corners.append(uv[:, None])
        kinds[name] = {int(f): "edge" if m else "saddle" for f, m in zip(i, is_m, strict=True)}
    t = problem.truth
    p = HandEyeProblem(get_setup("eye-to-hand"), problem.camera, problem.marker_map, problem.image_names,
                       t["robot"].fk(t["joints"]), ids, corners, problem.is_calibration, 0.1, 1e-4, 1e-4,
                       corner_kinds=kinds)
    assert p.corner_groups() == {"saddle": "corners", "edge": "corners_edge"}
    res = solve_hand_eye_graph(p, loss="none", estimate_noise=True, check_frames=None)
    groups = res.metrics["noise_estimation"]["groups"]
    assert set(groups) == {"corners", "corners_edge", "tool_position", "tool_rotation"}, groups
    est = {g: v["estimated"] for g, v in groups.items()}
    assert 0.07 < est["corners"] < 0.14 and 0.4 < est["corners_edge"] < 0.6, est
    assert groups["corners_edge"]["unit"] == "px" and groups["corners_edge"]["n"] > 4 * groups["corners"]["n"] / 3


def test_a_bad_features_value_is_one_line(tmp_path):
    with pytest.raises(InputError, match=r"features must be one of \['corners', 'markers', 'both', 'auto'\]") as e:
        board_spec_from_dict({**AUTO.to_dict(), "features": "saddle"})
    assert "\n" not in str(e.value)


def test_the_simulator_observes_a_markers_corners_together_or_not_at_all():
    """A corner-level simulation of a both-kinds board drops a marker whose quad is partly outside the image (as
    a detector does), so the dataset it writes reads: no marker with 1-3 corners."""
    from fgcal.sim.scene import _whole_marker_quads
    from fgcal.vision.boards import marker_corner_ids

    quad = marker_corner_ids(np.array([5, 6]))
    seen = {0: np.zeros((1, 2)), **{int(f): np.zeros((1, 2)) for f in quad[0]},
            **{int(f): np.zeros((1, 2)) for f in quad[1][:3]}}
    assert sorted(_whole_marker_quads(seen)) == [0, *quad[0].tolist()]
    saddle_only = {0: np.zeros((1, 2)), 1: np.zeros((1, 2))}
    assert _whole_marker_quads(saddle_only) is saddle_only


def test_printed_board_effects_know_both_feature_kinds():
    """The simulator's print effects (scale, flatness) move every feature of a both-kinds map: one P = 1 point per
    saddle corner and per marker corner, the ids of board_target."""
    from fgcal.sim.effects import board_feature_points
    from fgcal.vision.boards import board_target

    pts = board_feature_points(BOTH)
    mm = board_target(BOTH)
    assert set(pts) == set(mm.T_target_marker) and all(p.shape == (1, 3) for p in pts.values())
    assert np.allclose(np.stack([pts[i][0] for i in mm.ids]), mm.corners_target(mm.ids)[:, 0])


def test_edge_shift_recovers_a_constant_shift_of_marker_quads_of_different_sizes():
    """Quads of 20, 30 and 45 px each shrunk by the same 0.6 px (scale 1 − 0.6 / side: the response bias of an
    edge-refined corner, docs/targets.md): pooled into one scale, edge_shift_px gives the 0.6 px back."""
    from fgcal.solvers.camera.evaluate import edge_shift_px, quad_scale

    unit = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    sides, dens, num, den = [], [], 0.0, 0.0
    for L, c in ((20.0, (100.0, 50.0)), (30.0, (300.0, 80.0)), (45.0, (40.0, 400.0))):
        true = np.asarray(c) + L * unit
        meas = np.asarray(c) + (1.0 - 0.6 / L) * L * unit
        a, d = quad_scale(meas[None], true[None])
        sides.append(L)
        dens.append(d)
        num, den = num + a, den + d
    assert num / den < 1.0 - 0.6 / 45.0                   # the pooled scale is no single quad's
    assert edge_shift_px(num / den, np.array(sides), np.array(dens)) == pytest.approx(-0.6, abs=1e-9)


def _write_hand_eye_dataset(tmp, problem, target, marker_noise_px: float, seed: int = 0):
    """A hand-eye-only corner-level dataset (tool poses, no joints; eye-to-hand) of a features: both / auto board
    ``problem``, the marker corners with extra Gaussian noise ``marker_noise_px`` (the saddle corners as rendered)."""
    rng = np.random.default_rng(seed)
    all_ids = np.array(problem.marker_map.ids)
    rows = []
    for name, o in zip(problem.image_names, problem.observations, strict=True):
        ids, uv = all_ids[o.marker_ids], o.corners_px[:, 0].copy()
        is_m = is_marker_corner_id(ids)
        uv[is_m] += rng.normal(0.0, marker_noise_px, (int(is_m.sum()), 2))
        whole = ~is_m
        for m in np.unique(marker_of_corner_id(ids[is_m])):
            sel = is_m & (marker_of_corner_id(ids) == m)
            whole |= sel if sel.sum() == 4 else False
        rows += [f"{name}.png,{i},0,{u!r},{v!r}" for i, (u, v) in zip(ids[whole], uv[whole].tolist(), strict=True)]
    write_tool_pose_dataset(tmp, problem, rows, target.to_dict(), 0.1)


def test_hand_eye_features_auto_scores_both_candidates_on_the_saddle_corners(tmp_path):
    """features: auto in the hand-eye-only graph (fgcal.solvers.hand_eye.hand_eye_features): marker corners 2 px
    noisy, declared like the 0.1 px saddle corners (the hand-eye graph has one pixel_sigma): both candidates are
    cross-validated on the same left-out saddle corners and the saddle corners alone are kept."""
    problem = board_problem(AUTO, seed=11, n=10, sigma_px=0.1)
    _write_hand_eye_dataset(tmp_path, problem, AUTO, marker_noise_px=2.0)
    res = fgcal.solve(fgcal.load_dataset(tmp_path), "graph", split_seed=0, outliers=None, estimate_intrinsics=False)
    c = next(c for c in res.metrics["choices"] if c["what"] == "features")
    means = {r["candidate"]: r["mean_px"] for r in c["rows"]}
    assert list(means) == ["corners", "both"] and c["baseline"] == "corners", c
    assert means["both"] > 1.2 * means["corners"], means
    assert c["chosen"] == "corners" and "marker_corner_scale" not in res.parameter_names
