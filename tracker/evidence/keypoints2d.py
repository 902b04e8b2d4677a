"""One view's detected 2-D keypoints and their confidences (a detector's measurement)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.body.keypoint_names import SWAP


@dataclass(frozen=True, eq=False)
class Keypoints2D:
    """One view's detected keypoints (DETECTOR_NAMES order).

    Attributes:
        pixels: (K, 2) image pixels (at the processing resolution of the view's camera).
        confidence: (K,) in [0, 1]; 0 = not detected.
    """

    pixels: np.ndarray
    confidence: np.ndarray

    def scaled(self, factor: float) -> Keypoints2D:
        """The keypoints at ``factor`` times the image resolution (pixel centres kept: the
        same convention as ``Camera.scaled``)."""
        return Keypoints2D((self.pixels + 0.5) * factor - 0.5, self.confidence)

    def swapped(self) -> Keypoints2D:
        """Left and right exchanged."""
        return Keypoints2D(self.pixels[SWAP], self.confidence[SWAP])
