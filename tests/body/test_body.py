"""The body model: sizes, joint grouping, limits, keypoints, Jacobians, subject scaling."""

from collections import Counter

import numpy as np
import pinocchio as pin
import pytest

from tracker.body import KEYPOINT_NAMES
from tracker.body.numdiff import fd_jacobian, relative_error
from tracker.errors import ModelError


def test_default_body_has_the_papers_sizes(body):
    assert body.nq == 41
    assert body.nv == 40
    assert len(body.cones) == 18
    assert len(body.joint_names) == 34
    assert body.keypoint_names == KEYPOINT_NAMES


def test_joints_are_grouped_as_in_the_papers_footnote(body):
    groups = Counter(name.rsplit("_", 1)[0] for name in body.joint_names)
    assert groups == {
        "head": 2, "torso": 3, "abdomen": 3,
        "clavicle_r": 3, "clavicle_l": 3, "shoulder_r": 3, "shoulder_l": 3,
        "elbow_r": 2, "elbow_l": 2, "hip_r": 3, "hip_l": 3, "knee_r": 2, "knee_l": 2,
    }  # fmt: skip


def test_every_revolute_joint_has_finite_limits(body):
    lo, hi = body.lower[7:], body.upper[7:]
    assert lo.shape == (34,)
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))
    assert np.all(lo < hi)
    # neutral is inside (or on) the limits
    assert body.within_limits(body.neutral())


def test_hands_and_feet_are_rigid_and_parts_are_the_18(body):
    names = {c.name for c in body.cones}
    parts = {"pelvis", "abdomen", "torso", "head"}
    for s in "lr":
        parts |= {f"clavicle_{s}", f"upper_arm_{s}", f"forearm_{s}", f"hand_{s}",
                  f"thigh_{s}", f"shank_{s}", f"foot_{s}"}  # fmt: skip
    assert names == parts
    # the hand moves with the forearm: same parent joint
    m = body.model
    assert m.frames[m.getFrameId("hand_r")].parentJoint == m.frames[m.getFrameId("forearm_r")].parentJoint
    assert m.frames[m.getFrameId("foot_l")].parentJoint == m.frames[m.getFrameId("shank_l")].parentJoint


def test_neutral_keypoints_give_expected_segment_lengths(body):
    # Winter's fractions of H = 1.75 m, as documented in the URDF.
    H = 1.75
    lengths = body.segment_lengths()
    expected = {
        "thigh_r": (0.530 - 0.285) * H, "shank_l": (0.285 - 0.039) * H,
        "upper_arm_r": 0.186 * H, "forearm_l": 0.146 * H,
        "hip_width": 0.100 * H, "shoulder_width": 0.220 * H,
    }  # fmt: skip
    for name, value in expected.items():
        assert lengths[name] == pytest.approx(value, abs=1e-3), name
    assert body.height() == pytest.approx(H, abs=0.01)
    kp = body.keypoints(body.neutral())
    # standing: feet near the floor, head highest
    assert kp[KEYPOINT_NAMES.index("Head"), 2] == kp[:, 2].max()
    assert 0.0 < kp[KEYPOINT_NAMES.index("RAnkle"), 2] < 0.1


def test_scaling_by_height_changes_every_length_proportionally(body):
    small = body.scaled(height=1.60)
    assert small.height() == pytest.approx(1.60, abs=1e-6)
    f = 1.60 / body.height()
    for name, value in body.segment_lengths().items():
        assert small.segment_lengths()[name] == pytest.approx(value * f, rel=1e-6), name
    assert small.cones[0].shape.a == pytest.approx(body.cones[0].shape.a * f)


def test_scaling_by_segments_sets_those_lengths_and_leaves_the_original(body):
    before = body.segment_lengths()
    wanted = {
        "thigh": 0.47,
        "shank_r": 0.40,
        "trunk": 0.50,
        "hip_width": 0.16,
        "shoulder_width": 0.42,
    }
    scaled = body.scaled(segments=wanted)
    got = scaled.segment_lengths()
    assert got["thigh_r"] == pytest.approx(0.47) and got["thigh_l"] == pytest.approx(0.47)
    assert got["shank_r"] == pytest.approx(0.40)
    assert got["shank_l"] == pytest.approx(before["shank_l"])
    assert got["trunk"] == pytest.approx(0.50)
    assert got["hip_width"] == pytest.approx(0.16)
    assert got["shoulder_width"] == pytest.approx(0.42)
    assert body.segment_lengths() == before  # untouched
    thigh = next(c for c in scaled.cones if c.name == "thigh_r").shape
    thigh0 = next(c for c in body.cones if c.name == "thigh_r").shape
    assert thigh.z2 == pytest.approx(thigh0.z2 * 0.47 / before["thigh_r"])


