"""The simulated world: a MuJoCo scene per robot and a velocity-commanded simulation."""

from pathlib import Path

from rrc.scenes.scene import build_scene, compile_scene
from rrc.scenes.simulation import Simulation

#: The committed reach suites (TOML task files and the baseline), shipped with the package.
SUITES_FOLDER = Path(__file__).resolve().parent / "suites"
#: The committed obstacle files.
OBSTACLES_FOLDER = Path(__file__).resolve().parent / "obstacles"

__all__ = ["OBSTACLES_FOLDER", "SUITES_FOLDER", "Simulation", "build_scene", "compile_scene"]
