"""Image-side tests of a fit that the chamfer cost cannot make: who sees a point, and how much
of the silhouettes' outline the model leaves unexplained.

``capture_counts`` backs the tracker's "outside_volume" flag, ``unexplained_fraction`` its
"unexplained" flag (the reverse chamfer test). The silhouette *area* test and the lost-limb
search are in ``tracker.fit.limbs``.
"""

from __future__ import annotations

import cv2
import numpy as np

from tracker.body.body import Body
from tracker.body.keypoint_names import DETECTOR_NAMES
from tracker.camera.camera import MIN_DEPTH
from tracker.camera.rig import Rig
from tracker.contours.extremal import extremal_contours
from tracker.evidence.chamfer import boundary_pixels
from tracker.fit.keypoint_term import KeypointTerm


def capture_counts(rig: Rig, points_world: np.ndarray) -> np.ndarray:
    """(K,) number of cameras that see each point: in front of the camera and in its image.

    Args:
        rig: the cameras.
        points_world: (K, 3) metres.
    """
    counts = np.zeros(len(points_world), int)
    for cam in rig.cameras:
        xc = cam.to_camera(points_world)  # once for both tests (``project`` and ``in_front``)
        px = cam.project_camera(xc)
        w, h = cam.size
        inside = (px[:, 0] >= 0) & (px[:, 1] >= 0) & (px[:, 0] <= w - 1) & (px[:, 1] <= h - 1)
        counts += (xc[:, 2] > MIN_DEPTH) & inside
    return counts


def unexplained_fraction(body: Body, rig: Rig, q: np.ndarray, evidence: list, distance_px: float) -> float:
    """Fraction of the silhouettes' boundary pixels farther than ``distance_px`` from every
    contour generator of the body at q (the views with evidence pooled, the worst one left out
    when there are three or more; 0 without evidence).

    The reverse of the chamfer cost: the cost measures model to image, this image to model.
    The generators are drawn as full segments (occluded ones too: they lie inside the
    silhouette, where no boundary pixel is); the end caps are not drawn, which leaves ~3-6% of
    the boundary (hands, feet, head) unexplained at the true pose.

    Args:
        body: the body.
        rig: the cameras, in the order of ``evidence``.
        q: (nq,) configuration.
        evidence: per camera an Evidence, or None / an empty one (skipped).
        distance_px: pixels.
    """
    con = extremal_contours(body, q, rig, samples_per_line=2, sliding=False, visibility=False)
    # two samples per line at 1/4 and 3/4: the segment's ends are 1/2 a step beyond each
    seg = con.points.reshape(-1, 2, 2)
    ends = np.stack([1.5 * seg[:, 0] - 0.5 * seg[:, 1], 1.5 * seg[:, 1] - 0.5 * seg[:, 0]], axis=1)
    cam_of = con.camera[::2]
    counts = []  # (unexplained, boundary pixels) per view
    # the generators drawn ``2 distance_px`` wide cover the pixels within about ``distance_px``
    # of them: no distance transform needed (the fractions agree with an exact distance
    # transform to < 0.01 on the synthetic takes, 4x faster)
    width = max(1, int(round(2 * distance_px)))
    for j, ev in enumerate(evidence):
        if ev is None or ev.empty:
            continue
        cached = getattr(ev, "boundary", None)  # an Evidence computes it once
        boundary, n_boundary = cached if cached is not None else boundary_pixels(ev.silhouette)
        if not n_boundary:
            continue
        canvas = np.zeros(ev.silhouette.shape, np.uint8)
        lines = np.round(ends[cam_of == j] - [ev.roi.x0, ev.roi.y0]).astype(np.int32)
        cv2.polylines(canvas, list(lines), False, 255, width)
        counts.append((int(cv2.countNonZero(cv2.subtract(boundary, canvas))), n_boundary))
    if len(counts) >= 3:  # without the worst view: one garbage silhouette (noise) is not a lost limb
        counts.remove(max(counts, key=lambda c: c[0] / c[1]))
    total = sum(c[1] for c in counts)
    return sum(c[0] for c in counts) / total if total else 0.0


def keypoints_far(term: KeypointTerm, q: np.ndarray, per_camera: list, factor: float) -> bool:
    """True when a detected wrist or ankle (confidence >= 0.5) lies farther than ``factor``
    keypoint-term scales from the model's, in two views or more: a limb the fit has lost, which
    re-seeds the lost-limb search. False without detections or with ``factor`` <= 0.

    Args:
        term: the fit's keypoint term (its body, rig and scale in pixels).
        q: (nq,) the fitted configuration.
        per_camera: per camera of the rig, an Evidence (with ``keypoints``) or None.
        factor: the distance threshold in units of ``term.scale``.
    """
    if factor <= 0:
        return False
    body, rig = term.body, term.rig
    views = term.choose_labels(q, per_camera)
    if len(views) < 2:
        return False
    names = [n for n in ("RWrist", "LWrist", "RAnkle", "LAnkle") if n in body.keypoint_names]
    X = body.landmarks(q)[[body.keypoint_names.index(n) for n in names]]
    det = [DETECTOR_NAMES.index(n) for n in names]
    far = np.zeros(len(names), int)
    for j, kp in views:
        cam = rig[j]
        ok = (kp.confidence[det] >= 0.5) & cam.in_front(X)
        if ok.any():
            d = np.linalg.norm(cam.project(X[ok]) - kp.pixels[det][ok], axis=1)
            far[np.flatnonzero(ok)] += d > factor * term.scale
    return bool((far >= 2).any())
