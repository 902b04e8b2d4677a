"""Evidence from a learned person segmenter, run on the tracked person's region of each view.

For real video there is no empty scene to subtract. Per camera and frame, the segmenter
(``tracker.evidence.segmenter``) runs on a crop around the predicted body box (``context`` times its
size), which is faster than the whole image and keeps bystanders out of it. Its detection is
kept only when its box overlaps the predicted box (intersection over union) (a
single-person model inside a crop can still lock onto someone else standing close); its mask
is cut to the connected parts that overlap the predicted box (a second person in the crop is
dropped), and then goes through the usual pipeline (``build_evidence``) with the mask as the
silhouette. The detected keypoints ride along in ``Evidence.keypoints`` for the solver's
keypoint term.

Without a predicted box (the first frame, a lost track) the whole image is searched.
"""

from __future__ import annotations

import queue
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import cv2
import numpy as np

from tracker.body.keypoint_names import SWAP
from tracker.errors import OptionError
from tracker.evidence.builder import build_evidence
from tracker.evidence.evidence import BBox, Evidence, EvidenceOptions
from tracker.evidence.keypoints2d import Keypoints2D
from tracker.evidence.mask_segmenter import has_keypoints
from tracker.evidence.roi import Roi
from tracker.evidence.segmenter import PersonDetection, Segmenter

#: Key frames of the video-mode models (``SegmenterEvidence.trackers``): at frames 1,
#: 1 + KEY_EVERY, 1 + 2 KEY_EVERY, ... (``frame`` with that ``index``) they start afresh, so
#: that their state at a frame depends only on the calls since the last key frame. A
#: ``--resume`` at frame s replays the detections from the key frame before s
#: (``tracker.pipeline.frame_loop``: the boxes from the poses in q.csv) and goes on exactly as
#: the unbroken run. Not frame 0: its boxes come from the start pose, which only the run that
#: found it knows. 50: one more person-detector run per camera every 50 frames (10-15 ms), and
#: at most 50 frames of detections replayed on resume.
KEY_EVERY = 50


