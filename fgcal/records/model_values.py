"""The record of the kinematic error model a solve fitted (:class:`ModelValues`): its name, its number of
parameters and its physical values (joint gains, pitches, offsets, compliances with their 1σ, payload, gravity,
periodic amplitudes).

The tracker graph and the camera graph compute it (``ErrorModel.values`` at the solution); a result holds it in
``metrics["model"]`` (:meth:`ModelValues.to_dict`), written through
:meth:`fgcal.records.result.CalibrationResult.set_model_values` and read typed by
:attr:`fgcal.records.result.CalibrationResult.model_values`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace

import numpy as np

from fgcal.errors import InputError
from fgcal.kinematics.error_model import ErrorModel
from fgcal.kinematics.robot import Robot
from fgcal.validate import show

#: the physical values ``ErrorModel.values`` writes, in its order (each optional: a model without the term has none)
_VALUES = ("joint_gain_ppm", "pitch_m", "offset_rad", "compliance_urad_per_nm", "payload_kg", "gravity_base_m_s2",
           "gravity_tilt_mrad", "periodic_amplitude_urad")


@dataclass(frozen=True)
class ModelValues:
    """The fitted error model: name, parameter count and physical values (None: not a term of this model, or the
    twists themselves were estimated — ``poe`` in the graph: they are in the parameter table).

    Attributes:
        model: the error model's name (``dh+compliance[2,3]``, ...); n_parameters: its parameter count.
        joint_gain_ppm, pitch_m, offset_rad: per joint ‖ω‖ − 1 [ppm], pitch [m], joint offset [rad].
        compliance_urad_per_nm: per compliant joint [µrad/Nm]; compliance_sigma_urad_per_nm: their 1σ (with a
            covariance); payload_kg [kg]; gravity_base_m_s2: the gravity vector in the base frame [m/s²];
        gravity_tilt_mrad: its tilt from the nominal [mrad]; periodic_amplitude_urad: per joint, each harmonic's
            amplitude [µrad].
    """

    model: str
    n_parameters: int
    joint_gain_ppm: list[float] | None = None
    pitch_m: list[float] | None = None
    offset_rad: list[float] | None = None
    compliance_urad_per_nm: dict[str, float] | None = None
    payload_kg: float | None = None
    gravity_base_m_s2: list[float] | None = None
    gravity_tilt_mrad: float | None = None
    periodic_amplitude_urad: dict[str, list[float]] | None = None
    compliance_sigma_urad_per_nm: dict[str, float] | None = None

    def to_dict(self) -> dict:
        """As results store it (``metrics["model"]``): the name, the values present, the parameter count and the
        compliance sigmas."""
        values = {k: getattr(self, k) for k in _VALUES if getattr(self, k) is not None}
        sigma = self.compliance_sigma_urad_per_nm
        return {"model": self.model, **values, "n_parameters": self.n_parameters,
                **({} if sigma is None else {"compliance_sigma_urad_per_nm": sigma})}

    @staticmethod
    def from_dict(d: Mapping, where: str = "model") -> ModelValues:
        """From :meth:`to_dict` output (or ``ErrorModel.values`` with ``n_parameters``); one without ``model`` /
        ``n_parameters``, or with another key, is an :class:`~fgcal.errors.InputError` naming ``where``."""
        known = {f.name for f in fields(ModelValues)}
        if not isinstance(d, Mapping) or "model" not in d or "n_parameters" not in d or set(d) - known:
            raise InputError(f"{where}: expected a mapping with model, n_parameters and values of {list(_VALUES)}, "
                             f"got {show(d)}")
        return ModelValues(**{k: d[k] for k in known if k in d})

    @staticmethod
    def of(model: ErrorModel, robot: Robot | None = None, delta: np.ndarray | None = None) -> ModelValues:
        """The record of ``model`` fitted at ``delta`` around ``robot`` (``ErrorModel.values``); without a robot its
        name and parameter count only."""
        values = {} if robot is None else model.values(robot, delta)
        return ModelValues.from_dict({"model": model.name, **values, "n_parameters": model.n_params})

    def with_compliance_sigmas(self, parameter_names: Sequence[str], sigmas: np.ndarray) -> ModelValues:
        """These values with the 1σ of each ``<joint>.compliance`` parameter [µrad/Nm] (``sigmas`` in the units of
        the parameter table, rad/Nm)."""
        return replace(self, compliance_sigma_urad_per_nm={
            nm.split(".")[0]: float(sg * 1e6) for nm, sg in zip(parameter_names, sigmas, strict=False)
            if nm.endswith(".compliance")})
