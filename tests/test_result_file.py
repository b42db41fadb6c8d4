"""The result folder's file format, fgcal.io.result_file (issue 21 step 5): a folder written by fgcal on
2026-12-15 (before ``cost_name``, ``robot_nominal.yaml`` and ``error_model:``) still loads, and a result saved,
loaded and saved again writes the same bytes (the typed result <-> ResultFile <-> calibration.yaml)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from fgcal.io.result_file import ResultError, ResultFile, read_result_folder, write_result_folder
from fgcal.records.result import CalibrationResult, load_result

#: a staged result folder written by fgcal 1655892^ (2026-12-15: the UR5 demo cell, 12 + 4 configurations)
OLD = Path(__file__).resolve().parent / "data" / "result-2026-12-15-staged"


def _same(a: dict, b: dict) -> bool:
    """Equal mappings, NaN equal to NaN (compared as YAML text)."""
    return yaml.safe_dump(a) == yaml.safe_dump(b)


def test_a_result_folder_written_on_2026_12_15_still_loads():
    res = load_result(OLD)
    raw = yaml.safe_load((OLD / "calibration.yaml").read_text())
    assert (res.method, res.setup.name, res.kind.value, res.converged) == ("staged", "eye-to-hand", "camera", True)
    assert res.robot is not None and res.robot_nominal is None           # no robot_nominal.yaml then
    assert res.error_model.free_twists                                  # no error_model: key: the staged POE
    assert [p["name"] for p in raw["parameters"]] == res.parameter_names
    np.testing.assert_array_equal(res.parameter_values, [p["value"] for p in raw["parameters"]])
    # history records without cost_name / cost_unit: the staged method's cost
    assert "cost_name" not in raw["history"][0]
    assert {(it.cost_name, it.cost_unit) for it in res.history} == {("mean calibration position error", "mm")}
    assert [it.cost for it in res.history] == [h["cost"] for h in raw["history"]]
    assert len(res.residuals.du) == len((OLD / "residuals.csv").read_text().splitlines()) - 1
    assert res.get_verdict().status == raw["verdict"]["status"]
    assert res.identifiability.rank == raw["identifiability"]["rank"]


def test_saved_loaded_and_saved_again_writes_the_same_bytes(tmp_path):
    """Every file but the marker map's quaternions, which go through a rotation matrix (equal to ~1e-15)."""
    folder = load_result(OLD).save(tmp_path / "r")
    before = {name: (folder / name).read_text() for name in ("calibration.yaml", "robot.yaml", "residuals.csv",
                                                             "report.md")}
    load_result(folder).save(folder, force=True)            # the same folder: report.md names it
    first, again = yaml.safe_load(before["calibration.yaml"]), yaml.safe_load((folder / "calibration.yaml").read_text())
    quats = [[m["quat_wxyz"] for m in d.pop("marker_map")["markers"].values()] for d in (first, again)]
    np.testing.assert_allclose(quats[0], quats[1], rtol=0, atol=1e-14)
    assert _same(first, again)
    strip = before["calibration.yaml"].split("marker_map:")[0]
    assert (folder / "calibration.yaml").read_text().startswith(strip)
    for name in ("robot.yaml", "residuals.csv", "report.md"):
        assert (folder / name).read_text() == before[name], name
    assert first["error_model"] == "poe" and first["history"][0]["cost_name"] == "mean calibration position error"


def test_the_plain_record_is_what_the_typed_result_writes(tmp_path):
    res = load_result(OLD)
    content = res.to_file()
    assert isinstance(content, ResultFile)
    assert _same(content.to_mapping(), res.to_mapping())
    assert content.robot.extra["calibration"]["status"] == res.get_verdict().status   # robot.yaml's status block
    folder = write_result_folder(tmp_path / "r", content, "# report\n")
    back = read_result_folder(folder)
    assert (back.method, back.setup, back.parameter_names) == (content.method, content.setup, content.parameter_names)
    again = CalibrationResult.from_file(back).to_mapping()
    assert again.pop("marker_map")["markers"].keys() == content.to_mapping()["marker_map"]["markers"].keys()
    assert _same(again, {k: v for k, v in res.to_mapping().items() if k != "marker_map"})
    assert (folder / "report.md").read_text() == "# report\n"


def test_an_existing_folder_is_replaced_only_with_force(tmp_path):
    folder = load_result(OLD).save(tmp_path / "r")
    with pytest.raises(ResultError, match=r"exists; pass force=True"):
        load_result(OLD).save(folder)
    assert load_result(OLD).save(folder, force=True) == folder


def test_the_typed_warnings_and_scales_load_from_main_s_spelling_and_save_it_again(tmp_path):
    """The spelling main (59f07a7) writes for the warnings, the marker-corner scale, the target-scale evidence and
    the per-image RMS, added to the 2026-12-15 folder: read as their records, written back key for key."""
    import shutil

    folder = shutil.copytree(OLD, tmp_path / "old")
    raw = yaml.safe_load((folder / "calibration.yaml").read_text())
    added = {"per_image_rms_px": {"img_000.png": 0.38, "img_001.png": 0.41},
             "warnings": ["frame check (not enforced): the poses fit better inverted",
                          "hand-eye consistency is poor (6.1 mm / 0.6 deg)"],
             "marker_corner_scale": {"scale": 0.991, "scale_percent": -0.9, "n_markers": 48, "estimated": False,
                                     "edge_shift_px": -0.31, "median_side_px": 35.2,
                                     "residual_scale_percent_by_outcome": {"edge": -0.8, "subpix": -1.4},
                                     "note": "measured after the solve, not a variable of it"},
             "target_scale_evidence": {"scale": 1.0004, "sigma": 0.0011, "status": "converged",
                                       "robot_dimension_sigma_m": 0.002}}
    raw["metrics"].update(added)
    (folder / "calibration.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    res = load_result(folder)
    assert list(res.warnings) == added["warnings"] and res.warnings.codes == ("", "")   # written before the codes
    scale = res.camera_evaluation.marker_corner_scale
    assert (scale.estimated, scale.n_markers, scale.note) == (False, 48, added["marker_corner_scale"]["note"])
    assert (res.target_scale_evidence.scale, res.target_scale_evidence.status) == (1.0004, "converged")
    assert res.per_image_rms_px == added["per_image_rms_px"]
    saved = yaml.safe_load((res.save(tmp_path / "again") / "calibration.yaml").read_text())["metrics"]
    for key, value in added.items():
        assert list(saved[key]) == list(value) and saved[key] == value, key     # the keys in the order written
    assert "-0.900 % (measured after the solve" in (tmp_path / "again" / "report.md").read_text()
