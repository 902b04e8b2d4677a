"""Bilinear sampling of chamfer maps (values, exact gradients, outside points) and robust weights."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracker.errors import EvidenceError
from tracker.evidence import (
    OUTSIDE_DISTANCE,
    Evidence,
    Roi,
    build_evidence,
    compute_chamfer,
    huber_loss,
    huber_weights,
    inside_image,
    sample,
    sample_map,
    silhouette_boundary,
    truncated_quadratic_loss,
    truncated_quadratic_weights,
)
from tracker.evidence.sampling import sample_map_numpy

WIDTH, HEIGHT = 160, 120


@pytest.fixture(scope="module")
def chamfer_map():
    """Chamfer map of two overlapping ellipses with an inner edge, in a region with an offset."""
    silhouette = np.zeros((HEIGHT, WIDTH), np.uint8)
    cv2.ellipse(silhouette, (70, 60), (35, 22), 25, 0, 360, 255, -1)
    cv2.ellipse(silhouette, (100, 70), (20, 30), -10, 0, 360, 255, -1)
    edges = silhouette_boundary(silhouette)
    cv2.line(edges, (60, 55), (95, 72), 255, 1)
    return compute_chamfer(silhouette, edges, Roi(10, 5, 150, 115))


def interior_points(rng, roi: Roi, m: int) -> np.ndarray:
    """Points whose fractional parts stay in [0.05, 0.95]: inside one cell, away from its edges,
    where the bilinear interpolant is smooth (it is only piecewise smooth across cell edges)."""
    cells_x = rng.integers(roi.x0, roi.x1 - 1, m)
    cells_y = rng.integers(roi.y0, roi.y1 - 1, m)
    frac = rng.uniform(0.05, 0.95, (m, 2))
    return np.column_stack([cells_x, cells_y]) + frac


def test_sampled_gradient_matches_central_differences_of_sampled_values(chamfer_map):
    rng = np.random.default_rng(0)
    points = interior_points(rng, chamfer_map.roi, 2000)
    values, gradients, valid = sample(chamfer_map, points)
    assert valid.all()
    h = 1e-3  # px; stays inside the cell because the fractional parts are >= 0.05 from its edges
    for axis in (0, 1):
        step = np.zeros(2)
        step[axis] = h
        plus = sample(chamfer_map, points + step).values
        minus = sample(chamfer_map, points - step).values
        central = (plus - minus) / (2 * h)
        # The interpolant is linear along each axis inside a cell, so the central difference is
        # exact up to float64 rounding of values ~100 px: ~1e-14 / 1e-3 = 1e-11.
        np.testing.assert_allclose(gradients[:, axis], central, rtol=0, atol=1e-8)
    # The map is not flat: a gradient that were zero everywhere would pass the check above too.
    assert np.abs(gradients).max() > 0.5


def test_sampled_values_equal_the_map_at_pixel_centres(chamfer_map):
    roi = chamfer_map.roi
    ii, jj = np.mgrid[0 : roi.height, 0 : roi.width]
    points = np.column_stack([(jj + roi.x0).ravel(), (ii + roi.y0).ravel()]).astype(float)
    values, _, valid = sample(chamfer_map, points)
    assert valid.all()  # the last row and column included
    np.testing.assert_array_equal(values, chamfer_map.distance.ravel().astype(np.float64))


def test_gradient_maps_are_the_sampled_gradient_along_cell_edges(chamfer_map):
    rng = np.random.default_rng(1)
    roi = chamfer_map.roi
    i = rng.integers(0, roi.height - 1, 500)
    j = rng.integers(0, roi.width - 1, 500)
    a = rng.uniform(0, 1, 500)
    # On a horizontal cell edge (integer y) dD/dx is the forward difference of that row ...
    along_x = np.column_stack([roi.x0 + j + a, roi.y0 + i])
    _, gradients, _ = sample(chamfer_map, along_x)
    np.testing.assert_allclose(gradients[:, 0], chamfer_map.gradient_x[i, j], atol=1e-5)
    # ... and on a vertical cell edge (integer x) dD/dy is that of the column.
    along_y = np.column_stack([roi.x0 + j, roi.y0 + i + a])
    _, gradients, _ = sample(chamfer_map, along_y)
    np.testing.assert_allclose(gradients[:, 1], chamfer_map.gradient_y[i, j], atol=1e-5)


def test_points_outside_the_region_get_the_outside_value_and_are_invalid(chamfer_map):
    roi = chamfer_map.roi
    points = np.array(
        [
            [roi.x0 - 0.01, 50.0],  # left of the region, inside the image
            [roi.x1 - 1 + 0.01, 50.0],  # right of the last column
            [50.0, roi.y0 - 3.0],
            [50.0, roi.y1 + 100.0],
            [-20.0, -20.0],  # outside the image
            [np.nan, 50.0],
            [50.0, np.inf],
            [1e300, -1e300],
            [roi.x1 - 1.0, roi.y1 - 1.0],  # the last pixel centre: valid
        ]
    )
    values, gradients, valid = sample(chamfer_map, points)
    np.testing.assert_array_equal(valid, [False] * 8 + [True])
    np.testing.assert_array_equal(values[:8], OUTSIDE_DISTANCE)
    np.testing.assert_array_equal(gradients[:8], 0.0)
    assert np.isfinite(values).all() and np.isfinite(gradients).all()
    custom = sample(chamfer_map, points, outside_value=-1.0)
    np.testing.assert_array_equal(custom.values[:8], -1.0)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(allow_nan=True, allow_infinity=True, width=64),
            st.floats(allow_nan=True, allow_infinity=True, width=64),
        ),
        min_size=0,
        max_size=40,
    )
)
def test_sampling_never_raises_or_returns_nan_for_any_point_values(points):
    distance = np.arange(12, dtype=np.float32).reshape(3, 4)
    pts = np.array(points, dtype=float).reshape(-1, 2)
    values, gradients, valid = sample_map(distance, (2, 1), pts)
    assert values.shape == (len(pts),) and gradients.shape == (len(pts), 2)
    assert np.isfinite(values).all() and np.isfinite(gradients).all()
    with np.errstate(invalid="ignore"):
        expected = (pts[:, 0] >= 2) & (pts[:, 0] <= 5) & (pts[:, 1] >= 1) & (pts[:, 1] <= 3)
    np.testing.assert_array_equal(valid, expected)


def test_sampling_a_view_without_evidence_gives_no_valid_point():
    image = np.full((HEIGHT, WIDTH), 128, np.uint8)
    evidence = build_evidence(image, np.zeros((HEIGHT, WIDTH), np.uint8), camera="c")
    assert isinstance(evidence, Evidence) and evidence.empty
    values, gradients, valid = evidence.sample(np.array([[10.0, 10.0], [80.0, 60.0]]))
    assert not valid.any()
    np.testing.assert_array_equal(values, OUTSIDE_DISTANCE)
    np.testing.assert_array_equal(gradients, 0.0)


def test_sampling_rejects_points_that_are_not_m_by_2(chamfer_map):
    with pytest.raises(EvidenceError, match=r"\(M, 2\)"):
        sample(chamfer_map, np.zeros((5, 3)))
    with pytest.raises(EvidenceError, match=r"\(M, 2\)"):
        sample(chamfer_map, np.zeros(4))


def test_inside_image_tells_view_limits_apart_from_region_limits(chamfer_map):
    points = np.array([[5.0, 5.0], [-0.5, 5.0], [159.0, 119.0], [159.5, 10.0]])
    np.testing.assert_array_equal(inside_image(points, (WIDTH, HEIGHT)), [True, False, True, False])
    # (5, 5) is in the image but left of the region starting at x0 = 10.
    assert not sample(chamfer_map, points[:1]).valid[0]


# Robust losses --------------------------------------------------------------------------------


def test_huber_weights_are_one_inside_delta_and_delta_over_r_beyond():
    r = np.array([0.0, 0.5, -2.0, 3.0, -6.0, 30.0])
    np.testing.assert_allclose(huber_weights(r, 3.0), [1, 1, 1, 1, 0.5, 0.1])


def test_truncated_quadratic_weights_drop_residuals_beyond_the_threshold():
    r = np.array([0.0, -4.0, 4.0, 4.01, -100.0])
    np.testing.assert_array_equal(truncated_quadratic_weights(r, 4.0), [1, 1, 1, 0, 0])


@pytest.mark.parametrize(
    ("loss", "weights", "scale"),
    [(huber_loss, huber_weights, 2.5), (truncated_quadratic_loss, truncated_quadratic_weights, 4.0)],
)
def test_irls_weight_is_the_loss_derivative_over_the_residual(loss, weights, scale):
    rng = np.random.default_rng(2)
    r = rng.uniform(-10, 10, 400)
    r = r[np.abs(np.abs(r) - scale) > 1e-3]  # the derivative of the truncated loss jumps at c
    h = 1e-6
    derivative = (loss(r + h, scale) - loss(r - h, scale)) / (2 * h)
    # Central differences of a piecewise quadratic: exact up to rounding (~1e-10 / 1e-6).
    np.testing.assert_allclose(weights(r, scale) * r, derivative, atol=1e-6)


def test_robust_functions_give_zero_weight_and_no_nan_to_non_finite_residuals():
    r = np.array([np.nan, np.inf, -np.inf, 1.0])
    for w in (huber_weights(r, 2.0), truncated_quadratic_weights(r, 2.0)):
        np.testing.assert_array_equal(w, [0, 0, 0, 1])
    assert not np.isnan(huber_loss(r, 2.0)).any()
    np.testing.assert_array_equal(truncated_quadratic_loss(r, 2.0), [2.0, 2.0, 2.0, 0.5])


@pytest.mark.parametrize("scale", [0.0, -1.0, np.nan, np.inf])
def test_robust_functions_reject_a_scale_that_is_not_positive(scale):
    with pytest.raises(EvidenceError, match="> 0 pixels"):
        huber_weights(np.zeros(3), scale)
    with pytest.raises(EvidenceError, match="> 0 pixels"):
        truncated_quadratic_weights(np.zeros(3), scale)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_compiled_sampler_equals_its_numpy_reference_to_the_bit(dtype):
    """``sample_map`` (Numba) against ``sample_map_numpy``: random points on and off the map,
    on its last row and column, non-finite ones; float32 and float64 maps; and a non-contiguous
    map (which takes the NumPy path)."""
    rng = np.random.default_rng(3)
    field = rng.normal(scale=20.0, size=(60, 45)).astype(dtype)
    offset = (12, -7)
    points = rng.uniform(-20.0, 80.0, size=(500, 2))
    points[:4] = [[12 + 44, -7 + 59], [12, -7], [12 + 44.0, 0.0], [30.0, -7 + 59]]  # corners, edges
    points[4:8] = [[np.nan, 3.0], [3.0, np.inf], [-np.inf, 0.0], [np.nan, np.nan]]
    for got, want in zip(
        sample_map(field, offset, points), sample_map_numpy(field, offset, points), strict=True
    ):
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)
    strided = np.asfortranarray(field)
    for got, want in zip(
        sample_map(strided, offset, points), sample_map_numpy(field, offset, points), strict=True
    ):
        np.testing.assert_array_equal(got, want)
    assert sample_map(field, offset, points).valid[:4].all()
    assert not sample_map(field, offset, points).valid[4:8].any()
