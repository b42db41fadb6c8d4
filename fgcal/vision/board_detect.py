"""Board detection in one grey image: chessboard saddle corners, ChArUco corners, circle-grid centres.

Each board kind has a cascade of methods (:data:`BOARD_METHODS`): a fast first try, then stronger (slower)
searches only on the images where it fails. Which method found the board is returned with it
(:class:`BoardDetection`), and one method can be forced (``method=``; dataset.yaml ``detection: {method}``).
docs/targets.md "Detection cascade" has the methods and the measured speed / accuracy.

- chessboard: ``classic`` (``findChessboardCorners`` with ``FAST_CHECK``), ``sb``
  (``findChessboardCornersSB``, ``NORMALIZE_IMAGE``), ``sb-exhaustive`` (+ ``EXHAUSTIVE | ACCURACY``); the
  corners of every method are refined alike (:func:`refine_saddles`) and put in id order
  (:func:`orient_chessboard`);
- charuco: ``charuco`` (``CharucoDetector``, OpenCV's defaults), ``charuco-refine`` (refined marker search,
  wider adaptive thresholds, smaller markers);
- circle-grid: ``grid`` (``findCirclesGrid``), ``clustering`` (+ ``CALIB_CB_CLUSTERING``), ``blobs-relaxed``
  (a blob detector with wider thresholds and fewer shape filters); ids by the grid's geometry and, for the
  modified grid, its origin dot (:func:`order_circle_grid`); with a camera the centres' perspective bias is
  removed (:mod:`fgcal.vision.circle_centres`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from fgcal.errors import InputError
from fgcal.validate import AUTO, parse_auto
from fgcal.vision.camera import Camera
from fgcal.vision.circle_centres import correct_circle_centres

#: the detection cascade of each board kind, in the order tried by ``method="auto"``
BOARD_METHODS = {
    "chessboard": ("classic", "sb", "sb-exhaustive"),
    "charuco": ("charuco", "charuco-refine"),
    "circle-grid": ("grid", "clustering", "blobs-relaxed"),
}
#: circle centres: ``conic`` removes the perspective bias (needs the camera), ``blob`` keeps the blob centroids
CIRCLE_CENTRES = ("conic", "blob")

_SB_FLAGS = {"sb": cv2.CALIB_CB_NORMALIZE_IMAGE,
             "sb-exhaustive": cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY}
_CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
#: saddle refinement: Gaussian pre-smoothing [px], half window as a fraction of the corner spacing, its bounds
_SADDLE_SMOOTH_PX = 1.0
_SADDLE_WINDOW = (0.45, 2, 20)
#: a found grid (chessboard, circle grid) whose second differences exceed this fraction of the spacing is
#: refused: points in the wrong places
_MAX_IRREGULARITY = 0.3


def board_methods(board: Any) -> tuple[str, ...]:
    """The detection methods of a board kind, in cascade order (empty for marker boards)."""
    if getattr(board, "features", "markers") == "markers":
        return ()
    return BOARD_METHODS.get(board.kind, ())


def check_board_method(board: Any, method: Any, where: str = "detection.method",
                       error: type[Exception] = InputError) -> str:
    """``"auto"`` (the cascade) or one of the board's methods; ``error`` naming ``where`` otherwise."""
    names = board_methods(board)
    if parse_auto(method) is AUTO:
        return AUTO.value
    if not names:
        raise error(f"{where}: {method!r} applies to point boards (chessboard, charuco corners, circle-grid); "
                    f"a {getattr(board, 'kind', 'marker-map')} target has only 'auto'")
    if method not in names:
        raise error(f"{where}: expected 'auto' or one of {list(names)} for a {board.kind}, got {method!r}")
    return str(method)


@dataclass(frozen=True)
class BoardDetection:
    """The point features of a board found in one image.

    Attributes:
        ids: (k,) feature ids (saddle corner or circle id); corners_px: (k, 1, 2) their pixels [px].
        reason: None when found, else why not (every method's reason when they differ).
        method: the method that found the board ("" when none did); tried: the methods run, in order.
    """

    ids: np.ndarray
    corners_px: np.ndarray
    reason: str | None
    method: str = ""
    tried: tuple[str, ...] = field(default=())

    @property
    def found(self) -> bool:
        return self.reason is None


