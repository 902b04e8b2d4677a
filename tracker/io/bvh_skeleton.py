"""The BVH skeleton of a body (``bvh_skeleton``): its joints, channels, offsets, End Sites and
rest pose, the hierarchy on which ``tracker.io.bvh`` writes a motion.

Hierarchy: the free-flyer becomes the ROOT (6 channels: positions, then three rotations); each
chain of 1-3 revolute joints that share an origin (zero translation between them, no branch)
becomes one BVH JOINT named after its child link (``thigh_l``, ``forearm_r``, ...), with
``OFFSET`` the placement of its first joint in the parent's frame. Rigid parts (hands, feet)
are joints without channels at their origin (wrist, ankle), so the forearm and shank bones end
there. Leaves get an ``End Site`` at their part's farthest keypoint (the big toe, Head) or, with
none beyond 2 cm, its farthest cone end (the tip of the hand).

Rest pose (``rest``): "tpose" (default) turns the arms, from the shoulder down, horizontal and
away from the body in the hierarchy's offsets (palms down), the rest retargeting tools expect;
"zero" keeps the body's neutral pose (arms down).

Rotation channels. A chain whose joint axes are distinct +-x/y/z axes in its BVH frame and
whose placements carry no rotation (the shipped body, but for the shoulders of a T-pose) is
written exactly: one channel per joint, in chain order, value ``+-q`` in degrees (BVH composes
``R = R(ch1) R(ch2) R(ch3)``, the same order as the chain). ``pad`` (default) adds the missing
axes, always zero, to the 1- and 2-DOF joints, because Blender's importer reads joints with 0 or
3 rotation channels only; ``pad=False`` writes no always-zero channel. Any other chain (rotated placements, tilted
axes, the T-pose shoulders) is written as intrinsic Z-X-Y Euler angles of its local rotation.

Units and axes (BVH has no field for them): offsets and root positions in centimetres by
default (``units="m"`` for metres), Y-up by default (BVH's habit, what Blender's importer
expects): file ``(X, Y, Z) = (y, z, x)`` of the library's Z-up world (x forward, y left,
z up). ``up="z"`` keeps the world axes. See docs/formats.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from tracker.body.body import Body
from tracker.errors import ModelError
from tracker.io.axes import ZUP_TO_YUP
from tracker.io.bvh_parts import end_site, rigid_parts, tpose_rotations

#: File units per metre.
UNIT_SCALE = {"m": 1.0, "cm": 100.0}
#: World (Z-up) -> file axes: rows are the file's X, Y, Z in world coordinates (Y-up: the one
#: convention of every Y-up file, ``tracker.io.axes``).
AXES = {"y": ZUP_TO_YUP, "z": np.eye(3)}
#: Euler order (file axes) of the chains written as generic rotations.
GENERIC_ORDER = "ZXY"
_TOL = 1e-9


@dataclass(frozen=True)
class BvhJoint:
    """One BVH joint.

    Attributes:
        name: joint name in the file.
        parent: index of the parent in ``BvhSkeleton.joints``, -1 for the root.
        offset: (3,) origin in the parent's frame, file units and axes.
        channels: channel names, e.g. ("Yrotation", "Xrotation", "Zrotation").
        model_joints: the Pinocchio joint ids the BVH joint stands for (chain order).
        exact: True when the channels are the chain's own axes (values +-q); False for Euler.
        signs: per channel, the sign of q (exact chains), 0 for a padded channel.
        q_index: per channel, the q index it reads (exact chains), -1 for a padded channel.
        end_site: (3,) End Site offset (file units and axes) or None.
        link2bvh: (3, 3) rotation from the link frame to the joint's BVH frame (identity but in
            the arms of a T-pose rest): a link-frame vector v is ``link2bvh @ v`` there.
        joint2part: placement of the part in its model joint's frame (rigid parts; identity for
            the others).
    """

    name: str
    parent: int
    offset: np.ndarray
    channels: tuple[str, ...]
    model_joints: tuple[int, ...]
    exact: bool
    signs: tuple[int, ...]
    q_index: tuple[int, ...]
    end_site: np.ndarray | None
    link2bvh: np.ndarray = field(default_factory=lambda: np.eye(3))
    joint2part: pin.SE3 = field(default_factory=pin.SE3.Identity)


@dataclass(frozen=True)
class BvhSkeleton:
    """The BVH hierarchy built from a body (``bvh_skeleton``).

    Attributes:
        joints: the joints in file order (depth first, parents before children).
        scale: file units per metre.
        units: "cm" or "m".
        axes: (3, 3) world -> file axes.
    """

    joints: tuple[BvhJoint, ...]
    scale: float
    units: str
    axes: np.ndarray

    @property
    def n_channels(self) -> int:
        """Channels per frame."""
        return sum(len(j.channels) for j in self.joints)

    def children(self, index: int) -> list[int]:
        """Indices of the children of joint ``index``."""
        return [i for i, j in enumerate(self.joints) if j.parent == index]


def _axis_letter(axis_file: np.ndarray) -> tuple[str, int] | None:
    """("X"|"Y"|"Z", sign) when ``axis_file`` is +-a unit axis, else None."""
    i = int(np.argmax(np.abs(axis_file)))
    if abs(abs(axis_file[i]) - 1) > 1e-9 or np.abs(np.delete(axis_file, i)).max() > 1e-9:
        return None
    return "XYZ"[i], int(np.sign(axis_file[i]))


def _link_name(model: pin.Model, joint: int) -> str:
    """Name of the link (BODY frame) carried by ``joint`` directly, or the joint's name."""
    for f in model.frames:
        if f.parentJoint == joint and f.type == pin.FrameType.BODY:
            parent = model.frames[f.parentFrame]
            if parent.type == pin.FrameType.JOINT and parent.name == model.names[joint]:
                return f.name
    return model.names[joint]


