"""BVH export: the file parses back (hierarchy, frames, channels) and its forward kinematics
reproduces the body's joint positions."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from tracker.body import Body
from tracker.errors import ModelError
from tracker.io.bvh import write_bvh
from tracker.io.bvh_skeleton import AXES, UNIT_SCALE, bvh_skeleton

# --- a small BVH reader, independent of the writer ---------------------------------------------


def parse_bvh(text: str) -> dict:
    """Joints (name, parent, offset, channels, end site), frame count, frame time and motion."""
    tokens = text.split()
    pos = 0

    def take() -> str:
        nonlocal pos
        pos += 1
        return tokens[pos - 1]

    assert take() == "HIERARCHY"
    joints: list[dict] = []

    def joint(parent: int, keyword: str) -> None:
        assert keyword in ("ROOT", "JOINT"), keyword
        name = take()
        assert take() == "{"
        assert take() == "OFFSET"
        offset = np.array([float(take()) for _ in range(3)])
        assert take() == "CHANNELS"
        channels = [take() for _ in range(int(take()))]
        index = len(joints)
        joints.append(dict(name=name, parent=parent, offset=offset, channels=channels, end=None))
        while True:
            t = take()
            if t == "}":
                return
            if t == "End":
                assert take() == "Site" and take() == "{" and take() == "OFFSET"
                joints[index]["end"] = np.array([float(take()) for _ in range(3)])
                assert take() == "}"
            else:
                joint(index, t)

    joint(-1, take())
    assert take() == "MOTION"
    assert take() == "Frames:"
    n_frames = int(take())
    assert take() == "Frame" and take() == "Time:"
    frame_time = float(take())
    values = np.array([float(v) for v in tokens[pos:]])
    n_channels = sum(len(j["channels"]) for j in joints)
    assert values.size == n_frames * n_channels, (values.size, n_frames, n_channels)
    return dict(joints=joints, frames=n_frames, frame_time=frame_time,
                motion=values.reshape(n_frames, n_channels))  # fmt: skip


def _rot(axis: str, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return {
        "X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def bvh_fk(bvh: dict, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions (J, 3) and End Site positions (J, 3, NaN without one), file units."""
    row = bvh["motion"][frame]
    col = 0
    R_world, p_world, ends = [], [], []
    for j in bvh["joints"]:
        R_local, shift = np.eye(3), np.zeros(3)
        for ch in j["channels"]:
            v = row[col]
            col += 1
            if ch.endswith("position"):
                shift["XYZ".index(ch[0])] = v
            else:
                R_local = R_local @ _rot(ch[0], v)  # BVH: R = R(ch1) R(ch2) R(ch3)
        if j["parent"] < 0:
            p = j["offset"] + shift
            R = R_local
        else:
            Rp, pp = R_world[j["parent"]], p_world[j["parent"]]
            p = pp + Rp @ j["offset"]
            R = Rp @ R_local
        R_world.append(R)
        p_world.append(p)
        ends.append(p + R @ j["end"] if j["end"] is not None else np.full(3, np.nan))
    return np.array(p_world), np.array(ends)


# --- fixtures ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def body() -> Body:
    return Body.from_urdf(None)


@pytest.fixture(scope="module")
def motion(body) -> np.ndarray:
    """Five random configurations within the limits (seeded), far from the neutral pose."""
    rng = np.random.default_rng(6)
    return np.stack([body.random_configuration(rng, spread=0.8) for _ in range(5)])


def _model_joint_positions(body: Body, q: np.ndarray, skeleton) -> np.ndarray:
    """World positions of each BVH joint's model joint origin (a rigid part's origin), metres."""
    data = body.model.createData()
    pin.forwardKinematics(body.model, data, q)
    return np.array([(data.oMi[j.model_joints[0]] * j.joint2part).translation for j in skeleton.joints])


# --- tests ---------------------------------------------------------------------------------------


