"""fgcal plan and fgcal solve predict the same quantity: the registered validation ΔP mean
(:mod:`fgcal.solvers.core.prediction`), with the same default error model."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import fgcal
from fgcal.plan import load_cell
from fgcal.plan.planner import PlanOptions, predict_validation_error, resolve_model
from fgcal.sim.simulate import load_sim_config, simulate
from fgcal.solvers.camera.graph import GraphOptions, model_name
from fgcal.solvers.core.inputs import prepare
from fgcal.solvers.pipeline import SolveOptions, solve_problem

SIM = Path(__file__).resolve().parents[1] / "configs/sim/paper_ur5_ram.yaml"


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pred") / "ds"
    simulate(load_sim_config(SIM, {"mode": "corners", "n_calibration": 14, "n_validation": 6, "repeats": 1,
                                   "seed": 3}), folder, force=True)
    problem = prepare(fgcal.load_dataset(folder))[0]
    res = solve_problem(problem, "graph", options=SolveOptions(estimate_noise=False, outliers=None))
    return problem, res


def test_plan_and_solve_default_to_the_same_model():
    cell, _ = load_cell(SIM)
    assert PlanOptions().model == "default"
    assert resolve_model(cell, "default") == model_name(GraphOptions(), cell.robot) == "dh"
    assert resolve_model(cell, "poe") == "poe"


def test_plan_and_solve_predict_the_same_quantity_on_the_same_poses(solved):
    problem, res = solved
    assert res.converged
    pred = res.camera_evaluation.predicted_error
    assert res.get_verdict().predicted_position_error_mm == pytest.approx(pred.mean_mm)
    assert res.metrics["model"]["model"] == "dh"
    cell, _ = load_cell(SIM)
    cell = replace(cell, noise_model=None)   # corner-level data: white corners of the config's sigma
    cal, val = problem.is_calibration, ~problem.is_calibration
    planned = predict_validation_error(cell, problem.joints[cal], problem.joints[val])
    # the same registered quantity from the plan's Cramér–Rao bound at the nominal cell and from the solve's
    # covariance at its estimate: equal to first order (measured 0.9-1.1)
    print(f"dh: solve {pred.mean_mm:.4f} mm, plan {planned:.4f} mm, measured "
          f"{res.metrics['validation_vs_truth']['position_mean_mm']:.4f} mm")
    assert 0.77 < pred.mean_mm / planned < 1.3
    assert len(pred.per_pose_mm) == val.sum() and pred.max_mm >= pred.mean_mm
    # and it is the validation metric's scale (one noise draw of 6 poses: within 2x)
    measured = res.camera_evaluation.vs_truth.position_mean_mm
    assert 0.5 < measured / pred.mean_mm < 2.0
    # the camera-frame 1σ is another, larger quantity (hand-eye and depth included)
    assert res.camera_evaluation.predicted_position_sigma.mean_mm > pred.mean_mm


def test_poe_prediction_agrees_too(solved):
    problem, _ = solved
    cell, _ = load_cell(SIM)
    cell = replace(cell, noise_model=None)
    opts = SolveOptions(estimate_noise=False, outliers=None, graph=replace(SolveOptions().graph, model="poe"))
    res = solve_problem(problem, "graph", options=opts)
    cal, val = problem.is_calibration, ~problem.is_calibration
    planned = predict_validation_error(cell, problem.joints[cal], problem.joints[val], model="poe")
    # free twists on 14 poses are weakly determined: the covariance at the estimate and the bound at the nominal
    # cell differ more than for dh (measured 0.74 on this seed)
    assert 0.6 < res.camera_evaluation.predicted_error.mean_mm / planned < 1.6
    assert np.isfinite(planned)
