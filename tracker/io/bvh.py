"""BVH export: a motion q of the body as a Biovision Hierarchy file, on the skeleton of
``tracker.io.bvh_skeleton`` (whose docstring gives the file's conventions: hierarchy, rest pose,
rotation channels, units and axes; see also docs/formats.md).

Per frame, the root's channels are its position (file units and axes) and the Euler angles of
its rotation; an exact chain's channels are ``+-q`` in degrees (0 for a padded channel), any
other chain's the Euler angles of its local rotation, unwrapped over frames
(:func:`bvh_motion`). :func:`format_bvh` makes the text, :func:`write_bvh` the file.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from tracker.body.body import Body
from tracker.errors import FormatError
from tracker.io.bvh_skeleton import BvhSkeleton, bvh_skeleton


def bvh_motion(skeleton: BvhSkeleton, body: Body, qs: np.ndarray) -> np.ndarray:
    """Channel values of every frame, (F, n_channels): positions in file units, angles in degrees.

    Args:
        skeleton: from :func:`bvh_skeleton` for this body.
        body: the body.
        qs: (F, nq) configurations.
    """
    qs = np.atleast_2d(np.asarray(qs, float))
    if qs.ndim != 2 or qs.shape[1] != body.nq:
        raise ValueError(f"qs: expected shape (F, {body.nq}), got {qs.shape}")
    M = skeleton.axes
    model = body.model
    F = len(qs)
    cols = []
    # root: file position and Euler angles of M R M^T
    quat = qs[:, 3:7] / np.linalg.norm(qs[:, 3:7], axis=1, keepdims=True)
    R_root = Rotation.from_quat(quat).as_matrix()
    cols.append(qs[:, :3] @ M.T * skeleton.scale)
    root_order = "".join(c[0] for c in skeleton.joints[0].channels[3:])
    cols.append(_euler_deg(M @ R_root @ M.T, root_order))
    generic = [j for j in skeleton.joints[1:] if not j.exact and j.channels]
    local = {}
    if generic:
        data = model.createData()
        for jt in generic:
            local[jt.name] = np.empty((F, 3, 3))
        for f, q in enumerate(qs):
            pin.forwardKinematics(model, data, q)
            for jt in generic:
                R = np.eye(3)
                for j in jt.model_joints:
                    R = R @ data.liMi[j].rotation
                local[jt.name][f] = R
    for jt in skeleton.joints[1:]:
        if not jt.channels:
            continue
        if jt.exact:
            idx = np.array(jt.q_index)
            signs = np.array(jt.signs, float)
            vals = np.degrees(qs[:, np.maximum(idx, 0)]) * signs
            cols.append(np.where(idx >= 0, vals, 0.0))
        else:
            order = "".join(c[0] for c in jt.channels)
            A_p = skeleton.joints[jt.parent].link2bvh
            cols.append(_euler_deg(M @ A_p @ local[jt.name] @ jt.link2bvh.T @ M.T, order))
    return np.concatenate(cols, axis=1)


def _euler_deg(R: np.ndarray, order: str) -> np.ndarray:
    """(F, 3) intrinsic Euler angles (R = R_a R_b R_c for order "abc"), degrees, unwrapped
    over frames so that they are continuous."""
    angles = Rotation.from_matrix(R).as_euler(order.upper(), degrees=False)
    return np.degrees(np.unwrap(angles, axis=0))


def format_bvh(skeleton: BvhSkeleton, motion: np.ndarray, rate: float) -> str:
    """The BVH text of a skeleton and its channel values (F, n_channels) at ``rate`` Hz."""
    if not np.isfinite(rate) or rate <= 0:
        raise ValueError(f"rate must be a positive number of frames per second, got {rate}")
    motion = np.asarray(motion, float)
    if motion.ndim != 2 or motion.shape[1] != skeleton.n_channels:
        raise ValueError(f"motion: expected shape (F, {skeleton.n_channels}), got {motion.shape}")
    lines = ["HIERARCHY"]
    order: list[int] = []  # joints in the order the hierarchy lists them (the channel order)

    def emit(i: int, depth: int) -> None:
        jt = skeleton.joints[i]
        order.append(i)
        pad = "\t" * depth
        lines.append(f"{pad}{'ROOT' if jt.parent < 0 else 'JOINT'} {jt.name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {_vec(jt.offset)}")
        lines.append(f"{pad}\tCHANNELS {' '.join((str(len(jt.channels)), *jt.channels))}")
        kids = skeleton.children(i)
        for k in kids:
            emit(k, depth + 1)
        if not kids:
            end = jt.end_site if jt.end_site is not None else np.zeros(3)
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET {_vec(end)}", f"{pad}\t}}"])
        lines.append(f"{pad}}}")

    emit(0, 0)
    start = np.cumsum([0] + [len(j.channels) for j in skeleton.joints])
    columns = np.concatenate([np.arange(start[i], start[i + 1]) for i in order])
    motion = motion[:, columns]
    lines += ["MOTION", f"Frames: {len(motion)}", f"Frame Time: {1.0 / rate:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in motion]
    return "\n".join(lines) + "\n"


def _vec(v: np.ndarray) -> str:
    return " ".join(f"{float(x):.6f}" for x in np.round(np.asarray(v, float), 6) + 0.0)


def write_bvh(
    path: str | os.PathLike,
    body: Body,
    qs: np.ndarray,
    rate: float,
    *,
    units: str = "cm",
    up: str = "y",
    pad: bool = True,
    rest: str = "tpose",
) -> BvhSkeleton:
    """Write a motion of the body as a BVH file.

    Args:
        path: the .bvh file to write.
        body: the body the motion belongs to.
        qs: (F, nq) configurations, Pinocchio order (free-flyer x, y, z, qx, qy, qz, qw, angles).
        rate: frame rate, Hz.
        units: "cm" (default) or "m" for offsets and root positions.
        up: "y" (default, BVH's habit) or "z".
        pad: three rotation channels per joint that rotates (default), padding 1- and 2-DOF
            joints with always-zero channels: Blender's importer (4.5) reads joints with 0 or 3
            rotation channels only. False writes each joint's own channels only.
        rest: "tpose" (default: the rest pose has the arms horizontal, palms down, what
            retargeting tools expect) or "zero" (the body's neutral pose, arms down).

    Returns:
        the skeleton written (joints, channels, scale, axes).
    """
    qs = np.atleast_2d(np.asarray(qs, float))
    if not np.all(np.isfinite(qs)):
        raise FormatError(
            f"{path}: cannot export non-finite q (frame {int(np.argwhere(~np.isfinite(qs))[0, 0])})"
        )
    skeleton = bvh_skeleton(body, units=units, up=up, pad=pad, rest=rest)
    text = format_bvh(skeleton, bvh_motion(skeleton, body, qs), rate)
    Path(path).write_text(text)
    return skeleton
