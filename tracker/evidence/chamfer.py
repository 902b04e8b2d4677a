"""Chamfer-distance map of one view: ``D = DT(not S) + DT(not E)`` and its gradient maps.

``DT(not S)`` is the Euclidean distance of every pixel to the nearest silhouette pixel (zero
inside the silhouette) and ``DT(not E)`` the distance to the nearest edge pixel, so ``D`` is zero
on the silhouette boundary and on inner edges, grows about twice as fast outside the silhouette
as inside, and has a single minimum across a limb (the paper's Fig. 3). Both transforms are exact
(``cv2.DIST_L2`` with ``cv2.DIST_MASK_PRECISE``, Felzenszwalb's algorithm) and float32.

Region of interest. The transforms are the per-frame cost, so they run on a crop around the
predicted body. A transform restricted to the crop sees fewer features, so it is never smaller
than the full-image one, and it is *exactly* equal wherever its value is below the distance to
the crop's cut border (``Roi.border_distance``): the nearest feature then lies inside the crop.
Since ``D`` bounds both of its terms, the same holds for ``D``. With a region grown by ``margin``
around the predicted box, every chamfer value ``< margin`` at a point inside the box is exact;
choose ``margin`` no smaller than the robust loss's truncation distance.

One transform when the edges lie inside the silhouette. If every edge pixel is a silhouette pixel
and the silhouette's 4-boundary is among the edges, then ``DT(not E) = DT(not S)`` at every pixel
``p`` outside the silhouette, so ``D = 2 DT(not E)`` there and ``D = DT(not E)`` inside. Proof:
``E`` is in ``S``, so ``DT(not E) >= DT(not S)``; and the silhouette pixel ``q`` nearest ``p`` is
a boundary pixel, since its 4-neighbour one step towards ``p`` along the larger coordinate
difference ``d >= 1`` would be closer (squared distance smaller by ``2d - 1 >= 1``) and so cannot
be in ``S``; hence ``DT(not E) <= DT(not S)``. This halves the cost and is exact; edges outside
the silhouette (``EdgeOptions.band > 0``) take the two-transform path.

Gradient maps. ``gradient_x[i, j] = D[i, j + 1] - D[i, j]`` and ``gradient_y[i, j] = D[i + 1, j]
- D[i, j]`` (last column / row zero): the slopes of the bilinear interpolant along the cell edges.
The gradient of the bilinear interpolant inside a cell is the linear interpolation of these
(``tracker.evidence.sampling``), which is what the solver's Jacobian needs.

Sub-pixel signed map (``signed_chamfer_from_crops``, the tracker's default). ``D`` above is zero
at the *centres* of the silhouette's boundary pixels, but the outline itself runs along the pixel
*edges*, half a pixel further out: bilinear sampling between a boundary pixel (0) and the first
outside pixel (2) reads 1 px on the true outline, so even the true pose leaves a ~1 px residual
and the fit shrinks every limb by half a pixel. The signed map puts the zero on the pixel edges:

    outside S:  s = 2 DT(not S) - 1.5            (0.5 on the first outside pixel, slope 2 beyond)
    inside S:   s = -min(DT(S) - 0.5, DT(not E_in))

``DT(S)`` is the distance of an inside pixel to the nearest outside one (1 on the boundary
pixels, so -0.5 there) and ``E_in`` the edges at least ``INNER_EDGE_DEPTH`` pixels deep in the
silhouette (the image's own response to the outline, within a pixel or two of it, would put a
second zero inside the outline). Across the outline the bilinear interpolant runs -0.5 -> 0.5
and crosses zero on the pixel edge, so ``s^2`` is smooth there and the fit is unbiased; on inner
edges ``|s|`` is the distance to the edge as before, and outside the silhouette it still grows
twice as fast as inside (the paper's single minimum across a limb). Robust losses use ``|s|``.
Three transforms instead of one: about +0.4 ms per 250 x 150 crop with OpenCV; the exact map
is built in one compiled call instead (``tracker.evidence.edt_kernel``: the same values to the
bit, about half the time on one thread), the OpenCV path kept as its reference.

Reproducible to the bit. OpenCV's exact transform is right to about one float32 ulp, but which
way it rounds depends on its thread count and on the memory state of the process (measured with
OpenCV 5.1: the same mask gave different last bits in 1 call in 2 after unrelated allocations,
in another thread, or with 1 against 2 OpenCV threads; up to 1.5e-5 px at 100 px). Those last
bits grow through the fit to ~1e-9 in q after some tens of frames, so the same take tracked in
another process (a Dask worker), with other ``--workers`` or BLAS threads gave other last digits.
Every exact distance is the square root of an integer (a squared pixel offset), and OpenCV's
error is far below half a unit on the square, so ``exact_distances`` snaps each value to
``sqrt(rint(d * d))``, correctly rounded: the same float32 whatever the rounding was. Exact
while ``d * d < 2**23`` (d < 2896 px, more than an HD image's diagonal); ~0.03 ms per 320 x 240
crop, 4% of the transform.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from tracker.errors import EvidenceError
from tracker.evidence.edt_kernel import signed_map
from tracker.evidence.roi import Roi

_CROSS3 = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))

INNER_EDGE_DEPTH = 2.5
"""Edges count as inner occluding contours in the signed map when they lie at least this far
(pixels, ``DT(S)``) inside the silhouette; nearer ones are the outline's own image edge."""
_INNER_EDGE_DEPTH32 = np.float32(INNER_EDGE_DEPTH)


