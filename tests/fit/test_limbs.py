"""The lost-limb search: model silhouettes against the ray-cast renderer, re-finding a lost arm,
and the region of interest growing to where a lost limb's image is."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tracker.camera.rig import Rig
from tracker.contours.silhouette_kernel import FILL_PAD
from tracker.evidence import EvidenceOptions, build_evidence
from tracker.fit.limbs import (
    LIMB_JOINTS,
    LimbSearchOptions,
    SilhouetteModel,
    limb_cones,
    search_limbs,
    silhouette_model,
)
from tracker.fit.solver import FrameSolver
from tracker.synth.render import render


def posed(body, **angles):
    q = body.neutral()
    for name, value in angles.items():
        q[7 + body.joint_names.index(name)] = value
    return q


def views(body, q, rig, bbox=None):
    """Evidence of every camera from the rendered silhouette of the body at q."""
    out = []
    for cam in rig.cameras:
        r = render(body, q, cam)
        image = np.clip(255 * r.image, 0, 255).astype(np.uint8)[:, :, ::-1].copy()
        out.append(build_evidence(image, r.mask.astype(np.uint8) * 255, bbox, camera=cam.name))
    return out


@pytest.fixture(scope="module")
def rig4():
    return Rig.ring(4, (320, 240))


def test_limb_cones_are_the_kinematic_subtree_of_the_limb(body):
    names = {
        limb: [body.cones[c].name for c in limb_cones(body, joints)] for limb, joints in LIMB_JOINTS.items()
    }
    assert names["left_arm"] == ["upper_arm_l", "forearm_l", "hand_l"]
    assert names["right_leg"] == ["thigh_r", "shank_r", "foot_r"]


def test_drawn_silhouettes_match_the_ray_cast_renderer(body, rig4):
    """Convex hulls of the projected end ellipses against per-pixel ray casting (independent):
    every disagreeing pixel lies on the rendered outline (within 1 px; the fill also sets the
    pixels within 0.75 px of the polygon along a row, ``tracker.contours.silhouette_kernel.FILL_PAD``, and the hull of 12 points per ellipse cuts the ellipse
    by 3.4% of its radius, < 0.5 px here), IoU > 0.9 on these thin 320 x 240 figures."""
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = body.random_configuration(rng, spread=0.4)
        q[:3] = rng.normal(0, 0.1, 3)
        model = SilhouetteModel(body, rig4, views(body, q, rig4), tolerance_px=0)
        for (j, ev), drawn in zip(model.views, model.draw(q), strict=True):
            truth = ev.silhouette > 0
            ours = drawn > 0
            iou = np.count_nonzero(truth & ours) / np.count_nonzero(truth | ours)
            assert iou > 0.9, (rig4.cameras[j].name, iou)
            outline = cv2.subtract(truth.astype(np.uint8), cv2.erode(truth.astype(np.uint8), None))
            outline |= cv2.dilate(truth.astype(np.uint8), None) - truth.astype(np.uint8)
            near = cv2.distanceTransform((outline == 0).astype(np.uint8), cv2.DIST_L2, 5)
            assert near[truth != ours].max() <= 1.0


def test_disagreement_is_zero_at_the_truth_and_counts_a_moved_arm(body, rig4):
    q = posed(body, shoulder_l_abduction=1.3, elbow_l_flexion=0.4)
    model = SilhouetteModel(body, rig4, views(body, q, rig4))
    assert model.disagreement(q) < 0.005 * model.area
    lowered = posed(body, elbow_l_flexion=0.4)
    assert model.disagreement(lowered) > 0.03 * model.area


@pytest.mark.parametrize("stop_early, prune", [(True, False), (False, False), (True, True), (False, True)])
def test_the_search_finds_an_arm_the_chamfer_fit_cannot(body, rig4, stop_early, prune):
    """The real left arm is raised sideways; the model's hangs at the side. The chamfer fit
    alone stays far (the torso's edges hold the hanging arm); the search brings the wrist
    within 6 cm and names the limb it changed. Not closer: at 320 x 240 in four views other
    arm postures (more flexion and rotation, the clavicle drawn back) draw the same silhouette
    within a pixel, and the solver settles in one of them (its chamfer cost 2.4x the truth's);
    the following frames' fits refine it."""
    truth = posed(body, shoulder_l_abduction=1.4, shoulder_l_flexion=0.3, elbow_l_flexion=0.6)
    lost = posed(body)
    evidence = views(body, truth, rig4)
    solver = FrameSolver(body, rig4)
    wrist = body.keypoint_names.index("LWrist")

    def wrist_error(q):
        return float(np.linalg.norm(body.keypoints(q)[wrist] - body.keypoints(truth)[wrist]))

    alone = solver.fit(lost, evidence)
    assert wrist_error(alone.q) > 0.15
    refits = []
    fit_once = solver.fit

    def counted(*args, **kwargs):
        refits.append(1)
        return fit_once(*args, **kwargs)

    solver.fit = counted
    options = LimbSearchOptions(stop_early=stop_early, prune=prune)
    fit, before, after, changed = search_limbs(solver, alone.q, evidence, options)
    assert fit is not None and changed[0] == "left_arm"
    assert after < 0.5 * before
    assert wrist_error(fit.q) < 0.06
    assert body.within_limits(fit.q)
    # refine fits per limb tried; without the early stop every limb is refitted in the first
    # round; with it the left arm ranks first and explains the silhouettes: one limb's refits
    if stop_early:
        assert after <= options.done_fraction * silhouette_model(body, rig4, evidence, options).area
        assert len(refits) == options.refine
    elif not prune:
        assert len(refits) >= len(options.limbs) * options.refine


def test_the_search_brings_back_an_arm_whose_clavicle_is_knocked_off(body, rig4):
    """The real left shoulder is raised and drawn back (clavicle elevation 0.6, protraction
    -0.3 rad), the arm out sideways; the model's clavicle is knocked the other way (-0.15, 0.3:
    the shoulder 16 cm off), its arm's joint angles right. The chamfer fit alone leaves the
    shoulder 14 cm off; the search without its clavicle stage (``girdle_grid=0``) leaves it more
    than 10 cm off (no arm posture from the wrong shoulder explains the silhouettes: with the
    compiled fill it folds the arm, 448 -> 320 px, the shoulder 12 cm off; with
    ``cv2.fillConvexPoly`` it changed nothing); with it
    (``girdle_grid=3``) the disagreement halves, the wrist comes within 2 cm and the shoulder within
    8 cm. Not closer: the 3 x 3 clavicle grid's steps are 18 and 17 degrees, and the refit
    settles with the clavicle less raised and the upper arm more abducted (199 px of 4 views'
    silhouettes still disagree)."""
    truth = posed(body, clavicle_l_elevation=0.6, clavicle_l_protraction=-0.3, shoulder_l_abduction=1.5,
                  elbow_l_flexion=0.2)  # fmt: skip
    knocked = truth.copy()
    knocked[7 + body.joint_names.index("clavicle_l_elevation")] = -0.15
    knocked[7 + body.joint_names.index("clavicle_l_protraction")] = 0.3
    evidence = views(body, truth, rig4)
    solver = FrameSolver(body, rig4)

    def error(q, name):
        k = body.keypoint_names.index(name)
        return float(np.linalg.norm(body.keypoints(q)[k] - body.keypoints(truth)[k]))

    alone = solver.fit(knocked, evidence)
    assert error(alone.q, "LShoulder") > 0.12
    fit, before, after, _ = search_limbs(solver, alone.q, evidence, LimbSearchOptions(girdle_grid=0))
    assert fit is None or error(fit.q, "LShoulder") > 0.1
    fit, before, after, changed = search_limbs(solver, alone.q, evidence, LimbSearchOptions(girdle_grid=3))
    assert fit is not None and changed[0] == "left_arm"
    assert after < 0.5 * before
    assert error(fit.q, "LWrist") < 0.02
    assert error(fit.q, "LShoulder") < 0.08
    assert body.within_limits(fit.q)


def test_the_clavicle_stage_is_searched_only_with_a_grid(body, rig4):
    """girdle_grid=0 searches the arms' current clavicles only: every candidate keeps them.
    With the grid (``girdle_grid=3``), the best moved clavicle is searched beside them (one upper
    candidate more: 7 x 7 samples). Settings below their minimum are refused."""
    from tracker.errors import OptionError
    from tracker.fit.limbs import LIMB_GIRDLE, limb_candidates

    q = posed(body, shoulder_l_abduction=1.0, clavicle_l_elevation=0.4)
    model = SilhouetteModel(body, rig4, views(body, q, rig4))
    clavicle = [7 + body.joint_names.index(n) for n in LIMB_GIRDLE["left_arm"]]
    off, _ = limb_candidates(model, "left_arm", q, LimbSearchOptions(girdle_grid=0))
    on, _ = limb_candidates(model, "left_arm", q, LimbSearchOptions(girdle_grid=3))
    assert np.all(off[:, clavicle] == q[clavicle])
    assert len(on) == len(off) + 7 * 7
    assert np.any(on[:, clavicle] != q[clavicle])
    with pytest.raises(OptionError, match="girdle_grid"):
        LimbSearchOptions(girdle_grid=-1)
    with pytest.raises(OptionError, match="girdle_keep"):
        LimbSearchOptions(girdle_keep=0)


def test_the_search_moves_no_limb_that_is_right(body, rig4):
    """Slightly off the truth (0.05 rad at three joints), the search may refine the pose but
    must not move any limb away: every keypoint stays within 2 cm of the truth."""
    truth = posed(body, shoulder_r_flexion=0.8, elbow_r_flexion=1.0, hip_l_flexion=0.4)
    near = posed(body, shoulder_r_flexion=0.85, elbow_r_flexion=0.95, hip_l_flexion=0.45)
    evidence = views(body, truth, rig4)
    options = LimbSearchOptions(done_fraction=-1.0)  # search even when little is left to explain
    fit, before, after, _ = search_limbs(FrameSolver(body, rig4), near, evidence, options)
    assert before > 0
    q = near if fit is None else fit.q
    assert np.linalg.norm(body.keypoints(q) - body.keypoints(truth), axis=1).max() < 0.02


def test_drawing_in_a_cropped_region_at_half_scale_lines_up_with_the_observed(body, rig4):
    """A region of interest off the image origin with odd sizes, compared at scale 0.5: at the
    truth the drawn and observed masks agree (disagreement < 1% of the area with the 1 px
    tolerance), as on the whole image, while the body moved by 6 cm (2.6 px at half scale)
    disagrees by > 5%."""
    q = posed(body, shoulder_l_abduction=0.6)
    moved = q.copy()
    moved[1] += 0.06
    cut, full = [], []
    for cam in rig4.cameras:
        r = render(body, q, cam)
        ys, xs = np.nonzero(r.mask)
        box = (xs.min() + 0.3, ys.min() - 0.2, xs.max() - 0.1, ys.max() + 0.4)
        image = np.clip(255 * r.image, 0, 255).astype(np.uint8)
        mask = r.mask.astype(np.uint8) * 255
        cut.append(build_evidence(image, mask, box, camera=cam.name))
        full.append(build_evidence(image, mask, None, camera=cam.name))
    assert all(ev.roi.x0 > 0 and ev.roi.y0 > 0 for ev in cut)
    assert any(ev.roi.width % 2 or ev.roi.height % 2 for ev in cut)
    for evidence in (cut, full):
        model = SilhouetteModel(body, rig4, evidence, tolerance_px=1, scale=0.5)
        assert model.disagreement(q) < 0.01 * model.area
        assert model.disagreement(moved) > 0.05 * model.area


def test_a_limb_drawn_past_the_regions_cut_side_counts_as_on_background(body, rig4):
    """The region ends 20 px beyond the person; a model arm thrown out beyond that cut lies on
    no observed pixel, and must be charged like one drawn on background inside the region."""
    q = posed(body)
    wide = posed(body, shoulder_l_abduction=1.6)
    cam = rig4.cameras[0]
    r = render(body, q, cam)
    image = np.clip(255 * r.image, 0, 255).astype(np.uint8)
    ys, xs = np.nonzero(r.mask)
    box = (float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max()))
    cut = build_evidence(image, r.mask.astype(np.uint8) * 255, box, camera=cam.name)
    full = build_evidence(image, r.mask.astype(np.uint8) * 255, None, camera=cam.name)
    assert cut.roi.width < full.roi.width  # the region is cut inside the image
    in_cut = SilhouetteModel(body, Rig((cam,)), [cut], scale=1.0).disagreement(wide)
    in_full = SilhouetteModel(body, Rig((cam,)), [full], scale=1.0).disagreement(wide)
    assert in_cut > 0.8 * in_full


def test_the_tracker_refinds_a_lost_arm_and_says_so(body, rig4):
    """Tracker.step on evidence of a raised arm from a previous pose with the arm down: the
    frame is tracked (arm found, wrist within 6 cm), noted refound:left_arm, not failed, and
    its silhouette disagreement is reported."""
    from tracker.track.tracker import Tracker

    truth = posed(body, shoulder_l_abduction=1.4, shoulder_l_flexion=0.3, elbow_l_flexion=0.6)
    evidence = {ev.camera: ev for ev in views(body, truth, rig4)}
    out = Tracker(body, rig4, posed(body)).step(0, lambda i, boxes: evidence)
    wrist = body.keypoint_names.index("LWrist")
    assert "refound:left_arm" in out.flags and not out.failed
    assert np.linalg.norm(out.keypoints[wrist] - body.keypoints(truth)[wrist]) < 0.06
    assert 0 <= out.diagnostics()["disagreement"] < 0.03


def test_the_region_of_interest_grows_to_a_limb_outside_the_predicted_box(body, rig4):
    """A box around the model with its arm down cuts off the real raised arm; the region
    grows where the silhouette runs into its cut border until the whole person is inside."""
    truth = posed(body, shoulder_l_abduction=1.5)
    cam = rig4.cameras[0]
    r = render(body, truth, cam)
    mask = r.mask.astype(np.uint8) * 255
    image = np.clip(255 * r.image, 0, 255).astype(np.uint8)
    ys, xs = np.nonzero(render(body, posed(body), cam).mask)
    box = (float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max()))
    fixed = build_evidence(image, mask, box, EvidenceOptions(grow_steps=0))
    grown = build_evidence(image, mask, box)
    assert np.count_nonzero(fixed.silhouette) < np.count_nonzero(mask)  # the arm is cut off
    assert np.count_nonzero(grown.silhouette) == np.count_nonzero(mask)
    assert grown.roi.width * grown.roi.height < 0.6 * mask.size  # grown where cut, not to the full image


