"""Every person seen by the rig, associated across views and numbered (``triangulate_people``)."""

import numpy as np
import pytest

from tests.camera.test_triangulation import _person, _seen
from tracker.body import Body
from tracker.camera.people import triangulate_people
from tracker.camera.rig import Rig
from tracker.errors import OptionError


@pytest.fixture(scope="module")
def scene():
    body = Body.from_urdf()
    rig = Rig.ring(5, (640, 480))
    q = body.neutral()
    return rig, _person(body, q), _person(body, q, (1.5, -1.0, 0.0)), _person(body, q, (-1.2, 1.4, 0.0))


def test_two_people_seen_by_every_view_are_found_and_their_detections_told_apart(scene):
    """The views list the people in different orders; each person's detections are found in
    every view, and the subject (where the cameras aim) is person 0. A third person seen by one
    view only is nobody."""
    rig, subject, other, lone = scene
    rng = np.random.default_rng(3)
    a, b, c = _seen(rig, subject, rng), _seen(rig, other, rng), _seen(rig, lone, rng)
    candidates = {}
    for k, name in enumerate(rig.names):
        listed = [a[name], b[name]] if k % 2 else [b[name], a[name]]
        if name == "cam2":
            listed = [c[name], *listed]  # the lone person: only this view sees him
        candidates[name] = listed
    people = triangulate_people(rig, candidates)
    assert [p.number for p in people] == [0, 1]
    for person, truth, first in ((people[0], subject, 1), (people[1], other, 0)):
        assert set(person.cameras) == set(rig.names)
        for k, name in enumerate(rig.names):
            index, swapped = person.triangulated.views[name]
            expected = (1 - first if k % 2 else first) + (1 if name == "cam2" else 0)
            assert (index, swapped) == (expected, False), name
        # 1 px noise at ~4 m and ~550 px focal length: ~7 mm a view; the worst of 16 keypoints
        assert np.linalg.norm(person.triangulated.points - truth, axis=1).max() < 0.015


def test_a_person_in_one_view_only_or_nobody_gives_no_one(scene):
    """(Two views that each see a different person of the same posture can agree on a phantom
    between them: two views alone cannot tell; the single-person start has the same limit.)"""
    rig, subject, _, _ = scene
    a = _seen(rig, subject, np.random.default_rng(5))
    assert triangulate_people(rig, {"cam0": [a["cam0"]], "cam1": []}) == []
    assert triangulate_people(rig, {n: [] for n in rig.names}) == []


def test_max_people_and_min_views(scene):
    rig, subject, other, _ = scene
    rng = np.random.default_rng(6)
    a, b = _seen(rig, subject, rng), _seen(rig, other, rng)
    candidates = {n: [a[n], b[n]] for n in rig.names}
    assert len(triangulate_people(rig, candidates, max_people=1)) == 1
    only_two = {n: ([a[n], b[n]] if n in ("cam0", "cam1") else [a[n]]) for n in rig.names}
    assert len(triangulate_people(rig, only_two)) == 2  # the second seen by two views
    assert len(triangulate_people(rig, only_two, min_views=3)) == 1
    with pytest.raises(OptionError, match="min_views"):
        triangulate_people(rig, candidates, min_views=1)
