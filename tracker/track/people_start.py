"""Finding the people of a frame without a start file: every view's people detected
(``Segmenter.detect_people``), associated across views and triangulated
(``tracker.camera.people.triangulate_people``), each given a body and a first pose as the
single-person automatic start does (``tracker.track.autostart``: ``detector_segments``,
``robust_fit``), and matched against the people already known by the 3-D position of the pelvis.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from tracker.body.body import Body
from tracker.camera.people import triangulate_people
from tracker.camera.rig import Rig
from tracker.camera.triangulation import Candidate
from tracker.evidence.segmenter import Segmenter
from tracker.track.autostart import body_targets, detector_segments, robust_fit


@dataclass(frozen=True)
class FoundPerson:
    """One person triangulated in one frame.

    Attributes:
        targets: body keypoint name -> (3,) world metres (``body_targets``; "Hip" included).
        cameras: the views that agree on the person.
        error_px: median over those views of their median reprojection error, pixels.
    """

    targets: dict[str, np.ndarray]
    cameras: tuple[str, ...]
    error_px: float

    @property
    def pelvis(self) -> np.ndarray:
        """(3,) the triangulated Hip (the hips' midpoint), world metres."""
        return self.targets["Hip"]


def find_people(
    rig: Rig,
    images: Mapping[str, np.ndarray],
    segmenter: Segmenter,
    body: Body,
    max_people: int,
    detections: Mapping[str, Sequence] | None = None,
) -> list[FoundPerson]:
    """The people ``max_people`` at most, that two views or more agree on in one frame, with a
    pelvis (both hips triangulated); first the one nearest where the cameras aim.

    Args:
        rig: the cameras (``images``' resolution).
        images: camera name -> (H, W, 3) BGR uint8 image (a camera left out: not looked at).
        segmenter: the person detector.
        body: the body whose keypoint names the targets take.
        max_people: detections per view and people at most.
        detections: camera name -> the frame's ``PersonDetection`` list, when already made
            (then ``images`` and ``segmenter`` are not used).
    """
    if detections is None:
        detections = {n: segmenter.detect_people(images[n], max_people) for n in rig.names if n in images}
    candidates = {
        n: [Candidate(p.keypoints, p.confidence) for p in detections[n]] for n in rig.names if n in detections
    }
    found = []
    for person in triangulate_people(rig, candidates, max_people=max_people):
        targets = body_targets(body, person.triangulated)
        if "Hip" not in targets:
            continue
        errors = list(person.triangulated.errors_px.values())
        found.append(FoundPerson(targets, person.cameras, float(np.median(errors)) if errors else 0.0))
    return found


def body_and_pose(body: Body, person: FoundPerson, scaled: Body | None = None) -> tuple[Body, np.ndarray]:
    """The person's body (``body`` scaled to its triangulated segments, or ``scaled`` as given:
    a person seen before keeps its body) and its configuration fitted to the targets (nq,)."""
    own = scaled if scaled is not None else body.scaled(segments=detector_segments(body, [person.targets]))
    return own, robust_fit(own, person.targets).q


def nearest(pelvis: np.ndarray, known: Sequence[np.ndarray], within_m: float) -> int | None:
    """Index of the point of ``known`` (each (3,) metres) nearest ``pelvis``, if within
    ``within_m`` metres; else None."""
    if not known:
        return None
    d = [float(np.linalg.norm(np.asarray(k) - pelvis)) for k in known]
    k = int(np.argmin(d))
    return k if d[k] <= within_m else None
