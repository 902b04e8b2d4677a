"""Robust losses on chamfer residuals, as weights for iteratively reweighted least squares.

For a loss ``rho(r)`` the IRLS weight is ``w(r) = rho'(r) / r``: minimising
``sum_i w_i r_i^2 / 2`` with the weights frozen at the current residuals takes the same step
direction as the robust cost. The solver forms ``J^T W J`` and ``J^T W r`` with these weights and
compares the robust costs (the ``*_loss`` functions) to accept or reject a step.

- Huber, scale ``delta`` (pixels): quadratic up to ``delta``, linear beyond, so a far clutter
  edge pulls with a bounded force. ``w = 1`` for ``|r| <= delta``, ``delta / |r|`` beyond.
- Truncated quadratic, threshold ``c`` (pixels): quadratic up to ``c``, constant beyond, so a
  point farther than ``c`` from any evidence is ignored. ``w = 1`` for ``|r| <= c``, 0 beyond.
  Choose ``c`` no larger than the region-of-interest margin (``Roi.from_bbox``): chamfer values
  below the margin are exact, larger ones may be inflated by the crop.

Non-finite residuals get weight 0 and loss ``rho(inf)`` (Huber: inf, truncated: ``c^2 / 2``), so
no NaN reaches the normal equations.
"""

from __future__ import annotations

import numpy as np

from tracker.errors import EvidenceError


def huber_weights(residuals: np.ndarray, delta: float) -> np.ndarray:
    """IRLS weights of the Huber loss.

    Args:
        residuals: (M,) residuals, pixels.
        delta: Huber scale, pixels, > 0.

    Returns:
        (M,) float64 weights in [0, 1].
    """
    r = _abs_residuals(residuals)
    delta = _check_scale(delta, "delta")
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(r <= delta, 1.0, delta / r)
    w[~np.isfinite(r)] = 0.0
    return w


def huber_loss(residuals: np.ndarray, delta: float) -> np.ndarray:
    """Huber loss ``r^2 / 2`` for ``|r| <= delta``, ``delta (|r| - delta / 2)`` beyond.

    Args:
        residuals: (M,) residuals, pixels.
        delta: Huber scale, pixels, > 0.

    Returns:
        (M,) float64 losses, pixels squared (inf for infinite or NaN residuals).
    """
    r = _abs_residuals(residuals)
    delta = _check_scale(delta, "delta")
    with np.errstate(invalid="ignore"):
        rho = np.where(r <= delta, 0.5 * r * r, delta * (r - 0.5 * delta))
    rho[np.isnan(rho)] = np.inf
    return rho


def truncated_quadratic_weights(residuals: np.ndarray, threshold: float) -> np.ndarray:
    """IRLS weights of the truncated quadratic: 1 up to ``threshold``, 0 beyond.

    Args:
        residuals: (M,) residuals, pixels.
        threshold: truncation distance, pixels, > 0.

    Returns:
        (M,) float64 weights in {0, 1}.
    """
    r = _abs_residuals(residuals)
    threshold = _check_scale(threshold, "threshold")
    return (r <= threshold).astype(np.float64)


def truncated_quadratic_loss(residuals: np.ndarray, threshold: float) -> np.ndarray:
    """Truncated quadratic loss ``min(r^2, threshold^2) / 2``.

    Args:
        residuals: (M,) residuals, pixels.
        threshold: truncation distance, pixels, > 0.

    Returns:
        (M,) float64 losses, pixels squared (``threshold^2 / 2`` for non-finite residuals).
    """
    r = _abs_residuals(residuals)
    threshold = _check_scale(threshold, "threshold")
    return 0.5 * np.where(r <= threshold, r * r, threshold * threshold)


def _abs_residuals(residuals) -> np.ndarray:
    r = np.asarray(residuals, dtype=np.float64)
    if r.ndim != 1:
        raise EvidenceError(f"residuals must have shape (M,), got {r.shape}")
    return np.abs(r)


def _check_scale(value: float, name: str) -> float:
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise EvidenceError(f"{name} must be a finite number > 0 pixels, got {value!r}")
    return value
