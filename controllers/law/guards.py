"""The guards: each limits the command and reports its scale factor.

A scale factor is 1 when the guard left the command alone and falls toward 0
the harder it acted. Inside the law (``controllers/law/resolved_rate.py``):

1. ``singularity_caps`` + ``cap_coefficients``: cap the task speed along thin
   directions of the manipulability ellipsoid so the joint rates they induce
   stay bounded; approaching a singularity decelerates, moving away is always
   allowed. This shapes the task before it is solved.
2. The joint box (``controllers/law/joint_box.py``: velocity caps, position-limit
   braking, acceleration caps), in which the task is re-solved
   (``controllers/law/saturation.py``). ``box_scales`` reports, per bound kind, how
   hard its bounds cut the joints they saturated: the smallest ratio of the
   bound to the joint's unconstrained demand.

``velocity_cap`` (one scale on the whole vector, direction kept) is MoveIt
Servo's rule, kept for that peer (``controllers/peers/servo.py``).

Compiled with numba (they run inside the control step); callable from Python too.
"""

from __future__ import annotations

import numpy as np

from rrc.law.kernel_cache import kernel

#: Approach speed kept along a thin direction where passing the singularity helps the task,
#: as a fraction of the singular speed (``singularity_caps``) [-].
SADDLE_FRACTION = 0.25

#: Guard names in the order their scales are recorded (``Solution.scales``).
GUARD_NAMES = ("singularity", "position_limit", "velocity_cap", "acceleration", "collision")


@kernel
def singularity_caps(sigma: np.ndarray, gains: np.ndarray, sigma_rate: np.ndarray,
                     sigma_guard: float, singular_speed: float, errors: np.ndarray,
                     sensitivity: np.ndarray, saddle: np.ndarray) -> np.ndarray:
    """Task-speed caps along each singular direction: the singularity guard.

    Direction i, with task speed ``c_i = u_i^T x_dot``, induces joint speed
    ``g_i |c_i|`` along ``v_i``. When ``sigma_i < sigma_guard`` that joint speed is
    held to ``singular_speed`` if the motion moves away from the singularity
    (``sigma_rate_i >= 0``). Approaching, it is held to ``singular_speed *
    sigma_i / sigma_guard``, so the approach slows to a stop as the ellipsoid
    flattens, unless the task can be done before the singularity: moving along
    ``v_i`` with ``sigma`` falling at ``k_i`` per radian removes at most
    ``sigma_i^2 / (2 k_i)`` of error along ``u_i`` before ``sigma`` reaches 0, so
    the cap rises to ``singular_speed * min(1, sigma_i^2 / (2 k_i e_i))`` when that is
    larger (a reachable near-singular goal is approached at full speed, a target
    beyond the singularity or out of reach is still decelerated for), and to at
    least ``SADDLE_FRACTION`` of it where moving along ``v_i`` lowers the error at
    second order whichever way (``saddle``: passing or leaving the singularity
    helps the task, so the arm neither stops on it nor crawls through). Backing
    out is never blocked.

    Args:
        sigma: (k,) singular values, descending.
        gains: (k,) inverse gains, ``q_dot = V diag(gains) c``.
        sigma_rate: (k,) d sigma_i / dt under the unguarded command.
        sigma_guard: Threshold below which a direction counts as thin.
        singular_speed: Joint-space speed allowed along a thin direction [rad/s].
        errors: (k,) task error along each ``u_i``, ``e_i`` ([m] or [rad]).
        sensitivity: (k,) ``k_i``: how fast ``sigma_i`` falls per radian of the
            motion along ``v_i`` (``inf``: unknown, decelerate).
        saddle: (k,) True where moving along ``v_i`` lowers the error at second order.

    Returns:
        (k,) caps on ``|c_i|`` ([m/s] or [rad/s]); ``inf`` for directions left alone.
    """
    caps = np.full(sigma.shape[0], np.inf)
    for i in range(sigma.shape[0]):
        if sigma[i] < sigma_guard and gains[i] > 0.0:
            allowed = singular_speed
            if sigma_rate[i] < 0.0:
                fraction = sigma[i] / sigma_guard
                if errors[i] > 0.0 and sensitivity[i] < np.inf:
                    fraction = max(fraction, removable_fraction(sigma[i], sensitivity[i],
                                                                errors[i]))
                if saddle[i]:
                    fraction = max(fraction, SADDLE_FRACTION)
                allowed = singular_speed * fraction
            caps[i] = allowed / gains[i]
    return caps


@kernel
def removable_fraction(sigma: float, sensitivity: float, error: float) -> float:
    """``min(1, sigma^2 / (2 k e))``: how much of an error ``e`` can go before sigma reaches 0.

    Falling at ``k`` per radian, sigma lasts ``sigma / k`` rad of the motion along its
    direction, over which the task moves about ``sigma^2 / (2 k)``. Where ``2 k e``
    underflows to 0 (both tiny, e.g. a joint angle of 1e-221), the quotient is 1 for any
    positive sigma (not a ZeroDivisionError), 0 for sigma = 0.
    """
    denominator = 2.0 * sensitivity * error
    square = sigma * sigma
    if denominator > 0.0:
        return min(1.0, square / denominator)
    return 1.0 if square > 0.0 else 0.0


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
def box_scales(qdot_free: np.ndarray, first: np.ndarray, free: np.ndarray, low: np.ndarray,
               high: np.ndarray, low_kind: np.ndarray, high_kind: np.ndarray
               ) -> np.ndarray:
    """Scale of each box bound kind (``joint_box`` kinds, in their code order).

    A saturated joint ``j`` sits at ``low_j`` or ``high_j``; its bound cut the
    unconstrained demand ``first_j`` to ``qdot_j``: the ratio ``qdot_j / first_j``,
    clipped to [0, 1] (0 when the bound reversed the joint, e.g. braking). Each
    kind's scale is the smallest ratio among the joints it saturated, 1 if none.

    Args:
        qdot_free: (n,) the command [rad/s] (saturated joints at their bounds).
        first: (n,) the task's unconstrained joint velocity [rad/s].
        free: (n,) True for joints the task left free.
        low: (n,) the box's lower side [rad/s].
        high: (n,) its upper side [rad/s].
        low_kind: (n,) the kind of bound that set ``low``.
        high_kind: (n,) the kind of bound that set ``high``.
    """
    scales = np.ones(3)  # VELOCITY, POSITION, ACCELERATION
    for j in range(qdot_free.shape[0]):
        if free[j]:
            continue
        kind = high_kind[j] if qdot_free[j] >= high[j] else low_kind[j]
        ratio = 0.0
        if first[j] != 0.0:
            ratio = min(max(qdot_free[j] / first[j], 0.0), 1.0)
        scales[kind] = min(scales[kind], ratio)
    return scales
