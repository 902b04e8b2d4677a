"""The depth order between people and what it takes out of a person's evidence."""

from dataclasses import replace

import numpy as np
import pytest

from tracker.body import Body
from tracker.camera.rig import Rig
from tracker.contours.depth_order import body_depth, nearer_others
from tracker.errors import OptionError
from tracker.evidence.evidence import EvidenceOptions
from tracker.fit.solver import FrameSolver, SolverOptions
from tracker.track.people import PeopleOptions, PeopleStep, person_evidence
from tracker.track.tracker import Tracker

SIZE = (160, 120)


@pytest.fixture(scope="module")
def scene():
    """One camera on the x axis looking at the origin; body A 1 m nearer than body B, 0.15 m to
    its side: A hides part of B."""
    body = Body.from_urdf()
    rig = Rig.ring(3, SIZE)
    near, far = body.neutral(), body.neutral()
    near[0], far[0], far[1] = 1.0, -0.0, 0.15  # cam0 sits at +x
    return body, rig, near, far


def test_the_nearer_body_hides_the_farther_where_they_overlap(scene):
    body, rig, near, far = scene
    cam = rig.cameras[0]
    depths = [body_depth(body, near, cam), body_depth(body, far, cam)]
    both = np.isfinite(depths[0]) & np.isfinite(depths[1])
    assert both.sum() > 100  # they overlap in this view
    assert np.all(depths[0][both] < depths[1][both])  # A is 1 m nearer
    behind = nearer_others(depths, 1, grow_px=0)
    front = nearer_others(depths, 0, grow_px=0)
    assert behind[both].all()  # B's overlapped pixels are A's
    assert not front[both].any()  # A keeps them
    # A has no depth where only B is drawn: B's pixels count as in front of A there
    only_b = np.isfinite(depths[1]) & ~np.isfinite(depths[0])
    assert front[only_b].all() and not behind[only_b].any()


def test_a_person_behind_gets_no_overlapped_pixel_and_its_points_there_do_not_count(scene):
    body, rig, near, far = scene
    cam = rig.cameras[0]
    depths = [[body_depth(body, q, c) for c in rig.cameras] for q in (near, far)]
    union = (np.isfinite(depths[0][0]) | np.isfinite(depths[1][0])).astype(np.uint8) * 255
    image = np.full((SIZE[1], SIZE[0]), 90, np.uint8)
    image[union > 0] = 200
    hidden = nearer_others([depths[0][0], depths[1][0]], 1, grow_px=3)
    ev = person_evidence(image, union, hidden, None, EvidenceOptions(), cam.name)
    assert ev.hidden is not None and not (ev.full("silhouette")[hidden] > 0).any()
    solver = FrameSolver(body, rig, SolverOptions(compiled_residuals=False))
    frame = solver.frame_data([ev, None, None], far)
    shown = solver.chamfer_term.linearize(far, frame)
    everything = replace(ev, hidden=np.ones_like(ev.hidden))
    none = solver.chamfer_term.linearize(far, solver.frame_data([everything, None, None], far))
    assert shown.used.sum() > 20 and none.used.sum() == 0
    on_hidden = shown.contours.camera == 0
    hit = ev.hidden_at(shown.contours.points[on_hidden])
    assert hit.any() and not shown.used[on_hidden][hit].any()


def test_a_tracked_person_drawn_on_empty_images_is_seen_in_no_view(scene):
    body, rig, near, far = scene
    step = PeopleStep(rig)
    trackers = [Tracker(body, rig, near), Tracker(body, rig, far)]
    empty = {name: np.zeros((SIZE[1], SIZE[0]), np.uint8) for name in rig.names}
    assert step.views_seen(trackers, [near, far], empty).tolist() == [0, 0]
    drawn = {name: ((np.isfinite(body_depth(body, far, c))) * 255).astype(np.uint8)
             for name, c in zip(rig.names, rig.cameras, strict=True)}  # fmt: skip
    seen = step.views_seen(trackers, [near, far], drawn)
    assert seen[1] == len(rig) and seen[0] < len(rig)


@pytest.mark.parametrize(
    "field, value", [("passes", 0), ("min_views", 1), ("start_cover", 0.0), ("grow_px", -1)]
)
def test_people_options_refuse_values_out_of_range(field, value):
    with pytest.raises(OptionError, match=f"PeopleOptions.{field}"):
        PeopleOptions(**{field: value})


class _Detection:
    def __init__(self, keypoints, confidence):
        self.keypoints, self.confidence = keypoints, confidence


def test_each_view_gives_each_person_the_nearest_detection_and_none_too_far():
    from tracker.body.keypoint_names import DETECTOR_NAMES, SWAP
    from tracker.track.people_keypoints import assign_keypoints

    rng = np.random.default_rng(3)
    k = len(DETECTOR_NAMES)
    a, b = rng.uniform(0, 100, (k, 2)), rng.uniform(200, 300, (k, 2))
    ones = np.ones(k)
    near_b = _Detection(b + 2.0, ones)
    near_a_swapped = _Detection((a + 1.0)[SWAP], ones)  # left and right exchanged by the detector
    far = _Detection(a + 500.0, ones)
    out = assign_keypoints([{"c": a}, {"c": b}], {"c": [near_b, near_a_swapped, far]}, max_px=20)
    assert np.allclose(out[0]["c"].pixels, (a + 1.0)[SWAP]) and np.allclose(out[1]["c"].pixels, b + 2.0)
    alone = assign_keypoints([{"c": a}], {"c": [far]}, max_px=20)
    assert alone == [{}]
