"""Run-to-run repeatability: a bootstrap over the calibration configurations (grouped by pose_id).

"Why does my calibration differ between runs?" Each bootstrap run draws as many calibration configurations
as the problem has, with replacement (a configuration is a pose_id: all its frames go together, a drawn-twice
configuration becomes two configurations with their own joint values), solves again with the same method and
options, and records

* the twist parameters (their std over the runs, next to the covariance's 1σ of the full solve), and
* the predicted position of the tool (the target origin, in the camera frame: gauge-free) at every validation
  configuration: its spread over the runs is the run-to-run repeatability of the prediction, shown next to
  the covariance's predicted 1σ (:func:`fgcal.solvers.camera.evaluate.predicted_tool_position_sigma_mm`).

Runs that fail (too few distinct configurations for the staged identification, a solver error) are counted,
not hidden.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from fgcal.errors import FgcalError, InputError
from fgcal.records.bootstrap_summary import BootstrapSummary
from fgcal.records.problem import VisionProblem
from fgcal.records.verdict import camera_target_poses

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BootstrapResult:
    """Spread of a calibration over bootstrap resamplings of its calibration configurations.

    Attributes:
        n_runs, n_failed: resamplings solved / failed (failures are excluded from the spreads).
        parameter_names: the twist parameters (``joint.wx`` ... ``joint.vz``).
        parameter_std: (p,) their std over the runs [-] for ω, [m] for v.
        parameter_sigma: (p,) the full solve's covariance 1σ of the same parameters (NaN without covariance).
        position_spread_mm: (v,) per validation configuration, sqrt(trace of the 3x3 covariance over the runs)
            of the predicted tool position [mm].
        covariance_position_sigma_mm: (v,) the covariance's predicted 1σ there (None without covariance).
    """

    n_runs: int
    n_failed: int
    parameter_names: list[str]
    parameter_std: np.ndarray
    parameter_sigma: np.ndarray
    position_spread_mm: np.ndarray
    covariance_position_sigma_mm: np.ndarray | None

    def summary(self) -> BootstrapSummary:
        """The record for the verdict and calibration.yaml."""
        ratio = self.parameter_std / np.where(self.parameter_sigma > 0, self.parameter_sigma, np.nan)
        ok = np.isfinite(ratio)
        cov = self.covariance_position_sigma_mm
        spread = self.position_spread_mm
        return BootstrapSummary(int(self.n_runs), int(self.n_failed), _mean(spread),
                                float(np.max(spread)) if len(spread) else float("nan"),
                                None if cov is None else _mean(cov),
                                float(np.median(ratio[ok])) if ok.any() else None,
                                {n: float(s) for n, s in zip(self.parameter_names, self.parameter_std, strict=True)})


def _mean(x: np.ndarray) -> float:
    return float(np.mean(x)) if len(x) else float("nan")


def resample_configurations(problem: VisionProblem, rng: np.random.Generator) -> VisionProblem:
    """A problem whose calibration configurations are drawn with replacement (validation ones kept as they are).

    A configuration drawn k times becomes k configurations (copies of its joint reading and of all its images,
    named ``image#copy``), so the graph gives each its own joint values.
    """
    return resampled(problem, draw_configurations(problem, rng))


def draw_configurations(problem: VisionProblem, rng: np.random.Generator) -> np.ndarray:
    """One bootstrap draw: as many calibration configurations as the problem has, with replacement."""
    cal = np.nonzero(problem.is_calibration)[0]
    if len(cal) == 0:
        raise InputError("bootstrap: the problem has no calibration configuration")
    return rng.choice(cal, size=len(cal), replace=True)


def resampled(problem: VisionProblem, drawn: np.ndarray) -> VisionProblem:
    """The problem with the calibration configurations ``drawn`` (:func:`draw_configurations`) and every
    validation configuration."""
    val = np.nonzero(~problem.is_calibration)[0]
    configs = np.concatenate([drawn, val])
    names, cfg_of, obs = [], [], []
    for new, old in enumerate(configs):
        copy = int(np.sum(configs[:new] == old))
        for i in np.nonzero(problem.config_of_image == old)[0]:
            names.append(problem.image_names[i] if copy == 0 else f"{problem.image_names[i]}#{copy}")
            cfg_of.append(new)
            obs.append(problem.observations[i])
    truth = dict(problem.truth)
    if "joints" in truth:
        truth["joints"] = np.asarray(truth["joints"])[configs]
    return replace(problem, image_names=names, config_of_image=np.array(cfg_of, int), joints=problem.joints[configs],
                   is_calibration=np.arange(len(configs)) < len(drawn), observations=obs, truth=truth)


def predicted_tool_positions_m(result: Any, Q: np.ndarray) -> np.ndarray | None:
    """(v, 3) target origin in the camera frame at the readings ``Q`` [m] (None without hand-eye)."""
    T = camera_target_poses(result, Q)
    return None if T is None else T[:, :3, 3]


def _replicate(problem: VisionProblem, solve: Callable[[VisionProblem], Any], drawn: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray | None] | str:
    """One bootstrap run (a task): (twists, predicted validation tool positions [m]) or, if it failed, why."""
    try:
        res = solve(resampled(problem, drawn))
    except FgcalError as exc:
        return str(exc)
    val = np.nonzero(~problem.is_calibration)[0]
    return res.robot.twists.ravel(), predicted_tool_positions_m(res, problem.joints[val])


def bootstrap(problem: VisionProblem, result: Any, n_runs: int, solve: Callable[[VisionProblem], Any],
              seed: int = 0, progress: Callable[[str, int, int], None] | None = None,
              client: Any = None) -> BootstrapResult:
    """Bootstrap ``result`` (solved on ``problem``) over ``n_runs`` resamplings.

    ``solve``: the full solve's method and options as a function of a problem (e.g.
    ``lambda p: solve_problem(p, "graph", options=...)``; picklable for a cluster); ``progress``:
    ``f("bootstrap", done, n_runs)``; ``client``: the runs are parallel tasks on it (default: the enclosing
    :func:`fgcal.solvers.core.parallel.using`'s; None: here, in order). Every draw is made first, in order, from one
    seeded generator, so the runs and their numbers do not depend on where they ran.
    """
    from fgcal.solvers.core import parallel

    if int(n_runs) < 2:
        raise InputError(f"bootstrap needs at least 2 runs, got {n_runs}")
    rng = np.random.default_rng(seed)
    draws = [draw_configurations(problem, rng) for _ in range(int(n_runs))]
    names = [f"{j.name}.{c}" for j in result.robot.joints for c in ("wx", "wy", "wz", "vx", "vy", "vz")]
    runs = parallel.run_tasks(_replicate, draws, [f"bootstrap run {k + 1}" for k in range(len(draws))],
                              shared=(problem, solve), client=client, stage="bootstrap", progress=progress)
    twists, positions, failed = [], [], 0
    for k, run in enumerate(runs):
        if isinstance(run, str):
            failed += 1
            log.info("bootstrap run %d failed: %s", k, run)
            continue
        twists.append(run[0])
        if run[1] is not None:
            positions.append(run[1])
    index = {n: i for i, n in enumerate(result.parameter_names)}
    sigma = np.array([result.parameter_sigmas[index[n]] if n in index and len(result.parameter_sigmas) else np.nan
                      for n in names], float)
    spread = np.zeros(0)
    if len(positions) >= 2:
        P = np.stack(positions)                                       # (runs, v, 3)
        spread = 1e3 * np.sqrt(np.sum(P.var(axis=0, ddof=1), axis=1))
    pred = result.camera_evaluation.predicted_position_sigma
    cov = None if pred is None else np.asarray(pred.per_pose_mm, float)
    return BootstrapResult(len(twists), failed, names, np.std(np.stack(twists), axis=0, ddof=1), sigma, spread, cov)


def attach(result: Any, problem: VisionProblem, n_runs: int, solve: Callable[[VisionProblem], Any],
           progress: Callable[[str, int, int], None] | None = None) -> Any:
    """Run :func:`bootstrap` and record its summary on ``result`` (``metrics["bootstrap"]`` and the verdict)."""
    result.set_bootstrap(bootstrap(problem, result, n_runs, solve, progress=progress).summary())
    return result
