"""Camera setups as types: which transforms are unknown, what they are called, how the chain composes.

Two setups (docs/conventions.md):

- ``eye-to-hand`` (the paper's): camera fixed in the cell, target on the tool::

      T_cam_target(q) = inv(T_base_cam) · FK(q) · T_tool_target

- ``eye-in-hand``: camera on the tool, target fixed in the cell::

      T_cam_target(q) = inv(FK(q) · T_tool_cam) · T_base_target

The setup is parsed once, where it is read (dataset.yaml, a simulation config, a result file, a plan cell:
:func:`get_setup`), and travels as a :class:`Setup` in every type below (``Dataset``, ``VisionProblem``,
``Scene``, ``CalibrationResult``, ``PlanCell``); every solver, the simulator and the reports ask it for its
transform names and its chain instead of comparing setup strings. Tracker data has no camera setup: its kind
(``fgcal.io.dataset.Kind.TRACKER``) says so, and its result's ``setup`` is None; what the tracker measures of the
probe, a pose or a point, is a :class:`MeasurementType`, parsed once the same way (:func:`get_measurement_type`).

The two unknown fixed transforms are called the *base side* (fixed in the robot base frame: ``T_base_cam`` or
``T_base_target``) and the *tool side* (fixed on the flange: ``T_tool_target`` or ``T_tool_cam``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from fgcal.errors import FgcalError, InputError
from fgcal.kinematics.lie import inv_se3


@dataclass(frozen=True)
class Setup:
    """One camera setup.

    Attributes:
        name: ``"eye-to-hand"`` or ``"eye-in-hand"`` (the spelling used in files and results).
        base_side: name of the unknown transform fixed in the base frame (``T_base_cam`` / ``T_base_target``).
        tool_side: name of the unknown transform fixed on the tool (``T_tool_target`` / ``T_tool_cam``).
        camera_on_tool: True for eye-in-hand.
    """

    name: str
    base_side: str
    tool_side: str
    camera_on_tool: bool

    def __str__(self) -> str:
        return self.name

    def __reduce__(self) -> tuple:
        """Pickled by name: a copy in another process (or a deep copy) is the module's constant, so ``is`` holds."""
        return get_setup, (self.name,)

    @property
    def hand_eye_names(self) -> tuple[str, str]:
        """(base side, tool side) transform names, e.g. ``("T_base_cam", "T_tool_target")``."""
        return self.base_side, self.tool_side

    @property
    def camera_side(self) -> str:
        """Name of the transform that holds the camera (``T_base_cam`` or ``T_tool_cam``)."""
        return self.tool_side if self.camera_on_tool else self.base_side

    @property
    def target_side(self) -> str:
        """Name of the transform that holds the target (``T_tool_target`` or ``T_base_target``)."""
        return self.base_side if self.camera_on_tool else self.tool_side

    def split(self, T_base_side: np.ndarray, T_tool_side: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(camera-side, target-side) transforms from (base-side, tool-side) ones."""
        return (T_tool_side, T_base_side) if self.camera_on_tool else (T_base_side, T_tool_side)

    def named(self, T_base_side: np.ndarray, T_tool_side: np.ndarray) -> dict[str, np.ndarray]:
        """The pair by name, as results store it."""
        return {self.base_side: T_base_side, self.tool_side: T_tool_side}

    def T_cam_target(self, T_base_tool: np.ndarray, T_base_side: np.ndarray, T_tool_side: np.ndarray
                     ) -> np.ndarray:
        """Target pose in the camera for tool poses T_base_tool ((4, 4) or (m, 4, 4)) [m]."""
        if self.camera_on_tool:
            return inv_se3(T_base_tool @ T_tool_side) @ T_base_side
        return inv_se3(T_base_side) @ T_base_tool @ T_tool_side

    def T_base_tool(self, T_cam_target: np.ndarray, T_base_side: np.ndarray, T_tool_side: np.ndarray
                    ) -> np.ndarray:
        """The tool pose the camera implies for observed target poses (paper eq. 36, either setup) [m]."""
        if self.camera_on_tool:
            return T_base_side @ inv_se3(T_cam_target) @ inv_se3(T_tool_side)
        return T_base_side @ T_cam_target @ inv_se3(T_tool_side)


EYE_TO_HAND = Setup("eye-to-hand", base_side="T_base_cam", tool_side="T_tool_target", camera_on_tool=False)
EYE_IN_HAND = Setup("eye-in-hand", base_side="T_base_target", tool_side="T_tool_cam", camera_on_tool=True)
SETUPS: dict[str, Setup] = {s.name: s for s in (EYE_TO_HAND, EYE_IN_HAND)}


def get_setup(setup: str | Setup, where: str = "setup", error: type[FgcalError] = InputError) -> Setup:
    """The :class:`Setup` of a name (a Setup is returned as it is); unknown names raise ``error``
    (:class:`InputError` unless a loader names its own) naming ``where`` and the known setups."""
    if isinstance(setup, Setup):
        return setup
    try:
        return SETUPS[setup]
    except (KeyError, TypeError):
        raise error(f"{where}: expected one of {list(SETUPS)}, got {setup!r}") from None


class MeasurementType(StrEnum):
    """What a tracker measures of the tool probe (dataset.yaml's ``measurement.type``, the spelling on disk).

    The factors, solvers and checks branch on the member (``kind is MeasurementType.POSE``), never on the text."""

    POSE = "pose"     # 6-D: the probe frame's orientation and position
    POINT = "point"   # 3-D: the probe point's position only

    @property
    def residual_dim(self) -> int:
        """Rows of one measurement's residual: 6 (pose: rotation [rad], position [m]) or 3 (point [m])."""
        return 6 if self is MeasurementType.POSE else 3


#: the spellings of the measurement types (dataset.yaml, the result and comparison files)
MEASUREMENT_TYPES = tuple(t.value for t in MeasurementType)


def get_measurement_type(kind: str | MeasurementType, where: str = "measurement type",
                         error: type[FgcalError] = InputError) -> MeasurementType:
    """The :class:`MeasurementType` of a spelling (a member is returned as it is); anything else raises ``error``
    naming ``where`` and the known types."""
    if isinstance(kind, MeasurementType):
        return kind
    if isinstance(kind, str) and kind in MEASUREMENT_TYPES:
        return MeasurementType(kind)
    raise error(f"{where} must be one of {list(MEASUREMENT_TYPES)}, got {kind!r}")
