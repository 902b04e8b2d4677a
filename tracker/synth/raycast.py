"""The body's cones posed at one configuration, and exact ray casting against them.

Every pixel's viewing ray (through the pixel centre, distortion included: the rays come from
``Camera.pixel_rays_world``) is intersected analytically with every closed cone it may meet
(:func:`tracker.body.cone.ray_cone_hits`: side quadric and both end caps). The broad phase projects
each cone's bounding box into the image and only casts the pixels of that rectangle, so the cost
follows the body's image area, not the image size. This is independent of the contour module:
the silhouettes it gives are the check of the predicted extremal contours.

``PosedCones`` are the cones with a per-part albedo (``part_colours``) for the shading of
``tracker.synth.render``. The normal at a hit is exact: on the side
``n = (1 + k z) (b cos t, a sin t, -a b k)`` (equal, up to a positive factor, to
``(x / a^2, y / b^2, -k (1 + k z))`` at the hit point ``(x, y, z)``), ``(0, 0, -+1)`` on the caps.
"""

from __future__ import annotations

import weakref
import zlib
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from tracker.body.body import Body
from tracker.body.cone import ConeParams, ray_cone_hits
from tracker.camera.camera import Camera

#: RGB albedo (in [0, 1]) of the default body's parts (clothes); left parts are 8 % darker, so the
#: two legs crossing still show an edge.
PART_COLOURS = {
    "pelvis": (0.16, 0.22, 0.42),
    "abdomen": (0.70, 0.20, 0.17),
    "torso": (0.78, 0.27, 0.20),
    "head": (0.80, 0.60, 0.46),
    "clavicle": (0.74, 0.25, 0.19),
    "upper_arm": (0.90, 0.62, 0.18),
    "forearm": (0.82, 0.62, 0.48),
    "hand": (0.72, 0.52, 0.40),
    "thigh": (0.20, 0.28, 0.52),
    "shank": (0.15, 0.22, 0.45),
    "foot": (0.72, 0.72, 0.74),
}
_LEFT_DARKER = 0.92
#: Broad phase: pixels of margin around each cone's projected bounding box, and boundary samples
#: per edge of the box in normalised coordinates (they bound the distorted image of the box).
_MARGIN_PX = 1
_EDGE_SAMPLES = 12
#: Corners nearer than this depth (metres) to the camera: the cone's rectangle is the whole image.
_MIN_CORNER_DEPTH = 1e-3
#: |z - z_cap| below this (metres, cone frame) counts as a cap hit when choosing the normal.
_CAP_TOL = 1e-9


@dataclass(frozen=True)
class PosedCones:
    """The body's cones at one configuration, with what the broad phase needs.

    Attributes:
        R: (C, 3, 3) cone-to-world rotations.
        t: (C, 3) cone origins, world, metres.
        params: the cones' shapes, fields of shape (C,).
        colours: (C, 3) RGB albedo in [0, 1] per cone.
    """

    R: np.ndarray
    t: np.ndarray
    params: ConeParams
    colours: np.ndarray

    @classmethod
    def of(cls, body: Body, q: np.ndarray, colours: np.ndarray | None = None) -> PosedCones:
        """Pose the body's cones at q (C = number of cones); ``colours`` (C, 3) overrides."""
        R, t = body.cone_poses(np.asarray(q, float))
        cols = part_colours(body) if colours is None else np.asarray(colours, float)
        if cols.shape != (len(body.cones), 3):
            raise ValueError(f"colours: expected shape ({len(body.cones)}, 3), got {cols.shape}")
        return cls(R, t, body.cone_params, cols)

    def __len__(self) -> int:
        return len(self.t)

    def subset(self, index) -> PosedCones:
        """The cones ``index`` (an int array or a list of cone indices), in that order."""
        i = np.atleast_1d(np.asarray(index, dtype=np.int64))
        return PosedCones(self.R[i], self.t[i], self.params.take(i), self.colours[i])

    def box_corners_world(self) -> np.ndarray:
        """(C, 8, 3) corners of each cone's bounding box (aligned with the cone frame), world."""
        P = self.params
        w = np.maximum(1 + P.k * P.z1, 1 + P.k * P.z2)
        sx, sy, sz = np.meshgrid([-1.0, 1.0], [-1.0, 1.0], [0.0, 1.0], indexing="ij")
        sx, sy, sz = sx.ravel(), sy.ravel(), sz.ravel()
        corners = np.stack(
            [
                sx[None] * (P.a * w)[:, None],
                sy[None] * (P.b * w)[:, None],
                P.z1[:, None] + sz[None] * (P.z2 - P.z1)[:, None],
            ],
            axis=-1,
        )  # (C, 8, 3) cone frame
        return np.einsum("cij,ckj->cki", self.R, corners) + self.t[:, None, :]


