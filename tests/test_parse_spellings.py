"""Option spellings parsed once into their types (issue 21): each parse function accepts the spelling or the member
and names the allowed spellings on a bad one."""

import numpy as np
import pytest

from fgcal.errors import InputError
from fgcal.factors.robust import LOSSES, Loss, apply_robust, parse_loss, robust_scale, robust_weight
from fgcal.kinematics.dh import CONVENTIONS, DHConvention, DHRow, link_transform, parse_dh_convention
from fgcal.kinematics.dh_fit import fit_dh


def test_parse_loss():
    assert [parse_loss(s) for s in LOSSES] == [Loss.NONE, Loss.HUBER, Loss.CAUCHY]
    assert parse_loss(Loss.HUBER) is Loss.HUBER and Loss.HUBER == "huber" and repr(Loss.HUBER) == "'huber'"
    with pytest.raises(InputError, match=r"GraphOptions.loss must be one of \('none', 'huber', 'cauchy'\), got 'Hub"):
        parse_loss("Huber", "GraphOptions.loss")
    with pytest.raises(InputError, match="robust loss must be one of"):
        robust_weight(np.ones(2), "tukey", 3.0)
    for bad in (None, 1, ["huber"]):
        with pytest.raises(InputError, match=r"robust loss must be one of \('none', 'huber', 'cauchy'\), got"):
            parse_loss(bad)


def test_robust_functions_take_the_spelling_or_the_loss():
    r = np.array([[0.5, 0.0], [4.0, 3.0]])
    for loss in LOSSES:
        e_text, J_text = apply_robust(r, loss, 3.0)
        e_type, J_type = apply_robust(r, Loss(loss), 3.0)
        assert np.array_equal(e_text, e_type) and (J_text is None) == (J_type is None)
        assert np.array_equal(robust_scale(np.array([1.0, 5.0]), loss, 3.0)[0],
                              robust_scale(np.array([1.0, 5.0]), Loss(loss), 3.0)[0])
    assert apply_robust(r, Loss.NONE, 3.0)[1] is None
    assert robust_weight(np.array([5.0]), Loss.HUBER, 3.0)[0] == pytest.approx(0.6)


def test_parse_dh_convention():
    assert [parse_dh_convention(c) for c in CONVENTIONS] == [DHConvention.DH, DHConvention.MDH]
    assert parse_dh_convention(DHConvention.MDH) is DHConvention.MDH
    with pytest.raises(InputError, match=r"DH convention must be one of \('dh', 'mdh'\), got 'MDH'"):
        parse_dh_convention("MDH")
    with pytest.raises(InputError, match="DH convention must be one of"):
        link_transform(DHRow("j", a=0.1), 0.3, "sdh")
    row = DHRow("j", d=0.1, a=0.2, alpha=0.5)
    assert np.array_equal(link_transform(row, 0.3, "mdh"), link_transform(row, 0.3, DHConvention.MDH))


def test_dh_fit_records_the_spelling(ur5):
    fit = fit_dh(ur5, DHConvention.MDH, refine=False)
    assert type(fit.convention) is str and fit.convention == "mdh"


def test_error_model_kind_is_parsed_once():
    from fgcal.kinematics.error_model import MODEL_KINDS, ErrorModel, ModelKind

    m = ErrorModel("dh", 6, compliance=(1,))
    assert m.kind is ModelKind.DH and type(m.name) is str and m.name == "dh+compliance[2]"
    assert type(ErrorModel(ModelKind.POE, 6).name) is str and ErrorModel(ModelKind.POE, 6).free_twists
    assert [ErrorModel(k, 2).n_params for k in MODEL_KINDS] == [0, 2, 8, 12]
    with pytest.raises(InputError, match=r"error model kind must be one of \('frames', 'offsets', 'dh', 'poe'\)"):
        ErrorModel("DH", 6)
    with pytest.raises(InputError, match="poe's free"):
        ErrorModel(ModelKind.POE, 6, gains=True)


