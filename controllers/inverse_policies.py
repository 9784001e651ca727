"""Inverse policies: how each singular value is inverted.

Every policy maps the singular values ``sigma`` to inverse gains ``g`` so that
``q_dot = V diag(g) U^T x_dot``. They differ only near singularities:

- ``pinv``: ``g = 1/sigma`` for sigma >= eps, 0 below (the seed's S^-1 on s_1..s_r).
- ``dls``: constant damping lambda, ``g = sigma / (sigma^2 + lambda^2)``.
- ``adaptive``: damped least squares whose lambda rises smoothly from 0 to
  ``damping_max`` as sigma_min falls below ``sigma_damping``:
  ``lambda = damping_max * (1 - (sigma_min / sigma_damping)^2)^2`` (C1 at the threshold).
- ``filtered``: the same ramp applied per direction, so only the directions
  whose own singular value is small are damped.

Each returns ``(g, damping)``, damping being the largest lambda applied.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from controllers.params import ControllerParams

InversePolicy = Callable[[np.ndarray, ControllerParams], tuple[np.ndarray, float]]


def _ramp(sigma: np.ndarray | float, threshold: float) -> np.ndarray | float:
    """0 at and above ``threshold``, rising smoothly (C1) to 1 at sigma = 0."""
    x = np.clip(np.asarray(sigma) / threshold, 0.0, 1.0)
    return (1.0 - x * x) ** 2


def _damped(sigma: np.ndarray, lam: np.ndarray | float, eps: float) -> np.ndarray:
    """``sigma / (sigma^2 + lambda^2)``, with undamped values below ``eps`` truncated to 0."""
    denom = sigma * sigma + np.asarray(lam) ** 2
    usable = (denom > 0) & ((np.asarray(lam) > 0) | (sigma >= eps))
    return np.divide(sigma, denom, out=np.zeros_like(sigma), where=usable)


def pinv_gains(sigma: np.ndarray, params: ControllerParams) -> tuple[np.ndarray, float]:
    """Truncated pseudo-inverse: 1/sigma above ``pinv_eps``, 0 below; no damping."""
    if float(sigma[-1]) >= params.pinv_eps:
        return 1.0 / sigma, 0.0
    gains = np.zeros_like(sigma)
    kept = sigma >= params.pinv_eps
    gains[kept] = 1.0 / sigma[kept]
    return gains, 0.0


def dls_gains(sigma: np.ndarray, params: ControllerParams) -> tuple[np.ndarray, float]:
    """Damped least squares with the constant damping ``damping``."""
    lam = params.damping
    return _damped(sigma, lam, params.pinv_eps), lam


def adaptive_gains(sigma: np.ndarray, params: ControllerParams) -> tuple[np.ndarray, float]:
    """Damped least squares, damping rising as sigma_min drops below ``sigma_damping``."""
    smallest = float(sigma[-1])
    if smallest >= params.sigma_damping:  # no damping: the plain inverse
        return 1.0 / sigma, 0.0
    lam = params.damping_max * float(_ramp(smallest, params.sigma_damping))
    return _damped(sigma, lam, params.pinv_eps), lam


def filtered_gains(sigma: np.ndarray, params: ControllerParams) -> tuple[np.ndarray, float]:
    """Per-direction damping: only directions with small sigma_i are damped."""
    if float(sigma[-1]) >= params.sigma_damping:  # no direction damped
        return 1.0 / sigma, 0.0
    lam = params.damping_max * _ramp(sigma, params.sigma_damping)
    return _damped(sigma, lam, params.pinv_eps), float(lam.max())


POLICIES: dict[str, InversePolicy] = {
    "pinv": pinv_gains,
    "dls": dls_gains,
    "adaptive": adaptive_gains,
    "filtered": filtered_gains,
}
