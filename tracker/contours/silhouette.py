"""Model silhouettes of the body, drawn in closed form, and their disagreement with observed ones.

The lost-limb search (``tracker.fit.limbs``) scores its samples with it. A truncated cone is
convex, so its image (in front of a pinhole camera) is the convex hull of its two projected end
ellipses, drawn by ``tracker.contours.silhouette_kernel.fill_convex`` from vertices at 1/16 pixel precision,
with the count of a sample's pixels in the same compiled call (``compiled_fill=False``:
``cv2.fillConvexPoly``). Lens distortion is applied
to the hull's points (the hull's edges between them are straight, a sub-pixel error on these
sizes).
"""

from __future__ import annotations

import weakref

import cv2
import numpy as np
import pinocchio as pin

from tracker.body.body import Body, placements
from tracker.camera.camera import MIN_DEPTH as CAMERA_MIN_DEPTH
from tracker.camera.rig import Rig
from tracker.contours.silhouette_kernel import count_gain, draw_hulls, place_rings, ring_pixels, score_hulls

#: per body, per points per ellipse: the (C, 2 n, 3) end-ellipse points (the frame loop builds
#: a silhouette model every frame; the cones' shapes do not change within a body)
_RINGS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def end_rings(body: Body, ellipse_points: int) -> np.ndarray:
    """(C, 2 n, 3) points of every cone's two end ellipses in its frame, metres (cached)."""
    per_body = _RINGS.setdefault(body, {})
    if ellipse_points not in per_body:
        theta = np.linspace(0.0, 2.0 * np.pi, ellipse_points, endpoint=False)
        rings = []
        for cone in body.cones:
            s = cone.shape
            rings.append(np.concatenate([s.surface(theta, np.full_like(theta, z)) for z in (s.z1, s.z2)]))
        per_body[ellipse_points] = np.stack(rings)
    return per_body[ellipse_points]


_SHIFT = 4  # fractional bits of the hulls' vertices: 1/16 pixel


