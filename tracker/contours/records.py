"""The records of the predicted extremal contours: the points, their visibility, image normals and
Jacobian blocks (``Contours``), and the (camera, cone) pairs kept and dropped (``ContourCounts``).

``tracker.contours.extremal.extremal_contours`` makes them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class ContourCounts:
    """How many (camera, cone) pairs were kept or dropped, and why."""

    kept: int
    inside: int
    tangent: int
    behind: int
    short: int


@dataclass(frozen=True)
class Contours:
    """Predicted extremal contours of all cones in all cameras at one configuration.

    Points are ordered by camera, then cone, then line (0, 1), then sample along the line
    (z1 to z2); only the (camera, cone) pairs kept are present. The order is stable under
    small changes of q as long as the same pairs are kept.

    Attributes:
        points: (M, 2) pixels.
        points_world: (M, 3) contour generator points, world frame, metres.
        camera: (M,) camera index in the rig.
        cone: (M,) cone index in ``body.cones``.
        line: (M,) 0 or 1, which of the two contour generators.
        visible: (M,) True where no other body part hides the point and it is in the image.
        normals: (M, 2) unit image normals of the contour, pointing out of the cone's
            silhouette.
        local_jacobian: (M, 2, 6) pixel velocity per cone twist, J_I (A + B) (or J_I A without
            sliding); twist = Pinocchio LOCAL_WORLD_ALIGNED at the cone origin, linear first.
        cone_jacobians: (C, 6, nv) the cones' kinematic Jacobians J_K.
        counts: kept and dropped (camera, cone) pairs.
        sliding: whether the sliding term B is included.
    """

    points: np.ndarray
    points_world: np.ndarray
    camera: np.ndarray
    cone: np.ndarray
    line: np.ndarray
    visible: np.ndarray
    normals: np.ndarray
    local_jacobian: np.ndarray
    cone_jacobians: np.ndarray
    counts: ContourCounts
    sliding: bool

    def __len__(self) -> int:
        return len(self.points)

    @cached_property
    def jacobian(self) -> np.ndarray:
        """(M, 2, nv) full image Jacobian J_I (A + B) J_K of every point w.r.t. the tangent v.

        Built on first access only; the solver uses ``local_jacobian`` and ``cone_jacobians``.
        """
        return np.einsum("mij,mjk->mik", self.local_jacobian, self.cone_jacobians[self.cone])

    def bounding_boxes(self, n_cameras: int, visible_only: bool = False) -> np.ndarray:
        """Per camera (x0, y0, x1, y1) pixel box of its contour points, shape (n_cameras, 4);
        NaN rows for cameras without points."""
        out = np.full((n_cameras, 4), np.nan)
        sel = self.visible if visible_only else np.ones(len(self), bool)
        for j in range(n_cameras):
            p = self.points[sel & (self.camera == j)]
            if len(p):
                out[j] = [*p.min(axis=0), *p.max(axis=0)]
        return out
