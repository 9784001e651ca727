"""The guards: each takes a command and returns it limited, with its scale factor.

A scale factor is 1 when the guard left the command alone and falls toward 0
the harder it acted. They act in this order inside the law
(``controllers/law/resolved_rate.py``):

1. ``singularity_caps`` + ``cap_coefficients``: cap the task speed along thin
   directions of the manipulability ellipsoid so the joint rates they induce
   stay bounded; approaching a singularity decelerates, moving away is always
   allowed.
2. ``velocity_cap``: one scale on the whole vector so |q_dot_i| <= cap_i and the
   direction of q_dot (so the TCP path) is kept.
3. ``position_limit_brake``: per joint, the speed toward a position limit is held
   to what the acceleration cap can still stop before the limit (it only lowers
   speeds, so the caps still hold).
4. ``acceleration_limit``: moves from the previous command toward the new one by
   at most a_max dt per joint; the result lies on the segment between two
   commands inside the caps, so it is inside the caps too.

Compiled with numba (they run inside the control step); callable from Python too.
"""

from __future__ import annotations

import numpy as np

from rrc.law.kernel_cache import kernel

#: Guard names in the order their scales are recorded (``Solution.scales``).
GUARD_NAMES = ("singularity", "position_limit", "velocity_cap", "acceleration")


@kernel
def singularity_caps(sigma: np.ndarray, gains: np.ndarray, sigma_rate: np.ndarray,
                     sigma_guard: float, singular_speed: float) -> np.ndarray:
    """Task-speed caps along each singular direction: the singularity guard.

    Direction i, with task speed ``c_i = u_i^T x_dot``, induces joint speed
    ``g_i |c_i|`` along ``v_i``. When ``sigma_i < sigma_guard`` that joint speed is
    held to ``singular_speed`` if the motion moves away from the singularity
    (``sigma_rate_i >= 0``) and to ``singular_speed * sigma_i / sigma_guard`` if it
    approaches, so the approach slows to a stop as the ellipsoid flattens while
    backing out is never blocked.

    Args:
        sigma: (k,) singular values, descending.
        gains: (k,) inverse gains of the policy, ``q_dot = V diag(gains) c``.
        sigma_rate: (k,) d sigma_i / dt under the unguarded command.
        sigma_guard: Threshold below which a direction counts as thin.
        singular_speed: Joint-space speed allowed along a thin direction [rad/s].

    Returns:
        (k,) caps on ``|c_i|`` ([m/s] or [rad/s]); ``inf`` for directions left alone.
    """
    caps = np.full(sigma.shape[0], np.inf)
    for i in range(sigma.shape[0]):
        if sigma[i] < sigma_guard and gains[i] > 0.0:
            allowed = singular_speed
            if sigma_rate[i] < 0.0:
                allowed = singular_speed * sigma[i] / sigma_guard
            caps[i] = allowed / gains[i]
    return caps


@kernel
def cap_coefficients(coefficients: np.ndarray, caps: np.ndarray, demanded: np.ndarray
                     ) -> tuple[np.ndarray, float]:
    """Clip task speeds to their caps; the scale compares the caps with the demand.

    Args:
        coefficients: (k,) task speeds to clip.
        caps: (k,) caps on their magnitudes (``singularity_caps``).
        demanded: (k,) the speed-limited demand, for the reported scale.

    Returns:
        The clipped speeds and the guard's scale: the smallest ``cap_i / |demanded_i|``,
        1 when no cap is below the demand.
    """
    clipped = np.minimum(np.maximum(coefficients, -caps), caps)
    scale = 1.0
    for i in range(caps.shape[0]):
        magnitude = abs(demanded[i])
        if caps[i] < magnitude:
            scale = min(scale, caps[i] / magnitude)
    return clipped, scale


@kernel
def velocity_cap(qdot: np.ndarray, caps: np.ndarray) -> tuple[np.ndarray, float]:
    """Scale the whole command so that |q_dot_i| <= cap_i, keeping its direction.

    Args:
        qdot: (n,) joint velocity command [rad/s].
        caps: (n,) joint velocity caps [rad/s], > 0.

    Returns:
        The scaled command and the scale factor in (0, 1].
    """
    worst = (np.abs(qdot) / caps).max()
    if worst <= 1.0:
        return qdot, 1.0
    return qdot / worst, 1.0 / worst


@kernel
def position_limit_brake(qdot: np.ndarray, q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                         acceleration_caps: np.ndarray) -> tuple[np.ndarray, float]:
    """Hold each joint's speed toward a limit to ``sqrt(2 a_max d)``.

    Args:
        qdot: (n,) joint velocity command [rad/s].
        q: (n,) joint positions [rad].
        lower: (n,) lower position limits [rad].
        upper: (n,) upper position limits [rad].
        acceleration_caps: (n,) [rad/s^2], the deceleration assumed available.

    Returns:
        The braked command and the scale (smallest per-joint ratio applied).
    """
    braked = qdot.copy()
    scale = 1.0
    for i in range(qdot.shape[0]):
        up = np.sqrt(2.0 * acceleration_caps[i] * max(upper[i] - q[i], 0.0))
        down = np.sqrt(2.0 * acceleration_caps[i] * max(q[i] - lower[i], 0.0))
        value = min(max(qdot[i], -down), up)
        if value != qdot[i]:
            scale = min(scale, value / qdot[i])
            braked[i] = value
    return braked, scale


@kernel
def acceleration_limit(qdot: np.ndarray, qdot_prev: np.ndarray, acceleration_caps: np.ndarray,
                       dt: float) -> tuple[np.ndarray, float]:
    """Move from the previous command toward ``qdot`` by at most a_max dt per joint.

    The step ``qdot - qdot_prev`` is scaled as one vector, so the command moves
    along the straight segment between the two.

    Args:
        qdot: (n,) new command [rad/s].
        qdot_prev: (n,) previous command [rad/s].
        acceleration_caps: (n,) [rad/s^2], > 0.
        dt: Control period [s].

    Returns:
        The limited command and the fraction of the step taken, in [0, 1].
    """
    step = qdot - qdot_prev
    worst = (np.abs(step) / (acceleration_caps * dt)).max()
    if worst <= 1.0:
        return qdot, 1.0
    return qdot_prev + step / worst, 1.0 / worst
