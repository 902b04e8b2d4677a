"""One camera's intrinsics (K and distortion) from board views: the choice of views that cover
the image, OpenCV's ``calibrateCamera``, and the views it fits badly.

Pixels: (0, 0) is the centre of the top-left pixel; distortion is OpenCV's
``(k1, k2, p1, p2, k3)``, k3 held at 0 unless asked for (a handful of views cannot pin it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from tracker.camera.board_detection import BoardView
from tracker.camera.boards import Board
from tracker.errors import CalibrationError

#: The image is cut into COVERAGE_CELLS x COVERAGE_CELLS cells for choosing views that cover it.
COVERAGE_CELLS = 8
#: Default most views given to calibrateCamera (its cost grows with the views, the gain does not).
MAX_VIEWS = 40
#: Fewest views a camera's intrinsics are fitted from.
MIN_VIEWS = 3
#: A view whose RMS exceeds this many times the median view's (and 1 px) is dropped, and the
#: camera fitted again without it (a misdetected or moving board).
OUTLIER_FACTOR = 3.0


@dataclass(frozen=True)
class Intrinsics:
    """One camera's fitted intrinsics.

    Attributes:
        K: (3, 3) ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, pixels.
        dist: (5,) ``(k1, k2, p1, p2, k3)``.
        size: image ``(width, height)``, pixels.
        rms_px: RMS reprojection error over the used views' corners, pixels.
        used: indices (into the views given) of the views fitted.
        view_rms_px: (len(used),) RMS per used view, pixels.
        dropped: indices of the views dropped as badly fitted (``OUTLIER_FACTOR``).
        rvecs, tvecs: (len(used), 3) board -> camera pose per used view (Rodrigues, metres).
    """

    K: np.ndarray
    dist: np.ndarray
    size: tuple[int, int]
    rms_px: float
    used: tuple[int, ...]
    view_rms_px: np.ndarray
    dropped: tuple[int, ...]
    rvecs: np.ndarray
    tvecs: np.ndarray


def _cells(view: BoardView, size: tuple[int, int]) -> set[int]:
    w, h = size
    cx = np.clip((view.corners_px[:, 0] + 0.5) * COVERAGE_CELLS // w, 0, COVERAGE_CELLS - 1).astype(int)
    cy = np.clip((view.corners_px[:, 1] + 0.5) * COVERAGE_CELLS // h, 0, COVERAGE_CELLS - 1).astype(int)
    return set((cy * COVERAGE_CELLS + cx).tolist())


def select_views(views: Sequence[BoardView], size: tuple[int, int], max_views: int = MAX_VIEWS) -> list[int]:
    """Up to ``max_views`` views that together cover the image, chosen greedily.

    Each round takes the view whose corners fall in the cells (of a ``COVERAGE_CELLS``-square
    grid over the image) least covered so far: score = sum over its cells of
    ``1 / (1 + views already in the cell)``; ties go to the earlier view.

    Returns:
        indices into ``views``, in the order chosen.
    """
    if len(views) <= max_views:
        return list(range(len(views)))
    cells = [_cells(v, size) for v in views]
    count = np.zeros(COVERAGE_CELLS * COVERAGE_CELLS)
    chosen: list[int] = []
    left = set(range(len(views)))
    while left and len(chosen) < max_views:
        best = max(sorted(left), key=lambda i: sum(1.0 / (1.0 + count[c]) for c in cells[i]))
        chosen.append(best)
        left.remove(best)
        for c in cells[best]:
            count[c] += 1
    return chosen


def coverage(views: Sequence[BoardView], size: tuple[int, int]) -> float:
    """Fraction of the ``COVERAGE_CELLS``-square grid's cells holding a corner of some view."""
    cells = set().union(*(_cells(v, size) for v in views)) if views else set()
    return len(cells) / COVERAGE_CELLS**2


def _fit(board: Board, views: Sequence[BoardView], size, flags: int):
    obj = [np.ascontiguousarray(board.object_points[v.ids], np.float32) for v in views]
    img = [np.ascontiguousarray(v.corners_px, np.float32) for v in views]
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
        obj, img, tuple(size), None, None, flags=flags, criteria=crit
    )
    errs = []
    for o, i, r, t in zip(obj, img, rvecs, tvecs, strict=True):
        p = cv2.projectPoints(o, r, t, K, dist)[0].reshape(-1, 2)
        errs.append(float(np.sqrt(np.mean(np.sum((p - i) ** 2, axis=1)))))
    return float(rms), K, np.asarray(dist, float).ravel(), np.array(errs), rvecs, tvecs


def calibrate_intrinsics(
    board: Board,
    views: Sequence[BoardView],
    size: tuple[int, int],
    camera: str = "camera",
    max_views: int = MAX_VIEWS,
    fit_k3: bool = False,
) -> Intrinsics:
    """K and distortion of one camera from its board views.

    Args:
        board: the board the views show.
        views: the camera's accepted views (``detect_board``).
        size: image ``(width, height)``, pixels.
        camera: the camera's name, for errors.
        max_views: most views fitted (``select_views`` picks them).
        fit_k3: also fit k3 (worth it with many views of a wide-angle lens).

    Raises:
        CalibrationError: fewer than ``MIN_VIEWS`` views, or a fit that fails or is not finite.
    """
    if len(views) < MIN_VIEWS:
        raise CalibrationError(
            f"camera {camera!r}: {len(views)} usable board view(s), at least {MIN_VIEWS} are needed "
            "(more images of the board, tilted and across the whole image)"
        )
    flags = 0 if fit_k3 else cv2.CALIB_FIX_K3
    used = select_views(views, size, max_views)
    dropped: list[int] = []
    try:
        rms, K, dist, errs, rvecs, tvecs = _fit(board, [views[i] for i in used], size, flags)
        bad = [k for k, e in enumerate(errs) if e > max(1.0, OUTLIER_FACTOR * np.median(errs))]
        if bad and len(used) - len(bad) >= MIN_VIEWS:
            dropped = [used[k] for k in bad]
            used = [u for k, u in enumerate(used) if k not in bad]
            rms, K, dist, errs, rvecs, tvecs = _fit(board, [views[i] for i in used], size, flags)
    except cv2.error as e:
        raise CalibrationError(f"camera {camera!r}: OpenCV's calibrateCamera failed ({e.err})") from None
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(dist)) and np.isfinite(rms)) or K[0, 0] <= 0:
        raise CalibrationError(f"camera {camera!r}: the intrinsics fit diverged (views too alike or too few)")
    K[0, 1] = 0.0
    return Intrinsics(
        K=K,
        dist=np.pad(dist[:5], (0, max(0, 5 - dist.size))),
        size=(int(size[0]), int(size[1])),
        rms_px=rms,
        used=tuple(used),
        view_rms_px=errs,
        dropped=tuple(dropped),
        rvecs=np.array(rvecs, float).reshape(-1, 3),
        tvecs=np.array(tvecs, float).reshape(-1, 3),
    )
