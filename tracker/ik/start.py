"""The start pose of a track: the body scaled to the subject and fitted to one TRC frame."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from tracker.body.body import Body, segment_lengths_of
from tracker.errors import FormatError, TrackingError
from tracker.ik.keypoints import fit_keypoints
from tracker.ik.solver import MIN_KEYPOINTS
from tracker.ik.subject import fit_subject, ik_reason
from tracker.io.trc import Trc, read_trc

#: The pelvis keypoints a TRC must have: they place the pelvis of the cold start.
PELVIS_MARKERS = ("RHip", "LHip")
#: A TRC with fewer of the body's keypoints (after deriving) cannot start a track.
MIN_TRC_KEYPOINTS = 6
#: Keypoints derived when a TRC lacks them: name -> the two markers it is the midpoint of
#: (Pose2Sim's older output has no Hip; the shipped body's Hip is the RHip-LHip midpoint).
DERIVED_MARKERS = {"Hip": ("RHip", "LHip")}


def initial_pose_from_trc(
    body: Body, trc_path: Path, scale: bool = True, frame: int = 0, up: str = "auto",
    skip_sparse_frames: bool = False,
) -> tuple[Body, np.ndarray]:  # fmt: skip
    """Body (scaled to the subject when ``scale``) and its q fitted to one TRC frame.

    ``up``: the file's vertical axis (``read_trc``): "auto" tells it from the markers (a Y-up
    TRC, as ``tracker export --format trc`` and Pose2Sim write, is converted; a warning when
    they cannot tell, then Z-up), "z" or "y" forces it (``tracker track --init-up``).

    The file may lack some of the body's keypoints. Those of :data:`DERIVED_MARKERS` are
    derived (Hip, the midpoint of RHip and LHip, silently); the others still missing are left
    out of the fit and of the scaling (their segments keep the model's lengths), named in one
    warning. Markers that are not body keypoints are ignored. A keypoint without a position
    (NaN, a blank cell) at ``frame`` is an occlusion: a warning names it and the frame, and
    the pose is fitted without it, as long as the pelvis (RHip, LHip) and at least 3
    keypoints remain. Scaling uses every frame, each without its NaNs; a frame with fewer
    keypoints than a fit needs is an error, or with ``skip_sparse_frames`` left out of the
    scaling (a person of a several-people take, outside the views in those frames).

    Raises:
        TrackingError: the file lacks RHip or LHip, or has fewer than
            :data:`MIN_TRC_KEYPOINTS` of the body's keypoints (names the missing ones); a
            frame out of range; too few keypoints at ``frame``.
        FormatError: an infinite coordinate (names marker and frame), or a malformed file.
    """
    trc = read_trc(trc_path, up=up, flag="--init-up")
    if not 0 <= frame < trc.points.shape[0]:
        raise TrackingError(f"{trc_path}: has {trc.points.shape[0]} frames, frame {frame} asked")
    infinite = np.argwhere(np.isinf(trc.points))
    if len(infinite):
        f, k, _ = infinite[0]
        raise FormatError(
            f"{trc_path}: frame {f} (Frame# {trc.frame_numbers[f]}): marker {trc.names[k]!r} has an "
            "infinite coordinate (leave the cells blank for a missing marker)"
        )
    trc = _with_derived_markers(trc, body)
    missing = [n for n in body.keypoint_names if n not in trc.names]
    present = [n for n in body.keypoint_names if n in trc.names]
    lacking = [n for n in PELVIS_MARKERS if n not in trc.names]
    if lacking or len(present) < MIN_TRC_KEYPOINTS:
        need = (
            f"the pelvis markers {' and '.join(PELVIS_MARKERS)}"
            if lacking
            else f"at least {MIN_TRC_KEYPOINTS} of the body's keypoints, it has {len(present)}"
        )
        raise TrackingError(
            f"{trc_path}: lacks required marker(s) {', '.join(lacking or missing)}: a start pose "
            f"needs {need} (the body's keypoints are {', '.join(body.keypoint_names)})"
        )
    if missing:
        unscaled = sorted(set(_segments(body.keypoint_names)) - set(_segments(present)))
        keep = f"; segment(s) {', '.join(unscaled)} keep the model's lengths" if scale and unscaled else ""
        warnings.warn(
            f"{trc_path}: no marker for the body keypoint(s) {', '.join(missing)}: the start pose "
            f"is fitted to the other {len(present)}{keep}",
            stacklevel=2,
        )
    points = trc.frame(frame)
    targets = {n: points[n] for n in present}
    absent = [n for n, p in targets.items() if not np.all(np.isfinite(p))]
    where = f"{trc_path}: frame {frame} (Frame# {trc.frame_numbers[frame]})"
    if no_pelvis := [n for n in PELVIS_MARKERS if n in absent]:
        raise TrackingError(
            f"{where}: no position for the pelvis marker(s) {', '.join(no_pelvis)}: the start pose needs "
            f"{' and '.join(PELVIS_MARKERS)} in its frame (they place the pelvis)"
        )
    if absent:
        warnings.warn(f"{where}: no position for {', '.join(absent)}; the initial pose is fitted without them",
                      stacklevel=2)  # fmt: skip
    try:
        if scale:
            finite = np.isfinite(trc.points).all(axis=2).sum(axis=1) >= MIN_KEYPOINTS
            use = None if finite.all() or not skip_sparse_frames else np.flatnonzero(finite)
            body = fit_subject(body, trc, frames=use)
    except TrackingError as exc:  # names the frame that failed
        raise TrackingError(f"{trc_path}: scaling the body to its markers: {exc}") from None
    try:
        result = fit_keypoints(body, targets, warn=False)
    except TrackingError as exc:
        raise TrackingError(f"{where}: {ik_reason(exc)}") from None
    return body, result.q


def _with_derived_markers(trc: Trc, body: Body) -> Trc:
    """The TRC with the body keypoints of DERIVED_MARKERS it lacks and can derive (NaN in the
    frames where a source marker is NaN)."""
    derived = {
        name: 0.5 * (trc.marker(a) + trc.marker(b))
        for name, (a, b) in DERIVED_MARKERS.items()
        if name in body.keypoint_names and name not in trc.names and a in trc.names and b in trc.names
    }
    if not derived:
        return trc
    points = np.concatenate([trc.points, np.stack(list(derived.values()), axis=1)], axis=1)
    return Trc(trc.names + tuple(derived), points, trc.times, trc.frame_numbers, trc.rate, trc.units)


def _segments(names) -> list[str]:
    """The segments (``tracker.body.SEGMENTS`` keys, sided) measurable from these keypoints."""
    return list(segment_lengths_of({n: np.zeros(3) for n in names}))
