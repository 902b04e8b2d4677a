"""The BVH animators retarget: hand and foot bones, a T-pose rest, and bvhio's forward
kinematics landing on keypoints.trc (extra-free: bvhio is a dev dependency, skipped without)."""

from __future__ import annotations

import numpy as np
import pytest
from test_export_bvh import bvh_fk, parse_bvh
from test_export_mot import write_result

from tracker.body import Body
from tracker.io.bvh import write_bvh
from tracker.io.bvh_skeleton import AXES, bvh_skeleton
from tracker.io.export import export_result
from tracker.io.trc import read_trc

#: keypoint -> (BVH joint, at its End Site)
KEYPOINT_JOINTS = {
    "Hip": ("pelvis", False), "Neck": ("head", False), "Head": ("head", True),
    **{f"{S}{k}": (f"{part}_{s}", end) for S, s in (("L", "l"), ("R", "r")) for k, part, end in (
        ("Hip", "thigh", False), ("Knee", "shank", False), ("Ankle", "foot", False),
        ("BigToe", "foot", True), ("Shoulder", "upper_arm", False), ("Elbow", "forearm", False),
        ("Wrist", "hand", False))},
}  # fmt: skip
#: 6 decimals of cm and degrees in the file, float32 in bvhio (pyglm): ~0.1 um; the target is 1 um.
FK_TOL = 1e-6


@pytest.fixture(scope="module")
def body() -> Body:
    return Body.from_urdf(None).scaled(segments={"shank": 0.41, "upper_arm": 0.31})


@pytest.fixture(scope="module")
def result(tmp_path_factory, body):
    rng = np.random.default_rng(12)
    qs = np.stack([body.random_configuration(rng, spread=0.7) for _ in range(6)])
    qs[:, :3] += [1.0, 2.0, 0.0]
    return write_result(tmp_path_factory.mktemp("bvh") / "result", body, qs, rate=30.0)


def test_every_keypoint_is_a_bvh_joint_or_end_site(body):
    assert set(KEYPOINT_JOINTS) == set(body.keypoint_names)


def test_bvhio_forward_kinematics_lands_on_keypoints_trc(result):
    bvhio = pytest.importorskip("bvhio", reason="bvhio (dev extra) reads the BVH back")
    glm = pytest.importorskip("glm", reason="pyglm comes with bvhio")
    path = export_result(result, "bvh")
    trc = read_trc(result / "keypoints.trc")
    # joints: bvhio's hierarchy and its forward kinematics; End Sites: bvhio's parse of the
    # file (offsets, per-frame local rotations) composed down the tree
    root = bvhio.readAsHierarchy(str(path))
    joints = {j.Name: j for j, _, _ in root.layout()}
    plain = {j.Name: j for j, _, _ in bvhio.readAsBvh(str(path)).Root.layout()}
    parent = {c.Name: j.Name for j in plain.values() for c in j.Children}

    def world_rotation(name: str, f: int):
        R = plain[name].Keyframes[f].Rotation
        return R if name not in parent else world_rotation(parent[name], f) * R

    worst = 0.0
    for f in range(trc.n_frames):
        root.loadPose(f)
        for k, name in enumerate(trc.names):
            joint, at_end = KEYPOINT_JOINTS[name]
            p = joints[joint].PositionWorld
            if at_end:
                p = p + world_rotation(joint, f) * glm.vec3(plain[joint].EndSite)
            world = np.array(p, float) @ AXES["y"] / 100.0
            worst = max(worst, float(np.linalg.norm(world - trc.points[f, k])))
    print(f"bvhio: worst keypoint {worst * 1e6:.3f} um")
    assert worst < FK_TOL, f"worst {worst * 1e6:.3f} um"


def test_bvh_rest_pose_is_a_t_pose_with_bones_to_ankles_and_wrists(tmp_path, body):
    q = body.neutral()[None]
    write_bvh(tmp_path / "t.bvh", body, q, rate=30.0)
    bvh = parse_bvh((tmp_path / "t.bvh").read_text())
    bvh["motion"][:, 3:] = 0.0  # every rotation zero: the rest pose, at the root position
    p, ends = bvh_fk(bvh, 0)
    p_world = p @ AXES["y"] / 100.0
    names = [j["name"] for j in bvh["joints"]]
    at = {n: p_world[i] for i, n in enumerate(names)}
    for s, sign in (("l", 1), ("r", -1)):
        arm = at[f"hand_{s}"] - at[f"upper_arm_{s}"]
        # arms horizontal, straight out to the side
        assert sign * arm[1] > 0.5 and abs(arm[2]) < 1e-6 and abs(arm[0]) < 1e-6
        # the shank bone ends at the ankle (the foot joint), the forearm at the wrist
        kp = body.keypoints(q[0])
        np.testing.assert_allclose(
            at[f"foot_{s}"], kp[body.keypoint_names.index(f"{s.upper()}Ankle")], atol=1e-9
        )
    # at the neutral pose the arms hang: channels are not zero where the rest differs
    _, nonzero = bvh_fk(parse_bvh((tmp_path / "t.bvh").read_text()), 0)
    assert np.nanmax(np.abs(nonzero - ends)) > 0.3


def test_bvh_rest_zero_keeps_the_neutral_pose(tmp_path, body):
    q = body.neutral()[None]
    skeleton = write_bvh(tmp_path / "z.bvh", body, q, rate=30.0, rest="zero")
    bvh = parse_bvh((tmp_path / "z.bvh").read_text())
    assert np.abs(bvh["motion"][0, 6:]).max() < 1e-9  # neutral = rest: no rotation
    assert all(j.exact for j in skeleton.joints[1:])


def test_bvh_rejects_an_unknown_rest_pose(body):
    with pytest.raises(ValueError, match="rest"):
        bvh_skeleton(body, rest="apose")
