"""The simulated world: a MuJoCo scene per robot and a velocity-commanded simulation."""

from scenes.scene import build_scene, compile_scene
from scenes.simulation import Simulation

__all__ = ["Simulation", "build_scene", "compile_scene"]
