"""Inverse kinematics: fit the body to named 3-D points (the joint centres of a TRC frame).

The cost of one frame, with ``p_k(q)`` the body's keypoints and ``t_k`` the targets (metres)::

    C(q) = 1/2 sum_k w_k |p_k(q) - t_k|^2  +  1/2 lambda |q_joints - q_ref_joints|^2

is minimised by Levenberg-Marquardt in the tangent space (every update through
``pin.integrate``), with the revolute joints kept inside their limits by an active-set box step
(see ``fit_keypoints``). The prior toward ``q_ref`` (the start, or the neutral pose) holds the
directions the keypoints do not see: forearm pronation, the spin of a straight limb, the split
of a bend between the two spine joints. Without a start, a cold start places the pelvis on the
pelvis keypoints and searches each limb on a grid of its joint angles before the descent.

Subject calibration (``calibrate_segments``, ``fit_subject``) scales the body's segments to the
median keypoint distances of a clip, then refines them so that the fitted poses reproduce those
distances; ``fit_sequence`` retargets a whole clip, each frame warm-started from the previous
one, with a cold start tried when a keypoint's residual grows.
"""

from __future__ import annotations

import os
import warnings
import weakref
from collections.abc import Iterable, Mapping
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from tracker.body import Body, segment_lengths_of
from tracker.errors import FormatError, TrackingError
from tracker.io.trc import Trc, read_trc

#: Keypoints that place the pelvis for a cold start (the hip axis gives the heading).
PELVIS_KEYPOINTS = ("RHip", "LHip")
#: Keypoints tried, in order, for the trunk's up direction of a cold start.
UP_KEYPOINTS = ("Neck", "Head")
#: Fewest usable keypoints for a fit.
MIN_KEYPOINTS = 3
#: Grid points per joint of the cold start's search, by the number of joints searched together.
_GRID = {1: 13, 2: 13, 3: 9, 4: 9}
#: Grid start: weight (m^2 / rad^2) of the pull toward the rest angles among equivalent branches.
GRID_REST_WEIGHT = 1e-4

Frames = Trc | str | os.PathLike | Mapping[str, np.ndarray] | Iterable[Mapping[str, np.ndarray]]


class IkResult(NamedTuple):
    """The fit of one frame.

    Attributes:
        q: (nq,) the fitted configuration, within the joint limits.
        residuals: keypoint name -> distance |p_k(q) - t_k|, metres, for every used keypoint.
        rms: root mean square of those distances, metres.
        iterations: LM iterations run (accepted and rejected steps, all stages).
        converged: True when the final stage met a stopping test before ``max_iter``.
        used: names of the keypoints fitted, in the body's order.
        missing: names of the body's keypoints absent from the targets or NaN.
        costs: (n_accepted + 1,) cost C(q) in m^2 at the start of the final LM stage and after
            each of its accepted steps (decreasing).
    """

    q: np.ndarray
    residuals: dict[str, float]
    rms: float
    iterations: int
    converged: bool
    used: tuple[str, ...]
    missing: tuple[str, ...]
    costs: np.ndarray

    @property
    def mean(self) -> float:
        """Mean keypoint distance, metres."""
        return float(np.mean(list(self.residuals.values())))

    @property
    def worst(self) -> tuple[str, float]:
        """(name, metres) of the keypoint with the largest residual."""
        name = max(self.residuals, key=self.residuals.__getitem__)
        return name, self.residuals[name]


