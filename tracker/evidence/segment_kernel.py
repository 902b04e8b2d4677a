"""Compiled background subtraction: ``GaussianBackground.segment``'s per-pixel test in one pass.

The OpenCV path (``GaussianBackground.segment(..., compiled=False)``, the reference) takes about
ten whole-crop calls per view (an ``inRange`` against the background band, then the shadow test:
``I.mu``, the brightness ratio ``alpha = I.mu / |mu|^2``, its range, ``|I|^2`` and the
chromaticity distortion ``|I|^2 - alpha (I.mu)``), each writing a float32 or uint8 crop. Here
each pixel is decided in registers, and pixels inside the band (most of a crop) skip the shadow
test. The arithmetic is OpenCV's: the dot products and norms are sums of uint8 products,
integers below 2^24 and so exact in float32; ``alpha`` and ``alpha (I.mu)`` are single float32
products and the distortion a float32 difference, each correctly rounded as OpenCV's are; the
range bounds are compared as float32, as ``cv2.inRange`` converts them. So the mask equals the
OpenCV path's to the pixel (``tests/evidence/test_segment_kernel.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def foreground(crop, low, high, mean8, inv_mu2, chroma2, alpha_low, alpha_high, shadow):
    """Foreground mask of a crop: outside the background band and not a shadow.

    Args:
        crop: (h, w, C) uint8 image crop (C = 1 or 3).
        low, high: (h, w, C) uint8 inclusive background band per channel.
        mean8: (h, w, C) uint8 rounded background mean ``mu``.
        inv_mu2: (h, w) float32 ``1 / max(|mu|^2, 1)``.
        chroma2: (h, w) float32 largest squared chromaticity distortion of a shadow.
        alpha_low, alpha_high: float32 inclusive range of a shadow's brightness ratio.
        shadow: False: no shadow test (every pixel outside the band is foreground).

    Returns:
        (h, w) uint8, 255 = foreground.
    """
    h, w, channels = crop.shape
    out = np.empty((h, w), np.uint8)
    for y in range(h):
        for x in range(w):
            background = True
            for c in range(channels):
                v = crop[y, x, c]
                if v < low[y, x, c] or v > high[y, x, c]:
                    background = False
                    break
            if background:
                out[y, x] = 0
                continue
            if not shadow:
                out[y, x] = 255
                continue
            dot = 0
            for c in range(channels):
                dot += np.int32(crop[y, x, c]) * np.int32(mean8[y, x, c])
            dot32 = np.float32(dot)
            ratio = dot32 * inv_mu2[y, x]
            if not (ratio >= alpha_low and ratio <= alpha_high):
                out[y, x] = 255
                continue
            if channels == 1:
                out[y, x] = 0
                continue
            norm2 = 0
            for c in range(channels):
                norm2 += np.int32(crop[y, x, c]) * np.int32(crop[y, x, c])
            distortion2 = np.float32(norm2) - ratio * dot32
            out[y, x] = 0 if distortion2 <= chroma2[y, x] else 255
    return out
