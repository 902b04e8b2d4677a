"""Images of a calibration board through a known camera, distortion included: the truth for
the calibration's tests and bench.

Each pixel is the mean of ``supersample``-squared rays (undistorted with OpenCV's iterative
``undistortPoints``) cast onto the board's plane and looked up, bilinearly, in a texture of the
board (``texture``: OpenCV's own ChArUco image, or a checkerboard drawn square by square),
so the rendered edges are anti-aliased. A camera behind the board sees only its (blank) back;
the rest of the image is a mid grey with a little texture. Sensor noise is Gaussian, grey levels.

Frames: ``board_to_world`` (4, 4) maps the board frame (``tracker.camera.boards``, metres) to
the world; the camera is a ``tracker.camera.Camera`` (world -> camera).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from tracker.camera.boards import Board, CharucoBoard
from tracker.camera.camera import Camera

#: Spacing, pixels, of the grid on which pixels are undistorted exactly (interpolated between).
RAY_GRID_PX = 4
#: Texture pixels per board square.
TEXTURE_PX_PER_SQUARE = 48
#: White margin around the printed pattern, in squares.
MARGIN_SQUARES = 0.6
DARK, LIGHT, BACKGROUND, BACK_SIDE = 25.0, 225.0, 110.0, 160.0


@lru_cache(maxsize=4)
def _background(size: tuple[int, int]) -> np.ndarray:
    """(H, W) float64 mid grey with a smooth texture (so the scene is not flat)."""
    w, h = size
    return BACKGROUND + 12.0 * np.sin(np.arange(w)[None, :] / 17.0) * np.cos(np.arange(h)[:, None] / 23.0)


@lru_cache(maxsize=8)
def texture(board: Board) -> tuple[np.ndarray, float, np.ndarray]:
    """The printed board: (H, W) float32 grey image, its pixels per metre, and the board-frame
    point (2,) metres at its top-left pixel's centre."""
    ppm = TEXTURE_PX_PER_SQUARE / board.square_m
    margin = int(round(MARGIN_SQUARES * TEXTURE_PX_PER_SQUARE))
    if isinstance(board, CharucoBoard):
        w = board.squares_x * TEXTURE_PX_PER_SQUARE + 2 * margin
        h = board.squares_y * TEXTURE_PX_PER_SQUARE + 2 * margin
        img = board.cv_board.generateImage((w, h), marginSize=margin).astype(np.float32)
        img = DARK + (LIGHT - DARK) * img / 255.0
    else:
        cols, rows = board.cols + 1, board.rows + 1  # squares
        sq = np.indices((rows, cols)).sum(axis=0) % 2  # 0: dark at square (0, 0)
        img = np.kron(np.where(sq == 0, DARK, LIGHT), np.ones((TEXTURE_PX_PER_SQUARE,) * 2))
        img = np.pad(img, margin, constant_values=LIGHT).astype(np.float32)
    # the board's outer corner of square (0, 0) is one square before corner 0, then the margin;
    # texture pixel i covers [i, i + 1) / ppm, its centre at (i + 0.5) / ppm
    origin = -np.array([board.square_m, board.square_m]) - margin / ppm + 0.5 / ppm
    return img, ppm, origin


@lru_cache(maxsize=16)
def _rays(K: bytes, dist: bytes, size: tuple[int, int], supersample: int) -> np.ndarray:
    """(H, W, supersample**2, 2) float32 camera-frame rays (x, y; z = 1) of each pixel's samples:
    undistorted exactly every ``RAY_GRID_PX`` pixels (and beyond the border), bilinearly
    interpolated between (the map is smooth: the error is below 1e-3 px)."""
    w, h = size
    g = RAY_GRID_PX
    gw, gh = w // g + 3, h // g + 3
    gu, gv = np.meshgrid(np.arange(gw) * g - g, np.arange(gh) * g - g)
    gu, gv = gu.astype(np.float64), gv.astype(np.float64)
    pix = np.stack([gu, gv], axis=-1).reshape(-1, 1, 2)
    Km, dm = np.frombuffer(K).reshape(3, 3), np.frombuffer(dist)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4
        xy = cv2.undistortPointsIter(pix, Km, dm, None, None, crit)
    else:
        xy = cv2.undistortPoints(pix, Km, dm, criteria=crit)
    grid = xy.reshape(gh, gw, 2).astype(np.float32)
    offs = (np.arange(supersample) + 0.5) / supersample - 0.5
    ou, ov = np.meshgrid(offs, offs)
    u = (np.arange(w)[None, :, None] + ou.ravel()[None, None, :] + g) / g  # grid index (from -g px)
    v = (np.arange(h)[:, None, None] + ov.ravel()[None, None, :] + g) / g
    u, v = np.broadcast_arrays(u, v)
    k = supersample * supersample
    mu, mv = u.reshape(h, w * k).astype(np.float32), v.reshape(h, w * k).astype(np.float32)
    x = cv2.remap(np.ascontiguousarray(grid[..., 0]), mu, mv, cv2.INTER_LINEAR).reshape(h, w, k)
    y = cv2.remap(np.ascontiguousarray(grid[..., 1]), mu, mv, cv2.INTER_LINEAR).reshape(h, w, k)
    return np.stack([x, y], axis=-1)


