"""Tests of tracker.camera: projection, Jacobian, rays, calibration files, ring rigs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tracker.camera import Camera
from tracker.camera.rig import Rig
from tracker.errors import CalibrationError


def random_camera(rng: np.random.Generator, name: str = "cam", distortion: bool = True) -> Camera:
    """A camera 3-5 m from the origin, looking roughly at it, with random mild distortion."""
    rvec = rng.normal(size=3)
    t = np.array([0.0, 0.0, 4.0]) + rng.uniform(-0.5, 0.5, 3)
    K = np.array([[800.0 + rng.uniform(-50, 50), 0, 320.5], [0, 810.0, 239.5], [0, 0, 1]])
    dist = rng.uniform(-1, 1, 5) * [0.2, 0.05, 1e-3, 1e-3, 0.01] if distortion else np.zeros(5)
    return Camera.from_rvec(name, K, dist, rvec, t, (640, 480))


def points_in_view(rng: np.random.Generator, cam: Camera, n: int) -> np.ndarray:
    """n world points at depth 2-6 m inside about the camera's field of view."""
    xy = rng.uniform(-0.35, 0.35, (n, 2))
    depth = rng.uniform(2.0, 6.0, n)
    x_cam = np.column_stack([xy * depth[:, None], depth])
    return (x_cam - cam.t) @ cam.R  # R.T @ (x_cam - t), row-wise


def test_project_matches_cv2_project_points_with_distortion():
    rng = np.random.default_rng(0)
    for i in range(5):
        cam = random_camera(rng, f"c{i}")
        X = points_in_view(rng, cam, 200)
        ref = cv2.projectPoints(X, cam.rvec, cam.t, cam.K, cam.dist)[0].reshape(-1, 2)
        # Same formula in double precision, different operation order: ~1e-13 px apart.
        np.testing.assert_allclose(cam.project(X), ref, rtol=0, atol=1e-9)


def test_project_without_distortion_matches_cv2_and_projection_matrix():
    rng = np.random.default_rng(1)
    cam = random_camera(rng, distortion=False)
    X = points_in_view(rng, cam, 100)
    ref = cv2.projectPoints(X, cam.rvec, cam.t, cam.K, None)[0].reshape(-1, 2)
    np.testing.assert_allclose(cam.project(X), ref, rtol=0, atol=1e-9)
    h = np.column_stack([X, np.ones(len(X))]) @ cam.P.T
    np.testing.assert_allclose(cam.project(X), h[:, :2] / h[:, 2:], rtol=0, atol=1e-9)


def test_project_keeps_leading_dimensions():
    rng = np.random.default_rng(2)
    cam = random_camera(rng)
    X = points_in_view(rng, cam, 12).reshape(3, 4, 3)
    assert cam.project(X).shape == (3, 4, 2)
    assert cam.project_jacobian(X).shape == (3, 4, 2, 3)
    np.testing.assert_array_equal(cam.project(X[1, 2]), cam.project(X)[1, 2])


@pytest.mark.parametrize("distortion", [True, False])
def test_project_jacobian_matches_central_differences(distortion):
    rng = np.random.default_rng(3)
    cam = random_camera(rng, distortion=distortion)
    X = points_in_view(rng, cam, 50)
    J = cam.project_jacobian(X)
    # Central differences, step 1e-6 m: truncation ~ h^2 * f / z^3 ~ 1e-10 px/m, round-off
    # ~ 1e-16 * 1e3 px / 1e-6 m ~ 1e-7 px/m; entries are ~ f / z ~ 100-400 px/m.
    h = 1e-6
    J_fd = np.empty_like(J)
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        J_fd[:, :, k] = (cam.project(X + e) - cam.project(X - e)) / (2 * h)
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-5)


def test_center_is_minus_rt_t_and_projects_nowhere():
    rng = np.random.default_rng(4)
    cam = random_camera(rng)
    np.testing.assert_allclose(cam.center, -cam.R.T @ cam.t, atol=1e-15)
    np.testing.assert_allclose(cam.to_camera(cam.center), np.zeros(3), atol=1e-12)


