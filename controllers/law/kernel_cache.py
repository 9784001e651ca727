"""numba's on-disk cache of the law's kernels, kept in step with all their sources.

numba keys each cached kernel on its own source file only. The law's kernel
(``resolved_rate._law``) compiles the guards, the policies, the SVD and the
row layout's constants into itself, so after an edit to ``guards.py`` alone it
would still load its old machine code from the cache: a silent stale law.

``install`` (``controllers`` calls it on import, before any kernel is defined)
puts ``KernelSourcesLocator`` first among numba's cache locators: for the
kernel modules (``KERNEL_MODULES``) it keeps numba's usual ``__pycache__``
files but stamps them with the SHA-256 of every kernel source, read when the
kernel is defined. numba loads a cached kernel only when its stamp equals the
current one, so an edit to any of them recompiles every kernel (once,
15-20 s), and a process that was started before an edit and saves its kernels
after it stamps them with the sources it really compiled: they are never
taken for the new ones. Where numba's locator list is not where this expects
it (another numba), ``refresh`` deletes the cached kernels on a source change
instead.
"""

from __future__ import annotations

import functools
import hashlib
import os
import tempfile
from pathlib import Path

from numba.core import caching

#: Modules under ``controllers/`` whose code or constants end up in a compiled kernel.
KERNEL_MODULES = ("guards", "inverse_policies", "null_space", "params", "resolved_rate",
                  "solution", "svd", "task")

FOLDER = Path(__file__).resolve().parent
MARKER = "kernels.sha256"


def sources_digest(folder: Path, modules: tuple[str, ...] = KERNEL_MODULES) -> str:
    """SHA-256 over the kernel modules' sources, in order."""
    digest = hashlib.sha256()
    for name in modules:
        digest.update(name.encode())
        digest.update((folder / f"{name}.py").read_bytes())
    return digest.hexdigest()


class KernelSourcesLocator(caching.InTreeCacheLocator):
    """numba's in-tree cache for the kernel modules, stamped with all their sources' digest."""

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


@functools.cache
def _digest_once(folder: Path, modules: tuple[str, ...]) -> str:
    """``sources_digest``, read once per process (when the first kernel is defined)."""
    return sources_digest(folder, modules)


def install() -> bool:
    """Put ``KernelSourcesLocator`` first among numba's locators; True if it could.

    Without numba's locator list (another version), falls back to ``refresh``.
    """
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    classes = getattr(impl, "_locator_classes", None)
    if not isinstance(classes, list) or not hasattr(caching, "InTreeCacheLocator"):
        refresh()
        return False
    if KernelSourcesLocator not in classes:
        classes.insert(0, KernelSourcesLocator)
    return True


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