# --- one frame ------------------------------------------------------------------------------
def fit_keypoints(
    body: Body,
    targets: Mapping[str, np.ndarray],
    q0: np.ndarray | None = None,
    *,
    weights: Mapping[str, float] | None = None,
    regularization: float = 1e-4,
    max_iter: int = 100,
    tol: float = 1e-7,
    damping: float = 1e-3,
    warn: bool = True,
) -> IkResult:
    """Fit the body's configuration to named 3-D points (one frame).

    Levenberg-Marquardt on the weighted keypoint residuals plus the prior
    ``regularization * |q_joints - q_ref_joints|^2 / 2`` toward q0 (toward the neutral joint
    angles on a cold start), in the tangent space; each step goes through ``pin.integrate``.
    A step is accepted only if it lowers the cost (else the damping grows, Nielsen's rule), so
    the accepted costs decrease monotonically.

    Joint limits, by an active-set box step: joints on a bound whose cost gradient pushes
    outward are fixed (their direction removed); the damped normal equations are solved for
    the others; any joint whose step would cross its bound is clamped onto it and fixed, and
    the rest re-solved, until the step is feasible. So q stays in the box at every iterate
    (checked with ``body.within_limits``), a joint leaves its bound as soon as the gradient
    points inward, and, unlike shortening the whole step, one joint near its limit does not
    stall the others. Revolute joints integrate as ``q + v``: the box in the tangent space is
    exactly the box in q.

    Cold start (q0 None): the pelvis is placed on the pelvis keypoints
    (``initial_configuration``); the trunk is fitted to the keypoints no limb joint moves; each
    limb group of one or two joints (e.g. shoulder flexion + abduction, which place the elbow)
    is searched on a grid over its joint ranges together with its child group (shoulder
    rotation + elbow flexion, which place the wrist), then refined; finally everything is
    fitted together. The grid finds the right Euler branch of a raised arm, where a plain
    descent from the neutral pose stops in a local minimum at the joint limits.

    Args:
        body: the body.
        targets: keypoint name -> (3,) metres, world. NaN entries and names the body does not
            have are ignored; the body's keypoints absent here are reported as missing.
        q0: (nq,) start and prior; None for a cold start (needs RHip and LHip). Clipped into
            the limits.
        weights: keypoint name -> weight (dimensionless, >= 0; default 1 for each).
        regularization: lambda of the prior, m^2 / rad^2 (0 disables it): 1 rad away from
            q_ref costs as much as lambda^(1/2) metres of keypoint error. The default 1e-4
            holds what the keypoints do not see and keeps a warm-started sequence out of poor
            minima, at < 0.01 mm of residual on the shared clips; on points the model reaches
            exactly it leaves a bias of about 0.5 lambda^(1/2) times the angle to q_ref in
            the weakly seen directions (~0.1 mm for 0.1 rad): pass 0 for an exact fit.
        max_iter: most LM iterations per stage.
        tol: stop when the largest component of an accepted step is below tol (radians or
            metres), or the step lowers the cost by less than tol relative.
        damping: initial LM damping, relative to the largest diagonal entry of the
            Gauss-Newton matrix.
        warn: warn naming the missing keypoints.

    Returns:
        The fit; see IkResult.

    Raises:
        TrackingError: fewer than MIN_KEYPOINTS usable keypoints, or no pelvis keypoints for a
            cold start.
        FormatError: a target or q0 of the wrong shape, a negative or non-finite weight or
            regularization.
    """
    idx, T, missing = _split_targets(body, targets)
    if len(idx) < MIN_KEYPOINTS:
        raise TrackingError(
            f"fit_keypoints: {len(idx)} usable keypoint(s) ({', '.join(body.keypoint_names[i] for i in idx)}), "
            f"at least {MIN_KEYPOINTS} needed; missing or NaN: {', '.join(missing)}"
        )
    if missing and warn:
        warnings.warn(f"fit_keypoints: keypoints missing or NaN, fitted without them: {', '.join(missing)}",
                      stacklevel=2)  # fmt: skip
    used = tuple(body.keypoint_names[i] for i in idx)
    w = np.ones(len(idx))
    for j, name in enumerate(used):
        w[j] = float((weights or {}).get(name, 1.0))
        if not np.isfinite(w[j]) or w[j] < 0:
            raise FormatError(f"fit_keypoints: weight of {name!r} must be finite and >= 0, got {w[j]}")
    if not np.isfinite(regularization) or regularization < 0:
        raise FormatError(f"fit_keypoints: regularization must be >= 0 m^2/rad^2, got {regularization}")
    lm = _Solver(body, regularization, max_iter, tol, damping)
    n_iter = 0
    if q0 is None:
        q_ref = _structure(body).neutral
        q, n_iter = _cold_start(body, lm, targets, idx, T, w, q_ref)
    else:
        q0 = np.asarray(q0, float)
        if q0.shape != (body.nq,) or not np.all(np.isfinite(q0)):
            raise FormatError(
                f"fit_keypoints: q0 must be a finite ({body.nq},) configuration, got {q0.shape}"
            )
        q = body.clip(q0)
        q_ref = q.copy()
    q, n, converged, costs = lm(idx, T, w, q, q_ref)
    d = np.linalg.norm(body.keypoints(q)[idx] - T, axis=1)
    return IkResult(
        q=q,
        residuals=dict(zip(used, d.tolist(), strict=True)),
        rms=float(np.sqrt(np.mean(d**2))),
        iterations=n_iter + n,
        converged=converged,
        used=used,
        missing=tuple(missing),
        costs=np.array(costs),
    )


