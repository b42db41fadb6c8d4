"""The marker corners of a ChArUco calibration board, for its intrinsics with both kinds (``features: both``).

The joint fit of the saddle corners and these marker corners (one noise group per kind, the marker-corner scale)
is :mod:`fgcal.solvers.camera.intrinsics_joint` (a factor graph solved by fgcal's one Levenberg-Marquardt, with
the generic variance-component rounds); this module holds what it observes:

* :func:`observe_marker_corners`: the marker corners of every image the saddle calibration used, edge-refined with
  that calibration's camera (the edge points are undistorted with it), the subpix corners kept where the edge fit
  fails; markers seen beyond :data:`fgcal.vision.corner_quality.DEFAULT_MAX_VIEW_ANGLE_RAD` dropped; each corner
  with the refinement's modelled sigma (:func:`fgcal.vision.corner_quality.corner_sigma_px`) and, in the board
  frame, its marker's centre and its offset from it (what the marker-corner scale s multiplies).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from fgcal.vision.camera import Camera
from fgcal.vision.intrinsics import BoardObservations, read_grey


@dataclass
class MarkerCornerObservations:
    """Marker corners of a ChArUco board in the images of a saddle-corner calibration (one entry per image).

    Attributes:
        centres: per image (K_i, 3) the centre of each corner's marker in the board frame [m];
        offsets: (K_i, 3) corner - centre [m] (what the scale s multiplies); points_px: (K_i, 2) [px];
        subpix: (K_i,) True where the edge fit failed and the subpix corner was kept;
        sigma_px: (K_i,) the refinement's modelled sigma of the corner [px] (size, obliqueness).
    """

    centres: list[np.ndarray]
    offsets: list[np.ndarray]
    points_px: list[np.ndarray]
    subpix: list[np.ndarray]
    sigma_px: list[np.ndarray]

    def subset(self, idx: Sequence[int]) -> MarkerCornerObservations:
        return MarkerCornerObservations(*[[getattr(self, a)[i] for i in idx] for a in
                                          ("centres", "offsets", "points_px", "subpix", "sigma_px")])

    @property
    def n_corners(self) -> int:
        return int(sum(len(p) for p in self.points_px))


def observe_marker_corners(images: Sequence[str | Path | np.ndarray], board, used: Sequence[int],  # noqa: ANN001
                           camera: Camera, image_gamma: float | None = None,
                           max_view_angle_rad: float | None = None,
                           observed: BoardObservations | None = None) -> MarkerCornerObservations:
    """The ArUco marker corners of ``board`` (a ChArUco spec) in ``images[k]`` for every ``k`` in ``used``,
    edge-refined with ``camera`` (``image_gamma``: the images hold light^(1/gamma), the edge profiles are
    linearised); markers beyond the view-angle limit dropped (module docstring). ``observed``: the board's first
    pass over ``images`` (:func:`fgcal.vision.intrinsics.observe_board`), whose markers (found in the same decode,
    with the same settings) are refined here without decoding their images again; the others are decoded."""
    from fgcal.vision.corner_quality import DEFAULT_MAX_VIEW_ANGLE_RAD, corner_sigma_px, marker_view_geometry
    from fgcal.vision.detect import DetectorSettings, MarkerFinder

    ids_b, quads_b = board.marker_corners_board()
    where = {int(m): j for j, m in enumerate(ids_b)}
    settings = DetectorSettings(board.dictionary, refine="edge", image_gamma=image_gamma)
    finder = MarkerFinder(settings)
    first = observed.markers if observed is not None and observed.marker_settings == settings.key() else {}
    found = finder.refine([first[k] if k in first else finder.find(read_grey(images[k]), partial(read_grey, images[k]))
                           for k in used], camera)
    limit = DEFAULT_MAX_VIEW_ANGLE_RAD if max_view_angle_rad is None else max_view_angle_rad
    out = MarkerCornerObservations([], [], [], [], [])
    for ids, quads, fb in found:
        keep = np.array([int(m) in where for m in ids], bool)
        if len(ids):
            side, angle = marker_view_geometry(quads)
            keep &= angle <= limit
            sig = np.where(fb, corner_sigma_px(angle, side, "subpix"), corner_sigma_px(angle, side, "edge"))
        ids, quads, fb = ids[keep], quads[keep], fb[keep]
        board_q = quads_b[[where[int(m)] for m in ids]] if len(ids) else np.zeros((0, 4, 3))
        centre = board_q.mean(axis=1, keepdims=True)
        out.centres.append(np.repeat(centre, 4, axis=1).reshape(-1, 3))
        out.offsets.append((board_q - centre).reshape(-1, 3))
        out.points_px.append(np.asarray(quads, float).reshape(-1, 2))
        out.subpix.append(np.repeat(np.asarray(fb, bool), 4))
        out.sigma_px.append(np.repeat(sig[keep], 4) if len(ids) else np.zeros(0))
    return out


__all__ = ["MarkerCornerObservations", "observe_marker_corners"]