def test_in_front_splits_points_by_depth_and_behind_points_project_finite():
    rng = np.random.default_rng(5)
    cam = random_camera(rng)
    X = points_in_view(rng, cam, 20)
    mirrored = 2 * cam.center - X  # same rays, behind the camera
    assert cam.in_front(X).all()
    assert not cam.in_front(mirrored).any()
    assert not cam.in_front(cam.center[None])[0]
    assert np.isfinite(cam.project(mirrored)).all()
    assert np.isfinite(cam.project_jacobian(mirrored)).all()


def test_unproject_inverts_project_with_distortion():
    rng = np.random.default_rng(6)
    cam = random_camera(rng)
    X = points_in_view(rng, cam, 100)
    rays = cam.unproject(cam.project(X))
    expected = (X - cam.center) / np.linalg.norm(X - cam.center, axis=1, keepdims=True)
    # undistortion iterates to 1e-10 px; 1e-10 px / 800 px per radian is ~1e-13 rad.
    np.testing.assert_allclose(rays, expected, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)


def test_pixel_rays_world_hit_their_own_pixels():
    rng = np.random.default_rng(7)
    cam = random_camera(rng)
    rays = cam.pixel_rays_world()
    assert rays.shape == (480, 640, 3)
    assert not rays.flags.writeable
    v, u = 123, 456
    uv = cam.project(cam.center + 3.0 * rays[v, u])
    np.testing.assert_allclose(uv, [u, v], atol=1e-6)
    corners = cam.project(cam.center + 2.0 * rays[[0, -1], [0, -1]])
    np.testing.assert_allclose(corners, [[0, 0], [639, 479]], atol=1e-6)


def test_camera_stores_read_only_float64_and_pads_four_distortions():
    cam = Camera("a", np.diag([500, 500, 1]), [0.1, 0, 0, 0], np.eye(3), [0, 0, 1], (10.0, 20))
    assert cam.dist.shape == (5,) and cam.dist[4] == 0.0
    assert cam.K.dtype == np.float64 and not cam.K.flags.writeable
    assert cam.size == (10, 20) and isinstance(cam.size[0], int)
    with pytest.raises(ValueError):
        cam.t[0] = 1.0


@pytest.mark.parametrize(
    ("kwargs", "culprit"),
    [
        ({"K": np.eye(3)[:2]}, "K"),
        ({"K": np.diag([-500.0, 500, 1])}, "focal"),
        ({"K": [[500, 1, 0], [0, 500, 0], [0, 0, 1]]}, "K"),
        ({"dist": [0.1, 0.2, 0.3]}, "dist"),
        ({"R": np.diag([1.0, 1, -1])}, "not a rotation"),
        ({"R": 1.1 * np.eye(3)}, "not a rotation"),
        ({"t": [0, 0]}, "t"),
        ({"t": [0, np.nan, 1]}, "non-finite"),
        ({"size": (0, 480)}, "size"),
        ({"size": (640,)}, "size"),
    ],
)
def test_camera_raises_calibration_error_naming_field(kwargs, culprit):
    args = {"K": np.diag([500.0, 500, 1]), "dist": np.zeros(5), "R": np.eye(3), "t": [0, 0, 1]}
    args = {**args, "size": (640, 480), **kwargs}
    with pytest.raises(CalibrationError, match=culprit) as info:
        Camera("left", **args)
    assert "'left'" in str(info.value)


def test_rig_indexes_by_name_and_position():
    rig = Rig.ring(3)
    assert len(rig) == 3 and rig.names == ("cam0", "cam1", "cam2")
    assert rig["cam1"] is rig[1] and [c.name for c in rig] == list(rig.names)
    assert "cam2" in rig and "cam9" not in rig
    with pytest.raises(KeyError, match="cam0, cam1, cam2"):
        rig["cam9"]
    with pytest.raises(CalibrationError, match="duplicate"):
        Rig((rig[0], rig[0]))


