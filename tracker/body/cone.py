"""Truncated elliptical cone: the body-part primitive of Knossow et al. (ACCV 2006).

In its own frame the cone's surface is

    X(theta, z) = (a (1 + k z) cos(theta), b (1 + k z) sin(theta), z),   z in [z1, z2],

with ``1 + k z > 0`` on the whole interval. ``a`` is the half-axis along the cone's x axis,
``b`` along its y axis (metres), ``k`` the taper (1/metre, 0 for an elliptical cylinder).
The solid is closed by two elliptical end caps at ``z = z1`` and ``z = z2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.errors import ModelError


@dataclass(frozen=True)
class ConeShape:
    """Shape parameters of a truncated elliptical cone, in its own frame.

    Attributes:
        a: half-axis along the cone's x axis at z = 0, metres (> 0).
        b: half-axis along the cone's y axis at z = 0, metres (> 0).
        k: taper, 1/metre; the cross-section at height z is scaled by (1 + k z).
        z1: lower end of the cone along its z axis, metres.
        z2: upper end, metres (> z1).
    """

    a: float
    b: float
    k: float
    z1: float
    z2: float

    def validate(self, where: str) -> None:
        """Raise ModelError (naming ``where``) if the parameters do not make a cone."""
        values = dict(a=self.a, b=self.b, k=self.k, z1=self.z1, z2=self.z2)
        for field, value in values.items():
            if not np.isfinite(value):
                raise ModelError(f"{where}: cone field {field!r} is not finite ({value})")
        if self.a <= 0 or self.b <= 0:
            raise ModelError(f"{where}: cone half-axes a, b must be > 0 (got a={self.a}, b={self.b})")
        if self.z2 <= self.z1:
            raise ModelError(f"{where}: cone needs z2 > z1 (got z1={self.z1}, z2={self.z2})")
        if min(1 + self.k * self.z1, 1 + self.k * self.z2) <= 0:
            raise ModelError(
                f"{where}: cone taper k={self.k} makes 1 + k z <= 0 on [z1, z2] = [{self.z1}, {self.z2}]"
            )

    @property
    def length(self) -> float:
        """Length z2 - z1 of the cone along its axis, metres."""
        return self.z2 - self.z1

    def surface(self, theta: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Surface points X(theta, z) in the cone frame.

        Args:
            theta: angles, radians, any shape S.
            z: heights, metres, broadcastable with theta.

        Returns:
            points: shape S + (3,), metres, cone frame.
        """
        theta, z = np.broadcast_arrays(np.asarray(theta, float), np.asarray(z, float))
        s = 1 + self.k * z
        return np.stack([self.a * s * np.cos(theta), self.b * s * np.sin(theta), z], axis=-1)

    def normal(self, theta: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Outward (unnormalised) normals n = (1+kz) (b cos, a sin, -a b k), shape S + (3,)."""
        theta, z = np.broadcast_arrays(np.asarray(theta, float), np.asarray(z, float))
        s = 1 + self.k * z
        return s[..., None] * np.stack(
            [
                self.b * np.cos(theta),
                self.a * np.sin(theta),
                np.full_like(theta, -self.a * self.b * self.k),
            ],
            axis=-1,
        )

    def scaled(self, axial: float, radial_a: float, radial_b: float) -> ConeShape:
        """A cone stretched by ``axial`` along z and by ``radial_a`` / ``radial_b`` across.

        The shape is preserved: z1, z2 scale by ``axial`` and the taper by ``1 / axial``.
        """
        return ConeShape(
            a=self.a * radial_a,
            b=self.b * radial_b,
            k=self.k / axial,
            z1=self.z1 * axial,
            z2=self.z2 * axial,
        )

    def mesh(self, n_theta: int = 48) -> tuple[np.ndarray, np.ndarray]:
        """A closed triangle mesh of the solid (side and both caps).

        Args:
            n_theta: number of vertices around each end ellipse.

        Returns:
            vertices: (2 n_theta + 2, 3) metres, cone frame; faces: (4 n_theta, 3) vertex
            indices, counter-clockwise seen from outside.
        """
        theta = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
        bottom = self.surface(theta, np.full(n_theta, self.z1))
        top = self.surface(theta, np.full(n_theta, self.z2))
        vertices = np.vstack([bottom, top, [[0, 0, self.z1]], [[0, 0, self.z2]]])
        i = np.arange(n_theta)
        j = (i + 1) % n_theta
        side1 = np.stack([i, j, n_theta + j], axis=1)
        side2 = np.stack([i, n_theta + j, n_theta + i], axis=1)
        cap_bottom = np.stack([np.full(n_theta, 2 * n_theta), j, i], axis=1)
        cap_top = np.stack([np.full(n_theta, 2 * n_theta + 1), n_theta + i, n_theta + j], axis=1)
        return vertices, np.vstack([side1, side2, cap_bottom, cap_top]).astype(np.int64)


def ray_cone_hits(origins_cone: np.ndarray, dirs_cone: np.ndarray, shapes: ConeParams) -> np.ndarray:
    """First intersection distance of rays with closed truncated cones (side and caps).

    Everything is vectorised: ray i is tested against cone ``shapes[i]`` (broadcast the
    parameters to pair many rays with many cones).

    Args:
        origins_cone: (N, 3) ray origins in each cone's frame, metres.
        dirs_cone: (N, 3) ray directions in each cone's frame (any length; the distance is
            returned in units of that length).
        shapes: cone parameters, each field of shape (N,) (or broadcastable).

    Returns:
        s: (N,) smallest s >= 0 such that origin + s dir lies on the solid's boundary,
        ``inf`` where the ray misses.
    """
    o = np.asarray(origins_cone, float)
    d = np.asarray(dirs_cone, float)
    a, b, k, z1, z2 = shapes.a, shapes.b, shapes.k, shapes.z1, shapes.z2
    # side: (x/a)^2 + (y/b)^2 - (1 + k z)^2 = 0 along o + s d
    ox, oy, oz = o[..., 0] / a, o[..., 1] / b, o[..., 2]
    dx, dy, dz = d[..., 0] / a, d[..., 1] / b, d[..., 2]
    w0 = 1 + k * oz
    qa = dx * dx + dy * dy - (k * dz) ** 2
    qb = 2 * (ox * dx + oy * dy - w0 * k * dz)
    qc = ox * ox + oy * oy - w0 * w0
    best = np.full(np.broadcast(ox, a).shape, np.inf)
    disc = qb * qb - 4 * qa * qc
    ok = disc >= 0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        # stable roots of qa s^2 + qb s + qc = 0 (qa may vanish for a ray parallel to a ruling)
        qq = -0.5 * (qb + np.where(qb >= 0, sq, -sq))
        r1 = np.where(qa != 0, qq / qa, np.where(qb != 0, -qc / qb, np.inf))
        r2 = np.where(qq != 0, qc / qq, np.inf)
    for s in (r1, r2):
        z = oz + s * dz
        valid = ok & np.isfinite(s) & (s >= 0) & (z >= z1) & (z <= z2) & (1 + k * z > 0)
        best = np.where(valid & (s < best), s, best)
    # caps: z = z1 and z = z2 inside the scaled ellipse
    for zc in (z1, z2):
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (zc - oz) / dz
        x = ox + s * dx
        y = oy + s * dy
        valid = np.isfinite(s) & (s >= 0) & (x * x + y * y <= (1 + k * zc) ** 2)
        best = np.where(valid & (s < best), s, best)
    return best


@dataclass(frozen=True)
class ConeParams:
    """Parameters of many cones as arrays (vectorised counterpart of ConeShape).

    Attributes:
        a, b, k, z1, z2: arrays of one shape (C,) (or broadcastable), same meaning and units
            as ConeShape's fields.
    """

    a: np.ndarray
    b: np.ndarray
    k: np.ndarray
    z1: np.ndarray
    z2: np.ndarray

    @classmethod
    def stack(cls, shapes: list[ConeShape]) -> ConeParams:
        """Stack ConeShape values into arrays of shape (C,)."""
        return cls(*(np.array([getattr(s, f) for s in shapes], float) for f in ("a", "b", "k", "z1", "z2")))

    def take(self, index: np.ndarray) -> ConeParams:
        """Parameters of cones ``index`` (any integer array shape)."""
        return ConeParams(self.a[index], self.b[index], self.k[index], self.z1[index], self.z2[index])
