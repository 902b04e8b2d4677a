"""Shape parameters: the body of a vector, bounds, and the analytic shape Jacobian of contour
points and keypoints against finite differences and casadi AD."""

import casadi as ca
import numpy as np
import pytest

from tracker.body import Body
from tracker.body.shape import ShapeSpace
from tracker.camera.rig import Rig
from tracker.contours import extremal_contours
from tracker.errors import ModelError


@pytest.fixture(scope="module")
def space():
    return ShapeSpace(Body.from_urdf())


def test_the_ones_vector_is_the_base_body(space):
    body = space.body(space.ones())
    for c0, c1 in zip(space.base.cones, body.cones, strict=True):
        assert np.allclose([c0.shape.a, c0.shape.b, c0.shape.k, c0.shape.z1, c0.shape.z2],
                           [c1.shape.a, c1.shape.b, c1.shape.k, c1.shape.z1, c1.shape.z2])  # fmt: skip
    q = space.base.neutral()
    assert np.allclose(body.keypoints(q), space.base.keypoints(q), atol=1e-12)


def test_factors_change_radii_and_lengths_symmetrically(space):
    x = space.ones()
    x[space.names.index("thigh.a")] = 1.2
    x[space.names.index("shank.length")] = 1.05
    body = space.body(x)
    cones = {c.name: c.shape for c in body.cones}
    base = {c.name: c.shape for c in space.base.cones}
    for side in "rl":
        assert cones[f"thigh_{side}"].a == pytest.approx(1.2 * base[f"thigh_{side}"].a)
        assert cones[f"thigh_{side}"].b == pytest.approx(base[f"thigh_{side}"].b)
    seg, seg0 = body.segment_lengths(), space.base.segment_lengths()
    assert seg["shank_r"] == pytest.approx(1.05 * seg0["shank_r"], rel=1e-9)
    assert seg["shank_l"] == pytest.approx(1.05 * seg0["shank_l"], rel=1e-9)
    assert seg["thigh_r"] == pytest.approx(seg0["thigh_r"], rel=1e-9)


def test_shape_vector_of_wrong_size_raises_model_error(space):
    with pytest.raises(ModelError, match="shape vector"):
        space.body(np.ones(3))


@pytest.fixture(scope="module")
def taper_space():
    return ShapeSpace(Body.from_urdf(), taper=True)


def test_a_taper_factor_changes_k_over_the_cone_length(taper_space):
    space = taper_space
    x = space.ones()
    x[space.names.index("thigh.taper")] = 1.2
    x[space.names.index("thigh.length")] = 1.05  # the taper applies over the scaled length
    cones = {c.name: c.shape for c in space.body(x).cones}
    base = {c.name: c.shape for c in space.base.cones}
    for side in "rl":
        c, c0 = cones[f"thigh_{side}"], base[f"thigh_{side}"]
        # the section's scale at the far end moves by 0.2, the radii at z = 0 stay
        assert 1 + c.k * c.z2 == pytest.approx(1 + c0.k * c0.z2 + 0.2, rel=1e-12)
        assert (c.a, c.b) == pytest.approx((c0.a, c0.b))
    assert cones["shank_r"].k == pytest.approx(base["shank_r"].k)
    assert "head.taper" not in space.names and "pelvis.taper" not in space.names


@pytest.fixture(scope="module")
def shift_space():
    return ShapeSpace(Body.from_urdf(), taper=True, shifts=True)


def test_a_shift_moves_the_cones_not_the_joints(shift_space):
    space = shift_space
    x = space.ones()
    x[space.names.index("torso.shift_x")] = 1.3  # 30 mm forward
    x[space.names.index("foot.shift_x")] = 0.8  # 20 mm back
    x[space.names.index("trunk.length")] = 1.05  # the shift adds to the scaled placement
    body, scaled = (
        space.body(x),
        space.body(np.where(np.arange(space.size) == space.names.index("trunk.length"), 1.05, 1.0)),
    )
    q = body.neutral()
    assert np.allclose(body.keypoints(q), scaled.keypoints(q), atol=1e-12)
    cones = {c.name: c.link2cone.translation for c in body.cones}
    ref = {c.name: c.link2cone.translation for c in scaled.cones}
    assert np.allclose(cones["torso"] - ref["torso"], [0.03, 0, 0], atol=1e-12)
    for side in "rl":
        assert np.allclose(cones[f"foot_{side}"] - ref[f"foot_{side}"], [-0.02, 0, 0], atol=1e-12)
    assert np.allclose(cones["pelvis"], ref["pelvis"], atol=1e-12)
    assert space.describe(x)["shifts_m"]["torso.shift_x"] == pytest.approx(0.03)


