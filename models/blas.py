"""One OpenBLAS thread while SciPy's small optimisations run.

SciPy's L-BFGS-B (``setulb``) calls BLAS on vectors of a few joints; OpenBLAS wakes
its thread pool for them. On a loaded machine (2 cores shared by several processes)
that made one 22-iteration minimisation of a panda's TCP distance take 0.11 s instead
of 0.004 s (27x, measured with and without ``OPENBLAS_NUM_THREADS=1``). The control
loop is not affected (its SVDs ran at the same rate both ways). `one_blas_thread`
sets every loaded OpenBLAS (NumPy's and SciPy's) to one thread for a block and
restores it after; where OpenBLAS is not found (another BLAS, another system) it does
nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
from collections.abc import Callable, Iterator
from typing import ParamSpec, TypeVar

P = ParamSpec("P")
R = TypeVar("R")


@functools.cache
def _openblas() -> tuple[tuple[object, object], ...]:
    """(get, set) thread-count functions of every OpenBLAS loaded in this process."""
    try:
        with open("/proc/self/maps") as handle:
            paths = {line.split()[-1] for line in handle
                     if "openblas" in line.split()[-1].lower()}
    except OSError:
        return ()
    found = []
    for path in sorted(paths):
        try:
            library = ctypes.CDLL(path)
        except OSError:
            continue
        for get_name, set_name in (
                ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
                ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
                ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
                ("openblas_get_num_threads", "openblas_set_num_threads")):
            getter = getattr(library, get_name, None)
            setter = getattr(library, set_name, None)
            if getter is not None and setter is not None:
                getter.restype = ctypes.c_int
                setter.argtypes = [ctypes.c_int]
                found.append((getter, setter))
                break
    return tuple(found)


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with every loaded OpenBLAS on one thread."""
    import scipy.optimize  # noqa: F401  (loads SciPy's OpenBLAS before it is looked for)

    libraries = _openblas()
    before = [getter() for getter, _ in libraries]
    for _, setter in libraries:
        setter(1)
    try:
        yield
    finally:
        for (_, setter), count in zip(libraries, before, strict=True):
            setter(count)


def single_threaded(function: Callable[P, R]) -> Callable[P, R]:
    """`function` run under `one_blas_thread`."""

    @functools.wraps(function)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        with one_blas_thread():
            return function(*args, **kwargs)

    return wrapper
