"""Overlays: the drawn contours lie on the rendered silhouette boundaries; contact sheets, video."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tracker.body import Body
from tracker.camera.rig import Rig
from tracker.contours import extremal_contours
from tracker.errors import TrackerError
from tracker.synth import render
from viz.overlay import (
    HIDDEN_BGR,
    VISIBLE_BGR,
    contact_sheet,
    contour_segments,
    crop_around,
    draw_contours,
    overlay_images,
    write_video,
)

SIZE = (240, 180)


@pytest.fixture(scope="module")
def body() -> Body:
    return Body.from_urdf(None)


@pytest.fixture(scope="module")
def pose(body) -> np.ndarray:
    """A walking-like pose: arms swung, one knee bent, so parts occlude each other."""
    q = body.neutral()
    names = list(body.joint_names)
    for joint, angle in [
        ("shoulder_l_flexion", 0.6), ("shoulder_r_flexion", -0.5), ("elbow_l_flexion", 0.7),
        ("hip_r_flexion", 0.4), ("knee_r_flexion", 0.8), ("hip_l_flexion", -0.2),
    ]:  # fmt: skip
        q[7 + names.index(joint)] = angle
    assert body.within_limits(q)
    return q


@pytest.fixture(scope="module")
def rig() -> Rig:
    return Rig.ring(3, SIZE)


def _label_boundary(labels: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels whose label differs from a 4-neighbour (occluding contours included)."""
    b = np.zeros(labels.shape, bool)
    dx = labels[:, 1:] != labels[:, :-1]
    dy = labels[1:, :] != labels[:-1, :]
    b[:, 1:] |= dx
    b[:, :-1] |= dx
    b[1:, :] |= dy
    b[:-1, :] |= dy
    return b


def _distance_to(mask: np.ndarray) -> np.ndarray:
    return cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def _drawn(canvas: np.ndarray, colour) -> np.ndarray:
    return np.all(canvas == np.array(colour, np.uint8), axis=2)


def test_drawn_contours_lie_on_the_silhouette_boundary(body, pose, rig):
    contours = extremal_contours(body, pose, rig, samples_per_line=20)
    checked = 0
    for j, cam in enumerate(rig.cameras):
        labels = render(body, pose, cam).labels
        near = _distance_to(_label_boundary(labels))
        blank = np.zeros((SIZE[1], SIZE[0], 3), np.uint8)
        canvas = draw_contours(blank, contours, j, antialias=False)
        visible = _drawn(canvas, VISIBLE_BGR)
        assert visible.sum() > 150, cam.name  # the body's outline is drawn
        # drawn visible pixels are pixels of the part boundaries of the rendered labels (the
        # boundary mask is two pixels wide, so an exact contour lands on it); allow 2% of them
        # one pixel off for rounding where two parts' outlines cross, none further
        d = near[visible]
        assert np.mean(d == 0) >= 0.98 and d.max() <= 1.0, (cam.name, np.percentile(d, [50, 99, 100]))
        checked += int(visible.sum())
    assert checked > 600


def test_contours_of_a_wrong_pose_are_off_the_boundary(body, pose, rig):
    """The boundary check can fail: the contours of the body moved 5 cm sideways are off it."""
    moved = pose.copy()
    moved[1] += 0.05
    contours = extremal_contours(body, moved, rig)
    cam = rig.cameras[0]
    near = _distance_to(_label_boundary(render(body, pose, cam).labels))
    canvas = draw_contours(np.zeros((SIZE[1], SIZE[0], 3), np.uint8), contours, 0, antialias=False)
    d = near[_drawn(canvas, VISIBLE_BGR)]
    assert np.mean(d == 0) < 0.5 and np.percentile(d, 50) >= 2.0


