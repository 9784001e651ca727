"""SVD of the masked Jacobian, J = U diag(sigma) V^T, and the metrics read from it.

The decomposition is LAPACK's one-sided Jacobi SVD, ``dgesvj``, called from
compiled code (``decompose``): it runs inside the control step's kernel, so a
step makes no Python call for it. Jacobi rotations compute small singular
values to high *relative* accuracy (bidiagonalising ``dgesvd`` guarantees only
accuracy relative to sigma_max), which is what a singularity guard reads; and
on a 3 x 7 Jacobian the call costs about half of ``dgesvd``'s (1.2 against
2.3 us, both called inside the kernel; on 6 x 7 they are alike, ~5.5 us).

``dgesvj`` returns the thin factors of a tall matrix. The law needs only the
thin ``Vt`` (k x n: the row space; the null-space projector is
``I - Vt^T Vt`` over the rank), so ``decompose`` stops there; ``jacobian_svd``
completes ``Vt`` to a square orthogonal matrix whose last rows span the null
space. A vector of an exactly zero singular value (``dgesvj`` leaves it zero),
and the complement, are completed by Gram-Schmidt against the unit vectors.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import llvmlite.binding as llvm
import numpy as np
from numba import types

from rrc.law import lapack
from rrc.law.kernel_cache import kernel

#: Condition numbers are reported as sigma_max / max(sigma_min, CONDITION_FLOOR).
CONDITION_FLOOR = 1e-12
# ``decompose`` rescales a matrix whose largest entry lies outside this range.
_SAFE_LOW, _SAFE_HIGH = 2.0 ** -200, 2.0 ** 200




# LAPACK's dgesvj and dgesvd from SciPy's bundled LAPACK, bound by symbol name so
# that the compiled kernels stay cacheable (the addresses are resolved at load time).
for _name in ("dgesvj", "dgesvd"):
    llvm.add_symbol(f"rrc_{_name}", lapack.address(_name))
_dgesvj = types.ExternalFunction("rrc_dgesvj", types.void(*([types.voidptr] * 14)))
_dgesvd = types.ExternalFunction("rrc_dgesvd", types.void(*([types.voidptr] * 14)))
_JOBS = (ord("G"), ord("U"), ord("V"))  # dgesvj: general matrix, left and right vectors


class JacobianSvd(NamedTuple):
    """The full decomposition of an m x n masked Jacobian.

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
    """Full SVD of a finite (m, n) Jacobian: ``decompose`` with ``Vt`` made square."""
    U, sigma, Vt = decompose(np.ascontiguousarray(jacobian, dtype=float))
    return JacobianSvd(U, sigma, orthonormal_rows(Vt, Vt.shape[1]))


