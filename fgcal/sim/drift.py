"""A simulated cell after something changed: the drifts a calibration check must recognise (docs/history.md).

``drifted(scene, case, rng)`` returns the changed scene, the offset to add to the joint readings and the true size
of the change, for the cases of the acceptance study:

* ``none``; ``camera``: the camera bumped by ``camera_mm`` and ``camera_deg`` in random directions, in its own frame
  (``T <- T · Exp([ω, v])``: eye-to-hand ``T_base_cam``, eye-in-hand ``T_tool_cam``);
* ``offset``: joint ``joint``'s zero moved by ``offset_rad`` (the encoder reads that much less than the joint is);
* ``intrinsics``: fx scaled by ``1 + fx_fraction``;
* ``heating``: every length of the actual arm scaled by the strain that makes its longest link ``heating_mm`` longer
  (about the base origin: ``v_i <- (1 + ε) v_i``, home translation likewise).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from fgcal.errors import InputError
from fgcal.kinematics.lie import exp_se3
from fgcal.kinematics.links import link_segments
from fgcal.sim.scene import Scene
from fgcal.validate import Spelling, parse_member


class DriftCase(Spelling):
    """The simulated drifts of the module docstring."""

    NONE = "none"
    CAMERA = "camera"
    OFFSET = "offset"
    INTRINSICS = "intrinsics"
    HEATING = "heating"


#: the spellings of :class:`DriftCase`
CASES = tuple(c.value for c in DriftCase)


def parse_drift_case(case: str | DriftCase) -> DriftCase:
    """The :class:`DriftCase` of a spelling (a member as it is); anything else is an :class:`InputError` naming
    :data:`CASES`."""
    return parse_member(case, DriftCase, "drift case", InputError)


@dataclass(frozen=True)
class DriftSizes:
    """Sizes of the simulated drifts (the issue's acceptance values; units in the names)."""

    camera_mm: float = 1.0
    camera_deg: float = 0.2
    offset_rad: float = 3e-4
    joint: int = 2
    fx_fraction: float = 0.005
    heating_mm: float = 0.1


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def drifted(scene: Scene, case: str | DriftCase, rng: np.random.Generator, sizes: DriftSizes | None = None
            ) -> tuple[Scene, np.ndarray, dict]:
    """(changed scene, (n,) offset to add to the joint readings, the true change in the check's units)."""
    case = parse_drift_case(case)
    s = sizes or DriftSizes()
    offset = np.zeros(scene.robot_actual.n_joints)
    if case is DriftCase.NONE:
        return scene, offset, {}
    if case is DriftCase.CAMERA:
        phi = np.concatenate([np.radians(s.camera_deg) * _unit(rng), 1e-3 * s.camera_mm * _unit(rng)])
        # Scene.T_base_cam is the camera's transform in both setups (eye-in-hand: T_tool_cam)
        return replace(scene, T_base_cam=scene.T_base_cam @ exp_se3(phi)), offset, {
            "translation_mm": s.camera_mm, "rotation_deg": s.camera_deg, "phi": phi.tolist()}
    if case is DriftCase.OFFSET:
        offset[s.joint - 1] = -s.offset_rad
        return scene, offset, {"offset_mrad": 1e3 * s.offset_rad, "joint": s.joint}
    if case is DriftCase.INTRINSICS:
        cam = scene.camera
        return replace(scene, camera=replace(cam, fx=cam.fx * (1 + s.fx_fraction))), offset, {
            "fx_px": s.fx_fraction * cam.fx}
    # DriftCase.HEATING
    strain = 1e-3 * s.heating_mm / max(seg.length_m for seg in link_segments(scene.robot_nominal))
    r = scene.robot_actual
    tw = r.twists.copy()
    tw[:, 3:] *= 1 + strain
    home = r.T_home.copy()
    home[:3, 3] *= 1 + strain
    return replace(scene, robot_actual=r.with_twists(tw, home)), offset, {"strain_ppm": 1e6 * strain,
                                                                           "longest_link_mm": s.heating_mm}


__all__ = ["CASES", "DriftCase", "DriftSizes", "drifted", "parse_drift_case"]
