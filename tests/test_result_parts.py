"""The result's typed parts and their builders (issue 21 step 5): ``Choice`` records with to_dict / from_dict,
``CalibrationResult.add_choices`` / ``choices`` and ``note_options``, which give a copied result its own lists."""

from __future__ import annotations

from dataclasses import replace

import pytest
import yaml

from fgcal.errors import InputError
from fgcal.records.choices import RULE, Choice
from fgcal.records.result import CalibrationResult, load_result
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
