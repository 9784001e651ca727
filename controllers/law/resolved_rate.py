"""The resolved-rate control law, top to bottom.

One step, from the joint positions ``q`` and a TCP target to a joint velocity
command:

1. Kinematics (Pinocchio): TCP pose and the 6 x n Jacobian, world-aligned.
2. SVD of the masked Jacobian, ``J = U diag(sigma) V^T``, every step (LAPACK's
   Jacobi SVD, ``controllers/law/svd.py``).
3. Task: error -> desired twist (gain [1/s]); keep the masked rows.
4. Inverse policy: gains ``g_i`` so that ``q_dot = V diag(g) U^T x_dot``; the
   task-space speed limits apply to the twist this command produces.
5. Null space: posture and joint-limit avoidance moved through ``I - V_r V_r^T``.
6. Guards (when guarded): singularity, velocity caps, position limits,
   acceleration caps, in that order (``controllers/law/guards.py``).

Every intermediate the user may want to inspect comes back in a ``Solution``
(``controllers/law/solution.py``; the kernel returns it as one packed row).
The guarantee: with ``params.guarded``, for any finite ``q`` and target, every
``|solution.qdot[i]| <= velocity_caps[i]``.

Step 1 runs in Python (Pinocchio); steps 2-6 run in one numba-compiled
kernel, ``_law``, because numpy's per-call cost on 7-vectors would otherwise be
most of the step. Parameters reach it as one vector (``ControllerParams.vector``),
the target as one (``Target.vector``) and the joint bounds as one table
(``Limits.table``), which keeps the call cheap. Near a singularity the guard
needs dJ/dt along the demanded motion: the kernel then asks for it and is
called a second time.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from rrc.common.errors import InvalidInput, NonFiniteInput
from rrc.law import guards
from rrc.law.inverse_policies import inverse_gains
from rrc.law.kernel_cache import is_ready, kernel
from rrc.law.names import TASK_SLICES
from rrc.law.null_space import limit_avoidance_velocity, posture_velocity, project_null
from rrc.law.params import (
    P_DAMPING,
    P_DAMPING_MAX,
    P_DT,
    P_GAIN,
    P_GUARDED,
    P_LIMIT_GAIN,
    P_LIMIT_MARGIN,
    P_MAX_ANGULAR,
    P_MAX_LINEAR,
    P_NULL_GAIN,
    P_PINV_EPS,
    P_POLICY,
    P_SIGMA_DAMPING,
    P_SIGMA_GUARD,
    P_SINGULAR_SPEED,
    ControllerParams,
)
from rrc.law.solution import (
    I_ACCELERATION,
    I_BINDING,
    I_CONDITION,
    I_DAMPING,
    I_LEAK,
    I_MANIPULABILITY,
    I_NEEDS_RATE,
    I_ORIENTATION_ERROR,
    I_POSITION,
    I_POSITION_ERROR,
    I_SINGULARITY,
    I_VELOCITY,
    INFO_SIZE,
    NO_BINDING,
    Solution,
    row_layout,
    unpack,
)
from rrc.law.svd import CONDITION_FLOOR, decompose, rank
from rrc.law.task import Target, twist_speed_scale
from rrc.law.task import rotation_error as rotation_error_of


class KinematicsLike(Protocol):
    """What the law needs from a kinematics backend (``models.Kinematics``)."""

    def placement_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the TCP placement (4, 4) [m] and the (6, n) world-aligned Jacobian."""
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
        table: The six rows above stacked (6, n), as the compiled law reads them.
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    posture: np.ndarray
    brake_distance: np.ndarray
    table: np.ndarray

    @staticmethod
    def create(lower: np.ndarray, upper: np.ndarray, velocity: np.ndarray,
               acceleration: np.ndarray, posture: np.ndarray) -> Limits:
        """Bundle the bounds and derive the braking distances."""
        arrays = [np.array(a, dtype=float) for a in (lower, upper, velocity, acceleration,
                                                     posture)]
        arrays.append(arrays[2] ** 2 / (2.0 * arrays[3]))
        return Limits(*arrays, np.ascontiguousarray(np.vstack(arrays)))


def resolved_rate_step(kinematics: KinematicsLike, q: np.ndarray, target: Target,
                       qdot_prev: np.ndarray, mask: str, limits: Limits,
                       params: ControllerParams) -> Solution:
    """One step of the resolved-rate law.

    Args:
        kinematics: Pinocchio kinematics of the robot.
        q: (n,) joint positions [rad].
        target: TCP goal.
        qdot_prev: (n,) previous command [rad/s] (for the acceleration caps).
        mask: Task mask name, a key of ``rrc.law.task.TASK_ROWS``.
        limits: Joint bounds.
        params: Gains, thresholds and policy.

    Returns:
        The command and every intermediate, as a ``Solution``.

    Raises:
        NonFiniteInput: ``q`` or ``qdot_prev`` holds NaN or inf.
        InvalidInput: Unknown mask, or a pose task without a target orientation.
    """
    row = resolved_rate_row(kinematics, q, target, qdot_prev, mask, limits, params)
    return unpack(row, row_layout(limits.table.shape[1], TASK_SLICES[mask].stop))