def test_learning_curve_table_marks_the_hand_eye_init():
    from types import SimpleNamespace

    from fgcal.records.comparison import LearningCurve
    from fgcal.report.tables import _learning_curve_table, parse_hand_eye_init

    rows = [{"method": "graph", "n_poses": n, "status": "converged", "init": init, "position_mean_mm": 0.1,
             "orientation_mean_deg": 0.01} for n, init in ((6, "hand-eye"), (10, "staged"))]
    comp = SimpleNamespace(learning_curve=LearningCurve("truth", [6, 10], rows, list(range(10))), methods=["graph"])
    (table,) = _learning_curve_table(comp)
    assert [r[-1] for r in table.rows] == ["converged (hand-eye init)", "converged"]
    assert "Hand-eye init: the graph started" in table.note
    assert [parse_hand_eye_init(r) for r in rows] == [True, False] and not parse_hand_eye_init({})
    rows[0]["init"] = "staged"
    (table,) = _learning_curve_table(comp)
    assert [r[-1] for r in table.rows] == ["converged", "converged"] and "Hand-eye init" not in table.note


def test_parse_drift_case():
    from fgcal.sim.drift import CASES, DriftCase, drifted, parse_drift_case

    assert [parse_drift_case(c) for c in CASES] == list(DriftCase)
    assert parse_drift_case(DriftCase.NONE) is DriftCase.NONE
    with pytest.raises(InputError, match=r"drift case must be one of \('none', 'camera', .*\), got 'None'"):
        parse_drift_case("None")
    with pytest.raises(InputError, match="drift case must be one of"):
        drifted(None, "bump", np.random.default_rng(0))


def test_refine_method_is_parsed():
    from fgcal.vision.corners import REFINE_METHODS, Refine
    from fgcal.vision.detect import refine

    assert REFINE_METHODS == ("edge", "subpix", "contour", "apriltag", "none")
    corners = np.array([[[10.0, 10.0], [20.0, 10.0], [20.0, 20.0], [10.0, 20.0]]])
    image = np.zeros((32, 32), np.uint8)
    for method in ("none", Refine.NONE):
        out, ok, reasons = refine(image, corners, method)
        assert np.array_equal(out, corners) and ok.all() and reasons == ["ok"]
    with pytest.raises(InputError, match=r"corner refinement must be one of \('edge', 'subpix', .*\), got 'harris'"):
        refine(image, corners, "harris")


def test_board_features_are_parsed_by_the_board():
    from dataclasses import replace

    from fgcal.vision.boards import FEATURES, BoardFeatures, CharucoBoardSpec, has_both_features, parse_board_features

    board = CharucoBoardSpec(7, 5, 0.04, 0.03, "DICT_4X4_50", features="auto")
    assert board.features is BoardFeatures.AUTO and has_both_features(board)
    assert board.to_dict()["features"] == "auto" and type(board.to_dict()["features"]) is str
    assert CharucoBoardSpec.from_dict(board.to_dict()) == board and repr(board).endswith("features='auto')")
    assert replace(board, features="corners").features is BoardFeatures.CORNERS
    assert not has_both_features(replace(board, features=BoardFeatures.MARKERS))
    assert [parse_board_features(f) for f in FEATURES] == list(BoardFeatures)
    with pytest.raises(InputError, match=r"charuco features must be one of \['corners', 'markers', 'both', 'auto'\]"):
        replace(board, features="Auto")


def test_edge_response_and_board_method_are_parsed():
    from fgcal.validate import AUTO, parse_auto
    from fgcal.vision.board_detect import BoardDetector
    from fgcal.vision.boards import ChessboardSpec
    from fgcal.vision.corners import EdgeRefineOptions, EdgeResponse

    assert EdgeRefineOptions().response is EdgeResponse.LINEAR
    opts = EdgeRefineOptions(response="auto", early_pass_profiles=8)
    assert opts.response is EdgeResponse.AUTO and opts.profiles_in_pass(False) == opts.profiles_per_edge
    assert EdgeRefineOptions(response="gamma", early_pass_profiles=8).profiles_in_pass(False) == 8
    with pytest.raises(InputError, match=r"response must be one of \('linear', 'gamma', 'auto'\), got 'srgb'"):
        EdgeRefineOptions(response="srgb")
    board = ChessboardSpec(9, 6, 0.03)
    assert parse_auto("auto") is AUTO
    assert len(BoardDetector(board, "auto").methods) > 1 and BoardDetector(board, AUTO).methods == \
        BoardDetector(board).methods
