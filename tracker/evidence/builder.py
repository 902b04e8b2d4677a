"""The builders that make a view's ``Evidence`` (``tracker.evidence.evidence``) from raw images.

Pipeline per camera (the paper's Fig. 4): region of interest around the predicted body box ->
silhouette (precomputed mask, or background model + clean-up) -> Canny edges inside the
silhouette (``EdgeOptions.band``) plus its boundary -> chamfer map ``D`` and gradient maps. Everything runs on the
crop only, so the cost follows the person, not the image size.
"""

from __future__ import annotations

import weakref
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

import cv2
import numpy as np

from tracker.errors import EvidenceError
from tracker.evidence.background import BackgroundModel, GaussianBackground
from tracker.evidence.chamfer import chamfer_from_crops, signed_chamfer_from_crops
from tracker.evidence.edges import detect_edges
from tracker.evidence.evidence import BBox, Evidence, EvidenceFn, EvidenceOptions
from tracker.evidence.roi import Roi
from tracker.evidence.silhouette import clean_mask, mask_silhouette
from tracker.util.threads import OpenCVOneThread

if TYPE_CHECKING:
    from tracker.io.frames import TakeFrames

SilhouetteSource = np.ndarray | BackgroundModel
"""A full-size mask (nonzero = person) or a background model."""


def _grow_where_cut(roi: Roi, silhouette: np.ndarray, image_size, options: EvidenceOptions) -> Roi:
    """The region grown on every side where the silhouette runs into the region's cut border
    (not the image's): the person continues beyond the crop, typically a limb the prediction
    has lost. Each such side moves out by ``grow_fraction`` of the region's larger side (at
    least ``margin``), clipped to the image."""
    width, height = image_size
    step = int(max(options.margin, options.grow_fraction * max(roi.width, roi.height)))
    need = options.grow_min_pixels
    x0, y0, x1, y1 = roi.x0, roi.y0, roi.x1, roi.y1
    if x0 > 0 and cv2.countNonZero(silhouette[:, 0]) >= need:
        x0 = max(0, x0 - step)
    if y0 > 0 and cv2.countNonZero(silhouette[0, :]) >= need:
        y0 = max(0, y0 - step)
    if x1 < width and cv2.countNonZero(silhouette[:, -1]) >= need:
        x1 = min(width, x1 + step)
    if y1 < height and cv2.countNonZero(silhouette[-1, :]) >= need:
        y1 = min(height, y1 + step)
    return Roi(x0, y0, x1, y1)


def _shrink_to_person(
    first: Roi, grown: Roi, silhouette: np.ndarray, margin: float
) -> tuple[Roi, np.ndarray]:
    """The smallest region inside ``grown`` holding ``first`` (where the model's contours
    are) and the silhouette's bounding box plus ``margin``, with the silhouette cropped to it:
    growing by whole steps overshoots, and the edges and chamfer maps need only the person."""
    x, y, w, h = cv2.boundingRect(silhouette)
    if w == 0 or h == 0:
        return grown, silhouette
    m = int(np.ceil(margin))
    x0 = max(grown.x0, min(first.x0, grown.x0 + x - m))
    y0 = max(grown.y0, min(first.y0, grown.y0 + y - m))
    x1 = min(grown.x1, max(first.x1, grown.x0 + x + w + m))
    y1 = min(grown.y1, max(first.y1, grown.y0 + y + h + m))
    crop = silhouette[y0 - grown.y0 : y1 - grown.y0, x0 - grown.x0 : x1 - grown.x0]
    return Roi(x0, y0, x1, y1), np.ascontiguousarray(crop)