def resolved_rate_row(kinematics: KinematicsLike, q: np.ndarray, target: Target,
                      qdot_prev: np.ndarray, mask: str, limits: Limits,
                      params: ControllerParams) -> np.ndarray:
    """``resolved_rate_step`` as a packed row (``controllers/law/solution.py``): the loop's path."""
    rows = TASK_SLICES.get(mask)
    if rows is None:
        raise InvalidInput("mask", f"unknown {mask!r}; allowed: {', '.join(TASK_SLICES)}")
    if rows.stop > 3 and target.rotation is None:
        raise InvalidInput("target", f"the {mask!r} task needs an orientation (rpy)")
    n = limits.table.shape[1]
    if type(q) is not np.ndarray or type(qdot_prev) is not np.ndarray or q.dtype != float:
        q, qdot_prev = np.asarray(q, dtype=float), np.asarray(qdot_prev, dtype=float)
    if q.shape != (n,) or qdot_prev.shape != (n,):
        _raise_bad_input(q, qdot_prev, n)

    # 1. Kinematics.
    placement, jacobian = kinematics.placement_and_jacobian(q)

    # 2-6. The compiled law (SVD onward) on the task rows; near a singularity it asks
    # for dJ/dt along its demand and is called again with it.
    row = _law(jacobian, rows.stop, placement, target.vector, q, qdot_prev, params.vector,
               limits.table, jacobian, False)
    needs_rate = row[3 * n + I_NEEDS_RATE]
    if needs_rate:
        if needs_rate < 0:  # q or qdot_prev not finite: the kernel checks before any math
            _raise_bad_input(q, qdot_prev, n)
        jacobian_rate = kinematics.jacobian_time_variation(q, row[n:2 * n])
        row = _law(jacobian, rows.stop, placement, target.vector, q, qdot_prev,
                   params.vector, limits.table, jacobian_rate, True)
    return row


def law_kernel_ready() -> bool:
    """True when the next step will not compile the law's kernel (``kernel_cache.is_ready``)."""
    return is_ready(_law)


# Rows of ``Limits.table``.
_LOWER, _UPPER, _VELOCITY, _ACCELERATION, _POSTURE, _BRAKE = range(6)


def _raise_bad_input(q: np.ndarray, qdot_prev: np.ndarray, n: int) -> None:
    for name, values in (("q", q), ("qdot_prev", qdot_prev)):
        if values.shape != (n,):
            raise InvalidInput(name, f"needs {n} numbers, one per joint (got shape "
                                     f"{values.shape})")
        if not np.all(np.isfinite(values)):
            raise NonFiniteInput(name)


