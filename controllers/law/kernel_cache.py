"""numba's on-disk cache of the law's kernels, kept in step with all their sources.

numba keys each cached kernel on its own source file only. The law's kernel
(``resolved_rate._law``) compiles the guards, the policies, the SVD and the
row layout's constants into itself, so after an edit to ``guards.py`` alone it
would still load its old machine code from the cache: a silent stale law.

Every kernel is defined with ``@kernel`` (``numba.njit(cache=True)``, after
``install``): the first definition puts this module's locators first among
numba's, so importing ``rrc`` itself changes nothing. For the kernel modules
(``KERNEL_MODULES``) they keep numba's usual files but stamp them with the
SHA-256 of every kernel source, read when the first kernel is defined. numba
loads a cached kernel only when its stamp equals the current one, so an edit to
any of them recompiles every kernel (once, 15-20 s), and a process that was
started before an edit and saves its kernels after it stamps them with the
sources it really compiled: they are never taken for the new ones.

Where the kernels live, as numba would put them: in ``$NUMBA_CACHE_DIR`` when it
is set; else next to the sources (``__pycache__``) when that folder is writable,
as in a checkout or a user's own environment; else (a read-only site-packages)
in numba's user-wide cache folder (``~/.cache/numba``), stamped the same way. Where
numba's locator list is not where this expects it (another numba), ``refresh``
deletes the in-tree cached kernels on a source change instead.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from numba import njit
from numba.core import caching

#: Modules of ``rrc.law`` whose code or constants end up in a compiled kernel; this one
#: too, for ``kernel``'s compile options (an option changed here must not load machine
#: code compiled with the old one).
KERNEL_MODULES = ("collision", "guards", "inverse_policies", "joint_box", "kernel_cache",
                  "lapack", "names", "null_space", "params", "resolved_rate", "saturation",
                  "solution", "svd", "task")

FOLDER = Path(__file__).resolve().parent
MARKER = "kernels.sha256"

LOGGER = logging.getLogger("rrc")


def sources_digest(folder: Path, modules: tuple[str, ...] = KERNEL_MODULES) -> str:
    """SHA-256 over the kernel modules' sources, in order."""
    digest = hashlib.sha256()
    for name in modules:
        digest.update(name.encode())
        digest.update((folder / f"{name}.py").read_bytes())
    return digest.hexdigest()


class _KernelSources:
    """A numba locator for the kernel modules only, stamped with all their sources' digest."""

    folder = FOLDER
    modules = KERNEL_MODULES

    def get_source_stamp(self) -> str:
        """The digest of every kernel source, as this process read them."""
        return _digest_once(self.folder, self.modules)

    @classmethod
    def from_function(cls, py_func, py_file):
        """This locator for a function of a kernel module, None for any other."""
        path = Path(py_file).resolve()
        if path.parent != cls.folder or path.stem not in cls.modules:
            return None  # not ours: numba's next locator
        return super().from_function(py_func, py_file)


class KernelSourcesDirLocator(_KernelSources, caching.UserProvidedCacheLocator):
    """The kernels in ``$NUMBA_CACHE_DIR``, when the user set it (numba's own first choice)."""


class KernelSourcesLocator(_KernelSources, caching.InTreeCacheLocator):
    """The kernels next to their sources (``__pycache__``), when that folder is writable."""


class KernelSourcesUserLocator(_KernelSources, caching.UserWideCacheLocator):
    """The kernels in numba's user-wide cache folder: a read-only install's fallback."""


@functools.cache
def _digest_once(folder: Path, modules: tuple[str, ...]) -> str:
    """``sources_digest``, read once per process (when the first kernel is defined)."""
    return sources_digest(folder, modules)


def install() -> bool:
    """Put the kernel locators first among numba's locators; True if it could.

    numba tries them in its own order: ``$NUMBA_CACHE_DIR`` when set, next to the
    sources, then the user-wide folder. Without numba's locator list (another
    version), falls back to ``refresh``.
    """
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    classes = getattr(impl, "_locator_classes", None)
    if not isinstance(classes, list):
        refresh()
        return False
    for position, locator in enumerate((KernelSourcesDirLocator, KernelSourcesLocator,
                                        KernelSourcesUserLocator)):
        if locator not in classes:
            classes.insert(position, locator)
    return True


@functools.cache
def _installed() -> bool:
    return install()


def kernel(function: Callable) -> Callable:
    """``numba.njit(cache=True)`` for a function of a kernel module, its cache stamped.

    Use it for every kernel of ``KERNEL_MODULES``; the locators are installed
    before the first one is defined.
    """
    _installed()
    return njit(cache=True)(function)


def is_ready(dispatcher: Callable) -> bool:
    """True when a call of ``dispatcher`` (a ``@kernel``) will not compile it.

    That is when this process has compiled or loaded it already, or the cache holds
    machine code for its current sources. False also when numba's cache internals are
    not where this expects them (then a compile may be announced that does not come).
    """
    if getattr(dispatcher, "overloads", None):
        return True
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except (AttributeError, OSError, ValueError, EOFError):
        return False


def announce_compile() -> None:
    """Say in one line (logger ``rrc``: on stderr unless logging is set up) that kernels compile."""
    LOGGER.warning("rrc: compiling the control law's kernels (once after an install or an "
                   "edit, about a minute); later runs load them from the cache")


def refresh(folder: Path | None = None, modules: tuple[str, ...] = KERNEL_MODULES) -> bool:
    """Delete ``folder``'s cached kernels when their sources changed; True if it did.

    The fallback of ``install``: it compares the digest with the one the cache
    was built from (``__pycache__/kernels.sha256``). A cache that cannot be read
    or written (a read-only install) is left alone.
    """
    folder = FOLDER if folder is None else folder
    cache = folder / "__pycache__"
    digest = sources_digest(folder, modules)
    marker = cache / MARKER
    try:
        if marker.read_text() == digest:
            return False
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for path in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
            path.unlink(missing_ok=True)
        handle, temporary = tempfile.mkstemp(dir=cache, prefix=MARKER)
        with os.fdopen(handle, "w") as out:
            out.write(digest)
        os.replace(temporary, marker)
    except OSError:
        return False
    return True