def test_toml_round_trip_gives_identical_cameras(tmp_path):
    rng = np.random.default_rng(8)
    rig = Rig(tuple(random_camera(rng, f"cam_{i:02d}") for i in range(4)))
    path = tmp_path / "calib.toml"
    rig.save(path)
    loaded = Rig.load(path)
    assert loaded == rig  # bit-exact: floats are written with repr
    for a, b in zip(rig, loaded, strict=True):
        np.testing.assert_array_equal(a.rvec, b.rvec)
    loaded.save(tmp_path / "again.toml")
    assert (tmp_path / "again.toml").read_text() == path.read_text()


def test_toml_round_trip_of_ring_and_odd_names(tmp_path):
    c = Rig.ring(2)[0]
    odd = Camera.from_rvec('left cam "A"\t', c.K, c.dist, c.rvec, c.t, c.size)
    rig = Rig((*Rig.ring(2), odd))
    rig.save(tmp_path / "c.toml")
    assert Rig.load(tmp_path / "c.toml") == rig


def test_toml_round_trip_of_camera_built_from_matrix_is_within_rounding(tmp_path):
    rng = np.random.default_rng(10)
    R = cv2.Rodrigues(rng.normal(size=3))[0]
    cam = Camera("m", np.diag([500.0, 500, 1]), np.zeros(5), R, [0, 0, 3], (64, 48))
    Rig((cam,)).save(tmp_path / "m.toml")
    # R -> Rodrigues -> R in double precision: a few ulps.
    np.testing.assert_allclose(Rig.load(tmp_path / "m.toml")[0].R, R, rtol=0, atol=1e-15)


POSE2SIM_TOML = """\
[cam_01]
name = "cam_01"
size = [ 1088.0, 1920.0,]
matrix = [ [ 1677.6, 0.0, 543.9,], [ 0.0, 1677.2, 968.0,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.047, 0.145, -0.00024, 0.00055,]
rotation = [ 1.6614, 1.3045, -0.6828,]
translation = [ 0.6035, 0.9537, 4.0214,]
fisheye = false

[cam_02]
name = "cam_02"
size = [ 1088.0, 1920.0,]
matrix = [ [ 1681.2, 0.0, 539.5,], [ 0.0, 1680.9, 961.1,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.043, 0.123, 0.00011, -0.00012, 0.01,]
rotation = [ 1.2337, -1.0862, 1.1211,]
translation = [ -0.3401, 0.7431, 3.1175,]
fisheye = false

[metadata]
adjusted = false
error = 0.0
"""


def test_pose2sim_toml_loads(tmp_path):
    path = tmp_path / "Calib_board.toml"
    path.write_text(POSE2SIM_TOML)
    rig = Rig.load(path)
    assert rig.names == ("cam_01", "cam_02")
    c1, c2 = rig
    assert c1.size == (1088, 1920)
    np.testing.assert_array_equal(c1.K[0], [1677.6, 0.0, 543.9])
    np.testing.assert_array_equal(c1.dist, [-0.047, 0.145, -0.00024, 0.00055, 0.0])
    assert c2.dist[4] == 0.01
    np.testing.assert_array_equal(c1.R, cv2.Rodrigues(np.array([1.6614, 1.3045, -0.6828]))[0])
    np.testing.assert_array_equal(c2.t, [-0.3401, 0.7431, 3.1175])


def _edit(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new, 1)


@pytest.mark.parametrize(
    ("old", "new", "culprits"),
    [
        ("translation = [ 0.6035, 0.9537, 4.0214,]\n", "", ["[cam_01]", "'translation'"]),
        ("size = [ 1088.0, 1920.0,]\n", "", ["[cam_01]", "'size'"]),
        ("[ 0.0, 0.0, 1.0,],]", "]", ["[cam_01]", "'matrix'", "(3, 3)"]),
        ("[ 1677.6, 0.0,", "[ -1677.6, 0.0,", ["[cam_01]", "'matrix'", "focal"]),
        (
            "rotation = [ 1.6614, 1.3045, -0.6828,]",
            "rotation = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]",
            ["[cam_01]", "'rotation'", "not a rotation"],
        ),  # fmt: skip
        ("fisheye = false", "fisheye = true", ["[cam_01]", "fisheye"]),
        (
            "distortions = [ -0.047, 0.145,",
            'distortions = [ -0.047, "a",',
            ["[cam_01]", "'distortions'"],
        ),  # fmt: skip
    ],
)
def test_bad_toml_raises_calibration_error_naming_file_table_field(tmp_path, old, new, culprits):
    path = tmp_path / "bad.toml"
    path.write_text(_edit(POSE2SIM_TOML, old, new))
    with pytest.raises(CalibrationError) as info:
        Rig.load(path)
    for word in [str(path), *culprits]:
        assert word in str(info.value)


