"""The ray-casting renderer: exact depths, occlusion, broad phase, shading normals, and its
agreement with the contour module (two independent computations of the same silhouettes)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from conftest import random_rig

from tracker.body.cone import ConeParams, ConeShape, ray_cone_hits
from tracker.camera import Camera
from tracker.camera.rig import Rig
from tracker.contours import extremal_contours
from tracker.synth.raycast import PosedCones, cast
from tracker.synth.render import (
    AMBIENT,
    KEY,
    LIGHT,
    SKY,
    render,
    render_cones,
    render_pixels,
)


def one_cone(shape: ConeShape, R, t, colour=(0.5, 0.5, 0.5)) -> PosedCones:
    return PosedCones(
        np.array([R], float), np.array([t], float), ConeParams.stack([shape]), np.array([colour])
    )


def side_camera(size=(161, 121)) -> Camera:
    """At (3, 0, 1) looking along -x at (0, 0, 1); the centre pixel (80, 60) looks exactly there."""
    return Camera.look_at("side", (3.0, 0.0, 1.0), (0.0, 0.0, 1.0), size, 40.0)


# --- exact values on single cones --------------------------------------------------------------


def test_depth_on_the_axis_of_a_vertical_cone_is_the_distance_to_its_side():
    cam = side_camera()
    shape = ConeShape(a=0.2, b=0.1, k=-0.5, z1=0.0, z2=1.0)
    cones = one_cone(shape, np.eye(3), (0.0, 0.0, 0.5))
    r = render_cones(cones, cam)
    # the centre ray meets the side at cone height z = 0.5, where the x half-axis is a (1 + k z)
    assert r.labels[60, 80] == 0
    expected = 3.0 - 0.2 * (1 - 0.5 * 0.5)
    assert r.depth[60, 80] == pytest.approx(expected, abs=1e-6)  # float32 depth
    # the normal there is +x (the cone's x axis faces the camera): check the Lambertian value
    ell = np.array(LIGHT) / np.linalg.norm(LIGHT)
    n = np.array([1.0, 0.0, -shape.k * shape.a])  # (x/a^2, 0, -k(1+kz)) scaled: (1/a, 0, -k (1+kz) a)
    n = n / np.linalg.norm(n)
    value = 0.5 * (AMBIENT + KEY * max(n @ ell, 0.0) + SKY * 0.5 * (1 + n[2]))
    np.testing.assert_allclose(r.image[60, 80], value, atol=1e-6)


def test_depth_on_an_end_cap_is_the_distance_to_the_cap_plane():
    cam = side_camera()
    R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # cone z -> world +x
    cones = one_cone(ConeShape(a=0.1, b=0.15, k=0.3, z1=-0.2, z2=0.6), R, (-0.1, 0.0, 1.0))
    r = render_cones(cones, cam)
    # the cap z2 = 0.6 lies in the plane x = 0.5, facing the camera
    assert r.depth[60, 80] == pytest.approx(3.0 - 0.5, abs=1e-6)
    hits = cast(cones, cam.center, cam.unproject(np.array([[80.0, 60.0]])))
    np.testing.assert_allclose(hits.normals[0], [1.0, 0.0, 0.0], atol=1e-12)


def test_depths_match_an_independent_root_search_along_each_ray():
    rng = np.random.default_rng(4)
    cam = Camera.look_at(
        "c", (2.5, -1.0, 1.6), (0.0, 0.0, 1.0), (96, 72), 40.0, 10.0, (0.05, -0.01, 0.001, 0, 0)
    )
    R = cv2.Rodrigues(np.array([0.4, -0.3, 0.2]))[0]
    shape = ConeShape(a=0.18, b=0.12, k=-0.6, z1=-0.3, z2=0.5)
    cones = one_cone(shape, R, (0.0, 0.0, 1.0))
    r = render_cones(cones, cam)
    v, u = np.nonzero(r.labels == 0)
    pick = rng.choice(len(u), 200, replace=False)
    u, v = u[pick], v[pick]
    d = cam.pixel_rays_world()[v, u]
    o = (cam.center - (0.0, 0.0, 1.0)) @ R
    dc = d @ R
    # dense march, then bisection on the solid's inside test (no quadric algebra involved)
    s = np.linspace(0.0, 6.0, 6001)
    X = o[None, None] + s[None, :, None] * dc[:, None]
    w = 1 + shape.k * X[..., 2]
    inside = ((X[..., 0] / (shape.a * w)) ** 2 + (X[..., 1] / (shape.b * w)) ** 2 <= 1) & (
        (X[..., 2] >= shape.z1) & (X[..., 2] <= shape.z2) & (w > 0)
    )
    first = inside.argmax(axis=1)
    assert inside[np.arange(len(u)), first].all()
    lo, hi = s[first - 1], s[first]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        Xm = o + mid[:, None] * dc
        wm = 1 + shape.k * Xm[:, 2]
        ins = ((Xm[:, 0] / (shape.a * wm)) ** 2 + (Xm[:, 1] / (shape.b * wm)) ** 2 <= 1) & (
            (Xm[:, 2] >= shape.z1) & (Xm[:, 2] <= shape.z2)
        )
        lo, hi = np.where(ins, lo, mid), np.where(ins, mid, hi)
    np.testing.assert_allclose(r.depth[v, u], 0.5 * (lo + hi), atol=2e-6)  # float32 depth at ~3 m


def test_side_normals_are_perpendicular_to_the_surface_and_point_outwards():
    rng = np.random.default_rng(5)
    cam = side_camera((120, 90))
    R = cv2.Rodrigues(np.array([0.3, 0.9, -0.2]))[0]
    shape = ConeShape(a=0.2, b=0.1, k=-0.7, z1=-0.3, z2=0.4)
    cones = one_cone(shape, R, (0.0, 0.0, 1.0))
    rays = cam.pixel_rays_world().reshape(-1, 3)
    hits = cast(cones, cam.center, rays)
    sel = np.flatnonzero(hits.labels == 0)
    sel = rng.choice(sel, min(300, len(sel)), replace=False)
    X = ((cam.center + hits.depth[sel, None] * rays[sel]) - (0.0, 0.0, 1.0)) @ R  # cone frame
    side = (X[:, 2] > shape.z1 + 1e-6) & (X[:, 2] < shape.z2 - 1e-6)
    assert side.sum() > 50
    X, n = X[side], hits.normals[sel][side] @ R
    w = 1 + shape.k * X[:, 2]
    theta = np.arctan2(X[:, 1] / shape.b, X[:, 0] / shape.a)
    tangent_theta = np.stack([-shape.a * w * np.sin(theta), shape.b * w * np.cos(theta), 0 * w], 1)
    ruling = np.stack([shape.a * shape.k * np.cos(theta), shape.b * shape.k * np.sin(theta), 1 + 0 * w], 1)
    assert np.abs(np.einsum("ni,ni->n", n, tangent_theta)).max() < 1e-9
    assert np.abs(np.einsum("ni,ni->n", n, ruling)).max() < 1e-9
    # outward: along the normal from the axis point at that height
    assert (np.einsum("ni,ni->n", n, X * [1, 1, 0]) > 0).all()
    np.testing.assert_allclose(
        n,
        shape.normal(theta, X[:, 2]) / np.linalg.norm(shape.normal(theta, X[:, 2]), axis=1)[:, None],
        atol=1e-9,
    )


# --- occlusion and broad phase -----------------------------------------------------------------


def test_the_nearer_cone_wins_where_two_overlap():
    cam = side_camera()
    shape = ConeShape(a=0.15, b=0.15, k=0.0, z1=-0.4, z2=0.4)
    near = one_cone(shape, np.eye(3), (1.0, 0.05, 1.0))
    far = one_cone(shape, np.eye(3), (-1.0, -0.2, 1.0))
    both = PosedCones(
        np.concatenate([far.R, near.R]), np.concatenate([far.t, near.t]),
        ConeParams.stack([shape, shape]), np.concatenate([far.colours, near.colours]),
    )  # fmt: skip
    r = render_cones(both, cam)
    r_far, r_near = render_cones(far, cam), render_cones(near, cam)
    overlap = (r_far.labels == 0) & (r_near.labels == 0)
    assert overlap.sum() > 200
    assert (r.labels[overlap] == 1).all()  # index 1 is the near cone
    np.testing.assert_array_equal(r.depth, np.minimum(r_far.depth, r_near.depth))
    only_far = (r_far.labels == 0) & (r_near.labels < 0)
    assert only_far.any() and (r.labels[only_far] == 0).all()


@pytest.mark.parametrize("seed", [0, 1])
def test_full_body_render_equals_the_z_minimum_of_per_cone_brute_force_casts(body, seed):
    rng = np.random.default_rng(seed)
    rig = random_rig(rng, n=2, size=(160, 120))
    q = body.random_configuration(rng, 0.4)
    cones = PosedCones.of(body, q)
    for cam in rig:
        r = render(body, q, cam)
        rays = cam.pixel_rays_world().reshape(-1, 3)
        # every pixel against every cone: no broad phase at all
        depth = np.stack(
            [
                ray_cone_hits(
                    np.broadcast_to((cam.center - cones.t[c]) @ cones.R[c], rays.shape),
                    rays @ cones.R[c],
                    cones.params.take(np.full(len(rays), c)),
                )
                for c in range(len(cones))
            ]
        )
        zmin = depth.min(axis=0)
        assert np.isfinite(zmin).sum() > 300
        np.testing.assert_array_equal(r.depth.ravel(), zmin.astype(np.float32))
        labels = np.where(np.isfinite(zmin), depth.argmin(axis=0), -1)
        np.testing.assert_array_equal(r.labels.ravel(), labels)


def test_supersampled_coverage_is_fractional_only_near_the_silhouette(body):
    q = body.random_configuration(np.random.default_rng(7), 0.4)
    cam = Rig.ring(4, (160, 120))[1]
    r1 = render(body, q, cam)
    r3 = render(body, q, cam, supersample=3)
    np.testing.assert_array_equal(r1.labels, r3.labels)  # labels from pixel centres either way
    partial = (r3.coverage > 0) & (r3.coverage < 1)
    assert partial.any()
    edge = cv2.dilate(r1.mask.astype(np.uint8), np.ones((3, 3))) != cv2.erode(
        r1.mask.astype(np.uint8), np.ones((3, 3))
    )
    # away from the silhouette edge only where a sub-sample ray slips through a gap between two
    # parts at a joint (a pixel of a 160x120 image spans ~2.5 cm): a handful at most
    assert (~edge[partial]).sum() <= max(2, 0.02 * partial.sum())
    assert abs(r3.coverage.sum() - r1.mask.sum()) < 0.05 * r1.mask.sum()
    assert (r3.image <= r3.coverage[..., None] + 1e-6).all()  # premultiplied by coverage


def test_pixels_render_like_the_image_at_pixel_centres(body):
    q = body.random_configuration(np.random.default_rng(8), 0.4)
    cam = random_rig(np.random.default_rng(8), n=1, size=(160, 120))[0]
    r = render(body, q, cam)
    v, u = np.mgrid[0:120, 0:160]
    hits = render_pixels(body, q, cam, np.stack([u.ravel(), v.ravel()], 1).astype(float))
    np.testing.assert_array_equal(hits.labels, r.labels.ravel())
    np.testing.assert_allclose(hits.depth.astype(np.float32), r.depth.ravel(), rtol=0, atol=1e-6)


# --- agreement with the contour module ---------------------------------------------------------


def signed_distance(mask: np.ndarray) -> np.ndarray:
    """Sub-pixel signed distance to the boundary of a binary mask (> 0 inside), pixels: the
    boundary between two pixel centres of different value is put half-way."""
    m = mask.astype(np.uint8)
    inside = cv2.distanceTransform(m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    outside = cv2.distanceTransform(1 - m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.where(m > 0, inside - 0.5, 0.5 - outside).astype(np.float32)


def label_change_distance(labels: np.ndarray, points: np.ndarray, cone: np.ndarray) -> np.ndarray:
    """(M,) distance in pixels from each point to the nearest segment joining two 4-adjacent pixel
    centres, one labelled with the point's cone and one not (inf if none nearby)."""
    H, W = labels.shape
    out = np.full(len(points), np.inf)
    base = np.floor(points).astype(int)
    for du in range(-1, 3):
        for dv in range(-1, 3):
            a = base + (du, dv)
            for step in ((1, 0), (0, 1)):
                b = a + step
                ok = (a[:, 0] >= 0) & (a[:, 1] >= 0) & (b[:, 0] < W) & (b[:, 1] < H)
                la = labels[np.clip(a[:, 1], 0, H - 1), np.clip(a[:, 0], 0, W - 1)]
                lb = labels[np.clip(b[:, 1], 0, H - 1), np.clip(b[:, 0], 0, W - 1)]
                change = ok & ((la == cone) != (lb == cone))
                ab = np.asarray(step, float)
                u = np.clip(((points - a) @ ab), 0.0, 1.0)
                d = np.linalg.norm(a + u[:, None] * ab - points, axis=1)
                out = np.where(change, np.minimum(out, d), out)
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rendered_silhouettes_agree_with_the_predicted_visible_contours(body, seed):
    rng = np.random.default_rng(seed)
    rig = Rig.ring(4, (320, 240)) if seed == 0 else random_rig(rng)
    q = body.random_configuration(rng, 0.4)
    con = extremal_contours(body, q, rig)
    dist, change, sliver = [], [], []
    for j, cam in enumerate(rig):
        labels = render(body, q, cam).labels
        sel = con.visible & (con.camera == j)
        P, cone, normal = con.points[sel], con.cone[sel], con.normals[sel]
        for c in np.unique(cone):
            p = P[cone == c].astype(np.float32)
            sdf = signed_distance(labels == c)
            dist.append(np.abs(cv2.remap(sdf, p[:, 0].copy(), p[:, 1].copy(), cv2.INTER_LINEAR).ravel()))
        change.append(label_change_distance(labels, P, cone))
        # points where cone c shows less than 1 px wide (an occluder just inside the contour):
        # no pixel centre need fall on it, so the label image cannot show the change there
        s = np.linspace(0.05, 1.0, 20)
        inward = render_pixels(body, q, cam, (P[:, None] - s[None, :, None] * normal[:, None]).reshape(-1, 2))
        sliver.append(~(inward.labels.reshape(len(P), -1) == cone[:, None]).all(axis=1))
    dist, change, sliver = np.concatenate(dist), np.concatenate(change), np.concatenate(sliver)
    assert len(dist) > 1000
    # pixel-sampled boundary: the half-way rule errs by up to 0.5 px, about 0.2 px median
    assert np.median(dist) <= 0.5
    assert np.percentile(dist, 90) <= 0.75
    # every visible contour point of cone c is within 1 px of a c / not-c change of the labels
    # (slivers, a few % of the points next to joints, excluded; the bound keeps the test honest)
    assert sliver.mean() < 0.1
    assert (change[~sliver] <= 1.0).all(), np.sort(change[~sliver])[-5:]


