"""The one Y-up convention of every file the library writes or reads Y-up (TRC, BVH, .mot, .osim).

Our world is Z-up (x forward, y left, z up). Y-up files use Pose2Sim's ``zup2yup``: file
``(X, Y, Z) = (y, z, x)`` of our world, a right-handed cyclic permutation of the axes (no sign
flip). A subject facing our +x faces the file's +Z, with their left at +X.

OpenSim body frames follow OpenSim's own habit instead (X forward, Y up, Z to the body's right):
``(X, Y, Z)_body = (x, z, -y)`` of our link frames, so that ``pelvis_tilt`` (about Z),
``pelvis_list`` (about X) and ``hip_flexion``-like axes mean what OpenSim users expect.
"""

from __future__ import annotations

import numpy as np

#: World Z-up -> Y-up file axes (rows: the file's X, Y, Z in world coordinates).
ZUP_TO_YUP = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
#: Our link frame -> OpenSim body frame axes (rows: the body's X, Y, Z in link coordinates).
LINK_TO_OSIM_BODY = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def to_y_up(points: np.ndarray) -> np.ndarray:
    """Points (..., 3) of our Z-up world in Y-up file axes: ``(y, z, x)``."""
    return np.asarray(points, float) @ ZUP_TO_YUP.T


def from_y_up(points: np.ndarray) -> np.ndarray:
    """Points (..., 3) of a Y-up file in our Z-up world: ``(x, y, z) = (Z, X, Y)``."""
    return np.asarray(points, float) @ ZUP_TO_YUP