def test_unexplained_fraction_matches_exact_distances_to_the_generators(body, rig4):
    """Tracker.unexplained draws the generators 2 x 4 px wide instead of a distance
    transform; against exact point-to-segment distances (dense samples, k-d tree) the fraction
    agrees within 0.02, and it separates a lost arm (raised in the images, hanging in the
    model) from the truth."""
    from scipy.spatial import cKDTree

    from tracker.contours import extremal_contours
    from tracker.evidence.chamfer import silhouette_boundary
    from tracker.track.tracker import Tracker

    truth = posed(body, shoulder_l_abduction=1.4, elbow_l_flexion=0.3)
    evidence = views(body, truth, rig4)
    tracker = Tracker(body, rig4, truth)
    for q in (truth, posed(body)):
        con = extremal_contours(body, q, rig4, samples_per_line=2, sliding=False, visibility=False)
        seg = con.points.reshape(-1, 2, 2)
        ends = np.stack([1.5 * seg[:, 0] - 0.5 * seg[:, 1], 1.5 * seg[:, 1] - 0.5 * seg[:, 0]], axis=1)
        t = np.linspace(0, 1, 200)[None, :, None]
        counts = []
        for j, ev in enumerate(evidence):
            dense = (ends[con.camera[::2] == j, :1] * (1 - t) + ends[con.camera[::2] == j, 1:] * t).reshape(
                -1, 2
            )
            ys, xs = np.nonzero(silhouette_boundary(ev.silhouette))
            d = cKDTree(dense).query(np.column_stack([xs + ev.roi.x0, ys + ev.roi.y0]))[0]
            counts.append((np.count_nonzero(d > 4.0), len(xs)))
        counts.remove(max(counts, key=lambda c: c[0] / c[1]))
        exact = sum(c[0] for c in counts) / sum(c[1] for c in counts)
        assert abs(tracker.unexplained(q, evidence) - exact) < 0.02
    assert tracker.unexplained(truth, evidence) < 0.08 < 0.1 < tracker.unexplained(posed(body), evidence)


