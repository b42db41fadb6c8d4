"""Planar boards: chessboards, ChArUco and ArUco grids, as small serialisable specs (docs/targets.md).

Board frame (OpenCV's own, the frame of ``board.getObjPoints()`` and ``getChessboardCorners()``): origin
at the outer top-left corner of the printed board (for a grid board: of its top-left marker), x to the
right, y down the printed image, z = x × y *into* the board, so the printed side faces -z. A camera looking
squarely at the board with the image upright has ``T_cam_board`` ≈ identity rotation. Marker corners are
in OpenCV's order (top-left, top-right, bottom-right, bottom-left seen from the front). The top-left
square of a chessboard and of a ChArUco board is black (OpenCV's ChArUco pattern; fgcal's chessboard
image follows it).

:func:`board_target` turns a spec into the rigid :class:`~fgcal.vision.targets.MarkerMap` the solvers use,
in this board frame: saddle corners (chessboard, ChArUco ``features: corners``) and circle centres (circle
grids), P = 1 point each, or
ArUco marker corners (grid, ChArUco ``features: markers``, P = 4), or, for ChArUco ``features: both``, saddle
corners and marker corners as single points of one map (P = 1; marker corner ids from
:data:`MARKER_CORNER_ID_BASE`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import cv2
import numpy as np

from fgcal import validate
from fgcal.errors import InputError

#: most squares (ChArUco) or markers (grid) along one side of a board a file may ask for
MAX_BOARD_SIDE = 1000


@lru_cache(maxsize=32)
def _dictionary(name: str) -> cv2.aruco.Dictionary:
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    """OpenCV predefined dictionary from its name (e.g. ``"DICT_4X4_50"``); InputError if unknown."""
    value = getattr(cv2.aruco, name, None) if isinstance(name, str) and name.startswith("DICT_") else None
    if not isinstance(value, int):
        known = sorted(k for k in dir(cv2.aruco) if k.startswith("DICT_"))
        raise InputError(f"unknown ArUco dictionary {name!r}; expected an OpenCV predefined name: "
                         f"{', '.join(known)}")
    return _dictionary(name)


def dictionary_size(name: str) -> int:
    """Number of markers in the named dictionary."""
    return int(aruco_dictionary(name).bytesList.shape[0])


def marker_bits(name: str) -> int:
    """Side of the named dictionary's data grid in cells (4 for DICT_4X4_*; the black border adds 2)."""
    return int(aruco_dictionary(name).markerSize)


def _check_ids_fit(name: str, ids: np.ndarray, what: str) -> None:
    n = dictionary_size(name)
    if ids.size and (ids.min() < 0 or ids.max() >= n):
        raise InputError(f"{what} needs marker ids {ids.min()}..{ids.max()} but {name} has ids 0..{n - 1}; "
                         "use a larger dictionary or fewer markers")


def _check_count_fits(name: str, n: int, what: str) -> None:
    """Refuse ``n`` ids before any array of that size is made (a 40000x40000 board would allocate GiBs)."""
    size = dictionary_size(name)
    if n > size:
        raise InputError(f"{what} needs {n} marker ids but {name} has ids 0..{size - 1}; use a larger "
                         "dictionary or fewer markers")


def _image_size(size_m: tuple[float, float], px_per_m: float | None, size: tuple[int, int] | None,
                margin_px: int) -> tuple[int, int, int]:
    """(width, height, margin) [px] of a board image from ``px_per_m`` [px/m] or ``size`` (w, h) [px]."""
    if (px_per_m is None) == (size is None):
        raise InputError("give exactly one of px_per_m [px/m] or size (width, height) [px]")
    margin = int(margin_px)
    if size is None:
        if not float(px_per_m) > 0:
            raise InputError(f"px_per_m must be > 0, got {px_per_m}")
        return int(round(size_m[0] * px_per_m)) + 2 * margin, int(round(size_m[1] * px_per_m)) + 2 * margin, margin
    w, h = (int(v) for v in size)
    return w, h, margin


def _image_from_cv(board: Any, size_m: tuple[float, float], px_per_m: float | None,
                   size: tuple[int, int] | None, margin_px: int) -> np.ndarray:
    """Board image via ``generateImage``, sized from ``px_per_m`` [px/m] or ``size`` (w, h) [px]."""
    w, h, margin = _image_size(size_m, px_per_m, size, margin_px)
    if w <= 2 * margin or h <= 2 * margin:
        raise InputError(f"board image of {w}x{h} px is too small for a {margin} px margin")
    # generateImage asserts when the image is wider than the board's aspect ratio (docs/pitfalls.md):
    # rounding can do that by a pixel, so shrink the width until it fits.
    for dw in range(4):
        try:
            return board.generateImage((w - dw, h), marginSize=margin, borderBits=1)
        except cv2.error:
            continue
    return board.generateImage((w, h), marginSize=margin, borderBits=1)


