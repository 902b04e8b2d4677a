"""The per-frame cost as a sum of terms with one contract (as mink's tasks).

The frame's cost is ``E(q) = sum_t E_t(q)``. Each term linearises itself at a configuration and
adds its Gauss-Newton blocks to the normal equations; the solver (``tracker.fit.solver``) only
sums them, so a new kind of evidence is one new class, not an edit of the solver:

- ``linearize(q, frame, held, shared) -> state``: the term's cost at ``q`` (``state.cost``,
  pixels^2) and what its normal equations need. ``held`` is the term's state at the previous
  accepted configuration of this frame (or None), for what a term keeps through a frame's
  iterations (the chamfer term's visibility). ``shared`` is a dict of what one configuration's
  terms compute once for all (the chamfer term puts its contours there, under "contours").
- ``add_normal_equations(state, H, g)``: ``H += J^T W J`` (nv, nv) and ``g += J^T W r`` (nv,),
  with ``J = d r / d v`` in the tangent space of ``pin.integrate`` and W the IRLS weights, in
  place (the sum of the terms' blocks in their order is the system the step solves).

Terms here: ``ChamferTerm`` (the paper's data term), ``PriorTerm`` (toward the prediction,
and the axial spins toward rest). The keypoint term is ``tracker.fit.keypoint_term``, the
image->model silhouette term ``tracker.fit.silhouette_term``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from tracker.body.body import Body
from tracker.camera.rig import Rig
from tracker.contours.extremal import cone_normal_blocks, extremal_contours
from tracker.contours.records import Contours
from tracker.evidence.keypoints2d import Keypoints2D
from tracker.evidence.robust import (
    huber_loss,
    huber_weights,
    truncated_quadratic_loss,
    truncated_quadratic_weights,
)
from tracker.fit.residual_kernel import LOSS_CODES, ViewMaps, chamfer_residuals

#: Name endings of the joints that spin a segment about its own axis (weakly observed).
SPIN_JOINTS = ("_rotation", "_pronation")


@dataclass(frozen=True)
class FrameData:
    """What one frame gives the terms, fixed through the frame's fit.

    Attributes:
        evidence: per camera of the rig, an Evidence or None (a view without evidence).
        q_prior: (nq,) the configuration the prior pulls toward (the prediction).
        keypoints: the labelled views of the keypoint term (``KeypointTerm.choose_labels``):
            (camera index, Keypoints2D) pairs; empty without detections.
        maps: ``ViewMaps.of(evidence)`` for the compiled chamfer residuals, or None (view by
            view in NumPy; the same values).
    """

    evidence: list
    q_prior: np.ndarray
    keypoints: list[tuple[int, Keypoints2D]]
    maps: ViewMaps | None = None


class CostTerm(ABC):
    """One term ``E_t(q)`` of the per-frame cost (module docstring: the contract)."""

    @abstractmethod
    def linearize(self, q: np.ndarray, frame: FrameData, held=None, shared: dict | None = None):
        """The term at ``q``: an object with ``cost`` (pixels^2) and what
        ``add_normal_equations`` needs."""

    @abstractmethod
    def add_normal_equations(self, state, H: np.ndarray, g: np.ndarray) -> None:
        """Add the term's (nv, nv) Gauss-Newton matrix to ``H`` and its (nv,) gradient to ``g``."""


@dataclass(frozen=True)
class ChamferState:
    """The chamfer term at one configuration.

    Attributes:
        contours: the predicted extremal contours (M points).
        used: (M,) bool, visible and on a chamfer map.
        r: (U,) chamfer values at the used points, pixels.
        grad: (U, 2) their image gradients.
        weights: (U,) IRLS weights of the robust loss.
        cost: sum of the robust losses, pixels^2.
    """

    contours: Contours
    used: np.ndarray
    r: np.ndarray
    grad: np.ndarray
    weights: np.ndarray
    cost: float


