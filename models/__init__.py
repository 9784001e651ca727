"""Robot descriptions: one source file per robot, built into Pinocchio and MuJoCo models."""

from rrc.models.kinematics import Kinematics
from rrc.models.registry import ROBOT_NAMES, get_robot
from rrc.models.robot import Robot

__all__ = ["ROBOT_NAMES", "Kinematics", "Robot", "get_robot"]
