"""Evidence of one view and frame: the value the builders make, the settings they make it with,
the predicted box it is built around and the frame loop's evidence callback that delivers it.

A view with no silhouette pixel in its region (nobody there, or the predicted box outside the
image) gives an ``Evidence`` with ``empty = True`` and a ``reason``; the tracker skips it, and
``sample`` on it returns no valid point.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from tracker.errors import EvidenceError
from tracker.evidence.chamfer import ChamferMap, boundary_pixels
from tracker.evidence.edges import EdgeOptions
from tracker.evidence.keypoints2d import Keypoints2D
from tracker.evidence.roi import Roi
from tracker.evidence.sampling import OUTSIDE_DISTANCE, ChamferSamples, sample
from tracker.evidence.silhouette import SilhouetteOptions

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
        hidden: (h, w) bool crop, or None: pixels where another, nearer person's predicted
            body lies (several people, ``tracker.track.people``). The silhouette holds none of
            them; contour points on them are hidden from the fit (``hidden_at``), and the
            silhouette's outline along them (an occlusion border, not this person's outline)
            is left out of ``boundary`` and of the silhouette comparisons.
    """

    camera: str
    image_size: tuple[int, int]
    roi: Roi
    silhouette: np.ndarray
    edges: np.ndarray
    chamfer: ChamferMap | None
    reason: str = ""
    keypoints: Keypoints2D | None = None
    hidden: np.ndarray | None = None

    @cached_property
    def boundary(self) -> tuple[np.ndarray, int]:
        """The silhouette's inner boundary (``chamfer.silhouette_boundary``, (h, w) uint8 {0,
        255}) and its pixel count, computed once (the tracker's checks ask for it several
        times a frame); with ``hidden``, without the pixels within 2 px of it."""
        if self.hidden is None:
            return boundary_pixels(self.silhouette)
        edge, _ = boundary_pixels(self.silhouette)
        edge = cv2.bitwise_and(edge, cv2.bitwise_not(self.hidden_near))
        return edge, int(cv2.countNonZero(edge))

    @cached_property
    def hidden_near(self) -> np.ndarray:
        """(h, w) uint8 {0, 255}: ``hidden`` grown by 2 px (zeros without ``hidden``)."""
        if self.hidden is None:
            return np.zeros(self.silhouette.shape, np.uint8)
        return cv2.dilate(self.hidden.astype(np.uint8) * 255, np.ones((5, 5), np.uint8))

    def hidden_at(self, points_image: np.ndarray) -> np.ndarray:
        """(M,) bool: the (M, 2) image points ``(x, y)`` fall on ``hidden`` (nearest pixel);
        False everywhere without it, and outside the region."""
        points_image = np.asarray(points_image, float).reshape(-1, 2)
        out = np.zeros(len(points_image), bool)
        if self.hidden is None or not len(points_image):
            return out
        with np.errstate(invalid="ignore"):
            j = np.rint(points_image[:, 0]) - self.roi.x0
            i = np.rint(points_image[:, 1]) - self.roi.y0
            h, w = self.hidden.shape
            inside = (j >= 0) & (j < w) & (i >= 0) & (i < h)
        out[inside] = self.hidden[i[inside].astype(np.intp), j[inside].astype(np.intp)]
        return out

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