#: a ChArUco board's ``features`` when none is given (dataset.yaml, ``fgcal target``, simulation configs): the
#: evidence of issue 25 on linear, gamma 2.2, JPEG and blurred renders and on the real set decides ``"auto"``
#: (docs/targets.md "The default", docs/studies/study-charuco-lossy.md)
DEFAULT_CHARUCO_FEATURES = "auto"


class BoardFeatures(validate.Spelling):
    """What a ChArUco board's solve observes (:class:`CharucoBoardSpec` ``features``): the saddle corners, the ArUco
    marker corners, both, or ``auto`` (both detected and mapped; the data choose). Parsed once by the board spec."""

    CORNERS = "corners"
    MARKERS = "markers"
    BOTH = "both"
    AUTO = "auto"


def parse_board_features(features: str | BoardFeatures, where: str = "charuco features") -> BoardFeatures:
    """The :class:`BoardFeatures` of a spelling (a member as it is); anything else is an :class:`InputError` naming
    ``where`` and :data:`FEATURES`."""
    if isinstance(features, BoardFeatures):
        return features
    try:
        return validate.parse_member(features, BoardFeatures, where, InputError)
    except InputError:
        raise InputError(f"{where} must be one of {list(FEATURES)} (saddle corners, the ArUco marker corners, both, "
                         f"or auto: chosen by the data), got {features!r}") from None