def test_bvh_parses_back_with_the_hierarchy_frames_and_channels(tmp_path, body, motion):
    skeleton = write_bvh(tmp_path / "m.bvh", body, motion, rate=30.0)
    bvh = parse_bvh((tmp_path / "m.bvh").read_text())
    assert bvh["frames"] == len(motion)
    assert bvh["frame_time"] == pytest.approx(1 / 30, abs=1e-8)
    assert [j["name"] for j in bvh["joints"]] == [j.name for j in skeleton.joints]
    assert [j["parent"] for j in bvh["joints"]] == [j.parent for j in skeleton.joints]
    assert bvh["motion"].shape[1] == skeleton.n_channels
    root = bvh["joints"][0]
    assert root["name"] == "pelvis" and root["parent"] == -1
    assert root["channels"][:3] == ["Xposition", "Yposition", "Zposition"] and len(root["channels"]) == 6
    # the default body: 13 chains of 1-3 revolute joints under the root, every DOF in one
    # channel; the rigid hands and feet are joints without channels
    assert len(bvh["joints"]) == 18
    covered = sorted(j for jt in skeleton.joints[1:] if jt.channels for j in jt.model_joints)
    assert covered == list(range(2, body.model.njoints))
    # Blender reads 0 or 3 rotation channels: the head, elbows and knees (2 DOF) get one always-zero
    assert all(len(j["channels"]) in (0, 3) for j in bvh["joints"][1:])
    assert np.sum(np.ptp(bvh["motion"], axis=0) == 0) == 5
    # without padding, no channel is always zero
    write_bvh(tmp_path / "n.bvh", body, motion, rate=30.0, pad=False)
    unpadded = parse_bvh((tmp_path / "n.bvh").read_text())
    assert unpadded["motion"].shape[1] == 6 + len(body.joint_names)
    assert np.all(np.ptp(unpadded["motion"], axis=0) > 0)
    names = {j["name"]: j for j in bvh["joints"]}
    assert {"thigh_l", "shank_r", "upper_arm_l", "forearm_r", "head", "torso"} <= set(names)
    for part in ("hand_l", "hand_r", "foot_l", "foot_r"):
        assert names[part]["channels"] == [] and names[part]["end"] is not None


@pytest.mark.parametrize(
    ("units", "up", "pad", "rest"),
    [
        ("cm", "y", False, "tpose"),
        ("m", "z", False, "zero"),
        ("m", "y", True, "tpose"),
        ("cm", "y", True, "zero"),
    ],
)
def test_bvh_forward_kinematics_reproduces_the_joint_positions(tmp_path, body, motion, units, up, pad, rest):
    write_bvh(tmp_path / "m.bvh", body, motion, rate=25.0, units=units, up=up, pad=pad, rest=rest)
    skeleton = bvh_skeleton(body, units=units, up=up, pad=pad, rest=rest)
    bvh = parse_bvh((tmp_path / "m.bvh").read_text())
    M, scale = AXES[up], UNIT_SCALE[units]
    if not pad:
        assert any(0 < len(j["channels"]) < 3 for j in bvh["joints"][1:])
    for f in range(len(motion)):
        p_file, ends = bvh_fk(bvh, f)
        p_world = p_file @ M / scale  # file -> world (M is a rotation)
        expected = _model_joint_positions(body, motion[f], skeleton)
        err_mm = np.linalg.norm(p_world - expected, axis=1) * 1e3
        # 6 decimals in the file: 1e-6 cm or m per value; 1 mm is the budget of the brief
        assert err_mm.max() < 1.0, (
            f,
            dict(zip([j.name for j in skeleton.joints], err_mm.round(3), strict=True)),
        )
        # End Sites ride on their links: the foot tip keeps its distance to the knee
        has_end = ~np.isnan(ends[:, 0])
        assert has_end.sum() == 5  # head, two hands, two feet
        lengths = np.linalg.norm(ends[has_end] - p_file[has_end], axis=1) / scale
        rest = np.array(
            [np.linalg.norm(j.end_site) / scale for j in skeleton.joints if j.end_site is not None]
        )
        np.testing.assert_allclose(lengths, rest, atol=1e-5)


