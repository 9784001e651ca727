"""One control step's result: the ``Solution`` record and its packed row.

Every controller returns a ``Solution`` from ``solve``. The compiled law
produces the same numbers as one flat float array, a *packed row*, because one
array crosses from numba to Python far cheaper than sixteen; the closed loop
stores those rows as they come and cuts the trace's columns out at the end.
``pack`` and ``unpack`` convert between the two; ``RowLayout`` says where each
field sits for n joints and m task rows:

    qdot (n) | qdot_demanded (n) | qdot_null (n) | info (INFO_SIZE) | twist (m)
    | sigma (k) | tcp_position (3) | U (m * m) | Vt (k * n)

``info`` holds the scalars in ``I_*`` order; the binding guard is stored as
its index in ``guards.GUARD_NAMES`` (``len(GUARD_NAMES)`` for none), the
saturated joints as a bit mask (bit ``j`` for joint ``j``), the critical
constraint as its code (joint ``j``, constraint row ``n + k``, -1 for none).
"""

from __future__ import annotations

from functools import cache
from typing import NamedTuple

import numpy as np

from rrc.law.guards import GUARD_NAMES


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
        U: (m, m) left singular vectors (columns), task space.
        Vt: (k, n) right singular vectors (rows) of the k singular values, joint
            space (``rrc.law.svd.jacobian_svd`` adds the null-space rows).
        manipulability: Product of the singular values.
        condition: sigma_max / sigma_min (saturated, see ``rrc.law.svd``).
        damping: Largest damping factor the inverse policy applied.
        scales: Scale factor of each guard, in ``guards.GUARD_NAMES`` order.
        binding: Name of the guard with the smallest scale below 1, or ``"none"``.
        task_scale: Fraction of the (guarded) task twist the command realises: 1
            unless no command in the joint box produces all of it
            (``controllers/saturation.py``).
        saturated: Joints the task solution holds at a bound of the box (0-based).
        critical: The constraint that limited ``task_scale`` (joint ``j``, row
            ``n + k``), or -1.
        null_scale: Scale applied to the projected null-space motion, in [0, 1].
        clipped: Largest change the final clip to the box made, over the caps
            (``|change_i| / cap_i``): rounding only, ~1e-16.
        descent: How fast the joints not pinned at a limit could reduce the task
            error to first order, each at its cap: ``sum_j cap_j |g_j| / |x_dot|``
            with ``g = J^T x_dot`` [m/s, rad/s] (0 at a closest point), ``x_dot``'s
            components along thin directions held to the singularity guard's caps in
            ``g`` (so 0 too where the guard stops the approach to a singularity).
        blocked_descent: The same for the joints pinned at a limit with ``g_j``
            pointing into it (braking leaves them < 1 % of the cap that way).
        blocker: The pinned joint with the largest share of ``blocked_descent``, or -1.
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
    scales: tuple[float, float, float, float, float]
    binding: str
    task_scale: float = 1.0
    saturated: tuple[int, ...] = ()
    critical: int = -1
    null_scale: float = 1.0
    clipped: float = 0.0
    descent: float = 0.0
    blocked_descent: float = 0.0
    blocker: int = -1


#: Layout of the ``info`` block of a packed row.
(I_LEAK, I_DAMPING, I_SINGULARITY, I_POSITION, I_VELOCITY, I_ACCELERATION, I_COLLISION,
 I_MANIPULABILITY, I_CONDITION, I_POSITION_ERROR, I_ORIENTATION_ERROR, I_NEEDS_RATE, I_BINDING,
 I_TASK_SCALE, I_SATURATED, I_CRITICAL, I_NULL_SCALE, I_CLIPPED, I_DESCENT, I_BLOCKED_DESCENT,
 I_BLOCKER) = range(21)
INFO_SIZE = 21
#: The binding guard by its code in ``info``: the guard names, then "none".
BINDING_NAMES = (*GUARD_NAMES, "none")
NO_BINDING = len(GUARD_NAMES)


