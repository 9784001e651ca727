"""SVD of the masked Jacobian, J = U diag(sigma) V^T, and the metrics read from it."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from scipy.linalg import lapack

#: Condition numbers are reported as sigma_max / max(sigma_min, CONDITION_FLOOR).
CONDITION_FLOOR = 1e-12


class JacobianSvd(NamedTuple):
    """The decomposition of an m x n masked Jacobian.

    Attributes:
        U: (m, m) left singular vectors: task-space directions (columns).
        sigma: (min(m, n),) singular values, descending.
        Vt: (n, n) right singular vectors as rows: joint-space directions. Rows
            beyond the rank span the null space.
    """

    U: np.ndarray
    sigma: np.ndarray
    Vt: np.ndarray


def jacobian_svd(jacobian: np.ndarray) -> JacobianSvd:
    """Full SVD by LAPACK's dgesvd (called directly: numpy's wrapper costs ~4 us).

    Args:
        jacobian: (m, n) masked Jacobian, finite.

    Returns:
        The decomposition, with ``Vt`` square so that the null space is available.
    """
    u, s, vt, info = lapack.dgesvd(jacobian, compute_uv=1, full_matrices=1)
    if info != 0:  # QR iteration did not converge (rare): try divide and conquer.
        u, s, vt, info = lapack.dgesdd(jacobian, compute_uv=1, full_matrices=1)
    return JacobianSvd(u, s, vt)


def manipulability(sigma: np.ndarray) -> float:
    """Yoshikawa manipulability: the product of the singular values (ellipsoid volume)."""
    return float(np.prod(sigma))


def condition_number(sigma: np.ndarray) -> float:
    """sigma_max / sigma_min, saturated at sigma_max / CONDITION_FLOOR at exact singularities."""
    return float(sigma[0] / max(sigma[-1], CONDITION_FLOOR))


@njit(cache=True)
def rank(sigma: np.ndarray, eps: float) -> int:
    """Number of singular values at or above ``eps`` (``sigma`` descending)."""
    count = 0
    while count < sigma.shape[0] and sigma[count] >= eps:
        count += 1
    return count


def null_space_basis(svd: JacobianSvd, eps: float) -> np.ndarray:
    """(n, n - rank) orthonormal basis of the Jacobian's null space (columns)."""
    return svd.Vt[rank(svd.sigma, eps):].T
