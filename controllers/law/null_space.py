"""Null-space motion: secondary goals that the task and the box leave room for.

With J = U S V^T, the rows of V^T whose singular value is at or above the rank
threshold span the row space; removing a joint velocity's components along
them (``I - V_r V_r^T``) leaves the part in the null space. A joint velocity in
the null space produces no task motion: the leak ``|J q_dot_null|`` is zero up
to rounding and the truncated singular values.

Inside the guarded law the secondary motion ``z`` (posture toward a reference,
and a push away from limits inside the limit margin) rides in the task's
re-solve (``controllers/law/saturation.py``): at each saturation step it is
projected out of the saturated joints, the active constraint rows and the
reduced task Jacobian's row space (``secondary_motion``), and scaled by one
factor within ``secondary_bounds``: a stated fraction of the caps, and never
toward a limit inside the limit margin. The box then holds the command as a
whole, secondary motion included, so the task is solved around it (with
priority: when the two do not fit, the law drops the secondary motion first).
Compiled with numba; callable from Python too.
"""

from __future__ import annotations

import math

import numpy as np

from rrc.law.joint_box import braking_speed
from rrc.law.kernel_cache import kernel

TWO_PI = 2.0 * math.pi


@kernel
def posture_velocity(q: np.ndarray, posture: np.ndarray, gain: float, lower: np.ndarray,
                     upper: np.ndarray, margin: float) -> np.ndarray:
    """Joint velocity toward a posture [rad/s]: ``gain (posture' - q)``, gain in [1/s].

    For a joint whose range exceeds 2 pi, ``posture'`` is the reference's
    equivalent angle (``posture + 2 pi k``) nearest ``q`` that lies inside the
    limits by ``margin`` [rad] (else the nearest inside the limits), so the pull
    never unwinds whole turns nor leads into a limit. Other joints use ``posture``.
    """
    out = np.empty(q.shape[0])
    for i in range(q.shape[0]):
        reference = posture[i]
        if upper[i] - lower[i] > TWO_PI:
            reference += TWO_PI * math.floor((q[i] - reference) / TWO_PI + 0.5)
            if reference > upper[i] - margin and reference - TWO_PI >= lower[i]:
                reference -= TWO_PI
            elif reference < lower[i] + margin and reference + TWO_PI <= upper[i]:
                reference += TWO_PI
        out[i] = gain * (reference - q[i])
    return out


@kernel
def limit_avoidance_velocity(q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                             margin: float, gain: float) -> np.ndarray:
    """Joint velocity pushing away from position limits [rad/s].

    Zero farther than ``margin`` [rad] from both limits; inside the margin it
    rises linearly, ``gain * (margin - distance)``, ``gain`` in [1/s].
    """
    push_up = np.maximum(margin - (q - lower), 0.0)
    push_down = np.maximum(margin - (upper - q), 0.0)
    return gain * (push_up - push_down)


@kernel
def project_null(Vt: np.ndarray, rank: int, z: np.ndarray) -> np.ndarray:
    """Project a joint velocity ``z`` [rad/s] onto the null space of ``Vt[:rank]``'s rows.

    ``Vt`` holds orthonormal rows (at least ``rank``); their components are
    removed one after the other (modified Gram-Schmidt).
    """
    out = z.copy()
    _project_in_place(Vt, rank, out)
    return out


@kernel
def _project_in_place(Vt: np.ndarray, rank: int, out: np.ndarray) -> None:
    """``project_null`` on ``out`` itself (no new array: the law's inner loops call it)."""
    n = out.shape[0]
    for r in range(rank):
        weight = 0.0
        for j in range(n):
            weight += Vt[r, j] * out[j]
        for j in range(n):
            out[j] -= weight * Vt[r, j]


@kernel
def secondary_bounds(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, margin: float,
                     caps: np.ndarray, fraction: float, acceleration: np.ndarray, dt: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on the secondary motion itself [rad/s], per joint: ``low <= 0 <= high``.

    At most ``fraction`` of the cap either way; toward a limit, the speed that
    can still stop at the limit margin's edge (``joint_box.braking_speed`` of the
    distance to ``limit -+ margin``), so 0 inside the margin: secondary motion
    never moves a joint into its limit margin (the push out of it moves away).

    Args:
        q: (n,) joint positions [rad].
        lower: (n,) lower position limits [rad].
        upper: (n,) upper position limits [rad].
        margin: Limit margin [rad].
        caps: (n,) velocity caps [rad/s].
        fraction: Bound as a fraction of the caps [-].
        acceleration: (n,) acceleration caps [rad/s^2].
        dt: Control period [s].
    """
    n = q.shape[0]
    low, high = np.empty(n), np.empty(n)
    for j in range(n):
        high[j] = min(fraction * caps[j], braking_speed(upper[j] - margin - q[j],
                                                        acceleration[j], dt))
        low[j] = -min(fraction * caps[j], braking_speed(q[j] - lower[j] - margin,
                                                        acceleration[j], dt))
    return low, high


@kernel
def secondary_motion(z: np.ndarray, free: np.ndarray, Vt_A: np.ndarray, rank_A: int,
                     Vt_M: np.ndarray, rank_M: int, low: np.ndarray, high: np.ndarray
                     ) -> tuple[np.ndarray, float]:
    """The secondary motion ``z`` [rad/s] in the null space the task leaves, within bounds.

    ``z`` on the free joints is projected out of the active constraint rows'
    basis (``Vt_A[:rank_A]``) and then of the reduced task Jacobian's row space
    (``Vt_M[:rank_M]``; its rows lie in the first's null space), so it moves
    neither the task nor the constraint rows nor a saturated joint; then one
    scale brings it within ``low <= . <= high`` (``secondary_bounds``), which
    keeps it in the null space.

    Returns:
        The motion (n,) and the scale applied to the projected ``z``, in [0, 1].
    """
    n = z.shape[0]
    out = np.zeros(n)
    for j in range(n):
        if free[j]:
            out[j] = z[j]
    _project_in_place(Vt_A, rank_A, out)
    _project_in_place(Vt_M, rank_M, out)
    scale = 1.0
    for j in range(n):
        if not free[j]:  # rounding in the projections must not move a saturated joint
            out[j] = 0.0
        elif out[j] > high[j]:
            scale = min(scale, high[j] / out[j])
        elif out[j] < low[j]:
            scale = min(scale, low[j] / out[j])
    for j in range(n):  # scale * out, in place
        out[j] = scale * out[j]
    return out, scale