def _split_targets(body: Body, targets: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, list]:
    """(indices into body.keypoint_names, (n, 3) targets, missing names) of the usable targets."""
    idx, pts, missing = [], [], []
    for i, name in enumerate(body.keypoint_names):
        p = targets.get(name)
        p = None if p is None else np.asarray(p, float)
        if p is not None and p.shape != (3,):
            raise FormatError(f"fit_keypoints: target {name!r} has shape {p.shape}, expected (3,) metres")
        if p is None or not np.all(np.isfinite(p)):
            missing.append(name)
        else:
            idx.append(i)
            pts.append(p)
    return np.array(idx, dtype=int), np.array(pts, float).reshape(-1, 3), missing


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
    q = _structure(body).neutral.copy()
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


# --- cold start: trunk, then a grid per limb group ------------------------------------------
class _Structure(NamedTuple):
    """What the cold start needs to know about a body; computed once per Body."""

    neutral: np.ndarray  # (nq,)
    groups: list  # [(keypoint index, tangent indices (1 or 2,))], parents first
    parent: np.ndarray  # (K,) parent keypoint index, -1 for none
    trunk: np.ndarray  # (K,) bool: keypoints no group moves
    axes: dict  # joint id -> (3,) rotation axis in the joint frame
    joint_of: dict  # tangent index -> joint id


_STRUCTURES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _structure(body: Body) -> _Structure:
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
    m, d, s = body.model, body.data, _structure(body)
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


def _cold_start(body, lm, targets, idx, T, w, q_ref):
    """Trunk fit from a few spine seeds, then a grid start and a refinement per limb group
    (see fit_keypoints). Returns (q, iterations)."""
    s = _structure(body)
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


# --- the solver -----------------------------------------------------------------------------
class _Solver(NamedTuple):
    body: Body
    lam: float
    max_iter: int
    tol: float
    damping: float

    def __call__(self, idx, T, w, q, q_ref, free=None):
        """LM on keypoints idx with targets T (n, 3), weights w (n,), from q; over the tangent
        directions in ``free`` (all when None). Returns (q, iterations, converged, costs)."""
        body, lam, nv = self.body, self.lam, self.body.nv
        lo, hi = body.lower[7:], body.upper[7:]
        sw = np.sqrt(w)[:, None]

        def cost_of(q):
            e = (body.keypoints(q)[idx] - T) * sw
            dq = q[7:] - q_ref[7:]
            return 0.5 * float(np.sum(e * e) + lam * dq @ dq), e

        cost, e = cost_of(q)
        costs, mu, nu, n_iter = [cost], None, 2.0, 0
        while n_iter < self.max_iter:
            J = (body.keypoint_jacobians(q)[idx] * sw[:, :, None]).reshape(-1, nv)
            H = J.T @ J
            H[6:, 6:] += lam * np.eye(nv - 6)
            g = J.T @ e.ravel()
            g[6:] += lam * (q[7:] - q_ref[7:])
            mu = self.damping * max(float(np.max(np.diag(H))), 1e-12) if mu is None else mu
            # Active set: joints on a bound whose gradient pushes outward (-g leaves the box).
            blocked = np.zeros(nv, bool) if free is None else ~free
            blocked[6:] |= ((q[7:] <= lo) & (g[6:] > 0)) | ((q[7:] >= hi) & (g[6:] < 0))
            if not np.any(np.where(blocked, 0.0, g)):
                return q, n_iter, True, costs  # a KKT point
            while n_iter < self.max_iter:
                n_iter += 1
                dv = _box_step(H, g, mu, blocked, lo - q[7:], hi - q[7:])
                predicted = -(g @ dv + 0.5 * dv @ H @ dv)
                q_new = pin.integrate(body.model, q, dv)
                q_new[7:] = np.clip(q_new[7:], lo, hi)  # rounding of q + (bound - q)
                if not body.within_limits(q_new):
                    raise TrackingError("fit_keypoints: internal error, a step left the joint limits")
                cost_new, e_new = cost_of(q_new)
                if predicted > 0 and cost_new < cost:
                    mu *= max(1 / 3, 1 - (2 * (cost - cost_new) / predicted - 1) ** 3)
                    nu = 2.0
                    break
                mu, nu = mu * nu, nu * 2
                if mu > 1e16 * max(1.0, float(np.max(np.diag(H)))):
                    return q, n_iter, True, costs  # no step lowers the cost: stationary
            else:
                return q, n_iter, False, costs
            decrease = cost - cost_new
            q, cost, e = q_new, cost_new, e_new
            costs.append(cost)
            if np.max(np.abs(dv)) < self.tol or decrease <= max(self.tol * cost, 1e-20):
                return q, n_iter, True, costs
        return q, n_iter, False, costs


