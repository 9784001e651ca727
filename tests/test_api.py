"""The Python API: one import name, every name where the face says, nothing heavy on import."""

from __future__ import annotations

import ast
import importlib
import importlib.metadata
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import rrc

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numba", "mujoco", "pinocchio", "rerun", "matplotlib", "mink", "scipy", "shapely")


def test_every_public_name_resolves_to_the_module_the_face_names():
    assert set(rrc.__all__) == {"__version__", *rrc._API}
    for name, module in rrc._API.items():
        assert getattr(rrc, name) is getattr(importlib.import_module(module), name), name
    assert set(rrc.__all__) <= set(dir(rrc))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        rrc.nope  # noqa: B018


def test_the_type_checking_imports_match_the_lazy_table():
    tree = ast.parse((ROOT / "controllers" / "__init__.py").read_text())
    declared = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            for statement in node.body:
                for alias in statement.names:
                    declared[alias.name] = statement.module
    assert declared == rrc._API


def _run(code: str, cwd: Path) -> str:
    process = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True,
                             text=True, check=False, timeout=300)
    assert process.returncode == 0, process.stderr
    return process.stdout.strip()


def test_importing_rrc_loads_no_heavy_library(tmp_path):
    code = ("import sys, rrc; print(sorted({m.split('.')[0] for m in sys.modules} & "
            f"set({HEAVY!r})))")
    assert _run(code, tmp_path) == "[]"


def test_a_user_project_with_its_own_models_controllers_and_scenes_works_beside_rrc(tmp_path):
    for package in ("models", "controllers", "scenes", "planners"):
        (tmp_path / package).mkdir()
        (tmp_path / package / "__init__.py").write_text(f"OWNER = 'user {package}'\n")
    code = """
import models, controllers, scenes, planners
import numpy as np
import rrc
robot = rrc.load_robot("planar2")
controller = rrc.make_controller("guarded", robot)
run = rrc.run_reach(controller, rrc.Target([1.2, 0.8, 0.0]),
                    settings=rrc.ReachSettings(duration=0.2))
import models as again
print(models.OWNER, controllers.OWNER, scenes.OWNER, planners.OWNER, again is models,
      run.steps > 0)
"""
    assert _run(code, tmp_path) == "user models user controllers user scenes user planners " \
                                   "True True"


def test_the_version_is_one_figure_everywhere():
    metadata = importlib.metadata.version("resolved-rate-control")
    assert rrc.__version__ == metadata
    for command in ([sys.executable, "-m", "rrc", "--version"],
                    [str(Path(sys.executable).with_name("rrc")), "--version"]):
        process = subprocess.run(command, capture_output=True, text=True, check=True)
        assert process.stdout.strip() == f"rrc {metadata}"


def test_python_dash_m_rrc_is_the_rrc_command():
    process = subprocess.run([sys.executable, "-m", "rrc", "inspect", "--robot", "planar2",
                              "--q", "0", "0"], capture_output=True, text=True, check=True)
    assert "S = [2.236068 0.      ]" in process.stdout


def test_pyproject_installs_every_package_folder_and_its_data():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    dirs = config["package-dir"]
    listed = set(config["packages"])
    data = config["package-data"]

    def package_of(package: str, folder: str, path: Path) -> str | None:
        name = ".".join((package, *path.relative_to(ROOT / folder).parts))
        if any(name.startswith(other + ".") or name == other for other in dirs
               if other != package and other.startswith(package)):
            return None  # another package-dir entry's
        return name

    found, data_files = set(), []
    for package, folder in dirs.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            if (name := package_of(package, folder, init.parent)) is not None:
                found.add(name)
        for path in (ROOT / folder).rglob("*"):
            if path.suffix in (".xml", ".toml", ".json") and "__pycache__" not in path.parts \
                    and (name := package_of(package, folder, path.parent)) is not None:
                found.add(name)  # a data folder is a package of its own (setuptools warns else)
                data_files.append((name, path))
    assert found == listed
    assert data_files
    for owner, path in data_files:
        assert any(path.match(pattern) for pattern in data.get(owner, ())), path
