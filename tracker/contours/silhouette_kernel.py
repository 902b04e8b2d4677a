"""Compiled helpers of the lost-limb search (``tracker.fit.limbs``): projecting the cones' end
ellipses into every view at once, and counting a drawn limb's disagreement in its bounding box.

The search scores a few hundred limb postures per limb. Drawing each with NumPy per view and
counting whole masks is ~6 ms a posture; here the projection is one compiled call for all views
and cones, and the count is restricted to the pixels the limb covers, using

    score(rest + limb) = score(rest) + |limb & out & ~rest| - |limb & in & ~rest|

(``out``: surely background, ``in``: surely person, per view), which is exact. The hulls are
computed here (the same vertices, in the same cyclic order, as ``cv2.convexHull``; the fill does
not depend on the starting vertex) and filled here (``fill_convex``, the default) or by
``cv2.fillConvexPoly`` (``LimbSearchOptions.compiled_fill=False``), on a canvas cut to the limb's box and
translated by whole pixels, which sets the same pixels: the scores are the same integers as
drawing whole masks (tests/fit/test_limbs.py). With the compiled fill, the fill and the count are
one compiled call per sample (``score_hulls``); ``cv2.fillConvexPoly`` per cone and view was
most of a search (150 against 103 ms, docs/results.md).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _convex_hull(pts, n, out):
    """Convex hull of the integer points ``pts[:n]`` (n, 2) int64 (Andrew's monotone chain,
    collinear points dropped, positive orientation like ``cv2.convexHull``) written to ``out``;
    returns its vertex count."""
    for i in range(1, n):  # insertion sort, lexicographic (x, y): n is ~24
        x, y = pts[i, 0], pts[i, 1]
        j = i - 1
        while j >= 0 and (pts[j, 0] > x or (pts[j, 0] == x and pts[j, 1] > y)):
            pts[j + 1, 0], pts[j + 1, 1] = pts[j, 0], pts[j, 1]
            j -= 1
        pts[j + 1, 0], pts[j + 1, 1] = x, y
    h = 0
    for i in range(n):  # lower chain
        while (
            h >= 2
            and (out[h - 1, 0] - out[h - 2, 0]) * (pts[i, 1] - out[h - 2, 1])
            - (out[h - 1, 1] - out[h - 2, 1]) * (pts[i, 0] - out[h - 2, 0])
            <= 0
        ):
            h -= 1
        out[h, 0], out[h, 1] = pts[i, 0], pts[i, 1]
        h += 1
    lower = h + 1
    for i in range(n - 2, -1, -1):  # upper chain
        while (
            h >= lower
            and (out[h - 1, 0] - out[h - 2, 0]) * (pts[i, 1] - out[h - 2, 1])
            - (out[h - 1, 1] - out[h - 2, 1]) * (pts[i, 0] - out[h - 2, 0])
            <= 0
        ):
            h -= 1
        out[h, 0], out[h, 1] = pts[i, 0], pts[i, 1]
        h += 1
    return max(h - 1, 1)  # the last point repeats the first


@njit(cache=True, nogil=True)
def place_rings(rings, cones, rotations, translations):
    """(K, P, 3) world points of the end-ellipse rings ``rings[cones[k]]`` (cone frames) placed by
    ``rotations`` (K, 3, 3) and ``translations`` (K, 3): ``R p + t``, metres."""
    K, P = cones.shape[0], rings.shape[1]
    world = np.empty((K, P, 3))
    for k in range(K):
        c = cones[k]
        for p in range(P):
            for a in range(3):
                world[k, p, a] = (
                    rotations[k, a, 0] * rings[c, p, 0]
                    + rotations[k, a, 1] * rings[c, p, 1]
                    + rotations[k, a, 2] * rings[c, p, 2]
                    + translations[k, a]
                )
    return world


@njit(cache=True, nogil=True)
def ring_pixels(world, cam_R, cam_t, cam_f, cam_dist, has_dist, maps, min_depth, shift):
    """Fixed-point canvas coordinates of the cones' end-ellipse points in every view.

    Same arithmetic as ``Camera.project`` followed by the map of ``SilhouetteModel.draw``
    (region of interest, scale, padding), rounded to ``1 / 2**shift`` pixel.

    Args:
        world: (K, P, 3) points of K cones, world frame, metres.
        cam_R, cam_t: (V, 3, 3), (V, 3) world to camera; cam_f: (V, 4) fx, fy, cx, cy;
            cam_dist: (V, 5); has_dist: (V,) bool, whether a view's distortion is applied.
        maps: (V, 6) x0, y0, sx, sy, left, top (image pixels to canvas pixels).
        min_depth: the camera module's depth clamp (and in-front test), metres.
        shift: fractional bits.

    Returns:
        hulls (V, K, P + 1, 2) int32, the convex hull of each cone's points in 1 / 2**shift pixel;
        counts (V, K) its vertex counts, 0 where the cone is not drawn (not in front of the
        camera, or coordinates too large to draw); box (V, 4) int64 x0, y0, x1, y1 canvas
        pixels covering every drawn cone (x1 <= x0 when none).
    """
    V = cam_R.shape[0]
    K, P = world.shape[0], world.shape[1]
    px = np.empty((V, K, P, 2))
    ok = np.empty((V, K), np.bool_)
    hulls = np.zeros((V, K, P + 1, 2), np.int32)
    counts = np.zeros((V, K), np.int64)
    pts = np.empty((P, 2), np.int64)
    out = np.empty((P + 1, 2), np.int64)
    box = np.empty((V, 4), np.int64)
    one = float(1 << shift)
    for v in range(V):
        fx, fy, cx, cy = cam_f[v, 0], cam_f[v, 1], cam_f[v, 2], cam_f[v, 3]
        k1, k2, p1, p2, k3 = cam_dist[v, 0], cam_dist[v, 1], cam_dist[v, 2], cam_dist[v, 3], cam_dist[v, 4]
        x0, y0, sx, sy, left, top = maps[v, 0], maps[v, 1], maps[v, 2], maps[v, 3], maps[v, 4], maps[v, 5]
        lo_x, lo_y, hi_x, hi_y = np.inf, np.inf, -np.inf, -np.inf
        for k in range(K):
            good = True
            for p in range(P):
                X0, X1, X2 = world[k, p, 0], world[k, p, 1], world[k, p, 2]
                xc0 = X0 * cam_R[v, 0, 0] + X1 * cam_R[v, 0, 1] + X2 * cam_R[v, 0, 2] + cam_t[v, 0]
                xc1 = X0 * cam_R[v, 1, 0] + X1 * cam_R[v, 1, 1] + X2 * cam_R[v, 1, 2] + cam_t[v, 1]
                xc2 = X0 * cam_R[v, 2, 0] + X1 * cam_R[v, 2, 1] + X2 * cam_R[v, 2, 2] + cam_t[v, 2]
                if not xc2 > min_depth:
                    good = False
                z = max(xc2, min_depth)
                x, y = xc0 / z, xc1 / z
                if has_dist[v]:
                    r2 = x * x + y * y
                    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
                    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
                    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
                    x, y = xd, yd
                u = ((fx * x + cx - x0) + 0.5) * sx - 0.5 + left
                w = ((fy * y + cy - y0) + 0.5) * sy - 0.5 + top
                u, w = np.rint(u * one), np.rint(w * one)
                if not (abs(u) < 1e8 and abs(w) < 1e8):
                    good = False
                px[v, k, p, 0], px[v, k, p, 1] = u, w
            ok[v, k] = good
            if good:
                for p in range(P):
                    lo_x, hi_x = min(lo_x, px[v, k, p, 0]), max(hi_x, px[v, k, p, 0])
                    lo_y, hi_y = min(lo_y, px[v, k, p, 1]), max(hi_y, px[v, k, p, 1])
                    pts[p, 0], pts[p, 1] = np.int64(px[v, k, p, 0]), np.int64(px[v, k, p, 1])
                nh = _convex_hull(pts, P, out)
                for i in range(nh):
                    hulls[v, k, i, 0], hulls[v, k, i, 1] = out[i, 0], out[i, 1]
                counts[v, k] = nh
        if lo_x <= hi_x:
            box[v, 0] = int(math.floor(lo_x / one)) - 1
            box[v, 1] = int(math.floor(lo_y / one)) - 1
            box[v, 2] = int(math.ceil(hi_x / one)) + 2
            box[v, 3] = int(math.ceil(hi_y / one)) + 2
        else:
            box[v, 0], box[v, 1], box[v, 2], box[v, 3] = 0, 0, 0, 0
    return hulls, counts, box


@njit(cache=True, nogil=True)
def count_gain(drawn, gain_out, gain_in, x0, y0):
    """``|drawn & gain_out| - |drawn & gain_in|`` with ``drawn`` (h, w) placed at (x0, y0) of
    the full-canvas masks ``gain_out``, ``gain_in`` (uint8 {0, 1})."""
    h, w = drawn.shape
    total = 0
    for i in range(h):
        for j in range(w):
            if drawn[i, j]:
                total += np.int64(gain_out[y0 + i, x0 + j]) - np.int64(gain_in[y0 + i, x0 + j])
    return total


FILL_PAD = 0.75
"""Pixels drawn around a polygon's exact outline by ``fill_convex``, pixels."""


