"""Background models: per-pixel statistics of the empty scene that segment a camera image.

Each gives a raw (h, w) uint8 foreground mask in {0, 255} (255 = person) inside a region of
interest, shadows excluded, before clean-up (``tracker.evidence.silhouette.clean_mask``):

- a per-pixel statistical background trained on frames of the empty scene, either
  ``GaussianBackground`` (mean and standard deviation per pixel and channel; evaluated only in the
  region of interest, so its cost follows the person) or ``OpenCVBackground`` (OpenCV's MOG2 or
  KNN, whole-image, with their shadow label);
- when no empty-scene frames exist, ``GaussianBackground.from_sequence``: the temporal median of
  the take itself and the per-pixel median absolute deviation (``temporal_median``).

Shadows (``GaussianBackground``): a foreground pixel whose colour is a darkened copy of the
background colour is background. With ``I`` the pixel, ``mu`` the background mean and
``alpha = I.mu / |mu|^2`` the brightness ratio, a pixel is shadow when
``shadow_brightness[0] <= alpha <= shadow_brightness[1]`` and its chromaticity distortion
``|I - alpha mu|`` is below ``shadow_chroma`` background standard deviations (Horprasert et al.,
ICCV 1999 frame-rate workshop). On grey images only the brightness test applies, so a person
whose grey level is a uniform darkening of the background can be lost: prefer colour input.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Protocol

import cv2
import numpy as np

from tracker.errors import EvidenceError
from tracker.evidence.roi import Roi
from tracker.evidence.segment_kernel import foreground
from tracker.evidence.silhouette import SilhouetteOptions


class BackgroundModel(Protocol):
    """Anything that segments a camera image into foreground (person) and background."""

    image_size: tuple[int, int]

    def segment(self, image: np.ndarray, roi: Roi) -> np.ndarray:
        """Raw foreground mask (shadows excluded, not yet cleaned), (roi.height, roi.width) uint8."""
        ...


class GaussianBackground:
    """Per-pixel, per-channel Gaussian model of the empty scene.

    Args:
        mean: (H, W) or (H, W, C) background mean, grey levels.
        std: same shape, standard deviation, grey levels (floored at ``options.min_std``).
        options: thresholds.
    """

    def __init__(self, mean: np.ndarray, std: np.ndarray, options: SilhouetteOptions | None = None):
        options = options or SilhouetteOptions()
        mean = np.asarray(mean, dtype=np.float32)
        std = np.maximum(np.asarray(std, dtype=np.float32), np.float32(options.min_std))
        if mean.ndim not in (2, 3) or mean.shape != std.shape:
            raise EvidenceError(f"background mean {mean.shape} and std {std.shape} must be equal (H, W[, C])")
        self.options = options
        self.mean = mean
        self.std = std
        self.image_size = (mean.shape[1], mean.shape[0])
        band = options.threshold * std
        # uint8 acceptance bounds, so the per-frame test is one cv2.inRange.
        self._low = np.clip(np.floor(mean - band), 0, 255).astype(np.uint8)
        self._high = np.clip(np.ceil(mean + band), 0, 255).astype(np.uint8)
        # Per-frame maps kept small (uint8 where possible): a frame's cost is memory traffic.
        self._mean8 = np.clip(np.rint(mean), 0, 255).astype(np.uint8)
        mean8 = self._mean8.astype(np.float32)
        mu2 = mean8 * mean8 if mean.ndim == 2 else np.einsum("hwc,hwc->hw", mean8, mean8)
        self._inv_mu2 = (1.0 / np.maximum(mu2, 1.0)).astype(np.float32)
        var = std * std if std.ndim == 2 else np.mean(std * std, axis=2)
        self._chroma2 = (options.shadow_chroma**2 * var).astype(np.float32)

    @property
    def channels(self) -> int:
        """1 for grey, 3 for colour."""
        return 1 if self.mean.ndim == 2 else self.mean.shape[2]

    @classmethod
    def from_frames(
        cls, frames: Iterable[np.ndarray], options: SilhouetteOptions | None = None
    ) -> GaussianBackground:
        """Model trained on frames of the empty scene (mean and standard deviation per pixel).

        Args:
            frames: one or more (H, W[, C]) uint8 images of the empty scene.
            options: thresholds.
        """
        stack = _stack(frames, "background frames").astype(np.float32)
        return cls(stack.mean(axis=0), stack.std(axis=0), options)

    @classmethod
    def from_sequence(
        cls,
        frames: Iterable[np.ndarray],
        options: SilhouetteOptions | None = None,
        max_frames: int = 31,
    ) -> GaussianBackground:
        """Model estimated from the take itself, with the person in it.

        The mean is the temporal median and the deviation ``1.4826`` times the median absolute
        deviation, both robust while the person covers each pixel in fewer than half the frames.

        Args:
            frames: (H, W[, C]) uint8 images of the take; at most ``max_frames`` of them, evenly
                spread, are used.
            options: thresholds.
            max_frames: cap on the frames held in memory.
        """
        median, mad = _median_mad(_stack(_spread(frames, max_frames), "frames"))
        return cls(median, 1.4826 * mad, options)

    def segment(self, image: np.ndarray, roi: Roi, compiled: bool = True) -> np.ndarray:
        """Foreground mask inside ``roi``, shadows excluded, before clean-up.

        Args:
            image: (H, W[, C]) uint8 image with the model's size and channels.
            roi: region to classify.
            compiled: True: the per-pixel test in one compiled pass
                (``tracker.evidence.segment_kernel``, the same mask; 0.30 against 0.45 ms a walk
                view on one thread, and one GIL release instead of ten in the evidence
                threads); False: OpenCV's whole-crop calls, the reference.

        Returns:
            (roi.height, roi.width) uint8 in {0, 255}.
        """
        image = _match_channels(image, self.channels, self.image_size)
        crop = roi.crop(image)
        gain = self.gain(crop, roi)
        if abs(gain - 1.0) > 0.02:  # smaller changes are well inside the noise band
            crop = cv2.convertScaleAbs(crop, alpha=1.0 / gain)
        if compiled:
            return self._segment_compiled(crop, roi)
        inside = cv2.inRange(crop, roi.crop(self._low), roi.crop(self._high))
        foreground = cv2.bitwise_not(inside)
        if self.options.shadow:
            foreground = cv2.bitwise_and(foreground, cv2.bitwise_not(self._shadow(crop, roi)))
        return foreground

    def gain(self, crop: np.ndarray, roi: Roi) -> float:
        """Global illumination gain of a frame: median ``I.mu / |mu|^2`` over the region's ring.

        Args:
            crop: (h, w[, C]) uint8 image crop of ``roi``.
            roi: its region.

        Returns:
            The gain (1: the training illumination), clipped to ``options.max_gain``; 1 when
            compensation is off.
        """
        ring = self.options.gain_ring
        if ring <= 0:
            return 1.0
        h, w = crop.shape[:2]
        # A sparse sample (every 2nd row of the ring, every 4th pixel along it) is plenty for a
        # median and keeps this at a few tens of microseconds.
        if 2 * ring >= min(h, w):
            strips = [(slice(0, h, 4), slice(0, w, 4))]
        else:
            strips = [
                (slice(0, ring, 2), slice(0, w, 4)),
                (slice(h - ring, h, 2), slice(0, w, 4)),
                (slice(ring, h - ring, 4), slice(0, ring, 2)),
                (slice(ring, h - ring, 4), slice(w - ring, w, 2)),
            ]
        mean8 = roi.crop(self._mean8)
        inv_mu2 = roi.crop(self._inv_mu2)
        channels = self.channels
        pixel = np.concatenate([crop[r, c].reshape(-1, channels) for r, c in strips])
        mean = np.concatenate([mean8[r, c].reshape(-1, channels) for r, c in strips])
        inv = np.concatenate([inv_mu2[r, c].ravel() for r, c in strips])
        dot = np.einsum("nc,nc->n", pixel.astype(np.float32), mean.astype(np.float32))
        gain = float(np.median(dot * inv))
        limit = self.options.max_gain
        return min(max(gain, 1.0 / limit), limit)

    def _segment_compiled(self, crop: np.ndarray, roi: Roi) -> np.ndarray:
        """``segment``'s band and shadow tests on a (gain-corrected) crop, in one compiled pass."""

        def three(a: np.ndarray) -> np.ndarray:  # (h, w) grey -> (h, w, 1) view
            return a if a.ndim == 3 else a[:, :, None]

        low, high = self.options.shadow_brightness
        return foreground(
            three(crop),
            three(roi.crop(self._low)),
            three(roi.crop(self._high)),
            three(roi.crop(self._mean8)),
            roi.crop(self._inv_mu2),
            roi.crop(self._chroma2),
            np.float32(low),
            np.float32(high),
            bool(self.options.shadow),
        )

    def _shadow(self, crop: np.ndarray, roi: Roi) -> np.ndarray:
        """Pixels of ``crop`` that look like a darkened background, uint8 {0, 255}."""
        dot = cv2.multiply(crop, roi.crop(self._mean8), dtype=cv2.CV_32F)
        ones = np.ones((1, self.channels), np.float32)
        if self.channels > 1:
            dot = cv2.transform(dot, ones)
        ratio = cv2.multiply(dot, roi.crop(self._inv_mu2))  # alpha = I.mu / |mu|^2
        low, high = self.options.shadow_brightness
        shadow = cv2.inRange(ratio, float(low), float(high))
        if self.channels == 1:
            return shadow
        # Chromaticity distortion |I - alpha mu|^2 = |I|^2 - alpha (I.mu).
        norm2 = cv2.transform(cv2.multiply(crop, crop, dtype=cv2.CV_32F), ones)
        distortion2 = cv2.subtract(norm2, cv2.multiply(ratio, dot))
        chroma_ok = cv2.compare(distortion2, roi.crop(self._chroma2), cv2.CMP_LE)
        return cv2.bitwise_and(shadow, chroma_ok)