def build_evidence(
    image: np.ndarray,
    source: SilhouetteSource,
    bbox: BBox | None = None,
    options: EvidenceOptions | None = None,
    camera: str = "",
) -> Evidence:
    """Evidence of one camera from its raw image.

    Args:
        image: (H, W) grey or (H, W, 3) BGR uint8 image.
        source: a full-size (H, W) mask, nonzero = person (used as is), or a background model
            (its mask is cleaned with ``options.silhouette``).
        bbox: predicted body box (x0, y0, x1, y1), pixels; None: the whole image.
        options: pipeline settings.
        camera: camera name, for messages and the result.

    Returns:
        The view's evidence (possibly "no evidence").

    Raises:
        EvidenceError: bad image or mask shape or dtype.
    """
    options = options or EvidenceOptions()
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise EvidenceError(
            f"camera {camera!r}: image must be (H, W) or (H, W, 3) uint8, got {image.shape} {image.dtype}"
        )
    image_size = (image.shape[1], image.shape[0])
    try:
        roi = Roi.full(image_size) if bbox is None else Roi.from_bbox(bbox, options.margin, image_size)
    except EvidenceError as exc:
        raise EvidenceError(f"camera {camera!r}: {exc}") from None
    if roi.width < 2 or roi.height < 2:
        return Evidence.none(camera, image_size, roi, "region of interest is outside the image")
    if isinstance(source, np.ndarray) and source.shape[:2] != image.shape[:2]:
        raise EvidenceError(
            f"camera {camera!r}: mask is {source.shape[1]}x{source.shape[0]}, image is "
            f"{image_size[0]}x{image_size[1]}"
        )
    first = roi
    previous = None  # (roi, silhouette) before the last growth
    whole = None  # a whole-image source's foreground, computed once
    for attempt in range(options.grow_steps + 1):
        if isinstance(source, np.ndarray):
            silhouette = mask_silhouette(roi.crop(source))
        else:
            if getattr(source, "whole_image", False):  # e.g. MOG2: segment once, crop each region
                if whole is None:
                    whole = source.segment(image, Roi.full(image_size))  # checks the image size first
                foreground = roi.crop(whole)
            elif isinstance(source, GaussianBackground):
                foreground = source.segment(image, roi, compiled=options.compiled_kernels)
            else:
                foreground = source.segment(image, roi)  # checks the image size first
            _, std = cv2.meanStdDev(roi.crop(image))
            if float(std.max()) < options.blank_std:
                if previous is None:
                    return Evidence.none(camera, image_size, roi, "blank image in the region of interest")
                roi, silhouette = previous
                break
            silhouette = clean_mask(foreground, options.silhouette)
        if previous is not None and cv2.countNonZero(silhouette) > options.max_fill * silhouette.size:
            roi, silhouette = previous  # growing made it "full": keep the region before
            break
        if attempt == options.grow_steps or cv2.countNonZero(silhouette) > options.max_fill * silhouette.size:
            break
        grown = _grow_where_cut(roi, silhouette, image_size, options)
        if grown == roi:
            break
        previous = (roi, silhouette)
        roi = grown
    if roi != first:  # grown: keep only the person's extent (+ margin) and the first region
        roi, silhouette = _shrink_to_person(first, roi, silhouette, options.margin)
    area = cv2.countNonZero(silhouette)
    if area < max(options.min_area, 1):
        return Evidence.none(
            camera, image_size, roi, "silhouette is empty in the region of interest", silhouette
        )
    if area > options.max_fill * silhouette.size:
        return Evidence.none(
            camera,
            image_size,
            roi,
            "silhouette fills the region of interest (blank or noise frame?)",
            silhouette,
        )
    edges = detect_edges(roi.crop(image), silhouette, options.edges)
    if not cv2.countNonZero(edges):
        return Evidence.none(camera, image_size, roi, "silhouette fills the region: no edge", silhouette)
    if options.subpixel:
        chamfer = signed_chamfer_from_crops(
            silhouette, edges, roi, options.exact_distances, options.compiled_kernels
        )
    else:
        # band 0: detect_edges keeps edges inside the silhouette and adds its boundary, both
        # masks in {0, 255}, so the one-transform path needs no check.
        chamfer = chamfer_from_crops(
            silhouette, edges, roi, True if options.edges.band == 0 else None, options.exact_distances
        )
    return Evidence(camera, image_size, roi, silhouette, edges, chamfer)


