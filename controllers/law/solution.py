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
its index in ``guards.GUARD_NAMES`` (``len(GUARD_NAMES)`` for none).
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


#: Layout of the ``info`` block of a packed row.
(I_LEAK, I_DAMPING, I_SINGULARITY, I_POSITION, I_VELOCITY, I_ACCELERATION, I_MANIPULABILITY,
 I_CONDITION, I_POSITION_ERROR, I_ORIENTATION_ERROR, I_NEEDS_RATE, I_BINDING) = range(12)
INFO_SIZE = 12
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
    info[I_SINGULARITY:I_ACCELERATION + 1] = solution.scales
    info[I_MANIPULABILITY] = solution.manipulability
    info[I_CONDITION] = solution.condition
    info[I_POSITION_ERROR] = solution.position_error
    info[I_ORIENTATION_ERROR] = solution.orientation_error
    info[I_BINDING] = BINDING_NAMES.index(solution.binding)
    return np.concatenate([np.asarray(part, dtype=float).reshape(-1) for part in (
        solution.qdot, solution.qdot_demanded, solution.qdot_null, info, solution.twist,
        solution.sigma, solution.tcp_position, solution.U, solution.Vt[:len(solution.sigma)])])


def unpack(row: np.ndarray, layout: RowLayout) -> Solution:
    """The ``Solution`` a packed row holds (its arrays are views of ``row``)."""
    n, m, k = layout.n, layout.m, layout.k
    (leak, damping, s_sing, s_pos, s_vel, s_acc, manip, condition, e_pos, e_rot, _,
     binding) = row[layout.info:layout.twist].tolist()
    return Solution(row[:n], row[n:2 * n], row[2 * n:layout.info], leak,
                    row[layout.twist:layout.sigma], row[layout.tcp:layout.u], e_pos, e_rot,
                    row[layout.sigma:layout.tcp], row[layout.u:layout.vt].reshape(m, m),
                    row[layout.vt:layout.size].reshape(k, n), manip, condition, damping,
                    (s_sing, s_pos, s_vel, s_acc), BINDING_NAMES[int(binding)])