class OpenCVBackground:
    """OpenCV's MOG2 or KNN background subtractor, trained on empty-scene frames, then frozen.

    It runs on the whole image (its model cannot be evaluated on a crop), so its cost does not
    follow the region of interest; use ``GaussianBackground`` when speed matters.

    Args:
        frames: (H, W[, C]) uint8 frames of the empty scene.
        kind: "mog2" or "knn".
        options: ``shadow`` turns the subtractor's shadow detection on; shadows are background.
    """

    def __init__(
        self,
        frames: Iterable[np.ndarray],
        kind: str = "mog2",
        options: SilhouetteOptions | None = None,
    ):
        self.options = options or SilhouetteOptions()
        frames = list(frames)
        if not frames:
            raise EvidenceError("OpenCVBackground needs at least one empty-scene frame")
        if kind == "mog2":
            self._subtractor = cv2.createBackgroundSubtractorMOG2(
                history=max(len(frames), 2),
                varThreshold=self.options.threshold**2,
                detectShadows=self.options.shadow,
            )
        elif kind == "knn":
            self._subtractor = cv2.createBackgroundSubtractorKNN(
                history=max(len(frames), 2), detectShadows=self.options.shadow
            )
        else:
            raise EvidenceError(f"background kind must be 'mog2' or 'knn', got {kind!r}")
        # Darkest shadow still called shadow: the same ratio as the Gaussian model's test.
        self._subtractor.setShadowThreshold(float(self.options.shadow_brightness[0]))
        self.kind = kind
        self.image_size = (frames[0].shape[1], frames[0].shape[0])
        for frame in frames:
            self._subtractor.apply(frame)

    #: The subtractor runs on the whole image whatever the region: callers that need several
    #: regions of one image segment the whole image once and crop (``build_evidence``).
    whole_image = True

    def segment(self, image: np.ndarray, roi: Roi) -> np.ndarray:
        """Foreground mask inside ``roi`` (label 255; the shadow label 127 is background)."""
        if (image.shape[1], image.shape[0]) != self.image_size:
            raise EvidenceError(
                f"image is {image.shape[1]}x{image.shape[0]}, background model is "
                f"{self.image_size[0]}x{self.image_size[1]}"
            )
        labels = self._subtractor.apply(image, learningRate=0.0)
        return cv2.compare(roi.crop(labels), 200, cv2.CMP_GT)


