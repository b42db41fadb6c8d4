"""One way through: typed solve options from the caller to the solvers, one staged solve shared by the graph."""

import numpy as np
import pytest

from fgcal.errors import InputError
from fgcal.sim.corners import simulate_corner_problem
from fgcal.solvers.pipeline import Init, SolveOptions, solve_methods, solve_problem
from tests.scenes import small_scene


@pytest.fixture(scope="module")
def problem():
    rng = np.random.default_rng(5)
    scene, Q = small_scene(rng, n=24)
    return simulate_corner_problem(scene, Q, np.arange(24) < 18, rng, pixel_sigma_px=0.3)


def test_keyword_options_become_typed_options() -> None:
    o = SolveOptions.from_keywords("nominal", loss="cauchy", max_iterations=7, estimate_marker_map=False)
    assert o.init is Init.NOMINAL and o.graph.loss == "cauchy"
    # a key both methods know goes to both
    assert o.graph.max_iterations == o.staged.max_iterations == 7
    assert o.graph.estimate_marker_map is False and o.staged.estimate_marker_map is False
    with pytest.raises(InputError, match=r"unknown option\(s\) \['colour'\]"):
        SolveOptions.from_keywords(colour="red")
    with pytest.raises(InputError, match=r"\['loss'\] apply to the graph only"):
        SolveOptions.from_keywords(method="staged", loss="cauchy")
    with pytest.raises(InputError, match="init must be one of"):
        SolveOptions(init="random")


def test_one_staged_solve_starts_the_graph_and_options_reach_it(problem) -> None:
    opts = SolveOptions.from_keywords(estimate_joints=False, compute_covariance=False)
    out = solve_methods(problem, ("staged", "graph"), opts)
    staged, graph = out["staged"].result, out["graph"].result
    assert graph.options["estimate_joints"] is False and graph.options["init"] == "staged"
    # the graph's wall time includes the shared staged solve
    assert out["graph"].wall_s > out["staged"].wall_s > 0
    # the same graph as a solve that runs its own staged start (deterministic)
    alone = solve_problem(problem, "graph", options=opts)
    np.testing.assert_allclose(graph.robot.twists, alone.robot.twists, atol=1e-12)
    assert staged.camera_evaluation.vs_truth.position_mean_mm > 0


def test_a_failed_staged_solve_falls_back_to_the_hand_eye_start(problem) -> None:
    few = problem.subset(np.arange(3))   # 3 calibration configurations: too few for the identification
    out = solve_methods(few, ("staged", "graph"), SolveOptions.from_keywords(compute_covariance=False),
                        fallback=True)
    assert out["staged"].result is None and out["staged"].error
    assert out["graph"].result is not None and out["graph"].result.options["init"] == "hand-eye"


def test_residual_tables_and_histories_say_their_units() -> None:
    from fgcal.records.result import Iteration, Residuals

    r = Residuals(np.array(["0", "1"]), np.full(2, -1), np.full(2, -1), np.array([3.0, 4.0]), np.array([0.1, 0.2]),
                  "mm_deg")
    assert r.column_names == ("position_error_mm", "orientation_error_deg")
    assert r.to_csv().splitlines()[0] == "image,marker_id,corner,position_error_mm,orientation_error_deg"
    assert r.rms_by_column()["position_error_mm"] == pytest.approx(np.sqrt(12.5))
    with pytest.raises(InputError, match="needs pixel residuals"):
        r.rms()
    h = Iteration(3, 0.5, "whitened cost", info={"lambda": 1e-3})
    assert h.cost_unit == "-" and h.cost == 0.5 and h.info["lambda"] == 1e-3 and h.to_dict()["iteration"] == 3
    with pytest.raises(InputError, match="unknown cost"):
        Iteration(0, 1.0, "cost")


def test_one_split_rule() -> None:
    from fgcal.errors import DatasetError
    from fgcal.io.dataset import calibration_rows

    pose = np.repeat(np.arange(10), 2)                       # two frames per pose
    labelled = np.where(pose < 7, "calibration", "validation")
    assert calibration_rows(labelled, pose).tolist() == (pose < 7).tolist()
    empty = np.full(20, "")
    cal = calibration_rows(empty, pose)                      # no labels: seeded random split by pose id
    assert cal.sum() == 14 and all(len(set(cal[pose == p])) == 1 for p in range(10))
    assert calibration_rows(labelled, pose, split_seed=0).tolist() == cal.tolist()   # the seed overrides
    partial = labelled.copy()
    partial[3] = ""
    with pytest.raises(DatasetError, match=r"labels 19 of 20 rows.*data row 4 has none"):
        calibration_rows(partial, pose, where="ds/samples.csv")
