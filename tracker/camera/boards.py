"""Calibration boards: a checkerboard or a ChArUco board, as the 3-D positions of their corners.

Board frame (OpenCV's): origin at the first inner corner, x along a row of corners, y along a
column, z = x cross y (into the board, away from a camera that faces it); metres. Corner ``i``
of a checkerboard of ``cols x rows`` inner corners is at ``((i % cols) s, (i // cols) s, 0)``;
a ChArUco board's corner ids are OpenCV's (``getChessboardCorners``, the same row-major order,
shifted so that corner 0 is the origin).

``Checkerboard.from_text("4x7", 0.06)`` and ``CharucoBoard.from_text("5x7", 0.04, 0.03,
"DICT_4X4_50")`` read the command line's board descriptions; every error names the flag.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from tracker.errors import OptionError


def _grid(text: str, flag: str, least: int) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX*,]\s*(\d+)\s*", str(text))
    if not m or min(int(m[1]), int(m[2])) < least:
        raise OptionError(flag, f"two integers >= {least} as COLSxROWS (e.g. 4x7)", text)
    return int(m[1]), int(m[2])


def _length(value, flag: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not (np.isfinite(v) and v > 0):
        raise OptionError(flag, "a length in metres > 0 (e.g. 0.06)", value)
    return v


@dataclass(frozen=True)
class Checkerboard:
    """A plain checkerboard.

    Attributes:
        cols: inner corners along a row (OpenCV's pattern width).
        rows: inner corners along a column.
        square_m: side of a square, metres.
    """

    cols: int
    rows: int
    square_m: float

    @classmethod
    def from_text(cls, corners: str, square_m) -> Checkerboard:
        """``"4x7"`` inner corners (``--checkerboard``) and the square side (``--square``, m)."""
        cols, rows = _grid(corners, "--checkerboard", 2)
        if cols == rows:
            raise OptionError("--checkerboard", "a board with different COLS and ROWS (a square one "
                              "has no orientation)", corners)  # fmt: skip
        return cls(cols, rows, _length(square_m, "--square"))

    @property
    def n_corners(self) -> int:
        return self.cols * self.rows

    @property
    def pattern_size(self) -> tuple[int, int]:
        """(cols, rows), OpenCV's ``patternSize``."""
        return self.cols, self.rows

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(cols, rows) of the corner grid: corner ``i`` is at column ``i % cols``, row ``i // cols``."""
        return self.cols, self.rows

    @property
    def symmetric(self) -> bool:
        """True when a half turn maps the board onto itself (cols + rows even): its corner order
        is then ambiguous between views, which the extrinsics cannot accept."""
        return (self.cols + self.rows) % 2 == 0

    @cached_property
    def object_points(self) -> np.ndarray:
        """(n_corners, 3) corner positions, board frame, metres (read-only)."""
        c, r = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        pts = np.column_stack([c.ravel(), r.ravel(), np.zeros(c.size)]) * self.square_m
        pts.flags.writeable = False
        return pts

    def describe(self) -> str:
        return f"checkerboard {self.cols}x{self.rows} inner corners, {self.square_m * 1000:g} mm squares"


@dataclass(frozen=True)
class CharucoBoard:
    """A ChArUco board: a checkerboard whose white squares hold ArUco markers.

    Attributes:
        squares_x: squares along a row.
        squares_y: squares along a column.
        square_m: side of a square, metres.
        marker_m: side of a marker, metres (< square_m).
        dictionary: OpenCV's ArUco dictionary name, e.g. ``DICT_4X4_50``.
        legacy: OpenCV < 4.6's layout (even row counts start with a marker), for older boards.
    """

    squares_x: int
    squares_y: int
    square_m: float
    marker_m: float
    dictionary: str = "DICT_4X4_50"
    legacy: bool = False
    _cv: object = field(default=None, init=False, repr=False, compare=False)

    @classmethod
    def from_text(cls, squares: str, square_m, marker_m, dictionary: str = "DICT_4X4_50",
                  legacy: bool = False) -> CharucoBoard:  # fmt: skip
        """``"5x7"`` squares (``--charuco``), ``--square``, ``--marker`` (m), ``--dictionary``."""
        sx, sy = _grid(squares, "--charuco", 3)
        square, marker = _length(square_m, "--square"), _length(marker_m, "--marker")
        if marker >= square:
            raise OptionError("--marker", f"smaller than --square ({square})", marker_m)
        name = str(dictionary).upper()
        name = name if name.startswith("DICT_") else f"DICT_{name}"
        if not isinstance(getattr(cv2.aruco, name, None), int):
            known = [n for n in dir(cv2.aruco) if n.startswith("DICT_")]
            raise OptionError("--dictionary", f"one of {', '.join(known)}", dictionary)
        board = cls(sx, sy, square, marker, name, legacy)
        needed = sx * sy // 2
        size = int(name.rsplit("_", 1)[1]) if name.rsplit("_", 1)[1].isdigit() else None
        if size is not None and size < needed:
            raise OptionError(
                "--dictionary", f"a dictionary of >= {needed} markers for a {sx}x{sy} board", name
            )
        return board

    @property
    def cv_board(self) -> cv2.aruco.CharucoBoard:
        """The OpenCV board (built once)."""
        if self._cv is None:
            d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
            b = cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_m, self.marker_m, d)
            b.setLegacyPattern(self.legacy)
            object.__setattr__(self, "_cv", b)
        return self._cv

    @property
    def n_corners(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(cols, rows) of the inner-corner grid (ids row-major)."""
        return self.squares_x - 1, self.squares_y - 1

    @property
    def symmetric(self) -> bool:
        """False: the markers' ids fix the corner order."""
        return False

    @cached_property
    def object_points(self) -> np.ndarray:
        """(n_corners, 3) corner positions by id, board frame, metres (corner 0 at the origin)."""
        pts = np.asarray(self.cv_board.getChessboardCorners(), np.float64).reshape(-1, 3)
        pts = pts - pts[0]
        pts.flags.writeable = False
        return pts

    def describe(self) -> str:
        return (f"ChArUco {self.squares_x}x{self.squares_y} squares, {self.square_m * 1000:g} mm squares, "
                f"{self.marker_m * 1000:g} mm markers, {self.dictionary}")  # fmt: skip


Board = Checkerboard | CharucoBoard
