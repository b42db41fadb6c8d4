"""The record of a solve's scores on its validation data (:class:`Validation`), which the solve did not use:
tracker rows (position / orientation errors of the predicted probe) or hand-eye images (the reprojection through the
reported tool poses, and those poses against the ones the camera implies).

A result holds it in ``metrics["validation"]`` (:meth:`Validation.to_dict`: only the scores its kind has), written
through :meth:`fgcal.records.result.CalibrationResult.set_validation` and read typed by
:attr:`fgcal.records.result.CalibrationResult.validation` (its position / orientation errors also by
``accuracy("measured")``). Camera solves score their validation images in ``validation_reprojection_*`` and
against the truth in ``validation_vs_truth`` instead.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields

from fgcal.errors import InputError
from fgcal.validate import show


def strict_fields(record: type, d: object, required: tuple[str, ...], where: str) -> dict:
    """``d`` as keyword arguments of the dataclass ``record``: a mapping of its fields holding ``required``, else an
    :class:`~fgcal.errors.InputError` naming ``where``."""
    known = [f.name for f in fields(record)]
    if not isinstance(d, Mapping) or any(k not in known for k in d) or any(k not in d for k in required):
        raise InputError(f"{where}: expected a mapping of {known}" + (f" (with {list(required)})" if required else "")
                         + f", got {show(d)}")
    return dict(d)


def present_fields(record: object) -> dict:
    """The fields of the dataclass ``record`` that are not None, in their order."""
    return {f.name: getattr(record, f.name) for f in fields(record) if getattr(record, f.name) is not None}


@dataclass(frozen=True)
class Validation:
    """Scores on the validation data (None: not a score of this kind of data).

    Attributes:
        n: tracker validation rows; n_images, images: hand-eye validation images (their names).
        reprojection_rms_px: hand-eye: corners predicted through the reported tool pose and the hand-eye [px].
        position_mean_mm, position_rms_mm, position_max_mm [mm], orientation_mean_deg, orientation_rms_deg,
            orientation_max_deg [deg]: tracker: predicted probe against the measured one (orientation NaN for
            points); hand-eye: reported tool pose against the one the camera implies.
        n_pnp: hand-eye: validation images with a target pose (PnP).
    """

    n: int | None = None
    n_images: int | None = None
    images: list[str] | None = None
    reprojection_rms_px: float | None = None
    position_mean_mm: float | None = None
    position_rms_mm: float | None = None
    position_max_mm: float | None = None
    orientation_mean_deg: float | None = None
    orientation_rms_deg: float | None = None
    orientation_max_deg: float | None = None
    n_pnp: int | None = None

    def to_dict(self) -> dict:
        """The scores present, in the order of the fields (what ``metrics["validation"]`` holds)."""
        return present_fields(self)

    @staticmethod
    def from_dict(d: Mapping, where: str = "validation") -> Validation:
        """From :meth:`to_dict` output; another key (or not a mapping) is an :class:`~fgcal.errors.InputError`
        naming ``where``."""
        return Validation(**strict_fields(Validation, d, (), where))


@dataclass(frozen=True)
class SplitCounts:
    """How many configurations (rows, images) calibrated and how many validated (``metrics["n_calibration"]``,
    ``metrics["n_validation"]``: flat keys, set once by :meth:`fgcal.records.result.CalibrationResult.set_split`)."""

    n_calibration: int
    n_validation: int

    def to_dict(self) -> dict:
        return {"n_calibration": int(self.n_calibration), "n_validation": int(self.n_validation)}

    @staticmethod
    def from_metrics(metrics: Mapping) -> SplitCounts | None:
        """From a result's metrics (None without ``n_calibration``)."""
        if "n_calibration" not in metrics:
            return None
        return SplitCounts(int(metrics["n_calibration"]), int(metrics.get("n_validation", 0)))
