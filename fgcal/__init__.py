"""fgcal: robot kinematic calibration with one camera and ArUco markers.

Public entry points (see docs/conventions.md, "Library entry points"; every public name: docs/python-api.md)::

    robot = fgcal.load_robot("configs/robots/ur5.yaml")
    T = robot.fk(q)
    ident = fgcal.identify(robot, Q, T_base_tool_measured)

Heavy modules (OpenCV, GTSAM) are imported only when a function that needs them is called.
"""

from __future__ import annotations

from fgcal.errors import DatasetError, DetectionError, FgcalError, InputError, RobotFileError, SolveError

__version__ = "0.1.0"

#: the entry points and robots of docs/python-api.md's first group, imported on first use too (not with ``import
#: fgcal``): the CLI starts the workers' fork server of ``fgcal compare --workers N`` before numpy and the
#: kinematics are imported (0.15 s earlier idle, 0.5 s at load 7: docs/speed.md section 15)
_FIRST_USE: dict[str, tuple[str, str]] = {
    "load_robot": ("fgcal.io.robot_file", "load_robot"),
    "save_robot": ("fgcal.io.robot_file", "save_robot"),
    "Joint": ("fgcal.kinematics.robot", "Joint"),
    "Robot": ("fgcal.kinematics.robot", "Robot"),
    "IdentificationResult": ("fgcal.solvers.core.identify", "IdentificationResult"),
    "identify": ("fgcal.solvers.core.identify", "identify"),
}

