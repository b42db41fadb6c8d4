"""What one image shows of a target: its detected marker corners and their noise (the input of every solver)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: how a feature's corners were measured, which sets its noise model: ``declared`` (one sigma for all, e.g.
#: corners.csv), ``saddle`` (chessboard / ChArUco saddle corners), or the marker-corner refinement that made
#: them (``edge``, ``subpix`` — also the fallback when an edge fit fails —, ``contour``, ...). Outlier gating
#: judges each kind by its own scale.
FEATURE_KINDS = ("declared", "saddle", "edge", "subpix")
#: the sigma [px] of a corner an outlier stage left out: zero weight, the corner stays in the tables
DROPPED_SIGMA_PX = 1e9


@dataclass(frozen=True)
class ImageCorners:
    """The detected corners of one image.

    Attributes:
        marker_ids: (k,) ids of the detected markers (or board corners).
        corners_px: (k, P, 2) detected corners [px], OpenCV order (P = 4 per marker, 1 per saddle corner).
        sigma_px: (k, P) corner noise [px] (one per corner).
        kind: (k,) the feature kind of each marker (:data:`FEATURE_KINDS`), or None: all ``declared``.
    """

    marker_ids: np.ndarray
    corners_px: np.ndarray
    sigma_px: np.ndarray
    kind: np.ndarray | None = None

    def kinds(self) -> np.ndarray:
        """(k,) feature kind of each marker (``declared`` when none was recorded)."""
        if self.kind is None:
            return np.full(len(self.marker_ids), FEATURE_KINDS[0])
        return np.asarray(self.kind)

    def kept(self) -> np.ndarray:
        """(k, P) True for a measured corner, False for one an outlier stage left out (:data:`DROPPED_SIGMA_PX`)."""
        return np.asarray(self.sigma_px) < DROPPED_SIGMA_PX

    def select(self, keep: np.ndarray) -> ImageCorners:
        """The markers ``keep`` (bool mask or indices) of this image, every field alike."""
        return ImageCorners(self.marker_ids[keep], self.corners_px[keep], self.sigma_px[keep],
                            None if self.kind is None else np.asarray(self.kind)[keep])

    def with_sigma(self, sigma_px: np.ndarray) -> ImageCorners:
        """The same corners with other noise (same shape as ``sigma_px``)."""
        return ImageCorners(self.marker_ids, self.corners_px, sigma_px, self.kind)
