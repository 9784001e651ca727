"""The SVD the law runs on (LAPACK's dgesvj + completion) against numpy's, as properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from rrc.law.svd import bidiagonal_svd, decompose, decompose_thin, jacobian_svd
from rrc.models import Kinematics, load_robot

SHAPES = st.tuples(st.integers(1, 7), st.integers(1, 8))
ENTRIES = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)


@st.composite
def matrices(draw) -> np.ndarray:
    """Dense, low-rank, or with exact zero / repeated rows and columns."""
    m, n = draw(SHAPES)
    kind = draw(st.sampled_from(("dense", "low_rank", "zero_row", "repeated_row", "zero_col")))
    a = draw(arrays(float, (m, n), elements=ENTRIES))
    if kind == "low_rank":
        r = draw(st.integers(0, min(m, n)))
        a = a[:, :r] @ draw(arrays(float, (r, n), elements=ENTRIES)) if r else np.zeros((m, n))
    elif kind == "zero_row":
        a[draw(st.integers(0, m - 1))] = 0.0
    elif kind == "repeated_row" and m > 1:
        a[-1] = a[0]
    elif kind == "zero_col":
        a[:, draw(st.integers(0, n - 1))] = 0.0
    return a


def assert_decomposition(a: np.ndarray, U: np.ndarray, sigma: np.ndarray, Vt: np.ndarray,
                         rows_of_vt: int) -> None:
    m, n = a.shape
    k = min(m, n)
    scale = max(1.0, np.abs(a).max())
    assert U.shape == (m, m) and sigma.shape == (k,) and Vt.shape == (rows_of_vt, n)
    assert np.all(np.diff(sigma) <= 0.0) and np.all(sigma >= 0.0)
    assert np.allclose(sigma, np.linalg.svd(a, compute_uv=False), rtol=0, atol=1e-12 * scale)
    assert np.allclose(U.T @ U, np.eye(m), atol=1e-12)
    assert np.allclose(Vt @ Vt.T, np.eye(rows_of_vt), atol=1e-12)
    assert np.allclose(U[:, :k] @ np.diag(sigma) @ Vt[:k], a, rtol=0, atol=1e-12 * scale)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(matrices())
def test_decompose_is_an_svd_with_thin_vt(a):
    U, sigma, Vt = decompose(np.ascontiguousarray(a))
    assert_decomposition(a, U, sigma, Vt, min(a.shape))


@settings(max_examples=300, deadline=None, derandomize=True)
@given(matrices())
@example(np.array([[1.0, 2.22507386e-309], [2.22507386e-309, 2.22507386e-309],
                   [2.22507386e-309, 2.22507386e-309]]))  # a denormal sigma_2, found by a full run
def test_decompose_thin_is_decompose_without_completing_a_tall_matrixs_u(a):
    # The re-solve's constraint rows: more active rows than joints make the matrix tall.
    a = np.ascontiguousarray(a)
    U, sigma, Vt = decompose(a)
    thin_U, thin_sigma, thin_Vt = decompose_thin(a)
    m, n = a.shape
    k = min(m, n)
    assert thin_U.shape == (m, k)
    # Bit for bit the same sigma, Vt and first k columns of U, orthonormal even where a
    # singular value is zero or denormal (LAPACK's vector there is not of unit length).
    assert np.array_equal(thin_sigma, sigma) and np.array_equal(thin_Vt, Vt)
    assert np.array_equal(thin_U, U[:, :k])
    assert np.allclose(thin_U.T @ thin_U, np.eye(k), atol=1e-12)
    scale = max(1.0, np.abs(a).max())
    assert np.allclose(thin_U @ np.diag(sigma) @ Vt, a, rtol=0, atol=1e-12 * scale)


def test_decompose_thin_skips_the_cubic_completion_of_a_tall_u():
    # 40 active rows over 7 joints: decompose completes U to 40 x 40, decompose_thin
    # keeps 40 x 7 (the columns the re-solve reads), the same numbers in them.
    a = np.random.default_rng(5).normal(size=(40, 7))
    U, sigma, Vt = decompose(a)
    thin_U, _, _ = decompose_thin(a)
    assert U.shape == (40, 40) and thin_U.shape == (40, 7)
    assert np.array_equal(thin_U, U[:, :7])


@settings(max_examples=200, deadline=None, derandomize=True)
@given(matrices())
def test_the_fallback_dgesvd_gives_the_same_factors(a):
    # decompose falls back to it when dgesvj does not converge (not seen in practice).
    U, sigma, Vt = bidiagonal_svd(np.ascontiguousarray(a))
    assert_decomposition(a, U, sigma, Vt, min(a.shape))


@settings(max_examples=300, deadline=None, derandomize=True)
@given(matrices())
def test_jacobian_svd_is_square_and_spans_the_null_space(a):
    svd = jacobian_svd(a)
    assert_decomposition(a, svd.U, svd.sigma, svd.Vt, a.shape[1])
    rank = int(np.sum(svd.sigma > 1e-9 * max(1.0, np.abs(a).max())))
    null = svd.Vt[rank:]
    assert np.allclose(a @ null.T, 0.0, atol=1e-8 * max(1.0, np.abs(a).max()))


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_singular_values_at_named_singularities_are_tiny_and_relative(name):
    # At an exact singularity dgesvj's smallest singular value is at rounding level
    # (never a spurious 1e-8 from squaring), and the vectors stay orthonormal.
    robot = load_robot(name)
    kinematics = Kinematics(robot)
    for q in robot.named_configurations.values():
        jacobian = kinematics.update(q)[2]
        for rows in (slice(0, 3), slice(0, 6)):
            U, sigma, Vt = decompose(np.ascontiguousarray(jacobian[rows]))
            assert_decomposition(jacobian[rows], U, sigma, Vt, sigma.shape[0])


@pytest.mark.parametrize("magnitude", [1e-310, 1e-250, 1e250, 1e300])
def test_entries_far_from_one_are_rescaled_exactly(magnitude):
    # Denormal or near-overflow entries (never a real Jacobian) degrade LAPACK's vectors;
    # decompose scales by a power of two first and the singular values back.
    a = np.random.default_rng(3).normal(size=(3, 7))
    U, sigma, Vt = decompose(a * magnitude)
    reference_U, reference_sigma, reference_Vt = decompose(a)
    assert np.allclose(sigma / magnitude, reference_sigma, rtol=1e-9 if magnitude > 1e-300
                       else 1e-5)  # a denormal input has lost digits already
    assert np.allclose(U.T @ U, np.eye(3), atol=1e-12)
    assert np.allclose(Vt @ Vt.T, np.eye(3), atol=1e-12)
    assert np.allclose(np.abs(U), np.abs(reference_U), atol=1e-5)
    assert np.allclose(np.abs(Vt), np.abs(reference_Vt), atol=1e-5)


LAPACK_SCRIPT = """
import sys
from rrc.law import lapack
dgesvj = lapack.address("dgesvj")
import numba.np.arraymath  # numba's array library imports cython_blas by name
print("scipy.linalg" in sys.modules)
import scipy.linalg
from numba.extending import get_cython_function_address
assert get_cython_function_address("scipy.linalg.cython_lapack", "dgesvj") == dgesvj
assert scipy.linalg.cython_lapack is sys.modules["scipy.linalg.cython_lapack"]
assert scipy.linalg.cython_blas is sys.modules["scipy.linalg.cython_blas"]
import numpy as np
assert np.allclose(scipy.linalg.svd(np.diag([3.0, 2.0]))[1], [3.0, 2.0])
print("ok")
"""


def test_lapack_loads_without_scipy_linalg_and_scipy_linalg_still_works_after():
    """The law's LAPACK is SciPy's (same addresses); ``scipy.linalg`` is intact when imported."""
    import subprocess
    import sys

    process = subprocess.run([sys.executable, "-c", LAPACK_SCRIPT], capture_output=True,
                             text=True, check=False)
    assert process.stdout.split() == ["False", "ok"], process.stderr
