"""A camera's intrinsics recovered from checkerboard images rendered through it (our camera
model, with lens distortion), with 0.3 px of Gaussian noise added to the detected corners."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.camera.board_detection import BoardView, detect_board
from tracker.camera.boards import Checkerboard
from tracker.camera.camera import Camera
from tracker.camera.intrinsics import calibrate_intrinsics, coverage, select_views
from tracker.errors import CalibrationError
from tracker.synth.board_images import board_facing, render_board
from tracker.synth.rigs import irregular_rig

BOARD = Checkerboard(9, 6, 0.05)
NOISE_PX = 0.3


def distortion_difference_px(K: np.ndarray, dist_a, dist_b, pixels: np.ndarray) -> float:
    """Largest pixel gap, at ``pixels`` (N, 2), between a pixel and the same pixel undistorted
    with ``dist_a`` and distorted again with ``dist_b``, both through ``K`` (3, 3): the two
    distortions' disagreement alone (focal length and principal point compared apart)."""
    a = Camera("a", K, dist_a, np.eye(3), np.zeros(3), (1, 1))
    b = Camera("b", K, dist_b, np.eye(3), np.zeros(3), (1, 1))
    return float(np.linalg.norm(b.project(a.unproject(pixels)) - pixels, axis=1).max())


@pytest.fixture(scope="module")
def views():
    cam = irregular_rig((640, 480))[2]  # k1 = -0.16: a visibly barrel lens
    rng = np.random.default_rng(0)
    out = []
    # 20 views of the board (0.5 m wide, half the image) at 0.8-1.0 m, its centre across the
    # middle of the image, tilted up to 40 degrees: any seed of these gives focal lengths within
    # 0.2 % (tried: 0-5), so the 0.5 % below is not a tuned pass
    centres = [(0.35, 0.35), (0.65, 0.35), (0.35, 0.65), (0.65, 0.65), (0.5, 0.5), (0.5, 0.35), (0.5, 0.65),
               (0.35, 0.5), (0.65, 0.5), (0.4, 0.4), (0.6, 0.6), (0.4, 0.6), (0.6, 0.4), (0.5, 0.45),
               (0.45, 0.55), (0.3, 0.5), (0.7, 0.5), (0.5, 0.3), (0.5, 0.7), (0.42, 0.5)]  # fmt: skip
    for u, v in centres:
        ray = cam.unproject(np.array([u * cam.width, v * cam.height]))
        tilt = rng.uniform(-0.7, 0.7, 3) * [1.0, 1.0, 0.3]
        T = board_facing(BOARD, cam.center + rng.uniform(0.8, 1.0) * ray, -cam.R[2], tilt)
        view = detect_board(BOARD, render_board(cam, BOARD, T, supersample=2, rng=rng))
        if isinstance(view, BoardView):
            out.append(
                BoardView(
                    view.ids, view.corners_px + rng.normal(0, NOISE_PX, view.corners_px.shape), view.blur_px
                )
            )
    return cam, out


def test_focal_principal_point_and_distortion_are_recovered(views):
    cam, found = views
    assert len(found) >= 18, "the renderer or the detector lost boards"
    intr = calibrate_intrinsics(BOARD, found, cam.size, cam.name)
    # the target: focal length within 0.5 %
    assert intr.K[0, 0] / cam.K[0, 0] - 1 == pytest.approx(0, abs=0.005)
    assert intr.K[1, 1] / cam.K[1, 1] - 1 == pytest.approx(0, abs=0.005)
    # principal point: a few pixels (it trades against the board tilts; seeds 0-5 stay within
    # 3.4 px); 5 px at 640 x 480, the target on the real images
    assert np.abs(intr.K[:2, 2] - cam.K[:2, 2]).max() < 5.0
    # the distortion, where the boards were seen (a fit says nothing beyond them): under 0.3 px
    # (k1 = -0.16 moves these pixels by up to ~15 px)
    seen = np.vstack([v.corners_px for v in found])
    assert distortion_difference_px(cam.K, cam.dist, intr.dist, seen) < 0.3
    # 0.3 px per coordinate is 0.42 px per corner; the fit absorbs a few of the degrees of freedom
    assert 0.3 < intr.rms_px < 0.5, intr.rms_px
    assert not intr.dropped


def test_views_are_chosen_to_cover_the_image(views):
    cam, found = views
    alike = [found[4]] * 5 + found  # five copies of one view first
    chosen = select_views(alike, cam.size, max_views=5)
    assert len(chosen) == 5
    assert coverage([alike[i] for i in chosen], cam.size) > coverage(alike[:5], cam.size)
    assert sum(i < 5 for i in chosen) <= 1  # at most one copy


def test_a_misdetected_view_is_dropped_and_reported(views):
    cam, found = views
    bad = found[0]
    shuffled = BoardView(
        bad.ids, bad.corners_px[np.r_[1 : len(bad.ids), 0]], bad.blur_px
    )  # corners off by one
    intr = calibrate_intrinsics(BOARD, [shuffled, *found[1:]], cam.size, cam.name)
    assert intr.dropped == (0,)
    assert intr.K[0, 0] / cam.K[0, 0] - 1 == pytest.approx(0, abs=0.005)


def test_too_few_views_is_a_clear_error(views):
    cam, found = views
    with pytest.raises(CalibrationError, match=r"camera 'cam2': 2 usable board view\(s\), at least 3"):
        calibrate_intrinsics(BOARD, found[:2], cam.size, cam.name)
