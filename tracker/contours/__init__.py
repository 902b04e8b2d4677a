"""The body as each camera sees it (layer L3): extremal contours, model silhouettes, and their
image Jacobians.

- ``extremal``: ``extremal_contours`` (the paper's contour generators, projected, with occlusion
  and the Jacobian ``J_I (A + B) J_K``) and ``cone_normal_blocks``.
- ``records``: its results, ``Contours`` and ``ContourCounts``.
- ``occlusion``: which contour points other cones hide (bounding spheres, then exact ray casting).
- ``kernel``: the compiled (Numba) contour pass; ``TRACKER_CONTOURS=numpy`` selects the NumPy
  reference in ``extremal``.
- ``autodiff``: the same contours through casadi, to check the analytic Jacobian.
- ``silhouette``: the model's silhouette per view (cones as convex hulls of their projected end
  ellipses), for the lost-limb test and search.
- ``silhouette_kernel``: its compiled rasteriser.

May import: L0-L2 (``errors``, ``util``, ``body``, ``camera``, ``io``). Never
``tracker.evidence``: prediction and measurement stay apart, the fit joins them.
"""

from tracker.contours.extremal import (
    BACKENDS,
    MIN_DEPTH,
    MIN_HALF_ANGLE,
    MIN_LENGTH_PX,
    cone_normal_blocks,
    extremal_contours,
)
from tracker.contours.records import ContourCounts, Contours

__all__ = [
    "BACKENDS",
    "MIN_DEPTH",
    "MIN_HALF_ANGLE",
    "MIN_LENGTH_PX",
    "ContourCounts",
    "Contours",
    "cone_normal_blocks",
    "extremal_contours",
]
