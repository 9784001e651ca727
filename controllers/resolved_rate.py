"""The resolved-rate control law, top to bottom.

One step, from the joint positions ``q`` and a TCP target to a joint velocity
command:

1. Kinematics (Pinocchio): TCP pose and the 6 x n Jacobian, world-aligned.
2. Task: error -> desired twist (gain [1/s]); keep the masked rows.
3. SVD of the masked Jacobian, ``J = U diag(sigma) V^T``, every step.
4. Inverse policy: gains ``g_i`` so that ``q_dot = V diag(g) U^T x_dot``; the
   task-space speed limits apply to the twist this command produces.
5. Null space: posture and joint-limit avoidance moved through ``V_null V_null^T``.
6. Guards (when ``params.guarded``): singularity, position limits, velocity caps,
   acceleration caps, in that order (``controllers/guards.py``).

Every intermediate the user may want to inspect comes back in a ``Solution``.
The guarantee: with ``params.guarded``, for any finite ``q`` and target, every
``|solution.qdot[i]| <= velocity_caps[i]``.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from controllers import guards
from controllers.inverse_policies import POLICIES
from controllers.null_space import limit_avoidance_velocity, posture_velocity, project_null
from controllers.params import ControllerParams
from controllers.svd import JacobianSvd, condition_number, jacobian_svd, manipulability, rank
from controllers.task import TASK_ROWS, Target, speed_limit_scale, task_error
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
    """Per-joint bounds the guards enforce.

    Attributes:
        lower: Position lower limits [rad].
        upper: Position upper limits [rad].
        velocity: Velocity caps [rad/s].
        acceleration: Acceleration caps [rad/s^2].
        posture: Null-space posture reference [rad].
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    posture: np.ndarray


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
        mask: Task mask name, a key of ``TASK_ROWS``.
        limits: Joint bounds.
        params: Gains, thresholds and policy.

    Returns:
        The command and every intermediate, as a ``Solution``.
    """
    if not np.all(np.isfinite(q)):
        raise NonFiniteInput("q")
    if not np.all(np.isfinite(qdot_prev)):
        raise NonFiniteInput("qdot_prev")
    if mask not in TASK_ROWS:
        raise InvalidInput("mask", f"unknown {mask!r}; allowed: {', '.join(TASK_ROWS)}")
    rows = list(TASK_ROWS[mask])

    # 1-2. Kinematics and the task: error -> desired twist, masked rows only.
    position, rotation, jacobian_full = kinematics.update(q)
    error = task_error(position, rotation, target)
    twist = params.gain * error[rows]
    jacobian = jacobian_full[rows]

    # 3. SVD every step, on the masked Jacobian.
    svd = jacobian_svd(jacobian)
    sigma = svd.sigma
    k = sigma.shape[0]
    U_k = svd.U[:, :k]
    V_k = svd.Vt[:k].T

    # 4. Inverse policy; the speed limits scale what the command will produce.
    gains, damping = POLICIES[params.policy](sigma, params)
    transmission = sigma * gains  # produced / demanded task speed, per direction
    coefficients = U_k.T @ twist  # task speed demanded along each singular direction
    demanded = coefficients * _speed_scale(U_k, transmission * coefficients, mask, params)
    qdot_task = V_k @ (gains * demanded)

    if not params.guarded:  # textbook law: q_dot = J+ x_dot, nothing else.
        zero = np.zeros_like(q)
        return _solution(qdot_task, qdot_task, zero, 0.0, twist, position, error, svd,
                         damping, (1.0, 1.0, 1.0, 1.0))

    # 5. Null space: posture and limit avoidance, invisible to the task.
    z = posture_velocity(q, limits.posture, params.null_gain)
    z += limit_avoidance_velocity(q, limits.lower, limits.upper, params.limit_margin,
                                  params.limit_gain)
    qdot_null = project_null(svd.Vt, rank(sigma, params.pinv_eps), z)
    leak = float(np.linalg.norm(jacobian @ qdot_null))
    qdot_demanded = qdot_task + qdot_null

    # 6a. Singularity guard: slow the thin directions, approaching ones to a stop.
    singularity_scale = 1.0
    if sigma[-1] < params.sigma_guard:
        jacobian_rate = kinematics.jacobian_time_variation(q, qdot_demanded)[rows]
        sigma_rate = np.einsum("ij,ij->j", U_k, jacobian_rate @ V_k)
        speed = params.singular_speed or float(limits.velocity.min())
        caps = guards.singularity_caps(sigma, gains, sigma_rate, params.sigma_guard, speed)
        limited, singularity_scale = guards.cap_coefficients(coefficients, caps, demanded)
        # The speed limits apply again to what the capped command produces.
        limited = limited * _speed_scale(U_k, transmission * limited, mask, params)
        qdot_task = V_k @ (gains * limited)
    qdot = qdot_task + qdot_null

    # 6b-d. Position-limit braking, one direction-keeping velocity scale, acceleration.
    qdot, position_scale = guards.position_limit_brake(qdot, q, limits.lower, limits.upper,
                                                       limits.acceleration)
    qdot, velocity_scale = guards.velocity_cap(qdot, limits.velocity)
    prev = np.clip(qdot_prev, -limits.velocity, limits.velocity)
    qdot, acceleration_scale = guards.acceleration_limit(qdot, prev, limits.acceleration,
                                                         params.dt)
    # Both ends of the acceleration segment lie inside the caps; clip the last ulp.
    qdot = np.clip(qdot, -limits.velocity, limits.velocity)

    scales = (singularity_scale, position_scale, velocity_scale, acceleration_scale)
    return _solution(qdot, qdot_demanded, qdot_null, leak, twist, position, error, svd,
                     damping, scales)


def _speed_scale(U_k: np.ndarray, produced: np.ndarray, mask: str, params: ControllerParams
                 ) -> float:
    """Speed-limit scale of the twist ``U_k @ produced`` (see ``speed_limit_scale``)."""
    return speed_limit_scale(U_k @ produced, mask, params.max_linear_speed,
                             params.max_angular_speed)


def _solution(qdot: np.ndarray, qdot_demanded: np.ndarray, qdot_null: np.ndarray, leak: float,
              twist: np.ndarray, position: np.ndarray, error: np.ndarray, svd: JacobianSvd,
              damping: float, scales: tuple[float, float, float, float]) -> Solution:
    sigma = svd.sigma
    smallest = min(range(4), key=lambda i: scales[i])
    binding = guards.GUARD_NAMES[smallest] if scales[smallest] < 1.0 else "none"
    return Solution(
        qdot=qdot, qdot_demanded=qdot_demanded, qdot_null=qdot_null, leak=leak, twist=twist,
        tcp_position=position,
        position_error=float(np.linalg.norm(error[:3])),
        orientation_error=float(np.linalg.norm(error[3:])),
        sigma=sigma, U=svd.U, Vt=svd.Vt,
        manipulability=manipulability(sigma), condition=condition_number(sigma),
        damping=damping, scales=scales, binding=binding,
    )