def key_frame(frame: int) -> int:
    """The last key frame at or before ``frame`` (``KEY_EVERY``); 0 for frame 0."""
    return 0 if frame < 1 else ((int(frame) - 1) // KEY_EVERY) * KEY_EVERY + 1


def box_iou(a, b) -> float:
    """Intersection over union of two boxes (x0, y0, x1, y1)."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    area = max(a[2] - a[0], 0.0) * max(a[3] - a[1], 0.0) + max(b[2] - b[0], 0.0) * max(b[3] - b[1], 0.0)
    return inter / max(area - inter, 1e-9)


def keep_overlapping(mask: np.ndarray, roi: Roi, box: BBox | None) -> np.ndarray:
    """The connected parts of a crop's mask that overlap ``box`` (image pixels); all of it
    when ``box`` is None."""
    if box is None:
        return mask
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 2:
        return mask
    x0, y0 = int(np.floor(box[0])) - roi.x0, int(np.floor(box[1])) - roi.y0
    x1, y1 = int(np.ceil(box[2])) - roi.x0, int(np.ceil(box[3])) - roi.y0
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, mask.shape[1]), min(y1, mask.shape[0])
    if x1 <= x0 or y1 <= y0:
        return mask
    inside = np.unique(labels[y0:y1, x0:x1])
    keep = np.zeros(n, bool)
    keep[inside[inside > 0]] = True
    return np.where(keep[labels], 255, 0).astype(np.uint8)


def _person_box(det: PersonDetection, min_keypoints: int = 6) -> BBox | None:
    """The box of the detected person, for the subject check: around the confident keypoints
    (>= 0.5; one person's, where the mask can run into a bystander who touches him), grown
    by 10% of its size on every side (the keypoints stop short of the outline: the top of the
    head, the hands, the heels); the keypoints' and the mask's box when fewer keypoints are
    confident."""
    ok = det.confidence >= 0.5
    if ok.sum() < min_keypoints:
        return det.box()
    (x0, y0), (x1, y1) = det.keypoints[ok].min(0), det.keypoints[ok].max(0)
    pad = 0.1 * max(x1 - x0, y1 - y0)
    return float(x0 - pad), float(y0 - pad), float(x1 + pad), float(y1 + pad)


class SegmenterEvidence:
    """Evidence of every camera of a frame from a person segmenter.

    Args:
        segmenter: the model, or a sequence of identical models (one per worker thread:
            MediaPipe runs one image at a time per model, and releases the GIL while it runs,
            so two models on two cores segment two views at once). Stateless models give the
            same result whichever runs a view.
        options: the evidence pipeline settings.
        context: the crop given to the segmenter is the predicted box scaled by this factor
            about its centre (the person may have moved; the detector needs some context).
        min_iou: a detection whose box (keypoints and mask) overlaps the predicted box by
            less than this intersection over union is someone else: they are painted over and
            the crop searched once more; no match, and the view gets no evidence that frame.
        max_offset: with the predicted keypoints given, a detection whose keypoints lie
            farther than this fraction of the predicted box's size from them (median, with its
            left and right as given or swapped, the closer) is someone else, too (a bystander
            standing next to the subject overlaps his box; at the true pose the median is
            0.01-0.11 of the box on synthetic renders).
        workers: threads over the cameras (at most one model each); with two or more, the
            look-ahead detections run in a thread of their own, beside the fit.
        ahead_context: the crop of a look-ahead detection (``lookahead``), around a box
            predicted two frames ahead, is that box scaled by this factor.
        trackers: per camera name, a model in video mode (``MediaPipeSegmenter(video=True)``)
            that makes that camera's first detection of every frame with a predicted box,
            in frame order; a detection that fails the subject check is painted over and the
            crop searched again by ``segmenter``. None: ``segmenter`` does every detection.
        mask_model: a light model that gives a mask and no keypoints
            (``tracker.evidence.mask_segmenter``), used with ``keypoints_every`` > 1.
        keypoints_every: with ``mask_model``, each view runs the pose model (mask and
            keypoints) on one frame in this many, staggered over the views (camera k of the
            first frame's order at the frames i with (i + k) % keypoints_every == 0), and
            ``mask_model`` on the others: that view then has a mask and no keypoints that
            frame. A mask whose box fails the subject check (``min_iou``) falls back to the
            pose model. Frames without an index (the calibration's) and views without a
            predicted box always run the pose model. 1: the pose model every frame.
    """

    def __init__(
        self,
        segmenter: Segmenter,
        options: EvidenceOptions | None = None,
        context: float = 1.3,
        min_iou: float = 0.3,
        max_offset: float = 0.25,
        workers: int = 1,
        ahead_context: float = 1.6,
        trackers: Mapping[str, Segmenter] | None = None,
        mask_model: Segmenter | None = None,
        keypoints_every: int = 1,
    ):
        if int(keypoints_every) != keypoints_every or keypoints_every < 1:
            raise OptionError("SegmenterEvidence.keypoints_every", "a whole number >= 1", keypoints_every)
        self.mask_model = mask_model
        self.keypoints_every = int(keypoints_every)
        self._phase: dict[str, int] = {}  # camera -> its place in the stagger
        models = list(segmenter) if isinstance(segmenter, (list, tuple)) else [segmenter]
        self.segmenter = models[0]
        self._free: queue.SimpleQueue = queue.SimpleQueue()
        for m in models:
            self._free.put(m)
        self.options = options or EvidenceOptions()
        self.context = float(context)
        self.min_iou = float(min_iou)
        self.max_offset = float(max_offset)
        self._pool = ThreadPoolExecutor(workers) if workers > 1 else None
        self.ahead_context = float(ahead_context)
        self._ahead_pool = ThreadPoolExecutor(1) if workers > 1 else None
        self._ahead: dict = {}
        self.trackers = dict(trackers or {})

    def crop_box(self, box: BBox, image_size: tuple[int, int], context: float | None = None) -> Roi:
        """The segmenter's crop around a predicted box: the box scaled by ``context`` (default
        ``self.context``) about its centre, at least half as wide as tall (a person's box is
        narrow: a square crop would take in the people beside him), plus the evidence margin."""
        c = self.context if context is None else float(context)
        cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
        h = c * (box[3] - box[1]) / 2 + self.options.margin
        w = max(c * (box[2] - box[0]), 0.5 * c * (box[3] - box[1])) / 2 + self.options.margin
        return Roi.from_bbox((cx - w, cy - h, cx + w, cy + h), 0.0, image_size)

    def _detect(self, image: np.ndarray, roi: Roi | None) -> PersonDetection | None:
        model = self._free.get()  # blocks while every model is busy
        try:
            return model.detect(image, roi)
        finally:
            self._free.put(model)

    def _is_subject(self, det: PersonDetection, box: BBox, predicted: np.ndarray | None) -> bool:
        found = _person_box(det)
        if found is None or box_iou(found, box) < self.min_iou:
            return False
        if predicted is None:
            return True
        offsets = []
        for order in (np.arange(len(SWAP)), SWAP):  # a view from behind may swap left and right
            kp, conf = det.keypoints[order], det.confidence[order]
            ok = (conf >= 0.5) & np.isfinite(predicted).all(1)
            if ok.sum() < 4:
                return True
            offsets.append(float(np.median(np.linalg.norm(kp[ok] - predicted[ok], axis=1))))
        return min(offsets) <= self.max_offset * max(box[3] - box[1], box[2] - box[0])

    def detect(
        self,
        image: np.ndarray,
        box: BBox | None,
        predicted: np.ndarray | None = None,
        context: float | None = None,
        tracker: Segmenter | None = None,
    ) -> tuple[PersonDetection | None, str]:
        """The subject's detection in one view (None and why, when there is none).

        ``predicted``: (K, 2) the predicted model's keypoints in this view (DETECTOR_NAMES
        order, NaN where the body has none): a detection whose keypoints lie farther from
        them than ``max_offset`` of the box size (median) is someone else. ``tracker``: the
        view's video-mode model, which makes the first attempt (``trackers``)."""
        size = (image.shape[1], image.shape[0])
        if box is None:
            det = self._detect(image, None)
            return (det, "") if det is not None else (None, "segmenter: nobody in the image")
        roi = self.crop_box(box, size, context)
        if roi.width < 16 or roi.height < 16:
            return None, "region of interest is outside the image"
        work = image
        for attempt in range(2):
            video = tracker is not None and attempt == 0
            det = tracker.detect(work, roi) if video else self._detect(work, roi)
            if det is None:
                if video:  # the video mode lost the person: the image mode searches the crop
                    continue
                return None, "segmenter: nobody in the predicted region"
            found = det.box()
            if self._is_subject(det, box, predicted):
                return det, ""
            if video:  # it follows someone else: start it afresh (its next call detects)
                tracker.reset()
            if work is image:
                work = image.copy()
            work[det.roi.slices][det.mask > 0] = 127  # someone else: paint them over, look again
            if found is not None:
                x0, y0, x1, y1 = (int(round(v)) for v in found)
                # only where they are not the predicted body's box
                inter = (
                    max(x0, int(box[0])),
                    max(y0, int(box[1])),
                    min(x1, int(box[2])),
                    min(y1, int(box[3])),
                )
                if inter[2] <= inter[0] or inter[3] <= inter[1]:
                    work[max(y0, 0) : y1, max(x0, 0) : x1] = 127
        return None, "segmenter: the person found is not the tracked one"

    def camera(
        self,
        name: str,
        image: np.ndarray,
        box: BBox | None,
        predicted: np.ndarray | None = None,
        ahead: tuple[PersonDetection | None, str, BBox | None] | None = None,
        index: int | None = None,
    ) -> Evidence:
        """Evidence of one camera from its image, predicted box and predicted keypoints.

        ``ahead``: the look-ahead detection of this view (``lookahead``) with the box it was
        made around; it is used when its crop holds ``box`` and it passes the subject check
        against this prediction, else the view is detected again around ``box``. ``index``:
        the frame (``keypoints_every``)."""
        image = np.asarray(image)
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        size = (image.shape[1], image.shape[0])
        det, why = None, ""
        if ahead is not None and box is not None and ahead[2] is not None:
            crop = self.crop_box(ahead[2], size, self.ahead_context)
            inside = crop.x0 <= box[0] and crop.y0 <= box[1] and box[2] <= crop.x1 and box[3] <= crop.y1
            if inside and ahead[0] is not None and self._is_subject(ahead[0], box, predicted):
                det = ahead[0]
        if det is None and box is not None and self._mask_turn(name, index):
            det = self.mask_model.detect(image, self.crop_box(box, size))
            if det is not None and not self._is_subject(det, box, None):
                det = None  # the light mask is not the subject's: the pose model looks
        if det is None:
            det, why = self.detect(image, box, predicted, tracker=self.trackers.get(name))
        if det is None:
            return Evidence.none(name, size, Roi(0, 0, 0, 0), f"silhouette: {why}")
        mask = np.zeros((size[1], size[0]), np.uint8)
        mask[det.roi.slices] = keep_overlapping(det.mask, det.roi, box)
        ev = build_evidence(image, mask, box, self.options, name)
        if not has_keypoints(det):
            return ev
        return replace(ev, keypoints=Keypoints2D(det.keypoints, det.confidence))

    def _mask_turn(self, name: str, index: int | None) -> bool:
        """True when camera ``name``'s frame ``index`` takes the light mask model."""
        if self.mask_model is None or self.keypoints_every == 1 or index is None or name not in self._phase:
            return False
        return (int(index) + self._phase[name]) % self.keypoints_every != 0

    def lookahead(
        self,
        frame: int,
        images: Callable[[], Mapping[str, np.ndarray]],
        boxes: Mapping[str, BBox | None],
        predicted: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        """Detect the subject of ``frame`` ahead of its turn, around boxes predicted two frames
        ahead (with the wider ``ahead_context``), while the current frame is fitted: with two
        or more workers in a background thread, else when ``frame`` asks for it. Either way the
        same detections result, so the serial and the parallel runs are identical.

        Args:
            frame: the frame index the detections are for.
            images: returns that frame's images (it may wait for them to be decoded).
            boxes: per camera, the box of the two-frame-ahead prediction.
            predicted: per camera, its keypoints.
        """
        boxes, predicted = dict(boxes), dict(predicted or {})

        def run():
            frame_images = images()
            out = {}
            for n, box in boxes.items():
                if box is None or n not in frame_images:
                    continue
                det, why = self.detect(np.asarray(frame_images[n]), box, predicted.get(n), self.ahead_context)
                out[n] = (det, why, box)
            return out

        self._ahead.clear()
        self._ahead[frame] = self._ahead_pool.submit(run) if self._ahead_pool is not None else run

    def frame(
        self,
        images: Mapping[str, np.ndarray],
        boxes: Mapping[str, BBox | None] | None = None,
        predicted: Mapping[str, np.ndarray] | None = None,
        index: int | None = None,
    ) -> dict[str, Evidence]:
        """Evidence per camera name (the frame loop's contract, ``tracker.evidence.evidence.EvidenceFn``;
        a camera without a box gets its whole image searched); ``predicted``: per camera, the
        predicted keypoints; ``index``: the frame, whose look-ahead detections are then used
        (and at a key frame, ``KEY_EVERY``, the video-mode models start afresh)."""
        boxes, predicted = boxes or {}, predicted or {}
        names = list(images)
        for n in names:  # here, not in the worker threads: the stagger is the first frame's order
            self._phase.setdefault(n, len(self._phase))
        if index is not None and index >= 1 and index == key_frame(index):
            for model in self.trackers.values():
                model.reset()
        pending = self._ahead.pop(index, None) if index is not None else None
        ahead = {}
        if pending is not None:
            ahead = pending.result() if hasattr(pending, "result") else pending()

        def one(n):
            return self.camera(n, images[n], boxes.get(n), predicted.get(n), ahead.get(n), index)

        if self._pool is None or len(names) < 2:
            return {n: one(n) for n in names}
        return dict(zip(names, self._pool.map(one, names), strict=True))

    def close(self) -> None:
        """Stop the worker threads."""
        if self._ahead_pool is not None:
            self._ahead_pool.shutdown(cancel_futures=True)
            self._ahead_pool = None
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
