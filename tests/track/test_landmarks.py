"""Detector landmarks: offsets in the URDF, their kinematics, the keypoint term on them, placement."""

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_rig

from tracker.body import Body
from tracker.body.keypoint_names import DETECTOR_NAMES
from tracker.body.numdiff import fd_jacobian
from tracker.errors import ModelError
from tracker.evidence.keypoints2d import Keypoints2D
from tracker.fit.keypoint_term import KeypointTerm
from tracker.track.landmarks import MAX_OFFSET_M, place_landmarks

#: Offsets like the real take's (metres, in each keypoint's frame).
OFFSETS = {
    "Head": (0.0, 0.01, 0.047),
    "RShoulder": (-0.008, -0.017, -0.015),
    "LShoulder": (-0.023, 0.009, 0.002),
    "RHip": (0.006, -0.022, -0.007),
    "LHip": (-0.003, 0.016, -0.014),
    "RBigToe": (-0.009, 0.001, -0.02),
}


def test_landmarks_are_the_keypoints_until_placed_and_round_trip_through_the_urdf(body, tmp_path):
    rng = np.random.default_rng(0)
    q = body.random_configuration(rng, 0.4)
    assert np.array_equal(body.landmarks(q), body.keypoints(q))  # bit for bit: no offset
    placed = body.with_landmarks(OFFSETS)
    expect = np.array([OFFSETS.get(n, (0, 0, 0)) for n in placed.keypoint_names])
    np.testing.assert_array_equal(placed.landmark_offsets, expect)
    np.testing.assert_array_equal(placed.keypoints(q), body.keypoints(q))  # joints untouched
    moved = np.linalg.norm(placed.landmarks(q) - placed.keypoints(q), axis=1)
    np.testing.assert_allclose(moved, np.linalg.norm(expect, axis=1), atol=1e-12)  # rigid offsets
    path = tmp_path / "subject.urdf"
    path.write_text(placed.description.xml)
    again = Body.from_urdf(path)
    np.testing.assert_array_equal(again.landmark_offsets, placed.landmark_offsets)
    np.testing.assert_array_equal(again.scaled(height=1.6).landmark_offsets, placed.landmark_offsets)
    import yourdfpy

    assert yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=False) is not None


def test_a_landmark_outside_a_keypoint_link_or_an_unknown_keypoint_is_refused(body):
    with pytest.raises(ModelError, match="not keypoints of the body: \\['Nose'\\]"):
        body.with_landmarks({"Nose": (0, 0, 0.1)})
    xml = body.description.xml.replace(
        '<link name="pelvis">', '<link name="pelvis"><tracker:landmark xyz="0 0 0"/>', 1
    )
    with pytest.raises(ModelError, match="link 'pelvis': a <tracker:landmark> belongs in a keypoint link"):
        Body.from_xml(xml)


def test_landmark_jacobian_matches_finite_differences_through_integrate(body):
    rng = np.random.default_rng(1)
    placed = body.with_landmarks(OFFSETS)
    q = placed.random_configuration(rng, 0.5)
    fd = fd_jacobian(placed.model, lambda qq: placed.landmarks(qq).ravel(), q).reshape(
        len(placed.keypoint_names), 3, -1
    )
    # central differences, eps 1e-6 on metre-scale rigid motions: error ~1e-10
    np.testing.assert_allclose(placed.landmark_jacobians(q), fd, atol=1e-8)