@njit(cache=True, nogil=True)
def convex_spans(hull, n, ox, oy, h, w, shift, spans):
    """The pixel runs ``fill_convex`` sets, as rows ``spans[r] = (i, j0, j1)`` (inclusive, inside
    the (h, w) canvas); returns their number. ``spans``: (max(h, 2), 3) int64, written."""
    one = float(1 << shift)
    count = 0
    if n < 3:
        for p in range(n):
            j = int(math.floor(hull[p, 0] / one + 0.5)) - ox
            i = int(math.floor(hull[p, 1] / one + 0.5)) - oy
            if 0 <= i < h and 0 <= j < w:
                spans[count, 0], spans[count, 1], spans[count, 2] = i, j, j
                count += 1
        return count
    xs = np.empty(n)
    ys = np.empty(n)
    ymin, ymax = np.inf, -np.inf
    for p in range(n):
        xs[p] = hull[p, 0] / one - ox
        ys[p] = hull[p, 1] / one - oy
        ymin = min(ymin, ys[p])
        ymax = max(ymax, ys[p])
    i0 = max(int(math.ceil(ymin - FILL_PAD)), 0)
    i1 = min(int(math.floor(ymax + FILL_PAD)), h - 1)
    for i in range(i0, i1 + 1):
        y = min(max(float(i), ymin), ymax)
        lo, hi = np.inf, -np.inf
        for p in range(n):
            r = p + 1 if p + 1 < n else 0
            ya, yb = ys[p], ys[r]
            if (ya <= y <= yb) or (yb <= y <= ya):
                xa, xb = xs[p], xs[r]
                if ya == yb:
                    lo = min(lo, xa, xb)
                    hi = max(hi, xa, xb)
                else:
                    x = xa + (y - ya) * (xb - xa) / (yb - ya)
                    lo = min(lo, x)
                    hi = max(hi, x)
        j0 = max(int(math.ceil(lo - FILL_PAD)), 0)
        j1 = min(int(math.floor(hi + FILL_PAD)), w - 1)
        if j0 <= j1:
            spans[count, 0], spans[count, 1], spans[count, 2] = i, j0, j1
            count += 1
    return count


