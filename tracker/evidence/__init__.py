"""Image evidence: silhouettes, edges, chamfer maps and their sampling (the paper's section 3).

It turns images into maps and reads no files: a take's frames are decoded by
``tracker.io.frames`` (``tracker.io.take.open_take``). Modules, one concept each:

- ``silhouette``: silhouette settings, precomputed masks and mask clean-up.
- ``background``: background models (Gaussian, MOG2/KNN), shadow suppression, temporal median.
- ``edges``: Canny inside the (optionally dilated) silhouette plus the silhouette boundary.
- ``roi``: the region of interest around the predicted body box.
- ``chamfer``: the sub-pixel signed map (default) or the paper's ``D = DT(not S) + DT(not E)``,
  and their gradient maps.
- ``sampling``: bilinear value and exact gradient at sub-pixel points.
- ``robust``: Huber and truncated-quadratic IRLS weights.
- ``evidence``: the ``Evidence`` of a view, its settings (``EvidenceOptions``), the predicted box
  (``BBox``) and the frame loop's evidence callback (``EvidenceFn``).
- ``builder``: the builders that make it from raw images (``build_evidence``,
  ``EvidenceBuilder``).
- ``lookahead``: the next frame's evidence built beside the fit (a thread); ``server``: the
  same in another process.
- ``segmenter``: the learned person segmenter (masks and 2-D keypoints); ``segmented``: the
  evidence from its masks; ``keypoints2d``: one view's detected keypoints.
- ``edt_kernel``, ``segment_kernel``: compiled distance transforms and background test.

May import: L0-L2 (``errors``, ``util``, ``body``, ``camera``, ``io``). Never
``tracker.contours``.
"""

from tracker.evidence.background import (
    BackgroundModel,
    GaussianBackground,
    OpenCVBackground,
    temporal_median,
)
from tracker.evidence.builder import EvidenceBuilder, build_evidence
from tracker.evidence.chamfer import (
    ChamferMap,
    chamfer_from_crops,
    compute_chamfer,
    distance_to,
    gradient_maps,
    signed_chamfer_from_crops,
    silhouette_boundary,
)
from tracker.evidence.edges import EdgeOptions, detect_edges, to_grey
from tracker.evidence.evidence import BBox, Evidence, EvidenceOptions
from tracker.evidence.robust import (
    huber_loss,
    huber_weights,
    truncated_quadratic_loss,
    truncated_quadratic_weights,
)
from tracker.evidence.roi import Roi
from tracker.evidence.sampling import (
    OUTSIDE_DISTANCE,
    ChamferSamples,
    inside_image,
    sample,
    sample_map,
)
from tracker.evidence.silhouette import (
    SilhouetteOptions,
    clean_mask,
    mask_silhouette,
    remove_small_blobs,
)

__all__ = [
    "OUTSIDE_DISTANCE",
    "BBox",
    "BackgroundModel",
    "ChamferMap",
    "ChamferSamples",
    "EdgeOptions",
    "Evidence",
    "EvidenceBuilder",
    "EvidenceOptions",
    "GaussianBackground",
    "OpenCVBackground",
    "Roi",
    "SilhouetteOptions",
    "build_evidence",
    "chamfer_from_crops",
    "clean_mask",
    "compute_chamfer",
    "signed_chamfer_from_crops",
    "detect_edges",
    "distance_to",
    "gradient_maps",
    "huber_loss",
    "huber_weights",
    "inside_image",
    "mask_silhouette",
    "remove_small_blobs",
    "sample",
    "sample_map",
    "silhouette_boundary",
    "temporal_median",
    "to_grey",
    "truncated_quadratic_loss",
    "truncated_quadratic_weights",
]
