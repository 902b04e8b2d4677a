"""Subject calibration: the shape vector and the poses of a few frames as one least-squares problem.

Unknowns: the shape vector ``x`` of a ``tracker.body.shape.ShapeSpace`` (P factors, shared) and the
configuration ``q_f`` of each of F frames (nv = 40 each). Cost, pixels squared:

    E = sum_f E_f(q_f; x) + shape_prior / 2 * |x - 1|^2,

``E_f`` the per-frame solver's cost (``tracker.fit.solver.FrameSolver.evaluate``: robust chamfer
residuals of all views, the 2-D keypoint term where the evidence has keypoints, the prior
toward the frame's start pose). The Gauss-Newton matrix is block-arrow shaped: each frame's
pose block ``H_ff`` (nv, nv) couples only with the shape block through ``H_fs`` (nv, P). A
Levenberg-Marquardt step eliminates the poses (Schur complement):

    S = A_ss - sum_f H_fs^T A_ff^-1 H_fs,   S dx = -(g_s - sum_f H_fs^T A_ff^-1 g_f),

then each frame's step solves its own bounded problem ``A_ff dv_f = -(g_f + H_fs dx)`` within
the joint limits (``FrameSolver.bounded_step``). Shape factors on a bound whose gradient
pushes out are held there. Cost: F solves of (nv, nv) and one of (P, P), instead of one of
(F nv + P).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from tracker.body.body import Body
from tracker.body.shape import ShapeSpace
from tracker.camera.rig import Rig
from tracker.errors import OptionError, TrackingError
from tracker.fit.limbs import LimbSearchOptions, silhouette_model
from tracker.fit.solver import FrameSolver, SolverOptions


@dataclass(frozen=True)
class CalibrationOptions:
    """Settings of a calibration.

    Attributes:
        frames: number of frames used (chosen by ``choose_frames`` among the candidates).
        max_iter: Levenberg-Marquardt iterations.
        shape_prior: weight of the prior toward the base body, pixels^2 per unit factor^2
            (a 10 % change of one factor costs ``shape_prior / 200`` px^2; one contour point
            1 px off costs 0.5 px^2).
        damping: initial LM damping (relative to the diagonal).
        cost_tol: stop when an accepted step lowers the cost by less than this fraction.
        solver: the per-frame cost's settings (its ``prior`` pulls each pose to its start).
        lengths: fit the segment lengths too; False: radii only (the lengths stay the start
            body's, e.g. scaled by IK from a TRC's 3-D keypoints).
        taper: fit the limb cones' taper ``k`` too (``ShapeSpace(taper=True)``).
        shifts: fit the cone shifts too (``ShapeSpace(shifts=True)``).
        pose_iter: iterations of the first stage, the poses alone with the base body (its cost
            is the reference of the shape's gain, ``CalibrationResult.cost_base``).
    """

    frames: int = 10
    max_iter: int = 25
    shape_prior: float = 2000.0
    damping: float = 1e-3
    cost_tol: float = 1e-4
    solver: SolverOptions = field(default_factory=lambda: SolverOptions(samples_per_line=10))
    lengths: bool = True
    taper: bool = False
    shifts: bool = False
    pose_iter: int = 10

    def __post_init__(self):
        if not (isinstance(self.frames, int) and self.frames >= 1):
            raise OptionError("CalibrationOptions.frames", "an integer >= 1", self.frames)
        for name in ("max_iter", "pose_iter"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 0 + (name == "max_iter")):
                raise OptionError(
                    f"CalibrationOptions.{name}",
                    "an integer >= 1" if name == "max_iter" else "an integer >= 0",
                    v,
                )
        for name in ("shape_prior", "damping", "cost_tol"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise OptionError(f"CalibrationOptions.{name}", "a finite number >= 0", v)


class CalibrationResult(NamedTuple):
    """Outcome of a calibration.

    Attributes:
        x: (P,) fitted shape factors (``space.names`` order).
        body: the calibrated body.
        qs: (F, nq) fitted configurations of the frames used (of ``body``).
        cost: final cost, pixels^2.
        costs: cost after each accepted step, starting with the initial cost.
        iterations: linearisations done.
        seconds: wall time.
        disagreement_before: per frame, silhouette disagreement (fraction of the observed
            area, ``tracker.fit.limbs``) of the base body at the start poses.
        disagreement_after: the same for the calibrated body at the fitted poses.
        cost_base: the cost of the base body (x = 1) with its poses fitted alone: the
            shape's gain is ``1 - cost / cost_base``.
        std: (P,) posterior standard deviation of each factor, ``sigma^2 S^-1`` (S the shape
            block of the Gauss-Newton matrix with the poses eliminated, prior included; sigma^2
            the residuals' variance at the optimum).
        prior_ratio: (P,) that std against the prior's alone: near 1, the images say nothing
            about the factor; well below (< 0.5), they determine it.
    """

    x: np.ndarray
    body: Body
    qs: np.ndarray
    cost: float
    costs: tuple[float, ...]
    iterations: int
    seconds: float
    disagreement_before: np.ndarray
    disagreement_after: np.ndarray
    cost_base: float
    std: np.ndarray
    prior_ratio: np.ndarray


def choose_frames(qs: np.ndarray, n: int) -> np.ndarray:
    """Indices of ``n`` frames of varied postures among (N, nq) configurations, sorted.

    Greedy farthest-point selection on the joint angles (radians), starting with frame 0: each
    new frame is the one whose posture differs most from all those already chosen.
    """
    qs = np.asarray(qs, float)
    n = min(int(n), len(qs))
    chosen = [0]
    dist = np.linalg.norm(qs[:, 7:] - qs[0, 7:], axis=1)
    while len(chosen) < n:
        i = int(np.argmax(dist))
        if dist[i] <= 0:
            break
        chosen.append(i)
        dist = np.minimum(dist, np.linalg.norm(qs[:, 7:] - qs[i, 7:], axis=1))
    return np.array(sorted(chosen), int)


def disagreement(body: Body, rig: Rig, evidence: list, q: np.ndarray) -> float:
    """Silhouette disagreement of the body at q with one frame's evidence, as a fraction of
    the observed silhouette area (``tracker.fit.limbs.SilhouetteModel``)."""
    model = silhouette_model(body, rig, evidence, LimbSearchOptions())
    return model.disagreement(q) / max(model.area, 1)


class _Frame(NamedTuple):
    evidence: list
    prior: np.ndarray
    labels: list


def _keypoint_shape_rows(solver: FrameSolver, space: ShapeSpace, x, q, labels) -> np.ndarray:
    """(N, 2, P) d keypoint residual / d x, in the order of ``KeypointTerm.evaluate``."""
    term = solver.keypoint_term
    body = solver.body
    X = body.keypoints(q)[term.body_index]
    K = space.keypoint_jacobian(body, x, q)[term.body_index]
    rows = []
    for j, kp in labels:
        cam = solver.rig[j]
        conf, pix = kp.confidence[term.detector_index], kp.pixels[term.detector_index]
        ok = (conf >= term.min_confidence) & cam.in_front(X) & np.isfinite(pix).all(1)
        if ok.any():
            _, Jp = cam.project_with_jacobian(X[ok])
            rows.append(np.einsum("nij,njp->nip", Jp, K[ok]))
    return np.concatenate(rows) if rows else np.zeros((0, 2, space.size))


def _blocks(solver: FrameSolver, space: ShapeSpace, x, state, labels, shape: bool = True):
    """(H_ff, g_f, H_fs, H_ss, g_s) of one frame at its state (the shape blocks zero unless
    ``shape``: the poses-alone stage does not need them)."""
    H, g = solver.normal_equations(state)
    con, used = state.contours, state.used
    P = space.size
    Hfs, Hss, gs = np.zeros((len(g), P)), np.zeros((P, P)), np.zeros(P)
    if not shape:
        return H, g, Hfs, Hss, gs
    sil = state.silhouette
    # contour-point terms: (model point indices, image direction of the residual, weights, r)
    point_terms = [(np.flatnonzero(used), state.grad, state.weights, state.r)] if used.any() else []
    if sil is not None and len(sil.r):
        point_terms.append((sil.model_index, sil.direction, sil.weights, sil.r))
    # the shape Jacobian of the points the terms use only
    need = np.unique(np.concatenate([t[0] for t in point_terms])) if point_terms else None
    Jw = space.point_jacobian(solver.body, x, state.q, con, solver.rig, rows=need) if point_terms else None
    for idx, direction, w, r in point_terms:
        _, JI = solver.rig.project_indexed(con.camera[idx], con.points_world[idx])
        rows_s = np.einsum("ui,uij,ujp->up", direction, JI, Jw[np.searchsorted(need, idx)])
        rows6 = np.einsum("ui,uij->uj", direction, con.local_jacobian[idx])
        rows_p = np.einsum("uj,ujv->uv", rows6, con.cone_jacobians[con.cone[idx]])
        Hfs += rows_p.T @ (w[:, None] * rows_s)
        Hss += rows_s.T @ (w[:, None] * rows_s)
        gs += rows_s.T @ (w * r)
    kp = state.keypoints
    if kp is not None and len(kp.weights):
        Js = _keypoint_shape_rows(solver, space, x, state.q, labels)
        Hfs += np.einsum("n,niv,nip->vp", kp.weights, kp.jacobians, Js)
        Hss += np.einsum("n,nip,niu->pu", kp.weights, Js, Js)
        gs += np.einsum("n,nip,ni->p", kp.weights, Js, kp.residuals)
    return H, g, Hfs, Hss, gs


def calibrate(
    base: Body,
    rig: Rig,
    evidence: list[list],
    qs0: np.ndarray,
    options: CalibrationOptions | None = None,
) -> CalibrationResult:
    """Fit the shape of ``base`` and the poses of F frames to their evidence.

    Args:
        base: the start body (``x = 1``; the prior pulls toward it).
        rig: the cameras (at the processing resolution of the evidence).
        evidence: per frame, per camera of the rig, an Evidence or None.
        qs0: (F, nq) start configurations of ``base``.
        options: settings.

    Raises:
        TrackingError: mismatched numbers of frames or start poses of the wrong size.
    """
    o = options or CalibrationOptions()
    qs = np.array(qs0, float)
    if qs.ndim != 2 or qs.shape[1] != base.nq or len(qs) != len(evidence) or not np.isfinite(qs).all():
        raise TrackingError(
            f"calibrate: needs one finite ({base.nq},) start pose per frame, got {qs.shape} for {len(evidence)} frames"
        )
    t0 = time.perf_counter()
    space = ShapeSpace(base, taper=o.taper, shifts=o.shifts)
    x = space.ones()
    solver0 = FrameSolver(base, rig, o.solver)
    qs = np.array([base.clip(q) for q in qs])
    frames = [
        _Frame(ev, q, solver0.keypoint_term.choose_labels(q, ev) if o.solver.keypoints else [])
        for ev, q in zip(evidence, qs, strict=True)
    ]
    before = np.array([disagreement(base, rig, f.evidence, q) for f, q in zip(frames, qs, strict=True)])

    def evaluate(x, qs):
        solver = FrameSolver(space.body(x), rig, o.solver)
        states = [
            solver.evaluate(q, f.evidence, f.prior, keypoints=f.labels)
            for f, q in zip(frames, qs, strict=True)
        ]
        d = x - 1.0
        return solver, states, sum(s.cost for s in states) + 0.5 * o.shape_prior * float(d @ d)

    def schur(x, blocks, lam, P):
        """The shape system with the poses eliminated: (S, rhs, per-frame (A_ff, g_f, H_fs))."""
        Hss = sum(b[3] for b in blocks) + o.shape_prior * np.eye(P)
        gs = sum(b[4] for b in blocks) + o.shape_prior * (x - 1.0)
        S, rhs = Hss + lam * np.diag(np.diag(Hss)), -gs
        solves = []
        for H, g, Hfs, _, _ in blocks:
            A = H + lam * np.diag(np.diag(H))
            Y = np.linalg.solve(A, np.column_stack([Hfs, g]))
            S = S - Hfs.T @ Y[:, :P]
            rhs = rhs + Hfs.T @ Y[:, P]
            solves.append(A)
        return S, rhs, gs, solves

    def fit(x, qs, solver, states, cost, fit_shape: bool, max_iter: int):
        """Levenberg-Marquardt from (x, qs); the shape frozen unless ``fit_shape``."""
        costs, lam, iterations, P = [cost], o.damping, 0, space.size
        while iterations < max_iter:
            iterations += 1
            blocks = [
                _blocks(solver, space, x, s, f.labels, fit_shape) for s, f in zip(states, frames, strict=True)
            ]
            accepted = False
            for _ in range(6):
                S, rhs, gs, solves = schur(x, blocks, lam, P)
                # shape factors on a bound, pushed outward: held there (removed from the step)
                free = ~(((x <= space.lower) & (gs > 0)) | ((x >= space.upper) & (gs < 0)))
                free &= fit_shape
                if not o.lengths:
                    free[space.lengths] = False
                dx = np.zeros(P)
                if free.any():
                    dx[free] = np.linalg.solve(S[np.ix_(free, free)], rhs[free])
                x_new = space.clip(x + dx)
                body_new = space.body(x_new)
                qs_new = []
                for (_, g, Hfs, _, _), A, q in zip(blocks, solves, qs, strict=True):
                    dv = solver.bounded_step(A, g + Hfs @ (x_new - x), q)
                    qs_new.append(body_new.clip(pin.integrate(body_new.model, q, dv)))
                qs_new = np.array(qs_new)
                trial = evaluate(x_new, qs_new)
                if trial[2] < cost:
                    accepted = True
                    break
                lam *= 10.0
            if not accepted:
                break
            decrease, prev = cost - trial[2], cost
            x, qs = x_new, qs_new
            solver, states, cost = trial
            costs.append(cost)
            lam = max(lam * 0.3, 1e-9)
            if decrease < o.cost_tol * prev:
                break
        return x, qs, solver, states, cost, costs, iterations

    # the poses alone first (the base body's best), then the shape with them
    solver, states, cost = evaluate(x, qs)
    cost_start = cost
    x, qs, solver, states, cost, costs0, it0 = fit(x, qs, solver, states, cost, False, o.pose_iter)
    cost_base = cost
    x, qs, solver, states, cost, costs1, it1 = fit(x, qs, solver, states, cost, True, o.max_iter)
    costs, iterations = (cost_start, *costs0[1:], *costs1[1:]), it0 + it1
    blocks = [_blocks(solver, space, x, s, f.labels) for s, f in zip(states, frames, strict=True)]
    S = schur(x, blocks, 0.0, space.size)[0]
    # posterior std: sigma^2 S^-1, sigma^2 the residuals' variance (data cost 0.5 sum w r^2)
    n_res = sum(
        int(st.used.sum()) + (len(st.silhouette.r) if st.silhouette is not None else 0) for st in states
    )
    d = x - 1.0
    data = max(cost - 0.5 * o.shape_prior * float(d @ d), 0.0)
    sigma2 = 2.0 * data / max(n_res - space.size - len(frames) * base.nv, 1)
    Sinv = np.linalg.pinv(S)
    std = np.sqrt(np.maximum(np.diag(Sinv), 0.0) * sigma2)
    # the images' share: the posterior's variance against the prior's alone (sigma^2 / shape_prior)
    ratio = np.sqrt(np.maximum(np.diag(Sinv), 0.0) * o.shape_prior)
    body = space.body(x)
    after = np.array([disagreement(body, rig, f.evidence, q) for f, q in zip(frames, qs, strict=True)])
    return CalibrationResult(
        x,
        body,
        qs,
        cost,
        tuple(costs),
        iterations,
        time.perf_counter() - t0,
        before,
        after,
        cost_base,
        std,
        ratio,
    )
