"""The ``pink`` peer: differential IK as a QP, ``pink.solve_ik``, on our Pinocchio model.

pink (stephane-caron/pink, PyPI ``pin-pink``) builds the same kind of QP as
mink, on Pinocchio instead of MuJoCo. One ``solve`` call:

1. Update pink's ``Configuration`` to ``q`` on the robot's own Pinocchio model
   (``Robot.pinocchio_model``: the joints, limits and TCP frame the law uses).
2. A ``FrameTask`` on the TCP frame toward the target, costs matching the task
   mask; a ``PostureTask`` toward the posture reference (home).
3. ``pink.solve_ik`` with ``ConfigurationLimit`` (pink's default gain 0.5) and
   ``VelocityLimit`` at our caps, solver daqp, ``dt = params.dt``; with
   ``PinkParams.acceleration_limit`` also pink's ``AccelerationLimit`` at our
   acceleration caps, told the previous command each step
   (``set_last_integration(qdot_prev, dt)``): the bound a user of pink on an arm
   with acceleration limits adds (it also brakes toward the configuration
   limits, Flacco 2015, as pink documents). Without it the QP starts every reach
   at full speed from rest.

The numbers map onto ours exactly as for the ``mink`` peer
(``mink_controller.py``): task gain ``params.gain * params.dt * s``
per step with ``s`` our task-space speed-limit scale, position cost 1 [1/m],
orientation cost 1 [1/rad] for ``pose`` (0 otherwise, the target rotation then
being the TCP's own, so the error is the pure translation), ``planar_xy`` costs
``[1, 1, 0]`` on the TCP's own axes; posture cost ``PinkParams.posture_cost``
[1/rad], gain ``params.null_gain * dt``; Tikhonov damping ``qp_damping``.

The measured state can lie a little outside a joint limit (MuJoCo's servo
overshoots by ~1e-4 rad): pink's ``safety_break`` would then raise; it is off,
and its per-step warning silenced, so the configuration limit pushes the joint
back as pink would on its own integration. An infeasible QP
(``pink.exceptions.NoSolutionFound``) commands zero, as for mink.

What the ``Solution`` holds is the ``mink`` peer's: measurements from the
``pinv`` reference on the masked rows, every scale 1.0, ``binding = "none"``,
``qdot_null = 0``, ``damping = sqrt(qp_damping + posture_cost^2)``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import pink
import pinocchio as pin
from pink.exceptions import NoSolutionFound
from pink.limits import AccelerationLimit, ConfigurationLimit, VelocityLimit
from pink.tasks import FrameTask, PostureTask

from rrc.common.errors import InvalidInput, UnknownName
from rrc.control.controller import ResolvedRateController, controller_limits
from rrc.control.peers.step_inputs import step_inputs
from rrc.law.params import ControllerParams
from rrc.law.solution import Solution
from rrc.law.task import Target, speed_limit_scale
from rrc.models import Robot
from rrc.models.build import tcp_frame_id

#: QP solvers pink may use here (the installed, dependency-declared one).
SOLVERS = ("daqp",)


@dataclass(frozen=True)
class PinkParams:
    """The numbers the pink peer adds to ``ControllerParams``.

    Attributes:
        posture_cost: ``PostureTask`` cost [1/rad] (the frame task's is 1 [1/m]);
            0 removes the posture task.
        qp_damping: ``solve_ik``'s Tikhonov damping [m^2/rad^2] on every joint.
        configuration_limit_gain: ``ConfigurationLimit`` gain in (0, 1] (pink's
            default 0.5): the fraction of the distance to a limit one step may cover.
        solver: QP solver name, one of ``SOLVERS``.
        acceleration_limit: Add pink's ``AccelerationLimit`` at the acceleration caps
            [rad/s^2] (off by default, as in pink's own arm examples).
    """

    posture_cost: float = 1e-3
    qp_damping: float = 1e-6
    configuration_limit_gain: float = 0.5
    solver: str = "daqp"
    acceleration_limit: bool = False

    def __post_init__(self) -> None:
        if not (isinstance(self.posture_cost, int | float) and math.isfinite(self.posture_cost)
                and self.posture_cost >= 0):
            raise InvalidInput("posture_cost", f"must be a finite number >= 0 "
                                               f"(got {self.posture_cost!r})")
        for name in ("qp_damping", "configuration_limit_gain"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise InvalidInput(name, f"must be a finite number > 0 (got {value!r})")
        if self.configuration_limit_gain > 1.0:
            raise InvalidInput("configuration_limit_gain",
                               f"must be in (0, 1] (got {self.configuration_limit_gain!r})")
        if self.solver not in SOLVERS:
            raise UnknownName("solver", self.solver, SOLVERS)
        if not isinstance(self.acceleration_limit, bool):
            raise InvalidInput("acceleration_limit",
                               f"must be true or false (got {self.acceleration_limit!r})")


class PinkController:
    """``pink.solve_ik`` bound to one robot, one task mask and one parameter set.

    Args:
        robot: The robot.
        params: Gain, speed limits, caps, posture and ``dt``.
        mask: Task mask name (``planar_xy`` needs a planar robot).
        pink_params: pink's own numbers.

    Raises:
        InvalidInput: ``gain * dt > 1``, a cap vector of the wrong length, or
            ``planar_xy`` on a spatial robot.
    """

    def __init__(self, robot: Robot, params: ControllerParams, mask: str,
                 pink_params: PinkParams | None = None):
        self.name = "pink"
        self.robot = robot
        self.params = params
        self.mask = mask
        self.pink_params = pink_params or PinkParams()
        self._alpha = params.gain * params.dt
        if self._alpha > 1.0:
            raise InvalidInput("gain", f"gain * dt must be <= 1 for pink's per-step task gain "
                                       f"(got {params.gain} * {params.dt} = {self._alpha})")
        if mask == "planar_xy" and not robot.planar:
            raise InvalidInput("mask", f"planar_xy weights the TCP's own x, y axes; "
                                       f"{robot.name} is not planar")
        self.limits = controller_limits(robot, params)
        self._reference = ResolvedRateController(
            "pinv", robot, params.with_overrides(policy="pinv", guarded=False), mask)

        model = robot.pinocchio_model()
        # pink names frames by name alone; where a URDF fixed joint and its link share the
        # TCP's name (z1's gripperStator), a frame of its own at the one the law uses.
        tcp = _unique_tcp_frame(model, robot.tcp_frame)
        self.model = model
        self.configuration = pink.Configuration(model, model.createData(), np.array(robot.home))
        self._lower, self._upper = model.lowerPositionLimit, model.upperPositionLimit
        pp = self.pink_params
        if mask == "planar_xy":
            position_cost, orientation_cost = [1.0, 1.0, 0.0], 0.0
        elif mask == "position":
            position_cost, orientation_cost = 1.0, 0.0
        else:
            position_cost, orientation_cost = 1.0, 1.0
        self.frame_task = FrameTask(tcp, position_cost=position_cost,
                                    orientation_cost=orientation_cost, gain=self._alpha)
        self.tasks: list = [self.frame_task]
        if pp.posture_cost > 0:
            self.posture_task = PostureTask(cost=pp.posture_cost,
                                            gain=min(1.0, params.null_gain * params.dt))
            self.posture_task.set_target(np.array(self.limits.posture))
            self.tasks.append(self.posture_task)
        self.pink_limits = [ConfigurationLimit(model, pp.configuration_limit_gain),
                            VelocityLimit(model, np.array(self.limits.velocity))]
        self._acceleration_limit = None
        if pp.acceleration_limit:
            self._acceleration_limit = AccelerationLimit(model,
                                                         np.array(self.limits.acceleration))
            self.pink_limits.append(self._acceleration_limit)
        self._damping = math.sqrt(pp.qp_damping + pp.posture_cost**2)
        self._frame_id = model.getFrameId(tcp)
        self._ones = (1.0, 1.0, 1.0, 1.0, 1.0)

    def solve(self, q: np.ndarray, target: Target, qdot_prev: np.ndarray) -> Solution:
        """One ``pink.solve_ik`` step from ``q`` [rad] toward ``target``.

        Args:
            q: (n,) joint positions [rad].
            target: TCP goal, world frame.
            qdot_prev: (n,) previous command [rad/s]: the acceleration limit's
                reference when ``PinkParams.acceleration_limit`` (else checked only).

        Returns:
            pink's joint velocity [rad/s] and the step's measurements.

        Raises:
            NonFiniteInput: ``q`` or ``qdot_prev`` is not finite.
            InvalidInput: A ``pose`` task without a target orientation.
        """
        q, qdot_prev = step_inputs(q, qdot_prev, target, self.mask, self.robot.nq)
        reference = self._reference.solve(q, target, qdot_prev)
        params = self.params
        scale = speed_limit_scale(reference.twist, self.mask, params.max_linear_speed,
                                  params.max_angular_speed)

        configuration = self.configuration
        configuration.update(q)
        if self.mask == "pose":
            rotation = np.asarray(target.rotation)
        else:  # keep the TCP's orientation: the log is the pure translation
            rotation = configuration.data.oMf[self._frame_id].rotation
        self.frame_task.set_target(pin.SE3(np.array(rotation), np.array(target.position)))
        self.frame_task.gain = self._alpha * scale

        if self._acceleration_limit is not None:
            self._acceleration_limit.set_last_integration(qdot_prev, params.dt)
        outside = bool(np.any(q < self._lower) or np.any(q > self._upper))
        pp = self.pink_params
        try:
            if outside:  # pink would log a warning every step
                logging.disable(logging.WARNING)
            qdot = pink.solve_ik(configuration, self.tasks, params.dt, solver=pp.solver,
                                 damping=pp.qp_damping, limits=self.pink_limits,
                                 safety_break=False)
            if not np.all(np.isfinite(qdot)):
                qdot = np.zeros_like(q)
        except NoSolutionFound:  # contradictory constraints: halt
            qdot = np.zeros_like(q)
        finally:
            if outside:
                logging.disable(logging.NOTSET)

        return reference._replace(qdot=np.asarray(qdot, dtype=float),
                                  qdot_demanded=reference.qdot, qdot_null=np.zeros_like(q),
                                  leak=0.0, damping=self._damping, scales=self._ones,
                                  binding="none")


#: The TCP frame pink's tasks name where the robot's own TCP name is ambiguous.
UNIQUE_TCP_FRAME = "rrc_tcp"


def _unique_tcp_frame(model: pin.Model, name: str) -> str:
    """``name``, or a new frame ``UNIQUE_TCP_FRAME`` (added to ``model``) at the same place.

    The place is the frame the law and the plant use (``rrc.models.build.tcp_frame_id``):
    with several frames named ``name``, Pinocchio's name lookup (pink's) cannot choose.
    """
    matches = sum(frame.name == name for frame in model.frames)
    if matches <= 1:
        return name
    frame = model.frames[tcp_frame_id(model, name)]
    model.addFrame(pin.Frame(UNIQUE_TCP_FRAME, frame.parentJoint, frame.parentFrame,
                             frame.placement, pin.FrameType.OP_FRAME))
    return UNIQUE_TCP_FRAME
