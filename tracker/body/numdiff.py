"""Finite-difference Jacobians on the configuration manifold (steps through pin.integrate).

Used by the tests to check every analytic Jacobian, and available to users who add their own
residuals.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin


def fd_jacobian(
    model: pin.Model, f: Callable[[np.ndarray], np.ndarray], q: np.ndarray, eps: float = 1e-6
) -> np.ndarray:
    """Central-difference Jacobian of f at q w.r.t. the tangent v.

    Args:
        model: the Pinocchio model (defines the configuration manifold).
        f: function of q returning an array of any shape S.
        q: (nq,) configuration.
        eps: step along each tangent direction (radians or metres).

    Returns:
        J: shape S + (nv,), with J[..., i] = (f(q + eps e_i) - f(q - eps e_i)) / (2 eps),
        where q + eps e_i means pin.integrate(model, q, eps e_i).
    """
    cols = []
    for i in range(model.nv):
        dv = np.zeros(model.nv)
        dv[i] = eps
        plus = np.asarray(f(pin.integrate(model, q, dv)))
        minus = np.asarray(f(pin.integrate(model, q, -dv)))
        cols.append((plus - minus) / (2 * eps))
    return np.stack(cols, axis=-1)


def relative_error(a: np.ndarray, b: np.ndarray) -> float:
    """||a - b|| / max(||b||, tiny): the relative error of a with respect to b."""
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / max(np.linalg.norm(b), 1e-300))
