"""The fit's chamfer residuals of every view in one compiled call.

Per evaluation the solver samples each camera's chamfer map at that camera's contour points,
keeps the points that are visible and on a map, and takes the robust loss and its IRLS weights
(``tracker.fit.solver.FrameSolver.evaluate``). Done view by view with NumPy that is ~15 calls and
~100 array operations, a fifth of an evaluation's time, with the GIL held. ``chamfer_residuals``
does it in one pass: ``tracker.evidence.sampling.bilinear_at`` per point (the sampler's own
arithmetic) and the loss of ``tracker.evidence.robust`` with the same operations in the same
order, so its values are those of the NumPy path to the bit (``tests/fit/test_residual_kernel.py``);
the sums stay with NumPy.

``ViewMaps`` holds what it reads of a frame's evidence, made once per fit.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from tracker.evidence.sampling import bilinear_at

#: Loss codes of ``chamfer_residuals`` (``SolverOptions.loss``).
LOSS_CODES = {"huber": 0, "truncated": 1, "l2": 2}

_NO_MAP = np.zeros((2, 2), np.float32)  # the map of a view without evidence (never read)


class ViewMaps(NamedTuple):
    """A frame's chamfer maps as ``chamfer_residuals`` reads them.

    Attributes:
        maps: per camera of the rig, its (h, w) float32 C-contiguous map (a 2 x 2 stand-in
            for a view without evidence).
        offsets: (N, 2) float64 image position (x0, y0) of each map's element [0, 0], pixels.
        present: (N,) bool, the view has evidence.
    """

    maps: tuple
    offsets: np.ndarray
    present: np.ndarray

    @classmethod
    def of(cls, evidence: list) -> ViewMaps | None:
        """The maps of ``evidence`` (per camera an Evidence, or None / an empty one); None
        when a map is not a C-contiguous float32 (h >= 2, w >= 2) array (the caller then
        samples view by view)."""
        maps, offsets, present = [], [], []
        for ev in evidence:
            chamfer = None if ev is None or getattr(ev, "empty", True) else ev.chamfer
            if chamfer is None:
                maps.append(_NO_MAP)
                offsets.append((0.0, 0.0))
                present.append(False)
                continue
            field = chamfer.distance
            if not (
                isinstance(field, np.ndarray)
                and field.dtype == np.float32
                and field.ndim == 2
                and field.flags.c_contiguous
                and min(field.shape) >= 2
            ):
                return None
            maps.append(field)
            offsets.append((float(chamfer.roi.offset[0]), float(chamfer.roi.offset[1])))
            present.append(True)
        if not maps:
            return None
        return cls(tuple(maps), np.array(offsets, float).reshape(-1, 2), np.array(present, bool))


@njit(cache=True, nogil=True)
def chamfer_residuals(points, camera, visible, maps, offsets, present, loss, scale):
    """The used points' residuals, gradients, weights and losses, for all views at once.

    Args:
        points: (M, 2) contour points, image pixels; camera: (M,) int64 their camera;
            visible: (M,) bool (``Contours.visible``).
        maps, offsets, present: ``ViewMaps``'s fields.
        loss: ``LOSS_CODES`` value; scale: the loss's scale, pixels.

    Returns:
        used (M,) bool (visible, of a view with evidence, and on its map), and at the used
        points in order: r (U,) chamfer values, grad (U, 2), weights (U,), losses (U,).
    """
    m = points.shape[0]
    used = np.zeros(m, np.bool_)
    r_all = np.empty(m)
    g_all = np.empty((m, 2))
    n = 0
    for k in range(m):
        j = camera[k]
        if not (visible[k] and present[j]):
            continue
        value, gx, gy, ok = bilinear_at(maps[j], offsets[j, 0], offsets[j, 1], points[k, 0], points[k, 1])
        if not ok:
            continue
        used[k] = True
        r_all[n] = value
        g_all[n, 0] = gx
        g_all[n, 1] = gy
        n += 1
    r = r_all[:n].copy()
    grad = g_all[:n].copy()
    weights = np.empty(n)
    losses = np.empty(n)
    for u in range(n):
        a = abs(r[u])
        if loss == 0:  # robust.huber_loss / huber_weights
            if a <= scale:
                losses[u] = 0.5 * a * a
                weights[u] = 1.0
            else:
                losses[u] = scale * (a - 0.5 * scale)
                weights[u] = scale / a
            if np.isnan(losses[u]):
                losses[u] = np.inf
            if not np.isfinite(a):
                weights[u] = 0.0
        elif loss == 1:  # robust.truncated_quadratic_loss / _weights
            if a <= scale:
                losses[u] = 0.5 * (a * a)
                weights[u] = 1.0
            else:
                losses[u] = 0.5 * (scale * scale)
                weights[u] = 0.0
        else:  # l2
            losses[u] = 0.5 * r[u] * r[u]
            weights[u] = 1.0
    return used, r, grad, weights, losses