def _box_step(H, g, mu, blocked, lo, hi):
    """Damped Gauss-Newton step d (nv,) with its joint part d[6:] in [lo, hi] (radians).

    Fixed entries: those in ``blocked`` (0) and those clamped onto a bound; the free ones solve
    (H + mu I)_ff d_f = -(g_f + H_fc d_c). Clamping only grows the fixed set, so this ends.
    """
    nv = len(g)
    A = H.copy()
    A.flat[:: nv + 1] += mu
    lo_v = np.concatenate([np.full(6, -np.inf), lo])
    hi_v = np.concatenate([np.full(6, np.inf), hi])
    fixed, d = blocked.copy(), np.zeros(nv)
    while (f := ~fixed).any():
        if f.all():
            d = np.linalg.solve(A, -g)
        else:
            d[f] = np.linalg.solve(A[np.ix_(f, f)], -(g[f] + A[np.ix_(f, fixed)] @ d[fixed]))
        over = f & ((d < lo_v) | (d > hi_v))
        if not over.any():
            return d
        d[over] = np.clip(d[over], lo_v[over], hi_v[over])
        fixed |= over
    return d


# --- subject calibration and sequences ------------------------------------------------------
def calibrate_segments(trc_or_frames: Frames, *, frames=None, symmetric: bool = False) -> dict[str, float]:
    """Segment lengths of a subject: the median over frames of the keypoint distances.

    Args:
        trc_or_frames: a Trc, a TRC path, one frame or an iterable of frames
            (``{name: (3,) metres}``).
        frames: optional selection of frames (slice or indices).
        symmetric: give both sides of a sided segment the mean of their two medians.

    Returns:
        Segment name -> metres, keys as ``tracker.body.SEGMENTS`` with ``_r`` / ``_l`` on the
        sided ones ("thigh_r", "trunk", "hip_width", ...); segments never measured are absent.

    Raises:
        TrackingError: when no segment can be measured in any frame.
    """
    samples: dict[str, list[float]] = {}
    for points in _frames_of(trc_or_frames, frames):
        for k, v in segment_lengths_of(points).items():
            samples.setdefault(k, []).append(v)
    if not samples:
        raise TrackingError(
            "calibrate_segments: no segment measurable (each misses a keypoint in every frame)"
        )
    out = {k: float(np.median(v)) for k, v in samples.items()}
    if symmetric:
        for k in [k for k in out if k.endswith("_r") and k[:-2] + "_l" in out]:
            out[k] = out[k[:-2] + "_l"] = 0.5 * (out[k] + out[k[:-2] + "_l"])
    return out


