"""OpenSim export: the .osim model of the body and the .mot that moves it onto keypoints.trc.

Two checks of the same claim: a small reimplementation of OpenSim's CustomJoint kinematics over
the written XML (runs everywhere), and the real OpenSim (extra ``opensim``; skipped without it).
"""

from __future__ import annotations

import importlib.util
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_export_mot import write_result

from tracker.body import Body
from tracker.io.axes import to_y_up
from tracker.io.export import export_result
from tracker.io.mot import read_mot
from tracker.io.osim import ROOT_COORDINATES, osim_joints, write_osim
from tracker.io.trc import read_trc

#: Markers must land on keypoints.trc within this (the issue's target); the files hold 8
#: decimals of metres and degrees, so the error is ~1e-7 m.
MARKER_TOL = 1e-3


@pytest.fixture(scope="module")
def body() -> Body:
    # a subject-scaled body, as a result folder's body.urdf is
    return Body.from_urdf(None).scaled(segments={"thigh_l": 0.45, "forearm": 0.27, "trunk": 0.55})


@pytest.fixture(scope="module")
def motion(body) -> np.ndarray:
    rng = np.random.default_rng(7)
    qs = np.stack([body.random_configuration(rng, spread=0.7) for _ in range(8)])
    qs[:, :3] += [0.5, -1.0, 0.1]
    return qs


@pytest.fixture(scope="module")
def exported(tmp_path_factory, body, motion):
    result = write_result(tmp_path_factory.mktemp("osim") / "result", body, motion, rate=50.0)
    return result, export_result(result, "osim"), export_result(result, "mot")


def _coordinate_values(mot, row: int) -> dict[str, float]:
    """Radians for angles, metres for translations (what OpenSim converts inDegrees files to)."""
    out = {}
    for name, v in zip(mot.columns, mot.values[row], strict=True):
        out[name] = v if name in ROOT_COORDINATES[3:] else np.radians(v)
    return out


def _xml_markers_in_ground(root: ET.Element, coords: dict[str, float]) -> dict[str, np.ndarray]:
    """Forward kinematics of the .osim XML as OpenSim defines it: parent offset frame, then the
    CustomJoint's rotations about its axes in order (each in the frame the previous ones turned),
    translations in the parent offset frame, then the inverse of the child offset frame."""

    def frame(el):
        t = np.array(el.findtext("translation").split(), float)
        R = Rotation.from_euler("XYZ", np.array(el.findtext("orientation").split(), float)).as_matrix()
        return R, t, el.findtext("socket_parent").split("/")[-1]

    pose = {"ground": (np.eye(3), np.zeros(3))}
    for joint in root.find(".//JointSet/objects"):
        frames = {f.get("name"): frame(f) for f in joint.find("frames")}
        Rp, tp, parent = frames[joint.findtext("socket_parent_frame")]
        Rc, tc, child = frames[joint.findtext("socket_child_frame")]
        R, t = np.eye(3), np.zeros(3)
        if joint.tag == "CustomJoint":
            for axis in joint.find("SpatialTransform"):
                c = axis.findtext("coordinates").strip()
                value = coords[c] if c else 0.0
                a = np.array(axis.findtext("axis").split(), float)
                if axis.get("name").startswith("rotation"):
                    R = R @ Rotation.from_rotvec(a * value).as_matrix()
                else:
                    t = t + a * value
        R0, t0 = pose[parent]
        Rj, tj = R0 @ Rp, R0 @ tp + t0
        Rj, tj = Rj @ R, Rj @ t + tj  # joint frame of the child
        pose[child] = (Rj @ Rc.T, tj - Rj @ Rc.T @ tc)
    out = {}
    for m in root.find(".//MarkerSet/objects"):
        R, t = pose[m.findtext("socket_parent_frame").split("/")[-1]]
        out[m.get("name")] = R @ np.array(m.findtext("location").split(), float) + t
    return out


def test_osim_model_has_the_bodys_coordinates_ranges_and_markers(exported, body):
    _, osim_path, _ = exported
    root = ET.parse(osim_path).getroot()
    coords = {c.get("name"): c for c in root.iter("Coordinate")}
    assert tuple(coords)[:6] == ROOT_COORDINATES
    assert sorted(coords) == sorted(ROOT_COORDINATES + tuple(body.joint_names))
    for name in body.joint_names:
        lo, hi = map(float, coords[name].findtext("range").split())
        iq = body.model.joints[body.model.getJointId(name)].idx_q
        assert (lo, hi) == (body.lower[iq], body.upper[iq])
    assert [m.get("name") for m in root.iter("Marker")] == list(body.keypoint_names)
    assert {b.get("name") for b in root.iter("Body")} == {c.name for c in body.cones}
    masses = [float(b.findtext("mass")) for b in root.iter("Body")]
    assert 40 < sum(masses) < 120  # an adult at 1000 kg/m^3
    # hands and feet are welded; 13 CustomJoints: root, 12 chains
    kinds = [j.tag for j in root.find(".//JointSet/objects")]
    assert kinds.count("WeldJoint") == 4 and kinds.count("CustomJoint") == 14
    for b in root.iter("Mesh"):
        assert (osim_path.parent / b.findtext("mesh_file")).is_file()