@pytest.mark.parametrize("seed", [3, 4])
def test_silhouette_boundary_found_by_bisection_passes_through_the_contour_points(body, seed):
    """Sub-pixel version: cast rays along each point's image normal and bisect the change of
    label from cone c to not c; it falls on the predicted point (float precision)."""
    rng = np.random.default_rng(seed)
    rig = random_rig(rng, n=3)
    q = body.random_configuration(rng, 0.4)
    con = extremal_contours(body, q, rig)
    offsets = []
    for j, cam in enumerate(rig):
        sel = con.visible & (con.camera == j)
        P, cone, n = con.points[sel], con.cone[sel], con.normals[sel]
        lo, hi = P - n, P + n  # 1 px inside, 1 px outside
        ok = (render_pixels(body, q, cam, lo).labels == cone) & (
            render_pixels(body, q, cam, hi).labels != cone
        )
        assert ok.mean() > 0.9  # the rest: another part within 1 px inside or outside
        lo, hi, c = lo[ok], hi[ok], cone[ok]
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            inside = render_pixels(body, q, cam, mid).labels == c
            lo, hi = np.where(inside[:, None], mid, lo), np.where(inside[:, None], hi, mid)
        offsets.append(np.linalg.norm(0.5 * (lo + hi) - P[ok], axis=1))
    offsets = np.concatenate(offsets)
    assert len(offsets) > 500
    # 40 halvings of 2 px: 2e-12 px; allow 1e-6 px for the undistortion of the rays
    assert np.mean(offsets < 1e-6) > 0.97
    assert np.median(offsets) < 1e-6