def temporal_median(frames: Iterable[np.ndarray], max_frames: int = 31) -> np.ndarray:
    """Per-pixel temporal median of a sequence: the empty scene if nothing stays put.

    Args:
        frames: (H, W[, C]) uint8 images; at most ``max_frames`` of them, evenly spread, are
            used (a median of ~30 frames is as good as one of thousands and fits in memory).
        max_frames: cap on the frames held in memory.

    Returns:
        (H, W[, C]) uint8 image.
    """
    median, _ = _median_mad(_stack(_spread(frames, max_frames), "frames"), with_mad=False)
    return np.clip(np.rint(median), 0, 255).astype(np.uint8)


def _spread(frames: Iterable[np.ndarray], max_frames: int) -> list[np.ndarray]:
    frames = frames if isinstance(frames, Sequence) else list(frames)
    if max_frames < 1:
        raise EvidenceError(f"max_frames must be >= 1, got {max_frames}")
    if len(frames) <= max_frames:
        return list(frames)
    picks = np.linspace(0, len(frames) - 1, max_frames).round().astype(int)
    return [frames[i] for i in picks]


def _stack(frames: Iterable[np.ndarray], what: str) -> np.ndarray:
    frames = [np.asarray(f) for f in frames]
    if not frames:
        raise EvidenceError(f"no {what} given")
    shapes = {f.shape for f in frames}
    if len(shapes) > 1:
        raise EvidenceError(f"{what} differ in shape: {sorted(shapes)}")
    return np.stack(frames)


def _median_mad(stack: np.ndarray, with_mad: bool = True, rows: int = 32):
    """Per-pixel median (and median absolute deviation) over axis 0, in bands of rows.

    Working on bands keeps the float temporaries small for large images.
    """
    median = np.empty(stack.shape[1:], np.float32)
    mad = np.empty(stack.shape[1:], np.float32) if with_mad else None
    for r0 in range(0, stack.shape[1], rows):
        band = stack[:, r0 : r0 + rows].astype(np.float32)
        med = np.median(band, axis=0)
        median[r0 : r0 + rows] = med
        if with_mad:
            mad[r0 : r0 + rows] = np.median(np.abs(band - med), axis=0)
    return median, mad


def _match_channels(image: np.ndarray, channels: int, image_size: tuple[int, int]) -> np.ndarray:
    if (image.shape[1], image.shape[0]) != tuple(image_size):
        raise EvidenceError(
            f"image is {image.shape[1]}x{image.shape[0]}, background model is {image_size[0]}x{image_size[1]}"
        )
    have = 1 if image.ndim == 2 else image.shape[2]
    if have == channels:
        return image
    if channels == 1:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    raise EvidenceError(f"image has {have} channel(s), background model expects {channels}")
