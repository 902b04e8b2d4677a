"""Where a 2-D detector's keypoints lie on the subject: landmark offsets, placed at the start.

A detector's keypoints are not the body's joint centres. MediaPipe's "Head" is the midpoint of
the ears where the body's Head is the head's centre, 5-6 cm lower and further back on the real
Pose2Sim take; its shoulders and hips are skin landmarks, above and outside the joints. Fitting
joint centres to them pulls the body by those offsets in every frame. Each detector keypoint is
therefore a *landmark*: a fixed offset in its keypoint's frame (``Body.landmark_offsets``, kept
in the URDF as ``<tracker:landmark xyz/>``, so the result's body.urdf carries it), which the
keypoint term fits instead of the joint centre.

``place_landmarks`` places them the way OpenSim places a marker set on a scaled model: it
alternates (1) fitting each start frame's pose to its triangulated keypoints moved back by the
current offsets (IK, warm-started from the previous frame), and (2) setting each offset to the
median, over the frames, of the triangulated keypoint in its keypoint's frame. An offset needs
``MIN_FRAMES`` frames and is bounded by ``MAX_OFFSET_M``: a landmark that seems farther than
that from its joint is a detection problem, not anatomy.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from tracker.body.body import Body
from tracker.body.keypoint_names import DETECTOR_NAMES

#: The largest offset a landmark gets from its joint centre, metres (the ear midpoint to the
#: head's centre, the skin over a hip or a shoulder to its joint: 3-7 cm on adults).
MAX_OFFSET_M = 0.08
#: Frames in which a keypoint must be triangulated for its offset to be placed.
MIN_FRAMES = 3


def place_landmarks(
    body: Body,
    targets: Sequence[Mapping[str, np.ndarray]],
    q_first: np.ndarray,
    rounds: int = 3,
) -> tuple[Body, list[np.ndarray]]:
    """Landmark offsets of the detector's keypoints on ``body``, from triangulated start frames.

    Args:
        body: the (scaled) body; its landmark offsets are ignored (placed anew).
        targets: per start frame, keypoint name -> (3,) triangulated position, metres, world
            (``autostart.body_targets``: "Hip" is the hips' midpoint).
        q_first: (nq,) the first frame's fitted configuration (the warm start).
        rounds: IK / offset alternations.

    Returns:
        The body with its landmarks placed (``Body.with_landmarks``), and each start frame's
        configuration fitted to the landmarks.
    """
    names = [n for n in DETECTOR_NAMES if n in body.keypoint_names]
    frame_ids = {n: body.frame_id(n) for n in names}
    offsets = {n: np.zeros(3) for n in names}
    qs: list[np.ndarray] | None = None
    for _ in range(max(1, int(rounds))):
        qs = fit_frames(body, targets, q_first, offsets, qs)
        local: dict[str, list[np.ndarray]] = {n: [] for n in names}
        for q, points in zip(qs, targets, strict=True):
            body.keypoints(q)  # frame placements at q
            for n in names:
                if n in points and np.isfinite(points[n]).all():
                    M = body.data.oMf[frame_ids[n]]
                    local[n].append(M.rotation.T @ (np.asarray(points[n], float) - M.translation))
        for n, values in local.items():
            if len(values) < MIN_FRAMES:
                offsets[n] = np.zeros(3)
                continue
            o = np.median(np.array(values), axis=0)
            norm = float(np.linalg.norm(o))
            offsets[n] = o if norm <= MAX_OFFSET_M else o * (MAX_OFFSET_M / norm)
    placed = body.with_landmarks(offsets)
    return placed, [np.asarray(q) for q in qs]


def fit_frames(
    body: Body,
    targets: Sequence[Mapping[str, np.ndarray]],
    q_first: np.ndarray,
    offsets: Mapping[str, np.ndarray] | None = None,
    qs: Sequence[np.ndarray] | None = None,
) -> list[np.ndarray]:
    """Each frame's configuration fitted to its triangulated keypoints (IK without outliers),
    warm-started from ``qs`` when given, else from the frame before (``q_first`` for the first);
    with ``offsets`` (keypoint name -> (3,) metres in its frame), to the landmarks they place."""
    from tracker.ik import fit_keypoints

    offsets = dict(offsets or {})
    frame_ids = {n: body.frame_id(n) for n in offsets}
    out: list[np.ndarray] = []
    q_prev = np.asarray(q_first, float)
    for f, points in enumerate(targets):
        start = qs[f] if qs is not None else q_prev
        moved = _moved_targets(body, start, points, offsets, frame_ids) if offsets else dict(points)
        q_prev = _fit_robust(body, moved, start, fit_keypoints)
        out.append(q_prev)
    return out


def _moved_targets(body: Body, q: np.ndarray, points: Mapping[str, np.ndarray], offsets, frame_ids) -> dict:
    """The joint-centre targets the landmarks imply at (about) q: each triangulated keypoint
    moved back by its offset, turned by its frame's rotation at q; "Hip" as the moved hips'
    midpoint."""
    body.keypoints(q)
    out = {}
    for n, p in points.items():
        p = np.asarray(p, float)
        if n in offsets:
            p = p - body.data.oMf[frame_ids[n]].rotation @ offsets[n]
        out[n] = p
    if "Hip" in out and "RHip" in out and "LHip" in out:
        out["Hip"] = 0.5 * (out["RHip"] + out["LHip"])
    return out


def _fit_robust(body: Body, targets: dict, q0: np.ndarray, fit_keypoints) -> np.ndarray:
    """IK from q0, refitted once without the targets farther than 3 median residuals (and
    5 cm) from the fit (a wrong detection must not twist a limb)."""
    result = fit_keypoints(body, targets, q0, warn=False)
    fitted = dict(zip(body.keypoint_names, body.keypoints(result.q), strict=True))
    res = {n: float(np.linalg.norm(fitted[n] - p)) for n, p in targets.items() if n in fitted}
    if not res:
        return result.q
    limit = max(0.05, 3.0 * float(np.median(list(res.values()))))
    drop = {n for n, r in res.items() if r > limit}
    if drop:
        weights = {n: 0.0 if n in drop else 1.0 for n in targets}
        result = fit_keypoints(body, targets, result.q, weights=weights, warn=False)
    return result.q
