"""The compiled background subtraction gives OpenCV's mask to the pixel.

Reference: ``GaussianBackground.segment(..., compiled=False)`` (``cv2.inRange`` against the
band, then the shadow test in whole-crop float32 calls). Images are drawn so that every branch
is taken: pixels in the band, outside it, shadows (darkened background, in and out of the
brightness range), and colour changes that fail the chromaticity test.
"""

import numpy as np
import pytest

from tracker.evidence.background import GaussianBackground
from tracker.evidence.roi import Roi
from tracker.evidence.silhouette import SilhouetteOptions


def _scene(rng, h: int, w: int, channels: int):
    shape = (h, w) if channels == 1 else (h, w, channels)
    mean = rng.uniform(0, 255, shape).astype(np.float32)
    std = rng.uniform(0.5, 12.0, shape).astype(np.float32)
    noise = rng.normal(0.0, 1.0, shape) * std
    image = mean + noise
    # a darkened patch (shadow-like, brightness ratio 0.3-1.0 across it) and a repainted one
    ratio = np.linspace(0.3, 1.0, w)[None, :] if channels == 1 else np.linspace(0.3, 1.0, w)[None, :, None]
    image[h // 4 : h // 2] = (mean * ratio)[h // 4 : h // 2]
    image[h // 2 : 3 * h // 4, w // 3 :] = rng.uniform(0, 255, image[h // 2 : 3 * h // 4, w // 3 :].shape)
    return mean, std, np.clip(np.rint(image), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("channels", [3, 1])
@pytest.mark.parametrize("shadow", [True, False])
def test_compiled_segment_equals_opencv(channels, shadow):
    rng = np.random.default_rng(channels + 10 * shadow)
    for trial in range(6):
        h, w = (int(v) for v in rng.integers(20, 90, 2))
        mean, std, image = _scene(rng, h, w, channels)
        options = SilhouetteOptions(shadow=shadow, gain_ring=0 if trial % 2 else 6)
        model = GaussianBackground(mean, std, options)
        for roi in (Roi(0, 0, w, h), Roi(3, 2, w - 5, h - 1)):  # whole image and a crop view
            reference = model.segment(image, roi, compiled=False)
            compiled = model.segment(image, roi, compiled=True)
            assert compiled.shape == (roi.height, roi.width) and compiled.dtype == np.uint8
            assert np.array_equal(compiled, reference), (trial, roi)
            assert 0 < np.count_nonzero(reference) < reference.size  # both classes present
            if shadow:  # the shadow test took pixels out of the foreground: that branch ran
                plain = GaussianBackground(
                    mean, std, SilhouetteOptions(shadow=False, gain_ring=options.gain_ring)
                )
                assert np.count_nonzero(plain.segment(image, roi)) > np.count_nonzero(compiled)


def test_compiled_segment_equals_opencv_under_a_global_gain():
    """A brighter frame: the crop is rescaled by the gain first, then tested (both paths)."""
    rng = np.random.default_rng(5)
    mean, std, _ = _scene(rng, 60, 80, 3)
    model = GaussianBackground(mean, std)
    image = np.clip(np.rint(mean * 1.2 + rng.normal(0, 2, mean.shape)), 0, 255).astype(np.uint8)
    image[20:40, 30:50] = 30
    roi = Roi(0, 0, 80, 60)
    assert abs(model.gain(image, roi) - 1.0) > 0.02
    assert np.array_equal(model.segment(image, roi, compiled=True), model.segment(image, roi, compiled=False))


def test_builder_gives_the_same_evidence_with_and_without_the_compiled_kernels():
    """``EvidenceOptions.compiled_kernels`` changes only the time: the silhouette, edges and
    signed map of a view are equal to the bit (segmentation and distances both switched)."""
    import cv2

    from tracker.evidence.builder import build_evidence
    from tracker.evidence.evidence import EvidenceOptions

    rng = np.random.default_rng(2)
    mean, std, _ = _scene(rng, 120, 160, 3)
    model = GaussianBackground(mean, std)
    image = np.clip(np.rint(mean + rng.normal(0, 1, mean.shape) * std), 0, 255).astype(np.uint8)
    cv2.ellipse(image, (80, 60), (25, 45), 10.0, 0, 360, (40, 90, 200), -1)  # a person-like blob
    cv2.rectangle(image, (70, 40), (90, 50), (200, 200, 30), -1)  # an inner edge
    bbox = (45.0, 10.0, 115.0, 110.0)
    fast = build_evidence(image, model, bbox, EvidenceOptions(), "cam")
    reference = build_evidence(image, model, bbox, EvidenceOptions(compiled_kernels=False), "cam")
    assert fast.roi == reference.roi and fast.chamfer is not None
    assert np.array_equal(fast.silhouette, reference.silhouette)
    assert np.array_equal(fast.edges, reference.edges)
    assert np.array_equal(fast.chamfer.distance.view(np.int32), reference.chamfer.distance.view(np.int32))
