"""Corner-level simulation: project the true corners, add pixel noise; no images (fast studies, tests)."""

from __future__ import annotations

import numpy as np

from fgcal.records.problem import VisionProblem
from fgcal.sim.effects import Unmodelled
from fgcal.sim.scene import Scene
from fgcal.vision.observations import ImageCorners


def simulate_corner_problem(scene: Scene, Q_true: np.ndarray, is_calibration: np.ndarray, rng: np.random.Generator,
                            pixel_sigma_px: float = 0.3, joint_sigma_rad: float = 1e-4,
                            repeats: int = 1, effects: Unmodelled | None = None) -> VisionProblem:
    """A :class:`VisionProblem` with noisy corners of every observed marker and noisy joint readings.

    Args:
        Q_true: (c, n) true configurations; is_calibration: (c,) split flags.
        pixel_sigma_px: white corner noise per axis [px]; joint_sigma_rad: encoder noise [rad].
        repeats: frames per configuration (independent pixel noise, same joint reading).
        effects: unmodelled joint effects (:mod:`fgcal.sim.effects`): the readings are then of ``Q_true`` (the
            encoders) and the robot is at the true angles (truth ``joints``); the scene carries the others.
    """
    Q_true = np.atleast_2d(Q_true)
    readings = Q_true + rng.normal(0, joint_sigma_rad, Q_true.shape)
    if effects is not None and effects.changes_joints:
        Q_true = effects.true_joints(Q_true)
    T_ct = scene.T_cam_target(Q_true)
    names, cfg, obs = [], [], []
    for j, T in enumerate(T_ct):
        vis = scene.visible_corners(T)
        ids = np.array(sorted(vis), dtype=int)
        for r in range(repeats):
            px = np.stack([vis[i] for i in ids]) if len(ids) else np.zeros((0, 4, 2))
            px = px + rng.normal(0, pixel_sigma_px, px.shape)
            names.append(f"c{j:04d}_{r}")
            cfg.append(j)
            obs.append(ImageCorners(ids, px, np.full(px.shape[:2], pixel_sigma_px)))
    truth = {"robot": scene.robot_actual, **scene.hand_eye, "markers": scene.marker_map_true.T_target_marker,
             "joints": Q_true, "camera": scene.camera}
    return VisionProblem(scene.setup, scene.robot_nominal, scene.camera, scene.marker_map_nominal, names,
                         np.array(cfg), readings, np.asarray(is_calibration, bool), obs,
                         joint_sigma_rad=joint_sigma_rad, pixel_sigma_px=pixel_sigma_px, truth=truth)
