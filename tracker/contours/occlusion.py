"""Occlusion of contour points between the body's cones, by exact ray casting.

A contour point is hidden when the segment from the camera centre to it meets another cone
first. Broad phase: bounding spheres (``bounding_spheres``; the contour module also uses them to
drop cones behind a camera) overlapping as seen from the camera; narrow phase: exact ray /
closed-cone intersection (``tracker.body.cone.ray_cone_hits``, end caps included).
"""

from __future__ import annotations

import numpy as np

from tracker.body.cone import ConeParams, ray_cone_hits


def bounding_spheres(R: np.ndarray, t: np.ndarray, P: ConeParams) -> tuple[np.ndarray, np.ndarray]:
    """Centre (C, 3) and radius (C,) of a sphere enclosing each cone, metres, world."""
    zc = 0.5 * (P.z1 + P.z2)
    centre = t + R[:, :, 2] * zc[:, None]
    wmax = np.maximum(1 + P.k * P.z1, 1 + P.k * P.z2)
    radius = np.hypot(np.maximum(P.a, P.b) * wmax, 0.5 * (P.z2 - P.z1))
    return centre, radius


def occluded(
    X: np.ndarray,
    cone_of: np.ndarray,
    cam_of: np.ndarray,
    centres: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    P: ConeParams,
    sphere_centre: np.ndarray,
    sphere_radius: np.ndarray,
    pair_size: int,
) -> np.ndarray:
    """(M,) True where the segment from the camera centre to X meets another cone first.

    Points come in blocks of ``pair_size`` for each kept (camera, cone) pair. Broad phase, per
    (camera, cone, other cone): the other cone's bounding sphere must overlap the cone's as
    seen from the camera (angular radii) and start in front of its far side. Narrow phase:
    exact ray / closed-cone intersection (end caps included) of every point of a candidate
    pair with the other cone.
    """
    M = len(X)
    hidden = np.zeros(M, bool)
    pair_cam, pair_cone = cam_of[::pair_size], cone_of[::pair_size]
    # angular position and radius of every sphere from every camera: (N, C)
    oc = sphere_centre[None] - centres[:, None, :]
    dist = np.linalg.norm(oc, axis=2)
    e = oc / dist[..., None]
    ang_r = np.arcsin(np.clip(sphere_radius[None] / dist, 0.0, 1.0))
    # per kept pair (K) against every cone (C)
    cos_sep = np.einsum("ki,kci->kc", e[pair_cam, pair_cone], e[pair_cam])
    sep = np.arccos(np.clip(cos_sep, -1.0, 1.0))
    overlap = sep <= ang_r[pair_cam, pair_cone][:, None] + ang_r[pair_cam] + 1e-9
    in_front = (
        dist[pair_cam] - sphere_radius[None] < (dist[pair_cam, pair_cone] + sphere_radius[pair_cone])[:, None]
    )
    cand = overlap & in_front
    cand[np.arange(len(pair_cam)), pair_cone] = False  # a convex cone never hides its own contour
    k_idx, c_idx = np.nonzero(cand)
    if len(k_idx) == 0:
        return hidden
    # per point of a candidate pair: the segment camera -> X must meet the other cone's sphere
    D = (X - centres[cam_of]).reshape(-1, pair_size, 3)  # (K, 2S, 3)
    DD = np.einsum("ksi,ksi->ks", D, D)
    Dk = D[k_idx]  # (n, 2S, 3)
    origin = centres[pair_cam[k_idx]]  # (n, 3)
    W = sphere_centre[c_idx] - origin
    wd = np.einsum("nsi,ni->ns", Dk, W)
    dd = DD[k_idx]
    s = np.clip(wd / dd, 0.0, 1.0)
    gap2 = np.einsum("ni,ni->n", W, W)[:, None] - 2 * s * wd + s * s * dd
    n_i, s_i = np.nonzero(gap2 <= (sphere_radius[c_idx] ** 2)[:, None])
    m_idx = k_idx[n_i] * pair_size + s_i
    c_idx = c_idx[n_i]
    # rays in the other cones' frames: R_c^T X and R_c^T C for all points / cameras at once
    Rcat = R.transpose(1, 0, 2).reshape(3, -1)  # (3, 3C): columns are the cones' axes
    XR = (X @ Rcat).reshape(M, -1, 3)  # (M, C, 3)
    CR = (centres @ Rcat).reshape(len(centres), -1, 3)  # (N, C, 3)
    TR = np.einsum("ci,cij->cj", t, R)  # (C, 3)
    cam_m = cam_of[m_idx]
    o_cone = CR[cam_m, c_idx] - TR[c_idx]
    d_cone = XR[m_idx, c_idx] - CR[cam_m, c_idx]
    hit = ray_cone_hits(o_cone, d_cone, P.take(c_idx))
    # s < 1 - 1e-9: the other cone is met strictly before the point (or the point is inside it)
    hidden[m_idx[hit < 1 - 1e-9]] = True
    return hidden
