"""The cold start of the keypoint fit: the pelvis placed on the pelvis keypoints, the trunk
fitted, then a grid of joint angles searched per limb group before the descent."""

from __future__ import annotations

import weakref
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from tracker.body.body import Body
from tracker.errors import TrackingError
from tracker.ik.solver import MIN_KEYPOINTS

#: Keypoints that place the pelvis for a cold start (the hip axis gives the heading).
PELVIS_KEYPOINTS = ("RHip", "LHip")
#: Keypoints tried, in order, for the trunk's up direction of a cold start.
UP_KEYPOINTS = ("Neck", "Head")
#: Grid points per joint of the cold start's search, by the number of joints searched together.
_GRID = {1: 13, 2: 13, 3: 9, 4: 9}
#: Grid start: weight (m^2 / rad^2) of the pull toward the rest angles among equivalent branches.
GRID_REST_WEIGHT = 1e-4


def initial_configuration(
    body: Body, targets: Mapping[str, np.ndarray], joints: np.ndarray | None = None
) -> np.ndarray:
    """The pelvis placed on the pelvis keypoints, the joints at ``joints``: (nq,).

    The pelvis is rotated so that the body's hip axis (RHip -> LHip) and up direction
    (Hip -> Neck, else Head, made orthogonal to the hip axis; the pelvis z axis when neither
    keypoint exists) match the targets' (world Z when the targets have neither Neck nor Head),
    then translated so that the body's Hip lands on the Hip target (the RHip / LHip midpoint
    when Hip is missing). It does not depend on the subject's heading.

    Args:
        body: the body.
        targets: keypoint name -> (3,) metres, world.
        joints: (nq - 7,) joint angles, radians; None for the neutral pose. Clipped.

    Raises:
        TrackingError: when RHip or LHip is missing (they give the heading) or they coincide.
    """

    def get(points, name):
        p = points.get(name)
        return None if p is None or not np.all(np.isfinite(p)) else np.asarray(p, float)

    rhip, lhip = get(targets, "RHip"), get(targets, "LHip")
    if rhip is None or lhip is None:
        absent = [n for n, p in zip(PELVIS_KEYPOINTS, (rhip, lhip), strict=True) if p is None]
        raise TrackingError(
            f"fit_keypoints: cannot place the pelvis without q0: pelvis keypoint(s) {', '.join(absent)} "
            f"missing (a cold start needs {' and '.join(PELVIS_KEYPOINTS)}; or pass q0)"
        )
    if np.linalg.norm(lhip - rhip) < 1e-6:
        raise TrackingError("fit_keypoints: RHip and LHip coincide; cannot place the pelvis")
    q = structure(body).neutral.copy()
    if joints is not None:
        q[7:] = joints
        q = body.clip(q)
    q[:7] = [0, 0, 0, 0, 0, 0, 1]  # pelvis frame = world: the body's keypoints in the pelvis frame
    model = dict(zip(body.keypoint_names, body.keypoints(q), strict=True))
    up_name = next((n for n in UP_KEYPOINTS if n in model and get(targets, n) is not None), None)

    def frame(points):
        """(3, 3) hip-axis / up frame and its origin, of the body (points=model) or the targets."""
        centre = get(points, "Hip")
        centre = 0.5 * (get(points, "RHip") + get(points, "LHip")) if centre is None else centre
        y = get(points, "LHip") - get(points, "RHip")
        y /= np.linalg.norm(y)
        up = np.array([0.0, 0, 1]) if up_name is None else get(points, up_name) - centre
        z = up - (up @ y) * y
        if np.linalg.norm(z) < 1e-6:  # the trunk lies along the hip axis
            z = np.array([0.0, 0, 1]) - y[2] * y
        z /= np.linalg.norm(z)
        return np.column_stack([np.cross(y, z), y, z]), centre

    (F_model, c_model), (F_target, c_target) = frame(model), frame(targets)
    R = F_target @ F_model.T
    q[3:7] = pin.Quaternion(R).coeffs()
    q[:3] = c_target - R @ c_model
    return q


