"""The mesh renderer's compiled z-buffer rasteriser (Numba): triangles with perspective-correct
depth and shading, sampled at sample centres.

Coordinates are those of the (super-sampled) sample grid: sample ``(x, y)`` has its centre at
the integer point ``(x, y)``. A sample is covered by a triangle when its barycentric coordinates
are all >= 0 (samples on a shared edge belong to both, so a closed mesh leaves no gap); the
nearest covering triangle wins (its depth interpolated as ``1/z``, linear in the image).
"""

from __future__ import annotations

import numba
import numpy as np

#: Vertices nearer than this to a camera's plane (metres) drop their triangles.
NEAR_M = 0.05


@numba.njit(cache=True, nogil=True)
def rasterize(px, depth, shade, faces, face_rgb, zbuf, rgb, face_id):  # pragma: no cover - compiled
    """Draw every triangle into the sample buffers, in place.

    Args:
        px: (V, 2) float64 vertex positions on the sample grid.
        depth: (V,) float64 camera-frame depth z of each vertex, metres.
        shade: (V,) float32 shading factor of each vertex (interpolated across a triangle).
        faces: (T, 3) int32 vertex indices.
        face_rgb: (T, 3) float32 RGB albedo in [0, 1] of each triangle.
        zbuf: (H, W) float64 depth buffer, +inf where empty (updated).
        rgb: (H, W, 3) float32 shaded colour (updated).
        face_id: (H, W) int32 triangle index, -1 where empty (updated).
    """
    height, width = zbuf.shape
    for t in range(faces.shape[0]):
        a, b, c = faces[t, 0], faces[t, 1], faces[t, 2]
        za, zb, zc = depth[a], depth[b], depth[c]
        if za < NEAR_M or zb < NEAR_M or zc < NEAR_M:
            continue
        xa, ya, xb, yb, xc, yc = px[a, 0], px[a, 1], px[b, 0], px[b, 1], px[c, 0], px[c, 1]
        area = (xb - xa) * (yc - ya) - (xc - xa) * (yb - ya)
        if abs(area) < 1e-12:
            continue
        x0 = max(int(np.ceil(min(xa, xb, xc))), 0)
        x1 = min(int(np.floor(max(xa, xb, xc))), width - 1)
        y0 = max(int(np.ceil(min(ya, yb, yc))), 0)
        y1 = min(int(np.floor(max(ya, yb, yc))), height - 1)
        if x0 > x1 or y0 > y1:
            continue
        inv = 1.0 / area
        ia, ib, ic = 1.0 / za, 1.0 / zb, 1.0 / zc
        sa, sb, sc = shade[a] * ia, shade[b] * ib, shade[c] * ic
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                wa = ((xb - x) * (yc - y) - (xc - x) * (yb - y)) * inv
                if wa < 0.0:
                    continue
                wb = ((xc - x) * (ya - y) - (xa - x) * (yc - y)) * inv
                if wb < 0.0:
                    continue
                wc = 1.0 - wa - wb
                if wc < 0.0:
                    continue
                iz = wa * ia + wb * ib + wc * ic
                z = 1.0 / iz
                if z < zbuf[y, x]:
                    zbuf[y, x] = z
                    face_id[y, x] = t
                    s = (wa * sa + wb * sb + wc * sc) * z
                    for k in range(3):
                        rgb[y, x, k] = face_rgb[t, k] * s
