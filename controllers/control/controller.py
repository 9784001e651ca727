"""A controller: the resolved-rate law bound to a robot, and what the closed loop asks of one.

Every controller has ``solve(q, target, qdot_prev) -> Solution``; the closed
loop (``controllers/loop/closed_loop.py``) needs nothing else. A controller may also
offer ``solve_row``, the same step as a packed row (``controllers/law/solution.py``),
which the loop then prefers (``row_solver``): the guarded law does, skipping
the ``Solution`` record it does not need per step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from rrc.common.errors import InvalidInput
from rrc.control.collision import CollisionModel
from rrc.law.kernel_cache import announce_compile
from rrc.law.params import ControllerParams
from rrc.law.resolved_rate import (
    Constraints,
    Limits,
    law_kernel_ready,
    resolved_rate_row,
    resolved_rate_step,
)
from rrc.law.solution import Solution, pack
from rrc.law.task import Target
from rrc.models import Kinematics, Robot
from rrc.scenes.obstacles import SceneObstacle


class Controller(Protocol):
    """What the closed loop drives."""

    name: str
    robot: Robot
    limits: Limits
    params: ControllerParams
    mask: str

    def solve(self, q: np.ndarray, target: Target, qdot_prev: np.ndarray) -> Solution:
        """Return the command for joint positions ``q`` [rad] toward ``target``."""
        ...


def controller_limits(robot: Robot, params: ControllerParams) -> Limits:
    """The joint bounds a controller of ``robot`` with ``params`` enforces.

    The caps and the posture default to the robot's (its caps, its home); every
    controller, the peers included, is measured against these.

    Raises:
        InvalidInput: A cap or posture vector has the wrong length for ``robot``.
    """
    n = robot.nq
    for field_name in ("velocity_caps", "acceleration_caps", "posture"):
        value = getattr(params, field_name)
        if value is not None and value.shape != (n,):
            raise InvalidInput(field_name, f"needs {n} numbers for {robot.name} "
                                           f"(got {value.shape[0]})")
    return Limits.create(
        lower=robot.lower,
        upper=robot.upper,
        velocity=robot.velocity_caps if params.velocity_caps is None else params.velocity_caps,
        acceleration=robot.acceleration_caps if params.acceleration_caps is None
        else params.acceleration_caps,
        posture=robot.home if params.posture is None else params.posture,
    )


class ResolvedRateController:
    """The resolved-rate law bound to one robot, one task mask and one parameter set.

    Args:
        name: Controller name (for reports).
        robot: The robot.
        params: Law parameters; caps and posture default to the robot's.
        mask: Task mask name (``planar_xy``, ``position``, ``pose``).
        table: The world's table, as ``rrc.scenes.scene.build_scene`` (None: the
            robot's default), for the collision dampers.
        obstacles: The world's declared obstacles, for the same.
    """

    def __init__(self, name: str, robot: Robot, params: ControllerParams, mask: str, *,
                 table: bool | None = None, obstacles: Sequence[SceneObstacle] | None = None):
        self.name = name
        self.robot = robot
        self.params = params
        self.mask = mask
        self.kinematics = Kinematics(robot)
        self.limits = controller_limits(robot, params)
        n = robot.nq
        # The collision dampers, on a MuJoCo model of the same world as the plant's.
        self._shape = (n,)
        self.collision = None
        if params.guarded and params.collision:
            self.collision = CollisionModel(robot, params.collision_influence,
                                            params.collision_safety, params.collision_speed,
                                            table=table, obstacles=obstacles)
            self.collision.speed_limits = np.stack((self.limits.velocity,
                                                    self.limits.acceleration * params.dt))
        # One step now, so that compiling the law's kernels (first use on a machine,
        # then loaded from numba's cache) is not counted in a reach's loop time.
        # (Arrays of the same kinds as in the loop: q and qdot_prev writable.)
        home = np.array(robot.home)
        position, rotation = self.kinematics.tcp_pose(home)
        if not law_kernel_ready():
            announce_compile()
        self.solve(home, Target(position, rotation), np.zeros(n))

    def solve(self, q: np.ndarray, target: Target, qdot_prev: np.ndarray) -> Solution:
        """One step of the law (see ``resolved_rate_step``); ``q`` [rad], ``qdot_prev`` [rad/s]."""
        if type(q) is not np.ndarray or q.dtype != float:
            q = np.asarray(q, dtype=float)
        return resolved_rate_step(self.kinematics, q, target, qdot_prev, self.mask,
                                  self.limits, self.params, self._constraints(q, qdot_prev))

    def solve_row(self, q: np.ndarray, target: Target, qdot_prev: np.ndarray) -> np.ndarray:
        """``solve`` as a packed row (``controllers/law/solution.py``): the closed loop's path."""
        if type(q) is not np.ndarray or q.dtype != float:  # (the dampers and the law alike)
            q = np.asarray(q, dtype=float)
        return resolved_rate_row(self.kinematics, q, target, qdot_prev, self.mask,
                                 self.limits, self.params, self._constraints(q, qdot_prev))

    def _constraints(self, q: np.ndarray, qdot_prev: np.ndarray) -> Constraints | None:
        """The collision dampers' rows at ``q`` [rad] (None without the guard).

        Each joint's speed this step is at most its cap and ``|qdot_prev| + a_max dt``
        (the acceleration caps): the dampers skip the farther pairs that cannot close
        fast enough to need a row. Bad input is the law's to report: a wrong shape gets
        no rows here, and a non-finite ``q`` finds no pair close (its travel is NaN).
        """
        if self.collision is None or type(q) is not np.ndarray or q.shape != self._shape:
            return None
        if (type(qdot_prev) is not np.ndarray or qdot_prev.shape != self._shape
                or qdot_prev.dtype != float):
            qdot_prev = None  # each joint up to its cap
        return self.collision.constraints(q, qdot_prev)


#: A controller step that returns a packed row.
RowSolver = Callable[[np.ndarray, Target, np.ndarray], np.ndarray]


def row_solver(controller: Controller) -> RowSolver:
    """The controller's step as a packed row: its ``solve_row``, else ``pack(solve(...))``."""
    fast = getattr(controller, "solve_row", None)
    if fast is not None:
        return fast

    def solve_row(q: np.ndarray, target: Target, qdot_prev: np.ndarray) -> np.ndarray:
        return pack(controller.solve(q, target, qdot_prev))

    return solve_row