@dataclass(frozen=True, eq=False)
class ChamferMap:
    """Chamfer distance and gradient maps of one view, in a region of interest.

    Attributes:
        roi: the region; element ``[i, j]`` of every map is at image point
            ``(roi.x0 + j, roi.y0 + i)``, pixels.
        distance: (h, w) float32 chamfer distance ``D``, pixels.
        signed: True for the sub-pixel signed map (negative inside the silhouette, zero on its
            outline's pixel edges and on inner edges), False for ``D >= 0``.

    ``gradient_x`` / ``gradient_y`` ((h, w) float32 forward differences of ``D`` along x and
    y, pixels/pixel) are computed on first use: the fit samples ``distance`` alone
    (``tracker.evidence.sampling``), so the frame loop never pays for them.
    """

    roi: Roi
    distance: np.ndarray
    signed: bool = False

    @cached_property
    def _gradients(self) -> tuple[np.ndarray, np.ndarray]:
        return gradient_maps(self.distance)

    @property
    def gradient_x(self) -> np.ndarray:
        """(h, w) float32 forward difference of ``distance`` along x (last column 0)."""
        return self._gradients[0]

    @property
    def gradient_y(self) -> np.ndarray:
        """(h, w) float32 forward difference of ``distance`` along y (last row 0)."""
        return self._gradients[1]


def silhouette_boundary(silhouette: np.ndarray) -> np.ndarray:
    """Inner boundary of a mask: the mask pixels with a 4-neighbour outside it.

    Args:
        silhouette: (h, w) uint8 or bool, nonzero = person.

    Returns:
        (h, w) uint8 in {0, 255}. Pixels on the array border are boundary only when a neighbour
        inside the array is outside the mask: a crop's cut border is not a silhouette outline.
    """
    mask = _as_mask(silhouette, "silhouette")
    # erode pads with the maximum value, so the array border does not eat the mask.
    return cv2.subtract(mask, cv2.erode(mask, _CROSS3))


def boundary_pixels(silhouette: np.ndarray) -> tuple[np.ndarray, int]:
    """``silhouette_boundary(silhouette)`` and its number of pixels."""
    boundary = silhouette_boundary(silhouette)
    return boundary, int(cv2.countNonZero(boundary))


def exact_distances(distance: np.ndarray) -> np.ndarray:
    """Snap an exact Euclidean transform to ``sqrt(rint(d * d))``, in place (module docstring:
    OpenCV's last bit depends on its threads and the process's memory; this value does not).

    Args:
        distance: (h, w) float32 output of ``cv2.distanceTransform(..., DIST_L2,
            DIST_MASK_PRECISE)``, pixels; values below 2896 px are snapped exactly.

    Returns:
        ``distance`` itself, each value the correctly rounded square root of an integer.
    """
    np.multiply(distance, distance, out=distance)
    np.rint(distance, out=distance)
    return np.sqrt(distance, out=distance)


def transform(mask: np.ndarray, exact: bool = True) -> np.ndarray:
    """Distance of every nonzero pixel of ``mask`` to the nearest zero pixel (0 on zeros).

    Args:
        mask: (h, w) uint8, nonzero = where distances are wanted.
        exact: True: Euclidean (``DIST_MASK_PRECISE``), snapped by ``exact_distances``; False:
            OpenCV's 5 x 5 chamfer mask (steps 1, 1.4, 2.1969: within 2% of Euclidean,
            exact on 4-neighbours; about 2x faster on one thread, sequential and integer
            inside, so reproducible to the bit as it is).

    Returns:
        (h, w) float32 distances, pixels.
    """
    if exact:
        return exact_distances(cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE))
    return cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_5)


