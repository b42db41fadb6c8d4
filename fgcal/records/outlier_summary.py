"""The record of what a solve's outlier stages left out (:class:`OutlierSummary`): corners by stage, markers, whole
images (hand-eye only) and, for tracker data, measurement rows.

The stages are :mod:`fgcal.solvers.core.outliers`; a result holds the summary in ``metrics["outliers"]``
(:meth:`OutlierSummary.to_dict`: only the counts its kind has), written through
:meth:`fgcal.records.result.CalibrationResult.set_outliers` and read typed by
:attr:`fgcal.records.result.CalibrationResult.outliers`; the items themselves, with their reasons, are in
``result.skipped``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from fgcal.errors import InputError
from fgcal.validate import show

_KEYS = ("corners_dropped", "markers_dropped", "images_kept_after_cv", "image_rejection_cv", "images_dropped",
         "measurements_dropped")


@dataclass(frozen=True)
class OutlierSummary:
    """Counts of what the outlier stages left out (None: not a count of this kind of data).

    Attributes:
        corners_dropped: corners left out by stage (``gate``, ``refit``, ...); markers_dropped: whole markers
            (images, cameras); images_dropped: whole images (hand-eye: a reported tool pose the camera contradicts;
            0 is not written); images_kept_after_cv: image rejections undone by the cross-validation (0 is not
            written), image_rejection_cv: that check's numbers [px]; measurements_dropped: tracker rows.
    """

    corners_dropped: dict[str, int] | None = None
    markers_dropped: int | None = None
    images_kept_after_cv: int = 0
    image_rejection_cv: dict | None = None
    images_dropped: int = 0
    measurements_dropped: int | None = None

    def to_dict(self) -> dict:
        out: dict = {}
        if self.corners_dropped is not None:
            out["corners_dropped"] = dict(self.corners_dropped)
        if self.markers_dropped is not None:
            out["markers_dropped"] = int(self.markers_dropped)
        if self.images_kept_after_cv:
            out["images_kept_after_cv"] = int(self.images_kept_after_cv)
        if self.image_rejection_cv:
            out["image_rejection_cv"] = dict(self.image_rejection_cv)
        if self.images_dropped:
            out["images_dropped"] = int(self.images_dropped)
        if self.measurements_dropped is not None:
            out["measurements_dropped"] = self.measurements_dropped
        return out

    @staticmethod
    def from_dict(d: Mapping, where: str = "outliers") -> OutlierSummary:
        """From :meth:`to_dict` output; another key (or not a mapping) is an :class:`~fgcal.errors.InputError`
        naming ``where``."""
        if not isinstance(d, Mapping) or any(k not in _KEYS for k in d):
            raise InputError(f"{where}: expected a mapping of {list(_KEYS)}, got {show(d)}")
        corners = d.get("corners_dropped")
        return OutlierSummary(None if corners is None else dict(corners), d.get("markers_dropped"),
                              int(d.get("images_kept_after_cv", 0)), d.get("image_rejection_cv"),
                              int(d.get("images_dropped", 0)), d.get("measurements_dropped"))