@dataclass(frozen=True)
class CharucoBoardSpec:
    """A ChArUco board (OpenCV's ``cv2.aruco.CharucoBoard``).

    Attributes:
        squares_x, squares_y: number of chessboard squares along x and y.
        square_length: side of a chessboard square [m]; marker_length: side of a marker [m].
        dictionary: OpenCV predefined dictionary name.
        features: what a solve observes: ``"corners"`` (the chessboard saddle corners found by
            ``cv2.aruco.CharucoDetector``, id = row * (squares_x - 1) + column), ``"markers"`` (the ArUco
            marker corners), ``"both"`` (one rigid map of single points: the saddle corners with their ids and
            every marker corner as its own point, id :func:`marker_corner_ids`, with the marker-corner scale;
            docs/targets.md) or ``"auto"`` (detected and mapped as ``both``; the joint graph chooses both / corners /
            markers by cross-validation on the calibration configurations, :func:`fgcal.solvers.core.choices.
            choose_features`; the hand-eye-only graph observes the saddle corners). Default:
            :data:`DEFAULT_CHARUCO_FEATURES`.
    """

    squares_x: int
    squares_y: int
    square_length: float
    marker_length: float
    dictionary: str = "DICT_5X5_100"
    features: BoardFeatures = DEFAULT_CHARUCO_FEATURES    # a spelling is parsed on construction

    kind = "charuco"

    def __post_init__(self) -> None:
        for name in ("squares_x", "squares_y"):
            value = getattr(self, name)
            if int(value) != value or int(value) < 2:
                raise InputError(f"charuco {name} must be an integer >= 2, got {value!r}")
            object.__setattr__(self, name, int(value))
        object.__setattr__(self, "features", parse_board_features(self.features))
        if not 0 < float(self.marker_length) < float(self.square_length):
            raise InputError(f"charuco marker_length must be > 0 and smaller than square_length "
                             f"({self.square_length} m), got {self.marker_length} m")
        object.__setattr__(self, "square_length", float(self.square_length))
        object.__setattr__(self, "marker_length", float(self.marker_length))
        n_markers = (self.squares_x * self.squares_y) // 2
        _check_count_fits(self.dictionary, n_markers, f"a {self.squares_x}x{self.squares_y} ChArUco board")
        _check_ids_fit(self.dictionary, np.arange(n_markers), f"a {self.squares_x}x{self.squares_y} ChArUco board")

    def to_cv(self) -> cv2.aruco.CharucoBoard:
        """The OpenCV 5.1 board object."""
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_length, self.marker_length,
                                      aruco_dictionary(self.dictionary))

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the printed board [m]."""
        return self.squares_x * self.square_length, self.squares_y * self.square_length

    def corners_board(self) -> np.ndarray:
        """(N, 3) inner chessboard corners in the board frame [m]; ChArUco corner id = row, x fastest."""
        s = self.square_length
        gx, gy = np.meshgrid(np.arange(1, self.squares_x), np.arange(1, self.squares_y))
        return np.column_stack([gx.ravel() * s, gy.ravel() * s, np.zeros(gx.size)])

    def marker_corners_board(self) -> tuple[np.ndarray, np.ndarray]:
        """Marker ids (M,) and their corners (M, 4, 3) in the board frame [m], OpenCV corner order."""
        board = self.to_cv()
        return (np.asarray(board.getIds(), dtype=int).ravel(),
                np.asarray(board.getObjPoints(), dtype=float).reshape(-1, 4, 3))

    def image(self, px_per_m: float | None = None, size: tuple[int, int] | None = None,
              margin_px: int = 0) -> np.ndarray:
        """uint8 image of the board at ``px_per_m`` [px/m] or fitted into ``size`` (w, h) [px]."""
        return _image_from_cv(self.to_cv(), self.size_m, px_per_m, size, margin_px)

    def to_dict(self) -> dict:
        """``{type: charuco, squares_x, squares_y, square_length, marker_length, dictionary, features}``."""
        return {"type": "charuco", "squares_x": self.squares_x, "squares_y": self.squares_y,
                "square_length": self.square_length, "marker_length": self.marker_length,
                "dictionary": self.dictionary, "features": self.features.value}

    @classmethod
    def from_dict(cls, data: dict, where: str = "board", error: type[Exception] = InputError
                  ) -> CharucoBoardSpec:
        """Inverse of :meth:`to_dict` (``type`` optional, as in dataset.yaml's ``calibration_board``)."""
        return _from_dict(cls, data, where, error, "charuco",
                          ("squares_x", "squares_y", "square_length", "marker_length", "dictionary"), ("features",))


@dataclass(frozen=True)
class GridBoardSpec:
    """A grid of ArUco markers (OpenCV's ``cv2.aruco.GridBoard``).

    Attributes:
        markers_x, markers_y: number of markers along x and y.
        marker_length: marker side [m]; marker_separation: gap between neighbouring markers [m].
        dictionary: OpenCV predefined dictionary name; first_id: id of the top-left marker (row-major ids).
    """

    markers_x: int
    markers_y: int
    marker_length: float
    marker_separation: float
    dictionary: str = "DICT_4X4_50"
    first_id: int = 0

    kind = "aruco-grid"
    features = "markers"

    def __post_init__(self) -> None:
        for name in ("markers_x", "markers_y"):
            value = getattr(self, name)
            if int(value) != value or int(value) < 1:
                raise InputError(f"grid board {name} must be an integer >= 1, got {value!r}")
            object.__setattr__(self, name, int(value))
        if not float(self.marker_length) > 0 or not float(self.marker_separation) > 0:
            raise InputError(f"grid board marker_length and marker_separation must be > 0 [m], got "
                             f"{self.marker_length} and {self.marker_separation}")
        object.__setattr__(self, "marker_length", float(self.marker_length))
        object.__setattr__(self, "marker_separation", float(self.marker_separation))
        object.__setattr__(self, "first_id", int(self.first_id))
        _check_count_fits(self.dictionary, self.first_id + self.markers_x * self.markers_y,
                          f"a {self.markers_x}x{self.markers_y} grid board from id {self.first_id}")
        _check_ids_fit(self.dictionary, self.ids, f"a {self.markers_x}x{self.markers_y} grid board")

    @property
    def ids(self) -> np.ndarray:
        """(M,) marker ids, row-major from the top-left marker."""
        return np.arange(self.markers_x * self.markers_y) + self.first_id

    def to_cv(self) -> cv2.aruco.GridBoard:
        """The OpenCV 5.1 board object."""
        return cv2.aruco.GridBoard((self.markers_x, self.markers_y), self.marker_length, self.marker_separation,
                                   aruco_dictionary(self.dictionary), self.ids.astype(np.int32))

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the markers' extent [m] (no outer margin)."""
        m, g = self.marker_length, self.marker_separation
        return self.markers_x * m + (self.markers_x - 1) * g, self.markers_y * m + (self.markers_y - 1) * g

    def corners_board(self) -> np.ndarray:
        """(M, 4, 3) marker corners in the board frame [m], markers in :attr:`ids` order."""
        m, step = self.marker_length, self.marker_length + self.marker_separation
        gx, gy = np.meshgrid(np.arange(self.markers_x), np.arange(self.markers_y))
        origin = np.column_stack([gx.ravel() * step, gy.ravel() * step, np.zeros(gx.size)])
        square = np.array([[0, 0, 0], [m, 0, 0], [m, m, 0], [0, m, 0]], dtype=float)
        return origin[:, None, :] + square[None]

    def marker_corners_board(self) -> tuple[np.ndarray, np.ndarray]:
        """Marker ids (M,) and their corners (M, 4, 3) in the board frame [m]."""
        return self.ids, self.corners_board()

    def image(self, px_per_m: float | None = None, size: tuple[int, int] | None = None,
              margin_px: int = 0) -> np.ndarray:
        """uint8 image of the board at ``px_per_m`` [px/m] or fitted into ``size`` (w, h) [px]."""
        return _image_from_cv(self.to_cv(), self.size_m, px_per_m, size, margin_px)

    def to_dict(self) -> dict:
        """``{type: aruco-grid, markers_x, markers_y, marker_length, marker_separation, dictionary, first_id}``."""
        return {"type": "aruco-grid", "markers_x": self.markers_x, "markers_y": self.markers_y,
                "marker_length": self.marker_length, "marker_separation": self.marker_separation,
                "dictionary": self.dictionary, "first_id": self.first_id}

    @classmethod
    def from_dict(cls, data: dict, where: str = "board", error: type[Exception] = InputError) -> GridBoardSpec:
        """Inverse of :meth:`to_dict` (``type`` and ``first_id`` optional)."""
        return _from_dict(cls, data, where, error, "aruco-grid",
                          ("markers_x", "markers_y", "marker_length", "marker_separation", "dictionary"),
                          ("first_id",))


@dataclass(frozen=True)
class ChessboardSpec:
    """A plain chessboard, observed through its inner (saddle) corners (``cv2.findChessboardCornersSB``).

    Attributes:
        squares_x, squares_y: number of squares along x and y (the inner corners are one fewer each).
            One must be odd and the other even: a board with ``squares_x + squares_y`` even looks the same
            after a 180° turn, so its frame would be ambiguous (InputError).
        square_length: side of a square [m].

    Corner id = row * (squares_x - 1) + column (x fastest), corner (0, 0) at (square_length, square_length, 0)
    in the board frame (origin at the outer top-left corner of the black top-left square, as ChArUco).
    """

    squares_x: int
    squares_y: int
    square_length: float

    kind = "chessboard"
    dictionary = ""
    features = "corners"

    def __post_init__(self) -> None:
        for name in ("squares_x", "squares_y"):
            value = getattr(self, name)
            if int(value) != value or int(value) < 3:
                raise InputError(f"chessboard {name} must be an integer >= 3 (squares, not inner corners), "
                                 f"got {value!r}")
            object.__setattr__(self, name, int(value))
        if (self.squares_x + self.squares_y) % 2 == 0:
            raise InputError(f"a {self.squares_x} x {self.squares_y} chessboard is 180°-symmetric, so its "
                             "orientation is ambiguous; use one odd and one even number of squares (e.g. 9 x 6)")
        if not float(self.square_length) > 0:
            raise InputError(f"chessboard square_length must be > 0 [m], got {self.square_length}")
        object.__setattr__(self, "square_length", float(self.square_length))

    @property
    def pattern_size(self) -> tuple[int, int]:
        """(columns, rows) of inner corners, OpenCV's ``patternSize``."""
        return self.squares_x - 1, self.squares_y - 1

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the printed squares [m]."""
        return self.squares_x * self.square_length, self.squares_y * self.square_length

    def corners_board(self) -> np.ndarray:
        """(N, 3) inner corners in the board frame [m], id order (x fastest)."""
        return _inner_corners(self.squares_x, self.squares_y, self.square_length)

    def image(self, px_per_m: float | None = None, size: tuple[int, int] | None = None,
              margin_px: int = 0) -> np.ndarray:
        """uint8 image of the board (black top-left square, white margin) at ``px_per_m`` or in ``size``."""
        return chessboard_image(self.squares_x, self.squares_y, self.size_m, px_per_m, size, margin_px)

    def to_dict(self) -> dict:
        """``{type: chessboard, squares_x, squares_y, square_length}``."""
        return {"type": "chessboard", "squares_x": self.squares_x, "squares_y": self.squares_y,
                "square_length": self.square_length}

    @classmethod
    def from_dict(cls, data: dict, where: str = "board", error: type[Exception] = InputError) -> ChessboardSpec:
        """Inverse of :meth:`to_dict` (``type`` optional)."""
        return _from_dict(cls, data, where, error, "chessboard", ("squares_x", "squares_y", "square_length"))


#: circle-grid layouts: OpenCV's symmetric and asymmetric grids, ROS-Industrial's modified grid (origin dot)
CIRCLE_LAYOUTS = ("symmetric", "asymmetric", "modified")


@dataclass(frozen=True)
class CircleGridSpec:
    """A grid of dark circles on a light sheet, observed through the circle centres (``cv2.findCirclesGrid``).

    Attributes:
        layout: ``"symmetric"`` (rows x cols circles on a square grid), ``"asymmetric"`` (OpenCV's: row r
            shifted by half a period when r is odd) or ``"modified"`` (ROS-Industrial's modified circle grid:
            symmetric, one larger origin dot at the start of the last row).
        rows, cols: circles per column and per row (OpenCV's ``patternSize`` is ``(cols, rows)``).
        spacing: [m] symmetric / modified: distance between neighbouring centres; asymmetric: OpenCV's
            ``squareSize``, the row pitch and half the distance between neighbours in a row (neighbours on
            adjacent rows are √2 · spacing apart).
        diameter: [m] of the circles (default: half the distance between neighbours in a row).
        origin_diameter: [m] ``modified`` only: of the origin dot (default 2 · diameter).

    Board frame (docs/targets.md): origin at the centre of circle 0, x along the first row, y down the
    columns, z = x × y into the board (the printed side faces -z), as for every fgcal board. Circle id =
    row · cols + column; centre of (r, c): (c · spacing, r · spacing, 0), asymmetric ((2c + r mod 2) · spacing,
    r · spacing, 0). The modified grid is upright with its origin dot bottom-left: the dot is circle
    (rows - 1) · cols, at (0, (rows - 1) · spacing, 0); ids are ROS-Industrial's point indices, and
    ROS-Industrial's target frame (origin at the dot, y towards row 0) is this frame turned 180° about x.
    """

    layout: str
    rows: int
    cols: int
    spacing: float
    diameter: float | None = None
    origin_diameter: float | None = None

    kind = "circle-grid"
    dictionary = ""
    features = "centres"

    def __post_init__(self) -> None:
        if self.layout not in CIRCLE_LAYOUTS:
            raise InputError(f"circle-grid layout must be one of {list(CIRCLE_LAYOUTS)}, got {self.layout!r}")
        for name in ("rows", "cols"):
            value = getattr(self, name)
            if int(value) != value or int(value) < 3:
                raise InputError(f"circle-grid {name} must be an integer >= 3, got {value!r}")
            object.__setattr__(self, name, int(value))
        if not float(self.spacing) > 0:
            raise InputError(f"circle-grid spacing must be > 0 [m], got {self.spacing}")
        object.__setattr__(self, "spacing", float(self.spacing))
        pitch = (2.0 if self.layout == "asymmetric" else 1.0) * self.spacing
        d = 0.5 * pitch if self.diameter is None else float(self.diameter)
        gap = min(pitch, np.sqrt(2) * self.spacing) if self.layout == "asymmetric" else pitch
        if not 0 < d < gap:
            raise InputError(f"circle-grid diameter must be > 0 and below the distance between neighbouring "
                             f"centres ({gap:.6g} m), got {d} m")
        object.__setattr__(self, "diameter", d)
        if self.layout != "modified":
            if self.origin_diameter is not None:
                raise InputError(f"circle-grid origin_diameter applies to layout modified only, not {self.layout}")
            return
        big = 2.0 * d if self.origin_diameter is None else float(self.origin_diameter)
        if not d * 1.2 <= big < 2 * pitch - d:
            raise InputError(f"circle-grid origin_diameter must be at least 1.2 x the diameter ({1.2 * d:.6g} m) "
                             f"and leave a gap to its neighbours (< {2 * pitch - d:.6g} m), got {big} m")
        object.__setattr__(self, "origin_diameter", big)

    @property
    def pattern_size(self) -> tuple[int, int]:
        """(circles per row, rows): OpenCV's ``patternSize``."""
        return self.cols, self.rows

    @property
    def origin_id(self) -> int | None:
        """Id of the modified grid's origin dot (start of the last row); None for the other layouts."""
        return (self.rows - 1) * self.cols if self.layout == "modified" else None

    def ambiguity(self) -> str | None:
        """Why this grid's id order cannot be told from an image (a turn maps it onto itself), or None."""
        if self.layout == "symmetric":
            return (f"a symmetric {self.rows} x {self.cols} circle grid looks the same after a 180° turn, so its "
                    "orientation is ambiguous")
        if self.layout == "asymmetric" and self.rows % 2 == 0:
            return (f"an asymmetric circle grid with an even number of rows ({self.rows}) looks the same after a "
                    "180° turn, so its orientation is ambiguous")
        return None

    def corners_board(self) -> np.ndarray:
        """(N, 3) circle centres in the board frame [m], id order (the name every board's point features share)."""
        r, c = np.mgrid[:self.rows, :self.cols]
        x = 2 * c + r % 2 if self.layout == "asymmetric" else c
        return np.column_stack([x.ravel() * self.spacing, r.ravel() * self.spacing, np.zeros(r.size)])

    def radii(self) -> np.ndarray:
        """(N,) circle radii [m], id order."""
        out = np.full(self.rows * self.cols, self.diameter / 2)
        if self.origin_id is not None:
            out[self.origin_id] = self.origin_diameter / 2
        return out

    def extent_m(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) [m] of the printed dots in the board frame (origin at circle 0's centre)."""
        c, r = self.corners_board(), self.radii()
        return (float((c[:, 0] - r).min()), float((c[:, 1] - r).min()), float((c[:, 0] + r).max()),
                float((c[:, 1] + r).max()))

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the printed dots [m]."""
        x0, y0, x1, y1 = self.extent_m()
        return x1 - x0, y1 - y0

    def image(self, px_per_m: float | None = None, size: tuple[int, int] | None = None,
              margin_px: int = 0) -> np.ndarray:
        """uint8 image of the grid (black dots on white, anti-aliased) at ``px_per_m`` [px/m] or in ``size``."""
        w, h, margin = _image_size(self.size_m, px_per_m, size, margin_px)
        scale = min((w - 2 * margin) / self.size_m[0], (h - 2 * margin) / self.size_m[1])
        x0, y0, _, _ = self.extent_m()
        origin = np.array([(w - scale * self.size_m[0]) / 2 - scale * x0,
                           (h - scale * self.size_m[1]) / 2 - scale * y0])
        return self._draw(w, h, scale, origin)

    def texture(self, px_per_m: float) -> tuple[np.ndarray, tuple[float, float, float, float]]:
        """uint8 image of the dots and the board-frame rectangle (x0, y0, x1, y1) [m] its pixel edges cover
        exactly (the renderer warps it onto the board: fgcal.sim.render)."""
        x0, y0, x1, y1 = self.extent_m()
        pad = 1.0 / px_per_m
        w, h = int(np.ceil((x1 - x0) * px_per_m)) + 2, int(np.ceil((y1 - y0) * px_per_m)) + 2
        ox, oy = x0 - pad, y0 - pad
        return self._draw(w, h, px_per_m, np.array([-ox, -oy]) * px_per_m), \
            (ox, oy, ox + w / px_per_m, oy + h / px_per_m)

    def _draw(self, w: int, h: int, px_per_m: float, origin_px: np.ndarray) -> np.ndarray:
        """(h, w) white image with the dots at ``origin_px + px_per_m · centre`` (pixel centres at integers + 0.5
        in this continuous frame, so pixel k covers [k, k + 1))."""
        if not px_per_m * self.diameter >= 4:
            raise InputError(f"circle-grid image of {w}x{h} px is too small: circles below 4 px")
        img = np.full((h, w), 255, np.uint8)
        shift = 4
        centres = self.corners_board()[:, :2] * px_per_m + origin_px - 0.5
        for centre, radius in zip(centres, self.radii() * px_per_m, strict=True):
            cv2.circle(img, tuple(int(v) for v in np.round(centre * (1 << shift))), int(round(radius * (1 << shift))),
                       0, -1, cv2.LINE_AA, shift)
        return img

    def to_dict(self) -> dict:
        """``{type: circle-grid, layout, rows, cols, spacing, diameter}`` (+ ``origin_diameter``: modified)."""
        out = {"type": "circle-grid", "layout": self.layout, "rows": self.rows, "cols": self.cols,
               "spacing": self.spacing, "diameter": self.diameter}
        if self.origin_diameter is not None:
            out["origin_diameter"] = self.origin_diameter
        return out

    @classmethod
    def from_dict(cls, data: dict, where: str = "board", error: type[Exception] = InputError) -> CircleGridSpec:
        """Inverse of :meth:`to_dict` (``type``, ``diameter`` and ``origin_diameter`` optional)."""
        return _from_dict(cls, data, where, error, "circle-grid", ("layout", "rows", "cols", "spacing"),
                          ("diameter", "origin_diameter"))


def _inner_corners(squares_x: int, squares_y: int, s: float) -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(1, squares_x), np.arange(1, squares_y))
    return np.column_stack([gx.ravel() * s, gy.ravel() * s, np.zeros(gx.size)])


def chessboard_image(squares_x: int, squares_y: int, size_m: tuple[float, float], px_per_m: float | None = None,
                     size: tuple[int, int] | None = None, margin_px: int = 0) -> np.ndarray:
    """uint8 chessboard (OpenCV has no generator for plain chessboards): black top-left square, white margin.

    Squares are square in pixels and centred in the image (the rest is white margin).
    """
    w, h, margin = _image_size(size_m, px_per_m, size, margin_px)
    cell = min((w - 2 * margin) / squares_x, (h - 2 * margin) / squares_y)
    if cell < 2:
        raise InputError(f"chessboard image of {w}x{h} px is too small for {squares_x}x{squares_y} squares")
    x0, y0 = (w - cell * squares_x) / 2, (h - cell * squares_y) / 2
    xs = np.floor((np.arange(w) + 0.5 - x0) / cell).astype(int)
    ys = np.floor((np.arange(h) + 0.5 - y0) / cell).astype(int)
    inside = (xs[None, :] >= 0) & (xs[None, :] < squares_x) & (ys[:, None] >= 0) & (ys[:, None] < squares_y)
    black = ((xs[None, :] + ys[:, None]) % 2 == 0) & inside
    return np.where(black, 0, 255).astype(np.uint8)


BoardSpec = CharucoBoardSpec | GridBoardSpec | ChessboardSpec | CircleGridSpec
#: the spellings of :class:`BoardFeatures`
FEATURES = tuple(f.value for f in BoardFeatures)
#: the candidates of ``features: auto``, baseline first (the joint graph chooses by cross-validation): ``both``
#: with the marker-corner scale, within 1.02x of the better single kind on every render (docs/targets.md)
AUTO_FEATURES = ("both", "corners", "markers")
#: ``features: both``: the id of marker m's corner c (0..3, OpenCV order) is MARKER_CORNER_ID_BASE + 4 m + c;
#: saddle corners keep their ids 0 .. (squares_x - 1) (squares_y - 1) - 1, always below it (MAX_BOARD_SIDE²)
MARKER_CORNER_ID_BASE = 1_000_000
#: what a board with one point per feature observes: saddle corners, circle centres
POINT_FEATURES = ("corners", "centres")


def is_point_board(target: Any) -> bool:
    """True for a board observed through single points (saddle corners, circle centres; P = 1 per feature)."""
    return getattr(target, "features", "markers") in POINT_FEATURES and hasattr(target, "corners_board")


def marker_corner_ids(marker_ids: np.ndarray) -> np.ndarray:
    """(M, 4) feature ids of the 4 corners of ArUco markers ``marker_ids`` (M,) in a ``features: both`` map."""
    return MARKER_CORNER_ID_BASE + 4 * np.asarray(marker_ids, int)[:, None] + np.arange(4)[None, :]


def is_marker_corner_id(ids: np.ndarray) -> np.ndarray:
    """(k,) True where a ``features: both`` feature id is a marker corner (False: a saddle corner)."""
    return np.asarray(ids, int) >= MARKER_CORNER_ID_BASE


def marker_of_corner_id(ids: np.ndarray) -> np.ndarray:
    """(k,) the ArUco marker id of ``features: both`` marker-corner ids."""
    return (np.asarray(ids, int) - MARKER_CORNER_ID_BASE) // 4


def marker_corner_offsets(marker_map: Any, ids: Any = None) -> np.ndarray:
    """(k, 3) offset [m] of each feature ``ids`` (default: every feature of the map, sorted) of a ``features: both``
    map from the centre of its ArUco marker (the mean of the marker's 4 corner features) in the target frame; zeros
    for saddle corners (and for a marker corner whose marker lacks a corner in the map). What the marker-corner
    scale s moves: marker corner c of marker m lies at ``centre_m + s * (corner - centre_m)``."""
    ids = np.asarray(marker_map.ids if ids is None else ids, int)
    out = np.zeros((len(ids), 3))
    is_m = is_marker_corner_id(ids)
    if not is_m.any():
        return out
    known = set(marker_map.T_target_marker)
    pos = {}
    for m in np.unique(marker_of_corner_id(ids[is_m])):
        quad = marker_corner_ids(np.array([m]))[0]
        if all(int(f) in known for f in quad):
            pts = marker_map.corners_target([int(f) for f in quad])[:, 0]
            pos.update({int(f): p - pts.mean(axis=0) for f, p in zip(quad, pts, strict=True)})
    for k in np.flatnonzero(is_m):
        out[k] = pos.get(int(ids[k]), 0.0)
    return out


def determines_marker_corner_scale(feature_ids: Any) -> bool:
    """True when features (an iterable of per-image id arrays of a ``features: both`` map) hold saddle corners and
    marker corners: the saddle corners carry the board's scale, so the marker-corner scale is determined (with
    marker corners alone it would rest on the marker pitch only, and solvers hold it at 1)."""
    ids = [np.asarray(i, int).ravel() for i in feature_ids]
    ids_a = np.concatenate(ids) if ids else np.zeros(0, int)
    is_m = is_marker_corner_id(ids_a)
    return bool(is_m.any() and (~is_m).any())


def scaled_marker_map(marker_map: Any, scale: float) -> Any:
    """``marker_map`` (a ``features: both`` map) with every marker corner moved to ``centre + scale * (corner -
    centre)`` (:func:`marker_corner_offsets`); the map itself for ``scale == 1`` or a map without marker corners.
    Predictions of a solve that estimated the marker-corner scale use it."""
    from dataclasses import replace

    if float(scale) == 1.0 or not is_marker_corner_id(np.asarray(marker_map.ids, int)).any():
        return marker_map
    ids = marker_map.ids
    off = marker_corner_offsets(marker_map, ids)
    poses = {}
    for i, d in zip(ids, off, strict=True):
        T = np.array(marker_map.T_target_marker[i], float)
        T[:3, 3] += (float(scale) - 1.0) * d
        poses[i] = T
    return replace(marker_map, T_target_marker=poses)


def has_both_features(target: Any) -> bool:
    """True for a ChArUco board observed through saddle corners and marker corners together (``features: both``,
    and ``features: auto``, whose detections and map are those of ``both``)."""
    return getattr(target, "kind", "") == "charuco" and getattr(target, "features", None) in (BoardFeatures.BOTH,
                                                                                              BoardFeatures.AUTO)


def chooses_features(target: Any) -> bool:
    """True for a ChArUco board whose features are chosen by cross-validation (``features: auto``: saddle corners
    alone or with the marker corners)."""
    return getattr(target, "kind", "") == "charuco" and getattr(target, "features", None) is BoardFeatures.AUTO


def _from_dict(cls: type, data: Any, where: str, error: type[Exception], kind: str,
               required: tuple[str, ...], optional: tuple[str, ...] = ()) -> Any:
    if not isinstance(data, dict):
        raise error(f"{where}: expected a mapping with {', '.join(required)}; got {data!r}")
    if data.get("type", kind) != kind:
        raise error(f"{where}.type: expected {kind!r}, got {data.get('type')!r}")
    missing = [k for k in required if k not in data]
    if missing:
        raise error(f"{where}: missing key(s) {missing}")
    validate.allowed_keys(data, (*required, *optional, "type"), f"{where} ({kind} board)", error)
    values = {k: _read_board_value(k, data[k], f"{where}.{k}", error) for k in (*required, *optional) if k in data}
    try:
        return cls(**values)
    except (InputError, TypeError, ValueError, OverflowError) as exc:
        raise error(f"{where}: {exc}") from None


BOARD_TYPES = {"charuco": CharucoBoardSpec, "aruco-grid": GridBoardSpec, "chessboard": ChessboardSpec,
               "circle-grid": CircleGridSpec}


def _read_board_value(key: str, value: Any, where: str, error: type[Exception]) -> Any:
    """One board key read by :mod:`fgcal.validate`: side counts, ids, lengths [m], the dictionary name."""
    if key in ("squares_x", "squares_y", "markers_x", "markers_y", "rows", "cols"):
        return validate.count(value, where, error, high=MAX_BOARD_SIDE)
    if key == "first_id":
        return validate.integer(value, where, error, low=0, high=validate.MAX_COUNT)
    if key in ("dictionary", "layout"):
        return validate.text(value, where, error, max_len=64)
    if key in ("square_length", "marker_length", "marker_separation", "spacing", "diameter", "origin_diameter"):
        return validate.length(value, where, error)
    return value


def board_spec_from_dict(data: dict, where: str = "target", error: type[Exception] = InputError) -> BoardSpec:
    """A target board from a mapping whose ``type`` is ``charuco``, ``aruco-grid``, ``chessboard`` or
    ``circle-grid``. A circle grid whose orientation an image cannot tell (symmetric; asymmetric with an even
    number of rows) is refused: a pose turned by 180° would be solved silently. (Intrinsics do not need the
    orientation: ``calibration_board`` takes any circle grid through :meth:`CircleGridSpec.from_dict`.)"""
    kind = validate.kind(data.get("type") if isinstance(data, dict) else None, tuple(BOARD_TYPES), f"{where}.type",
                         error)
    spec = BOARD_TYPES[kind].from_dict(data, where, error)
    why = spec.ambiguity() if isinstance(spec, CircleGridSpec) else None
    if why:
        raise error(f"{where}: {why}; as a target use layout modified (origin dot) or asymmetric with an odd "
                    "number of rows (a symmetric grid can still calibrate intrinsics: calibration_board)")
    return spec


def _kabsch(points: np.ndarray, local: np.ndarray) -> np.ndarray:
    """T (4, 4) with points ≈ R · local + t (rows), least squares."""
    from fgcal.kinematics.lie import kabsch

    return kabsch(points, local)


def board_target(board: BoardSpec) -> Any:
    """The rigid :class:`~fgcal.vision.targets.MarkerMap` of a board, in OpenCV's board frame.

    Point boards (chessboard, ChArUco with ``features: corners``, circle grids): one feature per inner corner or
    circle centre, id as the detector numbers them, P = 1 point (the corner itself). Marker boards (ArUco grid,
    ChArUco with ``features: markers``): one feature per marker, its pose fitted to the board's 4 corners (marker frame
    of docs/conventions.md: z out of the printed face, i.e. rotated 180° about x from the board frame).
    ``marker_length`` of a point target is the square side or circle spacing (a size scale only).
    """
    from fgcal.vision.targets import MarkerMap, marker_corners_local

    if has_both_features(board):
        poses = {}
        m_ids, m_corners = board.marker_corners_board()
        points = [*enumerate(board.corners_board()),
                  *zip(marker_corner_ids(m_ids).ravel().tolist(), m_corners.reshape(-1, 3), strict=True)]
        for i, c in points:
            T = np.eye(4)
            T[:3, 3] = c
            poses[int(i)] = T
        return MarkerMap(board.dictionary, board.square_length, poses, 0, points_local=np.zeros((1, 3)), rigid=True)
    if is_point_board(board):
        corners = board.corners_board()
        poses = {}
        for i, c in enumerate(corners):
            T = np.eye(4)
            T[:3, 3] = c
            poses[i] = T
        scale = board.spacing if isinstance(board, CircleGridSpec) else board.square_length
        return MarkerMap(board.dictionary, scale, poses, 0, points_local=np.zeros((1, 3)), rigid=True)
    ids, corners = board.marker_corners_board()
    local = marker_corners_local(board.marker_length)
    poses = {int(i): _kabsch(c, local) for i, c in zip(ids, corners, strict=True)}
    return MarkerMap(board.dictionary, board.marker_length, poses, int(ids[0]), rigid=True)