def test_keypoint_term_fits_the_landmarks_and_its_jacobian_matches_finite_differences(body):
    rng = np.random.default_rng(2)
    placed = body.with_landmarks(OFFSETS)
    rig = random_rig(rng, n=3, distortion=True)
    q_true = placed.random_configuration(rng, 0.3)
    X = placed.landmarks(q_true)
    views = []
    for j, cam in enumerate(rig.cameras):
        pix = np.full((len(DETECTOR_NAMES), 2), np.nan)
        conf = np.zeros(len(DETECTOR_NAMES))
        for d, n in enumerate(DETECTOR_NAMES):
            if n in placed.keypoint_names:
                pix[d] = cam.project(X[placed.keypoint_names.index(n)][None])[0]
                conf[d] = 0.9
        views.append((j, Keypoints2D(pix, conf)))
    term = KeypointTerm(placed, rig)
    assert np.abs(term.evaluate(q_true, views).residuals).max() < 1e-9  # the landmarks, exactly
    assert np.abs(KeypointTerm(body, rig).evaluate(q_true, views).residuals).max() > 3.0  # not the joints
    q = pin.integrate(placed.model, q_true, rng.normal(0, 0.02, placed.nv))
    state = term.evaluate(q, views)
    fd = fd_jacobian(placed.model, lambda qq: term.evaluate(qq, views, jacobians=False).residuals, q)
    np.testing.assert_allclose(state.jacobians, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())


def _targets(body, qs):
    """Per pose, the body's landmarks by name as triangulated targets ("Hip": the hips' midpoint)."""
    out = []
    for q in qs:
        X = dict(zip(body.keypoint_names, body.landmarks(q), strict=True))
        t = {n: X[n] for n in DETECTOR_NAMES if n in X}
        t["Hip"] = 0.5 * (t["RHip"] + t["LHip"])
        out.append(t)
    return out


def _poses(body, rng, n=8):
    """A walk-like spread of poses: each within 0.25 rad of the one before."""
    qs = [body.random_configuration(rng, 0.2)]
    for _ in range(n - 1):
        qs.append(
            body.clip(pin.integrate(body.model, qs[-1], np.r_[np.zeros(6), rng.normal(0, 0.1, body.nv - 6)]))
        )
    return qs


def test_placed_landmarks_explain_targets_that_the_joint_centres_miss(body):
    rng = np.random.default_rng(4)
    truth = body.with_landmarks(OFFSETS)
    qs = _poses(body, rng)
    targets = _targets(truth, qs)
    from tracker.track.autostart import robust_fit

    q_first = robust_fit(body, targets[0]).q
    placed, fitted = place_landmarks(body, targets, q_first)
    before, after = [], []
    for q, t in zip(fitted, targets, strict=True):
        L = dict(zip(placed.keypoint_names, placed.landmarks(q), strict=True))
        after += [np.linalg.norm(L[n] - p) for n, p in t.items() if n != "Hip"]
    for t in targets:
        q = robust_fit(body, t).q
        K = dict(zip(body.keypoint_names, body.keypoints(q), strict=True))
        before += [np.linalg.norm(K[n] - p) for n, p in t.items() if n != "Hip"]
    # the joint centres cannot reach the landmarks (the head's 4.7 cm offset lies along its
    # axis, out of reach of its own rotations); the placed landmarks do. Not every offset is
    # identifiable: with no Neck detected, bending the trunk and neck moves the head's centre
    # too, so the fit shares the head's offset between pose and landmark (2.6 of its 4.7 cm
    # here); the shoulders' between the clavicles and the landmark (hence the 14 mm worst case)
    assert np.max(before) > 0.03
    assert np.median(after) < 0.2 * np.median(before) and np.median(after) < 0.002
    assert np.max(after) < 0.5 * np.max(before)
    head = placed.landmark_offsets[placed.keypoint_names.index("Head")]
    assert 0.5 * OFFSETS["Head"][2] < head[2] < OFFSETS["Head"][2] + 0.005
    assert np.linalg.norm(placed.landmark_offsets, axis=1).max() <= MAX_OFFSET_M + 1e-12


def test_landmarks_of_joint_centre_targets_stay_at_the_joints(body):
    rng = np.random.default_rng(5)
    qs = _poses(body, rng)
    targets = _targets(body, qs)  # no offsets: the targets are the joint centres
    from tracker.track.autostart import robust_fit

    placed, _ = place_landmarks(body, targets, robust_fit(body, targets[0]).q)
    assert np.linalg.norm(placed.landmark_offsets, axis=1).max() < 0.003
