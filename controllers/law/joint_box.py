"""The box of joint velocities one step may command: ``lower_i <= q_dot_i <= upper_i``.

Three bounds meet in it, per joint and per step:

- velocity cap: ``|q_dot_i| <= cap_i``;
- position limit: toward a limit ``d`` away, the speed the acceleration cap can
  still stop before it, ``braking_speed(d)`` (about ``sqrt(2 a_max d)``, exact for
  the discrete loop: see there), and near the limit at most ``d / LIMIT_APPROACH_TIME``
  (``limit_speed``: an exponential final approach); with servos that lag their
  command (``params.tracking_lag``) the braking counts from where each servo is
  heading and the final line from the measured position (``final_approach``);
- acceleration cap: ``|q_dot_i - q_dot_prev_i| <= a_max_i dt``, with the previous
  command taken within the caps (the window around it).

``limit_box`` holds the first two (the task is re-solved inside it,
``controllers/law/saturation.py``), ``accelerate`` then moves from the previous
command toward that solution by at most ``a_max dt`` per joint, along the
straight segment between the two; ``joint_box`` is the whole box, which the
result lies in. The box always contains a point and lies inside the caps: the
window around a command within the caps overlaps them, and only the braking
bound can contradict the window (a joint still moving toward a limit faster
than it may, e.g. when the plant lags). Then the acceleration bound wins,
because the joint cannot decelerate faster: the limit box widens to the
hardest braking allowed, ``q_dot_prev -+ a_max dt``.

Why the acceleration bound is a segment, not walls the task is re-solved
against: re-solving against them held joints at ``q_dot_prev +- a_max dt`` and
had the others compensate, and the next step's window around that command
made the re-solve pick the opposite corner: commands alternating every step
by ``a_max dt`` (measured on the UR5 at its closest point and on Panda
reaches pinned at a limit). The segment changes the command smoothly and,
both of its ends lying in the limit box, stays in it.

Each side of the limit box records which bound set it (``VELOCITY``,
``POSITION``), for the guard scales and the end reasons. Compiled with numba
(it runs inside the control step); callable from Python too.
"""

from __future__ import annotations

import math

import numpy as np

from rrc.law.kernel_cache import kernel

#: Codes of the bound that set a side of the box (``joint_box``'s kinds).
VELOCITY, POSITION, ACCELERATION = 0, 1, 2
#: Time constant [s] of a joint's final approach to a limit (``limit_speed``): a few
#: times the plant's servo lag (about 10-20 ms in ``rrc.scenes.arm``).
LIMIT_APPROACH_TIME = 0.05


@kernel
def braking_speed(distance: float, acceleration: float, dt: float) -> float:
    """Largest speed [rad/s] toward a limit ``distance`` [rad] away that can still stop.

    The loop holds each command for ``dt`` [s] and may lower it by at most
    ``u = a dt`` per step (``acceleration`` = a [rad/s^2]). Commanding ``v`` now and
    braking as hard as allowed then travels ``D(v) = dt (v + (v - u) + ... )`` over
    the positive terms: with ``K = floor(v / u)``, ``D(v) = dt ((K + 1) v - u K (K + 1) / 2)``,
    continuous and increasing. The bound is its inverse at ``distance``, about
    ``sqrt(2 a d)`` far from the limit and ``d / dt`` within one step of it. It is
    consistent from step to step: after a step at the bound, ``D(v - u) = D(v) - v dt``
    is exactly the distance left, so the next bound is ``v - u`` or more: braking
    never asks for more than ``a dt``.
    """
    if not distance > 0.0:
        return 0.0
    u = acceleration * dt
    steps = math.floor(0.5 * (math.sqrt(1.0 + 8.0 * distance / (dt * u)) - 1.0))
    return distance / (dt * (steps + 1.0)) + 0.5 * u * steps


@kernel
def limit_speed(distance: float, acceleration: float, dt: float) -> float:
    """Largest speed [rad/s] allowed toward a limit ``distance`` [rad] away.

    Within ``a_max T^2`` of the limit (``T`` = `LIMIT_APPROACH_TIME`) at most
    ``distance / T``: the joint closes in on its limit exponentially, never in one
    step, which a servo that lags its command cannot follow (it pressed into MuJoCo's
    soft joint limit and sprang back, and the law, seeing room again, commanded the
    last step again: a z1 held at its closest point by a joint on its limit cycled at
    1.5 % of its cap, 3 Hz). Farther, ``braking_speed`` toward a point ``a_max T^2 / 2``
    before the limit, about ``sqrt(2 a_max d - (a_max T)^2)``: it meets the line at
    ``a_max T`` with the same slope, so following the bound never asks for more than
    ``a_max dt`` (within the discrete loop's rounding).
    """
    tau = LIMIT_APPROACH_TIME
    if distance <= acceleration * tau * tau:
        return max(distance, 0.0) / tau
    return braking_speed(distance - 0.5 * acceleration * tau * tau, acceleration, dt)


@kernel
def final_approach(distance: float, acceleration: float, lag: float) -> float:
    """The final line toward a limit ``distance`` [rad] away for servos lagging ``lag`` [s].

    ``min(d, a T^2) / T`` [rad/s] with ``T = max(LIMIT_APPROACH_TIME, 2 lag)``, from the
    measured position: ``limit_speed``'s final approach, slowed for a lag over half of
    it. A servo following the line leads its joint by ``lag d / T <= d / 2``: its
    reference stays short of the limit, so braking need not count the lag there (counted
    from the heading, the line would slow the last approach to ``d / (T + lag)``).
    """
    tau = max(LIMIT_APPROACH_TIME, 2.0 * lag)
    return min(max(distance, 0.0), acceleration * tau * tau) / tau


