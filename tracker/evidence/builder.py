"""Evidence of one view and frame, and the builders that make it from raw images.

Pipeline per camera (the paper's Fig. 4): region of interest around the predicted body box ->
silhouette (precomputed mask, or background model + clean-up) -> Canny edges inside the
silhouette (``EdgeOptions.band``) plus its boundary -> chamfer map ``D`` and gradient maps. Everything runs on the
crop only, so the cost follows the person, not the image size.

A view with no silhouette pixel in its region (nobody there, or the predicted box outside the
image) gives an ``Evidence`` with ``empty = True`` and a ``reason``; the tracker skips it, and
``sample`` on it returns no valid point.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import cv2
import numpy as np

from tracker.errors import EvidenceError
from tracker.evidence.chamfer import (
    ChamferMap,
    boundary_pixels,
    chamfer_from_crops,
    signed_chamfer_from_crops,
)
from tracker.evidence.edges import EdgeOptions, detect_edges
from tracker.evidence.keypoints2d import Keypoints2D
from tracker.evidence.roi import Roi
from tracker.evidence.sampling import OUTSIDE_DISTANCE, ChamferSamples, sample
from tracker.evidence.silhouette import (
    BackgroundModel,
    GaussianBackground,
    SilhouetteOptions,
    clean_mask,
    mask_silhouette,
)
from tracker.util.threads import OpenCVOneThread

if TYPE_CHECKING:
    from tracker.io.frames import TakeFrames

BBox = tuple[float, float, float, float]
"""Predicted body bounding box (x0, y0, x1, y1), pixels."""

EvidenceFn = Callable[[int, Mapping[str, tuple | None] | None], Mapping[str, object]]
"""The evidence callback of the frame loop: ``evidence_fn(frame, boxes) -> {camera: Evidence}``.

This is the one statement of its contract; ``EvidenceBuilder.frame(..., skip_unboxed=True)``,
``EvidenceBuilder.evidence_fn`` and ``SegmenterEvidence.frame`` follow it, and so does
``tracker.pipeline.track_take``.

Args:
    frame: the frame index.
    boxes: None when the loop has no prediction to trust (the previous frame had no evidence):
        build every camera's evidence from its whole image. Otherwise the predicted body box
        (x0, y0, x1, y1) pixels per camera name; a camera whose box is None has nobody
        predicted in it: ``EvidenceBuilder`` gives it "no evidence" (``Evidence.none``) at no
        cost, a learned segmenter (``SegmenterEvidence``) searches its whole image.

Returns:
    Evidence per camera name; a camera left out is a view without evidence.
