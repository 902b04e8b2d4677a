"""Edges of one view: Canny inside the (optionally dilated) silhouette, plus its boundary.

Edges outside the person are clutter, so Canny edges count only within ``band`` pixels of the
silhouette; inside it they mark the inner occluding contours (an arm in front of the torso) that a
silhouette alone cannot show. The silhouette's own boundary is always added, so the edge map is
never empty when the silhouette is not (except for a silhouette that fills the whole crop).

``band`` defaults to 0, the paper's "edges inside the silhouette" (Fig. 4). Then every edge lies
in the silhouette and the chamfer map needs one distance transform instead of two (exactly the
same result, see ``tracker.evidence.chamfer``), which is what keeps six 640 x 480 views under
10 ms. ``band > 0`` also keeps the image outline found just outside a slightly too small
silhouette, at the cost of the second transform (about +40 % per frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tracker.errors import EvidenceError
from tracker.evidence.chamfer import silhouette_boundary


@dataclass(frozen=True)
class EdgeOptions:
    """Edge detection settings.

    Attributes:
        low: Canny's lower hysteresis threshold, on the 3x3 Sobel L1 gradient magnitude (about
            4 x the grey-level step of a sharp edge).
        high: Canny's upper hysteresis threshold, same units.
        blur: side of a Gaussian pre-blur kernel, pixels (odd; 0 or 1: none). Raise it on noisy
            or compressed video.
        band: Canny edges count within this many pixels of the silhouette (dilation radius,
            pixels); 0: inside the silhouette only.
    """

    low: float = 40.0
    high: float = 100.0
    blur: int = 0
    band: int = 0


def to_grey(image: np.ndarray) -> np.ndarray:
    """(h, w) uint8 grey version of a (h, w) grey or (h, w, 3) BGR uint8 image."""
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim == 3 and image.shape[2] == 1:
        return image[:, :, 0]
    raise EvidenceError(f"image must be (h, w) grey or (h, w, 3) BGR, got shape {image.shape}")


def detect_edges(image: np.ndarray, silhouette: np.ndarray, options: EdgeOptions | None = None) -> np.ndarray:
    """Canny edges within ``options.band`` pixels of the silhouette, plus its boundary.

    Args:
        image: (h, w) grey or (h, w, 3) BGR uint8 image (typically cropped to the region).
        silhouette: (h, w) uint8 mask, nonzero = person.
        options: thresholds.

    Returns:
        (h, w) uint8 in {0, 255}.
    """
    options = options or EdgeOptions()
    grey = to_grey(image)
    if grey.shape != silhouette.shape:
        raise EvidenceError(f"image {grey.shape} and silhouette {silhouette.shape} must have the same (h, w)")
    if options.blur > 1:
        grey = cv2.GaussianBlur(grey, (options.blur | 1, options.blur | 1), 0)
    canny = cv2.Canny(grey, options.low, options.high)
    if options.band > 0:
        size = 2 * options.band + 1
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
        region = cv2.dilate(silhouette, kernel)
    else:
        region = silhouette
    # compare() maps any nonzero mask value to 255 before masking.
    edges = cv2.bitwise_and(canny, cv2.compare(region, 0, cv2.CMP_GT))
    return cv2.bitwise_or(edges, cv2.compare(silhouette_boundary(silhouette), 0, cv2.CMP_GT))
