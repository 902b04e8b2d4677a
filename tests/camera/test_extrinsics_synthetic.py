"""The rig recovered from a checkerboard rendered through known cameras (``irregular_rig``:
five cameras 3.4-4.6 m from the centre, 640 x 480, with lens distortion), with 0.3 px of
Gaussian noise added to every detected corner; and the extrinsics' errors on bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tracker.camera.board_detection import BoardView, detect_board
from tracker.camera.boards import Checkerboard
from tracker.camera.camera import Camera
from tracker.camera.extrinsics import calibrate_extrinsics
from tracker.camera.intrinsics import Intrinsics
from tracker.camera.rig import Rig
from tracker.errors import CalibrationError
from tracker.synth.board_images import board_facing, board_on_floor, render_board
from tracker.synth.rigs import irregular_rig

BOARD = Checkerboard(9, 6, 0.12)  # 1.2 x 0.84 m: squares of ~17 px at 4 m
NOISE_PX = 0.3


def known_intrinsics(rig: Rig) -> list[Intrinsics]:
    """The true K and distortion (what ``--intrinsics`` passes)."""
    return [
        Intrinsics(c.K, c.dist, c.size, 0.0, (), np.zeros(0), (), np.zeros((0, 3)), np.zeros((0, 3)))
        for c in rig
    ]


def observe(rig: Rig, placements, seed: int) -> dict:
    """{(camera, placement): view} of the rendered boards, 0.3 px noise on the corners. Cameras
    behind a board (they would see its blank back) are not rendered."""
    rng = np.random.default_rng(seed)
    views = {}
    for c, cam in enumerate(rig):
        for p, T in enumerate(placements):
            if (T[:3, :3].T @ (cam.center - T[:3, 3]))[2] > 0:
                continue
            v = detect_board(BOARD, render_board(cam, BOARD, T, supersample=2, rng=rng))
            if isinstance(v, BoardView):
                views[c, p] = BoardView(
                    v.ids, v.corners_px + rng.normal(0, NOISE_PX, v.corners_px.shape), v.blur_px
                )
    return views


def angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.degrees(np.linalg.norm(Rotation.from_matrix(Ra @ Rb.T).as_rotvec())))


@pytest.fixture(scope="module")
def ring():
    """The board waved near the rig's centre, facing between two neighbouring cameras (so each
    placement is seen by two or three), 40 placements."""
    rig = irregular_rig((640, 480))
    rng = np.random.default_rng(1)
    az = np.sort([np.arctan2(c.center[1], c.center[0]) for c in rig])
    between = (az + np.r_[az[1:], az[0] + 2 * np.pi]) / 2
    placements = []
    for k in range(40):
        a = between[k % 5] + rng.uniform(-0.2, 0.2)
        centre = np.array([0.0, 0.0, 0.9]) + rng.uniform(-0.4, 0.4, 3)
        placements.append(board_facing(BOARD, centre, [np.cos(a), np.sin(a)], rng.uniform(-0.3, 0.3, 3)))
    return rig, observe(rig, placements, seed=2)


def test_the_rig_is_recovered_in_the_first_cameras_frame(ring):
    rig, views = ring
    ext = calibrate_extrinsics(BOARD, known_intrinsics(rig), rig.names, views, world="camera")
    ref = rig[0]
    R_true = [c.R @ ref.R.T for c in rig]  # the true rig in camera 0's frame
    C_true = np.array([ref.R @ (c.center - ref.center) for c in rig])
    C = np.array([c.center for c in ext.cameras])
    # 0.3 px per coordinate is 0.42 px per corner: what is left after the fit
    assert all(0.35 < e < 0.5 for e in ext.rms_px.values()), ext.rms_px
    # The rig's shape, the calibration's real product: compared after the rigid motion that
    # best aligns it on the truth (Kabsch), since camera 0's own pose error is arbitrary gauge.
    # The targets: centres within 5 mm, rotations within 0.2 degrees.
    a, b = C - C.mean(axis=0), C_true - C_true.mean(axis=0)
    U, _, Vt = np.linalg.svd(a.T @ b)
    A = (U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt).T
    centre_mm = 1000 * np.linalg.norm(a @ A.T - b, axis=1)
    rot_deg = [angle_deg(c.R @ A.T, r) for c, r in zip(ext.cameras, R_true, strict=True)]
    assert centre_mm.max() < 5.0, centre_mm
    assert max(rot_deg) < 0.2, rot_deg
    # In camera 0's frame as written, errors add up around the ring: 1 cm, 0.3 degrees
    assert 1000 * np.linalg.norm(C - C_true, axis=1).max() < 10.0
    assert max(angle_deg(c.R, r) for c, r in zip(ext.cameras, R_true, strict=True)) < 0.3
    assert ext.cameras[0].R == pytest.approx(np.eye(3)) and ext.cameras[0].t == pytest.approx(np.zeros(3))


def test_the_world_frame_sits_on_the_floor_board_z_up():
    """Three cameras 2-3 m up looking down at a board on the floor (frame 0) and waved boards."""
    dist = (-0.1, 0.04, 0.001, -0.001, 0.0)
    rig = Rig(tuple(Camera.look_at(f"cam{i}", (3.0 * np.cos(a), 3.0 * np.sin(a), h), (0.4, 0.3, 0.3), (640, 480), 60, dist=dist)
                    for i, (a, h) in enumerate([(-0.6, 2.0), (0.3, 2.6), (1.2, 2.2)])))  # fmt: skip
    rng = np.random.default_rng(4)
    placements = [board_on_floor()] + [
        board_facing(BOARD, np.array([0.4, 0.3, 1.0]) + rng.uniform(-0.3, 0.3, 3), [np.cos(a), np.sin(a)], rng.uniform(-0.3, 0.3, 3))
        for a in rng.uniform(-0.6, 1.2, 8)
    ]  # fmt: skip
    views = observe(rig, placements, seed=5)
    assert all((c, 0) in views for c in range(3)), "every camera must see the floor board"
    ext = calibrate_extrinsics(
        BOARD, known_intrinsics(rig), rig.names, views, world="board", floor_placement=0
    )
    assert ext.world_placement == 0
    for got, true in zip(ext.cameras, rig, strict=True):
        # the floor board is the world: its first corner the origin, X along its rows, Z up.
        # The frame rests on one placement's 54 corners, seen obliquely: 5 mm, 0.2 degrees
        assert 1000 * np.linalg.norm(got.center - true.center) < 5.0, (got.name, got.center, true.center)
        assert angle_deg(got.R, true.R) < 0.2
    # the default floor is the placement most cameras see, the first of those: here frame 0 too
    assert calibrate_extrinsics(BOARD, known_intrinsics(rig), rig.names, views).world_placement == 0


def test_a_camera_sharing_no_board_view_is_named_and_left_out_only_if_asked(ring):
    rig, views = ring
    # cam4 keeps only the placements no other camera sees
    others = {p for (c, p) in views if c != 4}
    lonely = {k: v for k, v in views.items() if k[0] != 4 or k[1] not in others}
    lonely.update({(4, 99): next(v for (c, p), v in views.items() if c == 4)})  # a view of its own
    with pytest.raises(
        CalibrationError, match=r"camera\(s\) cam4 share no board view with cam0, cam1, cam2, cam3.*--partial"
    ):
        calibrate_extrinsics(BOARD, known_intrinsics(rig), rig.names, lonely, world="camera")
    ext = calibrate_extrinsics(BOARD, known_intrinsics(rig), rig.names, lonely, world="camera", partial=True)
    assert ext.left_out == ("cam4",)
    assert [c.name for c in ext.cameras] == ["cam0", "cam1", "cam2", "cam3"]


def test_bad_input_is_a_clear_error(ring):
    rig, views = ring
    intr = known_intrinsics(rig)
    blind = {k: v for k, v in views.items() if k[0] != 2}
    with pytest.raises(CalibrationError, match=r"camera\(s\) cam2: no board found in any frame"):
        calibrate_extrinsics(BOARD, intr, rig.names, blind)
    alone = {(c, p + 100 * c): v for (c, p), v in views.items()}  # no placement seen by two cameras
    with pytest.raises(CalibrationError, match="never seen by two cameras at once"):
        calibrate_extrinsics(BOARD, intr, rig.names, alone)
    with pytest.raises(CalibrationError, match="a half turn maps it onto itself"):
        calibrate_extrinsics(Checkerboard(9, 7, 0.1), intr, rig.names, views)
    with pytest.raises(CalibrationError, match="--floor-frame 999"):
        calibrate_extrinsics(BOARD, intr, rig.names, views, floor_placement=999)