def _check_joints(model: pin.Model, data: pin.Data) -> None:
    if model.njoints < 2 or model.joints[1].shortname() != "JointModelFreeFlyer":
        raise ModelError("BVH export needs a free-flyer root joint (Body models have one)")
    for j in range(2, model.njoints):
        jm = model.joints[j]
        S = np.asarray(data.joints[j].S, float)
        revolute = jm.nq == 1 and jm.nv == 1 and np.abs(S[:3]).max() < _TOL and np.abs(S[3:]).max() > 0.5
        if not revolute:
            raise ModelError(
                f"BVH export: joint {model.names[j]!r} is a {jm.shortname()} (nq={jm.nq}); "
                "only the free-flyer root and 1-DOF revolute joints are supported"
            )


def _joint_axis(data: pin.Data, joint: int) -> np.ndarray:
    """(3,) rotation axis of a revolute joint, in its own frame (its motion subspace)."""
    S = np.asarray(data.joints[joint].S, float).reshape(6)
    return S[3:] / np.linalg.norm(S[3:])


def _chains(model: pin.Model) -> list[list[int]]:
    """Group the revolute joints into chains: a joint joins its parent's chain when the parent
    is revolute, has no other child, the chain has fewer than 3 joints and the joint's origin
    coincides with the parent's (zero translation in its placement)."""
    children: dict[int, list[int]] = {j: [] for j in range(model.njoints)}
    for j in range(2, model.njoints):
        children[model.parents[j]].append(j)
    chain_of: dict[int, list[int]] = {}
    chains: list[list[int]] = []
    for j in range(2, model.njoints):
        p = model.parents[j]
        chain = chain_of.get(p)
        merge = (
            chain is not None
            and len(children[p]) == 1
            and len(chain) < 3
            and np.abs(model.jointPlacements[j].translation).max() < _TOL
        )
        if merge:
            chain.append(j)
        else:
            chain = [j]
            chains.append(chain)
        chain_of[j] = chain
    return chains


