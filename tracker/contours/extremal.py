"""Extremal contours of the body's cones in every camera, and their analytic Jacobian.

Section 2 of Knossow et al. (ACCV 2006). For a cone with pose (R, t) (cone -> world) and a
camera centre C, let ``c = R.T (C - t)`` be the centre in the cone frame. The contour
generators are the two rulings ``X(theta_i, z)`` whose angle solves

    F cos(theta) + G sin(theta) + H = 0,   F = b c_x,  G = a c_y,  H = -a b (1 + k c_z),

solved in phase form ``theta = phi +- arccos(-H / rho)``, ``rho = hypot(F, G)``,
``phi = atan2(G, F)`` (the paper's tan(theta/2) substitution breaks when H = F).

Image velocity of a contour point, for the cone twist ``xi = (v, w)`` of Pinocchio's
LOCAL_WORLD_ALIGNED frame at the cone origin (linear rows first, world axes):

    p_dot = J_I (A + B) xi,   A = [I, -[x - t]x],
    B = (1 / beta) R X_theta (R n~)^T [-I, [C - t]x],   beta = n~_theta . (X - c),

with ``n~ = (b cos, a sin, -a b k)`` (the normal without its (1 + k z) factor), and
``J_I = d pixel / d x`` the camera's projection Jacobian. B is the sliding of the contour
generator on the surface; it is tangent to the image contour.

The results are ``tracker.contours.records``'s ``Contours``; the occlusion test between cones is
``tracker.contours.occlusion``.
"""

from __future__ import annotations

import os

import numpy as np

from tracker.body.body import Body, Kinematics
from tracker.camera.rig import Rig
from tracker.contours.occlusion import bounding_spheres, occluded
from tracker.contours.records import ContourCounts, Contours
from tracker.errors import OptionError

#: Near-tangency threshold: a cone whose two contour generators are closer than this angle
#: (radians, on the cone's cross-section) is dropped in that camera; d theta / d pose grows
#: like 1 / sin of this angle.
MIN_HALF_ANGLE = 0.05
#: Cones with any contour point closer than this depth (metres) to a camera are dropped there.
MIN_DEPTH = 0.05
#: Minimum projected length of a contour segment, pixels; shorter pairs are dropped.
MIN_LENGTH_PX = 2.0
#: Implementations of ``extremal_contours``: "numba" (the compiled pass of
#: ``tracker.contours.kernel``, the default) and "numpy" (the reference). The environment variable
#: ``TRACKER_CONTOURS`` sets the default.
BACKENDS = ("numba", "numpy")


