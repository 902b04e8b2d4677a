"""Finding a calibration board in one image: OpenCV's detectors, sub-pixel corners, and the
rejection of blurred and partial boards.

``detect_board(board, image)`` returns a ``BoardView`` (corner ids and pixels) or a
``Rejection`` saying why the image is not used: ``"no board"`` (none found), ``"partial"``
(a ChArUco board with too few corners, or a board touching the image border) or
``"blurred"`` (the board's edges rise over more than ``max_blur_px`` and more than
``BLUR_FRACTION`` of the corner spacing: a close board's big squares tolerate a wider edge).

Blur is measured as the 10-90 % rise distance of the intensity across the board's square
edges, in pixels, at the midpoints between neighbouring corners (``edge_rise_px``); a sharp
edge rises over 1-2 px, a Gaussian blur of sigma s over about 2.56 s.

Pixels: (0, 0) is the centre of the top-left pixel (OpenCV's corner convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tracker.camera.boards import Board, CharucoBoard, Checkerboard

#: Largest image side the checkerboard search runs at first (larger images are searched
#: downscaled, then the corners refined at full resolution; a miss is searched again at full
#: resolution): findChessboardCorners' cost grows with the area.
SEARCH_SIDE_PX = 1000
#: Corners closer than this to the image border mark a board cut by the border (partial).
BORDER_PX = 4.0
#: Default largest 10-90 % edge rise, pixels, of a board counted as sharp.
MAX_BLUR_PX = 6.0
#: Fraction of the corner spacing an edge may rise over before it counts as blurred.
BLUR_FRACTION = 0.1
#: Default smallest fraction of a ChArUco board's corners for a view to count as whole.
MIN_CORNER_FRACTION = 0.5


@dataclass(frozen=True)
class BoardView:
    """A board found in one image.

    Attributes:
        ids: (N,) int corner ids (rows of ``board.object_points``), increasing.
        corners_px: (N, 2) sub-pixel corner positions, pixels.
        blur_px: the 10-90 % edge rise, pixels (``edge_rise_px``; NaN if not measurable).
    """

    ids: np.ndarray
    corners_px: np.ndarray
    blur_px: float


@dataclass(frozen=True)
class Rejection:
    """An image not used: ``reason`` is ``"no board"``, ``"partial"`` or ``"blurred"`` (and, from a
    calibration folder, ``"missing"``: a gap in its numbered names)."""

    reason: str
    detail: str


def _grey(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image


def _clear_fraction(board: Board) -> float:
    """Fraction of the corner spacing around a corner free of anything but the two squares'
    edges: half a square on a checkerboard, the marker's inset on a ChArUco board."""
    if isinstance(board, CharucoBoard):
        return 0.5 * (1.0 - board.marker_m / board.square_m)
    return 0.5


def _subpixel(grey: np.ndarray, corners: np.ndarray, spacing_px: float, clear: float) -> np.ndarray:
    """cornerSubPix with a half-window of 2/3 of the clear area around a corner (``clear`` of the
    spacing; 2 to 11 px), so no marker edge enters the window."""
    half = int(np.clip(spacing_px * clear * 2.0 / 3.0, 2, 11))
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
    pts = np.ascontiguousarray(corners, np.float32).reshape(-1, 1, 2)
    return cv2.cornerSubPix(grey, pts, (half, half), (-1, -1), crit).reshape(-1, 2).astype(np.float64)


def _neighbour_pairs(ids: np.ndarray, cols: int) -> np.ndarray:
    """(P, 2) indices into ``ids`` of corners next to each other in the grid (row or column)."""
    where = {int(i): k for k, i in enumerate(ids)}
    pairs = []
    for k, i in enumerate(ids):
        i = int(i)
        if (i + 1) % cols and (i + 1) in where:
            pairs.append((k, where[i + 1]))
        if (i + cols) in where:
            pairs.append((k, where[i + cols]))
    return np.array(pairs, int).reshape(-1, 2)


def edge_rise_px(
    grey: np.ndarray, ids: np.ndarray, corners_px: np.ndarray, cols: int, reach: float = 0.35
) -> float:
    """Median 10-90 % intensity rise distance across the square edges between neighbouring
    corners, pixels (NaN without a measurable edge).

    Each profile runs across the edge through the midpoint of two neighbouring corners, over
    +-``reach`` of their spacing (81 bilinear samples).
    """
    pairs = _neighbour_pairs(ids, cols)
    if not len(pairs):
        return float("nan")
    a, b = corners_px[pairs[:, 0]], corners_px[pairs[:, 1]]
    d = b - a
    length = np.linalg.norm(d, axis=1)
    ok = length > 4
    a, d, length = a[ok], d[ok], length[ok]
    if not len(a):
        return float("nan")
    normal = np.column_stack([-d[:, 1], d[:, 0]]) / length[:, None]
    steps = np.linspace(-1.0, 1.0, 81)
    reach = reach * length
    pts = (a + d / 2)[:, None, :] + normal[:, None, :] * (reach[:, None] * steps)[:, :, None]
    prof = cv2.remap(grey.astype(np.float32), pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)  # fmt: skip
    lo, hi = prof.min(axis=1, keepdims=True), prof.max(axis=1, keepdims=True)
    contrast = (hi - lo).ravel()
    good = contrast > 20  # grey levels: a real black/white edge
    if not good.any():
        return float("nan")
    prof = (prof[good] - lo[good]) / (hi[good] - lo[good])
    prof = np.where((prof[:, -1] < prof[:, 0])[:, None], 1.0 - prof, prof)  # all rising
    # the pixels between the 10 % and the 90 % levels, as a distance (robust to a non-monotone tail)
    spacing = (2.0 * reach[good] / (len(steps) - 1))[:, None]
    width = (((prof > 0.1) & (prof < 0.9)) * spacing).sum(axis=1)
    return float(np.median(width))


