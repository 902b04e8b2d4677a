"""OpenSim model (.osim) of a body, and the coordinates of a motion on it.

``write_osim(path, body)`` writes the body as an OpenSim 4 model: one OpenSim body per body
part (the links with a cone), in OpenSim's axes (X forward, Y up, Z right:
``tracker.io.axes.LINK_TO_OSIM_BODY``); one ``CustomJoint`` per chain of 1-3 revolute joints
between two parts, whose coordinates are the body's joint names with their ranges (radians) and
rotation axes; ``WeldJoint`` for the rigid hands and feet; the root is ``ground_pelvis``, turning
about Z (``pelvis_tilt``), X (``pelvis_list``), Y (``pelvis_rotation``) then translating
(``pelvis_tx, ty, tz``) in a Y-up ground (``tracker.io.axes.ZUP_TO_YUP``, Pose2Sim's). Markers
sit at the body's keypoints. Masses and inertias are those of the cones at 1000 kg/m^3, and each
part's cone is attached as an OBJ mesh (written in ``<stem>_geometry/``).

``root_coordinates(qs)`` gives ground_pelvis's coordinates of configurations q; the other
coordinates are q's joint angles. ``tracker.io.mot.write_mot`` writes them (metres, degrees), so
a motion's .mot loads onto the model as it is.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from tracker.body.body import Body
from tracker.errors import ModelError
from tracker.io.axes import LINK_TO_OSIM_BODY as S
from tracker.io.axes import ZUP_TO_YUP as Y

#: The root coordinates, in the order of ground_pelvis's transform axes.
ROOT_COORDINATES = ("pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty", "pelvis_tz")
#: Density of the parts for their masses and inertias, kg/m^3.
DENSITY = 1000.0
_TOL = 1e-9


@dataclass(frozen=True)
class OsimJoint:
    """One joint of the OpenSim model.

    Attributes:
        name: joint name (the child part's name, ``ground_pelvis`` for the root).
        parent: parent part name (``ground`` for the root).
        child: child part name.
        parent2joint: placement of the joint frame in the parent part's link frame (ours).
        child2joint: placement of the joint frame in the child part's link frame (ours).
        model_joints: Pinocchio joint ids of the chain (empty for a weld).
    """

    name: str
    parent: str
    child: str
    parent2joint: pin.SE3
    child2joint: pin.SE3
    model_joints: tuple[int, ...]


def osim_joints(body: Body) -> list[OsimJoint]:
    """The joint tree of the OpenSim model of ``body``, parents before children.

    Raises:
        ModelError: a joint OpenSim's CustomJoint cannot hold as written here (not revolute,
            more than 3 rotations between two parts, translated or rotated joints inside a chain).
    """
    model = body.model
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    from tracker.io.bvh_skeleton import _check_joints

    _check_joints(model, data)
    parts = [c.name for c in body.cones]
    frame_of = {p: model.frames[model.getFrameId(p)] for p in parts}
    # the part that a joint moves directly (its child link), the others on it are welded
    primary = {}
    for p in parts:
        f = frame_of[p]
        if model.frames[f.parentFrame].name == model.names[f.parentJoint]:
            primary[f.parentJoint] = p
    root = primary.get(1)
    if root is None:
        raise ModelError(f"{body.description.source}: no body part on the root joint")
    joints = []
    for p in parts:
        f = frame_of[p]
        j = f.parentJoint
        child2joint = f.placement.inverse()
        if primary.get(j) != p:  # welded on the part its joint moves
            q = primary.get(j)
            if q is None:
                raise ModelError(f"{body.description.source}: part {p!r} has no moving part to weld on")
            parent2joint = frame_of[q].placement.inverse() * f.placement
            joints.append(OsimJoint(_weld_name(model, f), q, p, parent2joint, pin.SE3.Identity(), ()))
            continue
        if j == 1:
            continue
        chain = [j]
        while model.parents[chain[0]] not in primary:
            chain.insert(0, model.parents[chain[0]])
        if len(chain) > 3:
            raise ModelError(f"osim: {len(chain)} joints between two parts at {model.names[j]!r}, at most 3")
        for k in chain[1:]:
            P = model.jointPlacements[k]
            if np.abs(P.translation).max() > _TOL or np.abs(P.rotation - np.eye(3)).max() > _TOL:
                raise ModelError(f"osim: joint {model.names[k]!r} is not at its parent joint's origin")
        parent_part = primary[model.parents[chain[0]]]
        parent2joint = frame_of[parent_part].placement.inverse() * model.jointPlacements[chain[0]]
        joints.append(OsimJoint(p, parent_part, p, parent2joint, child2joint, tuple(chain)))
    joints.sort(key=lambda jt: _depth(jt, joints))
    return [OsimJoint("ground_pelvis", "ground", root, pin.SE3.Identity(), frame_of[root].placement.inverse(),
                      (1,))] + joints  # fmt: skip


def _weld_name(model: pin.Model, frame) -> str:
    parent = model.frames[frame.parentFrame]
    return parent.name if parent.type == pin.FrameType.FIXED_JOINT else f"{frame.name}_weld"


def _depth(joint: OsimJoint, joints: list[OsimJoint]) -> int:
    by_child = {j.child: j for j in joints}
    d, p = 0, joint.parent
    while p in by_child:
        d, p = d + 1, by_child[p].parent
    return d


def _axis(data: pin.Data, joint: int) -> np.ndarray:
    Sj = np.asarray(data.joints[joint].S, float).reshape(6)
    return Sj[3:] / np.linalg.norm(Sj[3:])


def _to_osim(M: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
    """Translation and body-fixed XYZ Euler angles (OpenSim's ``orientation``) of a placement
    of ours, in OpenSim body axes."""
    R = S @ M.rotation @ S.T
    return S @ M.translation, Rotation.from_matrix(R).as_euler("XYZ")


def root_coordinates(qs: np.ndarray) -> np.ndarray:
    """(F, 6) ground_pelvis coordinates of the free-flyer part of q (F, >= 7): pelvis_tilt,
    list, rotation (radians, unwrapped over frames) and pelvis_tx, ty, tz (metres, Y-up)."""
    qs = np.atleast_2d(np.asarray(qs, float))
    quat = qs[:, 3:7] / np.linalg.norm(qs[:, 3:7], axis=1, keepdims=True)
    # pelvis body axes -> ground axes: Y (world <- pelvis link) S^T
    R = Y @ Rotation.from_quat(quat).as_matrix() @ S.T
    euler = np.unwrap(Rotation.from_matrix(R).as_euler("ZXY"), axis=0)
    return np.hstack([euler, qs[:, :3] @ Y.T])


def cone_mass_properties(shape, n: int = 200) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), centre of mass (3,) and inertia about it (3, 3), cone frame, of a solid cone
    of DENSITY (midpoint rule over ``n`` elliptical slices)."""
    z = shape.z1 + (np.arange(n) + 0.5) * (shape.z2 - shape.z1) / n
    dz = (shape.z2 - shape.z1) / n
    A, B = shape.a * (1 + shape.k * z), shape.b * (1 + shape.k * z)
    dm = DENSITY * np.pi * A * B * dz
    m = dm.sum()
    zc = (dm * z).sum() / m
    Ixx = (dm * (B**2 / 4 + (z - zc) ** 2)).sum()
    Iyy = (dm * (A**2 / 4 + (z - zc) ** 2)).sum()
    Izz = (dm * (A**2 + B**2) / 4).sum()
    return float(m), np.array([0.0, 0.0, zc]), np.diag([Ixx, Iyy, Izz])


def _v(x) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(x))


