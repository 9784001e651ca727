"""The ``servo`` peer: MoveIt Servo's singularity and limit handling, reimplemented.

Faithful to MoveIt 2 Servo (``moveit_servo``, ``utils/common.cpp``:
``velocityScalingFactorForSingularity``, ``jointLimitVelocityScalingFactor``,
``jointsToHalt``; ``servo.cpp``: ``getNextJointState``, ``haltJoints``;
``moveit_core/online_signal_smoothing/src/acceleration_filter.cpp``:
``AccelerationLimitedPlugin::doSmoothing``), with its default parameters, on our
task command. One ``solve`` call:

1. Command: our desired twist ``gain * error`` on the masked rows, scaled by
   ``rrc.law.task.speed_limit_scale`` (MoveIt takes a twist from the user;
   ours comes from the target).
2. Undamped pseudo-inverse ``J+ = V S^-1 U^T`` of the masked Jacobian, no
   truncation. Only an exact zero singular value gets a zero inverse (to avoid
   NaN); it means an infinite condition number, hence a halt (step 3).
3. Singularity scale from ``k = s_max / s_min`` of the full 6-row Jacobian at the
   move group's tip link (the robot file's ``servo_tip``: ``panda_link8`` for
   MoveIt's ``panda_arm``; else the TCP frame: ``tool0`` for the UR
   ``ur_manipulator``, and any arm without a MoveIt config here), as upstream's
   ``robot_state->getJacobian(joint_model_group)``: above ``lower`` (17) the command
   slows linearly, ``1 - (k - lower) / (upper - lower)``, with ``upper`` the hard
   stop (30) when approaching and ``lower + (hard_stop - lower) * multiplier``
   (43) when leaving. At ``k >= hard_stop`` it HALTS whatever the direction —
   MoveIt's documented trap: the arm cannot back out (moveit#1616, jog_arm#46).
   Direction: probe ``dq = J6+ (0.01 u_min)``; if ``k`` at ``q + dq`` is not larger,
   ``u_min`` is flipped so it points toward rising ``k``; the command approaches
   when its component along that vector is positive, the command being the
   6-vector twist with zeros on the rows our task leaves free (a MoveIt user
   servoing a position sends zero angular velocity). (The probe is only run for
   ``lower < k < hard_stop``, the only band where its answer is used.)
4. One scale for the joint velocity caps, keeping the direction
   (``rrc.law.guards.velocity_cap``, the same rule as MoveIt's
   ``jointLimitVelocityScalingFactor``).
5. Position limits: a joint whose next position ``q + qdot dt`` lies within
   ``joint_limit_margin`` (0.1 rad) of a limit while moving toward it is to be
   halted; with ``halt_all_joints_in_cartesian_mode`` (MoveIt's default, true) the
   whole command is halted, else only those joints.
6. Smoothing (``ServoParams.smoothing``, on): MoveIt's acceleration-limited
   filter, ``online_signal_smoothing::AccelerationLimitedPlugin``, the smoothing
   stage of MoveIt's own Panda servo config (``panda_simulated_config.yaml``; the
   parameter file's default plugin is the Butterworth low-pass, which bounds no
   acceleration). It takes the point ``alpha`` of the segment from the last
   command's position to the new one closest to the new one, ``0 <= alpha <= 1``,
   whose velocity stays within ``a_max dt`` of the last command on every joint,
   i.e. the command scaled by the largest ``s = 1 - alpha`` in [0, 1] with
   ``|s qdot - qdot_prev| <= a_max dt``; when no such ``s`` exists it decelerates
   the last command toward zero, the deceleration scaled into the limits; when
   both the step and the change are below 1e-4 it repeats the last command. The
   filter's last position is the measured one here (the plant tracks its command).

Where this differs from MoveIt: the command itself is solved on the masked rows
(the task's rows), not on the 6-row Jacobian; for arms of fewer than 6 joints
(``planar2``) upstream's 6-row test is undefined (it indexes the sixth singular
value of a 6x2 Jacobian), so the masked Jacobian's ``k`` stands in: such rows of
a comparison are not MoveIt's (the benchmark marks them n/a).

Recorded: ``qdot_demanded`` is the pseudo-inverse command before any scale;
scales are (singularity, position limit: 0 when a halt fired else 1, velocity
cap, acceleration: the smoothing's ``s``, 0 when it decelerated; collision: 1);
``condition`` is the ``k`` the servo acted on (6-row, at the group tip); ``sigma``
stays the masked Jacobian's, as for every controller; no null space, no damping.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from rrc.common.errors import InvalidInput
from rrc.control.controller import controller_limits
from rrc.control.peers.step_inputs import step_inputs
from rrc.law import guards
from rrc.law.names import TASK_ROWS
from rrc.law.params import ControllerParams
from rrc.law.solution import Solution
from rrc.law.svd import CONDITION_FLOOR, JacobianSvd, jacobian_svd
from rrc.law.task import Target, speed_limit_scale, task_error
from rrc.models import Kinematics, Robot
from rrc.models.build import tcp_frame_id

_FLOAT_MAX = float(np.finfo(float).max)
#: Above this smallest singular value ``c_i / sigma_i`` cannot overflow (|c| is speed-limited).
_NO_OVERFLOW = 1e-150
_ZERO3 = np.zeros(3)
#: ``AccelerationLimitedPlugin``'s COMMAND_DIFFERENCE_THRESHOLD [rad, rad/s].
COMMAND_DIFFERENCE_THRESHOLD = 1e-4


@dataclass(frozen=True)
class ServoParams:
    """MoveIt Servo's singularity and joint-limit parameters (its defaults).

    Attributes:
        lower_singularity_threshold: Condition number above which the command
            decelerates [-].
        hard_stop_singularity_threshold: Condition number at or above which the
            command halts, whatever its direction [-].
        leaving_singularity_threshold_multiplier: Widens the deceleration band when
            moving away: ``upper = lower + (hard_stop - lower) * multiplier`` [-].
        singularity_probe_step: Length of the task-space probe along ``u_min``
            whose joint step ``J+ (step u_min)`` tells the direction ([m] on linear
            rows, [rad] on angular rows; MoveIt's ``u / 100``).
        joint_limit_margin: Distance from a position limit inside which a joint
            moving outward halts the command [rad].
        halt_all_joints_in_cartesian_mode: Halt every joint when one reaches its
            margin (MoveIt's default), else only the offending joints.
        smoothing: Apply MoveIt's acceleration-limited smoothing plugin (at the
            robot's acceleration caps) to the command.
    """

    lower_singularity_threshold: float = 17.0
    hard_stop_singularity_threshold: float = 30.0
    leaving_singularity_threshold_multiplier: float = 2.0
    singularity_probe_step: float = 0.01
    joint_limit_margin: float = 0.1
    halt_all_joints_in_cartesian_mode: bool = True
    smoothing: bool = True

    def __post_init__(self) -> None:
        for name in ("lower_singularity_threshold", "hard_stop_singularity_threshold",
                     "leaving_singularity_threshold_multiplier", "singularity_probe_step"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise InvalidInput(name, f"must be a finite number > 0 (got {value!r})")
        if not self.hard_stop_singularity_threshold > self.lower_singularity_threshold:
            raise InvalidInput("hard_stop_singularity_threshold",
                               f"must be above lower_singularity_threshold "
                               f"({self.lower_singularity_threshold})")
        margin = self.joint_limit_margin
        if not (isinstance(margin, int | float) and math.isfinite(margin) and margin >= 0):
            raise InvalidInput("joint_limit_margin", f"must be a finite number >= 0 [rad] "
                                                     f"(got {margin!r})")
        for name in ("halt_all_joints_in_cartesian_mode", "smoothing"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidInput(name, "must be true or false")

    @property
    def leaving_upper_threshold(self) -> float:
        """Upper end of the deceleration band when moving away [-] (43 by default)."""
        lower = self.lower_singularity_threshold
        return lower + (self.hard_stop_singularity_threshold - lower) * \
            self.leaving_singularity_threshold_multiplier


def servo_condition(sigma: np.ndarray) -> float:
    """MoveIt's ``s_max / s_min``, unsaturated: ``inf`` at an exact zero [-]."""
    smallest = float(sigma[-1])
    return float(sigma[0]) / smallest if smallest > 0.0 else math.inf


def singularity_scale(condition: float, approaching: bool, params: ServoParams) -> float:
    """MoveIt Servo's velocity scale for a condition number.

    Args:
        condition: ``s_max / s_min`` of the (masked) Jacobian [-].
        approaching: The command moves toward rising condition numbers.
        params: Thresholds.

    Returns:
        1 below ``lower``; ``1 - (k - lower) / (upper - lower)`` clipped to [0, 1]
        up to the hard stop (``upper`` = hard stop approaching, the leaving
        threshold otherwise); 0 at or above the hard stop, whatever the direction.
    """
    lower = params.lower_singularity_threshold
    hard_stop = params.hard_stop_singularity_threshold
    if not condition < hard_stop:  # also catches NaN: halt
        return 0.0
    if condition <= lower:
        return 1.0
    upper = hard_stop if approaching else params.leaving_upper_threshold
    return min(1.0, max(0.0, 1.0 - (condition - lower) / (upper - lower)))


def joints_to_halt(q_next: np.ndarray, qdot: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                   margin: float) -> np.ndarray:
    """MoveIt's ``jointsToHalt``: joints within ``margin`` of a limit and moving toward it.

    Args:
        q_next: (n,) next joint positions ``q + qdot dt`` [rad].
        qdot: (n,) joint velocity command [rad/s].
        lower: (n,) lower limits [rad].
        upper: (n,) upper limits [rad].
        margin: [rad].

    Returns:
        (n,) boolean mask of the joints to halt.
    """
    return ((qdot < 0.0) & (q_next < lower + margin)) | ((qdot > 0.0) & (q_next > upper - margin))


def acceleration_limited(qdot: np.ndarray, qdot_prev: np.ndarray, acceleration: np.ndarray,
                         dt: float) -> tuple[np.ndarray, float]:
    """MoveIt's ``AccelerationLimitedPlugin::doSmoothing``, in velocities.

    Args:
        qdot: (n,) new command [rad/s] (after the halts).
        qdot_prev: (n,) the last smoothed command [rad/s].
        acceleration: (n,) acceleration caps a_max [rad/s^2].
        dt: Control period [s].

    Returns:
        The smoothed command, and its scale: the largest ``s`` in [0, 1] with
        ``|s qdot_i - qdot_prev_i| <= a_max_i dt`` on every joint (1.0 when the last
        command is repeated), or 0.0 when there is none and the last command is
        decelerated toward zero at the largest rate within the caps instead.
    """
    if (math.sqrt(qdot @ qdot) * dt < COMMAND_DIFFERENCE_THRESHOLD
            and np.linalg.norm(qdot_prev - qdot) < COMMAND_DIFFERENCE_THRESHOLD):
        return qdot_prev.copy(), 1.0
    step = acceleration * dt
    low, high = qdot_prev - step, qdot_prev + step
    s_low, s_high = 0.0, 1.0
    for value, lo, hi in zip(qdot.tolist(), low.tolist(), high.tolist(), strict=True):
        if value > 0.0:
            s_low, s_high = max(s_low, lo / value), min(s_high, hi / value)
        elif value < 0.0:
            s_low, s_high = max(s_low, hi / value), min(s_high, lo / value)
        elif not lo <= 0.0 <= hi:
            s_low, s_high = 1.0, 0.0  # this joint cannot stop in one step
    if s_low <= s_high:
        return s_high * qdot, s_high
    # No point of the segment fits: decelerate (MoveIt's jointLimitAccelerationScalingFactor).
    moving = qdot_prev != 0.0
    factor = min(1.0, float(np.min(step[moving] / np.abs(qdot_prev[moving])))) \
        if moving.any() else 1.0
    return qdot_prev * (1.0 - factor), 0.0


def _guarded_pinv(sigma: np.ndarray, U_k: np.ndarray, Vt_k: np.ndarray, command: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``V S^-1 U^T command`` with exact zeros given a zero inverse and overflow saturated.

    Only for near-zero singular values, where the servo halts anyway (``k`` is
    huge): the result is recorded as ``qdot_demanded``, never commanded.
    """
    with np.errstate(over="ignore", invalid="ignore"):  # a subnormal sigma inverts to inf
        inverse = np.divide(1.0, sigma, out=np.zeros_like(sigma), where=sigma > 0.0)
        qdot = ((command @ U_k) * inverse) @ Vt_k
    qdot = np.nan_to_num(qdot, nan=0.0, posinf=_FLOAT_MAX, neginf=-_FLOAT_MAX)
    return inverse, qdot


class ServoController:
    """MoveIt Servo's law bound to one robot, one task mask and one parameter set.

    Args:
        robot: The robot.
        params: Gain, speed limits, caps and ``dt``.
        mask: Task mask name.
        servo_params: MoveIt's thresholds and margins.
    """

    def __init__(self, robot: Robot, params: ControllerParams, mask: str,
                 servo_params: ServoParams | None = None):
        if mask not in TASK_ROWS:
            raise InvalidInput("mask", f"unknown {mask!r}; allowed: {', '.join(TASK_ROWS)}")
        self.name = "servo"
        self.robot = robot
        self.params = params
        self.mask = mask
        self.servo_params = servo_params or ServoParams()
        self.limits = controller_limits(robot, params)
        self.kinematics = Kinematics(robot)
        self._rows = list(TASK_ROWS[mask])
        margin = self.servo_params.joint_limit_margin
        self._inner_lower = self.limits.lower + margin  # [rad]: inside these, no joint halts
        self._inner_upper = self.limits.upper - margin
        # MoveIt's 6-row Jacobian at the group tip (arms of 6 joints and more): the robot
        # file's servo_tip (panda_moveit_config's panda_arm ends at panda_link8), else the
        # TCP (ur_moveit_config's ur_manipulator ends at tool0, the UR files' TCP).
        tip = robot.servo_tip or robot.tcp_frame
        self.full_jacobian = robot.nq >= 6 and not robot.planar
        if self.full_jacobian:
            model = self.kinematics.model
            self._tip_model, self._tip_data = model, model.createData()
            self._tip_id = tcp_frame_id(model, tip)
            self._command6 = np.zeros(6)

    def solve(self, q: np.ndarray, target: Target, qdot_prev: np.ndarray) -> Solution:
        """One MoveIt Servo step from ``q`` [rad] toward ``target``.

        Args:
            q: (n,) joint positions [rad].
            target: TCP goal, world frame.
            qdot_prev: (n,) previous command [rad/s] (the smoothing's last command).

        Returns:
            The command [rad/s] and the step's measurements.

        Raises:
            NonFiniteInput: ``q`` or ``qdot_prev`` is not finite.
            InvalidInput: A ``pose`` task without a target orientation.
        """
        q, qdot_prev = step_inputs(q, qdot_prev, target, self.mask, self.robot.nq)
        params, sp, limits = self.params, self.servo_params, self.limits

        # 1. The command: desired twist, speed-limited.
        position, rotation, jacobian_full = self.kinematics.update(q)
        error = task_error(position, rotation, target)
        twist = params.gain * error[self._rows]
        command = twist * speed_limit_scale(twist, self.mask, params.max_linear_speed,
                                            params.max_angular_speed)

        # 2. Undamped pseudo-inverse (exact zeros aside).
        svd = jacobian_svd(jacobian_full[self._rows])
        sigma = svd.sigma
        k = sigma.shape[0]
        U_k, Vt_k = svd.U[:, :k], svd.Vt[:k]
        if sigma[-1] >= _NO_OVERFLOW:  # the common case: plain inverse, finite by construction
            inverse = 1.0 / sigma
            qdot_demanded = ((command @ U_k) * inverse) @ Vt_k
        else:
            inverse, qdot_demanded = _guarded_pinv(sigma, U_k, Vt_k, command)

        # 3. Singularity: decelerate in the band, halt at the hard stop.
        approaching = False
        if self.full_jacobian:  # MoveIt's: the 6-row Jacobian at the group tip
            self._command6[:] = 0.0
            self._command6[self._rows] = command
            condition, probe = self._tip_condition(q)
            if sp.lower_singularity_threshold < condition < sp.hard_stop_singularity_threshold:
                approaching = self._approaching_full(q, condition, probe)
        else:
            condition = servo_condition(sigma)
            if sp.lower_singularity_threshold < condition < sp.hard_stop_singularity_threshold:
                approaching = self._approaching(q, svd, inverse, condition, U_k[:, -1], command)
        s_singular = singularity_scale(condition, approaching, sp)
        qdot = qdot_demanded * s_singular if s_singular > 0.0 else np.zeros(q.shape[0])

        # 4. One direction-keeping scale for the velocity caps.
        qdot, s_velocity = guards.velocity_cap(qdot, limits.velocity)

        # 5. Position limits: halt what would move outward inside the margin.
        s_position = 1.0
        q_next = q + qdot * params.dt
        if (q_next < self._inner_lower).any() or (q_next > self._inner_upper).any():
            halt = joints_to_halt(q_next, qdot, limits.lower, limits.upper, sp.joint_limit_margin)
            if halt.any():
                s_position = 0.0
                qdot = np.zeros(q.shape[0]) if sp.halt_all_joints_in_cartesian_mode \
                    else np.where(halt, 0.0, qdot)

        # 6. MoveIt's acceleration-limited smoothing.
        s_acceleration = 1.0
        if sp.smoothing:
            qdot, s_acceleration = acceleration_limited(qdot, qdot_prev, limits.acceleration,
                                                        params.dt)

        scales = (s_singular, s_position, s_velocity, s_acceleration, 1.0)
        smallest = min(scales)
        binding = guards.GUARD_NAMES[scales.index(smallest)] if smallest < 1.0 else "none"
        position_error = error[:3]
        orientation_error = error[3:] if self.mask == "pose" else _ZERO3
        values = sigma.tolist()
        return Solution(
            qdot=qdot, qdot_demanded=qdot_demanded, qdot_null=np.zeros(q.shape[0]), leak=0.0,
            twist=twist, tcp_position=position,
            position_error=math.sqrt(position_error @ position_error),
            orientation_error=math.sqrt(orientation_error @ orientation_error),
            sigma=sigma, U=svd.U, Vt=svd.Vt[:k], manipulability=math.prod(values),
            condition=min(condition, values[0] / CONDITION_FLOOR), damping=0.0,
            scales=scales, binding=binding,
        )

    def condition_at(self, q: np.ndarray) -> float:
        """The condition number this servo acts on at ``q`` [rad]: ``inf`` at an exact zero [-].

        The 6-row Jacobian's at the group tip (``full_jacobian``), else the masked rows'.
        """
        q = np.asarray(q, dtype=float)
        if self.full_jacobian:
            return self._tip_condition(q)[0]
        _, _, jacobian = self.kinematics.update(q)
        return servo_condition(np.linalg.svd(jacobian[self._rows], compute_uv=False))

    def refuses(self, q: np.ndarray) -> bool:
        """True when MoveIt Servo halts at once from ``q`` [rad], by design: ``k >= hard stop``."""
        return not self.condition_at(q) < self.servo_params.hard_stop_singularity_threshold

    def _tip_condition(self, q: np.ndarray) -> tuple[float, tuple[np.ndarray, np.ndarray, float]]:
        """``k`` of the 6-row Jacobian at the group tip, and (U, Vt, s_min) for the probe."""
        jacobian = pin.computeFrameJacobian(self._tip_model, self._tip_data, q, self._tip_id,
                                            pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        U, sigma, Vt = np.linalg.svd(jacobian, full_matrices=False)
        return servo_condition(sigma), (U, Vt, float(sigma[-1]))

    def _approaching_full(self, q: np.ndarray, condition: float,
                          probe: tuple[np.ndarray, np.ndarray, float]) -> bool:
        """MoveIt's direction test on the 6-row tip Jacobian (``_approaching``'s rule)."""
        U, Vt, smallest = probe
        u_min = U[:, -1]
        dq = self.servo_params.singularity_probe_step / smallest * Vt[-1]
        probed, _ = self._tip_condition(q + dq)
        toward = u_min if probed > condition else -u_min
        return float(toward @ self._command6) > 0.0

    def _approaching(self, q: np.ndarray, svd: JacobianSvd, inverse: np.ndarray,
                     condition: float, u_min: np.ndarray, command: np.ndarray) -> bool:
        """MoveIt's direction test: does ``command`` move toward rising ``k``?

        Steps ``q`` by ``J+ (probe u_min)`` (``= probe v_min / s_min``), recomputes
        ``k``; ``u_min`` is flipped unless ``k`` grew, then the sign of its
        component in the command decides.
        """
        dq = self.servo_params.singularity_probe_step * inverse[-1] * svd.Vt[inverse.shape[0] - 1]
        _, _, jacobian = self.kinematics.update(q + dq)
        probed = lapack.dgesdd(jacobian[self._rows], compute_uv=0)[1]
        toward = u_min if servo_condition(probed) > condition else -u_min
        return float(toward @ command) > 0.0