def bvh_skeleton(
    body: Body, units: str = "cm", up: str = "y", pad: bool = True, rest: str = "tpose"
) -> BvhSkeleton:
    """The BVH hierarchy of a body.

    Args:
        body: the body (free-flyer root, 1-DOF revolute joints).
        units: "cm" or "m", the unit of offsets and root positions in the file.
        up: "y" (BVH's habit, Blender) or "z" (the library's world axes).
        pad: give every joint that rotates three rotation channels (zero-padded; Blender needs it).
        rest: "tpose" (the file's rest pose has the arms horizontal, palms down) or "zero" (the
            rest pose is the body's neutral pose, arms down).

    Raises:
        ModelError: a joint the format cannot hold (prismatic, multi-DOF, no free-flyer root).
        ValueError: unknown units, up axis or rest pose.
    """
    if units not in UNIT_SCALE:
        raise ValueError(f"units must be one of {sorted(UNIT_SCALE)}, got {units!r}")
    if up not in AXES:
        raise ValueError(f"up must be 'y' or 'z', got {up!r}")
    if rest not in ("tpose", "zero"):
        raise ValueError(f"rest must be 'tpose' or 'zero', got {rest!r}")
    model = body.model
    M, scale = AXES[up], UNIT_SCALE[units]
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    _check_joints(model, data)
    link2bvh = tpose_rotations(body) if rest == "tpose" else {}
    eye = np.eye(3)

    # root rotation order: world yaw (z), pitch (y), roll (x) in file axes
    root_order = "".join("XYZ"[int(np.argmax(np.abs(M @ e)))] for e in np.eye(3)[::-1])
    chains = _chains(model)
    joints: list[BvhJoint] = []
    last_of_chain = {1: 0}
    root_channels = ("Xposition", "Yposition", "Zposition", *(f"{a}rotation" for a in root_order))
    joints.append(BvhJoint("pelvis" if model.existFrame("pelvis") else model.names[1], -1,
                           np.zeros(3), root_channels, (1,), False, (), (), None))  # fmt: skip
    used = {joints[0].name}
    has_child = {0: False}
    part_of: dict[int, str | None] = {
        0: _link_name(model, 1) if model.existFrame(_link_name(model, 1)) else None
    }

    def unique(name: str) -> str:
        while name in used:
            name += "_"
        used.add(name)
        return name

    for chain in chains:
        first, last = chain[0], chain[-1]
        parent = last_of_chain[model.parents[first]]
        has_child[parent] = True
        A_p = joints[parent].link2bvh
        A = link2bvh.get(last, eye)
        placements = [model.jointPlacements[j] for j in chain]
        axes = [M @ A_p @ _joint_axis(data, j) for j in chain]
        letters = [_axis_letter(a) for a in axes]
        exact = (
            all(L is not None for L in letters)
            and len({L[0] for L in letters}) == len(letters)
            and all(np.abs(P.rotation - eye).max() < _TOL for P in placements)
            and np.abs(A_p - A).max() < _TOL
        )
        if exact:
            channels = [f"{L[0]}rotation" for L in letters]
            signs = [L[1] for L in letters]
            q_index = [model.joints[j].idx_q for j in chain]
            if pad:
                for a in "XYZ":
                    if f"{a}rotation" not in channels:
                        channels.append(f"{a}rotation")
                        signs.append(0)
                        q_index.append(-1)
        else:
            channels = [f"{a}rotation" for a in GENERIC_ORDER]
            signs, q_index = [], []
        link = _link_name(model, last)
        offset = M @ A_p @ placements[0].translation * scale
        joints.append(BvhJoint(unique(link), parent, offset, tuple(channels), tuple(chain), exact,
                               tuple(signs), tuple(q_index), None, A))  # fmt: skip
        index = len(joints) - 1
        last_of_chain[last] = index
        has_child[index] = False
        part_of[index] = link
        # rigid parts on this joint (hands, feet): joints without channels
        for f, cone in rigid_parts(body, last):
            A_part = A @ f.placement.rotation
            joints.append(BvhJoint(unique(cone.name), index, M @ A @ f.placement.translation * scale, (),
                                   (last,), True, (), (), None, A_part, f.placement))  # fmt: skip
            has_child[index] = True
            has_child[len(joints) - 1] = False
            part_of[len(joints) - 1] = cone.name
    # End Sites on the leaves
    for i, jt in enumerate(joints):
        if not has_child.get(i, False):
            p = end_site(body, jt.model_joints[-1], part_of.get(i), jt.joint2part)
            if p is not None:
                joints[i] = replace(jt, end_site=M @ jt.link2bvh @ p * scale)
    return BvhSkeleton(tuple(joints), scale, units, M)
