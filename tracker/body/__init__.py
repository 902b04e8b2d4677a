"""The articulated body (layer L1): URDF -> Pinocchio model, its cones, shape space, keypoints.

- ``body``: ``Body`` (the model, its frames, cones and keypoints), ``Kinematics``, ``placements``.
- ``urdf``: the URDF reader and writer, with the ``<tracker:cone>`` extension.
- ``cone``: one truncated elliptical cone's geometry in its own frame.
- ``shape``: the subject's shape parameters (radii, lengths) and a body made from them.
- ``numdiff``: finite-difference Jacobians stepping through ``pin.integrate``.
- ``keypoint_names``: the 2-D keypoint detector's names and its left/right swap.

May import: ``tracker.errors`` and ``tracker.util`` (L0). Never ``tracker.camera``.
"""

from tracker.body.body import (
    KEYPOINT_NAMES,
    SEGMENTS,
    Body,
    Cone,
    Kinematics,
    default_urdf_path,
    placements,
    segment_lengths_of,
)

__all__ = [
    "KEYPOINT_NAMES",
    "SEGMENTS",
    "Body",
    "Cone",
    "Kinematics",
    "default_urdf_path",
    "placements",
    "segment_lengths_of",
]
