"""Property tests (hypothesis) of the contour geometry on random cones, poses and cameras.

Small bodies (one cone, built from URDF text) keep an example to a few milliseconds. Examples
are capped so that the file runs in seconds; under CI (``CI=true``) hypothesis is derandomised
so that a run is reproducible, elsewhere every run explores new examples.
"""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from tracker.body import Body
from tracker.body.cone import ray_cone_hits
from tracker.body.numdiff import fd_jacobian, relative_error
from tracker.camera import Camera
from tracker.camera.rig import Rig
from tracker.contours import extremal_contours
from tracker.errors import CalibrationError

PROFILE = dict(
    deadline=None,
    database=None,
    derandomize=os.environ.get("CI") == "true",
    suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow],
)
SIZE = (320, 240)

finite = dict(allow_nan=False, allow_infinity=False)


@st.composite
def cone_bodies(draw, min_radius_factor: float = 0.05) -> Body:
    """A one-cone body: half-axes 2-20 cm, a taper keeping 1 + k z >= ``min_radius_factor``."""
    a = draw(st.floats(0.02, 0.2, **finite))
    b = draw(st.floats(0.02, 0.2, **finite))
    z1 = draw(st.floats(-0.4, 0.0, **finite))
    z2 = draw(st.floats(z1 + 0.05, z1 + 0.8, **finite))
    # 1 + k z >= m at z1 < 0 and z2: k in [-(1 - m) / z2, (1 - m) / -z1]
    m = min_radius_factor
    k_lo = -(1 - m) / z2 if z2 > 1e-6 else -4.0
    k_hi = (1 - m) / -z1 if z1 < -1e-6 else 4.0
    k = draw(st.floats(max(k_lo, -4.0), min(k_hi, 4.0), **finite))
    xml = f"""<robot name="one" xmlns:tracker="https://github.com/tracker-mocap/tracker/urdf">
      <link name="part"><tracker:cone a="{a!r}" b="{b!r}" k="{k!r}" z1="{z1!r}" z2="{z2!r}"
        xyz="0 0 0" rpy="0 0 0"/></link></robot>"""
    return Body.from_xml(xml)


@st.composite
def poses(draw, body: Body) -> np.ndarray:
    """A free-flyer pose near (0, 0, 1) m with any orientation."""
    q = pin.neutral(body.model)
    q[:3] = [draw(st.floats(-0.3, 0.3, **finite)) for _ in range(2)] + [draw(st.floats(0.7, 1.3, **finite))]
    axis_angle = np.array([draw(st.floats(-np.pi, np.pi, **finite)) for _ in range(3)])
    q[3:7] = pin.Quaternion(pin.exp3(axis_angle)).coeffs()
    return q


@st.composite
def rigs(draw, n_max: int = 3, min_distance: float = 1.0, max_distance: float = 5.0) -> Rig:
    """1 to n_max cameras around the origin at 1 m height, any heading, elevation within 70
    degrees, distance in [min_distance, max_distance] m, random roll, focal and mild distortion."""
    cams = []
    for i in range(draw(st.integers(1, n_max))):
        heading = draw(st.floats(0, 2 * np.pi, **finite))
        elevation = draw(st.floats(-1.2, 1.2, **finite))
        r = draw(st.floats(min_distance, max_distance, **finite))
        target = np.array([draw(st.floats(-0.2, 0.2, **finite)) for _ in range(3)]) + [0, 0, 1.0]
        centre = target + r * np.array(
            [np.cos(elevation) * np.cos(heading), np.cos(elevation) * np.sin(heading), np.sin(elevation)]
        )
        dist = [draw(st.floats(-0.05, 0.05, **finite)), draw(st.floats(-0.01, 0.01, **finite)), 0.0, 0.0]
        try:
            cam = Camera.look_at(
                f"c{i}", centre, target, SIZE, draw(st.floats(40, 90, **finite)),
                draw(st.floats(-30, 30, **finite)), dist,
            )  # fmt: skip
        except CalibrationError:  # straight up or down: no roll-free pose
            assume(False)
        cams.append(cam)
    return Rig(tuple(cams))


def _all_finite(con) -> bool:
    arrays = (con.points, con.points_world, con.normals, con.local_jacobian, con.cone_jacobians)
    return all(np.all(np.isfinite(a)) for a in arrays)


@settings(max_examples=50, **PROFILE)
@given(data=st.data())
def test_random_cones_and_cameras_never_give_a_nan(data):
    # cameras anywhere from 1 cm to 8 m: inside the cone, on its axis, grazing it, far away
    body = data.draw(cone_bodies(min_radius_factor=0.01))
    q = data.draw(poses(body))
    rig = data.draw(rigs(n_max=4, min_distance=0.01, max_distance=8.0))
    for visibility in (False, True):
        con = extremal_contours(body, q, rig, visibility=visibility, samples_per_line=6)
        assert _all_finite(con)
        assert con.visible.dtype == bool and len(con.visible) == len(con)
        counts = con.counts
        assert counts.kept + counts.inside + counts.tangent + counts.behind + counts.short == len(rig)
    boxes = con.bounding_boxes(len(rig))
    assert np.all(np.isfinite(boxes[np.unique(con.camera)]))


