"""The record of what :func:`fgcal.solvers.camera.evaluate.evaluate` scores beside a camera solve
(:class:`CameraEvaluation`): the validation images predicted from their joint readings, the validation error the
covariance predicts, the errors against a simulated truth (:class:`TruthErrors`), the marker-corner scale and the
marker map's error against the truth.

A result holds it as flat keys of ``metrics`` (``validation_reprojection_rms_px``, ``n_validation_images``,
``validation_vs_truth``, ...: :data:`SAVED_KEYS`, the names result files have), written through
:meth:`fgcal.records.result.CalibrationResult.set_camera_evaluation` and read typed by
:attr:`fgcal.records.result.CalibrationResult.camera_evaluation`. A hand-eye-only solve records its validation
reprojection and marker-corner scale here too (its other validation scores are :class:`~fgcal.records.validation.
Validation`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields

from fgcal.errors import InputError
from fgcal.metrics import ErrorSummary
from fgcal.records.scales import MarkerCornerScale
from fgcal.records.validation import present_fields, strict_fields
from fgcal.validate import show


@dataclass(frozen=True)
class TruthErrors(ErrorSummary):
    """Validation tool-pose errors against a simulated truth (:func:`fgcal.solvers.camera.evaluate.tool_pose_errors`):
    the mean / RMS / max of an :class:`~fgcal.metrics.ErrorSummary` and the per-axis and hand-eye errors.

    Attributes:
        position_mean_abs_xyz_mm: mean |error| per axis [mm]; orientation_mean_abs_xyz_deg: per axis [deg] (None in
            files written before them).
        hand_eye_error_position_mm, hand_eye_error_rotation_deg: with the method's own registration (its hand-eye
            against the truth's) only.
    """

    position_mean_abs_xyz_mm: list[float] | None = None
    orientation_mean_abs_xyz_deg: list[float] | None = None
    hand_eye_error_position_mm: float | None = None
    hand_eye_error_rotation_deg: float | None = None

    @property
    def summary(self) -> ErrorSummary:
        """The mean / RMS / max as an :class:`~fgcal.metrics.ErrorSummary`."""
        return ErrorSummary.from_dict(self.to_dict())

    def to_dict(self) -> dict:
        """The errors present, in the order of the fields (what ``metrics["validation_vs_truth"]`` holds)."""
        return present_fields(self)

    @staticmethod
    def from_dict(d: Mapping, where: str = "validation_vs_truth") -> TruthErrors:
        """From :meth:`to_dict` output; another key, a missing mean / RMS / max, or not a mapping is an
        :class:`~fgcal.errors.InputError` naming ``where``."""
        return TruthErrors(**strict_fields(TruthErrors, d, tuple(f.name for f in fields(ErrorSummary)), where))


@dataclass(frozen=True)
class PredictedError:
    """A validation error predicted from the solve's covariance at the validation readings [mm].

    Attributes:
        mean_mm, max_mm: over the validation poses; per_pose_mm: each pose's; quantity: what is predicted (the
            registered ΔP of :mod:`fgcal.solvers.core.prediction`; None for the tool position's 1σ in the camera).
    """

    mean_mm: float
    max_mm: float
    per_pose_mm: list[float]
    quantity: str | None = None

    def to_dict(self) -> dict:
        return present_fields(self)

    @staticmethod
    def from_dict(d: Mapping, where: str = "validation_predicted_error_mm") -> PredictedError:
        """From :meth:`to_dict` output; another key or a missing one is an :class:`~fgcal.errors.InputError`."""
        return PredictedError(**strict_fields(PredictedError, d, ("mean_mm", "max_mm", "per_pose_mm"), where))


#: field of :class:`CameraEvaluation` -> its key in ``metrics`` (result files), in the order solves write them
SAVED_KEYS = {"reprojection_rms_px": "validation_reprojection_rms_px",
              "median_image_rms_px": "validation_reprojection_median_image_rms_px",
              "n_images": "n_validation_images",
              "per_image_rms_px": "validation_per_image_rms_px",
              "rms_px_by_kind": "validation_reprojection_rms_px_by_kind",
              "marker_corner_scale": "marker_corner_scale",
              "predicted_position_sigma": "validation_predicted_position_sigma_mm",
              "predicted_error": "validation_predicted_error_mm",
              "vs_truth": "validation_vs_truth",
              "vs_truth_nominal_model": "validation_vs_truth_nominal_model",
              "vs_truth_cell": "validation_vs_truth_cell",
              "marker_map_position_error_rms_mm": "marker_map_position_error_rms_mm"}
_RECORDS = {"marker_corner_scale": MarkerCornerScale, "predicted_position_sigma": PredictedError,
            "predicted_error": PredictedError, "vs_truth": TruthErrors,
            "vs_truth_nominal_model": TruthErrors, "vs_truth_cell": TruthErrors}


@dataclass(frozen=True)
class CameraEvaluation:
    """A camera solve's scores beside its fit (None: not scored).

    Attributes:
        reprojection_rms_px: the validation images' corners predicted from their joint readings [px];
            median_image_rms_px: their median per-image RMS [px]; n_images: validation images scored;
            per_image_rms_px: image name -> its RMS [px]; rms_px_by_kind: corner kind -> RMS [px].
        marker_corner_scale: the marker corners' scale on the calibration images
            (:class:`~fgcal.records.scales.MarkerCornerScale` of :func:`fgcal.solvers.camera.evaluate.
            marker_corner_scale`).
        predicted_position_sigma: the tool position's predicted 1σ in the camera frame; predicted_error: the
            registered validation ΔP the covariance predicts (what ``fgcal plan`` predicts).
        vs_truth: calibrated model against the truth (registration on the calibration poses);
            vs_truth_nominal_model: the nominal model; vs_truth_cell: the calibrated cell with its own hand-eye.
        marker_map_position_error_rms_mm: estimated marker positions against the truth [mm].
    """

    reprojection_rms_px: float | None = None
    median_image_rms_px: float | None = None
    n_images: int | None = None
    per_image_rms_px: dict[str, float] | None = None
    rms_px_by_kind: dict[str, float] | None = None
    marker_corner_scale: MarkerCornerScale | None = None
    predicted_position_sigma: PredictedError | None = None
    predicted_error: PredictedError | None = None
    vs_truth: TruthErrors | None = None
    vs_truth_nominal_model: TruthErrors | None = None
    vs_truth_cell: TruthErrors | None = None
    marker_map_position_error_rms_mm: float | None = None

    def to_dict(self) -> dict:
        """The saved keys of the scores present (:data:`SAVED_KEYS`, in its order), the nested records as mappings."""
        return {SAVED_KEYS[k]: v.to_dict() if k in _RECORDS else v for k, v in present_fields(self).items()}

    @staticmethod
    def from_metrics(metrics: Mapping, where: str = "metrics") -> CameraEvaluation:
        """From a result's ``metrics`` (its :data:`SAVED_KEYS` present; the other keys are other records')."""
        return CameraEvaluation.from_dict({v: metrics[v] for v in SAVED_KEYS.values() if v in metrics}, where)

    @staticmethod
    def from_dict(d: Mapping, where: str = "metrics") -> CameraEvaluation:
        """From :meth:`to_dict` output; another key or a malformed nested record (a marker-corner scale without
        ``scale``, ...) is an :class:`~fgcal.errors.InputError` naming ``where`` and the key."""
        field_of = {v: k for k, v in SAVED_KEYS.items()}
        if not isinstance(d, Mapping) or any(k not in field_of for k in d):
            raise InputError(f"{where}: expected a mapping of {list(field_of)}, got {show(d)}")
        out = {field_of[k]: v for k, v in d.items()}
        for k, record in _RECORDS.items():
            if out.get(k) is not None:
                out[k] = record.from_dict(out[k], f"{where}.{SAVED_KEYS[k]}")
        return CameraEvaluation(**out)
