"""Extremal contours: geometry, Jacobians (finite differences, casadi AD), degenerate cases,
visibility."""

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_rig

from tracker.body import Body
from tracker.body.cone import ray_cone_hits
from tracker.body.numdiff import fd_jacobian, relative_error
from tracker.camera import Camera
from tracker.camera.rig import Rig
from tracker.contours import extremal_contours
from tracker.contours.autodiff import contour_point_jacobian


def hits_cone(body, cone_index, q, camera, pixels):
    """Independent check: does the ray through each pixel meet this cone? (N,) bool."""
    R, t = body.cone_poses(q)
    rays = camera.unproject(pixels)  # world unit directions (undistorted with OpenCV)
    o = (camera.center - t[cone_index]) @ R[cone_index]
    d = rays @ R[cone_index]
    params = body.cone_params.take(np.full(len(pixels), cone_index))
    return np.isfinite(ray_cone_hits(np.broadcast_to(o, d.shape), d, params))


@pytest.mark.parametrize("seed", [0, 1])
def test_visible_contour_points_lie_on_the_cone_silhouette_boundary(body, seed):
    rng = np.random.default_rng(seed)
    rig = random_rig(rng)
    q = body.random_configuration(rng, 0.4)
    res = extremal_contours(body, q, rig, visibility=False)
    assert res.visible.sum() > 500
    # 0.5 px inward the ray meets the cone, 0.5 px outward it misses: the cone's silhouette
    # boundary passes within 0.5 px of the point (ray casting independent of the contour math)
    for j, cam in enumerate(rig.cameras):
        for ci in range(len(body.cones)):
            sel = res.visible & (res.camera == j) & (res.cone == ci)
            if not sel.any():
                continue
            p, n = res.points[sel], res.normals[sel]
            assert hits_cone(body, ci, q, cam, p - 0.5 * n).all()
            assert not hits_cone(body, ci, q, cam, p + 0.5 * n).any()


def test_image_normals_are_perpendicular_to_the_projected_contour(body):
    rig = Rig.ring(size=(320, 240))  # no distortion: projected rulings are straight lines
    q = body.random_configuration(np.random.default_rng(3), 0.4)
    res = extremal_contours(body, q, rig, samples_per_line=10)
    lines = res.points.reshape(-1, 10, 2)
    direction = lines[:, -1] - lines[:, 0]
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    n = res.normals.reshape(-1, 10, 2)
    assert np.allclose(np.linalg.norm(res.normals, axis=1), 1.0)
    assert np.abs(np.einsum("lsi,li->ls", n, direction)).max() < 1e-9


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jacobian_with_sliding_matches_finite_differences(body, seed):
    rng = np.random.default_rng(10 + seed)
    rig = random_rig(rng, n=3)
    q = body.random_configuration(rng, 0.4)
    res = extremal_contours(body, q, rig)

    def points(q_):
        other = extremal_contours(body, q_, rig)
        assert len(other) == len(res)  # the same pairs are kept along the differences
        return other.points

    J_fd = fd_jacobian(body.model, points, q, eps=1e-6)
    # central differences, eps = 1e-6: truncation ~ eps^2 |d3p|, rounding ~ 1e-13 px / eps
    assert relative_error(res.jacobian, J_fd) < 1e-6


def test_without_sliding_only_the_normal_components_match(body):
    rng = np.random.default_rng(7)
    rig = random_rig(rng, n=3)
    q = body.random_configuration(rng, 0.4)
    res = extremal_contours(body, q, rig, sliding=False)
    J_fd = fd_jacobian(body.model, lambda q_: extremal_contours(body, q_, rig).points, q)
    n = res.normals
    tangent = np.stack([-n[:, 1], n[:, 0]], axis=1)

    def along(d, J):
        return np.einsum("mi,mik->mk", d, J)

    # B is tangent to the image contour: dropping it leaves the normal velocity exact ...
    assert relative_error(along(n, res.jacobian), along(n, J_fd)) < 1e-6
    # ... and the tangential one wrong (by ~10% here, far above the FD noise)
    assert relative_error(along(tangent, res.jacobian), along(tangent, J_fd)) > 1e-2