@njit(cache=True, nogil=True)
def fill_convex(canvas, hull, n, ox, oy, shift):
    """Draw a convex polygon with value 1 into a (h, w) uint8 canvas.

    The rule: on every row whose centre lies within ``FILL_PAD`` pixels of the polygon's
    vertical extent, the pixels whose centre is within ``FILL_PAD`` of the polygon's cross
    section at that row's height (clamped into the extent). Deterministic from the fixed-point
    vertices. ``cv2.fillConvexPoly`` (``LINE_8``), which the search used before, also draws the
    outline; with ``FILL_PAD = 0.75`` the areas agree on average (150 random hulls of ~190 px:
    1 px smaller a hull, 12 px differing, all on the outline; 0.5 px: 8 px smaller).

    Args:
        canvas: (h, w) uint8, modified.
        hull: (>= n, 2) int32 vertices in 1 / 2**shift pixel, in order around the polygon.
        n: vertex count (1 or 2: the vertices' nearest pixels).
        ox, oy: the canvas's origin, whole pixels (subtracted from the vertices).
        shift: fractional bits.
    """
    h, w = canvas.shape
    spans = np.empty((max(h, 2), 3), np.int64)
    for r in range(convex_spans(hull, n, ox, oy, h, w, shift, spans)):
        i, j0, j1 = spans[r, 0], spans[r, 1], spans[r, 2]
        for j in range(j0, j1 + 1):
            canvas[i, j] = 1


