"""The parts of a BVH skeleton beyond the joint chains: rigid parts (hands, feet) as joints
without channels, the End Sites of the leaves, and the rest rotations of a T-pose.

Used by ``tracker.io.bvh_skeleton.bvh_skeleton``; see its module docstring for the file's
conventions.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from tracker.body.body import Body


def rigid_parts(body: Body, joint: int) -> list:
    """The body parts carried by ``joint`` other than its own child link (rigid hands, feet),
    as Pinocchio frames, with their cone."""
    model = body.model
    out = []
    for c in getattr(body, "cones", ()):
        if not model.existFrame(c.name):
            continue
        f = model.frames[model.getFrameId(c.name)]
        if f.parentJoint == joint and model.frames[f.parentFrame].name != model.names[joint]:
            out.append((f, c))
    return out


def _owner(model: pin.Model, frame, parts: set) -> str | None:
    """The part (link with a cone) a frame hangs from, walking up its parent frames."""
    f = frame
    while f.name not in parts and f.type != pin.FrameType.JOINT:
        if f.parentFrame == 0:
            return None
        f = model.frames[f.parentFrame]
    return f.name if f.name in parts else None


def end_site(body: Body, joint: int, part: str | None, joint2part: pin.SE3) -> np.ndarray | None:
    """End Site of a leaf, in its BVH joint's link frame (metres): the farthest keypoint of its
    part when one lies beyond 2 cm of the joint (the big toe on a foot, Head on the head), else
    the farthest cone end of the part (the tip of a hand)."""
    model = body.model
    parts = {c.name for c in getattr(body, "cones", ())}
    names = set(body.keypoint_names)
    keypoints, ends = [], []
    for f in model.frames:
        if f.parentJoint == joint and f.name in names and (part is None or _owner(model, f, parts) == part):
            keypoints.append(f.placement.translation)
    for c in getattr(body, "cones", ()):
        f = model.frames[c.frame_id]
        if f.parentJoint == joint and (part is None or c.name == part):
            ends += [f.placement.act(np.array([0.0, 0.0, z])) for z in (c.shape.z1, c.shape.z2)]
    origin = joint2part.translation
    for points in (keypoints, ends):
        far = [p for p in points if np.linalg.norm(p - origin) > 0.02]
        if far:
            p = max(far, key=lambda p: np.linalg.norm(p - origin))
            return joint2part.actInv(p)
    return None


def tpose_rotations(body: Body) -> dict[int, np.ndarray]:
    """Per model joint whose child link is in an arm (from the shoulder's last joint down), the
    rotation ``link2bvh`` that makes the rest pose a T-pose: it turns the shoulder -> elbow line
    of the neutral pose to horizontal, away from the body (palms down)."""
    model = body.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    out: dict[int, np.ndarray] = {}
    for side in "LR":
        sh, el = f"{side}Shoulder", f"{side}Elbow"
        if not (model.existFrame(sh) and model.existFrame(el)):
            continue
        p_sh = data.oMf[model.getFrameId(sh)].translation
        d = data.oMf[model.getFrameId(el)].translation - p_sh
        lateral = np.array([0.0, np.sign(p_sh[1]) or 1.0, 0.0])
        align = Rotation.align_vectors([lateral], [d / np.linalg.norm(d)])[0].as_matrix()
        top = model.frames[model.getFrameId(sh)].parentJoint
        for j in range(top, model.njoints):
            k = j
            while k > 0 and k != top:
                k = model.parents[k]
            if k == top:
                out[j] = align @ data.oMi[j].rotation
    return out
