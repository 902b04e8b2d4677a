"""Every camera's pose from a board seen by several cameras at once: board poses per view
(``solvePnP``), a first rig chained through the cameras that share views, then the bundle
adjustment (``tracker.camera.bundle``), then the world frame.

World frame: ``"board"``: on the board of one placement (the one most cameras see, unless
chosen), laid on the floor: origin at its first corner, X along its rows of corners, Z up
(towards the cameras); ``"camera"``: the first camera's frame (OpenCV's: x right, y down,
z forward). Metres; poses world -> camera, as ``tracker.camera.Camera``.

Views are keyed ``(camera index, placement index)``: a placement is one instant of the board
(the same frame number in every camera's images).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from tracker.camera.board_detection import BoardView
from tracker.camera.boards import Board
from tracker.camera.bundle import Observations, bundle_adjust
from tracker.camera.camera import Camera
from tracker.camera.intrinsics import Intrinsics
from tracker.errors import CalibrationError

WORLD_FRAMES = ("board", "camera")


@dataclass(frozen=True)
class Extrinsics:
    """A calibrated rig.

    Attributes:
        cameras: the calibrated cameras, in the order given (those left out missing).
        rms_px: {camera name: RMS reprojection error over its corners after adjustment, px}.
        shared: (C, C) int: placements seen by both cameras i and j (diagonal: by camera i),
            over all cameras given.
        left_out: names of the cameras not calibrated (``partial``): they share no view.
        placements: indices of the placements used (seen by two or more calibrated cameras).
        board_poses: (len(placements), 4, 4) board -> world of each used placement.
        world_placement: the placement the world frame sits on (None: the camera frame).
    """

    cameras: tuple[Camera, ...]
    rms_px: dict[str, float]
    shared: np.ndarray
    left_out: tuple[str, ...]
    placements: tuple[int, ...]
    board_poses: np.ndarray
    world_placement: int | None


def _matrix(rvec, tvec) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.ravel(rvec)).as_matrix()
    T[:3, 3] = np.ravel(tvec)
    return T


def _pose6(T: np.ndarray) -> np.ndarray:
    return np.concatenate([Rotation.from_matrix(T[:3, :3]).as_rotvec(), T[:3, 3]])


def board_pose(board: Board, view: BoardView, intr: Intrinsics) -> np.ndarray:
    """(4, 4) board -> camera of one view (planar PnP, IPPE, then Levenberg-Marquardt)."""
    obj = np.ascontiguousarray(board.object_points[view.ids], np.float64)
    img = np.ascontiguousarray(view.corners_px, np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, img, intr.K, intr.dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, img, intr.K, intr.dist)
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, intr.K, intr.dist, rvec, tvec)
    return _matrix(rvec, tvec)


def shared_views(views: Mapping[tuple[int, int], BoardView], n_cams: int) -> np.ndarray:
    """(C, C) int: the number of placements cameras i and j both see (diagonal: camera i's)."""
    by_placement: dict[int, list[int]] = {}
    for c, p in views:
        by_placement.setdefault(p, []).append(c)
    shared = np.zeros((n_cams, n_cams), int)
    for cams in by_placement.values():
        for i in cams:
            for j in cams:
                shared[i, j] += 1
    return shared


def _components(shared: np.ndarray) -> list[list[int]]:
    """Groups of cameras linked by shared placements (largest first, then by first camera)."""
    n, seen, groups = len(shared), set(), []
    for start in range(n):
        if start in seen:
            continue
        group, stack = [], [start]
        seen.add(start)
        while stack:
            i = stack.pop()
            group.append(i)
            for j in range(n):
                if j not in seen and j != i and shared[i, j] > 0:
                    seen.add(j)
                    stack.append(j)
        groups.append(sorted(group))
    return sorted(groups, key=lambda g: (-len(g), g[0]))


def _chain(
    poses: Mapping[tuple[int, int], np.ndarray], cams: Sequence[int], shared: np.ndarray
) -> dict[int, np.ndarray]:
    """world -> camera (4, 4) of every camera in ``cams``, world = the first one's frame: a
    spanning tree grown along the pairs sharing most placements; each edge's relative pose is
    the mean rotation and median translation over the pair's shared placements."""
    placed = {cams[0]: np.eye(4)}
    while len(placed) < len(cams):
        i, j = max(((a, b) for a in placed for b in cams if b not in placed), key=lambda ab: shared[ab])
        common = [p for (c, p) in poses if c == i and (j, p) in poses]
        rel = [poses[j, p] @ np.linalg.inv(poses[i, p]) for p in common]  # camera i -> camera j
        R = Rotation.from_matrix(np.array([T[:3, :3] for T in rel])).mean().as_matrix()
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, np.median([T_[:3, 3] for T_ in rel], axis=0)
        placed[j] = T @ placed[i]
    return placed


def _world_change(cam_T: dict[int, np.ndarray], board_T: dict, single: dict, frame: str, placement):
    """(4, 4) new world -> old world, and the placement it sits on: ``board_T`` {placement:
    (board -> world, cameras seeing it)} of the adjusted placements, ``single`` {placement:
    board -> world} of those one camera sees (a floor board only one camera sees still counts)."""
    if frame == "camera":
        return np.eye(4), None
    if placement is None:  # the placement most cameras see, the first of those
        placement = min(board_T, key=lambda p: (-board_T[p][1], p))
    if placement not in board_T and placement not in single:
        raise CalibrationError(
            f"--floor-frame {placement}: no calibrated camera sees the whole board in that frame"
        )
    W = board_T[placement][0] if placement in board_T else single[placement]  # board -> old world
    centres = np.array([np.linalg.inv(T)[:3, 3] for T in cam_T.values()])
    z_cam = (np.linalg.inv(W) @ np.column_stack([centres, np.ones(len(centres))]).T)[2]
    if np.mean(z_cam) < 0:  # the cameras are on the board's -z side: turn it over about its x axis
        W = W @ np.diag([1.0, -1.0, -1.0, 1.0])
    return W, placement


def calibrate_extrinsics(
    board: Board,
    intrinsics: Sequence[Intrinsics],
    names: Sequence[str],
    views: Mapping[tuple[int, int], BoardView],
    world: str = "board",
    floor_placement: int | None = None,
    partial: bool = False,
) -> Extrinsics:
    """The rig's poses from simultaneous board views.

    Args:
        board: the board; a symmetric checkerboard (cols + rows even) is refused.
        intrinsics: per camera, held fixed.
        names: camera names, same order.
        views: ``{(camera, placement): view}``.
        world: ``"board"`` or ``"camera"`` (module docstring).
        floor_placement: the placement whose board is the floor (default: the one most cameras see).
        partial: calibrate the largest group of linked cameras and leave the others out
            (``left_out``) instead of raising.

    Raises:
        CalibrationError: naming the cameras that see no board, or share no placement with the
            others; a board never seen by two cameras at once.
    """
    if board.symmetric:
        raise CalibrationError(f"{board.describe()}: a half turn maps it onto itself, so cameras "
                               "cannot agree on its corners; use cols + rows odd (e.g. 4x7) or ChArUco")  # fmt: skip
    if world not in WORLD_FRAMES:
        raise CalibrationError(f"world frame must be one of {', '.join(WORLD_FRAMES)}, got {world!r}")
    n = len(names)
    shared = shared_views(views, n)
    blind = [names[i] for i in range(n) if shared[i, i] == 0]
    if blind and not partial:
        raise CalibrationError(
            f"camera(s) {', '.join(blind)}: no board found in any frame (add --partial to calibrate the others)"
        )
    groups = [g for g in _components(shared) if shared[g[0], g[0]] > 0]
    if not groups or len(groups[0]) < 2:
        raise CalibrationError(
            "the board is never seen by two cameras at once: the extrinsics need frames in which "
            "two or more cameras see the whole board"
        )
    if len(groups) > 1 and not partial:
        lonely = [", ".join(names[i] for i in g) for g in groups[1:]]
        raise CalibrationError(
            f"camera(s) {'; '.join(lonely)} share no board view with {', '.join(names[i] for i in groups[0])} "
            "(film the board where both groups see it at once, or add --partial to calibrate the largest group)"
        )
    cams = groups[0]
    poses = {(c, p): board_pose(board, v, intrinsics[c]) for (c, p), v in views.items() if c in cams}
    counts: dict[int, int] = {}
    for _c, p in poses:
        counts[p] = counts.get(p, 0) + 1
    placements = sorted(p for p, k in counts.items() if k >= 2)
    cam_T = _chain(poses, cams, shared)
    board_T = {}
    for p in placements:
        c = max((c for c in cams if (c, p) in poses), key=lambda c: len(views[c, p].ids))
        board_T[p] = (np.linalg.inv(cam_T[c]) @ poses[c, p], counts[p])
    obs = _observations(board, views, cams, placements)
    Ks = np.array([intrinsics[c].K for c in cams])
    dists = np.array([intrinsics[c].dist for c in cams])
    result = bundle_adjust(obs, Ks, dists, np.array([_pose6(cam_T[c]) for c in cams]),
                           np.array([_pose6(board_T[p][0]) for p in placements]))  # fmt: skip
    cam_T = {c: _matrix(result.cam_rvecs[k], result.cam_tvecs[k]) for k, c in enumerate(cams)}
    board_T = {
        p: (_matrix(result.board_rvecs[k], result.board_tvecs[k]), counts[p])
        for k, p in enumerate(placements)
    }
    single = {}
    for (c, p), T in poses.items():
        if p not in board_T and (p not in single or len(views[c, p].ids) > single[p][1]):
            single[p] = (np.linalg.inv(cam_T[c]) @ T, len(views[c, p].ids))
    single = {p: T for p, (T, _) in single.items()}
    W, where = _world_change(cam_T, board_T, single, world, floor_placement)
    out, rms = [], {}
    for k, c in enumerate(cams):
        T = cam_T[c] @ W
        out.append(
            Camera(names[c], intrinsics[c].K, intrinsics[c].dist, _rotation(T), T[:3, 3], intrinsics[c].size)
        )
        r = result.residuals_px[(obs.camera == k) & result.inliers]
        rms[names[c]] = float(np.sqrt(np.mean(np.sum(r**2, axis=1))))
    return Extrinsics(
        cameras=tuple(out),
        rms_px=rms,
        shared=shared,
        left_out=tuple(names[i] for i in range(n) if i not in cams),
        placements=tuple(placements),
        board_poses=np.array([np.linalg.inv(W) @ board_T[p][0] for p in placements]).reshape(-1, 4, 4),
        world_placement=where,
    )


def _rotation(T: np.ndarray) -> np.ndarray:
    """The rotation part, re-orthonormalised (products of poses drift by ~1e-16)."""
    U, _, Vt = np.linalg.svd(T[:3, :3])
    return U @ Vt


def _observations(board: Board, views, cams: Sequence[int], placements: Sequence[int]) -> Observations:
    """Sightings of the used placements by the calibrated cameras (camera = index into ``cams``)."""
    index = {p: k for k, p in enumerate(placements)}
    cam_i, pl_i, pts, pix = [], [], [], []
    for k, c in enumerate(cams):
        for (cc, p), v in views.items():
            if cc == c and p in index:
                cam_i.append(np.full(len(v.ids), k))
                pl_i.append(np.full(len(v.ids), index[p]))
                pts.append(board.object_points[v.ids])
                pix.append(v.corners_px)
    return Observations(np.concatenate(cam_i), np.concatenate(pl_i), np.concatenate(pts), np.concatenate(pix))
