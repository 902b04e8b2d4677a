"""Fit the body to one frame: Levenberg-Marquardt / Gauss-Newton on the manifold, over the sum of
the cost terms of ``tracker.fit.terms`` (pixels squared):

    E(q) = sum_i rho(D_cam(i)(x_i(q))) + 1/2 sum_k mu_k e_k(q)^2 + 1/2 sum_j nu_j q_j^2 [+ E_kp(q)],

the chamfer term (D the chamfer map at the visible predicted contour points, rho a robust loss,
Huber by default), the prior toward the prediction and the spins' pull to rest, and the 2-D
keypoint term when the views carry detections (``tracker.fit.keypoint_term``). The solver only
sums the terms' normal equations.

Joint limits: every step is a bounded Newton step solved by an active set. Joints whose full
step would leave their range are fixed at the bound and the system is re-solved for the
others, until the step is feasible (box constraints, 40 unknowns: at most a few 40 x 40
solves, far cheaper than a QP solver call). Updates go through ``pin.integrate``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from tracker.body.body import Body
from tracker.camera.rig import Rig
from tracker.contours.records import Contours
from tracker.errors import OptionError, TrackingError
from tracker.fit.keypoint_term import KeypointState, KeypointTerm
from tracker.fit.residual_kernel import ViewMaps
from tracker.fit.silhouette_term import SilhouetteState, SilhouetteTerm
from tracker.fit.state import FrameState
from tracker.fit.terms import ChamferState, ChamferTerm, CostTerm, FrameData, PriorState, PriorTerm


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
        spin_prior: weight mu of that prior on the axial spins (``tracker.fit.terms.SPIN_JOINTS``), px^2 / rad^2.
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
        silhouette_weight: weight of the image->model silhouette term
            (``tracker.fit.silhouette_term``) per outline pixel, relative to one contour point
            of the chamfer term; 0 turns it off (the paper's one-sided chamfer).
        silhouette_scale: its Cauchy scale, pixels.
        silhouette_cutoff: outline pixels farther than this from every model point are not
            used, pixels.
        silhouette_points: outline pixels sampled per view, at most.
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
    silhouette_weight: float = 0.0
    silhouette_scale: float = 5.0
    silhouette_cutoff: float = 30.0
    silhouette_points: int = 300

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
        for name in ("silhouette_scale", "silhouette_cutoff"):
            if not (getattr(self, name) > 0 and np.isfinite(getattr(self, name))):
                raise OptionError(f"SolverOptions.{name}", "a number of pixels > 0", getattr(self, name))
        if not self.silhouette_points >= 1:
            raise OptionError("SolverOptions.silhouette_points", "an integer >= 1", self.silhouette_points)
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
            "silhouette_weight",
        )
        for name in nonnegative:
            value = getattr(self, name)
            if not (value >= 0 and np.isfinite(value)):
                raise OptionError(f"SolverOptions.{name}", "a finite number >= 0", value)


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


class FrameSolver:
    """Fits the body to one frame's evidence (a chamfer map per camera): the sum of the cost
    terms (``tracker.fit.terms``: chamfer, prior, and the keypoint term when the views carry
    detections), minimised by Levenberg-Marquardt with the joint limits as a box.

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
        self._lower_v = np.concatenate([np.full(6, -np.inf), body.lower[7:]])
        self._upper_v = np.concatenate([np.full(6, np.inf), body.upper[7:]])
        self.chamfer_term = ChamferTerm(body, rig, o)
        self.prior_term = PriorTerm(body, o.prior, o.spin_prior, o.spin_rest)
        self.keypoint_term = KeypointTerm(body, rig, o.keypoint_weight, o.keypoint_scale)
        self.silhouette_term = SilhouetteTerm(body, rig, o)
        self._term_of = {ChamferState: self.chamfer_term, PriorState: self.prior_term,
                         SilhouetteState: self.silhouette_term, KeypointState: self.keypoint_term}  # fmt: skip

    # --- evaluation ---------------------------------------------------------------------
    @staticmethod
    def frame_data(
        evidence: list, q_prior: np.ndarray, keypoints: list | None = None, maps: ViewMaps | None = None
    ) -> FrameData:
        """The frame's inputs to the terms (``FrameData``)."""
        return FrameData(evidence, q_prior, keypoints or [], maps)

    def _terms(self, frame: FrameData) -> list[CostTerm]:
        terms: list[CostTerm] = [self.chamfer_term, self.prior_term]
        if self.options.silhouette_weight > 0:
            terms.append(self.silhouette_term)
        if frame.keypoints:
            terms.append(self.keypoint_term)
        return terms

    def linearize(self, q: np.ndarray, frame: FrameData, held: FrameState | None = None) -> FrameState:
        """Every term at q, and their summed cost. ``held``: the state at the previous accepted
        configuration of the frame (each term keeps from it what it holds through a frame)."""
        held_terms = () if held is None else held.terms
        shared: dict = {}
        states = tuple(
            t.linearize(q, frame, held_terms[i] if i < len(held_terms) else None, shared)
            for i, t in enumerate(self._terms(frame))
        )
        cost = states[0].cost
        for st in states[1:]:
            cost += st.cost
        return FrameState(q, states, cost)

    def evaluate(
        self,
        q: np.ndarray,
        evidence: list,
        q_prior: np.ndarray,
        held: Contours | None = None,
        keypoints: list | None = None,
        maps: ViewMaps | None = None,
    ) -> FrameState:
        """Contours, residuals, weights and cost at q. ``evidence[j]`` is camera j's Evidence
        (or None / an empty Evidence: that view is skipped). With ``held``, visibility is
        taken from those contours when they have the same point layout. ``keypoints``: the
        labelled views of the keypoint term (``KeypointTerm.choose_labels``), or None.
        ``maps``: ``ViewMaps.of(evidence)``: the residuals of all views in one compiled call
        (``tracker.fit.residual_kernel``, the same values); None: view by view."""
        held_state = None
        if held is not None:
            none = np.zeros(0)
            held_state = FrameState(q, (ChamferState(held, none, none, none, none, 0.0),), 0.0)
        return self.linearize(q, self.frame_data(evidence, q_prior, keypoints, maps), held_state)

    def normal_equations(self, state: FrameState) -> tuple[np.ndarray, np.ndarray]:
        """Gauss-Newton normal matrix (nv, nv) and gradient (nv,) of the cost at ``state``: the
        terms' blocks summed in their order."""
        nv = self.body.nv
        H, g = np.zeros((nv, nv)), np.zeros(nv)
        for st in state.terms:
            self._term_of[type(st)].add_normal_equations(st, H, g)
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
        frame = self.frame_data(evidence, q_prior, labelled, maps)
        state = self.linearize(q, frame)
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
                trial = self.linearize(q_new, frame, held=state)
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
