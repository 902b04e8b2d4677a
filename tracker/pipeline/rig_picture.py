"""A PNG picture of a calibrated rig: the cameras' viewing pyramids and names, the board's
placements (the floor board drawn thick), the world axes (X red, Y green, Z blue, 0.5 m) and
a 1 m floor grid, seen from above at an angle (left) and from straight above (right).

Drawn with OpenCV through two virtual ``tracker.camera.Camera`` (no plotting library needed).
World frame: the calibration's; a first-camera frame (y down) is shown with -y up.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from tracker.camera.boards import Board
from tracker.camera.camera import Camera

PANEL = (800, 600)
#: BGR colours.
CAMERA_BGR, BOARD_BGR, FLOOR_BGR, GRID_BGR = (40, 40, 200), (150, 150, 150), (20, 130, 20), (225, 225, 225)


def _display(up_is_z: bool) -> np.ndarray:
    """(3, 3) world -> display frame (Z up)."""
    return np.eye(3) if up_is_z else np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])


def _viewer(points: np.ndarray, from_above: bool) -> Camera:
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    radius = max(float(np.linalg.norm(points - centre, axis=1).max()), 0.5)
    # far enough for a sphere of ``radius`` to fit the panel's height (its smaller field of view)
    half_fov = np.arctan(np.tan(np.radians(25.0)) * PANEL[1] / PANEL[0])
    far = 1.1 * radius / np.sin(half_fov)
    if from_above:
        eye = centre + np.array([0.0, -1e-3 * radius, far])
    else:
        eye = centre + far * np.array([0.45, -0.75, 0.5]) / np.linalg.norm([0.45, -0.75, 0.5])
    return Camera.look_at("view", eye, centre, PANEL, fov_deg=50.0)


def _segments(img, view: Camera, a: np.ndarray, b: np.ndarray, colour, thickness: int = 1) -> None:
    ok = view.in_front(a) & view.in_front(b)
    pa, pb = view.project(a[ok]), view.project(b[ok])
    for p, q in zip(pa, pb, strict=True):
        if np.all(np.abs(np.r_[p, q]) < 1e5):
            cv2.line(
                img,
                tuple(np.round(p).astype(int)),
                tuple(np.round(q).astype(int)),
                colour,
                thickness,
                cv2.LINE_AA,
            )


def _frustum(cam: Camera, depth: float) -> tuple[np.ndarray, np.ndarray]:
    w, h = cam.size
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float)
    rays = cam.unproject(corners)
    rays = rays / (rays @ cam.R[2])[:, None] * depth  # at ``depth`` along the optical axis
    far = cam.center + rays
    a = np.vstack([np.repeat(cam.center[None], 4, axis=0), far])
    b = np.vstack([far, np.roll(far, -1, axis=0)])
    return a, b


def _panel(
    cameras, board: Board, board_poses, floor: int | None, M: np.ndarray, from_above: bool
) -> np.ndarray:
    outline_b = board_outline(board)
    outlines = [(T[:3, :3] @ outline_b.T).T + T[:3, 3] for T in board_poses]
    centres = np.array([c.center for c in cameras])
    pts = np.vstack([centres, *outlines, np.zeros((1, 3))]) @ M.T
    view = _viewer(pts, from_above)
    img = np.full((PANEL[1], PANEL[0], 3), 255, np.uint8)
    span = np.ceil(np.abs(pts[:, :2]).max()) + 1
    for g in np.arange(-span, span + 1):
        _segments(
            img,
            view,
            np.array([[g, -span, 0], [-span, g, 0]]),
            np.array([[g, span, 0], [span, g, 0]]),
            GRID_BGR,
        )
    for axis, colour in zip(range(3), [(0, 0, 220), (0, 160, 0), (220, 0, 0)], strict=True):
        e = np.zeros((1, 3))
        e[0, axis] = 0.5
        _segments(img, view, np.zeros((1, 3)), e @ M.T, colour, 2)
    for k, outline in enumerate(outlines):
        d = outline @ M.T
        thick = floor is not None and k == floor
        _segments(img, view, d, np.roll(d, -1, axis=0), FLOOR_BGR if thick else BOARD_BGR, 3 if thick else 1)
    depth = 0.12 * float(np.ptp(pts, axis=0).max()) if len(pts) > 1 else 0.3
    for cam in cameras:
        a, b = _frustum(cam, depth)
        _segments(img, view, a @ M.T, b @ M.T, CAMERA_BGR, 2)
        p = view.project(cam.center @ M.T)
        if view.in_front(cam.center @ M.T) and np.all(np.abs(p) < 1e5):
            cv2.putText(img, cam.name, tuple(np.round(p + [6, -6]).astype(int)), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                        (0, 0, 0), 1, cv2.LINE_AA)  # fmt: skip
    title = "from above" if from_above else "oblique view"
    cv2.putText(img, title, (10, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def board_outline(board: Board) -> np.ndarray:
    """(4, 3) the board's printed area's corners, board frame, metres."""
    pts = board.object_points
    lo, hi = pts[:, :2].min(axis=0) - board.square_m, pts[:, :2].max(axis=0) + board.square_m
    return np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]])


def draw_rig(
    cameras,
    board: Board,
    board_poses: np.ndarray,
    path: str | os.PathLike,
    floor: int | None = None,
    up_is_z: bool = True,
) -> None:
    """Write the rig's picture as a PNG.

    Args:
        cameras: the calibrated cameras.
        board: the board.
        board_poses: (P, 4, 4) board -> world of the placements to draw.
        path: the PNG to write (atomically).
        floor: index into ``board_poses`` of the floor board (drawn thick), or None.
        up_is_z: world Z is up (a floor frame); False: the first camera's frame (-y up).
    """
    M = _display(up_is_z)
    left = _panel(cameras, board, board_poses, floor, M, from_above=False)
    right = _panel(cameras, board, board_poses, floor, M, from_above=True)
    _, data = cv2.imencode(".png", np.hstack([left, right]))
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data.tobytes())
    os.replace(tmp, path)
