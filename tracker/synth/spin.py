"""A motion clip spun about a horizontal axis: the fast-rotation test motions (a backflip-like
turn of the whole body while the clip's own motion goes on)."""

from __future__ import annotations

import numpy as np

from tracker.errors import OptionError
from tracker.io.trc import Trc


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` radians about the unit ``axis`` (Rodrigues)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def spun_trc(trc: Trc, turns_per_second: float = 1.0, axis=(0.0, 1.0, 0.0)) -> Trc:
    """``trc`` (Z-up, metres) with every frame turned about a horizontal ``axis`` (world, unit
    after normalising) through the frame's pelvis, by ``2 pi turns_per_second (t - t0)``:
    frame 0 is unchanged, and at one turn per second the body is upside down after 0.5 s.

    The pelvis is the ``Hip`` marker, else the midpoint of ``RHip`` and ``LHip``.

    Raises:
        OptionError: an axis that is not horizontal or not finite, a rate that is not finite.
        ValueError: the clip has no pelvis markers.
    """
    axis = np.asarray(axis, float)
    if (
        axis.shape != (3,)
        or not np.all(np.isfinite(axis))
        or np.linalg.norm(axis[:2]) < 1e-9
        or abs(axis[2]) > 1e-9
    ):
        raise OptionError("spun_trc axis", "a horizontal (x, y, 0) direction", tuple(axis))
    if not np.isfinite(turns_per_second):
        raise OptionError("spun_trc turns_per_second", "a finite number", turns_per_second)
    axis = axis / np.linalg.norm(axis)
    names = list(trc.names)
    if "Hip" in names:
        pelvis = trc.points[:, names.index("Hip")]
    elif "RHip" in names and "LHip" in names:
        pelvis = 0.5 * (trc.points[:, names.index("RHip")] + trc.points[:, names.index("LHip")])
    else:
        raise ValueError(f"spun_trc: the clip has no Hip or RHip/LHip marker ({', '.join(names)})")
    t = np.asarray(trc.times, float) - float(trc.times[0])
    points = np.empty_like(trc.points)
    for f in range(len(t)):
        R = _rotation(axis, 2 * np.pi * turns_per_second * t[f])
        points[f] = (trc.points[f] - pelvis[f]) @ R.T + pelvis[f]
    return Trc(trc.names, points, trc.times, trc.frame_numbers, trc.rate, trc.units)