def _skew_rows(d: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """-rows @ [d]x for rows (M, 2, 3) and d (M, 3): each row r becomes (d x r)."""
    return np.cross(d[:, None, :], rows)


def extremal_contours(
    body: Body,
    q: np.ndarray,
    rig: Rig,
    *,
    samples_per_line: int = 20,
    sliding: bool = True,
    visibility: bool = True,
    kinematics: Kinematics | None = None,
    backend: str | None = None,
) -> Contours:
    """Predicted extremal contours of every cone in every camera, with their Jacobian.

    Args:
        body: the body model.
        q: (nq,) configuration.
        rig: the cameras.
        samples_per_line: points sampled on each contour generator, from z1 to z2 (cell
            centres: the ends are excluded).
        sliding: include the sliding term B in the Jacobian (the paper's claim can be measured
            by switching it off).
        visibility: ray-cast every point against the other cones; when False every point in
            the image counts as visible.
        kinematics: precomputed ``body.kinematics(q)`` (saves one forward pass).
        backend: "numba" (compiled, ``tracker.contours.kernel``) or "numpy" (the reference);
            None: the environment variable ``TRACKER_CONTOURS``, else "numba". Both give the
            same result to round-off (tests/contours/test_contour_kernel.py).

    Returns:
        the Contours.

    Raises:
        OptionError: for an unknown backend.
    """
    backend = backend or os.environ.get("TRACKER_CONTOURS") or "numba"
    if backend not in BACKENDS:
        raise OptionError("extremal_contours backend (or TRACKER_CONTOURS)", " or ".join(BACKENDS), backend)
    kin = body.kinematics(q) if kinematics is None else kinematics
    if backend == "numba":
        return _extremal_contours_compiled(body, kin, rig, int(samples_per_line), sliding, visibility)
    R, t, JK = kin.R, kin.t, kin.J
    P = body.cone_params
    S = int(samples_per_line)
    cams = rig.cameras
    centres = np.array([cam.center for cam in cams])  # (N, 3)

    # contour generator angles per (camera, cone)
    c = np.einsum("cji,ncj->nci", R, centres[:, None, :] - t[None])  # (N, C, 3) cone frame
    F = P.b * c[..., 0]
    G = P.a * c[..., 1]
    H = -P.a * P.b * (1 + P.k * c[..., 2])
    rho = np.hypot(F, G)
    inside = rho <= np.abs(H) * (1 + 1e-12)
    cos_psi = np.where(inside, 0.0, -H / np.where(rho > 0, rho, 1.0))
    psi = np.arccos(np.clip(cos_psi, -1.0, 1.0))
    tangent = ~inside & ((psi < MIN_HALF_ANGLE) | (psi > np.pi - MIN_HALF_ANGLE))
    # behind: the cone's bounding sphere comes closer than MIN_DEPTH to the image plane
    centre, radius = bounding_spheres(R, t, P)
    Rc = np.array([cam.R for cam in cams])
    tc = np.array([cam.t for cam in cams])
    sphere_depth = centre @ Rc[:, 2].T + tc[:, 2]  # (C, N)
    behind = ~inside & ~tangent & (sphere_depth.T - radius < MIN_DEPTH)
    keep = ~(inside | tangent | behind)
    n_idx, c_idx = np.nonzero(keep)  # camera-major

    # per line (pair, line 0/1): angle and the quantities that do not depend on z
    phi = np.arctan2(G[keep], F[keep])
    th = (phi[:, None] + np.array([1.0, -1.0]) * psi[keep][:, None]).reshape(-1)  # (L,)
    cone_l = np.repeat(c_idx, 2)
    cam_l = np.repeat(n_idx, 2)
    a, b, k = P.a[cone_l], P.b[cone_l], P.k[cone_l]
    ct, st = np.cos(th), np.sin(th)
    Rl, tl = R[cone_l], t[cone_l]
    zero = np.zeros_like(th)

    def rot(v):  # cone frame -> world, per line
        return np.einsum("lij,lj->li", Rl, v)

    Rn = rot(np.stack([b * ct, a * st, -a * b * k], axis=1))  # outward normal / (1 + k z)
    ruling = rot(np.stack([a * k * ct, b * k * st, zero + 1.0], axis=1))  # dX/dz
    base = rot(np.stack([a * ct, b * st, zero], axis=1))  # X = base (1 + k z) + ruling0 z
    axis = Rl[:, :, 2]

    # samples along each line (cell centres from z1 to z2)
    u = (np.arange(S) + 0.5) / S
    z = P.z1[cone_l][:, None] + u[None] * (P.z2 - P.z1)[cone_l][:, None]  # (L, S)
    wz = 1 + k[:, None] * z
    Xw = base[:, None, :] * wz[..., None] + axis[:, None, :] * z[..., None] + tl[:, None, :]
    Xw = Xw.reshape(-1, 3)  # (M, 3), M = L S
    cam_of = np.repeat(cam_l, S)
    pts, JI = rig.project_indexed(cam_of, Xw)

    # drop pairs whose image segments are too short
    seg = pts.reshape(-1, 2, S, 2)
    length = np.linalg.norm(seg[:, :, -1] - seg[:, :, 0], axis=-1).max(axis=1)  # (K,)
    long_enough = length >= MIN_LENGTH_PX
    short = int(np.count_nonzero(~long_enough))
    if short:
        sel_l = np.repeat(long_enough, 2)
        sel = np.repeat(sel_l, S)
        n_idx, c_idx = n_idx[long_enough], c_idx[long_enough]
        th, cone_l, cam_l, wz, z = th[sel_l], cone_l[sel_l], cam_l[sel_l], wz[sel_l], z[sel_l]
        Rn, ruling, Rl, tl, ct, st = Rn[sel_l], ruling[sel_l], Rl[sel_l], tl[sel_l], ct[sel_l], st[sel_l]
        a, b = a[sel_l], b[sel_l]
        Xw, cam_of, pts, JI = Xw[sel], cam_of[sel], pts[sel], JI[sel]
    L = len(th)
    cone_of = np.repeat(cone_l, S)
    line = np.tile(np.repeat([0, 1], S), L // 2)
    Cl = centres[cam_l]

    # Jacobian, in (line, sample) blocks: A = [I, -[x - t]x], so J_I A = [J_I, rows (x - t) x r]
    M = len(Xw)
    J4 = JI.reshape(L, S, 2, 3)
    d = (Xw.reshape(L, S, 3) - tl[:, None, :])[:, :, None, :]  # (L, S, 1, 3)
    local = np.empty((L, S, 2, 6))
    local[..., :3] = J4
    local[..., 3] = d[..., 1] * J4[..., 2] - d[..., 2] * J4[..., 1]
    local[..., 4] = d[..., 2] * J4[..., 0] - d[..., 0] * J4[..., 2]
    local[..., 5] = d[..., 0] * J4[..., 1] - d[..., 1] * J4[..., 0]
    if sliding:
        # B = R X_theta (R n~)^T [-I, [C - t]x] / beta, with beta = n~_theta . (X - c) = -n~_theta . c
        # (n~_theta . X = 0 on the cone), X_theta = (1 + k z) (-a sin, b cos, 0)
        c_l = c[cam_l, cone_l]
        beta = -(-b * st * c_l[:, 0] + a * ct * c_l[:, 1])  # (L,)
        rot_l = np.einsum("lij,lj->li", Rl, np.stack([-a * st, b * ct, np.zeros_like(th)], 1)) / beta[:, None]
        u_img = np.einsum("lsik,lk->lsi", J4, rot_l) * wz[:, :, None]  # (L, S, 2)
        w6 = np.concatenate([-Rn, np.cross(Rn, Cl - tl)], axis=1)  # (L, 6)
        local += u_img[..., None] * w6[:, None, None, :]
    local = local.reshape(M, 2, 6)

    # image normals: perpendicular to the projected ruling, on the side where J_I R n points
    d_img = np.einsum("lsik,lk->lsi", J4, ruling).reshape(M, 2)
    out_dir = np.einsum("lsik,lk->lsi", J4, Rn).reshape(M, 2)
    normals = np.stack([-d_img[:, 1], d_img[:, 0]], axis=-1)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    normals *= np.where(np.einsum("mi,mi->m", normals, out_dir) < 0, -1.0, 1.0)[:, None]

    # visibility: inside the image, and not hidden by another cone
    sizes = np.array([cam.size for cam in cams], float)
    wh = sizes[cam_of]
    visible = (pts[:, 0] >= 0) & (pts[:, 1] >= 0) & (pts[:, 0] <= wh[:, 0] - 1) & (pts[:, 1] <= wh[:, 1] - 1)
    if visibility:
        visible &= ~occluded(Xw, cone_of, cam_of, centres, R, t, P, centre, radius, 2 * S)

    counts = ContourCounts(
        kept=len(n_idx),
        inside=int(np.count_nonzero(inside)),
        tangent=int(np.count_nonzero(tangent)),
        behind=int(np.count_nonzero(behind)),
        short=short,
    )
    return Contours(
        points=pts,
        points_world=Xw,
        camera=cam_of,
        cone=cone_of,
        line=line,
        visible=visible,
        normals=normals,
        local_jacobian=local,
        cone_jacobians=JK,
        counts=counts,
        sliding=sliding,
    )


def cone_normal_blocks(
    used: np.ndarray,
    grad: np.ndarray,
    local: np.ndarray,
    cone: np.ndarray,
    weights: np.ndarray,
    r: np.ndarray,
    n_cones: int,
    backend: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-cone 6 x 6 Gauss-Newton blocks of a chamfer term on contour points.

    Args:
        used: (U,) indices of the points used; grad: (U, 2) chamfer gradients there;
        local: (M, 2, 6) ``Contours.local_jacobian``; cone: (M,) ``Contours.cone``;
        weights: (U,) IRLS weights; r: (U,) residuals, pixels; n_cones: C.
        backend: as in ``extremal_contours``.

    Returns:
        Hc (C, 6, 6) ``sum_i w_i g_i g_i^T`` and bc (C, 6) ``sum_i w_i r_i g_i``, g_i =
        ``local_i^T grad_i``, summed over each cone's points.
    """
    backend = backend or os.environ.get("TRACKER_CONTOURS") or "numba"
    if backend == "numba":
        from tracker.contours.kernel import cone_normal_blocks as compiled

        return compiled(used, grad, local, cone, weights, r, n_cones)
    rows = np.einsum("mi,mij->mj", grad, local[used])  # (U, 6)
    cone = cone[used]
    order = np.argsort(cone, kind="stable")
    rows, cone = rows[order], cone[order]
    w = weights[order]
    wr = w * r[order]
    Hc = np.zeros((n_cones, 6, 6))
    bc = np.zeros((n_cones, 6))
    edges = np.searchsorted(cone, np.arange(n_cones + 1))
    for c in range(n_cones):
        a, b = edges[c], edges[c + 1]
        if a != b:
            g = rows[a:b]
            Hc[c] = g.T @ (w[a:b, None] * g)
            bc[c] = g.T @ wr[a:b]
    return Hc, bc


_RIG_ARRAYS: list = [None, None]  # the last rig and its arrays (one tracker uses one rig)


def _rig_arrays(rig: Rig) -> tuple[np.ndarray, ...]:
    """Per camera, contiguous float64: R (N, 3, 3), t (N, 3), (fx, fy, cx, cy) (N, 4),
    distortion (N, 5), size (N, 2)."""
    if _RIG_ARRAYS[0] is not rig:
        cams = rig.cameras
        arrays = (
            np.ascontiguousarray([c.R for c in cams], dtype=np.float64),
            np.ascontiguousarray([c.t for c in cams], dtype=np.float64),
            np.ascontiguousarray(
                [(c.K[0, 0], c.K[1, 1], c.K[0, 2], c.K[1, 2]) for c in cams], dtype=np.float64
            ),
            np.ascontiguousarray([c.dist for c in cams], dtype=np.float64),
            np.ascontiguousarray([c.size for c in cams], dtype=np.float64),
        )
        _RIG_ARRAYS[:] = [rig, arrays]
    return _RIG_ARRAYS[1]


def _extremal_contours_compiled(
    body: Body, kin: Kinematics, rig: Rig, S: int, sliding: bool, visibility: bool
) -> Contours:
    """``extremal_contours`` through the compiled pass (``tracker.contours.kernel``)."""
    from tracker.camera.camera import MIN_DEPTH as CAMERA_MIN_DEPTH
    from tracker.contours.kernel import contour_pass

    P = body.cone_params
    cam_R, cam_t, cam_f, cam_dist, cam_size = _rig_arrays(rig)
    pts, Xw, cam_of, cone_of, line, visible, normals, local, n = contour_pass(
        np.ascontiguousarray(kin.R, dtype=np.float64), np.ascontiguousarray(kin.t, dtype=np.float64),
        P.a, P.b, P.k, P.z1, P.z2, cam_R, cam_t, cam_f, cam_dist, cam_size, float(CAMERA_MIN_DEPTH),
        S, bool(sliding), bool(visibility), MIN_HALF_ANGLE, MIN_DEPTH, MIN_LENGTH_PX,
    )  # fmt: skip
    counts = ContourCounts(
        kept=int(n[0]), inside=int(n[1]), tangent=int(n[2]), behind=int(n[3]), short=int(n[4])
    )
    return Contours(
        points=pts,
        points_world=Xw,
        camera=cam_of,
        cone=cone_of,
        line=line,
        visible=visible,
        normals=normals,
        local_jacobian=local,
        cone_jacobians=kin.J,
        counts=counts,
        sliding=sliding,
    )