"""


@dataclass(frozen=True)
class EvidenceOptions:
    """Settings of the evidence pipeline.

    Attributes:
        margin: pixels added around the predicted box to make the region of interest. Chamfer
            values below ``margin`` at points in the box are exact (see ``chamfer``); keep it
            at least the robust-loss truncation plus the expected prediction error.
        min_area: a silhouette with fewer pixels than this in the region is "no evidence".
        max_fill: a silhouette covering more than this fraction of the region is "no evidence":
            a blank, saturated or noise frame segments as foreground everywhere, and a
            person's silhouette never fills the box around its prediction plus the margin.
        blank_std: with a background model, a region whose grey levels vary less than this
            standard deviation (grey levels) is a blank frame (a camera gone black or
            saturated): "no evidence".
        silhouette: background subtraction and clean-up settings.
        edges: edge detection settings.
        subpixel: True (default): the sub-pixel signed chamfer map (zero on the outline's pixel
            edges, negative inside; ``chamfer.signed_chamfer_from_crops``); False: the paper's
            ``D = DT(not S) + DT(not E)``, zero at boundary-pixel centres (1 px on the true
            outline).
        grow_steps: times the region of interest may grow where the silhouette runs into its
            cut border (the person continues beyond it: a limb the prediction has lost, whose
            image the chamfer fit and the lost-limb search need); 0: never.
        grow_fraction: each growth moves a cut side out by this fraction of the region's
            larger side (at least ``margin``); after growing, the region is cut back to the
            first region plus the silhouette's bounding box and ``margin``.
        grow_min_pixels: silhouette pixels on a cut side that make it "cut" (fewer are
            segmentation specks).
        exact_distances: True: Euclidean distance transforms; False: OpenCV's 5 x 5 chamfer
            mask, within 2% of them (``chamfer.transform``): half the cost of OpenCV's exact
            transforms, about the cost of the compiled exact map.
        compiled_kernels: True: the exact signed map and the Gaussian background's test in
            compiled code (``edt_kernel``, ``segment_kernel``); False: their OpenCV references.
            The same evidence to the bit either way; only the time differs.
    """

    margin: float = 20.0
    min_area: int = 1
    max_fill: float = 0.9
    blank_std: float = 2.0
    silhouette: SilhouetteOptions = field(default_factory=SilhouetteOptions)
    edges: EdgeOptions = field(default_factory=EdgeOptions)
    subpixel: bool = True
    grow_steps: int = 3
    grow_fraction: float = 0.25
    grow_min_pixels: int = 3
    exact_distances: bool = True
    compiled_kernels: bool = True


@dataclass(frozen=True, eq=False)
class Evidence:
    """Image evidence of one camera at one frame, in a region of interest.

    All arrays are crops: element ``[i, j]`` is the image pixel ``(roi.x0 + j, roi.y0 + i)``.

    Attributes:
        camera: camera name.
        image_size: (width, height) of the full image, pixels.
        roi: the region of interest.
        silhouette: (h, w) uint8 {0, 255}, 255 = person.
        edges: (h, w) uint8 {0, 255}, Canny edges within ``EdgeOptions.band`` of the silhouette
            and the silhouette boundary.
        chamfer: the chamfer map, or None when the view has no evidence.
        reason: why the view has no evidence ("" when it has).
        keypoints: the view's detected 2-D keypoints (a learned segmenter's), or None; the
            solver's keypoint term uses them (``tracker.fit.keypoint_term``).
    """

    camera: str
    image_size: tuple[int, int]
    roi: Roi
    silhouette: np.ndarray
    edges: np.ndarray
    chamfer: ChamferMap | None
    reason: str = ""
    keypoints: Keypoints2D | None = None

    @cached_property
    def boundary(self) -> tuple[np.ndarray, int]:
        """The silhouette's inner boundary (``chamfer.silhouette_boundary``, (h, w) uint8 {0,
        255}) and its pixel count, computed once (the tracker's checks ask for it several
        times a frame)."""
        return boundary_pixels(self.silhouette)

    @property
    def empty(self) -> bool:
        """True for "no evidence": nobody in this view, skip it."""
        return self.chamfer is None

    @property
    def distance(self) -> np.ndarray | None:
        """(h, w) float32 chamfer map in the region, pixels (None when empty); signed,
        negative inside the silhouette, when ``chamfer.signed`` (the default)."""
        return None if self.chamfer is None else self.chamfer.distance

    @property
    def gradient_x(self) -> np.ndarray | None:
        """(h, w) float32 forward difference of the distance along x (None when empty)."""
        return None if self.chamfer is None else self.chamfer.gradient_x

    @property
    def gradient_y(self) -> np.ndarray | None:
        """(h, w) float32 forward difference of the distance along y (None when empty)."""
        return None if self.chamfer is None else self.chamfer.gradient_y

    def sample(self, points_image: np.ndarray, outside_value: float = OUTSIDE_DISTANCE) -> ChamferSamples:
        """Chamfer value and exact bilinear gradient at (M, 2) image points ``(x, y)``, pixels."""
        return sample(self, points_image, outside_value)

    def full(self, name: str, fill: float = 0) -> np.ndarray:
        """A map pasted into a full (height, width) image, for display.

        Args:
            name: "silhouette", "edges", "distance", "gradient_x" or "gradient_y".
            fill: value outside the region (and everywhere for an empty view's chamfer maps).
        """
        if name not in ("silhouette", "edges", "distance", "gradient_x", "gradient_y"):
            raise EvidenceError(f"unknown evidence map {name!r}")
        crop = getattr(self, name)
        dtype = np.uint8 if name in ("silhouette", "edges") else np.float32
        width, height = self.image_size
        out = np.full((height, width), fill, dtype)
        if crop is not None:
            out[self.roi.slices] = crop
        return out

    @classmethod
    def none(
        cls,
        camera: str,
        image_size: tuple[int, int],
        roi: Roi,
        reason: str,
        silhouette: np.ndarray | None = None,
    ) -> Evidence:
        """The "no evidence" state of a view."""
        if silhouette is None:
            silhouette = np.zeros(roi.shape, np.uint8)
        return cls(camera, tuple(image_size), roi, silhouette, np.zeros_like(silhouette), None, reason)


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
                of the frame loop's callback (``tracker.track.tracker.EvidenceFn``). Without any box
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
        """The frame loop's evidence callback on a take (``tracker.track.tracker.EvidenceFn``):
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