def robust_loss(loss: str, scale: float, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(losses, IRLS weights) of residuals ``r`` (pixels) under "huber", "truncated" or "l2"."""
    if loss == "huber":
        return huber_loss(r, scale), huber_weights(r, scale)
    if loss == "truncated":
        return truncated_quadratic_loss(r, scale), truncated_quadratic_weights(r, scale)
    return 0.5 * r * r, np.ones_like(r)


class ChamferTerm(CostTerm):
    """``sum_i rho(D_cam(i)(x_i(q)))`` over the visible predicted contour points of all views:
    the chamfer map D sampled at each point, rho the robust loss. Jacobian rows are
    ``grad D(x_i)^T J_I (A + B) J_K``; the normal equations are summed per cone in 6 x 6 blocks,
    ``H = sum_c J_c^T (sum_i w_i g_i g_i^T) J_c``, so the (M, nv) Jacobian is never formed.

    Args:
        body, rig: the model and the cameras (the evidence's order).
        options: the solver's settings (``SolverOptions``: samples, sliding, visibility, loss,
            ``chamfer`` False turns the term off).
    """

    def __init__(self, body: Body, rig: Rig, options):
        self.body, self.rig, self.options = body, rig, options

    def linearize(
        self, q: np.ndarray, frame: FrameData, held: ChamferState | None = None, shared: dict | None = None
    ) -> ChamferState:
        """Contours, residuals and weights at q. With ``held``, visibility is taken from its
        contours when they have the same point layout (``SolverOptions.visibility_per_iteration``
        False)."""
        o = self.options
        held_contours = None if held is None else held.contours
        recompute = o.visibility and (held_contours is None or o.visibility_per_iteration)
        kwargs = dict(samples_per_line=o.samples_per_line, sliding=o.sliding)
        con = extremal_contours(self.body, q, self.rig, visibility=recompute, **kwargs)
        if o.visibility and not recompute:
            same = (
                len(con) == len(held_contours)
                and np.array_equal(con.cone, held_contours.cone)
                and np.array_equal(con.camera, held_contours.camera)
            )
            if same:
                con = replace(con, visible=con.visible & held_contours.visible)
            else:
                con = extremal_contours(self.body, q, self.rig, visibility=True, **kwargs)
        hidden = [ev is not None and getattr(ev, "hidden", None) is not None for ev in frame.evidence]
        if any(hidden):  # several people: points behind a nearer person do not count
            con = replace(con, visible=con.visible & ~_hidden_points(con, frame.evidence, hidden))
        if frame.maps is not None and o.chamfer:
            used, r, grad, weights, losses = chamfer_residuals(
                con.points, con.camera, con.visible, *frame.maps, LOSS_CODES[o.loss], o.loss_scale
            )
        else:
            used, r, grad, weights, losses = self.residuals(con, frame.evidence)
        if shared is not None:
            shared["contours"] = con
        return ChamferState(con, used, r, grad, weights, float(losses.sum()))

    def residuals(self, con: Contours, evidence: list):
        """The residuals view by view (the reference of ``chamfer_residuals``): used (M,), and
        at the used points r, grad, weights, losses."""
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
        losses, weights = robust_loss(o.loss, o.loss_scale, r)
        return used, r, grad, weights, losses

    def add_normal_equations(self, state: ChamferState, H: np.ndarray, g: np.ndarray) -> None:
        con = state.contours
        nv = self.body.nv
        C = len(self.body.cones)
        Hc, bc = cone_normal_blocks(
            np.flatnonzero(state.used), state.grad, con.local_jacobian, con.cone, state.weights, state.r, C
        )
        J = con.cone_jacobians.reshape(C * 6, nv)
        H += J.T @ np.matmul(Hc, con.cone_jacobians).reshape(C * 6, nv)
        g += J.T @ bc.reshape(-1)


def _hidden_points(con: Contours, evidence: list, hidden: list[bool]) -> np.ndarray:
    """(M,) bool: contour points on their view's ``Evidence.hidden`` pixels."""
    out = np.zeros(len(con), bool)
    bounds = np.searchsorted(con.camera, np.arange(len(evidence) + 1))
    for j, ev in enumerate(evidence):
        if hidden[j] and bounds[j] < bounds[j + 1]:
            out[bounds[j] : bounds[j + 1]] = ev.hidden_at(con.points[bounds[j] : bounds[j + 1]])
    return out


@dataclass(frozen=True)
class PriorState:
    """The prior at one configuration: ``q`` (nq,), ``error = difference(q_prior, q)`` (nv,)
    and ``cost`` (pixels^2)."""

    q: np.ndarray
    error: np.ndarray
    cost: float


class PriorTerm(CostTerm):
    """``1/2 sum_k mu_k e_k(q)^2 + 1/2 sum_j nu_j q_j^2``: a pull toward the prediction
    (``e = difference(q_prior, q)``, weights mu in pixels^2 per unit^2 of rad or m) and a weak
    pull of the axial spins (``SPIN_JOINTS``) toward their rest angle (weights nu). A limb whose
    cone is nearly circular hardly shows its spin (the forearm's pronation, the upper arm's
    rotation while the elbow is straight): without these it random-walks from frame to frame.

    Args:
        body: the model (its joint names pick the spins).
        prior, spin_prior, spin_rest: mu of the other coordinates, mu of the spins, nu of the
            spins (``SolverOptions``).
    """

    def __init__(self, body: Body, prior: float, spin_prior: float, spin_rest: float):
        self.body = body
        spin = np.array([n.endswith(SPIN_JOINTS) for n in body.joint_names])
        self.mu = np.concatenate([np.full(6, prior), np.where(spin, spin_prior, prior)])
        self.nu = np.concatenate([np.zeros(6), np.where(spin, spin_rest, 0.0)])

    def linearize(
        self, q: np.ndarray, frame: FrameData, held: PriorState | None = None, shared: dict | None = None
    ) -> PriorState:
        e = pin.difference(self.body.model, frame.q_prior, q)
        cost = 0.5 * float(self.mu @ (e * e)) + 0.5 * float(self.nu[6:] @ (q[7:] ** 2))
        return PriorState(q, e, cost)

    def add_normal_equations(self, state: PriorState, H: np.ndarray, g: np.ndarray) -> None:
        # d e / d v is the identity up to the Jacobian of pin.difference, taken as I here (the
        # prior is a regulariser; its Gauss-Newton matrix is its diagonal weights).
        H[np.diag_indices(len(g))] += self.mu + self.nu
        g += self.mu * state.error
        g[6:] += self.nu[6:] * state.q[7:]