#: Names imported on first use (module, attribute), in the groups of docs/python-api.md (one line per name there;
#: tests/test_public_imports.py keeps the two in step). What a user script, an example, a benchmark or a study needs
#: without reaching into the layers; the many-solve studies' tools are in :mod:`fgcal.experiments`.
_LAZY: dict[str, tuple[str, str]] = {
    # geometry: SE(3) / so(3) helpers, vectorised over leading axes
    "exp_se3": ("fgcal.kinematics.lie", "exp_se3"),
    "exp_so3": ("fgcal.kinematics.lie", "exp_so3"),
    "inv_se3": ("fgcal.kinematics.lie", "inv_se3"),
    "log_so3": ("fgcal.kinematics.lie", "log_so3"),
    "make_transform": ("fgcal.kinematics.lie", "make_transform"),
    "matrix_from_quat_wxyz": ("fgcal.kinematics.lie", "matrix_from_quat_wxyz"),
    # robots and kinematics
    "ErrorModel": ("fgcal.kinematics.error_model", "ErrorModel"),
    "compensate_joints": ("fgcal.kinematics.ik", "compensate_joints"),
    "gravity_torque": ("fgcal.kinematics.gravity", "gravity_torque"),
    "pose_error_space": ("fgcal.kinematics.robot", "pose_error_space"),
    "solve_identifiable": ("fgcal.records.identifiability", "solve_identifiable"),
    # data, setups and files
    "Camera": ("fgcal.vision.camera", "Camera"),
    "Dataset": ("fgcal.io.dataset", "Dataset"),
    "FISHEYE": ("fgcal.vision.camera", "FISHEYE"),
    "RADTAN": ("fgcal.vision.camera", "RADTAN"),
    "RATIONAL": ("fgcal.vision.camera", "RATIONAL"),
    "Setup": ("fgcal.kinematics.setup", "Setup"),
    "MeasurementType": ("fgcal.kinematics.setup", "MeasurementType"),
    "atomic_write_text": ("fgcal.io.atomic", "atomic_write_text"),
    "calibration_rows": ("fgcal.io.dataset", "calibration_rows"),
    "get_setup": ("fgcal.kinematics.setup", "get_setup"),
    "write_dataset_files": ("fgcal.io.dataset", "write_dataset_files"),
    # importers of third-party data (the functions behind `fgcal import`)
    "import_ical_charuco": ("fgcal.io.importers.ical_charuco", "import_ical_charuco"),
    "import_ical_circlegrid": ("fgcal.io.importers.ical_circlegrid", "import_ical_circlegrid"),
    "import_ipa_series": ("fgcal.io.importers.ipa_ur10", "import_ipa_series"),
    "load_ipa_series": ("fgcal.io.importers.ipa_ur10", "load_ipa_series"),
    "positioner_sweeps": ("fgcal.io.importers.ical_positioner", "sweeps"),
    "rosi_from_board": ("fgcal.io.importers.ical_circlegrid", "rosi_from_board"),
    # targets and boards
    "CharucoBoardSpec": ("fgcal.vision.boards", "CharucoBoardSpec"),
    "ChessboardSpec": ("fgcal.vision.boards", "ChessboardSpec"),
    "CircleGridSpec": ("fgcal.vision.boards", "CircleGridSpec"),
    "GridBoardSpec": ("fgcal.vision.boards", "GridBoardSpec"),
    "MarkerMap": ("fgcal.vision.targets", "MarkerMap"),
    "aruco_dictionary": ("fgcal.vision.boards", "aruco_dictionary"),
    "board_as_marker_map": ("fgcal.vision.target_map", "board_as_marker_map"),
    "cube_target": ("fgcal.vision.targets", "cube_target"),
    "is_marker_corner_id": ("fgcal.vision.boards", "is_marker_corner_id"),
    "marker_of_corner_id": ("fgcal.vision.boards", "marker_of_corner_id"),
    "rhombicuboctahedron_target": ("fgcal.vision.targets", "rhombicuboctahedron_target"),
    # simulation and rendering
    "RenderSettings": ("fgcal.sim.render", "RenderSettings"),
    "Scene": ("fgcal.sim.scene", "Scene"),
    "SimConfig": ("fgcal.sim.simulate", "SimConfig"),
    "calibration_board_poses": ("fgcal.sim.simulate", "calibration_board_poses"),
    "compliant_robot": ("fgcal.sim.robots", "compliant_robot"),
    "default_camera": ("fgcal.sim.render", "default_camera"),
    "load_sim_config": ("fgcal.sim.simulate", "load_sim_config"),
    "look_at": ("fgcal.sim.scene", "look_at"),
    "noisy_poses": ("fgcal.sim.robots", "noisy_poses"),
    "perturb_marker_map": ("fgcal.sim.scene", "perturb_marker_map"),
    "perturb_robot": ("fgcal.sim.robots", "perturb_robot"),
    "random_configurations": ("fgcal.sim.robots", "random_configurations"),
    "render_board": ("fgcal.sim.render", "render_board"),
    "render_marker_map": ("fgcal.sim.render", "render_marker_map"),
    "simulate": ("fgcal.sim.simulate", "simulate"),
    "simulate_corner_problem": ("fgcal.sim.corners", "simulate_corner_problem"),
    # detection, corners, intrinsics, PnP
    "BoardDetector": ("fgcal.vision.board_detect", "BoardDetector"),
    "DETECTION_BATCH_IMAGES": ("fgcal.vision.detect", "BATCH_IMAGES"),
    "DetectionJob": ("fgcal.vision.detect", "DetectionJob"),
    "Detections": ("fgcal.vision.detect", "Detections"),
    "DetectorSettings": ("fgcal.vision.detect", "DetectorSettings"),
    "EdgeRefineOptions": ("fgcal.vision.corners", "EdgeRefineOptions"),
    "ImageCorners": ("fgcal.vision.observations", "ImageCorners"),
    "REFINE_METHODS": ("fgcal.vision.corners", "REFINE_METHODS"),
    "calibrate_charuco": ("fgcal.vision.intrinsics", "calibrate_charuco"),
    "centre_offsets_px": ("fgcal.vision.circle_centres", "centre_offsets_px"),
    "charuco_board": ("fgcal.vision.intrinsics", "charuco_board"),
    "corner_errors_against_truth": ("fgcal.vision.quality", "corner_errors_against_truth"),
    "correct_circle_centres": ("fgcal.vision.circle_centres", "correct_circle_centres"),
    "detect_board": ("fgcal.vision.board_detect", "detect_board"),
    "detect_charuco": ("fgcal.vision.intrinsics", "detect_charuco"),
    "detect_images": ("fgcal.vision.detect", "detect_images"),
    "detect_markers": ("fgcal.vision.detect", "detect_markers"),
    "detect_refined": ("fgcal.vision.detect", "detect_refined"),
    "detection_settings": ("fgcal.vision.detect", "detection_settings"),
    "fit_intrinsics": ("fgcal.vision.intrinsics", "fit_intrinsics"),
    "make_detector": ("fgcal.vision.detect", "make_detector"),
    "observe_board": ("fgcal.vision.intrinsics", "observe_board"),
    "orient_chessboard": ("fgcal.vision.board_detect", "orient_chessboard"),
    "refine_corners_edge": ("fgcal.vision.corners", "refine_corners_edge"),
    "refine_corners_edge_many": ("fgcal.vision.corners", "refine_corners_edge_many"),
    "solve_pnp": ("fgcal.vision.pnp", "solve_pnp"),
    # solving: options, the prepared problem, the methods, the result
    "CalibrationResult": ("fgcal.records.result", "CalibrationResult"),
    "CalibrationRun": ("fgcal.solvers.pipeline", "CalibrationRun"),
    "GraphOptions": ("fgcal.solvers.camera.graph", "GraphOptions"),
    "InputOptions": ("fgcal.solvers.pipeline", "InputOptions"),
    "OutlierOptions": ("fgcal.solvers.core.outliers", "OutlierOptions"),
    "SolveOptions": ("fgcal.solvers.pipeline", "SolveOptions"),
    "StagedOptions": ("fgcal.solvers.camera.staged", "StagedOptions"),
    "VisionProblem": ("fgcal.records.problem", "VisionProblem"),
    "build_graph": ("fgcal.solvers.camera.graph", "build_graph"),
    "corner_residuals": ("fgcal.solvers.camera.evaluate", "corner_residuals"),
    "evaluate_camera": ("fgcal.solvers.camera.evaluate", "evaluate"),
    "prepare": ("fgcal.solvers.core.inputs", "prepare"),
    "solution_graph": ("fgcal.solvers.core.noise", "kept_graph"),
    "solve_graph": ("fgcal.solvers.camera.graph", "solve_graph"),
    "solve_graph_robust": ("fgcal.solvers.core.outliers", "solve_graph_robust"),
    "solve_problem": ("fgcal.solvers.pipeline", "solve_problem"),
    "solve_staged": ("fgcal.solvers.camera.staged", "solve_staged"),
    "pnp_per_image": ("fgcal.solvers.camera.staged", "pnp_per_image"),
    "tool_pose_errors": ("fgcal.solvers.camera.evaluate", "tool_pose_errors"),
    # hand-eye-only data (robot-reported tool poses)
    "HandEyeProblem": ("fgcal.solvers.hand_eye.hand_eye_only", "HandEyeProblem"),
    "check_hand_eye_options": ("fgcal.solvers.hand_eye.hand_eye_only", "check_hand_eye_options"),
    "hand_eye_problem": ("fgcal.solvers.hand_eye.hand_eye_only", "hand_eye_problem"),
    "hand_eye_reprojection": ("fgcal.solvers.hand_eye.hand_eye_only", "reprojection"),
    "hand_eye_validation": ("fgcal.solvers.hand_eye.hand_eye_only", "validation_metrics"),
    "handeye_eye_to_hand": ("fgcal.solvers.core.handeye", "handeye_eye_to_hand"),
    "solve_hand_eye_graph": ("fgcal.solvers.hand_eye.hand_eye_only", "solve_hand_eye_graph"),
    "solve_hand_eye_problem": ("fgcal.solvers.hand_eye.hand_eye_only", "solve_hand_eye_problem"),
    # laser-tracker data
    "TrackerOptions": ("fgcal.solvers.tracker.tracker", "TrackerOptions"),
    "evaluate_tracker": ("fgcal.solvers.tracker.tracker", "evaluate"),
    "fit_frames": ("fgcal.solvers.tracker.tracker", "fit_frames"),
    "solve_measurements": ("fgcal.solvers.pipeline", "solve_measurements"),
    "solve_tracker": ("fgcal.solvers.tracker.tracker", "solve_tracker"),
    "estimate_tracker_noise": ("fgcal.solvers.core.noise", "solve_tracker"),
    "split_by_pose": ("fgcal.solvers.tracker.tracker", "split_by_pose"),
    # drift checks and the history
    "CheckOptions": ("fgcal.solvers.drift.drift", "CheckOptions"),
    "HistoryDB": ("fgcal.io.history_db", "HistoryDB"),
    "calibration_noise": ("fgcal.solvers.drift.drift", "calibration_noise"),
    "camera_check_data": ("fgcal.solvers.drift.drift_models", "camera_check_data"),
    "check_data": ("fgcal.solvers.drift.drift", "check_data"),
    "tracker_check_data": ("fgcal.solvers.drift.drift_models", "tracker_check_data"),
    "write_history_report": ("fgcal.report.history", "write_history_report"),
    # experiments (many solves) and their records (more in fgcal.experiments)
    "Comparison": ("fgcal.records.comparison", "Comparison"),
    "compare": ("fgcal.experiments.compare", "compare"),
    "compare_hand_eye": ("fgcal.experiments.hand_eye", "compare_hand_eye"),
    "compare_tracker": ("fgcal.experiments.tracker", "compare_tracker"),
    "write_report": ("fgcal.report", "write_report"),
    # planning
    "CheckPlanOptions": ("fgcal.plan.check_poses", "CheckPlanOptions"),
    "Feasibility": ("fgcal.plan", "Feasibility"),
    "PlanOptions": ("fgcal.plan.planner", "PlanOptions"),
    "cell_from_scene": ("fgcal.plan", "cell_from_scene"),
    "load_cell": ("fgcal.plan.cell", "load_cell"),
    "plan_check_poses": ("fgcal.plan.check_poses", "plan_check_poses"),
    "plan_poses": ("fgcal.plan.planner", "plan_poses"),
    "predict_validation_error": ("fgcal.plan.planner", "predict_validation_error"),
    "sample_candidates": ("fgcal.plan", "sample_candidates"),
    "sampling_box": ("fgcal.plan", "sampling_box"),
    # the command line in-process, and the Jacobian check of the tests
    "numerical_jacobian": ("fgcal.testing", "numerical_jacobian"),
    "run_cli": ("fgcal.cli.main", "main"),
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
    scored on held-out images (see :func:`fgcal.solvers.hand_eye.hand_eye_dataset.solve_hand_eye_dataset`).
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


#: sub-namespaces imported on first use (module, "": the module itself): ``fgcal.history.open`` / ``add`` /
#: ``query`` / ``checks`` / ``load`` (docs/history.md)
_NAMESPACES: dict[str, tuple[str, str]] = {"history": ("fgcal.solvers.drift.calibration_history", "")}


def __getattr__(name: str):  # noqa: ANN202 - lazy sub-namespaces and names
    from fgcal._lazy import lazy_attribute

    return lazy_attribute(globals(), "fgcal", name, _NAMESPACES, _LAZY, _FIRST_USE)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
