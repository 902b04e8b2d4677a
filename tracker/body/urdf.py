"""Reading, validating and rescaling the body's URDF file.

The URDF is the single source of truth of the body. Besides standard URDF it carries one
``<tracker:cone a b k z1 z2 xyz rpy/>`` element per body part (namespace ``CONE_NS``), the
truncated elliptical cone of that part placed in the link frame. Keypoints are links attached
by a fixed joint whose name ends with ``_keypoint``; the keypoint is named after the child link.
A keypoint link may hold a ``<tracker:landmark xyz/>``: where a 2-D detector's keypoint of that
name lies on this subject, in the keypoint's frame, metres (``tracker.track.landmarks``).
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tracker.body.cone import ConeShape
from tracker.errors import ModelError

CONE_NS = "https://github.com/tracker-mocap/tracker/urdf"
CONE_TAG = f"{{{CONE_NS}}}cone"
LANDMARK_TAG = f"{{{CONE_NS}}}landmark"
KEYPOINT_SUFFIX = "_keypoint"


@dataclass(frozen=True)
class ConeSpec:
    """A cone as written in the URDF.

    Attributes:
        link: name of the link (body part) carrying the cone.
        shape: the cone's shape parameters.
        xyz: (3,) translation of the cone frame in the link frame, metres.
        rpy: (3,) URDF roll, pitch, yaw of the cone frame in the link frame, radians.
    """

    link: str
    shape: ConeShape
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]


@dataclass(frozen=True)
class JointSpec:
    """A joint as written in the URDF (only what the tracker needs)."""

    name: str
    kind: str
    parent: str
    child: str
    lower: float | None
    upper: float | None


@dataclass(frozen=True)
class UrdfDescription:
    """What tracker reads from a URDF besides Pinocchio's kinematics.

    Attributes:
        source: file name (or "<string>") for error messages.
        xml: the URDF text.
        cones: cone specs in file order.
        joints: all joints in file order.
        keypoints: keypoint names in file order.
        landmarks: keypoint name -> (3,) the detector landmark's offset in the keypoint's frame,
            metres (only the keypoints that have one).
    """

    source: str
    xml: str
    cones: tuple[ConeSpec, ...]
    joints: tuple[JointSpec, ...]
    keypoints: tuple[str, ...]
    landmarks: dict = field(default_factory=dict)


def _floats(text: str | None, n: int, where: str, field: str) -> tuple[float, ...]:
    if text is None:
        raise ModelError(f"{where}: missing attribute {field!r}")
    try:
        values = tuple(float(x) for x in text.split())
    except ValueError:
        raise ModelError(f"{where}: attribute {field!r} is not numeric: {text!r}") from None
    if len(values) != n or not all(np.isfinite(values)):
        raise ModelError(f"{where}: attribute {field!r} needs {n} finite numbers, got {text!r}")
    return values


def _is_body_part(link: ET.Element) -> bool:
    """A link with geometry or mass is a body part and must carry a cone."""
    return any(link.find(tag) is not None for tag in ("visual", "collision", "inertial"))


def parse_urdf(xml: str, source: str = "<string>") -> UrdfDescription:
    """Parse and validate the tracker-specific content of a URDF.

    Raises:
        ModelError: naming the file, the link or joint and the field, when a body part
            (a link with visual, collision or inertial) has no cone, a cone field is missing
            or invalid, a revolute or prismatic joint has no ``<limit lower upper>``, a
            continuous joint is used, or no cone is present at all.
    """
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise ModelError(f"{source}: not valid XML ({exc})") from None
    if root.tag != "robot":
        raise ModelError(f"{source}: root element is <{root.tag}>, expected <robot>")
    cones = []
    for link in root.findall("link"):
        name = link.get("name")
        where = f"{source}: link {name!r}"
        elems = link.findall(CONE_TAG)
        if len(elems) > 1:
            raise ModelError(f"{where}: has {len(elems)} <tracker:cone> elements, expected one")
        if not elems:
            if _is_body_part(link):
                raise ModelError(
                    f"{where}: body part without cone parameters (add a <tracker:cone a b k z1 z2 "
                    f'xyz rpy/> element, xmlns:tracker="{CONE_NS}")'
                )
            continue
        e = elems[0]
        a, b, k, z1, z2 = (_floats(e.get(f), 1, where, f)[0] for f in ("a", "b", "k", "z1", "z2"))
        shape = ConeShape(a, b, k, z1, z2)
        shape.validate(where)
        xyz = _floats(e.get("xyz", "0 0 0"), 3, where, "cone xyz")
        rpy = _floats(e.get("rpy", "0 0 0"), 3, where, "cone rpy")
        cones.append(ConeSpec(name, shape, xyz, rpy))
    if not cones:
        raise ModelError(f"{source}: no <tracker:cone> element in any link: no body parts to track")
    joints, keypoints = [], []
    for j in root.findall("joint"):
        name, kind = j.get("name"), j.get("type")
        where = f"{source}: joint {name!r}"
        parent, child = j.find("parent"), j.find("child")
        if parent is None or child is None:
            raise ModelError(f"{where}: missing <parent> or <child>")
        lower = upper = None
        if kind == "continuous":
            raise ModelError(f"{where}: continuous joints have no limits; use a revolute joint with <limit>")
        if kind in ("revolute", "prismatic"):
            lim = j.find("limit")
            if lim is None or lim.get("lower") is None or lim.get("upper") is None:
                raise ModelError(f"{where}: joint without limits (needs <limit lower=... upper=...>)")
            lower = _floats(lim.get("lower"), 1, where, "limit lower")[0]
            upper = _floats(lim.get("upper"), 1, where, "limit upper")[0]
            if not lower < upper:
                raise ModelError(f"{where}: limit lower={lower} is not below upper={upper}")
        joints.append(JointSpec(name, kind, parent.get("link"), child.get("link"), lower, upper))
        if kind == "fixed" and name.endswith(KEYPOINT_SUFFIX):
            keypoints.append(child.get("link"))
    landmarks = {}
    for link in root.findall("link"):
        elems = link.findall(LANDMARK_TAG)
        if not elems:
            continue
        name = link.get("name")
        where = f"{source}: link {name!r}"
        if name not in keypoints or len(elems) > 1:
            raise ModelError(f"{where}: a <tracker:landmark> belongs in a keypoint link, once")
        landmarks[name] = _floats(elems[0].get("xyz"), 3, where, "landmark xyz")
    return UrdfDescription(source, xml, tuple(cones), tuple(joints), tuple(keypoints), landmarks)


def set_landmarks(xml: str, offsets: dict) -> str:
    """The URDF text with each keypoint link's ``<tracker:landmark xyz/>`` set to ``offsets``
    (keypoint name -> (3,) metres; the others' landmarks removed)."""
    tree = ET.fromstring(xml)
    for link in tree.findall("link"):
        for old in link.findall(LANDMARK_TAG):
            link.remove(old)
        offset = offsets.get(link.get("name"))
        if offset is not None:
            ET.SubElement(link, LANDMARK_TAG, {"xyz": _fmt(np.asarray(offset, float))})
    ET.register_namespace("tracker", CONE_NS)
    return ET.tostring(tree, encoding="unicode")


def read_urdf(path: str | Path) -> UrdfDescription:
    """Read and validate a URDF file (see parse_urdf)."""
    path = Path(path)
    try:
        xml = path.read_text()
    except OSError as exc:
        raise ModelError(f"{path}: cannot read the URDF ({exc.strerror})") from None
    return parse_urdf(xml, str(path))


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def _rpy_matrix(rpy) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def scale_urdf(xml: str, link_scales: dict[str, np.ndarray]) -> str:
    """Rescale a URDF's segments.

    Each link's scale is a diagonal (sx, sy, sz) in the link frame. It multiplies the origins
    of the link's child joints (hence its distal joint centres and keypoints) and the cone's
    placement; the cone's axial length and half-axes scale by the stretch of the cone's
    own axes under that diagonal (exact for cones aligned with the link axes). Links not in
    ``link_scales`` keep their size.

    Args:
        xml: URDF text.
        link_scales: link name -> (3,) positive scale factors.

    Returns:
        the rescaled URDF text.
    """
    root = ET.fromstring(xml)
    tree = copy.deepcopy(root)
    scales = {name: np.asarray(s, float) * np.ones(3) for name, s in link_scales.items()}
    for joint in tree.findall("joint"):
        parent = joint.find("parent").get("link")
        origin = joint.find("origin")
        if parent in scales and origin is not None:
            xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
            origin.set("xyz", _fmt(xyz * scales[parent]))
    for link in tree.findall("link"):
        s = scales.get(link.get("name"))
        cone = link.find(CONE_TAG)
        if s is None or cone is None:
            continue
        rpy = [float(v) for v in cone.get("rpy", "0 0 0").split()]
        xyz = np.array([float(v) for v in cone.get("xyz", "0 0 0").split()])
        stretch = np.linalg.norm(s[:, None] * _rpy_matrix(rpy), axis=0)  # of cone x, y, z axes
        shape = ConeShape(*(float(cone.get(f)) for f in ("a", "b", "k", "z1", "z2")))
        new = shape.scaled(axial=stretch[2], radial_a=stretch[0], radial_b=stretch[1])
        for f in ("a", "b", "k", "z1", "z2"):
            cone.set(f, repr(float(getattr(new, f))))
        cone.set("xyz", _fmt(xyz * s))
        for visual in link.findall("visual"):
            o = visual.find("origin")
            if o is not None:
                o.set("xyz", _fmt(np.array([float(v) for v in o.get("xyz", "0 0 0").split()]) * s))
            mesh = visual.find("geometry/mesh")
            if mesh is not None:
                old = np.array([float(v) for v in mesh.get("scale", "1 1 1").split()])
                mesh.set("scale", _fmt(old * stretch))
    ET.register_namespace("tracker", CONE_NS)
    return ET.tostring(tree, encoding="unicode")
