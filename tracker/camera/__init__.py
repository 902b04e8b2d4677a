"""Cameras (layer L1): pinhole cameras with distortion, rigs, their calibration files, and
multi-view triangulation.

- ``camera``: ``Camera`` (projection and its Jacobian, distortion, scaling).
- ``rig``: ``Rig``, the take's cameras by name; ``Rig.load`` / ``Rig.save`` read and write
  calibration files.
- ``calibration_files``: Pose2Sim/anipose TOML and EasyMocap YAML.
- ``qualisys``: Qualisys ``.qca.txt`` calibrations.
- ``triangulation``: robust multi-view triangulation of 2-D keypoints.
- calibrating cameras from a board: ``boards`` (checkerboard, ChArUco), ``board_detection``
  (sub-pixel corners, blurred / partial boards rejected), ``intrinsics`` (K and distortion),
  ``extrinsics`` (the rig from shared views), ``bundle`` (its bundle adjustment, SciPy).

May import: L0 (``tracker.errors``, ``tracker.util``) and ``tracker.body.keypoint_names``.
"""

from tracker.camera.camera import MIN_DEPTH, ROTATION_TOL, Camera
from tracker.camera.rig import Rig

__all__ = ["MIN_DEPTH", "ROTATION_TOL", "Camera", "Rig"]