def test_region_growth_keeps_the_first_region_and_backs_off_when_growing_fills_it():
    """A person filling most of a crop: growing toward the cut sides would make the region
    "full" (no evidence); the builder keeps the region before that growth. And a grown region
    always contains the first one (where the model's contours are)."""
    from tracker.evidence import Roi

    mask = np.zeros((300, 300), np.uint8)
    mask[:, :200] = 255
    image = np.dstack([mask // 2 + 40] * 3)
    box = (100.0, 80.0, 200.0, 220.0)
    first = Roi.from_bbox(box, 20.0, (300, 300))
    fixed = build_evidence(image, mask, box, EvidenceOptions(grow_steps=0))
    grown = build_evidence(image, mask, box)
    assert not fixed.empty and not grown.empty
    for ev in (fixed, grown):
        assert ev.roi.x0 <= first.x0 and ev.roi.y0 <= first.y0
        assert ev.roi.x1 >= first.x1 and ev.roi.y1 >= first.y1


def _opencv_fill(mask, hull_px16):
    cv2.fillConvexPoly(mask, hull_px16.astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)


def _reference_draw(model, q, cones, base=None, fill=None):
    """SilhouetteModel.draw as it was before the compiled helpers: NumPy projection per view,
    cv2.convexHull, whole masks; ``fill(mask, hull)`` fills a hull given in pixels (default:
    cv2.fillConvexPoly)."""
    R, t = model.body.cone_poses(q)
    world = np.einsum("cij,ckj->cki", R[cones], model._rings[cones]) + t[cones, None, :]
    out = []
    for v, (j, _) in enumerate(model.views):
        cam = model.rig.cameras[j]
        x0, y0, sx, sy, left, top = model._maps[v]
        mask = np.zeros_like(model.observed[v]) if base is None else base[v].copy()
        front = cam.in_front(world).all(axis=1)
        px = cam.project(world) - (x0, y0)
        px = np.rint(((px + 0.5) * (sx, sy) - 0.5 + (left, top)) * 16)
        for k in np.flatnonzero(front & np.all(np.abs(px) < 1e8, axis=(1, 2))):
            hull = cv2.convexHull(px[k].astype(np.int32))[:, 0, :]
            if fill is None:
                _opencv_fill(mask, hull)
            else:
                fill(mask, hull / 16.0)
        out.append(mask)
    return out


def test_compiled_drawing_and_box_scoring_give_the_same_pixels_as_whole_masks(body):
    # distorted cameras, a cropped half-scale region with padding: every mapping is exercised
    from conftest import random_rig

    rng = np.random.default_rng(8)
    rig = random_rig(rng, n=3, size=(320, 240))
    q = body.random_configuration(rng, spread=0.4)
    evidence = views(body, q, rig, bbox=(40, 20, 280, 230))
    model = SilhouetteModel(body, rig, evidence, tolerance_px=1, scale=0.5, compiled_fill=False)
    cones = limb_cones(body, LIMB_JOINTS["right_arm"])
    rest_cones = [c for c in range(len(body.cones)) if c not in cones]
    for _ in range(20):
        qq = body.random_configuration(rng, spread=0.8)
        ours, ref = model.draw(qq), _reference_draw(model, qq, list(range(len(body.cones))))
        assert all(np.array_equal(a, b) for a, b in zip(ours, ref, strict=True))
        rest = model.draw(q, rest_cones)
        expected = model.score(model.draw(qq, cones, rest))
        assert model.score_over(qq, cones, model.gains(rest)) == expected
    assert expected > 0


def _fill_by_half_planes(mask, hull, pad=FILL_PAD):
    """The fill rule of ``tracker.contours.silhouette_kernel.fill_convex``, computed another way: the cross section of
    the polygon at a row's height is where every edge's half-plane holds (not where the edges
    cross the row), widened by ``pad``."""
    h, w = mask.shape
    if len(hull) < 3:
        for x, y in hull:
            i, j = int(np.floor(y + 0.5)), int(np.floor(x + 0.5))
            if 0 <= i < h and 0 <= j < w:
                mask[i, j] = 1
        return
    a, b = hull, np.roll(hull, -1, axis=0)
    orient = np.sign(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]))
    ymin, ymax = hull[:, 1].min(), hull[:, 1].max()
    for i in range(max(int(np.ceil(ymin - pad)), 0), min(int(np.floor(ymax + pad)), h - 1) + 1):
        y = min(max(float(i), ymin), ymax)
        # orient * cross(b - a, (x, y) - a) >= 0 is c1 * x + c0 >= 0 for each edge
        c1 = -orient * (b[:, 1] - a[:, 1])
        c0 = orient * ((b[:, 0] - a[:, 0]) * (y - a[:, 1]) + (b[:, 1] - a[:, 1]) * a[:, 0])
        lo = np.max(-c0[c1 > 0] / c1[c1 > 0], initial=-np.inf)
        hi = np.min(-c0[c1 < 0] / c1[c1 < 0], initial=np.inf)
        if not np.isfinite(lo) or not np.isfinite(hi):  # a horizontal edge at y: its extent
            on = np.isclose(a[:, 1], y) | np.isclose(b[:, 1], y)
            xs = np.concatenate([a[on, 0], b[on, 0]]) if on.any() else np.array([np.nan])
            lo, hi = (min(lo, xs.min()), max(hi, xs.max())) if not np.isfinite(lo) else (lo, hi)
        j0, j1 = max(int(np.ceil(lo - pad)), 0), min(int(np.floor(hi + pad)), w - 1)
        mask[i, j0 : j1 + 1] = 1


