"""The records of two scales a camera solve reports: the marker corners' scale about their marker centres
(:class:`MarkerCornerScale`, a ChArUco ``features: both`` map) and the printed target's scale as the robot's nominal
dimensions see it (:class:`TargetScaleEvidence`, the trust check's evidence).

:func:`fgcal.solvers.camera.evaluate.marker_corner_scale` / :func:`~fgcal.solvers.camera.evaluate.
estimated_scale_metrics` make the first (a result holds it in ``metrics["marker_corner_scale"]``, a field of
:class:`~fgcal.records.camera_evaluation.CameraEvaluation`); :func:`fgcal.solvers.core.choices.target_scale_evidence`
makes the second (``metrics["target_scale_evidence"]``, written through
:meth:`fgcal.records.result.CalibrationResult.set_target_scale_evidence` and read typed by
:attr:`~fgcal.records.result.CalibrationResult.target_scale_evidence`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from fgcal.errors import InputError
from fgcal.records.validation import present_fields, strict_fields
from fgcal.validate import show

#: the saved keys' order of an estimated scale (the hand-eye solve writes its first six) and of a measured one
_ESTIMATED_ORDER = ("scale", "scale_percent", "sigma", "sigma_percent", "estimated", "n_markers",
                    "residual_scale_percent", "median_side_px", "residual_scale_percent_by_outcome", "edge_shift_px",
                    "note")
_MEASURED_ORDER = ("scale", "scale_percent", "n_markers", "estimated", "sigma", "sigma_percent",
                   "residual_scale_percent", "edge_shift_px", "median_side_px", "residual_scale_percent_by_outcome",
                   "note")


@dataclass(frozen=True)
class MarkerCornerScale:
    """The response bias of the marker corners: their scale about the marker centres (1: none).

    Attributes:
        scale: estimated by the solve (``estimated``) or measured after it on the calibration images [-];
            scale_percent: ``100 (scale - 1)`` [%]; estimated: a variable of the solve.
        sigma, sigma_percent: the estimate's 1σ [-, %] (estimated only; NaN before the covariance).
        n_markers: markers whose four corners were scored; residual_scale_percent: what the measured quads still
            differ by after the estimate [%].
        median_side_px: the predicted quads' median side [px]; residual_scale_percent_by_outcome: per corner outcome
            (``edge``, ``subpix``) what its quads differ by [%]; edge_shift_px: the scale as one shift of every
            marker's size [px]; note: why it was not estimated (measured only).
    """

    scale: float
    scale_percent: float
    estimated: bool
    sigma: float | None = None
    sigma_percent: float | None = None
    n_markers: int | None = None
    residual_scale_percent: float | None = None
    median_side_px: float | None = None
    residual_scale_percent_by_outcome: dict[str, float] | None = None
    edge_shift_px: float | None = None
    note: str | None = None

    def to_dict(self) -> dict:
        """As results store it (``metrics["marker_corner_scale"]``): the values present, in the order the solves
        write an estimated or a measured scale."""
        present = present_fields(self)
        return {k: present[k] for k in (_ESTIMATED_ORDER if self.estimated else _MEASURED_ORDER) if k in present}

    @staticmethod
    def from_dict(d: Mapping, where: str = "marker_corner_scale") -> MarkerCornerScale:
        """From :meth:`to_dict` output; another key, or one without ``scale``, is an
        :class:`~fgcal.errors.InputError` naming ``where``."""
        if not isinstance(d, Mapping) or "scale" not in d:
            raise InputError(f"{where}: expected a mapping with scale, got {show(d)}")
        out = strict_fields(MarkerCornerScale, d, ("scale",), where)
        out.setdefault("scale_percent", 100.0 * (float(out["scale"]) - 1.0))
        out["estimated"] = bool(out.get("estimated", False))
        return MarkerCornerScale(**out)


@dataclass(frozen=True)
class TargetScaleEvidence:
    """The printed target's scale estimated with the robot's nominal dimensions as priors (the ``scale`` trust
    check: :func:`fgcal.solvers.core.trust.target_scale`).

    Attributes:
        scale: the estimated scale [-] (1: the target as declared); sigma: its 1σ [-]; status: that solve's status;
        robot_dimension_sigma_m: the prior 1σ on the robot's dimensions it used [m].
    """

    scale: float
    sigma: float
    status: str | None = None
    robot_dimension_sigma_m: float | None = None

    def to_dict(self) -> dict:
        """As results store it (``metrics["target_scale_evidence"]``)."""
        return present_fields(self)

    @staticmethod
    def from_dict(d: Mapping, where: str = "target_scale_evidence") -> TargetScaleEvidence:
        """From :meth:`to_dict` output; another key, or one without ``scale`` / ``sigma``, is an
        :class:`~fgcal.errors.InputError` naming ``where``."""
        return TargetScaleEvidence(**strict_fields(TargetScaleEvidence, d, ("scale", "sigma"), where))
