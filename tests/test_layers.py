"""The layers of ``rrc`` import downward only, and no modules import each other in a circle.

Every import counts: at module level, inside functions (the lazy ones) and under
``TYPE_CHECKING``. The layers, bottom to top, are the subpackages in ``LAYERS``; a
module may import its own layer and the ones below it. The package's face
(``rrc/__init__.py``, ``rrc/__main__.py``) stands above them all.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Where each part of the ``rrc`` package lives in this repository (pyproject's package-dir).
PACKAGE_DIRS = {"rrc": "controllers", "rrc.models": "models", "rrc.scenes": "scenes",
                "rrc.planners": "planners"}

#: The layers, bottom to top.
LAYERS = ("rrc.common", "rrc.models", "rrc.scenes", "rrc.planners", "rrc.law", "rrc.control",
          "rrc.loop", "rrc.recording", "rrc.suite", "rrc.bench", "rrc.cli")

#: Top-level names a module of ours must never import: the repository's folders.
FOLDER_NAMES = ("controllers", "models", "scenes", "planners")


def _modules() -> dict[str, Path]:
    """Every module of the package, by dotted name."""
    modules = {}
    for package, folder in PACKAGE_DIRS.items():
        base = ROOT / folder
        for path in sorted(base.rglob("*.py")):
            parts = path.relative_to(base).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            name = ".".join((package, *parts))
            if package == "rrc" and len(parts) and f"rrc.{parts[0]}" in PACKAGE_DIRS:
                continue  # not under controllers/
            modules[name] = path
    return modules


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """The ``rrc`` modules that module ``name`` imports, anywhere in its file."""
    found = set()
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative
                anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{anchor}.{base}" if base else anchor
            # ``from package import module`` imports the module; other names, the base.
            modules = [f"{base}.{alias.name}" for alias in node.names
                       if f"{base}.{alias.name}" in MODULES]
            targets = modules if len(modules) == len(node.names) else [base, *modules]
        else:
            continue
        for dotted in targets:
            module = dotted
            while module and module not in MODULES:
                module = module.rpartition(".")[0]
            if module and module != name:
                found.add(module)
    return found


def _layer(name: str) -> int:
    """Index in ``LAYERS`` of module ``name``'s layer; len(LAYERS) for the package's face."""
    for index, layer in enumerate(LAYERS):
        if name == layer or name.startswith(layer + "."):
            return index
    return len(LAYERS)


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def test_the_package_is_read_whole():
    assert len(MODULES) > 40
    assert {"rrc", "rrc.law.resolved_rate", "rrc.models.robot", "rrc.cli"} <= set(MODULES)
    assert all(_layer(name) < len(LAYERS) for name in MODULES
               if name not in ("rrc", "rrc.__main__"))


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_module_imports_a_layer_above_its_own(name):
    upward = sorted(target for target in GRAPH[name] if _layer(target) > _layer(name))
    assert not upward, f"{name} ({LAYERS[_layer(name)]}) imports {upward}"


def test_no_circle_of_imports():
    """Depth-first search over the whole import graph; a back edge is a circle."""
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    stack: list[str] = []
    circles = []

    def visit(name: str) -> None:
        state[name] = 1
        stack.append(name)
        for target in sorted(GRAPH[name]):
            if state.get(target) == 1:
                circles.append(stack[stack.index(target):] + [target])
            elif target not in state:
                visit(target)
        stack.pop()
        state[name] = 2

    for name in sorted(GRAPH):
        if name not in state:
            visit(name)
    assert not circles, "\n".join(" -> ".join(circle) for circle in circles)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_module_imports_a_repository_folder_by_its_own_name(name):
    tree = ast.parse(MODULES[name].read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        roots = ([alias.name for alias in node.names] if isinstance(node, ast.Import)
                 else [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level
                 else [])
        for root in roots:
            assert root.split(".")[0] not in FOLDER_NAMES, f"{name} imports {root}"


def test_argparse_lives_in_the_cli_only():
    users = sorted(name for name, path in MODULES.items()
                   if "argparse" in path.read_text(encoding="utf-8")
                   and not name.startswith("rrc.cli"))
    assert not users