def part_colours(body: Body) -> np.ndarray:
    """(C, 3) RGB albedo of each cone: :data:`PART_COLOURS` by part name (``_l`` / ``_r``
    suffix stripped, left darker); parts of other bodies get a colour from a hash of the name."""
    out = np.empty((len(body.cones), 3))
    for i, cone in enumerate(body.cones):
        base, side = cone.name, ""
        if base[-2:] in ("_l", "_r"):
            base, side = base[:-2], base[-1]
        if base in PART_COLOURS:
            rgb = np.array(PART_COLOURS[base])
        else:
            h = zlib.crc32(base.encode())
            rgb = 0.25 + 0.6 * np.array([(h >> s & 0xFF) / 255.0 for s in (0, 8, 16)])
        out[i] = rgb * (_LEFT_DARKER if side == "l" else 1.0)
    return out


# --- ray grids --------------------------------------------------------------------------------

_RAY_CACHE: dict[tuple[int, int], tuple[weakref.ref, np.ndarray]] = {}
_RAY_CACHE_SIZE = 16


def grid_rays_world(camera: Camera, supersample: int = 1) -> np.ndarray:
    """Unit world ray directions of a pixel grid ``supersample`` times finer than the image.

    Grid sample ``(gu, gv)`` sits at pixel ``((gu + 0.5) / s - 0.5, (gv + 0.5) / s - 0.5)``: the
    s x s samples of a pixel are centred on it. With ``s = 1`` this is ``pixel_rays_world()``.

    Returns:
        (s H, s W, 3) unit directions, world frame, from ``camera.center``. Cached, read-only.
    """
    s = int(supersample)
    if s < 1:
        raise ValueError(f"supersample must be a positive integer, got {supersample!r}")
    if s == 1:
        return camera.pixel_rays_world()
    key = (id(camera), s)
    hit = _RAY_CACHE.get(key)
    if hit is not None and hit[0]() is camera:
        return hit[1]
    w, h = camera.size
    g = (np.arange(s * w) + 0.5) / s - 0.5, (np.arange(s * h) + 0.5) / s - 0.5
    u, v = np.meshgrid(*g)
    rays = camera.unproject(np.stack([u, v], axis=-1))
    rays.flags.writeable = False
    if len(_RAY_CACHE) >= _RAY_CACHE_SIZE:
        _RAY_CACHE.pop(next(iter(_RAY_CACHE)))
    _RAY_CACHE[key] = (weakref.ref(camera), rays)
    return rays