class _Structure(NamedTuple):
    """What the cold start needs to know about a body; computed once per Body."""

    neutral: np.ndarray  # (nq,)
    groups: list  # [(keypoint index, tangent indices (1 or 2,))], parents first
    parent: np.ndarray  # (K,) parent keypoint index, -1 for none
    trunk: np.ndarray  # (K,) bool: keypoints no group moves
    axes: dict  # joint id -> (3,) rotation axis in the joint frame
    joint_of: dict  # tangent index -> joint id


_STRUCTURES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def structure(body: Body) -> _Structure:
    s = _STRUCTURES.get(body)
    if s is None:
        m = body.model
        d = m.createData()
        J = pin.computeJointJacobians(m, d, pin.neutral(m))
        axes = {j: d.oMi[j].rotation.T @ J[3:, m.joints[j].idx_v] for j in range(2, m.njoints)}
        joint_of = {m.joints[j].idx_v: j for j in range(1, m.njoints)}
        s = _Structure(body.neutral(), *_limb_groups(body), axes, joint_of)
        _STRUCTURES[body] = s
    return s


def _limb_groups(body: Body) -> tuple[list, np.ndarray, np.ndarray]:
    """Joint groups from the sparsity of the keypoint Jacobians.

    The support of keypoint k is the set of joint directions that move it; its parent is the
    keypoint with the largest support strictly inside it; its group, the directions that move
    k but not its parent (shoulder flexion and abduction for an elbow). Returns the groups of
    one or two joints, the parents, and the trunk mask (see _Structure).
    """
    rng = np.random.default_rng(0)  # a generic configuration: no accidental zero columns
    q = body.neutral()
    mid, half = 0.5 * (body.lower[7:] + body.upper[7:]), 0.5 * (body.upper[7:] - body.lower[7:])
    q[7:] = mid + 0.3 * half * rng.uniform(-1, 1, half.shape)
    support = np.linalg.norm(body.keypoint_jacobians(q), axis=1) > 1e-9  # (K, nv)
    support[:, :6] = False  # the free-flyer moves every keypoint
    size = support.sum(1)
    groups, parent = [], np.full(len(support), -1)
    for k in np.argsort(size, kind="stable"):
        inside = [p for p in range(len(support)) if size[p] < size[k] and np.all(support[p] <= support[k])]
        if inside:
            parent[k] = max(inside, key=lambda p: size[p])
        cols = np.flatnonzero(support[k] & ~(support[parent[k]] if parent[k] >= 0 else False))
        if 1 <= len(cols) <= 2:
            groups.append((int(k), cols))
    in_group = np.zeros(body.nv, bool)
    for _, cols in groups:
        in_group[cols] = True
    return groups, parent, ~np.any(support & in_group, axis=1)


def _chain_points(body: Body, q: np.ndarray, k: int, cols: np.ndarray, grid: list) -> np.ndarray:
    """World positions of keypoint k over a grid of joint angles, (n_1, ..., n_m, 3): the
    revolute joints of tangent indices ``cols`` (ascending, m of them) take the values
    ``grid[i]`` ((n_i,) radians), every other joint is as in q. One batched pass up the joint
    chain (each varied joint adds an axis) instead of n_1 ... n_m forward kinematics."""
    m, d, s = body.model, body.data, structure(body)
    pin.forwardKinematics(m, d, q)
    varied = {s.joint_of[int(c)]: i for i, c in enumerate(cols)}
    frame = m.frames[body.frame_id(body.keypoint_names[k])]
    path, j, top = [], frame.parentJoint, min(varied)
    while j >= top:  # joint ids grow down the tree, so the top varied joint is an ancestor
        path.append(j)
        j = m.parents[j] if j != top else -1
    p, on_path = frame.placement.translation[None], []
    for j in path:  # placement * rotation(theta), from the keypoint's joint upward
        M = m.jointPlacements[j]
        R = M.rotation @ _rotations(s.axes[j], grid[varied[j]] if j in varied else q[m.joints[j].idx_q])
        if R.ndim == 3:  # a varied joint: a new leading axis
            p = np.einsum("aij,...j->a...i", R, p)
            on_path.insert(0, varied[j])
        else:
            p = p @ R.T
        p = p + M.translation
    base = d.oMi[m.parents[path[-1]]]
    p = p @ base.rotation.T + base.translation
    shape = [len(g) if i in on_path else 1 for i, g in enumerate(grid)]
    return np.broadcast_to(p.reshape(*shape, 3), (*(len(g) for g in grid), 3))


