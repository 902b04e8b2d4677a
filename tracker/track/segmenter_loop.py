"""What the frame loop does differently on a learned segmenter's silhouettes (real video):
relaxed failure checks, and the predicted keypoints that are the segmenter's check that the
person it found is the subject. Shared by the run (``tracker.pipeline.track_take``) and the calibration's short
track (``tracker.pipeline.calibrate_take``), so that both track alike.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from tracker.camera.rig import Rig
from tracker.track.tracker import Tracker, TrackerOptions

#: With a segmenter's masks the model's outline never matches the image's as closely as a
#: rendered or subtracted silhouette (hair, clothes, shoes, a body shape that is not the
#: default's): measured on the Pose2Sim demo's real take, the silhouette disagreement of a
#: right fit is 0.10-0.12 and the unexplained fraction 0.10-0.20 (docs/results.md). These
#: thresholds replace the synthetic ones there; the detected keypoints trigger the limb search.
SEGMENTER_LIMB_TRIGGER = 0.35
SEGMENTER_UNEXPLAINED_MAX = 0.30


def tracker_options_for(options: TrackerOptions, source: str) -> TrackerOptions:
    """The frame loop's settings for a silhouette source (relaxed checks for the segmenter)."""
    if source != "segmenter":
        return options
    limbs = options.limbs and replace(
        options.limbs, trigger=max(options.limbs.trigger, SEGMENTER_LIMB_TRIGGER)
    )
    return replace(
        options, limbs=limbs, unexplained_max=max(options.unexplained_max, SEGMENTER_UNEXPLAINED_MAX)
    )


def predicted_keypoints(tracker: Tracker, rig: Rig, q: np.ndarray) -> dict[str, np.ndarray]:
    """Per camera, the keypoints at the predicted q in DETECTOR_NAMES order (NaN where the body
    has none or the camera is behind them): the segmenter's check that it found the subject."""
    from tracker.body.keypoint_names import DETECTOR_NAMES

    body = tracker.body
    names = body.keypoint_names
    have = np.array([d for d, name in enumerate(DETECTOR_NAMES) if name in names], int)
    X = body.landmarks(q)[[names.index(DETECTOR_NAMES[d]) for d in have]]
    out = {}
    for cam in rig.cameras:
        pix = np.full((len(DETECTOR_NAMES), 2), np.nan)
        front = cam.in_front(X)
        if front.any():
            pix[have[front]] = cam.project(X[front])
        out[cam.name] = pix
    return out


def segmenter_models(options, cameras) -> tuple[list, dict | None]:
    """The segmenter path's models (``RunOptions``): ``options.workers`` in image mode, and
    with ``options.segmenter_video`` one per camera in video mode (``SegmenterEvidence``).
    One set serves a whole run: the automatic start, the calibration's short track, the loop."""
    from tracker.evidence.segmenter import MediaPipeSegmenter  # noqa: PLC0415 - optional extra "video"

    models = [MediaPipeSegmenter() for _ in range(max(1, options.workers))]
    trackers = {n: MediaPipeSegmenter(video=True) for n in cameras} if options.segmenter_video else None
    return models, trackers


def close_segmenter_models(segmenters) -> None:
    """Close ``segmenter_models``' models (their owner does, once the run is over)."""
    if segmenters is None:
        return
    models, trackers = segmenters
    for model in [*(models or ()), *(trackers or {}).values()]:
        model.close()
