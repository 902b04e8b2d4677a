"""Silhouettes: their settings, precomputed masks and mask clean-up.

A silhouette is a (h, w) uint8 mask in {0, 255} (255 = person), from a precomputed mask
(``mask_silhouette``: nonzero = person) or from a background model's raw foreground
(``tracker.evidence.background``), cleaned here.

Clean-up (``clean_mask``): morphological opening (isolated noise pixels), closing (pinholes), then
removal of connected blobs smaller than ``min_blob_area`` pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tracker.errors import EvidenceError


@dataclass(frozen=True)
class SilhouetteOptions:
    """Background subtraction and clean-up settings.

    Attributes:
        threshold: a pixel is foreground when a channel differs from the background mean by
            more than this many standard deviations.
        min_std: floor on the per-pixel standard deviation, grey levels (few training frames
            underestimate it; compression and flicker add to it).
        shadow: suppress shadows (``GaussianBackground`` chromaticity test; MOG2/KNN label).
        shadow_brightness: (low, high) range of the brightness ratio ``alpha`` of a shadow.
        shadow_chroma: largest chromaticity distortion of a shadow, in background standard
            deviations.
        gain_ring: width of the region's border ring, pixels, whose median brightness ratio to
            the background estimates a global illumination gain (exposure, lighting drift) that
            is divided out before the test; 0: no compensation. The ring lies ``margin -
            gain_ring`` pixels or more outside the predicted box, so it is mostly background.
        max_gain: the gain estimate is clipped to ``[1 / max_gain, max_gain]``.
        open_radius: radius of the opening, pixels (0: none).
        close_radius: radius of the closing, pixels (0: none).
        min_blob_area: connected blobs (8-connectivity) smaller than this are dropped, pixels.
    """

    threshold: float = 4.0
    min_std: float = 3.0
    shadow: bool = True
    shadow_brightness: tuple[float, float] = (0.45, 0.95)
    shadow_chroma: float = 2.0
    gain_ring: int = 6
    max_gain: float = 1.5
    open_radius: int = 1
    close_radius: int = 2
    min_blob_area: int = 50


def mask_silhouette(mask: np.ndarray) -> np.ndarray:
    """A precomputed mask as a silhouette: (h, w) any dtype, nonzero = person -> uint8 {0, 255}."""
    mask = np.asarray(mask)
    if mask.ndim == 3:
        mask = mask.max(axis=2)
    if mask.ndim != 2:
        raise EvidenceError(f"mask must be (h, w) or (h, w, c), got shape {mask.shape}")
    if mask.dtype != np.uint8:
        mask = (mask != 0).astype(np.uint8)
    return cv2.compare(mask, 0, cv2.CMP_GT)


def clean_mask(mask: np.ndarray, options: SilhouetteOptions | None = None) -> np.ndarray:
    """Opening, closing and small-blob removal of a (h, w) uint8 {0, 255} mask.

    Returns:
        (h, w) uint8 in {0, 255}.
    """
    options = options or SilhouetteOptions()
    if options.open_radius > 0:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _disc(options.open_radius))
    if options.close_radius > 0:
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, _disc(options.close_radius))
    if options.min_blob_area > 1:
        mask = remove_small_blobs(mask, options.min_blob_area)
    return mask


def remove_small_blobs(mask: np.ndarray, min_area: int) -> np.ndarray:
    """Drop 8-connected blobs of fewer than ``min_area`` pixels from a uint8 mask.

    A blob's pixel count is estimated from its outer contour through the boundary pixel centres
    as ``area + perimeter / 2 + 1`` (Pick's theorem; exact for rectangles): tracing outer
    contours costs a fraction of a connected-component labelling. Blobs inside the holes of
    other blobs are kept.

    Returns:
        (h, w) uint8 (the input itself when nothing is dropped; erased pixels are 0).
    """
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    small = [c for c in contours if cv2.contourArea(c) + 0.5 * cv2.arcLength(c, True) + 1 < min_area]
    if not small:
        return mask
    out = mask.copy()
    cv2.drawContours(out, small, -1, 0, thickness=cv2.FILLED)
    return out


def _disc(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
