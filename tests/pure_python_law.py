"""A pytest plugin for the mutation workspace (``scripts/mutation_check.py``): its own ``rrc``.

Loaded with ``-p tests.pure_python_law`` from a workspace the script built, where ``rrc/``
holds the package (``controllers/`` of the checkout, with ``models/``, ``scenes/`` and
``planners/`` inside it, as the install lays them out). It does two things:

- **The workspace's ``rrc``, never the checkout's.** An editable install's finder maps
  ``rrc`` (and ``rrc.models``, ...) to the checkout's folders, so a test would import the
  checkout and never see a mutant. This plugin puts its own finder first on
  ``sys.meta_path``: ``rrc`` and every ``rrc.*`` come from the ``rrc/`` folder beside this
  plugin's ``tests/`` (mutmut's ``mutants/`` copy when mutmut runs the tests). An ``rrc``
  already imported from elsewhere is a usage error.
- **LAPACK without the JIT.** Under ``NUMBA_DISABLE_JIT=1`` (mutmut's trampolines cannot be
  compiled) the kernels run as plain Python, but ``rrc.law.svd`` binds LAPACK's
  ``dgesvj``/``dgesvd`` as numba ``ExternalFunction`` s, which only compiled code can
  call: called from Python they do nothing, silently (the SVD comes back as uninitialised
  buffers). The plugin rebinds both to the same SciPy LAPACK symbols (``rrc.law.lapack``)
  through ctypes, which numpy arrays' ``.ctypes`` pointers feed as they feed the compiled
  call. ``tests/test_mutation_workspace.py`` checks that this pure-Python law gives the
  compiled law's commands.

Outside a workspace (no ``rrc/`` beside ``tests/``) the finder is not installed.
"""

from __future__ import annotations

import ctypes
import importlib.abc
import importlib.machinery
import sys
from pathlib import Path

import pytest

#: The workspace root: the folder holding ``tests/`` and ``rrc/``.
ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "rrc"


class WorkspaceFinder(importlib.abc.MetaPathFinder):
    """``rrc`` and its submodules from ``ROOT / "rrc"`` only."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def find_spec(self, fullname, path=None, target=None):
        """The spec of ``fullname`` under the workspace when it is ``rrc`` or below it."""
        if fullname != PACKAGE and not fullname.startswith(PACKAGE + "."):
            return None
        *parents, _last = fullname.split(".")
        folder = self.root.joinpath(*parents)
        return importlib.machinery.PathFinder.find_spec(fullname, [str(folder)])


def install_finder(root: Path = ROOT) -> bool:
    """Put ``WorkspaceFinder(root)`` first on ``sys.meta_path`` (once); False outside a workspace.

    Raises:
        pytest.UsageError: ``rrc`` is already imported from another folder.
    """
    package = root / PACKAGE
    if not (package / "__init__.py").is_file():
        return False
    loaded = sys.modules.get(PACKAGE)
    if loaded is not None and Path(loaded.__file__).resolve().parent != package:
        raise pytest.UsageError(f"{PACKAGE} is already imported from {loaded.__file__}, "
                                f"not from the workspace {package}")
    if not any(isinstance(f, WorkspaceFinder) and f.root == root for f in sys.meta_path):
        sys.meta_path.insert(0, WorkspaceFinder(root))
    return True


def _lapack(name: str):
    from rrc.law import lapack

    return ctypes.CFUNCTYPE(None, *([ctypes.c_void_p] * 14))(lapack.address(name))


def rebind_lapack() -> bool:
    """Rebind the SVD's LAPACK calls to ctypes when the JIT is off; True if it did."""
    import numba

    if not numba.config.DISABLE_JIT:
        return False
    from rrc.law import svd

    svd._dgesvj = _lapack("dgesvj")
    svd._dgesvd = _lapack("dgesvd")
    return True


def pytest_configure(config) -> None:  # noqa: ARG001 -- pytest's hook signature
    """Before any test imports ``rrc``: the workspace's finder, then LAPACK by ctypes."""
    install_finder()
    rebind_lapack()
