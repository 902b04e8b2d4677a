"""Bundle adjustment of a multi-camera rig on a rigid board: SciPy's ``least_squares`` with a
sparse Jacobian pattern (the approach aniposelib takes, without its opencv-contrib-python
dependency; docs/formats.md says why).

Unknowns: each camera's world -> camera pose but the reference camera's (held fixed: it sets
the frame), and each board placement's board -> world pose; the intrinsics stay fixed. The
residuals are the corners' reprojection errors, pixels, in plain least squares (SciPy's
robust losses slow its sparse trust-region solver down tenfold here); a corner left off by
more than ``OUTLIER_PX`` and ``OUTLIER_RMS`` times the RMS is then dropped and the rig
adjusted again without it, so a misdetected corner cannot drag the rig.

Frames: board points in metres in the board frame (``tracker.camera.boards``); poses as
Rodrigues vectors and translations, ``x_cam = R_cam (R_board X + t_board) + t_cam``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix
from scipy.spatial.transform import Rotation

from tracker.errors import CalibrationError

#: A corner is dropped as misdetected when its error exceeds OUTLIER_PX pixels and OUTLIER_RMS
#: times the RMS of all the corners' errors after the first adjustment.
OUTLIER_PX = 2.0
OUTLIER_RMS = 4.0


@dataclass(frozen=True)
class Observations:
    """Board corners seen by the cameras, one row per corner sighting.

    Attributes:
        camera: (M,) camera index.
        placement: (M,) board placement index (a frame in which the board is seen).
        points_board: (M, 3) the corner in the board frame, metres.
        pixels: (M, 2) where the camera sees it, pixels.
    """

    camera: np.ndarray
    placement: np.ndarray
    points_board: np.ndarray
    pixels: np.ndarray


@dataclass(frozen=True)
class BundleResult:
    """Adjusted poses and the residuals.

    Attributes:
        cam_rvecs, cam_tvecs: (C, 3) world -> camera.
        board_rvecs, board_tvecs: (P, 3) board -> world per placement.
        residuals_px: (M, 2) reprojection error per sighting, pixels.
        inliers: (M,) bool: the sightings kept in the final adjustment.
        iterations: function evaluations spent.
    """

    cam_rvecs: np.ndarray
    cam_tvecs: np.ndarray
    board_rvecs: np.ndarray
    board_tvecs: np.ndarray
    residuals_px: np.ndarray
    inliers: np.ndarray
    iterations: int


def project(Ks: np.ndarray, dists: np.ndarray, camera: np.ndarray, points_cam: np.ndarray) -> np.ndarray:
    """(M, 2) pixels of camera-frame points (M, 3), each through camera ``camera[m]`` (OpenCV's
    pinhole with ``(k1, k2, p1, p2, k3)``; ``Ks`` (C, 3, 3), ``dists`` (C, 5))."""
    z = np.maximum(points_cam[:, 2], 1e-9)
    x, y = points_cam[:, 0] / z, points_cam[:, 1] / z
    k1, k2, p1, p2, k3 = dists[camera].T
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    K = Ks[camera]
    return np.column_stack([K[:, 0, 0] * xd + K[:, 0, 2], K[:, 1, 1] * yd + K[:, 1, 2]])


def _unpack(x: np.ndarray, n_cams: int, ref: int, ref_pose: np.ndarray):
    free = x[: 6 * (n_cams - 1)].reshape(-1, 6)
    cams = np.insert(free, ref, ref_pose, axis=0)
    boards = x[6 * (n_cams - 1) :].reshape(-1, 6)
    return cams, boards


def _residuals(x, obs: Observations, Ks, dists, n_cams, ref, ref_pose):
    cams, boards = _unpack(x, n_cams, ref, ref_pose)
    Rb = Rotation.from_rotvec(boards[:, :3])
    Rc = Rotation.from_rotvec(cams[:, :3])
    world = Rb[obs.placement].apply(obs.points_board) + boards[obs.placement, 3:]
    pc = Rc[obs.camera].apply(world) + cams[obs.camera, 3:]
    return (project(Ks, dists, obs.camera, pc) - obs.pixels).ravel()


def _sparsity(obs: Observations, n_cams: int, ref: int, n_boards: int) -> coo_matrix:
    m = len(obs.camera)
    rows, cols = [], []
    r = np.arange(2 * m)
    sighting = r // 2
    free_index = np.where(np.arange(n_cams) > ref, np.arange(n_cams) - 1, np.arange(n_cams))
    cam = obs.camera[sighting]
    moving = cam != ref
    for k in range(6):
        rows.append(r[moving])
        cols.append(6 * free_index[cam[moving]] + k)
        rows.append(r)
        cols.append(6 * (n_cams - 1) + 6 * obs.placement[sighting] + k)
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    shape = (2 * m, 6 * (n_cams - 1) + 6 * n_boards)
    return coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=shape)


def bundle_adjust(
    obs: Observations,
    Ks: np.ndarray,
    dists: np.ndarray,
    cam_poses: np.ndarray,
    board_poses: np.ndarray,
    reference: int = 0,
    max_evaluations: int = 200,
) -> BundleResult:
    """Refine camera and board poses to minimise the corners' reprojection error.

    Args:
        obs: the corner sightings.
        Ks: (C, 3, 3) intrinsics; dists: (C, 5) distortion (held fixed).
        cam_poses: (C, 6) initial world -> camera (rvec, t); camera ``reference``'s is kept.
        board_poses: (P, 6) initial board -> world (rvec, t) per placement.
        reference: the camera whose pose is held (the frame's gauge).
        max_evaluations: cap on least_squares' function evaluations.

    Raises:
        CalibrationError: the adjusted residuals are not finite.
    """
    n_cams, n_boards = len(cam_poses), len(board_poses)
    ref_pose = np.asarray(cam_poses[reference], float)
    x = np.concatenate([np.delete(np.asarray(cam_poses, float), reference, axis=0).ravel(),
                        np.asarray(board_poses, float).ravel()])  # fmt: skip
    Ks, dists = np.asarray(Ks, float), np.asarray(dists, float)
    keep = np.ones(len(obs.camera), bool)
    nfev = 0
    for _ in range(2):
        sub = Observations(obs.camera[keep], obs.placement[keep], obs.points_board[keep], obs.pixels[keep])
        args = (sub, Ks, dists, n_cams, reference, ref_pose)
        sol = least_squares(_residuals, x, jac_sparsity=_sparsity(sub, n_cams, reference, n_boards),
                            x_scale="jac", method="trf", max_nfev=max_evaluations, args=args)  # fmt: skip
        x, nfev = sol.x, nfev + sol.nfev
        res = _residuals(x, obs, Ks, dists, n_cams, reference, ref_pose).reshape(-1, 2)
        if not np.all(np.isfinite(res)):
            raise CalibrationError("bundle adjustment diverged (non-finite reprojection errors)")
        err = np.linalg.norm(res, axis=1)
        rms = float(np.sqrt(np.mean(err[keep] ** 2)))
        bad = err > max(OUTLIER_PX, OUTLIER_RMS * rms)
        if not (bad & keep).any():
            break
        keep &= ~bad
    cams, boards = _unpack(x, n_cams, reference, ref_pose)
    return BundleResult(cams[:, :3], cams[:, 3:], boards[:, :3], boards[:, 3:], res, keep, int(nfev))
