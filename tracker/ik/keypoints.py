"""Inverse kinematics: fit the body to named 3-D points (the joint centres of a TRC frame).

The cost of one frame, with ``p_k(q)`` the body's keypoints and ``t_k`` the targets (metres)::

    C(q) = 1/2 sum_k w_k |p_k(q) - t_k|^2  +  1/2 lambda |q_joints - q_ref_joints|^2

is minimised by Levenberg-Marquardt in the tangent space (every update through
``pin.integrate``), with the revolute joints kept inside their limits by an active-set box step
(see ``fit_keypoints``). The prior toward ``q_ref`` (the start, or the neutral pose) holds the
directions the keypoints do not see: forearm pronation, the spin of a straight limb, the split
of a bend between the two spine joints. Without a start, a cold start places the pelvis on the
pelvis keypoints and searches each limb on a grid of its joint angles before the descent.

The descent is ``tracker.ik.solver``, the cold start ``tracker.ik.cold_start``.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from tracker.body.body import Body
from tracker.errors import FormatError, TrackingError
from tracker.ik.cold_start import cold_start, structure
from tracker.ik.solver import MIN_KEYPOINTS, KeypointSolver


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
    lm = KeypointSolver(body, regularization, max_iter, tol, damping)
    n_iter = 0
    if q0 is None:
        q_ref = structure(body).neutral
        q, n_iter = cold_start(body, lm, targets, idx, T, w, q_ref)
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