def _write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    lines = [f"v {_v(v)}" for v in vertices] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def _coordinate(name: str, lo: float, hi: float, clamped: bool) -> str:
    return (f'<Coordinate name="{name}"><default_value>0</default_value><range>{_v([lo, hi])}</range>'
            f"<clamped>{'true' if clamped else 'false'}</clamped><locked>false</locked></Coordinate>")  # fmt: skip


def _transform_axis(name: str, axis, coordinate: str | None) -> str:
    if coordinate is None:
        return (f'<TransformAxis name="{name}"><coordinates></coordinates><axis>{_v(axis)}</axis>'
                '<Constant name="function"><value>0</value></Constant></TransformAxis>')  # fmt: skip
    return (f'<TransformAxis name="{name}"><coordinates>{coordinate}</coordinates><axis>{_v(axis)}</axis>'
            '<LinearFunction name="function"><coefficients>1 0</coefficients></LinearFunction></TransformAxis>')  # fmt: skip


def _offset_frame(name: str, parent_path: str, M: pin.SE3) -> str:
    t, rpy = _to_osim(M)
    return (f'<PhysicalOffsetFrame name="{name}"><socket_parent>{parent_path}</socket_parent>'
            f"<translation>{_v(t)}</translation><orientation>{_v(rpy)}</orientation></PhysicalOffsetFrame>")  # fmt: skip