@pytest.mark.parametrize("variant", ["plain", "taper+shifts"])
def test_shape_jacobian_matches_finite_differences(space, shift_space, variant):
    space = shift_space if variant == "taper+shifts" else space
    rng = np.random.default_rng(3)
    x = space.clip(1 + rng.uniform(-0.1, 0.1, space.size))
    body = space.body(x)
    q = body.random_configuration(rng, 0.3)
    rig = Rig.ring(3, (320, 240))
    con = extremal_contours(body, q, rig, visibility=False, samples_per_line=6)
    J = space.point_jacobian(body, x, q, con, rig)
    K = space.keypoint_jacobian(body, x, q)
    h = 1e-6  # central differences: truncation ~h^2, rounding ~1e-16 / h, both far below 1e-7
    for p in range(space.size):
        xp, xm = x.copy(), x.copy()
        xp[p] += h
        xm[p] -= h
        cp = extremal_contours(space.body(xp), q, rig, visibility=False, samples_per_line=6)
        cm = extremal_contours(space.body(xm), q, rig, visibility=False, samples_per_line=6)
        assert len(cp) == len(cm) == len(con)
        fd = (cp.points_world - cm.points_world) / (2 * h)
        assert np.abs(fd - J[:, :, p]).max() < 1e-7, space.names[p]
        fdk = (space.body(xp).keypoints(q) - space.body(xm).keypoints(q)) / (2 * h)
        assert np.abs(fdk - K[:, :, p]).max() < 1e-7, space.names[p]
    # every parameter moves something: none is a dead column
    assert np.all(np.abs(J).max(axis=(0, 1)) > 1e-3)


def test_casadi_agrees_with_the_radius_derivative(space):
    """One contour point rebuilt as a casadi expression of (a, b): AD gives d X_world / d(a, b)."""
    rng = np.random.default_rng(8)
    body = space.base
    q = body.random_configuration(rng, 0.3)
    rig = Rig.ring(2, (320, 240))
    con = extremal_contours(body, q, rig, visibility=False, samples_per_line=4)
    J = space.point_jacobian(body, space.ones(), q, con, rig)
    R, t = body.cone_poses(q)
    fitted = np.flatnonzero(space.cone_group[con.cone] >= 0)
    for m in rng.choice(fitted, 6, replace=False):
        ci, j = con.cone[m], con.camera[m]
        s0 = body.cones[ci].shape
        ab = ca.SX.sym("ab", 2)
        a, b = ab[0], ab[1]
        c = R[ci].T @ (rig[j].center - t[ci])
        F, G, H = b * c[0], a * c[1], -a * b * (1 + s0.k * c[2])
        sign = 1.0 if con.line[m] == 0 else -1.0
        theta = ca.atan2(G, F) + sign * ca.acos(-H / ca.sqrt(F * F + G * G))
        z = (R[ci].T @ (con.points_world[m] - t[ci]))[2]
        w = 1 + s0.k * z
        X = ca.DM(R[ci]) @ ca.vertcat(a * w * ca.cos(theta), b * w * ca.sin(theta), z) + ca.DM(t[ci])
        f = ca.Function("f", [ab], [X, ca.jacobian(X, ab)])
        Xv, Jv = (np.asarray(v) for v in f([s0.a, s0.b]))
        assert np.allclose(Xv.ravel(), con.points_world[m], atol=1e-12)
        g = space.cone_group[ci]
        # d/d(factor) = a0 d/da at x = 1
        assert np.allclose(J[m][:, [2 * g, 2 * g + 1]], Jv * [s0.a, s0.b], atol=1e-10)


def test_calibrated_urdf_round_trips_through_body_and_yourdfpy(space, tmp_path):
    yourdfpy = pytest.importorskip("yourdfpy")
    x = space.ones()
    x[space.names.index("torso.b")] = 1.15
    x[space.names.index("thigh.length")] = 0.96
    body = space.body(x)
    path = tmp_path / "subject.urdf"
    path.write_text(body.description.xml)
    back = Body.from_urdf(path)
    assert [c.shape for c in back.cones] == [c.shape for c in body.cones]
    q = back.neutral()
    assert np.allclose(back.keypoints(q), body.keypoints(q), atol=1e-12)
    robot = yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=True)
    assert set(body.joint_names) <= set(robot.joint_names)


def test_casadi_agrees_with_the_taper_derivative(taper_space):
    """One contour point of a limb cone as a casadi expression of k (the sample's z fixed)."""
    space = taper_space
    rng = np.random.default_rng(9)
    body = space.base
    q = body.random_configuration(rng, 0.3)
    rig = Rig.ring(2, (320, 240))
    con = extremal_contours(body, q, rig, visibility=False, samples_per_line=4)
    J = space.point_jacobian(body, space.ones(), q, con, rig)
    R, t = body.cone_poses(q)
    tapered = np.flatnonzero(space.cone_taper[con.cone] >= 0)
    for m in rng.choice(tapered, 6, replace=False):
        ci, j = con.cone[m], con.camera[m]
        s0 = body.cones[ci].shape
        k = ca.SX.sym("k")
        c = R[ci].T @ (rig[j].center - t[ci])
        F, G, H = s0.b * c[0], s0.a * c[1], -s0.a * s0.b * (1 + k * c[2])
        sign = 1.0 if con.line[m] == 0 else -1.0
        theta = ca.atan2(G, F) + sign * ca.acos(-H / ca.sqrt(F * F + G * G))
        z = (R[ci].T @ (con.points_world[m] - t[ci]))[2]
        w = 1 + k * z
        X = ca.DM(R[ci]) @ ca.vertcat(s0.a * w * ca.cos(theta), s0.b * w * ca.sin(theta), z) + ca.DM(t[ci])
        f = ca.Function("f", [k], [X, ca.jacobian(X, k)])
        Xv, Jv = (np.asarray(v) for v in f(s0.k))
        assert np.allclose(Xv.ravel(), con.points_world[m], atol=1e-12)
        # d/d(factor) = d/dk / (z2 - z1)
        assert np.allclose(J[m][:, space.cone_taper[ci]], Jv.ravel() / (s0.z2 - s0.z1), atol=1e-10)
