"""A pinhole camera with OpenCV distortion: projection, its Jacobian, back-projection, scaling.

Conventions (OpenCV): ``x_cam = R @ X_world + t`` in metres, camera frame x right, y down,
z forward; ``p = K @ x_cam``; pixel (0, 0) is the centre of the top-left pixel; distortion
``(k1, k2, p1, p2, k3)``; camera centre ``C = -R.T @ t``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from tracker.errors import CalibrationError

#: Smallest depth (metres) counted as in front of a camera; projection clamps depth to it.
MIN_DEPTH = 1e-6
#: Tolerance on ``R.T @ R - I`` (max abs entry) for a matrix to count as a rotation.
ROTATION_TOL = 1e-6

SizeArg = tuple[int, int] | Mapping[str, tuple[int, int]] | None


def _field_error(camera: str, fieldname: str, detail: str) -> CalibrationError:
    err = CalibrationError(f"camera {camera!r}: {fieldname}: {detail}")
    err.field, err.detail = fieldname, detail  # lets file loaders re-word it with file fields
    return err


def _checked(camera: str, fieldname: str, value, sizes: tuple[int, ...], shape=None) -> np.ndarray:
    """A read-only float64 copy of ``value``, with ``size in sizes`` (and ``shape`` if given)."""
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise _field_error(camera, fieldname, f"not a numeric array ({e})") from None
    if (shape is not None and a.shape != shape) or a.size not in sizes or a.ndim > 2:
        want = shape if shape is not None else f"{' or '.join(map(str, sizes))} values"
        raise _field_error(camera, fieldname, f"expected {want}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise _field_error(camera, fieldname, f"non-finite value in {a.tolist()}")
    a = a if shape is not None else a.ravel()
    a.flags.writeable = False
    return a


def _points(points: np.ndarray, dim: int, what: str) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 0 or p.shape[-1] != dim:
        raise ValueError(f"{what}: expected shape (..., {dim}), got {p.shape}")
    return p


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated pinhole camera with OpenCV radial-tangential distortion.

    Attributes:
        name: camera name, unique within a rig.
        K: (3, 3) intrinsics ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels (no skew).
        dist: (5,) distortion ``(k1, k2, p1, p2, k3)``; 4 values are accepted (k3 = 0).
        R: (3, 3) world -> camera rotation.
        t: (3,) world -> camera translation, metres.
        size: ``(width, height)`` in pixels.
        rvec: (3,) Rodrigues vector of R. Computed from R if omitted; kept when given so that
            files storing Rodrigues vectors round-trip bit for bit.

    Raises:
        CalibrationError: naming the camera and the field, on any invalid value.
    """

    name: str
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple[int, int]
    rvec: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise CalibrationError(f"camera name must be a non-empty string, got {self.name!r}")
        name = self.name
        K = _checked(name, "K", self.K, (9,), (3, 3))
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise _field_error(name, "K", f"focal lengths must be positive, got {K[0, 0]}, {K[1, 1]}")
        if K[0, 1] != 0 or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
            raise _field_error(name, "K", f"expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
        dist = _checked(name, "dist", self.dist, (4, 5))
        if dist.size == 4:
            dist = np.append(dist, 0.0)
            dist.flags.writeable = False
        R = _checked(name, "R", self.R, (9,), (3, 3))
        err = float(np.abs(R.T @ R - np.eye(3)).max())
        det = float(np.linalg.det(R))
        if err > ROTATION_TOL or det < 0:
            raise _field_error(name, "R", f"not a rotation (|R.T R - I| = {err:.3g}, det = {det:.6g})")
        t = _checked(name, "t", self.t, (3,))
        try:
            w, h = (float(s) for s in self.size)
        except (TypeError, ValueError):
            raise _field_error(name, "size", f"expected (width, height), got {self.size!r}") from None
        if not (w > 0 and h > 0 and w.is_integer() and h.is_integer()):
            raise _field_error(name, "size", f"expected positive integers, got {self.size!r}")
        if self.rvec is None:
            rvec = cv2.Rodrigues(R)[0].ravel()
            rvec.flags.writeable = False
        else:
            rvec = _checked(name, "rvec", self.rvec, (3,))
            gap = float(np.abs(cv2.Rodrigues(rvec)[0] - R).max())
            if gap > ROTATION_TOL:
                raise _field_error(name, "rvec", f"disagrees with R by {gap:.3g}")
        for key, value in (("K", K), ("dist", dist), ("R", R), ("t", t), ("rvec", rvec)):
            object.__setattr__(self, key, value)
        object.__setattr__(self, "size", (int(w), int(h)))

    @classmethod
    def from_rvec(cls, name: str, K, dist, rvec, t, size: tuple[int, int]) -> Camera:
        """A camera whose rotation is given as a (3,) Rodrigues vector (world -> camera)."""
        rvec = _checked(name, "rvec", rvec, (3,))
        return cls(name, K, dist, cv2.Rodrigues(rvec)[0], t, size, rvec=rvec)

    @classmethod
    def look_at(
        cls,
        name: str,
        centre,
        target,
        size: tuple[int, int] = (640, 480),
        fov_deg: float = 50.0,
        roll_deg: float = 0.0,
        dist=None,
    ) -> Camera:
        """A camera at ``centre`` (world, metres) looking at ``target``, image up towards world +Z.

        Args:
            name: camera name.
            centre: (3,) camera centre, world, metres.
            target: (3,) world point imaged at the principal point.
            size: image (width, height), pixels.
            fov_deg: horizontal field of view, degrees (square pixels, centred principal point).
            roll_deg: rotation of the image about the optical axis, degrees.
            dist: distortion (k1, k2, p1, p2[, k3]); zero by default.
        """
        w, h = size
        f = (w / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
        K = np.array([[f, 0.0, (w - 1) / 2.0], [0.0, f, (h - 1) / 2.0], [0.0, 0.0, 1.0]])
        C, target = np.asarray(centre, float), np.asarray(target, float)
        z = (target - C) / np.linalg.norm(target - C)
        down = np.array([0.0, 0.0, -1.0])
        y = down - (down @ z) * z
        if np.linalg.norm(y) < 1e-9:
            raise CalibrationError(f"{name}: looks straight up or down; no roll-free pose")
        y /= np.linalg.norm(y)
        x = np.cross(y, z)
        r = math.radians(roll_deg)
        x, y = math.cos(r) * x + math.sin(r) * y, -math.sin(r) * x + math.cos(r) * y
        rvec = cv2.Rodrigues(np.stack([x, y, z]))[0].ravel()
        R = cv2.Rodrigues(rvec)[0]  # R from rvec exactly, so that save/load is bit-exact
        return cls(name, K, np.zeros(5) if dist is None else dist, R, -R @ C, (w, h), rvec=rvec)

    def scaled(self, factor: float) -> Camera:
        """The same camera imaging at ``factor`` times the resolution (e.g. 0.5 for a 1920x1080
        camera whose images are processed at 960x540).

        Pixel centres are kept consistent: ``u' = factor (u + 0.5) - 0.5``, so ``cv2.resize`` of
        the image to the new size matches this camera.
        """
        if not (np.isfinite(factor) and factor > 0):
            raise CalibrationError(f"{self.name}: scale factor must be > 0, got {factor}")
        w, h = self.size
        size = (max(1, round(w * factor)), max(1, round(h * factor)))
        sx, sy = size[0] / w, size[1] / h  # exact ratios of the rounded size
        K = self.K.copy()
        K[0, 0], K[1, 1] = K[0, 0] * sx, K[1, 1] * sy
        K[0, 2], K[1, 2] = sx * (K[0, 2] + 0.5) - 0.5, sy * (K[1, 2] + 0.5) - 0.5
        return Camera(self.name, K, self.dist, self.R, self.t, size, rvec=self.rvec)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Camera):
            return NotImplemented
        return (
            self.name == other.name
            and self.size == other.size
            and all(np.array_equal(getattr(self, k), getattr(other, k)) for k in "K dist R t".split())
        )

    __hash__ = None  # mutable-looking arrays inside: not hashable

    @property
    def width(self) -> int:
        """Image width in pixels."""
        return self.size[0]

    @property
    def height(self) -> int:
        """Image height in pixels."""
        return self.size[1]

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre in the world frame, metres: ``-R.T @ t``."""
        return -self.R.T @ self.t

    @property
    def KR(self) -> np.ndarray:
        """(3, 3) ``K @ R``, for the cheap pinhole Jacobian rows."""
        return self.K @ self.R

    @property
    def P(self) -> np.ndarray:
        """(3, 4) projection matrix ``K @ [R | t]`` (pinhole part, no distortion)."""
        return self.K @ np.column_stack([self.R, self.t])

    @cached_property
    def has_distortion(self) -> bool:
        """True if any distortion coefficient is non-zero (computed once: ``dist`` is read-only)."""
        return bool(np.any(self.dist != 0))

    def to_camera(self, points_world: np.ndarray) -> np.ndarray:
        """World points to the camera frame.

        Args:
            points_world: (..., 3) metres, world frame.

        Returns:
            (..., 3) metres, camera frame (z is the depth along the optical axis).
        """
        return _points(points_world, 3, "points_world") @ self.R.T + self.t

    def in_front(self, points_world: np.ndarray) -> np.ndarray:
        """(...,) bool: depth greater than :data:`MIN_DEPTH` (metres)."""
        return self.to_camera(points_world)[..., 2] > MIN_DEPTH

    def _normalised(self, points_world: np.ndarray):
        return self._normalised_camera(self.to_camera(points_world))

    @staticmethod
    def _normalised_camera(xc: np.ndarray):
        z = np.maximum(xc[..., 2], MIN_DEPTH)
        return xc[..., 0] / z, xc[..., 1] / z, z

    def _distort(self, x: np.ndarray, y: np.ndarray):
        k1, k2, p1, p2, k3 = self.dist
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return xd, yd

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """Project world points to pixels with the full OpenCV distortion model.

        Points at depth below :data:`MIN_DEPTH` (behind the camera) are projected with their depth
        clamped to :data:`MIN_DEPTH`: the result is finite but meaningless; mask with
        :meth:`in_front`.

        Args:
            points_world: (..., 3) metres, world frame.

        Returns:
            (..., 2) pixels ``(u, v)``, (0, 0) the centre of the top-left pixel.
        """
        return self.project_camera(self.to_camera(points_world))

    def project_camera(self, points_camera: np.ndarray) -> np.ndarray:
        """``project`` of points already in the camera frame (``to_camera``'s (..., 3), metres):
        (..., 2) pixels, the same values."""
        x, y, _ = self._normalised_camera(points_camera)
        if self.has_distortion:
            x, y = self._distort(x, y)
        K = self.K
        return np.stack([K[0, 0] * x + K[0, 2], K[1, 1] * y + K[1, 2]], axis=-1)

    def project_jacobian(self, points_world: np.ndarray) -> np.ndarray:
        """Derivative of :meth:`project` with respect to the world point, distortion included.

        Args:
            points_world: (..., 3) metres, world frame.

        Returns:
            (..., 2, 3) pixels per metre. Meaningless (but finite) where not :meth:`in_front`.
        """
        x, y, z = self._normalised(points_world)
        zero = np.zeros_like(x)
        # d(x, y)/d x_cam for x = X/Z, y = Y/Z
        J_n = np.stack([np.stack([1 / z, zero, -x / z], -1), np.stack([zero, 1 / z, -y / z], -1)], -2)
        fx, fy = self.K[0, 0], self.K[1, 1]
        if self.has_distortion:
            k1, k2, p1, p2, k3 = self.dist
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dradial = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)  # d radial / d r2
            dxx = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
            dxy = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y  # also d yd / d x
            dyy = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
            J_d = np.stack([np.stack([fx * dxx, fx * dxy], -1), np.stack([fy * dxy, fy * dyy], -1)], -2)
            J_n = J_d @ J_n
        else:
            J_n = J_n * np.array([fx, fy])[:, None]
        return J_n @ self.R

    def project_with_jacobian(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`project` and :meth:`project_jacobian` of (N, 3) world points in one pass.

        Returns:
            pixels (N, 2) and Jacobian (N, 2, 3) pixels per metre (depth clamped as in project).
        """
        X = np.asarray(points_world, float)
        xc = X @ self.R.T + self.t
        z = np.maximum(xc[:, 2], MIN_DEPTH)
        iz = 1.0 / z
        x, y = xc[:, 0] * iz, xc[:, 1] * iz
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        J = np.empty((len(X), 2, 3))
        if self.has_distortion:
            k1, k2, p1, p2, k3 = self.dist
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            dradial = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)
            dxx = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
            dxy = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
            dyy = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
        else:
            xd, yd = x, y
            dxx, dxy, dyy = 1.0, 0.0, 1.0
        # d pixel / d x_cam = diag(f) J_dist [[1/z, 0, -x/z], [0, 1/z, -y/z]]
        J[:, 0, 0] = fx * dxx * iz
        J[:, 0, 1] = fx * dxy * iz
        J[:, 0, 2] = -fx * (dxx * x + dxy * y) * iz
        J[:, 1, 0] = fy * dxy * iz
        J[:, 1, 1] = fy * dyy * iz
        J[:, 1, 2] = -fy * (dxy * x + dyy * y) * iz
        pixels = np.stack([fx * xd + cx, fy * yd + cy], axis=1)
        return pixels, J @ self.R

    def _normalised_from_pixels(self, pixels: np.ndarray) -> np.ndarray:
        flat = pixels.reshape(-1, 2)
        if not self.has_distortion:
            K = self.K
            return (flat - K[:2, 2]) / np.array([K[0, 0], K[1, 1]])
        # Iterate to convergence: OpenCV's default is 5 fixed iterations (visible error at corners).
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
        src = np.ascontiguousarray(flat, dtype=np.float64).reshape(-1, 1, 2)
        if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4
            out = cv2.undistortPointsIter(src, self.K, self.dist, None, None, crit)
        else:  # OpenCV 5
            out = cv2.undistortPoints(src, self.K, self.dist, criteria=crit)
        return out.reshape(-1, 2)

    def unproject(self, pixels: np.ndarray) -> np.ndarray:
        """Unit viewing rays through pixels, undistorted, in the world frame.

        Args:
            pixels: (..., 2) pixel coordinates ``(u, v)``.

        Returns:
            (..., 3) unit directions in the world frame; the rays start at :attr:`center`.
        """
        pixels = _points(pixels, 2, "pixels")
        xy = self._normalised_from_pixels(pixels)
        rays = np.column_stack([xy, np.ones(len(xy))])
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        return (rays @ self.R).reshape(*pixels.shape[:-1], 3)  # rays @ R == (R.T @ rays.T).T

    @cached_property
    def _pixel_rays(self) -> np.ndarray:
        u, v = np.meshgrid(np.arange(self.width, dtype=float), np.arange(self.height, dtype=float))
        rays = self.unproject(np.stack([u, v], axis=-1))
        rays.flags.writeable = False
        return rays

    def pixel_rays_world(self) -> np.ndarray:
        """(H, W, 3) unit world directions of the rays through every pixel centre (cached)."""
        return self._pixel_rays