def distance_to(features: np.ndarray, exact: bool = True) -> np.ndarray:
    """Distance of every pixel to the nearest nonzero pixel of ``features``.

    Args:
        features: (h, w) uint8 or bool mask with at least one nonzero pixel.
        exact: True: Euclidean, reproducible to the bit (``exact_distances``); False: the
            5 x 5 chamfer mask (``transform``).

    Returns:
        (h, w) float32 distances, pixels (0 on the features).
    """
    mask = _as_mask(features, "features")
    if not cv2.countNonZero(mask):
        raise EvidenceError("distance_to: the feature mask is empty; the distance is undefined")
    # compare() rather than bitwise_not(): masks may hold any nonzero value, not only 255.
    outside = cv2.compare(mask, 0, cv2.CMP_EQ)
    return transform(outside, exact)


def gradient_maps(distance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward differences of a map along x and y, last column / row zero.

    Args:
        distance: (h, w) float32 map.

    Returns:
        (gradient_x, gradient_y), each (h, w) float32.
    """
    gx = np.empty_like(distance)
    gy = np.empty_like(distance)
    np.subtract(distance[:, 1:], distance[:, :-1], out=gx[:, :-1])
    np.subtract(distance[1:, :], distance[:-1, :], out=gy[:-1, :])
    gx[:, -1] = 0.0
    gy[-1, :] = 0.0
    return gx, gy


def chamfer_from_crops(
    silhouette: np.ndarray,
    edges: np.ndarray,
    roi: Roi,
    edges_in_silhouette: bool | None = None,
    exact: bool = True,
) -> ChamferMap:
    """Chamfer map from a silhouette and edges already cropped to ``roi``.

    Args:
        silhouette: (h, w) uint8 or bool with ``(h, w) == roi.shape``, nonzero = person; must
            hold at least one pixel.
        edges: (h, w) uint8 or bool, nonzero = edge; must hold at least one pixel (the
            silhouette boundary is normally part of it).
        roi: where the crop sits in the image.
        edges_in_silhouette: None: check whether the one-transform identity applies (edges in
            the silhouette, its boundary among them). True: the caller guarantees it and that
            both masks are uint8 in {0, 255} (``detect_edges`` with ``band = 0`` does), which
            saves the checks. False: always two transforms.
        exact: Euclidean transforms (True) or the 5 x 5 chamfer mask (``transform``).

    Returns:
        The chamfer map of the crop.
    """
    if silhouette.shape[:2] != roi.shape or edges.shape[:2] != roi.shape:
        raise EvidenceError(
            f"silhouette {silhouette.shape} and edges {edges.shape} must both have the region's "
            f"shape (height, width) = {roi.shape}"
        )
    if edges_in_silhouette is None:
        silhouette = cv2.compare(_as_mask(silhouette, "silhouette"), 0, cv2.CMP_GT)
        edges = cv2.compare(_as_mask(edges, "edges"), 0, cv2.CMP_GT)
        outside = cv2.compare(silhouette, 0, cv2.CMP_EQ)
        edges_in_silhouette = not cv2.countNonZero(cv2.bitwise_and(edges, outside)) and not (
            cv2.countNonZero(cv2.subtract(silhouette_boundary(silhouette), edges))
        )
    if edges_in_silhouette:
        # Edges inside the silhouette (with its boundary): DT(not S) = DT(not E) outside S and
        # 0 inside it, so one transform gives D exactly (module docstring).
        distance = distance_to(edges, exact)
        cv2.add(distance, distance, dst=distance, mask=cv2.compare(silhouette, 0, cv2.CMP_EQ))
    else:
        distance = cv2.add(distance_to(silhouette, exact), distance_to(edges, exact))
    return ChamferMap(roi=roi, distance=distance)


def signed_chamfer_from_crops(
    silhouette: np.ndarray, edges: np.ndarray, roi: Roi, exact: bool = True, compiled: bool = True
) -> ChamferMap:
    """Sub-pixel signed chamfer map from a silhouette and edges already cropped to ``roi``.

    See the module docstring: ``s = 2 DT(not S) - 1.5`` outside the silhouette and
    ``-min(DT(S) - 0.5, DT(not E_in))`` inside it, zero on the outline's pixel edges.

    Args:
        silhouette: (h, w) uint8 or bool with ``(h, w) == roi.shape``, nonzero = person; must
            hold at least one pixel.
        edges: (h, w) uint8 or bool, nonzero = edge (the silhouette boundary may be among them:
            only edges deeper than ``INNER_EDGE_DEPTH`` are used).
        roi: where the crop sits in the image.
        exact: Euclidean transforms (True) or the 5 x 5 chamfer mask (``transform``); the
            mask's distances 1 and 2.1969 / 2.8 classify ``INNER_EDGE_DEPTH`` as the exact
            ones do.
        compiled: with ``exact``, the whole map in one compiled call
            (``tracker.evidence.edt_kernel.signed_map``: equal to the bit, about 2x faster on
            one thread); False: three ``cv2.distanceTransform`` calls, the reference.

    Returns:
        The chamfer map, ``signed=True``.
    """
    if silhouette.shape[:2] != roi.shape or edges.shape[:2] != roi.shape:
        raise EvidenceError(
            f"silhouette {silhouette.shape} and edges {edges.shape} must both have the region's "
            f"shape (height, width) = {roi.shape}"
        )
    inside = cv2.compare(_as_mask(silhouette, "silhouette"), 0, cv2.CMP_GT)
    count = cv2.countNonZero(inside)
    if not count:
        raise EvidenceError("signed chamfer: the silhouette is empty in the region")
    if count == inside.size:
        raise EvidenceError("signed chamfer: the silhouette fills the region: it has no outline")
    if exact and compiled:
        edge_mask = _as_mask(edges, "edges")
        return ChamferMap(roi=roi, distance=signed_map(inside, edge_mask, _INNER_EDGE_DEPTH32), signed=True)
    # the array border is not a feature of distanceTransform: a cut crop border is no outline.
    depth = transform(inside, exact)  # 0 outside
    distance = distance_to(inside, exact)  # 0 inside
    distance *= 2.0
    distance -= 1.5
    deep = cv2.compare(depth, INNER_EDGE_DEPTH, cv2.CMP_GE)
    inner = cv2.bitwise_and(cv2.compare(_as_mask(edges, "edges"), 0, cv2.CMP_GT), deep)
    depth -= 0.5
    if cv2.countNonZero(inner):
        np.minimum(depth, distance_to(inner, exact), out=depth)
    np.negative(depth, out=distance, where=inside > 0)
    return ChamferMap(roi=roi, distance=distance, signed=True)


def compute_chamfer(silhouette: np.ndarray, edges: np.ndarray, roi: Roi | None = None) -> ChamferMap:
    """Chamfer map ``D = DT(not S) + DT(not E)`` of a full-size silhouette and edge image.

    Args:
        silhouette: (H, W) uint8 or bool, nonzero = person.
        edges: (H, W) uint8 or bool, nonzero = edge (include the silhouette boundary, see
            ``silhouette_boundary``).
        roi: compute only inside this region (default: the whole image). Values are exact where
            they are below ``roi.border_distance(image_size)``, see the module docstring.

    Returns:
        The chamfer map.

    Raises:
        EvidenceError: shapes differ, or the silhouette or the edges are empty in the region.
    """
    if silhouette.ndim != 2 or silhouette.shape != edges.shape:
        raise EvidenceError(
            f"silhouette {silhouette.shape} and edges {edges.shape} must be (H, W) images of the same shape"
        )
    height, width = silhouette.shape
    if roi is None:
        roi = Roi(0, 0, width, height)
    elif not (0 <= roi.x0 <= roi.x1 <= width and 0 <= roi.y0 <= roi.y1 <= height):
        raise EvidenceError(f"{roi} does not fit in the {width}x{height} image")
    return chamfer_from_crops(roi.crop(silhouette), roi.crop(edges), roi)


def _as_mask(image: np.ndarray, what: str) -> np.ndarray:
    """uint8 {0, 255} view or copy of a 2-D mask."""
    if image.ndim != 2:
        raise EvidenceError(f"{what} must be a 2-D (h, w) mask, got shape {image.shape}")
    if image.dtype == np.uint8:
        return image
    return np.where(image != 0, np.uint8(255), np.uint8(0))
