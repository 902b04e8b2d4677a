"""Camera rigs for synthetic takes beyond ``Rig.ring``: uneven placements with lens distortion."""

from __future__ import annotations

import numpy as np

from tracker.camera.camera import Camera
from tracker.camera.rig import Rig
from tracker.errors import OptionError

#: Azimuths (degrees from +x) of ``irregular_rig``'s cameras: uneven gaps (47-104 degrees),
#: no two cameras facing each other.
IRREGULAR_AZIMUTHS = (8.0, 55.0, 159.0, 221.0, 297.0)


def irregular_rig(
    size: tuple[int, int] = (320, 240),
    rng: np.random.Generator | None = None,
    target: tuple[float, float, float] = (0.0, 0.0, 0.9),
) -> Rig:
    """Five cameras at uneven azimuths, distances, heights and fields of view, with lens
    distortion: the kind of rig a lab sets up by hand, not a regular ring.

    Per camera (named ``cam0`` .. ``cam4``): azimuth ``IRREGULAR_AZIMUTHS`` (+-5 degrees),
    distance 3.4-4.6 m from the Z axis, height 0.7-2.3 m, horizontal field of view 50-62
    degrees, roll +-4 degrees, aimed within 0.15 m of ``target``, and distortion k1 in
    [-0.25, 0.05], k2 in [-0.05, 0.1], p1, p2 within +-0.002 (OpenCV's (k1, k2, p1, p2, k3)).

    Args:
        size: image ``(width, height)``, pixels.
        rng: the random draws (default ``np.random.default_rng(0)``).
        target: (3,) world point the cameras roughly look at, metres.

    Returns:
        the rig.
    """
    if len(size) != 2 or min(size) < 1:
        raise OptionError("irregular_rig size", "(width, height) in pixels", size)
    rng = np.random.default_rng(0) if rng is None else rng
    cams = []
    for i, azimuth in enumerate(IRREGULAR_AZIMUTHS):
        a = np.radians(azimuth + rng.uniform(-5.0, 5.0))
        radius, height = rng.uniform(3.4, 4.6), rng.uniform(0.7, 2.3)
        centre = (radius * np.cos(a), radius * np.sin(a), height)
        aim = np.asarray(target, float) + rng.uniform(-0.15, 0.15, 3)
        dist = np.array(
            [rng.uniform(-0.25, 0.05), rng.uniform(-0.05, 0.1), *rng.uniform(-0.002, 0.002, 2), 0.0]
        )
        cams.append(Camera.look_at(f"cam{i}", centre, aim, tuple(size), rng.uniform(50.0, 62.0),
                                   rng.uniform(-4.0, 4.0), dist))  # fmt: skip
    return Rig(tuple(cams))
