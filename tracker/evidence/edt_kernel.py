"""Compiled exact Euclidean distance transforms, and the signed chamfer map in one call.

The sub-pixel signed map (``tracker.evidence.chamfer``, module docstring) takes three exact
transforms of a crop: the depth of the silhouette's pixels (distance to the nearest outside
pixel), the distance of the outside pixels to the silhouette, and the distance of the inside
pixels to the deep inner edges. With OpenCV each is a separate ``cv2.distanceTransform`` call
over the whole crop (~57 % of a frame's evidence on the shared clips). Here the first two share
one column pass, each transform evaluates only the pixels where its value is used, and the whole
map is one compiled call that releases the GIL (the builder's worker threads run in parallel).

Algorithm: the separable exact transform of Felzenszwalb and Huttenlocher (2012). A column pass
gives every pixel's squared distance to the nearest feature in its column (two linear scans); a
row pass takes, per row, the lower envelope of the parabolas ``(x - q)^2 + g(q)`` and reads it at
each pixel. All squared distances are integers held exactly in float64; the envelope's crossing
points are float64 quotients, which can only mis-order two parabolas at a pixel where both give
the same integer value, so the minimum is exact. The distance is ``float32(sqrt(n))`` of the
integer ``n``: a float64 square root rounded to float32 is the correctly rounded float32 square
root (double rounding is innocuous for a square root when the wider format has at least 2p + 2
bits), so each value equals ``chamfer.exact_distances`` of OpenCV's precise transform to the bit.
As in OpenCV, pixels beyond the array are not features: a crop's cut border is no outline.
``tests/evidence/test_edt_kernel.py`` checks the map against the OpenCV path to the bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_INF = 1e30  # "no feature in this column / row": larger than any squared distance in an image


@njit(cache=True, nogil=True)
def _columns(feature, want, g):
    """Squared distance of each pixel to the nearest feature pixel in its column.

    ``feature``: (h, w) bool or uint8 mask. ``want``: True: the feature pixels are the
    nonzero ones; False: the zero ones. ``g``: (h, w) float64 output, ``_INF`` where the
    column has none.
    """
    h, w = feature.shape
    last = np.full(w, -1, np.int64)
    for y in range(h):  # downwards: distance to the nearest feature above (or on) the pixel
        for x in range(w):
            if (feature[y, x] != 0) == want:
                last[x] = y
            g[y, x] = (y - last[x]) if last[x] >= 0 else _INF
    last[:] = -1
    for y in range(h - 1, -1, -1):  # upwards: the nearest one below, if nearer; then squared
        for x in range(w):
            if (feature[y, x] != 0) == want:
                last[x] = y
            d = g[y, x]
            if last[x] >= 0 and last[x] - y < d:
                d = last[x] - y
            g[y, x] = d * d if d < _INF else _INF


@njit(cache=True, nogil=True)
def _rows(g, use, use_value, out, v, z):
    """Per row, the lower envelope of ``(x - q)^2 + g[y, q]`` read at the pixels where
    ``(use != 0) == use_value``: their squared distance (float64, exact integers) into ``out``.

    ``v`` (w,) and ``z`` (w + 1,) float64 are scratch. A row without a finite ``g`` gives
    ``_INF`` (the caller has checked that the image has a feature). Rows without a pixel to
    read are skipped."""
    h, w = g.shape
    c = np.empty(w)  # c[k] = g[y, v[k]] + v[k]^2: parabola k is x^2 - 2 v[k] x + c[k]
    for y in range(h):
        wanted = False
        for x in range(w):
            if (use[y, x] != 0) == use_value:
                wanted = True
                break
        if not wanted:
            continue
        k = -1
        vk = ck = zk = 0.0  # parabola k's apex, constant and left end, kept in registers
        for q in range(w):
            fq = g[y, q]
            if fq >= _INF:
                continue
            qf = np.float64(q)
            cq = fq + qf * qf
            if k < 0:
                k = 0
                v[0], c[0], z[0] = qf, cq, -np.inf
                vk, ck, zk = qf, cq, -np.inf
                continue
            s = (cq - ck) / (2.0 * (qf - vk))  # where parabola q starts to lie below k
            while s <= zk:  # z[0] = -inf ends the loop at k = 0
                k -= 1
                vk, ck, zk = v[k], c[k], z[k]
                s = (cq - ck) / (2.0 * (qf - vk))
            k += 1
            v[k], c[k], z[k] = qf, cq, s
            vk, ck, zk = qf, cq, s
        if k < 0:
            for x in range(w):
                if (use[y, x] != 0) == use_value:
                    out[y, x] = _INF
            continue
        z[k + 1] = np.inf
        k = 0
        right = z[1]
        for x in range(w):
            xf = np.float64(x)
            while right < xf:
                k += 1
                right = z[k + 1]
            if (use[y, x] != 0) == use_value:
                out[y, x] = c[k] - 2.0 * xf * v[k] + xf * xf


@njit(cache=True, nogil=True)
def squared_distances(feature):
    """Exact squared Euclidean distance (float64) of every pixel to the nearest ``feature``
    pixel ((h, w) bool with at least one True): the two passes alone, which the tests check
    against OpenCV's precise transform."""
    h, w = feature.shape
    g = np.empty((h, w))
    out = np.empty((h, w))
    _columns(feature, True, g)
    every = np.ones((h, w), np.bool_)
    _rows(g, every, True, out, np.empty(w), np.empty(w + 1))
    return out


