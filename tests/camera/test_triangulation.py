"""Robust triangulation: swapped labels, a view on another person, the subject chosen, errors."""

import numpy as np
import pytest

from tracker.body import Body
from tracker.body.keypoint_names import DETECTOR_NAMES, SWAP
from tracker.camera.rig import Rig
from tracker.camera.triangulation import Candidate, aim_point, triangulate_person
from tracker.errors import TrackingError


def _person(body: Body, q: np.ndarray, shift=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(K, 3) DETECTOR_NAMES points of the body at q (Nose: 10 cm in front of Head), shifted."""
    kp = dict(zip(body.keypoint_names, body.keypoints(q), strict=True))
    pts = []
    for n in DETECTOR_NAMES:
        pts.append(kp["Head"] + np.array([0.1, 0.0, 0.0]) if n == "Nose" else kp[n])
    return np.array(pts) + np.asarray(shift)


def _seen(rig, X, rng, noise=1.0):
    return {
        cam.name: Candidate(cam.project(X) + rng.normal(0, noise, (len(X), 2)), np.full(len(X), 0.9))
        for cam in rig.cameras
    }


@pytest.fixture(scope="module")
def scene():
    body = Body.from_urdf()
    q = body.neutral()
    return body, Rig.ring(5, (640, 480)), _person(body, q)


def test_swapped_view_and_view_on_someone_else_are_handled(scene):
    body, rig, X = scene
    rng = np.random.default_rng(1)
    seen = _seen(rig, X, rng)
    bystander = _seen(rig, _person(body, body.neutral(), (1.2, 1.5, 0.0)), rng)
    candidates = {n: [c] for n, c in seen.items()}
    candidates["cam1"] = [seen["cam1"].swapped()]  # seen from behind: left and right exchanged
    candidates["cam3"] = [bystander["cam3"]]  # this view's detector locked onto the bystander
    person = triangulate_person(rig, candidates)
    assert person.rejected == ("cam3",)
    assert person.views["cam1"] == (0, True)
    assert not person.views["cam0"][1]
    err = np.linalg.norm(person.points - X, axis=1)
    assert err.max() < 0.01  # m: 1 px noise at ~4 m and ~550 px focal length is ~7 mm per view


def test_naive_triangulation_of_the_same_views_is_far_off(scene):
    """The robust choice matters: averaging every view as labelled misplaces the limbs."""
    body, rig, X = scene
    rng = np.random.default_rng(1)
    seen = _seen(rig, X, rng)
    from tracker.camera.triangulation import intersect_rays

    seen["cam1"] = seen["cam1"].swapped()
    rays = np.stack([rig[n].unproject(c.keypoints) for n, c in seen.items()])
    naive = intersect_rays(np.stack([rig[n].center for n in seen]), rays, np.ones(rays.shape[:2]))
    assert np.linalg.norm(naive - X, axis=1).max() > 0.03


def test_subject_is_the_person_nearest_where_the_cameras_aim(scene):
    body, rig, X = scene
    rng = np.random.default_rng(2)
    subject = _seen(rig, X, rng)
    other = _seen(rig, _person(body, body.neutral(), (1.5, -1.0, 0.0)), rng)
    candidates = {n: [other[n], subject[n]] for n in rig.names}  # the bystander is listed first
    person = triangulate_person(rig, candidates)
    assert all(c == 1 for c, _ in person.views.values())
    assert np.linalg.norm(person.points - X, axis=1).max() < 0.01
    assert np.linalg.norm(aim_point(rig)[:2]) < 1e-6  # the ring aims at its axis


def test_left_and_right_follow_most_views_and_the_nose_breaks_a_tie(scene):
    body, rig, X = scene
    rng = np.random.default_rng(4)
    seen = _seen(rig, X, rng)
    views = ["cam0", "cam1", "cam2", "cam3"]
    # two of four views swapped: a tie, the nose (in front of the head) decides
    tie = {n: [seen[n].swapped() if n in ("cam0", "cam2") else seen[n]] for n in views}
    person = triangulate_person(rig, tie)
    assert np.linalg.norm(person.points - X, axis=1).max() < 0.015  # 4 views of 1 px noise
    assert [person.views[n][1] for n in views] == [True, False, True, False]
    # three of four swapped: most views' labels win, even against the nose
    most = {n: [seen[n].swapped() if n != "cam3" else seen[n]] for n in views}
    person = triangulate_person(rig, most)
    assert np.linalg.norm(person.points - X[SWAP], axis=1).max() < 0.015
    assert (SWAP[SWAP] == np.arange(len(SWAP))).all()


def test_fewer_than_two_agreeing_views_is_an_error_naming_them(scene):
    body, rig, X = scene
    rng = np.random.default_rng(5)
    seen = _seen(rig, X, rng)
    others = [_seen(rig, _person(body, body.neutral(), (dx, 2.0, 0.0)), rng) for dx in (-1.0, 1.0)]
    candidates = {"cam0": [seen["cam0"]], "cam2": [others[0]["cam2"]], "cam4": [others[1]["cam4"]]}
    with pytest.raises(
        TrackingError, match=r"no two views agree on one person.*'cam0', 'cam2', 'cam4'.*--init"
    ):
        triangulate_person(rig, candidates, max_error=0.01)
