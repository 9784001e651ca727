"""SciPy's LAPACK for the compiled law, loaded without importing ``scipy.linalg``.

The law's kernels call LAPACK's ``dgesvj`` and ``dgesvd`` from SciPy's bundled LAPACK
(``svd.py`` binds them by symbol name, so the cached kernels stay valid across runs).
The routines live in the extension modules ``scipy.linalg.cython_lapack`` and
``cython_blas``, which load in milliseconds; importing them by name first runs
``scipy.linalg``'s whole ``__init__`` (0.3 s of CPU here, a third of a cached reach's
start-up), and numba imports ``cython_blas`` by name when its array library loads.

``preload`` loads both from their files and registers them under their names, so
neither import runs ``scipy.linalg``'s ``__init__``. Should ``scipy.linalg`` itself be
imported later, a one-shot import hook binds the two modules on it as usual
(``scipy.linalg.cython_lapack`` keeps working). Any surprise in SciPy's layout falls
back to the plain imports.
"""

from __future__ import annotations

import ctypes
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from pathlib import Path

#: The extension modules preloaded, by their short names.
MODULES = ("cython_blas", "cython_lapack")


def preload() -> None:
    """Load SciPy's ``cython_blas`` and ``cython_lapack`` from their files (once)."""
    if "scipy.linalg" in sys.modules or all(f"scipy.linalg.{m}" in sys.modules for m in MODULES):
        return
    try:
        import scipy

        folder = Path(scipy.__file__).parent / "linalg"
        loaded = {}
        for short in MODULES:
            name = f"scipy.linalg.{short}"
            path = next(folder.glob(f"{short}.*"))
            loader = importlib.machinery.ExtensionFileLoader(name, str(path))
            spec = importlib.util.spec_from_file_location(name, path, loader=loader)
            module = importlib.util.module_from_spec(spec)
            loader.exec_module(module)
            loaded[name] = module
    except Exception:  # noqa: BLE001 -- another SciPy layout: the plain imports then
        return
    sys.modules.update(loaded)
    sys.meta_path.insert(0, _BindOnLinalg())


class _BindOnLinalg(importlib.abc.MetaPathFinder):
    """One shot: when ``scipy.linalg`` is imported, bind the preloaded modules on it."""

    def find_spec(self, fullname, path, target=None):
        """The usual spec of ``scipy.linalg``, its loader binding the preloaded modules."""
        if fullname != "scipy.linalg":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_and_bind(module):
            exec_module(module)
            for short in MODULES:
                setattr(module, short, sys.modules[f"scipy.linalg.{short}"])

        spec.loader.exec_module = exec_and_bind
        return spec


def address(name: str) -> int:
    """The address of LAPACK routine ``name`` (e.g. ``"dgesvj"``) in SciPy's LAPACK."""
    preload()
    module = importlib.import_module("scipy.linalg.cython_lapack")
    capsule = module.__pyx_capi__[name]
    capsule_name = ctypes.pythonapi.PyCapsule_GetName
    capsule_name.restype, capsule_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    pointer = ctypes.pythonapi.PyCapsule_GetPointer
    pointer.restype, pointer.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    return int(pointer(capsule, capsule_name(capsule)))