@kernel
def decompose(jacobian: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``U (m, m), sigma (k,), Vt (k, n)`` of a finite (m, n) matrix, k = min(m, n).

    ``J = U[:, :k] diag(sigma) Vt``, sigma descending, ``U`` orthogonal and the
    rows of ``Vt`` orthonormal. Runs ``dgesvj`` on the tall one of ``J`` and
    ``J^T`` (LAPACK needs rows >= columns).
    """
    return _factors(jacobian, True)


@kernel
def decompose_thin(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``decompose`` without completing ``U``: ``U (m, k)``, orthonormal columns.

    Bit for bit ``decompose``'s first k columns of ``U`` (the whole of it for m <= n).
    For a tall matrix (m > n: more active constraint rows than joints in the re-solve)
    completing ``U`` to m x m by Gram-Schmidt costs O(m^3), the SVD itself O(m n^2).
    """
    return _factors(matrix, False)


@kernel
def _factors(jacobian: np.ndarray, complete: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``decompose``'s factors; ``complete`` False leaves a tall matrix's ``U`` thin."""
    # Entries far from 1 (denormal, near overflow: never a real Jacobian) are scaled by a
    # power of two first, exactly, and sigma scaled back: LAPACK's vectors degrade there.
    exponent = 0
    largest = np.abs(jacobian).max() if jacobian.size else 0.0
    if largest > 0.0 and not _SAFE_LOW < largest < _SAFE_HIGH:
        exponent = math.frexp(largest)[1]
    # 2^-exponent as two factors (each in range even for a denormal's exponent); 1 and 1
    # for every real Jacobian.
    half, rest = math.ldexp(1.0, -(exponent // 2)), math.ldexp(1.0, exponent // 2 - exponent)
    a, wide = _tall(jacobian, half, rest)
    cols, rows = a.shape
    sva = np.empty(cols)
    v = np.empty((cols, cols))
    work = np.empty(max(6, rows + cols))
    ints = np.array([rows, cols, rows, cols, cols, work.shape[0], 0], dtype=np.int32)
    jobs = np.array(_JOBS, dtype=np.uint8)
    _dgesvj(jobs[0:].ctypes, jobs[1:].ctypes, jobs[2:].ctypes, ints[0:].ctypes,
            ints[1:].ctypes, a.ctypes, ints[2:].ctypes, sva.ctypes, ints[3:].ctypes,
            v.ctypes, ints[4:].ctypes, work.ctypes, ints[5:].ctypes, ints[6:].ctypes)
    if ints[6] != 0:  # no convergence in 30 sweeps (not seen in practice)
        U, sigma, Vt = bidiagonal_svd(jacobian * half * rest)
        if not complete:
            U = np.ascontiguousarray(U[:, :sigma.shape[0]])
        return U, sigma / half / rest, Vt
    # work[0] is LAPACK's own scale factor (1 unless over/underflow); then undo ours.
    sigma = sva * work[0] / half / rest
    # Rows of ``a`` are the left vectors of A, rows of ``v`` (C order) its right vectors.
    if wide:  # A = J^T: A's left vectors are J's right ones (thin), A's right are J's left.
        return np.ascontiguousarray(v.T), sigma, orthonormal_rows(a, cols)
    # A left vector of a zero or denormal sigma comes back zero or not of unit length
    # (1 / sigma overflows): completed, as the square ``U``'s columns beyond k are.
    return orthonormal_rows(a, rows if complete else cols).T.copy(), sigma, v.copy()


@kernel
def _tall(jacobian: np.ndarray, half: float, rest: float) -> tuple[np.ndarray, bool]:
    """The tall one of ``J`` and ``J^T`` times ``half * rest``, as LAPACK reads it.

    LAPACK needs rows >= columns; also returns whether ``J`` is wide. The two
    factors are applied one after the other (their product may overflow). A
    (rows x cols) in Fortran order is, in C order, the (cols, rows) array A^T:
    for a wide J that is J itself, for a tall J it is J^T.
    """
    m, n = jacobian.shape
    wide = m <= n
    rows, cols = (n, m) if wide else (m, n)
    a = np.empty((cols, rows))
    for i in range(cols):
        for j in range(rows):
            a[i, j] = (jacobian[i, j] if wide else jacobian[j, i]) * half * rest
    return a, wide


@kernel
def bidiagonal_svd(jacobian: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``decompose``'s factors by LAPACK's ``dgesvd`` (QR iteration): the fallback.

    Runs on the tall one of ``J`` and ``J^T`` like ``decompose``: A = U_A S VT_A
    with the thin U_A (rows x cols) and the square VT_A (cols x cols).
    """
    a, wide = _tall(jacobian, 1.0, 1.0)
    cols, rows = a.shape
    sigma = np.empty(cols)
    u_a = np.empty((cols, rows))  # Fortran (rows, cols): its C rows are U_A's columns
    vt_a = np.empty((cols, cols))  # Fortran (cols, cols): its C rows are VT_A's columns
    work = np.empty(max(5 * cols + rows, 64))
    ints = np.array([rows, cols, rows, rows, cols, work.shape[0], 0], dtype=np.int32)
    jobs = np.array((ord("S"), ord("A")), dtype=np.uint8)
    _dgesvd(jobs[0:].ctypes, jobs[1:].ctypes, ints[0:].ctypes, ints[1:].ctypes, a.ctypes,
            ints[2:].ctypes, sigma.ctypes, u_a.ctypes, ints[3:].ctypes, vt_a.ctypes,
            ints[4:].ctypes, work.ctypes, ints[5:].ctypes, ints[6:].ctypes)
    if ints[6] != 0:
        raise ValueError("SVD did not converge (dgesvj and dgesvd)")
    if wide:  # J = A^T = VT_A^T S U_A^T: U = VT_A^T, Vt = U_A^T (rows of u_a)
        return vt_a.copy(), sigma, orthonormal_rows(u_a, cols)
    # J = A: U = U_A completed to square, Vt = VT_A.
    return orthonormal_rows(u_a, rows).T.copy(), sigma, np.ascontiguousarray(vt_a.T)


@kernel
def orthonormal_rows(thin: np.ndarray, count: int) -> np.ndarray:
    """(count, d) orthonormal rows: ``thin``'s (k, d) rows, then completed (count >= k).

    A row of ``thin`` that is zero (``dgesvj``'s vector of an exactly zero
    singular value) and the rows beyond k are filled in turn by the unit vector
    farthest from the rows so far, Gram-Schmidt orthogonalised (twice, for
    orthogonality to rounding). Plain loops: on 7-vectors numpy temporaries
    would cost more than the SVD.
    """
    k, d = thin.shape
    out = np.zeros((count, d))
    filled = np.zeros(count, dtype=np.bool_)
    for i in range(k):
        if _dot(thin[i], thin[i]) > 0.25:  # a unit vector; a zero one is filled below
            for j in range(d):
                out[i, j] = thin[i, j]
            filled[i] = True
    for i in range(count):
        if filled[i]:
            continue
        # The unit vector e_j with the largest residual: 1 - sum of the filled rows' j-th squares.
        best, best_residual = 0, -1.0
        for j in range(d):
            residual = 1.0
            for r in range(count):
                if filled[r]:
                    residual -= out[r, j] * out[r, j]
            if residual > best_residual:
                best, best_residual = j, residual
        row = out[i]
        row[best] = 1.0
        for _ in range(2):
            for r in range(count):
                if filled[r]:
                    weight = _dot(out[r], row)
                    for j in range(d):
                        row[j] -= weight * out[r, j]
        norm = np.sqrt(_dot(row, row))
        for j in range(d):
            row[j] /= norm
        filled[i] = True
    return out


@kernel
def _dot(a: np.ndarray, b: np.ndarray) -> float:
    total = 0.0
    for i in range(a.shape[0]):
        total += a[i] * b[i]
    return total


def manipulability(sigma: np.ndarray) -> float:
    """Yoshikawa manipulability: the product of the singular values (ellipsoid volume)."""
    return float(np.prod(sigma))


def condition_number(sigma: np.ndarray) -> float:
    """sigma_max / sigma_min, saturated at sigma_max / CONDITION_FLOOR at exact singularities."""
    return float(sigma[0] / max(sigma[-1], CONDITION_FLOOR))


@kernel
def rank(sigma: np.ndarray, eps: float) -> int:
    """Number of singular values at or above ``eps`` (``sigma`` descending)."""
    count = 0
    while count < sigma.shape[0] and sigma[count] >= eps:
        count += 1
    return count


def null_space_basis(svd: JacobianSvd, eps: float) -> np.ndarray:
    """(n, n - rank) orthonormal basis of the Jacobian's null space (columns)."""
    return svd.Vt[rank(svd.sigma, eps):].T