@njit(cache=True, nogil=True)
def draw_hulls(canvas, hulls, counts, ox, oy, shift):
    """``fill_convex`` of every hull ``k`` with ``counts[k] > 0``: hulls (K, P, 2), counts (K,)."""
    for k in range(hulls.shape[0]):
        if counts[k] > 0:
            fill_convex(canvas, hulls[k], counts[k], ox, oy, shift)


@njit(cache=True, nogil=True)
def score_hulls(hulls, counts, box, gains_out, gains_in, shapes, offsets, shift):
    """The disagreement change of drawing the hulls in every view, counted in their boxes.

    Args:
        hulls, counts, box: ``ring_pixels``'s (V, K, P, 2), (V, K), (V, 4).
        gains_out, gains_in: every view's gain masks (uint8 {0, 1}) flattened one after the
            other; view v's is ``shapes[v]`` (h, w) at ``offsets[v]``.
        shift: fractional bits.

    Returns:
        ``sum_v |drawn_v & out_v| - |drawn_v & in_v|``.
    """
    total = 0
    for v in range(hulls.shape[0]):
        h, w = shapes[v, 0], shapes[v, 1]
        x0, y0 = max(box[v, 0], 0), max(box[v, 1], 0)
        x1, y1 = min(box[v, 2], w), min(box[v, 3], h)
        if x1 <= x0 or y1 <= y0:
            continue
        base = offsets[v]
        drawn, last = 0, 0
        for k in range(hulls.shape[1]):
            if counts[v, k] > 0:
                drawn += 1
                last = k
        if drawn == 1:  # one hull: its runs are the drawn pixels, no canvas needed
            spans = np.empty((max(y1 - y0, 2), 3), np.int64)
            for r in range(
                convex_spans(hulls[v, last], counts[v, last], x0, y0, y1 - y0, x1 - x0, shift, spans)
            ):
                row = base + (y0 + spans[r, 0]) * w + x0
                for j in range(spans[r, 1], spans[r, 2] + 1):
                    total += np.int64(gains_out[row + j]) - np.int64(gains_in[row + j])
            continue
        canvas = np.zeros((y1 - y0, x1 - x0), np.uint8)
        draw_hulls(canvas, hulls[v], counts[v], x0, y0, shift)
        for i in range(y1 - y0):
            row = base + (y0 + i) * w + x0
            for j in range(x1 - x0):
                if canvas[i, j]:
                    total += np.int64(gains_out[row + j]) - np.int64(gains_in[row + j])
    return total
