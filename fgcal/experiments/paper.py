"""The paper's simulation experiment (Sec. 4.2.1, Table 1, Fig. 12), reproduced.

The nominal UR5 of Table 1 (``configs/robots/ur5.yaml``) is calibrated against an "actual" UR5 whose
twists are Table 1's "Actual values" (same home pose), from 50 random calibration configurations, and
scored on 50 other random validation configurations, per iteration of the least squares.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgcal.io.bundled import bundled_config
from fgcal.io.robot_file import load_robot
from fgcal.kinematics.robot import Robot
from fgcal.sim.robots import noisy_poses, random_configurations
from fgcal.solvers.core.identify import IdentificationResult, identify

#: Table 1, "Actual values" column: the twists ξ_1..ξ_6 as [ω, v] of the simulated actual UR5.
TABLE1_ACTUAL = np.array([
    [0.002709, 0.00192, 1.00024, 7.004e-5, 2.500e-4, 1.859e-4],
    [0.00192, -0.9989, -4.005e-5, 0.089142, 4.7952e-5, -6.1627e-6],
    [4.6469e-4, -0.9991, -7.4561e-4, 0.08956, -4.5167e-4, 0.42520],
    [-0.003328, -1.00118, -5.5612e-4, 0.08924, -3.3404e-4, 0.817344],
    [-0.00242, 1.3238e-4, -0.99869, 0.109366, -0.81738, 5.1411e-5],
    [-0.00242, -0.99869, 1.3238e-4, -0.00446, 1.8222e-4, 0.817368],
])

#: Table 1, "Calibrated values" column: the paper's own identified twists.
TABLE1_CALIBRATED = np.array([
    [0.002709, 0.001924, 1.000239, 0.00007, 0.000245, 0.000187],
    [0.001933, -0.99895, -0.00004, 0.089141, 0.000046, -0.0000047],
    [0.000469, -0.99913, -0.000739, 0.089556, -0.000448, 0.425202],
    [-0.003321, -1.001185, -0.000562, 0.089238, -0.000340, 0.817347],
    [-0.002424, 0.000133, -0.99868, 0.109365, -0.81738, 0.0000492],
    [-0.002418, -0.998691, 0.0001326, -0.004461, 0.0001811, 0.817372],
])

#: The paper's reported validation errors: nominal, and after the second iteration (Sec. 5.1).
PAPER_NOMINAL = (4.2783, 0.3186)      # (ΔP [mm], ΔR [deg])
PAPER_CALIBRATED = (0.0270, 0.00158)


@dataclass(frozen=True)
class PaperExperiment:
    """Inputs and outcome of one run of the paper's simulation experiment."""

    nominal: Robot
    actual: Robot
    result: IdentificationResult
    n_calibration: int
    n_validation: int
    seed: int
    sigma_position_m: float
    sigma_rotation_rad: float


def run_paper_experiment(n_calibration: int = 50, n_validation: int = 50, seed: int = 0,
                         sigma_position_m: float = 0.0, sigma_rotation_rad: float = 0.0,
                         max_iterations: int = 10, nominal: Robot | None = None,
                         actual_twists: np.ndarray = TABLE1_ACTUAL) -> PaperExperiment:
    """Run the Table 1 experiment; the calibration poses are noised, the validation poses are exact.

    Args:
        n_calibration, n_validation: number of random configurations within the joint limits.
        seed: seed of the configuration sampler and of the measurement noise.
        sigma_position_m: std of the measured tool position per axis [m].
        sigma_rotation_rad: std of the measured tool rotation per axis [rad].
    """
    nominal = load_robot(bundled_config("robots", "ur5.yaml")) if nominal is None else nominal
    actual = nominal.with_twists(actual_twists)
    rng = np.random.default_rng(seed)
    Q_cal = random_configurations(nominal, n_calibration, rng)
    Q_val = random_configurations(nominal, n_validation, rng)
    T_cal = noisy_poses(actual.fk(Q_cal), rng, sigma_position_m, sigma_rotation_rad)
    result = identify(nominal, Q_cal, T_cal, max_iterations=max_iterations,
                      validation=(Q_val, actual.fk(Q_val)))
    return PaperExperiment(nominal, actual, result, n_calibration, n_validation, seed,
                           sigma_position_m, sigma_rotation_rad)


def format_experiment(exp: PaperExperiment) -> str:
    """The experiment as text tables: errors per iteration, and the twists next to Table 1's columns."""
    res = exp.result
    noise = ("noise-free" if exp.sigma_position_m == 0 and exp.sigma_rotation_rad == 0 else
             f"noise σ = {exp.sigma_position_m * 1e3:g} mm, {np.degrees(exp.sigma_rotation_rad):g} deg")
    lines = [f"Paper simulation (Sec. 4.2.1): UR5, {exp.n_calibration} calibration + {exp.n_validation} validation "
             f"poses, seed {exp.seed}, {noise}",
             "",
             f"{'iteration':>9}  {'ΔP val [mm]':>12}  {'ΔR val [deg]':>12}  {'ΔP cal [mm]':>12}  "
             f"{'ΔR cal [deg]':>12}  {'|x|':>9}  rank"]
    for h in res.history:
        label = "nominal" if h.iteration == 0 else str(h.iteration)
        v = h.validation
        lines.append(f"{label:>9}  {v.position_mean_mm:12.4e}  {v.orientation_mean_deg:12.4e}  "
                     f"{h.calibration.position_mean_mm:12.4e}  {h.calibration.orientation_mean_deg:12.4e}  "
                     f"{h.update_norm:9.2e}  {h.rank if h.iteration else '':>4}")
    ident = res.identifiability
    lines += ["",
              f"status: {res.status} after {res.iterations} iterations; Jacobian rank {ident.rank}/"
              f"{ident.n_parameters}, condition number {ident.condition_number:.3g}",
              f"paper: nominal {PAPER_NOMINAL[0]} mm / {PAPER_NOMINAL[1]} deg -> {PAPER_CALIBRATED[0]} mm / "
              f"{PAPER_CALIBRATED[1]} deg after the second iteration",
              "",
              "Twists [ω, v] (ours = identified here; Table 1 actual / calibrated = the paper's columns)"]
    comps = ("ωx", "ωy", "ωz", "vx", "vy", "vz")
    lines.append(f"{'':>6} {'':>3} {'nominal':>11} {'T1 actual':>11} {'ours':>11} {'T1 calib.':>11} "
                 f"{'ours-actual':>12}")
    ours = res.robot.twists
    for i in range(exp.nominal.n_joints):
        for k, c in enumerate(comps):
            lines.append(f"{'ξ' + str(i + 1) if k == 0 else '':>6} {c:>3} {exp.nominal.twists[i, k]:11.6f} "
                         f"{exp.actual.twists[i, k]:11.6f} {ours[i, k]:11.6f} {TABLE1_CALIBRATED[i, k]:11.6f} "
                         f"{ours[i, k] - exp.actual.twists[i, k]:12.2e}")
    return "\n".join(lines)
