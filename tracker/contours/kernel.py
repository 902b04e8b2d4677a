"""The compiled contour pass: one Numba loop over cameras, cones, lines and samples.

It computes what ``tracker.contours`` computes with NumPy (the reference implementation, kept
selectable with ``backend="numpy"`` or ``TRACKER_CONTOURS=numpy``): the kept (camera, cone)
pairs, the contour points and their projection, the (2, 6) Jacobian block of every point
``J_I (A + B)``, the image normals, and visibility (in the image, and not hidden by another
cone: the same bounding-sphere broad phase and exact ray / closed-cone narrow phase). The
formulas and their conventions are those of ``tracker/contours/extremal.py``; tests/contours/test_contour_kernel.py
checks that both agree to 1e-10.

The NumPy version spends its time in ~150 small array operations per call; here every point is
a few hundred flops in one pass. Compiled on first use (a few seconds) and cached on disk by
Numba (``cache=True``: ``__pycache__`` next to this file, or ``NUMBA_CACHE_DIR``). The functions
release the GIL (``nogil=True``): evidence threads can run while they do.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _ray_cone_hit(o0, o1, o2, d0, d1, d2, a, b, k, z1, z2):
    """Scalar ``tracker.body.cone.ray_cone_hits``: smallest s >= 0 on the closed cone, inf if none."""
    ox, oy, oz = o0 / a, o1 / b, o2
    dx, dy, dz = d0 / a, d1 / b, d2
    w0 = 1.0 + k * oz
    qa = dx * dx + dy * dy - (k * dz) ** 2
    qb = 2.0 * (ox * dx + oy * dy - w0 * k * dz)
    qc = ox * ox + oy * oy - w0 * w0
    best = np.inf
    disc = qb * qb - 4.0 * qa * qc
    if disc >= 0.0:
        sq = math.sqrt(disc)
        qq = -0.5 * (qb + (sq if qb >= 0.0 else -sq))
        if qa != 0.0:
            r1 = qq / qa
        elif qb != 0.0:
            r1 = -qc / qb
        else:
            r1 = np.inf
        r2 = qc / qq if qq != 0.0 else np.inf
        for s in (r1, r2):
            if math.isfinite(s) and s >= 0.0:
                z = oz + s * dz
                if z >= z1 and z <= z2 and 1.0 + k * z > 0.0 and s < best:
                    best = s
    if dz != 0.0:
        for zc in (z1, z2):
            s = (zc - oz) / dz
            if math.isfinite(s) and s >= 0.0:
                x = ox + s * dx
                y = oy + s * dy
                wc = 1.0 + k * zc
                if x * x + y * y <= wc * wc and s < best:
                    best = s
    return best


@njit(cache=True, nogil=True)
def ray_cone_hits_compiled(o, d, a, b, k, z1, z2):
    """(N,) first hit distances of rays (N, 3) with cones of parameters (N,) each (cone frames)."""
    n = o.shape[0]
    out = np.empty(n)
    for i in range(n):
        out[i] = _ray_cone_hit(o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2],
                               a[i], b[i], k[i], z1[i], z2[i])  # fmt: skip
    return out


@njit(cache=True, nogil=True)
def contour_pass(
    R, t, ca, cb, ck, cz1, cz2,
    cam_R, cam_t, cam_f, cam_dist, cam_size, cam_min_depth,
    S, sliding, visibility, min_half_angle, min_depth, min_length_px,
):  # fmt: skip
    """All contour points of all cones in all cameras, with Jacobian blocks, normals, visibility.

    Args:
        R: (C, 3, 3) cone-to-world rotations; t: (C, 3) cone origins, metres.
        ca, cb, ck, cz1, cz2: (C,) cone parameters (``ConeParams`` fields).
        cam_R: (N, 3, 3) world-to-camera rotations; cam_t: (N, 3) metres.
        cam_f: (N, 4) fx, fy, cx, cy, pixels; cam_dist: (N, 5) k1, k2, p1, p2, k3.
        cam_size: (N, 2) width, height, pixels; cam_min_depth: the camera module's depth clamp.
        S: samples per line; sliding, visibility: as in ``extremal_contours``.
        min_half_angle, min_depth, min_length_px: the pair thresholds of ``tracker.contours``.

    Returns:
        points (M, 2), points_world (M, 3), camera (M,), cone (M,), line (M,), visible (M,),
        normals (M, 2), local_jacobian (M, 2, 6), counts (5,) = kept, inside, tangent, behind,
        short.
    """
    C = R.shape[0]
    N = cam_R.shape[0]
    centres = np.empty((N, 3))
    for n in range(N):
        for i in range(3):
            centres[n, i] = -(cam_R[n, 0, i] * cam_t[n, 0] + cam_R[n, 1, i] * cam_t[n, 1]
                              + cam_R[n, 2, i] * cam_t[n, 2])  # fmt: skip
    # bounding spheres of the cones
    sph_c = np.empty((C, 3))
    sph_r = np.empty(C)
    for c in range(C):
        zc = 0.5 * (cz1[c] + cz2[c])
        for i in range(3):
            sph_c[c, i] = t[c, i] + R[c, i, 2] * zc
        wmax = max(1.0 + ck[c] * cz1[c], 1.0 + ck[c] * cz2[c])
        sph_r[c] = math.hypot(max(ca[c], cb[c]) * wmax, 0.5 * (cz2[c] - cz1[c]))

    # --- pair classification, camera-major -------------------------------------------------
    counts = np.zeros(5, np.int64)
    pair_cam = np.empty(N * C, np.int64)
    pair_cone = np.empty(N * C, np.int64)
    pair_phi = np.empty(N * C)
    pair_psi = np.empty(N * C)
    cc = np.empty((N, C, 3))  # camera centre in each cone frame
    K = 0
    for n in range(N):
        for c in range(C):
            for i in range(3):
                cc[n, c, i] = (R[c, 0, i] * (centres[n, 0] - t[c, 0]) + R[c, 1, i] * (centres[n, 1] - t[c, 1])
                               + R[c, 2, i] * (centres[n, 2] - t[c, 2]))  # fmt: skip
            F = cb[c] * cc[n, c, 0]
            G = ca[c] * cc[n, c, 1]
            H = -ca[c] * cb[c] * (1.0 + ck[c] * cc[n, c, 2])
            rho = math.hypot(F, G)
            if rho <= abs(H) * (1.0 + 1e-12):
                counts[1] += 1
                continue
            cos_psi = -H / (rho if rho > 0.0 else 1.0)
            psi = math.acos(min(max(cos_psi, -1.0), 1.0))
            if psi < min_half_angle or psi > np.pi - min_half_angle:
                counts[2] += 1
                continue
            depth = (sph_c[c, 0] * cam_R[n, 2, 0] + sph_c[c, 1] * cam_R[n, 2, 1] + sph_c[c, 2] * cam_R[n, 2, 2]
                     + cam_t[n, 2])  # fmt: skip
            if depth - sph_r[c] < min_depth:
                counts[3] += 1
                continue
            pair_cam[K] = n
            pair_cone[K] = c
            pair_phi[K] = math.atan2(G, F)
            pair_psi[K] = psi
            K += 1

    # --- points, projection, Jacobian blocks, normals ----------------------------------------
    M_max = K * 2 * S
    pts = np.empty((M_max, 2))
    Xw = np.empty((M_max, 3))
    cam_of = np.empty(M_max, np.int64)
    cone_of = np.empty(M_max, np.int64)
    line_of = np.empty(M_max, np.int64)
    visible = np.empty(M_max, np.bool_)
    normals = np.empty((M_max, 2))
    local = np.empty((M_max, 2, 6))
    kept_cam = np.empty(K, np.int64)
    kept_cone = np.empty(K, np.int64)
    J = np.empty((2, 3))
    Jn = np.empty((2, 3))
    Rn = np.empty(3)
    ruling = np.empty(3)
    base = np.empty(3)
    rot = np.empty(3)
    w6 = np.empty(6)
    m = 0  # next free point slot
    kept = 0
    for p in range(K):
        n, c = pair_cam[p], pair_cone[p]
        a, b, k = ca[c], cb[c], ck[c]
        fx, fy, px0, py0 = cam_f[n, 0], cam_f[n, 1], cam_f[n, 2], cam_f[n, 3]
        k1, k2, p1, p2, k3 = cam_dist[n, 0], cam_dist[n, 1], cam_dist[n, 2], cam_dist[n, 3], cam_dist[n, 4]
        m0 = m
        for ln in range(2):
            th = pair_phi[p] + (pair_psi[p] if ln == 0 else -pair_psi[p])
            ct, st = math.cos(th), math.sin(th)
            for i in range(3):
                Rn[i] = R[c, i, 0] * (b * ct) + R[c, i, 1] * (a * st) + R[c, i, 2] * (-a * b * k)
                ruling[i] = R[c, i, 0] * (a * k * ct) + R[c, i, 1] * (b * k * st) + R[c, i, 2]
                base[i] = R[c, i, 0] * (a * ct) + R[c, i, 1] * (b * st)
            if sliding:
                beta = -(-b * st * cc[n, c, 0] + a * ct * cc[n, c, 1])
                for i in range(3):
                    rot[i] = (R[c, i, 0] * (-a * st) + R[c, i, 1] * (b * ct)) / beta
                # w6 = [-Rn, Rn x (C - t)]
                e0 = centres[n, 0] - t[c, 0]
                e1 = centres[n, 1] - t[c, 1]
                e2 = centres[n, 2] - t[c, 2]
                w6[0], w6[1], w6[2] = -Rn[0], -Rn[1], -Rn[2]
                w6[3] = Rn[1] * e2 - Rn[2] * e1
                w6[4] = Rn[2] * e0 - Rn[0] * e2
                w6[5] = Rn[0] * e1 - Rn[1] * e0
            for s in range(S):
                z = cz1[c] + ((s + 0.5) / S) * (cz2[c] - cz1[c])
                wz = 1.0 + k * z
                X0 = base[0] * wz + R[c, 0, 2] * z + t[c, 0]
                X1 = base[1] * wz + R[c, 1, 2] * z + t[c, 1]
                X2 = base[2] * wz + R[c, 2, 2] * z + t[c, 2]
                # projection with Jacobian (Camera.project_with_jacobian)
                xc0 = cam_R[n, 0, 0] * X0 + cam_R[n, 0, 1] * X1 + cam_R[n, 0, 2] * X2 + cam_t[n, 0]
                xc1 = cam_R[n, 1, 0] * X0 + cam_R[n, 1, 1] * X1 + cam_R[n, 1, 2] * X2 + cam_t[n, 1]
                xc2 = cam_R[n, 2, 0] * X0 + cam_R[n, 2, 1] * X1 + cam_R[n, 2, 2] * X2 + cam_t[n, 2]
                iz = 1.0 / max(xc2, cam_min_depth)
                x, y = xc0 * iz, xc1 * iz
                r2 = x * x + y * y
                radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
                xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
                yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
                dradial = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)
                dxx = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
                dxy = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
                dyy = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
                Jn[0, 0] = fx * dxx * iz
                Jn[0, 1] = fx * dxy * iz
                Jn[0, 2] = -fx * (dxx * x + dxy * y) * iz
                Jn[1, 0] = fy * dxy * iz
                Jn[1, 1] = fy * dyy * iz
                Jn[1, 2] = -fy * (dxy * x + dyy * y) * iz
                for r in range(2):
                    for i in range(3):
                        J[r, i] = (
                            Jn[r, 0] * cam_R[n, 0, i] + Jn[r, 1] * cam_R[n, 1, i] + Jn[r, 2] * cam_R[n, 2, i]
                        )
                pts[m, 0] = fx * xd + px0
                pts[m, 1] = fy * yd + py0
                Xw[m, 0], Xw[m, 1], Xw[m, 2] = X0, X1, X2
                cam_of[m], cone_of[m], line_of[m] = n, c, ln
                # J_I A = [J_I, rows (x - t) x r]
                d0, d1, d2 = X0 - t[c, 0], X1 - t[c, 1], X2 - t[c, 2]
                for r in range(2):
                    local[m, r, 0] = J[r, 0]
                    local[m, r, 1] = J[r, 1]
                    local[m, r, 2] = J[r, 2]
                    local[m, r, 3] = d1 * J[r, 2] - d2 * J[r, 1]
                    local[m, r, 4] = d2 * J[r, 0] - d0 * J[r, 2]
                    local[m, r, 5] = d0 * J[r, 1] - d1 * J[r, 0]
                if sliding:
                    for r in range(2):
                        u = (J[r, 0] * rot[0] + J[r, 1] * rot[1] + J[r, 2] * rot[2]) * wz
                        for i in range(6):
                            local[m, r, i] += u * w6[i]
                # image normal: perpendicular to the projected ruling, outward like J_I R n
                di0 = J[0, 0] * ruling[0] + J[0, 1] * ruling[1] + J[0, 2] * ruling[2]
                di1 = J[1, 0] * ruling[0] + J[1, 1] * ruling[1] + J[1, 2] * ruling[2]
                o0 = J[0, 0] * Rn[0] + J[0, 1] * Rn[1] + J[0, 2] * Rn[2]
                o1 = J[1, 0] * Rn[0] + J[1, 1] * Rn[1] + J[1, 2] * Rn[2]
                nx, ny = -di1, di0
                norm = max(math.sqrt(nx * nx + ny * ny), 1e-300)
                nx, ny = nx / norm, ny / norm
                if nx * o0 + ny * o1 < 0.0:
                    nx, ny = -nx, -ny
                normals[m, 0], normals[m, 1] = nx, ny
                u_px, v_px = pts[m, 0], pts[m, 1]
                visible[m] = (
                    u_px >= 0 and v_px >= 0 and u_px <= cam_size[n, 0] - 1 and v_px <= cam_size[n, 1] - 1
                )
                m += 1
        # drop the pair if both its image segments are too short
        length = 0.0
        for ln in range(2):
            f, e = m0 + ln * S, m0 + ln * S + S - 1
            length = max(length, math.hypot(pts[e, 0] - pts[f, 0], pts[e, 1] - pts[f, 1]))
        if not length >= min_length_px:
            counts[4] += 1
            m = m0
            continue
        kept_cam[kept], kept_cone[kept] = n, c
        kept += 1
    counts[0] = kept

    # --- visibility: hidden by another cone ----------------------------------------------
    if visibility and kept > 0:
        P = 2 * S
        dist = np.empty((N, C))
        e = np.empty((N, C, 3))
        ang_r = np.empty((N, C))
        for n in range(N):
            for c in range(C):
                v0 = sph_c[c, 0] - centres[n, 0]
                v1 = sph_c[c, 1] - centres[n, 1]
                v2 = sph_c[c, 2] - centres[n, 2]
                dd = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
                dist[n, c] = dd
                e[n, c, 0], e[n, c, 1], e[n, c, 2] = v0 / dd, v1 / dd, v2 / dd
                ang_r[n, c] = math.asin(min(max(sph_r[c] / dd, 0.0), 1.0))
        for p in range(kept):
            n, c = kept_cam[p], kept_cone[p]
            far = dist[n, c] + sph_r[c]
            for o in range(C):
                if o == c:  # a convex cone never hides its own contour
                    continue
                cos_sep = e[n, c, 0] * e[n, o, 0] + e[n, c, 1] * e[n, o, 1] + e[n, c, 2] * e[n, o, 2]
                sep = math.acos(min(max(cos_sep, -1.0), 1.0))
                if not (sep <= ang_r[n, c] + ang_r[n, o] + 1e-9 and dist[n, o] - sph_r[o] < far):
                    continue
                W0 = sph_c[o, 0] - centres[n, 0]
                W1 = sph_c[o, 1] - centres[n, 1]
                W2 = sph_c[o, 2] - centres[n, 2]
                WW = W0 * W0 + W1 * W1 + W2 * W2
                r2o = sph_r[o] ** 2
                # the camera in cone o's frame
                oc0 = (R[o, 0, 0] * (centres[n, 0] - t[o, 0]) + R[o, 1, 0] * (centres[n, 1] - t[o, 1])
                       + R[o, 2, 0] * (centres[n, 2] - t[o, 2]))  # fmt: skip
                oc1 = (R[o, 0, 1] * (centres[n, 0] - t[o, 0]) + R[o, 1, 1] * (centres[n, 1] - t[o, 1])
                       + R[o, 2, 1] * (centres[n, 2] - t[o, 2]))  # fmt: skip
                oc2 = (R[o, 0, 2] * (centres[n, 0] - t[o, 0]) + R[o, 1, 2] * (centres[n, 1] - t[o, 1])
                       + R[o, 2, 2] * (centres[n, 2] - t[o, 2]))  # fmt: skip
                for mm in range(p * P, p * P + P):
                    if not visible[mm]:
                        continue
                    D0 = Xw[mm, 0] - centres[n, 0]
                    D1 = Xw[mm, 1] - centres[n, 1]
                    D2 = Xw[mm, 2] - centres[n, 2]
                    DD = D0 * D0 + D1 * D1 + D2 * D2
                    wd = D0 * W0 + D1 * W1 + D2 * W2
                    sc = min(max(wd / DD, 0.0), 1.0)
                    if WW - 2 * sc * wd + sc * sc * DD > r2o:
                        continue
                    dc0 = R[o, 0, 0] * D0 + R[o, 1, 0] * D1 + R[o, 2, 0] * D2
                    dc1 = R[o, 0, 1] * D0 + R[o, 1, 1] * D1 + R[o, 2, 1] * D2
                    dc2 = R[o, 0, 2] * D0 + R[o, 1, 2] * D1 + R[o, 2, 2] * D2
                    hit = _ray_cone_hit(oc0, oc1, oc2, dc0, dc1, dc2, ca[o], cb[o], ck[o], cz1[o], cz2[o])
                    # the other cone is met strictly before the point (or the point is inside it)
                    if hit < 1.0 - 1e-9:
                        visible[mm] = False
    return (pts[:m], Xw[:m], cam_of[:m], cone_of[:m], line_of[:m], visible[:m], normals[:m],
            local[:m], counts)  # fmt: skip


@njit(cache=True, nogil=True)
def cone_normal_blocks(used, grad, local, cone, weights, r, n_cones):
    """Per-cone 6 x 6 Gauss-Newton blocks of the chamfer term (``FrameSolver.normal_equations``).

    Args:
        used: (U,) indices of the points used; grad: (U, 2) chamfer gradients at them, px / px;
        local: (M, 2, 6) contour Jacobian blocks; cone: (M,) cone index of each point;
        weights: (U,) IRLS weights; r: (U,) residuals, px; n_cones: C.

    Returns:
        Hc (C, 6, 6) ``sum w g g^T`` and bc (C, 6) ``sum w r g``, with ``g = local^T grad`` the
        point's row per cone twist.
    """
    Hc = np.zeros((n_cones, 6, 6))
    bc = np.zeros((n_cones, 6))
    g = np.empty(6)
    for u in range(used.shape[0]):
        m = used[u]
        c = cone[m]
        for i in range(6):
            g[i] = grad[u, 0] * local[m, 0, i] + grad[u, 1] * local[m, 1, i]
        w = weights[u]
        wr = w * r[u]
        for i in range(6):
            wg = w * g[i]
            bc[c, i] += g[i] * wr
            for j in range(6):
                Hc[c, i, j] += wg * g[j]
    return Hc, bc
