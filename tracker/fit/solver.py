"""Fit the body to one frame's chamfer maps: Levenberg-Marquardt / Gauss-Newton on the manifold.

Cost (pixels squared), for the visible predicted contour points x_i(q) of all cameras:

    E(q) = sum_i rho(D_cam(i)(x_i(q))) + 1/2 sum_k mu_k e_k(q)^2 + 1/2 sum_j nu_j q_j^2,

with D the chamfer map, rho a robust loss (Huber by default), ``e = difference(q_prior, q)``
a prior toward the prediction, and a weak pull of the axial spins (``SPIN_JOINTS``) toward
their rest angle. A limb whose cone is nearly circular hardly shows its spin (the forearm's
pronation, the upper arm's rotation while the elbow is straight): without these terms it
random-walks from frame to frame. Jacobian rows are ``grad D(x_i)^T J_I (A + B) J_K``; the normal equations are summed
per cone with 6 x 6 blocks, ``H = sum_c J_c^T (sum_i w_i g_i g_i^T) J_c``, so the (M, nv)
Jacobian is never formed.

Joint limits: every step is a bounded Newton step solved by an active set. Joints whose full
step would leave their range are fixed at the bound and the system is re-solved for the
others, until the step is feasible (box constraints, 40 unknowns: at most a few 40 x 40
solves, far cheaper than a QP solver call). Updates go through ``pin.integrate``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from tracker.body.body import Body
from tracker.camera.rig import Rig
from tracker.contours.extremal import Contours, cone_normal_blocks, extremal_contours
from tracker.errors import OptionError, TrackingError
from tracker.evidence.robust import (
    huber_loss,
    huber_weights,
    truncated_quadratic_loss,
    truncated_quadratic_weights,
)
from tracker.fit.keypoint_term import KeypointState, KeypointTerm
from tracker.fit.residual_kernel import LOSS_CODES, ViewMaps, chamfer_residuals

#: Name endings of the joints that spin a segment about its own axis (weakly observed).
SPIN_JOINTS = ("_rotation", "_pronation")


@dataclass(frozen=True)
class SolverOptions:
    """Settings of the per-frame fit.

    Attributes:
        method: "lm" (Levenberg-Marquardt, steps accepted only if the cost decreases) or "gn"
            (plain Gauss-Newton: every step taken).
        max_iter: iteration cap (linearisations).
        step_tol: stop when the step's norm is below this (tangent units: radians, metres).
        cost_tol: stop when an accepted step decreases the cost by less than this fraction.
        damping: initial Marquardt damping lambda (dimensionless): the step solves
            (H + lambda diag(H)) dv = -g.
        loss: "huber", "truncated" or "l2".
        loss_scale: Huber delta or truncation threshold, pixels.
        prior: weight mu of the prior toward the prediction, pixels^2 per unit^2 (rad, m).
        spin_prior: weight mu of that prior on the axial spins (SPIN_JOINTS), px^2 / rad^2.
        spin_rest: weight nu pulling the axial spins toward 0, px^2 / rad^2.
        samples_per_line: contour points per generator line.
        sliding: include the contour-generator sliding term B in the Jacobian.
        visibility: ray-cast occlusions between body parts.
        visibility_per_iteration: recompute visibility at every evaluation; when False (the
            default) it is computed at the frame's start pose and held through the frame's
            iterations (it changes little within a frame, and it is most of the contour cost),
            and recomputed only when the set of (camera, cone) pairs changes.
        min_points: fewer usable points than this: the frame is flagged.
        keypoints: add the 2-D keypoint term (``tracker.fit.keypoint_term``) for the views whose
            evidence carries detected keypoints (none does on synthetic takes with masks or
            background subtraction, so it changes nothing there).
        chamfer: use the chamfer term (False: keypoints only, an ablation; set ``min_points``
            to 0 with it, as no contour point is used).
        keypoint_weight: relative weight of one keypoint against one contour point
            (dimensionless; docs/results.md gives the measurement that chose it).
        keypoint_scale: Cauchy scale of the keypoint term, pixels (at the processing scale).
        compiled_residuals: sample every view's map, mask and take the loss in one compiled
            call per evaluation (``tracker.fit.residual_kernel``); False: view by view in NumPy.
            The same values to the bit either way; only the time differs.
    """

    method: str = "lm"
    max_iter: int = 10
    step_tol: float = 1e-4
    cost_tol: float = 1e-2
    damping: float = 1e-3
    loss: str = "huber"
    loss_scale: float = 3.0
    prior: float = 10.0
    spin_prior: float = 1e4
    spin_rest: float = 1e3
    samples_per_line: int = 12
    sliding: bool = True
    visibility: bool = True
    visibility_per_iteration: bool = False
    min_points: int = 50
    keypoints: bool = True
    chamfer: bool = True
    keypoint_weight: float = 20.0
    keypoint_scale: float = 10.0
    compiled_residuals: bool = True

    def __post_init__(self):
        if self.method not in ("lm", "gn"):
            raise OptionError("SolverOptions.method", "'lm' or 'gn'", self.method)
        if self.loss not in ("huber", "truncated", "l2"):
            raise OptionError("SolverOptions.loss", "'huber', 'truncated' or 'l2'", self.loss)
        for name in ("max_iter", "samples_per_line"):
            if not getattr(self, name) >= 1:
                raise OptionError(f"SolverOptions.{name}", "an integer >= 1", getattr(self, name))
        if self.min_points < 0:
            raise OptionError("SolverOptions.min_points", "an integer >= 0", self.min_points)
        if not self.loss_scale > 0 or not np.isfinite(self.loss_scale):  # `not >` also refuses NaN
            raise OptionError("SolverOptions.loss_scale", "a number of pixels > 0", self.loss_scale)
        if not (self.keypoint_scale > 0 and np.isfinite(self.keypoint_scale)):
            raise OptionError("SolverOptions.keypoint_scale", "a number of pixels > 0", self.keypoint_scale)
        nonnegative = (
            "prior",
            "spin_prior",
            "spin_rest",
            "damping",
            "step_tol",
            "cost_tol",
            "keypoint_weight",
        )
        for name in nonnegative:
            value = getattr(self, name)
            if not (value >= 0 and np.isfinite(value)):
                raise OptionError(f"SolverOptions.{name}", "a finite number >= 0", value)


@dataclass
class _State:
    """Residuals and their linearisation ingredients at one configuration."""

    q: np.ndarray
    contours: Contours
    used: np.ndarray  # (M,) bool: visible and on a chamfer map
    r: np.ndarray  # (U,) chamfer values at the used points, px
    grad: np.ndarray  # (U, 2) chamfer gradients
    weights: np.ndarray  # (U,) IRLS weights
    data_cost: float
    prior_error: np.ndarray  # (nv,) difference(q_prior, q)
    cost: float = field(default=0.0)
    keypoints: KeypointState | None = None


@dataclass(frozen=True)
class FitResult:
    """Outcome of one frame's fit.

    Attributes:
        q: (nq,) fitted configuration (within the joint limits).
        iterations: linearisations done.
        evaluations: cost evaluations (contours + sampling), rejected LM trials included.
        cost: final cost, pixels squared.
        costs: cost after each accepted step, starting with the initial cost.
        rms_px: RMS chamfer distance at the used contour points, pixels.
        n_points: contour points used (visible and on a chamfer map).
        converged: a stopping test was met before the iteration cap.
        reason: why it stopped.
    """

    q: np.ndarray
    iterations: int
    evaluations: int
    cost: float
    costs: tuple[float, ...]
    rms_px: float
    n_points: int
    converged: bool
    reason: str


def _loss(options: SolverOptions, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if options.loss == "huber":
        return huber_loss(r, options.loss_scale), huber_weights(r, options.loss_scale)
    if options.loss == "truncated":
        return truncated_quadratic_loss(r, options.loss_scale), truncated_quadratic_weights(
            r, options.loss_scale
        )
    return 0.5 * r * r, np.ones_like(r)


class FrameSolver:
    """Fits the body to one frame's evidence (a chamfer map per camera).

    Args:
        body: the body model.
        rig: the cameras, in the order of the evidence list.
        options: solver settings.
    """

    def __init__(self, body: Body, rig: Rig, options: SolverOptions | None = None):
        self.body = body
        self.rig = rig
        self.options = options or SolverOptions()
        o = self.options
        spin = np.array([n.endswith(SPIN_JOINTS) for n in body.joint_names])
        self._mu = np.concatenate([np.full(6, o.prior), np.where(spin, o.spin_prior, o.prior)])
        self._nu = np.concatenate([np.zeros(6), np.where(spin, o.spin_rest, 0.0)])
        self._lower_v = np.concatenate([np.full(6, -np.inf), body.lower[7:]])
        self._upper_v = np.concatenate([np.full(6, np.inf), body.upper[7:]])
        self.keypoint_term = KeypointTerm(body, rig, o.keypoint_weight, o.keypoint_scale)

    # --- evaluation ---------------------------------------------------------------------
    def evaluate(
        self,
        q: np.ndarray,
        evidence: list,
        q_prior: np.ndarray,
        held: Contours | None = None,
        keypoints: list | None = None,
        maps: ViewMaps | None = None,
    ) -> _State:
        """Contours, residuals, weights and cost at q. ``evidence[j]`` is camera j's Evidence
        (or None / an empty Evidence: that view is skipped). With ``held``, visibility is
        taken from those contours when they have the same point layout. ``keypoints``: the
        labelled views of the keypoint term (``KeypointTerm.choose_labels``), or None.
        ``maps``: ``ViewMaps.of(evidence)``: the residuals of all views in one compiled call
        (``tracker.fit.residual_kernel``, the same values); None: view by view."""
        o = self.options
        recompute = o.visibility and (held is None or o.visibility_per_iteration)
        kwargs = dict(samples_per_line=o.samples_per_line, sliding=o.sliding)
        con = extremal_contours(self.body, q, self.rig, visibility=recompute, **kwargs)
        if o.visibility and not recompute:
            same = (
                len(con) == len(held)
                and np.array_equal(con.cone, held.cone)
                and np.array_equal(con.camera, held.camera)
            )
            if same:
                con = replace(con, visible=con.visible & held.visible)
            else:
                con = extremal_contours(self.body, q, self.rig, visibility=True, **kwargs)
        if maps is not None and o.chamfer:
            used, r, grad, weights, losses = chamfer_residuals(
                con.points, con.camera, con.visible, *maps, LOSS_CODES[o.loss], o.loss_scale
            )
        else:
            used, r, grad, weights, losses = self._residuals(con, evidence)
        e = pin.difference(self.body.model, q_prior, q)
        data_cost = float(losses.sum())
        cost = data_cost + 0.5 * float(self._mu @ (e * e)) + 0.5 * float(self._nu[6:] @ (q[7:] ** 2))
        kp = self.keypoint_term.evaluate(q, keypoints) if keypoints else None
        if kp is not None:
            cost += kp.cost
        return _State(q, con, used, r, grad, weights, data_cost, e, cost, kp)

    def _residuals(self, con: Contours, evidence: list):
        """``evaluate``'s residuals view by view (the reference of ``chamfer_residuals``):
        used (M,), and at the used points r, grad, weights, losses."""
        o = self.options
        M = len(con)
        r = np.zeros(M)
        grad = np.zeros((M, 2))
        used = np.zeros(M, bool)
        bounds = np.searchsorted(con.camera, np.arange(len(self.rig) + 1))
        for j, ev in enumerate(evidence):
            sl = slice(bounds[j], bounds[j + 1])
            if ev is None or ev.empty or sl.start == sl.stop:
                continue
            s = ev.sample(con.points[sl])
            r[sl], grad[sl], used[sl] = s.values, s.gradients, s.valid
        used &= con.visible
        if not o.chamfer:
            used[:] = False
        r, grad = r[used], grad[used]
        losses, weights = _loss(o, r)
        return used, r, grad, weights, losses

    def normal_equations(self, state: _State) -> tuple[np.ndarray, np.ndarray]:
        """Gauss-Newton normal matrix (nv, nv) and gradient (nv,) of the cost at ``state``."""
        con = state.contours
        nv = self.body.nv
        C = len(self.body.cones)
        Hc, bc = cone_normal_blocks(
            np.flatnonzero(state.used), state.grad, con.local_jacobian, con.cone, state.weights, state.r, C
        )
        J = con.cone_jacobians.reshape(C * 6, nv)
        H = J.T @ np.matmul(Hc, con.cone_jacobians).reshape(C * 6, nv)
        g = J.T @ bc.reshape(-1)
        H[np.diag_indices(nv)] += self._mu + self._nu
        g += self._mu * state.prior_error
        g[6:] += self._nu[6:] * state.q[7:]
        if state.keypoints is not None and len(state.keypoints.weights):
            Hk, gk = KeypointTerm.normal_equations(state.keypoints)
            H += Hk
            g += gk
        return H, g

    # --- the bounded step ---------------------------------------------------------------
    def bounded_step(self, A: np.ndarray, g: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Minimise ``1/2 dv^T A dv + g^T dv`` with every joint kept in its limits.

        A primal active-set method on the box ``lo <= dv <= hi``: solve for the free
        variables with the others fixed on their bounds; free variables that leave the box are
        fixed on the bound they cross; fixed variables whose multiplier has the wrong sign (the
        model's gradient points back into the box) are released; stop when both hold. Start
        from the joints on a bound whose gradient pushes outward. bench/bench_solver.py
        measures it against casadi's qpOASES and OSQP (same optimum, ~2.5x faster).

        Args:
            A: (nv, nv) damped normal matrix, positive definite.
            g: (nv,) gradient.
            q: (nq,) current configuration (within limits).

        Returns:
            dv: (nv,) step; ``q[7:] + dv[6:]`` lies within the limits.
        """
        nv = len(g)
        lo = self._lower_v - np.concatenate([np.zeros(6), q[7:]])
        hi = self._upper_v - np.concatenate([np.zeros(6), q[7:]])
        at_lo, at_hi = (lo >= 0) & (g > 0), (hi <= 0) & (g < 0)  # pushed out of the box
        fixed = at_lo | at_hi
        dv = np.where(at_lo, lo, np.where(at_hi, hi, 0.0))
        for _ in range(4 * nv):
            f = ~fixed
            if not fixed.any():  # the usual case: the same arithmetic without the gathers
                dv = np.linalg.solve(A, -(g + 0.0))
            elif f.any():
                rhs = -(g[f] + A[np.ix_(f, fixed)] @ dv[fixed])
                dv[f] = np.linalg.solve(A[np.ix_(f, f)], rhs)
            out = f & ((dv < lo - 1e-12) | (dv > hi + 1e-12))
            if out.any():
                dv[out] = np.clip(dv[out], lo[out], hi[out])
                fixed |= out
                continue
            if not fixed.any():
                break  # nothing fixed: no multiplier to check
            grad = A @ dv + g  # multipliers of the fixed variables
            on_lo = fixed & (dv <= lo)
            release = (on_lo & (grad < -1e-12)) | (fixed & ~on_lo & (grad > 1e-12))
            if not release.any():
                break
            worst = np.argmax(np.where(release, np.abs(grad), -1.0))
            fixed[worst] = False
        return np.clip(dv, lo, hi)

    # --- the fit ------------------------------------------------------------------------
    def fit(self, q0: np.ndarray, evidence: list, q_prior: np.ndarray | None = None) -> FitResult:
        """Fit from q0 (clipped into the limits) to one frame's evidence.

        Args:
            q0: (nq,) start (the prediction).
            evidence: per camera of the rig, an Evidence or None.
            q_prior: (nq,) configuration the prior pulls toward (default q0).

        Raises:
            TrackingError: if q0 has the wrong size or is not finite.
        """
        o = self.options
        q0 = np.asarray(q0, float)
        if q0.shape != (self.body.nq,) or not np.all(np.isfinite(q0)):
            raise TrackingError(
                f"fit: q0 must be a finite ({self.body.nq},) configuration, got shape {q0.shape}"
            )
        if len(evidence) != len(self.rig):
            raise TrackingError(f"fit: {len(evidence)} evidence maps for {len(self.rig)} cameras")
        q = self.body.clip(q0)
        q_prior = q if q_prior is None else self.body.clip(q_prior)
        labelled = self.keypoint_term.choose_labels(q, evidence) if o.keypoints else []
        maps = ViewMaps.of(evidence) if o.compiled_residuals else None
        state = self.evaluate(q, evidence, q_prior, keypoints=labelled, maps=maps)
        costs = [state.cost]
        evaluations, iterations = 1, 0
        lam = None
        reason = "iteration cap"
        converged = False
        while iterations < o.max_iter:
            iterations += 1
            H, g = self.normal_equations(state)
            if lam is None:
                lam = o.damping
            accepted = False
            for _ in range(8 if o.method == "lm" else 1):
                A = H + (lam * np.diag(np.diag(H)) if o.method == "lm" else 0)
                dv = self.bounded_step(A, g, state.q)
                q_new = self.body.clip(pin.integrate(self.body.model, state.q, dv))
                trial = self.evaluate(
                    q_new, evidence, q_prior, held=state.contours, keypoints=labelled, maps=maps
                )
                evaluations += 1
                if o.method == "gn" or trial.cost < state.cost:
                    accepted = True
                    break
                lam *= 10.0
            if not accepted:
                reason, converged = "no decrease", True
                break
            decrease = state.cost - trial.cost
            prev = state.cost
            state = trial
            costs.append(state.cost)
            lam = max(lam * 0.3, 1e-12)
            if np.linalg.norm(dv) < o.step_tol:
                reason, converged = "small step", True
                break
            if decrease < o.cost_tol * max(prev, 1e-12):
                reason, converged = "small decrease", True
                break
        n = len(state.r)
        rms = float(np.sqrt(np.mean(state.r**2))) if n else float("nan")
        return FitResult(
            q=state.q,
            iterations=iterations,
            evaluations=evaluations,
            cost=state.cost,
            costs=tuple(costs),
            rms_px=rms if np.isfinite(rms) else 0.0,
            n_points=n,
            converged=converged,
            reason=reason,
        )
