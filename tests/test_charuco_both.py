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
from tests.test_boards_solve import board_problem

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
    res = fgcal.solve(ds, "graph", compute_covariance=False, outliers=None, model="dh")
    assert res.converged
    groups = res.metrics["noise_estimation"]["groups"]
    assert {"corners", "corners_edge"} <= set(groups)        # saddle corners and marker corners apart
    by_kind = res.metrics["validation_reprojection_rms_px_by_kind"]
    assert set(by_kind) == {"saddle", "edge"} and by_kind["saddle"] < 1.0
    # the 1 % shrink of the marker quads comes back as the marker-corner scale (the saddle corners hold the pose)
    scale = res.metrics["marker_corner_scale"]
    assert scale["n_markers"] > 50 and abs(scale["scale_percent"] + 1.0) < 0.2, scale


def test_features_both_with_a_marker_missing_a_corner_is_refused(tmp_path):
    problem = board_problem(BOTH, seed=4, n=12, sigma_px=0.1)
    _write_dataset(tmp_path, problem, shrink=1.0, drop_one_corner=True)
    with pytest.raises(InputError, match="needs the 4 corners of each marker"):
        fgcal.solve(fgcal.load_dataset(tmp_path), "staged")


AUTO = CharucoBoardSpec(7, 5, 0.04, 0.03, "DICT_4X4_50", features="auto")


def test_features_auto_picks_saddle_corners_when_the_marker_corners_are_biased(tmp_path):
    problem = board_problem(AUTO, seed=5, n=16, sigma_px=0.1)
    _write_dataset(tmp_path, problem, shrink=0.9, target=AUTO)      # a 10 % response bias of the marker quads
    ds = fgcal.load_dataset(tmp_path)
    assert ds.target.features == "auto"
    res = fgcal.solve(ds, "graph", compute_covariance=False, outliers=None, model="dh", estimate_noise=False)
    assert res.converged
    c = next(c for c in res.metrics["choices"] if c["what"] == "features")
    assert [r["candidate"] for r in c["rows"]] == ["corners", "markers", "both"]
    assert c["chosen"] == "corners" and c["baseline"] == "corners"
    means = {r["candidate"]: r["mean_px"] for r in c["rows"]}
    assert means["markers"] > 1.5 * means["corners"], means     # scored on the same left-out saddle corners
    assert "validation_reprojection_rms_px_by_kind" not in res.metrics   # solved on the saddle corners alone


def test_a_bad_features_value_is_one_line(tmp_path):
    with pytest.raises(InputError, match=r"features must be one of \['corners', 'markers', 'both', 'auto'\]") as e:
        board_spec_from_dict({**AUTO.to_dict(), "features": "saddle"})
    assert "\n" not in str(e.value)