def _rotations(axis: np.ndarray, theta) -> np.ndarray:
    """Rotation matrices about a unit axis: (3, 3) for a scalar angle, (n, 3, 3) for (n,)."""
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    theta = np.asarray(theta, float)
    s, c = np.sin(theta)[..., None, None], np.cos(theta)[..., None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def cold_start(body, lm, targets, idx, T, w, q_ref):
    """Trunk fit from a few spine seeds, then a grid start and a refinement per limb group
    (see fit_keypoints). Returns (q, iterations)."""
    s = structure(body)
    n_iter = 0
    sel = np.flatnonzero(s.trunk[idx])
    # The pelvis pitch trades off against the spine bend (Hip, RHip, LHip are collinear), and
    # a descent from a straight spine can stop on a spine limit: seed the trunk joints at 0,
    # 1 and 2 times their mid-range and keep the best trunk fit.
    in_group = np.zeros(body.nq - 7, bool)
    for _, cols in s.groups:
        in_group[cols - 6] = True
    mid = np.where(in_group, 0.0, 0.5 * (body.lower[7:] + body.upper[7:]))
    best = None
    for t in (0.0, 1.0, 2.0) if len(sel) >= MIN_KEYPOINTS else (0.0,):
        q = initial_configuration(body, targets, s.neutral[7:] + t * mid)
        if len(sel) >= MIN_KEYPOINTS:
            q, n, _, costs = lm(idx[sel], T[sel], w[sel], q, q_ref)
            n_iter += n
        else:
            costs = [0.0]
        if best is None or costs[-1] < best[1]:
            best = q, costs[-1]
    q = best[0]
    row = {int(k): j for j, k in enumerate(idx)}
    group_of = dict(s.groups)
    done = set()
    for k, _ in s.groups:
        if k in done or k not in row:
            continue
        # A group with its child group: the two Euler branches of a shoulder place the elbow
        # alike, but only one lets the child reach the wrist within the joint limits.
        chain = [k] + [c for c in group_of if s.parent[c] == k and c in row][:1]
        done.update(chain)
        cols = np.concatenate([group_of[c] for c in chain])
        n = _GRID[len(cols)]
        grid = [np.linspace(body.lower[c + 1], body.upper[c + 1], n) for c in cols]
        err = sum(np.sum((_chain_points(body, q, c, cols, grid) - T[row[c]]) ** 2, axis=-1) for c in chain)
        # Equivalent Euler branches reach the same points (a straight arm at flexion 180 deg and
        # abduction 180 deg hangs like one at 0, 0): prefer the one nearest the rest pose.
        for i, g in enumerate(grid):
            shape = [1] * len(grid)
            shape[i] = len(g)
            err = err + GRID_REST_WEIGHT * ((g - s.neutral[cols[i] + 1]) ** 2).reshape(shape)
        best = np.unravel_index(np.argmin(err), err.shape)
        q[cols + 1] = [g[i] for g, i in zip(grid, best, strict=True)]  # revolute: q index = v index + 1
        free = np.zeros(body.nv, bool)
        free[cols] = True
        rows = [row[c] for c in chain]
        q, n, _, _ = lm(idx[rows], T[rows], w[rows], q, q_ref, free)
        n_iter += n
    return q, n_iter