def _part_path(name: str) -> str:
    return "/ground" if name == "ground" else f"/bodyset/{name}"


def _joint_xml(body: Body, data: pin.Data, jt: OsimJoint) -> str:
    model = body.model
    frames = (_offset_frame(f"{jt.parent}_offset", _part_path(jt.parent), jt.parent2joint)
              + _offset_frame(f"{jt.child}_offset", _part_path(jt.child), jt.child2joint))  # fmt: skip
    sockets = (f"<socket_parent_frame>{jt.parent}_offset</socket_parent_frame>"
               f"<socket_child_frame>{jt.child}_offset</socket_child_frame>")  # fmt: skip
    if not jt.model_joints:
        return f'<WeldJoint name="{jt.name}">{sockets}<frames>{frames}</frames></WeldJoint>'
    if jt.model_joints == (1,):
        coords = "".join(_coordinate(n, -4 * np.pi, 4 * np.pi, False) for n in ROOT_COORDINATES[:3])
        coords += "".join(_coordinate(n, -100.0, 100.0, False) for n in ROOT_COORDINATES[3:])
        # Z (tilt), X (list), Y (rotation), then the ground's X, Y, Z
        rotations = zip(np.eye(3)[[2, 0, 1]], ROOT_COORDINATES[:3], strict=True)
        axes = [(f"rotation{i + 1}", e, n) for i, (e, n) in enumerate(rotations)]
        translations = zip(np.eye(3), ROOT_COORDINATES[3:], strict=True)
        axes += [(f"translation{i + 1}", e, n) for i, (e, n) in enumerate(translations)]
    else:
        coords, axes = "", []
        used = []
        for j in jt.model_joints:
            iq = model.joints[j].idx_q
            coords += _coordinate(
                model.names[j], model.lowerPositionLimit[iq], model.upperPositionLimit[iq], True
            )
            a = S @ _axis(data, j)
            axes.append((f"rotation{len(axes) + 1}", a, model.names[j]))
            used.append(a)
        # OpenSim wants three independent rotation axes: fill with constant ones
        for e in np.eye(3):
            if len(used) == 3:
                break
            if np.linalg.matrix_rank(np.array([*used, e]), tol=1e-6) == len(used) + 1:
                used.append(e)
                axes.append((f"rotation{len(axes) + 1}", e, None))
        axes += [(f"translation{i + 1}", e, None) for i, e in enumerate(np.eye(3))]
    spatial = "".join(_transform_axis(*a) for a in axes)
    return (f'<CustomJoint name="{jt.name}">{sockets}<coordinates>{coords}</coordinates>'
            f"<frames>{frames}</frames><SpatialTransform>{spatial}</SpatialTransform></CustomJoint>")  # fmt: skip


