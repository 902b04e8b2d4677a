"""Each view's detected people given to the tracked people: the 2-D keypoints of the keypoint
term (``tracker.fit.keypoint_term``), one detection per person and view at most.

Per view, the cost of giving detection d to person p is the median pixel distance between d's
confident keypoints and p's keypoints at its predicted pose, left and right as detected or
exchanged (the detector mixes them up; the keypoint term chooses the labels itself); the
assignment minimises the summed cost (``scipy.optimize.linear_sum_assignment``), and a pair
farther than ``max_px`` is no pair.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from tracker.body.keypoint_names import SWAP
from tracker.evidence.keypoints2d import Keypoints2D

#: A detected keypoint counts in the matching from this confidence.
MIN_CONFIDENCE = 0.5
#: A detection needs this many confident keypoints to be matched.
MIN_KEYPOINTS = 4


def _distance(predicted: np.ndarray, keypoints: np.ndarray, confidence: np.ndarray) -> float:
    """Median pixel distance over the confident keypoints with a prediction; inf without
    ``MIN_KEYPOINTS`` of them."""
    use = (confidence >= MIN_CONFIDENCE) & np.all(np.isfinite(predicted), axis=1)
    if np.count_nonzero(use) < MIN_KEYPOINTS:
        return np.inf
    return float(np.median(np.linalg.norm(keypoints[use] - predicted[use], axis=1)))


def assign_keypoints(
    predicted: Sequence[Mapping[str, np.ndarray]],
    detections: Mapping[str, Sequence],
    max_px: float,
) -> list[dict[str, Keypoints2D]]:
    """Per person, camera name -> the keypoints of the detection given to it.

    Args:
        predicted: per person, camera name -> (K, 2) pixels of its keypoints at the predicted
            pose, DETECTOR_NAMES order (NaN where none: ``predicted_keypoints``).
        detections: camera name -> that view's ``PersonDetection`` list (keypoints, confidence).
        max_px: a detection farther than this from a person (median keypoint distance, pixels)
            is not that person's.
    """
    out: list[dict[str, Keypoints2D]] = [{} for _ in predicted]
    for name, dets in detections.items():
        if not dets or not predicted:
            continue
        cost = np.full((len(predicted), len(dets)), np.inf)
        for p, pred in enumerate(predicted):
            if name not in pred:
                continue
            for d, det in enumerate(dets):
                swapped = _distance(pred[name], det.keypoints[SWAP], det.confidence[SWAP])
                cost[p, d] = min(_distance(pred[name], det.keypoints, det.confidence), swapped)
        finite = np.where(np.isfinite(cost), cost, 1e9)
        for p, d in zip(*linear_sum_assignment(finite), strict=True):
            if cost[p, d] <= max_px:
                out[p][name] = Keypoints2D(
                    np.asarray(dets[d].keypoints, float), np.asarray(dets[d].confidence, float)
                )
    return out
