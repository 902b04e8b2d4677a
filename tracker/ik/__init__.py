"""Inverse kinematics: fit the body to named 3-D points (the joint centres of a TRC frame).

Modules, one concept each:

- ``keypoints``: :func:`fit_keypoints`, one frame (the cost, the prior, the result
  :class:`IkResult`);
- ``solver``: its Levenberg-Marquardt descent with the joint limits as an active-set box step;
- ``cold_start``: :func:`initial_configuration` and the grid search per limb group used
  without a start pose;
- ``subject``: :func:`calibrate_segments`, :func:`fit_subject` (segment lengths of a subject)
  and :func:`fit_sequence` (a whole clip);
- ``start``: :func:`initial_pose_from_trc`, the start pose of a track from a TRC frame.

May import: L0-L3 (in practice ``body`` and ``io``). Never ``tracker.fit``.
"""

from tracker.ik.cold_start import GRID_REST_WEIGHT, PELVIS_KEYPOINTS, UP_KEYPOINTS, initial_configuration
from tracker.ik.keypoints import IkResult, fit_keypoints
from tracker.ik.solver import MIN_KEYPOINTS
from tracker.ik.start import initial_pose_from_trc
from tracker.ik.subject import calibrate_segments, fit_sequence, fit_subject

__all__ = [
    "GRID_REST_WEIGHT",
    "MIN_KEYPOINTS",
    "PELVIS_KEYPOINTS",
    "UP_KEYPOINTS",
    "IkResult",
    "calibrate_segments",
    "fit_keypoints",
    "fit_sequence",
    "fit_subject",
    "initial_configuration",
    "initial_pose_from_trc",
]