def _touches_border(corners_px: np.ndarray, size: tuple[int, int], margin: float) -> bool:
    w, h = size
    x, y = corners_px[:, 0], corners_px[:, 1]
    return bool(
        (x < margin).any() or (y < margin).any() or (x > w - 1 - margin).any() or (y > h - 1 - margin).any()
    )


def _orient_checkerboard(grey: np.ndarray, board: Checkerboard, corners: np.ndarray) -> np.ndarray:
    """The corners in the board's own order: rows of corners turning clockwise into columns in
    the image (as the printed side seen from the front does), corner 0 next to a dark outer
    square.

    findChessboardCorners knows neither the board's face nor its colours: its order may be
    mirrored (each row reversed) or turned by a half turn. A mirrored order is turned back by
    the grid's handedness; on a board with cols + rows odd the outer squares at corner 0 and at
    the last corner differ in colour, which tells the half turn (on a symmetric board nothing
    can; left as found).
    """
    g = corners.reshape(board.rows, board.cols, 2)
    a, b = g[0, 1] - g[0, 0], g[1, 0] - g[0, 0]
    if a[0] * b[1] - a[1] * b[0] < 0:  # x cross y points out of the image: seen mirrored
        g = g[:, ::-1]
        corners = g.reshape(-1, 2).copy()
    if board.symmetric:
        return corners

    def outside(c0, c_col, c_row):  # centre of the square diagonally outside corner c0
        return c0 - 0.5 * (c_col - c0) - 0.5 * (c_row - c0)

    first = outside(g[0, 0], g[0, 1], g[1, 0])
    last = outside(g[-1, -1], g[-1, -2], g[-2, -1])
    pts = np.array([first, last], np.float32)
    vals = cv2.remap(grey, pts[:, :1], pts[:, 1:], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if float(vals[0, 0]) > float(vals[1, 0]):  # corner 0's outer square is the lighter one: turned
        return corners[::-1].copy()
    return corners


def _find_checkerboard(grey: np.ndarray, board: Checkerboard) -> np.ndarray | None:
    h, w = grey.shape
    scale = min(1.0, SEARCH_SIDE_PX / max(h, w))
    small = (
        grey
        if scale == 1.0
        else cv2.resize(grey, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
    )
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    found, corners = cv2.findChessboardCorners(small, board.pattern_size, flags=flags)
    if not found and scale != 1.0:  # a board near the border can need the full resolution
        found, corners = cv2.findChessboardCorners(grey, board.pattern_size, flags=flags)
        scale = 1.0
    if not found:
        return None
    corners = corners.reshape(-1, 2).astype(np.float64)
    if scale != 1.0:  # pixel centres: u_full = (u_small + 0.5) / scale - 0.5
        corners = (corners + 0.5) / scale - 0.5
    return corners


def detect_board(
    board: Board,
    image: np.ndarray,
    max_blur_px: float = MAX_BLUR_PX,
    min_corner_fraction: float = MIN_CORNER_FRACTION,
) -> BoardView | Rejection:
    """Find ``board`` in one image (BGR or grey uint8).

    Args:
        board: the board.
        image: (H, W[, 3]) uint8.
        max_blur_px: largest accepted 10-90 % edge rise, pixels (``edge_rise_px``), or
            ``BLUR_FRACTION`` of the corner spacing if that is larger.
        min_corner_fraction: ChArUco: smallest fraction of the corners for a whole view.

    Returns:
        the view, or why the image is rejected.
    """
    grey = _grey(image)
    size = (grey.shape[1], grey.shape[0])
    cols = board.grid_shape[0]
    if isinstance(board, Checkerboard):
        corners = _find_checkerboard(grey, board)
        if corners is None:
            return Rejection("no board", f"no whole {board.cols}x{board.rows} checkerboard found")
        ids = np.arange(board.n_corners)
    else:
        corners, ids = _find_charuco(grey, board)
        if corners is None:
            return Rejection("no board", "no ChArUco corner found")
        if len(ids) < max(6, min_corner_fraction * board.n_corners):
            return Rejection("partial", f"{len(ids)} of {board.n_corners} ChArUco corners")
    spacing = _spacing_px(ids, corners, cols)
    clear = _clear_fraction(board)
    corners = _subpixel(grey, corners, spacing, clear)
    if isinstance(board, Checkerboard):
        corners = _orient_checkerboard(grey, board, corners)
    if _touches_border(corners, size, BORDER_PX):
        return Rejection("partial", f"board corners within {BORDER_PX:g} px of the image border")
    blur = edge_rise_px(grey, ids, corners, cols, reach=0.7 * clear)
    limit = max(max_blur_px, BLUR_FRACTION * spacing)
    if np.isfinite(blur) and blur > limit:
        return Rejection("blurred", f"edges rise over {blur:.1f} px (> {limit:.1f})")
    return BoardView(ids, corners, blur)


def _spacing_px(ids: np.ndarray, corners: np.ndarray, cols: int) -> float:
    pairs = _neighbour_pairs(ids, cols)
    if not len(pairs):
        return 10.0
    return float(np.median(np.linalg.norm(corners[pairs[:, 0]] - corners[pairs[:, 1]], axis=1)))


def _find_charuco(grey: np.ndarray, board: CharucoBoard):
    detector = cv2.aruco.CharucoDetector(board.cv_board)
    corners, ids, _, _ = detector.detectBoard(grey)
    if ids is None or len(ids) == 0:
        return None, None
    ids = ids.ravel().astype(int)
    order = np.argsort(ids)
    return corners.reshape(-1, 2)[order].astype(np.float64), ids[order]