def test_scaling_rejects_unknown_segments_and_bad_lengths(body):
    with pytest.raises(ModelError, match="femur"):
        body.scaled(segments={"femur": 0.4})
    with pytest.raises(ModelError, match="thigh"):
        body.scaled(segments={"thigh": -1.0})
    with pytest.raises(ModelError, match="height"):
        body.scaled(height=0.0)


def _random_q(body, seed):
    return body.random_configuration(np.random.default_rng(seed))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_keypoint_jacobians_match_finite_differences(body, seed):
    q = _random_q(body, seed)
    J = body.keypoint_jacobians(q)
    J_fd = fd_jacobian(body.model, body.keypoints, q)
    # central differences with eps = 1e-6: truncation ~ eps^2, rounding ~ 1e-16 / eps = 1e-10
    assert relative_error(J, J_fd) < 1e-6


@pytest.mark.parametrize("seed", [3, 4])
def test_cone_jacobians_match_finite_differences(body, seed):
    q = _random_q(body, seed)
    R0, t0 = body.cone_poses(q)
    J = body.cone_jacobians(q)

    def linear(q_):
        return body.cone_poses(q_)[1]

    def angular(q_):
        # rotation of each cone relative to R0, as a world-frame rotation vector
        R, _ = body.cone_poses(q_)
        return np.array([pin.log3(Ri @ R0i.T) for Ri, R0i in zip(R, R0, strict=True)])

    assert relative_error(J[:, :3], fd_jacobian(body.model, linear, q)) < 1e-6
    assert relative_error(J[:, 3:], fd_jacobian(body.model, angular, q)) < 1e-6


def test_cone_poses_place_each_cone_in_its_link(body):
    q = _random_q(body, 5)
    R, t = body.cone_poses(q)
    pin.framesForwardKinematics(body.model, body.data, q)
    for i, c in enumerate(body.cones):
        M = body.data.oMf[body.frame_id(c.name)] * c.link2cone
        assert np.allclose(R[i], M.rotation) and np.allclose(t[i], M.translation)
        # and to the bit, Pinocchio's placement of the cone's own frame (as read in one batch)
        cone_frame = body.data.oMf[int(c.frame_id)]
        assert np.array_equal(R[i], cone_frame.rotation) and np.array_equal(t[i], cone_frame.translation)
        assert R[i].flags.c_contiguous
    kp = body.keypoints(q)
    for k, name in enumerate(body.keypoint_names):
        assert np.array_equal(kp[k], body.data.oMf[body.model.getFrameId(name)].translation)


@pytest.mark.parametrize(
    "joint, keypoint, axis, sign",
    [
        ("hip_r_flexion", "RKnee", 0, +1),  # thigh forward
        ("hip_r_abduction", "RKnee", 1, -1),  # right leg away from the midline (-y)
        ("hip_l_abduction", "LKnee", 1, +1),
        ("hip_r_rotation", "RBigToe", 1, +1),  # internal rotation turns the toes inward
        ("hip_l_rotation", "LBigToe", 1, -1),
        ("knee_r_flexion", "RAnkle", 0, -1),  # shank backward
        ("shoulder_r_flexion", "RElbow", 0, +1),  # arm forward
        ("shoulder_r_abduction", "RElbow", 1, -1),  # arm sideways, away from the body
        ("shoulder_l_abduction", "LElbow", 1, +1),
        ("elbow_l_flexion", "LWrist", 0, +1),  # forearm forward
        ("clavicle_r_elevation", "RShoulder", 2, +1),  # shoulder up
        ("clavicle_l_protraction", "LShoulder", 0, +1),  # shoulder forward
        ("head_flexion", "Head", 0, +1),  # nod forward
        ("abdomen_flexion", "Neck", 0, +1),  # bend forward
        ("torso_flexion", "Neck", 0, +1),
    ],
)
def test_positive_joint_angles_move_the_body_as_their_names_say(body, joint, keypoint, axis, sign):
    q = body.neutral()
    k = body.keypoint_names.index(keypoint)
    before = body.keypoints(q)[k]
    q[7 + body.joint_names.index(joint)] = 0.3
    after = body.keypoints(q)[k]
    assert sign * (after[axis] - before[axis]) > 0.01
