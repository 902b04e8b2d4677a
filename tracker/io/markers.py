"""The marker set of the exported marker files (``tracker export --format trc|c3d``).

The body's keypoints (``body.keypoint_names``, OpenPose / Pose2Sim names), with one definition
changed to Pose2Sim's: its Halpe26 marker set puts **Head** at the top of the head (22.9 cm
above Neck on its generic model), where our keypoint Head is the head centre. The exported Head
is the top of the body's head cone (its far end on the cone axis), so a marker file goes
through Pose2Sim's OpenSim scaling and inverse kinematics with ``Markers_Halpe26.xml`` as it is.
keypoints.trc of a result folder keeps the body's own keypoints.
"""

from __future__ import annotations

import numpy as np

from tracker.body.body import Body
from tracker.errors import ModelError

#: The part whose cone end is the top of the head.
HEAD_PART = "head"


def top_of_head(body: Body, qs: np.ndarray) -> np.ndarray:
    """(F, 3) the far end of the head cone on its axis, world frame, metres."""
    index = [i for i, c in enumerate(body.cones) if c.name == HEAD_PART]
    if not index:
        raise ModelError(f"{body.description.source}: no {HEAD_PART!r} part for the Head marker")
    z2 = body.cones[index[0]].shape.z2
    out = np.empty((len(qs), 3))
    for f, q in enumerate(qs):
        R, t = body.cone_poses(q)
        out[f] = R[index[0]] @ [0.0, 0.0, z2] + t[index[0]]
    return out


def export_markers(body: Body, qs: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    """Marker names and positions (F, K, 3), world Z-up, metres, of configurations q (F, nq):
    the body's keypoints, Head at the top of the head (Pose2Sim's definition)."""
    qs = np.atleast_2d(np.asarray(qs, float))
    points = np.stack([body.keypoints(q) for q in qs])
    names = tuple(body.keypoint_names)
    if "Head" in names:
        points[:, names.index("Head")] = top_of_head(body, qs)
    return names, points