def write_osim(path: str | os.PathLike, body: Body, *, name: str = "tracker", geometry: bool = True) -> Path:
    """Write ``body`` as an OpenSim 4 model (see the module docstring).

    Args:
        path: the .osim file.
        body: the (subject-scaled) body.
        name: the model's name.
        geometry: write each part's cone as ``<stem>_geometry/<part>.obj`` and attach it.

    Returns:
        the path written.
    """
    path = Path(path)
    model = body.model
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    joints = osim_joints(body)
    geo_dir = path.parent / f"{path.stem}_geometry"
    if geometry:
        geo_dir.mkdir(parents=True, exist_ok=True)
    bodies = []
    for cone in body.cones:
        m, c, inertia = cone_mass_properties(cone.shape)
        R = S @ cone.link2cone.rotation
        com = S @ cone.link2cone.act(c)
        Ib = R @ inertia @ R.T
        inertia_txt = _v([Ib[0, 0], Ib[1, 1], Ib[2, 2], Ib[0, 1], Ib[0, 2], Ib[1, 2]])
        geo = ""
        if geometry:
            vertices, faces = cone.shape.mesh(24)
            vertices = (vertices @ cone.link2cone.rotation.T + cone.link2cone.translation) @ S.T
            _write_obj(geo_dir / f"{cone.name}.obj", vertices, faces)
            geo = (f'<attached_geometry><Mesh name="{cone.name}_geom"><mesh_file>{escape(geo_dir.name)}/'
                   f"{cone.name}.obj</mesh_file></Mesh></attached_geometry>")  # fmt: skip
        bodies.append(f'<Body name="{cone.name}"><mass>{m!r}</mass><mass_center>{_v(com)}</mass_center>'
                      f"<inertia>{inertia_txt}</inertia>{geo}</Body>")  # fmt: skip
    part_of = {}
    for f in model.frames:
        if f.name in body.keypoint_names:
            part_of[f.name] = f
    markers = []
    parts = {c.name: model.frames[model.getFrameId(c.name)] for c in body.cones}
    for k in body.keypoint_names:
        f = part_of[k]
        owner = _owner_part(model, f, parts)
        t = S @ (parts[owner].placement.inverse() * f.placement).translation
        markers.append(f'<Marker name="{k}"><socket_parent_frame>/bodyset/{owner}</socket_parent_frame>'
                       f"<location>{_v(t)}</location><fixed>false</fixed></Marker>")  # fmt: skip
    xml = "\n".join([
        '<?xml version="1.0" encoding="UTF-8" ?>',
        '<OpenSimDocument Version="40000">',
        f'<Model name="{escape(name)}">',
        "<credits>tracker (markerless multi-camera tracking): the tracked body</credits>",
        "<gravity>0 -9.80665 0</gravity>",
        "<length_units>meters</length_units><force_units>N</force_units>",
        '<Ground name="ground"/>',
        '<BodySet name="bodyset"><objects>', *bodies, "</objects></BodySet>",
        '<JointSet name="jointset"><objects>', *(_joint_xml(body, data, jt) for jt in joints), "</objects></JointSet>",
        '<MarkerSet name="markerset"><objects>', *markers, "</objects></MarkerSet>",
        "</Model>",
        "</OpenSimDocument>",
    ])  # fmt: skip
    path.write_text(xml + "\n")
    return path


def _owner_part(model: pin.Model, frame, parts: dict) -> str:
    """The body part a keypoint frame hangs from (walking up its parent frames)."""
    f = frame
    while f.name not in parts:
        if f.parentFrame == 0 or model.frames[f.parentFrame] is f:
            raise ModelError(f"osim: keypoint {frame.name!r} is on no body part")
        f = model.frames[f.parentFrame]
    return f.name