def fit_subject(
    body: Body, trc_or_frames: Frames, *, frames=None, symmetric: bool = False, refine: int = 2, **options
) -> Body:
    """The body scaled to a subject.

    First ``body.scaled(segments=calibrate_segments(...))``. Those lengths are measured between
    keypoints at the neutral pose, but a fitted pose can shorten a segment whose keypoints the
    joints move relative to each other: the shared clips' shoulders sit above the neck base,
    which the body reaches by raising its clavicles, and that narrows its shoulders. So then,
    ``refine`` times: fit up to 20 frames evenly spread over the selection (warm-started)
    and multiply each segment's length by (measured median) / (median between the fitted
    keypoints). The body whose fits have the lowest mean residual is returned.

    Args:
        body: the body (left untouched).
        trc_or_frames, frames, symmetric: as calibrate_segments.
        refine: refinement rounds (0: the plain calibration).
        **options: passed to fit_keypoints for the refinement fits.

    Returns:
        The scaled body.
    """
    points = _frames_of(trc_or_frames, frames)
    measured = calibrate_segments(points, symmetric=symmetric)
    segments = dict(measured)
    scaled = body.scaled(segments=segments)
    if refine <= 0:
        return scaled
    sample = points[:: max(1, -(-len(points) // 20))]
    best = None
    for round_ in range(refine + 1):
        results = _fit_frames(scaled, sample, True, None, options)
        score = float(np.mean([r.mean for r in results]))
        if best is None or score < best[0]:
            best = score, scaled
        if round_ == refine:
            break
        fitted = [dict(zip(scaled.keypoint_names, scaled.keypoints(r.q), strict=True)) for r in results]
        lengths = calibrate_segments(fitted, symmetric=symmetric)
        segments = {k: v * measured[k] / lengths[k] for k, v in segments.items() if k in lengths}
        scaled = body.scaled(segments=segments)
    return best[1]


def fit_sequence(
    body: Body,
    trc: Trc | str | os.PathLike,
    *,
    scale: bool = True,
    warm_start: bool = True,
    frames=None,
    restart: float | None = 0.01,
    **options,
) -> tuple[Body, np.ndarray, list[IkResult]]:
    """Retarget a TRC clip onto the body, frame by frame.

    Args:
        body: the body.
        trc: a Trc or a TRC path.
        scale: first scale the body to the clip (``fit_subject`` on the selected frames).
        warm_start: start each frame from the previous solution (and use it as the prior);
            else every frame is a cold start.
        frames: selection of frames (slice or indices); None for all.
        restart: metres. A warm start can be carried into a poor minimum (an arm spun the
            wrong way while straight, then bent): when a keypoint's residual has grown by more
            than this since the last check (or the first frame), a cold start is tried too and
            the fit with the lower rms kept; its residuals become the reference. None: never.
        **options: passed to fit_keypoints (weights, regularization, max_iter, tol, damping).

    Returns:
        (body, qs, results): the (scaled) body, the configurations (F, nq) and the per-frame
        IkResult, for the F selected frames. Keypoints missing in some frames are named in one
        warning with their frame counts.

    Raises:
        TrackingError: a frame cannot be fitted (too few keypoints, or no pelvis keypoints for
            the first frame); the message names the frame.
    """
    if isinstance(trc, (str, os.PathLike)):
        trc = read_trc(trc)
    if not isinstance(trc, Trc):
        raise FormatError(f"fit_sequence: expected a Trc or a TRC path, got {type(trc).__name__}")
    sel = _frame_indices(trc.n_frames, frames)
    if len(sel) == 0:
        raise FormatError("fit_sequence: the frame selection is empty")
    if scale:
        body = fit_subject(body, trc, frames=sel)
    results = _fit_frames(body, [trc.frame(int(i)) for i in sel], warm_start, restart, options, trc, sel)
    missing: dict[str, int] = {}
    for r in results:
        for name in r.missing:
            missing[name] = missing.get(name, 0) + 1
    if missing:
        listing = ", ".join(f"{k} ({v} frame{'s' if v > 1 else ''})" for k, v in missing.items())
        warnings.warn(f"fit_sequence: keypoints missing or NaN, fitted without them: {listing}", stacklevel=2)
    return body, np.array([r.q for r in results]), results


def _fit_frames(body, frames, warm_start, restart, options, trc=None, rows=None) -> list[IkResult]:
    """Fit frames in order, warm-started, with the cold-start check of fit_sequence."""
    results, q, reference = [], None, None
    for n, points in enumerate(frames):
        try:
            r = fit_keypoints(body, points, q if warm_start else None, warn=False, **options)
            if q is None:
                reference = r.residuals
            elif (
                warm_start
                and restart is not None
                and any(d > reference.get(k, np.inf) + restart for k, d in r.residuals.items())
            ):
                cold = fit_keypoints(body, points, None, warn=False, **options)
                r = cold if cold.rms < r.rms else r
                reference = r.residuals
        except TrackingError as exc:
            where = f"frame {int(trc.frame_numbers[rows[n]])} (row {int(rows[n])})" if trc else f"frame {n}"
            raise TrackingError(f"fit_sequence: {where}: {exc}") from None
        q = r.q
        results.append(r)
    return results


def _frames_of(trc_or_frames: Frames, frames=None) -> list[Mapping[str, np.ndarray]]:
    if isinstance(trc_or_frames, (str, os.PathLike)):
        trc_or_frames = read_trc(trc_or_frames)
    if isinstance(trc_or_frames, Trc):
        return [trc_or_frames.frame(int(i)) for i in _frame_indices(trc_or_frames.n_frames, frames)]
    if isinstance(trc_or_frames, Mapping):
        return [trc_or_frames]
    out = list(trc_or_frames)
    return out if frames is None else [out[int(i)] for i in _frame_indices(len(out), frames)]


def _frame_indices(n: int, frames) -> np.ndarray:
    """(F,) row indices of a selection (None: all, a slice, or integer indices; negative ok)."""
    if frames is None:
        return np.arange(n)
    if isinstance(frames, slice):
        return np.arange(n)[frames]
    sel = np.atleast_1d(np.asarray(frames))
    if sel.dtype.kind not in "iu":
        raise FormatError(f"frames must be a slice or integer indices, got {sel.dtype} values")
    bad = sel[(sel >= n) | (sel < -n)]
    if len(bad):
        raise FormatError(f"frames {bad.tolist()} out of range for a clip of {n} frames")
    return np.where(sel < 0, sel + n, sel)