def cone_rectangles(cones: PosedCones, camera: Camera, supersample: int = 1) -> np.ndarray:
    """Broad phase: per cone, the grid rectangle that contains its whole image.

    The cone's box is in front of the camera when its 8 corners are, and then its pinhole image
    lies inside the box of the projected corners (central projection keeps convexity); that box,
    in normalised coordinates, is mapped through the distortion by sampling its boundary. A cone
    with a corner behind (or within 1 mm of) the camera gets the whole grid, one wholly behind
    the camera an empty rectangle.

    Returns:
        (C, 4) int ``(u0, v0, u1, v1)`` inclusive grid bounds; empty (u1 < u0) when the cone is
        outside the image.
    """
    s = int(supersample)
    W, H = camera.size[0] * s, camera.size[1] * s
    xc = camera.to_camera(cones.box_corners_world())  # (C, 8, 3)
    z = xc[..., 2]
    front = (z > _MIN_CORNER_DEPTH).all(axis=1)
    zs = np.where(front[:, None], z, 1.0)
    x, y = xc[..., 0] / zs, xc[..., 1] / zs
    x0, x1, y0, y1 = x.min(1), x.max(1), y.min(1), y.max(1)
    f = np.linspace(0.0, 1.0, _EDGE_SAMPLES)
    zero, one = np.zeros_like(f), np.ones_like(f)
    fx = np.concatenate([f, f, zero, one])  # boundary of the unit square
    fy = np.concatenate([zero, one, f, f])
    bx = x0[:, None] + fx[None] * (x1 - x0)[:, None]
    by = y0[:, None] + fy[None] * (y1 - y0)[:, None]
    pts_cam = np.stack([bx, by, np.ones_like(bx)], axis=-1)
    pix = camera.project((pts_cam - camera.t) @ camera.R)  # (C, 4 E, 2) pixels
    g = (pix + 0.5) * s - 0.5
    rect = np.stack(
        [
            np.floor(g[..., 0].min(1)) - _MARGIN_PX * s,
            np.floor(g[..., 1].min(1)) - _MARGIN_PX * s,
            np.ceil(g[..., 0].max(1)) + _MARGIN_PX * s,
            np.ceil(g[..., 1].max(1)) + _MARGIN_PX * s,
        ],
        axis=1,
    )
    rect = np.where(front[:, None], rect, [0, 0, W - 1, H - 1])
    rect = np.where((z <= 0).all(axis=1)[:, None], [0, 0, -1, -1], rect)  # wholly behind: nothing
    rect = np.nan_to_num(rect, nan=-1.0, posinf=1e9, neginf=-1e9)
    lo = np.maximum(rect[:, :2], 0)
    hi = np.minimum(rect[:, 2:], [W - 1, H - 1])
    return np.concatenate([lo, hi], axis=1).astype(np.int64)


class Hits(NamedTuple):
    """First hits of a set of rays (see :func:`cast`).

    Attributes:
        labels: (N,) int16 cone index of the first hit, -1 on a miss.
        depth: (N,) float64 distance along the ray, in units of the ray direction's length
            (metres for unit rays), inf on a miss.
        normals: (N, 3) float64 unit outward world normal at the hit, 0 on a miss.
    """

    labels: np.ndarray
    depth: np.ndarray
    normals: np.ndarray


def _first_hits(cones: PosedCones, origin: np.ndarray, dirs: np.ndarray, groups, n_rays: int):
    """Exact narrow phase for candidate rays of each cone; z-buffer over cones per ray.

    Args:
        groups: (cone index, (n,) ray indices) pairs, one per candidate cone.
        n_rays: number of rays (size of the z-buffer).

    Returns:
        the winning pairs: ray index, cone index, distance, and the cone-frame hit point."""
    if not groups:
        e = np.zeros(0, np.int64)
        return e, e, np.zeros(0), np.zeros((0, 3))
    o, d, cone = [], [], []
    for c, ray in groups:
        R = cones.R[c]
        d.append(dirs[ray] @ R)  # R.T @ dir, row-wise
        o.append(np.broadcast_to(R.T @ (origin - cones.t[c]), (len(ray), 3)))
        cone.append(np.full(len(ray), c, np.int64))
    ray = np.concatenate([g[1] for g in groups])
    o, d, cone = np.concatenate(o), np.concatenate(d), np.concatenate(cone)
    s = ray_cone_hits(o, d, cones.params.take(cone))
    hit = np.flatnonzero(np.isfinite(s))
    ray, cone, s = ray[hit], cone[hit], s[hit]
    zbuf = np.full(n_rays, np.inf)
    np.minimum.at(zbuf, ray, s)
    win = np.flatnonzero(s <= zbuf[ray])
    # exact ties (two surfaces meeting at one point) keep the lower cone index
    win = win[np.unique(ray[win], return_index=True)[1]]
    ray, cone, s = ray[win], cone[win], s[win]
    X = o[hit[win]] + s[:, None] * d[hit[win]]
    return ray, cone, s, X


