"""The kernel cache follows every kernel source, not only the kernel's own file."""

from __future__ import annotations

import ast
from pathlib import Path

from rrc.law import kernel_cache

LAW = Path(kernel_cache.__file__).resolve().parent


def _law_imports(path: Path) -> set[str]:
    """The ``rrc.law`` modules that ``path`` imports."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            parts = node.module.split(".")
            if parts[:2] == ["rrc", "law"] and len(parts) == 3:
                names.add(parts[2])
            elif node.module == "rrc.law":
                names.update(alias.name for alias in node.names)
    return names


def test_kernel_modules_cover_every_kernel_and_what_it_imports():
    sources = {p.stem: p.read_text() for p in LAW.glob("*.py") if p.stem != "kernel_cache"}
    assert not [name for name, text in sources.items() if "njit" in text]  # all via @kernel
    kernels = {name for name, text in sources.items() if "@kernel" in text}
    assert kernels <= set(kernel_cache.KERNEL_MODULES)
    for name in kernel_cache.KERNEL_MODULES:
        imported = _law_imports(LAW / f"{name}.py") - {"kernel_cache"}
        assert imported <= set(kernel_cache.KERNEL_MODULES), (name, imported)
    # kernel()'s compile options live in kernel_cache: an edit there recompiles too
    assert "kernel_cache" in kernel_cache.KERNEL_MODULES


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


def test_every_kernel_is_stamped_with_all_kernel_sources():
    import importlib

    from numba.core.dispatcher import Dispatcher

    digest = kernel_cache.sources_digest(kernel_cache.FOLDER)
    cached = 0
    for name in kernel_cache.KERNEL_MODULES:
        module = importlib.import_module(f"rrc.law.{name}")
        for value in vars(module).values():
            cache = getattr(value, "_cache", None) if isinstance(value, Dispatcher) else None
            if cache is None or not hasattr(cache, "_impl"):
                continue  # not cached (cache=False)
            assert isinstance(cache._impl._locator, kernel_cache.KernelSourcesLocator), value
            assert cache._cache_file._source_stamp == digest, value
            cached += 1
    assert cached >= 5  # the law, the SVD, the guards...


STALE_SCRIPT = """
import sys
from pathlib import Path
from numba.core import caching
folder = Path(sys.argv[1])
if sys.argv[2] in ("ours", "read-only"):
    from rrc.law.kernel_cache import KernelSourcesLocator, KernelSourcesUserLocator

    class Locator(KernelSourcesLocator):
        folder = folder.resolve()
        modules = ("kernel", "helper")

        def ensure_cache_path(self):
            if sys.argv[2] == "read-only":  # as in a site-packages the user cannot write
                raise PermissionError(13, "Permission denied")
            super().ensure_cache_path()

    class UserLocator(KernelSourcesUserLocator):
        folder = folder.resolve()
        modules = ("kernel", "helper")

    caching.CacheImpl._locator_classes[:0] = [Locator, UserLocator]
sys.path.insert(0, str(folder))
import kernel
print(kernel.law())
"""


def _run(folder: Path, locator: str, cache_home: Path | None = None) -> int:
    import os
    import subprocess
    import sys

    env = {key: value for key, value in os.environ.items() if key != "NUMBA_CACHE_DIR"}
    if cache_home is not None:
        env["XDG_CACHE_HOME"] = str(cache_home)  # numba's user-wide folder goes under it
    process = subprocess.run([sys.executable, "-c", STALE_SCRIPT, str(folder), locator],
                             capture_output=True, text=True, check=True,
                             cwd=LAW.parent, env=env)
    return int(process.stdout.split()[-1])


def test_an_edit_to_an_imported_kernel_module_recompiles_the_kernel_that_uses_it(tmp_path):
    """numba alone loads the stale law after an edit to the helper it compiled in; ours not."""
    for locator in ("numba", "ours"):
        folder = tmp_path / locator
        folder.mkdir()
        (folder / "helper.py").write_text(
            "from numba import njit\n\n@njit(cache=True)\ndef gain():\n    return 1\n")
        (folder / "kernel.py").write_text(
            "from numba import njit\nfrom helper import gain\n\n"
            "@njit(cache=True)\ndef law():\n    return gain()\n")
        assert _run(folder, locator) == 1  # compiled and cached
        (folder / "helper.py").write_text(
            "from numba import njit\n\n@njit(cache=True)\ndef gain():\n    return 2\n")
        assert _run(folder, locator) == (1 if locator == "numba" else 2)


def test_a_read_only_install_caches_in_the_user_folder_and_still_follows_edits(tmp_path):
    folder, home = tmp_path / "site", tmp_path / "home"
    folder.mkdir()
    (folder / "helper.py").write_text(
        "from numba import njit\n\n@njit(cache=True)\ndef gain():\n    return 1\n")
    (folder / "kernel.py").write_text(
        "from numba import njit\nfrom helper import gain\n\n"
        "@njit(cache=True)\ndef law():\n    return gain()\n")
    assert _run(folder, "read-only", home) == 1
    assert not (folder / "__pycache__").exists() or not list(
        (folder / "__pycache__").glob("*.nbi"))  # nothing next to the sources
    saved = list(home.rglob("kernel.law-*.nbi"))
    assert saved, list(home.rglob("*"))  # the user-wide folder holds the kernel
    (folder / "helper.py").write_text(
        "from numba import njit\n\n@njit(cache=True)\ndef gain():\n    return 2\n")
    assert _run(folder, "read-only", home) == 2  # stamped with every source there too


def test_importing_rrc_and_its_cli_leaves_numba_alone():
    import subprocess
    import sys

    script = ("import sys, rrc, rrc.cli; rrc.cli.build_parser(); "
              "print(sorted(m for m in sys.modules if m.split('.')[0] in "
              "('numba', 'mujoco', 'pinocchio', 'rerun', 'matplotlib', 'mink', 'scipy')))")
    process = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                             check=True, cwd=LAW.parent)
    assert process.stdout.strip() == "[]"


def test_a_compile_is_announced_in_one_line_and_a_cached_kernel_is_not(caplog, monkeypatch):
    from rrc.control import controller as controller_module
    from rrc.law import resolved_rate
    from rrc.models import load_robot

    robot = load_robot("planar2")
    controller_module.ResolvedRateController("guarded", robot, _params(), "planar_xy")
    assert resolved_rate.law_kernel_ready()  # compiled or loaded by now
    caplog.clear()  # a cold cache announced the first compile above
    with caplog.at_level("WARNING", logger="rrc"):
        controller_module.ResolvedRateController("guarded", robot, _params(), "planar_xy")
        assert not caplog.records
        monkeypatch.setattr(controller_module, "law_kernel_ready", lambda: False)
        controller_module.ResolvedRateController("guarded", robot, _params(), "planar_xy")
    assert [r.getMessage().startswith("rrc: compiling the control law's kernels")
            for r in caplog.records] == [True]


def test_a_kernel_of_a_fresh_folder_is_not_ready_until_compiled(tmp_path):
    import importlib
    import sys

    from rrc.law.kernel_cache import is_ready

    (tmp_path / "fresh_kernel.py").write_text(
        "from numba import njit\n\n@njit(cache=True)\ndef one():\n    return 1\n")
    sys.path.insert(0, str(tmp_path))
    try:
        module = importlib.import_module("fresh_kernel")
        assert not is_ready(module.one)
        assert module.one() == 1
        assert is_ready(module.one)
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("fresh_kernel", None)


def _params():
    from rrc.law.params import ControllerParams

    return ControllerParams()
