"""The image->model direction of the silhouette fit: observed outline pixels pull the nearest
visible model contour point toward them.

The chamfer term (``tracker.fit.terms.ChamferTerm``) pulls every visible model contour point
onto the image's edges, but image silhouette that the model does not cover costs it nothing: a
too-thin model sits happily inside a heavier person, and a limb end the model stops short of is
never reached. This term is the other half of a two-sided chamfer. For every sampled pixel
``u_j`` of a view's observed silhouette outline, with ``x_i(q)`` the nearest visible model contour
point of that view and ``n_i`` its outward image normal (the correspondence and the normal fixed
at each linearisation, as in point-to-plane ICP):

    r_j(q) = n_i . (u_j - x_i(q))   (pixels; > 0: the pixel lies outside the model),
    d r_j / d v = -n_i^T J_I (A + B) J_K,

the Jacobian of ``x_i`` being the extremal-contour Jacobian (the paper's machinery, sliding
included). The distance is taken along the normal, not to the point: the contour is sampled a
few points per generator line, and an outline pixel between two samples lies on the line, not
off it (the point distance would pull every sample along its line, by up to half the spacing).
Its cost is ``weight * sum_j rho(r_j)`` with a Cauchy loss of scale ``scale`` px, and a pixel
farther than ``cutoff`` px from every model point is dropped: a second person, a bag or a
segmenter's halo far from the body does not drag it (the lost-limb search answers a limb that
far away). Outline pixels are sampled along the outline so that a view gives at most
``max_points`` of them; ``weight`` is per pixel, relative to one model contour point of the
chamfer term.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from tracker.contours.extremal import cone_normal_blocks, extremal_contours
from tracker.contours.records import Contours
from tracker.fit.terms import CostTerm, FrameData


@dataclass(frozen=True)
class SilhouetteState:
    """The term at one configuration.

    Attributes:
        model_index: (N,) index in the contours of each matched pixel's model point.
        direction: (N, 2) ``-n_i``: the residual's gradient with respect to ``x_i``.
        r: (N,) signed distances along the normals, pixels.
        weights: (N,) IRLS weights (Cauchy, times ``weight``).
        contours: the contours the correspondences index.
        cost: ``weight * sum_j rho(r_j)``, pixels^2.
        pixels: (N, 2) the matched outline pixels.
    """

    model_index: np.ndarray
    direction: np.ndarray
    r: np.ndarray
    weights: np.ndarray
    contours: Contours
    cost: float
    pixels: np.ndarray


def outline_points(evidence, max_points: int) -> np.ndarray:
    """(N, 2) full-image pixel coordinates of a view's silhouette outline, sampled evenly along
    each outline contour so that N <= ``max_points`` (all of them when fewer); without the
    pixels along ``Evidence.hidden`` (another person in front)."""
    if evidence is None or evidence.empty:
        return np.zeros((0, 2))
    contours, _ = cv2.findContours(evidence.silhouette, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.zeros((0, 2))
    pts = np.concatenate([c.reshape(-1, 2) for c in contours]).astype(float)
    if getattr(evidence, "hidden", None) is not None:  # an occlusion border is not this outline
        near = evidence.hidden_near[pts[:, 1].astype(np.intp), pts[:, 0].astype(np.intp)] > 0
        pts = pts[~near]
        if not len(pts):
            return np.zeros((0, 2))
    step = max(1, int(np.ceil(len(pts) / max_points)))
    return pts[::step] + (evidence.roi.x0, evidence.roi.y0)


class SilhouetteTerm(CostTerm):
    """``weight * sum_j rho(|x_i(q) - u_j|)`` over the sampled outline pixels of every view
    (module docstring).

    Args:
        body, rig: the model and the cameras (the evidence's order).
        options: the solver's settings (``SolverOptions``: samples per line, sliding; and
            ``silhouette_weight``, ``silhouette_scale`` px, ``silhouette_cutoff`` px,
            ``silhouette_points`` per view).
    """

    def __init__(self, body, rig, options):
        self.body, self.rig, self.options = body, rig, options
        self._outlines: tuple[int, list[np.ndarray]] | None = None

    def outlines(self, frame: FrameData) -> list[np.ndarray]:
        """Per camera, the sampled outline pixels of the frame (computed once per frame)."""
        if self._outlines is None or self._outlines[0] != id(frame.evidence):
            pts = [outline_points(ev, self.options.silhouette_points) for ev in frame.evidence]
            self._outlines = (id(frame.evidence), pts)
        return self._outlines[1]

    def linearize(self, q: np.ndarray, frame: FrameData, held=None, shared=None) -> SilhouetteState:
        o = self.options
        con = (shared or {}).get("contours")
        if con is None:
            con = extremal_contours(self.body, q, self.rig, samples_per_line=o.samples_per_line,
                                    sliding=o.sliding, visibility=o.visibility)  # fmt: skip
        index, matched = [], []
        for j, pixels in enumerate(self.outlines(frame)):
            if not len(pixels):
                continue
            mine = np.flatnonzero(con.visible & (con.camera == j))
            if not len(mine):
                continue
            d, k = cKDTree(con.points[mine]).query(pixels, distance_upper_bound=o.silhouette_cutoff)
            ok = np.isfinite(d)
            index.append(mine[k[ok]])
            matched.append(pixels[ok])
        if not index:
            empty = np.zeros(0)
            return SilhouetteState(
                np.zeros(0, int), np.zeros((0, 2)), empty, empty, con, 0.0, np.zeros((0, 2))
            )
        idx, pix = np.concatenate(index), np.concatenate(matched)
        normal = con.normals[idx]
        r = np.einsum("ni,ni->n", normal, pix - con.points[idx])
        s2 = o.silhouette_scale**2
        w = o.silhouette_weight
        cost = float(w * np.sum(0.5 * s2 * np.log1p(r * r / s2)))
        weights = w / (1.0 + r * r / s2)
        return SilhouetteState(idx, -normal, r, weights, con, cost, pix)

    def add_normal_equations(self, state: SilhouetteState, H: np.ndarray, g: np.ndarray) -> None:
        if not len(state.r):
            return
        con = state.contours
        C = len(self.body.cones)
        Hc, bc = cone_normal_blocks(
            state.model_index, state.direction, con.local_jacobian, con.cone, state.weights, state.r, C
        )
        J = con.cone_jacobians.reshape(C * 6, -1)
        H += J.T @ np.matmul(Hc, con.cone_jacobians).reshape(C * 6, -1)
        g += J.T @ bc.reshape(-1)