class SilhouetteModel:
    """Draws the body's silhouette in each view's region of interest and counts disagreement.

    Disagreement of a model silhouette M with the observed O, per view: ``|M \\ dilate(O)| +
    |erode(O) \\ M|`` (model drawn on background, person left uncovered), the dilation and
    erosion by ``tolerance_px``, so that the outline's pixel-level noise counts nothing.

    Args:
        body: the body.
        rig: the cameras, in the order of ``evidence``.
        evidence: per camera an Evidence (or None / empty: the view is skipped).
        tolerance_px: see above, pixels of the compared (scaled) masks.
        ellipse_points: points per projected end ellipse.
        scale: masks are drawn and compared at this fraction of the evidence's resolution.
        min_rows: per view, the scale is raised (up to 1) so that the whole image would have at
            least this many rows.
        compiled_fill: draw with ``tracker.contours.silhouette_kernel.fill_convex`` and score a sample in one compiled
            call (``score_hulls``; the default); False: ``cv2.fillConvexPoly`` per cone and view.
    """

    def __init__(
        self,
        body: Body,
        rig: Rig,
        evidence: list,
        tolerance_px: int = 1,
        ellipse_points: int = 12,
        scale: float = 1.0,
        min_rows: int = 0,
        compiled_fill: bool = True,
    ):
        self.body = body
        self.compiled_fill = bool(compiled_fill)
        self.rig = rig
        self.scale = float(scale)
        self.views = [(j, ev) for j, ev in enumerate(evidence) if ev is not None and not ev.empty]
        self.observed = []  # per view (h', w') uint8 {0, 1}: scaled, padded on cut sides
        self._maps = []  # per view (x0, y0, sx, sy, pad_left, pad_top): image -> mask pixels
        hidden = []  # per view, where a nearer person is (``Evidence.hidden``), as ``observed``
        for _, ev in self.views:
            mask = (ev.silhouette > 0).astype(np.uint8)
            h, w = mask.shape
            scale = min(1.0, max(self.scale, min_rows / ev.image_size[1]))
            size = (max(1, round(w * scale)), max(1, round(h * scale)))
            if size != (w, h):
                mask = (cv2.resize(mask * 255, size, interpolation=cv2.INTER_AREA) >= 128).astype(np.uint8)
            # A region cut inside the image (its silhouette does not reach the cut: the builder
            # grows it until it does not) has background beyond the cut: pad those sides, so a
            # limb drawn past them is charged as on background, not lost off the canvas.
            pad = max(size) // 4
            width, height = ev.image_size
            left, top = pad * (ev.roi.x0 > 0), pad * (ev.roi.y0 > 0)
            right, bottom = pad * (ev.roi.x1 < width), pad * (ev.roi.y1 < height)
            mask = cv2.copyMakeBorder(mask, top, bottom, left, right, cv2.BORDER_CONSTANT, value=0)
            self.observed.append(mask)
            if getattr(ev, "hidden", None) is not None:
                near = (ev.hidden_near > 0).astype(np.uint8)
                if size != (w, h):
                    near = cv2.resize(near, size, interpolation=cv2.INTER_NEAREST)
                hidden.append(cv2.copyMakeBorder(near, top, bottom, left, right, cv2.BORDER_CONSTANT, value=0))
            else:
                hidden.append(None)
            self._maps.append((ev.roi.x0, ev.roi.y0, size[0] / w, size[1] / h, left, top))
        self.area = sum(int(cv2.countNonZero(o)) for o in self.observed)
        size = 2 * max(int(tolerance_px), 0) + 1
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
        self._outside = [1 - cv2.dilate(o, kernel) for o in self.observed]  # surely background
        for v, near in enumerate(hidden):  # behind a nearer person: the model may lie there
            if near is not None:
                self._outside[v] = self._outside[v] * (1 - near)
        self._inside = [cv2.erode(o, kernel, borderValue=1) for o in self.observed]  # surely person
        self._rings = end_rings(body, ellipse_points)  # (C, 2n, 3) in the cone frames
        cams = [rig.cameras[j] for j, _ in self.views]
        self._cams = (
            np.array([c.R for c in cams], float).reshape(-1, 3, 3),
            np.array([c.t for c in cams], float).reshape(-1, 3),
            np.array([(c.K[0, 0], c.K[1, 1], c.K[0, 2], c.K[1, 2]) for c in cams], float).reshape(-1, 4),
            np.array([c.dist for c in cams], float).reshape(-1, 5),
            np.array([c.has_distortion for c in cams], bool),
            np.array(self._maps, float).reshape(-1, 6),
        )

    def _pixels(self, q: np.ndarray, cones: list[int]):
        """Fixed-point canvas hulls (V, K, 2n + 1, 2), their vertex counts (V, K) (0: not drawn)
        and boxes (V, 4) of ``cones`` at q (``tracker.contours.silhouette_kernel.ring_pixels``). Only those cones' frames are
        placed (forward kinematics, then their frame placements)."""
        m, d = self.body.model, self.body.data
        pin.forwardKinematics(m, d, q)
        frames = self.body.cone_frame_ids
        rotations, translations = placements([pin.updateFramePlacement(m, d, frames[c]) for c in cones])
        world = place_rings(self._rings, np.asarray(cones, np.int64), rotations, translations)
        # a cone through the camera plane has no convex image: not drawn
        return ring_pixels(world, *self._cams, CAMERA_MIN_DEPTH, _SHIFT)

    def draw(self, q: np.ndarray, cones=None, base: list[np.ndarray] | None = None) -> list[np.ndarray]:
        """Per view, the uint8 {0, 1} silhouette of the given cones (default: all) at q, on the
        canvas of ``observed``, drawn over a copy of ``base`` (per view masks) when given."""
        cones = list(range(len(self.body.cones))) if cones is None else list(cones)
        hulls, counts, _ = self._pixels(q, cones)
        out = []
        for v, obs in enumerate(self.observed):
            mask = np.zeros_like(obs) if base is None else base[v].copy()
            if self.compiled_fill:
                draw_hulls(mask, hulls[v], counts[v], 0, 0, _SHIFT)
            else:
                for k, n in enumerate(counts[v]):
                    if n:
                        cv2.fillConvexPoly(mask, hulls[v, k, :n], 1, lineType=cv2.LINE_8, shift=_SHIFT)
            out.append(mask)
        return out

    def gains(self, base: list[np.ndarray]) -> tuple:
        """What drawing more over ``base`` (per view masks) changes: the score of ``base``,
        per view the pixels where a drawn pixel adds (background not covered by ``base``) or
        removes (person not covered by ``base``) one from it (uint8 {0, 1} masks), and those
        masks packed for ``score_over``'s compiled count (None without ``compiled_fill``)."""
        out = []
        for m, outside, inside in zip(base, self._outside, self._inside, strict=True):
            free = 1 - m
            out.append((cv2.bitwise_and(outside, free), cv2.bitwise_and(inside, free)))
        packed = None
        if self.compiled_fill and out:
            shapes = np.array([g.shape for g, _ in out], np.int64)
            offsets = np.concatenate([[0], np.cumsum(shapes[:, 0] * shapes[:, 1])[:-1]]).astype(np.int64)
            flat_out = np.concatenate([g.ravel() for g, _ in out])
            flat_in = np.concatenate([g.ravel() for _, g in out])
            packed = (flat_out, flat_in, shapes, offsets)
        return self.score(base), out, packed

    def score_over(self, q: np.ndarray, cones: list[int], gains) -> int:
        """``score(draw(q, cones, base))`` for the ``gains(base)`` given, without drawing whole
        masks: the cones are drawn on a canvas cut to their box (the same pixels, translated)
        and only that box is counted (with ``compiled_fill``, in one compiled call:
        ``tracker.contours.silhouette_kernel.score_hulls``)."""
        total, per_view, packed = gains
        if not per_view:
            return int(total)
        hulls, counts, box = self._pixels(q, cones)
        if packed is not None:
            return int(total + score_hulls(hulls, counts, box, *packed, _SHIFT))
        for v, (gain_out, gain_in) in enumerate(per_view):
            h, w = gain_out.shape
            x0, y0 = max(int(box[v, 0]), 0), max(int(box[v, 1]), 0)
            x1, y1 = min(int(box[v, 2]), w), min(int(box[v, 3]), h)
            if x1 <= x0 or y1 <= y0:
                continue
            canvas = np.zeros((y1 - y0, x1 - x0), np.uint8)
            offset = np.array([x0, y0], np.int32) << _SHIFT
            for k, n in enumerate(counts[v]):
                if n:
                    cv2.fillConvexPoly(canvas, hulls[v, k, :n] - offset, 1, lineType=cv2.LINE_8, shift=_SHIFT)
            total += count_gain(canvas, gain_out, gain_in, x0, y0)
        return int(total)

    def score(self, masks: list[np.ndarray]) -> int:
        """Disagreement of per-view model masks with the observed silhouettes, pixels."""
        total = 0
        for m, outside, inside in zip(masks, self._outside, self._inside, strict=True):
            total += int(cv2.countNonZero(cv2.bitwise_and(m, outside)))
            total += int(cv2.countNonZero(cv2.subtract(inside, m)))
        return total

    def disagreement(self, q: np.ndarray) -> int:
        """Disagreement of the whole body at q, pixels summed over the views."""
        return self.score(self.draw(q))
