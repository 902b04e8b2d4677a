"""The first pose without a TRC: detect 2-D keypoints, triangulate them robustly, fit the body.

On the first frame every view's people are detected (``Segmenter.detect_people``), on the
next ones only the subject, near where he was (``follow_subject``); the subject is
triangulated across views with left/right swaps and other people rejected
(``tracker.camera.triangulation``), and the body is scaled to the triangulated keypoints of all these
frames (``detector_segments``: medians, bounded) and fitted to the first one (``robust_fit``).

The detector's keypoints map onto the body's by name; the body's "Hip" is the midpoint of RHip
and LHip, and its "Neck" (the base of the head), which no detector gives, is left out (the
trunk keeps the default body's proportion to the legs).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np

from tracker.body.body import Body, segment_lengths_of
from tracker.body.keypoint_names import DETECTOR_NAMES
from tracker.camera.rig import Rig
from tracker.camera.triangulation import Candidate, TriangulatedPerson, triangulate_person
from tracker.errors import TrackingError
from tracker.evidence.segmenter import Segmenter
from tracker.track.landmarks import fit_frames, place_landmarks


@dataclass(frozen=True)
class AutoStart:
    """The automatic start.

    Attributes:
        body: the body scaled to the subject.
        q: (nq,) the first frame's configuration.
        people: the triangulation of each frame used (the first one is frame 0).
        frames: the frame indices used.
        residual_m: mean distance between the fitted and the triangulated keypoints at frame 0.
        qs: (len(frames), nq) each used frame's configuration fitted to its triangulation
            (to the landmarks, when placed).
    """

    body: Body
    q: np.ndarray
    people: tuple[TriangulatedPerson, ...]
    frames: tuple[int, ...]
    residual_m: float
    qs: np.ndarray | None = None


def body_targets(body: Body, person: TriangulatedPerson) -> dict[str, np.ndarray]:
    """The body keypoints a triangulated person gives (NaN-free), "Hip" as the hips' midpoint."""
    points = person.as_dict()
    out = {n: p for n, p in points.items() if n in body.keypoint_names and np.isfinite(p).all()}
    if "Hip" in body.keypoint_names and "RHip" in out and "LHip" in out:
        out["Hip"] = 0.5 * (out["RHip"] + out["LHip"])
    return out


#: Segments a 2-D detector's keypoints measure (its hips and shoulders are skin landmarks,
#: not joint centres, so the widths are not measured).
DETECTOR_SEGMENTS = ("thigh", "shank", "upper_arm", "forearm", "foot")
#: A segment's scale may differ from the median scale by this factor at most, and the median
#: scale from the default body's by ``HEIGHT_RANGE`` (1.4 m to 2.1 m for the 1.75 m default).
SEGMENT_SPREAD = 1.2
HEIGHT_RANGE = (0.8, 1.2)


def detector_segments(body: Body, frames: Sequence[Mapping[str, np.ndarray]]) -> dict[str, float]:
    """Segment lengths (metres) for ``Body.scaled`` from detected keypoints, made robust.

    Per segment, the median over frames and both sides (``DETECTOR_SEGMENTS``); each
    segment's ratio to the default body's is clipped to ``SEGMENT_SPREAD`` of the median
    ratio, which is clipped to ``HEIGHT_RANGE``: a detector's elbow on the torso in a few
    frames must not double an arm. The trunk and the head (no detector gives the neck base)
    and the widths take the median ratio.
    """
    default = body.segment_lengths()
    samples: dict[str, list[float]] = {}
    for points in frames:
        for key, value in segment_lengths_of(dict(points)).items():
            base = key[:-2] if key[-2:] in ("_l", "_r") else key
            if base in DETECTOR_SEGMENTS:
                samples.setdefault(base, []).append(value / default[key])
    ratios = {k: float(np.median(v)) for k, v in samples.items()}
    if not ratios:
        return {}
    overall = float(np.clip(np.median(list(ratios.values())), *HEIGHT_RANGE))
    out = {}
    for key, length in default.items():
        base = key[:-2] if key[-2:] in ("_l", "_r") else key
        r = ratios.get(base, overall)
        out[key] = length * float(np.clip(r, overall / SEGMENT_SPREAD, overall * SEGMENT_SPREAD))
    return out


def robust_fit(body: Body, targets: Mapping[str, np.ndarray], rounds: int = 2):
    """IK on the targets, refitted without those farther than 3 median residuals (and 5 cm)
    from the fit: one wrong detection must not twist a limb."""
    from tracker.ik import fit_keypoints

    weights = {n: 1.0 for n in targets}
    result = fit_keypoints(body, targets, warn=False)
    for _ in range(rounds):
        fitted = dict(zip(body.keypoint_names, body.keypoints(result.q), strict=True))
        res = {n: float(np.linalg.norm(fitted[n] - p)) for n, p in targets.items() if n in fitted}
        limit = max(0.05, 3.0 * float(np.median(list(res.values()))))
        drop = {n for n, r in res.items() if r > limit}
        if not drop or all(weights[n] == 0 for n in drop):
            break
        weights.update({n: 0.0 for n in drop})
        result = fit_keypoints(body, targets, weights=weights, warn=False)
    return result


