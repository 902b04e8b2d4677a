"""The Levenberg-Marquardt descent of the keypoint fit, with the joint limits kept by an
active-set box step (the cost is in ``tracker.ik.keypoints``' docstring)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from tracker.body.body import Body
from tracker.errors import TrackingError

#: Fewest usable keypoints for a fit.
MIN_KEYPOINTS = 3


class KeypointSolver(NamedTuple):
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
                dv = box_step(H, g, mu, blocked, lo - q[7:], hi - q[7:])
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


def box_step(H, g, mu, blocked, lo, hi):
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