def test_casadi_automatic_differentiation_agrees_with_the_analytic_jacobian(body):
    rng = np.random.default_rng(5)
    rig = random_rig(rng, n=2)
    q = body.random_configuration(rng, 0.4)
    res = extremal_contours(body, q, rig, samples_per_line=5)
    R, t = body.cone_poses(q)
    picks = rng.choice(len(res), size=12, replace=False)
    for m in picks:
        c, j = res.cone[m], res.camera[m]
        shape = body.cones[c].shape
        s = (m % 5 + 0.5) / 5
        z = shape.z1 + s * (shape.z2 - shape.z1)
        p, J = contour_point_jacobian(shape, z, int(res.line[m]), rig[j], R[c], t[c])
        assert np.allclose(p, res.points[m], atol=1e-9)
        # both are exact derivatives evaluated in floating point
        assert relative_error(res.local_jacobian[m], J) < 1e-9


# --- degenerate cases -----------------------------------------------------------------------


def _camera_at(centre, target, name="d"):
    return Camera.look_at(name, centre, target, (320, 240), 60.0)


def _cone_index(body, name):
    return [c.name for c in body.cones].index(name)


def test_camera_inside_a_cone_drops_that_pair_without_nan(body):
    q = body.neutral()
    R, t = body.cone_poses(q)
    i = _cone_index(body, "torso")
    centre = t[i] + R[i] @ np.array([0, 0, 0.1])  # on the torso's axis, inside it
    rig = Rig((_camera_at(centre, centre + np.array([1.0, 0, 0])),))
    res = extremal_contours(body, q, rig)
    assert res.counts.inside >= 1
    assert not np.any(res.cone == i)
    assert np.all(np.isfinite(res.points)) and np.all(np.isfinite(res.local_jacobian))


def test_camera_on_a_cone_axis_outside_it_drops_that_pair(body):
    q = body.neutral()
    R, t = body.cone_poses(q)
    i = _cone_index(body, "thigh_r")  # the thigh's axis points down: look from below the floor
    centre = t[i] + R[i] @ np.array([0, 0, 3.0])
    rig = Rig((_camera_at(centre, t[i] + np.array([1e-3, 0, 0])),))
    res = extremal_contours(body, q, rig)
    assert not np.any(res.cone == i)
    assert res.counts.inside + res.counts.tangent >= 1
    assert np.all(np.isfinite(res.points)) and np.all(np.isfinite(res.normals))


def test_near_tangency_is_dropped_and_counted(body):
    # A camera almost on the surface's extension: the two generators nearly merge.
    q = body.neutral()
    R, t = body.cone_poses(q)
    i = _cone_index(body, "clavicle_r")  # a cylinder (k = 0) along the clavicle
    a = body.cones[i].shape.a
    centre = t[i] + R[i] @ np.array([a * 1.0005, 0, 2.0])  # just outside the cylinder
    rig = Rig((_camera_at(centre, t[i]),))
    res = extremal_contours(body, q, rig)
    assert res.counts.tangent >= 1
    assert not np.any(res.cone == i)


def test_root_at_theta_pi_h_equals_f_is_handled(body):
    # H = F (the paper's tan(theta/2) quadratic divides by H - F = 0): theta = pi is a root.
    q = body.neutral()
    R, t = body.cone_poses(q)
    i = _cone_index(body, "abdomen")
    s = body.cones[i].shape
    cz = 0.1
    c = np.array([-s.a * (1 + s.k * cz), 2.0, cz])  # b cx = -ab(1 + k cz): H = F
    centre = t[i] + R[i] @ c
    rig = Rig((_camera_at(centre, t[i] + R[i] @ np.array([0, 0, 0.1])),))
    res = extremal_contours(body, q, rig, visibility=False)
    sel = res.cone == i
    assert sel.any()
    X_cone = (res.points_world[sel] - t[i]) @ R[i]
    theta = np.arctan2(X_cone[:, 1] / s.b, X_cone[:, 0] / s.a)
    assert np.isclose(np.abs(theta), np.pi, atol=1e-9).any()
    J_fd = fd_jacobian(body.model, lambda q_: extremal_contours(body, q_, rig, visibility=False).points, q)
    assert relative_error(res.jacobian, J_fd) < 1e-6