def detect_subject(
    rig: Rig,
    images: Mapping[str, np.ndarray],
    segmenter: Segmenter,
    max_people: int = 3,
    near: np.ndarray | None = None,
    pool: Executor | None = None,
):
    """The subject of one frame triangulated from every view's detected people: the person
    nearest ``near`` (world point, metres) when given, else nearest where the cameras aim
    (``triangulate_person``). ``pool``: threads over the views (with a ``ModelPool``)."""
    names = [n for n in rig.names if images.get(n) is not None]

    def people(name):
        return [
            Candidate(p.keypoints, p.confidence) for p in segmenter.detect_people(images[name], max_people)
        ]

    candidates = dict(zip(names, (pool.map if pool else map)(people, names), strict=True))
    return triangulate_person(rig, candidates, near=near)


def follow_subject(
    rig: Rig,
    images: Mapping[str, np.ndarray],
    segmenter: Segmenter,
    previous: TriangulatedPerson,
    trackers: Mapping[str, Segmenter] | None = None,
    pool: Executor | None = None,
) -> TriangulatedPerson:
    """The subject of a later frame: one detection per view, on a crop around where the
    previous frame's triangulated subject projects (a quarter of the cost of searching the
    whole image for everyone), triangulated near the previous pelvis; the full search when
    that fails. ``trackers``: per camera, a video-mode model to detect with (the frames in
    order), ``segmenter`` where it finds nobody; ``pool``: threads over the views."""
    from tracker.evidence.roi import Roi

    points = previous.points[np.isfinite(previous.points).all(1)]
    hip = previous.points[[DETECTOR_NAMES.index("RHip"), DETECTOR_NAMES.index("LHip")]].mean(0)

    def one(cam):
        image = images.get(cam.name)
        front = cam.in_front(points)
        if image is None or front.sum() < 4:
            return None
        p = cam.project(points[front])
        (x0, y0), (x1, y1) = p.min(0), p.max(0)
        half = 0.7 * max(x1 - x0, y1 - y0)
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        roi = Roi.from_bbox((cx - half, cy - half, cx + half, cy + half), 0.0, cam.size)
        det = None
        if roi.width >= 16 and roi.height >= 16:
            model = (trackers or {}).get(cam.name)
            det = model.detect(image, roi) if model is not None else None
            det = det if det is not None else segmenter.detect(image, roi)
        return None if det is None else [Candidate(det.keypoints, det.confidence)]

    found = (pool.map if pool else map)(one, rig.cameras)
    candidates = {cam.name: c for cam, c in zip(rig.cameras, found, strict=True) if c is not None}
    try:
        return triangulate_person(rig, candidates, near=hip if np.isfinite(hip).all() else None)
    except TrackingError:
        return detect_subject(rig, images, segmenter, near=hip if np.isfinite(hip).all() else None, pool=pool)


def auto_start(
    body: Body,
    rig: Rig,
    frames: Iterable[tuple[int, Mapping[str, np.ndarray]]],
    segmenter: Segmenter,
    scale: bool = True,
    near: np.ndarray | None = None,
    landmarks: bool = False,
    trackers: Mapping[str, Segmenter] | None = None,
    pool: Executor | None = None,
) -> AutoStart:
    """Body scaled to the subject (``detector_segments``) and its pose at the first of
    ``frames`` (``robust_fit``).

    Args:
        body: the body to scale.
        rig: the cameras, at the resolution of the images.
        frames: (frame index, images per camera name) of the first frames, in order (read
            once: it may be a generator that decodes them); the pose is the first one's, the
            scaling uses all of them.
        segmenter: the 2-D detector.
        scale: scale the body's segments to the subject.
        near: (3,) world point, metres: the subject is the person whose pelvis is nearest it in
            the first frame (``--subject-near``); None: the person nearest where the cameras aim.
        landmarks: place the detector's landmarks on the body (``tracker.track.landmarks``) from
            all the start frames, and fit the first pose to them.
        trackers: per camera, a video-mode model for the frames after the first
            (``follow_subject``).
        pool: threads over the views (``segmenter`` then a ``ModelPool``); the result does
            not depend on it.

    Raises:
        TrackingError: when no two views agree on one person in the first frame (naming the
            views and saying how to give the start with --init), or the fit fails.
    """
    people, used = [], []
    for index, images in frames:
        try:
            person = (
                follow_subject(rig, images, segmenter, people[-1], trackers, pool)
                if people
                else detect_subject(rig, images, segmenter, near=near, pool=pool)
            )
        except TrackingError as exc:
            if not people:
                raise TrackingError(f"automatic start, frame {index}: {exc}") from None
            continue
        people.append(person)
        used.append(index)
    if not people:
        raise TrackingError("automatic start: no frame to start from")
    targets = [body_targets(body, p) for p in people]
    missing = [n for n in ("RHip", "LHip") if n not in targets[0]]
    if missing:
        raise TrackingError(
            f"automatic start, frame {used[0]}: the views agree on no {' or '.join(missing)}; "
            "give the first pose with --init (a TRC) or --init-q (a q.csv)"
        )
    try:
        if scale:
            body = body.scaled(segments=detector_segments(body, targets))
        q = robust_fit(body, targets[0]).q
        if landmarks:
            body, qs = place_landmarks(body, targets, q)
        else:
            qs = [q, *fit_frames(body, targets[1:], q)]
        q = qs[0]
    except TrackingError as exc:
        raise TrackingError(f"automatic start, frame {used[0]}: {exc}") from None
    fitted = dict(zip(body.keypoint_names, body.landmarks(q), strict=True))
    dist = [np.linalg.norm(fitted[n] - p) for n, p in targets[0].items()]
    return AutoStart(body, q, tuple(people), tuple(used), float(np.mean(dist)), np.array(qs))
