"""Bilinear sampling of a chamfer map and of its exact gradient at sub-pixel points.

Points are image coordinates ``(x, y)`` in pixels with ``(0, 0)`` the centre of the top-left
pixel, so a map element ``D[i, j]`` of a region at offset ``(x0, y0)`` sits at ``(x0 + j, y0 + i)``.

Inside the cell ``j <= x' < j + 1``, ``i <= y' < i + 1`` (``x' = x - x0``, ``a = x' - j``,
``b = y' - i``) the interpolant is

    f = (1 - b) [(1 - a) D00 + a D01] + b [(1 - a) D10 + a D11]

and the returned gradient is its exact derivative, ``df/dx = (1 - b)(D01 - D00) + b(D11 - D10)``
and ``df/dy = [(1 - a) D10 + a D11] - [(1 - a) D00 + a D01]``: a Jacobian built from it is
consistent with the residuals to rounding. The interpolant is continuous but only piecewise
smooth; on a cell edge (integer ``x'`` or ``y'``) the gradient is that of the cell to the right /
below (the last row and column use the cell before them).

``cv2.remap`` is not used on purpose: it quantises sub-pixel positions to 1/32 pixel, so its values
would not match this gradient. ``sample_map`` runs a compiled loop (Numba); ``sample_map_numpy``
is its NumPy reference, the same operations in the same order (tests/evidence/test_evidence_sampling.py
checks they agree to the bit).

Points outside the map (outside the image or the region of interest), and non-finite points, get
the value ``outside_value`` (default ``OUTSIDE_DISTANCE``), a zero gradient and ``valid = False``.
Sampling never raises on point values and never returns NaN.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from tracker.errors import EvidenceError
from tracker.evidence.chamfer import ChamferMap

OUTSIDE_DISTANCE = 1000.0
"""Chamfer value (pixels) reported for points where no evidence exists: larger than any sensible
robust-loss threshold, so a truncated loss gives such points zero weight even if ``valid`` were
ignored."""


class ChamferSamples(NamedTuple):
    """Chamfer values and gradients at M points.

    Attributes:
        values: (M,) float64 chamfer distance, pixels; ``outside_value`` where not valid.
        gradients: (M, 2) float64 ``(dD/dx, dD/dy)``, pixels per pixel; zero where not valid.
        valid: (M,) bool, True where the point lies on the map (inside the image and the region
            of interest, and the view has evidence).
    """

    values: np.ndarray
    gradients: np.ndarray
    valid: np.ndarray


def sample(source, points_image: np.ndarray, outside_value: float = OUTSIDE_DISTANCE) -> ChamferSamples:
    """Bilinear chamfer value and exact gradient at sub-pixel points.

    Args:
        source: an ``Evidence`` (an empty one gives no valid point) or a ``ChamferMap``.
        points_image: (M, 2) points ``(x, y)`` in image pixels; any values, NaN included.
        outside_value: value reported where ``valid`` is False, pixels.

    Returns:
        ChamferSamples(values (M,), gradients (M, 2), valid (M,)).

    Raises:
        EvidenceError: ``points_image`` does not have shape (M, 2).
    """
    points = _check_points(points_image)
    if isinstance(source, ChamferMap):
        chamfer = source
    elif getattr(source, "empty", False) or getattr(source, "chamfer", None) is None:
        return _all_outside(len(points), outside_value)
    else:
        chamfer = source.chamfer
    return sample_map(chamfer.distance, chamfer.roi.offset, points, outside_value)


def sample_map(
    field: np.ndarray,
    offset: tuple[int, int],
    points_image: np.ndarray,
    outside_value: float = OUTSIDE_DISTANCE,
) -> ChamferSamples:
    """Bilinear value and exact gradient of any 2-D map at sub-pixel points.

    Args:
        field: (h, w) map; element ``[i, j]`` is at image point ``offset + (j, i)``.
        offset: (x0, y0) image coordinates of ``field[0, 0]``, pixels.
        points_image: (M, 2) points ``(x, y)``, image pixels.
        outside_value: value where a point is off the map.

    Returns:
        ChamferSamples(values (M,), gradients (M, 2), valid (M,)).
    """
    points = _check_points(points_image)
    height, width = field.shape[:2]
    m = len(points)
    if height < 2 or width < 2 or m == 0:
        return _all_outside(m, outside_value)
    if field.dtype in (np.float32, np.float64) and field.ndim == 2 and field.flags.c_contiguous:
        values, gradients, valid = _sample_kernel(
            field, float(offset[0]), float(offset[1]), np.ascontiguousarray(points), float(outside_value)
        )
        return ChamferSamples(values, gradients, valid)
    return sample_map_numpy(field, offset, points, outside_value)


def sample_map_numpy(
    field: np.ndarray,
    offset: tuple[int, int],
    points_image: np.ndarray,
    outside_value: float = OUTSIDE_DISTANCE,
) -> ChamferSamples:
    """``sample_map`` in NumPy: the reference of the compiled ``_sample_kernel`` (the same
    operations in the same order, so the same bits) and the path for other map types."""
    points = _check_points(points_image)
    height, width = field.shape[:2]
    m = len(points)
    if height < 2 or width < 2 or m == 0:
        return _all_outside(m, outside_value)
    with np.errstate(invalid="ignore"):
        x = points[:, 0] - offset[0]
        y = points[:, 1] - offset[1]
        # NaN compares False, so non-finite points fall out here.
        valid = (x >= 0.0) & (x <= width - 1) & (y >= 0.0) & (y <= height - 1)
    x = np.where(valid, x, 0.0)
    y = np.where(valid, y, 0.0)
    j0 = np.minimum(x.astype(np.intp), width - 2)
    i0 = np.minimum(y.astype(np.intp), height - 2)
    a = x - j0
    b = y - i0
    flat = field.reshape(-1)
    index = i0 * width + j0
    d00 = flat.take(index).astype(np.float64)
    d01 = flat.take(index + 1).astype(np.float64)
    d10 = flat.take(index + width).astype(np.float64)
    d11 = flat.take(index + width + 1).astype(np.float64)
    slope_top = d01 - d00
    slope_bottom = d11 - d10
    top = d00 + a * slope_top
    bottom = d10 + a * slope_bottom
    values = top + b * (bottom - top)
    gradients = np.empty((m, 2))
    gradients[:, 0] = slope_top + b * (slope_bottom - slope_top)
    gradients[:, 1] = bottom - top
    values[~valid] = outside_value
    gradients[~valid] = 0.0
    return ChamferSamples(values, gradients, valid)


@njit(cache=True, nogil=True, inline="always")
def bilinear_at(field, x0, y0, px, py):
    """One point of ``sample_map_numpy`` (the same operations in the same order): (value,
    d/dx, d/dy, valid) of the map ``field`` (h >= 2, w >= 2) whose element [0, 0] sits at
    image point (x0, y0), at the image point (px, py); (nan, 0, 0, False) off the map (the
    caller puts its outside value)."""
    height, width = field.shape
    x = px - x0
    y = py - y0
    if not (x >= 0.0 and x <= width - 1 and y >= 0.0 and y <= height - 1):
        return np.nan, 0.0, 0.0, False
    j = min(int(x), width - 2)
    i = min(int(y), height - 2)
    a = x - j
    b = y - i
    d00 = np.float64(field[i, j])
    d01 = np.float64(field[i, j + 1])
    d10 = np.float64(field[i + 1, j])
    d11 = np.float64(field[i + 1, j + 1])
    slope_top = d01 - d00
    slope_bottom = d11 - d10
    top = d00 + a * slope_top
    bottom = d10 + a * slope_bottom
    return top + b * (bottom - top), slope_top + b * (slope_bottom - slope_top), bottom - top, True


@njit(cache=True, nogil=True)
def _sample_kernel(field, x0, y0, points, outside):
    """Compiled ``sample_map_numpy`` for a C-contiguous float map (about 10x less overhead
    than its ~20 NumPy calls on a view's few hundred points: the fit samples every view at
    every iteration)."""
    m = points.shape[0]
    values = np.empty(m)
    gradients = np.zeros((m, 2))
    valid = np.zeros(m, np.bool_)
    for k in range(m):
        value, gx, gy, ok = bilinear_at(field, x0, y0, points[k, 0], points[k, 1])
        if not ok:
            values[k] = outside
            continue
        valid[k] = True
        values[k] = value
        gradients[k, 0] = gx
        gradients[k, 1] = gy
    return values, gradients, valid


def inside_image(points_image: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """Which points lie where bilinear sampling of a full image is defined.

    Args:
        points_image: (M, 2) points ``(x, y)``, pixels.
        image_size: (width, height), pixels.

    Returns:
        (M,) bool, True for ``0 <= x <= width - 1`` and ``0 <= y <= height - 1``. Tells a point
        outside the view apart from one outside the region of interest (both are not ``valid``).
    """
    points = _check_points(points_image)
    width, height = image_size
    with np.errstate(invalid="ignore"):
        x, y = points[:, 0], points[:, 1]
        return (x >= 0.0) & (x <= width - 1) & (y >= 0.0) & (y <= height - 1)


def _check_points(points_image) -> np.ndarray:
    points = np.asarray(points_image, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise EvidenceError(f"points must have shape (M, 2) as (x, y) pixels, got {points.shape}")
    return points


def _all_outside(m: int, outside_value: float) -> ChamferSamples:
    return ChamferSamples(np.full(m, float(outside_value)), np.zeros((m, 2)), np.zeros(m, bool))