@njit(cache=True, nogil=True)
def signed_map(inside, edges, inner_depth):
    """The sub-pixel signed chamfer map of a crop (``chamfer.signed_chamfer_from_crops``).

    Args:
        inside: (h, w) bool or uint8, nonzero = silhouette; holds both values (the caller
            checks).
        edges: (h, w) bool or uint8, nonzero = edge pixel.
        inner_depth: edges at least this deep in the silhouette (``DT(S) >= inner_depth``)
            are inner occluding contours.

    Returns:
        (h, w) float32: ``2 DT(not S) - 1.5`` outside the silhouette,
        ``-min(DT(S) - 0.5, DT(not E_in))`` inside it (``DT(S) - 0.5`` without inner edges).
    """
    h, w = inside.shape
    g = np.empty((h, w))
    sq = np.empty((h, w))
    v = np.empty(w)
    z = np.empty(w + 1)
    out = np.empty((h, w), np.float32)
    two, half, shift = np.float32(2.0), np.float32(0.5), np.float32(1.5)
    # outside pixels: distance to the silhouette (features: inside pixels), over the whole crop
    _columns(inside, True, g)
    _rows(g, inside, False, sq, v, z)
    top, bottom, left, right = h, -1, w, -1
    for y in range(h):
        for x in range(w):
            if inside[y, x]:
                top, bottom = min(top, y), max(bottom, y)
                left, right = min(left, x), max(right, x)
            else:
                out[y, x] = np.float32(np.sqrt(sq[y, x])) * two - shift
    # inside pixels: the nearest outside pixel is 4-adjacent to the silhouette (chamfer's
    # module docstring, for the complement), so within its bounding box grown by one pixel,
    # and the inner edges lie in the silhouette: both transforms run on that box alone
    a, b = max(top - 1, 0), min(bottom + 2, h)
    c, d = max(left - 1, 0), min(right + 2, w)
    box = np.ascontiguousarray(inside[a:b, c:d])  # contiguous: the passes run ~1.5x faster
    gs, sqs = np.empty(box.shape), np.empty(box.shape)
    _columns(box, False, gs)
    _rows(gs, box, True, sqs, v, z)
    inner = np.zeros((b - a, d - c), np.bool_)
    any_inner = False
    for y in range(b - a):
        for x in range(d - c):
            if box[y, x]:
                depth = np.float32(np.sqrt(sqs[y, x]))
                if edges[a + y, c + x] != 0 and depth >= inner_depth:
                    inner[y, x] = True
                    any_inner = True
                out[a + y, c + x] = depth - half
    if any_inner:
        _columns(inner, True, gs)
        _rows(gs, box, True, sqs, v, z)
    for y in range(b - a):
        for x in range(d - c):
            if box[y, x]:
                value = out[a + y, c + x]
                if any_inner:
                    e = np.float32(np.sqrt(sqs[y, x]))
                    if e < value:
                        value = e
                out[a + y, c + x] = -value
    return out