def test_osim_neutral_pose_stands_up_the_y_axis(tmp_path):
    body = Body.from_urdf(None)
    root = ET.parse(write_osim(tmp_path / "m.osim", body, geometry=False)).getroot()
    zero = {c.get("name"): 0.0 for c in root.iter("Coordinate")}
    markers = _xml_markers_in_ground(root, zero)
    head, ankle = markers["Head"], (markers["RAnkle"] + markers["LAnkle"]) / 2
    # all coordinates 0: upright along the ground's Y, facing +X (OpenSim's habit), right at +Z
    assert head[1] - ankle[1] > 1.2
    np.testing.assert_allclose((head - ankle)[[0, 2]], [0.0, 0.0], atol=0.06)
    assert markers["RShoulder"][2] - markers["LShoulder"][2] > 0.3
    assert markers["RBigToe"][0] - markers["RAnkle"][0] > 0.1


def test_mot_moves_the_osim_xml_onto_keypoints_trc(exported, body):
    result, osim_path, mot_path = exported
    root = ET.parse(osim_path).getroot()
    mot = read_mot(mot_path)
    assert mot.columns == ROOT_COORDINATES + tuple(body.joint_names)
    trc = read_trc(result / "keypoints.trc")
    target = to_y_up(trc.points)
    for f in range(len(mot.times)):
        got = _xml_markers_in_ground(root, _coordinate_values(mot, f))
        err = [np.linalg.norm(got[k] - target[f, trc.names.index(k)]) for k in trc.names]
        assert max(err) < MARKER_TOL


def test_xml_kinematics_would_catch_a_wrong_axis_order(exported):
    # the check above is not vacuous: reversing the order of the rotations moves the markers
    result, osim_path, mot_path = exported
    root = ET.parse(osim_path).getroot()
    mot = read_mot(mot_path)
    right = _xml_markers_in_ground(root, _coordinate_values(mot, 0))
    for st in root.iter("SpatialTransform"):
        rots = [a for a in st if a.get("name").startswith("rotation")]
        for a in rots:
            st.remove(a)
        for i, a in enumerate(reversed(rots)):
            st.insert(i, a)
    wrong = _xml_markers_in_ground(root, _coordinate_values(mot, 0))
    assert max(np.linalg.norm(right[k] - wrong[k]) for k in right) > 0.01


def test_osim_joints_put_three_rotations_at_most_between_parts(body):
    joints = osim_joints(body)
    assert joints[0].name == "ground_pelvis" and joints[0].child == "pelvis"
    assert all(len(j.model_joints) <= 3 for j in joints)
    assert sorted(n for j in joints[1:] for n in j.model_joints) == list(range(2, body.model.njoints))


#: Run in a fresh interpreter: OpenSim's wheel carries its own casadi, and importing it after
#: the tracker's casadi (a core dependency, loaded by the suite) fails with an undefined symbol.
_OPENSIM_SCRIPT = """
import json, sys
import numpy as np
import opensim as osim
model = osim.Model(sys.argv[1])
state = model.initSystem()
storage = osim.Storage(sys.argv[2])
model.getSimbodyEngine().convertDegreesToRadians(storage)  # as OpenSim's tools load a .mot
labels = [storage.getColumnLabels().get(i) for i in range(storage.getColumnLabels().getSize())]
coords = model.getCoordinateSet()
missing = [n for n in labels[1:] if not coords.contains(n)]
markers = [model.getMarkerSet().get(i).getName() for i in range(model.getMarkerSet().getSize())]
points = []
for f in range(storage.getSize()):
    row = storage.getStateVector(f).getData()
    for i, name in enumerate(labels[1:]):
        if coords.contains(name):
            coords.get(name).setValue(state, row.get(i), False)
    model.realizePosition(state)
    points.append([model.getMarkerSet().get(m).getLocationInGround(state).to_numpy().tolist() for m in markers])
print(json.dumps(dict(n_coordinates=model.getNumCoordinates(), missing=missing, markers=markers, points=points)))
"""


def run_opensim(osim_path, mot_path) -> dict:
    """Load the model and the motion in the real OpenSim (a subprocess); markers per frame."""
    import json
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-c", _OPENSIM_SCRIPT, str(osim_path), str(mot_path)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(
    importlib.util.find_spec("opensim") is None,
    reason="the real OpenSim check needs the extra: pip install -e '.[opensim]'",
)
def test_real_opensim_moves_the_model_onto_keypoints_trc(exported, body):
    result, osim_path, mot_path = exported
    out = run_opensim(osim_path, mot_path)
    assert out["n_coordinates"] == 6 + len(body.joint_names)
    assert not out["missing"], f"columns that are no coordinate of the model: {out['missing']}"
    trc = read_trc(result / "keypoints.trc")
    target = to_y_up(trc.points)
    got = np.array(out["points"])[:, [out["markers"].index(n) for n in trc.names]]
    assert got.shape == target.shape
    worst = float(np.linalg.norm(got - target, axis=-1).max())
    print(f"opensim: worst marker {worst * 1000:.6f} mm")
    assert worst < MARKER_TOL, f"worst marker error {worst * 1000:.3f} mm"