def _empty(reason: str, method: str = "", tried: tuple[str, ...] = ()) -> BoardDetection:
    return BoardDetection(np.zeros(0, np.int32), np.zeros((0, 1, 2)), reason, method, tried)


class BoardDetector:
    """Detects one board in grey images; holds OpenCV's detector objects (one per thread).

    Args:
        board: a chessboard, ChArUco (``features: corners``) or circle-grid spec (:mod:`fgcal.vision.boards`).
        method: ``"auto"`` (the cascade :data:`BOARD_METHODS`) or one method.
        camera: circle grids: the intrinsics for the perspective correction (None: blob centres).
        circle_centres: ``"conic"`` (default; corrected when a camera is given) or ``"blob"``.
    """

    def __init__(self, board: Any, method: str = "auto", camera: Camera | None = None,
                 circle_centres: str = "conic") -> None:
        if not board_methods(board):
            raise InputError(f"BoardDetector needs a point board (chessboard, charuco corners, circle-grid), got "
                             f"{getattr(board, 'kind', type(board).__name__)}")
        if circle_centres not in CIRCLE_CENTRES:
            raise InputError(f"circle_centres must be one of {list(CIRCLE_CENTRES)}, got {circle_centres!r}")
        self.board = board
        auto = parse_auto(check_board_method(board, method)) is AUTO
        self.methods = board_methods(board) if auto else (method,)
        self.camera = camera
        self.circle_centres = circle_centres
        self._cv: dict[str, Any] = {}

    def detect(self, image: np.ndarray) -> BoardDetection:
        """Run the methods in order until one finds the board; the features in id order."""
        img = np.asarray(image)
        if img.ndim != 2 or img.dtype != np.uint8 or img.size == 0:
            raise InputError(f"board detection needs a non-empty uint8 grey image, got {img.dtype} {img.shape}")
        find = {"chessboard": self._chessboard, "charuco": self._charuco, "circle-grid": self._circle_grid}
        tried: list[str] = []
        reasons: dict[str, str] = {}
        for method in self.methods:
            tried.append(method)
            ids, px, why, final = find[self.board.kind](img, method)
            if why is None:
                return BoardDetection(ids, px.reshape(-1, 1, 2), None, method, tuple(tried))
            reasons[method] = why
            if final:       # the board was found but cannot be used (e.g. orientation undecided): stop
                return _empty(why, method, tuple(tried))
        # one reason when every method failed alike, else each method's
        texts = set(reasons.values())
        reason = texts.pop() if len(texts) == 1 else "; ".join(f"{m}: {w}" for m, w in reasons.items())
        return _empty(reason, "", tuple(tried))

    # ---- chessboards -------------------------------------------------------------------------------------
    def _chessboard(self, img: np.ndarray, method: str) -> tuple[np.ndarray, np.ndarray, str | None, bool]:
        cols, rows = self.board.pattern_size
        if method == "classic":
            found, c = cv2.findChessboardCorners(img, (cols, rows), flags=_CLASSIC_FLAGS)
        else:
            found, c = cv2.findChessboardCornersSB(img, (cols, rows), flags=_SB_FLAGS[method])
        if not found or c is None:
            return *_no_points(), "chessboard not found (the whole board must be in view)", False
        grid = refine_saddles(img, np.asarray(c, float).reshape(rows, cols, 2))
        if grid is None or grid_irregularity(grid) > _MAX_IRREGULARITY:
            return *_no_points(), f"chessboard corners of {method} are not a regular grid", False
        grid, why = orient_chessboard(img, grid)
        if grid is None:
            return *_no_points(), why, True
        return np.arange(rows * cols, dtype=np.int32), grid.reshape(-1, 2), None, False

    # ---- ChArUco -----------------------------------------------------------------------------------------
    def _charuco(self, img: np.ndarray, method: str) -> tuple[np.ndarray, np.ndarray, str | None, bool]:
        if method not in self._cv:
            self._cv[method] = _charuco_detector(self.board, refined=method == "charuco-refine")
        cc, ci, _, _ = self._cv[method].detectBoard(img)
        if ci is None or len(ci) == 0:
            return *_no_points(), "no ChArUco corners", False
        return np.asarray(ci, np.int32).ravel(), np.asarray(cc, float).reshape(-1, 2), None, False

    # ---- circle grids ------------------------------------------------------------------------------------
    def _circle_grid(self, img: np.ndarray, method: str) -> tuple[np.ndarray, np.ndarray, str | None, bool]:
        b = self.board
        if method not in self._cv:
            self._cv[method] = _blob_detector(relaxed=method == "blobs-relaxed")
        centres = _find_circle_grid(img, b, self._cv[method], clustering=method != "grid")
        if centres is None:
            return *_no_points(), "circle grid not found (the whole grid must be in view)", False
        px, why = order_circle_grid(b, centres, _corner_dot_sizes(img, centres) if b.layout == "modified" else None)
        if px is None:
            return *_no_points(), why, True
        if grid_irregularity(px.reshape(b.rows, b.cols, 2), 2 if b.layout == "asymmetric" else 1) > _MAX_IRREGULARITY:
            return *_no_points(), f"circle grid of {method} is not a regular grid (dots in the wrong places)", False
        px = refine_circle_centres(img, b, px)
        if self.camera is not None and self.circle_centres == "conic":
            px = correct_circle_centres(px, b.corners_board(), b.radii(), self.camera).centres_px
        return np.arange(len(px), dtype=np.int32), px, None, False