def test_bvh_fk_would_catch_a_wrong_channel_sign(tmp_path, body, motion):
    """The FK check can fail: flipping one channel's sign moves the joints by centimetres."""
    write_bvh(tmp_path / "m.bvh", body, motion, rate=30.0)
    skeleton = bvh_skeleton(body)
    bvh = parse_bvh((tmp_path / "m.bvh").read_text())
    thigh = [j.name for j in skeleton.joints].index("thigh_l")
    col = sum(len(j.channels) for j in skeleton.joints[:thigh])  # first channel of thigh_l
    bvh["motion"][:, col] *= -1
    p_file, _ = bvh_fk(bvh, 0)
    expected = _model_joint_positions(body, motion[0], skeleton)
    err_mm = np.linalg.norm(p_file @ AXES["y"] / 100.0 - expected, axis=1) * 1e3
    assert err_mm.max() > 10.0


URDF_TILTED = """<robot name="tilted">
  <link name="base"/>
  <link name="upper"/>
  <link name="lower"/>
  <joint name="shoulder_a" type="revolute">
    <parent link="base"/><child link="upper_pre"/>
    <origin xyz="0.1 0.2 0.3" rpy="0.3 -0.2 0.5"/>
    <axis xyz="0.6 0.8 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
  <link name="upper_pre"/>
  <joint name="shoulder_b" type="revolute">
    <parent link="upper_pre"/><child link="upper"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper"/><child link="lower"/>
    <origin xyz="0 0 -0.3" rpy="0 0.4 0"/>
    <axis xyz="1 0 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
</robot>"""


class _PlainBody:
    """The parts of Body that the BVH writer uses, for a URDF without cones."""

    def __init__(self, xml: str):
        self.model = pin.buildModelFromXML(xml, pin.JointModelFreeFlyer())
        self.nq = self.model.nq
        self.keypoint_names = ()
        self.cones = ()


def test_bvh_writes_tilted_axes_and_rotated_placements_as_euler_angles(tmp_path):
    body = _PlainBody(URDF_TILTED)
    rng = np.random.default_rng(3)
    qs = np.stack(
        [pin.randomConfiguration(body.model, -np.ones(body.nq), np.ones(body.nq)) for _ in range(4)]
    )
    qs[:, 7:] = rng.uniform(-1.5, 1.5, (4, body.nq - 7))
    skeleton = write_bvh(tmp_path / "t.bvh", body, qs, rate=60.0)
    assert [j.exact for j in skeleton.joints[1:]] == [False, False]  # tilted axis; rotated placement
    bvh = parse_bvh((tmp_path / "t.bvh").read_text())
    for f in range(len(qs)):
        p_file, _ = bvh_fk(bvh, f)
        expected = _model_joint_positions(body, qs[f], skeleton)
        np.testing.assert_allclose(p_file @ AXES["y"] / 100.0, expected, atol=1e-4)
    # the chain below the elbow's rotated placement: the elbow's own frame must match too
    data = body.model.createData()
    pin.forwardKinematics(body.model, data, qs[0])
    R_elbow = AXES["y"] @ data.oMi[body.model.getJointId("elbow")].rotation @ AXES["y"].T
    row, col, R = bvh["motion"][0], 0, []
    for j in bvh["joints"]:
        Rl = np.eye(3)
        for ch in j["channels"]:
            if ch.endswith("rotation"):
                Rl = Rl @ _rot(ch[0], row[col])
            col += 1
        R.append(Rl if j["parent"] < 0 else R[j["parent"]] @ Rl)
    np.testing.assert_allclose(R[-1], R_elbow, atol=1e-6)


def test_bvh_rejects_a_prismatic_joint(tmp_path):
    xml = URDF_TILTED.replace('name="elbow" type="revolute"', 'name="elbow" type="prismatic"')
    with pytest.raises(ModelError, match="elbow"):
        write_bvh(tmp_path / "p.bvh", _PlainBody(xml), np.zeros((1, 10)), rate=30.0)
