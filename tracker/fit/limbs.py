"""Lost limbs: find a limb again from the silhouettes when the chamfer fit has lost it.

The chamfer cost measures model to image only. An arm that falls inside the torso's silhouette
sits on the torso's inner edges at a low cost, while the real arm's outline, outside the model,
pulls on nothing: no local step brings it back (the tracker's "unexplained" flag sees the
outline left over). This module searches instead: per limb, it puts the joints that
shape the limb's silhouette on a grid (first the upper segment's direction; for an arm, its
clavicle, which places the shoulder, for the best few; then the rest of the limb), scores every sample by how well the body's *silhouette* then
agrees with the observed one, and fits the best few with the frame solver. The score counts
pixels that disagree, ``|M \\ dilate(O)| + |erode(O) \\ M|`` summed over the views (O the
observed silhouette, M the model's, a pixel of tolerance for segmentation noise), which
charges a limb both for covering background and for leaving person pixels uncovered: the
part-aware, two-sided measure the chamfer cost lacks. The samples are a fixed grid, so a
resumed run repeats an unbroken one exactly.

Model silhouettes are drawn in closed form (``tracker.contours.silhouette``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tracker.body.body import Body
from tracker.camera.rig import Rig
from tracker.contours.silhouette import SilhouetteModel
from tracker.errors import OptionError

__all__ = ["LIMB_JOINTS", "LimbSearchOptions", "SilhouetteModel", "limb_candidates", "limb_cones",
           "search_limbs", "silhouette_model"]  # fmt: skip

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

#: The joints that place a limb's root (the shoulder's centre: the clavicle's elevation and
#: protraction), searched for the best upper-segment candidates when ``girdle_grid`` is set.
#: The clavicle's own cone lies inside the torso's silhouette: only the arm it carries shows it.
LIMB_GIRDLE = {
    "left_arm": ("clavicle_l_elevation", "clavicle_l_protraction"),
    "right_arm": ("clavicle_r_elevation", "clavicle_r_protraction"),
}


@dataclass(frozen=True)
class LimbSearchOptions:
    """Settings of the limb search.

    Attributes:
        upper_grid: grid steps over each of the first two joints (the upper segment's
            direction), within their limits.
        lower_grid: grid steps over each of the last two joints, for every kept upper
            candidate.
        upper_keep: upper-segment candidates kept for the second stage.
        girdle_grid: grid steps over each of the limb's root joints (``LIMB_GIRDLE``: the
            clavicle's elevation and protraction) for every kept upper candidate. 0 (the
            default): the root is not searched. 3 (steps of 18 and 17 degrees) re-finds a
            knocked-off clavicle (tests/fit/test_limbs.py) and brings the capsule takes of
            bench_calibrate.py from 24.3 / 25.0 to 21.8 / 24.1 mm, but it is 13-20 % slower
            and fragile on the run clip: with the 5 x 5 distances or the compiled fill, a
            small change of the silhouettes, it re-finds the right arm with a wrong shoulder
            there (MPJPE 8.6-8.8 against 5.1-5.9 mm; docs/results.md).
        girdle_keep: of these, the best go to the second stage too, beside the
            ``upper_keep`` candidates with the current root (7 x 7 more samples each).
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
        compiled_fill: draw the model silhouettes with ``tracker.contours.silhouette_kernel.fill_convex`` and score
            a sample in one compiled call (default), instead of ``cv2.fillConvexPoly`` per cone
            and view (False; about a pixel differs along each outline). On bench_limbs.py's 104
            induced losses: the same legs and 0.80 against 0.81 of the arms found, in 103 ms
            per search instead of 150; the shared clips' MPJPE within 0.3 mm (punch 5.29
            against 5.01, the others equal); the real take's figures unchanged. With the
            clavicle stage on, the run clip then re-found its right arm with a wrong shoulder
            (8.6 against 5.9 mm): one reason that stage is off (docs/results.md).
        limbs: the limbs searched, keys of ``LIMB_JOINTS``.
        stop_early: refit the limbs in the order of their best sample (best first) and stop
            a round at the first refit that leaves at most ``done_fraction`` unexplained
            (default); False: refit every limb and keep the best. On bench/bench_limbs.py's
            141 induced losses both re-find 81% of the lost arms and 100% of the legs, the
            early stop in 67 instead of 101 ms per search (median); on the shared clips the
            searches take 73 / 62 / 117 ms instead of 102 / 97 / 136 (run, kick, punch), with
            the same MPJPE on run and punch and 7.34 against 7.55 mm on kick
            (docs/results.md, the lost-limb search).
        prune: refit a limb only when its best sample's disagreement is below the current
            one. Off by default: with ``stop_early`` it is as fast (67 ms) but re-finds 78% of
            the lost arms instead of 81%: a sample that scores worse than the current pose
            still refits to the lost arm (docs/results.md).
    """

    upper_grid: int = 9
    lower_grid: int = 7
    upper_keep: int = 3
    girdle_grid: int = 0
    girdle_keep: int = 1
    compiled_fill: bool = True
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
    stop_early: bool = True
    prune: bool = False

    def __post_init__(self):
        unknown = [limb for limb in self.limbs if limb not in LIMB_JOINTS]
        if unknown:
            raise OptionError("LimbSearchOptions.limbs", f"names among {sorted(LIMB_JOINTS)}", unknown)
        for name in ("upper_grid", "lower_grid", "upper_keep", "girdle_keep", "refine", "ellipse_points"):
            if getattr(self, name) < 1:
                raise OptionError(f"LimbSearchOptions.{name}", "an integer >= 1", getattr(self, name))
        if self.girdle_grid < 0:
            raise OptionError("LimbSearchOptions.girdle_grid", "an integer >= 0", self.girdle_grid)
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


def silhouette_model(body: Body, rig: Rig, evidence: list, options: LimbSearchOptions) -> SilhouetteModel:
    """The ``SilhouetteModel`` of a frame's evidence with a search's tolerance, points and scale."""
    return SilhouetteModel(body, rig, evidence, options.tolerance_px, options.ellipse_points, options.scale,
                           options.min_rows, options.compiled_fill)  # fmt: skip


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
    of the limb is what its other joints fold); with ``girdle_grid``, the limb's root
    (``LIMB_GIRDLE``) on a grid for each of the best upper candidates (the upper segment scored
    again); then the lower joints on a grid for each of the best upper candidates (scored with
    the whole limb)."""
    body = model.body
    joints = LIMB_JOINTS[limb]
    index = [7 + body.joint_names.index(n) for n in joints]
    cones = limb_cones(body, joints)
    upper_cone = [c for c in cones if body.model.frames[body.cones[c].frame_id].parentJoint
                  == body.model.getJointId(joints[2])]  # fmt: skip
    # the root's own cone (a clavicle) stays drawn where it was: it lies inside the torso's image
    rest = model.gains(model.draw(q, [c for c in range(len(body.cones)) if c not in cones]))
    a, b = np.meshgrid(_grid(body, index[0], options.upper_grid), _grid(body, index[1], options.upper_grid))
    uppers = []  # (score, q)
    for u, v in zip(a.ravel(), b.ravel(), strict=True):
        qq = q.copy()
        qq[index[0]], qq[index[1]] = u, v
        uppers.append((model.score_over(qq, upper_cone or cones, rest), qq))
    uppers.sort(key=lambda x: x[0])
    uppers = uppers[: options.upper_keep]
    if options.girdle_grid and limb in LIMB_GIRDLE:
        root = [7 + body.joint_names.index(n) for n in LIMB_GIRDLE[limb]]
        e, f = np.meshgrid(
            _grid(body, root[0], options.girdle_grid), _grid(body, root[1], options.girdle_grid)
        )
        rooted = []
        for _, qu in uppers:
            for u, v in zip(e.ravel(), f.ravel(), strict=True):
                qq = qu.copy()
                qq[root[0]], qq[root[1]] = u, v
                rooted.append((model.score_over(qq, upper_cone or cones, rest), qq))
        # beside the current root's candidates, not instead: the upper segment's score alone
        # cannot tell a moved root from a moved segment (competing for the same places, one
        # moved an arm that was right: tests/fit/test_limbs.py), the whole limb's can
        uppers = uppers + sorted(rooted, key=lambda x: x[0])[: options.girdle_keep]
    c, d = np.meshgrid(_grid(body, index[2], options.lower_grid), _grid(body, index[3], options.lower_grid))
    qs, scores = [], []
    for _, qu in uppers:
        for w, x in zip(c.ravel(), d.ravel(), strict=True):
            qq = qu.copy()
            qq[index[2]], qq[index[3]] = w, x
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

    Every limb is sampled from the current pose and refitted, and the one whose refit lowers
    the disagreement most is kept (a left arm may also cover a lost right arm's pixels: the
    best, not the first, wins); with ``options.stop_early`` the limbs are refitted best sample
    first and the round ends at the first refit that leaves at most ``done_fraction`` of the
    observed area unexplained (it is then the best so far). Then the remaining limbs are
    searched again from there, while one still lowers the disagreement by ``min_gain``.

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
        if options.stop_early:  # most promising first
            ranked.sort(key=lambda r: r[0])
        if options.prune:  # a limb whose best sample explains less than now is not refitted
            ranked = [r for r in ranked if r[0] < score]
        fit, new_score, limb = None, np.inf, None
        for _, name, candidates in ranked:
            f, s = _best_for_limb(solver, model, candidates, evidence, options)
            if s < new_score:
                fit, new_score, limb = f, s, name
            if options.stop_early and new_score <= done:
                break
        if fit is None or new_score >= (1.0 - options.min_gain) * score:
            break
        best_fit, score, current = fit, new_score, fit.q
        changed.append(limb)
        remaining.remove(limb)
    return best_fit, before, score, tuple(changed)
