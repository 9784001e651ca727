"""The kernel cache follows every kernel source, not only the kernel's own file."""

from __future__ import annotations

import ast
from pathlib import Path

from controllers import kernel_cache

CONTROLLERS = Path(kernel_cache.__file__).resolve().parent


def _controllers_imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            parts = node.module.split(".")
            if parts[0] == "controllers" and len(parts) == 2:
                names.add(parts[1])
            elif node.module == "controllers":
                names.update(alias.name for alias in node.names)
    return names


def test_kernel_modules_cover_every_kernel_and_what_it_imports():
    kernels = {p.stem for p in CONTROLLERS.glob("*.py") if "@njit" in p.read_text()}
    assert kernels <= set(kernel_cache.KERNEL_MODULES)
    for name in kernel_cache.KERNEL_MODULES:
        imported = _controllers_imports(CONTROLLERS / f"{name}.py")
        assert imported <= set(kernel_cache.KERNEL_MODULES), (name, imported)


def test_refresh_drops_cached_kernels_when_a_source_changes(tmp_path):
    modules = ("a", "b")
    for name in modules:
        (tmp_path / f"{name}.py").write_text(f"x = '{name}'\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    stale = [cache / "a._law-1.py311.nbi", cache / "a._law-1.py311.1.nbc"]
    for path in stale:
        path.write_bytes(b"old")
    keep = cache / "a.cpython-311.pyc"
    keep.write_bytes(b"bytecode")

    assert kernel_cache.refresh(tmp_path, modules)  # no marker yet: dropped
    assert not any(p.exists() for p in stale) and keep.exists()
    for path in stale:
        path.write_bytes(b"fresh")
    assert not kernel_cache.refresh(tmp_path, modules)  # same sources: kept
    assert all(p.exists() for p in stale)
    (tmp_path / "b.py").write_text("x = 'edited'\n")  # an edit to another module
    assert kernel_cache.refresh(tmp_path, modules)
    assert not any(p.exists() for p in stale)
    assert (cache / kernel_cache.MARKER).read_text() == kernel_cache.sources_digest(
        tmp_path, modules)
