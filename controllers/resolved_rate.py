"""The resolved-rate control law, top to bottom.

One step, from the joint positions ``q`` and a TCP target to a joint velocity
command:

1. Kinematics (Pinocchio): TCP pose and the 6 x n Jacobian, world-aligned.
2. Task: error -> desired twist (gain [1/s]); keep the masked rows.
3. SVD of the masked Jacobian, ``J = U diag(sigma) V^T``, every step.
4. Inverse policy: gains ``g_i`` so that ``q_dot = V diag(g) U^T x_dot``; the
   task-space speed limits apply to the twist this command produces.
5. Null space: posture and joint-limit avoidance moved through ``V_null V_null^T``.
6. Guards (when ``params.guarded``): singularity, velocity caps, position limits,
   acceleration caps, in that order (``controllers/guards.py``).

Every intermediate the user may want to inspect comes back in a ``Solution``.
The guarantee: with ``params.guarded``, for any finite ``q`` and target, every
``|solution.qdot[i]| <= velocity_caps[i]``.

The step runs at 500 Hz and up, so it avoids work it does not need (no
orientation error for a position task, no limit terms far from the limits, no
dJ/dt far from singularities); every shortcut is exact, not an approximation.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np
import pinocchio as pin

from controllers import guards
from controllers.inverse_policies import POLICIES
from controllers.null_space import limit_avoidance_velocity, project_null
from controllers.params import ControllerParams
from controllers.svd import CONDITION_FLOOR, JacobianSvd, jacobian_svd, rank
from controllers.task import TASK_SLICES, Target, speed_limit_scale
from models.exceptions import InvalidInput, NonFiniteInput


class KinematicsLike(Protocol):
    """What the law needs from a kinematics backend (``models.Kinematics``)."""

    def update(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return TCP position [m], rotation, and the (6, n) world-aligned Jacobian."""
        ...

    def jacobian_time_variation(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Return dJ/dt (6, n) along ``qdot``."""
        ...


class Limits(NamedTuple):
    """Per-joint bounds the guards enforce (build with ``Limits.create``).

    Attributes:
        lower: Position lower limits [rad].
        upper: Position upper limits [rad].
        velocity: Velocity caps [rad/s].
        acceleration: Acceleration caps [rad/s^2].
        posture: Null-space posture reference [rad].
        brake_distance: ``cap^2 / (2 a_max)`` [rad]: closer to a limit than this,
            braking may bind.
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    posture: np.ndarray
    brake_distance: np.ndarray

    @staticmethod
    def create(lower: np.ndarray, upper: np.ndarray, velocity: np.ndarray,
               acceleration: np.ndarray, posture: np.ndarray) -> Limits:
        """Bundle the bounds and derive the braking distances."""
        arrays = [np.array(a, dtype=float) for a in (lower, upper, velocity, acceleration,
                                                     posture)]
        return Limits(*arrays, arrays[2] ** 2 / (2.0 * arrays[3]))


class Solution(NamedTuple):
    """Everything one step of the law computed.

    Attributes:
        qdot: Final joint velocity command [rad/s].
        qdot_demanded: The command before any guard [rad/s] (task + null space).
        qdot_null: Null-space part of the command [rad/s].
        leak: Task-space motion of the null-space part, ``|J q_dot_null|``.
        twist: Desired masked twist, gain * error ([m/s], [rad/s]), before limits.
        tcp_position: TCP position [m], world frame.
        position_error: TCP position error norm [m].
        orientation_error: TCP orientation error angle [rad] (0 when not controlled).
        sigma: Singular values of the masked Jacobian, descending.
        U: Left singular vectors (columns), task space.
        Vt: Right singular vectors (rows), joint space.
        manipulability: Product of the singular values.
        condition: sigma_max / sigma_min (saturated, see ``controllers.svd``).
        damping: Largest damping factor the inverse policy applied.
        scales: Scale factor of each guard, in ``guards.GUARD_NAMES`` order.
        binding: Name of the guard with the smallest scale below 1, or ``"none"``.
    """

    qdot: np.ndarray
    qdot_demanded: np.ndarray
    qdot_null: np.ndarray
    leak: float
    twist: np.ndarray
    tcp_position: np.ndarray
    position_error: float
    orientation_error: float
    sigma: np.ndarray
    U: np.ndarray
    Vt: np.ndarray
    manipulability: float
    condition: float
    damping: float
    scales: tuple[float, float, float, float]
    binding: str


def resolved_rate_step(kinematics: KinematicsLike, q: np.ndarray, target: Target,
                       qdot_prev: np.ndarray, mask: str, limits: Limits,
                       params: ControllerParams) -> Solution:
    """One step of the resolved-rate law.

    Args:
        kinematics: Pinocchio kinematics of the robot.
        q: (n,) joint positions [rad].
        target: TCP goal.
        qdot_prev: (n,) previous command [rad/s] (for the acceleration caps).
        mask: Task mask name, a key of ``controllers.task.TASK_ROWS``.
        limits: Joint bounds.
        params: Gains, thresholds and policy.

    Returns:
        The command and every intermediate, as a ``Solution``.
    """
    _check_finite(q, "q")
    _check_finite(qdot_prev, "qdot_prev")
    rows = TASK_SLICES.get(mask)
    if rows is None:
        raise InvalidInput("mask", f"unknown {mask!r}; allowed: {', '.join(TASK_SLICES)}")

    # 1-2. Kinematics and the task: error -> desired twist, masked rows only.
    position, rotation, jacobian_full = kinematics.update(q)
    position_error = target.position - position
    if rows.stop > 3:  # the orientation is controlled
        if target.rotation is None:
            raise InvalidInput("target", f"the {mask!r} task needs an orientation (rpy)")
        rotation_error = pin.log3(target.rotation @ rotation.T)
        error = np.concatenate((position_error, rotation_error))
    else:
        rotation_error = None
        error = position_error[rows]
    twist = params.gain * error
    jacobian = jacobian_full[rows]

    # 3. SVD every step, on the masked Jacobian.
    svd = jacobian_svd(jacobian)
    sigma = svd.sigma
    k = sigma.shape[0]
    U_k = svd.U[:, :k]
    Vt_k = svd.Vt[:k]

    # 4. Inverse policy; the speed limits scale what the command will produce.
    gains, damping = POLICIES[params.policy](sigma, params)
    transmission = sigma * gains  # produced / demanded task speed, per direction
    coefficients = twist @ U_k  # task speed demanded along each singular direction
    demanded = coefficients * _speed_scale(U_k, transmission * coefficients, mask, params)
    qdot_task = (gains * demanded) @ Vt_k

    if not params.guarded:  # textbook law: q_dot = J+ x_dot, nothing else.
        zero = np.zeros_like(q)
        return _solution(qdot_task, qdot_task, zero, 0.0, twist, position, position_error,
                         rotation_error, sigma, svd, damping, _NO_SCALES)

    # 5. Null space: posture and limit avoidance, invisible to the task.
    z = params.null_gain * (limits.posture - q)
    to_lower = q - limits.lower
    to_upper = limits.upper - q
    clearance = float(np.minimum(to_lower, to_upper).min())  # [rad] to the nearest limit
    if clearance < params.limit_margin:
        z += limit_avoidance_velocity(q, limits.lower, limits.upper, params.limit_margin,
                                      params.limit_gain)
    qdot_null = project_null(svd.Vt, rank(sigma, params.pinv_eps), z)
    leak_vector = jacobian @ qdot_null
    leak = math.sqrt(leak_vector @ leak_vector)
    qdot_demanded = qdot_task + qdot_null

    # 6a. Singularity guard: slow the thin directions, approaching ones to a stop.
    singularity_scale = 1.0
    if sigma[-1] < params.sigma_guard:
        jacobian_rate = kinematics.jacobian_time_variation(q, qdot_demanded)[rows]
        sigma_rate = np.einsum("ij,ij->j", U_k, jacobian_rate @ Vt_k.T)
        speed = params.singular_speed or float(limits.velocity.min())
        caps = guards.singularity_caps(sigma, gains, sigma_rate, params.sigma_guard, speed)
        limited, singularity_scale = guards.cap_coefficients(coefficients, caps, demanded)
        # The speed limits apply again to what the capped command produces.
        limited = limited * _speed_scale(U_k, transmission * limited, mask, params)
        qdot = (gains * limited) @ Vt_k + qdot_null
    else:
        qdot = qdot_demanded

    # 6b. One direction-keeping scale for the velocity caps.
    qdot, velocity_scale = guards.velocity_cap(qdot, limits.velocity)
    # 6c. Position-limit braking, only where a limit is within braking distance.
    position_scale = 1.0
    if clearance < float(limits.brake_distance.max()):
        qdot, position_scale = guards.position_limit_brake(qdot, q, limits.lower, limits.upper,
                                                           limits.acceleration)
    # 6d. Acceleration: move from the previous command by at most a_max dt.
    prev = np.minimum(np.maximum(qdot_prev, -limits.velocity), limits.velocity)
    qdot, acceleration_scale = guards.acceleration_limit(qdot, prev, limits.acceleration,
                                                         params.dt)
    # Both ends of that segment lie inside the caps; clip the last rounding ulp.
    qdot = np.minimum(np.maximum(qdot, -limits.velocity), limits.velocity)

    scales = (singularity_scale, position_scale, velocity_scale, acceleration_scale)
    return _solution(qdot, qdot_demanded, qdot_null, leak, twist, position, position_error,
                     rotation_error, sigma, svd, damping, scales)


_NO_SCALES = (1.0, 1.0, 1.0, 1.0)


def _check_finite(values: np.ndarray, name: str) -> None:
    # A sum is finite when every entry is (barring overflow, checked exactly then).
    if not math.isfinite(values.sum()) and not np.all(np.isfinite(values)):
        raise NonFiniteInput(name)


def _speed_scale(U_k: np.ndarray, produced: np.ndarray, mask: str, params: ControllerParams
                 ) -> float:
    """Speed-limit scale of the twist ``U_k @ produced`` (see ``speed_limit_scale``)."""
    if U_k.shape[0] <= 3:  # linear rows only; U_k has orthonormal columns: |U_k p| = |p|
        speed = math.sqrt(produced @ produced)
        return 1.0 if speed <= params.max_linear_speed else params.max_linear_speed / speed
    return speed_limit_scale(U_k @ produced, mask, params.max_linear_speed,
                             params.max_angular_speed)


def _solution(qdot: np.ndarray, qdot_demanded: np.ndarray, qdot_null: np.ndarray, leak: float,
              twist: np.ndarray, position: np.ndarray, position_error: np.ndarray,
              rotation_error: np.ndarray | None, sigma: np.ndarray, svd: JacobianSvd,
              damping: float, scales: tuple[float, float, float, float]) -> Solution:
    values = sigma.tolist()
    smallest = min(scales)
    binding = guards.GUARD_NAMES[scales.index(smallest)] if smallest < 1.0 else "none"
    return Solution(
        qdot=qdot, qdot_demanded=qdot_demanded, qdot_null=qdot_null, leak=leak, twist=twist,
        tcp_position=position,
        position_error=math.sqrt(position_error @ position_error),
        orientation_error=0.0 if rotation_error is None
        else math.sqrt(rotation_error @ rotation_error),
        sigma=sigma, U=svd.U, Vt=svd.Vt,
        manipulability=math.prod(values),
        condition=values[0] / max(values[-1], CONDITION_FLOOR),
        damping=damping, scales=scales, binding=binding,
    )