def render_board(
    camera: Camera,
    board: Board,
    board_to_world: np.ndarray,
    supersample: int = 3,
    noise: float = 2.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """(H, W) uint8 grey image of ``board`` placed at ``board_to_world`` seen by ``camera``.

    Args:
        camera: the camera (its size, intrinsics, distortion, pose).
        board: the board.
        board_to_world: (4, 4) board -> world.
        supersample: rays per pixel side.
        noise: sensor noise sigma, grey levels.
        rng: the noise's draws (default ``np.random.default_rng(0)``).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    value = _background(camera.size).copy()
    T = np.asarray(board_to_world, float)
    img, ppm, origin = texture(board)
    box = _board_box(camera, T, img.shape, ppm, origin)
    if box is not None:
        x0, y0, x1, y1 = box
        rays = _rays(camera.K.tobytes(), camera.dist.tobytes(), camera.size, supersample)[y0:y1, x0:x1]
        value[y0:y1, x0:x1] = _look(camera, T, rays, img, ppm, origin, value[y0:y1, x0:x1])
    value = value + rng.normal(0.0, noise, value.shape) if noise > 0 else value
    return np.clip(np.round(value), 0, 255).astype(np.uint8)


def _board_box(camera: Camera, T: np.ndarray, shape, ppm: float, origin: np.ndarray):
    """(x0, y0, x1, y1) pixel box holding the board's image (outline projected densely), or None
    when it falls outside or behind; the whole image when part of it is behind the camera."""
    h_t, w_t = shape
    s = np.linspace(0.0, 1.0, 41)
    xs, ys = origin[0] + np.array([0.0, w_t]) / ppm, origin[1] + np.array([0.0, h_t]) / ppm
    u = np.concatenate(
        [xs[0] + s * (xs[1] - xs[0]), np.full(41, xs[1]), xs[1] - s * (xs[1] - xs[0]), np.full(41, xs[0])]
    )
    v = np.concatenate(
        [np.full(41, ys[0]), ys[0] + s * (ys[1] - ys[0]), np.full(41, ys[1]), ys[1] - s * (ys[1] - ys[0])]
    )
    world = np.column_stack([u, v, np.zeros_like(u)]) @ T[:3, :3].T + T[:3, 3]
    w, h = camera.size
    if not camera.in_front(world).all():
        return (0, 0, w, h) if camera.in_front(world).any() else None
    p = camera.project(world)
    x0, y0 = np.floor(p.min(axis=0)).astype(int) - 2
    x1, y1 = np.ceil(p.max(axis=0)).astype(int) + 3
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


def _look(camera: Camera, T: np.ndarray, rays: np.ndarray, img, ppm, origin, background) -> np.ndarray:
    """Mean texture value over each pixel's rays (h, w, k, 2: x, y at z = 1, camera frame); ``background`` where
    a ray misses the board."""
    # board -> camera: x_c = R_cb X_b + t_cb
    R_cb = camera.R @ T[:3, :3]
    t_cb = camera.R @ T[:3, 3] + camera.t
    n_c, d = R_cb[:, 2], float(R_cb[:, 2] @ t_cb)  # plane: n . x = d
    x, y = rays[..., 0], rays[..., 1]  # float32, z = 1
    n32 = n_c.astype(np.float32)
    denom = n32[0] * x + n32[1] * y + n32[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.float32(d) / denom
    hit = (s > 0) & np.isfinite(s)
    # X_b = R_cb.T (s ray - t_cb), its first two components, then texture pixels
    cx, cy, cz = s * x - np.float32(t_cb[0]), s * y - np.float32(t_cb[1]), s - np.float32(t_cb[2])
    Rt = R_cb.T.astype(np.float32)
    tx = (Rt[0, 0] * cx + Rt[0, 1] * cy + Rt[0, 2] * cz - np.float32(origin[0])) * np.float32(ppm)
    ty = (Rt[1, 0] * cx + Rt[1, 1] * cy + Rt[1, 2] * cz - np.float32(origin[1])) * np.float32(ppm)
    front = float((R_cb.T @ -t_cb)[2]) < 0  # camera centre at board z < 0: sees the front
    tex = img if front else np.full_like(img, BACK_SIDE)
    h, w, k = rays.shape[:3]
    look = cv2.remap(tex, tx.reshape(h, -1).astype(np.float32), ty.reshape(h, -1).astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0).reshape(h, w, k)  # fmt: skip
    inside = hit & (look >= 0)
    return np.where(inside, look, background[..., None]).mean(axis=2)


def board_facing(board: Board, centre, toward, tilt_rotvec=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 4) board -> world of a board centred at ``centre`` (3,), its printed side facing the
    horizontal direction ``toward`` (3,; its z component ignored), rows of corners level,
    then turned by ``tilt_rotvec`` (3,) radians about its own axes. World Z up, metres."""
    d = np.array([toward[0], toward[1], 0.0], float)
    z = -d / np.linalg.norm(d)  # the board's z points away from the viewers
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z]) @ cv2.Rodrigues(np.asarray(tilt_rotvec, float))[0]
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(centre, float) - R @ board.object_points.mean(axis=0)
    return T


def board_on_floor(origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 4) board -> world of a board lying printed side up on the floor (world Z = 0), its
    first corner at ``origin``, its rows along world X: the board frame is (X, -Y, -Z)."""
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    T[:3, 3] = origin
    return T


def write_board_folder(
    folder, rig, board: Board, placements, noise: float = 2.0, seed: int = 0, ext: str = ".png"
):
    """Write a calibration folder: ``folder/<camera>/<frame:06d><ext>`` for every camera of
    ``rig`` and every (4, 4) board -> world of ``placements`` (frame i = placement i), the
    layout ``tracker cameras`` reads. Returns the folder (a ``Path``)."""
    rng = np.random.default_rng(seed)
    folder = Path(folder)
    for cam in rig:
        (folder / cam.name).mkdir(parents=True, exist_ok=True)
        for i, T in enumerate(placements):
            cv2.imwrite(str(folder / cam.name / f"{i:06d}{ext}"), render_board(cam, board, T, 2, noise, rng))
    return folder
