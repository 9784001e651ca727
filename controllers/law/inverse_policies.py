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

Compiled with numba (it runs inside the control step); callable from Python too.
"""

from __future__ import annotations

import numpy as np

from rrc.law.kernel_cache import kernel
from rrc.law.names import POLICY_NAMES

#: Policy names and the codes the compiled law uses (their index in ``POLICY_NAMES``).
POLICY_CODES = {name: code for code, name in enumerate(POLICY_NAMES)}
PINV, DLS, ADAPTIVE, FILTERED = (POLICY_CODES[n] for n in ("pinv", "dls", "adaptive",
                                                            "filtered"))


@kernel
def damping_ramp(sigma: float, threshold: float) -> float:
    """0 at and above ``threshold``, rising smoothly (C1) to 1 at sigma = 0."""
    x = min(max(sigma / threshold, 0.0), 1.0)
    return (1.0 - x * x) ** 2


@kernel
def damped_gains(sigma: np.ndarray, lam: np.ndarray, eps: float) -> np.ndarray:
    """``sigma_i / (sigma_i^2 + lambda_i^2)``; undamped values below ``eps`` get 0.

    Where the denominator underflows to 0 (sigma and lambda below ~1e-154), the
    gain is ``1 / sigma``, or 0 for sigma = 0: never a division by zero.
    """
    gains = np.zeros_like(sigma)
    for i in range(sigma.shape[0]):
        if lam[i] > 0.0 or sigma[i] >= eps:
            denominator = sigma[i] * sigma[i] + lam[i] * lam[i]
            if denominator > 0.0:
                gains[i] = sigma[i] / denominator
            elif sigma[i] > 0.0:
                gains[i] = 1.0 / sigma[i]
    return gains


@kernel
def inverse_gains(sigma: np.ndarray, policy: int, eps: float, damping: float,
                  damping_max: float, sigma_damping: float) -> tuple[np.ndarray, float]:
    """Inverse gains of one policy.

    Args:
        sigma: (k,) singular values, descending.
        policy: A code from ``POLICY_CODES``.
        eps: ``pinv`` truncation threshold.
        damping: ``dls`` constant lambda.
        damping_max: ``adaptive``/``filtered`` lambda at sigma = 0.
        sigma_damping: ``adaptive``/``filtered`` threshold where damping starts.

    Returns:
        (k,) gains, and the largest lambda applied.
    """
    lam = np.zeros_like(sigma)
    if policy == DLS:
        lam[:] = damping
    elif policy == ADAPTIVE:
        lam[:] = damping_max * damping_ramp(sigma[-1], sigma_damping)
    elif policy == FILTERED:
        for i in range(sigma.shape[0]):
            lam[i] = damping_max * damping_ramp(sigma[i], sigma_damping)
    return damped_gains(sigma, lam, eps), lam.max()
