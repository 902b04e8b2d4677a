"""The start pose of a track: the body scaled to the subject and fitted to one TRC frame."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from tracker.body import Body
from tracker.errors import FormatError, TrackingError
from tracker.ik.keypoints import fit_keypoints
from tracker.ik.subject import fit_subject
from tracker.io.trc import read_trc


def initial_pose_from_trc(
    body: Body, trc_path: Path, scale: bool = True, frame: int = 0
) -> tuple[Body, np.ndarray]:
    """Body (scaled to the subject when ``scale``) and its q fitted to one TRC frame.

    Every body keypoint must be a marker of the file (a missing column is a wrong marker set:
    the error names the missing ones); markers that are not body keypoints are ignored. A
    keypoint without a position (NaN, a blank cell) at ``frame`` is an occlusion: a warning
    names it and the frame, and the pose is fitted without it, as long as the pelvis (RHip,
    LHip) and at least 3 keypoints remain. Scaling uses every frame, each without its NaNs.

    Raises:
        TrackingError: missing markers, a frame out of range, too few keypoints at ``frame``.
        FormatError: an infinite coordinate (names marker and frame), or a malformed file.
    """
    trc = read_trc(trc_path)
    if not 0 <= frame < trc.points.shape[0]:
        raise TrackingError(f"{trc_path}: has {trc.points.shape[0]} frames, frame {frame} asked")
    missing = [n for n in body.keypoint_names if n not in trc.names]
    if missing:
        raise TrackingError(
            f"{trc_path}: lacks required marker(s) {', '.join(missing)} "
            f"(the body's keypoints are {', '.join(body.keypoint_names)})"
        )
    infinite = np.argwhere(np.isinf(trc.points))
    if len(infinite):
        f, k, _ = infinite[0]
        raise FormatError(
            f"{trc_path}: frame {f} (Frame# {trc.frame_numbers[f]}): marker {trc.names[k]!r} has an "
            "infinite coordinate (leave the cells blank for a missing marker)"
        )
    points = trc.frame(frame)
    targets = {n: points[n] for n in body.keypoint_names}
    absent = [n for n, p in targets.items() if not np.all(np.isfinite(p))]
    if absent:
        warnings.warn(
            f"{trc_path}: frame {frame} (Frame# {trc.frame_numbers[frame]}): no position for "
            f"{', '.join(absent)}; the initial pose is fitted without them",
            stacklevel=2,
        )
    try:
        if scale:
            body = fit_subject(body, trc)
        result = fit_keypoints(body, targets, warn=False)
    except TrackingError as exc:
        raise TrackingError(f"{trc_path}: frame {frame}: {exc}") from None
    return body, result.q