class EvidenceBuilder:
    """Evidence of every camera of a frame.

    Args:
        backgrounds: background model per camera (cameras with masks need none).
        options: pipeline settings.
        workers: cameras processed in parallel threads (OpenCV releases the GIL); 1: in turn.
            With 2 or more, OpenCV runs on one thread until ``close`` (its own pool would
            only compete with the workers: ``tracker.util.threads.OpenCVOneThread``). The
            segmenter's builder (``SegmenterEvidence``) keeps OpenCV's pool.
        use_masks: read the take's masks in ``take_frame`` when it has some.
    """

    def __init__(
        self,
        backgrounds: Mapping[str, BackgroundModel] | None = None,
        options: EvidenceOptions | None = None,
        workers: int = 1,
        use_masks: bool = True,
    ):
        self.backgrounds = dict(backgrounds or {})
        self.use_masks = use_masks
        self.options = options or EvidenceOptions()
        self.workers = max(int(workers), 1)
        self._pool = ThreadPoolExecutor(self.workers) if self.workers > 1 else None
        self._opencv = OpenCVOneThread() if self._pool is not None else None
        if self._opencv is not None:  # a builder dropped without ``close`` gives it back too
            weakref.finalize(self, self._opencv.release)

    @classmethod
    def from_take(
        cls,
        take: TakeFrames,
        options: EvidenceOptions | None = None,
        workers: int = 1,
        max_frames: int = 31,
        use_masks: bool = True,
    ) -> EvidenceBuilder:
        """Background models for every camera of a take that has no masks.

        A camera with ``background/<camera>/`` frames gets a ``GaussianBackground`` trained on
        them; otherwise one estimated from up to ``max_frames`` frames of the take itself
        (temporal median). Cameras with masks use them (``take_frame``).

        Args:
            take: a ``TakeFrames``.
            options: pipeline settings.
            workers: parallel threads.
            max_frames: frames read for a temporal-median background.
            use_masks: False: ignore the take's masks, every camera gets a background model
                (e.g. to measure background subtraction on a synthetic take).
        """
        options = options or EvidenceOptions()
        backgrounds: dict[str, BackgroundModel] = {}
        for name in take.cameras:
            if use_masks and take.has_masks(name):
                continue
            empty_scene = take.background_frames(name)
            if empty_scene:
                backgrounds[name] = GaussianBackground.from_frames(empty_scene, options.silhouette)
            else:
                frames = take.camera_frames(name, max_frames)
                backgrounds[name] = GaussianBackground.from_sequence(frames, options.silhouette, max_frames)
        return cls(backgrounds, options, workers, use_masks)

    def camera(
        self,
        name: str,
        image: np.ndarray,
        bbox: BBox | None = None,
        mask: np.ndarray | None = None,
    ) -> Evidence:
        """Evidence of camera ``name`` from its image and, if given, its mask (else its model)."""
        if mask is not None:
            source: SilhouetteSource = mask
        elif name in self.backgrounds:
            source = self.backgrounds[name]
        else:
            raise EvidenceError(
                f"camera {name!r}: no mask and no background model; models exist for "
                f"{sorted(self.backgrounds)}"
            )
        return build_evidence(image, source, bbox, self.options, name)

    def frame(
        self,
        images: Mapping[str, np.ndarray],
        bboxes: Mapping[str, BBox | None] | None = None,
        masks: Mapping[str, np.ndarray] | None = None,
        skip_unboxed: bool = False,
    ) -> dict[str, Evidence]:
        """Evidence of every camera of one frame.

        Args:
            images: image per camera name.
            bboxes: predicted body box per camera, (x0, y0, x1, y1) pixels.
            masks: mask per camera (cameras without one use their background model).
            skip_unboxed: what a camera without a box (missing or None) gets when other
                cameras have boxes. False: evidence from the whole image. True: "no evidence"
                at no cost (the prediction puts nobody in front of that camera): the contract
                of the frame loop's callback (``tracker.evidence.evidence.EvidenceFn``). Without any box
                (``bboxes`` None or empty: no prediction to trust) every camera gets evidence
                from its whole image either way.

        Returns:
            Evidence per camera, in the order of ``images``.
        """
        bboxes = bboxes or {}
        masks = masks or {}
        names = list(images)
        skip_unboxed = skip_unboxed and bool(bboxes)  # no box at all: no prediction to trust

        def one(name: str) -> Evidence:
            bbox = bboxes.get(name)
            if bbox is None and skip_unboxed:
                image = images[name]
                size = (image.shape[1], image.shape[0])
                return Evidence.none(name, size, Roi(0, 0, 0, 0), "no predicted body box")
            return self.camera(name, images[name], bbox, masks.get(name))

        if self._pool is None or len(names) < 2:
            return {name: one(name) for name in names}
        return dict(zip(names, self._pool.map(one, names), strict=True))

    def take_frame(
        self,
        take: TakeFrames,
        index: int,
        bboxes: Mapping[str, BBox | None] | None = None,
        skip_unboxed: bool = False,
    ) -> dict[str, Evidence]:
        """Read frame ``index`` of a ``TakeFrames`` (and its masks) and build its evidence.

        For the frame loop, use ``evidence_fn(take)``, which follows its contract.
        """
        use = self.use_masks and any(take.has_masks(n) for n in take.cameras)
        masks = take.read_masks(index) if use else None
        return self.frame(take.read(index), bboxes, masks, skip_unboxed)

    def evidence_fn(self, take: TakeFrames) -> EvidenceFn:
        """The frame loop's evidence callback on a take (``tracker.evidence.evidence.EvidenceFn``):
        ``Tracker.step(i, builder.evidence_fn(frames))``. Frames are read strictly (an
        unreadable frame raises); ``tracker.pipeline.track_take`` reads them tolerantly instead."""

        def evidence(index: int, boxes: Mapping[str, BBox | None] | None) -> dict[str, Evidence]:
            return self.take_frame(take, index, boxes, skip_unboxed=True)

        return evidence

    def close(self) -> None:
        """Stop the worker threads (and give OpenCV its threads back)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        if self._opencv is not None:
            self._opencv.release()

    def __enter__(self) -> EvidenceBuilder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