def _find_circle_grid(img: np.ndarray, board: Any, blobs: cv2.SimpleBlobDetector, clustering: bool
                      ) -> np.ndarray | None:
    """findCirclesGrid's (r, c, 2) centres (OpenCV's order; a symmetric grid also tried transposed), or None."""
    flags = cv2.CALIB_CB_ASYMMETRIC_GRID if board.layout == "asymmetric" else cv2.CALIB_CB_SYMMETRIC_GRID
    if clustering:
        flags |= cv2.CALIB_CB_CLUSTERING
    patterns = [(board.cols, board.rows)]
    if board.layout != "asymmetric" and board.rows != board.cols:
        patterns.append((board.rows, board.cols))
    for size in patterns:
        found, c = cv2.findCirclesGrid(img, size, flags=flags, blobDetector=blobs)
        if found and c is not None and len(c) == board.rows * board.cols:
            return np.asarray(c, float).reshape(size[1], size[0], 2)
    return None


def detect_board(image: np.ndarray, board: Any, method: str = "auto", camera: Camera | None = None
                 ) -> BoardDetection:
    """One image's board features (a :class:`BoardDetector` made for this call; reuse one for many images)."""
    return BoardDetector(board, method, camera).detect(image)


def _no_points() -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(0, np.int32), np.zeros((0, 2))


