"""Lost limbs: find a limb again from the silhouettes when the chamfer fit has lost it.

The chamfer cost measures model to image only. An arm that falls inside the torso's silhouette
sits on the torso's inner edges at a low cost, while the real arm's outline, outside the model,
pulls on nothing: no local step brings it back (the tracker's "unexplained" flag sees the
outline left over). This module searches instead: per limb, it puts the joints that
shape the limb's silhouette on a grid (first the upper segment's direction, then the rest of
the limb for the best few), scores every sample by how well the body's *silhouette* then
agrees with the observed one, and fits the best few with the frame solver. The score counts
pixels that disagree, ``|M \\ dilate(O)| + |erode(O) \\ M|`` summed over the views (O the
observed silhouette, M the model's, a pixel of tolerance for segmentation noise), which
charges a limb both for covering background and for leaving person pixels uncovered: the
part-aware, two-sided measure the chamfer cost lacks. The samples are a fixed grid, so a
resumed run repeats an unbroken one exactly.

Model silhouettes are drawn in closed form: a truncated cone is convex, so its image (in front
of a pinhole camera) is the convex hull of its two projected end ellipses, drawn with
``cv2.fillConvexPoly`` at 1/16 pixel precision. Lens distortion is applied to the hull's
points (the hull's edges between them are straight, a sub-pixel error on these sizes).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import cv2
import numpy as np
import pinocchio as pin

from tracker.body import Body
from tracker.camera import MIN_DEPTH as CAMERA_MIN_DEPTH
from tracker.camera import Rig
from tracker.errors import OptionError
from tracker.limb_kernel import count_gain, ring_pixels

#: The limbs searched, each named by the joints that shape its silhouette, root first: the
#: first two place the upper segment (upper arm, thigh), the last two fold the rest (the axial
#: spins of nearly round segments change the silhouette too little to search; the fit refines
#: them).
LIMB_JOINTS = {
    "left_arm": ("shoulder_l_flexion", "shoulder_l_abduction", "shoulder_l_rotation", "elbow_l_flexion"),
    "right_arm": ("shoulder_r_flexion", "shoulder_r_abduction", "shoulder_r_rotation", "elbow_r_flexion"),
    "left_leg": ("hip_l_flexion", "hip_l_abduction", "hip_l_rotation", "knee_l_flexion"),
    "right_leg": ("hip_r_flexion", "hip_r_abduction", "hip_r_rotation", "knee_r_flexion"),
}

_SHIFT = 4  # fillConvexPoly fractional bits: 1/16 pixel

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


@dataclass(frozen=True)
class LimbSearchOptions:
    """Settings of the limb search.

    Attributes:
        upper_grid: grid steps over each of the first two joints (the upper segment's
            direction), within their limits.
        lower_grid: grid steps over each of the last two joints, for every kept upper
            candidate.
        upper_keep: upper-segment candidates kept for the second stage.
        refine: best samples per limb fitted with the solver.
        min_gain: the search's pose is kept when it lowers the disagreement by at least this
            fraction.
        tolerance_px: disagreement ignores pixels within this distance of the observed
            silhouette's outline (segmentation noise and the model's rough radii disagree
            there on every frame), pixels of the compared (scaled) masks.
        ellipse_points: points per projected end ellipse.
        scale: the silhouettes are compared at this fraction of the evidence's resolution.
        min_rows: but never with fewer than this many rows for the whole image (at most the
            evidence's resolution): below it the tolerance band swallows a forearm, and a lost
            one no longer counts (at 320x240 and scale 0.5 a lost wrist read 0.8-2.4%, under the
            trigger). 240 leaves 640x480 and larger images at ``scale``.
        done_fraction: the search stops once the disagreement is below this fraction of the
            observed silhouettes' area (nothing left to explain).
        trigger: the tracker searches when a fit's disagreement exceeds this fraction of the
            observed silhouettes' area (or its fit is "unexplained"), and flags the frame
            "mismatch" when it still does afterwards. On the synthetic takes good fits read
            0.3% (median; 99th percentile 2.2%) and every frame lost by more than 30 mm over 3%.
        trigger_rows: on smaller images the trigger is scaled down in proportion to their rows
            (the tallest camera's, as processed), to half of it at half these rows and below: a
            lost limb covers fewer pixels beyond the tolerance band. At 320x240 (trigger 1.5%)
            good fits read 0.04-0.26% and a lost forearm 1.9-2.8%; at 160x120 good fits reach
            0.8%; 640x480 and larger keep ``trigger``.
        limbs: the limbs searched, keys of ``LIMB_JOINTS``.
        prune: refit a limb only when its best sample's disagreement is below the current
            one, the limbs best sample first, and stop a round at the first refit that leaves
            less than ``done_fraction`` unexplained. Off by default: on bench/bench_limbs.py's
            141 induced losses it is 1.5x faster but re-finds 76% of the lost arms instead of
            81% (legs 100% either way; docs/results.md).
    """

    upper_grid: int = 9
    lower_grid: int = 7
    upper_keep: int = 3
    refine: int = 2
    min_gain: float = 0.15
    tolerance_px: int = 1
    ellipse_points: int = 12
    scale: float = 0.5
    min_rows: int = 240
    done_fraction: float = 0.02
    trigger: float = 0.03
    trigger_rows: int = 480
    limbs: tuple[str, ...] = field(default_factory=lambda: tuple(LIMB_JOINTS))
    prune: bool = False

    def __post_init__(self):
        unknown = [limb for limb in self.limbs if limb not in LIMB_JOINTS]
        if unknown:
            raise OptionError("LimbSearchOptions.limbs", f"names among {sorted(LIMB_JOINTS)}", unknown)
        for name in ("upper_grid", "lower_grid", "upper_keep", "refine", "ellipse_points"):
            if getattr(self, name) < 1:
                raise OptionError(f"LimbSearchOptions.{name}", "an integer >= 1", getattr(self, name))
        if not 0 < self.scale <= 1:
            raise OptionError("LimbSearchOptions.scale", "in (0, 1]", self.scale)
        if self.tolerance_px < 0 or self.min_rows < 0:
            raise OptionError("LimbSearchOptions.tolerance_px / min_rows", "integers >= 0",
                              (self.tolerance_px, self.min_rows))  # fmt: skip
        if not 0 <= self.min_gain < 1:
            raise OptionError("LimbSearchOptions.min_gain", "in [0, 1)", self.min_gain)
        if not self.trigger >= 0:
            raise OptionError("LimbSearchOptions.trigger", "a fraction >= 0", self.trigger)
        if not self.trigger_rows >= 1:
            raise OptionError("LimbSearchOptions.trigger_rows", "an integer >= 1", self.trigger_rows)

    def trigger_for(self, rows: int) -> float:
        """The disagreement trigger for images of ``rows`` rows (fraction of the observed area)."""
        return self.trigger * float(np.clip(rows / self.trigger_rows, 0.5, 1.0))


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
    ):
        self.body = body
        self.rig = rig
        self.scale = float(scale)
        self.views = [(j, ev) for j, ev in enumerate(evidence) if ev is not None and not ev.empty]
        self.observed = []  # per view (h', w') uint8 {0, 1}: scaled, padded on cut sides
        self._maps = []  # per view (x0, y0, sx, sy, pad_left, pad_top): image -> mask pixels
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
            self._maps.append((ev.roi.x0, ev.roi.y0, size[0] / w, size[1] / h, left, top))
        self.area = sum(int(cv2.countNonZero(o)) for o in self.observed)
        size = 2 * max(int(tolerance_px), 0) + 1
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
        self._outside = [1 - cv2.dilate(o, kernel) for o in self.observed]  # surely background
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
        and boxes (V, 4) of ``cones`` at q (``tracker.limb_kernel.ring_pixels``). Only those cones' frames are
        placed (forward kinematics, then their frame placements)."""
        m, d = self.body.model, self.body.data
        pin.forwardKinematics(m, d, q)
        world = np.empty((len(cones), self._rings.shape[1], 3))
        for i, c in enumerate(cones):
            M = pin.updateFramePlacement(m, d, int(self.body.cones[c].frame_id))
            world[i] = self._rings[c] @ M.rotation.T + M.translation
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
            for k, n in enumerate(counts[v]):
                if n:
                    cv2.fillConvexPoly(mask, hulls[v, k, :n], 1, lineType=cv2.LINE_8, shift=_SHIFT)
            out.append(mask)
        return out

    def gains(self, base: list[np.ndarray]) -> tuple[int, list[tuple[np.ndarray, np.ndarray]]]:
        """What drawing more over ``base`` (per view masks) changes: the score of ``base`` and,
        per view, the pixels where a drawn pixel adds (background not covered by ``base``) or
        removes (person not covered by ``base``) one from it, uint8 {0, 1} masks."""
        out = []
        for m, outside, inside in zip(base, self._outside, self._inside, strict=True):
            free = 1 - m
            out.append((cv2.bitwise_and(outside, free), cv2.bitwise_and(inside, free)))
        return self.score(base), out

    def score_over(self, q: np.ndarray, cones: list[int], gains) -> int:
        """``score(draw(q, cones, base))`` for the ``gains(base)`` given, without drawing whole
        masks: the cones are drawn on a canvas cut to their box (the same pixels, translated)
        and only that box is counted."""
        total, per_view = gains
        hulls, counts, box = self._pixels(q, cones)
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


def silhouette_model(body: Body, rig: Rig, evidence: list, options: LimbSearchOptions) -> SilhouetteModel:
    """The ``SilhouetteModel`` of a frame's evidence with a search's tolerance, points and scale."""
    return SilhouetteModel(body, rig, evidence, options.tolerance_px, options.ellipse_points, options.scale,
                           options.min_rows)  # fmt: skip


def limb_cones(body: Body, joints: tuple[str, ...]) -> list[int]:
    """Indices of the cones moved by the first of ``joints`` (its kinematic subtree)."""
    model = body.model
    subtree = set(model.subtrees[model.getJointId(joints[0])])
    return [i for i, c in enumerate(body.cones) if model.frames[c.frame_id].parentJoint in subtree]


def _grid(body: Body, index: int, steps: int) -> np.ndarray:
    """``steps`` angles spread over joint ``index``'s range (cell centres), radians."""
    lo, hi = body.lower[index], body.upper[index]
    return lo + (np.arange(steps) + 0.5) * (hi - lo) / steps


def limb_candidates(model: SilhouetteModel, limb: str, q: np.ndarray, options: LimbSearchOptions):
    """(N, nq) configurations of the limb's joints ranked by silhouette disagreement, best first,
    with their disagreements (N,): q with the upper segment on a grid (scored alone: the rest
    of the limb is what its other joints fold), then the lower joints on a grid for each of
    the best upper candidates (scored with the whole limb)."""
    body = model.body
    joints = LIMB_JOINTS[limb]
    index = [7 + body.joint_names.index(n) for n in joints]
    cones = limb_cones(body, joints)
    upper_cone = [c for c in cones if body.model.frames[body.cones[c].frame_id].parentJoint
                  == body.model.getJointId(joints[2])]  # fmt: skip
    rest = model.gains(model.draw(q, [c for c in range(len(body.cones)) if c not in cones]))
    a, b = np.meshgrid(_grid(body, index[0], options.upper_grid), _grid(body, index[1], options.upper_grid))
    uppers = []
    for u, v in zip(a.ravel(), b.ravel(), strict=True):
        qq = q.copy()
        qq[index[0]], qq[index[1]] = u, v
        uppers.append((model.score_over(qq, upper_cone or cones, rest), u, v))
    uppers.sort(key=lambda x: x[0])
    c, d = np.meshgrid(_grid(body, index[2], options.lower_grid), _grid(body, index[3], options.lower_grid))
    qs, scores = [], []
    for _, u, v in uppers[: options.upper_keep]:
        for w, x in zip(c.ravel(), d.ravel(), strict=True):
            qq = q.copy()
            qq[index] = (u, v, w, x)
            qs.append(qq)
            scores.append(model.score_over(qq, cones, rest))
    order = np.argsort(scores, kind="stable")
    return np.array(qs)[order], np.array(scores)[order]


def _best_for_limb(solver, model: SilhouetteModel, candidates: np.ndarray, evidence, options):
    """The best refined fit from the best of the limb's candidates (ranked, best first) and its
    disagreement (None, inf if none)."""
    best, best_score = None, np.inf
    for start in candidates[: options.refine]:
        try:
            with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
                fit = solver.fit(start, evidence)
        except (np.linalg.LinAlgError, FloatingPointError, ValueError):
            continue
        if not (np.all(np.isfinite(fit.q)) and np.isfinite(fit.cost)):
            continue
        score = model.disagreement(fit.q)
        if score < best_score:
            best, best_score = fit, score
    return best, best_score


def search_limbs(
    solver,
    q: np.ndarray,
    evidence: list,
    options: LimbSearchOptions | None = None,
    model: SilhouetteModel | None = None,
):
    """Re-find lost limbs: per limb, grid-sample, score by silhouette disagreement, refit the best.

    Every limb is searched from the current pose and the one that lowers the disagreement most
    is kept (a left arm may also cover a lost right arm's pixels: the best, not the first,
    wins); then the remaining limbs are searched again from there, while one still lowers the
    disagreement by ``min_gain``.

    Args:
        solver: a ``FrameSolver`` (its body and rig are used).
        q: (nq,) the current fit.
        evidence: per camera of the rig, an Evidence or None.
        options: search settings.
        model: the ``SilhouetteModel`` of this evidence with the options' tolerance, points and
            scale (``silhouette_model``), if already built.

    Returns:
        (fit, disagreement_before, disagreement_after, limbs_changed): ``fit`` is the best
        ``FitResult`` found, or None when no limb improved by ``min_gain``.
    """
    options = options or LimbSearchOptions()
    model = model or silhouette_model(solver.body, solver.rig, evidence, options)
    if not model.views:
        return None, 0, 0, ()
    current = solver.body.clip(q)
    before = score = model.disagreement(current)
    best_fit, changed, remaining = None, [], list(options.limbs)
    done = options.done_fraction * model.area
    while remaining and score > done:
        ranked = []  # (best sample's disagreement, limb, candidates)
        for limb in remaining:
            candidates, scores = limb_candidates(model, limb, current, options)
            ranked.append((scores[0] if len(scores) else np.inf, limb, candidates))
        if options.prune:
            # most promising first; a limb whose best sample explains less than now is not refitted
            ranked = [r for r in sorted(ranked, key=lambda r: r[0]) if r[0] < score]
        fit, new_score, limb = None, np.inf, None
        for _, name, candidates in ranked:
            f, s = _best_for_limb(solver, model, candidates, evidence, options)
            if s < new_score:
                fit, new_score, limb = f, s, name
            if options.prune and new_score <= done:
                break
        if fit is None or new_score >= (1.0 - options.min_gain) * score:
            break
        best_fit, score, current = fit, new_score, fit.q
        changed.append(limb)
        remaining.remove(limb)
    return best_fit, before, score, tuple(changed)
