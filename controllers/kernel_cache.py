"""numba's on-disk cache of the law's kernels, kept in step with their sources.

numba keys each cached kernel on its own source file only. The law's kernel
(``resolved_rate._law``) compiles the guards, the policies, the SVD and the
row layout's constants into itself, so after an edit to ``guards.py`` alone it
would still load its old machine code from the cache: a silent stale law.

``refresh`` hashes every kernel source (``KERNEL_MODULES``) and compares the
digest with the one the cache was built from (``__pycache__/kernels.sha256``);
on a difference it deletes the cached kernels, which then compile afresh
(once, 15-20 s). ``controllers`` calls it on import.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

#: Modules under ``controllers/`` whose code or constants end up in a compiled kernel.
KERNEL_MODULES = ("guards", "inverse_policies", "null_space", "params", "resolved_rate",
                  "solution", "svd", "task")

MARKER = "kernels.sha256"


def sources_digest(folder: Path, modules: tuple[str, ...] = KERNEL_MODULES) -> str:
    """SHA-256 over the kernel modules' sources, in order."""
    digest = hashlib.sha256()
    for name in modules:
        digest.update(name.encode())
        digest.update((folder / f"{name}.py").read_bytes())
    return digest.hexdigest()


def refresh(folder: Path | None = None, modules: tuple[str, ...] = KERNEL_MODULES) -> bool:
    """Delete ``folder``'s cached kernels when their sources changed; True if it did.

    A cache that cannot be read or written (a read-only install) is left alone.
    """
    folder = Path(__file__).resolve().parent if folder is None else folder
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
