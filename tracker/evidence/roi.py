"""Region of interest: the pixel window around the predicted body where evidence is computed.

Pixel convention (docs/conventions.md): pixel ``(0, 0)`` is the centre of the top-left pixel, so
the pixel with row ``i`` and column ``j`` covers ``[j - 0.5, j + 0.5] x [i - 0.5, i + 0.5]``.
A region is a half-open range of pixel indices ``[x0, x1) x [y0, y1)``; an array cropped to it is
``image[y0:y1, x0:x1]`` and its element ``[i, j]`` sits at image point ``(x0 + j, y0 + i)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tracker.errors import EvidenceError
from tracker.util.sizes import check_size


@dataclass(frozen=True)
class Roi:
    """Half-open pixel window ``[x0, x1) x [y0, y1)`` inside an image (integers, pixels).

    Attributes:
        x0: first column.
        y0: first row.
        x1: one past the last column.
        y1: one past the last row.
    """

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def width(self) -> int:
        """Number of columns (pixels)."""
        return max(self.x1 - self.x0, 0)

    @property
    def height(self) -> int:
        """Number of rows (pixels)."""
        return max(self.y1 - self.y0, 0)

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width), the shape of an array cropped to the region."""
        return (self.height, self.width)

    @property
    def offset(self) -> tuple[int, int]:
        """(x0, y0): image coordinates of the crop's element ``[0, 0]``, pixels."""
        return (self.x0, self.y0)

    @property
    def is_empty(self) -> bool:
        """True when the region holds no pixel."""
        return self.width == 0 or self.height == 0

    @property
    def slices(self) -> tuple[slice, slice]:
        """(rows, columns) slices that crop an image to the region: ``image[roi.slices]``."""
        return (slice(self.y0, self.y1), slice(self.x0, self.x1))

    def crop(self, image: np.ndarray) -> np.ndarray:
        """A view of ``image`` (H, W[, C]) restricted to the region, shape (height, width[, C])."""
        return image[self.y0 : self.y1, self.x0 : self.x1]

    def border_distance(self, image_size: tuple[int, int] | None = None) -> np.ndarray:
        """Distance of every crop pixel to the nearest pixel centre outside the region, pixels.

        Args:
            image_size: (width, height) pixels. When given, sides of the region that lie on the
                image border do not count (nothing lies beyond them).

        Returns:
            (height, width) float64; a pixel on a cut side's first row or column has distance 1.

        Why it matters: a distance transform restricted to the crop is never smaller than the
        full-image one, and it is exactly equal wherever its value is below this distance (the
        nearest feature pixel then lies inside the crop). See ``tracker.evidence.chamfer``.
        """
        inf = np.inf
        left = top = right = bottom = True
        if image_size is not None:
            width, height = check_size(image_size)
            left, top = self.x0 > 0, self.y0 > 0
            right, bottom = self.x1 < width, self.y1 < height
        rows = np.arange(self.height, dtype=float)
        cols = np.arange(self.width, dtype=float)
        dr = np.minimum(rows + 1 if top else inf, self.height - rows if bottom else inf)
        dc = np.minimum(cols + 1 if left else inf, self.width - cols if right else inf)
        return np.minimum(dr[:, None], dc[None, :])

    @classmethod
    def full(cls, image_size: tuple[int, int]) -> Roi:
        """The whole image. ``image_size``: (width, height) pixels."""
        width, height = check_size(image_size)
        return cls(0, 0, width, height)

    @classmethod
    def from_bbox(
        cls,
        bbox: tuple[float, float, float, float],
        margin: float,
        image_size: tuple[int, int],
    ) -> Roi:
        """The pixels within ``margin`` of a box, clipped to the image.

        Args:
            bbox: (x0, y0, x1, y1) predicted body bounding box, pixels (any real values; the box
                may extend past the image or lie entirely outside it, giving an empty region).
            margin: pixels added on every side, >= 0. Choose it at least as large as the robust
                loss's truncation distance plus the expected prediction error: chamfer values up
                to ``margin`` at the box are then exactly those of the full image.
            image_size: (width, height) pixels.

        Returns:
            The smallest pixel window holding every pixel centre of the grown box.
        """
        width, height = check_size(image_size)
        values = np.asarray(bbox, dtype=float)
        if values.shape != (4,) or not np.all(np.isfinite(values)):
            raise EvidenceError(f"bbox must be 4 finite numbers (x0, y0, x1, y1), got {bbox!r}")
        bx0, by0, bx1, by1 = values
        if bx1 < bx0 or by1 < by0:
            raise EvidenceError(f"bbox must have x1 >= x0 and y1 >= y0, got {bbox!r}")
        if not (np.isfinite(margin) and margin >= 0):
            raise EvidenceError(f"margin must be a finite number >= 0 pixels, got {margin!r}")
        x0 = min(max(math.ceil(bx0 - margin), 0), width)
        y0 = min(max(math.ceil(by0 - margin), 0), height)
        x1 = max(min(math.floor(bx1 + margin) + 1, width), x0)
        y1 = max(min(math.floor(by1 + margin) + 1, height), y0)
        return cls(int(x0), int(y0), int(x1), int(y1))