@kernel
def _law(jacobian_full, task_rows, placement, target, q, qdot_prev, p, table, jacobian_rate,
         have_rate):
    """Steps 2-6 of the law (see the module docstring) on ``jacobian_full[:task_rows]``.

    ``placement`` is the TCP's (4, 4), ``target`` is ``Target.vector``, ``p`` is
    ``params.vector``. Returns the packed row (``controllers/law/solution.py``); its
    ``info[I_NEEDS_RATE]`` is 1 when dJ/dt is needed, -1 when ``q`` or
    ``qdot_prev`` is not finite (nothing else is computed then).
    """
    info = np.zeros(INFO_SIZE)
    if not (np.isfinite(q).all() and np.isfinite(qdot_prev).all()):
        info[I_NEEDS_RATE] = -1.0
        return np.concatenate((q, q, q, info))
    jacobian = jacobian_full[:task_rows]
    # 2. SVD every step, on the masked Jacobian: U (m, m), sigma (k,), Vt (k, n).
    U, sigma, Vt = decompose(jacobian)
    k = sigma.shape[0]
    m = U.shape[0]
    n_linear = min(m, 3)
    U_k = U[:, :k]
    lower, upper, velocity = table[_LOWER], table[_UPPER], table[_VELOCITY]
    acceleration = table[_ACCELERATION]
    # 3. Task error -> desired twist, masked rows only.
    position = placement[:3, 3]
    position_error = target[:3] - position
    rotation_error = np.zeros(3)  # 0 when not controlled
    if m > 3:
        rotation_error = rotation_error_of(target[3:].reshape((3, 3)),
                                           np.ascontiguousarray(placement[:3, :3]))
    twist = np.zeros(m)
    for i in range(m):
        twist[i] = p[P_GAIN] * (position_error[i] if i < 3 else rotation_error[i - 3])
    info[I_POSITION_ERROR] = np.sqrt(np.sum(position_error ** 2))
    info[I_ORIENTATION_ERROR] = np.sqrt(np.sum(rotation_error ** 2))
    info[I_SINGULARITY] = info[I_POSITION] = info[I_VELOCITY] = 1.0
    info[I_ACCELERATION] = 1.0
    product = 1.0
    for i in range(k):
        product *= sigma[i]
    info[I_MANIPULABILITY] = product
    info[I_CONDITION] = sigma[0] / max(sigma[k - 1], CONDITION_FLOOR)

    # 4. Inverse policy. Task speed demanded along each singular direction; the speed
    #    limits scale the twist this command would produce (U diag(sigma g) c).
    gains, damping = inverse_gains(sigma, int(p[P_POLICY]), p[P_PINV_EPS], p[P_DAMPING],
                                   p[P_DAMPING_MAX], p[P_SIGMA_DAMPING])
    info[I_DAMPING] = damping
    coefficients = _tmul(U_k, twist)
    transmission = sigma * gains
    demanded = coefficients * twist_speed_scale(_mul(U_k, transmission * coefficients),
                                                n_linear, p[P_MAX_LINEAR], p[P_MAX_ANGULAR])
    qdot_task = _tmul(Vt, gains * demanded)
    if p[P_GUARDED] == 0.0:  # textbook law: q_dot = J+ x_dot, nothing else.
        return _pack(qdot_task, qdot_task, np.zeros_like(q), info, twist, sigma, position, U,
                     Vt)

    # 5. Null space: posture and limit avoidance, invisible to the task.
    z = posture_velocity(q, table[_POSTURE], p[P_NULL_GAIN])
    clearance = min((q - lower).min(), (upper - q).min())  # [rad] to the nearest limit
    if clearance < p[P_LIMIT_MARGIN]:
        z += limit_avoidance_velocity(q, lower, upper, p[P_LIMIT_MARGIN], p[P_LIMIT_GAIN])
    qdot_null = project_null(Vt, rank(sigma, p[P_PINV_EPS]), z)
    info[I_LEAK] = np.sqrt(np.sum(_mul(jacobian, qdot_null) ** 2))
    qdot_demanded = qdot_task + qdot_null

    # 6a. Singularity guard: slow the thin directions, approaching ones to a stop.
    qdot = qdot_demanded
    if sigma[k - 1] < p[P_SIGMA_GUARD]:
        if not have_rate:  # the caller computes dJ/dt along qdot_demanded and calls again
            info[I_NEEDS_RATE] = 1.0
            return _pack(qdot_demanded, qdot_demanded, qdot_null, info, twist, sigma,
                         position, U, Vt)
        # d sigma_i / dt = u_i^T (dJ/dt) v_i: negative means approaching.
        sigma_rate = np.zeros(k)
        for i in range(k):
            sigma_rate[i] = np.sum(U_k[:, i] * _mul(jacobian_rate[:task_rows], Vt[i]))
        speed = p[P_SINGULAR_SPEED] if p[P_SINGULAR_SPEED] > 0.0 else velocity.min()
        caps = guards.singularity_caps(sigma, gains, sigma_rate, p[P_SIGMA_GUARD], speed)
        limited, info[I_SINGULARITY] = guards.cap_coefficients(coefficients, caps, demanded)
        # The speed limits apply again to what the capped command produces.
        limited = limited * twist_speed_scale(_mul(U_k, transmission * limited), n_linear,
                                              p[P_MAX_LINEAR], p[P_MAX_ANGULAR])
        qdot = _tmul(Vt, gains * limited) + qdot_null

    # 6b. One direction-keeping scale for the velocity caps.
    qdot, info[I_VELOCITY] = guards.velocity_cap(qdot, velocity)
    # 6c. Position-limit braking, only where a limit is within braking distance.
    if clearance < table[_BRAKE].max():
        qdot, info[I_POSITION] = guards.position_limit_brake(qdot, q, lower, upper,
                                                              acceleration)
    # 6d. Acceleration: move from the previous command by at most a_max dt.
    prev = np.minimum(np.maximum(qdot_prev, -velocity), velocity)
    qdot, info[I_ACCELERATION] = guards.acceleration_limit(qdot, prev, acceleration, p[P_DT])
    # Both ends of that segment lie inside the caps; clip the last rounding ulp.
    qdot = np.minimum(np.maximum(qdot, -velocity), velocity)
    return _pack(qdot, qdot_demanded, qdot_null, info, twist, sigma, position, U, Vt)


@kernel
def _pack(qdot, qdot_demanded, qdot_null, info, twist, sigma, position, U, Vt):
    """The packed row; ``info[I_BINDING]`` set from the guard scales."""
    binding, smallest = NO_BINDING, 1.0
    for i, scale in enumerate((info[I_SINGULARITY], info[I_POSITION], info[I_VELOCITY],
                               info[I_ACCELERATION])):
        if scale < smallest:
            binding, smallest = i, scale
    info[I_BINDING] = binding
    return np.concatenate((qdot, qdot_demanded, qdot_null, info, twist, sigma, position,
                           U.ravel(), Vt.ravel()))


@kernel
def _mul(A, x):
    """``A @ x`` for small matrices of any memory layout."""
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[i] += A[i, j] * x[j]
    return out


@kernel
def _tmul(A, x):
    """``A.T @ x`` for small matrices of any memory layout."""
    out = np.zeros(A.shape[1])
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[j] += A[i, j] * x[i]
    return out