def refine_saddles(img: np.ndarray, grid_px: np.ndarray) -> np.ndarray | None:
    """Saddle corners of a found chessboard (rows, cols, 2) refined by ``cv2.cornerSubPix``, or None.

    The image is smoothed by a Gaussian of 1 px first (a saddle of two crossing edges stays where it is under
    a point-symmetric blur, the noise of the gradients drops) and the half window is 0.45 of the smallest
    corner spacing (2..20 px), smaller for a corner near the image border (the window stays inside; a corner
    within 4 px of the border keeps the finder's position). Measured on renders (docs/targets.md). None when
    a corner moves by more than half the spacing (not a saddle under the start: a wrong grid; SB's corners of
    a board seen at ~70° were 4.6 px off on a render, a third of their 14 px spacing, and refined to 0.04 px).
    """
    g = np.asarray(grid_px, float)
    spacing = min(float(np.linalg.norm(np.diff(g, axis=1), axis=-1).min()) if g.shape[1] > 1 else np.inf,
                  float(np.linalg.norm(np.diff(g, axis=0), axis=-1).min()) if g.shape[0] > 1 else np.inf)
    frac, lo, hi = _SADDLE_WINDOW
    half = int(np.clip(frac * spacing, lo, hi))
    smooth = cv2.GaussianBlur(img, (0, 0), _SADDLE_SMOOTH_PX)
    flat = g.reshape(-1, 2)
    h, w = img.shape
    # a window reaching past the image border biases the fit: shrink it per corner (below lo: not refined)
    room = np.floor(np.minimum.reduce([flat[:, 0], flat[:, 1], w - 1 - flat[:, 0], h - 1 - flat[:, 1]])) - 2
    sizes = np.minimum(half, room).astype(int)
    out = flat.copy()
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 0.0005)
    for size in np.unique(sizes[sizes >= lo]):
        sel = sizes == size
        start = flat[sel].reshape(-1, 1, 2).astype(np.float32)
        out[sel] = cv2.cornerSubPix(smooth, start, (int(size), int(size)), (-1, -1), criteria).reshape(-1, 2)
    out = out.reshape(g.shape)
    if not np.all(np.isfinite(out)) or np.linalg.norm(out - g, axis=-1).max() > spacing / 2:
        return None
    return out


def _patch_mean(img: np.ndarray, xy: np.ndarray, half: int = 1) -> float:
    x, y = int(round(xy[0])), int(round(xy[1]))
    h, w = img.shape
    patch = img[max(0, y - half): min(h, y + half + 1), max(0, x - half): min(w, x + half + 1)]
    return float(patch.mean()) if patch.size else float("nan")


def orient_chessboard(image: np.ndarray, grid_px: np.ndarray) -> tuple[np.ndarray | None, str]:
    """Put a found chessboard's (rows, cols, 2) corners into the board's id order (docs/targets.md).

    1. Handedness: board x (along a row) and y (down the columns) must appear clockwise in the image
       (y down), as for a board seen from its printed side; otherwise the columns are reversed.
    2. Colour: the square between corners (0, 0) and (1, 1) is black on the board (square (1, 1) of a board
       whose top-left square is black); if it is the brighter of it and its right neighbour, the order is
       turned by 180°. This is unambiguous only because the board has one odd and one even side.

    Returns the re-ordered grid, or None and a reason when the colour test cannot decide.
    """
    g = np.asarray(grid_px, float)
    a, b = g[0, 1] - g[0, 0], g[1, 0] - g[0, 0]
    if a[0] * b[1] - a[1] * b[0] < 0:
        g = g[:, ::-1]
    if g.shape[1] < 3:
        return None, "chessboard has fewer than 3 inner corners per row: orientation undecidable"

    def centre(r: int, c: int) -> np.ndarray:
        return g[r: r + 2, c: c + 2].reshape(-1, 2).mean(axis=0)

    dark, light = _patch_mean(image, centre(0, 0)), _patch_mean(image, centre(0, 1))
    if not abs(dark - light) > 0.1 * max(float(np.ptp(image)), 1.0):
        return None, f"chessboard orientation undecided (square contrast {abs(dark - light):.0f} grey levels)"
    if dark > light:
        g = g[::-1, ::-1]
    return g, ""


def _charuco_detector(board: Any, refined: bool) -> cv2.aruco.CharucoDetector:
    """OpenCV's ChArUco detector: defaults, or (``refined``) a wider marker search with marker refinement."""
    cv_board = board.to_cv()
    if not refined:
        return cv2.aruco.CharucoDetector(cv_board)
    params = cv2.aruco.DetectorParameters()
    params.adaptiveThreshWinSizeMax = 53
    params.adaptiveThreshWinSizeStep = 4
    params.minMarkerPerimeterRate = 0.015
    params.minMarkerDistanceRate = 0.05
    charuco = cv2.aruco.CharucoParameters()
    charuco.tryRefineMarkers = True
    return cv2.aruco.CharucoDetector(cv_board, charuco, params, cv2.aruco.RefineParameters())


