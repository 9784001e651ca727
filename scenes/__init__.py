"""The simulated world: a MuJoCo scene per robot and a velocity-commanded simulation."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from rrc.common.lazy import lazy_names

if TYPE_CHECKING:
    from rrc.scenes.scene import build_scene, compile_scene
    from rrc.scenes.simulation import Simulation

#: The committed reach suites (TOML task files and the baseline), shipped with the package.
SUITES_FOLDER = Path(__file__).resolve().parent / "suites"
#: The committed obstacle files.
OBSTACLES_FOLDER = Path(__file__).resolve().parent / "obstacles"

__all__ = ["OBSTACLES_FOLDER", "SUITES_FOLDER", "Simulation", "build_scene", "compile_scene"]
__getattr__, __dir__ = lazy_names(__name__, {
    "build_scene": "rrc.scenes.scene", "compile_scene": "rrc.scenes.scene",
    "Simulation": "rrc.scenes.simulation",
})