def test_unparsable_or_empty_toml_raises_calibration_error(tmp_path):
    (tmp_path / "a.toml").write_text("[cam\n")
    with pytest.raises(CalibrationError, match="a.toml"):
        Rig.load(tmp_path / "a.toml")
    (tmp_path / "b.toml").write_text("[metadata]\nerror = 0.0\n")
    with pytest.raises(CalibrationError, match="no camera"):
        Rig.load(tmp_path / "b.toml")
    with pytest.raises(CalibrationError, match="missing.toml"):
        Rig.load(tmp_path / "missing.toml")


def write_easymocap(folder, rig: Rig, rodrigues=True, hw=False, bad_rot=None, skip=()):
    """Write intri.yml / extri.yml the way EasyMocap does (cv2.FileStorage).

    ``bad_rot``: {name: 3x3} replacing Rot_<name>; ``skip``: keys not written.
    """

    def names(fs):
        fs.startWriteStruct("names", cv2.FileNode_SEQ)
        for c in rig:
            fs.write("", c.name)
        fs.endWriteStruct()

    fs = cv2.FileStorage(str(folder / "intri.yml"), cv2.FILE_STORAGE_WRITE)
    names(fs)
    for c in rig:
        for key, value in ((f"K_{c.name}", c.K), (f"dist_{c.name}", c.dist.reshape(1, 5))):
            if key not in skip:
                fs.write(key, value)
        if hw:
            fs.write(f"H_{c.name}", c.height)
            fs.write(f"W_{c.name}", c.width)
    fs.release()
    fs = cv2.FileStorage(str(folder / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    names(fs)
    for c in rig:
        if rodrigues:
            fs.write(f"R_{c.name}", c.rvec.reshape(3, 1))
        fs.write(f"Rot_{c.name}", (bad_rot or {}).get(c.name, c.R))
        fs.write(f"T_{c.name}", c.t.reshape(3, 1))
    fs.release()


def test_easymocap_yaml_loads_from_folder_or_intri_path(tmp_path):
    rng = np.random.default_rng(9)
    rig = Rig(tuple(random_camera(rng, name) for name in ("01", "02", "side")))
    write_easymocap(tmp_path, rig)
    # cv2.FileStorage writes doubles with 16 significant digits: not bit-exact, ~1e-16 relative.
    by_name = {n: (640, 480) for n in rig.names}
    for loaded in (
        Rig.load(tmp_path, size=(640, 480)),
        Rig.load(tmp_path / "intri.yml", by_name),
        Rig.load(tmp_path / "extri.yml", by_name),
    ):
        assert loaded.names == rig.names
        for a, b in zip(rig, loaded, strict=True):
            np.testing.assert_allclose(b.K, a.K, rtol=1e-15)
            np.testing.assert_allclose(b.dist, a.dist, rtol=1e-15)
            np.testing.assert_allclose(b.R, a.R, atol=1e-15)
            np.testing.assert_allclose(b.t, a.t, rtol=1e-15)
            assert b.size == (640, 480)


def test_easymocap_yaml_with_rotation_matrix_and_image_size(tmp_path):
    rig = Rig.ring(2)
    write_easymocap(tmp_path, rig, rodrigues=False, hw=True)
    loaded = Rig.load(tmp_path)
    assert loaded.names == rig.names and loaded[1].size == (640, 480)
    np.testing.assert_allclose(loaded[1].R, rig[1].R, atol=1e-15)


def test_easymocap_yaml_without_size_asks_for_it(tmp_path):
    write_easymocap(tmp_path, Rig.ring(2))
    with pytest.raises(CalibrationError, match="size=") as info:
        Rig.load(tmp_path)
    assert "'cam0'" in str(info.value) and "intri.yml" in str(info.value)


def test_easymocap_yaml_bad_rotation_names_file_and_key(tmp_path):
    write_easymocap(tmp_path, Rig.ring(2), rodrigues=False, bad_rot={"cam1": 2 * np.eye(3)})
    with pytest.raises(CalibrationError, match="not a rotation") as info:
        Rig.load(tmp_path, size=(640, 480))
    assert "extri.yml" in str(info.value) and "'Rot_cam1'" in str(info.value)


def test_easymocap_yaml_missing_matrix_names_file_and_key(tmp_path):
    write_easymocap(tmp_path, Rig.ring(2), skip=("K_cam0",))
    with pytest.raises(CalibrationError, match="'K_cam0'") as info:
        Rig.load(tmp_path, size=(640, 480))
    assert "intri.yml" in str(info.value)


def test_ring_cameras_see_target_at_image_centre():
    rig = Rig.ring()
    target = np.array([0.0, 0.0, 0.9])
    assert rig.names == tuple(f"cam{i}" for i in range(6))
    for cam in rig:
        np.testing.assert_allclose(cam.project(target), [319.5, 239.5], atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(cam.center[:2]), 4.0, atol=1e-12)
        np.testing.assert_allclose(cam.center[2], 1.2, atol=1e-12)
        # No roll: the camera x axis (first row of R) is horizontal, and image up is world up.
        assert abs(cam.R[0, 2]) < 1e-12
        assert cam.R[1, 2] < -0.99
        assert not cam.has_distortion


def test_ring_cameras_see_a_standing_person_entirely_and_large():
    # A 1.8 m person at the target: a 0.5 x 0.5 m box from the floor to 1.8 m, plus arms
    # stretched sideways (1.8 m span) at shoulder height, in both horizontal directions.
    box = np.array([[x, y, z] for x in (-0.25, 0.25) for y in (-0.25, 0.25) for z in (0, 1.8)])
    arms = np.array([[0, 0.9, 1.45], [0, -0.9, 1.45], [0.9, 0, 1.45], [-0.9, 0, 1.45]])
    person = np.vstack([box, arms])
    for cam in Rig.ring():
        uv = cam.project(person)
        assert cam.in_front(person).all()
        assert (uv >= 0).all() and (uv[:, 0] <= 639).all() and (uv[:, 1] <= 479).all()
        head, feet = cam.project(np.array([[0, 0, 1.8], [0, 0, 0.0]]))
        assert 0.5 * 480 < feet[1] - head[1] < 0.95 * 480  # fills most of the image height


def test_ring_cameras_are_evenly_spaced():
    rig = Rig.ring(4, size=(800, 600), radius=3.0)
    angles = [np.arctan2(c.center[1], c.center[0]) for c in rig]
    np.testing.assert_allclose(np.unwrap(angles), np.arange(4) * np.pi / 2, atol=1e-12)
    assert rig[0].size == (800, 600)


def test_a_scaled_camera_matches_a_resized_image():
    import cv2

    cam = Camera.look_at(
        "hd", (4.0, 0.5, 1.2), (0, 0, 0.9), (1920, 1080), 55.0, dist=[0.05, -0.01, 0.001, 0, 0]
    )
    half = cam.scaled(0.5)
    assert half.size == (960, 540)
    rng = np.random.default_rng(0)
    X = rng.uniform([-0.5, -0.5, 0.2], [0.5, 0.5, 1.8], (50, 3))
    # pixel centres: u_half = 0.5 (u + 0.5) - 0.5
    assert np.allclose(half.project(X), 0.5 * (cam.project(X) + 0.5) - 0.5, atol=1e-9)
    # and cv2.resize maps a dot at u to u_half
    img = np.zeros((1080, 1920), np.float32)
    img[500:504, 1000:1004] = 1.0  # centre (1001.5, 501.5)
    small = cv2.resize(img, half.size, interpolation=cv2.INTER_AREA)
    ys, xs = np.nonzero(small)
    w = small[ys, xs]
    assert np.isclose((xs * w).sum() / w.sum(), 0.5 * (1001.5 + 0.5) - 0.5)
    with pytest.raises(CalibrationError, match="hd"):
        cam.scaled(0.0)