def _world_normals(cones: PosedCones, cone: np.ndarray, X: np.ndarray) -> np.ndarray:
    """(N, 3) unit outward world normals at cone-frame surface points X of cones ``cone``."""
    P = cones.params.take(cone)
    z = X[:, 2]
    n = np.stack([X[:, 0] / P.a**2, X[:, 1] / P.b**2, -P.k * (1 + P.k * z)], axis=1)
    cap1, cap2 = np.abs(z - P.z1) <= _CAP_TOL, np.abs(z - P.z2) <= _CAP_TOL
    n[cap1] = (0.0, 0.0, -1.0)
    n[cap2] = (0.0, 0.0, 1.0)
    n = np.einsum("nij,nj->ni", cones.R[cone], n)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def cast(cones: PosedCones, origin_world: np.ndarray, dirs_world: np.ndarray) -> Hits:
    """First hit of arbitrary rays from one origin against all cones (no image broad phase:
    each ray is tested against every cone whose bounding sphere it meets).

    Args:
        cones: the posed cones.
        origin_world: (3,) ray origin (a camera centre), world, metres.
        dirs_world: (N, 3) ray directions, world frame (unit for depths in metres).
    """
    origin = np.asarray(origin_world, float)
    dirs = np.asarray(dirs_world, float).reshape(-1, 3)
    P = cones.params
    zc = 0.5 * (P.z1 + P.z2)
    centre = cones.t + cones.R[:, :, 2] * zc[:, None]
    radius = np.hypot(np.maximum(P.a, P.b) * np.maximum(1 + P.k * P.z1, 1 + P.k * P.z2), 0.5 * (P.z2 - P.z1))
    oc = centre - origin  # (C, 3)
    proj = dirs @ oc.T  # (N, C)
    dd = np.einsum("ni,ni->n", dirs, dirs)[:, None]
    dist2 = np.einsum("ci,ci->c", oc, oc)[None] - np.maximum(proj, 0) ** 2 / dd
    near = dist2 <= radius[None] ** 2 * (1 + 1e-9)
    groups = [(c, np.flatnonzero(near[:, c])) for c in range(len(cones)) if near[:, c].any()]
    N = len(dirs)
    labels = np.full(N, -1, np.int16)
    depth = np.full(N, np.inf)
    normals = np.zeros((N, 3))
    ray, cone, s, X = _first_hits(cones, origin, dirs, groups, N)
    labels[ray], depth[ray] = cone, s
    normals[ray] = _world_normals(cones, cone, X)
    return Hits(labels, depth, normals)


def cast_grid(cones: PosedCones, camera: Camera, supersample: int):
    """Cast every ray of the camera's (supersampled) grid, broad phase by cone rectangles.

    Returns:
        the hit rays only: flat grid index (n,), cone (n,), depth (n,) metres, unit world
        normal (n, 3); and the grid shape (h, w)."""
    rays = grid_rays_world(camera, supersample)
    h, w = rays.shape[:2]
    rect = cone_rectangles(cones, camera, supersample)
    groups = []
    for c, (u0, v0, u1, v1) in enumerate(rect):
        if u1 >= u0 and v1 >= v0:
            groups.append((c, (np.arange(v0, v1 + 1)[:, None] * w + np.arange(u0, u1 + 1)[None]).ravel()))
    ray, cone, s, X = _first_hits(cones, camera.center, rays.reshape(-1, 3), groups, h * w)
    return ray, cone, s, _world_normals(cones, cone, X), (h, w)
