"""The ``mink`` peer: differential IK as a QP, ``mink.solve_ik``, on the scene's MuJoCo model.

One ``solve`` call:

1. Set mink's ``Configuration`` to ``q`` (our joint order mapped to the model's
   qpos addresses) and run its forward kinematics.
2. A ``FrameTask`` on the TCP site ``tcp`` (``frame_type="site"``) toward the
   target, costs matching the task mask; a ``PostureTask`` toward the posture
   reference (home) at a small cost.
3. ``mink.solve_ik`` with ``ConfigurationLimit`` and ``VelocityLimit`` (our caps),
   solver daqp, ``dt = params.dt``; its tangent velocity, mapped back to our joint
   order, is the command.

How the numbers map onto ours (``ControllerParams``):

- Gain. mink's task gain ``alpha`` in [0, 1] is the fraction of the task error
  removed in one step (``J dq = -alpha e``); our law removes ``gain [1/s] * dt``
  per step. So ``FrameTask.gain = params.gain * params.dt * s`` each step, where
  ``s`` is ``rrc.law.task.speed_limit_scale`` of our desired twist
  ``gain * error``: with it the per-step demand is exactly our speed-limited
  twist times ``dt`` (mink has no task-space speed limit of its own). Setting the
  gain rather than moving the target keeps mink's own error convention intact.
- Costs. Task error is mink's body twist ``log(T_tcp^-1 T_target)`` (rows in the
  TCP's own axes). ``position``: position cost 1 [1/m], orientation cost 0, and the
  target's rotation is the TCP's current rotation, so the translation part of
  the log is exactly the position error (no screw coupling). ``pose``: costs 1
  [1/m] and 1 [1/rad]; mink then follows the SE(3) geodesic, its convention, not
  our decoupled error. ``planar_xy``: position cost ``[1, 1, 0]`` — the TCP's own
  x and y — which is the world x-y plane only because a planar arm's TCP z axis
  is world z; the mask is refused for a spatial arm.
- Posture: ``PostureTask`` cost ``MinkParams.posture_cost`` [1/rad], gain
  ``params.null_gain * dt`` (our null-space posture gain per step). It is not a
  null-space projection: in the Hessian it also acts as Tikhonov damping, and it
  biases the task by about ``posture_cost^2 (null_gain / gain) |q - home| / sigma``
  [m] at rest: 1.6e-5 m (planar2), 1.7e-5 m (ur5), 6.9e-5 m (panda) at the demo
  targets with cost 1e-2, a hundredth of that at the default 1e-3, well inside the
  loop's 1 mm tolerance. The default is 1e-3 (issue 13): mink's own arm examples
  span 1e-4 (``arm_aloha``) to 1e-2 (``arm_panda``, ``arm_iiwa``), and ``arm_ur5e``
  has no posture task (its 1e-3 is ``solve_ik``'s damping). The random-reach
  benchmark reports the sweep {0, 1e-3, 1e-2} (``rrc.bench.random_bench.CONFIGS``,
  ``docs/benchmarks.md``): at cost 0 / 1e-3 / 1e-2 mink reached 153 / 155 / 129 of
  180 Panda reaches, 144 / 128 / 102 of 180 UR5 ones and 81 / 81 / 77 of 100 planar2
  ones (2026-12-16): 1e-2 is the worst everywhere, 1e-3 the best on Panda and 0 on
  UR5, whose joints span +-2 pi (the pull toward home unwinds whole turns).
- Damping: ``MinkParams.qp_damping`` [m^2/rad^2] (``solve_ik``'s ``damping``),
  1e-6, i.e. lambda = 1e-3 [m/rad] in singular-value units. ``Solution.damping``
  reports ``sqrt(qp_damping + posture_cost^2)``: the whole regularization the
  QP's Hessian carries (1.4e-3 with the defaults), comparable with ``dls``'s lambda.

What the ``Solution`` holds: the singular values, vectors, condition number,
manipulability, twist and errors come from Pinocchio on the masked rows, as for
every controller (the ``pinv`` baseline computes them: ``qdot_demanded`` is what
the truncated pseudo-inverse would command, the reference mink has none of its
own). mink's limits are QP constraints, not scale factors: every recorded scale
is 1.0 and ``binding`` is ``"none"``; compare ``|qdot| / cap`` to see them act.
``qdot_null`` is zero: mink's posture term is not separated from the task.

When the QP is infeasible (``mink.NoSolutionFound``, e.g. ``q`` far outside a
joint limit so that the configuration and velocity limits contradict), the
command is zero: a halt, visible as ``qdot == 0`` with a nonzero ``qdot_demanded``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from rrc.common.errors import InvalidInput, UnknownName
from rrc.control.controller import ResolvedRateController, controller_limits
from rrc.control.peers.step_inputs import step_inputs
from rrc.law.params import ControllerParams
from rrc.law.solution import Solution
from rrc.law.task import Target, speed_limit_scale
from rrc.models import Robot
from rrc.scenes.scene import PREFIX, TCP_SITE, compile_scene

#: QP solvers mink may use here (the installed, dependency-declared one).
SOLVERS = ("daqp",)


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise InvalidInput(name, f"must be a finite number > 0 (got {value!r})")


@dataclass(frozen=True)
class MinkParams:
    """The numbers the mink peer adds to ``ControllerParams``.

    Attributes:
        posture_cost: ``PostureTask`` cost [1/rad] (the frame task's is 1 [1/m]);
            0 disables the posture task's pull (``qp_damping`` keeps the QP convex).
        qp_damping: ``solve_ik`` Levenberg-Marquardt damping [m^2/rad^2] on every
            joint; lambda = sqrt(qp_damping) [m/rad].
        configuration_limit_gain: ``ConfigurationLimit`` gain in (0, 1]: the
            fraction of the distance to a limit one step may cover [-].
        solver: QP solver name, one of ``SOLVERS``.
    """

    posture_cost: float = 1e-3
    qp_damping: float = 1e-6
    configuration_limit_gain: float = 0.95
    solver: str = "daqp"

    def __post_init__(self) -> None:
        if not (isinstance(self.posture_cost, int | float) and math.isfinite(self.posture_cost)
                and self.posture_cost >= 0):
            raise InvalidInput("posture_cost", f"must be a finite number >= 0 "
                                               f"(got {self.posture_cost!r})")
        _positive("qp_damping", self.qp_damping)
        _positive("configuration_limit_gain", self.configuration_limit_gain)
        if self.configuration_limit_gain > 1.0:
            raise InvalidInput("configuration_limit_gain",
                               f"must be in (0, 1] (got {self.configuration_limit_gain!r})")
        if self.solver not in SOLVERS:
            raise UnknownName("solver", self.solver, SOLVERS)


class MinkController:
    """``mink.solve_ik`` bound to one robot, one task mask and one parameter set.

    Args:
        robot: The robot.
        params: Gain, speed limits, caps, posture and ``dt`` (see the module docstring
            for how each maps onto mink).
        mask: Task mask name (``planar_xy`` needs a planar robot).
        mink_params: mink's own numbers.

    Raises:
        InvalidInput: ``gain * dt > 1`` (mink's gain is a per-step fraction), a
            cap vector of the wrong length, or ``planar_xy`` on a spatial robot.
    """

    def __init__(self, robot: Robot, params: ControllerParams, mask: str,
                 mink_params: MinkParams | None = None):
        self.name = "mink"
        self.robot = robot
        self.params = params
        self.mask = mask
        self.mink_params = mink_params or MinkParams()
        self._alpha = params.gain * params.dt  # fraction of the error removed per step
        if self._alpha > 1.0:
            raise InvalidInput("gain", f"gain * dt must be <= 1 for mink's per-step task gain "
                                       f"(got {params.gain} * {params.dt} = {self._alpha})")
        if mask == "planar_xy" and not robot.planar:
            raise InvalidInput("mask", f"planar_xy weights the TCP's own x, y axes; "
                                       f"{robot.name} is not planar")
        self.limits = controller_limits(robot, params)
        # The pinv baseline measures the step like every other controller does.
        self._reference = ResolvedRateController(
            "pinv", robot, params.with_overrides(policy="pinv", guarded=False), mask)

        model = compile_scene(robot)
        self.model = model
        self.configuration = mink.Configuration(model)
        joints = [model.joint(PREFIX + name).id for name in robot.joint_names]
        self._qpos_index = np.array(model.jnt_qposadr[joints])
        self._dof_index = np.array(model.jnt_dofadr[joints])
        self._qpos = model.qpos0.copy()  # the full model configuration, ours written in
        self._site_id = model.site(TCP_SITE).id

        mp = self.mink_params
        if mask == "planar_xy":
            position_cost, orientation_cost = [1.0, 1.0, 0.0], 0.0
        elif mask == "position":
            position_cost, orientation_cost = 1.0, 0.0
        else:
            position_cost, orientation_cost = 1.0, 1.0
        self.frame_task = mink.FrameTask(TCP_SITE, "site", position_cost=position_cost,
                                         orientation_cost=orientation_cost, gain=self._alpha)
        self.posture_task = mink.PostureTask(model, cost=mp.posture_cost,
                                             gain=min(1.0, params.null_gain * params.dt))
        posture = model.qpos0.copy()
        posture[self._qpos_index] = self.limits.posture
        self.posture_task.set_target(posture)
        self.tasks = [self.frame_task, self.posture_task]
        caps = {PREFIX + name: float(cap)
                for name, cap in zip(robot.joint_names, self.limits.velocity, strict=True)}
        self.mink_limits = [
            mink.ConfigurationLimit(model, gain=mp.configuration_limit_gain),
            mink.VelocityLimit(model, caps),
        ]
        self._damping = math.sqrt(mp.qp_damping + mp.posture_cost**2)
        self._quat = np.zeros(4)
        self._wxyz_xyz = np.zeros(7)
        self._ones = (1.0, 1.0, 1.0, 1.0, 1.0)

    def solve(self, q: np.ndarray, target: Target, qdot_prev: np.ndarray) -> Solution:
        """One ``mink.solve_ik`` step from ``q`` [rad] toward ``target``.

        Args:
            q: (n,) joint positions [rad].
            target: TCP goal, world frame.
            qdot_prev: (n,) previous command [rad/s] (checked, not used: mink
                enforces no acceleration limit).

        Returns:
            mink's joint velocity [rad/s] and the step's measurements.

        Raises:
            NonFiniteInput: ``q`` or ``qdot_prev`` is not finite.
            InvalidInput: A ``pose`` task without a target orientation.
        """
        q, qdot_prev = step_inputs(q, qdot_prev, target, self.mask, self.robot.nq)
        reference = self._reference.solve(q, target, qdot_prev)
        params = self.params
        scale = speed_limit_scale(reference.twist, self.mask, params.max_linear_speed,
                                  params.max_angular_speed)

        # mink's view of the same q: forward kinematics on the MuJoCo model.
        configuration = self.configuration
        self._qpos[self._qpos_index] = q
        configuration.update(self._qpos)
        data = configuration.data
        wxyz_xyz = self._wxyz_xyz
        rotation = target.rotation if self.mask == "pose" else None
        if rotation is None:  # keep the TCP's orientation: the log is the pure translation
            mujoco.mju_mat2Quat(self._quat, data.site_xmat[self._site_id])
        else:
            mujoco.mju_mat2Quat(self._quat, np.ascontiguousarray(rotation).reshape(9))
        wxyz_xyz[:4] = self._quat
        wxyz_xyz[4:] = target.position
        self.frame_task.set_target(mink.SE3(wxyz_xyz=wxyz_xyz))
        self.frame_task.gain = self._alpha * scale

        try:
            velocity = mink.solve_ik(configuration, self.tasks, params.dt,
                                     self.mink_params.solver, damping=self.mink_params.qp_damping,
                                     limits=self.mink_limits)
            qdot = velocity[self._dof_index]
            if not np.all(np.isfinite(qdot)):
                qdot = np.zeros_like(q)
        except mink.NoSolutionFound:  # contradictory constraints: halt
            qdot = np.zeros_like(q)

        return reference._replace(qdot=qdot, qdot_demanded=reference.qdot,
                                  qdot_null=np.zeros_like(q), leak=0.0,
                                  damping=self._damping, scales=self._ones, binding="none")
