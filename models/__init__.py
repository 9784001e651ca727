"""Robot descriptions: one source file per robot, built into Pinocchio and MuJoCo models."""

from __future__ import annotations

from typing import TYPE_CHECKING

from rrc.common.lazy import lazy_names
from rrc.models.names import ROBOT_NAMES

if TYPE_CHECKING:
    from rrc.models.kinematics import Kinematics
    from rrc.models.registry import load_robot
    from rrc.models.robot import Robot

__all__ = ["ROBOT_NAMES", "Kinematics", "Robot", "load_robot"]
__getattr__, __dir__ = lazy_names(__name__, {
    "Kinematics": "rrc.models.kinematics",
    "Robot": "rrc.models.robot",
    "load_robot": "rrc.models.registry",
})