def test_a_cylinder_cone_has_parallel_contours_and_exact_jacobian(tmp_path):
    xml = """<robot name="one" xmlns:tracker="https://github.com/tracker-mocap/tracker/urdf">
      <link name="tube"><tracker:cone a="0.1" b="0.06" k="0" z1="-0.3" z2="0.3" xyz="0 0 0" rpy="0 0 0"/></link>
    </robot>"""
    body = Body.from_xml(xml)
    assert body.nv == 6
    rng = np.random.default_rng(2)
    rig = random_rig(rng, n=3, distortion=False)
    q = pin.neutral(body.model)
    q[2] = 0.9
    q[3:7] = pin.Quaternion(pin.exp3(np.array([0.3, -0.2, 0.5]))).coeffs()
    res = extremal_contours(body, q, rig)
    assert res.counts.kept == 3
    J_fd = fd_jacobian(body.model, lambda q_: extremal_contours(body, q_, rig).points, q)
    assert relative_error(res.jacobian, J_fd) < 1e-6
    # the two generators are parallel rulings in 3-D
    R, t = body.cone_poses(q)
    X = (res.points_world - t[0]) @ R[0]
    for j in range(3):
        for line in (0, 1):
            pts = X[(res.camera == j) & (res.line == line)]
            assert np.allclose(pts[:, :2], pts[0, :2], atol=1e-12)


# --- visibility -----------------------------------------------------------------------------


def _brute_force_hidden(body, q, rig, res):
    """Hidden flags by casting every point's ray against every other cone (no broad phase)."""
    R, t = body.cone_poses(q)
    hidden = np.zeros(len(res), bool)
    for ci in range(len(body.cones)):
        other = res.cone != ci
        centres = np.array([c.center for c in rig.cameras])[res.camera]
        o = np.einsum("ji,mj->mi", R[ci], centres - t[ci])
        d = np.einsum("ji,mj->mi", R[ci], res.points_world - centres)
        hit = ray_cone_hits(o, d, body.cone_params.take(np.full(len(res), ci)))
        hidden |= other & (hit < 1 - 1e-9)
    return hidden


def test_arm_in_front_of_torso_hides_the_torso_contour_behind_it_only(body):
    q = body.neutral()
    q[7 + body.joint_names.index("shoulder_r_flexion")] = np.pi / 2  # right arm straight forward
    shoulder = body.keypoints(q)[body.keypoint_names.index("RShoulder")]
    right = _camera_at(shoulder + np.array([0.0, -4.0, 0.0]), shoulder, "right")
    left = _camera_at(shoulder + np.array([0.0, 4.0, 0.0]), shoulder, "left")
    rig = Rig((right, left))
    res = extremal_contours(body, q, rig)
    plain = extremal_contours(body, q, rig, visibility=False)
    assert np.array_equal(res.points, plain.points)
    hidden = plain.visible & ~res.visible
    # the broad phase misses nothing: same flags as casting against every cone
    assert np.array_equal(hidden, plain.visible & _brute_force_hidden(body, q, rig, res))

    torso = _cone_index(body, "torso")
    arm = [_cone_index(body, n) for n in ("upper_arm_r", "forearm_r", "hand_r")]
    R, t = body.cone_poses(q)

    def hidden_by_arm(sel):
        centres = np.array([c.center for c in rig.cameras])[res.camera[sel]]
        out = np.zeros(sel.sum(), bool)
        for ci in arm:
            o = np.einsum("ji,mj->mi", R[ci], centres - t[ci])
            d = np.einsum("ji,mj->mi", R[ci], res.points_world[sel] - centres)
            out |= ray_cone_hits(o, d, body.cone_params.take(np.full(sel.sum(), ci))) < 1 - 1e-9
        return out

    in_right = (res.cone == torso) & (res.camera == 0)
    by_arm = hidden_by_arm(in_right)
    assert by_arm.sum() >= 3  # the arm hides part of the torso's front contour ...
    front = res.points_world[in_right][by_arm]
    assert np.all(front[:, 0] > 0)  # ... at the front (x > 0) ...
    assert np.all(np.abs(front[:, 2] - shoulder[2]) < 0.08)  # ... at the arm's height
    assert not res.visible[np.nonzero(in_right)[0][by_arm]].any()
    # seen from the left, the arm is behind the torso: it hides none of it
    in_left = (res.cone == torso) & (res.camera == 1)
    assert not hidden_by_arm(in_left).any()


def test_points_outside_the_image_are_not_visible(body):
    q = body.neutral()
    cam = Camera.look_at("tight", (4.0, 0, 1.5), (0, 0, 1.5), (160, 120), 20.0)  # sees the head only
    res = extremal_contours(body, q, Rig((cam,)), visibility=False)
    inside = (res.points >= 0).all(axis=1) & (res.points[:, 0] <= 159) & (res.points[:, 1] <= 119)
    assert np.array_equal(res.visible, inside)
    assert (~inside).sum() > 0 and inside.sum() > 0
