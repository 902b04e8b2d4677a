"""Board detection on boards rendered through a known camera with distortion
(tracker.synth.board_images): sub-pixel corners, their order, and the rejections."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tracker.camera.board_detection import BoardView, Rejection, detect_board, edge_rise_px
from tracker.camera.boards import CharucoBoard, Checkerboard
from tracker.errors import OptionError
from tracker.synth.board_images import board_facing, render_board
from tracker.synth.rigs import irregular_rig

CAM = irregular_rig((640, 480))[0]  # k1 = -0.07, k2 = 0.06, tangential 0.002
CHECKER = Checkerboard(9, 6, 0.05)  # 0.5 x 0.35 m
CHARUCO = CharucoBoard.from_text("8x6", 0.06, 0.045, "DICT_4X4_50")


def _facing(board, distance=1.3, tilt=(0.3, -0.2, 0.1)):
    return board_facing(board, CAM.center + distance * CAM.R[2], CAM.center - (CAM.center + CAM.R[2]), tilt)


def _truth(board, view, T):
    return CAM.project(board.object_points[view.ids] @ T[:3, :3].T + T[:3, 3])


@pytest.mark.parametrize("board", [CHECKER, CHARUCO], ids=["checkerboard", "charuco"])
def test_corners_are_found_to_a_fifth_of_a_pixel_in_the_boards_own_order(board):
    T = _facing(board)
    view = detect_board(board, render_board(CAM, board, T))
    assert isinstance(view, BoardView), view
    assert len(view.ids) == board.n_corners
    err = np.linalg.norm(view.corners_px - _truth(board, view, T), axis=1)
    # the renderer's 3x3 rays per pixel and 2 grey levels of noise leave ~0.1 px; 0.25 px would
    # be a detector or sub-pixel step gone wrong (a corner one pixel off is an ordering error)
    assert err.max() < 0.25, err.max()
    assert 1.0 < view.blur_px < 2.5  # a rendered sharp edge rises over 1-2 px


def test_a_checkerboard_turned_upside_down_keeps_its_corner_order():
    """findChessboardCorners may number a half-turned board from the other end; with cols + rows
    odd the outer squares' colours tell, so corner 0 stays the same physical corner."""
    T = _facing(CHECKER, tilt=(0.0, 0.0, np.pi + 0.1))
    view = detect_board(CHECKER, render_board(CAM, CHECKER, T))
    err = np.linalg.norm(view.corners_px - _truth(CHECKER, view, T), axis=1)
    assert err.max() < 0.25, err.max()


def test_a_mirrored_or_turned_corner_order_is_put_back():
    """Whatever order the detector gives (each row reversed, or all turned), the board's own is
    restored from the grid's handedness and the outer squares' colours."""
    from tracker.camera.board_detection import _orient_checkerboard

    T = _facing(CHECKER)
    image = render_board(CAM, CHECKER, T)
    truth = CAM.project(CHECKER.object_points @ T[:3, :3].T + T[:3, 3])
    grid = truth.reshape(CHECKER.rows, CHECKER.cols, 2)
    for order in (grid, grid[:, ::-1], grid[::-1, ::-1], grid[::-1, :]):
        assert np.array_equal(_orient_checkerboard(image, CHECKER, order.reshape(-1, 2)), truth)


def test_a_blurred_board_is_rejected_and_its_edge_rise_measured():
    T = _facing(CHECKER, distance=1.0)  # squares ~28 px: the profiles (+-0.35 of it) hold the edge
    sharp = render_board(CAM, CHECKER, T, noise=0.0)
    blurred = cv2.GaussianBlur(sharp, (0, 0), 2.0)
    view = detect_board(CHECKER, sharp)
    # a Gaussian edge of sigma s rises 10-90 % over 2.56 s; the render's own ~1.4 px adds in quadrature
    rise = edge_rise_px(blurred, view.ids, view.corners_px, CHECKER.cols)
    assert rise == pytest.approx(np.hypot(2.56 * 2.0, 1.4), rel=0.15)
    got = detect_board(CHECKER, blurred, max_blur_px=4.0)
    assert isinstance(got, Rejection) and got.reason == "blurred", got


def test_partial_and_missing_boards_are_rejected_with_their_reason():
    empty = render_board(CAM, CHECKER, _facing(CHECKER, distance=-1.0))  # behind the camera
    assert detect_board(CHECKER, empty).reason == "no board"
    T = _facing(CHARUCO, distance=0.8)
    image = render_board(CAM, CHARUCO, T)
    cut = image.copy()
    cut[:, : int(0.55 * CAM.width)] = 110  # most of the board hidden
    got = detect_board(CHARUCO, cut)
    assert isinstance(got, Rejection) and got.reason in ("partial", "no board"), got
    T = _facing(CHECKER)
    image = render_board(CAM, CHECKER, T)
    corners = CAM.project(CHECKER.object_points @ T[:3, :3].T + T[:3, 3])
    image[:, : int(np.median(corners[:, 0]))] = 110  # the board's left half hidden
    assert detect_board(CHECKER, image).reason == "no board"  # OpenCV finds whole checkerboards only


@pytest.mark.parametrize(
    ("make", "flag"),
    [(lambda: Checkerboard.from_text("4by7", 0.06), "--checkerboard"),
     (lambda: Checkerboard.from_text("5x5", 0.06), "--checkerboard"),
     (lambda: Checkerboard.from_text("4x7", -1), "--square"),
     (lambda: CharucoBoard.from_text("5x7", 0.04, 0.05), "--marker"),
     (lambda: CharucoBoard.from_text("5x7", 0.04, 0.03, "DICT_9X9_7"), "--dictionary"),
     (lambda: CharucoBoard.from_text("11x11", 0.04, 0.03, "DICT_4X4_50"), "--dictionary")],
)  # fmt: skip
def test_a_bad_board_description_names_its_flag(make, flag):
    with pytest.raises(OptionError) as e:
        make()
    assert e.value.option == flag