def test_hidden_contours_are_drawn_in_their_colour_where_a_part_is_in_front(body, pose, rig):
    contours = extremal_contours(body, pose, rig)
    hidden_total = 0
    for j, cam in enumerate(rig.cameras):
        labels = render(body, pose, cam).labels
        _, vis = contour_segments(contours, j)
        canvas = draw_contours(np.zeros((SIZE[1], SIZE[0], 3), np.uint8), contours, j, antialias=False)
        red = _drawn(canvas, HIDDEN_BGR)
        assert red.any() == (~vis).any()
        hidden_total += int(red.sum())
        # hidden points sit on the body (another part is in front of them), not on the background
        sel = (contours.camera == j) & ~contours.visible
        px = np.round(contours.points[sel]).astype(int)
        inside = (px[:, 0] >= 0) & (px[:, 0] < SIZE[0]) & (px[:, 1] >= 0) & (px[:, 1] < SIZE[1])
        on = labels[px[inside, 1], px[inside, 0]]
        if len(on):
            assert np.mean(on >= 0) > 0.9
    assert hidden_total > 0  # the pose has self-occlusions
    off = draw_contours(np.zeros((SIZE[1], SIZE[0], 3), np.uint8), contours, 0, show_hidden=False)
    assert not _drawn(off, HIDDEN_BGR).any()


def test_overlay_images_draws_every_named_camera_and_rejects_unknown_ones(body, pose, rig):
    images = {cam.name: np.full((SIZE[1], SIZE[0]), 90, np.uint8) for cam in rig.cameras[:2]}
    out = overlay_images(body, pose, rig, images)
    assert list(out) == ["cam0", "cam1"]
    for img in out.values():
        assert img.shape == (SIZE[1], SIZE[0], 3) and (img != 90).any()
    cropped = overlay_images(body, pose, rig, images, crop=(60, 90))
    assert all(img.shape == (90, 60, 3) for img in cropped.values())
    with pytest.raises(TrackerError, match="camX"):
        overlay_images(body, pose, rig, {"camX": images["cam0"]})


def test_crop_around_keeps_the_box_and_the_aspect():
    image = np.zeros((100, 200, 3), np.uint8)
    image[40:60, 90:110] = 255
    out = crop_around(image, np.array([90.0, 40.0, 109.0, 59.0]), (50, 50), margin=0.0)
    assert out.shape == (50, 50, 3)
    assert out[25, 25].tolist() == [255, 255, 255] and out[0, 0].tolist() == [0, 0, 0]
    whole = crop_around(image, np.full(4, np.nan), (100, 50))
    assert whole.shape == (50, 100, 3)


def test_contact_sheet_tiles_and_labels():
    tiles = {f"c{i}": np.full((30, 40, 3), 20 * i, np.uint8) for i in range(5)}
    sheet = contact_sheet(tiles, gap=2)
    assert sheet.shape == (2 * 30 + 2, 3 * 40 + 2 * 2, 3)  # 5 tiles: 3 columns, 2 rows
    assert (sheet[0:12, 0:30] == 255).any()  # the label text is white on a dark band


def test_contact_sheet_takes_mixed_sizes_without_resampling():
    """Portrait and landscape cameras in one rig: each tile centred in the largest cell."""
    a = np.full((30, 40, 3), 10, np.uint8)  # landscape
    b = np.full((50, 20, 3), 200, np.uint8)  # portrait
    sheet = contact_sheet([a, b], gap=2, background=(255, 255, 255))
    assert sheet.shape == (50, 2 * 40 + 2, 3)
    assert (sheet[10:40, 0:40] == 10).all()  # a, centred vertically in its 50-row cell
    assert (sheet[0:10, 0:40] == 255).all()
    assert (sheet[:, 42 + 10 : 42 + 30] == 200).all()  # b, centred horizontally
    assert (sheet[:, 42 : 42 + 10] == 255).all()


def test_write_video_round_trips_frame_count(tmp_path):
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) for _ in range(4)]
    assert write_video(tmp_path / "v.avi", frames, fps=10) == 4
    cap = cv2.VideoCapture(str(tmp_path / "v.avi"))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    assert n == 4
    with pytest.raises(TrackerError, match="extension"):
        write_video(tmp_path / "v.gif", frames, fps=10)
