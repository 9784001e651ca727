"""A package face that names its API without importing it: each name loads on first use.

``import rrc`` (or ``rrc.models``) then costs nothing: the heavy libraries (numba,
MuJoCo, Pinocchio, rerun) load with the first name that needs them (PEP 562).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_names(package: str, names: Mapping[str, str]
               ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for package ``package``'s face.

    Args:
        package: The package's ``__name__``.
        names: Each public name and the module that defines it.

    Returns:
        The two module-level functions; assign them to ``__getattr__`` and ``__dir__``.
    """
    def __getattr__(name: str) -> Any:
        module = names.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        importlib.import_module(package).__dict__[name] = value  # loaded once
        return value

    def __dir__() -> list[str]:
        return sorted(set(names) | set(importlib.import_module(package).__dict__))

    return __getattr__, __dir__
