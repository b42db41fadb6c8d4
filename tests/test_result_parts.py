"""The result's typed parts and their builders (issue 21 step 5): the ``Choice``, ``NoiseEstimate``,
``OutlierSummary`` and ``BootstrapSummary`` records with to_dict / from_dict, ``CalibrationResult.add_choices`` /
``choices``, ``set_noise_estimation`` / ``noise_estimation``, ``set_outliers`` / ``outliers``, ``set_bootstrap`` /
``bootstrap`` and ``note_options``, which give a copied result its own lists."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from fgcal.errors import InputError
from fgcal.io.robot_file import load_robot
from fgcal.kinematics.error_model import ErrorModel
from fgcal.records.bootstrap_summary import BootstrapSummary
from fgcal.records.camera_evaluation import SAVED_KEYS, CameraEvaluation, PredictedError, TruthErrors
from fgcal.records.choices import RULE, Choice
from fgcal.records.frame_check import FrameCheck
from fgcal.records.identifiability import CovarianceSummary
from fgcal.records.model_selection import SelectionResult
from fgcal.records.model_values import ModelValues
from fgcal.records.noise_estimate import NoiseEstimate
from fgcal.records.outlier_summary import OutlierSummary
from fgcal.records.result import CalibrationResult, load_result
from fgcal.records.scales import MarkerCornerScale, TargetScaleEvidence
from fgcal.records.validation import SplitCounts, Validation
from fgcal.records.verdict import Verdict
from fgcal.records.warnings import Warnings
from fgcal.solvers.core import choices as solver_choices

NOISE = Choice("noise", "declared", "estimated",
               [{"candidate": "declared", "mean_px": 0.48, "se_px": 0.002, "n_images": 30, "chosen": False},
                {"candidate": "estimated", "mean_px": 0.47, "se_px": 0.0, "n_images": 30, "chosen": True}])
REFIT = Choice("outlier refit", "4 robust σ (declared)", "4 robust σ (declared)", note="nothing to cross-validate",
               unit="mm", rule="blocked folds")


def _result() -> CalibrationResult:
    return CalibrationResult(method="graph", setup="eye-to-hand", robot=None, robot_nominal=None, converged=True,
                             status="converged", metrics={"reprojection_rms_px": 0.4}, options={"loss": "huber"})


def test_a_choice_round_trips_through_its_dict():
    for c in (NOISE, REFIT, Choice("intrinsics", "declared camera", "declared camera")):
        assert Choice.from_dict(c.to_dict()) == c
    assert Choice("x", "a", "a").rule == RULE
    assert solver_choices.Choice is Choice          # the solvers' name for it is the record


def test_add_choices_appends_prepends_and_replaces():
    res = _result()
    res.add_choices([NOISE])
    res.add_choices([REFIT])
    assert [c.what for c in res.choices] == ["noise", "outlier refit"]
    res.add_choices([Choice("features", "corners", "corners")], first=True)
    assert [c.what for c in res.choices] == ["features", "noise", "outlier refit"]
    res.add_choices([REFIT], replace=True)
    assert res.choices == [REFIT]
    assert list(res.metrics) == ["reprojection_rms_px", "choices"]     # where the file writes it


def test_a_copied_result_keeps_its_own_choices_and_options():
    res = _result()
    res.add_choices([NOISE])
    copy = replace(res, metrics=dict(res.metrics))
    copy.add_choices([REFIT])
    copy.note_options(init="staged")
    assert [c.what for c in res.choices] == ["noise"] and res.options == {"loss": "huber"}
    assert [c.what for c in copy.choices] == ["noise", "outlier refit"]


def test_note_options_keeps_a_recorded_setting_in_its_place():
    res = _result()
    res.note_options(init="staged", split_seed=3)
    res.note_options(loss="cauchy")
    assert list(res.options.items()) == [("loss", "cauchy"), ("init", "staged"), ("split_seed", 3)]


def test_saved_choices_load_typed(tmp_path):
    res = _result()
    res.add_choices([NOISE, REFIT])
    folder = res.save(tmp_path / "r")
    assert yaml.safe_load((folder / "calibration.yaml").read_text())["metrics"]["choices"][1]["unit"] == "mm"
    assert load_result(folder).choices == [NOISE, REFIT]


def test_a_malformed_choice_is_a_one_line_error_naming_it():
    res = _result()
    res.add_choices([NOISE])
    res.metrics["choices"].append({"what": "intrinsics", "chosen": "declared camera"})
    with pytest.raises(InputError, match=r"metrics.choices\[1\]: expected a mapping with what, baseline and chosen"):
        _ = res.choices


def test_a_noise_estimate_round_trips_and_records_whether_it_was_used(tmp_path):
    est = NoiseEstimate({"corners": 0.3, "encoder": 1e-4}, {"corners": 0.31, "encoder": 9e-5}, {"corners": 1288,
                        "encoder": 180}, {"corners": 1171.4, "encoder": 15.8}, {"corners": True, "encoder": True},
                        [{"round": 1, "scales": {"corners": 1.03, "encoder": 0.9}}], True)
    assert "used" not in est.to_dict() and NoiseEstimate.from_dict(est.to_dict()) == est
    res = _result()
    res.set_noise_estimation(replace(est, used=False))
    assert res.metrics["noise_estimation"]["used"] is False
    assert res.metrics["noise_estimation"]["groups"]["corners"]["unit"] == "px"
    assert load_result(res.save(tmp_path / "r")).noise_estimation == replace(est, used=False)
    with pytest.raises(InputError, match=r"metrics.noise_estimation: expected groups with declared and estimated"):
        res.metrics["noise_estimation"] = {"groups": {"corners": {"declared": 0.3}}}
        _ = res.noise_estimation


def test_the_outlier_summary_writes_only_its_kinds_counts(tmp_path):
    camera = OutlierSummary({"gate": 3, "refit": 5}, 1)
    hand_eye = OutlierSummary({"refit": 2}, 0, images_kept_after_cv=1, image_rejection_cv={"kept_px": 0.5},
                              images_dropped=2)
    tracker = OutlierSummary(measurements_dropped=4)
    assert list(camera.to_dict()) == ["corners_dropped", "markers_dropped"]
    assert list(hand_eye.to_dict()) == ["corners_dropped", "markers_dropped", "images_kept_after_cv",
                                        "image_rejection_cv", "images_dropped"]
    assert tracker.to_dict() == {"measurements_dropped": 4}
    for s in (camera, hand_eye, tracker):
        assert OutlierSummary.from_dict(s.to_dict()) == s
    res = _result()
    res.set_outliers(hand_eye)
    assert load_result(res.save(tmp_path / "r")).outliers == hand_eye
    res.metrics["outliers"] = {"corners_dropped": {}, "pixels_dropped": 3}
    with pytest.raises(InputError, match=r"metrics.outliers: expected a mapping of \['corners_dropped'"):
        _ = res.outliers


def test_a_bootstrap_summary_round_trips_through_the_result_and_its_verdict(tmp_path):
    boot = BootstrapSummary(20, 1, 0.12, 0.31, 0.1, 1.4, {"shoulder_pan.wx": 2e-5, "shoulder_pan.vx": 3e-6})
    assert BootstrapSummary.from_dict(boot.to_dict()) == boot
    res = _result()
    res.verdict = Verdict("calibrated")
    res.set_bootstrap(boot)
    saved = yaml.safe_load((res.save(tmp_path / "r") / "calibration.yaml").read_text())
    assert list(saved["metrics"]["bootstrap"]) == ["n_runs", "n_failed", "position_spread_mean_mm",
                                                   "position_spread_max_mm", "covariance_position_sigma_mean_mm",
                                                   "parameter_std_over_sigma_median", "parameter_std"]
    back = load_result(tmp_path / "r")
    assert back.bootstrap == boot and back.get_verdict().bootstrap == boot
    assert back.get_verdict().lines()[-1] == ("- run-to-run (bootstrap over 20 resamplings of the configurations): "
                                              "predicted tool position varies by 0.120 mm (1σ, mean over the "
                                              "validation configurations) vs 0.100 mm from the covariance")
    res.metrics["bootstrap"] = {"n_runs": 3}
    with pytest.raises(InputError, match=r"metrics.bootstrap: expected a mapping with n_runs and n_failed"):
        _ = res.bootstrap


def test_a_frame_check_round_trips_through_the_result(tmp_path):
    inf = float("inf")
    fc = FrameCheck({"as given": {"position_mean_mm": 0.4, "rotation_mean_deg": 0.02},
                     "inverted": {"position_mean_mm": 210.0, "rotation_mean_deg": 31.0},
                     "millimetres": {"position_mean_mm": inf, "rotation_mean_deg": inf, "error": "degenerate"}},
                    "as given", False)
    assert FrameCheck.from_dict(fc.to_dict()) == fc
    assert fc.scores["as given"] == pytest.approx(0.4 / 5.0 + 0.02 / 0.5)
    res = _result()
    res.set_frame_check(fc)
    saved = yaml.safe_load((res.save(tmp_path / "r") / "calibration.yaml").read_text())
    assert list(saved["metrics"]["frame_check"]) == ["as given", "inverted", "millimetres", "best", "poor"]
    assert load_result(tmp_path / "r").frame_check == fc
    res.metrics["frame_check"] = {"inverted": {"position_mean_mm": 1.0, "rotation_mean_deg": 0.1}, "best": "inverted",
                                  "poor": True}
    with pytest.raises(InputError, match=r"metrics.frame_check: expected the hypotheses \('as given', ...\)"):
        _ = res.frame_check


def test_a_model_selection_round_trips_through_the_result(tmp_path):
    scores = {"mean_mm": 0.38, "se_mm": 0.01, "rms_mm": 0.45, "max_mm": 1.2, "folds_mm": [0.37, 0.39]}
    rows = [{"model": m, "prior_scale": s, "free_parameters": p, "rank": p, "cond": 12.5, "kfold": scores,
             "blocked": scores} for m, s, p in (("dh", 1.0, 36), ("dh+compliance[2,3]", None, 38))]
    sel = SelectionResult.of_rows(rows, "dh+compliance[2,3]", None, "lowest blocked mean", {"kfold": ["k1", "k2"]},
                                  {"method": "one-step", "total_s": 1.5})
    assert SelectionResult.from_dict(sel.to_dict()) == sel and sel.to_dict()["rows"] == rows    # keys and order kept
    assert list(sel.to_dict()["rows"][0]["kfold"]) == list(scores)
    assert sel.rows[1].blocked.mean == 0.38 and sel.rows[1].prior_scale is None and sel.rows[0].kfold.unit == "mm"
    res = _result()
    res.set_model_selection(sel)
    saved = yaml.safe_load((res.save(tmp_path / "r") / "calibration.yaml").read_text())
    assert list(saved["metrics"]["model_selection"]) == ["rows", "chosen_model", "chosen_prior_scale", "reason",
                                                         "splits", "timings", "unit"]
    back = load_result(tmp_path / "r").model_selection
    assert back == sel and "| dh+compliance[2,3] | none | 38 |" in back.markdown()
    res.metrics["model_selection"] = {"rows": []}
    with pytest.raises(InputError, match=r"metrics.model_selection: expected a mapping with rows, chosen_model and"):
        _ = res.model_selection
    res.metrics["model_selection"] = {**sel.to_dict(), "rows": [{**rows[0], "kfold": {"mean_px": 0.4}}]}
    with pytest.raises(InputError, match=r"metrics.model_selection.rows\[0\].kfold: expected a mapping of \['mean_mm'"):
        _ = res.model_selection


def test_the_model_values_round_trip_through_the_result_in_the_models_order(tmp_path):
    robot = load_robot(Path(__file__).resolve().parents[1] / "configs" / "robots" / "ur10.yaml")
    model = ErrorModel.from_name("dh+compliance[2,3]", robot)
    values = ModelValues.of(model, robot, model.zero()).with_compliance_sigmas(
        ["shoulder_lift.compliance", "elbow.compliance", "elbow.theta"], np.array([2e-7, 3e-7, 1e-4]))
    assert values.compliance_sigma_urad_per_nm == pytest.approx({"shoulder_lift": 0.2, "elbow": 0.3})
    assert ModelValues.from_dict(values.to_dict()) == values
    assert list(values.to_dict()) == [*model.values(robot, model.zero()), "n_parameters",
                                      "compliance_sigma_urad_per_nm"]          # the key order files had
    assert ModelValues.of(ErrorModel("poe", 6)).to_dict() == {"model": "poe", "n_parameters": 36}
    res = _result()
    res.set_model_values(values)
    assert load_result(res.save(tmp_path / "r")).model_values == values
    res.metrics["model"] = {"model": "dh", "n_parameters": 24, "twist_ppm": [1.0]}
    with pytest.raises(InputError, match=r"metrics.model: expected a mapping with model, n_parameters and values"):
        _ = res.model_values


def test_the_validation_scores_round_trip_and_write_only_their_kinds_keys(tmp_path):
    tracker = Validation(n=40, position_mean_mm=0.37, position_rms_mm=0.41, position_max_mm=1.1,
                         orientation_mean_deg=float("nan"), orientation_max_deg=float("nan"))     # point rows
    hand_eye = Validation(n_images=8, images=["img_016.png", "img_017.png"], reprojection_rms_px=0.45,
                          position_mean_mm=0.9, position_rms_mm=1.0, position_max_mm=2.1, orientation_mean_deg=0.05,
                          orientation_rms_deg=0.06, orientation_max_deg=0.1, n_pnp=8)
    assert list(tracker.to_dict()) == ["n", "position_mean_mm", "position_rms_mm", "position_max_mm",
                                       "orientation_mean_deg", "orientation_max_deg"]    # solvers' evaluate order
    assert Validation.from_dict(hand_eye.to_dict()) == hand_eye
    res = _result()
    res.set_validation(tracker)
    back = load_result(res.save(tmp_path / "r"))
    assert back.validation.to_dict() == pytest.approx(tracker.to_dict(), nan_ok=True)
    assert back.accuracy("measured").position_mean_mm == 0.37          # the same mapping, as an ErrorSummary
    res.metrics["validation"] = {"n": 3, "position_median_mm": 0.2}
    with pytest.raises(InputError, match=r"metrics.validation: expected a mapping of \['n', 'n_images'"):
        _ = res.validation


def test_the_camera_evaluation_round_trips_in_its_flat_keys_and_their_order(tmp_path):
    truth = TruthErrors(10, 0.12, 0.14, 0.3, 0.01, 0.012, 0.03, [0.05, 0.06, 0.07], [0.004, 0.005, 0.006])
    cell = replace(truth, hand_eye_error_position_mm=0.2, hand_eye_error_rotation_deg=0.02)
    ev = CameraEvaluation(0.46, 0.45, 2, {"img_030.png": 0.44, "img_031.png": 0.47}, {"saddle": 0.4},
                          MarkerCornerScale(0.998, -0.2, False, n_markers=12),
                          PredictedError(0.56, 0.66, [0.5, 0.66]), PredictedError(0.23, 0.29, [0.2, 0.29], "ΔP"),
                          truth, truth, cell, 0.8)
    assert CameraEvaluation.from_dict(ev.to_dict()) == ev
    assert list(ev.to_dict()) == list(SAVED_KEYS.values())            # the order the files had
    res = _result()
    res.set_camera_evaluation(ev)
    res.metrics["n_validation"] = 2
    res.set_camera_evaluation(replace(ev, marker_map_position_error_rms_mm=None, reprojection_rms_px=0.5))
    keys = list(res.metrics)
    assert keys[:2] == ["reprojection_rms_px", "validation_reprojection_rms_px"] and keys[-1] == "n_validation"
    assert "marker_map_position_error_rms_mm" not in keys                 # what the new record has not is gone
    back = load_result(res.save(tmp_path / "r"))
    assert back.camera_evaluation == res.camera_evaluation and back.validation_reprojection_rms_px == 0.5
    assert back.accuracy("truth") == truth.summary and back.accuracy("truth").position_mean_mm == 0.12
    assert back.camera_evaluation.vs_truth_cell.hand_eye_error_position_mm == 0.2
    assert _result().camera_evaluation == CameraEvaluation() and _result().accuracy("truth") is None
    res.metrics["validation_vs_truth"] = {"n": 3, "position_mean_mm": 0.2}
    with pytest.raises(InputError, match=r"metrics.validation_vs_truth: expected a mapping of \['n', "):
        _ = res.camera_evaluation
    res.metrics["validation_vs_truth"] = truth.to_dict()
    res.metrics["marker_corner_scale"] = {"scale_percent": 1.0}
    with pytest.raises(InputError, match=r"metrics.marker_corner_scale: expected a mapping with scale"):
        _ = res.camera_evaluation


def test_an_old_result_files_truth_errors_load_without_their_later_keys():
    folder = Path(__file__).resolve().parent / "data" / "result-2026-12-15-staged"
    ev = load_result(folder).camera_evaluation
    assert ev.n_images is not None and ev.per_image_rms_px is None        # written before the per-image RMS
    assert ev.vs_truth.orientation_mean_abs_xyz_deg is None and len(ev.vs_truth.position_mean_abs_xyz_mm) == 3
    assert ev.vs_truth_cell.hand_eye_error_position_mm is not None and ev.vs_truth.hand_eye_error_position_mm is None


def test_warnings_and_the_tracker_calibration_scores_are_typed(tmp_path):
    res = _result()
    assert res.warnings == Warnings() and not res.warnings
    res.set_warnings(Warnings(("frame check: inverted fits better",)))
    copy = replace(res, metrics=dict(res.metrics))
    assert "warning_codes" not in res.metrics                  # no code: the file as before the codes
    copy.add_warning("tool_pose_prior_held", "tool-pose prior held")
    assert list(res.warnings) == ["frame check: inverted fits better"]           # the copy has its own list
    assert copy.warnings.texts == ("frame check: inverted fits better", "tool-pose prior held")
    assert copy.warnings.codes == ("", "tool_pose_prior_held")
    assert copy.metrics["warnings"] == ["frame check: inverted fits better", "tool-pose prior held"]   # the file's
    assert copy.metrics["warning_codes"] == ["", "tool_pose_prior_held"]
    with pytest.raises(InputError, match=r"warning code 'held' is not one of \['frame_check_not_enforced'"):
        copy.add_warning("held", "tool-pose prior held")
    fit = Validation(n=160, position_mean_mm=0.33, position_rms_mm=0.37, position_max_mm=0.99,
                     orientation_mean_deg=0.04, orientation_max_deg=0.1)
    copy.set_calibration_scores(fit)
    back = load_result(copy.save(tmp_path / "r"))
    assert back.calibration_scores == fit and back.warnings == copy.warnings
    assert back.warnings.pairs() == [("", "frame check: inverted fits better"),
                                     ("tool_pose_prior_held", "tool-pose prior held")]
    back.metrics["warning_codes"] = ["tool_pose_prior_held"]
    with pytest.raises(InputError, match=r"metrics.warning_codes: expected one code .* per warning \(2\)"):
        _ = back.warnings
    back.set_warnings(Warnings(("a",)))
    assert "warning_codes" not in back.metrics and back.warnings.codes == ("",)
    back.metrics["warnings"] = "inverted"
    with pytest.raises(InputError, match=r"metrics.warnings: expected a list of texts"):
        _ = back.warnings
    back.metrics["calibration"] = {"n": 3, "position_median_mm": 0.2}
    with pytest.raises(InputError, match=r"metrics.calibration: expected a mapping of \['n', 'n_images'"):
        _ = back.calibration_scores


def test_the_marker_corner_scale_keeps_the_key_order_of_each_kind_and_loads_older_spellings():
    estimated = {"scale": 0.99, "scale_percent": -1.0, "sigma": 1e-4, "sigma_percent": 0.01, "estimated": True,
                 "n_markers": 60, "residual_scale_percent": 0.001, "median_side_px": 40.0,
                 "residual_scale_percent_by_outcome": {"edge": 0.0}, "edge_shift_px": -0.4}
    measured = {"scale": 0.98, "scale_percent": -2.0, "n_markers": 12, "estimated": False, "edge_shift_px": -0.8,
                "median_side_px": 40.0, "residual_scale_percent_by_outcome": {"edge": -2.0}, "note": "held at 1"}
    for d in (estimated, measured, {k: estimated[k] for k in list(estimated)[:6]}):     # the last: hand-eye's
        rec = MarkerCornerScale.from_dict(d)
        assert list(rec.to_dict().items()) == list(d.items())         # the saved keys in the order written
    first = MarkerCornerScale.from_dict({"scale": 1.01, "scale_percent": 1.0, "n_markers": 5})   # 2026-12-24's
    assert not first.estimated and first.sigma is None
    with pytest.raises(InputError, match=r"marker_corner_scale: expected a mapping of \['scale'"):
        MarkerCornerScale.from_dict({"scale": 1.0, "scale_pct": 0.0})


def test_the_target_scale_evidence_is_typed_and_saved_as_before(tmp_path):
    res = _result()
    assert res.target_scale_evidence is None
    res.set_target_scale_evidence(TargetScaleEvidence(0.998, 0.001, "converged", 2e-3))
    assert res.metrics["target_scale_evidence"] == {"scale": 0.998, "sigma": 0.001, "status": "converged",
                                                    "robot_dimension_sigma_m": 2e-3}
    back = load_result(res.save(tmp_path / "r"))
    assert back.target_scale_evidence == res.target_scale_evidence
    assert "target scale | 0.99800 ± 0.00100" in back.summary_markdown()
    back.metrics["target_scale_evidence"] = {"scale": 0.998}
    with pytest.raises(InputError, match=r"metrics.target_scale_evidence: expected .* \(with \['scale', 'sigma'\]"):
        _ = back.target_scale_evidence


def test_every_typed_key_has_its_reader():
    from fgcal.records.result import TYPED_KEYS

    res = _result()
    for attribute in TYPED_KEYS.values():
        obj = res
        for part in attribute.split("."):
            obj = getattr(obj, part)            # each reader exists (None / empty: not recorded)
    res.metrics["per_image_rms_px"] = {"img_000.png": 0.41}
    assert res.per_image_rms_px == {"img_000.png": 0.41}
    res.metrics["per_image_rms_px"] = [0.41]
    with pytest.raises(InputError, match=r"metrics.per_image_rms_px: expected image name -> RMS"):
        _ = res.per_image_rms_px


def test_the_tool_pose_prior_cv_is_typed_and_saved_as_before(tmp_path):
    from fgcal.records.tool_prior import ToolPriorSelection

    sel = ToolPriorSelection(np.array([0.0, 1e-4]), np.array([0.52, 0.47]), np.array([0.02, 0.0]),
                             np.array([[0.5, 0.54], [0.46, 0.48]]), 1e-4, 1e-4, 4)
    res = _result()
    assert res.tool_pose_prior_cv is None
    res.metrics["tool_pose_prior_cv"] = sel.to_dict()           # as the hand-eye graph records it
    back = load_result(res.save(tmp_path / "r"))
    cv = back.tool_pose_prior_cv
    assert (cv.k, cv.chosen, cv.best) == (4, 1e-4, 1e-4) and cv.images_px.shape == (2, 2)
    assert back.metrics["tool_pose_prior_cv"] == sel.to_dict() and list(cv.to_dict()) == list(sel.to_dict())
    back.metrics["tool_pose_prior_cv"] = {"k": 4, "chosen_sigma": 1e-4}
    with pytest.raises(InputError, match=r"metrics.tool_pose_prior_cv: expected a mapping of \['rule', 'k'"):
        _ = back.tool_pose_prior_cv


def test_the_covariance_summary_and_the_split_are_set_once_and_saved_as_flat_keys(tmp_path):
    res = _result()
    assert res.covariance_summary is None and res.split is None
    res.metrics["covariance_rank"] = 7                      # a stale key of a summary before
    res.set_covariance_summary(CovarianceSummary("marginals", None, 1.002, 0.004, True))
    res.set_split(SplitCounts(30, 10))
    res.set_staged_initialisation_s(1.5)
    assert "covariance_rank" not in res.metrics
    keys = [k for k in res.metrics if k in CovarianceSummary.KEYS]
    assert keys == ["covariance_method", "target_scale", "target_scale_sigma", "scale_determined"]
    back = load_result(res.save(tmp_path / "r"))
    assert back.covariance_summary == CovarianceSummary("marginals", None, 1.002, 0.004, True)
    assert back.split == SplitCounts(30, 10) and back.metrics["staged_initialisation_s"] == 1.5
    back.set_covariance_summary(CovarianceSummary("schur-pinv", 12))
    assert back.covariance_summary == CovarianceSummary("schur-pinv", 12)
    assert "target_scale" not in back.metrics and "scale_determined" not in back.metrics


def test_a_record_setter_refuses_another_type():
    res = _result()
    with pytest.raises(InputError, match="set outliers: expected a OutlierSummary, got dict"):
        res.set_outliers({"corners_dropped": {}})
    assert "outliers" not in res.metrics


def test_the_solve_state_is_a_field_that_is_neither_saved_nor_pickled(tmp_path):
    """``solve_state`` (the graph at the solution, issue 21): set on construction, linearised once on first use, left
    behind by pickling (a worker's result) and by the result folder, not in the result's repr."""
    import pickle

    import gtsam

    from fgcal.records.solve_state import SolveState

    key = gtsam.symbol("x", 0)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(gtsam.PriorFactorVector(key, np.ones(2), gtsam.noiseModel.Isotropic.Sigma(2, 0.5)))
    values.insert(key, np.zeros(2))
    state = SolveState(graph, values, image_factors={0: "img0"})
    res = _result()
    res.solve_state = state
    assert res.in_process_attachments() == ["solve_state"] and "solve_state" not in repr(res)
    assert replace(res, message="a copy").solve_state is None       # a copy does not share the original's graph
    lin = state.linearized()
    assert state.linearized() is lin and lin.size() == 1
    A, b = lin.jacobian()
    assert np.allclose(A, 2 * np.eye(2)) and np.allclose(b, [2.0, 2.0])      # whitened: 1 / 0.5, -(0 - 1) / 0.5
    back = pickle.loads(pickle.dumps(res))
    assert back.solve_state is None and res.solve_state is state and back.message == res.message
    assert "solve_state" not in yaml.safe_dump(res.to_mapping())
    res.save(tmp_path / "r")
    assert load_result(tmp_path / "r").solve_state is None