def _hits(body, q, camera, pixels) -> np.ndarray:
    """(N,) bool: the ray through each pixel meets the cone (independent of the contour math)."""
    R, t = body.cone_poses(q)
    rays = camera.unproject(pixels)
    o = (camera.center - t[0]) @ R[0]
    d = rays @ R[0]
    params = body.cone_params.take(np.zeros(len(pixels), int))
    return np.isfinite(ray_cone_hits(np.broadcast_to(o, d.shape), d, params))


@settings(max_examples=40, **PROFILE)
@given(data=st.data())
def test_visible_contour_points_lie_on_the_silhouette_boundary(data):
    # radius >= 1 cm (1 + k z >= 0.5) and cameras within 4 m: the silhouette is at least ~2 px
    # wide, so half a pixel inward is inside it
    body = data.draw(cone_bodies(min_radius_factor=0.5))
    q = data.draw(poses(body))
    rig = data.draw(rigs(n_max=3, min_distance=1.0, max_distance=4.0))
    con = extremal_contours(body, q, rig, visibility=False, samples_per_line=8)
    assume(con.visible.any())
    for j, cam in enumerate(rig.cameras):
        sel = con.visible & (con.camera == j)
        if not sel.any():
            continue
        p, n = con.points[sel], con.normals[sel]
        # the convex solid's silhouette (caps included) is on the inner side of every
        # contour generator: 0.5 px inward meets the cone, 0.5 px outward misses it
        assert _hits(body, q, cam, p - 0.5 * n).all()
        assert not _hits(body, q, cam, p + 0.5 * n).any()


@settings(max_examples=30, **PROFILE)
@given(data=st.data(), sliding=st.booleans())
def test_the_jacobian_matches_finite_differences_wherever_defined(data, sliding):
    body = data.draw(cone_bodies(min_radius_factor=0.2))
    q = data.draw(poses(body))
    rig = data.draw(rigs(n_max=3))
    con = extremal_contours(body, q, rig, sliding=sliding, visibility=False, samples_per_line=5)
    assume(len(con) > 0)
    layout = (con.camera.tobytes(), con.cone.tobytes())
    eps = 1e-6

    def points(q_):
        other = extremal_contours(body, q_, rig, visibility=False, samples_per_line=5)
        return other.points if (other.camera.tobytes(), other.cone.tobytes()) == layout else None

    # defined: the same (camera, cone) pairs are kept on both sides of every difference
    for i in range(body.nv):
        dv = np.zeros(body.nv)
        dv[i] = eps
        assume(points(pin.integrate(body.model, q, dv)) is not None)
        assume(points(pin.integrate(body.model, q, -dv)) is not None)
    J_fd = fd_jacobian(body.model, points, q, eps=eps)
    if sliding:
        # central differences at eps = 1e-6: truncation ~ eps^2 |p'''| grows like 1/sin^3 of
        # the half angle (>= 0.05 rad kept), rounding ~ 1e-13 px / eps; 1e-5 covers both
        assert relative_error(con.jacobian, J_fd) < 1e-5
    else:
        # without the sliding term only the normal component is the derivative
        along = np.einsum("mi,mik->mk", con.normals, con.jacobian)
        along_fd = np.einsum("mi,mik->mk", con.normals, J_fd)
        assert relative_error(along, along_fd) < 1e-5


@settings(max_examples=8, **PROFILE)
@given(seed=st.integers(0, 2**31 - 1), spread=st.floats(0.0, 0.8, **finite))
def test_the_full_body_jacobian_matches_finite_differences(seed, spread):
    body = _humanoid()
    rng = np.random.default_rng(seed)
    q = body.random_configuration(rng, spread)
    rig = Rig.ring(3, SIZE)
    con = extremal_contours(body, q, rig, visibility=False, samples_per_line=3)
    layout = (con.camera.tobytes(), con.cone.tobytes())

    def points(q_):
        other = extremal_contours(body, q_, rig, visibility=False, samples_per_line=3)
        assume((other.camera.tobytes(), other.cone.tobytes()) == layout)
        return other.points

    J_fd = fd_jacobian(body.model, points, q, eps=1e-6)
    assert relative_error(con.jacobian, J_fd) < 1e-5


_HUMANOID: list[Body] = []


def _humanoid() -> Body:
    if not _HUMANOID:
        _HUMANOID.append(Body.from_urdf())
    return _HUMANOID[0]
