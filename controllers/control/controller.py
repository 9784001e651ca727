"""Named controllers: the guarded law and the textbook baselines, bound to a robot.

- ``guarded`` (default): adaptive damping, singularity guard, position-limit
  braking, velocity and acceleration caps, null-space posture.
- ``pinv``: the seed's truncated pseudo-inverse, no guards (shows the spikes).
- ``dls``: constant-damping least squares, no guards.
- ``mink``, ``servo``: peer controllers (mink's QP, MoveIt Servo's law) on the
  same loop and measurements (``controllers/control/peers/``).

Every controller has ``solve(q, target, qdot_prev) -> Solution``; the closed
loop (``controllers/loop/closed_loop.py``) needs nothing else. A controller may also
offer ``solve_row``, the same step as a packed row (``controllers/law/solution.py``),
which the loop then prefers (``row_solver``): the guarded law does, skipping
the ``Solution`` record it does not need per step.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from rrc.common.errors import InvalidInput, UnknownName
from rrc.control.peers import PEER_NAMES, make_peer
from rrc.law.params import ControllerParams
from rrc.law.resolved_rate import Limits, resolved_rate_row, resolved_rate_step
from rrc.law.solution import Solution, pack
from rrc.law.task import Target
from rrc.models import Kinematics, Robot

#: The base parameters of each named controller (before user overrides).
PRESETS: dict[str, dict[str, object]] = {
    "guarded": {"policy": "adaptive", "guarded": True},
    "pinv": {"policy": "pinv", "guarded": False},
    "dls": {"policy": "dls", "guarded": False},
}

CONTROLLER_NAMES = tuple(PRESETS) + PEER_NAMES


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


class ResolvedRateController:
    """The resolved-rate law bound to one robot, one task mask and one parameter set.

    Args:
        name: Controller name (for reports).
        robot: The robot.
        params: Law parameters; caps and posture default to the robot's.
        mask: Task mask name (``planar_xy``, ``position``, ``pose``).
    """

    def __init__(self, name: str, robot: Robot, params: ControllerParams, mask: str):
        self.name = name
        self.robot = robot
        self.params = params
        self.mask = mask
        self.kinematics = Kinematics(robot)
        n = robot.nq
        for field_name in ("velocity_caps", "acceleration_caps", "posture"):
            value = getattr(params, field_name)
            if value is not None and value.shape != (n,):
                raise InvalidInput(field_name, f"needs {n} numbers for {robot.name} "
                                               f"(got {value.shape[0]})")
        self.limits = Limits.create(
            lower=robot.lower,
            upper=robot.upper,
            velocity=robot.velocity_caps if params.velocity_caps is None
            else params.velocity_caps,
            acceleration=robot.acceleration_caps if params.acceleration_caps is None
            else params.acceleration_caps,
            posture=robot.home if params.posture is None else params.posture,
        )
        # One step now, so that compiling the law's kernels (first use on a machine,
        # then loaded from numba's cache) is not counted in a reach's loop time.
        # (Arrays of the same kinds as in the loop: q and qdot_prev writable.)
        home = np.array(robot.home)
        position, rotation = self.kinematics.tcp_pose(home)
        self.solve(home, Target(position, rotation), np.zeros(n))

    def solve(self, q: np.ndarray, target: Target, qdot_prev: np.ndarray) -> Solution:
        """One step of the law (see ``resolved_rate_step``); ``q`` [rad], ``qdot_prev`` [rad/s]."""
        return resolved_rate_step(self.kinematics, q, target, qdot_prev, self.mask,
                                  self.limits, self.params)

    def solve_row(self, q: np.ndarray, target: Target, qdot_prev: np.ndarray) -> np.ndarray:
        """``solve`` as a packed row (``controllers/law/solution.py``): the closed loop's path."""
        return resolved_rate_row(self.kinematics, q, target, qdot_prev, self.mask,
                                 self.limits, self.params)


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


def make_controller(name: str, robot: Robot, mask: str, **overrides: object
                    ) -> Controller:
    """Build a named controller for ``robot``.

    Args:
        name: One of ``CONTROLLER_NAMES``.
        robot: The robot.
        mask: Task mask name.
        **overrides: ``ControllerParams`` fields to change (e.g. ``velocity_caps``);
            for a peer also its own parameters (see ``rrc.control.peers.make_peer``).

    Raises:
        UnknownName: ``name`` or an override is not known.
        InvalidInput: An override is out of range.
    """
    if name in PEER_NAMES:
        return make_peer(name, robot, mask, **overrides)
    if name not in PRESETS:
        raise UnknownName("controller", name, CONTROLLER_NAMES)
    params = ControllerParams().with_overrides(**{**PRESETS[name], **overrides})
    return ResolvedRateController(name, robot, params, mask)