def _blob_detector(relaxed: bool) -> cv2.SimpleBlobDetector:
    """Dark blobs: OpenCV's default blob detector, or (``relaxed``) wider thresholds and fewer shape filters."""
    p = cv2.SimpleBlobDetector_Params()
    if relaxed:
        p.minThreshold, p.maxThreshold, p.thresholdStep = 5, 250, 5
        p.minRepeatability = 2
        p.minArea, p.maxArea = 9, 40000
        p.filterByInertia, p.filterByConvexity = False, True
        p.minConvexity = 0.8
    else:
        p.maxArea = 20000   # (1e5 makes findCirclesGrid fail on grids it finds with 20000, OpenCV 5.1)
    p.filterByColor, p.blobColor = True, 0
    return cv2.SimpleBlobDetector_create(p)


def _corner_dot_sizes(img: np.ndarray, grid_px: np.ndarray) -> np.ndarray:
    """(rows, cols) sqrt of the dark area [px] of the dots at the grid's four corners and their row / column
    neighbours (NaN elsewhere): Otsu's threshold in a round window reaching 0.9 of the way to the nearest other
    dot, the connected dark region under the centre. Enough to find the modified grid's origin dot."""
    g = np.asarray(grid_px, float)
    rows, cols = g.shape[:2]
    out = np.full((rows, cols), np.nan)
    flat = g.reshape(-1, 2)
    wanted = set()
    for r, c in ((0, 0), (0, cols - 1), (rows - 1, 0), (rows - 1, cols - 1)):
        for dr, dc in ((0, 0), (0, 1 if c == 0 else -1), (1 if r == 0 else -1, 0)):
            wanted.add((r + dr, c + dc))
    h, w = img.shape
    for r, c in wanted:
        p = g[r, c]
        d = np.linalg.norm(flat - p, axis=1)
        d[r * cols + c] = np.inf
        rad = 0.9 * float(d.min())
        x0, x1 = int(max(p[0] - rad, 0)), int(min(p[0] + rad + 1, w))
        y0, y1 = int(max(p[1] - rad, 0)), int(min(p[1] + rad + 1, h))
        if x1 - x0 < 3 or y1 - y0 < 3:
            continue
        patch = img[y0:y1, x0:x1]
        yy, xx = np.mgrid[y0:y1, x0:x1]
        inside = ((xx - p[0]) ** 2 + (yy - p[1]) ** 2 <= rad * rad).astype(np.uint8)
        thr, _ = cv2.threshold(patch[inside > 0].reshape(-1, 1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        dark = ((patch <= thr) & (inside > 0)).astype(np.uint8)
        _, labels = cv2.connectedComponents(dark, connectivity=8)
        label = labels[int(np.clip(round(p[1]) - y0, 0, y1 - y0 - 1)), int(np.clip(round(p[0]) - x0, 0, x1 - x0 - 1))]
        if label:
            out[r, c] = np.sqrt(float((labels == label).sum()))
    return out


#: samples across the window of a dot (an n x n grid over the disc's bounding square) in refine_circle_centres
_DOT_SAMPLES = 40


def refine_circle_centres(img: np.ndarray, board: Any, centres_px: np.ndarray, iterations: int = 3
                          ) -> np.ndarray:
    """(N, 2) centres of the dots of a circle grid [px], from their (N, 2) approximate centres in id order.

    The blob detector's centres average contours over thresholds and are off by up to several px where a
    dot's group picks up a neighbouring contour. Here each dot's weight ``clip((mid - I) / (mid - black), 0,
    1)`` (black, white: the 2nd and 90th percentiles of its window, mid halfway) is averaged over a window
    that is the image of a disc on the board reaching to 1 px short of the nearest neighbour dot (mapped by
    an affine fit of the board to the dot's neighbours, so steep views get elongated windows; sampled
    bilinearly on a grid that is uniform in the image because the map is affine). The image of a dot (an
    ellipse) under an isotropic blur is point-symmetric about the ellipse centre, so is any function of its
    grey values: the weighted mean is the ellipse centre, whatever the blur, and pixels brighter than
    ``mid`` (the sheet and its shading) do not count. Repeated ``iterations`` times from the new centres.
    """
    c = np.asarray(centres_px, float).reshape(-1, 2).copy()
    xy = board.corners_board()[:, :2]
    d_board = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    np.fill_diagonal(d_board, np.inf)
    reach = (d_board - board.radii()[None, :]).min(axis=1)        # to the nearest neighbour's edge [m]
    nb = np.column_stack([np.arange(len(c)), np.argsort(d_board, axis=1)[:, :8]])   # each dot + 8 nearest
    X = np.concatenate([xy[nb] - xy[:, None, :], np.ones(nb.shape + (1,))], axis=-1)  # (N, 9, 3)
    XtX = np.transpose(X, (0, 2, 1)) @ X
    A = np.linalg.solve(XtX, np.transpose(X, (0, 2, 1)) @ c[nb])  # (N, 3, 2): affine fit per dot
    J = np.transpose(A[:, :2, :], (0, 2, 1))                       # board m -> image px near each dot
    scale = np.sqrt(np.abs(np.linalg.det(J)))
    ok = scale > 0
    rho = np.where(ok, reach - 1.0 / np.where(ok, scale, 1.0), 0.0)   # 1 px short of the neighbour's edge
    t = (np.arange(_DOT_SAMPLES) + 0.5) / _DOT_SAMPLES * 2 - 1
    unit = np.stack(np.meshgrid(t, t), axis=-1).reshape(-1, 2)
    unit = unit[(unit**2).sum(axis=1) <= 1]                         # (m, 2) the unit disc
    offsets = (unit[None] @ np.transpose(J, (0, 2, 1))) * rho[:, None, None]  # (N, m, 2) [px]
    grey = img.astype(np.float32)
    for _ in range(int(iterations)):
        pos = (c[:, None, :] + offsets).astype(np.float32)
        vals = cv2.remap(grey, pos[..., 0], pos[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        white, black = np.percentile(vals, (90, 2), axis=1)
        mid = 0.5 * (white + black)
        usable = ok & (white - black > 0)
        wgt = np.clip((mid[:, None] - vals) / np.where(usable, mid - black, 1.0)[:, None], 0.0, 1.0)
        total = wgt.sum(axis=1)
        new = (wgt[..., None] * pos).sum(axis=1) / np.where(total > 0, total, 1.0)[:, None]
        c = np.where((usable & (total > 0))[:, None], new, c)
    return c


def grid_irregularity(grid_px: np.ndarray, row_step: int = 1) -> float:
    """Largest second difference of a (rows, cols, 2) grid of points along rows and columns / the local spacing.

    A regular grid seen in perspective (and through a lens) has small second differences (< 0.1 of the
    spacing); a point in the wrong place gives about 0.5-1. ``row_step``: the rows that line up (2 for an
    asymmetric circle grid, whose odd rows are shifted).
    """
    g = np.asarray(grid_px, float)
    out = 0.0
    s = int(row_step)
    for second, first in ((g[:, 2:] - 2 * g[:, 1:-1] + g[:, :-2], g[:, 1:] - g[:, :-1]),
                          (g[2 * s:] - 2 * g[s:-s] + g[:-2 * s], g[s:] - g[:-s])):
        if second.size:
            spacing = float(np.median(np.linalg.norm(first, axis=-1)))
            out = max(out, float(np.linalg.norm(second, axis=-1).max()) / max(spacing, 1e-9))
    return out


def _grid_orders(rows: int, cols: int, shape: tuple[int, int]) -> list[np.ndarray]:
    """Index arrays that read a found (shape) grid of centres as (rows, cols): flips, and transposes."""
    idx = np.arange(shape[0] * shape[1]).reshape(shape)
    bases = [idx] if shape == (rows, cols) else []
    if shape == (cols, rows):
        bases.append(idx.T)
    if rows == cols:
        bases = [idx, idx.T]
    return [b[::sr, ::sc] for b in bases for sr in (1, -1) for sc in (1, -1)]


def order_circle_grid(board: Any, centres_px: np.ndarray, sizes_px: np.ndarray | None = None
                      ) -> tuple[np.ndarray | None, str]:
    """(N, 2) centres in the board's id order from findCirclesGrid's (r, c, 2) grid, or None and a reason.

    Every way of reading the found grid as (rows, cols) (flips, a transpose) is scored by the residual of a
    homography from the board's centres; among those seen from the printed side (board x to y clockwise in
    the image) the best-fitting ones are kept. A symmetric grid leaves a 180° turn (square: 90°) open: the
    modified grid's origin dot decides (``sizes_px``: the dot sizes at the found grid's corners); a
    symmetric grid takes the reading whose x axis points most to the right in the image (its orientation is
    only used for intrinsics, where it does not matter).
    """
    g = np.asarray(centres_px, float)
    flat = g.reshape(-1, 2)
    board_xy = board.corners_board()[:, :2].astype(np.float32)
    cands = []
    for order in _grid_orders(board.rows, board.cols, g.shape[:2]):
        pts = flat[order.ravel()]
        H, _ = cv2.findHomography(board_xy, pts.astype(np.float32), 0)
        if H is None:
            continue
        proj = cv2.perspectiveTransform(board_xy.reshape(-1, 1, 2), H).reshape(-1, 2)
        rms = float(np.sqrt(np.mean(np.sum((proj - pts) ** 2, axis=1))))
        ex, ey = _board_axes_px(H, board)
        if ex[0] * ey[1] - ex[1] * ey[0] > 0:        # clockwise in a y-down image: the printed side
            cands.append((rms, order, ex))
    if not cands:
        return None, "circle grid: no reading of the found grid is seen from the printed side"
    best = min(c[0] for c in cands)
    spacing_px = float(np.median(np.linalg.norm(np.diff(g, axis=1), axis=-1)))
    cands = [c for c in cands if c[0] <= best + 0.05 * spacing_px]
    if board.layout == "modified":
        return _by_origin_dot(board, flat, cands, sizes_px)
    _, order, _ = max(cands, key=lambda c: c[2][0] / (np.linalg.norm(c[2]) + 1e-12))
    return flat[order.ravel()], ""


def _board_axes_px(H: np.ndarray, board: Any) -> tuple[np.ndarray, np.ndarray]:
    """Image directions of board +x and +y at the grid's centre under the homography H (board m -> px)."""
    c = board.corners_board()[:, :2].mean(axis=0)
    d = 0.5 * board.spacing
    pts = np.array([c, c + [d, 0], c + [0, d]], np.float32).reshape(-1, 1, 2)
    p = cv2.perspectiveTransform(pts, H).reshape(-1, 2)
    return p[1] - p[0], p[2] - p[0]


def _by_origin_dot(board: Any, flat: np.ndarray, cands: list, sizes_px: np.ndarray | None
                   ) -> tuple[np.ndarray | None, str]:
    """The reading whose origin-dot position holds the largest dot (relative to its two neighbours)."""
    if sizes_px is None:
        return None, "modified circle grid: no dot sizes to find the origin dot"
    dia = np.asarray(sizes_px, float).ravel()
    o, cols = board.origin_id, board.cols
    best, second, pick = -np.inf, -np.inf, None
    for _, order, _ in cands:
        ids = order.ravel()
        ratio = dia[ids[o]] / np.nanmean([dia[ids[o + 1]], dia[ids[o - cols]]])
        if np.isfinite(ratio) and ratio > best:
            best, second, pick = ratio, best, ids
        elif np.isfinite(ratio) and ratio > second:
            second = ratio
    if pick is None or best < 1.2 or (np.isfinite(second) and best < 1.1 * second):
        return None, (f"modified circle grid: origin dot not found (largest corner blob {best:.2f} x its "
                      "neighbours, need >= 1.2 and clearly above the other corners)")
    return flat[pick], ""
