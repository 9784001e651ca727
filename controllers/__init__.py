"""rrc: a resolved-rate arm controller you can see and bound near singularities.

One import for Python users::

    import rrc

    robot = rrc.load_robot("panda")
    controller = rrc.make_controller("guarded", robot)
    target = rrc.Target([0.5, 0.2, 0.4])
    step = controller.solve(robot.home, target, qdot_prev=[0.0] * robot.nq)  # a Solution
    run = rrc.run_reach(controller, target)  # a ReachRun, simulated in MuJoCo
    rrc.record_reach("panda.rrd", controller, target)  # the same reach, for rerun

Every name loads on first use (importing ``rrc`` imports nothing heavy). The layers,
bottom to top: ``rrc.common`` (errors, files), ``rrc.models`` (robots), ``rrc.scenes``
(MuJoCo), ``rrc.planners``, ``rrc.law`` (the control law), ``rrc.control``
(controllers bound to robots, the peers), ``rrc.loop`` (the closed loop),
``rrc.recording`` (rerun), ``rrc.suite`` (the CI gate), ``rrc.bench``, ``rrc.cli``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rrc.common.lazy import lazy_names
from rrc.common.version import __version__

if TYPE_CHECKING:
    from rrc.common.errors import (
        InvalidInput,
        ModelError,
        NonFiniteInput,
        RobotFileError,
        RrcError,
        RunInterrupted,
        TaskFileError,
        UnknownName,
    )
    from rrc.control.controller import Controller, ResolvedRateController, controller_limits
    from rrc.control.factory import make_controller
    from rrc.control.names import CONTROLLER_NAMES
    from rrc.law.names import POLICY_NAMES, TASK_ROWS
    from rrc.law.params import ControllerParams
    from rrc.law.resolved_rate import Limits
    from rrc.law.solution import Solution
    from rrc.law.task import Target
    from rrc.loop.closed_loop import ReachRun, ReachSettings, ReachTrace, run_reach
    from rrc.loop.metrics import summarize
    from rrc.models.kinematics import Kinematics
    from rrc.models.names import ROBOT_NAMES
    from rrc.models.registry import load_robot
    from rrc.models.robot import Robot
    from rrc.recording.recording import record_reach
    from rrc.scenes.simulation import Simulation
    from rrc.suite.report import SuiteCheck, check_suites
    from rrc.suite.runner import run_suites
    from rrc.suite.task_file import load_suites

_API = {
    # robots
    "ROBOT_NAMES": "rrc.models.names", "Robot": "rrc.models.robot",
    "load_robot": "rrc.models.registry", "Kinematics": "rrc.models.kinematics",
    # controllers and the law
    "CONTROLLER_NAMES": "rrc.control.names", "make_controller": "rrc.control.factory",
    "Controller": "rrc.control.controller", "ResolvedRateController": "rrc.control.controller",
    "controller_limits": "rrc.control.controller", "ControllerParams": "rrc.law.params",
    "POLICY_NAMES": "rrc.law.names", "TASK_ROWS": "rrc.law.names",
    "Limits": "rrc.law.resolved_rate", "Solution": "rrc.law.solution", "Target": "rrc.law.task",
    # the closed loop and its recordings
    "run_reach": "rrc.loop.closed_loop", "ReachSettings": "rrc.loop.closed_loop",
    "ReachRun": "rrc.loop.closed_loop", "ReachTrace": "rrc.loop.closed_loop",
    "summarize": "rrc.loop.metrics", "Simulation": "rrc.scenes.simulation",
    "record_reach": "rrc.recording.recording",
    # suites and the gate
    "load_suites": "rrc.suite.task_file", "run_suites": "rrc.suite.runner",
    "check_suites": "rrc.suite.report", "SuiteCheck": "rrc.suite.report",
    # errors
    **{name: "rrc.common.errors" for name in (
        "RrcError", "InvalidInput", "NonFiniteInput", "UnknownName", "ModelError",
        "TaskFileError", "RobotFileError", "RunInterrupted")},
}

__all__ = [  # every name of the API (tests check it against _API)
    "__version__",
    "CONTROLLER_NAMES", "Controller", "ControllerParams", "InvalidInput", "Kinematics",
    "Limits", "ModelError", "NonFiniteInput", "POLICY_NAMES", "ROBOT_NAMES", "ReachRun",
    "ReachSettings", "ReachTrace", "ResolvedRateController", "Robot", "RobotFileError", "RrcError",
    "RunInterrupted", "Simulation", "Solution", "SuiteCheck", "TASK_ROWS", "Target",
    "TaskFileError", "UnknownName", "check_suites", "controller_limits", "load_robot",
    "load_suites", "make_controller", "record_reach", "run_reach", "run_suites", "summarize",
]
__getattr__, __dir__ = lazy_names(__name__, _API)
