"""The compiled signed chamfer map equals OpenCV's three exact transforms to the bit.

The reference is ``signed_chamfer_from_crops(..., compiled=False)``: three
``cv2.distanceTransform(DIST_L2, DIST_MASK_PRECISE)`` calls snapped by ``exact_distances``.
The kernel computes integer squared distances and their correctly rounded float32 square roots,
so the two must agree exactly (compared as int32 bit patterns, not with a tolerance).
"""

import cv2
import numpy as np
import pytest

from tracker.evidence.chamfer import signed_chamfer_from_crops, transform
from tracker.evidence.edt_kernel import signed_map, squared_distances
from tracker.evidence.roi import Roi


def _blobs(rng, h: int, w: int) -> np.ndarray:
    mask = np.zeros((h, w), np.uint8)
    for _ in range(int(rng.integers(1, 6))):
        centre = (int(rng.integers(-5, w + 5)), int(rng.integers(-5, h + 5)))
        axes = (int(rng.integers(1, 40)), int(rng.integers(1, 40)))
        cv2.ellipse(mask, centre, axes, float(rng.uniform(0, 180)), 0, 360, 255, -1)
    return mask


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype == np.float32 and np.array_equal(a.view(np.int32), b.view(np.int32))


def _both(silhouette: np.ndarray, edges: np.ndarray):
    h, w = silhouette.shape
    roi = Roi(3, 7, 3 + w, 7 + h)
    compiled = signed_chamfer_from_crops(silhouette, edges, roi, compiled=True)
    reference = signed_chamfer_from_crops(silhouette, edges, roi, compiled=False)
    return compiled, reference


def test_signed_map_equals_the_opencv_transforms_to_the_bit_on_random_masks():
    rng = np.random.default_rng(7)
    tried = 0
    while tried < 150:
        h, w = (int(v) for v in rng.integers(2, 130, 2))
        silhouette = _blobs(rng, h, w)
        if silhouette.all() or not silhouette.any():
            continue
        tried += 1
        # random edges: inside and outside the silhouette, some deep enough to count as inner
        edges = ((rng.random((h, w)) < rng.uniform(0.0, 0.1)) * 255).astype(np.uint8)
        compiled, reference = _both(silhouette, edges)
        assert compiled.signed and compiled.roi == reference.roi
        assert _same_bits(compiled.distance, reference.distance), (h, w)


@pytest.mark.parametrize(
    "case",
    ["one pixel", "one row", "one column", "touches every border", "no inner edge", "crop view"],
)
def test_signed_map_equals_the_opencv_transforms_on_edge_cases(case):
    rng = np.random.default_rng(3)
    silhouette = np.zeros((40, 60), np.uint8)
    edges = np.zeros_like(silhouette)
    if case == "one pixel":
        silhouette[17, 23] = 255
    elif case == "one row":
        silhouette = np.zeros((1, 50), np.uint8)
        silhouette[0, 10:20] = 255
        edges = np.zeros_like(silhouette)
    elif case == "one column":
        silhouette = np.zeros((50, 1), np.uint8)
        silhouette[5:9, 0] = 1  # any nonzero value is the silhouette
        edges = np.zeros_like(silhouette)
    elif case == "touches every border":  # the cut crop border is no outline, in both paths
        silhouette[:, :] = 255
        silhouette[10:30, 20:40] = 0
        edges[::3, ::2] = 255
    elif case == "no inner edge":
        cv2.circle(silhouette, (30, 20), 12, 255, -1)
        edges = cv2.Canny(silhouette, 50, 100)  # the outline only: no edge 2.5 px deep
    else:  # non-contiguous views of larger images, as the builder's crops can be
        big = _blobs(rng, 120, 160)
        silhouette = big[20:90:1, 30:140]
        edges = ((rng.random((120, 160)) < 0.05) * 255).astype(np.uint8)[20:90, 30:140]
        assert not silhouette.flags.c_contiguous
    compiled, reference = _both(silhouette, edges)
    assert _same_bits(compiled.distance, reference.distance)


def test_squared_distances_match_opencv():
    rng = np.random.default_rng(11)
    for _ in range(40):
        h, w = (int(v) for v in rng.integers(2, 90, 2))
        features = _blobs(rng, h, w) > 0
        if not features.any():
            continue
        expected = transform(np.where(features, 0, 255).astype(np.uint8))
        assert np.array_equal(np.sqrt(squared_distances(features)).astype(np.float32), expected)


def test_signed_map_is_negative_inside_and_grows_twice_as_fast_outside():
    """An independent check of the map's definition on a disc (no OpenCV): inside, minus the
    depth less half a pixel; outside, twice the distance less 1.5 (module docstring)."""
    yy, xx = np.mgrid[0:61, 0:61]
    disc = (xx - 30) ** 2 + (yy - 30) ** 2 <= 15**2
    out = signed_map(disc.astype(np.uint8), np.zeros((61, 61), np.uint8), np.float32(2.5))
    # the centre's nearest outside pixel is (15, 1) away: 226 is the least sum of two squares > 225
    assert out[30, 30] == -(np.float32(np.sqrt(226.0)) - np.float32(0.5))
    assert out[30, 46] == np.float32(2 * 1 - 1.5)  # first outside pixel on the axis
    assert out[30, 60] == np.float32(2 * 15 - 1.5)
    assert np.all(out[disc] < 0) and np.all(out[~disc] > 0)