def test_the_compiled_fill_draws_its_rule_and_scores_what_it_draws(body):
    """``compiled_fill``: ``fill_convex`` sets the pixels of its rule (computed another way, by
    half-planes), scoring a sample in its box gives the whole masks' score, and the drawn area
    is within 8 % of ``cv2.fillConvexPoly``'s (a pixel along each outline; the silhouettes here are
    ~2,000 px at half scale)."""
    from conftest import random_rig

    rng = np.random.default_rng(8)
    rig = random_rig(rng, n=3, size=(320, 240))
    q = body.random_configuration(rng, spread=0.4)
    evidence = views(body, q, rig, bbox=(40, 20, 280, 230))
    compiled = SilhouetteModel(body, rig, evidence, tolerance_px=1, scale=0.5, compiled_fill=True)
    opencv = SilhouetteModel(body, rig, evidence, tolerance_px=1, scale=0.5, compiled_fill=False)
    cones = limb_cones(body, LIMB_JOINTS["right_arm"])
    rest_cones = [c for c in range(len(body.cones)) if c not in cones]
    for _ in range(20):
        qq = body.random_configuration(rng, spread=0.8)
        ours = compiled.draw(qq)
        ref = _reference_draw(compiled, qq, list(range(len(body.cones))), fill=_fill_by_half_planes)
        # the same rule two ways: equal but where float rounding falls on the other side of a
        # half-pixel bound at a row's end
        assert sum(int(np.count_nonzero(a != b)) for a, b in zip(ours, ref, strict=True)) <= 2
        area, area_cv = sum(int(m.sum()) for m in ours), sum(int(m.sum()) for m in opencv.draw(qq))
        assert abs(area - area_cv) <= 0.08 * max(area_cv, 1)  # ~1 px along the outlines at 0.5 scale
        rest = compiled.draw(q, rest_cones)
        expected = compiled.score(compiled.draw(qq, cones, rest))
        assert compiled.score_over(qq, cones, compiled.gains(rest)) == expected
        # one cone: counted from its pixel runs, without a canvas
        one = compiled.score(compiled.draw(qq, cones[:1], rest))
        assert compiled.score_over(qq, cones[:1], compiled.gains(rest)) == one
    assert expected > 0
