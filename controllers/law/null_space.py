"""Null-space motion: secondary goals moved through N = I - V_r V_r^T.

With J = U S V^T, the rows of V^T whose singular value is at or above the rank
threshold span the row space; ``N = I - J+ J`` removes a joint velocity's
components along them (``I - V_r V_r^T``), which leaves the part in the null
space. A joint velocity ``N z`` produces no task motion: the leak ``|J N z|`` is
zero up to rounding and the truncated singular values. Compiled with numba;
callable from Python too.
"""

from __future__ import annotations

import numpy as np

from rrc.law.kernel_cache import kernel


@kernel
def posture_velocity(q: np.ndarray, posture: np.ndarray, gain: float) -> np.ndarray:
    """Joint velocity toward a posture [rad/s]: ``-gain (q - posture)``, gain in [1/s]."""
    return gain * (posture - q)


@kernel
def limit_avoidance_velocity(q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                             margin: float, gain: float) -> np.ndarray:
    """Joint velocity pushing away from position limits [rad/s].

    Zero farther than ``margin`` [rad] from both limits; inside the margin it
    rises linearly, ``gain * (margin - distance)``, ``gain`` in [1/s].
    """
    push_up = np.maximum(margin - (q - lower), 0.0)
    push_down = np.maximum(margin - (upper - q), 0.0)
    return gain * (push_up - push_down)


@kernel
def project_null(Vt: np.ndarray, rank: int, z: np.ndarray) -> np.ndarray:
    """Project a joint velocity ``z`` [rad/s] onto the null space of ``Vt[:rank]``'s rows.

    ``Vt`` holds orthonormal rows (at least ``rank``); their components are
    removed one after the other (modified Gram-Schmidt).
    """
    n = z.shape[0]
    out = z.copy()
    for r in range(rank):
        weight = 0.0
        for j in range(n):
            weight += Vt[r, j] * out[j]
        for j in range(n):
            out[j] -= weight * Vt[r, j]
    return out