@kernel
def limit_box(q: np.ndarray, qdot_prev: np.ndarray, lower: np.ndarray, upper: np.ndarray,
              velocity: np.ndarray, acceleration: np.ndarray, dt: float, lag: float = 0.0
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-joint velocity bounds from the caps and the braking, and the bound that set each.

    Where the previous command moves toward a limit faster than braking now
    allows, the side is the hardest braking the acceleration cap allows,
    ``q_dot_prev -+ a_max dt``, so the box meets the acceleration window.

    Args:
        q: (n,) joint positions [rad].
        qdot_prev: (n,) previous command [rad/s] (any finite value; taken within the caps).
        lower: (n,) lower position limits [rad].
        upper: (n,) upper position limits [rad].
        velocity: (n,) velocity caps [rad/s], > 0.
        acceleration: (n,) acceleration caps [rad/s^2], > 0.
        dt: Control period [s].
        lag: The servos' lag [s] (``params.tracking_lag``): each joint is braked from
            where its servo is heading, ``q + lag * q_dot_prev``, its final line
            (``final_approach``) from ``q``; 0 brakes from ``q``.

    Returns:
        ``low, high`` (n,) [rad/s] with ``-cap <= low <= high <= cap``, and the kinds
        (n,) of bound that set each (``VELOCITY``, ``POSITION``).
    """
    n = q.shape[0]
    low, high = np.empty(n), np.empty(n)
    low_kind = np.full(n, VELOCITY, dtype=np.int64)
    high_kind = np.full(n, VELOCITY, dtype=np.int64)
    for i in range(n):
        cap, a = velocity[i], acceleration[i]
        prev = min(max(qdot_prev[i], -cap), cap)
        hi, lo = cap, -cap
        heading = q[i] + lag * prev  # q itself for a lag of 0
        up = limit_speed(upper[i] - heading, a, dt)
        down = limit_speed(heading - lower[i], a, dt)
        if lag > 0.0:  # the final line counts from q (``final_approach``)
            up = max(up, final_approach(upper[i] - q[i], a, lag))
            down = max(down, final_approach(q[i] - lower[i], a, lag))
        if up < hi:
            hi, high_kind[i] = max(up, prev - a * dt), POSITION
        if -down > lo:
            lo, low_kind[i] = min(-down, prev + a * dt), POSITION
        low[i], high[i] = lo, hi
    return low, high, low_kind, high_kind


@kernel
def joint_box(q: np.ndarray, qdot_prev: np.ndarray, lower: np.ndarray, upper: np.ndarray,
              velocity: np.ndarray, acceleration: np.ndarray, dt: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The whole box: ``limit_box`` within the acceleration window, and what set each side.

    Arguments as ``limit_box``. Returns ``low, high`` (n,) [rad/s] with
    ``-cap <= low <= high <= cap`` and the kinds (``VELOCITY``, ``POSITION``,
    ``ACCELERATION``) of the bound that set each.
    """
    low, high, low_kind, high_kind = limit_box(q, qdot_prev, lower, upper, velocity,
                                               acceleration, dt)
    return window_box(low, high, low_kind, high_kind, qdot_prev, velocity, acceleration, dt)


@kernel
def window_box(low: np.ndarray, high: np.ndarray, low_kind: np.ndarray, high_kind: np.ndarray,
               qdot_prev: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, dt: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``limit_box``'s result within the acceleration window: ``joint_box`` (new arrays)."""
    low, high, low_kind, high_kind = low.copy(), high.copy(), low_kind.copy(), high_kind.copy()
    for i in range(low.shape[0]):
        prev = min(max(qdot_prev[i], -velocity[i]), velocity[i])
        step = acceleration[i] * dt
        if prev + step < high[i]:
            high[i], high_kind[i] = prev + step, ACCELERATION
        if prev - step > low[i]:
            low[i], low_kind[i] = prev - step, ACCELERATION
    return low, high, low_kind, high_kind


@kernel
def accelerate(target: np.ndarray, qdot_prev: np.ndarray, low: np.ndarray, high: np.ndarray,
               velocity: np.ndarray, acceleration: np.ndarray, dt: float
               ) -> tuple[np.ndarray, float]:
    """Move from the previous command toward ``target`` by at most ``a_max dt`` per joint.

    The step ``target - prev`` is scaled as one vector (``prev`` the previous
    command taken within the caps), so the command moves along the segment
    between the two. ``target`` lies in the limit box ``[low, high]``
    (``limit_box``); so does ``prev`` except for a joint still braking for a
    limit, which the box then holds to the hardest braking allowed (its side
    lies within ``a_max dt`` of ``prev``).

    Args:
        target: (n,) the command to move toward [rad/s], in ``[low, high]``.
        qdot_prev: (n,) previous command [rad/s].
        low: (n,) the limit box's lower side [rad/s].
        high: (n,) its upper side [rad/s].
        velocity: (n,) velocity caps [rad/s].
        acceleration: (n,) acceleration caps [rad/s^2], > 0.
        dt: Control period [s].

    Returns:
        The command, in ``joint_box``, and the fraction of the step taken, in [0, 1].
    """
    n = target.shape[0]
    prev = np.empty(n)
    worst = 0.0
    for i in range(n):
        prev[i] = np.minimum(np.maximum(qdot_prev[i], -velocity[i]), velocity[i])
        worst = max(worst, abs(target[i] - prev[i]) / (acceleration[i] * dt))
    fraction = 1.0 if worst <= 1.0 else 1.0 / worst
    out = np.empty(n)
    for i in range(n):
        out[i] = min(max(prev[i] + fraction * (target[i] - prev[i]), low[i]), high[i])
    return out, fraction
