"""An independent automatic-differentiation version of one extremal contour point (casadi).

Used by the tests to check the analytic Jacobian of tracker.contours: the contour point is
rebuilt from scratch as a casadi expression of the cone's twist ``xi = (v, w)`` (Pinocchio
LOCAL_WORLD_ALIGNED at the cone origin, linear first), and casadi differentiates it.

The pose is perturbed as ``R = cayley(w) R0``, ``t = t0 + v``: the Cayley map is an exact
rotation, smooth at w = 0, with the same first derivative as the exponential map, so the
Jacobian at xi = 0 is that of the twist.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from tracker.body.cone import ConeShape
from tracker.camera.camera import Camera


def _skew(w):
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]),
        ca.horzcat(w[2], 0, -w[0]),
        ca.horzcat(-w[1], w[0], 0),
    )


def contour_point_function(shape: ConeShape, z: float, line: int, camera: Camera) -> ca.Function:
    """casadi Function ``f(xi (6), R0 (3x3), t0 (3)) -> pixel (2)`` of one contour point.

    Args:
        shape: the cone's shape.
        z: height of the sample on the contour generator, metres, cone frame.
        line: 0 for theta = phi + psi, 1 for theta = phi - psi (as tracker.contours).
        camera: the camera (pinhole + OpenCV distortion).
    """
    xi = ca.SX.sym("xi", 6)
    R0 = ca.SX.sym("R0", 3, 3)
    t0 = ca.SX.sym("t0", 3)
    half = _skew(xi[3:] / 2)
    R = ca.solve(ca.SX.eye(3) - half, ca.SX.eye(3) + half) @ R0
    t = t0 + xi[:3]
    C = ca.DM(camera.center)
    c = R.T @ (C - t)
    a, b, k = shape.a, shape.b, shape.k
    F = b * c[0]
    G = a * c[1]
    H = -a * b * (1 + k * c[2])
    rho = ca.sqrt(F * F + G * G)
    sign = 1.0 if line == 0 else -1.0
    theta = ca.atan2(G, F) + sign * ca.acos(-H / rho)
    w = 1 + k * z
    X = ca.vertcat(a * w * ca.cos(theta), b * w * ca.sin(theta), z)
    Xw = R @ X + t
    xc = ca.DM(camera.R) @ Xw + ca.DM(camera.t)
    x, y = xc[0] / xc[2], xc[1] / xc[2]
    k1, k2, p1, p2, k3 = (float(v) for v in camera.dist)
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    K = camera.K
    pixel = ca.vertcat(K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2])
    return ca.Function("contour_point", [xi, R0, t0], [pixel])


def contour_point_jacobian(
    shape: ConeShape, z: float, line: int, camera: Camera, R0: np.ndarray, t0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel (2,) and its Jacobian (2, 6) w.r.t. the cone twist at the pose (R0, t0), by AD."""
    f = contour_point_function(shape, z, line, camera)
    xi = ca.SX.sym("xi", 6)
    R0s = ca.SX.sym("R0", 3, 3)
    t0s = ca.SX.sym("t0", 3)
    jac = ca.Function(
        "contour_point_jacobian", [xi, R0s, t0s], [f(xi, R0s, t0s), ca.jacobian(f(xi, R0s, t0s), xi)]
    )
    p, J = jac(np.zeros(6), R0, t0)
    return np.asarray(p).ravel(), np.asarray(J)
