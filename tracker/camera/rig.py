"""A rig: the take's cameras, ordered and named, with its calibration files (``Rig.load`` /
``Rig.save``, the formats in ``calibration_files``) and the standard ring of synthetic cameras."""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from tracker.camera.calibration_files import load_cameras, save_toml
from tracker.camera.camera import Camera, SizeArg
from tracker.errors import CalibrationError


@dataclass(frozen=True)
class Rig:
    """An ordered set of cameras with unique names.

    Index by position (``rig[0]``) or by name (``rig["cam0"]``); iterating yields cameras.

    Attributes:
        cameras: the cameras, in file order.
    """

    cameras: tuple[Camera, ...]

    def __post_init__(self) -> None:
        cams = tuple(self.cameras)
        if not cams:
            raise CalibrationError("a rig needs at least one camera")
        for c in cams:
            if not isinstance(c, Camera):
                raise CalibrationError(f"rig entries must be Camera objects, got {type(c).__name__}")
        names = [c.name for c in cams]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise CalibrationError(f"duplicate camera names in rig: {', '.join(dup)}")
        object.__setattr__(self, "cameras", cams)

    @property
    def names(self) -> tuple[str, ...]:
        """Camera names, in order."""
        return tuple(c.name for c in self.cameras)

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self.cameras)

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def __getitem__(self, key: int | str) -> Camera:
        if isinstance(key, str):
            for c in self.cameras:
                if c.name == key:
                    return c
            raise KeyError(f"no camera {key!r} in rig; cameras: {', '.join(self.names)}")
        return self.cameras[key]

    def project_indexed(self, camera: np.ndarray, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project many points, each into its own camera, with the projection Jacobian.

        Points grouped by camera (as the contour module orders them) are projected one
        contiguous block per camera, with ``Camera.project_with_jacobian``.

        Args:
            camera: (M,) camera index of each point.
            points_world: (M, 3) metres, world frame.

        Returns:
            pixels (M, 2) and Jacobian (M, 2, 3) pixels per metre.
        """
        camera = np.asarray(camera)
        X = np.asarray(points_world, float)
        pixels = np.empty((len(X), 2))
        J = np.empty((len(X), 2, 3))
        order = None
        if len(camera) > 1 and np.any(camera[1:] < camera[:-1]):
            order = np.argsort(camera, kind="stable")
            camera, X = camera[order], X[order]
        bounds = np.searchsorted(camera, np.arange(len(self.cameras) + 1))
        for j, cam in enumerate(self.cameras):
            a, b = bounds[j], bounds[j + 1]
            if a != b:
                pixels[a:b], J[a:b] = cam.project_with_jacobian(X[a:b])
        if order is not None:
            pixels[order], J[order] = pixels.copy(), J.copy()
        return pixels, J

    def scaled(self, factor: float) -> Rig:
        """Every camera at ``factor`` times its resolution (see Camera.scaled)."""
        return Rig(tuple(c.scaled(factor) for c in self.cameras))

    @classmethod
    def load(cls, path: str | os.PathLike, size: SizeArg = None) -> Rig:
        """Read a calibration: Pose2Sim/anipose ``.toml``, or EasyMocap ``intri.yml``/``extri.yml``.

        Args:
            path: a ``.toml`` file; or an EasyMocap folder, or its ``intri.yml`` (``extri.yml``
                must be its sibling).
            size: image ``(width, height)`` in pixels, for all cameras or as ``{name: (w, h)}``.
                Only used by EasyMocap files, which store no size (unless ``H_``/``W_`` keys).

        Returns:
            The rig, cameras in file order. Translations are in metres (as Pose2Sim writes).

        Raises:
            CalibrationError: naming the file, the camera and the field.
        """
        return cls(tuple(load_cameras(path, size)))

    def save(self, path: str | os.PathLike) -> None:
        """Write the rig as a Pose2Sim/anipose TOML file (atomically; floats as ``repr``).

        Rotations are written as Rodrigues vectors, translations in metres. Loading the file back
        gives cameras equal to these ones (bit for bit when each camera's ``rvec`` produced its R,
        as for cameras read from TOML, EasyMocap ``R_`` or :meth:`ring`).
        """
        save_toml(self.cameras, path)

    @classmethod
    def ring(
        cls,
        n: int = 6,
        size: tuple[int, int] = (640, 480),
        radius: float = 4.0,
        height: float = 1.2,
        target: tuple[float, float, float] = (0.0, 0.0, 0.9),
        fov_deg: float = 50.0,
    ) -> Rig:
        """``n`` cameras evenly spaced on a circle around the world Z axis, looking at ``target``.

        Camera i sits at angle ``2 pi i / n`` from +x, ``radius`` metres from the axis, ``height``
        metres up, without roll (image up is as close to world +Z as possible), with square
        pixels, the principal point at the image centre and zero distortion. With the defaults a
        2 m person standing at the target spans about 70% of the image height.

        Args:
            n: number of cameras, named ``cam0`` .. ``cam{n-1}``.
            size: image ``(width, height)``, pixels.
            radius: distance from the Z axis, metres.
            height: camera height, metres.
            target: (3,) world point at the image centre, metres.
            fov_deg: horizontal field of view, degrees.
        """
        cams = []
        for i in range(n):
            a = 2.0 * math.pi * i / n
            C = (radius * math.cos(a), radius * math.sin(a), height)
            cams.append(Camera.look_at(f"cam{i}", C, target, size, fov_deg))
        return cls(tuple(cams))