class RowLayout(NamedTuple):
    """Offsets of a packed row for ``n`` joints and ``m`` task rows (``k = min(m, n)``).

    Attributes:
        n: Joints.
        m: Task rows.
        k: Singular values.
        info: Start of the ``info`` block.
        twist: Start of the twist.
        sigma: Start of the singular values.
        tcp: Start of the TCP position.
        u: Start of ``U``, row by row.
        vt: Start of ``Vt``, row by row.
        size: Length of the row.
    """

    n: int
    m: int
    k: int
    info: int
    twist: int
    sigma: int
    tcp: int
    u: int
    vt: int
    size: int


@cache
def row_layout(n: int, m: int) -> RowLayout:
    """The packed-row layout for ``n`` joints and ``m`` task rows."""
    k = min(m, n)
    info = 3 * n
    twist = info + INFO_SIZE
    sigma = twist + m
    tcp = sigma + k
    u = tcp + 3
    vt = u + m * m
    return RowLayout(n, m, k, info, twist, sigma, tcp, u, vt, vt + k * n)


def pack(solution: Solution) -> np.ndarray:
    """The packed row of a ``Solution`` (see the module docstring)."""
    info = np.zeros(INFO_SIZE)
    info[I_LEAK] = solution.leak
    info[I_DAMPING] = solution.damping
    info[I_SINGULARITY:I_COLLISION + 1] = solution.scales
    info[I_MANIPULABILITY] = solution.manipulability
    info[I_CONDITION] = solution.condition
    info[I_POSITION_ERROR] = solution.position_error
    info[I_ORIENTATION_ERROR] = solution.orientation_error
    info[I_BINDING] = BINDING_NAMES.index(solution.binding)
    info[I_TASK_SCALE] = solution.task_scale
    info[I_SATURATED] = sum(1 << j for j in solution.saturated)
    info[I_CRITICAL] = solution.critical
    info[I_NULL_SCALE] = solution.null_scale
    info[I_CLIPPED] = solution.clipped
    info[I_DESCENT] = solution.descent
    info[I_BLOCKED_DESCENT] = solution.blocked_descent
    info[I_BLOCKER] = solution.blocker
    return np.concatenate([np.asarray(part, dtype=float).reshape(-1) for part in (
        solution.qdot, solution.qdot_demanded, solution.qdot_null, info, solution.twist,
        solution.sigma, solution.tcp_position, solution.U, solution.Vt[:len(solution.sigma)])])


def unpack(row: np.ndarray, layout: RowLayout) -> Solution:
    """The ``Solution`` a packed row holds (its arrays are views of ``row``)."""
    n, m, k = layout.n, layout.m, layout.k
    (leak, damping, s_sing, s_pos, s_vel, s_acc, s_col, manip, condition, e_pos, e_rot, _,
     binding, task_scale, saturated, critical, null_scale, clipped, descent, blocked_descent,
     blocker) = row[layout.info:layout.twist].tolist()
    return Solution(row[:n], row[n:2 * n], row[2 * n:layout.info], leak,
                    row[layout.twist:layout.sigma], row[layout.tcp:layout.u], e_pos, e_rot,
                    row[layout.sigma:layout.tcp], row[layout.u:layout.vt].reshape(m, m),
                    row[layout.vt:layout.size].reshape(k, n), manip, condition, damping,
                    (s_sing, s_pos, s_vel, s_acc, s_col), BINDING_NAMES[int(binding)], task_scale,
                    saturated_joints(saturated, n), int(critical), null_scale, clipped,
                    descent, blocked_descent, int(blocker))


def saturated_joints(mask: float, n: int) -> tuple[int, ...]:
    """The joints (0-based) of a packed saturation bit mask."""
    bits = int(mask)
    return tuple(j for j in range(n) if bits >> j & 1)
