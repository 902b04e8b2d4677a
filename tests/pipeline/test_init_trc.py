"""The start pose from a TRC that lacks some of the body's keypoints (``--init``): Hip is
derived from RHip and LHip; the others are left out with one warning; no pelvis is an error."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from tracker.body import Body
from tracker.errors import TrackingError
from tracker.ik.start import initial_pose_from_trc
from tracker.io.trc import read_trc, write_trc
from tracker.synth.clip import shipped_clip

#: Pose agreement with the full TRC's start, metres: the IK stops at tol 1e-7 either way, so
#: identical targets give the same pose to well under a millimetre.
SAME_POSE = 3e-3


@pytest.fixture(scope="module")
def walk():
    return read_trc(shipped_clip("walk"))


@pytest.fixture(scope="module")
def full_start(walk):
    body, q = initial_pose_from_trc(Body.from_urdf(), shipped_clip("walk"))
    return body, q


def without(walk, tmp_path, *names, shuffle=None):
    """The walk clip without the markers ``names``, written as a TRC (marker order ``shuffle``)."""
    keep = [i for i, n in enumerate(walk.names) if n not in names]
    if shuffle is not None:
        keep = [keep[i] for i in shuffle(len(keep))]
    path = tmp_path / f"no_{'_'.join(names)}.trc"
    write_trc(path, [walk.names[i] for i in keep], walk.points[:, keep], walk.rate)
    return path


def test_a_trc_without_hip_derives_it_from_rhip_and_lhip_without_a_warning(walk, full_start, tmp_path):
    rng = np.random.default_rng(0)
    path = without(walk, tmp_path, "Hip", shuffle=rng.permutation)  # Pose2Sim's older marker set
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        body, q = initial_pose_from_trc(Body.from_urdf(), path)
    full_body, full_q = full_start
    gap = np.linalg.norm(body.keypoints(q) - full_body.keypoints(full_q), axis=1)
    assert gap.max() < SAME_POSE, dict(zip(body.keypoint_names, gap.round(4), strict=True))
    segments, full_segments = body.segment_lengths(), full_body.segment_lengths()
    assert segments.keys() == full_segments.keys()
    assert all(abs(segments[k] - full_segments[k]) < 1e-3 for k in segments)  # trunk scaled too


def test_a_trc_without_neck_and_head_warns_naming_them_and_fits_the_others(walk, full_start, tmp_path):
    path = without(walk, tmp_path, "Neck", "Head")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        body, q = initial_pose_from_trc(Body.from_urdf(), path)
    said = [str(w.message) for w in caught]
    assert len(said) == 1, said
    assert "no marker for the body keypoint(s) Neck, Head" in said[0]
    assert "fitted to the other 15" in said[0] and "head, trunk keep the model's lengths" in said[0]
    # the trunk and head keep the default body's lengths; what was measured is scaled
    default, full_body = Body.from_urdf().segment_lengths(), full_start[0].segment_lengths()
    segments = body.segment_lengths()
    assert segments["trunk"] == pytest.approx(default["trunk"], abs=1e-9)
    assert segments["thigh_r"] == pytest.approx(full_body["thigh_r"], abs=2e-3)
    # the pose fits the keypoints it was given (limbs within a couple of centimetres)
    targets = walk.frame(0)
    kp = dict(zip(body.keypoint_names, body.keypoints(q), strict=True))
    limbs = [n for n in body.keypoint_names if n not in ("Neck", "Head")]
    assert max(np.linalg.norm(kp[n] - targets[n]) for n in limbs) < 0.03


@pytest.mark.parametrize("pelvis", ["RHip", "LHip"])
def test_a_trc_without_a_pelvis_marker_is_an_error_naming_it(walk, tmp_path, pelvis):
    path = without(walk, tmp_path, pelvis)
    with pytest.raises(
        TrackingError, match=rf"no_{pelvis}\.trc: lacks required marker\(s\) {pelvis}: .*RHip and LHip"
    ):
        initial_pose_from_trc(Body.from_urdf(), path)


def test_a_trc_with_fewer_than_six_body_keypoints_is_an_error_naming_the_missing(walk, tmp_path):
    keep = ("RHip", "LHip", "RKnee", "LKnee")  # with the derived Hip: 5
    path = without(walk, tmp_path, *(n for n in walk.names if n not in keep))
    with pytest.raises(TrackingError, match=r"lacks required marker\(s\) RAnkle, .*at least 6 .* it has 5"):
        initial_pose_from_trc(Body.from_urdf(), path)
