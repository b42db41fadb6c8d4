"""fgcal: robot kinematic calibration with one camera and ArUco markers.

Public entry points (see docs/conventions.md, "Library entry points")::

    robot = fgcal.load_robot("configs/robots/ur5.yaml")
    T = robot.fk(q)
    ident = fgcal.identify(robot, Q, T_base_tool_measured)

Heavy modules (OpenCV, GTSAM) are imported only when a function that needs them is called.
"""

from __future__ import annotations

from fgcal.errors import DatasetError, DetectionError, FgcalError, InputError, RobotFileError, SolveError
from fgcal.io.robot_file import load_robot, save_robot
from fgcal.kinematics.robot import Joint, Robot
from fgcal.solvers.core.identify import IdentificationResult, identify

__version__ = "0.1.0"

#: Names imported on first use (module, attribute): the typed options, records and steps a study or a user script
#: needs without reaching into the layers (docs/conventions.md, "Library entry points").
_LAZY: dict[str, tuple[str, str]] = {
    # data and setups
    "Camera": ("fgcal.vision.camera", "Camera"),
    "Dataset": ("fgcal.io.dataset", "Dataset"),
    "Setup": ("fgcal.kinematics.setup", "Setup"),
    "get_setup": ("fgcal.kinematics.setup", "get_setup"),
    # simulation
    "SimConfig": ("fgcal.sim.simulate", "SimConfig"),
    "load_sim_config": ("fgcal.sim.simulate", "load_sim_config"),
    "simulate": ("fgcal.sim.simulate", "simulate"),
    # solving: options, the prepared problem, the result
    "CalibrationResult": ("fgcal.records.result", "CalibrationResult"),
    "CalibrationRun": ("fgcal.solvers.pipeline", "CalibrationRun"),
    "GraphOptions": ("fgcal.solvers.camera.graph", "GraphOptions"),
    "InputOptions": ("fgcal.solvers.pipeline", "InputOptions"),
    "SolveOptions": ("fgcal.solvers.pipeline", "SolveOptions"),
    "StagedOptions": ("fgcal.solvers.camera.staged", "StagedOptions"),
    "TrackerOptions": ("fgcal.solvers.tracker.tracker", "TrackerOptions"),
    "VisionProblem": ("fgcal.records.problem", "VisionProblem"),
    "prepare": ("fgcal.solvers.core.inputs", "prepare"),
    # experiments (many solves) and their records
    "Comparison": ("fgcal.records.comparison", "Comparison"),
    "compare": ("fgcal.experiments.compare", "compare"),
    "compare_hand_eye": ("fgcal.experiments.hand_eye", "compare_hand_eye"),
    "compare_tracker": ("fgcal.experiments.tracker", "compare_tracker"),
    "write_report": ("fgcal.report", "write_report"),
    # planning
    "PlanOptions": ("fgcal.plan.planner", "PlanOptions"),
    "load_cell": ("fgcal.plan.cell", "load_cell"),
    "plan_poses": ("fgcal.plan.planner", "plan_poses"),
}

__all__ = [
    "DatasetError", "DetectionError", "FgcalError", "IdentificationResult", "InputError", "Joint", "Robot",
    "RobotFileError", "SolveError", "check", "history", "identify", "load_dataset", "load_result", "load_robot",
    "save_robot", "solve", "solve_hand_eye", "__version__", *sorted(_LAZY),
]


def load_dataset(path):  # noqa: ANN001, ANN201 - thin lazy wrapper
    """Load and validate a dataset folder (see :func:`fgcal.io.dataset.load_dataset`)."""
    from fgcal.io.dataset import load_dataset as _load

    return _load(path)


def solve(ds, method: str = "graph", **options):  # noqa: ANN001, ANN201
    """Calibrate a dataset (see :func:`fgcal.solvers.pipeline.solve`)."""
    from fgcal.solvers.pipeline import solve as _solve

    return _solve(ds, method, **options)


def solve_hand_eye(ds, method: str = "graph", **options):  # noqa: ANN001, ANN201
    """Hand-eye calibration of a hand-eye-only dataset (robot-reported tool poses, no joints), either setup,
    scored on held-out images (see :func:`fgcal.solvers.hand_eye.hand_eye_only.solve_hand_eye_dataset`).
    ``fgcal.solve`` dispatches such datasets here too."""
    from fgcal.solvers.pipeline import solve_hand_eye as _solve

    return _solve(ds, method, **options)


def load_result(folder):  # noqa: ANN001, ANN201
    """Load a result folder written by ``CalibrationResult.save`` (see :func:`fgcal.records.result.load_result`)."""
    from fgcal.records.result import load_result as _load

    return _load(folder)


def check(calibration, dataset, **options):  # noqa: ANN001, ANN201
    """Check a short verification set against a calibration without re-calibrating: STILL GOOD / DRIFTED / NOT ENOUGH
    DATA and which part moved (see :func:`fgcal.solvers.drift.calibration_history.check`; ``calibration``: a robot id of
    the history, a result folder or a CalibrationResult)."""
    from fgcal.solvers.drift.calibration_history import check as _check

    return _check(calibration, dataset, **options)


def __getattr__(name: str):  # noqa: ANN202 - lazy sub-namespaces and names
    if name == "history":   # fgcal.history.open / add / query / checks / load (docs/history.md)
        import fgcal.solvers.drift.calibration_history as history

        return history
    if name in _LAZY:
        from importlib import import_module

        module, attr = _LAZY[name]
        value = getattr(import_module(module), attr)
        globals()[name] = value          # the next lookup is a plain attribute
        return value
    raise AttributeError(f"module 'fgcal' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
